"""The seed's ch. 8 experiments (spec 06 §8, §10, §12.2 SJ-A / SJ-B2) in one command.

    experiments [--twin [--workers N | --ray [auto|ADDRESS]]] [--iterations 10] [--out bags/experiments]
    experiments --robot fanuc_m16ib ...   the arm's ch. 9 experiment (flexjoint_ilc.arm.experiments)

Cases: accurate nominal model and the 15 % case (J_l x 1.15, k_j x 0.85, Q kept at 30 Hz), all
disturbances on (Coulomb/LuGre friction, TE, d_fm = 0.2 sin(2π(t-3)), one-sided load spring).
Settings: RefILC(L), RefILC(L)+TrqILC(M) (Miyazaki-type pairing), RefILC(L)+TrqILC(L) (hybrid),
TrqILC(L) alone, and NormOpt(L) (lifted norm-optimal ILC, not in the seed). Every setting runs on
the ROS graph (default) or the twin; writes experiments.md (RMS per iteration, final ordering
checks of spec 06 §12.2) and experiments.png.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from flexjoint_sim.results import fmt

from .laws import QFilterConfig
from .settings import HYBRID

SETTINGS = ("RefILC(L)", "RefILC(L)+TrqILC(M)", HYBRID, "TrqILC(L)", "NormOpt(L)")
CASES = {"accurate": "", "15%": "Jl=1.15,kj=0.85"}


def run(out: Path, iterations: int = 10, runner: str = "graph", settings=SETTINGS, cases=CASES,
        verbose: bool = True, workers: int = 1, ray: str | None = None) -> dict:
    if runner == "twin" and (workers > 1 or ray):       # independent twin campaigns as tasks (issue 21)
        from .reproduce import _key, experiments_jobs, run_jobs
        jobs = experiments_jobs(iterations, (0,), settings, cases)
        res = run_jobs(jobs, workers, verbose=verbose, ray=ray)
        return {(j["case"], j["setting"]): {"iterations": res[_key(j)]["metrics"]} for j in jobs}
    from .campaign import CampaignConfig, run_campaign      # after parsing: `experiments --help` stays light
    from .trainer import TrainerConfig
    results = {}
    for case, scale in cases.items():
        for setting in settings:
            name = f"{case.replace('%', 'pct')}_{setting.replace('(', '').replace(')', '').replace('+', '_')}"
            cfg = CampaignConfig(name=name, iterations=iterations, bags_dir=str(out), nominal_scale=scale,
                                 disturbances=True, force=True, overwrite=True,
                                 trainer=TrainerConfig(setting=setting, q=QFilterConfig(30.0),
                                                       reject_growth_factor=math.inf))
            if verbose:
                print(f"== {case} / {setting}", flush=True)
            s = run_campaign(cfg, runner, verbose=verbose, write=(runner == "graph"))
            results[(case, setting)] = s
    return results


RESOLUTION = 2 * math.pi / 144000          # load encoder, rad


def ordering_checks(res: dict) -> list[tuple[str, bool, str]]:
    """Spec 06 §12.2 SJ-A / SJ-B2 orderings, measured. res: {(case, setting): campaign summary or
    [RMS per iteration]}."""
    rms = {key: [m["rms_truth"] for m in v["iterations"]] if isinstance(v, dict) else list(v)
           for key, v in res.items()}
    out = []
    if ("15%", HYBRID) in rms:
        h, r, m = rms[("15%", HYBRID)], rms[("15%", "RefILC(L)")], rms[("15%", "RefILC(L)+TrqILC(M)")]
        others = [v[-1] for (c, s), v in rms.items() if c == "15%" and s != HYBRID]
        inc = sum(b > a * 1.10 for a, b in zip(h, h[1:]))
        out += [("15 %: (iii) hybrid lowest at the last iteration", h[-1] < min(others),
                 f"{fmt(h[-1])} vs {fmt(min(others))}"),
                ("15 %: (iii) hybrid increases (> 10 %) at most once", inc <= 1, f"{inc} increases"),
                ("15 %: (ii) RefILC(L) non-monotonic", any(b > a for a, b in zip(r, r[1:])), ""),
                ("15 %: order hybrid < RefILC(L) < RefILC(L)+TrqILC(M) at the end", h[-1] < r[-1] < m[-1],
                 f"{fmt(h[-1])} < {fmt(r[-1])} < {fmt(m[-1])}"),
                ("15 %: (iv) RefILC(L)+TrqILC(M) worst of the three", m[-1] > max(h[-1], r[-1]),
                 f"{fmt(m[-1])} vs {fmt(max(h[-1], r[-1]))}"),
                ("15 %: (iv) RefILC(L)+TrqILC(M) worse than its initial run", m[-1] > m[0],
                 f"{fmt(m[-1])} vs {fmt(m[0])}")]
    if ("accurate", HYBRID) in rms:
        h = rms[("accurate", HYBRID)]
        out.append(("accurate: hybrid within 3x the load-encoder resolution", h[-1] <= 3 * RESOLUTION,
                    f"{fmt(h[-1])} <= {fmt(3 * RESOLUTION)}"))
    return out


def write(out: Path, res: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out.mkdir(parents=True, exist_ok=True)
    cases = sorted({c for c, _ in res})
    fig, axes = plt.subplots(1, len(cases), figsize=(6 * len(cases), 4.2), squeeze=False)
    lines = ["# Seed ch. 8 experiments (spec 06 §8, §12.2)", "",
             "RMS load-side error (ground truth) per iteration, all disturbances on.", ""]
    for ax, case in zip(axes[0], cases):
        n_it = len(next(iter(res.values()))["iterations"])
        lines += [f"## {case}", "", "| setting | " + " | ".join(f"k={k}" for k in range(n_it)) + " |",
                  "|---|" + "---|" * n_it]
        for (c, setting), s in res.items():
            if c != case:
                continue
            r = [m["rms_truth"] for m in s["iterations"]]
            ax.semilogy(range(len(r)), r, "o-", label=setting)
            lines.append(f"| {setting} | " + " | ".join(f"{v:.2e}" for v in r) + " |")
        ax.axhline(2 * math.pi / 144000, color="gray", ls=":", lw=0.8, label="load-encoder resolution")
        ax.set_title(f"{case} nominal model")
        ax.set_xlabel("iteration k")
        ax.set_ylabel("RMS load error [rad]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        lines.append("")
    fig.tight_layout()
    fig.savefig(out / "experiments.png", dpi=110)
    plt.close(fig)
    lines += ["## Ordering checks (spec 06 §12.2)", "", "| check | holds | measured |", "|---|---|---|"]
    lines += [f"| {name} | {'yes' if ok else 'NO'} | {txt} |" for name, ok, txt in ordering_checks(res)]
    lines += ["", "![experiments](experiments.png)", ""]
    (out / "experiments.md").write_text("\n".join(lines))
    (out / "experiments.json").write_text(json.dumps({f"{c}|{s}": v for (c, s), v in res.items()},
                                                     indent=1, default=str))


def main(argv=None) -> int:
    import sys
    args = list(sys.argv[1:] if argv is None else argv)
    if "--robot" in args:                       # the arm's experiment (seed ch. 9): its own command
        i = args.index("--robot")
        robot = args[i + 1] if i + 1 < len(args) else ""
        if robot == "fanuc_m16ib":
            from .arm.experiments import main as arm_main
            return arm_main(args[:i] + args[i + 2:])
        if robot != "single_joint":
            print(f"experiments: --robot must be single_joint or fanuc_m16ib, got {robot!r}", file=sys.stderr)
            return 1
        args = args[:i] + args[i + 2:]
    argv = args
    ap = argparse.ArgumentParser(prog="experiments", description=__doc__.split("\n\n")[0])
    ap.add_argument("--twin", action="store_true", help="in-process twin instead of the ROS graph")
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--out", default="bags/experiments")
    ap.add_argument("--workers", type=int, default=1, help="--twin: campaigns on N local processes")
    ap.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                    help="--twin: campaigns on Ray (a local instance, or 'auto' / ray://HOST:10001)")
    a = ap.parse_args(argv)
    if (a.workers > 1 or a.ray) and not a.twin:
        print("experiments: --workers / --ray run the twin campaigns: add --twin", file=sys.stderr)
        return 1
    if a.ray:
        from flexjoint_sim.tasks import RayUnavailable, import_ray
        try:
            import_ray()
        except RayUnavailable as e:
            print(f"experiments: {e}", file=sys.stderr)
            return 1
    out = Path(a.out)
    res = run(out, a.iterations, "twin" if a.twin else "graph", workers=a.workers, ray=a.ray)
    write(out, res)
    for name, ok, txt in ordering_checks(res):
        print(f"{'ok ' if ok else 'NO '} {name}  {txt}")
    print(f"report: {out / 'experiments.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
