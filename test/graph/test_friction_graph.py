"""Friction compensation on the live graph: the hybrid (KKF-AG inside the controller) in lockstep
gives the in-process runner's commands; bad input with the hybrid on gives safe torque."""
import math

import numpy as np
import pytest
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from flexjoint_control.ch6 import Ch6Runner, Ch6Setup, box_stroke
from flexjoint_control.friction import SNAPSHOT_FIELDS, FrictionConfig
from flexjoint_ilc.campaign import joint_trajectory_msg
from flexjoint_ilc.launch import Graph, NodeSpec
from flexjoint_sim import interfaces as ifc
from flexjoint_sim.rosutil import ns_from_stamp, qos_latched, qos_recorded, stamp_from_ns

from probe import Probe

pytestmark = pytest.mark.graph

Ts = 1e-3
EX_S = 0.9          # one short execution: +0.02 rad and back, 12 rad/s motor speed
N_EX = 3            # q1 (injection + r_l law) in the third execution
HYB = dict(execution_length_s=EX_S, delta_low=0.05, delta_high=20.0)


def short_plan() -> np.ndarray:
    t = np.arange(int(round(EX_S / Ts))) * Ts
    x = box_stroke(t - 0.05, 0.02, 0.15, 1.0, 20.0, 400.0) + box_stroke(t - 0.45, -0.02, 0.15, 1.0, 20.0, 400.0)
    return np.tile(x[0], N_EX)


@pytest.fixture
def probe():
    p = Probe()
    yield p
    p.close()


def test_hybrid_lockstep_graph_equals_in_process(tmp_path, probe):
    q = short_plan()
    n = q.size
    ctrl_params = {"use_sim_time": True, "friction_compensation": "hybrid", "feedforward": "ch6", **HYB}
    nodes = [NodeSpec("flexjoint_sim", "plant_node", {"mode": "lockstep", "noise_seed": 0, "run_steps": n}),
             NodeSpec("flexjoint_control", "controller_node", ctrl_params)]
    with Graph(nodes, tmp_path) as g:
        probe.listen(ifc.COMMAND, JointState)
        probe.listen(ifc.FRICTION_ESTIMATE, JointState)
        plan_pub = probe.publisher(ifc.PLAN, JointTrajectory, qos_latched())
        reset, run = probe.client(Trigger, ifc.PLANT_RESET), probe.client(SetBool, ifc.PLANT_RUN)
        probe.wait(lambda: "/plant" in probe.diag and "/controller" in probe.diag, what="nodes", timeout=Probe.LIVENESS_S)
        t0 = int(__import__("json").loads(probe.call(reset, Trigger.Request()).message)["t_ns"])
        plan_pub.publish(joint_trajectory_msg(q[:, None], None, ["joint1"], Ts, t0))
        probe.wait(lambda: probe.diag.get("/controller", {}).get("plan_points") == str(n), what="plan armed")
        assert probe.call(run, SetBool.Request(data=True)).success
        probe.wait(lambda: probe.diag.get("/plant", {}).get("state") == "paused"
                   and probe.diag["/plant"].get("steps_in_run") == str(n), timeout=Probe.LIVENESS_S, what="run to finish")
        probe.wait(lambda: len(probe.inbox[ifc.FRICTION_ESTIMATE]) >= n
                   and probe.diag["/controller"].get("executions") == str(N_EX), what="friction estimates")
        g.check_alive()
        diag = dict(probe.diag["/controller"])
    cmds = {}
    for m in probe.inbox[ifc.COMMAND]:      # first answer per stamp (the stale watchdog repeats the last stamp)
        cmds.setdefault(ns_from_stamp(m.header.stamp), m.effort[0])
    u_graph = np.array([cmds[t0 + j * 1_000_000] for j in range(n)])
    est = {ns_from_stamp(m.header.stamp): m for m in probe.inbox[ifc.FRICTION_ESTIMATE]}
    last = est[t0 + (n - 1) * 1_000_000]
    assert list(last.name) == [f"joint1/{f}" for f in SNAPSHOT_FIELDS]
    fe = dict(zip(SNAPSHOT_FIELDS, last.position))

    r = Ch6Runner(Ch6Setup(FrictionConfig(compensation="hybrid", **HYB), q_ld=q, execution_length_s=EX_S,
                           load_angle_source="kkf")).run()
    assert r["states"] == [0, 0, 1]
    assert int(diag.get("count.load_update_late", 0)) == 0
    assert diag.get("supervisor_state") == "q1" and diag.get("executions") == str(N_EX)
    # the r_l law ran (in q1, from the in-controller KKF) and the graph did exactly what the runner did
    assert r["log"]["r_l"][-1] < 80.0 and fe["r_l"] == pytest.approx(r["log"]["r_l"][-1], rel=1e-9, abs=1e-12)
    assert fe["k1"] == pytest.approx(r["log"]["k1"][-1], rel=1e-12)
    assert np.max(np.abs(u_graph - r["log"]["u"])) < 1e-9


