"""Seed ch. 7 inner loops (flexjoint_control.disturbance): Q filter, gate, DOB, ARC, hand-over and
anti-windup; spec 05 B.6, B.7, B.12.3-B.12.5 and the analytic checks of C.4; the single-axis
prototype check of C.3 (issue 14, acceptance 8)."""
import numpy as np
import pytest
from scipy import signal

from flexjoint_control import disturbance as D
from flexjoint_control.baseline import BaselineController, NominalJoints, PIDGains, PlanTables
from flexjoint_control.ch7 import PROTOTYPE, single_axis

Ts = 1e-3


# ------------------------------------------------------------------------------- Q filter
def test_minus3db_constant_is_the_spec_value():
    """B.6: |Q(j w)|^2 = (1 + 9x^2)/(1 + x^2)^3 = 1/2 at x = w tau_s = 1.6425."""
    assert D.Q_X_MINUS3DB == pytest.approx(1.6425, abs=5e-5)
    np.testing.assert_allclose(D.tau_s_rule([30.0], 1.5), 1.6425 / 45.0, rtol=1e-4)   # C.3 prototype 0.0365 s
    np.testing.assert_allclose(D.tau_s_rule([30.0], 1.5, "inverse_tau"), 1 / 45.0)


@pytest.mark.parametrize("tau_s", [0.01, 0.0365, 0.2])
def test_q_filter_dc_gain_bandwidth_and_spec_coefficients(tau_s):
    """C.4: Q(1) = 1; |Q| at 1.6425/tau_s within 1 % of 1/sqrt(2) (tau_s >= 10 T); scipy's Tustin
    coefficients equal the closed form printed in B.12.3."""
    q = D.QFilter([tau_s], Ts)
    b, a = q.b[0], q.a[0]
    cond = np.abs(a).sum() / abs(a.sum())          # Q(1) = b(1)/a(1): a(1) ~ (2/(1+kappa))^3 is tiny
    assert b.sum() / a.sum() == pytest.approx(1.0, abs=64 * np.finfo(float).eps * cond)
    w = D.Q_X_MINUS3DB / tau_s
    _, h = signal.freqz(b, a, worN=[w * Ts])
    assert abs(h[0]) == pytest.approx(1 / np.sqrt(2), rel=0.01)
    k = 2 * tau_s / Ts
    cp, cm = 1 + k, 1 - k
    np.testing.assert_allclose(b, np.array([1 + 3 * k, 3 + 3 * k, 3 - 3 * k, 1 - 3 * k]) / cp ** 3, rtol=1e-9)
    np.testing.assert_allclose(a[1:], [3 * cm / cp, 3 * cm ** 2 / cp ** 2, cm ** 3 / cp ** 3], rtol=1e-9)


def test_q_filter_recursion_equals_lfilter_on_every_joint():
    """The per-sample, joint-vectorised recursion is scipy.signal.lfilter along time (to the rounding
    of a triple pole near z = 1: lfilter orders the same products differently)."""
    rng = np.random.default_rng(1)
    taus = np.array([0.02, 0.05, 0.1])
    x = rng.standard_normal((500, 3))
    q = D.QFilter(taus, Ts)
    y = np.array([q(xk) for xk in x])
    for i in range(3):
        ref = signal.lfilter(q.b[i], q.a[i], x[:, i])
        np.testing.assert_allclose(y[:, i], ref, rtol=0, atol=1e-9 * np.abs(ref).max())
    q.reset([1.0, -2.0, 0.5])                      # steady state: a constant input passes unchanged
    np.testing.assert_allclose(q(np.array([1.0, -2.0, 0.5])), [1.0, -2.0, 0.5], atol=1e-12)


# ---------------------------------------------------------------------------------- gate
def test_gate_blend_and_disable():
    g = D.LowSpeedGate([1.0, 0.0], [2.0, 0.0], 2)
    np.testing.assert_allclose(g(np.array([0.5, 0.0])), [0.0, 1.0])        # joint 2: gate disabled
    np.testing.assert_allclose(g(np.array([-1.5, 3.0])), [0.5, 1.0])
    np.testing.assert_allclose(g(np.array([7.0, 0.0])), [1.0, 1.0])


