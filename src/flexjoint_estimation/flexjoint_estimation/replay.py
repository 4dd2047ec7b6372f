"""replay: feed a recorded bag to the load-side estimator, over the ROS graph or offline.

    replay offline BAG [--out OUT_BAG] [--csv OUT.csv | --no-csv] [-p filter:=dkf_ag ...]
                       [--params-file F] [--engine auto|fast|exact] [--reader auto|rosbags]
                       [--plot OUT.png]
        run the estimator straight over the bag (no ROS), write the estimates to a new
        rosbag2/MCAP bag (load_estimate, load_estimate/bias, load_estimate/debug) and a CSV.
        auto: a clean record (every sample complete and valid, fixed covariances) goes through
        the compiled whole-record pass (bagreplay / batch, >= 200x real time), anything else
        through the per-sample core; the summary says which ran and why.
    replay offline BAG --robot fanuc_m16ib [--modes online,online_fix,offline] [--covariances F.json]
        the seed ch. 5 arm estimator (flexjoint_estimation.arm) over joint_states + ee/imu: one CSV
        row per sample and setting (six joint angles / rates / accelerations, TCP estimate).
    replay graph BAG [--rate 1.0] [--record OUT_BAG] [--csv OUT.csv] [--ns NS]
        publish the bag's estimator inputs (joint_states, load/imu_1, load/imu_2, effort_command,
        the gyro topic if configured) with their recorded raw CDR bytes against /clock, paced at
        --rate x real time (0: as fast as the estimator answers), into a running estimator node
        (`estimator_node`, use_sim_time:=true); --record captures what it publishes.
    replay batch BAG... | --from-dir DIR [--workers N] [--ray [auto|ADDRESS]] [--out-root R]
        `replay offline` over many bags, one task per bag on a local process pool or Ray, with a
        summary table (flexjoint_estimation.fleet).

The graph path and `--engine exact` run the same ``pipeline.EstimatorCore`` and give bit-identical
estimates when no message is lost; the fast engine agrees with them to rounding (~1e-15 rad).
The bag's own load_estimate is never re-published (it would collide with the live estimator's
output); it is kept in the CSV as `recorded_estimate`.
Parameters (-p name:=value or name=value, --params-file with a ROS 2 parameter file or a flat
mapping) are the estimator node's parameters.
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import yaml

from .bagreplay import read_bag, replay_offline, write_csv, write_estimates_bag
from .cli import replay_parser
from .pipeline import DEBUG_FIELDS, Estimate, EstimatorSettings


def settings_from_args(params, params_file) -> EstimatorSettings:
    d = {}
    if params_file:
        y = yaml.safe_load(Path(params_file).read_text()) or {}
        if isinstance(y, dict) and len(y) == 1 and isinstance(next(iter(y.values())), dict) \
                and "ros__parameters" in next(iter(y.values())):
            y = next(iter(y.values()))["ros__parameters"]
        elif isinstance(y, dict) and "ros__parameters" in y:
            y = y["ros__parameters"]
        if not isinstance(y, dict):
            raise ValueError(f"{params_file}: expected a mapping of estimator parameters")
        d.update(y)
    for p in params or []:
        sep = ":=" if ":=" in p else "="
        if sep not in p:
            raise ValueError(f"parameter {p!r} is not name:=value")
        k, v = p.split(sep, 1)
        d[k.strip()] = yaml.safe_load(v) if v.strip() else ""
    return EstimatorSettings.from_mapping(d)


def _summary(est, data, wall_s, label) -> str:
    import numpy as np

    from .bagreplay import estimates_table
    tb = estimates_table(est)
    t = tb["t_ns"]
    n = len(t)
    dur = (int(t[-1]) - int(t[0])) * 1e-9 + 1e-3 if n > 1 else 0.0
    lines = [f"{label}: {n} estimates over {dur:.3f} s of bag time in {wall_s:.3f} s wall "
             f"({dur / wall_s if wall_s > 0 else math.inf:.1f}x real time)"]
    enc = data.evaluation.get("load_encoder")
    if enc is not None and n:
        idx = np.searchsorted(enc[0], t).clip(0, len(enc[0]) - 1)
        hit = enc[0][idx] == t
        th = tb["theta_l"]
        err = th[hit] - enc[1][idx[hit]]
        if err.size:
            lines.append(f"  RMS(theta_l_hat - load encoder) = {np.sqrt(np.mean(err ** 2)):.4e} rad "
                         f"over {err.size} samples (max {np.max(np.abs(err)):.3e})")
    return "\n".join(lines)


def plot_replay(path, table, data, title: str = "") -> Path:
    """PNG of a replay: theta_l_hat beside the load encoder / Torsion baseline, the error against
    the load encoder, and the bias estimates (what a person checks first after a replay)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from .bagout import _lookup, _torsion
    t_ns = table["t_ns"]
    t = (t_ns - t_ns[0]) * 1e-9 if len(t_ns) else t_ns
    enc = _lookup(data.evaluation.get("load_encoder"), t_ns)
    tors = _torsion(data, t_ns, None)
    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    ax[0].plot(t, table["theta_l"], label="θ̂_ℓ (estimate)")
    if np.isfinite(enc).any():
        ax[0].plot(t, enc, "--", label="load encoder")
    ax[0].plot(t, tors, ":", label="θ_m/N (Torsion)")
    ax[0].set_ylabel("load angle [rad]")
    ax[0].legend(loc="best")
    if np.isfinite(enc).any():
        ax[1].plot(t, (table["theta_l"] - enc) * 1e3, label="estimate − load encoder")
        ax[1].plot(t, (tors - enc) * 1e3, alpha=0.6, label="Torsion − load encoder")
        ax[1].legend(loc="best")
    else:
        ax[1].text(0.5, 0.5, "no load encoder in the bag", ha="center", transform=ax[1].transAxes)
    ax[1].set_ylabel("error [mrad]")
    ax[2].plot(t, table["b_a"], label="b̂_a [rad/s²]")
    ax[2].plot(t, table["b_v"], label="b̂_v [rad/s]")
    ax[2].set_ylabel("bias")
    ax[2].set_xlabel("t [s] (from the first estimate)")
    ax[2].legend(loc="best")
    modes = sorted(set(table["mode"]))
    fig.suptitle(f"{title} — filter {', '.join(modes)}")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def cmd_offline(a) -> int:
    if getattr(a, "robot", "single_joint") == "fanuc_m16ib":
        from .arm.replay import cmd_offline as arm_offline
        return arm_offline(a)
    s = settings_from_args(a.param, a.params_file)
    bag = Path(a.bag)
    out = Path(a.out) if a.out else bag.with_name(bag.name + "_estimates")
    csv_path = None if a.no_csv else (Path(a.csv) if a.csv else out.with_suffix(".csv"))
    res = replay_offline(bag, s, out_bag=out, out_csv=csv_path, ns=a.ns, debug=not a.no_debug,
                         engine=a.engine, reader=a.reader)
    print(_summary(res.table, res.bag_input, res.read_s + res.filter_s, "offline replay"))
    n = len(res.table["t_ns"])
    print(f"  engine {res.engine}, {res.reader} reader"
          + (f" (fast path declined: {res.fast_reason})" if res.fast_reason else "")
          + f"; read {res.read_s:.3f} s, estimator {res.filter_s:.3f} s "
          f"({res.filter_s / max(n, 1) * 1e6:.2f} us/sample)"
          + (f" + {res.kernel_load_s:.3f} s loading the compiled kernel (once per process)"
             if res.kernel_load_s else "") + f", write {res.write_s:.3f} s")
    if res.counts:
        print("  events: " + ", ".join(f"{k}={v}" for k, v in sorted(res.counts.items())))
    from .bagreplay import quality_text
    print(quality_text(res.quality))
    if res.health is not None and res.health.samples:
        print("  " + res.health.text())
    summary = out.with_name(out.name + ".summary.json")
    summary.write_text(json.dumps(_jsonable(dict(bag=str(bag), command="replay offline", **res.quality)),
                                  indent=1) + "\n")
    if a.plot:
        plot_replay(a.plot, res.table, res.bag_input, f"replay offline {bag.name}")
    print(f"  wrote {out}" + (f" and {csv_path}" if csv_path else "") + (f" and {a.plot}" if a.plot else "")
          + f"; quality summary {summary}")
    if n == 0:
        seen = joint_names_seen(res.bag_input)
        print(f"replay: nothing was estimated from {bag} (joint {s.joint_names[0]!r}"
              + (f"; joint_states names in the bag: {seen}" if seen else "")
              + (f"; events {dict(res.counts)}" if res.counts else "") + ")", file=sys.stderr)
        return 3
    return 0


