"""ILC update laws of the seed's ch. 8 (spec 06 §2-§6), ROS-free.

* Zero-phase Q filter Q(z) = Q1(z^-1) Q1(z), applied offline with filtfilt (spec 06 §2.3).
* Stage 1, reference update (8.11): r_{q,k+1} = Q (r_{q,k} + gamma_r L_r e_k).
* Stage 2, torque update (8.16): tau_{nl,k+1} = Q (tau_{nl,k} + gamma_u L_u e_{p,k}),
  e_p = P_u_hat mu - q (model following), L_u = P_u_hat^-1 (8.18).
* Hybrid gain schedule (8.25)-(8.27), ch. 8 example (spec 06 §5.3).
* Convergence rates beta_r (8.13), beta_u (8.19) over frequency (Figure 8.5, spec 06 §6).

Plan coordinates. The controller applies F1 to the load-side plan q_ld + rho, so a motor-side
reference update is r_q = F1 rho. With L_r* = P_lu^-1 P_mu = F1 (Eq. 8.12, RefILC(L)) and Q, F1
commuting (LTI), (8.11) is rho_{k+1} = Q (rho_k + gamma_r e_k): the trainer learns a load-side
plan offset and the plan on the wire stays a load-side trajectory. RefILC(M) (L_r = 1 on the motor
error) becomes rho_{k+1} = Q (rho_k + gamma_r F1^-1 e_m).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexjoint_control.baseline import PIDGains
from flexjoint_sim.model.learning import plant_zoh
from flexjoint_sim.model.lti import apply_rational
from flexjoint_sim.model.nominal import NominalJoints
from flexjoint_sim.model.twomass import MODELS, delta, feedforward_filters, plant_tf  # noqa: F401 (re-exported)


@dataclass(frozen=True)
class QFilterConfig:
    """Q1: Butterworth low-pass (spec 06 §2.3 assumed default: 2nd order, 30 Hz for the single joint)."""

    cutoff_hz: float = 30.0
    order: int = 2
    method: str = "gust"      # Gustafsson edge handling (seed §8.3.1 footnote)

    def coeffs(self, Ts: float):
        if not 0.0 < self.cutoff_hz < 0.5 / Ts:
            raise ValueError(f"Q cut-off {self.cutoff_hz} Hz must lie in (0, {0.5 / Ts:g}) Hz")
        from scipy import signal          # here, not at import: ~1 s of every CLI's start
        return signal.butter(self.order, self.cutoff_hz, fs=1.0 / Ts)

    def magnitude(self, w_rad_s: np.ndarray, Ts: float) -> np.ndarray:
        """|Q(e^{jωTs})| = |Q1|^2 of the zero-phase filter."""
        b, a = self.coeffs(Ts)
        from scipy import signal          # here, not at import: ~1 s of every CLI's start
        _, h = signal.freqz(b, a, worN=np.asarray(w_rad_s) * Ts)
        return np.abs(h) ** 2


def q_filter(x: np.ndarray, q: QFilterConfig, Ts: float) -> np.ndarray:
    """Zero-phase Q x along axis 0."""
    b, a = q.coeffs(Ts)
    from scipy import signal          # here, not at import: ~1 s of every CLI's start
    return signal.filtfilt(b, a, np.asarray(x, dtype=float), axis=0, method=q.method)


def reference_update(rho: np.ndarray, e: np.ndarray, q: QFilterConfig, Ts: float, gamma: float = 1.0) -> np.ndarray:
    """Eq. (8.11) in plan coordinates: rho_{k+1} = Q(rho_k + gamma e_k), e_k = q_ld - q_l."""
    return q_filter(np.asarray(rho) + gamma * np.asarray(e), q, Ts)


# nominal transfer functions (seed Eqs. 2.8-2.10, per joint) live in flexjoint_sim.model.twomass; the trainer
# gets them discretised from flexjoint_sim.model.learning, the forms taking a NominalJoints serve the arm trainer


def simulate_zoh(bz, az, u: np.ndarray, y0: float = 0.0) -> np.ndarray:
    """Causal run from rest of a model the model layer discretised (LearningModel.P_u_zoh), offset y0."""
    from scipy import signal          # here, not at import: ~1 s of every CLI's start
    return signal.lfilter(bz, az, np.asarray(u, float)) + y0


def simulate_tf(num, den, u: np.ndarray, Ts: float, y0: float = 0.0) -> np.ndarray:
    """Causal ZOH simulation of a strictly proper model from rest (spec 06 §2.4, q_p = P_u mu)."""
    return simulate_zoh(*plant_zoh(num, den, Ts), u, y0)


def inverse_tf(num, den):
    return np.asarray(den, float), np.asarray(num, float)


def apply_QL(num, den, x: np.ndarray, q: QFilterConfig, Ts: float) -> np.ndarray:
    """(Q L) x with L = num/den possibly improper: Q first, then L (spec 06 §2.4 step 2)."""
    return apply_rational(num, den, q_filter(x, q, Ts), Ts)


# -- hybrid gain schedule ----------------------------------------------------------------------
def ch8_gains(E_p: float, E_p1: float | None) -> tuple[float, float]:
    """Spec 06 §5.3: gamma_u = min(4 E_p,k / E_p,1, 1), gamma_r = 1 - gamma_u / 2."""
    if E_p1 is None or E_p1 <= 0.0:
        g_u = 1.0                                       # the initial run defines E_p,1
    else:
        g_u = min(4.0 * E_p / E_p1, 1.0)
    return g_u, 1.0 - 0.5 * g_u


# (9.12a) stagnation latch: ||e_p|| this much above its best so far means the torque stage is at
# its floor (see torque_stage_settled)
EP_SETTLED_MARGIN = 0.25


def torque_stage_settled(ep2: float, ep2_best: float | None, settled: bool,
                         margin: float = EP_SETTLED_MARGIN) -> bool:
    """True once ||e_p,k||_2 rose above (1 + margin) x its smallest value so far (and from then on).

    Why a latch (docs/ilc.md, "Rounding"): e_p = P_u_hat mu - q integrates every torque the model
    does not explain through the double integrator of P_u_hat, so once the torque stage has learned
    the repeating part, ||e_p|| is set by the non-repeating part: encoder-count flips of the
    feedback, which a last-bit change of the plan reorders. Measured on the demo: three-ulp
    perturbations move ||e_p,6|| between 0.057 and 0.106, so the seed's rho_k = ||e_p,k||/||e_p,k-1||
    is noise from there on and (9.12a) flips between 1 and 0.2 with the CPU's rounding. The first
    rise above the best is robust (x2.07-2.10 over nine perturbations); after it the schedule
    reads rho = 1, the seed's own 'e_p stagnating' case."""
    if settled:
        return True
    return ep2_best is not None and ep2 > (1.0 + margin) * ep2_best


