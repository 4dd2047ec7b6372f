"""Stage C of the ch. 5 arm estimator (spec 04 §7-§8): filter, RTS smoother, lag-one covariance,
EM and the online adaptation, against pykalman (the peer users know) and the Shumway-Stoffer
recursion."""
import numpy as np
import pytest

from flexjoint_estimation.arm import em as E
from flexjoint_estimation.arm.online import OnlineMaximisation, blocks, stacked_filter

pykalman = pytest.importorskip("pykalman")

DT = 1e-3


def _data(T=400, seed=0, order=2, q_sd=2.0, r_sd=3e-4):
    """A linear-Gaussian record of the joint model (5.17) itself: x_{k+1} = A x_k + B u_k + w_k."""
    rng = np.random.default_rng(seed)
    A, B, C = E.kinematic_model(DT, order)
    u = 5.0 * np.sin(2 * np.pi * 1.5 * np.arange(T) * DT) + rng.standard_normal(T)
    Qt = q_sd ** 2 * B @ B.T + 1e-13 * np.eye(order)
    L = np.linalg.cholesky(Qt)
    x = np.zeros((T, order))
    x[0, 0] = 0.3
    for k in range(T - 1):
        x[k + 1] = A @ x[k] + B[:, 0] * u[k] + L @ rng.standard_normal(order)
    y = x @ C[0] + r_sd * rng.standard_normal(T)
    return A, B, C, y, u, x


def _cov0(order=2, y0=0.3):
    _, B, _ = E.kinematic_model(DT, order)
    x1 = np.zeros(order)
    x1[0] = y0
    return E.JointCov(x1, np.diag([1e-6, 1e-4][:order]), 4.0 * B @ B.T + 1e-12 * np.eye(order), 1e-6)


def _pk(A, B, C, u, cov):
    return pykalman.KalmanFilter(transition_matrices=A, observation_matrices=C,
                                 transition_offsets=u[:-1, None] * B[:, 0], observation_offsets=np.zeros(1),
                                 transition_covariance=cov.Q, observation_covariance=np.array([[cov.R]]),
                                 initial_state_mean=cov.x1, initial_state_covariance=cov.P1)


@pytest.mark.parametrize("order", [2, 1])
def test_filter_and_smoother_equal_pykalman(order):
    A, B, C, y, u, _ = _data(order=order)
    cov = _cov0(order)
    s = E.smooth(A, B, C, y, u, cov)
    kf = _pk(A, B, C, u, cov)
    xf, Pf = kf.filter(y[:, None])
    xs, Ps = kf.smooth(y[:, None])
    for ours, ref in ((s["X"], xf), (s["Z"], Pf), (s["Xs"], xs), (s["Ps"], Ps)):
        scale = np.abs(ref).max()
        assert np.abs(ours - ref).max() <= 1e-9 * scale
    assert s["ll"] == pytest.approx(kf.loglikelihood(y[:, None]), rel=1e-9)


def test_lag_one_covariance_is_shumway_stoffer():
    """(5.20d) in the [Derived] form P_k|T L_{k-1}^T equals the classical Shumway-Stoffer
    backward recursion for P_(k,k-1)|T."""
    A, B, C, y, u, _ = _data(T=300)
    s = E.smooth(A, B, C, y, u, _cov0())
    Z, M, Xs = s["Z"], s["M"], s["Xs"]
    T = len(y)
    # gains L_k = Z_k A^T (P_{k+1|k})^-1, K_T of the last correction (P_T|T-1 = M[T-2])
    L = [Z[k] @ A.T @ np.linalg.inv(M[k]) for k in range(T - 1)]
    MT = M[T - 2]
    K = MT @ C.T / (C @ MT @ C.T + _cov0().R)
    ss = np.zeros_like(Z)
    ss[T - 1] = (np.eye(2) - K @ C) @ A @ Z[T - 2]
    for k in range(T - 1, 1, -1):           # P_(k-1,k-2)|T
        ss[k - 1] = Z[k - 1] @ L[k - 2].T + L[k - 1] @ (ss[k] - A @ Z[k - 1]) @ L[k - 2].T
    lag = s["lag"]
    assert np.abs(lag[1:] - ss[1:]).max() <= 1e-12 * np.abs(ss[1:]).max()


