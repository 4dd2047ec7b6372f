"""Fault catalogue, recorder node (issue 11 items 1-2): the real recorder process attacked over DDS
with malformed metadata, bad stamps and garbage bytes, and killed with SIGKILL mid-recording."""
import json
import os
import random
import signal
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from std_msgs.msg import String

from _bags_kit import ros_isolated  # noqa: F401  (fixture)
from flexjoint_ilc.bagio import TYPESTORE, read_iteration
from flexjoint_ilc.launch import Graph, NodeSpec
from flexjoint_ilc.mcapbag import recover_bag
from flexjoint_sim import interfaces as ifc
from flexjoint_sim.rosutil import qos_latched, qos_recorded, stamp_from_ns

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "graph"))
from probe import Probe  # noqa: E402

pytestmark = [pytest.mark.graph, pytest.mark.usefixtures("ros_isolated")]
T0 = 3_000_000_000
REC = "/recorder"


def _meta(bag, N_s, topics, k=0, t0=T0):
    return {"schema_version": 1, "iteration_k": k, "t0_ns": t0, "Ts": 1e-3, "N_s": N_s, "joint_names": ["joint1"],
            "bag_path": str(bag), "sample_topics": topics}


class Feeder:
    """Publishes what plant / controller / estimator would, from the test process."""

    def __init__(self, probe, topics):
        from sensor_msgs.msg import Imu, JointState
        from trajectory_msgs.msg import JointTrajectory
        self.p, self.JS, self.Imu, self.JT = probe, JointState, Imu, JointTrajectory
        self.pubs = {t: probe.publisher(t, Imu if ifc.TYPES[t].endswith("Imu") else JointState, qos_recorded(10000))
                     for t in topics}
        self.meta = probe.publisher(ifc.ITERATION_META, String, qos_latched())
        self.latched = {t: probe.publisher(t, JointTrajectory, qos_latched()) for t in (ifc.PLAN, ifc.DESIRED)}

    def js(self, j, value=0.0, t0=T0):
        m = self.JS(name=["joint1"], position=[float(value)], velocity=[0.0], effort=[0.0])
        m.header.stamp = stamp_from_ns(t0 + j * 1_000_000)
        return m

    def imu(self, j, sec=None, t0=T0):
        m = self.Imu()
        m.header.stamp = stamp_from_ns(t0 + j * 1_000_000)
        if sec is not None:
            m.header.stamp.sec = sec
        return m

    def trajectories(self, N_s, t0=T0):
        from trajectory_msgs.msg import JointTrajectoryPoint
        for t, pub in self.latched.items():
            m = self.JT(joint_names=["joint1"], points=[JointTrajectoryPoint(positions=[0.0], effort=[0.0])
                                                         for _ in range(N_s)])
            m.header.stamp = stamp_from_ns(t0)
            pub.publish(m)

    def sample(self, j, t0=T0):
        for t, pub in self.pubs.items():
            pub.publish(self.imu(j, t0=t0) if ifc.TYPES[t].endswith("Imu") else self.js(j, j, t0))


def _start_recorder(tmp_path, **params):
    g = Graph([NodeSpec("flexjoint_ilc", "recorder_node", {"stop_timeout_s": 30.0, **params})], tmp_path / "logs")
    return g.start()


def _wait_idle(probe, g):
    probe.wait(lambda: probe.diag.get(REC, {}).get("state") in ("idle", "closed"), 40, "recorder up")
    g.check_alive()


