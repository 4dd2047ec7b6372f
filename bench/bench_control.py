"""make bench: controller cost with friction compensation (seed ch. 6), measured side by side.

  * controller core step cost per compensator (µs per 1 ms sample), closed loop on the plant core
    over one SJ-1 execution after two adaptation executions; for the hybrid also the load-side
    update that runs after the command (KKF-AG inside the controller + r_l law);
  * lockstep ROS graph (plant_node + controller_node as processes): simulated time / wall time with
    friction_compensation none and hybrid, same short plan, run alternately.
Writes bench/results_control.json.
"""
from __future__ import annotations

import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from flexjoint_control.ch6 import Ch6Runner, Ch6Setup, sj_trajectory
from flexjoint_control.friction import COMPENSATORS, LABELS, FrictionConfig

Ts = 1e-3


def step_costs() -> dict:
    out = {}
    for comp in COMPENSATORS:
        r = Ch6Runner(Ch6Setup(FrictionConfig(compensation=comp), executions=3, load_angle_source="kkf"))
        # adapt over two executions with the normal loop, then time the third sample by sample
        ctrl, plant, obs = r.ctrl, r.plant, r.obs
        q = r.q_ld
        n_ex = r.n_ex
        plant.reset(seed=0)
        ctrl.load_plan(q)
        ctrl.reset()
        obs.reset()
        th, dth = np.zeros(1), np.zeros(1)
        t_step, t_load = [], []
        pc = time.perf_counter
        hybrid = comp == "hybrid"
        for j in range(q.size):
            s = plant.sense()
            th[0], dth[0] = s.th_m_enc, s.dth_m_enc
            t0 = pc()
            out_ = ctrl.step(j, th, dth)
            t1 = pc()
            plant.step(float(out_.u[0]))
            if hybrid:
                t2 = pc()
                ctrl.load_update(j, obs.sample(s.th_m_enc, s.a1, s.a2, s.gyro))
                t3 = pc()
            if j >= 2 * n_ex:
                t_step.append(t1 - t0)
                if hybrid:
                    t_load.append(t3 - t2)
        out[comp] = {"step_us_median": 1e6 * statistics.median(t_step), "step_us_mean": 1e6 * statistics.fmean(t_step)}
        if hybrid:
            out[comp]["load_update_us_median"] = 1e6 * statistics.median(t_load)
    return out


def graph_ratio(comp: str, n: int, domain: int, tmp: Path, extra: dict | None = None,
                estimator: bool = False) -> float:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import SetBool, Trigger
    from trajectory_msgs.msg import JointTrajectory

    from flexjoint_ilc.campaign import joint_trajectory_msg
    from flexjoint_ilc.launch import Graph, NodeSpec
    from flexjoint_sim import interfaces as ifc
    from flexjoint_sim.rosutil import qos_latched, qos_stream
    q = sj_trajectory("sj1", Ts, 1)[0][0][:n]
    ctrl = {"use_sim_time": True, "friction_compensation": comp, "feedforward": "ch6", **(extra or {})}
    nodes = [NodeSpec("flexjoint_sim", "plant_node", {"mode": "lockstep", "noise_seed": 0, "run_steps": n}),
             NodeSpec("flexjoint_control", "controller_node", ctrl)]
    if estimator:
        nodes.append(NodeSpec("flexjoint_estimation", "estimator_node", {"use_sim_time": True}))
    with Graph(nodes, tmp / f"{comp}_{len(os.listdir(tmp)) if tmp.exists() else 0}", domain_id=domain):
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx, domain_id=domain)
        node = rclpy.create_node("bench_control", context=ctx)
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        diag: dict[str, dict] = {}

        def on_diag(msg):
            for st in msg.status:
                diag[st.name] = {kv.key: kv.value for kv in st.values}
        node.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, on_diag, qos_stream(500))
        pub = node.create_publisher(JointTrajectory, ifc.PLAN, qos_latched())
        reset, run = node.create_client(Trigger, ifc.PLANT_RESET), node.create_client(SetBool, ifc.PLANT_RUN)

        def until(pred, timeout=60.0):
            end = time.monotonic() + timeout
            while not pred():
                if time.monotonic() > end:
                    raise TimeoutError(f"bench_control: graph did not respond ({comp}); diagnostics {diag}")
                ex.spin_once(timeout_sec=0.01)

        def call(cli, req):
            until(cli.service_is_ready)
            fut = cli.call_async(req)
            until(fut.done)
            return fut.result()
        try:
            until(lambda: "/plant" in diag and "/controller" in diag and (not estimator or "/estimator" in diag))
            t0 = json.loads(call(reset, Trigger.Request()).message)["t_ns"]
            pub.publish(joint_trajectory_msg(q[:, None], None, ["joint1"], Ts, t0))
            until(lambda: diag.get("/controller", {}).get("plan_points") == str(n))
            w0 = time.monotonic()
            call(run, SetBool.Request(data=True))
            until(lambda: diag.get("/plant", {}).get("state") == "paused" and diag["/plant"].get("steps_in_run") == str(n))
            wall = time.monotonic() - w0
        finally:
            ex.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)
    return n * Ts / wall


