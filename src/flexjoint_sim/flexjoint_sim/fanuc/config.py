"""FANUC M-16iB/20 configuration: YAML (config/fanuc_m16ib.yaml) -> frozen, validated FanucConfig.

Seed Section 2.3.2 (Table 2.2 DH, Eq. 2.38 home), Appendix A (payload Table A.1, IMU Table A.2,
CompuGauge A.4.4, simulator A.5), Appendix B (friction Table B.1); spec 01 §5-§7, §9.
"""
from __future__ import annotations

import copy
import math
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional

import numpy as np
import yaml

DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "config" / "fanuc_m16ib.yaml"


# --------------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------------

def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class DHRow:
    alpha: float
    a: float
    theta: float   # reference-configuration angle (Table 2.2), not an offset
    d: float


@dataclass(frozen=True, eq=False)
class LinkInertia:
    mass: float
    com: np.ndarray       # (3,) in DH frame i
    inertia: np.ndarray   # (3,3) about the COM, frame-i axes


@dataclass(frozen=True, eq=False)
class PayloadParams:
    enabled: bool
    mass: float
    volume: float
    com: np.ndarray       # (3,) payload coordinates (Table A.1)
    inertia: np.ndarray   # (3,3) tensor at the COM, payload axes
    mount: str            # "reference" | "home"


@dataclass(frozen=True, eq=False)
class FrictionTable:
    """Per-joint LuGre parameters, motor side (Table B.1)."""

    Fc: np.ndarray
    Fs: np.ndarray
    vs: np.ndarray
    sigma0: np.ndarray
    sigma1: np.ndarray
    sigma2: np.ndarray


@dataclass(frozen=True, eq=False)
class DriveParams:
    N: np.ndarray
    Mm: np.ndarray
    KJ: np.ndarray
    DJ: np.ndarray
    Dm: np.ndarray        # nominal motor damping (F7: sigma2), not added to the LuGre truth plant
    Dl: np.ndarray
    Flc: np.ndarray
    r_l: np.ndarray
    load_friction_velocity: str
    current_loop: str
    current_loop_bandwidth_hz: float


@dataclass(frozen=True, eq=False)
class TEParams:
    enabled: bool
    amplitude: np.ndarray
    harmonic: np.ndarray
    phase: np.ndarray


@dataclass(frozen=True, eq=False)
class LimitParams:
    q_min: np.ndarray      # rad
    q_max: np.ndarray
    tau_max: np.ndarray    # motor torque, N m
    overspeed_trip: bool
    motor_speed_max: float  # rad/s
    overspeed_factor: float


@dataclass(frozen=True, eq=False)
class EncoderParams:
    counts_per_rev: int
    rounding: str
    velocity: str

    @property
    def resolution(self) -> float:
        return 2.0 * math.pi / self.counts_per_rev


@dataclass(frozen=True, eq=False)
class ImuParams:
    noise: bool
    gyro_cov: np.ndarray
    accel_cov: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    gyro_bias_walk_std: float
    accel_bias_walk_std: float


@dataclass(frozen=True, eq=False)
class CompuGaugeParams:
    enabled: bool
    period: float
    latency: float
    noise_std: float
    bias_max: float
    bias: Optional[np.ndarray]
    resolution: float


@dataclass(frozen=True, eq=False)
class PsdParams:
    enabled: bool
    view_axis: str
    variance: np.ndarray             # (2,) m^2 on the two measured world axes (a scalar = both)
    markers_tcp_offset: np.ndarray   # (m, 3) in IMU/body axes


@dataclass(frozen=True, eq=False)
class SensorParams:
    encoder: EncoderParams
    imu: ImuParams
    compugauge: CompuGaugeParams
    psd: PsdParams


@dataclass(frozen=True, eq=False)
class SimParams:
    model: str
    dt: float
    substeps: int
    seed: int


