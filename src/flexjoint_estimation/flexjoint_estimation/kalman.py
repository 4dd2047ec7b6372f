"""Generic discrete Kalman filter core (seed Chapter 3, §3.2.4; spec 02 §3.3, §3.5).

Predictor-corrector form of seed Eqs. (3.10)-(3.11) with the per-sample procedure of
spec ../shared/spec/02-single-joint-estimation.md §3.5:

1. read y(k), u(k)
2. innovation, S = C M C^T + R, gain by a linear solve (no explicit inverse)
3. correction, Z = M - L C M, symmetrised (Joseph form optional)
4. optional covariance adaptation hook (spec §5), producing R(k+1), Q(k+1)
5. M(k+1) = A Z A^T + B_w Q(k) B_w^T   (Q(k), not Q(k+1))
6. x^o(k+1) = A x(k) + B_u u(k)

Also the ZOH block-exponential discretisation (spec §3.3) and observability helpers.
No ROS imports: this is the pure core shared by nodes and offline tools.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Protocol, Tuple

import numpy as np
from scipy.linalg import expm
from scipy.linalg.lapack import dposv as _dposv

__all__ = [
    "LoadEstimate",
    "DiscreteKalmanFilter",
    "AdaptationHook",
    "zoh_discretize",
    "observability_matrix",
    "observability_rank",
    "controllability_rank",
    "as_covariance",
    "finite_float",
    "FilterModel",
]


@dataclass(slots=True)
class LoadEstimate:
    """A-posteriori load-side estimate of one sample (spec §3.5 step 7, §4.7).

    ``b_a`` / ``b_v`` are ``nan`` when the filter variant has no such bias state.
    ``P_diag`` are the a-posteriori variances diag Z(k) in the filter's own state order
    (see the filter's ``state_names``); ``innovation`` is y(k) - C x^o(k) (Eq. 3.10c).
    """

    theta_l: float
    dtheta_l: float
    b_a: float
    b_v: float
    P_diag: np.ndarray
    innovation: np.ndarray
    var_theta_l: float = math.nan
    var_dtheta_l: float = math.nan
    x: Optional[np.ndarray] = None
    k: int = -1


class AdaptationHook(Protocol):
    """Step-4 hook (spec §3.5/§5.8). Returns (R(k+1) or None, Q(k+1) or None)."""

    def update(self, kf: "DiscreteKalmanFilter", y: np.ndarray, x_post: np.ndarray,
               x_prior: np.ndarray, Z: np.ndarray, Z_prev: Optional[np.ndarray]
               ) -> Tuple[Optional[np.ndarray], Optional[np.ndarray]]: ...


def zoh_discretize(A, B_u, B_w, Ts: float):
    """ZOH block exponential, spec §3.3 / seed Eq. (3.9).

    expm([[A, B_u, B_w], [0, 0, 0], [0, 0, 0]] Ts) = [[A_d, B_du, B_dw], [0, I, 0], [0, 0, I]].
    """
    A = np.atleast_2d(np.asarray(A, float))
    B_u = np.asarray(B_u, float).reshape(A.shape[0], -1)
    B_w = np.asarray(B_w, float).reshape(A.shape[0], -1)
    n, nu, nw = A.shape[0], B_u.shape[1], B_w.shape[1]
    blk = np.zeros((n + nu + nw, n + nu + nw))
    blk[:n, :n] = A
    blk[:n, n:n + nu] = B_u
    blk[:n, n + nu:] = B_w
    E = expm(blk * Ts)
    return E[:n, :n].copy(), E[:n, n:n + nu].copy(), E[:n, n + nu:].copy()


def observability_matrix(A, C) -> np.ndarray:
    A = np.atleast_2d(np.asarray(A, float))
    C = np.atleast_2d(np.asarray(C, float))
    blocks, Ci = [], C
    for _ in range(A.shape[0]):
        blocks.append(Ci)
        Ci = Ci @ A
    return np.vstack(blocks)


def _scaled_rank(O: np.ndarray, rtol: float) -> int:
    # Column/row equilibration (a state/output scaling) leaves the rank unchanged but
    # keeps the SVD threshold meaningful for badly scaled models (DKF entries ~1e5).
    O = O.copy()
    for _ in range(3):
        c = np.linalg.norm(O, axis=0)
        O /= np.where(c > 0, c, 1.0)
        r = np.linalg.norm(O, axis=1)
        O /= np.where(r > 0, r, 1.0)[:, None]
    s = np.linalg.svd(O, compute_uv=False)
    return int(np.sum(s > rtol * s[0])) if s.size and s[0] > 0 else 0


def observability_rank(A, C, rtol: float = 1e-10) -> int:
    """Rank of [C; CA; ...; CA^(n-1)] (spec §3.3: 6 for DKF-AG, §4.5: 5 for KKF-AG)."""
    return _scaled_rank(observability_matrix(A, C), rtol)


def controllability_rank(A, B, rtol: float = 1e-10) -> int:
    """Rank of [B, AB, ...] ((A_d, B_dw) controllable, spec §3.7)."""
    A = np.atleast_2d(np.asarray(A, float))
    return _scaled_rank(observability_matrix(A.T, np.atleast_2d(np.asarray(B, float)).T), rtol)


def finite_float(name: str, v) -> float:
    """float(v), or ValueError naming the input (bad-input policy: sample rejected)."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={v!r} is not a number; sample rejected, "
                         "filter state unchanged") from None
    if not math.isfinite(f):
        raise ValueError(f"{name}={v!r} is not finite; sample rejected, filter state unchanged")
    return f


