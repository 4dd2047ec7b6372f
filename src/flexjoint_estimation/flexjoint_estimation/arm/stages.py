"""Stages A and B of the ch. 5 arm estimator (spec 04 §3, §5, §6, §10) and the §6.3 filters.

Stage A, Eq. (5.3) in the deflection form of spec §3.2 [Derived]: with the transmitted torque
    tau_J = N (tau_m - M_m qdd_m - D_m qd_m - F_mc sgn(qd_m))
the rough load position is q_l^o = q_m / N - (D_J s + K_J)^-1 tau_J, discretised by backward
Euler and started from the static deflection (spec §3.2 [Impl]); qd_l^o is its Euler difference.
The friction term D_m qd_m + F_mc sgn(qd_m) is (5.3)'s ('coulomb', the default); 'lugre' replaces
it by the nominal model's LuGre friction driven by the encoder velocity (lugre_friction), which
also holds the torque friction carries while the motor sticks (docs/estimation_arm.md).

Stage B, Eq. (5.15): qdd = d + A^T (A A^T)^-1 (b - A d), A = J_p(q^o), b = R_a f_a + g_s - J_p' q',
d = (qd^o_k - qd_hat_{k-1}) / dt, qd_hat the running sum (5.12) of the stage-B accelerations;
damped least squares below sigma_0 (spec §5.6 [Impl]). Variants: the gyro velocity problem
(5.26) and the Gauss-Newton position problem (5.28, spec R13).
"""
from __future__ import annotations

import functools
from typing import Optional

import numpy as np

from flexjoint_sim.lazy import LazyModule

from ..batch import _njit
from .model import ArmKinematics, StageANominal

signal = LazyModule("scipy.signal")

__all__ = ["rough_estimate", "lugre_friction", "STAGE_A_FRICTION", "encoder_acceleration", "RoughEstimator",
           "LowPass", "lowpass", "idk_accel", "idk_velocity", "ik_position", "stage_b", "StageB", "DLS_SIGMA0",
           "DLS_LAMBDA_MAX"]

DLS_SIGMA0 = 0.05         # m/rad, spec §5.6 [Impl]
DLS_LAMBDA_MAX = 0.05     # m/rad


# --------------------------------------------------------------------------------------------
# stage A
# --------------------------------------------------------------------------------------------

STAGE_A_FRICTION = ("coulomb", "lugre")


def _tau_J(nom: StageANominal, dq_m, tau_m, ddq_m, fric=None):
    """Transmitted torque of (5.3); fric: the motor friction torque (None: (5.3)'s D_m qd_m + F_mc sgn)."""
    if fric is None:     # this order of operations, bit for bit: the arm loop is chaotic at the last bit
        return nom.N * (tau_m - nom.Mm * ddq_m - nom.Dm * dq_m - nom.Fmc * np.sign(dq_m))
    return nom.N * (tau_m - nom.Mm * ddq_m - fric)


def _lugre_params(nom: StageANominal):
    if nom.Fms is None or nom.vs is None or nom.sigma0m is None:
        raise ValueError("stage_a_friction 'lugre' needs the nominal model's LuGre set (F_s, v_s, sigma_0); "
                         "this StageANominal has none")
    return (np.asarray(nom.Fmc, float), np.asarray(nom.Fms, float), np.asarray(nom.vs, float),
            np.asarray(nom.sigma0m, float), np.asarray(nom.Dm, float))


@_njit
def _lugre_step(z, v, Fc, Fs, vs, s0, s2, dt, F):
    """One step of the LuGre bristle (2.17a), solved exactly with v held (lugre.z_exact_step), and
    the force sigma0 z+ + sigma2 v (2.17c, sigma1 = 0 as Table B.1; semi-implicit as the plant)."""
    for i in range(z.shape[0]):
        av = abs(v[i])
        if s0[i] > 0.0 and av > 0.0:
            g = Fc[i] + (Fs[i] - Fc[i]) * np.exp(-(v[i] / vs[i]) ** 2)
            zs = g / s0[i] if v[i] > 0.0 else -g / s0[i]
            z[i] = zs + (z[i] - zs) * np.exp(-s0[i] * av / g * dt)
        F[i] = s0[i] * z[i] + s2[i] * v[i]


