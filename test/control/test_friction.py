"""Adaptive friction compensation, seed ch. 6 (spec 05 Part A, C.2, C.4)."""
import json
import math
from importlib import resources

import numpy as np
import pytest
import yaml

from flexjoint_control.baseline import BaselineController, PIDGains
from flexjoint_control.ch6 import (INDICES, Ch6Runner, Ch6Setup, check_orderings, convergence, improvements,
                                   sj_trajectory)
from flexjoint_control.friction import (Q0, Q1, FeedbackAdaptive, FrictionConfig, HybridSupervisor, JointFriction,
                                        LoadSideAdaptation, NominalLuGre)
from flexjoint_control.nominal import nominal_for_robot

Ts = 1e-3


def lugre():
    c = FrictionConfig()
    return NominalLuGre(c.beta0, c.fc_nominal, c.fs_nominal, c.vs_nominal)


# ------------------------------------------------------------------------------- analytic checks
def test_sj1_profile_limits():
    """A.9 unit test: max position 0.1, |v| 0.15, |a| 0.4, |j| 4, |s| 80, final position 0."""
    x, n_ex = sj_trajectory("sj1", Ts, 1)
    assert n_ex == 9000 and x.shape == (5, 9000)
    assert np.max(x[0]) == pytest.approx(0.1, abs=1e-9)
    for k, lim in zip(range(1, 5), (0.15, 0.4, 4.0, 80.0)):
        assert np.max(np.abs(x[k])) == pytest.approx(lim, rel=1e-9), k
    # The profile is integrated from the snap over n_ex samples, so the end velocity carries
    # rounding of order n_ex * eps * |v|max (3e-14 here); the bound keeps a 1000x margin over it
    # (measured: 1.1e-12 on one CPU, below 1e-12 on another).
    assert abs(x[0, -1]) < 1e-9
    assert abs(x[1, -1]) < 1e3 * n_ex * np.finfo(float).eps * 0.15
    # the derivatives are consistent with the position
    assert np.max(np.abs(np.gradient(x[0], Ts) - x[1])) < 1e-4


def test_ks_reconstruction():
    """C.4: Eq. (6.16) with k_s = 31.79, h = 0.2831 returns k_p = 30.0, k_v = 0.300."""
    Jm, ks, h = 5.313e-4, 31.79, 0.2831
    kp, kv = h * ks / (Jm * ks + h), Jm * ks + h
    assert kp == pytest.approx(30.0, abs=0.05) and kv == pytest.approx(0.300, abs=5e-4)
    assert FrictionConfig().ks == ks


@pytest.mark.parametrize("v", [0.01, 0.3, 3.951, 12.0, -12.0, 100.0, -100.0])
def test_exponential_bristle_step(v):
    """C.4: constant v -> z -> sgn(v) g(v)/beta0 with |z| <= F_s/beta0 at every step (Property 6.1)."""
    L = lugre()
    z, zmax = 0.0, 0.0
    for _ in range(int(200 / max(abs(v), 0.05)) + 2000):
        z = L.step(z, v, v, Ts)
        zmax = max(zmax, abs(z))
    assert zmax <= L.z_bound() * (1 + 1e-12)
    assert z == pytest.approx(math.copysign(L.g(v) / L.beta0, v), rel=1e-6)
    # static limit, Eq. (6.6): sigma0 z_ss + sigma2 v
    assert 40.0 * z + 1.114e-3 * v == pytest.approx(L.static_friction(v, 40.0, 1.114e-3), rel=1e-6)


def test_fba_sign_test():
    """A.5.4: forward motion, under-estimated friction: e_m < 0, p_m < 0 -> k0, k1 grow."""
    cfg = FrictionConfig(compensation="fb_adaptive")
    ob = FeedbackAdaptive(cfg, lugre(), Ts)
    for _ in range(50):                       # bristles deflect forward
        ob.estimate(2.0, 2.0)
        ob.update(2.0, 2.0, 0.0, True, 0.0)
    k = list(ob.K)
    ob.estimate(2.0, 2.0)
    ob.update(2.0, 2.0, -0.05, True, 0.0)     # p_m < 0
    assert ob.K[0] > k[0] and ob.K[1] > k[1] and ob.K[2] == k[2] == 0.0   # gamma_2 = 0 keeps k2


