"""End-effector estimator node: TCP pose, twist and acceleration at the IMU rate (seed ch. 4, MD-KKF).

Thin ROS shell around ``flexjoint_estimation.ee.stream.EEStream`` (spec 03 §5, §9): it turns
ee/imu (sensor_msgs/Imu, frame ee_imu) and vision/tcp (geometry_msgs/PointStamped, frame world,
stamped at capture) into plain numbers and publishes, per IMU sample,

  ee/mdkkf/odom          nav_msgs/Odometry  world -> tcp_est (parameter child_frame_id): pose.pose =
                         p^_TCP, quaternion of R^; twist in tcp axes (= IMU axes): linear R^T v^_TCP,
                         angular the gyro; covariances (6x6 row-major, rotations as world small
                         angles) from the MD-KKF's covariance
  ee/mdkkf/odom_offline  the off-line (recomputed) estimate of the instant offline_lag_ms back
  ee/mdkkf/accel         geometry_msgs/AccelWithCovarianceStamped, world axes: linear acceleration of
                         the TCP (the IMU's, plus alpha x r + w x (w x r) with the lever arm r), and
                         the angular acceleration alpha from the gyro difference over alpha_window_ms;
                         6x6 covariance, first order (ee/stream.py)
  /diagnostics           measured IMU rate, vision delay and period, every refused sample by kind

The initial orientation is the IMU's from the motor encoders at rest (joint_states, the model
YAML's kinematics, spec §5.8) or the parameter initial_orientation. Every decision is taken from
the header stamps in the ROS-free core.
"""
from __future__ import annotations

from collections import deque

import numpy as np
from geometry_msgs.msg import AccelWithCovarianceStamped, PointStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.paramspec import ConfigError
from flexjoint_sim.rosutil import (Diagnostics, EventReporter, Parameters, advertise, ns_from_stamp, qos_recorded,
                                   qos_sensor, run_node, stamp_from_ns, subscribe, wall_timer)

from .ee.stream import EEStream, StreamSettings, warm_up
from .ee_estimator_params import SPECS, help_requested


