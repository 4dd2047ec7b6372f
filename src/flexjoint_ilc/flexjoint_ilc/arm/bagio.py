"""Arm iteration bags (rosbag2 / MCAP): write an ArmIterationRecord, read one back for the trainer.

One bag per iteration, in the layout of the single-joint recorder (flexjoint_ilc.bagio: metadata,
latched plan / desired stamped t0, 1 kHz sample streams on the grid t0 + j Ts, summary):
joint_states (motor encoders in load-side scale, effort = applied torque), ee/imu (tool IMU) and
effort_command (the controller's u). read_arm_iteration() takes joint_states and the command
through flexjoint_ilc.bagio.read_iteration (completeness, grid, joints by name, foreign bags
refused) and the 3-axis IMU on the same grid; ground truth is never read (a robot has none).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from flexjoint_estimation.arm.estimator import ArmRecord
from flexjoint_sim import interfaces as ifc

from ..bagio import TYPESTORE, BagError, read_iteration, serialize
from ..bagwrite import IterationRecorder
from .record import ArmIterationRecord

ARM_BAG_STREAMS = (ifc.JOINT_STATES, ifc.EE_IMU, ifc.COMMAND)


def _msgs():
    T = TYPESTORE.types
    return (T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"], T["sensor_msgs/msg/JointState"],
            T["sensor_msgs/msg/Imu"], T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"],
            T["trajectory_msgs/msg/JointTrajectory"], T["trajectory_msgs/msg/JointTrajectoryPoint"],
            T["builtin_interfaces/msg/Duration"])


def write_arm_bag(rec: ArmIterationRecord, path, t0_ns: int = 1_000_000_000) -> Path:
    """The record's learnable part as one iteration bag (what the arm's recorder writes)."""
    Time, Header, JS, Imu, V3, Q, JT, JTP, Dur = _msgs()
    names = list(rec.meta["joint_names"])
    Ts_ns = round(rec.Ts * 1e9)
    meta = {k: v for k, v in rec.meta.items() if k not in ("bag_path", "t0_ns", "sample_topics")}
    meta.update(bag_path=str(path), t0_ns=int(t0_ns), sample_topics=list(ARM_BAG_STREAMS), N_s=rec.N_s)
    w = IterationRecorder(json.loads(json.dumps(meta)))
    N = np.asarray(_gear_ratios(), float)

    def hdr(j):
        ns = t0_ns + j * Ts_ns
        return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="")

    def traj(pos, eff):
        pts = [JTP(positions=pos[j].copy(), velocities=np.zeros(0), accelerations=np.zeros(0),
                   effort=np.zeros(0) if eff is None else eff[j].copy(),
                   time_from_start=Dur(sec=(j * Ts_ns) // 10**9, nanosec=(j * Ts_ns) % 10**9))
               for j in range(pos.shape[0])]
        return JT(header=hdr(0), joint_names=names, points=pts)

    w.offer(ifc.PLAN, serialize(traj(rec.plan, rec.plan_effort), ifc.TYPES[ifc.PLAN]))
    w.offer(ifc.DESIRED, serialize(traj(rec.desired, None), ifc.TYPES[ifc.DESIRED]))
    s, z9 = rec.sensors, np.zeros(9)
    for j in range(rec.N_s):
        h = hdr(j)
        w.offer(ifc.JOINT_STATES, serialize(JS(header=h, name=names, position=s.q_m[j] / N, velocity=s.dq_m[j] / N,
                                               effort=s.tau_m[j].copy()), ifc.TYPES[ifc.JOINT_STATES]))
        f, g = s.f_a[j], s.omega_g[j]
        w.offer(ifc.EE_IMU, serialize(Imu(header=h, orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                                          orientation_covariance=np.r_[-1.0, np.zeros(8)],
                                          angular_velocity=V3(x=g[0], y=g[1], z=g[2]), angular_velocity_covariance=z9,
                                          linear_acceleration=V3(x=f[0], y=f[1], z=f[2]),
                                          linear_acceleration_covariance=z9), ifc.TYPES[ifc.EE_IMU]))
        w.offer(ifc.COMMAND, serialize(JS(header=h, name=names, position=np.zeros(0), velocity=np.zeros(0),
                                          effort=rec.command[j].copy()), ifc.TYPES[ifc.COMMAND]))
    w.close()
    return Path(path)


def as_recorded(rec: ArmIterationRecord) -> ArmIterationRecord:
    """The record as a bag carries it back: joint_states hold the motor encoders in load-side
    scale (q_m / N), and the reader multiplies by N, which moves q_m and dq_m by an ulp or so. The
    arm loop is chaotic at the encoder resolution (docs/ilc.md, "Rounding"), so learning from the
    in-memory record and from its bag would part after one iteration: the in-memory campaign learns
    from this instead, bit-equal to read_arm_iteration(write_arm_bag(rec))."""
    from dataclasses import replace
    N = np.asarray(_gear_ratios(), float)
    s = rec.sensors
    return replace(rec, sensors=replace(s, q_m=(s.q_m / N) * N, dq_m=(s.dq_m / N) * N))


def _gear_ratios():
    from flexjoint_sim.model.nominal import robot_model
    return robot_model("fanuc_m16ib").nominal.N


def _vectors_on_grid(path, meta: dict, namespace, topic: str, fields: tuple, why: str) -> list:
    """Per field (a function msg -> 3-vector), an (N_s, 3) array of `topic` on the iteration grid;
    BagError if the stream is absent (`why` says who needs it) or a slot is empty."""
    from rosbags.highlevel import AnyReader

    from ..bagio import valid_stamp_ns
    from flexjoint_sim.topic_names import match_topics
    N_s, t0, Ts_ns = int(meta["N_s"]), int(meta["t0_ns"]), round(float(meta["Ts"]) * 1e9)
    out = [np.full((N_s, 3), np.nan) for _ in fields]
    with AnyReader([Path(path)], default_typestore=TYPESTORE) as r:
        m = match_topics([c.topic for c in r.connections], [topic], namespace)
        conns = [c for c in r.connections if c.topic == m.topics.get(topic)]
        if not conns:
            raise BagError(f"{path}: no {topic} stream: {why}")
        for c, _t, raw in r.messages(connections=conns):
            t = valid_stamp_ns(bytes(raw))
            if t is None or t < t0 or (t - t0) % Ts_ns or (t - t0) // Ts_ns >= N_s:
                continue
            j = (t - t0) // Ts_ns
            msg = TYPESTORE.deserialize_cdr(bytes(raw), c.msgtype)
            for a, f in zip(out, fields):
                v = f(msg)
                a[j] = (v.x, v.y, v.z)
    missing = np.flatnonzero(~np.isfinite(out[0]).all(axis=1))
    if missing.size:
        raise BagError(f"iteration bag {path} is incomplete: {topic}: {N_s - missing.size} of {N_s} samples "
                       f"(first missing j={int(missing[0])})")
    return out


def _imu_on_grid(path, meta: dict, namespace) -> tuple:
    """ee/imu as (f_a, omega_g) (N_s, 3) on the iteration grid; BagError if a slot is empty."""
    f_a, w_g = _vectors_on_grid(path, meta, namespace, ifc.EE_IMU,
                                (lambda m: m.linear_acceleration, lambda m: m.angular_velocity),
                                "the arm trainer needs the tool accelerometer")
    return f_a, w_g


def read_arm_truth(path, meta: dict, namespace: str | None = None) -> dict:
    """The simulator's ground truth of a graph iteration bag, for evaluation only (TCP RMS, IMU RMS)
    and never for learning: {q_l, dq_l (N_s, n) from ground_truth/joint_states, tcp (N_s, 3) from
    ground_truth/tcp_pose}. A robot's bag has none: BagError."""
    rec = read_iteration(path, streams=(ifc.GROUND_TRUTH,), namespace=namespace)
    gt = rec.streams[ifc.GROUND_TRUTH]
    (tcp,) = _vectors_on_grid(path, meta, namespace, ifc.GROUND_TRUTH_TCP, (lambda m: m.pose.position,),
                              "the evaluation (TCP RMS) needs the simulator's TCP truth")
    return {"q_l": gt["position"], "dq_l": gt["velocity"], "tcp": tcp}


