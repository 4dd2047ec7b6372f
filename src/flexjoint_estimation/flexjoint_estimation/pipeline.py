"""Estimator pipeline: the ROS-free per-sample path shared by the node, the offline replay and tests.

Spec ../shared/spec/02-single-joint-estimation.md (§3-§5 filters, §6.2 configurations). The node
(``estimator_node``) only converts messages into the plain values pushed here and publishes what
comes out; ``replay offline`` pushes the very same values read from a bag, in stamp order. With
complete input both paths therefore compute bit-identical estimates.

What happens here, per pushed stream part (stamp t in ns):

* **Assembly by stamp.** Parts of one sample (joint_states, load/imu_1, load/imu_2, optionally a
  separate gyro topic and, for the DKF, effort_command = u_s(k) answering that stamp) are paired
  by their header stamp and processed strictly in stamp order. A part is given up as soon as its
  stream delivered a later stamp (lost), or when joint_states is ``max_wait_s`` ahead. A stream
  that missed ``missing_after_s`` worth of samples in a row is not waited for any more (no
  latency once it is known to be missing). joint_states itself is always waited for (bounded by
  ``max_pending``): without the motor encoder there is no sample to estimate.
* **Bad input.** NaN / non-finite values, wrong joint names, late samples: the affected sample is
  coasted (prediction only, so the filter's time base stays on the stamps) or skipped, with an
  event (kind, level, text) for the diagnostics. A stamp more than ``time_jump_s`` *before* the
  last processed one (restarted plant / bag) re-initialises everything; a motor-encoder reading
  more than ``reinit_jump_rad`` (load side) away from the predicted load angle (the plant was
  reset while time ran on) re-initialises the filter.
* **Missing streams → fallback.** If a channel needed by the configured filter has had no valid
  value for ``missing_after_s``: no gyro → the -A variant of the same family (DKF-AG → DKF-A,
  KKF-AG → KKF-A); no torque for the DKF → the KKF with the same sensors; no accelerometer pair →
  the Torsion baseline theta_m_s / N (spec §6.2). The state is handed over (shared states keep
  their estimate and variance). When the channel returns, the configured filter takes over again.
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field, fields
from typing import Optional

import numpy as np

from .adaptation import AdaptationConfig, DeflectionNoise, DeflectionNoiseConfig
from .dkf import DKF, DKFConfig, DKF_M0
from .health import HealthReport, InnovationMonitor
from .kkf import KKF, KKFConfig, KKF_M0, TABLE_3_1

__all__ = ["FILTERS", "R11_MODES", "EstimatorSettings", "ModelInfo", "Estimate", "EstimatorCore",
           "deflection_noise", "monitor_noise",
           "build_filter", "model_from_settings", "parse_floats", "parse_scale",
           "PARAM_DOC", "DEBUG_FIELDS"]

FILTERS = ("kkf_ag", "kkf_a", "dkf_ag", "dkf_a", "torsion")
R11_MODES = ("deflection", "fixed")
TOPIC_KEYS = ("js", "imu1", "imu2", "gyro", "cmd")
# layout of the debug output (JointState names / CSV columns); absent entries are NaN
DEBUG_FIELDS = ("b_a", "b_v", "var_theta_l", "var_dtheta_l", "R_1", "R_2", "R_3",
                "Q_1", "Q_2", "Q_3", "coasted")

PARAM_DOC = {
    "filter": "kkf_ag | kkf_a | dkf_ag | dkf_a | torsion (spec 02 §6.2; -ag uses the gyro)",
    "joint_names": "the estimated joint (picked by name from joint_states / effort_command)",
    "config_file": "model YAML for N, R_a, Ts and the DKF nominal model (empty: packaged default)",
    "config_overrides": "YAML mapping merged over the model YAML, e.g. '{sensors: {R_a: 0.25}}'",
    "beta": "KKF pre-filter factor, alpha = 2 pi beta f_b (spec §4.2); 1 in Exp. A, 0.5 in B/C",
    "fb_hz": "bandwidth f_b of G_m2l (Hz), spec §1.5",
    "alpha_convention": "two_pi_beta_fb (primary) | beta_fb_rad_s (spec §4.2 alternative)",
    "prefilter": "KKF pre-filter discretisation: foh (spec §4.5) | tustin | zoh",
    "Q": "process-noise diagonal, comma separated; empty: Table 3.1 for the variant "
         "(DKF: n_u, n_ba[, n_bv]; KKF: n_al, n_ba[, n_bv])",
    "R": "measurement-noise diagonal, comma separated; empty: Table 3.1 "
         "(DKF: n_sm[, n_vl], n_al; KKF: n_lf[, n_vl])",
    "M0": "initial covariance diagonal, comma separated; empty: spec §3.6 / §4.8",
    "nominal_scale": "DKF nominal-model factors for parametric-error studies, e.g. 'Jl=1.2,kj=1.2'",
    "adapt_R": "adapt R by Eq. (3.14) (the seed's Exp. B/C)",
    "adapt_Q": "adapt Q by Eq. (3.12) (not in the seed's experiments)",
    "N_R": "R moving-average window (samples), spec §5.6: 1000 chirp, 5000 tracking",
    "N_Q": "Q moving-average window (samples)",
    "N_start": "Remark 3.4 schedule: window before t_switch_s (0: off)",
    "t_switch_s": "end of the start phase (s after (re)initialisation): the N_start window of "
                  "Eq. 3.14, and R11 at its floor before the measured R11 (R11_mode deflection)",
    "adapt_mode": "full (Eq. 3.14) | diag (drop off-diagonals), spec §5.7",
    "adapt_bounded": "apply the spec §5.7 positive-definiteness / bounds projection",
    "R_cap_profile": "R cap: envelope (Fig. 3.7 axes) | safe (1e3 x R(1)) | none",
    "floor_factor": "covariance floor = factor x initial diagonal (spec §5.7)",
    "joseph": "Joseph-form covariance update",
    "steady_state_tol": "freeze the gain once the covariance settles to this relative tolerance "
                        "(0: off, the seed's exact time-varying form; ignored with adaptation)",
    "gyro_topic": "separate gyro topic (sensor_msgs/Imu, angular_velocity.z); empty: load/imu_1",
    "missing_after_s": "a stream silent (in stamp time) this long is missing: fallback filter",
    "time_jump_s": "a stamp this far before the last processed one means a restart: re-initialise",
    "reinit_jump_rad": "motor encoder / N this far (rad) from the predicted load angle means the "
                       "plant was reset: re-initialise (0: off)",
    "max_wait_s": "a missing part of a sample is waited for until joint_states is this far ahead "
                  "(stamp time); a stream that missed missing_after_s of samples in a row is not "
                  "waited for any more",
    "max_pending": "samples kept waiting for incomplete parts before they are processed anyway",
    "debug_every": "publish load_estimate/debug every n-th sample (0: never)",
    "R11_mode": "KKF-AG pseudo-measurement variance R11: deflection (measured from the data: the "
                "long-run variance of theta_m/N - theta_l, adaptation.DeflectionNoise; a floor "
                "under Eq. 3.14 when adapt_R) | fixed (R as given, Table 3.1 by default)",
    "R11_prior": "R11 (rad^2) before the data have shown a full window of motion (R11_mode "
                 "deflection); 1e-5 = sigma^2 tau_c / Ts for sigma 0.4 mrad, tau_c 0.1 s",
    "deflection_window_s": "data window of the R11 estimate (s)",
    "deflection_max_lag_s": "longest lag of the R11 estimate (s): beyond the deflection's "
                            "correlation time",
    "encoder_range_rad": "joint_states positions beyond +-this (rad, load side) are not a reading: "
                         "rejected and counted (the gyro and accelerometer ranges come from the "
                         "model YAML, sensors.gyro_range / accel_range)",
    "estimate_range_rad": "an estimate this far (rad) from theta_m/N, or non-finite, is not "
                          "published: the filter is re-initialised",
    "pair_tolerance_s": "parts of one sample (joint_states, IMUs, command) are paired when their "
                        "stamps differ by at most this (s); 0: half the measured sample period",
    "reset_keeps_priors": "a reset (service, restart) keeps the bias estimates and the measured R11 "
                          "as the next run's prior (false: a reset is a fresh start, as a new node)",
}

# Declared ranges (inclusive) of the numeric parameters: validate() checks them and the node
# declares them as FloatingPointRange / IntegerRange, so `ros2 param describe` shows them.
PARAM_RANGES = {
    "beta": (1e-3, 100.0), "fb_hz": (1e-3, 1e4), "N_R": (1.0, 1e9), "N_Q": (1.0, 1e9),
    "N_start": (0.0, 1e9), "t_switch_s": (0.0, 1e4), "floor_factor": (1e-12, 1.0),
    "steady_state_tol": (0.0, 1.0), "missing_after_s": (1e-4, 1e3), "time_jump_s": (1e-4, 1e6),
    "reinit_jump_rad": (0.0, 1e3), "max_wait_s": (1e-4, 1e3), "max_pending": (1, 10_000_000),
    "debug_every": (0, 1_000_000), "R11_prior": (1e-15, 1.0), "deflection_window_s": (0.01, 3600.0),
    "deflection_max_lag_s": (1e-3, 600.0), "encoder_range_rad": (1e-3, 1e9),
    "estimate_range_rad": (1e-6, 1e6), "pair_tolerance_s": (0.0, 1.0),
}


def parse_floats(text) -> Optional[tuple]:
    """'1e-4, 1e-2' -> (1e-4, 1e-2); '' / None / [] -> None (use the defaults)."""
    if text is None:
        return None
    if isinstance(text, (list, tuple)):
        vals = tuple(float(v) for v in text)
        return vals or None
    text = str(text).strip().strip("[]")
    if not text:
        return None
    try:
        return tuple(float(v) for v in text.replace(";", ",").split(",") if v.strip())
    except ValueError:
        raise ValueError(f"expected comma-separated numbers, got {text!r}") from None


_SCALE_KEYS = {"Jm": "J_m", "Jl": "J_l", "kj": "k_j", "dj": "d_j", "dm": "d_m", "dl": "d_l"}


def parse_scale(text: str) -> dict:
    """'Jl=1.2,kj=1.2' -> {'J_l': 1.2, 'k_j': 1.2} (DKF nominal-model factors)."""
    out = {}
    for item in filter(None, (p.strip() for p in str(text or "").split(","))):
        if "=" not in item:
            raise ValueError(f"nominal_scale item {item!r} is not name=factor")
        k, v = (s.strip() for s in item.split("=", 1))
        key = _SCALE_KEYS.get(k, k if k in _SCALE_KEYS.values() else None)
        if key is None:
            raise ValueError(f"nominal_scale: unknown parameter {k!r} (use {', '.join(_SCALE_KEYS)})")
        f = float(v)
        if not (math.isfinite(f) and f > 0):
            raise ValueError(f"nominal_scale factor for {k} must be > 0, got {v!r}")
        out[key] = f
    return out


@dataclass
class EstimatorSettings:
    """Every tunable of the estimator; the node declares one ROS parameter per field."""

    filter: str = "kkf_ag"
    joint_names: list = field(default_factory=lambda: ["joint1"])
    config_file: str = ""
    config_overrides: str = ""
    beta: float = 1.0
    fb_hz: float = 16.5
    alpha_convention: str = "two_pi_beta_fb"
    prefilter: str = "foh"
    Q: str = ""
    R: str = ""
    M0: str = ""
    nominal_scale: str = ""
    adapt_R: bool = False
    adapt_Q: bool = False
    N_R: float = 1000.0
    N_Q: float = 1000.0
    N_start: float = 0.0
    t_switch_s: float = 1.0
    adapt_mode: str = "full"
    adapt_bounded: bool = True
    R_cap_profile: str = "envelope"
    floor_factor: float = 1e-2
    joseph: bool = False
    steady_state_tol: float = 0.0
    gyro_topic: str = ""
    missing_after_s: float = 0.1
    time_jump_s: float = 0.5
    reinit_jump_rad: float = 0.05
    max_wait_s: float = 5.0
    max_pending: int = 10000
    debug_every: int = 10
    R11_mode: str = "deflection"
    R11_prior: float = 1e-5
    deflection_window_s: float = 10.0
    deflection_max_lag_s: float = 1.0
    encoder_range_rad: float = 1e4
    estimate_range_rad: float = 0.5
    pair_tolerance_s: float = 0.0
    reset_keeps_priors: bool = True

    @classmethod
    def from_mapping(cls, d: dict) -> "EstimatorSettings":
        """Build from a plain mapping (YAML / CLI -p name=value), coercing types; unknown keys
        raise ValueError naming the key."""
        kw = {}
        types = {f.name: f.type for f in fields(cls)}
        for k, v in (d or {}).items():
            if k not in types:
                raise ValueError(f"unknown estimator parameter {k!r} (known: {', '.join(types)})")
            kw[k] = _coerce(k, types[k], v)
        s = cls(**kw)
        s.validate()
        return s

    def to_mapping(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def validate(self) -> None:
        for nm, (lo, hi) in PARAM_RANGES.items():
            v = getattr(self, nm)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"{nm} must be a finite number in [{lo:g}, {hi:g}], got {v!r}")
        for nm in ("Q", "R", "M0"):
            vals = parse_floats(getattr(self, nm))
            if vals is not None and not all(math.isfinite(v) and v > 0 for v in vals):
                raise ValueError(f"{nm} entries must be finite variances > 0, got {getattr(self, nm)!r}")
        if self.filter not in FILTERS:
            raise ValueError(f"filter must be one of {FILTERS}, got {self.filter!r}")
        if not self.joint_names or len(self.joint_names) != 1:
            raise ValueError(f"joint_names must name exactly one joint, got {self.joint_names!r}")
        for nm in ("missing_after_s", "time_jump_s", "max_wait_s"):
            if not getattr(self, nm) > 0:
                raise ValueError(f"{nm} must be > 0")
        if self.reinit_jump_rad < 0 or self.max_pending < 1 or self.debug_every < 0:
            raise ValueError("reinit_jump_rad >= 0, max_pending >= 1 and debug_every >= 0 required")
        if self.R11_mode not in R11_MODES:
            raise ValueError(f"R11_mode must be one of {R11_MODES}, got {self.R11_mode!r}")
        if not (math.isfinite(self.R11_prior) and self.R11_prior > 0):
            raise ValueError(f"R11_prior must be a finite variance > 0, got {self.R11_prior!r}")
        DeflectionNoiseConfig(self.deflection_window_s, self.deflection_max_lag_s)
        parse_floats(self.Q), parse_floats(self.R), parse_floats(self.M0)
        parse_scale(self.nominal_scale)
        self.adaptation()          # validates the adaptation switches

    def adaptation(self) -> Optional[AdaptationConfig]:
        if not (self.adapt_R or self.adapt_Q):
            return None
        return AdaptationConfig(adapt_R=bool(self.adapt_R), adapt_Q=bool(self.adapt_Q),
                                N_R=float(self.N_R), N_Q=float(self.N_Q),
                                N_start=float(self.N_start) if self.N_start > 0 else None,
                                t_switch_s=float(self.t_switch_s), mode=self.adapt_mode,
                                bounded=bool(self.adapt_bounded),
                                floor_factor=float(self.floor_factor),
                                R_cap_profile=self.R_cap_profile)


def _coerce(name, typ, v):
    typ = typ if isinstance(typ, str) else getattr(typ, "__name__", str(typ))
    if typ == "bool":
        if isinstance(v, str):
            if v.lower() in ("true", "1", "yes", "on"):
                return True
            if v.lower() in ("false", "0", "no", "off", ""):
                return False
            raise ValueError(f"parameter {name} must be true/false, got {v!r}")
        return bool(v)
    if typ == "float":
        return float(v)
    if typ == "int":
        f = float(v)
        if not f.is_integer():
            raise ValueError(f"parameter {name} must be an integer, got {v!r}")
        return int(f)
    if typ == "list":
        if isinstance(v, str):
            return [p.strip() for p in v.strip("[]").split(",") if p.strip()]
        return [str(x) for x in v]
    if isinstance(v, (list, tuple)):                  # Q/R/M0 given as a YAML list
        return ",".join(repr(float(x)) for x in v)
    return "" if v is None else str(v)


@dataclass(frozen=True)
class ModelInfo:
    """What the estimator takes from the plant parameter file (one source, DESIGN §2)."""

    N: float
    R_a: float
    Ts: float
    nominal: dict                       # J_m, J_l, k_j, d_j, d_m, d_l, N (DKF model, scaled)
    gyro_range: float = math.inf        # rad/s, sensors.gyro_range: a reading beyond is rejected
    accel_range: float = math.inf       # m/s^2 per accelerometer, sensors.accel_range
    # the period the covariances are given at, when Ts is the data's measured period (``at_rate``);
    # nan: Ts itself
    Ts_ref: float = math.nan

    def at_rate(self, Ts: float) -> "ModelInfo":
        """The same model run at the data's sample period: the KKF is kinematic and the DKF's
        model continuous, so both are discretised (ZOH) at Ts; the bias random walks, given per
        sample at Ts_ref, scale with Ts / Ts_ref (sensor noise is per sample and does not)."""
        from dataclasses import replace
        ref = self.Ts if self.Ts_ref != self.Ts_ref else self.Ts_ref
        return replace(self, Ts=float(Ts), Ts_ref=ref)


RATE_SAMPLES = 20            # joint_states intervals whose median is the measured sample period


def rate_differs(Ts_data: float, Ts: float) -> bool:
    """A measured period more than 1 % off the model's: the filters must be discretised anew."""
    return abs(Ts_data / Ts - 1.0) > 0.01