@pytest.mark.parametrize("kw,match", [
    (dict(v_off=2.0, v_on=1.0), "v_on > v_off"),
    (dict(v_off=-1.0, v_on=1.0), ">= 0"),
    (dict(v_off=np.nan, v_on=1.0), "finite"),
])
def test_gate_rejects_bad_thresholds(kw, match):
    with pytest.raises(ValueError, match=match):
        D.LowSpeedGate(n=1, **kw)


@pytest.mark.parametrize("make,match", [
    (lambda: D.DisturbanceObserver([1e-3], [0.0], [-0.01], Ts), "tau_s"),
    (lambda: D.DisturbanceObserver([0.0], [0.0], [0.01], Ts), "jn"),
    (lambda: D.AdaptiveRobust([1e-3], [0], [0.05], [0.4], [1.0], [-1.0], Ts), "d_min <= d_max"),
    (lambda: D.AdaptiveRobust([1e-3], [0], [2.0], [0.4], [-1.0], [1.0], Ts), "K_s T / J_n"),
    (lambda: D.RejectionConfig("pid"), "disturbance_rejection"),
    (lambda: D.RejectionConfig("dob", gate_mode="freeze"), "gate_mode"),
    (lambda: D.arc_bounds(np.array([[1.0, 5.0]]), [2.0, 5.0]), "headroom"),
])
def test_bad_parameters_are_refused_with_a_clear_message(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_arc_matched_gains_of_the_prototype():
    """C.3 prototype: J_n = 1.594e-3, tau_s = 0.0365 -> Gamma = 0.399, K_s = 0.0504 (damping 1)."""
    ks, gamma = D.arc_matched_gains(1.594e-3, 0.0365)
    assert float(gamma) == pytest.approx(0.399, rel=2e-3)
    assert float(ks) == pytest.approx(0.0504, rel=2e-3)
    assert float(ks) ** 2 == pytest.approx(4 * 1.594e-3 * float(gamma))     # damping factor 1 (Remark 7.4)


def test_arc_bounds_rule():
    """B.7: d_M = -d_m = min(0.5 max|tau_ff|, tau_max - max|tau_ff|), scaled."""
    ff = np.array([[1.0, -3.0], [-2.0, 1.0]])
    lo, hi = D.arc_bounds(ff, [10.0, 3.5])
    np.testing.assert_allclose(hi, [1.0, 0.5])
    np.testing.assert_allclose(lo, -hi)
    np.testing.assert_allclose(D.arc_bounds(ff, [10.0, 3.5], 0.25)[1], [0.25, 0.125])


# ------------------------------------------------------------------- closed loops, C.3 / C.4
def test_ramp_disturbance_on_the_nominal_plant():
    """C.4: PID e_ss = -r/K_2 (-1.667e-3 rad motor side for r = 0.05, K_2 = 30); DOB and ARC
    e_ss -> 0 (prototype |e| < 1e-7)."""
    ramp = lambda t: (0.05 * t, 0.0 * t)    # noqa: E731
    e = {k: single_axis(k, T=8.0, plant="rigid", disturbances=ramp)["e"] * 80.0 for k in ("none", "dob", "arc")}
    assert e["none"][-1] == pytest.approx(-0.05 / 30.0, rel=1e-6)
    assert abs(e["dob"][-1]) < 1e-7 and abs(e["arc"][-1]) < 1e-7


@pytest.fixture(scope="module")
def prototype():
    return {k: single_axis(k) for k in ("none", "dob", "arc")}


def test_single_axis_prototype_pid_and_correlation(prototype):
    """Issue 14 acceptance 8, the parts that reproduce: PID RMS within 20 % of the prototype's
    4.74e-5 rad; tau_int correlates with the PID-only tau_pid >= 0.99 (prototype 0.997 / 0.999);
    DOB and ARC are at least as good as the prototype's 1.22e-5 / 1.18e-5 rad."""
    rms = {k: v["rms"] for k, v in prototype.items()}
    print(f"\nsingle axis, 10 s: RMS PID {rms['none']:.3e}, DOB {rms['dob']:.3e}, ARC {rms['arc']:.3e} rad")
    assert rms["none"] == pytest.approx(PROTOTYPE["PID"], rel=0.20)
    for k in ("dob", "arc"):
        assert np.corrcoef(prototype[k]["tau_int"], prototype["none"]["tau_pid"])[0, 1] >= 0.99
    assert rms["dob"] <= PROTOTYPE["PID+DOB"] and rms["arc"] <= PROTOTYPE["PID+ARC"]


@pytest.mark.xfail(strict=True, reason="not reproduced: DOB and ARC come out well below the prototype's figures "
                   "(docs/results/ch7.md, prototype); the recipe does not state the prototype's trajectory, "
                   "duration or gate, and as written both loops reject the two sinusoids by |1 - Q| << 1")
def test_single_axis_prototype_dob_arc_within_20_percent(prototype):
    assert prototype["dob"]["rms"] == pytest.approx(PROTOTYPE["PID+DOB"], rel=0.20)
    assert prototype["arc"]["rms"] == pytest.approx(PROTOTYPE["PID+ARC"], rel=0.20)


# ----------------------------------------------------------------- controller integration
def _nominal(n=1):
    from flexjoint_sim.params import load_single_joint_config
    p = load_single_joint_config().plant
    return NominalJoints.from_params(*([p] * n))


def test_rejection_none_leaves_the_baseline_bit_identical():
    nom = _nominal()
    rng = np.random.default_rng(0)
    q = np.cumsum(rng.standard_normal(300)) * 1e-3
    tab = PlanTables(*(rng.standard_normal((300, 1)) for _ in range(4)))
    outs = []
    for rc in (None, D.RejectionConfig("none")):
        c = BaselineController(nom, PIDGains(), Ts, 5.0, "exact", rejection=rc)
        c.load_tables(tab)
        c.reset()
        outs.append(np.array([c.step(k, q[k:k + 1], q[k:k + 1] * 10).u for k in range(300)]))
    assert np.array_equal(outs[0], outs[1])


def test_vectorised_joints_equal_single_joint_runs():
    """n = 3 joints with different gains behave exactly as three n = 1 controllers."""
    nom3 = _nominal(3)
    kp = np.array([20.0, 30.0, 45.0])
    g3 = PIDGains(kp=kp, kv=np.array([0.2, 0.3, 0.4]), ki=np.array([0.5, 1.0, 2.0]))
    rng = np.random.default_rng(3)
    Ns = 400
    q = np.cumsum(rng.standard_normal((Ns, 3)), axis=0) * 1e-3
    tab = PlanTables(*(np.cumsum(rng.standard_normal((Ns, 3)), axis=0) * 1e-2 for _ in range(4)))
    for kind in ("dob", "arc"):
        rc = D.RejectionConfig(kind, d_min=-0.3, d_max=0.3, gate_mode="hold")
        c3 = BaselineController(nom3, g3, Ts, 5.0, "exact", rejection=rc)
        c3.load_tables(tab)
        c3.reset()
        u3 = np.array([c3.step(k, q[k], q[k] * 7).u for k in range(Ns)])
        for i in range(3):
            gi = PIDGains(kp=kp[i], kv=g3.kv[i], ki=g3.ki[i])
            c1 = BaselineController(_nominal(1), gi, Ts, 5.0, "exact", rejection=rc)
            c1.load_tables(PlanTables(*(a[:, i:i + 1] for a in (tab.q_md, tab.dq_md, tab.tau_ln, tab.tau_nl))))
            c1.reset()
            u1 = np.array([c1.step(k, q[k, i:i + 1], q[k, i:i + 1] * 7).u[0] for k in range(Ns)])
            np.testing.assert_allclose(u3[:, i], u1, rtol=0, atol=1e-12)


def test_arc_projection_keeps_the_estimate_in_bounds_and_p_at_the_predicted_level():
    """B.7 / Remark 7.5 (S7-4a in small): a constant d_l beyond d_M -> d_hat_l sits at d_M and
    p settles at (d_l - d_M)/K_s (nominal plant, PID integrator clamped at 0 so the ARC alone acts)."""
    dl, dM = 0.08, 0.02
    const = lambda t: (dl + 0 * t, 0 * t)    # noqa: E731
    r = single_axis("arc", T=4.0, plant="rigid", disturbances=const, integrator_limit=0.0,
                    rejection_overrides={"d_min": -dM, "d_max": dM})
    assert np.all(r["d_hat"] <= dM + 1e-15) and np.all(r["d_hat"] >= -dM - 1e-15)
    assert r["d_hat"][-1] == pytest.approx(dM)
    ks = float(D.arc_matched_gains(1.594e-3, D.tau_s_rule(30.0))[0])
    assert r["p"][-1] == pytest.approx((dl - dM) / ks, rel=1e-3)


@pytest.mark.parametrize("kind", ["dob", "arc"])
def test_no_windup_after_saturation(kind):
    """A 0.4 N m motor disturbance pulse of 60 ms against a 0.3 N m torque limit: with the anti-windup
    (DOB: applied torque in w; ARC: saturation deficit in I; PID: conditional integration) the error
    is back within 10 % of the unsaturated run's peak error 0.5 s after the episode ends. Negative
    controls, which wind up: the ARC's literal law (I integrates mu only) and a DOB that feeds the
    commanded instead of the applied torque into its raw disturbance sample."""
    step = lambda t: (np.where((t >= 0.5) & (t < 0.56), 0.4, 0.0), 0 * t)    # noqa: E731
    ref = single_axis(kind, T=2.0, plant="rigid", disturbances=step)
    runs = {aw: single_axis(kind, T=2.0, plant="rigid", disturbances=step, torque_limit=0.3,
                            rejection_overrides={"antiwindup": aw}) for aw in (True, False)}
    t = ref["t"]
    sat = np.abs(runs[True]["u"]) >= 0.3
    assert sat.any()                                                 # the limit was reached
    after = t >= t[sat][-1] + 0.5
    scale = np.max(np.abs(ref["e"]))
    dev = {aw: np.max(np.abs(r["e"][after] - ref["e"][after])) for aw, r in runs.items()}
    print(f"\n{kind}: deviation from the unsaturated run 0.5 s after the episode, "
          f"anti-windup {dev[True] / scale:.3f}, literal {dev[False] / scale:.3f} of the peak error")
    assert dev[True] <= 0.10 * scale
    assert dev[False] > 0.10 * scale


def test_hold_mode_hands_the_integral_over_without_a_torque_step():
    """gate_mode hold on the nominal plant with a constant 0.1 N m motor disturbance: at rest (gate
    closed) the PID integral holds it; when the move starts and the gate opens, the integral is handed
    to the estimate, so the torque stays continuous and the error stays at the PID-only level.
    Negative control: with B.12.5's fade the DOB's standstill estimate (= minus the holding torque)
    is added on top of the integral that already holds it, an error transient several times larger."""
    T, t0, L = 2.5, 1.0, 10.0                               # 10 rad motor in 1 s from t0
    t = np.arange(int(round(T / Ts))) * Ts
    x = np.clip((t - t0) / 1.0, 0.0, 1.0)
    ref = (L * x ** 3 * (10 - 15 * x + 6 * x ** 2), L * 30 * x ** 2 * (1 - x) ** 2 * (t > t0),
           L * 60 * x * (1 - x) * (1 - 2 * x) * (t > t0))
    ref = (ref[0], np.where(x < 1, ref[1], 0.0), np.where(x < 1, ref[2], 0.0))
    const = lambda tt: (0.1 + 0 * tt, 0 * tt)    # noqa: E731
    peak = {}
    for kind in ("none", "dob", "arc"):
        for mode in (("hold", "fade") if kind != "none" else ("fade",)):
            r = single_axis(kind, T=T, plant="rigid", disturbances=const, reference=ref,
                            rejection_overrides={"gate_mode": mode, "gate_v_off": 0.8, "gate_v_on": 1.6})
            opened = (r["gate"] > 0) & (t > t0)
            ke = int(np.argmax(opened)) if kind != "none" else int(np.argmax(t > t0))
            sl = slice(ke, ke + 300)
            peak[kind, mode] = np.max(np.abs(r["e"][sl]))
            if kind != "none":
                peak[kind, mode, "du"] = np.max(np.abs(np.diff(r["u"][ke - 1:ke + 40])))
    print("\npeak |e| 0.3 s after the gate opens (rad, load scale) and max |du| per sample:",
          {"/".join(k): f"{v:.2e}" for k, v in peak.items()})
    for kind in ("dob", "arc"):
        assert peak[kind, "hold"] <= 1.1 * peak["none", "fade"]
        assert peak[kind, "fade"] > 3 * peak[kind, "hold"]


def test_arc_bounds_from_each_plan_and_a_plan_without_headroom_refused():
    """bounds_from_plan (the controller node's default): B.7's rule on tau_ff = tau_ln + tau_nl of
    each loaded plan, within the torque limit; no headroom -> PlanError, the previous plan kept."""
    from flexjoint_control.baseline import PlanError
    nom = _nominal()
    rc = D.RejectionConfig("arc", bounds_from_plan=True, bound_scale=0.5)
    c = BaselineController(nom, PIDGains(), Ts, 5.0, "exact", rejection=rc)
    z = np.zeros((200, 1))
    ff = np.linspace(0.0, 1.0, 200)[:, None]
    c.load_tables(PlanTables(z, z, ff, 0.5 * ff))                 # peak |tau_ff| 1.5 N m
    lo, hi = D.arc_bounds(1.5 * ff, 5.0, 0.5)
    assert np.array_equal(c.dr.d_max, hi) and np.array_equal(c.dr.d_min, lo) and hi[0] == pytest.approx(0.375)
    assert np.array_equal(c.dr.core.d_max, hi)
    kept = c.tables
    with pytest.raises(PlanError, match="no torque headroom"):
        c.load_tables(PlanTables(z, z, 5.0 * np.ones_like(z), z))
    assert c.tables is kept
    with pytest.raises(ValueError, match="not both"):
        D.RejectionConfig("arc", bounds_from_plan=True, d_max=1.0)


@pytest.mark.parametrize("kind", ["dob", "arc"])
def test_resync_holds_the_inner_loop_torque(kind):
    """resync (the node's call after safe torque): the next sample's tau_int equals the last one
    (gate open, ARC p continued, DOB d_hat held); without it the jump in v is taken as disturbance."""
    nom = _nominal()
    Ns = 300
    v = np.full((Ns, 1), 40.0)                                    # motor rad/s, gate fully open
    q = np.cumsum(v, axis=0) * Ts
    tab = PlanTables(q + 1e-3, v, np.zeros((Ns, 1)), np.zeros((Ns, 1)))
    jumps = {}
    for resync in (True, False):
        c = BaselineController(nom, PIDGains(), Ts, 5.0, "exact", rejection=D.RejectionConfig(kind))
        c.load_tables(tab)
        c.reset()
        for k in range(100):
            c.step(k, q[k], v[k])
        before = c.dr.tau_int.copy()
        if resync:
            c.dr.resync()
        c.step(120, q[120] - 0.02, v[120] * 0.5)                 # 20 samples unseen, motor slowed
        jumps[resync] = float(abs(c.dr.tau_int - before)[0])
    assert jumps[True] < 1e-3 * jumps[False], jumps
