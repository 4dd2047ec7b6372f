"""Iteration bags: write with the recorder core, read back with rosbags and with mcap (independent)."""
import json
import shutil

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer

from flexjoint_ilc.bagio import TYPESTORE, BagError, read_iteration, serialize
from flexjoint_ilc.bagwrite import IterationRecorder
from flexjoint_ilc.trainer import SETTINGS, Plan, TrainerConfig, main as trainer_main, train, train_from_bag
from flexjoint_sim import interfaces as ifc

T = TYPESTORE.types
Ts, N_s, T0 = 1e-3, 200, 5_000_000_000


def stamp(j):
    ns = T0 + j * 1_000_000
    return T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def header(j):
    return T["std_msgs/msg/Header"](stamp=stamp(j), frame_id="")


def joint_state(j, pos, vel=(), eff=()):
    return T["sensor_msgs/msg/JointState"](header=header(j), name=["joint1"], position=np.array(pos, float),
                                          velocity=np.array(vel, float), effort=np.array(eff, float))


def imu(j, gz, ax):
    V, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    cov = np.zeros(9)
    return T["sensor_msgs/msg/Imu"](header=header(j), orientation=Q(x=0, y=0, z=0, w=1), orientation_covariance=cov,
                                    angular_velocity=V(x=0, y=0, z=gz), angular_velocity_covariance=cov,
                                    linear_acceleration=V(x=ax, y=0, z=0), linear_acceleration_covariance=cov)


def trajectory(pos, eff=None):
    P, D = T["trajectory_msgs/msg/JointTrajectoryPoint"], T["builtin_interfaces/msg/Duration"]
    pts = [P(positions=np.array([p]), velocities=np.zeros(0), accelerations=np.zeros(0),
             effort=np.array([] if eff is None else [eff[j]]), time_from_start=D(sec=0, nanosec=j * 1_000_000))
           for j, p in enumerate(pos)]
    return T["trajectory_msgs/msg/JointTrajectory"](header=header(0), joint_names=["joint1"], points=pts)


def write_bag(path, n_samples=N_s, k=0, desired=None, plan=None, enc=None):
    desired = np.linspace(0, 0.1, N_s) if desired is None else desired
    plan = desired + 1e-4 if plan is None else plan
    enc = desired - 2e-4 * np.sin(np.linspace(0, 3, N_s)) if enc is None else enc
    meta = {"schema_version": 1, "iteration_k": k, "t0_ns": T0, "Ts": Ts, "N_s": N_s,
            "joint_names": ["joint1"], "bag_path": str(path)}
    rec = IterationRecorder(meta)
    rec.offer(ifc.PLAN, serialize(trajectory(plan), ifc.TYPES[ifc.PLAN]))
    rec.offer(ifc.DESIRED, serialize(trajectory(desired), ifc.TYPES[ifc.DESIRED]))
    for j in range(n_samples):
        js = serialize(joint_state(j, [plan[j]], [0.0], [0.0]), "sensor_msgs/msg/JointState")
        for topic in (ifc.JOINT_STATES, ifc.GROUND_TRUTH, ifc.COMMAND, ifc.CONTROLLER_REFERENCE, ifc.LOAD_ESTIMATE):
            rec.offer(topic, js)
        rec.offer(ifc.LOAD_ENCODER, serialize(joint_state(j, [enc[j]]), "sensor_msgs/msg/JointState"))
        for topic in (ifc.LOAD_IMU_1, ifc.LOAD_IMU_2):
            rec.offer(topic, serialize(imu(j, 0.01, 0.1), "sensor_msgs/msg/Imu"))
    # a sample outside the window is dropped, not recorded
    assert not rec.offer(ifc.JOINT_STATES, serialize(joint_state(N_s + 5, [0.0], [0.0], [0.0]), "sensor_msgs/msg/JointState"))
    return rec.close(), desired, plan, enc