def as_covariance(v, size: int, name: str) -> np.ndarray:
    """Diagonal tuple/1-D array -> diag matrix; square 2-D array -> as is. Validated PD."""
    a = np.asarray(v, dtype=float)
    if a.ndim <= 1:
        a = np.atleast_1d(a)
        if a.size != size:
            raise ValueError(f"{name}: expected {size} diagonal entries, got {a.size}")
        a = np.diag(a)
    if a.shape != (size, size):
        raise ValueError(f"{name}: expected shape ({size},{size}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: non-finite entries")
    a = 0.5 * (a + a.T)
    try:
        np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name}: must be symmetric positive definite") from None
    return np.ascontiguousarray(a)


class DiscreteKalmanFilter:
    """Linear discrete KF in the seed's predictor-corrector form (Eqs. 3.10-3.11).

    State held between samples: the a-priori estimate x^o(k) and covariance M(k).
    After ``step`` the a-posteriori x(k), Z(k), gain L(k) and innovation are available.

    steady_state_tol: if set and no adapter is attached, the covariance recursion is
    frozen once |M_ij(k+1) - M_ij(k)| <= tol * sqrt(M_ii M_jj) for all i, j (checked every
    8th sample); from then on gain and Z are constant (a lean per-step path, ~3x faster).
    Off (None) by default = the seed's exact time-varying form. 1e-12 changes estimates
    by < 1e-9 in practice.
    """

    def __init__(self, Ad, Bdu, Bdw, Cd, Q, R, x_prior, M, *, joseph: bool = False,
                 adapter: Optional[AdaptationHook] = None,
                 steady_state_tol: Optional[float] = None, check_inputs: bool = True):
        self.Ad = np.ascontiguousarray(np.atleast_2d(np.asarray(Ad, float)))
        n = self.Ad.shape[0]
        self.Bdu = np.ascontiguousarray(np.asarray(Bdu, float).reshape(n, -1))
        self.Bdw = np.ascontiguousarray(np.asarray(Bdw, float).reshape(n, -1))
        self.Cd = np.ascontiguousarray(np.atleast_2d(np.asarray(Cd, float)))
        if self.Cd.shape[1] != n:
            raise ValueError("Cd has wrong number of columns")
        self.n, self.m = n, self.Cd.shape[0]
        self.nu, self.nw = self.Bdu.shape[1], self.Bdw.shape[1]
        # Precomputed constants of the per-step path.
        self._AdT = np.ascontiguousarray(self.Ad.T)
        self._CdT = np.ascontiguousarray(self.Cd.T)
        self._bu = self.Bdu[:, 0].copy() if self.nu == 1 else None
        self._I = np.eye(n)
        self.joseph = bool(joseph)
        self.adapter = adapter
        self.check_inputs = bool(check_inputs)
        self.steady_state_tol = steady_state_tol
        self._Q1 = as_covariance(Q, self.nw, "Q")
        self._R1 = as_covariance(R, self.m, "R")
        self.reset(x_prior, M)

    # ------------------------------------------------------------------ state
    def reset(self, x_prior, M) -> None:
        """Set x^o(1), M(1) (spec §3.6/§4.8: x_d(1) ~ N(x^o(1), M(1))).

        Also restores the constructor's Q(1), R(1) (undoing any adaptation).
        """
        xo = np.asarray(x_prior, float).reshape(self.n).copy()
        M = as_covariance(M, self.n, "M")
        if not np.all(np.isfinite(xo)):
            raise ValueError("x_prior must be finite")
        self._Q = self._Q1.copy()
        self._R = self._R1.copy()
        self._BQBt = self.Bdw @ self._Q @ self.Bdw.T
        self._xo = xo
        self._M = M
        self.M1 = M.copy()
        self._x = xo.copy()
        self._Z = M.copy()
        self._Z_prev: Optional[np.ndarray] = None
        self._L = np.zeros((self.n, self.m))
        self._Kt = np.zeros((self.m, self.n))
        self._S = self._R.copy()
        self._innov = np.zeros(self.m)
        self.k = 0          # index of the next sample to process (0-based)
        self.frozen = False

    @property
    def x(self) -> np.ndarray:
        """A-posteriori estimate x(k) of the last processed sample (Eq. 3.10a)."""
        return self._x

    @property
    def x_prior(self) -> np.ndarray:
        """A-priori estimate x^o of the next sample (Eq. 3.10b)."""
        return self._xo

    @property
    def Z(self) -> np.ndarray:
        return self._Z

    @property
    def Z_prev(self) -> Optional[np.ndarray]:
        return self._Z_prev

    @property
    def M(self) -> np.ndarray:
        return self._M

    @property
    def L(self) -> np.ndarray:
        return self._L

    @property
    def S(self) -> np.ndarray:
        return self._S

    @property
    def innovation(self) -> np.ndarray:
        return self._innov

    @property
    def Q(self) -> np.ndarray:
        return self._Q

    @property
    def R(self) -> np.ndarray:
        return self._R

    def set_Q(self, Q) -> None:
        self._Q = as_covariance(Q, self.nw, "Q")
        self._BQBt = self.Bdw @ self._Q @ self.Bdw.T
        self.frozen = False

    def set_R(self, R) -> None:
        self._R = as_covariance(R, self.m, "R")
        self.frozen = False

    def set_dynamics(self, Ad) -> None:
        """Replace A_d (same size), e.g. a re-measured correlation time of a coloured-noise state;
        applies from the next prediction."""
        Ad = np.ascontiguousarray(np.asarray(Ad, float))
        if Ad.shape != self.Ad.shape or not np.isfinite(Ad).all():
            raise ValueError(f"A_d must be a finite {self.Ad.shape} matrix")
        self.Ad = Ad
        self._AdT = np.ascontiguousarray(Ad.T)
        self.frozen = False

    def predict_only(self, u) -> np.ndarray:
        """Coast over a sample without a usable measurement: x(k) := x^o(k), Z(k) := M(k),
        then the prediction of Eqs. (3.10b)/(3.11b) with u(k). Returns x(k) (= the prior).

        Used by the estimator pipeline when a sensor part of one sample is missing or NaN, so
        that the filter's time base stays aligned with the stamps (no correction, no adaptation).
        """
        uf = float(u) if self.nu == 1 else None
        if uf is not None and not math.isfinite(uf):
            raise ValueError(f"non-finite input u={u!r} for a prediction-only step")
        x = self._xo
        bu_u = self._bu * uf if uf is not None else np.dot(self.Bdu, np.asarray(u, float).reshape(self.nu))
        M = self._M
        M_next = np.dot(np.dot(self.Ad, M), self._AdT)
        M_next += self._BQBt
        self._Z_prev = self._Z if self.k > 0 else None
        self._x, self._Z = x, M
        self._xo = np.dot(self.Ad, x) + bu_u
        self._M = M_next
        self._innov = np.zeros(self.m)
        self.frozen = False
        self.k += 1
        return x

    # ------------------------------------------------------------------- step
    def step(self, y, u) -> np.ndarray:
        """Process sample k: correction with y(k), prediction with u(k). Returns x(k).

        Raises ValueError (non-finite y/u or adapted covariance) or LinAlgError (S not
        positive definite; a ValueError subclass) before any state is modified, so the
        caller may catch ValueError and skip the sample.
        """
        dot = np.dot
        if self.check_inputs:
            y = np.asarray(y, float)
            if not (np.isfinite(y).all() and np.isfinite(u).all()):
                raise ValueError(f"non-finite measurement/input (y={y!r}, u={u!r}); "
                                 "sample rejected, filter state unchanged")
        xo = self._xo
        innov = y - dot(self.Cd, xo)                               # Eq. (3.10c)
        if self.nu == 1:
            bu_u = self._bu * float(u)
        else:
            bu_u = dot(self.Bdu, np.asarray(u, float).reshape(self.nu))

        if self.frozen:
            x = xo + dot(innov, self._Kt)                          # Eq. (3.10a), constant gain
            self._xo = dot(self.Ad, x) + bu_u                      # Eq. (3.10b)
            self._x = x
            self._innov = innov
            self.k += 1
            return x

        M = self._M
        CM = dot(self.Cd, M)
        S = dot(CM, self._CdT)
        S += self._R
        _, Kt, info = _dposv(S, CM)                                # Eq. (3.11a), Cholesky solve
        if info != 0:                                              # L^T = S^-1 C M
            raise np.linalg.LinAlgError(f"innovation covariance not positive definite "
                                        f"(LAPACK info={info}); sample rejected")
        x = xo + dot(innov, Kt)                                    # Eq. (3.10a)
        if self.joseph:
            IKC = self._I - dot(Kt.T, self.Cd)
            Z = dot(dot(IKC, M), IKC.T) + dot(dot(Kt.T, self._R), Kt)
        else:
            Z = M - dot(CM.T, Kt)                                  # Eq. (3.11c)
        Z += Z.T
        Z *= 0.5

        R_next = Q_next = None
        if self.adapter is not None:                               # spec §3.5 step 4
            Z_prev = self._Z if self.k > 0 else None               # Z(k-1); none at k=1
            R_next, Q_next = self.adapter.update(self, y, x, xo, Z, Z_prev)

        M_next = dot(dot(self.Ad, Z), self._AdT)                   # Eq. (3.11b), uses Q(k)
        M_next += self._BQBt
        self._xo = dot(self.Ad, x) + bu_u                          # Eq. (3.10b)

        if self.steady_state_tol is not None and self.adapter is None and self.k % 8 == 0:
            sd = np.sqrt(M.diagonal())          # change relative to sqrt(M_ii M_jj)
            if (np.abs(M_next - M) <= self.steady_state_tol * (sd[:, None] * sd)).all():
                self.frozen = True
        self._Z_prev = self._Z if self.k > 0 else None
        self._x, self._Z, self._M = x, Z, M_next
        self._Kt, self._S, self._innov = Kt, S, innov
        self._L = Kt.T
        if R_next is not None:
            self._R = R_next
        if Q_next is not None:
            self._Q = Q_next
            self._BQBt = self.Bdw @ Q_next @ self.Bdw.T
        self.k += 1
        return x


