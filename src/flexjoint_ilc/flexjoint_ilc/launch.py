"""Start a graph of flexjoint nodes as separate processes (the project's stand-in for `ros2 launch`).

Each node is the installed executable `<install>/<pkg>/lib/<pkg>/<node>`, exactly what
`ros2 run <pkg> <node> --ros-args -p name:=value` starts on a ROS machine. Every process gets its
own log file and is killed (process group) when the graph stops, also on errors.

Sensor inputs of the nodes default to best-effort QoS, which matches real drivers but may drop a
sample under load. A graph started here (campaigns, tests, benches) must be reproducible and
lose nothing (DESIGN §3: the lockstep plant waits for the answer to every sample; the estimator
and recorder beside the loop must see every sample), so unless told otherwise it sets
`lockstep_qos()`: reliable delivery on every input, and for the recorder transient-local history
(a recorder matched late still gets a run's first samples). On a ROS machine the same overrides
go into a parameter file (README: "QoS").
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from flexjoint_sim import interfaces as ifc

PACKAGES = ("flexjoint_sim", "flexjoint_estimation", "flexjoint_control", "flexjoint_ilc")

# every stream a node of ours subscribes to (absolute names: the graph runs without a namespace)
_STREAMS = (*ifc.SAMPLE_TOPICS, ifc.ESTIMATOR_BIAS, *ifc.ARM_SAMPLE_TOPICS, *ifc.ARM_EXTRA_TOPICS, ifc.PSD_MARKERS)


# the lockstep path: the controller must get the sample in flight even when DDS matched it to the
# plant only after the sample was sent (discovery is per endpoint pair; seen under load as "no
# valid command for step 0"): transient-local readers of the plant's transient-local writers, the
# newest sample kept (depth 1). A volatile writer (e.g. a test's) does not match these readers.
_LOOP_INPUTS = {"controller_node": (ifc.JOINT_STATES, ifc.LOAD_IMU_1, ifc.LOAD_IMU_2),
                # the plant's bound on its lead over the recorder: the recorder's latest progress
                "plant_node": (ifc.RECORDER_PROGRESS,)}


def lockstep_qos(executable: str) -> dict:
    """rclpy QoSOverridingOptions parameters that make a node's inputs reliable, the recorder's
    stream inputs and the controller's loop inputs transient-local; overrides of topics a node does
    not use are unused."""
    topics = sorted(set(_STREAMS) | {ifc.DIAGNOSTICS, ifc.RECORDER_PROGRESS})
    out = {f"qos_overrides./{t.lstrip('/')}.subscription.reliability": "reliable" for t in topics}
    late = sorted(set(_STREAMS)) if executable == "recorder_node" else _LOOP_INPUTS.get(executable, ())
    out.update({f"qos_overrides./{t.lstrip('/')}.subscription.durability": "transient_local" for t in late})
    return out


def find_install() -> Path:
    """The colcon install space: $FLEXJOINT_INSTALL, a sourced prefix, or the repo's ros2_ws/install."""
    cands = []
    if os.environ.get("FLEXJOINT_INSTALL"):
        cands.append(Path(os.environ["FLEXJOINT_INSTALL"]))
    for var in ("COLCON_PREFIX_PATH", "AMENT_PREFIX_PATH"):
        for p in filter(None, os.environ.get(var, "").split(os.pathsep)):
            p = Path(p)
            cands += [p, p.parent]
    here = Path(__file__).resolve()
    for parent in here.parents:
        cands.append(parent / "ros2_ws" / "install")
    for c in cands:
        if (c / "flexjoint_ilc" / "lib" / "flexjoint_ilc").is_dir():
            return c
    raise FileNotFoundError("flexjoint install space not found: run `make build` (colcon build in ros2_ws) "
                            "or set FLEXJOINT_INSTALL")


def sourced_env(install: Path) -> dict:
    """os.environ as after `. install/setup.sh` (what a shell on a ROS machine would have)."""
    setup = install / "setup.sh"
    if not setup.is_file():
        raise FileNotFoundError(f"{setup} not found: run `make build`")
    out = subprocess.run(["sh", "-c", f'. "{setup}" && env -0'], capture_output=True, check=True,
                         env=dict(os.environ, COLCON_CURRENT_PREFIX=str(install)))
    env = dict(item.split("=", 1) for item in out.stdout.decode().split("\0") if "=" in item)
    env.pop("COLCON_CURRENT_PREFIX", None)
    return env


