"""Cartesian TCP paths -> load-side joint plans for the FANUC M-16iB/20 (ROS-free core).

Seed Section A.5.1 (trajectory generation: TCP via points + Cartesian velocity/acceleration
limits -> 4th-order smooth joint trajectories through inverse kinematics; offline rigid-model
feedforward by recursive Newton-Euler, Eq. 2.25); spec 01 §7.1, spec 04 §11.4 (ch. 5 square),
spec 03 §8.3-8.4 (ch. 4 scenarios S1, S2a, S2b, S3), spec 05 B.10 (ch. 7 TCP-1).

Pipeline
  TcpPathBuilder   rests and rest-to-rest moves (straight lines, circular arcs, RPY-interpolated
                   orientation) whose path parameter sigma(t) is the 4th-order (snap-limited)
                   Lambrechts profile of flexjoint_sim.trajectory -> TcpPath with exact p, v, a,
                   jerk and the flange orientation R, angular velocity w and acceleration dw.
  ArmIK (ik.py)    damped-least-squares inverse kinematics on the Pinocchio model (TCP position
                   + flange orientation, warm-started along the path); joint velocity and
                   acceleration from the exact Jacobian relations J dq = [v; w] and
                   J ddq = [a; dw] - (dJ dq).
  arm_plan()       TcpPath -> ArmPlan: desired load trajectory q_d, dq_d, ddq_d (dddq_d by
                   differencing), the motor-side torque feedforward the controller adds to its
                   linear F1/F2 output (gravity G(q_d)/N, or the full rigid-body remainder
                   (RNEA(q_d, dq_d, ddq_d) - Mn ddq_d)/N, optional Coulomb/Stribeck friction) and
                   the plan positions with the static joint deflection K^-1 tau pre-compensated.
  joint_trajectory_msg()  plan arrays -> trajectory_msgs/JointTrajectory (one point per sample;
                   ROS imported lazily, so this module stays importable without ROS).

Conventions: positions in m, world = DH frame 0 (z up); the position is the TCP's (F19), the
orientation is the flange frame's 0R6 (tool down = diag(-1, 1, -1), its value at q_h); RPY as
Pinocchio's rpyToMatrix, R = Rz(yaw) Ry(pitch) Rx(roll); joint vectors in the seed DH convention.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np
import pinocchio as pin

from .ik import ArmIK, IKError, check_joint_limits  # noqa: F401 (cartesian.* names)
from .trajectory import fourth_order_move

__all__ = [
    "R_TOOL_DOWN", "MoveLimits", "TcpPath", "TcpPathBuilder", "ArmIK", "IKError", "ArmPlan",
    "arm_plan", "joint_trajectory_msg", "check_joint_limits", "ch5_square", "ch4_square",
    "ch4_circle", "ch4_p2p", "ch4_curve", "ch7_tcp1", "PATHS",
]

R_TOOL_DOWN = np.diag([-1.0, 1.0, -1.0])     # flange orientation at q_h (spec 01 §6.2)
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class MoveLimits:
    """Bounds of one rest-to-rest Cartesian move (m/s, m/s^2, m/s^3, m/s^4 along the path)."""

    vmax: float
    amax: float
    jmax: float
    smax: float

    @classmethod
    def f27(cls, vmax: float, amax: float) -> "MoveLimits":
        """Spec 01 F27 default when only v and a are known: jerk 5x, snap 25x the acceleration."""
        return cls(vmax, amax, 5.0 * amax, 25.0 * amax)


# --------------------------------------------------------------------------------------------
# Cartesian path
# --------------------------------------------------------------------------------------------

@dataclass
class TcpPath:
    """Sampled TCP path: rows are samples t_k = k Ts; orientation is the flange frame's."""

    t: np.ndarray
    p: np.ndarray        # (Ns, 3) TCP position, world
    v: np.ndarray        # (Ns, 3)
    a: np.ndarray        # (Ns, 3)
    j: np.ndarray        # (Ns, 3) jerk
    R: np.ndarray        # (Ns, 3, 3) flange orientation 0R6
    w: np.ndarray        # (Ns, 3) angular velocity, world
    dw: np.ndarray       # (Ns, 3) angular acceleration, world
    Ts: float
    name: str = ""
    segments: list = field(default_factory=list)   # (kind, k_start, k_end, info)

    def __len__(self) -> int:
        return len(self.t)

    @property
    def speed(self) -> np.ndarray:
        return np.linalg.norm(self.v, axis=1)


