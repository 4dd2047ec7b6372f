"""ILC update laws (seed ch. 8, spec 06 §2-§3).

Zero-phase Q filter Q(z) = Q1(z^-1) Q1(z) applied offline with filtfilt (spec 06 §2.3), and the
reference-update law (8.11) r_{q,k+1} = Q (r_{q,k} + L_r e_k).

Plan coordinates. The controller applies F1 to the load-side plan q_ld + rho, so a motor-side
reference update r_q = F1 rho. With the seed's learning filter L_r* = P_lu^-1 P_mu = F1 (Eq. 8.12,
RefILC(L)) and Q, F1 commuting (LTI), (8.11) becomes rho_{k+1} = Q (rho_k + gamma e_k): the
trainer learns a load-side plan offset and never needs F1 itself. With the controller's exact
feedforward this is the seed's law exactly; with the ch6 feedforward it is RefILC(L) with
L_r = F1_ch6 (damping-free inverse, |L_r/L_r*| within 10 % below the anti-resonance).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal


@dataclass(frozen=True)
class QFilterConfig:
    """Q1: Butterworth low-pass (spec 06 §2.3 assumed default: 2nd order, 30 Hz for the single joint)."""
    cutoff_hz: float = 30.0
    order: int = 2
    method: str = "gust"      # Gustafsson edge handling (seed §8.3.1 footnote)

    def coeffs(self, Ts: float):
        if not 0.0 < self.cutoff_hz < 0.5 / Ts:
            raise ValueError(f"Q cut-off {self.cutoff_hz} Hz must lie in (0, {0.5 / Ts:g}) Hz")
        return signal.butter(self.order, self.cutoff_hz, fs=1.0 / Ts)

    def magnitude(self, w_rad_s: np.ndarray, Ts: float) -> np.ndarray:
        """|Q(e^{jωTs})| = |Q1|^2 of the zero-phase filter."""
        b, a = self.coeffs(Ts)
        _, h = signal.freqz(b, a, worN=np.asarray(w_rad_s) * Ts)
        return np.abs(h) ** 2


def q_filter(x: np.ndarray, q: QFilterConfig, Ts: float) -> np.ndarray:
    """Zero-phase Q x along axis 0."""
    b, a = q.coeffs(Ts)
    return signal.filtfilt(b, a, np.asarray(x, dtype=float), axis=0, method=q.method)


def reference_update(rho: np.ndarray, e: np.ndarray, q: QFilterConfig, Ts: float, gamma: float = 1.0) -> np.ndarray:
    """Eq. (8.11) in plan coordinates: rho_{k+1} = Q(rho_k + gamma e_k), e_k = q_ld - q_l."""
    return q_filter(np.asarray(rho) + gamma * np.asarray(e), q, Ts)
