"""LuGre friction model (motor side) and its exact discrete bristle update.

Seed Section 2.2.2 "Friction Modeling", Eqs. (2.17)-(2.20), Appendix B.2 (Eq. B.3, Table B.2);
spec ``../shared/spec/01-plant-models.md`` §3.1-§3.3 and §3.6 (numerical notes).

All functions accept floats or numpy arrays (broadcasting) and return the same kind.
"""
from __future__ import annotations

import numpy as np

from .params import LuGreParams

__all__ = [
    "g",
    "static_friction",
    "z_ss",
    "z_dot",
    "z_exact_step",
    "friction_force",
    "force_continuous",
    "regressor",
    "K_vector",
]


def _out(x, *inputs):
    """Return a Python float when every input was a scalar."""
    if all(np.ndim(i) == 0 for i in inputs):
        return float(x)
    return x


def g(v, fp: LuGreParams):
    """Stribeck curve g(v) = Fc + (Fs - Fc) exp(-v^2/vs^2), Eq. (2.17b)."""
    va = np.asarray(v, dtype=float)
    r = fp.Fc + (fp.Fs - fp.Fc) * np.exp(-(va / fp.vs) ** 2)
    return _out(r, v)


def static_friction(v, fp: LuGreParams):
    """Steady-state friction F(v) = g(v) sgn(v) + sigma2 v, Eq. (2.19) (F(0) = 0)."""
    va = np.asarray(v, dtype=float)
    r = np.asarray(g(va, fp)) * np.sign(va) + fp.sigma2 * va
    return _out(r, v)


def z_ss(v, fp: LuGreParams, sigma0: float | None = None):
    """Steady bristle deflection z_ss = g(v) sgn(v) / sigma0 (spec01 §3.1)."""
    s0 = fp.sigma0 if sigma0 is None else sigma0
    va = np.asarray(v, dtype=float)
    r = np.asarray(g(va, fp)) * np.sign(va) / s0
    return _out(r, v)


def z_dot(z, v, fp: LuGreParams):
    """dz/dt = v - sigma0 |v| z / g(v), Eq. (2.17a)."""
    za = np.asarray(z, dtype=float)
    va = np.asarray(v, dtype=float)
    r = va - fp.sigma0 * np.abs(va) * za / np.asarray(g(va, fp))
    return _out(r, z, v)


def z_exact_step(z, v, h: float, fp: LuGreParams, sigma0: float | None = None):
    """Exact solution of (2.17a) over h with v held: z+ = z_ss + (z - z_ss) exp(-a h) (spec01 §3.6).

    a = sigma0 |v| / g(v); for v = 0 the state is unchanged.  ``sigma0`` overrides fp.sigma0.
    """
    s0 = fp.sigma0 if sigma0 is None else sigma0
    za = np.asarray(z, dtype=float)
    va = np.asarray(v, dtype=float)
    gv = np.asarray(g(va, fp))
    a = s0 * np.abs(va) / gv
    zs = gv * np.sign(va) / s0
    r = zs + (za - zs) * np.exp(-a * h)  # v = 0: a = 0, exp = 1, zs = 0 -> r = z
    return _out(r, z, v)


def friction_force(z, z_next, v, h: float, fp: LuGreParams):
    """Discrete LuGre force over a step, Eq. (2.17c) with dz/dt = (z+ - z)/h (spec01 §3.6).

    F = sigma0 z+ + sigma1 (z+ - z)/h + sigma2 v.  The bristle spring uses the end-of-step
    deflection z+ (semi-implicit): with z at the step start the stick-phase bristle oscillation
    (about 46 Hz on the testbed) is integrated by explicit Euler and grows.
    """
    za = np.asarray(z, dtype=float)
    zn = np.asarray(z_next, dtype=float)
    va = np.asarray(v, dtype=float)
    r = fp.sigma0 * zn + fp.sigma1 * (zn - za) / h + fp.sigma2 * va
    return _out(r, z, z_next, v)


def force_continuous(z, v, fp: LuGreParams):
    """F = sigma0 z + sigma1 dz/dt + sigma2 v with dz/dt from (2.17a), Eq. (2.17c)."""
    za = np.asarray(z, dtype=float)
    va = np.asarray(v, dtype=float)
    r = fp.sigma0 * za + fp.sigma1 * np.asarray(z_dot(za, va, fp)) + fp.sigma2 * va
    return _out(r, z, v)


def regressor(z, v, fp: LuGreParams) -> np.ndarray:
    """Phi = [v, z, -|v| z / g(v)], Eq. (2.18); last axis indexes the three regressors."""
    za = np.asarray(z, dtype=float)
    va = np.asarray(v, dtype=float)
    za, va = np.broadcast_arrays(za, va)
    return np.stack([va, za, -np.abs(va) * za / np.asarray(g(va, fp))], axis=-1)


def K_vector(fp: LuGreParams) -> np.ndarray:
    """K = [sigma1 + sigma2, sigma0, sigma0 sigma1], Eq. (2.18)."""
    return np.array([fp.sigma1 + fp.sigma2, fp.sigma0, fp.sigma0 * fp.sigma1])
