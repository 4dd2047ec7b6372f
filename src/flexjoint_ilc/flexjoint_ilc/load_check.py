"""load_check: the demo campaign on the ROS graph against the in-process twin, under CPU load.

    python -m flexjoint_ilc.load_check [--iterations 10] [--hogs 2] [--concurrent 2] [--results DIR]

Issue 10: lockstep must make the graph independent of scheduling. This runs `make demo`'s campaign
(hybrid two-stage ILC, accurate model, all disturbances, rejection on) `--concurrent` times at
once on the ROS graph, each in its own probed private domain (two users' demos on one host),
while `--hogs` busy loops hold the CPU, and once on the twin. Every iteration's RMS of every graph
run must equal the twin's to the bit. Writes docs/results/ch8_graph_load.json/.md; exit 1 when a
run differs or fails.
"""
from __future__ import annotations

import argparse
import multiprocessing
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ProcessPoolExecutor

from flexjoint_sim.results import loadavg, md_table, write_result

from .trainer import HYBRID


def demo_config(iterations: int, bags_dir: str):
    """The configuration `make demo` runs (campaign --name demo --disturbances, defaults otherwise)."""
    from .campaign import CampaignConfig
    from .trainer import TrainerConfig
    return CampaignConfig(name="demo", iterations=iterations, bags_dir=bags_dir, disturbances=True,
                          trainer=TrainerConfig(setting=HYBRID))


def _graph(iterations: int) -> dict:
    """One demo campaign on the ROS graph (a worker process: its own rclpy context and domain)."""
    from .campaign import run_campaign
    with tempfile.TemporaryDirectory() as tmp:
        try:
            s = run_campaign(demo_config(iterations, tmp), "graph", verbose=False)
        except Exception as e:  # noqa: BLE001  a failed campaign is a result of this check, not a crash
            return {"error": f"{type(e).__name__}: {e}"}
    return {"rms": [m["rms_truth"] for m in s["iterations"]], "refused": s.get("refused_iterations", []),
            "real_time_ratio": s["real_time_ratio"]}


def _hogs(n: int) -> list:
    return [subprocess.Popen(["sh", "-c", "while :; do :; done"], stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(n)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="load_check", description=__doc__.split("\n\n")[0])
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--hogs", type=int, default=2, help="busy-loop processes beside the graph runs")
    ap.add_argument("--concurrent", type=int, default=2, help="demo campaigns on the graph at the same time")
    ap.add_argument("--results", default=None, help="result folder (default docs/results)")
    a = ap.parse_args(argv)
    if a.iterations < 1 or a.hogs < 0 or a.concurrent < 1:
        ap.error("--iterations and --concurrent must be >= 1, --hogs >= 0")

    from .campaign import run_campaign
    print(f"load_check: twin, {a.iterations} iterations ...", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        twin = [m["rms_truth"] for m in run_campaign(demo_config(a.iterations, tmp), "twin", verbose=False,
                                                     write=False)["iterations"]]

    loads, done = [], threading.Event()

    def sample():                       # the 1-min load average while the graph runs
        while not done.wait(5.0):
            la = loadavg()
            if la:
                loads.append(la[0])
    hogs = _hogs(a.hogs)
    threading.Thread(target=sample, daemon=True).start()
    print(f"load_check: {a.concurrent} graph campaign(s) at once beside {a.hogs} CPU hog(s) "
          f"(pids {[h.pid for h in hogs]}) ...", flush=True)
    t0 = time.monotonic()
    try:
        with ProcessPoolExecutor(a.concurrent, mp_context=multiprocessing.get_context("spawn")) as ex:
            runs = list(ex.map(_graph, [a.iterations] * a.concurrent))
    finally:
        done.set()
        for h in hogs:
            h.kill()
            h.wait()
    wall = time.monotonic() - t0

    rows, ok = [], True
    for r, g in enumerate(runs):
        if "error" in g:
            ok = False
            rows.append([r, "–", "–", "–", f"**failed**: {g['error']}"])
            continue
        same = len(g["rms"]) == len(twin)
        for k, (x, y) in enumerate(zip(g["rms"], twin)):
            eq = x == y
            same &= eq
            rows.append([r, k, repr(x), repr(y), "yes" if eq else "**no**"])
        ok &= same
        print(f"  graph run {r}: {'equal to the twin in every iteration' if same else 'DIFFERS from the twin'} "
              f"({g['real_time_ratio']:.2f}x real time, {len(g['refused'])} refused iteration(s))", flush=True)
    lo, hi = (min(loads), max(loads)) if loads else (float("nan"),) * 2
    # an iteration the campaign refused (incomplete bag: a node starved past its deadline) was re-run
    refused = ", ".join(str(len(g.get("refused", []))) for g in runs)
    summary = md_table(["graph runs at once", "CPU hogs", "iterations", "every iteration bit-identical",
                        "iterations refused and re-run, per run", "1-min load average (min–max)", "wall [s]"],
                       [[a.concurrent, a.hogs, a.iterations, "yes" if ok else "**no**", refused,
                         f"{lo:.1f}–{hi:.1f}", f"{wall:.0f}"]])
    per_it = md_table(["graph run", "k", "graph RMS [rad]", "twin RMS [rad]", "bit-identical"], rows)
    cmd = "python -m flexjoint_ilc.load_check " + " ".join(argv if argv is not None else sys.argv[1:])
    path = write_result("ch8_graph_load", {"twin": twin, "graph": runs, "loadavg": loads, "ok": ok},
                        {"summary": summary, "per_iteration": per_it}, command=cmd.strip(), volatile=True,
                        root=a.results)
    print(f"-> {path}\n{'every graph run equals the twin' if ok else 'FAILED: a graph run differs or failed'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
