"""Truth plant of the single-joint flexible-joint testbed with its sensors (no ROS).

Seed Chapter 2: Eq. (2.4)/(2.15)-(2.16) (dynamics), (2.17) (LuGre), (2.21) (friction split),
(2.23) (transmission error), (2.36) (accelerometers).  Spec
``../shared/spec/01-plant-models.md`` §3.4 (simulator recipe), §3.6 (numerics), §4 (TE law),
§2.10 and §6.6.1 (sensors S1-S14); disturbances from ``../shared/spec/06-ilc.md`` §8.1.

Per control period Ts the torque u is zero-order held and saturated.  Each of ``substeps``
sub-steps of length h first advances the LuGre bristle state exactly with the motor velocity
frozen at the sub-step start (spec01 §3.6), then integrates [th_m, dth_m, th_l, dth_l] by RK4
with the bristle force sigma0 z+ + sigma1 (z+ - z)/h frozen and sigma2 v evaluated per stage.
The per-step path uses plain floats and ``math`` on purpose (about 10x faster than numpy here).

Usage per period j:  ``s = plant.sense()`` (measurement at t_j), compute u, ``plant.step(u)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .params import SingleJointConfig

__all__ = ["SensorSample", "SingleJointPlant", "quantize"]

_TWO_PI = 2.0 * math.pi


def quantize(x: float, counts_per_rev: int) -> float:
    """Encoder model theta_s = Delta round(theta / Delta), Delta = 2 pi / counts (spec01 §2.10)."""
    d = _TWO_PI / counts_per_rev
    return d * math.floor(x / d + 0.5)


@dataclass(slots=True)
class SensorSample:
    """One sample at t_j.  Measured fields first, then ground truth."""

    t: float
    th_m_enc: float  # motor encoder, motor-side rad, quantised 2 pi / 20000
    dth_m_enc: float  # backward difference of th_m_enc, rad/s (S14)
    th_l_enc: float  # load encoder, quantised 2 pi / 144000 (evaluation only)
    gyro: float  # rad/s, dth_l + b_v + n_v, clipped (S3, S4, S6)
    a1: float  # m/s^2, Eq. (2.36a) + R_a b_a + n_1, clipped
    a2: float  # m/s^2, Eq. (2.36b) + R_a b_a + n_2, clipped
    th_m: float
    dth_m: float
    th_l: float
    dth_l: float
    ddth_l: float  # acceleration just before t_j (torque of the previous period)
    z: float  # LuGre bristle state (motor instance)
    F: float  # entire friction reflected to the motor side, Eq. (2.16)
    tau_s: float  # reducer torque incl. TE, spec01 §2.2
    te: float  # transmission error, spec01 §4
    # added truth fields
    ddth_m: float = 0.0
    u_prev: float = 0.0  # applied (saturated) torque over the previous period
    dfm: float = 0.0
    dfl: float = 0.0
    gyro_bias: float = 0.0  # true b_v at t_j
    accel_bias: float = 0.0  # true b_a (on the combined dd th_l) at t_j


SAMPLE_FIELDS = tuple(f.name for f in fields(SensorSample))


class SingleJointPlant:
    """Single-joint truth plant, spec01 §3.4, with the sensor models of §2.10/§6.6.1."""

    def __init__(self, cfg: SingleJointConfig, seed: int = 0):
        self.cfg = cfg
        p = cfg.plant
        self.params = p
        self._Ts = float(cfg.Ts)
        self._nsub = int(cfg.substeps)
        self._h = self._Ts / self._nsub
        self._lugre = p.friction_model == "lugre"
        if p.friction_model not in ("lugre", "viscous"):
            raise ValueError(f"friction_model {p.friction_model!r} not supported by the plant")
        self._load_lugre = self._lugre and p.load_friction_velocity == "load"
        s = cfg.sensors
        self._dm_enc = _TWO_PI / s.motor_counts_per_rev
        self._dl_enc = _TWO_PI / s.load_counts_per_rev
        self._seed = seed
        self.reset(seed=seed)

    # ------------------------------------------------------------------ state access
    @property
    def t(self) -> float:
        return self._k * self._Ts

    @property
    def k(self) -> int:
        """Number of periods since reset."""
        return self._k

    @property
    def Ts(self) -> float:
        return self._Ts

    @property
    def x(self) -> np.ndarray:
        return np.array([self._thm, self._wm, self._thl, self._wl])

    @property
    def z(self) -> float:
        return self._z

    @property
    def z_l(self) -> float:
        """Bristle state of the load-velocity LuGre instance (load_friction_velocity='load')."""
        return self._zl

    @property
    def u_prev(self) -> float:
        return self._u_prev

    @property
    def friction_impulse(self) -> float:
        """Integral of the reflected friction F (2.16) over the last period, as integrated (N m s).

        With disturbances off, Jm*d(dth_m) + Jl*d(dth_l)/N = Ts*u - friction_impulse holds to
        round-off over every period (the discrete form of Eq. (2.16))."""
        return self._imp

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, x0=None) -> None:
        """At rest (or at x0 = (th_m, dth_m, th_l, dth_l)), z = 0, t = 0; re-seed if seed given."""
        if seed is not None:
            self._seed = seed
            self._rng = np.random.default_rng(seed)
        elif not hasattr(self, "_rng"):
            self._rng = np.random.default_rng(self._seed)
        if x0 is None:
            self._thm = self._wm = self._thl = self._wl = 0.0
        else:
            v = [float(a) for a in x0]
            if len(v) != 4 or not all(math.isfinite(a) for a in v):
                raise ValueError(f"x0 must be 4 finite numbers (th_m, dth_m, th_l, dth_l), got {x0!r}")
            self._thm, self._wm, self._thl, self._wl = v
        self._z = 0.0
        self._zl = 0.0
        self._k = 0
        self._u_prev = 0.0
        self._imp = 0.0
        s = self.cfg.sensors
        self._bv = float(s.gyro_bias)
        self._ba = float(s.accel_bias)
        self._enc_prev = None  # (k, th_m_enc)
        self._cache = None  # (k, SensorSample)

    # ------------------------------------------------------------------ model pieces
    def _dfm(self, t: float) -> float:
        d = self.cfg.disturbances
        if d.dfm_amplitude == 0.0 or t < d.dfm_onset_s:
            return 0.0
        return d.dfm_amplitude * math.sin(_TWO_PI * d.dfm_freq_hz * (t - d.dfm_onset_s))

    def _dfl(self, thl: float) -> float:
        d = self.cfg.disturbances
        if not d.spring_enabled:
            return 0.0
        e = thl - d.spring_theta_c
        return -d.spring_keq * e if e > 0.0 else 0.0  # spec06 §8.1

    def _te(self, thm: float, wm: float):
        p = self.params
        if p.Ate == 0.0:
            return 0.0, 0.0
        arg = p.te_harmonic * thm + p.te_phase
        return p.Ate * math.sin(arg), p.te_harmonic * p.Ate * wm * math.cos(arg)  # spec01 §4

    def _friction_now(self):
        """(torque on motor, torque on load, reflected F) at the current state, continuous (2.17c)."""
        p = self.params
        if not self._lugre:
            fmh = p.dm * self._wm
            fl = p.dl * self._wl
            return fmh, fl, fmh + fl / p.N
        Fm = self._lugre_F(self._z, self._wm)
        Fl = self._lugre_F(self._zl, p.N * self._wl) if self._load_lugre else Fm
        fmh = (1.0 - p.r_l / p.N) * Fm  # Eq. (2.21)
        fl = p.r_l * Fl
        return fmh, fl, fmh + fl / p.N

    def _lugre_F(self, z: float, v: float) -> float:
        fp = self.params.friction
        gv = fp.Fc + (fp.Fs - fp.Fc) * math.exp(-(v / fp.vs) ** 2)  # Eq. (2.17b)
        zd = v - fp.sigma0 * abs(v) * z / gv  # Eq. (2.17a)
        return fp.sigma0 * z + fp.sigma1 * zd + fp.sigma2 * v  # Eq. (2.17c)

    def _tau_s(self) -> tuple[float, float]:
        p = self.params
        te, ted = self._te(self._thm, self._wm)
        tau = p.kj * (self._thm / p.N - self._thl - te) + p.dj * (self._wm / p.N - self._wl - ted)
        return tau, te

    def saturate(self, u: float) -> float:
        u = float(u)
        if not math.isfinite(u):
            raise ValueError(f"torque command must be finite, got {u!r}")
        lim = self.params.torque_limit
        return lim if u > lim else (-lim if u < -lim else u)

    def accelerations(self, u: float):
        """(ddth_m, ddth_l) at the current state with torque u (saturated), spec01 §3.4."""
        p = self.params
        u = self.saturate(u)
        tau, _ = self._tau_s()
        fmh, fl, _ = self._friction_now()
        t = self.t
        am = (u + self._dfm(t) - fmh - tau / p.N) / p.Jm
        al = (self._dfl(self._thl) - fl + tau) / p.Jl
        return am, al

    def friction(self) -> float:
        """Entire reflected friction F of Eq. (2.16) at the current state."""
        return self._friction_now()[2]

    def energy(self) -> float:
        """Kinetic + reducer-spring (TE-inclusive) + contact-spring potential energy, J.

        Conserved only without friction, damping and TE: (2.4a) reflects tau_s/N without the
        d(te)/d(th_m) term, so the TE does work on the system (it is a disturbance source)."""
        p = self.params
        te, _ = self._te(self._thm, self._wm)
        dphi = self._thm / p.N - self._thl - te
        e = 0.5 * p.Jm * self._wm ** 2 + 0.5 * p.Jl * self._wl ** 2 + 0.5 * p.kj * dphi ** 2
        d = self.cfg.disturbances
        if d.spring_enabled and self._thl > d.spring_theta_c:
            e += 0.5 * d.spring_keq * (self._thl - d.spring_theta_c) ** 2
        return e

    # ------------------------------------------------------------------ integration
    def step(self, u: float) -> float:
        """Advance one period Ts with u zero-order held; returns the applied (saturated) torque."""
        u = self.saturate(u)
        p = self.params
        N, Jm, Jl, kj, dj = p.N, p.Jm, p.Jl, p.kj, p.dj
        iN, iJm, iJl = 1.0 / N, 1.0 / Jm, 1.0 / Jl
        Ate, H, phi = p.Ate, p.te_harmonic, p.te_phase
        te_on = Ate != 0.0
        lugre, load_lugre = self._lugre, self._load_lugre
        fp = p.friction
        Fc, dF, ivs, s0, s1, s2 = fp.Fc, fp.Fs - fp.Fc, 1.0 / fp.vs, fp.sigma0, fp.sigma1, fp.sigma2
        cm = 1.0 - p.r_l * iN  # motor share of F, Eq. (2.21)
        rl = p.r_l
        dm, dl = p.dm, p.dl
        d = self.cfg.disturbances
        A_fm, w_fm, t0_fm = d.dfm_amplitude, _TWO_PI * d.dfm_freq_hz, d.dfm_onset_s
        fm_on = A_fm != 0.0
        sp_on, keq, thc = d.spring_enabled, d.spring_keq, d.spring_theta_c
        h = self._h
        h2, h6 = 0.5 * h, h / 6.0
        sin, cos, exp = math.sin, math.cos, math.exp

        thm, wm, thl, wl, z, zl = self._thm, self._wm, self._thl, self._wl, self._z, self._zl
        t_base = self._k * self._Ts
        imp = 0.0

        # RK4 right-hand side; Fz, Fzl are the frozen bristle forces of the current sub-step
        Fz = Fzl = 0.0

        def f(a_thm, a_wm, a_thl, a_wl, tt):
            if te_on:
                arg = H * a_thm + phi
                te = Ate * sin(arg)
                ted = H * Ate * a_wm * cos(arg)
            else:
                te = ted = 0.0
            tau = kj * (a_thm * iN - a_thl - te) + dj * (a_wm * iN - a_wl - ted)  # spec01 §2.2
            if lugre:
                Fm = Fz + s2 * a_wm
                fmh = cm * Fm
                fl = rl * (Fzl + s2 * N * a_wl if load_lugre else Fm)
            else:
                fmh = dm * a_wm  # Eq. (2.13)
                fl = dl * a_wl
            um = u
            if fm_on and tt >= t0_fm:
                um += A_fm * sin(w_fm * (tt - t0_fm))
            tl = tau - fl
            if sp_on and a_thl > thc:
                tl -= keq * (a_thl - thc)
            return (um - fmh - tau * iN) * iJm, tl * iJl  # spec01 §3.4

        for i in range(self._nsub):
            ts = t_base + i * h
            # --- bristle update, v frozen at the sub-step start (spec01 §3.6)
            if lugre:
                v = wm
                if v != 0.0:
                    gv = Fc + dF * exp(-(v * ivs) ** 2)
                    zs = gv / s0 if v > 0.0 else -gv / s0
                    zn = zs + (z - zs) * exp(-s0 * abs(v) / gv * h)
                else:
                    zn = z
                Fz = s0 * zn + s1 * (zn - z) / h  # Eq. (2.17c), semi-implicit bristle spring
                z = zn
                if load_lugre:
                    v = N * wl
                    if v != 0.0:
                        gv = Fc + dF * exp(-(v * ivs) ** 2)
                        zs = gv / s0 if v > 0.0 else -gv / s0
                        zn = zs + (zl - zs) * exp(-s0 * abs(v) / gv * h)
                    else:
                        zn = zl
                    Fzl = s0 * zn + s1 * (zn - zl) / h
                    zl = zn

            # --- RK4 on the mechanical states
            a1m, a1l = f(thm, wm, thl, wl, ts)
            w2m, w2l = wm + h2 * a1m, wl + h2 * a1l
            a2m, a2l = f(thm + h2 * wm, w2m, thl + h2 * wl, w2l, ts + h2)
            w3m, w3l = wm + h2 * a2m, wl + h2 * a2l
            a3m, a3l = f(thm + h2 * w2m, w3m, thl + h2 * w2l, w3l, ts + h2)
            w4m, w4l = wm + h * a3m, wl + h * a3l
            a4m, a4l = f(thm + h * w3m, w4m, thl + h * w3l, w4l, ts + h)
            dthm = h6 * (wm + 2.0 * (w2m + w3m) + w4m)
            dthl = h6 * (wl + 2.0 * (w2l + w3l) + w4l)
            thm += dthm
            thl += dthl
            # impulse of the reflected friction F (2.16) over the sub-step, as integrated
            if lugre:
                if load_lugre:
                    imp += cm * (h * Fz + s2 * dthm) + rl * iN * (h * Fzl + s2 * N * dthl)
                else:
                    imp += h * Fz + s2 * dthm
            else:
                imp += dm * dthm + dl * iN * dthl
            wm += h6 * (a1m + 2.0 * (a2m + a3m) + a4m)
            wl += h6 * (a1l + 2.0 * (a2l + a3l) + a4l)

        if not (math.isfinite(thm) and math.isfinite(wm) and math.isfinite(thl) and math.isfinite(wl)):
            raise FloatingPointError(f"plant state diverged at t={t_base:.6f} s")
        self._thm, self._wm, self._thl, self._wl, self._z, self._zl = thm, wm, thl, wl, z, zl
        self._k += 1
        self._u_prev = u
        self._imp = imp
        return u

    # ------------------------------------------------------------------ sensors
    def sense(self) -> SensorSample:
        """Measurement at the current t_j (call once per period before step(); repeated calls
        in the same period return the same sample and draw no new random numbers)."""
        if self._cache is not None and self._cache[0] == self._k:
            return self._cache[1]
        cfg = self.cfg
        s = cfg.sensors
        p = self.params
        k = self._k
        t = k * self._Ts
        thm, wm, thl, wl = self._thm, self._wm, self._thl, self._wl

        enc_m = self._dm_enc * math.floor(thm / self._dm_enc + 0.5)  # spec01 §2.10
        enc_l = self._dl_enc * math.floor(thl / self._dl_enc + 0.5)
        if self._enc_prev is None:
            denc = 0.0
        else:
            kp, ep = self._enc_prev
            denc = (enc_m - ep) / ((k - kp) * self._Ts) if k > kp else 0.0  # S14
        self._enc_prev = (k, enc_m)

        u = self._u_prev
        tau, te = self._tau_s()
        fmh, fl, F = self._friction_now()
        dfm = self._dfm(t)
        dfl = self._dfl(thl)
        am = (u + dfm - fmh - tau / p.N) / p.Jm
        al = (dfl - fl + tau) / p.Jl

        bv, ba = self._bv, self._ba
        Ra = s.R_a
        gc = s.g * math.cos(thl)
        gyro = wl + bv
        a1 = Ra * al + gc + Ra * ba  # Eq. (2.36a)
        a2 = Ra * al - gc + Ra * ba  # Eq. (2.36b)
        if s.noise:
            n = self._rng.standard_normal(5)  # fixed order: gyro, a1, a2, b_v walk, b_a walk
            gyro += math.sqrt(s.gyro_noise_var) * float(n[0])
            sa = math.sqrt(s.accel_noise_var)
            a1 += sa * float(n[1])
            a2 += sa * float(n[2])
            self._bv += math.sqrt(s.gyro_bias_rw_var) * float(n[3])
            self._ba += math.sqrt(s.accel_bias_rw_var) * float(n[4])
        gr, ar = s.gyro_range, s.accel_range
        gyro = min(gr, max(-gr, gyro))
        a1 = min(ar, max(-ar, a1))
        a2 = min(ar, max(-ar, a2))

        smp = SensorSample(t, enc_m, denc, enc_l, gyro, a1, a2, thm, wm, thl, wl, al,
                           self._z, F, tau, te, am, u, dfm, dfl, bv, ba)
        self._cache = (k, smp)
        return smp

    # ------------------------------------------------------------------ convenience
    def run(self, u_seq) -> dict:
        """Open-loop run: for each u in u_seq, sense() then step(u).  Returns numpy arrays of
        every SensorSample field plus 'u_applied' (len(u_seq) samples)."""
        rows = []
        ua = []
        for u in u_seq:
            rows.append(self.sense())
            ua.append(self.step(u))
        out = {name: np.array([getattr(r, name) for r in rows]) for name in SAMPLE_FIELDS}
        out["u_applied"] = np.array(ua)
        return out
