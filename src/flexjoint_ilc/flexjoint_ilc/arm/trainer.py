"""Arm ILC trainer: iteration record k -> plan k+1, decoupled per joint (seed §9.2-§9.3; spec 06
§1.3, §5.2, §5.4, §5.6, §7).

Each joint i runs the two stages of the single joint (flexjoint_ilc.laws) on its own columns,
with its own Q_i (cut-off at that joint's first anti-resonance, spec 06 §9.2) and its own gains
gamma^i_r, gamma^i_u from (9.12):

    rho^i_{k+1}    = Q_i (rho^i_k    + gamma^i_r L_r e^i_k)          (9.11, plan coordinates)
    tau^i_nl,k+1   = Q_i (tau^i_nl,k + gamma^i_u L_u e^i_p,k)        (9.10)

Learning signal (§7, Seed §9.3.3): by default the chapter 5 offline estimate (Stages A-C + RTS
smoother with EM, flexjoint_estimation.arm) computed from record k alone: e = q_ld - q_hat (smoothed
position), e_p = [P_lu s^2 mu] - qdd_hat (stage B acceleration). Motor-side learning (M) uses
e = q_md - q_m and e_p = [P_mu s mu] - dq_m. learning_signal='truth' feeds the simulator's load
angles and accelerations instead: ground truth, for the RB-B comparison only, never the default.

Initialisation (9.4)-(9.5): initial_plan(). Safety as on the single joint: UpdateRejected when the
learning error grew more than reject_growth_factor over the best iteration, bounds on rho and
tau_nl (per joint, a fraction of the torque limit), non-finite data refused.
"""
from __future__ import annotations

import hashlib
import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from flexjoint_control.baseline import NominalJoints, plan_tables
from flexjoint_control.nominal import nominal_for_robot
from flexjoint_sim.model.nominal import parse_scale
from flexjoint_estimation.arm.estimator import ArmSettings, estimate
from flexjoint_estimation.arm.model import ArmKinematics, StageANominal

from ..bagio import BagError
from ..laws import (QFilterConfig, apply_QL, ch9_gains_joints, f1_inverse, model_following_error, motor_reference,
                    q_filter_joints, torque_correction, torque_stage_settled)
from ..trainer import Plan, UpdateRejected
from .record import ArmIterationRecord

# setting -> (reference stage side, torque stage model, gain law) (spec 06 §5.6, the ch. 9 table)
ARM_SETTINGS = {
    "RefILC(L)": ("L", None, "fixed"),
    "TrqILC(L)": (None, "Plu_s2", "fixed"),
    "RefILC(L)+TrqILC(L)": ("L", "Plu_s2", "ch9_eq912"),
    "RefILC(M)+TrqILC(M)": ("M", "Pmu_s", "ch9_eq912"),
}
ARM_HYBRID = "RefILC(L)+TrqILC(L)"
ARM_SIGNALS = ("estimate", "truth")


class ArmDataError(BagError):
    """The record holds values the trainer must not learn from (non-finite, wrong shape)."""


