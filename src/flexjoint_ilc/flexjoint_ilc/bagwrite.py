"""Iteration bag writer core (ROS-free): the sample-slot bookkeeping and IterationRecorder, which
turns one iteration's offered messages into a rosbag2/MCAP bag on the exact grid j = 0..N_s-1
(spec 06 §5.4-5.5). recorder_node.py feeds it from the graph; bagio.py reads the bags back.
"""
from __future__ import annotations

import json
from pathlib import Path

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.topic_names import absolute_name

from .bagio import (FOLLOWERS, SCHEMA_VERSION, SUMMARY_TOPIC, TYPESTORE, BagError, serialize, string_msg,
                    valid_stamp_ns, validate_meta)
from .mcapbag import CHUNK_BYTES, LIBRARY, BagWriteError, BagWriter


class _Slots:
    """Which samples of one stream are recorded, judged against the exact grid j = 0..N_s-1.

    Duplicates are per stream and per slot, so one bad stamp cannot shadow the samples after it.
    A sample more than AHEAD slots ahead of the stream's newest one is held back: if the stream
    then delivers that slot in order, the in-order sample wins (the held one is a conflict); if
    the stream passes the slot without it (it was lost), the held sample fills it. RUN held samples
    in a row mean the stream really jumped ahead (a gap of lost cycles): they are written."""

    AHEAD, RUN, PENDING_MAX = 10, 3, 256

    def __init__(self, n: int):
        self.filled = bytearray(n)
        self.count = 0
        self.newest = -1
        self.pending: dict[int, bytes] = {}
        self.duplicates = 0
        self.conflicts: list[int] = []
        self.late = 0

    def _fill(self, j, raw, out):
        self.filled[j] = 1
        self.count += 1
        if j < self.newest:
            self.late += 1
        out.append((j, raw))

    def offer(self, j: int, raw) -> list:
        out: list = []
        if self.filled[j]:
            self.duplicates += 1
            return out
        if j <= self.newest + self.AHEAD:
            if self.pending.pop(j, None) is not None:
                self.conflicts.append(j)
            self._fill(j, raw, out)
            self.newest = max(self.newest, j)
        elif j in self.pending:
            self.duplicates += 1
            return out
        else:
            self.pending[j] = raw
            if all((j - i) in self.pending for i in range(1, self.RUN)):
                for p in range(j - self.RUN + 1, j + 1):
                    self._fill(p, self.pending.pop(p), out)
                self.newest = j
            elif len(self.pending) > self.PENDING_MAX:
                p = min(self.pending)
                self._fill(p, self.pending.pop(p), out)
                self.newest = max(self.newest, p)
        if self.pending:
            self._release(self.newest, out)
        return out

    def _release(self, upto, out):
        for p in sorted(p for p in self.pending if p <= upto):
            raw = self.pending.pop(p)
            if self.filled[p]:
                self.conflicts.append(p)
            else:
                self._fill(p, raw, out)

    def flush_pending(self) -> list:
        out: list = []
        self._release(len(self.filled), out)
        return out