MALFORMED_META = ["{oops", "[1, 2]", '"hello"', "null", "17",
                  json.dumps({"schema_version": 1, "iteration_k": 0, "Ts": 1e-3, "N_s": 10, "bag_path": "/tmp/x"}),
                  json.dumps({"schema_version": 1, "iteration_k": 0, "t0_ns": "abc", "Ts": 1e-3, "N_s": 10, "bag_path": "x"}),
                  json.dumps({"schema_version": 1, "iteration_k": 0, "t0_ns": 0, "Ts": 0, "N_s": 10, "bag_path": "x"}),
                  '{"schema_version": 1, "iteration_k": 0, "t0_ns": 0, "Ts": NaN, "N_s": 10, "bag_path": "x"}',
                  json.dumps({"schema_version": 1, "iteration_k": 0, "t0_ns": 0, "Ts": 1e-3, "N_s": -5, "bag_path": "x"}),
                  json.dumps({"schema_version": 1, "iteration_k": 0, "t0_ns": 0, "Ts": 1e-3, "N_s": 10, "bag_path": 5}),
                  json.dumps({"schema_version": 1, "iteration_k": 0, "t0_ns": 0, "Ts": 1e-3, "N_s": 10, "bag_path": "x",
                              "extra_topics": {"vision/tcp": "nope/msg/Nothing"}}),
                  json.dumps({"schema_version": 1, "iteration_k": 0, "t0_ns": 0, "Ts": 1e-3, "N_s": 10, "bag_path": "x",
                              "sample_topics": "joint_states"})]


def test_recorder_node_survives_malformed_metadata_bad_stamps_and_garbage(tmp_path):
    """Rows: 11 malformed ilc/iteration_meta (6 crashed the recorder, 3 nonsense accepted); a
    negative stamp on bias or diagnostics (OverflowError, the close failed too); one sample stamped
    ahead (300 of 500 dropped). The node stays up, refuses each meta with its reason, and records
    the next valid iteration completely, bias included (issue 12: one bias short in 3 of 4 bags)."""
    g = _start_recorder(tmp_path)
    probe = Probe("attacker")
    try:
        topics = [ifc.JOINT_STATES, ifc.LOAD_ESTIMATE]
        feed = Feeder(probe, topics + [ifc.ESTIMATOR_BIAS])
        diag_pub = probe.publisher(ifc.DIAGNOSTICS, __import__("diagnostic_msgs.msg", fromlist=["x"]).DiagnosticArray,
                                   qos_recorded(50))
        _wait_idle(probe, g)
        for i, text in enumerate(MALFORMED_META):
            feed.meta.publish(String(data=text))
            probe.wait(lambda: probe.count(REC, "bad_meta") >= i + 1, 20, f"meta {i} refused")
        assert probe.count(REC, "bad_meta") == len(MALFORMED_META)
        assert not any(tmp_path.glob("x*")) and not Path("x").exists()
        bag, N_s = tmp_path / "iter_000", 500
        feed.trajectories(N_s)
        feed.meta.publish(String(data=json.dumps(_meta(bag, N_s, topics))))
        probe.wait(lambda: probe.diag.get(REC, {}).get("state") == "recording", 20, "recording")
        from diagnostic_msgs.msg import DiagnosticArray
        for j in range(N_s):
            feed.sample(j)
            if j == 100:
                feed.pubs[ifc.JOINT_STATES].publish(feed.js(400, -1.0))           # one sample stamped ahead
                feed.pubs[ifc.ESTIMATOR_BIAS].publish(feed.imu(j, sec=-7))        # negative stamps
                d = DiagnosticArray()
                d.header.stamp.sec = -3
                diag_pub.publish(d)
                feed.pubs[ifc.JOINT_STATES].publish(b"\x00\x01\x00")             # garbage bytes
            if j % 50 == 0:
                probe.spin_for(0.01)
        probe.wait(lambda: probe.diag.get(REC, {}).get("state") == "closed", 30, "bag closed")
        g.check_alive()                                                            # never died
        st = probe.diag[REC]
        assert st["complete"] == "true", st
        assert probe.count(REC, "handler_error.stream") == 0 and probe.count(REC, "close_failed") == 0
        with AnyReader([bag], default_typestore=TYPESTORE) as r:
            n = {c.topic: c.msgcount for c in r.connections}
            js = [c for c in r.connections if c.topic == "/" + ifc.JOINT_STATES]
            pos = [r.deserialize(raw, c.msgtype).position[0] for c, _, raw in r.messages(connections=js)]
        assert pos == list(range(N_s))                                         # all 500, each its own sample
        assert n["/" + ifc.ESTIMATOR_BIAS] == N_s and n["/" + ifc.LOAD_ESTIMATE] == N_s
        with open(next(bag.glob("*.mcap")), "rb") as f:
            assert sum(1 for _ in make_reader(f).iter_messages(topics=["/" + ifc.JOINT_STATES])) == N_s
        s = read_iteration(bag, streams=topics).summary
        assert s["conflicts"] == {ifc.JOINT_STATES: [400]} and s["dropped"]["bad_stamp"][ifc.ESTIMATOR_BIAS] == 1
        assert s["dropped"]["bad_stamp"][ifc.JOINT_STATES] == 1
    finally:
        probe.close()
        g.stop()


