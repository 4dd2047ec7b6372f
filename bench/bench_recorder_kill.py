"""Crash-safe recording on the real graph (issue 11 item 1): SIGKILL the recorder at random moments.

For each kill the graph (plant, controller, estimator, recorder as processes, lockstep, a private
ROS domain) records one ILC iteration and the recorder is SIGKILLed at a random moment of it.
The bag is then rebuilt with `recover` and read back by rosbags and by mcap's default reader.
Two references, both 0.2 s (wall) before the kill: (a) the samples the plant had published (its
sim time as plant/run answers it, asked 0.2 s before the kill: independent of how late this
script receives samples, which under CPU hogs was 600 samples behind the recorder); a sample counts
as kept on a stream when that stream has a message with its stamp, "kept" is the worst stream's
share; and (b) what the recorder reported on its diagnostics as recorded (5 Hz). Samples the
recorder had not yet taken from DDS when it died are lost with its process whatever the file
format, so (a) also measures how far a busy recorder lags; (b) is the file's own crash safety.
"Behind at the kill": the plant's sim time asked right after the kill minus the newest sample the
bag holds on its worst stream, in samples (the plant's `recorder_window` bounds it, plus what was
in flight). Recorder CPU per message: the recorder process's CPU time (/proc) from plant/run to
the kill over the messages its recovered bag holds.

Conditions (10 kills each): the plant's default `recorder_window`, idle and under two CPU hogs
(`python -c 'while 1: pass'` x2), and the window off (0, the recorder's old free-running lag), idle.

    python bench/bench_recorder_kill.py [--kills 10] [--seed 0] [--conditions window,window_hogs,off]

Writes docs/results/bench_recorder_kill.{json,md} (per kill and min / median per condition).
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
CONDITIONS = {"window": ("default", 0), "window_hogs": ("default", 2), "off": (0, 0)}   # (recorder_window, hogs)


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


def _cpu_s(pid: int) -> float:
    """utime + stime of a process (s)."""
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def plant_t_ns(orch, graph) -> int:
    resp = orch.call(orch.cli_run, orch.SetBool.Request(data=True), "plant/run", graph)
    return int(json.loads(resp.message)["t_ns"])


def kill_once(k, cond, rng, folder, domain, Ts, desired, N_s, plan) -> dict:
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState, TimeReference

    from bench_safety import Hogs
    from flexjoint_sim.rosutil import ns_from_stamp, qos_latched, qos_stream
    window, hogs = CONDITIONS[cond]
    # a fresh graph per kill: a recorder restarted beside running publishers first receives
    # their transient-local history (thousands of old samples per stream) and lags behind
    cfg = CampaignConfig(name=f"kill_{cond}_{k}", iterations=1, bags_dir=str(folder), timeout_s=120,
                         disturbances=True, domain_id=domain, recorder_window=None if window == "default" else window)
    with Hogs(hogs):
        run = GraphRunner(cfg, folder / f"graph_{cond}_{k}", N_s, Ts)
        seen: list[tuple[float, int]] = []
        run.orch.node.create_subscription(JointState, ifc.JOINT_STATES,
                                          lambda m: seen.append((time.monotonic(), ns_from_stamp(m.header.stamp))),
                                          qos_stream(5000))
        progress: list[tuple[float, dict]] = []             # the recorder's own count of what it recorded
        through: list[int] = []                             # recorder/progress stamps

        def on_diag(msg, progress=progress):
            for s_ in msg.status:
                if s_.name == "/recorder":
                    v = {kv.key[9:]: int(kv.value) for kv in s_.values if kv.key.startswith("recorded.")}
                    if v:
                        progress.append((time.monotonic(), v))
        run.orch.node.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, on_diag, qos_stream(500))
        run.orch.node.create_subscription(TimeReference, ifc.RECORDER_PROGRESS,
                                          lambda m: m.source and through.append(ns_from_stamp(m.time_ref)),
                                          qos_latched())
        orch, st = run.orch, run.orch.status
        rec_proc = next(p for spec, p, _ in run.graph.procs if spec.executable == "recorder_node")
        bag = folder / f"iter_{cond}_{k:03d}"
        try:
            resp = orch.call(orch.cli_reset, orch.Trigger.Request(), "plant/reset", run.graph)
            t0 = json.loads(resp.message)["t_ns"]
            orch.call(orch.cli_est_reset, orch.Trigger.Request(), "estimator/reset", run.graph)
            meta = {"schema_version": 1, "iteration_k": k, "Ts": Ts, "N_s": N_s, "joint_names": ["joint1"],
                    "robot": "single_joint", "t0_ns": t0, "bag_path": str(bag)}
            orch.pub_desired.publish(joint_trajectory_msg(desired, None, ["joint1"], Ts, t0))
            orch.pub_plan.publish(joint_trajectory_msg(plan.positions, plan.effort, ["joint1"], Ts, t0))
            orch.pub_meta.publish(orch.String(data=json.dumps(meta)))
            orch.spin_until(lambda: st.get("/controller", {}).get("plan_t0_ns") == str(t0), "plan armed",
                            graph=run.graph)
            orch.spin_until(lambda: st.get("/recorder", {}).get("state") == "recording"
                            and st["/recorder"].get("iteration_k") == str(k)
                            and st["/recorder"].get("unmatched") == "", "recorder recording", graph=run.graph)
            seen.clear()
            cpu0 = _cpu_s(rec_proc.pid)
            orch.call(orch.cli_run, orch.SetBool.Request(data=True), "plant/run", run.graph)
            t_start = time.monotonic()
            kill_after = rng.uniform(0.5, 3.5)
            while time.monotonic() < t_start + kill_after - MARGIN_S:
                orch.executor.spin_once(timeout_sec=0.005)
            # the plant's own position (plant/run is idempotent and answers its sim time): every
            # sample before it was published at least MARGIN_S before the kill, however late this
            # script receives them
            t_due = plant_t_ns(orch, run.graph)
            t_margin = time.monotonic()
            while time.monotonic() < t_margin + MARGIN_S:
                orch.executor.spin_once(timeout_sec=0.005)
            cpu = _cpu_s(rec_proc.pid) - cpu0
            run.graph.procs = [e for e in run.graph.procs if e[1] is not rec_proc]   # its death is no error
            os.killpg(rec_proc.pid, signal.SIGKILL)
            t_kill = time.monotonic()
            t_after = plant_t_ns(orch, run.graph)         # where the plant was when the recorder died
            rec_proc.wait(10)
            while time.monotonic() < t_kill + 0.3:
                orch.executor.spin_once(timeout_sec=0.005)
            load = os.getloadavg()[0]
        finally:
            run.close()
    Ts_ns = round(Ts * 1e9)
    due = set(range(t0, t_due, Ts_ns))
    had = ([v for t, v in progress if t <= t_kill - MARGIN_S] or [{}])[-1]
    report = recover_bag(bag, TYPESTORE)
    by = {"rosbags": stamps_by_topic_rosbags(bag), "mcap": stamps_by_topic_mcap(bag)}
    # samples the plant had published by the kill that the bag lacks on its worst stream
    newest = min(max((x for x in by["mcap"].get(tp, ()) if x is not None), default=t0 - Ts_ns)
                 for tp in ifc.SAMPLE_TOPICS)
    behind = (t_after - Ts_ns - newest) // Ts_ns
    # (a) what the graph produced: samples this script received up to 0.2 s before the kill
    frac = {r: {tp: (len(due & got.get(tp, set())) / len(due)) if due else float("nan")
                for tp in ifc.SAMPLE_TOPICS} for r, got in by.items()}
    # (b) what the recorder had taken in by then (its own progress report)
    frac_rec = {r: {tp: min(1.0, len(got.get(tp, ())) / n) for tp, n in had.items() if n}
                for r, got in by.items()}
    kept = {r: min(v.values()) for r, v in frac.items()}
    kept_rec = {r: min(v.values()) if v else float("nan") for r, v in frac_rec.items()}
    n_msgs = report["files"][0].get("messages") or sum(len(v) for v in by["mcap"].values())
    f0 = report["files"][0]
    received = sum(1 for t, x in seen if t <= t_kill - MARGIN_S and x >= t0)
    return {"k": k, "condition": cond, "recorder_window": window, "hogs": hogs, "kill_after_s": kill_after,
            "samples_due": len(due), "samples_received_by_bench": received, "recorder_had": had,
            "behind_at_kill": behind, "progress_messages": len(through),
            "recorder_cpu_us_per_msg": 1e6 * cpu / n_msgs if n_msgs else None,
            "fraction_kept": frac, "min_fraction": kept,
            "fraction_kept_of_recorded": frac_rec, "min_fraction_of_recorded": kept_rec,
            "dropped_tail_bytes": f0.get("dropped_tail_bytes", 0), "status": f0["status"], "loadavg": load}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kills", type=int, default=10, help="kills per condition")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--conditions", default=",".join(CONDITIONS), help=f"comma-separated, of {list(CONDITIONS)}")
    ap.add_argument("--no-write", action="store_true", help="print only, do not write the result file")
    ap.add_argument("--keep", default="", help="keep the bags in this folder (default: a temporary one)")
    a = ap.parse_args(argv)
    conds = [c for c in a.conditions.split(",") if c]
    if not conds or any(c not in CONDITIONS for c in conds):
        ap.error(f"--conditions: choose from {list(CONDITIONS)}")
    rng = random.Random(a.seed)
    domain = 100 + (os.getpid() % 100)
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    Ts = load_single_joint_config().Ts
    desired = desired_trajectory(Ts)
    N_s = desired.shape[0]
    plan = Plan(desired.copy(), 0 * desired, ["joint1"], Ts, {})
    kills = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(a.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        for cond in conds:
            for k in range(a.kills):
                x = kill_once(k, cond, rng, folder, domain, Ts, desired, N_s, plan)
                kills.append(x)
                print(f"{cond} kill {k}: after {x['kill_after_s']:.2f} s, {x['samples_due']} samples due, recorder "
                      f"{x['behind_at_kill']} behind at the kill, {fmt(x['recorder_cpu_us_per_msg'])} us/msg; kept "
                      f"(worst stream) rosbags {pct(x['min_fraction']['rosbags'])}, "
                      f"mcap {pct(x['min_fraction']['mcap'])}; "
                      f"of what the recorder had: {pct(x['min_fraction_of_recorded']['rosbags'])}, "
                      f"{pct(x['min_fraction_of_recorded']['mcap'])}; load {x['loadavg']:.1f}", flush=True)

    def stats(xs, key, r=None):
        v = [x[key][r] if r else x[key] for x in xs]
        v = [y for y in v if y is not None and y == y]
        return {"min": min(v) if v else None, "median": statistics.median(v) if v else None,
                "max": max(v) if v else None}
    summary = {}
    for cond in conds:
        xs = [x for x in kills if x["condition"] == cond]
        summary[cond] = {"recorder_window": CONDITIONS[cond][0], "hogs": CONDITIONS[cond][1], "kills": len(xs),
                         "behind_at_kill": stats(xs, "behind_at_kill"),
                         "recorder_cpu_us_per_msg": stats(xs, "recorder_cpu_us_per_msg"),
                         "loadavg": stats(xs, "loadavg"),
                         **{r: {"of_graph": stats(xs, "min_fraction", r),
                                "of_recorded": stats(xs, "min_fraction_of_recorded", r)} for r in ("rosbags", "mcap")}}
    for cond, v in summary.items():
        print(f"{cond}: " + "; ".join(f"{r} kept min {pct(v[r]['of_graph']['min'])}, "
                                      f"median {pct(v[r]['of_graph']['median'])}" for r in ("rosbags", "mcap")))
    if not a.no_write:
        window_label = lambda w: "plant default" if w == "default" else str(w)   # noqa: E731
        rows = [[x["condition"], x["k"], fmt(x["kill_after_s"]), x["samples_due"],
                 x["behind_at_kill"] if x["behind_at_kill"] is not None else "–",
                 fmt(x["recorder_cpu_us_per_msg"]),
                 pct(x["min_fraction"]["rosbags"]), pct(x["min_fraction"]["mcap"]),
                 pct(x["min_fraction_of_recorded"]["rosbags"]), pct(x["min_fraction_of_recorded"]["mcap"]),
                 x["dropped_tail_bytes"], f"{x['loadavg']:.1f}"] for x in kills]
        srows = []
        for cond, v in summary.items():
            for r in ("rosbags", "mcap"):
                srows.append([cond, window_label(v["recorder_window"]), v["hogs"], r, v["kills"],
                              pct(v[r]["of_graph"]["min"]), pct(v[r]["of_graph"]["median"]),
                              pct(v[r]["of_recorded"]["min"]), f"{v['behind_at_kill']['median']}",
                              f"{v['behind_at_kill']['max']}",
                              fmt(v["recorder_cpu_us_per_msg"]["median"]),
                              f"{v['loadavg']['min']:.1f}–{v['loadavg']['max']:.1f}"])
        tables = {
            "kills": md_table(["condition", "kill", "after [s]", "samples due", "behind at the kill [samples]",
                               "recorder CPU [us/msg]", "kept, rosbags", "kept, mcap", "kept of recorded, rosbags",
                               "kept of recorded, mcap", "tail dropped [bytes]", "load"], rows),
            "summary": md_table(["condition", "recorder_window", "CPU hogs", "reader", "kills", "kept: min",
                                 "kept: median", "kept of recorded: min", "behind at the kill: median",
                                 "behind: max", "recorder CPU [us/msg], median", "load average"], srows)}
        path = write_result("bench_recorder_kill", {"kills": kills, "summary": summary, "margin_s": MARGIN_S}, tables,
                            command=["python", "bench/bench_recorder_kill.py", *sys.argv[1:]], seeds=[a.seed],
                            volatile=True)
        print(f"-> {path}")
    bad = [c for c, v in summary.items() if v["recorder_window"] != 0
           and any((v[r]["of_graph"]["min"] or 0) < 0.95 for r in ("rosbags", "mcap"))]
    if bad:
        print(f"BELOW 95 % of the graph's samples on some kill with the window on: {bad}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
