"""Offline KKF + RTS smoother (flexjoint_estimation.smoother): the backward pass against filterpy's
rts_smoother, the forward pass against the plain KKF, and what smoothing buys on a simulated record."""
import math

import numpy as np
import pytest

from _est_synth import chirp, rms, simulate_linear_joint
from flexjoint_estimation.kkf import KKF, KKFConfig
from flexjoint_estimation.pipeline import EstimatorSettings, ModelInfo
from flexjoint_estimation.smoother import kkf_smooth, rts_backward

MODEL = ModelInfo(N=80.0, R_a=0.2, Ts=1e-3,
                  nominal=dict(J_m=5.313e-4, J_l=6.8, k_j=31000.0, d_j=47.0, d_m=1.114e-3, d_l=0.0, N=80.0))


@pytest.fixture(scope="module")
def lin():
    _, u = chirp(T_s=3.0)
    return simulate_linear_joint(u, seed=4)


def test_rts_backward_equals_filterpy(lin):
    """filterpy's rts_smoother has no input term, so compare on the input-free shifted problem:
    x~ = x - d with d(k+1) = A d(k) + B u(k) (a deterministic shift commutes with KF and RTS)."""
    KalmanFilter = pytest.importorskip("filterpy.kalman", reason="filterpy is an optional dev extra").KalmanFilter
    f = KKF(KKFConfig())
    f.reset(lin["theta_m_s"][0])
    kf = f.kf
    T, n = 600, kf.n
    u = lin["acc_s"][:T]
    X, Z, XO, M = np.empty((T, n)), np.empty((T, n, n)), np.empty((T, n)), np.empty((T, n, n))
    Y = np.empty((T, kf.m))
    x0, P0 = kf.x_prior.copy(), kf.M.copy()
    for k in range(T):
        f.update(lin["theta_m_s"][k], u[k], lin["gyro_s"][k])
        Y[k] = f._y
        X[k], Z[k], XO[k], M[k] = kf.x, kf.Z, kf.x_prior, kf.M
    Xs, Ps = rts_backward(kf.Ad, X, Z, XO, M)
    d = np.zeros((T, n))
    for k in range(T - 1):
        d[k + 1] = kf.Ad @ d[k] + kf.Bdu[:, 0] * u[k]
    ref = KalmanFilter(dim_x=n, dim_z=kf.m)
    ref.F, ref.H, ref.R = kf.Ad, kf.Cd, kf.R.copy()
    ref.Q = kf.Bdw @ kf.Q @ kf.Bdw.T
    ref.x, ref.P = x0.copy(), P0.copy()
    mu, cov, _, _ = ref.batch_filter(Y - d @ kf.Cd.T, update_first=True)
    xs, ps, _, _ = ref.rts_smoother(mu, cov)
    assert np.max(np.abs(mu + d - X)) < 1e-9                       # same forward pass
    assert np.max(np.abs(xs + d - Xs)) < 1e-9
    assert np.max(np.abs(ps - Ps)) < 1e-12 * np.max(np.abs(Ps)) + 1e-15


def test_forward_pass_is_the_causal_kkf_and_smoothing_helps(lin):
    ref = KKF(KKFConfig()).run(lin["theta_m_s"], lin["acc_s"], lin["gyro_s"])
    out = kkf_smooth(lin["theta_m_s"], lin["acc_s"], lin["gyro_s"], EstimatorSettings(filter="kkf_ag"), MODEL)
    assert np.max(np.abs(out["theta_l_filtered"] - ref["theta_l"])) < 1e-12
    e_f = rms(out["theta_l_filtered"] - lin["theta_l"])
    e_s = rms(out["theta_l"] - lin["theta_l"])
    print(f"RMS load-angle error: filtered {e_f:.3e}, smoothed {e_s:.3e} rad")
    assert e_s < 0.8 * e_f
    assert np.all(out["var_theta_l"] <= ref["P_diag"][:, 1] * (1 + 1e-9))   # smoothing never adds variance


def test_missing_samples_are_coasted_and_bad_input_refused(lin):
    th, acc, gy = (lin[k][:1500].copy() for k in ("theta_m_s", "acc_s", "gyro_s"))
    acc[700:710] = np.nan
    gy[900] = np.inf
    out = kkf_smooth(th, acc, gy, EstimatorSettings(filter="kkf_ag"), MODEL)
    assert out["n_coasted"] == 11 and np.all(np.isfinite(out["theta_l"]))
    assert rms(out["theta_l"] - lin["theta_l"][:1500]) < 2e-4
    with pytest.raises(ValueError, match="equal length"):
        kkf_smooth(th, acc[:-1], gy, model=MODEL)
    with pytest.raises(ValueError, match="gyro"):
        kkf_smooth(th, acc, None, EstimatorSettings(filter="kkf_ag"), MODEL)
    with pytest.raises(ValueError, match="no finite"):
        kkf_smooth(np.full(10, np.nan), acc[:10], gy[:10], model=MODEL)


