"""Adaptive friction compensation of the single-joint testbed (seed ch. 6; spec 05 Part A).

ROS-free, per-joint scalar cores (plain floats and ``math``: the real-time step must stay cheap):

* ``NominalLuGre``       the modified LuGre model with the fixed nominal micro-stiffness beta0,
                         Eqs. (6.4)-(6.6), and the exact (exponential) bristle step of A.11;
* ``NoComp``, ``CoulombFF`` (FF-C), ``FeedbackAdaptive`` (FB-A, Eqs. 6.13-6.14),
  ``FeedforwardAdaptive`` (FF-A, Eq. 6.22): motor-side observers producing F_hat;
* ``LoadSideAdaptation`` f_l_hat = r_l_hat F_hat with the r_l law, Eqs. (6.23)-(6.24);
* ``InjectionFilter``    smooth reference injection Delta = N/k_j w_l f_l_hat (A.11.1);
* ``HybridSupervisor``   q0/q1 switching on the execution norms, Eq. (6.25), Fig. 6.2 (A.7, A.11.9);
* ``JointFriction``      one joint's complete compensator as the controller calls it each sample;
* ``FrictionConfig``     every parameter (names from spec 05 A.11), defaults = the spec's experiment
                         settings and project choices; ``FrictionConfig.literal_seed()`` switches the
                         project-choice deviations off (adaptation gate 0, literal hybrid rule).

Sign convention (spec 05 §0.2): e_m = th_m - th_md, p_m = de_m + k_s e_m (Eq. 6.10).

How the per-sample terms enter the offline F1/F2 tables (baseline.PlanTables): the friction-free
part of Eqs. (6.7)/(6.8) is the plan's table; per sample the compensator adds
    th_md(k)  = table q_md(j)  + x1(k)         (Eq. 6.8 injection N/k_j f_l_hat, filtered)
    dth_md(k) = table dq_md(j) + x2(k)
    u_ff(k)   = table tau_ln(j) + J_m ddx1(k) + F_hat(k)   (Eq. 6.7)
so No-Comp is exactly the baseline controller.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

COMPENSATORS = ("none", "ff_coulomb", "fb_adaptive", "ff_adaptive", "hybrid")
LABELS = {"none": "No-Comp", "ff_coulomb": "FF-C", "fb_adaptive": "FB-A", "ff_adaptive": "FF-A",
          "hybrid": "Hybrid"}
HYBRID_RULES = ("refined", "literal")
MOTOR_STAGES = ("ff_adaptive", "fb_adaptive")
Q0, Q1 = 0, 1


@dataclass(frozen=True)
class FrictionConfig:
    """Parameters of spec 05 A.11 (names as there). Units motor side unless stated."""

    compensation: str = "none"            # none | ff_coulomb | fb_adaptive | ff_adaptive | hybrid
    # modified LuGre, A.2 (g(.) parameters fixed at the identified Table B.2 values)
    beta0: float = 40.0                   # N·m/rad, nominal micro-stiffness (Reconstructed, A.2)
    fc_nominal: float = 0.1004            # N·m
    fs_nominal: float = 0.1075            # N·m
    vs_nominal: float = 3.951             # rad/s
    g_floor: float = 1e-9                 # N·m, floor of g(v) (A.11)
    # FF-C, A.5.2 / A.11.5
    ffc_level: float = 0.0502             # N·m = 0.5 F_c (Reconstructed)
    sgn_alpha: float = 200.0              # s/rad, smooth sign (project choice)
    # FB-A / FF-A, A.5.3-A.5.5 / A.11.6-A.11.7, experiment values of A.8
    k_init: tuple = (5.57e-4, 20.0, 0.0)  # K_hat(0) = half of the identified [s1+s2, s0, b0 s1]
    gamma: tuple = (0.001, 50000.0, 0.0, 0.01, 0.001)   # [g0, g1, g2, g3, g4]
    ks: float = 31.79                     # 1/s, sliding-variable gain (Reconstructed from Eq. 6.16)
    k_bounds: tuple = ((0.0, 1e-2), (0.0, 400.0), (0.0, 1.0))   # box projection Pi_K (project choice)
    adapt_min_ref_speed: float = 0.5      # rad/s motor side; adaptation gate a(k) (project choice, 0 = seed)
    z_limit_factor: float = 4.0           # |z_hat| <= factor F_s/beta0 (guard, project choice; 0 = off)
    friction_limit: float = 1.0           # |F_hat| clamp, N·m (guard, project choice; 0 = off)
    # load side, A.6 / A.11.8
    gamma_rl: float = 6e6                 # (N·m·rad·s)^-1 (project choice)
    rl_init: float | None = None          # None: 1.0 N (Reconstructed, A.8)
    rl_bounds: tuple | None = None        # None: [0, N] (project choice)
    # hybrid, A.7 / A.11.1 / A.11.9
    delta_low: float = 0.95
    delta_high: float = 1.05
    hybrid_rule: str = "refined"          # refined (project choice) | literal (A.7 exactly)
    motor_stage: str = "ff_adaptive"      # ff_adaptive (Reconstructed) | fb_adaptive
    execution_length_s: float = 9.0       # length of one repeated execution (SJ-1)
    injection_filter_hz: float = 20.0     # 0: unfiltered injection (literal Eq. 6.8, no derivative terms)
    injection_ramp_s: float = 0.5         # 0: step engagement

    def __post_init__(self):
        if self.compensation not in COMPENSATORS:
            raise ValueError(f"friction_compensation must be one of {COMPENSATORS}, got {self.compensation!r}")
        if self.hybrid_rule not in HYBRID_RULES:
            raise ValueError(f"hybrid_rule must be one of {HYBRID_RULES}, got {self.hybrid_rule!r}")
        if self.motor_stage not in MOTOR_STAGES:
            raise ValueError(f"motor_stage must be one of {MOTOR_STAGES}, got {self.motor_stage!r}")
        if not (self.fs_nominal >= self.fc_nominal > 0 and self.vs_nominal > 0 and self.beta0 > 0):
            raise ValueError("need F_s >= F_c > 0, v_s > 0 and beta0 > 0 (Property 6.1)")
        if len(self.k_init) != 3 or len(self.gamma) != 5 or len(self.k_bounds) != 3:
            raise ValueError("k_init needs 3 entries, gamma 5, k_bounds 3 (lo, hi) pairs")
        if any(g < 0 for g in self.gamma) or self.gamma_rl < 0 or self.ks <= 0:
            raise ValueError("adaptation gains must be >= 0 and ks > 0")
        for lo, hi in self.k_bounds:
            if not lo <= hi:
                raise ValueError(f"k_bounds entry ({lo}, {hi}) has lo > hi")
        if not 0 < self.delta_low < 1 < self.delta_high:
            raise ValueError("need 0 < delta_low < 1 < delta_high")
        if self.execution_length_s <= 0 or self.injection_filter_hz < 0 or self.injection_ramp_s < 0:
            raise ValueError("execution_length_s must be > 0, injection_filter_hz and injection_ramp_s >= 0")

    @classmethod
    def literal_seed(cls, **kw) -> "FrictionConfig":
        """The seed's laws as printed: no adaptation gate, literal hybrid rule (S6-xL of spec C.2)."""
        return cls(**{"adapt_min_ref_speed": 0.0, "hybrid_rule": "literal", **kw})

    def with_(self, **kw) -> "FrictionConfig":
        return replace(self, **kw)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def field_names(cls) -> tuple:
        return tuple(f.name for f in fields(cls))


