"""Typed parameters of the single-joint flexible-joint testbed and their YAML loader.

Seed Chapter 2 (Table 2.1), Appendix B (Table B.2); spec ``../shared/spec/01-plant-models.md``
§2.9 (identified values), §2.10 (sensors), §6.6.1 (proposed values S1-S14) and
``../shared/spec/06-ilc.md`` §8.1 (disturbances).  The packaged YAML
``flexjoint_sim/config/single_joint.yaml`` is the one source of the numbers; this module only
types and validates them.
"""
from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import yaml

__all__ = [
    "LuGreParams",
    "SingleJointParams",
    "SensorParams",
    "DisturbanceParams",
    "SingleJointConfig",
    "load_single_joint_config",
    "default_config_path",
    "config_to_dict",
    "config_from_dict",
    "scaled",
    "linear_only",
    "ideal_sensors",
    "FRICTION_MODELS",
    "LOAD_FRICTION_VELOCITIES",
]

FRICTION_MODELS = ("lugre", "viscous")
LOAD_FRICTION_VELOCITIES = ("motor", "load")


@dataclass(frozen=True)
class LuGreParams:
    """LuGre parameters, motor side (Eq. 2.17, Table B.2)."""

    Fc: float
    Fs: float
    vs: float
    sigma0: float
    sigma1: float
    sigma2: float


@dataclass(frozen=True)
class SingleJointParams:
    """Two-mass plant, Eq. (2.4)/(2.15) with Table 2.1; the truth-plant recipe is spec01 §3.4."""

    N: float
    Jm: float
    Jl: float
    kj: float
    dj: float
    dm: float
    dl: float
    friction: LuGreParams
    r_l: float
    load_friction_velocity: str
    Ate: float
    te_phase: float
    torque_limit: float
    # added (not in the brief's minimum API)
    friction_model: str = "lugre"  # "lugre" (spec01 §3.4) | "viscous" (Eq. 2.13: dm, dl)
    te_harmonic: float = 2.0  # TE cycles per motor revolution, Eq. (2.23)


@dataclass(frozen=True)
class SensorParams:
    """Sensor models of spec01 §2.10 and §6.6.1 (S1-S7, S14)."""

    motor_counts_per_rev: int
    load_counts_per_rev: int
    R_a: float
    g: float
    gyro_noise_var: float
    accel_noise_var: float
    gyro_bias: float
    accel_bias: float
    gyro_bias_rw_var: float
    accel_bias_rw_var: float
    gyro_range: float
    accel_range: float
    noise: bool


@dataclass(frozen=True)
class DisturbanceParams:
    """External disturbances d_fm, d_fl (spec01 S10, spec06 §8.1)."""

    dfm_amplitude: float
    dfm_freq_hz: float
    dfm_onset_s: float
    spring_enabled: bool
    spring_keq: float
    spring_theta_c: float


@dataclass(frozen=True)
class SingleJointConfig:
    plant: SingleJointParams
    sensors: SensorParams
    disturbances: DisturbanceParams
    Ts: float
    substeps: int


# ---------------------------------------------------------------------------------------------
# loading and validation

def default_config_path() -> Path:
    """Path of the packaged ``single_joint.yaml``."""
    return Path(str(resources.files("flexjoint_sim").joinpath("config", "single_joint.yaml")))


def _field_names(cls) -> tuple[list[str], list[str]]:
    """(all field names, required field names) of a dataclass."""
    names, required = [], []
    for f in fields(cls):
        names.append(f.name)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            required.append(f.name)
    return names, required


def _merge(base: dict, over: Mapping, prefix: str = "") -> dict:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(dict(out[k]), v, prefix + str(k) + ".")
        else:
            out[k] = copy.deepcopy(v)
    return out


