"""repro_ch6: reproduce seed ch. 6 Table 6.1 in simulation (spec 05 C.2, scenarios S6-0 ... S6-4).

Runs the in-process loop (flexjoint_control.ch6.Ch6Runner: the plant core, the controller node's
core and its KKF-AG) for K back-to-back executions of the SJ-1 trajectory per variant, prints the
improvement table beside the seed's numbers, the required orderings, the convergence figures, and
writes summary.json and three PNGs (tracking errors, friction estimates, parameter convergence)
into --out.

    repro_ch6 [--executions 10] [--out out/ch6] [--load-angle both|kkf|truth] [--literal] [--no-plots]
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from flexjoint_sim.results import ROUNDING_PROBES

from .ch6 import (INDEX_NAMES, INDICES, TABLE_6_1, Ch6Runner, Ch6Setup, check_orderings, convergence,
                  improvements, plateau_execution)
from .cli import repro_ch6_parser
from .friction import FrictionConfig

VARIANTS = (("S6-0", "none"), ("S6-1", "ff_coulomb"), ("S6-2", "fb_adaptive"), ("S6-3", "ff_adaptive"),
            ("S6-4", "hybrid"))


def run_set(executions: int, literal: bool, load_angle: str, overrides: dict, trajectory: str,
            comps=None, verbose=True, hybrid_sources=("kkf",), seed: int = 0, probe_ulps: int = 0) -> dict[str, dict]:
    """One result per variant label; the hybrid once per load-angle source ('Hybrid' = the first).
    seed: the plant's noise seed (IMU noise: only the hybrid's KKF-AG sees it); probe_ulps: the plan
    scaled by (1 + n eps), a last-bit change like another CPU's rounding (results mode)."""
    from .ch6 import sj_trajectory
    q_kw = {}
    if probe_ulps:
        x, n_ex = sj_trajectory(trajectory, 1e-3, executions)
        q_kw = {"q_ld": x[0] * (1.0 + probe_ulps * np.finfo(float).eps), "execution_length_s": n_ex * 1e-3}
    res = {}
    for sid, comp in VARIANTS:
        if comps is not None and comp not in comps:
            continue
        if literal and comp in ("fb_adaptive", "ff_adaptive", "hybrid"):
            fc, sid = FrictionConfig.literal_seed(compensation=comp), sid + "L"
        else:
            fc = FrictionConfig(compensation=comp)
        sources = hybrid_sources if comp == "hybrid" else (load_angle,)
        for i, src in enumerate(sources):
            t0 = time.monotonic()
            r = Ch6Runner(Ch6Setup(fc, executions=executions, load_angle_source=src, sim_overrides=overrides,
                                   trajectory=trajectory, seed=seed, **q_kw)).run()
            label = r["label"] if (comp != "hybrid" or i == 0) else f"Hybrid[{src}]"
            r["scenario"], r["config"] = sid, fc.to_dict()
            res[label] = r
            if verbose:
                pe = r["per_execution"]
                st = "".join(str(s) for s in r["states"])
                print(f"  {sid:5s} {label:14s} {time.monotonic() - t0:5.1f} s  ||Θm||₂ per execution: "
                      + " ".join(f"{m['m2']:.3f}" for m in pe) + (f"  states {st}" if comp == "hybrid" else ""),
                      flush=True)
    return res


def table_lines(res: dict[str, dict], seed: bool = True) -> list[str]:
    imp = improvements(res)
    head = f"{'index':8s}" + "".join(f"{name:>22s}" for name in imp)
    lines = [head, f"{'':8s}" + "".join(f"{'measured (seed)':>22s}" for _ in imp)]
    for k in INDICES:
        row = f"{INDEX_NAMES[k]:8s}"
        for name, d in imp.items():
            ref = TABLE_6_1.get(name.split("[")[0])
            s = f"{d[k]:6.2f} %" + (f" ({ref[k]:5.2f} %)" if (seed and ref) else "")
            row += f"{s:>22s}"
        lines.append(row)
    base = res["No-Comp"]["per_execution"][res["No-Comp"]["final"]]
    lines.append("No-Comp absolute: " + ", ".join(f"{INDEX_NAMES[k]} = {base[k]:.4g} rad" for k in INDICES))
    return lines


