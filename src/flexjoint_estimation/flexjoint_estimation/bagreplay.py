"""Offline replay of a rosbag2 bag through the estimator core, and the bag / CSV writers (no ROS).

Reads any rosbag2 folder (MCAP or sqlite3, written by flexjoint's recorder, `ros2 bag record` or any
other tool) with the `rosbags` library. Topic names match with or without a leading '/' and an
optional namespace prefix. Messages are put in header-stamp order (never receive order) and
pushed, part by part, into the same ``pipeline.EstimatorCore`` the node runs, so an offline replay
and a replay over the ROS graph give identical estimates.

Two engines give the same estimates (to rounding, ~1e-15 rad):

* ``fast`` (tried first by ``engine='auto'``): ``columnar`` reads whole topics as numpy arrays and
  ``batch`` runs one compiled Kalman pass over the record. It applies to clean records (every
  sample complete and valid, fixed covariances) and declines otherwise, with a reason;
* ``exact``: message by message through the node's ``pipeline.EstimatorCore``, which handles
  every anomaly (lost parts, NaN, stream fallbacks, restarts, adaptation).

Outputs: a rosbag2/MCAP bag with load_estimate, load_estimate/bias and load_estimate/debug (the
node's topics and types) and a CSV with one row per estimate (plus the load encoder, ground truth
and the Torsion baseline when the bag has them, for evaluation).
"""
from __future__ import annotations

import math
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.topic_names import TopicNameError, match_topics, relative_name

from . import columnar
from .bagout import (  # noqa: F401 (re-exported: bagreplay's names before the split)
    _SCALARS, _joint_index, _pad3, estimates_table, read_estimates_bag, typestore, write_csv, write_estimates_bag)
from .pipeline import (DEBUG_FIELDS, Estimate, EstimatorCore, EstimatorSettings, measured_period, model_from_settings,
                       rate_differs)

__all__ = ["BagInput", "read_bag", "read_columns", "items_from_columns", "replay_offline", "write_estimates_bag",
           "write_csv", "ReplayResult", "typestore", "ROLE_ORDER", "estimates_table", "ENGINES"]

ENGINES = ("auto", "fast", "exact")

ROLE_ORDER = {"js": 0, "imu1": 1, "imu2": 2, "gyro": 3, "cmd": 4}
_NS_ROLES = tuple(v for k, v in vars(ifc).items() if k.isupper() and isinstance(v, str) and "/" not in v[:1])


def resolve_namespace(topics, ns: str = "") -> str:
    """The namespace under which a bag's estimator topics live. `ros2 bag record` writes absolute
    names (/joint_states) and, on a namespaced robot, a prefix (/my_robot/joint_states): an
    explicit ``ns`` wins; else flexjoint_sim.topic_names.match_topics decides (the rule of every
    bag reader: the prefix holding most of our topics, the unprefixed one on a tie; two namespaces
    holding as many are refused, naming them)."""
    if ns:
        return ns.strip("/")
    try:
        return match_topics(topics, _NS_ROLES).namespace.strip("/")
    except TopicNameError as e:
        raise ValueError(f"the bag has joint_states under several namespaces: {e}; choose one with --ns") from None


def bag_topics(path) -> list:
    from rosbags.highlevel import AnyReader
    try:
        with AnyReader([Path(path)], default_typestore=typestore()) as r:
            return [c.topic for c in r.connections]
    except Exception:                      # unreadable bags are refused (with the reason) by the readers
        return []


def _stamp(raw: bytes) -> int:
    sec, nsec = struct.unpack_from("<iI", raw, 4)      # std_msgs/Header first, after encapsulation
    return sec * 1_000_000_000 + nsec


@dataclass
class BagInput:
    """Estimator inputs of one bag in replay order, plus evaluation streams."""

    path: Path
    items: list                     # (t_ns, role_order, key, data, raw, bag_topic) sorted
    topics: dict                    # key -> bag topic name
    evaluation: dict = field(default_factory=dict)   # name -> (t_ns array, value array)
    msgtypes: dict = field(default_factory=dict)     # bag topic -> msgtype
    columns: dict = None            # fast reader: key -> decoded columns (columnar.decode)
    read_s: float = 0.0

    @property
    def n_samples(self) -> int:
        if self.columns is not None:
            return len(self.columns["js"]["stamp_ns"])
        return sum(1 for it in self.items if it[2] == "js")


