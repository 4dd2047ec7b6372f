"""`estimator_node` with robot:=fanuc_m16ib: six load-side joints and the TCP from the motor encoders and
the tool IMU, live (seed ch. 5, spec 04 §5-§8.4; stage D = FK of the estimate).

Thin ROS shell around ``flexjoint_estimation.arm.stream.ArmStream``: it turns joint_states (motor
encoders in load-side scale, effort = applied motor torque) and ee/imu into plain numbers and
publishes, per sample:

  load_estimate            sensor_msgs/JointState  the model's joints: position = q_l hat, velocity = qd_l hat
  load_estimate/detail     sensor_msgs/JointState  name = '<joint>/<field>' (ddq, var_q, var_dq, var_ddq),
                                                   position = values (var_ddq: the acceleration-input
                                                   variance the joint filter assumes, Q[1,1] / dt^2)
  load_estimate/tcp        nav_msgs/Odometry       world -> child_frame_id: pose = FK of the estimate,
                                                   twist in the TCP axes; covariances J diag(var) J^T
                                                   (6x6 row-major; rotations as world small angles for
                                                   the pose, TCP axes for the twist)
  load_estimate/tcp_accel  geometry_msgs/AccelWithCovarianceStamped  world: J qdd + J' qd, J diag(var_ddq) J^T
  /diagnostics             measured rate, samples, lost (predicted across), refused, IMU held, re-inits

Every decision (pairing, rate, gaps, refusals) is taken in the ROS-free core from the header stamps,
so `replay offline --robot fanuc_m16ib` gives the same numbers from the same samples.
"""
from __future__ import annotations

import json

import numpy as np
from geometry_msgs.msg import AccelWithCovarianceStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.paramspec import ConfigError
from flexjoint_sim.rosutil import (Diagnostics, EventReporter, Parameters, advertise, ns_from_stamp, qos_recorded,
                                   qos_sensor, stamp_from_ns, subscribe, wall_timer)

from .arm_estimator_params import SPECS

FIELDS = ("ddq", "var_q", "var_dq", "var_ddq")


def _quat(R) -> tuple:
    """(x, y, z, w) of a rotation matrix (Pinocchio's conversion)."""
    import pinocchio as pin
    q = pin.Quaternion(R)
    return q.x, q.y, q.z, q.w