# ------------------------------------------------------------------------------------------ LuGre
def smooth_sign(x: float, alpha: float) -> float:
    """sgn_hat(x) = (2/pi) arctan(alpha x), Eq. (7.12) / A.11."""
    return 0.6366197723675814 * math.atan(alpha * x)


def phi(lam: float, T: float) -> float:
    """phi(lambda) = (1 - e^{-lambda T})/lambda, -> T as lambda -> 0 (A.11)."""
    lt = lam * T
    if lt < 1e-6:
        return T * (1.0 - 0.5 * lt)
    return -math.expm1(-lt) / lam


class NominalLuGre:
    """Modified LuGre model with fixed beta0 (Eqs. 6.4-6.5); g with nominal F_c, F_s, v_s."""

    def __init__(self, beta0: float, Fc: float, Fs: float, vs: float, g_floor: float = 1e-9):
        if not (Fs >= Fc > 0 and vs > 0 and beta0 > 0):
            raise ValueError("need F_s >= F_c > 0, v_s > 0, beta0 > 0 (Property 6.1)")
        self.beta0, self.Fc, self.dF, self.ivs, self.floor = beta0, Fc, Fs - Fc, 1.0 / vs, g_floor
        self.Fs = Fs

    def g(self, v: float) -> float:
        """Eq. (6.4b) with a floor (A.11)."""
        x = v * self.ivs
        gv = self.Fc + self.dF * math.exp(-x * x)
        return gv if gv > self.floor else self.floor

    def step(self, x: float, w: float, v: float, T: float) -> float:
        """Exact step of dx/dt = w - beta0 |v|/g(v) x over T with v, w held (A.11)."""
        lam = self.beta0 * abs(v) / self.g(v)
        return math.exp(-lam * T) * x + phi(lam, T) * w

    def z_bound(self) -> float:
        """Property 6.1: |z| <= F_s/beta0 when z(0) = 0."""
        return self.Fs / self.beta0

    def static_friction(self, v: float, sigma0: float, sigma2: float) -> float:
        """Steady-sliding friction, Eq. (6.6) (Remark 6.2, reconstructed)."""
        s = (v > 0) - (v < 0)
        return sigma0 / self.beta0 * self.g(v) * s + sigma2 * v


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


