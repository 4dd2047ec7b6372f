"""ArmStream: the ROS-free per-sample path of the arm estimator node (seed ch. 5, spec 04 §5-§8.4 live).

The node (``estimator_node`` with ``robot:=fanuc_m16ib``) only turns joint_states and ee/imu into
the plain values pushed here and publishes what comes out; ``replay offline --robot fanuc_m16ib``
pushes the same values read from a bag when the bag has gaps, so both paths compute the same
estimates from the same samples. Every decision is taken from the header stamps:

* **Pairing.** A sample is the joint_states and the ee/imu message of one stamp (the IMU stamp plus
  ``imu_offset_ns``, for an IMU whose stamps lag the encoders; spec 04 §5.5). A joint_states sample
  whose IMU part has not come is waited for until the IMU delivered a later stamp or joint_states
  is ``max_wait`` samples ahead; it then runs with the last IMU sample held (``imu_missing``), at
  most ``max_coast`` samples after the last real one. Beyond that it is refused (``imu_lost``).
* **Rate.** The median of the first ``rate_samples`` joint_states periods is the sample time the
  filters are designed at (the data's rate, not a parameter); estimates start after it.
* **Gaps.** n periods between two processed stamps, 1 < n <= max_coast + 1: the n - 1 lost
  samples are predicted across (ArmEstimator.coast), as the single-joint pipeline does. A longer
  gap, or a stamp more than ``time_jump_s`` back (a restarted plant or bag), re-initialises the
  filters. A stamp off the sample grid by more than ``stamp_tolerance`` periods, a duplicate or a
  late sample is refused.
* **Bad input.** Joints are taken by name (extra joints ignored); a sample without one of the
  model's joints, with lengths that do not match, or with non-finite values is refused (and so
  predicted across once the next good sample arrives).

Out comes, per processed sample, an :class:`ArmOutput`: the six load-side angles, velocities and
accelerations with their variances, and stage D, the TCP pose, twist and acceleration of the
estimate with covariances J diag(var) J^T (world axes, the joint estimates' errors taken
independent, as the decoupled filters of §7.1 model them).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np
import pinocchio as pin

from .estimator import ArmEstimator, ArmSettings
from .model import ArmKinematics, StageANominal

__all__ = ["ArmStreamSettings", "ArmStream", "ArmOutput"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass
class ArmStreamSettings:
    estimator: ArmSettings = field(default_factory=lambda: ArmSettings(mode="online"))
    rate_samples: int = 50              # joint_states periods the sample time is measured over
    stamp_tolerance: float = 0.25       # periods a stamp may sit off the grid
    max_coast: int = 20                 # lost samples predicted across (more: re-initialised)
    # samples joint_states may run ahead of a missing IMU part. Only a dead IMU stream waits this
    # long (a single missing part is settled as soon as the IMU delivers a later stamp); it must
    # exceed the bursts in which an executor takes one topic's backlog before the other's
    max_wait: int = 200
    max_imu_pending: int = 20000        # IMU parts kept waiting for their joint_states (then the oldest go)
    time_jump_s: float = 0.5            # a stamp this far back: restarted source, re-initialised
    imu_offset_ns: int = 0              # added to the IMU stamps before pairing
    engine: str = "auto"                # ArmEstimator engine

    def __post_init__(self):
        if self.rate_samples < 3:
            raise ValueError("rate_samples must be >= 3")
        if not 0.0 <= self.stamp_tolerance < 0.5:
            raise ValueError("stamp_tolerance must lie in [0, 0.5) periods")
        if self.max_coast < 0 or self.max_wait < 1 or self.max_imu_pending < 1:
            raise ValueError("max_coast must be >= 0, max_wait and max_imu_pending >= 1")
        if self.estimator.mode == "offline":
            raise ValueError("the live estimator runs mode 'online' or 'online_fix'")
        if self.estimator.sensor_config not in ("accel", "imu"):
            # V2 (gyro) estimates no acceleration and its velocity has no variance: nothing to
            # publish a covariance from (it runs in ArmEstimator and `replay offline`)
            raise ValueError("the live arm estimator runs sensor_config accel (V1) or imu (V4)")


@dataclass
class ArmOutput:
    """One estimate at stamp t_ns. Joint vectors in the model's joint order (load side, rad). var_ddq is the
    acceleration-input variance the joint filter assumes, Q[1, 1] / dt^2 (spec §7.1: Q = B B^T
    sigma_u^2). TCP (world axes): p, R (tcp axes -> world), twist [v; w], acceleration [a; alpha]
    (classical), covariances 6 x 6 [position; rotation as world small angles]."""

    t_ns: int
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    var_q: np.ndarray
    var_dq: np.ndarray
    var_ddq: np.ndarray
    p: np.ndarray
    R: np.ndarray
    twist: np.ndarray
    accel: np.ndarray
    pose_cov: np.ndarray
    twist_cov: np.ndarray
    accel_cov: np.ndarray
    coasted: int = 0                    # samples predicted across just before this one
    imu_held: bool = False              # this sample ran with the previous IMU sample


class ArmStream:
    def __init__(self, s: ArmStreamSettings, nom: StageANominal, kin: ArmKinematics,
                 joint_names: Optional[Sequence[str]] = None, dt_ns: Optional[int] = None):
        """dt_ns: the sample time when it is known (a bag's, from all its stamps); None: measured
        from the first rate_samples periods."""
        self.s, self.nom, self.kin = s, nom, kin
        self._dt_known = None if dt_ns is None else int(dt_ns)
        self.joint_names = tuple(joint_names if joint_names is not None else kin.joint_names)
        if len(self.joint_names) != len(nom.N):
            raise ValueError(f"joint_names {list(self.joint_names)}: the model has {len(nom.N)} joints")
        self.need_imu = True               # accel, gyro and imu all read the tool IMU
        self.events: list = []
        self._index_cache: dict = {}
        self.counts = {"samples": 0, "lost": 0, "refused": 0, "imu_held": 0, "reinit": 0}
        self.est: Optional[ArmEstimator] = None
        self.dt_ns: Optional[int] = None
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget everything but the counts: measure the rate again, re-initialise on the next sample."""
        self._js: dict = {}                # stamp -> (q_m, dq_m, tau_m), waiting for its IMU part
        self._imu: dict = {}               # stamp (offset applied) -> (w, f)
        self._imu_newest = None
        self._held = None                  # (stamp, w, f) of the last real IMU sample used
        self._last_t = None
        self._periods: list = []
        self.est, self.dt_ns = None, None

    def _reinit(self, why: str) -> None:
        self.counts["reinit"] += 1
        self.event("reinit", "warn", why)
        if self.est is not None:
            self.est.reset()
        self._held = None

    @property
    def started(self) -> bool:
        return self.est is not None

    def event(self, kind: str, level: str, text: str) -> None:
        self.events.append((kind, level, text))

    def values(self) -> dict:
        d = dict(self.counts)
        d["rate_hz"] = f"{1e9 / self.dt_ns:.6g}" if self.dt_ns else "measuring"
        d["mode"] = self.s.estimator.mode
        d["sensor_config"] = self.s.estimator.sensor_config
        if self.est is not None:
            d["engine"] = self.est.engine
        return d

    # ------------------------------------------------------------------ inputs
    def _index(self, names) -> Optional[list]:
        key = tuple(names)
        idx = self._index_cache.get(key)
        if idx is None and key not in self._index_cache:
            idx = [key.index(j) for j in self.joint_names] if set(self.joint_names) <= set(key) else None
            if len(self._index_cache) < 64:
                self._index_cache[key] = idx
        return idx

    def joint_state(self, t_ns: int, names, position, velocity, effort) -> list:
        """A joint_states message (load-side scale: position = q_m / N, velocity = qd_m / N,
        effort = tau_m, motor side). Returns the estimates it completes."""
        t_ns = int(t_ns)
        idx = self._index(names)
        lens = (len(names), len(position), len(velocity), len(effort))
        if idx is None or len(set(lens)) != 1:
            self.counts["refused"] += 1
            self.event("bad_joint_names", "error", f"joint_states at t={t_ns * 1e-9:.6f} s: names {list(names)} "
                       f"with {lens[1]} positions, {lens[2]} velocities, {lens[3]} efforts do not give the model's "
                       f"joints {list(self.joint_names)}: refused")
            return []
        N = self.nom.N
        q = np.asarray(position, float)[idx] * N
        dq = np.asarray(velocity, float)[idx] * N
        tau = np.asarray(effort, float)[idx]
        if not np.isfinite(np.concatenate((q, dq, tau))).all():
            self.counts["refused"] += 1
            self.event("nonfinite_sample", "error", f"joint_states at t={t_ns * 1e-9:.6f} s is not finite: refused "
                       "(predicted across)")
            return []
        if self._last_t is not None and t_ns <= self._last_t:
            if t_ns < self._last_t - int(self.s.time_jump_s * 1e9):
                self._reinit(f"joint_states stamp went back {(self._last_t - t_ns) * 1e-9:.3f} s: a restarted "
                             "source; measuring the rate again")
                self.reset()
            else:
                self.counts["refused"] += 1
                self.event("late_sample", "warn", f"joint_states at t={t_ns * 1e-9:.6f} s is not after the last "
                           "processed sample: refused")
                return []
        self._js[t_ns] = (q, dq, tau)
        return self._drain()

    def imu(self, t_ns: int, gyro, accel) -> list:
        """An ee/imu message: angular_velocity (rad/s) and linear_acceleration (specific force, m/s^2),
        IMU axes."""
        t = int(t_ns) + self.s.imu_offset_ns
        w, f = np.asarray(gyro, float), np.asarray(accel, float)
        if w.shape != (3,) or f.shape != (3,) or not (np.isfinite(w).all() and np.isfinite(f).all()):
            self.event("bad_imu", "error", f"ee/imu at t={t * 1e-9:.6f} s is not finite: refused "
                       "(the previous sample is held)")
            return []
        if self._last_t is not None and t <= self._last_t:
            return []                      # its joint_states sample is done (held or refused)
        self._imu[t] = (w, f)
        if self._imu_newest is None or t > self._imu_newest:
            self._imu_newest = t
        if len(self._imu) > self.s.max_imu_pending:                # no joint_states for them: drop
            old = sorted(self._imu)[:len(self._imu) // 2]
            for k in old:
                del self._imu[k]
            self.event("imu_without_joint_states", "warn", f"{len(old)} ee/imu samples had no joint_states sample "
                       f"within {self.s.max_imu_pending} samples: dropped")
        return self._drain()

    # ------------------------------------------------------------------ processing
    def _drain(self) -> list:
        out = []
        while self._js:
            t = min(self._js)
            part = self._imu.pop(t, None)
            if part is None:
                newest_js = max(self._js)
                imu_ahead = self._imu_newest is not None and self._imu_newest > t
                if not imu_ahead and newest_js - t < self.s.max_wait * (self.dt_ns or 1_000_000):
                    break                  # wait for the IMU part
            q, dq, tau = self._js.pop(t)
            o = self._process(t, q, dq, tau, part)
            if o is not None:
                out.append(o)
        for k in [k for k in self._imu if self._last_t is not None and k <= self._last_t]:
            del self._imu[k]
        return out

    def _process(self, t, q, dq, tau, part) -> Optional[ArmOutput]:
        prev = self._last_t
        if self.est is None:
            if self._dt_known is not None:
                self.dt_ns = self._dt_known
                how = "given"
            else:                          # measuring the rate
                self._last_t = t
                if prev is not None:
                    self._periods.append(t - prev)
                if len(self._periods) < self.s.rate_samples:
                    return None
                self.dt_ns = int(round(float(np.median(self._periods))))
                how = f"measured over {len(self._periods)} periods"
            dt = self.dt_ns * 1e-9
            self.est = ArmEstimator(self.s.estimator.replace(dt=dt), self.nom, self.kin, self.s.engine)
            self.event("rate", "ok", f"sample time {how}: {dt * 1e3:.6g} ms ({1 / dt:.6g} Hz); estimating")
            prev = None
        coast = 0
        if prev is not None:
            n = int(round((t - prev) / self.dt_ns))
            if abs((t - prev) - n * self.dt_ns) > self.s.stamp_tolerance * self.dt_ns or n < 1:
                self.counts["refused"] += 1
                self.event("off_grid", "error", f"sample at t={t * 1e-9:.6f} s is {(t - prev) / self.dt_ns:.3f} "
                           "periods after the last one, off the sample grid: refused")
                return None
            if n - 1 > self.s.max_coast:
                self._reinit(f"{n - 1} samples lost before t={t * 1e-9:.6f} s (more than max_coast = "
                             f"{self.s.max_coast}): re-initialised")
            elif n > 1:
                coast = n - 1
        held = False
        if part is None:
            h = self._held
            if h is None or t - h[0] > self.s.max_coast * self.dt_ns:
                self.counts["refused"] += 1
                self.event("imu_lost", "error", f"no ee/imu sample for t={t * 1e-9:.6f} s and none held within "
                           f"{self.s.max_coast} samples: no estimate (re-initialised when it returns)")
                return None
            w, f = h[1], h[2]
            held = True
            self.counts["imu_held"] += 1
            self.event("imu_missing", "warn", f"no ee/imu sample for t={t * 1e-9:.6f} s: the previous one held")
        else:
            w, f = part
            self._held = (t, w, f)
        est = self.est
        if coast:
            est.coast(coast)
            self.counts["lost"] += coast
            self.event("lost_samples", "warn", f"{coast} sample(s) lost before t={t * 1e-9:.6f} s: predicted across")
        self._last_t = t
        qh, dqh, ddqh = est.step(q, dq, tau, None, f, w)
        self.counts["samples"] += 1
        return self._output(t, qh, dqh, ddqh, coast, held)

    def _output(self, t, q, dq, ddq, coast, held) -> ArmOutput:
        est, kin = self.est, self.kin
        var_q, var_dq = est.variances()
        Q, _ = est.covariances()
        var_ddq = Q[:, 1, 1] / est.s.dt ** 2
        m, d, ft = kin.model, kin.data, kin.ft
        pin.forwardKinematics(m, d, q, dq, ddq)
        M = pin.updateFramePlacement(m, d, ft)
        v = pin.getFrameVelocity(m, d, ft, _LWA)
        a = pin.getFrameClassicalAcceleration(m, d, ft, _LWA)
        pin.computeJointJacobians(m, d)
        J = pin.getFrameJacobian(m, d, ft, _LWA)
        return ArmOutput(t, np.array(q, float), np.array(dq, float), np.array(ddq, float), var_q, var_dq, var_ddq,
                         M.translation.copy(), M.rotation.copy(), v.vector.copy(), a.vector.copy(),  # [lin; ang]
                         (J * var_q) @ J.T, (J * var_dq) @ J.T, (J * var_ddq) @ J.T, coast, held)
