"""The end-effector estimator node's logic, ROS-free: stamped messages in, MD-KKF outputs out.

Spec 03 §9.3 ("mdkkf_estimator"): every decision is taken from the header stamps alone, so the node
(ee_estimator_node, a thin converter) and a replay of the same messages give the same numbers.

* IMU period measured from the first ``rate_samples`` stamps (every interval within
  ``stamp_tolerance`` of the median one; t0 and Ts by least squares over them). The grid is then
  *tracked* on the accepted stamps (a phase-locked loop: alpha-beta update of the grid time and
  period, ``grid_alpha``), so driver jitter (tens of us on 1 ms) and a clock a little off the
  nominal rate (999.5 Hz) stay on the grid for hours; a sample's step is
  k = last_k + round((t - t_grid(last_k)) / Ts). Refused (counted): non-finite samples (the filter
  state is untouched), stamps more than ``stamp_tolerance`` off the tracked grid, duplicated or
  older than the newest step. A missing step is filled with the previous sample (spec §9.3); a gap
  longer than ``max_gap_s`` or a stamp jump back restarts the estimator (rate measured again).
  Outputs carry the IMU sample's own stamp (a filled step: the grid time).
* Start (spec §5.8, as ``record.run_mdkkf``): at the first vision sample's stamp j, with p^o = z(j),
  R^o from ``orientation_at(t)`` (encoder FK at rest, or a parameter), v^o = 0, the IMU sample at j;
  the buffered IMU steps j+1..k are integrated and z(j) fused, as the offline pass does. The arm
  must be at rest there (mean gyro / specific force over the buffered samples), else it waits.
* Vision: fused at the IMU step nearest its stamp, j = round(...) (spec §9.3; a tracker's clock
  need not be phase-locked to the IMU's: the measured phase offset is reported, never refused),
  whatever its delay (Eq. 4.16, the MDKKF re-run), out-of-order samples too, and a sample stamped
  ahead of the IMU when the IMU gets there; counted and dropped when older than the horizon,
  duplicated (a stamp already fused), non-finite. The delay (newest IMU stamp at arrival - capture stamp) and
  the period are measured and reported; a delay above ``delay_warn_s`` is reported as late.
  No fused sample for ``vision_timeout_s`` of stamp time: "vision_lost", the filter coasts on the
  IMU and its covariance (gain_mode online) grows; the first fused sample after it: "vision_back".
* Outputs per IMU step: the real-time estimate (Remark 4.2) and, ``offline_lag_s`` later, the
  off-line (recomputed) one of the same instant (spec §9.2 odom_offline).

``events`` collects (kind, level, text) for the diagnostics; the caller clears it.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from .mdkkf import MDKKF
from .model import EESettings, _njit, recover, skew

__all__ = ["StreamSettings", "EEStream", "Output", "Est", "outputs", "SL"]


@dataclass(frozen=True)
class StreamSettings:
    filter: dict = field(default_factory=dict)     # EESettings keywords except Ts / horizon_steps
    horizon_s: float = 0.2
    offline_lag_s: float = 0.05                    # 0: no off-line output
    rate_samples: int = 50
    stamp_tolerance: float = 0.25                  # fraction of Ts a stamp may sit off its grid step
    max_gap_s: float = 0.02
    vision_timeout_s: float = 0.1
    delay_warn_s: float = 0.02
    rest_gyro_max: float = 0.05                    # rad/s, norm of the mean gyro over the start window
    rest_accel_tol: float = 0.3                    # m/s^2, | |mean f| - |g| |
    rest_window: int = 50
    grid_alpha: float = 0.02                       # IMU grid tracking gain (phase); period gain alpha^2/(2-alpha)
    alpha_window_s: float = 0.05                   # angular acceleration: gyro difference over this span

    def __post_init__(self):
        # the off-line output of k - lag is read from the filter's ring of horizon + 1 steps: a lag
        # of the horizon or more would read another step's slot (or the real-time one)
        if not (0.0 <= self.offline_lag_s < self.horizon_s):
            raise ValueError(f"offline_lag_s = {self.offline_lag_s} must be >= 0 and below horizon_s = "
                             f"{self.horizon_s} (the off-line output is recomputed inside the horizon)")
        if not (0.0 < self.grid_alpha < 1.0):
            raise ValueError(f"grid_alpha = {self.grid_alpha} must be in (0, 1)")
        # the gyro sample alpha_window_s back must be in the ring (real-time output only)
        if not (0.0 < self.alpha_window_s < self.horizon_s):
            raise ValueError(f"alpha_window_s = {self.alpha_window_s} must be > 0 and below horizon_s = "
                             f"{self.horizon_s}")


@dataclass
class Output:
    k: int
    t_ns: int
    rt: "Est"
    offline: Optional["Est"] = None
    offline_t_ns: Optional[int] = None


class EEStream:
    def __init__(self, cfg: StreamSettings, orientation_at: Callable[[int], Optional[np.ndarray]]):
        self.cfg = cfg
        self.orientation_at = orientation_at      # t_ns -> R0 (3x3) or None (not available yet)
        EESettings(**cfg.filter)                  # refuse a bad filter configuration now, not at start
        self.events: list = []
        self.reset()

    # -- state -----------------------------------------------------------------------------
    def reset(self) -> None:
        self.t0 = self.Ts_ns = None
        self._tg = self._Tsg = None               # tracked grid: time of step last_k, period (float ns)
        self._stamps: dict = {}                   # k -> output stamp, the last horizon steps
        self._vpending: dict = {}                 # j -> (t_ns, delay) vision waiting for the IMU
        self._phase: deque = deque(maxlen=50)     # vision stamp - its IMU step (ns)
        self._rate: list = []                     # (t_ns, w, f) while the period is measured
        self.f: Optional[MDKKF] = None
        self.s: Optional[EESettings] = None
        self.last_k = None
        self._hist: deque = deque()               # (k, w, f) before the start
        self._first: Optional[tuple] = None       # (j, z) start candidate ahead of the IMU
        self.last_vision_k = None                 # newest fused stamp (steps)
        self.coasting = False
        self.delays: deque = deque(maxlen=50)     # measured delays (s)
        self._vstamps: deque = deque(maxlen=50)
        self.outputs = 0
        self.delay_steps = None                   # (min, max) IMU steps between stamp and fusion, since start

    @property
    def started(self) -> bool:
        return self.f is not None and self.f.k is not None

    def _event(self, kind, level, text):
        self.events.append((kind, level, text))

    def values(self) -> dict:
        """Measured rate / delay and filter state for the diagnostics."""
        v = {"state": "running" if self.started else ("waiting for vision" if self.Ts_ns else "measuring IMU rate")}
        if self.Ts_ns:
            v["imu_rate_hz"] = f"{1e9 / self._Tsg:.2f}"
        if self._phase:
            v["vision_phase_ms"] = f"{np.median(self._phase) * 1e-6:.3f}"
        if self.delays:
            d = np.asarray(self.delays)
            v["vision_delay_ms_median"] = f"{np.median(d) * 1e3:.2f}"
            v["vision_delay_ms_max"] = f"{d.max() * 1e3:.2f}"
        if len(self._vstamps) > 1:
            st = np.sort(np.asarray(self._vstamps))
            v["vision_period_ms"] = f"{np.median(np.diff(st)) * 1e-6:.2f}"
        if self.started:
            P = self.f.covariance()
            v["position_sigma_mm"] = f"{np.sqrt(np.trace(P[0:3, 0:3])) * 1e3:.4g}"
            v["coasting"] = str(self.coasting)
            v["fused"] = str(self.f.counts["fused"])
            v["outputs"] = str(self.outputs)
        if self.delay_steps is not None:
            # the arrival order of vision and IMU at this node, in steps: a replay of the same
            # messages in another cross-topic order fuses at other steps (a real-time difference)
            v["vision_delay_steps_min"], v["vision_delay_steps_max"] = map(str, self.delay_steps)
        return v

    # -- IMU ---------------------------------------------------------------------------------
    def imu(self, t_ns: int, w, f) -> list:
        w = np.asarray(w, float)
        f = np.asarray(f, float)
        if not (np.isfinite(w).all() and np.isfinite(f).all()):
            self._event("imu_nonfinite", "warn",
                        f"non-finite IMU sample at {t_ns * 1e-9:.6f} s refused (filter state untouched; the step "
                        "is filled from the previous sample)")
            return []
        if self.Ts_ns is None:
            self._measure_rate(t_ns, w, f)
            return []
        kf = self.last_k + (t_ns - self._tg) / self._Tsg
        k = int(round(kf))
        if abs(kf - k) > self.cfg.stamp_tolerance:
            self._event("imu_off_grid", "warn", f"IMU stamp {t_ns * 1e-9:.6f} s is {abs(kf - k):.2f} periods off "
                                                "the measured grid: refused")
            return []
        if k <= self.last_k:
            if (self.last_k - k) * self.Ts_ns * 1e-9 > self.cfg.max_gap_s:
                back = (self.last_k - k) * self.Ts_ns * 1e-9
                self._event("imu_time_jump", "warn", f"IMU stamps jumped back {back:.3f} s: estimator restarted")
                self.reset()
                self._measure_rate(t_ns, w, f)
            elif k == self.last_k:
                self._event("imu_duplicate", "warn", f"IMU stamp {t_ns * 1e-9:.6f} s repeated: refused")
            else:
                self._event("imu_out_of_order", "warn", f"IMU stamp {t_ns * 1e-9:.6f} s older than the newest: refused")
            return []
        gap = k - self.last_k - 1
        if gap * self.Ts_ns * 1e-9 > self.cfg.max_gap_s:
            self._event("imu_gap_restart", "warn", f"{gap} IMU samples missing ({gap * self.Ts_ns * 1e-6:.1f} ms > "
                                                   f"{self.cfg.max_gap_s * 1e3:g} ms): estimator restarted")
            self.reset()
            self._measure_rate(t_ns, w, f)
            return []
        steps = []
        if gap:
            self._event("imu_gap", "warn", f"{gap} IMU sample(s) missing before {t_ns * 1e-9:.6f} s: the previous "
                                           "sample repeated")
            w_prev, f_prev = self._prev
            steps = [(self.last_k + i + 1, w_prev, f_prev) for i in range(gap)]
        steps.append((k, w, f))
        # phase-locked grid: alpha-beta update on the accepted stamp (n steps since the last)
        n = k - self.last_k
        a = self.cfg.grid_alpha
        pred = self._tg + n * self._Tsg
        e = t_ns - pred
        out = []
        for kk, ww, ff in steps:
            self._stamps[kk] = t_ns if kk == k else int(round(self._tg + (kk - self.last_k) * self._Tsg))
            self._stamps.pop(kk - self.s.horizon_steps - 1, None)
        self._tg = pred + a * e
        self._Tsg += a * a / (2.0 - a) * e / n
        for kk, ww, ff in steps:
            self.last_k, self._prev = kk, (ww, ff)
            if not self.started:
                self._hist.append((kk, ww, ff))
                while len(self._hist) > self.s.horizon_steps + 1:
                    self._hist.popleft()
                continue
            for j in self.f.imu(kk, ww, ff):          # vision stamped ahead, fused now
                tj, dj = self._vpending.pop(j)
                self._fused(j, tj, dj)
            for j in [j for j in self._vpending if j <= kk]:
                del self._vpending[j]                  # refused when fused (counted by the filter)
            out.append(self._output(kk))
        if not self.started and self._first is not None and self._first[0] <= self.last_k:
            self._try_start(*self._first)
        return out

    def _measure_rate(self, t_ns, w, f):
        r = self._rate
        if r and t_ns <= r[-1][0]:
            self._event("imu_out_of_order", "warn",
                        "IMU stamps not increasing while the rate is measured: measuring again")
            r.clear()
        r.append((t_ns, w, f))
        if len(r) < self.cfg.rate_samples:
            return
        t = np.array([x[0] for x in r], dtype=np.int64)
        d = np.diff(t)
        Ts = float(np.median(d))
        if (np.abs(d - Ts) > self.cfg.stamp_tolerance * Ts).any():
            self._event("imu_rate_unsteady", "warn",
                        f"IMU stamp intervals {int(d.min())}..{int(d.max())} ns are not one period: measuring again")
            del r[: len(r) // 2]
            return
        # every interval one period: the grid by least squares over the window (in steps i)
        i = np.arange(len(t), dtype=float)
        y = (t - t[0]).astype(float)
        Tsf = float(np.dot(i - i.mean(), y - y.mean()) / np.dot(i - i.mean(), i - i.mean()))
        Ts = int(round(Tsf))
        self.Ts_ns, self.t0 = Ts, int(t[0])
        self._Tsg, self._tg = Tsf, float(t[0]) + float(y.mean() - Tsf * i.mean()) - Tsf  # grid time of step -1
        self.s = EESettings(Ts=Ts * 1e-9, horizon_steps=max(1, int(round(self.cfg.horizon_s * 1e9 / Ts))),
                            gain_mode="online", **self.cfg.filter)
        if int(round(self.cfg.offline_lag_s * 1e9 / Ts)) > self.s.horizon_steps:
            raise ValueError(f"offline lag {self.cfg.offline_lag_s} s is beyond the horizon of "
                             f"{self.s.horizon_steps} IMU steps")
        self.f = MDKKF(self.s)
        self._Sw, self._Sf = np.ascontiguousarray(self.s.gyro_cov), np.ascontiguousarray(self.s.accel_cov)
        self._Na = min(max(1, int(round(self.cfg.alpha_window_s * 1e9 / Ts))), self.s.horizon_steps)
        self.last_k = -1
        self._event("imu_rate", "ok", f"IMU period measured from {len(t)} stamps: {Tsf * 1e-6:.4f} ms")
        r = list(r)
        self._rate.clear()
        for ti, wi, fi in r:
            self.imu(ti, wi, fi)

    def _output(self, k) -> Output:
        c = self.cfg
        o = Output(k, self._stamps[k], self._est(k))
        lag = int(round(c.offline_lag_s * 1e9 / self.Ts_ns))
        if lag > 0 and k - lag >= self.f.k_start:
            o.offline = self._est(k - lag, accel=False)
            o.offline_t_ns = self._stamps[k - lag]
        self.outputs += 1
        if self.last_vision_k is not None and not self.coasting and \
                (k - self.last_vision_k) * self.Ts_ns * 1e-9 > c.vision_timeout_s:
            self.coasting = True
            self._event("vision_lost", "warn", f"no vision sample stamped within {c.vision_timeout_s * 1e3:g} ms: "
                                               "coasting on the IMU (the covariance grows)")
        return o

    def _est(self, m, accel: bool = True) -> "Est":
        """Step 4 (4.17) at m (now: real time; earlier: the off-line value) and its covariances,
        straight from the filter's ring buffers (MDKKF.estimate_at without its per-call numpy);
        accel: also the TCP and angular acceleration (ee/mdkkf/accel, real time only)."""
        f, s = self.f, self.s
        i = m % f.H
        out = np.empty(N_OUT)
        V3 = f._V3
        N = self._Na                    # the gyro N <= horizon steps back is in the ring, if filtered
        dtN = N * s.Ts if m - N >= f.k_start else 0.0
        _outputs_kernel(V3[i, 0], V3[i, 1], f._R3[i, 0], f._V9[i, 1], f._M9[i, 3], V3[i, 2], V3[i, 3],
                        V3[(m - N) % f.H, 2], dtN, accel, s.lever_arm, s.gravity, self._Sw, self._Sf, out)
        return Est(m, out)

    # -- vision ------------------------------------------------------------------------------
    def vision(self, t_ns: int, z) -> str:
        z = np.asarray(z, float)
        if not np.isfinite(z).all():
            self._event("vision_nonfinite", "warn", f"non-finite vision sample stamped {t_ns * 1e-9:.6f} s refused")
            return "nonfinite"
        if self.Ts_ns is None:
            self._event("vision_before_rate", "ok", "vision sample before the IMU period is known: dropped")
            return "too_early"
        jf = self.last_k + (t_ns - self._tg) / self._Tsg
        j = int(round(jf))                         # the nearest IMU step; its phase is reported
        self._phase.append((jf - j) * self._Tsg)
        delay = (self.last_k - j) * self.Ts_ns * 1e-9
        if not self.started:
            self._first = (j, z)                  # the newest candidate
            if j <= self.last_k:
                return self._try_start(j, z)
            return "pending"
        prev = self.f.last_fused
        st = self.f.position(j, z)
        if st == "fused":
            self._fused(j, t_ns, delay)
            if prev is not None and j < prev:
                self._event("vision_out_of_order", "warn", f"vision stamped {t_ns * 1e-9:.6f} s arrived after a newer "
                                                           "one: fused at its stamp, later corrections re-applied")
        elif st == "stale":
            self._event("vision_stale", "warn", f"vision sample {delay * 1e3:.1f} ms old is older than the filter's "
                                                f"horizon ({self.cfg.horizon_s * 1e3:g} ms): dropped")
        elif st == "duplicate":
            self._event("vision_duplicate", "warn", f"vision stamp {t_ns * 1e-9:.6f} s already fused: dropped")
        elif st == "before_start":
            self._event("vision_before_start", "warn", f"vision stamped {t_ns * 1e-9:.6f} s before the filter's start: "
                                                       "dropped")
        elif st == "pending":
            self._vpending[j] = (t_ns, delay)
            self._event("vision_ahead", "ok",
                        "vision stamped ahead of the newest IMU sample: fused when the IMU gets there")
        return st

    def _fused(self, j, t_ns, delay):
        # a sample stamped ahead of the IMU (fused when the IMU got there) has a negative delay:
        # the IMU messages are the later ones; kept, it shows in the median
        self.delays.append(delay)
        n = int(round(delay * 1e9 / self.Ts_ns))
        self.delay_steps = (n, n) if self.delay_steps is None else (min(self.delay_steps[0], n),
                                                                    max(self.delay_steps[1], n))
        if delay > self.cfg.delay_warn_s:
            self._event("vision_late", "warn",
                        f"vision sample {delay * 1e3:.1f} ms late (measured from the stamps; warn above "
                        f"{self.cfg.delay_warn_s * 1e3:g} ms): fused at its stamp")
        self._vstamps.append(t_ns)
        if self.coasting and (self.last_vision_k is None or j > self.last_vision_k):
            self.coasting = False
            self._event("vision_back", "ok", f"vision back after {(j - self.last_vision_k) * self.Ts_ns * 1e-9:.3f} s "
                                             "without: fused")
        self.last_vision_k = j if self.last_vision_k is None else max(self.last_vision_k, j)

    def _try_start(self, j, z) -> str:
        hist = {k: (w, f) for k, w, f in self._hist}
        if j not in hist:
            self._first = None
            self._event("vision_before_start", "warn", "first vision sample stamped before the buffered IMU: dropped")
            return "before_start"
        win = [hist[k] for k in range(j - self.cfg.rest_window + 1, j + 1) if k in hist]
        wm = np.mean([x[0] for x in win], axis=0)
        fm = np.mean([x[1] for x in win], axis=0)
        g = np.linalg.norm(self.s.gravity)
        if np.linalg.norm(wm) > self.cfg.rest_gyro_max or abs(np.linalg.norm(fm) - g) > self.cfg.rest_accel_tol:
            self._first = None
            self._event("not_at_rest", "warn",
                        f"not at rest at the first vision sample (|mean gyro| {np.linalg.norm(wm):.3f} rad/s, "
                        f"|mean f| {np.linalg.norm(fm):.3f} m/s^2): waiting for the next")
            return "not_at_rest"
        R0 = self.orientation_at(self._stamps.get(j, self.t0 + j * self.Ts_ns))
        if R0 is None:
            self._first = None
            self._event("no_initial_orientation", "warn", "no initial orientation yet (joint_states not received): "
                                                          "waiting for the next vision sample")
            return "no_orientation"
        w0, f0 = hist[j]
        self.f.start(j, R0, z, w0=w0, f0=f0)
        for k in range(j + 1, self.last_k + 1):
            w, f = hist[k]
            self.f.imu(k, w, f)
        self._hist.clear()
        self._first = None
        st = self.f.position(j, z)
        self._fused(j, self._stamps[j], (self.last_k - j) * self.Ts_ns * 1e-9)
        self._event("started", "ok",
                    f"filter started at the vision sample stamped {self._stamps[j] * 1e-9:.6f} s")
        return st


# ------------------------------------------------------------------------------------------
# what the node publishes, from the filter's state at one step, in one compiled call (a 1 kHz
# node cannot afford the ~60 numpy calls of doing this per sample in Python). Covariances are
# first order from the 9x9 error covariance P = Cov(e), e = dx^ - dx, under the error convention
# (4.8): p^ - p = -e_p, v^ - v = -e_v, R^ = (I + [e_psi x]) R.
#   pose  [p_TCP world, rotation world small angles]:  [[P_pp, -P_ppsi], [-P_psip, P_psipsi]]
#   twist [v_TCP in body (= tcp) axes, w body]: v^_b = R^T v^_TCP has the error
#         -R^T (e_v - [v_wr x] e_psi) - [r x] n_w (the lever-arm terms cancel in body axes);
#         the angular part is the gyro sample itself, Cov Sigma_w
#   accel a^_wr = R^ f~ + g (world, IMU point): [(R f) x] P_psipsi [(R f) x]^T + R Sigma_f R^T
#   TCP   a^_TCP = a^_wr + R^ (alpha x r + w x (w x r)), alpha^ = (w~(k) - w~(k - N)) / (N Ts) in body
#         axes (published in world axes, R^ alpha^): with u = f~ + alpha x r + w x (w x r), the error
#         -[(R u) x] e_psi + R (n_f - [r x] n_alpha + J_w n_w), J_w = d(w x (w x r))/dw
#         = (w.r) I + w r^T - 2 r w^T; Cov n_alpha = 2 Sigma_w / (N Ts)^2, Cov(n_alpha, n_w) =
#         Sigma_w / (N Ts) (the gyro noise of different samples independent). Before N samples:
#         alpha^ = 0 with variance _ALPHA_UNKNOWN. The gyro noise's share in e_psi is left out.
# ------------------------------------------------------------------------------------------

_ALPHA_UNKNOWN = 1e6            # variance of an angular acceleration with no gyro history yet

#: slices of the output vector (Est.vec)
SL = {"p_tcp": (0, 3), "quat": (3, 7), "pose_cov": (7, 43), "v_body": (43, 46), "w": (46, 49),
      "twist_cov": (49, 85), "a_wr": (85, 88), "accel_cov": (88, 97), "v_tcp": (97, 100), "P_diag": (100, 109),
      "a_tcp": (109, 112), "alpha": (112, 115), "accel6_cov": (115, 151)}
N_OUT = 151


@_njit
def _quat_xyzw(R, q):
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t > 0.0:
        s = 2.0 * np.sqrt(t + 1.0)
        q[0], q[1], q[2], q[3] = (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s
        return
    i = 0
    if R[1, 1] > R[0, 0]:
        i = 1
    if R[2, 2] > R[i, i]:
        i = 2
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
    q[3] = (R[k, j] - R[j, k]) / s
    q[i] = 0.25 * s
    q[j] = (R[j, i] + R[i, j]) / s
    q[k] = (R[k, i] + R[i, k]) / s


@_njit
def _outputs_kernel(po, vo, Ro, dx, P, w, f, w_old, dtN, accel, r, g, Sw, Sf, out):
    p, v, R = recover(po, vo, Ro, dx)
    v_tcp = v + R @ np.cross(w, r)
    out[0:3] = p
    _quat_xyzw(R, out[3:7])
    pose = np.empty((6, 6))
    pose[:3, :3] = P[0:3, 0:3]
    pose[3:, 3:] = P[6:9, 6:9]
    pose[:3, 3:] = -P[0:3, 6:9]
    pose[3:, :3] = -P[6:9, 0:3]
    out[7:43] = pose.ravel()
    RT = np.ascontiguousarray(R.T)
    J = np.empty((3, 6))
    J[:, 0:3] = RT
    J[:, 3:6] = -RT @ skew(v)
    Zv = np.ascontiguousarray(P[3:9, 3:9])
    Sr = skew(r)
    tw = np.empty((6, 6))
    tw[:3, :3] = J @ Zv @ J.T + Sr @ Sw @ Sr.T
    tw[:3, 3:] = -Sr @ Sw
    tw[3:, :3] = tw[:3, 3:].T
    tw[3:, 3:] = Sw
    out[43:46] = RT @ v_tcp
    out[46:49] = w
    out[49:85] = tw.ravel()
    Rf = R @ f
    out[85:88] = Rf + g
    S = skew(Rf)
    out[88:97] = (S @ np.ascontiguousarray(P[6:9, 6:9]) @ S.T + R @ Sf @ RT).ravel()
    out[97:100] = v_tcp
    for a in range(9):
        out[100 + a] = P[a, a]
    if accel:
        _tcp_accel_into(R, RT, P, w, f, w_old, dtN, r, g, Sw, Sf, Sr, out)
    else:                                            # the off-line odometry carries no acceleration
        out[109:151] = np.nan


@_njit
def _mm(A, B):
    """A B for the small blocks below, in loops (numba's @ calls BLAS per 3x3 product)."""
    C = np.zeros((A.shape[0], B.shape[1]))
    for i in range(A.shape[0]):
        for k in range(A.shape[1]):
            a = A[i, k]
            for j in range(B.shape[1]):
                C[i, j] += a * B[k, j]
    return C


@_njit
def _tcp_accel_into(R, RT, P, w, f, w_old, dtN, r, g, Sw, Sf, Sr, out):
    """a^_TCP, R^ alpha^ and their 6x6 covariance into out[109:151] (block comment above)."""
    if dtN > 0:
        al = (w - w_old) / dtN
        Sa = 2.0 * Sw / (dtN * dtN)
        Caw = Sw / dtN
    else:
        al = np.zeros(3)
        Sa = _ALPHA_UNKNOWN * np.eye(3)
        Caw = np.zeros((3, 3))
    wr = np.dot(w, r)
    u = f + np.cross(al, r) + w * wr - r * np.dot(w, w)             # w x (w x r) = w (w.r) - r |w|^2
    Jw = wr * np.eye(3) + np.outer(w, r) - 2.0 * np.outer(r, w)
    Ru, Ra = R @ u, R @ al
    out[109:112] = Ru + g
    out[112:115] = Ra
    SrT, JwT = np.ascontiguousarray(Sr.T), np.ascontiguousarray(Jw.T)
    SrCJ = _mm(_mm(Sr, Caw), JwT)
    Nl = Sf + _mm(_mm(Sr, Sa), SrT) + _mm(_mm(Jw, Sw), JwT) - SrCJ - SrCJ.T      # n_f - [r x] n_a + J_w n_w
    Nx = -_mm(Sr, Sa) + _mm(Jw, np.ascontiguousarray(Caw.T))         # Cov(that, n_alpha)
    Pp = np.ascontiguousarray(P[6:9, 6:9])
    Su, Sal = skew(Ru), skew(Ra)
    SuT, SalT = np.ascontiguousarray(Su.T), np.ascontiguousarray(Sal.T)
    c6 = np.empty((6, 6))
    c6[:3, :3] = _mm(_mm(Su, Pp), SuT) + _mm(_mm(R, Nl), RT)
    c6[:3, 3:] = _mm(_mm(Su, Pp), SalT) + _mm(_mm(R, Nx), RT)
    c6[3:, :3] = c6[:3, 3:].T
    c6[3:, 3:] = _mm(_mm(Sal, Pp), SalT) + _mm(_mm(R, Sa), RT)
    out[115:151] = (0.5 * (c6 + c6.T)).ravel()


class Est:
    """One published estimate: the output vector and named views of it."""

    __slots__ = ("k", "vec")

    def __init__(self, k, vec):
        self.k, self.vec = k, vec

    def __getattr__(self, name):
        if name not in SL:                         # AttributeError: hasattr / copy / pickle work
            raise AttributeError(f"Est has no attribute {name!r}")
        a, b = SL[name]
        x = self.vec[a:b]
        return x.reshape(6, 6) if b - a == 36 else (x.reshape(3, 3) if b - a == 9 and name != "P_diag" else x)

    @property
    def var_p(self) -> float:
        return float(self.vec[100] + self.vec[101] + self.vec[102])


def outputs(po, vo, Ro, dx, P, w, f, s: EESettings, k: int = 0, w_old=None, dtN: float = 0.0) -> Est:
    """The published quantities (Est) from one step's filter state (see the block comment above);
    w_old: the gyro sample dtN seconds before w (None: no angular acceleration yet)."""
    out = np.empty(N_OUT)
    c = np.ascontiguousarray
    if w_old is None:
        w_old, dtN = np.zeros(3), 0.0
    _outputs_kernel(c(po, dtype=float), c(vo, dtype=float), c(Ro, dtype=float), c(dx, dtype=float), c(P, dtype=float),
                    c(w, dtype=float), c(f, dtype=float), c(w_old, dtype=float), float(dtN), True, s.lever_arm,
                    s.gravity, c(s.gyro_cov), c(s.accel_cov), out)
    return Est(k, out)


def warm_up(cfg: StreamSettings) -> None:
    """Run every compiled kernel once on synthetic data at rest (numba compiles on first call, or
    loads its cache): a node calls this before it reports ready, so the first real samples are not
    queued behind seconds of compilation."""
    s = EESettings(**cfg.filter)
    st = EEStream(StreamSettings(filter=cfg.filter, rate_samples=3, offline_lag_s=0.002), lambda t: np.eye(3))
    f = -s.gravity
    for k in range(12):
        st.imu(k * 1_000_000, np.zeros(3), f)
        if k in (4, 8):
            st.vision((k - 2) * 1_000_000, np.zeros(3))
    if not st.started:
        raise RuntimeError(f"ee stream warm-up did not start: {st.events}")
