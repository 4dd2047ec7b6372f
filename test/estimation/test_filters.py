"""KKF / DKF behaviour on synthetic data (spec 02 §2.5, §3.5-§3.6, §4.5-§4.8, §6.2)."""
import math

import numpy as np
import pytest

from _est_synth import B_A_TRUE, B_V_TRUE, kinematic_motion, rms, simulate_linear_joint
from flexjoint_estimation.baselines import torsion_baseline
from flexjoint_estimation.dkf import DKF, DKFConfig
from flexjoint_estimation.kkf import KKF, KKFConfig, combine_accelerometers

BIAS_TOL = 0.10      # spec §8.5 / A7: |mean(b_hat - b)| over the last 5 s <= 10 % of b


def test_combine_accelerometers_cancels_gravity():
    R_a, g = 0.25, 9.81
    th = np.linspace(-1.5, 1.5, 50)
    dd = np.sin(3 * th)
    a1 = R_a * dd + g * np.cos(th)                               # Eq. (2.36a)
    a2 = R_a * dd - g * np.cos(th)                               # Eq. (2.36b)
    np.testing.assert_allclose(combine_accelerometers(a1, a2, R_a), dd, atol=1e-13)
    assert combine_accelerometers(1.0, 0.5, 0.25) == pytest.approx(3.0)
    with pytest.raises(ValueError):
        combine_accelerometers(1.0, 1.0, 0.0)


def test_torsion_baseline():
    assert torsion_baseline(8.0, 80) == pytest.approx(0.1)
    np.testing.assert_allclose(torsion_baseline(np.array([0.0, 80.0]), 80.0), [0.0, 1.0])
    with pytest.raises(ValueError):
        torsion_baseline(1.0, 0)


def test_foh_prefilter_exact_for_ramp():
    """FOH is exact for piecewise-linear input: ramp response of alpha/(s+alpha)."""
    f = KKF(KKFConfig(beta=1.0))
    c, Ts, a = 2.0, 1e-3, f.alpha
    f.reset(0.0)
    for k in range(1, 300):
        f.step(c * k * Ts, 0.0, 0.0)
        t = k * Ts
        exact = c * (t - (1 - math.exp(-a * t)) / a)
        assert f.theta_mf == pytest.approx(exact, rel=1e-10, abs=1e-15)
    z = KKF(KKFConfig(prefilter="zoh"))
    z.reset(0.0)
    for k in range(1, 300):
        z.step(c * k * Ts, 0.0, 0.0)
    lag = (f.theta_mf - z.theta_mf) / c                          # ~ half a sample
    assert lag == pytest.approx(Ts / 2, rel=0.05)


def test_reset_and_auto_reset_semantics():
    f = KKF()
    assert not f.initialised
    f.reset(1.6)
    np.testing.assert_allclose(f.kf.x_prior, [0.02, 0.02, 0, 0, 0])
    np.testing.assert_allclose(np.diag(f.kf.M), [1e-8, 1e-8, 1e-4, 1e-2, 4e-4])  # §4.8
    g = KKF()
    e = g.step(1.6, 0.0, 0.0)                                    # at rest: stays at 1.6/N
    assert g.initialised and e.theta_l == pytest.approx(0.02, abs=1e-12)
    d = DKF()
    d.reset(1.6)
    np.testing.assert_allclose(d.kf.x_prior, [1.6, 0, 0.02, 0, 0, 0])          # §3.6
    np.testing.assert_allclose(np.diag(d.kf.M), [1e-8, 1e-4, 1e-8, 1e-4, 1e-2, 4e-4])


def test_load_estimate_fields():
    f = KKF(KKFConfig(use_gyro=False))
    e = f.step(0.0, 0.1)
    assert math.isnan(e.b_v) and e.P_diag.shape == (4,) and e.innovation.shape == (1,)
    assert e.var_theta_l == e.P_diag[1] and e.k == 0
    e2 = f.step(0.0, 0.1)
    assert e2.k == 1 and e2.b_a == -e2.x[3]                      # b_a = -x_4 (spec §4.3)
    e.P_diag[:] = -1.0                                           # returned arrays are copies
    assert np.all(f.kf.Z.diagonal() > 0)
    d = DKF(DKFConfig(use_gyro=False))
    e = d.step(0.0, 0.0, None, 0.0)
    assert math.isnan(e.b_v) and not math.isnan(e.b_a) and e.P_diag.shape == (5,)
    de = DKF(DKFConfig(use_gyro=False, use_acc=False)).step(0.0, 0.0)
    assert math.isnan(de.b_a) and math.isnan(de.b_v)