@_njit
def _lugre_pass(dq_m, Fc, Fs, vs, s0, s2, dt):
    T, n = dq_m.shape
    F = np.empty((T, n))
    z = np.zeros(n)
    for k in range(T):
        _lugre_step(z, dq_m[k], Fc, Fs, vs, s0, s2, dt, F[k])
    return F


def lugre_friction(dq_m, nom: StageANominal, dt: float):
    """Motor friction torque along a record from the nominal LuGre model (the motor's share of
    Table B.1's set) driven by the encoder velocity, bristles relaxed at the first sample (rest).
    Unlike sgn(qd_m), the bristle state keeps the torque friction holds while the motor sticks,
    which (5.3)'s Coulomb term reads as 0 and passes into the deflection (docs/estimation_arm.md)."""
    Fc, Fs, vs, s0, s2 = _lugre_params(nom)
    return _lugre_pass(np.ascontiguousarray(dq_m, dtype=float), Fc, Fs, vs, s0, s2, float(dt))


def encoder_acceleration(dq_m, dt: float):
    """Backward difference of the encoder velocity (the doubly differentiated encoder of spec
    §3.2's alternative); the first sample is 0 (rest)."""
    dq_m = np.asarray(dq_m, float)
    a = np.zeros_like(dq_m)
    a[1:] = np.diff(dq_m, axis=0) / dt
    return a


@functools.lru_cache(maxsize=64)
def _lfilter_zi1(b0: float, a1: float):
    """signal.lfilter_zi of b0 / (1 + a1 z^-1), kept per coefficient pair: the same numbers every
    replay of a robot, and its design costs more than the filter pass it starts."""
    zi = signal.lfilter_zi([b0], [1.0, a1])
    zi.flags.writeable = False
    return zi


def _deflection(tJ, nom: StageANominal, dt: float):
    c = nom.DJ / dt
    a = c / (c + nom.KJ)
    delta = np.empty_like(tJ)
    for i in range(tJ.shape[1]):          # delta_k = a delta_{k-1} + tau_J,k / (D/dt + K), from rest
        b = [1.0 / (c[i] + nom.KJ[i])]
        zi = _lfilter_zi1(float(b[0]), float(-a[i])) * tJ[0, i]
        delta[:, i] = signal.lfilter(b, [1.0, -a[i]], tJ[:, i], zi=zi)[0]
    return delta


def rough_estimate(q_m, dq_m, tau_m, nom: StageANominal, dt: float, ddq_m=None, lpf_hz: float = 50.0,
                   zero_phase: bool = True, order: int = 2, friction: str = "coulomb"):
    """Eq. (5.3) over a record (rows = samples, motor side; tau_m[k] = the torque applied over
    [t_{k-1}, t_k], the JointState.effort of sample k). Returns (q_l^o, qd_l^o) load side,
    qd^o_0 = 0 (the record starts at rest).

    ddq_m: the motor acceleration of (5.3); None = the encoder's (encoder_acceleration).
    lpf_hz: the transmitted torque tau_J is low-passed before (D_J s + K_J)^-1 [Impl]: above a few
    tens of Hz the motor is a free inertia (the spring torque is small there), so (5.3) turns any
    motor-acceleration error e into a deflection error N M_m e / K_J -- with the desired
    acceleration of an exact-inverse feedforward that is tens of mrad at 150 Hz on J4; with the
    encoder's acceleration it is its quantisation noise. Low-passing tau_J keeps the deflection,
    which lives at the 9-20 Hz joint resonances and below, and drops that noise. 0 / None = off.
    friction: 'coulomb' ((5.3)) or 'lugre' (lugre_friction)."""
    if friction not in STAGE_A_FRICTION:
        raise ValueError(f"stage A friction must be one of {STAGE_A_FRICTION}, got {friction!r}")
    q_m, dq_m, tau_m = (np.asarray(a, float) for a in (q_m, dq_m, tau_m))
    dd = encoder_acceleration(dq_m, dt) if ddq_m is None else np.asarray(ddq_m, float)
    fric = lugre_friction(dq_m, nom, dt) if friction == "lugre" else None
    tJ = lowpass(_tau_J(nom, dq_m, tau_m, dd, fric), lpf_hz, dt, zero_phase, order)
    q_o = q_m / nom.N - _deflection(tJ, nom, dt)
    dq_o = np.zeros_like(q_o)
    dq_o[1:] = np.diff(q_o, axis=0) / dt
    return q_o, dq_o


