"""Shared pieces of the recorder / bag / trainer fault tests: a real closed-loop record (the twin),
bags of it written by the recorder core or by `rosbags` alone (as `ros2 bag record` writes them),
and ROS isolation for the tests that start nodes."""
import functools
import json
import os

import numpy as np
import pytest

from flexjoint_ilc.bagio import TYPESTORE, serialize
from flexjoint_ilc.bagwrite import IterationRecorder
from flexjoint_sim import interfaces as ifc

T = TYPESTORE.types
JS_TYPE, IMU_TYPE, TRAJ_TYPE = "sensor_msgs/msg/JointState", "sensor_msgs/msg/Imu", "trajectory_msgs/msg/JointTrajectory"
T0 = 7_000_000_000                  # iteration start (sim time, ns)
TS_NS = 1_000_000
TRAINED = (ifc.LOAD_ENCODER, ifc.JOINT_STATES, ifc.COMMAND)     # what the default (hybrid) trainer reads


@pytest.fixture(scope="module")
def ros_isolated():
    """The session's private ROS domain (test/faults/conftest.py), discovery on localhost only."""
    assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"
    yield int(os.environ["ROS_DOMAIN_ID"])


@functools.lru_cache(maxsize=2)
def twin_record(samples: int = 1500):
    """Iteration 0 of the single-joint testbed (hybrid campaign's first run, all disturbances)."""
    from flexjoint_control.baseline import PIDGains
    from flexjoint_ilc.campaign import desired_trajectory
    from flexjoint_ilc.twin import Twin, TwinSetup
    from flexjoint_sim.params import load_single_joint_config
    sim = load_single_joint_config(None, {"disturbances": {"dfm_amplitude": 0.2, "spring_enabled": True}})
    d = desired_trajectory(sim.Ts, samples)
    return Twin(TwinSetup(sim, {}, PIDGains())).run_iteration(0, 0, d, d.copy(), None, 0, {"learner_state": {}})


def stamp(j, t0=T0):
    ns = t0 + j * TS_NS
    return T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def header(j, t0=T0):
    return T["std_msgs/msg/Header"](stamp=stamp(j, t0), frame_id="")


def joint_state(j, names, pos=(), vel=(), eff=(), t0=T0):
    return T[JS_TYPE](header=header(j, t0), name=list(names), position=np.array(pos, float),
                      velocity=np.array(vel, float), effort=np.array(eff, float))


def imu(j, gz, ax, gyro=True, t0=T0):
    V, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    cov = np.zeros(9)
    gcov = cov.copy()
    if not gyro:
        gcov[0] = -1.0
    return T[IMU_TYPE](header=header(j, t0), orientation=Q(x=0, y=0, z=0, w=1), orientation_covariance=cov,
                       angular_velocity=V(x=0, y=0, z=gz), angular_velocity_covariance=gcov,
                       linear_acceleration=V(x=ax, y=0, z=0), linear_acceleration_covariance=cov)


def trajectory(pos, eff=None, names=("joint1",), t0=T0):
    P, D = T["trajectory_msgs/msg/JointTrajectoryPoint"], T["builtin_interfaces/msg/Duration"]
    pts = [P(positions=np.array([p]), velocities=np.zeros(0), accelerations=np.zeros(0),
             effort=np.array([] if eff is None else [eff[j]]), time_from_start=D(sec=(j * TS_NS) // 10**9,
                                                                                  nanosec=(j * TS_NS) % 10**9))
           for j, p in enumerate(pos)]
    return T[TRAJ_TYPE](header=header(0, t0), joint_names=list(names), points=pts)


def meta_for(path, rec, t0=T0, **extra):
    m = {k: v for k, v in rec.meta.items() if k not in ("t0_ns", "bag_path")}
    m.update(schema_version=1, iteration_k=rec.k, t0_ns=t0, Ts=rec.Ts, N_s=rec.N_s, joint_names=["joint1"],
             bag_path=str(path), **extra)
    return m


