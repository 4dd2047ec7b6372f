"""Result files: every figure the README and docs quote is written here by a command.

A reproduction or benchmark command calls :func:`write_result`, which writes two files under
``docs/results/`` (or ``$FLEXJOINT_RESULTS``):

* ``<name>.json``: ``{"provenance": {...}, "data": {...}, "tables": {"<table>": "<markdown>"}}``
* ``<name>.md``: the same tables with a provenance header, for reading on GitHub.

Provenance records the command, the git commit (and whether the tree was dirty), the CPU model,
numpy's BLAS/LAPACK, library versions and the seeds. Reproduction files are deterministic (a
second run at the same commit on the same machine writes identical bytes); benchmark files pass
``volatile=True`` and also record the date and the load average before and after.

Documents embed tables between markers, and never by typing a number::

    <!-- result: ch8_experiments/main -->
    ...generated table...
    <!-- /result -->

``python -m flexjoint_sim.results sync`` rewrites every block from its result file;
``... check`` lists the blocks that differ (the test suite runs the check, so a document cannot
drift from its result file). ``... same A B`` compares two runs' result files (or folders) figure
by figure, with the commit and a benchmark's date and load aside: a reproduction re-run at a later
commit must give the same figures wherever the code it runs did not change.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

SCHEMA = 1
# ulps n of the rounding probes (a plan x (1 + n eps)) a study runs beside its reported run (n = 0)
ROUNDING_PROBES = (0, 1, -1, 3, -3)
MARKER = re.compile(r"(<!-- result: *(?P<name>[\w.-]+)/(?P<table>[\w.-]+) *-->\n)(?P<body>.*?)(<!-- /result -->)",
                    re.S)


def repo_root(start: Path | None = None) -> Path | None:
    """The git work tree holding this file (None when installed elsewhere)."""
    here = Path(start or __file__).resolve()
    for p in [here] + list(here.parents):
        if (p / ".git").exists() and (p / "src").is_dir():
            return p
    return None


def results_dir() -> Path:
    if os.environ.get("FLEXJOINT_RESULTS"):
        return Path(os.environ["FLEXJOINT_RESULTS"])
    root = repo_root()
    if root is None:
        raise FileNotFoundError("no repository found for docs/results; set FLEXJOINT_RESULTS")
    return root / "docs" / "results"


def _git(*args) -> str:
    root = repo_root()
    if root is None:
        return ""
    try:
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                              timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def blas_config() -> dict:
    """numpy's BLAS and LAPACK (name, version, architecture): rounding differs between kernels."""
    import numpy as np
    try:
        cfg = np.show_config(mode="dicts")
        deps = cfg.get("Build Dependencies", {})
        out = {k: {f: deps[k].get(f) for f in ("name", "version") if deps.get(k, {}).get(f)}
               for k in ("blas", "lapack") if k in deps}
    except Exception:  # noqa: BLE001 - older numpy without mode="dicts"
        out = {}
    try:
        from threadpoolctl import threadpool_info  # optional
        out["threadpools"] = [{k: d.get(k) for k in ("internal_api", "version", "architecture",
                                                     "num_threads")} for d in threadpool_info()]
    except Exception:  # noqa: BLE001
        pass
    return out


def versions() -> dict:
    import numpy as np
    out = {"python": platform.python_version(), "numpy": np.__version__}
    for mod in ("scipy", "pinocchio", "numba"):
        m = sys.modules.get(mod)
        if m is not None and getattr(m, "__version__", None):
            out[mod] = m.__version__
    return out


def loadavg() -> list | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


# the load when the command started (it imports this module first): "before" is the run's start,
# "after" the moment the result is written
_LOAD_AT_START = loadavg()


