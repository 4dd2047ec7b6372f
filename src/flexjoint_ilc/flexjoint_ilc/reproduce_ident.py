"""reproduce_ident: issue 20's acceptance on the simulator, into docs/results/ident.json/.md.

    reproduce_ident [--seeds 0 1 2] [--arm-joints joint1 ...] [--arm-seeds 0] [--iterations 8]
                    [--quick] [--results DIR] [--work DIR]

Per noise seed, the seed's procedure exactly as a user runs it (spec 01 §8): ``excite`` plans
(chirp, constant-velocity legs) recorded to bags, ``identify`` from those bags alone, then the
sigma_0 plan with the identified F_s, and ``identify`` again over all three bags -> a robot YAML.
Reported per parameter against the simulated robot's values (Table 2.1 / B.2): identified value
and relative error, median and min-max over the seeds, beside the issue's bound.

Round trip: twin ILC campaigns (spec 06, hybrid setting) whose controller and trainer nominal model
is the identified YAML, against the same campaigns with the true model and with the 15 % wrong
model of spec 06 §8.2 (for scale): final RMS tracking error on truth and the ratio identified/true.

FANUC (``--arm``, writes ident_arm): the chirp plan per joint at its §8.1 posture on the arm plant,
the other motors braked; anti-resonance and resonance against the arm's own at that posture (its
braked linearised response, notch and peak read by the same rule), with (2.11) for J_l =
[M_l(q)]_ii beside it (the two-inertia expectation: where they differ, the coupling to the other
links is not small at that posture).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from flexjoint_sim.results import fmt, md_table, write_result

SEEDS = (0, 1, 2)
# the issue-20 acceptance bounds (relative)
BOUNDS = {"Jm": 0.05, "Jl": 0.05, "kj": 0.05, "f_ar": 0.02, "f_r": 0.02, "Fc": 0.10, "Fs": 0.10, "sigma2": 0.15}
ARM_BOUND = 0.03
ROUND_TRIP_BOUND = 1.5
PARAMS = ("Jm", "Jl", "kj", "dj", "dm", "f_ar", "f_r", "Fc", "Fs", "vs", "sigma2", "sigma0")
WRONG_MODEL = "Jl=1.15,kj=0.85"          # spec 06 §8.2's mismatched nominal model


def true_values(config_file=None) -> dict:
    """The simulated single joint's parameters (its YAML: Table 2.1 / B.2) and (2.11) frequencies."""
    from flexjoint_sim.ident.models import TwoMass
    from flexjoint_sim.params import load_single_joint_config
    p = load_single_joint_config(config_file).plant
    tm = TwoMass(N=p.N, Jm=p.Jm, Jl=p.Jl, kj=p.kj, dj=p.dj, dm=p.dm, dl=p.dl)
    w_ar, w_r = tm.frequencies_undamped()
    out = {k: float(getattr(p, k)) for k in ("Jm", "Jl", "kj", "dj", "dm")}
    out.update({k: float(getattr(p.friction, k)) for k in ("Fc", "Fs", "vs", "sigma0", "sigma2")})
    out.update(f_ar=w_ar / (2 * np.pi), f_r=w_r / (2 * np.pi))
    return out


def identified_values(res: dict, joint: str = "joint1") -> dict:
    j = res["joints"][joint]
    out = {k: float(j["two_mass"]["params"][k]) for k in ("Jm", "Jl", "kj", "dj", "dm")}
    out.update(f_ar=j["two_mass"]["w_ar_211"] / (2 * np.pi), f_r=j["two_mass"]["w_r_211"] / (2 * np.pi))
    out.update({k: float(j["friction"][k]) for k in ("Fc", "Fs", "vs", "sigma2")})
    if "sigma0" in j:
        out["sigma0"] = float(j["sigma0"]["value"])
    return out


