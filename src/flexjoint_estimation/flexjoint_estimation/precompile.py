"""precompile: compile (or load) the offline-replay numba kernels into the cache; `make build` runs it.

The first `replay offline` after an install then loads machine code instead of compiling it
(~8 s on a small machine). The cache is keyed by the kernels' source files, so an edit
recompiles at the next build. Without numba (an optional extra) this does nothing.
"""
from __future__ import annotations

import sys


def main(argv=None) -> int:
    from . import batch
    if not batch.HAVE_NUMBA:
        print("precompile: numba is not installed; the replay uses the per-sample path", file=sys.stderr)
        return 0
    took = batch.ensure_compiled()         # announces a compile itself
    if took <= 2.0:
        print(f"numba replay kernels: in the cache ({batch.numba.config.CACHE_DIR}), loaded in {took:.1f} s",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
