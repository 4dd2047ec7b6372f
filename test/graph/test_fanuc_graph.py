"""The six-joint FANUC arm in closed loop on the ROS graph (issue 3 acceptance).

Plant (robot:=fanuc_m16ib, lockstep), controller (robot:=fanuc_m16ib, baseline F1/F2 + P-PI,
gravity feedforward in the plan's effort) and recorder run as processes; the ch. 5 square (spec 04
§11.4, compressed into 2 s) is planned by IK (flexjoint_sim.cartesian). The recorder's bag must hold
joint states, the end-effector IMU, vision at 100 Hz and ground truth (read back with rosbags'
AnyReader), the TCP must follow the square, and the graph must equal the in-process loop (same
plant seed, same controller core) sample by sample.
"""
import json
import subprocess
import time

import numpy as np
import pytest

from flexjoint_control.baseline import BaselineController, PIDGains
from flexjoint_control.nominal import nominal_for_robot
from flexjoint_ilc.armrun import read_bag, settle_discovery
from flexjoint_ilc.campaign import Orchestrator
from flexjoint_ilc.launch import Graph, NodeSpec
from flexjoint_sim import cartesian, fanuc
from flexjoint_sim import interfaces as ifc
from probe import Probe

pytestmark = pytest.mark.graph

N_S = 2000                       # 2 s at 1 kHz
SEED = 7
GAINS = dict(kp=25.0, kv=0.15, ki=0.5)   # one scalar set stable on all six joints (see docs/fanuc.md)
NAMES = [f"joint{i + 1}" for i in range(6)]
PSD_ON = {"sensors": {"psd": {"enabled": True}}}          # the PSD camera option, recorded as an extra stream
EXTRA = {**ifc.ARM_EXTRA_TOPICS, ifc.PSD_MARKERS: ifc.TYPES[ifc.PSD_MARKERS]}


def _ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


@pytest.fixture(scope="module")
def plan():
    cfg = fanuc.load_config()
    path = cartesian.ch5_square(starts=(0.2, 0.65, 1.1, 1.55), t_end=(N_S - 1) * 1e-3)
    assert len(path) == N_S
    return cfg, path, cartesian.arm_plan(path, cfg, feedforward="gravity", joint_names=NAMES)