def _extract(key: str, m):
    if key == "js":
        return (tuple(m.name), m.position.tolist(), m.velocity.tolist())
    if key == "imu1":
        return (float(m.angular_velocity.z), float(m.angular_velocity_covariance[0]) != -1.0,
                float(m.linear_acceleration.x))
    if key == "imu2":
        return float(m.linear_acceleration.x)
    if key == "gyro":
        return float(m.angular_velocity.z)
    if key == "cmd":
        return (tuple(m.name), m.effort.tolist())
    raise KeyError(key)


def _roles(settings: EstimatorSettings):
    """bag topic (normalised) -> input key, and -> evaluation stream name."""
    want = {ifc.JOINT_STATES: "js", ifc.LOAD_IMU_1: "imu1", ifc.LOAD_IMU_2: "imu2",
            ifc.COMMAND: "cmd"}
    if settings.gyro_topic:
        want[relative_name(settings.gyro_topic, "")] = "gyro"
    evals = {ifc.LOAD_ENCODER: "load_encoder", ifc.GROUND_TRUTH: "ground_truth",
             ifc.LOAD_ESTIMATE: "recorded_estimate"}
    return want, evals


_EXPECTED = {"js": "sensor_msgs/msg/JointState", "imu1": "sensor_msgs/msg/Imu",
             "imu2": "sensor_msgs/msg/Imu", "gyro": "sensor_msgs/msg/Imu",
             "cmd": "sensor_msgs/msg/JointState"}


def read_bag(path, settings: EstimatorSettings | None = None, ns: str = "",
             keep_raw: bool = False) -> BagInput:
    """Read the estimator's input streams (and evaluation streams) from a rosbag2 folder.

    Raises ValueError with a clear reason for a missing/corrupt bag or a bag without
    joint_states."""
    from rosbags.highlevel import AnyReader
    settings = settings or EstimatorSettings()
    path = Path(path)
    if not path.exists():
        raise ValueError(f"bag {path} does not exist")
    want, evals = _roles(settings)
    items, topics, ev, types = [], {}, {}, {}
    ts = typestore()
    try:
        with AnyReader([path], default_typestore=ts) as reader:
            conns, roles = [], {}
            for c in reader.connections:
                t = relative_name(c.topic, ns)
                if t in want:
                    key = want[t]
                    if c.msgtype != _EXPECTED[key]:
                        raise ValueError(f"{c.topic} has type {c.msgtype}, expected {_EXPECTED[key]}")
                    roles[c.id] = key
                    topics[key] = c.topic
                    conns.append(c)
                elif t in evals and c.msgtype == "sensor_msgs/msg/JointState":
                    roles[c.id] = evals[t]
                    conns.append(c)
                types[c.topic] = c.msgtype
            if "js" not in topics:
                raise ValueError(f"bag {path} has no {ifc.JOINT_STATES} (sensor_msgs/msg/JointState) "
                                 f"topic; topics: {sorted(types)}")
            des = ts.deserialize_cdr
            evbuf: dict = {}
            got = {c.id: 0 for c in conns}
            for c, _t, raw in reader.messages(connections=conns):
                got[c.id] += 1
                role = roles[c.id]
                m = des(raw, c.msgtype)
                st = m.header.stamp
                t_ns = st.sec * 1_000_000_000 + st.nanosec
                if role in ROLE_ORDER:
                    items.append((t_ns, ROLE_ORDER[role], role, _extract(role, m),
                                  bytes(raw) if keep_raw else None, c.topic))
                else:
                    p = m.position
                    evbuf.setdefault(role, []).append((t_ns, float(p[0]) if len(p) else math.nan))
            for c in conns:           # rosbags reads nothing from MCAP chunks without message indexes
                if c.msgcount and got[c.id] < c.msgcount:
                    raise ValueError(f"cannot read bag {path}: rosbags returned {got[c.id]} of the "
                                     f"{c.msgcount} messages metadata.yaml lists for {c.topic} "
                                     "(an MCAP file without message indexes?)")
    except ValueError:
        raise
    except Exception as e:      # rosbags raises several types for truncated / corrupt files
        raise ValueError(f"cannot read bag {path}: {type(e).__name__}: {e}") from None
    items.sort(key=lambda it: (it[0], it[1]))
    for role, rows in evbuf.items():       # stamps stay int64 (epoch ns do not fit a float64)
        t = np.array([r[0] for r in rows], dtype=np.int64)
        v = np.array([r[1] for r in rows], dtype=float)
        o = np.argsort(t, kind="stable")    # stamp order, ties in bag order (as the columnar reader)
        ev[role] = (t[o], v[o])
    return BagInput(path, items, topics, ev, types)


