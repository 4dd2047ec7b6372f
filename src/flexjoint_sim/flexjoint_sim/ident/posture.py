"""Identification posture by the rule of spec 01 §8.1: the most inertia about the moving joint with
little coupling to the others, so that the two-inertia model (2.13) holds.

The coupling score is read off the braked linearised arm (procedure.braked_matrices, the model
``braked_arm_response`` evaluates): its torque -> motor-velocity response is
s * sum_k r_k / (s^2 + w_k^2) over the modes with the other motors locked, r_k = (N phi_k[motor])^2
for mass-normalised modes phi_k. A two-inertia joint has one rigid-body mode (the lowest: the
joint's motor and load together, shifted by gravity stiffness) and one flexible mode; every other
mode with residue puts a further peak/notch pair into the FRF. Likewise the load-side receptance
seen through the joint spring, sum_k psi_k[i]^2 / (w_k^2 - w^2) over the modes with this motor
locked as well, has one term for a two-inertia joint. The score is

    c = 1 - min(max_k r_k / sum_flex r_k,  max_k (psi_k[i]/w_k)^2 / sum_k (psi_k[i]/w_k)^2),

0 for an exactly decoupled joint. The chirp drifts the joint (excitation.chirp_plan) and the
coupling to the inboard links changes with the joint's own angle, so the search scores the worst
case over the drift span. The search (``search_posture``) is deterministic: a scrambled Sobol set
with a fixed seed over the joint limits, then Nelder-Mead from the best points, maximising
[M_l(q)]_ii subject to c <= c_max over the span and the gravity rigid-body mode below the band.
J1 does not enter (M_l and G do not depend on it); it stays at the F26 value.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .excitation import FANUC_ID_POSTURES

__all__ = ["Coupling", "BrakedArm", "search_posture", "PostureSearch", "C_MAX", "RIGID_MAX_HZ", "SPAN"]

C_MAX = 0.02          # residue outside the dominant mode (fraction) the search accepts
RIGID_MAX_HZ = 0.25   # gravity rigid-body mode at most half the chirp's 0.5 Hz start
SPAN = 0.3            # load rad the joint drifts over under the chirp (travel of the plan)


@dataclass(frozen=True)
class Coupling:
    c: float            # coupling score (0 = one flexible mode carries all)
    f_ar: float         # Hz, dominant undamped anti-resonance of the braked arm
    f_r: float          # Hz, dominant undamped resonance
    f_rigid: float      # Hz, the rigid-body mode (nonzero by gravity stiffness)
    Jl: float           # [M_l(q)]_ii
    f_ar_211: float     # Hz, (2.11) with J_l = [M_l(q)]_ii
    f_r_211: float


class BrakedArm:
    """The FANUC config and its Pinocchio model loaded once, scored at many postures."""

    def __init__(self, config_file=None):
        from ..fanuc import FanucRobot, load_config
        self.cfg = load_config(config_file)
        self.rob = FanucRobot(self.cfg)
        self.names = list(self.cfg.joint_names)
        self.q_limits = np.column_stack([self.cfg.limits.q_min, self.cfg.limits.q_max]).astype(float)

    def coupling(self, joint: str, q) -> Coupling:
        import scipy.linalg as sl
        from .procedure import braked_matrices
        i = self.names.index(joint)
        M, _, K, _, Ni = braked_matrices(self.cfg, self.rob, i, q, damped=False)
        n = M.shape[0] - 1
        wz2, Psi = sl.eigh(K[:n, :n], M[:n, :n])
        wp2, Phi = sl.eigh(K, M)
        wz, wp = np.sqrt(np.abs(wz2)), np.sqrt(np.abs(wp2))
        pz = Psi[i] ** 2 / np.maximum(wz ** 2, 1e-12)
        pz = pz / pz.sum()
        rp = Phi[n, 1:] ** 2                       # flexible modes: all but the lowest (rigid-body) one
        rp = rp / rp.sum()
        kz, kp = int(np.argmax(pz)), int(np.argmax(rp))
        Jl, Jm, kj = float(M[i, i]), float(M[n, n]) / Ni ** 2, float(self.cfg.drive.KJ[i])
        w_ar = np.sqrt(kj / Jl)
        w_r = w_ar * np.sqrt(1.0 + Jl / (Ni ** 2 * Jm))
        tp = 2 * np.pi
        return Coupling(float(1.0 - min(pz[kz], rp[kp])), float(wz[kz] / tp), float(wp[1 + kp] / tp),
                        float(wp[0] / tp), Jl, float(w_ar / tp), float(w_r / tp))

    def worst_over_span(self, joint: str, q, span: float, points: int = 5) -> tuple[float, float]:
        """(max c, max rigid-mode Hz) over the joint's own angle q_i +- span/2."""
        i = self.names.index(joint)
        cs, fr = [], []
        for d in np.linspace(-span / 2, span / 2, points) if span > 0 else [0.0]:
            qq = np.array(q, float)
            qq[i] += d
            s = self.coupling(joint, qq)
            cs.append(s.c)
            fr.append(s.f_rigid)
        return max(cs), max(fr)


