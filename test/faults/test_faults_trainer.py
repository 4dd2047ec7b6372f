"""Fault catalogue, trainer (issue 11 item 3, issue 12 items 1 and 5, issue 10 item 6): the trainer
refuses data it cannot learn from correctly, loudly (exit 2, one line, no traceback); it reads bags
that `ros2 bag record` wrote; it cannot learn from ground truth; a divergent update is not retried."""
import dataclasses
import math

import numpy as np
import pytest

from _bags_kit import TRAINED, twin_record, write_recorder_bag, write_ros2_record_bag
from flexjoint_ilc import trainer as trainer_mod
from flexjoint_ilc.bagio import BagError, read_iteration
from flexjoint_ilc.campaign import main as campaign_main
from flexjoint_ilc.learning_data import TrainingRecord
from flexjoint_ilc.trainer import Plan, TrainerConfig, main as trainer_main, train, train_from_bag
from flexjoint_sim import interfaces as ifc

N = 600


@pytest.fixture(scope="module")
def rec():
    return twin_record(N)


def run_trainer(capsys, bag, out, *extra):
    rc = trainer_main([str(bag), "--out", str(out), *extra])
    err = capsys.readouterr().err
    return rc, err


def set_field(topic, field, j, value):
    def tweak(t, jj, msg):
        if t == topic and jj == j:
            getattr(msg, field)[0] = value
    return tweak


# --- row: NaN/Inf sample in a bag -> uncaught ValueError traceback (first iteration never checked)
@pytest.mark.parametrize("topic, field, value", [
    (ifc.LOAD_ENCODER, "position", math.nan), (ifc.LOAD_ENCODER, "position", math.inf),
    (ifc.COMMAND, "effort", -math.inf), (ifc.COMMAND, "effort", math.nan)])
def test_non_finite_sample_refused_loudly(rec, tmp_path, capsys, topic, field, value):
    bag = tmp_path / "iter_000"
    write_recorder_bag(bag, rec, tweak=set_field(topic, field, 300, value))
    rc, err = run_trainer(capsys, bag, tmp_path / "plan.npz")
    assert rc == 2 and "Traceback" not in err and not (tmp_path / "plan.npz").exists()
    assert f"{topic}.{field} is not finite at sample 300" in err


# --- row: +0.5 rad spike or a 1e300 command in a bag -> exit 0, the plan moves 2.2 N·m -------------
@pytest.mark.parametrize("topic, field, delta, expect", [
    (ifc.LOAD_ENCODER, "position", 0.5, "off the desired trajectory"),
    (ifc.LOAD_ENCODER, "position", 0.02, "jumps"),                        # a small spike: the rate check
    (ifc.COMMAND, "effort", 1e300, "beyond the actuator's limit")])
def test_spike_or_absurd_command_refused(rec, tmp_path, capsys, topic, field, delta, expect):
    bag = tmp_path / "iter_000"
    base = float(rec.streams[topic][field][400, 0])
    write_recorder_bag(bag, rec, tweak=set_field(topic, field, 400, base + delta))
    rc, err = run_trainer(capsys, bag, tmp_path / "plan.npz")
    assert rc == 2 and expect in err and "400" in err and "Traceback" not in err


def test_clean_first_iteration_trains(rec, tmp_path, capsys):
    """The checks do not refuse real data: the same bag untouched gives a plan, exit 0."""
    bag = tmp_path / "iter_000"
    write_recorder_bag(bag, rec)
    rc, err = run_trainer(capsys, bag, tmp_path / "plan.npz")
    assert rc == 0, err
    p = Plan.load(tmp_path / "plan.npz")
    assert p.positions.tobytes() == train(rec, TrainerConfig()).positions.tobytes()   # the bag == the record


