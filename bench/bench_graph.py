"""make bench: speed figures measured side by side in one run (the machine is shared and noisy).

  * lockstep ROS graph: simulated time / wall time per iteration (plant, controller, estimator and
    recorder as processes over DDS), median over iterations;
  * in-process twin on the same campaign: the same ratio;
  * trainer: time to compute plan k+1 from bag k (reading the bag + the update), median;
  * plant core step cost.
Writes bench/results_graph.json; the README quotes these numbers.
"""
from __future__ import annotations

import json
import statistics
import tempfile
import time
import timeit
from pathlib import Path

from flexjoint_ilc.campaign import CampaignConfig, run_graph_campaign, run_twin_campaign
from flexjoint_ilc.trainer import TrainerConfig, train_from_bag


def main() -> None:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        cfg = CampaignConfig(name="bench", iterations=3, bags_dir=tmp, timeout_s=180, disturbances=True)
        print("lockstep graph: hybrid ILC, 3 iterations x 4 s ...", flush=True)
        g = run_graph_campaign(cfg, verbose=False)
        twin = run_twin_campaign(CampaignConfig(name="bench_twin", iterations=3, bags_dir=tmp, disturbances=True),
                                 verbose=False, write=False)
        sim_s = 4.001
        g_ratio = [sim_s / m["wall_s"] for m in g["iterations"]]
        t_ratio = [sim_s / m["wall_s"] for m in twin["iterations"]]
        bag = Path(tmp) / "bench" / "iter_000"
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            train_from_bag(bag, TrainerConfig())
            times.append(time.perf_counter() - t0)
        update_only = statistics.median(m["train_time_s"] for m in g["iterations"] if "train_time_s" in m)
        from flexjoint_ilc.bagio import read_iteration
        from flexjoint_ilc.trainer import train, trainer_streams
        per_setting = {}
        for setting in ("RefILC(L)", "RefILC(L)+TrqILC(L)", "RefILC(L)+TrqILC(M)", "NormOpt(L)"):
            tc = TrainerConfig(setting=setting)
            rec = read_iteration(bag, streams=trainer_streams(tc))
            train(rec, tc)  # warm-up (NormOpt builds its lifted impulse response once per model)
            per_setting[setting] = min(timeit.repeat(lambda: train(rec, tc), number=1, repeat=5))
        tc = TrainerConfig(learning_signal="smoother")          # hybrid, KKF + RTS learning signal
        rec = read_iteration(bag, streams=trainer_streams(tc))
        train(rec, tc)
        per_setting["RefILC(L)+TrqILC(L), smoother signal"] = min(timeit.repeat(lambda: train(rec, tc), number=1,
                                                                              repeat=5))
    from flexjoint_sim.params import load_single_joint_config
    from flexjoint_sim.single_joint import SingleJointPlant
    plant = SingleJointPlant(load_single_joint_config(), seed=0)
    n = 20000
    step_us = min(timeit.repeat(lambda: (plant.sense(), plant.step(0.01)), number=n, repeat=3)) / n * 1e6
    out = {
        "graph_lockstep_x_realtime": statistics.median(g_ratio),
        "graph_lockstep_x_realtime_per_iteration": g_ratio,
        "twin_x_realtime": statistics.median(t_ratio),
        "twin_over_graph": statistics.median(t_ratio) / statistics.median(g_ratio),
        "trainer_bag_to_plan_s": statistics.median(times),
        "trainer_update_only_s": update_only,
        "trainer_update_s_per_setting": per_setting,
        "plant_sense_step_us": step_us,
        "rms_graph": [m["rms_truth"] for m in g["iterations"]],
        "rms_twin": [m["rms_truth"] for m in twin["iterations"]],
    }
    print()
    print(f"{'measure':44s} value")
    print(f"{'lockstep graph speed (x real time)':44s} {out['graph_lockstep_x_realtime']:.2f}")
    print(f"{'in-process twin speed (x real time)':44s} {out['twin_x_realtime']:.2f}")
    print(f"{'twin / graph speed ratio':44s} {out['twin_over_graph']:.1f}")
    print(f"{'trainer: bag k -> plan k+1 (s, 4001 samples)':44s} {out['trainer_bag_to_plan_s']:.3f}")
    print(f"{'trainer: update law only, hybrid (s)':44s} {out['trainer_update_only_s']:.4f}")
    for k, v in per_setting.items():
        print(f"{'  update ' + k + ' (s)':44s} {v:.4f}")
    print(f"{'plant core sense+step (us)':44s} {out['plant_sense_step_us']:.1f}")
    Path(__file__).with_name("results_graph.json").write_text(json.dumps(out, indent=2))
    from flexjoint_sim.results import md_table, write_result
    ps = per_setting
    rows = [["lockstep ROS graph, ILC campaign (plant, controller, estimator, recorder as processes)",
             f"{out['graph_lockstep_x_realtime']:.2f}× real time"],
            ["in-process twin, same campaign", f"{out['twin_x_realtime']:.1f}× real time "
                                               f"({out['twin_over_graph']:.1f}× the graph)"],
            ["trainer: bag k → plan k+1 (read 4001-sample bag + update)", f"{out['trainer_bag_to_plan_s']:.2f} s"],
            ["trainer update alone: RefILC(L) / hybrid / RefILC(L)+TrqILC(M) / NormOpt(L) / hybrid with the smoother "
             "signal", " / ".join(f"{v * 1e3:.1f}" for v in ps.values()) + " ms (goal ≤ 0.1 s: "
             + ("met" if max(ps.values()) <= 0.1 else "**not met**") + ")"],
            ["single-joint plant core, sense + step", f"{out['plant_sense_step_us']:.1f} µs"]]
    write_result("bench_graph", out, {"readme": md_table(["measure", "value"], rows)},
                 command="python bench/bench_graph.py", volatile=True)


if __name__ == "__main__":
    main()