class ArmEstimatorShell:
    """The arm estimator's subscriptions, publishers and diagnostics on an existing node (the
    `estimator` node chooses it by its robot parameter)."""

    def __init__(self, node):
        self.node = node
        P = self.params = Parameters(node)
        v = {}
        v["config_file"] = P.declare(SPECS["config_file"])
        from .arm.em import JointCov
        from .arm.estimator import ArmSettings
        from .arm.live import warm_up
        from .arm.model import ArmKinematics, StageANominal, load_config
        from .arm.stream import ArmStream, ArmStreamSettings
        cfg = load_config(v["config_file"] or None)
        for name in SPECS:
            if name != "config_file":
                v[name] = P.declare(SPECS[name], default=list(cfg.joint_names) if name == "joint_names" else None)
        P.start(self._refuse)
        names = [str(j) for j in v["joint_names"]]
        if len(names) != cfg.n or len(set(names)) != cfg.n or not all(names):
            raise ConfigError(f"joint_names {names}: the model has {cfg.n} joints (distinct, non-empty names)")
        covs = None
        if v["covariances_file"]:
            try:
                d = json.loads(open(v["covariances_file"], encoding="utf-8").read())
                covs = [JointCov(np.zeros(2), np.diag([1e-8, 1e-6]), np.array(c["Q"], float), float(c["R"]))
                        for c in d["covariances"]]
            except (OSError, ValueError, KeyError, TypeError) as e:
                raise ConfigError(f"covariances_file {v['covariances_file']!r}: {e} (write one with "
                                  "`replay offline BAG --robot fanuc_m16ib`)") from None
            if len(covs) != cfg.n or any(c.Q.shape != (2, 2) for c in covs):
                raise ConfigError(f"covariances_file {v['covariances_file']!r}: needs {cfg.n} joints of 2x2 Q")
        elif v["mode"] == "online_fix":
            raise ConfigError("mode online_fix keeps pre-tuned Q, R: give covariances_file (written by "
                              "`replay offline BAG --robot fanuc_m16ib`), or run mode online")
        s = ArmSettings(mode=v["mode"], sensor_config=v["sensor_config"], lpf_online_hz=v["lpf_online_hz"],
                        stage_a_lpf_hz=v["stage_a_lpf_hz"], stage_a_friction=v["stage_a_friction"], N_Q=v["N_Q"],
                        N_R=v["N_R"], covariances=covs)
        self.ss = ArmStreamSettings(s, rate_samples=v["rate_samples"], stamp_tolerance=v["stamp_tolerance"],
                                    max_coast=v["max_coast_samples"], max_wait=v["max_wait_samples"],
                                    imu_offset_ns=int(round(v["imu_offset_ms"] * 1e6)))
        warm_up()                                  # compile / load the live kernels before reporting ready
        kin = ArmKinematics(cfg)
        self.core = ArmStream(self.ss, StageANominal.from_config(cfg), kin, names)
        self.v, self.names = v, names
        q = qos_sensor()
        qr = qos_recorded() if v["output_qos"] == "reliable" else qos_sensor(100)
        self.pub_js = advertise(node, JointState, ifc.LOAD_ESTIMATE, qr)
        self.pub_det = advertise(node, JointState, ifc.ARM_ESTIMATE_DETAIL, qr)
        self.pub_tcp = advertise(node, Odometry, ifc.ARM_ESTIMATE_TCP, qr)
        self.pub_acc = advertise(node, AccelWithCovarianceStamped, ifc.ARM_ESTIMATE_TCP_ACCEL, qr)
        subscribe(node, JointState, ifc.JOINT_STATES, self.on_joint_states, q)
        subscribe(node, Imu, ifc.EE_IMU, self.on_imu, q)
        node.create_service(Trigger, ifc.ESTIMATOR_RESET, self.on_reset)
        self.m_js = JointState(name=names)
        self.m_det = JointState(name=[f"{j}/{f}" for f in FIELDS for j in names])
        self.m_tcp = Odometry()
        self.m_tcp.header.frame_id = "world"
        self.m_tcp.child_frame_id = v["child_frame_id"]
        self.m_acc = AccelWithCovarianceStamped()
        self.m_acc.header.frame_id = "world"
        self._T = np.zeros((6, 6))
        self.diag = Diagnostics(node)
        self.events = EventReporter(self.diag, node.get_logger())
        self.diag.set("ok", "measuring the joint_states rate", robot="fanuc_m16ib", **self.core.values())
        wall_timer(node, 1.0, self._publish_diag)
        node.get_logger().info(
            f"estimator ready: robot fanuc_m16ib, joints {names}, mode {v['mode']}, sensor_config "
            f"{v['sensor_config']}, stage A friction {v['stage_a_friction']}, Q/R from "
            f"{v['covariances_file'] or 'spec 04 §8.6 start values'}")

    def _refuse(self, changes):
        raise ValueError("the arm estimator's parameters are read at start-up: restart the node")

    # ------------------------------------------------------------------ inputs
    def on_joint_states(self, msg: JointState) -> None:
        outs = self.core.joint_state(ns_from_stamp(msg.header.stamp), msg.name, msg.position, msg.velocity,
                                     msg.effort)
        for o in outs:
            self._publish(o)
        if self.core.events:
            self._report()

    def on_imu(self, msg: Imu) -> None:
        if self.v["imu_frame"] and msg.header.frame_id != self.v["imu_frame"]:
            self.core.event("imu_wrong_frame", "error", f"ee/imu sample in frame '{msg.header.frame_id}', "
                            f"expected '{self.v['imu_frame']}': refused")
        else:
            w, f = msg.angular_velocity, msg.linear_acceleration
            for o in self.core.imu(ns_from_stamp(msg.header.stamp), (w.x, w.y, w.z), (f.x, f.y, f.z)):
                self._publish(o)
        if self.core.events:
            self._report()

    def on_reset(self, req, resp):
        self.core.reset()
        resp.success, resp.message = True, "estimator reset: measuring the joint_states rate again"
        self.diag.set("ok", "reset")
        self.diag.publish()
        return resp

    # ------------------------------------------------------------------ outputs
    def _publish(self, o) -> None:
        st = stamp_from_ns(o.t_ns)
        m = self.m_js
        m.header.stamp = st
        m.position = o.q.tolist()
        m.velocity = o.dq.tolist()
        self.pub_js.publish(m)
        d = self.m_det
        d.header.stamp = st
        d.position = np.concatenate((o.ddq, o.var_q, o.var_dq, o.var_ddq)).tolist()
        self.pub_det.publish(d)
        t = self.m_tcp
        t.header.stamp = st
        p, q = t.pose.pose.position, t.pose.pose.orientation
        p.x, p.y, p.z = o.p.tolist()
        q.x, q.y, q.z, q.w = _quat(o.R)
        t.pose.covariance = o.pose_cov.ravel().tolist()
        T = self._T                                # twist in the TCP axes (nav_msgs/Odometry convention)
        T[:3, :3] = T[3:, 3:] = o.R.T
        tw = T @ o.twist
        t.twist.twist.linear.x, t.twist.twist.linear.y, t.twist.twist.linear.z = tw[:3].tolist()
        t.twist.twist.angular.x, t.twist.twist.angular.y, t.twist.twist.angular.z = tw[3:].tolist()
        t.twist.covariance = (T @ o.twist_cov @ T.T).ravel().tolist()
        self.pub_tcp.publish(t)
        a = self.m_acc
        a.header.stamp = st
        a.accel.accel.linear.x, a.accel.accel.linear.y, a.accel.accel.linear.z = o.accel[:3].tolist()
        a.accel.accel.angular.x, a.accel.accel.angular.y, a.accel.accel.angular.z = o.accel[3:].tolist()
        a.accel.covariance = o.accel_cov.ravel().tolist()
        self.pub_acc.publish(a)

    def _publish_diag(self) -> None:
        vals = self.core.values()
        if self.core.started and self.events.quiet():
            self.diag.set("ok", "estimating", **vals)
        else:
            self.diag.set(self.diag.level, None, **vals)
        self.diag.publish()

    def _report(self) -> None:
        self.events.report(self.core.events, self.core.values())
