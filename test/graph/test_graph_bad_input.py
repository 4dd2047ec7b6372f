"""Bad input on the live graph: clear diagnostic, no crash, no motion from garbage, safe torque."""
import math

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from flexjoint_ilc.launch import Graph, NodeSpec
from flexjoint_sim import interfaces as ifc
from flexjoint_sim.rosutil import ns_from_stamp, qos_latched, qos_recorded, stamp_from_ns

from probe import Probe

pytestmark = pytest.mark.graph


@pytest.fixture
def probe():
    p = Probe()
    yield p
    p.close()


def js(stamp_ns, pos, vel, eff=None, names=("joint1",)):
    m = JointState(name=list(names), position=list(pos), velocity=list(vel), effort=list(eff or []))
    m.header.stamp = stamp_from_ns(stamp_ns)
    return m


def test_plant_rejects_bad_commands_and_never_hangs(tmp_path, probe):
    with Graph([NodeSpec("flexjoint_sim", "plant_node", {"lockstep_timeout_s": 0.5})], tmp_path) as g:
        probe.listen(ifc.DIAGNOSTICS, DiagnosticArray)
        probe.listen(ifc.JOINT_STATES, JointState)
        probe.listen(ifc.GROUND_TRUTH, JointState)
        cmd = probe.publisher(ifc.COMMAND, JointState)
        probe.wait(lambda: "/plant" in probe.diag, what="plant diagnostics")
        assert probe.call(probe.client(SetBool, ifc.PLANT_RUN), SetBool.Request(data=True)).success
        probe.wait(lambda: len(probe.inbox[ifc.JOINT_STATES]) >= 1, what="first sample")
        t0 = ns_from_stamp(probe.inbox[ifc.JOINT_STATES][0].header.stamp)
        cmd.publish(js(t0, [], [], [math.nan]))                       # NaN torque
        cmd.publish(js(t0, [], [], [1.0, 2.0]))                       # wrong length
        cmd.publish(js(t0, [], [], [3.0], names=("elbow",)))          # wrong joint
        probe.wait(lambda: probe.count("/plant", "bad_command_nonfinite") >= 1
                   and probe.count("/plant", "bad_command_length") >= 1
                   and probe.count("/plant", "bad_command_names") >= 1, what="rejection diagnostics")
        # no valid command: after the lockstep timeout the plant steps with safe torque (never hangs)
        probe.wait(lambda: len(probe.inbox[ifc.JOINT_STATES]) >= 3, timeout=Probe.LIVENESS_S, what="plant to continue")
        assert probe.count("/plant", "lockstep_timeout") >= 1
        assert "safe torque" in probe.diag["/plant"]["_message"] or probe.count("/plant", "lockstep_timeout") >= 1
        truth = [m.position[0] for m in probe.inbox[ifc.GROUND_TRUTH]]
        assert max(abs(x) for x in truth) < 1e-9                      # no motion from garbage
        # every diagnostic, the timeout's ERROR included, is stamped with sim time (not the wall
        # clock: a wall stamp in a bag of sim-time samples makes the bag "last" 57 years)
        t_now = ns_from_stamp(probe.inbox[ifc.JOINT_STATES][-1].header.stamp)
        plant_stamps = [ns_from_stamp(a.header.stamp) for a in probe.inbox[ifc.DIAGNOSTICS]
                        if any(st.name == "/plant" for st in a.status)]
        assert plant_stamps and max(plant_stamps) <= t_now + 10**9, (plant_stamps[-3:], t_now)
        # a valid answer is applied as sent (the next sample reports it as the applied torque),
        # not replaced by the safe torque: no wall-time bound, the check holds under any load
        # (a few tries: under load the answer may come after the 0.5 s timeout stepped on)
        for _ in range(5):
            n_before = len(probe.inbox[ifc.JOINT_STATES])
            t_now = ns_from_stamp(probe.inbox[ifc.JOINT_STATES][-1].header.stamp)
            cmd.publish(js(t_now, [], [], [1e-3]))
            probe.wait(lambda: len(probe.inbox[ifc.JOINT_STATES]) > n_before, timeout=Probe.LIVENESS_S, what="next sample")
            nxt = probe.inbox[ifc.JOINT_STATES][n_before]
            assert ns_from_stamp(nxt.header.stamp) == t_now + 1_000_000, nxt
            if list(nxt.effort) == [1e-3]:
                break
        assert list(nxt.effort) == [1e-3], "a valid command was never applied"
        g.check_alive()