def ros_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(ros_value(x) for x in v) + "]"
    if isinstance(v, str):
        return "'" + v.replace("'", "''") + "'"   # YAML single-quoted: '' and '1.0' stay strings
    return str(v)


@dataclass
class NodeSpec:
    package: str
    executable: str
    params: dict = field(default_factory=dict)
    name: str | None = None
    lockstep_qos: bool = True      # False: the nodes' own QoS defaults (e.g. to test them)
    namespace: str | None = None   # -r __ns:=... (lockstep_qos() names topics without a namespace)


class Graph:
    """A running set of node processes; use as a context manager."""

    def __init__(self, nodes: list[NodeSpec], log_dir: Path, domain_id: int | None = None,
                 install: Path | None = None):
        self.nodes = nodes
        self.log_dir = Path(log_dir)
        self.install = install or find_install()
        self.env = sourced_env(self.install)
        self.env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.env["PYTHONUNBUFFERED"] = "1"
        if domain_id is not None:
            self.env["ROS_DOMAIN_ID"] = str(domain_id)
        self.procs: list[tuple[NodeSpec, subprocess.Popen, Path]] = []

    def command(self, spec: NodeSpec) -> list[str]:
        exe = self.install / spec.package / "lib" / spec.package / spec.executable
        if not exe.exists():
            raise FileNotFoundError(f"{exe} not found: rebuild with `make build`")
        cmd = [str(exe), "--ros-args"]
        if spec.name:
            cmd += ["-r", f"__node:={spec.name}"]
        if spec.namespace:
            cmd += ["-r", f"__ns:={spec.namespace}"]
        params = {**(lockstep_qos(spec.executable) if spec.lockstep_qos else {}), **spec.params}
        for k, v in params.items():
            cmd += ["-p", f"{k}:={ros_value(v)}"]
        return cmd

    def start(self) -> "Graph":
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for spec in self.nodes:
            stem = spec.name or spec.executable
            if spec.namespace:
                stem = spec.namespace.strip("/").replace("/", "_") + "_" + stem
            log = self.log_dir / f"{stem}.log"
            fh = open(log, "w")
            p = subprocess.Popen(self.command(spec), stdout=fh, stderr=subprocess.STDOUT, env=self.env,
                                 start_new_session=True)
            self.procs.append((spec, p, log))
        return self

    def check_alive(self) -> None:
        for spec, p, log in self.procs:
            if p.poll() is not None:
                tail = log.read_text()[-2000:] if log.exists() else ""
                raise RuntimeError(f"node {spec.package}/{spec.executable} exited with code {p.returncode}; "
                                   f"log {log}:\n{tail}")

    def stop(self, timeout: float = 5.0) -> None:
        for _, p, _ in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout
        for _, p, _ in self.procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait()
        self.procs.clear()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


def domain_participants(domain_id: int, listen_s: float = 1.0) -> list[str]:
    """Names of the ROS nodes another process runs on `domain_id` on this host (discovery limited
    to localhost), as seen by a probe node that listens for `listen_s`."""
    import rclpy
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        node = rclpy.create_node("flexjoint_domain_probe", context=ctx)
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        end = time.monotonic() + listen_s
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        names = sorted({f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()}
                       - {"/flexjoint_domain_probe"})
        ex.shutdown()
        node.destroy_node()
        return names
    finally:
        rclpy.try_shutdown(context=ctx)


def private_domain(tries: int = 8, listen_s: float = 1.0, avoid=()) -> int:
    """A ROS domain id in 1..101 on which no other node is running on this host.

    Candidates are drawn at random (seeded by pid and time, so two campaigns started at once pick
    different ones); each is probed for `listen_s`. 1..101 keeps the DDS ports (7400 + 250 d + ...)
    below Linux's ephemeral range. Raises RuntimeError when every candidate is busy.
    """
    import random
    rng = random.Random(os.getpid() * 1_000_003 + time.monotonic_ns())
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    busy = {}
    env_domain = os.environ.get("ROS_DOMAIN_ID")
    skip = set(avoid) | ({int(env_domain)} if env_domain and env_domain.isdigit() else set()) | {0}
    for d in rng.sample([d for d in range(1, 102) if d not in skip], tries):
        names = domain_participants(d, listen_s)
        if not names:
            return d
        busy[d] = names
    raise RuntimeError("no free ROS domain found; busy: " + "; ".join(f"{d}: {', '.join(n)}" for d, n in busy.items())
                       + " (pass --domain-id)")