@pytest.fixture(scope="module")
def graph_run(plan, tmp_path_factory, ros_isolation):
    cfg, path, pl = plan
    folder = tmp_path_factory.mktemp("fanuc")
    bag = folder / "square"
    nodes = [
        NodeSpec("flexjoint_sim", "plant_node", {"robot": "fanuc_m16ib", "mode": "lockstep", "noise_seed": SEED,
                                                 "run_steps": N_S, "initial_positions": pl.q[0].tolist(),
                                                 "config_overrides": json.dumps(PSD_ON)}),
        NodeSpec("flexjoint_control", "controller_node", {"robot": "fanuc_m16ib", "use_sim_time": True, **GAINS}),
        NodeSpec("flexjoint_ilc", "recorder_node", {"use_sim_time": True}),
        # the end-effector estimator on the plant's ee/imu + vision/tcp, its defaults (lever arm and
        # gravity from the model YAML, initial orientation from joint_states at rest)
        NodeSpec("flexjoint_estimation", "ee_estimator_node", {"use_sim_time": True}),
        # the six-joint load-side estimator of ch. 5 (issue 15 item 6), its defaults
        NodeSpec("flexjoint_estimation", "estimator_node", {"robot": "fanuc_m16ib", "use_sim_time": True}),
    ]
    with Graph(nodes, folder / "logs", ros_isolation) as graph:
        orch = Orchestrator(300.0, ros_isolation)
        from geometry_msgs.msg import PoseStamped

        from flexjoint_sim.rosutil import qos_stream
        tcp = []      # for the arm_trajectory run; subscribed early so discovery is long settled
        orch.node.create_subscription(PoseStamped, ifc.GROUND_TRUTH_TCP, tcp.append, qos_stream(20000))
        from nav_msgs.msg import Odometry
        ee = []
        orch.node.create_subscription(Odometry, ifc.EE_ODOM, ee.append, qos_stream(20000))
        from sensor_msgs.msg import JointState
        arm_est = {"js": [], "tcp": []}
        orch.node.create_subscription(JointState, ifc.LOAD_ESTIMATE, arm_est["js"].append, qos_stream(20000))
        orch.node.create_subscription(Odometry, ifc.ARM_ESTIMATE_TCP, arm_est["tcp"].append, qos_stream(20000))
        try:
            st = orch.status
            names = ("plant", "controller", "recorder", "ee_estimator", "estimator")
            orch.spin_until(lambda: all(f"/{n}" in st for n in names),
                            "nodes on diagnostics", graph=graph)
            assert st["/plant"].get("robot") == "fanuc_m16ib"
            settle_discovery(orch, graph)
            before = {t: orch.node.count_subscribers(t) for t in EXTRA}
            t0 = json.loads(orch.call(orch.cli_reset, orch.Trigger.Request(), "plant/reset", graph).message)["t_ns"]
            meta = {"schema_version": 1, "iteration_k": 0, "t0_ns": t0, "Ts": 1e-3, "N_s": N_S,
                    "joint_names": NAMES, "bag_path": str(bag), "trajectory_id": "ch5_square_2s",
                    "sample_topics": list(ifc.ARM_SAMPLE_TOPICS) + [ifc.PSD_MARKERS], "extra_topics": EXTRA}
            orch.pub_desired.publish(cartesian.joint_trajectory_msg(pl.q, NAMES, 1e-3, t0))
            orch.pub_plan.publish(cartesian.joint_trajectory_msg(pl.positions, NAMES, 1e-3, t0, pl.dq, pl.ddq,
                                                                 pl.effort))
            orch.pub_meta.publish(orch.String(data=json.dumps(meta)))
            orch.spin_until(lambda: st.get("/controller", {}).get("plan_t0_ns") == str(t0)
                            and st["/controller"].get("plan_points") == str(N_S), "controller to arm the plan",
                            graph=graph)
            orch.spin_until(lambda: st.get("/recorder", {}).get("state") == "recording", "recorder to open", graph=graph)
            settle_discovery(orch, graph, before, margin_s=0.5)   # the recorder subscribes to the extras only now
            # the arm estimator measures the rate on this run's first samples, as the in-process
            # twin of the test does
            from std_srvs.srv import Trigger
            est_reset = orch.node.create_client(Trigger, ifc.ESTIMATOR_RESET)
            assert orch.call(est_reset, Trigger.Request(), "estimator/reset", graph).success
            wall = time.monotonic()
            orch.call(orch.cli_run, orch.SetBool.Request(data=True), "plant/run", graph)
            orch.spin_until(lambda: st.get("/recorder", {}).get("state") == "closed", "bag to close", graph=graph)
            wall = time.monotonic() - wall
            # the ee estimator's outputs are not in the bag: drain until its output of the last step
            end_ns = t0 + (N_S - 1) * 1_000_000
            orch.spin_until(lambda: any(_ns(m.header.stamp) >= end_ns for m in ee[-50:]),
                            "ee estimator's output of the last step", graph=graph)
            for topic in ("js", "tcp"):           # each topic's last message (they arrive independently)
                orch.spin_until(lambda: any(_ns(m.header.stamp) >= end_ns for m in arm_est[topic][-50:]),
                                f"arm estimator's {topic} output of the last step", graph=graph)
            arm_est["diag"] = dict(st["/estimator"])
            rec = dict(st["/recorder"])
            plant_diag = dict(st["/plant"])
            tool = _run_arm_trajectory(graph, orch, tcp)
        finally:
            orch.close()
    return bag, rec, plant_diag, wall, tool, ee, arm_est


