"""Arm bags into the ch. 5 estimator: the project's own iteration bag (flexjoint_ilc.bagio's
recorder core, relative topic names, MCAP) and a foreign bag written by `rosbags` alone (absolute
topic names, extra joints in another order, an extra topic, receive-order log times, sqlite3) of
the same run give the same estimates; malformed bags are refused with the reason."""
import json

import numpy as np
import pytest

from flexjoint_estimation.arm.bag import read_arm_bag
from flexjoint_estimation.arm.replay import replay_arm
from flexjoint_sim import interfaces as ifc
from flexjoint_sim.fanuc import FlexibleArm, load_config

T0 = 7 * 10**9


@pytest.fixture(scope="module")
def run():
    cfg = load_config()
    arm = FlexibleArm(cfg, seed=5)
    m = arm.reset()
    tau0 = arm.gravity_hold_torque()
    rows = []
    for k in range(700):
        rows.append((m.q_m_load.copy(), m.dq_m_load.copy(), m.tau_m.copy(), m.imu_gyro.copy(), m.imu_accel.copy()))
        m = arm.step(tau0 + 0.2 * np.sin(2 * np.pi * 2 * k * 1e-3 + np.arange(6)) * np.array(cfg.limits.tau_max) / 20)
    return cfg, [np.array(c) for c in zip(*rows)]


def _msgs(ts, names, order, q, dq, tau, g, a, k, extra=()):
    T = ts.types
    t = T0 + k * 1_000_000
    h = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id="")
    pos, vel, eff = (np.r_[x[k], np.zeros(len(extra))][order] for x in (q, dq, tau))
    js = T["sensor_msgs/msg/JointState"](header=h, name=[(list(names) + list(extra))[i] for i in order],
                                         position=pos, velocity=vel, effort=eff)
    V, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    z9 = np.zeros(9)
    imu = T["sensor_msgs/msg/Imu"](header=h, orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=z9,
                                   angular_velocity=V(x=g[k, 0], y=g[k, 1], z=g[k, 2]), angular_velocity_covariance=z9,
                                   linear_acceleration=V(x=a[k, 0], y=a[k, 1], z=a[k, 2]),
                                   linear_acceleration_covariance=z9)
    return t, js, imu


def own_bag(path, cfg, data, drop_imu=None, drop=()):
    from flexjoint_ilc.bagio import serialize
    from flexjoint_ilc.bagwrite import IterationRecorder
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    q, dq, tau, g, a = data
    n = len(q)
    rec = IterationRecorder({"bag_path": str(path), "t0_ns": T0, "Ts": 1e-3, "N_s": n, "iteration_k": 0,
                             "sample_topics": [ifc.JOINT_STATES, ifc.EE_IMU], "extra_topics": dict(ifc.ARM_EXTRA_TOPICS)})
    for k in range(n):
        if k in drop:                    # lost by the recorder: neither stream has the sample
            continue
        t, js, imu = _msgs(ts, cfg.joint_names, list(range(6)), q, dq, tau, g, a, k)
        rec.offer(ifc.JOINT_STATES, serialize(js, "sensor_msgs/msg/JointState"))
        if k != drop_imu:
            rec.offer(ifc.EE_IMU, serialize(imu, "sensor_msgs/msg/Imu"))
    rec.close()
    return path


