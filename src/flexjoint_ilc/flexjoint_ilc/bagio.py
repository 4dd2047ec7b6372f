"""Iteration bags: rosbag2 folders with MCAP storage, one per learning iteration (spec 06 §12.3-12.4).

ROS-free: written and read with the `rosbags` library (rosbag2 format, the layout `ros2 bag info`
and `ros2 bag play` read), from raw CDR bytes exactly as they crossed DDS. The trainer learns only
from what such a bag contains, so a bag recorded on a real robot is as good as a simulated one.
Samples are aligned by their header stamps: sample j has stamp t0 + j·Ts (never by receive time).
"""
from __future__ import annotations

import hashlib
import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from flexjoint_sim import interfaces as ifc

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
SCHEMA_VERSION = 1
SUMMARY_TOPIC = "ilc/iteration_summary"
RECORDED_TYPES = dict(ifc.TYPES)
RECORDED_TYPES.pop(ifc.CLOCK)
RECORDED_TYPES[SUMMARY_TOPIC] = "std_msgs/msg/String"


class BagError(RuntimeError):
    """An iteration bag that cannot be learned from (missing, truncated, foreign, inconsistent)."""


def stamp_ns_from_cdr(raw: bytes) -> int:
    """Header stamp of a CDR message whose first field is std_msgs/Header (4-byte encapsulation first)."""
    sec, nsec = struct.unpack_from("<iI", raw, 4)
    return sec * 1_000_000_000 + nsec


def serialize(msg, msgtype: str) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(msg, msgtype))


def string_msg(text: str):
    return TYPESTORE.types["std_msgs/msg/String"](data=text)


class IterationRecorder:
    """Writes one iteration bag: a window of N_s samples per stream starting at t0 (ROS-free core)."""

    def __init__(self, meta: dict, topics: dict[str, str] | None = None):
        for key in ("bag_path", "t0_ns", "Ts", "N_s", "iteration_k"):
            if key not in meta:
                raise BagError(f"iteration metadata lacks '{key}'")
        self.meta = meta
        self.path = Path(meta["bag_path"])
        if self.path.exists():
            raise BagError(f"bag path {self.path} already exists; refusing to overwrite a recorded iteration")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.t0 = int(meta["t0_ns"])
        self.Ts_ns = int(round(float(meta["Ts"]) * 1e9))
        self.N_s = int(meta["N_s"])
        self.t_end = self.t0 + (self.N_s - 1) * self.Ts_ns
        self.topics = dict(topics or RECORDED_TYPES)
        self.topics.update(meta.get("extra_topics", {}))        # e.g. the 6-DOF arm's IMU / vision
        sample_topics = meta.get("sample_topics", ifc.SAMPLE_TOPICS)
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.conns = {t: self.writer.add_connection(t, mt, typestore=TYPESTORE) for t, mt in self.topics.items()}
        self.counts = {t: 0 for t in sample_topics if t in self.topics}
        self.dropped = 0
        self.duplicates: dict[str, int] = {}
        self.last_stamp: dict[str, int] = {}
        # streams recorded "as they come" (e.g. 100 Hz vision): newest stamp written, per topic
        self.extra_last: dict[str, int] = {t: -1 for t in meta.get("extra_topics", {}) if t not in self.counts}
        self.closed = False
        self.write_raw(ifc.ITERATION_META, self.t0, serialize(string_msg(json.dumps(meta)), "std_msgs/msg/String"))

    def write_raw(self, topic: str, t_ns: int, raw: bytes) -> None:
        self.writer.write(self.conns[topic], int(t_ns), raw)

    def offer(self, topic: str, raw: bytes, t_ns: int | None = None) -> bool:
        """Write a stream sample if it lies in this iteration's window; True if written."""
        if self.closed or topic not in self.conns:
            return False
        t = stamp_ns_from_cdr(raw) if t_ns is None else t_ns
        if topic in self.counts:
            if t < self.t0 or t > self.t_end:
                self.dropped += 1
                return False
            if t <= self.last_stamp.get(topic, -1):
                # a second message for a sample already recorded (e.g. a controller's safe-torque
                # repeat while the loop stalled): the first one is what the plant applied
                self.duplicates[topic] = self.duplicates.get(topic, 0) + 1
                return False
            self.last_stamp[topic] = t
            self.counts[topic] += 1
        elif topic in self.extra_last and t > self.extra_last[topic]:
            self.extra_last[topic] = t
        self.write_raw(topic, t, raw)
        return True

    def extras_caught_up(self, tail_ns: int) -> bool:
        """Every as-they-come stream has delivered a message stamped within tail_ns of the last
        sample (a delayed sensor's final messages arrive after the 1 kHz streams complete)."""
        return all(t >= self.t_end - tail_ns for t in self.extra_last.values())

    @property
    def complete(self) -> bool:
        return all(c >= self.N_s for c in self.counts.values())

    def close(self, reason: str = "") -> dict:
        if self.closed:
            return self.summary
        self.summary = {"schema_version": SCHEMA_VERSION, "iteration_k": self.meta["iteration_k"],
                        "N_s": self.N_s, "counts": self.counts, "dropped_outside_window": self.dropped, "duplicates_dropped": self.duplicates,
                        "complete": self.complete, "abort_reason": reason}
        self.write_raw(SUMMARY_TOPIC, self.t_end,
                       serialize(string_msg(json.dumps(self.summary)), "std_msgs/msg/String"))
        self.writer.close()
        self.closed = True
        return self.summary


