"""Stage C online: the n decoupled joint filters of spec 04 §7.1 as one block-diagonal
kalman.DiscreteKalmanFilter, with the one-step maximisation + exponential moving average of
§8.4 (Eqs. 5.24-5.25) as its adaptation hook.

State order is joint-interleaved, x = [q_1, qd_1, ..., q_n, qd_n] (or [q_1 .. q_n] for the gyro
variant), so that each joint's Q_i is one diagonal block: with block-diagonal Q, R, P_1 the stacked
filter is exactly the set of per-joint filters (spec §7.1 [Derived]); the adaptation keeps the
blocks and drops any cross-joint term.
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from ..kalman import DiscreteKalmanFilter
from .em import JointCov, floor_spd, kinematic_model

__all__ = ["OnlineMaximisation", "stacked_filter", "blocks", "block_diag"]


def block_diag(blocks_):
    b = [np.atleast_2d(np.asarray(x, float)) for x in blocks_]
    m = b[0].shape[0]
    out = np.zeros((m * len(b), m * len(b)))
    for i, x in enumerate(b):
        out[i * m:(i + 1) * m, i * m:(i + 1) * m] = x
    return out


def blocks(P, m: int) -> np.ndarray:
    """The n diagonal m x m blocks of a stacked (n m) x (n m) matrix, shape (n, m, m)."""
    n = P.shape[0] // m
    return np.stack([P[i * m:(i + 1) * m, i * m:(i + 1) * m] for i in range(n)])


class OnlineMaximisation:
    """AdaptationHook of kalman.DiscreteKalmanFilter: Eqs. (5.24)-(5.25) per joint.

    At step k (after the correction, before the prediction; the filter's M and R are still
    P_k|k-1 and R_k):
        K_k          = P_k|k-1 C^T (C P_k|k-1 C^T + R_k)^-1
        P_(k,k-1)|k  = (I - K_k C) A P_k-1|k-1                                   (5.19f)
        Q^o_{k+1}    = dx dx^T + P_k|k - A P_(k,k-1)|k^T - P_(k,k-1)|k A^T + A P_k-1|k-1 A^T,
                       dx = x_k|k - A x_k-1|k-1 - B u_k-1 = x_k|k - x_k|k-1       (5.24a)
        R^o_{k+1}    = (y_k - C x_k|k)^2 + C P_k|k C^T                             (5.24b)
        Q_{k+1} = (1 - 1/N_Q) Q_k + Q^o_{k+1} / N_Q,  R likewise                  (5.25)
    The per-joint 2x2 (or 1x1) blocks are computed side by side; cross-joint terms never appear.
    Eigenvalues are floored at `floor` (Q) and R at r_floor, so both stay symmetric positive
    definite. x1, P1 are not adapted (real-time case, §8.4)."""

    def __init__(self, A, C, m: int, N_Q: float = 500.0, N_R: float = 500.0, adapt_Q: bool = True,
                 adapt_R: bool = True, floor: float = 1e-16, r_floor: float = 1e-16):
        if not (N_Q >= 1 and N_R >= 1):
            raise ValueError("N_Q and N_R must be >= 1 (spec §8.4)")
        A, C = np.asarray(A, float), np.asarray(C, float)
        self.m = m = int(m)
        self.nj = A.shape[0] // m
        self.A1 = A[:m, :m].copy()                 # one joint's model (the stack is block-diagonal)
        self._A1T = self.A1.T.copy()
        self.N_Q, self.N_R = float(N_Q), float(N_R)
        self.adapt_Q, self.adapt_R = bool(adapt_Q), bool(adapt_R)
        self.floor, self.r_floor = float(floor), float(r_floor)
        self._j = np.arange(self.nj)
        self.n_updates = 0

    def _blk(self, P):
        n, m = self.nj, self.m
        return P.reshape(n, m, n, m)[self._j, :, self._j, :]          # (n, m, m) diagonal blocks

    def update(self, kf, y, x_post, x_prior, Z, Z_prev):
        R_next = Q_next = None
        n, m = self.nj, self.m
        Zb = self._blk(Z)
        if self.adapt_R:
            r = y - x_post.reshape(n, m)[:, 0]                      # C = [1 0] per joint
            Ro = r * r + Zb[:, 0, 0]
            Rd = np.diag(kf.R)
            R_next = np.diag(np.maximum(Rd + (Ro - Rd) / self.N_R, self.r_floor))
        if self.adapt_Q and Z_prev is not None:
            Mb, Zp = self._blk(kf.M), self._blk(Z_prev)
            K = Mb[:, :, 0] / (Mb[:, 0, 0] + np.diag(kf.R))[:, None]   # gain per joint (scalar S)
            AZp = self.A1 @ Zp                                       # (n, m, m)
            lag = AZp - K[:, :, None] * AZp[:, None, 0, :]           # (I - K C) A P_k-1|k-1
            dx = (x_post - x_prior).reshape(n, m)
            lagAT = lag @ self._A1T
            Qo = dx[:, :, None] * dx[:, None, :] + Zb - np.swapaxes(lagAT, 1, 2) - lagAT + AZp @ self._A1T
            Qb = self._blk(kf.Q)
            Qb = Qb + (Qo - Qb) / self.N_Q
            Qb = 0.5 * (Qb + np.swapaxes(Qb, 1, 2))
            if m == 2:                                               # smallest eigenvalue, closed form
                h = 0.5 * (Qb[:, 0, 0] + Qb[:, 1, 1])
                lo = h - np.sqrt(np.maximum(h * h - (Qb[:, 0, 0] * Qb[:, 1, 1] - Qb[:, 0, 1] ** 2), 0.0))
            else:
                lo = Qb[:, 0, 0]
            for i in np.flatnonzero(lo < self.floor):
                Qb[i] = floor_spd(Qb[i], self.floor)
            Qf = np.zeros((n, m, n, m))
            Qf[self._j, :, self._j, :] = Qb
            Q_next = Qf.reshape(n * m, n * m)
        self.n_updates += 1
        return R_next, Q_next


def stacked_filter(dt: float, covs: Sequence[JointCov], order: int = 2,
                   adapter: Optional[OnlineMaximisation] = None, N_Q: float = 500.0, N_R: float = 500.0,
                   adapt: bool = False, adapt_Q: bool = True, adapt_R: bool = True):
    """The n joint filters of spec §7.1 as one DiscreteKalmanFilter (Bdw = I: Q is the full
    per-joint 2x2 of Eq. 5.17). With adapt=True the §8.4 hook is attached."""
    A1, B1, C1 = kinematic_model(dt, order)
    n = len(covs)
    A = np.kron(np.eye(n), A1)
    B = np.kron(np.eye(n), B1)
    C = np.kron(np.eye(n), C1)
    Q = block_diag([c.Q for c in covs])
    R = np.diag([c.R for c in covs])
    P1 = block_diag([c.P1 for c in covs])
    x1 = np.concatenate([np.asarray(c.x1, float) for c in covs])
    if adapt and adapter is None:
        adapter = OnlineMaximisation(A, C, order, N_Q, N_R, adapt_Q, adapt_R)
    kf = DiscreteKalmanFilter(A, B, np.eye(A.shape[0]), C, Q, R, x1, P1, adapter=adapter, check_inputs=False)
    return kf
