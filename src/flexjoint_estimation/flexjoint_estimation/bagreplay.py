"""Offline replay of a rosbag2 bag through the estimator core, and the bag / CSV writers (no ROS).

Reads any rosbag2 folder (MCAP or sqlite3, written by flexjoint's recorder, `ros2 bag record` or any
other tool) with the `rosbags` library. Topic names match with or without a leading '/' and an
optional namespace prefix. Messages are put in header-stamp order (never receive order) and
pushed, part by part, into the same ``pipeline.EstimatorCore`` the node runs, so an offline replay
and a replay over the ROS graph give identical estimates.

Outputs: a rosbag2/MCAP bag with load_estimate, load_estimate/bias and load_estimate/debug (the
node's topics and types) and a CSV with one row per estimate (plus the load encoder, ground truth
and the Torsion baseline when the bag has them, for evaluation).
"""
from __future__ import annotations

import csv
import math
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexjoint_sim import interfaces as ifc

from .pipeline import DEBUG_FIELDS, EstimatorCore, EstimatorSettings

__all__ = ["BagInput", "read_bag", "replay_offline", "write_estimates_bag", "write_csv",
           "ReplayResult", "typestore", "ROLE_ORDER"]

ROLE_ORDER = {"js": 0, "imu1": 1, "imu2": 2, "gyro": 3, "cmd": 4}
_TYPESTORE = None


def typestore():
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_typestore
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


def _norm(topic: str, ns: str) -> str:
    t = topic.lstrip("/")
    ns = ns.strip("/")
    if ns and t.startswith(ns + "/"):
        t = t[len(ns) + 1:]
    return t


def _stamp(raw: bytes) -> int:
    sec, nsec = struct.unpack_from("<iI", raw, 4)      # std_msgs/Header first, after encapsulation
    return sec * 1_000_000_000 + nsec


@dataclass
class BagInput:
    """Estimator inputs of one bag in replay order, plus evaluation streams."""

    path: Path
    items: list                     # (t_ns, role_order, key, data, raw, bag_topic) sorted
    topics: dict                    # key -> bag topic name
    evaluation: dict = field(default_factory=dict)   # name -> (t_ns array, value array)
    msgtypes: dict = field(default_factory=dict)     # bag topic -> msgtype

    @property
    def n_samples(self) -> int:
        return sum(1 for it in self.items if it[2] == "js")


def _extract(key: str, m):
    if key == "js":
        return (tuple(m.name), m.position.tolist(), m.velocity.tolist())
    if key == "imu1":
        return (float(m.angular_velocity.z), float(m.angular_velocity_covariance[0]) != -1.0,
                float(m.linear_acceleration.x))
    if key == "imu2":
        return float(m.linear_acceleration.x)
    if key == "gyro":
        return float(m.angular_velocity.z)
    if key == "cmd":
        return (tuple(m.name), m.effort.tolist())
    raise KeyError(key)


_EXPECTED = {"js": "sensor_msgs/msg/JointState", "imu1": "sensor_msgs/msg/Imu",
             "imu2": "sensor_msgs/msg/Imu", "gyro": "sensor_msgs/msg/Imu",
             "cmd": "sensor_msgs/msg/JointState"}


