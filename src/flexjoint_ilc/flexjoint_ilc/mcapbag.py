"""Crash-safe rosbag2/MCAP folders: written with the mcap library, recovered after a kill (ROS-free).

Layout is what `ros2 bag record -s mcap` writes on Jazzy: `<bag>/metadata.yaml` (version 9,
`ros_distro: jazzy`) beside `<bag>/<bag>_0.mcap` (profile `ros2`, schema encoding `ros2msg`,
message encoding `cdr`, channel metadata `offered_qos_profiles` as the YAML string rosbag2 writes).

Crash safety (issue 11 item 1): a SIGKILL loses only what the process holds in memory, so the
writer keeps little there:
* chunks are small (`chunk_bytes`, 64 KiB ~ 25 ms of an iteration) and each finished chunk is
  handed to the OS at once (`mcap.writer.Writer.flush`); a chunk also ends when it is older than
  `max_age_s` (0.1 s wall) at the next write, and the recorder node flushes on a timer when no
  data comes, so nothing older than ~0.1 s is only in memory;
* metadata.yaml is written when the bag opens and rewritten (atomically) while it records, so a
  killed bag is still a rosbag2 folder with its topics listed.
A killed bag has no MCAP footer/summary; `recover_bag` (the `recover` command) rebuilds it the
way `mcap recover` does — copy every record up to the first one that does not parse or fails its
CRC into a new file with the mcap writer — and regenerates metadata.yaml from the result (what
`ros2 bag reindex` does), marking the bag `flexjoint.recovered` in its custom_data.
"""
from __future__ import annotations

import io
import math
import os
import struct
import time
from importlib.metadata import version as _pkg_version
from pathlib import Path

import yaml
from mcap.reader import make_reader
from mcap.opcode import Opcode
from mcap.records import Channel, Header, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer as McapWriter

MAGIC = b"\x89MCAP0\r\n"
ROS_DISTRO = "jazzy"
METADATA_VERSION = 9
CHUNK_BYTES = 64 * 1024
INFINITE = {"sec": 9223372036, "nsec": 854775807}       # rmw's "infinite" duration, as rosbag2 writes it
LIBRARY = f"flexjoint recorder (mcap {_pkg_version('mcap')})"
# libyaml's emitter when PyYAML has it (the same text, measured 2.6x faster on metadata.yaml)
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def _dump(data, **kw) -> str:
    return yaml.dump(data, Dumper=_DUMPER, sort_keys=False, **kw)


class BagWriteError(RuntimeError):
    """The bag folder cannot be created or written."""


class RecoverError(RuntimeError):
    """A bag folder that holds nothing recoverable (not MCAP, no header)."""


# ---------------------------------------------------------------------------- QoS (rosbag2 v9 form)
def qos_entry(history: str = "keep_last", depth: int = 0, reliability: str = "reliable",
              durability: str = "volatile", liveliness: str = "automatic", deadline=None, lifespan=None,
              lease=None) -> dict:
    """One offered QoS profile in rosbag2's metadata v9 form (policy names in lower case)."""
    def dur(d):
        return dict(INFINITE) if d is None else {"sec": int(d[0]), "nsec": int(d[1])}
    return {"history": history, "depth": int(depth), "reliability": reliability, "durability": durability,
            "deadline": dur(deadline), "lifespan": dur(lifespan), "liveliness": liveliness,
            "liveliness_lease_duration": dur(lease), "avoid_ros_namespace_conventions": False}


def qos_yaml(profiles: list) -> str:
    """The channel metadata string rosbag2 writes into MCAP (a YAML list)."""
    return _dump(list(profiles), default_flow_style=False).strip() if profiles else ""


def _parse_qos(text: str) -> list:
    try:
        v = yaml.safe_load(text) if text else []
    except yaml.YAMLError:
        return []
    return v if isinstance(v, list) else []


# ---------------------------------------------------------------------------- metadata.yaml
def write_metadata_yaml(path: Path, info: dict) -> None:
    """Atomically (write + rename), so a kill never leaves half a file."""
    tmp = path / "metadata.yaml.tmp"
    tmp.write_text(_dump({"rosbag2_bagfile_information": info}, default_flow_style=False))
    os.replace(tmp, path / "metadata.yaml")


def read_metadata_yaml(path: Path) -> dict:
    """The rosbag2_bagfile_information mapping of a bag folder ({} if unreadable)."""
    try:
        d = yaml.safe_load((Path(path) / "metadata.yaml").read_text())
        info = d.get("rosbag2_bagfile_information") if isinstance(d, dict) else None
        return info if isinstance(info, dict) else {}
    except (OSError, yaml.YAMLError, UnicodeDecodeError):
        return {}


