"""Data the identification refuses, with the reason named (never a fit from data it cannot use).

Three refusals of the issue-20 acceptance: no excitation, clipped torques, coherence below 0.5
over the band; plus the record-shape problems a bag from elsewhere can have.
"""
from __future__ import annotations

import numpy as np

__all__ = ["IdentRefused", "require_excitation", "require_unclipped", "require_coherence", "require_finite",
           "MIN_COHERENCE"]

MIN_COHERENCE = 0.5


class IdentRefused(ValueError):
    """A record the identification will not fit; the message says why."""


def require_finite(name: str, x, j0: int, j1: int) -> None:
    seg = np.asarray(x, float)[j0:j1]
    bad = np.flatnonzero(~np.isfinite(seg))
    if bad.size:
        raise IdentRefused(f"{name}: {bad.size} non-finite samples in the analysis window (first at j={j0 + bad[0]})")


def require_excitation(r, j0: int, j1: int, joint: str, response=None, resolution: float = 0.0) -> None:
    """Refuse a window whose excitation torque is (numerically) zero, or whose motor response stays
    within two encoder counts (nothing to fit)."""
    seg = np.asarray(r, float)[j0:j1]
    rms = float(np.sqrt(np.mean((seg - seg.mean()) ** 2))) if seg.size else 0.0
    if not rms > 1e-9:
        raise IdentRefused(f"no excitation: the plan's torque on {joint} varies by {rms:.2e} N m RMS over the "
                           f"analysis window [{j0}, {j1}) (an excitation bag from `identify excite` is needed)")
    if response is not None:
        q = np.asarray(response, float)[j0:j1]
        t = np.arange(q.size)
        span = np.ptp(q - np.polyval(np.polyfit(t, q, 1), t)) if q.size > 2 else 0.0
        if not span > 2 * resolution:
            raise IdentRefused(f"no excitation: the motor of {joint} moved {span:.2e} rad about its trend, "
                               f"within two encoder counts ({resolution:.2e} rad each)")


def require_unclipped(u, j0: int, j1: int, joint: str, limit: float | None = None) -> None:
    """Refuse torque commands that hit the actuator limit (the plant saw less than the record says).
    Without a known limit, a plateau (>= 0.5 % of the window at exactly the extreme value) counts."""
    seg = np.asarray(u, float)[j0:j1]
    if not seg.size:
        return
    if limit is not None and np.isfinite(limit):
        n = int(np.count_nonzero(np.abs(seg) >= limit * (1 - 1e-9)))
        if n:
            raise IdentRefused(f"clipped torques: {n} of {seg.size} commands of {joint} at the +-{limit:g} N m limit "
                               f"in the analysis window; lower the excitation amplitude")
    peak = float(np.max(np.abs(seg)))
    n_at = int(np.count_nonzero(np.abs(np.abs(seg) - peak) <= 1e-12 * max(peak, 1.0)))
    if peak > 0 and n_at >= max(5, 0.005 * seg.size):
        raise IdentRefused(f"clipped torques: {n_at} of {seg.size} commands of {joint} sit exactly at "
                           f"+-{peak:.6g} N m (a saturation plateau)")


def require_coherence(f, coherence, band_hz, joint: str, minimum: float = MIN_COHERENCE) -> None:
    """Refuse an FRF whose median coherence over the band is below ``minimum``."""
    c = np.asarray(coherence, float)
    if not c.size:
        raise IdentRefused(f"{joint}: no frequency bins in the band {band_hz[0]:g}-{band_hz[1]:g} Hz")
    med = float(np.median(c))
    if med < minimum:
        frac = float(np.mean(c >= minimum))
        raise IdentRefused(f"coherence {med:.2f} < {minimum} over the band {band_hz[0]:g}-{band_hz[1]:g} Hz "
                           f"({joint}; median over {c.size} bins, {100 * frac:.0f} % of bins >= {minimum}): "
                           f"the torque does not explain the motor motion (too little excitation or too much noise)")
