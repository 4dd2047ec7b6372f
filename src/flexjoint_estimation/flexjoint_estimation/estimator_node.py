"""Estimator node: load-side angle/velocity from motor encoder + gyro + accelerometers (seed ch. 3).

With ``robot:=fanuc_m16ib`` it is the six-joint estimator of seed ch. 5 instead (motor encoders +
the tool IMU; arm_estimator_node.ArmEstimatorShell, its parameters in arm_estimator_params).

Thin ROS shell around ``flexjoint_estimation.pipeline.EstimatorCore`` (spec 02 §3-§5): it turns
joint_states, load/imu_1, load/imu_2 (and effort_command for the DKF, optionally a separate gyro
topic) into plain numbers, pushes them into the core, and publishes what comes out:

  load_estimate        sensor_msgs/JointState  position = theta_l_hat, velocity = dtheta_l_hat
  load_estimate/bias   sensor_msgs/Imu         angular_velocity.z = b_v_hat, linear_acceleration.x = b_a_hat
  load_estimate/debug  sensor_msgs/JointState  name = pipeline.DEBUG_FIELDS, position = values
                                               (biases, variances, adapted R/Q diagonals, coasted),
                                               header.frame_id = the filter actually running
  diagnostics          every bad input / fallback / re-initialisation, counted by kind

All processing decisions (pairing, skipping, coasting, fallbacks, re-initialisation) are taken in
the ROS-free core from header stamps only, so ``replay offline`` over a bag gives the same numbers.
"""
from __future__ import annotations

import math
import time

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.paramspec import ConfigError
from flexjoint_sim.rosutil import (Diagnostics, advertise, qos_recorded, qos_sensor, run_node, stamp_from_ns,
                                   subscribe, wall_timer)

from .pipeline import DEBUG_FIELDS, PARAM_DOC, PARAM_RANGES, EstimatorCore, EstimatorSettings


READ_ONLY = ("gyro_topic",)


