"""Offline (acausal) load-side estimate over a whole record: KKF forward pass + RTS backward pass.

Why: between ILC iterations the whole record of iteration k is available, so the learning signal
for iteration k+1 need not be causal (spec 04 §5 / §7.3, spec 06 §7: "the acausal estimate of
trial j is used to update trial j+1"). On the single joint the forward model is the KKF of spec 02
§4 (kinematic model, pre-filtered motor-encoder pseudo-measurement, gyro, accelerometer input);
the backward pass is the Rauch-Tung-Striebel recursion of seed Eq. (5.20) (spec 04 §7.3):

    G_k      = Z_k A^T M_{k+1}^{-1}
    x_{k|T}  = x_k + G_k (x_{k+1|T} - x^o_{k+1})
    P_{k|T}  = Z_k + G_k (P_{k+1|T} - M_{k+1}) G_k^T

with x_k, Z_k the a-posteriori and x^o_{k+1}, M_{k+1} the a-priori quantities of the forward
filter (kalman.DiscreteKalmanFilter). A sample with a missing / non-finite part is coasted
(prediction only) in the forward pass, exactly as the live estimator does, and smoothed over.
Covariances from the settings (Table 3.1 by default); optionally R is re-estimated by EM (the
diagonal M-step of spec 04 §8.3 with Q held fixed). Used by the ILC trainer's `smoother` learning
signal (flexjoint_ilc.trainer, docs/ilc.md).
R is taken as the settings give it (``R11_mode`` is the causal node's setting; the smoother's caller
chooses its R11, e.g. the trainer's ``smoother_R11``).
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from .pipeline import EstimatorSettings, ModelInfo, build_filter, model_from_settings

__all__ = ["rts_backward", "kkf_smooth"]


def rts_backward(A, X, Z, XO, M) -> tuple:
    """RTS recursion (seed Eq. 5.20) over a forward pass: X (T, n) a-posteriori states, Z (T, n, n)
    their covariances, XO (T, n) / M (T, n, n) the priors x^o_{k+1}, M_{k+1} predicted after
    sample k. Returns the smoothed states (T, n) and covariances (T, n, n)."""
    T, n = X.shape
    Xs, Ps = np.empty_like(X), np.empty_like(Z)
    Xs[-1], Ps[-1] = X[-1], Z[-1]
    for k in range(T - 2, -1, -1):
        # G^T = M^-1 (A Z_k); M symmetric positive definite -> Cholesky solve, no inverse
        Gt = cho_solve(cho_factor(M[k], check_finite=False), A @ Z[k], check_finite=False)
        G = Gt.T
        Xs[k] = X[k] + G @ (Xs[k + 1] - XO[k])
        P = Z[k] + G @ (Ps[k + 1] - M[k]) @ Gt
        Ps[k] = 0.5 * (P + P.T)
    return Xs, Ps


def kkf_smooth(theta_m_s, acc, gyro=None, settings: Optional[EstimatorSettings] = None,
               model: Optional[ModelInfo] = None, em_R: int = 0, em_tol: float = 1e-3,
               compiled: bool = True) -> dict:
    """Smoothed load angle / rate of a whole single-joint record.

    theta_m_s: motor encoder (motor-side rad); acc: load angular acceleration from the pair,
    Eq. (2.37) (rad/s^2); gyro: rad/s (KKF-AG) or None (KKF-A). NaN entries are coasted.
    settings: estimator settings (filter kkf_ag / kkf_a, beta, Q, R, ...; adaptation is ignored:
    the smoother needs the forward covariances of a fixed model). Samples before the first finite
    encoder reading are NaN in the output (the filter starts there, as the live estimator does).
    em_R: up to this many EM iterations on the measurement covariance R (diagonal M-step of
    spec 04 §8.3, Eq. C.10: R = mean of (y - C x_{k|T})^2 + C P_{k|T} C^T over the record),
    stopping when no entry changes by more than em_tol (relative). Q stays fixed.
    compiled: a record without gaps runs both passes compiled (batch.kf_pass / rts_pass);
    False forces the per-sample numpy loop (the reference).
    Returns theta_l, dtheta_l, var_theta_l (smoothed), theta_l_filtered (the forward pass,
    = the causal estimator's output), each (T,), and the R diagonal used."""
    s = settings or EstimatorSettings(filter="kkf_ag" if gyro is not None else "kkf_a")
    if s.adapt_R or s.adapt_Q:
        s = EstimatorSettings.from_mapping(dict(s.to_mapping(), adapt_R=False, adapt_Q=False))
    kind = s.filter if s.filter.startswith("kkf") else ("kkf_ag" if gyro is not None else "kkf_a")
    if kind == "kkf_ag" and gyro is None:
        raise ValueError("KKF-AG smoothing needs the gyro signal")
    model = model or model_from_settings(s)
    th = np.asarray(theta_m_s, float).ravel()
    a = np.asarray(acc, float).ravel()
    g = None if kind == "kkf_a" else np.asarray(gyro, float).ravel()
    T = th.size
    if a.size != T or (g is not None and g.size != T):
        raise ValueError("theta_m_s, acc and gyro must have equal length")
    ok = np.isfinite(th) & np.isfinite(a) & (np.isfinite(g) if g is not None else True)
    first = np.flatnonzero(np.isfinite(th))
    if not len(first):
        raise ValueError("no finite motor-encoder sample to start the smoother from")
    R = None
    history = []
    for it in range(max(0, int(em_R)) + 1):
        X, Z, Xs, Ps, Y, kf = _pass(kind, s, model, th, a, g, ok, first[0], R, compiled)
        R_used = kf.R.diagonal().copy()
        history.append(R_used)
        if it == em_R:
            break
        C = kf.Cd                                    # M-step for diagonal R over the valid samples
        res = Y[ok] - Xs[ok] @ C.T
        CPC = np.einsum("ij,kjl,il->ki", C, Ps[ok], C)
        R_new = np.maximum(np.mean(res ** 2 + CPC, axis=0), 1e-300)
        done = np.all(np.abs(R_new - R_used) <= em_tol * R_used)
        R = R_new
        if done:
            X, Z, Xs, Ps, Y, kf = _pass(kind, s, model, th, a, g, ok, first[0], R, compiled)
            history.append(R.copy())
            break
    return {"theta_l": Xs[:, 1].copy(), "dtheta_l": Xs[:, 2].copy(), "var_theta_l": Ps[:, 1, 1].copy(),
            "theta_l_filtered": X[:, 1].copy(), "n_coasted": int(T - ok.sum()), "filter": kind,
            "R_diag": kf.R.diagonal().copy(), "R_history": np.array(history)}


def _pass(kind, s, model, th, a, g, ok, k0, R, compiled=True):
    """One KKF forward pass (with R overriding the settings' if given) and the RTS backward pass."""
    f = build_filter(kind, s, model)
    if R is not None:
        f.kf._R1 = np.diag(R)
    f.reset(float(th[k0]))
    kf = f.kf
    T, n, m = th.size, kf.n, kf.m
    if compiled and ok[k0:].all():     # a clean record: both passes compiled (flexjoint_estimation.batch)
        compiled = _compiled_pass(f, th[k0:], a[k0:], g[k0:] if g is not None else None)
        if compiled is not None:
            pad = lambda v: np.concatenate([np.full((k0,) + v.shape[1:], np.nan), v]) if k0 else v  # noqa: E731
            return tuple(pad(v) for v in compiled[:5]) + (kf,)
    X, XO = np.full((T, n), np.nan), np.full((T, n), np.nan)
    Z, M = np.full((T, n, n), np.nan), np.full((T, n, n), np.nan)
    Y = np.full((T, m), np.nan)
    last_acc = 0.0
    for k in range(k0, T):             # as the live core: nothing before the first encoder sample
        if math.isfinite(a[k]):
            last_acc = a[k]            # the core holds the latest valid acceleration, coasted or not
        if ok[k]:
            f.update(th[k], a[k], None if g is None else g[k])
            Y[k] = f._y
        else:                          # coast: prediction only, the pre-filter holds its input
            f.coast(th[k] if math.isfinite(th[k]) else None, last_acc)
        X[k], Z[k], XO[k], M[k] = kf.x, kf.Z, kf.x_prior, kf.M
    Xs, Ps = np.full_like(X, np.nan), np.full_like(Z, np.nan)
    Xs[k0:], Ps[k0:] = rts_backward(kf.Ad, X[k0:], Z[k0:], XO[k0:], M[k0:])
    return X, Z, Xs, Ps, Y, kf


def _compiled_pass(f, th, a, g):
    """(X, Z, Xs, Ps, Y) of a record without gaps through batch.kf_pass + batch.rts_pass (the
    same arithmetic as the per-sample loop below, ~10x faster); None without numba."""
    from . import batch
    if not batch.HAVE_NUMBA:
        return None
    kf = f.kf
    T, n = th.size, kf.n
    Y = batch.kkf_measurements(f, th, g)
    X, Zd, XO = np.empty((T, n)), np.empty((T, n)), np.empty((T, n))
    Z, M = np.empty((T, n, n)), np.empty((T, n, n))
    status, k = batch.kf_pass(kf.Ad, np.ascontiguousarray(kf.Bdu[:, 0]), kf.Cd, kf._BQBt, kf._R, kf._xo, kf._M,
                              Y, np.ascontiguousarray(a), bool(kf.joseph), 0.0, 0, th, 0.0, X, Zd, XO, Z, M,
                              np.empty(0), np.empty((0, kf.m)))
    if status != 0:
        raise ValueError(f"smoother forward pass failed at sample {k} (innovation covariance not PD)")
    Xs, Ps = batch.rts_pass(kf.Ad, X, Z, XO, M)
    if not np.isfinite(Xs).all():
        raise ValueError("smoother backward pass: a predicted covariance is not positive definite")
    return X, Z, Xs, Ps, Y
