"""Estimator node on the graph: bad input is reported by kind, the node keeps estimating.

One node (KKF-AG, gyro on its own topic `load/gyro` that never publishes): missing gyro topic ->
fallback to KKF-A; then a NaN sample, a wrong joint name, a plant reset (encoder jump while time
runs on) and a time jump backwards. After each: the diagnostic names it, estimates keep coming.
"""
import math

import pytest
from sensor_msgs.msg import Imu, JointState

from flexjoint_ilc.launch import Graph, NodeSpec
from flexjoint_sim import interfaces as ifc
from flexjoint_sim.rosutil import stamp_from_ns

from probe import Probe

pytestmark = pytest.mark.graph


def test_estimator_bad_input_missing_gyro_nan_wrong_joint_reset_time_jump(tmp_path):
    probe = Probe("est_bad_probe")
    params = {"gyro_topic": "load/gyro", "missing_after_s": 0.05, "max_wait_s": 0.05, "debug_every": 1}
    try:
        with Graph([NodeSpec("flexjoint_estimation", "estimator_node", params)], tmp_path) as g:
            probe.listen(ifc.LOAD_ESTIMATE, JointState)
            probe.listen(ifc.ESTIMATOR_DEBUG, JointState)
            pjs = probe.publisher(ifc.JOINT_STATES, JointState)
            p1, p2 = probe.publisher(ifc.LOAD_IMU_1, Imu), probe.publisher(ifc.LOAD_IMU_2, Imu)
            probe.wait(lambda: "/estimator" in probe.diag and pjs.get_subscription_count() > 0
                       and p2.get_subscription_count() > 0, what="estimator")
            est = probe.inbox[ifc.LOAD_ESTIMATE]

            def sample(j, pos=0.0, acc=0.0, name="joint1", t0=10**9):
                t = t0 + j * 1_000_000
                a, b = Imu(), Imu()
                a.header.stamp = b.header.stamp = stamp_from_ns(t)
                a.linear_acceleration.x, b.linear_acceleration.x = acc + 9.81, acc - 9.81
                m = JointState(name=[name], position=[pos], velocity=[0.0])
                m.header.stamp = stamp_from_ns(t)
                pjs.publish(m)
                p1.publish(a)
                p2.publish(b)

            for j in range(150):                          # the gyro topic never publishes
                sample(j)
            probe.wait(lambda: len(est) >= 148, what="estimates without the gyro")
            assert probe.count("/estimator", "stream_missing") >= 1
            assert probe.count("/estimator", "filter_fallback") >= 1
            probe.wait(lambda: probe.inbox[ifc.ESTIMATOR_DEBUG][-1].header.frame_id == "kkf_a",
                       what="debug output naming the fallback filter")
            n = len(est)
            sample(150, acc=math.nan)                     # NaN accelerometer: coasted
            sample(151, name="elbow")                     # wrong joint: skipped
            for j in range(152, 170):
                sample(j)
            probe.wait(lambda: len(est) >= n + 19, what="estimates after NaN / wrong joint")
            assert probe.count("/estimator", "nonfinite_sample") >= 1
            probe.wait(lambda: probe.count("/estimator", "bad_joint_names") >= 1, what="joint diag")
            assert "elbow" in "".join(str(v) for v in probe.diag["/estimator"].values()) or \
                probe.count("/estimator", "bad_joint_names") == 1
            stamps = [m.header.stamp.nanosec for m in est]
            assert (10**9 + 151 * 1_000_000) % 10**9 not in stamps     # no estimate for it
            assert all(math.isfinite(m.position[0]) for m in est)
            n = len(est)
            for j in range(170, 200):                     # plant reset: encoder at 0.4 rad, time runs on
                sample(j, pos=0.4)
            probe.wait(lambda: probe.count("/estimator", "state_jump") >= 1, what="state_jump")
            probe.wait(lambda: len(est) >= n + 30 and abs(est[-1].position[0] - 0.4) < 1e-3,
                       what="re-initialised estimate")
            n = len(est)
            for j in range(80):                           # restart: time jumps 1 s back
                sample(j, t0=10**8)                       # (the gyro is waited for again: 50 ms)
            probe.wait(lambda: probe.count("/estimator", "time_backwards") >= 1, what="time jump diag")
            probe.wait(lambda: len(est) >= n + 25, what="estimates after the time jump")
            assert est[-1].header.stamp.sec == 0
            g.check_alive()
    finally:
        probe.close()
