"""reproduce_ch8: every seed ch. 8 figure the README and docs/ilc.md quote, from one command.

    reproduce_ch8 [--no-graph] [--jobs 2] [--quick] [--results DIR]

Writes docs/results/ch8_ilc.json/.md (flexjoint_sim.results): the experiments of spec 06 §8/§12.2
(accurate and 15 % nominal model, five settings, 10 iterations, all disturbances, in-process twin),
their orderings, the demo campaign on the ROS graph against the twin, the demo over noise seeds,
the beta peaks (Figure 8.5), the learning signals, the gain laws, and the README rows.

Rounding. The loop has quantised encoders in its feedback, so a last-bit change of the plan
(another CPU's or BLAS kernel's rounding) reorders encoder-count flips and the learning runs are
different realisations. Every learning figure is therefore also run from the initial plan scaled
by (1 + n eps) for n in PERTURBATIONS ("rounding probes") and reported as the unperturbed value
with the median and min-max over the probes; an ordering is said to hold only if it holds in
every probe. The noise seed enters the IMUs only (the estimator), not the learning loop.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

from flexjoint_sim.results import fmt, md_table, write_result

from .experiments import CASES, SETTINGS, ordering_checks
from .settings import HYBRID

PERTURBATIONS = (0, 1, -1, 3, -3)          # ulps on the initial plan; 0 = the reported run
NOISE_SEEDS = (0, 1, 2, 3, 4)
ITERATIONS = 10


def _run(job: dict) -> dict:
    """One twin campaign -> per-iteration metrics (a worker process)."""
    from .campaign import CampaignConfig, run_campaign
    from .laws import QFilterConfig
    from .trainer import TrainerConfig
    tr = TrainerConfig(setting=job["setting"], q=QFilterConfig(30.0), gain_law=job.get("gain_law", "auto"),
                       ep_settled_latch=job.get("latch", True), learning_signal=job.get("signal", "load_encoder"),
                       reject_growth_factor=job.get("reject", math.inf))
    cfg = CampaignConfig(name="repro", iterations=job["iterations"], nominal_scale=job["scale"],
                         disturbances=job.get("disturbances", True), force=True, base_seed=job.get("seed", 0),
                         plan_perturbation_ulps=job.get("pert", 0), trainer=tr)
    s = run_campaign(cfg, "twin", verbose=False, write=False)
    keep = ("k", "rms_truth", "max_truth", "rms_encoder", "rms_estimator", "rms_motor", "gamma_r", "gamma_u", "ep2",
            "ep_settled", "trainer_refused")
    return {**job, "metrics": [{k: m[k] for k in keep if k in m} for m in s["iterations"]]}


def _key(job):
    return tuple(sorted((k, v) for k, v in job.items() if k != "metrics"))


def run_jobs(jobs: list[dict], n_workers: int, verbose: bool = True, cache: Path | None = None,
             ray: str | None = None) -> dict:
    """{job key: result}; with `cache`, finished campaigns are kept in that JSON file and reused
    (re-tabling after a change of the tables without re-running). The campaigns run as independent
    tasks (flexjoint_sim.tasks): n_workers local processes, or on Ray when `ray` is 'local', 'auto'
    or a cluster address; a campaign that fails stops the run with its reason."""
    from flexjoint_sim.tasks import run_tasks
    out, t0 = {}, time.monotonic()
    code = _src_tree()          # runs are reused only by the code that made them
    if cache is not None and cache.is_file():
        doc = json.loads(cache.read_text())
        if isinstance(doc, dict) and code is not None and doc.get("src_tree") == code:
            for r in doc["runs"]:
                out[_key(r)] = r
            print(f"reusing {len(out)} campaigns from {cache}", flush=True)
        else:
            print(f"{cache} was written by other code (or src has uncommitted changes): not reused", flush=True)
    todo = list({_key(j): j for j in jobs if _key(j) not in out}.values())
    for i, (j, ok, r) in enumerate(run_tasks(_run, todo, workers=n_workers, ray=ray), 1):
        if not ok:
            raise RuntimeError(f"twin campaign {todo[j]} failed: {r}")
        out[_key(r)] = r
        if verbose:
            it = r["metrics"]
            print(f"  [{i}/{len(todo)}] {r.get('case', '')} {r['setting']} pert {r.get('pert', 0):+d} seed "
                  f"{r.get('seed', 0)} {r.get('gain_law', 'auto')}{'' if r.get('latch', True) else ' no-latch'} "
                  f"{r.get('signal', '')}: k={len(it) - 1} RMS {it[-1]['rms_truth']:.3e} rad "
                  f"({time.monotonic() - t0:.0f} s)", flush=True)
        if cache is not None:
            cache.parent.mkdir(parents=True, exist_ok=True)
            cache.write_text(json.dumps({"src_tree": code, "runs": list(out.values())}))
    return out


def _src_tree() -> str | None:
    """git tree id of src/ at HEAD, None when src has uncommitted changes (or no git)."""
    from flexjoint_sim.results import _git
    if _git("status", "--porcelain", "--untracked-files=no", "--", "src"):
        return None
    return _git("rev-parse", "HEAD:src") or None


def _rms(r):
    return [m["rms_truth"] for m in r["metrics"]]


def spread(vals) -> str:
    return f"{fmt(statistics.median(vals))} ({fmt(min(vals))}–{fmt(max(vals))})"


def experiments_jobs(iterations, perts, settings=SETTINGS, cases=CASES):
    return [dict(case=c, scale=sc, setting=s, pert=p, iterations=iterations)
            for c, sc in cases.items() for s in settings for p in perts]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="reproduce_ch8", description=__doc__.split("\n\n")[0])
    ap.add_argument("--no-graph", action="store_true", help="skip the demo campaign on the ROS graph")
    ap.add_argument("--jobs", type=int, default=int(os.environ.get("FLEXJOINT_JOBS", min(2, os.cpu_count() or 1))))
    ap.add_argument("--workers", dest="jobs", type=int, help="same as --jobs")
    ap.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                    help="run the twin campaigns on Ray: a local instance, or 'auto' / ray://HOST:10001")
    ap.add_argument("--quick", action="store_true", help="2 iterations, hybrid only, 2 probes (a smoke run)")
    ap.add_argument("--iterations", type=int, default=ITERATIONS, help=argparse.SUPPRESS)
    ap.add_argument("--probes", type=int, default=len(PERTURBATIONS), help=argparse.SUPPRESS)
    ap.add_argument("--results", default=None, help="result folder (default docs/results)")
    ap.add_argument("--reuse-runs", default=None, metavar="JSON",
                    help="keep finished twin campaigns in this file and reuse them (re-tabling)")
    a = ap.parse_args(argv)
    t_all = time.monotonic()
    its = 2 if a.quick else a.iterations
    perts = PERTURBATIONS[:2] if a.quick else PERTURBATIONS[:a.probes]
    seeds = NOISE_SEEDS[:2] if a.quick else NOISE_SEEDS
    settings = (HYBRID,) if a.quick else SETTINGS
    cases = {"accurate": ""} if a.quick else CASES
    jobs = experiments_jobs(its, perts, settings, cases)
    gl = [dict(case=c, scale=sc, setting=HYBRID, pert=p, iterations=its, gain_law=law, latch=latch)
          for c, sc in cases.items() for p in perts for law, latch in (("ch9_eq912", False), ("ch8_example", True))]
    lm = "RefILC(L)+TrqILC(M)"
    if lm in settings:                       # the motor-side pairing with the seed-literal (9.12a) too
        gl += [dict(case=c, scale=sc, setting=lm, pert=p, iterations=its, gain_law="ch9_eq912", latch=False)
               for c, sc in cases.items() for p in perts]
    demo = dict(case="accurate", scale="", setting=HYBRID, iterations=its, reject=2.0)
    seed_jobs = [dict(demo, seed=s, pert=0) for s in seeds]
    demo_probes = [dict(demo, seed=0, pert=p) for p in perts]
    sig_its = 2 if a.quick else 8
    sig_jobs = [dict(case="accurate", scale="", setting=HYBRID, iterations=sig_its, disturbances=False, signal=sg,
                     pert=0) for sg in ("load_encoder", "smoother", "estimate")]
    ref5 = dict(case="accurate", scale="", setting="RefILC(L)", iterations=min(its, 6), disturbances=False, pert=0)
    all_jobs = jobs + gl + seed_jobs + demo_probes + sig_jobs + [ref5]
    print(f"reproduce_ch8: {len(all_jobs)} twin campaigns on {a.jobs} worker(s)", flush=True)
    res = run_jobs(all_jobs, a.jobs, cache=Path(a.reuse_runs) if a.reuse_runs else None, ray=a.ray)
    get = lambda **kw: res[_key(kw)]                            # noqa: E731

    tables, data = {}, {}
    # experiments + orderings, unperturbed and over the probes
    rows, exp_data = [], {}
    for c in cases:
        for s in settings:
            r0 = _rms(get(**dict(case=c, scale=cases[c], setting=s, pert=0, iterations=its)))
            ends = [_rms(get(**dict(case=c, scale=cases[c], setting=s, pert=p, iterations=its)))[-1] for p in perts]
            exp_data[f"{c}|{s}"] = {"rms": r0, "k_last_over_probes": ends}
            rows.append([f"{c}, {s}", r0[0], r0[min(3, its - 1)], r0[-1], spread(ends)])
    tables["experiments"] = md_table(["case, setting", "k = 0", f"k = {min(3, its - 1)}", f"k = {its - 1}",
                                      f"k = {its - 1} over {len(perts)} rounding probes: median (min–max)"], rows)

    def run_of(c, s, p, literal=False):
        base = dict(case=c, scale=cases[c], setting=s, pert=p, iterations=its)
        if literal and s in (HYBRID, "RefILC(L)+TrqILC(M)"):       # the two-stage settings read (9.12)
            base.update(gain_law="ch9_eq912", latch=False)
        return _rms(get(**base))
    per_probe = [ordering_checks({(c, s): run_of(c, s, p) for c in cases for s in settings}) for p in perts]
    lit_probe = ([ordering_checks({(c, s): run_of(c, s, p, True) for c in cases for s in settings}) for p in perts]
                 if "RefILC(L)+TrqILC(M)" in settings else None)
    orows = []
    for i, (name, ok, txt) in enumerate(per_probe[0]):
        n_ok = sum(chk[i][1] for chk in per_probe)
        lit = f"{sum(chk[i][1] for chk in lit_probe)}/{len(perts)}" if lit_probe else "–"
        orows.append([name, "yes" if ok else "**no**", f"{n_ok}/{len(perts)}", lit, txt])
    tables["orderings"] = md_table(["ordering (spec 06 §12.2)", "holds", "holds in rounding probes",
                                    "same, seed-literal (9.12a)", "measured (unperturbed)"], orows)
    data["experiments"] = exp_data
    data["orderings"] = [[n, ok, t] for n, ok, t in per_probe[0]]

    # gain laws: the (9.12) latch against the seed-literal schedule and the ch. 8 example
    grows = []
    for c in cases:
        variants = [("(9.12) with the e_p latch (default)",
                     dict(case=c, scale=cases[c], setting=HYBRID, iterations=its), {}),
                    ("(9.12) as in the seed (no latch)", dict(case=c, scale=cases[c], setting=HYBRID, iterations=its,
                                                              gain_law="ch9_eq912", latch=False), {}),
                    ("ch. 8 example schedule", dict(case=c, scale=cases[c], setting=HYBRID, iterations=its,
                                                    gain_law="ch8_example", latch=True), {})]
        for label, base, _ in variants:
            ends = [_rms(get(**dict(base, pert=p)))[-1] for p in perts]
            g_u = [get(**dict(base, pert=p))["metrics"][-1].get("gamma_u") for p in perts]
            grows.append([f"{c}, {label}", ends[0], spread(ends), fmt(max(ends) / min(ends) - 1.0),
                          " ".join(f"{g:.2f}" for g in g_u)])
    tables["gain_laws"] = md_table(["case, hybrid gain law", f"k = {its - 1}", "over rounding probes: median (min–max)",
                                    "spread (max/min − 1)", "γ_u of the last update, per probe"], grows)

    # the sensitivity itself: ||e_p|| and gamma_u per iteration, per probe, both (9.12) readings
    rrows = []
    two_stage = [s for s in (HYBRID, "RefILC(L)+TrqILC(M)") if s in settings]
    for c in cases:
        for st in two_stage:
            for label, extra in (("seed", dict(gain_law="ch9_eq912", latch=False)), ("latch", {})):
                for p in perts:
                    it = get(**dict(case=c, scale=cases[c], setting=st, iterations=its, pert=p, **extra))["metrics"]
                    first = next((m["k"] for m in it if m.get("ep_settled")), None)
                    ep = " ".join(fmt(m.get("ep2")) for m in it[max(0, its - 6):])
                    rrows.append([f"{c}, {st}", label, f"{p:+d}", ep,
                                  " ".join(f"{m.get('gamma_u', float('nan')):.2f}" for m in it),
                                  "–" if first is None else first, it[-1]["rms_truth"]])
    tables["rounding"] = md_table(["case, setting", "(9.12a)", "probe [ulp]",
                                   f"‖e_p‖₂ at k = {max(0, its - 6)}…{its - 1}",
                                   "γ_u per update k = 0…", "latched at k", f"RMS at k = {its - 1} [rad]"], rrows)

    # the demo: hybrid, accurate, disturbances, rejection on (as make demo)
    d0 = get(**dict(demo, seed=0, pert=0))
    drows = [[m["k"], m["rms_truth"], m["max_truth"], m.get("gamma_r"), m.get("gamma_u")] for m in d0["metrics"]]
    tables["demo"] = md_table(["k", "RMS load error (truth) [rad]", "max [rad]", "γ_r", "γ_u"], drows)
    srows = []
    for s in seeds:
        it = get(**dict(demo, seed=s, pert=0))["metrics"]
        # the estimator node's default beside the loop against the motor encoder alone (issue 22)
        ratio = [m["rms_estimator"] / m["rms_motor"] for m in it]
        srows.append([s, it[-1]["rms_truth"], it[-1].get("rms_estimator"), it[-1].get("rms_motor"),
                      statistics.median(ratio), max(ratio)])
    fin = [r[1] for r in srows]
    kkf = [r[2] for r in srows]
    worst = [r[5] for r in srows]
    probes = [_rms(get(**dict(demo, seed=0, pert=p)))[-1] for p in perts]
    srows.append([f"median (min–max), {len(seeds)} seeds", spread(fin), spread(kkf),
                  spread([r[3] for r in srows]), spread([r[4] for r in srows]), spread(worst)])
    srows.append([f"seed 0, {len(perts)} rounding probes", spread(probes), "–", "–", "–", "–"])
    tables["demo_seeds"] = md_table(["noise seed", f"RMS load error at k = {its - 1} [rad]",
                                     f"KKF-AG RMS error at k = {its - 1} [rad]",
                                     f"motor-only θ_m/N error at k = {its - 1} [rad]",
                                     "KKF / motor-only, median over iterations",
                                     "KKF / motor-only, worst iteration"], srows)
    data["demo"] = {"iterations": d0["metrics"], "seeds": {str(s): r for s, r in zip(seeds, srows)},
                    "rounding_probes": probes}

    # learning signals (no disturbances, 8 iterations) and the RefILC(L) README row
    sg = {r: _rms(get(**dict(case="accurate", scale="", setting=HYBRID, iterations=sig_its, disturbances=False,
                             signal=r, pert=0))) for r in ("load_encoder", "smoother", "estimate")}
    k_mid = min(3, sig_its - 1)
    tables["signals"] = md_table(["signal", "k = 0", f"k = {k_mid}", f"k = {sig_its - 1}"],
                                 [[f"`{k}`", v[0], v[k_mid], v[-1]] for k, v in sg.items()])
    r5 = _rms(get(**ref5))
    data["signals"], data["refilc_no_disturbances"] = sg, r5

    if not a.quick:
        tables["smoother_r11"], data["smoother_r11"] = smoother_scan()

    # beta peaks (Figure 8.5)
    from .convergence import compute
    brows = []
    for label, scale in (("accurate", ""), ("all ×1.15 / ×0.85", None), ("all ×1.5 / ×0.5", None),
                         ("Ĵ_ℓ ×1.15, k̂_j ×0.85 (SJ-B2)", "Jl=1.15,kj=0.85")):
        if scale is None:
            f = 1.15 if "1.15" in label else 1.5
            scale = ",".join(f"{k}={f}" for k in ("Jm", "Jl", "kj", "dj", "dm"))
        b = compute(scale)
        p, w = b["peaks"], b["peak_w"]

        # an accurate model gives rounding-level peaks (~1e-16, CPU-dependent): printed as a bound
        def cell(k, p=p, w=w):
            return ("< 1e-9" if p[k] < 1e-9 else fmt(p[k])) + (f" at {w[k]:.0f} rad/s" if p[k] > 0.5 else "")
        brows.append([label, cell("beta_r_L"), cell("beta_u_L"), cell("beta_r_M")])
        data.setdefault("beta", {})[label] = {"peaks": p, "peak_w": w}
    tables["beta"] = md_table(["nominal model", "β_r(L)", "β_u(L)", "β_r = β_u (M)"], brows)

    # the demo on the ROS graph, against the twin
    if not a.no_graph:
        g = graph_demo(its)
        t = d0["metrics"]
        grows = [[m["k"], m["rms_truth"], n["rms_truth"], "yes" if m["rms_truth"] == n["rms_truth"] else "**no**"]
                 for m, n in zip(g["iterations"], t)]
        tables["graph_twin"] = md_table(["k", "graph RMS [rad]", "twin RMS [rad]", "bit-identical"], grows)
        refused = g.get("refused_iterations", [])
        tables["graph_twin"] += (f"\n{len(refused)} iteration(s) refused and re-run on the graph"
                                 + (": " + "; ".join(f"k={r['k']}" for r in refused) if refused else "") + ".\n")
        lines = [f"campaign 'demo': {its} iterations of {HYBRID} on the single-joint testbed (ROS graph, lockstep) "
                 f"-> bags/demo"]
        for m in g["iterations"]:
            k = m["k"]
            bar = "#" * (k + 1) + "." * (its - k - 1)
            lines.append(f"[{bar}] iter {k}/{its - 1} | RMS load error {m['rms_truth']:.3e} rad (truth), max "
                         f"{m['max_truth']:.3e} | KKF RMS {m['rms_estimator']:.2e} | … s")
        r0, rl = g["iterations"][0]["rms_truth"], g["iterations"][-1]["rms_truth"]
        lines.append(f"done: RMS load error {r0:.3e} -> {rl:.3e} rad (x{rl / r0:.3f}), … x real time; "
                     f"report: bags/demo/report.md")
        tables["demo_output"] = "```\n" + "\n".join(lines) + "\n```\n"
        # wall and training times are the machine's, not the result's: kept out, so that a second run
        # writes the same file (issue 10); bench_graph measures them
        timing = ("wall_s", "train_time_s")
        data["graph"] = {"iterations": [{k: v for k, v in m.items() if k not in timing} for m in g["iterations"]],
                         "refused": refused}

    # README rows
    h = _rms(d0)
    b2 = ({s: exp_data[f"15%|{s}"]["rms"] for s in ("RefILC(L)", "RefILC(L)+TrqILC(M)", HYBRID)}
          if "15%" in cases else {})
    rr = [["RefILC(L), accurate model, no disturbances", "“near the load-encoder resolution” (4.36e-5 rad)",
           f"RMS {fmt(r5[0])} → {fmt(r5[-1])} rad in {len(r5) - 1} iterations",
           "`test/graph/test_graph_campaign.py`"],
          ["hybrid ILC, accurate model, all disturbances (SJ-A, `make demo`)",
           "all settings about equal, near 4.4e-5 rad",
           f"{fmt(h[0])} → {fmt(h[-1])} rad (rounding probes: {spread(probes)}; {len(seeds)} noise seeds: "
           + ("identical" if len(set(fin)) == 1 else spread(fin)) + ")",
           "`docs/ilc.md`"]]
    if b2:
        ok = {n: (o, t) for n, o, t in per_probe[0]}
        n_ok = {n: sum(c[i][1] for c in per_probe) for i, (n, _, _) in enumerate(per_probe[0])}
        order = "15 %: order hybrid < RefILC(L) < RefILC(L)+TrqILC(M) at the end"
        worse = "15 %: (iv) RefILC(L)+TrqILC(M) worse than its initial run"
        lit = ({n: sum(c[i][1] for c in lit_probe) for i, (n, _, _) in enumerate(lit_probe[0])}
               if lit_probe else {})
        lit_txt = (f"; with the seed-literal (9.12a): {lit[order]}/{len(perts)} and {lit[worse]}/{len(perts)}"
                   if lit else "")
        rr.append(["15 % model error (SJ-B2)",
                   "hybrid best and ~monotone; RefILC(L) non-monotonic; RefILC(L)+TrqILC(M) worst, worse than initial",
                   f"{ok[order][1]}: order {'holds' if ok[order][0] else '**does not hold**'} "
                   f"({n_ok[order]}/{len(perts)} probes); (L)+(M) worse than initial: "
                   f"{'yes' if ok[worse][0] else '**no**'} ({n_ok[worse]}/{len(perts)} probes){lit_txt}",
                   "`docs/ilc.md`, `test/ilc/test_ilc_schemes.py`"])
    bt = data["beta"]["Ĵ_ℓ ×1.15, k̂_j ×0.85 (SJ-B2)"]
    rr.append(["β peaks, SJ-B2 model (Figure 8.5, spec 06 §6)", "1.15@65 rad/s, 0.07, 1.84@58 rad/s",
               f"{fmt(bt['peaks']['beta_r_L'])}@{bt['peak_w']['beta_r_L']:.0f}, {fmt(bt['peaks']['beta_u_L'])}, "
               f"{fmt(bt['peaks']['beta_r_M'])}@{bt['peak_w']['beta_r_M']:.0f}", "`docs/ilc.md`"])
    if "graph" in data:
        same = all(m["rms_truth"] == n["rms_truth"] for m, n in zip(data["graph"]["iterations"], d0["metrics"]))
        rr.append(["graph vs twin, per-iteration RMS (demo campaign)", "equal",
                   "bit-identical every iteration" if same else "**differ**", "`docs/ilc.md`"])
    rr.append(["KKF-AG beside the ILC loop (estimator node defaults), demo's last iteration", "~1e-4 rad",
               f"{spread(kkf)} rad over {len(seeds)} noise seeds; worst iteration {spread(worst)}× motor-only "
               "(issue 22 asks ≤ 0.6×; `docs/estimation.md`)", "`bags/demo/report.md`"])
    rr.append(["ILC without a load encoder: offline KKF + RTS smoother as learning signal (spec 06 §7 idea)", "–",
               f"{fmt(sg['smoother'][0])} → {fmt(sg['smoother'][-1])} rad in {sig_its - 1} iterations "
               f"(load encoder {fmt(sg['load_encoder'][-1])}; causal estimate {fmt(sg['estimate'][-1])})",
               "`docs/ilc.md`"])
    tables["readme"] = md_table(["quantity", "seed / spec", "measured here", "where"], rr)

    cmd = "reproduce_ch8" + ("" if argv is None else " " + " ".join(argv))
    if argv is None and len(sys.argv) > 1:
        cmd = "reproduce_ch8 " + " ".join(sys.argv[1:])
    path = write_result("ch8_ilc", data, tables, command=cmd, seeds=list(seeds),
                        extra={"rounding_perturbations_ulps": list(perts), "iterations": its},
                        root=a.results)
    print(f"done in {time.monotonic() - t_all:.0f} s: {path}")
    return 0


SCAN_R11 = (8.2e-9, 1e-7, 1e-6, 1e-5, 3e-5, 1e-4, 1e-2)      # rad^2, the smoother's R11 (docs/ilc.md)


def smoother_scan(em_iterations: int = 30) -> tuple[str, dict]:
    """RMS error of the smoothed load angle against truth on one twin record (hybrid, iteration 0,
    accurate model, no disturbances) by R11, beside the causal KKF-AG, the Torsion baseline, the
    load encoder and EM on R. (Uses ground truth: it is an evaluation, not the default's source.)"""
    import numpy as np

    from flexjoint_control.baseline import PIDGains
    from flexjoint_estimation.kkf import TABLE_3_1, combine_accelerometers
    from flexjoint_estimation.pipeline import EstimatorSettings, model_from_settings
    from flexjoint_estimation.smoother import kkf_smooth
    from flexjoint_sim import interfaces as ifc
    from flexjoint_sim.params import load_single_joint_config

    from .campaign import desired_trajectory
    from .trainer import smoothed_load_angle
    from .twin import Twin, TwinSetup
    sim = load_single_joint_config()
    d = desired_trajectory(sim.Ts)
    rec = Twin(TwinSetup(sim, {}, PIDGains())).run_iteration(0, 0, d, d, None, 0, {"joint_names": ["joint1"]})
    truth = rec.streams[ifc.GROUND_TRUTH]["position"][:, 0]
    rms = lambda x: float(np.sqrt(np.mean((np.asarray(x).ravel() - truth) ** 2)))   # noqa: E731
    rows, data = [], {}
    for r11 in SCAN_R11:
        v = rms(smoothed_load_angle(rec, r11))
        data[repr(r11)] = v
        rows.append([f"smoother, R₁₁ = {fmt(r11)} rad²" + (" (default)" if r11 == 1e-5 else ""), v])
    s = EstimatorSettings(filter="kkf_ag", R=f"{1e-5!r},{TABLE_3_1['n_vl']!r}")
    model = model_from_settings(s)
    js, i1, i2 = (rec.streams[t] for t in (ifc.JOINT_STATES, ifc.LOAD_IMU_1, ifc.LOAD_IMU_2))
    acc = combine_accelerometers(i1["acc_x"][:, 0], i2["acc_x"][:, 0], model.R_a)
    em = kkf_smooth(js["position"][:, 0] * model.N, acc, i1["gyro_z"][:, 0], s, model, em_R=em_iterations)
    data["em"] = {"R11": float(em["R_diag"][0]), "rms": rms(em["theta_l"])}
    rows.append([f"smoother, EM on R ({em_iterations} iterations max): R₁₁ → {fmt(em['R_diag'][0])} rad²",
                 data["em"]["rms"]])
    for label, x in (("causal KKF-AG (the estimator node, defaults)", rec.streams[ifc.LOAD_ESTIMATE]["position"]),
                     ("Torsion baseline θ_m/N", js["position"]),
                     ("load encoder", rec.streams[ifc.LOAD_ENCODER]["position"])):
        data[label] = rms(x)
        rows.append([label, data[label]])
    return md_table(["load-angle signal", "RMS error against truth [rad]"], rows), data


def graph_demo(iterations: int) -> dict:
    """`make demo` itself (hybrid, accurate, disturbances, rejection on), into a scratch folder."""
    import tempfile

    from .campaign import CampaignConfig, run_graph_campaign
    from .trainer import TrainerConfig
    with tempfile.TemporaryDirectory() as tmp:
        print(f"demo campaign on the ROS graph ({iterations} iterations) ...", flush=True)
        cfg = CampaignConfig(name="demo", iterations=iterations, bags_dir=tmp, disturbances=True,
                             trainer=TrainerConfig(setting=HYBRID))
        return run_graph_campaign(cfg, verbose=True)


if __name__ == "__main__":
    raise SystemExit(main())
