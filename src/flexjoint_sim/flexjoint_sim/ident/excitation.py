"""Identification excitation plans: ordinary plans (load-side positions + per-sample torque
feedforward) that the controller runs on the twin, the graph or a real robot alike.

Spec 01 §8.1 (posture per joint, F26), §8.2(a) (torque chirp), §8.3 (excitation injected at the
plant input, u = u_c + r, the other joints held), §8.4 (constant-velocity legs in both directions
over the same path), §8.5 (open-loop ramp and step below breakaway). Every plan carries its
recipe in ``info`` (JSON): the analysis windows as sample indices, so the identify command needs
nothing but the bag.

Velocities are motor side (rad/s, as Table B.1/B.2 state friction); positions in plans are load
side (the controller's plan convention). The bias motion of the FRF plan keeps the motor sliding
in one direction, so LuGre friction acts as a constant Coulomb offset plus its local slope instead
of the stick-slip that otherwise distorts the response (a project choice, see docs/identification.md).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["ExcitationPlan", "chirp_plan", "friction_sweep_plan", "sigma0_plan", "log_speeds",
           "FANUC_ID_POSTURES", "smooth_step", "KINDS"]

KINDS = ("frf", "friction_sweep", "sigma0")

# spec 01 §6.6 F26: maximum inertia about the moving joint; J1, J4, J5, J6 axes vertical
_H = np.pi / 2
FANUC_ID_POSTURES = {
    "joint1": (0.0, 0.0, _H, 0.0, 0.0, 0.0),
    "joint2": (0.0, 0.0, _H, 0.0, 0.0, 0.0),
    "joint3": (0.0, _H, 0.0, 0.0, 0.0, 0.0),
    "joint4": (0.0, _H, _H, 0.0, _H, 0.0),
    "joint5": (0.0, _H, 0.0, _H, 0.0, 0.0),
    "joint6": (0.0, _H, 0.0, 0.0, -_H, np.pi),      # q_h, Eq. (2.38)
}


@dataclass
class ExcitationPlan:
    """One identification run: plan arrays (rows = samples, columns = joints) and its recipe."""

    kind: str                       # one of KINDS
    joint: str                      # excited joint, by name
    joint_names: tuple
    Ts: float
    positions: np.ndarray           # (N_s, n) load-side plan (rad)
    effort: np.ndarray              # (N_s, n) torque feedforward (N m, motor side): excitation + hold
    info: dict = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        return self.positions.shape[0]

    @property
    def index(self) -> int:
        return list(self.joint_names).index(self.joint)

    def meta(self) -> dict:
        """What the iteration metadata carries (the identify command reads only this and the bag)."""
        return {"kind": self.kind, "joint": self.joint, **self.info}


def smooth_step(x):
    """0 -> 1 with zero 1st-3rd derivatives at both ends (7th-order smootherstep)."""
    x = np.clip(x, 0.0, 1.0)
    return x ** 4 * (35 - 84 * x + 70 * x ** 2 - 20 * x ** 3)


class _Profile:
    """Motor-velocity profile of the moving joint built piece by piece at the sample grid."""

    def __init__(self, Ts: float):
        self.Ts = Ts
        self.v: list[np.ndarray] = []
        self.tau: list[np.ndarray] = []
        self.n = 0
        self.v_now = 0.0

    def _add(self, v, tau=None):
        v = np.asarray(v, float)
        self.v.append(v)
        self.tau.append(np.zeros_like(v) if tau is None else np.asarray(tau, float))
        j0 = self.n
        self.n += v.size
        if v.size:
            self.v_now = float(v[-1])
        return j0, self.n

    def hold(self, seconds: float, tau=None):
        k = int(round(seconds / self.Ts))
        return self._add(np.full(k, self.v_now), None if tau is None else tau(np.arange(k) * self.Ts))

    def ramp_to(self, v_target: float, seconds: float):
        k = max(int(round(seconds / self.Ts)), 1)
        s = smooth_step((np.arange(1, k + 1)) / k)
        return self._add(self.v_now + (v_target - self.v_now) * s)

    def arrays(self):
        return np.concatenate(self.v), np.concatenate(self.tau)


def _assemble(kind, joint, names, Ts, posture, N, v_m, tau, hold_torque, info):
    """Positions: posture + integral of v_m/N on the moving joint; effort: tau + hold(q)."""
    names = tuple(names)
    n = len(names)
    i = names.index(joint)
    q0 = np.broadcast_to(np.asarray(posture, float), (n,)).copy()
    pos = np.tile(q0, (v_m.size, 1))
    # trapezoid integral of the motor velocity, in load-side scale
    dq = np.concatenate([[0.0], np.cumsum(0.5 * (v_m[1:] + v_m[:-1]) * Ts)]) / N
    pos[:, i] += dq
    eff = np.zeros_like(pos)
    eff[:, i] = tau
    if hold_torque is not None:
        eff += np.array([hold_torque(q) for q in pos]) if np.ptp(dq) > 0 else hold_torque(q0)
    info = dict(info, gear_ratio=float(N), posture=q0.tolist(),
                travel_load_rad=[float(dq.min()), float(dq.max())])
    return ExcitationPlan(kind, joint, names, float(Ts), pos, eff, info)


def chirp_plan(joint: str, joint_names, posture, N: float, Ts: float = 1e-3, *, amplitude: float = 0.2,
               f0: float = 0.5, f1: float = 50.0, duration: float = 50.0, method: str = "quadratic",
               bias_velocity: float = 15.0, travel: float | None = None, accel_s: float = 1.0,
               reverse_s: float = 0.5, settle_s: float = 0.3, taper_s: float = 0.5,
               start_offset: float = 0.0, hold_torque=None) -> ExcitationPlan:
    """Torque chirp r(t) on one joint about a posture (spec 01 §8.2(a), §8.3), the others held.

    amplitude (N m), f0 -> f1 (Hz) over duration (s), ``method`` as scipy.signal.chirp: defaults
    are the seed's 0.2 N m quadratic chirp 0.5 -> 50 Hz in 50 s. ``bias_velocity`` (motor rad/s)
    is a constant drift under the chirp (0: pure hold); ``travel`` (load rad) bounds it: the drift
    reverses every ``travel`` so the joint stays within posture +- travel/2 (arm joints), None =
    one direction throughout. The FRF is computed over the windows of constant drift
    (``info['segments']``), ``settle_s`` after each change of drift. ``start_offset`` (load rad)
    shifts the moving joint's start from the posture so that the drift passes it mid-run (the
    inertia about a joint's own axis does not depend on its own angle).
    """
    from scipy.signal import chirp
    if amplitude <= 0 or duration <= 0 or not 0 < f0 < f1 < 0.5 / Ts:
        raise ValueError(f"chirp needs amplitude > 0, duration > 0 and 0 < f0 < f1 < Nyquist, got "
                         f"A={amplitude}, T={duration}, f0={f0}, f1={f1}")
    pr = _Profile(Ts)
    pr.hold(0.5)
    if bias_velocity:
        pr.ramp_to(bias_velocity, accel_s)
    pr.hold(settle_s)
    c0 = pr.n
    k = int(round(duration / Ts))
    t = np.arange(k) * Ts
    r = amplitude * chirp(t, f0, duration, f1, method=method)
    kt = min(int(round(taper_s / Ts)), k // 4)
    if kt:
        w = smooth_step(np.arange(kt) / kt)
        r[:kt] *= w
        r[-kt:] *= w[::-1]
    # drift legs: cruise `travel` between reversals (first leg half of it)
    segments = []
    j, sign, first = 0, (1.0 if bias_velocity >= 0 else -1.0), True     # the first leg's direction
    while j < k:
        if bias_velocity and travel:
            leg = (0.5 if first else 1.0) * travel * N / abs(bias_velocity)
            kk = min(int(round(leg / Ts)), k - j)
        else:
            kk = k - j
        a = pr.n + (int(round(settle_s / Ts)) if (j > 0) else 0)
        pr.hold(kk * Ts)
        if pr.n - a > 0:
            segments.append([a, pr.n])
        j += kk
        first = False
        if j < k:
            sign = -sign
            kr = min(int(round(reverse_s / Ts)), k - j)
            pr.ramp_to(sign * abs(bias_velocity), kr * Ts)
            j += kr
    c1 = pr.n
    if bias_velocity:
        pr.ramp_to(0.0, accel_s)
    pr.hold(0.5)
    v, _ = pr.arrays()
    tau = np.zeros_like(v)
    tau[c0:c1] = r
    info = {"signal": "chirp", "amplitude": amplitude, "f0": f0, "f1": f1, "duration": duration, "method": method,
            "bias_velocity": bias_velocity, "travel": travel, "window": [c0, c1], "segments": segments,
            "band_hz": [f0, f1], "open_loop": False}
    q0 = np.array(posture, float)
    q0[list(joint_names).index(joint)] += start_offset
    return _assemble("frf", joint, joint_names, Ts, q0, N, v, tau, hold_torque, info)


def log_speeds(v_min: float, v_max: float, count: int) -> list:
    """Spec 01 §8.4 step 1: `count` log-spaced magnitudes (motor rad/s)."""
    if not 0 < v_min < v_max or count < 2:
        raise ValueError(f"speeds need 0 < v_min < v_max and count >= 2, got {v_min}, {v_max}, {count}")
    return np.geomspace(v_min, v_max, count).tolist()


def friction_sweep_plan(joint: str, joint_names, posture, N: float, speeds, Ts: float = 1e-3, *,
                        window_motor_rad: float = 2 * np.pi, margin_s: float = 0.4, accel_s: float = 0.5,
                        dwell_s: float = 0.3, gravity: bool = False, hold_torque=None) -> ExcitationPlan:
    """Constant motor velocities in both directions over the same path (spec 01 §8.4 steps 1-2).

    For each speed v: accelerate to +v, cruise, stop, then return at -v over the same positions.
    The averaging window of each leg covers exactly ``window_motor_rad`` of motor travel (2 pi:
    whole motor revolutions, so per-revolution ripple such as the transmission error averages out),
    ``margin_s`` after the cruise starts; forward and backward windows cover the same positions
    (pairing of Eq. B.10 for joints with ``gravity``).
    """
    speeds = [float(s) for s in speeds]
    if not speeds or any(not s > 0 for s in speeds):
        raise ValueError(f"speeds must be positive magnitudes (motor rad/s), got {speeds}")
    pr = _Profile(Ts)
    pr.hold(0.5)
    segments = []
    for v in speeds:
        cruise = 2 * margin_s + window_motor_rad / v
        pair = []
        for sgn in (1.0, -1.0):
            pr.ramp_to(sgn * v, accel_s)
            a = pr.n + int(round(margin_s / Ts))
            b = a + int(round(window_motor_rad / v / Ts))
            pr.hold(cruise)
            pr.ramp_to(0.0, accel_s)
            pr.hold(dwell_s)
            pair.append({"v": sgn * v, "j0": a, "j1": b})
        segments += pair
    v_m, _ = pr.arrays()
    info = {"speeds": speeds, "segments": segments, "window_motor_rad": window_motor_rad, "margin_s": margin_s,
            "gravity": bool(gravity), "open_loop": False}
    return _assemble("friction_sweep", joint, joint_names, Ts, posture, N, v_m, np.zeros_like(v_m), hold_torque, info)


def sigma0_plan(joint: str, joint_names, posture, N: float, Fs: float, Ts: float = 1e-3, *,
                ramp_s: float = 2.0, ramp_fraction: float = 0.9, step_fraction: float = 0.5,
                step_s: float = 2.0, rest_s: float = 1.0, release_s: float = 0.3, hold_torque=None) -> ExcitationPlan:
    """Open-loop small-motion tests of spec 01 §8.5 on one joint (its feedback off, others held).

    Ramp tau = c t up to ramp_fraction * Fs over ramp_s (T = 0.9 Fs / c, stopping before
    breakaway), smooth release, rest, then a step tau_0 = step_fraction * Fs (reached smoothly over
    release_s) held for step_s, release, rest. The step window starts at the onset. ``Fs`` is the
    stiction level from the static friction fit (§8.4) run before this one.
    """
    if not Fs > 0:
        raise ValueError(f"sigma0 tests need the stiction level Fs > 0 from the static fit, got {Fs}")
    c = ramp_fraction * Fs / ramp_s
    tau_end, tau0 = ramp_fraction * Fs, step_fraction * Fs
    pr = _Profile(Ts)
    pr.hold(rest_s)
    r0, r1 = pr.hold(ramp_s, tau=lambda t: c * t)
    # smooth release and onset: a torque jump rings the lightly damped bristle-inertia mode, and the
    # LuGre bristle creeps while it rings (the step would then not settle)
    pr.hold(release_s, tau=lambda t: tau_end * (1 - smooth_step(t / release_s)))
    pr.hold(rest_s)
    s0, _ = pr.hold(release_s, tau=lambda t: tau0 * smooth_step(t / release_s))
    _, s1 = pr.hold(step_s, tau=lambda t: np.full(t.size, tau0))
    pr.hold(release_s, tau=lambda t: tau0 * (1 - smooth_step(t / release_s)))
    pr.hold(rest_s)
    v_m, tau = pr.arrays()
    info = {"Fs_used": Fs, "ramp": {"j0": r0, "j1": r1, "c": c}, "step": {"j0": s0, "j1": s1, "tau0": tau0},
            "open_loop": True}
    return _assemble("sigma0", joint, joint_names, Ts, posture, N, v_m, tau, hold_torque, info)
