"""MD-KKF: multi-rate, delayed-measurement kinematic Kalman filter (seed ch. 4, spec 03 §5).

The filter runs per IMU sample (1 kHz) and takes position samples (vision, PSD) whenever they
arrive, each with the step index j at which it was *captured* (its stamp):

* ``imu(k, w, f)``: Step 1, open loop (4.7); Step 2, error and covariance prediction
  (4.14a, 4.15b) with Phi(k-1) from the open loop ("online") or from the desired trajectory
  ("offline_reference", Remark 4.1).
* ``position(j, z)``: Step 3 at the sample's own instant j, with the a-priori error and the open
  loop stored at j (Eq. 4.16, R4), then the re-propagation j -> k of the seed's four-step
  procedure (§5.5): only the 9-vector dx is re-run, with the stored Phi -- the open-loop
  solution is never re-integrated (that is what a history-replay filter does, baselines.B4).
* Step 4, ``estimate()`` / ``estimate_at(m)``: recovery (4.17) of the real-time output at k
  (measurements captured up to k - D, Remark 4.2) and of the off-line (recomputed) output at
  any m still in the buffer (every measurement captured up to m).

Generalisations beyond the seed's fixed N_v / D (spec §5.10 "general D", the ROS node §9.3):
the delay is whatever the stamps say (up to ``horizon_steps``); a sample whose stamp lies ahead
of the IMU waits; a sample captured *before* another one already fused is fused at its own
instant and the later corrections are re-applied in stamp order (the same 9-vector re-run).
The covariance is either the seed's gain schedule pre-computed on the desired trajectory (a
``Reference`` with a schedule: no covariance work at run time) or computed at run time from the
samples that really arrived ("live"): the correction at j is applied when its sample arrives
and M, Z are re-propagated j -> k with the stored Phi, Gamma W Gamma^T -- so a dropout shows as
a growing covariance and a missing sample never leaves an optimistic one.

Variant B (§5.11): after each correction the error estimate at k is injected into the open
loop and reset to zero; the injected amount is kept per step so that a later re-run through
that step stays consistent (first order, like the variant itself), which lifts the seed's
D <= N_v restriction.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .model import (EESettings, _inv3, _njit, _rotate_back_into, congruence_into, open_loop_step, phi_mv_into,
                    phi_qd_into, project_so3, recover, rotate_back)

__all__ = ["MDKKF", "Reference", "EEEstimate", "FUSED", "STATUSES"]

FUSED = "fused"
# what position() can answer (the node counts each in its diagnostics)
STATUSES = (FUSED, "pending", "stale", "duplicate", "before_start", "nonfinite", "off_schedule", "too_early")


@dataclass
class EEEstimate:
    """A-posteriori TCP state at step k (world frame; body = IMU axes)."""

    k: int
    p_tcp: np.ndarray
    v_wr: np.ndarray
    v_tcp: np.ndarray
    R: np.ndarray
    w_body: np.ndarray        # the gyro sample used (bias-compensated input)
    a_wr: np.ndarray          # R^ f~ + g^s (world, IMU point)
    P: np.ndarray             # 9x9 error covariance [dp, dv, psi] of this output


# --------------------------------------------------------------------------------------------
# compiled kernels (numba): one IMU step, one re-run, the injection; the buffers are rings of
# length H indexed by k mod H, packed so that a call passes few arrays:
#   V3[i] = (p^o, v^o, w~, f~, z)     R3[i] = (R^o, V of z)     V9[i] = (dx^o, dx^, injected)
#   M9[i] = (Phi(i), Gamma W Gamma^T(i), M, Z)                    has[i] = a sample captured at i
# --------------------------------------------------------------------------------------------

@_njit
def _gain(M, V, joseph):
    """L = M C^T (C M C^T + V)^-1 and Z = M - L C M (4.15a, c) for C = [-I 0 0]:
    C M C^T = M_pp, M C^T = -M[:, :3], so L = -(S^-1 M[:3, :])^T with S = M_pp + V (3x3, SPD)."""
    Si = _inv3(M[0:3, 0:3] + V)
    L = np.empty((9, 3))
    for a in range(9):
        for c in range(3):
            L[a, c] = -(Si[c, 0] * M[0, a] + Si[c, 1] * M[1, a] + Si[c, 2] * M[2, a])
    Z = np.empty((9, 9))
    if joseph:
        IKC = np.eye(9)
        IKC[:, 0:3] += L                                             # I - L C
        Zj = IKC @ np.ascontiguousarray(M) @ IKC.T + L @ np.ascontiguousarray(V) @ L.T
        Z[:, :] = Zj
    else:
        for a in range(9):                                           # M - L C M = M + L M[:3, :]
            for b in range(9):
                Z[a, b] = M[a, b] + L[a, 0] * M[0, b] + L[a, 1] * M[1, b] + L[a, 2] * M[2, b]
    for a in range(9):
        for b in range(a):
            Z[a, b] = Z[b, a] = 0.5 * (Z[a, b] + Z[b, a])
    return L, Z


@_njit
def _put(n, i, V3, R3, V9, M9, Lv, LR, LP):
    """Row n of a log (p^o, v^o, dx; R^o; diag Z) from ring slot i, element by element (slice
    assignments cost more than the filter step itself here)."""
    for a in range(3):
        Lv[n, a] = V3[i, 0, a]
        Lv[n, 3 + a] = V3[i, 1, a]
        for b in range(3):
            LR[n, a, b] = R3[i, 0, a, b]
    for a in range(9):
        Lv[n, 6 + a] = V9[i, 1, a]
        LP[n, a] = M9[i, 3, a, a]


@_njit
def _log(m, i, V3, R3, V9, M9, lk0, Lv, LR, LP):
    n = m - lk0
    if 0 <= n < Lv.shape[0]:
        _put(n, i, V3, R3, V9, M9, Lv, LR, LP)


@_njit
def _imu_kernel(k, w, f, V3, R3, V9, M9, has, r, g, Ts, W, use_ref, rPhi, rQd, rk0, pre, rM,
                log_on, lk0, Lv, LR, LP):
    for a in range(3):
        if not (np.isfinite(w[a]) and np.isfinite(f[a])):
            return False                                             # rejected, state untouched
    H = has.shape[0]
    i0, i1 = (k - 1) % H, k % H
    Phi, Qd = M9[i0, 0], M9[i0, 1]
    if use_ref:
        Phi[:, :], Qd[:, :] = rPhi[k - 1 - rk0], rQd[k - 1 - rk0]
    else:                                                            # linearised at the open loop
        phi_qd_into(R3[i0, 0], V3[i0, 2], V3[i0, 3], r, Ts, W, Phi, Qd)
    p1, v1, R1 = open_loop_step(V3[i0, 0], V3[i0, 1], R3[i0, 0], w, f, r, g, Ts)   # Step 1 (4.7)
    V3[i1, 0], V3[i1, 1], V3[i1, 2], V3[i1, 3] = p1, v1, w, f
    R3[i1, 0] = R1
    phi_mv_into(Phi, V9[i0, 1], V9[i1, 0])                          # Step 2 (4.14a)
    V9[i1, 1] = V9[i1, 0]
    V9[i1, 2] = 0.0
    has[i1] = False
    if pre:
        M9[i1, 2], M9[i1, 3] = rM[k - rk0], rM[k - rk0]
    else:
        congruence_into(Phi, M9[i0, 3], Qd, M9[i1, 2])              # (4.15b)
        M9[i1, 3] = M9[i1, 2]
    if log_on:
        _log(k, i1, V3, R3, V9, M9, lk0, Lv, LR, LP)
    return True


@_njit
def _rerun_kernel(j, k, V3, R3, V9, M9, has, pre, rL, rZ, rk0, joseph, log_on, lk0, Lv, LR, LP):
    """Correct at every step from j to k that holds a sample and re-propagate dx (and, live, M
    and Z) with the stored Phi (procedure steps 3-4 of §5.5). Returns the re-propagated steps."""
    H = has.shape[0]
    m = j
    i = m % H
    n = 0
    while True:                                                      # V9[i, 0] / M9[i, 2]: a priori at m
        dx = V9[i, 1]
        if has[i]:
            if pre:
                L, Z = rL[m - rk0], rZ[m - rk0]
            else:
                L, Z = _gain(M9[i, 2], R3[i, 1], joseph)
            for a in range(9):                                       # (4.14b), first branch, with
                dx[a] = V9[i, 0, a]                                  # dy - C dx^o of (4.14c), (4.16)
                for c in range(3):
                    dx[a] += L[a, c] * (V3[i, 4, c] - V3[i, 0, c] + V9[i, 0, c])
            M9[i, 3] = Z
        else:
            dx[:] = V9[i, 0]
            M9[i, 3] = M9[i, 2]
        if log_on:
            _log(m, i, V3, R3, V9, M9, lk0, Lv, LR, LP)
        if m == k:
            break
        i0 = i
        m += 1
        i = m % H
        phi_mv_into(M9[i0, 0], V9[i0, 1], V9[i, 0])                 # (4.14a), procedure step 4
        for a in range(9):
            V9[i, 0, a] -= V9[i, 2, a]
        if not pre:
            congruence_into(M9[i0, 0], M9[i0, 3], M9[i0, 1], M9[i, 2])
        n += 1
    return n


@_njit
def _inject_kernel(k, V3, R3, V9, M9, log_on, lk0, Lv, LR, LP):
    """Variant B (§5.11): move dx(k) into the open loop at k, reset it to zero, remember it."""
    H = V3.shape[0]
    i = k % H
    d = V9[i, 1].copy()
    V3[i, 0] -= d[0:3]
    V3[i, 1] -= d[3:6]
    R3[i, 0] = rotate_back(d[6:9], R3[i, 0])
    V9[i, 2] += d
    V9[i, 0] -= d
    V9[i, 1] = 0.0
    if log_on:
        _log(k, i, V3, R3, V9, M9, lk0, Lv, LR, LP)


# position() answers (index into STATUSES)
_ST_FUSED, _ST_PENDING, _ST_STALE, _ST_DUP, _ST_BEFORE, _ST_NONFINITE, _ST_OFFSCHED = 0, 1, 2, 3, 4, 5, 6


@_njit
def _position_kernel(j, z, V, k, k_start, horizon, variant_b, V3, R3, V9, M9, has, pre, rL, rZ, rk0, joseph,
                     log_on, lk0, Lv, LR, LP):
    """Step 3 for a sample captured at j <= k; returns (status, re-propagated steps)."""
    for a in range(3):
        if not np.isfinite(z[a]):
            return _ST_NONFINITE, 0
        for b in range(3):
            if not np.isfinite(V[a, b]):
                return _ST_NONFINITE, 0
    if j < k_start:
        return _ST_BEFORE, 0
    if k - j > horizon:
        return _ST_STALE, 0                                          # older than the buffer
    H = has.shape[0]
    i = j % H
    if has[i]:
        return _ST_DUP, 0
    if pre and not np.isfinite(rL[j - rk0, 0, 0]):
        return _ST_OFFSCHED, 0
    V3[i, 4] = z
    R3[i, 1] = V
    has[i] = True
    n = _rerun_kernel(j, k, V3, R3, V9, M9, has, pre, rL, rZ, rk0, joseph, log_on, lk0, Lv, LR, LP)
    if variant_b:
        _inject_kernel(k, V3, R3, V9, M9, log_on, lk0, Lv, LR, LP)
    return _ST_FUSED, n


@_njit
def _record_kernel(k0, gyro, accel, ev_k, ev_j, ev_z, V, horizon, variant_b, V3, R3, V9, M9, has, r, g, Ts, W,
                   use_ref, rPhi, rQd, rk0, pre, rL, rM, rZ, joseph, log_on, lk0, Lv, LR, LP, RTv, RTR, RTP, counts):
    """A whole record in one compiled pass: per step k the IMU sample, then the position samples
    delivered at k (ev_k sorted), exactly the calls of the live path; real-time outputs logged
    (RTv: p^o, v^o, dx; RTR: R^o; RTP: diag Z). Returns the re-propagated steps."""
    T = gyro.shape[0]
    H = has.shape[0]
    e = 0
    n = 0
    while e < ev_k.shape[0] and ev_k[e] < k0:
        e += 1
    for k in range(k0, T):
        if k > k0:
            if not _imu_kernel(k, gyro[k], accel[k], V3, R3, V9, M9, has, r, g, Ts, W, use_ref, rPhi, rQd, rk0,
                               pre, rM, log_on, lk0, Lv, LR, LP):
                return -k                                            # the caller raises
        while e < ev_k.shape[0] and ev_k[e] == k:
            st, m = _position_kernel(ev_j[e], ev_z[e], V, k, k0, horizon, variant_b, V3, R3, V9, M9, has, pre,
                                     rL, rZ, rk0, joseph, log_on, lk0, Lv, LR, LP)
            counts[st] += 1
            n += m
            e += 1
        _put(k, k % H, V3, R3, V9, M9, RTv, RTR, RTP)
    return n


@_njit
def _reference_arrays(R, w, f, r, Ts, W):
    T = R.shape[0]
    Phi = np.empty((T, 9, 9))
    Qd = np.empty((T, 9, 9))
    for k in range(T):
        phi_qd_into(R[k], w[k], f[k], r, Ts, W, Phi[k], Qd[k])
    return Phi, Qd


@_njit
def _schedule_kernel(Phi, Qd, M0, V, Nv, phase, k0, joseph):
    T = Phi.shape[0]
    L = np.full((T, 9, 3), np.nan)
    Ms = np.empty((T, 9, 9))
    Zs = np.empty((T, 9, 9))
    M = M0.copy()
    for i in range(T):
        Ms[i] = M
        if (k0 + i - phase) % Nv == 0:
            Li, Z = _gain(M, V, joseph)
            L[i] = Li
        else:
            Z = M
        Zs[i] = Z
        M = np.empty((9, 9))
        congruence_into(Phi[i], Z, Qd[i], M)
    return L, Ms, Zs


class Reference:
    """Linearisation trajectory of gain_mode "offline_reference" (Remark 4.1, spec §5.7).

    R (T,3,3), w (T,3) body angular velocity and f (T,3) specific force of the *desired* motion
    at the IMU point for steps k0 .. k0+T-1. Phi(k), Gamma(k) W Gamma(k)^T are evaluated once for
    every k with R^o -> R_d. ``schedule(Nv, phase)`` additionally runs the covariance recursion
    (4.15) off-line for corrections at k = phase (mod Nv) and stores L(k), M(k), Z(k): the
    seed's pre-computed gains (§5.10 "precompute"); the filter then does no covariance work."""

    def __init__(self, R, w, f, s: EESettings, k0: int = 0):
        R, w, f = (np.ascontiguousarray(a, dtype=float) for a in (R, w, f))
        T = R.shape[0]
        if R.shape != (T, 3, 3) or w.shape != (T, 3) or f.shape != (T, 3):
            raise ValueError("Reference: R (T,3,3), w (T,3), f (T,3) expected")
        if not (np.isfinite(R).all() and np.isfinite(w).all() and np.isfinite(f).all()):
            raise ValueError("Reference: non-finite desired trajectory")
        self.k0, self.T, self.s = int(k0), T, s
        self.R, self.w, self.f = R, w, f
        self.Phi, self.Qd = _reference_arrays(R, w, f, s.lever_arm, s.Ts, s.W)
        self.L = self.M = self.Z = None
        self.Nv = self.phase = None

    def covers(self, k: int) -> bool:
        return self.k0 <= k < self.k0 + self.T

    def schedule(self, Nv: int, phase: int = 0, V=None) -> "Reference":
        """Off-line covariance recursion (4.15) for corrections at k = phase mod Nv."""
        Nv, phase = int(Nv), int(phase)
        if Nv < 1:
            raise ValueError("schedule: Nv must be >= 1")
        V = self.s.position_cov if V is None else np.asarray(V, float)
        self.L, self.M, self.Z = _schedule_kernel(self.Phi, self.Qd, np.diag(self.s.P0_diag), V, Nv, phase,
                                                  self.k0, self.s.joseph)
        self.Nv, self.phase = Nv, phase % Nv
        return self