def _run_arm_trajectory(graph, orch, tcp):
    """The by-hand path: `ros2 run flexjoint_sim arm_trajectory -p path:=ch5_square` against the
    same running plant + controller (it sets the plant's initial posture and run length at run time)."""
    exe = graph.install / "flexjoint_sim" / "lib" / "flexjoint_sim" / "arm_trajectory"
    proc = subprocess.Popen([str(exe), "--ros-args", "-p", "path:=ch5_square", "-p", "timeout_s:=300.0"],
                            env=graph.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    end = time.monotonic() + 900          # liveness only: a loaded machine is slow, not wrong
    while proc.poll() is None and time.monotonic() < end:
        orch.executor.spin_once(timeout_sec=0.05)
    if proc.poll() is None:
        proc.kill()
    out = proc.communicate()[0]
    # the tool is done when the plant has published; our own reader may still be thousands of
    # samples behind on a loaded machine: drain until the run's last sample came (liveness bound)
    try:
        last = json.loads([ln for ln in out.splitlines() if ln.startswith("{")][-1])
        want = last["t0_ns"] + 1_000_000 * (last["N_s"] - 1)
    except (IndexError, KeyError, ValueError):
        want = None                     # the test's asserts report the tool's output
    end = time.monotonic() + (Probe.LIVENESS_S if want is not None else 0.5)
    while time.monotonic() < end and (want is None or not any(_ns(m.header.stamp) >= want for m in tcp[-50:])):
        orch.executor.spin_once(timeout_sec=0.05)
    return {"code": proc.returncode, "output": out, "tcp": tcp}


def test_bag_holds_every_stream(graph_run, plan):
    bag, rec, plant_diag, wall, *_ = graph_run
    print(f"\nlockstep 6-DOF graph: {N_S} samples in {wall:.2f} s wall = {N_S * 1e-3 / wall:.2f}x real time")
    assert rec["complete"] == "true", rec
    msgs, types = read_bag(bag)
    t0 = json.loads(msgs[ifc.ITERATION_META][0].data)["t0_ns"]
    grid = t0 + 1_000_000 * np.arange(N_S)
    for topic in (ifc.JOINT_STATES, ifc.EE_IMU, ifc.GROUND_TRUTH, ifc.GROUND_TRUTH_TCP, ifc.GROUND_TRUTH_TCP_TWIST,
                  ifc.PSD_MARKERS, ifc.COMMAND):
        assert types[topic] == ifc.TYPES[topic]
        st = np.array([_ns(m.header.stamp) for m in msgs[topic]])
        assert np.array_equal(st, grid), (topic, len(st))
    assert list(msgs[ifc.JOINT_STATES][0].name) == NAMES and len(msgs[ifc.JOINT_STATES][0].position) == 6
    # vision at 100 Hz, stamped at acquisition (t0, t0 + 10 ms, ...), values = TCP within bias + noise
    vis = msgs[ifc.VISION]
    assert types[ifc.VISION] == "geometry_msgs/msg/PointStamped"
    vst = np.array([_ns(m.header.stamp) for m in vis])
    assert len(vis) >= 195 and np.all(np.diff(vst) == 10_000_000) and vst[0] == t0, (len(vis), vst[:3])
    tcp = {_ns(m.header.stamp): np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
           for m in msgs[ifc.GROUND_TRUTH_TCP]}
    dv = np.array([[m.point.x, m.point.y, m.point.z] for m in vis]) - np.array([tcp[t] for t in vst])
    assert np.abs(dv).max() < 0.15e-3 + 5 * 2e-5 + 1e-5, np.abs(dv).max()
    # the IMU reads gravity (~9.8 m/s^2 specific force) plus the motion
    acc = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
                    for m in msgs[ifc.EE_IMU]])
    assert abs(np.linalg.norm(acc[:150], axis=1).mean() - 9.8) < 0.05
    assert msgs[ifc.EE_IMU][0].header.frame_id == "ee_imu"
    # TCP twist truth = d/dt of the TCP pose truth (central differences, 1 kHz)
    p = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in msgs[ifc.GROUND_TRUTH_TCP]])
    v = np.array([[m.twist.linear.x, m.twist.linear.y, m.twist.linear.z] for m in msgs[ifc.GROUND_TRUTH_TCP_TWIST]])
    dv = (p[2:] - p[:-2]) / 2e-3 - v[1:-1]
    print(f"TCP twist vs differentiated pose: max {np.abs(dv).max():.2e} m/s (peak speed {np.abs(v).max():.3f})")
    assert np.abs(v).max() > 0.05 and np.abs(dv).max() < 1e-3
    # PSD: two markers, world x and z measured, y (the viewing axis) not
    psd = np.array([[[q.position.x, q.position.y, q.position.z] for q in m.poses] for m in msgs[ifc.PSD_MARKERS]])
    assert psd.shape == (N_S, 2, 3) and np.isnan(psd[:, :, 1]).all() and np.isfinite(psd[:, :, [0, 2]]).all()
    sep = np.linalg.norm(psd[:, 0, [0, 2]] - psd[:, 1, [0, 2]], axis=1)
    assert np.all(sep <= 0.12 + 5e-4)                     # 120 mm apart, seen in projection


