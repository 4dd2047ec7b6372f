"""Identification runs: an excitation plan (flexjoint_sim.ident) executed by the controller core on
the in-process twin (single joint) or the arm plant, recorded as an iteration bag like any other.

    excite --robot single_joint --out bags/ident            # every plan of spec 01 §8 on the twin
    excite --robot fanuc_m16ib --joints joint1 joint5 --kinds frf --out bags/ident_arm

    excite --graph --out bags/ident_graph                   # the same plans through the ROS graph

``--graph`` runs each plan through the plant, controller, estimator and recorder nodes (campaign's
GraphRunner, a private ROS domain, lockstep) and keeps the recorder node's bag: the path a real
robot's plans take; the bag layout is the same as the twin's. The controller's nominal model may be wrong on purpose
(``--nominal-scale``): the identification must not lean on it. sigma_0 plans need F_s from a
static fit first (``--fs`` or ``--from`` an identified YAML).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.ident.excitation import ExcitationPlan

from .bagio import SCHEMA_VERSION, TYPESTORE, IterationRecord, serialize
from .bagwrite import IterationRecorder
from .cli import excite_parser

__all__ = ["run_single_joint", "run_arm", "run_graph", "write_bag", "run_plan", "record_meta", "BAG_TOPICS", "T0_NS"]

BAG_TOPICS = (ifc.JOINT_STATES, ifc.COMMAND)        # what the identify command reads
T0_NS = 1_000_000_000


def record_meta(plan: ExcitationPlan, robot: str, torque_limit, source: str, **extra) -> dict:
    return {"schema_version": SCHEMA_VERSION, "iteration_k": 0, "t0_ns": T0_NS, "Ts": plan.Ts,
            "N_s": plan.n_samples, "joint_names": list(plan.joint_names), "robot": robot, "source": source,
            "identification": plan.meta(), "torque_limit": [float(v) for v in np.atleast_1d(torque_limit)],
            "sample_topics": list(BAG_TOPICS), **extra}


def _gains_for(plan: ExcitationPlan, gains):
    """The holding gains, with the excited joint's feedback off for an open-loop plan (§8.5)."""
    from flexjoint_control.baseline import PIDGains
    if not plan.info.get("open_loop"):
        return gains
    n = len(plan.joint_names)
    arr = {k: np.broadcast_to(np.asarray(getattr(gains, k), float), (n,)).copy() for k in ("kp", "kv", "ki")}
    for k in ("kv", "ki"):
        arr[k][plan.index] = 0.0           # tau_fb = -(k_v s + x_I) = 0 on that joint
    return PIDGains(kp=arr["kp"], kv=arr["kv"], ki=arr["ki"], integrator_limit=gains.integrator_limit)


def run_single_joint(plan: ExcitationPlan, seed: int = 0, nominal_scale: str = "", config_file=None,
                     overrides: dict | None = None) -> IterationRecord:
    """The plan on the single-joint twin (flexjoint_ilc.twin: plant + controller core, as the graph)."""
    from flexjoint_control.baseline import PIDGains
    from flexjoint_sim.model.nominal import parse_scale
    from flexjoint_sim.params import load_single_joint_config

    from .twin import Twin, TwinSetup
    sim = load_single_joint_config(config_file, overrides)
    if abs(sim.Ts - plan.Ts) > 1e-12:
        raise ValueError(f"plan Ts {plan.Ts} != robot Ts {sim.Ts}")
    tw = Twin(TwinSetup(sim, parse_scale(nominal_scale), _gains_for(plan, PIDGains()), "exact", nominal_scale,
                        joint_names=tuple(plan.joint_names)))
    meta = record_meta(plan, "single_joint", sim.plant.torque_limit, "twin", nominal_scale=nominal_scale)
    rec = tw.run_iteration(0, seed, plan.positions, plan.positions, plan.effort, T0_NS, meta)
    rec.meta.update(meta)
    return rec