def _check_keys(d: Any, cls, where: str) -> None:
    if not isinstance(d, Mapping):
        raise ValueError(f"config section '{where}' must be a mapping, got {type(d).__name__}")
    names, required = _field_names(cls)
    pre = "" if where == "<root>" else where + "."
    for k in d:
        if k not in names:
            raise ValueError(f"unknown config key '{pre}{k}' (allowed: {', '.join(names)})")
    for k in required:
        if k not in d:
            raise ValueError(f"missing config key '{pre}{k}'")


def _num(d: Mapping, key: str, where: str) -> float:
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"config key '{where}.{key}' must be a number, got {v!r}")
    v = float(v)
    if v != v or v in (float("inf"), float("-inf")):
        raise ValueError(f"config key '{where}.{key}' must be finite, got {v!r}")
    return v


def _build(cls, d: Mapping, where: str, positive=(), nonneg=(), ints=(), bools=(), strs=()):
    _check_keys(d, cls, where)
    kw = {}
    for k, v in d.items():
        if k in bools:
            if not isinstance(v, bool):
                raise ValueError(f"config key '{where}.{k}' must be true/false, got {v!r}")
            kw[k] = v
        elif k in strs:
            if not isinstance(v, str):
                raise ValueError(f"config key '{where}.{k}' must be a string, got {v!r}")
            kw[k] = v
        elif k in ints:
            if isinstance(v, bool) or not isinstance(v, int):
                if isinstance(v, float) and v.is_integer():
                    v = int(v)
                else:
                    raise ValueError(f"config key '{where}.{k}' must be an integer, got {v!r}")
            kw[k] = int(v)
        elif isinstance(v, Mapping):
            continue  # nested section, built by the caller
        else:
            kw[k] = _num(d, k, where)
        if k in positive and not kw[k] > 0:
            raise ValueError(f"config key '{where}.{k}' must be > 0, got {v!r}")
        if k in nonneg and not kw[k] >= 0:
            raise ValueError(f"config key '{where}.{k}' must be >= 0, got {v!r}")
    return kw


def config_from_dict(d: Mapping) -> SingleJointConfig:
    """Validate a nested dict (YAML layout) and build a :class:`SingleJointConfig`."""
    _check_keys(d, SingleJointConfig, "<root>")
    p = d["plant"]
    _check_keys(p, SingleJointParams, "plant")
    fr = _build(LuGreParams, p["friction"], "plant.friction",
                positive=("Fc", "Fs", "vs", "sigma0"), nonneg=("sigma1", "sigma2"))
    friction = LuGreParams(**fr)
    pk = _build(SingleJointParams, p, "plant",
                positive=("N", "Jm", "Jl", "kj", "torque_limit", "te_harmonic"),
                nonneg=("dj", "dm", "dl", "r_l", "Ate"),
                strs=("load_friction_velocity", "friction_model"))
    pk.pop("friction", None)
    if pk["r_l"] > pk["N"]:
        raise ValueError(f"config key 'plant.r_l' must lie in [0, N={pk['N']}], got {pk['r_l']}")
    if pk["load_friction_velocity"] not in LOAD_FRICTION_VELOCITIES:
        raise ValueError(f"config key 'plant.load_friction_velocity' must be one of "
                         f"{LOAD_FRICTION_VELOCITIES}, got {pk['load_friction_velocity']!r}")
    if pk.get("friction_model", "lugre") not in FRICTION_MODELS:
        raise ValueError(f"config key 'plant.friction_model' must be one of {FRICTION_MODELS}, "
                         f"got {pk['friction_model']!r}")
    plant = SingleJointParams(friction=friction, **pk)

    sk = _build(SensorParams, d["sensors"], "sensors",
                positive=("motor_counts_per_rev", "load_counts_per_rev", "R_a", "gyro_range",
                          "accel_range"),
                nonneg=("g", "gyro_noise_var", "accel_noise_var", "gyro_bias_rw_var",
                        "accel_bias_rw_var"),
                ints=("motor_counts_per_rev", "load_counts_per_rev"), bools=("noise",))
    sensors = SensorParams(**sk)

    dk = _build(DisturbanceParams, d["disturbances"], "disturbances",
                nonneg=("dfm_freq_hz", "spring_keq"), bools=("spring_enabled",))
    dist = DisturbanceParams(**dk)

    Ts = _num(d, "Ts", "<root>")
    if not Ts > 0:
        raise ValueError(f"config key 'Ts' must be > 0, got {d['Ts']!r}")
    sub = d["substeps"]
    if isinstance(sub, bool) or not isinstance(sub, int) or sub < 1:
        raise ValueError(f"config key 'substeps' must be an integer >= 1, got {sub!r}")
    return SingleJointConfig(plant=plant, sensors=sensors, disturbances=dist, Ts=Ts, substeps=sub)


