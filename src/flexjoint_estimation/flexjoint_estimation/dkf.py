"""Dynamic-model Kalman filter DKF-AG / DKF-A (seed §3.2.2, §3.2.4-§3.2.5; spec 02 §3, §5).

Model, seed Eqs. (3.2)-(3.3) (spec §1.3, §3.1): x = [theta_m, dtheta_m, theta_l, dtheta_l,
b_a, b_v], input = commanded motor torque u_s, outputs = [theta_m_s, gyro, acc], where the
accelerometer row is A_c4 x + b_a (load acceleration from the model's 4th row). Process
noise w = [-n_u, n_ba, n_bv]. DKF-A (§3.2) drops the gyro row, b_v and n_bv.
The nominal model parameters are plain floats (they may differ from the true plant).
ZOH discretisation (§3.3), Eqs. (3.10)-(3.11), initialisation §3.6, adaptation §5.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from flexjoint_sim.model.twomass import two_mass_matrices

from .adaptation import AdaptationConfig
from .kalman import (FilterModel, LoadEstimate, as_covariance, build_filter, finite_float, run_batch,
                     zoh_discretize)
from .kkf import TABLE_3_1

__all__ = ["DKF", "DKFConfig", "LoadEstimate", "joint_model", "dkf_continuous_model",
           "dkf_discrete_model", "DKF_R_ENVELOPE", "DKF_M0"]

# Spec §5.7 'envelope' R caps (Fig. 3.7 axis tops), per output channel.
DKF_R_ENVELOPE = dict(sm=5e-3, vl=1.5e-3, al=15.0)
# Spec §3.6 M(1) per state (proposed).
DKF_M0 = dict(theta_m=1e-8, dtheta_m=1e-4, theta_l=1e-8, dtheta_l=1e-4, b_a=1e-2, b_v=4e-4)


def joint_model(J_m, J_l, k_j, d_j, d_m, d_l, N):
    """(A_c, B_uc) of the linear joint, Eq. (3.2), x = [theta_m, dtheta_m, theta_l, dtheta_l]:
    the plant's own Eq. (2.12) matrices (flexjoint_sim.model.twomass), one formula for both."""
    return two_mass_matrices(N, J_m, J_l, k_j, d_j, d_m, d_l)


@dataclass
class DKFConfig:
    """Nominal model (defaults: Table 2.1) and filter settings.

    Q order (n_u, n_ba, n_bv); R order (n_sm, n_vl, n_al); entries of absent channels are
    omitted (DKF-A: Q=(n_u, n_ba), R=(n_sm, n_al)). Defaults: spec §8.4 S1 rows.
    In the project the nominal parameters come from flexjoint_sim's parameter files;
    use ``DKFConfig.from_plant(params, **overrides)``.
    """

    J_m: float = 5.313e-4
    J_l: float = 6.8
    k_j: float = 31000.0
    d_j: float = 47.0
    d_m: float = 1.114e-3
    d_l: float = 0.0
    N: float = 80.0
    use_gyro: bool = True
    use_acc: bool = True
    Ts: float = 1e-3
    Q: Optional[tuple] = None
    R: Optional[tuple] = None
    M0: Optional[tuple] = None
    adaptation: Optional[AdaptationConfig] = None
    joseph: bool = False
    steady_state_tol: Optional[float] = None

    _ALIASES = dict(J_m=("J_m", "Jm"), J_l=("J_l", "Jl"), k_j=("k_j", "kj"),
                    d_j=("d_j", "dj"), d_m=("d_m", "dm"), d_l=("d_l", "dl"), N=("N",))

    @classmethod
    def from_plant(cls, params, **overrides) -> "DKFConfig":
        """Copy J_m, J_l, k_j, d_j, d_m, d_l, N from any object/mapping (names 'J_m' or
        'Jm' style), without importing its type."""
        kw = {}
        for field, names in cls._ALIASES.items():
            for nm in names:
                v = params.get(nm) if isinstance(params, dict) else getattr(params, nm, None)
                if v is not None:
                    kw[field] = float(v)
                    break
            else:
                raise ValueError(f"plant parameters lack {field!r}")
        kw.update(overrides)
        return cls(**kw)

    def channels(self):
        return ("sm",) + (("vl",) if self.use_gyro else ()) + (("al",) if self.use_acc else ())

    def default_Q(self):
        t = TABLE_3_1
        return (t["n_u"],) + ((t["n_ba"],) if self.use_acc else ()) + \
            ((t["n_bv"],) if self.use_gyro else ())

    def default_R(self):
        t = TABLE_3_1
        m = dict(sm=t["n_sm"], vl=t["n_vl"], al=t["n_al"])
        return tuple(m[c] for c in self.channels())

    def default_M0(self):
        v = DKF_M0
        return (v["theta_m"], v["dtheta_m"], v["theta_l"], v["dtheta_l"]) + \
            ((v["b_a"],) if self.use_acc else ()) + ((v["b_v"],) if self.use_gyro else ())


