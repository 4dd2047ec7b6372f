"""The FANUC chirp's drift rule (procedure.drift_speeds, docs/ident.md "Drift rule"): a joint whose
angle does not enter M(q) drifts at 3 v_s at the motor, reversing inside its limits; every other
joint keeps the former 0.04 rad/s at the load (rule "fixed" everywhere)."""
import numpy as np
import pytest

from flexjoint_sim.fanuc import FanucRobot, load_config
from flexjoint_sim.ident import procedure as P


def test_only_the_first_joint_of_the_serial_arm_is_cyclic():
    cfg = load_config()
    lim = np.column_stack([cfg.limits.q_min, cfg.limits.q_max])
    assert P.cyclic_joints(FanucRobot(cfg).M_l, lim).tolist() == [True] + [False] * 5
    # a made-up inertia that depends on every angle has no cyclic joint
    assert not P.cyclic_joints(lambda q: np.diag(2.0 + np.cos(q)), lim).any()
    # gravity that depends on q1 (axis 1 not vertical) takes J1 out, though M does not depend on it
    rob = FanucRobot(cfg)
    tilted = P.cyclic_joints(rob.M_l, lim, lambda q: rob.G(q) + np.r_[np.sin(q[0]), np.zeros(5)])
    assert not tilted[0]
    assert P.cyclic_joints(rob.M_l, lim, rob.G).tolist() == [True] + [False] * 5
    # a small wrist entry of M is checked to its own scale, not the base's
    M = lambda q: np.diag([100.0, 1.0, 1.0, 1.0, 1.0, 1e-3 * (2.0 + np.cos(q[5]))])     # noqa: E731
    assert not P.cyclic_joints(M, lim)[5]


def test_stribeck_rule_speeds_and_the_fixed_rule():
    cfg = load_config()
    N, vs = np.asarray(cfg.drive.N, float), np.asarray(cfg.friction.vs, float)
    cyc = np.array([True] + [False] * 5)
    v = P.drift_speeds(N, vs, cyc, "stribeck")
    assert v[0] == pytest.approx(P.DRIFT_STRIBECK_K * vs[0] / N[0], rel=1e-12)       # J1: 3 v_s at the motor
    assert np.all(v[1:] == P.DRIFT_LOAD_SPEED)
    assert np.all(P.drift_speeds(N, vs, cyc, "fixed") == P.DRIFT_LOAD_SPEED)
    # a cyclic joint whose v_s is already below the former drift keeps the former drift
    assert P.drift_speeds(N, 1e-3 * vs, np.ones(6, bool))[0] == P.DRIFT_LOAD_SPEED
    with pytest.raises(ValueError, match="drift rule must be one of"):
        P.robot_setup("fanuc_m16ib", drift_rule="fast")
    assert np.all(P.robot_setup("fanuc_m16ib", drift_rule="fixed").bias_load_speed == P.DRIFT_LOAD_SPEED)


@pytest.mark.parametrize("duration", [50.0, 20.0])
def test_cyclic_joint_plan_slides_one_way_per_window_inside_its_limits(duration):
    rs = P.robot_setup("fanuc_m16ib")
    i = rs.index("joint1")
    plan = P.frf_plan(rs, "joint1", duration=duration)
    q = plan.positions[:, i]
    lo, hi = rs.q_limits[i]
    assert lo + P.DRIFT_MARGIN - 1e-9 <= q.min() and q.max() <= hi - P.DRIFT_MARGIN + 1e-9
    v_m = np.diff(q) / plan.Ts * rs.N[i]
    v_b = P.DRIFT_STRIBECK_K * load_config().friction.vs[i]
    assert plan.info["bias_velocity"] == pytest.approx(v_b)
    segs = plan.info["segments"]
    assert sum(b - a for a, b in segs) > 0.8 * duration / plan.Ts       # most of the chirp is analysed
    for a, b in segs:                                                    # the plan's drift is constant there
        assert np.allclose(np.abs(v_m[a:b - 1]), v_b, rtol=1e-6)
    # the other joints do not move
    others = np.delete(plan.positions, i, axis=1)
    assert np.all(others == others[0])


def test_non_cyclic_joints_keep_the_former_plan():
    new, old = P.robot_setup("fanuc_m16ib"), P.robot_setup("fanuc_m16ib", drift_rule="fixed")
    for j in ("joint2", "joint3", "joint4", "joint5", "joint6"):
        a, b = P.frf_plan(new, j, duration=5.0), P.frf_plan(old, j, duration=5.0)
        assert np.array_equal(a.positions, b.positions) and np.array_equal(a.effort, b.effort)


def test_fixed_rule_is_the_former_plan_on_j1_at_a_searched_posture():
    """The former searched-posture plan: 0.04 rad/s at the load, reversing every posture.SPAN."""
    from flexjoint_sim.ident.excitation import chirp_plan
    from flexjoint_sim.ident.posture import SPAN
    q = np.array([0.0, 0.3, 1.2, -0.4, 0.5, 0.1])
    for rule, changed in (("fixed", False), ("stribeck", True)):
        rs = P.with_overrides(P.robot_setup("fanuc_m16ib", drift_rule=rule), travel=SPAN, frf_postures={"joint1": q})
        got = P.frf_plan(rs, "joint1", duration=10.0)
        former = chirp_plan("joint1", rs.joint_names, q, float(rs.N[0]), rs.Ts, amplitude=float(rs.chirp_amplitude[0]),
                            bias_velocity=P.DRIFT_LOAD_SPEED * float(rs.N[0]), travel=SPAN, duration=10.0,
                            hold_torque=rs.hold_torque)
        same = got.positions.shape == former.positions.shape and np.array_equal(got.positions, former.positions)
        assert same != changed, rule


@pytest.mark.parametrize("v_m", np.linspace(30.0, 75.0, 19).tolist() + [40.22, -41.88])
def test_cyclic_plan_fits_its_limits_at_any_drift_speed(v_m):
    """Legs are whole samples: the travel must still converge inside the limits (40.22 rad/s used to
    stall); a negative drift starts the other way and still reverses."""
    rs = P.robot_setup("fanuc_m16ib")
    plan = P.frf_plan(rs, "joint1", bias_velocity=v_m)
    q = plan.positions[:, 0]
    lo, hi = rs.q_limits[0]
    assert lo + P.DRIFT_MARGIN - 1e-9 <= q.min() and q.max() <= hi - P.DRIFT_MARGIN + 1e-9
    v = np.diff(q) / plan.Ts * rs.N[0]
    signs = [float(np.sign(v[a:b - 1]).mean()) for a, b in plan.info["segments"]]
    assert len(signs) >= 2 and signs[0] == np.sign(v_m) and all(x == -y for x, y in zip(signs, signs[1:]))


def test_cyclic_plan_one_way_when_it_fits_and_a_given_start_is_kept():
    rs = P.robot_setup("fanuc_m16ib")
    short = P.frf_plan(rs, "joint1", duration=10.0)                 # 13 s at 0.28 rad/s fits one way
    assert short.info["travel"] is None and len(short.info["segments"]) == 1
    lo, hi = rs.q_limits[0]
    assert lo + P.DRIFT_MARGIN - 1e-9 <= short.positions[:, 0].min() <= short.positions[:, 0].max() <= hi
    a = P.frf_plan(rs, "joint1", start_offset=0.1)
    b = P.frf_plan(rs, "joint1")
    assert a.positions[0, 0] == pytest.approx(rs.frf_posture("joint1")[0] + 0.1)
    assert a.positions[0, 0] != b.positions[0, 0]
