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

__all__ = ["EESettings", "skew", "project_so3", "open_loop_step", "error_blocks", "phi_gamma", "phi_qd_into",
           "phi_mv_into", "congruence_into", "rotate_back", "recover", "tcp_velocity", "rotation_error", "C_POS",
           "GAIN_MODES", "VARIANTS"]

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
def _polar_newton(Q) -> bool:
    """In place: Q <- (Q + Q^-T) / 2 until the step is below 1e-15 (True), or False after 30
    steps. Q^-T = cofactors / det, written out (no allocation; the arithmetic of _inv3)."""
    for _ in range(30):
        c00 = Q[1, 1] * Q[2, 2] - Q[1, 2] * Q[2, 1]
        c01 = Q[1, 2] * Q[2, 0] - Q[1, 0] * Q[2, 2]
        c02 = Q[1, 0] * Q[2, 1] - Q[1, 1] * Q[2, 0]
        c10 = Q[0, 2] * Q[2, 1] - Q[0, 1] * Q[2, 2]
        c11 = Q[0, 0] * Q[2, 2] - Q[0, 2] * Q[2, 0]
        c12 = Q[0, 1] * Q[2, 0] - Q[0, 0] * Q[2, 1]
        c20 = Q[0, 1] * Q[1, 2] - Q[0, 2] * Q[1, 1]
        c21 = Q[0, 2] * Q[1, 0] - Q[0, 0] * Q[1, 2]
        c22 = Q[0, 0] * Q[1, 1] - Q[0, 1] * Q[1, 0]
        det = Q[0, 0] * c00 + Q[0, 1] * c01 + Q[0, 2] * c02
        if not (np.isfinite(det) and det != 0.0):        # overflow / singular: the caller's SVD
            return False
        d = 0.0
        for i, ci in enumerate(((c00, c01, c02), (c10, c11, c12), (c20, c21, c22))):
            for j in range(3):
                qn = 0.5 * (Q[i, j] + ci[j] / det)
                dd = abs(qn - Q[i, j])
                d = max(d, dd) if dd == dd else np.inf  # a NaN step never counts as converged
                Q[i, j] = qn
        if d < 1e-15:
            return True
    return False


@_njit
def _svd_polar(A) -> np.ndarray:
    """The polar factor U V^T of A by LAPACK's SVD, reflected to det +1 (the branch Newton leaves)."""
    U, _, Vt = np.linalg.svd(np.ascontiguousarray(A))
    Q = U @ Vt
    if _det3(Q) < 0:
        U[:, 2] = -U[:, 2]
        Q = U @ Vt
    return Q


@_njit
def _project_into(Q, scratch) -> None:
    """Q <- project_so3(Q) in place; scratch (3x3) keeps the input for the SVD branch."""
    scratch[:, :] = Q
    if not (_det3(Q) > 0 and _polar_newton(Q)):
        Q[:, :] = _svd_polar(scratch)


@_njit
def project_so3(R) -> np.ndarray:
    """Nearest rotation, the polar factor U V^T of R = U S V^T (spec §5.2, R7). Computed by the
    Newton polar iteration Q <- (Q + Q^-T) / 2, which converges quadratically to that factor for
    det R > 0 (one or two steps for the near-orthogonal matrices of (4.7a)/(4.17c); an order of
    magnitude cheaper than a LAPACK SVD per sample). SVD for det <= 0 or no convergence.
    Tested equal to the SVD projection."""
    Q = np.ascontiguousarray(R).copy()
    if _det3(Q) > 0 and _polar_newton(Q):
        return Q
    return _svd_polar(R)


@_njit
def _rotate_back_into(psi, Ro, A, out) -> None:
    """out = project_so3((I - [psi x])^-1 R^o); A a 3x3 scratch."""
    A[:, :] = 0.0
    A[0, 0] = A[1, 1] = A[2, 2] = 1.0
    A[0, 1], A[0, 2], A[1, 2] = psi[2], -psi[1], psi[0]
    A[1, 0], A[2, 0], A[2, 1] = -psi[2], psi[1], -psi[0]
    Ai = _inv3(A)
    for i in range(3):
        for j in range(3):
            out[i, j] = Ai[i, 0] * Ro[0, j] + Ai[i, 1] * Ro[1, j] + Ai[i, 2] * Ro[2, j]
    _project_into(out, A)