def summarise(res: dict[str, dict]) -> dict:
    out = {"improvements": improvements(res), "seed_table_6_1": TABLE_6_1, "variants": {}}
    for name, r in res.items():
        L = r["log"]
        n_ex = r["n_ex"]
        ends = [(k + 1) * n_ex - 1 for k in range(len(r["per_execution"]))]
        out["variants"][name] = {
            "scenario": r["scenario"], "final_execution": r["final"], "per_execution": r["per_execution"],
            "states": r["states"], "supervisor": r["supervisor"], "load_angle_source": r["load_angle_source"],
            "k_end_of_execution": [[float(L["k0"][e]), float(L["k1"][e]), float(L["k2"][e])] for e in ends],
            "r_l_over_N_end_of_execution": [float(L["r_l"][e] / r["N"]) for e in ends],
            "fba_plateau_execution": plateau_execution(r["per_execution"]), "wall_s": r["wall_s"],
            "config": r["config"]}
    return out


def plots(res: dict[str, dict], folder: Path, tag: str = "") -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    files = []
    names = list(res)
    n_ex = res[names[0]]["n_ex"]
    Ts = 1e-3
    # 1) tracking errors: norms per execution and the final execution's time history
    fig, ax = plt.subplots(2, 2, figsize=(13, 8))
    for name in names:
        pe = res[name]["per_execution"]
        ex = np.arange(1, len(pe) + 1)
        ax[0, 0].semilogy(ex, [m["m2"] for m in pe], "o-", label=name)
        ax[0, 1].semilogy(ex, [m["l2"] for m in pe], "o-", label=name)
        f = res[name]["final"]
        sl = slice(f * n_ex, (f + 1) * n_ex)
        t = np.arange(n_ex) * Ts
        ax[1, 0].plot(t, res[name]["log"]["e_m"][sl], lw=0.6, label=f"{name} (exec {f + 1})")
        ax[1, 1].plot(t, res[name]["log"]["e_l"][sl] * 1e3, lw=0.6, label=f"{name} (exec {f + 1})")
    ax[0, 0].set(title="motor error ‖Θm‖₂ per execution", xlabel="execution", ylabel="rad (motor side)")
    ax[0, 1].set(title="load error ‖Θℓ‖₂ per execution (load encoder)", xlabel="execution", ylabel="rad")
    ax[1, 0].set(title="motor error θm − θmd, evaluated execution", xlabel="t in execution (s)", ylabel="rad")
    ax[1, 1].set(title="load error θℓ − θℓd, evaluated execution", xlabel="t in execution (s)", ylabel="mrad")
    for a in ax.flat:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7)
    fig.tight_layout()
    p = folder / f"errors{tag}.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    files.append(p)
    # 2) friction estimates: F_hat vs true F (first and last execution), f_l_hat / N (hybrid)
    adaptive = [n for n in names if n not in ("No-Comp",)]
    fig, ax = plt.subplots(len(adaptive), 1, figsize=(13, 2.4 * len(adaptive)), sharex=True)
    ax = np.atleast_1d(ax)
    for a, name in zip(ax, adaptive):
        r = res[name]
        L = r["log"]
        t = np.arange(L["F_hat"].size) * Ts
        a.plot(t, L["F_true"], color="0.6", lw=0.6, label="true F (plant)")
        a.plot(t, L["F_hat"], lw=0.6, label="F̂")
        if name.startswith("Hybrid"):
            a.plot(t, L["f_l_hat"] / r["N"], lw=0.6, label="f̂ℓ/N")
            a.plot(t, L["F_true"] * r["rl_true_over_N"], color="k", lw=0.4, ls=":", label="true fℓ/N")
        for k in range(1, len(r["per_execution"])):
            a.axvline(k * n_ex * Ts, color="k", lw=0.3)
        a.set(ylabel="N·m", title=f"{name}: friction estimate", ylim=(-0.2, 0.2))
        a.legend(fontsize=7, loc="upper right", ncol=4)
    ax[-1].set_xlabel("t (s), execution boundaries marked")
    fig.tight_layout()
    p = folder / f"friction{tag}.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    files.append(p)
    # 3) parameter convergence
    fig, ax = plt.subplots(4, 1, figsize=(13, 10), sharex=True)
    for name in names:
        if name in ("No-Comp", "FF-C"):
            continue
        L, r = res[name]["log"], res[name]
        t = np.arange(L["k0"].size) * Ts
        ax[0].plot(t, L["k0"] * 1e4, lw=0.8, label=name)
        ax[1].plot(t, L["k1"], lw=0.8, label=name)
        if name.startswith("Hybrid"):
            ax[2].plot(t, L["r_l"] / r["N"], lw=0.8, label=name)
            ax[3].plot(t, L["state"], lw=0.8, label=name)
    ax[0].axhline(11.14, color="k", ls=":", lw=0.6, label="identified σ1+σ2")
    ax[1].axhline(40.0, color="k", ls=":", lw=0.6, label="identified σ0 = β0")
    ax[2].axhline(res[names[0]]["rl_true_over_N"], color="k", ls=":", lw=0.6, label="true rℓ/N")
    ax[0].set(ylabel="k̂0 (1e-4 N·m·s/rad)", title="parameter estimates (execution boundaries marked)")
    ax[1].set(ylabel="k̂1 = σ̂0 (N·m/rad)")
    ax[2].set(ylabel="r̂ℓ / N")
    ax[3].set(ylabel="supervisor state", xlabel="t (s)", yticks=[0, 1], yticklabels=["q0", "q1"])
    for a in ax:
        for k in range(1, len(res[names[0]]["per_execution"])):
            a.axvline(k * n_ex * Ts, color="k", lw=0.3)
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    p = folder / f"parameters{tag}.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    files.append(p)
    return files


