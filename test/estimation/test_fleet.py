"""replay batch (flexjoint_estimation.fleet, issue 21): 200 generated bags (MCAP and sqlite3, 5 corrupt
in five different ways) through the local process pool give the same outputs, byte for byte, as
200 serial `replay offline` runs; every corrupt bag is a row with its reason; a rerun is idempotent.

Writing a rosbag2 bag costs ~0.3 s of fixed overhead here, so the 195 good bags are copies of 20
distinct recordings (different noise seeds and lengths, 10 MCAP / 10 sqlite3, half of them under a
robot namespace), laid out so that neighbouring bags always come from different recordings: a
batch that wrote one bag's estimates under another's name would differ from the serial run.
"""
import csv
import json
import os
import shutil
import sys

import numpy as np
import pytest
from _est_synth import chirp, simulate_linear_joint
from _foreign_bag import write_foreign_bag

from flexjoint_estimation import fleet, replay
from flexjoint_estimation.bagreplay import read_estimates_bag

N_SOURCES, N_BAGS = 20, 200
CORRUPT = {   # name -> (how it is broken, a part of the reason the batch must give)
    "no_metadata": ("metadata.yaml deleted", "metadata"),
    "bad_yaml": ("metadata.yaml not YAML", "YAML"),
    "truncated_mcap": ("MCAP cut in half", "magic"),
    "garbage_db3": ("sqlite3 file overwritten with random bytes", "not a database"),
    "wrong_joint": ("joint_states of another joint only", "nothing was estimated"),
}


def _source(i):
    _, u = chirp(T_s=0.05 + 0.002 * i)
    return simulate_linear_joint(u, seed=100 + i)


