"""FANUC nominal decoupled model (seed Eqs. 2.26-2.35, spec 01 §5): Mn at q_h, per-joint A/B,
transfer functions, resonances and the fictitious disturbances (2.27).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .. import lugre
from .config import FanucConfig, load_config
from .plant import FlexState
from .robot import FanucRobot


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
            F = lugre.force_continuous(z, dqm, fr)                            # Eq. (2.17c)
            if cfg.drive.load_friction_velocity == "load":
                vl = N * dql
                Fl = lugre.force_continuous(z_l, vl, fr)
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
