"""KF core: equality with filterpy, stationary covariance, Joseph form, steady-state
freeze, bad-input policy (spec 02 §3.5, §3.7, §4.7)."""
import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from _est_synth import chirp, kinematic_motion, simulate_linear_joint
from flexjoint_estimation.dkf import DKF, DKFConfig
from flexjoint_estimation.kalman import DiscreteKalmanFilter
from flexjoint_estimation.kkf import KKF, KKFConfig


def filterpy_reference(Ad, Bdu, Bdw, Cd, Q, R, x0, M0, Y, U):
    """Same discrete model in filterpy: update with y(k), record, then predict with u(k)."""
    KalmanFilter = pytest.importorskip("filterpy.kalman", reason="filterpy is an optional dev extra").KalmanFilter
    n, m = Ad.shape[0], Cd.shape[0]
    kf = KalmanFilter(dim_x=n, dim_z=m, dim_u=1)
    kf.F, kf.B, kf.H = Ad.copy(), Bdu.reshape(n, 1).copy(), Cd.copy()
    kf.Q, kf.R = Bdw @ Q @ Bdw.T, R.copy()
    kf.x, kf.P = np.asarray(x0, float).reshape(n, 1), M0.copy()
    X, P = np.empty((len(U), n)), np.empty((len(U), n, n))
    for k in range(len(U)):
        kf.update(np.asarray(Y[k], float).reshape(m, 1))
        X[k], P[k] = kf.x[:, 0], kf.P
        kf.predict(u=np.array([[U[k]]]))
    return X, P


def foh_prefilter(theta, alpha, Ts):
    """Spec §4.5 FOH pre-filter written out independently of the module."""
    a = math.exp(-alpha * Ts)
    b0 = 1 - (1 - a) / (alpha * Ts)
    b1 = (1 - a) / (alpha * Ts) - a
    out = np.empty_like(theta)
    prev_f = prev = theta[0]
    for k, th in enumerate(theta):
        prev_f = a * prev_f + b0 * th + b1 * prev
        prev = th
        out[k] = prev_f
    return out


@pytest.fixture(scope="module")
def kin():
    return kinematic_motion(T_s=2.0, seed=3)


@pytest.fixture(scope="module")
def lin():
    t, u = chirp(T_s=2.0)
    return simulate_linear_joint(u, seed=4)


@pytest.mark.parametrize("use_gyro", [True, False])
@pytest.mark.parametrize("beta", [1.0, 0.5])
def test_kkf_equals_filterpy(kin, use_gyro, beta):
    f = KKF(KKFConfig(use_gyro=use_gyro, beta=beta))
    th, acc, gy = kin["theta_m_s"], kin["acc_s"], kin["gyro_s"]
    f.reset(th[0])
    ests = [f.step(th[k], acc[k], gy[k] if use_gyro else None) for k in range(len(th))]
    mf = foh_prefilter(th, f.alpha, 1e-3) / 80.0
    Y = np.column_stack([mf, gy]) if use_gyro else mf[:, None]
    x0 = np.r_[th[0] / 80, th[0] / 80, np.zeros(3 if use_gyro else 2)]
    X, P = filterpy_reference(f.Ad, f.Bdu, f.Bdw, f.Cd, f.Q, f.R, x0, f.kf.M1, Y, acc)
    Xm = np.array([e.x for e in ests])
    np.testing.assert_allclose(Xm, X, rtol=0, atol=1e-9)
    np.testing.assert_allclose([e.theta_l for e in ests], X[:, 1], atol=1e-9)
    np.testing.assert_allclose([e.b_a for e in ests], -X[:, 3], atol=1e-9)
    Pd = np.array([e.P_diag for e in ests])
    Pref = np.einsum("kii->ki", P)
    np.testing.assert_allclose(Pd, Pref, rtol=1e-7, atol=0)


@pytest.mark.parametrize("use_gyro", [True, False])
def test_dkf_equals_filterpy(lin, use_gyro):
    f = DKF(DKFConfig(use_gyro=use_gyro))
    th, u, gy, acc = lin["theta_m_s"], lin["u"], lin["gyro_s"], lin["acc_s"]
    ests = [f.step(th[k], u[k], gy[k] if use_gyro else None, acc[k]) for k in range(len(th))]
    Y = np.column_stack([th, gy, acc]) if use_gyro else np.column_stack([th, acc])
    x0 = np.r_[th[0], 0, th[0] / 80, 0, np.zeros(2 if use_gyro else 1)]
    X, P = filterpy_reference(f.Ad, f.Bdu, f.Bdw, f.Cd, f.Q, f.R, x0, f.kf.M1, Y, u)
    Xm = np.array([e.x for e in ests])
    np.testing.assert_allclose(Xm, X, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array([e.P_diag for e in ests]), np.einsum("kii->ki", P),
                               rtol=1e-6)