def run_arm(plan: ExcitationPlan, seed: int = 0, nominal_scale: str = "", config_file=None,
            brakes: bool = True) -> IterationRecord:
    """The plan on the FANUC arm plant with the controller node's core (BaselineController, B.5 gains).
    ``brakes``: the other joints' motor shafts locked (spec 01 §8.1) instead of held by their loops."""
    from flexjoint_control.baseline import BaselineController
    from flexjoint_control.nominal import nominal_for_robot
    from flexjoint_sim.model.nominal import parse_scale
    from flexjoint_sim import fanuc
    cfg = fanuc.load_config(config_file)
    rn = nominal_for_robot("fanuc_m16ib", config_file, parse_scale(nominal_scale))
    if tuple(rn.joint_names) != tuple(plan.joint_names):
        raise ValueError(f"plan joints {plan.joint_names} != robot joints {rn.joint_names}")
    ctrl = BaselineController(rn.nominal, _gains_for(plan, rn.gains), rn.Ts, rn.torque_limit, "exact")
    ctrl.load_plan(plan.positions, plan.effort)
    ctrl.reset()
    arm = fanuc.FlexibleArm(cfg, seed=seed)
    m = arm.reset(q_l=plan.positions[0], seed=seed)
    Ns, n = plan.positions.shape
    if brakes:
        mask = np.ones(n, bool)
        mask[plan.index] = False
        arm.set_brakes(mask)
    qm, u, ql = np.zeros((Ns, n)), np.zeros((Ns, n)), np.zeros((Ns, n))
    for k in range(Ns):
        out = ctrl.step(k, m.q_m, m.dq_m)
        qm[k], u[k], ql[k] = m.q_m_load, out.u, m.truth.q_l
        m = arm.step(out.u)
        if arm.tripped:
            raise RuntimeError(f"arm over-speed trip at sample {k} while running the {plan.kind} plan of {plan.joint}")
    meta = record_meta(plan, "fanuc_m16ib", cfg.limits.tau_max, "arm_twin", nominal_scale=nominal_scale,
                       brakes=[n for k, n in enumerate(plan.joint_names) if brakes and k != plan.index])
    streams = {ifc.JOINT_STATES: {"position": qm}, ifc.COMMAND: {"effort": u}, ifc.GROUND_TRUTH: {"position": ql}}
    return IterationRecord(Path(f"arm/{plan.kind}_{plan.joint}"), meta, {"complete": True}, plan.positions,
                           plan.positions, plan.effort, streams)


def run_graph(plan: ExcitationPlan, bag, seed: int = 0, nominal_scale: str = "", timeout_s: float = 120.0,
              domain_id: int | None = None, verbose: bool = True) -> IterationRecord:
    """The plan on the ROS graph (plant, controller, estimator and recorder nodes in lockstep, a
    private domain), recorded by the recorder node into ``bag``, read back and lockstep-checked.
    Single joint, closed-loop plans: the graph's controller has no per-plan switch of its gains, so
    the open-loop sigma_0 plan runs on the twin (or on the robot with its feedback off by hand)."""
    import shutil

    from .campaign import CampaignConfig, GraphRunner
    if plan.info.get("open_loop"):
        raise ValueError(f"the {plan.kind} plan is open loop (spec 01 §8.5): not on the graph, whose controller "
                         f"keeps its feedback; run it on the twin")
    if tuple(plan.joint_names) != ("joint1",):
        raise ValueError(f"the graph runner drives the single joint; plan joints {list(plan.joint_names)}")
    bag = Path(bag)
    if bag.exists():
        raise FileExistsError(f"{bag} exists")
    folder = bag.parent / f".{bag.name}.graph"
    folder.mkdir(parents=True, exist_ok=True)
    cfg = CampaignConfig(name=bag.name, base_seed=seed, nominal_scale=nominal_scale, timeout_s=timeout_s,
                         domain_id=domain_id)
    from flexjoint_sim.params import load_single_joint_config
    meta = record_meta(plan, "single_joint", load_single_joint_config().plant.torque_limit, "graph",
                       nominal_scale=nominal_scale)
    run = GraphRunner(cfg, folder, plan.n_samples, plan.Ts, verbose)
    try:
        raw = run.run_iteration(0, plan.positions, plan, meta)
        rec = run.read(raw, BAG_TOPICS)
    finally:
        run.close()
    shutil.move(str(raw), str(bag))
    shutil.move(str(folder / "logs"), str(bag / "logs"))
    shutil.rmtree(folder, ignore_errors=True)
    rec.path = bag
    return rec


