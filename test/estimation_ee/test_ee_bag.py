"""End-effector bags (ee/bag.py, replay_ee): a rosbag2/MCAP bag written by `rosbags` (the peer
writer) from a Mode K record replays to the same MD-KKF output as the in-memory record; delay and
rate are measured from the stamps; malformed bags are refused with the reason or handled."""
import numpy as np
import pytest
from _ee_synth import vision_record

from flexjoint_estimation.ee import replay as RE
from flexjoint_estimation.ee.bag import read_ee_bag, write_ee_bag
from flexjoint_estimation.ee.record import run_mdkkf

T0 = 5 * 10**9


@pytest.fixture(scope="module")
def rec(p2p_traj, settings):
    return vision_record(p2p_traj, settings, seed=8)


def write_bag(path, rec, **kw):
    return write_ee_bag(path, rec, T0, **kw)


def test_bag_replay_equals_the_record(tmp_path, rec, settings):
    bag = read_ee_bag(write_bag(tmp_path / "b", rec), R0=rec.R0)
    assert bag.dt == pytest.approx(rec.Ts, rel=1e-12)
    assert bag.vision_delay_s == pytest.approx(0.010, abs=1e-9)         # measured, not assumed
    assert bag.vision_period_s == pytest.approx(0.010, abs=1e-9)
    np.testing.assert_array_equal(bag.record.pos_stamp, rec.pos_stamp)
    np.testing.assert_array_equal(bag.record.pos_arrival, rec.pos_arrival)
    a, b = run_mdkkf(bag.record, settings)["rt"], run_mdkkf(rec, settings)["rt"]
    np.testing.assert_array_equal(a.p_tcp, b.p_tcp)
    np.testing.assert_array_equal(a.v_tcp, b.v_tcp)


def test_replay_command_writes_csv(tmp_path, rec, settings):
    write_bag(tmp_path / "b", rec)
    out = tmp_path / "est.csv"
    R0 = ",".join(f"{x:.17g}" for x in rec.R0.reshape(-1))
    assert RE.main([str(tmp_path / "b"), "--out", str(out), f"--R0={R0}", "--geometry", "spec"]) == 0
    d = np.genfromtxt(out, delimiter=",", names=True)
    ref = run_mdkkf(rec, settings)["rt"]
    k = ~np.isnan(ref.p_tcp[:, 0])
    assert len(d) == int(k.sum())
    np.testing.assert_allclose(np.c_[d["px"], d["py"], d["pz"]], ref.p_tcp[k], atol=1e-12)
    np.testing.assert_allclose(np.c_[d["vx"], d["vy"], d["vz"]], ref.v_tcp[k], atol=1e-12)
    assert (d["var_px"] > 0).all()


def test_late_duplicate_and_out_of_order_vision_in_a_bag(tmp_path, rec, settings):
    vs = T0 + rec.pos_stamp * 1_000_000
    vl = vs + 30_000_000                                                # 30 ms late
    vl[1::2], vl[0:-1:2] = vl[0:-1:2][: len(vl[1::2])] - 1, vl[1::2][: len(vl[0:-1:2])]   # pairs swapped
    vs2, vl2 = np.r_[vs, vs[::9]], np.r_[vl, vl[::9] + 2_000_000]       # duplicates of every 9th stamp
    pos2 = np.r_[rec.pos, rec.pos[::9] + 0.05]
    bag = read_ee_bag(write_bag(tmp_path / "b", rec, vis_stamp=vs2, vis_log=vl2, vis_pos=pos2), R0=rec.R0)
    assert bag.vision_delay_s == pytest.approx(np.median(vl2 - vs2) * 1e-9, abs=1e-9)   # from the stamps
    out = run_mdkkf(bag.record, settings)["rt"]
    assert out.counts["duplicate"] == len(vs[::9]) and out.counts["stale"] == 0
    e = np.linalg.norm(out.p_tcp - rec.truth.p_tcp, axis=1)[200:]
    e0 = np.linalg.norm(run_mdkkf(rec, settings)["rt"].p_tcp - rec.truth.p_tcp, axis=1)[200:]
    assert np.sqrt(np.mean(e ** 2)) < 2.0 * np.sqrt(np.mean(e0 ** 2))


@pytest.mark.parametrize("case", ["imu_gap", "imu_duplicate", "imu_nan", "no_vision", "no_R0"])
def test_bags_we_cannot_use_are_refused(tmp_path, rec, case):
    st = T0 + np.arange(rec.T) * 1_000_000
    kw, match = {}, None
    if case == "imu_gap":
        kw["imu_stamp"] = np.where(np.arange(rec.T) >= 700, st + 5_000_000, st)
        match = "not on one sample grid"
    elif case == "imu_duplicate":
        st2 = st.copy()
        st2[400] = st2[399]
        kw["imu_stamp"], match = st2, "not strictly increasing"
    elif case == "imu_nan":
        g = rec.gyro.copy()
        g[321, 2] = np.nan
        kw["gyro"], match = g, "non-finite ee/imu samples .first at step 321"
    elif case == "no_vision":
        kw["vision"], match = False, "no vision/tcp topic"
    path = write_bag(tmp_path / "b", rec, **kw)
    if case == "no_R0":
        with pytest.raises(ValueError, match="no joint_states topic"):
            read_ee_bag(path)
        assert RE.main([str(path)]) == 2
        return
    with pytest.raises(ValueError, match=match):
        read_ee_bag(path, R0=rec.R0)


@pytest.mark.parametrize("frames", [("world",), ("world", "earth")])
def test_vision_points_decode_as_rosbags_does(frames):
    """vision/tcp is decoded column-wise when every message has one layout and frame_id, else by
    `rosbags` message by message; both give rosbags' stamps and points bit for bit (NaN kept)."""
    from rosbags.typesys import Stores, get_typestore

    from flexjoint_estimation import columnar
    from flexjoint_estimation.columnar import RawTopic
    from flexjoint_estimation.ee.bag import _points
    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    rng = np.random.default_rng(2)
    xyz = rng.normal(size=(40, 3))
    xyz[5, 1] = np.nan
    stamps = 10**9 + 7 + np.arange(40) * 10**7
    rows = []
    for i in range(40):
        h = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=int(stamps[i]) // 10**9,
                                                                            nanosec=int(stamps[i]) % 10**9),
                                     frame_id=frames[i % len(frames)])
        m = T["geometry_msgs/msg/PointStamped"](header=h, point=T["geometry_msgs/msg/Point"](*xyz[i]))
        rows.append(np.frombuffer(ts.serialize_cdr(m, m.__msgtype__), np.uint8))
    raw = RawTopic("/vision/tcp", "geometry_msgs/msg/PointStamped", stamps.astype(np.int64), np.stack(rows))
    if len(frames) == 1:
        assert columnar.decode(raw)["frame_id"] == "world"            # the column-wise path
    else:
        with pytest.raises(columnar.NotColumnar, match="differ in layout"):
            columnar.decode(raw)                                      # the rosbags path
    st, p = _points(raw)
    np.testing.assert_array_equal(st, stamps)
    np.testing.assert_array_equal(p, xyz)
