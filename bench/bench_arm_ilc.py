"""make bench: the arm ILC trainer update (seed ch. 9, flexjoint_ilc.arm.trainer), side by side in one run.

  * one update for 6 joints x 5 s (the ch5 square, record k = 0 of the twin), the ch5 offline
    estimator included (stages A-C + EM <= 50 iterations + RTS), hybrid RefILC(L)+TrqILC(L);
  * the same update learning from the true states (no estimator), i.e. the laws' own cost;
  * the estimator alone with its E-step memo on and off (flexjoint_estimation.arm.em: the same bits);
  * yardstick: one 5 s closed-loop iteration of the twin (plant + controller) in the same run.
Goal (issue 17): update with the estimator <= 0.5 s.
Writes docs/results/bench_arm_ilc.json/.md (volatile: date and load recorded).
"""
from __future__ import annotations

import sys
import time

import numpy as np

from bench_arm import best as timed          # (min, median) wall time of repeated calls, bench/bench_arm.py

from flexjoint_estimation.arm.estimator import ArmSettings, estimate
from flexjoint_estimation.arm.model import ArmKinematics, StageANominal, load_config
from flexjoint_ilc.arm.campaign import task
from flexjoint_ilc.arm.trainer import ArmTrainerConfig, train_arm
from flexjoint_ilc.arm.twin import ArmTwin


def main() -> int:
    ap, plan0, *_ = task("ch5_square")
    twin = ArmTwin()
    print("one twin iteration of the 5 s square ...", flush=True)
    t = time.perf_counter()
    rec = twin.run_iteration(0, 0, ap.q, plan0, {})
    sim_s = time.perf_counter() - t
    est, truth = ArmTrainerConfig(), ArmTrainerConfig(learning_signal="truth")
    train_arm(rec, est)                                     # warm: numba kernels, Pinocchio model
    print("trainer updates ...", flush=True)
    eb, em = timed(lambda: train_arm(rec, est), 5)
    tb, tm = timed(lambda: train_arm(rec, truth), 5)
    info = train_arm(rec, est).info
    mcfg = load_config()
    kin, snom = ArmKinematics(mcfg), StageANominal.from_config(mcfg)
    s_on = ArmSettings(mode="offline", sensor_config="accel", dt=rec.Ts, em_max_iter=est.em_max_iter)
    s_off = s_on.replace(em_memo=False)
    print("estimator, E-step memo on / off ...", flush=True)
    t_on, t_off = [], []
    for _ in range(5):                          # interleaved: a load change hits both alike
        for s, ts in ((s_on, t_on), (s_off, t_off)):
            t = time.perf_counter()
            estimate(rec.sensors, s, snom, kin)
            ts.append(time.perf_counter() - t)
    (mb, mm), (ob, om) = [(min(ts), float(np.median(ts))) for ts in (t_on, t_off)]
    a, b = estimate(rec.sensors, s_on, snom, kin), estimate(rec.sensors, s_off, snom, kin)
    same = all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("q", "dq", "ddq", "var_q", "var_dq"))
    out = {"update_with_estimator_s_best": eb, "update_with_estimator_s_median": em,
           "update_truth_s_best": tb, "update_truth_s_median": tm, "estimator_s": info["estimate_s"],
           "em_iterations": info["em_iterations"], "twin_iteration_s": sim_s, "record_s": rec.N_s * rec.Ts,
           "estimator_memo_s_best": mb, "estimator_memo_s_median": mm, "estimator_no_memo_s_best": ob,
           "estimator_no_memo_s_median": om, "memo_same_bits": same}
    from flexjoint_sim.results import fmt, md_table, write_result
    rows = [["trainer update, 6 joints x 5 s, ch5 offline estimator included (s, best / median)",
             f"{fmt(eb)} / {fmt(em)}", "≤ 0.5", "EM iterations per joint "
             + "/".join(str(i) for i in info["em_iterations"]) + " (cap 50); the estimator alone: next row"],
            ["same update from the true states, no estimator (s, best / median)", f"{fmt(tb)} / {fmt(tm)}", "–",
             f"one 5 s twin iteration (plant + controller) {fmt(sim_s)} s"],
            ["ch5 offline estimator alone, E-step memo on / off (s, best)", f"{fmt(mb)} / {fmt(ob)}", "–",
             f"off / on {fmt(ob / mb)}; estimates equal to the bit: {'yes' if same else 'NO'}"]]
    tab = md_table(["measure", "measured", "goal", "side by side"], rows)
    write_result("bench_arm_ilc", out, {"speed": tab}, command="python bench/bench_arm_ilc.py", volatile=True)
    print(tab)
    return 0


if __name__ == "__main__":
    sys.exit(main())
