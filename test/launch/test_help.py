"""`--help` of the ROS executables prints their usage and exits 0 without starting a node (issue 19:
a user's first look at an executable must not start a plant or wait 60 s for a graph)."""
from __future__ import annotations

import importlib
import subprocess

import pytest

from _graphs import NODE_CLASSES, install_space
from flexjoint_ilc.launch import sourced_env
from flexjoint_sim.rosutil import help_requested

EXECUTABLES = {**{k: v.split(":")[0] for k, v in NODE_CLASSES.items()},
               "arm_trajectory": "flexjoint_sim.arm_trajectory_node"}


@pytest.mark.parametrize("exe", sorted(EXECUTABLES))
def test_help_prints_the_usage_and_starts_no_node(exe):
    mod = EXECUTABLES[exe]
    pkg = mod.split(".")[0]
    install = install_space()
    env = {**sourced_env(install), "ROS_DOMAIN_ID": "0", "ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF"}
    r = subprocess.run([str(install / pkg / "lib" / pkg / exe), "--help"], env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    first = importlib.import_module(mod).__doc__.strip().splitlines()[0]
    assert first in r.stdout
    assert "--ros-args" in r.stdout
    assert "[INFO]" not in r.stdout + r.stderr and "configuration error" not in r.stderr   # no node started


def test_only_our_own_arguments_ask_for_help(capsys):
    assert help_requested("usage", ["exe", "-h"])
    assert "usage" in capsys.readouterr().out
    assert not help_requested("usage", ["exe"])
    assert not help_requested("usage", ["exe", "--ros-args", "-p", "note:=--help"])     # a ROS argument's value
    assert not help_requested("usage", ["exe", "--ros-args", "-r", "-h:=x"])


def test_ee_estimator_main_reads_args_as_rclpy_does(capsys):
    """ee_estimator_node.main(args) takes args as rclpy.init / help_requested do (args[0] is the
    program): help from its own arguments only, its parameter list printed."""
    from flexjoint_estimation import ee_estimator_node
    ee_estimator_node.main(["ee_estimator_node", "--help", "--ros-args", "-p", "x:=1"])
    assert "offline_lag_ms" in capsys.readouterr().out
