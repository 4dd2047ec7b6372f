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
    tr = cfg["trainer"]
    betas = ", ".join(f"{k} = {v:.3g}" for k, v in summary.get("beta_peaks", {}).items()) or "n/a"
    lines = [f"# ILC campaign `{cfg['name']}` ({summary['runner']})", "",
             f"Setting **{tr['setting']}** (seed ch. 8), gain law `{tr['gain_law']}`, Q1 = Butterworth order "
             f"{tr['q']['order']} at {tr['q']['cutoff_hz']} Hz, learning signal `{tr['learning_signal']}`, "
             f"nominal model scale `{cfg['nominal_scale'] or 'accurate'}`, feedforward `{cfg['feedforward']}`, "
             f"disturbances {'on (spec 06 §8.1)' if cfg.get('disturbances') else 'off'}. "
             f"Convergence check (spec 06 §6) peaks: {betas}.", "",
             "| k | RMS load error (truth) [rad] | max [rad] | RMS (load encoder) [rad] | KKF RMS error [rad] "
             "| motor-only RMS error [rad] | KKF / motor-only | γ_r | γ_u | wall [s] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    nan = float("nan")
    for m in its:
        lines.append(f"| {m['k']} | {m.get('rms_truth', nan):.3e} | {m.get('max_truth', nan):.3e} | "
                     f"{m.get('rms_encoder', nan):.3e} | {m.get('rms_estimator', nan):.3e} | "
                     f"{m.get('rms_motor', nan):.3e} | "
                     f"{_ratio(m.get('rms_estimator', nan), m.get('rms_motor', nan)):.2f} | "
                     f"{m.get('gamma_r', nan):.2f} | {m.get('gamma_u', nan):.2f} | {m.get('wall_s', nan):.2f} |")
    lines += ["", "Columns: the tracking errors are desired minus actual load angle (truth, and as the "
              "144 000-count load encoder sees it). **KKF RMS error** is the live load-side estimator's "
              "error, RMS of θ̂_ℓ − θ_ℓ (truth) over the iteration: how well the estimator node running "
              "beside the controller (default `kkf_ag`) knows the load angle; it is not a tracking error "
              "and does not fall with the iterations. **Motor-only** is the same error for θ_m/N, the "
              "motor encoder alone (what an estimator must beat); the ratio below 1 is what the load-side "
              "sensors add.", "", f"Final / initial RMS: {summary['rms_ratio_last_first']:.4f}. "
              f"Load-encoder resolution 2π/144000 = {summary['load_encoder_resolution_rad']:.3e} rad.",
              f"Simulated {summary['simulated_s']:.1f} s in {summary['wall_s']:.1f} s wall "
              f"({summary['real_time_ratio']:.2f}× real time).", "", "![RMS per iteration](rms.png)", ""]
    rerun = summary.get("refused_iterations") or []
    if rerun:
        lines += ["Iterations refused on the graph and run again with the same plan (never learned from):", ""]
        lines += [f"- k={r['k']} attempt {r['attempt']}: {r['reason']} (bag kept as `{r['bag']}`)" for r in rerun]
        lines.append("")
    if summary.get("ros_domain_id") is not None:
        lines += [f"ROS domain {summary['ros_domain_id']}; node logs in `logs/`.", ""]
    refused = [m for m in its if "trainer_refused" in m]
    if refused:
        lines += ["Trainer refusals:", ""] + [f"- k={m['k']}: {m['trainer_refused']}" for m in refused]
    if summary.get("stopped"):
        lines += ["", f"**Campaign stopped**: {summary['stopped']}."]
    (folder / "report.md").write_text("\n".join(lines) + "\n")


def _ratio(a: float, b: float) -> float:
    return a / b if b and b == b else float("nan")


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
    cfg = summary['config']
    ax.set_title(f"{cfg['trainer']['setting']}: campaign {cfg['name']} ({summary['runner']})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
