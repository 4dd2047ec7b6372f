"""Crash-safe recording on the real graph (issue 11 item 1): SIGKILL the recorder at random moments.

For each kill the graph (plant, controller, estimator, recorder as processes, lockstep, a private
ROS domain) records one ILC iteration and the recorder is SIGKILLed at a random moment of it.
The bag is then rebuilt with `recover` and read back by rosbags and by mcap's default reader.
Two references, both at 0.2 s (wall) before the kill: (a) the joint_states samples this script
received (what the graph produced; a sample counts as kept on a stream when that stream has a
message with its stamp), and (b) what the recorder reported on its diagnostics as recorded (5 Hz).
Samples the recorder had not yet taken from DDS when it died are lost with its process whatever the
file format, so (a) also measures how far a busy recorder lags; (b) is the file's own crash safety.

    python bench/bench_recorder_kill.py [--kills 10] [--seed 0]

Writes docs/results/bench_recorder_kill.{json,md} (per kill and min / median over the kills).
"""
from __future__ import annotations

import argparse
import json
import os
import random
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from flexjoint_ilc.bagio import TYPESTORE, valid_stamp_ns
from flexjoint_ilc.campaign import CampaignConfig, GraphRunner, desired_trajectory, joint_trajectory_msg
from flexjoint_ilc.mcapbag import recover_bag
from flexjoint_ilc.trainer import Plan
from flexjoint_sim import interfaces as ifc
from flexjoint_sim.params import load_single_joint_config
from flexjoint_sim.results import fmt, md_table, write_result

MARGIN_S = 0.2


def pct(x) -> str:
    return "–" if x is None or x != x else f"{100 * x:.1f} %"


def stamps_by_topic_rosbags(bag) -> dict:
    out = {}
    with AnyReader([bag], default_typestore=TYPESTORE) as r:
        for c, _t, raw in r.messages():
            out.setdefault(c.topic.lstrip("/"), set()).add(valid_stamp_ns(raw))
    return out


