"""Filter health without ground truth (issue 22): innovation statistics and the theta_m/N test.

A Kalman filter whose model and covariances fit its data has innovations nu(k) = y(k) - C x^o(k)
that are zero-mean, white and of covariance S(k) = C M(k) C^T + R(k). Two statistics of the
normalised innovation e_i(k) = nu_i(k) / sqrt(S_ii(k)) per output channel i are reported:

* NIS_i = mean of e_i^2 (normalised innovation squared): 1 when S is right, >> 1 when the filter
  is over-confident, << 1 when it is too cautious;
* white_i = lag-1 autocorrelation of e_i: 0 for white innovations.

The KKF's pseudo-measurement theta_m/N carries the joint deflection, a coloured error, so its
channel is never white; that is expected and not a fault. The fault that matters is the one the
literal settings produce (spec 02 §8.8 lesson 2): R11 so far below the real error power of
theta_m/N that the estimate merely follows theta_m/N, i.e. the estimator gives nothing the motor
encoder does not. That is detected directly: ``r11_ratio`` = (the pseudo-measurement's error power
measured from the data, adaptation.DeflectionNoise) / (the R11 the filter uses). Above
``DEGENERATE_RATIO`` the estimator warns (``follows_motor``).

Shared by the node (diagnostics), the exact replay engine (per sample) and the fast engine (over
the arrays of a whole record), so every path reports the same numbers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["InnovationMonitor", "HealthReport", "DEGENERATE_RATIO", "health_from_arrays"]

# R11 this many times below the measured error power of theta_m/N: the filter follows theta_m/N.
# 100 is two decades: the default measured R11 sits at ratio ~1, the Table 3.1 / literal S3
# settings at 1e4 and above (docs/estimation.md, health table); the RMS is flat within a decade.
DEGENERATE_RATIO = 100.0


@dataclass
class HealthReport:
    samples: int
    nis: tuple                 # per channel, mean e_i^2
    white: tuple               # per channel, lag-1 autocorrelation of e_i
    r11: float                 # R11 in use at the end (nan: not a KKF)
    r11_measured: float        # the pseudo-measurement's measured error power (nan: not yet)
    channels: tuple = ()

    @property
    def r11_ratio(self) -> float:
        if not (self.r11 > 0 and self.r11_measured == self.r11_measured):
            return math.nan
        return self.r11_measured / self.r11

    @property
    def follows_motor(self) -> bool:
        return self.r11_ratio > DEGENERATE_RATIO

    def text(self) -> str:
        ch = self.channels or tuple(f"y{i + 1}" for i in range(len(self.nis)))
        parts = [f"NIS {' '.join(f'{c}={v:.3g}' for c, v in zip(ch, self.nis))}",
                 f"whiteness (lag-1 autocorr.) {' '.join(f'{c}={v:+.2f}' for c, v in zip(ch, self.white))}"]
        if self.r11 == self.r11:
            parts.append(f"R11 {self.r11:.3g} rad^2 vs measured theta_m/N error power "
                         f"{self.r11_measured:.3g} (ratio {self.r11_ratio:.3g})")
        s = f"health over {self.samples} samples: " + "; ".join(parts)
        return s + (". WARNING: " + self.warning() if self.follows_motor else "")

    def warning(self) -> str:
        return (f"the filter follows theta_m/N: its R11 is {self.r11_ratio:.3g}x below the measured "
                "error power of the motor-side pseudo-measurement, so it tells you nothing the motor "
                "encoder does not (use R11_mode:=deflection or a larger R11)")

    def as_dict(self) -> dict:
        return dict(samples=self.samples, nis=list(self.nis), white=list(self.white), r11=self.r11,
                    r11_measured=self.r11_measured, r11_ratio=self.r11_ratio,
                    follows_motor=self.follows_motor)


def _stats(s2, sc, n):
    nis = tuple(float(a / n) if n else math.nan for a in s2)
    white = tuple(float(c / a) if a > 0 else math.nan for c, a in zip(sc, s2))
    return nis, white


class InnovationMonitor:
    """Running sums of e_i, e_i^2 and e_i(k) e_i(k-1) since reset, and of the last block of
    ``block`` samples (what the node's diagnostics show)."""

    def __init__(self, m: int, block: int = 2000):
        self.m, self.block = int(m), int(block)
        self.reset()

    def reset(self) -> None:
        m = self.m
        self.n = 0
        self.s2, self.sc = [0.0] * m, [0.0] * m
        self.b_n, self.b2, self.bc = 0, [0.0] * m, [0.0] * m
        self.last_block = None
        self._prev = None

    def push(self, e) -> None:
        """One sample's normalised innovations (a sequence of m floats; None: a coasted sample,
        which breaks the lag-1 pair)."""
        if e is None:
            self._prev = None
            return
        p = self._prev
        s2, sc, b2, bc = self.s2, self.sc, self.b2, self.bc
        for i in range(self.m):
            v = e[i]
            s2[i] += v * v
            b2[i] += v * v
            if p is not None:
                sc[i] += v * p[i]
                bc[i] += v * p[i]
        self._prev = e
        self.n += 1
        self.b_n += 1
        if self.b_n >= self.block:
            self.last_block = _stats(b2, bc, self.b_n)
            self.b_n, self.b2, self.bc = 0, [0.0] * self.m, [0.0] * self.m

    def totals(self):
        return _stats(self.s2, self.sc, self.n)


def health_from_arrays(E: np.ndarray, r11: float, r11_measured: float, channels=()) -> HealthReport:
    """The same report from a whole record's normalised innovations E (T, m) (fast engine).
    Rows with NaN (coasted samples) are dropped from the sums and break the lag-1 pairs."""
    E = np.asarray(E, float)
    ok = np.isfinite(E).all(axis=1)
    n = int(ok.sum())
    Eo = np.where(ok[:, None], E, 0.0)
    s2 = (Eo * Eo).sum(axis=0)
    pair = ok[1:] & ok[:-1]
    sc = (Eo[1:] * Eo[:-1] * pair[:, None]).sum(axis=0)
    nis, white = _stats(s2, sc, n)
    return HealthReport(n, nis, white, r11, r11_measured, tuple(channels))