def read_columns(path, settings: EstimatorSettings | None = None, ns: str = "") -> BagInput:
    """Fast reader: the estimator's streams as numpy columns (``columnar``). Raises
    columnar.NotColumnar when the bag is outside the fast path (use ``read_bag`` then)."""
    settings = settings or EstimatorSettings()
    path = Path(path)
    want, evals = _roles(settings)
    # only the streams this filter reads (EstimatorCore ignores the others): an odd topic the
    # filter does not use must not send the replay to the slow reader
    used = {"js"} | ({"imu1", "imu2", "gyro"} if settings.filter != "torsion" else set()) | \
        ({"cmd"} if settings.filter.startswith("dkf") else set())
    want = {t: k for t, k in want.items() if k in used}
    try:
        raw = columnar.read_raw_topics(path, lambda topic: (relative_name(topic, ns) in want
                                                            or relative_name(topic, ns) in evals))
    except ValueError as e:
        raise ValueError(f"cannot read bag {path}: {e}") from None
    roles, topics, types, ev = {}, {}, {}, {}
    for topic, r in raw.items():
        t = relative_name(topic, ns)
        types[topic] = r.msgtype
        if t in want:
            key = want[t]
            if r.msgtype != _EXPECTED[key] or key in roles:
                raise columnar.NotColumnar(f"{topic}: type {r.msgtype} or a second topic for {key}")
            roles[key], topics[key] = r, topic
        elif r.msgtype == "sensor_msgs/msg/JointState" and len(r.log_ns):
            c = columnar.decode(r)
            pos = c["position"][:, 0] if c["position"].shape[1] else np.full(len(c["stamp_ns"]), np.nan)
            o = np.argsort(c["stamp_ns"], kind="stable")
            ev[evals[t]] = (c["stamp_ns"][o], pos[o])
    if "js" not in roles:
        raise columnar.NotColumnar("no joint_states topic")
    cols = {}
    for key, r in roles.items():                 # header-stamp order (never receive order)
        c = columnar.decode(r)
        o = np.argsort(c["stamp_ns"], kind="stable")
        if not (o == np.arange(len(o))).all():
            c = {f: (v[o] if isinstance(v, np.ndarray) else v) for f, v in c.items()}
        cols[key] = c
    return BagInput(path, None, topics, ev, types, columns=cols)


def _fast_inputs(data: BagInput, settings: EstimatorSettings, model):
    """Per-sample arrays for batch.run_clean, or (None, reason)."""
    from .batch import grid_reason
    c = data.columns
    js = c["js"]
    joint = settings.joint_names[0]
    i = _joint_index(js["names"], joint)
    if i is None or i >= js["position"].shape[1]:
        return None, f"joint_states names {list(js['names'])} do not give {joint!r}"
    kind = settings.filter
    th = js["position"][:, i] * model.N
    dth_l = js["velocity"][:, i] if i < js["velocity"].shape[1] else np.full(len(th), np.nan)
    kw, stamps = {}, {}
    if kind != "torsion":
        for key in ("imu1", "imu2") + (("gyro",) if settings.gyro_topic else ()) + \
                (("cmd",) if kind.startswith("dkf") else ()):
            if key not in c:
                return None, f"no {key} stream in the bag"
            stamps[key] = c[key]["stamp_ns"]
        why = grid_reason(js["stamp_ns"], stamps)
        if why:
            return None, why
        imu1, imu2 = c["imu1"], c["imu2"]
        kw["acc"] = (imu1["linear_acceleration"][:, 0] + imu2["linear_acceleration"][:, 0]) * \
            (1.0 / (2.0 * model.R_a))                                          # Eq. (2.37)
        if settings.gyro_topic:
            kw["gyro"] = c["gyro"]["angular_velocity"][:, 2]
        else:
            g = imu1["angular_velocity"][:, 2].copy()
            g[imu1["angular_velocity_covariance"][:, 0] == -1.0] = np.nan     # flagged invalid
            kw["gyro"] = g
        if kind.startswith("dkf"):
            cmd = c["cmd"]
            ci = _joint_index(cmd["names"], joint)
            if ci is None or ci >= cmd["effort"].shape[1]:
                return None, f"effort_command names {list(cmd['names'])} do not give {joint!r}"
            kw["u"] = cmd["effort"][:, ci]
    return (js["stamp_ns"], th, dth_l, kw, stamps), None