def report(res: dict[str, dict], title: str) -> list[str]:
    lines = [title, *table_lines(res), ""]
    for hyb in [n for n in res if n.startswith("Hybrid")]:
        src = res[hyb]["load_angle_source"]
        sub = {k: v for k, v in res.items() if not k.startswith("Hybrid") or k == hyb}
        if hyb != "Hybrid":
            sub["Hybrid"] = sub.pop(hyb)
        lines.append(f"required orderings (spec 05 C.2), Hybrid with θ̂ℓ from {src}:")
        for oid, text, ok in check_orderings(sub):
            lines.append(f"  [{'PASS' if ok else 'FAIL'}] {oid}. {text}")
        conv = convergence(sub)
        lines.append("  supervisor: " + "; ".join(
            f"exec {h['index'] + 1} q{h['state']}: {h['decision']}" for h in res[hyb]["supervisor"]))
        if "first_q1" in conv:
            lines.append(f"  first q1 execution: {conv['first_q1'] + 1}; "
                         f"r̂ℓ/N at the end {conv['rl_over_N_final']:.3f} (true {res[hyb]['rl_true_over_N']:.3f})")
        lines.append("")
    return lines


# results mode: every figure of docs/friction.md over REALISATIONS runs, realisation i = noise seed
# i and rounding probe PROBES[i] (the plan x (1 + n eps)): median (min-max)
PROBES = ROUNDING_PROBES
# the main table over every realisation; the side studies over the first `n` (cost: one 10-execution
# set of six variants is ~1 min of CPU on an idle core)
SETS = {"project": dict(literal=False, overrides={}, executions=10, n=5),
        "literal": dict(literal=True, overrides={}, executions=10, n=1),
        "lfv_load": dict(literal=False, overrides={"plant": {"load_friction_velocity": "load"}}, executions=10, n=1),
        "te_off": dict(literal=False, overrides={"plant": {"Ate": 0.0}}, executions=6, n=1,
                       comps=("none", "ff_adaptive", "hybrid"), sources=("truth",))}


def _realisation(job) -> dict:
    name, i = job
    st = SETS[name]
    res = run_set(st["executions"], st["literal"], "kkf", st["overrides"], "sj1", comps=st.get("comps"), verbose=False,
                  hybrid_sources=st.get("sources", ("kkf", "truth")), seed=i, probe_ulps=PROBES[i])
    if "Hybrid" in res and res["Hybrid"]["load_angle_source"] == "truth":     # 'Hybrid' names the KKF-AG one
        res["Hybrid[truth]"] = res.pop("Hybrid")
    imp = improvements(res)
    conv = {}
    for hyb in [n for n in res if n.startswith("Hybrid")]:
        sub = {k: v for k, v in res.items() if not k.startswith("Hybrid") or k == hyb}
        if hyb != "Hybrid":
            sub["Hybrid"] = sub.pop(hyb)
        src = res[hyb]["load_angle_source"]
        conv[src] = {"orderings": [[o, t, bool(ok)] for o, t, ok in check_orderings(sub)],
                     "convergence": convergence(sub), "states": res[hyb]["states"],
                     "rho": [b["norm"] / a["norm"] if a["norm"] and b["norm"] else None   # Eq. (6.25)
                             for a, b in zip(res[hyb]["supervisor"], res[hyb]["supervisor"][1:])]}
    base = res["No-Comp"]["per_execution"][res["No-Comp"]["final"]]
    summ = summarise(res)
    return {"set": name, "realisation": i, "seed": i, "probe_ulps": PROBES[i], "improvements": imp,
            "no_comp": base, "hybrid": conv,
            "k_end": {n: v["k_end_of_execution"][-1] for n, v in summ["variants"].items()}}


