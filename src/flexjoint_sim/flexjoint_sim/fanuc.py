"""FANUC M-16iB/20 six-joint flexible-joint robot model (ROS-free core).

Seed chapters: Section 2.2.3 (n-joint flexible model, Eqs. 2.24-2.35), Section 2.3.2
(Table 2.2 DH, Eq. 2.38 home), Appendix A (payload Table A.1, IMU Table A.2, CompuGauge A.4.4,
simulator A.5) and Appendix B (friction Table B.1). Spec: 01-plant-models.md §3.4-3.6, §5-§7, §9.

Contents
  load_config()      YAML (config/fanuc_m16ib.yaml) -> frozen, validated FanucConfig.
  FanucRobot         Pinocchio model from standard DH + payload fused into link 6, frames
                     flange/payload/imu/tcp; M_l (CRBA), nle / G (RNEA), FK, TCP Jacobian.
  FlexibleArm        truth plant: "flexible" (2.24) with per-joint LuGre (§3.4/§5.1), "rigid"
                     (2.25) or "decoupled_linear" (2.33, d = 0); RK4 sub-steps + exact LuGre
                     update (§3.6); sensors: motor encoders, IMU, CompuGauge, PSD, ground truth.
  decoupled_model()  nominal decoupled form (2.26)-(2.35): Mn at q_h, per-joint A/B, transfer
                     functions, resonances and the fictitious disturbances (2.27).

Conventions: joint vectors in the seed DH convention (§6.2); motor quantities motor-side;
world = DH frame 0, z up; f_ext is the wrench [force; moment] (world axes, at the TCP) that the
robot EXERTS ON the environment, entering (2.24a) as +J^T f_ext on the left-hand side.
"""
from __future__ import annotations

import copy
import logging
import math
import types
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import numpy as np
import pinocchio as pin
import yaml

__all__ = [
    "DEFAULT_CONFIG", "load_config", "config_from_dict", "FanucConfig", "FanucRobot",
    "FlexibleArm", "FlexState", "Measurement", "GroundTruth", "DecoupledModel",
    "decoupled_model", "dh_transform", "fk_dh", "lugre_g", "lugre_zdot", "lugre_z_step",
    "lugre_static",
]

_LOG = logging.getLogger(__name__)
DEFAULT_CONFIG = Path(__file__).resolve().parent / "config" / "fanuc_m16ib.yaml"
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_LOCAL = pin.ReferenceFrame.LOCAL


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


# --------------------------------------------------------------------------------------------
# kinematics helpers (plain numpy, standard DH, spec §6.2)
# --------------------------------------------------------------------------------------------

def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def dh_transform(alpha: float, a: float, theta: float, d: float) -> np.ndarray:
    """Standard DH link transform Rz(theta) Tz(d) Tx(a) Rx(alpha) (spec §6.2), 4x4."""
    T = np.eye(4)
    T[:3, :3] = _rz(theta) @ _rx(alpha)
    T[:3, 3] = [a * math.cos(theta), a * math.sin(theta), d]
    return T


def fk_dh(cfg: FanucConfig, q: Sequence[float]) -> list:
    """Frames 0T_0 ... 0T_n (4x4) by the DH product; independent of Pinocchio (cross-check)."""
    T = np.eye(4)
    T[:3, 3] = cfg.base_xyz
    out = [T.copy()]
    for row, qi, off in zip(cfg.dh, q, cfg.joint_offsets):
        T = T @ dh_transform(row.alpha, row.a, qi + off, row.d)
        out.append(T.copy())
    return out


def _mount_rotation(cfg: FanucConfig) -> np.ndarray:
    """0R6 in the posture where the payload axes equal the world axes (spec §6.3)."""
    q = cfg.q_reference if cfg.payload.mount == "reference" else cfg.q_home
    return fk_dh(cfg, q)[-1][:3, :3]


# --------------------------------------------------------------------------------------------
# rigid-body model (Pinocchio)
# --------------------------------------------------------------------------------------------

