"""Learning campaign on the 6-DOF arm (seed §9.4; spec 06 §9, §12): N iterations of one setting.

    campaign --robot fanuc_m16ib --path ch5_square --setting 'RefILC(L)+TrqILC(L)' [--twin]
             [--domain-id D] [--iterations 10] [--seed 0] [--signal estimate|truth] [--nominal-scale Jl=1.1]

For each iteration k (the CLI writes one MCAP bag per iteration, bags/<name>/iter_k, and trains
plan k+1 from that bag as read back; the experiment keeps the records in memory): the plant
starts from the same state (at rest on the path's first posture, springs pre-deflected by
gravity), noise seeded base_seed + k (spec 06 §12.1); the record of k is
evaluated (TCP RMS, IMU acceleration RMS, evaluation only) and plan k+1 is trained from record k
alone (arm.trainer). Plan k = 0 is the (9.4)-(9.5) initialisation, identical for every setting.
Before the first run the per-joint beta check (arm.convergence) must pass for the stages the
setting runs (--force overrides). Safety as on the single joint: a rejected update falls back to
the best plan; a diverging one stops the campaign (exit 3) with the best plan kept.

Without --twin each iteration runs on the ROS graph (ArmGraphRunner, the single joint's
campaign.GraphRunner with the arm's nodes): plant_node (robot:=fanuc_m16ib, lockstep, noise seed
base_seed + k, the path's first posture), controller_node (robot:=fanuc_m16ib) and recorder_node
on a private probed ROS domain (--domain-id to choose); the recorder's bag is read back
(bagio.read_arm_iteration) and plan k+1 is trained from it alone. A record with a missing sample
or a torque the plant applied other than the recorded command is refused, never learned from, and
the same plan runs again (campaign.run_refusing). The ground truth in the bag (load angles, TCP)
is read for the evaluation only. The graph equals the twin to the bit, iteration by iteration
(test/graph/test_arm_campaign_graph.py).
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..bagio import BagError
from ..campaign import GraphRunner, _divergence, track_best
from ..trainer import UpdateRejected
from .convergence import arm_beta, inertia_sets, refusals
from .record import iteration_metrics, task_reference
from .trainer import ArmTrainerConfig, initial_plan, train_arm
from .twin import ArmTwin, ArmTwinSetup

# named task paths: the seed's square (5 s) and the 2 s compressed square of test_fanuc_graph (tests)
ARM_PATHS = {"ch5_square": {}, "ch5_square_2s": {"starts": (0.2, 0.65, 1.1, 1.55), "t_end": 1.999}}


@dataclass
class ArmCampaignConfig:
    name: str = "arm"
    path: str = "ch5_square"
    iterations: int = 10
    base_seed: int = 0
    nominal_scale: str = ""
    trainer: ArmTrainerConfig = field(default_factory=ArmTrainerConfig)
    force: bool = False
    bags_dir: str = "bags"
    write_bags: bool = False          # one MCAP bag per iteration; plan k+1 is then trained from bag k as read back
    # graph runner only (as the single joint's CampaignConfig)
    domain_id: int | None = None      # None: a free private domain, probed
    timeout_s: float = 300.0          # liveness bound of each wait on the graph
    lockstep_timeout_s: float = 10.0  # plant waits this long for a command (long: a loaded machine stalls)
    refused_retries: int = 2          # re-runs of an iteration whose record is refused
    # rounding probe (arm.rounding, as reproduce_ch8's): plan 0 scaled by (1 + n eps), a last-bit
    # change like another CPU's or BLAS's rounding; 0 in normal use
    plan_perturbation_ulps: int = 0
    # the simulated arm's YAML overrides (the true robot, not the learner's nominal model), twin only:
    # e.g. {"drive": {"load_friction_velocity": "load"}}, the spec's passive load friction (docs/ilc_arm.md)
    plant_overrides: dict = field(default_factory=dict)

    @property
    def folder(self) -> Path:
        return Path(self.bags_dir) / self.name


@lru_cache(maxsize=4)
def task(path_name: str):
    """(arm plan of the named path, initial plan (9.4)-(9.5), TaskReference, kinematics), cached:
    every setting and seed starts from the same plan 0."""
    from flexjoint_control.nominal import nominal_for_robot
    from flexjoint_estimation.arm.model import ArmKinematics
    from flexjoint_sim import cartesian as C
    from flexjoint_sim import fanuc
    if path_name not in ARM_PATHS:
        raise ValueError(f"unknown arm path {path_name!r}; choose from {sorted(ARM_PATHS)}")
    cfg = fanuc.load_config()
    robot = fanuc.FanucRobot(cfg)
    path = C.ch5_square(**ARM_PATHS[path_name])
    ap = C.arm_plan(path, cfg, robot, feedforward="rnea", friction=True)
    nom = nominal_for_robot("fanuc_m16ib").nominal
    plan0 = initial_plan(ap, nom, cfg, robot, ap.Ts, ArmTrainerConfig().q_filters(nom))    # the default Q_i
    kin = ArmKinematics(cfg, robot=robot)
    ref = task_reference(kin, ap.q, ap.dq, ap.ddq, path.p, ap.Ts)
    return ap, plan0, ref, kin, robot, cfg


def check_convergence(cfg: ArmCampaignConfig) -> dict:
    """Per-joint beta peaks for the setting's stages over the task postures (and the workspace, reported)."""
    from flexjoint_control.nominal import nominal_for_robot
    from flexjoint_sim.model.nominal import parse_scale
    ap, _, _, _, robot, fcfg = task(cfg.path)
    rn = nominal_for_robot("fanuc_m16ib", None, parse_scale(cfg.nominal_scale))
    true = nominal_for_robot("fanuc_m16ib").nominal
    qs = cfg.trainer.q_filters(rn.nominal)
    sets = inertia_sets(robot, ap.q, fcfg.limits.q_min, fcfg.limits.q_max)
    # the true joint models (YAML) with each posture's inertia, against the learner's nominal model
    return arm_beta(rn.nominal, rn.gains, qs, ap.Ts, sets, true=true)


