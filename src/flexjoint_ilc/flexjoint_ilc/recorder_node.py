"""Recorder node: writes each learning iteration to its own rosbag2/MCAP folder.

Subscribes to the iteration's streams as raw CDR (no deserialisation, like `ros2 bag record`) and
hands them to flexjoint_ilc.bagio.IterationRecorder. A new ilc/iteration_meta message opens a bag
(at meta["bag_path"]); the bag closes by itself once every 1 kHz stream holds N_s samples, or on
recorder/stop, or after `stop_timeout_s` without progress (then it is marked incomplete).
State is reported on `diagnostics` (values: state, iteration_k, bag, complete, counts).
"""
from __future__ import annotations

import json
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.rosutil import qos_recorded, Diagnostics, declare, qos_latched, qos_stream, run_node, wall_timer

from .bagio import BagError, IterationRecorder

MSG_CLASSES = {"sensor_msgs/msg/JointState": JointState, "sensor_msgs/msg/Imu": Imu,
               "trajectory_msgs/msg/JointTrajectory": JointTrajectory, "std_msgs/msg/String": String,
               "diagnostic_msgs/msg/DiagnosticArray": DiagnosticArray}


def _import_msg(msgtype: str):
    """'geometry_msgs/msg/PointStamped' -> the rclpy message class."""
    import importlib
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