@dataclass(frozen=True)
class PostureSearch:
    joint: str
    posture: np.ndarray       # load rad (n,)
    coupling: Coupling        # at the posture
    c_span: float             # worst c over the drift span
    f_rigid_span: float       # worst rigid-body mode over the span, Hz
    span: float
    c_max: float
    accepted: bool            # c_span <= c_max and f_rigid_span <= RIGID_MAX_HZ
    evaluations: int


def search_posture(joint: str, config_file=None, *, arm: BrakedArm | None = None, span: float = SPAN,
                   c_max: float = C_MAX, rigid_max_hz: float = RIGID_MAX_HZ, samples: int = 2048,
                   starts: int = 8, maxfev: int = 800, points: int = 5) -> PostureSearch:
    """Spec 01 §8.1's posture for ``joint`` (see the module docstring). Deterministic: the same
    config and arguments give the same posture. Returns the best posture found also when it does not
    meet ``c_max`` (``accepted`` False): the caller decides; nothing is loosened here."""
    from scipy.optimize import minimize
    from scipy.stats import qmc
    arm = arm or BrakedArm(config_file)
    i = arm.names.index(joint)
    n = len(arm.names)
    base = np.array(FANUC_ID_POSTURES[f"joint{i + 1}"], float)
    lo, hi = arm.q_limits[1:, 0].copy(), arm.q_limits[1:, 1].copy()
    if i >= 1:                                  # the drift stays inside the limits (plan margin 0.05 rad)
        lo[i - 1] += span / 2 + 0.05
        hi[i - 1] -= span / 2 + 0.05
    count = [0]

    def posture(x):
        q = base.copy()
        q[1:] = np.clip(x, lo, hi)
        return q

    def cost(x):
        # maximise J_l: -log J_l; the constraints as penalties, steep beyond their bounds
        count[0] += 1
        q = posture(x)
        c, fr = arm.worst_over_span(joint, q, span, points)
        Jl = arm.rob.M_l(q)[i, i]
        return -np.log(Jl) + 50.0 * max(0.0, c / c_max - 1.0) + 50.0 * max(0.0, fr / rigid_max_hz - 1.0)

    X = qmc.scale(qmc.Sobol(n - 1, scramble=True, seed=0).random(samples), lo, hi)
    f = np.array([cost(x) for x in X])
    best = None
    for k in np.argsort(f, kind="stable")[:starts]:
        r = minimize(cost, X[k], method="Nelder-Mead", options=dict(xatol=1e-4, fatol=1e-6, maxfev=maxfev))
        if best is None or r.fun < best.fun:
            best = r
    q = posture(best.x)
    c_span, fr_span = arm.worst_over_span(joint, q, span, points)
    return PostureSearch(joint, q, arm.coupling(joint, q), c_span, fr_span, span, c_max,
                         bool(c_span <= c_max and fr_span <= rigid_max_hz), count[0])
