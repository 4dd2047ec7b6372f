"""Seed ch. 7's inner loop in the controller node (issue 14 §4), built in process: the parameters of
`disturbance_rejection` are declared with ranges and refused with a one-line reason (start-up: exit
code 2; run time: read-only), the default (none) is the controller without an inner loop, and a
safe-torque episode (bad state input) does not feed the DOB / ARC a relation across samples it did
not see: the estimate is held and its one-sample relations restart (resync), bit for bit as the
core's own `resync()`; without it the first sample after the gap would step the inner-loop torque.
"""
import re
import subprocess

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from flexjoint_control.baseline import BaselineController
from flexjoint_control.controller_node import ControllerNode
from flexjoint_ilc.launch import find_install, sourced_env
from flexjoint_sim import interfaces as ifc
from flexjoint_sim.paramspec import ConfigError
from flexjoint_sim.rosutil import stamp_from_ns

from _nodes import in_process

MS = 1_000_000
NS = 1001                                   # plan samples (1 s)
GAP = range(100, 120)                       # samples answered with safe torque (non-finite states)


@pytest.mark.parametrize("params, match", [
    ({"disturbance_rejection": "magic"}, "disturbance_rejection must be one of"),
    ({"disturbance_rejection": "dob", "rejection.q_bandwidth_ratio": 0.0},
     "rejection.q_bandwidth_ratio = 0.0 is outside"),
    ({"disturbance_rejection": "dob", "rejection.tau_s": [-0.01]}, "rejection.tau_s[0] = -0.01 is outside"),
    ({"disturbance_rejection": "dob", "rejection.tau_s": [float("nan")]}, "must be finite"),
    ({"disturbance_rejection": "dob", "rejection.q_bandwidth_definition": "half"}, "must be one of"),
    ({"disturbance_rejection": "dob", "rejection.gate_v_on": [0.005]}, "must exceed rejection.gate_v_off"),
    ({"disturbance_rejection": "dob", "rejection.gate_mode": "freeze"}, "rejection.gate_mode must be one of"),
    ({"disturbance_rejection": "dob", "kp": 0.0}, "kp must be > 0"),
    ({"disturbance_rejection": "arc", "rejection.d_min": [-1.0]}, "given together"),
    ({"disturbance_rejection": "arc", "rejection.d_min": [1.0], "rejection.d_max": [0.5]}, "must be <="),
    ({"disturbance_rejection": "arc", "rejection.ks": [1e3]}, "K_s T / J_n must be < 1"),
    ({"disturbance_rejection": "arc", "rejection.bound_scale": 20.0}, "rejection.bound_scale = 20.0 is outside"),
    ({"disturbance_rejection": "arc", "rejection.damping": -1.0}, "rejection.damping = -1.0 is outside"),
    ({"disturbance_rejection": "dob", "friction_compensation": "ff_coulomb"}, "are not combined"),
    ({"robot": "fanuc_m16ib", "disturbance_rejection": "dob", "rejection.tau_s": [0.01, 0.02]}, "needs 1 or 6 values"),
])
def test_bad_rejection_parameters_refused(params, match):
    with pytest.raises(ConfigError, match=re.escape(match)):
        with in_process(ControllerNode, **params):
            pass


def test_bad_rejection_parameter_is_one_line_and_exit_code_2():
    install = find_install()
    exe = install / "flexjoint_control" / "lib" / "flexjoint_control" / "controller_node"
    r = subprocess.run([str(exe), "--ros-args", "-p", "disturbance_rejection:=arc", "-p", "rejection.ks:=[1000.0]"],
                       capture_output=True, text=True, timeout=120, env=sourced_env(install))
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert len(lines) == 1 and "K_s T / J_n" in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_default_is_no_inner_loop_and_the_choice_is_fixed_at_start_up():
    with in_process(ControllerNode) as n:
        assert n.ctrl.dr is None and n.pub_dr is None
        assert not n.count_publishers(ifc.DISTURBANCE_ESTIMATE)
    with in_process(ControllerNode, **{"disturbance_rejection": "arc", "rejection.gate_v_off": [0.0],
                                       "rejection.gate_v_on": [0.0]}) as n:
        assert n.ctrl.dr.kind == "arc" and n.ctrl.dr.cfg.bounds_from_plan
        assert np.all(n.ctrl.dr.gate(np.zeros(1)) == 1.0)               # both 0: no gate
        for name, v in (("disturbance_rejection", "dob"), ("rejection.tau_s", [0.02])):
            r = n.set_parameters([Parameter(name, value=v)])[0]
            assert not r.successful and "read-only" in r.reason, (name, r.reason)
        assert n.ctrl.dr.kind == "arc"