def excite_and_identify(seed: int, work: Path, *, speeds: int = 15, duration=None, verbose=True) -> dict:
    """excite -> bags -> identify -> sigma_0 excite -> identify: the user's sequence, in process."""
    from .ident_runs import build_plans, run_plan, write_bag
    from .identify import identify
    work.mkdir(parents=True, exist_ok=True)
    bags = []

    def record(plans):
        for p in plans:
            t = time.monotonic()
            bag = work / f"{p.kind}_{p.joint}"
            write_bag(run_plan(p, "single_joint", seed), bag)
            bags.append(bag)
            if verbose:
                print(f"  seed {seed}: {p.kind} {p.joint} {p.n_samples * p.Ts:.0f} s -> {bag} "
                      f"({time.monotonic() - t:.0f} s)", flush=True)
    record(build_plans("single_joint", kinds=("frf", "friction_sweep"), duration=duration, speeds_count=speeds))
    first = identify(bags, verbose=False)
    fs = first["yaml_values"]["joint1"]["friction"]["Fs"]
    record(build_plans("single_joint", kinds=("sigma0",), Fs={"joint1": fs}))
    yaml_path = work / "identified.yaml"
    res = identify(bags, out=yaml_path, verbose=False)
    return {"seed": seed, "values": identified_values(res), "yaml": yaml_path, "result": res}


def nominal_scale_for(yaml_path, robot: str = "single_joint") -> str:
    """The identified YAML as factors on the packaged model (the campaign's nominal_scale form):
    nominal_for_robot(robot, yaml) == nominal_for_robot(robot, None, factors), checked here."""
    from flexjoint_sim.model.nominal import FIELDS, parse_scale, robot_model
    ident = robot_model(robot, str(yaml_path)).nominal
    base = robot_model(robot).nominal
    parts = []
    for k in FIELDS:
        a, b = float(np.asarray(getattr(ident, k)).ravel()[0]), float(np.asarray(getattr(base, k)).ravel()[0])
        if b == 0.0:
            if a != 0.0:
                raise ValueError(f"{k}: identified {a:g} where the packaged model has 0 (no factor expresses it)")
            continue
        if a != b:
            parts.append(f"{k}={a / b!r}")
    text = ",".join(parts)
    back = robot_model(robot, None, parse_scale(text)).nominal
    for k in FIELDS:
        if not np.allclose(getattr(back, k), getattr(ident, k), rtol=1e-12, atol=0):
            raise AssertionError(f"nominal_scale {text!r} does not reproduce the identified {k}")
    return text


def campaign_final(scale: str, seed: int, iterations: int, ulps: int = 0) -> dict:
    from .campaign import CampaignConfig, run_campaign
    cfg = CampaignConfig(name="ident_round_trip", iterations=iterations, nominal_scale=scale, base_seed=seed,
                         force=True, plan_perturbation_ulps=ulps)
    s = run_campaign(cfg, "twin", verbose=False, write=False)
    its = s["iterations"]
    return {"rms_first": its[0]["rms_truth"], "rms_final": its[-1]["rms_truth"],
            "rms_best": min(m["rms_truth"] for m in its), "beta_peaks": s["beta_peaks"]}


def arm_reference(joint: str, posture=None) -> dict:
    """What the arm itself has at the §8.1 posture: the undamped anti-resonance and resonance of its
    braked linearised response (procedure.braked_arm_modes) that dominate it, i.e. the modes nearest
    to the notch and peak its damped response shows by the rule a measured FRF is read with; and
    (2.11) with J_l = [M_l(q)]_ii, the two-inertia expectation of spec 01 §8.1."""
    from flexjoint_sim.fanuc import FanucRobot, load_config
    from flexjoint_sim.ident import procedure as P
    from flexjoint_sim.ident.frf import FRF
    from flexjoint_sim.ident.models import TwoMass
    from flexjoint_sim.ident.twomass_fit import pick_notch_peak
    cfg = load_config()
    i = list(cfg.joint_names).index(joint)
    q = np.asarray(P.FANUC_ID_POSTURES[f"joint{i + 1}"] if posture is None else posture, float)
    f = np.linspace(0.5, 50.0, 19801)                       # 2.5 mHz grid over the chirp band
    G = P.braked_arm_response(None, joint, f, posture=q)
    one = np.ones(f.size)
    notch, peak = pick_notch_peak(FRF(f, G, one, one, 1, f.size, (0.5, 50.0)))
    zeros, poles = P.braked_arm_modes(None, joint, posture=q)
    f_ar, f_r = float(zeros[np.argmin(np.abs(zeros - notch))]), float(poles[np.argmin(np.abs(poles - peak))])
    Jl = float(FanucRobot(cfg).M_l(q)[i, i])
    w_ar, w_r = TwoMass(N=float(cfg.drive.N[i]), Jm=float(cfg.drive.Mm[i]), Jl=Jl, kj=float(cfg.drive.KJ[i]),
                        dj=0.0, dm=0.0, dl=0.0).frequencies_undamped()
    return {"f_ar_true": f_ar, "f_r_true": f_r, "notch_damped": notch, "peak_damped": peak, "Jl_posture": Jl,
            "f_ar_211": w_ar / (2 * np.pi),
            "f_r_211": w_r / (2 * np.pi)}


