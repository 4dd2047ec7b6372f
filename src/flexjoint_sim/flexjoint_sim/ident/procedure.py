"""Which plans identify a robot, per joint, with the defaults of spec 01 §8 (Appendix B).

Single joint (§8.6): the seed's 0.2 N m quadratic chirp 0.5 -> 50 Hz over 50 s (on a 15 rad/s
motor drift, see excitation.py), 15 speeds per direction from 0.5 to 30 rad/s (Fig. B.5 span), then
the sigma_0 ramp and step. FANUC M-16iB (§8.1-§8.5): each joint at its F26 posture, the others held
by their controllers; chirp amplitude by the friction rule below (``chirp_amplitudes``: rule "friction",
the default; "fixed" is the former 10 % of the joint's torque limit); speeds up to the load-scale
0.5 rad/s of Figs. B.3-B.4; gravity pairing (B.10) for J2, J3; sigma_0 only where the joint can
run open loop (J1, J4, J5, J6, §8.5).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .excitation import FANUC_ID_POSTURES, chirp_plan, friction_sweep_plan, log_speeds, sigma0_plan

__all__ = ["RobotSetup", "robot_setup", "POSTURE_RULES", "AMPLITUDE_RULES", "chirp_amplitudes", "DRIFT_RULES",
           "cyclic_joints", "drift_speeds", "frf_plan",
           "sweep_plan", "small_motion_plan",
           "braked_arm_response", "braked_arm_modes", "braked_matrices", "ROBOTS"]

ROBOTS = ("single_joint", "fanuc_m16ib")


@dataclass(frozen=True)
class RobotSetup:
    """What the plans need to know about a robot: names, ratios, limits, postures, gravity."""

    robot: str
    joint_names: tuple
    N: np.ndarray
    torque_limit: np.ndarray
    Ts: float
    encoder_resolution: float          # motor side, rad per count
    postures: dict                     # joint name -> load-side posture (n,)
    gravity_joints: tuple              # joints whose motion gravity acts on (B.8-B.10 pairing)
    open_loop_joints: tuple            # joints the sigma_0 tests may run open loop on
    chirp_amplitude: np.ndarray        # N m per joint
    bias_load_speed: np.ndarray        # rad/s (load side) of the drift under the chirp
    travel: float | None               # load rad between drift reversals (None: no reversal)
    speed_range_motor: np.ndarray      # (n, 2) motor rad/s
    hold_torque: object = None         # q -> (n,) gravity hold torque for the plan effort, or None
    q_limits: np.ndarray | None = None  # (n, 2) load rad, for placing the drift of the chirp plan
    posture_rule: str = "f26"          # spec 01 §8.1: "f26" defaults or "search"
    posture_search: dict = field(default_factory=dict)   # joint -> posture.PostureSearch (rule "search")
    frf_postures: dict | None = None   # the chirp's posture per joint where it is not ``postures`` (searched)
    cyclic: np.ndarray | None = None   # (n,) bool: the joint's own angle does not enter M(q) (cyclic_joints)
    drift_rule: str = "fixed"          # DRIFT_RULES: how bias_load_speed was chosen

    def frf_posture(self, joint: str) -> np.ndarray:
        """Where the joint's chirp runs: the searched posture (rule "search"), else ``postures``."""
        return (self.frf_postures or {}).get(joint, self.postures[joint])

    def index(self, joint: str) -> int:
        try:
            return list(self.joint_names).index(joint)
        except ValueError:
            raise ValueError(f"joint {joint!r} is not one of {list(self.joint_names)}") from None


POSTURE_RULES = ("f26", "search")

# Chirp amplitude of the FANUC plan per joint (docs/ident.md, "Excitation amplitude rule"). Fixed
# from quantities known before any run (the robot YAML's F_s and torque limits, the plant's damping
# ratio), before the reproduction that uses it:
#   A_i = min(max(4 F_s,i / (pi EPS), FLOOR tau_max,i), CAP tau_max,i)
# Argument: the non-viscous part of the motor friction is bounded by F_s (the Stribeck peak; the
# viscous sigma_2 v is the fit's d_m), so its first harmonic at any frequency is at most 4 F_s / pi
# (a relay of level F_s, the describing-function bound). The FRF's relative error from it is then at
# most s = 4 F_s / (pi A) at every frequency, and a relative error s whose phase turns with the
# mode's (1/(zeta w) at the peak) moves a peak or notch of damping ratio zeta by at most ~ s zeta.
# With the plant's zeta = 0.05 (Proposed F6) and one third of issue 20's 3 % for friction (1 %; the
# rest for the Welch resolution, the fit and the coupling), s <= 0.01 / 0.05 = 0.2 = EPS. FLOOR keeps
# the former plan's 10 % where friction asks for less (quantisation and noise set that one); CAP
# leaves half the limit to the gravity hold and the holding controller (require_unclipped refuses a
# run that reaches the limit anyway). "fixed" is the former FLOOR tau_max on every joint.
AMPLITUDE_RULES = ("friction", "fixed")
AMPLITUDE_EPS = 0.2
AMPLITUDE_FLOOR = 0.1
AMPLITUDE_CAP = 0.5