# --------------------------------------------------------------------------- motor-side stages
class NoComp:
    """A.5.1 / A.11.4: F_hat = 0."""

    name = "none"
    adaptive = False

    def __init__(self, cfg: FrictionConfig, lugre: NominalLuGre, Ts: float):
        self.cfg, self.lugre, self.Ts = cfg, lugre, Ts
        self.K = [0.0, 0.0, 0.0]
        self.z0 = self.z1 = 0.0
        self.F = 0.0

    def reset(self) -> None:
        """Observer (bristle) states to rest; adapted parameters are kept."""
        self.z0 = self.z1 = 0.0

    def reset_adaptation(self) -> None:
        self.reset()

    def estimate(self, v: float, vd: float) -> float:
        self.F = 0.0
        return 0.0

    def update(self, v: float, vd: float, p_m: float, adapt: bool, block: float) -> None:
        pass


class CoulombFF(NoComp):
    """FF-C, A.5.2 / A.11.5: F_hat = F_c_hat sgn_hat(dth_md). Not adapted."""

    name = "ff_coulomb"

    def estimate(self, v: float, vd: float) -> float:
        self.F = self.cfg.ffc_level * smooth_sign(vd, self.cfg.sgn_alpha)
        return self.F


class _Adaptive(NoComp):
    adaptive = True

    def __init__(self, cfg, lugre, Ts):
        super().__init__(cfg, lugre, Ts)
        self.gamma = tuple(float(g) for g in cfg.gamma)
        self.kb = tuple((float(lo), float(hi)) for lo, hi in cfg.k_bounds)
        zf = cfg.z_limit_factor
        self.z_lim = zf * lugre.z_bound() if zf > 0 else math.inf
        self.F_lim = cfg.friction_limit if cfg.friction_limit > 0 else math.inf
        self.frozen = False
        self._phi = (0.0, 0.0, 0.0)
        self._r = 0.0          # |v|/g(v) of the regressor's velocity
        self.reset_adaptation()

    def reset_adaptation(self) -> None:
        self.K = [_clip(float(k), lo, hi) for k, (lo, hi) in zip(self.cfg.k_init, self.kb)]
        self.frozen = False
        self.reset()

    def _finish(self, phi3) -> float:
        self._phi = phi3
        K = self.K
        F = K[0] * phi3[0] + K[1] * phi3[1] + K[2] * phi3[2]
        self.F = _clip(F, -self.F_lim, self.F_lim)
        return self.F

    def _adapt_K(self, p_m: float, block: float) -> None:
        """K(k+1) = Pi_K[K - T Gamma Phi p_m] (Eq. 6.14a, A.11.6); conditional integration:
        skipped when the torque is saturated and the change of F_hat pushes further into it."""
        T, g, ph, K, kb = self.Ts, self.gamma, self._phi, self.K, self.kb
        d0, d1, d2 = -T * g[0] * ph[0] * p_m, -T * g[1] * ph[1] * p_m, -T * g[2] * ph[2] * p_m
        if block != 0.0 and (d0 * ph[0] + d1 * ph[1] + d2 * ph[2]) * block > 0.0:
            return
        K[0] = _clip(K[0] + d0, *kb[0])
        K[1] = _clip(K[1] + d1, *kb[1])
        K[2] = _clip(K[2] + d2, *kb[2])