def results_mode(realisations: int, jobs: int, root=None, argv=None, cache: Path | None = None) -> Path:
    """Run every set over the realisations (in worker processes) and write docs/results/ch6_friction.
    cache: the raw runs are kept there (JSON) and reused when present (re-tabling without re-running)."""
    import statistics
    from concurrent.futures import ProcessPoolExecutor

    from flexjoint_sim.results import fmt, md_table, write_result
    todo = [(name, i) for name, st in SETS.items() for i in range(min(realisations, st["n"]))]
    out: dict = {}
    if cache is not None and cache.is_file():
        out = json.loads(cache.read_text())
        print(f"runs from {cache}", flush=True)
    else:
        t0 = time.monotonic()
        with ProcessPoolExecutor(max(1, jobs)) as ex:
            for n, r in enumerate(ex.map(_realisation, todo), 1):
                out.setdefault(r["set"], []).append(r)
                print(f"  [{n}/{len(todo)}] {r['set']} realisation {r['realisation']} (seed {r['seed']}, probe "
                      f"{r['probe_ulps']:+d} ulp): " + ", ".join(f"{v} {d['l2']:.1f}" for v, d in
                                                                 r["improvements"].items())
                      + f" % ‖Θℓ‖₂ ({time.monotonic() - t0:.0f} s)", flush=True)
        out = json.loads(json.dumps(out, default=float))
        if cache is not None:
            cache.parent.mkdir(parents=True, exist_ok=True)
            cache.write_text(json.dumps(out))

    def cell(runs, var, k, ref=None):
        v = [r["improvements"][var][k] for r in runs]
        med = statistics.median(v)
        txt = f"{med:.1f} ({min(v):.1f}–{max(v):.1f})"
        if ref is not None:
            txt += f" [{ref:.2f}]"
            if abs(med - ref) > 10.0:
                txt = f"**{txt}**"
        return txt

    tables = {}
    names = {"project": ["FF-C", "FB-A", "FF-A", "Hybrid", "Hybrid[truth]"]}
    for set_name, runs in out.items():
        runs.sort(key=lambda r: r["realisation"])
    heads = {"FF-C": "FF-C", "FB-A": "FB-A", "FF-A": "FF-A", "Hybrid": "Hybrid, θ̂ℓ = KKF-AG",
             "Hybrid[truth]": "Hybrid, θ̂ℓ = true θℓ"}
    for set_name, runs in out.items():
        variants = [v for v in names["project"] if v in runs[0]["improvements"]]
        rows = []
        for k in INDICES:
            refs = [TABLE_6_1.get(v.split("[")[0], {}).get(k) if set_name == "project" else None for v in variants]
            rows.append([INDEX_NAMES[k]] + [cell(runs, v, k, ref) for v, ref in zip(variants, refs)])
        tables[set_name] = md_table(["index"] + [heads[v] for v in variants], rows)
    nc = out["project"]
    tables["no_comp"] = md_table(["index", "No-Comp, median (min–max) [rad]"],
                                 [[INDEX_NAMES[k], f"{fmt(statistics.median(r['no_comp'][k] for r in nc))} "
                                   f"({fmt(min(r['no_comp'][k] for r in nc))}–{fmt(max(r['no_comp'][k] for r in nc))})"]
                                  for k in INDICES])
    orows = []
    for set_name in [n for n in ("project", "literal") if n in out]:
        runs = out[set_name]
        for idx, (oid, text, _) in enumerate(runs[0]["hybrid"]["truth"]["orderings"]):
            cells = []
            for src in ("truth", "kkf"):
                n_ok = sum(r["hybrid"][src]["orderings"][idx][2] for r in runs)
                cells.append(f"{n_ok}/{len(runs)}" + ("" if n_ok == len(runs) else " **fails**" if n_ok == 0 else ""))
            orows.append([set_name, oid, text.split(" (")[0].split(": FB-A plateau")[0]] + cells)
    tables["orderings"] = md_table(["laws", "#", "statement (spec 05 C.2)", "holds, θ̂ℓ = true θℓ",
                                    "holds, θ̂ℓ = KKF-AG"], orows)
    crows = []
    for src in ("truth", "kkf"):
        for r in out["project"]:
            h, c = r["hybrid"][src], r["hybrid"][src]["convergence"]
            crows.append([src, r["realisation"], "".join(str(x) for x in h["states"]),
                          " ".join(f"{x:.3f}" for x in h["rho"] if x is not None), c.get("first_q1", -1) + 1,
                          c.get("rl_over_N_final"), c.get("fba_plateau"), c.get("k1_fba_final"),
                          fmt(r["k_end"]["FB-A"][0]), fmt(r["k_end"]["FF-A"][1])])
    tables["convergence"] = md_table(["hybrid θ̂ℓ", "realisation", "supervisor state per execution",
                                      "ρ per execution", "first q1 execution", "r̂ℓ/N at the end",
                                      "FB-A plateau execution", "FB-A k̂1 at the end", "FB-A k̂0 at the end",
                                      "FF-A k̂1 at the end"], crows)
    p = nc
    rr = [[f"Table 6.1 {INDEX_NAMES[k]} improvement vs No-Comp (FF-C / FB-A / FF-A / Hybrid)",
           " / ".join(f"{TABLE_6_1[v][k]:.1f}" for v in ("FF-C", "FB-A", "FF-A", "Hybrid")) + " %",
           " / ".join(f"{statistics.median(r['improvements'][v][k] for r in p):.1f}" for v in
                      ("FF-C", "FB-A", "FF-A", "Hybrid")) + f" % (KKF-AG θ̂ℓ; median of {len(p)}); hybrid with true θℓ "
           f"{statistics.median(r['improvements']['Hybrid[truth]'][k] for r in p):.1f} %", "`docs/friction.md`"]
          for k in ("l2", "m2")]
    tables["readme"] = md_table(["quantity", "seed / spec", "measured here", "where"], rr)
    cmd = "repro_ch6" + (" " + " ".join(argv) if argv else "")
    return write_result("ch6_friction", out, tables, command=cmd, seeds=list(range(realisations)),
                        extra={"rounding_probes_ulps": list(PROBES[:realisations])}, root=root)