def test_joseph_form_equals_standard(kin):
    a = KKF(KKFConfig()).run(kin["theta_m_s"], kin["acc_s"], kin["gyro_s"])
    b = KKF(KKFConfig(joseph=True)).run(kin["theta_m_s"], kin["acc_s"], kin["gyro_s"])
    np.testing.assert_allclose(a["x"], b["x"], atol=1e-12)
    np.testing.assert_allclose(a["P_diag"], b["P_diag"], rtol=1e-8)


def test_run_equals_step(lin):
    th, u, gy, acc = lin["theta_m_s"], lin["u"], lin["gyro_s"], lin["acc_s"]
    f, g = DKF(), DKF()
    out = f.run(th[:500], u[:500], gy[:500], acc[:500])
    est = [g.step(th[k], u[k], gy[k], acc[k]) for k in range(500)]
    np.testing.assert_array_equal(out["theta_l"], [e.theta_l for e in est])
    np.testing.assert_array_equal(out["b_v"], [e.b_v for e in est])
    np.testing.assert_array_equal(out["innovation"], [e.innovation for e in est])


@pytest.mark.parametrize("make", [lambda: KKF(KKFConfig()), lambda: KKF(KKFConfig(beta=0.5)),
                                  lambda: DKF(DKFConfig()), lambda: DKF(DKFConfig(use_gyro=False))],
                         ids=["KKF-AG", "KKF-AG-b05", "DKF-AG", "DKF-A"])
def test_stationary_covariance_is_dare_solution(make):
    """(A_d, C_d) observable, (A_d, B_dw) controllable => M(k) -> DARE solution (spec §3.7)."""
    f = make()
    f.reset(0.0)
    kf = f.kf
    y, prev = np.zeros(kf.m), None
    steps = 20000 if isinstance(f, KKF) else 12000     # KKF bias modes converge slower
    for k in range(steps):
        kf.step(y, 0.0)
        if k == steps - 1000:
            prev = kf.M.copy()
    M = kf.M
    Mdare = solve_discrete_are(kf.Ad.T, kf.Cd.T, kf.Bdw @ kf.Q @ kf.Bdw.T, kf.R)
    sd = np.sqrt(np.diag(Mdare))
    assert (np.abs(M - Mdare) <= 1e-6 * np.outer(sd, sd)).all()   # entrywise, scale-aware
    np.testing.assert_allclose(np.diag(M), np.diag(Mdare), rtol=1e-6)
    np.testing.assert_allclose(M, prev, rtol=1e-9, atol=1e-9 * np.abs(M).max())  # stationary
    # stationary estimator is stable: eig(A_d - A_d L C_d) inside the unit circle
    assert np.abs(np.linalg.eigvals(kf.Ad - kf.Ad @ kf.L @ kf.Cd)).max() < 1.0


def test_steady_state_freeze_matches_exact(lin):
    th, u, gy, acc = lin["theta_m_s"], lin["u"], lin["gyro_s"], lin["acc_s"]
    reps = 8                               # ~16 s of data so the freeze actually happens
    th, u, gy, acc = (np.tile(v, reps) for v in (th, u, gy, acc))
    a = DKF(DKFConfig(steady_state_tol=1e-10))
    ra = a.run(th, u, gy, acc)
    rb = DKF().run(th, u, gy, acc)
    assert a.kf.frozen
    np.testing.assert_allclose(ra["x"], rb["x"], atol=1e-9)


# ----------------------------------------------------------------- bad input policy
def _snapshot(f):
    kf = f.kf
    s = dict(xo=kf.x_prior.copy(), M=kf.M.copy(), x=kf.x.copy(), Z=kf.Z.copy(), k=kf.k,
             R=kf.R.copy(), Q=kf.Q.copy(), init=f.initialised)
    if isinstance(f, KKF):
        s.update(mf=f._mf_prev, mp=f._m_prev)
    return s


def _assert_same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


KKF_BAD = [dict(theta_m_s=math.nan), dict(acc_s=math.inf), dict(gyro_s=math.nan),
           dict(gyro_s=None), dict(acc_s=None), dict(theta_m_s="x")]
