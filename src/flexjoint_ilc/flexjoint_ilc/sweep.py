"""sweep: the twin ILC campaign over noise seeds, settings and model-error cases, as independent tasks.

    sweep [--seeds 0-4] [--settings HYBRID,...] [--cases accurate,15%] [--iterations 10]
          [--workers N | --ray [auto|ADDRESS]] [--out bags/sweep]

Each (case, setting, seed) is one in-process twin campaign (reproduce_ch8's task, spec 06 §8), run
on a local process pool (default: every core) or on Ray (a local instance, or `auto` /
ray://HOST:10001 for a cluster); the results do not depend on where they ran (tested against a
serial run). Writes OUT/sweep.json (per-iteration metrics of every campaign) and OUT/sweep.md
(RMS of the load-side error at k = 0 and the last iteration: median (min–max) over the seeds).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from flexjoint_sim.results import fmt, md_table

from .experiments import CASES, SETTINGS
from .reproduce import _key, _rms, run_jobs, spread
from .settings import HYBRID


def parse_seeds(text: str) -> list[int]:
    """'0-4' or '0,3,7' -> seeds."""
    out = []
    for part in text.split(","):
        part = part.strip()
        if "-" in part:
            a, b = part.split("-", 1)
            out += list(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    if not out:
        raise ValueError(f"no seeds in {text!r}")
    return out


def sweep_jobs(seeds, settings=(HYBRID,), cases=("accurate",), iterations: int = 10) -> list[dict]:
    unknown = [c for c in cases if c not in CASES] + [s for s in settings if s not in SETTINGS]
    if unknown:
        raise ValueError(f"unknown case/setting {unknown}; cases {list(CASES)}, settings {list(SETTINGS)}")
    return [dict(case=c, scale=CASES[c], setting=s, iterations=iterations, seed=int(sd), pert=0)
            for c in cases for s in settings for sd in seeds]


def run_sweep(jobs, workers: int = 1, ray=None, verbose: bool = True) -> list[dict]:
    """The campaigns' results in the order of jobs."""
    res = run_jobs(jobs, workers, verbose=verbose, ray=ray)
    return [res[_key(j)] for j in jobs]


def write(out: Path, runs: list[dict], meta: dict) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    groups: dict = {}
    for r in runs:
        groups.setdefault((r["case"], r["setting"]), []).append(r)
    rows = []
    for (c, s), rs in groups.items():
        rows.append([f"{c}, {s}", len(rs), spread([_rms(r)[0] for r in rs]), spread([_rms(r)[-1] for r in rs])])
    k = runs[0]["iterations"] if runs else 0
    md = [f"# ILC sweep: {len(runs)} twin campaigns", "", f"{meta['backend']}, {meta['wall_s']:.1f} s wall; seeds "
          f"{meta['seeds']}", "", md_table(["case, setting", "seeds", "RMS k=0 rad", f"RMS k={k - 1} rad"], rows), "",
          "| case | setting | seed | " + " | ".join(f"k={i}" for i in range(k)) + " |",
          "|---|---|---|" + "---|" * k]
    md += [f"| {r['case']} | {r['setting']} | {r['seed']} | " + " | ".join(fmt(v) for v in _rms(r)) + " |"
           for r in runs]
    (out / "sweep.md").write_text("\n".join(md) + "\n")
    (out / "sweep.json").write_text(json.dumps(dict(meta, runs=runs), indent=1) + "\n")
    return out / "sweep.md"


def main(argv=None) -> int:
    from flexjoint_sim.tasks import RayUnavailable, default_workers, import_ray
    ap = argparse.ArgumentParser(prog="sweep", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--seeds", default="0-4", help="noise seeds: 0-4 or 0,3,7")
    ap.add_argument("--settings", default=HYBRID, help=f"comma-separated, of {', '.join(SETTINGS)}")
    ap.add_argument("--cases", default="accurate",                  # '%' is argparse's format character
                    help=f"comma-separated, of {', '.join(CASES)}".replace("%", "%%"))
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--workers", type=int, default=None, help="local processes (default: every core)")
    ap.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                    help="run on Ray: no value = a local instance, 'auto' or ray://HOST:10001 = a cluster")
    ap.add_argument("--out", default="bags/sweep")
    a = ap.parse_args(argv)
    try:
        if a.iterations < 1 or (a.workers is not None and a.workers < 1):
            raise ValueError("--iterations and --workers must be >= 1")
        if a.ray is not None:
            import_ray()
        seeds = parse_seeds(a.seeds)
        settings = [s.strip() for s in a.settings.split(",") if s.strip()]
        jobs = sweep_jobs(seeds, settings, [c.strip() for c in a.cases.split(",") if c.strip()], a.iterations)
    except (ValueError, RayUnavailable) as e:
        print(f"sweep: {e}", file=sys.stderr)
        return 1
    workers = a.workers or default_workers()
    backend = (f"Ray ({'local instance' if a.ray == 'local' else a.ray})" if a.ray
               else f"local pool, {workers} worker(s)")
    print(f"sweep: {len(jobs)} twin campaigns x {a.iterations} iterations; {backend}", flush=True)
    t0 = time.monotonic()
    try:
        runs = run_sweep(jobs, workers, a.ray)
    except RuntimeError as e:
        print(f"sweep: {e}", file=sys.stderr)
        return 2
    path = write(Path(a.out), runs, dict(command="sweep", backend=backend, seeds=seeds, wall_s=time.monotonic() - t0))
    print(f"sweep: {len(runs)} campaigns in {time.monotonic() - t0:.1f} s; report {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
