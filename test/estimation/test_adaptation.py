"""Covariance adaptation, spec 02 §5 (seed Eqs. 3.12-3.14, App. C.1, bounds rule §5.7)."""
import numpy as np
import pytest

from _est_synth import TABLE_2_1, chirp, simulate_linear_joint
from flexjoint_estimation.adaptation import (AdaptationConfig, ClipStats, CovarianceAdapter,
                                             project_covariance)
from flexjoint_estimation.dkf import DKF, DKFConfig, DKF_R_ENVELOPE
from flexjoint_estimation.kalman import DiscreteKalmanFilter
from flexjoint_estimation.kkf import KKF, KKFConfig, KKF_R_ENVELOPE


def _is_pd(P):
    try:
        np.linalg.cholesky(P)
        return True
    except np.linalg.LinAlgError:
        return False


def _corr(P):
    d = np.sqrt(np.diag(P))
    return P / np.outer(d, d)


# ------------------------------------------------------------------ projection §5.7
def test_projection_random_matrices_pd_and_bounded():
    rng = np.random.default_rng(0)
    for m in (1, 2, 3, 4):
        lo = 10.0 ** rng.uniform(-9, -4, m)
        hi = lo * 10.0 ** rng.uniform(1, 4, m)
        for _ in range(200):
            X = rng.normal(size=(m, m))
            scale = np.sqrt(lo * hi)
            P = (X + X.T) * np.outer(scale, scale) * rng.uniform(0.01, 100)   # often indefinite
            st = ClipStats(np.zeros(m, int), np.zeros(m, int))
            Pp = project_covariance(P, lo, hi, 0.99, 1e-3, st)
            assert np.array_equal(Pp, Pp.T)
            d = np.diag(Pp)
            assert np.all(d >= lo * (1 - 1e-12)) and np.all(d <= hi * (1 + 1e-12))
            assert _is_pd(Pp)
            G = _corr(Pp)
            assert np.abs(G - np.diag(np.diag(G))).max() <= 0.99 + 1e-9
            # floor then unit-diagonal rescale (spec §5.7): lambda_min >= floor / m
            assert np.linalg.eigvalsh(G).min() >= 1e-3 / m * (1 - 1e-6)


def _reference_projection(P, lo, hi, clip=0.99, floor=1e-3):
    """Spec §5.7 written out with numpy, independently of the module."""
    P = 0.5 * (P + P.T)
    d = np.clip(np.diag(P), lo, hi)
    P = P.copy()
    np.fill_diagonal(P, d)
    G = P / np.sqrt(np.outer(d, d))
    G = np.clip(G, -clip, clip)
    np.fill_diagonal(G, 1.0)
    w, V = np.linalg.eigh(G)
    if w.min() < floor:
        G = V @ np.diag(np.maximum(w, floor)) @ V.T
        g = np.sqrt(np.diag(G))
        G = G / np.outer(g, g)
    return np.sqrt(np.outer(d, d)) * G


def test_projection_matches_numpy_reference():
    rng = np.random.default_rng(3)
    for m in (1, 2, 3, 4):
        for _ in range(300):
            X = rng.normal(size=(m, m))
            P = X @ X.T * rng.uniform(0.1, 10) if rng.random() < 0.5 else X + X.T
            lo, hi = np.full(m, 0.05), np.full(m, 5.0)
            np.testing.assert_allclose(project_covariance(P, lo, hi),
                                       _reference_projection(P, lo, hi), rtol=1e-9, atol=1e-12)


def test_projection_is_identity_inside_bounds():
    P = np.array([[4e-8, 1e-9, -2e-7], [1e-9, 2e-5, 1e-6], [-2e-7, 1e-6, 3e-3]])
    lo, hi = np.diag(P) / 100, np.diag(P) * 100
    st = ClipStats(np.zeros(3, int), np.zeros(3, int))
    np.testing.assert_allclose(project_covariance(P, lo, hi, stats=st), P, rtol=1e-14)
    assert st.total == 0


def test_projection_eigen_floor_and_counters():
    # correlations 0.9, 0.9, -0.9: each admissible, the matrix is indefinite
    G = np.array([[1, 0.9, 0.9], [0.9, 1, -0.9], [0.9, -0.9, 1]])
    assert np.linalg.eigvalsh(G).min() < 0
    st = ClipStats(np.zeros(3, int), np.zeros(3, int))
    Pp = project_covariance(G, np.full(3, 0.1), np.full(3, 10.0), stats=st)
    assert st.eig == 1 and st.corr == 0
    np.testing.assert_allclose(np.diag(Pp), 1.0)
    assert np.linalg.eigvalsh(Pp).min() >= 1e-3 / 3
    # diagonal clipping is counted per entry, correlation clipping once
    P = np.array([[100.0, 0.0], [0.0, 1e-9]])
    st = ClipStats(np.zeros(2, int), np.zeros(2, int))
    Pp = project_covariance(P, np.array([1e-3, 1e-3]), np.array([1.0, 1.0]), stats=st)
    np.testing.assert_allclose(np.diag(Pp), [1.0, 1e-3])
    assert st.high.tolist() == [1, 0] and st.low.tolist() == [0, 1]
    # a clipped diagonal with kept off-diagonals would be indefinite -> correlation clip
    P = np.array([[1.0, 0.5], [0.5, 1.0]])
    st = ClipStats(np.zeros(2, int), np.zeros(2, int))
    Pp = project_covariance(P, np.array([0.01, 0.01]), np.array([0.1, 1.0]), stats=st)
    assert st.corr == 1 and _is_pd(Pp) and Pp[0, 1] == pytest.approx(0.99 * np.sqrt(0.1))