# Drift under the FANUC chirp (docs/ident.md, "Drift rule"), fixed before the run that uses it. The
# chirp rides on a constant motor drift so that LuGre friction acts as its sliding value (Coulomb
# offset plus viscous slope) instead of the Stribeck curve's steep part and the bristles' stiffness.
# The former plan drifts at 0.04 rad/s at the load on every joint; on J1 that is 6 rad/s at the
# motor against Table B.1's v_s = 14 rad/s, inside the Stribeck region. Rule "stribeck":
#   v_i = max(DRIFT_LOAD_SPEED N_i, DRIFT_STRIBECK_K v_s,i)   for a joint whose angle does not enter M(q)
#   v_i = DRIFT_LOAD_SPEED N_i                                  otherwise (unchanged)
# K = 3 puts the Stribeck term (F_s - F_c) exp(-(v/v_s)^2) at exp(-9) ~ 1e-4 of its peak at the drift,
# and leaves the chirp's velocity swing (not known before the run) one v_s before the term reaches
# 2 % (exp(-4)). Only a cyclic joint may drift faster: M(q) does not depend on its angle (the first
# joint of any serial chain), so its chirp sees the same arm wherever it is, and it reverses only at
# its limits (DRIFT_MARGIN from each). Any other joint's modes change with its own angle, which is why
# a searched posture bounds its drift to posture.SPAN, and at 0.04 rad/s the SPAN legs hold the
# Welch windows the analysis needs; a faster drift there would shorten them. "fixed" is the former
# plan on every joint.
DRIFT_RULES = ("stribeck", "fixed")
DRIFT_LOAD_SPEED = 0.04           # rad/s at the load: the former drift of every joint
DRIFT_STRIBECK_K = 3.0
DRIFT_MARGIN = 0.05               # load rad kept from each joint limit by a cyclic joint's drift


def cyclic_joints(M_of_q, q_limits, G_of_q=None, samples: int = 3, seed: int = 0) -> np.ndarray:
    """(n,) bool: joints whose own angle enters neither the inertia matrix M(q) nor, if given, the
    gravity torque G(q), checked numerically (each joint moved alone to a random angle at
    ``samples`` random postures inside ``q_limits``; each entry of M to 1e-9 of sqrt(M_ii M_jj))."""
    lim = np.asarray(q_limits, float)
    n = lim.shape[0]
    rng = np.random.default_rng(seed)
    out = np.ones(n, bool)
    for _ in range(samples):
        q = rng.uniform(lim[:, 0], lim[:, 1])
        M = np.asarray(M_of_q(q))
        d = np.sqrt(np.abs(np.diag(M)))
        tol_M = 1e-9 * np.outer(d, d)
        G = None if G_of_q is None else np.asarray(G_of_q(q))
        for i in range(n):
            q2 = q.copy()
            q2[i] = rng.uniform(lim[i, 0], lim[i, 1])
            same = bool(np.all(np.abs(np.asarray(M_of_q(q2)) - M) <= tol_M))
            if G is not None:
                same &= bool(np.allclose(G_of_q(q2), G, rtol=0.0, atol=1e-9 * (np.abs(G).max() + 1.0)))
            out[i] &= same
    return out


def drift_speeds(N, vs, cyclic, rule: str = "stribeck") -> np.ndarray:
    """The chirp's drift per joint (rad/s at the load) by ``rule`` (DRIFT_RULES, see above)."""
    N = np.asarray(N, float)
    base = np.full(N.size, DRIFT_LOAD_SPEED)
    if rule == "fixed":
        return base
    if rule != "stribeck":
        raise ValueError(f"drift rule must be one of {DRIFT_RULES}, got {rule!r}")
    fast = np.maximum(base, DRIFT_STRIBECK_K * np.asarray(vs, float) / N)
    return np.where(np.asarray(cyclic, bool), fast, base)


