"""The arm's learning campaign on the ROS graph equals its twin, iteration by iteration (issue 17).

`campaign --robot fanuc_m16ib` without --twin: plant_node (robot:=fanuc_m16ib, lockstep, noise seed
base + k), controller_node (robot:=fanuc_m16ib) and recorder_node as processes on the session's
private domain; each iteration's recorder bag is read back (arm.bagio.read_arm_iteration) and plan
k+1 trained from it alone. The twin runs the same iterations in one process and trains from its
own bags (write_arm_bag). Per iteration the plan that ran (digest), the record the trainer learned
from (content hash of plan, command, motor encoders, torques, IMU), the evaluation (TCP / IMU RMS
from the bag's truth) and the trainer's gains must be equal to the bit. The path is the 2 s
compressed ch. 5 square (ch5_square_2s) to keep the test short.
"""
import json

import numpy as np
import pytest

from flexjoint_ilc.arm.campaign import ArmCampaignConfig, run_arm_campaign, task
from flexjoint_ilc.arm.trainer import ArmTrainerConfig
from flexjoint_ilc.armrun import read_bag
from flexjoint_sim import interfaces as ifc

pytestmark = pytest.mark.graph

ITERATIONS = 3
SEED = 5
SETTING = "RefILC(L)+TrqILC(L)"
EXACT = ("plan_digest", "record_hash", "tcp_rms", "tcp_rms_window", "tcp_max", "imu_rms", "imu_rms_window",
         "q_l_rms", "gamma_r", "gamma_u", "e_rms", "e_rms_joint", "ep2", "ep_settled", "clipped_samples")


def _cfg(folder, **kw):
    return ArmCampaignConfig("arm", "ch5_square_2s", ITERATIONS, SEED, "", ArmTrainerConfig(setting=SETTING),
                             bags_dir=str(folder), write_bags=True, **kw)


@pytest.fixture(scope="module")
def campaigns(tmp_path_factory, ros_isolation):
    graph = run_arm_campaign(_cfg(tmp_path_factory.mktemp("graph"), domain_id=ros_isolation), runner="graph")
    twin = run_arm_campaign(_cfg(tmp_path_factory.mktemp("twin")), runner="twin")
    return graph, twin


def test_graph_campaign_equals_twin_per_iteration(campaigns):
    graph, twin = campaigns
    g, t = graph["iterations"], twin["iterations"]
    assert len(g) == len(t) == ITERATIONS and not graph["stopped"] and not twin["stopped"]
    assert graph["refused_iterations"] == []
    for a, b in zip(g, t):
        print(f"\nk={a['k']}: plan {a['plan_digest']} / {b['plan_digest']}, record {a['record_hash']} / "
              f"{b['record_hash']}, TCP RMS {a['tcp_rms'] * 1e3:.4f} / {b['tcp_rms'] * 1e3:.4f} mm, graph "
              f"{a['wall_s']:.1f} s, twin {b['wall_s']:.1f} s")
        for key in EXACT:
            assert key in a and a[key] == b[key], (a["k"], key, a.get(key), b.get(key))      # to the bit
    assert graph["best_plan_digest"] == twin["best_plan_digest"]
    # it learned: every iteration ran another plan, plan 0 is the (9.4)-(9.5) initialisation
    assert len({m["plan_digest"] for m in g}) == ITERATIONS
    assert g[0]["plan_digest"] == task("ch5_square_2s")[1].digest()
    assert g[-1]["tcp_rms"] < g[0]["tcp_rms"]


def test_each_plan_came_from_the_recorders_bag(campaigns):
    """The graph's bags are the recorder's (the run's metadata, the plant's seed per iteration, ground
    truth beside the robot's streams), read back by rosbags' AnyReader; the plan each bag holds is
    the one trained from the bag before."""
    graph, _ = campaigns
    prev = None
    for m in graph["iterations"]:
        msgs, types = read_bag(m["bag"])
        meta = json.loads(msgs[ifc.ITERATION_META][0].data)
        assert meta["source"] == "graph" and meta["iteration_k"] == m["k"] and meta["plant_seed"] == SEED + m["k"]
        assert meta["plan_digest"] == m["plan_digest"]
        for topic in (ifc.JOINT_STATES, ifc.EE_IMU, ifc.COMMAND, ifc.GROUND_TRUTH, ifc.GROUND_TRUTH_TCP):
            assert types[topic] == ifc.TYPES[topic] and len(msgs[topic]) == meta["N_s"], topic
        plan = np.array([p.positions for p in msgs[ifc.PLAN][0].points])
        if prev is not None:
            saved = np.load(prev)
            assert np.array_equal(plan, saved["positions"])
        prev = m["bag"].replace(f"iter_{m['k']:03d}", f"plan_{m['k'] + 1:03d}.npz")


def test_graph_refuses_the_truth_signal(tmp_path):
    """RB-B (learning from the true load states) needs ddq_l, which the graph's bags do not carry."""
    cfg = _cfg(tmp_path)
    cfg.trainer = ArmTrainerConfig(setting=SETTING, learning_signal="truth")
    with pytest.raises(ValueError, match="twin only"):
        run_arm_campaign(cfg, runner="graph")