def load_single_joint_config(path=None, overrides: dict | None = None) -> SingleJointConfig:
    """Load the single-joint YAML (default: the packaged one) and merge ``overrides`` over it.

    ``overrides`` is a nested dict in the YAML layout, e.g. ``{"plant": {"Jl": 7.0}}``.
    Unknown or missing keys and non-physical values raise ``ValueError`` naming the key.
    """
    p = Path(path) if path is not None else default_config_path()
    try:
        text = p.read_text()
    except OSError as e:
        raise ValueError(f"cannot read single-joint config '{p}': {e}") from e
    try:
        d = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ValueError(f"malformed YAML in '{p}': {e}") from e
    if not isinstance(d, Mapping):
        raise ValueError(f"single-joint config '{p}' must be a mapping at top level")
    if overrides:
        if not isinstance(overrides, Mapping):
            raise ValueError("overrides must be a nested dict, e.g. {'plant': {'Jl': 7.0}}")
        d = _merge(dict(d), overrides)
    return config_from_dict(d)


def config_to_dict(cfg: SingleJointConfig) -> dict:
    """Nested plain dict in the YAML layout (inverse of :func:`config_from_dict`)."""
    return dataclasses.asdict(cfg)


# ---------------------------------------------------------------------------------------------
# helpers for studies

_LUGRE_NAMES = {f.name for f in fields(LuGreParams)}


def scaled(params: SingleJointParams, **factors: float) -> SingleJointParams:
    """Copy of ``params`` with the named numeric fields multiplied, e.g. ``scaled(p, Jl=1.15, kj=0.85)``.

    LuGre fields (Fc, Fs, vs, sigma0, sigma1, sigma2) may be named directly.
    """
    top, fric = {}, {}
    plant_names = {f.name for f in fields(SingleJointParams)}
    for name, fac in factors.items():
        fac = float(fac)
        if name in _LUGRE_NAMES:
            fric[name] = getattr(params.friction, name) * fac
        elif name in plant_names and name != "friction":
            val = getattr(params, name)
            if isinstance(val, str):
                raise ValueError(f"cannot scale non-numeric field '{name}'")
            top[name] = val * fac
        else:
            raise ValueError(f"scaled(): unknown parameter '{name}'")
    if fric:
        top["friction"] = replace(params.friction, **fric)
    return replace(params, **top)


def linear_only(cfg: SingleJointConfig) -> SingleJointConfig:
    """Config of the linear plant (2.13): viscous d_m/d_l friction, no TE, no disturbances, no noise.

    Constant sensor biases are kept (use :func:`ideal_sensors` to drop them as well).
    """
    plant = replace(cfg.plant, friction_model="viscous", Ate=0.0)
    dist = replace(cfg.disturbances, dfm_amplitude=0.0, spring_enabled=False)
    sens = replace(cfg.sensors, noise=False)
    return replace(cfg, plant=plant, disturbances=dist, sensors=sens)


def ideal_sensors(cfg: SingleJointConfig) -> SingleJointConfig:
    """Config with noise, bias random walks and constant biases switched off (quantisation kept)."""
    sens = replace(cfg.sensors, noise=False, gyro_bias=0.0, accel_bias=0.0,
                   gyro_bias_rw_var=0.0, accel_bias_rw_var=0.0)
    return replace(cfg, sensors=sens)
