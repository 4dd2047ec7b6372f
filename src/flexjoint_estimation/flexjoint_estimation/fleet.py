"""replay batch: the offline replay over a fleet's bags, one independent task per bag (issue 21).

    replay batch BAG... | --from-dir DIR [--out-root R] [--summary S.csv] [--workers N]
                 [--ray [auto|ADDRESS]] [-p name:=value ...] [--params-file F] [--engine E]
                 [--force] [--allow-failures]

Each bag runs exactly what ``replay offline BAG`` runs (``bagreplay.replay_offline`` with the same
settings), on a local process pool (default: every core) or, with ``--ray``, as Ray tasks (a local
instance, or ``auto`` / ``ray://HOST:10001`` for a cluster whose nodes can read the bag paths).
Outputs per bag, as ``replay offline`` writes them: BAG_estimates (bag), BAG_estimates.csv,
BAG_estimates.summary.json, next to the bag or mirrored under --out-root. The batch writes one row
per bag (robot, joint, duration, engine, coverage, gaps, RMS against the load encoder, deflection
theta_m/N - theta_l_hat statistics, status and reason) to S.csv, S.md and S.json.
A bag that fails (unreadable, corrupt, nothing estimated) is a row with its reason; the batch goes
on and exits 2 unless --allow-failures. A rerun skips bags whose outputs are current (same bag
files, same settings); --force redoes them.
"""
from __future__ import annotations

import csv
import glob
import hashlib
import json
import math
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

COMMAND = "replay batch"
OUT_SUFFIX = "_estimates"
COLUMNS = ("bag", "status", "reason", "robot", "joint", "storage", "duration_s", "estimates", "coverage", "gaps",
           "lost_samples", "engine", "rms_load_encoder_rad", "deflection_mean_rad", "deflection_std_rad",
           "deflection_max_abs_rad", "wall_s")


# ------------------------------------------------------------------ finding bags and their outputs
def _bag_like(p: Path) -> bool:
    return p.is_dir() and ((p / "metadata.yaml").exists() or any(p.glob("*.mcap")) or any(p.glob("*.db3")))


def find_bags(paths=(), from_dirs=()) -> list[Path]:
    """Bags named (globs expanded) and every bag folder under from_dirs (our own *_estimates
    outputs excluded). A named path is kept even if it is no bag: it is reported, not dropped."""
    out = []
    for p in paths:
        hits = sorted(glob.glob(str(p))) if any(c in str(p) for c in "*?[") else [p]
        if not hits:
            raise FileNotFoundError(f"no bag matches {p}")
        out += [Path(h) for h in hits]
    for d in from_dirs:
        d = Path(d)
        if not d.is_dir():
            raise FileNotFoundError(f"--from-dir {d} is not a directory")
        for root, dirs, _files in os.walk(d):
            dirs.sort()
            keep = []
            for n in dirs:
                p = Path(root) / n
                if n.startswith(".") or n.endswith(OUT_SUFFIX):
                    continue
                if _bag_like(p):
                    out.append(p)
                else:
                    keep.append(n)
            dirs[:] = keep
    seen, uniq = set(), []
    for p in out:
        r = p.resolve()
        if r not in seen:
            seen.add(r)
            uniq.append(p)
    return uniq


def _common_base(bags) -> Path:
    parents = [str(b.resolve().parent) for b in bags]
    return Path(os.path.commonpath(parents)) if parents else Path.cwd()


def outputs_for(bag: Path, out_root: Path | None, base: Path) -> tuple[Path, Path, Path]:
    """(output bag, CSV, summary JSON): replay offline's names, next to the bag or under out_root."""
    if out_root is None:
        out = bag.with_name(bag.name + OUT_SUFFIX)
    else:
        rel = bag.resolve().relative_to(base)
        out = Path(out_root) / rel.parent / (rel.name + OUT_SUFFIX)
    return out, out.with_suffix(".csv"), out.with_name(out.name + ".summary.json")


def fingerprint(bag: Path) -> dict:
    """Size and mtime of the bag's files: its outputs are current while this is unchanged."""
    if not bag.is_dir():
        return {}
    return {f.name: [f.stat().st_size, f.stat().st_mtime_ns] for f in sorted(bag.iterdir()) if f.is_file()}


def settings_key(params, params_file, engine, ns, debug) -> str:
    h = hashlib.sha256(json.dumps([list(params), engine, ns, debug]).encode())
    if params_file:
        h.update(Path(params_file).read_bytes())
    return h.hexdigest()[:16]


# ------------------------------------------------------------------ one bag (a worker's task)
_MODELS: dict = {}