class FilterModel:
    """What KKF and DKF share around their DiscreteKalmanFilter ``kf``: the current (possibly
    adapted) covariances."""

    @property
    def R(self) -> np.ndarray:
        return self.kf.R

    @property
    def Q(self) -> np.ndarray:
        return self.kf.Q


def run_batch(update, inputs, kf, record_R: bool = False, on_invalid: str = "raise"):
    """The batch loop shared by KKF.run and DKF.run: one `update(*sample)` per row of `inputs`
    (a tuple of equal-length sequences). An invalid sample raises (with its index) or, with
    on_invalid='skip', leaves a NaN row and is counted. Returns X, P_diag, innovation, R_diag, skipped."""
    if on_invalid not in ("raise", "skip"):
        raise ValueError("on_invalid must be 'raise' or 'skip'")
    T = len(inputs[0])
    n, m = kf.Ad.shape[0], kf.Cd.shape[0]
    X, P, I = np.empty((T, n)), np.empty((T, n)), np.empty((T, m))
    Rh = np.empty((T, m)) if record_R else None
    skipped = 0
    for k, row in enumerate(zip(*inputs)):
        try:
            X[k] = update(*row)
        except ValueError as e:
            if on_invalid == "raise":
                raise ValueError(f"sample {k}: {e}") from None
            X[k] = P[k] = I[k] = np.nan
            if record_R:
                Rh[k] = np.nan
            skipped += 1
            continue
        P[k] = kf.Z.diagonal()
        I[k] = kf.innovation
        if record_R:
            Rh[k] = kf.R.diagonal()
    return X, P, I, Rh, skipped


def build_filter(Ad, Bdu, Bdw, Cd, Q, R, M0, cfg, R_envelope):
    """The covariance adapter (if cfg.adaptation) and the DiscreteKalmanFilter of a KKF or DKF,
    built the same way for both (inputs are validated by the caller)."""
    from .adaptation import CovarianceAdapter
    adapter = None
    if cfg.adaptation is not None:
        adapter = CovarianceAdapter(cfg.adaptation, Ad=Ad, Bdw=Bdw, Cd=Cd, R0=R, Q0=Q, Ts=cfg.Ts,
                                    R_envelope=R_envelope)
    kf = DiscreteKalmanFilter(Ad, Bdu, Bdw, Cd, Q, R, np.zeros(Ad.shape[0]), M0, joseph=cfg.joseph,
                              adapter=adapter, steady_state_tol=cfg.steady_state_tol, check_inputs=False)
    return adapter, kf