def chirp_amplitudes(Fs, torque_limit, rule: str = "friction") -> np.ndarray:
    """The chirp amplitude (N m, motor side) per joint by ``rule`` (AMPLITUDE_RULES, see above)."""
    lim = np.asarray(torque_limit, float)
    if rule == "fixed":
        return AMPLITUDE_FLOOR * lim
    if rule != "friction":
        raise ValueError(f"amplitude rule must be one of {AMPLITUDE_RULES}, got {rule!r}")
    need = 4.0 * np.asarray(Fs, float) / (np.pi * AMPLITUDE_EPS)
    return np.minimum(np.maximum(need, AMPLITUDE_FLOOR * lim), AMPLITUDE_CAP * lim)


def robot_setup(robot: str, config_file=None, posture: str = "f26", joints=None,
                amplitude_rule: str = "friction", drift_rule: str = "stribeck") -> RobotSetup:
    """Defaults for a robot from its YAML (the one parameter source).

    ``posture`` (FANUC): "f26", the default postures of spec 01 §6.6 F26; or "search", the chirp's
    posture by the §8.1 rule searched on the braked arm model (posture.search_posture) for
    ``joints`` (default all), with the drift reversing every posture.SPAN so that the joint stays
    where the coupling was scored. The friction and sigma_0 plans keep F26 (gravity-free for J1, J4,
    J5, J6 as §8.1 requires; the search does not ask for that). A searched posture that does not
    meet the coupling bound is still used (the best found) and ``posture_search`` says so.
    ``amplitude_rule`` (FANUC): the chirp amplitude per joint, chirp_amplitudes (the single joint
    keeps the seed's 0.2 N m, spec 01 §8.6). ``drift_rule`` (FANUC): the drift under the chirp per
    joint, drift_speeds (the single joint keeps its 15 rad/s motor drift, excitation.py)."""
    if posture not in POSTURE_RULES:
        raise ValueError(f"posture must be one of {POSTURE_RULES}, got {posture!r}")
    if amplitude_rule not in AMPLITUDE_RULES:
        raise ValueError(f"amplitude rule must be one of {AMPLITUDE_RULES}, got {amplitude_rule!r}")
    if drift_rule not in DRIFT_RULES:
        raise ValueError(f"drift rule must be one of {DRIFT_RULES}, got {drift_rule!r}")
    if robot == "single_joint":
        if posture != "f26":
            raise ValueError(f"posture {posture!r}: only the FANUC arm has postures to choose")
        from ..params import load_single_joint_config
        cfg = load_single_joint_config(config_file)
        p = cfg.plant
        return RobotSetup("single_joint", ("joint1",), np.array([p.N]), np.array([p.torque_limit]), cfg.Ts,
                          2 * np.pi / cfg.sensors.motor_counts_per_rev, {"joint1": np.zeros(1)}, (), ("joint1",),
                          np.array([0.2]), np.array([15.0 / p.N]), None, np.array([[0.5, 30.0]]))
    if robot == "fanuc_m16ib":
        from ..fanuc import FanucRobot, load_config
        cfg = load_config(config_file)
        names = tuple(cfg.joint_names)
        if len(names) != 6:
            raise ValueError(f"the FANUC identification postures (F26) are for 6 joints, the config has {len(names)}")
        N = np.array(cfg.drive.N, float)
        lim = np.array(cfg.limits.tau_max, float)
        rob = FanucRobot(cfg)
        postures = {n: np.array(FANUC_ID_POSTURES[f"joint{i + 1}"]) for i, n in enumerate(names)}
        hold = lambda q: rob.G(q) / N          # noqa: E731  gravity feedforward G(q)/N (spec 01 §5.2)
        v_max = 0.5 * N                        # load-scale 0.5 rad/s (Figs. B.3-B.4)
        travel, searched = None, {}
        if posture == "search":
            from .posture import SPAN, BrakedArm, search_posture
            arm = BrakedArm(config_file)
            for j in joints or names:
                searched[j] = search_posture(j, arm=arm)
            travel = SPAN
        q_lim = np.column_stack([cfg.limits.q_min, cfg.limits.q_max])
        cyclic = cyclic_joints(rob.M_l, q_lim, rob.G)
        vs = np.asarray(cfg.friction.vs, float)
        return RobotSetup("fanuc_m16ib", names, N, lim, float(cfg.sim.dt), cfg.sensors.encoder.resolution, postures,
                          (names[1], names[2]), (names[0], names[3], names[4], names[5]),
                          chirp_amplitudes(np.asarray(cfg.friction.Fs, float) * cfg.friction_enabled, lim,
                                           amplitude_rule),
                          drift_speeds(N, vs, cyclic, drift_rule), travel, np.column_stack([v_max / 25.0, v_max]),
                          hold, q_lim, posture, searched, {j: s.posture for j, s in searched.items()} or None,
                          cyclic, drift_rule)
    raise ValueError(f"robot must be one of {ROBOTS}, got {robot!r}")


