"""Iteration bags: rosbag2 folders with MCAP storage, one per learning iteration (spec 06 §12.3-12.4).

ROS-free. Written by the recorder core (`IterationRecorder`, over the crash-safe
`flexjoint_ilc.mcapbag.BagWriter`) from raw CDR bytes exactly as they crossed DDS; read by
`read_iteration` with the `rosbags` library. The trainer learns only from what such a bag contains,
so a bag recorded on a real robot, also one `ros2 bag record` wrote, is as good as a simulated one.

Conventions (rosbag2, DESIGN §6): topic names in the bag are absolute (`/joint_states`,
`/my_robot/joint_states`), the readers accept relative, absolute and namespaced names
(`flexjoint_sim.topic_names`); joints are taken by name from each message.
Samples are aligned by their header stamps: sample j has stamp t0 + j·Ts exactly (never receive time).
"""
from __future__ import annotations

import hashlib
import json
import math
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.topic_names import TopicNameError, match_topics

from .mcapbag import has_footer, mcap_files, read_metadata_yaml

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
SCHEMA_VERSION = 1
SUMMARY_TOPIC = "ilc/iteration_summary"
# streams stamped like a leader stream and published right after it: the bag waits for them too
FOLLOWERS = {ifc.ESTIMATOR_BIAS: ifc.LOAD_ESTIMATE}
MAX_SAMPLES = 100_000_000          # ~28 h at 1 kHz: beyond this an N_s is nonsense, not an iteration
_TYPE_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*/msg/[A-Za-z][A-Za-z0-9_]*$")
_TOPIC_RE = re.compile(r"^/?[A-Za-z~{][A-Za-z0-9_/{}~]*$")


class BagError(RuntimeError):
    """An iteration bag that cannot be learned from (missing, truncated, foreign, inconsistent)."""


def valid_stamp_ns(raw) -> int | None:
    """Header stamp (ns) of a CDR message whose first field is a Time/Header, or None when the
    bytes are too short, the stamp is negative or its nanoseconds are out of range."""
    if len(raw) < 12:
        return None
    endian = ">" if raw[1] in (0, 2) else "<"            # encapsulation: CDR_BE / PL_CDR_BE vs LE
    sec, nsec = struct.unpack_from(endian + "iI", raw, 4)
    if sec < 0 or nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec


def stamp_ns_from_cdr(raw) -> int:
    t = valid_stamp_ns(raw)
    if t is None:
        raise BagError("message has no valid header stamp (negative, nanoseconds >= 1e9, or truncated)")
    return t


def serialize(msg, msgtype: str) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(msg, msgtype))


def string_msg(text: str):
    return TYPESTORE.types["std_msgs/msg/String"](data=text)


# ---------------------------------------------------------------------------- metadata schema
def _int(meta, key, lo, hi):
    v = meta[key]
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise BagError(f"iteration metadata '{key}' must be an integer in [{lo}, {hi}], got {v!r}")
    return v


