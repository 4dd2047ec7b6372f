"""make bench: the seed ch. 7 controller step on the six-joint arm (issue 14, item 10).

BaselineController.step (F1/F2 table lookup + P-PI, B.12.2) alone and with the DOB / ARC of
flexjoint_control.disturbance (gate fade and hold), for 6 joints, in µs per call, beside a
yardstick measured in the same run: a fixed kernel of 20 numpy ufunc calls on 6-vectors (the
per-call cost that dominates a step this small), so that the ratio step / yardstick is comparable
across machines. Goal: <= 100 µs per step (a 1 kHz loop keeps 90 % of its period).
Writes docs/results/bench_ch7.json/.md (volatile: date and load average recorded).
"""
from __future__ import annotations

import statistics
import sys
import time

import numpy as np

from flexjoint_control.baseline import BaselineController, PlanTables
from flexjoint_control.disturbance import RejectionConfig
from flexjoint_control.nominal import nominal_for_robot

STEPS, REPEATS = 3000, 7
GOAL_US = 100.0


def yardstick(repeats: int = REPEATS, calls: int = STEPS) -> list[float]:
    """µs per 20 ufunc calls on 6-vectors."""
    a, b, c = np.linspace(0.1, 0.6, 6), np.linspace(1.0, 2.0, 6), np.zeros(6)
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(calls):
            for _ in range(5):
                np.multiply(a, b, out=c)
                np.add(c, a, out=c)
                np.maximum(c, b, out=c)
                np.subtract(c, b, out=c)
        out.append((time.perf_counter() - t) / calls * 1e6)
    return out


def controller_step(rejection: str, gate_mode: str = "fade", repeats: int = REPEATS) -> list[float]:
    rn = nominal_for_robot("fanuc_m16ib")
    rng = np.random.default_rng(0)
    Ns = STEPS
    tab = PlanTables(*(np.cumsum(rng.standard_normal((Ns, 6)), axis=0) * 0.1 for _ in range(4)))
    tab.dq_md[:] = 5.0 + tab.dq_md                      # moving: the gate is open
    q = tab.q_md + 1e-3 * rng.standard_normal((Ns, 6))
    v = tab.dq_md + 1e-2 * rng.standard_normal((Ns, 6))
    rc = None if rejection == "none" else RejectionConfig(rejection, d_min=-1.0, d_max=1.0, gate_mode=gate_mode)
    out = []
    for _ in range(repeats):
        c = BaselineController(rn.nominal, rn.gains, rn.Ts, rn.torque_limit, "exact", rejection=rc)
        c.load_tables(tab)
        c.reset()
        t = time.perf_counter()
        for k in range(Ns):
            c.step(k, q[k], v[k])
        out.append((time.perf_counter() - t) / Ns * 1e6)
    return out


def main() -> int:
    from flexjoint_sim.results import md_table, write_result
    cases = [("PID (F1/F2 + P-PI)", "none", "fade"), ("PID+DOB", "dob", "fade"), ("PID+ARC", "arc", "fade"),
             ("PID+DOB, gate hold", "dob", "hold"), ("PID+ARC, gate hold", "arc", "hold")]
    res, ys = {}, []
    for label, rej, gm in cases:          # yardstick interleaved with the cases: same load for both
        ys += yardstick(2)
        res[label] = controller_step(rej, gm)
        print(f"{label:24s} best {min(res[label]):6.1f} µs  median {statistics.median(res[label]):6.1f} µs", flush=True)
    y = min(ys)
    rows = []
    data = {"yardstick_us_best": y, "yardstick_us_median": statistics.median(ys), "goal_us": GOAL_US, "cases": {}}
    for label, v in res.items():
        best, med = min(v), statistics.median(v)
        data["cases"][label] = {"best_us": best, "median_us": med, "over_yardstick": best / y,
                                "meets_goal": med <= GOAL_US}
        rows.append([label, best, med, best / y, "yes" if med <= GOAL_US else "no"])
    rows.append(["yardstick: 20 numpy ufunc calls on 6-vectors", y, statistics.median(ys), 1.0, "–"])
    table = md_table(["controller step, 6 joints", "best (µs)", "median (µs)", "best / yardstick",
                      f"median <= {GOAL_US:.0f} µs"], rows)
    print("\n" + table)
    path = write_result("bench_ch7", data, {"step": table}, command=["bench/bench_ch7.py"] + sys.argv[1:],
                        volatile=True)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