def _bag_info(files: list[dict], topics: list[dict], custom: dict) -> dict:
    starts = [f["starting_time"]["nanoseconds_since_epoch"] for f in files if f["message_count"]]
    ends = [f["starting_time"]["nanoseconds_since_epoch"] + f["duration"]["nanoseconds"]
            for f in files if f["message_count"]]
    start = min(starts) if starts else 0
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": (max(ends) - start) if ends else 0},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(f["message_count"] for f in files),
        "topics_with_message_count": topics,
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f["path"] for f in files],
        "files": files,
        "custom_data": {str(k): str(v) for k, v in custom.items()} or None,
        "ros_distro": ROS_DISTRO,
    }


def _topic_entry(name, msgtype, qos: list, digest: str, count: int) -> dict:
    return {"topic_metadata": {"name": name, "type": msgtype, "serialization_format": "cdr",
                               "offered_qos_profiles": list(qos), "type_description_hash": digest},
            "message_count": int(count)}


# ---------------------------------------------------------------------------- writer
class _Index(MessageIndex):
    """A chunk's message index written in one struct.pack (the library writes two small writes
    per message when the chunk ends); same bytes."""

    def write(self, stream):
        flat = [v for rec in self.records for v in rec]
        n = 8 * len(flat)
        stream.write(struct.pack(f"<BQHI{len(flat)}Q", Opcode.MESSAGE_INDEX, 6 + n, self.channel_id, n, *flat))


class _Writer(McapWriter):
    """The mcap library's Writer, with add_message appending a message record in one struct.pack
    instead of the library's eight small writes (14.6 -> 3.1 us per message measured here; the
    recorder writes ~10 messages per 1 ms sample), and the chunk's message index in one more
    (_Index). Everything else (chunks, CRCs, summary, footer) is the library's; test_bagio checks
    that the bytes are identical to `mcap.writer.Writer`'s. Uses the Writer's private state: mcap
    is pinned."""

    _message_head = struct.Struct("<BQHIQQ").pack

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0):
        st = self._Writer__statistics
        if st.message_count == 0 or log_time < st.message_start_time:
            st.message_start_time = log_time
        if log_time > st.message_end_time:
            st.message_end_time = log_time
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        cb = self._Writer__chunk_builder
        if cb is None:                                     # unchunked files: the library's own path
            return McapWriter.add_message(self, channel_id, log_time, data, publish_time, sequence)
        if cb.num_messages == 0 or log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = _Index(channel_id=channel_id, records=[])
        buf = cb.record_writer._buffer
        index.records.append((log_time, buf.tell()))
        cb.num_messages += 1
        buf.write(self._message_head(5, 22 + len(data), channel_id, sequence, log_time, publish_time))
        buf.write(data)
        if buf.tell() > self._Writer__chunk_size:          # the library's __maybe_finalize_chunk
            self._Writer__finalize_chunk()


