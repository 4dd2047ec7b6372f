"""Plant node: owns /clock, simulates the robot, publishes sensors and ground truth.

Thin ROS shell around flexjoint_sim.single_joint (spec 01 §3.4 recipe) or, with
`robot:=fanuc_m16ib`, flexjoint_sim.fanuc.FlexibleArm (spec 01 §5-7: six flexible joints, motor
encoders, end-effector IMU, CompuGauge-like vision at 100 Hz with 10 ms latency). Both robots
publish joint_states (motor encoders in load-side scale, effort = applied motor torque) first
and ground_truth/joint_states (load angle, velocity, effort = joint spring torque); every sample
is stamped with its acquisition time in sim time. Two modes:
  lockstep : advance one period only when the command answering the current sample arrived
             (timeout -> ERROR diagnostic, safe torque, continue: never a silent hang);
  realtime : wall-clock paced; the latest fresh command is applied, a stale one gives zero torque.
The simulated clock never goes backwards; ~/reset only restores the physical state.
"""
from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
import rclpy
import yaml
from geometry_msgs.msg import Pose, PoseArray, PointStamped, PoseStamped, TwistStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import SetBool, Trigger

from . import interfaces as ifc
from .params import load_single_joint_config
from .rosutil import qos_recorded, Diagnostics, declare, ns_from_stamp, qos_stream, run_node, stamp_from_ns, wall_timer
from .single_joint import SingleJointPlant


ROBOTS = ("single_joint", "fanuc_m16ib")


class SingleJointAdapter:
    """Uniform array interface over the single-joint plant (the 6-DOF arm plugs in the same way)."""

    joint_names = ("joint1",)

    def __init__(self, config_file: str | None, seed: int, overrides: dict | None = None):
        self.cfg = load_single_joint_config(config_file or None, overrides or None)
        self.plant = SingleJointPlant(self.cfg, seed=seed)
        self.n = 1
        self.N = np.array([self.cfg.plant.N])
        self.Ts = self.cfg.Ts
        s = self.cfg.sensors
        self.gyro_var, self.accel_var = s.gyro_noise_var, s.accel_noise_var

    def reset(self, seed: int) -> None:
        self.plant.reset(seed=seed)

    def sense(self):
        return self.plant.sense()

    def step(self, u: np.ndarray) -> float:
        return self.plant.step(float(u[0]))

    def zero_effort(self):
        return 0.0

    @property
    def tripped(self) -> bool:
        return False


class FanucAdapter:
    """The same interface over the FANUC M-16iB/20 truth plant (flexjoint_sim.fanuc.FlexibleArm).

    reset() puts the load at `initial_positions` (default q_h) at rest with the joint springs
    pre-deflected by gravity, so G(q)/N holds it (FlexibleArm.reset(static=True))."""

    def __init__(self, config_file: str | None, seed: int, overrides: dict | None = None,
                 initial_positions=None):
        from .fanuc import FlexibleArm, load_config
        self.cfg = load_config(config_file or None, overrides or None)
        self.arm = FlexibleArm(self.cfg, seed=seed)
        self.n = self.cfg.n
        self.joint_names = tuple(self.cfg.joint_names)
        self.N = np.array(self.cfg.drive.N, dtype=float)
        self.KJ = np.array(self.cfg.drive.KJ, dtype=float)
        self.DJ = np.array(self.cfg.drive.DJ, dtype=float)
        self.Ts = float(self.cfg.sim.dt)
        self.q0 = np.array(self.cfg.q_home, dtype=float)
        self.set_initial_positions(self.q0 if initial_positions is None else initial_positions, seed)
        imu = self.cfg.sensors.imu
        self.gyro_cov = np.asarray(imu.gyro_cov, float).reshape(-1).tolist()
        self.accel_cov = np.asarray(imu.accel_cov, float).reshape(-1).tolist()

    def check_initial_positions(self, q0) -> np.ndarray:
        q0 = np.array(q0, dtype=float).reshape(-1)
        if q0.shape != (self.n,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"initial_positions must be {self.n} finite joint angles, got {q0.tolist()}")
        lo, hi = self.cfg.limits.q_min, self.cfg.limits.q_max
        if np.any(q0 < lo) or np.any(q0 > hi):
            raise ValueError(f"initial_positions {q0.round(4).tolist()} outside the joint limits (F14)")
        return q0

    def set_initial_positions(self, q0, seed: int) -> None:
        self.q0 = self.check_initial_positions(q0)
        self.reset(seed)

    def reset(self, seed: int) -> None:
        self.arm.reset(q_l=self.q0, seed=seed)

    def sense(self):
        return self.arm.sense()

    def step(self, u: np.ndarray) -> np.ndarray:
        return self.arm.step(u).tau_m.copy()

    def zero_effort(self):
        return np.zeros(self.n)

    @property
    def tripped(self) -> bool:
        return self.arm.tripped


