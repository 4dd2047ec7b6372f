"""identify: a robot's two-mass and friction parameters from its excitation bags, into a robot YAML.

    identify BAG [BAG ...] --out robot.yaml [--report DIR] [--robot single_joint|fanuc_m16ib]
             [--base BASE.yaml] [--residual linear|dB] [--jm JOINT=VALUE ...]

Reads only the bags (iteration bags whose metadata carries an ``identification`` recipe, written by
``excite`` on the twin or by the recorder on the graph / a real robot). Per joint, by name:
static friction map from the constant-velocity legs (spec 01 §8.4), the two-mass fit of the
frequency response (§8.2 with the closed-loop estimate of §8.3; d_m starts from sigma_2 of the
map, step (d)), sigma_0 from the open-loop ramp and step (§8.5). Writes the identified YAML (base
values kept where nothing was identified, listed in the report), report.md with FRF and friction
plots, and identification.json. Exit 2 with the reason when a bag is refused (no excitation,
clipped torques, coherence < 0.5 over the band, not an identification bag, unreadable).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.results import _jsonable
from flexjoint_sim.ident import checks
from flexjoint_sim.ident.checks import IdentRefused
from flexjoint_sim.ident.frf import estimate_frf
from flexjoint_sim.ident.friction_fit import fit_static, sigma0_tests, static_points
from flexjoint_sim.ident.procedure import robot_setup
from flexjoint_sim.ident.twomass_fit import fit_two_mass

from .bagio import BagError, read_iteration
from .cli import identify_parser

__all__ = ["analyse_record", "identify", "main", "JointData"]

ORDER = {"friction_sweep": 0, "frf": 1, "sigma0": 2}     # sigma_2 seeds d_m (§8.2 d); Fs is in the sigma0 recipe


class JointData:
    """The motor-side signals of one joint of one record, taken by name."""

    def __init__(self, rec, rs):
        ident = rec.meta.get("identification")
        if not isinstance(ident, dict) or ident.get("kind") not in ORDER:
            raise IdentRefused(f"{rec.path}: not an identification bag (its iteration metadata has no "
                               f"'identification' recipe: an ordinary ILC iteration?); record one with `excite`")
        self.ident = ident
        self.joint = ident.get("joint")
        names = list(rec.meta.get("joint_names") or [])
        if self.joint not in names:
            raise IdentRefused(f"{rec.path}: excited joint {self.joint!r} is not among the bag's joints {names}")
        i = names.index(self.joint)
        self.Ts = rec.Ts
        self.N = float(rs.N[rs.index(self.joint)])
        try:
            self.q_m = rec.streams[ifc.JOINT_STATES]["position"][:, i] * self.N     # load-side scale -> motor
            self.u = rec.streams[ifc.COMMAND]["effort"][:, i]
        except KeyError as e:
            raise IdentRefused(f"{rec.path}: {e.args[0]} missing: joint_states.position and effort_command.effort "
                               f"are needed") from None
        self.r = rec.plan_effort[:, i]
        lim = rec.meta.get("torque_limit")
        self.limit = float(lim[i]) if isinstance(lim, list) and len(lim) > i else None


def _window(ident, key, n):
    j0, j1 = (int(v) for v in ident[key])
    if not 0 <= j0 < j1 <= n:
        raise IdentRefused(f"recipe window {key} = [{j0}, {j1}) lies outside the record of {n} samples")
    return j0, j1


def analyse_record(rec, rs, *, residual: str = "dB", Jm=None, sigma2=None, nperseg: int | None = None) -> dict:
    """One bag's result: {"kind", "joint", ...fit...}; raises IdentRefused with the reason."""
    d = JointData(rec, rs)
    ident, n = d.ident, d.u.size
    kind = ident["kind"]
    if kind == "frf":
        j0, j1 = _window(ident, "window", n)
        for name, x in (("effort_command", d.u), ("joint_states", d.q_m), ("plan effort", d.r)):
            checks.require_finite(f"{d.joint} {name}", x, j0, j1)
        checks.require_excitation(d.r, j0, j1, d.joint, d.q_m, rs.encoder_resolution)
        checks.require_unclipped(d.u, j0, j1, d.joint, d.limit)
        band = tuple(ident.get("band_hz", (0.5, 50.0)))
        segs = ident.get("segments") or [[j0, j1]]
        L = max(int(b) - int(a) for a, b in segs)
        checks.require_length(L, checks.welch_length(L), d.Ts, band, d.joint)
        nps = nperseg or checks.welch_length(L)
        frf = estimate_frf(d.r, d.u, d.q_m, d.Ts, segs, band, nps)
        checks.require_coherence(frf.f, frf.coherence, band, d.joint)
        fit = fit_two_mass(frf, d.N, Jm=Jm, dm=sigma2, fix_dm=sigma2 is not None, residual=residual)
        w_ar, w_r = fit.model.frequencies_undamped()
        checks.require_two_mass(w_ar / (2 * np.pi), w_r / (2 * np.pi), fit.picks["f_ar_hz"], fit.picks["f_r_hz"],
                                band, d.joint)
        return {"kind": kind, "joint": d.joint, "frf": frf, "fit": fit, "posture": ident.get("posture")}
    if kind == "friction_sweep":
        segs = ident["segments"]
        j0, j1 = min(int(s["j0"]) for s in segs), max(int(s["j1"]) for s in segs)
        if not 0 <= j0 < j1 <= n:
            raise IdentRefused(f"friction windows [{j0}, {j1}) lie outside the record of {n} samples")
        checks.require_finite(f"{d.joint} effort_command", d.u, j0, j1)
        checks.require_finite(f"{d.joint} joint_states", d.q_m, j0, j1)
        for s in segs:
            checks.require_unclipped(d.u, int(s["j0"]), int(s["j1"]), d.joint, d.limit)
        pts = static_points(d.u, d.q_m, segs, d.Ts, gravity=bool(ident.get("gravity")))
        return {"kind": kind, "joint": d.joint, "points": pts, "fit": fit_static(pts)}
    # sigma0 (open loop)
    for key in ("ramp", "step"):
        a, b = int(ident[key]["j0"]), int(ident[key]["j1"])
        if not 0 <= a < b <= n:
            raise IdentRefused(f"sigma0 {key} window [{a}, {b}) lies outside the record of {n} samples")
        checks.require_finite(f"{d.joint} effort_command", d.u, a, b)
        checks.require_unclipped(d.u, a, b, d.joint, d.limit, plateau=False)   # open loop: u = r, constant
    est = sigma0_tests(d.u, d.q_m, d.Ts, ident["ramp"], ident["step"], float(ident["Fs_used"]), rs.encoder_resolution)
    return {"kind": kind, "joint": d.joint, "sigma0": est}