@dataclass(frozen=True)
class ArmTrainerConfig:
    setting: str = ARM_HYBRID
    learning_signal: str = "estimate"        # 'truth' = ground truth (RB-B), labelled, never the default
    q_cutoff_hz: tuple | None = None         # per joint; None: each joint's first anti-resonance (spec 06 §9.2)
    q_order: int = 2
    ep_settled_latch: bool = True            # (9.12a) latch per joint (laws.torque_stage_settled)
    hold_unfiltered_when_gamma_zero: bool = False     # spec 06 §5.6 flag (default: the literal law)
    reject_growth_factor: float = 2.0        # reject if e_rms > factor x best e_rms so far (inf: never)
    rho_limit: float = 0.02                  # rad, bound on the learned load-side reference offset
    tau_nl_fraction: float = 0.8             # |tau_nl,i| <= fraction x joint i's torque limit
    em_max_iter: int = 50                    # EM cap of the offline estimator (docs/ilc_arm.md: cost vs benefit)
    motor_target: str = "qbar_md0"           # (M) reference error target: qbar_md0 | q_md (motor_target())
    stage_a_friction: str = "coulomb"        # the estimator's (5.3) friction term: coulomb (seed) | lugre (ArmSettings)

    def __post_init__(self):
        if self.setting not in ARM_SETTINGS:
            raise ValueError(f"unknown arm ILC setting {self.setting!r}; choose from {list(ARM_SETTINGS)}")
        if self.learning_signal not in ARM_SIGNALS:
            raise ValueError(f"learning_signal must be one of {ARM_SIGNALS}, got {self.learning_signal!r}")
        if not (0.0 < self.tau_nl_fraction <= 1.0):
            raise ValueError("tau_nl_fraction must lie in (0, 1]")
        if self.motor_target not in ("qbar_md0", "q_md"):
            raise ValueError(f"motor_target must be qbar_md0 or q_md, got {self.motor_target!r}")
        if not self.rho_limit > 0:
            raise ValueError("rho_limit must be > 0")
        if self.stage_a_friction not in ("coulomb", "lugre"):
            raise ValueError(f"stage_a_friction must be coulomb or lugre, got {self.stage_a_friction!r}")

    @property
    def stages(self):
        return ARM_SETTINGS[self.setting]

    @property
    def load_side(self) -> bool:
        """Whether a stage learns from the load side (the ch. 5 estimate, or the truth for RB-B)."""
        ref_side, trq_model, _ = self.stages
        return ref_side == "L" or trq_model == "Plu_s2"

    def q_filters(self, nom: NominalJoints) -> list:
        cut = self.q_cutoff_hz if self.q_cutoff_hz is not None else default_cutoffs(nom)
        if len(cut) != nom.n:
            raise ValueError(f"q_cutoff_hz has {len(cut)} entries for {nom.n} joints")
        return [QFilterConfig(float(c), self.q_order) for c in cut]

    def to_dict(self) -> dict:
        return asdict(self)


def default_cutoffs(nom: NominalJoints) -> tuple:
    """Q_i cut-off = joint i's first elastic anti-resonance sqrt(K_J / M_n) / 2 pi (spec 06 §9.2)."""
    return tuple(float(v) for v in np.sqrt(np.asarray(nom.kj) / np.asarray(nom.Jl)) / (2 * np.pi))


_NOMINAL: dict = {}


def arm_nominal(meta: dict) -> tuple:
    """(nominal joints, torque limits) of the record's nominal_scale. Parsing the arm YAML and building
    the decoupled model costs ~0.1 s, so it is cached, keyed by the YAML's bytes: an edited file is re-read."""
    from flexjoint_sim.fanuc.config import DEFAULT_CONFIG
    key = (hashlib.sha256(DEFAULT_CONFIG.read_bytes()).hexdigest(), meta.get("nominal_scale", ""))
    if key not in _NOMINAL:
        rn = nominal_for_robot("fanuc_m16ib", None, parse_scale(key[1]))
        tau_lim = np.asarray(rn.torque_limit, float).copy()
        tau_lim.flags.writeable = False                         # shared between updates: read-only
        _NOMINAL.clear()
        _NOMINAL[key] = rn.nominal, tau_lim
    return _NOMINAL[key]


# -- initialisation (9.4)-(9.5) -------------------------------------------------------------------
_KIN: dict = {}


def _model():
    """The arm's YAML and Pinocchio model (rigid-body part of the nominal model), built once."""
    if "robot" not in _KIN:
        from flexjoint_sim.fanuc import FanucRobot, load_config
        cfg = load_config()
        _KIN["robot"], _KIN["cfg"] = FanucRobot(cfg), cfg
    return _KIN["robot"], _KIN["cfg"]


def initial_offset(q, dq, ddq, nom: NominalJoints, cfg=None, robot=None) -> tuple:
    """(rho_0, tau_ld, F): (9.4a) in plan coordinates, rho_0 = K^-1 (tau_ld - M_n qdd_ld - D_l dq_ld), with
    tau_ld (9.5a) = RNEA(q, dq, qdd) + the load share r_l F of the static friction F(N dq) (D_l = 0, F8).
    The controller's F1 turns rho_0 into ~N K^-1 (...) = r_q,0 on the motor reference."""
    from flexjoint_sim.cartesian import _friction_static
    if robot is None or cfg is None:
        robot, cfg = _model()
    N, r_l = np.asarray(nom.N, float), np.asarray(cfg.drive.r_l, float)
    F = _friction_static(cfg, N * dq) if cfg.friction_enabled else np.zeros_like(q)
    tau_ld = np.array([robot.rnea(q[j], dq[j], ddq[j]) for j in range(q.shape[0])]) + r_l * F
    rho0 = (tau_ld - np.asarray(nom.Jl) * ddq - np.asarray(nom.dl) * dq) / np.asarray(nom.kj)
    return rho0, tau_ld, F