def read_arm_iteration(path, namespace: str | None = None, iteration: int | None = None) -> ArmIterationRecord:
    """One arm iteration bag -> ArmIterationRecord (no truth). Raises BagError with the reason."""
    rec = read_iteration(path, streams=(ifc.JOINT_STATES, ifc.COMMAND), namespace=namespace, iteration=iteration)
    meta = dict(rec.meta)
    if meta.get("robot") != "fanuc_m16ib":
        raise BagError(f"{path}: iteration bag of robot {meta.get('robot')!r}, not the arm (fanuc_m16ib)")
    js, cmd = rec.streams[ifc.JOINT_STATES], rec.streams[ifc.COMMAND]
    for key in ("position", "velocity", "effort"):
        if key not in js:
            raise BagError(f"{path}: {ifc.JOINT_STATES} carries no {key}; the arm trainer needs it")
    if "effort" not in cmd:
        raise BagError(f"{path}: {ifc.COMMAND} carries no effort")
    N = np.asarray(_gear_ratios(), float)
    f_a, w_g = _imu_on_grid(path, meta, namespace)
    sensors = ArmRecord(js["position"] * N, js["velocity"] * N, js["effort"], None, f_a, w_g)
    return ArmIterationRecord(meta, rec.desired, rec.plan, rec.plan_effort, cmd["effort"], sensors, {}, str(path))
