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


@batch._njit
def _stats(A, B, C, Y, U, x1, P1, R, Z, XO, M, Xs, Ps, lag_out, want_lag):
    """One sweep over the E-step: innovations log-likelihood (spec §8.3 (b)), the lag-one
    covariance P_(k,k-1)|T = P_k|T P_k|k-1^-1 A P_k-1|k-1 (5.20d, [Derived] form) and the sums of
    Eq. (5.23b, c). Explicit loops over the (1- or 2-state) joint model: no (T, n, n) temporaries."""
    T, n = Xs.shape
    ll = 0.0
    SQ = np.zeros((n, n))
    SR = 0.0
    Lt = np.empty((n, n))
    Mi = np.empty((n, n))
    AZ = np.empty((n, n))
    lg = np.empty((n, n))
    r = np.empty(n)
    for k in range(T):
        # prior of sample k
        e = Y[k, 0]
        Sk = R
        for i in range(n):
            xo = x1[i] if k == 0 else XO[k - 1, i]
            e -= C[0, i] * xo
            for j in range(n):
                Sk += C[0, i] * (P1[i, j] if k == 0 else M[k - 1, i, j]) * C[0, j]
        ll -= 0.5 * (math.log(2.0 * math.pi * Sk) + e * e / Sk)
        res = Y[k, 0]
        cpc = 0.0
        for i in range(n):
            res -= C[0, i] * Xs[k, i]
            for j in range(n):
                cpc += C[0, i] * Ps[k, i, j] * C[0, j]
        SR += res * res + cpc
        if k == 0:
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
        for i in range(n):                       # residual x_k|T - A x_k-1|T - B u_k-1
            acc = Xs[k, i] - B[i, 0] * U[k - 1]
            for l in range(n):
                acc -= A[i, l] * Xs[k - 1, l]
            r[i] = acc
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


def smooth(A, B, C, Y, U, cov: JointCov, lag: bool = True) -> dict:
    """Filter (5.19) + smoother (5.20) + lag-one (5.20d) + log-likelihood of one joint.

    Returns X (T, n) = x_k|k, Z = P_k|k, XO / M = x_{k+1|k}, P_{k+1|k} (predicted after sample k),
    Xs, Ps = x_k|T, P_k|T, ll (innovations log-likelihood), SQ / SR the sums of Eq. (5.23b, c)
    and, with lag=True, lag[k] = P_(k,k-1)|T (lag[0] = 0, unused)."""
    Y, U = _check(Y, U)
    T, n = Y.shape[0], A.shape[0]
    X, Zd, XO = np.empty((T, n)), np.empty((T, n)), np.empty((T, n))
    Z, M = np.empty((T, n, n)), np.empty((T, n, n))
    R = np.array([[float(cov.R)]])
    status, k = batch.kf_pass(A, np.ascontiguousarray(B[:, 0]), C, np.ascontiguousarray(cov.Q), R,
                              np.array(cov.x1, float), np.array(cov.P1, float), Y, U, False, 0.0, 0,
                              U, 0.0, X, Zd, XO, Z, M, np.empty(0), np.empty((0, C.shape[0])))
    if status != 0:
        raise ValueError(f"forward pass failed at sample {k}: innovation covariance not positive definite")
    Xs, Ps = batch.rts_pass(A, X, Z, XO, M)
    if not np.isfinite(Xs).all():
        raise ValueError("backward pass: a predicted covariance is not positive definite")
    lg = np.zeros_like(Ps)
    ll, SQ, SR = _stats(A, B, C, Y, U, np.asarray(cov.x1, float), np.asarray(cov.P1, float), float(cov.R), Z, XO,
                        M, Xs, Ps, lg, bool(lag))
    out = dict(X=X, Z=Z, XO=XO, M=M, Xs=Xs, Ps=Ps, ll=float(ll), SQ=SQ, SR=float(SR))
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
       fit=("x1", "P1", "Q", "R")) -> EMResult:
    """EM of spec §8.3 for one joint: E-step = smooth(), M-step = Eq. (5.23); stop when the
    log-likelihood rises by less than rel_tol |ll| or after max_iter M-steps. The returned
    passes are the smoother run with the returned parameters."""
    cov = cov0.copy()
    res = EMResult(cov)
    s = smooth(A, B, C, Y, U, cov, lag=False)
    res.ll.append(s["ll"])
    for it in range(int(max_iter)):
        cov = m_step(A, B, C, Y, U, s, floor, fit, cov)
        s = smooth(A, B, C, Y, U, cov, lag=False)
        res.ll.append(s["ll"])
        res.iterations = it + 1
        if res.ll[-1] - res.ll[-2] < rel_tol * abs(res.ll[-1]):
            res.converged = True
            break
    res.cov, res.passes = cov, s
    return res
