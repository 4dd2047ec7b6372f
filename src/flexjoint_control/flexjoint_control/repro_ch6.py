"""repro_ch6: reproduce seed ch. 6 Table 6.1 in simulation (spec 05 C.2, scenarios S6-0 ... S6-4).

Runs the in-process loop (flexjoint_control.ch6.Ch6Runner: the plant core, the controller node's
core and its KKF-AG) for K back-to-back executions of the SJ-1 trajectory per variant, prints the
improvement table beside the seed's numbers, the required orderings, the convergence figures, and
writes summary.json and three PNGs (tracking errors, friction estimates, parameter convergence)
into --out.

    repro_ch6 [--executions 10] [--out out/ch6] [--load-angle both|kkf|truth] [--literal] [--no-plots]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .ch6 import (INDEX_NAMES, INDICES, TABLE_6_1, Ch6Runner, Ch6Setup, check_orderings, convergence,
                  improvements, plateau_execution)
from .friction import FrictionConfig

VARIANTS = (("S6-0", "none"), ("S6-1", "ff_coulomb"), ("S6-2", "fb_adaptive"), ("S6-3", "ff_adaptive"),
            ("S6-4", "hybrid"))


def run_set(executions: int, literal: bool, load_angle: str, overrides: dict, trajectory: str,
            comps=None, verbose=True, hybrid_sources=("kkf",)) -> dict[str, dict]:
    """One result per variant label; the hybrid once per load-angle source ('Hybrid' = the first)."""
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
                                   trajectory=trajectory)).run()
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="repro_ch6", description=__doc__.split("\n\n")[0])
    ap.add_argument("--executions", type=int, default=10, help="back-to-back executions of the trajectory (K)")
    ap.add_argument("--trajectory", default="sj1", choices=["sj1", "sj0"])
    ap.add_argument("--out", default="out/ch6", help="folder for summary.json and the PNGs")
    ap.add_argument("--load-angle", default="both", choices=["both", "kkf", "truth"],
                    help="hybrid theta_l_hat: KKF-AG (full system), true theta_l (unit level), or both")
    ap.add_argument("--literal", action="store_true", help="also run S6-2L/3L/4L (seed laws: no gate, literal rule)")
    ap.add_argument("--only-literal", action="store_true", help="run only the literal-seed set")
    ap.add_argument("--load-friction-velocity", default="", choices=["", "motor", "load"],
                    help="plant override of the load-friction velocity (default: the YAML's)")
    ap.add_argument("--no-plots", action="store_true")
    a = ap.parse_args(argv)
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
