"""repro_ch7: seed ch. 7 in simulation, spec 05 C.3 scenarios S7-0 ... S7-4 on the FANUC M-16iB/20.

In process (flexjoint_control.ch7: the FlexibleArm truth plant + the controller node's core with
the DOB / ARC), TCP-1 and its two translated copies, the C.3 model mismatch (payload x 0.8, the
"w.o. payload" friction rows), the saturation and projection cases, every DOB / ARC run both with
B.12.5's gate as written (fade) and with gate_mode hold. Also: the single-axis prototype check of
C.3, the B.8 loop analysis, and a diagnostic set on a friction-free plant (gate off) that isolates
the inner loops from stick-slip. Seeds set the encoder phase (the loop's only noise); tables give
the median and the min-max over the seeds, the acceptance must hold on every seed.

Writes docs/results/ch7.json/.md (flexjoint_sim.results) and, unless --no-plots, PNGs in --out:
motor errors (Fig. 7.10), 3-D TCP paths (Fig. 7.9), spectra (Fig. 7.11), torques (Fig. 7.12),
|S| and |e/d| per joint (B.8).

    repro_ch7 [--seeds 0,1,2] [--jobs 1] [--out out/ch7] [--no-plots] [--no-result] [--quick]
"""
from __future__ import annotations

import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from . import ch7 as C
from . import ch7_analysis as A
from .cli import repro_ch7_parser

VARIANTS = (("S7-0", "PID", "none", None), ("S7-1", "DOB", "dob", "fade"), ("S7-2", "ARC", "arc", "fade"),
            ("S7-1h", "DOB hold", "dob", "hold"), ("S7-2h", "ARC hold", "arc", "hold"))
FAMILIES = {"fade": ("DOB", "ARC"), "hold": ("DOB hold", "ARC hold")}
PATHS = {"TCP-1": 0.0, "TCP-1 -0.25 m": -0.25, "TCP-1 +0.35 m": 0.35}
FRICTION_FREE = {"friction": {"enabled": False}}
THRESH = {"rms_cut_j13": 50.0, "tcp_cut": 30.0, "band_cut": 50.0, "corr": 0.8, "dob_arc": 0.30,
          "recovery": 0.10, "prototype": 0.20, "prototype_corr": 0.99}

_CTX: dict = {}


def _ctx(dx: float, plant: str = "") -> C.Ch7Context:
    key = (dx, plant)
    if key not in _CTX:
        _CTX[key] = C.Ch7Context(dx, plant_overrides=FRICTION_FREE if plant == "friction_free" else None)
    return _CTX[key]


def _summary(r: dict) -> dict:
    m = C.metrics(r)
    return {k: m[k] for k in ("motor_rms", "motor_max", "tcp_rms", "tcp_max", "band_rms", "sat_samples")}


def _run(ctx, rejection, gate_mode, seed, **kw) -> dict:
    ov = dict(kw.pop("overrides", {}))
    if gate_mode is not None:
        ov["gate_mode"] = gate_mode
    return C.Ch7Runner(C.Ch7Setup(rejection, dx=ctx.key[0], seed=seed, rejection_overrides=ov, **kw), ctx).run()


