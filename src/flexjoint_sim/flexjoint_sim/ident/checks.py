"""Data the identification refuses, with the reason named (never a fit from data it cannot use).

Three refusals of the issue-20 acceptance: no excitation, clipped torques, coherence below 0.5
over the band; plus the record-shape problems a bag from elsewhere can have.
"""
from __future__ import annotations

import numpy as np

__all__ = ["IdentRefused", "require_excitation", "require_unclipped", "require_coherence", "require_finite",
           "require_length", "require_two_mass", "welch_length", "MIN_COHERENCE", "MIN_AVERAGES", "MAX_PICK_MISMATCH"]

MIN_COHERENCE = 0.5
MIN_AVERAGES = 4          # Welch segments (50 % overlap): fewer and the coherence estimate is meaningless
MAX_NPERSEG = 8192
MAX_PICK_MISMATCH = 0.10  # fitted (2.11) frequencies against the notch / peak read off the FRF


def welch_length(L: int) -> int:
    """The largest power-of-two segment giving MIN_AVERAGES half-overlapping segments in L samples."""
    cap = 2 * L // (MIN_AVERAGES + 1)
    return int(min(MAX_NPERSEG, 2 ** np.floor(np.log2(max(cap, 16)))))


class IdentRefused(ValueError):
    """A record the identification will not fit; the message says why."""


def require_finite(name: str, x, j0: int, j1: int) -> None:
    seg = np.asarray(x, float)[j0:j1]
    bad = np.flatnonzero(~np.isfinite(seg))
    if bad.size:
        raise IdentRefused(f"{name}: {bad.size} non-finite samples in the analysis window (first at j={j0 + bad[0]})")


def require_length(L: int, nperseg: int, Ts: float, band_hz, joint: str) -> None:
    """Refuse a window too short for the band: its Welch bins must resolve the band's lower edge
    (1 / (nperseg Ts) <= f0) with MIN_AVERAGES segments averaged."""
    f0 = float(band_hz[0])
    need = int(2 ** np.ceil(np.log2(1.0 / (f0 * Ts)))) * (MIN_AVERAGES + 1) // 2
    if L < need:
        raise IdentRefused(f"run too short: {joint}'s longest analysis window is {L * Ts:.2f} s; resolving "
                           f"{f0:g} Hz with {MIN_AVERAGES} Welch averages needs {need * Ts:.2f} s "
                           f"(record a longer chirp or start the band higher)")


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


def require_unclipped(u, j0: int, j1: int, joint: str, limit: float | None = None, plateau: bool = True) -> None:
    """Refuse torque commands that hit the actuator limit (the plant saw less than the record says).
    ``plateau``: also refuse a run of samples at exactly the extreme value (>= 0.5 % of the window),
    a saturation whose limit we do not know; off for a plan whose command is a constant on purpose
    (the open-loop step of spec 01 §8.5)."""
    seg = np.asarray(u, float)[j0:j1]
    if not seg.size:
        return
    if limit is not None and np.isfinite(limit):
        n = int(np.count_nonzero(np.abs(seg) >= limit * (1 - 1e-9)))
        if n:
            raise IdentRefused(f"clipped torques: {n} of {seg.size} commands of {joint} at the +-{limit:g} N m limit "
                               f"in the analysis window; lower the excitation amplitude")
    if not plateau:
        return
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


def require_two_mass(f_ar_fit: float, f_r_fit: float, f_ar_pick: float, f_r_pick: float, band_hz, joint: str,
                     tolerance: float = MAX_PICK_MISMATCH) -> None:
    """Refuse a fit that the two-mass model (2.13) does not explain: its anti-resonance or resonance
    outside the band, or more than ``tolerance`` from the notch / peak the FRF shows (a joint whose
    response has several comparable modes, e.g. strong coupling to other links at that posture)."""
    lo, hi = float(band_hz[0]), float(band_hz[1])
    for name, fit, pick in (("anti-resonance", f_ar_fit, f_ar_pick), ("resonance", f_r_fit, f_r_pick)):
        if not lo <= fit <= hi:
            raise IdentRefused(f"two-mass model does not fit {joint}: its fitted {name} {fit:.2f} Hz lies outside the "
                               f"band {lo:g}-{hi:g} Hz (the FRF shows it at {pick:.2f} Hz); more than one mode? "
                               f"try another posture (spec 01 §8.1)")
        if abs(fit / pick - 1) > tolerance:
            raise IdentRefused(f"two-mass model does not fit {joint}: fitted {name} {fit:.2f} Hz vs {pick:.2f} Hz read "
                               f"off the FRF ({100 * (fit / pick - 1):+.1f} %, more than {100 * tolerance:g} %); "
                               f"more than one mode? try another posture (spec 01 §8.1)")
