"""Stage C offline: per-joint KKF + RTS smoother + EM of x1, P1, Q, R (spec 04 §7-§8.3).

One joint's kinematic model, Eqs. (5.17)-(5.18): x = [q_l, qd_l] (V1/V4; or [q_l] for the gyro
variant V2, Eq. 5.27), x_{k+1} = A x_k + B u_k + w_k, y_k = C x_k + v_k, with (A, B) the ZOH
discretisation of the continuous kinematic chain (kalman.zoh_discretize), u = stage B's output
and y = the stage-A rough position.

The passes are the project's: the forward filter is batch.kf_pass (the compiled twin of
kalman.DiscreteKalmanFilter: correct with y_k, predict x_{k+1|k} = A x_{k|k} + B u_k), the
backward pass batch.rts_pass (Eq. 5.20). This module adds the lag-one covariance
P_(k,k-1)|T = P_k|T L_{k-1}^T (spec §7.3 [Derived], = Shumway-Stoffer), the innovations
log-likelihood (spec §8.3 (b)) and the M-step of Eq. (5.23).

Speed without changing a bit: the covariance recursions (M, Z, the gain, P_k|T, the lag-one term)
do not depend on the data, and in float64 they reach an exact cycle (period 1..PERIOD_MAX) after a
few hundred samples. A step whose inputs equal, bit for bit, those of the step p samples earlier
has the same outputs, so the E-step kernels below copy them instead of recomputing (the same
arithmetic as batch.kf_pass / rts_pass otherwise; batch.rts_memo is the smoother's; test_arm_kkf_em
holds them array_equal).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .. import batch
from ..kalman import zoh_discretize

__all__ = ["kinematic_model", "JointCov", "smooth", "em", "EMResult", "floor_spd", "m_step"]


PERIOD_MAX = 8            # longest exact cycle of the covariance recursion looked for (0: recompute every step)


@batch._njit
def _kf_em(Ad, bu, Cd, BQBt, R, xo0, M0, Y, U, X, XO, Zf, Mf, KT, F, pmax):
    """batch.kf_pass as the E-step calls it (constant R, no gain freeze, full histories; the same
    arithmetic), plus the memo: once the prior M(k) equals M(k-p) bit for bit (p <= pmax), sample
    k's gain, Z and M(k+1) are those of sample k-p. KT[k] keeps the gain, F[k] the p sample k
    copied with (0: computed), which the backward passes read. Returns (status, k, p):
    status 0 ok, 2 = S not positive definite at sample k; p the period found (0: none)."""
    T = Y.shape[0]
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
    zn = np.zeros((n, n))
    zmn = np.zeros((m, n))
    p = 0
    for k in range(T):
        for i in range(m):                                   # innovation, Eq. (3.10c)
            s = Y[k, i]
            for j in range(n):
                s -= Cd[i, j] * xo[j]
            innov[i] = s
        if k > 0 and p == 0:                                 # look for a cycle M(k) = M(k-q), k-q >= 1
            for q in range(1, min(pmax, k - 1) + 1):
                if batch.equal2(Mf[k - 1], Mf[k - 1 - q]):
                    p = q
                    break
        if p > 0 and F[k - 1] != p and not batch.equal2(M, Mf[k - 1 - p]):   # F[k-1] = p: M(k) = Mf[k-1-p]
            p = 0
        F[k] = p
        if p > 0:                                            # same input as sample k-p: same outputs
            for i in range(n):
                for l in range(m):
                    Kt[l, i] = KT[k - p, l, i]
                for j in range(n):
                    Z[i, j] = Zf[k - p, i, j]
                    Mn[i, j] = Mf[k - p, i, j]
        else:
            if not batch._gain(Cd, M, R, zmn, CM, S, L, Kt):     # as batch.kf_pass
                return 2, k, p
            batch._correct_cov(M, CM, Kt, Z)
            batch._predict_cov(Ad, BQBt, zn, Z, AZ, Mn)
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
        for i in range(n):
            X[k, i] = x[i]
            XO[k, i] = xo[i]
            for l in range(m):
                KT[k, l, i] = Kt[l, i]
            for j in range(n):
                Zf[k, i, j] = Z[i, j]
                Mf[k, i, j] = Mn[i, j]
                M[i, j] = Mn[i, j]
    return 0, T, p


@batch._njit
def _stats(A, B, C, Y, U, x1, P1, R, Z, XO, M, Xs, Ps, lag_out, want_lag, p, F, G):
    """One sweep over the E-step: innovations log-likelihood (spec §8.3 (b)), the lag-one
    covariance P_(k,k-1)|T = P_k|T P_k|k-1^-1 A P_k-1|k-1 (5.20d, [Derived] form) and the sums of
    Eq. (5.23b, c). Explicit loops over the (1- or 2-state) joint model: no (T, n, n) temporaries.
    Memo (period p > 0): sample k's covariance terms are those of k-p when M_k-1, Z_k-1 (F, the
    filter's copies), P_k|T and P_k-1|T (G, the smoother's) equal theirs at k-p; they are kept in
    rings of p slots. The data terms are always computed, in the same order."""
    T, n = Xs.shape
    ll = 0.0
    SQ = np.zeros((n, n))
    SR = 0.0
    Lt = np.empty((n, n))
    Mi = np.empty((n, n))
    AZ = np.empty((n, n))
    lg = np.empty((n, n))
    r = np.empty(n)
    mem = p > 0
    w = max(p, 1)
    LOG = np.empty(w)                                   # rings: log(2 pi S_k), S_k, C P_k|T C^T,
    SK = np.empty(w)
    CPC = np.empty(w)
    LAG = np.empty((w, n, n))                           # the lag-one term,
    TRM = np.empty((w, n, n, 3))                        # al, la, apa of the (5.23b) summand
    for k in range(T):
        same = mem and k - 1 - p >= 0 and F[k - 1] == p and G[k - p] == 1 and G[k - 1 - p] == 1
        c = k % w
        # prior of sample k
        e = Y[k, 0]
        for i in range(n):
            xo = x1[i] if k == 0 else XO[k - 1, i]
            e -= C[0, i] * xo
        if same:
            Sk, lgS = SK[c], LOG[c]
        else:
            Sk = R
            for i in range(n):
                for j in range(n):
                    Sk += C[0, i] * (P1[i, j] if k == 0 else M[k - 1, i, j]) * C[0, j]
            lgS = math.log(2.0 * math.pi * Sk)
        ll -= 0.5 * (lgS + e * e / Sk)
        res = Y[k, 0]
        for i in range(n):
            res -= C[0, i] * Xs[k, i]
        if same:
            cpc = CPC[c]
        else:
            cpc = 0.0
            for i in range(n):
                for j in range(n):
                    cpc += C[0, i] * Ps[k, i, j] * C[0, j]
            if mem:
                SK[c], LOG[c], CPC[c] = Sk, lgS, cpc
        SR += res * res + cpc
        if k == 0:
            continue
        for i in range(n):                       # residual x_k|T - A x_k-1|T - B u_k-1
            acc = Xs[k, i] - B[i, 0] * U[k - 1]
            for l in range(n):
                acc -= A[i, l] * Xs[k - 1, l]
            r[i] = acc
        if same:
            for i in range(n):
                for j in range(n):
                    if want_lag:
                        lag_out[k, i, j] = LAG[c, i, j]
                    al = TRM[c, i, j, 0]
                    la = TRM[c, i, j, 1]
                    apa = TRM[c, i, j, 2]
                    SQ[i, j] += r[i] * r[j] + Ps[k, i, j] - al - la + apa
            continue
        Mk = M[k - 1]
        if n == 1:
            Mi[0, 0] = 1.0 / Mk[0, 0]
        else:
            det = Mk[0, 0] * Mk[1, 1] - Mk[0, 1] * Mk[1, 0]
            Mi[0, 0] = Mk[1, 1] / det
            Mi[1, 1] = Mk[0, 0] / det
            Mi[0, 1] = -Mk[0, 1] / det
            Mi[1, 0] = -Mk[1, 0] / det
        for i in range(n):                       # A Z_{k-1}
            for j in range(n):
                acc = 0.0
                for l in range(n):
                    acc += A[i, l] * Z[k - 1, l, j]
                AZ[i, j] = acc
        for i in range(n):                       # L^T = M^-1 A Z
            for j in range(n):
                acc = 0.0
                for l in range(n):
                    acc += Mi[i, l] * AZ[l, j]
                Lt[i, j] = acc
        for i in range(n):                       # lag = P_k|T L^T
            for j in range(n):
                acc = 0.0
                for l in range(n):
                    acc += Ps[k, i, l] * Lt[l, j]
                lg[i, j] = acc
                if want_lag:
                    lag_out[k, i, j] = acc
                if mem:
                    LAG[c, i, j] = acc
        for i in range(n):                       # (5.23b) summand
            for j in range(n):
                al = 0.0
                la = 0.0
                apa = 0.0
                for l in range(n):
                    al += A[i, l] * lg[j, l]
                    la += lg[i, l] * A[j, l]
                    for m in range(n):
                        apa += A[i, l] * Ps[k - 1, l, m] * A[j, m]
                if mem:
                    TRM[c, i, j, 0] = al
                    TRM[c, i, j, 1] = la
                    TRM[c, i, j, 2] = apa
                SQ[i, j] += r[i] * r[j] + Ps[k, i, j] - al - la + apa
    return ll, SQ, SR


@functools.lru_cache(maxsize=8)
def _kinematic_model(dt: float, order: int):
    if order not in (1, 2):
        raise ValueError("kinematic model order must be 1 or 2")
    Ac = np.diag(np.ones(order - 1), 1)
    Bu = np.zeros((order, 1))
    Bu[-1, 0] = 1.0
    A, B, _ = zoh_discretize(Ac, Bu, np.eye(order), dt)
    C = np.zeros((1, order))
    C[0, 0] = 1.0
    for x in (A, B, C):
        x.flags.writeable = False
    return A, B, C


def kinematic_model(dt: float, order: int = 2):
    """(A, B, C) of one joint: order 2 = double integrator driven by the acceleration (5.17),
    order 1 = integrator driven by the velocity (5.27); ZOH, so B = [dt^2/2, dt]^T / [dt]."""
    return tuple(x.copy() for x in _kinematic_model(float(dt), int(order)))


def floor_spd(P, floor: float):
    """Symmetrise and floor the eigenvalues at `floor` (spec §8.3: 1e-16 in squared state units)."""
    P = 0.5 * (P + P.T)
    w, V = np.linalg.eigh(P)
    if w[0] >= floor:
        return P
    return (V * np.maximum(w, floor)) @ V.T


@dataclass
class JointCov:
    """x1, P1, Q, R of one joint's filter (spec §7.1)."""

    x1: np.ndarray
    P1: np.ndarray
    Q: np.ndarray
    R: float

    def copy(self) -> "JointCov":
        return JointCov(np.array(self.x1, float), np.array(self.P1, float), np.array(self.Q, float), float(self.R))