class FeedbackAdaptive(_Adaptive):
    """FB-A, Eqs. (6.13)-(6.14) / A.11.6: measured velocity, dual bristle observer z0, z1."""

    name = "fb_adaptive"

    def estimate(self, v: float, vd: float) -> float:
        r = abs(v) / self.lugre.g(v)
        self._r = r
        return self._finish((v, self.z0, -r * self.z1))            # Eq. (6.13)

    def update(self, v: float, vd: float, p_m: float, adapt: bool, block: float) -> None:
        if adapt and not self.frozen:
            self._adapt_K(p_m, block)                                # Eq. (6.14a)
        T, r = self.Ts, self._r
        lam = self.lugre.beta0 * r
        e, ph = math.exp(-lam * T), phi(lam, T)
        g3, g4, zl = self.gamma[3], self.gamma[4], self.z_lim
        self.z0 = _clip(e * self.z0 + ph * (v - g3 * p_m), -zl, zl)          # Eq. (6.14b)
        self.z1 = _clip(e * self.z1 + ph * (v + g4 * r * p_m), -zl, zl)      # Eq. (6.14c)


class FeedforwardAdaptive(_Adaptive):
    """FF-A, Eq. (6.22) / A.11.7: reference velocity, one nominal bristle state z_d (= z0)."""

    name = "ff_adaptive"

    def estimate(self, v: float, vd: float) -> float:
        r = abs(vd) / self.lugre.g(vd)
        self._r = r
        return self._finish((vd, self.z0, -r * self.z0))            # Phi_d of Eq. (6.22)

    def update(self, v: float, vd: float, p_m: float, adapt: bool, block: float) -> None:
        if adapt and not self.frozen:
            self._adapt_K(p_m, block)                                # dK = -Gamma Phi_d p_m (A.5.5)
        T = self.Ts
        lam = self.lugre.beta0 * self._r
        self.z0 = math.exp(-lam * T) * self.z0 + phi(lam, T) * vd   # z_d of Eq. (6.22)
        self.z1 = self.z0


MOTOR_CLASSES = {"none": NoComp, "ff_coulomb": CoulombFF, "fb_adaptive": FeedbackAdaptive,
                 "ff_adaptive": FeedforwardAdaptive}


