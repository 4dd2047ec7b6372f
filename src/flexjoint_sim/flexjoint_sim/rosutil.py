"""Small rclpy helpers shared by the flexjoint nodes: stamps, QoS profiles, diagnostics, parameters.

This is the only ROS glue below the nodes; algorithms never import it.
"""
from __future__ import annotations

import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSPolicyKind, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions

from . import interfaces as ifc
from .cliutil import help_requested
from .paramspec import ConfigError, Spec

NS_PER_S = 1_000_000_000


def stamp_from_ns(ns: int) -> Time:
    return Time(sec=int(ns // NS_PER_S), nanosec=int(ns % NS_PER_S))


def ns_from_stamp(stamp) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def qos_stream(depth: int = 5000) -> QoSProfile:
    """Reliable, deep history, volatile: every stream subscriber that is not the recorder."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def qos_sensor(depth: int = 5000) -> QoSProfile:
    """Best effort, volatile: the default of every sensor input. DDS matches a best-effort reader
    with reliable and best-effort writers alike (request/offered rule), so a driver publishing
    with the sensor-data profile connects as well as our own reliable plant. Our own lockstep
    graphs raise it back to reliable by parameter (flexjoint_ilc.launch.LOCKSTEP_QOS)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)


# every subscription and publisher declares qos_overrides.<topic>.<subscription|publisher>.<policy>
# (read-only parameters of rclpy's QoSOverridingOptions), e.g.
#   -p qos_overrides./joint_states.subscription.reliability:=reliable
OVERRIDABLE = QoSOverridingOptions((QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH, QoSPolicyKind.RELIABILITY,
                                    QoSPolicyKind.DURABILITY))


def _fresh(q: QoSProfile) -> QoSProfile:
    # rclpy applies the overrides to the profile object itself: never share one between entities
    return QoSProfile(history=q.history, depth=q.depth, reliability=q.reliability, durability=q.durability)


def subscribe(node, msg_type, topic: str, callback, qos: QoSProfile, **kw):
    """create_subscription with parameter-overridable QoS."""
    return node.create_subscription(msg_type, topic, callback, _fresh(qos), qos_overriding_options=OVERRIDABLE, **kw)


def advertise(node, msg_type, topic: str, qos: QoSProfile):
    """create_publisher with parameter-overridable QoS."""
    return node.create_publisher(msg_type, topic, _fresh(qos), qos_overriding_options=OVERRIDABLE)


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
        self.pub = advertise(node, DiagnosticArray, ifc.DIAGNOSTICS, qos_recorded(50))  # any reader QoS matches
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


class EventReporter:
    """A ROS-free core's events (kind, level, text) onto a node's Diagnostics: each kind is
    published at once the first time, then at most every 0.5 s (counts always exact), so a flood
    of bad samples does not flood DDS or the log. ``quiet(s)``: no problem for s seconds (the
    diagnostics tick returns to OK only then)."""

    def __init__(self, diag: "Diagnostics", logger):
        self.diag, self.logger = diag, logger
        self._last: dict[str, float] = {}
        self.last_problem = -1e9

    def quiet(self, seconds: float = 2.0) -> bool:
        return time.monotonic() - self.last_problem > seconds

    def report(self, events: list, values: dict) -> None:
        """Report and clear ``events``; ``values``: the core's diagnostic values."""
        d = self.diag
        now = time.monotonic()
        for kind, level, text in events:
            if level != "ok":
                self.last_problem = now
            if now - self._last.get(kind, -1e9) >= 0.5:
                self._last[kind] = now
                if level == "ok":
                    d.counts[kind] = d.counts.get(kind, 0) + 1
                    d.set(d.level if now - self.last_problem < 2.0 else "ok", text, **values)
                    self.logger.info(text)
                    d.publish()
                else:
                    d.set(d.level, None, **values)
                    d.problem(kind, text, level)
                continue
            d.counts[kind] = d.counts.get(kind, 0) + 1
            if level != "ok":
                d.level, d.message = level, text
        events.clear()


def declare(node, name: str, default, description: str = ""):
    """Declare a parameter with a description and return its value."""
    node.declare_parameter(name, default, ParameterDescriptor(description=description))
    return node.get_parameter(name).value


class Parameters:
    """A node's parameters from ``paramspec.Spec`` schemas: declared with their range and
    read_only flag, checked at start-up (ConfigError: exit 2 through run_node) and on every
    run-time change. A change is passed to ``apply(changes)`` once every value passed its spec;
    ``apply`` raises ValueError to refuse it, so a change is either applied or rejected with a
    reason, never reported successful and ignored. Integers given for double parameters
    (``-p kp:=50``, ``ros2 param set ... kp 50``) are taken as doubles.
    """

    def __init__(self, node):
        self.node = node
        self.specs: dict[str, Spec] = {}
        self.apply = None
        self.expand: dict[str, object] = {}     # name -> fn(value) -> {other parameter: value}

    def declare(self, spec: Spec, default=None, uninitialised: bool = False):
        """Declare ``spec`` (``default`` overrides spec.default, e.g. a robot-dependent value) and
        return its checked value; ``uninitialised``: declared typed but without a value (None
        unless given on the command line)."""
        from rclpy.exceptions import ParameterException
        from rclpy.parameter import Parameter
        node, name = self.node, spec.name
        value = spec.default if default is None else default
        self.specs[name] = spec
        d = ParameterDescriptor(description=spec.description + (f" [{spec.doc_range()}]" if spec.doc_range() else ""),
                                read_only=spec.read_only)
        if isinstance(spec.default, float) and (spec.lo is not None or spec.hi is not None):
            d.floating_point_range = [FloatingPointRange(from_value=-1e300 if spec.lo is None else float(spec.lo),
                                                         to_value=1e300 if spec.hi is None else float(spec.hi))]
        elif isinstance(spec.default, int) and not isinstance(spec.default, bool) and \
                (spec.lo is not None or spec.hi is not None):
            d.integer_range = [IntegerRange(from_value=-2**62 if spec.lo is None else int(spec.lo),
                                            to_value=2**62 if spec.hi is None else int(spec.hi), step=1)]
        ov = getattr(node, "_parameter_overrides", {})
        if isinstance(spec.default, float) and name in ov and ov[name].type_ == Parameter.Type.INTEGER:
            ov[name] = Parameter(name, Parameter.Type.DOUBLE, float(ov[name].value))
        if isinstance(spec.default, list) and spec.default and isinstance(spec.default[0], float) \
                and name in ov and ov[name].type_ == Parameter.Type.INTEGER_ARRAY:
            ov[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY, [float(x) for x in ov[name].value])
        if name in ov:
            spec.validate(ov[name].value)       # our one-line reason rather than rclpy's
        try:
            if uninitialised:
                ptype = Parameter.Type.from_parameter_value(value)
                node.declare_parameter(name, ptype, d)
                if name not in ov:
                    return None
            else:
                node.declare_parameter(name, value, d)
        except ParameterException as e:
            raise ConfigError(f"{name}: {e}") from None
        return spec.validate(node.get_parameter(name).value)

    def start(self, apply) -> None:
        """Install the run-time checks (after every declaration); ``apply(changes)`` commits."""
        self.apply = apply
        missing = [n for n, s in self.specs.items() if not s.read_only and apply is None]
        if missing:
            raise RuntimeError(f"parameters {missing} are settable but nothing applies them")
        self.node.add_pre_set_parameters_callback(self._pre_set)
        self.node.add_on_set_parameters_callback(self._on_set)

    def _pre_set(self, params):
        from rclpy.parameter import Parameter
        out, seen = [], {p.name for p in params}
        for p in params:
            spec = self.specs.get(p.name)
            if spec is not None and isinstance(spec.default, float) and p.type_ == Parameter.Type.INTEGER:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            out.append(p)
            fn = self.expand.get(p.name)
            if fn is not None and p.value is not None:
                for k, v in fn(p.value).items():
                    if k not in seen:
                        out.append(Parameter(k, value=v))
        return out

    def _on_set(self, params):
        changes = {}
        for p in params:
            spec = self.specs.get(p.name)
            if spec is None:
                continue                 # use_sim_time, qos_overrides...: rclpy's own
            try:
                changes[p.name] = spec.validate(p.value)
            except ConfigError as e:
                return SetParametersResult(successful=False, reason=str(e))
        if changes:
            try:
                self.apply(changes)
            except ValueError as e:
                return SetParametersResult(successful=False, reason=str(e))
            self.node.get_logger().info("parameters set: " + ", ".join(f"{k}={v}" for k, v in changes.items()))
        return SetParametersResult(successful=True)


def set_realtime_priority(priority: int) -> str:
    """SCHED_FIFO at `priority` (1-99) for every thread of this process (DDS threads included;
    threads started later inherit it), as ros2_control's `thread_priority`; 0 restores normal
    scheduling. Returns '' or why not (unprivileged: the caller warns)."""
    import os
    policy = os.SCHED_FIFO if priority > 0 else os.SCHED_OTHER
    try:
        for tid in os.listdir("/proc/self/task"):
            os.sched_setscheduler(int(tid), policy, os.sched_param(max(0, int(priority))))
    except (OSError, AttributeError) as e:
        return f"realtime priority {priority} not granted ({e}); running with normal scheduling"
    return ""


def wall_timer(node, period_s: float, callback):
    """A timer on the steady (wall) clock: watchdogs must fire even when sim time stands still."""
    from rclpy.clock import Clock, ClockType
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def stop_on_signals(interrupt: bool = False):
    """SIGINT / SIGTERM set the returned threading.Event (``interrupt``: and raise
    KeyboardInterrupt in the main thread, for code that waits in loops of its own); a second
    signal exits at once. Use with ``init()``, which leaves rclpy's own handlers out: those shut
    the context down from another thread while a callback may still be publishing, which ends the
    callback with "[FATAL] ... publisher's context is invalid". Here the spin loop ends first and
    the context is shut down after it (run_node)."""
    import signal
    import threading
    stop = threading.Event()

    def handler(signum, frame):
        if stop.is_set():
            raise SystemExit(128 + signum)
        stop.set()
        if interrupt:
            raise KeyboardInterrupt

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, handler)
    return stop