class IterationRecorder:
    """Writes one iteration bag: a window of N_s samples per stream starting at t0 (ROS-free core).

    `offer(topic, raw)` takes every message the recorder receives and decides: 1 kHz sample
    streams (meta sample_topics) and their followers (bias) and /clock are kept on the exact
    grid t0 + j·Ts inside the window, one message per slot; as-they-come streams (meta
    extra_topics, e.g. 100 Hz vision) inside the window; plan / desired when stamped t0;
    diagnostics always (a bad stamp is re-logged at the newest good one). Every message not
    recorded is counted by reason in the summary. `bag_names` maps code topic names to the
    bag's (absolute) names; `offered_qos` gives each topic's offered QoS profiles (rosbag2 v9 form).
    """

    def __init__(self, meta: dict, bag_names: dict | None = None, offered_qos: dict | None = None,
                 chunk_bytes: int = CHUNK_BYTES, max_age_s: float = 0.1):
        meta = validate_meta(meta)
        self.meta = meta
        self.path = Path(meta["bag_path"])
        self.t0 = int(meta["t0_ns"])
        self.Ts_ns = round(float(meta["Ts"]) * 1e9)
        self.N_s = int(meta["N_s"])
        self.t_end = self.t0 + (self.N_s - 1) * self.Ts_ns
        extra = dict(meta.get("extra_topics", {}))
        sample = [t for t in meta.get("sample_topics", ifc.SAMPLE_TOPICS)]
        self.kind: dict[str, str] = {t: "sample" for t in sample}
        self.types = {t: extra.get(t) or ifc.TYPES[t] for t in sample}
        for t, mt in extra.items():
            if t not in self.kind:
                self.kind[t], self.types[t] = "extra", mt
        for f, leader in FOLLOWERS.items():
            if leader in self.kind and f not in self.kind:
                self.kind[f], self.types[f] = "follower", ifc.TYPES[f]
        for t, k in ((ifc.CLOCK, "grid"), (ifc.PLAN, "latched"), (ifc.DESIRED, "latched"),
                     (ifc.ITERATION_META, "meta"), (ifc.DIAGNOSTICS, "diag"), (SUMMARY_TOPIC, "meta")):
            if t not in self.kind:
                self.kind[t], self.types[t] = k, ifc.TYPES.get(t, "std_msgs/msg/String")
        self.joint_names = list(meta.get("joint_names") or [])
        try:
            self.writer = BagWriter(self.path, TYPESTORE, chunk_bytes=chunk_bytes, max_age_s=max_age_s, custom_data={
                "flexjoint.recorder": LIBRARY, "flexjoint.state": "recording",
                "flexjoint.iteration_k": str(meta["iteration_k"]), "flexjoint.t0_ns": str(self.t0),
                "flexjoint.N_s": str(self.N_s)})
        except BagWriteError as e:
            raise BagError(str(e)) from None
        bag_names = bag_names or {}
        offered_qos = offered_qos or {}
        self.bag_names = {t: bag_names.get(t) or absolute_name(t) for t in self.kind}
        self.cids = {t: self.writer.add_topic(self.bag_names[t], self.types[t], offered_qos.get(t)) for t in self.kind}
        self.slots = {t: _Slots(self.N_s) for t, k in self.kind.items() if k in ("sample", "follower", "grid")}
        self._short = {t for t, k in self.kind.items() if k == "sample"}   # sample streams below N_s
        self.extra_last: dict[str, int] = {t: -1 for t, k in self.kind.items() if k == "extra"}
        self.latched_written: set[str] = set()
        self.dropped: dict[str, dict[str, int]] = {}       # reason -> topic -> count
        self.t_newest = self.t0
        self.joint_check: dict[str, list] = {}            # topic -> joint names missing in its first message
        self.closed = False
        self.summary: dict = {}
        self.writer.write(self.cids[ifc.ITERATION_META], self.t0,
                          serialize(string_msg(json.dumps(meta)), "std_msgs/msg/String"))
        self.writer.write_metadata()

    # -- bookkeeping
    def recorded_through(self) -> tuple[int, str]:
        """(stamp, stream): every sample stream holds its in-order samples up to this stamp (t0 - Ts
        before the first); the stream that is furthest behind."""
        j, topic = min(((s.newest, t) for t, s in self.slots.items() if self.kind[t] == "sample"),
                       default=(self.N_s - 1, None))
        return self.t0 + j * self.Ts_ns, topic

    @property
    def counts(self) -> dict:
        return {t: s.count for t, s in self.slots.items() if self.kind[t] == "sample"}

    def _drop(self, reason: str, topic: str) -> None:
        d = self.dropped.setdefault(reason, {})
        d[topic] = d.get(topic, 0) + 1

    def _write(self, topic, t, raw) -> None:
        self.writer.write(self.cids[topic], t, raw)
        if t > self.t_newest:
            self.t_newest = t

    def _check_joints(self, topic, raw) -> None:
        if not self.joint_names or self.types.get(topic) != "sensor_msgs/msg/JointState" or topic in self.joint_check:
            return
        try:
            names = list(TYPESTORE.deserialize_cdr(bytes(raw), "sensor_msgs/msg/JointState").name)
        except Exception:  # noqa: BLE001  garbled CDR: the reader will refuse the stream with its reason
            self.joint_check[topic] = ["<unreadable message>"]
            return
        self.joint_check[topic] = [n for n in self.joint_names if n not in names]

    # -- input
    def offer(self, topic: str, raw, t_ns: int | None = None) -> bool:
        """Record a received message if it belongs to this iteration; True if something was written."""
        if self.closed or topic not in self.kind:
            return False
        kind = self.kind[topic]
        t = valid_stamp_ns(raw) if t_ns is None else t_ns
        if kind == "diag":
            if t is None:
                self._drop("bad_stamp_relogged", topic)      # kept, at the newest good stamp
                t = self.t_newest
            self._write(topic, t, raw)
            return True
        if t is None:
            self._drop("bad_stamp", topic)
            return False
        if kind == "meta":
            return False
        if kind == "latched":
            if t != self.t0:
                self._drop("other_iteration", topic)
                return False
            if topic in self.latched_written:
                return False
            self.latched_written.add(topic)
            self._write(topic, t, raw)
            return True
        if t < self.t0 or t > self.t_end:
            self._drop("outside_window", topic)
            return False
        if kind == "extra":
            self.extra_last[topic] = max(self.extra_last[topic], t)
            self._write(topic, t, raw)
            return True
        d = t - self.t0
        if d % self.Ts_ns:
            self._drop("off_grid", topic)
            return False
        if kind == "sample" and topic not in self.joint_check:
            self._check_joints(topic, raw)
        s = self.slots[topic]
        j = d // self.Ts_ns
        if j == s.newest + 1 and not s.pending and not s.filled[j]:
            # the usual case, the next sample in order: what _Slots.offer does for it, inline
            s.filled[j] = 1
            s.count += 1
            s.newest = j
            self._write(topic, t, raw)
            if s.count >= self.N_s and kind == "sample":
                self._short.discard(topic)
            return True
        dup0 = s.duplicates
        out = s.offer(j, raw)
        if s.duplicates > dup0:
            # a second message for a sample already recorded (e.g. a controller's safe-torque
            # repeat while the loop stalled): the first one is what the plant applied
            self._drop("duplicate", topic)
        for j, r in out:
            self._write(topic, self.t0 + j * self.Ts_ns, r)
        if s.count >= self.N_s and kind == "sample":
            self._short.discard(topic)
        return bool(out)

    def flush(self) -> None:
        if not self.closed:
            self.writer.flush()

    # -- state
    def caught_up(self, tail_ns: int) -> bool:
        """Every as-they-come stream has delivered a message stamped within tail_ns of the last
        sample (a delayed sensor's final messages arrive after the 1 kHz streams complete), and
        every follower holds as many samples as its leader (the bias published after the last estimate)."""
        extras = all(t >= self.t_end - tail_ns for t in self.extra_last.values())
        followers = all(self.slots[f].count >= self.slots[FOLLOWERS[f]].count
                        for f, k in self.kind.items() if k == "follower")
        return extras and followers

    extras_caught_up = caught_up

    @property
    def complete(self) -> bool:
        return not self._short                   # every sample stream holds N_s (counts never fall)

    def status(self) -> dict:
        per = lambda attr: {t: getattr(s, attr) for t, s in self.slots.items() if getattr(s, attr)}   # noqa: E731
        return {"counts": self.counts,
                "followers": {t: s.count for t, s in self.slots.items() if self.kind[t] == "follower"},
                "dropped": self.dropped, "duplicates_dropped": per("duplicates"),
                "conflicts": {t: s.conflicts[:20] for t, s in self.slots.items() if s.conflicts},
                "late_filled": per("late"),
                "joint_names_missing": {t: m for t, m in self.joint_check.items() if m}}

    def close(self, reason: str = "") -> dict:
        """Write the iteration summary and finish the file; the writer is closed even if the
        summary fails, so a bag never stays half-open."""
        if self.closed:
            return self.summary
        try:
            for t, s in self.slots.items():
                for j, r in s.flush_pending():
                    self._write(t, self.t0 + j * self.Ts_ns, r)
            st = self.status()
            self.summary = {"schema_version": SCHEMA_VERSION, "iteration_k": self.meta["iteration_k"], "N_s": self.N_s,
                            **st, "dropped_outside_window": sum(self.dropped.get("outside_window", {}).values()),
                            "complete": self.complete, "abort_reason": reason}
            self._write(SUMMARY_TOPIC, self.t_end,
                        serialize(string_msg(json.dumps(self.summary)), "std_msgs/msg/String"))
        finally:
            self.closed = True
            self.writer.close({"flexjoint.state": "closed", "flexjoint.complete": str(self.complete).lower()})
        return self.summary
