"""EstimatorCore's fallbacks: which filter runs when a channel is missing, and the state hand-over
between filters (pipeline.py docstring, 'Missing streams -> fallback').
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .dkf import DKF_M0
from .kkf import KKF, KKF_M0


class ModeSwitching:
    """Part of EstimatorCore (pipeline.py); the state lives there."""

    # ------------------------------------------------------------------ modes
    def _is_missing(self, ch: str, t: int) -> bool:
        last = self.last_valid.get(ch, self.t_start)
        return t - last > self.missing_ns

    def _choose_mode(self, t: int) -> str:
        p = self.primary
        if p == "torsion":
            return p
        lv, start, miss_ns, state = self.last_valid, self.t_start, self.missing_ns, self.missing_state
        changed = False
        for ch in self._needed:
            m = t - lv.get(ch, start) > miss_ns
            if m != state[ch]:
                state[ch] = m
                changed = True
                what = dict(gyro="gyro", acc="accelerometer pair (load/imu_1 + load/imu_2)",
                            u="torque effort_command")[ch]
                if m:
                    self._event("stream_missing", f"no valid {what} for {self.s.missing_after_s:g} s "
                                                  f"(t={t * 1e-9:.3f} s)", "error")
                else:
                    self._event("stream_recovered", f"{what} is back at t={t * 1e-9:.3f} s")
        if not changed:
            return self.mode if self.active is not None or self.mode == "torsion" else p
        if state["acc"]:
            return "torsion"
        fam, ag = p[:3], p.endswith("_ag")
        if fam == "dkf" and state["u"]:
            fam = "kkf"
        if ag and state["gyro"]:
            ag = False
        return fam + ("_ag" if ag else "_a")

    def _reset_filters(self, t):
        for f in self.filters.values():
            f.initialised = False

    def _switch(self, new: str, t: int, th: Optional[float]) -> None:
        old, f_old = self.mode, self.active
        f_new = self._filter(new)
        if f_old is not None and old != new:
            lvl = "warn" if new == self.primary else "error"
            self._event("filter_fallback" if new != self.primary else "filter_restored",
                        f"estimator switches {old} -> {new} at t={t * 1e-9:.3f} s"
                        + ("" if new == self.primary else " (missing stream, see stream_missing)"), lvl)
        self.mode, self.active = new, f_new
        if f_new is None:
            return
        f_new.initialised = False
        if f_old is not None and f_old.initialised and th is not None:
            self._handover(f_old, f_new, th)

    def _handover(self, src, dst, th: float) -> None:
        """Shared states keep their prior estimate and variance; the rest start from §3.6/§4.8."""
        N = self.N
        xs, Ms = src.kf._xo, src.kf._M.diagonal()
        if isinstance(src, KKF):
            v = dict(theta_l=(xs[1], Ms[1]), dtheta_l=(xs[2], Ms[2]), b_a=(-xs[3], Ms[3]))
            if src.use_gyro:
                v["b_v"] = (xs[4], Ms[4])
        else:
            v = dict(theta_l=(xs[2], Ms[2]), dtheta_l=(xs[3], Ms[3]))
            if src.use_acc:
                v["b_a"] = (xs[src._ia], Ms[src._ia])
            if src.use_gyro:
                v["b_v"] = (xs[src._ig], Ms[src._ig])
        if isinstance(dst, KKF):
            names = dst.state_names
            m0 = dict(KKF_M0)
            x = np.zeros(len(names))
            M = np.array([m0[n] if n in m0 else dst._M0[j, j] for j, n in enumerate(names)])
            for j, n in enumerate(names):
                key = {"theta_lf": "theta_l", "neg_b_a": "b_a"}.get(n, n)
                if key in v:
                    val, var = v[key]
                    x[j] = -val if n == "neg_b_a" else val
                    M[j] = max(var, 1e-12)
            mf = N * x[0]
            dst.reset_state(x, M, mf, th)
        else:
            names = dst.state_names
            x = np.zeros(len(names))
            M = np.array([DKF_M0[n] for n in names])
            for j, n in enumerate(names):
                if n in v:
                    x[j], M[j] = v[n][0], max(v[n][1], 1e-12)
            x[0] = th
            x[1] = N * x[3]
            dst.reset_state(x, M)