def frf_plan(rs: RobotSetup, joint: str, **kw):
    """Chirp about the joint's posture (spec 01 §8.2(a), §8.3); keyword overrides go to chirp_plan."""
    i = rs.index(joint)
    q_frf = rs.frf_posture(joint)
    args = dict(amplitude=float(rs.chirp_amplitude[i]), bias_velocity=float(rs.bias_load_speed[i] * rs.N[i]),
                travel=rs.travel, hold_torque=rs.hold_torque)
    cyc = (rs.drift_rule == "stribeck" and rs.cyclic is not None and bool(rs.cyclic[i])
           and rs.q_limits is not None and "travel" not in kw)
    if cyc:
        # a cyclic joint (drift rule above): the posture bounds nothing, the limits bound the drift
        lo, hi = rs.q_limits[i] + np.array([DRIFT_MARGIN, -DRIFT_MARGIN])
        v = abs(kw.get("bias_velocity", args["bias_velocity"])) / rs.N[i]
        if v * (kw.get("duration", 50.0) + 3.0) > hi - lo:       # one way does not fit: reverse at the limits
            args["travel"] = float(hi - lo)
        else:
            args["travel"] = None
    args.update(kw)
    if cyc and args["travel"] is not None:
        # the ramps before the first leg and at each reversal add to the legs: shrink the travel by
        # the plan's own overshoot (legs are whole samples, so a residue below a sample's travel can
        # stall this: from the sixth pass on, shrink by one sample's travel more), then centre its
        # excursion in the limits unless the caller placed it
        for k in range(12):
            p = chirp_plan(joint, rs.joint_names, q_frf, float(rs.N[i]), rs.Ts, **dict(args, start_offset=0.0))
            a, b = p.info["travel_load_rad"]
            excess = (b - a) - (hi - lo)
            if excess <= 1e-9:
                break
            args["travel"] = float(args["travel"] - excess - (v * rs.Ts if k >= 5 else 0.0))
        else:
            raise ValueError(f"{joint}: the drift of {v:.3g} rad/s does not fit its limits {rs.q_limits[i]}")
        if "start_offset" not in kw:
            args["start_offset"] = float(0.5 * (lo + hi) - 0.5 * (a + b) - q_frf[i])
        return chirp_plan(joint, rs.joint_names, q_frf, float(rs.N[i]), rs.Ts, **args)
    if args.get("bias_velocity") and args.get("travel") is None and rs.q_limits is not None:
        # one-way drift over the whole run, centred on the posture, shifted inside the joint limits
        span = abs(args["bias_velocity"]) / rs.N[i] * (args.get("duration", 50.0) + 3.0)
        q = q_frf[i]
        lo, hi = rs.q_limits[i] + np.array([0.05, -0.05])
        start = float(np.clip(q - span / 2, lo, max(hi - span, lo)))
        args.setdefault("start_offset", start - q)
    return chirp_plan(joint, rs.joint_names, q_frf, float(rs.N[i]), rs.Ts, **args)


def sweep_plan(rs: RobotSetup, joint: str, count: int = 15, speeds=None, **kw):
    """Constant-velocity legs both ways (spec 01 §8.4), ``count`` log-spaced speeds by default."""
    i = rs.index(joint)
    if speeds is None:
        speeds = log_speeds(*rs.speed_range_motor[i], count)
    return friction_sweep_plan(joint, rs.joint_names, rs.postures[joint], float(rs.N[i]), speeds, rs.Ts,
                               gravity=joint in rs.gravity_joints, hold_torque=rs.hold_torque, **kw)


def small_motion_plan(rs: RobotSetup, joint: str, Fs: float, **kw):
    """Open-loop ramp and step below breakaway (spec 01 §8.5); refuses joints that cannot run open loop."""
    if joint not in rs.open_loop_joints:
        raise ValueError(f"{joint}: sigma_0 needs an open-loop run, which gravity forbids on this joint "
                         f"(spec 01 §8.5: only {list(rs.open_loop_joints)})")
    i = rs.index(joint)
    return sigma0_plan(joint, rs.joint_names, rs.postures[joint], float(rs.N[i]), Fs, rs.Ts,
                       hold_torque=rs.hold_torque, **kw)


