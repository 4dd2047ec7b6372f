"""make bench: the arm's 10-iteration learning campaign on the ROS graph, against its twin, in one run.

  * `campaign --robot fanuc_m16ib --path ch5_square --setting 'RefILC(L)+TrqILC(L)'` (seed 0, 10
    iterations of the 5 s ch. 5 square): plant, controller, recorder as processes on a private
    ROS domain, one MCAP bag per iteration, plan k+1 trained from bag k (ch. 5 offline estimator
    included); wall time from start-up to the last plan;
  * the same campaign on the in-process twin (trained from its own bags), side by side;
  * per iteration: are the plan (digest) and the learned-from record (hash) of the graph the twin's?
  * the twin once more learning from its in-memory records (as `experiments` / reproduce_ch9 do):
    the bag's joint_states carry q_m / N, so learning from a bag sees q_m to rounding (<= 1e-13
    rad); the first iteration where that changes the plan and the TCP RMS of both at k = 9.
Goal (issue 17): the graph campaign finishes in <= 10 minutes on this 2-core machine.
Writes docs/results/bench_arm_campaign.json/.md (volatile: date and load recorded).
"""
from __future__ import annotations

import sys
import tempfile
import time

from flexjoint_ilc.arm.campaign import ArmCampaignConfig, run_arm_campaign
from flexjoint_ilc.arm.trainer import ArmTrainerConfig

ITERATIONS, SEED, SETTING, PATH = 10, 0, "RefILC(L)+TrqILC(L)", "ch5_square"
GOAL_S = 600.0


def _campaign(runner: str, folder: str, bags: bool = True) -> tuple[dict, float]:
    cfg = ArmCampaignConfig("bench", PATH, ITERATIONS, SEED, "", ArmTrainerConfig(setting=SETTING),
                            bags_dir=folder, write_bags=bags)
    t = time.monotonic()
    s = run_arm_campaign(cfg, runner=runner)
    return s, time.monotonic() - t


def main() -> int:
    from flexjoint_sim.results import fmt, md_table, write_result
    with tempfile.TemporaryDirectory(prefix="bench_arm_campaign_") as tmp:
        print(f"graph campaign: {ITERATIONS} iterations of {SETTING} on {PATH} ...", flush=True)
        g, g_wall = _campaign("graph", f"{tmp}/graph")
        print("the same campaign on the twin ...", flush=True)
        t, t_wall = _campaign("twin", f"{tmp}/twin")
        print("the twin learning from its in-memory records ...", flush=True)
        mem, _ = _campaign("twin", f"{tmp}/memory", bags=False)
    gi, ti, mi = g["iterations"], t["iterations"], mem["iterations"]
    differ = [a["k"] for a, b in zip(ti, mi) if a["plan_digest"] != b["plan_digest"]]
    equal = [a["plan_digest"] == b["plan_digest"] and a["record_hash"] == b["record_hash"]
             and a["tcp_rms"] == b["tcp_rms"] for a, b in zip(gi, ti)]
    per_it = sorted(m["wall_s"] for m in gi)
    out = {"iterations": len(gi), "graph_wall_s": g_wall, "twin_wall_s": t_wall, "graph_over_twin": g_wall / t_wall,
           "graph_iteration_s_median": per_it[len(per_it) // 2], "graph_iteration_s_max": per_it[-1],
           "graph_first_iteration_s": gi[0]["wall_s"], "iterations_equal_to_twin": sum(equal),
           "refused_iterations": len(g["refused_iterations"]), "stopped": g["stopped"],
           "tcp_rms_first_last_mm": [gi[0]["tcp_rms"] * 1e3, gi[-1]["tcp_rms"] * 1e3], "goal_s": GOAL_S,
           "in_memory_first_other_plan_k": differ[0] if differ else None,
           "in_memory_tcp_rms_last_mm": mi[-1]["tcp_rms"] * 1e3}
    met = "met" if g_wall <= GOAL_S and len(gi) == ITERATIONS else "**not met**"
    rows = [[f"arm campaign on the ROS graph, {len(gi)} iterations of the 5 s ch5 square ({SETTING}), "
             "plant + controller + recorder, trainer with the ch5 estimator",
             f"{fmt(g_wall / 60)} min (goal ≤ {fmt(GOAL_S / 60)} min: {met}); per iteration median "
             f"{fmt(out['graph_iteration_s_median'])} s, first {fmt(gi[0]['wall_s'])} s"],
            ["same campaign on the in-process twin (side by side)",
             f"{fmt(t_wall / 60)} min (graph / twin {fmt(g_wall / t_wall)}×)"],
            ["iterations whose plan and record equal the twin's to the bit",
             f"{sum(equal)} of {len(gi)} (refused {len(g['refused_iterations'])})"],
            ["twin learning from in-memory records (as reproduce_ch9) instead of bags: first other plan, "
             "TCP RMS at the last k (bags / in memory)",
             f"k = {differ[0] if differ else '–'}; {fmt(ti[-1]['tcp_rms'] * 1e3)} / {fmt(mi[-1]['tcp_rms'] * 1e3)} mm"]]
    tab = md_table(["measure", "value"], rows)
    write_result("bench_arm_campaign", out, {"readme": tab}, command="python bench/bench_arm_campaign.py",
                 seeds=[SEED], volatile=True)
    print(tab)
    return 0 if all(equal) and len(gi) == ITERATIONS else 1


if __name__ == "__main__":
    sys.exit(main())
