"""The seed's ch. 9 experiment on the arm (spec 06 §9, §10.2, §12.2 RB-A / RB-B) in one command.

    reproduce_ch9 [--seeds 3] [--iterations 10] [--path ch5_square] [--workers 2] [--name ch9_arm]
    reproduce_ch9 --rounding-probes [--settings ...]   (arm.rounding: writes ch9_rounding instead)
    reproduce_ch9 --iteration-map [--path ...]         (arm.iteration_map: writes ch9_iteration_map)
    experiments --robot fanuc_m16ib ...       (the same)

RB-A: the four settings of spec 06 §5.6 (RefILC(L), TrqILC(L), RefILC(L)+TrqILC(L),
RefILC(M)+TrqILC(M)), each learning from the ch5 offline estimate of its own records, k = 0..9,
over `--seeds` noise seeds (iteration k of seed s uses plant seed 1000 s + k). RB-B: the hybrid
learning from the simulator's true load states (ground truth, labelled). Pure laws: no update is
rejected (reject_growth_factor = inf), as in the ch. 8 experiments. Every number in the result
file comes from these runs; the orderings of §12.2 are evaluated, not assumed
(`orderings()`), and test/ilc/test_ch9_results.py re-derives them from the stored numbers.
Writes docs/results/<name>.json/.md and the Figs. 9.2-9.5 analogues in docs/results/<name>/.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

from ..cli import reproduce_ch9_parser
from ..settings import FRICTION_PLANTS
from .campaign import ArmCampaignConfig, run_arm_campaign
from .trainer import ARM_HYBRID, ArmTrainerConfig

RB_A = ("RefILC(L)", "TrqILC(L)", ARM_HYBRID, "RefILC(M)+TrqILC(M)")
RB_B = "RB-B " + ARM_HYBRID + " (true load states)"
# extra row (not an RB-A setting): the motor-side pair with the literal (8.3a) target q_md = F1 q_ld
M_LITERAL = "RefILC(M)+TrqILC(M), target q_md"
SEED_STRIDE = 1000
# criteria of spec 06 §12.2 made numeric (fixed here before any run, never tuned to the outcome)
MONOTONE_TOL = 0.02          # "monotone non-increasing": no iteration above the previous by more than 2 %
LATE_RISE = 1.10             # "trends upward late": the last iteration 10 % above the best of the run
SUBSTANTIAL = 0.80           # "no substantial TCP improvement": the last run keeps >= 80 % of the initial RMS


def _job(args):
    name, seed, iterations, path, plant, friction = args
    special = {RB_B: (ARM_HYBRID, "truth", "qbar_md0"), M_LITERAL: ("RefILC(M)+TrqILC(M)", "estimate", "q_md")}
    setting, signal, target = special.get(name, (name, "estimate", "qbar_md0"))
    cfg = ArmCampaignConfig(name=f"ch9_{setting}_{signal}_{seed}", path=path, iterations=iterations,
                            base_seed=SEED_STRIDE * seed,
                            trainer=ArmTrainerConfig(setting=setting, learning_signal=signal, motor_target=target,
                                                     reject_growth_factor=math.inf, stage_a_friction=friction),
                            plant_overrides=FRICTION_PLANTS[plant])
    s = run_arm_campaign(cfg, verbose=True, keep_signals=True)
    sig = s.pop("signals")
    s["signals"] = {"initial": sig[0], "last": sig[-1]}
    return name, seed, s


def map_jobs(fn, jobs: list, workers: int = 1) -> list:
    """fn over jobs, in order; `workers` > 1 spawns a process pool (each campaign is independent)."""
    if workers <= 1:
        return [fn(j) for j in jobs]
    import multiprocessing as mp
    with mp.get_context("spawn").Pool(workers) as pool:
        return pool.map(fn, jobs, chunksize=1)


def run(seeds: int = 3, iterations: int = 10, path: str = "ch5_square", workers: int = 1,
        load_friction_velocity: str = "motor", stage_a_friction: str = "coulomb") -> dict:
    if load_friction_velocity not in FRICTION_PLANTS:
        raise ValueError(f"load_friction_velocity must be one of {sorted(FRICTION_PLANTS)}")
    jobs = [(s, seed, iterations, path, load_friction_velocity, stage_a_friction) for seed in range(seeds)
            for s in RB_A + (RB_B, M_LITERAL)]
    done = map_jobs(_job, jobs, workers)
    runs: dict = {}
    for name, seed, s in done:
        runs.setdefault(name, {})[seed] = s
    return runs


def series(runs: dict, key: str) -> dict:
    """{setting: array (seeds, iterations)} of one per-iteration metric."""
    return {name: np.array([[m[key] for m in runs[name][s]["iterations"]] for s in sorted(runs[name])])
            for name in runs}


def orderings(tcp: dict, imu: dict) -> dict:
    """Spec 06 §12.2 RB-A / RB-B criteria from the per-iteration RMS arrays (seeds x iterations).
    Each entry: holds (bool, on the median over seeds and on every seed) and the numbers behind it."""
    med = {k: np.median(v, axis=0) for k, v in tcp.items()}
    medi = {k: np.median(v, axis=0) for k, v in imu.items()}
    a = [s for s in RB_A if s in tcp]
    last = {s: float(med[s][-1]) for s in a}
    out = {}
    k0 = np.array([tcp[s][:, 0] for s in a])
    out["initial_identical"] = {"holds": bool(np.all(k0 == k0[0])), "tcp_rms_k0": k0[0].tolist()}
    hy = ARM_HYBRID
    per_seed_tcp = [all(tcp[hy][i, -1] < tcp[s][i, -1] for s in a if s != hy) for i in range(tcp[hy].shape[0])]
    per_seed_imu = [all(imu[hy][i, -1] < imu[s][i, -1] for s in a if s != hy) for i in range(imu[hy].shape[0])]
    out["hybrid_lowest_tcp_last"] = {"holds": all(last[hy] < last[s] for s in a if s != hy),
                                     "every_seed": all(per_seed_tcp), "tcp_rms_last": last}
    out["hybrid_lowest_imu_last"] = {"holds": all(medi[hy][-1] < medi[s][-1] for s in a if s != hy),
                                     "every_seed": all(per_seed_imu),
                                     "imu_rms_last": {s: float(medi[s][-1]) for s in a}}
    r = med["RefILC(L)"]
    out["refilc_late_rise"] = {"holds": bool(r[-1] > LATE_RISE * r.min()), "last": float(r[-1]),
                               "best": float(r.min()), "best_k": int(np.argmin(r)), "threshold": LATE_RISE}
    t = tcp["TrqILC(L)"]
    steps = t[:, 1:] / t[:, :-1]
    mt = med["TrqILC(L)"]
    out["trqilc_monotone_modest"] = {
        "holds": bool(np.all(mt[1:] <= mt[:-1] * (1 + MONOTONE_TOL)) and mt[-1] / mt[0] > med[hy][-1] / med[hy][0]),
        "every_seed_monotone": bool(np.all(steps <= 1 + MONOTONE_TOL)), "max_step_ratio": float(steps.max()),
        "ratio_last_initial": float(mt[-1] / mt[0]), "hybrid_ratio": float(med[hy][-1] / med[hy][0]),
        "tolerance": MONOTONE_TOL}
    mm = med["RefILC(M)+TrqILC(M)"]
    out["motor_side_no_substantial_gain"] = {"holds": bool(mm[-1] >= SUBSTANTIAL * mm[0]),
                                             "ratio_last_initial": float(mm[-1] / mm[0]), "threshold": SUBSTANTIAL}
    if RB_B in tcp:
        b = float(np.median(tcp[RB_B][:, -1]))
        out["rbb_no_worse"] = {"holds": b <= last[hy], "rbb_tcp_last": b, "rba_tcp_last": last[hy],
                               "estimator_cost_mm": (last[hy] - b) * 1e3}
    return out


def _cell(v, scale=1e3, d=3):
    """median [min–max] of one column over seeds."""
    v = np.asarray(v) * scale
    return f"{np.median(v):.{d}f} [{v.min():.{d}f}–{v.max():.{d}f}]"


def tables(runs: dict, order: dict) -> dict:
    from flexjoint_sim.results import md_table
    tcp, imu, tcpw = series(runs, "tcp_rms"), series(runs, "imu_rms"), series(runs, "tcp_rms_window")
    names = [s for s in RB_A + (RB_B, M_LITERAL) if s in tcp]
    rows = [[n, _cell(tcp[n][:, 0]), _cell(tcp[n][:, -1]), _cell(tcpw[n][:, -1]),
             f"{np.median(tcp[n][:, -1] / tcp[n][:, 0]):.3f}", _cell(imu[n][:, 0], 1, 3), _cell(imu[n][:, -1], 1, 3)]
            for n in names]
    kmax = tcp[names[0]].shape[1] - 1
    main = md_table(["setting", "TCP RMS k=0 (mm)", f"TCP RMS k={kmax} (mm)", f"TCP RMS k={kmax}, 2–5 s (mm)",
                     "ratio", "IMU RMS k=0 (m/s²)", f"IMU RMS k={kmax} (m/s²)"], rows)

    def it(d, sc, dd):
        return md_table(["k"] + names, [[k] + [f"{np.median(d[n][:, k]) * sc:.{dd}f}" for n in names]
                                        for k in range(kmax + 1)])
    crit = {"initial_identical": "the initial run is identical for all settings",
            "hybrid_lowest_tcp_last": f"k={kmax}: RefILC(L)+TrqILC(L) lowest TCP RMS",
            "hybrid_lowest_imu_last": f"k={kmax}: RefILC(L)+TrqILC(L) lowest IMU RMS",
            "refilc_late_rise": f"RefILC(L) trends upward late (last > {LATE_RISE:g} × its best)",
            "trqilc_monotone_modest": f"TrqILC(L) monotone non-increasing (±{MONOTONE_TOL:.0%}), reduction smaller "
                                      "than the hybrid's",
            "motor_side_no_substantial_gain": f"RefILC(M)+TrqILC(M): no substantial TCP gain (last ≥ "
                                              f"{SUBSTANTIAL:g} × initial)",
            "rbb_no_worse": "RB-B (true states) no worse than RB-A"}
    orows = []
    for k, text in crit.items():
        if k not in order:
            continue
        o = order[k]
        nums = {kk: v for kk, v in o.items() if kk != "holds"}
        orows.append([text, "**holds**" if o["holds"] else "**does not hold**", _fmt_nums(nums)])
    beta = next(iter(runs[ARM_HYBRID].values()))["beta"]
    keys = ("beta_r_L", "beta_u_L", "beta_r_M", "beta_u_M")
    brows = [[f"J{i + 1}", f"{beta['path'][i]['Mn']:.3g}",
              f"{beta['path'][i]['Ml_min']:.3g}–{beta['path'][i]['Ml_max']:.3g}"]
             + [f"{beta['path'][i][k]:.3f}" for k in keys]
             + [f"{beta['workspace'][i]['Ml_min']:.3g}–{beta['workspace'][i]['Ml_max']:.3g}"]
             + [f"{beta['workspace'][i][k]:.3f}" for k in keys] for i in range(len(beta["path"]))]
    beta_t = md_table(["joint", "M_n (kg m²)", "M_l,ii on the path"] + [f"{k} path" for k in keys]
                      + ["M_l,ii workspace"] + [f"{k} workspace" for k in keys], brows)
    return {"main": main, "tcp_per_iteration": it(tcp, 1e3, 3), "imu_per_iteration": it(imu, 1, 3), "beta": beta_t,
            "orderings": md_table(["criterion (spec 06 §12.2)", "outcome", "numbers (median over seeds)"], orows)}


def _fmt_nums(d: dict) -> str:
    from flexjoint_sim.results import fmt
    parts = []
    for k, v in d.items():
        if isinstance(v, dict):
            v = ", ".join(f"{kk}: {fmt(vv)}" for kk, vv in v.items())
        elif isinstance(v, list):
            v = ", ".join(fmt(x) for x in v)
        elif isinstance(v, (bool, np.bool_)):
            v = str(bool(v)).lower()
        else:
            v = fmt(v)
        parts.append(f"{k} {v}")
    return "; ".join(parts)


def _save(fig, ax, xlabel: str, ylabel: str, path: Path) -> Path:
    import matplotlib.pyplot as plt
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def plots(runs: dict, out: Path, Ts: float = 1e-3) -> list:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for key, scale, unit, fig_no in (("tcp_rms", 1e3, "TCP position RMS error (mm)", "9_2"),
                                     ("imu_rms", 1.0, "IMU acceleration RMS error (m/s²)", "9_3")):
        d = series(runs, key)
        fig, ax = plt.subplots(figsize=(7, 4))
        for n, v in d.items():
            k = np.arange(1, v.shape[1] + 1)
            ax.plot(k, np.median(v, axis=0) * scale, marker="o", label=n)
            ax.fill_between(k, v.min(axis=0) * scale, v.max(axis=0) * scale, alpha=0.15)
        files.append(_save(fig, ax, "iteration (plot index n = k + 1)", unit, out / f"fig{fig_no}_{key}.png"))
    for key, scale, unit, fig_no in (("e_tcp", 1e3, "TCP position error (mm)", "9_4"),
                                     ("e_imu", 1.0, "IMU acceleration error (m/s²)", "9_5")):
        fig, ax = plt.subplots(figsize=(8, 4))
        first = next(iter(runs.values()))[0]["signals"]["initial"][key]
        t = np.arange(first.size) * Ts
        ax.plot(t, first * scale, color="k", lw=0.8, label="initial run (k = 0)")
        for n, r in runs.items():
            ax.plot(t, r[0]["signals"]["last"][key] * scale, lw=0.8, label=f"{n}, k = {r[0]['signals']['last']['k']}")
        ax.set_xlim(2.0 if t[-1] > 4 else 0.0, t[-1])
        files.append(_save(fig, ax, "t (s)", unit, out / f"fig{fig_no}_{key}.png"))
    return files


def data_of(runs: dict) -> dict:
    """The stored numbers: per setting and seed, every iteration's metrics and gains (no signals)."""
    keep = ("k", "tcp_rms", "tcp_rms_window", "tcp_max", "imu_rms", "imu_rms_window", "q_l_rms", "e_rms",
            "gamma_r", "gamma_u", "ep_settled")          # no timings: the file is deterministic (bench_arm_ilc)
    return {n: {str(s): {"iterations": [{k: m[k] for k in keep if k in m} for m in r["iterations"]],
                         "beta_path": r["beta"]["path"], "learning_signal": r["learning_signal"]}
                for s, r in sorted(runs[n].items())} for n in runs}


