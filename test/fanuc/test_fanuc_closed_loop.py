"""In-process closed loop of the arm with the controller node's core (flexjoint_control.baseline):
gravity-on hold of the home posture (issue 3 acceptance), ch. 7 TCP-1 tracking, and the plant
node's FANUC adapter pieces that need no DDS."""
import numpy as np
import pinocchio as pin
import pytest

from flexjoint_control.baseline import BaselineController, PIDGains
from flexjoint_control.nominal import nominal_for_robot
from flexjoint_sim import cartesian as C
from flexjoint_sim import fanuc

SCALAR = PIDGains(kp=25.0, kv=0.15, ki=0.5)     # one scalar set stable on all six joints (-p kp:=25 ...)


def rule_gains(cfg):
    """Spec 05 B.5 per-joint rule (the controller node's default for the arm, nominal.b5_gains)."""
    return nominal_for_robot("fanuc_m16ib").gains


def closed_loop(cfg, plan: C.ArmPlan, gains, seed=3):
    rn = nominal_for_robot("fanuc_m16ib")
    ctrl = BaselineController(rn.nominal, gains, rn.Ts, rn.torque_limit, "exact")
    ctrl.load_plan(plan.positions, plan.effort)
    ctrl.reset()
    arm = fanuc.FlexibleArm(cfg, seed=seed)
    m = arm.reset(q_l=plan.q[0], seed=seed)
    Ns = plan.n_samples
    ql, p = np.zeros((Ns, 6)), np.zeros((Ns, 3))
    for k in range(Ns):
        ql[k], p[k] = m.truth.q_l, m.truth.tcp_position
        m = arm.step(ctrl.step(k, m.q_m, m.dq_m).u)
    assert not arm.tripped
    return ql, p


P_B = [-0.343, 1.602, -0.763, 0.0, -0.840, 2.799]   # TCP-1 via point B (arm reaching forward-down)


def hold_plan(cfg, robot, T=2.0, feedforward="gravity", q=None):
    q = cfg.q_home if q is None else np.asarray(q, float)
    p, R = robot.fk(q, "tcp")[0], robot.fk(q, "flange")[1]
    path = C.TcpPathBuilder(1e-3, p, R0=R).rest(T).build()
    return C.arm_plan(path, cfg, robot, q_seed=q, feedforward=feedforward,
                      deflection_compensation=feedforward != "none")


@pytest.mark.parametrize("gains,posture", [("rule", "home"), ("scalar", "home"), ("scalar", "P_B")])
def test_pid_holds_posture_under_gravity(cfg, robot, gains, posture):
    """Gravity on, the PID (+ gravity feedforward G(q)/N in the plan) holds q_h (and TCP-1's P_B)
    for 2 s: every load-side joint stays within 1e-3 rad (truth)."""
    g = rule_gains(cfg) if gains == "rule" else SCALAR
    q = cfg.q_home if posture == "home" else np.array(P_B)
    pl = hold_plan(cfg, robot, q=q)
    np.testing.assert_allclose(pl.q, np.broadcast_to(q, pl.q.shape), atol=1e-9)
    ql, _ = closed_loop(cfg, pl, g)
    dev = np.abs(ql - q).max(axis=0)
    print(f"\nhold {posture} 2 s ({gains} gains): max |q_l - q| per joint {dev.round(6)} rad")
    assert dev.max() < 1e-3


def test_hold_without_gravity_feedforward_sags(cfg, robot):
    """Negative control: the same PID without the feedforward (integrator clamped at 1 N m < the
    1.5 N m that J2/J3 need) lets the arm sag by more than 1e-3 rad."""
    pl = hold_plan(cfg, robot, T=1.0, feedforward="none")
    ql, _ = closed_loop(cfg, pl, SCALAR)
    assert np.abs(ql - cfg.q_home).max() > 1e-3


def test_ch7_tcp1_tracking_in_process(cfg, robot):
    """Spec 05 B.10 TCP-1 (800 mm/s, 3000 mm/s^2) with PID + gravity feedforward: millimetre-level
    TCP tracking; the full rigid-body (RNEA) feedforward does at least as well."""
    path = C.ch7_tcp1()
    err = {}
    for ff in ("gravity", "rnea"):
        pl = C.arm_plan(path, cfg, robot, feedforward=ff)
        _, p = closed_loop(cfg, pl, SCALAR)
        e = np.linalg.norm(p - path.p, axis=1)
        err[ff] = (np.sqrt(np.mean(e ** 2)), e.max())
    print(f"\nTCP-1 TCP error RMS/max (mm): gravity {err['gravity'][0] * 1e3:.2f}/{err['gravity'][1] * 1e3:.2f}, "
          f"rnea {err['rnea'][0] * 1e3:.2f}/{err['rnea'][1] * 1e3:.2f}")
    assert err["gravity"][0] < 2e-3 and err["gravity"][1] < 6e-3
    assert err["rnea"][0] <= err["gravity"][0] * 1.05


def test_plant_node_quaternion_and_adapter():
    from flexjoint_sim.plant_adapters import FanucAdapter, _quat
    rng = np.random.default_rng(0)
    for _ in range(200):
        R = pin.exp3(rng.normal(size=3) * rng.uniform(0, 3))
        x, y, z, w = _quat(R)
        q = pin.Quaternion(w, x, y, z)
        np.testing.assert_allclose(q.toRotationMatrix(), R, atol=1e-12)
        assert w >= 0 and abs(np.linalg.norm([x, y, z, w]) - 1) < 1e-12
    ad = FanucAdapter(None, 0)
    assert ad.joint_names == tuple(f"joint{i + 1}" for i in range(6)) and ad.n == 6
    np.testing.assert_allclose(ad.sense().truth.q_l, ad.cfg.q_home)
    q0 = [0.062, 1.695, -0.277, 0.0, -1.418, 3.204]
    ad.set_initial_positions(q0, 1)
    np.testing.assert_allclose(ad.sense().truth.q_l, q0)
    tau = ad.step(ad.arm.gravity_hold_torque())
    assert tau.shape == (6,)
    with pytest.raises(ValueError, match="joint limits"):
        ad.set_initial_positions([0, 4.0, 0, 0, 0, 0], 1)
    with pytest.raises(ValueError, match="6 finite"):
        ad.set_initial_positions([0, 1.0], 1)