def test_projection_rejects_nonfinite():
    with pytest.raises(ValueError):
        project_covariance(np.array([[np.nan]]), np.array([1.0]), np.array([2.0]))


def test_config_validation():
    for bad in (dict(mode="half"), dict(N_R=0.5), dict(N_Q=0), dict(R_cap_profile="x"),
                dict(corr_clip=1.0), dict(q_first_update="zero"), dict(floor_factor=0.0),
                dict(N_start=0)):
        with pytest.raises(ValueError):
            AdaptationConfig(**bad)


# ---------------------------------------------------------------- Eqs. (3.12)-(3.14)
def _small_model(Rs=(1e-3,), q=1.0, cfg=None):
    T = 1e-3
    A = np.array([[1, T], [0, 1]])
    Bw = np.array([[T * T / 2], [T]])
    C = np.array([[1.0, 0.0]])
    cfg = cfg or AdaptationConfig(R_cap_profile="none")
    ad = CovarianceAdapter(cfg, Ad=A, Bdw=Bw, Cd=C, R0=np.diag(Rs), Q0=[[q]], Ts=T)
    kf = DiscreteKalmanFilter(A, np.zeros((2, 1)), Bw, C, [q], list(Rs), [0, 0], [1e-6, 1e-2],
                              adapter=ad)
    return kf, ad


def test_R_update_equation_3_14_and_timing():
    kf, ad = _small_model(cfg=AdaptationConfig(N_R=10, bounded=False))
    rng = np.random.default_rng(1)
    for _ in range(5):
        kf.step(np.array([rng.normal(0, 0.03)]), 0.0)
    R_k, M_k = kf.R.copy(), kf.M.copy()
    y = np.array([0.05])
    # expected gain at this sample uses R(k) (not the update it produces)
    S = kf.Cd @ M_k @ kf.Cd.T + R_k
    L = M_k @ kf.Cd.T @ np.linalg.inv(S)
    kf.step(y, 0.0)
    np.testing.assert_allclose(kf.L, L, rtol=1e-12)
    dy = y - kf.Cd @ kf.x                                         # a-posteriori residual
    R_star = np.outer(dy, dy) + kf.Cd @ kf.Z @ kf.Cd.T
    np.testing.assert_allclose(kf.R, R_k + (R_star - R_k) / 10, rtol=1e-12)


def test_Q_update_equation_3_12_and_uses_Qk_in_M():
    cfg = AdaptationConfig(adapt_R=False, adapt_Q=True, N_Q=7, bounded=False)
    kf, ad = _small_model(cfg=cfg)
    Q1 = kf.Q.copy()
    kf.step(np.array([0.01]), 0.0)
    np.testing.assert_array_equal(kf.Q, Q1)                       # k=1: no Z(0), skipped
    rng = np.random.default_rng(2)
    for _ in range(3):
        kf.step(np.array([rng.normal(0, 0.03)]), 0.0)
    Q_k, Z_prev, xo = kf.Q.copy(), kf.Z.copy(), kf.x_prior.copy()
    kf.step(np.array([0.02]), 0.0)
    B = kf.Bdw
    Bp = np.linalg.inv(B.T @ B) @ B.T                               # Eq. (3.13a)
    dx = kf.x - xo
    Q_star = Bp @ (np.outer(dx, dx) + kf.Z - kf.Ad @ Z_prev @ kf.Ad.T) @ Bp.T
    np.testing.assert_allclose(kf.Q, Q_k + (Q_star - Q_k) / 7, rtol=1e-10)
    # (3.11b) uses Q(k): M(k+1) = A Z A^T + B Q(k) B^T
    np.testing.assert_allclose(kf.M, kf.Ad @ kf.Z @ kf.Ad.T + B @ Q_k @ B.T, rtol=1e-12)


def test_Q_first_update_option_use_M1():
    cfg = AdaptationConfig(adapt_R=False, adapt_Q=True, N_Q=7, q_first_update="use_M1")
    kf, _ = _small_model(cfg=cfg)
    Q1 = kf.Q.copy()
    kf.step(np.array([0.01]), 0.0)
    assert not np.array_equal(kf.Q, Q1)


def test_window_schedule():
    cfg = AdaptationConfig(N_R=1000, N_start=50, t_switch_s=0.5, R_cap_profile="none")
    _, ad = _small_model(cfg=cfg)
    assert ad.window(1000, 0) == 50 and ad.window(1000, 499) == 50
    assert ad.window(1000, 500) == 1000