def main(argv=None) -> int:
    ap = repro_ch6_parser()
    a = ap.parse_args(argv)
    if a.results:
        if not 1 <= a.realisations <= len(PROBES):
            print(f"repro_ch6: --realisations must be 1..{len(PROBES)}", file=sys.stderr)
            return 2
        t_all = time.monotonic()
        path = results_mode(a.realisations, a.jobs, None, argv if argv is not None else sys.argv[1:],
                            Path(a.out) / "runs.json" if a.reuse_runs else None)
        print(f"done in {time.monotonic() - t_all:.0f} s: {path}")
        return 0
    if a.executions < 2:
        print("repro_ch6: --executions must be >= 2", file=sys.stderr)
        return 2
    overrides = {"plant": {"load_friction_velocity": a.load_friction_velocity}} if a.load_friction_velocity else {}
    srcs = ("kkf", "truth") if a.load_angle == "both" else (a.load_angle,)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    summary, lines = {"executions": a.executions, "trajectory": a.trajectory, "plant_overrides": overrides}, []
    sets = ([] if a.only_literal else [("project", False)]) + \
        ([("literal", True)] if (a.literal or a.only_literal) else [])
    t_all = time.monotonic()
    for name, literal in sets:
        print(f"{name} laws: {a.executions} executions of {a.trajectory.upper()} per variant "
              f"(hybrid θ̂ℓ: {', '.join(srcs)})", flush=True)
        res = run_set(a.executions, literal, "kkf", overrides, a.trajectory, hybrid_sources=srcs)
        title = ("Table 6.1 — improvement vs No-Comp, measured (seed)" if not literal else
                 "literal seed laws (S6-2L/3L/4L: gate 0, literal hybrid rule) — improvement vs No-Comp")
        rl = report(res, title)
        print("\n" + "\n".join(rl), flush=True)
        lines += rl
        summary[name] = summarise(res)
        if not a.no_plots:
            files = plots(res, out, "" if not literal else "_literal")
            print("plots: " + ", ".join(str(f) for f in files), flush=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    (out / "report.txt").write_text("\n".join(lines) + "\n")
    print(f"done in {time.monotonic() - t_all:.0f} s: {out / 'summary.json'}, {out / 'report.txt'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
