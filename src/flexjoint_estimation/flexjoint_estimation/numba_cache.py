"""Where numba keeps the compiled kernels of this package (batch, smoother, ee.model)."""
from __future__ import annotations

import os
from pathlib import Path


def numba_cache_dir() -> Path:
    """$NUMBA_CACHE_DIR when set, else the user's cache ($XDG_CACHE_HOME or ~/.cache)/flexjoint/numba --
    never beside the sources, which a colcon --symlink-install leaves in the source tree."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "flexjoint" / "numba"


def njit_cached():
    """numba.njit(cache=True, nogil=True) with the cache in numba_cache_dir(); ImportError without numba."""
    import numba
    if not numba.config.CACHE_DIR:        # read by njit(cache=True) at decoration time
        numba.config.CACHE_DIR = str(numba_cache_dir())
    return numba.njit(cache=True, nogil=True)