def validate_meta(meta) -> dict:
    """Check an ilc/iteration_meta mapping (spec 06 §12.3); BagError names the first bad field.

    Required: bag_path, iteration_k, t0_ns, Ts (a whole number of ns), N_s. Optional, checked when
    present: schema_version (the trainer requires it), joint_names, sample_topics, extra_topics.
    Other keys are the campaign's (learner state, settings) and pass through."""
    if not isinstance(meta, dict):
        raise BagError(f"iteration metadata must be a JSON object, got {type(meta).__name__}")
    for key in ("bag_path", "t0_ns", "Ts", "N_s", "iteration_k"):
        if key not in meta:
            raise BagError(f"iteration metadata lacks '{key}'")
    sv = meta.get("schema_version", SCHEMA_VERSION)
    if sv != SCHEMA_VERSION or isinstance(sv, bool):
        raise BagError(f"iteration metadata schema_version {sv!r} != {SCHEMA_VERSION}")
    if not isinstance(meta["bag_path"], str) or not meta["bag_path"].strip():
        raise BagError(f"iteration metadata 'bag_path' must be a non-empty string, got {meta['bag_path']!r}")
    _int(meta, "iteration_k", 0, 10**9)
    t0 = _int(meta, "t0_ns", 0, 2**63 - 1)
    N_s = _int(meta, "N_s", 1, MAX_SAMPLES)
    Ts = meta["Ts"]
    if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not math.isfinite(Ts) or not 0 < Ts <= 60:
        raise BagError(f"iteration metadata 'Ts' must be a finite period in (0, 60] s, got {Ts!r}")
    Ts_ns = round(Ts * 1e9)
    if Ts_ns < 1 or abs(Ts * 1e9 - Ts_ns) > 1e-6 * Ts_ns:
        raise BagError(f"iteration metadata 'Ts' = {Ts!r} s is not a whole number of nanoseconds")
    if t0 + (N_s - 1) * Ts_ns > 2**63 - 1:
        raise BagError("iteration metadata t0_ns + (N_s-1)*Ts overflows a 64-bit stamp")
    names = meta.get("joint_names")
    if names is not None and (not isinstance(names, list) or not names or len(set(names)) != len(names)
                              or not all(isinstance(n, str) and n for n in names)):
        raise BagError(f"iteration metadata 'joint_names' must be a list of distinct non-empty names, got {names!r}")
    extra = meta.get("extra_topics", {})
    if not isinstance(extra, dict):
        raise BagError(f"iteration metadata 'extra_topics' must map topic -> message type, got {extra!r}")
    for t, mt in extra.items():
        if not isinstance(t, str) or not _TOPIC_RE.match(t):
            raise BagError(f"iteration metadata extra topic name {t!r} is not a ROS topic name")
        if not isinstance(mt, str) or not _TYPE_RE.match(mt) or mt not in TYPESTORE.types:
            raise BagError(f"iteration metadata extra topic {t}: unknown message type {mt!r}")
    st = meta.get("sample_topics")
    if st is not None:
        if not isinstance(st, list) or not st or not all(isinstance(t, str) for t in st):
            raise BagError(f"iteration metadata 'sample_topics' must be a non-empty list of topic names, got {st!r}")
        unknown = [t for t in st if t not in extra and t not in ifc.TYPES]
        if unknown:
            raise BagError(f"iteration metadata sample topics {unknown} have no known message type")
    return meta


# ----------------------------------------------------------------------------------------------
class IterationFields:
    """Accessors shared by an iteration's record types (meta, arrays, streams as attributes)."""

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
        return content_hash(self.desired, self.plan, self.plan_effort, self.streams)


@dataclass
class IterationRecord(IterationFields):
    """Arrays of one iteration, aligned by sample index j (rows) and joint (columns, meta joint_names)."""

    path: Path
    meta: dict
    summary: dict
    desired: np.ndarray            # (N_s, n) desired load trajectory
    plan: np.ndarray               # (N_s, n) applied load-side plan
    plan_effort: np.ndarray        # (N_s, n) plan torque feedforward
    streams: dict = field(default_factory=dict)  # topic -> {"position": ..., ...}


def content_hash(desired, plan, plan_effort, streams) -> str:
    h = hashlib.sha256()
    for a in (desired, plan, plan_effort):
        h.update(np.ascontiguousarray(a).tobytes())
    for t in sorted(streams):
        for f in sorted(streams[t]):
            h.update(np.ascontiguousarray(streams[t][f]).tobytes())
    return h.hexdigest()


def _columns(names_in_msg, wanted, topic, what="joint"):
    idx = []
    for n in wanted:
        try:
            idx.append(names_in_msg.index(n))
        except ValueError:
            raise BagError(f"{topic}: {what} '{n}' is not among its names {names_in_msg}") from None
    return np.array(idx, dtype=int)


def _traj_arrays(msg, names, topic):
    """JointTrajectory -> (positions, effort) with columns in `names` order (by joint name)."""
    idx = _columns(list(msg.joint_names), names, topic)
    m = len(msg.joint_names)
    pos = np.full((len(msg.points), len(names)), np.nan)
    eff = np.zeros_like(pos)
    for i, p in enumerate(msg.points):
        if len(p.positions) != m:
            raise BagError(f"{topic}: point {i} has {len(p.positions)} positions for {m} joint names")
        pos[i] = np.asarray(p.positions, float)[idx]
        if len(p.effort):
            if len(p.effort) != m:
                raise BagError(f"{topic}: point {i} has {len(p.effort)} efforts for {m} joint names")
            eff[i] = np.asarray(p.effort, float)[idx]
    return pos, eff


