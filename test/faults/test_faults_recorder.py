"""Fault catalogue, recorder core and bags (issue 11 items 1-2, issue 12 rows): what the recorder
does with bad stamps, malformed metadata, and what a killed recording leaves. No ROS here; the
node itself is attacked in test_faults_recorder_node.py."""
import json
import random
import shutil

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from _bags_kit import T0, TS_NS, TRAINED, imu, joint_state, meta_for, serialize, twin_record, write_recorder_bag
from flexjoint_ilc.bagio import TYPESTORE, BagError, read_iteration, validate_meta
from flexjoint_ilc.bagwrite import IterationRecorder
from flexjoint_ilc.mcapbag import has_footer, recover_bag
from flexjoint_ilc.trainer import train_from_bag
from flexjoint_sim import interfaces as ifc

JS = "sensor_msgs/msg/JointState"
T = TYPESTORE.types


def small_meta(path, N_s=500, **kw):
    m = {"schema_version": 1, "iteration_k": 0, "t0_ns": T0, "Ts": 1e-3, "N_s": N_s, "joint_names": ["joint1"],
         "bag_path": str(path)}
    m.update(kw)
    return m


def js_raw(j, value=0.0, t0=T0):
    return serialize(joint_state(j, ["joint1"], [value], t0=t0), JS)


def rosbags_messages(bag, topics=None):
    out = {}
    with AnyReader([bag], default_typestore=TYPESTORE) as r:
        conns = [c for c in r.connections if topics is None or c.topic in topics]
        for c, t, raw in r.messages(connections=conns):
            out.setdefault(c.topic, []).append((t, r.deserialize(raw, c.msgtype)))
    return out


def mcap_messages(bag, topics=None):
    out = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, ch, msg, ros in reader.iter_decoded_messages(topics=topics):
            out.setdefault(ch.topic, []).append((msg.log_time, ros))
    return out


# --- row: one sample stamped ahead inside the bag window -> 300 of 500 dropped ---------------------
def test_one_sample_stamped_ahead_does_not_shadow_the_window(tmp_path):
    """A single message stamped 300 samples ahead (at sample 100) used to make every later sample a
    'duplicate' (300 of 500 dropped). Duplicates are now judged per stream against the exact
    grid: all 500 real samples are kept, the stray one loses to the in-order sample of its slot."""
    bag = tmp_path / "iter_000"
    rec = IterationRecorder(small_meta(bag, sample_topics=[ifc.JOINT_STATES]))
    for j in range(500):
        rec.offer(ifc.JOINT_STATES, js_raw(j, value=j))
        if j == 100:
            rec.offer(ifc.JOINT_STATES, js_raw(400, value=-1.0))      # stamped ahead, wrong content
    s = rec.close()
    assert s["counts"][ifc.JOINT_STATES] == 500 and s["complete"]
    assert s["conflicts"] == {ifc.JOINT_STATES: [400]}              # the stray one, counted and named
    got = rosbags_messages(bag)["/" + ifc.JOINT_STATES]
    assert [m.position[0] for _, m in got] == list(range(500))      # every slot holds its own sample


def test_duplicates_and_gaps_are_judged_per_stream(tmp_path):
    """A repeated command (safe-torque repeat) is a duplicate of its own stream only; lost cycles
    (a gap of 30 samples) do not hold the stream back; an off-grid stamp is dropped and counted."""
    bag = tmp_path / "iter_000"
    rec = IterationRecorder(small_meta(bag, N_s=200, sample_topics=[ifc.JOINT_STATES, ifc.COMMAND]))
    for j in range(200):
        rec.offer(ifc.JOINT_STATES, js_raw(j))
        if not 50 <= j < 80:                                         # 30 lost cycles on the command
            rec.offer(ifc.COMMAND, js_raw(j, 1.0))
        if j == 20:
            rec.offer(ifc.COMMAND, js_raw(j, 9.0))                   # second answer to the same state
            rec.offer(ifc.JOINT_STATES, serialize(joint_state(0, ["joint1"], [0.0], t0=T0 + 500_000), JS))
    s = rec.close()
    assert s["counts"] == {ifc.JOINT_STATES: 200, ifc.COMMAND: 170}
    assert s["duplicates_dropped"] == {ifc.COMMAND: 1} and s["dropped"]["off_grid"] == {ifc.JOINT_STATES: 1}
    cmd = rosbags_messages(bag)["/" + ifc.COMMAND]
    assert len(cmd) == 170 and all(m.position[0] == 1.0 for _, m in cmd)   # the first answer is what counts


