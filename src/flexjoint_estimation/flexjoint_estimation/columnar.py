"""Columnar bag reading: whole topics as numpy arrays, decoded straight from their CDR bytes.

Why: `rosbags` decodes message by message in Python (about 2 us per raw message, 20 us with
deserialisation), which caps an offline replay of a 1 kHz bag at ~15x real time. Sensor
topics of one recording almost always have a *fixed layout*: the same joint names, the same
array lengths and frame_id in every message, so every message of a topic is a byte string of the
same length whose numbers sit at the same offsets. This module exploits that:

* **MCAP** (what flexjoint's recorder and `ros2 bag record` write): the summary's chunk indexes
  and the per-chunk MessageIndex records (arrays of (log_time, offset)) locate every message of a
  channel, so a topic is gathered with one numpy fancy-index per chunk (a chunk written without
  message indexes is walked record by record instead). Chunks are CRC-checked and decompressed
  (zstd / lz4) with the codec packages the `mcap` library uses; the summary's statistics must
  count exactly the messages found.
* **sqlite3** (rosbag2's older default): one SQL query per topic.

Then :func:`decode` reads sensor_msgs/JointState and sensor_msgs/Imu fields by offset. The layout
is derived by walking the first message (CDR alignment rules, spec of XCDR1 as ROS 2 uses it),
cross-checked field by field against `rosbags`' own deserialisation of that message, and every
other message must carry the same length / count / string bytes (vectorised check).

Anything this fast path does not cover -- no summary, unindexed or unchunked MCAP, messages of
varying length or layout, big-endian CDR, other message types -- is reported as a reason
(:class:`NotColumnar`) and the caller falls back to the per-message `rosbags` reader. The fast
path never guesses: it either reproduces what `rosbags` decodes or declines.
"""
from __future__ import annotations

import sqlite3
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["RawTopic", "NotColumnar", "read_raw_topics", "decode", "Layout", "layout_of"]

_JS = "sensor_msgs/msg/JointState"
_IMU = "sensor_msgs/msg/Imu"
_PS = "geometry_msgs/msg/PointStamped"
SUPPORTED = (_JS, _IMU, _PS)


class NotColumnar(Exception):
    """The bag (or a topic of it) is outside the fast path; the message says why."""


@dataclass
class RawTopic:
    """All messages of one topic as a fixed-width byte matrix, in log-time order."""

    topic: str
    msgtype: str
    log_ns: np.ndarray          # int64, bag receive/log time
    data: np.ndarray            # (n, L) uint8: the CDR bytes of each message


# ----------------------------------------------------------------------------- MCAP
def _u64(b, o):
    return struct.unpack_from("<Q", b, o)[0]


def _decompress(comp: str, data, size: int) -> bytes:
    if comp == "":
        return data
    if comp == "zstd":
        import zstandard
        return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
    if comp == "lz4":
        import lz4.frame
        return lz4.frame.decompress(bytes(data))
    raise NotColumnar(f"unknown MCAP chunk compression {comp!r}")


def _scan_chunk(recs: bytes, chans: dict) -> dict:
    """Offsets of the Message records of the given channels in an uncompressed chunk."""
    out = {cid: [] for cid in chans}
    o, n = 0, len(recs)
    unpack = struct.unpack_from
    while o + 9 <= n:
        op, ln = unpack("<BQ", recs, o)
        if op == 0x05 and o + 11 <= n:
            lst = out.get(unpack("<H", recs, o + 9)[0])
            if lst is not None:
                lst.append(o)
        o += 9 + ln
    if o != n:
        raise NotColumnar("chunk records do not end at the chunk's end")
    return {cid: np.array(v, dtype=np.int64) for cid, v in out.items()}


def _read_mcap(files, wanted) -> dict:
    try:
        return _read_mcap_files(files, wanted)
    except (struct.error, IndexError, UnicodeDecodeError, TypeError) as e:   # truncated / garbled records
        raise NotColumnar(f"MCAP records do not parse ({type(e).__name__}: {e})") from None


