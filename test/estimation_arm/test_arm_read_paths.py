"""The arm bag reader's fast paths (columnar: one gather per topic over a file's uncompressed MCAP
chunks, decode of the needed fields only, no reindex for in-order stamps) against `rosbags`
decoding every message, on a bag of several chunks, in order and out of order."""
import numpy as np
import pytest

from flexjoint_estimation import columnar
from flexjoint_estimation.arm.bag import read_arm_bag
from test_arm_bag import _msgs, run  # noqa: F401 (run: the module fixture, a short arm record)


def _mcap_bag(path, cfg, data, swap=()):
    """rosbags' MCAP writer (1 MiB chunks: 2500 samples are several); swap: pairs of samples whose
    joint_states / ee/imu are written in each other's place (stamps out of log-time order)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    q, dq, tau, g, a = (np.tile(x, (4, 1))[:2500] for x in data)
    order = list(range(len(q)))
    for i, j in swap:
        order[i], order[j] = order[j], order[i]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cj = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        ci = w.add_connection("/ee/imu", "sensor_msgs/msg/Imu", typestore=ts)
        for slot, k in enumerate(order):
            t, js, imu = _msgs(ts, cfg.joint_names, list(range(6)), q, dq, tau, g, a, k)
            lt = 10**9 + slot * 1_000_000
            w.write(cj, lt, ts.serialize_cdr(js, js.__msgtype__))
            w.write(ci, lt, ts.serialize_cdr(imu, imu.__msgtype__))
    return path


def _rosbags_record(path, names):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    js, imu = {}, {}
    with Reader(path) as r:
        for c, _, raw in r.messages():
            m = ts.deserialize_cdr(raw, c.msgtype)
            t = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            if c.topic == "/joint_states":
                idx = [list(m.name).index(n) for n in names]
                js[t] = [np.asarray(m.position)[idx], np.asarray(m.velocity)[idx], np.asarray(m.effort)[idx]]
            else:
                imu[t] = [[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z],
                          [m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]]
    t = np.array(sorted(js))
    return t, [np.array([js[k][i] for k in t]) for i in range(3)], [np.array([imu[k][i] for k in t]) for i in range(2)]


@pytest.mark.parametrize("swap", [(), ((10, 11), (1700, 1703))])
def test_multi_chunk_mcap_reads_as_rosbags_decodes(tmp_path, run, swap):  # noqa: F811
    from mcap.reader import make_reader
    cfg, data = run
    bag = _mcap_bag(tmp_path / "b", cfg, data, swap)
    with open(next(bag.glob("*.mcap")), "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    assert len(chunks) >= 2 and all(c.compression == "" for c in chunks)
    N = np.array(cfg.drive.N, float)
    b = read_arm_bag(bag, cfg.joint_names, N)
    t, (pos, vel, eff), (acc, gyr) = _rosbags_record(bag, cfg.joint_names)
    np.testing.assert_array_equal(b.t_ns, t)
    for got, ref in ((b.record.q_m, pos * N), (b.record.dq_m, vel * N), (b.record.tau_m, eff),
                     (b.record.f_a, acc), (b.record.omega_g, gyr)):
        np.testing.assert_array_equal(got, ref)


def test_decode_of_some_fields_equals_the_full_decode(tmp_path, run):  # noqa: F811
    cfg, data = run
    raw = columnar.read_raw_topics(_mcap_bag(tmp_path / "b", cfg, data), {"/joint_states", "/ee/imu"})
    full = columnar.decode(raw["/ee/imu"])
    part = columnar.decode(raw["/ee/imu"], ("linear_acceleration",))
    assert set(part) == {"stamp_ns", "log_ns", "frame_id", "linear_acceleration"}
    for k in ("stamp_ns", "linear_acceleration"):
        np.testing.assert_array_equal(part[k], full[k])
    with pytest.raises(ValueError, match="no fields"):
        columnar.decode(raw["/joint_states"], ("position", "linear_acceleration"))
