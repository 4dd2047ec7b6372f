"""Learning campaign: N ILC iterations of the single-joint testbed on the ROS graph (or the twin).

For each iteration k (spec 06 §12.1 protocol): reset plant and estimator, publish the desired
trajectory, plan k and the iteration metadata (latched), wait until the controller armed the plan
and the recorder opened bags/<campaign>/iter_k, run the lockstep plant for N_s samples, wait for
the recorder to close the bag, then train plan k+1 from that bag alone. Writes report.md, a PNG
and summary.json into the campaign folder.

    campaign [--name demo] [--iterations 5] [--twin] [--nominal-scale Jl=1.15,kj=0.85] ...
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from flexjoint_sim import interfaces as ifc

from .bagio import BagError, read_iteration
from .evaluation import EVAL_STREAMS, iteration_metrics
from .laws import QFilterConfig
from .trainer import SIGNALS, Plan, TrainerConfig, train


@dataclass
class CampaignConfig:
    name: str = "demo"
    iterations: int = 5
    bags_dir: str = "bags"
    base_seed: int = 0
    nominal_scale: str = ""
    feedforward: str = "exact"
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    domain_id: int | None = None
    timeout_s: float = 120.0
    overwrite: bool = False
    plant_mode: str = "lockstep"
    samples: int | None = None          # truncate the desired trajectory (None: the whole 4 s record)

    @property
    def folder(self) -> Path:
        return Path(self.bags_dir) / self.name


def desired_trajectory(Ts: float, samples: int | None = None) -> np.ndarray:
    """Spec 06 §8.2 default load trajectory as an (N_s, 1) array (optionally its first samples)."""
    from flexjoint_sim.trajectory import ilc_default_trajectory
    p = ilc_default_trajectory(Ts).p
    return (p if samples is None else p[:samples])[:, None].copy()


def joint_trajectory_msg(positions: np.ndarray, effort: np.ndarray | None, names, Ts: float, t0_ns: int):
    """Plan -> trajectory_msgs/JointTrajectory with one point per control period."""
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from flexjoint_control.lti import centred_derivative
    from flexjoint_sim.rosutil import stamp_from_ns
    vel = centred_derivative(positions, 1, Ts)
    acc = centred_derivative(positions, 2, Ts)
    msg = JointTrajectory(joint_names=list(names))
    msg.header.stamp = stamp_from_ns(t0_ns)
    Ts_ns = int(round(Ts * 1e9))
    pts = []
    for j in range(positions.shape[0]):
        ns = j * Ts_ns
        p = JointTrajectoryPoint(positions=positions[j].tolist(), velocities=vel[j].tolist(),
                                 accelerations=acc[j].tolist(),
                                 time_from_start=Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000))
        if effort is not None:
            p.effort = effort[j].tolist()
        pts.append(p)
    msg.points = pts
    return msg


class Orchestrator:
    """rclpy client side of the campaign: services, latched publishers, diagnostics watcher."""

    def __init__(self, timeout_s: float, domain_id: int | None = None):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import String
        from std_srvs.srv import SetBool, Trigger
        from trajectory_msgs.msg import JointTrajectory

        from flexjoint_sim.rosutil import qos_latched, qos_stream
        self.rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("campaign", context=self.context)
        self.timeout = timeout_s
        self.status: dict[str, dict] = {}
        self.problems: list[str] = []
        n = self.node
        self.cli_reset = n.create_client(Trigger, ifc.PLANT_RESET)
        self.cli_run = n.create_client(SetBool, ifc.PLANT_RUN)
        self.cli_est_reset = n.create_client(Trigger, ifc.ESTIMATOR_RESET)
        self.pub_plan = n.create_publisher(JointTrajectory, ifc.PLAN, qos_latched())
        self.pub_desired = n.create_publisher(JointTrajectory, ifc.DESIRED, qos_latched())
        self.pub_meta = n.create_publisher(String, ifc.ITERATION_META, qos_latched())
        n.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, self._on_diag, qos_stream(500))
        self.Trigger, self.SetBool, self.String = Trigger, SetBool, String
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _on_diag(self, msg):
        for st in msg.status:
            vals = {kv.key: kv.value for kv in st.values}
            vals["_level"], vals["_message"] = int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level), st.message
            self.status[st.name] = vals
            if vals["_level"] >= 2 and st.message not in self.problems[-5:]:
                self.problems.append(f"{st.name}: {st.message}")

    def spin_until(self, pred, what: str, timeout: float | None = None, graph=None):
        deadline = time.monotonic() + (timeout or self.timeout)
        last_check = 0.0
        while not pred():
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out after {timeout or self.timeout:.0f} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.05)
            if graph is not None and time.monotonic() - last_check > 0.5:
                graph.check_alive()
                last_check = time.monotonic()

    def call(self, client, req, what: str, graph=None):
        self.spin_until(lambda: client.service_is_ready(), f"service {what}", graph=graph)
        fut = client.call_async(req)
        self.spin_until(fut.done, f"response of {what}", graph=graph)
        resp = fut.result()
        if not resp.success:
            raise RuntimeError(f"{what} failed: {resp.message}")
        return resp

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def _progress(k, n, m, wall):
    bar = "#" * (k + 1) + "." * (n - k - 1)
    parts = [f"[{bar}] iter {k}/{n - 1}"]
    if "rms_truth" in m:
        parts.append(f"RMS load error {m['rms_truth']:.3e} rad (truth), max {m['max_truth']:.3e}")
    if "rms_estimator" in m:
        parts.append(f"KKF RMS {m['rms_estimator']:.2e}")
    parts.append(f"{wall:.1f} s")
    print(" | ".join(parts), flush=True)


def graph_nodes(cfg: CampaignConfig, N_s: int):
    from .launch import NodeSpec
    sim_time = {"use_sim_time": True}
    return [
        NodeSpec("flexjoint_sim", "plant_node", {"mode": cfg.plant_mode, "noise_seed": cfg.base_seed, "run_steps": N_s}),
        NodeSpec("flexjoint_control", "controller_node", {**sim_time, "feedforward": cfg.feedforward,
                                                          "nominal_scale": cfg.nominal_scale}),
        NodeSpec("flexjoint_estimation", "estimator_node", dict(sim_time)),
        NodeSpec("flexjoint_ilc", "recorder_node", dict(sim_time)),
    ]


def _prepare_folder(cfg: CampaignConfig) -> Path:
    folder = cfg.folder
    if folder.exists():
        if not cfg.overwrite:
            raise FileExistsError(f"campaign folder {folder} exists; pass --overwrite or choose another --name")
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    return folder


def run_graph_campaign(cfg: CampaignConfig, verbose: bool = True) -> dict:
    from flexjoint_sim.params import load_single_joint_config

    from .launch import Graph
    sim = load_single_joint_config()
    Ts = sim.Ts
    desired = desired_trajectory(Ts, cfg.samples)
    N_s = desired.shape[0]
    names = ["joint1"]
    folder = _prepare_folder(cfg)
    plan = Plan(desired.copy(), np.zeros_like(desired), names, Ts, {"source": "desired trajectory"})
    results, t_campaign = [], time.monotonic()
    with Graph(graph_nodes(cfg, N_s), folder / "logs", cfg.domain_id) as graph:
        orch = Orchestrator(cfg.timeout_s, cfg.domain_id)
        try:
            st = orch.status
            orch.spin_until(lambda: all(f"/{n}" in st for n in ("plant", "controller", "estimator", "recorder")),
                            "all nodes to report on diagnostics", graph=graph)
            for k in range(cfg.iterations):
                t_it = time.monotonic()
                resp = orch.call(orch.cli_reset, orch.Trigger.Request(), "plant/reset", graph)
                t0 = json.loads(resp.message)["t_ns"]
                orch.call(orch.cli_est_reset, orch.Trigger.Request(), "estimator/reset", graph)
                bag = folder / f"iter_{k:03d}"
                meta = {"schema_version": 1, "campaign": cfg.name, "iteration_k": k, "k_convention": "ch9_starts_at_0",
                        "t0_ns": t0, "Ts": Ts, "N_s": N_s, "joint_names": names, "bag_path": str(bag.resolve()),
                        "setting_id": "RefILC(L)", "trajectory_id": "spec06_8.2_default",
                        "nominal_scale": cfg.nominal_scale, "feedforward": cfg.feedforward,
                        "plant_seed": cfg.base_seed + k, "trainer": cfg.trainer.to_dict(),
                        "plan_digest": plan.digest(), "plan_parent": plan.info.get("parent_bag", "")}
                orch.pub_desired.publish(joint_trajectory_msg(desired, None, names, Ts, t0))
                orch.pub_plan.publish(joint_trajectory_msg(plan.positions, plan.effort, names, Ts, t0))
                orch.pub_meta.publish(orch.String(data=json.dumps(meta)))
                orch.spin_until(lambda: st.get("/controller", {}).get("plan_t0_ns") == str(t0)
                                and st["/controller"].get("plan_points") == str(N_s), "controller to arm plan", graph=graph)
                orch.spin_until(lambda: st.get("/recorder", {}).get("state") == "recording"
                                and st["/recorder"].get("iteration_k") == str(k), "recorder to open the bag", graph=graph)
                orch.call(orch.cli_run, orch.SetBool.Request(data=True), "plant/run", graph)
                orch.spin_until(lambda: st.get("/recorder", {}).get("state") == "closed"
                                and st["/recorder"].get("iteration_k") == str(k), f"iteration {k} bag to close", graph=graph)
                rec = read_iteration(bag, streams=tuple(set(EVAL_STREAMS) | {SIGNALS[cfg.trainer.learning_signal]}))
                m = iteration_metrics(rec)
                m["wall_s"] = time.monotonic() - t_it
                try:
                    nxt = train(read_iteration(bag, streams=(SIGNALS[cfg.trainer.learning_signal],)), cfg.trainer)
                    nxt.save(folder / f"plan_{k + 1:03d}.npz")
                    m["train_time_s"] = nxt.info["train_time_s"]
                    plan = nxt
                except BagError as e:
                    print(f"trainer refused bag {bag}: {e}; keeping plan {plan.digest()}", flush=True)
                    m["trainer_refused"] = str(e)
                results.append(m)
                if verbose:
                    _progress(k, cfg.iterations, m, m["wall_s"])
        finally:
            orch.close()
    summary = _summary(cfg, results, time.monotonic() - t_campaign, N_s * Ts, "graph")
    from .report import write_report
    write_report(folder, summary)
    return summary


def run_twin_campaign(cfg: CampaignConfig, verbose: bool = True, write: bool = True) -> dict:
    from flexjoint_control.baseline import PIDGains
    from flexjoint_control.controller_node import parse_scale
    from flexjoint_sim.params import load_single_joint_config

    from .twin import Twin, TwinSetup
    sim = load_single_joint_config()
    Ts = sim.Ts
    desired = desired_trajectory(Ts, cfg.samples)
    twin = Twin(TwinSetup(sim, parse_scale(cfg.nominal_scale), PIDGains(), cfg.feedforward))
    plan = Plan(desired.copy(), np.zeros_like(desired), ["joint1"], Ts)
    results, t0 = [], time.monotonic()
    for k in range(cfg.iterations):
        t_it = time.monotonic()
        rec = twin.run_iteration(k, cfg.base_seed + k, desired, plan.positions, plan.effort)
        m = iteration_metrics(rec)
        plan = train(rec, cfg.trainer)
        m["wall_s"] = time.monotonic() - t_it
        m["train_time_s"] = plan.info["train_time_s"]
        results.append(m)
        if verbose:
            _progress(k, cfg.iterations, m, m["wall_s"])
    summary = _summary(cfg, results, time.monotonic() - t0, desired.shape[0] * Ts, "twin")
    if write:
        from .report import write_report
        folder = _prepare_folder(cfg)
        write_report(folder, summary)
    return summary


def _summary(cfg, results, wall, sim_s, runner) -> dict:
    d = asdict(cfg)
    d["folder"] = str(cfg.folder)
    r0, rl = results[0].get("rms_truth"), results[-1].get("rms_truth")
    return {"runner": runner, "config": d, "iterations": results, "wall_s": wall,
            "simulated_s": sim_s * len(results), "real_time_ratio": sim_s * len(results) / wall,
            "rms_ratio_last_first": (rl / r0) if r0 else None,
            "load_encoder_resolution_rad": 2 * np.pi / 144000}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="campaign", description=__doc__.split("\n\n")[0])
    ap.add_argument("--name", default="demo")
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--bags-dir", default="bags")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--nominal-scale", default="", help="nominal-model factors, e.g. Jl=1.15,kj=0.85")
    ap.add_argument("--feedforward", default="exact", choices=["exact", "ch6"])
    ap.add_argument("--q-cutoff-hz", type=float, default=30.0)
    ap.add_argument("--signal", default="load_encoder", choices=sorted(SIGNALS))
    ap.add_argument("--domain-id", type=int, default=None)
    ap.add_argument("--timeout", type=float, default=120.0)
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--twin", action="store_true", help="run the in-process twin instead of the ROS graph")
    a = ap.parse_args(argv)
    cfg = CampaignConfig(a.name, a.iterations, a.bags_dir, a.seed, a.nominal_scale, a.feedforward,
                         TrainerConfig(learning_signal=a.signal, q=QFilterConfig(a.q_cutoff_hz)),
                         a.domain_id, a.timeout, a.overwrite)
    print(f"campaign '{cfg.name}': {cfg.iterations} iterations of RefILC(L) on the single-joint testbed "
          f"({'twin' if a.twin else 'ROS graph, lockstep'}) -> {cfg.folder}", flush=True)
    try:
        s = run_twin_campaign(cfg) if a.twin else run_graph_campaign(cfg)
    except (FileExistsError, FileNotFoundError, TimeoutError, RuntimeError) as e:
        print(f"campaign failed: {e}", file=sys.stderr)
        return 1
    print(f"done: RMS load error {s['iterations'][0]['rms_truth']:.3e} -> {s['iterations'][-1]['rms_truth']:.3e} rad "
          f"(x{s['rms_ratio_last_first']:.3f}), {s['real_time_ratio']:.2f}x real time; report: {cfg.folder / 'report.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