# --- row: a negative stamp on bias or diagnostics -> OverflowError, close fails, bag lost -----------
def test_negative_stamps_never_overflow_and_close_succeeds(tmp_path):
    bag = tmp_path / "iter_000"
    rec = IterationRecorder(small_meta(bag, N_s=50, sample_topics=[ifc.LOAD_ESTIMATE]))
    bad_t0 = -5 * 10**9                                              # sec = -5
    diag = T["diagnostic_msgs/msg/DiagnosticArray"](header=T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=-3, nanosec=0), frame_id=""), status=[])
    assert rec.offer(ifc.DIAGNOSTICS, serialize(diag, "diagnostic_msgs/msg/DiagnosticArray"))   # kept, re-logged
    assert not rec.offer(ifc.ESTIMATOR_BIAS, serialize(imu(0, 0.0, 0.0, t0=bad_t0), "sensor_msgs/msg/Imu"))
    assert not rec.offer(ifc.LOAD_ESTIMATE, b"\x00\x01\x00")                 # truncated bytes: no stamp
    for j in range(50):
        rec.offer(ifc.LOAD_ESTIMATE, js_raw(j))
        rec.offer(ifc.ESTIMATOR_BIAS, serialize(imu(j, 0.0, 0.0), "sensor_msgs/msg/Imu"))
    s = rec.close()
    assert s["complete"] and s["followers"] == {ifc.ESTIMATOR_BIAS: 50}
    assert s["dropped"]["bad_stamp"] == {ifc.ESTIMATOR_BIAS: 1, ifc.LOAD_ESTIMATE: 1}
    assert s["dropped"]["bad_stamp_relogged"] == {ifc.DIAGNOSTICS: 1}
    for read in (rosbags_messages, mcap_messages):                   # the bag is whole for both readers
        got = read(bag)
        assert len(got["/" + ifc.ESTIMATOR_BIAS]) == 50 and len(got[ifc.DIAGNOSTICS]) == 1
        assert min(t for t, _ in got[ifc.DIAGNOSTICS]) >= T0



# --- row: recorder closes one load_estimate/bias message short in 3 of 4 bags (issue 12) -----------
def test_bias_that_follows_the_last_estimate_is_waited_for(tmp_path):
    """The estimator publishes the bias right after each estimate; the bag was closed as soon as
    the last estimate arrived, one bias short. Now it is complete only when the bias caught up."""
    rec = IterationRecorder(small_meta(tmp_path / "b", N_s=30, sample_topics=[ifc.LOAD_ESTIMATE]))
    for j in range(30):
        rec.offer(ifc.LOAD_ESTIMATE, js_raw(j))
        if j < 29:
            rec.offer(ifc.ESTIMATOR_BIAS, serialize(imu(j, 0.0, 0.0), "sensor_msgs/msg/Imu"))
    assert rec.complete and not rec.caught_up(0)                     # the node keeps the bag open
    rec.offer(ifc.ESTIMATOR_BIAS, serialize(imu(29, 0.0, 0.0), "sensor_msgs/msg/Imu"))
    assert rec.caught_up(0)
    assert rec.close()["followers"] == {ifc.ESTIMATOR_BIAS: 30}


# --- row: 11 malformed ilc/iteration_meta messages: 6 crash the recorder, 3 nonsense accepted -----
GOOD = {"schema_version": 1, "iteration_k": 0, "t0_ns": T0, "Ts": 1e-3, "N_s": 500, "joint_names": ["joint1"],
        "bag_path": "/tmp/x"}