def run_seed(seed: int, quick: bool = False, keep_logs: bool = False, verbose: bool = True) -> dict:
    """Every scenario of one seed -> summary numbers (and the TCP-1 logs when keep_logs)."""
    out = {"seed": seed, "paths": {}, "torque": {}, "s74a": {}, "s74b": {}, "diag": {}, "logs": {}}
    t0 = time.monotonic()

    def say(msg):
        if verbose:
            print(f"  [seed {seed}] {time.monotonic() - t0:6.1f} s  {msg}", flush=True)

    for pname, dx in (list(PATHS.items())[:1] if quick else PATHS.items()):
        ctx = _ctx(dx)
        runs = {}
        for sid, label, rej, gm in VARIANTS:
            runs[label] = _run(ctx, rej, gm, seed)
        out["paths"][pname] = {"m_n2": ctx.m_n2_range(), "runs": {k: _summary(v) for k, v in runs.items()}}
        if dx == 0.0:
            for label in runs:
                if label != "PID":
                    tm, tl = C.torque_match(runs[label], runs["PID"]), C.torque_match_lowpass(runs[label], runs["PID"])
                    out["torque"][label] = {"corr": tm["corr"], "rms_diff": tm["rms_diff"], "samples": tm["samples"],
                                            "corr_lowpass": tl["corr"]}
            if keep_logs:
                out["logs"] = {k: {f: v["log"][f] for f in ("e", "tau_pid", "tau_int", "gate")} | {"tcp": v["tcp"]}
                               for k, v in runs.items()}
                out["logs"]["_"] = {"t": runs["PID"]["t"], "tcp_d": runs["PID"]["tcp_d"], "N": runs["PID"]["N"]}
            ref = runs
        say(f"{pname}: 5 runs")
        if quick:
            return out
    ctx = _ctx(0.0)
    for label, gm in (("ARC", "fade"), ("ARC hold", "hold")):                    # S7-4a
        r = _run(ctx, "arc", gm, seed, bound_scale=0.25)
        out["s74a"][label] = _projection(r, ctx)
    say("S7-4a: 2 runs")
    s74b = [(label, rej, gm, {}) for _, label, rej, gm in VARIANTS]
    s74b += [("DOB, no anti-windup", "dob", "fade", {"antiwindup": False}),
             ("ARC, no anti-windup", "arc", "fade", {"antiwindup": False})]
    for label, rej, gm, ov in s74b:                                              # S7-4b
        r = _run(ctx, rej, gm, seed, torque_limit_ff_factor=1.2, overrides=ov)
        eps = C.recovery(r, ref[label.split(",")[0]])
        ev = [e for e in eps if e["evaluated"]]
        out["s74b"][label] = {"summary": _summary(r), "episodes": eps,
                              "worst_ratio": max((e["ratio"] for e in ev), default=None),
                              "in_bounds": bool(np.all(r["log"]["d_hat"] <= r["d_max"] + 1e-12)
                                                and np.all(r["log"]["d_hat"] >= r["d_min"] - 1e-12)),
                              "torque_limit": r["torque_limit"]}
    say(f"S7-4b: {len(s74b)} runs")
    ctxf = _ctx(0.0, "friction_free")
    for sid, label, rej, gm in VARIANTS[:3]:                                     # diagnostic
        r = _run(ctxf, rej, "fade", seed, overrides={"gate_v_off": 0.0, "gate_v_on": 0.0}) if rej != "none" \
            else _run(ctxf, rej, None, seed)
        out["diag"][label] = _summary(r)
        if rej == "none":
            rp = r
        else:
            out["diag"][label]["corr"] = C.torque_match(r, rp)["corr"]
    say("diagnostic (friction-free plant, gate off): 3 runs")
    return out


