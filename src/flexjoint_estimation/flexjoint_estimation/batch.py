"""Fast path of the offline replay: one compiled Kalman pass over a whole, clean record.

Same filter as ``kalman.DiscreteKalmanFilter.step`` (seed Eqs. 3.10-3.11, spec 02 §3.5), same
KKF pre-filter (§4.5), same steady-state freeze rule -- written as explicit loops and compiled
with numba, because the per-sample Python path costs ~12 us/sample and an offline replay is
asked to run >= 200x real time (5 us per 1 kHz sample for read + estimate).

It only covers what can be run in one pass *without* the pipeline's per-sample decisions, i.e.
a record whose every sample is complete and valid:

* fixed covariances (no R/Q adaptation: the adapted covariances depend on each innovation, the
  per-sample path handles those);
* every stream the filter needs carries exactly the joint_states stamps, strictly increasing;
* all values finite, the joint found by name, the gyro flagged valid;
* no re-initialisation would fire (|theta_m/N - predicted theta_l| <= reinit_jump_rad).

``run_clean`` returns None and a reason otherwise, and the caller runs the exact per-sample core
(``pipeline.EstimatorCore``). With the same input both paths agree to rounding (~1e-15 rad;
tested against the core to 1e-12 for every filter).
"""
from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Optional

import numpy as np

from .health import health_from_arrays
from .numba_cache import njit_cached, numba_cache_dir  # noqa: F401 (numba_cache_dir: public here too)
from .pipeline import EstimatorSettings, ModelInfo, build_filter, deflection_noise, monitor_noise


try:                                      # numba compiles the loops; without it: per-sample path
    import numba
    _njit = njit_cached()
    HAVE_NUMBA = True
except ImportError:                       # numba is an optional extra: the fast engine declines
    HAVE_NUMBA = False

    def _njit(f):
        return f

__all__ = ["run_clean", "grid_reason", "ensure_compiled", "rts_pass", "no_full", "kkf_measurements", "HAVE_NUMBA",
           "kf_pass", "prefilter_pass", "rts_memo"]


@_njit
def prefilter_pass(th, a, b0, b1, lam):
    """KKF pseudo-measurement (spec §4.5): theta_mf(k) = a theta_mf(k-1) + b0 theta_m(k) +
    b1 theta_m(k-1), from rest at theta_m(0); returns lambda0 * theta_mf (theta_lf_s)."""
    T = th.shape[0]
    y = np.empty(T)
    mf_prev = th[0]
    m_prev = th[0]
    for k in range(T):
        mf = a * mf_prev + b0 * th[k] + b1 * m_prev
        y[k] = mf * lam
        mf_prev = mf
        m_prev = th[k]
    return y


@_njit
def _mm(A, B, C0, out):
    """out = C0 + A B (small dense matrices, explicit loops: no BLAS call overhead; pass B.T for
    A B^T -- numba indexes the transposed view in place)."""
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            s = C0[i, j]
            for l in range(A.shape[1]):
                s += A[i, l] * B[l, j]
            out[i, j] = s


@_njit
def _cholesky(S, L) -> bool:
    """S = L L^T for a small symmetric matrix; False if S is not positive definite."""
    m = S.shape[0]
    for j in range(m):
        s = S[j, j]
        for l in range(j):
            s -= L[j, l] * L[j, l]
        if not s > 0.0:
            return False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, m):
            s = S[i, j]
            for l in range(j):
                s -= L[i, l] * L[j, l]
            L[i, j] = s / L[j, j]
    return True


@_njit
def _cho_solve(L, B, out):
    """out = (L L^T)^-1 B, column by column (forward then backward substitution)."""
    m = L.shape[0]
    for c in range(B.shape[1]):
        for i in range(m):
            s = B[i, c]
            for l in range(i):
                s -= L[i, l] * out[l, c]
            out[i, c] = s / L[i, i]
        for i in range(m - 1, -1, -1):
            s = out[i, c]
            for l in range(i + 1, m):
                s -= L[l, i] * out[l, c]
            out[i, c] = s / L[i, i]


@_njit
def _gain(Cd, M, R, zmn, CM, S, L, Kt) -> bool:
    """CM = C M, S = C M C^T + R = L L^T, Kt = S^-1 C M (L^T of Eq. 3.11a); False if S is not
    positive definite."""
    _mm(Cd, M, zmn, CM)
    _mm(CM, Cd.T, R, S)
    if not _cholesky(S, L):
        return False
    _cho_solve(L, CM, Kt)
    return True