def _storage(bag: Path) -> str:
    kinds = sorted({"mcap" if f.suffix == ".mcap" else "sqlite3" for f in bag.glob("*")
                    if f.suffix in (".mcap", ".db3")})
    return "+".join(kinds) or "none"


def _robot(topic: str, bag: Path) -> str:
    """The namespace the bag was recorded under (/robot_07/joint_states), else the bag's folder."""
    parts = [p for p in (topic or "").split("/") if p]
    return "/".join(parts[:-1]) if len(parts) > 1 else bag.resolve().parent.name


def _stats(table, data, joint) -> dict:
    from .bagout import _lookup, _torsion
    t = table["t_ns"]
    th = table["theta_l"]
    enc = _lookup(data.evaluation.get("load_encoder"), t) if len(t) else np.zeros(0)
    e = th - enc
    e = e[np.isfinite(e)]
    dfl = _torsion(data, t, joint) - th
    dfl = dfl[np.isfinite(dfl)]
    nan = math.nan
    return dict(rms_load_encoder_rad=float(np.sqrt(np.mean(e ** 2))) if e.size else nan,
                deflection_mean_rad=float(np.mean(dfl)) if dfl.size else nan,
                deflection_std_rad=float(np.std(dfl)) if dfl.size else nan,
                deflection_max_abs_rad=float(np.max(np.abs(dfl))) if dfl.size else nan)


def replay_one(job: dict) -> dict:
    """``replay offline`` of one bag with the job's settings -> its summary row (raises on failure)."""
    from .bagreplay import replay_offline
    from .pipeline import model_from_settings
    from .replay import _jsonable, settings_from_args
    t0 = time.perf_counter()
    bag = Path(job["path"])
    out, csv_path, summary = Path(job["out"]), Path(job["csv"]), Path(job["summary"])
    if not bag.is_dir():
        raise FileNotFoundError(f"{job['bag']} is not a rosbag2 folder (on the worker that ran it)")
    s = settings_from_args(job["params"], job["params_file"])
    key = repr(s)
    if key not in _MODELS:                   # the model YAML is parsed once per worker, not per bag
        _MODELS[key] = model_from_settings(s)
    for p in job.get("replace", ()):          # stale outputs of an earlier run of ours
        p = Path(p)
        shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    res = replay_offline(bag, s, out_bag=out, out_csv=csv_path if job["csv_out"] else None, ns=job["ns"],
                         model=_MODELS[key], debug=job["debug"], engine=job["engine"])
    q = res.quality
    js_topic = res.bag_input.topics.get("js", "") if res.bag_input is not None else ""
    row = dict(bag=job["bag"], status="ok", reason="", robot=_robot(js_topic, bag), joint=s.joint_names[0],
               storage=_storage(bag), duration_s=res.duration_s, estimates=q["estimates"], coverage=q["coverage"],
               gaps=q["gaps"], lost_samples=q["lost_samples"], engine=res.engine,
               **_stats(res.table, res.bag_input, s.joint_names[0]), wall_s=time.perf_counter() - t0)
    if q["estimates"] == 0:
        row.update(status="failed", reason=f"nothing was estimated (joint {s.joint_names[0]!r}, events "
                                           f"{dict(res.counts)})")
    summary.write_text(json.dumps(_jsonable(dict(bag=job["bag"], command=COMMAND, **q, row=row, key=job["key"],
                                                 fingerprint=job["fingerprint"])), indent=1) + "\n")
    return row


# ------------------------------------------------------------------ the batch
def _current(job) -> dict | None:
    """The stored row when the bag's outputs are current (same files, same settings), else None."""
    try:
        doc = json.loads(Path(job["summary"]).read_text())
    except (OSError, ValueError):
        return None
    if doc.get("key") != job["key"] or doc.get("fingerprint") != job["fingerprint"] or not Path(job["out"]).is_dir():
        return None
    row = doc.get("row") or {}
    return row if row.get("status") == "ok" else None


def _failed(bag, reason) -> dict:
    return {**{c: "" for c in COLUMNS}, "bag": str(bag), "status": "failed", "reason": reason}