# ------------------------------------------------------------------------------- load side
class LoadSideAdaptation:
    """f_l_hat = r_l_hat F_hat (6.23); r_l(k+1) = clip(r_l - T a gamma_rl F_hat e_l_hat) (6.24, A.11.8)."""

    def __init__(self, gamma_rl: float, r_init: float, bounds: tuple, Ts: float):
        self.gamma, self.r_init, self.Ts = float(gamma_rl), float(r_init), Ts
        self.lo, self.hi = (float(b) for b in bounds)
        if not self.lo <= self.hi:
            raise ValueError("rl_bounds: lo > hi")
        self.r = _clip(self.r_init, self.lo, self.hi)

    def reset_adaptation(self) -> None:
        self.r = _clip(self.r_init, self.lo, self.hi)

    def update(self, F_hat: float, e_l: float) -> None:
        self.r = _clip(self.r - self.Ts * self.gamma * F_hat * e_l, self.lo, self.hi)


class InjectionFilter:
    """Critically damped H(s) = w^2/(s^2 + 2 w s + w^2) on Delta (A.11.1, semi-implicit Euler).

    w = 0: the literal Eq. (6.8): x1 = Delta, no derivative terms (x2 = ddx1 = 0). Feeding a
    differentiated unfiltered Delta back through FF-A's compensated reference velocity is unstable
    (loop gain N/k_j r_l k1 ~ 6.6 at r_l = N), which is one reason the spec filters the injection."""

    def __init__(self, f_hz: float, Ts: float):
        self.w = 2.0 * math.pi * f_hz
        self.Ts = Ts
        self.reset()

    def reset(self) -> None:
        self.x1 = self.x2 = self.a = 0.0

    def output(self) -> tuple[float, float]:
        """(x1, x2) at the start of step k (known before F_hat(k): no algebraic loop)."""
        return self.x1, self.x2

    def advance(self, delta: float) -> float:
        """Feed Delta(k); returns ddx1(k) (for J_m ddth_md in Eq. 6.7) and steps to k+1."""
        if self.w > 0.0:
            w = self.w
            a = w * w * (delta - self.x1) - 2.0 * w * self.x2
            self.x2 += self.Ts * a
            self.x1 += self.Ts * self.x2
            self.a = a
            return a
        self.x1 = delta
        self.a = 0.0
        return 0.0


@dataclass
class ExecutionRecord:
    index: int            # 0-based execution number
    state: int            # supervisor state during the execution (0 = q0, 1 = q1)
    norm: float | None    # ||Theta_m||_2 of Eq. (6.25); None if samples were missing
    samples: int
    decision: str         # what the rule concluded at its end