def _rpy_to_R(rpy) -> np.ndarray:
    return pin.rpy.rpyToMatrix(np.asarray(rpy, dtype=float))


class _Line:
    def __init__(self, p0, p1):
        self.p0 = np.asarray(p0, float)
        d = np.asarray(p1, float) - self.p0
        self.length = float(np.linalg.norm(d))
        self.u = d / self.length if self.length > 0 else np.zeros(3)

    def geometry(self, s):
        """p(s) and dp/ds, d2p/ds2, d3p/ds3 for arc length s (arrays (m, 3))."""
        s = s[:, None]
        z = np.zeros((len(s), 3))
        return self.p0 + s * self.u, np.broadcast_to(self.u, z.shape), z, z


class _Arc:
    """p = c + r (cos phi u1 + sin phi u2), phi = phi0 + sign * s / r (s = arc length)."""

    def __init__(self, center, u1, u2, radius, phi0, sweep):
        self.c, self.r = np.asarray(center, float), float(radius)
        self.u1, self.u2 = np.asarray(u1, float), np.asarray(u2, float)
        self.phi0, self.sign = float(phi0), (1.0 if sweep >= 0 else -1.0)
        self.length = abs(sweep) * self.r

    def geometry(self, s):
        phi = self.phi0 + self.sign * s / self.r
        er = np.cos(phi)[:, None] * self.u1 + np.sin(phi)[:, None] * self.u2
        et = -np.sin(phi)[:, None] * self.u1 + np.cos(phi)[:, None] * self.u2
        sg, r = self.sign, self.r
        return self.c + r * er, sg * et, -er / r, -sg * et / r ** 2