def test_zero_compensation_is_the_baseline():
    """'none' builds no compensator; FF-C with level 0 gives the baseline's torque to the bit."""
    rn = nominal_for_robot()
    q = sj_trajectory("sj1", Ts, 1)[0][0][:2000]
    base = BaselineController(rn.nominal, PIDGains(), Ts, rn.torque_limit, "ch6")
    none = BaselineController(rn.nominal, PIDGains(), Ts, rn.torque_limit, "ch6", FrictionConfig())
    ffc0 = BaselineController(rn.nominal, PIDGains(), Ts, rn.torque_limit, "ch6",
                              FrictionConfig(compensation="ff_coulomb", ffc_level=0.0))
    assert none.fr is None and ffc0.fr is not None
    rng = np.random.default_rng(1)
    for c in (base, none, ffc0):
        c.load_plan(q)
        c.reset()
    for j in range(0, 2000, 7):
        th, dth = rng.normal(size=1) * 0.01 + 80 * q[j], rng.normal(size=1)
        u = [c.step(j, th, dth).u[0] for c in (base, none, ffc0)]
        assert u[0] == u[1] == u[2]


# ------------------------------------------------------------------------------- bounds / safety
def test_estimates_driven_outside_their_bounds_stay_bounded():
    cfg = FrictionConfig(compensation="fb_adaptive", gamma=(1e3, 1e9, 1e3, 1e3, 1e3))
    ob = FeedbackAdaptive(cfg, lugre(), Ts)
    rng = np.random.default_rng(0)
    zlim = cfg.z_limit_factor * lugre().z_bound()
    for _ in range(20000):
        v = rng.normal() * 20
        F = ob.estimate(v, v)
        ob.update(v, v, rng.normal() * 50, True, 0.0)      # wild sliding variable
        assert abs(F) <= cfg.friction_limit
        for k, (lo, hi) in zip(ob.K, cfg.k_bounds):
            assert lo <= k <= hi
        assert abs(ob.z0) <= zlim and abs(ob.z1) <= zlim
    # r_l law clipped to [0, N]
    ls = LoadSideAdaptation(6e6, 80.0, (0.0, 80.0), Ts)
    for e in (1.0, -1.0):
        for _ in range(100):
            ls.update(0.1, e)
        assert ls.r == (0.0 if e > 0 else 80.0)
    # the injected load friction stays within N x friction_limit
    jf = JointFriction(FrictionConfig(compensation="hybrid", rl_init=1e6, rl_bounds=(0, 1e6)), 80.0, 31000.0,
                       5.313e-4, Ts, 10)
    jf.sup.state = Q1
    jf.motor.K = [0.0, 400.0, 0.0]
    jf.motor.z0 = 1.0
    F, _, f_l = jf.estimate(0.0, 0.0)
    assert abs(F) <= 1.0 and abs(f_l) <= 80.0


def test_reference_jump_does_not_wind_up():
    """The plan starts 0.05 rad (4 rad motor) away from the joint: the 5 N·m drive saturates for
    tens of ms. Conditional integration keeps the PI integrator (and, with the seed's ungated law,
    the adaptive parameters) from winding up, so the joint settles without a wind-up overshoot."""
    from flexjoint_sim.params import load_single_joint_config
    from flexjoint_sim.single_joint import SingleJointPlant
    cfg = load_single_joint_config()
    rn = nominal_for_robot()
    q = np.full(1500, 0.05)
    for fc in (FrictionConfig(compensation="fb_adaptive"), FrictionConfig.literal_seed(compensation="fb_adaptive"),
               FrictionConfig(compensation="hybrid")):
        plant = SingleJointPlant(cfg, seed=0)
        c = BaselineController(rn.nominal, PIDGains(), Ts, rn.torque_limit, "ch6", fc)
        c.load_plan(q)
        c.reset()
        xI, sat, em, u = [0.0], [], [], []
        for j in range(q.size):
            s = plant.sense()
            out = c.step(j, np.array([s.th_m_enc]), np.array([s.dth_m_enc]))
            plant.step(float(out.u[0]))
            xI.append(c.x_I[0])
            sat.append(out.saturated[0])
            u.append(out.u[0])
            em.append(s.th_m_enc - out.q_md[0])
            K = c.fr[0].motor.K
            assert all(lo <= k <= hi for k, (lo, hi) in zip(K, fc.k_bounds))
        xI, sat, em, u = np.array(xI), np.array(sat), np.array(em), np.array(u)
        assert sat.sum() > 20, "the jump must saturate the drive"
        # u_fb = -x_I: while saturated the integrator never moves so as to push further into it
        assert np.all((-np.diff(xI) * np.sign(u))[sat] <= 1e-15), fc
        assert np.max(np.abs(xI)) < 0.3 * PIDGains().integrator_limit  # never wound up to the clamp
        assert np.max(em) < 0.05 * 4.0                                # overshoot < 5 % of the jump
        assert np.max(np.abs(em[1000:])) < 0.02                       # settled
        assert c.fr[0].F == pytest.approx(c.fr[0].F) and abs(c.fr[0].F) <= fc.friction_limit


