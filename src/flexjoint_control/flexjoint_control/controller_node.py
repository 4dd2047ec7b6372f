"""Controller node: the seed's F1/F2 + motor-side P-PI tracking controller with optional adaptive
friction compensation (spec 05 Part A, seed ch. 6).

Thin ROS shell around flexjoint_control.baseline (+ friction). Input: motor joint_states (load-side
scale), a load-side plan (trajectory_msgs/JointTrajectory, one point per control period, optional
per-point effort = torque feedforward). Output: effort_command answering each state sample with
the same stamp. Bad or stale input -> safe torque and a diagnostic; a bad plan is rejected and
the previous one kept.

friction_compensation (none | ff_coulomb | fb_adaptive | ff_adaptive | hybrid) selects the
compensator; its estimates go out on controller/friction_estimate. The hybrid's load-angle
estimate comes, by default, from a KKF-AG run inside this node on the load IMU topics (after the
command of the sample is sent, off the plant <-> controller path; see docs/friction.md).
"""
from __future__ import annotations

import hashlib
import math
import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.rosutil import (qos_recorded, Diagnostics, declare, ns_from_stamp, qos_latched, qos_stream,
                                   stamp_from_ns, run_node, wall_timer)

from .baseline import BaselineController, PIDGains, PlanError
from .friction import COMPENSATORS, SNAPSHOT_FIELDS, FrictionConfig
from .nominal import nominal_for_robot

LOAD_SOURCES = ("kkf", "load_estimate", "ground_truth")


def parse_scale(text: str) -> dict[str, float]:
    """'Jl=1.15, kj=0.85' -> {'Jl': 1.15, 'kj': 0.85} (nominal-model perturbation factors)."""
    out = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, _, val = part.partition("=")
        if not _:
            raise ValueError(f"nominal_scale entry '{part}' is not key=value")
        out[key.strip()] = float(val)
    return out


