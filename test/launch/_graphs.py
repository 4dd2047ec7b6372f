"""What the launch tests share: the launch files, their nodes resolved, the node classes."""
from __future__ import annotations

import ast
import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import yaml

from _launch_shim import load

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "src"
LAUNCH_FILES = sorted(SRC.glob("*/launch/*.launch.py"))

# executable -> the rclpy Node class its main() builds (test_node_classes holds this to setup.py)
NODE_CLASSES = {
    "plant_node": "flexjoint_sim.plant_node:PlantNode",
    "controller_node": "flexjoint_control.controller_node:ControllerNode",
    "estimator_node": "flexjoint_estimation.estimator_node:EstimatorNode",
    "ee_estimator_node": "flexjoint_estimation.ee_estimator_node:EEEstimatorNode",
    "recorder_node": "flexjoint_ilc.recorder_node:RecorderNode",
}


def install_space() -> Path:
    from flexjoint_ilc.launch import find_install
    return find_install()


def share_dirs_env(install: Path) -> dict:
    """AMENT_PREFIX_PATH with our packages, so get_package_share_directory finds the install."""
    from flexjoint_ilc.launch import PACKAGES
    prefixes = [str(install / p) for p in PACKAGES]
    return {"AMENT_PREFIX_PATH": os.pathsep.join(prefixes + [os.environ.get("AMENT_PREFIX_PATH", "")])}


def launched(path: Path, **launch_arguments):
    """The launch file's nodes (resolved against the install space's share directories)."""
    env = share_dirs_env(install_space())
    old = os.environ.get("AMENT_PREFIX_PATH")
    os.environ["AMENT_PREFIX_PATH"] = env["AMENT_PREFIX_PATH"]
    try:
        return load(path, launch_arguments)
    finally:
        if old is None:
            os.environ.pop("AMENT_PREFIX_PATH", None)
        else:
            os.environ["AMENT_PREFIX_PATH"] = old


def console_scripts(package: str) -> dict:
    """name -> 'module:function' of the package's setup.py entry points (read, not run)."""
    tree = ast.parse((SRC / package / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values):
                if isinstance(k, ast.Constant) and k.value == "console_scripts":
                    return dict(tuple(x.strip() for x in e.value.split("=", 1)) for e in v.elts)
    return {}


def node_module(package: str, executable: str) -> str:
    """The module whose main() the node executable runs: its entry point names `<pkg>.cli:<executable>`,
    which answers --help without importing the node and then runs the module cli.NODES names."""
    module, fn = console_scripts(package)[executable].split(":")
    assert (module, fn) == (f"{package}.cli", executable), f"{executable}: entry point {module}:{fn}"
    return importlib.import_module(module).NODES[executable]


def _yaml_value(v):
    # launch_ros evaluates a substituted parameter value as YAML ('false' -> False)
    return yaml.safe_load(v) if isinstance(v, str) else v


def declared_report(nodes) -> dict:
    """Build every node in a separate process with its launch command line's parameter sources;
    per node name: undeclared names given, QoS overrides given, constructor error."""
    items = []
    for n in nodes:
        files = [p for p in n.parameters if isinstance(p, str)]
        params = {}
        for p in n.parameters:
            if isinstance(p, dict):
                params.update({k: _yaml_value(v) for k, v in p.items()})
        items.append({"factory": NODE_CLASSES[n.executable], "name": n.name, "namespace": n.namespace,
                      "files": files, "params": params})
    r = subprocess.run([sys.executable, str(Path(__file__).with_name("_declared.py")), json.dumps(items)],
                       capture_output=True, text=True, timeout=600,
                       env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert r.returncode == 0, r.stderr[-3000:]
    return {d["name"]: d for d in json.loads(r.stdout.strip().splitlines()[-1])}


def problems(nodes, lockstep: bool = True) -> list[str]:
    """Everything wrong with the parameters a launch file gives its nodes (empty: none).
    ``lockstep``: a graph of ours, whose QoS overrides must be flexjoint_ilc.launch.lockstep_qos."""
    from flexjoint_ilc.launch import lockstep_qos
    out = []
    report = declared_report(nodes)
    for n in nodes:
        d = report[n.name]
        where = f"{n.package}/{n.executable} as '{n.name}' ({', '.join(map(str, n.parameters))})"
        if d["error"]:
            out.append(f"{where}: refused its parameters: {d['error']}")
        for name in d["undeclared"]:
            out.append(f"{where}: parameter '{name}' is not declared by the node (misspelt?)")
        if not lockstep:
            continue
        want = lockstep_qos(n.executable)
        for name, value in d["qos"].items():
            if want.get(name) != value:
                out.append(f"{where}: {name}={value!r}, lockstep_qos has {want.get(name)!r}")
        missing = sorted(set(want) & set(d.get("declared_qos", [])) - set(d["qos"]))
        if missing:
            out.append(f"{where}: lockstep QoS overrides missing: {missing}")
    return out