def init(args=None, interrupt: bool = False):
    """rclpy.init without rclpy's signal handlers, with ours (stop_on_signals); returns the event."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    return stop_on_signals(interrupt)


def spin(node, executor: str | None = None, stop=None) -> None:
    """Spin until ``stop`` (a threading.Event) is set or the context shuts down, with rclpy's
    EventsExecutor (several times cheaper per callback than the default wait-set executor, which
    matters at 1 kHz on a small machine); FLEXJOINT_EXECUTOR=single selects the
    SingleThreadedExecutor for every node, `executor` a node's own default."""
    import os

    import rclpy
    if os.environ.get("FLEXJOINT_EXECUTOR", executor or "events") == "events":
        from rclpy.experimental import EventsExecutor
        ex, never = EventsExecutor(), rclpy.task.Future()
    else:
        ex, never = rclpy.executors.SingleThreadedExecutor(), None
    ex.add_node(node)
    try:
        # EventsExecutor.spin() of this rclpy release does not fire timers; spin_once and
        # spin_until_future_complete do. The latter works through every event for 0.1 s in C++,
        # where a Python loop around spin_once pays a call per message (a raw 1 kHz subscription:
        # 20-30 -> 12-17 us per message of the spinning thread, measured side by side)
        while rclpy.ok() and not (stop is not None and stop.is_set()):
            if never is not None:
                ex.spin_until_future_complete(never, timeout_sec=0.1)
            else:
                ex.spin_once(timeout_sec=0.1)
    finally:
        ex.shutdown()


