"""Motor-side disturbance rejection of seed ch. 7: DOB, ARC and the low-speed gate (spec 05 B.6, B.7,
B.12.3-B.12.5). ROS-free, vectorised over the n joints (n = 1 is the single joint).

Every law acts joint by joint on the simplified nominal model of Eq. (7.9)/(7.18),
``J_n ddq_m + D_n dq_m = tau_m + d_bar`` (motor side), with the residual disturbance
``d_l = d_bar + tau_nl`` left after the nonlinear feedforward (spec B.6/B.7). Signal names follow
spec 05 B.3: ``mu = tau_pid + tau_ln`` (PID + linear feedforward), ``tau_int`` the inner loop's
torque, ``tau_m = mu + tau_nl + tau_int``.

* ``LowSpeedGate``           g = clip((|dq_md| - v_off)/(v_on - v_off), 0, 1), B.12.5.
* ``QFilter``                Q(s) = (3 tau_s s + 1)/(tau_s s + 1)^3, Eq. (7.16), Tustin (scipy)
                             per joint, run as a vectorised direct-form-II-transposed recursion.
* ``DisturbanceObserver``    d_hat = Q(J_n dv/dt + D_n v - u), Eq. (7.35) with the one-sample
                             delayed Euler inverse of B.12.3; tau_int = -g d_hat.
* ``AdaptiveRobust``         p of Eq. (7.21), d_hat_l by the discrete projection of Eq. (7.26),
                             tau_int = g (-K_s p - d_hat_l), Eq. (7.23), B.12.4.
* ``DisturbanceRejection``   one of the two (or none) as the controller calls it each sample:
                             ``torque()`` before the saturation, ``commit()`` with the torque that
                             was actually applied.

Anti-windup (the brief's "every state"): the DOB's raw disturbance sample uses the applied torque
(B.12.3), so the Q-filter estimates the true disturbance whatever the saturation did. The ARC's
integral I of Eq. (7.21) integrates mu plus the saturation deficit (applied - commanded), so
J_n dp/dt = -K_s p + d_l - d_hat_l holds through saturation and d_hat_l is not driven by torque the
motor never produced (project choice beyond B.12.4, which integrates mu alone; ``antiwindup=False``
gives the literal law, and for the DOB the naive observer that sees the commanded torque). The
projection keeps d_hat_l in [d_min, d_max] (Remark 7.5). The PID's x_I has conditional integration
in the controller (baseline.BaselineController). After samples the loop did not see (the node's
safe torque on bad or stale input) ``resync()`` holds tau_int and restarts the one-sample relations.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from flexjoint_sim.lazy import LazyModule

optimize, signal = LazyModule("scipy.optimize"), LazyModule("scipy.signal")

REJECTIONS = ("none", "dob", "arc")
Q_BANDWIDTH_DEFINITIONS = ("minus3db", "inverse_tau")


@functools.cache
def _q_minus3db_x() -> float:
    """x = omega tau_s where |Q(j omega)|^2 = (1 + 9x^2)/(1 + x^2)^3 = 1/2 (spec B.6: 1.6425)."""
    return optimize.brentq(lambda x: (1 + 9 * x * x) / (1 + x * x) ** 3 - 0.5, 0.5, 5.0, xtol=1e-14)


def __getattr__(name):
    # Q_X_MINUS3DB on first use: brentq needs scipy.optimize, ~0.5 s of import for every CLI and node
    if name == "Q_X_MINUS3DB":
        return _q_minus3db_x()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def tau_s_rule(kp, ratio: float = 1.5, definition: str = "minus3db") -> np.ndarray:
    """Q time constants from the position-loop bandwidth omega_p = K_p (spec B.6 reconstruction):
    Q bandwidth = ratio * K_p; minus3db: tau_s = 1.6425/(ratio K_p), inverse_tau: 1/(ratio K_p)."""
    if definition not in Q_BANDWIDTH_DEFINITIONS:
        raise ValueError(f"q_bandwidth_definition must be one of {Q_BANDWIDTH_DEFINITIONS}, got {definition!r}")
    kp = np.asarray(kp, dtype=float)
    if not (ratio > 0 and np.all(kp > 0)):
        raise ValueError("tau_s rule needs q_bandwidth_ratio > 0 and kp > 0")
    x = _q_minus3db_x() if definition == "minus3db" else 1.0
    return x / (ratio * kp)


def arc_matched_gains(Jn, tau_s, damping: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(K_s, Gamma) of spec B.7's project choice: Gamma = J_n/(3 tau_s^2) matches the DOB's
    low-frequency asymptote |1 - Q| ~ 3 tau_s^2 w^2; K_s = 2 damping sqrt(J_n Gamma) (Remark 7.4)."""
    Jn, tau_s = np.asarray(Jn, float), np.asarray(tau_s, float)
    gamma = Jn / (3.0 * tau_s ** 2)
    return 2.0 * damping * np.sqrt(Jn * gamma), gamma


