"""ArmEstimator: spec 04's settings (§11.5) and sensor variants (§10) as parameters of one estimator.

    mode           offline     30 Hz zero-phase filtering, stage B, EM + RTS smoother (KKF-Offline)
                   online      100 Hz causal filtering, KF with the §8.4 adaptation (KKF-Online)
                   online_fix  as online with fixed, pre-tuned Q, R (KKF-OnlineFix)
    sensor_config  motor (V0: q_m / N), accel (V1, the seed's method), gyro (V2, Eqs. 5.26-5.27),
                   position (V3, Eq. 5.28, no filter), imu (V4: gyro-refined velocity + V1)

Batch use: estimate(record, settings) over a whole record. Live use: ArmEstimator.step() per
sample (online / online_fix), the same arithmetic as the batch path (tested).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Optional, Sequence

import numpy as np

from .. import batch as _batch
from . import em as _em
from .model import ArmKinematics, StageANominal
from .online import blocks, stacked_filter
from .stages import (DLS_LAMBDA_MAX, DLS_SIGMA0, STAGE_A_FRICTION, LowPass, RoughEstimator, StageB, ik_position,
                     lowpass, rough_estimate, stage_b)

__all__ = ["ArmSettings", "ArmRecord", "ArmEstimate", "estimate", "ArmEstimator", "motor_baseline",
           "MODES", "SENSORS", "spec_initial_covariances", "fit_covariances"]

MODES = ("offline", "online", "online_fix")
SENSORS = ("motor", "accel", "gyro", "position", "imu")      # V0 .. V4


@dataclass
class ArmSettings:
    """Configuration keys of spec 04 §15 (defaults there)."""

    mode: str = "online_fix"
    sensor_config: str = "accel"
    dt: float = 1e-3
    lpf_offline_hz: float = 30.0
    lpf_online_hz: float = 100.0
    lpf_order: int = 2
    stage_a_lpf_hz: float = 50.0              # tau_J low-pass of stage A [Impl] (stages.rough_estimate)
    qdd_m_source: str = "encoder"             # motor acceleration in (5.3): 'encoder' | 'desired' (record.ddq_m)
    stage_a_friction: str = "coulomb"         # (5.3) friction term: coulomb (seed) | lugre (stages.lugre_friction)
    N_Q: float = 500.0
    N_R: float = 500.0
    em_rel_tol: float = 1e-6
    em_max_iter: int = 200
    em_floor: float = 1e-16
    em_memo: bool = True                      # copy the E-step's covariance steps once they cycle (arm.em; same bits)
    dls_sigma0: float = DLS_SIGMA0
    dls_lambda_max: float = DLS_LAMBDA_MAX
    accel_bias_calibration: bool = False
    static_window_s: float = 1.5
    covariances: Optional[Sequence] = None     # pre-tuned per-joint JointCov (Q_fix, R_fix); x1 from the data

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.sensor_config not in SENSORS:
            raise ValueError(f"sensor_config must be one of {SENSORS}, got {self.sensor_config!r}")
        if not self.dt > 0:
            raise ValueError("dt must be > 0")
        if self.qdd_m_source not in ("encoder", "desired"):
            raise ValueError(f"qdd_m_source must be 'encoder' or 'desired', got {self.qdd_m_source!r}")
        if self.lpf_order < 1:
            raise ValueError("lpf_order must be >= 1")
        if self.stage_a_friction not in STAGE_A_FRICTION:
            raise ValueError(f"stage_a_friction must be one of {STAGE_A_FRICTION}, got {self.stage_a_friction!r}")

    @property
    def order(self) -> int:
        """Per-joint state dimension: 2 (q, qd) with the accelerometer, 1 for the gyro variant."""
        return 1 if self.sensor_config == "gyro" else 2

    @property
    def period_max(self) -> int:
        """The E-step memo's longest covariance cycle (arm.em.PERIOD_MAX), 0 with em_memo off."""
        return _em.PERIOD_MAX if self.em_memo else 0

    @property
    def lpf_hz(self) -> float:
        return self.lpf_offline_hz if self.mode == "offline" else self.lpf_online_hz

    def replace(self, **kw) -> "ArmSettings":
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d.update(kw)
        return ArmSettings(**d)


