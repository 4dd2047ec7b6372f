"""Where the demo graph's time goes: each node of a short demo campaign under cProfile (issue 19).

Runs the 4-node campaign (plant, controller, estimator, recorder; hybrid ILC, disturbances) with
$FLEXJOINT_PROFILE set, so that every node's spin runs under cProfile (flexjoint_sim.rosutil
.profiled) and writes its stats and its wall / CPU seconds at shutdown. Each node's own time is
split by where it is spent, calls into C (numpy, Pinocchio, rclpy's C++) counted with their caller:

  * waiting: wall time the process used no CPU (the lockstep partner's turn, DDS latency, and the
    campaign's own work between runs: training, bag checks), as a share of the node's wall time;
    the other categories are shares of its busy (profiled) time:
  * executor: the EventsExecutor's own C++ CPU time (wait set, take, deserialise, dispatch);
  * publish: rclpy's Publisher.publish (serialise + DDS write);
  * messages: the generated message classes (constructing and filling messages);
  * node: the node's own Python (callbacks, conversion, diagnostics; *_node.py, rosutil);
  * model: the algorithm modules (plant model, control law, filter, bag writer);
  * other: the rest of rclpy's and the standard library's Python.

The profile's clock is CPU time (a wall clock would charge descheduled time on a loaded machine to
the running function). cProfile slows the Python parts, so the shares are a map, not a speed. Writes
docs/results/profile_graph.json/.md; the README's profile table is generated from it.
"""
from __future__ import annotations

import json
import os
import pstats
import re
import tempfile
import time
from pathlib import Path

NODES = ("plant", "controller", "estimator", "recorder")
CATS = ("waiting", "executor", "publish", "messages", "node", "model", "other")
SPIN = re.compile(r"spin_until_future_complete|spin_once")


def _category(file: str, fn: str) -> str:
    f = file.replace(os.sep, "/")
    if f.endswith("rclpy/publisher.py"):
        return "publish"
    if re.search(r"/(msg|srv)/_[a-z0-9_]+\.py$", f):
        return "messages"
    if f.endswith("_node.py") or f.endswith("/rosutil.py") or f.endswith("/topic_names.py"):
        return "node"
    if "/flexjoint_" in f:
        return "model"
    return "other"


def breakdown(prof_file: Path, times: dict) -> dict:
    """Seconds per category of one node's profile (builtins attributed to their callers)."""
    st = pstats.Stats(str(prof_file)).stats
    cat: dict = {k: 0.0 for k in CATS}
    spin_own = 0.0

    def own(func) -> str | None:
        file, _line, fn = func
        if file == "~":
            return None
        return _category(file, fn)

    for func, (_cc, _nc, tt, _ct, callers) in st.items():
        file, _line, fn = func
        if file == "~" and SPIN.search(fn):
            spin_own += tt
            continue
        c = own(func)
        if c is not None:
            cat[c] += tt
            continue
        # a C function: its own time goes to the categories of the Python functions that called it
        per = {}
        for caller, (_c2, _n2, t2, _ct2) in callers.items():
            k = own(caller)
            if k is None:
                k = "executor" if SPIN.search(caller[2]) else "other"
            per[k] = per.get(k, 0.0) + t2
        tot = sum(per.values())
        for k, v in per.items():
            cat[k] += tt * (v / tot if tot else 0.0)
    # the profile's timer is CPU time (rosutil.profiled): the executor's own time is its C++ work
    cat["executor"] += spin_own
    cat["waiting"] = max(0.0, times["wall_s"] - times["cpu_s"])
    return cat


def main() -> None:
    from flexjoint_ilc.campaign import CampaignConfig, run_graph_campaign
    from flexjoint_sim.results import md_table, write_result
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from flexjoint_ilc.launch import private_domain
    domain = private_domain()        # probed free, in 1..101 (DDS ports below the ephemeral range)
    iterations = 2
    with tempfile.TemporaryDirectory() as tmp:
        prof = Path(tmp) / "prof"
        os.environ["FLEXJOINT_PROFILE"] = str(prof)
        print(f"demo campaign, {iterations} iterations, every node under cProfile (domain {domain}) ...", flush=True)
        t = time.monotonic()
        g = run_graph_campaign(CampaignConfig(name="profile", iterations=iterations, bags_dir=tmp, timeout_s=300,
                                              disturbances=True, domain_id=domain), verbose=False)
        wall = time.monotonic() - t
        del os.environ["FLEXJOINT_PROFILE"]
        end = time.monotonic() + 30                 # the nodes write their profiles as they exit
        while time.monotonic() < end and not all((prof / f"{n}.json").exists() for n in NODES):
            time.sleep(0.2)
        nodes = {}
        for n in NODES:
            if not (prof / f"{n}.json").exists():
                raise RuntimeError(f"profile_graph: node {n} wrote no profile")
            times = json.loads((prof / f"{n}.json").read_text())
            cat = breakdown(prof / f"{n}.prof", times)
            busy = sum(v for k, v in cat.items() if k != "waiting")
            # waiting: share of the wall time; the rest: shares of the busy (profiled CPU) time
            share = {k: (v / times["wall_s"] if k == "waiting" else v / busy) for k, v in cat.items()}
            top = sorted(pstats.Stats(str(prof / f"{n}.prof")).stats.items(), key=lambda kv: -kv[1][2])[:12]
            nodes[n] = {**times, "cpu_over_wall": times["cpu_s"] / times["wall_s"], "seconds": cat, "share": share,
                        "top_own_cpu_s": [[f"{Path(f).name}:{ln}({fn})", st[2]] for (f, ln, fn), st in top]}
    x_rt = [4.001 / m["wall_s"] for m in g["iterations"]]
    res = {"iterations": iterations, "campaign_wall_s": wall, "x_realtime_per_iteration_profiled": x_rt,
           "nodes": nodes,
           "cores_used": sum(v["cpu_s"] for v in nodes.values()) / max(v["wall_s"] for v in nodes.values()),
           "ros_domain_id": domain}
    rows = [[n, f"{v['cpu_over_wall']:.2f}"] + [f"{100 * v['share'][k]:.0f} %" for k in CATS]
            for n, v in nodes.items()]
    table = md_table(["node", "CPU / wall", "waiting (of wall)"] + [f"{k} (of busy)" for k in CATS[1:]], rows)
    note = (f"\n{iterations} iterations under cProfile ({', '.join(f'{x:.2f}' for x in x_rt)}× real time per iteration "
            f"while profiled); the four nodes together used {res['cores_used']:.2f} of {os.cpu_count()} cores.\n")
    print(table + note)
    write_result("profile_graph", res, {"readme": table + "\n" + note}, command="python bench/profile_graph.py",
                 volatile=True)


if __name__ == "__main__":
    main()