def measured_period(stamps_ns) -> float:
    """Median stamp interval (s) of a joint_states stream (robust to lost samples and jitter)."""
    t = np.unique(np.asarray(stamps_ns, dtype=np.int64))
    return float(np.median(np.diff(t))) * 1e-9 if t.size > 2 else math.nan


def model_from_settings(s: EstimatorSettings) -> ModelInfo:
    import yaml

    from flexjoint_sim.params import load_single_joint_config
    ov = yaml.safe_load(s.config_overrides) if s.config_overrides else None
    if ov is not None and not isinstance(ov, dict):
        raise ValueError(f"config_overrides must be a mapping, got {s.config_overrides!r}")
    cfg = load_single_joint_config(s.config_file or None, ov)
    p = cfg.plant
    nominal = dict(J_m=p.Jm, J_l=p.Jl, k_j=p.kj, d_j=p.dj, d_m=p.dm, d_l=p.dl, N=p.N)
    for k, f in parse_scale(s.nominal_scale).items():
        nominal[k] *= f
    return ModelInfo(N=float(p.N), R_a=float(cfg.sensors.R_a), Ts=float(cfg.Ts), nominal=nominal,
                     gyro_range=float(cfg.sensors.gyro_range), accel_range=float(cfg.sensors.accel_range))