# --- row: the trainer refuses a recovered, incomplete bag with its reason ---------------------------
def test_recovered_incomplete_bag_refused_with_reason(rec, tmp_path, capsys):
    from flexjoint_ilc.mcapbag import recover_bag
    live = write_recorder_bag(tmp_path / "iter_000", rec, close=False)
    live.flush()
    f = live.writer.file
    data = f.read_bytes()
    f.write_bytes(data[: 2 * len(data) // 3])                       # what a SIGKILL leaves on disk
    rc, err = run_trainer(capsys, tmp_path / "iter_000", tmp_path / "plan.npz")
    assert rc == 2 and "no MCAP footer" in err and "recover" in err
    recover_bag(tmp_path / "iter_000")
    rc, err = run_trainer(capsys, tmp_path / "iter_000", tmp_path / "plan.npz")
    assert rc == 2 and "recovered bag" in err and "no iteration summary" in err and f"{ifc.COMMAND}: " in err
    live.writer._fh.close()


# --- row: ILC with beta = 1.84 and --force: rollback repeats the divergence every 5 iterations, exit 0
def test_divergent_update_is_not_retried(tmp_path, capsys):
    rc = campaign_main(["--twin", "--name", "diverge", "--bags-dir", str(tmp_path), "--setting", "RefILC(M)+TrqILC(M)",
                        "--nominal-scale", "Jl=1.15,kj=0.85", "--force", "--disturbances", "--iterations", "12",
                        "--gain-law", "fixed"])   # fixed gamma = 1: the (9.12) schedule's e_p latch
    # (issue 10) holds this setting back from diverging within 12 iterations
    out = capsys.readouterr()
    assert rc == 3, out.err
    assert "the update diverges" in out.err and "best_plan.npz" in out.err
    import json
    s = json.loads((tmp_path / "diverge" / "summary.json").read_text())
    ks = [m["k"] for m in s["iterations"]]
    assert len(ks) < 12 and "stopped" in s["iterations"][-1]       # stopped at the first rejection
    assert sum("trainer_refused" in m for m in s["iterations"]) == 1
    best = Plan.load(tmp_path / "diverge" / "best_plan.npz")
    assert best.digest() == s["best_plan"]["digest"]
    e = [m["rms_encoder"] for m in s["iterations"][:-1]]
    assert s["best_plan"]["e_rms"] == pytest.approx(min(e), rel=1e-12)


# --- issue 10 item 6: the trainer's input type cannot carry ground truth -----------------------------
def test_ground_truth_cannot_reach_the_trainer(rec, monkeypatch):
    with pytest.raises(TypeError, match="cannot carry"):
        TrainingRecord(rec.path, rec.meta, {}, rec.desired, rec.plan, rec.plan_effort,
                       {ifc.GROUND_TRUTH: rec.streams[ifc.GROUND_TRUTH]})
    # changing ground truth leaves the plan bit-identical
    other = dataclasses.replace(rec, streams={**rec.streams, ifc.GROUND_TRUTH: {
        "position": rec.streams[ifc.GROUND_TRUTH]["position"] + 0.3, "velocity": -rec.streams[ifc.GROUND_TRUTH]["velocity"]}})
    for cfg in (TrainerConfig(), TrainerConfig(setting="RefILC(L)+TrqILC(M)"), TrainerConfig(learning_signal="smoother")):
        a, b = train(rec, cfg), train(other, cfg)
        assert a.positions.tobytes() == b.positions.tobytes() and a.effort.tobytes() == b.effort.tobytes()
        assert a.info["bag_hash"] == b.info["bag_hash"]
    # and a trainer edited to learn from ground truth fails at once instead of passing quietly
    monkeypatch.setitem(trainer_mod.SIGNALS, "load_encoder", ifc.GROUND_TRUTH)
    with pytest.raises(BagError, match="not in the bag"):
        train(rec, TrainerConfig())


# --- issue 12 row: a bag from `ros2 bag record` (absolute names) -> the trainer fails ---------------
def test_bag_from_ros2_bag_record_trains_like_our_own(rec, tmp_path, capsys):
    """Written with rosbags alone: /my_robot/... names, /clock, /rosout and other extra topics,
    samples before and after the window, joints [shoulder, joint1, wrist] in every JointState.
    It gives the very plan our recorder's bag of the same iteration gives."""
    ours, theirs = tmp_path / "ours", tmp_path / "ros2"
    write_recorder_bag(ours, rec)
    write_ros2_record_bag(theirs, rec)
    a, b = train_from_bag(ours), train_from_bag(theirs)               # namespace detected
    assert a.positions.tobytes() == b.positions.tobytes() and a.effort.tobytes() == b.effort.tobytes()
    rc, err = run_trainer(capsys, theirs, tmp_path / "p.npz", "--namespace", "/my_robot")
    assert rc == 0, err
    rc, err = run_trainer(capsys, theirs, tmp_path / "q.npz", "--namespace", "/elsewhere")
    assert rc == 2 and "/elsewhere/" in err


def test_two_namespaces_need_a_choice(rec, tmp_path):
    import shutil
    from rosbags.rosbag2 import Reader, Writer
    a, b, both = tmp_path / "a", tmp_path / "b", tmp_path / "both"
    write_ros2_record_bag(a, rec, namespace="/left")
    write_ros2_record_bag(b, rec, namespace="/right")
    with Reader(a) as ra, Reader(b) as rb, Writer(both, version=9) as w:   # one bag, two robots
        from flexjoint_ilc.bagio import TYPESTORE
        for r in (ra, rb):
            conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=TYPESTORE) for c in r.connections
                     if not (r is rb and c.topic in ("/clock", "/rosout"))}
            for c, t, raw in r.messages():
                if c.id in conns:
                    w.write(conns[c.id], t, raw)
    with pytest.raises(BagError, match="several namespaces"):
        read_iteration(both, streams=TRAINED)
    assert read_iteration(both, streams=TRAINED, namespace="/right").N_s == N
    shutil.rmtree(both)