def ch9_gains(ep2: float, ep2_prev: float | None, g_u_prev: float | None, e_inf: float,
              e0_inf: float | None, eps: float = 1e-12, settled: bool = False) -> tuple[float, float]:
    """Eq. (9.12) per joint (spec 06 §5.4): gamma_u from the change of ||e_p||_2, gamma_r throttled
    by gamma_u and by how far the max error already fell below the initial run's. `settled`
    (torque_stage_settled) reads rho_k = 1: gamma_u at its floor 0.2."""
    if ep2_prev is None or g_u_prev is None:
        g_u = 1.0                                        # gamma_u,0 = 1
    else:
        rho = 1.0 if (settled or ep2_prev < eps) else ep2 / ep2_prev
        g_u = max(0.2, min(6.0 * g_u_prev * abs(rho - 1.0), 1.0))      # (9.12a)
    scale = 1.0 if not e0_inf else min(2.0 * e_inf / e0_inf, 1.0)
    return g_u, (1.0 - 0.8 * g_u) * scale                               # (9.12b)


def ep_norm(e_p: np.ndarray, kind: str = "l1_of_l2") -> float:
    """E_p,k = sum_j ||e_p,k(j)||_2 (default) or sum_j ||e_p,k(j)||^2 ('energy'), spec 06 §5.3."""
    e_p = np.atleast_2d(np.asarray(e_p, float).T).T
    if kind == "l1_of_l2":
        return float(np.sum(np.linalg.norm(e_p, axis=1)))
    if kind == "energy":
        return float(np.sum(e_p ** 2))
    raise ValueError("ch8_norm must be l1_of_l2 or energy")


# -- convergence check (Figure 8.5) ------------------------------------------------------------
def _fr(num, den, s):
    return np.polyval(num, s) / np.polyval(den, s)


def beta_curves(true: NominalJoints, nominal: NominalJoints, gains: PIDGains, q: QFilterConfig, Ts: float,
                w: np.ndarray | None = None, i: int = 0) -> dict:
    """|beta_r(jw)| (8.13) and |beta_u(jw)| (8.19) for load-side (L) and motor-side (M) models.

    Continuous-time plant and controller C(s) = (k_v + k_i/s)(s + k_p) (spec 06 §1.4), zero-phase
    Q = |Q1|^2 evaluated on the discrete filter; w defaults to 0.1 rad/s .. Nyquist.
    """
    if w is None:
        w = np.logspace(-1, np.log10(np.pi / Ts * 0.999), 800)
    s = 1j * w
    C = (gains.kv + gains.ki / s) * (s + gains.kp)
    P = {m: _fr(*plant_tf(true, i, m), s) for m in ("Plu", "Pmu")}
    Ph = {m: _fr(*plant_tf(nominal, i, m), s) for m in ("Plu", "Pmu")}
    Sp, Sph = 1.0 / (1.0 + C * P["Pmu"]), 1.0 / (1.0 + C * Ph["Pmu"])
    Q = q.magnitude(w, Ts)
    out = {"w": w}
    for side, m in (("L", "Plu"), ("M", "Pmu")):
        out[f"beta_r_{side}"] = np.abs(Q * (1.0 - P[m] / Ph[m] * Sp / Sph))     # (8.13)
        out[f"beta_u_{side}"] = np.abs(Q * (1.0 - P[m] / Ph[m]) * Sp)           # (8.19)
    out["peaks"] = {k: float(np.max(v)) for k, v in out.items() if k.startswith("beta")}
    out["peak_w"] = {k: float(w[np.argmax(v)]) for k, v in out.items() if k.startswith("beta")}
    return out