def arm_joint(joint: str, seed: int, duration=None, rs=None) -> dict:
    """One arm joint's chirp at its §8.1 posture (``rs``: a procedure.robot_setup, default F26), the
    other motors braked, identified from the record -> f_ar, f_r against the arm's own at that
    posture (arm_reference)."""
    from flexjoint_sim.ident import procedure as P

    from flexjoint_sim.ident.checks import IdentRefused

    from .ident_runs import run_arm
    from .identify import identify
    rs = rs or P.robot_setup("fanuc_m16ib")
    plan = P.frf_plan(rs, joint, **({"duration": duration} if duration else {}))
    ref = arm_reference(joint, rs.frf_posture(joint))
    ref["posture"] = [float(v) for v in rs.frf_posture(joint)]
    ref["drift_motor_speed"] = float(plan.info["bias_velocity"])
    try:
        rec = run_arm(plan, seed, brakes=True)
    except RuntimeError as e:        # the arm's over-speed trip (run_arm): this joint's run, not the whole table
        if "over-speed" not in str(e):
            raise
        return {"joint": joint, "seed": seed, **ref, "refused": str(e)}
    ref["stribeck_share"] = stribeck_share(rec, plan)
    try:
        res = identify([], robot="fanuc_m16ib", records=[rec], verbose=False)
    except IdentRefused as e:
        return {"joint": joint, "seed": seed, **ref, "refused": str(e)}
    tm = res["joints"][joint]["two_mass"]
    f_ar, f_r = tm["w_ar_211"] / (2 * np.pi), tm["w_r_211"] / (2 * np.pi)
    return {"joint": joint, "seed": seed, "f_ar": f_ar, "f_r": f_r, **ref,
            "err_f_ar": f_ar / ref["f_ar_true"] - 1, "err_f_r": f_r / ref["f_r_true"] - 1,
            "Jl": tm["params"]["Jl"], "kj": tm["params"]["kj"], "Jm": tm["params"]["Jm"],
            "median_coherence": float(np.median(res["joints"][joint]["frf"]["coherence"]))}


def stribeck_share(rec, plan, config_file=None) -> float:
    """Share of the chirp's analysis windows in which the recorded motor speed |v_m| is below the
    YAML's Stribeck velocity v_s: where friction is not the sliding offset the two-mass fit assumes
    (docs/ident.md, "Drift rule"). v_m from the motor encoder, differenced over 5 samples."""
    from flexjoint_sim.fanuc import load_config
    from flexjoint_sim import interfaces as ifc
    cfg = load_config(config_file)
    i = plan.index
    q = np.asarray(rec.streams[ifc.JOINT_STATES]["position"], float)[:, i] * plan.info["gear_ratio"]
    k = 5
    v = (q[k:] - q[:-k]) / (k * plan.Ts)
    vs = float(cfg.friction.vs[i])
    inside = [np.abs(v[a:max(a, b - k)]) < vs for a, b in plan.info["segments"]]
    n = sum(x.size for x in inside)
    return float(sum(x.sum() for x in inside) / n) if n else float("nan")


