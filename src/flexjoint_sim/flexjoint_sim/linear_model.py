"""Linear two-mass model of the single flexible joint.

Seed Section 2.2.2, Eqs. (2.8)-(2.14); spec ``../shared/spec/01-plant-models.md`` §2.5
(state space), §2.6 (transfer functions), §2.7 (characteristic frequencies), §2.11 (reference
numbers).  State x = [th_m, dth_m, th_l, dth_l], inputs u and d = [dbar_m, dbar_l].
All functions are pure functions of :class:`~flexjoint_sim.params.SingleJointParams`;
the viscous coefficients d_m, d_l are used as such (d_m = sigma2, spec01 §2.9 note 2).
"""
from __future__ import annotations

import math

import numpy as np

from .model.twomass import delta_poly, two_mass_matrices
from .params import SingleJointParams

__all__ = [
    "state_space",
    "transfer_functions",
    "characteristic_frequencies",
    "delta_coeffs",
    "freq_response",
    "ss_freq_response",
    "discretize",
]


def state_space(p: SingleJointParams):
    """(Ac, Buc, Bdc, Cm, Cl) of Eq. (2.12); Cm, Cl are 1x4 rows (spec01 §2.5)."""
    Ac, Buc = two_mass_matrices(p.N, p.Jm, p.Jl, p.kj, p.dj, p.dm, p.dl)
    Bdc = np.array([[0.0, 0.0], [1.0 / p.Jm, 0.0], [0.0, 0.0], [0.0, 1.0 / p.Jl]])
    Cm = np.array([[1.0, 0.0, 0.0, 0.0]])
    Cl = np.array([[0.0, 0.0, 1.0, 0.0]])
    return Ac, Buc, Bdc, Cm, Cl


def delta_coeffs(p: SingleJointParams) -> np.ndarray:
    """Coefficients of Delta(s) = JmJl s^4 + Jd s^3 + Jk s^2 + kj(dm + dl/N^2) s, Eq. (2.9)."""
    return delta_poly(p.N, p.Jm, p.Jl, p.kj, p.dj, p.dm, p.dl)


def transfer_functions(p: SingleJointParams) -> dict:
    """Position transfer functions of Eq. (2.8) as (num, den), highest power first.

    Keys: 'Pmu' (u -> th_m), 'Plu' (u -> th_l), 'Pmdl' (dbar_l -> th_m), 'Pldl' (dbar_l -> th_l).
    Also 'Gm' = s Pmu (2.10a) and 'Gl' = s^2 Plu (2.10b), with the common s cancelled.
    dbar_m acts exactly like u (spec01 §2.6).
    """
    N, Jm, Jl, kj, dj, dm, dl = p.N, p.Jm, p.Jl, p.kj, p.dj, p.dm, p.dl
    den = delta_coeffs(p)
    den3 = den[:-1].copy()  # Delta(s)/s
    tf = {
        "Pmu": (np.array([Jl, dj + dl, kj]), den.copy()),  # Eq. (2.8a)
        "Plu": (np.array([dj / N, kj / N]), den.copy()),  # Eq. (2.8b)
        "Pmdl": (np.array([dj / N, kj / N]), den.copy()),  # Eq. (2.8c)
        "Pldl": (np.array([Jm, dj / N**2 + dm, kj / N**2]), den.copy()),  # Eq. (2.8d)
        "Gm": (np.array([Jl, dj + dl, kj]), den3.copy()),  # Eq. (2.10a)
        "Gl": (np.array([dj / N, kj / N, 0.0]), den3.copy()),  # Eq. (2.10b)
    }
    return tf


def characteristic_frequencies(p: SingleJointParams) -> tuple[float, float]:
    """(w_ar, w_r) in rad/s from the undamped approximation, Eq. (2.11)."""
    w_ar = math.sqrt(p.kj / p.Jl)
    w_r = math.sqrt(p.kj / p.Jl + p.kj / (p.Jm * p.N**2))
    return w_ar, w_r


def freq_response(numden, f_hz) -> np.ndarray:
    """Complex value of a (num, den) transfer function at frequencies f_hz (Hz)."""
    num, den = numden
    s = 2j * np.pi * np.asarray(f_hz, dtype=float)
    return np.polyval(num, s) / np.polyval(den, s)


def ss_freq_response(p: SingleJointParams, f_hz) -> dict:
    """C (sI - Ac)^-1 B at f_hz from the state space (2.12), same keys as :func:`transfer_functions`."""
    Ac, Buc, Bdc, Cm, Cl = state_space(p)
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    out = {k: np.empty(f.shape, dtype=complex) for k in ("Pmu", "Plu", "Pmdl", "Pldl")}
    I4 = np.eye(4)
    B = np.hstack([Buc, Bdc[:, 1:2]])
    for i, fi in enumerate(f):
        X = np.linalg.solve(2j * np.pi * fi * I4 - Ac, B)
        out["Pmu"][i] = (Cm @ X[:, 0])[0]
        out["Plu"][i] = (Cl @ X[:, 0])[0]
        out["Pmdl"][i] = (Cm @ X[:, 1])[0]
        out["Pldl"][i] = (Cl @ X[:, 1])[0]
    return out


def discretize(p: SingleJointParams, Ts: float, method: str = "zoh"):
    """Discrete (Ad, Bd) for input [u, dbar_m, dbar_l] via scipy.signal.cont2discrete."""
    Ac, Buc, Bdc, Cm, Cl = state_space(p)
    B = np.hstack([Buc, Bdc])
    C = np.vstack([Cm, Cl])
    from scipy import signal          # lazy: scipy.signal costs ~0.5 s to import, most users never need it
    Ad, Bd, *_ = signal.cont2discrete((Ac, B, C, np.zeros((2, 3))), Ts, method=method)
    return Ad, Bd
