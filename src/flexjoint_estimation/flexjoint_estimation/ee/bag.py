"""End-effector records from rosbag2 bags: ee/imu + vision/tcp (+ joint_states) -> EERecord.

The offline side of ch. 4 (spec 03 §9.2 topics, flexjoint_sim.interfaces names). ee/imu gives the
base grid: its header stamps must be strictly increasing on one period (the period is measured
from them, not assumed). vision/tcp (PointStamped, world) is stamped at capture and logged when it
arrived: its step j is the IMU step of its stamp, its arrival the newest IMU step logged at or
before its own log time -- so the delay and rate are measured from the data (EEBag.vision_delay_s,
vision_period_s). The initial orientation R0 comes from the first joint_states sample (motor
encoders at rest, load-side scale, spec §5.8) or is given by the caller.

Refused with the reason (ValueError): a missing topic, IMU stamps duplicated / out of order /
off the grid (a gap: the filter needs one sample per step), a non-finite IMU sample, no usable
vision sample. Handled and counted: vision samples out of order or duplicated (the filter fuses
each stamp once, in stamp order, or counts it), non-finite vision samples (counted by the
filter), vision stamped outside the IMU record (dropped, counted here).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from flexjoint_sim import interfaces as ifc

from .. import columnar
from .record import EERecord

__all__ = ["EEBag", "read_ee_bag", "write_ee_bag"]


@dataclass
class EEBag:
    record: EERecord
    t0_ns: int                       # stamp of IMU step 0
    dt: float                        # measured IMU period (s)
    vision_delay_s: float            # median (log time - stamp) of the vision samples
    vision_period_s: float           # median stamp interval of the vision samples
    topics: dict
    dropped: dict = field(default_factory=dict)


def _points(raw) -> tuple:
    """(stamp_ns, xyz) of a PointStamped topic: the columnar decoder (cross-checked against
    `rosbags` on the first message), or `rosbags` message by message when the messages' fixed
    bytes differ (e.g. two frame_ids of one length; different lengths are refused by the reader)."""
    try:
        c = columnar.decode(raw, ("point",))
        return c["stamp_ns"], c["point"].copy()
    except columnar.NotColumnar:
        pass
    from ..bagreplay import typestore
    ts = typestore()
    st, xyz = np.empty(len(raw.log_ns), np.int64), np.empty((len(raw.log_ns), 3))
    for i, b in enumerate(raw.data):
        m = ts.deserialize_cdr(bytes(b.tobytes()), raw.msgtype)
        st[i] = int(m.header.stamp.sec) * 10**9 + int(m.header.stamp.nanosec)
        xyz[i] = (m.point.x, m.point.y, m.point.z)
    return st, xyz


def read_ee_bag(path, ns: str = "", R0: Optional[np.ndarray] = None, cfg=None) -> EEBag:
    path = Path(path)
    raw, want = columnar.read_named_topics(path, (ifc.EE_IMU, ifc.VISION, ifc.JOINT_STATES), ns,
                                           "end-effector bag")
    need = [ifc.EE_IMU, ifc.VISION] + ([ifc.JOINT_STATES] if R0 is None else [])
    missing = [w for w in need if want[w] is None]
    if missing:
        raise ValueError(f"{path}: no {', '.join(missing)} topic (topics: {sorted(raw)})")
    if raw[want[ifc.VISION]].msgtype != ifc.TYPES[ifc.VISION]:
        raise ValueError(f"{path}: {want[ifc.VISION]} is {raw[want[ifc.VISION]].msgtype}, "
                         f"expected {ifc.TYPES[ifc.VISION]}")
    try:
        imu = columnar.decode(raw[want[ifc.EE_IMU]])
    except columnar.NotColumnar as e:
        raise ValueError(f"{path}: {e}") from None
    ti, li = imu["stamp_ns"], raw[want[ifc.EE_IMU]].log_ns
    if len(ti) < 3:
        raise ValueError(f"{path}: {len(ti)} ee/imu samples")
    order = np.argsort(ti, kind="stable")
    ti = ti[order]
    d = np.diff(ti)
    if (d <= 0).any():
        raise ValueError(f"{path}: ee/imu stamps not strictly increasing ({int((d <= 0).sum())} duplicated)")
    dt_ns = int(np.median(d))
    off = np.abs(d - dt_ns) > 0.01 * dt_ns
    if off.any():
        i = int(np.argmax(off))
        raise ValueError(f"{path}: ee/imu not on one sample grid: {int(off.sum())} intervals differ from "
                         f"{dt_ns} ns (first after sample {i}: {int(d[i])} ns); the filter needs one sample per step")
    gyro, accel = imu["angular_velocity"][order], imu["linear_acceleration"][order]
    bad = ~(np.isfinite(gyro).all(axis=1) & np.isfinite(accel).all(axis=1))
    if bad.any():
        raise ValueError(f"{path}: {int(bad.sum())} non-finite ee/imu samples (first at step {int(np.argmax(bad))})")
    log_sorted = np.maximum.accumulate(li[order])          # an IMU step is available once it and all before it are
    vs, vz = _points(raw[want[ifc.VISION]])
    vl = raw[want[ifc.VISION]].log_ns
    j = np.rint((vs - ti[0]) / dt_ns).astype(np.int64)
    inside = (j >= 0) & (j < len(ti))
    dropped = {"outside_record": int((~inside).sum())}
    j, vz, vl, vs = j[inside], vz[inside], vl[inside], vs[inside]
    if len(j) == 0:
        raise ValueError(f"{path}: no vision/tcp sample stamped within the ee/imu record")
    a = np.searchsorted(log_sorted, vl, side="right") - 1  # newest IMU step logged by the vision's arrival
    a = np.maximum(a, j)                                   # logged before its own IMU step: fused when it comes
    if R0 is None:
        R0 = _rest_orientation(path, raw[want[ifc.JOINT_STATES]], cfg)
    rec = EERecord(dt_ns * 1e-9, gyro, accel, j, a, vz, np.asarray(R0, float))
    rec.check()
    sv = np.sort(vs)
    return EEBag(rec, int(ti[0]), dt_ns * 1e-9, float(np.median(vl - vs)) * 1e-9,
                 float(np.median(np.diff(sv))) * 1e-9 if len(sv) > 1 else float("nan"), dict(want), dropped)


def _rest_orientation(path, raw, cfg):
    from .robot import ImuKinematics, load_config
    try:
        js = columnar.decode(raw)
    except columnar.NotColumnar as e:
        raise ValueError(f"{path}: joint_states: {e}") from None
    cfg = cfg if cfg is not None else load_config()
    names = list(js["names"])
    miss = [n for n in cfg.joint_names if n not in names]
    if miss:
        raise ValueError(f"{path}: joints {miss} not in joint_states (names: {names})")
    i0 = int(np.argmin(js["stamp_ns"]))
    q = js["position"][i0][[names.index(n) for n in cfg.joint_names]]
    if not np.isfinite(q).all():
        raise ValueError(f"{path}: the first joint_states sample is not finite (needed for R0, spec §5.8)")
    return ImuKinematics(cfg).rest_orientation(q)


def write_ee_bag(path, rec: EERecord, t0_ns: int = 10**9, imu_stamp=None, imu_log=None, vis_stamp=None, vis_log=None,
                 vis_pos=None, gyro=None, vision: bool = True):
    """An EERecord as a rosbag2/MCAP bag written by `rosbags` (ee/imu Imu + vision/tcp PointStamped):
    IMU step k stamped and logged at t0 + k Ts, vision stamped at its capture step and logged at its
    arrival step. The keyword arrays (ns) override stamps / log times / values, to write faulty
    bags on purpose (tests, benches); vision=False leaves the vision topic out."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    Imu, H, Time, Q, V, P, PS = (T["sensor_msgs/msg/Imu"], T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"],
                                 T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Vector3"],
                                 T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/PointStamped"])
    dt = int(round(rec.Ts * 1e9))
    st = np.asarray(imu_stamp if imu_stamp is not None else t0_ns + np.arange(rec.T) * dt)
    lg = np.asarray(imu_log if imu_log is not None else st)
    vs = np.asarray(vis_stamp if vis_stamp is not None else t0_ns + rec.pos_stamp * dt)
    vl = np.asarray(vis_log if vis_log is not None else t0_ns + rec.pos_arrival * dt)
    vp = rec.pos if vis_pos is None else vis_pos
    G = rec.gyro if gyro is None else gyro
    z9 = np.zeros(9)

    def hdr(t, frame):
        return H(stamp=Time(sec=int(t) // 10**9, nanosec=int(t) % 10**9), frame_id=frame)
    msgs = []
    for k in range(rec.T):
        g, f = G[k], rec.accel[k]
        m = Imu(header=hdr(st[k], "ee_imu"), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=z9,
                angular_velocity=V(x=g[0], y=g[1], z=g[2]), angular_velocity_covariance=z9,
                linear_acceleration=V(x=f[0], y=f[1], z=f[2]), linear_acceleration_covariance=z9)
        msgs.append((int(lg[k]), 0, ts.serialize_cdr(m, m.__msgtype__)))
    if vision:
        for i in range(len(vs)):
            m = PS(header=hdr(vs[i], "world"), point=P(x=vp[i, 0], y=vp[i, 1], z=vp[i, 2]))
            msgs.append((int(vl[i]), 1, ts.serialize_cdr(m, m.__msgtype__)))
    msgs.sort(key=lambda x: x[0])
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = [w.add_connection("/" + ifc.EE_IMU, ifc.TYPES[ifc.EE_IMU], typestore=ts)]
        if vision:
            c.append(w.add_connection("/" + ifc.VISION, ifc.TYPES[ifc.VISION], typestore=ts))
        for t, ci, data in msgs:
            w.write(c[ci], t, data)
    return path