class ArmGraphRunner(GraphRunner):
    """The single joint's GraphRunner with the arm's graph: plant, controller, recorder (no
    load-side estimator node: the arm learns from the ch. 5 offline estimate in the trainer)."""

    NODES = ("plant", "controller", "recorder")

    def __init__(self, cfg: ArmCampaignConfig, q0, N_s: int, Ts: float, verbose: bool = True):
        from ..campaign import CampaignConfig
        from ..launch import NodeSpec
        nodes = [
            NodeSpec("flexjoint_sim", "plant_node", {"robot": "fanuc_m16ib", "mode": "lockstep",
                                                     "noise_seed": cfg.base_seed, "run_steps": N_s,
                                                     "initial_positions": [float(x) for x in q0],
                                                     "lockstep_timeout_s": float(cfg.lockstep_timeout_s)}),
            NodeSpec("flexjoint_control", "controller_node", {"robot": "fanuc_m16ib", "use_sim_time": True,
                                                              "nominal_scale": cfg.nominal_scale}),
            NodeSpec("flexjoint_ilc", "recorder_node", {"use_sim_time": True}),
        ]
        base = CampaignConfig(cfg.name, cfg.iterations, cfg.bags_dir, cfg.base_seed, cfg.nominal_scale,
                              domain_id=cfg.domain_id, timeout_s=cfg.timeout_s)
        super().__init__(base, cfg.folder, N_s, Ts, verbose, nodes=nodes)
        self._settled = False

    def _recorder_opened(self, k: int) -> None:
        # the recorder subscribes to the arm's extra streams (ee/imu, TCP truth ...) when it opens the
        # first bag; its side matching is no proof that the plant matched it, and a volatile sample
        # sent before that is lost: wait until this node sees those subscribers, then a margin
        if self._settled:
            return
        from flexjoint_sim import interfaces as ifc

        from ..armrun import settle_discovery
        n = self.orch.node
        self.orch.spin_until(lambda: all(n.count_subscribers(t) >= 1 for t in ifc.ARM_EXTRA_TOPICS),
                             "recorder's subscriptions to the arm's streams", graph=self.graph)
        settle_discovery(self.orch, self.graph, margin_s=0.5)
        self._settled = True

    def _read_record(self, bag, streams):
        from .bagio import read_arm_iteration, read_arm_truth
        rec = read_arm_iteration(bag)
        return replace(rec, truth=read_arm_truth(bag, rec.meta))       # truth: evaluation only (see train)

    def _lockstep_problems(self, rec) -> str:
        from ..campaign import applied_torque_problems
        return applied_torque_problems(rec.sensors.tau_m, rec.command)


def _arm_meta(cfg: ArmCampaignConfig, twin) -> dict:
    from flexjoint_sim import interfaces as ifc
    return {"schema_version": 1, "Ts": twin.Ts, "joint_names": twin.joint_names, "robot": "fanuc_m16ib",
            "nominal_scale": cfg.nominal_scale, "sample_topics": list(ifc.ARM_SAMPLE_TOPICS),
            "extra_topics": dict(ifc.ARM_EXTRA_TOPICS)}


