"""Issue 21 on a local Ray instance (ray.init(num_cpus=2), its own temp dir): a 4-bag `replay batch`
and a 4-seed twin ILC sweep give exactly what the serial runs give."""
import os
import shutil
import sys
import tempfile

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "estimation"))

ray = pytest.importorskip("ray", reason="the optional Ray engine is not installed (pip install ray)")


@pytest.fixture(scope="module")
def local_ray():
    from flexjoint_sim.tasks import ray_runtime_env
    tmp = tempfile.mkdtemp(prefix="ray_fj_", dir="/tmp")     # short: Ray's socket paths have a length limit
    env = {"RAY_AUTH_MODE": "disabled",                     # a private local instance, no token file
           "RAY_raylet_start_wait_time_s": "180"}           # a loaded 2-core machine starts the raylet slowly
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, _temp_dir=tmp,
             runtime_env=ray_runtime_env())
    yield ray
    ray.shutdown()
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    shutil.rmtree(tmp, ignore_errors=True)


def test_four_bags_on_ray_equal_serial(local_ray, tmp_path):
    from _est_synth import chirp, simulate_linear_joint
    from _foreign_bag import write_foreign_bag

    from flexjoint_estimation import fleet
    bags = []
    for i in range(4):
        _, u = chirp(T_s=0.06 + 0.01 * i)
        bags.append(write_foreign_bag(tmp_path / "fleet" / f"bag{i}", simulate_linear_joint(u, seed=i),
                                      storage="mcap" if i % 2 else "sqlite3"))
    rows_r, meta_r = fleet.run_batch(bags, ray="local", progress=False, out_root=tmp_path / "ray")
    rows_s, meta_s = fleet.run_batch(bags, workers=1, progress=False, out_root=tmp_path / "serial")
    assert meta_r["backend"].startswith("Ray") and meta_r["ok"] == meta_s["ok"] == 4
    drop = ("wall_s",)
    assert [{k: v for k, v in r.items() if k not in drop} for r in rows_r] == \
        [{k: v for k, v in r.items() if k not in drop} for r in rows_s]
    assert len({r["rms_load_encoder_rad"] for r in rows_r}) == 4          # four different records
    for b in bags:
        name = b.name + "_estimates"
        assert (tmp_path / "ray" / (name + ".csv")).read_bytes() == (tmp_path / "serial" / (name + ".csv")).read_bytes()
        (mr,), (ms,) = (tmp_path / "ray" / name).glob("*.mcap"), (tmp_path / "serial" / name).glob("*.mcap")
        assert mr.read_bytes() == ms.read_bytes()


def test_four_seed_sweep_on_ray_equals_serial(local_ray):
    from flexjoint_ilc.sweep import run_sweep, sweep_jobs
    jobs = sweep_jobs(seeds=[0, 1, 2, 3], iterations=2)
    on_ray = run_sweep(jobs, ray="local", verbose=False)
    serial = run_sweep(jobs, workers=1, verbose=False)
    assert on_ray == serial                                                  # every metric, exactly
    assert [r["seed"] for r in on_ray] == [0, 1, 2, 3] and all(len(r["metrics"]) == 2 for r in on_ray)
    est = [r["metrics"][0]["rms_estimator"] for r in on_ray]
    assert len(set(est)) == 4                   # the seeds differ (the IMU noise), so a mix-up would show