def _check(Y, U):
    Y = np.ascontiguousarray(np.asarray(Y, float).reshape(-1, 1))
    U = np.ascontiguousarray(np.asarray(U, float).reshape(-1))
    if Y.shape[0] != U.shape[0] or Y.shape[0] < 3:
        raise ValueError("y and u must have the same length (>= 3 samples)")
    if not (np.isfinite(Y).all() and np.isfinite(U).all()):
        raise ValueError("the offline pass needs finite y and u on every sample")
    return Y, U


def smooth(A, B, C, Y, U, cov: JointCov, lag: bool = True, period_max: int = PERIOD_MAX) -> dict:
    """Filter (5.19) + smoother (5.20) + lag-one (5.20d) + log-likelihood of one joint.
    period_max: the memo of the covariance cycle (module docstring; 0 recomputes every step).

    Returns X (T, n) = x_k|k, Z = P_k|k, XO / M = x_{k+1|k}, P_{k+1|k} (predicted after sample k),
    Xs, Ps = x_k|T, P_k|T, ll (innovations log-likelihood), SQ / SR the sums of Eq. (5.23b, c),
    period (the covariance cycle the memo used, 0: none) and, with lag=True, lag[k] = P_(k,k-1)|T
    (lag[0] = 0, unused)."""
    Y, U = _check(Y, U)
    T, n = Y.shape[0], A.shape[0]
    X, XO = np.empty((T, n)), np.empty((T, n))
    Z, M = np.empty((T, n, n)), np.empty((T, n, n))
    F, G = np.zeros(T, np.int64), np.zeros(T, np.int64)        # the memo's copy flags (kernels)
    R = np.array([[float(cov.R)]])
    status, k, p = _kf_em(A, np.ascontiguousarray(B[:, 0]), C, np.ascontiguousarray(cov.Q), R,
                          np.array(cov.x1, float), np.array(cov.P1, float), Y, U, X, XO, Z, M,
                          np.empty((T, C.shape[0], n)), F, int(period_max))
    if status != 0:
        raise ValueError(f"forward pass failed at sample {k}: innovation covariance not positive definite")
    Xs, Ps = np.empty_like(X), np.empty_like(Z)
    batch.rts_memo(A, X, Z, XO, M, Xs, Ps, F, G, p)
    if not np.isfinite(Xs).all():
        raise ValueError("backward pass: a predicted covariance is not positive definite")
    lg = np.zeros_like(Ps) if lag else np.empty((0, n, n))
    ll, SQ, SR = _stats(A, B, C, Y, U, np.asarray(cov.x1, float), np.asarray(cov.P1, float), float(cov.R), Z, XO,
                        M, Xs, Ps, lg, bool(lag), p, F, G)
    out = dict(X=X, Z=Z, XO=XO, M=M, Xs=Xs, Ps=Ps, ll=float(ll), SQ=SQ, SR=float(SR), period=int(p))
    if lag:
        out["lag"] = lg
    return out