@_njit
def _correct_cov(M, CM, Kt, Z):
    """Z = M - (C M)^T Kt, Eq. (3.11c)."""
    n, m = M.shape[0], CM.shape[0]
    for i in range(n):
        for j in range(n):
            s = M[i, j]
            for l in range(m):
                s -= CM[l, i] * Kt[l, j]
            Z[i, j] = s


@_njit
def _predict_cov(Ad, BQBt, zn, Z, AZ, Mn):
    """Symmetrise Z, then M(k+1) = A Z A^T + B_w Q B_w^T."""
    n = Z.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            v = 0.5 * (Z[i, j] + Z[j, i])
            Z[i, j] = v
            Z[j, i] = v
    _mm(Ad, Z, zn, AZ)
    _mm(AZ, Ad.T, BQBt, Mn)


@_njit
def kf_pass(Ad, bu, Cd, BQBt, R0, xo0, M0, Y, U, joseph, sst, chk_i, chk_v, chk_tol, X, Zd, XO, Zf, Mf,
            r11, NE):
    """Eqs. (3.10)-(3.11) over all T samples (correct with Y[k], predict with U[k]).

    Fills X (T, n) with x(k) and Zd (T, n) with diag Z(k); if XO has T rows, also XO[k] = x^o(k+1),
    Zf[k] = Z(k), Mf[k] = M(k+1) (what an RTS smoother needs; pass 0-row arrays otherwise).
    r11: per-sample R[0, 0] (the KKF's measured pseudo-measurement variance, set before sample k
    as the pipeline does; a change unfreezes the gain), or an empty array for a constant R0.
    NE: (T, m) to receive the normalised innovations nu_i / sqrt(S_ii) (health.py), or 0 rows.
    Returns (status, k): status 0 ok;
    1 = the re-initialisation test |chk_v[k] - x^o(k)[chk_i]| > chk_tol fires at sample k;
    2 = S not positive definite at sample k. sst > 0 freezes the gain like the Python filter."""
    full = XO.shape[0] == Y.shape[0]
    T = Y.shape[0]
    R = R0.copy()
    vary = r11.shape[0] == T
    want_ne = NE.shape[0] == T
    n = Ad.shape[0]
    m = Cd.shape[0]
    xo = xo0.copy()
    M = M0.copy()
    x = np.empty(n)
    innov = np.empty(m)
    CM = np.empty((m, n))
    S = np.empty((m, m))
    L = np.zeros((m, m))
    Kt = np.empty((m, n))
    Z = M0.copy()
    Mn = np.empty((n, n))
    AZ = np.empty((n, n))
    IKC = np.empty((n, n))
    tmp = np.empty((n, n))
    zn = np.zeros((n, n))
    zmn = np.zeros((m, n))
    KRK = np.empty((n, n))
    frozen = False
    for k in range(T):
        if chk_tol > 0.0 and k > 0 and abs(chk_v[k] - xo[chk_i]) > chk_tol:
            return 1, k
        if vary and r11[k] != R[0, 0]:
            R[0, 0] = r11[k]
            frozen = False
        for i in range(m):                                   # innovation, Eq. (3.10c)
            s = Y[k, i]
            for j in range(n):
                s -= Cd[i, j] * xo[j]
            innov[i] = s
        if not frozen:
            if not _gain(Cd, M, R, zmn, CM, S, L, Kt):       # S not positive definite
                return 2, k
            if joseph:                                       # Z = (I-KC) M (I-KC)^T + K R K^T
                for i in range(n):
                    for j in range(n):
                        s = 1.0 if i == j else 0.0
                        for l in range(m):
                            s -= Kt[l, i] * Cd[l, j]
                        IKC[i, j] = s
                for i in range(n):
                    for j in range(n):
                        s = 0.0
                        for a in range(m):
                            for b in range(m):
                                s += Kt[a, i] * R[a, b] * Kt[b, j]
                        KRK[i, j] = s
                _mm(IKC, M, zn, tmp)
                _mm(tmp, IKC.T, KRK, Z)
            else:
                _correct_cov(M, CM, Kt, Z)
            _predict_cov(Ad, BQBt, zn, Z, AZ, Mn)
        if want_ne:
            for i in range(m):
                NE[k, i] = innov[i] / math.sqrt(S[i, i])
        for j in range(n):                                   # x = x^o + L innov, Eq. (3.10a)
            s = xo[j]
            for i in range(m):
                s += innov[i] * Kt[i, j]
            x[j] = s
        for i in range(n):                                   # x^o(k+1) = A x + B_u u, (3.10b)
            s = bu[i] * U[k]
            for j in range(n):
                s += Ad[i, j] * x[j]
            xo[i] = s
        for j in range(n):
            X[k, j] = x[j]
            Zd[k, j] = Z[j, j]
        if full:
            for i in range(n):
                XO[k, i] = xo[i]
                for j in range(n):
                    Zf[k, i, j] = Z[i, j]
                    Mf[k, i, j] = Mn[i, j]
        if not frozen:
            if sst > 0.0 and k % 8 == 0:
                ok = True
                for i in range(n):
                    for j in range(n):
                        if abs(Mn[i, j] - M[i, j]) > sst * (math.sqrt(M[i, i]) * math.sqrt(M[j, j])):
                            ok = False
                if ok:
                    frozen = True
            for i in range(n):
                for j in range(n):
                    M[i, j] = Mn[i, j]
    return 0, T


