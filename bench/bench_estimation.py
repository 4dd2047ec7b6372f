"""make bench: estimator speed figures (spec 02 / issue 4), measured side by side in one run.

  * per-step cost (us) of each core filter (KKF-AG/A, DKF-AG/A; fixed covariances, with R
    adaptation, and with the steady-state gain freeze) and of the node's whole per-sample path
    (pipeline.EstimatorCore: assembly + checks + filter);
  * offline replay speed as a ratio to real time on a 20 s bag, fast engine (columnar reader +
    compiled pass) beside the exact per-sample engine: read + estimate, estimate only, with the
    output bag, with bag + CSV, and a cold CLI process;
  * speed ratio against filterpy.kalman.KalmanFilter on the same discrete model and data.
Writes bench/results_estimation.json; docs/estimation.md quotes these numbers.
"""
from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np

from flexjoint_estimation.bagreplay import replay_offline
from flexjoint_estimation.pipeline import EstimatorCore, EstimatorSettings, build_filter, model_from_settings
from flexjoint_control.repro_ch3 import simulate_chirp

SECONDS = 20.0


def best(fn, repeat=3):
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def write_bag(path, d):
    """Estimator inputs of a simulated record as a rosbag2/MCAP bag (what the recorder writes)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    JS, Imu, H, Tm = (T["sensor_msgs/msg/JointState"], T["sensor_msgs/msg/Imu"], T["std_msgs/msg/Header"],
                      T["builtin_interfaces/msg/Time"])
    Q, V = T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Vector3"]
    z9 = np.zeros(9)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = {n: w.add_connection(n, t, typestore=ts) for n, t in
             [("joint_states", "sensor_msgs/msg/JointState"), ("load/imu_1", "sensor_msgs/msg/Imu"),
              ("load/imu_2", "sensor_msgs/msg/Imu"), ("effort_command", "sensor_msgs/msg/JointState"),
              ("load/joint_states", "sensor_msgs/msg/JointState")]}
        for k in range(len(d["t"])):
            t = k * 1_000_000
            h = H(stamp=Tm(sec=t // 10**9, nanosec=t % 10**9), frame_id="")
            imu = lambda g, a: Imu(header=h, orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),  # noqa: E731
                                   orientation_covariance=z9, angular_velocity=V(x=0.0, y=0.0, z=g),
                                   angular_velocity_covariance=z9, linear_acceleration=V(x=a, y=0.0, z=0.0),
                                   linear_acceleration_covariance=z9)
            for n, m in (("joint_states", JS(header=h, name=["joint1"], position=np.array([d["th_m_enc"][k] / 80]),
                                             velocity=np.array([0.0]), effort=np.array([0.0]))),
                         ("load/imu_1", imu(d["gyro"][k], d["a1"][k])), ("load/imu_2", imu(0.0, d["a2"][k])),
                         ("effort_command", JS(header=h, name=["joint1"], position=np.zeros(0), velocity=np.zeros(0),
                                               effort=np.array([d["u"][k]]))),
                         ("load/joint_states", JS(header=h, name=["joint1"], position=np.array([d["th_l_enc"][k]]),
                                                  velocity=np.zeros(0), effort=np.zeros(0)))):
                w.write(c[n], t, ts.serialize_cdr(m, m.__msgtype__))


def filterpy_run(f, Y, U):
    from filterpy.kalman import KalmanFilter
    kf = KalmanFilter(dim_x=f.Ad.shape[0], dim_z=f.Cd.shape[0], dim_u=1)
    kf.F, kf.B, kf.H = f.Ad, f.Bdu, f.Cd
    kf.Q = f.Bdw @ f.kf.Q @ f.Bdw.T
    kf.R = f.kf.R.copy()
    kf.x = f.kf.x_prior.copy()
    kf.P = f.kf.M.copy()
    for k in range(len(U)):
        kf.update(Y[k])
        kf.predict(u=np.array([U[k]]))
    return kf


def main() -> None:
    n = int(SECONDS * 1000)
    d = simulate_chirp("NL", seed=0, duration_s=SECONDS)
    acc = (d["a1"] + d["a2"]) / (2 * d["R_a"])
    th, gy, u = d["th_m_enc"], d["gyro"], d["u"]
    out = {"record_s": SECONDS, "filters_us_per_step": {}}
    rows = []
    for label, kind, extra in [("KKF-AG", "kkf_ag", {}), ("KKF-A", "kkf_a", {}), ("DKF-AG", "dkf_ag", {}),
                               ("DKF-A", "dkf_a", {}),
                               ("KKF-AG + R adaptation", "kkf_ag", dict(adapt_R=True)),
                               ("DKF-AG + R adaptation", "dkf_ag", dict(adapt_R=True)),
                               ("KKF-AG steady-state gain", "kkf_ag", dict(steady_state_tol=1e-8)),
                               ("DKF-AG steady-state gain", "dkf_ag", dict(steady_state_tol=1e-8))]:
        s = EstimatorSettings(filter=kind, **extra)
        model = model_from_settings(s)

        def run():
            f = build_filter(kind, s, model)
            if kind.startswith("kkf"):
                f.run(th, acc, gy if f.use_gyro else None)
            else:
                f.run(th, u, gy if f.use_gyro else None, acc)
        us = best(run) / n * 1e6
        out["filters_us_per_step"][label] = us
        rows.append((label, us))
    # the node's whole per-sample path (assembly + validation + filter), no ROS
    items = []
    for k in range(n):
        t = k * 1_000_000
        items += [("js", t, (("joint1",), [th[k] / 80], [0.0])), ("imu1", t, (gy[k], True, d["a1"][k])),
                  ("imu2", t, d["a2"][k]), ("cmd", t, (("joint1",), [u[k]]))]
    for kind in ("kkf_ag", "dkf_ag"):
        s = EstimatorSettings(filter=kind, config_overrides='{sensors: {R_a: 0.25}}')
        model = model_from_settings(s)

        def run_core():
            c = EstimatorCore(s, model)
            for key, t, v in items:
                c.push(key, t, v)
        us = best(run_core) / n * 1e6
        out["filters_us_per_step"][f"node path {kind} (EstimatorCore)"] = us
        rows.append((f"node per-sample path {kind}", us))
    # offline replay of a bag: fast engine (columnar read + compiled pass) and exact engine
    # (rosbags + per-sample EstimatorCore) side by side, then with outputs, then a cold CLI run
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        write_bag(bag, d)
        rep = {}
        for kind in ("kkf_ag", "dkf_ag"):
            s = EstimatorSettings(filter=kind, config_overrides='{sensors: {R_a: 0.25}}')
            replay_offline(bag, s)                                   # warm: imports, numba cache
            v = {}
            for label, eng, rd in (("fast", "fast", "auto"), ("exact", "exact", "auto"),
                                   ("exact_rosbags", "exact", "rosbags")):
                run = lambda **kw: replay_offline(bag, s, engine=eng, reader=rd, **kw)   # noqa: E731
                r = min((run() for _ in range(3 if eng == "fast" else 1)), key=lambda r: r.read_s + r.filter_s)
                v[label] = {"read_s": r.read_s, "estimate_s": r.filter_s, "reader": r.reader,
                            "x_realtime_read_and_estimate": SECONDS / (r.read_s + r.filter_s),
                            "x_realtime_estimate_only": SECONDS / r.filter_s}
                r2 = run(out_bag=Path(tmp) / f"o_{kind}_{label}")
                r3 = run(out_bag=Path(tmp) / f"oc_{kind}_{label}", out_csv=Path(tmp) / f"oc_{kind}_{label}.csv")
                v[label]["x_realtime_with_bag_output"] = SECONDS / r2.wall_s
                v[label]["x_realtime_with_bag_and_csv_output"] = SECONDS / r3.wall_s
            v["fast_over_exact_rosbags"] = v["exact_rosbags"]["read_s"] + v["exact_rosbags"]["estimate_s"]
            v["fast_over_exact_rosbags"] /= v["fast"]["read_s"] + v["fast"]["estimate_s"]
            rep[kind] = v
        import os
        import subprocess
        import sys
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "flexjoint_estimation.replay", "offline", str(bag), "--out",
                        str(Path(tmp) / "cli"), "--no-csv", "-p", "config_overrides:={sensors: {R_a: 0.25}}"],
                       check=True, capture_output=True, env=dict(os.environ))
        rep["cli_cold_process_s"] = time.perf_counter() - t0
        out["offline_replay"] = rep
    # filterpy on the same discrete model and data (fixed covariances)
    fp = {}
    for label, kind in (("KKF-AG", "kkf_ag"), ("DKF-AG", "dkf_ag")):
        s = EstimatorSettings(filter=kind)
        model = model_from_settings(s)
        f = build_filter(kind, s, model)
        if kind == "kkf_ag":
            f.reset(th[0])
            a, b0, b1 = f.pf_a, f.pf_b0, f.pf_b1
            mf = np.empty(n)
            prev_mf, prev_m = th[0], th[0]
            for k in range(n):
                prev_mf = a * prev_mf + b0 * th[k] + b1 * prev_m
                prev_m = th[k]
                mf[k] = prev_mf
            Y = np.column_stack([mf / 80.0, gy])
            U = acc
        else:
            f.reset(th[0])
            Y = np.column_stack([th, gy, acc])
            U = u
        t_fp = best(lambda: filterpy_run(f, Y, U), repeat=1)
        g = build_filter(kind, s, model)
        t_us = best(lambda: (g.reset(th[0]), g.run(th, acc, gy) if kind == "kkf_ag" else g.run(th, u, gy, acc)),
                    repeat=2)
        ref = filterpy_run(f, Y, U)
        g2 = build_filter(kind, s, model)
        g2.reset(th[0])
        r = g2.run(th, acc, gy) if kind == "kkf_ag" else g2.run(th, u, gy, acc)
        same = bool(np.max(np.abs(ref.x - g2.kf.x_prior)) < 1e-9)
        fp[label] = {"filterpy_us_per_step": t_fp / n * 1e6, "flexjoint_us_per_step": t_us / n * 1e6,
                     "speedup_vs_filterpy": t_fp / t_us, "final_state_equal_1e-9": same}
        _ = r
    out["filterpy"] = fp
    for kind, label in (("kkf_ag", "KKF-AG"), ("dkf_ag", "DKF-AG")):
        us = rep[kind]["fast"]["estimate_s"] / n * 1e6
        out["filters_us_per_step"][f"{label} compiled whole-record pass (batch)"] = us
        rows.append((f"{label} compiled pass (incl. input prep)", us))
    print()
    print(f"{'per step (us), ' + str(int(SECONDS)) + ' s NL chirp record':48s} value")
    for label, us in rows:
        print(f"  {label:46s} {us:8.2f}")
    print(f"\noffline replay of a {SECONDS:g} s 1 kHz bag, x real time (goal >= 200x)")
    print(f"  {'filter / engine (reader)':26s} {'read+estimate':>14s} {'estimate only':>14s} {'+ out bag':>10s} "
          f"{'+ bag + CSV':>12s}")
    for kind in ("kkf_ag", "dkf_ag"):
        for eng in ("fast", "exact", "exact_rosbags"):
            v = rep[kind][eng]
            print(f"  {kind + ' ' + eng:26s} {v['x_realtime_read_and_estimate']:14.1f} "
                  f"{v['x_realtime_estimate_only']:14.1f} {v['x_realtime_with_bag_output']:10.1f} "
                  f"{v['x_realtime_with_bag_and_csv_output']:12.1f}")
        print(f"  {kind}: fast engine {rep[kind]['fast_over_exact_rosbags']:.1f}x faster than the per-sample "
              "core over rosbags (read+estimate)")
    print(f"  CLI 'replay offline' in a fresh process (imports, numba cache load, bag output, no CSV): "
          f"{rep['cli_cold_process_s']:.2f} s = {SECONDS / rep['cli_cold_process_s']:.1f}x real time")
    for label, v in fp.items():
        print(f"  vs filterpy {label}: filterpy {v['filterpy_us_per_step']:.1f} us, ours "
              f"{v['flexjoint_us_per_step']:.1f} us -> {v['speedup_vs_filterpy']:.2f}x faster "
              f"(same final state: {v['final_state_equal_1e-9']})")
    Path(__file__).with_name("results_estimation.json").write_text(json.dumps(out, indent=1))
    print("wrote bench/results_estimation.json")
    from flexjoint_sim.results import md_table, write_result
    f = out["filters_us_per_step"]
    ra = [f["KKF-AG + R adaptation"], f["DKF-AG + R adaptation"]]
    x = lambda kind, eng: rep[kind][eng]["x_realtime_read_and_estimate"]            # noqa: E731
    rows = [["estimator filter step: KKF-AG / DKF-AG / with R adaptation / frozen steady-state gain",
             f"{f['KKF-AG']:.1f} / {f['DKF-AG']:.1f} / {min(ra):.1f}–{max(ra):.1f} / "
             f"{f['KKF-AG steady-state gain']:.1f} µs"],
            ["estimator vs filterpy on the same data (same final state)",
             f"{fp['KKF-AG']['speedup_vs_filterpy']:.1f}× (KKF-AG), {fp['DKF-AG']['speedup_vs_filterpy']:.1f}× (DKF-AG) "
             "faster" + ("" if all(v["final_state_equal_1e-9"] for v in fp.values()) else " (**final states differ**)")],
            ["offline bag replay into the estimator, read + estimate: fast engine / exact engine (columnar read) / "
             "exact over rosbags",
             f"{x('kkf_ag', 'fast'):.0f}× / {x('kkf_ag', 'exact'):.0f}× / {x('kkf_ag', 'exact_rosbags'):.1f}× real time, "
             f"kkf_ag ({x('dkf_ag', 'fast'):.0f}× / {x('dkf_ag', 'exact'):.0f}× / {x('dkf_ag', 'exact_rosbags'):.1f}× "
             "dkf_ag); goal ≥ 200×: " + ("met" if x("kkf_ag", "fast") >= 200 else "**not met**")],
            ["offline replay with outputs (fast engine): + output bag / + bag and CSV",
             f"{rep['kkf_ag']['fast']['x_realtime_with_bag_output']:.0f}× / "
             f"{rep['kkf_ag']['fast']['x_realtime_with_bag_and_csv_output']:.0f}×"],
            ["compiled whole-record Kalman pass (`batch`) vs Python step (KKF-AG)",
             f"{f['KKF-AG compiled whole-record pass (batch)']:.2f} vs {f['KKF-AG']:.1f} µs per sample"]]
    write_result("bench_estimation", out, {"readme": md_table(["measure", "value"], rows)},
                 command="python bench/bench_estimation.py", volatile=True)


if __name__ == "__main__":
    main()
