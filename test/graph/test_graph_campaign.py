"""The learning loop on the real ROS graph (plant, controller, estimator, recorder as processes)."""
import dataclasses
import json
import os
import signal
import threading

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader

from flexjoint_ilc.bagio import TYPESTORE
from flexjoint_ilc.campaign import CampaignConfig, Orchestrator, run_graph_campaign, run_twin_campaign
from flexjoint_ilc.trainer import HYBRID, TrainerConfig
from flexjoint_sim import interfaces as ifc

pytestmark = pytest.mark.graph


def test_two_second_lockstep_run_records_a_complete_bag(tmp_path):
    cfg = CampaignConfig(name="short", iterations=1, bags_dir=str(tmp_path), samples=2000, timeout_s=300,
                         trainer=TrainerConfig(setting="RefILC(L)"))
    run_graph_campaign(cfg, verbose=False)
    bag = tmp_path / "short" / "iter_000"
    with Reader(bag) as rb:
        assert rb.ros_distro == "jazzy"
    with AnyReader([bag], default_typestore=TYPESTORE) as r:
        # rosbag2 conventions (issue 12 item 5): absolute names, offered QoS, /clock, ros_distro
        conns = {c.topic.lstrip("/"): c for c in r.connections}
        assert all(c.topic.startswith("/") for c in r.connections)
        assert conns[ifc.JOINT_STATES].ext.offered_qos_profiles, "offered QoS of the plant's publisher"
        # /clock is recorded as it comes (its publisher keeps only 10 samples for a slow reader)
        assert 0 < conns[ifc.CLOCK.lstrip("/")].msgcount <= 2000
        for topic in ifc.SAMPLE_TOPICS:
            assert conns[topic].msgtype == ifc.TYPES[topic]
            assert abs(conns[topic].msgcount - 2000) <= 1, (topic, conns[topic].msgcount)
        for topic in (ifc.PLAN, ifc.DESIRED, ifc.ITERATION_META):
            assert conns[topic].msgcount == 1
        # stamps are the sample grid of sim time, not receive times
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                  for c, _, raw in r.messages(connections=[conns[ifc.LOAD_ENCODER]])
                  for m in [r.deserialize(raw, c.msgtype)]]
    assert np.all(np.diff(stamps) == 1_000_000)
    # every message, diagnostics included, is stamped with sim time: the bag spans the run, not
    # the 57 years between sim time 0 and the wall clock
    with AnyReader([bag], default_typestore=TYPESTORE) as r:
        assert r.duration < 10 * 10**9 and r.end_time < 3600 * 10**9, (r.start_time, r.end_time)
        assert any(c.topic == ifc.DIAGNOSTICS and c.msgcount > 0 for c in r.connections)
    assert (tmp_path / "short" / "report.md").is_file() and (tmp_path / "short" / "rms.png").is_file()


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    cfg = CampaignConfig(name="learn", iterations=6, bags_dir=str(tmp_path_factory.mktemp("bags")), timeout_s=300,
                         trainer=TrainerConfig(setting="RefILC(L)"))
    return cfg, run_graph_campaign(cfg, verbose=False)


def test_reference_ilc_learns_on_the_graph(campaign):
    """Accurate nominal model, no disturbances: RMS load error (truth) after 5 iterations. Measured
    2.19e-4 -> 1.20e-5 rad (x0.055, docs/results/ch8_ilc.json); bound x0.1, a 1.8x margin for the
    loop's rounding sensitivity below the encoder resolution."""
    _, s = campaign
    rms = [m["rms_truth"] for m in s["iterations"]]
    assert rms[5] <= 0.1 * rms[0], rms
    assert all("trainer_refused" not in m for m in s["iterations"])


def test_graph_and_twin_agree(campaign):
    """Lockstep is deterministic: the graph gives the twin's numbers to the bit, at any load."""
    cfg, s = campaign
    twin = run_twin_campaign(dataclasses.replace(cfg, name="learn_twin"), verbose=False, write=False)
    g = [m["rms_truth"] for m in s["iterations"]]
    t = [m["rms_truth"] for m in twin["iterations"]]
    assert g == t, (g, t, s["refused_iterations"])