def _variant(vals: Optional[tuple], primary: str, kind: str, which: str):
    """Covariance override of the primary filter, reduced to a fallback variant of the same
    family (drop the gyro entries); other families use their defaults."""
    if vals is None or kind == primary:
        return vals
    if primary[:3] != kind[:3] or not (primary.endswith("_ag") and kind.endswith("_a")):
        return None
    v = list(vals)
    if kind.startswith("kkf"):           # Q (n_al, n_ba, n_bv), R (n_lf, n_vl), M0 5 states
        return tuple(v[:-1])
    if which == "R":                     # DKF R (n_sm, n_vl, n_al) -> (n_sm, n_al)
        return (v[0], v[2])
    return tuple(v[:-1])                 # DKF Q (n_u, n_ba, n_bv), M0 6 states


def build_filter(kind: str, s: EstimatorSettings, model: ModelInfo):
    """The core filter object of a configuration (None for the Torsion baseline)."""
    if kind == "torsion":
        return None
    Q = _variant(parse_floats(s.Q), s.filter, kind, "Q")
    ratio = model.Ts / model.Ts_ref if model.Ts_ref == model.Ts_ref else 1.0
    if ratio != 1.0:                      # bias random walks per sample scale with the period
        if Q is None:
            Q = (KKFConfig(use_gyro=kind == "kkf_ag").default_Q() if kind.startswith("kkf") else
                 DKFConfig.from_plant(model.nominal, use_gyro=kind == "dkf_ag").default_Q())
        Q = (Q[0],) + tuple(q * ratio for q in Q[1:])
    R = _variant(parse_floats(s.R), s.filter, kind, "R")
    M0 = _variant(parse_floats(s.M0), s.filter, kind, "M0")
    sst = float(s.steady_state_tol) if s.steady_state_tol > 0 else None
    ad = s.adaptation()
    if kind.startswith("kkf"):
        return KKF(KKFConfig(N=model.N, beta=s.beta, fb_hz=s.fb_hz,
                             alpha_convention=s.alpha_convention, use_gyro=kind == "kkf_ag",
                             Ts=model.Ts, Q=Q, R=R, prefilter=s.prefilter, M0=M0, adaptation=ad,
                             joseph=s.joseph, steady_state_tol=sst))
    if kind.startswith("dkf"):
        return DKF(DKFConfig.from_plant(model.nominal, use_gyro=kind == "dkf_ag", Ts=model.Ts,
                                        Q=Q, R=R, M0=M0, adaptation=ad, joseph=s.joseph,
                                        steady_state_tol=sst))
    raise ValueError(f"unknown filter {kind!r}")


