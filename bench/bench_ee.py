"""make bench: CPU of the seed ch. 4 end-effector filter (flexjoint_estimation.ee), side by side in one run.

  * the MD-KKF against B4, the robot_localization-style history-replay filter (same model, same
    data: S1 of spec 03 §8.4 in Mode K, 7 s, IMU 1 kHz, vision 100 Hz), with the vision delivered
    10, 50 and 100 ms after its stamp: CPU per IMU sample of the per-sample calls a node makes
    (imu() every step, position() on arrival; run_mdkkf / run_history_replay with live=True), and
    of the compiled whole-record passes (offline replay);
  * the MD-KKF with the gains pre-computed on the desired trajectory (the §8.4 setting);
  * offline replay of that record as a rosbag2/MCAP bag (written by `rosbags`): read_ee_bag +
    the compiled pass, process CPU time against the bag's duration.
CPU times are process CPU (time.process_time): wall time on a shared machine counts other jobs.
Goals (issue 16): MD-KKF CPU per sample <= 1/2 of B4's at a 10 ms delay; offline replay >= 100x
real time. At a 10 ms delay B4 re-runs 11 of every 10 steps, so it costs about 2.1 filter steps
per sample; the online-gain MD-KKF (B4's own linearisation) re-propagates its covariance over
the same 10 steps, so its ratio stays below that bound. The seed's configuration, gains
pre-computed on the desired trajectory (Remark 4.1), does no covariance work at run time; both
ratios are reported. Writes docs/results/bench_ee.json/.md (volatile: date and load recorded). The accuracy
of both filters on the same data is in docs/results/estimation_ee (reproduce_ee).
"""
from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

from flexjoint_control import repro_ch4 as RP
from flexjoint_estimation.ee.bag import read_ee_bag, write_ee_bag
from flexjoint_estimation.ee.mdkkf import Reference
from flexjoint_estimation.ee.record import EERecord, run_history_replay, run_mdkkf

REPEATS = 5


def _redeliver(rec: EERecord, D: int) -> EERecord:
    return EERecord(rec.Ts, rec.gyro, rec.accel, rec.pos_stamp, rec.pos_stamp + D, rec.pos, rec.R0, rec.truth,
                    rec.axes)


def _cpu(fn, n_steps: int) -> float:
    """Median over REPEATS of the filter's own CPU time (cpu_s: process CPU inside run_*) per step, in us."""
    return statistics.median(fn().cpu_s for _ in range(REPEATS)) / n_steps * 1e6


def main() -> int:
    t_start = time.perf_counter()
    h = RP.ModeK()
    sc = RP.SCENARIOS["S1"]
    rec, des, _ = h.record(sc, 0)
    s = h.settings(sc)
    n = rec.T - int(rec.pos_stamp.min())
    print(f"bench_ee: S1 Mode K, {rec.T} IMU samples, {len(rec.pos_stamp)} vision samples; compiling kernels ...",
          flush=True)
    for live in (False, True):                                  # warm-up: numba compile, caches
        run_mdkkf(_redeliver(rec, 10), s, live=live)
        run_history_replay(_redeliver(rec, 10), s, live=live)
    out = {"n_steps": n, "record_s": rec.T * rec.Ts, "delays_ms": {}}
    rows = []
    for D in RP.DELAYS:
        rd = _redeliver(rec, D)
        m_live = _cpu(lambda: run_mdkkf(rd, s, live=True)["rt"], n)
        b_live = _cpu(lambda: run_history_replay(rd, s, live=True), n)
        m_rec = _cpu(lambda: run_mdkkf(rd, s)["rt"], n)
        b_rec = _cpu(lambda: run_history_replay(rd, s), n)
        out["delays_ms"][str(D)] = {"mdkkf_live_us": m_live, "b4_live_us": b_live, "mdkkf_record_us": m_rec,
                                    "b4_record_us": b_rec, "live_ratio_b4_over_mdkkf": b_live / m_live,
                                    "record_ratio_b4_over_mdkkf": b_rec / m_rec}
        print(f"  {D} ms: per-sample calls MD-KKF {m_live:.1f} us, B4 {b_live:.1f} us (B4/MD-KKF "
              f"{b_live / m_live:.2f}); compiled pass {m_rec:.2f} / {b_rec:.2f} us", flush=True)
    ref = Reference(des["R"], des["w"], des["f"], s).schedule(10, int(rec.pos_stamp.min()) % 10)
    sref = s.replace(gain_mode="offline_reference")
    r10 = _redeliver(rec, 10)
    run_mdkkf(r10, sref, ref, live=True)
    pre_live = _cpu(lambda: run_mdkkf(r10, sref, ref, live=True)["rt"], n)
    pre_rec = _cpu(lambda: run_mdkkf(r10, sref, ref)["rt"], n)
    d10 = out["delays_ms"]["10"]
    out.update({"mdkkf_precomputed_live_us": pre_live, "mdkkf_precomputed_record_us": pre_rec,
                "live_ratio_b4_over_mdkkf_precomputed": d10["b4_live_us"] / pre_live,
                "record_ratio_b4_over_mdkkf_precomputed": d10["b4_record_us"] / pre_rec})
    with tempfile.TemporaryDirectory() as tmp:
        bag_path = write_ee_bag(Path(tmp) / "ee", rec)

        def replay():
            t = time.process_time()
            b = read_ee_bag(bag_path, R0=rec.R0)
            run_mdkkf(b.record, s)
            return time.process_time() - t
        replay()
        bag_cpu = statistics.median(replay() for _ in range(REPEATS))
    rt_factor = rec.T * rec.Ts / bag_cpu
    out.update({"bag_replay_cpu_s": bag_cpu, "offline_replay_realtime_factor": rt_factor})
    from flexjoint_sim.results import fmt, md_table, write_result
    for D in RP.DELAYS:
        d = out["delays_ms"][str(D)]
        rows.append([f"{D} ms", fmt(d["mdkkf_live_us"]), fmt(d["b4_live_us"]), fmt(d["live_ratio_b4_over_mdkkf"]),
                     fmt(d["mdkkf_record_us"]), fmt(d["b4_record_us"]), fmt(d["record_ratio_b4_over_mdkkf"])])
    tab = md_table(["vision delay", "MD-KKF per-sample calls (µs/step)", "B4 per-sample calls (µs/step)",
                    "B4 / MD-KKF (goal ≥ 2 at 10 ms)", "MD-KKF compiled pass (µs/step)", "B4 compiled pass (µs/step)",
                    "B4 / MD-KKF compiled"], rows)
    tab2 = md_table(["measure", "value", "goal"], [
        ["MD-KKF, gains pre-computed on the desired trajectory, per-sample calls (µs/step)", fmt(pre_live), "–"],
        ["MD-KKF, gains pre-computed, compiled pass (µs/step)", fmt(pre_rec), "–"],
        ["B4 (10 ms) / MD-KKF with gains pre-computed, per-sample calls",
         fmt(out["live_ratio_b4_over_mdkkf_precomputed"]), "≥ 2"],
        ["B4 (10 ms) / MD-KKF with gains pre-computed, compiled pass",
         fmt(out["record_ratio_b4_over_mdkkf_precomputed"]), "≥ 2"],
        [f"offline replay of a {rec.T * rec.Ts:.0f} s ee/imu + vision/tcp MCAP bag (read + compiled pass, online "
         "gains): x real time", fmt(rt_factor), "≥ 100"]])
    path = write_result("bench_ee", out, {"b4": tab, "speed": tab2}, command="python bench/bench_ee.py", volatile=True)
    print(tab)
    print(tab2)
    print(f"wrote {path} in {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