@dataclass(frozen=True, eq=False)
class FanucConfig:
    robot: str
    joint_names: tuple
    gravity: np.ndarray
    dh: tuple                     # tuple[DHRow]
    joint_offsets: np.ndarray
    q_home: np.ndarray
    q_reference: np.ndarray
    base_xyz: np.ndarray
    links: tuple                  # tuple[LinkInertia]
    payload: PayloadParams
    imu_point: np.ndarray         # payload coordinates
    tcp_point: np.ndarray
    drive: DriveParams
    friction_enabled: bool
    friction_set: str             # resolved: "with_payload" | "without_payload"
    friction_sign_epsilon: float
    friction_tables: Mapping[str, FrictionTable]
    te: TEParams
    limits: LimitParams
    nominal_posture: np.ndarray
    sim: SimParams
    sensors: SensorParams
    raw: Mapping[str, Any] = field(repr=False, default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.dh)

    @property
    def friction(self) -> FrictionTable:
        """Active Table B.1 set."""
        return self.friction_tables[self.friction_set]


class _Reader:
    """Typed access to the raw YAML dict with ValueErrors that name the offending key."""

    def __init__(self, raw: Mapping[str, Any]):
        self.raw = raw

    def get(self, path: str, default=KeyError):
        node: Any = self.raw
        for part in path.split("."):
            if not isinstance(node, Mapping) or part not in node:
                if default is KeyError:
                    raise ValueError(f"fanuc config: missing key '{path}'")
                return default
            node = node[part]
        return node

    def num(self, path, default=KeyError, *, pos=False, nonneg=False) -> float:
        v = self.get(path, default)
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"fanuc config: '{path}' must be a number, got {v!r}") from None
        _check_sign(path, np.array([v]), pos, nonneg)
        return v

    def vec(self, path, n, default=KeyError, *, pos=False, nonneg=False) -> np.ndarray:
        v = self.get(path, default)
        return _as_vec(path, v, n, pos=pos, nonneg=nonneg)

    def mat3(self, path, default=KeyError) -> np.ndarray:
        return _as_mat3(path, self.get(path, default))


def _check_sign(path, a, pos, nonneg):
    if not np.all(np.isfinite(a)):
        raise ValueError(f"fanuc config: '{path}' must be finite, got {a.tolist()}")
    if pos and np.any(a <= 0):
        raise ValueError(f"fanuc config: '{path}' must be > 0, got {a.tolist()}")
    if nonneg and np.any(a < 0):
        raise ValueError(f"fanuc config: '{path}' must be >= 0, got {a.tolist()}")


def _as_vec(path, v, n, *, pos=False, nonneg=False) -> np.ndarray:
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"fanuc config: '{path}' must be a list of numbers, got {v!r}") from None
    if a.ndim != 1 or a.shape[0] != n:
        raise ValueError(f"fanuc config: '{path}' must have {n} values, got {v!r}")
    _check_sign(path, a, pos, nonneg)
    return _ro(a)


def _as_mat3(path, v) -> np.ndarray:
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"fanuc config: '{path}' must be a 3x3 matrix, got {v!r}") from None
    if a.shape == (3,):
        a = np.diag(a)
    if a.shape != (3, 3) or not np.all(np.isfinite(a)):
        raise ValueError(f"fanuc config: '{path}' must be 3 numbers (diagonal) or a 3x3 matrix")
    if not np.allclose(a, a.T, rtol=0, atol=1e-12 * max(1.0, np.abs(a).max())):
        raise ValueError(f"fanuc config: '{path}' must be symmetric")
    return a


def _check_spd(path, a, *, inertia=False):
    w = np.linalg.eigvalsh(a)
    if np.any(w <= 0):
        raise ValueError(f"fanuc config: '{path}' must be positive definite (eigenvalues {w})")
    if inertia and (w[2] > w[0] + w[1] * (1 + 1e-9)):
        raise ValueError(f"fanuc config: '{path}' violates the inertia triangle inequality {w}")


