"""Frequency response torque -> motor velocity from one excitation run (spec 01 §8.2(b), §8.3).

Closed-loop form of §8.3: the excitation r is injected at the plant input (u = u_c + r), and
G = S_ry / S_ur (cross-spectra with the excitation) is the open-loop plant whatever the holding
controller; in open loop u = r and this is the usual H1 = S_uy / S_uu. Spectra are Welch averages
(scipy.signal.csd / welch, Hann window, linear detrend per segment) accumulated over the windows of
constant bias motion, so a drifting motor position is only a trend. The motor position is used
rather than a differenced velocity; G = j w S_rq / S_ru. The half-sample delay of the sampled
zero-order-hold loop (the command of sample j acts over [t_j, t_j+1)) is removed, so G compares
with the continuous G_m(j w) of Eq. (2.10a).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FRF", "estimate_frf"]


@dataclass
class FRF:
    f: np.ndarray               # Hz, bins inside the band
    G: np.ndarray               # complex torque -> motor velocity (rad/s per N m)
    coh_ry: np.ndarray          # magnitude-squared coherence r -> motor position
    coh_ru: np.ndarray          # r -> torque command
    n_averages: int             # Welch segments averaged
    nperseg: int
    band_hz: tuple

    @property
    def coherence(self) -> np.ndarray:
        """Per-bin coherence of the estimate: the weaker of its two cross-spectra."""
        return np.minimum(self.coh_ry, self.coh_ru)

    def to_dict(self) -> dict:
        return {"f_hz": self.f.tolist(), "mag": np.abs(self.G).tolist(),
                "phase_deg": np.degrees(np.angle(self.G)).tolist(),
                "coherence": self.coherence.tolist(), "n_averages": self.n_averages, "nperseg": self.nperseg,
                "band_hz": list(self.band_hz)}


def estimate_frf(r, u, q_m, Ts: float, segments, band_hz, nperseg: int = 4096) -> FRF:
    """Welch estimate of G = j w S_rq / S_ru over the sample windows ``segments`` ([j0, j1) each).

    r: excitation torque (N m), u: torque command (N m), q_m: motor position (motor side, rad),
    all 1-D over the record. Windows shorter than ``nperseg`` are skipped; ValueError if none is
    long enough.
    """
    from scipy import signal
    r, u, q = (np.asarray(a, float) for a in (r, u, q_m))
    fs = 1.0 / Ts
    acc = {k: 0.0 for k in ("rq", "ru", "rr", "qq", "uu")}
    n_avg = 0
    f = None
    kw = dict(fs=fs, window="hann", nperseg=nperseg, noverlap=nperseg // 2, detrend="linear")
    for j0, j1 in segments:
        L = int(j1) - int(j0)
        if L < nperseg:
            continue
        k = 1 + (L - nperseg) // (nperseg - nperseg // 2)          # segments scipy averages
        sl = slice(int(j0), int(j1))
        f, S_rq = signal.csd(r[sl], q[sl], **kw)
        _, S_ru = signal.csd(r[sl], u[sl], **kw)
        _, S_rr = signal.welch(r[sl], **kw)
        _, S_qq = signal.welch(q[sl], **kw)
        _, S_uu = signal.welch(u[sl], **kw)
        for key, S in (("rq", S_rq), ("ru", S_ru), ("rr", S_rr), ("qq", S_qq), ("uu", S_uu)):
            acc[key] = acc[key] + k * S
        n_avg += k
    if f is None:
        raise ValueError(f"no analysis window holds {nperseg} samples ({nperseg * Ts:.1f} s): "
                         f"windows {[int(b) - int(a) for a, b in segments]} samples")
    sel = (f >= band_hz[0]) & (f <= band_hz[1]) & (f > 0)
    f = f[sel]
    S = {k: np.asarray(v)[sel] for k, v in acc.items()}
    w = 2 * np.pi * f
    with np.errstate(divide="ignore", invalid="ignore"):
        G = 1j * w * S["rq"] / S["ru"] * np.exp(0.5j * w * Ts)
        coh_ry = np.abs(S["rq"]) ** 2 / (S["rr"] * S["qq"])
        coh_ru = np.abs(S["ru"]) ** 2 / (S["rr"] * S["uu"])
    band = (float(band_hz[0]), float(band_hz[1]))
    return FRF(f, G, np.nan_to_num(coh_ry), np.nan_to_num(coh_ru), n_avg, nperseg, band)
