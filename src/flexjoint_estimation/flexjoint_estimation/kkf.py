"""Kinematic-model Kalman filter KKF-AG / KKF-A (seed §3.2.3-§3.2.5; spec 02 §4, §5).

Model, seed Eq. (3.8) (spec §4.3): x = [theta_lf, theta_l, dtheta_l, -b_a, b_v], input =
combined accelerometer signal (Eq. 2.37), outputs = [theta_mf_s / N, gyro]. KKF-A (§4.4)
drops the gyro row, b_v and n_bv. The pseudo-measurement theta_mf_s = G_f theta_m_s,
G_f = alpha/(s+alpha) (Eq. 3.6), is discretised by first-order hold (spec §4.5, proposed;
Tustin and ZOH kept as options). ZOH model discretisation (§3.3), filter of
Eqs. (3.10)-(3.11) via kalman.DiscreteKalmanFilter, initialisation §4.8, optional
covariance adaptation §5 (adaptation.CovarianceAdapter).

Reported accelerometer bias is b_a = -x_4 (spec §4.3).

Optional deflection state (issue 22, not in the seed; ``deflection_state``): the pseudo-measurement's
error delta = theta_m/N - theta_l (joint deflection, transmission error) is coloured, so instead of a
white-equivalent R11 it is appended as a first-order Gauss-Markov state (the classic augmentation for
coloured measurement noise, Bryson & Henrikson 1968; Gelb, Applied Optimal Estimation §4.5):
    d theta_lf / dt = alpha (theta_l + delta - theta_lf)   (the pre-filter sees theta_m/N)
    delta(k+1) = phi delta(k) + w_delta,  phi = exp(-Ts / tau_c),  Var w_delta = sigma^2 (1 - phi^2)
(stationary variance sigma^2); R11 is then the encoder's own noise. sigma^2 and tau_c come from
adaptation.DeflectionNoise (measured without ground truth); ``set_deflection`` updates them.
The mean-reverting delta (finite tau_c) and the random-walk gyro bias are distinct modes, so the
augmented pair stays observable (``observability_rank``: 6 of 6 for KKF-AG).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .adaptation import DEFLECTION_PRIOR, AdaptationConfig
from .baselines import torsion_baseline
from .kalman import (FilterModel, LoadEstimate, as_covariance, build_filter, finite_float, run_batch,
                     zoh_discretize)

__all__ = [
    "KKF", "KKFConfig", "LoadEstimate", "combine_accelerometers", "torsion_baseline",
    "kkf_alpha", "prefilter_coefficients", "kkf_continuous_model", "kkf_discrete_model",
    "TABLE_3_1", "KKF_R_ENVELOPE", "KKF_M0", "DEFLECTION_PRIOR", "deflection_phi",
]

# Table 3.1 (seed §3.3.1), used directly as discrete covariances (spec §2.7 primary reading).
TABLE_3_1 = dict(n_u=1e-4, n_sm=8.2247e-9, n_lf=8.2247e-9, n_vl=2.5251e-5,
                 n_al=3.2841e-3, n_bv=1e-5, n_ba=1e-2)
# Spec §5.7 'envelope' R caps (Fig. 3.7 axis tops), per output channel.
KKF_R_ENVELOPE = dict(lf=3e-7, vl=2e-3)
# Spec §4.8 M(1) per state (proposed).
KKF_M0 = dict(theta_lf=1e-8, theta_l=1e-8, dtheta_l=1e-4, neg_b_a=1e-2, b_v=4e-4)

ALPHA_CONVENTIONS = ("two_pi_beta_fb", "beta_fb_rad_s")
PREFILTERS = ("foh", "tustin", "zoh")


def combine_accelerometers(a1, a2, R_a: float):
    """Load angular acceleration from the symmetric pair, Eq. (2.37): (a1 + a2) / (2 R_a).

    a1, a2 in m/s^2 (tangential, gravity terms of opposite sign, Eq. 2.36); result rad/s^2.
    """
    if not R_a > 0:
        raise ValueError("accelerometer radius R_a must be > 0")
    if np.ndim(a1) == 0 and np.ndim(a2) == 0:
        return (float(a1) + float(a2)) / (2.0 * R_a)
    return (np.asarray(a1, float) + np.asarray(a2, float)) / (2.0 * R_a)


def kkf_alpha(beta: float, fb_hz: float = 16.5, convention: str = "two_pi_beta_fb") -> float:
    """Pre-filter pole alpha (rad/s), spec §4.2.

    'two_pi_beta_fb' (primary): alpha = 2 pi beta f_b; 'beta_fb_rad_s': alpha = beta f_b.
    """
    if not (beta > 0 and fb_hz > 0):
        raise ValueError("beta and fb_hz must be > 0")
    if convention == "two_pi_beta_fb":
        return 2.0 * math.pi * beta * fb_hz
    if convention == "beta_fb_rad_s":
        return beta * fb_hz
    raise ValueError(f"alpha_convention must be one of {ALPHA_CONVENTIONS}, got {convention!r}")


def prefilter_coefficients(alpha: float, Ts: float, kind: str = "foh"):
    """(a, b0, b1) of theta_mf(k) = a theta_mf(k-1) + b0 theta_m(k) + b1 theta_m(k-1).

    foh (spec §4.5): a = e^{-alpha Ts}, b0 = 1 - (1-a)/(alpha Ts), b1 = (1-a)/(alpha Ts) - a.
    tustin: bilinear map of alpha/(s+alpha). zoh: b0 = 0, b1 = 1 - a (half-sample lag).
    """
    aT = alpha * Ts
    if kind == "foh":
        a = math.exp(-aT)
        g = -math.expm1(-aT) / aT           # (1-a)/(alpha Ts), accurate for small aT
        return a, 1.0 - g, g - a
    if kind == "tustin":
        a = (2.0 - aT) / (2.0 + aT)
        b = aT / (2.0 + aT)
        return a, b, b
    if kind == "zoh":
        a = math.exp(-aT)
        return a, 0.0, 1.0 - a
    raise ValueError(f"prefilter must be one of {PREFILTERS}, got {kind!r}")


def deflection_phi(Ts: float, tau_c: float) -> float:
    """AR(1) coefficient of the deflection state, exp(-Ts / tau_c)."""
    if not (math.isfinite(tau_c) and tau_c > 0 and Ts > 0):
        raise ValueError(f"deflection correlation time tau_c must be finite and > 0, got {tau_c!r}")
    return math.exp(-Ts / tau_c)


def kkf_continuous_model(alpha: float, use_gyro: bool = True, tau_c: Optional[float] = None):
    """(A_k, B_ku, B_kw, C_k) of Eq. (3.8) (spec §4.3) or the KKF-A reduction (§4.4); with tau_c the
    deflection state delta is appended (module docstring; its noise is the last column of B_kw)."""
    n0 = 5 if use_gyro else 4
    n = n0 + (tau_c is not None)
    A = np.zeros((n, n))
    A[0, 0], A[0, 1] = -alpha, alpha          # Eq. (3.6b)
    A[1, 2] = 1.0                             # d theta_l = dtheta_l
    A[2, 3] = 1.0                             # ddtheta_l = acc_s + (-b_a) + (-n_al)
    Bu = np.zeros((n, 1))
    Bu[2, 0] = 1.0
    Bw = np.zeros((n, n - 2))                 # w = [-n_al, -n_ba, (n_bv)(, w_delta)]
    Bw[2:, :] = np.eye(n - 2)
    if tau_c is not None:
        if not (math.isfinite(tau_c) and tau_c > 0):
            raise ValueError(f"deflection correlation time tau_c must be finite and > 0, got {tau_c!r}")
        A[0, n - 1] = alpha                   # the pre-filter sees theta_l + delta
        A[n - 1, n - 1] = -1.0 / tau_c        # Gauss-Markov: mean-reverting over tau_c
    C = np.zeros((2 if use_gyro else 1, n))
    C[0, 0] = 1.0                             # theta_lf_s = theta_lf + n_lf
    if use_gyro:
        C[1, 2] = C[1, 4] = 1.0               # gyro = dtheta_l + b_v + n_vl
    return A, Bu, Bw, C


def kkf_discrete_model(alpha: float, Ts: float = 1e-3, use_gyro: bool = True,
                       tau_c: Optional[float] = None):
    """ZOH discretisation (spec §4.5) -> (A_d, B_du, B_dw, C_d). With tau_c (deflection state) the
    last noise column is the unit vector of delta: the discrete AR(1) innovation w_delta enters delta
    directly, so its variance sigma^2 (1 - phi^2) is exact (``KKF.set_deflection``)."""
    A, Bu, Bw, C = kkf_continuous_model(alpha, use_gyro, tau_c)
    Ad, Bdu, Bdw = zoh_discretize(A, Bu, Bw, Ts)
    if tau_c is not None:
        Bdw[:, -1] = 0.0
        Bdw[-1, -1] = 1.0
    return Ad, Bdu, Bdw, C


@dataclass
class KKFConfig:
    """KKF settings. Q/R default to the spec §8.4 S1 rows (Table 3.1).

    Q order (n_al, n_ba, n_bv); R order (n_lf, n_vl); KKF-A drops the last entry of each.
    Q, R, M0 accept a diagonal tuple or a full matrix.
    """

    N: float = 80.0
    beta: float = 1.0
    fb_hz: float = 16.5
    alpha_convention: str = "two_pi_beta_fb"
    use_gyro: bool = True
    Ts: float = 1e-3
    Q: Optional[tuple] = None
    R: Optional[tuple] = None
    prefilter: str = "foh"
    M0: Optional[tuple] = None
    adaptation: Optional[AdaptationConfig] = None   # None = fixed covariances (Exp. A)
    joseph: bool = False
    steady_state_tol: Optional[float] = None       # see DiscreteKalmanFilter
    # deflection state (module docstring; KKF-AG and KKF-A): its stationary variance sigma^2 (rad^2)
    # and correlation time tau_c (s); Q/R/M0 keep their sizes without it (the state's Q entry is
    # sigma^2 (1 - phi^2), its M0 entry sigma^2, unless M0 is given in full)
    deflection_state: bool = False
    deflection_sigma2: float = DEFLECTION_PRIOR["sigma2"]
    deflection_tau_s: float = DEFLECTION_PRIOR["tau_c"]

    def default_Q(self):
        t = TABLE_3_1
        q = (t["n_al"], t["n_ba"], t["n_bv"])
        return q if self.use_gyro else q[:2]

    def default_R(self):
        t = TABLE_3_1
        r = (t["n_lf"], t["n_vl"])
        return r if self.use_gyro else r[:1]

    def default_M0(self):
        v = tuple(KKF_M0.values())
        return v if self.use_gyro else v[:4]


def _append_diag(v, n_short: int, value: float, name: str):
    """A diagonal given without the deflection state's entry (n_short values) gets ``value``
    appended; a full-size diagonal or a matrix is used as given (as_covariance checks the size)."""
    a = np.asarray(v, float)
    if a.ndim == 1 and a.size == n_short:
        return tuple(a.tolist()) + (float(value),)
    return v


class KKF(FilterModel):
    """KKF-AG (use_gyro=True) or KKF-A. Call ``step`` once per sample (1 kHz).

    Sample semantics: ``step(theta_m_s(k), acc_s(k), gyro_s(k))`` corrects with the
    pseudo-measurement and gyro of sample k, then predicts k+1 with acc_s(k) held over
    [k Ts, (k+1) Ts) (ZOH). If ``reset`` was never called, the first ``step`` resets
    with its own theta_m_s. Bad input: ``step`` raises ValueError and changes nothing
    (a skipped sample is simply absent: the next step treats its data as the next sample).
    theta_m_s is MOTOR-side rad: a JointState motor position in load-side scale must be
    multiplied by N first.
    """

    def __init__(self, cfg: KKFConfig = None):
        cfg = KKFConfig() if cfg is None else cfg
        if cfg.prefilter not in PREFILTERS:
            raise ValueError(f"prefilter must be one of {PREFILTERS}, got {cfg.prefilter!r}")
        if not (cfg.N > 0 and cfg.Ts > 0):
            raise ValueError("N and Ts must be > 0")
        self.cfg = cfg
        self.use_gyro = bool(cfg.use_gyro)
        self.N = float(cfg.N)
        self.lambda0 = 1.0 / self.N                                   # Eq. (3.7)
        self.alpha = kkf_alpha(cfg.beta, cfg.fb_hz, cfg.alpha_convention)
        self.pf_a, self.pf_b0, self.pf_b1 = prefilter_coefficients(self.alpha, cfg.Ts,
                                                                   cfg.prefilter)
        self.deflection = bool(cfg.deflection_state)
        if self.deflection:
            s2, tau = cfg.deflection_sigma2, cfg.deflection_tau_s
            if cfg.adaptation is not None and cfg.adaptation.adapt_Q:
                raise ValueError("the deflection state's Q is measured (DeflectionNoise), not adapted: "
                                 "adapt_Q cannot be combined with the deflection state")
            if not (math.isfinite(s2) and s2 > 0):
                raise ValueError(f"deflection_sigma2 must be a finite variance > 0, got {s2!r}")
            deflection_phi(cfg.Ts, tau)
        tau0 = cfg.deflection_tau_s if self.deflection else None
        self.Ad, self.Bdu, self.Bdw, self.Cd = kkf_discrete_model(self.alpha, cfg.Ts,
                                                                  self.use_gyro, tau0)
        n = self.Ad.shape[0]
        self.state_names = ("theta_lf", "theta_l", "dtheta_l", "neg_b_a", "b_v")[:n - self.deflection] + \
            (("delta",) if self.deflection else ())
        self.output_names = ("theta_lf_s", "gyro")[:self.Cd.shape[0]]
        q = cfg.default_Q() if cfg.Q is None else cfg.Q
        m0 = cfg.default_M0() if cfg.M0 is None else cfg.M0
        if self.deflection:
            phi = deflection_phi(cfg.Ts, cfg.deflection_tau_s)
            q = _append_diag(q, n - 3, cfg.deflection_sigma2 * (1.0 - phi * phi), "KKF Q")
            m0 = _append_diag(m0, n - 1, cfg.deflection_sigma2, "KKF M0")
        Q = as_covariance(q, n - 2, "KKF Q")
        R = as_covariance(cfg.default_R() if cfg.R is None else cfg.R, self.Cd.shape[0],
                          "KKF R")
        self._M0 = as_covariance(m0, n, "KKF M0")
        env = (KKF_R_ENVELOPE["lf"], KKF_R_ENVELOPE["vl"])[:self.Cd.shape[0]]
        self.adapter, self.kf = build_filter(self.Ad, self.Bdu, self.Bdw, self.Cd, Q, R, self._M0, cfg, env)
        self._y = np.zeros(self.Cd.shape[0])
        self.initialised = False
        self._mf_prev = 0.0
        self._m_prev = 0.0
        self._defl = (cfg.deflection_sigma2, cfg.deflection_tau_s) if self.deflection else None

    # ---------------------------------------------------------------- deflection state
    def set_deflection(self, sigma2: float, tau_c: float) -> None:
        """New stationary variance sigma^2 and correlation time tau_c of the deflection state
        (from the next prediction): A_d's delta column and its Q entry sigma^2 (1 - phi^2)."""
        if not self.deflection:
            raise ValueError("this KKF has no deflection state (deflection_state=False)")
        sigma2, tau_c = float(sigma2), float(tau_c)
        if not (math.isfinite(sigma2) and sigma2 > 0):
            raise ValueError(f"deflection sigma^2 must be a finite variance > 0, got {sigma2!r}")
        phi = deflection_phi(self.cfg.Ts, tau_c)
        if (sigma2, tau_c) == self._defl:
            return
        kf = self.kf
        if tau_c != self._defl[1]:
            Ad = kkf_discrete_model(self.alpha, self.cfg.Ts, self.use_gyro, tau_c)[0]
            kf.set_dynamics(Ad)
            self.Ad = kf.Ad
        Q = kf.Q.copy()
        Q[-1, -1] = sigma2 * (1.0 - phi * phi)
        kf.set_Q(Q)
        self._defl = (sigma2, tau_c)

    @property
    def deflection_params(self):
        """(sigma^2, tau_c) of the deflection state in force, or None without it."""
        return self._defl

    def pseudo_error_power(self) -> float:
        """Long-run variance of the modelled theta_m/N error: R11 alone (white), or R11 plus the
        deflection state's sigma^2 (1 + phi) / (1 - phi) (the health check compares it against the
        measured one; a filter with a deflection state does not follow theta_m/N at R11's floor)."""
        r11 = float(self.kf._R[0, 0])
        if not self.deflection:
            return r11
        s2, tau = self._defl
        phi = deflection_phi(self.cfg.Ts, tau)
        return r11 + s2 * (1.0 + phi) / (1.0 - phi)

    def _restore_deflection(self) -> None:
        # kf.reset restores Q(1), built with the initial sigma^2: re-apply the parameters in force
        # (they describe the joint, not the run; A_d is not touched by kf.reset)
        if self.deflection:
            s2, tau = self._defl
            Q = self.kf.Q.copy()
            Q[-1, -1] = s2 * (1.0 - deflection_phi(self.cfg.Ts, tau) ** 2)
            self.kf.set_Q(Q)

    # ---------------------------------------------------------------- access
    @property
    def theta_mf(self) -> float:
        """Last pre-filtered motor angle theta_mf_s (motor side rad)."""
        return self._mf_prev

    def reset(self, theta_m_s0: float) -> None:
        """Initialise at rest from a motor-side encoder reading (spec §4.5, §4.8)."""
        th = finite_float("theta_m_s0", theta_m_s0)
        self._mf_prev = th                     # theta_mf_s(0) = theta_m_s(0)
        self._m_prev = th
        x0 = np.zeros(self.Ad.shape[0])
        x0[0] = x0[1] = th / self.N            # x^o(1) = [th/N, th/N, 0, 0, 0]
        self.kf.reset(x0, self._M0)
        self._restore_deflection()
        self.initialised = True

    def reset_state(self, x_prior, M, theta_mf: float, theta_m_prev: float) -> None:
        """Start from a given prior (state hand-over from another filter, e.g. KKF-AG -> KKF-A
        when the gyro stream is lost): x^o, M(1) and the pre-filter state theta_mf_s(k-1),
        theta_m_s(k-1) (motor-side rad). Q and R restart from their initial values."""
        self.kf.reset(np.asarray(x_prior, float), M)
        self._restore_deflection()
        self._mf_prev = finite_float("theta_mf", theta_mf)
        self._m_prev = finite_float("theta_m_prev", theta_m_prev)
        self.initialised = True

    def coast(self, theta_m_s: Optional[float], acc_s: float) -> np.ndarray:
        """Prediction-only step for a sample whose gyro (or other correction data) is missing:
        the pre-filter advances with theta_m_s (held at the previous reading when None/NaN),
        the filter predicts with acc_s held over the sample. Returns x(k) (= the prior)."""
        if not self.initialised:
            raise ValueError("cannot coast an uninitialised KKF")
        th = self._m_prev if theta_m_s is None or not math.isfinite(theta_m_s) else float(theta_m_s)
        x = self.kf.predict_only(acc_s)
        self._mf_prev = self.pf_a * self._mf_prev + self.pf_b0 * th + self.pf_b1 * self._m_prev
        self._m_prev = th
        return x

    def update(self, theta_m_s: float, acc_s: float, gyro_s: Optional[float] = None) -> np.ndarray:
        """Like ``step`` but returns only the a-posteriori state vector x(k) (lean per-sample
        path for the estimator node; read R, Q, Z from ``kf``)."""
        return self._update(theta_m_s, acc_s, gyro_s)

    # ------------------------------------------------------------------ step
    def _update(self, theta_m_s, acc_s, gyro_s):
        th = finite_float("theta_m_s", theta_m_s)      # validate all before any change
        acc = finite_float("acc_s", acc_s)
        y = self._y
        if self.use_gyro:
            if gyro_s is None:
                raise ValueError("KKF-AG needs gyro_s; sample rejected, filter state unchanged")
            y[1] = finite_float("gyro_s", gyro_s)
        if not self.initialised:
            self.reset(th)
        mf = self.pf_a * self._mf_prev + self.pf_b0 * th + self.pf_b1 * self._m_prev  # §4.5
        y[0] = mf * self.lambda0                       # theta_lf_s = lambda0 theta_mf_s
        x = self.kf.step(y, acc)                       # Eqs. (3.10)-(3.11)
        self._mf_prev = mf
        self._m_prev = th
        return x

    def step(self, theta_m_s: float, acc_s: float, gyro_s: Optional[float] = None
             ) -> LoadEstimate:
        """One sample: motor encoder (motor-side rad), acc (rad/s^2), gyro (rad/s)."""
        x = self._update(theta_m_s, acc_s, gyro_s)
        kf = self.kf
        xs = x.tolist()
        pd = kf.Z.diagonal().copy()
        return LoadEstimate(xs[1], xs[2], -xs[3], xs[4] if self.use_gyro else math.nan,
                            pd, kf.innovation.copy(), pd[1], pd[2], x.copy(), kf.k - 1)

    def run(self, theta_m_s, acc_s, gyro_s=None, record_R: bool = False,
            on_invalid: str = "raise", R11=None, deflection=None) -> dict:
        """Batch replay (offline). Returns arrays theta_l, dtheta_l, b_a, b_v, x, P_diag,
        innovation (and R_diag when record_R) and n_skipped. Bad samples: 'raise' ->
        ValueError naming the index; 'skip' -> the filter ignores the sample (as a node
        does after step's ValueError) and its output row is NaN. Continues from the
        current state (reset first if wanted). R11: the pseudo-measurement variance per sample;
        deflection: (sigma2, tau_c) per sample for the deflection state (DeflectionNoise.schedule)."""
        th = np.asarray(theta_m_s, float).ravel()
        acc = np.asarray(acc_s, float).ravel()
        T = th.size
        if acc.size != T:
            raise ValueError("theta_m_s and acc_s must have equal length")
        if self.use_gyro:
            if gyro_s is None:
                raise ValueError("KKF-AG needs gyro_s")
            gy = np.asarray(gyro_s, float).ravel()
            if gy.size != T:
                raise ValueError("gyro_s must have the same length")
        else:
            gy = [None] * T
        upd = self._update
        if R11 is not None:
            r11 = np.asarray(R11, float).ravel()
            if r11.size != T:
                raise ValueError("R11 must have one value per sample")
            kf, base = self.kf, self._update

            last = [math.nan]

            def upd(th_k, acc_k, gy_k, _it=iter(r11)):  # noqa: F811 - the scheduled-R11 update replaces the plain one
                v = next(_it)
                if not self.initialised and math.isfinite(th_k):
                    self.reset(th_k)             # before R11 is set: reset restores R(1)
                R = kf._R
                if v != last[0] and (self.adapter is None or R[0, 0] < v):  # on change, as the pipeline
                    last[0] = v
                    R = R.copy()
                    R[0, 0] = v
                    kf.set_R(R)
                last[0] = v
                return base(th_k, acc_k, gy_k)
        if deflection is not None:
            if not self.deflection:
                raise ValueError("a deflection schedule needs deflection_state=True")
            s2s, taus = (np.asarray(a, float).ravel() for a in deflection)
            if s2s.size != T or taus.size != T:
                raise ValueError("the deflection schedule must have one (sigma2, tau_c) per sample")
            inner = upd

            def upd(th_k, acc_k, gy_k, _it=iter(zip(s2s.tolist(), taus.tolist()))):  # noqa: F811
                s2, tau = next(_it)
                if not self.initialised and math.isfinite(th_k):
                    self.reset(th_k)
                self.set_deflection(s2, tau)         # no-op unless changed
                return inner(th_k, acc_k, gy_k)
        X, P, I, Rh, skipped = run_batch(upd, (th, acc, gy), self.kf, record_R, on_invalid)
        out = dict(theta_l=X[:, 1].copy(), dtheta_l=X[:, 2].copy(), b_a=-X[:, 3],
                   b_v=X[:, 4].copy() if self.use_gyro else np.full(T, np.nan),
                   x=X, P_diag=P, innovation=I, n_skipped=skipped)
        if record_R:
            out["R_diag"] = Rh
        return out