class EEEstimatorNode(Node):
    def __init__(self):
        super().__init__("ee_estimator")
        P = self.params = Parameters(self)
        v = {}
        v["config_file"] = P.declare(SPECS["config_file"])
        from .ee.robot import EEGeometry, load_config
        self.cfg = load_config(v["config_file"] or None)
        geo = EEGeometry.from_config(self.cfg)
        for name in SPECS:
            if name == "config_file":
                continue
            default = {"lever_arm": geo.lever_arm.tolist(), "gravity": geo.gravity.tolist()}.get(name)
            v[name] = P.declare(SPECS[name], default=default)
        for name in ("offline_lag_ms", "alpha_window_ms"):
            if v[name] >= v["horizon_ms"]:
                raise ConfigError(f"{name} = {v[name]} must be below horizon_ms = {v['horizon_ms']}")
        P.start(self._refuse)
        filt = dict(lever_arm=v["lever_arm"], gravity=v["gravity"], gyro_cov=v["gyro_cov"],
                    accel_cov=v["accel_cov"], position_cov=v["position_cov"], P0_diag=v["P0_diag"],
                    variant=v["variant"])
        self.stream_cfg = StreamSettings(
            filter=filt, horizon_s=v["horizon_ms"] * 1e-3, offline_lag_s=v["offline_lag_ms"] * 1e-3,
            rate_samples=v["rate_samples"], stamp_tolerance=v["stamp_tolerance"],
            max_gap_s=v["max_imu_gap_ms"] * 1e-3, vision_timeout_s=v["vision_timeout_ms"] * 1e-3,
            delay_warn_s=v["vision_delay_warn_ms"] * 1e-3, rest_gyro_max=v["rest_gyro_max"],
            rest_accel_tol=v["rest_accel_tol"], alpha_window_s=v["alpha_window_ms"] * 1e-3)
        self.v = v
        warm_up(self.stream_cfg)                 # compile / load the kernels before reporting ready
        self.core = EEStream(self.stream_cfg, self._orientation_at)
        self._js = deque(maxlen=2000)            # (stamp_ns, names, positions) for R0
        self._kin = None
        q = qos_sensor()
        qr = qos_recorded() if v["output_qos"] == "reliable" else qos_sensor(100)
        self.pub_odom = advertise(self, Odometry, ifc.EE_ODOM, qr)
        self.pub_off = advertise(self, Odometry, ifc.EE_ODOM_OFFLINE, qr)
        self.pub_acc = advertise(self, AccelWithCovarianceStamped, ifc.EE_ACCEL, qr)
        subscribe(self, Imu, ifc.EE_IMU, self.on_imu, q)
        subscribe(self, PointStamped, ifc.VISION, self.on_vision, q)
        if v["orientation_source"] == "joint_states":
            subscribe(self, JointState, ifc.JOINT_STATES, self.on_joint_states, q)
        self.create_service(Trigger, ifc.EE_ESTIMATOR_RESET, self.on_reset)
        self.m_odom, self.m_off = Odometry(), Odometry()
        for m in (self.m_odom, self.m_off):
            m.header.frame_id = "world"
            m.child_frame_id = v["child_frame_id"]
        self.m_acc = AccelWithCovarianceStamped()
        self.m_acc.header.frame_id = "world"
        self.diag = Diagnostics(self)
        self.events = EventReporter(self.diag, self.get_logger())
        self.diag.set("ok", "measuring the IMU rate", **self.core.values())
        wall_timer(self, 1.0, self._publish_diag)
        self.get_logger().info(
            f"ee_estimator ready: lever arm {np.round(v['lever_arm'], 4).tolist()} m, variant {v['variant']}, "
            f"horizon {v['horizon_ms']:g} ms, initial orientation from {v['orientation_source']}")

    def _refuse(self, changes):
        raise ValueError("the ee_estimator's parameters are read at start-up: restart the node")

    # ------------------------------------------------------------------ inputs
    def on_joint_states(self, msg: JointState) -> None:
        if self.core.started:                     # R0 is read once, at the start
            if self._js:
                self._js.clear()
            return
        self._js.append((ns_from_stamp(msg.header.stamp), tuple(msg.name), np.asarray(msg.position, float)))

    def _orientation_at(self, t_ns: int):
        """R0 at stamp t: the parameter, or FK of the joint_states sample nearest t (motor encoders,
        static deflection removed, ImuKinematics.rest_orientation)."""
        if self.v["orientation_source"] == "parameter":
            return np.asarray(self.v["initial_orientation"], float).reshape(3, 3)
        if not self._js:
            return None
        ts, names, q = min(self._js, key=lambda x: abs(x[0] - t_ns))
        want = list(self.cfg.joint_names)
        if not set(want) <= set(names) or len(q) != len(names) or not np.isfinite(q).all():
            self.core.events.append(("bad_joint_states", "warn", f"joint_states {list(names)} do not give the "
                                     f"model's joints {want} (finite): no initial orientation"))
            return None
        if self._kin is None:
            from .ee.robot import ImuKinematics
            self._kin = ImuKinematics(self.cfg)
        return self._kin.rest_orientation(q[[names.index(n) for n in want]])

    def on_imu(self, msg: Imu) -> None:
        if self.v["imu_frame"] and msg.header.frame_id != self.v["imu_frame"]:
            self.core.events.append(("imu_wrong_frame", "error", f"IMU sample in frame '{msg.header.frame_id}', "
                                     f"expected '{self.v['imu_frame']}': refused"))
            self._report()
            return
        a, f = msg.angular_velocity, msg.linear_acceleration
        outs = self.core.imu(ns_from_stamp(msg.header.stamp), (a.x, a.y, a.z), (f.x, f.y, f.z))
        for o in outs:
            self._publish(o)
        if self.core.events:
            self._report()

    def on_vision(self, msg: PointStamped) -> None:
        if self.v["vision_frame"] and msg.header.frame_id != self.v["vision_frame"]:
            self.core.events.append(("vision_wrong_frame", "error", f"vision sample in frame "
                                     f"'{msg.header.frame_id}', expected '{self.v['vision_frame']}': refused"))
        else:
            p = msg.point
            self.core.vision(ns_from_stamp(msg.header.stamp), (p.x, p.y, p.z))
        if self.core.events:
            self._report()

    def on_reset(self, req, resp):
        self.core.reset()
        resp.success, resp.message = True, "ee_estimator reset: measuring the IMU rate again"
        self.diag.set("ok", "reset")
        self.diag.publish()
        return resp

    # ------------------------------------------------------------------ outputs
    def _fill(self, m: Odometry, st, e) -> None:
        v = e.vec                                 # ee.stream.SL: one compiled call made all of it
        m.header.stamp = st
        p, o = m.pose.pose.position, m.pose.pose.orientation
        p.x, p.y, p.z = v[0:3].tolist()
        o.x, o.y, o.z, o.w = v[3:7].tolist()
        m.pose.covariance = v[7:43]
        lin, ang = m.twist.twist.linear, m.twist.twist.angular
        lin.x, lin.y, lin.z = v[43:46].tolist()
        ang.x, ang.y, ang.z = v[46:49].tolist()
        m.twist.covariance = v[49:85]

    def _publish(self, o) -> None:
        st = stamp_from_ns(o.t_ns)
        e = o.rt
        self._fill(self.m_odom, st, e)
        self.pub_odom.publish(self.m_odom)
        a = self.m_acc
        a.header.stamp = st
        la, aa = a.accel.accel.linear, a.accel.accel.angular
        la.x, la.y, la.z = e.vec[109:112].tolist()            # Est slices a_tcp, alpha, accel6_cov
        aa.x, aa.y, aa.z = e.vec[112:115].tolist()
        a.accel.covariance = e.vec[115:151]
        self.pub_acc.publish(a)
        if o.offline is not None:
            self._fill(self.m_off, stamp_from_ns(o.offline_t_ns), o.offline)
            self.pub_off.publish(self.m_off)

    def _publish_diag(self) -> None:
        vals = self.core.values()
        if self.core.coasting:
            self.diag.set("warn", "vision lost: coasting on the IMU", **vals)
        elif self.core.started and self.events.quiet():
            self.diag.set("ok", "estimating", **vals)
        else:
            self.diag.set(self.diag.level, None, **vals)
        self.diag.publish()

    def _report(self) -> None:
        self.events.report(self.core.events, self.core.values())


def main(args=None):
    if help_requested(args):
        return
    run_node(EEEstimatorNode, "ee_estimator", args)


if __name__ == "__main__":
    main()