class RoughEstimator:
    """Per-sample (causal) twin of :func:`rough_estimate` (live estimator)."""

    def __init__(self, nom: StageANominal, dt: float, lpf_hz: float = 50.0, order: int = 2,
                 friction: str = "coulomb"):
        if friction not in STAGE_A_FRICTION:
            raise ValueError(f"stage A friction must be one of {STAGE_A_FRICTION}, got {friction!r}")
        self.nom, self.dt = nom, float(dt)
        self._lugre = _lugre_params(nom) if friction == "lugre" else None
        c = nom.DJ / dt
        self._a = c / (c + nom.KJ)
        self._b = 1.0 / (c + nom.KJ)
        self.lp = LowPass(lpf_hz, dt, order)
        self.reset()

    def reset(self):
        self._delta = None
        self._q_prev = None
        self._dq_prev = None
        self._span = 1                     # periods the next backward differences span (coast)
        self._z = np.zeros(len(self.nom.N))
        self.lp.reset()

    def step(self, q_m, dq_m, tau_m, ddq_m=None):
        h = self.dt * self._span
        self._span = 1
        if ddq_m is None:                  # encoder acceleration (backward difference)
            ddq_m = np.zeros_like(dq_m) if self._dq_prev is None else (dq_m - self._dq_prev) / h
            self._dq_prev = np.array(dq_m, float)
        fric = None
        if self._lugre is not None:
            fric = np.empty(self._z.shape[0])
            _lugre_step(self._z, np.asarray(dq_m, float), *self._lugre, self.dt, fric)
        tJ = self.lp(_tau_J(self.nom, dq_m, tau_m, ddq_m, fric))
        if self._delta is None:
            self._delta = tJ / self.nom.KJ                 # static deflection (spec §3.2 [Impl])
        else:
            self._delta = self._a * self._delta + self._b * tJ
        q_o = q_m / self.nom.N - self._delta
        dq_o = np.zeros_like(q_o) if self._q_prev is None else (q_o - self._q_prev) / h
        self._q_prev = q_o
        return q_o, dq_o

    def coast(self, m: int) -> None:
        """m samples lost: the filters hold, and the next backward differences span the gap
        (m + 1 periods). Extrapolating the previous samples with their last rates instead would
        carry the encoder noise of one-period differences m times over (measured: 10x the error)."""
        self._span += m


# --------------------------------------------------------------------------------------------
# §6.3 filters: 2nd-order Butterworth, zero-phase offline (30 Hz), causal online (100 Hz)
# --------------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=32)
def _butter_design(fc_hz: float, dt: float, order: int):
    fs = 1.0 / dt
    if not 0 < fc_hz < 0.5 * fs:
        raise ValueError(f"low-pass cut-off {fc_hz} Hz must lie in (0, {0.5 * fs}) Hz")
    sos = signal.butter(order, fc_hz, fs=fs, output="sos")
    sos.flags.writeable = False
    return sos


