"""The lockstep plant's bounded lead over the recorder (issue 11: a SIGKILLed recorder loses at most
`recorder_window` samples, however starved it is), on the real graph (plant, controller,
estimator, recorder as processes): a stopped recorder stops the plant within the window and the
bag is complete and lockstep-clean when it resumes; a killed one stops it for `recorder_timeout_s`
only (WARN diagnostic, stepping continues). No wall time is asserted."""
import json
import os
import signal
import time

import pytest

from flexjoint_ilc.campaign import CampaignConfig, GraphRunner, desired_trajectory, joint_trajectory_msg
from flexjoint_ilc.trainer import Plan
from flexjoint_sim import interfaces as ifc
from flexjoint_sim.params import load_single_joint_config

pytestmark = pytest.mark.graph

W = 10                     # samples: small, so the bound is far below what a stopped recorder would lag


def _set_plant(orch, graph, **params):
    """Run-time parameter change on the plant (rcl_interfaces/SetParameters)."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    cli = orch.node.create_client(SetParameters, "/plant/set_parameters")
    req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in params.items()])
    orch.spin_until(cli.service_is_ready, "plant parameter service", graph=graph)
    fut = cli.call_async(req)
    orch.spin_until(fut.done, "plant/set_parameters", graph=graph)
    assert all(r.successful for r in fut.result().results), fut.result()


def _settled(orch, read, hold_s=2.0, timeout_s=120.0):
    """read()'s value once it has not changed for hold_s of spinning. A fixed spin time was not
    enough under make test-stress: this process drained its 1 kHz joint_states queue 80 samples
    late, so a held plant looked as if it stepped on. Waiting for quiet only takes longer when
    starved; a plant that is not held runs to the end of its plan (lead >> W) or never settles."""
    end = time.monotonic() + timeout_s
    value, since, spins = read(), time.monotonic(), 0
    while time.monotonic() < end:
        orch.executor.spin_once(timeout_sec=0.005)
        spins += 1
        now = read()
        if now != value:
            value, since, spins = now, time.monotonic(), 0
        elif time.monotonic() - since >= hold_s and spins >= 50:     # quiet, and this process did run
            return value
    raise AssertionError(f"the plant never settled while the recorder was stopped (last {value})")


def test_stopped_recorder_holds_the_plant_within_the_window_and_a_killed_one_does_not_hang_it(tmp_path):
    from sensor_msgs.msg import JointState, TimeReference

    from flexjoint_sim.rosutil import ns_from_stamp, qos_latched, qos_stream
    Ts = load_single_joint_config().Ts
    Ts_ns = round(Ts * 1e9)
    desired = desired_trajectory(Ts, samples=3000)
    N_s = desired.shape[0]
    plan = Plan(desired.copy(), 0 * desired, ["joint1"], Ts, {})
    cfg = CampaignConfig(name="window", iterations=1, bags_dir=str(tmp_path), timeout_s=120, recorder_window=W,
                         samples=N_s)
    run = GraphRunner(cfg, tmp_path / "graph", N_s, Ts)
    orch, st = run.orch, run.orch.status
    js, prog = [], []
    orch.node.create_subscription(JointState, ifc.JOINT_STATES, lambda m: js.append(ns_from_stamp(m.header.stamp)),
                                  qos_stream(5000))
    orch.node.create_subscription(TimeReference, ifc.RECORDER_PROGRESS,
                                  lambda m: prog.append((ns_from_stamp(m.time_ref), m.source)), qos_latched())
    rec_proc = next(p for spec, p, _ in run.graph.procs if spec.executable == "recorder_node")
    try:
        meta = {"schema_version": 1, "iteration_k": 0, "Ts": Ts, "N_s": N_s, "joint_names": ["joint1"],
                "robot": "single_joint"}
        resp = orch.call(orch.cli_reset, orch.Trigger.Request(), "plant/reset", run.graph)
        t0 = json.loads(resp.message)["t_ns"]
        orch.call(orch.cli_est_reset, orch.Trigger.Request(), "estimator/reset", run.graph)
        bag = tmp_path / "iter_000"
        meta.update(t0_ns=t0, bag_path=str(bag))
        orch.pub_desired.publish(joint_trajectory_msg(desired, None, ["joint1"], Ts, t0))
        orch.pub_plan.publish(joint_trajectory_msg(plan.positions, plan.effort, ["joint1"], Ts, t0))
        orch.pub_meta.publish(orch.String(data=json.dumps(meta)))
        orch.spin_until(lambda: st.get("/controller", {}).get("plan_t0_ns") == str(t0), "plan armed", graph=run.graph)
        orch.spin_until(lambda: st.get("/recorder", {}).get("state") == "recording"
                        and st["/recorder"].get("unmatched") == "", "recorder recording", graph=run.graph)
        orch.spin_until(lambda: prog and prog[-1][1] == str(bag) and prog[-1][0] < t0 + Ts_ns, "progress at open",
                        graph=run.graph)
        # however long this process or the recorder is starved, the plant must still be waiting
        _set_plant(orch, run.graph, recorder_timeout_s=600.0)
        orch.call(orch.cli_run, orch.SetBool.Request(data=True), "plant/run", run.graph)
        orch.spin_until(lambda: prog[-1][0] >= t0 + 300 * Ts_ns, "300 samples recorded", graph=run.graph)

        # a stopped recorder (as starved as it gets): the plant stops within W samples of it
        os.killpg(rec_proc.pid, signal.SIGSTOP)
        try:
            # every in-flight sample and progress message has arrived and the plant is held
            js_1, last = _settled(orch, lambda: (max(js), prog[-1][0]))
            assert js_1 < t0 + (N_s - 1) * Ts_ns, "the plant ran its plan to the end while the recorder was stopped"
            lead = (js_1 - last) // Ts_ns
            assert 0 <= lead <= W, (lead, W)
        finally:
            os.killpg(rec_proc.pid, signal.SIGCONT)
        orch.spin_until(lambda: st.get("/recorder", {}).get("state") == "closed", "bag closed", graph=run.graph)
        assert st["/recorder"]["complete"] == "true", st["/recorder"]
        assert prog[-1][1] == "", "the recorder said its bag is closed"
        rec = run.read(bag, ifc.SAMPLE_TOPICS)        # complete and lockstep-clean (every command applied)
        assert rec.summary["complete"] and rec.summary["counts"][ifc.JOINT_STATES] == N_s
        orch.spin_until(lambda: "recorder_lead_max" in st.get("/plant", {}), "plant diagnostics", graph=run.graph)
        assert 1 <= int(st["/plant"]["recorder_lead_max"]) <= W, st["/plant"]
        assert "count.recorder_behind" not in st["/plant"], st["/plant"]

        # a killed recorder: the plant waits recorder_timeout_s, warns, and steps on
        _set_plant(orch, run.graph, recorder_timeout_s=2.0)
        resp = orch.call(orch.cli_reset, orch.Trigger.Request(), "plant/reset", run.graph)
        t1 = json.loads(resp.message)["t_ns"]
        meta.update(iteration_k=1, t0_ns=t1, bag_path=str(tmp_path / "iter_001"))
        orch.pub_desired.publish(joint_trajectory_msg(desired, None, ["joint1"], Ts, t1))
        orch.pub_plan.publish(joint_trajectory_msg(plan.positions, plan.effort, ["joint1"], Ts, t1))
        orch.pub_meta.publish(orch.String(data=json.dumps(meta)))
        orch.spin_until(lambda: st.get("/controller", {}).get("plan_t0_ns") == str(t1)
                        and st.get("/recorder", {}).get("iteration_k") == "1"
                        and st["/recorder"].get("state") == "recording", "second iteration armed", graph=run.graph)
        orch.call(orch.cli_run, orch.SetBool.Request(data=True), "plant/run", run.graph)
        orch.spin_until(lambda: prog[-1][0] >= t1 + 100 * Ts_ns, "100 samples recorded", graph=run.graph)
        os.killpg(rec_proc.pid, signal.SIGKILL)
        rec_proc.wait(10)
        run.graph.procs = [e for e in run.graph.procs if e[1] is not rec_proc]
        orch.spin_until(lambda: max(js) >= t1 + (N_s - 1) * Ts_ns, "the plant to finish the run without the recorder",
                        graph=run.graph)
        orch.spin_until(lambda: int(st.get("/plant", {}).get("count.recorder_behind", 0)) >= 1,
                        "the plant's recorder_behind warning", graph=run.graph)
    finally:
        run.close()