# --- issue 12 item 1: joints by name (any order, subset, extra joints) -------------------------------
def test_missing_joint_refused_by_name(rec, tmp_path):
    bag = tmp_path / "ros2"
    write_ros2_record_bag(bag, rec, pick=("shoulder", "wrist", "elbow"))     # joint1 is not there
    with pytest.raises(BagError, match="joint 'joint1' is not among its names"):
        train_from_bag(bag)


def test_data_limits_sit_far_above_clean_runs():
    """The outlier bounds keep a margin of at least 20x over real data, so a clean run is never
    refused and rounding cannot flip a decision (first iteration, 15 % model error, all
    disturbances: the larger errors of the seed's two cases)."""
    from flexjoint_control.baseline import PIDGains
    from flexjoint_ilc.campaign import desired_trajectory
    from flexjoint_ilc.learning_data import DataLimits
    from flexjoint_ilc.trainer import _torque_limit
    from flexjoint_ilc.twin import Twin, TwinSetup
    from flexjoint_sim.params import load_single_joint_config
    lim, worst = DataLimits(), {"e": 0.0, "rate": 0.0, "u": 0.0}
    for scale in ({"Jl": 1.15, "kj": 0.85},):
        sim = load_single_joint_config(None, {"disturbances": {"dfm_amplitude": 0.2, "spring_enabled": True}})
        d = desired_trajectory(sim.Ts)
        r = Twin(TwinSetup(sim, scale, PIDGains())).run_iteration(0, 0, d, d.copy(), None, 0, {})
        for t in (ifc.LOAD_ENCODER, ifc.LOAD_ESTIMATE, ifc.JOINT_STATES):
            e = r.streams[t]["position"] - d
            worst["e"] = max(worst["e"], float(np.abs(e).max()))
            worst["rate"] = max(worst["rate"], float(np.abs(np.diff(e, axis=0)).max()) / sim.Ts)
        worst["u"] = max(worst["u"], float(np.abs(r.streams[ifc.COMMAND]["effort"]).max()))
    print(worst)
    assert lim.max_error_rad >= 20 * worst["e"] and lim.max_error_rate >= 20 * worst["rate"]
    assert _torque_limit("single_joint")[0] >= 2 * worst["u"]          # commands far from saturation
