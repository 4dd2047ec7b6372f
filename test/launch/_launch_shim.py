"""Stand-ins for the parts of ROS 2's `launch` / `launch_ros` API our launch files use.

launch and launch_ros have no wheels on the package index this project installs from (neither
`ros-jazzy-launch` nor `ros-jazzy-launch-ros` exists there), so the tests run each launch file's
`generate_launch_description()` against these classes instead. Each takes the same arguments as
the Jazzy class (keyword-only where Jazzy's is, unknown keywords refused), records them, and
resolves LaunchConfiguration the way a launch service would: the command-line value, else the
DeclareLaunchArgument default; a configuration nobody declared is an error, as in `ros2 launch`.
What this cannot check is launch's own run-time behaviour (events, process handling).
"""
from __future__ import annotations

import contextlib
import importlib.util
import sys
import types
from dataclasses import dataclass, field
from pathlib import Path

# ExecuteProcess keywords a Node passes through (launch 3.4, Jazzy) that our files may use
_EXECUTE_PROCESS_KW = {"output", "emulate_tty", "respawn", "respawn_delay", "sigterm_timeout",
                       "sigkill_timeout", "additional_env", "cwd", "prefix", "condition", "log_cmd"}


class LaunchConfiguration:
    def __init__(self, variable_name, *, default=None):
        self.variable_name, self.default = variable_name, default


class DeclareLaunchArgument:
    def __init__(self, name, *, default_value=None, description=None, choices=None, **kwargs):
        if kwargs.keys() - {"condition"}:
            raise TypeError(f"DeclareLaunchArgument: unexpected keywords {sorted(kwargs)}")
        if choices is not None and default_value is not None and default_value not in choices:
            raise ValueError(f"launch argument {name}: default {default_value!r} not in {choices}")
        self.name, self.default_value, self.description, self.choices = name, default_value, description, choices


class Node:
    def __init__(self, *, executable, package=None, name=None, namespace=None, exec_name=None,
                 parameters=None, remappings=None, ros_arguments=None, arguments=None, **kwargs):
        bad = kwargs.keys() - _EXECUTE_PROCESS_KW
        if bad:
            raise TypeError(f"Node: unexpected keywords {sorted(bad)}")
        self.executable, self.package, self.name, self.namespace = executable, package, name, namespace
        self.parameters = list(parameters or [])
        self.remappings = list(remappings or [])
        self.ros_arguments, self.arguments, self.kwargs = ros_arguments, arguments, kwargs


class LaunchDescription:
    def __init__(self, initial_entities=None, *, deprecated_reason=None):
        self.entities = list(initial_entities or [])


def _modules() -> dict:
    launch = types.ModuleType("launch")
    launch.LaunchDescription = LaunchDescription
    actions = types.ModuleType("launch.actions")
    actions.DeclareLaunchArgument = DeclareLaunchArgument
    subs = types.ModuleType("launch.substitutions")
    subs.LaunchConfiguration = LaunchConfiguration
    launch.actions, launch.substitutions = actions, subs
    launch_ros = types.ModuleType("launch_ros")
    ros_actions = types.ModuleType("launch_ros.actions")
    ros_actions.Node = Node
    launch_ros.actions = ros_actions
    return {"launch": launch, "launch.actions": actions, "launch.substitutions": subs,
            "launch_ros": launch_ros, "launch_ros.actions": ros_actions}


@contextlib.contextmanager
def _installed():
    mods = _modules()
    saved = {k: sys.modules.get(k) for k in mods}
    sys.modules.update(mods)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v


@dataclass
class LaunchedNode:
    package: str
    executable: str
    name: str
    namespace: str
    parameters: list            # file paths (str) and dicts of resolved values
    remappings: list = field(default_factory=list)


def _resolve(value, conf: dict):
    if isinstance(value, LaunchConfiguration):
        if value.variable_name in conf:
            return conf[value.variable_name]
        if value.default is not None:
            return value.default
        raise KeyError(f"launch configuration {value.variable_name!r} is used but never declared")
    if isinstance(value, (list, tuple)):
        return "".join(str(_resolve(v, conf)) for v in value)      # a list of substitutions: concatenated
    return value


def load(path: Path, launch_arguments: dict | None = None) -> tuple[list[LaunchedNode], dict]:
    """Run ``generate_launch_description()`` of the launch file at ``path``; return its nodes with
    every substitution resolved, and the declared arguments."""
    with _installed():
        spec = importlib.util.spec_from_file_location(f"launchfile_{Path(path).stem.replace('.', '_')}", path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        ld = mod.generate_launch_description()
    if not isinstance(ld, LaunchDescription):
        raise TypeError(f"{path}: generate_launch_description() returned {type(ld).__name__}")
    declared = {e.name: e for e in ld.entities if isinstance(e, DeclareLaunchArgument)}
    given = dict(launch_arguments or {})
    unknown = given.keys() - declared.keys()
    if unknown:
        raise KeyError(f"{path}: launch arguments {sorted(unknown)} are not declared")
    conf = {n: d.default_value for n, d in declared.items() if d.default_value is not None}
    conf.update(given)
    for n, d in declared.items():
        if n not in conf:
            raise KeyError(f"{path}: launch argument {n!r} has no default and was not given")
        if d.choices is not None and conf[n] not in d.choices:
            raise ValueError(f"{path}: {n}:={conf[n]!r} not in {d.choices}")
    nodes = []
    for e in ld.entities:
        if isinstance(e, Node):
            params = []
            for p in e.parameters:
                if isinstance(p, dict):
                    params.append({_resolve(k, conf): _resolve(v, conf) for k, v in p.items()})
                else:
                    params.append(str(_resolve(p, conf)))
            nodes.append(LaunchedNode(_resolve(e.package, conf), _resolve(e.executable, conf),
                                      _resolve(e.name, conf), _resolve(e.namespace, conf) or "", params,
                                      [(_resolve(a, conf), _resolve(b, conf)) for a, b in e.remappings]))
        elif not isinstance(e, DeclareLaunchArgument):
            raise TypeError(f"{path}: entity {type(e).__name__} is not understood by the test shim")
    return nodes, declared
