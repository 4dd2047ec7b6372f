"""Learning campaign on the 6-DOF arm (seed §9.4; spec 06 §9, §12): N iterations of one setting.

    campaign --robot fanuc_m16ib --path ch5_square --setting 'RefILC(L)+TrqILC(L)' --twin
             [--iterations 10] [--seed 0] [--signal estimate|truth] [--nominal-scale Jl=1.1]

For each iteration k (the CLI writes one MCAP bag per iteration, bags/<name>/iter_k, and trains
plan k+1 from that bag as read back; the experiment keeps the records in memory): the plant
starts from the same state (at rest on the path's first posture, springs pre-deflected by
gravity), noise seeded base_seed + k (spec 06 §12.1); the record of k is
evaluated (TCP RMS, IMU acceleration RMS, evaluation only) and plan k+1 is trained from record k
alone (arm.trainer). Plan k = 0 is the (9.4)-(9.5) initialisation, identical for every setting.
Before the first run the per-joint beta check (arm.convergence) must pass for the stages the
setting runs (--force overrides). Safety as on the single joint: a rejected update falls back to
the best plan; a diverging one stops the campaign (exit 3) with the best plan kept.
Only the in-process twin exists for the arm so far (--twin); the ROS graph campaign is open work.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path

from ..bagio import BagError
from ..campaign import _divergence, track_best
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


def run_arm_campaign(cfg: ArmCampaignConfig, verbose: bool = True, keep_signals: bool = False) -> dict:
    """N iterations on the twin; returns the summary (per-iteration metrics, gains, refusals)."""
    from flexjoint_sim.model.nominal import parse_scale
    beta = check_convergence(cfg)
    bad = refusals(beta, cfg.trainer.setting, "path")
    if bad and not cfg.force:
        raise ValueError(f"convergence check failed for {cfg.trainer.setting}: {', '.join(bad)} >= 1 "
                         "(spec 06 §6, §9.2); lower that joint's Q cut-off, fix the nominal model or pass --force")
    ap, plan0, ref, kin, _, _ = task(cfg.path)
    twin = ArmTwin(ArmTwinSetup(nominal_scale=parse_scale(cfg.nominal_scale), nominal_scale_text=cfg.nominal_scale))
    desired = ap.q
    plan = plan0
    best = (math.inf, plan)
    since_best: list = []
    rollbacks: dict = {}
    stopped = ""
    results, signals = [], []
    t_campaign = time.monotonic()
    for k in range(cfg.iterations):
        t_it = time.monotonic()
        meta = {"campaign": cfg.name, "setting_id": cfg.trainer.setting, "trajectory_id": cfg.path,
                "k_convention": "ch9_starts_at_0", "trainer": cfg.trainer.to_dict()}
        rec = twin.run_iteration(k, cfg.base_seed + k, desired, plan, meta)
        m = iteration_metrics(rec, ref, kin)
        if cfg.write_bags:
            from .bagio import read_arm_iteration, write_arm_bag
            bag = write_arm_bag(rec, cfg.folder / f"iter_{k:03d}")
            truth = rec.truth if cfg.trainer.learning_signal == "truth" else {}   # RB-B: the twin's, labelled
            rec = replace(read_arm_iteration(bag), truth=truth)
            m["bag"] = str(bag)
        sig = {"k": k, "e_tcp": m.pop("_e_tcp"), "e_imu": m.pop("_e_imu")}
        try:
            nxt = train_arm(rec, cfg.trainer)
            for key in ("gamma_r", "gamma_u", "e_rms", "e_rms_joint", "ep2", "ep_settled", "train_time_s",
                        "estimate_s", "clipped_samples"):
                if key in nxt.info:
                    m[key] = nxt.info[key]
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
        if keep_signals:
            signals.append(sig)
        if verbose:
            print(f"[{cfg.trainer.setting} seed {cfg.base_seed}] k={k}: TCP RMS {m['tcp_rms'] * 1e3:.3f} mm, "
                  f"IMU RMS {m['imu_rms']:.3f} m/s^2, gamma_r {_g(m.get('gamma_r'))}, gamma_u {_g(m.get('gamma_u'))}"
                  f" ({m['wall_s']:.1f} s)", flush=True)
        if stopped:
            m["stopped"] = stopped
            break
    out = {"config": asdict(cfg), "iterations": results, "wall_s": time.monotonic() - t_campaign,
           "beta": beta, "best_e_rms": best[0] if math.isfinite(best[0]) else None, "stopped": stopped,
           "learning_signal": cfg.trainer.learning_signal}
    if keep_signals:
        out["signals"] = signals
    return out


def _g(v):
    return "–" if v is None else "/".join(f"{x:.2f}" for x in v)


def arm_main(a) -> int:
    """`campaign --robot fanuc_m16ib ...` (called from flexjoint_ilc.campaign.main)."""
    import json
    import sys
    if not a.twin:
        print("campaign: the arm campaign runs in-process only so far: pass --twin (the ROS graph campaign "
              "for the arm is not built yet)", file=sys.stderr)
        return 1
    if a.signal not in (None, "estimate", "truth"):
        print(f"campaign: the arm learns from 'estimate' (default) or 'truth' (RB-B), not {a.signal!r}",
              file=sys.stderr)
        return 1
    try:
        tr = ArmTrainerConfig(setting=a.setting, learning_signal=a.signal or "estimate",
                              reject_growth_factor=math.inf if a.no_reject else 2.0)
        cfg = ArmCampaignConfig(a.name, a.path, a.iterations, a.seed, a.nominal_scale, tr, a.force, a.bags_dir,
                                write_bags=True)
        if cfg.folder.exists() and any(cfg.folder.iterdir()) and not a.overwrite:
            raise ValueError(f"{cfg.folder} exists and is not empty (pass --overwrite)")
        if a.overwrite and cfg.folder.exists():
            import shutil
            shutil.rmtree(cfg.folder)
        src = "ground truth (RB-B)" if tr.learning_signal == "truth" else "ch5 offline estimate"
        print(f"campaign '{cfg.name}': {cfg.iterations} iterations of {tr.setting} on the FANUC M-16iB twin, path "
              f"{cfg.path}, learning from the {src}", flush=True)
        s = run_arm_campaign(cfg)
    except (ValueError, RuntimeError) as e:
        print(f"campaign failed: {e}", file=sys.stderr)
        return 1
    cfg.folder.mkdir(parents=True, exist_ok=True)
    (cfg.folder / "summary.json").write_text(json.dumps(s, indent=1, default=float))
    it = s["iterations"]
    print(f"done: TCP RMS {it[0]['tcp_rms'] * 1e3:.3f} -> {it[-1]['tcp_rms'] * 1e3:.3f} mm, IMU RMS "
          f"{it[0]['imu_rms']:.3f} -> {it[-1]['imu_rms']:.3f} m/s^2; summary: {cfg.folder / 'summary.json'}")
    return 3 if s["stopped"] else 0