def _butter(fc_hz: float, dt: float, order: int):
    """Second-order sections of the Butterworth low-pass. The design is cached (a replay designs
    the same few filters every time, and a design costs as much as filtering 5000 samples); a
    writable copy, as scipy's sosfilt needs."""
    return _butter_design(float(fc_hz), float(dt), order).copy()


def lowpass(x, fc_hz: float, dt: float, zero_phase: bool, order: int = 2):
    """Butterworth low-pass along axis 0; causal filters start in steady state at x[0] (a record
    that starts at rest has no start-up transient), zero-phase ones are forward-backward."""
    x = np.asarray(x, float)
    if fc_hz is None or fc_hz <= 0:
        return x.copy()
    sos = _butter(fc_hz, dt, order)
    if zero_phase:
        return signal.sosfiltfilt(sos, x, axis=0)
    zi = signal.sosfilt_zi(sos)
    zi = zi[:, :, None] * x[0][None, None, :] if x.ndim == 2 else zi * x[0]
    return signal.sosfilt(sos, x, axis=0, zi=zi)[0]


class LowPass:
    """Per-sample causal twin of lowpass(zero_phase=False) over a vector signal: cascaded
    biquads (direct form II transposed) with scipy.signal.butter's coefficients."""

    def __init__(self, fc_hz: Optional[float], dt: float, order: int = 2):
        self.on = fc_hz is not None and fc_hz > 0
        if self.on:
            self.sos = _butter(fc_hz, dt, order)
            self._zi = signal.sosfilt_zi(self.sos)
        self.z = None

    def reset(self):
        self.z = None

    def __call__(self, x):
        if not self.on:
            return np.asarray(x, float)
        x = np.asarray(x, float)
        if self.z is None:
            self.z = self._zi[:, :, None] * x[None, None, :]
        y = x
        for s in range(self.sos.shape[0]):
            b0, b1, b2, _, a1, a2 = self.sos[s]
            z = self.z[s]
            out = b0 * y + z[0]
            z[0] = b1 * y - a1 * out + z[1]
            z[1] = b2 * y - a2 * out
            y = out
        return y


# --------------------------------------------------------------------------------------------
# stage B
# --------------------------------------------------------------------------------------------

def _damped_gram(A, sigma0, lambda_max):
    """A A^T (+ lambda^2 I, spec §5.6) for a 3 x n (or m x n) constraint matrix."""
    G = A @ A.T
    if lambda_max > 0:
        if G.shape[0] == 3:                               # lambda_min >= det / (tr / 2)^2: no eig needed
            tr = G[0, 0] + G[1, 1] + G[2, 2]
            if np.linalg.det(G) / (0.25 * tr * tr) >= sigma0 * sigma0:
                return G
        s2 = np.linalg.eigvalsh(G)[0]                     # sigma_min(A)^2
        if s2 < sigma0 * sigma0:
            G = G + lambda_max ** 2 * (1.0 - s2 / (sigma0 * sigma0)) * np.eye(G.shape[0])
    return G


def idk_accel(A, b, d, sigma0: float = DLS_SIGMA0, lambda_max: float = DLS_LAMBDA_MAX):
    """Eq. (5.15) in the form qdd = d + A^T z, (A A^T) z = b - A d (spec §5.5 [Derived]):
    the minimiser of 1/2 |qdd - d|^2 subject to A qdd = b; damped below sigma0 (§5.6)."""
    G = _damped_gram(A, sigma0, lambda_max)
    z = np.linalg.solve(G, b - A @ d)
    return d + A.T @ z


def idk_velocity(Jw, omega, dq_o, sigma0: float = DLS_SIGMA0, lambda_max: float = DLS_LAMBDA_MAX):
    """V2, Eq. (5.26): min 1/2 |qd - qd^o|^2 s.t. J_w qd = omega (same closed form as 5.15)."""
    return idk_accel(Jw, omega, dq_o, sigma0, lambda_max)


