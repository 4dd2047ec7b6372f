"""Offline application of (possibly improper) continuous-time LTI filters to recorded sequences.

Spec 06 §2.4 (not in the seed; the seed's ch. 8 states only that feedforward and learning filters
are evaluated offline). A filter L(s) = B(s)/A(s) with deg B > deg A is split into a polynomial
part, evaluated with centred (zero-delay) differences, and a strictly proper part, discretised
with Tustin and run causally. Used by the controller's feedforward tables (F1, F2 of Eqs. (6.7),
(6.8), (8.3)) and by the ILC learning filters.
"""
from __future__ import annotations

import numpy as np


# centred difference stencils of spec 06 §2.4 step 3, offsets -2..+2, scaled by Ts^-i
_STENCILS = {
    0: np.array([0.0, 0.0, 1.0, 0.0, 0.0]),
    1: np.array([0.0, -0.5, 0.0, 0.5, 0.0]),
    2: np.array([0.0, 1.0, -2.0, 1.0, 0.0]),
    3: np.array([-0.5, 1.0, 0.0, -1.0, 0.5]),
    4: np.array([1.0, -4.0, 6.0, -4.0, 1.0]),
}
_EDGE = 3  # samples replicated at each end (records start and end at rest)


def centred_derivative(x: np.ndarray, order: int, Ts: float) -> np.ndarray:
    """D^order x along axis 0 with the zero-delay stencils of spec 06 §2.4 (order 0..4)."""
    if order not in _STENCILS:
        raise ValueError(f"centred derivative of order {order} not supported (0..4)")
    x = np.asarray(x, dtype=float)
    pad = [(_EDGE, _EDGE)] + [(0, 0)] * (x.ndim - 1)
    xp = np.pad(x, pad, mode="edge")
    n = x.shape[0]
    out = np.zeros_like(x)
    for k, c in enumerate(_STENCILS[order]):
        if c != 0.0:
            off = k - 2
            out += c * xp[_EDGE + off:_EDGE + off + n]
    return out / Ts ** order


def _trim(p: np.ndarray) -> np.ndarray:
    p = np.atleast_1d(np.asarray(p, dtype=float))
    nz = np.flatnonzero(np.abs(p) > 0.0)
    return p[nz[0]:] if nz.size else np.zeros(1)


def _causal(b, a, x: np.ndarray, Ts: float) -> np.ndarray:
    """Proper b(s)/a(s) by Tustin, started in the steady state of x[0] held (zero state when a has
    a root at s = 0: an integrator starts from rest)."""
    from scipy import signal          # here, not at import: ~1 s of every CLI's start
    bz, az = signal.bilinear(b, a, fs=1.0 / Ts)
    if abs(a[-1]) < 1e-300:
        return signal.lfilter(bz, az, x, axis=0)
    zi = signal.lfilter_zi(bz, az).reshape((-1,) + (1,) * (x.ndim - 1)) * x[0:1]
    return signal.lfilter(bz, az, x, axis=0, zi=zi)[0]


def apply_rational(num, den, x: np.ndarray, Ts: float) -> np.ndarray:
    """w = (num/den)(s) x for a sampled record x (axis 0 = time, any trailing shape).

    Proper filters run causally (Tustin). An improper one is applied as num(D) [x / den(s)]: the
    record is first passed through the causal, stable 1/den(s), then the polynomial num is applied
    with centred differences. This is spec 06 §2.4 with the order of the two LTI parts swapped:
    dividing num by den first (the spec's step 1) produces huge opposing quotient and remainder
    terms for the seed's filters (e.g. ±1.8e6 for P_lu^-1, whose zero sits at -k_j/d_j), and their
    discretisation errors no longer cancel.
    """
    num, den = _trim(num), _trim(den)
    x = np.asarray(x, dtype=float)
    if num.size <= den.size:
        if den.size == 1:
            return (num[0] / den[0]) * x
        return _causal(num, den, x, Ts)
    if num.size - 1 > 4:
        raise ValueError(f"filter numerator of degree {num.size - 1} exceeds the supported 4")
    z = x / den[0] if den.size == 1 else _causal(np.array([1.0]), den, x, Ts)
    w = np.zeros_like(x)
    deg = num.size - 1
    for i, c in enumerate(num):
        if c != 0.0:
            w += c * centred_derivative(z, deg - i, Ts)
    return w