class HybridSupervisor:
    """Eq. (6.25), Fig. 6.2: q0 (adapt motor side, no injection) / q1 (frozen, inject f_l_hat).

    observe(j, e_m) once per sample with the plan index j; executions are j // n_ex. A decision is
    taken at the end of execution k+1 from rho_k = ||Theta_m,k+1|| / ||Theta_m,k|| and applies to
    execution k+2 (A.7). Rules: 'literal' (A.7 exactly) or 'refined' (A.11.9: skip the first test
    after a change; leave q1 only if the norm exceeds delta_high x the last q0 norm).
    """

    def __init__(self, n_ex: int, delta_low: float, delta_high: float, rule: str = "refined"):
        if n_ex < 1:
            raise ValueError("execution length must be >= 1 sample")
        self.n_ex, self.dl, self.dh, self.rule = int(n_ex), delta_low, delta_high, rule
        self.reset_adaptation()

    def reset_adaptation(self) -> None:
        self.state = Q0
        self.last_q0_norm: float | None = None
        self.history: list[ExecutionRecord] = []
        self.reset()

    def reset(self) -> None:
        """New plan: execution bookkeeping restarts (the state is kept)."""
        self.cur = None
        self.S = 0.0
        self.count = 0
        self.finished = True
        self.first_after_change = True
        self.prev_norm: float | None = None

    def observe(self, j: int, e_m: float) -> bool:
        """Accumulate sample j; returns True when the state changed (applies from sample j+1)."""
        ex = j // self.n_ex
        changed = False
        if ex != self.cur:
            if not self.finished:
                changed = self._finish()
            self.cur, self.S, self.count, self.finished = ex, 0.0, 0, False
        self.S += e_m * e_m
        self.count += 1
        if j % self.n_ex == self.n_ex - 1:
            changed = self._finish() or changed
        return changed

    def _finish(self) -> bool:
        self.finished = True
        complete = self.count == self.n_ex
        norm = math.sqrt(self.S) if complete else None
        old = self.state
        new, why = old, "stay"
        prev = self.prev_norm
        if norm is None:
            why = f"incomplete execution ({self.count}/{self.n_ex} samples): no decision"
        elif prev is None or prev <= 0.0:
            why = "no previous execution: stay"
        elif self.rule == "literal":
            rho = norm / prev
            new = Q1 if self.dl < rho < self.dh else Q0
            why = f"rho={rho:.4f}"
        elif self.first_after_change:
            why = f"first execution after a change (rho={norm / prev:.4f}): test skipped"
        elif old == Q0:
            rho = norm / prev
            new = Q1 if self.dl < rho < self.dh else Q0
            why = f"rho={rho:.4f}"
        else:
            ref = self.last_q0_norm if self.last_q0_norm else prev
            new = Q0 if norm > self.dh * ref else Q1
            why = f"norm/last_q0={norm / ref:.4f}"
        if old == Q0 and norm is not None:
            self.last_q0_norm = norm
        self.history.append(ExecutionRecord(len(self.history), old, norm, self.count, why))
        self.prev_norm = norm
        self.first_after_change = new != old
        self.state = new
        return new != old