def test_em_on_R_stops_at_its_fixed_point(lin):
    s = EstimatorSettings(filter="kkf_ag")
    out = kkf_smooth(lin["theta_m_s"], lin["acc_s"], lin["gyro_s"], s, MODEL, em_R=40, em_tol=1e-4)
    h = out["R_history"]
    assert len(h) < 42 and np.all(h > 0)
    assert np.all(np.abs(h[-1] - h[-2]) <= 1e-4 * h[-2])           # converged, not cut off
    assert np.array_equal(out["R_diag"], h[-1])
    # the gyro channel's R is the white gyro noise of the data: EM finds it within 20 %
    assert out["R_diag"][1] == pytest.approx(2.5251e-5, rel=0.2)
    assert math.isfinite(rms(out["theta_l"] - lin["theta_l"]))


def test_forward_pass_coasts_exactly_like_the_live_core(lin):
    """Leading encoder NaNs, a gyro outage and an accelerometer outage: the smoother's forward pass
    is the live estimator's output sample for sample (it holds the same acceleration)."""
    from flexjoint_estimation.pipeline import EstimatorCore
    T, R_A, G = 1200, MODEL.R_a, 9.81
    th = lin["theta_m_s"][:T].copy()
    a = lin["acc_s"][:T].copy()
    gy = lin["gyro_s"][:T].copy()
    th[:5] = np.nan
    gy[300:305] = np.nan
    a[305:310] = np.nan
    # the smoother takes R as given (its caller chooses R11); the live core the same way
    fixed = EstimatorSettings(filter="kkf_ag", R11_mode="fixed")
    core = EstimatorCore(fixed, MODEL)
    est = []
    for k in range(T):
        t = 10**9 + k * 1_000_000
        est += core.push("js", t, (("joint1",), [th[k] / 80.0], [0.0]))
        est += core.push("imu1", t, (gy[k], True, a[k] * R_A + G))
        est += core.push("imu2", t, a[k] * R_A - G)
    est += core.flush()
    acc = ((a * R_A + G) + (a * R_A - G)) * (1.0 / (2.0 * R_A))       # the core's Eq. (2.37)
    out = kkf_smooth(th, acc, gy, fixed, MODEL)
    assert np.isnan(out["theta_l_filtered"][:5]).all() and np.isnan(out["theta_l"][:5]).all()
    assert len(est) == T - 5 and {e.mode for e in est} == {"kkf_ag"}
    ref = np.array([e.theta_l for e in est])
    assert np.max(np.abs(out["theta_l_filtered"][5:] - ref)) < 1e-12
    assert np.all(np.isfinite(out["theta_l"][5:]))


def test_compiled_passes_equal_the_per_sample_loop(lin):
    """Clean records go through batch.kf_pass + batch.rts_pass; the numpy loop is the reference."""
    from flexjoint_estimation import smoother
    from flexjoint_estimation.batch import rts_pass
    th, acc, gy = lin["theta_m_s"][:2000], lin["acc_s"][:2000], lin["gyro_s"][:2000]
    s = EstimatorSettings(filter="kkf_ag")
    fast = kkf_smooth(th, acc, gy, s, MODEL, em_R=3)
    slow = kkf_smooth(th, acc, gy, s, MODEL, em_R=3, compiled=False)
    for k in ("theta_l", "dtheta_l", "theta_l_filtered"):
        assert np.max(np.abs(fast[k] - slow[k])) < 1e-12, k
    assert np.allclose(fast["var_theta_l"], slow["var_theta_l"], rtol=1e-9, atol=0)
    assert np.allclose(fast["R_diag"], slow["R_diag"], rtol=1e-9, atol=0)
    # rts_pass against the numpy recursion on the same forward pass
    X, Z, Xs, Ps, Y, kf = smoother._pass("kkf_ag", s, MODEL, th, acc, gy, np.isfinite(gy), 0, None, False)
    XO = np.array([kf.Ad @ x for x in X])   # not the stored priors: rebuild them independently
    XO += kf.Bdu[:, 0] * acc[:, None]
    Mf = np.array([kf.Ad @ z @ kf.Ad.T + kf._BQBt for z in Z])
    a1, b1 = rts_pass(kf.Ad, X, Z, XO, Mf)
    a2, b2 = rts_backward(kf.Ad, X, Z, XO, Mf)
    assert np.max(np.abs(a1 - a2)) < 1e-12 and np.max(np.abs(b1 - b2)) < 1e-15