class BagWriter:
    """One rosbag2 folder with one MCAP file, written through `mcap.writer.Writer`.

    `typestore` supplies message definitions and type hashes (rosbags' typestore API)."""

    def __init__(self, path, typestore, chunk_bytes: int = CHUNK_BYTES, metadata_every_s: float = 1.0,
                 custom_data: dict | None = None, max_age_s: float = 0.1):
        self.path = Path(path)
        self.typestore = typestore
        try:
            self.path.mkdir(parents=True)
        except FileExistsError:
            raise BagWriteError(f"bag path {self.path} already exists; refusing to overwrite a recording") from None
        except OSError as e:
            raise BagWriteError(f"cannot create bag folder {self.path}: {e}") from None
        self.file = self.path / f"{self.path.name}_0.mcap"
        self._fh = open(self.file, "xb")
        # our own flush decides the chunk boundaries; the library's limit is only a backstop
        self._mcap = _Writer(self._fh, chunk_size=4 * chunk_bytes, compression=CompressionType.NONE)
        self._mcap.start(profile="ros2", library=LIBRARY)
        self.chunk_bytes = int(chunk_bytes)
        self.metadata_every_s = metadata_every_s
        self.custom_data = dict(custom_data or {})
        self._schemas: dict[str, int] = {}
        self.topics: dict[int, dict] = {}              # channel id -> {name, type, qos, digest}
        self.counts: dict[int, int] = {}
        self.t_min, self.t_max = None, None
        self._pending = 0
        self.max_age_s = max_age_s
        self._last_flush = time.monotonic()
        self._last_meta = -math.inf
        self.closed = False

    def add_topic(self, name: str, msgtype: str, offered_qos: list | None = None) -> int:
        if msgtype not in self._schemas:
            msgdef, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
            self._schemas[msgtype] = self._mcap.register_schema(msgtype, "ros2msg", msgdef.encode())
        qos = list(offered_qos or [])
        cid = self._mcap.register_channel(name, "cdr", self._schemas[msgtype], {"offered_qos_profiles": qos_yaml(qos)})
        self.topics[cid] = {"name": name, "type": msgtype, "qos": qos, "digest": self.typestore.hash_rihs01(msgtype)}
        self.counts[cid] = 0
        return cid

    def write(self, cid: int, t_ns: int, raw: bytes) -> None:
        self._mcap.add_message(cid, t_ns, raw, t_ns)
        self.counts[cid] += 1
        if self.t_min is None or t_ns < self.t_min:
            self.t_min = t_ns
        if self.t_max is None or t_ns > self.t_max:
            self.t_max = t_ns
        self._pending += len(raw) + 31                          # message record overhead
        if self._pending >= self.chunk_bytes or time.monotonic() - self._last_flush >= self.max_age_s:
            self.flush()

    def flush(self) -> None:
        """Finish the chunk in progress and hand everything to the OS; refresh metadata.yaml now
        and then (a kill after this loses nothing written so far)."""
        if self.closed:
            return
        if self._pending:
            self._mcap.flush()
            self._pending = 0
        self._last_flush = time.monotonic()
        if time.monotonic() - self._last_meta >= self.metadata_every_s:
            self.write_metadata()

    def info(self) -> dict:
        n = sum(self.counts.values())
        t0 = self.t_min or 0
        files = [{"path": self.file.name, "starting_time": {"nanoseconds_since_epoch": t0},
                  "duration": {"nanoseconds": (self.t_max - t0) if n else 0}, "message_count": n}]
        topics = [_topic_entry(t["name"], t["type"], t["qos"], t["digest"], self.counts[c])
                  for c, t in self.topics.items()]
        return _bag_info(files, topics, self.custom_data)

    def write_metadata(self) -> None:
        write_metadata_yaml(self.path, self.info())
        self._last_meta = time.monotonic()

    def close(self, custom_data: dict | None = None) -> None:
        if self.closed:
            return
        self.closed = True
        self.custom_data.update(custom_data or {})
        try:
            info = self.info()
            self._mcap.add_metadata("rosbag2", {"serialized_metadata": _dump(info)})
            self._mcap.finish()
        finally:
            self._fh.close()
        write_metadata_yaml(self.path, self.info())


# ---------------------------------------------------------------------------- inspection / recovery
def mcap_files(path) -> list[Path]:
    """The bag's storage files: those metadata.yaml lists (if readable), else every *.mcap in it."""
    path = Path(path)
    info = read_metadata_yaml(path)
    rel = info.get("relative_file_paths") if info else None
    if isinstance(rel, list) and rel and all(isinstance(r, str) for r in rel):
        return [path / r for r in rel]
    return sorted(path.glob("*.mcap"))


def has_footer(f: Path) -> bool:
    """True if the file ends with an MCAP footer record and the closing magic (a finished file)."""
    try:
        with open(f, "rb") as fh:
            fh.seek(0, io.SEEK_END)
            size = fh.tell()
            if size < 8 + 9 + 20 + 8:
                return False
            fh.seek(size - 37)
            tail = fh.read(37)
    except OSError:
        return False
    return tail[-8:] == MAGIC and tail[0] == 0x02