def run_plan(plan: ExcitationPlan, robot: str, seed: int = 0, nominal_scale: str = "", config_file=None):
    if robot == "single_joint":
        return run_single_joint(plan, seed, nominal_scale, config_file)
    if robot == "fanuc_m16ib":
        return run_arm(plan, seed, nominal_scale, config_file)
    raise ValueError(f"unknown robot {robot!r}")


def _traj(T, names, pos, eff, t0):
    P, D = T["trajectory_msgs/msg/JointTrajectoryPoint"], T["builtin_interfaces/msg/Duration"]
    Ts_ns = 1_000_000
    pts = [P(positions=pos[j], velocities=np.zeros(0), accelerations=np.zeros(0), effort=eff[j],
             time_from_start=D(sec=(j * Ts_ns) // 10**9, nanosec=(j * Ts_ns) % 10**9)) for j in range(pos.shape[0])]
    return T["trajectory_msgs/msg/JointTrajectory"](header=_header(T, t0), joint_names=list(names), points=pts)


def _header(T, ns):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                    frame_id="")


def write_bag(rec: IterationRecord, path, topics=BAG_TOPICS) -> Path:
    """The record as our recorder writes it (recorder core, JointState messages by joint name);
    ``topics``: the sample topics written (a subset makes the bag of a recorder set up without one)."""
    T = TYPESTORE.types
    path = Path(path)
    meta = dict(rec.meta, bag_path=str(path), t0_ns=int(rec.meta.get("t0_ns", T0_NS)), sample_topics=list(topics))
    t0, Ts_ns = meta["t0_ns"], round(float(meta["Ts"]) * 1e9)
    if round(float(meta["Ts"]) * 1e9) != 1_000_000:
        raise ValueError("write_bag writes 1 kHz plans")
    names = list(meta["joint_names"])
    r = IterationRecorder(meta)
    r.offer(ifc.PLAN, serialize(_traj(T, names, rec.plan, rec.plan_effort, t0), ifc.TYPES[ifc.PLAN]))
    r.offer(ifc.DESIRED, serialize(_traj(T, names, rec.desired, np.zeros((rec.N_s, 0)), t0), ifc.TYPES[ifc.DESIRED]))
    js = T["sensor_msgs/msg/JointState"]
    empty = np.zeros(0)
    pos = rec.streams[ifc.JOINT_STATES]["position"]
    eff = rec.streams[ifc.COMMAND]["effort"]
    for j in range(rec.N_s):
        h = _header(T, t0 + j * Ts_ns)
        if ifc.JOINT_STATES in topics:
            r.offer(ifc.JOINT_STATES, serialize(js(header=h, name=names, position=pos[j], velocity=empty,
                                                   effort=empty), ifc.TYPES[ifc.JOINT_STATES]))
        if ifc.COMMAND in topics:
            r.offer(ifc.COMMAND, serialize(js(header=h, name=names, position=empty, velocity=empty, effort=eff[j]),
                                           ifc.TYPES[ifc.COMMAND]))
    summary = r.close()
    if not summary.get("complete"):
        raise RuntimeError(f"bag {path} is incomplete: {json.dumps(summary)[:300]}")
    return path


def _fs_from_yaml(robot: str, path, joint: str) -> float:
    if robot == "single_joint":
        from flexjoint_sim.params import load_single_joint_config
        return float(load_single_joint_config(path).plant.friction.Fs)
    from flexjoint_sim.fanuc import load_config
    cfg = load_config(path)
    return float(cfg.friction.Fs[list(cfg.joint_names).index(joint)])


def build_plans(robot: str, joints=None, kinds=("frf", "friction_sweep"), *, config_file=None, duration=None,
                speeds_count: int = 15, Fs: dict | None = None, fs_yaml=None, posture: str = "f26",
                amplitude_rule: str = "friction", drift_rule: str = "stribeck") -> list:
    """The plans of spec 01 §8 for the chosen joints (default: all) and kinds; ``posture``,
    ``amplitude_rule`` and ``drift_rule`` as procedure.robot_setup (the chirp's posture, amplitude
    and drift rules)."""
    from flexjoint_sim.ident import procedure as P
    search = posture == "search" and "frf" in kinds
    rs = P.robot_setup(robot, config_file, posture if search else "f26", joints, amplitude_rule, drift_rule)
    for j, s in rs.posture_search.items():
        print(f"{j}: searched chirp posture {np.degrees(s.posture).round(1).tolist()} deg, [M_l]_ii "
              f"{s.coupling.Jl:.4g}, coupling over the drift {s.c_span:.4f} (bound {s.c_max}: "
              f"{'met' if s.accepted else 'NOT met, best found'})", flush=True)
    plans = []
    for joint in joints or rs.joint_names:
        for kind in kinds:
            if kind == "frf":
                plans.append(P.frf_plan(rs, joint, **({"duration": duration} if duration else {})))
            elif kind == "friction_sweep":
                plans.append(P.sweep_plan(rs, joint, count=speeds_count))
            elif kind == "sigma0":
                if joint not in rs.open_loop_joints:
                    print(f"{joint}: no sigma_0 run (gravity forbids the open loop, spec 01 §8.5)", flush=True)
                    continue
                fs = (Fs or {}).get(joint)
                if fs is None:
                    if fs_yaml is None:
                        raise ValueError("sigma0 plans need F_s: pass --fs JOINT=VALUE or --from an identified YAML")
                    fs = _fs_from_yaml(robot, fs_yaml, joint)
                plans.append(P.small_motion_plan(rs, joint, fs))
            else:
                raise ValueError(f"unknown kind {kind!r}")
    return plans


def main(argv=None) -> int:
    ap = excite_parser()
    a = ap.parse_args(argv)
    if a.graph and a.robot != "single_joint":
        print("excite: --graph drives the single joint only", file=sys.stderr)
        return 1
    try:
        fs = {k: float(v) for k, _, v in (s.partition("=") for s in (a.fs or []))}
        plans = build_plans(a.robot, a.joints, a.kinds, config_file=a.config, duration=a.duration,
                            speeds_count=a.speeds, Fs=fs, fs_yaml=a.fs_yaml, posture=a.posture,
                            amplitude_rule=a.amplitude_rule, drift_rule=a.drift_rule)
    except ValueError as e:
        print(f"excite: {e}", file=sys.stderr)
        return 1
    out = Path(a.out)
    for k, plan in enumerate(plans):
        bag = out / f"{plan.kind}_{plan.joint}"
        if bag.exists():
            if not a.overwrite:
                print(f"excite: {bag} exists; pass --overwrite", file=sys.stderr)
                return 1
            import shutil
            shutil.rmtree(bag)
        t = time.monotonic()
        print(f"[{k + 1}/{len(plans)}] {plan.kind} {plan.joint}: {plan.n_samples * plan.Ts:.1f} s of plan ...",
              flush=True)
        if a.graph:
            try:
                run_graph(plan, bag, a.seed, a.nominal_scale, domain_id=a.domain_id)
            except ValueError as e:
                print(f"excite: {e}", file=sys.stderr)
                return 1
        else:
            write_bag(run_plan(plan, a.robot, a.seed, a.nominal_scale, a.config), bag)
        print(f"    -> {bag} ({time.monotonic() - t:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