def _finite(x):
    """JSON has no inf: non-finite floats -> None (the tables print them before this)."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, np.ndarray):
        return _finite(x.tolist())
    if isinstance(x, (float, np.floating)) and not np.isfinite(x):
        return None
    return x


def _projection(r: dict, ctx) -> dict:
    """S7-4a: d_hat_l in [d_m, d_M] at every sample; where it sits at a bound with the gate open,
    K_s |p| against |d_l - d_M| (both below 2 Hz), median ratio per joint."""
    dh, lo, hi = r["log"]["d_hat"], r["d_min"], r["d_max"]
    inb = bool(np.all(dh <= hi + 1e-12) and np.all(dh >= lo - 1e-12))
    Ts = float(r["t"][1] - r["t"][0])
    dl = C.lowpass(C.residual_disturbance(r, ctx.ff), Ts)
    p = C.lowpass(r["log"]["p"], Ts)
    w = C.window_mask(r["t"])
    frac, ratio = [], []
    for i in range(dh.shape[1]):
        at = w & (r["gate"][:, i] >= 1) & ((np.abs(dh[:, i] - hi[i]) < 1e-12) | (np.abs(dh[:, i] - lo[i]) < 1e-12))
        frac.append(float(at.sum() / max(1, (w & (r["gate"][:, i] >= 1)).sum())))
        b = np.where(dh[:, i] > 0, hi[i], lo[i])
        out_ = at & (np.abs(dl[:, i] - b) > 0.2 * abs(hi[i]))
        ratio.append(float(np.median(r["ks"][i] * np.abs(p[out_, i]) / np.abs(dl[out_, i] - b[out_])))
                     if out_.sum() > 50 else None)
    return {"in_bounds": inb, "at_bound_fraction": frac, "p_ratio_median": ratio, "d_max": hi}


# --------------------------------------------------------------------------------- aggregation
def _stack(seeds: list[dict], getter):
    return np.array([np.asarray(getter(s), dtype=float) for s in seeds])


def _cut(base, x):
    return 100.0 * (1.0 - np.asarray(x) / np.asarray(base))


def cell(values, digits: int = 3, scale: float = 1.0) -> str:
    """median (min-max) over seeds; one number when they agree to the shown digits."""
    from flexjoint_sim.results import fmt
    v = np.asarray(values, dtype=float) * scale
    if v.size == 0 or np.all(np.isnan(v)):
        return "–"
    med, lo, hi = np.nanmedian(v), np.nanmin(v), np.nanmax(v)
    a, b, c = fmt(med, digits), fmt(lo, digits), fmt(hi, digits)
    return a if b == c else f"{a} ({b}…{c})"


def aggregate(seeds: list[dict], proto: dict, ana: dict) -> dict:
    """Numbers behind every table, per seed and aggregated; acceptance per gate family."""
    paths = list(seeds[0]["paths"])
    data = {"seeds": [s["seed"] for s in seeds], "paths": {}, "torque": {}, "s74a": {}, "s74b": {}, "diag": {}}
    for p in paths:
        runs = seeds[0]["paths"][p]["runs"]
        base = {k: _stack(seeds, lambda s, k=k: s["paths"][p]["runs"]["PID"][k]) for k in runs["PID"]}
        d = {"m_n2": seeds[0]["paths"][p]["m_n2"], "runs": {}}
        for label in runs:
            v = {k: _stack(seeds, lambda s, k=k: s["paths"][p]["runs"][label][k]) for k in runs[label]}
            for k in ("motor_rms", "motor_max", "tcp_rms", "tcp_max", "band_rms"):
                v[k + "_cut"] = _cut(base[k], v[k])
            d["runs"][label] = v
        data["paths"][p] = d
    if seeds[0]["torque"]:
        for label in seeds[0]["torque"]:
            data["torque"][label] = {k: _stack(seeds, lambda s, k=k: s["torque"][label][k])
                                     for k in ("corr", "corr_lowpass", "rms_diff")}
    for key in ("s74a", "s74b", "diag"):
        for label in seeds[0][key]:
            data[key][label] = [s[key][label] for s in seeds]
    data["prototype"] = proto
    data["analysis"] = ana
    data["acceptance"] = {fam: acceptance(data, fam) for fam in FAMILIES}
    return data


def _pj(values, digits: int = 0) -> str:
    """Per-joint numbers as 'a/b/c/...' (J1...J6), nan as '–'."""
    return "/".join("–" if not np.isfinite(v) else f"{v:.{digits}f}" for v in np.asarray(values, float))


def acceptance(data: dict, fam: str) -> list[dict]:
    """Issue 14 items 1-8 (C.3 orderings), measured over every seed."""
    dob, arc = FAMILIES[fam]
    items = []
    tcp1 = data["paths"].get("TCP-1")

    def add(no, text, measured, holds):
        items.append({"item": no, "statement": text, "measured": measured, "holds": bool(holds)})

    def motor_item(pd):
        rr = {lab: pd["runs"][lab] for lab in (dob, arc)}
        every = all(np.all(r["motor_rms_cut"] > 0) and np.all(r["motor_max_cut"] > 0) for r in rr.values())
        j13 = min(float(np.min(r["motor_rms_cut"][:, :3])) for r in rr.values())
        worst = "; ".join(f"{lab} {_pj(np.min(r['motor_rms_cut'], axis=0))}" for lab, r in rr.items())
        mx = "; ".join(f"{lab} {_pj(np.min(r['motor_max_cut'], axis=0))}" for lab, r in rr.items())
        return (every and j13 >= THRESH["rms_cut_j13"],
                f"RMS cut J1-J6 (%, worst seed): {worst}; max cut: {mx}")

    def tcp_item(pd):
        rr = [pd["runs"][lab] for lab in (dob, arc)]
        cut = min(float(np.min(r["tcp_rms_cut"])) for r in rr)
        mx = min(float(np.min(r["tcp_max_cut"])) for r in rr)
        return cut >= THRESH["tcp_cut"] and mx > 0, f"TCP RMS cut min {cut:.0f} %, max-error cut min {mx:.0f} %"

    if tcp1:
        ok, txt = motor_item(tcp1)
        add(1, "DOB and ARC cut RMS and max motor error of every joint; RMS >= 50 % on J1-J3", txt, ok)
        ok, txt = tcp_item(tcp1)
        add(2, "TCP RMS error cut >= 30 % (and max reduced)", txt, ok)
        bmin = min(float(np.min(tcp1["runs"][lab]["band_rms_cut"])) for lab in (dob, arc))
        band = "; ".join(f"{lab} {_pj(np.min(tcp1['runs'][lab]['band_rms_cut'], axis=0))}" for lab in (dob, arc))
        add(3, "0-2 Hz motor-error content cut >= 50 % (every joint)", f"cut J1-J6 (%, worst seed): {band}",
            bmin >= THRESH["band_cut"])
        if data["torque"]:
            c = {lab: np.min(data["torque"][lab]["corr"], axis=0) for lab in (dob, arc)}
            cl = {lab: np.min(data["torque"][lab]["corr_lowpass"], axis=0) for lab in (dob, arc)}
            cmin = min(float(np.min(v[:3])) for v in c.values())
            add(4, "tau_int correlates with the PID-only tau_pid >= 0.8 on J1-J3 (gate open)",
                "J1-J6, worst seed, raw (spec): " + "; ".join(f"{k} {_pj(v, 2)}" for k, v in c.items())
                + "; below 2 Hz: " + "; ".join(f"{k} {_pj(v, 2)}" for k, v in cl.items()), cmin >= THRESH["corr"])
        ratio = tcp1["runs"][dob]["motor_rms"] / tcp1["runs"][arc]["motor_rms"]
        dev = float(np.max(np.abs(ratio - 1.0)))
        add(5, "DOB and ARC motor RMS within +-30 % of each other", f"largest deviation of DOB/ARC from 1: {dev:.2f} "
            f"(median ratio J1-J6 {_pj(np.median(ratio, axis=0), 2)})", dev <= THRESH["dob_arc"])
    tr = [p for p in data["paths"] if p != "TCP-1"]
    if tr:
        oks, txts = [], []
        for p in tr:
            a, ta = motor_item(data["paths"][p])
            b, tb = tcp_item(data["paths"][p])
            lo, hi = data["paths"][p]["m_n2"]
            oks.append(a and b)
            txts.append(f"{p} (M_n2 {lo:.0f}-{hi:.0f} kg m^2): {ta}; {tb}")
        add(6, "items 1-2 hold on both translated paths", " | ".join(txts), all(oks))
    if data["s74b"]:
        inb = all(e["in_bounds"] for e in data["s74a"].get(arc, []))
        inb_b = all(s["in_bounds"] for s in data["s74b"][arc])
        worst, parts = {}, []
        for lab in ("PID", dob, arc):
            ratios = [e["ratio"] for s in data["s74b"][lab] for e in s["episodes"] if e["evaluated"]]
            n_ep = sum(len(s["episodes"]) for s in data["s74b"][lab])
            worst[lab] = max(ratios) if ratios else float("nan")
            parts.append(f"{lab} {worst[lab]:.2f} ({n_ep} episodes)")
        ok = inb and inb_b and all(np.isfinite(w) and w <= THRESH["recovery"] for w in worst.values())
        add(7, "saturation: estimate in bounds; error within 10 % of the unsaturated run 0.5 s after each episode",
            f"ARC estimate in bounds (S7-4a and S7-4b): {'yes' if inb and inb_b else 'no'}; worst deviation / "
            f"unsaturated peak error: " + ", ".join(parts), ok)
    pr = data["prototype"]
    rel = {k: pr["measured"][k] / pr["reference"][k] - 1 for k in ("PID", "PID+DOB", "PID+ARC")}
    ok = (all(abs(v) <= THRESH["prototype"] for v in rel.values())
          and min(pr["corr"].values()) >= THRESH["prototype_corr"])
    add(8, "single-axis prototype check within 20 % (PID 4.74e-5, DOB 1.22e-5, ARC 1.18e-5 rad), corr >= 0.99",
        "RMS " + ", ".join(f"{k} {pr['measured'][k]:.3g} ({100 * v:+.0f} %)" for k, v in rel.items())
        + f"; corr DOB {pr['corr']['dob']:.4f}, ARC {pr['corr']['arc']:.4f}", ok)
    return items


def prototype_check() -> dict:
    r = {k: C.single_axis(k) for k in ("none", "dob", "arc")}
    q = {k: C.single_axis(k, encoder_counts=20000) for k in ("none", "dob", "arc")}
    corr = lambda x, k: float(np.corrcoef(x[k]["tau_int"], x["none"]["tau_pid"])[0, 1])   # noqa: E731
    lab = {"none": "PID", "dob": "PID+DOB", "arc": "PID+ARC"}
    return {"reference": {k: C.PROTOTYPE[k] for k in ("PID", "PID+DOB", "PID+ARC")},
            "measured": {lab[k]: v["rms"] for k, v in r.items()},
            "corr": {"dob": corr(r, "dob"), "arc": corr(r, "arc")},
            "quantised_20000": {lab[k]: v["rms"] for k, v in q.items()},
            "quantised_corr": {"dob": corr(q, "dob"), "arc": corr(q, "arc")},
            "setup": "two-mass testbed (Table 2.1), regulation at q_md = 0, 10 s (one common period of both "
                     "disturbances), gate off, exact motor angle"}


def analysis(inertia: dict) -> dict:
    """B.8 numbers for the controller's nominal model, two-mass plant at nominal and extreme inertias."""
    ctx = _ctx(0.0)
    scales = np.column_stack([inertia["min"] / ctx.nom.Jl, inertia["max"] / ctx.nom.Jl])
    res = A.analyse(ctx.nom, ctx.gains, Jl_scales=scales, freqs_hz=(0.5, 1.0, 2.0))
    out = {}
    for i, per in res.items():
        row = {"design": per["design"]}
        for st in A.SETTINGS:
            f = per[st]["two_mass_nominal"]
            row[st] = {k: f[k] for k in ("crossover_rad_s", "phase_margin_deg", "gain_margin_db", "bandwidth_rad_s",
                                         "peak_S", "min_damping", "stable")}
            row[st]["min_damping_all_inertias"] = per[st]["min_damping_two_mass"]
            row[st]["stable_all_inertias"] = per[st]["stable_all"]
            row[st]["e_d_at_hz"] = dict(zip(("0.5", "1.0", "2.0"), per[st]["e_d_at"].tolist()))
            row[st]["Jl_scales"] = per[st]["Jl_scales"]
        out[i] = row
    return out