def _stream_arrays(msgs, msgtype, names, topic, N_s, slots) -> dict:
    """Per-sample fields of a stream as (N_s, n) arrays (NaN where a slot holds no sample)."""
    n = len(names)
    if msgtype == "sensor_msgs/msg/JointState":
        out = {f: np.full((N_s, n), np.nan) for f in ("position", "velocity", "effort")}
        seen = set()
        cache: dict[tuple, np.ndarray] = {}
        for j, m in zip(slots, msgs):
            key = tuple(m.name)
            idx = cache.get(key)
            if idx is None:
                if not key:
                    raise BagError(f"{topic}: JointState without joint names (joints are taken by name)")
                idx = cache[key] = _columns(list(key), names, topic)
            for f in ("position", "velocity", "effort"):
                arr = getattr(m, f)
                if len(arr):
                    if len(arr) != len(key):
                        raise BagError(f"{topic}: sample {j} has {len(arr)} {f} values for {len(key)} joint names")
                    out[f][j] = np.asarray(arr, float)[idx]
                    seen.add(f)
        return {f: out[f] for f in ("position", "velocity", "effort") if f in seen}
    if msgtype == "sensor_msgs/msg/Imu":
        out = {f: np.full((N_s, 1), np.nan) for f in ("gyro_z", "acc_x", "gyro_valid")}
        for j, m in zip(slots, msgs):
            out["gyro_z"][j, 0] = m.angular_velocity.z
            out["acc_x"][j, 0] = m.linear_acceleration.x
            out["gyro_valid"][j, 0] = float(m.angular_velocity_covariance[0] != -1.0)    # -1: no gyro (REP 145)
        return out
    raise BagError(f"{topic}: unexpected stream type {msgtype}")


def _select_meta(metas: list, iteration, path) -> dict:
    parsed = []
    for raw in metas:
        try:
            parsed.append(json.loads(raw))
        except (ValueError, TypeError) as e:
            raise BagError(f"{path}: iteration metadata is not valid JSON ({e})") from None
    by_k = {}
    for m in parsed:
        k = m.get("iteration_k") if isinstance(m, dict) else None
        by_k.setdefault(k, m)
    if iteration is not None:
        if iteration not in by_k:
            raise BagError(f"{path}: no iteration {iteration} in the bag (iterations {sorted(by_k, key=str)})")
        meta = by_k[iteration]
    elif len(by_k) > 1:
        raise BagError(f"{path}: the bag holds iterations {sorted(by_k, key=str)}; choose one (iteration=...)")
    else:
        meta = parsed[-1]
    if isinstance(meta, dict) and meta.get("schema_version") != SCHEMA_VERSION:
        raise BagError(f"{path}: schema_version {meta.get('schema_version')} != {SCHEMA_VERSION}")
    try:
        return validate_meta(meta)
    except BagError as e:
        raise BagError(f"{path}: {e}") from None


