"""FANUC truth plant FlexibleArm (seed Section 2.2.3, App. A.5; spec 01 §3.4-3.6, §5).

"flexible" (2.24) with per-joint LuGre (§3.4/§5.1), "rigid" (2.25) or "decoupled_linear"
(2.33, d = 0); RK4 sub-steps + exact LuGre update (§3.6); the sensors are in sensors.py.
"""
from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass
from typing import Optional

import numpy as np
import pinocchio as pin

from .. import lugre
from .config import FanucConfig, load_config
from .robot import FanucRobot
from .sensors import ArmSensors, Measurement

_LOG = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------------
# truth plant
# --------------------------------------------------------------------------------------------

@dataclass
class FlexState:
    """Full truth state (n each). z: LuGre state (motor velocity); z_l: load instance (option)."""

    q_m: np.ndarray
    dq_m: np.ndarray
    q_l: np.ndarray
    dq_l: np.ndarray
    z: np.ndarray
    z_l: np.ndarray

    def copy(self) -> "FlexState":
        return FlexState(*(np.array(getattr(self, k), dtype=float) for k in
                           ("q_m", "dq_m", "q_l", "dq_l", "z", "z_l")))


class FlexibleArm(ArmSensors):
    """Six-joint truth plant (seed Section 2.2.3, App. A.5) with sensors.

    model="flexible": Eq. (2.24) with, per joint, LuGre F(dq_m) (2.17); motor share (1-r_l/N)F,
    load share r_l F (spec §3.4/§5.1). "rigid": Eq. (2.25) with M = M_l + N^2 M_m and friction
    N F. "decoupled_linear": Eq. (2.33) with d = 0 (nominal Mn, Dm, Dl).
    Integration: per sub-step h = dt/substeps the LuGre z is advanced exactly with v held and
    its bristle force sigma0*z+ + sigma1*dz/h held; RK4 advances (q_m, q_l, dq_m, dq_l)
    with the viscous sigma2*v evaluated at every stage. Commands are held over dt (ZOH).
    Internal state x = [q_m, q_l, dq_m, dq_l, 1]; the trailing 1 carries the held inputs as the
    last column of the linear map A, so one RK4 stage is one mat-vec plus one ABA.
    """

    def __init__(self, cfg: Optional[FanucConfig] = None, model: Optional[str] = None,
                 seed: Optional[int] = None, sensors: bool = True):
        cfg = cfg if cfg is not None else load_config()
        self.cfg = cfg
        self.kind = model or cfg.sim.model
        if self.kind not in ("flexible", "rigid", "decoupled_linear"):
            raise ValueError(f"FlexibleArm: unknown model {self.kind!r}")
        self.n = n = cfg.n
        self.dt = cfg.sim.dt
        self.substeps = cfg.sim.substeps
        self.sensors_enabled = sensors
        self._seed = cfg.sim.seed if seed is None else int(seed)
        d = cfg.drive
        self.N, self.Mm, self.KJ, self.DJ = (np.array(a) for a in (d.N, d.Mm, d.KJ, d.DJ))
        self.Dl, self.Flc, self.r_l = np.array(d.Dl), np.array(d.Flc), np.array(d.r_l)
        fr = cfg.friction
        self._fr = fr
        self._lugre = cfg.friction_enabled and self.kind != "decoupled_linear"
        self._s2 = np.array(fr.sigma2) if self._lugre else np.zeros(n)
        self._load_lugre = d.load_friction_velocity == "load" and self.kind == "flexible"
        self._te = self.kind == "flexible" and cfg.te.enabled and bool(np.any(cfg.te.amplitude > 0))
        self._flc = self.kind != "decoupled_linear" and bool(np.any(self.Flc > 0))
        # LuGre constants (spec §3.6)
        self._Fc, self._dF = np.array(fr.Fc), np.array(fr.Fs) - np.array(fr.Fc)
        self._nivs2, self._s0 = -1.0 / np.array(fr.vs) ** 2, np.array(fr.sigma0)
        self._s1 = np.array(fr.sigma1)
        self._s1_on = bool(np.any(self._s1 > 0))
        self._h = self.dt / self.substeps
        self._ns0h = -self._s0 * self._h
        self._s1s0h = self._s1 / self._s0 / self._h
        self._mshare = (1 - self.r_l / self.N) / self.Mm
        self.robot = FanucRobot(cfg)
        self._rob_r = FanucRobot(cfg, armature=self.N ** 2 * self.Mm) if self.kind == "rigid" else None
        self._Mn = np.diag(self.robot.M_l(cfg.nominal_posture)).copy()
        self._Dm_nom = np.array(d.Dm)
        self._pm, self._pd = self.robot.model, self.robot.data
        if self._rob_r is not None:
            self._pm, self._pd = self._rob_r.model, self._rob_r.data
        self._sd = self.robot.model.createData()          # sensing / kinematics data
        self._fid_imu = self.robot.fid["imu"]
        self._fid_tcp = self.robot.fid["tcp"]
        self._g = np.array(cfg.gravity)
        self._trip_speed = cfg.limits.motor_speed_max * cfg.limits.overspeed_factor
        self._tau_max = np.array(cfg.limits.tau_max)
        self._tau_min = -self._tau_max
        self._lag = d.current_loop == "lag"
        self._cl_alpha = 1.0 - math.exp(-2 * math.pi * d.current_loop_bandwidth_hz * self.dt)
        si = cfg.sensors
        self._enc_res = si.encoder.resolution
        self._L6 = np.zeros((6, 6))                                         # Table A.2, L L^T = Sigma
        self._L6[:3, :3] = np.linalg.cholesky(si.imu.gyro_cov)
        self._L6[3:, 3:] = np.linalg.cholesky(si.imu.accel_cov)
        self._si = si
        self._inv_dt = 1.0 / self.dt
        self._enc_round = si.encoder.rounding == "round"
        self._enc_true_vel = si.encoder.velocity == "true"
        self._imu_noise = si.imu.noise
        self._psd_std = np.sqrt(si.psd.variance)
        self._cg_on = si.compugauge.enabled
        self._cg_every = max(1, int(round(si.compugauge.period / self.dt)))
        self._cg_delay = int(round(si.compugauge.latency / self.dt))
        m = 4 * n + 1
        self._K = np.zeros((5, m))            # RK4 stages 0-3; row 4 for sensing/derivatives
        self._W = (self._h / 6.0) * np.array([1.0, 2.0, 2.0, 1.0, 0.0])
        xs = self._xs = np.zeros(m)           # stage state buffer (fixed views below)
        self._xs_qm, self._xs_ql, self._xs_vm, self._xs_vl = xs[:n], xs[n:2 * n], xs[2 * n:3 * n], xs[3 * n:4 * n]
        self._Kq = [k[:n] for k in self._K]
        self._Km = [k[2 * n:3 * n] for k in self._K]
        self._Kl = [k[3 * n:4 * n] for k in self._K]
        self._zero = np.zeros(n)
        self._f = {"flexible": self._f_flex, "rigid": self._f_rigid,
                   "decoupled_linear": self._f_lin}[self.kind]
        self.reset()

    # -- set-up ------------------------------------------------------------------------------
    def _build_linear(self):
        """A (4n+1)^2 with x' = A x (+ ABA on the load rows): rows 2n:3n give ddq_m, rows 3n:4n the
        load-side torque fed to ABA (flexible/rigid) or ddq_l (decoupled_linear); column 4n = inputs."""
        n, N, Mm, K, D = self.n, self.N, self.Mm, self.KJ, self.DJ
        A = np.zeros((4 * n + 1, 4 * n + 1))
        I = np.arange(n)
        qm, ql, vm, vl = I, n + I, 2 * n + I, 3 * n + I
        free = ~self._brakes
        A[qm, vm] = 1.0
        A[ql, vl] = 1.0
        if self.kind == "rigid":
            # (2.25): N tau_m - N F - D_l dq - ...;  F viscous part sigma2 * N dq
            A[vl, vl] = -(N * self._s2 * N + self.Dl)
        elif self.kind == "flexible":
            A[vm, qm] = -K / (N ** 2 * Mm)                                   # Eq. (2.24b)
            A[vm, ql] = K / (N * Mm)
            A[vm, vm] = -((1 - self.r_l / N) * self._s2 + D / N ** 2) / Mm
            A[vm, vl] = D / (N * Mm)
            A[vl, qm] = K / N                                                # Eq. (2.24a) rhs
            A[vl, ql] = -K
            A[vl, vm] = D / N
            A[vl, vl] = -D - self.Dl
            if self._load_lugre:
                A[vl, vl] -= self.r_l * self._s2 * N
            else:
                A[vl, vm] -= self.r_l * self._s2
        else:   # decoupled_linear, Eq. (2.33) with nominal Mn, Dm, Dl
            Mn, Dm = self._Mn, self._Dm_nom
            A[vm, qm] = -K / (N ** 2 * Mm)
            A[vm, ql] = K / (N * Mm)
            A[vm, vm] = -(Dm + D / N ** 2) / Mm
            A[vm, vl] = D / (N * Mm)
            A[vl, qm] = K / (N * Mn)
            A[vl, vm] = D / (N * Mn)
            A[vl, ql] = -K / Mn
            A[vl, vl] = -(D + self.Dl) / Mn
        A[vm[~free], :] = 0.0
        self._A = A
        self._free = free.astype(float)
        self._mshare_f = self._mshare * self._free                          # braked: ddq_m = 0

    def reset(self, q_l=None, dq_l=None, q_m=None, dq_m=None, z=None, seed: Optional[int] = None,
              static: bool = True) -> Optional[Measurement]:
        """Reset to q_l (default q_h) at rest. With static=True and q_m unset, the springs are
        pre-deflected, q_m = N (q_l + K^-1 G(q_l)), so tau_m = G/N holds the arm (TE ignored).
        Re-seeds the sensor streams (seed, else the constructor / config seed)."""
        n = self.n
        self.t, self.k = 0.0, 0
        ql = np.array(self.cfg.q_home if q_l is None else q_l, dtype=float)
        dql = np.zeros(n) if dq_l is None else np.array(dq_l, dtype=float)
        if q_m is None:
            defl = self.robot.G(ql) / self.KJ if (static and self.kind == "flexible") else 0.0
            qm = self.N * (ql + defl)
        else:
            qm = np.array(q_m, dtype=float)
        dqm = self.N * dql if dq_m is None else np.array(dq_m, dtype=float)
        if self.kind == "rigid":
            qm, dqm = self.N * ql, self.N * dql
        for a in (ql, dql, qm, dqm):
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                raise ValueError(f"FlexibleArm.reset: joint vectors must be {n} finite values")
        self._x = np.concatenate([qm, ql, dqm, dql, [1.0]])
        self._w = np.zeros(n) if z is None else self._s0 * np.array(z, dtype=float)   # w = sigma0 z
        self._wl = np.zeros(n)
        self._brakes = np.zeros(n, dtype=bool)
        self.tripped = False
        self._build_linear()
        self._tau = np.zeros(n)
        self._sat = np.zeros(n, dtype=bool)
        self._ext_m = self._zero
        self._ext_l = self._zero
        self._fext_tau = self._zero
        self._cm = self._zero
        self._cl = self._zero
        # sensor streams: one child generator per sensor -> draw order fixed per stream
        s = self._seed if seed is None else int(seed)
        ss = np.random.SeedSequence(s)
        self._rng_imu, self._rng_cg, self._rng_psd = (np.random.default_rng(c) for c in ss.spawn(3))
        si = self.cfg.sensors
        self._bias6 = np.r_[si.imu.gyro_bias, si.imu.accel_bias]
        self._walk6 = np.r_[np.full(3, si.imu.gyro_bias_walk_std), np.full(3, si.imu.accel_bias_walk_std)]
        self._walk_on = bool(np.any(self._walk6 > 0))
        cg = si.compugauge
        self._cg_bias = (np.array(cg.bias) if cg.bias is not None
                         else self._rng_cg.uniform(-cg.bias_max, cg.bias_max, 3))
        self._cg_queue: deque = deque()
        self._cg_last = np.full(3, np.nan)
        self._cg_stamp = math.nan
        self._q_enc_prev = None
        self._meas: Optional[Measurement] = None
        if self.sensors_enabled:
            self._sense()
        return self._meas

    # -- state access -----------------------------------------------------------------------
    @property
    def state(self) -> FlexState:
        n = self.n
        x = self._x
        return FlexState(x[:n].copy(), x[2 * n:3 * n].copy(), x[n:2 * n].copy(), x[3 * n:4 * n].copy(),
                         self._w / self._s0, self._wl / self._s0)

    def set_state(self, s: FlexState):
        n = self.n
        self._x = np.concatenate([s.q_m, s.q_l, s.dq_m, s.dq_l, [1.0]]).astype(float)
        self._w = self._s0 * np.array(s.z, dtype=float)
        self._wl = self._s0 * np.array(s.z_l, dtype=float)
        if self.kind == "rigid":
            self._x[:n], self._x[2 * n:3 * n] = self.N * self._x[n:2 * n], self.N * self._x[3 * n:4 * n]
        self._x[2 * n:3 * n] *= self._free

    def set_brakes(self, mask):
        """Lock the motor shafts of joints where mask is True (dq_m = 0); load side stays compliant
        (rigid model: the joint is locked)."""
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.n,):
            raise ValueError(f"set_brakes: mask must have {self.n} entries")
        self._brakes = mask.copy()
        self._build_linear()
        n = self.n
        self._x[2 * n:3 * n] *= self._free
        if self.kind == "rigid":
            self._x[3 * n:4 * n] *= self._free

    def release_brakes(self):
        self.tripped = False
        self.set_brakes(np.zeros(self.n, dtype=bool))

    def gravity_hold_torque(self, q_l=None) -> np.ndarray:
        """Motor torque that holds the arm statically: G(q_l)/N."""
        q = self._x[self.n:2 * self.n] if q_l is None else np.asarray(q_l, float)
        return self.robot.G(q) / self.N

    # -- dynamics -----------------------------------------------------------------------------
    def _te_terms(self, x):
        n = self.n
        te = self.cfg.te
        ph = te.harmonic * x[:n] + te.phase
        q_t = te.amplitude * np.sin(ph)                                    # spec §4 law
        dq_t = te.amplitude * te.harmonic * x[2 * n:3 * n] * np.cos(ph)
        return self.KJ * q_t + self.DJ * dq_t

    def _f_flex(self, i):
        """Stage derivative at self._xs into K[i] (Eq. 2.24 with the §3.4 friction recipe)."""
        out, xs = self._K[i], self._xs
        np.dot(self._A, xs, out=out)
        kl = self._Kl[i]
        if self._te:
            ts = self._te_terms(xs)
            self._Km[i] += ts / (self.N * self.Mm) * self._free              # Eq. (2.27a) TE term
            kl -= ts
        if self._flc:
            kl -= self.Flc * np.tanh(self._xs_vl / self.cfg.friction_sign_epsilon)
        kl[:] = pin.aba(self._pm, self._pd, self._xs_ql, self._xs_vl, kl)

    def _f_lin(self, i):
        np.dot(self._A, self._xs, out=self._K[i])

    def _f_rigid(self, i):
        out = self._K[i]
        np.dot(self._A, self._xs, out=out)
        kl = self._Kl[i]
        if self._flc:
            kl -= self.Flc * np.tanh(self._xs_vl / self.cfg.friction_sign_epsilon)
        if self._brakes.any():
            dd = self._rigid_locked(self._xs_ql, self._xs_vl, kl)
        else:
            dd = pin.aba(self._pm, self._pd, self._xs_ql, self._xs_vl, kl)
        kl[:] = dd
        self._Kq[i][:] = self.N * self._xs_vl
        self._Km[i][:] = self.N * dd

    def _rigid_locked(self, q, dq, tau):
        f = ~self._brakes
        M = pin.crba(self._pm, self._pd, q)
        M = np.triu(M) + np.triu(M, 1).T
        h = pin.nonLinearEffects(self._pm, self._pd, q, dq)
        dd = np.zeros(self.n)
        if f.any():
            dd[f] = np.linalg.solve(M[np.ix_(f, f)], (tau - h)[f])
        return dd

    def _set_b(self, Fm, Fl):
        """Held (per sub-step) inputs in the last column of A: the per-step part (_cm, _cl) plus
        the bristle forces (motor Fm, load instance Fl)."""
        n, A = self.n, self._A
        if self.kind == "flexible":
            A[2 * n:3 * n, -1] = self._cm - self._mshare_f * Fm
            A[3 * n:4 * n, -1] = self._cl - self.r_l * Fl
        elif self.kind == "rigid":
            A[3 * n:4 * n, -1] = self._cl - self.N * Fm
        else:
            A[2 * n:3 * n, -1] = self._cm
            A[3 * n:4 * n, -1] = self._cl

    def _held_inputs(self):
        """Per-step parts of the input column (torque, d_fm, d_fl, J^T f_ext)."""
        if self.kind == "flexible":
            self._cm = (self._tau + self._ext_m) / self.Mm * self._free
            self._cl = self._ext_l - self._fext_tau
        elif self.kind == "rigid":
            self._cl = self.N * (self._tau + self._ext_m) + self._ext_l - self._fext_tau
        else:
            self._cm = (self._tau + self._ext_m) / self.Mm * self._free
            self._cl = (self._ext_l - self._fext_tau) / self._Mn

    def _bristle_cont(self, x):
        """Continuous-time sigma0 z + sigma1 zdot (motor and load instances) at state x."""
        n, fr = self.n, self._fr
        if not self._lugre:
            return 0.0, 0.0
        Fm = self._w
        if self._s1_on:
            Fm = Fm + self._s1 * lugre.z_dot(self._w / self._s0, x[2 * n:3 * n], fr)
        if self._load_lugre:
            Fl = self._wl
            if self._s1_on:
                Fl = Fl + self._s1 * lugre.z_dot(self._wl / self._s0, self.N * x[3 * n:4 * n], fr)
            return Fm, Fl
        return Fm, Fm

    def _zstep(self, w, v):
        """lugre.z_exact_step in w = sigma0 z with precomputed constants over one sub-step with v held
        (spec §3.6). Returns (w+, held bristle force sigma0 z+ + sigma1 (z+ - z)/h); the end-of-step
        z+ keeps the stick-phase bristle oscillation neutrally stable (a mid-step z would grow)."""
        g = self._Fc + self._dF * np.exp((v * v) * self._nivs2)            # Eq. (2.17b)
        wss = g * np.sign(v)                                                # sigma0 z_ss
        wn = wss + (w - wss) * np.exp(self._ns0h * np.abs(v) / g)           # exp(-a h)
        if self._s1_on:
            return wn, wn + self._s1s0h * (wn - w)
        return wn, wn

    def _apply_inputs(self, tau_m, f_ext, d_m, d_l):
        n = self.n
        tau = np.asarray(tau_m, dtype=float).reshape(-1)
        if tau.shape != (n,) or not np.isfinite(tau).all():
            raise ValueError(f"FlexibleArm: tau_m must be {n} finite values, got {tau_m!r}")
        tc = np.minimum(np.maximum(tau, self._tau_min), self._tau_max)      # F15 saturation
        self._sat = tc != tau
        if self._lag:
            self._tau = self._tau + self._cl_alpha * (tc - self._tau)       # F16 first-order lag
        else:
            self._tau = tc
        self._ext_m = self._zero if d_m is None else np.asarray(d_m, float).reshape(n)
        self._ext_l = self._zero if d_l is None else np.asarray(d_l, float).reshape(n)
        if f_ext is None:
            self._fext_tau = self._zero
        else:   # +J^T f_ext on the lhs of (2.24a); J held over the interval
            J = self.robot.jacobian(self._x[n:2 * n], "tcp")
            self._fext_tau = J.T @ np.asarray(f_ext, float).reshape(6)
        self._held_inputs()

    def step(self, tau_m, f_ext=None, d_m=None, d_l=None) -> Optional[Measurement]:
        """Advance one period dt with motor torque tau_m held (ZOH). d_m / d_l are external
        disturbance torques d_fm (motor side) / d_fl (load side); f_ext the TCP wrench (see module
        docstring). Returns the new Measurement (None when sensors are disabled)."""
        n = self.n
        self._apply_inputs(tau_m, f_ext, d_m, d_l)
        h = self._h
        Kb, xs, W, f, x = self._K, self._xs, self._W, self._f, self._x
        k0, k1, k2 = Kb[0], Kb[1], Kb[2]
        vm, vl = x[2 * n:3 * n], x[3 * n:4 * n]
        for _ in range(self.substeps):
            if self._lugre:
                self._w, Fm = self._zstep(self._w, vm)
                Fl = Fm
                if self._load_lugre:
                    self._wl, Fl = self._zstep(self._wl, self.N * vl)
                self._set_b(Fm, Fl)
            else:
                self._set_b(0.0, 0.0)
            xs[:] = x                                                      # RK4
            f(0)
            np.multiply(k0, 0.5 * h, out=xs)
            xs += x
            f(1)
            np.multiply(k1, 0.5 * h, out=xs)
            xs += x
            f(2)
            np.multiply(k2, h, out=xs)
            xs += x
            f(3)
            x += W @ Kb
        self.k += 1
        self.t = self.k * self.dt
        if self.cfg.limits.overspeed_trip and not self.tripped and \
                np.abs(x[2 * n:3 * n]).max() > self._trip_speed:
            self.tripped = True
            _LOG.warning("FlexibleArm: motor over-speed (> %.1f rad/s) at t=%.3f s: brakes engaged",
                         self._trip_speed, self.t)
            self.set_brakes(np.ones(n, dtype=bool))
        if self.sensors_enabled:
            self._sense()
        return self._meas

    def derivatives(self, state: Optional[FlexState] = None, tau_m=None, f_ext=None, d_m=None, d_l=None):
        """Continuous-time right-hand side at `state` (default: current), LuGre with the
        continuous zdot of (2.17a). Returns dict dq_m, dq_l, ddq_m, ddq_l, dz, dz_l (no limits/lag)."""
        n = self.n
        saved = (self._x.copy(), self._w.copy(), self._wl.copy(), self._tau, self._ext_m,
                 self._ext_l, self._fext_tau, self._cm, self._cl, self._A[:, -1].copy())
        try:
            if state is not None:
                self._x = np.concatenate([state.q_m, state.q_l, state.dq_m, state.dq_l, [1.0]]).astype(float)
                self._w, self._wl = self._s0 * np.array(state.z, float), self._s0 * np.array(state.z_l, float)
            self._tau = np.zeros(n) if tau_m is None else np.asarray(tau_m, float).reshape(n)
            self._ext_m = np.zeros(n) if d_m is None else np.asarray(d_m, float).reshape(n)
            self._ext_l = np.zeros(n) if d_l is None else np.asarray(d_l, float).reshape(n)
            self._fext_tau = (np.zeros(n) if f_ext is None else
                              self.robot.jacobian(self._x[n:2 * n]).T @ np.asarray(f_ext, float).reshape(6))
            self._held_inputs()
            Fm, Fl = self._bristle_cont(self._x)
            self._set_b(Fm, Fl)
            self._xs[:] = self._x
            self._f(4)
            out = self._K[4].copy()
            fr = self._fr
            if self._lugre:
                dz = lugre.z_dot(self._w / self._s0, self._x[2 * n:3 * n], fr)
                dzl = (lugre.z_dot(self._wl / self._s0, self.N * self._x[3 * n:4 * n], fr)
                       if self._load_lugre else np.zeros(n))
            else:
                dz, dzl = np.zeros(n), np.zeros(n)
            return {"dq_m": out[:n].copy(), "dq_l": out[n:2 * n].copy(), "ddq_m": out[2 * n:3 * n].copy(),
                    "ddq_l": out[3 * n:4 * n].copy(), "dz": dz, "dz_l": dzl}
        finally:
            (self._x, self._w, self._wl, self._tau, self._ext_m, self._ext_l, self._fext_tau, self._cm,
             self._cl, col) = saved
            self._A[:, -1] = col

    def energy(self) -> dict:
        """Mechanical energy: load kinetic + rotor kinetic + spring + gravity potential (J)."""
        n, x = self.n, self._x
        ql, dql, qm, dqm = x[n:2 * n], x[3 * n:4 * n], x[:n], x[2 * n:3 * n]
        ek = self.robot.kinetic_energy(ql, dql)
        em = 0.5 * float(np.sum(self.Mm * dqm ** 2))
        e = qm / self.N - ql
        if self._te:
            te = self.cfg.te
            e = e - te.amplitude * np.sin(te.harmonic * qm + te.phase)
        es = 0.5 * float(np.sum(self.KJ * e ** 2)) if self.kind == "flexible" else 0.0
        eg = self.robot.potential_energy(ql)
        return {"kinetic_load": ek, "kinetic_motor": em, "spring": es, "gravity": eg,
                "total": ek + em + es + eg}
