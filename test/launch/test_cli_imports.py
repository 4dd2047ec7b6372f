"""Every console_script answers `--help` (and, with its own parser, a bad argument) before any heavy
import (issue 19: `--help` <= 0.6 s, timed by bench/bench_speed.py, not here). In a fresh
interpreter per executable: import the entry point's module, run it as the executable would, then
look at sys.modules. Nodes answer from the node module's docstring without importing the node."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from _graphs import ROOT, SRC, console_scripts

PACKAGES = ("flexjoint_sim", "flexjoint_estimation", "flexjoint_control", "flexjoint_ilc")
SCRIPTS = {name: (pkg, target) for pkg in PACKAGES for name, target in console_scripts(pkg).items()}
# what --help must not cost: compiled kernels, linear algebra, rigid-body dynamics, ROS, bag readers, plots
HEAVY = ("numba", "llvmlite", "scipy", "pinocchio", "rclpy", "rosbags", "mcap", "mcap_ros2", "matplotlib",
         "control", "ray", "filterpy", "pykalman")

# argv = [exe, *args]; run the entry point as a console_script does; report exit code, output, heavy imports
PROBE = r"""
import contextlib, importlib, io, json, sys
name, target, heavy = sys.argv[1], sys.argv[2], set(sys.argv[3].split(","))
module, fn = target.split(":")
res = []
for args in json.loads(sys.argv[4]):
    sys.argv = [name, *args]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = getattr(importlib.import_module(module), fn)()
            code = 0 if rc is None else rc
        except SystemExit as e:
            code = e.code
    res.append({"args": args, "code": code, "out": out.getvalue(), "err": err.getvalue(),
                "heavy": sorted({m.split(".")[0] for m in sys.modules} & heavy)})
print(json.dumps(res))
"""


def _is_node(pkg: str, name: str, target: str) -> bool:
    """A node executable (its entry point is <pkg>.cli:<name> with the node in cli.NODES)."""
    import importlib
    module = target.split(":")[0]
    return module == f"{pkg}.cli" and name in getattr(importlib.import_module(module), "NODES", {})


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_help_and_argument_errors_import_nothing_heavy(name):
    pkg, target = SCRIPTS[name]
    node = _is_node(pkg, name, target)
    # a node's unknown arguments go to rclpy (and start the node): only --help is the node's own
    cases = [["--help"]] if node else [["--help"], ["--no-such-option"]]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(str(SRC / p) for p in PACKAGES)}
    r = subprocess.run([sys.executable, "-c", PROBE, name, target, ",".join(HEAVY), json.dumps(cases)],
                       capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    help_, *bad = json.loads(r.stdout)
    assert help_["code"] == 0, help_["err"][-2000:]
    assert "usage:" in help_["out"] or "ROS arguments:" in help_["out"], help_["out"][:500]
    assert help_["heavy"] == [], f"{name} --help imported {help_['heavy']}"
    for b in bad:
        assert b["code"] == 2 and f"{name}: error:" in b["err"], b        # argparse's exit for a bad argument
        assert b["heavy"] == [], f"{name} {b['args']} imported {b['heavy']}"
