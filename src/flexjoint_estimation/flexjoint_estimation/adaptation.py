"""Residual-based noise-covariance adaptation (seed §3.2.5, App. C.1; spec 02 §5).

Process noise, seed Eqs. (3.12)-(3.13):
    Q*(k)  = B^+ [dx dx^T + Z(k) - A Z(k-1) A^T] B^+^T,   dx = x(k) - x^o(k)
    Q(k+1) = Q(k) + (Q*(k) - Q(k)) / N_Q
Measurement noise, seed Eq. (3.14):
    R*(k)  = dy dy^T + C Z(k) C^T,                      dy = y(k) - C x(k)  (a-posteriori)
    R(k+1) = R(k) + (R*(k) - R(k)) / N_R

Windows per spec §5.6 (optional Remark 3.4 schedule N_start -> N after t_switch), and the
positive-definiteness / bounds projection of spec §5.7, applied after every update:
symmetrise, clip the diagonal, clip correlations to ±corr_clip, floor the eigenvalues of
the correlation matrix at corr_eig_floor, rebuild. ``mode='diag'`` drops off-diagonals.

The adapter is the step-4 hook of the per-sample procedure (spec §3.5, §5.8) and works
with any DiscreteKalmanFilter (KKF and DKF). R(k+1) is used by the gain at k+1; Q(k+1)
first enters M(k+2).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

__all__ = ["AdaptationConfig", "CovarianceAdapter", "project_covariance", "ClipStats", "DEFLECTION_PRIOR"]

_log = logging.getLogger(__name__)


@dataclass
class AdaptationConfig:
    """Switches and tunables of spec §5.5-§5.7 (defaults: spec §10 ``adaptation``)."""

    adapt_R: bool = True              # the seed's experiments adapt R only (§5.5)
    adapt_Q: bool = False
    N_R: float = 1000.0               # chirp default; 5000 for tracking (§5.6)
    N_Q: float = 1000.0
    N_start: Optional[float] = None   # Remark 3.4 schedule: window before t_switch_s
    t_switch_s: float = 1.0
    mode: str = "full"                # adapt_mode: 'full' (Eq. 3.14) | 'diag'
    bounded: bool = True              # §5.7 projection; False = raw seed update (studies)
    floor_factor: float = 1e-2        # P_min = floor_factor * diag(P(1))
    R_cap_profile: str = "envelope"   # 'envelope' (Fig. 3.7 axes) | 'safe' | 'none'
    R_cap: Optional[Sequence[float]] = None   # explicit R_max diagonal (overrides profile)
    R_safe_factor: float = 1e3        # 'safe': R_max = factor * diag(R(1))
    Q_cap_factor: float = 1e3         # Q_max = factor * diag(Q(1))
    Q_cap: Optional[Sequence[float]] = None
    corr_clip: float = 0.99
    corr_eig_floor: float = 1e-3
    q_first_update: str = "skip"      # at k=1 no Z(0): 'skip' | 'use_M1' (Z(0) := M(1))

    def __post_init__(self):
        if self.mode not in ("full", "diag"):
            raise ValueError(f"adaptation mode must be 'full' or 'diag', got {self.mode!r}")
        if self.R_cap_profile not in ("envelope", "safe", "none"):
            raise ValueError("R_cap_profile must be envelope|safe|none, "
                             f"got {self.R_cap_profile!r}")
        if self.q_first_update not in ("skip", "use_M1"):
            raise ValueError("q_first_update must be 'skip' or 'use_M1'")
        for nm in ("N_R", "N_Q"):
            if not getattr(self, nm) >= 1:
                raise ValueError(f"{nm} must be >= 1 (spec §5.6)")
        if self.N_start is not None and not self.N_start >= 1:
            raise ValueError("N_start must be >= 1")
        if self.bounded and not self.floor_factor > 0:
            raise ValueError("floor_factor must be > 0 when bounded")
        if not 0 < self.corr_clip < 1 or not 0 < self.corr_eig_floor < 1:
            raise ValueError("corr_clip and corr_eig_floor must lie in (0, 1)")


@dataclass
class ClipStats:
    """Counters of §5.7 interventions (for diagnostics; each event is also DEBUG-logged)."""

    low: np.ndarray
    high: np.ndarray
    corr: int = 0
    eig: int = 0

    @property
    def total(self) -> int:
        return int(self.low.sum() + self.high.sum()) + self.corr + self.eig


def _chol_ok(G, shift: float) -> bool:
    """True iff G - shift I is positive definite (Cholesky succeeds), G as nested lists."""
    m = len(G)
    L = [[0.0] * m for _ in range(m)]
    for i in range(m):
        Li, Gi = L[i], G[i]
        for j in range(i + 1):
            Lj = L[j]
            acc = Gi[j] - (shift if i == j else 0.0)
            for k in range(j):
                acc -= Li[k] * Lj[k]
            if i == j:
                if not acc > 0.0:
                    return False
                Li[i] = math.sqrt(acc)
            else:
                Li[j] = acc / Lj[j]
    return True


def _project_lists(p, lo, hi, corr_clip, eig_floor, stats) -> np.ndarray:
    # Small-matrix implementation of spec §5.7 on nested lists: the filters' R and Q are
    # at most 3x3, where plain floats are several times faster than numpy calls.
    m = len(p)
    d = [0.0] * m
    s = [0.0] * m
    clipped = False
    for i in range(m):                                             # §5.7 step 2
        v = p[i][i]
        if not math.isfinite(v):
            raise ValueError("adapted covariance is not finite; sample rejected")
        if v < lo[i]:
            clipped = True
            if stats is not None:
                stats.low[i] += 1
            v = lo[i]
        elif v > hi[i]:
            clipped = True
            if stats is not None:
                stats.high[i] += 1
            v = hi[i]
        d[i] = v
        s[i] = math.sqrt(v)
    if clipped and _log.isEnabledFor(logging.DEBUG):
        _log.debug("covariance diagonal clipped: %s -> [%s, %s]",
                   [p[i][i] for i in range(m)], lo, hi)
    G = [[1.0] * m for _ in range(m)]
    cc = False
    for i in range(1, m):                                          # §5.7 steps 1 and 3
        Gi, pi, si = G[i], p[i], s[i]
        for j in range(i):
            g = 0.5 * (pi[j] + p[j][i])                            # symmetrise
            if not math.isfinite(g):
                raise ValueError("adapted covariance is not finite; sample rejected")
            g /= si * s[j]                                         # correlation, clipped D
            if g > corr_clip:
                g, cc = corr_clip, True
            elif g < -corr_clip:
                g, cc = -corr_clip, True
            Gi[j] = G[j][i] = g
    if cc and stats is not None:
        stats.corr += 1
    # For m == 2 the eigenvalues 1 +- rho >= 1 - corr_clip > eig_floor already.
    if (m > 2 or eig_floor >= 1.0 - corr_clip) and not _chol_ok(G, eig_floor):
        Gn = np.array(G)
        w, V = np.linalg.eigh(Gn)
        Gn = np.dot(V * np.maximum(w, eig_floor), V.T)             # floor eigenvalues
        g = np.sqrt(Gn.diagonal())
        G = (Gn / (g[:, None] * g)).tolist()                       # rescale to unit diagonal
        if stats is not None:
            stats.eig += 1
        if _log.isEnabledFor(logging.DEBUG):
            _log.debug("correlation eigenvalues floored: %s", w)
    out = [[0.0] * m for _ in range(m)]
    for i in range(m):                                             # P = D^1/2 G D^1/2
        out[i][i] = d[i]
        for j in range(i):
            out[i][j] = out[j][i] = G[i][j] * s[i] * s[j]
    return np.array(out)


def project_covariance(P, lo, hi, corr_clip: float = 0.99, eig_floor: float = 1e-3,
                       stats: Optional[ClipStats] = None) -> np.ndarray:
    """Spec §5.7 rule: symmetrise, clip the diagonal to [lo, hi], form the correlation
    matrix with the clipped diagonal, clip its off-diagonals to ±corr_clip, floor its
    eigenvalues at eig_floor, rescale to unit diagonal, rebuild.

    Returns a new exactly symmetric positive definite matrix with diagonal in [lo, hi]
    and |correlations| <= corr_clip; after the floor-then-rescale step the correlation
    eigenvalues are >= eig_floor / m (the rescale divides by diagonals >= 1). Raises
    ValueError if P is not finite (the filter then rejects the sample unchanged).
    """
    P = np.asarray(P, float)
    return _project_lists(P.tolist(), np.ravel(lo).tolist(), np.ravel(hi).tolist(),
                          corr_clip, eig_floor, stats)


class CovarianceAdapter:
    """Step-4 hook implementing Eqs. (3.12)-(3.14) with the spec §5.7 projection.

    Parameters: Ad, Bdw, Cd of the discrete model, the initial R(1), Q(1), sample time,
    and the filter's 'envelope' R cap (Fig. 3.7 axis tops for its output channels).
    """

    def __init__(self, cfg: AdaptationConfig, *, Ad, Bdw, Cd, R0, Q0, Ts: float,
                 R_envelope: Optional[Sequence[float]] = None):
        self.cfg = cfg
        self.Ts = float(Ts)
        self.Ad = np.asarray(Ad, float)
        self.Cd = np.asarray(Cd, float)
        Bdw = np.asarray(Bdw, float)
        n, nw = Bdw.shape
        R0 = np.asarray(R0, float)
        Q0 = np.asarray(Q0, float)
        if np.linalg.matrix_rank(Bdw) < nw:
            raise ValueError("B_dw must have full column rank for Eq. (3.13)")
        # Eq. (3.13a) thin / (3.13b) fat pseudo-inverse.
        if n >= nw:
            self.Bpinv = np.linalg.solve(Bdw.T @ Bdw, Bdw.T)
        else:
            self.Bpinv = Bdw.T @ np.linalg.inv(Bdw @ Bdw.T)
        self._BpinvT = self.Bpinv.T.copy()
        self._CdT = self.Cd.T.copy()
        self._AdT = self.Ad.T.copy()
        rd, qd = np.diag(R0).copy(), np.diag(Q0).copy()
        self.R_min = cfg.floor_factor * rd
        self.Q_min = cfg.floor_factor * qd
        if cfg.R_cap is not None:
            self.R_max = np.asarray(cfg.R_cap, float).reshape(rd.size).copy()
        elif cfg.R_cap_profile == "envelope" and R_envelope is not None:
            self.R_max = np.asarray(R_envelope, float).reshape(rd.size).copy()
        elif cfg.R_cap_profile == "envelope":
            if cfg.adapt_R and cfg.bounded:
                raise ValueError("R_cap_profile='envelope' needs the filter's envelope caps")
            self.R_max = np.full(rd.size, np.inf)
        elif cfg.R_cap_profile == "safe":
            self.R_max = cfg.R_safe_factor * rd
        else:
            self.R_max = np.full(rd.size, np.inf)
        self.Q_max = (np.asarray(cfg.Q_cap, float).reshape(qd.size).copy()
                      if cfg.Q_cap is not None else cfg.Q_cap_factor * qd)
        if np.any(self.R_max < self.R_min) or np.any(self.Q_max < self.Q_min):
            raise ValueError("adaptation caps must not be below the floors")
        self._R_lo, self._R_hi = self.R_min.tolist(), self.R_max.tolist()
        self._Q_lo, self._Q_hi = self.Q_min.tolist(), self.Q_max.tolist()
        self.R_stats = ClipStats(np.zeros(rd.size, int), np.zeros(rd.size, int))
        self.Q_stats = ClipStats(np.zeros(qd.size, int), np.zeros(qd.size, int))

    def window(self, N_end: float, k: int) -> float:
        """Moving-average window at sample k (spec §5.6, Remark 3.4 schedule)."""
        c = self.cfg
        if c.N_start is not None and k * self.Ts < c.t_switch_s:
            return c.N_start
        return N_end

    def _finish(self, p, lo, hi, stats):
        # p: updated covariance as nested lists
        c = self.cfg
        m = len(p)
        if c.mode == "diag":                                       # §5.7 item 4
            p = [[p[i][j] if i == j else 0.0 for j in range(m)] for i in range(m)]
        if c.bounded:
            return _project_lists(p, lo, hi, c.corr_clip, c.corr_eig_floor, stats)
        P = np.array(p)
        return 0.5 * (P + P.T)

    def update(self, kf, y, x_post, x_prior, Z, Z_prev
               ) -> Tuple[Optional[np.ndarray], Optional[np.ndarray]]:
        c = self.cfg
        dot = np.dot
        R_next = Q_next = None
        if c.adapt_R:
            dy = (y - dot(self.Cd, x_post)).tolist()               # Eq. (3.14b)
            czc = dot(dot(self.Cd, Z), self._CdT).tolist()
            r = kf.R.tolist()
            w = 1.0 / self.window(c.N_R, kf.k)
            m = len(dy)
            # Eq. (3.14a) R* = dy dy^T + C Z C^T;  Eq. (3.14c) R + (R* - R) / N_R
            p = [[r[i][j] + (dy[i] * dy[j] + czc[i][j] - r[i][j]) * w for j in range(m)]
                 for i in range(m)]
            R_next = self._finish(p, self._R_lo, self._R_hi, self.R_stats)
        if c.adapt_Q:
            if Z_prev is None and c.q_first_update == "use_M1":
                Z_prev = kf.M1
            if Z_prev is not None:
                dx = x_post - x_prior                              # Eq. (3.12b)
                inner = dx[:, None] * dx
                inner += Z
                inner -= dot(dot(self.Ad, Z_prev), self._AdT)
                Q_star = dot(dot(self.Bpinv, inner), self._BpinvT)  # Eqs. (3.12a), (3.13)
                Q = kf.Q
                Q_next = Q + (Q_star - Q) * (1.0 / self.window(c.N_Q, kf.k))  # Eq. (3.12c)
                Q_next = self._finish(Q_next.tolist(), self._Q_lo, self._Q_hi, self.Q_stats)
        return R_next, Q_next


# ------------------------------------------------------------------------------------------------
# Pseudo-measurement noise from the data (issue 22; spec 02 §8.8 lesson 2). Not in the seed.
#
# The KKF's pseudo-measurement theta_m/N differs from theta_l by the joint deflection
# delta = theta_m/N - theta_l (plus transmission error). Table 3.1 gives it the encoder's
# quantisation variance (8.2e-9 rad^2), and Eq. (3.14) cannot raise it: its a-posteriori residual
# shrinks with R, so R11 -> floor is a fixed point and the filter follows theta_m/N (the literal
# S3 result). delta is not white: it is a slow, coloured error (sigma ~ 0.4 mrad, correlated over
# ~0.1-0.3 s in closed loop). A white sequence of the same low-frequency power has the variance
#     R11 = sum_k C_delta(k) = sigma^2 (1 + 2 sum_{k>=1} rho(k)) ~= 2 sigma^2 tau_c / T_s
# (the long-run variance; for an Ornstein-Uhlenbeck error exactly the PSD at 0 divided by T_s).
# sigma^2 and rho are measured without ground truth from the structure function of the
# increments of the pseudo-measurement minus the integrated rate sensor (gyro):
#     D(L) = Var[(y(k) - y(k-L)) - T_s sum_{j=k-L+1}^{k} g(j)] = 2 sigma^2 (1 - rho(L)) + L var_g T_s^2
# (the constant gyro bias drops out of the variance; the white gyro noise is subtracted), so
# h(L) = (D(L) - L var_g T_s^2) / 2 -> sigma^2 at lags beyond the correlation time, and
# rho(L) = 1 - h(L) / sigma^2. The error model is open loop (it does not use the filter's
# state), so it cannot collapse the way Eq. (3.14) does, and it is the same for any kinematic
# filter with a "joint angle from the motor side" pseudo-measurement and a rate sensor on the
# link: the arm's per-joint channels use one instance each.
# ------------------------------------------------------------------------------------------------
# Deflection-state prior (kkf.py's deflection_state) until the data have shown a full window of motion:
# sigma = 0.4 mrad, tau_c = 0.1 s, the closed-loop figures the R11 prior is derived from
# (docs/estimation.md), not fitted to ground truth.
DEFLECTION_PRIOR = dict(sigma2=(4e-4) ** 2, tau_c=0.1)


@dataclass
class DeflectionNoiseConfig:
    """Window and lags of the deflection-noise estimate (times in seconds)."""

    window_s: float = 10.0       # sliding data window (several correlation times and motions)
    max_lag_s: float = 1.0       # longest lag: beyond the closed-loop correlation time (~0.1-0.3 s)
    update_every: int = 250      # recompute every n samples (4 Hz at 1 kHz)
    # lags up to (data in the window) / min_fill are used, so the estimate starts with the first
    # motion and widens to max_lag_s
    min_fill: float = 4.0

    def __post_init__(self):
        if not (self.window_s > 0 and self.max_lag_s > 0 and self.window_s >= 2 * self.max_lag_s):
            raise ValueError("deflection noise: need window_s >= 2 max_lag_s > 0")
        if not self.update_every >= 1 or not self.min_fill >= 1:
            raise ValueError("deflection noise: update_every >= 1 and min_fill >= 1 required")


class DeflectionNoise:
    """Running long-run variance of a pseudo-measurement's coloured error (see the block above).

    ``push(y, g)`` per sample: y = the pseudo-measurement's source (theta_m_s / N, rad), g = the
    rate sensor of the same angle (gyro, rad/s); either may be NaN (a lost or bad sample: the
    increments across it are dropped, the time base is kept). ``value`` is the R11 in force
    (``prior`` until a full lag range of data with motion in it), ``sigma2`` / ``tau_c`` the
    fitted statistics of the last window, ``sigma2_used`` / ``tau_used`` the ones in force with
    ``value`` (the deflection state's parameters: the prior until measured, never below the floor
    and one sample). Every lag's increment sums are kept over the sliding window, so a sample
    costs O(lags) and ``schedule`` (the offline fast engine) gives the same values from cumulative
    sums over a whole record.
    """

    def __init__(self, Ts: float, floor: float, prior: float, rate_noise_var: float = 0.0,
                 cfg: Optional[DeflectionNoiseConfig] = None):
        if not (Ts > 0 and floor > 0 and prior >= floor and rate_noise_var >= 0):
            raise ValueError("DeflectionNoise: Ts > 0, prior >= floor > 0 and rate_noise_var >= 0 "
                             "required")
        self.cfg = cfg = cfg or DeflectionNoiseConfig()
        self.Ts, self.floor, self.prior, self.var_g = float(Ts), float(floor), float(prior), float(rate_noise_var)
        # evidence of motion: the deflection variance must exceed a few times the encoder's
        # own per-sample variance (the floor), else the window saw the joint at rest
        self.evidence = 4.0 * self.floor
        self.W = max(4, int(round(cfg.window_s / Ts)))
        self.Lmax = max(2, min(int(round(cfg.max_lag_s / Ts)), self.W // 2))
        self.lags = np.array(sorted({int(round(v)) for v in np.geomspace(1, self.Lmax, 14)}),
                             dtype=np.int64)
        self._gyro_term = self.lags * self.var_g * self.Ts ** 2      # white gyro noise in D(L)
        self.reset()

    def reset(self) -> None:
        self._B = self.W + self.Lmax                   # ring of z: the window plus the longest lag
        self._z = np.full(self._B, np.nan)             # z = y - integral of g
        self.n = 0
        self._cum = 0.0
        self._g_prev = 0.0
        self.value = self.prior
        self.sigma2 = math.nan
        self.tau_c = math.nan
        self.sigma2_used = DEFLECTION_PRIOR["sigma2"]
        self.tau_used = DEFLECTION_PRIOR["tau_c"]
        self.updates = 0

    @property
    def measured(self) -> float:
        """The data's value alone (nan until a full window with motion), for the health check."""
        return self.value if self.updates else math.nan

    def restart(self) -> None:
        """Forget the data window (a restart or reset of the record) but keep the learned value
        as the new prior: it describes the joint and its motion, not one run."""
        v, s2, tau = self.value, self.sigma2_used, self.tau_used
        self.reset()
        self.value, self.sigma2_used, self.tau_used = v, s2, tau

    def push(self, y: float, g: float) -> bool:
        """Add one sample; True when ``value`` changed (it applies from the next sample)."""
        n = self.n
        g_ok = g == g and abs(g) < math.inf
        if g_ok:
            self._g_prev = g
        # the rate integral must not lose a lost sample's share: hold the last gyro reading
        self._cum += (g if g_ok else self._g_prev) * self.Ts
        if g_ok and y == y and abs(y) < math.inf:
            self._z[n % self._B] = y - self._cum
        else:
            self._z[n % self._B] = math.nan     # unknown: increments to and from it are dropped
        self.n = n = n + 1
        if n % self.cfg.update_every:
            return False
        # the increments dz_i = z_i - z_{i-L} of samples i in the window [n-W, n-1], i >= L
        m = min(n, self._B)
        i0 = n % self._B
        z = np.concatenate((self._z[i0:], self._z[:i0])) if n >= self._B else self._z[:n]
        first = n - m                                  # sample index of z[0]
        nl = len(self.lags)
        S1, S2, cnt = np.zeros(nl), np.zeros(nl), np.zeros(nl, dtype=np.int64)
        lo = max(0, n - self.W)
        for j, L in enumerate(self.lags):
            a = max(lo, int(L)) - first               # z index of the first increment's end
            if a >= m:
                continue
            dz = z[a:] - z[a - L:m - L]
            ok = np.isfinite(dz)
            if not ok.all():
                dz = dz[ok]
            cnt[j] = dz.size
            S1[j] = dz.sum()
            S2[j] = np.dot(dz, dz)
        old = self.value, self.sigma2_used, self.tau_used
        self.value = self.from_sums(S1, S2, cnt, min(n, self.W), old[0])
        return (self.value, self.sigma2_used, self.tau_used) != old

    def from_sums(self, S1, S2, cnt, n_win: int, current: float) -> float:
        """R11 from the window's increment sums per lag (shared by ``push`` and ``schedule``)."""
        use = (self.lags * self.cfg.min_fill <= n_win) & (cnt >= 16)
        if use.sum() < 4 or not use[-1]:
            # no full lag range yet (start-up): keep the prior. Trusting theta_m/N too much at
            # the first motion bakes its deflection into the estimate and the gyro-bias state
            return current
        c = cnt.astype(float)
        h = 0.5 * (S2 / c - (S1 / c) ** 2 - self._gyro_term)
        s2 = float(h[-1])
        self.sigma2 = s2
        if not (math.isfinite(s2) and s2 > self.evidence):
            # no deflection above the encoder's own noise in the window (the joint is at rest):
            # a rest period must not lower R11 before the next motion
            return current
        rho = np.clip(1.0 - h / s2, 0.0, 1.0)
        # sum_{k>=1} rho(k) by the trapezoid rule over the geometric lag grid (rho(0) = 1)
        L = np.concatenate(([0.0], self.lags.astype(float)))
        r = np.concatenate(([1.0], rho))
        tail = max(float(np.sum(0.5 * (r[1:] + r[:-1]) * np.diff(L))) - 0.5, 0.0)
        self.tau_c = tail * self.Ts
        self.updates += 1
        self.sigma2_used = max(self.floor, s2)
        self.tau_used = max(self.Ts, self.tau_c)
        return max(self.floor, s2 * (1.0 + 2.0 * tail))

    def schedule(self, y, g, start: int = 0) -> np.ndarray:
        """R11 in force at every sample of a whole record (what per-sample ``push`` calls give,
        to rounding): values[k] is used by the filter at sample k; the first ``start`` samples
        get the floor (the pipeline's start phase). Resets the estimator first and leaves it as
        after the last sample. The deflection state's (sigma2_used, tau_used) per sample are left
        in ``deflection_schedule`` (sigma2 at the floor in the start phase)."""
        y = np.asarray(y, float)
        g = np.asarray(g, float)
        T = len(y)
        start0 = int(start)
        self.reset()
        gok = np.isfinite(g)
        good = np.isfinite(y) & gok
        idx = np.where(gok, np.arange(T), -1)              # hold the last gyro reading (push)
        np.maximum.accumulate(idx, out=idx)
        gh = np.where(idx >= 0, g[np.maximum(idx, 0)], 0.0)
        cum = np.cumsum(gh * self.Ts)
        z = np.where(good, y - cum, np.nan)
        nl = len(self.lags)
        # cumulative sums of dz, dz^2 and counts per lag, indexed by sample (prefix sums)
        D = np.zeros((nl, T))                      # increments per lag (0 where undefined)
        OK = np.zeros((nl, T), dtype=np.int64)
        for j, L in enumerate(self.lags):
            if L < T:
                d0 = z[L:] - z[:-L]
                ok = np.isfinite(d0)
                D[j, L:] = np.where(ok, d0, 0.0)
                OK[j, L:] = ok
        P1 = np.zeros((nl, T + 1))                 # prefix sums along the record, all lags at once
        P2 = np.zeros((nl, T + 1))
        PC = np.zeros((nl, T + 1), dtype=np.int64)
        P1[:, 1:] = np.cumsum(D, axis=1)
        P2[:, 1:] = np.cumsum(D * D, axis=1)
        PC[:, 1:] = np.cumsum(OK, axis=1)
        out = np.empty(T)
        s2o, tauo = np.empty(T), np.empty(T)
        v = self.prior
        U = self.cfg.update_every
        start = 0
        for n in range(U, T + 1, U):               # after sample n-1: a new value from sample n
            out[start:n] = v
            s2o[start:n], tauo[start:n] = self.sigma2_used, self.tau_used
            a = max(0, n - self.W)
            v = self.from_sums(P1[:, n] - P1[:, a], P2[:, n] - P2[:, a], PC[:, n] - PC[:, a], min(n, self.W), v)
            start = n
        out[start:] = v
        s2o[start:], tauo[start:] = self.sigma2_used, self.tau_used
        out[:start0] = self.floor
        s2o[:start0] = self.floor
        self.deflection_schedule = (s2o, tauo)
        self.value = v
        self.n = T
        return out
