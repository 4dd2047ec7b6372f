"""FANUC M-16iB/20 kinematics and rigid-body dynamics: standard DH (spec §6.2) and Pinocchio.

FanucRobot: Pinocchio model from the DH table + payload fused into link 6, frames
flange/payload/imu/tcp; M_l (CRBA), nle / G (RNEA), FK, TCP Jacobian. Seed Section 2.2.3, 2.3.2.
"""
from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np
import pinocchio as pin

from .config import FanucConfig

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


# --------------------------------------------------------------------------------------------
# kinematics helpers (plain numpy, standard DH, spec §6.2)
# --------------------------------------------------------------------------------------------

def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def dh_transform(alpha: float, a: float, theta: float, d: float) -> np.ndarray:
    """Standard DH link transform Rz(theta) Tz(d) Tx(a) Rx(alpha) (spec §6.2), 4x4."""
    T = np.eye(4)
    T[:3, :3] = _rz(theta) @ _rx(alpha)
    T[:3, 3] = [a * math.cos(theta), a * math.sin(theta), d]
    return T


def fk_dh(cfg: FanucConfig, q: Sequence[float]) -> list:
    """Frames 0T_0 ... 0T_n (4x4) by the DH product; independent of Pinocchio (cross-check)."""
    T = np.eye(4)
    T[:3, 3] = cfg.base_xyz
    out = [T.copy()]
    for row, qi, off in zip(cfg.dh, q, cfg.joint_offsets):
        T = T @ dh_transform(row.alpha, row.a, qi + off, row.d)
        out.append(T.copy())
    return out


def _mount_rotation(cfg: FanucConfig) -> np.ndarray:
    """0R6 in the posture where the payload axes equal the world axes (spec §6.3)."""
    q = cfg.q_reference if cfg.payload.mount == "reference" else cfg.q_home
    return fk_dh(cfg, q)[-1][:3, :3]


# --------------------------------------------------------------------------------------------
# rigid-body model (Pinocchio)
# --------------------------------------------------------------------------------------------