def _kill_once(tmp_path, k, rng, probe, feed, topics):
    g = _start_recorder(tmp_path / f"run{k}")
    try:
        _wait_idle(probe, g)
        bag, N_s, t0 = tmp_path / f"iter_{k:03d}", 20000, T0 + k * 100 * 10**9     # each iteration its own window
        feed.trajectories(N_s, t0)
        feed.meta.publish(String(data=json.dumps(_meta(bag, N_s, topics, k, t0))))
        probe.wait(lambda: probe.diag.get(REC, {}).get("state") == "recording"
                   and probe.diag[REC].get("iteration_k") == str(k), 20, "recording")
        kill_at = time.monotonic() + rng.uniform(1.5, 3.5)
        sent, j, killed = [], 0, None
        while killed is None or time.monotonic() < killed + 0.2:
            feed.sample(j, t0)
            sent.append(time.monotonic())
            j += 1
            if killed is None and time.monotonic() >= kill_at:
                os.killpg(g.procs[0][1].pid, signal.SIGKILL)
                killed = time.monotonic()
            time.sleep(0.004)     # ~200 samples/s: a recorder starved by other jobs still keeps up
        g.procs[0][1].wait(10)
    finally:
        g.stop()
    due = sum(1 for t in sent if t <= killed - 0.2)                  # samples sent up to 0.2 s before the kill
    recover_bag(bag, TYPESTORE)
    with AnyReader([bag], default_typestore=TYPESTORE) as r:
        by_rosbags = {c.topic: c.msgcount for c in r.connections}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        by_mcap = {}
        for _s, ch, _m in make_reader(f).iter_messages():
            by_mcap[ch.topic] = by_mcap.get(ch.topic, 0) + 1
    return due, {t: (by_rosbags.get("/" + t, 0), by_mcap.get("/" + t, 0)) for t in topics}, j


def test_sigkill_mid_recording_leaves_a_recoverable_bag(tmp_path):
    """Row: recorder SIGKILL mid-iteration -> no metadata.yaml, no footer, the iteration lost.
    A kill at a random moment (bench/bench_recorder_kill.py does ten on the full graph): after
    `recover`, rosbags and mcap's default reader hold >= 95 % of the samples sent up to 0.2 s
    before the kill, on every stream."""
    probe = Probe("feeder")
    rng = random.Random(os.getpid())
    try:
        topics = [ifc.JOINT_STATES, ifc.LOAD_ENCODER, ifc.COMMAND]
        feed = Feeder(probe, topics)
        for k in range(1):
            due, got, sent = _kill_once(tmp_path, k, rng, probe, feed, topics)
            print(f"kill {k}: {due} samples due ({sent} sent), recovered (rosbags, mcap) {got}")
            assert due >= 150, due
            for t, (a, b) in got.items():
                assert a == b and a >= 0.95 * due, (k, t, a, b, due)
    finally:
        probe.close()