def test_R_adaptation_converges_to_true_variance():
    """Covariance matching (App. C.1, Eq. C.6): with the right Q, R(k) -> true R."""
    R_true = 1e-4
    for R0 in (1e-6, 1e-2):                        # 100x too small / too large
        kf, _ = _small_model(Rs=(R0,), cfg=AdaptationConfig(N_R=200, R_cap_profile="none"))
        rng = np.random.default_rng(5)
        T = 7000
        v, w = rng.normal(0, np.sqrt(R_true), T), rng.normal(size=T)
        x, y = np.zeros(2), np.zeros(1)
        hist = []
        for k in range(T):
            y[0] = x[0] + v[k]
            kf.step(y, 0.0)
            hist.append(kf.R[0, 0])
            x = kf.Ad @ x + kf.Bdw[:, 0] * w[k]
        assert np.mean(hist[-3000:]) == pytest.approx(R_true, rel=0.15)


# ----------------------------------------------------- filters: PD and bounds in use
@pytest.fixture(scope="module")
def hostile_data():
    """Chirp on plant L; the DKF model is 50 % off and the acc channel gets outliers."""
    t, u = chirp(T_s=3.0)
    d = simulate_linear_joint(u, seed=11)
    rng = np.random.default_rng(12)
    idx = rng.choice(len(u), 40, replace=False)
    d["acc_s"] = d["acc_s"].copy()
    d["acc_s"][idx] += rng.normal(0, 50.0, idx.size)
    return d


@pytest.mark.parametrize("mode,profile", [("full", "envelope"), ("diag", "safe"),
                                          ("full", "safe")])
def test_dkf_adapted_R_pd_and_bounded(hostile_data, mode, profile):
    d = hostile_data
    p = dict(TABLE_2_1, J_l=1.5 * TABLE_2_1["J_l"], k_j=0.7 * TABLE_2_1["k_j"])
    cfg = AdaptationConfig(N_R=100, mode=mode, R_cap_profile=profile, adapt_Q=True, N_Q=200)
    f = DKF(DKFConfig(**p, Q=(1e-4, 1e-4, 0.1), adaptation=cfg))
    ad = f.adapter
    R0 = np.diag(f.R).copy()
    if profile == "envelope":
        np.testing.assert_array_equal(ad.R_max, [DKF_R_ENVELOPE[c] for c in ("sm", "vl", "al")])
    else:
        np.testing.assert_allclose(ad.R_max, 1e3 * R0)
    np.testing.assert_allclose(ad.R_min, 1e-2 * R0)
    for k in range(0, len(d["u"])):
        f.step(d["theta_m_s"][k], d["u"][k], d["gyro_s"][k], d["acc_s"][k])
        if k % 50 == 0:
            for P, lo, hi in ((f.R, ad.R_min, ad.R_max), (f.Q, ad.Q_min, ad.Q_max)):
                assert _is_pd(P)
                dg = np.diag(P)
                assert np.all(dg >= lo * (1 - 1e-12)) and np.all(dg <= hi * (1 + 1e-12))
                if mode == "diag":
                    assert np.count_nonzero(P - np.diag(dg)) == 0
    assert ad.R_stats.total + ad.Q_stats.total > 0           # the bounds were exercised


def test_unbounded_R_update_stays_pd_kkf(hostile_data):
    """Spec §5.7: the unclipped R update is a convex combination -> stays PD."""
    d = hostile_data
    f = KKF(KKFConfig(beta=0.5, Q=(3.2841e-3, 1e-4, 0.1),
                      adaptation=AdaptationConfig(N_R=20, bounded=False)))
    out = f.run(d["theta_m_s"], d["acc_s"], d["gyro_s"], record_R=True)
    assert np.all(out["R_diag"] > 0) and _is_pd(f.R)
    assert np.all(np.isfinite(out["theta_l"]))


def test_reset_restores_initial_covariances(hostile_data):
    d = hostile_data
    f = KKF(KKFConfig(adaptation=AdaptationConfig(N_R=50, adapt_Q=True)))
    R1, Q1 = f.R.copy(), f.Q.copy()
    f.run(d["theta_m_s"][:500], d["acc_s"][:500], d["gyro_s"][:500])
    assert not np.allclose(f.R, R1) and not np.allclose(f.Q, Q1)
    f.reset(0.0)
    np.testing.assert_array_equal(f.R, R1)
    np.testing.assert_array_equal(f.Q, Q1)


def test_kkf_envelope_caps_and_adaptation_off_by_default():
    f = KKF(KKFConfig(adaptation=AdaptationConfig()))
    np.testing.assert_array_equal(f.adapter.R_max, [KKF_R_ENVELOPE["lf"], KKF_R_ENVELOPE["vl"]])
    assert KKF().adapter is None and DKF().adapter is None
    fa = KKF(KKFConfig(use_gyro=False, adaptation=AdaptationConfig()))
    np.testing.assert_array_equal(fa.adapter.R_max, [KKF_R_ENVELOPE["lf"]])
    da = DKF(DKFConfig(use_gyro=False, adaptation=AdaptationConfig()))
    np.testing.assert_array_equal(da.adapter.R_max, [DKF_R_ENVELOPE["sm"], DKF_R_ENVELOPE["al"]])
