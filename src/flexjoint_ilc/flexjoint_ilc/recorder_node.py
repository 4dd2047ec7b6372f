"""Recorder node: writes each learning iteration to its own rosbag2/MCAP folder.

Subscribes to the iteration's streams as raw CDR (no deserialisation, like `ros2 bag record`) and
hands them to flexjoint_ilc.bagwrite.IterationRecorder. A valid ilc/iteration_meta message opens a bag
(at meta["bag_path"]); the bag closes by itself once every 1 kHz stream holds N_s samples and its
followers (the estimator's bias) and as-they-come streams have caught up, or on recorder/stop, or
after `stop_timeout_s` without progress (then it is marked incomplete).

Crash safety: small MCAP chunks handed to the OS as they fill and at least every `flush_period_s`
of wall time, metadata.yaml written at open and refreshed; a killed recording is made readable by
`recover BAG`. Bags follow rosbag2 conventions: the resolved (absolute) topic names, each topic's
offered QoS profiles as its publishers offer them, /clock, `ros_distro: jazzy`.

The node never dies on input: every handler catches and counts its errors (diagnostics
`count.handler_error.*`); malformed iteration metadata is refused with its reason (`count.bad_meta`)
and leaves a recording in progress alone; messages the core does not record are counted by reason
(`dropped.*`). State on `diagnostics`: state, iteration_k, bag, complete, counts, unmatched, and
while recording `recorded.<stream>` (samples recorded so far, 5 Hz).

Progress on `recorder/progress` (sensor_msgs/TimeReference, latched): time_ref = the stamp every
1 kHz stream is recorded up to and handed to the OS (the writer flushes before it publishes), source
= the bag path ('' when no bag is open), published at open, every PROGRESS_EVERY samples, on the
timer and at close. A lockstep plant does not run more than its `recorder_window` samples ahead of
it (flexjoint_sim.plant_node), so a SIGKILL loses at most that many samples.
"""
from __future__ import annotations

import functools
import json
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState, TimeReference
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.rosutil import (Diagnostics, advertise, declare, qos_latched, qos_sensor, qos_stream, run_node,
                                   stamp_from_ns, subscribe, wall_timer)
from flexjoint_sim.topic_names import absolute_name

from .bagio import SUMMARY_TOPIC, BagError, valid_stamp_ns, validate_meta
from .bagwrite import IterationRecorder
from .mcapbag import qos_entry

MSG_CLASSES = {"sensor_msgs/msg/JointState": JointState, "sensor_msgs/msg/Imu": Imu,
               "trajectory_msgs/msg/JointTrajectory": JointTrajectory, "std_msgs/msg/String": String,
               "diagnostic_msgs/msg/DiagnosticArray": DiagnosticArray, "rosgraph_msgs/msg/Clock": Clock}


PROGRESS_EVERY = 10      # samples between recorder/progress messages (a lockstep plant steps in such bursts)


