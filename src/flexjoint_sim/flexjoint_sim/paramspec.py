"""Node parameter schemas: name, default, description, range, read-only, checked values (ROS-free).

One ``Spec`` per parameter drives the ROS declaration (descriptor with FloatingPointRange /
IntegerRange and read_only, see ``rosutil.Parameters``), the start-up check and the check of every
run-time change, as ros2_controllers' generate_parameter_library schemas do (STYLE.md §2). A value
that fails its spec raises ``ConfigError`` with one line naming the parameter.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable


class ConfigError(ValueError):
    """A configuration value that cannot be used (start-up: exit code 2; run time: refused)."""


@dataclass(frozen=True)
class Spec:
    """One parameter.

    ``lo``/``hi`` bound a number (or every element of a number array), inclusive unless
    ``lo_open``/``hi_open``; numbers must be finite unless ``allow_inf``. ``choices`` restrict a
    string. ``check`` is an extra per-value test returning an error text or ''. ``read_only``:
    the value is used only at start-up, so a run-time change is refused rather than ignored.
    """

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()
    read_only: bool = False
    length: int | None = None            # arrays: required number of elements
    check: Callable[[Any], str] | None = field(default=None, compare=False)

    @property
    def kind(self) -> type:
        d = self.default
        if isinstance(d, (list, tuple)):
            return list
        return type(d)

    def doc_range(self) -> str:
        """The range as a short text for descriptions and docs ('' if none)."""
        if self.choices:
            return " | ".join(map(str, self.choices))
        if self.lo is None and self.hi is None:
            return ""
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return ("(" if self.lo_open else "[") + f"{lo}, {hi}" + (")" if self.hi_open else "]")

    def _number(self, v, where: str) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"{where} must be a number, got {v!r}")
        x = float(v)
        if math.isnan(x) or math.isinf(x):
            raise ConfigError(f"{where} must be finite, got {v!r}")
        if self.lo is not None and (x < self.lo or (self.lo_open and x == self.lo)):
            raise ConfigError(f"{where} = {v!r} is outside {self.doc_range()}")
        if self.hi is not None and (x > self.hi or (self.hi_open and x == self.hi)):
            raise ConfigError(f"{where} = {v!r} is outside {self.doc_range()}")
        return x

    def validate(self, value):
        """The value normalised (float for doubles, list for arrays) or ConfigError."""
        d = self.default
        if isinstance(d, bool):
            if not isinstance(value, bool):
                raise ConfigError(f"{self.name} must be true or false, got {value!r}")
        elif isinstance(d, int):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{self.name} must be an integer, got {value!r}")
            self._number(value, self.name)
        elif isinstance(d, float):
            value = self._number(value, self.name)
        elif isinstance(d, str):
            if not isinstance(value, str):
                raise ConfigError(f"{self.name} must be a string, got {value!r}")
            if self.choices and value not in self.choices:
                raise ConfigError(f"{self.name} must be one of {list(self.choices)}, got {value!r}")
        elif isinstance(d, (list, tuple)):
            value = list(value)
            if self.length is not None and len(value) != self.length:
                raise ConfigError(f"{self.name} needs {self.length} entries, got {len(value)}")
            if d and isinstance(d[0], str):
                if not all(isinstance(x, str) for x in value):
                    raise ConfigError(f"{self.name} must be a list of strings, got {value!r}")
            else:
                value = [self._number(x, f"{self.name}[{i}]") for i, x in enumerate(value)]
        if self.check is not None:
            err = self.check(value)
            if err:
                raise ConfigError(f"{self.name}: {err}")
        return value