def filter_columns(filters, x: np.ndarray, Ts: float) -> np.ndarray:
    """Column i of x through filters[i] = (num, den) (e.g. LearningModel.F1: q_md = F1 q_ld)."""
    out = np.empty_like(np.asarray(x, float))
    for i in range(out.shape[1]):
        out[:, i] = apply_rational(*filters[i], x[:, i], Ts)
    return out


def motor_reference(nom: NominalJoints, q_ld: np.ndarray, Ts: float, mode: str = "exact") -> np.ndarray:
    """q_md = F1 q_ld (Eq. 8.3a), as the controller computes it."""
    n = np.asarray(q_ld).shape[1]
    return filter_columns([feedforward_filters(nom, i, mode)[0] for i in range(n)], q_ld, Ts)


def f1_inverse(nom: NominalJoints, i: int, mode: str = "exact"):
    (b1, a1), _ = feedforward_filters(nom, i, mode)
    return a1, b1


# -- per-joint forms: the decoupled multi-joint learning of seed ch. 9 (Eqs. 9.1-9.3, 9.10-9.12) --
# Each joint i learns from its own columns with its own Q_i, gains gamma^i and nominal model P^i
# (spec 06 §1.3, §5.2): the single-joint laws above applied column by column.
def q_filter_joints(x: np.ndarray, qs, Ts: float) -> np.ndarray:
    """Zero-phase Q_i x_i per column i (qs: one QFilterConfig per joint, or one for all)."""
    x = np.asarray(x, float)
    qs = [qs] * x.shape[1] if isinstance(qs, QFilterConfig) else list(qs)
    if len(qs) != x.shape[1]:
        raise ValueError(f"{len(qs)} Q filters for {x.shape[1]} joints")
    return np.column_stack([q_filter(x[:, i], qs[i], Ts) for i in range(x.shape[1])])


def model_following_error(nom: NominalJoints, model: str, mu: np.ndarray, y: np.ndarray, Ts: float) -> np.ndarray:
    """e_p = [P_u_hat mu] - y per joint (spec 06 §5.7; ch. 9 models Plu_s2 / Pmu_s of §7), the model
    simulated from the record's first sample y[0] (records start at rest)."""
    mu, y = np.asarray(mu, float), np.asarray(y, float)
    return np.column_stack([simulate_tf(*plant_tf(nom, i, model), mu[:, i], Ts, y[0, i]) - y[:, i]
                            for i in range(y.shape[1])])


def torque_correction(nom: NominalJoints, model: str, e_p: np.ndarray, qs, Ts: float) -> np.ndarray:
    """Q_i L_u,i e_p,i per joint with L_u = P_u_hat^-1 (unit gain, spec 06 §5.2)."""
    qs = [qs] * e_p.shape[1] if isinstance(qs, QFilterConfig) else list(qs)
    return np.column_stack([apply_QL(*inverse_tf(*plant_tf(nom, i, model)), e_p[:, i], qs[i], Ts)
                            for i in range(e_p.shape[1])])


def ch9_gains_joints(ep2, ep2_prev, g_u_prev, e_inf, e0_inf, settled=None, eps: float = 1e-12):
    """(9.12) for every joint i: arrays (gamma_u, gamma_r). Entries of the previous state may be
    None (initial run) as a whole or per joint."""
    n = len(ep2)
    pick = lambda v, i: None if v is None else v[i]       # noqa: E731
    settled = [False] * n if settled is None else settled
    out = [ch9_gains(float(ep2[i]), pick(ep2_prev, i), pick(g_u_prev, i), float(e_inf[i]), pick(e0_inf, i),
                     eps, bool(settled[i])) for i in range(n)]
    return np.array([g for g, _ in out]), np.array([g for _, g in out])


def joint_gains(g: PIDGains, i: int) -> PIDGains:
    """Joint i's scalar P-PI gains from a PIDGains holding scalars or per-joint arrays."""
    pick = lambda v: float(np.ravel(np.asarray(v, float))[i if np.size(v) > 1 else 0])   # noqa: E731
    return PIDGains(pick(g.kp), pick(g.kv), pick(g.ki), g.integrator_limit)
