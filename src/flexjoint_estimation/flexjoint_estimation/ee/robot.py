"""The MD-KKF's view of the FANUC M-16iB/20 (the only imports from flexjoint_sim.fanuc here).

From the one robot YAML: the IMU frame (axes = payload axes) and the TCP point, hence the lever
arm r^b_TCP/wr (§3.6); gravity; the PSD markers. Pinocchio gives the kinematics of the IMU
point along a joint trajectory -- R, w^b, f^b of the *desired* motion for gain_mode
"offline_reference" (Remark 4.1) -- and the initial orientation from the motor encoders at rest
(§5.8: FK of q_m / N, less the static gravity deflection K^-1 G(q), which the plant's springs
carry at rest).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
import pinocchio as pin

from flexjoint_sim.fanuc import FanucConfig, FanucRobot, load_config

__all__ = ["EEGeometry", "ImuKinematics", "load_config"]

_LOCAL = pin.ReferenceFrame.LOCAL
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True, eq=False)
class EEGeometry:
    lever_arm: np.ndarray        # r^b_TCP/wr, IMU axes (m)
    gravity: np.ndarray          # g^s (world)
    markers: np.ndarray          # (m, 3) PSD marker offsets from the TCP, IMU axes
    gyro_cov: np.ndarray         # the robot's IMU noise (Table A.2), a default for the filter
    accel_cov: np.ndarray
    psd_view_axis: str

    @classmethod
    def from_config(cls, cfg: Optional[FanucConfig] = None) -> "EEGeometry":
        cfg = cfg if cfg is not None else load_config()
        s = cfg.sensors
        return cls(np.asarray(cfg.tcp_point, float) - np.asarray(cfg.imu_point, float), np.asarray(cfg.gravity, float),
                   np.asarray(s.psd.markers_tcp_offset, float), np.asarray(s.imu.gyro_cov, float),
                   np.asarray(s.imu.accel_cov, float), s.psd.view_axis)


class ImuKinematics:
    """Pinocchio kinematics of the IMU and TCP frames (the plant's own model and frames)."""

    def __init__(self, cfg: Optional[FanucConfig] = None, robot: Optional[FanucRobot] = None):
        self.cfg = cfg if cfg is not None else load_config()
        self.robot = robot if robot is not None else FanucRobot(self.cfg)
        self.model = self.robot.model
        self.data = self.model.createData()
        self.fi, self.ft = self.robot.fid["imu"], self.robot.fid["tcp"]
        self.g = np.asarray(self.cfg.gravity, float)
        self.N = np.asarray(self.cfg.drive.N, float)
        self.KJ = np.asarray(self.cfg.drive.KJ, float)

    def series(self, q, dq, ddq) -> dict:
        """Along a joint trajectory (T, n): IMU R (T,3,3), w^b, f^b = R^T (a - g) (T,3), and the
        TCP position / velocity (world)."""
        m, d, fi, ft = self.model, self.data, self.fi, self.ft
        T = len(q)
        out = {"R": np.empty((T, 3, 3)), "w": np.empty((T, 3)), "f": np.empty((T, 3)),
               "p_tcp": np.empty((T, 3)), "v_tcp": np.empty((T, 3))}
        for k in range(T):
            pin.forwardKinematics(m, d, q[k], dq[k], ddq[k])
            R = pin.updateFramePlacement(m, d, fi).rotation
            out["R"][k] = R
            out["w"][k] = pin.getFrameVelocity(m, d, fi, _LOCAL).angular
            out["f"][k] = pin.getFrameClassicalAcceleration(m, d, fi, _LOCAL).linear - self.g @ R
            out["p_tcp"][k] = pin.updateFramePlacement(m, d, ft).translation
            out["v_tcp"][k] = pin.getFrameVelocity(m, d, ft, _LWA).linear
        return out

    def rest_orientation(self, q_m_load, iterations: int = 3) -> np.ndarray:
        """IMU orientation at rest from the motor encoders (load-side scale q_m / N), the static
        spring deflection removed: q = q_m/N - K^-1 G(q) by fixed-point iteration (§5.8)."""
        qm = np.asarray(q_m_load, float)
        q = qm.copy()
        for _ in range(iterations):
            q = qm - self.robot.G(q) / self.KJ
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, q)
        return pin.updateFramePlacement(m, d, self.fi).rotation.copy()

    def tcp_position(self, q) -> np.ndarray:
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, np.asarray(q, float))
        return pin.updateFramePlacement(m, d, self.ft).translation.copy()