def test_round_trip_with_rosbags_and_mcap(tmp_path):
    bag = tmp_path / "iter_000"
    summary, desired, plan, enc = write_bag(bag)
    assert summary["complete"] and summary["counts"][ifc.LOAD_ENCODER] == N_s
    # rosbags high-level reader: topics, types, counts
    with AnyReader([bag], default_typestore=TYPESTORE) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        types = {c.topic: c.msgtype for c in r.connections}
    for topic in ifc.SAMPLE_TOPICS:          # rosbag2 convention: absolute names in the bag
        assert counts["/" + topic] == N_s and types["/" + topic] == ifc.TYPES[topic]
    assert counts["/" + ifc.PLAN] == 1 and counts["/" + ifc.ITERATION_META] == 1
    # the mcap library with its own ROS 2 decoder reads the same storage file
    mcap_file = next(bag.glob("*.mcap"))
    seen = {}
    with open(mcap_file, "rb") as f:
        for _s, ch, _m, ros_msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            seen.setdefault(ch.topic, []).append(ros_msg)
    assert len(seen["/" + ifc.LOAD_ENCODER]) == N_s
    assert seen["/" + ifc.LOAD_ENCODER][17].position[0] == pytest.approx(enc[17], abs=0)
    rec = read_iteration(bag)
    assert np.array_equal(rec.desired[:, 0], desired) and np.array_equal(rec.plan[:, 0], plan)
    assert np.array_equal(rec.streams[ifc.LOAD_ENCODER]["position"][:, 0], enc)


def test_trainer_is_a_pure_function_of_the_bag(tmp_path):
    bag = tmp_path / "iter_000"
    write_bag(bag)
    copy = tmp_path / "copy_of_iter_000"
    shutil.copytree(bag, copy)
    a, b = train_from_bag(bag), train_from_bag(copy)
    assert a.positions.tobytes() == b.positions.tobytes() and a.digest() == b.digest()
    assert a.info["bag_hash"] == b.info["bag_hash"]


def test_truncated_bag_refused(tmp_path):
    bag = tmp_path / "iter_000"
    write_bag(bag, n_samples=N_s - 37)
    with pytest.raises(BagError, match=r"incomplete: .*163 of 200"):
        train_from_bag(bag)


def test_corrupt_file_refused_and_cli_keeps_previous_plan(tmp_path, capsys):
    bag = tmp_path / "iter_000"
    write_bag(bag)
    f = next(bag.glob("*.mcap"))
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])      # cut the file in half
    with pytest.raises(BagError):
        train_from_bag(bag)
    out = tmp_path / "plan_001.npz"
    assert trainer_main([str(bag), "--out", str(out)]) == 2
    assert not out.exists() and "refused" in capsys.readouterr().err


def test_foreign_bag_refused(tmp_path):
    """A valid rosbag2/MCAP bag made with rosbags alone, but not an iteration record."""
    bag = tmp_path / "foreign"
    w = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    c = w.add_connection(ifc.JOINT_STATES, "sensor_msgs/msg/JointState", typestore=TYPESTORE)
    w.write(c, T0, serialize(joint_state(0, [0.0], [0.0], [0.0]), "sensor_msgs/msg/JointState"))
    w.close()
    with pytest.raises(BagError, match="not a flexjoint iteration bag"):
        read_iteration(bag)
    with pytest.raises(BagError, match="not a rosbag2 folder"):
        read_iteration(tmp_path / "does_not_exist")


def test_recorder_refuses_to_overwrite(tmp_path):
    bag = tmp_path / "iter_000"
    write_bag(bag)
    with pytest.raises(BagError, match="already exists"):
        IterationRecorder({"schema_version": 1, "iteration_k": 0, "t0_ns": T0, "Ts": Ts, "N_s": N_s, "bag_path": str(bag)})


def test_plan_save_load_round_trip(tmp_path):
    p = Plan(np.random.default_rng(1).normal(size=(50, 1)), np.ones((50, 1)), ["joint1"], Ts, {"a": 1})
    q = Plan.load(p.save(tmp_path / "p.npz"))
    assert q.digest() == p.digest() and q.info == {"a": 1} and q.joint_names == ["joint1"]
    with AnyReader([p.save_bag(tmp_path / "plan_bag")], default_typestore=TYPESTORE) as r:
        (c, _, raw), = list(r.messages())
        msg = r.deserialize(raw, c.msgtype)
    assert c.topic == "/" + ifc.PLAN and len(msg.points) == 50 and msg.points[7].positions[0] == p.positions[7, 0]
    assert msg.points[7].effort[0] == 1.0 and msg.points[7].time_from_start.nanosec == 7_000_000


