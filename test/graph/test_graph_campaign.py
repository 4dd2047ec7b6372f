"""The learning loop on the real ROS graph (plant, controller, estimator, recorder as processes)."""
import dataclasses

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from flexjoint_ilc.bagio import TYPESTORE
from flexjoint_ilc.campaign import CampaignConfig, run_graph_campaign, run_twin_campaign
from flexjoint_sim import interfaces as ifc

pytestmark = pytest.mark.graph


def test_two_second_lockstep_run_records_a_complete_bag(tmp_path):
    cfg = CampaignConfig(name="short", iterations=1, bags_dir=str(tmp_path), samples=2000, timeout_s=90)
    run_graph_campaign(cfg, verbose=False)
    bag = tmp_path / "short" / "iter_000"
    with AnyReader([bag], default_typestore=TYPESTORE) as r:
        conns = {c.topic: c for c in r.connections}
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
    cfg = CampaignConfig(name="learn", iterations=6, bags_dir=str(tmp_path_factory.mktemp("bags")), timeout_s=120)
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
