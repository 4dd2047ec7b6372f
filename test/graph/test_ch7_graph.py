"""Seed ch. 7 on the ROS graph (issue 14 acceptance 9): the six-joint arm runs TCP-1 with the DOB and
with the ARC selected by parameter (`disturbance_rejection:=dob|arc`), and the graph equals the
in-process loop with the same controller core bit for bit.

Plant (robot:=fanuc_m16ib, lockstep), controller (robot:=fanuc_m16ib, B.5 gains, F1/F2 + the plan's
rigid-body feedforward in its effort, DOB or ARC with the node's defaults: tau_s by the B.6 rule,
K_s and Gamma matched, ARC bounds by the B.7 rule from the plan) and recorder run as processes. The
path is TCP-1 (spec 05 B.10: PA -> PB -> PA, 800 mm/s) with its rests shortened (moves at 0.2 s and
1.5 s, end 2.8 s) to keep the test short. The bag (read back with rosbags' AnyReader) must hold the
load angles and commands of the in-process twin exactly, and controller/disturbance_estimate (taken
by a subscriber of the test: the recorder closes on the last command, before the sample's estimate
comes) its gate, torque and estimates. The
twin's PID-only run is the yardstick: the inner loop must cut the J1 and J2 motor RMS error and the
TCP RMS error on this path (the test prints the ratios; asserted: a cut, no threshold of the seed).

The in-process B.12.1 study with the C.3 model mismatch is repro_ch7 (docs/control_ch7.md); this test
covers the node: parameters, order of operations, unit conversions, the estimate topic.
"""
import json

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from flexjoint_ilc.armrun import TWIN_FIELDS as FIELDS
from flexjoint_ilc.armrun import arm_twin, read_bag, run_arm_lockstep
from flexjoint_sim import cartesian, fanuc
from flexjoint_sim import interfaces as ifc

pytestmark = pytest.mark.graph

SEED = 11
NAMES = [f"joint{i + 1}" for i in range(6)]


def _ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


@pytest.fixture(scope="module")
def plan():
    path = cartesian.ch7_tcp1(t_go=0.2, t_back=1.5, t_end=2.8)
    return path, cartesian.arm_plan(path, fanuc.load_config(), feedforward="rnea", joint_names=NAMES)


@pytest.fixture(scope="module")
def pid_twin(plan):
    return arm_twin(plan[1], "none", SEED)


@pytest.fixture(scope="module", params=["dob", "arc"])
def graph_run(request, plan, tmp_path_factory, ros_isolation):
    kind = request.param
    path, pl = plan
    run = run_arm_lockstep(pl, NAMES, tmp_path_factory.mktemp(f"ch7_{kind}"), ros_isolation,
                           controller={"disturbance_rejection": kind}, seed=SEED,
                           trajectory_id=f"ch7_tcp1_short_{kind}", subscribe={ifc.DISTURBANCE_ESTIMATE: JointState})
    return kind, run


def test_graph_equals_in_process_loop(graph_run, plan, pid_twin):
    kind, run = graph_run
    path, _ = plan
    Ns = len(path)
    print(f"\nch7 {kind} lockstep 6-DOF graph: {Ns} samples in {run.wall_s:.2f} s wall = "
          f"{run.x_realtime:.2f}x real time")
    assert run.recorder["complete"] == "true", run.recorder
    assert run.controller.get("disturbance_rejection") == kind, run.controller
    assert run.controller.get("rejection_resyncs") == "0", run.controller     # no safe torque in a healthy run
    msgs, _ = read_bag(run.bag)
    est = run.received[ifc.DISTURBANCE_ESTIMATE]
    t0 = json.loads(msgs[ifc.ITERATION_META][0].data)["t0_ns"]
    grid = t0 + 1_000_000 * np.arange(Ns)
    for topic, ms in ((ifc.GROUND_TRUTH, msgs[ifc.GROUND_TRUTH]), (ifc.COMMAND, msgs[ifc.COMMAND]),
                      (ifc.DISTURBANCE_ESTIMATE, est)):
        st = [_ns(m.header.stamp) for m in ms]
        assert np.array_equal(st, grid), (topic, len(st), st[:3], st[-3:])
    assert list(est[0].name) == [f"{jn}/{f}" for jn in NAMES for f in FIELDS]
    tw = arm_twin(plan[1], kind, SEED)
    q_graph = np.array([m.position for m in msgs[ifc.GROUND_TRUTH]])
    u_graph = np.array([m.effort for m in msgs[ifc.COMMAND]])
    e_graph = np.array([m.position for m in est]).reshape(Ns, 6, len(FIELDS))
    print(f"graph vs in-process: max |dq_l| {np.abs(q_graph - tw['q_l']).max():.2e} rad, "
          f"max |du| {np.abs(u_graph - tw['u']).max():.2e} N m")
    assert np.array_equal(q_graph, tw["q_l"]) and np.array_equal(u_graph, tw["u"])        # bit for bit
    for i, f in enumerate(FIELDS):
        assert np.array_equal(e_graph[:, :, i], tw[f]), f
    # the inner loop is really on: gate open on the moves, a non-zero torque ...
    assert tw["gate"].max() == 1.0 and tw["gate"][:150].max() == 0.0
    assert np.abs(tw["tau_int"]).max() > 0.05
    # ... and it cuts the error against the PID-only twin (J1, J2 motor RMS; TCP RMS)
    rms = np.sqrt(np.mean(tw["e"] ** 2, axis=0))
    rms_pid = np.sqrt(np.mean(pid_twin["e"] ** 2, axis=0))
    tcp = np.sqrt(np.mean(np.sum((tw["tcp"] - path.p) ** 2, axis=1)))
    tcp_pid = np.sqrt(np.mean(np.sum((pid_twin["tcp"] - path.p) ** 2, axis=1)))
    print(f"motor RMS / PID: {np.round(rms / rms_pid, 3).tolist()}, TCP RMS {tcp * 1e3:.3f} mm / PID "
          f"{tcp_pid * 1e3:.3f} mm")
    assert np.all(rms[:2] < rms_pid[:2]) and tcp < tcp_pid