def initial_plan(arm_plan, nom: NominalJoints, cfg, robot=None, Ts: float = 1e-3, qs=None) -> Plan:
    """Plan k = 0 of seed Eqs. (9.4)-(9.5) with nominal values, in plan coordinates.

    (9.4a): initial_offset, passed through the zero-phase Q_i of the learner (`qs`). Why Q: rho_0
    holds qdd_ld and the controller's F2F1 = P_lu^-1 differentiates it four more times; on a
    snap-limited path that is an impulse train (unfiltered: tau_ln peaks of 7e3 N m on J1 of the
    2 s square against 10 N m without rho_0). The learning law applies Q to every update anyway
    (X_1 = Q X_0 when gamma = 0), so plan 0 starts where the law would put it.
    (9.4b) tau_nl,0 = tau_ff,0 - tau_ln,0 exactly: tau_ln,0 = F2 qbar_md,0 from the controller's own
    tables of that plan, tau_ff,0 = tau_md,0 + N^-1 tau_ld (9.5c), tau_md,0 = M_m qdd_md + D_m dq_md +
    the motor share of the static friction (9.5b)."""
    from flexjoint_sim.fanuc import FanucRobot
    robot = robot if robot is not None else FanucRobot(cfg)
    q, dq, ddq = arm_plan.q, arm_plan.dq, arm_plan.ddq
    N, r_l = np.asarray(nom.N, float), np.asarray(cfg.drive.r_l, float)
    rho0, tau_ld, F = initial_offset(q, dq, ddq, nom, cfg, robot)
    if qs is not None:
        rho0 = q_filter_joints(rho0, qs, Ts)
    positions = q + rho0
    tab = plan_tables(nom, positions, Ts, "exact")
    Ns = q.shape[0]
    dq_md = tab.dq_md[:Ns]
    ddq_md = np.gradient(dq_md, Ts, axis=0)
    tau_md = np.asarray(nom.Jm) * ddq_md + np.asarray(nom.dm) * dq_md + (1.0 - r_l / N) * F            # (9.5b)
    tau_ff = tau_md + tau_ld / N                                                                    # (9.5c)
    tau_nl0 = tau_ff - tab.tau_ln[:Ns]                                                              # (9.4b)
    return Plan(positions, tau_nl0, list(arm_plan.joint_names), Ts,
                {"source": "initialisation (9.4)-(9.5)", "path": arm_plan.path.name,
                 "q_cutoff_hz": None if qs is None else [c.cutoff_hz for c in qs]})


def motor_target(desired: np.ndarray, nom: NominalJoints, Ts: float, mode: str, qs=None) -> np.ndarray:
    """The motor-side learning target (M): 'qbar_md0' = F1 (q_ld + Q rho_0), the nominal motor
    trajectory of the desired load motion including the (9.4a) rigid-body deflection (as plan 0 has
    it), recomputed from q_ld alone (centred differences); 'q_md' = F1 q_ld, the literal (8.3a)
    without it, which unlearns the gravity deflection of plan 0 (docs/ilc_arm.md)."""
    if mode == "q_md":
        return motor_reference(nom, desired, Ts)
    from flexjoint_sim.model.lti import centred_derivative
    dq, ddq = centred_derivative(desired, 1, Ts), centred_derivative(desired, 2, Ts)
    rho0, _, _ = initial_offset(desired, dq, ddq, nom)
    if qs is not None:
        rho0 = q_filter_joints(rho0, qs, Ts)
    return motor_reference(nom, desired + rho0, Ts)


