"""Issue 11 §6 / issue 12 §3-4 on the real-time loop, with the nodes built in process (fast,
deterministic: the handlers are called directly, no timing involved).
Rows: "duplicated state stamp -> controller: the integrator steps twice", "controller under load:
a queue of up to 100 stale states", "driver at 250 Hz into the controller", "state stream stops"
(defaults), "plant/run false+true back-to-back (realtime): a second stepping thread", "realtime
mode under load: nothing latches a fault", joints by name on the plant's command input.
"""
import threading
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from flexjoint_control.controller_node import SPECS as CTRL_SPECS
from flexjoint_control.controller_node import ControllerNode
from flexjoint_control.stategate import DUPLICATE, FRESH, RESTART, STALE, StateGate
from flexjoint_sim.jointmap import JointMapCache
from flexjoint_sim.plant_node import PlantNode
from flexjoint_sim.rosutil import stamp_from_ns

from _nodes import in_process

MS = 1_000_000


def state(t_ns, pos=0.0, names=("joint1",)):
    m = JointState(name=list(names), position=[pos] * len(names), velocity=[0.0] * len(names))
    m.header.stamp = stamp_from_ns(t_ns)
    return m


def recording(node):
    sent = []
    node._publish_cmd = lambda stamp, u: sent.append((stamp.sec * 10**9 + stamp.nanosec, [float(x) for x in u]))
    return sent


def test_duplicate_and_stale_states_answered_once():
    with in_process(ControllerNode) as n:
        sent = recording(n)
        n.on_state(state(1 * MS, 0.0))
        n.on_state(state(2 * MS, 1e-3))
        x_I = n.ctrl.x_I.copy()
        n.on_state(state(2 * MS, 1e-3))                   # the same sample again
        n.on_state(state(1 * MS, 0.0))                    # an old copy after a newer one
        assert [t for t, _ in sent] == [1 * MS, 2 * MS]
        assert np.array_equal(n.ctrl.x_I, x_I)            # the integrator stepped once
        assert n.diag.counts.get("duplicate_state") == 1 and n.diag.counts.get("stale_state") == 1
        n.on_state(state(3 * MS, 1e-3))
        assert sent[-1][0] == 3 * MS