@dataclass(slots=True)
class Estimate:
    """One published estimate (a-posteriori x(k), or the prior when the sample was coasted)."""

    t_ns: int
    theta_l: float
    dtheta_l: float
    b_a: float
    b_v: float
    var_theta_l: float
    var_dtheta_l: float
    R_diag: tuple
    Q_diag: tuple
    mode: str
    coasted: bool

    def debug_values(self) -> list:
        r = list(self.R_diag[:3]) + [math.nan] * (3 - min(3, len(self.R_diag)))
        q = list(self.Q_diag[:3]) + [math.nan] * (3 - min(3, len(self.Q_diag)))
        return [self.b_a, self.b_v, self.var_theta_l, self.var_dtheta_l] + r + q + \
            [1.0 if self.coasted else 0.0]


_NAN = math.nan


def _finite(v) -> bool:
    return v is not None and math.isfinite(v)


class EstimatorCore:
    """Stamp-ordered sample assembly + filter + fallbacks (see the module docstring).

    ``push(key, t_ns, data)`` with key and data:
      'js'   : (names, positions, velocities)      joint_states (load-side scale)
      'imu1' : (gyro_z, gyro_valid, acc_x)          load/imu_1 (gyro_valid: covariance[0] != -1)
      'imu2' : acc_x                                load/imu_2
      'gyro' : gyro_z                               separate gyro topic (gyro_topic set)
      'cmd'  : (names, efforts)                     effort_command, stamp = sample it answers
    returns the list of Estimates completed by that part (in stamp order). Events for the
    diagnostics accumulate in ``events`` as (kind, level, text); the caller drains them.
    """

    def __init__(self, settings: EstimatorSettings, model: Optional[ModelInfo] = None):
        settings.validate()
        self.s = settings
        self.model = model if model is not None else model_from_settings(settings)
        self.N = self.model.N
        self.R_a = self.model.R_a
        self.joint = settings.joint_names[0]
        self.primary = settings.filter
        self.needs_cmd = self.primary.startswith("dkf")
        self.topics = ["js"] if self.primary == "torsion" else \
            ["js", "imu1", "imu2"] + (["gyro"] if settings.gyro_topic else []) + \
            (["cmd"] if self.needs_cmd else [])
        self._topic_set = frozenset(self.topics)
        self.missing_ns = int(round(settings.missing_after_s * 1e9))
        self._set_timing()
        self.wait_ns = int(round(settings.max_wait_s * 1e9))
        self.jump_ns = int(round(settings.time_jump_s * 1e9))
        self.enc_range = settings.encoder_range_rad * self.N       # motor side
        p = self.primary
        self._needed = [] if p == "torsion" else \
            ["acc"] + (["gyro"] if p.endswith("_ag") else []) + (["u"] if p.startswith("dkf") else [])
        self._inv2Ra = 1.0 / (2.0 * self.R_a)
        self._diag_cache = {}
        self.filters: dict = {}
        # build every filter this configuration can run now, so bad numbers (beta, R, Q, M0,
        # nominal_scale) are refused at start-up with the reason, not on the first sample
        for kind in reachable(p):
            self._filter_new(kind)
        self.defl = deflection_noise(settings, self.model)
        # health (health.py): the R11 in use against the measured error power of theta_m/N, and
        # the innovation statistics of the configured filter
        self.defl_ref = self.defl if self.defl is not None else monitor_noise(settings, self.model)
        self.monitor = None
        self._follows_motor = False
        # start phase (the seed's Remark 3.4 t_switch): the biases are unknown (M0) and only the
        # tight encoder pseudo-measurement makes them observable quickly, so R11 stays at its
        # floor for t_switch_s after every (re)initialisation, then the measured value applies
        self.events: list = []
        self.counts: dict = {}
        self._names_cache: dict = {}
        self.reset_all()

    def _set_timing(self) -> None:
        Ts = self.model.Ts
        self.stall_samples = max(1, int(round(self.s.missing_after_s / Ts)))
        self.Ts_ns = Ts * 1e9
        tol = self.s.pair_tolerance_s if self.s.pair_tolerance_s > 0 else 0.5 * Ts
        self.pair_tol_ns = int(round(tol * 1e9)) - 1 if self.s.pair_tolerance_s <= 0 else int(round(tol * 1e9))
        self.max_coast = max(1, int(round(self.s.time_jump_s / Ts)))
        self.n_switch = int(round(self.s.t_switch_s / Ts))

    def _rediscretise(self, Ts: float, t: int) -> None:
        """The data's measured period differs from the model's: rebuild every filter at it."""
        old = self.model.Ts
        self.model = self.model.at_rate(Ts)
        self._event("rate", f"joint_states arrive every {Ts * 1e3:.4g} ms ({1 / Ts:.4g} Hz), the model "
                            f"says Ts = {old * 1e3:.4g} ms: the filters are discretised at the data's "
                            f"period from t={t * 1e-9:.3f} s (re-initialised)")
        self.filters = {}
        for kind in reachable(self.primary):
            self._filter_new(kind)
        self.defl = deflection_noise(self.s, self.model)
        self.defl_ref = self.defl if self.defl is not None else monitor_noise(self.s, self.model)
        self.monitor = None
        self._set_timing()
        self.active = None

    # ------------------------------------------------------------------ state
    def reset_all(self) -> None:
        """Forget everything (service reset / restart): next sample initialises the filter.
        What describes the sensors, not the run, is kept as the next run's prior: the measured
        R11 (its data window restarts) and the bias estimates b_a, b_v with their variances (a
        plant reset moves the joint, not the gyro's or the accelerometers' bias; re-learning them
        from M0 in every 4 s ILC iteration costs more than the estimator gains)."""
        keep = self.s.reset_keeps_priors
        self._keep_bias = self._bias_state() if keep and getattr(self, "filters", None) else None
        self._bias_restored = False
        if self.defl_ref is not None:
            self.defl_ref.restart() if keep else self.defl_ref.reset()
        if getattr(self, "monitor", None) is not None:
            self.monitor.reset()
        self.pending: dict = {}
        self.order: list = []
        self._future: list = []            # parts stamped far ahead of the stream (_quarantine)
        self.streak: dict = {k: 0 for k in self.topics}
        self.last_seen: dict = {}
        self.newest_js = -1
        self.last_t = -1
        self.t_start = None
        self.last_valid: dict = {}
        self.mode = self.primary
        self.active = None
        self.missing_state: dict = dict(gyro=False, acc=False, u=False)
        self._last_th = None
        self._last_acc = 0.0
        self._last_u = 0.0
        self._prev_t = None                # stamp of the last processed sample (gaps are coasted)
        self._periods: list = []           # first joint_states intervals (the measured rate)
        self.lost = 0

    def _out_of_range(self, what: str, v: float, rng: float, t: int) -> None:
        self._event("out_of_range", f"{what} reading {v:.6g} is outside the sensor range +-{rng:g} "
                                    f"at t={t * 1e-9:.6f} s; rejected (sample coasted)")

    def _event(self, kind: str, text: str, level: str = "warn") -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        self.events.append((kind, level, text))

    def _filter_new(self, kind: str):
        if kind != "torsion" and kind not in self.filters:
            try:
                self.filters[kind] = build_filter(kind, self.s, self.model)
            except ValueError as e:
                raise ValueError(f"estimator parameters refused ({kind}): {e}") from None

    def _filter(self, kind: str):
        f = self.filters.get(kind)
        if f is None and kind != "torsion":
            f = self.filters[kind] = build_filter(kind, self.s, self.model)
        return f

    def _bias_state(self) -> Optional[dict]:
        """{name: (value, variance)} of the running filter's bias states (a-priori), or None."""
        f = getattr(self, "active", None)
        if f is None or not getattr(f, "initialised", False):
            return getattr(self, "_keep_bias", None)
        xs, Ms = f.kf._xo, f.kf._M.diagonal()
        out = {}
        for j, n in enumerate(f.state_names):
            if n in ("neg_b_a", "b_a", "b_v"):
                out["b_a" if n != "b_v" else "b_v"] = ((-xs[j] if n == "neg_b_a" else xs[j]), Ms[j])
        return out or None

    def _restore_bias(self, f) -> None:
        """After a filter's (re)initialisation following a reset: start its bias states from the
        kept estimates (variance as estimated, at most the M0 value)."""
        kb = self._keep_bias
        self._bias_restored = bool(kb)
        if not kb:
            return
        kf = f.kf
        for j, n in enumerate(f.state_names):
            key = "b_v" if n == "b_v" else ("b_a" if n in ("neg_b_a", "b_a") else None)
            if key in kb:
                v, var = kb[key]
                kf._xo[j] = -v if n == "neg_b_a" else v
                kf._M[j, :] = 0.0
                kf._M[:, j] = 0.0
                kf._M[j, j] = min(max(var, 1e-12), kf.M1[j, j])

    def _apply_R11(self, f) -> None:
        """Put the measured pseudo-measurement variance into a KKF (a floor under Eq. 3.14)."""
        if self.defl is None or not isinstance(f, KKF):
            return
        start = f.kf.k < self.n_switch and not self._bias_restored    # biases from M0: start phase
        v = self.defl.floor if start else self.defl.value
        R = f.kf._R
        if R[0, 0] != v and (f.adapter is None or R[0, 0] < v):
            R = R.copy()
            R[0, 0] = v
            f.kf.set_R(R)

    # ------------------------------------------------------------------ assembly
    def push(self, key: str, t: int, data) -> list:
        if key not in self._topic_set:
            return []
        ref = max(self.newest_js, self.last_t)
        if ref >= 0 and t - ref > self.jump_ns:
            return self._quarantine(key, t, data, ref)
        if key == "js" and self._future:
            q, self._future = self._future, []
            self._event("future_stamp", f"{len(q)} part(s) stamped {(q[0][1] - ref) * 1e-9:.3f} s ahead of "
                                        f"the stream (first {q[0][0]} at t={q[0][1] * 1e-9:.6f} s) were "
                                        "discarded: the stream went on from where it was")
        if t <= self.last_t:
            if t < self.last_t - self.jump_ns:
                self._event("time_backwards",
                            f"{key} stamp {t * 1e-9:.6f} s is {(self.last_t - t) * 1e-9:.3f} s before the "
                            f"last processed {self.last_t * 1e-9:.6f} s (restart?): re-initialising the filter")
                self.reset_all()
            else:
                self._event("late_sample", f"{key} for t={t * 1e-9:.6f} s arrived after that sample "
                                           "was processed; ignored")
                self.streak[key] = 0                  # the stream is alive: wait for it again
                return []
        if self.pair_tol_ns > 0 and t not in self.pending and self.pending:
            t = self._pair(key, t)
        parts = self.pending.get(t)
        if parts is None:
            parts = self.pending[t] = {}
            heapq.heappush(self.order, t)
        parts[key] = data
        self.streak[key] = 0
        if t > self.last_seen.get(key, -1):
            self.last_seen[key] = t
        if key == "js" and t > self.newest_js:
            self.newest_js = t
        return self._drain()

    def _pair(self, key: str, t: int) -> int:
        """Stamp under which a part is filed: a sample's parts need not carry identical stamps
        (an IMU stamped 0.3 ms after the encoder), only stamps within pair_tol_ns. A part joins
        the nearest pending joint_states sample within the tolerance; joint_states takes in the
        parts that came before it under their own stamps."""
        tol, pending = self.pair_tol_ns, self.pending
        near = [tk for tk in pending if abs(tk - t) <= tol]
        if not near:
            return t
        if key != "js":
            with_js = [tk for tk in near if "js" in pending[tk] and key not in pending[tk]]
            return min(with_js, key=lambda tk: abs(tk - t)) if with_js else t
        parts = pending.setdefault(t, {})
        if len(parts) == 0:
            heapq.heappush(self.order, t)
        for tk in near:
            if "js" not in pending[tk]:
                for k, v in pending.pop(tk).items():     # heap entry dropped lazily in _drain
                    parts.setdefault(k, v)
        return t

    FUTURE_CONFIRM = 3         # joint_states samples that make a jump forward in time real

    def _quarantine(self, key, t, data, ref) -> list:
        """A part stamped more than time_jump_s ahead of the stream: held, not adopted. It is
        discarded when the stream goes on where it was; it is adopted (with a re-initialisation,
        like a restart) only when FUTURE_CONFIRM joint_states samples continue from it."""
        q = self._future
        if q and t < q[-1][1] - self.jump_ns:                  # not consistent with the held ones
            q.clear()
        q.append((key, t, data))
        if sum(1 for k, _, _ in q if k == "js") < self.FUTURE_CONFIRM:
            return []
        self._event("time_forward", f"stamps jumped {(q[0][1] - ref) * 1e-9:.3f} s forward and "
                                    f"{self.FUTURE_CONFIRM} joint_states samples continued from there: "
                                    "re-initialising the filter")
        held, self._future = sorted(q, key=lambda it: it[1]), []
        self.reset_all()
        out = []
        for k, tk, d in held:
            out += self.push(k, tk, d)
        return out

    def _drain(self) -> list:
        """Process pending samples in stamp order. A missing part is waited for unless its
        stream delivered a later stamp (lost), has missed the last ``stall_samples`` samples
        in a row (stalled/absent: no waiting, no latency), or the newest stamp seen is
        ``missing_after_s`` ahead (waited long enough)."""
        out = []
        order, pending, streak, last_seen = self.order, self.pending, self.streak, self.last_seen
        wait_ns, stall = self.wait_ns, self.stall_samples
        topics = self.topics
        while order:
            t = order[0]
            parts = pending.get(t)
            if parts is None:                    # merged into another stamp by _pair
                heapq.heappop(order)
                continue
            if len(parts) < len(topics) and not (self.newest_js - t > wait_ns
                                                 or len(order) > self.s.max_pending):
                wait = False
                for k in topics:
                    if k not in parts and (streak[k] < stall or k == "js"):
                        if last_seen.get(k, -1) <= t:         # not lost (no later stamp yet)
                            wait = True
                            break
                if wait:
                    break
            heapq.heappop(order)
            parts = pending.pop(t)
            for k in topics:
                if k not in parts:
                    streak[k] += 1
            e = self._process(t, parts)
            if e is not None:
                out.append(e)
        return out

    def flush(self) -> list:
        """Process whatever is still pending (end of a bag)."""
        out = []
        while self.order:
            t = heapq.heappop(self.order)
            if t not in self.pending:
                continue
            e = self._process(t, self.pending.pop(t))
            if e is not None:
                out.append(e)
        return out

    # ------------------------------------------------------------------ one sample
    def _index(self, names) -> Optional[int]:
        key = tuple(names)
        i = self._names_cache.get(key, -2)
        if i == -2:
            i = key.index(self.joint) if self.joint in key else (0 if not key else None)
            if len(self._names_cache) < 64:
                self._names_cache[key] = i
        return i

    def _process(self, t: int, parts: dict) -> Optional[Estimate]:
        self.last_t = t
        js = parts.get("js")
        if js is None:
            self._event("missing_sample", f"no joint_states for t={t * 1e-9:.6f} s "
                                          f"(got {sorted(parts)}); sample skipped")
            return None
        names, pos, vel = js
        i = self._index(names)
        if i is None or i >= len(pos):
            self._event("bad_joint_names",
                        f"joint_states names {list(names)} do not contain {self.joint!r} "
                        f"({len(pos)} positions); sample t={t * 1e-9:.6f} s skipped", "error")
            return None
        if self.t_start is None:
            self.t_start = t
        prev = self._prev_t
        self._prev_t = t
        measuring = len(self._periods) < RATE_SAMPLES
        if prev is not None and measuring:                          # the data's own rate
            self._periods.append(t - prev)
            if len(self._periods) == RATE_SAMPLES:
                Ts = float(np.median(self._periods)) * 1e-9
                if rate_differs(Ts, self.model.Ts):
                    self._rediscretise(Ts, t)
                    prev = None
        th = float(pos[i]) * self.N
        dth_l = float(vel[i]) if i < len(vel) else _NAN
        th_ok = math.isfinite(th)
        th_oor = th_ok and abs(th) > self.enc_range                 # not a reading: rejected
        if th_oor:
            self._out_of_range("motor encoder", th / self.N, self.s.encoder_range_rad, t)
            th_ok = False
            th = _NAN
        # --- channels of this sample
        gyro = acc = u = None
        imu1 = parts.get("imu1")
        if self.s.gyro_topic:
            g = parts.get("gyro")
            gyro = g if _finite(g) else None
        elif imu1 is not None and imu1[1] and _finite(imu1[0]):
            gyro = float(imu1[0])
        if gyro is not None and abs(gyro) > self.model.gyro_range:
            self._out_of_range("gyro", gyro, self.model.gyro_range, t)
            gyro = None
        imu2 = parts.get("imu2")
        if imu1 is not None and imu2 is not None and _finite(imu1[2]) and _finite(imu2):
            ar = self.model.accel_range
            if abs(imu1[2]) > ar or abs(imu2) > ar:
                self._out_of_range("accelerometer", imu1[2] if abs(imu1[2]) > ar else imu2, ar, t)
            else:
                acc = (imu1[2] + imu2) * self._inv2Ra              # Eq. (2.37)
        if self.needs_cmd:
            c = parts.get("cmd")
            if c is not None:
                ci = self._index(c[0])
                if ci is None or ci >= len(c[1]):
                    self._event("bad_command", f"effort_command names {list(c[0])} / "
                                               f"{len(c[1])} efforts do not give {self.joint!r}")
                elif _finite(c[1][ci]):
                    u = float(c[1][ci])
        lv = self.last_valid
        if th_ok:
            lv["enc"] = t
        if gyro is not None:
            lv["gyro"] = t
        if acc is not None:
            lv["acc"] = t
        if u is not None:
            lv["u"] = t
        # --- which filter can run (fallbacks for missing streams)
        mode = self._choose_mode(t)
        if mode != self.mode or self.active is None:
            self._switch(mode, t, th if th_ok else self._last_th)
        f = self.active
        kind = self.mode
        if prev is not None and not measuring and f is not None and f.initialised:
            n = int(round((t - prev) / self.Ts_ns))
            if 1 < n <= self.max_coast:        # lost samples: predicted across, not skipped
                for _ in range(n - 1):
                    if kind.startswith("kkf"):
                        f.coast(None, self._last_acc)
                    else:
                        f.coast(self._last_u)
                    if self.defl_ref is not None:
                        self.defl_ref.push(_NAN, _NAN)
                    if self.monitor is not None:
                        self.monitor.push(None)
                self.lost += n - 1
                self._event("lost_samples", f"{n - 1} sample(s) lost before t={t * 1e-9:.6f} s: "
                                            "predicted across (prediction only)")
        if acc is not None:
            self._last_acc = acc
        if u is not None:
            self._last_u = u
        if not th_ok and not th_oor:
            self._event("nonfinite_sample", f"non-finite motor encoder at t={t * 1e-9:.6f} s; "
                                            "sample coasted (prediction only)")
        if kind == "torsion":
            if th_ok:
                self._last_th = th
                return Estimate(t, th / self.N, dth_l, _NAN, _NAN, _NAN, _NAN, (), (), kind, False)
            if self._last_th is None:
                return None
            return Estimate(t, self._last_th / self.N, 0.0, _NAN, _NAN, _NAN, _NAN, (), (), kind, True)
        if not f.initialised:
            if not th_ok:
                return None
            f.reset(th)
            self._restore_bias(f)
            self._apply_R11(f)
        elif th_ok and self.s.reinit_jump_rad > 0:
            kf = f.kf
            prior = kf._xo[1] if kind.startswith("kkf") else kf._xo[2]
            if abs(th / self.N - prior) > self.s.reinit_jump_rad:
                self._event("state_jump",
                            f"motor encoder {th / self.N:.4f} rad (load side) is "
                            f"{abs(th / self.N - prior):.3g} rad from the predicted load angle at "
                            f"t={t * 1e-9:.6f} s (plant reset?): re-initialising the filter")
                self._reset_filters(t)
                f = self.active = self._filter(kind)
                f.reset(th)
                self._bias_restored = False           # biases from M0 again: start phase
                self._apply_R11(f)
        need_gyro = kind.endswith("_ag")
        coasted = False
        try:
            if kind.startswith("kkf"):
                if th_ok and acc is not None and (gyro is not None or not need_gyro):
                    x = f.update(th, acc, gyro)
                else:
                    x = f.coast(th if th_ok else None, self._last_acc)
                    coasted = True
                th_l, dth, b_a, b_v = x[1], x[2], -x[3], (x[4] if need_gyro else _NAN)
                vi = (1, 2)
            else:
                if th_ok and acc is not None and u is not None and (gyro is not None or not need_gyro):
                    x = f.update(th, u, gyro, acc)
                else:
                    x = f.coast(self._last_u)
                    coasted = True
                th_l, dth, b_a, b_v = x[2], x[3], x[4], (x[5] if need_gyro else _NAN)
                vi = (2, 3)
        except ValueError as e:                           # incl. LinAlgError
            self._event("filter_rejected", f"filter rejected sample t={t * 1e-9:.6f} s: {e}", "error")
            return None
        if coasted and th_ok:
            missing = [c for c, v in (("gyro", gyro if need_gyro else 0.0), ("acc", acc),
                                      ("u", u if kind.startswith("dkf") else 0.0)) if v is None]
            src = dict(acc=("imu1", "imu2"), gyro=("gyro",) if self.s.gyro_topic else ("imu1",),
                       u=("cmd",))
            absent = any(k not in parts for ch in missing for k in src[ch])
            self._event("missing_sample" if absent else "nonfinite_sample",
                        f"no valid {'/'.join(missing)} at t={t * 1e-9:.6f} s (parts {sorted(parts)}); "
                        "sample coasted (prediction only)")
        if not (math.isfinite(th_l) and math.isfinite(dth)) or (
                th_ok and abs(th_l - th / self.N) > self.s.estimate_range_rad):
            self._event("estimate_out_of_range",
                        f"estimate theta_l={th_l:.6g} rad, rate {dth:.6g} rad/s at t={t * 1e-9:.6f} s is "
                        f"non-finite or more than {self.s.estimate_range_rad:g} rad from theta_m/N; not "
                        "published, the filter is re-initialised", "error")
            self._reset_filters(t)
            return None
        if th_ok:
            self._last_th = th
        dref = self.defl_ref
        if dref is not None:
            changed = dref.push(th / self.N if th_ok else _NAN, _NAN if gyro is None else gyro)
            if self.defl is not None and (changed or f.kf.k == self.n_switch):
                self._apply_R11(f)
        if kind == self.primary:
            mon = self.monitor
            if mon is None:
                mon = self.monitor = InnovationMonitor(f.kf.m)
            if coasted:
                mon.push(None)
            else:
                Sd, nu = f.kf._S, f.kf._innov
                mon.push([nu[i] / math.sqrt(Sd[i, i]) for i in range(mon.m)])
                if mon.b_n == 0 and dref is not None:       # a block ended: the theta_m/N test
                    self._check_follows_motor(f)
        kf = f.kf
        Z = kf._Z
        R, Q = kf._R, kf._Q
        c = self._diag_cache
        if c.get("R") is not R:
            c["R"], c["Rd"] = R, tuple(R.diagonal().tolist())
        if c.get("Q") is not Q:
            c["Q"], c["Qd"] = Q, tuple(Q.diagonal().tolist())
        return Estimate(t, float(th_l), float(dth), float(b_a), float(b_v),
                        float(Z[vi[0], vi[0]]), float(Z[vi[1], vi[1]]), c["Rd"], c["Qd"],
                        kind, coasted)

    def _check_follows_motor(self, f) -> None:
        rep = self.health()
        if rep.follows_motor != self._follows_motor:
            self._follows_motor = rep.follows_motor
            if rep.follows_motor:
                self._event("follows_motor", rep.warning() + "; " + rep.text().split(". WARNING")[0])
            else:
                self._event("follows_motor_cleared", "the filter no longer follows theta_m/N: " + rep.text(), "ok")

    def health(self) -> HealthReport:
        """Innovation statistics since the last reset and the theta_m/N test (health.py)."""
        mon = self.monitor
        f = self.filters.get(self.primary)
        names = f.output_names if f is not None else ()
        if mon is None:
            return HealthReport(0, (), (), _NAN, _NAN, names)
        nis, white = mon.totals()
        r11 = float(f.kf._R[0, 0]) if isinstance(f, KKF) else _NAN
        meas = self.defl_ref.measured if self.defl_ref is not None else _NAN
        return HealthReport(mon.n, nis, white, r11, meas, names)

    # ------------------------------------------------------------------ modes
    def _is_missing(self, ch: str, t: int) -> bool:
        last = self.last_valid.get(ch, self.t_start)
        return t - last > self.missing_ns

    def _choose_mode(self, t: int) -> str:
        p = self.primary
        if p == "torsion":
            return p
        lv, start, miss_ns, state = self.last_valid, self.t_start, self.missing_ns, self.missing_state
        changed = False
        for ch in self._needed:
            m = t - lv.get(ch, start) > miss_ns
            if m != state[ch]:
                state[ch] = m
                changed = True
                what = dict(gyro="gyro", acc="accelerometer pair (load/imu_1 + load/imu_2)",
                            u="torque effort_command")[ch]
                if m:
                    self._event("stream_missing", f"no valid {what} for {self.s.missing_after_s:g} s "
                                                  f"(t={t * 1e-9:.3f} s)", "error")
                else:
                    self._event("stream_recovered", f"{what} is back at t={t * 1e-9:.3f} s")
        if not changed:
            return self.mode if self.active is not None or self.mode == "torsion" else p
        if state["acc"]:
            return "torsion"
        fam, ag = p[:3], p.endswith("_ag")
        if fam == "dkf" and state["u"]:
            fam = "kkf"
        if ag and state["gyro"]:
            ag = False
        return fam + ("_ag" if ag else "_a")

    def _reset_filters(self, t):
        for f in self.filters.values():
            f.initialised = False

    def _switch(self, new: str, t: int, th: Optional[float]) -> None:
        old, f_old = self.mode, self.active
        f_new = self._filter(new)
        if f_old is not None and old != new:
            lvl = "warn" if new == self.primary else "error"
            self._event("filter_fallback" if new != self.primary else "filter_restored",
                        f"estimator switches {old} -> {new} at t={t * 1e-9:.3f} s"
                        + ("" if new == self.primary else " (missing stream, see stream_missing)"), lvl)
        self.mode, self.active = new, f_new
        if f_new is None:
            return
        f_new.initialised = False
        if f_old is not None and f_old.initialised and th is not None:
            self._handover(f_old, f_new, th)

    def _handover(self, src, dst, th: float) -> None:
        """Shared states keep their prior estimate and variance; the rest start from §3.6/§4.8."""
        N = self.N
        xs, Ms = src.kf._xo, src.kf._M.diagonal()
        if isinstance(src, KKF):
            v = dict(theta_l=(xs[1], Ms[1]), dtheta_l=(xs[2], Ms[2]), b_a=(-xs[3], Ms[3]))
            if src.use_gyro:
                v["b_v"] = (xs[4], Ms[4])
        else:
            v = dict(theta_l=(xs[2], Ms[2]), dtheta_l=(xs[3], Ms[3]))
            if src.use_acc:
                v["b_a"] = (xs[src._ia], Ms[src._ia])
            if src.use_gyro:
                v["b_v"] = (xs[src._ig], Ms[src._ig])
        if isinstance(dst, KKF):
            names = dst.state_names
            m0 = dict(KKF_M0)
            x = np.zeros(len(names))
            M = np.array([m0[n] for n in names])
            for j, n in enumerate(names):
                key = {"theta_lf": "theta_l", "neg_b_a": "b_a"}.get(n, n)
                if key in v:
                    val, var = v[key]
                    x[j] = -val if n == "neg_b_a" else val
                    M[j] = max(var, 1e-12)
            mf = N * x[0]
            dst.reset_state(x, M, mf, th)
        else:
            names = dst.state_names
            x = np.zeros(len(names))
            M = np.array([DKF_M0[n] for n in names])
            for j, n in enumerate(names):
                if n in v:
                    x[j], M[j] = v[n][0], max(v[n][1], 1e-12)
            x[0] = th
            x[1] = N * x[3]
            dst.reset_state(x, M)