def dkf_continuous_model(cfg: DKFConfig):
    """(A_m, B_mu, B_mw, C_m) of Eq. (3.3) (spec §3.1) or its reductions (§3.2)."""
    for nm in ("J_m", "J_l", "k_j", "N"):
        if not getattr(cfg, nm) > 0:
            raise ValueError(f"DKF model parameter {nm} must be > 0")
    Ac, Buc = joint_model(cfg.J_m, cfg.J_l, cfg.k_j, cfg.d_j, cfg.d_m, cfg.d_l, cfg.N)
    ia = 4 if cfg.use_acc else None                     # index of b_a
    ig = 4 + int(cfg.use_acc) if cfg.use_gyro else None  # index of b_v
    n = 4 + int(cfg.use_acc) + int(cfg.use_gyro)
    A = np.zeros((n, n))
    A[:4, :4] = Ac
    Bu = np.zeros((n, 1))
    Bu[:4] = Buc
    Bw = np.zeros((n, n - 3))                 # w = [-n_u, (n_ba), (n_bv)]
    Bw[:4, 0] = Buc[:, 0]
    for j, i in enumerate(i for i in (ia, ig) if i is not None):
        Bw[i, 1 + j] = 1.0
    rows = []
    r = np.zeros(n)
    r[0] = 1.0                                # theta_m_s = theta_m + n_sm
    rows.append(r)
    if cfg.use_gyro:
        r = np.zeros(n)
        r[3] = r[ig] = 1.0                    # gyro = dtheta_l + b_v + n_vl
        rows.append(r)
    if cfg.use_acc:
        r = np.zeros(n)
        r[:4] = Ac[3]                         # acc = A_c4 x + b_a + n_al
        r[ia] = 1.0
        rows.append(r)
    return A, Bu, Bw, np.array(rows)


def dkf_discrete_model(cfg: DKFConfig):
    """ZOH discretisation (spec §3.3) -> (A_d, B_du, B_dw, C_d = C_m)."""
    A, Bu, Bw, C = dkf_continuous_model(cfg)
    Ad, Bdu, Bdw = zoh_discretize(A, Bu, Bw, cfg.Ts)
    return Ad, Bdu, Bdw, C


