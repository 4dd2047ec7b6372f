"""The robots behind one array interface for the plant node (ROS-free): the single joint and the
FANUC M-16iB/20 truth plants as n-joint adapters (reset, step, sense, joint names, trip state),
and the rotation -> quaternion conversion the TCP pose messages need.
"""
from __future__ import annotations

import numpy as np

from .params import load_single_joint_config
from .single_joint import SingleJointPlant


class SingleJointAdapter:
    """Uniform array interface over the single-joint plant (the 6-DOF arm plugs in the same way)."""

    joint_names = ("joint1",)

    def __init__(self, config_file: str | None, seed: int, overrides: dict | None = None):
        self.cfg = load_single_joint_config(config_file or None, overrides or None)
        self.plant = SingleJointPlant(self.cfg, seed=seed)
        self.n = 1
        self.N = np.array([self.cfg.plant.N])
        self.Ts = self.cfg.Ts
        s = self.cfg.sensors
        self.gyro_var, self.accel_var = s.gyro_noise_var, s.accel_noise_var

    def reset(self, seed: int) -> None:
        self.plant.reset(seed=seed)

    def sense(self):
        return self.plant.sense()

    def step(self, u: np.ndarray) -> float:
        return self.plant.step(float(u[0]))

    def zero_effort(self):
        return 0.0

    def hold(self, on: bool) -> None:
        """Fault latch: the single joint has no brake (zero torque only)."""

    @property
    def tripped(self) -> bool:
        return False


class FanucAdapter:
    """The same interface over the FANUC M-16iB/20 truth plant (flexjoint_sim.fanuc.FlexibleArm).

    reset() puts the load at `initial_positions` (default q_h) at rest with the joint springs
    pre-deflected by gravity, so G(q)/N holds it (FlexibleArm.reset(static=True))."""

    def __init__(self, config_file: str | None, seed: int, overrides: dict | None = None,
                 initial_positions=None):
        from .fanuc import FlexibleArm, load_config
        self.cfg = load_config(config_file or None, overrides or None)
        self.arm = FlexibleArm(self.cfg, seed=seed)
        self.n = self.cfg.n
        self.joint_names = tuple(self.cfg.joint_names)
        self.N = np.array(self.cfg.drive.N, dtype=float)
        self.KJ = np.array(self.cfg.drive.KJ, dtype=float)
        self.DJ = np.array(self.cfg.drive.DJ, dtype=float)
        self.Ts = float(self.cfg.sim.dt)
        self.q0 = np.array(self.cfg.q_home, dtype=float)
        self.set_initial_positions(self.q0 if initial_positions is None else initial_positions, seed)
        imu = self.cfg.sensors.imu
        self.gyro_cov = np.asarray(imu.gyro_cov, float).reshape(-1).tolist()
        self.accel_cov = np.asarray(imu.accel_cov, float).reshape(-1).tolist()

    def check_initial_positions(self, q0) -> np.ndarray:
        q0 = np.array(q0, dtype=float).reshape(-1)
        if q0.shape != (self.n,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"initial_positions must be {self.n} finite joint angles, got {q0.tolist()}")
        lo, hi = self.cfg.limits.q_min, self.cfg.limits.q_max
        if np.any(q0 < lo) or np.any(q0 > hi):
            raise ValueError(f"initial_positions {q0.round(4).tolist()} outside the joint limits (F14)")
        return q0

    def set_initial_positions(self, q0, seed: int) -> None:
        self.q0 = self.check_initial_positions(q0)
        self.reset(seed)

    def reset(self, seed: int) -> None:
        self.arm.reset(q_l=self.q0, seed=seed)

    def sense(self):
        return self.arm.sense()

    def step(self, u: np.ndarray) -> np.ndarray:
        return self.arm.step(u).tau_m.copy()

    def zero_effort(self):
        return np.zeros(self.n)

    def hold(self, on: bool) -> None:
        """Fault latch: motor brakes on (the arm would fall under gravity at zero torque)."""
        if on:
            self.arm.set_brakes(np.ones(self.n, dtype=bool))
        elif not self.arm.tripped:
            self.arm.set_brakes(np.zeros(self.n, dtype=bool))

    @property
    def tripped(self) -> bool:
        return self.arm.tripped


def _quat(R: np.ndarray) -> tuple:
    """Rotation matrix -> unit quaternion (x, y, z, w), w >= 0 (Shepperd's method)."""
    m00, m11, m22 = R[0, 0], R[1, 1], R[2, 2]
    tr = m00 + m11 + m22
    if tr > 0:
        S = 2.0 * (tr + 1.0) ** 0.5
        q = ((R[2, 1] - R[1, 2]) / S, (R[0, 2] - R[2, 0]) / S, (R[1, 0] - R[0, 1]) / S, 0.25 * S)
    elif m00 > m11 and m00 > m22:
        S = 2.0 * (1.0 + m00 - m11 - m22) ** 0.5
        q = (0.25 * S, (R[0, 1] + R[1, 0]) / S, (R[0, 2] + R[2, 0]) / S, (R[2, 1] - R[1, 2]) / S)
    elif m11 > m22:
        S = 2.0 * (1.0 + m11 - m00 - m22) ** 0.5
        q = ((R[0, 1] + R[1, 0]) / S, 0.25 * S, (R[1, 2] + R[2, 1]) / S, (R[0, 2] - R[2, 0]) / S)
    else:
        S = 2.0 * (1.0 + m22 - m00 - m11) ** 0.5
        q = ((R[0, 2] + R[2, 0]) / S, (R[1, 2] + R[2, 1]) / S, 0.25 * S, (R[1, 0] - R[0, 1]) / S)
    if q[3] < 0:
        q = tuple(-c for c in q)
    return tuple(float(c) for c in q)
