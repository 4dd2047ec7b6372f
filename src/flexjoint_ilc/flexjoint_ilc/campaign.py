"""Learning campaign: N ILC iterations of the single-joint testbed on the ROS graph (or the twin).

For each iteration k (spec 06 §12.1 protocol): reset plant and estimator, publish the desired
trajectory, plan k and the iteration metadata (latched), wait until the controller armed the plan
and the recorder opened bags/<campaign>/iter_k, run the lockstep plant for N_s samples, wait for
the recorder to close the bag, then train plan k+1 from that bag alone. Writes report.md, a PNG
and summary.json into the campaign folder.

    campaign [--name demo] [--iterations 5] [--twin] [--nominal-scale Jl=1.15,kj=0.85] ...

An update whose error grew too much is rejected and the best plan runs again; an update that
diverges (errors rising from the best plan to the rejection, or rejected twice from the same best
plan) stops the campaign with exit code 3 and the best plan kept in best_plan.npz.
"""
from __future__ import annotations

import json
import math
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from flexjoint_sim import interfaces as ifc

from .bagio import BagError, read_iteration
from .cli import campaign_parser
from .evaluation import EVAL_STREAMS, iteration_metrics
from .laws import QFilterConfig
from .trainer import Plan, TrainerConfig, train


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
    disturbances: bool = False          # spec 06 §8.1: d_fm = 0.2 sin(2π(t-3)), one-sided load spring
    force: bool = False                 # run even if a beta peak is >= 1 (spec 06 §6)
    refused_retries: int = 2            # re-runs of an iteration whose record is refused (graph only)
    # plant wall-time wait for a command: long, so that a loaded machine stalls rather than steps on
    # with the safe torque (an iteration where that happened is refused, see lockstep_problems)
    lockstep_timeout_s: float = 10.0
    # the lockstep plant stays within this many samples of what the recorder has recorded (a killed
    # recorder loses at most about this many); None: the plant's default, 0: off
    recorder_window: int | None = None
    # rounding probe (reproduce_ch8): the initial plan scaled by (1 + n eps), a last-bit change like
    # another CPU's or BLAS's rounding; 0 in normal use
    plan_perturbation_ulps: int = 0
    # parameters of the estimator beside the loop (estimator_node / the twin's core) over its
    # defaults, e.g. {"deflection_model": "gauss_markov"}; empty in make demo
    estimator_params: dict = field(default_factory=dict)

    def plant_overrides(self) -> dict:
        if not self.disturbances:
            return {}
        return {"disturbances": {"dfm_amplitude": 0.2, "spring_enabled": True}}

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

    from flexjoint_sim.model.lti import centred_derivative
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
            level = int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level)
            vals["_level"], vals["_message"] = level, st.message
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

    # our graph: these nodes and, on the loop's topics, exactly one publisher each
    OWN_NODES = {"/campaign", "/plant", "/controller", "/estimator", "/recorder"}
    SOLE_PUBLISHERS = (ifc.COMMAND, ifc.JOINT_STATES, ifc.LOAD_ENCODER, ifc.PLAN, ifc.DESIRED, ifc.ITERATION_META)

    def foreign(self) -> list[str]:
        """Nodes and extra publishers on the campaign's domain that are not the campaign's graph: a
        second graph there would answer our samples (seen: 'effort_command: 4000 of 4001')."""
        n = self.node
        out = sorted({f"{ns.rstrip('/')}/{name}" for name, ns in n.get_node_names_and_namespaces()} - self.OWN_NODES)
        out += [f"{n.count_publishers(t)} publishers on {t}" for t in self.SOLE_PUBLISHERS if n.count_publishers(t) > 1]
        return out

    def check_isolation(self, domain_id) -> None:
        bad = self.foreign()
        if bad:
            raise RuntimeError(f"foreign ROS nodes on this campaign's domain {domain_id}: {', '.join(bad)}; "
                               f"another graph shares the domain: stop it or choose another --domain-id")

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
        NodeSpec("flexjoint_sim", "plant_node", {"mode": cfg.plant_mode, "noise_seed": cfg.base_seed, "run_steps": N_s,
                                                 "lockstep_timeout_s": float(cfg.lockstep_timeout_s),
                                                 **({} if cfg.recorder_window is None
                                                    else {"recorder_window": int(cfg.recorder_window)}),
                                                 "config_overrides": json.dumps(cfg.plant_overrides())}),
        NodeSpec("flexjoint_control", "controller_node", {**sim_time, "feedforward": cfg.feedforward,
                                                          "nominal_scale": cfg.nominal_scale}),
        NodeSpec("flexjoint_estimation", "estimator_node", dict(sim_time, **cfg.estimator_params)),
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


