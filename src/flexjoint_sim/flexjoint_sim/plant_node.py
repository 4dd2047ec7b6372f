"""Plant node: owns /clock, simulates the robot, publishes sensors and ground truth.

Thin ROS shell around flexjoint_sim.single_joint (spec 01 §3.4 recipe) or, with
`robot:=fanuc_m16ib`, flexjoint_sim.fanuc.FlexibleArm (spec 01 §5-7: six flexible joints, motor
encoders, end-effector IMU, CompuGauge-like vision at 100 Hz with 10 ms latency). Both robots
publish joint_states (motor encoders in load-side scale, effort = applied motor torque) first
and ground_truth/joint_states (load angle, velocity, effort = joint spring torque); every sample
is stamped with its acquisition time in sim time. Two modes:
  lockstep : advance one period only when the command answering the current sample arrived
             (timeout -> ERROR diagnostic, safe torque, continue: never a silent hang), and while
             a recorder records (recorder/progress) never more than `recorder_window` samples
             ahead of what it has recorded, so a SIGKILLed recorder loses at most that many
             (a recorder silent for `recorder_timeout_s`: WARN diagnostic, stepping continues);
  realtime : wall-clock paced; the latest fresh command is applied, a stale one gives zero torque,
             and `fault_after_periods` consecutive periods without a fresh command latch a fault
             (zero torque, brakes on the arm, ERROR diagnostic) until plant/rearm.
Commands are matched to the plant's joints by name (any order, extra joints ignored). plant/run
is idempotent (one stepping thread, whatever the call sequence). The simulated clock never goes
backwards; plant/reset only restores the physical state. Parameters are declared with ranges;
run-time changes apply from the next period / reset or are refused with a reason.
"""
from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
import yaml
from geometry_msgs.msg import Pose, PoseArray, PointStamped, PoseStamped, TwistStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState, TimeReference
from std_srvs.srv import SetBool, Trigger

from . import interfaces as ifc
from .jointmap import JointMapCache
from .model.nominal import ROBOTS
from .paramspec import ConfigError, Spec
from .plant_adapters import FanucAdapter, SingleJointAdapter, _quat
from .rosutil import (Diagnostics, Parameters, advertise, ns_from_stamp, qos_recorded, qos_sensor, qos_stream,
                      run_node, stamp_from_ns, subscribe, wall_timer)


def parse_overrides(text: str) -> dict:
    """config_overrides: a YAML/JSON mapping; malformed or tagged YAML is a config error."""
    try:
        d = yaml.safe_load(text) if text.strip() else {}
    except yaml.YAMLError as e:
        raise ConfigError("not a plain YAML mapping: " + " ".join(str(e).split())) from None
    d = {} if d is None else d
    if not isinstance(d, dict):
        raise ConfigError(f"must be a mapping, got {d!r}")
    return d


def _check_overrides(text: str) -> str:
    try:
        parse_overrides(text)
    except ConfigError as e:
        return str(e)
    return ""


SPECS = {s.name: s for s in (
    Spec("robot", "single_joint", "robot model", choices=ROBOTS, read_only=True),
    Spec("config_file", "", "model YAML (empty: packaged default)", read_only=True),
    Spec("config_overrides", "", "YAML/JSON mapping merged over the model YAML, e.g. "
         "'{disturbances: {spring_enabled: true}}'", read_only=True, check=_check_overrides),
    Spec("mode", "lockstep", "stepping mode", choices=("lockstep", "realtime"), read_only=True),
    Spec("noise_seed", 0, "base RNG seed; reset r uses noise_seed + r (applies from the next reset)",
         lo=0, hi=2**31 - 1),
    Spec("run_steps", 0, "pause after this many steps per run (0: never; applies to the running run)",
         lo=0, hi=2**62),
    Spec("autostart", False, "start stepping at launch", read_only=True),
    Spec("lockstep_timeout_s", 2.0, "wall time to wait for a command before stepping with zero torque",
         lo=0.001, hi=3600.0),
    Spec("recorder_window", 20, "lockstep: while a recorder reports an open bag on recorder/progress, never "
         "step more than this many samples ahead of what it has recorded (bounds what a killed or starved "
         "recorder loses); 0: off", lo=0, hi=1_000_000),
    Spec("recorder_timeout_s", 2.0, "lockstep: stop waiting for a recorder that reported no progress for this "
         "long (WARN diagnostic); waiting resumes when it reports progress again", lo=0.001, hi=3600.0),
    Spec("command_timeout_s", 0.01, "realtime: a command older than this is stale -> zero torque",
         lo=1e-4, hi=10.0),
    Spec("fault_after_periods", 20, "realtime: this many consecutive periods without a fresh command latch a fault "
         "(zero torque, brakes on the arm) until plant/rearm; 0: never", lo=0, hi=1_000_000),
    Spec("publish_ground_truth", True, "publish simulator truth"),
    Spec("joint_names", ["joint1"], "joint names (default: the robot's)", read_only=True),
    Spec("initial_positions", [0.0], "arm: load-side joint angles at reset (rad, seed DH convention; default q_h; "
         "applies from the next reset)"),
)}