@pytest.fixture(scope="module")
def fleet_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("fleet")
    src = root / "_sources"
    sources = []
    for i in range(N_SOURCES):
        storage = "mcap" if i % 2 else "sqlite3"
        sources.append(write_foreign_bag(src / f"s{i:02d}", _source(i), storage=storage,
                                         ns=f"robot_{i % 7}" if i % 4 < 2 else ""))
    bags = root / "bags"
    good = []
    for k in range(N_BAGS - len(CORRUPT)):
        dst = bags / f"cell_{k % 5}" / f"cycle_{k:03d}"
        shutil.copytree(sources[k % N_SOURCES], dst)
        good.append(dst)
    bad = bags / "broken"
    shutil.copytree(sources[1], bad / "no_metadata")
    (bad / "no_metadata" / "metadata.yaml").unlink()
    shutil.copytree(sources[1], bad / "bad_yaml")
    (bad / "bad_yaml" / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    shutil.copytree(sources[3], bad / "truncated_mcap")
    (m,) = (bad / "truncated_mcap").glob("*.mcap")
    os.truncate(m, m.stat().st_size // 2)
    shutil.copytree(sources[0], bad / "garbage_db3")
    (d,) = (bad / "garbage_db3").glob("*.db3")
    d.write_bytes(np.random.default_rng(0).bytes(20000))
    write_foreign_bag(bad / "wrong_joint", _source(5), storage="mcap", joint="elbow")
    shutil.rmtree(src)                # not part of the fleet
    return root, bags, good


def _rows(path):
    with open(path, newline="") as f:
        return {r["bag"]: r for r in csv.DictReader(f)}


def test_batch_of_200_bags_equals_200_serial_replays(fleet_dir, capsys):
    root, bags, good = fleet_dir
    out_b, out_s = root / "out_batch", root / "out_serial"
    summary = root / "summary" / "batch.csv"
    rc = replay.main(["batch", "--from-dir", str(bags), "--workers", "2", "--out-root", str(out_b),
                      "--summary", str(summary)])
    err = capsys.readouterr()
    assert rc == 2, err.err                        # bags failed -> non-zero without --allow-failures
    rows = _rows(summary)
    assert len(rows) == N_BAGS
    failed = {os.path.basename(b): r for b, r in rows.items() if r["status"] != "ok"}
    assert set(failed) == set(CORRUPT), failed.keys()
    for name, (_how, why) in CORRUPT.items():
        assert failed[name]["status"] == "failed" and why in failed[name]["reason"], (name, failed[name]["reason"])
        assert name in err.err and name in err.out               # stderr list + the progress line
    assert "200/200 bags, 5 failed" in err.out
    md = summary.with_suffix(".md").read_text()
    assert "195 ok" in md and "5 failed" in md and all(n in md for n in CORRUPT)

    # the same 200 bags through `replay offline`, one at a time, into a second output tree
    base = bags
    for b in sorted(good) + sorted((bags / "broken").iterdir()):
        rel = b.relative_to(base)
        o = out_s / rel.parent / (rel.name + "_estimates")
        rc1 = replay.main(["offline", str(b), "--out", str(o)])
        assert (rc1 == 0) == (b in good), (b, rc1)
    capsys.readouterr()
    n_same = 0
    for b in good:
        rel = b.relative_to(base)
        ob, os_ = out_b / rel.parent / (rel.name + "_estimates"), out_s / rel.parent / (rel.name + "_estimates")
        assert ob.with_suffix(".csv").read_bytes() == os_.with_suffix(".csv").read_bytes(), b
        (mb,), (ms,) = ob.glob("*.mcap"), os_.glob("*.mcap")
        assert mb.read_bytes() == ms.read_bytes(), b
        qb = json.loads(ob.with_name(ob.name + ".summary.json").read_text())
        qs = json.loads(os_.with_name(os_.name + ".summary.json").read_text())
        keep = ("joint_states_samples", "estimates", "coverage", "gaps", "engine", "events", "health")
        assert {k: qb[k] for k in keep} == {k: qs[k] for k in keep}, b
        r = rows[str(b)]
        assert r["status"] == "ok" and int(r["estimates"]) == qs["estimates"] > 0
        n_same += 1
    assert n_same == N_BAGS - len(CORRUPT)
    for b in good[:3]:                     # and as arrays, read back from the output bags
        rel = b.relative_to(base)
        a1 = read_estimates_bag(out_b / rel.parent / (rel.name + "_estimates"))
        a2 = read_estimates_bag(out_s / rel.parent / (rel.name + "_estimates"))
        assert all(np.array_equal(a1[k], a2[k], equal_nan=True) for k in a1) and len(a1["t_ns"]) > 0
    # neighbours differ (the layout can catch a mix-up), and the robot namespace was detected
    assert rows[str(good[0])]["rms_load_encoder_rad"] != rows[str(good[1])]["rms_load_encoder_rad"]
    assert rows[str(good[0])]["robot"] == "robot_0" and rows[str(good[2])]["robot"] == "cell_2"

    # rerun: every good bag is current and skipped, the corrupt ones are reported again
    rc = replay.main(["batch", "--from-dir", str(bags), "--workers", "2", "--out-root", str(out_b),
                      "--summary", str(summary), "-q", "--allow-failures"])
    assert rc == 0
    rows2 = _rows(summary)
    assert sum(r["status"] == "skipped" for r in rows2.values()) == N_BAGS - len(CORRUPT)
    assert sum(r["status"] == "failed" for r in rows2.values()) == len(CORRUPT)
    # a changed bag is replayed again, the others stay current
    (f,) = [p for p in good[7].iterdir() if p.suffix in (".mcap", ".db3")]
    os.utime(f, ns=(f.stat().st_atime_ns, f.stat().st_mtime_ns + 10**9))
    rows3, meta = fleet.run_batch([good[6], good[7]], workers=1, progress=False, out_root=out_b)
    assert [r["status"] for r in rows3] == ["skipped", "ok"] and meta["ok"] == 1
    assert (out_b / good[7].relative_to(base).parent / (good[7].name + "_estimates.csv")).read_bytes() == \
        (out_s / good[7].relative_to(base).parent / (good[7].name + "_estimates.csv")).read_bytes()
    capsys.readouterr()


def test_batch_refuses_bad_arguments_and_foreign_outputs(tmp_path, capsys):
    bag = write_foreign_bag(tmp_path / "b", _source(0), storage="mcap")
    assert replay.main(["batch"]) == 1 and "no bags given" in capsys.readouterr().err
    assert replay.main(["batch", "--from-dir", str(tmp_path / "nope")]) == 1
    assert "not a directory" in capsys.readouterr().err
    assert replay.main(["batch", str(bag), "-p", "no_such_parameter:=1"]) == 1
    capsys.readouterr()
    (tmp_path / "b_estimates").mkdir()                       # someone else's folder: not overwritten
    assert replay.main(["batch", str(bag), "--workers", "1", "-q"]) == 2
    assert "was not written by replay" in capsys.readouterr().err
    assert (tmp_path / "b_estimates").is_dir() and not any((tmp_path / "b_estimates").iterdir())


def test_ray_asked_for_but_missing_says_how_to_install(tmp_path, monkeypatch, capsys):
    bag = write_foreign_bag(tmp_path / "b", _source(0), storage="mcap")
    monkeypatch.setitem(sys.modules, "ray", None)            # import ray -> ImportError
    assert replay.main(["batch", str(bag), "--ray"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install" in err[0] and "ray==" in err[0]
    assert not (tmp_path / "b_estimates").exists()           # refused before any work
    from flexjoint_ilc import sweep
    assert sweep.main(["--seeds", "0", "--iterations", "1", "--ray", "auto", "--out", str(tmp_path / "s")]) == 1
    assert "pip install" in capsys.readouterr().err


def _boom(x):
    if x == 3:
        raise ValueError("bad item 3")
    return x * x


def _die(x):
    if x == 1:
        os._exit(7)
    return x


def test_tasks_report_exceptions_and_dead_workers():
    from flexjoint_sim.tasks import run_tasks
    for workers in (1, 2):
        got = {i: (ok, v) for i, ok, v in run_tasks(_boom, range(6), workers=workers)}
        assert got[3][0] is False and "ValueError: bad item 3" in got[3][1]
        assert {i: v for i, (ok, v) in got.items() if ok} == {0: 0, 1: 1, 2: 4, 4: 16, 5: 25}
    got = {i: (ok, v) for i, ok, v in run_tasks(_die, range(3), workers=2)}
    assert got[1][0] is False and "worker process died" in got[1][1]


def _blas_threads(_):
    from threadpoolctl import threadpool_info
    return sorted({p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"})


def test_pool_tasks_run_on_one_blas_thread():
    """Two pool workers with a BLAS pool each of os.cpu_count() threads oversubscribed the cores
    (bench_fleet: 1.15x instead of 1.9x on 2 cores); every task, serial or pooled, runs on one."""
    pytest.importorskip("threadpoolctl")
    from flexjoint_sim.tasks import run_tasks
    before = _blas_threads(None)
    for workers in (1, 2):
        got = {i: v for i, ok, v in run_tasks(_blas_threads, range(4), workers=workers) if ok}
        assert got == {i: [1] for i in range(4)}, (workers, got)
    assert _blas_threads(None) == before                 # the serial path gives the caller's pool back
