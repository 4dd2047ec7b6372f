"""End-effector estimator node: TCP pose, twist and acceleration at the IMU rate (seed ch. 4, MD-KKF).

Thin ROS shell around ``flexjoint_estimation.ee.stream.EEStream`` (spec 03 §5, §9): it turns
ee/imu (sensor_msgs/Imu, frame ee_imu) and vision/tcp (geometry_msgs/PointStamped, frame world,
stamped at capture) into plain numbers and publishes, per IMU sample,

  ee/mdkkf/odom          nav_msgs/Odometry  world -> tcp_est (parameter child_frame_id): pose.pose =
                         p^_TCP, quaternion of R^; twist in tcp axes (= IMU axes): linear R^T v^_TCP,
                         angular the gyro; covariances (6x6 row-major, rotations as world small
                         angles) from the MD-KKF's covariance
  ee/mdkkf/odom_offline  the off-line (recomputed) estimate of the instant offline_lag_ms back
  ee/mdkkf/accel         geometry_msgs/AccelWithCovarianceStamped: linear acceleration of the IMU
                         point, world axes; the angular part is not estimated (0, variance 1e6)
  /diagnostics           measured IMU rate, vision delay and period, every refused sample by kind

The initial orientation is the IMU's from the motor encoders at rest (joint_states, the model
YAML's kinematics, spec §5.8) or the parameter initial_orientation. Every decision is taken from
the header stamps in the ROS-free core.
"""
from __future__ import annotations

import time
from collections import deque

import numpy as np
from geometry_msgs.msg import AccelWithCovarianceStamped, PointStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.paramspec import ConfigError, Spec
from flexjoint_sim.rosutil import (Diagnostics, Parameters, advertise, ns_from_stamp, qos_recorded, qos_sensor,
                                   run_node, stamp_from_ns, subscribe, wall_timer)

from .ee.model import EESettings
from .ee.stream import EEStream, StreamSettings, warm_up

_D = EESettings()
_ANG_UNKNOWN = 1e6          # variance of the angular acceleration, which nothing estimates


def _rotation_check(v) -> str:
    R = np.asarray(v, float).reshape(3, 3)
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
        return "must be a rotation matrix (9 row-major values)"
    return ""


def _cov_check(v) -> str:
    try:
        EESettings(gyro_cov=np.asarray(v, float))
    except ValueError as e:
        return str(e).replace("gyro_cov", "covariance")
    return ""