def with_overrides(rs: RobotSetup, **kw) -> RobotSetup:
    return replace(rs, **kw)


def _braked_arm_matrices(config_file, joint: str, posture=None, damped: bool = True):
    """(M, D, K, B, N_i) of the linearised braked arm, coordinates [q_l (n), th_i] (see below)."""
    from ..fanuc import FanucRobot, load_config
    cfg = load_config(config_file)
    i = list(cfg.joint_names).index(joint)
    q = FANUC_ID_POSTURES[f"joint{i + 1}"] if posture is None else posture
    return braked_matrices(cfg, FanucRobot(cfg), i, q, damped)


def braked_matrices(cfg, rob, i: int, q, damped: bool = True):
    """_braked_arm_matrices for a loaded config and its FanucRobot (joint by index): a posture search
    evaluates many postures without reloading the YAML."""
    q = np.asarray(q, float)
    n = len(cfg.joint_names)
    N, Jm, KJ, DJ, Dm, Dl = (np.asarray(getattr(cfg.drive, k), float) for k in ("N", "Mm", "KJ", "DJ", "Dm", "Dl"))
    if not damped:
        DJ, Dm, Dl = np.zeros(n), np.zeros(n), np.zeros(n)
    Kg = np.zeros((n, n))
    h = 1e-6
    for k in range(n):
        dq = np.zeros(n)
        dq[k] = h
        Kg[:, k] = (rob.G(q + dq) - rob.G(q - dq)) / (2 * h)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = rob.M_l(q)
    M[n, n] = N[i] ** 2 * Jm[i]
    K = np.zeros((n + 1, n + 1))
    D = np.zeros((n + 1, n + 1))
    for A, v, extra_l, extra_m in ((K, KJ, Kg, 0.0), (D, DJ, np.diag(Dl), N[i] ** 2 * Dm[i])):
        A[:n, :n] = np.diag(v) + extra_l
        A[i, n] = A[n, i] = -v[i]
        A[n, n] = v[i] + extra_m
    B = np.zeros(n + 1)
    B[n] = N[i]
    return M, D, K, B, float(N[i])


def braked_arm_modes(config_file, joint: str, posture=None) -> tuple[np.ndarray, np.ndarray]:
    """Undamped (zeros, poles) in Hz of the braked arm's response of ``joint``: the modes with its
    motor locked as well (anti-resonances) and free (resonances), without the rigid-body 0 and
    without the modes the joint does not move (a zero and a pole at one frequency cancel)."""
    import scipy.linalg as sl
    M, _, K, _, _ = _braked_arm_matrices(config_file, joint, posture, damped=False)
    n = M.shape[0] - 1
    zeros = np.sqrt(np.abs(sl.eigh(K[:n, :n], M[:n, :n], eigvals_only=True))) / (2 * np.pi)
    poles = np.sqrt(np.abs(sl.eigh(K, M, eigvals_only=True))) / (2 * np.pi)
    poles = poles[poles > 1e-3 * poles.max()]
    near = np.abs(zeros[:, None] - poles[None, :]) <= 1e-6 * poles[None, :]
    return zeros[~near.any(axis=1)], poles[~near.any(axis=0)]


def braked_arm_response(config_file, joint: str, f_hz, posture=None, damped: bool = True) -> np.ndarray:
    """The arm's own torque -> motor velocity response of one joint at its §8.1 posture, the other
    motors braked: the reference an identified FANUC joint is checked against.

    Linearised at the posture: loads M_l(q) q_l'' + D_J (q_l' - th') + K_J (q_l - th) + K_g q_l = 0
    with K_g = dG/dq, th the load-scale motor angles (zero for braked motors), and for the excited
    motor N^2 J_m th'' + N^2 d_m th' + d_j (th' - q_li') + k_j (th - q_li) = N u. Unlike (2.11) with
    [M_l(q)]_ii it keeps the coupling to the other links, which the two-inertia model of (2.13) drops
    (spec 01 §8.1: the posture is chosen to make it small; §8.2 outputs: J_l is cross-checked).
    """
    M, D, K, B, Ni = _braked_arm_matrices(config_file, joint, posture, damped)
    n = M.shape[0] - 1
    w = 2 * np.pi * np.asarray(f_hz, float)
    out = np.empty(w.size, complex)
    for k, wk in enumerate(w):
        x = np.linalg.solve(K - wk ** 2 * M + 1j * wk * D, B)
        out[k] = 1j * wk * Ni * x[n]             # motor-side velocity per N m
    return out
