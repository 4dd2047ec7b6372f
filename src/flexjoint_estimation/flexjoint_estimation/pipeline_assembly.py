"""EstimatorCore's assembly by stamp: pairing the parts of one sample, quarantine, draining in
stamp order (the module docstring of pipeline.py, 'Assembly by stamp').
"""
from __future__ import annotations

import heapq


class SampleAssembly:
    """Part of EstimatorCore (pipeline.py); the state lives there."""

    # ------------------------------------------------------------------ assembly
    def push(self, key: str, t: int, data) -> list:
        if key not in self._topic_set:
            return []
        ref = max(self.newest_js, self.last_t)
        if ref >= 0 and t - ref > self.jump_ns:
            return self._quarantine(key, t, data, ref)
        if key == "js" and self._future:
            q, self._future = self._future, []
            self._event("future_stamp", f"{len(q)} part(s) stamped {(q[0][1] - ref) * 1e-9:.3f} s ahead of "
                                        f"the stream (first {q[0][0]} at t={q[0][1] * 1e-9:.6f} s) were "
                                        "discarded: the stream went on from where it was")
        if t <= self.last_t:
            if t < self.last_t - self.jump_ns:
                self._event("time_backwards",
                            f"{key} stamp {t * 1e-9:.6f} s is {(self.last_t - t) * 1e-9:.3f} s before the "
                            f"last processed {self.last_t * 1e-9:.6f} s (restart?): re-initialising the filter")
                self.reset_all()
            else:
                self._event("late_sample", f"{key} for t={t * 1e-9:.6f} s arrived after that sample "
                                           "was processed; ignored")
                self.streak[key] = 0                  # the stream is alive: wait for it again
                return []
        if self.pair_tol_ns > 0 and t not in self.pending and self.pending:
            t = self._pair(key, t)
        parts = self.pending.get(t)
        if parts is None:
            parts = self.pending[t] = {}
            heapq.heappush(self.order, t)
        parts[key] = data
        self.streak[key] = 0
        if t > self.last_seen.get(key, -1):
            self.last_seen[key] = t
        if key == "js" and t > self.newest_js:
            self.newest_js = t
        return self._drain()

    def _pair(self, key: str, t: int) -> int:
        """Stamp under which a part is filed: a sample's parts need not carry identical stamps
        (an IMU stamped 0.3 ms after the encoder), only stamps within pair_tol_ns. A part joins
        the nearest pending joint_states sample within the tolerance; joint_states takes in the
        parts that came before it under their own stamps."""
        tol, pending = self.pair_tol_ns, self.pending
        near = [tk for tk in pending if abs(tk - t) <= tol]
        if not near:
            return t
        if key != "js":
            with_js = [tk for tk in near if "js" in pending[tk] and key not in pending[tk]]
            return min(with_js, key=lambda tk: abs(tk - t)) if with_js else t
        parts = pending.setdefault(t, {})
        if len(parts) == 0:
            heapq.heappush(self.order, t)
        for tk in near:
            if "js" not in pending[tk]:
                for k, v in pending.pop(tk).items():     # heap entry dropped lazily in _drain
                    parts.setdefault(k, v)
        return t

    FUTURE_CONFIRM = 3         # joint_states samples that make a jump forward in time real

    def _quarantine(self, key, t, data, ref) -> list:
        """A part stamped more than time_jump_s ahead of the stream: held, not adopted. It is
        discarded when the stream goes on where it was; it is adopted (with a re-initialisation,
        like a restart) only when FUTURE_CONFIRM joint_states samples continue from it."""
        q = self._future
        if q and t < q[-1][1] - self.jump_ns:                  # not consistent with the held ones
            q.clear()
        q.append((key, t, data))
        if sum(1 for k, _, _ in q if k == "js") < self.FUTURE_CONFIRM:
            return []
        self._event("time_forward", f"stamps jumped {(q[0][1] - ref) * 1e-9:.3f} s forward and "
                                    f"{self.FUTURE_CONFIRM} joint_states samples continued from there: "
                                    "re-initialising the filter")
        held, self._future = sorted(q, key=lambda it: it[1]), []
        self.reset_all()
        out = []
        for k, tk, d in held:
            out += self.push(k, tk, d)
        return out

    def _drain(self) -> list:
        """Process pending samples in stamp order. A missing part is waited for unless its
        stream delivered a later stamp (lost), has missed the last ``stall_samples`` samples
        in a row (stalled/absent: no waiting, no latency), or the newest stamp seen is
        ``missing_after_s`` ahead (waited long enough)."""
        out = []
        order, pending, streak, last_seen = self.order, self.pending, self.streak, self.last_seen
        wait_ns, stall = self.wait_ns, self.stall_samples
        topics = self.topics
        while order:
            t = order[0]
            parts = pending.get(t)
            if parts is None:                    # merged into another stamp by _pair
                heapq.heappop(order)
                continue
            if len(parts) < len(topics) and not (self.newest_js - t > wait_ns
                                                 or len(order) > self.s.max_pending):
                wait = False
                for k in topics:
                    if k not in parts and (streak[k] < stall or k == "js"):
                        if last_seen.get(k, -1) <= t:         # not lost (no later stamp yet)
                            wait = True
                            break
                if wait:
                    break
            heapq.heappop(order)
            parts = pending.pop(t)
            for k in topics:
                if k not in parts:
                    streak[k] += 1
            e = self._process(t, parts)
            if e is not None:
                out.append(e)
        return out

    def flush(self) -> list:
        """Process whatever is still pending (end of a bag)."""
        out = []
        while self.order:
            t = heapq.heappop(self.order)
            if t not in self.pending:
                continue
            e = self._process(t, self.pending.pop(t))
            if e is not None:
                out.append(e)
        return out