def test_kkf_bias_estimation_synthetic():
    d = kinematic_motion(T_s=15.0, seed=7)
    for use_gyro in (True, False):
        f = KKF(KKFConfig(use_gyro=use_gyro))
        o = f.run(d["theta_m_s"], d["acc_s"], d["gyro_s"] if use_gyro else None)
        last = slice(-5000, None)
        assert abs(o["b_a"][last].mean() - B_A_TRUE) <= BIAS_TOL * B_A_TRUE
        if use_gyro:
            assert abs(o["b_v"][last].mean() - B_V_TRUE) <= BIAS_TOL * B_V_TRUE


def test_kkf_s3cal_tuning_beats_torsion_on_quasistatic_torsion():
    """Spec §8.8 lesson 2 / A9 spirit on synthetic kinematics: with the S3-cal pseudo-
    measurement variance (1e-4 rad^2, beta 0.5) the KKF-AG removes most of the
    quasi-static torsion J_l ddtheta_l / k_j that theta_m/N carries (A9: < 0.6 Torsion);
    with the literal R11 = 8.2e-9 it merely follows theta_m/N."""
    d = kinematic_motion(T_s=10.0, seed=7)
    tors = rms((torsion_baseline(d["theta_m_s"], 80.0) - d["theta_l"])[2000:])
    cal = KKF(KKFConfig(beta=0.5, R=(1e-4, 2.5251e-5)))
    e_cal = rms(cal.run(d["theta_m_s"], d["acc_s"], d["gyro_s"])["theta_l"][2000:]
                - d["theta_l"][2000:])
    lit = KKF(KKFConfig(beta=0.5))
    e_lit = rms(lit.run(d["theta_m_s"], d["acc_s"], d["gyro_s"])["theta_l"][2000:]
                - d["theta_l"][2000:])
    assert e_cal < 0.6 * tors
    assert e_lit > 0.6 * tors


def test_kkf_bias_estimation_fails_without_bias_states_being_driven():
    """Guard that the bias test can fail: with zero bias process noise and a tiny
    initial bias covariance the b_v estimate cannot move to the true value."""
    d = kinematic_motion(T_s=5.0, seed=7)
    f = KKF(KKFConfig(Q=(3.2841e-3, 1e-12, 1e-12), M0=(1e-8, 1e-8, 1e-4, 1e-12, 1e-12)))
    o = f.run(d["theta_m_s"], d["acc_s"], d["gyro_s"])
    assert abs(o["b_v"][-1000:].mean() - B_V_TRUE) > BIAS_TOL * B_V_TRUE


def test_dkf_bias_estimation_synthetic():
    t = np.arange(15000) * 1e-3
    u = 0.15 * np.sin(2 * np.pi * 0.7 * t) + 0.08 * np.sin(2 * np.pi * 3.1 * t)
    d = simulate_linear_joint(u, seed=8)
    for use_gyro in (True, False):
        f = DKF(DKFConfig(use_gyro=use_gyro))
        o = f.run(d["theta_m_s"], d["u"], d["gyro_s"] if use_gyro else None, d["acc_s"])
        last = slice(-5000, None)
        assert abs(o["b_a"][last].mean() - B_A_TRUE) <= BIAS_TOL * B_A_TRUE
        if use_gyro:
            assert abs(o["b_v"][last].mean() - B_V_TRUE) <= BIAS_TOL * B_V_TRUE
        assert rms(o["theta_l"][2000:] - d["theta_l"][2000:]) < 5e-5


def test_dkf_config_from_plant():
    spec_names = dict(N=80, Jm=5.313e-4, Jl=6.8, kj=31000.0, dj=47.0, dm=1.114e-3, dl=0.0)
    c = DKFConfig.from_plant(spec_names, use_gyro=False)
    assert c.J_l == 6.8 and c.k_j == 31000.0 and not c.use_gyro

    class P:
        J_m, J_l, k_j, d_j, d_m, d_l, N = 1e-3, 2.0, 100.0, 1.0, 0.0, 0.0, 10.0
    assert DKFConfig.from_plant(P()).N == 10.0
    with pytest.raises(ValueError):
        DKFConfig.from_plant(dict(N=80))
    with pytest.raises(ValueError):
        DKF(DKFConfig(J_l=0.0))


def test_kkf_options():
    assert KKF(KKFConfig(alpha_convention="beta_fb_rad_s", beta=0.5)).alpha == pytest.approx(8.25)
    with pytest.raises(ValueError):
        KKF(KKFConfig(prefilter="cubic"))
    d = kinematic_motion(T_s=2.0, seed=1)
    ref = KKF().run(d["theta_m_s"], d["acc_s"], d["gyro_s"])["theta_l"]
    tus = KKF(KKFConfig(prefilter="tustin")).run(d["theta_m_s"], d["acc_s"], d["gyro_s"])["theta_l"]
    assert np.abs(tus - ref).max() < 1e-4                        # acceptable alternative
