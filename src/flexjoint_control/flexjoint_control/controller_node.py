"""Controller node: the seed's baseline F1/F2 + motor-side P-PI tracking controller (spec 05 Part A).

Thin ROS shell around flexjoint_control.baseline. Input: motor joint_states (load-side scale),
a load-side plan (trajectory_msgs/JointTrajectory, one point per control period, optional
per-point effort = torque feedforward). Output: effort_command answering each state sample with
the same stamp. Bad or stale input -> safe torque and a diagnostic; a bad plan is rejected and
the previous one kept.
"""
from __future__ import annotations

import hashlib
import time

import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.rosutil import (Diagnostics, declare, ns_from_stamp, qos_latched, qos_stream, stamp_from_ns,
                                   run_node, wall_timer)

from .baseline import BaselineController, PIDGains, PlanError
from .nominal import nominal_for_robot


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


class ControllerNode(Node):
    def __init__(self):
        super().__init__("controller")
        robot = declare(self, "robot", "single_joint", "nominal model: single_joint | fanuc_m16ib")
        config_file = declare(self, "config_file", "", "nominal model YAML (empty: packaged default)")
        scale = parse_scale(declare(self, "nominal_scale", "", "nominal-model factors, e.g. 'Jl=1.15,kj=0.85'"))
        gains = PIDGains(kp=declare(self, "kp", 30.0, "position-loop gain (1/s), Eq. (6.9)"),
                         kv=declare(self, "kv", 0.3, "velocity-loop gain (N·m·s/rad)"),
                         ki=declare(self, "ki", 1.0, "velocity-loop integral gain (N·m/rad)"),
                         integrator_limit=declare(self, "integrator_limit", 1.0, "PI integrator clamp (N·m)"))
        torque_limit = declare(self, "torque_limit", 0.0, "command saturation (N·m, motor side; 0: the model YAML's limits)")
        ff = declare(self, "feedforward", "exact", "exact (Eq. 8.3: F1 = P_mu/P_lu, F2 = 1/P_mu) | ch6 (Eqs. 6.7-6.8, damping neglected)")
        self.state_timeout = declare(self, "state_timeout_s", 0.1, "wall time without valid state -> safe torque")
        self.safe_value = float(declare(self, "safe_torque", 0.0, "torque commanded on bad/stale input"))

        rn = nominal_for_robot(robot, config_file or None, scale)
        self.joint_names = list(declare(self, "joint_names", list(rn.joint_names), "controlled joints"))
        self.Ts = rn.Ts
        self.Ts_ns = int(round(self.Ts * 1e9))
        nom = rn.nominal
        if nom.n != len(self.joint_names):
            raise ValueError(f"{len(self.joint_names)} joint names for a {nom.n}-joint model")
        torque_limit = torque_limit if torque_limit > 0 else rn.torque_limit
        self.N = nom.N
        self.ctrl = BaselineController(nom, gains, self.Ts, torque_limit, ff)
        self.plan_t0_ns: int | None = None
        self.plan_id = ""
        self.plan_started = False
        self.last_state_wall = None
        self.last_stamp_ns = 0
        self.stale = False

        self.pub_cmd = self.create_publisher(JointState, ifc.COMMAND, qos_stream())
        self.pub_ref = self.create_publisher(JointState, ifc.CONTROLLER_REFERENCE, qos_stream())
        self.create_subscription(JointState, ifc.JOINT_STATES, self.on_state, qos_stream(100))
        self.create_subscription(JointTrajectory, ifc.PLAN, self.on_plan, qos_latched())
        self.diag = Diagnostics(self)
        self.diag.set("ok", "waiting for plan", state="hold", plan_t0_ns="", plan_points=0, plan_id="")
        wall_timer(self, 0.02, self.on_watchdog)
        wall_timer(self, 1.0, self.diag.publish)
        self.get_logger().info(f"controller ready: joints={self.joint_names}, feedforward={ff}, "
                               f"kp={gains.kp} kv={gains.kv} ki={gains.ki}, nominal scale={scale or 'none'}")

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
            bad = ("bad_state_length", f"joint_states with {len(msg.position)} positions / {len(msg.velocity)} velocities for {n} joints")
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
