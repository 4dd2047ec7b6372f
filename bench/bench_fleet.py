"""make bench: `replay batch` throughput over a fleet of bags (issue 21), backends side by side in one run.

A fleet of BAGS 1 kHz bags of SECONDS s each (MCAP, the recorder's topics, four distinct simulated
records copied round-robin) goes through `replay batch` (flexjoint_estimation.fleet.run_batch, each
bag's output bag + CSV + summary written) on: 1 worker (serial, in this process), a local process
pool of 2 workers, and Ray with 2 CPUs (a local instance, started before the timing; its start-up
is reported apart). Each backend runs ROUNDS times, interleaved, and its best round is kept (the
machine is shared); the outputs of all backends are checked equal byte for byte. Reported: bags/s,
x real time (bag seconds per wall second), the speed-up over 1 worker (goal of the local pool on 2
cores: >= 1.7x), the CPU cores the run kept busy (CPU seconds of this process and its pool workers
per wall second; Ray's workers are not our children: not counted) and the 1-minute load average
around each run. Pool start-up is part of the timed run: that is what a user waits for. Linux's
autogroup scheduler (recorded) shares the CPUs between sessions, not processes: on a machine
loaded by other sessions a second worker gains little CPU, which the "cores busy" column shows.
"""
from __future__ import annotations

import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_estimation import write_bag  # noqa: E402

from flexjoint_estimation.fleet import run_batch  # noqa: E402
from flexjoint_control.repro_ch3 import simulate_chirp  # noqa: E402
from flexjoint_sim.results import loadavg, md_table, write_result  # noqa: E402

BAGS, SECONDS, ROUNDS, SOURCES = 100, 2.0, 2, 4
GOAL = 1.7


def _cpu_s() -> float:
    """CPU seconds of this process and of its reaped children (the pool's workers)."""
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def _autogroup() -> str:
    try:
        return "on" if Path("/proc/sys/kernel/sched_autogroup_enabled").read_text().strip() == "1" else "off"
    except OSError:
        return "unknown"


def make_fleet(root: Path) -> list[Path]:
    src = []
    for i in range(SOURCES):
        src.append(root / "_src" / f"rec{i}")
        write_bag(src[-1], simulate_chirp("NL", seed=i, duration_s=SECONDS))
    bags = []
    for k in range(BAGS):
        bags.append(root / "fleet" / f"robot_{k % 8:02d}" / f"cycle_{k:03d}")
        shutil.copytree(src[k % SOURCES], bags[-1])
    return bags


def main() -> None:
    from flexjoint_sim.tasks import ray_connect
    with tempfile.TemporaryDirectory(prefix="bench_fleet_") as tmp:
        root = Path(tmp)
        bags = make_fleet(root)
        run_batch(bags[:1], workers=1, progress=False, out_root=root / "warm")       # numba cache, imports
        os.environ.setdefault("RAY_AUTH_MODE", "disabled")
        os.environ.setdefault("RAY_raylet_start_wait_time_s", "180")
        t0 = time.perf_counter()
        ray = ray_connect(None, num_cpus=2, temp_dir=tempfile.mkdtemp(prefix="ray_b", dir="/tmp"))
        ray_start_s = time.perf_counter() - t0
        backends = {"1 worker (serial)": dict(workers=1), "local pool, 2 workers": dict(workers=2),
                    "Ray, 2 CPUs (local instance)": dict(ray="local")}
        runs = {k: [] for k in backends}
        for rnd in range(ROUNDS):
            for j, (name, kw) in enumerate(backends.items()):
                out = root / f"out_{rnd}_{j}"
                la0 = loadavg()
                c0 = _cpu_s()
                t0 = time.perf_counter()
                rows, meta = run_batch(bags, progress=False, out_root=out, **kw)
                wall = time.perf_counter() - t0
                cores = (_cpu_s() - c0) / wall if "ray" not in kw else None
                assert meta["ok"] == BAGS, [r["reason"] for r in rows if r["status"] != "ok"]
                runs[name].append(dict(wall_s=wall, cores_busy=cores, loadavg_before=la0, loadavg_after=loadavg(),
                                       out=out, bag_seconds=meta["bag_seconds"]))
                print(f"  round {rnd}: {name}: {wall:.2f} s ({BAGS / wall:.1f} bags/s), load {la0} -> {loadavg()}",
                      flush=True)
        ray.shutdown()
        ref = runs["1 worker (serial)"][0]["out"]
        same = True
        for name, rs in runs.items():
            for r in rs:
                for b in bags:
                    rel = b.relative_to(root / "fleet")
                    a = (ref / rel.parent / (rel.name + "_estimates.csv")).read_bytes()
                    same &= a == (r["out"] / rel.parent / (rel.name + "_estimates.csv")).read_bytes()
                del r["out"]
    best = {k: min(rs, key=lambda r: r["wall_s"]) for k, rs in runs.items()}
    t1 = best["1 worker (serial)"]["wall_s"]
    rows, data = [], {"autogroup": _autogroup(), "cores": os.cpu_count(), "bags": BAGS, "bag_s": SECONDS,
                      "rounds": ROUNDS, "ray_start_s": ray_start_s, "outputs_identical": same,
                      "runs": runs, "best": best}
    for name, r in best.items():
        la = [r["loadavg_before"][0], r["loadavg_after"][0]] if r["loadavg_before"] else None
        rows.append([name, f"{BAGS / r['wall_s']:.2f}", f"{r['bag_seconds'] / r['wall_s']:.1f}×",
                     f"{t1 / r['wall_s']:.2f}×", f"{r['wall_s']:.2f}",
                     f"{r['cores_busy']:.2f}" if r["cores_busy"] is not None else "–",
                     f"{la[0]:.1f} → {la[1]:.1f}" if la else "–"])
    sp = t1 / best["local pool, 2 workers"]["wall_s"]
    data["local_pool_speedup"] = sp
    table = md_table(["backend", "bags/s", "× real time", "speed-up vs 1 worker", "wall s (best of "
                      f"{ROUNDS})", "cores busy", "load avg 1-min before → after"], rows)
    table += (f"\n{BAGS} bags × {SECONDS:g} s at 1 kHz, each replayed with its output bag + CSV + summary; "
              f"local-pool speed-up on 2 cores {sp:.2f}× (goal ≥ {GOAL}×: "
              f"{'met' if sp >= GOAL else '**not met**'}); Ray start-up {ray_start_s:.1f} s (not in the timings); "
              f"outputs of every backend identical: {'yes' if same else '**no**'}; "
              f"{os.cpu_count()} cores, autogroup scheduling {_autogroup()}.\n")
    print(table)
    write_result("bench_fleet", data, {"readme": table}, command="python bench/bench_fleet.py", volatile=True)


if __name__ == "__main__":
    main()