def test_hybrid_controller_bad_input_gives_safe_torque(tmp_path, probe):
    params = {"friction_compensation": "hybrid", "state_timeout_s": 0.2, "safe_torque": 0.0}
    with Graph([NodeSpec("flexjoint_control", "controller_node", params)], tmp_path) as g:
        probe.listen(ifc.COMMAND, JointState)
        probe.listen(ifc.FRICTION_ESTIMATE, JointState)
        q = qos_recorded()      # transient-local, as the plant's writers (launch.lockstep_qos)
        states = probe.publisher(ifc.JOINT_STATES, JointState, q)
        imu1, imu2 = probe.publisher(ifc.LOAD_IMU_1, Imu, q), probe.publisher(ifc.LOAD_IMU_2, Imu, q)
        plan = probe.publisher(ifc.PLAN, JointTrajectory, qos_latched())
        probe.wait(lambda: "/controller" in probe.diag and states.get_subscription_count() > 0
                   and imu1.get_subscription_count() > 0, what="controller")
        plan.publish(joint_trajectory_msg(np.zeros((50, 1)), None, ["joint1"], Ts, 0))
        probe.wait(lambda: probe.diag.get("/controller", {}).get("plan_points") == "50", what="plan armed")

        def sample(j, pos=0.0, acc=0.0):
            """One sample, then wait for its answer: a driver's pace (the controller answers
            only the newest state, so a burst would be answered in part)."""
            m = JointState(name=["joint1"], position=[pos], velocity=[0.0])
            a, b = Imu(), Imu()
            m.header.stamp = a.header.stamp = b.header.stamp = stamp_from_ns(j * 1_000_000)
            a.linear_acceleration.x, b.linear_acceleration.x = acc, 0.0
            imu1.publish(a)
            imu2.publish(b)
            n = len(probe.inbox[ifc.COMMAND])
            states.publish(m)
            probe.wait(lambda: len(probe.inbox[ifc.COMMAND]) > n, what=f"answer to sample {j}")

        for j in range(5):
            sample(j)
        sample(5, acc=math.nan)                                   # NaN accelerometer: KKF skips it
        sample(6, pos=math.nan)                                   # NaN encoder: safe torque
        for j in range(7, 12):
            sample(j)
        probe.wait(lambda: len(probe.inbox[ifc.COMMAND]) >= 12, what="commands")
        cmd = {ns_from_stamp(m.header.stamp): m.effort[0] for m in probe.inbox[ifc.COMMAND]}
        assert cmd[6_000_000] == 0.0
        probe.wait(lambda: probe.count("/controller", "bad_state_nonfinite") >= 1
                   and probe.count("/controller", "bad_load_sample") >= 1, what="diagnostics")
        assert all(math.isfinite(v) for m in probe.inbox[ifc.FRICTION_ESTIMATE] for v in m.position)
        n = len(probe.inbox[ifc.COMMAND])
        probe.wait(lambda: probe.count("/controller", "state_stale") >= 1, timeout=Probe.LIVENESS_S, what="stale diagnostic")
        probe.spin_for(0.3)
        assert len(probe.inbox[ifc.COMMAND]) > n and list(probe.inbox[ifc.COMMAND][-1].effort) == [0.0]
        g.check_alive()
