"""Baseline flexible-joint tracking controller: F1/F2 feedforward + motor-side P-PI feedback.

Seed ch. 6 §6.2.3, Eqs. (6.7)-(6.9) (spec 05 §A.4, §A.11.1-A.11.3) and ch. 8 §8.2.2, Eq. (8.3)
(spec 06 §1.4). Joint-count generic: every quantity is a vector over joints, every law acts
joint by joint (the seed's decentralised structure).

Signal names (spec 06 §0.3): q_ld desired load trajectory (the *plan*), q_md = F1 q_ld motor
reference, tau_ln = F2 q_md linear feedforward, tau_fb = C(q_md - q_m), u = tau_ln + tau_fb + tau_nl
(tau_nl: the plan's per-sample torque feedforward, learned by the torque-update ILC).

The feedforward tables are computed once per plan, offline, before the run starts (seed §8.2.2:
"computed offline before iteration k starts"); the real-time step is a table lookup + PID.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from flexjoint_sim.model.lti import _EDGE, apply_rational
from flexjoint_sim.model.nominal import NominalJoints
from flexjoint_sim.model.twomass import FEEDFORWARD_MODES, feedforward_filters, rigid_equivalent

from .disturbance import DisturbanceRejection, RejectionConfig, arc_bounds
from .friction import FrictionConfig, JointFriction


@dataclass(frozen=True)
class PIDGains:
    """C(s) = (k_v + k_i/s)(s + k_p), Eq. (6.9); defaults are the seed's testbed gains (§6.4.2)."""

    kp: float = 30.0
    kv: float = 0.3
    ki: float = 1.0
    integrator_limit: float = 1.0  # N·m, spec 05 A.11.3 project choice


@dataclass
class PlanTables:
    """Per-sample reference and feedforward for one plan (rows = samples j, cols = joints), and the
    standstill values held after the plan's last point."""

    q_md: np.ndarray      # motor reference (motor side, rad)
    dq_md: np.ndarray     # its rate
    tau_ln: np.ndarray    # linear feedforward F2 q_md (N·m, motor side)
    tau_nl: np.ndarray    # plan's extra per-sample torque (N·m)
    hold_q_md: np.ndarray | None = None     # F1(0) q_ld(end): the final point at standstill
    hold_tau_ln: np.ndarray | None = None   # F2F1(0) q_ld(end): linear standstill torque
    hold_tau_nl: np.ndarray | None = None   # the plan's last torque row (gravity / friction hold)
    ramp_samples: int = 0                   # samples appended to bring a moving plan to rest

    @property
    def n_samples(self) -> int:
        return self.q_md.shape[0]


class PlanError(ValueError):
    """A plan that cannot be executed (wrong shape, non-finite, wrong sample time)."""


PLAN_END_MODES = ("ramp", "refuse")
# one default for the node and the in-process twin (they must agree to the bit): ILC plans end at
# ~1e-4 rad/s, which is rest; a plan cut mid-motion is far above it
PLAN_REST_VELOCITY = 1e-3   # rad/s load side
REST_WINDOW_S = 0.01    # at rest: |v_end| and REST_WINDOW_S·|a_end| within the tolerance


