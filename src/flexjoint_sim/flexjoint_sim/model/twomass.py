"""Per-joint two-mass model of a nominal joint: Delta(s), transfer functions, state space.

Seed Eqs. (2.8)-(2.12) (single joint), (2.31)-(2.33) (per joint of the decoupled robot) and the
rigid-transmission simplification (7.9)-(7.10) of ch. 7, in
the NominalJoints arrays (model/nominal.py) the estimators, controllers and learners use, and the
F1/F2 feedforward filters built from them (Eqs. 6.7, 6.8, 8.3).
"""
from __future__ import annotations

import numpy as np

MODELS = ("Plu", "Pmu", "Plu_s2", "Pmu_s")


def params(nom, i: int):
    """(N, Jm, Jl, kj, dj, dm, dl) of joint i as floats."""
    return tuple(float(np.asarray(getattr(nom, k))[i]) for k in ("N", "Jm", "Jl", "kj", "dj", "dm", "dl"))


def two_mass_matrices(N, Jm, Jl, kj, dj, dm, dl):
    """(Ac, Buc) of the linear two-mass joint, Eq. (2.12) (= the DKF's Eq. 3.2),
    x = [theta_m, dtheta_m, theta_l, dtheta_l], input the motor torque."""
    Ac = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-kj / (N * N * Jm), -(dm + dj / (N * N)) / Jm, kj / (N * Jm), dj / (N * Jm)],
        [0.0, 0.0, 0.0, 1.0],
        [kj / (N * Jl), dj / (N * Jl), -kj / Jl, -(dj + dl) / Jl],
    ])
    return Ac, np.array([[0.0], [1.0 / Jm], [0.0], [0.0]])


def delta_poly(N, Jm, Jl, kj, dj, dm, dl) -> np.ndarray:
    """Common denominator Delta(s) of Eq. (2.8), highest power first."""
    Jd = Jm * (dj + dl) + Jl * (dj / N**2 + dm)                        # Eq. (2.9a)
    Jk = Jm * kj + Jl * kj / N**2 + (dj + dl) * dm + dj * dl / N**2      # Eq. (2.9b)
    return np.array([Jm * Jl, Jd, Jk, kj * (dm + dl / N**2), 0.0])


def delta(nom, i: int) -> np.ndarray:
    """Delta(s) of joint i (Eq. 2.8)."""
    return delta_poly(*params(nom, i))


def plant_tf(nom, i: int, model: str):
    """(num, den) of P_lu, P_mu (Eq. 2.8) or their acceleration / velocity versions (spec 06 §4)."""
    N, Jm, Jl, kj, dj, dm, dl = params(nom, i)
    d = delta(nom, i)
    if model == "Plu":
        return np.array([dj / N, kj / N]), d
    if model == "Pmu":
        return np.array([Jl, dj + dl, kj]), d
    if model == "Plu_s2":                       # s^2 P_lu, one s cancels the rigid-body pole
        return np.array([dj / N, kj / N, 0.0]), d[:-1]
    if model == "Pmu_s":                        # s P_mu = G_m, Eq. (2.10a)
        return np.array([Jl, dj + dl, kj]), d[:-1]
    raise ValueError(f"model must be one of {MODELS}")


def rigid_equivalent(nom) -> tuple[np.ndarray, np.ndarray]:
    """(J_n, D_n) of the rigid-transmission model, seed Eq. (7.9)-(7.10) / (7.13):
    J = M_m + M_n/N^2, D = D_m + D_l/N^2, every joint (motor side)."""
    N = np.asarray(nom.N, float)
    return np.asarray(nom.Jm, float) + np.asarray(nom.Jl, float) / N ** 2, \
        np.asarray(nom.dm, float) + np.asarray(nom.dl, float) / N ** 2


def state_space(nom, i: int):
    """(A_c, B_uc) of Eq. (2.12) for joint i, state [th_m, dth_m, th_l, dth_l]."""
    return two_mass_matrices(*params(nom, i))


FEEDFORWARD_MODES = ("ch6", "exact")


def feedforward_filters(nom, i: int, mode: str):
    """(num, den) of F1 and F2F1 for joint i, highest power first.

    ch6  : Eqs. (6.8), (6.7) with f_l = F = 0: q_md = N q_ld + N J_l/k_j q_ld'',
           tau_ln = J_m q_md'' + J_l/N q_ld''  (joint damping neglected, spec 05 A.4).
    exact: Eq. (8.3): F1 = P_mu P_lu^-1, F2 F1 = P_lu^-1 (spec 06 §1.4; improper by 3).
    """
    N, Jm, Jl, kj, dj, dm, dl = params(nom, i)
    if mode == "ch6":
        f1 = (np.array([N * Jl / kj, 0.0, N]), np.array([1.0]))
        # J_m s^2 F1 + J_l/N s^2
        f2f1 = (np.polyadd(Jm * np.polymul([1.0, 0.0, 0.0], f1[0]), [Jl / N, 0.0, 0.0]), np.array([1.0]))
        return f1, f2f1
    if mode == "exact":
        den = np.array([dj, kj]) / N                          # numerator of P_lu, Eq. (2.8b)
        f1 = (np.array([Jl, dj + dl, kj]), den)
        f2f1 = (delta(nom, i), den)
        return f1, f2f1
    raise ValueError(f"feedforward mode must be one of {FEEDFORWARD_MODES}, got {mode!r}")
