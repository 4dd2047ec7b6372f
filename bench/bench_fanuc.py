"""make bench: speed of the six-joint FANUC M-16iB/20 simulation, measured side by side in one run.

  * in-process plant (flexjoint_sim.fanuc.FlexibleArm, flexible model, LuGre, RK4 2 x 0.5 ms,
    all sensors): simulated time / wall time at 1 kHz, best and median of repeats;
  * in-process closed loop (plant + the controller node's core, baseline F1/F2 + P-PI with gravity
    feedforward) along the ch. 5 square (5 s);
  * lockstep ROS graph, same run: plant + controller as processes over DDS, without and with the
    iteration recorder writing the bag.
Writes bench/results_fanuc.json; docs/fanuc.md quotes these numbers. The machine is a shared
2-core box, so the figures move with its load.
"""
from __future__ import annotations

import json
import os
import random
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from flexjoint_control.baseline import BaselineController, PIDGains
from flexjoint_control.nominal import nominal_for_robot
from flexjoint_sim import cartesian, fanuc
from flexjoint_sim import interfaces as ifc

GAINS = dict(kp=25.0, kv=0.15, ki=0.5)
NAMES = [f"joint{i + 1}" for i in range(6)]


def plant_speed(cfg, steps=3000, repeats=5):
    arm = fanuc.FlexibleArm(cfg, seed=0)
    tau = arm.gravity_hold_torque()
    rng = np.random.default_rng(0)
    du = 0.05 * rng.standard_normal((steps, 6))
    ratios, cpu = [], []
    for _ in range(repeats):
        arm.reset()
        t, c = time.perf_counter(), time.process_time()
        for k in range(steps):
            arm.sense()
            arm.step(tau + du[k])
        ratios.append(steps * arm.dt / (time.perf_counter() - t))
        cpu.append(steps * arm.dt / (time.process_time() - c))
    return ratios, cpu


def closed_loop_speed(cfg, pl, repeats=3):
    rn = nominal_for_robot("fanuc_m16ib")
    ratios, cpu, err = [], [], None
    for _ in range(repeats):
        ctrl = BaselineController(rn.nominal, PIDGains(**GAINS), rn.Ts, rn.torque_limit, "exact")
        ctrl.load_plan(pl.positions, pl.effort)
        ctrl.reset()
        arm = fanuc.FlexibleArm(cfg, seed=0)
        m = arm.reset(q_l=pl.q[0])
        p = np.zeros((pl.n_samples, 3))
        t, c = time.perf_counter(), time.process_time()
        for k in range(pl.n_samples):
            p[k] = m.truth.tcp_position
            m = arm.step(ctrl.step(k, m.q_m, m.dq_m).u)
        ratios.append(pl.n_samples * 1e-3 / (time.perf_counter() - t))
        cpu.append(pl.n_samples * 1e-3 / (time.process_time() - c))
        err = np.linalg.norm(p - pl.path.p, axis=1)
    return ratios, cpu, err


def graph_speed(pl, with_recorder: bool, folder: Path, domain: int) -> dict:
    from flexjoint_ilc.campaign import Orchestrator
    from flexjoint_ilc.launch import Graph, NodeSpec
    N_s = pl.n_samples
    nodes = [NodeSpec("flexjoint_sim", "plant_node", {"robot": "fanuc_m16ib", "run_steps": N_s,
                                                      "initial_positions": pl.q[0].tolist()}),
             NodeSpec("flexjoint_control", "controller_node", {"robot": "fanuc_m16ib", "use_sim_time": True, **GAINS})]
    if with_recorder:
        nodes.append(NodeSpec("flexjoint_ilc", "recorder_node", {"use_sim_time": True}))
    names = [n.executable.replace("_node", "") for n in nodes]
    with Graph(nodes, folder / f"logs_{len(nodes)}", domain) as graph:
        orch = Orchestrator(120.0, domain)
        try:
            st = orch.status
            orch.spin_until(lambda: all(f"/{n}" in st for n in names), "nodes", graph=graph)
            nd = orch.node     # endpoints matched (not only nodes alive), then a margin
            orch.spin_until(lambda: nd.count_subscribers(ifc.COMMAND) >= (2 if with_recorder else 1)
                            and nd.count_publishers(ifc.COMMAND) >= 1, "discovery", graph=graph)
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                orch.executor.spin_once(timeout_sec=0.05)
            t0 = json.loads(orch.call(orch.cli_reset, orch.Trigger.Request(), "plant/reset", graph).message)["t_ns"]
            orch.pub_plan.publish(cartesian.joint_trajectory_msg(pl.positions, NAMES, 1e-3, t0, effort=pl.effort))
            if with_recorder:
                orch.pub_desired.publish(cartesian.joint_trajectory_msg(pl.q, NAMES, 1e-3, t0))
                meta = {"schema_version": 1, "iteration_k": 0, "t0_ns": t0, "Ts": 1e-3, "N_s": N_s,
                        "joint_names": NAMES, "bag_path": str(folder / "bag"),
                        "sample_topics": list(ifc.ARM_SAMPLE_TOPICS), "extra_topics": dict(ifc.ARM_EXTRA_TOPICS)}
                orch.pub_meta.publish(orch.String(data=json.dumps(meta)))
                orch.spin_until(lambda: st.get("/recorder", {}).get("state") == "recording", "recorder", graph=graph)
                orch.spin_until(lambda: all(nd.count_subscribers(t) >= 1 for t in ifc.ARM_EXTRA_TOPICS),
                                "recorder subscriptions", graph=graph)
                end = time.monotonic() + 0.5
                while time.monotonic() < end:
                    orch.executor.spin_once(timeout_sec=0.05)
            orch.spin_until(lambda: st.get("/controller", {}).get("plan_t0_ns") == str(t0), "plan armed", graph=graph)
            t = time.monotonic()
            orch.call(orch.cli_run, orch.SetBool.Request(data=True), "plant/run", graph)
            orch.spin_until(lambda: st.get("/plant", {}).get("state") == "paused"
                            and st["/plant"].get("steps_in_run") == str(N_s), "run to finish", graph=graph)
            wall = time.monotonic() - t
            if with_recorder:
                orch.spin_until(lambda: st.get("/recorder", {}).get("state") == "closed", "bag", graph=graph)
            timeouts = int(st["/plant"].get("count.lockstep_timeout", 0))
        finally:
            orch.close()
    return {"x_realtime": N_s * 1e-3 / wall, "wall_s": wall, "lockstep_timeouts": timeouts}


