"""estimator_node robot:=fanuc_m16ib over DDS with bad input (issue 15 item 6; "Bad input is part of the
feature"): the installed node in its own process, fed by a test publisher with a simulated arm record
(FlexibleArm, fixed seed) on joint_states + ee/imu, with a NaN sample, IMU samples missing, an IMU
sample in the wrong frame, a joint_states sample without one of the joints, and five samples lost.
The node must stay up, count each kind on /diagnostics, predict across the lost samples, and publish
exactly what the ROS-free core (arm.stream.ArmStream) gives for the same messages, here in process.
Every time in an assertion is a stamp; the waits are liveness bounds only.
"""
import numpy as np
import pytest
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, JointState

from flexjoint_estimation.arm.model import ArmKinematics, StageANominal
from flexjoint_estimation.arm.stream import ArmStream, ArmStreamSettings
from flexjoint_ilc.launch import Graph, NodeSpec
from flexjoint_sim import interfaces as ifc
from flexjoint_sim.fanuc import FlexibleArm, load_config
from flexjoint_sim.rosutil import ns_from_stamp, stamp_from_ns

from probe import Probe

pytestmark = pytest.mark.graph

NODE = "/estimator"
DT = 1_000_000
T0 = 3 * 10**9
STEPS = 400
NAN_AT, IMU_MISSING, WRONG_FRAME, BAD_NAMES, LOST = 120, (150, 151), 200, 250, range(300, 305)


@pytest.fixture(scope="module")
def record():
    cfg = load_config()
    arm = FlexibleArm(cfg, seed=13)
    m = arm.reset()
    tau0 = arm.gravity_hold_torque()
    rows = []
    for k in range(STEPS):
        rows.append((m.q_m_load, m.dq_m_load, m.tau_m, m.imu_gyro, m.imu_accel))
        m = arm.step(tau0 + min(1.0, k / 100) * 0.05 * np.sin(2 * np.pi * 2e-3 * k + np.arange(6))
                     * np.array(cfg.limits.tau_max))
    return cfg, [np.array(c) for c in zip(*rows)]


def _messages(cfg, cols):
    """(stamp, kind, message) in publishing order, the faults included; and what the core is fed."""
    names = list(cfg.joint_names)
    pos, vel, eff, gyr, acc = cols
    out = []
    for k in range(STEPS):
        if k in LOST:
            continue
        t = T0 + k * DT
        p = pos[k].copy()
        if k == NAN_AT:
            p[3] = np.nan
        js = JointState(name=names[:5] if k == BAD_NAMES else names, position=p[:5] if k == BAD_NAMES else p,
                        velocity=vel[k][:5] if k == BAD_NAMES else vel[k],
                        effort=eff[k][:5] if k == BAD_NAMES else eff[k])
        js.header.stamp = stamp_from_ns(t)
        out.append(("js", js))
        if k in IMU_MISSING:
            continue
        imu = Imu()
        imu.header.stamp = stamp_from_ns(t)
        imu.header.frame_id = "tool_flange" if k == WRONG_FRAME else "ee_imu"
        imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = map(float, gyr[k])
        imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = map(float, acc[k])
        out.append(("imu", imu))
    return out


def test_bad_input_on_the_graph(record, tmp_path):
    cfg, cols = record
    msgs = _messages(cfg, cols)
    probe = Probe("arm_estimator_probe")
    try:
        with Graph([NodeSpec("flexjoint_estimation", "estimator_node", {"robot": "fanuc_m16ib"})], tmp_path) as g:
            probe.listen(ifc.LOAD_ESTIMATE, JointState)
            probe.listen(ifc.ARM_ESTIMATE_TCP, Odometry)
            pj, pi = probe.publisher(ifc.JOINT_STATES, JointState), probe.publisher(ifc.EE_IMU, Imu)
            probe.wait(lambda: NODE in probe.diag and pj.get_subscription_count() > 0
                       and pi.get_subscription_count() > 0, what="estimator up")
            est = probe.inbox[ifc.LOAD_ESTIMATE]
            for i, (kind, m) in enumerate(msgs):
                (pj if kind == "js" else pi).publish(m)
                if i % 50 == 0:                  # bounded lead over the node (its queue never overflows)
                    probe.ex.spin_once(timeout_sec=0.0)
                    k = (ns_from_stamp(m.header.stamp) - T0) // DT
                    if k > 150:
                        probe.wait(lambda: est and ns_from_stamp(est[-1].header.stamp) >= T0 + (k - 100) * DT,
                                   what=f"estimates up to step {k - 100}")
            end = T0 + (STEPS - 1) * DT
            tcp = probe.inbox[ifc.ARM_ESTIMATE_TCP]
            # each topic's last message (they arrive independently)
            probe.wait(lambda: est and ns_from_stamp(est[-1].header.stamp) >= end, what="the last estimate")
            probe.wait(lambda: tcp and ns_from_stamp(tcp[-1].header.stamp) >= end, what="the last TCP estimate")
            probe.wait(lambda: int(probe.diag.get(NODE, {}).get("samples", -1)) == len(est),
                       what="diagnostics of the whole run")
            g.check_alive()
            d = dict(probe.diag[NODE])
    finally:
        probe.close()
    # the same messages through the core, as the node converts them
    core = ArmStream(ArmStreamSettings(), StageANominal.from_config(cfg), ArmKinematics(cfg))
    ref = []
    for kind, m in msgs:
        t = ns_from_stamp(m.header.stamp)
        if kind == "js":
            ref += core.joint_state(t, m.name, m.position, m.velocity, m.effort)
        elif m.header.frame_id == "ee_imu":
            w, f = m.angular_velocity, m.linear_acceleration
            ref += core.imu(t, (w.x, w.y, w.z), (f.x, f.y, f.z))
    k_node = [(ns_from_stamp(m.header.stamp) - T0) // DT for m in est]
    k_ref = [(o.t_ns - T0) // DT for o in ref]
    assert k_node == k_ref
    # no estimate for the refused (NaN, bad names) and lost samples; the IMU-less ones ran held
    assert not {NAN_AT, BAD_NAMES, *LOST} & set(k_node) and {*IMU_MISSING, WRONG_FRAME} <= set(k_node)
    np.testing.assert_array_equal(np.array([m.position for m in est]), np.array([o.q for o in ref]))
    np.testing.assert_array_equal(np.array([[m.pose.pose.position.x, m.pose.pose.position.y,
                                             m.pose.pose.position.z] for m in tcp]), np.array([o.p for o in ref]))
    assert np.isfinite(np.array([m.position for m in est])).all()
    # diagnostics: every kind counted, and the core's counters
    for kind in ("nonfinite_sample", "bad_joint_names", "imu_missing", "imu_wrong_frame", "lost_samples"):
        assert int(d.get(f"count.{kind}", 0)) >= 1, (kind, d)
    # lost: the 5 dropped + the NaN and bad-name samples, each predicted across from its neighbours
    assert int(d["lost"]) == core.counts["lost"] == 7 and int(d["refused"]) == 2, d
    assert int(d["imu_held"]) == 3 and d["rate_hz"] == "1000"