def ik_position(kin: ArmKinematics, p_e, q_o, frame: Optional[int] = None, tol: float = 1e-9,
                max_iter: int = 10):
    """V3, Eq. (5.28) read as the minimum-norm Gauss-Newton IK (spec R13): q <- q + J_p^T
    (J_p J_p^T)^-1 (p_e - FK_p(q)) from q^o until |dq|_inf < tol or max_iter. Returns q."""
    q = np.array(q_o, float)
    for _ in range(max_iter):
        p, Jp = kin.point(q, frame)
        dq = Jp.T @ np.linalg.solve(_damped_gram(Jp, DLS_SIGMA0, DLS_LAMBDA_MAX), p_e - p)
        q += dq
        if np.abs(dq).max() < tol:
            break
    return q


class StageB:
    """Per-sample stage B (V1 / V4 acceleration problem, V2 velocity problem).

    step(q_o, dq_o, f_a, omega_g) with the filtered signals of the setting; returns the
    acceleration estimate (V1/V4) and the velocity used in the kinematics (qd^o, or the
    gyro-refined velocity of V2/V4)."""

    def __init__(self, kin: ArmKinematics, dt: float, use_accel: bool = True, use_gyro: bool = False,
                 sigma0: float = DLS_SIGMA0, lambda_max: float = DLS_LAMBDA_MAX, accel_bias=None):
        self.kin, self.dt = kin, float(dt)
        self.use_accel, self.use_gyro = use_accel, use_gyro
        self.sigma0, self.lambda_max = sigma0, lambda_max
        self.accel_bias = np.zeros(3) if accel_bias is None else np.asarray(accel_bias, float)
        self.reset()

    def reset(self):
        self.dq_hat = None            # running sum (5.12)
        self.last = {}

    def step(self, q_o, dq_o, f_a=None, omega_g=None):
        kin = self.kin
        J, jdqd, R = kin.sensor(q_o, dq_o)
        v = dq_o
        if self.use_gyro:             # V2 / V4 step 1: gyro-refined velocity (5.26), world rate R_g w_g
            v = idk_velocity(J[3:], R @ omega_g, dq_o, self.sigma0, self.lambda_max)
            if self.use_accel:        # J_p' q' at the refined velocity (V4)
                J, jdqd, R = kin.sensor(q_o, v)
        if not self.use_accel:
            return None, v
        A = J[:3]
        b = R @ (f_a - self.accel_bias) + kin.g - jdqd             # Eqs. (5.16), (5.14)
        if self.dq_hat is None:
            self.dq_hat = v.copy()                                  # spec §5.4 [Impl] qd_hat(0-) = qd^o(0)
        d = (v - self.dq_hat) / self.dt
        qdd = idk_accel(A, b, d, self.sigma0, self.lambda_max)
        self.dq_hat = self.dq_hat + qdd * self.dt
        self.last = {"A": A, "b": b, "d": d, "qdd": qdd}
        return qdd, v

    def coast(self, m: int) -> None:
        """m samples lost: the running sum (5.12) goes on with the last acceleration."""
        if self.dq_hat is not None and "qdd" in self.last:
            self.dq_hat = self.dq_hat + self.last["qdd"] * (m * self.dt)


@_njit
def _det3(G):
    """det of a 3 x 3 by cofactors. Only the damping test of idk_sample reads it (det / (tr/2)^2 is a
    lower bound of lambda_min, so a pass skips the eigenvalue check): written out, since
    np.linalg.det's LAPACK call and copies cost as much as the rest of the sample's closed form."""
    return (G[0, 0] * (G[1, 1] * G[2, 2] - G[1, 2] * G[2, 1]) - G[0, 1] * (G[1, 0] * G[2, 2] - G[1, 2] * G[2, 0])
            + G[0, 2] * (G[1, 0] * G[2, 1] - G[1, 1] * G[2, 0]))