def plan_arrays(msg: JointTrajectory, joint_names: list[str], Ts: float):
    """JointTrajectory -> (positions (Ns, n), effort (Ns, n) or None); raises PlanError."""
    if list(msg.joint_names) != joint_names:
        raise PlanError(f"plan joint names {list(msg.joint_names)} != controller joints {joint_names}")
    pts = msg.points
    n = len(joint_names)
    if len(pts) < 5:
        raise PlanError(f"plan has {len(pts)} points; at least 5 are needed")
    for j in (1, len(pts) // 2, len(pts) - 1):
        tfs = pts[j].time_from_start.sec + pts[j].time_from_start.nanosec * 1e-9
        if abs(tfs - j * Ts) > 1e-6:
            raise PlanError(f"plan point {j} at {tfs:.6f} s; one point per control period "
                            f"({Ts * 1e3:.3f} ms) is required")
    try:
        pos = np.array([p.positions for p in pts], dtype=float)
    except ValueError as e:
        raise PlanError(f"plan points have inconsistent position lengths ({e})") from None
    if pos.shape != (len(pts), n):
        raise PlanError(f"plan positions have shape {pos.shape}, expected ({len(pts)}, {n})")
    eff = None
    if any(len(p.effort) for p in pts):
        try:
            eff = np.array([p.effort for p in pts], dtype=float)
        except ValueError:
            raise PlanError("plan points have inconsistent effort lengths") from None
        if eff.shape != pos.shape:
            raise PlanError(f"plan effort has shape {eff.shape}, expected {pos.shape}")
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


def _to_ros(v):
    if isinstance(v, tuple):
        if v and isinstance(v[0], tuple):
            return [float(x) for pair in v for x in pair]
        return [float(x) for x in v]
    return v


def friction_config_from_params(node, compensation: str, N: float) -> FrictionConfig:
    d = FrictionConfig()
    kw = {"compensation": compensation}
    for pname, field_, desc in FRICTION_PARAMS:
        v = declare(node, pname, _to_ros(getattr(d, field_)), desc)
        if field_ == "k_bounds":
            v = list(v)
            if len(v) != 6:
                raise ValueError("k_bounds needs 6 numbers [k0_lo, k0_hi, k1_lo, k1_hi, k2_lo, k2_hi]")
            v = tuple((float(v[2 * i]), float(v[2 * i + 1])) for i in range(3))
        elif isinstance(v, (list, tuple)):
            v = tuple(float(x) for x in v)
        kw[field_] = v
    kw["rl_init"] = float(declare(node, "rl_init", 1.0 * N, "r_l_hat(0) (default 1.0·N), A.8"))
    rb = list(declare(node, "rl_bounds", [0.0, float(N)], "r_l_hat clip [lo, hi] (default [0, N])"))
    if len(rb) != 2:
        raise ValueError("rl_bounds needs 2 numbers")
    kw["rl_bounds"] = (float(rb[0]), float(rb[1]))
    return FrictionConfig(**kw)


def _gain(name, scalar, per_joint, default, n):
    """Per-joint array > scalar > the robot's default gains (nominal_for_robot)."""
    if len(per_joint) and not all(np.isnan(per_joint)):
        if len(per_joint) != n or not all(np.isfinite(per_joint)):
            raise ValueError(f"{name}_joints must hold {n} finite values, got {per_joint}")
        return np.asarray(per_joint, float)
    if np.isfinite(scalar):
        return float(scalar)
    return default


class ControllerNode(Node):
    def __init__(self):
        super().__init__("controller")
        robot = declare(self, "robot", "single_joint", "nominal model: single_joint | fanuc_m16ib")
        config_file = declare(self, "config_file", "", "nominal model YAML (empty: packaged default)")
        scale = parse_scale(declare(self, "nominal_scale", "", "nominal-model factors, e.g. 'Jl=1.15,kj=0.85'"))
        nan = float("nan")
        gain_params = {k: (declare(self, k, nan, f"{what}; all joints (NaN: the robot's default)"),
                           list(declare(self, f"{k}_joints", [nan], f"{what} per joint (overrides {k})")))
                       for k, what in (("kp", "position-loop gain (1/s), Eq. (6.9)/(7.14)"),
                                       ("kv", "velocity-loop gain (N·m·s/rad)"),
                                       ("ki", "velocity-loop integral gain (N·m/rad)"))}
        integrator_limit = declare(self, "integrator_limit", 1.0, "PI integrator clamp (N·m)")
        torque_limit = declare(self, "torque_limit", 0.0,
                               "command saturation (N·m, motor side; 0: the model YAML's limits)")
        ff = declare(self, "feedforward", "exact",
                     "exact (Eq. 8.3: F1 = P_mu/P_lu, F2 = 1/P_mu) | ch6 (Eqs. 6.7-6.8, damping neglected)")
        self.state_timeout = declare(self, "state_timeout_s", 0.1, "wall time without valid state -> safe torque")
        self.safe_value = float(declare(self, "safe_torque", 0.0, "torque commanded on bad/stale input"))
        comp = declare(self, "friction_compensation", "none",
                       "none | ff_coulomb | fb_adaptive | ff_adaptive | hybrid (seed ch. 6)")
        if comp not in COMPENSATORS:
            raise ValueError(f"friction_compensation must be one of {COMPENSATORS}, got {comp!r}")

        rn = nominal_for_robot(robot, config_file or None, scale)
        self.joint_names = list(declare(self, "joint_names", list(rn.joint_names), "controlled joints"))
        self.Ts = rn.Ts
        self.Ts_ns = int(round(self.Ts * 1e9))
        nom = rn.nominal
        if nom.n != len(self.joint_names):
            raise ValueError(f"{len(self.joint_names)} joint names for a {nom.n}-joint model")
        torque_limit = torque_limit if torque_limit > 0 else rn.torque_limit
        gains = PIDGains(**{k: _gain(k, scalar, per_joint, getattr(rn.gains, k), nom.n)
                            for k, (scalar, per_joint) in gain_params.items()}, integrator_limit=integrator_limit)
        self.N = nom.N
        fcfg = friction_config_from_params(self, comp, float(nom.N[0])) if comp != "none" else None
        self.ctrl = BaselineController(nom, gains, self.Ts, torque_limit, ff, fcfg)
        self.comp = comp
        self.hybrid = comp == "hybrid"
        self.plan_t0_ns: int | None = None
        self.plan_id = ""
        self.plan_started = False
        self.last_state_wall = None
        self.last_stamp_ns = 0
        self.last_j = -1
        self.stale = False

        self.pub_cmd = self.create_publisher(JointState, ifc.COMMAND, qos_recorded())
        self.pub_ref = self.create_publisher(JointState, ifc.CONTROLLER_REFERENCE, qos_recorded())
        self.create_subscription(JointState, ifc.JOINT_STATES, self.on_state, qos_stream(100))
        self.create_subscription(JointTrajectory, ifc.PLAN, self.on_plan, qos_latched())
        self.diag = Diagnostics(self)
        self.diag.set("ok", "waiting for plan", state="hold", plan_t0_ns="", plan_points=0, plan_id="",
                      friction_compensation=comp)
        self._init_friction_io(config_file)
        wall_timer(self, 0.02, self.on_watchdog)
        wall_timer(self, 1.0, self.diag.publish)
        self.get_logger().info(f"controller ready: joints={self.joint_names}, feedforward={ff}, "
                               f"kp={gains.kp} kv={gains.kv} ki={gains.ki}, nominal scale={scale or 'none'}, "
                               f"friction_compensation={comp}"
                               + (f" (load angle from {self.load_source})" if self.hybrid else ""))

    # -- friction compensation I/O ---------------------------------------------------------
    def _init_friction_io(self, config_file: str):
        self.pub_fric = None
        self.load_source = ""
        if self.comp == "none":
            return
        self.fric_every = max(1, int(declare(self, "friction_publish_every", 1,
                                             "publish controller/friction_estimate every n-th sample")))
        self.pub_fric = self.create_publisher(JointState, ifc.FRICTION_ESTIMATE, qos_recorded())
        self.m_fric = JointState(name=[f"{jn}/{f}" for jn in self.joint_names for f in SNAPSHOT_FIELDS])
        if not self.hybrid:
            return
        self.load_source = declare(self, "load_angle_source", "kkf",
                                   "hybrid theta_l_hat: kkf (KKF-AG in this node on load/imu_*) | "
                                   "load_estimate (estimator node, asynchronous) | ground_truth (simulation only)")
        if self.load_source not in LOAD_SOURCES:
            raise ValueError(f"load_angle_source must be one of {LOAD_SOURCES}, got {self.load_source!r}")
        if len(self.joint_names) != 1:
            raise ValueError("the hybrid compensator's load-angle input is single-joint (seed ch. 6)")
        self.pending: dict[int, dict] = {}
        self.last_load_ns = -1
        q = qos_stream()
        if self.load_source == "kkf":
            from flexjoint_sim.params import load_single_joint_config

            from .load_observer import LoadAngleObserver
            cfg = load_single_joint_config(config_file or None)
            self.N_enc = cfg.plant.N        # the estimator node's conversion (plant gear ratio)
            self.obs = LoadAngleObserver(cfg.plant.N, cfg.sensors.R_a, cfg.Ts,
                                         float(declare(self, "kkf_beta", 1.0, "KKF pre-filter factor (spec 02 §4.2)")))
            self.create_subscription(Imu, ifc.LOAD_IMU_1, lambda m: self.on_load_part(
                "imu1", ns_from_stamp(m.header.stamp),
                (float(m.angular_velocity.z), float(m.linear_acceleration.x))), q)
            self.create_subscription(Imu, ifc.LOAD_IMU_2, lambda m: self.on_load_part(
                "imu2", ns_from_stamp(m.header.stamp), float(m.linear_acceleration.x)), q)
        else:
            topic = ifc.LOAD_ESTIMATE if self.load_source == "load_estimate" else ifc.GROUND_TRUTH
            self.create_subscription(JointState, topic, self.on_load_angle, q)
        self.load_updates = 0

    def _j_of(self, t_ns: int) -> int | None:
        if self.plan_t0_ns is None or t_ns < self.plan_t0_ns or not self.plan_started:
            return None
        return int(round((t_ns - self.plan_t0_ns) / self.Ts_ns))

    def _apply_load(self, t_ns: int, theta_l_hat: float):
        j = self._j_of(t_ns)
        if j is None:
            return
        if self.load_source == "kkf" and j < self.last_j:
            self.diag.problem("load_update_late", f"load sample {j} processed after state sample {self.last_j}")
        if self.ctrl.load_update(j, theta_l_hat):
            self.load_updates += 1

    def on_load_angle(self, msg: JointState):
        """load_estimate / ground_truth: applied to its own sample whenever it arrives."""
        if len(msg.position) != 1 or not math.isfinite(msg.position[0]):
            self.diag.problem("bad_load_angle", f"{self.load_source} sample without one finite position: ignored")
            return
        self._apply_load(ns_from_stamp(msg.header.stamp), float(msg.position[0]))

    def on_load_part(self, kind: str, t: int, vals):
        """Pair joint_states / imu_1 / imu_2 by stamp, then one KKF-AG step and the r_l law."""
        if t <= self.last_load_ns:
            if t < self.last_load_ns - 500_000_000:        # restart: the plant went back in time
                self.obs.reset()
                self.pending.clear()
                self.last_load_ns = -1
            else:
                return
        p = self.pending.setdefault(t, {})
        p[kind] = vals
        if len(p) == 3:
            del self.pending[t]
            self._kkf_sample(t, p)
        if len(self.pending) > 200:                        # a stream stopped: drop the oldest
            old = min(self.pending)
            del self.pending[old]
            self.diag.problem("load_sample_incomplete", f"load sample at {old * 1e-9:.3f} s incomplete: skipped")

    def _kkf_sample(self, t: int, p: dict):
        for old in [s for s in self.pending if s < t]:      # older incomplete samples can no longer be used
            del self.pending[old]
            self.diag.problem("load_sample_incomplete", f"load sample at {old * 1e-9:.3f} s incomplete: skipped")
        self.last_load_ns = t
        if self.plan_started and self.plan_t0_ns is not None and t < self.plan_t0_ns:
            return                                          # belongs to before the current plan
        gyro, a1 = p["imu1"]
        try:
            th_l = self.obs.sample(p["js"] * self.N_enc, a1, p["imu2"], gyro)
        except ValueError as e:
            self.diag.problem("bad_load_sample", f"load IMU sample at {t * 1e-9:.3f} s rejected: {e}")
            return
        self._apply_load(t, th_l)

    def _publish_friction(self, stamp, j: int):
        if self.pub_fric is None or (j % self.fric_every):
            return
        m = self.m_fric
        m.header.stamp = stamp
        m.position = [float(d[f]) for d in self.ctrl.friction_snapshot() for f in SNAPSHOT_FIELDS]
        self.pub_fric.publish(m)

    # -- plan / state ----------------------------------------------------------------------
    def on_plan(self, msg: JointTrajectory):
        try:
            pos, eff = plan_arrays(msg, self.joint_names, self.Ts)
            self.ctrl.load_plan(pos, eff)
        except PlanError as e:
            self.diag.problem("bad_plan", f"rejected plan: {e}; keeping the previous plan", level="error")
            return
        self.plan_t0_ns = ns_from_stamp(msg.header.stamp)
        self.plan_started = False
        self.plan_id = hashlib.sha1(pos.tobytes() + (eff.tobytes() if eff is not None else b"")).hexdigest()[:12]
        self.diag.set("ok", f"plan {self.plan_id} loaded: {len(pos)} points from t={self.plan_t0_ns * 1e-9:.3f} s",
                      plan_t0_ns=self.plan_t0_ns, plan_points=len(pos), plan_id=self.plan_id, state="armed")
        self.diag.publish()
        self.get_logger().info(f"plan {self.plan_id}: {len(pos)} points, start t={self.plan_t0_ns * 1e-9:.3f} s")

    def _publish_cmd(self, stamp, u):
        cmd = JointState(name=self.joint_names, effort=[float(v) for v in u])
        cmd.header.stamp = stamp
        self.pub_cmd.publish(cmd)

    def on_state(self, msg: JointState):
        n = len(self.joint_names)
        bad = None
        if list(msg.name) != self.joint_names:
            bad = ("bad_state_names", f"joint_states names {list(msg.name)} != {self.joint_names}")
        elif len(msg.position) != n or len(msg.velocity) != n:
            bad = ("bad_state_length", f"joint_states with {len(msg.position)} positions / "
                                       f"{len(msg.velocity)} velocities for {n} joints")
        else:
            th = np.asarray(msg.position, dtype=float) * self.N   # load-side scale -> motor side
            dth = np.asarray(msg.velocity, dtype=float) * self.N
            if not (np.all(np.isfinite(th)) and np.all(np.isfinite(dth))):
                bad = ("bad_state_nonfinite", "joint_states with non-finite values")
        if bad is not None:
            self.diag.problem(bad[0], f"{bad[1]}: commanding safe torque", level="error")
            self._publish_cmd(msg.header.stamp, np.full(n, self.safe_value))
            return
        t_ns = ns_from_stamp(msg.header.stamp)
        self.last_state_wall = time.monotonic()
        self.last_stamp_ns = t_ns
        if self.stale:
            self.stale = False
            self.diag.set("ok", "state input back")
        j = None
        if self.plan_t0_ns is not None and t_ns >= self.plan_t0_ns:
            j = int(round((t_ns - self.plan_t0_ns) / self.Ts_ns))
            if not self.plan_started:
                if j != 0:
                    self.diag.problem("plan_started_late", f"plan started at sample {j}, not 0")
                self.ctrl.reset()
                if self.hybrid and self.load_source == "kkf":
                    self.obs.reset()                        # the KKF restarts at sample 0, as in process
                    self.last_load_ns = -1
                self.plan_started = True
                self.diag.set("ok", f"tracking plan {self.plan_id}", state="tracking")
        out = self.ctrl.step(j, th, dth)
        self._publish_cmd(msg.header.stamp, out.u)
        ref = JointState(name=self.joint_names, position=list(out.q_md / self.N), velocity=list(out.dq_md / self.N),
                         effort=list(out.tau_ln))
        ref.header.stamp = msg.header.stamp
        self.pub_ref.publish(ref)
        if np.any(out.saturated):
            self.diag.problem("saturated", f"torque saturated at t={t_ns * 1e-9:.3f} s")
        if self.pub_fric is not None:
            if j is not None:
                self.last_j = j
                self._publish_friction(msg.header.stamp, j)
            if self.hybrid:
                if self.load_source == "kkf":       # after the command: off the real-time path
                    self.on_load_part("js", t_ns, float(msg.position[0]))
                self._supervisor_diag()

    def _supervisor_diag(self):
        c = self.ctrl.fr[0]
        h = c.sup.history
        if h and len(h) != getattr(self, "_n_hist", 0):
            self._n_hist = len(h)
            r = h[-1]
            norm = f"{r.norm:.5g}" if r.norm is not None else "n/a"
            self.get_logger().info(f"execution {r.index} in q{r.state}: ||Theta_m||_2 = {norm} rad; {r.decision}; "
                                   f"next q{c.state}, r_l/N = {c.load.r / self.N[0]:.4f}")
            self.diag.set(self.diag.level, None, supervisor_state=f"q{c.state}", executions=len(h),
                          last_motor_norm=norm, r_l=f"{c.load.r:.5g}", load_updates=self.load_updates)
            self.diag.publish()

    def on_watchdog(self):
        if self.last_state_wall is None or self.stale:
            return
        if time.monotonic() - self.last_state_wall > self.state_timeout:
            self.stale = True
            self.diag.problem("state_stale", f"no valid joint_states for {self.state_timeout:.3f} s: "
                                             f"commanding safe torque {self.safe_value}")
            # stamped like the last answered sample: a lockstep plant has consumed that stamp and
            # ignores it, a wall-clock plant or a driver that holds its last command gets 0 torque
            self._publish_cmd(stamp_from_ns(self.last_stamp_ns), np.full(len(self.joint_names), self.safe_value))


def main(args=None):
    run_node(ControllerNode, "controller", args)


if __name__ == "__main__":
    main()
