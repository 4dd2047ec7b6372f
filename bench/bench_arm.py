"""make bench: speed of the seed ch. 5 arm estimator (flexjoint_estimation.arm), side by side in one run.

  * offline replay of a 6-DOF 5 s arm bag (MCAP written by `rosbags` from a closed-loop run of the
    ch. 5 square): read (columnar) + stages A-C + RTS smoother, with pre-tuned covariances and with
    EM; yardstick: reading the same bag message by message with `rosbags` (the peer reader);
    the same replay with stage B's kinematics by Pinocchio per sample (report-only: the batched
    arm.model.RevoluteChain against the path it replaced);
  * the live estimator step for 6 joints (ArmEstimator.step, online_fix and online); yardstick: one
    sense + step of the arm plant (FlexibleArm) in the same run; and the arm estimator node's whole
    per-sample path without DDS (arm.stream.ArmStream, report-only);
  * EM on one joint of that record, 3 iterations: ours against pykalman (same model, same data).
Goals (issue 15): replay with pre-tuned covariances >= 100x real time (the EM replay is reported,
not held to it), live step <= 150 us, EM >= 5x pykalman.
Writes docs/results/bench_arm.json/.md (volatile: date and load recorded).
"""
from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from flexjoint_estimation.arm import em as E
from flexjoint_estimation.arm.bag import read_arm_bag
from flexjoint_estimation.arm.estimator import ArmEstimator, ArmSettings, estimate, fit_covariances
from flexjoint_estimation.arm.model import ArmKinematics, StageANominal
from flexjoint_control.repro_ch5 import V3_SENSOR, make_plan, record, simulate
from flexjoint_sim.fanuc import FlexibleArm, load_config


def write_bag(path: Path, d: dict, names, N, t0_ns: int = 10**9):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    JS, Imu, H, Time = (T["sensor_msgs/msg/JointState"], T["sensor_msgs/msg/Imu"], T["std_msgs/msg/Header"],
                        T["builtin_interfaces/msg/Time"])
    Q, V = T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Vector3"]
    z9 = np.zeros(9)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cj = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        ci = w.add_connection("/ee/imu", "sensor_msgs/msg/Imu", typestore=ts)
        for k in range(d["q_m"].shape[0]):
            t = t0_ns + k * 1_000_000
            h = H(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="")
            js = JS(header=h, name=list(names), position=d["q_m"][k] / N, velocity=d["dq_m"][k] / N,
                    effort=d["tau_m"][k])
            f, g = d["f_a"][k], d["omega_g"][k]
            imu = Imu(header=h, orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=z9,
                      angular_velocity=V(x=g[0], y=g[1], z=g[2]), angular_velocity_covariance=z9,
                      linear_acceleration=V(x=f[0], y=f[1], z=f[2]), linear_acceleration_covariance=z9)
            w.write(cj, t, ts.serialize_cdr(js, js.__msgtype__))
            w.write(ci, t, ts.serialize_cdr(imu, imu.__msgtype__))


def rosbags_read(path) -> int:
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    n = 0
    with Reader(path) as r:
        for c, _, raw in r.messages():
            ts.deserialize_cdr(raw, c.msgtype)
            n += 1
    return n


def best(f, repeats):
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        f()
        out.append(time.perf_counter() - t)
    return min(out), statistics.median(out)


