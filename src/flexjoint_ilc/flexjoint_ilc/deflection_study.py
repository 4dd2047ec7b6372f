"""Issue 22 study: the KKF-AG's pseudo-measurement error as a white-equivalent R11 (the default,
``deflection_model:=white``) against a Gauss-Markov deflection state (``gauss_markov``), measured
where the issue's acceptance items are:

* the demo's iterations (``make demo``'s campaign on the in-process twin, which runs the estimator
  node's core beside the loop): KKF / motor-only RMS per iteration, per noise seed;
* seed ch. 3 (``reproduce``'s "KKF-AG default" row, spec 02 §8): S1/S2 (one chirp record per seed,
  the default row has no per-scenario setting, so S1 = S2) and S3 (tracking), plants L and NL.

    python -m flexjoint_ilc.deflection_study --seeds 5 [--result deflection_model]

No value is chosen here: each mode runs with the node's defaults plus ``deflection_model``.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

MODES = ("white", "gauss_markov")
DEMO_ITERATIONS = 10


def demo_ratios(seed: int, mode: str) -> list:
    """KKF / motor-only RMS per demo iteration (twin, noise seed ``seed``)."""
    from .campaign import CampaignConfig, run_campaign
    cfg = CampaignConfig(name="demo", iterations=DEMO_ITERATIONS, disturbances=True, base_seed=seed,
                         estimator_params={"deflection_model": mode})
    its = run_campaign(cfg, "twin", verbose=False, write=False)["iterations"]
    return [m["rms_estimator"] / m["rms_motor"] for m in its]


def ch3_rows(seed: int, plant: str, modes=MODES) -> dict:
    """{scenario: {mode: (rms, motor-only rms)}} of reproduce's default row on one seed's records."""
    from flexjoint_control import repro_ch3 as rc
    out = {}
    records = (("S1/S2", rc.simulate_chirp(plant, seed, 50.0, 10)),
               ("S3", rc.simulate_tracking(plant, seed, 30.0, 10)))
    for sc, d in records:
        motor = rc.rms(d["th_m_enc"] / d["N"] - d["th_l_enc"])
        for mode in modes:
            r = rc.run_filter(rc.scenario_settings("S1", rc.DEFAULT, deflection_model=mode), d)
            out.setdefault(sc, {})[mode] = (rc.rms(r["theta_l"] - d["th_l_enc"]), motor)
    return out


def _spread(v, scale=1.0, f="{:.3f}") -> str:
    v = [x * scale for x in v]
    return f"{f.format(statistics.median(v))} ({f.format(min(v))}–{f.format(max(v))})"


def tables(demo: dict, ch3: dict, seeds) -> dict:
    from flexjoint_sim.results import md_table
    rows = []
    for s in seeds:
        for mode in MODES:
            r = demo[mode][str(s)]
            rows.append([s, mode, f"{max(r):.2f}", f"{statistics.median(r):.2f}", sum(v <= 0.6 for v in r),
                         " ".join(f"{v:.2f}" for v in r)])
    for mode in MODES:
        allr = [v for s in seeds for v in demo[mode][str(s)]]
        rows.append([f"all {len(seeds)} seeds", mode, f"{max(allr):.2f}", f"{statistics.median(allr):.2f}",
                     f"{sum(v <= 0.6 for v in allr)} of {len(allr)}", "–"])
    t_demo = md_table(["noise seed", "deflection_model", "worst iteration", "median", "iterations ≤ 0.6",
                       "KKF / motor-only, k = 0…9"], rows)
    rows = []
    for key in sorted(ch3):
        for mode in MODES:
            v = np.array(ch3[key][mode])
            rows.append([key, mode, _spread(v[:, 0], 1e3), _spread(v[:, 1], 1e3), _spread(v[:, 0] / v[:, 1])])
    t_ch3 = md_table(["scenario-plant", "deflection_model", "RMS error [mrad], median (min–max)",
                      "motor-only θ_m/N [mrad]", "KKF / motor-only"], rows)
    return {"demo": t_demo, "ch3": t_ch3}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--out", default="deflection_study", help="folder for results.json / results.md")
    ap.add_argument("--result", default=None, metavar="NAME", help="also write docs/results/NAME.json/.md")
    ap.add_argument("--skip-ch3", action="store_true")
    a = ap.parse_args(argv)
    seeds = list(range(a.seeds))
    t0 = time.perf_counter()
    demo = {m: {} for m in MODES}
    for s in seeds:
        for mode in MODES:
            demo[mode][str(s)] = r = demo_ratios(s, mode)
            print(f"demo seed {s} {mode:12s} worst {max(r):.2f} median {statistics.median(r):.2f} | "
                  + " ".join(f"{v:.2f}" for v in r) + f"  [{time.perf_counter() - t0:.0f} s]", flush=True)
    ch3 = {}
    if not a.skip_ch3:
        for plant in ("L", "NL"):
            for s in seeds:
                for sc, per in ch3_rows(s, plant).items():
                    for mode, v in per.items():
                        ch3.setdefault(f"{sc}-{plant}", {}).setdefault(mode, []).append(v)
                print(f"ch3 plant {plant} seed {s}: " + ", ".join(
                    f"{k} {m} {ch3[k][m][-1][0] / ch3[k][m][-1][1]:.3f}" for k in sorted(ch3) if k.endswith(plant)
                    for m in MODES) + f"  [{time.perf_counter() - t0:.0f} s]", flush=True)
    tabs = tables(demo, ch3, seeds)
    md = "\n\n".join(tabs.values())
    print("\n" + md)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.md").write_text(md + "\n")
    (out / "results.json").write_text(json.dumps({"demo": demo, "ch3": ch3, "seeds": seeds}, indent=1))
    if a.result:
        from flexjoint_sim.results import write_result
        cmd = "python -m flexjoint_ilc.deflection_study " + " ".join(argv if argv is not None else sys.argv[1:])
        path = write_result(a.result, {"demo": demo, "ch3": ch3}, tabs, command=cmd.strip(), seeds=seeds)
        print("result file:", path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
