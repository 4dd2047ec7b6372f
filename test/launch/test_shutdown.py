"""Issue 18 item 6: every node stops cleanly on SIGINT and on SIGTERM (what Ctrl-C and
`ros2 launch`'s shutdown send): exit code 0, no FATAL and no traceback in its log.

The nodes run as real processes started with their launch file's command line (--params-file
and all) on the session's private domain, while the graph is stepping (a probe sees
joint_states flowing), and all of a graph's processes get the signal at once, as launch does.
"""
import os
import signal
import subprocess
import time

import pytest

from _graphs import SRC, install_space, launched

pytestmark = pytest.mark.graph

BAD = ("FATAL", "Traceback", "Error", "terminate called", "Segmentation fault")


def command(install, n):
    cmd = [str(install / n.package / "lib" / n.package / n.executable), "--ros-args", "-r", f"__node:={n.name}"]
    if n.namespace:
        cmd += ["-r", f"__ns:={n.namespace}"]
    for p in n.parameters:
        if isinstance(p, dict):                 # a launch file's resolved values, e.g. use_sim_time
            cmd += [a for k, v in p.items() for a in ("-p", f"{k}:={v}")]
            continue
        assert isinstance(p, str), p
        cmd += ["--params-file", p]
    return cmd


def joint_states_flowing(count=20, timeout_s=60.0) -> int:
    """Messages on /joint_states a probe node received within timeout_s (stops at count)."""
    import rclpy
    from sensor_msgs.msg import JointState

    from flexjoint_sim.rosutil import qos_sensor
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    got = []
    try:
        node = rclpy.create_node("shutdown_probe", context=ctx)
        node.create_subscription(JointState, "/joint_states", got.append, qos_sensor(10))
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        end = time.monotonic() + timeout_s
        while len(got) < count and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    return len(got)


def wait_for(pred, timeout_s, what):
    end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > end:
            raise TimeoutError(what)
        time.sleep(0.1)


def run_and_signal(tmp_path, commands: dict, sig, ready: dict, extra=None):
    """Start every command, wait until each log says `ready[name]` and the graph steps, send `sig`
    to every process; return {name: (exit code, log text)}."""
    from flexjoint_ilc.launch import sourced_env
    env = {**sourced_env(install_space()), "PYTHONUNBUFFERED": "1",
           "ROS_DOMAIN_ID": os.environ["ROS_DOMAIN_ID"], "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    procs = {}
    try:
        for name, cmd in commands.items():
            log = tmp_path / f"{name}.log"
            procs[name] = (subprocess.Popen(cmd, stdout=open(log, "w"), stderr=subprocess.STDOUT, env=env,
                                            start_new_session=True), log)
        for name, text in ready.items():
            p, log = procs[name]
            wait_for(lambda: text in log.read_text() or p.poll() is not None, 180, f"{name} ready")
            assert p.poll() is None, f"{name} exited early:\n{log.read_text()[-3000:]}"
        assert joint_states_flowing() >= 20, "the graph does not step"
        if extra is not None:
            extra(procs)
        for p, _ in procs.values():
            p.send_signal(sig)
        out = {}
        for name, (p, log) in procs.items():
            try:
                rc = p.wait(60)
            except subprocess.TimeoutExpired:
                rc = "hung"
            out[name] = (rc, log.read_text())
        return out
    finally:
        for p, _ in procs.values():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def assert_clean(result, sig, codes=None):
    """Exit code 0 (``codes``: per node otherwise), no FATAL, no traceback, no error text."""
    for name, (rc, text) in result.items():
        bad = [ln for ln in text.splitlines() if any(b in ln for b in BAD)]
        assert rc == (codes or {}).get(name, 0) and not bad, \
            f"{name} on {sig.name}: exit {rc}, lines {bad}\n{text[-3000:]}"


READY = {"plant": "ready", "controller": "controller ready", "estimator": "estimator ready",
         "recorder": "recorder ready", "ee_estimator": "ee_estimator ready"}


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_single_joint_graph_stops_cleanly(tmp_path, sig):
    install = install_space()
    nodes, _ = launched(SRC / "flexjoint_ilc" / "launch" / "demo.launch.py")
    cmds = {n.name: command(install, n) for n in nodes}
    assert set(cmds) == set(READY) - {"ee_estimator"}           # the arm's end-effector estimator: below
    assert_clean(run_and_signal(tmp_path, cmds, sig, {k: READY[k] for k in cmds}), sig)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_arm_graph_and_arm_trajectory_stop_cleanly(tmp_path, sig):
    """The arm graph with the end-effector estimator on its ee/imu + vision/tcp (launched by its own
    launch file, packaged params file), plus an arm_trajectory client caught while it waits for the
    plan to arm."""
    install = install_space()
    nodes, _ = launched(SRC / "flexjoint_ilc" / "launch" / "fanuc.launch.py")
    nodes += launched(SRC / "flexjoint_estimation" / "launch" / "ee_estimator_on_robot.launch.py",
                      use_sim_time="true")[0]
    cmds = {n.name: command(install, n) for n in nodes}
    # it plans, arms the plan on the controller, then waits for a plant service nobody offers
    cmds["arm_trajectory"] = [str(install / "flexjoint_sim" / "lib" / "flexjoint_sim" / "arm_trajectory"),
                              "--ros-args", "-p", "use_sim_time:=true", "-p", "timeout_s:=600.0",
                              "-p", "plant:=absent_plant"]

    def client_started(procs):
        p, log = procs["arm_trajectory"]
        wait_for(lambda: "planned" in log.read_text() or p.poll() is not None, 180, "arm_trajectory planned")
        time.sleep(1.0)
        assert p.poll() is None, log.read_text()

    ready = {k: v for k, v in READY.items() if k in cmds}
    result = run_and_signal(tmp_path, cmds, sig, ready, client_started)
    # the client was stopped before its trajectory ran: it says so and exits 130, not 0
    assert "interrupted" in result["arm_trajectory"][1]
    assert_clean(result, sig, codes={"arm_trajectory": 130})