def plan(bags, *, params=(), params_file=None, engine="auto", ns="", debug=True, csv_out=True, out_root=None,
         force=False) -> tuple[list, list]:
    """(jobs to run, rows already done or refused before running)."""
    base = _common_base(bags)
    key = settings_key(params, params_file, engine, ns, debug)
    jobs, done = [], []
    for bag in bags:
        out, csv_path, summary = outputs_for(bag, out_root, base)
        # absolute paths for the worker (a Ray node has another working directory); `bag` as given
        job = dict(bag=str(bag), path=str(bag.absolute()), out=str(out.absolute()), csv=str(csv_path.absolute()),
                   summary=str(summary.absolute()), params=list(params),
                   params_file=str(Path(params_file).absolute()) if params_file else None, engine=engine, ns=ns,
                   debug=debug, csv_out=csv_out, key=key, fingerprint=fingerprint(bag))
        if not force and (row := _current(job)) is not None:
            done.append({**row, "status": "skipped", "reason": "outputs current"})
            continue
        ours = summary.is_file() and '"command"' in summary.read_text()
        if out.exists() and not (ours or force):
            done.append(_failed(bag, f"output {out} exists and was not written by replay (remove it or --force)"))
            continue
        job["replace"] = [str(p) for p in (out, csv_path, summary) if p.exists()]
        jobs.append(job)
    return jobs, done


def write_summary(path: Path, rows, meta: dict) -> list[Path]:
    """S.csv (one row per bag), S.md (the same table, failures first) and S.json (rows + run)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    from flexjoint_sim.results import fmt, md_table
    ordered = sorted(rows, key=lambda r: (r["status"] == "ok" or r["status"] == "skipped", r["bag"]))
    f = lambda v: fmt(v) if v != "" else ""                            # noqa: E731 - failed rows are empty
    md = [f"# replay batch: {meta['ok']} ok, {meta['skipped']} skipped (current), {meta['failed']} failed "
          f"of {len(rows)} bags", "", f"{meta['backend']}, {meta['wall_s']:.1f} s wall", "",
          md_table(["bag", "status", "robot", "duration s", "engine", "coverage", "gaps", "RMS vs load enc. rad",
                    "deflection mean / max rad", "reason"],
                   [[r["bag"], r["status"], r["robot"], f(r["duration_s"]), r["engine"], f(r["coverage"]),
                     r["gaps"], f(r["rms_load_encoder_rad"]),
                     f"{f(r['deflection_mean_rad'])} / {f(r['deflection_max_abs_rad'])}", r["reason"]]
                    for r in ordered])]
    path.with_suffix(".md").write_text("\n".join(md) + "\n")
    from .replay import _jsonable
    path.with_suffix(".json").write_text(json.dumps(_jsonable(dict(meta, rows=rows)), indent=1) + "\n")
    return [path, path.with_suffix(".md"), path.with_suffix(".json")]


class Progress:
    """A one-line bar on a terminal; on a log, a line every ~2 % (and every failure, with its reason)."""

    def __init__(self, total: int, stream=None, quiet: bool = False):
        self.total, self.n, self.t0, self.quiet = total, 0, time.monotonic(), quiet
        self.stream = stream or sys.stdout
        self.tty = self.stream.isatty()
        self.counts = {"ok": 0, "failed": 0}
        self.every = max(1, total // 50)

    def update(self, row) -> None:
        self.n += 1
        self.counts["ok" if row["status"] == "ok" else "failed"] += 1
        if self.quiet:
            return
        if row["status"] != "ok":
            print(("\r" if self.tty else "") + f"  FAILED {row['bag']}: {row['reason']}", file=self.stream, flush=True)
        if self.tty or self.n % self.every == 0 or self.n == self.total:
            dt = time.monotonic() - self.t0
            rate = self.n / dt if dt > 0 else 0.0
            eta = (self.total - self.n) / rate if rate > 0 else math.inf
            k = int(30 * self.n / max(self.total, 1))
            line = (f"  [{'#' * k}{'.' * (30 - k)}] {self.n}/{self.total} bags, {self.counts['failed']} failed, "
                    f"{rate:.1f} bags/s, eta {eta:.0f} s")
            print(("\r" + line) if self.tty else line, end="" if self.tty and self.n < self.total else "\n",
                  file=self.stream, flush=True)


def run_batch(bags, *, workers=None, ray=None, num_cpus=None, progress=True, **kw) -> tuple[list, dict]:
    """Rows (one per bag, in the order given) and the run's metadata; see the module docstring."""
    from flexjoint_sim.tasks import default_workers, run_tasks
    t0 = time.monotonic()
    workers = default_workers() if workers is None else workers
    jobs, done = plan(bags, **kw)
    backend = (f"Ray ({'local instance' if ray in (True, 'local') else ray})" if ray not in (None, False)
               else f"local pool, {workers} worker(s)" if workers > 1 else "serial, 1 process")
    if progress:
        print(f"replay batch: {len(bags)} bags, {len(jobs)} to run, {len(done)} current or refused; {backend}",
              flush=True)
    pr = Progress(len(jobs), quiet=not progress)
    rows = {r["bag"]: r for r in done}
    n_proc = min(workers, max(len(jobs), 1))
    for i, ok, v in run_tasks(replay_one, jobs, workers=n_proc, ray=ray, num_cpus=num_cpus):
        row = v if ok else _failed(jobs[i]["bag"], v)
        rows[row["bag"]] = row
        pr.update(row)
    ordered = [rows[str(b)] for b in bags]
    meta = dict(command=COMMAND, backend=backend, workers=workers, wall_s=time.monotonic() - t0,
                ok=sum(r["status"] == "ok" for r in ordered), skipped=sum(r["status"] == "skipped" for r in ordered),
                failed=sum(r["status"] == "failed" for r in ordered),
                bag_seconds=sum(float(r["duration_s"] or 0) for r in ordered if r["status"] == "ok"))
    return ordered, meta


