"""Estimator node: load-side angle/velocity from motor encoder + gyro + accelerometers (seed ch. 3).

Thin ROS shell around flexjoint_estimation.kkf (spec 02 §4). Runs beside the control loop, not
inside it: it listens to joint_states and the two load IMU units, pairs samples by stamp, and
publishes load_estimate (JointState) and the bias estimates. Bad samples are skipped with a
diagnostic; time going backwards or ~/reset re-initialises the filter.
"""
from __future__ import annotations

import heapq
import math

import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.params import load_single_joint_config
from flexjoint_sim.rosutil import Diagnostics, declare, ns_from_stamp, qos_stream, run_node, wall_timer

from .kkf import KKF, KKFConfig, combine_accelerometers

FILTERS = ("kkf_ag", "kkf_a")


class EstimatorNode(Node):
    def __init__(self):
        super().__init__("estimator")
        self.joint_names = list(declare(self, "joint_names", ["joint1"], "estimated joint"))
        config_file = declare(self, "config_file", "", "model YAML for N and R_a (empty: packaged default)")
        self.filter_name = declare(self, "filter", "kkf_ag", "kkf_ag (gyro + accelerometers) | kkf_a")
        beta = declare(self, "beta", 1.0, "KKF pre-filter bandwidth factor, alpha = 2π·beta·f_b (spec 02 §4.2)")
        self.max_pending = int(declare(self, "max_pending", 2000, "samples kept waiting for a stream that stopped before they are skipped"))
        self.jump_ns = int(1e9 * declare(self, "time_jump_s", 0.5, "a stamp this far back means a restart: re-initialise"))
        if self.filter_name not in FILTERS:
            raise ValueError(f"filter must be one of {FILTERS}, got {self.filter_name!r}")
        cfg = load_single_joint_config(config_file or None)
        self.N = cfg.plant.N
        self.R_a = cfg.sensors.R_a
        self.use_gyro = self.filter_name == "kkf_ag"
        self.kkf = KKF(KKFConfig(N=self.N, beta=beta, use_gyro=self.use_gyro, Ts=cfg.Ts))
        self.initialised = False
        self.last_ns = -1
        self.pending: dict[int, dict] = {}
        self.order: list[int] = []     # heap of pending stamps
        self.last_seen: dict[str, int] = {}
        q = qos_stream()
        self.pub_est = self.create_publisher(JointState, ifc.LOAD_ESTIMATE, q)
        self.pub_bias = self.create_publisher(Imu, ifc.ESTIMATOR_BIAS, q)
        self.create_subscription(JointState, ifc.JOINT_STATES, lambda m: self.on_part("js", m), q)
        self.create_subscription(Imu, ifc.LOAD_IMU_1, lambda m: self.on_part("imu1", m), q)
        self.create_subscription(Imu, ifc.LOAD_IMU_2, lambda m: self.on_part("imu2", m), q)
        self.create_service(Trigger, ifc.ESTIMATOR_RESET, self.on_reset)
        self.diag = Diagnostics(self)
        self.diag.set("ok", "waiting for samples", filter=self.filter_name, samples=0)
        self.samples = 0
        wall_timer(self, 1.0, self.diag.publish)
        self.get_logger().info(f"estimator ready: {self.filter_name}, N={self.N}, R_a={self.R_a} m")

    def on_reset(self, req, resp):
        self.initialised = False
        self.pending.clear()
        self.order.clear()
        self.last_seen.clear()
        self.last_ns = -1
        resp.success, resp.message = True, "estimator reset; re-initialises on the next sample"
        self.diag.set("ok", "reset")
        return resp

    def on_part(self, kind: str, msg):
        t = ns_from_stamp(msg.header.stamp)
        if t <= self.last_ns:
            if t < self.last_ns - self.jump_ns:
                self.diag.problem("time_backwards", f"{kind} stamp {t * 1e-9:.6f} s is before the last processed "
                                                    f"{self.last_ns * 1e-9:.6f} s: re-initialising the filter")
                self.initialised = False
                self.pending.clear()
                self.order.clear()
                self.last_seen.clear()
                self.last_ns = -1
            else:
                self.diag.problem("late_sample", f"{kind} for t={t * 1e-9:.6f} s arrived after that sample was processed")
                return
        if t not in self.pending:
            self.pending[t] = {}
            heapq.heappush(self.order, t)
        self.pending[t][kind] = msg
        self.last_seen[kind] = max(self.last_seen.get(kind, -1), t)
        # process strictly in stamp order. Each topic arrives in order (reliable DDS), so a part is
        # lost once its stream has delivered a later stamp; a stream that stopped altogether is
        # given up after max_pending samples.
        while self.order:
            oldest = self.order[0]
            parts = self.pending[oldest]
            lost = all(self.last_seen.get(k, -1) > oldest for k in ("js", "imu1", "imu2") if k not in parts)
            if len(parts) == 3:
                heapq.heappop(self.order)
                self.process(oldest, self.pending.pop(oldest))
            elif lost or len(self.order) > self.max_pending:
                heapq.heappop(self.order)
                missing = {"js", "imu1", "imu2"} - set(self.pending.pop(oldest))
                self.diag.problem("missing_sample", f"no {sorted(missing)} for t={oldest * 1e-9:.6f} s; sample skipped")
                self.last_ns = max(self.last_ns, oldest)
            else:
                break

    def process(self, t: int, parts: dict):
        js, imu1, imu2 = parts["js"], parts["imu1"], parts["imu2"]
        if list(js.name) != self.joint_names or len(js.position) != 1:
            self.diag.problem("bad_state", f"joint_states {list(js.name)} do not match {self.joint_names}")
            return
        th_m = float(js.position[0]) * self.N
        acc = combine_accelerometers(imu1.linear_acceleration.x, imu2.linear_acceleration.x, self.R_a)  # Eq. (2.37)
        gyro = float(imu1.angular_velocity.z) if self.use_gyro else None
        if not all(math.isfinite(v) for v in (th_m, acc) + ((gyro,) if gyro is not None else ())):
            self.diag.problem("nonfinite_sample", f"non-finite sensor value at t={t * 1e-9:.6f} s; sample skipped")
            return
        if not self.initialised:
            self.kkf.reset(th_m)
            self.initialised = True
        try:
            est = self.kkf.step(th_m, acc, gyro)
        except ValueError as e:
            self.diag.problem("filter_rejected", f"filter rejected sample at t={t * 1e-9:.6f} s: {e}")
            return
        self.last_ns = t
        self.samples += 1
        out = JointState(name=self.joint_names, position=[float(est.theta_l)], velocity=[float(est.dtheta_l)])
        out.header = js.header
        self.pub_est.publish(out)
        b = Imu()
        b.header = js.header
        b.orientation_covariance[0] = -1.0
        b.angular_velocity.z = float(est.b_v) if est.b_v is not None and np.isfinite(est.b_v) else 0.0
        b.linear_acceleration.x = float(est.b_a)
        self.pub_bias.publish(b)
        if self.samples % 1000 == 0:
            self.diag.set("ok", "estimating", samples=self.samples, b_a=f"{est.b_a:.4g}", b_v=f"{b.angular_velocity.z:.4g}")


def main(args=None):
    run_node(EstimatorNode, "estimator", args)


if __name__ == "__main__":
    main()