def _plan_msg():
    j = np.arange(NS)
    q = 0.2 * (1 - np.cos(np.pi * j / (NS - 1)))            # load side, at rest at both ends
    plan = JointTrajectory(joint_names=["joint1"])
    plan.header.stamp = stamp_from_ns(0)
    plan.points = [JointTrajectoryPoint(positions=[float(x)], time_from_start=Duration(sec=0, nanosec=int(k) * MS))
                   for k, x in zip(j, q)]
    dq = 0.2 * np.pi / ((NS - 1) * 1e-3) * np.sin(np.pi * j / (NS - 1))
    return plan, q, dq


def _states(q, dq):
    """What a driver reports: the plan followed, except that the motor slowed to half speed under
    the safe torque of the gap (position and speed after it off the plan)."""
    out = []
    for k in range(130):
        if k in GAP:
            out.append((k, float("nan"), 0.0))
        elif k >= GAP.stop:
            out.append((k, q[k] - 0.5 * dq[k] * 1e-3 * len(GAP), 0.5 * dq[k]))
        else:
            out.append((k, q[k], dq[k]))
    return out


@pytest.mark.parametrize("kind", ["dob", "arc"])
def test_safe_torque_episode_resyncs_the_inner_loop(kind):
    plan, q, dq = _plan_msg()
    states = _states(q, dq)
    with in_process(ControllerNode, disturbance_rejection=kind) as n:
        sent = []
        n._publish_cmd = lambda stamp, u: sent.append((stamp.sec * 10**9 + stamp.nanosec, [float(x) for x in u]))
        n.on_plan(plan)
        tau = {}
        for k, pos, vel in states:
            m = JointState(name=["joint1"], position=[pos], velocity=[vel])
            m.header.stamp = stamp_from_ns(k * MS)
            n.on_state(m)
            tau[k] = float(n.ctrl.dr.tau_int[0])
        assert [u for t, u in sent if t // MS in GAP] == [[0.0]] * len(GAP)         # safe torque in the gap
        assert n.diag.counts.get("bad_state_nonfinite") == len(GAP)
        assert n.dr_resyncs == 1 and n.diag.values["rejection_resyncs"] == "1"
        node_cmd = [u[0] for t, u in sent]
        ctrl = n.ctrl

    def core(resync: bool):
        """The node's controller core, stepped on the valid states only."""
        c = BaselineController(ctrl.nominal, ctrl.gains, ctrl.Ts, ctrl.torque_limit, "exact", rejection=ctrl.rejection)
        c.load_plan(q[:, None])
        c.reset()
        u, t_int = [], {}
        for k, pos, vel in states:
            if k in GAP:
                u.append(0.0)
                continue
            if resync and k == GAP.stop:
                c.dr.resync()
            u.append(float(c.step(k, np.array([pos]) * ctrl.nominal.N, np.array([vel]) * ctrl.nominal.N).u[0]))
            t_int[k] = float(c.dr.tau_int[0])
        return u, t_int

    u_rs, t_rs = core(True)
    _, t_naive = core(False)
    assert node_cmd == u_rs                                                          # bit for bit
    step = abs(tau[GAP.stop] - tau[GAP.start - 1])
    naive = abs(t_naive[GAP.stop] - t_naive[GAP.start - 1])
    before = max(abs(tau[k] - tau[k - 1]) for k in range(60, GAP.start))           # per-sample change on the move
    print(f"\n{kind}: tau_int change over the gap {step:.3g} N m with resync, {naive:.3g} without; "
          f"per-sample change before it <= {before:.3g}")
    assert step <= 2 * before and step < naive