def check_convergence(cfg: CampaignConfig) -> dict:
    """beta_r / beta_u peaks (spec 06 §6) of the configured stages for the nominal vs the YAML model."""
    from .convergence import compute
    from .trainer import SETTINGS
    b = compute(cfg.nominal_scale, cfg.trainer.q, cfg.trainer.gains)
    ref, trq = SETTINGS[cfg.trainer.setting]
    used = {}
    if ref:
        used[f"beta_r_{ref}"] = b["peaks"][f"beta_r_{ref}"]
    if trq in ("Plu", "Pmu"):
        side = "L" if trq == "Plu" else "M"
        used[f"beta_u_{side}"] = b["peaks"][f"beta_u_{side}"]
    return used


class IterationRefused(BagError):
    """The graph's record of an iteration is not what the plant did (a sample missing, or a command
    that came after the lockstep timeout, so the plant applied the safe torque instead): the
    iteration is not learned from; the campaign runs the same plan again."""


def lockstep_problems(rec) -> str:
    """'' if every torque the plant applied is the command the bag holds for that sample.

    joint_states.effort at sample j+1 is the torque applied over period j; the bag's command for
    sample j must equal it, or be its unsaturated value (same sign, larger magnitude). A lockstep
    timeout shows as an applied 0 where the late command is recorded."""
    try:
        effort, command = rec.streams[ifc.JOINT_STATES]["effort"], rec.streams[ifc.COMMAND]["effort"]
    except KeyError:
        return f"{ifc.JOINT_STATES}.effort or {ifc.COMMAND}.effort missing: the applied torques cannot be checked"
    return applied_torque_problems(effort, command)


def applied_torque_problems(effort: np.ndarray, command: np.ndarray) -> str:
    """lockstep_problems on the arrays: effort = joint_states.effort, command = effort_command.effort (N_s, n)."""
    applied, cmd = effort[1:], command[:-1]
    if applied.shape != cmd.shape:
        return f"applied torques {applied.shape} and commands {cmd.shape} differ in shape"
    saturated = (np.abs(applied) < np.abs(cmd)) & (np.sign(applied) == np.sign(cmd))
    bad = np.flatnonzero(np.any((applied != cmd) & ~saturated, axis=1))
    if bad.size == 0:
        return ""
    j = int(bad[0])
    return (f"the plant applied another torque than the recorded command at {bad.size} samples (first j={j}: "
            f"applied {applied[j].tolist()}, recorded {cmd[j].tolist()} N·m): a command arrived after the "
            f"lockstep timeout and the plant stepped on with the safe torque; not learned from")