# ------------------------------------------------------------------------------------ supervisor
def _feed(sup, norms, n_ex=10):
    j = 0
    states = []
    for nrm in norms:
        states.append(sup.state)
        e = nrm / math.sqrt(n_ex)
        for _ in range(n_ex):
            sup.observe(j, e)
            j += 1
    return states


def test_supervisor_literal_chatters_refined_stays():
    """A.7 / A.11.9: engaging the injection lowers the motor norm by 30 %: the literal rule leaves
    q1 again (ratio outside the band), the refined rule stays."""
    norms = [1.0, 0.5, 0.49, 0.34, 0.34, 0.34, 0.34, 0.34]
    lit = _feed(HybridSupervisor(10, 0.95, 1.05, "literal"), norms)
    ref = _feed(HybridSupervisor(10, 0.95, 1.05, "refined"), norms)
    assert lit[:4] == [Q0, Q0, Q0, Q1] and Q0 in lit[4:]
    assert ref[:4] == [Q0, Q0, Q0, Q1] and all(s == Q1 for s in ref[3:])
    # refined: a clear motor-side degradation in q1 returns to q0
    sup = HybridSupervisor(10, 0.95, 1.05, "refined")
    st = _feed(sup, [1.0, 0.5, 0.49, 0.34, 0.34, 0.60, 0.5])
    assert st[5] == Q1 and st[6] == Q0


def test_supervisor_rejects_incomplete_executions():
    sup = HybridSupervisor(10, 0.95, 1.05, "literal")
    for j in list(range(0, 10)) + list(range(10, 15)) + list(range(20, 30)):   # execution 2 lost samples
        sup.observe(j, 0.1)
    assert [h.norm is None for h in sup.history] == [False, True, False]
    assert sup.state == Q0
    sup2 = HybridSupervisor(10, 0.95, 1.05, "literal")
    for j in range(30):
        sup2.observe(j, 0.0)                       # S_k = 0: guarded, no division
    assert sup2.state == Q0


def test_injection_is_smooth_and_ramped():
    """Entering q1 with a non-zero holding friction must not step the motor reference (A.11.1)."""
    jf = JointFriction(FrictionConfig(compensation="hybrid"), 80.0, 31000.0, 5.313e-4, Ts, 3000)
    jf.motor.K = [1e-3, 40.0, 0.0]
    jf.motor.z0 = 2.5e-3                            # standstill holding term k1 z_d = 0.1 N·m
    jf.sup.state = Q1
    x1s = []
    for j in range(3000):
        x1, x2 = jf.reference()
        jf.estimate(0.0, x2)
        x1s.append(x1)
    x1s = np.array(x1s)
    target = 80.0 / 31000.0 * 80.0 * jf.F
    assert x1s[-1] == pytest.approx(target, rel=1e-3)
    assert np.max(np.abs(np.diff(x1s))) < 0.01 * abs(target)      # no step: < 1 % per sample
    # literal injection (no filter, no ramp) is one switch away and does step
    jl = JointFriction(FrictionConfig(compensation="hybrid", injection_filter_hz=0.0, injection_ramp_s=0.0),
                       80.0, 31000.0, 5.313e-4, Ts, 10)
    jl.motor.K, jl.motor.z0, jl.sup.state = [1e-3, 40.0, 0.0], 2.5e-3, Q1
    jl.estimate(0.0, 0.0)
    assert jl.reference()[0] == pytest.approx(target, rel=1e-9)


def test_load_update_applies_each_sample_once_and_late():
    rn = nominal_for_robot()
    c = BaselineController(rn.nominal, PIDGains(), Ts, rn.torque_limit, "ch6",
                           FrictionConfig(compensation="hybrid", execution_length_s=0.01, adapt_min_ref_speed=0.0))
    q = np.linspace(0, 0.01, 100)
    c.load_plan(q)
    c.reset()
    c.fr[0].sup.state = Q1
    for j in range(20):
        c.step(j, np.array([80 * q[j] - 0.01]), np.array([1.0]))
    r0 = c.fr[0].load.r
    assert c.load_update(5, q[5] + 1e-4)          # a late estimate of sample 5: load ahead -> r_l falls
    r1 = c.fr[0].load.r
    assert r1 < r0 and not c.load_update(5, q[5] + 1e-4) and c.fr[0].load.r == r1
    assert not c.load_update(50, 0.0)             # not stepped yet
    assert not c.load_update(10_000, 0.0)         # outside the plan