def stream_messages(rec, j, names=("joint1",), t0=T0, pick=None):
    """The messages of sample j of a record, as the plant / controller / estimator publish them.
    `pick` maps a joint name list to reorder or extend (extra joints get 0)."""
    def col(topic, field):
        return float(rec.streams[topic][field][j, 0])

    def js(topic, **fields):
        if pick is None:
            return joint_state(j, names, **{k: [v] for k, v in fields.items()}, t0=t0)
        full = {k: [v if n == names[0] else 0.25 * (i + 1) for i, n in enumerate(pick)] for k, v in fields.items()}
        return joint_state(j, pick, **full, t0=t0)
    return {
        ifc.JOINT_STATES: js(ifc.JOINT_STATES, pos=col(ifc.JOINT_STATES, "position"), vel=0.0, eff=0.0),
        ifc.LOAD_ENCODER: js(ifc.LOAD_ENCODER, pos=col(ifc.LOAD_ENCODER, "position")),
        ifc.COMMAND: js(ifc.COMMAND, eff=col(ifc.COMMAND, "effort")),
        ifc.GROUND_TRUTH: js(ifc.GROUND_TRUTH, pos=col(ifc.GROUND_TRUTH, "position")),
        ifc.LOAD_IMU_1: imu(j, col(ifc.LOAD_IMU_1, "gyro_z"), col(ifc.LOAD_IMU_1, "acc_x"), t0=t0),
        ifc.LOAD_IMU_2: imu(j, 0.0, col(ifc.LOAD_IMU_2, "acc_x"), gyro=False, t0=t0),
    }


def write_recorder_bag(path, rec, topics=TRAINED, tweak=None, t0=T0, close=True):
    """The record as our recorder writes it (recorder core, the same bytes the node would see).
    `tweak(topic, j, msg)` may modify a message before it is serialised."""
    r = IterationRecorder(meta_for(path, rec, t0, sample_topics=list(topics)))
    r.offer(ifc.PLAN, serialize(trajectory(rec.plan[:, 0], rec.plan_effort[:, 0], t0=t0), TRAJ_TYPE))
    r.offer(ifc.DESIRED, serialize(trajectory(rec.desired[:, 0], t0=t0), TRAJ_TYPE))
    for j in range(rec.N_s):
        for topic, msg in stream_messages(rec, j, t0=t0).items():
            if topic in topics:
                if tweak is not None:
                    tweak(topic, j, msg)
                r.offer(topic, serialize(msg, ifc.TYPES[topic]))
    return r.close() if close else r


def write_ros2_record_bag(path, rec, namespace="/my_robot", pick=("shoulder", "joint1", "wrist"), t0=T0):
    """The same iteration as `ros2 bag record -a -s mcap` on a robot would hold it, written with
    rosbags alone: absolute names under a namespace, /clock, /rosout and other topics beside ours,
    offered QoS, samples before and after the iteration window, extra joints in every JointState,
    log time = receive time (a little after the stamp), no flexjoint recorder summary."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
    from rosbags.rosbag2 import StoragePlugin, Writer
    inf = QosTime(sec=9223372036, nsec=854775807)
    qos = [Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, inf, inf,
               QosLiveliness.AUTOMATIC, inf, False)]
    ns = namespace.rstrip("/")
    meta = meta_for(path, rec, t0)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for topic in list(TRAINED) + [ifc.PLAN, ifc.DESIRED, ifc.ITERATION_META, "diagnostics", "robot_description"]:
            mt = ifc.TYPES.get(topic, "std_msgs/msg/String")
            conns[topic] = w.add_connection(f"{ns}/{topic}", mt, typestore=TYPESTORE, offered_qos_profiles=qos)
        conns["/clock"] = w.add_connection("/clock", "rosgraph_msgs/msg/Clock", typestore=TYPESTORE, offered_qos_profiles=qos)
        conns["/rosout"] = w.add_connection("/rosout", "rcl_interfaces/msg/Log", typestore=TYPESTORE, offered_qos_profiles=qos)
        w.write(conns[ifc.ITERATION_META], t0 - 5 * TS_NS, serialize(T["std_msgs/msg/String"](data=json.dumps(meta)),
                                                                     "std_msgs/msg/String"))
        w.write(conns[ifc.DESIRED], t0 - 4 * TS_NS, serialize(trajectory(rec.desired[:, 0], t0=t0), TRAJ_TYPE))
        w.write(conns[ifc.PLAN], t0 - 3 * TS_NS, serialize(trajectory(rec.plan[:, 0], rec.plan_effort[:, 0], t0=t0),
                                                           TRAJ_TYPE))
        w.write(conns["robot_description"], t0 - 3 * TS_NS, serialize(T["std_msgs/msg/String"](data="<robot/>"),
                                                                      "std_msgs/msg/String"))
        Clock = T["rosgraph_msgs/msg/Clock"]
        for j in range(-20, rec.N_s + 20):                  # the bag runs before and after the iteration
            jj = min(max(j, 0), rec.N_s - 1)
            w.write(conns["/clock"], t0 + j * TS_NS, serialize(Clock(clock=stamp(j, t0)), "rosgraph_msgs/msg/Clock"))
            msgs = stream_messages(rec, jj, t0=t0, pick=list(pick))
            for topic in TRAINED:
                m = msgs[topic]
                m.header.stamp = stamp(j, t0)
                w.write(conns[topic], t0 + j * TS_NS + 150_000, serialize(m, ifc.TYPES[topic]))
    return path
