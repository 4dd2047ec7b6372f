"""Issue 18 item 3: ROS 2 launch files and params files a ROS user runs without our Graph launcher.

Each launch file's generate_launch_description() runs against launch/launch_ros stand-ins
(_launch_shim: launch_ros has no wheel on our index). Checked: every node's package and
executable is installed and is a console script of that package; every params file exists and
each of its names is declared by the node it reaches, through rcl's own --params-file parsing
(a misspelt name fails, test_misspelt_parameter_name_fails); the graphs' QoS overrides are
flexjoint_ilc.launch.lockstep_qos; no params file carries model numbers (the model YAML is the
one source).
"""
from pathlib import Path

import pytest
import yaml

from _graphs import LAUNCH_FILES, NODE_CLASSES, SRC, console_scripts, install_space, launched, node_module, problems

NAMES = [p.name for p in LAUNCH_FILES]
GRAPHS = {"demo.launch.py", "fanuc.launch.py"}      # our lockstep graphs (the estimator launch is for drivers)


def test_the_launch_files_exist_and_are_installed():
    assert set(NAMES) == {"demo.launch.py", "fanuc.launch.py", "estimator_on_robot.launch.py",
                          "ee_estimator_on_robot.launch.py", "arm_estimator_on_robot.launch.py"}
    install = install_space()
    for p in LAUNCH_FILES:
        pkg = p.parents[1].name
        inst = install / pkg / "share" / pkg / "launch" / p.name
        assert inst.is_file() and inst.read_text() == p.read_text(), f"{inst}: run `make build`"


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=NAMES)
def test_nodes_executables_and_params_files_exist(path):
    nodes, _ = launched(path)
    assert nodes
    install = install_space()
    for n in nodes:
        scripts = console_scripts(n.package)
        assert n.executable in scripts, f"{n.package} has no console script {n.executable}"
        assert (install / n.package / "lib" / n.package / n.executable).is_file()
        assert node_module(n.package, n.executable) == NODE_CLASSES[n.executable].split(":")[0], n.executable
        assert n.name, f"{n.executable}: every node is named (params file sections match by name)"
        for f in n.parameters:
            if isinstance(f, str):
                assert Path(f).is_file(), f
                assert str(install) in str(Path(f).resolve()) or Path(f).resolve().is_relative_to(SRC), f


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=NAMES)
def test_every_parameter_is_declared_by_its_node(path):
    nodes, _ = launched(path)
    assert problems(nodes, lockstep=path.name in GRAPHS) == []


def test_misspelt_parameter_name_fails(tmp_path):
    """The check above must catch a typo (ROS itself ignores an undeclared name silently)."""
    path = SRC / "flexjoint_ilc" / "launch" / "demo.launch.py"
    good = SRC / "flexjoint_ilc" / "flexjoint_ilc" / "config" / "demo.yaml"
    bad = tmp_path / "demo_typo.yaml"
    text = good.read_text()
    assert "lockstep_timeout_s: 2.0" in text and "feedforward: exact" in text
    bad.write_text(text.replace("lockstep_timeout_s: 2.0", "lockstep_timout_s: 2.0")
                   .replace("feedforward: exact", "feed_forward: exact"))
    nodes, _ = launched(path, params_file=str(bad))
    found = problems(nodes)
    print("\n".join(found))
    assert any("'lockstep_timout_s' is not declared" in p and "plant_node" in p for p in found), found
    assert any("'feed_forward' is not declared" in p and "controller_node" in p for p in found), found
    assert len(found) == 2, found


def test_bad_value_and_wrong_qos_fail(tmp_path):
    path = SRC / "flexjoint_ilc" / "launch" / "fanuc.launch.py"
    good = SRC / "flexjoint_ilc" / "flexjoint_ilc" / "config" / "fanuc.yaml"
    doc = yaml.safe_load(good.read_text())
    doc["plant"]["ros__parameters"]["lockstep_timeout_s"] = -1.0
    doc["controller"]["ros__parameters"]["qos_overrides"]["/joint_states"]["subscription"]["reliability"] = \
        "best_effort"
    bad = tmp_path / "fanuc_bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    found = problems(launched(path, params_file=str(bad))[0])
    assert any("plant_node" in p and "refused" in p and "lockstep_timeout_s" in p for p in found), found
    assert any("controller_node" in p and "reliability='best_effort'" in p for p in found), found


def test_estimator_launch_remaps_and_refuses_unknown_arguments():
    path = SRC / "flexjoint_estimation" / "launch" / "estimator_on_robot.launch.py"
    nodes, declared = launched(path, joint_states="/robot/joint_states", use_sim_time="true")
    (n,) = nodes
    assert ("joint_states", "/robot/joint_states") in n.remappings
    assert ("load/imu_1", "load/imu_1") in n.remappings
    assert {"use_sim_time": "true"} in n.parameters
    with pytest.raises(KeyError, match="not declared"):
        launched(path, joint_state="/robot/joint_states")
    with pytest.raises(ValueError, match="not in"):
        launched(path, use_sim_time="yes")