class GraphRunner:
    """Runs iterations on the ROS graph; each iteration is recorded to a bag and read back."""

    name = "graph"
    NODES = ("plant", "controller", "estimator", "recorder")     # awaited on diagnostics; estimator reset if present

    def __init__(self, cfg: CampaignConfig, folder: Path, N_s: int, Ts: float, verbose: bool = True, nodes=None):
        """nodes: the graph's NodeSpecs (default graph_nodes(cfg, N_s), the single joint's)."""
        from .launch import Graph, private_domain
        self.cfg, self.folder, self.N_s, self.Ts = cfg, folder, N_s, Ts
        self.logs = folder / "logs"
        # a private domain unless one is given: another graph on the host never sees our samples
        self.domain = cfg.domain_id if cfg.domain_id is not None else private_domain()
        if verbose:
            print(f"ROS domain {self.domain} ({'--domain-id' if cfg.domain_id is not None else 'private, free'}); "
                  f"node logs in {self.logs}/", flush=True)
        self.graph = Graph(graph_nodes(cfg, N_s) if nodes is None else nodes, self.logs, self.domain).start()
        try:
            self.orch = Orchestrator(cfg.timeout_s, self.domain)
            st = self.orch.status
            self.orch.spin_until(lambda: all(f"/{n}" in st for n in self.NODES),
                                 "all nodes to report on diagnostics", graph=self.graph)
        except BaseException as e:
            self.graph.stop()
            if isinstance(e, (TimeoutError, RuntimeError)):
                raise type(e)(f"{e}; node logs in {self.logs}/") from e
            raise

    def run_iteration(self, k: int, desired, plan, meta: dict):
        try:
            return self._run_iteration(k, desired, plan, meta)
        except (TimeoutError, RuntimeError) as e:
            probs = "; ".join(self.orch.problems[-5:]) or "none"
            raise type(e)(f"iteration {k} failed: {e}; last diagnostics problems: {probs}; "
                          f"node logs in {self.logs}/") from e

    def _run_iteration(self, k: int, desired, plan, meta: dict):
        orch, g, st, N_s, Ts = self.orch, self.graph, self.orch.status, self.N_s, self.Ts
        orch.check_isolation(self.domain)
        self._timeouts_before = self._lockstep_timeouts()
        resp = orch.call(orch.cli_reset, orch.Trigger.Request(), "plant/reset", g)
        t0 = json.loads(resp.message)["t_ns"]
        meta = dict(meta, plant_seed=json.loads(resp.message)["seed"])   # the seed the plant really used
        if "estimator" in self.NODES:
            orch.call(orch.cli_est_reset, orch.Trigger.Request(), "estimator/reset", g)
        bag = self.folder / f"iter_{k:03d}"
        meta = dict(meta, t0_ns=t0, bag_path=str(bag.resolve()))
        names = meta["joint_names"]
        orch.pub_desired.publish(joint_trajectory_msg(desired, None, names, Ts, t0))
        orch.pub_plan.publish(joint_trajectory_msg(plan.positions, plan.effort, names, Ts, t0))
        orch.pub_meta.publish(orch.String(data=json.dumps(meta)))
        orch.spin_until(lambda: st.get("/controller", {}).get("plan_t0_ns") == str(t0)
                        and st["/controller"].get("plan_points") == str(N_s), "controller to arm plan", graph=g)
        orch.spin_until(lambda: st.get("/recorder", {}).get("state") == "recording"
                        and st["/recorder"].get("iteration_k") == str(k)
                        and st["/recorder"].get("unmatched") == "", "recorder to open the bag and match every stream",
                        graph=g)
        self._recorder_opened(k)
        orch.check_isolation(self.domain)
        orch.call(orch.cli_run, orch.SetBool.Request(data=True), "plant/run", g)
        orch.spin_until(lambda: st.get("/recorder", {}).get("state") == "closed"
                        and st["/recorder"].get("iteration_k") == str(k), f"iteration {k} bag to close", graph=g)
        orch.check_isolation(self.domain)
        return bag

    def _recorder_opened(self, k: int) -> None:
        """Hook after the recorder opened iteration k's bag, before plant/run (the arm settles discovery)."""

    def _lockstep_timeouts(self) -> int:
        """The plant's lockstep-timeout count as its last diagnostics reported it."""
        try:
            return int(self.orch.status.get("/plant", {}).get("count.lockstep_timeout", 0))
        except ValueError:
            return 0

    def read(self, bag, streams):
        try:
            rec = self._read_record(bag, streams)
        except BagError as e:
            # a stalled controller answers only the newest state when it resumes (fresh states
            # only), so its missed commands show as a gap: name the plant's timeouts as the cause
            n = self._lockstep_timeouts() - getattr(self, "_timeouts_before", 0)
            why = (f"; the plant reported {n} lockstep timeout(s) in this iteration (a node stalled past "
                   f"lockstep_timeout_s)") if n > 0 else ""
            raise IterationRefused(f"{e}{why}; node logs in {self.logs}/") from e
        bad = self._lockstep_problems(rec)
        if bad:
            raise IterationRefused(f"{bag}: {bad}; node logs in {self.logs}/")
        return rec

    def _read_record(self, bag, streams):
        return read_iteration(bag, streams=tuple(set(streams) | {ifc.JOINT_STATES, ifc.COMMAND}))

    def _lockstep_problems(self, rec) -> str:
        return lockstep_problems(rec)

    def close(self):
        try:
            self.orch.close()
        finally:
            self.graph.stop()