def test_recorder_waits_for_as_they_come_streams(tmp_path):
    """A delayed 100 Hz stream (extra_topics, e.g. vision) delivers its last messages after the
    1 kHz streams are complete: the recorder core says when it has caught up."""
    meta = {"schema_version": 1, "iteration_k": 0, "t0_ns": T0, "Ts": Ts, "N_s": N_s, "bag_path": str(tmp_path / "b"),
            "sample_topics": [ifc.JOINT_STATES], "extra_topics": {ifc.VISION: ifc.TYPES[ifc.VISION]}}
    rec = IterationRecorder(meta)
    P = T["geometry_msgs/msg/PointStamped"]
    Pt = T["geometry_msgs/msg/Point"]
    for j in range(N_s):
        assert rec.offer(ifc.JOINT_STATES, serialize(joint_state(j, [0.0]), "sensor_msgs/msg/JointState"))
        if j % 10 == 0 and j + 10 < N_s - 30:              # vision lagging 40 ms behind at the end
            rec.offer(ifc.VISION, serialize(P(header=header(j), point=Pt(x=0.0, y=0.0, z=0.0)),
                                            "geometry_msgs/msg/PointStamped"))
    assert rec.complete and not rec.extras_caught_up(10_000_000)
    for j in range(N_s - 40, N_s, 10):
        rec.offer(ifc.VISION, serialize(P(header=header(j), point=Pt(x=0.0, y=0.0, z=0.0)),
                                        "geometry_msgs/msg/PointStamped"))
    assert rec.extras_caught_up(10_000_000)
    rec.close("")


def test_fast_mcap_writer_is_byte_identical_to_the_library():
    """The recorder's add_message shortcut writes exactly the bytes of mcap's own Writer
    (chunks, message indexes, statistics, summary), with out-of-order times and flushes."""
    import io
    import random

    from mcap.writer import CompressionType, Writer as LibWriter

    from flexjoint_ilc.mcapbag import _Writer
    outs = []
    for cls in (LibWriter, _Writer):
        rng = random.Random(3)
        buf = io.BytesIO()
        w = cls(buf, chunk_size=4096, compression=CompressionType.NONE)
        w.start("ros2", "test")
        sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        chans = [w.register_channel(f"/t{i}", "cdr", sid, {"offered_qos_profiles": ""}) for i in range(3)]
        for j in range(3000):
            t = 10**9 + j * 10**6 + rng.randrange(-3 * 10**6, 3 * 10**6)
            w.add_message(rng.choice(chans), t, rng.randbytes(rng.randrange(0, 300)), t + 7, j % 5)
            if j % 700 == 0:
                w.flush()
        w.finish()
        outs.append(buf.getvalue())
    assert len(outs[0]) > 100_000 and outs[0] == outs[1]


def _modules_entered(fn) -> list:
    """Modules of the flexjoint packages whose Python functions run while fn() runs, in call order."""
    return _collapse(m for m, _f, _r in _trace_stages(fn))


def _collapse(seq) -> list:
    out = []
    for m in seq:
        if not out or out[-1] != m:
            out.append(m)
    return out


_ORCHESTRATOR = ("train_from_bag", "train")      # flexjoint_ilc.trainer: the frames that only sequence stages


def _trace_stages(fn) -> list:
    """(module, function, stage root) of every flexjoint Python call while fn() runs. The stage
    root is the frame the orchestrator (trainer.train_from_bag / train, with their own
    comprehensions) called directly: (module, function) of that call, or None for the orchestrator."""
    import sys

    def is_orch(f):
        if f is None or f.f_globals.get("__name__") != "flexjoint_ilc.trainer":
            return False
        name = f.f_code.co_name
        return name in _ORCHESTRATOR or (name.startswith("<") and name != "<lambda>" and is_orch(f.f_back))

    seen = []

    def prof(frame, event, _arg):
        if event != "call":
            return
        mod = frame.f_globals.get("__name__", "")
        if not mod.startswith("flexjoint_"):
            return
        root, f = None, frame
        while f is not None and not is_orch(f):
            root, f = f, f.f_back
        seen.append((mod, frame.f_code.co_name,
                     None if root is None else (root.f_globals.get("__name__", ""), root.f_code.co_name)))
    sys.setprofile(prof)
    try:
        fn()
    finally:
        sys.setprofile(None)
    return seen


