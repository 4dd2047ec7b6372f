"""make bench: the seed ch. 7 controller step on the six-joint arm (issue 14, item 10).

BaselineController.step (F1/F2 table lookup + P-PI, B.12.2) alone and with the DOB / ARC of
flexjoint_control.disturbance (gate fade and hold), for 6 joints, in µs per call, beside a
yardstick measured in the same run: a fixed kernel of 20 numpy ufunc calls on 6-vectors (the
per-call cost that dominates a step this small), so that the ratio step / yardstick is comparable
across machines. Timed in process CPU time (time.process_time: the time this process ran, which a
shared, loaded machine inflates far less than wall time) and wall time, best of the rounds.
Goal: <= 100 µs per step (a 1 kHz loop keeps 90 % of its period).

Graph (item 10, second half; skip with --no-graph): plant + controller + recorder as processes in
lockstep on a private ROS domain (flexjoint_ilc.armrun), TCP-1 with shortened rests (2.8 s), the
controller without an inner loop, with the DOB and with the ARC, interleaved over GRAPH_ROUNDS
rounds; simulated time / wall time of each (best of the rounds), beside the in-process loop of the
same cores (flexjoint_ilc.armrun.arm_twin) timed right after each graph run. Goal: graph >= 1x.
Writes docs/results/bench_ch7.json/.md (volatile: date and load average recorded).
"""
from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

from flexjoint_control.baseline import BaselineController, PlanTables
from flexjoint_control.disturbance import RejectionConfig
from flexjoint_control.nominal import nominal_for_robot

STEPS, ROUNDS = 1000, 25
GOAL_US = 100.0


def _timed(fn, n: int) -> tuple[float, float]:
    """(CPU µs, wall µs) per unit of fn() doing n units."""
    c, t = time.process_time(), time.perf_counter()
    fn()
    return (time.process_time() - c) / n * 1e6, (time.perf_counter() - t) / n * 1e6


def yardstick(calls: int = STEPS) -> tuple[float, float]:
    """µs per 20 ufunc calls on 6-vectors."""
    a, b, c = np.linspace(0.1, 0.6, 6), np.linspace(1.0, 2.0, 6), np.zeros(6)

    def run():
        for _ in range(calls):
            for _ in range(5):
                np.multiply(a, b, out=c)
                np.add(c, a, out=c)
                np.maximum(c, b, out=c)
                np.subtract(c, b, out=c)
    return _timed(run, calls)


class StepCase:
    """One controller on a synthetic moving plan (gate open), timed per call."""

    def __init__(self, rejection: str, gate_mode: str = "fade"):
        rn = nominal_for_robot("fanuc_m16ib")
        rng = np.random.default_rng(0)
        Ns = STEPS
        tab = PlanTables(*(np.cumsum(rng.standard_normal((Ns, 6)), axis=0) * 0.1 for _ in range(4)))
        tab.dq_md[:] = 5.0 + tab.dq_md
        self.q = tab.q_md + 1e-3 * rng.standard_normal((Ns, 6))
        self.v = tab.dq_md + 1e-2 * rng.standard_normal((Ns, 6))
        rc = None if rejection == "none" else RejectionConfig(rejection, d_min=-1.0, d_max=1.0, gate_mode=gate_mode)
        self.c = BaselineController(rn.nominal, rn.gains, rn.Ts, rn.torque_limit, "exact", rejection=rc)
        self.c.load_tables(tab)

    def __call__(self) -> tuple[float, float]:
        c, q, v = self.c, self.q, self.v
        c.reset()

        def run():
            for k in range(STEPS):
                c.step(k, q[k], v[k])
        return _timed(run, STEPS)


GRAPH_SEED = 11
GRAPH_ROUNDS = 2