def m_step(A, B, C, Y, U, s: dict, floor: float = 1e-16, fit=("x1", "P1", "Q", "R"), cov: Optional[JointCov] = None):
    """Eq. (5.23) from one E-step (A, B, C fixed, as in ch. 5)."""
    Xs, Ps = s["Xs"], s["Ps"]
    T = Xs.shape[0]
    new = cov.copy() if cov is not None else JointCov(Xs[0].copy(), Ps[0].copy(), np.eye(A.shape[0]), 1.0)
    if "x1" in fit:
        new.x1 = Xs[0].copy()                                          # (5.23a)
    if "P1" in fit:
        d = Xs[0] - new.x1
        new.P1 = floor_spd(Ps[0] + np.outer(d, d), floor)
    if "Q" in fit:                                                     # (5.23b)
        new.Q = floor_spd(s["SQ"] / (T - 1), floor)
    if "R" in fit:                                                     # (5.23c)
        new.R = s["SR"] / T
    return new


@dataclass
class EMResult:
    cov: JointCov
    ll: list = field(default_factory=list)      # log-likelihood of every E-step (non-decreasing)
    iterations: int = 0
    converged: bool = False
    passes: Optional[dict] = None               # the last E-step (with the returned cov)


def em(A, B, C, Y, U, cov0: JointCov, max_iter: int = 200, rel_tol: float = 1e-6, floor: float = 1e-16,
       fit=("x1", "P1", "Q", "R"), period_max: int = PERIOD_MAX) -> EMResult:
    """EM of spec §8.3 for one joint: E-step = smooth(), M-step = Eq. (5.23); stop when the
    log-likelihood rises by less than rel_tol |ll| or after max_iter M-steps. The returned
    passes are the smoother run with the returned parameters. period_max: smooth()'s memo."""
    cov = cov0.copy()
    res = EMResult(cov)
    s = smooth(A, B, C, Y, U, cov, lag=False, period_max=period_max)
    res.ll.append(s["ll"])
    for it in range(int(max_iter)):
        cov = m_step(A, B, C, Y, U, s, floor, fit, cov)
        s = smooth(A, B, C, Y, U, cov, lag=False, period_max=period_max)
        res.ll.append(s["ll"])
        res.iterations = it + 1
        if res.ll[-1] - res.ll[-2] < rel_tol * abs(res.ll[-1]):
            res.converged = True
            break
    res.cov, res.passes = cov, s
    return res