def test_controller_safe_torque_on_bad_state_stale_state_and_bad_plan(tmp_path, probe):
    with Graph([NodeSpec("flexjoint_control", "controller_node", {"state_timeout_s": 0.2})], tmp_path) as g:
        probe.listen(ifc.COMMAND, JointState)
        states = probe.publisher(ifc.JOINT_STATES, JointState, qos_recorded())   # transient-local, as the plant's (launch.lockstep_qos)
        plan = probe.publisher(ifc.PLAN, JointTrajectory, qos_latched())
        probe.wait(lambda: "/controller" in probe.diag and states.get_subscription_count() > 0, what="controller")
        # a plan for another robot is rejected, nothing is armed
        bad = JointTrajectory(joint_names=["shoulder"])
        bad.points = [JointTrajectoryPoint(positions=[0.0], time_from_start=Duration(nanosec=j * 1_000_000)) for j in range(10)]
        plan.publish(bad)
        probe.wait(lambda: probe.count("/controller", "bad_plan") >= 1, what="plan rejection")
        assert "joint names" in probe.diag["/controller"]["_message"]
        assert probe.diag["/controller"]["plan_points"] == "0"
        # NaN state -> safe (zero) torque answering that very sample
        states.publish(js(5_000_000, [math.nan], [0.0]))
        probe.wait(lambda: len(probe.inbox[ifc.COMMAND]) >= 1, what="safe command")
        c = probe.inbox[ifc.COMMAND][-1]
        assert ns_from_stamp(c.header.stamp) == 5_000_000 and list(c.effort) == [0.0]
        assert probe.count("/controller", "bad_state_nonfinite") >= 1
        # wrong joint count -> safe torque too
        states.publish(js(6_000_000, [0.0, 0.0], [0.0, 0.0]))
        probe.wait(lambda: probe.count("/controller", "bad_state_length") >= 1, what="length diagnostic")
        # valid states: without a plan the controller holds the first position (pushes back when
        # the joint is moved away), then the states stop
        # (the controller answers only the newest state: the first one it holds is answered alone)
        states.publish(js(7_000_000, [0.0], [0.0]))
        probe.wait(lambda: any(ns_from_stamp(m.header.stamp) == 7_000_000 for m in probe.inbox[ifc.COMMAND]),
                   what="first valid state answered")
        for j in range(8, 57):
            states.publish(js(j * 1_000_000, [0.0 if j < 20 else 0.01], [0.0]))
        probe.wait(lambda: any(abs(m.effort[0]) > 1e-3 for m in probe.inbox[ifc.COMMAND]), what="hold torque")
        n = len(probe.inbox[ifc.COMMAND])
        probe.wait(lambda: probe.count("/controller", "state_stale") >= 1, timeout=Probe.LIVENESS_S, what="stale diagnostic")
        probe.spin_for(0.3)
        assert list(probe.inbox[ifc.COMMAND][-1].effort) == [0.0] and len(probe.inbox[ifc.COMMAND]) > n
        g.check_alive()


def test_estimator_skips_nan_and_resets_on_time_jump(tmp_path, probe):
    with Graph([NodeSpec("flexjoint_estimation", "estimator_node")], tmp_path) as g:
        probe.listen(ifc.LOAD_ESTIMATE, JointState)
        pjs = probe.publisher(ifc.JOINT_STATES, JointState)
        p1, p2 = probe.publisher(ifc.LOAD_IMU_1, Imu), probe.publisher(ifc.LOAD_IMU_2, Imu)
        probe.wait(lambda: "/estimator" in probe.diag and pjs.get_subscription_count() > 0, what="estimator")

        def sample(t_ns, acc=0.0):
            a, b = Imu(), Imu()
            a.header.stamp = b.header.stamp = stamp_from_ns(t_ns)
            a.linear_acceleration.x, b.linear_acceleration.x = acc, 0.0
            pjs.publish(js(t_ns, [0.0], [0.0]))
            p1.publish(a)
            p2.publish(b)

        for j in range(1, 21):
            sample(10**9 + j * 1_000_000)
        sample(10**9 + 21 * 1_000_000, acc=math.nan)                 # NaN accelerometer
        for j in range(22, 40):
            sample(10**9 + j * 1_000_000)
        probe.wait(lambda: len(probe.inbox[ifc.LOAD_ESTIMATE]) >= 38, what="estimates")
        assert probe.count("/estimator", "nonfinite_sample") == 1
        assert all(np.isfinite(m.position[0]) for m in probe.inbox[ifc.LOAD_ESTIMATE])
        sample(1_000_000)                                              # restart: time jumps back 1 s
        probe.wait(lambda: probe.count("/estimator", "time_backwards") >= 1, what="time jump diagnostic")
        probe.wait(lambda: len(probe.inbox[ifc.LOAD_ESTIMATE]) >= 39, what="estimate after re-init")
        g.check_alive()