def graph_speed(kinds=("none", "dob", "arc")) -> tuple[dict, list]:
    """Lockstep graph and in-process loop on the short TCP-1, x real time per controller."""
    import tempfile

    from flexjoint_ilc.armrun import arm_twin, run_arm_lockstep
    from flexjoint_ilc.launch import private_domain
    from flexjoint_sim import cartesian, fanuc

    names = [f"joint{i + 1}" for i in range(6)]
    path = cartesian.ch7_tcp1(t_go=0.2, t_back=1.5, t_end=2.8)
    pl = cartesian.arm_plan(path, fanuc.load_config(), feedforward="rnea", joint_names=names)
    domain = private_domain()
    best = {k: {"graph": 0.0, "twin": 0.0, "complete": True} for k in kinds}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(GRAPH_ROUNDS):     # rounds interleave the three controllers: the same load for each
            for kind in kinds:
                print(f"round {r + 1}/{GRAPH_ROUNDS}: lockstep graph, TCP-1 (2.8 s), disturbance_rejection={kind} ...",
                      flush=True)
                run = run_arm_lockstep(pl, names, Path(tmp) / f"{kind}_{r}", domain,
                                       controller={"disturbance_rejection": kind}, seed=GRAPH_SEED,
                                       trajectory_id=f"bench_{kind}")
                twin = len(path) * 1e-3 / arm_twin(pl, kind, GRAPH_SEED)["wall_s"]   # round 1 includes the JIT
                b = best[kind]
                b["graph"], b["twin"] = max(b["graph"], run.x_realtime), max(b["twin"], twin)
                b["complete"] &= run.recorder.get("complete") == "true"
                print(f"  graph {run.x_realtime:.2f}x, in process {twin:.2f}x real time", flush=True)
    out, rows = {}, []
    for kind, b in best.items():
        out[kind] = {"graph_x_realtime_best": b["graph"], "twin_x_realtime_best": b["twin"], "samples": len(path),
                     "rounds": GRAPH_ROUNDS, "complete": b["complete"], "meets_goal": b["graph"] >= 1.0}
        label = {"none": "PID (F1/F2 + P-PI)", "dob": "PID+DOB", "arc": "PID+ARC"}[kind]
        rows.append([label, b["graph"], b["twin"], b["graph"] / b["twin"], "yes" if b["graph"] >= 1.0 else "no"])
    return out, rows


def main() -> int:
    from flexjoint_sim.results import md_table, write_result
    cases = [("PID (F1/F2 + P-PI)", "none", "fade"), ("PID+DOB", "dob", "fade"), ("PID+ARC", "arc", "fade"),
             ("PID+DOB, gate hold", "dob", "hold"), ("PID+ARC, gate hold", "arc", "hold")]
    steps = {label: StepCase(rej, gm) for label, rej, gm in cases}
    res, ys = {label: [] for label in steps}, []
    for _ in range(ROUNDS):               # every round times the yardstick and each case once: same load
        ys.append(yardstick())
        for label, f in steps.items():
            res[label].append(f())
    yc, yw = min(y[0] for y in ys), min(y[1] for y in ys)
    rows = []
    data = {"yardstick_cpu_us_best": yc, "yardstick_wall_us_best": yw, "goal_us": GOAL_US, "rounds": ROUNDS,
            "steps_per_round": STEPS, "cases": {}}
    for label, v in res.items():
        cpu, wall = min(x[0] for x in v), min(x[1] for x in v)
        cpu_med = statistics.median(x[0] for x in v)
        print(f"{label:24s} CPU best {cpu:6.1f} µs (median {cpu_med:6.1f}), wall best {wall:6.1f} µs", flush=True)
        data["cases"][label] = {"cpu_us_best": cpu, "cpu_us_median": cpu_med, "wall_us_best": wall,
                                "over_yardstick": cpu / yc, "meets_goal": cpu <= GOAL_US}
        rows.append([label, cpu, cpu_med, wall, cpu / yc, "yes" if cpu <= GOAL_US else "no"])
    rows.append(["yardstick: 20 numpy ufunc calls on 6-vectors", yc, statistics.median(y[0] for y in ys), yw, 1.0, "–"])
    table = md_table(["controller step, 6 joints", "CPU best (µs)", "CPU median (µs)", "wall best (µs)",
                      "CPU best / yardstick", f"CPU best <= {GOAL_US:.0f} µs"], rows)
    print("\n" + table)
    tables = {"step": table}
    if "--no-graph" not in sys.argv[1:]:
        data["graph"], grows = graph_speed()
        tables["graph"] = md_table(["lockstep graph, TCP-1 2.8 s", "graph best (x real time)",
                                    "in process best (x real time)",
                                    "graph / in process", "graph >= 1x"], grows)
        print("\n" + tables["graph"])
    path = write_result("bench_ch7", data, tables, command=["bench/bench_ch7.py"] + sys.argv[1:],
                        volatile=True)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