def _psd_variance(v) -> np.ndarray:
    """sensors.psd.variance: one variance for both measured axes, or [var_a, var_b] (spec 03
    Table 4.2 gives X and Z apart), m^2, >= 0."""
    a = np.broadcast_to(np.asarray(v, dtype=float), (2,)) if np.ndim(v) == 0 else np.asarray(v, dtype=float)
    if a.shape != (2,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"fanuc config: 'sensors.psd.variance' must be >= 0 (one value or two), got {v!r}")
    return _ro(a.copy())


def _deep_merge(base: dict, over: Mapping) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def load_config(path: Optional[str | Path] = None,
                overrides: Optional[Mapping[str, Any]] = None) -> FanucConfig:
    """Load the arm YAML (default: the packaged fanuc_m16ib.yaml); `overrides` is deep-merged."""
    p = Path(path) if path is not None else DEFAULT_CONFIG
    with open(p, "r", encoding="utf-8") as fh:
        raw = yaml.safe_load(fh)
    if not isinstance(raw, Mapping):
        raise ValueError(f"fanuc config: {p.name} does not contain a mapping")
    if overrides:
        raw = _deep_merge(dict(raw), overrides)
    return config_from_dict(raw)


def config_from_dict(raw: Mapping[str, Any]) -> FanucConfig:
    """Validate a raw config dict and build the frozen FanucConfig (raises ValueError)."""
    r = _Reader(raw)
    names = r.get("joint_names")
    if not isinstance(names, (list, tuple)) or not names:
        raise ValueError("fanuc config: 'joint_names' must be a non-empty list")
    n = len(names)
    dh_raw = r.get("kinematics.dh")
    if not isinstance(dh_raw, (list, tuple)) or len(dh_raw) != n:
        got = len(dh_raw) if isinstance(dh_raw, (list, tuple)) else dh_raw
        raise ValueError(f"fanuc config: 'kinematics.dh' must have {n} rows (one per joint), got {got}")
    conv = r.get("kinematics.convention", "standard_dh")
    if conv != "standard_dh":
        raise ValueError(f"fanuc config: only 'standard_dh' is supported, got {conv!r}")
    dh = []
    for i, row in enumerate(dh_raw):
        if not isinstance(row, Mapping):
            raise ValueError(f"fanuc config: 'kinematics.dh[{i}]' must be a mapping alpha/a/theta/d")
        vals = {}
        for k in ("alpha", "a", "theta", "d"):
            if k not in row:
                raise ValueError(f"fanuc config: 'kinematics.dh[{i}]' lacks '{k}'")
            vals[k] = float(_as_vec(f"kinematics.dh[{i}].{k}", [row[k]], 1)[0])
        dh.append(DHRow(**vals))

    links_raw = r.get("links")
    if not isinstance(links_raw, (list, tuple)) or len(links_raw) != n:
        raise ValueError(f"fanuc config: 'links' must have {n} entries")
    links = []
    for i, lk in enumerate(links_raw):
        p = f"links[{i}]"
        if not isinstance(lk, Mapping):
            raise ValueError(f"fanuc config: '{p}' must be a mapping mass/com/inertia")
        for k in ("mass", "com", "inertia"):
            if k not in lk:
                raise ValueError(f"fanuc config: '{p}' lacks '{k}'")
        m = float(_as_vec(p + ".mass", [lk["mass"]], 1, pos=True)[0])
        com = _as_vec(p + ".com", lk["com"], 3)
        I = _as_mat3(p + ".inertia", lk["inertia"])
        _check_spd(p + ".inertia", I, inertia=True)
        links.append(LinkInertia(m, _ro(com), _ro(I)))

    pl_enabled = bool(r.get("payload.enabled", True))
    pl_mass = r.num("payload.mass", nonneg=True)
    if pl_enabled and pl_mass <= 0:
        raise ValueError("fanuc config: 'payload.mass' must be > 0 when the payload is enabled")
    pl_I = r.mat3("payload.inertia")
    if pl_enabled:
        _check_spd("payload.inertia", pl_I, inertia=True)
    mount = r.get("payload.mount", "reference")
    if mount not in ("reference", "home"):
        raise ValueError(f"fanuc config: 'payload.mount' must be 'reference' or 'home', got {mount!r}")
    payload = PayloadParams(pl_enabled, pl_mass, r.num("payload.volume", 0.0, nonneg=True),
                            r.vec("payload.com", 3), _ro(pl_I), mount)

    N = r.vec("drive.gear_ratio", n, pos=True)
    tables = {}
    for key in ("with_payload", "without_payload"):
        b = f"friction.{key}"
        tables[key] = FrictionTable(
            Fc=r.vec(b + ".Fc", n, pos=True), Fs=r.vec(b + ".Fs", n, pos=True),
            vs=r.vec(b + ".vs", n, pos=True), sigma0=r.vec(b + ".sigma0", n, pos=True),
            sigma1=r.vec(b + ".sigma1", n, nonneg=True), sigma2=r.vec(b + ".sigma2", n, nonneg=True))
    fset = r.get("friction.set", "auto")
    if fset == "auto":
        fset = "with_payload" if pl_enabled else "without_payload"
    if fset not in tables:
        raise ValueError(f"fanuc config: 'friction.set' must be auto/with_payload/without_payload, got {fset!r}")

    dm_raw = r.get("drive.motor_damping", None)
    Dm = tables[fset].sigma2 if dm_raw is None else r.vec("drive.motor_damping", n, nonneg=True)
    r_l = r.vec("drive.load_friction_ratio", n, nonneg=True)
    if np.any(r_l > N):
        raise ValueError("fanuc config: 'drive.load_friction_ratio' must lie in [0, N] (spec §3.4)")
    lfv = r.get("drive.load_friction_velocity", "motor")
    if lfv not in ("motor", "load"):
        raise ValueError(f"fanuc config: 'drive.load_friction_velocity' must be motor|load, got {lfv!r}")
    cl = r.get("drive.current_loop", "ideal")
    if cl not in ("ideal", "lag"):
        raise ValueError(f"fanuc config: 'drive.current_loop' must be ideal|lag, got {cl!r}")
    drive = DriveParams(
        N=N, Mm=r.vec("drive.motor_inertia", n, pos=True), KJ=r.vec("drive.joint_stiffness", n, pos=True),
        DJ=r.vec("drive.joint_damping", n, nonneg=True), Dm=_ro(Dm),
        Dl=r.vec("drive.load_damping", n, nonneg=True), Flc=r.vec("drive.load_coulomb", n, nonneg=True),
        r_l=r_l, load_friction_velocity=lfv, current_loop=cl,
        current_loop_bandwidth_hz=r.num("drive.current_loop_bandwidth_hz", 500.0, pos=True))

    te = TEParams(bool(r.get("transmission_error.enabled", False)),
                  r.vec("transmission_error.amplitude", n, nonneg=True),
                  r.vec("transmission_error.harmonic", n),
                  r.vec("transmission_error.phase", n))
    qmin = np.deg2rad(r.vec("limits.q_min_deg", n))
    qmax = np.deg2rad(r.vec("limits.q_max_deg", n))
    if np.any(qmin >= qmax):
        raise ValueError("fanuc config: 'limits.q_min_deg' must be below 'limits.q_max_deg'")
    limits = LimitParams(_ro(qmin), _ro(qmax), r.vec("limits.motor_torque", n, pos=True),
                         bool(r.get("limits.overspeed_trip", True)),
                         r.num("limits.motor_speed_max_rpm", pos=True) * 2 * math.pi / 60.0,
                         r.num("limits.overspeed_factor", 1.2, pos=True))

    q_home = r.vec("kinematics.q_home", n)
    q_ref = r.vec("kinematics.q_reference", n)
    post = r.get("nominal.posture", "home")
    if isinstance(post, str):
        if post not in ("home", "reference"):
            raise ValueError(f"fanuc config: 'nominal.posture' must be home|reference|list, got {post!r}")
        q_nom = q_home if post == "home" else q_ref
    else:
        q_nom = _as_vec("nominal.posture", post, n)

    model = r.get("simulation.model", "flexible")
    if model not in ("flexible", "rigid", "decoupled_linear"):
        raise ValueError(f"fanuc config: 'simulation.model' must be flexible|rigid|decoupled_linear, got {model!r}")
    substeps = int(r.num("simulation.substeps", 2, pos=True))
    if substeps < 2:
        raise ValueError("fanuc config: 'simulation.substeps' must be >= 2 (spec §3.6: h <= 0.5 ms)")
    sim = SimParams(model, r.num("simulation.dt", 0.001, pos=True), substeps,
                    int(r.num("simulation.seed", 0, nonneg=True)))

    enc = EncoderParams(int(r.num("sensors.encoder.counts_per_rev", pos=True)),
                        r.get("sensors.encoder.rounding", "round"),
                        r.get("sensors.encoder.velocity", "backward_difference"))
    if enc.rounding not in ("round", "floor"):
        raise ValueError("fanuc config: 'sensors.encoder.rounding' must be round|floor")
    if enc.velocity not in ("backward_difference", "true"):
        raise ValueError("fanuc config: 'sensors.encoder.velocity' must be backward_difference|true")
    gcov, acov = r.mat3("sensors.imu.gyro_cov"), r.mat3("sensors.imu.accel_cov")
    _check_spd("sensors.imu.gyro_cov", gcov)
    _check_spd("sensors.imu.accel_cov", acov)
    imu = ImuParams(bool(r.get("sensors.imu.noise", True)), _ro(gcov), _ro(acov),
                    r.vec("sensors.imu.gyro_bias", 3, [0, 0, 0]), r.vec("sensors.imu.accel_bias", 3, [0, 0, 0]),
                    r.num("sensors.imu.gyro_bias_walk_std", 0.0, nonneg=True),
                    r.num("sensors.imu.accel_bias_walk_std", 0.0, nonneg=True))
    cg_bias = r.get("sensors.compugauge.bias", None)
    cg = CompuGaugeParams(bool(r.get("sensors.compugauge.enabled", True)),
                          r.num("sensors.compugauge.period", pos=True),
                          r.num("sensors.compugauge.latency", nonneg=True),
                          r.num("sensors.compugauge.noise_std", nonneg=True),
                          r.num("sensors.compugauge.bias_max", nonneg=True),
                          None if cg_bias is None else _as_vec("sensors.compugauge.bias", cg_bias, 3),
                          r.num("sensors.compugauge.resolution", nonneg=True))
    mk = np.array(r.get("sensors.psd.markers_tcp_offset", [[0, 0, 0]]), dtype=float)
    if mk.ndim != 2 or mk.shape[1] != 3:
        raise ValueError("fanuc config: 'sensors.psd.markers_tcp_offset' must be a list of 3-vectors")
    psd = PsdParams(bool(r.get("sensors.psd.enabled", False)), r.get("sensors.psd.view_axis", "y"),
                    _psd_variance(r.get("sensors.psd.variance", 2e-9)), _ro(mk))
    if psd.view_axis not in ("x", "y", "z"):
        raise ValueError("fanuc config: 'sensors.psd.view_axis' must be x|y|z")

    return FanucConfig(
        robot=str(r.get("robot", "fanuc_m16ib20")), joint_names=tuple(str(s) for s in names),
        gravity=r.vec("gravity", 3), dh=tuple(dh), joint_offsets=r.vec("kinematics.joint_offsets", n),
        q_home=q_home, q_reference=q_ref, base_xyz=r.vec("kinematics.base_xyz", 3, [0, 0, 0]),
        links=tuple(links), payload=payload, imu_point=r.vec("frames.imu", 3), tcp_point=r.vec("frames.tcp", 3),
        drive=drive, friction_enabled=bool(r.get("friction.enabled", True)), friction_set=fset,
        friction_sign_epsilon=r.num("friction.sign_epsilon", 1e-3, pos=True),
        friction_tables=types.MappingProxyType(tables),
        te=te, limits=limits, nominal_posture=_ro(q_nom), sim=sim,
        sensors=SensorParams(enc, imu, cg, psd), raw=copy.deepcopy(dict(raw)))
