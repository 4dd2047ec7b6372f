"""Independent tasks on a local process pool (default) or on Ray (optional), results streamed back.

One interface for every fan-out of the project (``replay batch`` over a fleet's bags, the ILC
campaign sweeps over seeds and settings): ``run_tasks(fn, items, workers, ray)`` yields
``(index, ok, value)`` as tasks finish, in completion order; ``ok`` False means ``value`` is the
reason the task failed (its exception, or the worker that died). We schedule nothing ourselves:
``concurrent.futures.ProcessPoolExecutor`` locally, Ray's tasks on a cluster.

Ray is an optional dependency: asking for it without it installed raises :class:`RayUnavailable`
with the one line that installs it. ``fn`` must be a module-level function of an installed
package (the workers import it); on a Ray cluster the nodes need the same flexjoint code, which
:func:`ray_runtime_env` ships as ``py_modules`` when the driver runs from a source tree.
"""
from __future__ import annotations

import os
import sys
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

RAY_INSTALL = "pip install 'ray==2.60.0'   (the optional Ray engine; see requirements.txt)"
PACKAGES = ("flexjoint_sim", "flexjoint_estimation", "flexjoint_control", "flexjoint_ilc")


class RayUnavailable(RuntimeError):
    """--ray was asked for but Ray cannot be imported."""


def import_ray():
    try:
        import ray
    except ImportError as e:
        raise RayUnavailable(f"--ray needs the optional Ray package ({e}); install it with: {RAY_INSTALL}") from None
    return ray


def _call(fn, item):
    """Run one task; an exception comes back as its reason (the batch goes on)."""
    try:
        return True, fn(item)
    except Exception as e:                  # a task's failure is data: the batch goes on
        tb = traceback.extract_tb(e.__traceback__)
        where = f" (at {os.path.basename(tb[-1].filename)}:{tb[-1].lineno})" if tb else ""
        return False, " ".join(f"{type(e).__name__}: {e}{where}".split())      # one line: a table cell


def _package_dirs() -> list:
    """Directories of the flexjoint packages this driver imports (to ship to Ray workers)."""
    out = []
    for name in PACKAGES:
        mod = sys.modules.get(name)
        if mod is None:
            try:
                mod = __import__(name)
            except ImportError:
                continue
        f = getattr(mod, "__file__", None)
        if f:
            out.append(os.path.dirname(os.path.realpath(f)))
    return out


def ray_runtime_env(address: str | None = None) -> dict:
    """Ray runtime_env that lets the workers import flexjoint: on a local instance the driver's
    package roots on PYTHONPATH (no upload); on a cluster the packages shipped as py_modules."""
    dirs = _package_dirs()
    if address in (None, "", "local"):
        roots = [os.path.dirname(d) for d in dirs]
        old = os.environ.get("PYTHONPATH", "")
        return {"env_vars": {"PYTHONPATH": os.pathsep.join(dict.fromkeys(roots + ([old] if old else [])))}}
    return {"py_modules": dirs}


def ray_connect(address: str | None, num_cpus: int | None = None, temp_dir: str | None = None):
    """ray, initialised: an already running ``ray.init`` is reused; address None or 'local' starts
    a local instance (num_cpus, no dashboard); 'auto' or 'ray://host:10001' joins a cluster."""
    ray = import_ray()
    if ray.is_initialized():
        return ray
    kw = dict(runtime_env=ray_runtime_env(address), include_dashboard=False, log_to_driver=False)
    if address in (None, "", "local"):
        kw.update(num_cpus=num_cpus)
        if temp_dir:
            kw["_temp_dir"] = temp_dir
    else:
        kw["address"] = address
    ray.init(**kw)
    return ray


def _one_blas_thread():
    """Each task on one BLAS thread, as Ray's workers run (OMP_NUM_THREADS=1).

    OpenBLAS starts one thread per core in every process: two pool workers then ran four threads
    on two cores and the pool gained 1.15x over one process instead of 1.9x (bench_fleet); our
    matrices are 4x4 to 12x12, where a second BLAS thread buys nothing (1 process: 11.8 bags/s
    with two threads, 11.9 with one). One thread also makes every backend compute the same sums."""
    global _LIMITS
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:                                 # requirements.txt installs it; degrade to slower
        return None
    _LIMITS = threadpool_limits(limits=1, user_api="blas")
    return _LIMITS


_LIMITS = None


def _run_local(fn, items, workers):
    if workers <= 1:
        limits = _one_blas_thread()
        try:
            for i, it in enumerate(items):
                ok, v = _call(fn, it)
                yield i, ok, v
        finally:
            if limits is not None:
                limits.restore_original_limits()
        return
    with ProcessPoolExecutor(workers, initializer=_one_blas_thread) as ex:
        pending = {ex.submit(_call, fn, it): i for i, it in enumerate(items)}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                i = pending.pop(f)
                try:
                    ok, v = f.result()
                except BrokenProcessPool as e:
                    ok, v = False, f"worker process died ({e}); the task's process was killed or crashed"
                yield i, ok, v


def _run_ray(fn, items, address, num_cpus, max_in_flight=None):
    ray = ray_connect(address, num_cpus)
    remote = ray.remote(num_cpus=1, max_retries=0)(_call)
    cap = max_in_flight or max(4, 4 * int(ray.cluster_resources().get("CPU", 1)))
    todo = list(enumerate(items))[::-1]
    pending = {}
    while todo or pending:
        while todo and len(pending) < cap:             # bounded: thousands of bags stream through
            i, it = todo.pop()
            pending[remote.remote(fn, it)] = i
        done, _ = ray.wait(list(pending), num_returns=1)
        for ref in done:
            i = pending.pop(ref)
            try:
                ok, v = ray.get(ref)
            except Exception as e:                      # worker crash, node lost, ...
                ok, v = False, f"Ray task failed: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
            yield i, ok, v


def run_tasks(fn, items, workers: int = 1, ray: str | bool | None = None, num_cpus: int | None = None):
    """Yield (index, ok, result-or-reason) for fn(item) over items, as the tasks finish.

    workers: local processes (1 = in this process, serially). ray: None/False = local pool;
    True or 'local' = a local Ray instance with num_cpus (default: all); 'auto' or an address =
    that Ray cluster. Results are the same whichever backend runs them (each task is independent
    and deterministic); only their arrival order differs."""
    items = list(items)
    if ray in (None, False):
        return _run_local(fn, items, int(workers))
    address = None if ray is True or ray == "local" else ray
    import_ray()                                         # fail here, before any work, if missing
    return _run_ray(fn, items, address, num_cpus)


def default_workers() -> int:
    return os.cpu_count() or 1