def test_tcp_follows_the_ch5_square(graph_run, plan):
    cfg, path, pl = plan
    bag, *_ = graph_run
    msgs, _ = read_bag(bag)
    p = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in msgs[ifc.GROUND_TRUTH_TCP]])
    e = np.linalg.norm(p - path.p, axis=1)
    moving = path.speed > 0.1
    print(f"\nch5 square (1 m/s, 12.5 m/s^2), PID + gravity feedforward: TCP error max {e.max() * 1e3:.2f} mm, "
          f"RMS {np.sqrt(np.mean(e ** 2)) * 1e3:.2f} mm")
    assert np.sqrt(np.mean(e ** 2)) < 5e-3 and e.max() < 12e-3
    # it really went round the square: 10 cm in Y and Z, X held
    assert np.ptp(p[:, 1]) > 0.095 and np.ptp(p[:, 2]) > 0.095 and np.ptp(p[:, 0]) < 0.01
    assert moving.sum() > 400
    q = np.array([m.position for m in msgs[ifc.GROUND_TRUTH]])
    assert np.abs(q - pl.q).max() < 0.03


def test_graph_equals_in_process_loop(graph_run, plan):
    """Same seed, same cores: the ROS graph reproduces the in-process loop sample by sample."""
    cfg, path, pl = plan
    bag, *_ = graph_run
    msgs, _ = read_bag(bag)
    q_graph = np.array([m.position for m in msgs[ifc.GROUND_TRUTH]])
    u_graph = np.array([m.effort for m in msgs[ifc.COMMAND]])
    rn = nominal_for_robot("fanuc_m16ib")
    ctrl = BaselineController(rn.nominal, PIDGains(**GAINS), rn.Ts, rn.torque_limit, "exact")
    ctrl.load_plan(pl.positions, pl.effort)
    ctrl.reset()
    arm = fanuc.FlexibleArm(fanuc.load_config(None, PSD_ON), seed=SEED)
    m = arm.reset(q_l=pl.q[0], seed=SEED)
    q_twin, u_twin = np.zeros((N_S, 6)), np.zeros((N_S, 6))
    psd_twin, w_twin = np.zeros((N_S, 2, 2)), np.zeros((N_S, 3))
    for k in range(N_S):
        q_twin[k] = m.truth.q_l
        psd_twin[k], w_twin[k] = m.psd_xz, m.truth.tcp_angular_velocity
        u = ctrl.step(k, m.q_m_load * rn.nominal.N, m.dq_m_load * rn.nominal.N).u
        u_twin[k] = u
        m = arm.step(u)
    print(f"\ngraph vs in-process: max |dq_l| {np.abs(q_graph - q_twin).max():.2e} rad, "
          f"max |du| {np.abs(u_graph - u_twin).max():.2e} N m")
    np.testing.assert_allclose(q_graph, q_twin, rtol=0, atol=1e-9)
    np.testing.assert_allclose(u_graph, u_twin, rtol=0, atol=1e-7)
    psd = np.array([[[q.position.x, q.position.z] for q in m.poses] for m in msgs[ifc.PSD_MARKERS]])
    np.testing.assert_allclose(psd, psd_twin, rtol=0, atol=1e-9)
    w = np.array([[m.twist.angular.x, m.twist.angular.y, m.twist.angular.z] for m in msgs[ifc.GROUND_TRUTH_TCP_TWIST]])
    np.testing.assert_allclose(w, w_twin, rtol=0, atol=1e-9)
    assert np.abs(w).max() > 1e-3                          # the tool does rotate on the square


