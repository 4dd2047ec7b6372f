"""Nominal (controller-side) per-joint two-mass models for each robot, from flexjoint_sim's YAML.

Single joint: Table 2.1. FANUC M-16iB/20: the decoupled model of seed Eqs. (2.26)-(2.27) with
M_n = diag(M_l(q_h)) (spec 01 §5.3), motor damping = sigma_2 (F7). Optional factors scale the
nominal parameters to study parametric uncertainty (the true plant stays the YAML's).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .baseline import NominalJoints, PIDGains
from .twomass import rigid_equivalent

ROBOTS = ("single_joint", "fanuc_m16ib")
FIELDS = ("N", "Jm", "Jl", "kj", "dj", "dm", "dl")


@dataclass(frozen=True)
class RobotNominal:
    nominal: NominalJoints
    joint_names: tuple
    Ts: float
    torque_limit: np.ndarray
    gains: PIDGains = PIDGains()


def b5_gains(nom: NominalJoints) -> PIDGains:
    """Spec 05 B.5 default rule per joint (project choice; the seed gives no M-16iB gains):
    w_v = 2 w_ar, K_v = J_n w_v, K_p = w_v / 6, K_i = K_v w_v / 50, J_n = M_m + M_n / N^2."""
    w_v = 2.0 * np.sqrt(nom.kj / nom.Jl)
    Jn, _ = rigid_equivalent(nom)
    kv = Jn * w_v
    return PIDGains(kp=w_v / 6.0, kv=kv, ki=kv * w_v / 50.0)


def check_scale(scale: dict) -> None:
    """Known keys, factors finite and > 0 (N=0 divides by zero, nan/inf poison every table)."""
    bad = set(scale) - set(FIELDS)
    if bad:
        raise ValueError(f"nominal_scale keys {sorted(bad)} unknown; allowed {FIELDS}")
    for k, v in scale.items():
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"nominal_scale {k}={v:g}: a model factor must be finite and > 0")


def _scaled(nom: NominalJoints, scale: dict) -> NominalJoints:
    check_scale(scale)
    return NominalJoints(**{k: np.asarray(getattr(nom, k), float) * scale.get(k, 1.0) for k in FIELDS})


def nominal_for_robot(robot: str = "single_joint", config_file: str | None = None,
                      scale: dict | None = None) -> RobotNominal:
    scale = scale or {}
    if robot == "single_joint":
        from flexjoint_sim.params import load_single_joint_config
        cfg = load_single_joint_config(config_file or None)
        nom = NominalJoints.from_params(cfg.plant)
        return RobotNominal(_scaled(nom, scale), ("joint1",), cfg.Ts, np.array([cfg.plant.torque_limit]))
    if robot == "fanuc_m16ib":
        from flexjoint_sim.fanuc import decoupled_model, load_config
        cfg = load_config(config_file or None)
        dm = decoupled_model(cfg)
        nom = NominalJoints(N=dm.N, Jm=dm.Mm, Jl=dm.Mn, kj=dm.KJ, dj=dm.DJ, dm=dm.Dm, dl=dm.Dl)
        names = tuple(f"joint{i + 1}" for i in range(cfg.n))
        nom_s = _scaled(nom, scale)
        return RobotNominal(nom_s, names, float(cfg.sim.dt), np.asarray(cfg.limits.tau_max, float), b5_gains(nom_s))
    raise ValueError(f"robot must be one of {ROBOTS}, got {robot!r}")


def parse_scale(text: str) -> dict[str, float]:
    """'Jl=1.15, kj=0.85' -> {'Jl': 1.15, 'kj': 0.85} (nominal-model perturbation factors)."""
    out = {}
    for part in filter(None, (p.strip() for p in (text or "").split(","))):
        key, eq, val = part.partition("=")
        if not eq:
            raise ValueError(f"nominal_scale entry '{part}' is not key=value")
        try:
            out[key.strip()] = float(val)
        except ValueError:
            raise ValueError(f"nominal_scale entry '{part}': '{val.strip()}' is not a number") from None
    return out