@dataclass
class ArmRecord:
    """One record on the sample grid (rows = samples). Motor quantities motor side (rad, N m):
    q_m, dq_m the encoders, tau_m the applied torque, ddq_m the motor acceleration used in (5.3)
    (the desired one, spec §3.2; optional: qdd_m_source='encoder' differentiates dq_m). tau_m[k] is
    the torque applied over [t_{k-1}, t_k] (JointState.effort of sample k). f_a specific force and
    omega_g angular rate of the tool IMU in its axes; p_e the measured TCP position (V3)."""

    q_m: np.ndarray
    dq_m: np.ndarray
    tau_m: np.ndarray
    ddq_m: Optional[np.ndarray] = None
    f_a: Optional[np.ndarray] = None
    omega_g: Optional[np.ndarray] = None
    p_e: Optional[np.ndarray] = None

    def __post_init__(self):
        for k in ("q_m", "dq_m", "tau_m", "ddq_m"):
            if getattr(self, k) is not None:
                setattr(self, k, np.asarray(getattr(self, k), float))
        if self.q_m.ndim != 2:
            raise ValueError(f"q_m must be (samples, joints), got shape {self.q_m.shape}")
        T, n = self.q_m.shape
        for k in ("dq_m", "tau_m", "ddq_m"):
            if getattr(self, k) is not None and getattr(self, k).shape != (T, n):
                raise ValueError(f"{k} has shape {getattr(self, k).shape}, expected {(T, n)}")
        for k in ("f_a", "omega_g", "p_e"):
            v = getattr(self, k)
            if v is not None:
                v = np.asarray(v, float)
                if v.shape != (T, 3):
                    raise ValueError(f"{k} has shape {v.shape}, expected {(T, 3)}")
                setattr(self, k, v)

    @property
    def T(self) -> int:
        return self.q_m.shape[0]


@dataclass
class ArmEstimate:
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    var_q: np.ndarray
    var_dq: np.ndarray
    covs: list = field(default_factory=list)       # per-joint JointCov used (EM result offline)
    info: dict = field(default_factory=dict)


def spec_initial_covariances(n: int, dt: float, order: int = 2, x1=None):
    """Spec 04 §8.6 [Impl] initial values: P1 = diag(1e-4 rad, 1e-3 rad/s)^2,
    Q = sigma_u^2 B B^T + 1e-14 I (sigma_u = 1 rad/s^2), R = (1e-4 rad)^2."""
    _, B, _ = _em.kinematic_model(dt, order)
    out = []
    for i in range(n):
        P1 = np.diag([1e-8, 1e-6][:order])
        Q = B @ B.T + 1e-14 * np.eye(order)
        x = np.zeros(order) if x1 is None else np.asarray(x1[i], float)
        out.append(_em.JointCov(x, P1, Q, 1e-8))
    return out


def motor_baseline(q_m, dq_m, N, dt, ddq_m=None):
    """V0: N^-1 q_m, N^-1 qd_m, N^-1 qdd_m (qdd_m by central differences unless given)."""
    q_m, dq_m = np.asarray(q_m, float), np.asarray(dq_m, float)
    dd = np.gradient(dq_m, dt, axis=0) if ddq_m is None else np.asarray(ddq_m, float)
    return ArmEstimate(q_m / N, dq_m / N, dd / N, np.full(q_m.shape, np.nan), np.full(q_m.shape, np.nan))


def _accel_bias(kin, q_o, f_a, k_static):
    """Spec §6.5 [Impl]: mean of f_a - R_a^T (-g_s) over the static start."""
    d = []
    for k in range(k_static):
        _, _, R = kin.sensor(q_o[k], np.zeros_like(q_o[k]))
        d.append(f_a[k] - R.T @ (-kin.g))
    return np.mean(d, axis=0)


def _initial(covs, q_o, v, order):
    out = []
    for i, c in enumerate(covs):
        c = c.copy()
        c.x1 = np.array([q_o[0, i], v[0, i]][:order])
        out.append(c)
    return out


def _ddq_m(rec, s):
    if s.qdd_m_source == "encoder":
        return None
    if rec.ddq_m is None:
        raise ValueError("qdd_m_source 'desired' needs the record's ddq_m (the desired motor acceleration)")
    return rec.ddq_m