class TwinRunner:
    """The same iterations in one Python loop (flexjoint_ilc.twin), records kept in memory."""

    name = "twin"

    def __init__(self, cfg: CampaignConfig):
        from flexjoint_control.baseline import PIDGains
        from flexjoint_sim.model.nominal import parse_scale
        from flexjoint_sim.params import load_single_joint_config

        from .twin import Twin, TwinSetup
        sim = load_single_joint_config(None, cfg.plant_overrides() or None)
        self.twin = Twin(TwinSetup(sim, parse_scale(cfg.nominal_scale), PIDGains(), cfg.feedforward, cfg.nominal_scale,
                                   estimator_params=dict(cfg.estimator_params)))
        self.cfg = cfg

    def run_iteration(self, k, desired, plan, meta):
        return self.twin.run_iteration(k, self.cfg.base_seed + k, desired, plan.positions, plan.effort, 0, meta)

    def read(self, rec, streams):
        return rec

    def close(self):
        pass


def run_refusing(run, k: int, desired, plan, meta: dict, streams, retries: int, refusals: list):
    """Run iteration k and read its record back; a refused record (IterationRefused) is never learned
    from: the same plan runs again (up to `retries` times), the refused bag kept beside for inspection."""
    for attempt in range(retries + 1):
        bag = run.run_iteration(k, desired, plan, meta)
        try:
            return run.read(bag, streams)
        except IterationRefused as e:
            kept = bag.with_name(f"{bag.name}.refused{attempt + 1}")
            bag.rename(kept)
            print(f"iteration {k} REFUSED (attempt {attempt + 1}, bag kept as {kept}): {e}", flush=True)
            refusals.append({"k": k, "attempt": attempt + 1, "reason": str(e), "bag": str(kept)})
            if attempt == retries:
                raise RuntimeError(f"iteration {k} refused {attempt + 1} times, last: {e}") from e