class ReplayResult:
    """Estimates of one offline replay (``table``: arrays; ``estimates``: pipeline.Estimate list),
    the diagnostics counts and events, timings, and which engine ran (``fast_reason``: why the
    fast path declined, '' if it ran)."""

    def __init__(self, table, counts, events, n_inputs, filter_s, read_s, engine, fast_reason="",
                 estimates=None):
        self.table, self.counts, self.events, self.n_inputs = table, counts, events, n_inputs
        self.filter_s, self.read_s, self.write_s, self.wall_s = filter_s, read_s, 0.0, 0.0
        self.engine, self.fast_reason = engine, fast_reason
        self.reader = "columnar" if engine == "fast" else "rosbags"
        self.kernel_load_s = 0.0      # fast engine: loading the compiled kernel (once per process)
        self._estimates = estimates
        self.bag_input = None
        self.health = None            # health.HealthReport (innovations, the theta_m/N test)
        self.quality: dict = {}       # coverage, gaps, fallbacks, engine (``quality``)

    @property
    def estimates(self) -> list:
        if self._estimates is None:
            self._estimates = table_estimates(self.table)
        return self._estimates

    @property
    def duration_s(self) -> float:
        t = self.table["t_ns"]
        return (int(t[-1]) - int(t[0])) * 1e-9 if len(t) > 1 else 0.0

    def arrays(self) -> dict:
        return self.table


def _fast_table(r: dict) -> dict:
    T = len(r["t_ns"])
    dbg = np.empty((T, len(DEBUG_FIELDS)))
    dbg[:, 0], dbg[:, 1], dbg[:, 2], dbg[:, 3] = r["b_a"], r["b_v"], r["var_theta_l"], r["var_dtheta_l"]
    dbg[:, 4:10] = _pad3(r["R_diag"]) + _pad3(r["Q_diag"])
    dbg[:, 10] = r["coasted"]
    out = {k: r[k] for k in ("t_ns",) + _SCALARS}
    out["debug"], out["mode"] = dbg, [r["mode"]] * T
    if r.get("R11") is not None:       # measured R11 (R11_mode deflection): varies per row
        dbg[:, 4] = r["R11"]
    else:
        out["R_diag"], out["Q_diag"] = r["R_diag"], r["Q_diag"]
    return out


def data_model(model, js_stamps):
    """The model at the bag's own sample period (measured from its joint_states stamps), so both
    engines discretise the filters at the rate of the data (the core would measure the same)."""
    Ts = measured_period(js_stamps)
    if Ts == Ts and Ts > 0 and rate_differs(Ts, model.Ts):
        return model.at_rate(Ts)
    return model


def quality(res: "ReplayResult", settings: EstimatorSettings) -> dict:
    """What a user checks before trusting a replay: how many joint_states samples the bag had, how
    many were estimated (coverage), the stamp gaps, the samples coasted or run by a fallback
    filter, the events, the engine, and the filter's health."""
    data = res.bag_input
    js_t = _js_stamps(data)
    n_js = len(js_t)
    t = res.table["t_ns"]
    modes = res.table["mode"]
    dbg = res.table["debug"]
    gaps, lost, period = 0, 0, math.nan
    if n_js > 2:
        d = np.diff(np.unique(js_t))
        period = float(np.median(d)) * 1e-9
        big = d > 1.5 * np.median(d)
        gaps = int(big.sum())
        lost = int(np.sum(np.rint(d[big] / np.median(d)) - 1))
    q = dict(joint_states_samples=n_js, estimates=len(t), coverage=(len(t) / n_js) if n_js else 0.0,
             period_s=period, gaps=gaps, lost_samples=lost,
             coasted=int(np.sum(dbg[:, 10] != 0)) if len(t) else 0,
             fallback_samples=int(sum(1 for m in modes if m != settings.filter)),
             engine=res.engine, fast_reason=res.fast_reason, events=dict(res.counts),
             filter=settings.filter, model_Ts_s=getattr(res, "model_Ts", math.nan))
    if res.health is not None:
        q["health"] = res.health.as_dict()
    return q


