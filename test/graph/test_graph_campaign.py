"""The learning loop on the real ROS graph (plant, controller, estimator, recorder as processes)."""
import dataclasses

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader

from flexjoint_ilc.bagio import TYPESTORE
from flexjoint_ilc.campaign import CampaignConfig, run_graph_campaign, run_twin_campaign
from flexjoint_ilc.trainer import HYBRID, TrainerConfig
from flexjoint_sim import interfaces as ifc

pytestmark = pytest.mark.graph


def test_two_second_lockstep_run_records_a_complete_bag(tmp_path):
    cfg = CampaignConfig(name="short", iterations=1, bags_dir=str(tmp_path), samples=2000, timeout_s=90,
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
    assert (tmp_path / "short" / "report.md").is_file() and (tmp_path / "short" / "rms.png").is_file()


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    cfg = CampaignConfig(name="learn", iterations=6, bags_dir=str(tmp_path_factory.mktemp("bags")), timeout_s=120,
                         trainer=TrainerConfig(setting="RefILC(L)"))
    return cfg, run_graph_campaign(cfg, verbose=False)


def test_reference_ilc_learns_on_the_graph(campaign):
    """Accurate nominal model: RMS load error (truth) after 5 iterations <= 1/3 of iteration 0."""
    _, s = campaign
    rms = [m["rms_truth"] for m in s["iterations"]]
    assert rms[5] <= rms[0] / 3, rms
    assert all("trainer_refused" not in m for m in s["iterations"])


def test_graph_and_twin_agree(campaign):
    cfg, s = campaign
    twin = run_twin_campaign(dataclasses.replace(cfg, name="learn_twin"), verbose=False, write=False)
    g = np.array([m["rms_truth"] for m in s["iterations"]])
    t = np.array([m["rms_truth"] for m in twin["iterations"]])
    assert np.all(np.abs(g - t) <= 0.01 * t), (g, t)


def test_hybrid_two_stage_on_the_graph(tmp_path):
    """Seed ch. 8 hybrid, accurate model, all disturbances, 10 iterations on the graph: RMS load
    error within 3x the load-encoder resolution (issue 6); the twin reproduces every iteration."""
    cfg = CampaignConfig(name="hybrid", iterations=10, bags_dir=str(tmp_path), disturbances=True, timeout_s=120,
                         trainer=TrainerConfig(setting=HYBRID))
    s = run_graph_campaign(cfg, verbose=False)
    rms = np.array([m["rms_truth"] for m in s["iterations"]])
    assert rms[-1] <= 3 * 2 * np.pi / 144000, rms
    assert s["beta_peaks"] and max(s["beta_peaks"].values()) < 1.0
    twin = run_twin_campaign(dataclasses.replace(cfg, name="hybrid_twin"), verbose=False, write=False)
    t = np.array([m["rms_truth"] for m in twin["iterations"]])
    assert np.all(np.abs(rms - t) <= 0.01 * t), (rms, t)