class FanucRobot:
    """Load-side rigid-body model of the arm: M_l(q), C(q,dq)dq, G(q), FK and Jacobians.

    Pinocchio joint i rotates about z_{i-1}; link i's inertia (given in DH frame i) is attached
    with the fixed part Tz(d_i)Tx(a_i)Rx(alpha_i). The payload (Table A.1) is fused into link 6.
    `armature` (n,) is added to the diagonal of M (used for the rigid model, M_l + N^2 M_m).
    """

    FRAMES = ("flange", "payload", "imu", "tcp")

    def __init__(self, cfg: FanucConfig, armature: Optional[Sequence[float]] = None):
        self.cfg = cfg
        n = cfg.n
        self.n = n
        self.R_mount = _mount_rotation(cfg)
        m = pin.Model()
        m.name = cfg.robot
        m.gravity = pin.Motion(np.r_[cfg.gravity, 0.0, 0.0, 0.0])
        parent = 0
        prev = pin.SE3(np.eye(3), np.array(cfg.base_xyz, dtype=float))
        m.addFrame(pin.Frame("link_0", 0, prev, pin.FrameType.OP_FRAME))
        self._S = []
        for i, (row, name) in enumerate(zip(cfg.dh, cfg.joint_names)):
            place = prev * pin.SE3(_rz(cfg.joint_offsets[i]), np.zeros(3))
            jid = m.addJoint(parent, pin.JointModelRZ(), place, name,
                             np.full(1, 1e3), np.full(1, 1e3),
                             np.array([cfg.limits.q_min[i]]), np.array([cfg.limits.q_max[i]]))
            S = pin.SE3(_rx(row.alpha), np.array([row.a, 0.0, row.d]))   # Tz(d) Tx(a) Rx(alpha)
            lk = cfg.links[i]
            m.appendBodyToJoint(jid, pin.Inertia(lk.mass, np.array(lk.com), np.array(lk.inertia)), S)
            m.addFrame(pin.Frame(f"link_{i + 1}", jid, S, pin.FrameType.OP_FRAME))
            self._S.append(S)
            prev, parent = S, jid
        j6, S6 = parent, self._S[-1]
        Rp = self.R_mount.T          # payload axes -> frame-6 axes
        P = S6 * pin.SE3(Rp, np.zeros(3))
        if cfg.payload.enabled:
            pl = cfg.payload
            m.appendBodyToJoint(j6, pin.Inertia(pl.mass, np.array(pl.com), np.array(pl.inertia)), P)
        m.addFrame(pin.Frame("flange", j6, S6, pin.FrameType.OP_FRAME))
        m.addFrame(pin.Frame("payload", j6, P, pin.FrameType.OP_FRAME))
        m.addFrame(pin.Frame("imu", j6, P * pin.SE3(np.eye(3), np.array(cfg.imu_point)), pin.FrameType.OP_FRAME))
        m.addFrame(pin.Frame("tcp", j6, P * pin.SE3(np.eye(3), np.array(cfg.tcp_point)), pin.FrameType.OP_FRAME))
        if armature is not None:
            m.armature = np.asarray(armature, dtype=float).copy()
        self.model = m
        self.data = m.createData()
        self.fid = {f.name: i for i, f in enumerate(m.frames)}

    # -- dynamics --------------------------------------------------------------------------
    def M_l(self, q) -> np.ndarray:
        """Joint-space inertia matrix by CRBA (symmetrised)."""
        M = pin.crba(self.model, self.data, np.asarray(q, float))
        return np.triu(M) + np.triu(M, 1).T

    def nle(self, q, dq) -> np.ndarray:
        """C(q,dq) dq + G(q) by RNEA."""
        return pin.nonLinearEffects(self.model, self.data, np.asarray(q, float), np.asarray(dq, float)).copy()

    def G(self, q) -> np.ndarray:
        """Gravity torque vector G(q) by RNEA."""
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, float)).copy()

    def coriolis_dq(self, q, dq) -> np.ndarray:
        """C(q,dq) dq."""
        return self.nle(q, dq) - self.G(q)

    def C(self, q, dq) -> np.ndarray:
        """Coriolis/centrifugal matrix (Pinocchio's Christoffel-consistent choice)."""
        return pin.computeCoriolisMatrix(self.model, self.data, np.asarray(q, float), np.asarray(dq, float)).copy()

    def rnea(self, q, dq, ddq) -> np.ndarray:
        """Inverse dynamics M ddq + C dq + G (incl. armature)."""
        return pin.rnea(self.model, self.data, np.asarray(q, float), np.asarray(dq, float),
                        np.asarray(ddq, float)).copy()

    def aba(self, q, dq, tau) -> np.ndarray:
        """Forward dynamics M^-1 (tau - C dq - G)."""
        return pin.aba(self.model, self.data, np.asarray(q, float), np.asarray(dq, float),
                       np.asarray(tau, float)).copy()

    def kinetic_energy(self, q, dq) -> float:
        return float(pin.computeKineticEnergy(self.model, self.data, np.asarray(q, float), np.asarray(dq, float)))

    def potential_energy(self, q) -> float:
        return float(pin.computePotentialEnergy(self.model, self.data, np.asarray(q, float)))

    # -- kinematics ------------------------------------------------------------------------
    def frame_placement(self, q, frame: str = "tcp") -> pin.SE3:
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
        return pin.updateFramePlacement(self.model, self.data, self.fid[frame]).copy()

    def fk(self, q, frame: str = "tcp"):
        """(position (3,), rotation (3,3)) of `frame` in the world (default: TCP)."""
        T = self.frame_placement(q, frame)
        return T.translation.copy(), T.rotation.copy()

    def jacobian(self, q, frame: str = "tcp") -> np.ndarray:
        """6 x n Jacobian [v; omega] of `frame`'s origin, world axes (LOCAL_WORLD_ALIGNED)."""
        return pin.computeFrameJacobian(self.model, self.data, np.asarray(q, float), self.fid[frame], _LWA).copy()

    @property
    def total_mass(self) -> float:
        return float(sum(I.mass for I in self.model.inertias))