def _finite(rec: ArmRecord, sc: str):
    """The batch path needs every sample it uses finite: refuse with the first bad samples named."""
    need = ["q_m", "dq_m", "tau_m"] + (["f_a"] if sc in ("accel", "imu") else []) + \
        (["omega_g"] if sc in ("gyro", "imu") else [])
    for k in need:
        v = getattr(rec, k)
        if v is None:
            continue                      # a missing stream is reported by the caller
        bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
        if bad.size:
            raise ValueError(f"record field {k} is not finite at {bad.size} samples (first: {bad[:5].tolist()}); "
                             "the batch estimator needs finite inputs on every sample")


def _front(rec: ArmRecord, s: ArmSettings, nom: StageANominal, kin: ArmKinematics):
    """Stages A and B with the setting's filtering: (q_o, stage-C input U, velocity used, qdd, info)."""
    dt, sc = s.dt, s.sensor_config
    _finite(rec, sc)
    zp = s.mode == "offline"
    q_o, dq_o = rough_estimate(rec.q_m, rec.dq_m, rec.tau_m, nom, dt, _ddq_m(rec, s), s.stage_a_lpf_hz, zp,
                               s.lpf_order, s.stage_a_friction)                        # stage A
    dq_f = lowpass(dq_o, s.lpf_hz, dt, zp, s.lpf_order)                               # §6.3
    info = {"q_o": q_o, "dq_o": dq_o}
    use_acc = sc in ("accel", "imu")
    use_gyr = sc in ("gyro", "imu")
    if use_acc and rec.f_a is None:
        raise ValueError(f"sensor_config {sc!r} needs the accelerometer f_a")
    if use_gyr and rec.omega_g is None:
        raise ValueError(f"sensor_config {sc!r} needs the gyroscope omega_g")
    f_f = lowpass(rec.f_a, s.lpf_hz, dt, zp, s.lpf_order) if use_acc else None
    w_f = lowpass(rec.omega_g, s.lpf_hz, dt, zp, s.lpf_order) if use_gyr else None
    bias = None
    if use_acc and s.accel_bias_calibration:
        bias = _accel_bias(kin, q_o, f_f, max(1, int(round(s.static_window_s / dt))))
        info["accel_bias"] = bias
    qdd, vel = stage_b(kin, q_o, dq_f, f_f, w_f, dt, use_acc, use_gyr, s.dls_sigma0, s.dls_lambda_max, bias)
    U = qdd if s.order == 2 else vel                                                  # stage C input
    return q_o, U, vel, qdd, info


def _em_all(q_o, U, covs, s: ArmSettings):
    A, B, C = _em.kinematic_model(s.dt, s.order)
    res = [_em.em(A, B, C, q_o[:, i], U[:, i], covs[i], s.em_max_iter, s.em_rel_tol, s.em_floor,
                  period_max=s.period_max)
           for i in range(q_o.shape[1])]
    return res, [{"ll": r.ll, "iterations": r.iterations, "converged": r.converged} for r in res]


def fit_covariances(rec: ArmRecord, s: ArmSettings, nom: StageANominal, kin: ArmKinematics) -> list:
    """Pre-tuning for KKF-OnlineFix (spec §8.6 [Impl]): EM (§8.3) over a previous record of the task,
    on the signals of the setting `s` (its filtering, causal for online modes), so that Q matches the
    input noise the setting will see. Returns the per-joint JointCov."""
    q_o, U, vel, _, _ = _front(rec, s, nom, kin)
    covs = s.covariances if s.covariances is not None else spec_initial_covariances(q_o.shape[1], s.dt, s.order)
    res, _ = _em_all(q_o, U, _initial(covs, q_o, vel, s.order), s)
    return [r.cov for r in res]