class PlantNode(Node):
    def __init__(self):
        super().__init__("plant")
        self.robot = declare(self, "robot", "single_joint", "robot model: single_joint | fanuc_m16ib")
        config_file = declare(self, "config_file", "", "model YAML (empty: packaged default)")
        overrides = yaml.safe_load(declare(self, "config_overrides", "",
                                           "YAML/JSON mapping merged over the model YAML, "
                                           "e.g. '{disturbances: {spring_enabled: true}}'") or "{}")
        if not isinstance(overrides, dict):
            raise ValueError(f"config_overrides must be a mapping, got {overrides!r}")
        self.mode = declare(self, "mode", "lockstep", "lockstep | realtime")
        self.noise_seed = int(declare(self, "noise_seed", 0, "base RNG seed; reset r uses noise_seed + r"))
        self.run_steps = int(declare(self, "run_steps", 0, "pause after this many steps per run (0: never)"))
        autostart = bool(declare(self, "autostart", False, "start stepping at launch"))
        self.lockstep_timeout = float(declare(self, "lockstep_timeout_s", 2.0, "wall time to wait for a command"))
        self.command_timeout = float(declare(self, "command_timeout_s", 0.01,
                                             "realtime: command older than this -> 0 torque"))
        self.publish_truth = bool(declare(self, "publish_ground_truth", True, "publish simulator truth"))
        if self.robot not in ROBOTS:
            raise ValueError(f"robot must be one of {ROBOTS}, got {self.robot!r}")
        if self.mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode must be lockstep or realtime, got {self.mode!r}")

        self.arm = self.robot == "fanuc_m16ib"
        if self.arm:
            self.sim = FanucAdapter(config_file, self.noise_seed, overrides)
            q0 = declare(self, "initial_positions", self.sim.q0.tolist(),
                         "load-side joint angles at reset (rad, seed DH convention; default q_h)")
            self.sim.set_initial_positions(q0, self.noise_seed)
        else:
            self.sim = SingleJointAdapter(config_file, self.noise_seed, overrides)
        self.joint_names = list(declare(self, "joint_names", list(self.sim.joint_names), "joint names"))
        if len(self.joint_names) != self.sim.n:
            raise ValueError(f"joint_names has {len(self.joint_names)} entries, robot has {self.sim.n} joints")
        self.Ts_ns = int(round(self.sim.Ts * 1e9))
        self.step_count = 0          # global step counter -> sim time (never reset)
        self.steps_in_run = 0
        self.reset_count = 0
        self.running = False
        self.awaiting_since = None   # wall time the current sample was published (lockstep)
        self.lock = threading.RLock()
        self.last_cmd = None         # (stamp_ns, u, wall) of the latest valid command

        q = qos_recorded()   # recorded streams: a late recorder still gets the first samples
        self.pub_clock = self.create_publisher(Clock, ifc.CLOCK, 10)
        self.pub_js = self.create_publisher(JointState, ifc.JOINT_STATES, q)
        if self.arm:
            self.pub_ee_imu = self.create_publisher(Imu, ifc.EE_IMU, q)
            self.pub_vision = self.create_publisher(PointStamped, ifc.VISION, q)
            self.pub_gt_tcp = self.create_publisher(PoseStamped, ifc.GROUND_TRUTH_TCP, q)
            self.pub_gt_twist = self.create_publisher(TwistStamped, ifc.GROUND_TRUTH_TCP_TWIST, q)
            psd = self.sim.cfg.sensors.psd
            self.pub_psd = self.create_publisher(PoseArray, ifc.PSD_MARKERS, q) if psd.enabled else None
        else:
            self.pub_imu1 = self.create_publisher(Imu, ifc.LOAD_IMU_1, q)
            self.pub_imu2 = self.create_publisher(Imu, ifc.LOAD_IMU_2, q)
            self.pub_lenc = self.create_publisher(JointState, ifc.LOAD_ENCODER, q)
        self.pub_gt = self.create_publisher(JointState, ifc.GROUND_TRUTH, q)
        self.create_subscription(JointState, ifc.COMMAND, self.on_command, qos_stream(100))
        self.create_service(Trigger, ifc.PLANT_RESET, self.on_reset)
        self.create_service(SetBool, ifc.PLANT_RUN, self.on_run)
        self.diag = Diagnostics(self, stamp_fn=lambda: stamp_from_ns(self.t_ns))   # sim time, also for problem()
        wall_timer(self, 0.05, self.on_watchdog)
        wall_timer(self, 1.0, self._publish_diag)
        self._rt_thread = None
        self._u_applied = self.sim.zero_effort()
        self._trip_reported = False
        if self.arm:
            self._publish_sample = self._publish_arm
            self._init_arm_messages()
        else:
            self._init_messages()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._set_status("paused")
        self.get_logger().info(
            f"plant '{self.robot}' ready: mode={self.mode}, Ts={self.sim.Ts * 1e3:.3f} ms, joints={self.joint_names}")
        if autostart:
            self._start()

    def _on_set_parameters(self, params):
        """run_steps and (6-DOF arm) initial_positions may change at run time; the new initial
        posture takes effect at the next plant/reset. Everything else is fixed at start-up."""
        for p in params:
            if p.name == "run_steps":
                if not isinstance(p.value, int) or p.value < 0:
                    return SetParametersResult(successful=False, reason="run_steps must be an integer >= 0")
            elif p.name == "initial_positions" and self.arm:
                try:
                    with self.lock:
                        self.sim.check_initial_positions(p.value)
                except (ValueError, TypeError) as e:
                    return SetParametersResult(successful=False, reason=str(e))
            else:
                return SetParametersResult(successful=False, reason=f"parameter '{p.name}' is read-only at run time")
        with self.lock:
            for p in params:
                if p.name == "run_steps":
                    self.run_steps = int(p.value)
                else:
                    self.sim.q0 = self.sim.check_initial_positions(p.value)
        self.get_logger().info("parameters set: " + ", ".join(f"{p.name}={p.value}" for p in params))
        return SetParametersResult(successful=True)

    # -- helpers ------------------------------------------------------------------------
    @property
    def t_ns(self) -> int:
        return self.step_count * self.Ts_ns

    def _set_status(self, state: str, level: str = "ok", message: str | None = None):
        self.diag.set(level, message or f"{state} at step {self.step_count}", state=state,
                      step=self.step_count, t_ns=self.t_ns, steps_in_run=self.steps_in_run,
                      resets=self.reset_count, mode=self.mode, robot=self.robot)
        self.diag.publish(stamp_from_ns(self.t_ns))

    def _publish_diag(self):
        self.diag.publish(stamp_from_ns(self.t_ns))

    def _init_messages(self):
        """Message objects are built once and refilled each period (allocation-free hot path)."""
        self.m_js = JointState(name=self.joint_names)
        self.m_imu1, self.m_imu2 = Imu(), Imu()
        self.m_imu1.header.frame_id, self.m_imu2.header.frame_id = "load_accel_1", "load_accel_2"
        for m in (self.m_imu1, self.m_imu2):
            m.orientation_covariance[0] = -1.0
            m.linear_acceleration_covariance[0::4] = [self.sim.accel_var] * 3
        self.m_imu1.angular_velocity_covariance[0::4] = [self.sim.gyro_var] * 3
        self.m_imu2.angular_velocity_covariance[0] = -1.0   # this unit has no gyro
        self.m_lenc = JointState(name=self.joint_names)
        self.m_gt = JointState(name=self.joint_names)
        self.m_clock = Clock()

    def _publish_sample(self):
        s = self.sim.sense()
        st = stamp_from_ns(self.t_ns)
        N = float(self.sim.N[0])
        # the control loop's input first: the controller computes while the rest is published
        js = self.m_js
        js.header.stamp = st
        js.position, js.velocity, js.effort = [s.th_m_enc / N], [s.dth_m_enc / N], [self._u_applied]
        self.pub_js.publish(js)
        self.m_clock.clock = st
        self.pub_clock.publish(self.m_clock)
        imu1, imu2 = self.m_imu1, self.m_imu2
        imu1.header.stamp = imu2.header.stamp = st
        imu1.angular_velocity.z = float(s.gyro)
        imu1.linear_acceleration.x = float(s.a1)
        imu2.linear_acceleration.x = float(s.a2)
        self.pub_imu1.publish(imu1)
        self.pub_imu2.publish(imu2)
        le = self.m_lenc
        le.header.stamp, le.position = st, [float(s.th_l_enc)]
        self.pub_lenc.publish(le)
        if self.publish_truth:
            gt = self.m_gt
            gt.header.stamp = st
            gt.position, gt.velocity, gt.effort = [float(s.th_l)], [float(s.dth_l)], [float(s.tau_s)]
            self.pub_gt.publish(gt)

    def _init_arm_messages(self):
        """FANUC: joint_states, end-effector IMU, vision, ground truth; built once, refilled."""
        self.m_js = JointState(name=self.joint_names)
        self.m_gt = JointState(name=self.joint_names)
        self.m_imu = Imu()
        self.m_imu.header.frame_id = "ee_imu"
        self.m_imu.orientation_covariance[0] = -1.0          # no orientation output
        self.m_imu.angular_velocity_covariance[:] = self.sim.gyro_cov    # Table A.2
        self.m_imu.linear_acceleration_covariance[:] = self.sim.accel_cov
        self.m_vis = PointStamped()
        self.m_vis.header.frame_id = "world"
        self.m_tcp = PoseStamped()
        self.m_tcp.header.frame_id = "world"
        self.m_twist = TwistStamped()
        self.m_twist.header.frame_id = "world"
        self.m_psd = PoseArray()
        self.m_psd.header.frame_id = "world"
        psd = self.sim.cfg.sensors.psd
        # the two measured world axes of each marker; the camera's viewing axis is not measured (NaN)
        self._psd_axes = {"x": (1, 2), "y": (0, 2), "z": (0, 1)}[psd.view_axis]
        self.m_psd.poses = [Pose() for _ in range(len(psd.markers_tcp_offset))]
        self.m_clock = Clock()

    def _publish_arm(self):
        s = self.sim.sense()
        st = stamp_from_ns(self.t_ns)
        js = self.m_js
        js.header.stamp = st
        js.position, js.velocity, js.effort = s.q_m_load.tolist(), s.dq_m_load.tolist(), self._u_applied.tolist()
        self.pub_js.publish(js)
        self.m_clock.clock = st
        self.pub_clock.publish(self.m_clock)
        imu = self.m_imu
        imu.header.stamp = st
        av, la = imu.angular_velocity, imu.linear_acceleration
        av.x, av.y, av.z = s.imu_gyro.tolist()
        la.x, la.y, la.z = s.imu_accel.tolist()
        self.pub_ee_imu.publish(imu)
        if s.cg_new:   # delivered now, stamped with its acquisition time (10 ms earlier by default)
            vis = self.m_vis
            lag = s.step - int(round(s.cg_stamp / self.sim.Ts))
            vis.header.stamp = stamp_from_ns(self.t_ns - lag * self.Ts_ns)
            pt = vis.point
            pt.x, pt.y, pt.z = s.cg_position.tolist()
            self.pub_vision.publish(vis)
        if self.pub_psd is not None and s.psd_xz is not None:     # 1 kHz, no delay (spec 03 §3.7.2)
            m = self.m_psd
            m.header.stamp = st
            a, b = self._psd_axes
            for pose, xz in zip(m.poses, s.psd_xz.tolist()):
                xyz = [math.nan] * 3
                xyz[a], xyz[b] = xz
                pose.position.x, pose.position.y, pose.position.z = xyz
            self.pub_psd.publish(m)
        if self.publish_truth:
            tr = s.truth
            sim = self.sim
            tau_s = sim.KJ * (tr.q_m / sim.N - tr.q_l) + sim.DJ * (tr.dq_m / sim.N - tr.dq_l)
            gt = self.m_gt
            gt.header.stamp = st
            gt.position, gt.velocity, gt.effort = tr.q_l.tolist(), tr.dq_l.tolist(), tau_s.tolist()
            self.pub_gt.publish(gt)
            tcp = self.m_tcp
            tcp.header.stamp = st
            p, o = tcp.pose.position, tcp.pose.orientation
            p.x, p.y, p.z = tr.tcp_position.tolist()
            qt = _quat(tr.tcp_rotation)
            o.x, o.y, o.z, o.w = qt
            self.pub_gt_tcp.publish(tcp)
            tw = self.m_twist
            tw.header.stamp = st
            lv, av = tw.twist.linear, tw.twist.angular
            lv.x, lv.y, lv.z = tr.tcp_velocity.tolist()
            av.x, av.y, av.z = tr.tcp_angular_velocity.tolist()
            self.pub_gt_twist.publish(tw)

    def _advance(self, u: np.ndarray):
        if self.arm:
            self._u_applied = self.sim.step(u)
            if self.sim.tripped and not self._trip_reported:
                self._trip_reported = True
                self.diag.problem("overspeed_trip", f"motor over-speed at t={self.t_ns * 1e-9:.3f} s: "
                                  "brakes engaged (reset the plant to release)", level="error")
        else:
            self._u_applied = float(self.sim.step(u))
        self.step_count += 1
        self.steps_in_run += 1
        if self.run_steps > 0 and self.steps_in_run >= self.run_steps:
            self.running = False
            self.awaiting_since = None
            self._set_status("paused", message=f"run complete: {self.steps_in_run} steps, t={self.t_ns * 1e-9:.3f} s")
            return False
        return True

    def _validate(self, msg: JointState) -> np.ndarray | None:
        n = self.sim.n
        if msg.name and list(msg.name) != self.joint_names:
            self.diag.problem("bad_command_names",
                              f"rejected command: joint names {list(msg.name)} != {self.joint_names}")
            return None
        if len(msg.effort) != n:
            self.diag.problem("bad_command_length", f"rejected command: {len(msg.effort)} efforts for {n} joints")
            return None
        u = np.asarray(msg.effort, dtype=float)
        if not np.all(np.isfinite(u)):
            self.diag.problem("bad_command_nonfinite", "rejected command: non-finite effort")
            return None
        return u

    # -- lockstep -----------------------------------------------------------------------
    def _start(self):
        with self.lock:
            if self.running:
                return
            self.running = True
            self.steps_in_run = 0
            self._set_status("running")
            if self.mode == "lockstep":
                self._publish_sample()
                self.awaiting_since = time.monotonic()
            else:
                self._rt_thread = threading.Thread(target=self._realtime_loop, daemon=True)
                self._rt_thread.start()

    def on_command(self, msg: JointState):
        stamp = ns_from_stamp(msg.header.stamp)
        with self.lock:
            u = self._validate(msg)
            if u is None:
                return
            self.last_cmd = (stamp, u, time.monotonic())
            if self.mode != "lockstep" or not self.running or self.awaiting_since is None:
                return
            if stamp != self.t_ns:
                if stamp > self.t_ns:
                    self.diag.problem("command_future", f"command stamped {stamp} ns ahead of sim time {self.t_ns} ns")
                return  # stale answers to earlier samples are ignored silently
            if self._advance(u):
                self._publish_sample()
                self.awaiting_since = time.monotonic()

    def on_watchdog(self):
        with self.lock:
            if self.mode == "lockstep" and self.running and self.awaiting_since is not None:
                waited = time.monotonic() - self.awaiting_since
                if waited > self.lockstep_timeout:
                    self.diag.problem(
                        "lockstep_timeout",
                        f"lockstep: no valid command for step {self.step_count} (t={self.t_ns * 1e-9:.3f} s) "
                        f"within {self.lockstep_timeout:.2f} s; applying safe torque 0 and continuing",
                        level="error")
                    if self._advance(np.zeros(self.sim.n)):
                        self._publish_sample()
                        self.awaiting_since = time.monotonic()

    # -- realtime -----------------------------------------------------------------------
    def _realtime_loop(self):
        Ts = self.sim.Ts
        next_t = time.monotonic()
        with self.lock:
            self._publish_sample()
        while rclpy.ok():
            next_t += Ts
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:
                next_t = time.monotonic()  # fell far behind: do not try to catch up
            with self.lock:
                if not self.running:
                    return
                u = np.zeros(self.sim.n)
                if self.last_cmd is not None and time.monotonic() - self.last_cmd[2] <= self.command_timeout:
                    u = self.last_cmd[1]
                else:
                    self.diag.problem("command_stale", "realtime: no fresh command; applying safe torque 0")
                if not self._advance(u):
                    return
                self._publish_sample()

    # -- services -----------------------------------------------------------------------
    def on_reset(self, req, resp):
        with self.lock:
            seed = self.noise_seed + self.reset_count
            self.sim.reset(seed)
            self._u_applied = self.sim.zero_effort()
            self._trip_reported = False
            self.reset_count += 1
            self.last_cmd = None
            was_running = self.running
            self._set_status("running" if was_running else "paused", message=f"reset (seed {seed})")
            if was_running and self.mode == "lockstep":
                self._publish_sample()
                self.awaiting_since = time.monotonic()
        resp.success = True
        resp.message = json.dumps({"t_ns": self.t_ns, "step": self.step_count, "seed": seed})
        self.get_logger().info(f"reset to initial state at t={self.t_ns * 1e-9:.3f} s (noise seed {seed})")
        return resp

    def on_run(self, req, resp):
        if req.data:
            self._start()
        else:
            with self.lock:
                self.running = False
                self.awaiting_since = None
                self._set_status("paused")
        resp.success = True
        resp.message = json.dumps({"t_ns": self.t_ns, "step": self.step_count, "running": self.running})
        return resp