def inertia_extremes(quick: bool) -> dict:
    """Per joint, min / max of diag M_l(q) along the three paths (true plant)."""
    lo, hi = None, None
    for dx in (list(PATHS.values())[:1] if quick else PATHS.values()):
        ctx = _ctx(dx)
        d = np.array([np.diag(ctx.robot.M_l(q)) for q in ctx.ff.q_ld[::20]])
        lo = d.min(0) if lo is None else np.minimum(lo, d.min(0))
        hi = d.max(0) if hi is None else np.maximum(hi, d.max(0))
    return {"min": lo, "max": hi}


# --------------------------------------------------------------------------------------- tables
def tables(data: dict) -> dict:
    from flexjoint_sim.results import fmt, md_table
    J = [f"J{i + 1}" for i in range(6)]
    T = {}
    tcp1 = data["paths"].get("TCP-1")
    labels = list(tcp1["runs"])
    rows = []
    for lab in labels:
        r = tcp1["runs"][lab]
        rows.append([lab, "RMS"] + [cell(r["motor_rms"][:, i], scale=1e6) for i in range(6)])
        rows.append([lab, "max"] + [cell(r["motor_max"][:, i], scale=1e6) for i in range(6)])
    T["motor"] = md_table(["setting", "index"] + [f"{j} (µrad)" for j in J], rows)
    rows = []
    for lab in labels[1:]:
        r = tcp1["runs"][lab]
        rows.append([lab, "RMS"] + [cell(r["motor_rms_cut"][:, i], 2) for i in range(6)])
        rows.append([lab, "max"] + [cell(r["motor_max_cut"][:, i], 2) for i in range(6)])
        rows.append([lab, "0-2 Hz RMS"] + [cell(r["band_rms_cut"][:, i], 2) for i in range(6)])
    T["cuts"] = md_table(["setting", "cut vs PID (%)"] + J, rows)
    rows = [[lab, cell(tcp1["runs"][lab]["tcp_rms"], scale=1e3), cell(tcp1["runs"][lab]["tcp_max"], scale=1e3),
             "–" if lab == "PID" else cell(tcp1["runs"][lab]["tcp_rms_cut"], 2),
             "–" if lab == "PID" else cell(tcp1["runs"][lab]["tcp_max_cut"], 2)] for lab in labels]
    T["tcp"] = md_table(["setting", "TCP RMS (mm)", "TCP max (mm)", "RMS cut (%)", "max cut (%)"], rows)
    rows = [[lab, "0-2 Hz RMS (µrad)"] + [cell(tcp1["runs"][lab]["band_rms"][:, i], scale=1e6) for i in range(6)]
            for lab in labels]
    T["band"] = md_table(["setting", "index"] + J, rows)
    if data["torque"]:
        rows = []
        for lab, d in data["torque"].items():
            rows.append([lab, "corr (raw)"] + [cell(d["corr"][:, i], 2) for i in range(6)])
            rows.append([lab, "corr (< 2 Hz)"] + [cell(d["corr_lowpass"][:, i], 2) for i in range(6)])
            rows.append([lab, "RMS diff (N m)"] + [cell(d["rms_diff"][:, i]) for i in range(6)])
        T["torque"] = md_table(["tau_int of", "vs tau_pid of PID"] + J, rows)
    rows = []
    for p, d in data["paths"].items():
        lo, hi = d["m_n2"]
        for lab in labels[1:]:
            r = d["runs"][lab]
            rows.append([p, f"{fmt(lo)}–{fmt(hi)}", lab] + [cell(r["motor_rms_cut"][:, i], 2) for i in range(6)]
                        + [cell(r["tcp_rms_cut"], 2)])
    T["paths"] = md_table(["path", "M_n2 (kg m²)", "setting"] + [f"{j} RMS cut (%)" for j in J]
                          + ["TCP RMS cut (%)"], rows)
    if data["s74a"]:
        rows = []
        for lab, runs in data["s74a"].items():
            rows.append([lab, "yes" if all(r["in_bounds"] for r in runs) else "no"]
                        + [cell([r["at_bound_fraction"][i] for r in runs], 2, 100) for i in range(6)]
                        + [cell([np.nan if r["p_ratio_median"][i] is None else r["p_ratio_median"][i] for r in runs], 2)
                           for i in range(6)])
        T["projection"] = md_table(["S7-4a (d_M x 0.25)", "d̂ in bounds"] + [f"{j} at bound (%)" for j in J]
                                   + [f"{j} K_s p / (d_l - d_M)" for j in J], rows)
    if data["s74b"]:
        rows = []
        for lab, runs in data["s74b"].items():
            eps = [e for r in runs for e in r["episodes"]]
            joints = sorted({e["joint"] for e in eps})
            worst = [r["worst_ratio"] for r in runs if r["worst_ratio"] is not None]
            per_j = []
            for i in range(6):
                v = [e["ratio"] for e in eps if e["joint"] == i + 1 and e["evaluated"]]
                per_j.append(fmt(max(v), 2) if v else "–")
            rows.append([lab, cell([r["summary"]["sat_samples"] for r in runs], 3),
                         ", ".join(f"J{j}" for j in joints) or "–", str(len(eps)),
                         cell(worst, 2) if worst else "–"] + per_j
                        + [cell([r["summary"]["tcp_rms"] for r in runs], scale=1e3)])
        T["saturation"] = md_table(["S7-4b (tau_max = 1.2 max abs tau_ff)", "saturated samples", "joints",
                                    "episodes (all seeds)", "worst deviation / peak error"]
                                   + [f"{j} worst" for j in J] + ["TCP RMS (mm)"], rows)
    if data["diag"]:
        rows = []
        base = np.array([d["motor_rms"] for d in data["diag"]["PID"]])
        for lab, runs in data["diag"].items():
            m = np.array([d["motor_rms"] for d in runs])
            rows.append([lab] + [cell(m[:, i], scale=1e6) for i in range(6)]
                        + ["–" if lab == "PID" else cell(_cut(base[:, i], m[:, i]), 2) for i in range(3)]
                        + ["–" if lab == "PID" else cell([d["corr"][i] for d in runs], 2) for i in range(3)])
        T["friction_free"] = md_table(["setting"] + [f"{j} RMS (µrad)" for j in J] + [f"{j} cut (%)" for j in J[:3]]
                                      + [f"{j} corr" for j in J[:3]], rows)
    pr = data["prototype"]
    rows = [[k, fmt(pr["reference"][k]), fmt(pr["measured"][k]),
             f"{100 * (pr['measured'][k] / pr['reference'][k] - 1):+.0f}", fmt(pr["quantised_20000"][k])]
            for k in ("PID", "PID+DOB", "PID+ARC")]
    rows.append(["corr DOB / ARC", "0.997 / 0.999", f"{pr['corr']['dob']:.4f} / {pr['corr']['arc']:.4f}", "–",
                 f"{pr['quantised_corr']['dob']:.3f} / {pr['quantised_corr']['arc']:.3f}"])
    T["prototype"] = md_table(["single axis", "prototype (C.3)", "measured", "diff (%)", "20000-count encoder"], rows)
    rows = []
    for i, row in data["analysis"].items():
        for st in A.SETTINGS:
            a = row[st]
            rows.append([f"J{int(i) + 1}", st, fmt(a["crossover_rad_s"]), fmt(a["phase_margin_deg"]),
                         fmt(a["gain_margin_db"]), fmt(a["bandwidth_rad_s"]), fmt(a["peak_S"]),
                         fmt(a["min_damping_all_inertias"]), "yes" if a["stable_all_inertias"] else "no",
                         fmt(a["e_d_at_hz"]["0.5"]), fmt(a["e_d_at_hz"]["2.0"])])
    T["analysis"] = md_table(["joint", "setting", "crossover (rad/s)", "phase margin (°)", "gain margin (dB)",
                              "bandwidth of T (rad/s)", "peak abs S", "min damping (inertia range)",
                              "stable (inertia range)", "abs e/d at 0.5 Hz (rad/N m)", "abs e/d at 2 Hz"], rows)
    for fam, items in data["acceptance"].items():
        T[f"acceptance_{fam}"] = md_table(["item", "statement", "measured", "holds"],
                                          [[str(it["item"]), it["statement"], it["measured"], it["holds"]]
                                           for it in items])
    return T