class DKF(FilterModel):
    """DKF-AG (default), DKF-A (use_gyro=False); also encoder-only (use_acc=False too).

    ``step(theta_m_s(k), u_s(k), gyro_s(k), acc_s(k))``: correction with the sample-k
    measurements, prediction with the torque u_s(k) applied over [k Ts, (k+1) Ts).
    theta_m_s is motor-side rad; u_s is motor torque in N m. The first ``step`` resets
    the filter if ``reset`` was not called. Bad input raises ValueError, state unchanged.
    """

    def __init__(self, cfg: DKFConfig = None):
        cfg = DKFConfig() if cfg is None else cfg
        if not cfg.Ts > 0:
            raise ValueError("Ts must be > 0")
        self.cfg = cfg
        self.use_gyro, self.use_acc = bool(cfg.use_gyro), bool(cfg.use_acc)
        self.N = float(cfg.N)
        self.Ad, self.Bdu, self.Bdw, self.Cd = dkf_discrete_model(cfg)
        n, m = self.Ad.shape[0], self.Cd.shape[0]
        self.state_names = ("theta_m", "dtheta_m", "theta_l", "dtheta_l") + \
            (("b_a",) if self.use_acc else ()) + (("b_v",) if self.use_gyro else ())
        self.output_names = tuple(dict(sm="theta_m_s", vl="gyro", al="acc")[c]
                                  for c in cfg.channels())
        self._ia = self.state_names.index("b_a") if self.use_acc else None
        self._ig = self.state_names.index("b_v") if self.use_gyro else None
        self._jg = self.output_names.index("gyro") if self.use_gyro else None
        self._ja = self.output_names.index("acc") if self.use_acc else None
        Q = as_covariance(cfg.default_Q() if cfg.Q is None else cfg.Q, self.Bdw.shape[1],
                          "DKF Q")
        R = as_covariance(cfg.default_R() if cfg.R is None else cfg.R, m, "DKF R")
        self._M0 = as_covariance(cfg.default_M0() if cfg.M0 is None else cfg.M0, n, "DKF M0")
        env = tuple(DKF_R_ENVELOPE[c] for c in cfg.channels())
        self.adapter, self.kf = build_filter(self.Ad, self.Bdu, self.Bdw, self.Cd, Q, R, self._M0, cfg, env)
        self._y = np.zeros(m)
        self.initialised = False

    def reset(self, theta_m_s0: float) -> None:
        """Initialise at rest (spec §3.6): x^o(1) = [th, 0, th/N, 0, 0, 0], M(1) default."""
        th = finite_float("theta_m_s0", theta_m_s0)
        x0 = np.zeros(self.Ad.shape[0])
        x0[0] = th
        x0[2] = th / self.N
        self.kf.reset(x0, self._M0)
        self.initialised = True

    def reset_state(self, x_prior, M) -> None:
        """Start from a given prior (state hand-over from another filter); Q, R restart."""
        self.kf.reset(np.asarray(x_prior, float), M)
        self.initialised = True

    def coast(self, u_s: float) -> np.ndarray:
        """Prediction-only step (a sample with missing/NaN measurements): x(k) := x^o(k),
        predicted with the torque u_s(k). Returns x(k)."""
        if not self.initialised:
            raise ValueError("cannot coast an uninitialised DKF")
        return self.kf.predict_only(finite_float("u_s", u_s))

    def update(self, theta_m_s: float, u_s: float, gyro_s: Optional[float] = None,
               acc_s: Optional[float] = None) -> np.ndarray:
        """Like ``step`` but returns only x(k) (lean per-sample path for the node)."""
        return self._update(theta_m_s, u_s, gyro_s, acc_s)

    def _update(self, theta_m_s, u_s, gyro_s, acc_s):
        th = finite_float("theta_m_s", theta_m_s)      # validate all before any change
        u = finite_float("u_s", u_s)
        y = self._y
        if self.use_gyro:
            if gyro_s is None:
                raise ValueError("DKF-AG needs gyro_s; sample rejected, filter state unchanged")
            y[self._jg] = finite_float("gyro_s", gyro_s)
        if self.use_acc:
            if acc_s is None:
                raise ValueError("DKF needs acc_s (use_acc=True); sample rejected, "
                                 "filter state unchanged")
            y[self._ja] = finite_float("acc_s", acc_s)
        if not self.initialised:
            self.reset(th)
        y[0] = th
        return self.kf.step(y, u)                      # Eqs. (3.10)-(3.11)

    def step(self, theta_m_s: float, u_s: float, gyro_s: Optional[float] = None,
             acc_s: Optional[float] = None) -> LoadEstimate:
        x = self._update(theta_m_s, u_s, gyro_s, acc_s)
        kf = self.kf
        xs = x.tolist()
        pd = kf.Z.diagonal().copy()
        return LoadEstimate(xs[2], xs[3],
                            xs[self._ia] if self.use_acc else math.nan,
                            xs[self._ig] if self.use_gyro else math.nan,
                            pd, kf.innovation.copy(), pd[2], pd[3], x.copy(), kf.k - 1)

    def run(self, theta_m_s, u_s, gyro_s=None, acc_s=None, record_R: bool = False,
            on_invalid: str = "raise") -> dict:
        """Batch replay; same outputs and bad-sample policy as KKF.run."""
        th = np.asarray(theta_m_s, float).ravel()
        u = np.asarray(u_s, float).ravel()
        T = th.size
        if u.size != T:
            raise ValueError("theta_m_s and u_s must have equal length")

        def _col(v, name, needed):
            if not needed:
                return [None] * T
            if v is None:
                raise ValueError(f"DKF configuration needs {name}")
            v = np.asarray(v, float).ravel()
            if v.size != T:
                raise ValueError(f"{name} must have the same length")
            return v

        gy = _col(gyro_s, "gyro_s", self.use_gyro)
        ac = _col(acc_s, "acc_s", self.use_acc)
        X, P, I, Rh, skipped = run_batch(self._update, (th, u, gy, ac), self.kf, record_R, on_invalid)
        nan = np.full(T, np.nan)
        out = dict(theta_l=X[:, 2].copy(), dtheta_l=X[:, 3].copy(),
                   b_a=X[:, self._ia].copy() if self.use_acc else nan,
                   b_v=X[:, self._ig].copy() if self.use_gyro else nan.copy(),
                   x=X, P_diag=P, innovation=I, n_skipped=skipped)
        if record_R:
            out["R_diag"] = Rh
        return out