def _search_summary(s) -> dict:
    """A posture.PostureSearch as JSON: where it went and how decoupled the joint is there."""
    c = s.coupling
    return {"posture_deg": [float(np.degrees(v)) for v in s.posture], "c_span": s.c_span, "c_max": s.c_max,
            "f_rigid_span_hz": s.f_rigid_span, "span_rad": s.span, "accepted": s.accepted, "Jl": c.Jl,
            "c": c.c, "f_ar_modes": c.f_ar, "f_r_modes": c.f_r, "evaluations": s.evaluations}


def _stats(xs):
    xs = [x for x in xs if x is not None]
    return (statistics.median(xs), min(xs), max(xs)) if xs else (None, None, None)


def _mmm(xs, digits=3, pct=False):
    med, lo, hi = _stats(xs)
    if med is None:
        return "–"
    k = 100.0 if pct else 1.0
    return f"{fmt(k * med, digits)} ({fmt(k * lo, digits)} – {fmt(k * hi, digits)})"


def _single_table(truth, runs) -> str:
    rows = []
    for k in PARAMS:
        vals = [r["values"].get(k) for r in runs]
        errs = [(v / truth[k] - 1) if v is not None else None for v in vals]
        worst = max(abs(e) for e in errs if e is not None) if any(e is not None for e in errs) else None
        b = BOUNDS.get(k)
        ok = "–" if b is None or worst is None else ("yes" if worst <= b else "**no**")
        rows.append([k, fmt(truth[k], 4), _mmm(vals, 4), _mmm(errs, 2, pct=True),
                     f"{fmt(100 * b, 2)} %" if b else "–", ok])
    return md_table(["parameter", "simulated (Table 2.1 / B.2)", "identified: median (min – max)",
                     "error %: median (min – max)", "bound", "within"], rows)


def tables(data: dict) -> dict:
    t = {}
    if "single_joint" in data:
        t["single_joint"] = _single_table(data["truth"], data["single_joint"])
    rt = data.get("round_trip")
    if rt:
        rr = []
        for name, key in (("true model", "true"), ("identified YAML", "identified"),
                          (f"15 % wrong ({WRONG_MODEL})", "wrong")):
            xs = [c[key]["rms_final"] for c in rt["campaigns"] if key in c]
            if xs:
                rr.append([name, str(len(xs)), _mmm([x * 1e6 for x in xs], 3)])
        ratios = [c["identified"]["rms_final"] / c["true"]["rms_final"] for c in rt["campaigns"]]
        rr.append(["ratio identified / true", str(len(ratios)), _mmm(ratios, 3)])
        t["round_trip"] = md_table(["nominal model of controller + trainer", "seeds",
                                    f"final RMS on truth after {rt['iterations']} iterations (µrad): "
                                    f"median (min – max)"], rr)
    for key in ("arm", "arm_search"):
        if data.get(key):
            t[key] = _arm_table(data[key], data.get("search", {}) if key == "arm_search" else None)
    return t


def _drift_cell(js) -> str:
    """The drift the joint's chirp rode on and the measured share of its windows below v_s (older
    result files have neither)."""
    if "drift_motor_speed" not in js[0]:
        return "–"
    sh = [a["stribeck_share"] for a in js if a.get("stribeck_share") is not None]
    return f"{fmt(js[0]['drift_motor_speed'], 3)}: " + (_mmm(sh, 2) if sh else "–")


