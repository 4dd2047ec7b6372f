"""The model formulas identification fits against, imported from the model layer (never copied).

This is the one module of ``flexjoint_sim.ident`` that imports model code, so a move of the model
layer touches only these imports. Spec 01 §2.6-§2.7 (Eqs. 2.8-2.11) and §3.3 (Eq. 2.19 / B.5).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..linear_model import characteristic_frequencies, freq_response, transfer_functions
from ..lugre import static_friction as _lugre_static
from ..params import LuGreParams

__all__ = ["TwoMass", "gm_response", "two_mass_roots", "static_friction", "TWO_MASS_FIELDS"]

TWO_MASS_FIELDS = ("Jm", "Jl", "dm", "dl", "dj", "kj")      # p of Eq. (B.2), N known


@dataclass(frozen=True)
class TwoMass:
    """Linear two-mass joint (2.13), motor-side units; duck-types SingleJointParams for linear_model."""

    N: float
    Jm: float
    Jl: float
    kj: float
    dj: float
    dm: float
    dl: float = 0.0

    @classmethod
    def from_vector(cls, N: float, p) -> "TwoMass":
        return cls(N=float(N), **{k: float(v) for k, v in zip(TWO_MASS_FIELDS, p)})

    def vector(self) -> np.ndarray:
        return np.array([getattr(self, k) for k in TWO_MASS_FIELDS])

    def frequencies_undamped(self) -> tuple[float, float]:
        """(w_ar, w_r) rad/s, Eq. (2.11)."""
        return characteristic_frequencies(self)


def gm_response(m: TwoMass, f_hz) -> np.ndarray:
    """G_m(j 2 pi f) = torque -> motor velocity, Eq. (2.10a)."""
    return freq_response(transfer_functions(m)["Gm"], f_hz)


def two_mass_roots(m: TwoMass) -> dict:
    """Exact anti-resonance (zeros of P_mu) and resonance (flexible poles): rad/s and damping ratio."""
    num, den = transfer_functions(m)["Gm"]
    z = [r for r in np.roots(num) if r.imag > 0]
    p = [r for r in np.roots(den) if r.imag > 0]
    out = {}
    for key, roots in (("ar", z), ("r", p)):
        if roots:
            out[f"w_{key}"] = float(abs(roots[0]))
            out[f"zeta_{key}"] = float(-roots[0].real / abs(roots[0]))
        else:                                          # over-damped: no complex pair
            out[f"w_{key}"] = out[f"zeta_{key}"] = float("nan")
    return out


def static_friction(v, Fc: float, Fs: float, vs: float, sigma2: float):
    """Static LuGre map F(v) = [Fc + (Fs - Fc) exp(-v^2/vs^2)] sgn(v) + sigma2 v, Eq. (2.19)/(B.5)."""
    return _lugre_static(np.asarray(v, float), LuGreParams(Fc, Fs, vs, 1.0, 0.0, sigma2))