# --------------------------------------------------------------------------------------------
# LuGre friction, vectorised over joints (Eq. 2.17, spec §3.6)
# --------------------------------------------------------------------------------------------

def lugre_g(v, Fc, Fs, vs):
    """Eq. (2.17b)."""
    return Fc + (Fs - Fc) * np.exp(-(v / vs) ** 2)


def lugre_zdot(z, v, Fc, Fs, vs, sigma0):
    """Eq. (2.17a)."""
    return v - sigma0 * np.abs(v) * z / lugre_g(v, Fc, Fs, vs)


def lugre_static(v, Fc, Fs, vs, sigma2):
    """Static map, Eq. (2.19)."""
    return lugre_g(v, Fc, Fs, vs) * np.sign(v) + sigma2 * v


def lugre_z_step(z, v, h, Fc, Fs, vs, sigma0):
    """Exact z update over h with v held (spec §3.6): z+ = z_ss + (z - z_ss) exp(-a h)."""
    g = lugre_g(v, Fc, Fs, vs)
    a = sigma0 * np.abs(v) / g
    zss = g * np.sign(v) / sigma0
    return zss + (z - zss) * np.exp(-a * h)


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


@dataclass(eq=False, slots=True)
class GroundTruth:
    t: float
    q_l: np.ndarray
    dq_l: np.ndarray
    ddq_l: np.ndarray
    q_m: np.ndarray
    dq_m: np.ndarray
    z: np.ndarray
    tcp_position: np.ndarray
    tcp_rotation: np.ndarray      # world <- TCP (= payload axes)
    tcp_velocity: np.ndarray      # world
    imu_position: np.ndarray
    imu_rotation: np.ndarray      # world <- IMU
    tcp_angular_velocity: np.ndarray = None   # world


