"""Baselines of spec 03 §8.5, run in the same harness as the MD-KKF.

B1  held sensor position: the latest *available* position sample, zero-order held at 1 kHz
    (for delayed vision: staircase + delay).
B2  sensor-differentiated velocity: (z(j) - z(j - N_v)) / (N_v T_s) at the sensor's own period,
    held (the seed's "Vision" / "PSD" velocity curves).
B3  open-loop IMU integration: Eq. (4.7) without any correction (= the MD-KKF's Variant-A open
    loop, see ``open_loop_series``).
B4  a robot_localization-style history-replay filter (``HistoryReplayFilter``): the same error
    model, noises and initialisation, but a closed-loop (injected) error-state EKF that keeps a
    history of full states and covariances; a measurement older than the newest processed step
    makes it revert to the state saved just before the measurement's stamp and re-run every
    IMU step and measurement since (robot_localization ``RosFilter::integrateMeasurements``
    with ``smooth_lagged_data``: ``revertTo`` + re-processing the measurement history,
    ``clearExpiredHistory`` beyond ``history_length``).
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .mdkkf import STATUSES, EEEstimate, _gain, record_arrays
from .model import EESettings, _njit, congruence_into, open_loop_step, phi_qd_into, project_so3, rotate_back

__all__ = ["held_position", "differentiated_velocity", "open_loop_series", "HistoryReplayFilter"]


def held_position(T: int, stamps, arrivals, z) -> np.ndarray:
    """B1: (T, 3) latest delivered sample at each step (NaN before the first arrival)."""
    out = np.full((T, 3), np.nan)
    order = np.argsort(arrivals, kind="stable")
    last, i = None, 0
    arr, zz = np.asarray(arrivals)[order], np.asarray(z)[order]
    for k in range(T):
        while i < len(arr) and arr[i] <= k:
            last = zz[i]
            i += 1
        if last is not None:
            out[k] = last
    return out


def differentiated_velocity(T: int, stamps, arrivals, z, Ts: float) -> np.ndarray:
    """B2: backward difference of successive samples over their stamp spacing, held from the
    arrival of the newer sample (NaN before the second arrival)."""
    order = np.argsort(arrivals, kind="stable")
    st, arr, zz = np.asarray(stamps)[order], np.asarray(arrivals)[order], np.asarray(z)[order]
    out = np.full((T, 3), np.nan)
    i, last = 1, None
    for k in range(T):
        while i < len(arr) and arr[i] <= k:
            dt = (st[i] - st[i - 1]) * Ts
            if dt > 0:
                last = (zz[i] - zz[i - 1]) / dt
            i += 1
        if last is not None:
            out[k] = last
    return out


def open_loop_series(gyro, accel, R0, p0, s: EESettings, v0=None):
    """B3: (p^o, v^o_wr, R^o) for k = 0..T-1 by Eq. (4.7) alone from (R0, p0, v0) at k = 0."""
    v0 = np.zeros(3) if v0 is None else np.asarray(v0, float)
    return _open_loop_pass(np.ascontiguousarray(gyro, dtype=float), np.ascontiguousarray(accel, dtype=float),
                           np.ascontiguousarray(R0, dtype=float), np.asarray(p0, float), v0, s.lever_arm, s.gravity,
                           s.Ts)


@_njit
def _open_loop_pass(gyro, accel, R0, p0, v0, r, g, Ts):
    T = gyro.shape[0]
    P, V, R = np.empty((T, 3)), np.empty((T, 3)), np.empty((T, 3, 3))
    p, v, Rk = p0.copy(), v0.copy(), project_so3(R0)
    P[0], V[0], R[0] = p, v, Rk
    for k in range(1, T):
        p, v, Rk = open_loop_step(p, v, Rk, gyro[k], accel[k], r, g, Ts)
        P[k], V[k], R[k] = p, v, Rk
    return P, V, R


@_njit
def _b4_step(m, S3, SR, SP, SX, zhas, r, g, Ts, W, joseph):
    """Predict slot m from slot m-1 with the IMU sample stored at m (Phi, Gamma linearised at
    m-1, as the MD-KKF "online"), then correct with the sample captured at m, if any, and inject
    (closed loop: the state is the navigation solution itself)."""
    H = zhas.shape[0]
    i0, i1 = (m - 1) % H, m % H
    R0 = SR[i0, 0]
    Phi, Qd = SX[0], SX[1]                     # scratch, as the MD-KKF's ring slots
    phi_qd_into(R0, S3[i0, 2], S3[i0, 3], r, Ts, W, Phi, Qd)
    congruence_into(Phi, SP[i0], Qd, SP[i1])
    p, v, R = open_loop_step(S3[i0, 0], S3[i0, 1], R0, S3[i1, 2], S3[i1, 3], r, g, Ts)
    S3[i1, 0], S3[i1, 1] = p, v
    SR[i1, 0] = R
    if zhas[i1]:
        _b4_correct(i1, S3, SR, SP, joseph)


@_njit
def _b4_correct(i, S3, SR, SP, joseph):
    L, Z = _gain(SP[i], SR[i, 1], joseph)
    dx = L @ (S3[i, 4] - S3[i, 0])             # prior error estimate 0: innovation z - p
    S3[i, 0] -= dx[0:3]
    S3[i, 1] -= dx[3:6]
    SR[i, 0] = rotate_back(dx[6:9], SR[i, 0])
    SP[i] = Z


@_njit
def _b4_replay(j, k, S3, SR, SP, SX, zhas, r, g, Ts, W, joseph):
    for m in range(j, k + 1):
        _b4_step(m, S3, SR, SP, SX, zhas, r, g, Ts, W, joseph)


@_njit
def _b4_position(j, z, V, k, k_start, horizon, S3, SR, SP, SX, zhas, r, g, Ts, W, joseph):
    """A sample captured at j <= k: store it, revert to j - 1 and re-run j..k.
    Returns (status code as in mdkkf.STATUSES, replayed steps)."""
    for a in range(3):
        if not np.isfinite(z[a]):
            return 5, 0
    if j < k_start or k - j > horizon:
        return 2, 0
    H = zhas.shape[0]
    i = j % H
    if zhas[i]:
        return 3, 0
    S3[i, 4] = z
    SR[i, 1] = V
    zhas[i] = True
    j0 = j
    if j == k_start or j == k:                      # not in the past / nothing to revert to
        _b4_correct(i, S3, SR, SP, joseph)
        j0 = j + 1
    if j0 <= k:
        _b4_replay(j0, k, S3, SR, SP, SX, zhas, r, g, Ts, W, joseph)
    return 0, k - j0 + 1


@_njit
def _b4_record_kernel(k0, gyro, accel, ev_k, ev_j, ev_z, V, horizon, S3, SR, SP, SX, zhas, r, g, Ts, W, joseph,
                      RTv, RTR, RTP, counts):
    """B4 over a whole record in one compiled pass (the calls of imu() / position())."""
    T = gyro.shape[0]
    H = zhas.shape[0]
    e = 0
    n = 0
    while e < ev_k.shape[0] and ev_k[e] < k0:
        e += 1
    for k in range(k0, T):
        if k > k0:
            for a in range(3):
                if not (np.isfinite(gyro[k, a]) and np.isfinite(accel[k, a])):
                    return -k
            i = k % H
            S3[i, 2], S3[i, 3] = gyro[k], accel[k]
            zhas[i] = False
            _b4_step(k, S3, SR, SP, SX, zhas, r, g, Ts, W, joseph)
        while e < ev_k.shape[0] and ev_k[e] == k:
            st, m = _b4_position(ev_j[e], ev_z[e], V, k, k0, horizon, S3, SR, SP, SX, zhas, r, g, Ts, W, joseph)
            counts[st] += 1
            n += m
            e += 1
        i = k % H
        for a in range(3):                          # element by element, as the MD-KKF's log
            RTv[k, a], RTv[k, 3 + a] = S3[i, 0, a], S3[i, 1, a]
            for c in range(3):
                RTR[k, a, c] = SR[i, 0, a, c]
        for a in range(9):
            RTP[k, a] = SP[i, a, a]
    return n


class HistoryReplayFilter:
    """B4: closed-loop error-state EKF with robot_localization's lagged-data smoothing.

    State: TCP position p, wrist velocity v, rotation R (the navigation solution itself, corrected
    by injection at every measurement) and the 9x9 error covariance P, predicted per IMU sample
    with Phi, Gamma of Eq. (4.13) linearised at the current state (the MD-KKF's "online" model).
    History per step (a ring of horizon + 2 steps): (p, v, R, P) after the step's measurements,
    the IMU sample, the measurement captured then. A measurement stamped j <= k: revert to the
    state saved at j - 1 (``revertTo``) and re-run steps j..k -- IMU prediction and the stored
    measurement of each step -- as robot_localization's ``integrateMeasurements`` re-processes
    its measurement queue with ``smooth_lagged_data``. Older than the history: counted and dropped
    (robot_localization reverts to its oldest state and warns "history interval is too small")."""

    def __init__(self, s: Optional[EESettings] = None):
        self.s = s if s is not None else EESettings()
        H = self.H = self.s.horizon_steps + 2
        self._S3 = np.zeros((H, 5, 3))          # p, v, w, f, z
        self._SR = np.zeros((H, 2, 3, 3))       # R, V of z
        self._SP = np.zeros((H, 9, 9))
        self._SX = np.zeros((2, 9, 9))          # scratch: Phi, Gamma W Gamma^T of the step
        self._zhas = np.zeros(H, dtype=np.bool_)
        self._W = np.ascontiguousarray(self.s.W)
        self._r, self._g = self.s.lever_arm.copy(), self.s.gravity.copy()
        self._pending: dict = {}
        self.k = self.k_start = None
        self.counts = {k: 0 for k in STATUSES}
        self.replayed_steps = 0

    def start(self, k0, R0, p0, v0=None, w0=None, f0=None) -> None:
        self.k = self.k_start = int(k0)
        i = self.k % self.H
        R0 = np.ascontiguousarray(R0, dtype=float)
        self._S3[i, 0] = np.asarray(p0, float)
        self._S3[i, 1] = 0.0 if v0 is None else np.asarray(v0, float)
        self._S3[i, 2] = 0.0 if w0 is None else np.asarray(w0, float)
        self._S3[i, 3] = -R0.T @ self.s.gravity if f0 is None else np.asarray(f0, float)
        self._SR[i, 0] = project_so3(R0)
        self._SP[i] = np.diag(self.s.P0_diag)
        self._zhas[:] = False
        self._pending.clear()

    def imu(self, k: int, w, f) -> None:
        if self.k is None:
            raise RuntimeError("HistoryReplayFilter.imu before start()")
        if k != self.k + 1:
            raise ValueError(f"HistoryReplayFilter.imu: step {k} after {self.k}")
        w, f = np.asarray(w, dtype=float), np.asarray(f, dtype=float)
        if not (np.isfinite(w).all() and np.isfinite(f).all()):
            raise ValueError(f"HistoryReplayFilter.imu: non-finite IMU sample at step {k}")
        i = k % self.H
        self._S3[i, 2], self._S3[i, 3] = w, f
        self._zhas[i] = False
        if k in self._pending:                      # a measurement that arrived ahead of the IMU
            z, V = self._pending.pop(k)
            self._S3[i, 4], self._SR[i, 1], self._zhas[i] = z, V, True
        s = self.s
        _b4_step(k, self._S3, self._SR, self._SP, self._SX, self._zhas, self._r, self._g, s.Ts, self._W, s.joseph)
        self.k = k

    def position(self, j: int, z, V=None) -> str:
        if self.k is None:
            self.counts["too_early"] += 1
            return "too_early"
        z = np.asarray(z, dtype=float).reshape(3)
        V = self.s.position_cov if V is None else np.asarray(V, dtype=float)
        if not (np.isfinite(z).all() and np.isfinite(V).all()):
            self.counts["nonfinite"] += 1
            return "nonfinite"
        j, k = int(j), self.k
        if j > k:
            st = ("duplicate" if j in self._pending else "stale" if j - k > self.s.horizon_steps else "pending")
            if st == "pending":
                self._pending[j] = (z, V)
            self.counts[st] += 1
            return st
        s = self.s
        code, n = _b4_position(j, z, V, k, self.k_start, s.horizon_steps, self._S3, self._SR, self._SP, self._SX,
                               self._zhas,
                               self._r, self._g, s.Ts, self._W, s.joseph)
        st = STATUSES[code]
        self.counts[st] += 1
        self.replayed_steps += n
        return st

    def run_record(self, gyro, accel, stamps, arrivals, z, V=None):
        """Started filter over a whole record in one compiled pass (as MDKKF.run_record).
        Returns (p, v, 0) (T, 15), R (T, 3, 3), diag P (T, 9)."""
        if self.k is None or self.k != self.k_start:
            raise RuntimeError("run_record needs a freshly started filter")
        gyro, accel, ev_k, ev_j, ev_z, V, RTv, RTR, RTP, counts = record_arrays(
            gyro, accel, stamps, arrivals, z, self.s.position_cov if V is None else V)
        T = gyro.shape[0]
        s = self.s
        n = _b4_record_kernel(self.k_start, gyro, accel, ev_k, ev_j, ev_z, V, s.horizon_steps, self._S3, self._SR,
                              self._SP, self._SX, self._zhas, self._r, self._g, s.Ts, self._W, s.joseph, RTv, RTR, RTP,
                              counts)
        if n < 0:
            raise ValueError(f"HistoryReplayFilter.run_record: non-finite IMU sample at step {-n}")
        self.k = T - 1
        self.replayed_steps += n
        for name, c in zip(STATUSES, counts):
            self.counts[name] = self.counts.get(name, 0) + int(c)
        return RTv, RTR, RTP

    @property
    def p(self):
        return self._S3[self.k % self.H, 0].copy()

    @property
    def v(self):
        return self._S3[self.k % self.H, 1].copy()

    @property
    def R(self):
        return self._SR[self.k % self.H, 0].copy()

    @property
    def P(self):
        return self._SP[self.k % self.H].copy()

    def estimate(self) -> EEEstimate:
        i = self.k % self.H
        p, v, R = self._S3[i, 0].copy(), self._S3[i, 1].copy(), self._SR[i, 0].copy()
        w, f, r = self._S3[i, 2].copy(), self._S3[i, 3], self.s.lever_arm
        return EEEstimate(self.k, p, v, v + R @ np.cross(w, r), R, w, R @ f + self.s.gravity, self._SP[i].copy())