# -- learning signal (§7) -------------------------------------------------------------------------
def _kinematics():
    """The estimator's model objects (Pinocchio), built once per process."""
    if "kin" not in _KIN:
        from flexjoint_estimation.arm.model import load_config
        cfg = load_config()
        _KIN["kin"], _KIN["nom"] = ArmKinematics(cfg), StageANominal.from_config(cfg)
    return _KIN["kin"], _KIN["nom"]


def load_side_signal(rec: ArmIterationRecord, cfg: ArmTrainerConfig) -> tuple:
    """(q_hat, qdd_hat, info) load side per joint: the ch. 5 offline estimate of record k (default)
    or, for RB-B only, the simulator's truth."""
    if cfg.learning_signal == "truth":
        if not rec.truth or "q_l" not in rec.truth:
            raise BagError(f"{rec.path}: learning_signal 'truth' needs the simulator's load states, which this "
                           "record does not hold (a robot never does)")
        return rec.truth["q_l"], rec.truth["ddq_l"], {"signal": "ground truth (RB-B), not available on a robot"}
    kin, snom = _kinematics()
    t = time.perf_counter()
    s = ArmSettings(mode="offline", sensor_config="accel", dt=rec.Ts, em_max_iter=cfg.em_max_iter,
                    stage_a_friction=cfg.stage_a_friction)
    try:
        est = estimate(rec.sensors, s, snom, kin)
    except ValueError as e:
        raise ArmDataError(f"{rec.path}: the offline estimator refused the record: {e}") from None
    if not (np.all(np.isfinite(est.q)) and np.all(np.isfinite(est.ddq))):
        raise ArmDataError(f"{rec.path}: the offline estimate is not finite")
    return est.q, est.ddq, {"signal": "ch5 KKF-Offline estimate", "estimate_s": time.perf_counter() - t,
                            "em_iterations": [d["iterations"] for d in est.info.get("em", [])],
                            "stage_a": est.info["q_o"]}


def check_record(rec: ArmIterationRecord, n: int, torque_limit: np.ndarray) -> None:
    """Shapes, finiteness and physically possible commands before anything is learned."""
    Ns = rec.desired.shape[0]
    for name, a in (("desired", rec.desired), ("plan", rec.plan), ("plan_effort", rec.plan_effort),
                    ("command", rec.command), ("q_m", rec.sensors.q_m), ("dq_m", rec.sensors.dq_m)):
        a = np.asarray(a)
        if a.shape != (Ns, n):
            raise ArmDataError(f"{rec.path}: {name} has shape {a.shape}, expected {(Ns, n)}")
        bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
        if bad.size:
            raise ArmDataError(f"{rec.path}: {name} is not finite at {bad.size} samples (first {bad[:5].tolist()})")
    over = np.abs(rec.command) > 1.5 * torque_limit
    if over.any():
        j, i = map(int, np.argwhere(over)[0])
        raise ArmDataError(f"{rec.path}: command of joint {i + 1} is {rec.command[j, i]:.3g} N m at sample {j}, "
                           f"beyond 1.5 x its torque limit {torque_limit[i]:g}: not a record of this robot")