def read_iteration(path, streams=ifc.TRAINER_TOPICS, require_complete: bool = True, namespace: str | None = None,
                   iteration: int | None = None) -> IterationRecord:
    """Read and validate one iteration bag. Raises BagError with a clear reason.

    Accepts our recorder's bags and bags `ros2 bag record` wrote: topic names relative, absolute
    or under a namespace (given, or detected), extra topics, samples outside the iteration window
    (ignored), joints in any order or with extra joints in each message (taken by name)."""
    path = Path(path)
    if not (path / "metadata.yaml").is_file():
        raise BagError(f"{path} is not a rosbag2 folder (no metadata.yaml)")
    info = read_metadata_yaml(path)
    custom = (info.get("custom_data") or {}) if isinstance(info.get("custom_data") or {}, dict) else {}
    recovered = custom.get("flexjoint.recovered") == "true"
    ours = "flexjoint.recorder" in custom
    if info.get("storage_identifier", "mcap") == "mcap":
        cut = [f.name for f in mcap_files(path) if f.is_file() and not has_footer(f)]
        if cut:
            raise BagError(f"{path}: {', '.join(cut)} has no MCAP footer: the recording was cut off "
                           f"(recorder killed?); run `recover {path}` to rebuild its index, then read it again")
    wanted = list(dict.fromkeys(list(streams) + [ifc.ITERATION_META, ifc.PLAN, ifc.DESIRED, SUMMARY_TOPIC]))
    raw_msgs: dict[str, list] = {}
    types: dict[str, str] = {}
    try:
        with AnyReader([path], default_typestore=TYPESTORE) as reader:
            try:
                match = match_topics([c.topic for c in reader.connections], wanted, namespace)
            except TopicNameError as e:
                raise BagError(f"{path}: {e}") from None
            rev = {bag: rel for rel, bag in match.topics.items()}
            conns = [c for c in reader.connections if c.topic in rev]
            types = {rev[c.topic]: c.msgtype for c in conns}
            for conn, _t, raw in (reader.messages(connections=conns) if conns else ()):   # [] would mean all
                raw_msgs.setdefault(rev[conn.topic], []).append((conn.msgtype, bytes(raw)))
    except BagError:
        raise
    except Exception as e:  # rosbags raises several types for truncated / corrupt files
        raise BagError(f"cannot read bag {path}: {type(e).__name__}: {e}") from None

    def decode(topic, item):
        try:
            return TYPESTORE.deserialize_cdr(item[1], item[0])
        except Exception as e:  # noqa: BLE001
            raise BagError(f"{path}: a {topic} message does not decode as {item[0]} "
                           f"({type(e).__name__}: {e})") from None

    if ifc.ITERATION_META not in raw_msgs:
        topics = sorted(set(match.topics.values()) | set(match.extra))
        raise BagError(f"{path} has no {match.namespace}{ifc.ITERATION_META}: not a flexjoint iteration bag"
                       + (" under that namespace" if namespace is not None else "")
                       + f" (its topics: {', '.join(topics[:12])}{' ...' if len(topics) > 12 else ''})")
    meta = _select_meta([decode(ifc.ITERATION_META, m).data for m in raw_msgs[ifc.ITERATION_META]], iteration, path)
    k = meta["iteration_k"]
    summaries = []
    for m in raw_msgs.get(SUMMARY_TOPIC, []):
        try:
            s = json.loads(decode(SUMMARY_TOPIC, m).data)
        except ValueError:
            continue
        if isinstance(s, dict) and s.get("iteration_k") == k:
            summaries.append(s)
    summary = summaries[-1] if summaries else {}
    N_s, names = int(meta["N_s"]), meta.get("joint_names")
    if not names:
        raise BagError(f"{path}: iteration metadata lacks 'joint_names'")
    t0, Ts_ns = int(meta["t0_ns"]), round(float(meta["Ts"]) * 1e9)
    prefix = f"{path}: recovered bag (the recorder was killed; {custom.get('flexjoint.recovered_note', '')}), " \
        if recovered else f"{path}: "

    latched = {}
    for topic in (ifc.PLAN, ifc.DESIRED):
        at_t0 = [decode(topic, m) for m in raw_msgs.get(topic, [])]
        at_t0 = [m for m in at_t0 if m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec == t0]
        if not at_t0:
            raise BagError(f"{prefix}no {topic} message stamped with the iteration start t0")
        latched[topic] = _traj_arrays(at_t0[-1], names, topic)
    plan, plan_eff = latched[ifc.PLAN]
    desired, _ = latched[ifc.DESIRED]
    if plan.shape[0] != N_s or desired.shape[0] != N_s:
        raise BagError(f"{prefix}plan/desired have {plan.shape[0]}/{desired.shape[0]} points, expected {N_s}")

    problems = []
    if (ours or recovered) and not summary and require_complete:
        problems.append("no iteration summary (the recording was cut off before the recorder closed the bag)")
    out_streams = {}
    for topic in streams:
        if topic in (ifc.ITERATION_META, ifc.PLAN, ifc.DESIRED):
            continue
        items = raw_msgs.get(topic, [])
        slots, msgs = [], []
        taken = {}
        off_grid = conflicts = 0
        for item in items:
            t = valid_stamp_ns(item[1])
            if t is None or t < t0:
                continue
            d = t - t0
            if d > (N_s - 1) * Ts_ns:
                continue
            if d % Ts_ns:
                off_grid += 1
                continue
            j = d // Ts_ns
            if j in taken:
                conflicts += taken[j] != item[1]
                continue
            taken[j] = item[1]
            slots.append(j)
            msgs.append(item)
        if len(slots) != N_s or conflicts:
            p = f"{topic}: {len(slots)} of {N_s} samples"
            if len(slots) < N_s:
                have = np.zeros(N_s, bool)
                have[slots] = True
                p += f" (first missing j={int(np.argmin(have))})"
            if off_grid:
                p += f", {off_grid} stamped off the Ts grid"
            if conflicts:
                p += f", {conflicts} slots stamped twice with different content"
            problems.append(p)
            if require_complete:
                continue
        if not msgs:
            continue
        decoded = [decode(topic, m) for m in msgs]
        out_streams[topic] = _stream_arrays(decoded, types[topic], names, topic, N_s, slots)
    if problems and require_complete:
        raise BagError((prefix + "incomplete: " if recovered else f"iteration bag {path} is incomplete: ")
                       + "; ".join(problems))
    return IterationRecord(path, meta, summary, desired, plan, plan_eff, out_streams)