# ----------------------------------------------------------------------------------------------
@dataclass
class IterationRecord:
    """Arrays of one iteration, aligned by sample index j (rows) and joint (columns)."""
    path: Path
    meta: dict
    summary: dict
    desired: np.ndarray            # (N_s, n) desired load trajectory
    plan: np.ndarray               # (N_s, n) applied load-side plan
    plan_effort: np.ndarray        # (N_s, n) plan torque feedforward
    streams: dict = field(default_factory=dict)  # topic -> {"position": ..., ...}

    @property
    def Ts(self) -> float:
        return float(self.meta["Ts"])

    @property
    def N_s(self) -> int:
        return int(self.meta["N_s"])

    @property
    def k(self) -> int:
        return int(self.meta["iteration_k"])

    def content_hash(self) -> str:
        h = hashlib.sha256()
        for a in (self.desired, self.plan, self.plan_effort):
            h.update(np.ascontiguousarray(a).tobytes())
        for t in sorted(self.streams):
            for f in sorted(self.streams[t]):
                h.update(np.ascontiguousarray(self.streams[t][f]).tobytes())
        return h.hexdigest()


def _traj_arrays(msg, n):
    pos = np.array([p.positions for p in msg.points], dtype=float).reshape(len(msg.points), n)
    eff = np.zeros_like(pos)
    if any(len(p.effort) for p in msg.points):
        eff = np.array([p.effort for p in msg.points], dtype=float).reshape(pos.shape)
    return pos, eff


def _fields(msg, msgtype: str) -> dict:
    if msgtype == "sensor_msgs/msg/JointState":
        return {"position": np.asarray(msg.position, float), "velocity": np.asarray(msg.velocity, float),
                "effort": np.asarray(msg.effort, float)}
    if msgtype == "sensor_msgs/msg/Imu":
        return {"gyro_z": msg.angular_velocity.z, "acc_x": msg.linear_acceleration.x,
                "gyro_valid": float(msg.angular_velocity_covariance[0] != -1.0)}   # -1: no gyro (REP 145)
    raise BagError(f"unexpected stream type {msgtype}")


def read_iteration(path, streams=ifc.TRAINER_TOPICS, require_complete: bool = True) -> IterationRecord:
    """Read and validate one iteration bag. Raises BagError with a clear reason."""
    path = Path(path)
    if not (path / "metadata.yaml").is_file():
        raise BagError(f"{path} is not a rosbag2 folder (no metadata.yaml)")
    wanted = set(streams) | {ifc.ITERATION_META, ifc.PLAN, ifc.DESIRED, SUMMARY_TOPIC}
    raw_msgs: dict[str, list] = {}
    types: dict[str, str] = {}
    try:
        with AnyReader([path], default_typestore=TYPESTORE) as reader:
            conns = [c for c in reader.connections if c.topic in wanted]
            types = {c.topic: c.msgtype for c in conns}
            for conn, _t, raw in reader.messages(connections=conns):
                raw_msgs.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    except BagError:
        raise
    except Exception as e:  # rosbags raises several types for truncated / corrupt files
        raise BagError(f"cannot read bag {path}: {type(e).__name__}: {e}") from None
    if ifc.ITERATION_META not in raw_msgs:
        raise BagError(f"{path} has no {ifc.ITERATION_META}: not a flexjoint iteration bag")
    try:
        meta = json.loads(raw_msgs[ifc.ITERATION_META][0].data)
    except (ValueError, AttributeError) as e:
        raise BagError(f"{path}: iteration metadata is not valid JSON ({e})") from None
    if meta.get("schema_version") != SCHEMA_VERSION:
        raise BagError(f"{path}: schema_version {meta.get('schema_version')} != {SCHEMA_VERSION}")
    summary = json.loads(raw_msgs[SUMMARY_TOPIC][-1].data) if SUMMARY_TOPIC in raw_msgs else {}
    if require_complete and not summary:
        raise BagError(f"{path}: no iteration summary (recording was cut off)")
    N_s, n = int(meta["N_s"]), len(meta["joint_names"])
    t0, Ts_ns = int(meta["t0_ns"]), int(round(float(meta["Ts"]) * 1e9))
    for topic in (ifc.PLAN, ifc.DESIRED):
        if topic not in raw_msgs:
            raise BagError(f"{path}: no {topic} message")
    plan, plan_eff = _traj_arrays(raw_msgs[ifc.PLAN][-1], n)
    desired, _ = _traj_arrays(raw_msgs[ifc.DESIRED][-1], n)
    if plan.shape[0] != N_s or desired.shape[0] != N_s:
        raise BagError(f"{path}: plan/desired have {plan.shape[0]}/{desired.shape[0]} points, expected {N_s}")
    out_streams = {}
    problems = []
    for topic in streams:
        if topic in (ifc.ITERATION_META, ifc.PLAN, ifc.DESIRED):
            continue
        msgs = raw_msgs.get(topic, [])
        stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs], dtype=np.int64)
        j = (stamps - t0) // Ts_ns if len(msgs) else stamps
        ok = len(msgs) == N_s and np.array_equal(j, np.arange(N_s)) and np.all((stamps - t0) % Ts_ns == 0)
        if not ok:
            problems.append(f"{topic}: {len(msgs)} of {N_s} samples" + ("" if len(msgs) != N_s else " (stamps not contiguous)"))
            if require_complete:
                continue
        mt = types.get(topic)
        if not msgs:
            continue
        cols = [_fields(m, mt) for m in msgs]
        out_streams[topic] = {k: np.array([c[k] for c in cols], dtype=float).reshape(len(msgs), -1)
                              for k in cols[0] if np.size(cols[0][k]) > 0}
    if problems and require_complete:
        raise BagError(f"iteration bag {path} is incomplete: " + "; ".join(problems))
    return IterationRecord(path, meta, summary, desired, plan, plan_eff, out_streams)