def _arm_table(arm, search=None) -> str:
    """The per-joint table of one posture rule; ``search`` (joint -> search summary) adds the
    searched posture and its coupling score."""
    ar = []
    for joint in dict.fromkeys(a["joint"] for a in arm):
        js = [a for a in arm if a["joint"] == joint]
        refused = [a["refused"] for a in js if "refused" in a]
        if refused:
            ar.append([joint, fmt(js[0]["Jl_posture"], 4),
                       f"{fmt(js[0]['f_ar_211'], 4)} / {fmt(js[0]['f_r_211'], 4)}", fmt(js[0]["f_ar_true"], 4),
                       f"refused ({len(refused)} of {len(js)} seeds): " + refused[0].replace("|", "/"), "–",
                       fmt(js[0]["f_r_true"], 4), "–", "–", _drift_cell(js), "**no** (refused)"])
            continue
        worst = max(max(abs(a["err_f_ar"]), abs(a["err_f_r"])) for a in js)
        ar.append([joint, fmt(js[0]["Jl_posture"], 4), f"{fmt(js[0]['f_ar_211'], 4)} / {fmt(js[0]['f_r_211'], 4)}",
                   fmt(js[0]["f_ar_true"], 4), _mmm([a["f_ar"] for a in js], 4),
                   _mmm([a["err_f_ar"] for a in js], 2, pct=True), fmt(js[0]["f_r_true"], 4),
                   _mmm([a["f_r"] for a in js], 4), _mmm([a["err_f_r"] for a in js], 2, pct=True),
                   _drift_cell(js), "yes" if worst <= ARM_BOUND else "**no**"])
    head = ["joint", "[M_l(q)]_ii", "(2.11) with [M_l]_ii: f_ar / f_r Hz", "arm f_ar Hz", "f_ar identified",
            "error %", "arm f_r Hz", "f_r identified", "error %",
            "drift (motor rad/s): share of the windows below v_s", f"within {fmt(100 * ARM_BOUND, 2)} %"]
    if search is not None:
        head[1:1] = ["searched posture q2..q6 (deg)", "coupling c over the drift (bound)"]
        for row in ar:
            s = search[row[0]]
            row[1:1] = [" / ".join(fmt(v, 4) for v in s["posture_deg"][1:]),
                        f"{fmt(s['c_span'], 4)} ({fmt(s['c_max'], 2)}){'' if s['accepted'] else ': **not met**'}"]
    return md_table(head, ar)


PROBES = (0, 1, -1, 3, -3)      # ulps on the initial plan, as reproduce_ch8's rounding probes


def round_trip_probes(scale: str, iterations: int, probes=PROBES, verbose: bool = True) -> dict:
    """The round trip with the identified model against the true one, each campaign also run from
    the initial plan scaled by (1 + n eps) ("rounding probes", reproduce_ch8): the quantised loop
    makes a last-bit change a different realisation, so one pair of campaigns is one sample of it."""
    out = {"iterations": iterations, "probes": list(probes), "nominal_scale": scale, "campaigns": []}
    for n in probes:
        c = {"ulps": n, "true": campaign_final("", 0, iterations, n),
             "identified": campaign_final(scale, 0, iterations, n),
             "wrong": campaign_final(WRONG_MODEL, 0, iterations, n)}
        out["campaigns"].append(c)
        if verbose:
            print(f"  probe {n:+d} ulps: final RMS true {c['true']['rms_final']:.3e}, identified "
                  f"{c['identified']['rms_final']:.3e}, 15 % wrong {c['wrong']['rms_final']:.3e} rad", flush=True)
    return out