def test_em_monotone_and_equals_pykalman_em():
    """Same model and data: after the same number of EM steps our parameters and log-likelihood
    equal pykalman's (x1, P1, Q, R all estimated), and the log-likelihood never decreases."""
    A, B, C, y, u, _ = _data(T=500, seed=3)
    cov0 = _cov0()
    n_iter = 15
    r = E.em(A, B, C, y, u, cov0, max_iter=n_iter, rel_tol=0.0, floor=0.0)
    assert r.iterations == n_iter
    ll = np.array(r.ll)
    assert (np.diff(ll) >= -1e-9 * np.abs(ll[1:])).all()
    kf = _pk(A, B, C, u, cov0).em(y[:, None], n_iter=n_iter, em_vars=["transition_covariance", "observation_covariance",
                                                                         "initial_state_mean", "initial_state_covariance"])
    assert r.ll[-1] == pytest.approx(kf.loglikelihood(y[:, None]), rel=1e-6)
    np.testing.assert_allclose(r.cov.Q, kf.transition_covariance, rtol=1e-6, atol=1e-6 * np.abs(r.cov.Q).max())
    assert r.cov.R == pytest.approx(float(kf.observation_covariance[0, 0]), rel=1e-6)
    np.testing.assert_allclose(r.cov.x1, kf.initial_state_mean, rtol=1e-6, atol=1e-9)


def test_em_converges_and_recovers_R():
    A, B, C, y, u, _ = _data(T=3000, seed=5, r_sd=3e-4)
    r = E.em(A, B, C, y, u, _cov0(), max_iter=300, rel_tol=1e-9)
    ll = np.array(r.ll)
    assert (np.diff(ll) >= -1e-9 * np.abs(ll[1:])).all()
    assert np.sqrt(r.cov.R) == pytest.approx(3e-4, rel=0.1)


def test_online_adaptation_keeps_Q_R_spd_and_stacked_equals_per_joint():
    """The six-joint stacked filter with the §8.4 hook: every Q block and R stay symmetric
    positive definite at every step, and joint i of the stack equals a one-joint filter run
    alone with the same hook (no cross-joint coupling in stage C)."""
    n, T = 3, 1500
    data = [_data(T=T, seed=10 + i) for i in range(n)]
    covs = [_cov0(y0=d[3][0]) for d in data]
    Y = np.column_stack([d[3] for d in data])
    U = np.column_stack([d[4] for d in data])
    kf = stacked_filter(DT, covs, 2, adapt=True, N_Q=50.0, N_R=50.0)
    single = stacked_filter(DT, covs[1:2], 2, adapt=True, N_Q=50.0, N_R=50.0)
    min_eig, X, X1 = np.inf, [], []
    for k in range(T):
        X.append(kf.step(Y[k], U[k]).copy())
        X1.append(single.step(Y[k, 1:2], U[k, 1]).copy())
        Qb = blocks(kf.Q, 2)
        assert np.array_equal(Qb, np.swapaxes(Qb, 1, 2))
        min_eig = min(min_eig, np.linalg.eigvalsh(Qb).min(), np.diag(kf.R).min())
        off = kf.Q.copy()
        for i in range(n):
            off[2 * i:2 * i + 2, 2 * i:2 * i + 2] = 0
        assert not off.any() and np.count_nonzero(kf.R - np.diag(np.diag(kf.R))) == 0
    assert min_eig > 0
    np.testing.assert_allclose(np.array(X)[:, 2:4], np.array(X1), rtol=0, atol=1e-12)
    assert isinstance(kf.adapter, OnlineMaximisation) and kf.adapter.n_updates == T