def kkf_measurements(f, th, gyro=None) -> np.ndarray:
    """Y (T, m) of a KKF over a whole record: the pre-filtered pseudo-measurement lambda0
    theta_mf_s (spec §4.5) and, for KKF-AG, the gyro -- the rows KKF._update builds per sample."""
    y0 = prefilter_pass(np.ascontiguousarray(th, dtype=float), f.pf_a, f.pf_b0, f.pf_b1, f.lambda0)
    return np.ascontiguousarray(np.column_stack([y0, gyro]) if gyro is not None else y0[:, None])


def _cached_on_disk() -> bool:
    """True when numba's index of kf_pass exists in the cache (it may still be stale)."""
    return any(Path(numba.config.CACHE_DIR).rglob(f"{Path(__file__).stem}.kf_pass-*.nbi"))


def ensure_compiled() -> float:
    """Load (or, on a fresh install, compile) the kernels now; returns the seconds it took
    (0 when already loaded). numba caches the machine code on disk (numba_cache_dir()), so this
    is a one-off per process (~0.1 s) rather than per replay; a compile is announced on stderr."""
    if not HAVE_NUMBA or (kf_pass.signatures and prefilter_pass.signatures):
        return 0.0
    import time
    announced = not _cached_on_disk()
    if announced:
        print(f"compiling the replay kernels with numba (first run only; cached in "
              f"{numba.config.CACHE_DIR}) ...", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    one = np.ones((1, 1))
    prefilter_pass(np.zeros(2), 0.5, 0.25, 0.25, 1.0)
    kf_pass(one, np.zeros(1), one, one, one, np.zeros(1), one, np.zeros((2, 1)), np.zeros(2), False, 0.0, 0,
            np.zeros(2), 0.0, np.empty((2, 1)), np.empty((2, 1)), *no_full(1), np.empty(0), np.empty((0, 1)))
    rts_pass(one, np.zeros((2, 1)), np.ones((2, 1, 1)), np.zeros((2, 1)), np.ones((2, 1, 1)))
    took = time.perf_counter() - t0
    if announced or took > 2.0:           # a stale cache (changed sources) recompiles silently otherwise
        print(f"numba kernels ready in {took:.1f} s (cache: {numba.config.CACHE_DIR})", file=sys.stderr, flush=True)
    return took


def no_full(n: int) -> tuple:
    """kf_pass's XO, Zf, Mf when the full histories are not wanted."""
    return np.empty((0, n)), np.empty((0, n, n)), np.empty((0, n, n))


@_njit
def rts_pass(A, X, Z, XO, M):
    """Rauch-Tung-Striebel backward pass (seed Eq. 5.20), compiled twin of
    smoother.rts_backward: G_k = Z_k A^T M_{k+1}^-1 by a Cholesky solve of M_{k+1} G_k^T = A Z_k,
    x_{k|T} = x_k + G_k (x_{k+1|T} - x^o_{k+1}), P_{k|T} = Z_k + G_k (P_{k+1|T} - M_{k+1}) G_k^T.
    XO[k], M[k] are the priors predicted after sample k. Returns (Xs, Ps); Ps[k] is NaN-filled
    if M_{k+1} is not positive definite (the caller checks)."""
    Xs = np.empty_like(X)
    Ps = np.empty_like(Z)
    rts_memo(A, X, Z, XO, M, Xs, Ps, np.zeros(0, np.int64), np.zeros(X.shape[0], np.int64), 0)
    return Xs, Ps


@_njit
def rts_memo(A, X, Z, XO, M, Xs, Ps, F, G, p):
    """rts_pass into Xs, Ps, with the memo of a filter whose covariances cycle with period p
    (arm.em: F[j] = p where the filter copied sample j's Z_j, M_j+1 from sample j-p; p = 0: none):
    G_k is G_k+p when F[k+p] = p, and P_k|T is P_k+p|T when P_k+1|T also equals P_k+p+1|T, the
    same bits as computing them. G[k] = 1 where P_k|T was copied. False (Xs, Ps NaN-filled from k
    down) if M_k+1 is not positive definite."""
    T, n = X.shape
    Xs[T - 1] = X[T - 1]
    Ps[T - 1] = Z[T - 1]
    L = np.zeros((n, n))
    AZ = np.empty((n, n))
    Gt = np.empty((n, n))
    D = np.empty((n, n))
    GD = np.empty((n, n))
    zn = np.zeros((n, n))
    d = np.empty(n)
    ring = np.empty((max(p, 1), n, n))                  # G_j^T of the last p samples, slot j % p
    G[T - 1] = 0
    for k in range(T - 2, -1, -1):
        Mk = M[k]
        same = p > 0 and k + p <= T - 2 and F[k + p] == p
        G[k] = 0
        if same:
            for i in range(n):
                for j in range(n):
                    Gt[i, j] = ring[k % p, i, j]
        else:
            if not _cholesky(Mk, L):                         # M = L L^T
                Ps[:k + 1] = np.nan
                Xs[:k + 1] = np.nan
                return False
            _mm(A, Z[k], zn, AZ)
            _cho_solve(L, AZ, Gt)                            # Gt = M^-1 (A Z_k)
            if p > 0:
                for i in range(n):
                    for j in range(n):
                        ring[k % p, i, j] = Gt[i, j]
        for i in range(n):
            d[i] = Xs[k + 1, i] - XO[k, i]
        for i in range(n):                                   # x_{k|T} = x_k + G d, G = Gt^T
            s = X[k, i]
            for l in range(n):
                s += Gt[l, i] * d[l]
            Xs[k, i] = s
        if same and (G[k + 1] == 1 or equal2(Ps[k + 1], Ps[k + 1 + p])):
            G[k] = 1
            for i in range(n):
                for j in range(n):
                    Ps[k, i, j] = Ps[k + p, i, j]
            continue
        for i in range(n):
            for j in range(n):
                D[i, j] = Ps[k + 1, i, j] - Mk[i, j]
        for i in range(n):                                   # G D
            for j in range(n):
                s = 0.0
                for l in range(n):
                    s += Gt[l, i] * D[l, j]
                GD[i, j] = s
        for i in range(n):                                   # Z + (G D) G^T, symmetrised
            for j in range(i, n):
                s = 0.0
                for l in range(n):
                    s += GD[i, l] * Gt[l, j]
                v = Z[k, i, j] + s
                if i != j:
                    s2 = 0.0
                    for l in range(n):
                        s2 += GD[j, l] * Gt[l, i]
                    v = 0.5 * (v + Z[k, j, i] + s2)
                Ps[k, i, j] = v
                Ps[k, j, i] = v
    return True


@_njit
def equal2(a, b) -> bool:
    """a == b element by element (small 2-D arrays)."""
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if a[i, j] != b[i, j]:
                return False
    return True


def grid_reason(t_js, streams: dict) -> Optional[str]:
    """Why a record is not on one clean stamp grid (None if it is)."""
    if len(t_js) == 0:
        return "no joint_states samples"
    if len(t_js) > 1 and not (np.diff(t_js) > 0).all():
        return "joint_states stamps are not strictly increasing (duplicates, reordering or a restart)"
    if len(t_js) > 2:
        d = np.diff(t_js)
        med = np.median(d)
        if (d > 1.5 * med).any():
            lost = int(np.sum(np.rint(d[d > 1.5 * med] / med) - 1))
            return (f"joint_states has {int((d > 1.5 * med).sum())} gap(s) ({lost} lost samples); "
                    "the exact engine predicts across them")
    for name, t in streams.items():
        if len(t) != len(t_js) or not np.array_equal(t, t_js):
            return f"{name} does not carry exactly the joint_states stamps (lost, extra or shifted samples)"
    return None


def run_clean(kind: str, settings: EstimatorSettings, model: ModelInfo, t_ns, th, dth_l,
              acc=None, gyro=None, u=None, stamps: Optional[dict] = None):
    """Estimates of a clean record in one compiled pass, or (None, reason).

    Inputs per joint_states stamp: t_ns, th = theta_m_s (motor-side rad, position * N), dth_l
    (joint_states velocity, load side; NaN if absent), acc (Eq. 2.37), gyro, u (torque).
    ``stamps`` maps each needed stream to its own stamp array for the grid check.
    Returns (dict of arrays in pipeline.Estimate's fields, None)."""
    if not HAVE_NUMBA:
        return None, "numba is not installed"
    if settings.adaptation() is not None and kind != "torsion":
        return None, "covariance adaptation is on (gains depend on each innovation)"
    if kind == "kkf_ag" and settings.deflection_model == "gauss_markov":
        return None, "deflection_model gauss_markov (the deflection state) runs in the exact engine only"
    t_ns = np.asarray(t_ns, dtype=np.int64)
    why = grid_reason(t_ns, stamps or {})
    if why:
        return None, why
    T = len(t_ns)
    N = model.N
    nan = np.full(T, np.nan)
    if not np.isfinite(th).all():
        return None, "non-finite motor encoder samples"
    if kind == "torsion":
        return dict(t_ns=t_ns, theta_l=th / N, dtheta_l=np.asarray(dth_l, float), b_a=nan, b_v=nan,
                    var_theta_l=nan, var_dtheta_l=nan, R_diag=(), Q_diag=(), mode=kind,
                    coasted=np.zeros(T, bool)), None
    ag = kind.endswith("_ag")
    need = {"acc": acc} | ({"gyro": gyro} if ag else {}) | ({"u": u} if kind.startswith("dkf") else {})
    for name, v in need.items():
        if v is None:
            return None, f"no {name} stream"
        if not np.isfinite(v).all():
            return None, f"invalid (non-finite / flagged) {name} samples"
    f = build_filter(kind, settings, model)
    f.reset(float(th[0]))
    kf = f.kf
    if kind.startswith("kkf"):
        Y = kkf_measurements(f, th, gyro if ag else None)
        U = np.ascontiguousarray(acc, dtype=float)
        ith, idth, iprior = 1, 2, 1
    else:
        cols = {"theta_m_s": th, "gyro": gyro, "acc": acc}
        Y = np.column_stack([cols[o] for o in f.output_names])
        U = np.ascontiguousarray(u, dtype=float)
        ith, idth, iprior = 2, 3, 2
    Y = np.ascontiguousarray(Y, dtype=float)
    X = np.empty((T, kf.n))
    Zd = np.empty((T, kf.n))
    sst = float(settings.steady_state_tol) if settings.steady_state_tol > 0 else 0.0
    chk_v = th / N
    dn = deflection_noise(settings, model) if kind == settings.filter else None
    NE = np.empty((T, kf.m))
    n_switch = int(round(settings.t_switch_s / model.Ts))
    r11 = dn.schedule(th / N, gyro, n_switch) if dn is not None else np.empty(0)
    status, k = kf_pass(kf.Ad, np.ascontiguousarray(kf.Bdu[:, 0]), kf.Cd, kf._BQBt, kf._R,
                        kf._xo, kf._M, Y, U, bool(kf.joseph), sst, iprior, chk_v,
                        float(settings.reinit_jump_rad), X, Zd, *no_full(kf.n), r11, NE)
    R_end = kf._R.copy()
    r11_after = None
    if len(r11):                      # what the core reports: R after the sample's own update
        R_end[0, 0] = dn.value if T >= n_switch else dn.floor        # R11 for a next sample
        r11_after = np.append(r11[1:], R_end[0, 0])
    if status == 1:
        return None, f"a re-initialisation (plant reset) fires at sample {k}"
    if status == 2:
        return None, f"innovation covariance not positive definite at sample {k}"
    if kind.startswith("kkf"):
        b_a, b_v = -X[:, 3], (X[:, 4] if ag else nan)
    else:
        b_a, b_v = X[:, 4], (X[:, 5] if ag else nan)
    # health (the same report as the core's): the R11 in use against the measured error power
    ref = dn if dn is not None else monitor_noise(settings, model)
    if ref is not None and dn is None:
        ref.schedule(th / N, gyro)
    health = health_from_arrays(NE, float(R_end[0, 0]) if kind.startswith("kkf") else math.nan,
                                ref.measured if ref is not None else math.nan, f.output_names)
    return dict(t_ns=t_ns, theta_l=X[:, ith], dtheta_l=X[:, idth], b_a=b_a, b_v=b_v, health=health,
                var_theta_l=Zd[:, ith], var_dtheta_l=Zd[:, idth],
                R_diag=tuple(R_end.diagonal().tolist()), Q_diag=tuple(kf._Q.diagonal().tolist()),
                mode=kind, coasted=np.zeros(T, bool), R11=r11_after), None
