"""Issue 11 §5 / issue 12 §6, honest parameters on the controller and the plant: declared with
ranges and read_only, validated at start-up (one line, exit code 2) and on change (a failed
SetParametersResult with a reason); an accepted change takes effect.
Rows: "controller nominal_scale N=0 / Jl=nan / kj=inf, kp=-30, safe_torque=1e9", "config_overrides
with malformed or tagged YAML", "set kp=50 at run time ... successful=True and changes nothing;
kp:=-5 accepted", "-p config_overrides:='{...}' as docs/fanuc.md shows it".
"""
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from flexjoint_control.controller_node import ControllerNode
from flexjoint_ilc.launch import find_install, sourced_env
from flexjoint_sim.paramspec import ConfigError
from flexjoint_sim.plant_node import PlantNode
from flexjoint_sim.rosutil import stamp_from_ns

from _nodes import in_process

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("params, match", [
    ({"nominal_scale": "N=0"}, "N=0"), ({"nominal_scale": "Jl=nan"}, "Jl=nan"),
    ({"nominal_scale": "kj=inf"}, "kj=inf"), ({"nominal_scale": "Jl"}, "key=value"),
    ({"kp": -30.0}, "kp = -30"), ({"gains.joint1.kv": -1.0}, "kv = -1"),
    ({"safe_torque": 1e9}, "exceeds the torque limit"), ({"torque_limit": 50.0}, "exceeds the model's limit"),
    ({"state_timeout_s": 0.0}, "state_timeout_s"), ({"feedforward": "magic"}, "feedforward must be one of"),
    ({"joint_names": ["a", "a"]}, "repeat"),
])
def test_controller_refuses_bad_startup_parameters(params, match):
    with pytest.raises(ConfigError, match=re.escape(match)):
        with in_process(ControllerNode, **params):
            pass


@pytest.mark.parametrize("params, match", [
    ({"config_overrides": "{plant: ["}, "not a plain YAML mapping"),
    ({"config_overrides": "!!python/object/apply:os.system ['true']"}, "not a plain YAML mapping"),
    ({"config_overrides": "[1, 2]"}, "must be a mapping"),
    ({"config_overrides": "{plant: {Jl: abc}}"}, "plant.Jl"),
    ({"mode": "fast"}, "mode must be one of"), ({"run_steps": -1}, "run_steps"),
    ({"lockstep_timeout_s": float("nan")}, "finite"),
])
def test_plant_refuses_bad_startup_parameters(params, match):
    with pytest.raises(ValueError, match=re.escape(match)):
        with in_process(PlantNode, **params):
            pass


def _run(executable, *ros_args):
    install = find_install()
    pkg = {"controller_node": "flexjoint_control", "plant_node": "flexjoint_sim",
           "estimator_node": "flexjoint_estimation"}[executable]
    exe = install / pkg / "lib" / pkg / executable
    return subprocess.run([str(exe), "--ros-args", *ros_args], capture_output=True, text=True, timeout=120,
                          env=sourced_env(install))


def test_startup_rejection_is_one_line_and_exit_code_2():
    for exe, args in (("controller_node", ["-p", "nominal_scale:=N=0"]),
                      ("plant_node", ["-p", "config_overrides:='!!python/object/apply:os.system [true]'"])):
        r = _run(exe, *args)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2, (exe, r.returncode, r.stderr[-2000:])
        assert len(lines) == 1 and "configuration error" in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_arm_estimator_refuses_bad_configuration(tmp_path):
    """estimator_node robot:=fanuc_m16ib (issue 15 item 6): OnlineFix without pre-tuned covariances,
    an unreadable or wrong-sized covariances file, an unknown robot, a wrong joint count: one
    line naming the problem, exit code 2, no traceback."""
    bad = tmp_path / "cov.json"
    bad.write_text('{"covariances": [{"Q": [[1e-9, 0], [0, 1e-6]], "R": 1e-8}]}')
    cases = ((["-p", "robot:=fanuc_m16ib", "-p", "mode:=online_fix"], "give covariances_file"),
             (["-p", "robot:=fanuc_m16ib", "-p", f"covariances_file:={tmp_path / 'missing.json'}"], "No such file"),
             (["-p", "robot:=fanuc_m16ib", "-p", f"covariances_file:={bad}"], "needs 6 joints"),
             (["-p", "robot:=ur5"], "robot 'ur5'"),
             (["-p", "robot:=fanuc_m16ib", "-p", "joint_names:=[a, b]"], "the model has 6 joints"))
    for args, want in cases:
        r = _run("estimator_node", *args)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2, (args, r.returncode, r.stderr[-2000:])
        assert len(lines) == 1 and "configuration error" in lines[0] and want in lines[0], (args, r.stderr)
        assert "Traceback" not in r.stderr