class TcpPathBuilder:
    """Schedule of rests and rest-to-rest moves on one sample grid (Ts).

    Every move is a straight line or a circular arc whose arc length follows the 4th-order
    profile (flexjoint_sim.trajectory, Lambrechts et al. 2005) under MoveLimits; the flange
    orientation is held, or interpolated linearly in RPY with the same path parameter.

    >>> path = (TcpPathBuilder(0.001, p0=(1.0, 0.05, 1.15)).rest(2.0)
    ...         .line_to((0.9, -0.25, 0.75), MoveLimits(0.8, 3.0, 30.0, 600.0)).build(6001))
    """

    def __init__(self, Ts: float, p0, R0=R_TOOL_DOWN, rpy0=None):
        if not Ts > 0:
            raise ValueError(f"Ts must be > 0, got {Ts!r}")
        self.Ts = float(Ts)
        self._p = np.asarray(p0, dtype=float).reshape(3)
        self._rpy = None if rpy0 is None else np.asarray(rpy0, float).reshape(3)
        self._R = _rpy_to_R(self._rpy) if rpy0 is not None else np.asarray(R0, float).reshape(3, 3)
        if not np.allclose(self._R @ self._R.T, np.eye(3), atol=1e-9):
            raise ValueError("TcpPathBuilder: R0 is not a rotation matrix")
        self._segs: list = []      # ("rest", k0, n, p, R) | ("move", k0, n, geom, prof, ori)
        self._n = 0

    @property
    def n(self) -> int:
        return self._n

    @property
    def position(self) -> np.ndarray:
        return self._p.copy()

    def rest(self, duration: float) -> "TcpPathBuilder":
        if duration < 0:
            raise ValueError(f"rest duration must be >= 0, got {duration!r}")
        return self._rest_samples(int(round(duration / self.Ts)))

    def rest_until(self, t: float) -> "TcpPathBuilder":
        k = int(round(t / self.Ts))
        if k < self._n:
            raise ValueError(f"rest_until({t}): the schedule already reaches {self._n * self.Ts:.4f} s")
        return self._rest_samples(k - self._n)

    def _rest_samples(self, n: int) -> "TcpPathBuilder":
        if n > 0:
            self._segs.append(("rest", self._n, n, self._p.copy(), self._R.copy()))
            self._n += n
        return self

    def line_to(self, p1, limits: MoveLimits, rpy1=None) -> "TcpPathBuilder":
        """Straight line to p1; with rpy1 the orientation goes linearly in RPY from the current
        RPY (the builder must have been started with rpy0, or the last move set one) to rpy1."""
        geom = _Line(self._p, p1)
        return self._move(geom, limits, rpy1, np.asarray(p1, float))

    def arc(self, center, u1, u2, sweep: float, limits: MoveLimits) -> "TcpPathBuilder":
        """Circular arc about `center` in the plane spanned by the orthonormal u1, u2, starting at
        the current position (which must lie on the circle) and turning by `sweep` rad
        (positive: from u1 towards u2)."""
        c, u1, u2 = (np.asarray(x, float).reshape(3) for x in (center, u1, u2))
        if abs(u1 @ u2) > 1e-9 or abs(np.linalg.norm(u1) - 1) > 1e-9 or abs(np.linalg.norm(u2) - 1) > 1e-9:
            raise ValueError("arc: u1, u2 must be orthonormal")
        d = self._p - c
        r = float(np.hypot(d @ u1, d @ u2))
        if r <= 0 or np.linalg.norm(d - (d @ u1) * u1 - (d @ u2) * u2) > 1e-9:
            raise ValueError("arc: the current position is not on a circle in the (u1, u2) plane")
        geom = _Arc(c, u1, u2, r, math.atan2(d @ u2, d @ u1), sweep)
        end = geom.geometry(np.array([geom.length]))[0][0]
        return self._move(geom, limits, None, end)

    def _move(self, geom, lim: MoveLimits, rpy1, p_end) -> "TcpPathBuilder":
        L = geom.length
        if L <= 0 and rpy1 is None:
            return self
        ori = None
        if rpy1 is not None:
            if self._rpy is None:
                raise ValueError("orientation interpolation needs the start RPY (builder rpy0)")
            ori = (self._rpy.copy(), np.asarray(rpy1, float).reshape(3))
        if L <= 0:
            raise ValueError("pure re-orientation moves are not supported (give a path length > 0)")
        prof = fourth_order_move(L, lim.vmax, lim.amax, lim.jmax, lim.smax, self.Ts)
        n = len(prof) - 1                      # the last sample is the rest at the end
        self._segs.append(("move", self._n, n, geom, prof, ori, self._R.copy()))
        self._n += n
        self._p = np.asarray(p_end, float).copy()
        if ori is not None:
            self._rpy = ori[1].copy()
            self._R = _rpy_to_R(self._rpy)
        return self

    def build(self, n_samples: Optional[int] = None, name: str = "") -> TcpPath:
        """Sample the schedule; n_samples pads with rest at the final pose (default: n + 1)."""
        m = self._n + 1 if n_samples is None else int(n_samples)
        if m < self._n:
            raise ValueError(f"n_samples={m} is shorter than the schedule ({self._n} samples)")
        Ns = max(m, self._n + 1)
        P, V, A, J = (np.zeros((Ns, 3)) for _ in range(4))
        Rr = np.zeros((Ns, 3, 3))
        W, DW = np.zeros((Ns, 3)), np.zeros((Ns, 3))
        segs = []
        for seg in self._segs:
            kind, k0, n = seg[0], seg[1], seg[2]
            sl = slice(k0, k0 + n)
            if kind == "rest":
                P[sl], Rr[sl] = seg[3], seg[4]
                segs.append(("rest", k0, k0 + n, {}))
                continue
            geom, prof, ori, R_start = seg[3], seg[4], seg[5], seg[6]
            s, sd, sdd, sddd = prof.p[:n], prof.v[:n], prof.a[:n], prof.j[:n]
            g0, g1, g2, g3 = geom.geometry(s)
            P[sl] = g0
            V[sl] = g1 * sd[:, None]
            A[sl] = g2 * (sd ** 2)[:, None] + g1 * sdd[:, None]
            J[sl] = g3 * (sd ** 3)[:, None] + 3 * g2 * (sd * sdd)[:, None] + g1 * sddd[:, None]
            if ori is None:
                Rr[sl] = R_start
            else:
                r0, r1 = ori
                dr = (r1 - r0) / geom.length
                for i in range(n):
                    rpy, rd, rdd = r0 + dr * s[i], dr * sd[i], dr * sdd[i]
                    Rr[k0 + i] = pin.rpy.rpyToMatrix(rpy)
                    Jr = pin.rpy.computeRpyJacobian(rpy, pin.WORLD)
                    W[k0 + i] = Jr @ rd
                    DW[k0 + i] = Jr @ rdd + pin.rpy.computeRpyJacobianTimeDerivative(rpy, rd, pin.WORLD) @ rd
            segs.append(("move", k0, k0 + n, {"length": geom.length, "kind": type(geom).__name__.strip("_").lower(),
                                              "duration": n * self.Ts,
                                              "peak_speed": float(np.max(np.abs(sd)))}))
        P[self._n:], Rr[self._n:] = self._p, self._R
        t = np.arange(m) * self.Ts
        return TcpPath(t, P[:m].copy(), V[:m].copy(), A[:m].copy(), J[:m].copy(), Rr[:m].copy(),
                       W[:m].copy(), DW[:m].copy(), self.Ts, name, segs)