def train_arm(rec: ArmIterationRecord, cfg: ArmTrainerConfig) -> Plan:
    """One decoupled ILC update of all joints (spec 06 §5.7 per joint). Raises UpdateRejected or
    BagError (ArmDataError) as the single-joint trainer does."""
    t0 = time.perf_counter()
    nom, tau_lim = arm_nominal(rec.meta)
    n, Ts = nom.n, rec.Ts
    check_record(rec, n, tau_lim)
    ref_side, trq_model, law = cfg.stages
    qs = cfg.q_filters(nom)
    ls = dict(rec.meta.get("learner_state") or {})
    info = {"parent": rec.path, "parent_k": rec.k, "record_hash": rec.content_hash(), "setting": cfg.setting,
            "trainer": cfg.to_dict(), "q_cutoff_hz": [q.cutoff_hz for q in qs]}
    load_side = cfg.load_side
    if load_side:
        q_hat, qdd_hat, sig = load_side_signal(rec, cfg)
        sig.pop("stage_a", None)                    # stage A's q_l^o (arrays) is for diagnostics, not the plan
        info.update(sig)
    q_m = np.asarray(rec.sensors.q_m, float)
    # e_k (reference stage error, position): load side or motor side (spec 06 §7 table)
    if ref_side == "M":
        e = motor_target(rec.desired, nom, Ts, cfg.motor_target, qs) - q_m
    else:
        e = rec.desired - q_hat
    e_rms = float(np.sqrt(np.mean(e ** 2)))
    best = ls.get("best_e_rms")
    if best is not None and math.isfinite(cfg.reject_growth_factor) and e_rms > cfg.reject_growth_factor * best:
        raise UpdateRejected(f"learning error RMS {e_rms:.3e} rad grew more than {cfg.reject_growth_factor}x over "
                             f"the best iteration ({best:.3e} rad); update rejected")
    info.update(e_rms=e_rms, e_rms_joint=np.sqrt(np.mean(e ** 2, axis=0)).tolist())
    rho = rec.plan - rec.desired
    tau = np.asarray(rec.plan_effort, float)
    mu = rec.command - tau                                      # mu = tau_ln + tau_fb
    e_p = None
    if trq_model is not None:
        y = qdd_hat if trq_model == "Plu_s2" else np.asarray(rec.sensors.dq_m, float)
        e_p = model_following_error(nom, trq_model, mu, y, Ts)
    e_inf = np.max(np.abs(e), axis=0)
    if law == "ch9_eq912":
        ep2 = np.linalg.norm(e_p, axis=0)
        best2 = ls.get("ep2_best")
        prev_settled = ls.get("ep_settled") or [False] * n
        settled = [cfg.ep_settled_latch and torque_stage_settled(float(ep2[i]), None if best2 is None else best2[i],
                                                                 bool(prev_settled[i])) for i in range(n)]
        g_u, g_r = ch9_gains_joints(ep2, ls.get("ep2_prev"), ls.get("gamma_u_prev"), e_inf, ls.get("e0_inf"), settled)
        info.update(ep2=ep2.tolist(), ep_settled=settled,
                    ep2_best=(ep2 if best2 is None else np.minimum(ep2, best2)).tolist())
    else:
        g_r = np.full(n, 1.0 if ref_side else 0.0)              # spec 06 §5.6: gamma_r = 1 / gamma_u = 1
        g_u = np.full(n, 1.0 if trq_model else 0.0)
    info.update(gamma_r=g_r.tolist(), gamma_u=g_u.tolist())

    # stage 1, reference update (9.11), plan coordinates (laws module docstring)
    hold = cfg.hold_unfiltered_when_gamma_zero
    if ref_side == "L":
        rho_next = q_filter_joints(rho + g_r * e, qs, Ts)
    elif ref_side == "M":
        corr = np.column_stack([apply_QL(*f1_inverse(nom, i), e[:, i], qs[i], Ts) for i in range(n)])
        rho_next = q_filter_joints(rho, qs, Ts) + g_r * corr
    else:
        rho_next = rho.copy() if hold else q_filter_joints(rho, qs, Ts)
    # stage 2, torque update (9.10)
    if trq_model is not None:
        tau_next = q_filter_joints(tau, qs, Ts) + g_u * torque_correction(nom, trq_model, e_p, qs, Ts)
        info["e_p_max"] = np.max(np.abs(e_p), axis=0).tolist()
    else:
        tau_next = tau.copy() if hold else q_filter_joints(tau, qs, Ts)
    tau_bound = cfg.tau_nl_fraction * tau_lim
    info["clipped_samples"] = {"rho": int(np.sum(np.abs(rho_next) > cfg.rho_limit)),
                               "tau_nl": int(np.sum(np.abs(tau_next) > tau_bound))}
    rho_next = np.clip(rho_next, -cfg.rho_limit, cfg.rho_limit)
    tau_next = np.clip(tau_next, -tau_bound, tau_bound)
    info["learner_state"] = {"best_e_rms": min(e_rms, best) if best else e_rms, "gamma_u_prev": g_u.tolist(),
                             "ep2_prev": info.get("ep2"), "ep2_best": info.get("ep2_best"),
                             "ep_settled": info.get("ep_settled"),
                             "e0_inf": ls.get("e0_inf", e_inf.tolist()), "k": rec.k + 1}
    info["train_time_s"] = time.perf_counter() - t0
    return Plan(rec.desired + rho_next, tau_next, list(rec.meta["joint_names"]), Ts, info)