def _read(path):
    try:
        return read_iteration(path, streams=(ifc.JOINT_STATES, ifc.COMMAND))
    except BagError as e:
        raise IdentRefused(str(e)) from None


def identify(bags, robot: str | None = None, base=None, out=None, report=None, residual: str = "dB",
             Jm: dict | None = None, verbose: bool = True, records=None) -> dict:
    """Analyse every bag (or in-memory ``records``), combine per joint, write YAML + report."""
    t_start = time.monotonic()
    recs = list(records or [])
    for k, b in enumerate(bags or []):
        t = time.monotonic()
        recs.append(_read(b))
        if verbose:
            print(f"[{k + 1}/{len(bags)}] read {b} ({recs[-1].N_s} samples, {time.monotonic() - t:.1f} s)", flush=True)
    if not recs:
        raise IdentRefused("no bags given")
    robots = {r.meta.get("robot", "single_joint") for r in recs}
    robot = robot or (robots.pop() if len(robots) == 1 else None)
    if robot is None:
        raise IdentRefused(f"the bags come from different robots {sorted(robots)}; pass --robot")
    rs = robot_setup(robot, base)
    for r in recs:
        if list(r.meta.get("joint_names") or []) != list(rs.joint_names):
            raise IdentRefused(f"{r.path}: joints {r.meta.get('joint_names')} != the robot's {list(rs.joint_names)}")
    recs.sort(key=lambda r: ORDER.get((r.meta.get("identification") or {}).get("kind"), -1))
    joints: dict[str, dict] = {}
    for k, rec in enumerate(recs):
        t = time.monotonic()
        kind = (rec.meta.get("identification") or {}).get("kind", "?")
        joint = (rec.meta.get("identification") or {}).get("joint", "?")
        j = joints.setdefault(joint, {})
        s2 = j["friction_sweep"]["fit"].sigma2 if "friction_sweep" in j else None
        res = analyse_record(rec, rs, residual=residual, Jm=(Jm or {}).get(joint), sigma2=s2)
        res["bag"] = str(rec.path)
        j[kind] = res
        if verbose:
            print(f"[{k + 1}/{len(recs)}] {kind:14s} {joint}: {_one_line(res)} ({time.monotonic() - t:.1f} s)",
                  flush=True)
    result = summarise(robot, rs, joints)
    result["wall_s"] = time.monotonic() - t_start
    if out is not None:
        from flexjoint_sim.ident.robot_yaml import write_identified_yaml
        hdr = (f"Identified by `identify` (flexjoint, spec 01 §8) from {len(recs)} bags:\n"
               + "\n".join(f"  {r.path}" for r in recs)
               + "\nValues not identified are the base YAML's; see the report for intervals.")
        result["changes"] = write_identified_yaml(out, robot, result["yaml_values"], base, hdr)
        result["yaml"] = str(out)
    if report is not None:
        from flexjoint_sim.ident.report import write_report
        write_report(Path(report), result, joints, rs)
    return result