def run_arm_campaign(cfg: ArmCampaignConfig, verbose: bool = True, keep_signals: bool = False,
                     runner: str = "twin") -> dict:
    """N iterations on the twin (runner='twin') or the ROS graph ('graph'); returns the summary
    (per-iteration metrics, gains, refusals)."""
    from flexjoint_sim.model.nominal import parse_scale

    from ..campaign import run_refusing
    if runner not in ("twin", "graph"):
        raise ValueError(f"runner {runner!r}: 'twin' or 'graph'")
    if runner == "graph" and cfg.trainer.learning_signal == "truth":
        raise ValueError("learning_signal 'truth' (RB-B) runs on the twin only: the graph's ground_truth/joint_states "
                         "carries no load acceleration ddq_l; pass --twin")
    if runner == "graph" and cfg.plant_overrides:
        raise ValueError("plant_overrides change the twin's simulated arm; the graph's plant_node reads its own "
                         "parameters: run with the twin")
    beta = check_convergence(cfg)
    bad = refusals(beta, cfg.trainer.setting, "path")
    if bad and not cfg.force:
        raise ValueError(f"convergence check failed for {cfg.trainer.setting}: {', '.join(bad)} >= 1 "
                         "(spec 06 §6, §9.2); lower that joint's Q cut-off, fix the nominal model or pass --force")
    ap, plan0, ref, kin, _, _ = task(cfg.path)
    twin = ArmTwin(ArmTwinSetup(config_overrides=dict(cfg.plant_overrides),
                                nominal_scale=parse_scale(cfg.nominal_scale), nominal_scale_text=cfg.nominal_scale))
    desired = ap.q
    graph = ArmGraphRunner(cfg, desired[0], desired.shape[0], twin.Ts, verbose) if runner == "graph" else None
    refused: list = []
    plan = plan0
    if cfg.plan_perturbation_ulps:
        f = 1.0 + cfg.plan_perturbation_ulps * np.finfo(float).eps
        plan = replace(plan0, positions=plan0.positions * f, effort=plan0.effort * f, info=dict(plan0.info))
    best = (math.inf, plan)
    since_best: list = []
    rollbacks: dict = {}
    stopped = ""
    results, signals = [], []
    t_campaign = time.monotonic()
    try:
        for k in range(cfg.iterations):
            t_it = time.monotonic()
            meta = {"campaign": cfg.name, "setting_id": cfg.trainer.setting, "trajectory_id": cfg.path,
                    "k_convention": "ch9_starts_at_0", "trainer": cfg.trainer.to_dict()}
            if graph is None:
                rec = twin.run_iteration(k, cfg.base_seed + k, desired, plan, meta)
            else:
                meta.update(_arm_meta(cfg, twin), iteration_k=k, N_s=desired.shape[0],
                            plant_seed=cfg.base_seed + k, learner_state=plan.learner_state,
                            plan_digest=plan.digest(), source="graph")
                rec = run_refusing(graph, k, desired, plan, meta, (), cfg.refused_retries, refused)
            m = _iteration(cfg, k, rec, ref, kin, graph is not None)
            if keep_signals:
                signals.append({"k": k, "e_tcp": m.pop("_e_tcp"), "e_imu": m.pop("_e_imu")})
            else:
                m.pop("_e_tcp"), m.pop("_e_imu")
            rec = m.pop("_rec")
            m["plan_digest"] = plan.digest()
            try:
                nxt = train_arm(rec, cfg.trainer)
                for key in ("gamma_r", "gamma_u", "e_rms", "e_rms_joint", "ep2", "ep_settled", "train_time_s",
                            "estimate_s", "clipped_samples"):
                    if key in nxt.info:
                        m[key] = nxt.info[key]
                if graph is not None:
                    nxt.save(cfg.folder / f"plan_{k + 1:03d}.npz")
                best, since_best = track_best(best, since_best, nxt.info["e_rms"], plan)
                plan = nxt
            except UpdateRejected as e:
                m["trainer_refused"] = str(e)
                stopped = _divergence(best, since_best, rollbacks, k)
                if verbose:
                    print(f"iteration {k}: {e}; {stopped or 'reusing the best plan'}", flush=True)
                plan, since_best = best[1], []
            except BagError as e:
                m["trainer_refused"] = str(e)
                if verbose:
                    print(f"iteration {k}: {e}; reusing the best plan", flush=True)
                plan = best[1]
            m["wall_s"] = time.monotonic() - t_it
            results.append(m)
            if verbose:
                print(f"[{cfg.trainer.setting} seed {cfg.base_seed}] k={k}: TCP RMS {m['tcp_rms'] * 1e3:.3f} mm, "
                      f"IMU RMS {m['imu_rms']:.3f} m/s^2, gamma_r {_g(m.get('gamma_r'))}, gamma_u "
                      f"{_g(m.get('gamma_u'))} ({m['wall_s']:.1f} s)", flush=True)
            if stopped:
                m["stopped"] = stopped
                break
    finally:
        if graph is not None:
            graph.close()
    out = {"config": asdict(cfg), "iterations": results, "wall_s": time.monotonic() - t_campaign,
           "beta": beta, "best_e_rms": best[0] if math.isfinite(best[0]) else None, "stopped": stopped,
           "learning_signal": cfg.trainer.learning_signal, "runner": runner,
           "best_plan_digest": best[1].digest()}
    if graph is not None:
        out["ros_domain_id"] = graph.domain
        out["refused_iterations"] = refused
        if stopped:
            best[1].save(cfg.folder / "best_plan.npz")
    if keep_signals:
        out["signals"] = signals
    return out


