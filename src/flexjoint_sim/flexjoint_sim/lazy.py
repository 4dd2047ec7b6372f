"""A module imported on first attribute use: scipy.signal and python-control cost ~1 s of import
(python-control pulls matplotlib.pyplot), which every CLI's --help and every node start paid
although only some code paths call them (issue 19: CLI start <= 0.6 s)."""
from __future__ import annotations

import importlib


class LazyModule:
    """``signal = LazyModule("scipy.signal")``; ``signal.lfilter`` imports scipy.signal then."""

    def __init__(self, name: str):
        self.__dict__["_name"] = name

    def __getattr__(self, attr):
        mod = importlib.import_module(self.__dict__["_name"])
        return getattr(mod, attr)

    def __repr__(self) -> str:
        return f"<lazy module {self.__dict__['_name']!r}>"
