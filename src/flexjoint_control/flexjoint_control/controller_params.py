"""The controller node's parameters and plan conversion (ROS-free): every parameter with its
default, range and check (flexjoint_sim.paramspec.Spec), and JointTrajectory -> plan arrays.

controller_node.py declares these on the node; the launch and params files name the same keys.
"""
from __future__ import annotations

import numpy as np
from trajectory_msgs.msg import JointTrajectory

from flexjoint_sim.jointmap import JointMapCache
from flexjoint_sim.model.nominal import ROBOTS, check_scale, parse_scale
from flexjoint_sim.paramspec import Spec

from .baseline import FEEDFORWARD_MODES, PLAN_END_MODES, PLAN_REST_VELOCITY, PlanError
from .disturbance import GATE_MODES, Q_BANDWIDTH_DEFINITIONS, REJECTIONS
from .friction import COMPENSATORS, HYBRID_RULES, MOTOR_STAGES, FrictionConfig


LOAD_SOURCES = ("kkf", "load_estimate", "ground_truth")
GAIN_KEYS = ("kp", "kv", "ki")


def plan_arrays(msg: JointTrajectory, joint_names: list[str], Ts: float):
    """JointTrajectory -> (positions (Ns, n), effort (Ns, n) or None) of the controller's joints,
    picked by name (any order, extra joints); raises PlanError."""
    jm = JointMapCache(joint_names).get(msg.joint_names)
    if not jm.ok:
        raise PlanError(f"plan joint names {list(msg.joint_names)} do not fit controller joints {joint_names}: "
                        f"{jm.problem()}")
    pts = msg.points
    if len(pts) < 5:
        raise PlanError(f"plan has {len(pts)} points; at least 5 are needed")
    for j in (1, len(pts) // 2, len(pts) - 1):
        tfs = pts[j].time_from_start.sec + pts[j].time_from_start.nanosec * 1e-9
        if abs(tfs - j * Ts) > 1e-6:
            raise PlanError(f"plan point {j} at {tfs:.6f} s; one point per control period "
                            f"({Ts * 1e3:.3f} ms) is required")
    try:
        pos = np.array([jm.take(p.positions) for p in pts])
    except ValueError as e:
        raise PlanError(f"plan points have inconsistent position lengths ({e})") from None
    eff = None
    if any(len(p.effort) for p in pts):
        try:
            eff = np.array([jm.take(p.effort) for p in pts])
        except ValueError:
            raise PlanError("plan points have inconsistent effort lengths") from None
    return pos, eff


# ROS parameter name, FrictionConfig field, description (spec 05 A.11 names)
FRICTION_PARAMS = (
    ("beta0", "beta0", "nominal micro-stiffness in the bristle ODE, Eq. (6.4a) (N·m/rad)"),
    ("fc_nominal", "fc_nominal", "F_c in g(v), Eq. (6.4b) (N·m)"),
    ("fs_nominal", "fs_nominal", "F_s in g(v) (N·m)"),
    ("vs_nominal", "vs_nominal", "v_s in g(v) (rad/s, motor side)"),
    ("ffc_level", "ffc_level", "FF-C Coulomb level F_c_hat (N·m), A.5.2"),
    ("sgn_alpha", "sgn_alpha", "smooth-sign sharpness (s/rad), A.11"),
    ("k_init", "k_init", "K_hat(0) = [k0, k1, k2], Eq. (6.5)"),
    ("gamma", "gamma", "adaptation gains [g0, g1, g2, g3, g4], Eq. (6.14)"),
    ("ks", "ks", "sliding-variable gain k_s (1/s), Eq. (6.10)"),
    ("k_bounds", "k_bounds", "projection box [k0_lo, k0_hi, k1_lo, k1_hi, k2_lo, k2_hi], A.11.6"),
    ("adapt_min_ref_speed", "adapt_min_ref_speed", "adaptation gate on |dth_md| (rad/s motor side; 0 = seed law)"),
    ("z_limit_factor", "z_limit_factor", "|z_hat| <= factor·F_s/beta0 (0 = no clamp)"),
    ("friction_limit", "friction_limit", "|F_hat| clamp (N·m; |f_l_hat| <= N times it; 0 = none)"),
    ("gamma_rl", "gamma_rl", "r_l adaptation gain, Eq. (6.24)"),
    ("delta_low", "delta_low", "hybrid band lower edge, Eq. (6.25)"),
    ("delta_high", "delta_high", "hybrid band upper edge"),
    ("hybrid_rule", "hybrid_rule", "refined (A.11.9) | literal (A.7 exactly)"),
    ("motor_stage", "motor_stage", "hybrid motor stage: ff_adaptive | fb_adaptive"),
    ("execution_length_s", "execution_length_s", "length of one repeated execution in the plan (s)"),
    ("injection_filter_hz", "injection_filter_hz", "reference-injection filter (Hz; 0 = unfiltered)"),
    ("injection_ramp_s", "injection_ramp_s", "engagement ramp of the injection (s; 0 = step)"),
)
_FRICTION_CHOICES = {"hybrid_rule": HYBRID_RULES, "motor_stage": MOTOR_STAGES}
_FRICTION_LENGTHS = {"k_init": 3, "gamma": 5, "k_bounds": 6}
_FIXED = " (fixed at start-up: the compensator is built from it)"


def _to_ros(v):
    if isinstance(v, tuple):
        if v and isinstance(v[0], tuple):
            return [float(x) for pair in v for x in pair]
        return [float(x) for x in v]
    return v


def _check_scale(text: str) -> str:
    try:
        check_scale(parse_scale(text))
    except ValueError as e:
        return str(e)
    return ""


def _check_names(names) -> str:
    if not names:
        return "needs at least one joint"
    if len(set(names)) != len(names):
        return f"{list(names)} repeat a name"
    return ""


# the controller's schema; robot-dependent defaults (joint_names, gains, limits) are filled in at
# declaration. Ranges: gains >= 0 (a negative gain turns the feedback loop positive).
SPECS = {s.name: s for s in (
    Spec("robot", "single_joint", "nominal model", choices=ROBOTS, read_only=True),
    Spec("config_file", "", "nominal model YAML (empty: packaged default)", read_only=True),
    Spec("nominal_scale", "", "nominal-model factors, e.g. 'Jl=1.15,kj=0.85' (finite, > 0)", read_only=True,
         check=_check_scale),
    Spec("feedforward", "exact", "exact (Eq. 8.3: F1 = P_mu/P_lu, F2 = 1/P_mu) | ch6 (Eqs. 6.7-6.8, damping neglected)",
         choices=FEEDFORWARD_MODES, read_only=True),
    Spec("friction_compensation", "none", "friction compensator (seed ch. 6)", choices=COMPENSATORS, read_only=True),
    Spec("joint_names", ["joint1"], "controlled joints, picked by name from joint_states (default: the robot's)",
         read_only=True, check=_check_names),
    Spec("kp", 0.0, "position-loop gain for all joints (1/s), Eq. (6.9)/(7.14); unset: gains.<joint>.kp",
         lo=0.0, hi=1e6),
    Spec("kv", 0.0, "velocity-loop gain for all joints (N·m·s/rad); unset: gains.<joint>.kv", lo=0.0, hi=1e6),
    Spec("ki", 0.0, "velocity-loop integral gain for all joints (N·m/rad); unset: gains.<joint>.ki", lo=0.0, hi=1e6),
    Spec("integrator_limit", 1.0, "PI integrator clamp (N·m)", lo=0.0, hi=1e6),
    Spec("torque_limit", 0.0, "command saturation (N·m, motor side; 0: the model YAML's limits, never above them)",
         lo=0.0, hi=1e6),
    Spec("safe_torque", 0.0, "torque commanded on bad, missing or stale input (N·m, finite, |.| <= the torque limit)"),
    Spec("state_timeout_s", 0.01, "time without a valid state -> safe torque (s; sim time under use_sim_time, "
         "else wall time; checked every state_timeout_s/4)", lo=0.001, hi=10.0),
    Spec("realtime_priority", 0, "SCHED_FIFO priority of the node's threads (1-99; 0: normal scheduling; needs "
         "CAP_SYS_NICE, else a warning)", lo=0, hi=99, read_only=True),
    Spec("rate_tolerance", 0.2, "states at a period off the controller's Ts by more than this fraction (faster: "
         "median interval; slower: no interval near Ts in the last 32): plan refused, safe torque", lo=0.01, hi=0.9),
    Spec("plan_end", "ramp", "a plan not ending at rest: ramp (smooth stop over plan_ramp_s) | refuse",
         choices=PLAN_END_MODES),
    Spec("plan_rest_velocity", PLAN_REST_VELOCITY,
         "at-rest tolerance of a plan's last point (rad/s load side; also 10 ms times its acceleration)",
         lo=0.0, hi=1e3),
    Spec("plan_ramp_s", 0.2, "duration of the ramp to rest (s)", lo=0.001, hi=60.0),
    Spec("friction_publish_every", 1, "publish controller/friction_estimate every n-th sample" + _FIXED,
         lo=1, hi=1_000_000, read_only=True),
    Spec("load_angle_source", "kkf", "hybrid theta_l_hat: kkf (KKF-AG in this node on load/imu_*) | load_estimate "
         "(estimator node, asynchronous) | ground_truth (simulation only)", choices=LOAD_SOURCES, read_only=True),
    Spec("kkf_beta", 1.0, "KKF pre-filter factor (spec 02 §4.2)" + _FIXED, lo=0.0, lo_open=True, hi=1e6,
         read_only=True),
    Spec("rl_init", 0.0, "r_l_hat(0) (default 1.0·N), A.8" + _FIXED, read_only=True),
    Spec("rl_bounds", [0.0, 1.0], "r_l_hat clip [lo, hi] (default [0, N])" + _FIXED, length=2, read_only=True),
    *(Spec(pname, _to_ros(getattr(FrictionConfig(), field_)), desc + _FIXED, read_only=True,
           choices=_FRICTION_CHOICES.get(pname, ()), length=_FRICTION_LENGTHS.get(pname))
      for pname, field_, desc in FRICTION_PARAMS),
)}
# seed ch. 7 inner loop (spec 05 B.12.3-B.12.5). Per-joint arrays take 1 value (every joint) or one
# per joint; unset arrays follow the spec's rules (tau_s from K_p, K_s and Gamma matched to the DOB,
# ARC bounds from each plan's feedforward). Fixed at start-up: the loop is built from them.
REJECTION_FIELDS = ("gate", "tau_int", "d_hat", "p")
REJECTION_SPECS = {s.name: s for s in (
    Spec("disturbance_rejection", "none", "motor-side inner loop (seed ch. 7): none | dob (Q-filtered nominal "
         "inverse, B.6) | arc (projection + K_s p, B.7)", choices=REJECTIONS, read_only=True),
    Spec("rejection.tau_s", [0.01], "Q-filter time constants (s); unset: q_bandwidth rule from the start-up K_p"
         + _FIXED, lo=1e-4, hi=10.0, read_only=True),
    Spec("rejection.q_bandwidth_ratio", 1.5, "Q bandwidth / K_p (B.6)" + _FIXED, lo=0.0, lo_open=True, hi=100.0,
         read_only=True),
    Spec("rejection.q_bandwidth_definition", "minus3db", "minus3db (tau_s = 1.6425/(ratio K_p)) | inverse_tau"
         + _FIXED, choices=Q_BANDWIDTH_DEFINITIONS, read_only=True),
    Spec("rejection.damping", 1.0, "ARC K_s rule's damping (B.7)" + _FIXED, lo=0.0, lo_open=True, hi=100.0,
         read_only=True),
    Spec("rejection.ks", [1.0], "ARC robust gain K_s (N·m·s/rad motor side); unset: matched to the DOB, B.7"
         + _FIXED, lo=0.0, lo_open=True, hi=1e6, read_only=True),
    Spec("rejection.gamma", [1.0], "ARC adaptation gain Gamma; unset: J_n/(3 tau_s^2), B.7" + _FIXED,
         lo=0.0, hi=1e12, read_only=True),
    Spec("rejection.d_min", [-1.0], "ARC projection lower bounds (N·m motor side); unset (with d_max): B.7 rule "
         "from each plan's feedforward" + _FIXED, lo=-1e6, hi=1e6, read_only=True),
    Spec("rejection.d_max", [1.0], "ARC projection upper bounds (N·m motor side)" + _FIXED, lo=-1e6, hi=1e6,
         read_only=True),
    Spec("rejection.bound_scale", 1.0, "factor of B.7's bound rule (S7-4a: 0.25)" + _FIXED, lo=0.0, lo_open=True,
         hi=10.0, read_only=True),
    Spec("rejection.gate_v_off", [0.01], "low-speed gate: off below |dq_ld| (rad/s load side, B.12.5; both 0: no "
         "gate)" + _FIXED, lo=0.0, hi=1e3, read_only=True),
    Spec("rejection.gate_v_on", [0.02], "low-speed gate: fully on above (rad/s load side)" + _FIXED, lo=0.0,
         hi=1e3, read_only=True),
    Spec("rejection.gate_mode", "fade", "fade (B.12.5: the loop fades out at stops) | hold (estimate held, x_I "
         "handed over)" + _FIXED, choices=GATE_MODES, read_only=True),
    Spec("rejection.integrator_handover", True, "gate_mode hold: hand x_I to the estimate on engagement" + _FIXED,
         read_only=True),
    Spec("rejection.antiwindup", True, "estimate from the applied torque (DOB) / saturation deficit in I (ARC)"
         + _FIXED, read_only=True),
    Spec("rejection_publish_every", 1, "publish controller/disturbance_estimate every n-th sample" + _FIXED,
         lo=1, hi=1_000_000, read_only=True),
)}
SPECS.update(REJECTION_SPECS)
GAIN_SPECS = {"kp": ("position-loop gain (1/s)", 1e6), "kv": ("velocity-loop gain (N·m·s/rad)", 1e6),
              "ki": ("velocity-loop integral gain (N·m/rad)", 1e6)}


def gain_spec(joint: str, key: str) -> Spec:
    what, hi = GAIN_SPECS[key]
    return Spec(f"gains.{joint}.{key}", 0.0, f"{what} of joint {joint}", lo=0.0, hi=hi)