def main() -> int:
    cfg = load_config(overrides=V3_SENSOR)
    kin = ArmKinematics(cfg)
    nom = StageANominal.from_config(cfg)
    names = cfg.joint_names
    print("closed-loop run of the ch. 5 square (5 s) ...", flush=True)
    plan = make_plan(cfg)
    d, d_tune = simulate(cfg, plan, 0), simulate(cfg, plan, 1000)
    T_s = d["q_m"].shape[0] * 1e-3
    covs = fit_covariances(record(d_tune), ArmSettings(mode="offline"), nom, kin)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "arm_bag"
        write_bag(bag, d, names, nom.N)
        read_arm_bag(bag, names, nom.N)                       # warm: numba kernels, imports
        estimate(record(d), ArmSettings(mode="offline", em_max_iter=1), nom, kin)

        def replay(em_iter, k=kin):
            def f():
                b = read_arm_bag(bag, names, nom.N)
                estimate(b.record, ArmSettings(mode="offline", covariances=covs, em_max_iter=em_iter), nom, k)
            return f
        print("offline replay: read + stages A-C + RTS (pre-tuned covariances, then EM) ...", flush=True)
        rb, rm = best(replay(0), 5)
        # the same replay with stage B's kinematics by Pinocchio per sample (the path before the
        # batched RevoluteChain, and the one any model with a non-revolute joint takes)
        pb_, pm_ = best(replay(0, ArmKinematics(cfg, batched=False)), 5)
        eb, em_ = best(replay(200), 3)
        yb, ym = best(lambda: rosbags_read(bag), 3)
        rd, _ = best(lambda: read_arm_bag(bag, names, nom.N), 5)
    out.update({"replay_pretuned_x_realtime_best": T_s / rb, "replay_pretuned_x_realtime_median": T_s / rm,
                "replay_pinocchio_loop_x_realtime_best": T_s / pb_,
                "replay_pinocchio_loop_x_realtime_median": T_s / pm_,
                "replay_em_x_realtime_best": T_s / eb, "replay_em_x_realtime_median": T_s / em_,
                "read_columnar_s": rd, "yardstick_rosbags_read_s": yb,
                "yardstick_rosbags_read_x_realtime": T_s / yb})
    print("live step, 6 joints ...", flush=True)
    rec = record(d)
    for mode in ("online_fix", "online"):
        est = ArmEstimator(ArmSettings(mode=mode, covariances=covs), nom, kin)
        dts = np.empty(rec.T)
        for k in range(rec.T):
            t = time.perf_counter()
            est.step(rec.q_m[k], rec.dq_m[k], rec.tau_m[k], None, rec.f_a[k], rec.omega_g[k])
            dts[k] = time.perf_counter() - t
        out[f"live_{mode}_step_us_median"] = float(np.median(dts[10:]) * 1e6)
        out[f"live_{mode}_step_us_p99"] = float(np.percentile(dts[10:], 99) * 1e6)
    # the node's whole per-sample path without DDS (arm.stream: pairing by stamp, the live step,
    # stage D's FK and the TCP covariances), as estimator_node robot:=fanuc_m16ib runs it
    from flexjoint_estimation.arm.stream import ArmStream, ArmStreamSettings
    st = ArmStream(ArmStreamSettings(ArmSettings(mode="online", covariances=covs)), nom, kin, names,
                   dt_ns=1_000_000)
    dts = np.empty(rec.T)
    for k in range(rec.T):
        tk = 10**9 + k * 1_000_000
        t = time.perf_counter()
        st.imu(tk, rec.omega_g[k], rec.f_a[k])
        st.joint_state(tk, names, rec.q_m[k] / nom.N, rec.dq_m[k] / nom.N, rec.tau_m[k])
        dts[k] = time.perf_counter() - t
    out["node_core_online_us_median"] = float(np.median(dts[10:]) * 1e6)
    out["node_core_online_us_p99"] = float(np.percentile(dts[10:], 99) * 1e6)
    arm = FlexibleArm(cfg, seed=0)
    tau = arm.gravity_hold_torque()
    pst = np.empty(2000)
    for k in range(2000):
        t = time.perf_counter()
        arm.sense()
        arm.step(tau)
        pst[k] = time.perf_counter() - t
    out["yardstick_plant_step_us_median"] = float(np.median(pst) * 1e6)
    print("EM on one joint, 3 iterations: ours vs pykalman ...", flush=True)
    import pykalman
    from flexjoint_estimation.arm.estimator import _front, _initial, spec_initial_covariances
    s = ArmSettings(mode="offline")
    q_o, U, vel, _, _ = _front(rec, s, nom, kin)
    c0 = _initial(spec_initial_covariances(6, 1e-3), q_o, vel, 2)[1]
    A, B, C = E.kinematic_model(1e-3)
    y, u = q_o[:, 1], U[:, 1]
    ob, _ = best(lambda: E.em(A, B, C, y, u, c0, max_iter=3, rel_tol=0.0), 3)
    kf = pykalman.KalmanFilter(transition_matrices=A, observation_matrices=C, transition_offsets=u[:-1, None] * B[:, 0],
                               observation_offsets=np.zeros(1), transition_covariance=c0.Q,
                               observation_covariance=np.array([[c0.R]]), initial_state_mean=c0.x1,
                               initial_state_covariance=c0.P1)
    pb, _ = best(lambda: kf.em(y[:, None], n_iter=3, em_vars=["transition_covariance", "observation_covariance",
                                                               "initial_state_mean", "initial_state_covariance"]), 1)
    out.update({"em_ours_s": ob, "em_pykalman_s": pb, "em_speed_ratio": pb / ob})
    from flexjoint_sim.results import fmt, md_table, write_result
    rows = [["offline replay, read + A-C + RTS, pre-tuned Q/R (x real time, best / median)",
             f"{fmt(out['replay_pretuned_x_realtime_best'])} / {fmt(out['replay_pretuned_x_realtime_median'])}", "≥ 100",
             f"rosbags reads the same bag at {fmt(out['yardstick_rosbags_read_x_realtime'])}x real time"],
            ["the same replay, stage B's kinematics by Pinocchio per sample (x real time, best / median)",
             f"{fmt(out['replay_pinocchio_loop_x_realtime_best'])} / "
             f"{fmt(out['replay_pinocchio_loop_x_realtime_median'])}", "–",
             f"batched kinematics (row above) {fmt(pb_ / rb)}x faster"],
            # report-only: issue 15's 100x goal is for stages A-C + smoother with pre-tuned Q/R (the
            # row above); EM (<= 200 E-steps of the smoother) is covariance estimation, not that path
            ["offline replay, read + A-C + EM (≤ 200 it.) + RTS (x real time, best / median)",
             f"{fmt(out['replay_em_x_realtime_best'])} / {fmt(out['replay_em_x_realtime_median'])}", "–", ""],
            ["live step, 6 joints, OnlineFix (µs, median / p99)",
             f"{fmt(out['live_online_fix_step_us_median'])} / {fmt(out['live_online_fix_step_us_p99'])}", "≤ 150",
             f"plant sense + step {fmt(out['yardstick_plant_step_us_median'])} µs"],
            ["live step, 6 joints, Online (adaptive) (µs, median / p99)",
             f"{fmt(out['live_online_step_us_median'])} / {fmt(out['live_online_step_us_p99'])}", "≤ 150", ""],
            ["the node's per-sample path without DDS, Online: pairing, step, TCP + covariances (µs, median / p99)",
             f"{fmt(out['node_core_online_us_median'])} / {fmt(out['node_core_online_us_p99'])}", "–",
             "the 1 kHz period is 1000 µs"],
            ["EM, one joint, 5001 samples, 3 iterations: pykalman / ours",
             f"{fmt(out['em_speed_ratio'])} ({fmt(out['em_pykalman_s'])} s / {fmt(out['em_ours_s'])} s)", "≥ 5", ""]]
    tab = md_table(["measure", "value", "goal", "yardstick (same run)"], rows)
    print()
    print(tab)
    write_result("bench_arm", out, {"speed": tab}, command="python bench/bench_arm.py", volatile=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
