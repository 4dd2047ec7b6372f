"""Which state samples a real-time controller answers, and at what rate they come (ROS-free).

Stamps are integer nanoseconds (header stamps). A controller answers each fresh state once:
  * a repeated stamp is a duplicate (answering it again would step the PI integrator twice);
  * a stamp older than the newest answered one is stale (a queue or a late copy) and dropped,
    unless it lies more than ``restart_ns`` back: then the source restarted and the gate follows;
  * the sample period is the median of the last intervals between fresh states, so a lost cycle
    does not count as a rate change, while a driver at another rate does (issue 12 §3).
"""
from __future__ import annotations

from collections import deque

FRESH, DUPLICATE, STALE, RESTART = "fresh", "duplicate", "stale", "restart"


class StateGate:
    """Parameters
    ----------
    Ts_ns : int
        The controller's own period (ns).
    tolerance : float
        Relative deviation of the measured period from Ts_ns that counts as another rate.
    restart_ns : int
        A stamp this far behind the newest one is a restart of the source, not a stale copy.
    window, min_intervals : int
        Intervals kept for the median, and needed before the rate is judged.
    """

    def __init__(self, Ts_ns: int, tolerance: float = 0.2, restart_ns: int = 500_000_000,
                 window: int = 16, min_intervals: int = 4):
        self.Ts_ns = int(Ts_ns)
        self.tolerance = float(tolerance)
        self.restart_ns = int(restart_ns)
        self.min_intervals = int(min_intervals)
        self._dt: deque[int] = deque(maxlen=int(window))
        self.last_ns: int | None = None
        self._median: int | None = None       # cached: one sort per fresh state, not per query

    def reset(self) -> None:
        self._dt.clear()
        self.last_ns = None
        self._median = None

    def admit(self, t_ns: int) -> str:
        """Classify one state stamp; FRESH and RESTART are to be answered, the others dropped."""
        last = self.last_ns
        if last is None:
            self.last_ns = t_ns
            return FRESH
        if t_ns == last:
            return DUPLICATE
        if t_ns < last:
            if last - t_ns > self.restart_ns:
                self.reset()
                self.last_ns = t_ns
                return RESTART
            return STALE
        dt = self._dt
        dt.append(t_ns - last)
        self.last_ns = t_ns
        self._median = sorted(dt)[len(dt) // 2] if len(dt) >= self.min_intervals else None
        return FRESH

    @property
    def period_ns(self) -> int | None:
        """Median interval of the recent fresh states (None until min_intervals were seen)."""
        return self._median

    def rate_ok(self) -> bool | None:
        """True/False once the period is known: within ``tolerance`` of Ts_ns or not."""
        p = self.period_ns
        if p is None:
            return None
        return abs(p - self.Ts_ns) <= self.tolerance * self.Ts_ns