SPECS = {s.name: s for s in (
    Spec("config_file", "", "arm model YAML for the lever arm, gravity and the encoder kinematics "
         "(empty: the packaged fanuc_m16ib.yaml)", read_only=True),
    Spec("lever_arm", [0.0, 0.0, 0.0], "r^b_TCP/wr, TCP from the IMU point in IMU axes (m; default: the model YAML)",
         length=3, lo=-5.0, hi=5.0, read_only=True),
    Spec("gravity", [0.0, 0.0, -9.81], "g^s, world (m/s^2; default: the model YAML)", length=3, lo=-20.0, hi=20.0,
         read_only=True),
    Spec("gyro_cov", _D.gyro_cov.ravel().tolist(), "Sigma_w per sample (rad/s)^2, 9 row-major",
         length=9, check=_cov_check, read_only=True),
    Spec("accel_cov", _D.accel_cov.ravel().tolist(), "Sigma_f per sample (m/s^2)^2, 9 row-major",
         length=9, check=_cov_check, read_only=True),
    Spec("position_cov", _D.position_cov.ravel().tolist(), "V of the vision sample (m^2), 9 row-major",
         length=9, check=_cov_check, read_only=True),
    Spec("P0_diag", _D.P0_diag.tolist(), "M(0) diagonal [dp, dv, psi] (spec §5.8)", length=9, lo=0.0, lo_open=True,
         hi=1e6, read_only=True),
    Spec("variant", "A", "A: open loop never reset (seed); B: reset after each correction (§5.11)",
         choices=("A", "B"), read_only=True),
    Spec("horizon_ms", 200.0, "oldest vision sample (stamp age) still fused", lo=1.0, hi=5000.0, read_only=True),
    Spec("offline_lag_ms", 50.0, "ee/mdkkf/odom_offline: the recomputed estimate this far back (0: off; "
         "< horizon_ms)", lo=0.0, hi=5000.0, read_only=True),
    Spec("rate_samples", 50, "IMU stamps the period is measured from", lo=3, hi=100000, read_only=True),
    Spec("stamp_tolerance", 0.25, "how far (IMU periods) a stamp may sit off the IMU grid", lo=0.0, hi=0.5,
         hi_open=True, read_only=True),
    Spec("max_imu_gap_ms", 20.0, "IMU gaps up to this long are filled with the previous sample; longer: restart",
         lo=0.0, hi=10000.0, read_only=True),
    Spec("vision_timeout_ms", 100.0, "no vision stamped within this long: 'vision_lost' (coasting)", lo=1.0,
         hi=1e6, read_only=True),
    Spec("vision_delay_warn_ms", 20.0, "a vision sample later than this is reported 'vision_late' (still fused)",
         lo=0.0, hi=1e6, read_only=True),
    Spec("orientation_source", "joint_states", "initial orientation: encoder FK at rest, or initial_orientation",
         choices=("joint_states", "parameter"), read_only=True),
    Spec("initial_orientation", [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "R0, IMU axes -> world, 9 row-major "
         "(orientation_source: parameter)", length=9, check=_rotation_check, read_only=True),
    Spec("rest_gyro_max", 0.05, "start only at rest: |mean gyro| below this (rad/s)", lo=0.0, lo_open=True, hi=10.0,
         read_only=True),
    Spec("rest_accel_tol", 0.3, "start only at rest: | |mean f| - |g| | below this (m/s^2)", lo=0.0, lo_open=True,
         hi=20.0, read_only=True),
    Spec("imu_frame", "ee_imu", "frame_id the IMU samples must carry ('' : any)", read_only=True),
    Spec("vision_frame", "world", "frame_id the vision samples must carry ('' : any)", read_only=True),
    # spec 03 §9.2: the estimate is its own frame, so a relay of the odometry to TF cannot fight
    # robot_state_publisher's world -> ... -> tcp (the URDF link)
    Spec("child_frame_id", "tcp_est", "child_frame_id of the odometry: the estimated TCP", read_only=True,
         check=lambda v: "" if v.strip() and v.strip() == v else "must be a non-empty frame name"),
    # spec 03 §9.4 asks sensor-data QoS for the 1 kHz outputs; a reliable writer serves best-effort
    # readers too (DDS request/offered rule), and a recorder subscribing reliable gets every sample
    Spec("output_qos", "reliable", "QoS of the outputs: reliable (transient-local, depth 5000: every reader, "
         "recorders get every sample) or sensor_data (best effort, depth 100: best-effort readers only)",
         choices=("reliable", "sensor_data"), read_only=True),
)}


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
        if v["offline_lag_ms"] >= v["horizon_ms"]:
            raise ConfigError(f"offline_lag_ms = {v['offline_lag_ms']} must be below horizon_ms = {v['horizon_ms']}")
        P.start(self._refuse)
        filt = dict(lever_arm=v["lever_arm"], gravity=v["gravity"], gyro_cov=v["gyro_cov"],
                    accel_cov=v["accel_cov"], position_cov=v["position_cov"], P0_diag=v["P0_diag"],
                    variant=v["variant"])
        self.stream_cfg = StreamSettings(
            filter=filt, horizon_s=v["horizon_ms"] * 1e-3, offline_lag_s=v["offline_lag_ms"] * 1e-3,
            rate_samples=v["rate_samples"], stamp_tolerance=v["stamp_tolerance"],
            max_gap_s=v["max_imu_gap_ms"] * 1e-3, vision_timeout_s=v["vision_timeout_ms"] * 1e-3,
            delay_warn_s=v["vision_delay_warn_ms"] * 1e-3, rest_gyro_max=v["rest_gyro_max"],
            rest_accel_tol=v["rest_accel_tol"])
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
        self._acc_cov = np.zeros((6, 6))
        self._acc_cov[3:, 3:] = _ANG_UNKNOWN * np.eye(3)
        self.diag = Diagnostics(self)
        self._last_report: dict[str, float] = {}
        self._last_problem = -1e9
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
        la = a.accel.accel.linear
        la.x, la.y, la.z = e.vec[85:88].tolist()
        self._acc_cov[:3, :3] = e.vec[88:97].reshape(3, 3)
        a.accel.covariance = self._acc_cov.ravel()
        self.pub_acc.publish(a)
        if o.offline is not None:
            self._fill(self.m_off, stamp_from_ns(o.offline_t_ns), o.offline)
            self.pub_off.publish(self.m_off)

    def _publish_diag(self) -> None:
        vals = self.core.values()
        if self.core.coasting:
            self.diag.set("warn", "vision lost: coasting on the IMU", **vals)
        elif self.core.started and time.monotonic() - self._last_problem > 2.0:
            self.diag.set("ok", "estimating", **vals)
        else:
            self.diag.set(self.diag.level, None, **vals)
        self.diag.publish()

    def _report(self) -> None:
        """Each kind is published at once the first time, then at most every 0.5 s (counts always
        exact), so a flood of bad samples does not flood DDS or the log."""
        d = self.diag
        now = time.monotonic()
        for kind, level, text in self.core.events:
            if level != "ok":
                self._last_problem = now
            if now - self._last_report.get(kind, -1e9) >= 0.5:
                self._last_report[kind] = now
                if level == "ok":
                    d.counts[kind] = d.counts.get(kind, 0) + 1
                    d.set(d.level if now - self._last_problem < 2.0 else "ok", text, **self.core.values())
                    self.get_logger().info(text)
                    d.publish()
                else:
                    d.set(d.level, None, **self.core.values())
                    d.problem(kind, text, level)
                continue
            d.counts[kind] = d.counts.get(kind, 0) + 1
            if level != "ok":
                d.level, d.message = level, text
        self.core.events.clear()


def usage() -> str:
    rows = [f"  {s.name} (default {s.default!r}{', ' + s.doc_range() if s.doc_range() else ''}): {s.description}"
            for s in SPECS.values()]
    return (__doc__ + "\nusage: ros2 run flexjoint_estimation ee_estimator_node [--ros-args -p name:=value ...]\n\n"
            "parameters (all read at start-up):\n" + "\n".join(rows) + "\n")


def main(args=None):
    import sys
    # args as rclpy.init takes them (and rosutil.help_requested reads them): argv[0] is the program
    argv = list(sys.argv if args is None else args)[1:]
    own = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in own or "--help" in own:
        print(usage())
        return
    run_node(EEEstimatorNode, "ee_estimator", args)


if __name__ == "__main__":
    main()
