"""One run of end-effector data (ROS-free) and the harness that runs every estimator over it.

An ``EERecord`` is what a robot (or a bag) provides: the IMU per base step k = 0..T-1, the
position samples with the step they were captured at (their stamp) and the step they were
delivered at, the initial orientation (encoder FK at rest, spec §5.8) and, in simulation, the
truth. ``run_mdkkf`` / ``run_history_replay`` feed the live filters sample by sample in arrival
order (the very calls a node makes) and log real-time and off-line outputs; ``metrics``
computes spec §8.6.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from .baselines import HistoryReplayFilter, differentiated_velocity, held_position, open_loop_series
from .mdkkf import MDKKF, Reference, recover_series
from .model import EESettings, rotation_error

__all__ = ["EERecord", "Truth", "run_mdkkf", "run_history_replay", "run_baselines", "metrics", "Series"]


@dataclass
class Truth:
    p_tcp: np.ndarray          # (T, 3) world
    v_tcp: np.ndarray          # (T, 3)
    v_wr: np.ndarray           # (T, 3) IMU point
    R: np.ndarray              # (T, 3, 3) body (IMU axes) -> world


@dataclass
class EERecord:
    Ts: float
    gyro: np.ndarray           # (T, 3) w~ (rad/s, IMU axes)
    accel: np.ndarray          # (T, 3) f~ specific force (m/s^2, IMU axes)
    pos_stamp: np.ndarray      # (M,) step the sample was captured at
    pos_arrival: np.ndarray    # (M,) step it was delivered at (>= stamp)
    pos: np.ndarray            # (M, 3) TCP position samples (world; a PSD's fictitious axis filled)
    R0: np.ndarray             # (3, 3) orientation at k = 0 (robot at rest)
    truth: Optional[Truth] = None
    axes: tuple = (0, 1, 2)    # measured axes (metrics rule of §8.6: X, Z for the PSD)
    info: dict = field(default_factory=dict)

    @property
    def T(self) -> int:
        return self.gyro.shape[0]

    def check(self) -> None:
        T = self.T
        if self.gyro.shape != (T, 3) or self.accel.shape != (T, 3):
            raise ValueError("EERecord: gyro and accel must be (T, 3)")
        if not (np.isfinite(self.gyro).all() and np.isfinite(self.accel).all()):
            raise ValueError("EERecord: non-finite IMU samples")
        st, ar = np.asarray(self.pos_stamp), np.asarray(self.pos_arrival)
        if st.shape != ar.shape or self.pos.shape != st.shape + (3,):
            raise ValueError("EERecord: pos_stamp, pos_arrival (M,) and pos (M, 3) disagree")
        if (ar < st).any():
            raise ValueError("EERecord: a position sample is delivered before its stamp")
        if len(st) == 0:
            raise ValueError("EERecord: no position samples")


@dataclass
class Series:
    """Estimator output over a record (rows k = 0..T-1; NaN before the filter starts)."""

    p_tcp: np.ndarray
    v_tcp: np.ndarray
    R: Optional[np.ndarray] = None
    v_wr: Optional[np.ndarray] = None
    P_diag: Optional[np.ndarray] = None
    cpu_s: float = float("nan")
    counts: dict = field(default_factory=dict)


def _start(rec: EERecord):
    order = np.argsort(rec.pos_stamp, kind="stable")
    i0 = order[0]
    return int(rec.pos_stamp[i0]), rec.pos[i0]


def _events(rec: EERecord):
    """position samples per arrival step, in arrival order (stable)."""
    order = np.argsort(rec.pos_arrival, kind="stable")
    ev: dict = {}
    for i in order:
        ev.setdefault(int(rec.pos_arrival[i]), []).append(i)
    return ev


def _live(f, rec, k0, V, snapshot):
    """Feed a started live filter sample by sample in arrival order; log snapshot() per step."""
    T, G, A = rec.T, rec.gyro, rec.accel
    ev = _events(rec)
    RTv, RTR, RTP = np.full((T, 15), np.nan), np.full((T, 3, 3), np.nan), np.full((T, 9), np.nan)
    for k in range(k0, T):
        if k > k0:
            f.imu(k, G[k], A[k])
        for i in ev.get(k, ()):
            f.position(rec.pos_stamp[i], rec.pos[i], V)
        p, v, R, dx, Pd = snapshot()
        RTv[k, 0:3], RTv[k, 3:6], RTv[k, 6:15], RTR[k], RTP[k] = p, v, dx, R, Pd
    return RTv, RTR, RTP


def _tcp_v(v_wr, R, w, r):
    return v_wr + np.einsum("kij,kj->ki", R, np.cross(w, r))


def run_mdkkf(rec: EERecord, s: EESettings, reference: Optional[Reference] = None, V=None,
              live: bool = False) -> dict:
    """Real-time ("rt") and off-line ("off") MD-KKF series plus the open loop ("open_loop", = B3
    when the variant is A). Initialisation §5.8: start at the first sample's stamp k0 with
    p^o = z(k0), R^o = rec.R0, v^o = 0 (the records start at rest); z(k0) is also the first
    correction. live=False runs the compiled whole-record pass (MDKKF.run_record), live=True the
    per-sample calls a node makes (imu / position / state_now); both give the same numbers."""
    rec.check()
    T, (k0, z0) = rec.T, _start(rec)
    f = MDKKF(s, reference)
    f.enable_log(T - k0)
    G, A = rec.gyro, rec.accel
    t = time.process_time()          # CPU of this process (wall time inflates under load)
    f.start(k0, rec.R0, z0, w0=G[k0], f0=A[k0])
    if live:
        RTv, RTR, RTP = _live(f, rec, k0, V, lambda: f.state_now())
    else:
        RTv, RTR, RTP = f.run_record(G, A, rec.pos_stamp, rec.pos_arrival, rec.pos, V)
    cpu = time.process_time() - t
    r = s.lever_arm
    po, vo, dx, Ro = RTv[k0:, 0:3], RTv[k0:, 3:6], RTv[k0:, 6:15], RTR[k0:]
    p, v, R = recover_series(po, vo, Ro, dx)
    out = {}
    out["rt"] = _series(T, k0, p, v, R, RTP[k0:], G, r, cpu, dict(f.counts))
    lg = f.log
    p, v, R = recover_series(lg["po"], lg["vo"], lg["Ro"], lg["dx"])
    out["off"] = _series(T, k0, p, v, R, lg["Pdiag"], G, r, cpu, dict(f.counts))
    out["open_loop"] = _series(T, k0, po, vo, Ro, None, G, r, cpu, {})
    out["reruns"] = f.reruns
    return out


def _series(T, k0, p, v, R, Pd, G, r, cpu, counts) -> Series:
    P, V, RR = np.full((T, 3), np.nan), np.full((T, 3), np.nan), np.full((T, 3, 3), np.nan)
    P[k0:], V[k0:], RR[k0:] = p, v, R
    vt = np.full((T, 3), np.nan)
    vt[k0:] = _tcp_v(v, R, G[k0:], r)
    PD = None
    if Pd is not None:
        PD = np.full((T, 9), np.nan)
        PD[k0:] = Pd
    return Series(P, vt, RR, V, PD, cpu, counts)


def run_history_replay(rec: EERecord, s: EESettings, V=None, live: bool = False) -> Series:
    """B4 over the record, the same calls and initialisation as run_mdkkf."""
    rec.check()
    T = rec.T
    k0, z0 = _start(rec)
    f = HistoryReplayFilter(s)
    G, A = rec.gyro, rec.accel
    t = time.process_time()          # CPU of this process (wall time inflates under load)
    f.start(k0, rec.R0, z0, w0=G[k0], f0=A[k0])
    if live:
        RTv, RTR, RTP = _live(f, rec, k0, V, lambda: (f.p, f.v, f.R, np.zeros(9), np.diagonal(f.P)))
    else:
        RTv, RTR, RTP = f.run_record(G, A, rec.pos_stamp, rec.pos_arrival, rec.pos, V)
    cpu = time.process_time() - t
    vt = np.full((T, 3), np.nan)
    vt[k0:] = _tcp_v(RTv[k0:, 3:6], RTR[k0:], G[k0:], s.lever_arm)
    return Series(RTv[:, 0:3].copy(), vt, RTR, RTv[:, 3:6].copy(), RTP, cpu,
                  dict(f.counts) | {"replayed_steps": f.replayed_steps})


def run_baselines(rec: EERecord, s: EESettings) -> dict:
    """B1 held position, B2 differentiated velocity, B3 open loop (same start as the filter)."""
    T = rec.T
    k0, z0 = _start(rec)
    b1 = held_position(T, rec.pos_stamp, rec.pos_arrival, rec.pos)
    b2 = differentiated_velocity(T, rec.pos_stamp, rec.pos_arrival, rec.pos, rec.Ts)
    P, V, R = (np.full((T, 3), np.nan), np.full((T, 3), np.nan), np.full((T, 3, 3), np.nan))
    P[k0:], V[k0:], R[k0:] = open_loop_series(rec.gyro[k0:], rec.accel[k0:], rec.R0, z0, s)
    vt = np.full((T, 3), np.nan)
    vt[k0:] = _tcp_v(V[k0:], R[k0:], rec.gyro[k0:], s.lever_arm)
    return {"B1": Series(b1, np.full((T, 3), np.nan)), "B2": Series(np.full((T, 3), np.nan), b2),
            "B3": Series(P, vt, R, V)}


def _rms(x) -> float:
    return float(np.sqrt(np.mean(x ** 2))) if len(x) else float("nan")


def metrics(rec: EERecord, est: Series, t_skip: float = 0.1, axes: Optional[Sequence[int]] = None) -> dict:
    """Spec §8.6 over t >= t_skip: RMS and max of |p^ - p|, |v^_TCP - v_TCP| on the measured axes,
    and of the rotation angle of R^ R^T (mrad), with its tilt (world x, y) and yaw (world z)
    components."""
    tr = rec.truth
    ax = list(rec.axes if axes is None else axes)
    T = rec.T
    ev = np.arange(T) * rec.Ts >= t_skip
    out = {}
    for key, e, t in (("pos", est.p_tcp, tr.p_tcp), ("vel", est.v_tcp, tr.v_tcp)):
        if e is None or not np.isfinite(e[ev][:, ax]).all():
            out[f"{key}_rms"] = out[f"{key}_max"] = float("nan")
            continue
        n = np.linalg.norm((e - t)[ev][:, ax], axis=1)
        out[f"{key}_rms"], out[f"{key}_max"] = _rms(n), float(n.max())
    if est.R is not None and np.isfinite(est.R[ev]).all():
        rv = rotation_error(est.R[ev], tr.R[ev])
        ang = np.linalg.norm(rv, axis=1)
        out["rot_rms"], out["rot_max"] = _rms(ang), float(ang.max())
        out["tilt_rms"] = _rms(np.linalg.norm(rv[:, :2], axis=1))
        out["yaw_rms"] = _rms(rv[:, 2])
        out["rot_end"] = float(ang[-1])
    else:
        for k in ("rot_rms", "rot_max", "tilt_rms", "yaw_rms", "rot_end"):
            out[k] = float("nan")
    return out
