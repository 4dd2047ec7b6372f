"""The MD-KKF's kinematic model: open loop (4.7), error model (4.12)-(4.13), recovery (4.17).

Spec ../shared/spec/03-end-effector-mdkkf.md §4-§5. Frames (spec §2, §9.1): world {s} z up;
body {b} = the IMU axes, origin at the IMU point ("wrist"); R maps body to world. Error
convention (4.8): error = open loop - true, orientation error psi left-multiplicative in world
axes, R^o = (I - [psi x]) R. Error state dx = [dp, dv, psi] (9); IMU noise w = [n_w, n_f] (6).
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .settings import GAIN_MODES, VARIANTS, EESettings  # in __all__: the model's names before the split

try:                                      # numba compiles the per-sample kernels (pinned dependency)
    from ..numba_cache import njit_cached
    _njit = njit_cached()
except ImportError:                       # pragma: no cover
    def _njit(f):
        return f

__all__ = ["EESettings", "skew", "project_so3", "open_loop_step", "error_blocks", "phi_gamma",
           "recover", "tcp_velocity", "rotation_error", "C_POS", "GAIN_MODES", "VARIANTS"]

# (4.11b): dy = p~ - p^o = C dx + n_p
C_POS = np.hstack([-np.eye(3), np.zeros((3, 6))])


# --------------------------------------------------------------------------------------------
# SO(3) helpers and Eqs. (4.7), (4.12)-(4.13), (4.17), compiled (numba) because a 1 kHz filter
# cannot afford ~100 numpy calls of ~1 us each per sample; the same functions serve the filter,
# the baselines and the tests (plain-numpy oracles in the tests: scipy expm, Rotation).
# Arguments are float64 numpy arrays.
# --------------------------------------------------------------------------------------------

@_njit
def skew(a) -> np.ndarray:
    """[a x] of Eq. (4.2)."""
    S = np.zeros((3, 3))
    S[0, 1], S[0, 2], S[1, 2] = -a[2], a[1], -a[0]
    S[1, 0], S[2, 0], S[2, 1] = a[2], -a[1], a[0]
    return S


@_njit
def _det3(A) -> float:
    return (A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]) - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
            + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]))


@_njit
def _inv3(A):
    """Explicit inverse of a 3x3 matrix (adjugate / determinant)."""
    B = np.empty((3, 3))
    B[0, 0] = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    B[0, 1] = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    B[0, 2] = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    B[1, 0] = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    B[1, 1] = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    B[1, 2] = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    B[2, 0] = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    B[2, 1] = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    B[2, 2] = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    return B / (A[0, 0] * B[0, 0] + A[0, 1] * B[1, 0] + A[0, 2] * B[2, 0])


@_njit
def project_so3(R) -> np.ndarray:
    """Nearest rotation, the polar factor U V^T of R = U S V^T (spec §5.2, R7). Computed by the
    Newton polar iteration Q <- (Q + Q^-T) / 2, which converges quadratically to that factor for
    det R > 0 (one or two steps for the near-orthogonal matrices of (4.7a)/(4.17c); an order of
    magnitude cheaper than a LAPACK SVD per sample). SVD for det <= 0 or no convergence.
    Tested equal to the SVD projection."""
    Q = np.ascontiguousarray(R).copy()
    if _det3(Q) > 0:
        for _ in range(30):
            Qn = 0.5 * (Q + _inv3(Q).T)
            d = np.abs(Qn - Q).max()
            Q = Qn
            if d < 1e-15:
                return Q
    U, _, Vt = np.linalg.svd(np.ascontiguousarray(R))
    Q = U @ Vt
    if _det3(Q) < 0:
        U[:, 2] = -U[:, 2]
        Q = U @ Vt
    return Q


# Eq. (4.7): open-loop inertial prediction, sample k+1 drives the step k -> k+1
@_njit
def open_loop_step(po, vo, Ro, w, f, r, g, Ts):
    """(p^o, v^o, R^o)(k) and the IMU sample (w~, f~)(k+1) -> (p^o, v^o, R^o)(k+1), Eq. (4.7),
    R^o projected onto SO(3) after the truncated exponential (§5.2)."""
    Wx = skew(w)
    R1 = project_so3(Ro @ (np.eye(3) + Ts * Wx + (0.5 * Ts * Ts) * (Wx @ Wx)))   # (4.7a)
    a = R1 @ f + g                                                              # R^o f~ + g^s
    p1 = po + Ts * vo - Ts * (R1 @ np.cross(r, w)) + (0.5 * Ts * Ts) * a        # (4.7b) row 1; [r x] w
    v1 = vo + Ts * a                                                            # (4.7b) row 2
    return p1, v1, R1


# Eqs. (4.12)-(4.13): the time-varying error model and its exact ZOH discretisation
@_njit
def error_blocks(R, w, f, r):
    """F13 = -[(R [r x] w) x], F23 = [(R f) x] of Eq. (4.12) at the linearisation point."""
    return -skew(R @ np.cross(r, w)), skew(R @ f)


@_njit
def phi_gamma(F13, F23, Ro, r, Ts):
    """Phi(k) = e^{F Ts}, Gamma(k) = int_0^Ts e^{F tau} G dtau (Eq. 4.13) in the closed form of
    spec §4.5 (F^3 = 0, so the series ends). Tested against scipy.linalg.expm."""
    Phi = np.eye(9)
    for i in range(3):
        Phi[i, 3 + i] = Ts
    Phi[0:3, 6:9] = Ts * F13 + (0.5 * Ts * Ts) * F23
    Phi[3:6, 6:9] = Ts * F23
    G11 = -Ro @ skew(r)
    F13R, F23R = F13 @ Ro, F23 @ Ro
    Gam = np.zeros((9, 6))
    Gam[0:3, 0:3] = Ts * G11 - (0.5 * Ts * Ts) * F13R - (Ts ** 3 / 6.0) * F23R
    Gam[0:3, 3:6] = (0.5 * Ts * Ts) * Ro
    Gam[3:6, 0:3] = -(0.5 * Ts * Ts) * F23R
    Gam[3:6, 3:6] = Ts * Ro
    Gam[6:9, 0:3] = -Ts * Ro
    return Phi, Gam


def F_G(R, Ro, w, f, r):
    """Continuous F(t), G(t) of Eq. (4.12) (for tests and the scipy oracle)."""
    F13, F23 = error_blocks(R, w, f, r)
    F = np.zeros((9, 9))
    F[0:3, 3:6] = np.eye(3)
    F[0:3, 6:9] = F13
    F[3:6, 6:9] = F23
    G = np.zeros((9, 6))
    G[0:3, 0:3] = -Ro @ skew(r)
    G[3:6, 3:6] = Ro
    G[6:9, 0:3] = -Ro
    return F, G


# Eq. (4.17): state recovery with orientation update
@_njit
def recover(po, vo, Ro, dx):
    """a-posteriori (p^_TCP, v^_wr, R^) from the open loop and the error estimate, Eq. (4.17);
    R^ = (I - [psi x])^-1 R^o, then projected onto SO(3) (spec R7)."""
    p = po - dx[0:3]
    v = vo - dx[3:6]
    R = np.linalg.solve(np.eye(3) - skew(dx[6:9].copy()), np.ascontiguousarray(Ro))
    return p, v, project_so3(R)


def rotation_error(R_hat, R_true) -> np.ndarray:
    """World-frame rotation vector of R_hat R_true^T (its norm is the angle of §8.6)."""
    from scipy.spatial.transform import Rotation
    return Rotation.from_matrix(np.asarray(R_hat) @ np.swapaxes(np.asarray(R_true), -1, -2)).as_rotvec()


def tcp_velocity(v_wr, R, w, r) -> np.ndarray:
    """v^s_TCP = v^s_wr + R [w x] r (spec §5.6, R8)."""
    return v_wr + R @ np.cross(w, r)


def wrist_position(p_tcp, R, r) -> np.ndarray:
    """p^s_wr = p^s_TCP - R r (§3.3)."""
    return p_tcp - R @ r


def imu_truth_from_pose(R, w_world, a_wr, g) -> tuple:
    """Noise-free IMU from a pose trajectory: w^b = R^T w, f^b = R^T (a_wr - g^s) (§3.3)."""
    Rt = np.swapaxes(R, -1, -2)
    return np.einsum("...ij,...j->...i", Rt, w_world), np.einsum("...ij,...j->...i", Rt, a_wr - g)


def as_settings(s: Optional[EESettings] = None, **kw) -> EESettings:
    s = s if s is not None else EESettings()
    return s.replace(**kw) if kw else s