_E3 = np.zeros((1, 9, 9))
_EL = np.zeros((1, 9, 3))


class MDKKF:
    """The MD-KKF of spec 03 §5 (Variant A or B, online or reference linearisation).

    >>> f = MDKKF(EESettings(lever_arm=r, gravity=g))
    >>> f.start(k0, R0, p0)              # at rest: R0 from encoder FK, p0 from the first sample
    >>> f.imu(k, w, f_b)                 # every IMU sample, k = previous + 1
    >>> f.position(j, z)                 # a position sample captured at step j <= k (any delay)
    >>> est = f.estimate()               # real-time output at k
    """

    def __init__(self, s: Optional[EESettings] = None, reference: Optional[Reference] = None):
        self.s = s if s is not None else EESettings()
        if self.s.gain_mode == "offline_reference" and reference is None:
            raise ValueError("gain_mode 'offline_reference' needs a Reference (the desired trajectory)")
        self.ref = reference if self.s.gain_mode == "offline_reference" else None
        self.precomputed = self.ref is not None and self.ref.L is not None
        H = self.H = self.s.horizon_steps + 1
        self._V3, self._R3 = np.zeros((H, 5, 3)), np.zeros((H, 2, 3, 3))
        self._V9, self._M9 = np.zeros((H, 3, 9)), np.zeros((H, 4, 9, 9))
        self._has = np.zeros(H, dtype=np.bool_)
        self._W = np.ascontiguousarray(self.s.W)
        self._r, self._g = self.s.lever_arm.copy(), self.s.gravity.copy()
        self._Vdef = np.ascontiguousarray(self.s.position_cov)
        ref = self.ref
        self._refargs = ((True, ref.Phi, ref.Qd, ref.k0) if ref is not None else (False, _E3, _E3, 0))
        self._pre = ((True, ref.L, ref.M, ref.Z) if self.precomputed else (False, _EL, _E3, _E3))
        self._pending: dict = {}
        self.k = None
        self.k_start = None
        self.last_fused = None          # newest stamp fused so far
        self.counts = {k: 0 for k in STATUSES}
        self.reruns = 0                 # steps of 9-vector re-propagation done (CPU accounting)
        self._log = (False, 0, np.zeros((0, 15)), np.zeros((0, 3, 3)), np.zeros((0, 9)))

    # -- set-up ------------------------------------------------------------------------------
    def start(self, k0: int, R0, p0, v0=None, w0=None, f0=None) -> None:
        """Initialise at step k0 (spec §5.8): R^o = R0, p^o = p0, v^o = v0 (0 at rest),
        dx = 0, M(k0) = diag(P0_diag). (w0, f0): the IMU sample at k0 (for Phi(k0); default at rest
        = zero rate and the specific force that balances gravity)."""
        R0 = np.asarray(R0, float)
        if R0.shape != (3, 3) or not np.allclose(R0 @ R0.T, np.eye(3), atol=1e-6):
            raise ValueError("start: R0 must be a rotation matrix")
        p0 = np.asarray(p0, float).reshape(3)
        if not np.isfinite(p0).all():
            raise ValueError("start: p0 must be finite")
        i = int(k0) % self.H
        self.k = self.k_start = int(k0)
        self._V3[i, 0] = p0
        self._V3[i, 1] = 0.0 if v0 is None else np.asarray(v0, float)
        self._R3[i, 0] = project_so3(np.ascontiguousarray(R0))
        self._V3[i, 2] = 0.0 if w0 is None else np.asarray(w0, float)
        self._V3[i, 3] = -R0.T @ self.s.gravity if f0 is None else np.asarray(f0, float)
        self._V9[i] = 0.0
        M0 = np.diag(self.s.P0_diag) if not self.precomputed else self._ref_cov(k0, "M")
        self._M9[i, 2] = self._M9[i, 3] = M0
        self._has[:] = False
        self._pending.clear()
        self.last_fused = None
        if self.ref is not None and not self.ref.covers(k0):
            raise ValueError(f"start: step {k0} outside the reference trajectory")
        lg = self._log
        if lg[0]:
            self._log = (True, self.k_start) + lg[2:]
            _log(self.k, i, self._V3, self._R3, self._V9, self._M9, *self._log[1:])

    def enable_log(self, n_steps: int) -> None:
        """Keep the final (off-line) value of every step k_start .. k_start + n_steps - 1 (batch
        use; call before start)."""
        self._log = (True, 0, np.full((n_steps, 15), np.nan), np.full((n_steps, 3, 3), np.nan),
                     np.full((n_steps, 9), np.nan))

    @property
    def log(self):
        """Off-line log {"po", "vo", "dx" (n,...), "Ro", "Pdiag"} (None unless enable_log)."""
        on, _, Lv, LR, LP = self._log
        if not on:
            return None
        return {"po": Lv[:, 0:3], "vo": Lv[:, 3:6], "dx": Lv[:, 6:15], "Ro": LR, "Pdiag": LP}

    # -- Steps 1-2 ---------------------------------------------------------------------------
    def imu(self, k: int, w, f) -> list:
        """IMU sample (w~, f~) taken at step k = previous + 1 drives k-1 -> k (Eq. 4.7). Returns the
        stamps of the samples waiting for this step (captured ahead of the IMU) fused now."""
        if self.k is None:
            raise RuntimeError("MDKKF.imu before start()")
        if k != self.k + 1:
            raise ValueError(f"MDKKF.imu: step {k} after {self.k} (one sample per step; the caller "
                             "fills gaps)")
        w = np.asarray(w, dtype=float)
        f = np.asarray(f, dtype=float)
        if w.shape != (3,) or f.shape != (3,):
            raise ValueError(f"MDKKF.imu: w and f must be 3-vectors (step {k})")
        if self.ref is not None and not self.ref.covers(k):
            raise ValueError(f"MDKKF.imu: step {k} outside the reference trajectory")
        s = self.s
        use_ref, rPhi, rQd, rk0 = self._refargs
        pre, _, rM, _ = self._pre
        if not _imu_kernel(k, w, f, self._V3, self._R3, self._V9, self._M9, self._has, self._r, self._g, s.Ts,
                           self._W, use_ref, rPhi, rQd, rk0, pre, rM, *self._log):
            raise ValueError(f"MDKKF.imu: non-finite IMU sample at step {k}; sample rejected, state unchanged")
        self.k = k
        fused = []
        if self._pending:
            for j in sorted(j for j in self._pending if j <= k):
                z, V = self._pending.pop(j)
                if self.position(j, z, V) == FUSED:
                    fused.append(j)
        return fused

    # -- Step 3 + the delay procedure (4.16), Remark 4.2 -------------------------------------
    def position(self, j: int, z, V=None) -> str:
        """Fuse a position sample captured at step j (TCP position, world). Returns a status of
        STATUSES; anything but "fused"/"pending" leaves the filter untouched."""
        if self.k is None:
            self.counts["too_early"] += 1
            return "too_early"
        z = np.asarray(z, dtype=float).reshape(3)
        V = self._Vdef if V is None else np.ascontiguousarray(V, dtype=float).reshape(3, 3)
        j = int(j)
        k = self.k
        if j > k:                                     # captured after the newest IMU sample
            if not (np.isfinite(z).all() and np.isfinite(V).all()):
                st = "nonfinite"
            elif j - k > self.s.horizon_steps:
                st = "stale"                          # implausibly far ahead: refuse
            elif j in self._pending:
                st = "duplicate"
            else:
                self._pending[j] = (z, V)
                st = "pending"
            self.counts[st] += 1
            return st
        pre, rL, _, rZ = self._pre
        rk0 = self.ref.k0 if self.ref is not None else 0
        code, n = _position_kernel(j, z, V, k, self.k_start, self.s.horizon_steps, self.s.variant == "B",
                                   self._V3, self._R3, self._V9, self._M9, self._has, pre, rL, rZ, rk0,
                                   self.s.joseph, *self._log)
        st = STATUSES[code]
        self.counts[st] += 1
        if code == _ST_FUSED:
            self.reruns += n
            self.last_fused = j if self.last_fused is None else max(self.last_fused, j)
        return st

    def run_record(self, gyro, accel, stamps, arrivals, z, V=None):
        """Started filter over a whole record in one compiled pass (steps k_start .. T-1 of
        gyro/accel; position samples delivered at `arrivals`, captured at `stamps`): the same
        kernels, in the same order, as imu() / position() sample by sample. Returns the real-time
        log (p^o, v^o, dx) (T, 15), R^o (T, 3, 3), diag Z (T, 9)."""
        if self.k is None or self.k != self.k_start:
            raise RuntimeError("run_record needs a freshly started filter")
        gyro, accel, ev_k, ev_j, ev_z, V, RTv, RTR, RTP, counts = record_arrays(gyro, accel, stamps, arrivals, z,
                                                                                self._Vdef if V is None else V)
        T = gyro.shape[0]
        if self.ref is not None and not self.ref.covers(T - 1):
            raise ValueError("run_record: the record runs past the reference trajectory")
        use_ref, rPhi, rQd, rk0 = self._refargs
        pre, rL, rM, rZ = self._pre
        n = _record_kernel(self.k_start, gyro, accel, ev_k, ev_j, ev_z, V, self.s.horizon_steps, self.s.variant == "B",
                           self._V3, self._R3, self._V9, self._M9, self._has, self._r, self._g, self.s.Ts, self._W,
                           use_ref, rPhi, rQd, rk0, pre, rL, rM, rZ, self.s.joseph, *self._log, RTv, RTR, RTP, counts)
        if n < 0:
            raise ValueError(f"MDKKF.run_record: non-finite IMU sample at step {-n}")
        self.k = T - 1
        self.reruns += n
        for name, c in zip(STATUSES, counts):
            self.counts[name] += int(c)
        return RTv, RTR, RTP

    def _ref_cov(self, k: int, which: str) -> np.ndarray:
        a = self.ref.M if which == "M" else self.ref.Z
        i = k - self.ref.k0
        if not 0 <= i < self.ref.T:
            raise ValueError(f"MDKKF: step {k} outside the reference trajectory")
        return a[i]

    # -- Step 4 (4.17) -----------------------------------------------------------------------
    def estimate_at(self, m: Optional[int] = None) -> EEEstimate:
        """Recovered state at step m (default: now = the real-time output). For m < k it is the
        off-line (recomputed) value with every sample captured up to m that has arrived."""
        m = self.k if m is None else int(m)
        if self.k is None or m > self.k or self.k - m >= self.H or m < self.k_start:
            raise ValueError(f"estimate_at({m}): not in the buffer")
        i = m % self.H
        p, v, R = recover(self._V3[i, 0], self._V3[i, 1], self._R3[i, 0], self._V9[i, 1])
        w, f, r = self._V3[i, 2].copy(), self._V3[i, 3], self.s.lever_arm
        return EEEstimate(m, p, v, v + R @ np.cross(w, r), R, w, R @ f + self.s.gravity, self._M9[i, 3].copy())

    estimate = estimate_at

    def open_loop(self, m: Optional[int] = None):
        """(p^o, v^o, R^o) at step m (B3 when variant A: the IMU integrated without correction)."""
        i = (self.k if m is None else m) % self.H
        return self._V3[i, 0].copy(), self._V3[i, 1].copy(), self._R3[i, 0].copy()

    def covariance(self) -> np.ndarray:
        return self._M9[self.k % self.H, 3].copy()

    def state_now(self):
        """(p^o, v^o, R^o, dx, diag Z) at the current step (copies): what Step 4 recovers from."""
        i = self.k % self.H
        return (self._V3[i, 0].copy(), self._V3[i, 1].copy(), self._R3[i, 0].copy(), self._V9[i, 1].copy(),
                np.diagonal(self._M9[i, 3]).copy())