# stage of a call the orchestrator makes, by the callee's module (None: the trainer's own helpers and checks)
def _stage(module: str):
    if module in ("flexjoint_ilc.bagio", "flexjoint_ilc.mcapbag"):
        return "read"
    if module.startswith(("flexjoint_sim.", "flexjoint_control.")):
        return "model"
    if module == "flexjoint_ilc.laws":
        return "laws"
    return None


@pytest.mark.parametrize("setting", list(SETTINGS))
def test_train_goes_bag_to_model_layer_to_laws_only(tmp_path, setting):
    """Issue 13: one train() reads the bag (ilc), builds the nominal model from the model layer
    (flexjoint_sim.model) and applies the laws (ilc), without returning to a stage it has left.

    The reading this test holds. train_from_bag/train only sequence stages; every call they make
    belongs to the stage of its callee's module: read (bagio, mcapbag), model (flexjoint_sim; the
    control layer too for NormOpt(L), whose lifted G is the nominal loop with the real controller,
    which sim cannot import), laws (ilc.laws); the trainer's own helpers and learning_data's
    checks belong to no stage. Then:
    1. the stages come in the order read -> model -> laws, each once;
    2. the model stage is ONE call into the model layer (learning_model; NormOpt: then one
       closed_loop_impulse), and it builds the nominal model once (one robot_model, one YAML);
    3. model knowledge (flexjoint_sim other than topic_names and model.lti) runs only inside the
       model stage: the laws get plain arrays and rebuild nothing;
    4. the two sim modules other stages use are library functions on data, not model knowledge:
       topic_names (the one naming rule of every bag reader, estimation's too) inside the read
       stage, model.lti.apply_rational (applying the coefficients the model stage built; the
       controller's feedforward uses the same function, so it cannot move into ilc, and no scipy
       call reproduces its arithmetic to the last bit) inside the laws.
    Hence flexjoint_sim is not one contiguous block of the raw trace (topic_names while reading,
    lti inside the laws), but model knowledge is, and nothing goes back to an earlier stage."""
    from flexjoint_control.baseline import closed_loop_impulse
    bag = tmp_path / "iter_000"
    write_bag(bag)
    cfg = TrainerConfig(setting=setting)            # the configuration is built before, not by train()
    closed_loop_impulse.cache_clear()               # a cached lifted G would hide the control stage
    calls = _trace_stages(lambda: train_from_bag(bag, cfg))
    mods = _collapse(m for m, _f, _r in calls)
    packages = {m.split(".")[0] for m in mods}
    normopt = setting == "NormOpt(L)"
    assert packages == {"flexjoint_ilc", "flexjoint_sim"} | ({"flexjoint_control"} if normopt else set()), mods
    assert "flexjoint_ilc.bagio" in mods and "flexjoint_sim.model.nominal" in mods and "flexjoint_ilc.laws" in mods
    assert mods.index("flexjoint_ilc.bagio") < mods.index("flexjoint_sim.model.nominal") < mods.index("flexjoint_ilc.laws")
    roots = _collapse(r for _m, _f, r in calls if r is not None)          # the orchestrator's calls, in order
    stages = _collapse(s for s in map(_stage, (m for m, _f in roots)) if s)
    assert stages == ["read", "model", "laws"], (1, stages, roots)
    model_calls = [r for r in roots if _stage(r[0]) == "model" and not r[1].startswith("__")]  # not lru_cache's hash
    assert model_calls == [("flexjoint_sim.model.learning", "learning_model")] + (
        [("flexjoint_control.baseline", "closed_loop_impulse")] if normopt else []), (2, roots)
    assert sum(1 for m, f, _r in calls if (m, f) == ("flexjoint_sim.model.nominal", "robot_model")) == 1, (2, mods)
    assert sum(1 for m, f, _r in calls if f == "load_single_joint_config") == 1, (2, mods)
    for m, f, r in calls:
        if r is None or not m.startswith("flexjoint_sim."):
            continue
        where = _stage(r[0])
        if m == "flexjoint_sim.topic_names":
            assert where == "read", (4, m, f, r)
        elif m == "flexjoint_sim.model.lti":
            assert where in ("laws", "model"), (4, m, f, r)
        else:
            assert where == "model", (3, m, f, r)