def _iteration(cfg: ArmCampaignConfig, k: int, rec, ref, kin, on_graph: bool) -> dict:
    """Metrics of iteration k (evaluation: the truth) and, under '_rec', the record the trainer
    learns from: the bag as read back (graph, or the twin with write_bags), truth only for RB-B."""
    m = iteration_metrics(rec, ref, kin)
    if on_graph:
        m["bag"] = rec.path
        m["_rec"] = replace(rec, truth={})          # the robot's part of the bag only
        m["record_hash"] = rec.content_hash()
        return m
    if cfg.write_bags:
        from .bagio import read_arm_iteration, write_arm_bag
        bag = write_arm_bag(rec, cfg.folder / f"iter_{k:03d}")
        truth = rec.truth if cfg.trainer.learning_signal == "truth" else {}   # RB-B: the twin's, labelled
        rec = replace(read_arm_iteration(bag), truth=truth)
        m["bag"] = str(bag)
    else:
        from .bagio import as_recorded
        rec = as_recorded(rec)                      # what the bag would carry back, to the bit
    m["_rec"] = rec
    m["record_hash"] = rec.content_hash()           # of what the trainer learns from
    m["q_m_digest"] = _digest(rec.sensors.q_m)      # the motor encoders alone (arm.rounding: first flip)
    return m


def _digest(a) -> str:
    import hashlib
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]


def _g(v):
    return "–" if v is None else "/".join(f"{x:.2f}" for x in v)


def arm_main(a) -> int:
    """`campaign --robot fanuc_m16ib ...` (called from flexjoint_ilc.campaign.main)."""
    import json
    import sys
    if a.signal not in (None, "estimate", "truth"):
        print(f"campaign: the arm learns from 'estimate' (default) or 'truth' (RB-B), not {a.signal!r}",
              file=sys.stderr)
        return 1
    try:
        tr = ArmTrainerConfig(setting=a.setting, learning_signal=a.signal or "estimate",
                              reject_growth_factor=math.inf if a.no_reject else 2.0,
                              stage_a_friction=a.stage_a_friction)
        if a.stage_a_friction != "coulomb" and not (tr.learning_signal == "estimate" and tr.load_side):
            print(f"campaign: note: --stage-a-friction {a.stage_a_friction} has no effect here ({tr.setting}, "
                  f"signal {tr.learning_signal}): nothing is learned from the ch. 5 estimate", file=sys.stderr)
        cfg = ArmCampaignConfig(a.name, a.path, a.iterations, a.seed, a.nominal_scale, tr, a.force, a.bags_dir,
                                write_bags=True, domain_id=a.domain_id, timeout_s=a.timeout)
        if cfg.folder.exists() and any(cfg.folder.iterdir()) and not a.overwrite:
            raise ValueError(f"{cfg.folder} exists and is not empty (pass --overwrite)")
        if a.overwrite and cfg.folder.exists():
            import shutil
            shutil.rmtree(cfg.folder)
        src = "ground truth (RB-B)" if tr.learning_signal == "truth" else "ch5 offline estimate"
        where = "twin" if a.twin else "ROS graph (lockstep)"
        print(f"campaign '{cfg.name}': {cfg.iterations} iterations of {tr.setting} on the FANUC M-16iB {where}, path "
              f"{cfg.path}, learning from the {src} -> {cfg.folder}", flush=True)
        s = run_arm_campaign(cfg, runner="twin" if a.twin else "graph")
    except (ValueError, RuntimeError, TimeoutError, FileNotFoundError) as e:
        print(f"campaign failed: {e}", file=sys.stderr)
        return 1
    cfg.folder.mkdir(parents=True, exist_ok=True)
    (cfg.folder / "summary.json").write_text(json.dumps(s, indent=1, default=float))
    it = s["iterations"]
    print(f"done: TCP RMS {it[0]['tcp_rms'] * 1e3:.3f} -> {it[-1]['tcp_rms'] * 1e3:.3f} mm, IMU RMS "
          f"{it[0]['imu_rms']:.3f} -> {it[-1]['imu_rms']:.3f} m/s^2; summary: {cfg.folder / 'summary.json'}")
    if s["stopped"]:
        print(f"campaign stopped after {len(it)} iterations: {s['stopped']}", file=sys.stderr)
        return 3
    return 0