def _one_line(res) -> str:
    if res["kind"] == "frf":
        m, r = res["fit"].model, res["fit"].roots
        return (f"J_m {m.Jm:.4g}, J_l {m.Jl:.4g}, k_j {m.kj:.4g}, f_ar {r['w_ar'] / 2 / np.pi:.3f} Hz, "
                f"f_r {r['w_r'] / 2 / np.pi:.3f} Hz, median coherence {np.median(res['frf'].coherence):.3f}")
    if res["kind"] == "friction_sweep":
        f = res["fit"]
        return f"F_c {f.Fc:.4g}, F_s {f.Fs:.4g}, v_s {f.vs:.4g}, sigma_2 {f.sigma2:.4g} ({f.n_points} legs)"
    s = res["sigma0"]
    return f"sigma_0 ramp {s.ramp:.4g}, step {s.step:.4g} -> {s.value:.4g} N m/rad"


def summarise(robot, rs, joints) -> dict:
    """Per joint: the identified values (what goes into the YAML) with their 95 % intervals."""
    per, yaml_values = {}, {}
    for name in rs.joint_names:
        j = joints.get(name)
        if not j:
            continue
        out, yv = {}, {}
        if "frf" in j:
            fit = j["frf"]["fit"]
            out["two_mass"] = fit.to_dict()
            out["frf"] = j["frf"]["frf"].to_dict()
            yv["two_mass"] = {k: float(getattr(fit.model, k)) for k in ("Jm", "Jl", "kj", "dj", "dm", "dl")}
            if robot == "fanuc_m16ib":
                from flexjoint_sim.fanuc import FanucRobot, load_config
                rob = FanucRobot(load_config())
                q = j["frf"].get("posture")            # the recipe's (any §8.1 rule), else the F26 default
                q = rs.postures[name] if q is None else np.asarray(q, float)
                out["Ml_ii_at_posture"] = float(rob.M_l(q)[rs.index(name), rs.index(name)])
        if "friction_sweep" in j:
            f = j["friction_sweep"]["fit"]
            out["friction"] = f.to_dict()
            out["friction_points"] = j["friction_sweep"]["points"].to_dict()
            yv["friction"] = {"Fc": f.Fc, "Fs": f.Fs, "vs": f.vs, "sigma1": 0.0, "sigma2": f.sigma2}
        if "sigma0" in j:
            out["sigma0"] = j["sigma0"]["sigma0"].to_dict()
            yv.setdefault("friction", {})["sigma0"] = float(j["sigma0"]["sigma0"].value)
        out["bags"] = {k: v["bag"] for k, v in j.items()}
        per[name], yaml_values[name] = out, yv
    return {"robot": robot, "joints": per, "yaml_values": yaml_values}


def _parse_jm(items) -> dict:
    out = {}
    for it in items or []:
        k, eq, v = it.partition("=")
        if not eq:
            raise ValueError(f"--jm takes JOINT=VALUE, got {it!r}")
        out[k.strip()] = float(v)
    return out


def main(argv=None) -> int:
    ap = identify_parser()
    a = ap.parse_args(argv)
    try:
        res = identify(a.bags, a.robot, a.base, a.out, a.report, a.residual, _parse_jm(a.jm))
    except IdentRefused as e:
        print(f"identify refused: {e}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as e:
        print(f"identify failed: {e}", file=sys.stderr)
        return 1
    if a.report:
        Path(a.report).mkdir(parents=True, exist_ok=True)
        (Path(a.report) / "identification.json").write_text(json.dumps(_jsonable(res), indent=1) + "\n")
    print(f"done in {res['wall_s']:.1f} s" + (f": {a.out}" if a.out else "")
          + (f", report {a.report}/report.md" if a.report else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