class RecorderNode(Node):
    def __init__(self):
        super().__init__("recorder")
        self.stall_timeout = float(declare(self, "stop_timeout_s", 10.0, "close an iteration bag after this much wall time without new samples"))
        self.extra_tail_ns = int(float(declare(self, "extra_tail_s", 0.05,
                                               "an as-they-come stream (meta extra_topics, e.g. vision) is complete "
                                               "once it delivered a stamp this close to the last sample")) * 1e9)
        self.extra_grace = float(declare(self, "extra_grace_s", 1.0,
                                         "wall time to wait for as-they-come streams after the 1 kHz streams complete"))
        self.close_deadline = None
        self.rec: IterationRecorder | None = None
        self.latched: dict[str, tuple[int, bytes]] = {}
        self.last_progress = time.monotonic()
        self.diag = Diagnostics(self)
        self.diag.set("ok", "idle", state="idle", iteration_k="", bag="", complete="")
        stream_topics = [t for t in ifc.SAMPLE_TOPICS] + [ifc.ESTIMATOR_BIAS]
        self._subscribed = set(stream_topics)
        self.stream_subs = {}
        for topic in stream_topics:
            cls = MSG_CLASSES[ifc.TYPES[topic]]
            self.stream_subs[topic] = self.create_subscription(cls, topic, lambda raw, t=topic: self.on_stream(t, raw),
                                                               qos_recorded(10000), raw=True)
        for topic in (ifc.PLAN, ifc.DESIRED):
            self.create_subscription(JointTrajectory, topic, lambda raw, t=topic: self.on_latched(t, raw), qos_latched(), raw=True)
        self.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, self.on_diag, qos_stream(200), raw=True)
        self.create_subscription(String, ifc.ITERATION_META, self.on_meta, qos_latched())
        self.create_service(Trigger, ifc.RECORDER_STOP, self.on_stop)
        wall_timer(self, 0.1, self.on_timer)
        wall_timer(self, 1.0, self.diag.publish)
        self.get_logger().info("recorder ready: waiting for ilc/iteration_meta")

    def on_meta(self, msg: String):
        try:
            meta = json.loads(msg.data)
        except ValueError as e:
            self.diag.problem("bad_meta", f"iteration_meta is not JSON ({e}); ignored", level="error")
            return
        if self.rec is not None and not self.rec.closed:
            if self.rec.meta.get("bag_path") == meta.get("bag_path"):
                return
            self._close("superseded by a new iteration")
        try:
            self.rec = IterationRecorder(meta)
        except BagError as e:
            self.rec = None
            self.diag.problem("cannot_open", f"cannot record iteration: {e}", level="error")
            self.diag.set("error", str(e), state="error", iteration_k=meta.get("iteration_k", ""))
            self.diag.publish()
            return
        for topic, mtype in meta.get("extra_topics", {}).items():
            if topic not in self._subscribed:
                cls = MSG_CLASSES.get(mtype) or _import_msg(mtype)
                self.stream_subs[topic] = self.create_subscription(
                    cls, topic, lambda raw, t=topic: self.on_stream(t, raw), qos_recorded(10000), raw=True)
                self._subscribed.add(topic)
        # the plan and desired trajectory are latched and may have arrived before the metadata
        for topic, (t, raw) in self.latched.items():
            if t == self.rec.t0:
                self.rec.write_raw(topic, t, raw)
        self.last_progress = time.monotonic()
        unmatched = ",".join(t for t in self.rec.counts
                             if t not in self.stream_subs or self.stream_subs[t].get_publisher_count() == 0)
        self.diag.set("ok", f"recording iteration {meta['iteration_k']}", state="recording",
                      iteration_k=meta["iteration_k"], bag=str(self.rec.path), complete="false", unmatched=unmatched)
        self.diag.publish()
        self.get_logger().info(f"recording iteration {meta['iteration_k']} -> {self.rec.path}")

    def on_latched(self, topic: str, raw: bytes):
        from .bagio import stamp_ns_from_cdr
        t = stamp_ns_from_cdr(raw)
        self.latched[topic] = (t, raw)
        if self.rec is not None and not self.rec.closed and t == self.rec.t0:
            self.rec.write_raw(topic, t, raw)

    def on_stream(self, topic: str, raw: bytes):
        if self.rec is None or self.rec.closed:
            return
        if self.rec.offer(topic, raw):
            self.last_progress = time.monotonic()
            if self.rec.complete:
                if self.rec.extras_caught_up(self.extra_tail_ns):
                    self._close("")
                elif self.close_deadline is None:      # delayed streams (vision) still in flight
                    self.close_deadline = time.monotonic() + self.extra_grace

    def on_diag(self, raw: bytes):
        if self.rec is not None and not self.rec.closed:
            from .bagio import stamp_ns_from_cdr
            self.rec.write_raw(ifc.DIAGNOSTICS, stamp_ns_from_cdr(raw), raw)

    def _close(self, reason: str):
        self.close_deadline = None
        s = self.rec.close(reason)
        level = "ok" if s["complete"] else "warn"
        msg = f"iteration {s['iteration_k']} closed: " + ("complete" if s["complete"] else f"INCOMPLETE ({reason}) {s['counts']}")
        if s["complete"]:
            self.get_logger().info(msg)
        else:
            self.get_logger().warning(msg)
        self.diag.set(level, msg, state="closed", iteration_k=s["iteration_k"], bag=str(self.rec.path),
                      complete=str(s["complete"]).lower(), counts=json.dumps(s["counts"]))
        self.diag.publish()

    def on_timer(self):
        if self.rec is None or self.rec.closed:
            return
        if self.close_deadline is not None and (self.rec.extras_caught_up(self.extra_tail_ns)
                                                or time.monotonic() >= self.close_deadline):
            if not self.rec.extras_caught_up(self.extra_tail_ns):
                self.get_logger().warning(f"closing with as-they-come streams behind: {self.rec.extra_last}")
            self._close("")
            return
        # streams of this iteration without a matched publisher yet: DDS discovery is per pair of
        # nodes, so the campaign waits for this to be empty before it starts the plant
        unmatched = ",".join(t for t in self.rec.counts
                             if t not in self.stream_subs or self.stream_subs[t].get_publisher_count() == 0)
        if unmatched != self.diag.values.get("unmatched"):
            self.diag.set(self.diag.level, None, unmatched=unmatched)
            self.diag.publish()
        if time.monotonic() - self.last_progress > self.stall_timeout:
            self._close(f"no new samples for {self.stall_timeout:.1f} s")

    def on_shutdown(self):
        if self.rec is not None and not self.rec.closed:
            self.rec.close("recorder shut down")

    def on_stop(self, req, resp):
        if self.rec is None or self.rec.closed:
            resp.success, resp.message = True, "no open bag"
        else:
            self._close("stopped on request")
            resp.success, resp.message = True, json.dumps(self.rec.summary)
        return resp


def main(args=None):
    run_node(RecorderNode, "recorder", args)


if __name__ == "__main__":
    main()