def probes_table(rt: dict) -> str:
    rows = []
    for name, key in (("true model", "true"), ("identified YAML", "identified"),
                      (f"15 % wrong ({WRONG_MODEL})", "wrong")):
        xs = [c[key]["rms_final"] * 1e6 for c in rt["campaigns"]]
        rows.append([name, fmt(xs[0], 3), _mmm(xs, 3)])
    r = [c["identified"]["rms_final"] / c["true"]["rms_final"] for c in rt["campaigns"]]
    rows.append(["ratio identified / true", fmt(r[0], 3), _mmm(r, 3)])
    rw = [c["wrong"]["rms_final"] / c["true"]["rms_final"] for c in rt["campaigns"]]
    rows.append(["ratio 15 % wrong / true", fmt(rw[0], 3), _mmm(rw, 3)])
    return md_table(["nominal model of controller + trainer", "final RMS on truth (µrad), unperturbed plan",
                     f"median (min – max) over {len(rt['campaigns'])} rounding probes {rt['probes']}"], rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="reproduce_ident", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    ap.add_argument("--iterations", type=int, default=8, help="ILC iterations of each round-trip campaign")
    ap.add_argument("--arm", action="store_true", help="the FANUC joints instead (writes ident_arm)")
    ap.add_argument("--arm-joints", nargs="*", help="FANUC joints (default: all six)")
    ap.add_argument("--posture", choices=("f26", "search", "both"), default="both",
                    help="FANUC postures (spec 01 §8.1): the F26 defaults, the searched ones, or both tables")
    ap.add_argument("--arm-amplitude-rule", choices=("friction", "fixed"), default="friction",
                    help="FANUC chirp amplitude per joint (procedure.chirp_amplitudes): 'friction' (default) "
                         "4 F_s / (0.2 pi) between 0.1 and 0.5 of the torque limit, 'fixed' 0.1 of it")
    ap.add_argument("--arm-drift-rule", choices=("stribeck", "fixed"), default="stribeck",
                    help="FANUC drift under the chirp (procedure.drift_speeds): 'stribeck' (default) 3 v_s at the "
                         "motor for a joint whose angle does not enter M(q), 'fixed' 0.04 rad/s at the load")
    ap.add_argument("--arm-amplitude", type=float, nargs="+", default=None,
                    help="FANUC chirp amplitude as a fraction of each joint's torque limit, one value or one per "
                         "joint (overrides --arm-amplitude-rule)")
    ap.add_argument("--quick", action="store_true", help="short chirp, 5 speeds (a smoke run, not the figures)")
    ap.add_argument("--round-trip-probes", action="store_true",
                    help="the round trip over rounding probes with the identified model of docs/results/ident.json "
                         "(writes ident_round_trip)")
    ap.add_argument("--probes", type=int, default=len(PROBES), help="how many rounding probes of (0, 1, -1, 3, -3)")
    ap.add_argument("--results", type=Path, default=None, help="result folder (default docs/results)")
    ap.add_argument("--work", type=Path, default=None, help="folder for the bags (default: a temporary one)")
    a = ap.parse_args(argv)
    t_all = time.monotonic()
    cmd = ("reproduce_ident " + " ".join(sys.argv[1:] if argv is None else argv)).strip()
    if a.round_trip_probes:
        from flexjoint_sim.results import load_result
        src = load_result("ident", a.results)
        scale = src["data"]["single_joint"][0]["nominal_scale"]
        print(f"round trip with the identified model of ident.json (commit {src['provenance']['commit']}): "
              f"nominal_scale {scale}", flush=True)
        rt = round_trip_probes(scale, a.iterations, PROBES[:2] if a.quick else PROBES[:a.probes])
        rt["identified_in"] = {"result": "ident", "commit": src["provenance"]["commit"]}
        path = write_result("ident_round_trip", rt, {"probes": probes_table(rt)}, command=cmd, seeds=[0],
                            extra={"rounding_perturbations_ulps": rt["probes"]}, root=a.results)
        print(f"done in {time.monotonic() - t_all:.0f} s: {path}")
        return 0
    if a.arm:
        from flexjoint_sim.fanuc import load_config
        from flexjoint_sim.ident import procedure as P
        names = list(load_config().joint_names)
        joints = a.arm_joints or names
        if a.arm_amplitude is not None and (len(a.arm_amplitude) not in (1, len(names)) or min(a.arm_amplitude) <= 0):
            ap.error(f"--arm-amplitude takes one positive fraction or {len(names)}, got {a.arm_amplitude}")
        rules = ("f26", "search") if a.posture == "both" else (a.posture,)
        data = {"bound": ARM_BOUND, "quick": a.quick, "seeds_planned": list(a.seeds), "posture_rules": list(rules)}
        setups = {}
        for rule in rules:
            t = time.monotonic()
            setups[rule] = P.robot_setup("fanuc_m16ib", posture=rule, joints=joints,
                                         amplitude_rule=a.arm_amplitude_rule, drift_rule=a.arm_drift_rule)
            if a.arm_amplitude is not None:
                setups[rule] = P.with_overrides(setups[rule], chirp_amplitude=np.asarray(a.arm_amplitude)
                                                * setups[rule].torque_limit)
            data["arm" if rule == "f26" else "arm_search"] = []
            if rule == "search":
                data["search"] = {j: _search_summary(s) for j, s in setups[rule].posture_search.items()}
                for j, s in data["search"].items():
                    print(f"search {j}: q {[round(v, 1) for v in s['posture_deg']]} deg, [M_l]_ii {s['Jl']:.4g}, "
                          f"coupling over the drift {s['c_span']:.4f} (bound {s['c_max']}, "
                          f"{'met' if s['accepted'] else 'NOT met'})", flush=True)
                print(f"posture search: {time.monotonic() - t:.0f} s", flush=True)
        rs0 = setups[rules[0]]
        data["chirp_amplitude_rule"] = ("explicit" if a.arm_amplitude is not None else a.arm_amplitude_rule)
        if data["chirp_amplitude_rule"] == "friction":
            data["chirp_amplitude_rule_constants"] = {"eps": P.AMPLITUDE_EPS, "floor": P.AMPLITUDE_FLOOR,
                                                      "cap": P.AMPLITUDE_CAP}
        data["drift_rule"] = rs0.drift_rule
        if rs0.drift_rule == "stribeck":
            data["drift_rule_constants"] = {"k_stribeck": P.DRIFT_STRIBECK_K, "load_speed": P.DRIFT_LOAD_SPEED,
                                            "margin_rad": P.DRIFT_MARGIN}
        data["cyclic_joints"] = [n for n, c in zip(names, rs0.cyclic) if c]
        data["drift_motor_speed"] = [float(v) for v in rs0.bias_load_speed * rs0.N]
        data["chirp_amplitude_Nm"] = [float(v) for v in rs0.chirp_amplitude]
        data["chirp_amplitude_of_torque_limit"] = [float(v) for v in rs0.chirp_amplitude / rs0.torque_limit]
        done = []
        for seed in a.seeds:
            for rule in rules:
                key = "arm" if rule == "f26" else "arm_search"
                for joint in joints:
                    t = time.monotonic()
                    r = arm_joint(joint, seed, 20.0 if a.quick else None, setups[rule])
                    data[key].append(r)
                    if "refused" in r:
                        print(f"arm ({rule}) {joint} seed {seed}: refused: {r['refused']}", flush=True)
                        continue
                    print(f"arm ({rule}) {joint} seed {seed}: f_ar {r['f_ar']:.3f} ({100 * r['err_f_ar']:+.2f} %), "
                          f"f_r {r['f_r']:.3f} ({100 * r['err_f_r']:+.2f} %) ({time.monotonic() - t:.0f} s)",
                          flush=True)
            done.append(seed)         # written after every seed: a stopped run keeps the seeds it finished
            data["complete"] = done == list(a.seeds)
            path = write_result("ident_arm", data, tables(data), command=cmd, seeds=done, root=a.results)
        print(f"done in {time.monotonic() - t_all:.0f} s: {path}")
        return 0
    tmp = tempfile.TemporaryDirectory(prefix="ident_") if a.work is None else None
    work = Path(tmp.name) if tmp else a.work
    kw = {"speeds": 5, "duration": 20.0} if a.quick else {}
    data = {"truth": true_values(), "single_joint": [], "bounds": BOUNDS, "quick": a.quick}
    rt = {"iterations": a.iterations, "campaigns": []}
    try:
        for seed in a.seeds:
            print(f"single joint, seed {seed}:", flush=True)
            r = excite_and_identify(seed, work / f"seed{seed}", **kw)
            scale = nominal_scale_for(r["yaml"])
            data["single_joint"].append({"seed": seed, "values": r["values"], "nominal_scale": scale})
            print(f"  identified: {', '.join(f'{k} {v:.4g}' for k, v in r['values'].items())}", flush=True)
            c = {"seed": seed, "true": campaign_final("", seed, a.iterations),
                 "identified": campaign_final(scale, seed, a.iterations)}
            if seed == a.seeds[0]:
                c["wrong"] = campaign_final(WRONG_MODEL, seed, a.iterations)
            rt["campaigns"].append(c)
            print(f"  round trip: final RMS true {c['true']['rms_final']:.3e}, identified "
                  f"{c['identified']['rms_final']:.3e} rad", flush=True)
        data["round_trip"] = rt
    finally:
        if tmp:
            tmp.cleanup()
    path = write_result("ident", data, tables(data), command=cmd, seeds=list(a.seeds), root=a.results)
    print(f"done in {time.monotonic() - t_all:.0f} s: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