def quality_text(q: dict) -> str:
    rate = ""
    if q["period_s"] == q["period_s"] and q["model_Ts_s"] == q["model_Ts_s"] and \
            rate_differs(q["period_s"], q["model_Ts_s"]):
        rate = (f"  rate: the bag's joint_states come every {q['period_s'] * 1e3:.4g} ms "
                f"({1 / q['period_s']:.4g} Hz), the model's Ts is {q['model_Ts_s'] * 1e3:.4g} ms: the "
                "filters ran at the bag's period\n")
    lines = [rate + f"  quality: {q['estimates']}/{q['joint_states_samples']} joint_states samples estimated "
             f"(coverage {q['coverage'] * 100:.1f} %), period {q['period_s'] * 1e3:.4g} ms, "
             f"{q['gaps']} gaps ({q['lost_samples']} lost samples), {q['coasted']} coasted, "
             f"{q['fallback_samples']} on a fallback filter, engine {q['engine']}"]
    return "\n".join(lines)


def _js_stamps(data) -> np.ndarray:
    if data is None:
        return np.zeros(0, np.int64)
    if getattr(data, "columns", None) is not None and "js" in data.columns:
        return np.asarray(data.columns["js"]["stamp_ns"], np.int64)
    return np.array([it[0] for it in (data.items or ()) if it[2] == "js"], dtype=np.int64)


def table_estimates(tb: dict) -> list:
    """Table -> list of pipeline.Estimate (the node's per-sample objects)."""
    cols = [tb["t_ns"].tolist()] + [tb[k].tolist() for k in _SCALARS]
    dbg = tb["debug"]
    if "R_diag" in tb:
        Rs = [tb["R_diag"]] * len(cols[0])
        Qs = [tb["Q_diag"]] * len(cols[0])
    else:                                    # from the debug columns (NaN = absent entry)
        Rs = [tuple(v for v in row if math.isfinite(v)) for row in dbg[:, 4:7].tolist()]
        Qs = [tuple(v for v in row if math.isfinite(v)) for row in dbg[:, 7:10].tolist()]
    co = (dbg[:, 10] != 0).tolist()
    return [Estimate(t, a, b, c, d, e, f, R, Q, m, k)
            for t, a, b, c, d, e, f, R, Q, m, k in zip(*cols, Rs, Qs, tb["mode"], co)]


def run_core(items, settings: EstimatorSettings, model=None) -> tuple:
    """Push (t, order, key, data, ...) items through a fresh EstimatorCore; returns
    (estimates, core)."""
    core = EstimatorCore(settings, model)
    push = core.push
    out = []
    events = []
    for it in items:
        r = push(it[2], it[0], it[3])
        if r:
            out.extend(r)
        if core.events:
            events.extend(core.events)
            core.events.clear()
    out.extend(core.flush())
    events.extend(core.events)
    core.events.clear()
    core.all_events = events
    return out, core


def items_from_columns(data: BagInput) -> list:
    """The exact engine's input items (as read_bag builds them) from columnar topics, so a
    replay that cannot take the fast engine still skips rosbags' per-message decoding."""
    items = []
    for key, c in data.columns.items():
        t = c["stamp_ns"].tolist()
        o, topic = ROLE_ORDER[key], data.topics[key]
        if key in ("js", "cmd"):
            names = tuple(c["names"])
            rows = zip(c["position"].tolist(), c["velocity"].tolist()) if key == "js" else \
                ((e,) for e in c["effort"].tolist())
            vals = [(names, *r) for r in rows]
        elif key == "imu1":
            vals = list(zip(c["angular_velocity"][:, 2].tolist(),
                            (c["angular_velocity_covariance"][:, 0] != -1.0).tolist(),
                            c["linear_acceleration"][:, 0].tolist()))
        elif key == "imu2":
            vals = c["linear_acceleration"][:, 0].tolist()
        else:                                               # separate gyro topic
            vals = c["angular_velocity"][:, 2].tolist()
        items.extend((tk, o, key, v, None, topic) for tk, v in zip(t, vals))
    items.sort(key=lambda it: (it[0], it[1]))
    return items


