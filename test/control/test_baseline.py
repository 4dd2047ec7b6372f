"""Baseline controller core (seed ch. 6 Eqs. 6.7-6.9, ch. 8 Eq. 8.3)."""
import numpy as np
import pytest
from scipy import signal
from scipy.linalg import expm

from flexjoint_control.baseline import (BaselineController, NominalJoints, PIDGains, PlanError,
                                        feedforward_filters, plan_tables)
from flexjoint_sim.model.lti import apply_rational, centred_derivative

TABLE_2_1 = dict(N=80.0, Jm=5.313e-4, Jl=6.8, kj=31000.0, dj=47.0, dm=1.114e-3, dl=0.0)
Ts = 1e-3


def nominal(**over):
    p = dict(TABLE_2_1, **over)
    return NominalJoints(**{k: np.array([v]) for k, v in p.items()})


def smooth_move(T=4.0, amp=0.8):
    """A C^inf rest-to-rest move (so centred differences are accurate)."""
    t = np.arange(0, T + Ts / 2, Ts)
    s = np.clip((t - 0.5) / 2.5, 0, 1)
    bump = np.where((s > 0) & (s < 1), np.exp(-1.0 / np.maximum(s * (1 - s), 1e-12)), 0.0)
    c = np.cumsum(bump)
    return t, amp * c / c[-1]


def two_mass(p):
    """Eq. (2.12) A_c, B_uc written out independently of the project code."""
    N, Jm, Jl, kj, dj, dm, dl = (p[k] for k in ("N", "Jm", "Jl", "kj", "dj", "dm", "dl"))
    A = np.array([[0, 1, 0, 0],
                  [-kj / (N**2 * Jm), -(dm + dj / N**2) / Jm, kj / (N * Jm), dj / (N * Jm)],
                  [0, 0, 0, 1],
                  [kj / (N * Jl), dj / (N * Jl), -kj / Jl, -(dj + dl) / Jl]])
    B = np.array([[0], [1 / Jm], [0], [0]])
    return A, B


def test_ch6_equals_exact_without_damping():
    nom = nominal(dj=0.0, dm=0.0, dl=0.0)
    (b1, a1), (b2, a2) = feedforward_filters(nom, 0, "ch6")
    (c1, e1), (c2, e2) = feedforward_filters(nom, 0, "exact")
    for w in (1.0, 30.0, 200.0):
        s = 1j * w
        assert np.polyval(b1, s) / np.polyval(a1, s) == pytest.approx(np.polyval(c1, s) / np.polyval(e1, s), rel=1e-12)
        assert np.polyval(b2, s) / np.polyval(a2, s) == pytest.approx(np.polyval(c2, s) / np.polyval(e2, s), rel=1e-12)


def closed_loop_error(mode, sub=10):
    """Track a smooth move on the linear two-mass plant (ZOH input, sub-sampled) with the PID."""
    t, q = smooth_move()
    A, B = two_mass(TABLE_2_1)
    Az, Bz, *_ = signal.cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), Ts / sub, method="zoh")
    c = BaselineController(nominal(), PIDGains(), Ts, torque_limit=50.0, feedforward=mode or "exact")
    c.load_plan(q)
    c.reset()
    if mode is None:
        c.tables.tau_ln[:] = 0.0          # feedback only (reference still from F1)
    x = np.zeros(4)
    e = np.zeros_like(q)
    for j in range(len(q)):
        e[j] = q[j] - x[2]
        u = c.step(j, np.array([x[0]]), np.array([x[1]])).u[0]
        for _ in range(sub):
            x = Az @ x + Bz[:, 0] * u
    return np.max(np.abs(e))


def test_feedforward_on_the_linear_plant():
    """Eq. (8.3) with the true parameters nearly inverts the plant; ch6 (damping neglected) is
    better than feedback alone but clearly worse than exact (measured: 2.8e-7, 4.0e-5, 1.7e-4 rad)."""
    e_exact, e_ch6, e_fb = closed_loop_error("exact"), closed_loop_error("ch6"), closed_loop_error(None)
    assert e_exact < 1e-6
    assert e_exact < 0.2 * e_ch6 and e_ch6 < 0.5 * e_fb


def test_feedforward_frequency_response():
    """F1 and F2F1 applied to a steady sinusoid have the gain and phase of the rational filters."""
    nom = nominal()
    w = 2 * np.pi * 3.0
    t = np.arange(0, 6, Ts)
    x = np.sin(w * t) * np.clip(t / 1.0, 0, 1) ** 4  # slow fade-in from rest
    for mode in ("ch6", "exact"):
        (b1, a1), (b2, a2) = feedforward_filters(nom, 0, mode)
        for b, a in ((b1, a1), (b2, a2)):
            y = apply_rational(b, a, x, Ts)
            H = np.polyval(b, 1j * w) / np.polyval(a, 1j * w)
            sel = (t > 3.0) & (t < 5.9)   # steady state, away from the record's end
            ref = np.abs(H) * np.sin(w * t + np.angle(H))
            assert np.max(np.abs(y[sel] - ref[sel])) < 2e-3 * np.abs(H)