def test_arm_estimator_launch_remaps_and_its_params_file_refuses_bad_values(tmp_path):
    """The arm estimator (estimator_node robot:=fanuc_m16ib) on a driver's topics: remapped inputs,
    its own params file (every name declared by the arm shell), bad values and typos refused."""
    path = SRC / "flexjoint_estimation" / "launch" / "arm_estimator_on_robot.launch.py"
    nodes, _ = launched(path, joint_states="/arm/joint_states", imu="/arm/tool_imu")
    (n,) = nodes
    assert ("joint_states", "/arm/joint_states") in n.remappings and ("ee/imu", "/arm/tool_imu") in n.remappings
    assert any(str(f).endswith("arm_estimator.yaml") for f in n.parameters)
    good = SRC / "flexjoint_estimation" / "flexjoint_estimation" / "config" / "arm_estimator.yaml"
    doc = yaml.safe_load(good.read_text())
    assert doc["estimator"]["ros__parameters"]["robot"] == "fanuc_m16ib"
    for key, value, want in (("mode", "offline", "mode"), ("max_coast_sampels", 5, "'max_coast_sampels' is not "
                                                                                     "declared")):
        bad_doc = yaml.safe_load(good.read_text())
        bad_doc["estimator"]["ros__parameters"][key] = value
        bad = tmp_path / "arm_bad.yaml"
        bad.write_text(yaml.safe_dump(bad_doc))
        found = problems(launched(path, params_file=str(bad))[0], lockstep=False)
        assert len(found) == 1 and want in found[0], found


def test_ee_estimator_launch_remaps_and_its_params_file_refuses_bad_values(tmp_path):
    path = SRC / "flexjoint_estimation" / "launch" / "ee_estimator_on_robot.launch.py"
    nodes, _ = launched(path, imu="/robot/tool_imu", vision="/tracker/tcp", use_sim_time="true")
    (n,) = nodes
    assert ("ee/imu", "/robot/tool_imu") in n.remappings and ("vision/tcp", "/tracker/tcp") in n.remappings
    assert ("joint_states", "joint_states") in n.remappings
    good = SRC / "flexjoint_estimation" / "flexjoint_estimation" / "config" / "ee_estimator.yaml"
    doc = yaml.safe_load(good.read_text())
    doc["ee_estimator"]["ros__parameters"]["horizon_ms"] = -5.0
    doc["ee_estimator"]["ros__parameters"]["vision_timout_ms"] = 100.0
    bad = tmp_path / "ee_bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    found = problems(launched(path, params_file=str(bad))[0], lockstep=False)
    print("\n".join(found))
    assert len(found) == 1 and "refused" in found[0] and "horizon_ms" in found[0], found
    doc["ee_estimator"]["ros__parameters"]["horizon_ms"] = 200.0
    bad.write_text(yaml.safe_dump(doc))
    found = problems(launched(path, params_file=str(bad))[0], lockstep=False)
    assert len(found) == 1 and "'vision_timout_ms' is not declared" in found[0], found


def test_ee_estimator_help_lists_every_parameter():
    """`ee_estimator_node --help` (the installed script): usage and every declared parameter, exit 0,
    no node started."""
    import subprocess

    from flexjoint_estimation.ee_estimator_node import SPECS
    from flexjoint_ilc.launch import sourced_env
    install = install_space()
    exe = install / "flexjoint_estimation" / "lib" / "flexjoint_estimation" / "ee_estimator_node"
    r = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=120, env=sourced_env(install))
    assert r.returncode == 0, r.stderr[-2000:]
    assert "usage: ros2 run flexjoint_estimation ee_estimator_node" in r.stdout
    missing = [n for n in SPECS if f"  {n} (default" not in r.stdout]
    assert not missing, missing


def test_params_files_carry_no_model_numbers():
    """The model YAML is the one source of model parameters: params files choose a robot / model
    file but neither override nor copy it."""
    model_keys = set()
    for y in (SRC / "flexjoint_sim" / "flexjoint_sim" / "config").glob("*.yaml"):
        def walk(d):
            for k, v in d.items():
                if isinstance(v, dict):
                    walk(v)
                else:
                    model_keys.add(k)
        walk(yaml.safe_load(y.read_text()))
    for f in (SRC / "flexjoint_ilc" / "flexjoint_ilc" / "config").glob("*.yaml"):
        for node, sec in yaml.safe_load(f.read_text()).items():
            p = sec["ros__parameters"]
            assert "config_overrides" not in p, (f.name, node)
            copied = {k for k in p if k in model_keys} - {"joint_names", "robot"}    # selectors, not numbers
            assert not copied, f"{f.name} /{node}: {sorted(copied)} are model-YAML keys"


def test_node_classes_cover_every_node_executable():
    for pkg in ("flexjoint_sim", "flexjoint_control", "flexjoint_estimation", "flexjoint_ilc"):
        for name in console_scripts(pkg):
            if name.endswith("_node"):
                assert NODE_CLASSES.get(name, "").split(":")[0] == node_module(pkg, name), name
