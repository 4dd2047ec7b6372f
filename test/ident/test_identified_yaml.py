"""excite -> bags -> identify -> YAML, end to end on short runs; the YAML loads where a model is read.

The bags are real rosbag2/MCAP folders (recorder core), read back for the check by rosbags (an
independent reader). The identified YAML is loaded by the single-joint plant, the controller's
nominal-model loader, and the controller and plant nodes (config_file parameter), and the campaign
form of it (nominal_scale factors) reproduces it exactly.
"""
import json

import numpy as np
import pytest
import yaml

from flexjoint_ilc.ident_runs import build_plans, run_plan, write_bag
from flexjoint_ilc.identify import identify, main
from flexjoint_sim.ident import procedure as P

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def bags(tmp_path_factory, rs):
    """Short chirp, five speeds, then sigma_0 with the identified F_s, as a user runs them."""
    out = tmp_path_factory.mktemp("ident_bags")
    plans = [P.frf_plan(rs, "joint1", duration=12.0),
             P.sweep_plan(rs, "joint1", speeds=[4.0, 6.0, 10.0, 18.0, 30.0], margin_s=0.2, accel_s=0.3, dwell_s=0.1)]
    records, paths = [], []
    for plan in plans:
        records.append(run_plan(plan, "single_joint", seed=7))
        paths.append(write_bag(records[-1], out / f"{plan.kind}_{plan.joint}"))
    # first pass in memory (test_bags_and_memory_give_the_same_model: the same numbers as from the bags)
    fs = identify([], records=records, verbose=False)["yaml_values"]["joint1"]["friction"]["Fs"]
    plan = build_plans("single_joint", kinds=("sigma0",), Fs={"joint1": fs})[0]
    records.append(run_plan(plan, "single_joint", seed=7))
    paths.append(write_bag(records[-1], out / f"{plan.kind}_{plan.joint}"))
    return out, paths, records


@pytest.fixture(scope="module")
def identified(bags):
    out, paths, _ = bags
    y, rep = out / "identified.yaml", out / "report"
    assert main([str(p) for p in paths] + ["--out", str(y), "--report", str(rep)]) == 0
    return y, rep, json.loads((rep / "identification.json").read_text())["yaml_values"]


def test_bags_readable_by_an_independent_reader(bags):
    from rosbags.highlevel import AnyReader
    _, paths, records = bags
    with AnyReader([paths[0]]) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        js = next(c for c in r.connections if c.topic.endswith("joint_states"))
        first = next(r.messages(connections=[js]))
        msg = r.deserialize(first[2], js.msgtype)
    assert counts[[t for t in counts if t.endswith("joint_states")][0]] == records[0].N_s
    assert list(msg.name) == ["joint1"]
    assert float(msg.position[0]) == records[0].streams["joint_states"]["position"][0, 0]


def test_bags_and_memory_give_the_same_model(bags, identified):
    _, _, records = bags
    from_bags = identified[2]
    in_memory = identify([], records=records, verbose=False)["yaml_values"]
    assert from_bags == json.loads(json.dumps(in_memory))


def test_yaml_has_identified_values_and_loads_in_the_plant(identified):
    from flexjoint_sim.params import load_single_joint_config
    from flexjoint_sim.single_joint import SingleJointPlant
    y, rep, values = identified
    vals = values["joint1"]
    cfg = load_single_joint_config(str(y))
    for k in ("Jm", "Jl", "kj", "dj", "dm"):
        assert getattr(cfg.plant, k) == vals["two_mass"][k]
    for k in ("Fc", "Fs", "vs", "sigma0", "sigma2"):
        assert getattr(cfg.plant.friction, k) == vals["friction"][k]
    base = load_single_joint_config()
    assert cfg.plant.N == base.plant.N and cfg.Ts == base.Ts           # not identified: kept from the base
    assert cfg.plant.Jl != base.plant.Jl                               # identified: a measured value
    plant = SingleJointPlant(cfg, seed=0)
    for _ in range(100):
        plant.step(0.05)
    assert np.isfinite(plant.sense().th_m_enc)
    # the report a person reads: FRF and friction plots, the data behind them
    text = (rep / "report.md").read_text()
    assert "joint1" in text and text.count("![") >= 2
    assert all((rep / p.split("(")[1].rstrip(")")).exists() for p in text.split() if p.startswith("]("))
    assert yaml.safe_load(y.read_text())["plant"]["friction"]["sigma0"] == vals["friction"]["sigma0"]


def test_yaml_is_the_controllers_nominal_model(identified):
    from flexjoint_control.nominal import nominal_for_robot
    from flexjoint_sim.model.nominal import parse_scale
    from flexjoint_ilc.reproduce_ident import nominal_scale_for
    from flexjoint_sim.params import load_single_joint_config
    y = identified[0]
    nom = nominal_for_robot("single_joint", str(y)).nominal
    p = load_single_joint_config(str(y)).plant
    assert float(nom.Jl[0]) == p.Jl and float(nom.kj[0]) == p.kj and float(nom.Jm[0]) == p.Jm
    scale = nominal_scale_for(y)
    assert "Jl=" in scale and "kj=" in scale
    back = nominal_for_robot("single_joint", None, parse_scale(scale)).nominal
    assert np.allclose(back.Jl, nom.Jl, rtol=1e-12) and np.allclose(back.kj, nom.kj, rtol=1e-12)


def test_controller_and_plant_nodes_load_the_yaml(identified):
    from flexjoint_control.controller_node import ControllerNode
    from flexjoint_sim.params import load_single_joint_config
    from flexjoint_sim.plant_node import PlantNode

    from faults._nodes import in_process
    y = identified[0]
    p = load_single_joint_config(str(y)).plant
    with in_process(ControllerNode, config_file=str(y)) as c:
        assert float(c.ctrl.nominal.Jl[0]) == p.Jl and float(c.ctrl.nominal.kj[0]) == p.kj
    with in_process(PlantNode, config_file=str(y)) as n:
        assert n.sim.cfg.plant.Jl == p.Jl


def test_identify_refuses_a_bag_without_the_command_topic(bags, tmp_path, capsys):
    """A bag recorded without effort_command (a topic left out of the recorder): refused, named."""
    from flexjoint_sim import interfaces as ifc
    _, _, records = bags
    write_bag(records[0], tmp_path / "partial", topics=(ifc.JOINT_STATES,))
    assert main([str(tmp_path / "partial")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("identify refused: ") and "effort_command" in err