# --------------------------------------------------------------------------------------------
# joint plan + feedforward
# --------------------------------------------------------------------------------------------

FEEDFORWARD = ("none", "gravity", "rnea")


@dataclass
class ArmPlan:
    """Load-side joint plan of a TCP path plus the controller inputs (rows = samples)."""

    path: TcpPath
    q: np.ndarray           # desired load trajectory q_d
    dq: np.ndarray
    ddq: np.ndarray
    dddq: np.ndarray        # jerk, centred difference of ddq
    positions: np.ndarray   # plan positions for the controller: q_d (+ K^-1 tau_x if compensated)
    effort: np.ndarray      # motor-side torque feedforward (N m), added to the controller's F1/F2
    tau_load: np.ndarray    # load-side torque beyond the controller's linear model (N m)
    joint_names: tuple
    Ts: float
    info: dict = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        return self.q.shape[0]


def _friction_static(cfg, v_m):
    """Coulomb + Stribeck part of the static LuGre map at motor velocity v_m (viscous sigma2 v is
    in the controller's nominal motor damping, F7); smooth sign tanh(v / eps) (spec 01 §3.6)."""
    fr = cfg.friction
    g = np.asarray(fr.Fc) + (np.asarray(fr.Fs) - np.asarray(fr.Fc)) * np.exp(-(v_m / np.asarray(fr.vs)) ** 2)
    return g * np.tanh(v_m / cfg.friction_sign_epsilon)


def arm_plan(path: TcpPath, cfg=None, robot=None, q_seed=None, feedforward: str = "gravity",
             friction: bool = False, deflection_compensation: bool = True,
             joint_names: Optional[Sequence[str]] = None, check_limits: bool = True) -> ArmPlan:
    """TcpPath -> ArmPlan (IK, feedforward, deflection compensation).

    feedforward: "none"; "gravity": tau_x = G(q_d); "rnea": the rigid-body model (2.25) minus
    what the controller's linear decoupled feedforward already contains, tau_x = RNEA(q_d, dq_d,
    ddq_d) - Mn ddq_d (Mn = diag M_l(q_h), its nominal inertia). effort = tau_x / N (+ the
    Coulomb/Stribeck friction F(N dq_d) with friction=True). With deflection_compensation the
    plan positions are q_d + K^-1 tau_x (+ r_l F / K), so that the motor reference F1 q_plan
    holds the *load* on q_d although gravity deflects the joints (G/K reaches 2.5 mrad on J5)."""
    from .fanuc import FanucRobot, load_config
    cfg = cfg if cfg is not None else load_config()
    robot = robot if robot is not None else FanucRobot(cfg)
    if feedforward not in FEEDFORWARD:
        raise ValueError(f"feedforward must be one of {FEEDFORWARD}, got {feedforward!r}")
    ik = ArmIK(robot)
    q_seed = cfg.q_home if q_seed is None else q_seed
    sol = ik.trajectory(path, q_seed)
    q, dq, ddq = sol["q"], sol["dq"], sol["ddq"]
    if check_limits:
        bad = check_joint_limits(q, cfg.limits.q_min, cfg.limits.q_max)
        if bad:
            raise IKError(f"path '{path.name}' leaves the joint limits (F14): "
                          + ", ".join(f"J{i} reaches {v:.3f} rad (limit {b:.3f})" for i, v, b in bad))
    N = np.asarray(cfg.drive.N, float)
    K = np.asarray(cfg.drive.KJ, float)
    tau = np.zeros_like(q)
    if feedforward == "gravity":
        for k in range(len(q)):
            tau[k] = robot.G(q[k])
    elif feedforward == "rnea":
        Mn = np.diag(robot.M_l(cfg.nominal_posture))
        for k in range(len(q)):
            tau[k] = robot.rnea(q[k], dq[k], ddq[k]) - Mn * ddq[k]
    effort = tau / N
    defl = tau / K
    if friction and cfg.friction_enabled:
        F = _friction_static(cfg, N * dq)
        effort = effort + F
        defl = defl + np.asarray(cfg.drive.r_l) * F / K
    positions = q + defl if deflection_compensation else q.copy()
    dddq = np.gradient(ddq, path.Ts, axis=0) if len(q) > 2 else np.zeros_like(q)
    names = tuple(joint_names) if joint_names is not None else tuple(cfg.joint_names)
    info = {"ik_residual_max": float(sol["residual"].max()), "sigma_min": float(sol["sigma_min"].min()),
            "feedforward": feedforward, "friction": bool(friction),
            "deflection_compensation": bool(deflection_compensation), "path": path.name}
    return ArmPlan(path, q, dq, ddq, dddq, positions, effort, tau, names, path.Ts, info)