def _replay_fast(bag, settings, ns, model):
    """(ReplayResult, '', data) from the fast engine, or (None, reason, data or None): data is
    the columnar BagInput when the bag could be read that way (the exact engine reuses it)."""
    from . import batch
    t0 = time.perf_counter()
    try:
        data = read_columns(bag, settings, ns)
    except columnar.NotColumnar as e:
        return None, f"bag not columnar-readable: {e}", None
    model = data_model(model if model is not None else model_from_settings(settings), _js_stamps(data))
    inp, why = _fast_inputs(data, settings, model)
    data.read_s = time.perf_counter() - t0
    if inp is None:
        return None, why, data
    t_ns, th, dth_l, kw, stamps = inp
    load_s = batch.ensure_compiled()                  # once per process, reported apart
    t1 = time.perf_counter()
    r, why = batch.run_clean(settings.filter, settings, model, t_ns, th, dth_l, stamps=stamps, **kw)
    if r is None:
        return None, why, data
    res = ReplayResult(_fast_table(r), {}, [], sum(len(v) for v in stamps.values()) + len(t_ns),
                       time.perf_counter() - t1, data.read_s, "fast")
    res.health = r.get("health")
    res.kernel_load_s = load_s
    res.bag_input = data
    return res, "", data


def replay_offline(bag, settings: EstimatorSettings | None = None, out_bag=None, out_csv=None,
                   ns: str = "", model=None, debug: bool = True, engine: str = "auto",
                   reader: str = "auto") -> ReplayResult:
    """Run the estimator straight over a bag; optionally write the estimates.

    engine: 'auto' (fast path when the record is clean, else exact), 'fast' (ValueError if it
    does not apply, with the reason), 'exact' (always the per-sample EstimatorCore).
    reader (exact engine): 'auto' (the columnar reader when the bag allows, else rosbags) or
    'rosbags' (always rosbags' per-message reader, the reference)."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    if reader not in ("auto", "rosbags"):
        raise ValueError(f"reader must be auto or rosbags, got {reader!r}")
    settings = settings or EstimatorSettings()
    if out_bag is not None and Path(out_bag).exists():      # before the work, not after it
        raise FileExistsError(f"output bag {out_bag} exists; choose another path")
    t0 = time.perf_counter()
    ns = resolve_namespace(bag_topics(bag), ns)
    model_Ts = (model if model is not None else model_from_settings(settings)).Ts
    res, reason, data = (None, "engine=exact", None) if engine == "exact" else _replay_fast(bag, settings, ns, model)
    if res is None:
        if engine == "fast":
            raise ValueError(f"the fast replay engine does not apply to {bag}: {reason}")
        t1 = time.perf_counter()
        if reader == "rosbags":
            data = None
        elif data is None and engine == "exact":
            try:
                data = read_columns(bag, settings, ns)
            except columnar.NotColumnar:
                data = None
        if data is not None:
            data.items = items_from_columns(data)
        else:
            data = read_bag(bag, settings, ns)
        t2 = time.perf_counter()
        model = data_model(model if model is not None else model_from_settings(settings), _js_stamps(data))
        est, core = run_core(data.items, settings, model)
        res = ReplayResult(estimates_table(est), dict(core.counts), core.all_events, len(data.items),
                           time.perf_counter() - t2, t2 - t1 + getattr(data, "read_s", 0.0), "exact",
                           reason, estimates=est)
        res.reader = "columnar" if data.columns is not None else "rosbags"
        res.bag_input = data
        res.health = core.health()
    res.model_Ts = model_Ts
    res.quality = quality(res, settings)
    t2 = time.perf_counter()
    N = model.N if model is not None else model_from_settings(settings).N
    if out_bag is not None:
        write_estimates_bag(out_bag, res.table, settings.joint_names, debug=debug,
                            debug_every=settings.debug_every)
    if out_csv is not None:
        write_csv(out_csv, res.table, res.bag_input.evaluation, N, res.bag_input,
                  joint=settings.joint_names[0])
    res.write_s = time.perf_counter() - t2
    res.wall_s = time.perf_counter() - t0
    return res