class PlantNode(Node):
    def __init__(self, **node_kw):
        super().__init__("plant", **node_kw)
        P = self.params = Parameters(self)
        self.robot = P.declare(SPECS["robot"])
        config_file = P.declare(SPECS["config_file"])
        overrides = parse_overrides(P.declare(SPECS["config_overrides"]))
        self.mode = P.declare(SPECS["mode"])
        self.noise_seed = P.declare(SPECS["noise_seed"])
        self.run_steps = P.declare(SPECS["run_steps"])
        autostart = P.declare(SPECS["autostart"])
        self.lockstep_timeout = P.declare(SPECS["lockstep_timeout_s"])
        self.recorder_window = P.declare(SPECS["recorder_window"])
        self.recorder_timeout = P.declare(SPECS["recorder_timeout_s"])
        self.command_timeout = P.declare(SPECS["command_timeout_s"])
        self.fault_after = P.declare(SPECS["fault_after_periods"])
        self.publish_truth = P.declare(SPECS["publish_ground_truth"])

        self.arm = self.robot == "fanuc_m16ib"
        if self.arm:
            self.sim = FanucAdapter(config_file, self.noise_seed, overrides)
            q0 = P.declare(SPECS["initial_positions"], default=self.sim.q0.tolist())
            try:
                self.sim.set_initial_positions(q0, self.noise_seed)
            except ValueError as e:
                raise ConfigError(str(e)) from None
        else:
            self.sim = SingleJointAdapter(config_file, self.noise_seed, overrides)
        self.joint_names = P.declare(SPECS["joint_names"], default=list(self.sim.joint_names))
        if len(self.joint_names) != self.sim.n or len(set(self.joint_names)) != self.sim.n:
            raise ConfigError(f"joint_names {self.joint_names}: needs {self.sim.n} distinct names for this robot")
        self.jmap = JointMapCache(self.joint_names)
        self.Ts_ns = int(round(self.sim.Ts * 1e9))
        self.step_count = 0          # global step counter -> sim time (never reset)
        self.steps_in_run = 0
        self.reset_count = 0
        self.running = False
        self.awaiting_since = None   # wall time the current sample was published (lockstep)
        self.lock = threading.RLock()
        self.last_cmd = None         # (stamp_ns, u, wall) of the latest valid command
        self.fault = False           # realtime: latched until plant/rearm
        self.stale_periods = 0
        self._run_gen = 0            # the realtime thread of an older run exits at its next period
        self.rec_through = None      # lockstep: stamp the recorder has recorded up to (None: no bag open)
        self.rec_ignored = False     # recorder silent past recorder_timeout_s: not waited for until it moves
        self.held = None             # (u, wall) a valid command held while the recorder catches up
        self.rec_lead_max = 0        # most samples published ahead of the recorder (diagnostics)

        q = qos_recorded()   # recorded streams: a late recorder still gets the first samples
        self.pub_clock = advertise(self, Clock, ifc.CLOCK, qos_stream(10))
        self.pub_js = advertise(self, JointState, ifc.JOINT_STATES, q)
        if self.arm:
            self.pub_ee_imu = advertise(self, Imu, ifc.EE_IMU, q)
            self.pub_vision = advertise(self, PointStamped, ifc.VISION, q)
            self.pub_gt_tcp = advertise(self, PoseStamped, ifc.GROUND_TRUTH_TCP, q)
            self.pub_gt_twist = advertise(self, TwistStamped, ifc.GROUND_TRUTH_TCP_TWIST, q)
            psd = self.sim.cfg.sensors.psd
            self.pub_psd = advertise(self, PoseArray, ifc.PSD_MARKERS, q) if psd.enabled else None
        else:
            self.pub_imu1 = advertise(self, Imu, ifc.LOAD_IMU_1, q)
            self.pub_imu2 = advertise(self, Imu, ifc.LOAD_IMU_2, q)
            self.pub_lenc = advertise(self, JointState, ifc.LOAD_ENCODER, q)
        self.pub_gt = advertise(self, JointState, ifc.GROUND_TRUTH, q)
        # commands stay reliable (a lost command costs a lockstep period its timeout)
        subscribe(self, JointState, ifc.COMMAND, self.on_command, qos_stream(100))
        # best effort like every input but commands (the recorder repeats it on a timer); our
        # lockstep graphs raise it to reliable, transient-local (flexjoint_ilc.launch.lockstep_qos)
        subscribe(self, TimeReference, ifc.RECORDER_PROGRESS, self.on_recorder_progress, qos_sensor(1))
        self.create_service(Trigger, ifc.PLANT_RESET, self.on_reset)
        self.create_service(SetBool, ifc.PLANT_RUN, self.on_run)
        self.create_service(Trigger, ifc.PLANT_REARM, self.on_rearm)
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
        P.start(self._apply_params)
        self._set_status("paused")
        self.get_logger().info(
            f"plant '{self.robot}' ready: mode={self.mode}, Ts={self.sim.Ts * 1e3:.3f} ms, joints={self.joint_names}")
        if autostart:
            self._start()

    def _apply_params(self, ch: dict) -> None:
        """Run-time changes: run_steps (the running run), timeouts and the fault threshold (next
        period), publish_ground_truth (next sample), noise_seed and the arm's initial_positions
        (next plant/reset)."""
        with self.lock:
            if "initial_positions" in ch:
                if not self.arm:
                    raise ConfigError("initial_positions applies to the arm (robot:=fanuc_m16ib) only")
                q0 = self.sim.check_initial_positions(ch["initial_positions"])
            self.run_steps = ch.get("run_steps", self.run_steps)
            self.noise_seed = ch.get("noise_seed", self.noise_seed)
            self.lockstep_timeout = ch.get("lockstep_timeout_s", self.lockstep_timeout)
            self.recorder_window = ch.get("recorder_window", self.recorder_window)
            self.recorder_timeout = ch.get("recorder_timeout_s", self.recorder_timeout)
            self.command_timeout = ch.get("command_timeout_s", self.command_timeout)
            self.fault_after = ch.get("fault_after_periods", self.fault_after)
            self.publish_truth = ch.get("publish_ground_truth", self.publish_truth)
            if "initial_positions" in ch:
                self.sim.q0 = q0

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
        if self.mode == "lockstep":
            self.diag.values["recorder_lead_max"] = str(self.rec_lead_max)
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
        m = self.jmap.get(msg.name)
        if not m.ok:
            self.diag.problem("bad_command_names", f"rejected command: {m.problem()} (plant joints {self.joint_names})")
            return None
        if len(msg.effort) != len(msg.name):
            self.diag.problem("bad_command_length", f"rejected command: {len(msg.effort)} efforts for "
                                                    f"{len(msg.name)} joint names")
            return None
        u = m.take(msg.effort)
        if not np.all(np.isfinite(u)):
            self.diag.problem("bad_command_nonfinite", "rejected command: non-finite effort")
            return None
        return u

    # -- lockstep -----------------------------------------------------------------------
    def _start(self) -> str:
        """Start stepping; '' or why not. Idempotent: a running plant keeps its one stepping
        thread, and a thread of an earlier run (paused, not yet woken) exits at its next period."""
        with self.lock:
            if self.fault:
                return "fault latched: call plant/rearm first"
            if self.running:
                return ""
            self.running = True
            self.steps_in_run = 0
            self._run_gen += 1
            self._set_status("running")
            if self.mode == "lockstep":
                self._publish_sample()
                self.awaiting_since = time.monotonic()
            else:
                self.stale_periods = 0
                self._rt_thread = threading.Thread(target=self._realtime_loop, args=(self._run_gen,),
                                                   name="plant-realtime", daemon=True)
                self._rt_thread.start()
            return ""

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
            if self._recorder_behind():
                self.held, self.awaiting_since = (u, time.monotonic()), None
                return
            self._step_lockstep(u)

    # -- lockstep: bounded lead over the recorder ---------------------------------------
    def _recorder_behind(self) -> bool:
        """The next sample would be more than recorder_window samples ahead of the recorder."""
        return (self.recorder_window > 0 and self.rec_through is not None and not self.rec_ignored
                and self.t_ns + self.Ts_ns - self.rec_through > self.recorder_window * self.Ts_ns)

    def _step_lockstep(self, u):
        self.held = None
        if self._advance(u):
            self._publish_sample()
            self.awaiting_since = time.monotonic()
            if self.rec_through is not None and not self.rec_ignored:
                self.rec_lead_max = max(self.rec_lead_max, (self.t_ns - self.rec_through) // self.Ts_ns)

    def on_recorder_progress(self, msg: TimeReference):
        t = ns_from_stamp(msg.time_ref)
        with self.lock:
            if not msg.source:                   # no bag open: nothing to wait for
                self.rec_through, self.rec_ignored = None, False
            elif self.rec_through is None or t != self.rec_through:
                self.rec_through, self.rec_ignored = t, False
                if self.held is not None:                # it moved: recorder_timeout_s counts from now
                    self.held = (self.held[0], time.monotonic())
            if self.held is not None and self.running and not self._recorder_behind():
                self._step_lockstep(self.held[0])

    def on_watchdog(self):
        with self.lock:
            if self.held is not None and time.monotonic() - self.held[1] > self.recorder_timeout:
                self.rec_ignored = True
                self.diag.problem("recorder_behind", f"lockstep: the recorder reported no progress for "
                                  f"{self.recorder_timeout:.2f} s (recorded up to t={self.rec_through * 1e-9:.3f} s, "
                                  f"plant at t={self.t_ns * 1e-9:.3f} s); stepping on without it", level="warn")
                if self.running:
                    self._step_lockstep(self.held[0])
                self.held = None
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

    def destroy_node(self):
        # the realtime thread publishes on its own: end its run and wait for it first, or its next
        # publish meets a destroyed publisher (an InvalidHandle traceback at every shutdown)
        with self.lock:
            self._run_gen += 1
        t = self._rt_thread
        if t is not None and t.is_alive() and t is not threading.current_thread():
            t.join(timeout=2.0)
        return super().destroy_node()

    # -- realtime -----------------------------------------------------------------------
    def _realtime_loop(self, gen: int):
        Ts = self.sim.Ts
        next_t = time.monotonic()
        with self.lock:
            self._publish_sample()
        while self.context.ok():
            next_t += Ts
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:
                next_t = time.monotonic()  # fell far behind: do not try to catch up
            with self.lock:
                if not self.running or gen != self._run_gen:
                    return
                if not self._advance(self._realtime_command()):
                    return
                self._publish_sample()

    def _realtime_command(self) -> np.ndarray:
        """The latest fresh command; zero torque when stale; a latched fault after
        fault_after_periods stale periods in a row."""
        if self.fault:
            return np.zeros(self.sim.n)
        if self.last_cmd is not None and time.monotonic() - self.last_cmd[2] <= self.command_timeout:
            self.stale_periods = 0
            return self.last_cmd[1]
        self.stale_periods += 1
        if self.fault_after and self.stale_periods >= self.fault_after:
            self.fault = True
            self.sim.hold(True)
            self.diag.set("error", None, fault="latched")
            self.diag.problem("fault_latched", f"realtime: {self.stale_periods} consecutive periods without a fresh "
                              f"command at t={self.t_ns * 1e-9:.3f} s: fault latched, zero torque"
                              + (", brakes on" if self.arm else "") + "; call plant/rearm to resume", level="error")
        else:
            self.diag.problem("command_stale", "realtime: no fresh command; applying safe torque 0")
        return np.zeros(self.sim.n)

    # -- services -----------------------------------------------------------------------
    def on_reset(self, req, resp):
        with self.lock:
            seed = self.noise_seed + self.reset_count
            self.sim.reset(seed)
            if self.fault:
                self.sim.hold(True)          # a reset restores the state, not a latched fault
            self._u_applied = self.sim.zero_effort()
            self._trip_reported = False
            self.reset_count += 1
            self.last_cmd = self.held = None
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
        why = ""
        if req.data:
            why = self._start()
        else:
            with self.lock:
                self.running = False
                self.awaiting_since = self.held = None
                self._set_status("paused")
        resp.success = not why
        resp.message = why or json.dumps({"t_ns": self.t_ns, "step": self.step_count, "running": self.running})
        return resp

    def on_rearm(self, req, resp):
        """Clear a latched realtime fault (brakes released); stepping resumes with plant/run."""
        with self.lock:
            was = self.fault
            self.fault = False
            self.stale_periods = 0
            self.last_cmd = None
            self.sim.hold(False)
            self.diag.set("ok", "fault cleared" if was else "no fault latched", fault="")
            self.diag.publish(stamp_from_ns(self.t_ns))
        resp.success = True
        resp.message = "fault cleared" if was else "no fault latched"
        self.get_logger().info(f"plant/rearm: {resp.message}")
        return resp


def main(args=None):
    run_node(PlantNode, "plant", args)


if __name__ == "__main__":
    main()