def _salvage(f: Path):
    """Every record of a (possibly cut) MCAP file up to the first one that does not parse or fails
    its CRC: (header, schemas, channels, messages, metadata, reason the scan stopped, good bytes)."""
    schemas, channels, messages, metas = {}, {}, [], []
    header, reason = None, "end of file"
    with open(f, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        reader = StreamReader(fh, skip_magic=False, emit_chunks=False, validate_crcs=True, record_size_limit=1 << 31)
        good = 8
        try:
            for rec in reader.records:
                if isinstance(rec, Header):
                    header = rec
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    messages.append(rec)
                elif isinstance(rec, Metadata):
                    metas.append(rec)
                good = fh.tell()
        except Exception as e:  # noqa: BLE001  a cut or garbled tail: every record before it is good
            reason = f"a cut or corrupt record after byte {good} of {size} ({type(e).__module__}.{type(e).__name__})"
    return header, schemas, channels, messages, metas, reason, good, size


def _file_summary(f: Path):
    """(schemas, channels, per-channel counts, t_min, t_max) of a finished MCAP file."""
    with open(f, "rb") as fh:
        s = make_reader(fh).get_summary()
    if s is None or s.statistics is None:
        raise RecoverError(f"{f.name}: MCAP without a summary")
    st = s.statistics
    return s.schemas, s.channels, dict(st.channel_message_counts), st.message_start_time, st.message_end_time


def recover_bag(path, typestore=None) -> dict:
    """Rebuild a bag folder whose recording was killed (no MCAP footer, stale metadata.yaml).

    Intact files are kept; a cut file is rewritten (its original kept as `<file>.damaged`); then
    metadata.yaml is regenerated from the files. Returns a report; raises RecoverError when the
    folder holds no MCAP data at all."""
    path = Path(path)
    if not path.is_dir():
        raise RecoverError(f"{path} is not a bag folder")
    old = read_metadata_yaml(path)
    files = [f for f in mcap_files(path) if f.is_file()]
    if not files:
        raise RecoverError(f"{path}: no MCAP storage file (only MCAP bags can be recovered)")
    old_topics = {}
    for t in (old.get("topics_with_message_count") or []):
        try:
            old_topics[t["topic_metadata"]["name"]] = t["topic_metadata"]
        except (KeyError, TypeError):
            continue
    report = {"bag": str(path), "files": [], "topics": {}}
    file_entries, topics = [], {}
    for f in files:
        entry = {"file": f.name}
        if has_footer(f):
            try:
                schemas, channels, counts, t0, t1 = _file_summary(f)
                entry.update(status="intact", messages=sum(counts.values()))
            except Exception as e:  # noqa: BLE001  a footer but a broken summary: salvage it too
                entry["note"] = f"summary unreadable ({type(e).__name__}); rewritten"
                schemas = None
        else:
            schemas = None
        if schemas is None:
            header, schemas, channels, msgs, metas, reason, good, size = _salvage(f)
            if header is None:
                raise RecoverError(f"{f}: not an MCAP file (no header record)")
            tmp = f.with_name(f.name + ".recovering")
            with open(tmp, "wb") as out:
                w = McapWriter(out, chunk_size=CHUNK_BYTES, compression=CompressionType.NONE)
                w.start(profile=header.profile, library=header.library)
                sid = {i: w.register_schema(s.name, s.encoding, s.data) for i, s in sorted(schemas.items())}
                cid = {i: w.register_channel(c.topic, c.message_encoding, sid.get(c.schema_id, 0), c.metadata)
                       for i, c in sorted(channels.items())}
                counts: dict[int, int] = {}
                t0 = t1 = None
                for m in msgs:
                    if m.channel_id not in cid:
                        continue
                    w.add_message(cid[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
                    counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
                    t0 = m.log_time if t0 is None else min(t0, m.log_time)
                    t1 = m.log_time if t1 is None else max(t1, m.log_time)
                for md in metas:
                    if md.name != "rosbag2":          # the stale copy of metadata is not carried over
                        w.add_metadata(md.name, md.metadata)
                w.finish()
            damaged = f.with_name(f.name + ".damaged")
            os.replace(f, damaged)
            os.replace(tmp, f)
            entry.update(status="recovered", messages=sum(counts.values()), stopped=reason,
                         dropped_tail_bytes=int(size - good), damaged_copy=damaged.name)
            t0, t1 = t0 or 0, t1 or 0
        n = sum(counts.values())
        file_entries.append({"path": f.name, "starting_time": {"nanoseconds_since_epoch": t0 if n else 0},
                             "duration": {"nanoseconds": (t1 - t0) if n else 0}, "message_count": n})
        for i, c in channels.items():
            sch = schemas.get(c.schema_id)
            msgtype = sch.name if sch is not None else ""
            prev = old_topics.get(c.topic, {})
            digest = prev.get("type_description_hash") or ""
            if not digest and typestore is not None and msgtype in getattr(typestore, "types", {}):
                digest = typestore.hash_rihs01(msgtype)
            key = (c.topic, msgtype)
            if key not in topics:
                topics[key] = {"qos": _parse_qos(c.metadata.get("offered_qos_profiles", "")), "digest": digest,
                               "count": 0}
            topics[key]["count"] += counts.get(i, 0)
        report["files"].append(entry)
    custom = dict(old.get("custom_data") or {})
    if any(e["status"] == "recovered" for e in report["files"]):
        custom["flexjoint.recovered"] = "true"
        custom["flexjoint.recovered_note"] = "; ".join(
            f"{e['file']}: {e['stopped']}, {e['dropped_tail_bytes']} bytes dropped"
            for e in report["files"] if e["status"] == "recovered")
    topic_entries = [_topic_entry(name, mt, v["qos"], v["digest"], v["count"]) for (name, mt), v in topics.items()]
    write_metadata_yaml(path, _bag_info(file_entries, topic_entries, custom))
    report["topics"] = {name: v["count"] for (name, _), v in topics.items()}
    report["recovered"] = custom.get("flexjoint.recovered") == "true"
    return report
