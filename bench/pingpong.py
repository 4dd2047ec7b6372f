"""The graph's yardstick: an rclpy JointState ping-pong between two processes (bench_speed.py).

One process (``pong``) echoes every JointState it gets on /yardstick/ping to /yardstick/pong; the
other (``ping``) answers each echo with the next ping and times N round trips. Both spin
rclpy's EventsExecutor (as the flexjoint nodes do, flexjoint_sim.rosutil.spin), reliable depth-10
QoS, one-joint messages like the plant's joint_states. Modes, per hop:

  * typed  -- typed subscription, a typed message published (one deserialise + one serialise);
  * raw    -- ``raw=True`` subscription, a typed message published (one serialise);
  * bytes  -- ``raw=True`` subscription, the received CDR bytes published again (no conversion).

A lockstep plant + controller period is one such round trip (state out, command back), so its
rate over the typed round-trip rate is the share of the physical limit the nodes reach.
Prints one JSON line: {"mode", "round_trips", "wall_s", "round_trips_per_s"}.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

PING, PONG = "/yardstick/ping", "/yardstick/pong"
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)


def _message() -> JointState:
    m = JointState()
    m.name = ["joint1"]
    m.position, m.velocity, m.effort = [0.0], [0.0], [0.0]
    return m


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("role", choices=("ping", "pong"))
    ap.add_argument("--mode", choices=("typed", "raw", "bytes"), default="typed")
    ap.add_argument("-n", type=int, default=3000, help="timed round trips (after 300 untimed)")
    ap.add_argument("--timeout", type=float, default=60.0)
    a = ap.parse_args(argv)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f"yardstick_{a.role}")
    raw = a.mode != "typed"
    msg = _message()
    out_topic, in_topic = (PING, PONG) if a.role == "ping" else (PONG, PING)
    pub = node.create_publisher(JointState, out_topic, QOS)
    ex = EventsExecutor()
    ex.add_node(node)
    done = rclpy.task.Future()
    warm, n = 300, a.n
    count, t0 = [0], [0.0]

    def reply(m):
        if a.mode == "bytes":
            pub.publish(m)                       # the CDR bytes as received
        else:
            msg.header.stamp.nanosec = (msg.header.stamp.nanosec + 1) % 1_000_000_000
            pub.publish(msg)                     # a typed message: one serialise

    if a.role == "pong":
        def echo(m):
            count[0] += 1
            reply(m)
        node.create_subscription(JointState, in_topic, echo, QOS, raw=raw)
        deadline = time.monotonic() + a.timeout
        while rclpy.ok() and time.monotonic() < deadline and not done.done():
            ex.spin_until_future_complete(done, timeout_sec=0.5)
            if count[0] and node.count_publishers(PING) == 0:     # the ping process has gone
                break
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        return 0

    def on_pong(m):
        count[0] += 1
        if count[0] == warm:
            t0[0] = time.perf_counter()
        if count[0] == warm + n:
            done.set_result(time.perf_counter() - t0[0])
            return
        reply(m if a.mode == "bytes" else None)

    node.create_subscription(JointState, in_topic, on_pong, QOS, raw=raw)
    deadline = time.monotonic() + a.timeout
    while node.count_subscribers(PING) < 1 or node.count_publishers(PONG) < 1:
        if time.monotonic() > deadline:
            print("pingpong: the pong process never matched", file=sys.stderr)
            return 1
        ex.spin_once(timeout_sec=0.05)
    end = time.monotonic() + 0.5                 # both directions matched on the far side too
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    pub.publish(msg)
    ex.spin_until_future_complete(done, timeout_sec=a.timeout)
    ok = done.done()
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    if not ok:
        print(f"pingpong: only {count[0]} of {warm + n} round trips in {a.timeout} s", file=sys.stderr)
        return 1
    wall = done.result()
    print(json.dumps({"mode": a.mode, "round_trips": n, "wall_s": wall, "round_trips_per_s": n / wall}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