def test_yaml_defaults_equal_config():
    text = resources.files("flexjoint_control").joinpath("config/friction.yaml").read_text()
    p = yaml.safe_load(text)["controller"]["ros__parameters"]
    d = FrictionConfig()
    for f in FrictionConfig.field_names():
        if f in ("compensation", "g_floor", "rl_init", "rl_bounds"):
            continue
        v = getattr(d, f)
        if f == "k_bounds":
            v = [x for pair in v for x in pair]
        assert (list(v) if isinstance(v, tuple) else v) == p[f], f
    assert p["friction_compensation"] == d.compensation == "none"
    assert p["rl_init"] == 80.0 and p["rl_bounds"] == [0.0, 80.0]


def test_config_validation():
    for bad in (dict(compensation="magic"), dict(hybrid_rule="x"), dict(fs_nominal=0.05),
                dict(delta_low=1.2), dict(gamma=(1, 2, 3))):
        with pytest.raises(ValueError):
            FrictionConfig(**bad)
    lit = FrictionConfig.literal_seed(compensation="hybrid")
    assert lit.adapt_min_ref_speed == 0.0 and lit.hybrid_rule == "literal"


# ------------------------------------------------------------------------- C.2 orderings (in process)
EXECUTIONS = 5      # q1 from execution 4 (refined rule), so the hybrid's last execution is in q1


@pytest.fixture(scope="module")
def ch6_results():
    """S6-0 ... S6-4 in process, true theta_l for the hybrid (a unit-level run, spec C.2)."""
    out = {}
    for comp in ("none", "ff_coulomb", "fb_adaptive", "ff_adaptive", "hybrid"):
        r = Ch6Runner(Ch6Setup(FrictionConfig(compensation=comp), executions=EXECUTIONS,
                               load_angle_source="truth")).run()
        out[r["label"]] = r
    return out


def test_required_orderings_hold(ch6_results):
    checks = check_orderings(ch6_results)
    assert {c[0] for c in checks} == {"1", "2", "3", "4", "5", "6"}
    failed = [c for c in checks if not c[2]]
    assert not failed, failed


def test_parameter_convergence_within_the_stated_executions(ch6_results):
    conv = convergence(ch6_results)
    assert conv["fba_plateau"] <= 3                       # "about 3 executions"
    assert conv["first_q1"] == 3                          # decided at the end of execution 3
    assert conv["first_q1_within_10pct"]                  # offset gone within the first q1 execution
    assert abs(conv["rl_over_N_final"] - 0.3) < 0.05      # r_l/N: 1 -> true 0.3
    fba = ch6_results["FB-A"]["log"]
    assert 38.0 < fba["k1"][-1] < 43.0                    # sigma0_hat -> beta0 = 40
    ffa = ch6_results["FF-A"]["log"]
    assert ffa["k1"][-1] > 28.0                           # moves from 20 towards 40
    hyb = ch6_results["Hybrid"]
    n = hyb["n_ex"]
    k_frozen = hyb["log"]["k1"][3 * n:]
    assert np.ptp(k_frozen) == 0.0                        # q1: Gamma = 0


def test_improvement_magnitudes_near_prototype(ch6_results):
    """Spec C.2 prototype reference (not the seed): FF-C 44.5 / 42.5 % motor, FB-A 87.3 / 80.7 %,
    FF-A 62.1 / 66.1 %; a loose band guards against regressions of the laws."""
    imp = improvements(ch6_results)
    assert 35 < imp["FF-C"]["m2"] < 55 and 35 < imp["FF-C"]["minf"] < 55
    assert imp["FB-A"]["m2"] > 75 and imp["FF-A"]["m2"] > 50
    assert imp["Hybrid"]["l2"] > 30 and all(np.isfinite(imp[v][k]) for v in imp for k in INDICES)


def test_literal_seed_laws_command_runs_and_reports(tmp_path, capsys):
    from flexjoint_control.repro_ch6 import main
    rc = main(["--only-literal", "--executions", "2", "--load-angle", "truth", "--out", str(tmp_path)])
    assert rc == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    lit = s["literal"]
    assert set(lit["improvements"]) == {"FF-C", "FB-A", "FF-A", "Hybrid"}
    assert lit["variants"]["FB-A"]["config"]["adapt_min_ref_speed"] == 0.0
    assert lit["variants"]["Hybrid"]["config"]["hybrid_rule"] == "literal"
    assert all(math.isfinite(v) for d in lit["improvements"].values() for v in d.values())
    for f in ("errors_literal.png", "friction_literal.png", "parameters_literal.png", "report.txt"):
        assert (tmp_path / f).stat().st_size > 1000, f
    text = capsys.readouterr().out
    assert "literal seed laws" in text and "(45.66 %)" in text
