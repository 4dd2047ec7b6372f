"""One iteration of the arm on the sample grid, and the ch. 9 metrics (spec 06 §9.4, §12.4).

The learnable part (`sensors`: motor encoders, applied torque, tool IMU; the plan and command the
controller applied; the metadata) is what a FANUC-type robot records. `truth` (load angles, TCP)
exists only in simulation and is for evaluation and the labelled RB-B option; the trainer reads it
only when the configuration says `learning_signal='truth'`.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from flexjoint_estimation.arm.estimator import ArmRecord


@dataclass
class ArmIterationRecord:
    meta: dict                 # iteration_k, Ts, N_s, joint_names, robot, setting_id, learner_state, ...
    desired: np.ndarray        # q_ld (N_s, n), load side
    plan: np.ndarray           # plan positions q_ld + rho_k the controller applied
    plan_effort: np.ndarray    # tau_nl,k
    command: np.ndarray        # u_k = mu_k + tau_nl,k (controller output, motor side)
    sensors: ArmRecord         # q_m, dq_m (motor side), tau_m applied, f_a, omega_g
    truth: dict = field(default_factory=dict)      # q_l, dq_l, ddq_l, tcp (simulation only)
    path: str = "twin"

    @property
    def k(self) -> int:
        return int(self.meta.get("iteration_k", 0))

    @property
    def Ts(self) -> float:
        return float(self.meta["Ts"])

    @property
    def N_s(self) -> int:
        return self.desired.shape[0]

    def content_hash(self) -> str:
        h = hashlib.sha256()
        for a in (self.desired, self.plan, self.plan_effort, self.command, self.sensors.q_m, self.sensors.dq_m,
                  self.sensors.tau_m, self.sensors.f_a):
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()[:16]


@dataclass(frozen=True)
class TaskReference:
    """Desired TCP position and desired acceleration of the IMU point along the task (spec 06 §9.4)."""

    p_d: np.ndarray            # (N_s, 3) TCP, world
    a_imu_d: np.ndarray        # (N_s, 3) world acceleration of the accelerometer point
    window: tuple              # (first, last) sample of the reported motion window


def task_reference(kin, q, dq, ddq, p_d, Ts: float, window_s=(2.0, 5.0)) -> TaskReference:
    """p_d from the TCP path; the IMU point's desired acceleration J q'' + J' q' from the desired
    joint trajectory (Pinocchio, the estimator's ArmKinematics)."""
    a = np.empty((q.shape[0], 3))
    for j in range(q.shape[0]):
        J, jdqd, _ = kin.sensor(q[j], dq[j])
        a[j] = J[:3] @ ddq[j] + jdqd
    lo = min(int(round(window_s[0] / Ts)), q.shape[0] - 1)
    hi = min(int(round(window_s[1] / Ts)), q.shape[0])
    return TaskReference(np.asarray(p_d, float), a, (lo, hi))


def imu_world_acceleration(kin, q_l, f_a) -> np.ndarray:
    """R_a(q_l) f_a + g_s (seed Eq. 5.16) with the measured specific force, at the true posture
    (evaluation: the measured end-effector acceleration of Fig. 9.3)."""
    out = np.empty_like(f_a)
    for j in range(f_a.shape[0]):
        _, _, R = kin.sensor(q_l[j], np.zeros_like(q_l[j]))
        out[j] = R @ f_a[j] + kin.g
    return out


def iteration_metrics(rec: ArmIterationRecord, ref: TaskReference, kin) -> dict:
    """TCP position RMS (m) and IMU acceleration RMS (m/s^2) per iteration over the full record and
    the motion window, plus the error norms against time (Figs. 9.2-9.5). Uses the simulator's
    true TCP and posture: evaluation only."""
    e_p = np.linalg.norm(ref.p_d - rec.truth["tcp"], axis=1)
    e_a = np.linalg.norm(ref.a_imu_d - imu_world_acceleration(kin, rec.truth["q_l"], rec.sensors.f_a), axis=1)
    lo, hi = ref.window
    rms = lambda x: float(np.sqrt(np.mean(x ** 2)))         # noqa: E731
    return {"k": rec.k, "tcp_rms": rms(e_p), "tcp_rms_window": rms(e_p[lo:hi]), "tcp_max": float(e_p.max()),
            "imu_rms": rms(e_a), "imu_rms_window": rms(e_a[lo:hi]),
            "q_l_rms": float(np.sqrt(np.mean((rec.desired - rec.truth["q_l"]) ** 2))),
            "_e_tcp": e_p, "_e_imu": e_a}