def main(argv=None) -> int:
    ap = reproduce_ch9_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--rounding-probes" in argv:              # a separate result (ch9_rounding), never ch9_arm
        from .rounding import main as rounding_main
        return rounding_main([x for x in argv if x != "--rounding-probes"])
    if "--iteration-map" in argv:                # a separate result (ch9_iteration_map), never ch9_arm
        from .iteration_map import main as map_main
        return map_main([x for x in argv if x != "--iteration-map"])
    a = ap.parse_args(argv)
    from flexjoint_sim.results import results_dir, write_result
    t = time.monotonic()
    if a.name is None:
        a.name = ("ch9_arm" if a.load_friction_velocity == "motor" else "ch9_arm_load_friction") \
            + ("" if a.stage_a_friction == "coulomb" else f"_{a.stage_a_friction}")
    runs = run(a.seeds, a.iterations, a.path, a.workers, a.load_friction_velocity, a.stage_a_friction)
    tcp, imu = series(runs, "tcp_rms"), series(runs, "imu_rms")
    order = orderings(tcp, imu)
    data = {"runs": data_of(runs), "orderings": order, "path": a.path, "iterations": a.iterations,
            "seeds": list(range(a.seeds)), "seed_stride": SEED_STRIDE}
    if a.load_friction_velocity != "motor":          # ch9_arm's data stay as they were
        data["plant_overrides"] = FRICTION_PLANTS[a.load_friction_velocity]
    if a.stage_a_friction != "coulomb":
        data["stage_a_friction"] = a.stage_a_friction
    root = Path(a.results) if a.results else results_dir()
    path = write_result(a.name, data, tables(runs, order), command="reproduce_ch9" + ("" if not argv else " "
                        + " ".join(argv)), seeds=[SEED_STRIDE * s for s in range(a.seeds)], root=root)
    print(f"wrote {path} ({time.monotonic() - t:.0f} s)")
    if not a.no_plots:
        for p in plots(runs, root / a.name):
            print(f"  {p}")
    for k, o in order.items():
        print(f"  {k}: {'holds' if o['holds'] else 'DOES NOT HOLD'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