def joint_trajectory_msg(positions, names, Ts: float, t0_ns: int, velocities=None, accelerations=None,
                         effort=None):
    """Plan arrays (Ns, n) -> trajectory_msgs/JointTrajectory, one point per sample, header stamp
    t0 (the controller's plan start), time_from_start = j Ts."""
    from builtin_interfaces.msg import Duration, Time
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    positions = np.asarray(positions, float)
    msg = JointTrajectory(joint_names=list(names))
    msg.header.stamp = Time(sec=int(t0_ns // 1_000_000_000), nanosec=int(t0_ns % 1_000_000_000))
    Ts_ns = int(round(Ts * 1e9))
    cols = [(positions, "positions"), (velocities, "velocities"), (accelerations, "accelerations"), (effort, "effort")]
    cols = [(np.asarray(a, float).tolist(), k) for a, k in cols if a is not None]
    pts = []
    for j in range(positions.shape[0]):
        ns = j * Ts_ns
        p = JointTrajectoryPoint(time_from_start=Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000))
        for rows, k in cols:
            setattr(p, k, rows[j])
        pts.append(p)
    msg.points = pts
    return msg


# --------------------------------------------------------------------------------------------
# the seed's trajectories
# --------------------------------------------------------------------------------------------

# ch. 5 / ch. 9: 1 m/s, 12.5 m/s^2 (seed Section 9.4.3); jerk/snap chosen so that a 0.1 m edge
# attains all four limits (W_v = 0.1 s >= W_a + W_j + W_s = 0.08 + 0.01 + 0.01 s): 0.2 s per edge
CH5_LIMITS = MoveLimits(1.0, 12.5, 1250.0, 125000.0)
# ch. 4 (spec 03 §8.3 defaults: a 3 m/s^2, T_j 0.05 s, T_sigma 0.02 s)
CH4_SQUARE_LIMITS = MoveLimits(0.30, 3.0, 60.0, 3000.0)
CH4_CIRCLE_LIMITS = MoveLimits(0.20, 3.0, 60.0, 3000.0)
CH4_P2P_LIMITS = MoveLimits(0.50, 3.0, 60.0, 3000.0)
# ch. 7 TCP-1 (spec 05 B.10): 800 mm/s, 3000 mm/s^2, jerk 30 m/s^3, snap 600 m/s^4
CH7_LIMITS = MoveLimits(0.80, 3.0, 30.0, 600.0)
HOME_TCP_X = 1.09      # TCP x at q_h with the default payload mount (flange 0.89 m + 0.2 m)


def ch5_square(Ts: float = 0.001, starts: Sequence[float] = (1.5, 2.175, 2.85, 3.65), t_end: float = 5.0,
               x: float = HOME_TCP_X, y=(-0.0865, 0.0135), z=(1.098, 1.198),
               limits: MoveLimits = CH5_LIMITS) -> TcpPath:
    """Spec 04 §11.4: 10 cm x 10 cm square in the world Y-Z plane, fixed (tool-down) orientation,
    1 m/s. Order bottom-right -> up (+Z) -> left (-Y) -> down (-Z) -> right (+Y); edges start at
    `starts` (default: static until 1.5 s, the -Z edge ends at 3.05 s and the +Y edge at 3.85 s, as
    read off Fig. 5.3), rest until t_end. X is not given: held at the home TCP x."""
    if len(starts) != 4:
        raise ValueError("ch5_square: four edge start times are needed")
    c = [(x, y[1], z[0]), (x, y[1], z[1]), (x, y[0], z[1]), (x, y[0], z[0]), (x, y[1], z[0])]
    b = TcpPathBuilder(Ts, c[0])
    for i in range(4):
        b.rest_until(starts[i]).line_to(c[i + 1], limits)
    return b.rest_until(t_end).build(int(round(t_end / Ts)) + 1, name="ch5_square")


def ch4_square(Ts: float = 0.001, center=(1.005, 0.0, 0.635), side: float = 0.16, t_start: float = 1.5,
               t_after: float = 1.0, limits: MoveLimits = CH4_SQUARE_LIMITS) -> TcpPath:
    """Spec 03 §8.4 S2a: X-Z square (side 0.16 m, 0.3 m/s), corners c + (-h,0,-h) -> (+h,0,-h) ->
    (+h,0,+h) -> (-h,0,+h) -> start, edges back to back from 1.5 s, end 1 s after the last edge."""
    c, h = np.asarray(center, float), side / 2
    corners = [c + [-h, 0, -h], c + [h, 0, -h], c + [h, 0, h], c + [-h, 0, h], c + [-h, 0, -h]]
    b = TcpPathBuilder(Ts, corners[0]).rest(t_start)
    for p in corners[1:]:
        b.line_to(p, limits)
    b.rest(t_after)
    return b.build(name="ch4_square")


def ch4_circle(Ts: float = 0.001, center=(1.005, 0.0, 0.635), radius: float = 0.08, t_start: float = 1.5,
               t_after: float = 1.0, limits: MoveLimits = CH4_CIRCLE_LIMITS) -> TcpPath:
    """Spec 03 §8.4 S2b: one counter-clockwise revolution in (x, z), p = c + r [cos phi, 0, sin phi],
    from c + (r, 0, 0), arc length on the 4th-order profile (0.2 m/s, 2.650 s) from 1.5 s."""
    c = np.asarray(center, float)
    b = TcpPathBuilder(Ts, c + [radius, 0, 0]).rest(t_start)
    b.arc(c, (1, 0, 0), (0, 0, 1), 2 * math.pi, limits).rest(t_after)
    return b.build(name="ch4_circle")


def ch4_p2p(Ts: float = 0.001, A=(0.95, 0.0, 1.20), B=(1.00, -0.30, 0.80), rpy_A=(math.pi, 0.0, math.pi),
            rpy_B=(math.pi + 0.25, 0.30, math.pi - 0.30), t_go: float = 2.0, t_back: float = 4.5,
            t_end: float = 7.0, limits: MoveLimits = CH4_P2P_LIMITS) -> TcpPath:
    """Spec 03 §8.4 S1: straight P2P scanning A -> B from 2.0 s (0.5 m/s, 1.242 s) with the flange
    orientation interpolated in RPY (roll, pitch, yaw) A -> B, dwell, B -> A from 4.5 s, rest to 7 s."""
    b = TcpPathBuilder(Ts, A, rpy0=rpy_A).rest_until(t_go).line_to(B, limits, rpy1=rpy_B)
    b.rest_until(t_back).line_to(A, limits, rpy1=rpy_A).rest_until(t_end)
    return b.build(int(round(t_end / Ts)) + 1, name="ch4_p2p")


def ch4_curve(Ts: float = 0.001, x0: float = 1.05, dx: float = -0.25, z0: float = 0.70, dz: float = 0.05,
              y: float = 0.0, tilt: float = 0.3, starts: Sequence[float] = (1.5, 3.0), t_end: float = 5.0,
              limits: MoveLimits = CH4_P2P_LIMITS, R_home=R_TOOL_DOWN) -> TcpPath:
    """Spec 03 §8.4 S3: X-Z curve with an orientation change about world y. Path parameter
    u in [0, 1]: p = (x0 + dx u, y, z0 + dz sin(pi u)), R = R_y(tilt sin(pi u)) R_home. Leg 1
    u: 0 -> 1 from starts[0], leg 2 u: 1 -> 0 from starts[1]; each leg's u follows the 4th-order
    profile over the x travel |dx| (0.5 m/s), rest until t_end. Exact v, a, jerk, w, dw."""
    L = abs(dx)
    prof = fourth_order_move(L, limits.vmax, limits.amax, limits.jmax, limits.smax, Ts)
    Ns = int(round(t_end / Ts)) + 1
    u = np.zeros(Ns)
    du, ddu, dddu = np.zeros(Ns), np.zeros(Ns), np.zeros(Ns)
    segs = []
    n = len(prof) - 1
    for leg, t0 in enumerate(starts):
        k0 = int(round(t0 / Ts))
        if k0 + n > Ns:
            raise ValueError("ch4_curve: a leg runs past t_end")
        sl = slice(k0, k0 + n)
        sg = 1.0 if leg % 2 == 0 else -1.0
        u[sl] = prof.p[:n] / L if sg > 0 else 1.0 - prof.p[:n] / L
        du[sl], ddu[sl], dddu[sl] = sg * prof.v[:n] / L, sg * prof.a[:n] / L, sg * prof.j[:n] / L
        u[k0 + n:] = 1.0 if sg > 0 else 0.0
        segs.append(("move", k0, k0 + n, {"length": L, "kind": "curve", "duration": n * Ts,
                                          "peak_speed": float(np.max(np.abs(prof.v)))}))
    c, sn, pi = np.cos(np.pi * u), np.sin(np.pi * u), np.pi
    P = np.stack([x0 + dx * u, np.full(Ns, float(y)), z0 + dz * sn], axis=1)
    g1 = np.stack([np.full(Ns, dx), np.zeros(Ns), dz * pi * c], axis=1)          # dp/du
    g2 = np.stack([np.zeros(Ns), np.zeros(Ns), -dz * pi ** 2 * sn], axis=1)
    g3 = np.stack([np.zeros(Ns), np.zeros(Ns), -dz * pi ** 3 * c], axis=1)
    V = g1 * du[:, None]
    A = g2 * (du ** 2)[:, None] + g1 * ddu[:, None]
    J = g3 * (du ** 3)[:, None] + 3 * g2 * (du * ddu)[:, None] + g1 * dddu[:, None]
    beta = tilt * sn
    bd = tilt * pi * c * du
    bdd = -tilt * pi ** 2 * sn * du ** 2 + tilt * pi * c * ddu
    cb, sb = np.cos(beta), np.sin(beta)
    Ry = np.zeros((Ns, 3, 3))
    Ry[:, 0, 0], Ry[:, 0, 2], Ry[:, 1, 1], Ry[:, 2, 0], Ry[:, 2, 2] = cb, sb, 1.0, -sb, cb
    R = Ry @ np.asarray(R_home, float)
    W = np.stack([np.zeros(Ns), bd, np.zeros(Ns)], axis=1)
    DW = np.stack([np.zeros(Ns), bdd, np.zeros(Ns)], axis=1)
    return TcpPath(np.arange(Ns) * Ts, P, V, A, J, R, W, DW, Ts, "ch4_curve", segs)


def ch7_tcp1(Ts: float = 0.001, PA=(1.00, 0.05, 1.15), PB=(0.90, -0.25, 0.75), t_go: float = 2.0,
             t_back: float = 3.9, t_end: float = 6.0, limits: MoveLimits = CH7_LIMITS) -> TcpPath:
    """Spec 05 B.10 "TCP-1": tool-down flange; rest at PA, PA -> PB at 2.0 s, PB -> PA at 3.9 s
    (800 mm/s, 3000 mm/s^2, 30 m/s^3, 600 m/s^4: 1.054 s per segment), rest until 6.0 s."""
    b = TcpPathBuilder(Ts, PA).rest_until(t_go).line_to(PB, limits)
    b.rest_until(t_back).line_to(PA, limits).rest_until(t_end)
    return b.build(int(round(t_end / Ts)) + 1, name="ch7_tcp1")


PATHS: dict[str, Callable[..., TcpPath]] = {
    "ch5_square": ch5_square, "ch4_square": ch4_square, "ch4_circle": ch4_circle,
    "ch4_p2p": ch4_p2p, "ch4_curve": ch4_curve, "ch7_tcp1": ch7_tcp1,
}
