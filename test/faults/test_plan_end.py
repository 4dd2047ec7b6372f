"""Issue 11 §4, plans end safely: after the last plan point the final point is held at standstill,
the last rows carry no filter edge artefact, and a plan cut mid-motion is ramped to rest (or
refused, plan_end:=refuse). Rows: "rest-to-rest plan, after its last point", "plan cut mid-motion".
"""
import numpy as np
import pytest

from flexjoint_control.baseline import BaselineController, PIDGains, PlanError, plan_tables
from flexjoint_control.nominal import nominal_for_robot
from flexjoint_ilc.campaign import desired_trajectory
from flexjoint_sim.params import load_single_joint_config
from flexjoint_sim.single_joint import SingleJointPlant

RN = nominal_for_robot("single_joint")
NOM, TS, N = RN.nominal, RN.Ts, float(RN.nominal.N[0])


def min_jerk(distance=0.8, duration_s=1.0):
    """A rest-to-rest move whose last point is its arrival (no dwell after it)."""
    s = np.linspace(0.0, 1.0, int(round(duration_s / TS)) + 1)
    return (distance * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5))[:, None]


def closed_loop(q_ld, extra_s=1.0, **ctrl_kw):
    """Plant core + controller core, the plan and then extra_s of hold: load angles (truth)."""
    plant = SingleJointPlant(load_single_joint_config(), seed=0)
    c = BaselineController(NOM, PIDGains(), TS, RN.torque_limit, "exact", **ctrl_kw)
    c.load_plan(q_ld)
    c.reset()
    th, dth, out = np.zeros(1), np.zeros(1), []
    for j in range(len(q_ld) + int(extra_s / TS)):
        s = plant.sense()
        th[0], dth[0] = s.th_m_enc, s.dth_m_enc
        plant.step(float(c.step(j, th, dth).u[0]))
        out.append(s.th_l)
    return np.array(out), c


@pytest.mark.parametrize("mode", ["exact", "ch6"])
def test_rest_to_rest_plan_holds_its_final_point_without_edge_artefact(mode):
    q = min_jerk()
    tb = plan_tables(NOM, q, TS, mode)
    interior = np.abs(tb.tau_ln[: len(q) - 20]).max()
    # the last rows: no spike above the motion's own feedforward (was 1.74 N·m on the last row, exact)
    assert np.abs(tb.tau_ln[-20:]).max() <= interior
    c = BaselineController(NOM, PIDGains(), TS, RN.torque_limit, mode)
    c.load_plan(q)
    c.reset()
    after = c.step(len(q) + 100, np.array([N * 0.8]), np.zeros(1))
    # standstill: F1(0) q_end = N q_end, linear torque F2F1(0) q_end = 0 (no gravity on this joint)
    assert after.q_md[0] == pytest.approx(N * 0.8, rel=1e-12)
    assert after.dq_md[0] == 0.0 and abs(after.tau_ln[0]) < 1e-12
    assert tb.q_md[-1, 0] == pytest.approx(c.tables.hold_q_md[0], abs=1e-3 * N * 0.8)


def test_plan_cut_mid_motion_is_ramped_to_rest():
    full = desired_trajectory(TS)
    q = full[: len(full) // 3]                     # cut while moving at 0.5 rad/s
    v_end = (q[-1, 0] - q[-2, 0]) / TS
    assert abs(v_end) > 0.1
    tb = plan_tables(NOM, q, TS, "exact")
    assert tb.ramp_samples > 0
    # no edge artefact: the ramp's feedforward stays within the uncut plan's (was -8856 N·m)
    assert np.abs(tb.tau_ln).max() <= np.abs(plan_tables(NOM, full, TS, "exact").tau_ln).max() * 1.05
    load, c = closed_loop(q, extra_s=1.0)
    # the load stops near the cut point (ramp: at most v_end * ramp_s / 2 further), not at -17 rad
    q_stop = c.tables.hold_q_md[0] / N
    assert abs(q_stop - q[-1, 0]) <= abs(v_end) * c.plan_ramp_s
    assert np.all(np.abs(load - q_stop) < abs(q_stop - q[0, 0]) + 0.1)
    assert abs(load[-1] - q_stop) < 2e-3


def test_plan_cut_mid_motion_refused_by_parameter():
    q = desired_trajectory(TS)[:1333]
    c = BaselineController(NOM, PIDGains(), TS, RN.torque_limit, "exact", plan_end="refuse")
    with pytest.raises(PlanError, match="does not end at rest"):
        c.load_plan(q)
    c.load_plan(desired_trajectory(TS))             # ends at rest: accepted unchanged
    assert c.tables.ramp_samples == 0
