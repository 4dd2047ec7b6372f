"""Writers of the offline replay's outputs (no ROS): the estimates as a rosbag2/MCAP bag with the
node's topics and types (vectorised CDR encoding), a CSV with one row per estimate (plus load
encoder, ground truth and the Torsion baseline when the bag has them), and the bag read back.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.topic_names import relative_name

from . import columnar
from .pipeline import DEBUG_FIELDS

if TYPE_CHECKING:
    from .bagreplay import BagInput


_TYPESTORE = None


def typestore():
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_typestore
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


_SCALARS = ("theta_l", "dtheta_l", "b_a", "b_v", "var_theta_l", "var_dtheta_l")


def estimates_table(estimates) -> dict:
    """List of pipeline.Estimate -> {t_ns, theta_l, ..., debug (T, len(DEBUG_FIELDS)), mode}."""
    if isinstance(estimates, dict):
        return estimates
    E = estimates
    out = {"t_ns": np.array([e.t_ns for e in E], dtype=np.int64)}
    for nm in _SCALARS:
        out[nm] = np.array([getattr(e, nm) for e in E], dtype=float)
    out["debug"] = np.array([e.debug_values() for e in E], dtype=float).reshape(len(E), len(DEBUG_FIELDS))
    out["mode"] = [e.mode for e in E]
    return out


def _pad3(v) -> list:
    v = list(v)[:3]
    return v + [math.nan] * (3 - len(v))


def _joint_index(names, joint) -> int | None:
    """EstimatorCore._index: the joint by name; an unnamed single-joint message is joint 0."""
    return names.index(joint) if joint in names else (0 if not names else None)


def _template(ts, msg, msgtype):
    """Serialized template of a fixed-layout message and its layout (offsets of the numbers)."""
    raw = bytes(ts.serialize_cdr(msg, msgtype))
    return np.frombuffer(raw, dtype=np.uint8), columnar.layout_of(msgtype, raw)


def _encode(template, layout, t_ns, fields: dict) -> np.ndarray:
    """(T, L) uint8: the template with the header stamp and the given float64 fields set per row
    (vectorised CDR encoding; the layout comes from rosbags' own serialisation of the template)."""
    T = len(t_ns)
    out = np.repeat(template[None, :], T, axis=0)
    sec = (t_ns // 1_000_000_000).astype("<i4")
    nsec = (t_ns % 1_000_000_000).astype("<u4")
    out[:, 4:8] = sec.view(np.uint8).reshape(T, 4)
    out[:, 8:12] = nsec.view(np.uint8).reshape(T, 4)
    for name, vals in fields.items():
        o, c = layout.arrays[name]
        v = np.ascontiguousarray(np.asarray(vals, dtype="<f8").reshape(T, c))
        out[:, o:o + 8 * c] = v.view(np.uint8).reshape(T, 8 * c)
    return out


def write_estimates_bag(path, estimates, joint_names, debug: bool = True, debug_every: int = 1,
                        debug_mask=None) -> Path:
    """rosbag2 folder (MCAP) with the node's output topics: load_estimate and load_estimate/bias
    per estimate, load_estimate/debug every ``debug_every``-th (as the node publishes it).
    ``estimates``: a list of pipeline.Estimate or a table (estimates_table). ``debug_mask``: which
    rows get a debug message (what a node was seen to publish), instead of every debug_every-th."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    tb = estimates_table(estimates)
    ts = typestore()
    T_ = ts.types
    JS, Imu, Header, Time = (T_["sensor_msgs/msg/JointState"], T_["sensor_msgs/msg/Imu"],
                             T_["std_msgs/msg/Header"], T_["builtin_interfaces/msg/Time"])
    Quat, Vec = T_["geometry_msgs/msg/Quaternion"], T_["geometry_msgs/msg/Vector3"]
    path = Path(path)
    if path.exists():
        raise FileExistsError(f"output bag {path} exists; choose another path")
    path.parent.mkdir(parents=True, exist_ok=True)
    t = tb["t_ns"]
    T = len(t)
    h = Header(stamp=Time(sec=0, nanosec=0), frame_id="")
    ocov = np.zeros(9)
    ocov[0] = -1.0
    tpl, lay = _template(ts, JS(header=h, name=list(joint_names), position=np.zeros(1), velocity=np.zeros(1),
                                effort=np.zeros(0)), "sensor_msgs/msg/JointState")
    E = _encode(tpl, lay, t, {"position": tb["theta_l"], "velocity": tb["dtheta_l"]})
    tpl, lay = _template(ts, Imu(header=h, orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=ocov,
                                 angular_velocity=Vec(x=0.0, y=0.0, z=0.0), angular_velocity_covariance=np.zeros(9),
                                 linear_acceleration=Vec(x=0.0, y=0.0, z=0.0),
                                 linear_acceleration_covariance=np.zeros(9)), "sensor_msgs/msg/Imu")
    z = np.zeros(T)
    b_v = np.where(np.isfinite(tb["b_v"]), tb["b_v"], 0.0)
    b_a = np.where(np.isfinite(tb["b_a"]), tb["b_a"], 0.0)
    B = _encode(tpl, lay, t, {"angular_velocity": np.column_stack([z, z, b_v]),
                              "linear_acceleration": np.column_stack([b_a, z, z])})
    D = [None] * T
    debug = debug and debug_every > 0
    if debug:                       # frame_id = mode: one template per mode (string length varies)
        modes = np.asarray(tb["mode"], dtype=object)
        every = np.zeros(T, bool)
        if debug_mask is not None:
            every[:] = np.asarray(debug_mask, bool)
        else:
            every[debug_every - 1::debug_every] = True    # the node's n % debug_every == 0, n from 1
        for mode in dict.fromkeys(tb["mode"]):
            sel = np.flatnonzero((modes == mode) & every)
            if not len(sel):
                continue
            tpl, lay = _template(ts, JS(header=Header(stamp=Time(sec=0, nanosec=0), frame_id=mode),
                                        name=list(DEBUG_FIELDS), position=np.zeros(len(DEBUG_FIELDS)),
                                        velocity=np.zeros(0), effort=np.zeros(0)), "sensor_msgs/msg/JointState")
            rows = _encode(tpl, lay, t[sel], {"position": tb["debug"][sel]})
            for j, r in zip(sel.tolist(), rows):
                D[j] = r.tobytes()
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c_est = w.add_connection(ifc.LOAD_ESTIMATE, "sensor_msgs/msg/JointState", typestore=ts)
        c_bias = w.add_connection(ifc.ESTIMATOR_BIAS, "sensor_msgs/msg/Imu", typestore=ts)
        c_dbg = w.add_connection(ifc.ESTIMATOR_DEBUG, "sensor_msgs/msg/JointState", typestore=ts) \
            if debug else None
        write = w.write
        for k, tk in enumerate(t.tolist()):
            write(c_est, tk, E[k].tobytes())
            write(c_bias, tk, B[k].tobytes())
            if c_dbg is not None and D[k] is not None:
                write(c_dbg, tk, D[k])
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


def _torsion(data: BagInput | None, t, joint: str | None) -> np.ndarray:
    """The Torsion baseline theta_m/N at stamps t: the joint_states position (load-side scale)."""
    if data is None:
        return np.full(len(t), np.nan)
    if data.columns is not None:
        js = data.columns["js"]
        i = _joint_index(js["names"], joint) if joint else 0
        if i is None or i >= js["position"].shape[1]:
            return np.full(len(t), np.nan)
        return _lookup((js["stamp_ns"], js["position"][:, i]), t)
    rows = {}
    for it in data.items:
        if it[2] == "js":
            names, pos = it[3][0], it[3][1]
            i = _joint_index(tuple(names), joint) if joint else 0
            if i is not None and i < len(pos):
                rows.setdefault(it[0], pos[i])      # first of repeated stamps: the one the core used
    ts = np.array(sorted(rows), dtype=np.int64)
    return _lookup((ts, np.array([rows[k] for k in ts.tolist()], dtype=float)), t)


def _fmt(a) -> list:
    """Shortest round-trip text of each float (repr); a constant column is formatted once."""
    a = np.asarray(a, dtype=float)
    if len(a) and (np.all(a == a[0]) or np.isnan(a).all()):
        return [repr(float(a[0]))] * len(a)
    return list(map(float.__repr__, a.tolist()))


def write_csv(path, estimates, evaluation: dict | None = None, N: float = 80.0,
              data: BagInput | None = None, joint: str | None = None) -> Path:
    """One row per estimate (CSV_COLUMNS). ``estimates``: Estimate list or table."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tb = estimates_table(estimates)
    evaluation = evaluation or {}
    t = tb["t_ns"]
    t0 = int(t[0]) if len(t) else 0
    cols = [[f"{v:.9f}" for v in ((t - t0) * 1e-9).tolist()], t.astype(str).tolist(),
            _fmt(tb["theta_l"]), _fmt(tb["dtheta_l"])]
    cols += [_fmt(tb["debug"][:, j]) for j in range(len(DEBUG_FIELDS))]
    cols.append(list(tb["mode"]))
    cols += [_fmt(_torsion(data, t, joint)), _fmt(_lookup(evaluation.get("load_encoder"), t)),
             _fmt(_lookup(evaluation.get("ground_truth"), t)),
             _fmt(_lookup(evaluation.get("recorded_estimate"), t))]
    with open(path, "w", newline="") as fh:
        fh.write(",".join(CSV_COLUMNS) + "\n")
        fh.writelines(",".join(row) + "\n" for row in zip(*cols))
    return path


def read_estimates_bag(path) -> dict:
    """load_estimate of a bag as arrays {t_ns, theta_l, dtheta_l} (for comparisons)."""
    from rosbags.highlevel import AnyReader
    ts = typestore()
    rows = []
    with AnyReader([Path(path)], default_typestore=ts) as r:
        conns = [c for c in r.connections if relative_name(c.topic, "") == ifc.LOAD_ESTIMATE]
        for c, _t, raw in r.messages(connections=conns):
            m = ts.deserialize_cdr(raw, c.msgtype)
            rows.append((m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                         float(m.position[0]), float(m.velocity[0]) if len(m.velocity) else math.nan))
    t = np.array([r[0] for r in rows], dtype=np.int64)
    o = np.argsort(t, kind="stable")
    return {"t_ns": t[o], "theta_l": np.array([r[1] for r in rows], dtype=float)[o],
            "dtheta_l": np.array([r[2] for r in rows], dtype=float)[o]}