def _import_msg(msgtype: str):
    """'geometry_msgs/msg/PointStamped' -> the rclpy message class."""
    import importlib
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _qos_v9(profile) -> dict:
    """rclpy QoSProfile -> rosbag2's metadata v9 entry."""
    def dur(d):
        ns = int(getattr(d, "nanoseconds", 0))
        return (ns // 1_000_000_000, ns % 1_000_000_000) if 0 < ns < 2**63 - 1 else None
    name = lambda p: getattr(p, "name", str(p)).lower()      # noqa: E731
    return qos_entry(history=name(profile.history), depth=profile.depth, reliability=name(profile.reliability),
                     durability=name(profile.durability), liveliness=name(profile.liveliness),
                     deadline=dur(profile.deadline), lifespan=dur(profile.lifespan),
                     lease=dur(profile.liveliness_lease_duration))


def guarded(handler: str):
    """A callback that counts and reports its exceptions instead of killing the node."""
    def deco(fn):
        @functools.wraps(fn)
        def wrapper(self, *args):
            try:
                return fn(self, *args)
            except Exception as e:  # noqa: BLE001  the recorder must outlive any input
                self.diag.problem(f"handler_error.{handler}", f"{handler} failed on its input: {type(e).__name__}: {e}",
                                  level="error")
                return None
        return wrapper
    return deco


class RecorderNode(Node):
    def __init__(self):
        super().__init__("recorder")
        self.stall_timeout = float(declare(self, "stop_timeout_s", 10.0,
                                           "close an iteration bag after this much wall time without new samples"))
        self.extra_tail_ns = int(float(declare(self, "extra_tail_s", 0.05,
                                               "an as-they-come stream (meta extra_topics, e.g. vision) is complete "
                                               "once it delivered a stamp this close to the last sample")) * 1e9)
        self.extra_grace = float(declare(self, "extra_grace_s", 1.0,
                                         "wall time to wait for as-they-come streams and followers "
                                         "after the 1 kHz streams complete"))
        chunk_kib = int(declare(self, "chunk_kib", 64, "MCAP chunk size (KiB): about what a SIGKILL can lose"))
        self.chunk_bytes = chunk_kib * 1024
        self.flush_period = float(declare(self, "flush_period_s", 0.1,
                                          "hand buffered samples to the OS at least this often (wall s)"))
        for name, v in (("stop_timeout_s", self.stall_timeout), ("extra_grace_s", self.extra_grace),
                        ("chunk_kib", chunk_kib), ("flush_period_s", self.flush_period)):
            if not v > 0:
                raise ValueError(f"parameter {name} must be > 0, got {v}")
        self.close_deadline = None
        self.rec: IterationRecorder | None = None
        self.latched: dict[str, tuple[int, bytes]] = {}
        self.last_progress = time.monotonic()
        self.reported_joints: set[str] = set()
        self.diag = Diagnostics(self)
        self.diag.set("ok", "idle", state="idle", iteration_k="", bag="", complete="")
        stream_topics = list(ifc.SAMPLE_TOPICS) + [ifc.ESTIMATOR_BIAS]
        self.stream_subs = {}
        for topic in stream_topics:
            cls = MSG_CLASSES[ifc.TYPES[topic]]
            self.stream_subs[topic] = subscribe(self, cls, topic, lambda raw, t=topic: self.on_stream(t, raw),
                                                qos_sensor(10000), raw=True)
        self._subscribed = set(stream_topics)
        self.stream_subs[ifc.CLOCK] = subscribe(
            self, Clock, ifc.CLOCK, lambda raw: self.on_stream(ifc.CLOCK, raw), qos_stream(1000), raw=True)
        self.other_subs = {}
        for topic in (ifc.PLAN, ifc.DESIRED):
            self.other_subs[topic] = subscribe(
                self, JointTrajectory, topic, lambda raw, t=topic: self.on_latched(t, raw), qos_latched(), raw=True)
        self.other_subs[ifc.DIAGNOSTICS] = subscribe(
            self, DiagnosticArray, ifc.DIAGNOSTICS, self.on_diag, qos_sensor(200), raw=True)
        self.other_subs[ifc.ITERATION_META] = subscribe(
            self, String, ifc.ITERATION_META, self.on_meta, qos_latched())
        self.create_service(Trigger, ifc.RECORDER_STOP, self.on_stop)
        self.pub_progress = advertise(self, TimeReference, ifc.RECORDER_PROGRESS, qos_latched())
        self._progress_msg = TimeReference()
        self._prog_t, self._laggard = None, None
        self._publish_progress(None)
        wall_timer(self, min(0.1, self.flush_period), self.on_timer)
        wall_timer(self, 1.0, self.on_diag_timer)
        self._last_flush = self._last_progress = time.monotonic()
        self.get_logger().info("recorder ready: waiting for ilc/iteration_meta")

    # ------------------------------------------------------------------ names and QoS for the bag
    def _bag_names(self) -> dict:
        subs = {**self.stream_subs, **self.other_subs}
        names = {t: s.topic_name for t, s in subs.items()}
        names.setdefault(SUMMARY_TOPIC, absolute_name(SUMMARY_TOPIC, self.get_namespace()))
        return names

    def _offered_qos(self, names: dict) -> dict:
        """Each topic's QoS as its publishers offer it (rosbag2 records the same); the profile
        this recorder asks for when no publisher is matched yet."""
        out = {}
        subs = {**self.stream_subs, **self.other_subs}
        for t, name in names.items():
            profiles = []
            try:
                for info in self.get_publishers_info_by_topic(name):
                    q = _qos_v9(info.qos_profile)
                    if q not in profiles:
                        profiles.append(q)
            except Exception:  # noqa: BLE001  graph queries may fail during shutdown; fall back below
                profiles = []
            if not profiles and t in subs:
                profiles = [_qos_v9(subs[t].qos_profile)]
            out[t] = profiles
        return out

    # ------------------------------------------------------------------ handlers
    @guarded("iteration_meta")
    def on_meta(self, msg: String):
        try:
            meta = validate_meta(json.loads(msg.data))
        except (ValueError, BagError) as e:
            text = f"iteration_meta refused: {e}" if isinstance(e, BagError) else f"iteration_meta is not JSON ({e})"
            self.diag.problem("bad_meta", text + "; ignored", level="error")
            return
        if self.rec is not None and not self.rec.closed:
            if self.rec.meta.get("bag_path") == meta.get("bag_path"):
                return
            self._close("superseded by a new iteration")
        self.close_deadline = None
        self.reported_joints = set()
        for topic, mtype in meta.get("extra_topics", {}).items():
            if topic not in self._subscribed:
                try:
                    cls = MSG_CLASSES.get(mtype) or _import_msg(mtype)
                except (ImportError, AttributeError, ValueError) as e:
                    self.diag.problem("cannot_subscribe", f"extra topic {topic}: no message class for {mtype} ({e}); "
                                      "recording without it", level="error")
                    continue
                self.stream_subs[topic] = subscribe(
                    self, cls, topic, lambda raw, t=topic: self.on_stream(t, raw), qos_sensor(10000), raw=True)
                self._subscribed.add(topic)
        names = self._bag_names()
        try:
            self.rec = IterationRecorder(meta, bag_names=names, offered_qos=self._offered_qos(names),
                                         chunk_bytes=self.chunk_bytes, max_age_s=self.flush_period)
        except (BagError, OSError) as e:
            self.rec = None
            self.diag.problem("cannot_open", f"cannot record iteration: {e}", level="error")
            self.diag.set("error", str(e), state="error", iteration_k=meta.get("iteration_k", ""))
            self.diag.publish()
            return
        # the plan and desired trajectory are latched and may have arrived before the metadata
        for topic, (t, raw) in self.latched.items():
            self.rec.offer(topic, raw, t)
        self._prog_t, self._laggard = None, None
        self._update_progress()
        self.last_progress = time.monotonic()
        self.diag.set("ok", f"recording iteration {meta['iteration_k']}", state="recording",
                      iteration_k=meta["iteration_k"], bag=str(self.rec.path), complete="false",
                      unmatched=self._unmatched())
        self.diag.publish()
        self.get_logger().info(f"recording iteration {meta['iteration_k']} -> {self.rec.path}")

    @guarded("latched")
    def on_latched(self, topic: str, raw: bytes):
        t = valid_stamp_ns(raw)
        if t is None:
            self.diag.problem("bad_stamp", f"{topic}: message without a valid stamp; ignored")
            return
        self.latched[topic] = (t, raw)
        if self.rec is not None and not self.rec.closed:
            self.rec.offer(topic, raw, t)

    # ------------------------------------------------------------------ progress (recorder/progress)
    def _publish_progress(self, t_ns):
        m = self._progress_msg
        m.header.stamp = m.time_ref = stamp_from_ns(max(0, t_ns or 0))
        m.source = str(self.rec.path) if t_ns is not None else ""
        self.pub_progress.publish(m)

    def _update_progress(self, timer: bool = False):
        """Flush and publish the progress if it moved PROGRESS_EVERY samples or completed; on the
        timer if it moved at all, else the same again (a best-effort reader may have lost it)."""
        t, self._laggard = self.rec.recorded_through()
        if t != self._prog_t and (timer or self._prog_t is None or self.rec.complete
                                  or t >= self._prog_t + PROGRESS_EVERY * self.rec.Ts_ns):
            self.rec.flush()          # what the progress reports is in the OS's hands: a kill keeps it
            self._last_flush = time.monotonic()
            self._prog_t = t
            self._publish_progress(t)
        elif timer:
            self._publish_progress(self._prog_t)

    @guarded("stream")
    def on_stream(self, topic: str, raw: bytes):
        if self.rec is None or self.rec.closed:
            return
        if self.rec.offer(topic, raw):
            self.last_progress = time.monotonic()
            if topic == self._laggard:                # only the stream furthest behind moves the progress
                self._update_progress()
            if self.rec.complete:
                if self.rec.caught_up(self.extra_tail_ns):
                    self._close("")
                elif self.close_deadline is None:      # delayed streams (vision) or the bias in flight
                    self.close_deadline = time.monotonic() + self.extra_grace

    @guarded("diagnostics")
    def on_diag(self, raw: bytes):
        if self.rec is not None and not self.rec.closed:
            self.rec.offer(ifc.DIAGNOSTICS, raw)

    def _close(self, reason: str):
        self.close_deadline = None
        rec = self.rec
        try:
            self._publish_progress(None)
        except Exception:  # noqa: BLE001  a failed publish (shutdown) must not keep the bag open
            pass
        try:
            s = rec.close(reason)
        except Exception as e:  # noqa: BLE001  the file is closed by the core in any case
            self.diag.problem("close_failed", f"closing {rec.path} failed: {type(e).__name__}: {e}", level="error")
            self.diag.set("error", f"iteration bag {rec.path} closed with an error", state="closed",
                          iteration_k=rec.meta["iteration_k"], bag=str(rec.path), complete="false")
            self.diag.publish()
            return
        level = "ok" if s["complete"] else "warn"
        msg = f"iteration {s['iteration_k']} closed: " + \
            ("complete" if s["complete"] else f"INCOMPLETE ({reason}) {s['counts']}")
        if s["complete"]:
            self.get_logger().info(msg)
        else:
            self.get_logger().warning(msg)
        self.diag.set(level, msg, state="closed", iteration_k=s["iteration_k"], bag=str(rec.path),
                      complete=str(s["complete"]).lower(), counts=json.dumps(s["counts"]))
        self._publish_drops()
        self.diag.publish()

    def _unmatched(self) -> str:
        # streams of this iteration without a matched publisher yet: DDS discovery is per pair of
        # nodes, so the campaign waits for this to be empty before it starts the plant
        return ",".join(t for t in self.rec.counts
                        if t not in self.stream_subs or self.stream_subs[t].get_publisher_count() == 0)

    def _publish_drops(self):
        if self.rec is None:
            return
        for reason, per in self.rec.dropped.items():
            self.diag.values[f"dropped.{reason}"] = str(sum(per.values()))
        for topic, missing in self.rec.joint_check.items():
            if missing and topic not in self.reported_joints:
                self.reported_joints.add(topic)
                self.diag.problem("missing_joint", f"{topic}: joints {missing} of the iteration are not in its "
                                  "JointState names; the trainer will refuse this stream")

    @guarded("timer")
    def on_timer(self):
        if self.rec is None or self.rec.closed:
            return
        now = time.monotonic()
        self._update_progress(timer=True)
        if now - self._last_flush >= self.flush_period:
            self.rec.flush()
            self._last_flush = now
        if now - self._last_progress >= 0.2:             # progress: samples recorded per stream so far
            self._last_progress = now
            self.diag.set(self.diag.level, None, **{f"recorded.{t}": c for t, c in self.rec.counts.items()})
            self.diag.publish()
        if self.close_deadline is not None and (self.rec.caught_up(self.extra_tail_ns)
                                                or time.monotonic() >= self.close_deadline):
            if not self.rec.caught_up(self.extra_tail_ns):
                st = self.rec.status()
                self.get_logger().warning(f"closing with as-they-come streams or followers behind: "
                                          f"{self.rec.extra_last} {st['followers']}")
            self._close("")
            return
        unmatched = self._unmatched()
        if unmatched != self.diag.values.get("unmatched"):
            self.diag.set(self.diag.level, None, unmatched=unmatched)
            self.diag.publish()
        if time.monotonic() - self.last_progress > self.stall_timeout:
            self._close(f"no new samples for {self.stall_timeout:.1f} s")

    @guarded("diagnostics_timer")
    def on_diag_timer(self):
        if self.rec is not None and not self.rec.closed:
            self._publish_drops()
        else:
            self._publish_progress(None)              # no bag open (repeated, as the progress is)
        self.diag.publish()

    def on_shutdown(self):
        if self.rec is not None and not self.rec.closed:
            self._close("recorder shut down")

    def on_stop(self, req, resp):
        try:
            if self.rec is None or self.rec.closed:
                resp.success, resp.message = True, "no open bag"
            else:
                self._close("stopped on request")
                resp.success, resp.message = True, json.dumps(self.rec.summary)
        except Exception as e:  # noqa: BLE001
            self.diag.problem("handler_error.stop", f"recorder/stop failed: {type(e).__name__}: {e}", level="error")
            resp.success, resp.message = False, f"{type(e).__name__}: {e}"
        return resp


def main(args=None):
    import os
    run_node(RecorderNode, "recorder", args, executor=os.environ.get("FLEXJOINT_RECORDER_EXECUTOR"))


if __name__ == "__main__":
    main()
