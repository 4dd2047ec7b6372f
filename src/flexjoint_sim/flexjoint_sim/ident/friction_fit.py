"""Static friction map from constant-velocity legs (spec 01 §8.4, Eqs. B.4-B.11) and the
pre-sliding stiffness sigma_0 from open-loop small motions (§8.5, Eqs. B.12-B.16).

Static map: per leg the steady torque command is averaged over a window of whole motor
revolutions; gravity-free joints (B.7) take it as F directly, per direction; joints with gravity
pair each forward leg with its backward leg over the same positions (B.10): F = (tau_f - tau_b)/2,
and G/N = (tau_f + tau_b)/2 is reported. Fit (B.11) by bounded least squares with F_s = F_c + Delta,
Delta >= 0 (scipy.optimize.least_squares); 95 % intervals from the Jacobian.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .checks import IdentRefused
from .models import static_friction

__all__ = ["FrictionPoints", "StaticFrictionFit", "static_points", "fit_static", "Sigma0Estimate", "sigma0_tests"]

Z95 = 1.959963984540054


@dataclass
class FrictionPoints:
    v: np.ndarray                  # measured mean motor velocity of each window (rad/s)
    F: np.ndarray                  # mean friction torque (N m, motor side)
    F_std: np.ndarray              # standard error of the mean (sample std / sqrt(n), lag-correlated samples)
    gravity: np.ndarray | None = None      # G/N per speed (paired joints only)

    def to_dict(self) -> dict:
        d = {"v": self.v.tolist(), "F": self.F.tolist(), "F_std": self.F_std.tolist()}
        if self.gravity is not None:
            d["G_over_N"] = self.gravity.tolist()
        return d


def static_points(u, q_m, segments, Ts: float, gravity: bool = False) -> FrictionPoints:
    """Steady-state friction per leg. u: torque command, q_m: motor position (rad, motor side),
    segments: [{"v", "j0", "j1"}, ...] in forward/backward pairs of the same speed."""
    u, q = np.asarray(u, float), np.asarray(q_m, float)
    v, F, sd = [], [], []
    for s in segments:
        j0, j1 = int(s["j0"]), int(s["j1"])
        if j1 - j0 < 10:
            raise IdentRefused(f"friction window [{j0}, {j1}) holds fewer than 10 samples")
        seg = u[j0:j1]
        v.append((q[j1 - 1] - q[j0]) / ((j1 - 1 - j0) * Ts))
        F.append(float(seg.mean()))
        sd.append(float(seg.std(ddof=1) / np.sqrt(seg.size)))
    v, F, sd = np.array(v), np.array(F), np.array(sd)
    if np.any(np.sign(v) != np.sign([s["v"] for s in segments])):
        bad = [i for i, s in enumerate(segments) if np.sign(v[i]) != np.sign(s["v"])]
        raise IdentRefused(f"friction legs {bad} did not move in the planned direction (measured {v[bad]} rad/s): "
                           f"the joint stuck or the torque saturated")
    if not gravity:
        return FrictionPoints(v, F, sd)
    # Eq. (B.10): legs come in (forward, backward) pairs over the same positions
    if len(segments) % 2:
        raise IdentRefused("gravity pairing (B.10) needs forward/backward legs in pairs")
    f_, b_ = F[0::2], F[1::2]
    Ff = 0.5 * (f_ - b_)
    g = 0.5 * (f_ + b_)
    sdp = 0.5 * np.hypot(sd[0::2], sd[1::2])
    vv = 0.5 * (v[0::2] - v[1::2])
    return FrictionPoints(np.r_[vv, -vv], np.r_[Ff, -Ff], np.r_[sdp, sdp], g)


@dataclass
class StaticFrictionFit:
    Fc: float
    Fs: float
    vs: float
    sigma2: float
    ci95: dict
    initial: dict
    rms_residual: float
    n_points: int
    at_bound: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"Fc": self.Fc, "Fs": self.Fs, "vs": self.vs, "sigma2": self.sigma2,
                "ci95": {k: list(v) for k, v in self.ci95.items()}, "initial": self.initial,
                "rms_residual": self.rms_residual, "n_points": self.n_points, "at_bound": self.at_bound}


def fit_static(pts: FrictionPoints) -> StaticFrictionFit:
    """(B.11) over [F_c, Delta, v_s, sigma_2], Delta = F_s - F_c >= 0, all >= 0."""
    from scipy.optimize import least_squares
    v, F = np.asarray(pts.v, float), np.asarray(pts.F, float)
    if v.size < 5:
        raise IdentRefused(f"static friction fit needs at least 5 speeds, got {v.size}")
    a = np.abs(v)
    s = np.sign(v) * F                                       # |F| on the direction of motion
    hi = a >= np.median(a)
    A = np.column_stack([np.ones(hi.sum()), a[hi]])
    c0, s20 = np.linalg.lstsq(A, s[hi], rcond=None)[0]       # straight line over the fast half
    c0, s20 = max(float(c0), 1e-6), max(float(s20), 0.0)
    Fs0 = max(float(s[a <= np.median(a)].max()), c0 * 1.0001)
    resid_lo = s - s20 * a
    vs0 = float(a[np.argmin(resid_lo)]) if np.ptp(resid_lo) > 0 else float(np.median(a))
    x0 = np.array([c0, Fs0 - c0, max(vs0, 1e-3 * a.max()), s20])
    scale = np.array([max(c0, 1e-6), max(c0, 1e-6), max(vs0, 1e-3), max(s20, c0 / a.max())])

    def res(x):
        Fc, d, vs, s2 = x * scale
        return static_friction(v, Fc, Fc + d, vs, s2) - F

    lb = np.zeros(4)
    lb[2] = 1e-6
    sol = least_squares(res, np.maximum(x0 / scale, lb + 1e-9), bounds=(lb, np.full(4, np.inf)), method="trf")
    x = sol.x * scale
    dof = max(v.size - 4, 1)
    s2r = float(sol.fun @ sol.fun) / dof
    J = sol.jac / scale
    cov = s2r * np.linalg.pinv(J.T @ J)
    # F_s = F_c + Delta: var = var Fc + var Delta + 2 cov
    sd = {"Fc": np.sqrt(max(cov[0, 0], 0)), "Fs": np.sqrt(max(cov[0, 0] + cov[1, 1] + 2 * cov[0, 1], 0)),
          "vs": np.sqrt(max(cov[2, 2], 0)), "sigma2": np.sqrt(max(cov[3, 3], 0))}
    val = {"Fc": x[0], "Fs": x[0] + x[1], "vs": x[2], "sigma2": x[3]}
    ci = {k: (float(val[k] - Z95 * sd[k]), float(val[k] + Z95 * sd[k])) for k in val}
    at_bound = [k for k, xi, l in zip(("Fc", "Delta", "vs", "sigma2"), sol.x, lb) if xi <= l + 1e-9]
    init = {"Fc": float(x0[0]), "Fs": float(x0[0] + x0[1]), "vs": float(x0[2]), "sigma2": float(x0[3])}
    return StaticFrictionFit(float(val["Fc"]), float(val["Fs"]), float(val["vs"]), float(val["sigma2"]), ci, init,
                             float(np.sqrt(s2r)), int(v.size), at_bound)


@dataclass
class Sigma0Estimate:
    ramp: float          # (B.14), z from the numerical integral of (B.12)
    ramp_closed: float   # (B.14) with z from the closed form (B.13) (debug, spec 01 §8.5)
    step: float          # (B.16)
    value: float         # average of ramp and step (the seed's rule)
    step_displacement: float
    ramp_displacement: float

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def sigma0_tests(u, q_m, Ts: float, ramp: dict, step: dict, Fs: float, resolution: float) -> Sigma0Estimate:
    """sigma_0 from the open-loop ramp (B.12-B.14) and step (B.15-B.16) windows of one record."""
    u, q = np.asarray(u, float), np.asarray(q_m, float)
    # ramp: dz = v (1 - tau sgn(v) / Fs) dt, integrated over the measured motor steps
    j0, j1 = int(ramp["j0"]), int(ramp["j1"])
    qq = q[j0:j1] - q[j0]
    tau = u[j0:j1]
    dq = np.diff(qq, prepend=0.0)
    z = np.cumsum(dq - tau * np.abs(dq) / Fs)
    t = np.arange(qq.size) * Ts
    c = float(ramp["c"])
    # (B.13): z = q - q0 - (c/Fs) [t q(t) - int_0^t q]
    from scipy.integrate import cumulative_trapezoid
    zc = qq - c / Fs * (t * qq - cumulative_trapezoid(qq, t, initial=0.0))
    disp_r = float(np.ptp(qq))
    if disp_r < resolution:
        raise IdentRefused(f"sigma0 ramp: the motor did not move by one encoder count ({resolution:.2e} rad) below "
                           f"breakaway; the bristle stiffness is not measurable at this resolution")
    s_ramp = float(z @ tau / (z @ z)) if z @ z > 0 else float("nan")
    s_cl = float(zc @ tau / (zc @ zc)) if zc @ zc > 0 else float("nan")
    # step: tau0 / displacement once settled (mean of the last 10 % against the 0.1 s before the step)
    s0, s1 = int(step["j0"]), int(step["j1"])
    pre = q[max(s0 - int(0.1 / Ts), 0):s0].mean()
    tail = q[s1 - max((s1 - s0) // 10, 1):s1].mean()
    disp_s = float(tail - pre)
    if abs(disp_s) < resolution:
        raise IdentRefused(f"sigma0 step: displacement {disp_s:.2e} rad is below one encoder count "
                           f"({resolution:.2e} rad)")
    s_step = float(step["tau0"]) / disp_s
    return Sigma0Estimate(s_ramp, s_cl, s_step, 0.5 * (s_ramp + s_step), disp_s, disp_r)