def stamps_by_topic_mcap(bag) -> dict:
    out = {}
    with open(next(Path(bag).glob("*.mcap")), "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages():        # the library's default (seeking) reader
            out.setdefault(ch.topic.lstrip("/"), set()).add(valid_stamp_ns(m.data))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kills", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-write", action="store_true", help="print only, do not write the result file")
    ap.add_argument("--keep", default="", help="keep the bags in this folder (default: a temporary one)")
    a = ap.parse_args(argv)
    rng = random.Random(a.seed)
    domain = 100 + (os.getpid() % 100)
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    Ts = load_single_joint_config().Ts
    desired = desired_trajectory(Ts)
    N_s = desired.shape[0]
    plan = Plan(desired.copy(), 0 * desired, ["joint1"], Ts, {})
    rows, kills = [], []
    with tempfile.TemporaryDirectory() as tmp:
        if a.keep:
            tmp = a.keep
            Path(tmp).mkdir(parents=True, exist_ok=True)
        folder = Path(tmp)
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState

        from flexjoint_sim.rosutil import ns_from_stamp, qos_stream
        for k in range(a.kills):
            # a fresh graph per kill: a recorder restarted beside running publishers first receives
            # their transient-local history (thousands of old samples per stream) and lags behind
            cfg = CampaignConfig(name=f"kill_{k}", iterations=1, bags_dir=tmp, timeout_s=120, disturbances=True,
                                 domain_id=domain)
            run = GraphRunner(cfg, folder / f"graph_{k}", N_s, Ts)
            seen: list[tuple[float, int]] = []
            run.orch.node.create_subscription(JointState, ifc.JOINT_STATES,
                                              lambda m: seen.append((time.monotonic(), ns_from_stamp(m.header.stamp))),
                                              qos_stream(5000))
            progress: list[tuple[float, dict]] = []             # the recorder's own count of what it recorded

            def on_diag(msg, progress=progress):
                for s_ in msg.status:
                    if s_.name == "/recorder":
                        v = {kv.key[9:]: int(kv.value) for kv in s_.values if kv.key.startswith("recorded.")}
                        if v:
                            progress.append((time.monotonic(), v))
            run.orch.node.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, on_diag, qos_stream(500))
            orch, st = run.orch, run.orch.status
            rec_proc = next(p for spec, p, _ in run.graph.procs if spec.executable == "recorder_node")
            bag = folder / f"iter_{k:03d}"
            try:
                resp = orch.call(orch.cli_reset, orch.Trigger.Request(), "plant/reset", run.graph)
                t0 = json.loads(resp.message)["t_ns"]
                orch.call(orch.cli_est_reset, orch.Trigger.Request(), "estimator/reset", run.graph)
                meta = {"schema_version": 1, "iteration_k": k, "Ts": Ts, "N_s": N_s, "joint_names": ["joint1"],
                        "robot": "single_joint", "t0_ns": t0, "bag_path": str(bag)}
                orch.pub_desired.publish(joint_trajectory_msg(desired, None, ["joint1"], Ts, t0))
                orch.pub_plan.publish(joint_trajectory_msg(plan.positions, plan.effort, ["joint1"], Ts, t0))
                orch.pub_meta.publish(orch.String(data=json.dumps(meta)))
                orch.spin_until(lambda: st.get("/controller", {}).get("plan_t0_ns") == str(t0), "plan armed", graph=run.graph)
                orch.spin_until(lambda: st.get("/recorder", {}).get("state") == "recording"
                                and st["/recorder"].get("iteration_k") == str(k)
                                and st["/recorder"].get("unmatched") == "", "recorder recording", graph=run.graph)
                seen.clear()
                orch.call(orch.cli_run, orch.SetBool.Request(data=True), "plant/run", run.graph)
                t_start = time.monotonic()
                kill_after = rng.uniform(0.5, 3.5)
                while time.monotonic() < t_start + kill_after:
                    orch.executor.spin_once(timeout_sec=0.005)
                os.killpg(rec_proc.pid, signal.SIGKILL)
                t_kill = time.monotonic()
                rec_proc.wait(10)
                run.graph.procs = [e for e in run.graph.procs if e[1] is not rec_proc]
                while time.monotonic() < t_kill + 0.3:
                    orch.executor.spin_once(timeout_sec=0.005)
            finally:
                run.close()
            due = {s for t, s in seen if t <= t_kill - MARGIN_S and s >= t0}
            had = ([v for t, v in progress if t <= t_kill - MARGIN_S] or [{}])[-1]
            report = recover_bag(bag, TYPESTORE)
            by = {"rosbags": stamps_by_topic_rosbags(bag), "mcap": stamps_by_topic_mcap(bag)}
            # (a) what the graph produced: samples this script received up to 0.2 s before the kill
            frac = {r: {tp: (len(due & got.get(tp, set())) / len(due)) if due else float("nan")
                        for tp in ifc.SAMPLE_TOPICS} for r, got in by.items()}
            # (b) what the recorder had taken in by then (its own progress report)
            frac_rec = {r: {tp: min(1.0, len(got.get(tp, ())) / n) for tp, n in had.items() if n}
                        for r, got in by.items()}
            kept = {r: min(v.values()) for r, v in frac.items()}
            kept_rec = {r: min(v.values()) if v else float("nan") for r, v in frac_rec.items()}
            lag = len(due) - min(had.values()) if had else None
            f0 = report["files"][0]
            kills.append({"k": k, "kill_after_s": kill_after, "samples_due": len(due), "recorder_had": had,
                          "recorder_lag_samples": lag, "fraction_kept": frac, "min_fraction": kept,
                          "fraction_kept_of_recorded": frac_rec, "min_fraction_of_recorded": kept_rec,
                          "dropped_tail_bytes": f0.get("dropped_tail_bytes", 0), "status": f0["status"],
                          "loadavg": os.getloadavg()[0]})
            rows.append([k, fmt(kill_after), len(due), lag if lag is not None else "–",
                         pct(kept["rosbags"]), pct(kept["mcap"]), pct(kept_rec["rosbags"]), pct(kept_rec["mcap"]),
                         f0.get("dropped_tail_bytes", 0), f"{os.getloadavg()[0]:.1f}"])
            print(f"kill {k}: after {kill_after:.2f} s, {len(due)} samples due, recorder {lag} behind; kept "
                  f"(worst stream) rosbags {pct(kept['rosbags'])}, mcap {pct(kept['mcap'])}; of what the recorder "
                  f"had: {pct(kept_rec['rosbags'])}, {pct(kept_rec['mcap'])}", flush=True)
    def stats(key, r):
        v = [x[key][r] for x in kills if x[key][r] == x[key][r]]
        return {"min": min(v) if v else None, "median": statistics.median(v) if v else None}
    summary = {r: {"of_graph": stats("min_fraction", r), "of_recorded": stats("min_fraction_of_recorded", r)}
               for r in ("rosbags", "mcap")}
    for r, v in summary.items():
        print(f"{r}: over {len(kills)} kills, worst stream kept: of the graph's samples up to {MARGIN_S} s before the "
              f"kill min {v['of_graph']['min']}, median {v['of_graph']['median']}; of the recorder's "
              f"min {v['of_recorded']['min']}, median {v['of_recorded']['median']}")
    if not a.no_write:
        tables = {
            "kills": md_table(["kill", "after [s]", "samples due", "recorder behind [samples]",
                               "kept, rosbags", "kept, mcap", "kept of recorded, rosbags", "kept of recorded, mcap",
                               "tail dropped [bytes]", "load"], rows),
            "summary": md_table(["reader", "kills", "kept: min", "kept: median", "kept of recorded: min",
                                 "kept of recorded: median", "load average"],
                                [[r, len(kills), pct(v["of_graph"]["min"]), pct(v["of_graph"]["median"]),
                                  pct(v["of_recorded"]["min"]), pct(v["of_recorded"]["median"]),
                                  f"{min(x['loadavg'] for x in kills):.1f}–{max(x['loadavg'] for x in kills):.1f}"]
                                 for r, v in summary.items()])}
        path = write_result("bench_recorder_kill", {"kills": kills, "summary": summary, "margin_s": MARGIN_S}, tables,
                            command=["python", "bench/bench_recorder_kill.py", *sys.argv[1:]], seeds=[a.seed],
                            volatile=True)
        print(f"-> {path}")
    if any((v["of_graph"]["min"] or 0) < 0.95 for v in summary.values()):
        print("BELOW 95 % of the graph's samples on some kill (see the recorder lag column)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