@_njit
def rotate_back(psi, Ro) -> np.ndarray:
    """project_so3((I - [psi x])^-1 R^o): the orientation update of (4.17c) and of an injection."""
    out = np.empty((3, 3))
    _rotate_back_into(psi, Ro, np.empty((3, 3)), out)
    return out


# Eq. (4.7): open-loop inertial prediction, sample k+1 drives the step k -> k+1
@_njit
def open_loop_step(po, vo, Ro, w, f, r, g, Ts):
    """(p^o, v^o, R^o)(k) and the IMU sample (w~, f~)(k+1) -> (p^o, v^o, R^o)(k+1), Eq. (4.7),
    R^o projected onto SO(3) after the truncated exponential (§5.2). Written out in scalars: a
    1 kHz filter runs it once per sample, and B4 once per sample of every replay."""
    h, h2 = Ts, 0.5 * Ts * Ts
    # E = I + Ts [w x] + Ts^2/2 [w x]^2, with [w x]^2 = w w^T - |w|^2 I
    ww = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    E = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            E[i, j] = h2 * w[i] * w[j]
        E[i, i] += 1.0 - h2 * ww
    E[0, 1] -= h * w[2]
    E[0, 2] += h * w[1]
    E[1, 2] -= h * w[0]
    E[1, 0] += h * w[2]
    E[2, 0] -= h * w[1]
    E[2, 1] += h * w[0]
    R1 = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R1[i, j] = Ro[i, 0] * E[0, j] + Ro[i, 1] * E[1, j] + Ro[i, 2] * E[2, j]
    _project_into(R1, E)                                                       # (4.7a)
    rw0 = r[1] * w[2] - r[2] * w[1]                                            # [r x] w
    rw1 = r[2] * w[0] - r[0] * w[2]
    rw2 = r[0] * w[1] - r[1] * w[0]
    p1, v1 = np.empty(3), np.empty(3)
    for i in range(3):
        a = R1[i, 0] * f[0] + R1[i, 1] * f[1] + R1[i, 2] * f[2] + g[i]          # R^o f~ + g^s
        p1[i] = po[i] + h * vo[i] - h * (R1[i, 0] * rw0 + R1[i, 1] * rw1 + R1[i, 2] * rw2) + h2 * a   # (4.7b)
        v1[i] = vo[i] + h * a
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


@_njit
def phi_qd_into(R, w, f, r, Ts, W, Phi, Qd) -> None:
    """Phi(k) and Gamma(k) W Gamma(k)^T of phi_gamma(error_blocks(R, w, f, r), R, r, Ts), written
    into the 9x9 arrays Phi and Qd without temporaries (the filters' per-sample linearisation;
    tested equal to phi_gamma). W = blkdiag(Sigma_w, Sigma_f), its off-diagonal blocks ignored."""
    h, h2, h3 = Ts, 0.5 * Ts * Ts, Ts ** 3 / 6.0
    rw0, rw1, rw2 = r[1] * w[2] - r[2] * w[1], r[2] * w[0] - r[0] * w[2], r[0] * w[1] - r[1] * w[0]
    c = (R[0, 0] * rw0 + R[0, 1] * rw1 + R[0, 2] * rw2, R[1, 0] * rw0 + R[1, 1] * rw1 + R[1, 2] * rw2,
         R[2, 0] * rw0 + R[2, 1] * rw1 + R[2, 2] * rw2)                            # c = R [r x] w
    a = (R[0, 0] * f[0] + R[0, 1] * f[1] + R[0, 2] * f[2], R[1, 0] * f[0] + R[1, 1] * f[1] + R[1, 2] * f[2],
         R[2, 0] * f[0] + R[2, 1] * f[1] + R[2, 2] * f[2])                          # a = R f
    FF = np.empty((2, 3, 3))
    F13, F23 = FF[0], FF[1]                           # -[c x], [a x]
    F13[0, 0] = F13[1, 1] = F13[2, 2] = 0.0
    F23[0, 0] = F23[1, 1] = F23[2, 2] = 0.0
    F13[0, 1], F13[0, 2], F13[1, 2] = c[2], -c[1], c[0]
    F13[1, 0], F13[2, 0], F13[2, 1] = -c[2], c[1], -c[0]
    F23[0, 1], F23[0, 2], F23[1, 2] = -a[2], a[1], -a[0]
    F23[1, 0], F23[2, 0], F23[2, 1] = a[2], -a[1], a[0]
    Phi[:, :] = 0.0
    for i in range(9):
        Phi[i, i] = 1.0
    for i in range(3):
        Phi[i, 3 + i] = h
        for j in range(3):
            Phi[i, 6 + j] = h * F13[i, j] + h2 * F23[i, j]
            Phi[3 + i, 6 + j] = h * F23[i, j]
    # Gamma = [[G00, G01], [G10, G11], [G20, 0]] (phi_gamma), columns (n_w, n_f)
    GG = np.zeros((2, 9, 6))
    G, GW = GG[0], GG[1]
    for i in range(3):
        for j in range(3):
            rs = R[i, (j + 1) % 3] * r[(j + 2) % 3] - R[i, (j + 2) % 3] * r[(j + 1) % 3]   # (R [r x])_ij
            f13r = F13[i, 0] * R[0, j] + F13[i, 1] * R[1, j] + F13[i, 2] * R[2, j]
            f23r = F23[i, 0] * R[0, j] + F23[i, 1] * R[1, j] + F23[i, 2] * R[2, j]
            G[i, j] = -h * rs - h2 * f13r - h3 * f23r
            G[i, 3 + j] = h2 * R[i, j]
            G[3 + i, j] = -h2 * f23r
            G[3 + i, 3 + j] = h * R[i, j]
            G[6 + i, j] = -h * R[i, j]
    for i in range(9):                                # GW = Gamma W, W block-diagonal
        for j in range(3):
            GW[i, j] = G[i, 0] * W[0, j] + G[i, 1] * W[1, j] + G[i, 2] * W[2, j]
            GW[i, 3 + j] = G[i, 3] * W[3, 3 + j] + G[i, 4] * W[4, 3 + j] + G[i, 5] * W[5, 3 + j]
    for i in range(9):
        for j in range(i + 1):
            s = 0.0
            for m in range(6):
                s += GW[i, m] * G[j, m]
            Qd[i, j] = s
            Qd[j, i] = s