def _quat(R: np.ndarray) -> tuple:
    """Rotation matrix -> unit quaternion (x, y, z, w), w >= 0 (Shepperd's method)."""
    m00, m11, m22 = R[0, 0], R[1, 1], R[2, 2]
    tr = m00 + m11 + m22
    if tr > 0:
        S = 2.0 * (tr + 1.0) ** 0.5
        q = ((R[2, 1] - R[1, 2]) / S, (R[0, 2] - R[2, 0]) / S, (R[1, 0] - R[0, 1]) / S, 0.25 * S)
    elif m00 > m11 and m00 > m22:
        S = 2.0 * (1.0 + m00 - m11 - m22) ** 0.5
        q = (0.25 * S, (R[0, 1] + R[1, 0]) / S, (R[0, 2] + R[2, 0]) / S, (R[2, 1] - R[1, 2]) / S)
    elif m11 > m22:
        S = 2.0 * (1.0 + m11 - m00 - m22) ** 0.5
        q = ((R[0, 1] + R[1, 0]) / S, 0.25 * S, (R[1, 2] + R[2, 1]) / S, (R[0, 2] - R[2, 0]) / S)
    else:
        S = 2.0 * (1.0 + m22 - m00 - m11) ** 0.5
        q = ((R[0, 2] + R[2, 0]) / S, (R[1, 2] + R[2, 1]) / S, 0.25 * S, (R[1, 0] - R[0, 1]) / S)
    if q[3] < 0:
        q = tuple(-c for c in q)
    return tuple(float(c) for c in q)


def main(args=None):
    run_node(PlantNode, "plant", args)


if __name__ == "__main__":
    main()