def foreign_bag(path, cfg, data):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    q, dq, tau, g, a = data
    rng = np.random.default_rng(2)
    extra = ("rail_joint", "gripper_finger")
    order = [7, 3, 0, 5, 6, 1, 4, 2]                 # the two extra joints mixed in, arm joints shuffled
    rows = []
    with Writer(path, version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        c = {n: w.add_connection(n, t, typestore=ts) for n, t in
             [("/joint_states", "sensor_msgs/msg/JointState"), ("/ee/imu", "sensor_msgs/msg/Imu"),
              ("/tf", "tf2_msgs/msg/TFMessage")]}
        for k in range(len(q)):
            t, js, imu = _msgs(ts, cfg.joint_names, order, q, dq, tau, g, a, k, extra)
            for name, msg in (("/joint_states", js), ("/ee/imu", imu)):
                rows.append((t + int(rng.integers(0, 3_000_000)), name, ts.serialize_cdr(msg, msg.__msgtype__)))
            if k % 10 == 0:
                tf = ts.types["tf2_msgs/msg/TFMessage"](transforms=[])
                rows.append((t, "/tf", ts.serialize_cdr(tf, tf.__msgtype__)))
        rows.sort(key=lambda r: r[0])
        for lt, n, raw in rows:
            w.write(c[n], lt, raw)
    return path


def test_foreign_bag_gives_the_same_estimates_as_our_own(tmp_path, run):
    cfg, data = run
    own = replay_arm(own_bag(tmp_path / "own", cfg, data), ("online_fix", "online", "offline"), em_max_iter=8)
    foreign = replay_arm(foreign_bag(tmp_path / "foreign", cfg, data), ("online_fix", "online", "offline"),
                         em_max_iter=8)
    assert own["bag"].dt == pytest.approx(1e-3) and foreign["bag"].topics[ifc.JOINT_STATES] == "/joint_states"
    np.testing.assert_array_equal(own["bag"].t_ns, foreign["bag"].t_ns)
    for mode, e in own["estimates"].items():
        f = foreign["estimates"][mode]
        for k in ("q", "dq", "ddq", "var_q"):
            np.testing.assert_array_equal(getattr(e, k), getattr(f, k), err_msg=f"{mode} {k}")
    q_true_scale = data[0] * np.array(cfg.drive.N)                 # the bag carries q_m / N
    np.testing.assert_allclose(own["bag"].record.q_m, q_true_scale, rtol=1e-15)


def test_malformed_arm_bags_are_refused(tmp_path, run):
    cfg, data = run
    N = np.array(cfg.drive.N)
    p = own_bag(tmp_path / "gap", cfg, data, drop_imu=100)
    with pytest.raises(ValueError, match="no ee/imu sample with the same stamp"):
        read_arm_bag(p, cfg.joint_names, N)
    with pytest.raises(ValueError, match="joint 'joint7' not in joint_states"):
        read_arm_bag(tmp_path / "gap", list(cfg.joint_names[:5]) + ["joint7"], N)
    with pytest.raises(ValueError, match="no metadata|outside the columnar"):
        read_arm_bag(tmp_path / "nothing_here", cfg.joint_names, N)


def test_replay_command_on_an_arm_bag(tmp_path, run, capsys):
    from flexjoint_estimation import replay
    cfg, data = run
    bag = foreign_bag(tmp_path / "b", cfg, data)
    csv = tmp_path / "est.csv"
    assert replay.main(["offline", str(bag), "--robot", "fanuc_m16ib", "--modes", "offline", "--csv", str(csv)]) == 0
    out = capsys.readouterr().out
    assert "700 samples" in out and "1000 Hz" in out
    rows = csv.read_text().splitlines()
    assert len(rows) == 701 and rows[0].startswith("t_ns,setting,joint1/q")
    assert (tmp_path / "est.covariances.json").is_file()
    assert replay.main(["offline", str(bag), "--robot", "fanuc_m16ib", "--modes", "online_fix", "--no-csv",
                        "--covariances", str(tmp_path / "est.covariances.json")]) == 0


def test_bag_with_gaps_is_predicted_across(tmp_path, run, capsys):
    """A bag whose recorder lost samples (6 in 2 gaps): the whole-record reader refuses it by
    default; replay's online settings predict across the gaps (the live path, arm.stream) and give
    one row per sample present, close to the gap-free bag's estimates; Offline (smoother + EM) is
    refused with the reason and the settings that work."""
    from flexjoint_estimation import replay
    cfg, data = run
    drop = set(range(300, 305)) | {500}
    full = own_bag(tmp_path / "full", cfg, data)
    gaps = own_bag(tmp_path / "gaps", cfg, data, drop=drop)
    with pytest.raises(ValueError, match="lost 6 samples in 2 gaps"):
        read_arm_bag(gaps, cfg.joint_names, np.array(cfg.drive.N))
    with pytest.raises(ValueError, match="mode offline .* needs every sample.*--modes online,online_fix"):
        replay_arm(gaps, ("offline",))
    off = replay_arm(full, ("offline",), em_max_iter=8)["estimates"]["offline"]
    cov = tmp_path / "cov.json"                     # the same pre-tuned Q, R for both bags
    cov.write_text(json.dumps({"covariances": [{"Q": c.Q.tolist(), "R": c.R} for c in off.covs]}))
    ref = replay_arm(full, ("online_fix", "online"), covariances=cov)
    got = replay_arm(gaps, ("online_fix", "online"), covariances=cov)
    keep = np.array([k for k in range(len(data[0])) if k not in drop])
    np.testing.assert_array_equal(got["bag"].t_ns, ref["bag"].t_ns[keep])
    assert got["bag"].lost == 6 and got["bag"].gaps == 2 and "gaps" in got["notes"]
    from flexjoint_estimation.arm.estimator import ArmSettings
    from flexjoint_estimation.arm.model import ArmKinematics, StageANominal
    from flexjoint_estimation.arm.replay import _covs_from_json
    from flexjoint_estimation.arm.stream import ArmStream, ArmStreamSettings
    nom, kin = StageANominal.from_config(cfg), ArmKinematics(cfg)
    for mode in ("online_fix", "online"):
        e, r = got["estimates"][mode], ref["estimates"][mode]
        assert e.q.shape == (len(keep), 6) and np.isfinite(e.q).all() and (e.var_q > 0).all()
        assert e.info["lost"] == 6
        # before the first gap the same estimate (the live path rounds apart from the batch one)
        np.testing.assert_allclose(e.q[:300], r.q[:300], rtol=0, atol=1e-9 * np.abs(r.q).max())
        # and throughout, the live node's core fed the bag's samples (test_arm_stream holds how
        # close prediction across a gap stays to the complete record)
        live = ArmStream(ArmStreamSettings(ArmSettings(mode=mode, covariances=_covs_from_json(cov))), nom, kin,
                         dt_ns=1_000_000)
        outs = []
        for k in keep:
            t = T0 + int(k) * 1_000_000
            outs += live.joint_state(t, cfg.joint_names, data[0][k], data[1][k], data[2][k])
            outs += live.imu(t, data[3][k], data[4][k])
        np.testing.assert_allclose(e.q, np.array([o.q for o in outs]), rtol=0, atol=1e-12 * np.abs(e.q).max())
    assert replay.main(["offline", str(gaps), "--robot", "fanuc_m16ib", "--modes", "online", "--no-csv"]) == 0
    assert "6 samples lost in 2 gaps: predicted across" in capsys.readouterr().out