def test_late_command_refuses_the_iteration(tmp_path, monkeypatch):
    """A command that comes after the plant's lockstep timeout (the plant stepped on with the safe
    torque) makes the record differ from what the plant did: the iteration is refused, not learned
    from, and run again with the same plan; the campaign then still equals the twin to the bit."""
    from rosgraph_msgs.msg import Clock

    from flexjoint_sim.rosutil import ns_from_stamp
    cfg = CampaignConfig(name="late", iterations=2, bags_dir=str(tmp_path), samples=1000, timeout_s=300,
                         lockstep_timeout_s=1.0, refused_retries=5, trainer=TrainerConfig(setting="RefILC(L)"))
    orig, frozen, t0 = Orchestrator.call, [], []

    def freeze_in_motion(graph, msg):
        # 0.4 s into the first run (the trajectory moves from 0.15 s on): stop the controller
        # process for 3 s, three lockstep timeouts of the plant
        if not frozen and t0 and ns_from_stamp(msg.clock) >= t0[0] + 400_000_000:
            pid = next(p.pid for spec, p, _ in graph.procs if spec.executable == "controller_node")
            os.kill(pid, signal.SIGSTOP)
            frozen.append(pid)
            threading.Timer(3.0, os.kill, (pid, signal.SIGCONT)).start()

    def call(self, client, req, what, graph=None):
        resp = orig(self, client, req, what, graph)
        if what == "plant/reset" and not t0:
            t0.append(json.loads(resp.message)["t_ns"])
            self.node.create_subscription(Clock, ifc.CLOCK, lambda m: freeze_in_motion(graph, m), 10)
        return resp
    monkeypatch.setattr(Orchestrator, "call", call)
    s = run_graph_campaign(cfg, verbose=False)
    ref = s["refused_iterations"]
    assert frozen and ref and ref[0]["k"] == 0 and ref[0]["attempt"] == 1 and "lockstep timeout" in ref[0]["reason"], ref
    # (a loaded machine may stall past the 1 s timeout on its own: such iterations are refused too)
    assert all("lockstep timeout" in r["reason"] or "samples" in r["reason"] for r in ref), ref
    assert (tmp_path / "late" / "iter_000.refused1").is_dir() and (tmp_path / "late" / "iter_000").is_dir()
    twin = run_twin_campaign(dataclasses.replace(cfg, name="late_twin"), verbose=False, write=False)
    assert [m["rms_truth"] for m in s["iterations"]] == [m["rms_truth"] for m in twin["iterations"]]


def test_hybrid_two_stage_on_the_graph(tmp_path):
    """Seed ch. 8 hybrid (the demo), accurate model, all disturbances, 10 iterations on the graph.
    Measured final RMS 3.70e-5 rad, 3.70e-5..3.77e-5 over five rounding probes
    (docs/results/ch8_ilc.json); bound 4.5e-5 = 1.2x the probes' maximum (just above the
    load-encoder resolution 4.36e-5). Graph and twin equal to the bit, every iteration."""
    cfg = CampaignConfig(name="hybrid", iterations=10, bags_dir=str(tmp_path), disturbances=True, timeout_s=300,
                         trainer=TrainerConfig(setting=HYBRID))
    s = run_graph_campaign(cfg, verbose=False)
    rms = [m["rms_truth"] for m in s["iterations"]]
    assert rms[-1] <= 4.5e-5, rms
    assert s["beta_peaks"] and max(s["beta_peaks"].values()) < 1.0
    twin = run_twin_campaign(dataclasses.replace(cfg, name="hybrid_twin"), verbose=False, write=False)
    t = [m["rms_truth"] for m in twin["iterations"]]
    assert rms == t, (rms, t, s["refused_iterations"])