# ---------------------------------------------------------------------------------------- plots
def plots(seed0: dict, data: dict, folder: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    folder.mkdir(parents=True, exist_ok=True)
    logs = seed0["logs"]
    meta = logs["_"]
    t, N = meta["t"], meta["N"]
    w = C.window_mask(t)
    show = ("PID", "DOB", "ARC", "DOB hold", "ARC hold")
    out = []
    fig, ax = plt.subplots(6, 1, figsize=(10, 13), sharex=True)
    for i in range(6):
        for lab in show:
            ax[i].plot(t[w], logs[lab]["e"][w, i] / N[i] * 1e3, lw=0.7, label=lab)
        ax[i].set_ylabel(f"J{i + 1} e/N (mrad)")
        ax[i].grid(alpha=0.3)
    ax[0].legend(ncol=5, fontsize=8)
    ax[-1].set_xlabel("t (s)")
    fig.suptitle("Motor error, load-side scale (cf. seed Fig. 7.10), TCP-1, seed %d" % seed0["seed"])
    fig.tight_layout()
    out.append(folder / "motor_error.png")
    fig.savefig(out[-1], dpi=100)
    plt.close(fig)
    fig = plt.figure(figsize=(14, 5))
    gain = 100.0
    pd = meta["tcp_d"]
    for n, lab in enumerate(("PID", "DOB", "ARC")):
        a3 = fig.add_subplot(1, 3, n + 1, projection="3d")
        pa = pd + gain * (logs[lab]["tcp"] - pd)
        a3.plot(pd[w, 0], pd[w, 1], pd[w, 2], "k-", lw=1, label="reference")
        a3.plot(pa[w, 0], pa[w, 1], pa[w, 2], "r-", lw=0.7, label=f"actual (error x{gain:.0f})")
        a3.set_title(lab)
        a3.set_xlabel("x (m)")
        a3.set_ylabel("y (m)")
        a3.set_zlabel("z (m)")
        if n == 0:
            a3.legend(fontsize=8)
    fig.suptitle("TCP path, reference vs actual from FK of the true load angles (cf. seed Fig. 7.9)")
    out.append(folder / "tcp_path.png")
    fig.savefig(out[-1], dpi=100)
    plt.close(fig)
    fig, ax = plt.subplots(2, 3, figsize=(14, 7), sharex=True)
    Ts = float(t[1] - t[0])
    for i in range(6):
        a = ax.flat[i]
        for lab in ("PID", "DOB", "ARC", "DOB hold", "ARC hold"):
            f, S = C.amplitude_spectrum(logs[lab]["e"][w, i:i + 1] / N[i], Ts)
            sel = f <= 6.0
            a.plot(f[sel], S[sel, 0] * 1e6, lw=0.9, label=lab)
        a.axvline(C.BAND_HZ, color="k", lw=0.5, ls=":")
        a.set_title(f"J{i + 1}")
        a.set_xlabel("f (Hz)")
        a.set_ylabel("amplitude (µrad)")
        a.grid(alpha=0.3)
    ax.flat[0].legend(fontsize=8)
    fig.suptitle("Single-sided amplitude spectrum of e/N, t in [1.5, 6] s (cf. seed Fig. 7.11); "
                 "0-2 Hz band left of the line")
    fig.tight_layout()
    out.append(folder / "spectrum.png")
    fig.savefig(out[-1], dpi=100)
    plt.close(fig)
    fig, ax = plt.subplots(6, 1, figsize=(10, 13), sharex=True)
    for i in range(6):
        ax[i].plot(t[w], logs["PID"]["tau_pid"][w, i], lw=0.4, color="0.6", label="tau_pid (PID run)")
        ax[i].plot(t[w], C.lowpass(logs["PID"]["tau_pid"], Ts)[w, i], lw=1.0, color="k", label="tau_pid < 2 Hz")
        for lab in ("DOB", "ARC", "DOB hold", "ARC hold"):
            ax[i].plot(t[w], logs[lab]["tau_int"][w, i], lw=0.8, label=f"tau_int {lab}")
        ax[i].set_ylabel(f"J{i + 1} (N m)")
        ax[i].grid(alpha=0.3)
    ax[0].legend(ncol=3, fontsize=7)
    ax[-1].set_xlabel("t (s)")
    fig.suptitle("PID-only feedback torque vs the inner loops' torque (cf. seed Fig. 7.12)")
    fig.tight_layout()
    out.append(folder / "torques.png")
    fig.savefig(out[-1], dpi=100)
    plt.close(fig)
    ctx = _ctx(0.0)
    wv = np.logspace(-1, 3, 600)
    fig, ax = plt.subplots(2, 6, figsize=(20, 6.5), sharex=True)
    for i in range(6):
        b = A.bode_data(ctx.nom, ctx.gains, i, wv)
        for st, d in b.items():
            ax[0, i].loglog(wv, d["S"], label=st)
            ax[1, i].loglog(wv, d["e_d"], label=st)
        ax[0, i].set_title(f"J{i + 1}")
        ax[1, i].set_xlabel("w (rad/s)")
        for a in ax[:, i]:
            a.grid(alpha=0.3, which="both")
    ax[0, 0].set_ylabel("|S| (two-mass plant)")
    ax[1, 0].set_ylabel("|e/d| (rad/N m)")
    ax[0, 0].legend(fontsize=8)
    fig.suptitle("B.8: sensitivity and disturbance-to-error maps per joint (controller's nominal model)")
    fig.tight_layout()
    out.append(folder / "loops.png")
    fig.savefig(out[-1], dpi=100)
    plt.close(fig)
    return out


# ----------------------------------------------------------------------------------------- main
def _seed_job(args):
    seed, quick, keep = args
    return run_seed(seed, quick, keep)


def main(argv=None) -> int:
    ap = repro_ch7_parser()
    a = ap.parse_args(argv)
    try:
        seeds = [int(s) for s in a.seeds.split(",") if s.strip()]
    except ValueError:
        ap.error(f"--seeds must be integers, got {a.seeds!r}")
    if not seeds or a.jobs < 1:
        ap.error("need at least one seed and --jobs >= 1")
    t0 = time.monotonic()
    print(f"repro_ch7: C.3 scenarios on the FANUC M-16iB/20, seeds {seeds} ({a.jobs} process(es))", flush=True)
    jobs = [(s, a.quick, i == 0) for i, s in enumerate(seeds)]
    if a.jobs > 1:
        with ProcessPoolExecutor(max_workers=a.jobs) as ex:
            res = list(ex.map(_seed_job, jobs))
    else:
        res = [_seed_job(j) for j in jobs]
    print("  single-axis prototype check, B.8 analysis ...", flush=True)
    proto = prototype_check()
    ana = analysis(inertia_extremes(a.quick))
    data = aggregate(res, proto, ana)
    T = tables(data)
    for name in ("motor", "cuts", "tcp", "torque", "prototype"):
        if name in T:
            print(f"\n## {name}\n\n{T[name]}")
    for fam in FAMILIES:
        print(f"\n## acceptance ({fam})\n\n{T['acceptance_' + fam]}")
    if not a.no_plots:
        for p in plots(res[0], data, Path(a.out)):
            print(f"wrote {p}")
    if not (a.no_result or a.quick):
        from flexjoint_sim.results import write_result
        cmd = ["repro_ch7"] + list(argv if argv is not None else sys.argv[1:])
        path = write_result("ch7", _finite(data), T, command=cmd, seeds=seeds)
        print(f"wrote {path}")
    print(f"done in {time.monotonic() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
