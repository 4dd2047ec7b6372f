"""make bench: the controller's real-time safety figures on the live graph (issues 11 §6, 12 §4).

A driver in this process publishes joint_states at 1 kHz (a thread, reliable like the plant) to a
controller_node process and listens to its effort_command:
  * state-to-command latency (publish -> answer received), median / p99 / max over 3 s, for the
    controller's default input (depth 1, best effort) and for the old input (reliable, depth 100:
    a queue of stale states), idle and under two CPU hogs (`python3 -c 'while 1: pass'` x2);
  * time from the last good state to the safe torque (the driver stops), median / max over 20
    tries, default state_timeout_s and the old 0.1 s, idle and under the two hogs.
Writes docs/results/bench_safety.json/.md (flexjoint_sim.results: provenance, load averages);
docs/faults.md embeds the table (`python -m flexjoint_sim.results sync`; test_result_tables holds
them equal).
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SAFE = 0.05          # a safe torque that no hold command equals
OLD_INPUT = {"qos_overrides./joint_states.subscription.reliability": "reliable",
             "qos_overrides./joint_states.subscription.depth": 100}


class Driver:
    """rclpy driver: publishes 1 kHz states from a thread, records publish and answer times."""

    def __init__(self, domain: int):
        import rclpy
        from sensor_msgs.msg import JointState

        from flexjoint_sim.rosutil import qos_stream
        self.rclpy, self.JointState = rclpy, JointState
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("bench_driver", context=self.ctx)
        self.ex = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        # a reliable writer, as the plant's: the two controller inputs compared differ on the reader side
        self.pub = self.node.create_publisher(JointState, "joint_states", qos_stream(5000))
        self.answers: dict[int, float] = {}
        self.node.create_subscription(JointState, "effort_command", self._on_cmd, qos_stream(5000))
        self.sent: dict[int, float] = {}
        self.sent_wall: dict[int, int] = {}
        self.t_ns = 10**9

    def _on_cmd(self, m):
        t = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        self.answers.setdefault(t, time.monotonic())
        if abs(m.effort[0] - SAFE) < 1e-12:
            self.safe.append((t, time.monotonic()))   # t: the controller's clock when it sent it

    def spin_until(self, pred, timeout):
        end = time.monotonic() + timeout
        while not pred() and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.001)
        return pred()

    def stream(self, seconds: float):
        """Publish at 1 kHz for `seconds` from a thread while spinning; returns the stamps."""
        stamps = []

        def run():
            n = int(seconds * 1000)
            t_next = time.monotonic()
            for _ in range(n):
                self.t_ns += 1_000_000
                m = self.JointState(name=["joint1"], position=[0.0], velocity=[0.0])
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(self.t_ns, 10**9)
                self.pub.publish(m)
                self.sent[self.t_ns] = time.monotonic()         # handed to DDS
                self.sent_wall[self.t_ns] = time.time_ns()
                stamps.append(self.t_ns)
                t_next += 1e-3
                time.sleep(max(0.0, t_next - time.monotonic()))
        th = threading.Thread(target=run)
        self.safe = []
        th.start()
        while th.is_alive():
            self.ex.spin_once(timeout_sec=0.001)
        return stamps

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def _controller(params: dict, tmp: Path, domain: int):
    from flexjoint_ilc.launch import Graph, NodeSpec
    return Graph([NodeSpec("flexjoint_control", "controller_node", {"safe_torque": SAFE, **params},
                           lockstep_qos=False)], tmp / f"c{len(os.listdir(tmp))}", domain_id=domain)


def latency(drv: Driver, seconds: float = 3.0) -> dict:
    drv.stream(0.3)                                           # warm-up, match
    drv.answers.clear()
    drv.sent.clear()
    stamps = drv.stream(seconds)
    drv.spin_until(lambda: False, 0.3)                       # late answers
    lat = [1e3 * (drv.answers[t] - drv.sent[t]) for t in stamps if t in drv.answers]
    return {"median_ms": statistics.median(lat), "p99_ms": float(np.percentile(lat, 99)), "max_ms": max(lat),
            "answered": len(lat) / len(stamps), "samples": len(stamps)}


def safe_delay(drv: Driver, tries: int = 20) -> dict:
    out, recv = [], []
    for _ in range(tries):
        stamps = drv.stream(0.1)
        t_last = drv.sent[stamps[-1]]
        # the first safe command received after the last state went out (a stall of the driver
        # thread during the stream may have produced an earlier one: a real event, not this one)
        ok = drv.spin_until(lambda: any(t > stamps[-1] and w >= t_last for t, w in drv.safe), 2.0)
        if not ok:
            raise RuntimeError("no safe torque within 2 s")
        t_safe, w_safe = min(((t, w) for t, w in drv.safe if t > stamps[-1] and w >= t_last), key=lambda x: x[1])
        out.append(1e-6 * (t_safe - drv.sent_wall[stamps[-1]]))     # sent: the safe command's own stamp
        recv.append(1e3 * (w_safe - t_last))                          # received back here
        drv.spin_until(lambda: False, 0.05)
    return {"median_ms": statistics.median(out), "max_ms": max(out), "tries": tries, "all_ms": out,
            "received_median_ms": statistics.median(recv), "received_max_ms": max(recv)}


class Hogs:
    def __init__(self, n: int):
        self.n, self.procs = n, []

    def __enter__(self):
        normal = lambda: os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # noqa: E731 (not the driver's FIFO)
        self.procs = [subprocess.Popen([sys.executable, "-c", "while 1: pass"], preexec_fn=normal)
                      for _ in range(self.n)]
        time.sleep(0.5 if self.n else 0.0)
        return self

    def __exit__(self, *exc):
        for p in self.procs:
            p.kill()
            p.wait()


def render(res: dict) -> str:
    rows = ["| measure | condition (1-min load average) | median | p99 | max | answered |", "|---|---|---|---|---|---|"]
    labels = {"latency_default": "state→command latency, default input (depth 1, best effort)",
              "latency_default_rt": "same, `realtime_priority:=50` (SCHED_FIFO)",
              "latency_old_queue": "state→command latency, old input (reliable, depth 100)",
              "safe_default": "last good state → safe torque sent, default state_timeout_s",
              "safe_default_rt": "same, `realtime_priority:=50` (SCHED_FIFO)",
              "safe_old_timeout": "last good state → safe torque sent, old state_timeout_s"}
    for key, label in labels.items():
        for cond in ("idle", "two_hogs"):
            r = res[key][cond]
            c = f"{cond.replace('_', ' ')} ({r['load_avg']:.1f})"
            if key.startswith("latency"):
                rows.append(f"| {label} | {c} | {r['median_ms']:.2f} ms | {r['p99_ms']:.2f} ms | "
                            f"{r['max_ms']:.1f} ms | {100 * r['answered']:.0f} % |")
            else:
                rows.append(f"| {label} ({res[key]['timeout_s'] * 1e3:g} ms) | {c} | {r['median_ms']:.1f} ms "
                            f"(received {r['received_median_ms']:.1f}) | – | {r['max_ms']:.1f} ms "
                            f"(received {r['received_max_ms']:.1f}) | {r['tries']} tries |")
    return "\n".join(rows) + "\n"


def main() -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    from flexjoint_control.controller_node import SPECS
    from flexjoint_sim.results import write_result
    from flexjoint_sim.rosutil import set_realtime_priority
    timeout = SPECS["state_timeout_s"].default
    from flexjoint_ilc.launch import private_domain
    domain = private_domain()        # probed free, in 1..101 (DDS ports below the ephemeral range)
    res, driver_sched = {}, "SCHED_FIFO 60"
    rt = {"realtime_priority": 50}
    configs = {"latency_default": ({}, latency), "latency_default_rt": (rt, latency),
               "latency_old_queue": (OLD_INPUT, latency), "safe_default": ({}, safe_delay),
               "safe_default_rt": (rt, safe_delay), "safe_old_timeout": ({"state_timeout_s": 0.1}, safe_delay)}
    with tempfile.TemporaryDirectory() as tmp:
        for key, (params, fn) in configs.items():
            res[key] = {"controller_params": params}
            if key.startswith("safe"):
                res[key]["timeout_s"] = params.get("state_timeout_s", timeout)
            with _controller(params, Path(tmp), domain) as g:
                # the measuring driver runs SCHED_FIFO where allowed (set after the controller
                # started, so it does not inherit it), so its own stalls do not enter the figures
                why = set_realtime_priority(60)
                if why:
                    driver_sched = "normal: " + why
                drv = Driver(domain)
                try:
                    if not drv.spin_until(lambda: drv.pub.get_subscription_count() >= 1, 30):
                        raise RuntimeError("controller did not match the driver")
                    for cond in ("idle", "two_hogs"):
                        print(f"{key}, {cond} ...", flush=True)
                        with Hogs(2 if cond == "two_hogs" else 0):
                            load = os.getloadavg()[0]
                            res[key][cond] = fn(drv)
                        res[key][cond]["load_avg"] = load
                    g.check_alive()
                finally:
                    drv.close()
                    set_realtime_priority(0)
    table = render(res) + (f"\nDriver {driver_sched}. \"idle\": without our hogs (the load average shows what else "
                           "the machine ran); \"sent\": the safe command's own stamp, \"received\": back at the "
                           "driver.\n")
    path = write_result("bench_safety", res, {"timing": table}, command="python bench/bench_safety.py",
                        seeds=(), volatile=True, extra={"driver_scheduling": driver_sched})
    print(table)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