def plan_end_motion(q_ld: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """(velocity, acceleration) per joint at the plan's last point, by backward differences."""
    q = np.asarray(q_ld, dtype=float)
    q = q[:, None] if q.ndim == 1 else q
    v = (q[-1] - q[-2]) / Ts
    a = (q[-1] - 2.0 * q[-2] + q[-3]) / Ts ** 2
    return v, a


def _end_derivatives(q: np.ndarray, Ts: float, m: int = 8) -> np.ndarray:
    """(velocity, acceleration, jerk) per joint at the last point: a cubic fitted by least
    squares to the last m samples (m = all if fewer), differentiated there."""
    m = min(m, q.shape[0])
    t = (np.arange(m) - (m - 1)) * Ts                          # 0 at the last point
    deg = min(3, m - 1)
    V = np.vander(t, deg + 1, increasing=True)                 # 1, t, t^2, t^3
    c = np.linalg.lstsq(V, q[-m:], rcond=None)[0]
    out = np.zeros((3, q.shape[1]))
    for k in range(1, deg + 1):
        out[k - 1] = c[k] * np.prod(np.arange(1, k + 1))
    return out


def ramp_to_rest(q_ld: np.ndarray, tau_nl: np.ndarray, Ts: float, duration_s: float):
    """Append a smooth stop to a plan that ends moving (records end at rest: spec 06 §12.3).

    Per joint a degree-7 polynomial continues the last point's position and its velocity,
    acceleration and jerk (cubic fit over the last samples) and reaches zero velocity,
    acceleration, jerk and snap after ``duration_s`` (F2 differentiates up to four times); the
    torque feedforward holds its last row. Returns (q_ld, tau_nl, appended samples)."""
    q = np.asarray(q_ld, dtype=float)
    v0, a0, j0 = _end_derivatives(q, Ts)
    n = int(np.ceil(duration_s / Ts))
    T = n * Ts
    # q(t) = q0 + v0 t + a0 t^2/2 + j0 t^3/6 + sum_k c_k t^k (k = 4..7); derivatives 1..4 zero at T
    k = np.arange(4, 8)
    M = np.array([[np.prod(np.arange(kk - d + 1, kk + 1)) * T ** (kk - d) for kk in k] for d in (1, 2, 3, 4)])
    rhs = -np.vstack([v0 + a0 * T + j0 * T ** 2 / 2, a0 + j0 * T, j0, np.zeros_like(v0)])
    c = np.linalg.solve(M, rhs)                                  # (4, joints)
    t = (np.arange(1, n + 1) * Ts)[:, None]
    ext = q[-1] + v0 * t + a0 * t ** 2 / 2 + j0 * t ** 3 / 6 + sum(c[i] * t ** kk for i, kk in enumerate(k))
    return np.vstack([q, ext]), np.vstack([tau_nl, np.repeat(tau_nl[-1:], n, axis=0)]), n


def _settle_samples(den: np.ndarray, Ts: float) -> int:
    """Samples after which the causal part 1/den of a feedforward filter has settled (20 time
    constants), plus the centred differences' reach: how far a plan's end hold is padded."""
    roots = np.roots(den) if np.size(den) > 1 else np.array([])
    re = np.abs(np.real(roots))
    re = re[re > 0]
    tau = float(1.0 / re.min()) if re.size else 0.0
    return 2 * _EDGE + int(np.ceil(20.0 * tau / Ts))


def _static_gain(num, den) -> float:
    """L(0) of num/den: the filter's standstill value."""
    num, den = np.atleast_1d(num), np.atleast_1d(den)
    if den[-1] == 0.0:
        raise PlanError("a feedforward filter with a pole at s = 0 has no standstill value")
    return float(num[-1] / den[-1])


def plan_tables(nom: NominalJoints, q_ld: np.ndarray, Ts: float, mode: str = "exact",
                tau_nl: np.ndarray | None = None, end: str = "ramp", rest_velocity: float = PLAN_REST_VELOCITY,
                ramp_s: float = 0.2) -> PlanTables:
    """Offline F1/F2 evaluation of a sampled load-side plan q_ld (shape (Ns, n)).

    The filters run over the plan continued by its final point held at rest until they have
    settled, so its last rows carry no edge artefact (the improper parts' centred differences
    would otherwise see an edge replicate of a causal state that is still moving). After the plan
    the controller holds the standstill values F1(0) q_end and F2F1(0) q_end plus the plan's last
    torque row. ``end``: a plan whose last point is not at rest (|v| or REST_WINDOW_S·|a| above
    ``rest_velocity``, rad/s) is ramped to rest over ``ramp_s`` ('ramp') or refused ('refuse').
    """
    q_ld = np.asarray(q_ld, dtype=float)
    if q_ld.ndim == 1:
        q_ld = q_ld[:, None]
    if q_ld.ndim != 2 or q_ld.shape[1] != nom.n:
        raise PlanError(f"plan has shape {q_ld.shape}, expected (samples, {nom.n})")
    if q_ld.shape[0] < 5:
        raise PlanError(f"plan has {q_ld.shape[0]} samples; at least 5 are needed")
    if not np.all(np.isfinite(q_ld)):
        raise PlanError("plan contains non-finite positions")
    if end not in PLAN_END_MODES:
        raise ValueError(f"plan end mode must be one of {PLAN_END_MODES}, got {end!r}")
    if tau_nl is None:
        tau_nl = np.zeros_like(q_ld)
    tau_nl = np.asarray(tau_nl, dtype=float).reshape(q_ld.shape)
    if not np.all(np.isfinite(tau_nl)):
        raise PlanError("plan contains non-finite torque feedforward")
    v_end, a_end = plan_end_motion(q_ld, Ts)
    moving = np.maximum(np.abs(v_end), REST_WINDOW_S * np.abs(a_end)) > rest_velocity
    n_ramp = 0
    if np.any(moving):
        if end == "refuse":
            i = int(np.argmax(moving))
            raise PlanError(f"plan does not end at rest (joint {i}: {v_end[i]:.4g} rad/s, {a_end[i]:.4g} rad/s^2 "
                            f"at its last point, tolerance {rest_velocity:g} rad/s); plan_end:=ramp would "
                            "bring it to rest")
        q_ld, tau_nl, n_ramp = ramp_to_rest(q_ld, tau_nl, Ts, ramp_s)
    Ns = q_ld.shape[0]
    q_md = np.empty_like(q_ld)
    dq_md = np.empty_like(q_ld)
    tau_ln = np.empty_like(q_ld)
    hold_q, hold_tau = np.empty(nom.n), np.empty(nom.n)
    for i in range(nom.n):
        (b1, a1), (b2, a2) = feedforward_filters(nom, i, mode)
        x = np.concatenate([q_ld[:, i], np.full(max(_settle_samples(a1, Ts), _settle_samples(a2, Ts)), q_ld[-1, i])])
        q_md[:, i] = apply_rational(b1, a1, x, Ts)[:Ns]
        dq_md[:, i] = apply_rational(np.polymul(b1, [1.0, 0.0]), a1, x, Ts)[:Ns]
        tau_ln[:, i] = apply_rational(b2, a2, x, Ts)[:Ns]
        hold_q[i] = _static_gain(b1, a1) * q_ld[-1, i]
        hold_tau[i] = _static_gain(b2, a2) * q_ld[-1, i]
    return PlanTables(q_md, dq_md, tau_ln, tau_nl, hold_q, hold_tau, tau_nl[-1].copy(), n_ramp)


@dataclass
class ControlOutput:
    u: np.ndarray          # saturated total torque command
    q_md: np.ndarray
    dq_md: np.ndarray
    tau_ln: np.ndarray
    tau_fb: np.ndarray
    tau_nl: np.ndarray
    saturated: np.ndarray  # bool per joint
    F_hat: np.ndarray | None = None    # friction estimate in u_ff (Eq. 6.7); None without compensation
    f_l_hat: np.ndarray | None = None  # load-friction estimate injected into q_md (Eq. 6.8, hybrid)
    tau_int: np.ndarray | None = None  # DOB / ARC torque (seed ch. 7, Fig. 7.4); None without


@dataclass
class BaselineController:
    """F1/F2 + P-PI controller over a precomputed plan (spec 05 A.11 order of operations).

    ``friction`` (a FrictionConfig, seed ch. 6) adds a friction compensator per joint: its torque
    F_hat (+ J_m ddx1 of the injection) and reference injection x1, x2 are added per sample to
    the plan's offline tables (see flexjoint_control.friction). None or 'none' = No-Comp, the
    unchanged baseline.
    """

    nominal: NominalJoints
    gains: PIDGains = field(default_factory=PIDGains)
    Ts: float = 1e-3
    torque_limit: np.ndarray | float = 5.0
    feedforward: str = "exact"
    friction: FrictionConfig | None = None
    plan_end: str = "ramp"            # a plan not ending at rest: ramp | refuse (plan_tables)
    plan_rest_velocity: float = PLAN_REST_VELOCITY  # rad/s load side: the at-rest tolerance
    plan_ramp_s: float = 0.2          # s: duration of the ramp to rest
    rejection: RejectionConfig | None = None

    def __post_init__(self):
        if self.feedforward not in FEEDFORWARD_MODES:
            raise ValueError(f"feedforward must be one of {FEEDFORWARD_MODES}")
        n = self.nominal.n
        self.torque_limit = np.broadcast_to(np.asarray(self.torque_limit, dtype=float), (n,)).copy()
        self.tables: PlanTables | None = None
        self.q_ld: np.ndarray | None = None
        self.x_I = np.zeros(n)
        self._hold_q: np.ndarray | None = None
        self.fr: list[JointFriction] | None = None
        if self.friction is not None and self.friction.compensation != "none":
            nm = self.nominal
            self.fr = [JointFriction(self.friction, nm.N[i], nm.kj[i], nm.Jm[i], self.Ts) for i in range(n)]
        self.dr: DisturbanceRejection | None = None
        if self.rejection is not None and self.rejection.rejection != "none":
            if self.fr is not None:
                raise ValueError("friction compensation and DOB/ARC are not combined (the inner loop would "
                                 "estimate the friction the compensator already cancels)")
            Jn, Dn = rigid_equivalent(self.nominal)           # Eq. (7.10), home-posture nominal
            self.dr = DisturbanceRejection(self.rejection, Jn, Dn, self.gains.kp, self.nominal.N, self.Ts)

    # -- plan handling -------------------------------------------------------------------
    def load_plan(self, q_ld: np.ndarray, tau_nl: np.ndarray | None = None) -> PlanTables:
        tables = plan_tables(self.nominal, q_ld, self.Ts, self.feedforward, tau_nl, self.plan_end,
                             self.plan_rest_velocity, self.plan_ramp_s)
        self._plan_bounds(tables)                # may refuse the plan: nothing replaced before this
        self.tables = tables
        q = np.asarray(q_ld, dtype=float)
        self.q_ld = q[:, None].copy() if q.ndim == 1 else q.copy()
        if self.fr is not None:
            for c in self.fr:
                c.allocate(self.tables.n_samples)
        return self.tables

    def load_tables(self, tables: PlanTables) -> PlanTables:
        """Precomputed reference and feedforward (e.g. seed ch. 7's F1/F2, Eqs. 7.11-7.13)."""
        n = self.nominal.n
        arrays = (tables.q_md, tables.dq_md, tables.tau_ln, tables.tau_nl)
        if any(np.shape(a) != (tables.n_samples, n) or not np.all(np.isfinite(a)) for a in arrays):
            raise PlanError(f"tables must be finite arrays of shape (samples, {n})")
        if self.fr is not None:
            raise PlanError("friction compensation needs the load-side plan (load_plan)")
        if tables.hold_q_md is None:             # standstill after the last row: that row, at rest
            tables = replace(tables, hold_q_md=tables.q_md[-1].copy(), hold_tau_ln=tables.tau_ln[-1].copy(),
                             hold_tau_nl=tables.tau_nl[-1].copy())
        self._plan_bounds(tables)
        self.tables, self.q_ld = tables, None
        return tables

    def _plan_bounds(self, tables: PlanTables) -> None:
        """ARC bounds from this plan's feedforward tau_ff = tau_ln + tau_nl (spec 05 B.7 rule) when
        the rejection config asks for them (bounds_from_plan); a plan without headroom is refused."""
        dr = self.dr
        if dr is None or dr.kind != "arc" or not dr.cfg.bounds_from_plan:
            return
        try:
            dr.set_bounds(*arc_bounds(tables.tau_ln + tables.tau_nl, self.torque_limit, dr.cfg.bound_scale))
        except ValueError as e:
            raise PlanError(str(e)) from None

    def reset(self) -> None:
        """New execution: clear the PI integrator (seed: every iteration starts identically).
        Friction compensators: observer states and injection restart, adapted parameters stay."""
        self.x_I[:] = 0.0
        self._hold_q = None
        if self.fr is not None:
            for c in self.fr:
                c.reset()
        if self.dr is not None:
            self.dr.reset()

    def reset_adaptation(self) -> None:
        """Friction compensators back to their initial estimates (K_hat(0), r_l(0), state q0)."""
        self.reset()
        if self.fr is not None:
            for c in self.fr:
                c.reset_adaptation()

    # -- real-time step ------------------------------------------------------------------
    def step(self, j: int | None, th_m: np.ndarray, dth_m: np.ndarray) -> ControlOutput:
        """Torque for plan sample j; after the plan's last point the standstill values of its
        final point (PlanTables.hold_*); j=None holds the current position."""
        n = self.nominal.n
        fr = self.fr
        in_plan = not (j is None or self.tables is None)
        if not in_plan:
            if self._hold_q is None:
                self._hold_q = np.array(th_m, dtype=float)
            q_md, dq_md, tau_ln, tau_nl = self._hold_q, np.zeros(n), np.zeros(n), np.zeros(n)
        else:
            tb = self.tables
            jj = max(int(j), 0)
            if jj < tb.n_samples:
                q_md, dq_md, tau_ln, tau_nl = tb.q_md[jj], tb.dq_md[jj], tb.tau_ln[jj], tb.tau_nl[jj]
            else:                    # after the plan: its final point at standstill
                q_md, dq_md, tau_ln, tau_nl = tb.hold_q_md, np.zeros(n), tb.hold_tau_ln, tb.hold_tau_nl
        F_hat = f_l = None
        if fr is not None:
            F_hat, f_l = np.zeros(n), np.zeros(n)
            if in_plan:
                # per-sample friction terms on top of the offline tables (Eqs. 6.7, 6.8)
                x1, x2, tau_c = np.zeros(n), np.zeros(n), np.zeros(n)
                for i, c in enumerate(fr):
                    x1[i], x2[i] = c.reference()
                    F, ddx1, f_l[i] = c.estimate(float(dth_m[i]), float(dq_md[i] + x2[i]))
                    F_hat[i] = F
                    tau_c[i] = F + c.Jm * ddx1
                q_md, dq_md = q_md + x1, dq_md + x2
                tau_ln = tau_ln + tau_c
        g = self.gains
        if self.dr is not None:                 # gate of this sample, hand-over of x_I (hold mode);
            self.x_I = -self.dr.begin(dq_md, -self.x_I)   # the PID's integral torque is -x_I here
        e_m = th_m - q_md                      # measured minus desired (spec 05 §0.2)
        de_m = dth_m - dq_md
        s_m = de_m + g.kp * e_m
        x_I_new = np.clip(self.x_I + self.Ts * g.ki * s_m, -g.integrator_limit, g.integrator_limit)
        tau_fb = -(g.kv * s_m + x_I_new)
        tau_int = None
        if self.dr is not None:                 # C_int of Fig. 7.4 on mu = tau_pid + tau_ln (B.12)
            tau_int = self.dr.torque(th_m, dth_m, tau_ln + tau_fb)
            u_raw = tau_ln + tau_nl + tau_fb + tau_int
        else:
            u_raw = tau_ln + tau_nl + tau_fb
        sat = np.abs(u_raw) > self.torque_limit
        # conditional integration (A.11): freeze the integrator where it pushes into saturation
        pushing = sat & (np.sign(-s_m) == np.sign(u_raw))
        self.x_I = np.where(pushing, self.x_I, x_I_new)
        u = np.clip(u_raw, -self.torque_limit, self.torque_limit)
        if self.dr is not None:
            self.dr.commit(u_raw, u, tau_nl)
        if fr is not None and in_plan:
            for i, c in enumerate(fr):
                block = float(np.sign(u_raw[i])) if sat[i] else 0.0
                c.update(int(j), float(dth_m[i]), float(dq_md[i]), float(e_m[i]), float(de_m[i]), block, bool(sat[i]))
        return ControlOutput(u, np.asarray(q_md), np.asarray(dq_md), np.asarray(tau_ln), tau_fb,
                             np.asarray(tau_nl), sat, F_hat, f_l, tau_int)

    def load_update(self, j: int, theta_l_hat) -> bool:
        """Hybrid r_l law (Eq. 6.24) for plan sample j once the load-angle estimate of that sample
        is known (in-controller KKF: right after step j; an estimator topic: whenever it arrives)."""
        if self.fr is None or self.q_ld is None or not 0 <= int(j) < self.q_ld.shape[0]:
            return False
        th = np.atleast_1d(np.asarray(theta_l_hat, dtype=float))
        done = False
        for i, c in enumerate(self.fr):
            done |= c.load_update(int(j), float(th[i]), float(self.q_ld[int(j), i]))
        return done

    def rejection_snapshot(self) -> dict | None:
        """DOB / ARC state per joint (gate, tau_int, d_hat, p), None without (for publishing)."""
        return None if self.dr is None else self.dr.snapshot()

    def friction_snapshot(self) -> list[dict]:
        """Per joint: F_hat, f_l_hat, K_hat, z_hat, r_l_hat, supervisor state ... (for publishing)."""
        return [] if self.fr is None else [c.snapshot() for c in self.fr]

    def safe_torque(self) -> np.ndarray:
        """Torque commanded when inputs are bad or stale (DESIGN principle 7)."""
        return np.zeros(self.nominal.n)


@lru_cache(maxsize=4)
def closed_loop_impulse(nom_key: tuple, gains: PIDGains, Ts: float, n: int) -> np.ndarray:
    """Impulse response tau_nl -> q_l over n samples of the nominal discrete closed loop of joint
    nom_key = (N, Jm, Jl, kj, dj, dm, dl): ZOH plant + this controller's Euler P-PI. The first
    column of the lifted G of the ILC's NormOpt(L) (cached: one per nominal model and length)."""
    from scipy import signal

    from flexjoint_sim.model.twomass import state_space
    nom = NominalJoints(*[np.array([v]) for v in nom_key])
    A, B = state_space(nom, 0)
    Ad, Bd, *_ = signal.cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), Ts, method="zoh")
    c = BaselineController(nom, gains, Ts, torque_limit=1e9)
    c.load_plan(np.zeros((n, 1)))
    c.reset()
    x, th_prev, amp = np.zeros(4), 0.0, 1e-3
    g = np.zeros(n)
    for j in range(n):
        g[j] = x[2]
        dth = (x[0] - th_prev) / Ts if j else 0.0
        th_prev = x[0]
        u = c.step(j, np.array([x[0]]), np.array([dth])).u[0] + (amp if j == 0 else 0.0)
        x = Ad @ x + Bd[:, 0] * u
    return g / amp
