"""Two-mass parameters from a measured frequency response (spec 01 §8.2 steps (c)-(e), Fig. B.2).

(c) anti-resonance (notch) and resonance (peak) read off |G|, then Eq. (B.1) with N known;
(d) damping initial values (d_m from the friction map when given, d_j from zeta = 0.05 at w_ar,
d_l = 0); (e) bounded nonlinear least squares (B.2) on the magnitude, each parameter within
[0.2, 5] x its initial value (scipy.optimize.least_squares, trust-region reflective).
J_m is taken as known when given (the seed's "technical documentation"); otherwise it comes from
the rigid-body asymptote: J_m = J_tot w_ar^2 / w_r^2 with J_tot = J_m + J_l / N^2 from the low band.
Uncertainty: 95 % intervals from the Jacobian at the solution (parameters fitted as logarithms).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .checks import MIN_COHERENCE, IdentRefused
from .frf import FRF
from .models import TWO_MASS_FIELDS, TwoMass, gm_response, two_mass_roots

__all__ = ["TwoMassFit", "initial_guess", "fit_two_mass", "pick_notch_peak", "RESIDUALS"]

RESIDUALS = ("linear", "dB")
Z95 = 1.959963984540054


@dataclass
class TwoMassFit:
    model: TwoMass
    initial: TwoMass
    ci95: dict                       # field -> (low, high)
    fixed: tuple
    residual: str
    rms_residual: float
    n_bins: int
    picks: dict                      # notch / peak read off |G| (Hz) and J_tot
    roots: dict = field(default_factory=dict)

    def rel_halfwidth(self, name: str) -> float:
        lo, hi = self.ci95[name]
        return 0.5 * (hi - lo) / getattr(self.model, name) if getattr(self.model, name) else float("nan")

    def to_dict(self) -> dict:
        m = self.model
        w_ar, w_r = m.frequencies_undamped()
        return {"params": {k: getattr(m, k) for k in ("N",) + TWO_MASS_FIELDS},
                "initial": {k: getattr(self.initial, k) for k in TWO_MASS_FIELDS},
                "ci95": {k: list(v) for k, v in self.ci95.items()}, "fixed": list(self.fixed),
                "residual": self.residual, "rms_residual": self.rms_residual, "n_bins": self.n_bins,
                "picks": self.picks, "w_ar_211": w_ar, "w_r_211": w_r, "roots": self.roots}


def _pick(frf: FRF, use, min_coherence: float = MIN_COHERENCE):
    """Notch and peak of w |G| (flat 1/J asymptotes on both sides) over the usable bins."""
    f, mag = frf.f[use], np.abs(frf.G[use]) * 2 * np.pi * frf.f[use]
    if mag.size < 8:
        raise IdentRefused(f"only {mag.size} bins with coherence >= {min_coherence} in the band")
    # the resonance is the global peak of w|G|; the notch is the minimum below it, within a factor
    # 5 in frequency (w_ar / w_r = (1 + J_l / (N^2 J_m))^-1/2: inertia ratios up to 24); the
    # low band, where a position hold leaves little of r in u, is not searched for the notch
    ip = int(np.argmax(mag))
    if ip >= mag.size - 1:
        raise IdentRefused(f"no resonance inside the band {frf.band_hz[0]:g}-{frf.band_hz[1]:g} Hz "
                           f"(w|G| peaks at the upper band edge): widen the band")
    cand = np.flatnonzero((f >= f[ip] / 5) & (f < f[ip]))
    if cand.size < 2 or cand[0] == 0 and f[0] > f[ip] / 5:
        raise IdentRefused(f"no anti-resonance below the resonance ({f[ip]:.2f} Hz) inside the band: start it lower")
    ia = int(cand[np.argmin(mag[cand])])

    def refine(i):               # parabola through log-magnitudes of the neighbours
        if 0 < i < mag.size - 1:
            y0, y1, y2 = np.log(mag[i - 1:i + 2])
            den = y0 - 2 * y1 + y2
            if den != 0:
                d = float(np.clip(0.5 * (y0 - y2) / den, -1, 1))
                return float(f[i] + d * (f[i + 1] - f[i - 1]) / 2)
        return float(f[i])
    return refine(ia), refine(ip)


def pick_notch_peak(frf: FRF, min_coherence: float = MIN_COHERENCE) -> tuple[float, float]:
    """(f_ar, f_r) in Hz read off |G| by the rule of step (c), over the bins with enough coherence."""
    return _pick(frf, frf.coherence >= min_coherence, min_coherence)


def initial_guess(frf: FRF, N: float, Jm: float | None = None, dm: float | None = None,
                  zeta_j: float = 0.05, min_coherence: float = MIN_COHERENCE) -> tuple[TwoMass, dict]:
    """Steps (c)-(d) of spec 01 §8.2: (B.1) from the picked notch and peak."""
    use = frf.coherence >= min_coherence
    f_ar, f_r = _pick(frf, use, min_coherence)
    w_ar, w_r = 2 * np.pi * f_ar, 2 * np.pi * f_r
    low = use & (frf.f <= 0.4 * f_ar)
    if not np.any(low):
        raise IdentRefused(f"no usable bins below 0.4 x the anti-resonance ({0.4 * f_ar:.2f} Hz) for the rigid-body "
                           f"inertia: start the band lower")
    inv = 1.0 / frf.G[low]                                   # ~ J_tot j w + d  (rigid band)
    J_tot = float(np.median(inv.imag / (2 * np.pi * frf.f[low])))
    if not J_tot > 0:
        raise IdentRefused(f"rigid-body inertia from the low band is not positive ({J_tot:.3e}): the FRF there is not "
                           f"an inertia (sign, units or a stuck joint)")
    Jm0 = float(Jm) if Jm is not None else J_tot * w_ar ** 2 / w_r ** 2
    kj = Jm0 * N ** 2 * (w_r ** 2 - w_ar ** 2)               # Eq. (B.1)
    Jl = kj / w_ar ** 2
    if dm is None:
        dm = float(np.median(inv.real))
        if not dm > 0:
            dm = 1e-3 * J_tot * w_ar
    dj = 2 * zeta_j * np.sqrt(kj * Jl)
    picks = {"f_ar_hz": f_ar, "f_r_hz": f_r, "J_tot": J_tot}
    return TwoMass(N=float(N), Jm=Jm0, Jl=Jl, kj=kj, dj=dj, dm=float(dm), dl=0.0), picks


def fit_two_mass(frf: FRF, N: float, *, Jm: float | None = None, fix_Jm: bool = False, dm: float | None = None,
                 fix_dm: bool = False, free_dl: bool = False, residual: str = "dB", bounds=(0.2, 5.0),
                 min_coherence: float = MIN_COHERENCE) -> TwoMassFit:
    """Constrained fit (B.2) of G_m (2.10a) to the measured |G| over the bins with coherence >=
    ``min_coherence``. ``residual``: "dB" (20 log10 ratio, the default: better conditioned, spec 01
    §8.2 e) or "linear" (the seed's |G| - |G_hat|, dominated by the large low-frequency magnitudes).
    ``fix_dm`` keeps d_m at its start value (sigma_2 of the friction map: the seed's lumping, spec 01
    §2.9 note 2; the FRF alone hardly determines it, the position hold masks the rigid-body damping)."""
    from scipy.optimize import least_squares
    if residual not in RESIDUALS:
        raise ValueError(f"residual must be one of {RESIDUALS}, got {residual!r}")
    p0m, picks = initial_guess(frf, N, Jm, dm, min_coherence=min_coherence)
    use = frf.coherence >= min_coherence
    f, meas = frf.f[use], np.abs(frf.G[use])
    p0 = p0m.vector()
    fixed = [] if free_dl else ["dl"]
    if fix_Jm:
        fixed.append("Jm")
    if fix_dm:
        fixed.append("dm")
    free = [i for i, k in enumerate(TWO_MASS_FIELDS) if k not in fixed and p0[i] > 0]
    fixed = [k for i, k in enumerate(TWO_MASS_FIELDS) if i not in free]

    def model_mag(x):
        p = p0.copy()
        p[free] = p0[free] * np.exp(x)
        return np.abs(gm_response(TwoMass.from_vector(N, p), f))

    def res(x):
        m = model_mag(x)
        return m - meas if residual == "linear" else 20 * np.log10(m / meas)

    lo, hi = np.log(bounds[0]), np.log(bounds[1])
    sol = least_squares(res, np.zeros(len(free)), bounds=(np.full(len(free), lo), np.full(len(free), hi)),
                        method="trf", x_scale=1.0)
    p = p0.copy()
    p[free] = p0[free] * np.exp(sol.x)
    dof = max(sol.fun.size - len(free), 1)
    s2 = float(sol.fun @ sol.fun) / dof
    try:
        cov = s2 * np.linalg.pinv(sol.jac.T @ sol.jac)
        sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        sd = np.full(len(free), np.nan)
    ci = {}
    for k, i in enumerate(free):
        name = TWO_MASS_FIELDS[i]
        ci[name] = (float(p[i] * np.exp(-Z95 * sd[k])), float(p[i] * np.exp(Z95 * sd[k])))
        at_bound = abs(sol.x[k] - lo) < 1e-6 or abs(sol.x[k] - hi) < 1e-6
        if at_bound:
            picks.setdefault("at_bound", []).append(name)
    for name in fixed:
        v = float(p[TWO_MASS_FIELDS.index(name)])
        ci[name] = (v, v)
    model = TwoMass.from_vector(N, p)
    return TwoMassFit(model, p0m, ci, tuple(fixed), residual, float(np.sqrt(s2)), int(f.size), picks,
                      two_mass_roots(model))
