"""Issue 12 §1/§2/§4 and issue 11 §6 on the live graph, in the project's own words: a driver
(this test) publishes [shoulder, elbow, wrist] at 1 kHz with sensor-data (best-effort) QoS under a
namespace, and the nodes work with parameters and remaps only.
Rows: "controller under __ns:=/my_robot, joint_names:=[elbow] ...", "driver or IMU publishing
with sensor-data (best-effort) QoS", "driver stops: safe torque after 109-117 ms, stamped with the
last answered state", "state stream stops: safe torque after 101-130 ms".
One graph for the module (bounded runtime); every node is started without our lockstep QoS
overrides, i.e. with its own defaults.
"""
import json
import time

import pytest
from rclpy.qos import ReliabilityPolicy, qos_profile_sensor_data
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from flexjoint_ilc.launch import Graph, NodeSpec
from flexjoint_sim import interfaces as ifc
from flexjoint_sim.topic_names import absolute_name
from flexjoint_sim.rosutil import ns_from_stamp, qos_latched, stamp_from_ns

from probe import Probe

pytestmark = pytest.mark.graph
NS = "/my_robot"
SAFE = 0.05
DRIVER = ["shoulder", "elbow", "wrist"]
OVERRIDE = {"qos_overrides./p_override/effort_command.subscription.reliability": "best_effort"}


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    nodes = [NodeSpec("flexjoint_control", "controller_node", {"joint_names": ["elbow"], "safe_torque": SAFE},
                      namespace=NS, lockstep_qos=False),
             NodeSpec("flexjoint_estimation", "estimator_node", {}, lockstep_qos=False),
             NodeSpec("flexjoint_ilc", "recorder_node", {}, lockstep_qos=False),
             NodeSpec("flexjoint_sim", "plant_node", {}, namespace="/p_default", lockstep_qos=False),
             NodeSpec("flexjoint_sim", "plant_node", OVERRIDE, namespace="/p_override", lockstep_qos=False)]
    g = Graph(nodes, tmp_path_factory.mktemp("driver_graph")).start()
    p = Probe("driver")
    try:
        p.wait(lambda: all(k in p.diag for k in (f"{NS}/controller", "/estimator", "/recorder",
                                                  "/p_default/plant", "/p_override/plant")),
               timeout=60, what="all nodes")
        yield g, p
        g.check_alive()
    finally:
        p.close()
        g.stop()


def drive(p, pub, t0_ns, n, names=DRIVER, period_s=1e-3):
    """Publish n driver samples at ~1/period_s; returns their stamps."""
    stamps = []
    for j in range(n):
        t = t0_ns + j * 1_000_000
        m = JointState(name=list(names), position=[0.1 * (i + 1) for i in range(len(names))],
                       velocity=[0.0] * len(names), effort=[0.0] * len(names))
        m.header.stamp = stamp_from_ns(t)
        pub.publish(m)
        stamps.append(t)
        p.spin_for(period_s)
    return stamps


def test_controller_joints_by_name_namespace_best_effort_and_safe_torque_on_stop(graph):
    g, p = graph
    ctrl = f"{NS}/controller"
    p.listen(f"{NS}/effort_command", JointState)
    cmds = p.inbox[f"{NS}/effort_command"]
    pub = p.publisher(f"{NS}/joint_states", JointState, qos_profile_sensor_data)
    p.wait(lambda: pub.get_subscription_count() >= 1, what="best-effort driver matched by the controller")
    stamps = drive(p, pub, 10**9, 300)
    p.wait(lambda: len(cmds) > 0 and ns_from_stamp(cmds[-1].header.stamp) >= stamps[-20], what="answers")
    answered = [m for m in cmds if ns_from_stamp(m.header.stamp) in set(stamps)]
    assert len(answered) >= 0.5 * len(stamps)          # depth 1: under load the newest only, never a queue
    assert all(list(m.name) == ["elbow"] and len(m.effort) == 1 for m in cmds)
    # the driver stops: safe torque within the state timeout, with its own fresh stamp
    t_last = time.monotonic()
    p.wait(lambda: any(ns_from_stamp(m.header.stamp) > stamps[-1] for m in cmds), timeout=5, what="safe torque")
    delay = time.monotonic() - t_last
    safe = [m for m in cmds if ns_from_stamp(m.header.stamp) > stamps[-1]]
    assert list(safe[0].effort) == [SAFE] and list(safe[0].name) == ["elbow"]
    p.wait(lambda: p.count(ctrl, "state_stale") >= 1, what="stale diagnostic")
    assert delay < 1.0, delay                           # the bound is measured in bench_safety.py
    # reordered and extra joints: still the elbow; a driver without the elbow: safe torque + diagnostic
    n = len(cmds)
    drive(p, pub, 2 * 10**9, 30, names=["wrist", "extra", "elbow", "shoulder"])
    p.wait(lambda: len(cmds) > n, what="answers to reordered names")
    drive(p, pub, 3 * 10**9, 5, names=["shoulder", "wrist"])
    p.wait(lambda: p.count(ctrl, "missing_joint") >= 1, what="missing joint diagnostic")

    def answers_to_missing():
        return [m for m in cmds if 3 * 10**9 <= ns_from_stamp(m.header.stamp) < 3 * 10**9 + 5_000_000]
    p.wait(lambda: answers_to_missing(), what="safe torque answering the states without the elbow")
    assert all(list(m.effort) == [SAFE] and list(m.name) == ["elbow"] for m in answers_to_missing())