def main() -> None:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain = random.Random(os.getpid()).randint(20, 99)   # the test sessions' range (DDS ports stay below the ephemeral range)
    cfg = fanuc.load_config()
    path = cartesian.ch5_square()
    t = time.perf_counter()
    pl = cartesian.arm_plan(path, cfg, feedforward="gravity", joint_names=NAMES)
    plan_s = time.perf_counter() - t
    print("in-process plant ...", flush=True)
    p, p_cpu = plant_speed(cfg)
    print("in-process closed loop, ch5 square 5 s ...", flush=True)
    c, c_cpu, err = closed_loop_speed(cfg, pl)
    print("lockstep graph: plant + controller, then + recorder (ch5 square 5 s each) ...", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        g2 = graph_speed(pl, False, Path(tmp), domain)
        g3 = graph_speed(pl, True, Path(tmp), domain)
    out = {
        "plant_x_realtime_best": max(p), "plant_x_realtime_median": statistics.median(p),
        "plant_x_realtime_cpu_median": statistics.median(p_cpu),
        "plant_step_us_best": 1e3 / max(p),
        "closed_loop_x_realtime_median": statistics.median(c),
        "closed_loop_x_realtime_cpu_median": statistics.median(c_cpu),
        "graph_lockstep_x_realtime": g2["x_realtime"],
        "graph_lockstep_with_recorder_x_realtime": g3["x_realtime"],
        "graph_lockstep_timeouts": g2["lockstep_timeouts"] + g3["lockstep_timeouts"],
        "in_process_over_graph": statistics.median(c) / g2["x_realtime"],
        "plan_ik_ch5_square_s": plan_s,
        "ch5_square_tcp_error_rms_mm": float(np.sqrt(np.mean(err ** 2)) * 1e3),
        "ch5_square_tcp_error_max_mm": float(err.max() * 1e3),
        "load_average_1min": os.getloadavg()[0],
    }
    print()
    print(f"{'measure (6-DOF FANUC, 1 kHz)':52s} value")
    print(f"{'in-process plant, wall best / median (x real time)':52s} {out['plant_x_realtime_best']:.1f} / {out['plant_x_realtime_median']:.1f}"
          f"   ({out['plant_step_us_best']:.0f} us per sense+step)")
    print(f"{'in-process plant, CPU time (x real time)':52s} {out['plant_x_realtime_cpu_median']:.1f}")
    print(f"{'in-process plant + controller core, wall / CPU':52s} {out['closed_loop_x_realtime_median']:.1f} / "
          f"{out['closed_loop_x_realtime_cpu_median']:.1f}")
    print(f"{'lockstep graph, plant + controller (x real time)':52s} {out['graph_lockstep_x_realtime']:.2f}")
    print(f"{'lockstep graph, + recorder (x real time)':52s} {out['graph_lockstep_with_recorder_x_realtime']:.2f}")
    print(f"{'in-process / graph speed ratio':52s} {out['in_process_over_graph']:.1f}")
    print(f"{'IK plan of the ch5 square, 5001 samples (s)':52s} {out['plan_ik_ch5_square_s']:.2f}")
    print(f"{'ch5 square TCP error, PID + gravity ff, RMS / max (mm)':52s} {out['ch5_square_tcp_error_rms_mm']:.2f} / "
          f"{out['ch5_square_tcp_error_max_mm']:.2f}")
    print(f"{'machine load average (1 min)':52s} {out['load_average_1min']:.1f}")
    Path(__file__).with_name("results_fanuc.json").write_text(json.dumps(out, indent=2))
    from flexjoint_sim.results import md_table, write_result
    rows = [["FANUC 6-DOF in-process plant at 1 kHz (wall best / CPU)",
             f"{out['plant_x_realtime_best']:.1f}× / {out['plant_x_realtime_cpu_median']:.1f}× real time (goal ≥ 10×: "
             + ("met" if out["plant_x_realtime_best"] >= 10 else "**not met**") + f"); {out['plant_step_us_best']:.0f} µs per step"],
            ["FANUC in-process plant + controller core, wall / CPU",
             f"{out['closed_loop_x_realtime_median']:.1f}× / {out['closed_loop_x_realtime_cpu_median']:.1f}×"],
            ["FANUC lockstep graph, plant + controller / + recorder",
             f"{out['graph_lockstep_x_realtime']:.2f}× / {out['graph_lockstep_with_recorder_x_realtime']:.2f}×"],
            ["IK plan of the ch5 square (5001 samples)", f"{out['plan_ik_ch5_square_s']:.2f} s"]]
    write_result("bench_fanuc", out, {"readme": md_table(["measure", "value"], rows)},
                 command="python bench/bench_fanuc.py", volatile=True)


if __name__ == "__main__":
    main()
