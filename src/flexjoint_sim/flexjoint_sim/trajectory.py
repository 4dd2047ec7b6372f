"""Fourth-order (snap-limited) rest-to-rest trajectories and schedules.

Method: Lambrechts, Boerlage and Steinbuch, "Trajectory planning and feedforward design for
electromechanical motion systems", Control Engineering Practice 13(2), 2005 (seed ref. [55],
used in seed Sections 5.5.2 and 8.4).  Defaults: ``../shared/spec/06-ilc.md`` §8.2 (ILC
trajectory, Fig. 8.3) and ``../shared/spec/02-single-joint-estimation.md`` §8.3.2 (KKF tracking).

A move is the symmetric snap pattern (durations td, tj, ta, tv)
    +s td, 0 tj, -s td, 0 ta, -s td, 0 tj, +s td, 0 tv, then the same 7 phases negated,
so that  J = s td,  A = J (td + tj),  V = A (2td + tj + ta),  D = V (4td + 2tj + ta + tv),
and the move lasts 8 td + 4 tj + 2 ta + tv.  Each duration is computed as the largest one that
violates no bound (so some limits may stay unreached), rounded up to an integer number of
samples, after which the snap is scaled down so every bound still holds; the last scaling makes
the distance exact.  Samples come from exact integration of the piecewise-constant snap
(spec02 §8.3.2 update formulas).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "MoveTiming",
    "Trajectory",
    "TrajectoryBuilder",
    "move_timing",
    "fourth_order_move",
    "ilc_default_trajectory",
    "kkf_tracking_trajectory",
]

_EPS = 1e-9  # tolerance (in samples) when rounding durations up


def _ceil_to(t: float, Ts: float) -> int:
    """Number of samples of a duration t rounded up (with a tiny tolerance for float noise)."""
    if t <= 0.0:
        return 0
    return int(math.ceil(t / Ts - _EPS))


@dataclass(frozen=True)
class MoveTiming:
    """Phase durations (integer samples) and the scaled snap of one rest-to-rest move."""

    n_d: int
    n_j: int
    n_a: int
    n_v: int
    snap: float  # signed
    Ts: float

    @property
    def td(self) -> float:
        return self.n_d * self.Ts

    @property
    def tj(self) -> float:
        return self.n_j * self.Ts

    @property
    def ta(self) -> float:
        return self.n_a * self.Ts

    @property
    def tv(self) -> float:
        return self.n_v * self.Ts

    @property
    def n_total(self) -> int:
        return 8 * self.n_d + 4 * self.n_j + 2 * self.n_a + self.n_v

    @property
    def duration(self) -> float:
        return self.n_total * self.Ts

    @property
    def peaks(self) -> tuple[float, float, float, float]:
        """(V, A, J, S) magnitudes reached."""
        s, td, tj, ta = abs(self.snap), self.td, self.tj, self.ta
        J = s * td
        A = J * (td + tj)
        V = A * (2 * td + tj + ta)
        return V, A, J, s

    def snap_sequence(self) -> np.ndarray:
        """Per-sample snap (length n_total)."""
        s = self.snap
        nd, nj, na, nv = self.n_d, self.n_j, self.n_a, self.n_v
        half = [(s, nd), (0.0, nj), (-s, nd), (0.0, na), (-s, nd), (0.0, nj), (s, nd)]
        seq = half + [(0.0, nv)] + [(-a, n) for a, n in half]
        return np.concatenate([np.full(n, a) for a, n in seq]) if self.n_total else np.zeros(0)


def _dist(s, td, tj, ta, tv):
    return s * td * (td + tj) * (2 * td + tj + ta) * (4 * td + 2 * tj + ta + tv)


def _vel(s, td, tj, ta):
    return s * td * (td + tj) * (2 * td + tj + ta)


def _acc(s, td, tj):
    return s * td * (td + tj)


def _snap_bound(D, V, A, J, S, td, tj, ta, tv):
    """Largest snap for which the given durations violate no bound."""
    cands = [S]
    if td > 0:
        cands.append(J / td)
        cands.append(A / (td * (td + tj)))
        cands.append(V / (td * (td + tj) * (2 * td + tj + ta)))
        cands.append(D / (td * (td + tj) * (2 * td + tj + ta) * (4 * td + 2 * tj + ta + tv)))
    return min(cands)


def move_timing(distance: float, vmax: float, amax: float, jmax: float, smax: float,
                Ts: float) -> MoveTiming:
    """Phase durations of a 4th-order rest-to-rest move (Lambrechts et al. 2005 procedure)."""
    for name, val in (("vmax", vmax), ("amax", amax), ("jmax", jmax), ("smax", smax), ("Ts", Ts)):
        if not (val > 0 and math.isfinite(val)):
            raise ValueError(f"{name} must be positive and finite, got {val!r}")
    if not math.isfinite(distance):
        raise ValueError(f"distance must be finite, got {distance!r}")
    D = abs(distance)
    sign = 1.0 if distance >= 0 else -1.0
    if D == 0.0:
        return MoveTiming(0, 0, 0, 0, 0.0, Ts)
    V, A, J, S = vmax, amax, jmax, smax

    # 1) snap phase td: the first bound reached with tj = ta = tv = 0
    td = min((D / (8 * S)) ** 0.25, (V / (2 * S)) ** (1 / 3), math.sqrt(A / S), J / S)
    nd = max(1, _ceil_to(td, Ts))
    td = nd * Ts
    s = _snap_bound(D, V, A, J, S, td, 0.0, 0.0, 0.0)

    # 2) constant-jerk phase tj (ta = tv = 0)
    tj_a = A / (s * td) - td  # A = s td (td + tj)
    tj_v = -1.5 * td + math.sqrt(0.25 * td * td + V / (s * td))  # V = s td (td+tj)(2td+tj)
    # D = 2 s td (td + tj)(2 td + tj)^2: monotone in tj >= 0, solve by bisection-safe Newton
    tj_d = _solve_monotone(lambda x: _dist(s, td, x, 0.0, 0.0) - D, 0.0)
    tj = max(0.0, min(tj_a, tj_v, tj_d))
    nj = _ceil_to(tj, Ts)
    tj = nj * Ts
    s = _snap_bound(D, V, A, J, S, td, tj, 0.0, 0.0)

    # 3) constant-acceleration phase ta (tv = 0)
    Ap = _acc(s, td, tj)
    b = 2 * td + tj
    ta_v = V / Ap - b  # V = A (2td + tj + ta)
    ta_d = -1.5 * b + math.sqrt(0.25 * b * b + D / Ap)  # D = A (b + ta)(2b + ta)
    ta = max(0.0, min(ta_v, ta_d))
    na = _ceil_to(ta, Ts)
    ta = na * Ts
    s = _snap_bound(D, V, A, J, S, td, tj, ta, 0.0)

    # 4) constant-velocity phase tv, then snap scaled so the distance is exact
    Vp = _vel(s, td, tj, ta)
    tv = max(0.0, D / Vp - (4 * td + 2 * tj + ta))
    nv = _ceil_to(tv, Ts)
    tv = nv * Ts
    s = D / (td * (td + tj) * (2 * td + tj + ta) * (4 * td + 2 * tj + ta + tv))
    return MoveTiming(nd, nj, na, nv, sign * s, Ts)


def _solve_monotone(fun, lo: float) -> float:
    """Root of an increasing function on [lo, inf) with fun(lo) <= 0 (bracket + bisection)."""
    if fun(lo) >= 0:
        return lo
    hi = max(1e-6, 2 * lo)
    while fun(hi) < 0:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if fun(mid) < 0:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-15 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


@dataclass
class Trajectory:
    """Sampled trajectory; s[k] is the snap held over [t_k, t_k + Ts)."""

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray
    s: np.ndarray
    Ts: float
    segments: list = field(default_factory=list)  # (kind, k_start, k_end, info)

    def __len__(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    def derivative(self, order: int) -> np.ndarray:
        """order 0..4 -> p, v, a, j, s."""
        return (self.p, self.v, self.a, self.j, self.s)[order]

    def concat(self, other: "Trajectory") -> "Trajectory":
        """Append ``other`` after self (other's first sample follows self's last by Ts).
        Positions of ``other`` are offset so it starts where self ends."""
        if abs(other.Ts - self.Ts) > 1e-15:
            raise ValueError("cannot concatenate trajectories with different Ts")
        n = len(self)
        off = self.p[-1] - other.p[0] if n else 0.0
        t0 = self.t[-1] + self.Ts if n else 0.0
        segs = list(self.segments) + [(k, a + n, b + n, i) for (k, a, b, i) in other.segments]
        return Trajectory(
            np.concatenate([self.t, other.t - other.t[0] + t0]),
            np.concatenate([self.p, other.p + off]),
            np.concatenate([self.v, other.v]),
            np.concatenate([self.a, other.a]),
            np.concatenate([self.j, other.j]),
            np.concatenate([self.s, other.s]),
            self.Ts, segs)


def _integrate(snap: np.ndarray, Ts: float, p0: float):
    """Exact integration of piecewise-constant snap, spec02 §8.3.2.  Returns n+1 samples."""
    n = len(snap)
    P = np.empty(n + 1)
    Vv = np.empty(n + 1)
    Aa = np.empty(n + 1)
    Jj = np.empty(n + 1)
    p, v, a, j = p0, 0.0, 0.0, 0.0
    T, T2, T3, T4 = Ts, Ts * Ts / 2.0, Ts ** 3 / 6.0, Ts ** 4 / 24.0
    for k in range(n):
        P[k], Vv[k], Aa[k], Jj[k] = p, v, a, j
        sk = snap[k]
        p += v * T + a * T2 + j * T3 + sk * T4
        v += a * T + j * T2 + sk * T3
        a += j * T + sk * T2
        j += sk * T
    P[n], Vv[n], Aa[n], Jj[n] = p, v, a, j
    return P, Vv, Aa, Jj


class TrajectoryBuilder:
    """Schedule of rests and 4th-order moves on one sample grid.

    >>> tr = (TrajectoryBuilder(0.001).rest(0.15).move(0.8, 0.5, 5, 100, 5000)
    ...       .rest_until(2.0).move(-0.8, 0.5, 5, 100, 5000).build(n_samples=4001))
    """

    def __init__(self, Ts: float, p0: float = 0.0):
        if not Ts > 0:
            raise ValueError(f"Ts must be > 0, got {Ts!r}")
        self.Ts = float(Ts)
        self.p0 = float(p0)
        self._snap: list[np.ndarray] = []
        self._segs: list = []
        self._n = 0  # samples (snap intervals) so far
        self._p_end = self.p0
        self._ends: list[tuple[int, float]] = []  # (k, exact position) at rest points

    @property
    def n(self) -> int:
        return self._n

    @property
    def t_end(self) -> float:
        return self._n * self.Ts

    def rest(self, duration: float) -> "TrajectoryBuilder":
        if duration < 0:
            raise ValueError(f"rest duration must be >= 0, got {duration!r}")
        return self.rest_samples(int(round(duration / self.Ts)))

    def rest_samples(self, n: int) -> "TrajectoryBuilder":
        if n < 0:
            raise ValueError("rest length must be >= 0")
        if n:
            self._snap.append(np.zeros(n))
            self._segs.append(("rest", self._n, self._n + n, {"p": self._p_end}))
            self._n += n
        return self

    def rest_until(self, t: float) -> "TrajectoryBuilder":
        k = int(round(t / self.Ts))
        if k < self._n:
            raise ValueError(f"rest_until({t}): schedule already reaches {self.t_end:.6f} s")
        return self.rest_samples(k - self._n)

    def move(self, distance: float, vmax: float, amax: float, jmax: float,
             smax: float) -> "TrajectoryBuilder":
        mt = move_timing(distance, vmax, amax, jmax, smax, self.Ts)
        return self.move_with_timing(mt, distance)

    def move_with_timing(self, mt: MoveTiming, distance: float) -> "TrajectoryBuilder":
        seq = mt.snap_sequence()
        self._snap.append(seq)
        self._segs.append(("move", self._n, self._n + len(seq),
                           {"distance": distance, "timing": mt}))
        self._n += len(seq)
        self._p_end += distance
        self._ends.append((self._n, self._p_end))
        return self

    def build(self, n_samples: int | None = None) -> Trajectory:
        """Integrate the schedule; ``n_samples`` pads with rest (or fails if too short).

        Without n_samples the result has n+1 samples (the final rest point included).
        Each move is integrated from its exact rest state and ends exactly at rest, so
        round-off cannot accumulate over a long schedule."""
        if n_samples is None:
            n_samples = self._n + 1
        if n_samples < self._n:
            raise ValueError(f"n_samples={n_samples} shorter than the schedule ({self._n})")
        m = max(n_samples, self._n + 1)
        P, V, A, J, S = (np.zeros(m) for _ in range(5))
        p_cur = self.p0
        for kind, k0, k1, info in self._segs:
            if kind == "rest":
                P[k0:k1 + 1] = p_cur
            else:
                seq = self._snap_of(k0, k1)
                Pm, Vm, Am, Jm = _integrate(seq, self.Ts, p_cur)
                p_next = p_cur + info["distance"]
                if abs(Pm[-1] - p_next) > 1e-9 * max(1.0, abs(p_next)) or abs(Vm[-1]) > 1e-9:
                    raise RuntimeError("internal: move did not end at rest")  # pragma: no cover
                P[k0:k1], V[k0:k1], A[k0:k1], J[k0:k1] = Pm[:-1], Vm[:-1], Am[:-1], Jm[:-1]
                S[k0:k1] = seq
                p_cur = p_next
                P[k1] = p_cur  # exact rest point (V = A = J = 0 already)
        P[self._n:] = p_cur
        n = n_samples
        t = np.arange(n) * self.Ts
        return Trajectory(t, P[:n].copy(), V[:n].copy(), A[:n].copy(), J[:n].copy(),
                          S[:n].copy(), self.Ts, list(self._segs))

    def _snap_of(self, k0: int, k1: int) -> np.ndarray:
        for (kind, a, b, _), seq in zip(self._segs, self._snap):
            if a == k0 and b == k1:
                return seq
        raise KeyError((k0, k1))  # pragma: no cover


def fourth_order_move(distance: float, vmax: float, amax: float, jmax: float, smax: float,
                      Ts: float, p0: float = 0.0) -> Trajectory:
    """One rest-to-rest move from p0 to p0 + distance; n_total + 1 samples (both rests included).

    ``traj.segments[0][3]['timing']`` holds the :class:`MoveTiming` (td, tj, ta, tv, snap)."""
    return TrajectoryBuilder(Ts, p0).move(distance, vmax, amax, jmax, smax).build()


# spec06 §8.2 bounds and spec02 §8.3.2 bounds
ILC_BOUNDS = dict(vmax=0.5, amax=5.0, jmax=100.0, smax=5000.0)
KKF_BOUNDS = dict(vmax=1.6, amax=4.0, jmax=50.0, smax=2000.0)


def ilc_default_trajectory(Ts: float = 0.001) -> Trajectory:
    """spec06 §8.2 default: 4.000 s (4001 samples at 1 kHz); rest 0.15 s, 0 -> 0.8 rad,
    dwell until 2.0 s, 0.8 -> 0 rad, rest.  Each move takes 1.77 s."""
    b = ILC_BOUNDS
    n = int(round(4.0 / Ts)) + 1
    return (TrajectoryBuilder(Ts).rest(0.15).move(0.8, **b).rest_until(2.0)
            .move(-0.8, **b).build(n_samples=n))


def kkf_tracking_trajectory(Ts: float = 0.001) -> Trajectory:
    """spec02 §8.3.2: rest 1 s, 4 x [0 -> 1 rad, dwell 2 s, 1 -> 0 rad, dwell 2 s], rest to 30 s
    (30 000 samples at 1 kHz).  Each move: td 25, tj 55, ta 295, tv 120 ms, 1.130 s."""
    b = KKF_BOUNDS
    tb = TrajectoryBuilder(Ts).rest(1.0)
    for _ in range(4):
        tb.move(1.0, **b).rest(2.0).move(-1.0, **b).rest(2.0)
    return tb.build(n_samples=int(round(30.0 / Ts)))