@_njit
def idk_sample(Ak, bk, d, sigma0, lambda_max, r, out):
    """Eq. (5.15) at one sample, compiled (the arithmetic of idk_accel): out = d + Ak^T z,
    (Ak Ak^T [+ lambda^2 I]) z = bk - Ak d; r is an m-vector of scratch. Shared by _solve_pass
    (offline) and the live kernels (arm.live)."""
    m, n = Ak.shape
    G = Ak @ Ak.T
    if lambda_max > 0:
        tr = 0.0
        for i in range(m):
            tr += G[i, i]
        if not (m == 3 and _det3(G) / (0.25 * tr * tr) >= sigma0 * sigma0):
            s2 = np.linalg.eigvalsh(G)[0]
            if s2 < sigma0 * sigma0:
                lam = lambda_max * lambda_max * (1.0 - s2 / (sigma0 * sigma0))
                for i in range(m):
                    G[i, i] += lam
    for i in range(m):
        acc = bk[i]
        for j in range(n):
            acc -= Ak[i, j] * d[j]
        r[i] = acc
    z = np.linalg.solve(G, r)
    for j in range(n):
        acc = d[j]
        for i in range(m):
            acc += Ak[i, j] * z[i]
        out[j] = acc


@_njit
def _solve_pass(A, b, v, dt, sigma0, lambda_max, accumulate):
    """Eq. (5.15) at every sample (compiled twin of StageB.step's arithmetic): with accumulate,
    d_k = (v_k - qd_hat_{k-1}) / dt and qd_hat_k = qd_hat_{k-1} + qdd_k dt (5.12), qd_hat(0-) = v_0;
    without, d_k = v_k (the pointwise velocity problem 5.26)."""
    T, m, n = A.shape
    out = np.empty((T, n))
    dq = v[0].copy()
    d = np.empty(n)
    r = np.empty(m)
    for k in range(T):
        for i in range(n):
            d[i] = (v[k, i] - dq[i]) / dt if accumulate else v[k, i]
        idk_sample(A[k], b[k], d, sigma0, lambda_max, r, out[k])
        if accumulate:
            for j in range(n):
                dq[j] += out[k, j] * dt
    return out


def sensor_series(kin: ArmKinematics, Q, dQ):
    """(J (T, 6, n), J_p' q' (T, 3), R_a (T, 3, 3)) of the sensor point along a record."""
    return kin.sensor_series(np.asarray(Q, float), np.asarray(dQ, float))


def stage_b(kin: ArmKinematics, q_o, dq_o, f_a, omega_g, dt, use_accel=True, use_gyro=False,
            sigma0: float = DLS_SIGMA0, lambda_max: float = DLS_LAMBDA_MAX, accel_bias=None):
    """Stage B over a record: (qdd_hat (T, n) or None, velocity used (T, n)). Kinematics by
    ArmKinematics.sensor_series (RevoluteChain's compiled pass, or Pinocchio per sample for other
    joint types), the closed forms in one compiled pass."""
    q_o = np.ascontiguousarray(q_o, float)
    v = np.ascontiguousarray(dq_o, float)
    J, jd, R = sensor_series(kin, q_o, v)
    if use_gyro:                                                     # (5.26), world rate R_g w_g
        w = np.einsum("kij,kj->ki", R, np.asarray(omega_g, float))
        v = _solve_pass(np.ascontiguousarray(J[:, 3:]), w, v, dt, sigma0, lambda_max, False)
        if use_accel:
            J, jd, R = sensor_series(kin, q_o, v)
    if not use_accel:
        return None, v
    bias = np.zeros(3) if accel_bias is None else np.asarray(accel_bias, float)
    b = np.einsum("kij,kj->ki", R, np.asarray(f_a, float) - bias) + kin.g - jd     # (5.16), (5.14)
    return _solve_pass(np.ascontiguousarray(J[:, :3]), b, v, dt, sigma0, lambda_max, True), v