def test_arm_trajectory_tool_runs_the_full_ch5_square(graph_run):
    """arm_trajectory re-targets the running plant (initial posture, run length) and drives the
    5 s ch. 5 square of spec 04 §11.4; the plant publishes exactly its 5001 samples."""
    tool = graph_run[4]
    assert tool["code"] == 0, tool["output"][-3000:]
    summary = json.loads([ln for ln in tool["output"].splitlines() if ln.startswith("{")][-1])
    assert summary["path"] == "ch5_square" and summary["N_s"] == 5001
    t0 = summary["t0_ns"]
    got = {_ns(m.header.stamp): np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
           for m in tool["tcp"] if _ns(m.header.stamp) >= t0}
    assert sorted(got) == [t0 + 1_000_000 * j for j in range(5001)]
    path = cartesian.ch5_square()
    e = np.linalg.norm(np.array([got[t0 + 1_000_000 * j] for j in range(5001)]) - path.p, axis=1)
    print(f"\narm_trajectory ch5_square (5 s): {summary.get('x_realtime', 0):.2f}x real time, TCP error "
          f"RMS {np.sqrt(np.mean(e ** 2)) * 1e3:.2f} mm, max {e.max() * 1e3:.2f} mm")
    assert e[:1400].max() < 1e-4                  # static start at the path's first posture
    assert np.sqrt(np.mean(e ** 2)) < 3e-3 and e.max() < 12e-3


def test_ee_estimator_on_the_arm(graph_run):
    """ee_estimator_node on the arm plant's own ee/imu + vision/tcp (spec 03 §9, issue 16 item 2):
    it starts at rest from joint_states, publishes one estimate per IMU step of the run, and beats
    the held, delayed vision (B1) in position and the differentiated vision (B2) in velocity against
    the plant's truth (E2 / E1 of spec §8.7, here at the square's 1 m/s)."""
    from scipy.spatial.transform import Rotation
    bag, *_, ee, _ = graph_run
    msgs, _ = read_bag(bag)
    t0 = json.loads(msgs[ifc.ITERATION_META][0].data)["t0_ns"]
    gt = {_ns(m.header.stamp): m for m in msgs[ifc.GROUND_TRUTH_TCP]}
    tw = {_ns(m.header.stamp): m for m in msgs[ifc.GROUND_TRUTH_TCP_TWIST]}
    run = [m for m in ee if t0 <= _ns(m.header.stamp) < t0 + N_S * 1_000_000]
    k = np.array([(_ns(m.header.stamp) - t0) // 1_000_000 for m in run])
    assert len(k) > N_S - 200 and (np.diff(k) == 1).all() and k[-1] == N_S - 1, (len(k), k[:3])
    assert all(m.header.frame_id == "world" and m.child_frame_id == "tcp_est" for m in run[:5])
    p = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for m in run])
    q = np.array([[m.pose.pose.orientation.x, m.pose.pose.orientation.y, m.pose.pose.orientation.z,
                   m.pose.pose.orientation.w] for m in run])
    vb = np.array([[m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z] for m in run])
    v = Rotation.from_quat(q).apply(vb)                              # TCP axes -> world
    stamps = t0 + k * 1_000_000
    p_gt = np.array([[gt[t].pose.position.x, gt[t].pose.position.y, gt[t].pose.position.z] for t in stamps])
    v_gt = np.array([[tw[t].twist.linear.x, tw[t].twist.linear.y, tw[t].twist.linear.z] for t in stamps])
    # B1 / B2 from the recorded vision: the newest sample delivered by each step (stamp + 10 ms)
    vis = sorted((_ns(m.header.stamp), np.array([m.point.x, m.point.y, m.point.z])) for m in msgs[ifc.VISION])
    vs = np.array([s for s, _ in vis])
    vz = np.array([z for _, z in vis])
    i = np.searchsorted(vs + 10_000_000, stamps, side="right") - 1
    ok = i >= 1
    b1 = vz[i[ok]]
    b2 = (vz[i[ok]] - vz[i[ok] - 1]) / 0.01

    def rms(x):
        return float(np.sqrt(np.mean(np.sum(np.square(x), axis=1))))
    ep, ev = rms(p - p_gt), rms(v - v_gt)
    e1, e2 = rms(b1 - p_gt[ok]), rms(b2 - v_gt[ok])
    print(f"\nee_estimator on the arm ({len(k)} outputs): position RMS {ep * 1e3:.3f} mm (B1 {e1 * 1e3:.3f}), "
          f"velocity RMS {ev * 1e3:.2f} mm/s (B2 {e2 * 1e3:.2f})")
    assert ep <= 0.2 * e1 and ev <= 0.25 * e2