def test_online_hook_is_eq_5_24_5_25():
    """One adaptation step of the block implementation against the dense matrices of (5.24)/(5.25)
    written out with the stacked A, C and the gain of (5.19c), cross-joint terms masked."""
    n = 2
    data = [_data(T=60, seed=20 + i) for i in range(n)]
    covs = [_cov0(y0=d[3][0]) for d in data]
    Y = np.column_stack([d[3] for d in data])
    U = np.column_stack([d[4] for d in data])
    kf = stacked_filter(DT, covs, 2, adapt=True, N_Q=7.0, N_R=9.0)
    A, C = kf.Ad, kf.Cd
    mask = np.kron(np.eye(n), np.ones((2, 2))).astype(bool)
    for k in range(40):
        x_prev, Z_prev, M, R, Q, xo = kf.x.copy(), kf.Z.copy(), kf.M.copy(), kf.R.copy(), kf.Q.copy(), kf.x_prior.copy()
        kf.step(Y[k], U[k])
        if k == 0:
            continue
        K = M @ C.T @ np.linalg.inv(C @ M @ C.T + R)
        lag = (np.eye(2 * n) - K @ C) @ A @ Z_prev
        dx = kf.x - A @ x_prev - kf.Bdu @ U[k - 1]
        np.testing.assert_allclose(dx, kf.x - xo, atol=1e-15)
        Qo = np.outer(dx, dx) + kf.Z - A @ lag.T - lag @ A.T + A @ Z_prev @ A.T
        Qn = np.where(mask, (1 - 1 / 7.0) * Q + Qo / 7.0, 0.0)
        r = Y[k] - C @ kf.x
        Rn = np.diag((1 - 1 / 9.0) * np.diag(R) + (r * r + np.diag(C @ kf.Z @ C.T)) / 9.0)
        np.testing.assert_allclose(kf.Q, Qn, rtol=1e-9, atol=1e-9 * np.abs(Qn).max())
        np.testing.assert_allclose(kf.R, Rn, rtol=1e-12)


@pytest.mark.parametrize("order", [2, 1])
def test_covariance_memo_is_bit_identical(order):
    """The E-step's memo (em module docstring: copy a step whose covariance inputs equal, bit for bit,
    those p samples earlier) changes no bit: array_equal with the memo off and with the project's
    batch.kf_pass / rts_pass, over EM iterations whose Q, R, P1 move."""
    from flexjoint_estimation import batch
    A, B, C, y, u, _ = _data(T=3000, seed=5, order=order)
    cov = _cov0(order)
    engaged = 0
    for _ in range(4):
        s = E.smooth(A, B, C, y, u, cov, lag=True)
        s0 = E.smooth(A, B, C, y, u, cov, lag=True, period_max=0)
        assert s0["period"] == 0
        engaged += s["period"] > 0
        for k in ("X", "Z", "XO", "M", "Xs", "Ps", "ll", "SQ", "SR", "lag"):
            assert np.array_equal(s[k], s0[k]), k
        Y, U = E._check(y, u)
        T, n = len(y), order
        X, Zd, XO, Z, M = np.empty((T, n)), np.empty((T, n)), np.empty((T, n)), np.empty((T, n, n)), np.empty((T, n, n))
        assert batch.kf_pass(A, np.ascontiguousarray(B[:, 0]), C, np.ascontiguousarray(cov.Q), np.array([[cov.R]]),
                             np.array(cov.x1), np.array(cov.P1), Y, U, False, 0.0, 0, U, 0.0, X, Zd, XO, Z, M,
                             np.empty(0), np.empty((0, 1)))[0] == 0
        Xs, Ps = batch.rts_pass(A, X, Z, XO, M)
        for k, ref in (("X", X), ("Z", Z), ("XO", XO), ("M", M), ("Xs", Xs), ("Ps", Ps)):
            assert np.array_equal(s[k], ref), k
        cov = E.m_step(A, B, C, y, u, s, 1e-16, ("x1", "P1", "Q", "R"), cov)
    assert engaged >= 2, "the covariance recursion never cycled: the memo was not exercised"