def test_state_gate():
    g = StateGate(MS)
    assert [g.admit(t) for t in (5 * MS, 5 * MS, 4 * MS, 6 * MS)] == [FRESH, DUPLICATE, STALE, FRESH]
    assert g.admit(6 * MS - 600 * MS) == RESTART          # a source restarted 0.6 s back
    t = 0
    for k in range(1, 200):                                # 2 % lost cycles: still 1 kHz
        t += 2 * MS if k % 50 == 0 else MS
        g.admit(t)
    assert g.rate_ok() is True
    g.reset()
    t = 0
    for k in range(200):                                   # an overloaded controller took 1 in 3-5 ...
        t += (3 + k % 3) * MS if k % 20 else MS            # ... with a consecutive pair now and then
        g.admit(t)
    assert g.rate_ok() is True and g.period_ns == MS
    for slow in (4 * MS, MS // 2):                         # 250 Hz, 2 kHz
        g.reset()
        for k in range(40):
            g.admit(k * slow)
        assert g.period_ns == slow and g.rate_ok() is False


def test_driver_at_250_hz_refuses_the_plan():
    with in_process(ControllerNode) as n:
        sent = recording(n)
        plan = JointTrajectory(joint_names=["joint1"])
        plan.header.stamp = stamp_from_ns(0)
        plan.points = [JointTrajectoryPoint(positions=[0.8 * min(j, 500) / 500],
                                            time_from_start=Duration(sec=0, nanosec=j * MS)) for j in range(1000)]
        n.on_plan(plan)
        assert n.plan_t0_ns == 0
        for k in range(40):
            n.on_state(state(k * 4 * MS))                 # 250 Hz
        assert n.plan_t0_ns is None and n.diag.values["state"] == "refused"
        assert n.diag.counts.get("rate_mismatch", 0) >= 1
        assert sent[-1] == (39 * 4 * MS, [0.0])          # safe torque answering the state
        assert n.diag.values["state_period_ms"] == "4.0"


def test_state_timeout_default_and_watchdog_resolution():
    """Safe torque <= 20 ms after input loss needs a timeout of a few periods and a watchdog at
    least that fine (was 0.1 s and a 20 ms tick: 101-130 ms). The time itself: bench_safety.py."""
    assert CTRL_SPECS["state_timeout_s"].default <= 0.015
    with in_process(ControllerNode) as n:
        assert n._watchdog.timer_period_ns <= n.state_timeout * 1e9 / 2
        assert n.state_timeout + n._watchdog.timer_period_ns * 1e-9 <= 0.02
        subs = {s.topic_name: s for s in n.subscriptions}
        assert subs["/joint_states"].qos_profile.depth == 1          # no queue of stale states


def _rt_threads():
    return [t for t in threading.enumerate() if t.name == "plant-realtime" and t.is_alive()]


def test_plant_run_is_idempotent():
    with in_process(PlantNode, mode="realtime", fault_after_periods=0) as p:
        r = SetBool.Response()
        for _ in range(5):
            p.on_run(SetBool.Request(data=False), r)
            p.on_run(SetBool.Request(data=True), r)
            p.on_run(SetBool.Request(data=True), r)
        time.sleep(0.05)                                  # old threads wake up and leave
        assert len(_rt_threads()) == 1
        p.on_run(SetBool.Request(data=False), r)
        time.sleep(0.05)
        assert not _rt_threads()


def test_realtime_fault_latches_and_rearms():
    with in_process(PlantNode, mode="realtime", fault_after_periods=5) as p:
        r = SetBool.Response()
        p.on_run(SetBool.Request(data=True), r)           # no controller: every period is stale
        deadline = time.monotonic() + 5.0
        while not p.fault and time.monotonic() < deadline:
            time.sleep(0.005)
        assert p.fault and p.diag.level == "error" and p.diag.counts["fault_latched"] == 1
        assert p.diag.counts.get("command_stale", 0) == 4
        p.on_run(SetBool.Request(data=False), r)
        p.on_run(SetBool.Request(data=True), r)
        assert not r.success and "rearm" in r.message     # refused while latched
        p.on_rearm(Trigger.Request(), Trigger.Response())
        assert not p.fault
        p.on_run(SetBool.Request(data=True), r)
        assert r.success
        p.on_run(SetBool.Request(data=False), r)


def test_plant_takes_commands_by_name():
    with in_process(PlantNode) as p:
        ok = JointState(name=["other", "joint1"], effort=[9.0, 0.25])
        assert p._validate(ok).tolist() == [0.25]
        for bad, kind in ((JointState(name=["other"], effort=[1.0]), "bad_command_names"),
                          (JointState(effort=[1.0]), "bad_command_names"),
                          (JointState(name=["joint1", "joint1"], effort=[1.0, 2.0]), "bad_command_names"),
                          (JointState(name=["joint1"], effort=[1.0, 2.0]), "bad_command_length")):
            assert p._validate(bad) is None
            assert p.diag.counts.get(kind, 0) >= 1


def test_joint_map_built_once_per_layout():
    c = JointMapCache(("elbow",))
    m = c.get(("shoulder", "elbow", "wrist"))
    assert c.get(("shoulder", "elbow", "wrist")) is m
    assert m.take([1.0, 2.0, 3.0]).tolist() == [2.0]
    assert c.get(("wrist", "elbow")).take([5.0, 6.0]).tolist() == [6.0]
    assert c.get(("shoulder",)).missing == ("elbow",)
    with pytest.raises(ValueError, match="values for 3"):
        m.take([1.0])


def test_every_entity_qos_overridable_and_sensor_inputs_best_effort():
    """Controller, plant, arm_trajectory (in process; estimator and recorder: test_driver_graph)."""
    from flexjoint_sim.arm_trajectory_node import ArmTrajectory
    for factory, params in ((ControllerNode, {"friction_compensation": "hybrid"}), (PlantNode, {}),
                            (ArmTrajectory, {})):
        with in_process(factory, **params) as n:
            names = set(n._parameters)
            for e, kind in [(s, "subscription") for s in n.subscriptions] + [(p, "publisher") for p in n.publishers]:
                if e.topic_name in ("/rosout", "/parameter_events"):
                    continue
                assert f"qos_overrides.{e.topic_name}.{kind}.reliability" in names, (factory.__name__, e.topic_name)
            for s in n.subscriptions:
                want = ReliabilityPolicy.RELIABLE if s.topic_name in ("/effort_command", "/plan") \
                    else ReliabilityPolicy.BEST_EFFORT                   # commands and plans stay reliable
                assert s.qos_profile.reliability == want, (factory.__name__, s.topic_name)


def test_arm_trajectory_reads_best_effort_diagnostics():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data

    from flexjoint_sim.arm_trajectory_node import ArmTrajectory
    import rclpy
    with in_process(ArmTrajectory) as n:
        other = rclpy.create_node("driver_diag", context=n.context)
        pub = other.create_publisher(DiagnosticArray, "/diagnostics", qos_profile_sensor_data)
        ex = SingleThreadedExecutor(context=n.context)
        ex.add_node(n)
        ex.add_node(other)
        try:
            end = time.monotonic() + 10
            while "/driver" not in n.status and time.monotonic() < end:
                pub.publish(DiagnosticArray(status=[DiagnosticStatus(name="/driver",
                                                                     values=[KeyValue(key="state", value="up")])]))
                ex.spin_once(timeout_sec=0.05)
            assert n.status.get("/driver") == {"state": "up"}
        finally:
            ex.shutdown()
            other.destroy_node()