def estimate(rec: ArmRecord, s: ArmSettings, nom: StageANominal, kin: ArmKinematics) -> ArmEstimate:
    """The whole record through stages A-C (+ smoother and EM offline)."""
    n, dt = rec.q_m.shape[1], s.dt
    sc = s.sensor_config
    if sc == "motor":
        return motor_baseline(rec.q_m, rec.dq_m, nom.N, dt)
    if sc == "position":                                                              # V3: no filter
        if rec.p_e is None:
            raise ValueError("sensor_config 'position' needs the measured TCP position p_e")
        q_o, _ = rough_estimate(rec.q_m, rec.dq_m, rec.tau_m, nom, dt, _ddq_m(rec, s), s.stage_a_lpf_hz,
                                s.mode == "offline", s.lpf_order, s.stage_a_friction)
        q = np.array([ik_position(kin, rec.p_e[k], q_o[k], kin.ft) for k in range(rec.T)])
        nan = np.full_like(q, np.nan)
        return ArmEstimate(q, nan, nan, nan.copy(), nan.copy(), [], {"q_o": q_o})
    q_o, U, vel, qdd, info = _front(rec, s, nom, kin)
    order = s.order
    A, B, C = _em.kinematic_model(dt, order)
    covs = s.covariances if s.covariances is not None else spec_initial_covariances(n, dt, order)
    covs = _initial(covs, q_o, vel, order)
    X = np.empty((rec.T, n, order))
    V = np.empty((rec.T, n, order))
    if s.mode == "offline":
        res, info["em"] = _em_all(q_o, U, covs, s)
        for i, r in enumerate(res):
            X[:, i], V[:, i] = r.passes["Xs"], np.einsum("kjj->kj", r.passes["Ps"])
        covs = [r.cov for r in res]
    elif s.mode == "online_fix":
        for i in range(n):
            p = _em.smooth(A, B, C, q_o[:, i], U[:, i], covs[i], lag=False, period_max=s.period_max)
            X[:, i], V[:, i] = p["X"], np.einsum("kjj->kj", p["Z"])
    else:                                                                             # online (5.24)-(5.25)
        kf = stacked_filter(dt, covs, order, adapt=True, N_Q=s.N_Q, N_R=s.N_R)
        Qtr, Rtr = np.empty((rec.T, n, order, order)), np.empty((rec.T, n))
        for k in range(rec.T):
            x = kf.step(q_o[k], U[k])
            X[k] = x.reshape(n, order)
            V[k] = np.diag(kf.Z).reshape(n, order)
            Qtr[k], Rtr[k] = blocks(kf.Q, order), np.diag(kf.R)
        info["Q_trace"], info["R_trace"] = Qtr, Rtr
        covs = [_em.JointCov(c.x1, c.P1, Qtr[-1, i], float(Rtr[-1, i])) for i, c in enumerate(covs)]
    q = X[:, :, 0]
    if order == 2:
        dq, ddq, vdq = X[:, :, 1], qdd, V[:, :, 1]
    else:
        dq, ddq, vdq = vel, np.full_like(q, np.nan), np.full_like(q, np.nan)
    return ArmEstimate(q.copy(), dq.copy(), ddq, V[:, :, 0].copy(), vdq.copy(), covs, info)


