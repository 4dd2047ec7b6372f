"""Arm records from rosbag2 bags: joint_states + ee/imu -> ArmRecord (the offline side of ch. 5).

Conventions (flexjoint_sim.interfaces, DESIGN §6): joint_states carries the motor encoders in
load-side scale (position = q_m / N, velocity = qd_m / N) and the applied motor torque in effort;
ee/imu the tool IMU (angular_velocity = gyro, linear_acceleration = specific force, IMU axes).
Joints are taken by name (extra joints are ignored, a missing one is an error), topics match with
or without a leading '/' and under a namespace. The sample period comes from the joint_states
stamps; the IMU is aligned to them by stamp. Read through the columnar fast path
(flexjoint_estimation.columnar), which reproduces what `rosbags` decodes or declines.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from flexjoint_sim import interfaces as ifc

from .. import columnar
from .estimator import ArmRecord

__all__ = ["ArmBag", "read_arm_bag"]


@dataclass
class ArmBag:
    record: ArmRecord
    t_ns: np.ndarray
    dt: float
    joint_names: tuple
    topics: dict
    lost: int = 0                          # samples missing from the grid (t_ns holds the present ones)
    gaps: int = 0                          # runs of missing samples


def read_arm_bag(path, joint_names: Sequence[str], N, ns: str = "", allow_gaps: bool = False) -> ArmBag:
    """The arm streams of a bag as an ArmRecord (motor side: q_m = N position, qd_m = N velocity).

    Raises ValueError with the reason when the bag cannot be used correctly (missing topic or
    joint, stamps not strictly increasing, stamps off one sample grid, IMU samples missing). Samples
    missing from the grid (a recorder that dropped some) are counted in ArmBag.lost / gaps, not
    refused when allow_gaps (the online settings predict across them, replay_arm); else refused,
    since a whole-record pass would take the samples either side of a gap for neighbours."""
    path = Path(path)
    raw, want = columnar.read_named_topics(path, (ifc.JOINT_STATES, ifc.EE_IMU), ns, "arm bag")
    missing = [w for w, t in want.items() if t is None]
    if missing:
        raise ValueError(f"{path}: no {', '.join(missing)} topic (topics: {sorted(raw)})")
    try:
        js = columnar.decode(raw[want[ifc.JOINT_STATES]], ("position", "velocity", "effort"))
        imu = columnar.decode(raw[want[ifc.EE_IMU]], ("angular_velocity", "linear_acceleration"))
    except columnar.NotColumnar as e:
        raise ValueError(f"{path}: {e}") from None
    names = list(js["names"])
    idx = []
    for j in joint_names:
        if j not in names:
            raise ValueError(f"{path}: joint {j!r} not in joint_states (names: {names})")
        idx.append(names.index(j))
    t = js["stamp_ns"]
    order = None if (np.diff(t) > 0).all() else np.argsort(t, kind="stable")     # None: in order already
    t = t if order is None else t[order]
    if len(t) < 3 or not (np.diff(t) > 0).all():
        raise ValueError(f"{path}: joint_states stamps are not strictly increasing")
    dts = np.diff(t)
    dt_ns = int(np.median(dts))
    steps = np.rint(dts / dt_ns)
    if np.abs(dts - steps * dt_ns).max() > 0.01 * dt_ns:
        raise ValueError(f"{path}: joint_states is not on one sample grid (periods {dts.min()}..{dts.max()} ns, "
                         f"median {dt_ns})")
    lost = int((steps - 1).sum())          # samples missing on the grid: gaps (replay predicts across them)
    if lost and not allow_gaps:
        raise ValueError(f"{path}: joint_states lost {lost} samples in {int((steps > 1).sum())} gaps (first after "
                         f"t={t[np.argmax(steps > 1)] * 1e-9:.6f} s); a whole-record pass needs every sample")
    N = np.asarray(N, float)
    pos, vel, eff = (js[f][:, idx] if order is None else js[f][order][:, idx]
                     for f in ("position", "velocity", "effort"))
    ti = imu["stamp_ns"]
    if np.array_equal(ti, t):                          # the IMU on the joint_states stamps, in order
        f_a, w_g = imu["linear_acceleration"], imu["angular_velocity"]
    else:
        io = np.argsort(ti, kind="stable")
        ti = ti[io]
        k = np.searchsorted(ti, t)
        ok = (k < len(ti)) & (ti[np.minimum(k, len(ti) - 1)] == t)
        if not ok.all():
            raise ValueError(f"{path}: {int((~ok).sum())} joint_states samples have no ee/imu sample with the "
                             "same stamp")
        f_a = imu["linear_acceleration"][io][k]
        w_g = imu["angular_velocity"][io][k]
    rec = ArmRecord(pos * N, vel * N, eff, None, f_a, w_g)
    return ArmBag(rec, t, dt_ns * 1e-9, tuple(joint_names), dict(want), lost, int((steps > 1).sum()))