def test_estimator_takes_best_effort_sensors(graph):
    g, p = graph
    p.listen(ifc.LOAD_ESTIMATE, JointState)
    pubs = {k: p.publisher(t, c, qos_profile_sensor_data) for k, t, c in
            (("js", ifc.JOINT_STATES, JointState), ("i1", ifc.LOAD_IMU_1, Imu), ("i2", ifc.LOAD_IMU_2, Imu))}
    p.wait(lambda: all(x.get_subscription_count() >= 1 for x in pubs.values()), what="estimator matched")
    for j in range(1, 61):
        st = stamp_from_ns(5 * 10**9 + j * 1_000_000)
        m = JointState(name=["joint1"], position=[0.0], velocity=[0.0])
        a, b = Imu(), Imu()
        m.header.stamp = a.header.stamp = b.header.stamp = st
        pubs["i1"].publish(a)
        pubs["i2"].publish(b)
        pubs["js"].publish(m)
        p.spin_for(0.002)
    p.wait(lambda: len(p.inbox[ifc.LOAD_ESTIMATE]) >= 30, what="estimates from best-effort sensors")


def test_recorder_takes_best_effort_streams(graph, tmp_path):
    g, p = graph
    topics = [ifc.LOAD_ENCODER, ifc.GROUND_TRUTH]          # streams no other node of this graph publishes
    pubs = {t: p.publisher(t, JointState, qos_profile_sensor_data) for t in topics}
    meta = p.publisher(ifc.ITERATION_META, String, qos_latched())
    bag = tmp_path / "best_effort_bag"
    t0 = 7 * 10**9
    meta.publish(String(data=json.dumps({"schema_version": 1, "iteration_k": 0, "t0_ns": t0, "Ts": 0.001, "N_s": 20,
                                         "joint_names": ["joint1"], "bag_path": str(bag), "sample_topics": topics})))
    p.wait(lambda: p.diag.get("/recorder", {}).get("state") == "recording"
           and p.diag["/recorder"].get("unmatched") == "", what="recorder matched every best-effort stream")
    p.wait(lambda: all(x.get_subscription_count() >= 1 for x in pubs.values()), what="writers see the recorder")
    for j in range(20):
        for t, x in pubs.items():
            m = JointState(name=["joint1"], position=[float(j)])
            m.header.stamp = stamp_from_ns(t0 + j * 1_000_000)
            x.publish(m)
        p.spin_for(0.002)
    p.wait(lambda: p.diag["/recorder"].get("state") == "closed", what="bag closed complete")
    assert p.diag["/recorder"]["complete"] == "true", p.diag["/recorder"]
    with AnyReader([bag]) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
    assert all(counts.get(absolute_name(t)) == 20 for t in topics), counts   # bags hold absolute names


def test_plant_commands_reliable_by_default_overridable_to_best_effort(graph):
    g, p = graph
    be = {ns: p.publisher(f"{ns}/effort_command", JointState, qos_profile_sensor_data)
          for ns in ("/p_default", "/p_override")}
    p.listen("/p_override/joint_states", JointState)
    js = p.inbox["/p_override/joint_states"]
    p.wait(lambda: be["/p_override"].get_subscription_count() >= 1, what="override plant matches best effort")
    p.spin_for(0.5)
    assert be["/p_default"].get_subscription_count() == 0     # commands stay reliable by default
    assert p.call(p.client(SetBool, "/p_override/plant/run"), SetBool.Request(data=True)).success
    p.wait(lambda: len(js) >= 1, what="first sample")
    for _ in range(3):
        n, t = len(js), ns_from_stamp(js[-1].header.stamp)
        c = JointState(name=["joint1"], effort=[0.0])
        c.header.stamp = stamp_from_ns(t)
        be["/p_override"].publish(c)
        p.wait(lambda: len(js) > n, timeout=1.5, what="plant stepped on a best-effort command")
    assert p.call(p.client(Trigger, "/p_override/plant/rearm"), Trigger.Request()).success


def test_estimator_and_recorder_qos_defaults_and_overrides(graph):
    """Their sensor inputs are best-effort (match any driver) and every entity declares its
    qos_overrides parameters (controller, plant, arm_trajectory: test_loop_safety)."""
    from rcl_interfaces.srv import ListParameters
    g, p = graph
    for node in ("estimator", "recorder"):
        infos = [i for i in p.node.get_subscriptions_info_by_topic("/joint_states") if i.node_name == node]
        assert infos and infos[0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT, node
        res = p.call(p.client(ListParameters, f"/{node}/list_parameters"),
                     ListParameters.Request(prefixes=["qos_overrides"], depth=0))
        names = set(res.result.names)
        for topic in ("/joint_states", "/load/imu_1", "/diagnostics"):
            assert any(n.startswith(f"qos_overrides.{topic}.") for n in names), (node, topic, sorted(names)[:5])
