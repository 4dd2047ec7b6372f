"""precompile: compile (or load) the numba kernels into the cache; `make build` runs it.

The first `replay offline` and the first ee_estimator_node start after an install then load
machine code instead of compiling it (the end-effector kernels take the longest). The cache is
keyed by the kernels' source files, so an edit recompiles at the next build, and this runs under
the install's import path, the one the nodes use. Without numba (an optional extra) this does
nothing.
"""
from __future__ import annotations

import sys
import time


def main(argv=None) -> int:
    from . import batch
    if not batch.HAVE_NUMBA:
        print("precompile: numba is not installed; the replay uses the per-sample path", file=sys.stderr)
        return 0
    took = batch.ensure_compiled()         # announces a compile itself
    if took <= 2.0:
        print(f"numba replay kernels: in the cache ({batch.numba.config.CACHE_DIR}), loaded in {took:.1f} s",
              flush=True)
    print("numba end-effector kernels (ee_estimator_node): compiling, or loading from the cache ...", flush=True)
    t = time.perf_counter()
    from .ee.stream import StreamSettings, warm_up
    warm_up(StreamSettings())
    print(f"numba end-effector kernels ready in {time.perf_counter() - t:.1f} s", flush=True)
    t = time.perf_counter()
    from .arm.live import warm_up as arm_warm_up
    arm_warm_up()
    print(f"numba arm kernels (ArmEstimator live steps, offline stage B) ready in {time.perf_counter() - t:.1f} s",
          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
