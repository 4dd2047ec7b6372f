"""The n-joint nominal model: per-joint decoupled two-mass parameters, scaled copies, per robot.

Single joint: Table 2.1. FANUC M-16iB/20: the decoupled model of seed Eqs. (2.26)-(2.27) with
M_n = diag(M_l(q_h)) (spec 01 §5.3), motor damping = sigma_2 (F7). Optional factors scale the
nominal parameters to study parametric uncertainty (the true plant stays the YAML's). The one
parser of those factors (``nominal_scale``, e.g. 'Jl=1.15, kj=0.85') is here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ROBOTS = ("single_joint", "fanuc_m16ib")
FIELDS = ("N", "Jm", "Jl", "kj", "dj", "dm", "dl")


@dataclass(frozen=True)
class NominalJoints:
    """Nominal (controller-side) two-mass parameters per joint, motor-side units (spec 01 §0.4)."""

    N: np.ndarray
    Jm: np.ndarray
    Jl: np.ndarray
    kj: np.ndarray
    dj: np.ndarray
    dm: np.ndarray
    dl: np.ndarray

    @property
    def n(self) -> int:
        return int(np.size(self.N))

    @classmethod
    def from_params(cls, *params) -> "NominalJoints":
        """Stack objects with attributes N, Jm, Jl, kj, dj, dm, dl (e.g. SingleJointParams)."""
        get = lambda k: np.array([float(getattr(p, k)) for p in params])  # noqa: E731
        return cls(**{k: get(k) for k in ("N", "Jm", "Jl", "kj", "dj", "dm", "dl")})


@dataclass(frozen=True)
class RobotModel:
    """A robot's nominal per-joint models with its joint names, sample time and torque limits."""

    nominal: NominalJoints
    joint_names: tuple
    Ts: float
    torque_limit: np.ndarray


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


def check_scale(scale: dict) -> None:
    """Known keys, factors finite and > 0 (N=0 divides by zero, nan/inf poison every table)."""
    bad = set(scale) - set(FIELDS)
    if bad:
        raise ValueError(f"nominal_scale keys {sorted(bad)} unknown; allowed {FIELDS}")
    for k, v in scale.items():
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"nominal_scale {k}={v:g}: a model factor must be finite and > 0")


def scaled(nom: NominalJoints, scale: dict) -> NominalJoints:
    """A copy of ``nom`` with each field multiplied by its factor in ``scale`` (checked)."""
    check_scale(scale)
    return NominalJoints(**{k: np.asarray(getattr(nom, k), float) * scale.get(k, 1.0) for k in FIELDS})


def robot_model(robot: str = "single_joint", config_file: str | None = None,
                scale: dict | None = None) -> RobotModel:
    """The nominal model of ``robot`` from its YAML (or ``config_file``), scaled by ``scale``."""
    scale = scale or {}
    if robot == "single_joint":
        from ..params import load_single_joint_config
        cfg = load_single_joint_config(config_file or None)
        nom = NominalJoints.from_params(cfg.plant)
        return RobotModel(scaled(nom, scale), ("joint1",), cfg.Ts, np.array([cfg.plant.torque_limit]))
    if robot == "fanuc_m16ib":
        from ..fanuc import decoupled_model, load_config
        cfg = load_config(config_file or None)
        dm = decoupled_model(cfg)
        nom = NominalJoints(N=dm.N, Jm=dm.Mm, Jl=dm.Mn, kj=dm.KJ, dj=dm.DJ, dm=dm.Dm, dl=dm.Dl)
        names = tuple(f"joint{i + 1}" for i in range(cfg.n))
        return RobotModel(scaled(nom, scale), names, float(cfg.sim.dt), np.asarray(cfg.limits.tau_max, float))
    raise ValueError(f"robot must be one of {ROBOTS}, got {robot!r}")