def provenance(command, seeds=(), volatile: bool = False, extra: dict | None = None) -> dict:
    """What produced a result: command, commit, CPU, BLAS, versions, seeds (+ date/load if volatile)."""
    if not isinstance(command, str):
        command = " ".join(str(c) for c in command)
    # untracked files count too: a new module the command ran is not in the recorded commit
    status = _git("status", "--porcelain", "--", "src")
    p = {"schema": SCHEMA, "command": command, "commit": _git("rev-parse", "--short=12", "HEAD") or None,
         "src_dirty": bool(status), "cpu": cpu_model(), "cores": os.cpu_count(),
         "blas": blas_config(), "versions": versions(), "seeds": list(seeds)}
    if volatile:
        p["date_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        p["loadavg_before"] = _LOAD_AT_START
    if extra:
        p.update(extra)
    return p


def fmt(x, digits: int = 3) -> str:
    """A number as the tables print it: 3 significant digits, scientific below 1e-3 or above 1e5."""
    if x is None:
        return "–"
    if isinstance(x, str):
        return x
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    x = float(x)
    if x != x:
        return "nan"
    if x == 0:
        return "0"
    if 1e-3 <= abs(x) < 1e5:
        return f"{x:.{digits}g}"
    return f"{x:.{digits - 1}e}"


def md_table(headers, rows) -> str:
    """A Markdown table; cells are formatted with :func:`fmt` unless already strings."""
    out = ["| " + " | ".join(str(h) for h in headers) + " |",
           "|" + "|".join("---" for _ in headers) + "|"]
    for r in rows:
        if len(r) != len(headers):
            raise ValueError(f"row has {len(r)} cells, table has {len(headers)} columns: {r}")
        out.append("| " + " | ".join(fmt(c) for c in r) + " |")
    return "\n".join(out) + "\n"


def _jsonable(x):
    import numpy as np
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and x != x:
        return None
    return x


def write_result(name: str, data: dict, tables: dict, *, command, seeds=(), volatile: bool = False,
                 extra: dict | None = None, root: Path | None = None) -> Path:
    """Write ``<root>/<name>.json`` and ``.md``; returns the JSON path.

    tables: {table_name: markdown} (use :func:`md_table`). data: the raw numbers behind them.
    """
    if not re.fullmatch(r"[\w.-]+", name) or any(not re.fullmatch(r"[\w.-]+", t) for t in tables):
        raise ValueError(f"result and table names must be [A-Za-z0-9_.-]: {name!r} {list(tables)}")
    root = Path(root) if root is not None else results_dir()
    root.mkdir(parents=True, exist_ok=True)
    prov = provenance(command, seeds, volatile, extra)
    if volatile:
        prov["loadavg_after"] = loadavg()
    doc = {"provenance": prov, "data": _jsonable(data),
           "tables": {k: v if v.endswith("\n") else v + "\n" for k, v in tables.items()}}
    path = root / f"{name}.json"
    path.write_text(json.dumps(doc, indent=1, sort_keys=False, allow_nan=False) + "\n")
    head = [f"# {name}", "", f"Written by `{prov['command']}` at commit `{prov['commit']}`"
            + (" (uncommitted src changes)" if prov["src_dirty"] else "")
            + f" on {prov['cpu']} ({prov['cores']} cores); seeds: {prov['seeds'] or '–'}.", ""]
    if volatile:
        head += [f"Date {prov['date_utc']}, load average before {prov['loadavg_before']}, "
                 f"after {prov['loadavg_after']}.", ""]
    body = []
    for t, md in doc["tables"].items():
        body += [f"## {t}", "", md]
    (root / f"{name}.md").write_text("\n".join(head + body))
    return path


def save_figure(fig, path, dpi: int = 80):
    """Lay out, write and close a matplotlib figure; returns its path."""
    import matplotlib.pyplot as plt
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def study_arguments(ap, name: str, seeds: int, seeds_help: str) -> None:
    """The options every reproduction study shares: --seeds, --first-seed, --name, --plots."""
    ap.add_argument("--seeds", type=int, default=seeds, help=seeds_help)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--name", default=name, help="result file name under docs/results")
    ap.add_argument("--plots", default=None, help="figure folder (default: docs/results/<name>/)")


def run_study(name: str, prog: str, argv, data: dict, tables: dict, *, seeds, plots=None, plot_dir=None,
              summary=(), t0: float | None = None) -> Path:
    """The common ending of a reproduction command: figures, the result file, the tables on stdout.

    plots(figdir) -> list of written figure paths (their names go into data["figures"]); the
    command recorded is ``prog`` with the arguments it ran with; summary is ((title, table keys), ...),
    printed in order (keys absent from ``tables`` are skipped). Returns the JSON path.
    """
    figdir = Path(plot_dir) if plot_dir else results_dir() / name
    files = list(plots(figdir)) if plots is not None else []
    data["figures"] = [str(f.name) for f in files]
    cmd = prog + " " + " ".join(argv if argv is not None else sys.argv[1:])
    path = write_result(name, data, tables, command=cmd.strip(), seeds=seeds)
    for title, keys in summary:
        print(f"\n{title}")
        for k in keys:
            if k in tables:
                print(tables[k])
    took = "" if t0 is None else f" in {time.perf_counter() - t0:.0f} s"
    print(f"wrote {path} and {len(files)} figures to {figdir}{took}")
    return path


def load_result(name: str, root: Path | None = None) -> dict:
    root = Path(root) if root is not None else results_dir()
    path = root / f"{name}.json"
    if not path.is_file():
        raise FileNotFoundError(f"result file {path} not found (run the command that writes it)")
    return json.loads(path.read_text())


def render_block(name: str, table: str, root: Path | None = None) -> str:
    doc = load_result(name, root)
    if table not in doc["tables"]:
        raise KeyError(f"{name}.json has no table {table!r} (it has {sorted(doc['tables'])})")
    p = doc["provenance"]
    src = f"<sub>Generated from `docs/results/{name}.json` (`{p['command']}`, commit `{p['commit']}`).</sub>\n"
    return doc["tables"][table] + "\n" + src


def sync_text(text: str, root: Path | None = None) -> tuple[str, list]:
    """Return (text with every result block regenerated, [(name/table, problem)])."""
    problems = []

    def repl(m):
        try:
            return m.group(1) + render_block(m.group("name"), m.group("table"), root) + m.group(5)
        except (FileNotFoundError, KeyError) as e:
            problems.append((f"{m.group('name')}/{m.group('table')}", str(e)))
            return m.group(0)
    return MARKER.sub(repl, text), problems


def documents(root: Path) -> list[Path]:
    return [p for p in [root / "README.md", *sorted((root / "docs").glob("*.md"))] if p.is_file()]


def check(repo: Path | None = None) -> list[str]:
    """Every result block in README/docs that differs from its result file, or cannot be rendered."""
    repo = repo or repo_root()
    out = []
    for doc in documents(repo):
        for m in MARKER.finditer(doc.read_text()):
            ref = f"{m.group('name')}/{m.group('table')}"
            try:
                want = render_block(m.group("name"), m.group("table"), repo / "docs" / "results")
            except (FileNotFoundError, KeyError) as e:
                out.append(f"{doc.relative_to(repo)}: {ref}: {e}")
                continue
            if m.group("body") != want:
                out.append(f"{doc.relative_to(repo)}: block {ref} differs from its result file "
                           f"(run `python -m flexjoint_sim.results sync`)")
    return out


def sync(repo: Path | None = None) -> list[Path]:
    repo = repo or repo_root()
    changed = []
    for doc in documents(repo):
        text = doc.read_text()
        new, problems = sync_text(text, repo / "docs" / "results")
        for n, e in problems:
            print(f"{doc.relative_to(repo)}: {n}: {e}", file=sys.stderr)
        if new != text:
            doc.write_text(new)
            changed.append(doc)
    return changed


# what defines the computation: equal or the runs are not comparable. The rest of the provenance
# names the run (commit, date, load) or its machine (CPU, BLAS, versions), reported beside.
COMPUTATION_KEYS = ("command", "seeds")
ENVIRONMENT_KEYS = ("cpu", "cores", "blas", "versions")


def _first_difference(a, b, path="data"):
    if type(a) is not type(b):
        return f"{path}: {type(a).__name__} vs {type(b).__name__}"
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{path}.{k}: only in {'the second' if k not in a else 'the first'}"
            d = _first_difference(a[k], b[k], f"{path}.{k}")
            if d:
                return d
        return None
    if isinstance(a, list):
        if len(a) != len(b):
            return f"{path}: {len(a)} vs {len(b)} entries"
        for i, (x, y) in enumerate(zip(a, b)):
            d = _first_difference(x, y, f"{path}[{i}]")
            if d:
                return d
        return None
    return None if a == b else f"{path}: {a!r} vs {b!r}"


def same(a: Path, b: Path) -> tuple[list[str], list[str], list[str]]:
    """Compare two result files, or every ``*.json`` of two folders, figure by figure.

    Returns (differences, skipped, environment). The command, the seeds, the data and the tables
    must be equal to the bit. Benchmark files (``volatile``: they record a date) measure time, so
    they are listed in ``skipped`` rather than compared. A different CPU, BLAS or library version
    is listed in ``environment``: on the same machine the figures must still be equal, and across
    machines it says why they may not be.
    """
    a, b = Path(a), Path(b)
    if a.is_dir() != b.is_dir():
        raise ValueError(f"compare a folder with a folder, or a file with a file: {a}, {b}")
    if a.is_dir():
        names = sorted({p.name for p in a.glob("*.json")} | {p.name for p in b.glob("*.json")})
        pairs = [(a / n, b / n) for n in names]
    else:
        pairs = [(a, b)]
    diffs, skipped, env = [], [], []
    for pa, pb in pairs:
        if not pa.is_file() or not pb.is_file():
            diffs.append(f"{pa.name}: missing in {pb.parent if pa.is_file() else pa.parent}")
            continue
        da, db = json.loads(pa.read_text()), json.loads(pb.read_text())
        prov_a, prov_b = da.get("provenance", {}), db.get("provenance", {})
        if "date_utc" in prov_a or "date_utc" in prov_b:
            skipped.append(f"{pa.name}: a benchmark (it measures time)")
            continue
        keep = lambda p, keys: {k: p.get(k) for k in keys}                       # noqa: E731
        d = (_first_difference(keep(prov_a, COMPUTATION_KEYS), keep(prov_b, COMPUTATION_KEYS), "provenance")
             or _first_difference(da.get("data"), db.get("data"), "data")
             or _first_difference(da.get("tables"), db.get("tables"), "tables"))
        if d:
            diffs.append(f"{pa.name}: {d}")
        e = _first_difference(keep(prov_a, ENVIRONMENT_KEYS), keep(prov_b, ENVIRONMENT_KEYS), "provenance")
        if e:
            env.append(f"{pa.name}: {e}")
    return diffs, skipped, env


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m flexjoint_sim.results",
                                 description="Regenerate (sync) or verify (check) the result tables "
                                             "embedded in README.md and docs/*.md; or compare two runs "
                                             "(same A B: every figure equal, the commit and date aside).")
    ap.add_argument("action", choices=("sync", "check", "same"))
    ap.add_argument("paths", nargs="*", metavar="PATH", help="same: two result files or two result folders")
    a = ap.parse_args(argv)
    if a.action == "same":
        if len(a.paths) != 2:
            ap.error("same takes two paths: A B")
        try:
            diffs, skipped, env = same(*a.paths)
        except ValueError as e:
            ap.error(str(e))
        for s in skipped:
            print(f"skipped {s}")
        for e in env:
            print(f"environment {e}")
        for d in diffs:
            print(f"differs {d}")
        print(f"{'identical' if not diffs else f'{len(diffs)} file(s) differ'}"
              f" ({len(skipped)} benchmark file(s) not compared)")
        return 1 if diffs else 0
    if a.paths:
        ap.error(f"{a.action} takes no paths")
    if a.action == "sync":
        for p in sync():
            print(f"updated {p}")
        return 0
    bad = check()
    for b in bad:
        print(b)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