def test_controller_runtime_changes_applied_or_refused():
    with in_process(ControllerNode) as n:
        sent = []
        n._publish_cmd = lambda stamp, u: sent.append(float(u[0]))

        def answer(j, pos):
            m = JointState(name=["joint1"], position=[pos], velocity=[0.0])
            m.header.stamp = stamp_from_ns(j * 1_000_000)
            n.on_state(m)
            return sent[-1]

        answer(1, 0.0)                                  # hold position 0
        u30 = answer(2, 1e-4)
        n.ctrl.x_I[:] = 0.0
        r = n.set_parameters([Parameter("kp", value=50)])[0]       # an integer for a double: taken
        assert r.successful, r.reason
        assert n.get_parameter("gains.joint1.kp").value == 50.0 and n.ctrl.gains.kp[0] == 50.0
        u50 = answer(3, 1e-4)
        # u = -(kv s + x_I + Ts ki s), s = de + kp e: with e fixed, +20 on kp adds -(kv + Ts ki) 20 e
        e = 1e-4 * 80.0
        assert u50 - u30 == pytest.approx(-(0.3 + 1e-3 * 1.0) * 20.0 * e, rel=1e-9)
        for name, value, why in (("kp", -5.0, "out of range"), ("safe_torque", 1e9, "exceeds the torque limit"),
                                 ("robot", "fanuc_m16ib", "read-only"), ("feedforward", "ch6", "read-only"),
                                 ("plan_end", "stop", "must be one of")):
            r = n.set_parameters([Parameter(name, value=value)])[0]
            assert not r.successful and why in r.reason, (name, r.reason)
        assert n.ctrl.gains.kp[0] == 50.0 and n.safe_value == 0.0
        assert n.set_parameters([Parameter("state_timeout_s", value=0.04)])[0].successful
        assert n._watchdog.timer_period_ns == 10_000_000                # watchdog follows the timeout
        assert n.set_parameters([Parameter("torque_limit", value=2.0)])[0].successful
        assert np.all(n.ctrl.torque_limit == 2.0)
        assert not n.set_parameters([Parameter("safe_torque", value=3.0)])[0].successful   # > the new limit


def test_parameters_declare_ranges_and_read_only():
    with in_process(ControllerNode) as c, in_process(PlantNode) as p:
        for node, ranged, fixed in ((c, ("kp", "gains.joint1.kp", "state_timeout_s", "integrator_limit"),
                                     ("robot", "feedforward", "nominal_scale", "joint_names")),
                                    (p, ("lockstep_timeout_s", "command_timeout_s", "noise_seed", "run_steps",
                                         "fault_after_periods"), ("robot", "mode", "config_overrides"))):
            for name in ranged:
                d = node.describe_parameter(name)
                assert d.floating_point_range or d.integer_range, name
            for name in fixed:
                assert node.describe_parameter(name).read_only, name
        assert p.set_parameters([Parameter("lockstep_timeout_s", value=0.5)])[0].successful
        assert p.lockstep_timeout == 0.5
        assert not p.set_parameters([Parameter("run_steps", value=-3)])[0].successful


DOC_LINE = re.compile(r"-p (\"config_overrides:=[^\"]*\"|config_overrides:=\S+)")


def test_documented_config_overrides_quoting_parses():
    """docs/fanuc.md and README show `-p config_overrides:=...` as a shell word; rcl must read it
    as a string (the old `-p config_overrides:='{...}'` form crashed rcl init)."""
    found = []
    for doc in (REPO / "README.md", REPO / "docs" / "fanuc.md"):
        for m in DOC_LINE.finditer(doc.read_text()):
            found.append(shlex.split(m.group(1))[0])
    assert found, "no documented config_overrides example"
    # In a child process that exits without tearing its node down: what is checked is rcl's parse;
    # a DDS participant's teardown (destroy_node) once spun forever in CI here, and must not hang
    # the suite over a parse check.
    code = ("import os, sys, rclpy\n"
            "ctx = rclpy.context.Context()\n"
            "rclpy.init(context=ctx, args=['x', '--ros-args', '-p', sys.argv[1]])\n"
            "node = rclpy.create_node('doc_check', context=ctx, automatically_declare_parameters_from_overrides=True)\n"
            "v = node.get_parameter('config_overrides').value\n"
            "print(type(v).__name__, repr(v)[:40], flush=True)\n"
            "os._exit(0)\n")
    for word in found:
        r = subprocess.run([sys.executable, "-c", code, word], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, (word, r.stderr[-2000:])
        kind, _, value = r.stdout.strip().partition(" ")
        assert kind == "str" and value.startswith("'{"), (word, r.stdout)