def main() -> None:
    print("controller core step cost per compensator (closed loop, SJ-1, 3rd execution) ...", flush=True)
    costs = step_costs()
    n = 3000
    from flexjoint_ilc.launch import private_domain
    domain = private_domain()        # probed free, in 1..101 (DDS ports below the ephemeral range)
    configs = {"none": ("none", {}, False),
               "hybrid (KKF-AG in controller)": ("hybrid", {}, False),
               "hybrid (load_estimate from estimator node)": ("hybrid", {"load_angle_source": "load_estimate"}, True)}
    ratios = {k: [] for k in configs}
    print(f"lockstep graph, {n} samples per run, configurations alternately x2 ...", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(2):
            for name, (comp, extra, est) in configs.items():
                ratios[name].append(graph_ratio(comp, n, domain, Path(tmp), extra, est))
    g = {k: statistics.median(v) for k, v in ratios.items()}
    res = {"step_cost_us": costs, "graph_lockstep_x_realtime": g, "graph_lockstep_x_realtime_runs": ratios,
           "graph_samples": n, "graph_nodes": {"none": ["plant_node", "controller_node"],
                                               "hybrid (KKF-AG in controller)": ["plant_node", "controller_node"],
                                               "hybrid (load_estimate from estimator node)":
                                                   ["plant_node", "controller_node", "estimator_node"]}}
    print()
    print(f"{'compensator':22s} {'step (µs, median)':>18s} {'step (µs, mean)':>16s} {'load update (µs)':>17s}")
    for comp in COMPENSATORS:
        c = costs[comp]
        lu = f"{c['load_update_us_median']:.1f}" if "load_update_us_median" in c else "-"
        print(f"{LABELS[comp] + ' (' + comp + ')':22s} {c['step_us_median']:18.1f} {c['step_us_mean']:16.1f} {lu:>17s}")
    print()
    print(f"{'lockstep graph (sim time / wall time)':46s} median  runs")
    for k, v in g.items():
        print(f"{k:46s} {v:6.2f}  " + " ".join(f"{x:.2f}" for x in ratios[k]))
    Path(__file__).with_name("results_control.json").write_text(json.dumps(res, indent=2))
    from flexjoint_sim.results import md_table, write_result
    lu = [costs[c]["load_update_us_median"] for c in COMPENSATORS if "load_update_us_median" in costs[c]]
    rows = [["lockstep graph, plant + controller only: no compensation / hybrid friction comp.",
             f"{g['none']:.2f}× / {g['hybrid (KKF-AG in controller)']:.2f}× "
             f"({g['hybrid (load_estimate from estimator node)']:.2f}× with θ̂ℓ from the estimator node)"],
            ["controller step: " + " / ".join(LABELS[c] for c in COMPENSATORS),
             " / ".join(f"{costs[c]['step_us_median']:.1f}" for c in COMPENSATORS) + " µs"
             + (f" (+{lu[0]:.1f} µs KKF after the command)" if lu else "")]]
    write_result("bench_control", res, {"readme": md_table(["measure", "value"], rows)},
                 command="python bench/bench_control.py", volatile=True)


if __name__ == "__main__":
    main()
