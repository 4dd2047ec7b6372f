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
    for j in ("joint2", "joint4", "joint6"):
        a, b = P.frf_plan(new, j, duration=5.0), P.frf_plan(old, j, duration=5.0)
        assert np.array_equal(a.positions, b.positions) and np.array_equal(a.effort, b.effort)