# ------------------------------------------------------------------------ one joint, per sample
class JointFriction:
    """The compensator of one joint as the controller calls it.

    Per sample, in the A.11 order of operations:

        x1, x2 = reference()                         injection at step k (F1, Eq. 6.8)
        F, ddx1, f_l = estimate(v, vd, j)            F_hat (F2, Eq. 6.7) and the injected f_l_hat
        ... controller forms e_m, p_m, u, saturates ...
        update(j, v, vd, e_m, de_m, block, sat)      adaptive states -> k+1, supervisor
        load_update(j, theta_l_hat)                  r_l law (hybrid) once theta_l_hat(j) is known
    """

    def __init__(self, cfg: FrictionConfig, N: float, kj: float, Jm: float, Ts: float, n_samples: int = 0):
        self.cfg, self.N, self.kj, self.Jm, self.Ts = cfg, float(N), float(kj), float(Jm), float(Ts)
        self.lugre = NominalLuGre(cfg.beta0, cfg.fc_nominal, cfg.fs_nominal, cfg.vs_nominal, cfg.g_floor)
        self.hybrid = cfg.compensation == "hybrid"
        stage = cfg.motor_stage if self.hybrid else cfg.compensation
        self.motor = MOTOR_CLASSES[stage](cfg, self.lugre, Ts)
        self.ks = cfg.ks
        self.gate_speed = cfg.adapt_min_ref_speed
        rl0 = cfg.rl_init if cfg.rl_init is not None else 1.0 * self.N
        rb = cfg.rl_bounds if cfg.rl_bounds is not None else (0.0, self.N)
        self.load = LoadSideAdaptation(cfg.gamma_rl, rl0, rb, Ts)
        self.filt = InjectionFilter(cfg.injection_filter_hz, Ts)
        self.ramp_step = Ts / cfg.injection_ramp_s if cfg.injection_ramp_s > 0 else 1.0
        self.sup = HybridSupervisor(max(1, int(round(cfg.execution_length_s / Ts))), cfg.delta_low,
                                    cfg.delta_high, cfg.hybrid_rule)
        self.f_lim = self.N * cfg.friction_limit if cfg.friction_limit > 0 else math.inf
        self.w = 0.0
        self.F = self.f_l = 0.0
        self.p_m = 0.0
        self.gate = False
        self.late_updates = 0
        self.allocate(n_samples)

    # -- bookkeeping ------------------------------------------------------------------------
    def allocate(self, n_samples: int) -> None:
        """Per-sample memory of F_hat(j) and 'r_l law active at j' for the (possibly late)
        theta_l_hat(j) of load_update (a new plan)."""
        self._F_hist = [0.0] * n_samples
        self._rl_on = [False] * n_samples

    def reset(self) -> None:
        """New plan (the plant restarts at rest): observer states, injection, execution
        bookkeeping; adapted K_hat, r_l_hat and the supervisor state are kept."""
        self.motor.reset()
        self.filt.reset()
        self.sup.reset()
        self.w = 0.0
        self.F = self.f_l = 0.0

    def reset_adaptation(self) -> None:
        self.motor.reset_adaptation()
        self.load.reset_adaptation()
        self.sup.reset_adaptation()
        self.reset()

    @property
    def state(self) -> int:
        return self.sup.state if self.hybrid else Q0

    # -- per sample -------------------------------------------------------------------------
    def reference(self) -> tuple[float, float]:
        if not self.hybrid:
            return 0.0, 0.0
        return self.filt.output()

    def estimate(self, v: float, vd: float) -> tuple[float, float, float]:
        F = self.motor.estimate(v, vd)
        self.F = F
        if not self.hybrid:
            return F, 0.0, 0.0
        in_q1 = self.sup.state == Q1
        f_l = _clip(self.load.r * F, -self.f_lim, self.f_lim) if in_q1 else 0.0   # Eq. (6.23)
        self.f_l = f_l
        if in_q1:
            self.w = min(1.0, self.w + self.ramp_step) if self.w < 1.0 else 1.0
        delta = self.N / self.kj * self.w * f_l                          # Eq. (6.8) injection
        ddx1 = self.filt.advance(delta)
        return F, ddx1, f_l

    def update(self, j: int | None, v: float, vd: float, e_m: float, de_m: float,
               block: float, sat: bool) -> None:
        p_m = de_m + self.ks * e_m                                      # Eq. (6.10)
        self.p_m = p_m
        gate = abs(vd) >= self.gate_speed                               # a(k), A.11.6
        self.gate = gate
        self.motor.update(v, vd, p_m, gate, block)
        if not self.hybrid or j is None:
            return
        if 0 <= j < len(self._F_hist):
            self._F_hist[j] = self.F
            self._rl_on[j] = self.sup.state == Q1 and gate and not sat
            if self.sup.observe(j, e_m):                                # Eq. (6.25)
                q1 = self.sup.state == Q1
                self.motor.frozen = q1                                  # q1: Gamma = 0
                self.w = 0.0                                            # ramp restarts / off in q0

    def load_update(self, j: int, theta_l_hat: float, theta_ld: float) -> bool:
        """r_l law of Eq. (6.24) for sample j with e_l_hat = theta_l_hat(j) - theta_ld(j)."""
        if not self.hybrid or not 0 <= j < len(self._rl_on) or not self._rl_on[j]:
            return False
        self._rl_on[j] = False          # each sample at most once
        self.load.update(self._F_hist[j], theta_l_hat - theta_ld)
        return True

    def snapshot(self) -> dict:
        m = self.motor
        return {"F_hat": self.F, "f_l_hat": self.f_l, "k0": m.K[0], "k1": m.K[1], "k2": m.K[2],
                "z0": m.z0, "z1": m.z1, "r_l": self.load.r, "state": float(self.state), "w_l": self.w,
                "p_m": self.p_m, "gate": float(self.gate), "frozen": float(getattr(m, "frozen", False))}


SNAPSHOT_FIELDS = ("F_hat", "f_l_hat", "k0", "k1", "k2", "z0", "z1", "r_l", "state", "w_l", "p_m", "gate", "frozen")
