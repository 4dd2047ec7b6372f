"""Estimator settings (one field per ROS parameter, with ranges and docs), the nominal model
they describe (ModelInfo) and the filter they build (spec 02 §3-§6.2). ROS-free; pipeline.py
runs the per-sample path over them and re-exports these names.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Optional

import numpy as np

from .adaptation import AdaptationConfig, DeflectionNoise, DeflectionNoiseConfig
from .dkf import DKF, DKFConfig
from .kkf import KKF, KKFConfig, TABLE_3_1

from flexjoint_sim.model import nominal

FILTERS = ("kkf_ag", "kkf_a", "dkf_ag", "dkf_a", "torsion")
R11_MODES = ("deflection", "fixed")
DEFLECTION_MODELS = ("white", "gauss_markov")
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
    "deflection_model": "how the measured deflection enters the KKF-AG (R11_mode deflection): white "
                        "(a white-equivalent R11 = long-run variance) | gauss_markov (a first-order "
                        "Gauss-Markov state delta with the measured sigma^2 and tau_c, R11 = the "
                        "encoder's; docs/estimation.md, issue 22)",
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
    """'Jl=1.2,kj=1.2' -> {'J_l': 1.2, 'k_j': 1.2} (DKF nominal-model factors): the model layer's
    parser (flexjoint_sim.model.nominal), keys mapped to the estimator's parameter names."""
    out = {}
    for k, f in nominal.parse_scale(str(text or "")).items():
        key = _SCALE_KEYS.get(k, k if k in _SCALE_KEYS.values() else None)
        if key is None:
            raise ValueError(f"nominal_scale: unknown parameter {k!r} (use {', '.join(_SCALE_KEYS)})")
        if not (math.isfinite(f) and f > 0):
            raise ValueError(f"nominal_scale factor for {k} must be > 0, got {f!r}")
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
    deflection_model: str = "white"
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
        if self.deflection_model not in DEFLECTION_MODELS:
            raise ValueError(f"deflection_model must be one of {DEFLECTION_MODELS}, got {self.deflection_model!r}")
        if self.deflection_model == "gauss_markov":
            if self.R11_mode != "deflection":
                raise ValueError("deflection_model gauss_markov needs R11_mode deflection (sigma^2 and tau_c "
                                 "of the deflection state are measured by DeflectionNoise)")
            if self.filter != "kkf_ag":
                raise ValueError(f"deflection_model gauss_markov needs filter kkf_ag (the gyro is what "
                                 f"separates the deflection from the load angle), got {self.filter!r}")
            if self.adapt_Q:
                raise ValueError("deflection_model gauss_markov cannot be combined with adapt_Q (the "
                                 "deflection state's Q is measured, not adapted)")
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
        # the deflection state on the configured KKF-AG only (its fallback KKF-A keeps the white R11)
        gm = s.deflection_model == "gauss_markov" and kind == "kkf_ag" and s.filter == "kkf_ag"
        return KKF(KKFConfig(N=model.N, beta=s.beta, fb_hz=s.fb_hz,
                             alpha_convention=s.alpha_convention, use_gyro=kind == "kkf_ag",
                             Ts=model.Ts, Q=Q, R=R, prefilter=s.prefilter, M0=M0, adaptation=ad,
                             joseph=s.joseph, steady_state_tol=sst, deflection_state=gm))
    if kind.startswith("dkf"):
        return DKF(DKFConfig.from_plant(model.nominal, use_gyro=kind == "dkf_ag", Ts=model.Ts,
                                        Q=Q, R=R, M0=M0, adaptation=ad, joseph=s.joseph,
                                        steady_state_tol=sst))
    raise ValueError(f"unknown filter {kind!r}")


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