def _descriptor(k: str) -> ParameterDescriptor:
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange
    d = ParameterDescriptor(description=PARAM_DOC.get(k, ""), dynamic_typing=True,
                            read_only=k in READ_ONLY)
    r = PARAM_RANGES.get(k)
    if r is not None:
        if isinstance(r[0], int) and isinstance(r[1], int):
            d.integer_range = [IntegerRange(from_value=r[0], to_value=r[1], step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(r[0]), to_value=float(r[1]), step=0.0)]
    return d


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class EstimatorNode(Node):
    def __init__(self):
        super().__init__("estimator")
        from .arm_estimator_params import ROBOTS
        self.declare_parameter("robot", "single_joint", ParameterDescriptor(
            description=f"robot model: {' | '.join(ROBOTS)}", read_only=True))
        robot = self.get_parameter("robot").value
        if robot not in ROBOTS:
            raise ConfigError(f"robot {robot!r}: choose one of {ROBOTS}")
        self.robot = robot
        if robot == "fanuc_m16ib":          # seed ch. 5: six joints from the encoders + the tool IMU
            from .arm_estimator_node import ArmEstimatorShell
            self.arm = ArmEstimatorShell(self)
            return
        vals = {}
        for k, default in EstimatorSettings().to_mapping().items():
            try:
                self.declare_parameter(k, default, _descriptor(k))
            except Exception as e:          # rclpy's range / type refusals: one clear line, exit 2
                raise ValueError(f"parameter {k}: {e}") from None
            vals[k] = self.get_parameter(k).value
        self.settings = s = EstimatorSettings.from_mapping(vals)
        self.core = EstimatorCore(s)
        self._next = None                   # (settings, core) accepted at run time, applied between samples
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.joint_names = list(s.joint_names)
        self.debug_every = int(s.debug_every)
        q = qos_sensor()    # matches reliable and best-effort (sensor-data) publishers
        qr = qos_recorded()   # recorded streams: a late recorder still gets the first samples
        self.pub_est = advertise(self, JointState, ifc.LOAD_ESTIMATE, qr)
        self.pub_bias = advertise(self, Imu, ifc.ESTIMATOR_BIAS, qr)
        self.pub_dbg = advertise(self, JointState, ifc.ESTIMATOR_DEBUG, qr)
        push = self._push
        # every input is subscribed whatever the filter, so `filter` can change at run time (the
        # core ignores the streams its filter does not use)
        subscribe(self, JointState, ifc.JOINT_STATES,
                  lambda m: push("js", m, (m.name, m.position, m.velocity)), q)
        subscribe(self, Imu, ifc.LOAD_IMU_1, lambda m: push(
            "imu1", m, (m.angular_velocity.z, m.angular_velocity_covariance[0] != -1.0,
                        m.linear_acceleration.x)), q)
        subscribe(self, Imu, ifc.LOAD_IMU_2,
                  lambda m: push("imu2", m, m.linear_acceleration.x), q)
        if s.gyro_topic:
            subscribe(self, Imu, s.gyro_topic,
                      lambda m: push("gyro", m, m.angular_velocity.z), q)
        subscribe(self, JointState, ifc.COMMAND,
                  lambda m: push("cmd", m, (m.name, m.effort)), q)
        self.create_service(Trigger, ifc.ESTIMATOR_RESET, self.on_reset)
        # messages built once, refilled per sample
        self.m_est = JointState(name=self.joint_names)
        self.m_bias = Imu()
        self.m_bias.orientation_covariance[0] = -1.0
        self.m_dbg = JointState(name=list(DEBUG_FIELDS))
        self.diag = Diagnostics(self)
        self._last_report: dict[str, float] = {}
        self._last_problem = -1e9
        self.samples = 0
        self.diag.set("ok", "waiting for samples", filter=s.filter, mode=s.filter, samples=0,
                      joint=self.joint_names[0])
        wall_timer(self, 1.0, self.diag.publish)
        m = self.core.model
        self.get_logger().info(
            f"estimator ready: filter={s.filter}, N={m.N:g}, R_a={m.R_a:g} m, Ts={m.Ts:g} s, "
            f"adapt_R={s.adapt_R}, adapt_Q={s.adapt_Q}, nominal_scale='{s.nominal_scale}', "
            f"gyro from {s.gyro_topic or ifc.LOAD_IMU_1}")

    # ------------------------------------------------------------------ services
    def on_reset(self, req, resp):
        self.core.reset_all()
        resp.success, resp.message = True, "estimator reset; re-initialises on the next sample"
        self.diag.set("ok", "reset", mode=self.settings.filter)
        self.diag.publish()
        return resp

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params):
        """A run-time change is validated as a whole configuration (the same checks as at
        start-up) and applied between two samples, or refused with the reason: never accepted
        and ignored."""
        from rcl_interfaces.msg import SetParametersResult
        d = self.settings.to_mapping()
        for p in params:
            if p.name not in d:
                continue
            if p.name in READ_ONLY:
                return SetParametersResult(successful=False, reason=f"{p.name} is read-only: "
                                           "it sets a subscription at start-up; restart the node")
            d[p.name] = p.value
        try:
            s = EstimatorSettings.from_mapping(d)
            core = EstimatorCore(s)
        except (ValueError, FileNotFoundError, KeyError) as e:
            return SetParametersResult(successful=False, reason=str(e))
        self._next = (s, core)
        changed = ", ".join(f"{p.name}={p.value!r}" for p in params)
        self.get_logger().info(f"parameters accepted ({changed}): the estimator restarts with them "
                               "at the next sample (re-initialised from the motor encoder)")
        return SetParametersResult(successful=True)

    def _apply_next(self) -> None:
        s, core = self._next
        self._next = None
        self.settings, self.core = s, core
        self.joint_names = list(s.joint_names)
        self.m_est.name = self.joint_names
        self.debug_every = int(s.debug_every)
        self.diag.set("ok", f"parameters applied: filter {s.filter}", filter=s.filter, mode=s.filter)

    # ------------------------------------------------------------------ data path
    def _push(self, key: str, msg, data) -> None:
        if self._next is not None:          # a safe point: between two samples
            self._apply_next()
        core = self.core
        out = core.push(key, _ns(msg.header.stamp), data)
        if core.events:
            self._report_events()
        for e in out:
            self._publish(e)

    def _publish(self, e) -> None:
        st = stamp_from_ns(e.t_ns)
        m = self.m_est
        m.header.stamp = st
        m.position = [e.theta_l]
        m.velocity = [e.dtheta_l]
        self.pub_est.publish(m)
        b = self.m_bias
        b.header.stamp = st
        b.angular_velocity.z = e.b_v if math.isfinite(e.b_v) else 0.0
        b.linear_acceleration.x = e.b_a if math.isfinite(e.b_a) else 0.0
        self.pub_bias.publish(b)
        self.samples += 1
        n = self.samples
        if self.debug_every and n % self.debug_every == 0:
            d = self.m_dbg
            d.header.stamp = st
            d.header.frame_id = e.mode
            d.position = e.debug_values()
            self.pub_dbg.publish(d)
        if n % 1000 == 0:
            vals = dict(samples=n, mode=e.mode, b_a=f"{e.b_a:.5g}", b_v=f"{e.b_v:.5g}",
                        R_diag=" ".join(f"{r:.4g}" for r in e.R_diag),
                        Q_diag=" ".join(f"{q:.4g}" for q in e.Q_diag),
                        var_theta_l=f"{e.var_theta_l:.3g}")
            h = self.core.health()             # innovation statistics, the theta_m/N test
            if h.samples:
                vals.update(NIS=" ".join(f"{v:.3g}" for v in h.nis),
                            whiteness=" ".join(f"{v:+.2f}" for v in h.white),
                            R11_ratio=f"{h.r11_ratio:.3g}", follows_motor=str(h.follows_motor))
            if e.mode != self.settings.filter:
                self.diag.set("error", f"running fallback {e.mode} instead of {self.settings.filter} "
                                       "(a sensor stream is missing)", **vals)
            elif h.follows_motor:
                self.diag.set("warn", h.warning(), **vals)
            elif time.monotonic() - self._last_problem > 2.0:
                self.diag.set("ok", "estimating", **vals)
            else:
                self.diag.set(self.diag.level, None, **vals)

    def _report_events(self) -> None:
        """Each kind is published at once the first time, then at most every 0.5 s (counts
        always exact), so a flood of bad samples does not flood DDS or the log."""
        d = self.diag
        now = time.monotonic()
        for kind, level, text in self.core.events:
            self._last_problem = now
            if now - self._last_report.get(kind, -1e9) >= 0.5:
                self._last_report[kind] = now
                if level == "ok":
                    d.set("ok", text)
                else:
                    d.problem(kind, text, level)
                    continue
            d.counts[kind] = d.counts.get(kind, 0) + 1
            d.level, d.message = ("warn" if level == "ok" else level), text
        self.core.events.clear()


def main(args=None):
    run_node(EstimatorNode, "estimator", args)


if __name__ == "__main__":
    main()