DKF_BAD = [dict(theta_m_s=math.nan), dict(u_s=math.nan), dict(gyro_s=-math.inf),
           dict(acc_s=math.nan), dict(gyro_s=None), dict(acc_s=None)]


@pytest.mark.parametrize("bad", KKF_BAD)
def test_kkf_rejects_bad_sample_and_keeps_state(kin, bad):
    f, g = KKF(), KKF()
    th, acc, gy = kin["theta_m_s"], kin["acc_s"], kin["gyro_s"]
    for k in range(50):
        f.step(th[k], acc[k], gy[k])
        g.step(th[k], acc[k], gy[k])
    before = _snapshot(f)
    args = dict(theta_m_s=th[50], acc_s=acc[50], gyro_s=gy[50])
    args.update(bad)
    with pytest.raises(ValueError, match="rejected|finite|needs"):
        f.step(**args)
    _assert_same(before, _snapshot(f))
    # the node skips the sample; the filter carries on exactly as if it never came
    e1, e2 = f.step(th[51], acc[51], gy[51]), g.step(th[51], acc[51], gy[51])
    assert e1.theta_l == e2.theta_l and e1.b_a == e2.b_a


@pytest.mark.parametrize("bad", DKF_BAD)
def test_dkf_rejects_bad_sample_and_keeps_state(lin, bad):
    f = DKF()
    th, u, gy, acc = lin["theta_m_s"], lin["u"], lin["gyro_s"], lin["acc_s"]
    for k in range(50):
        f.step(th[k], u[k], gy[k], acc[k])
    before = _snapshot(f)
    args = dict(theta_m_s=th[50], u_s=u[50], gyro_s=gy[50], acc_s=acc[50])
    args.update(bad)
    with pytest.raises(ValueError):
        f.step(**args)
    _assert_same(before, _snapshot(f))


def test_bad_first_sample_does_not_initialise():
    f = KKF()
    with pytest.raises(ValueError):
        f.step(math.nan, 0.0, 0.0)
    assert not f.initialised
    e = f.step(0.8, 0.0, 0.0)                 # first valid sample auto-resets
    assert e.theta_l == pytest.approx(0.01, abs=1e-12)


def test_run_reports_bad_sample_index():
    f = KKF()
    th = np.zeros(10)
    th[7] = np.nan
    with pytest.raises(ValueError, match="sample 7"):
        f.run(th, np.zeros(10), np.zeros(10))


def test_core_rejects_nonfinite_and_singular_without_state_change():
    f = KKF()
    f.reset(0.0)
    kf = f.kf
    kf.check_inputs = True
    kf.step(np.array([0.0, 0.0]), 0.0)
    snap = _snapshot(f)
    with pytest.raises(ValueError):
        kf.step(np.array([np.nan, 0.0]), 0.0)
    with pytest.raises(ValueError):
        kf.step(np.array([0.0, 0.0]), np.inf)
    _assert_same(snap, _snapshot(f))
    good_R = kf._R
    kf._R = -np.eye(2)                      # force S not positive definite
    with pytest.raises(np.linalg.LinAlgError):
        kf.step(np.array([0.0, 0.0]), 0.0)
    kf._R = good_R
    _assert_same(snap, _snapshot(f))


def test_core_validates_covariances():
    A = np.eye(2)
    with pytest.raises(ValueError):
        DiscreteKalmanFilter(A, [[0], [1]], [[0], [1]], [[1, 0]], [1.0], [-1.0], [0, 0], [1, 1])
    with pytest.raises(ValueError):
        DiscreteKalmanFilter(A, [[0], [1]], [[0], [1]], [[1, 0]], [1.0, 2.0], [1.0], [0, 0], [1, 1])
    with pytest.raises(ValueError):
        KKF(KKFConfig(Q=(1.0, 1.0)))          # KKF-AG needs 3 entries


def test_run_skip_policy_matches_node_behaviour(kin):
    th, acc, gy = kin["theta_m_s"][:300].copy(), kin["acc_s"][:300], kin["gyro_s"][:300]
    th[100] = np.nan
    out = KKF().run(th, acc, gy, on_invalid="skip")
    assert out["n_skipped"] == 1 and np.isnan(out["theta_l"][100])
    g = KKF()
    ref = [g.step(th[k], acc[k], gy[k]).theta_l for k in range(300) if k != 100]
    np.testing.assert_array_equal(np.delete(out["theta_l"], 100), ref)
    with pytest.raises(ValueError):
        KKF().run(th, acc, gy, on_invalid="ignore")