def undeclared_overrides(node) -> list[str]:
    """Parameters given to ``node`` (``-p``, ``--params-file`` sections for its name or ``/**``)
    that it never declared: ROS ignores them silently, so a misspelt name in a params file would
    leave the default in force. QoS overrides of topics a node does not use are not counted
    (one file of lockstep QoS overrides serves every node)."""
    given = getattr(node, "_parameter_overrides", {})
    return sorted(n for n in given if not node.has_parameter(n) and not n.startswith("qos_overrides."))


def close_node(node) -> None:
    """The node's on_shutdown() (if any), then the node, then the default context."""
    import rclpy
    if node is not None:
        close = getattr(node, "on_shutdown", None)
        if close is not None:
            close()
        node.destroy_node()
    rclpy.try_shutdown()


def profiled(label: str, fn, *args):
    """fn(*args); with $FLEXJOINT_PROFILE=DIR under cProfile, written at the end to DIR/<label>.prof
    with DIR/<label>.json (wall and CPU seconds of the spin): bench/profile_graph.py reads them.
    Only the spinning thread is profiled (other threads' CPU lands on its running function)."""
    import os
    out = os.environ.get("FLEXJOINT_PROFILE")
    if not out:
        return fn(*args)
    import cProfile
    import json
    from pathlib import Path
    # CPU time, not wall time: on a loaded machine a wall-clock profile charges the time the process
    # was descheduled to whatever function was running; the executor's own time is then its C++ work
    prof = cProfile.Profile(time.process_time)
    w, c = time.perf_counter(), time.process_time()
    try:
        return prof.runcall(fn, *args)
    finally:
        wall, cpu = time.perf_counter() - w, time.process_time() - c
        Path(out).mkdir(parents=True, exist_ok=True)
        prof.dump_stats(str(Path(out) / f"{label}.prof"))
        (Path(out) / f"{label}.json").write_text(json.dumps({"wall_s": wall, "cpu_s": cpu}))


def run_node(factory, label: str, args=None, executor: str | None = None) -> None:
    """main() of every node: configuration errors at construction give one clear line and exit
    code 2 (no traceback, no crash loop); errors while running are logged by rclpy per callback.
    SIGINT / SIGTERM end the spin loop; the node's on_shutdown() (e.g. the recorder closing its
    bag) runs before the node and the context go, so nothing publishes into a dead context."""
    import sys

    import rclpy
    import yaml
    from rclpy.exceptions import ParameterException
    from rclpy.qos_overriding_options import InvalidQosOverridesError
    if help_requested(sys.modules[factory.__module__].__doc__, args):
        return
    stop = init(args)
    node = None
    try:
        try:
            node = factory()
        except (ValueError, FileNotFoundError, KeyError, ParameterException, InvalidQosOverridesError,
                yaml.YAMLError) as e:
            text = " ".join(str(e).split())          # one line, whatever the exception's text
            print(f"[{label}] configuration error: {text}", file=sys.stderr, flush=True)
            raise SystemExit(2)
        unknown = undeclared_overrides(node)
        if unknown:
            node.get_logger().warning(f"parameters given but not declared by this node (misspelt?), ignored: "
                                      f"{', '.join(unknown)}")
        profiled(label, spin, node, executor, stop)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass  # a normal stop, no traceback
    finally:
        close_node(node)