class ArmEstimator:
    """Live (per-sample) estimator, modes online / online_fix, sensor configs accel, gyro, imu."""

    def __init__(self, s: ArmSettings, nom: StageANominal, kin: ArmKinematics, engine: str = "auto"):
        """engine: 'compiled' (arm.live's numba kernels), 'python' (the numpy reference classes
        below), 'auto' = compiled where numba is installed."""
        if s.mode == "offline":
            raise ValueError("the live estimator runs 'online' or 'online_fix' (offline needs the whole record)")
        if s.sensor_config not in ("accel", "gyro", "imu"):
            raise ValueError("the live estimator runs sensor_config accel, gyro or imu")
        if engine not in ("auto", "compiled", "python"):
            raise ValueError(f"engine must be 'auto', 'compiled' or 'python', got {engine!r}")
        if engine == "compiled" and not _batch.HAVE_NUMBA:
            raise ValueError("engine 'compiled' needs numba (not installed)")
        if engine == "compiled" and s.stage_a_friction != "coulomb":
            raise ValueError("engine 'compiled' runs (5.3)'s Coulomb stage A only; stage_a_friction "
                             f"{s.stage_a_friction!r} runs on engine 'python' (or 'auto')")
        self.engine = ("python" if engine == "python" or not _batch.HAVE_NUMBA or s.stage_a_friction != "coulomb"
                       else "compiled")
        self.s, self.nom, self.kin = s, nom, kin
        self.n = len(nom.N)
        self.use_acc = s.sensor_config in ("accel", "imu")
        self.use_gyr = s.sensor_config in ("gyro", "imu")
        self.reset()

    def _covs(self):
        s = self.s
        return s.covariances if s.covariances is not None else spec_initial_covariances(self.n, s.dt, s.order)

    def reset(self):
        s = self.s
        self.k = 0
        self.kf = None
        if self.engine == "compiled":
            from .live import LiveKernels
            self._live = LiveKernels(s, self.nom, self.kin, self._covs())
            return
        self.rough = RoughEstimator(self.nom, s.dt, s.stage_a_lpf_hz, s.lpf_order, s.stage_a_friction)
        self.lp_v, self.lp_a, self.lp_g = (LowPass(s.lpf_online_hz, s.dt, s.lpf_order) for _ in range(3))
        self.sb = StageB(self.kin, s.dt, self.use_acc, self.use_gyr, s.dls_sigma0, s.dls_lambda_max)

    def covariances(self) -> Optional[tuple]:
        """(Q (n, m, m), R (n,)) the joint filters use next (adapted in mode online); None before
        the first sample."""
        if self.k == 0:
            return None
        if self.engine == "compiled":
            return self._live.cov[:, 3].copy(), self._live.Rv.copy()
        return blocks(self.kf.Q, self.s.order), np.diag(self.kf.R).copy()

    def step(self, q_m, dq_m, tau_m, ddq_m=None, f_a=None, omega_g=None):
        """One sample; returns (q, dq, ddq) load side (ddq NaN for the gyro variant)."""
        if self.engine == "compiled":
            if (self.use_acc and f_a is None) or (self.use_gyr and omega_g is None) or \
                    (ddq_m is None and self.s.qdd_m_source == "desired"):
                raise ValueError(f"sensor_config {self.s.sensor_config!r} / qdd_m_source {self.s.qdd_m_source!r}: "
                                 "a needed input is missing")
            out = self._live.step(q_m, dq_m, tau_m, ddq_m, f_a, omega_g)
            self.k += 1
            return out
        s = self.s
        q_o, dq_o = self.rough.step(q_m, dq_m, tau_m, ddq_m if s.qdd_m_source == "desired" else None)
        dq_f = self.lp_v(dq_o)
        f_f = self.lp_a(f_a) if self.use_acc else None
        w_f = self.lp_g(omega_g) if self.use_gyr else None
        qdd, vel = self.sb.step(q_o, dq_f, f_f, w_f)
        order = s.order
        u = qdd if order == 2 else vel
        if self.kf is None:
            covs = _initial(self._covs(), q_o[None], vel[None], order)
            self.kf = stacked_filter(s.dt, covs, order, adapt=s.mode == "online", N_Q=s.N_Q, N_R=s.N_R)
        x = self.kf.step(q_o, u).reshape(self.n, order)
        self._u = np.array(u, float)
        self.k += 1
        if order == 2:
            return x[:, 0], x[:, 1], qdd
        return x[:, 0], vel, np.full(self.n, np.nan)

    def coast(self, m: int = 1) -> None:
        """m samples lost (a gap in the stamps): predicted across, not skipped. The joint filters
        take m prediction-only steps with the last input (no correction, no adaptation); stage A's
        and B's filters hold, their differences and running sum go on at the last rates. Before
        the first sample there is nothing to predict."""
        m = int(m)
        if m < 1 or self.k == 0:
            return
        if self.engine == "compiled":
            self._live.coast(m)
        else:
            self.rough.coast(m)
            self.sb.coast(m)
            for _ in range(m):
                self.kf.predict_only(self._u)
        self.k += m

    def variances(self) -> Optional[tuple]:
        """(var_q, var_dq) (n,) of the last estimate (each joint filter's posterior; var_dq NaN for
        the gyro variant, whose velocity is stage B's); None before the first sample."""
        if self.k == 0:
            return None
        if self.engine == "compiled":
            return self._live.posterior()
        d = np.diag(self.kf.Z).reshape(self.n, self.s.order)
        return d[:, 0].copy(), (d[:, 1].copy() if self.s.order == 2 else np.full(self.n, np.nan))