def read_bag(path, settings: EstimatorSettings | None = None, ns: str = "",
             keep_raw: bool = False) -> BagInput:
    """Read the estimator's input streams (and evaluation streams) from a rosbag2 folder.

    Raises ValueError with a clear reason for a missing/corrupt bag or a bag without
    joint_states."""
    from rosbags.highlevel import AnyReader
    settings = settings or EstimatorSettings()
    path = Path(path)
    if not path.exists():
        raise ValueError(f"bag {path} does not exist")
    want = {ifc.JOINT_STATES: "js", ifc.LOAD_IMU_1: "imu1", ifc.LOAD_IMU_2: "imu2",
            ifc.COMMAND: "cmd"}
    if settings.gyro_topic:
        want[_norm(settings.gyro_topic, "")] = "gyro"
    evals = {ifc.LOAD_ENCODER: "load_encoder", ifc.GROUND_TRUTH: "ground_truth",
             ifc.LOAD_ESTIMATE: "recorded_estimate"}
    items, topics, ev, types = [], {}, {}, {}
    ts = typestore()
    try:
        with AnyReader([path], default_typestore=ts) as reader:
            conns, roles = [], {}
            for c in reader.connections:
                t = _norm(c.topic, ns)
                if t in want:
                    key = want[t]
                    if c.msgtype != _EXPECTED[key]:
                        raise ValueError(f"{c.topic} has type {c.msgtype}, expected {_EXPECTED[key]}")
                    roles[c.id] = key
                    topics[key] = c.topic
                    conns.append(c)
                elif t in evals and c.msgtype == "sensor_msgs/msg/JointState":
                    roles[c.id] = evals[t]
                    conns.append(c)
                types[c.topic] = c.msgtype
            if "js" not in topics:
                raise ValueError(f"bag {path} has no {ifc.JOINT_STATES} (sensor_msgs/msg/JointState) "
                                 f"topic; topics: {sorted(types)}")
            des = ts.deserialize_cdr
            evbuf: dict = {}
            for c, _t, raw in reader.messages(connections=conns):
                role = roles[c.id]
                m = des(raw, c.msgtype)
                st = m.header.stamp
                t_ns = st.sec * 1_000_000_000 + st.nanosec
                if role in ROLE_ORDER:
                    items.append((t_ns, ROLE_ORDER[role], role, _extract(role, m),
                                  bytes(raw) if keep_raw else None, c.topic))
                else:
                    p = m.position
                    evbuf.setdefault(role, []).append((t_ns, float(p[0]) if len(p) else math.nan))
    except ValueError:
        raise
    except Exception as e:      # rosbags raises several types for truncated / corrupt files
        raise ValueError(f"cannot read bag {path}: {type(e).__name__}: {e}") from None
    items.sort(key=lambda it: (it[0], it[1]))
    for role, rows in evbuf.items():
        rows.sort()
        a = np.array(rows, dtype=float)
        ev[role] = (a[:, 0].astype(np.int64), a[:, 1])
    return BagInput(path, items, topics, ev, types)


@dataclass
class ReplayResult:
    estimates: list
    counts: dict
    events: list
    n_inputs: int
    wall_s: float
    filter_s: float
    read_s: float
    write_s: float = 0.0

    @property
    def duration_s(self) -> float:
        if len(self.estimates) < 2:
            return 0.0
        return (self.estimates[-1].t_ns - self.estimates[0].t_ns) * 1e-9

    def arrays(self) -> dict:
        E = self.estimates
        out = {"t_ns": np.array([e.t_ns for e in E], dtype=np.int64)}
        for nm in ("theta_l", "dtheta_l", "b_a", "b_v", "var_theta_l", "var_dtheta_l"):
            out[nm] = np.array([getattr(e, nm) for e in E], dtype=float)
        out["debug"] = np.array([e.debug_values() for e in E], dtype=float).reshape(len(E), len(DEBUG_FIELDS))
        out["mode"] = [e.mode for e in E]
        return out


def run_core(items, settings: EstimatorSettings, model=None) -> tuple:
    """Push (t, order, key, data, ...) items through a fresh EstimatorCore; returns
    (estimates, core)."""
    core = EstimatorCore(settings, model)
    push = core.push
    out = []
    events = []
    for it in items:
        r = push(it[2], it[0], it[3])
        if r:
            out.extend(r)
        if core.events:
            events.extend(core.events)
            core.events.clear()
    out.extend(core.flush())
    events.extend(core.events)
    core.events.clear()
    core.all_events = events
    return out, core


def replay_offline(bag, settings: EstimatorSettings | None = None, out_bag=None, out_csv=None,
                   ns: str = "", model=None, debug: bool = True) -> ReplayResult:
    """Run the estimator core straight over a bag; optionally write the estimates."""
    settings = settings or EstimatorSettings()
    t0 = time.perf_counter()
    data = read_bag(bag, settings, ns)
    t1 = time.perf_counter()
    est, core = run_core(data.items, settings, model)
    t2 = time.perf_counter()
    res = ReplayResult(est, dict(core.counts), core.all_events, len(data.items), 0.0, t2 - t1, t1 - t0)
    if out_bag is not None:
        write_estimates_bag(out_bag, est, settings.joint_names, debug=debug)
    if out_csv is not None:
        write_csv(out_csv, est, data.evaluation, core.N, data)
    res.write_s = time.perf_counter() - t2
    res.wall_s = time.perf_counter() - t0
    res.bag_input = data
    return res