def test_pid_signs_and_integrator_clamp():
    c = BaselineController(nominal(), PIDGains(), Ts, torque_limit=5.0)
    c.load_plan(np.zeros(10))
    c.reset()
    out = c.step(0, np.array([0.01]), np.array([0.0]))     # motor ahead of reference
    assert out.u[0] < 0 and out.tau_fb[0] == pytest.approx(-(0.3 * 30 * 0.01 + 1e-3 * 1.0 * 30 * 0.01))
    for _ in range(100000):
        c.step(0, np.array([1.0]), np.array([0.0]))
    assert abs(c.x_I[0]) <= PIDGains().integrator_limit + 1e-12


def test_no_windup_in_saturation():
    c = BaselineController(nominal(), PIDGains(ki=50.0, integrator_limit=100.0), Ts, torque_limit=0.5)
    c.load_plan(np.zeros(10))
    c.reset()
    for _ in range(2000):
        out = c.step(0, np.array([5.0]), np.array([0.0]))   # huge error -> saturated
        assert abs(out.u[0]) <= 0.5 + 1e-12
    assert out.saturated[0]
    assert abs(c.x_I[0]) < 1.0  # frozen instead of winding up to the 100 N·m clamp


def test_plan_end_holds_final_point():
    """After the last point: the final point at standstill (F1(0) = N, linear torque F2F1(0) = 0)."""
    nom = nominal()
    c = BaselineController(nom, PIDGains(), Ts)
    q = np.concatenate([np.linspace(0, 0.1, 50), np.full(300, 0.1)])        # ends at rest
    c.load_plan(q)
    c.reset()
    o1 = c.step(10_000, np.array([0.0]), np.array([0.0]))
    assert c.tables.ramp_samples == 0
    assert o1.q_md[0] == pytest.approx(nom.N[0] * 0.1, rel=1e-12) and o1.dq_md[0] == 0.0 and o1.tau_ln[0] == 0.0
    assert c.tables.q_md[-1, 0] == pytest.approx(o1.q_md[0], rel=1e-9)   # the table has settled into it


@pytest.mark.parametrize("bad", [np.full(10, np.nan), np.zeros((10, 2)), np.zeros(3)])
def test_bad_plans_rejected(bad):
    c = BaselineController(nominal(), PIDGains(), Ts)
    with pytest.raises(PlanError):
        c.load_plan(bad)


def test_hold_without_plan_and_safe_torque():
    c = BaselineController(nominal(), PIDGains(), Ts)
    out = c.step(None, np.array([0.3]), np.array([0.0]))
    assert out.q_md[0] == 0.3 and abs(out.u[0]) < 1e-12
    assert np.all(c.safe_torque() == 0.0)


def test_centred_derivative_exact_on_polynomials():
    """Each stencil is exact for polynomials of degree order+1 (error term ∝ f^(order+2))."""
    t = np.arange(-0.05, 0.05, Ts)
    cases = ((1, 5 * t**2 - t, 10 * t - 1), (2, t**3 + t**2, 6 * t + 2),
             (3, t**4 - 2 * t**3, 24 * t - 12), (4, 2 * t**5 + t**4, 240 * t + 24))
    for order, x, ref in cases:
        d = centred_derivative(x, order, Ts)
        assert np.allclose(d[4:-4], ref[4:-4], rtol=1e-6, atol=1e-6 * abs(ref).max())


def test_fanuc_default_gains_follow_spec05_b5_rule():
    """Spec 05 B.5 printed values for the proposed M-16iB parameters."""
    from flexjoint_control.nominal import nominal_for_robot
    g = nominal_for_robot("fanuc_m16ib").gains
    assert np.allclose(g.kp, [18.8, 20.9, 25.2, 31.4, 31.4, 41.9], atol=0.05)
    assert np.allclose(g.kv, [0.287, 0.524, 0.249, 0.0623, 0.0687, 0.0490], rtol=3e-3)
    assert np.allclose(g.ki, [0.648, 1.318, 0.751, 0.235, 0.259, 0.247], rtol=5e-3)
    assert nominal_for_robot("single_joint").gains == PIDGains()       # seed ch. 6 testbed gains


def test_b5_gains_are_stable_on_each_joints_two_mass_model():
    """Closed loop of the continuous two-mass model (7.1) with C(s) = (K_v + K_i/s)(s + K_p):
    every pole in the open left half-plane, per joint, at the home-posture nominal."""
    from flexjoint_control.nominal import nominal_for_robot
    from flexjoint_sim.model.twomass import plant_tf
    rn = nominal_for_robot("fanuc_m16ib")
    g = rn.gains
    for i in range(6):
        num, den = plant_tf(rn.nominal, i, "Pmu")
        # C = (kv s + ki)(s + kp) / s ;  1 + C P = 0  ->  s*den + (kv s + ki)(s + kp) num = 0
        c_num = np.polymul([g.kv[i], g.ki[i]], [1.0, g.kp[i]])
        char = np.polyadd(np.polymul([1.0, 0.0], den), np.polymul(c_num, num))
        assert np.all(np.roots(char).real < 0), i