class FanucRobot:
    """Load-side rigid-body model of the arm: M_l(q), C(q,dq)dq, G(q), FK and Jacobians.

    Pinocchio joint i rotates about z_{i-1}; link i's inertia (given in DH frame i) is attached
    with the fixed part Tz(d_i)Tx(a_i)Rx(alpha_i). The payload (Table A.1) is fused into link 6.
    `armature` (n,) is added to the diagonal of M (used for the rigid model, M_l + N^2 M_m).
    """

    FRAMES = ("flange", "payload", "imu", "tcp")

    def __init__(self, cfg: FanucConfig, armature: Optional[Sequence[float]] = None):
        self.cfg = cfg
        n = cfg.n
        self.n = n
        self.R_mount = _mount_rotation(cfg)
        m = pin.Model()
        m.name = cfg.robot
        m.gravity = pin.Motion(np.r_[cfg.gravity, 0.0, 0.0, 0.0])
        parent = 0
        prev = pin.SE3(np.eye(3), np.array(cfg.base_xyz, dtype=float))
        m.addFrame(pin.Frame("link_0", 0, prev, pin.FrameType.OP_FRAME))
        self._S = []
        for i, (row, name) in enumerate(zip(cfg.dh, cfg.joint_names)):
            place = prev * pin.SE3(_rz(cfg.joint_offsets[i]), np.zeros(3))
            jid = m.addJoint(parent, pin.JointModelRZ(), place, name,
                             np.full(1, 1e3), np.full(1, 1e3),
                             np.array([cfg.limits.q_min[i]]), np.array([cfg.limits.q_max[i]]))
            S = pin.SE3(_rx(row.alpha), np.array([row.a, 0.0, row.d]))   # Tz(d) Tx(a) Rx(alpha)
            lk = cfg.links[i]
            m.appendBodyToJoint(jid, pin.Inertia(lk.mass, np.array(lk.com), np.array(lk.inertia)), S)
            m.addFrame(pin.Frame(f"link_{i + 1}", jid, S, pin.FrameType.OP_FRAME))
            self._S.append(S)
            prev, parent = S, jid
        j6, S6 = parent, self._S[-1]
        Rp = self.R_mount.T          # payload axes -> frame-6 axes
        P = S6 * pin.SE3(Rp, np.zeros(3))
        if cfg.payload.enabled:
            pl = cfg.payload
            m.appendBodyToJoint(j6, pin.Inertia(pl.mass, np.array(pl.com), np.array(pl.inertia)), P)
        m.addFrame(pin.Frame("flange", j6, S6, pin.FrameType.OP_FRAME))
        m.addFrame(pin.Frame("payload", j6, P, pin.FrameType.OP_FRAME))
        m.addFrame(pin.Frame("imu", j6, P * pin.SE3(np.eye(3), np.array(cfg.imu_point)), pin.FrameType.OP_FRAME))
        m.addFrame(pin.Frame("tcp", j6, P * pin.SE3(np.eye(3), np.array(cfg.tcp_point)), pin.FrameType.OP_FRAME))
        if armature is not None:
            m.armature = np.asarray(armature, dtype=float).copy()
        self.model = m
        self.data = m.createData()
        self.fid = {f.name: i for i, f in enumerate(m.frames)}

    # -- dynamics --------------------------------------------------------------------------
    def M_l(self, q) -> np.ndarray:
        """Joint-space inertia matrix by CRBA (symmetrised)."""
        M = pin.crba(self.model, self.data, np.asarray(q, float))
        return np.triu(M) + np.triu(M, 1).T

    def nle(self, q, dq) -> np.ndarray:
        """C(q,dq) dq + G(q) by RNEA."""
        return pin.nonLinearEffects(self.model, self.data, np.asarray(q, float), np.asarray(dq, float)).copy()

    def G(self, q) -> np.ndarray:
        """Gravity torque vector G(q) by RNEA."""
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, float)).copy()

    def coriolis_dq(self, q, dq) -> np.ndarray:
        """C(q,dq) dq."""
        return self.nle(q, dq) - self.G(q)

    def C(self, q, dq) -> np.ndarray:
        """Coriolis/centrifugal matrix (Pinocchio's Christoffel-consistent choice)."""
        return pin.computeCoriolisMatrix(self.model, self.data, np.asarray(q, float), np.asarray(dq, float)).copy()

    def rnea(self, q, dq, ddq) -> np.ndarray:
        """Inverse dynamics M ddq + C dq + G (incl. armature)."""
        return pin.rnea(self.model, self.data, np.asarray(q, float), np.asarray(dq, float),
                        np.asarray(ddq, float)).copy()

    def aba(self, q, dq, tau) -> np.ndarray:
        """Forward dynamics M^-1 (tau - C dq - G)."""
        return pin.aba(self.model, self.data, np.asarray(q, float), np.asarray(dq, float),
                       np.asarray(tau, float)).copy()

    def kinetic_energy(self, q, dq) -> float:
        return float(pin.computeKineticEnergy(self.model, self.data, np.asarray(q, float), np.asarray(dq, float)))

    def potential_energy(self, q) -> float:
        return float(pin.computePotentialEnergy(self.model, self.data, np.asarray(q, float)))

    # -- kinematics ------------------------------------------------------------------------
    def frame_placement(self, q, frame: str = "tcp") -> pin.SE3:
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
        return pin.updateFramePlacement(self.model, self.data, self.fid[frame]).copy()

    def fk(self, q, frame: str = "tcp"):
        """(position (3,), rotation (3,3)) of `frame` in the world (default: TCP)."""
        T = self.frame_placement(q, frame)
        return T.translation.copy(), T.rotation.copy()

    def jacobian(self, q, frame: str = "tcp") -> np.ndarray:
        """6 x n Jacobian [v; omega] of `frame`'s origin, world axes (LOCAL_WORLD_ALIGNED)."""
        return pin.computeFrameJacobian(self.model, self.data, np.asarray(q, float), self.fid[frame], _LWA).copy()

    @property
    def total_mass(self) -> float:
        return float(sum(I.mass for I in self.model.inertias))