def joint_names_seen(data) -> list:
    """joint_states names in a replayed bag (to say why nothing was estimated)."""
    if data is None:
        return []
    cols = getattr(data, "columns", None)
    if cols is not None and "js" in cols:
        return sorted(set(cols["js"]["names"]))
    seen = set()
    for it in (data.items or ())[:2000]:
        if it[2] == "js":
            seen.update(it[3][0])
    return sorted(seen)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and x != x:
        return None
    if hasattr(x, "item"):
        return x.item()
    return x


class GraphReplayer:
    """rclpy side of `replay graph` (own context, so tests can run it in-process)."""

    def __init__(self, data, settings: EstimatorSettings, record: bool, domain_id=None):
        import rclpy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu, JointState

        from flexjoint_sim import interfaces as ifc
        from flexjoint_sim.rosutil import qos_recorded, qos_stream
        self.rclpy = rclpy
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node("bag_replay", context=self.ctx)
        self.ex = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.Clock = Clock
        q = qos_stream()
        targets = {"js": (ifc.JOINT_STATES, JointState), "imu1": (ifc.LOAD_IMU_1, Imu),
                   "imu2": (ifc.LOAD_IMU_2, Imu), "cmd": (ifc.COMMAND, JointState)}
        if settings.gyro_topic:
            targets["gyro"] = (settings.gyro_topic, Imu)
        self.pubs = {k: self.node.create_publisher(cls, topic, q)
                     for k, (topic, cls) in targets.items() if k in data.topics}
        self.pub_clock = self.node.create_publisher(Clock, ifc.CLOCK, 10)
        self.est: dict = {}
        self.dbg: dict = {}
        self.expected: set = set()       # stamps of the samples this replay publishes
        self.recording = record
        self._est_topic = ifc.LOAD_ESTIMATE
        if record:
            # transient-local like the recorder: estimates sent before the estimator's writer
            # matched this reader are handed over (history of an earlier replay of the same stamps
            # arrives first and is overwritten, the dicts are keyed by stamp)
            qr = qos_recorded()
            self.node.create_subscription(JointState, ifc.LOAD_ESTIMATE, self._on_est, qr)
            self.node.create_subscription(JointState, ifc.ESTIMATOR_DEBUG, self._on_dbg, qr)
            # the estimator's own counts of inputs it did not get in time: a best-effort sample
            # lost in transport (or later than max_wait_s) changes the answer, so it must be seen
            from diagnostic_msgs.msg import DiagnosticArray
            self.est_counts: dict = {}           # cumulative count.<kind> of the estimator node
            self.n_diag = 0
            self.node.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, self._on_diag, qos_stream(500))

    @staticmethod
    def _t(m) -> int:
        return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec

    def _on_est(self, m):
        t = self._t(m)
        if t in self.expected:            # history of earlier runs (other stamps, or before play) is not ours
            self.est[t] = (float(m.position[0]), float(m.velocity[0]) if len(m.velocity) else math.nan)

    def _on_dbg(self, m):
        t = self._t(m)
        if t in self.expected:
            self.dbg[t] = (m.header.frame_id, list(m.position))

    def _on_diag(self, m):
        for st in m.status:
            if st.name.rsplit("/", 1)[-1].endswith("estimator"):
                self.est_counts = {kv.key[6:]: int(kv.value) for kv in st.values if kv.key.startswith("count.")}
                self.n_diag += 1

    def fresh_counts(self, timeout: float) -> dict | None:
        """The estimator's counts from a diagnostics message received after this call (its 1 s
        tick), or None if none came within timeout."""
        n0, end = self.n_diag, time.monotonic() + timeout
        while self.n_diag == n0 and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.05)
        return dict(self.est_counts) if self.n_diag != n0 else None

    def wait_for_subscribers(self, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if all(p.get_subscription_count() > 0 for k, p in self.pubs.items() if k != "cmd") and \
                    (not self.recording or self.node.count_publishers(self._est_topic) > 0):
                self.spin_for(1.0)                     # let the reverse direction settle too
                return True
            self.ex.spin_once(timeout_sec=0.05)
        return False

    def play(self, items, rate: float, window: int = 200, record: bool = False) -> float:
        from flexjoint_sim.rosutil import stamp_from_ns
        if not items:
            return 0.0
        self.expected = {it[0] for it in items if it[2] == "js"}
        t_first = items[0][0]
        wall0 = time.monotonic()
        clock = self.Clock()
        pubs = self.pubs
        last_clock = None
        n_js = 0
        for it in items:
            t, _, key, _, raw, _ = it
            if rate > 0:
                target = wall0 + (t - t_first) * 1e-9 / rate
                while True:
                    d = target - time.monotonic()
                    if d <= 0:
                        break
                    self.ex.spin_once(timeout_sec=min(d, 0.002))
            if (rate > 0 and self.recording) or record:
                # never more than `window` samples ahead of the estimates: a starved estimator is
                # waited for instead of flooded (best-effort inputs overflow and are lost, and the
                # answer is no longer the bag's); a sample it skips (bad input) stalls at most 3 s
                stall = time.monotonic() + 3.0
                seen = len(self.est)
                while n_js - len(self.est) > window and time.monotonic() < stall:
                    self.ex.spin_once(timeout_sec=0.001)
                    if len(self.est) != seen:
                        seen, stall = len(self.est), time.monotonic() + 3.0
            if t != last_clock:
                clock.clock = stamp_from_ns(t)
                self.pub_clock.publish(clock)
                last_clock = t
            p = pubs.get(key)
            if p is not None:
                p.publish(raw)
                if key == "js":
                    n_js += 1
            if rate <= 0 and not record:
                self.ex.spin_once(timeout_sec=0)
        return time.monotonic() - wall0

    def collect(self, n_expected: int, timeout: float, quiet_s: float = 3.0, n_debug: int = 0) -> None:
        """Spin until n_expected estimates (and n_debug debug rows: that stream may lag behind
        under load) came back, or nothing new came for quiet_s."""
        end = time.monotonic() + timeout
        last_n, last_change = -1, time.monotonic()
        while time.monotonic() < end and (len(self.est) < n_expected or len(self.dbg) < n_debug):
            self.ex.spin_once(timeout_sec=0.05)
            n = len(self.est) + len(self.dbg)
            if n != last_n:
                last_n, last_change = n, time.monotonic()
            elif time.monotonic() - last_change > quiet_s and last_n > 0:
                break
        self.spin_for(0.2)

    def spin_for(self, s: float) -> None:
        end = time.monotonic() + s
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.02)

    def estimates(self) -> list:
        out = []
        nan = math.nan
        for t in sorted(self.est):
            th, dth = self.est[t]
            mode, v = self.dbg.get(t, ("", [nan] * len(DEBUG_FIELDS)))
            v = list(v) + [nan] * (len(DEBUG_FIELDS) - len(v))
            out.append(Estimate(t, th, dth, v[0], v[1], v[2], v[3], tuple(v[4:7]), tuple(v[7:10]),
                                mode, bool(v[10] == 1.0)))
        return out

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def replay_graph(bag, settings: EstimatorSettings | None = None, rate: float = 1.0,
                 record_bag=None, record_csv=None, ns: str = "", wait_s: float = 15.0,
                 timeout_s: float = 60.0, domain_id=None, verbose: bool = True) -> dict:
    """Publish a bag's estimator inputs into a running estimator; returns what came back."""
    settings = settings or EstimatorSettings()
    from .bagreplay import bag_topics, resolve_namespace
    data = read_bag(bag, settings, resolve_namespace(bag_topics(bag), ns), keep_raw=True)
    record = record_bag is not None or record_csv is not None
    r = GraphReplayer(data, settings, record=True, domain_id=domain_id)
    try:
        if not r.wait_for_subscribers(wait_s):
            raise TimeoutError(f"no estimator subscribed to the replayed topics within {wait_s:g} s "
                               "(start it first: ros2 run flexjoint_estimation estimator_node "
                               "--ros-args -p use_sim_time:=true)")
        if verbose:
            print(f"replaying {data.n_samples} samples of {bag} at "
                  f"{'max speed' if rate <= 0 else f'{rate:g}x'} real time", flush=True)
        before = r.fresh_counts(wait_s)
        wall = r.play(data.items, rate, record=record)
        r.collect(data.n_samples, timeout_s,
                  n_debug=data.n_samples // settings.debug_every if settings.debug_every else 0)
        est = r.estimates()
        published_debug = [e.t_ns in r.dbg for e in est]
        after = r.fresh_counts(timeout_s)
    finally:
        r.close()
    if before is None or after is None:
        losses = None                      # the estimator published no diagnostics: cannot tell
    else:
        # the bag's own gaps count the same offline: only what the graph added is transport
        own = replay_offline(bag, settings, ns=ns, debug=False).counts
        losses = {k: d for k in TRANSPORT_LOSSES
                  if (d := after.get(k, 0) - before.get(k, 0) - own.get(k, 0)) > 0}
    if record_bag is not None:              # only the debug rows the node published (not invented)
        write_estimates_bag(record_bag, est, settings.joint_names, debug_mask=published_debug)
    if record_csv is not None:
        write_csv(record_csv, est, data.evaluation, 80.0, data, joint=settings.joint_names[0])
    if verbose:
        print(_summary(est, data, wall, "graph replay"))
        if len(est) != data.n_samples:
            print(f"  WARNING: {data.n_samples} samples published, {len(est)} estimates received")
        if losses:
            print(f"  WARNING: the estimator did not get every input in time ({_losses_text(losses)}): "
                  "these estimates are not the bag's; replay slower (--rate) or with reliable inputs")
    return {"estimates": est, "published": data.n_samples, "wall_s": wall, "data": data, "input_losses": losses}


# estimator events that mean a published input did not reach the filter in time (pipeline.py)
TRANSPORT_LOSSES = ("missing_sample", "late_sample", "lost_samples")


def _losses_text(losses: dict) -> str:
    return ", ".join(f"{n} {k}" for k, n in sorted(losses.items()))


def cmd_graph(a) -> int:
    s = settings_from_args(a.param, a.params_file)
    out = replay_graph(a.bag, s, a.rate, a.record,
                       a.csv or (Path(a.record).with_suffix(".csv") if a.record else None),
                       a.ns, a.wait, a.timeout, a.domain_id)
    if a.record:
        print(f"  wrote {a.record}")
    n, sent = len(out["estimates"]), out["published"]
    if n < sent:            # never exit 0 on a partial answer (a slow or starved estimator, lost inputs)
        print(f"replay: incomplete: {n} estimates for {sent} samples published within --timeout {a.timeout:g} s",
              file=sys.stderr)
        return 1
    if out["input_losses"]:  # nor on inputs the estimator coasted over: not the bag's answer
        print(f"replay: inputs lost in transport ({_losses_text(out['input_losses'])}); the estimates are not "
              "the bag's: replay slower (--rate) or with reliable inputs", file=sys.stderr)
        return 1
    if out["input_losses"] is None:
        print("replay: WARNING: the estimator published no diagnostics during the replay, so inputs lost in "
              "transport cannot be ruled out", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    a = replay_parser().parse_args(argv)
    try:
        if a.mode == "batch":
            from . import fleet
            return fleet.cmd_batch(a)
        return cmd_offline(a) if a.mode == "offline" else cmd_graph(a)
    except (ValueError, FileExistsError, TimeoutError, OSError) as e:
        print(f"replay: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
