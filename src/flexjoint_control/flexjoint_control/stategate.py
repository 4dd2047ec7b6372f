"""Which state samples a real-time controller answers, and at what rate they come (ROS-free).

Stamps are integer nanoseconds (header stamps). A controller answers each fresh state once:
  * a repeated stamp is a duplicate (answering it again would step the PI integrator twice);
  * a stamp older than the newest answered one is stale (a queue or a late copy) and dropped,
    unless it lies more than ``restart_ns`` back: then the source restarted and the gate follows;
  * the rate: a lost cycle, or a state the controller dropped because a newer one came in (input
    depth 1), only lengthens an interval. So the driver is slower than Ts only if not one interval
    of the last ``window`` is near Ts (the shortest one is > (1 + tolerance) Ts: then the
    controller does run at that slower rate), and faster if the median is < (1 - tolerance) Ts
    (issue 12 §3: a driver at 250 Hz is refused, 2 % lost cycles are not).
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
        Intervals kept, and needed before the rate is judged too fast (too slow: a full window).
    """

    def __init__(self, Ts_ns: int, tolerance: float = 0.2, restart_ns: int = 500_000_000,
                 window: int = 32, min_intervals: int = 8):
        self.Ts_ns = int(Ts_ns)
        self.tolerance = float(tolerance)
        self.restart_ns = int(restart_ns)
        self.min_intervals = int(min_intervals)
        self._dt: deque[int] = deque(maxlen=int(window))
        self.last_ns: int | None = None
        self._median: int | None = None       # cached: one sort per fresh state, not per query
        self._shortest: int | None = None

    def reset(self) -> None:
        self._dt.clear()
        self.last_ns = None
        self._median = self._shortest = None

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
        if len(dt) >= self.min_intervals:
            srt = sorted(dt)
            self._shortest, self._median = srt[0], srt[len(srt) // 2]
        return FRESH

    @property
    def period_ns(self) -> int | None:
        """The driver's period as seen: the shortest recent interval (None until min_intervals)."""
        return self._shortest

    def rate_ok(self) -> bool | None:
        """None until judged; False for a driver faster (median) or slower (shortest interval of
        a full window) than Ts_ns by more than ``tolerance``."""
        if self._median is None:
            return None
        tol = self.tolerance * self.Ts_ns
        if self._median < self.Ts_ns - tol:
            return False
        if len(self._dt) == self._dt.maxlen and self._shortest > self.Ts_ns + tol:
            return False
        return True