def record_arrays(gyro, accel, stamps, arrivals, z, V):
    """The compiled record passes' inputs (events sorted by arrival, stable) and output logs."""
    gyro = np.ascontiguousarray(gyro, dtype=float)
    accel = np.ascontiguousarray(accel, dtype=float)
    T = gyro.shape[0]
    order = np.argsort(np.asarray(arrivals), kind="stable")
    ev_k = np.ascontiguousarray(np.asarray(arrivals, dtype=np.int64)[order])
    ev_j = np.ascontiguousarray(np.asarray(stamps, dtype=np.int64)[order])
    if (ev_j > ev_k).any():
        raise ValueError("run_record: a sample delivered before its stamp")
    ev_z = np.ascontiguousarray(np.asarray(z, dtype=float)[order])
    V = np.ascontiguousarray(V, dtype=float)
    logs = np.full((T, 15), np.nan), np.full((T, 3, 3), np.nan), np.full((T, 9), np.nan)
    return (gyro, accel, ev_k, ev_j, ev_z, V) + logs + (np.zeros(len(STATUSES), dtype=np.int64),)


def recover_series(po, vo, Ro, dx):
    """(4.17) over a log: (p, v_wr, R) arrays; R NaN where psi or R^o is not finite."""
    return _recover_series(np.ascontiguousarray(po, dtype=float), np.ascontiguousarray(vo, dtype=float),
                           np.ascontiguousarray(Ro, dtype=float), np.ascontiguousarray(dx, dtype=float))


@_njit
def _recover_series(po, vo, Ro, dx):
    n = dx.shape[0]
    p, v, R = np.empty((n, 3)), np.empty((n, 3)), np.full((n, 3, 3), np.nan)
    A = np.empty((3, 3))
    for k in range(n):
        for a in range(3):
            p[k, a] = po[k, a] - dx[k, a]
            v[k, a] = vo[k, a] - dx[k, 3 + a]
        if not (np.isfinite(dx[k, 6:9]).all() and np.isfinite(Ro[k]).all()):
            continue
        _rotate_back_into(dx[k, 6:9], Ro[k], A, R[k])
    return p, v, R