@dataclass(eq=False, slots=True)
class Measurement:
    """One 1 kHz sample. Encoder fields motor side; *_load = divided by N (JointState scale)."""

    t: float
    step: int
    q_m: np.ndarray
    dq_m: np.ndarray
    q_m_load: np.ndarray
    dq_m_load: np.ndarray
    imu_gyro: np.ndarray          # rad/s, IMU axes
    imu_accel: np.ndarray         # specific force, m/s^2, IMU axes
    cg_position: np.ndarray       # latest delivered CompuGauge TCP position (NaN before the first)
    cg_stamp: float               # sample time of cg_position (NaN before the first)
    cg_new: bool                  # a new CompuGauge sample was delivered at this tick
    psd_xz: Optional[np.ndarray]  # (markers, 2) PSD marker coordinates, None when disabled
    tau_m: np.ndarray             # motor torque applied over the last interval (after limits)
    saturated: np.ndarray         # bool (n,) torque limit active
    brakes: np.ndarray            # bool (n,) motor shaft locked
    tripped: bool                 # over-speed trip engaged
    truth: GroundTruth


class FlexibleArm:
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
            Fm = Fm + self._s1 * lugre_zdot(self._w / self._s0, x[2 * n:3 * n], fr.Fc, fr.Fs, fr.vs, fr.sigma0)
        if self._load_lugre:
            Fl = self._wl
            if self._s1_on:
                Fl = Fl + self._s1 * lugre_zdot(self._wl / self._s0, self.N * x[3 * n:4 * n],
                                                fr.Fc, fr.Fs, fr.vs, fr.sigma0)
            return Fm, Fl
        return Fm, Fm

    def _zstep(self, w, v):
        """lugre_z_step in w = sigma0 z with precomputed constants over one sub-step with v held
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
                dz = lugre_zdot(self._w / self._s0, self._x[2 * n:3 * n], fr.Fc, fr.Fs, fr.vs, fr.sigma0)
                dzl = (lugre_zdot(self._wl / self._s0, self.N * self._x[3 * n:4 * n], fr.Fc, fr.Fs, fr.vs,
                                  fr.sigma0) if self._load_lugre else np.zeros(n))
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

    # -- sensors (seed App. A.4, spec §6.4/§6.6.2) ---------------------------------------------
    def _sense(self):
        n, x = self.n, self._x
        si = self._si
        xc = x[:4 * n].copy()
        qm, ql, dqm, dql = xc[:n], xc[n:2 * n], xc[2 * n:3 * n], xc[3 * n:]
        # load acceleration at t_k (a state function for the flexible model; last torque otherwise)
        Fm, Fl = self._bristle_cont(x)
        self._set_b(Fm, Fl)
        self._xs[:] = x
        self._f(4)
        ddql = self._Kl[4].copy()
        # motor encoder, 10000 counts/rev, backward-difference velocity (F25)
        r = self._enc_res
        q_enc = (np.rint(qm / r) if self._enc_round else np.floor(qm / r)) * r
        if self._enc_true_vel:
            dq_enc = dqm
        elif self._q_enc_prev is None:
            dq_enc = np.zeros(n)
        else:
            dq_enc = (q_enc - self._q_enc_prev) * self._inv_dt
        self._q_enc_prev = q_enc
        # kinematics of IMU and TCP
        m, d, fi, ft = self.robot.model, self._sd, self._fid_imu, self._fid_tcp
        pin.forwardKinematics(m, d, ql, dql, ddql)
        Ti = pin.updateFramePlacement(m, d, fi)
        Tt = pin.updateFramePlacement(m, d, ft)
        Ri = Ti.rotation
        imu6 = np.empty(6)
        imu6[:3] = pin.getFrameVelocity(m, d, fi, _LOCAL).angular          # omega^b = R^T omega
        imu6[3:] = pin.getFrameClassicalAcceleration(m, d, fi, _LOCAL).linear
        imu6[3:] -= self._g @ Ri                                            # f^b = R^T (a - g_s)
        imu6 += self._bias6
        if self._imu_noise:
            imu6 += self._L6 @ self._rng_imu.standard_normal(6)             # Table A.2, L xi
        if self._walk_on:
            self._bias6 = self._bias6 + self._walk6 * self._rng_imu.standard_normal(6)  # Eq. (4.3a,c)
        vel_tcp = pin.getFrameVelocity(m, d, ft, _LWA)
        v_tcp = vel_tcp.linear
        p_tcp = Tt.translation
        # CompuGauge (F22): sample every period, deliver after latency, quantised
        cg_new = False
        if self._cg_on:
            cg = si.compugauge
            if self.k % self._cg_every == 0:
                p = p_tcp + self._cg_bias + cg.noise_std * self._rng_cg.standard_normal(3)
                if cg.resolution > 0:
                    p = np.rint(p / cg.resolution) * cg.resolution
                self._cg_queue.append((self.k + self._cg_delay, self.t, p))
            q = self._cg_queue
            while q and q[0][0] <= self.k:
                _, self._cg_stamp, self._cg_last = q.popleft()
                cg_new = True
        psd_xz = None
        if si.psd.enabled:
            ax = {"x": [1, 2], "y": [0, 2], "z": [0, 1]}[si.psd.view_axis]
            mk = p_tcp + si.psd.markers_tcp_offset @ Ri.T
            psd_xz = mk[:, ax] + self._psd_std * self._rng_psd.standard_normal((mk.shape[0], 2))
        truth = GroundTruth(self.t, ql, dql, ddql, qm, dqm, self._w / self._s0, p_tcp, Tt.rotation, v_tcp,
                            Ti.translation, Ri, vel_tcp.angular.copy())
        self._meas = Measurement(self.t, self.k, q_enc, dq_enc, q_enc / self.N, dq_enc / self.N,
                                 imu6[:3], imu6[3:], self._cg_last, self._cg_stamp, cg_new, psd_xz,
                                 self._tau, self._sat, self._brakes.copy(), self.tripped, truth)

    def sense(self) -> Measurement:
        """Latest 1 kHz sample (taken at reset and after every step; no new random draws)."""
        if self._meas is None:
            raise RuntimeError("FlexibleArm.sense: sensors are disabled (sensors=False)")
        return self._meas


# --------------------------------------------------------------------------------------------
# nominal decoupled model (Eqs. 2.26-2.35)
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class JointTF:
    """Per-joint transfer functions (2.31), polynomial coefficients, highest power first."""

    den: np.ndarray
    mu: np.ndarray     # P_mu  tau_m -> q_m
    lu: np.ndarray     # P_lu  tau_m -> q_l
    mdl: np.ndarray    # P_mdl d_l -> q_m
    ldl: np.ndarray    # P_ldl d_l -> q_l


class DecoupledModel:
    """Nominal decoupled model (2.26)-(2.28) with Mn = diag(M_l(q0)); state-space (2.33)-(2.35)
    with interleaved per-joint states x_i = [q_mi, dq_mi, q_li, dq_li] and d_i = [d_mi, d_li]."""

    def __init__(self, cfg: FanucConfig, q0=None, robot: Optional[FanucRobot] = None):
        self.cfg = cfg
        self.robot = robot if robot is not None else FanucRobot(cfg)
        n = self.n = cfg.n
        self.q0 = np.array(cfg.nominal_posture if q0 is None else q0, dtype=float)
        d = cfg.drive
        self.N, self.Mm, self.KJ, self.DJ = (np.array(a) for a in (d.N, d.Mm, d.KJ, d.DJ))
        self.Dm, self.Dl = np.array(d.Dm), np.array(d.Dl)
        self.Mn = np.diag(self.robot.M_l(self.q0)).copy()
        self.A_i = np.zeros((n, 4, 4))
        self.Bu_i = np.zeros((n, 4, 1))
        self.Bd_i = np.zeros((n, 4, 2))
        self.tf = []
        for i in range(n):
            N, Mm, Mn, K, D, Dm, Dl = (self.N[i], self.Mm[i], self.Mn[i], self.KJ[i], self.DJ[i],
                                       self.Dm[i], self.Dl[i])
            self.A_i[i] = [[0, 1, 0, 0],                                   # Eq. (2.33)
                           [-K / (N ** 2 * Mm), -(Dm + D / N ** 2) / Mm, K / (N * Mm), D / (N * Mm)],
                           [0, 0, 0, 1],
                           [K / (N * Mn), D / (N * Mn), -K / Mn, -(D + Dl) / Mn]]
            self.Bu_i[i, 1, 0] = 1 / Mm
            self.Bd_i[i, 1, 0] = 1 / Mm
            self.Bd_i[i, 3, 1] = 1 / Mn
            Jd = Mm * (D + Dl) + Mn * (D / N ** 2 + Dm)                    # Eq. (2.32a)
            Jk = Mm * K + Mn * K / N ** 2 + (D + Dl) * Dm + D * Dl / N ** 2  # Eq. (2.32b)
            den = np.array([Mm * Mn, Jd, Jk, K * (Dm + Dl / N ** 2), 0.0])
            self.tf.append(JointTF(den, np.array([Mn, D + Dl, K]), np.array([D / N, K / N]),   # (2.31a-b)
                                   np.array([D / N, K / N]),                                  # (2.31c)
                                   np.array([Mm, D / N ** 2 + Dm, K / N ** 2])))              # (2.31d)
        self.A = _blkdiag(self.A_i)                                        # Eqs. (2.34)-(2.35)
        self.Bu = _blkdiag(self.Bu_i)
        self.Bd = _blkdiag(self.Bd_i)

    # -- frequencies ---------------------------------------------------------------------------
    @property
    def f_ar_approx(self) -> np.ndarray:
        """sqrt(K/Mn)/2pi, Hz (spec §5.4 derived)."""
        return np.sqrt(self.KJ / self.Mn) / (2 * np.pi)

    @property
    def f_r_approx(self) -> np.ndarray:
        return np.sqrt(self.KJ / self.Mn + self.KJ / (self.Mm * self.N ** 2)) / (2 * np.pi)

    def resonances(self) -> dict:
        """Exact anti-resonance (zeros of P_mu) and resonance (poles) per joint: f (Hz), zeta."""
        far, zar, fr, zr = [], [], [], []
        for t in self.tf:
            z = np.roots(t.mu)
            p = [r for r in np.roots(t.den) if abs(r) > 1e-9 and r.imag > 0]
            z = [r for r in z if r.imag > 0]
            far.append(abs(z[0]) / (2 * np.pi) if z else np.nan)
            zar.append(-z[0].real / abs(z[0]) if z else np.nan)
            fr.append(abs(p[0]) / (2 * np.pi) if p else np.nan)
            zr.append(-p[0].real / abs(p[0]) if p else np.nan)
        return {"f_ar": np.array(far), "zeta_ar": np.array(zar), "f_r": np.array(fr), "zeta_r": np.array(zr)}

    def freqresp(self, i: int, f_hz) -> dict:
        """Complex P_mu, P_lu, P_mdl, P_ldl of joint i at frequencies f_hz."""
        s = 2j * np.pi * np.asarray(f_hz, float)
        t = self.tf[i]
        den = np.polyval(t.den, s)
        return {k: np.polyval(getattr(t, k), s) / den for k in ("mu", "lu", "mdl", "ldl")}

    # -- stacking ------------------------------------------------------------------------------
    @staticmethod
    def stack_state(q_m, dq_m, q_l, dq_l) -> np.ndarray:
        """Eq. (2.28): x = [x_1; ...; x_n], x_i = [q_mi, dq_mi, q_li, dq_li]."""
        return np.column_stack([q_m, dq_m, q_l, dq_l]).reshape(-1)

    @staticmethod
    def unstack_state(x):
        X = np.asarray(x, float).reshape(-1, 4)
        return X[:, 0].copy(), X[:, 1].copy(), X[:, 2].copy(), X[:, 3].copy()

    @staticmethod
    def stack_disturbance(d_m, d_l) -> np.ndarray:
        """Eq. (2.30): interleaved [d_m1, d_l1, ..., d_mn, d_ln]."""
        return np.column_stack([d_m, d_l]).reshape(-1)

    def xdot(self, x, tau_m, d=None) -> np.ndarray:
        """Eq. (2.34): A x + Bu tau_m + Bd d."""
        out = self.A @ np.asarray(x, float) + self.Bu @ np.asarray(tau_m, float)
        if d is not None:
            out = out + self.Bd @ np.asarray(d, float)
        return out

    # -- fictitious disturbances (2.27) -----------------------------------------------------------
    def disturbances(self, state: FlexState, f_ext=None, d_ext_m=None, d_ext_l=None):
        """(d_m, d_l) of Eq. (2.27) for the truth plant of this config (LuGre friction recipe of
        §5.1 in place of Fmc sgn, Dm, Flc sgn; TE; +J^T f_ext; external d_fm, d_fl)."""
        cfg, n = self.cfg, self.n
        N, K, D = self.N, self.KJ, self.DJ
        qm, dqm, ql, dql, z, z_l = (np.asarray(getattr(state, k), float)
                                    for k in ("q_m", "dq_m", "q_l", "dq_l", "z", "z_l"))
        fr = cfg.friction
        if cfg.friction_enabled:
            zd = lugre_zdot(z, dqm, fr.Fc, fr.Fs, fr.vs, fr.sigma0)
            F = fr.sigma0 * z + fr.sigma1 * zd + fr.sigma2 * dqm              # Eq. (2.17c)
            if cfg.drive.load_friction_velocity == "load":
                vl = N * dql
                zdl = lugre_zdot(z_l, vl, fr.Fc, fr.Fs, fr.vs, fr.sigma0)
                Fl = fr.sigma0 * z_l + fr.sigma1 * zdl + fr.sigma2 * vl
            else:
                Fl = F
        else:
            F = Fl = np.zeros(n)
        r_l = np.array(cfg.drive.r_l)
        f_mot = (1 - r_l / N) * F                                               # spec §3.4
        f_load = r_l * Fl + self.Dl * dql + cfg.drive.Flc * np.tanh(dql / cfg.friction_sign_epsilon)
        if cfg.te.enabled:
            te = cfg.te
            ph = te.harmonic * qm + te.phase
            tq = K * te.amplitude * np.sin(ph) + D * te.amplitude * te.harmonic * dqm * np.cos(ph)
        else:
            tq = np.zeros(n)
        ext_m = np.zeros(n) if d_ext_m is None else np.asarray(d_ext_m, float)
        ext_l = np.zeros(n) if d_ext_l is None else np.asarray(d_ext_l, float)
        d_m = -(f_mot - self.Dm * dqm) + tq / N + ext_m                          # Eq. (2.27a)
        tau_s0 = K * (qm / N - ql) + D * (dqm / N - dql)
        jtf = np.zeros(n) if f_ext is None else self.robot.jacobian(ql).T @ np.asarray(f_ext, float)
        M = self.robot.M_l(ql)
        nle = self.robot.nle(ql, dql)
        MnMi = np.linalg.solve(M.T, np.diag(self.Mn)).T                          # Mn M^-1
        d_l = ((MnMi - np.eye(n)) @ (tau_s0 - self.Dl * dql)                     # Eq. (2.27b)
               - MnMi @ (nle + (f_load - self.Dl * dql) + jtf + tq - ext_l))
        return d_m, d_l


def _blkdiag(blocks) -> np.ndarray:
    r, c = blocks[0].shape
    out = np.zeros((r * len(blocks), c * len(blocks)))
    for i, b in enumerate(blocks):
        out[i * r:(i + 1) * r, i * c:(i + 1) * c] = b
    return out


def decoupled_model(cfg: Optional[FanucConfig] = None, q0=None,
                    robot: Optional[FanucRobot] = None) -> DecoupledModel:
    """Nominal decoupled form (2.26)-(2.35); Mn at q0 (default: cfg nominal posture = q_h)."""
    return DecoupledModel(cfg if cfg is not None else load_config(), q0, robot)