def test_arm_estimator_on_the_arm(graph_run):
    """estimator_node robot:=fanuc_m16ib beside the lockstep loop (issue 15 item 6): one estimate of
    the six joints and the TCP per sample from the measured rate on, equal to the ROS-free core
    (arm.stream.ArmStream) run here over the bag's joint_states + ee/imu, and closer to the plant's
    load-side truth than the motor encoders (q_m / N), joint by joint and at the TCP."""
    from flexjoint_estimation.arm.model import ArmKinematics, StageANominal
    from flexjoint_estimation.arm.stream import ArmStream, ArmStreamSettings
    bag, *_, est = graph_run
    msgs, _ = read_bag(bag)
    t0 = json.loads(msgs[ifc.ITERATION_META][0].data)["t0_ns"]
    run = {_ns(m.header.stamp): m for m in est["js"] if t0 <= _ns(m.header.stamp) < t0 + N_S * 1_000_000}
    tcp = {_ns(m.header.stamp): m for m in est["tcp"] if t0 <= _ns(m.header.stamp) < t0 + N_S * 1_000_000}
    ks = np.array(sorted((t - t0) // 1_000_000 for t in run))
    rate = ArmStreamSettings().rate_samples
    assert np.array_equal(ks, np.arange(rate, N_S)), (len(ks), ks[:3])
    assert sorted(tcp) == sorted(run)
    d = est["diag"]
    assert int(d.get("lost", -1)) == 0 and int(d.get("refused", -1)) == 0, d
    assert list(run[t0 + rate * 1_000_000].name) == NAMES
    # the same samples through the ROS-free core, in this process
    cfg = fanuc.load_config()
    kin = ArmKinematics(cfg)
    core = ArmStream(ArmStreamSettings(), StageANominal.from_config(cfg), kin, NAMES)
    outs = []
    for j, i in zip(msgs[ifc.JOINT_STATES], msgs[ifc.EE_IMU]):
        outs += core.joint_state(_ns(j.header.stamp), j.name, j.position, j.velocity, j.effort)
        w, f = i.angular_velocity, i.linear_acceleration
        outs += core.imu(_ns(i.header.stamp), (w.x, w.y, w.z), (f.x, f.y, f.z))
    assert [o.t_ns for o in outs] == sorted(run)
    q_node = np.array([run[o.t_ns].position for o in outs])
    np.testing.assert_array_equal(q_node, np.array([o.q for o in outs]))
    p_node = np.array([[tcp[o.t_ns].pose.pose.position.x, tcp[o.t_ns].pose.pose.position.y,
                        tcp[o.t_ns].pose.pose.position.z] for o in outs])
    np.testing.assert_array_equal(p_node, np.array([o.p for o in outs]))
    # against the truth: the estimate beats the motor encoders on every joint that moves
    gt = {_ns(m.header.stamp): np.array(m.position) for m in msgs[ifc.GROUND_TRUTH]}
    js = {_ns(m.header.stamp): np.array(m.position) for m in msgs[ifc.JOINT_STATES]}
    stamps = [o.t_ns for o in outs]
    q_gt = np.array([gt[t] for t in stamps])
    q_mot = np.array([js[t] for t in stamps])
    e_est = np.sqrt(np.mean((q_node - q_gt) ** 2, axis=0))
    e_mot = np.sqrt(np.mean((q_mot - q_gt) ** 2, axis=0))
    p_gt = np.array([kin.tcp(q, q * 0, q * 0)[0] for q in q_gt])
    p_mot = np.array([kin.tcp(q, q * 0, q * 0)[0] for q in q_mot])
    tcp_est = np.sqrt(np.mean(np.sum((p_node - p_gt) ** 2, axis=1)))
    tcp_mot = np.sqrt(np.mean(np.sum((p_mot - p_gt) ** 2, axis=1)))
    print(f"\narm estimator on the arm ({len(outs)} outputs): joint RMS error (urad) estimate "
          f"{np.round(e_est * 1e6, 1).tolist()}, motor {np.round(e_mot * 1e6, 1).tolist()}; TCP RMS "
          f"{tcp_est * 1e3:.3f} mm (motor {tcp_mot * 1e3:.3f} mm)")
    moving = np.ptp(q_gt, axis=0) > 1e-3
    assert (e_est[moving] < e_mot[moving]).all()
    assert tcp_est < 0.8 * tcp_mot
