"""Campaign report: report.md, rms.png (error per iteration) and summary.json in the campaign folder."""
from __future__ import annotations

import json
from pathlib import Path


def write_report(folder: Path, summary: dict) -> None:
    folder = Path(folder)
    (folder / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    its = summary["iterations"]
    _plot(folder / "rms.png", its, summary)
    cfg = summary["config"]
    lines = [f"# ILC campaign `{cfg['name']}` ({summary['runner']})", "",
             f"RefILC(L) reference update (seed ch. 8, Eq. 8.11), Q1 = Butterworth order "
             f"{cfg['trainer']['q']['order']} at {cfg['trainer']['q']['cutoff_hz']} Hz, learning signal "
             f"`{cfg['trainer']['learning_signal']}`, nominal model scale `{cfg['nominal_scale'] or 'accurate'}`, "
             f"feedforward `{cfg['feedforward']}`.", "",
             "| k | RMS load error (truth) [rad] | max [rad] | RMS (load encoder) [rad] | KKF RMS error [rad] | wall [s] |",
             "|---|---|---|---|---|---|"]
    for m in its:
        lines.append(f"| {m['k']} | {m.get('rms_truth', float('nan')):.3e} | {m.get('max_truth', float('nan')):.3e} | "
                     f"{m.get('rms_encoder', float('nan')):.3e} | {m.get('rms_estimator', float('nan')):.3e} | "
                     f"{m.get('wall_s', float('nan')):.2f} |")
    lines += ["", f"Final / initial RMS: {summary['rms_ratio_last_first']:.4f}. "
              f"Load-encoder resolution 2π/144000 = {summary['load_encoder_resolution_rad']:.3e} rad.",
              f"Simulated {summary['simulated_s']:.1f} s in {summary['wall_s']:.1f} s wall "
              f"({summary['real_time_ratio']:.2f}× real time).", "", "![RMS per iteration](rms.png)", ""]
    refused = [m for m in its if "trainer_refused" in m]
    if refused:
        lines += ["Trainer refusals:", ""] + [f"- k={m['k']}: {m['trainer_refused']}" for m in refused]
    (folder / "report.md").write_text("\n".join(lines) + "\n")


def _plot(path: Path, its, summary) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    k = [m["k"] for m in its]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.semilogy(k, [m.get("rms_truth") for m in its], "o-", label="RMS load error (truth)")
    ax.semilogy(k, [m.get("max_truth") for m in its], "s--", label="max |load error| (truth)")
    ax.axhline(summary["load_encoder_resolution_rad"], color="gray", lw=0.8, ls=":", label="load-encoder resolution")
    ax.set_xlabel("iteration k")
    ax.set_ylabel("rad")
    ax.set_title(f"ILC campaign {summary['config']['name']} ({summary['runner']})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