# ------------------------------------------------------------------ CLI (a `replay` subcommand)
def add_parser(sub) -> None:
    import argparse
    p = sub.add_parser("batch", help="offline replay of many bags (local pool or Ray)",
                       description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bags", nargs="*", help="rosbag2 folders or globs (MCAP or sqlite3)")
    p.add_argument("--from-dir", action="append", default=[], metavar="DIR",
                   help="every bag folder under DIR (recursive; *_estimates outputs skipped)")
    p.add_argument("-p", "--param", action="append", default=[], help="estimator parameter name:=value")
    p.add_argument("--params-file", default=None)
    p.add_argument("--ns", default="", help="namespace prefix of the bags' topics (default: detected per bag)")
    p.add_argument("--engine", choices=("auto", "fast", "exact"), default="auto")
    p.add_argument("--no-debug", action="store_true", help="do not write load_estimate/debug")
    p.add_argument("--no-csv", action="store_true", help="do not write the per-bag CSV")
    p.add_argument("--out-root", default=None, help="write each bag's outputs under this folder (mirrored)")
    p.add_argument("--summary", default=None,
                   help="summary table S.csv (+ S.md, S.json); default OUT_ROOT or the bags' folder/replay_batch.csv")
    p.add_argument("--workers", type=int, default=None, help="local processes (default: every core)")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run on Ray: no value = a local instance, 'auto' or ray://HOST:10001 = a cluster")
    p.add_argument("--ray-cpus", type=int, default=None, help="CPUs of a local Ray instance (default: all)")
    p.add_argument("--force", action="store_true", help="redo bags whose outputs are current; replace outputs")
    p.add_argument("--allow-failures", action="store_true", help="exit 0 even when bags failed")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")


def cmd_batch(a) -> int:
    from flexjoint_sim.tasks import RayUnavailable, import_ray
    if a.workers is not None and a.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {a.workers}")
    if a.ray is not None:
        try:
            import_ray()
        except RayUnavailable as e:
            print(f"replay batch: {e}", file=sys.stderr)
            return 1
    bags = find_bags(a.bags, a.from_dir)
    if not bags:
        raise ValueError("no bags given (BAG... or --from-dir DIR)" if not (a.bags or a.from_dir)
                         else f"no rosbag2 folder found under {', '.join(a.from_dir)}")
    if a.params_file and not Path(a.params_file).is_file():
        raise FileNotFoundError(f"--params-file {a.params_file} not found")
    from .replay import settings_from_args
    settings_from_args(a.param, a.params_file)      # a bad parameter fails once, here, not per bag
    rows, meta = run_batch(bags, workers=a.workers, ray=a.ray, num_cpus=a.ray_cpus, progress=not a.quiet,
                           params=a.param, params_file=a.params_file, engine=a.engine, ns=a.ns,
                           debug=not a.no_debug, csv_out=not a.no_csv,
                           out_root=Path(a.out_root) if a.out_root else None, force=a.force)
    base = Path(a.out_root) if a.out_root else (Path(a.from_dir[0]) if a.from_dir else _common_base(bags))
    paths = write_summary(Path(a.summary) if a.summary else base / "replay_batch.csv", rows, meta)
    x_rt = meta["bag_seconds"] / meta["wall_s"] if meta["wall_s"] > 0 else math.inf
    print(f"replay batch: {meta['ok']} ok, {meta['skipped']} skipped (outputs current), {meta['failed']} failed of "
          f"{len(rows)} bags in {meta['wall_s']:.1f} s ({x_rt:.1f}x real time over the bags run); summary "
          f"{paths[0]} (+ .md, .json)")
    for r in rows:
        if r["status"] == "failed":
            print(f"  failed: {r['bag']}: {r['reason']}", file=sys.stderr)
    return 0 if meta["failed"] == 0 or a.allow_failures else 2
