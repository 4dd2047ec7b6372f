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

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .health import HealthReport, InnovationMonitor
from .kkf import KKF
from .pipeline_assembly import SampleAssembly
from .pipeline_modes import ModeSwitching
from .settings import (  # noqa: F401 (re-exported: pipeline's names before the split)
    DEBUG_FIELDS, EstimatorSettings, FILTERS, ModelInfo, PARAM_DOC, PARAM_RANGES, R11_MODES,
    RATE_SAMPLES, TOPIC_KEYS, build_filter, deflection_noise, measured_period, model_from_settings,
    monitor_noise, parse_floats, parse_scale, rate_differs, reachable, table_3_1)

__all__ = ["FILTERS", "R11_MODES", "EstimatorSettings", "ModelInfo", "Estimate", "EstimatorCore",
           "deflection_noise", "monitor_noise",
           "build_filter", "model_from_settings", "parse_floats", "parse_scale",
           "PARAM_DOC", "DEBUG_FIELDS"]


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


class EstimatorCore(SampleAssembly, ModeSwitching):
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
        if f.deflection:               # deflection state (gauss_markov): R11 stays the encoder's
            d = self.defl
            f.set_deflection(d.floor if start else d.sigma2_used, d.tau_used)
            return
        v = self.defl.floor if start else self.defl.value
        R = f.kf._R
        if R[0, 0] != v and (f.adapter is None or R[0, 0] < v):
            R = R.copy()
            R[0, 0] = v
            f.kf.set_R(R)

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
        r11 = f.pseudo_error_power() if isinstance(f, KKF) else _NAN
        meas = self.defl_ref.measured if self.defl_ref is not None else _NAN
        return HealthReport(mon.n, nis, white, r11, meas, names)
