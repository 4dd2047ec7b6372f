"""Small rclpy helpers shared by the flexjoint nodes: stamps, QoS profiles, diagnostics, parameters.

This is the only ROS glue below the nodes; algorithms never import it.
"""
from __future__ import annotations

import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from . import interfaces as ifc

NS_PER_S = 1_000_000_000


def stamp_from_ns(ns: int) -> Time:
    return Time(sec=int(ns // NS_PER_S), nanosec=int(ns % NS_PER_S))


def ns_from_stamp(stamp) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def qos_stream(depth: int = 5000) -> QoSProfile:
    """Reliable, deep history, volatile: every stream subscriber that is not the recorder."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def qos_recorded(depth: int = 5000) -> QoSProfile:
    """Publishers of recorded streams and the recorder's subscriptions: transient-local.

    DDS discovery is per pair of endpoints and asymmetric, so a recorder that matched a writer a
    moment late would miss the first samples of a run (measured: 4-120 commands under load); with
    transient-local history the writer hands them over (spec 06 §12.3: recording keeps every
    sample). Volatile readers of these writers see no history, so other listeners are unaffected.
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def qos_latched() -> QoSProfile:
    """Transient-local depth 1: a late subscriber still gets the plan / metadata."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN,
          "error": DiagnosticStatus.ERROR, "stale": DiagnosticStatus.STALE}


class Diagnostics:
    """Publishes one DiagnosticStatus per node on `diagnostics`; counts problems by kind.

    `problem()` logs the first occurrence of each kind at once and then at most once per
    `throttle_s` of wall time, so a flood of bad input never floods the log.

    Stamps are sim time: `stamp_fn()` when given (the plant, which owns /clock and whose node
    clock is the wall clock), else the node clock (sim time under use_sim_time). A wall-clock stamp
    in a bag of sim-time samples would make the bag "last" 57 years.
    """

    def __init__(self, node, hardware_id: str = "flexjoint", throttle_s: float = 2.0, stamp_fn=None):
        self.node = node
        self.stamp_fn = stamp_fn
        self.name = node.get_fully_qualified_name()
        self.hardware_id = hardware_id
        self.pub = node.create_publisher(DiagnosticArray, ifc.DIAGNOSTICS, qos_recorded(50))  # any reader QoS matches
        self.counts: dict[str, int] = {}
        self.values: dict[str, str] = {}
        self.level = "ok"
        self.message = "starting"
        self._last_log: dict[str, float] = {}
        self.throttle_s = throttle_s

    def problem(self, kind: str, text: str, level: str = "warn") -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        now = time.monotonic()
        if now - self._last_log.get(kind, -1e9) >= self.throttle_s:
            self._last_log[kind] = now
            n = self.counts[kind]
            # rclpy pins a severity to each call site, so the two levels need two call sites
            if level == "error":
                self.node.get_logger().error(f"{text} [{kind}, {n} so far]")
            else:
                self.node.get_logger().warning(f"{text} [{kind}, {n} so far]")
        self.level, self.message = level, text
        self.publish()

    def set(self, level: str = "ok", message: str | None = None, **values) -> None:
        self.level = level
        if message is not None:
            self.message = message
        self.values.update({k: str(v) for k, v in values.items()})

    def publish(self, stamp=None) -> None:
        st = DiagnosticStatus(level=LEVELS[self.level], name=self.name, message=self.message,
                              hardware_id=self.hardware_id)
        vals = dict(self.values)
        vals.update({f"count.{k}": str(v) for k, v in self.counts.items()})
        st.values = [KeyValue(key=k, value=v) for k, v in sorted(vals.items())]
        arr = DiagnosticArray(status=[st])
        if stamp is None:
            stamp = self.stamp_fn() if self.stamp_fn is not None else self.node.get_clock().now().to_msg()
        arr.header.stamp = stamp
        self.pub.publish(arr)


def declare(node, name: str, default, description: str = ""):
    """Declare a parameter with a description and return its value."""
    node.declare_parameter(name, default, ParameterDescriptor(description=description))
    return node.get_parameter(name).value


def wall_timer(node, period_s: float, callback):
    """A timer on the steady (wall) clock: watchdogs must fire even when sim time stands still."""
    from rclpy.clock import Clock, ClockType
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def spin(node, executor: str | None = None) -> None:
    """Spin with rclpy's EventsExecutor (several times cheaper per callback than the default
    wait-set executor, which matters at 1 kHz on a small machine); FLEXJOINT_EXECUTOR=single
    selects the SingleThreadedExecutor for every node, `executor` a node's own default."""
    import os

    import rclpy
    if os.environ.get("FLEXJOINT_EXECUTOR", executor or "events") == "events":
        from rclpy.experimental import EventsExecutor
        ex = EventsExecutor()
    else:
        ex = rclpy.executors.SingleThreadedExecutor()
    ex.add_node(node)
    try:
        # EventsExecutor.spin() of this rclpy release does not fire timers; spin_once does
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
    finally:
        ex.shutdown()


def run_node(factory, label: str, args=None, executor: str | None = None) -> None:
    """main() of every node: configuration errors at construction give one clear line and exit
    code 2 (no traceback, no crash loop); errors while running are logged by rclpy per callback."""
    import sys

    import rclpy
    rclpy.init(args=args)
    node = None
    try:
        try:
            node = factory()
        except (ValueError, FileNotFoundError, KeyError) as e:
            print(f"[{label}] configuration error: {e}", file=sys.stderr, flush=True)
            raise SystemExit(2)
        spin(node, executor)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass  # SIGINT / SIGTERM: a normal stop, no traceback
    finally:
        if node is not None:
            close = getattr(node, "on_shutdown", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