@_njit
def phi_mv_into(Phi, x, out) -> None:
    """out = Phi x for a Phi of phi_gamma's pattern: identity, Ts I at (p, v), blocks at
    (p, psi) and (v, psi); the other entries are read as the identity's."""
    for i in range(3):
        out[i] = x[i] + Phi[i, 3 + i] * x[3 + i] + Phi[i, 6] * x[6] + Phi[i, 7] * x[7] + Phi[i, 8] * x[8]
        out[3 + i] = x[3 + i] + Phi[3 + i, 6] * x[6] + Phi[3 + i, 7] * x[7] + Phi[3 + i, 8] * x[8]
        out[6 + i] = x[6 + i]


@_njit
def congruence_into(Phi, Z, Qd, out) -> None:
    """out = Phi Z Phi^T + Qd (4.15b) for a Phi of phi_gamma's pattern (see phi_mv_into) and a
    symmetric Z: the two block-sparse products cost about a fifth of the dense ones and need no
    temporaries beyond one 9x9. Exactly symmetric. Tested against the dense product."""
    Y = np.empty((9, 9))                              # Y = Phi Z (rows)
    for j in range(9):
        for i in range(3):
            Y[i, j] = (Z[i, j] + Phi[i, 3 + i] * Z[3 + i, j] + Phi[i, 6] * Z[6, j] + Phi[i, 7] * Z[7, j]
                       + Phi[i, 8] * Z[8, j])
            Y[3 + i, j] = Z[3 + i, j] + Phi[3 + i, 6] * Z[6, j] + Phi[3 + i, 7] * Z[7, j] + Phi[3 + i, 8] * Z[8, j]
            Y[6 + i, j] = Z[6 + i, j]
    for i in range(9):                                # out = Y Phi^T + Qd, lower triangle mirrored
        for j in range(3):
            if j <= i:
                out[i, j] = (Y[i, j] + Phi[j, 3 + j] * Y[i, 3 + j] + Phi[j, 6] * Y[i, 6] + Phi[j, 7] * Y[i, 7]
                             + Phi[j, 8] * Y[i, 8]) + Qd[i, j]
            if 3 + j <= i:
                out[i, 3 + j] = (Y[i, 3 + j] + Phi[3 + j, 6] * Y[i, 6] + Phi[3 + j, 7] * Y[i, 7]
                                 + Phi[3 + j, 8] * Y[i, 8]) + Qd[i, 3 + j]
            if 6 + j <= i:
                out[i, 6 + j] = Y[i, 6 + j] + Qd[i, 6 + j]
        for j in range(i):
            out[j, i] = out[i, j]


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
    return po - dx[0:3], vo - dx[3:6], rotate_back(dx[6:9], Ro)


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