def _read_mcap_files(files, wanted) -> dict:
    from mcap.reader import make_reader
    parts: dict = {}
    types: dict = {}
    for fpath in files:
        with open(fpath, "rb") as fh:
            try:
                summary = make_reader(fh).get_summary()
            except Exception as e:          # truncated / corrupt footer
                raise NotColumnar(f"{fpath.name}: no readable MCAP summary ({type(e).__name__})") from None
            if summary is None or not summary.chunk_indexes:
                raise NotColumnar(f"{fpath.name}: MCAP without summary / chunk indexes")
            chans = {}
            for cid, ch in summary.channels.items():
                if wanted(ch.topic):
                    sch = summary.schemas.get(ch.schema_id)
                    if ch.message_encoding != "cdr" or sch is None:
                        raise NotColumnar(f"{ch.topic}: encoding {ch.message_encoding!r} is not cdr")
                    chans[cid] = ch.topic
                    types[ch.topic] = sch.name
            if not chans:
                continue
            fh.seek(0)
            buf = fh.read()
        whole = np.frombuffer(buf, dtype=np.uint8)
        pending: dict = {}
        counts = {cid: 0 for cid in chans}
        for ci in summary.chunk_indexes:
            o = ci.chunk_start_offset
            if buf[o] != 0x06:
                raise NotColumnar(f"{fpath.name}: chunk index points at opcode {buf[o]:#x}, not a chunk")
            p = o + 9 + 16
            usize = _u64(buf, p)
            crc = struct.unpack_from("<I", buf, p + 8)[0]
            clen = struct.unpack_from("<I", buf, p + 12)[0]
            comp = bytes(buf[p + 16:p + 16 + clen]).decode()
            p += 16 + clen
            rlen = _u64(buf, p)
            try:
                recs = _decompress(comp, memoryview(buf)[p + 8:p + 8 + rlen], usize)
            except NotColumnar:
                raise
            except Exception as e:           # zstd / lz4 frame errors
                raise ValueError(f"{fpath.name}: chunk at byte {o} does not decompress ({e})") from None
            if len(recs) != usize:
                raise ValueError(f"{fpath.name}: chunk at byte {o} has {len(recs)} bytes, index says {usize}")
            if crc and zlib.crc32(recs) != crc:
                raise ValueError(f"{fpath.name}: chunk at byte {o} fails its CRC (corrupt bag)")
            # an uncompressed chunk's records lie in the file buffer: offsets into it, one gather per
            # topic over all such chunks (no per-chunk copies to concatenate)
            base = p + 8 if comp == "" else 0
            arr = whole if comp == "" else np.frombuffer(recs, dtype=np.uint8)
            size = len(recs)                 # = usize (checked above)
            lim = base + size
            # message offsets per channel: from the MessageIndex records, or (a writer that
            # skipped them) by walking the chunk's records once
            offsets = _scan_chunk(recs, chans) if not ci.message_index_offsets else {}
            for cid, topic in chans.items():
                if ci.message_index_offsets:
                    mo = ci.message_index_offsets.get(cid)
                    if mo is None:
                        continue
                    if buf[mo] != 0x07 or struct.unpack_from("<H", buf, mo + 9)[0] != cid:
                        raise NotColumnar(f"{fpath.name}: bad message index for channel {cid}")
                    nbytes = struct.unpack_from("<I", buf, mo + 11)[0]
                    if nbytes % 16 or mo + 15 + nbytes > len(buf):
                        raise NotColumnar(f"{fpath.name}: malformed message index for channel {cid}")
                    idx = np.frombuffer(buf, dtype="<u8", count=nbytes // 8, offset=mo + 15).reshape(-1, 2)
                    off = idx[:, 1].astype(np.int64)
                else:
                    off = offsets[cid]
                if not len(off):
                    continue
                if off.min() < 0 or off.max() + 31 > size:
                    raise NotColumnar(f"{fpath.name}: message index outside its chunk")
                off = off + base
                head = np.lib.stride_tricks.sliding_window_view(arr, 31)[off]   # record header
                if not (head[:, 0] == 0x05).all():
                    raise NotColumnar(f"{fpath.name}: message index does not point at messages")
                lens = head[:, 1:9].copy().view("<u8").ravel()
                if not (head[:, 9:11].copy().view("<u2").ravel() == cid).all():
                    raise NotColumnar(f"{fpath.name}: message index names another channel")
                if not (lens == lens[0]).all():
                    raise NotColumnar(f"{topic}: messages of different lengths (variable layout)")
                L = int(lens[0]) - 22
                if L < 12:
                    raise NotColumnar(f"{topic}: {L}-byte messages cannot hold a header")
                if off.max() + 31 + L > lim:
                    raise NotColumnar(f"{fpath.name}: message runs past its chunk")
                log = head[:, 15:23].copy().view("<u8").ravel().astype(np.int64)
                if comp == "":
                    pending.setdefault(topic, []).append((log, off + 31, L))
                else:
                    data = np.lib.stride_tricks.sliding_window_view(arr, L)[off + 31]   # row copies
                    parts.setdefault(topic, []).append((log, data))
                counts[cid] += len(off)
        for topic, runs in pending.items():          # this file's uncompressed chunks: one gather per length
            for L in sorted({r[2] for r in runs}):
                sel = [r for r in runs if r[2] == L]
                off = np.concatenate([r[1] for r in sel]) if len(sel) > 1 else sel[0][1]
                log = np.concatenate([r[0] for r in sel]) if len(sel) > 1 else sel[0][0]
                parts.setdefault(topic, []).append((log, np.lib.stride_tricks.sliding_window_view(whole, L)[off]))
        stats = summary.statistics
        if stats is None:              # nothing to prove that the indexes list every message
            raise NotColumnar(f"{fpath.name}: MCAP summary without statistics")
        for cid, n in counts.items():
            if stats.channel_message_counts.get(cid, 0) != n:
                raise NotColumnar(f"{chans[cid]}: indexes list {n} messages, statistics "
                                  f"{stats.channel_message_counts.get(cid)} (unindexed messages)")
    return _assemble(parts, types)


# ----------------------------------------------------------------------------- sqlite3
def _read_sqlite(files, wanted) -> dict:
    parts: dict = {}
    types: dict = {}
    for fpath in files:
        con = sqlite3.connect(f"file:{fpath}?mode=ro", uri=True)
        try:
            rows = con.execute("SELECT id, name, type, serialization_format FROM topics").fetchall()
            for tid, name, typ, fmt in rows:
                if not wanted(name):
                    continue
                if fmt != "cdr":
                    raise NotColumnar(f"{name}: serialization {fmt!r} is not cdr")
                types[name] = typ
                msgs = con.execute("SELECT timestamp, data FROM messages WHERE topic_id = ? "
                                   "ORDER BY timestamp, id", (tid,)).fetchall()
                if not msgs:
                    continue
                ts, blobs = zip(*msgs)
                L = len(blobs[0])
                if any(len(b) != L for b in blobs):
                    raise NotColumnar(f"{name}: messages of different lengths (variable layout)")
                data = np.frombuffer(b"".join(blobs), dtype=np.uint8).reshape(len(blobs), L)
                parts.setdefault(name, []).append((np.asarray(ts, dtype=np.int64), data))
        except sqlite3.DatabaseError as e:
            raise ValueError(f"cannot read {fpath.name}: {e}") from None
        finally:
            con.close()
    return _assemble(parts, types)


def _assemble(parts: dict, types: dict) -> dict:
    out = {}
    for topic, chunks in parts.items():
        Ls = {c[1].shape[1] for c in chunks}
        if len(Ls) != 1:
            raise NotColumnar(f"{topic}: messages of different lengths across chunks")
        log = np.concatenate([c[0] for c in chunks])
        data = np.concatenate([c[1] for c in chunks]) if len(chunks) > 1 else chunks[0][1]
        order = np.argsort(log, kind="stable")
        if not (order == np.arange(len(order))).all():
            log, data = log[order], data[order]
        out[topic] = RawTopic(topic, types[topic], log, data)
    for topic, typ in types.items():
        if topic not in out:
            out[topic] = RawTopic(topic, typ, np.zeros(0, np.int64), np.zeros((0, 0), np.uint8))
    return out


def read_named_topics(path, names, ns: str = "", what: str = "bag") -> tuple[dict, dict]:
    """(raw topics, {wanted name: bag topic or None}) for interface names matched with or without
    a leading '/' and under a namespace; a bag outside the fast path is a ValueError naming it."""
    base = (ns.strip("/") + "/") if ns.strip("/") else ""
    full = {base + n: n for n in names}
    try:
        raw = read_raw_topics(path, lambda t: t.lstrip("/") in full)
    except NotColumnar as e:
        raise ValueError(f"{path}: {what} outside the columnar reader ({e})") from None
    found = dict.fromkeys(names)
    for t in raw:
        found[full[t.lstrip("/")]] = t
    return raw, found


def read_raw_topics(path, wanted) -> dict:
    """{topic: RawTopic} for the wanted topics of a rosbag2 folder: a set of exact bag topic
    names, or a predicate topic -> bool.

    Raises NotColumnar when the bag is outside the fast path (caller falls back to rosbags),
    ValueError for a bag that is corrupt in a way the fast path detects (bad chunk CRC)."""
    import yaml
    path = Path(path)
    try:                                   # rosbag2's metadata.yaml: storage + file list
        # libyaml's parser where PyYAML has it (the same SafeConstructor, ~10x faster than the Python one)
        loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
        info = yaml.load((path / "metadata.yaml").read_text(), Loader=loader)["rosbag2_bagfile_information"]
        storage = info["storage_identifier"]
        files = [path / p for p in info["relative_file_paths"]]
    except Exception as e:
        raise NotColumnar(f"no readable metadata.yaml in {path} ({type(e).__name__})") from None
    if info.get("compression_mode") or info.get("compression_format"):
        raise NotColumnar("file-compressed bag")
    if not files or not all(f.is_file() for f in files):
        raise NotColumnar("storage files listed in metadata.yaml are missing")
    if not callable(wanted):
        wanted = set(wanted).__contains__
    if storage == "mcap":
        return _read_mcap(files, wanted)
    if storage == "sqlite3":
        return _read_sqlite(files, wanted)
    raise NotColumnar(f"storage {storage!r}")


# ----------------------------------------------------------------------------- CDR layout
@dataclass(frozen=True)
class Layout:
    """Offsets of the numbers in a fixed-layout message, and the bytes that must match."""

    msgtype: str
    length: int
    frame_id: str
    names: tuple                # JointState only
    arrays: dict                # field -> (offset, count) of float64 runs
    fixed: np.ndarray           # byte positions (length/count fields, strings) equal in every message


class _Walk:
    """Cursor over one little-endian CDR message (XCDR1: primitives aligned to their size,
    relative to the end of the 4-byte encapsulation header)."""

    def __init__(self, b: bytes):
        if len(b) < 12 or b[0] != 0 or b[1] != 1:
            raise NotColumnar("not little-endian plain CDR (encapsulation header)")
        self.b, self.o, self.fixed = b, 4, []

    def align(self, n):
        self.o += (-(self.o - 4)) % n

    def u32(self):
        self.align(4)
        if self.o + 4 > len(self.b):
            raise NotColumnar("message shorter than its layout")
        v = struct.unpack_from("<I", self.b, self.o)[0]
        self.fixed.extend(range(self.o, self.o + 4))
        self.o += 4
        return v

    def string(self) -> str:
        n = self.u32()
        s = self.b[self.o:self.o + n]
        if n == 0 or len(s) != n or s[-1] != 0:
            raise NotColumnar("malformed CDR string")
        self.fixed.extend(range(self.o, self.o + n))
        self.o += n
        return s[:-1].decode("utf-8", "replace")

    def doubles(self, count):
        if count:
            self.align(8)
        o = self.o
        self.o += 8 * count
        if self.o > len(self.b):
            raise NotColumnar("message shorter than its layout")
        return (o, count)

    def header(self) -> str:
        self.align(4)
        self.o += 8                                  # stamp sec, nanosec: varying
        return self.string()


def layout_of(msgtype: str, first: bytes) -> Layout:
    """Walk the first message of a topic and return its layout."""
    w = _Walk(bytes(first))
    frame = w.header()
    names: tuple = ()
    arrays = {}
    if msgtype == _JS:
        names = tuple(w.string() for _ in range(w.u32()))
        for f in ("position", "velocity", "effort"):
            arrays[f] = w.doubles(w.u32())
    elif msgtype == _IMU:
        for f, n in (("orientation", 4), ("orientation_covariance", 9), ("angular_velocity", 3),
                     ("angular_velocity_covariance", 9), ("linear_acceleration", 3),
                     ("linear_acceleration_covariance", 9)):
            arrays[f] = w.doubles(n)
    elif msgtype == _PS:
        arrays["point"] = w.doubles(3)
    else:
        raise NotColumnar(f"type {msgtype} has no columnar decoder")
    if w.o > len(first) or len(first) - w.o > 7:
        raise NotColumnar(f"{msgtype}: layout covers {w.o} of {len(first)} bytes")
    return Layout(msgtype, len(first), frame, names, arrays, np.array(w.fixed, dtype=np.intp))


def _crosscheck(lay: Layout, first: bytes, cols: dict) -> None:
    """The layout must decode the first message exactly as rosbags does."""
    from .bagreplay import typestore
    try:
        m = typestore().deserialize_cdr(bytes(first), lay.msgtype)
    except Exception as e:                    # rosbags cannot decode it either: not ours to guess
        raise NotColumnar(f"{lay.msgtype}: rosbags cannot deserialise the first message ({e})") from None
    ok = m.header.frame_id == lay.frame_id and \
        m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec == int(cols["stamp_ns"][0])
    if lay.msgtype == _JS:
        ok = ok and tuple(m.name) == lay.names
        for f in ("position", "velocity", "effort"):
            ok = ok and np.array_equal(np.asarray(getattr(m, f), float), cols[f][0], equal_nan=True)
    elif lay.msgtype == _PS:
        ok = ok and np.array_equal(np.asarray([m.point.x, m.point.y, m.point.z], float), cols["point"][0],
                                   equal_nan=True)
    else:
        for f in ("orientation", "angular_velocity", "linear_acceleration"):
            v = getattr(m, f)
            ref = [v.x, v.y, v.z, v.w] if f == "orientation" else [v.x, v.y, v.z]
            ok = ok and np.array_equal(np.asarray(ref, float), cols[f][0], equal_nan=True)
        for f in ("orientation_covariance", "angular_velocity_covariance", "linear_acceleration_covariance"):
            ok = ok and np.array_equal(np.asarray(getattr(m, f), float), cols[f][0], equal_nan=True)
    if not ok:
        raise NotColumnar(f"{lay.msgtype}: columnar layout disagrees with rosbags on the first message")


def decode(raw: RawTopic, fields=None) -> dict:
    """Columns of a fixed-layout JointState / Imu / PointStamped topic:
    stamp_ns (int64 header stamps), frame_id, names (JointState), and one (n, count) float64
    array per numeric field (fields: only these; None = all). Raises NotColumnar if any message
    differs in layout; the layout is cross-checked on every field of the first message."""
    n = len(raw.log_ns)
    if n == 0:
        raise NotColumnar(f"{raw.topic}: no messages")
    if raw.msgtype not in SUPPORTED:
        raise NotColumnar(f"{raw.topic}: type {raw.msgtype} has no columnar decoder")
    d = raw.data
    lay = layout_of(raw.msgtype, d[0].tobytes())
    if d.shape[1] != lay.length or not (d[:, lay.fixed] == d[0, lay.fixed]).all() \
            or not (d[:, :2] == d[0, :2]).all():
        raise NotColumnar(f"{raw.topic}: messages differ in layout (names, array lengths or frame_id)")
    st = d[:, 4:12].copy()
    sec = st[:, :4].view("<i4").ravel().astype(np.int64)
    nsec = st[:, 4:].view("<u4").ravel().astype(np.int64)
    cols = {"stamp_ns": sec * 1_000_000_000 + nsec, "log_ns": raw.log_ns, "frame_id": lay.frame_id}
    if raw.msgtype == _JS:
        cols["names"] = lay.names
    if fields is not None and set(fields) - set(lay.arrays):
        raise ValueError(f"{raw.msgtype} has no fields {sorted(set(fields) - set(lay.arrays))}")
    for f, (o, c) in lay.arrays.items():
        if fields is None or f in fields:
            cols[f] = np.ascontiguousarray(d[:, o:o + 8 * c]).view("<f8").reshape(n, c)
    first = {f: d[:1, o:o + 8 * c].copy().view("<f8") for f, (o, c) in lay.arrays.items()}
    _crosscheck(lay, d[0].tobytes(), {**first, "stamp_ns": cols["stamp_ns"]})
    return cols