def run_campaign(cfg: CampaignConfig, runner: str = "graph", verbose: bool = True, write: bool = True) -> dict:
    """N iterations: run k, evaluate it, train plan k+1 from its record alone (spec 06 §12)."""
    from flexjoint_sim.params import load_single_joint_config

    from .trainer import UpdateRejected, trainer_streams
    betas = check_convergence(cfg)
    bad = {k: v for k, v in betas.items() if v >= 1.0}
    if bad and not cfg.force:
        raise ValueError(f"convergence check failed for {cfg.trainer.setting} with nominal scale "
                         f"'{cfg.nominal_scale}': {', '.join(f'{k} = {v:.3f}' for k, v in bad.items())} >= 1 "
                         f"(spec 06 §6); lower the Q cut-off, fix the nominal model or pass --force")
    Ts = load_single_joint_config().Ts
    desired = desired_trajectory(Ts, cfg.samples)
    N_s = desired.shape[0]
    folder = _prepare_folder(cfg) if (write or runner == "graph") else cfg.folder
    plan0 = desired * (1.0 + cfg.plan_perturbation_ulps * np.finfo(float).eps)
    plan = Plan(plan0, np.zeros_like(desired), ["joint1"], Ts, {"source": "desired trajectory"})
    best = (math.inf, plan)
    since_best: list[float] = []          # learning-error RMS of the iterations after the best one
    rollbacks: dict[str, int] = {}        # best plan digest -> rejections that fell back to it
    stopped = ""
    results, refusals, t_campaign = [], [], time.monotonic()
    run = GraphRunner(cfg, folder, N_s, Ts, verbose) if runner == "graph" else TwinRunner(cfg)
    streams = tuple(set(EVAL_STREAMS) | set(trainer_streams(cfg.trainer)))
    try:
        for k in range(cfg.iterations):
            t_it = time.monotonic()
            meta = {"schema_version": 1, "campaign": cfg.name, "iteration_k": k, "k_convention": "ch9_starts_at_0",
                    "Ts": Ts, "N_s": N_s, "joint_names": ["joint1"], "robot": "single_joint",
                    "setting_id": cfg.trainer.setting, "trajectory_id": "spec06_8.2_default",
                    "nominal_scale": cfg.nominal_scale, "feedforward": cfg.feedforward,
                    "disturbances": cfg.plant_overrides(), "plant_seed": cfg.base_seed + k,
                    "trainer": cfg.trainer.to_dict(), "learner_state": plan.learner_state,
                    "plan_digest": plan.digest(), "plan_parent": plan.info.get("parent_bag", "")}
            rec = run_refusing(run, k, desired, plan, meta, streams, cfg.refused_retries, refusals)
            m = iteration_metrics(rec)
            try:
                nxt = train(rec, cfg.trainer)
                for key in ("gamma_r", "gamma_u", "e_p_max", "ep2", "ep_settled", "train_time_s"):
                    if key in nxt.info:
                        m[key] = nxt.info[key]
                if runner == "graph":
                    nxt.save(folder / f"plan_{k + 1:03d}.npz")
                    nxt.save_bag(folder / f"plan_{k + 1:03d}")      # the same plan as a JointTrajectory bag
                best, since_best = track_best(best, since_best, nxt.info["e_rms"], plan)
                plan = nxt
            except UpdateRejected as e:
                m["trainer_refused"] = str(e)
                stopped = _divergence(best, since_best, rollbacks, k)
                if stopped:
                    print(f"iteration {k}: {e}; {stopped}", flush=True)
                else:
                    print(f"iteration {k}: {e}; reusing the best plan ({best[1].digest()})", flush=True)
                plan, since_best = best[1], []
            except BagError as e:                  # data refused: not learned from, the best plan runs again
                print(f"iteration {k}: {e}; reusing the best plan ({best[1].digest()})", flush=True)
                m["trainer_refused"] = str(e)
                plan = best[1]
            m["wall_s"] = time.monotonic() - t_it
            results.append(m)
            if verbose:
                _progress(k, cfg.iterations, m, m["wall_s"])
            if stopped:
                m["stopped"] = stopped
                break
    finally:
        run.close()
    summary = _summary(cfg, results, time.monotonic() - t_campaign, N_s * Ts, run.name)
    summary["beta_peaks"] = betas
    summary["best_plan"] = {"digest": best[1].digest(), "e_rms": best[0] if math.isfinite(best[0]) else None}
    if stopped:
        summary["stopped"] = stopped
        if write or runner == "graph":
            best[1].save(folder / "best_plan.npz")
            summary["best_plan"]["file"] = str(folder / "best_plan.npz")
    summary["refused_iterations"] = refusals
    if runner == "graph":
        summary["ros_domain_id"] = run.domain
    if write:
        from .report import write_report
        write_report(folder, summary)
    return summary


def track_best(best: tuple, since_best: list, e_rms: float, plan) -> tuple:
    """(best, since_best) after an accepted update whose parent `plan` ran with learning error e_rms."""
    if e_rms < best[0]:
        return (e_rms, plan), []
    return best, since_best + [e_rms]


DIVERGENCE_RISE = 1.01        # "rising" = each iteration's error above the previous by more than 1 %