def reachable(primary: str) -> tuple:
    """The configured filter and the fallbacks it can switch to (module docstring)."""
    return dict(kkf_ag=("kkf_ag", "kkf_a"), kkf_a=("kkf_a",), dkf_ag=("dkf_ag", "dkf_a", "kkf_ag", "kkf_a"),
                dkf_a=("dkf_a", "kkf_a"), torsion=()).get(primary, ())


def deflection_noise(s: EstimatorSettings, model: ModelInfo) -> Optional[DeflectionNoise]:
    """The R11 estimator of a configuration (None unless KKF-AG with R11_mode 'deflection')."""
    if s.R11_mode != "deflection":
        return None
    return monitor_noise(s, model)


def monitor_noise(s: EstimatorSettings, model: ModelInfo) -> Optional[DeflectionNoise]:
    """The measured error power of theta_m/N for a KKF-AG configuration, whatever R11_mode (the
    health check compares the R11 in use against it). Floor: the configured R11 (Table 3.1: the
    encoder's quantisation); gyro noise: R22. None without a gyro (KKF-A, DKF, Torsion)."""
    if s.filter != "kkf_ag":
        return None
    R = parse_floats(s.R)
    if R is None or len(R) < 2:
        R = (TABLE_3_1["n_lf"], TABLE_3_1["n_vl"])
    floor = float(R[0])
    return DeflectionNoise(model.Ts, floor, max(floor, float(s.R11_prior)), float(R[1]),
                           DeflectionNoiseConfig(s.deflection_window_s, s.deflection_max_lag_s))


def table_3_1() -> dict:
    return dict(TABLE_3_1)