def write_estimates_bag(path, estimates, joint_names, debug: bool = True) -> Path:
    """rosbag2 folder (MCAP) with the node's output topics, one message per estimate."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    ts = typestore()
    T = ts.types
    JS, Imu, Header, Time = (T["sensor_msgs/msg/JointState"], T["sensor_msgs/msg/Imu"],
                             T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"])
    Quat, Vec = T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Vector3"]
    path = Path(path)
    if path.exists():
        raise FileExistsError(f"output bag {path} exists; choose another path")
    path.parent.mkdir(parents=True, exist_ok=True)
    ser = ts.serialize_cdr
    names = list(joint_names)
    dbg_names = list(DEBUG_FIELDS)
    empty = np.zeros(0)
    ocov = np.zeros(9)
    ocov[0] = -1.0
    zero9 = np.zeros(9)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c_est = w.add_connection(ifc.LOAD_ESTIMATE, "sensor_msgs/msg/JointState", typestore=ts)
        c_bias = w.add_connection(ifc.ESTIMATOR_BIAS, "sensor_msgs/msg/Imu", typestore=ts)
        c_dbg = w.add_connection(ifc.ESTIMATOR_DEBUG, "sensor_msgs/msg/JointState", typestore=ts) \
            if debug else None
        for e in estimates:
            st = Time(sec=e.t_ns // 1_000_000_000, nanosec=e.t_ns % 1_000_000_000)
            h = Header(stamp=st, frame_id="")
            w.write(c_est, e.t_ns, ser(JS(header=h, name=names, position=np.array([e.theta_l]),
                                          velocity=np.array([e.dtheta_l]), effort=empty),
                                       "sensor_msgs/msg/JointState"))
            b = Imu(header=h, orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=ocov,
                    angular_velocity=Vec(x=0.0, y=0.0, z=e.b_v if math.isfinite(e.b_v) else 0.0),
                    angular_velocity_covariance=zero9,
                    linear_acceleration=Vec(x=e.b_a if math.isfinite(e.b_a) else 0.0, y=0.0, z=0.0),
                    linear_acceleration_covariance=zero9)
            w.write(c_bias, e.t_ns, ser(b, "sensor_msgs/msg/Imu"))
            if c_dbg is not None:
                w.write(c_dbg, e.t_ns, ser(JS(header=Header(stamp=st, frame_id=e.mode), name=dbg_names,
                                              position=np.array(e.debug_values(), dtype=float),
                                              velocity=empty, effort=empty),
                                           "sensor_msgs/msg/JointState"))
    return path


def _lookup(ev, t):
    """Values of an evaluation stream at stamps t (NaN where absent)."""
    if ev is None:
        return np.full(len(t), np.nan)
    ts, vs = ev
    idx = np.searchsorted(ts, t)
    idx = np.clip(idx, 0, max(len(ts) - 1, 0))
    out = np.full(len(t), np.nan)
    if len(ts):
        hit = ts[idx] == t
        out[hit] = vs[idx[hit]]
    return out


CSV_COLUMNS = ("t_s", "stamp_ns", "theta_l", "dtheta_l", *DEBUG_FIELDS, "mode", "torsion",
               "load_encoder", "truth_theta_l", "recorded_estimate")


def write_csv(path, estimates, evaluation: dict | None = None, N: float = 80.0,
              data: BagInput | None = None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    evaluation = evaluation or {}
    t = np.array([e.t_ns for e in estimates], dtype=np.int64)
    enc = _lookup(evaluation.get("load_encoder"), t)
    gt = _lookup(evaluation.get("ground_truth"), t)
    rec = _lookup(evaluation.get("recorded_estimate"), t)
    tors = np.full(len(t), np.nan)
    if data is not None:
        js = {it[0]: it[3] for it in data.items if it[2] == "js"}
        for j, tt in enumerate(t):
            d = js.get(int(tt))
            if d is not None and len(d[1]):
                tors[j] = d[1][0]           # joint_states position is motor / N already
    t0 = t[0] if len(t) else 0
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for j, e in enumerate(estimates):
            w.writerow([f"{(e.t_ns - t0) * 1e-9:.9f}", e.t_ns, repr(e.theta_l), repr(e.dtheta_l),
                        *[repr(float(v)) for v in e.debug_values()], e.mode, repr(float(tors[j])), repr(float(enc[j])),
                        repr(float(gt[j])), repr(float(rec[j]))])
    return path


def read_estimates_bag(path) -> dict:
    """load_estimate of a bag as arrays {t_ns, theta_l, dtheta_l} (for comparisons)."""
    from rosbags.highlevel import AnyReader
    ts = typestore()
    rows = []
    with AnyReader([Path(path)], default_typestore=ts) as r:
        conns = [c for c in r.connections if _norm(c.topic, "") == ifc.LOAD_ESTIMATE]
        for c, _t, raw in r.messages(connections=conns):
            m = ts.deserialize_cdr(raw, c.msgtype)
            rows.append((m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                         float(m.position[0]), float(m.velocity[0]) if len(m.velocity) else math.nan))
    rows.sort()
    a = np.array(rows, dtype=float).reshape(-1, 3)
    return {"t_ns": a[:, 0].astype(np.int64), "theta_l": a[:, 1], "dtheta_l": a[:, 2]}
