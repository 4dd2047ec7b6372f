"""Rounding probes of the ch. 9 arm campaign (docs/ilc_arm.md, "Rounding"; as reproduce_ch8's).

    reproduce_ch9 --rounding-probes [--settings ...] [--iterations 10] [--workers 2]
    python -m flexjoint_ilc.arm.rounding (the same)

Each §10.2 setting runs the 10-iteration twin campaign at noise seed 0 with plan 0 scaled by
(1 + n eps), n in PROBES: a last-bit change like another CPU's or BLAS's rounding. Reported per
setting: TCP RMS at the last iteration as median (min–max) over the probes, the first iteration
whose motor encoder record differs from the unperturbed probe's, and the first (9.12) gain that
differs (joint, gamma_r / gamma_u, the branch of (9.12a) taken). A result that moves with these
probes moves between machines. Writes docs/results/<name>.json/.md (default ch9_rounding), never
ch9_arm.json.
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from .campaign import ArmCampaignConfig, run_arm_campaign
from .experiments import FRICTION_PLANTS, map_jobs
from .trainer import ARM_SETTINGS, ArmTrainerConfig

PROBES = (0, 1, -1, 3, -3)       # ulps on plan 0, as reproduce_ch8's rounding probes
GAIN_TOL = 1e-6                  # two gains "differ" above this (they are continuous in the data)
MATERIAL = 0.05                  # a spread (max/min - 1) above 5 % of the last TCP RMS is material


def _job(args):
    setting, n, iterations, path, overrides, plant = args
    tr = ArmTrainerConfig(setting=setting, reject_growth_factor=math.inf, **overrides)
    cfg = ArmCampaignConfig(name=f"round_{setting}_{n}", path=path, iterations=iterations, base_seed=0,
                            trainer=tr, plan_perturbation_ulps=n, plant_overrides=FRICTION_PLANTS[plant])
    s = run_arm_campaign(cfg, verbose=True)
    keep = ("k", "tcp_rms", "gamma_r", "gamma_u", "ep_settled", "ep2", "q_m_digest", "plan_digest")
    return setting, n, [{k: m[k] for k in keep if k in m} for m in s["iterations"]]


def branch_u(g_u: float, settled: bool) -> str:
    """Which branch of (9.12a) gave gamma_u: the latch, the cap 1, the floor 0.2 or the ratio."""
    if settled:
        return "latch"
    if math.isclose(g_u, 1.0, abs_tol=GAIN_TOL):
        return "cap"
    if math.isclose(g_u, 0.2, abs_tol=GAIN_TOL):
        return "floor"
    return "ratio"


def first_difference(ref: list, other: list) -> dict:
    """First k where the encoder record differs and first k / joint / gain where (9.12) differs."""
    out = {"record_k": None, "gain_k": None}
    for a, b in zip(ref, other):
        if out["record_k"] is None and a.get("q_m_digest") != b.get("q_m_digest"):
            out["record_k"] = a["k"]
        if out["gain_k"] is None and "gamma_r" in a and "gamma_r" in b:
            for name in ("gamma_u", "gamma_r"):
                d = np.abs(np.subtract(a[name], b[name]))
                if d.max() > GAIN_TOL:
                    i = int(np.argmax(d))
                    none = [False] * len(d)
                    st_a, st_b = (a.get("ep_settled") or none)[i], (b.get("ep_settled") or none)[i]
                    out.update(gain_k=a["k"], joint=i + 1, gain=name, ref=float(a[name][i]), probe=float(b[name][i]),
                               branch_ref=branch_u(a["gamma_u"][i], st_a), branch_probe=branch_u(b["gamma_u"][i], st_b),
                               joints_differing=[int(j) + 1 for j in np.flatnonzero(d > GAIN_TOL)])
                    break
    return out


def run(settings, iterations: int = 10, path: str = "ch5_square", workers: int = 1, probes=PROBES,
        load_friction_velocity: str = "motor", **overrides) -> dict:
    """{setting: {probe n: per-iteration metrics}}; overrides go to ArmTrainerConfig, the friction
    variant to the simulated arm (experiments.FRICTION_PLANTS)."""
    if load_friction_velocity not in FRICTION_PLANTS:
        raise ValueError(f"load_friction_velocity must be one of {sorted(FRICTION_PLANTS)}")
    jobs = [(s, n, iterations, path, overrides, load_friction_velocity) for s in settings for n in probes]
    done = map_jobs(_job, jobs, workers)
    runs: dict = {}
    for s, n, its in done:
        runs.setdefault(s, {})[n] = its
    return runs


def summarise(runs: dict) -> dict:
    out = {}
    for s, probes in runs.items():
        last = {n: probes[n][-1]["tcp_rms"] for n in probes}
        v = list(last.values())
        diffs = {n: first_difference(probes[0], probes[n]) for n in probes if n != 0}
        out[s] = {"tcp_last": last, "median": statistics.median(v), "min": min(v), "max": max(v),
                  "spread": max(v) / min(v) - 1.0, "material": max(v) / min(v) - 1.0 > MATERIAL,
                  "first_difference": diffs}
    return out


def orderings_per_probe(summary: dict) -> dict:
    """The §10.2 order of the settings by last TCP RMS in every probe (does it flip?)."""
    probes = sorted({n for s in summary.values() for n in s["tcp_last"]})
    orders = {n: [s for s, _ in sorted(((s, d["tcp_last"][n]) for s, d in summary.items()), key=lambda x: x[1])]
              for n in probes}
    return {"per_probe": {str(n): o for n, o in orders.items()}, "flips": len({tuple(o) for o in orders.values()}) > 1}


def tables(runs: dict, summary: dict) -> dict:
    from flexjoint_sim.results import fmt, md_table
    kl = len(next(iter(next(iter(runs.values())).values()))) - 1       # the last iteration
    rows = []
    for s, d in summary.items():
        fd = [f for f in d["first_difference"].values() if f["gain_k"] is not None]
        rk = [f["record_k"] for f in d["first_difference"].values() if f["record_k"] is not None]
        first = min(fd, key=lambda f: f["gain_k"]) if fd else None
        gtxt = "–" if first is None else (
            f"k = {first['gain_k']}: J{first['joint']} {first['gain']} {fmt(first['ref'])} ({first['branch_ref']}) "
            f"vs {fmt(first['probe'])} ({first['branch_probe']}); joints differing "
            + ",".join(f"J{j}" for j in first["joints_differing"]))
        rows.append([s, fmt(d["tcp_last"][0] * 1e3), f"{fmt(d['median'] * 1e3)} ({fmt(d['min'] * 1e3)}–"
                     f"{fmt(d['max'] * 1e3)})", f"{d['spread']:.1%}", "–" if not rk else f"k = {min(rk)}", gtxt])
    main = md_table(["setting", f"TCP RMS k = {kl}, unperturbed (mm)", f"over {len(PROBES)} probes: median (min–max)",
                     "spread (max/min − 1)", "encoders first differ", "first (9.12) gain that differs"], rows)
    grows = []
    for s, probes in runs.items():
        if ARM_SETTINGS[s][2] != "ch9_eq912":
            continue
        for n, its in probes.items():
            gr, gu = (" · ".join("/".join(f"{x:.2f}" for x in m[g]) for m in its[:4] if g in m)
                      for g in ("gamma_r", "gamma_u"))
            latch = [next((m["k"] for m in its if (m.get("ep_settled") or [False] * 6)[i]), None) for i in range(6)]
            rho1 = np.divide(its[1]["ep2"], its[0]["ep2"]) if len(its) > 1 else []
            grows.append([s, f"{n:+d}", "/".join(f"{x:.3g}" for x in its[0]["ep2"]), "/".join(f"{x:.2f}" for x in rho1),
                          gu, gr, "/".join("–" if k is None else str(k) for k in latch),
                          f"{its[-1]['tcp_rms'] * 1e3:.3f}"])
    gains = md_table(["setting", "probe [ulp]", "‖e_p,0‖₂ J1/…/J6", "ρ_1 = ‖e_p,1‖₂/‖e_p,0‖₂",
                      "γ_u J1/…/J6, updates k = 0 · 1 · 2 · 3", "γ_r J1/…/J6, updates k = 0 · 1 · 2 · 3",
                      "latched at k, J1/…/J6", f"TCP RMS k = {kl} (mm)"], grows)
    order = orderings_per_probe(summary)
    orows = [[f"{int(n):+d}", " < ".join(f"{s} ({fmt(summary[s]['tcp_last'][int(n)] * 1e3)})" for s in o)]
             for n, o in order["per_probe"].items()]
    orders = md_table(["probe [ulp]", f"settings by TCP RMS at k = {kl} (mm), lowest first"], orows)
    return {"spread": main, "gains": gains, "order": orders}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="reproduce_ch9 --rounding-probes", description=__doc__.split("\n\n")[0])
    ap.add_argument("--settings", nargs="+", default=list(ARM_SETTINGS), choices=list(ARM_SETTINGS))
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--path", default="ch5_square")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--load-friction-velocity", choices=sorted(FRICTION_PLANTS), default="motor",
                    help="the simulated arm's load friction (reproduce_ch9 --help); load writes "
                         "ch9_rounding_load_friction unless --name is given")
    ap.add_argument("--name", default=None, help="result name (default ch9_rounding)")
    ap.add_argument("--results", default=None, help="result folder (default docs/results)")
    argv = sys.argv[1:] if argv is None else list(argv)     # recorded in the result's command
    a = ap.parse_args(argv)
    if a.name is None:
        a.name = "ch9_rounding" if a.load_friction_velocity == "motor" else "ch9_rounding_load_friction"
    from flexjoint_sim.results import results_dir, write_result
    t = time.monotonic()
    runs = run(a.settings, a.iterations, a.path, a.workers, load_friction_velocity=a.load_friction_velocity)
    summary = summarise(runs)
    order = orderings_per_probe(summary)
    data = {"runs": {s: {str(n): v for n, v in p.items()} for s, p in runs.items()},
            "summary": {s: dict(d, tcp_last={str(n): v for n, v in d["tcp_last"].items()},
                                first_difference={str(n): v for n, v in d["first_difference"].items()})
                        for s, d in summary.items()},
            "orderings": order, "probes_ulp": list(PROBES), "path": a.path, "iterations": a.iterations,
            "material_spread": MATERIAL}
    if a.load_friction_velocity != "motor":          # ch9_rounding's data stay as they were
        data["plant_overrides"] = FRICTION_PLANTS[a.load_friction_velocity]
    root = Path(a.results) if a.results else results_dir()
    path = write_result(a.name, data, tables(runs, summary),
                        command="reproduce_ch9 --rounding-probes" + ("" if not argv else " " + " ".join(argv)),
                        seeds=[0], root=root)
    print(f"wrote {path} ({time.monotonic() - t:.0f} s)")
    for s, d in summary.items():
        print(f"  {s}: spread {d['spread']:.1%}{' (material)' if d['material'] else ''}")
    print(f"  ordering flips between probes: {order['flips']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