def arc_bounds(tau_ff, tau_max, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(d_min, d_max) of spec B.7: d_M = -d_m = min(0.5 max|tau_ff|, tau_max - max|tau_ff|),
    times `scale` (S7-4a uses 0.25). tau_ff: (samples, n) feedforward profile."""
    peak = np.max(np.abs(np.atleast_2d(np.asarray(tau_ff, float))), axis=0)
    dM = scale * np.minimum(0.5 * peak, np.asarray(tau_max, float) - peak)
    if np.any(dM <= 0):
        raise ValueError(f"ARC bounds: no torque headroom left (d_max = {dM.tolist()}); "
                         "the feedforward alone reaches the torque limit")
    return -dM, dM


def _vec(x, n: int, name: str, positive: bool = False, nonneg: bool = False,
         bound: bool = False) -> np.ndarray:
    a = np.broadcast_to(np.asarray(x, dtype=float), (n,)).copy()
    if np.any(np.isnan(a)) or (not bound and not np.all(np.isfinite(a))):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    if positive and not np.all(a > 0):
        raise ValueError(f"{name} must be > 0, got {a.tolist()}")
    if nonneg and not np.all(a >= 0):
        raise ValueError(f"{name} must be >= 0, got {a.tolist()}")
    return a


# ------------------------------------------------------------------------------------- gate
class LowSpeedGate:
    """B.12.5: per joint linear blend on the motor reference speed; v_off = v_on = 0 disables."""

    def __init__(self, v_off, v_on, n: int):
        self.v_off = _vec(v_off, n, "gate_v_off", nonneg=True)
        self.v_on = _vec(v_on, n, "gate_v_on", nonneg=True)
        off = (self.v_off == 0) & (self.v_on == 0)
        if np.any(~off & ~(self.v_on > self.v_off)):
            raise ValueError(f"gate needs v_on > v_off >= 0 per joint (or both 0): "
                             f"v_off {self.v_off.tolist()}, v_on {self.v_on.tolist()}")
        self._always = off
        # g = clip(|v| inv - v_off inv + c): a disabled joint has inv = 0, c = 1 (no branch per sample)
        self._inv = np.where(off, 0.0, 1.0 / np.where(off, 1.0, self.v_on - self.v_off))
        self._c = np.where(off, 1.0, -self.v_off * self._inv)

    def __call__(self, dq_md) -> np.ndarray:
        return np.minimum(np.maximum(np.abs(dq_md) * self._inv + self._c, 0.0), 1.0)


# --------------------------------------------------------------------------------- Q filter
def q_filter_tf(tau_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous Q(s) of Eq. (7.16): (num, den), highest power first."""
    t = float(tau_s)
    return np.array([3 * t, 1.0]), np.array([t ** 3, 3 * t ** 2, 3 * t, 1.0])


class QFilter:
    """Q(z) of B.12.3 per joint: scipy's bilinear (Tustin) transform of Eq. (7.16), Q(1) = 1.

    The per-sample recursion is the transposed direct form II of scipy.signal.lfilter, written
    over the joint axis so that one call filters all n joints (lfilter itself filters along time)."""

    def __init__(self, tau_s, Ts: float):
        self.tau_s = np.atleast_1d(np.asarray(tau_s, dtype=float))
        if not np.all(self.tau_s > 0):
            raise ValueError(f"tau_s must be > 0, got {self.tau_s.tolist()}")
        n = self.tau_s.size
        self.b = np.zeros((n, 4))
        self.a = np.zeros((n, 4))
        for i, t in enumerate(self.tau_s):
            bz, az = signal.bilinear(*q_filter_tf(t), fs=1.0 / Ts)
            self.b[i], self.a[i] = bz / az[0], az / az[0]
        self._zi = np.array([signal.lfilter_zi(self.b[i], self.a[i]) for i in range(n)])  # unit-step state
        # DF2T as one state space over all joints (state z_i in rows 3i..3i+2): two small mat-vecs per
        # sample instead of a dozen ufunc calls, z' = A z + B x, y = z[0::3] + b0 x
        self._A = np.zeros((3 * n, 3 * n))
        self._B = np.zeros((3 * n, n))
        for i in range(n):
            b, a, r = self.b[i], self.a[i], 3 * i
            self._A[r:r + 3, r] = -a[1:]
            self._A[r, r + 1] = self._A[r + 1, r + 2] = 1.0
            self._B[r:r + 3, i] = b[1:] - a[1:] * b[0]
        self._b0 = self.b[:, 0].copy()
        self.reset()

    @property
    def z(self) -> np.ndarray:
        """The 3 DF2T states per joint, (n, 3) (a copy; assign to replace them)."""
        return self._z.reshape(-1, 3).copy()

    @z.setter
    def z(self, value) -> None:
        self._z = np.asarray(value, dtype=float).reshape(-1).copy()

    def reset(self, y0=0.0) -> None:
        """Steady state for a constant input y0 (output y0 from the first sample)."""
        self.z = self._zi * np.broadcast_to(np.asarray(y0, float), (self.tau_s.size,))[:, None]

    def restart(self, mask, y0) -> None:
        """Steady state at y0 on the joints of `mask` only."""
        z = self.z
        z[mask] = self._zi[mask] * np.asarray(y0, float)[mask, None]
        self.z = z

    def __call__(self, x) -> np.ndarray:
        y = self._z[0::3] + self._b0 * x
        self._z = self._A @ self._z + self._B @ x
        return y


# ------------------------------------------------------------------------------------- DOB
class DisturbanceObserver:
    """B.12.3. States: Q-filter (3 per joint), v(k-1), u(k-1).

    ``estimate(v, run)`` updates d_hat on the joints where `run` is True and holds it elsewhere
    (gate_mode hold); v(k-1) and u(k-1) are kept current on every joint, so a joint that starts
    running again only needs its Q-filter restarted at the held d_hat (steady state)."""

    def __init__(self, Jn, Dn, tau_s, Ts: float):
        n = np.atleast_1d(np.asarray(Jn)).size
        self.Jn = _vec(Jn, n, "jn", positive=True)
        self.Dn = _vec(Dn, n, "dn", nonneg=True)
        self.Ts = float(Ts)
        self.q = QFilter(_vec(tau_s, n, "tau_s", positive=True), Ts)
        self.n = n
        self._JT = self.Jn / self.Ts
        self.reset()

    def reset(self, d0=0.0) -> None:
        self.q.reset(d0)
        self.d_hat = np.broadcast_to(np.asarray(d0, float), (self.n,)).copy()
        self.w = np.zeros(self.n)
        self._v_prev = None
        self._u_prev = None
        self._held = np.zeros(self.n, dtype=bool)

    def estimate(self, v, run=None) -> np.ndarray:
        """d_hat(k) from v(k) and the stored v(k-1), u(k-1) (first call: the initial d0)."""
        if self._v_prev is not None:
            self.w = self._JT * (v - self._v_prev) + self.Dn * self._v_prev - self._u_prev
            if run is None or run.all() and not self._held.any():
                self.d_hat = self.q(self.w)
            elif run.any():
                restart = run & self._held
                if restart.any():
                    self.q.restart(restart, self.d_hat)
                z0 = self.q.z
                y = self.q(self.w)
                self.q.z = np.where(run[:, None], self.q.z, z0)
                self.d_hat = np.where(run, y, self.d_hat)
                self._held = ~run
            else:
                self._held[:] = True
        self._v_prev = np.array(v, dtype=float)          # a copy: callers may reuse their buffer
        return self.d_hat

    def shift(self, delta, mask) -> None:
        """d_hat += delta on `mask` (bumpless hand-over), Q-filter restarted there."""
        self.d_hat = np.where(mask, self.d_hat + delta, self.d_hat)
        self.q.restart(mask, self.d_hat)

    def resync(self) -> None:
        """d_hat held; the next sample starts afresh (no w across a gap), Q-filter steady on d_hat."""
        self._v_prev = self._u_prev = None
        self.q.restart(np.ones(self.n, dtype=bool), self.d_hat)

    def commit(self, u_applied) -> None:
        """u(k) <- sat(tau_m(k)) - tau_nl(k): the torque the motor got, for w(k+1)."""
        self._u_prev = np.array(u_applied, dtype=float)


# ------------------------------------------------------------------------------------- ARC
class AdaptiveRobust:
    """B.12.4. States: I (integral of mu), d_hat_l; p(k) = v + D_n/J_n q_m - I/J_n.

    hold=False: tau_int = g (-K_s p - d_hat_l) (B.12.4); hold=True: tau_int = -g K_s p - d_hat_l,
    the frozen estimate stays applied while the gate is closed (gate_mode hold)."""

    def __init__(self, Jn, Dn, ks, gamma, d_min, d_max, Ts: float, antiwindup: bool = True,
                 hold: bool = False):
        n = np.atleast_1d(np.asarray(Jn)).size
        self.Jn = _vec(Jn, n, "jn", positive=True)
        self.Dn = _vec(Dn, n, "dn", nonneg=True)
        self.ks = _vec(ks, n, "ks", positive=True)
        self.gamma = _vec(gamma, n, "gamma", nonneg=True)
        self.d_min = _vec(d_min, n, "d_min", bound=True)
        self.d_max = _vec(d_max, n, "d_max", bound=True)
        if np.any(self.d_min > self.d_max):
            raise ValueError(f"ARC bounds need d_min <= d_max: {self.d_min.tolist()} / {self.d_max.tolist()}")
        self.Ts = float(Ts)
        if np.any(self.ks * self.Ts / self.Jn >= 1.0):
            raise ValueError("ARC: K_s T / J_n must be < 1 (B.12.4 failure mode), got "
                             f"{(self.ks * self.Ts / self.Jn).round(3).tolist()}")
        self.antiwindup, self.hold = bool(antiwindup), bool(hold)
        self.n = n
        self._DJ = self.Dn / self.Jn
        self.reset()

    def reset(self) -> None:
        self.I = None
        self._resync = False
        self.d_hat = np.clip(np.zeros(self.n), self.d_min, self.d_max)
        self.p = np.zeros(self.n)
        self._mu = np.zeros(self.n)
        self._tau_int = np.zeros(self.n)

    def step(self, q_m, v, mu, g) -> np.ndarray:
        """tau_int(k); updates d_hat_l by the projection on the way."""
        bump = self.Jn * v + self.Dn * q_m                  # I that makes p = 0 (bumpless start)
        if self.I is None:
            self.I = bump.copy()
        elif self._resync:                                  # I re-anchored: p continues from before the gap
            self.I = np.where(g <= 0.0, bump, bump - self.Jn * self.p)
        else:
            self.I = np.where(g <= 0.0, bump, self.I)       # gate closed: restart p from 0
        p = v + self._DJ * q_m - self.I / self.Jn
        self.p = p
        self._resync = False
        self.d_hat = np.minimum(np.maximum(self.d_hat + self.Ts * g * self.gamma * p, self.d_min), self.d_max)  # (7.26)
        self._mu = np.array(mu, dtype=float)
        self._tau_int = -g * self.ks * p - (1.0 if self.hold else g) * self.d_hat                 # (7.23)
        return self._tau_int

    def shift(self, delta, mask) -> np.ndarray:
        """d_hat_l += delta on `mask`, inside the bounds; returns the change actually made."""
        new = np.where(mask, np.clip(self.d_hat + delta, self.d_min, self.d_max), self.d_hat)
        done = new - self.d_hat
        self.d_hat = new
        return done

    def resync(self) -> None:
        """d_hat_l held; at the next sample I is re-anchored so that p continues from its last value
        (tau_int continuous), not integrated across samples the loop did not see."""
        self._resync = self.I is not None

    def commit(self, deficit) -> None:
        """I(k+1) = I(k) + T (mu(k) + applied - commanded); the literal law without the deficit."""
        self.I = self.I + self.Ts * (self._mu + deficit if self.antiwindup else self._mu)


# ------------------------------------------------------------------------- controller hook
GATE_MODES = ("fade", "hold")


@dataclass(frozen=True)
class RejectionConfig:
    """Parameters of B.12.3-B.12.5 (names as there). Arrays broadcast over the joints; None means
    the spec's rule: tau_s from q_bandwidth_ratio and K_p; K_s, Gamma matched to the DOB (B.7);
    bounds +-inf unless given (the runner applies B.7's feedforward rule); gate 0.01 N / 0.02 N.

    gate_mode fade (B.12.5 as written): tau_int = -g d_hat (DOB), g (-K_s p - d_hat_l) (ARC), so the
    inner loop fades out at every stop and the PID integrator takes the whole disturbance over.
    gate_mode hold (project choice): estimation and adaptation stop while the gate is closed but the
    last estimate stays applied; when the gate opens again the PID integral x_I is handed to the
    estimate (d_hat -= x_I, x_I = 0; ARC within its bounds), so the torque stays continuous and the
    two integral actions do not both hold the same disturbance (integrator_handover)."""

    rejection: str = "none"                 # none | dob | arc
    tau_s: tuple | None = None
    q_bandwidth_ratio: float = 1.5
    q_bandwidth_definition: str = "minus3db"
    damping: float = 1.0
    ks: tuple | None = None
    gamma: tuple | None = None
    d_min: tuple | None = None
    d_max: tuple | None = None
    gate_v_off: tuple | None = None         # motor side rad/s; None: 0.01 N
    gate_v_on: tuple | None = None          # None: 0.02 N
    gate_mode: str = "fade"                 # fade (B.12.5) | hold
    integrator_handover: bool = True        # gate_mode hold only
    antiwindup: bool = True
    bounds_from_plan: bool = False          # ARC: d_min, d_max by B.7's rule from each plan's tau_ff
    bound_scale: float = 1.0                # that rule's factor (S7-4a: 0.25)

    def __post_init__(self):
        if self.rejection not in REJECTIONS:
            raise ValueError(f"disturbance_rejection must be one of {REJECTIONS}, got {self.rejection!r}")
        if self.q_bandwidth_definition not in Q_BANDWIDTH_DEFINITIONS:
            raise ValueError(f"q_bandwidth_definition must be one of {Q_BANDWIDTH_DEFINITIONS}")
        if self.gate_mode not in GATE_MODES:
            raise ValueError(f"gate_mode must be one of {GATE_MODES}, got {self.gate_mode!r}")
        if not self.damping > 0:
            raise ValueError(f"damping must be > 0, got {self.damping}")
        if not (np.isfinite(self.bound_scale) and self.bound_scale > 0):
            raise ValueError(f"bound_scale must be finite and > 0, got {self.bound_scale}")
        if self.bounds_from_plan and (self.d_min is not None or self.d_max is not None):
            raise ValueError("ARC bounds are either given (d_min, d_max) or taken from the plan, not both")


class DisturbanceRejection:
    """The inner loop C_int of Fig. 7.4 for n joints, as the controller calls it each sample.

    ``x_I = begin(dq_md, x_I)``: gate g(k), hand-over at engagement (hold mode);
    ``tau_int = torque(q_m, v, mu)``: before the saturation;
    ``commit(tau_cmd, tau_applied, tau_nl)``: after it; ``resync()`` after samples it did not see.

    Exposes g, tau_int, d_hat, p (ARC) for diagnostics."""

    def __init__(self, cfg: RejectionConfig, Jn, Dn, kp, N, Ts: float):
        n = np.atleast_1d(np.asarray(Jn)).size
        self.cfg, self.n, self.Ts = cfg, n, float(Ts)
        self.kind = cfg.rejection
        self.hold = cfg.gate_mode == "hold"
        self.Jn = _vec(Jn, n, "jn", positive=True)
        self.Dn = _vec(Dn, n, "dn", nonneg=True)
        N = _vec(N, n, "N", positive=True)
        self.tau_s = (_vec(cfg.tau_s, n, "tau_s", positive=True) if cfg.tau_s is not None
                      else tau_s_rule(_vec(kp, n, "kp", positive=True), cfg.q_bandwidth_ratio,
                                      cfg.q_bandwidth_definition))
        ks, gamma = arc_matched_gains(self.Jn, self.tau_s, cfg.damping)
        self.ks = ks if cfg.ks is None else _vec(cfg.ks, n, "ks", positive=True)
        self.gamma = gamma if cfg.gamma is None else _vec(cfg.gamma, n, "gamma", nonneg=True)
        self.d_min = np.full(n, -np.inf) if cfg.d_min is None else _vec(cfg.d_min, n, "d_min", bound=True)
        self.d_max = np.full(n, np.inf) if cfg.d_max is None else _vec(cfg.d_max, n, "d_max", bound=True)
        self.gate = LowSpeedGate(0.01 * N if cfg.gate_v_off is None else cfg.gate_v_off,
                                 0.02 * N if cfg.gate_v_on is None else cfg.gate_v_on, n)
        self.core = None
        if self.kind == "dob":
            self.core = DisturbanceObserver(self.Jn, self.Dn, self.tau_s, Ts)
        elif self.kind == "arc":
            self.core = AdaptiveRobust(self.Jn, self.Dn, self.ks, self.gamma, self.d_min, self.d_max, Ts,
                                       cfg.antiwindup, self.hold)
        self.reset()

    def reset(self) -> None:
        if self.core is not None:
            self.core.reset()
        self.g = np.zeros(self.n)
        self._g_prev = np.zeros(self.n)
        self.tau_int = np.zeros(self.n)
        self.handovers = 0

    @property
    def d_hat(self) -> np.ndarray:
        return np.zeros(self.n) if self.core is None else self.core.d_hat

    @property
    def p(self) -> np.ndarray:
        return self.core.p if self.kind == "arc" else np.zeros(self.n)

    def set_bounds(self, d_min, d_max) -> None:
        """New ARC projection box (e.g. B.7's rule for a new plan); d_hat_l clipped into it."""
        lo, hi = _vec(d_min, self.n, "d_min", bound=True), _vec(d_max, self.n, "d_max", bound=True)
        if np.any(lo > hi):
            raise ValueError(f"ARC bounds need d_min <= d_max: {lo.tolist()} / {hi.tolist()}")
        self.d_min, self.d_max = lo, hi
        if self.kind == "arc":
            c = self.core
            c.d_min, c.d_max = lo, hi
            c.d_hat = np.clip(c.d_hat, lo, hi)

    def resync(self) -> None:
        """After samples this loop did not see (safe torque on bad or stale input): the estimate is
        kept, its one-sample relations restart at the next sample. DOB: no w from a v(k-1), u(k-1)
        across the gap, Q-filter at steady state on the held d_hat; ARC: I re-anchored so that p
        continues from its last value. Either way tau_int continues where it stopped."""
        if self.core is not None:
            self.core.resync()

    def begin(self, dq_md, x_I) -> np.ndarray:
        """Gate of this sample; x_I is the PID's integral torque (B.12.2 sign: tau_pid = K_v s + x_I).
        Returns it, handed over to the estimate where the gate just opened (hold mode)."""
        self._g_prev = self.g
        g = self.g = self.gate(dq_md)
        if not (self.hold and self.cfg.integrator_handover and self.core is not None):
            return x_I
        opened = (g > 0.0) & (self._g_prev <= 0.0)
        if not opened.any():
            return x_I
        self.handovers += int(opened.sum())
        if self.kind == "dob":
            self.core.shift(-x_I, opened)
            return np.where(opened, 0.0, x_I)
        return x_I + self.core.shift(-x_I, opened)

    def torque(self, q_m, v, mu) -> np.ndarray:
        g = self.g
        if self.kind == "dob":
            if self.hold:
                self.tau_int = -self.core.estimate(v, g > 0.0)
            else:
                self.tau_int = -g * self.core.estimate(v)
        elif self.kind == "arc":
            self.tau_int = self.core.step(q_m, v, mu, g)
        return self.tau_int

    def commit(self, tau_cmd, tau_applied, tau_nl) -> None:
        if self.kind == "dob":    # antiwindup=False: the naive DOB that sees the commanded torque
            self.core.commit((tau_applied if self.cfg.antiwindup else tau_cmd) - tau_nl)
        elif self.kind == "arc":
            self.core.commit(tau_applied - tau_cmd)

    def snapshot(self) -> dict:
        """Per-joint arrays for diagnostics / estimate topics."""
        return {"kind": self.kind, "gate": self.g.copy(), "tau_int": self.tau_int.copy(),
                "d_hat": self.d_hat.copy(), "p": self.p.copy()}