MALFORMED = {
    "a JSON list": [1, 2],
    "a JSON string": "hello",
    "null": None,
    "no t0_ns": {k: v for k, v in GOOD.items() if k != "t0_ns"},
    "t0_ns a string": dict(GOOD, t0_ns="abc"),
    "negative N_s": dict(GOOD, N_s=-5),
    "N_s zero": dict(GOOD, N_s=0),
    "fractional N_s": dict(GOOD, N_s=12.5),
    "Ts zero": dict(GOOD, Ts=0),
    "Ts NaN": dict(GOOD, Ts=float("nan")),
    "Ts negative": dict(GOOD, Ts=-1e-3),
    "Ts below a nanosecond grid": dict(GOOD, Ts=1.5e-10),
    "bag_path a number": dict(GOOD, bag_path=5),
    "bag_path empty": dict(GOOD, bag_path=""),
    "iteration_k a bool": dict(GOOD, iteration_k=True),
    "negative t0": dict(GOOD, t0_ns=-1),
    "t_end overflows": dict(GOOD, t0_ns=2**63 - 10, N_s=100),
    "sample_topics a string": dict(GOOD, sample_topics="joint_states"),
    "unknown sample topic": dict(GOOD, sample_topics=["no/such/topic"]),
    "extra_topics a list": dict(GOOD, extra_topics=["vision/tcp"]),
    "extra topic of unknown type": dict(GOOD, extra_topics={"vision/tcp": "not/a/type"}),
    "joint_names with a duplicate": dict(GOOD, joint_names=["joint1", "joint1"]),
    "schema_version 99": dict(GOOD, schema_version=99),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_iteration_meta_refused_with_its_reason(case, tmp_path):
    meta = MALFORMED[case]
    if isinstance(meta, dict) and isinstance(meta.get("bag_path"), str) and meta["bag_path"]:
        meta = dict(meta, bag_path=str(tmp_path / "bag"))
    with pytest.raises(BagError, match="iteration metadata"):
        validate_meta(json.loads(json.dumps(meta)))
    with pytest.raises(BagError):
        IterationRecorder(meta)
    assert not (tmp_path / "bag").exists()                           # nothing half-opened
    assert validate_meta(dict(GOOD)) == GOOD


# --- row: recorder SIGKILL mid-iteration -> no metadata.yaml, no footer, the iteration lost -------
def test_cut_bag_recovered_for_rosbags_and_mcap_and_refused_by_the_trainer(tmp_path):
    """What a kill leaves, simulated at 5 random byte offsets of a recording in progress (the
    file as the OS holds it when the process dies): metadata.yaml exists from the start; after
    `recover` rosbags and mcap's default reader open the bag and hold every sample of every
    chunk written before the cut; the trainer refuses the recovered, incomplete bag with its reason."""
    rec = twin_record(600)
    live = write_recorder_bag(tmp_path / "live", rec, close=False)  # recording, not closed
    live.flush()
    f = live.writer.file
    data = f.read_bytes()
    assert (tmp_path / "live" / "metadata.yaml").is_file() and not has_footer(f)
    rng = random.Random(11)
    for i in range(5):
        cut = rng.randrange(len(data) // 5, len(data))
        bag = tmp_path / f"killed_{i}"
        shutil.copytree(tmp_path / "live", bag)
        (bag / f.name).write_bytes(data[:cut])
        with pytest.raises(BagError, match="no MCAP footer.*recover"):
            read_iteration(bag, streams=TRAINED)
        report = recover_bag(bag, TYPESTORE)
        assert report["recovered"] and report["files"][0]["dropped_tail_bytes"] < 70 * 1024   # one chunk at most
        with AnyReader([bag], default_typestore=TYPESTORE) as r:            # rosbags: counts + stamps
            n_rosbags = {c.topic: c.msgcount for c in r.connections}
            enc = [c for c in r.connections if c.topic == "/" + ifc.LOAD_ENCODER]
            stamps = [r.deserialize(raw, c.msgtype).header.stamp for c, _, raw in r.messages(connections=enc)]
        with open(next(bag.glob("*.mcap")), "rb") as fh:                      # mcap's default reader
            n_mcap = {}
            for _s, ch, _m in make_reader(fh).iter_messages():
                n_mcap[ch.topic] = n_mcap.get(ch.topic, 0) + 1
        for topic in TRAINED:
            assert n_rosbags["/" + topic] == n_mcap["/" + topic] > 0, (topic, n_rosbags, n_mcap)
        ns = [s.sec * 10**9 + s.nanosec for s in stamps]
        assert ns == [T0 + j * TS_NS for j in range(len(ns))]            # a gap-free prefix of the window
        with pytest.raises(BagError, match=r"recovered bag .*incomplete: .*no iteration summary"):
            train_from_bag(bag)
    live.close()


def test_recover_leaves_a_finished_bag_alone(tmp_path):
    bag = tmp_path / "iter_000"
    write_recorder_bag(bag, twin_record(600))
    before = next(bag.glob("*.mcap")).read_bytes()
    rep = recover_bag(bag, TYPESTORE)
    assert not rep["recovered"] and rep["files"][0]["status"] == "intact"
    assert next(bag.glob("*.mcap")).read_bytes() == before
    assert read_iteration(bag, streams=TRAINED).N_s == 600


def test_meta_validation_passes_the_campaigns_own_metadata(tmp_path):
    """The campaign's real metadata (learner state, settings, ...) is valid as it is."""
    rec = twin_record(600)
    meta = meta_for(tmp_path / "b", rec)
    assert validate_meta(json.loads(json.dumps(meta)))["N_s"] == rec.N_s
    assert np.isfinite(rec.desired).all()