def _divergence(best, since_best: list, rollbacks: dict, k: int) -> str:
    """Decide after a rejected update (error > reject factor x best) whether to fall back to the
    best plan once more or to stop (issue 11 item 3): falling back repeats the very update that
    diverged, so a run of rising errors from the best plan to the rejection, or a second
    rejection back to the same best plan, stops the campaign. A lone bad iteration right after
    the best one (a disturbance) gets one retry. Returns the reason to stop, or ''."""
    d = best[1].digest()
    rollbacks[d] = rollbacks.get(d, 0) + 1
    chain = [best[0]] + since_best
    rising = len(chain) >= 2 and all(b > a * DIVERGENCE_RISE for a, b in zip(chain, chain[1:]))
    if rising:
        return (f"the learning error rose in each of the {len(since_best)} iterations after the best plan "
                f"({best[0]:.3e} rad) up to the rejection at k={k}: the update diverges; falling back would repeat "
                f"it, so the campaign stops with the best plan ({d}) kept")
    if rollbacks[d] >= 2:
        return (f"the update from the best plan ({d}, {best[0]:.3e} rad) was rejected {rollbacks[d]} times, the "
                f"last at k={k}: it diverges; the campaign stops with the best plan kept")
    return ""


def run_graph_campaign(cfg: CampaignConfig, verbose: bool = True) -> dict:
    return run_campaign(cfg, "graph", verbose)


def run_twin_campaign(cfg: CampaignConfig, verbose: bool = True, write: bool = True) -> dict:
    return run_campaign(cfg, "twin", verbose, write)


def _summary(cfg, results, wall, sim_s, runner) -> dict:
    d = asdict(cfg)
    d["folder"] = str(cfg.folder)
    r0, rl = results[0].get("rms_truth"), results[-1].get("rms_truth")
    return {"runner": runner, "config": d, "iterations": results, "wall_s": wall,
            "simulated_s": sim_s * len(results), "real_time_ratio": sim_s * len(results) / wall,
            "rms_ratio_last_first": (rl / r0) if r0 else None,
            "load_encoder_resolution_rad": 2 * np.pi / 144000}


def main(argv=None) -> int:
    ap = campaign_parser()
    a = ap.parse_args(argv)
    if a.robot == "fanuc_m16ib":
        from .arm.campaign import arm_main
        return arm_main(a)
    if a.signal == "truth":
        print("campaign: --signal truth exists for the arm's RB-B comparison only", file=sys.stderr)
        return 1
    if a.stage_a_friction != "coulomb":
        print("campaign: --stage-a-friction is the arm estimator's (--robot fanuc_m16ib); the single joint's "
              "learning signal is its load encoder or KKF", file=sys.stderr)
        return 1
    tr = TrainerConfig(setting=a.setting, learning_signal=a.signal or "load_encoder", q=QFilterConfig(a.q_cutoff_hz),
                       reject_growth_factor=math.inf if a.no_reject else 2.0, gain_law=a.gain_law)
    cfg = CampaignConfig(a.name, a.iterations, a.bags_dir, a.seed, a.nominal_scale, a.feedforward, tr,
                         a.domain_id, a.timeout, a.overwrite, disturbances=a.disturbances, force=a.force)
    print(f"campaign '{cfg.name}': {cfg.iterations} iterations of {tr.setting} on the single-joint testbed "
          f"({'twin' if a.twin else 'ROS graph, lockstep'}) -> {cfg.folder}", flush=True)
    try:
        s = run_twin_campaign(cfg) if a.twin else run_graph_campaign(cfg)
    except (FileExistsError, FileNotFoundError, TimeoutError, RuntimeError, ValueError) as e:
        print(f"campaign failed: {e}", file=sys.stderr)
        return 1
    if s.get("stopped"):
        where = s["best_plan"].get("file", "")
        print(f"campaign stopped after {len(s['iterations'])} iterations: {s['stopped']}"
              + (f"; best plan: {where}" if where else ""), file=sys.stderr)
        return 3
    print(f"done: RMS load error {s['iterations'][0]['rms_truth']:.3e} -> {s['iterations'][-1]['rms_truth']:.3e} rad "
          f"(x{s['rms_ratio_last_first']:.3f}), {s['real_time_ratio']:.2f}x real time; "
          f"report: {cfg.folder / 'report.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
