"""Model-layer imports of the ch. 5 arm estimator, kept in one place (issue 13 moves them).

Everything the estimator knows about the robot comes from flexjoint_sim.fanuc (the one YAML):
the nominal drive parameters of Eq. (5.3) and the Pinocchio model for the kinematics of the
accelerometer point (spec 04 §4.2) and the TCP (stage D).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Mapping, Optional

import numpy as np
import pinocchio as pin

from flexjoint_sim.fanuc import FanucConfig, FanucRobot, load_config

__all__ = ["StageANominal", "ArmKinematics", "load_config", "SCALE_S0U", "FanucConfig"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
# spec 04 §13.1 item 4: the S0-U model uncertainty of the estimator's nominal parameters
SCALE_S0U = {"KJ": 0.9, "DJ": 1.2, "Mm": 1.1, "friction": 0.8}


@dataclass(frozen=True, eq=False)
class StageANominal:
    """Nominal per-joint parameters of Eq. (5.3) (diagonal matrices as vectors, motor side).

    Fmc / Dm are the Coulomb level and viscous slope of the motor-side share of the friction:
    the plant splits the LuGre friction F into (1 - r_l/N) F on the motor and r_l F on the load
    (spec 01 §3.4), so the exact-nominal case S0 uses that share of Table B.1's F_c and sigma_2
    (spec 04 §11.1 [Impl], here with the project's split).

    Fms, vs, sigma0m: the same share of Table B.1's breakaway level F_s, its Stribeck velocity and
    its bristle stiffness sigma_0, for the LuGre reading of the friction term (stage_a_friction
    'lugre', stages.lugre_friction; sigma_1 = 0 as in Table B.1); None when the model has no LuGre
    set. The 'friction' scale multiplies every force parameter (F_c, F_s, sigma_0, sigma_2): the
    bristle dynamics stay the plant's and the force is f times it, as for the Coulomb reading."""

    N: np.ndarray
    KJ: np.ndarray
    DJ: np.ndarray
    Mm: np.ndarray
    Dm: np.ndarray
    Fmc: np.ndarray
    Fms: Optional[np.ndarray] = None
    vs: Optional[np.ndarray] = None
    sigma0m: Optional[np.ndarray] = None

    @classmethod
    def from_config(cls, cfg: Optional[FanucConfig] = None, scale: Optional[Mapping[str, float]] = None):
        cfg = cfg if cfg is not None else load_config()
        scale = dict(scale or {})
        bad = set(scale) - {"KJ", "DJ", "Mm", "friction"}
        if bad:
            raise ValueError(f"nominal scale keys {sorted(bad)} unknown; allowed KJ, DJ, Mm, friction")
        d, fr = cfg.drive, cfg.friction
        N = np.array(d.N, float)
        share = 1.0 - np.asarray(d.r_l, float) / N if cfg.friction_enabled else np.zeros(cfg.n)
        f = scale.get("friction", 1.0)
        return cls(N=N, KJ=np.array(d.KJ, float) * scale.get("KJ", 1.0),
                   DJ=np.array(d.DJ, float) * scale.get("DJ", 1.0),
                   Mm=np.array(d.Mm, float) * scale.get("Mm", 1.0),
                   Dm=share * np.asarray(fr.sigma2, float) * f, Fmc=share * np.asarray(fr.Fc, float) * f,
                   Fms=share * np.asarray(fr.Fs, float) * f, vs=np.array(fr.vs, float),
                   sigma0m=share * np.asarray(fr.sigma0, float) * f)

    def scaled(self, **factors) -> "StageANominal":
        return replace(self, **{k: getattr(self, k) * v for k, v in factors.items()})


class ArmKinematics:
    """Pinocchio kinematics of the sensor point and the TCP (spec 04 §4.2 [Impl]: J_p, J_p' q'
    as the point acceleration at q'' = 0, R_a; never hand-written).

    sensor_frame: the accelerometer/IMU frame of the model ("imu", axes = sensor axes);
    tcp_frame: where the Cartesian estimate is reported (stage D)."""

    def __init__(self, cfg: Optional[FanucConfig] = None, sensor_frame: str = "imu", tcp_frame: str = "tcp",
                 robot: Optional[FanucRobot] = None):
        self.cfg = cfg if cfg is not None else load_config()
        self.robot = robot if robot is not None else FanucRobot(self.cfg)
        self.model = self.robot.model
        self.data = self.model.createData()
        self.n = self.model.nv
        for f in (sensor_frame, tcp_frame):
            if f not in self.robot.fid:
                raise ValueError(f"frame {f!r} not in the robot model (frames: {sorted(self.robot.fid)})")
        self.fs, self.ft = self.robot.fid[sensor_frame], self.robot.fid[tcp_frame]
        self.g = np.array(self.cfg.gravity, float)          # g_s, world (seed: [0, 0, -9.8])
        self.joint_names = tuple(self.cfg.joint_names)
        self._zero = np.zeros(self.n)

    def sensor(self, q, dq):
        """(J (6, n) world-aligned [J_p; J_w] of the sensor point, J_p' q' (3,), R_a (3, 3))."""
        m, d, f = self.model, self.data, self.fs
        pin.forwardKinematics(m, d, q, dq, self._zero)
        R = pin.updateFramePlacement(m, d, f).rotation
        jdqd = pin.getFrameClassicalAcceleration(m, d, f, _LWA).linear
        pin.computeJointJacobians(m, d)
        return pin.getFrameJacobian(m, d, f, _LWA), jdqd, R

    def sensor_series(self, Q, dQ):
        """sensor() along a record: (J (T, 6, n), J_p' q' (T, 3), R_a (T, 3, 3)), equal bit for bit
        (test_arm_stages holds it): the same Pinocchio quantities without the per-sample method call
        and tuple, and without updateFramePlacement -- getFrameJacobian already stores
        oMf[frame] = oMi[parent] * placement, the product updateFramePlacement makes, so R_a is read
        from that element (held once: indexing data.oMf per sample costs more than the call saved).
        The offline stage B's hot loop: the Pinocchio calls are most of an arm replay."""
        T, n = Q.shape
        J, jd, R = np.empty((T, 6, n)), np.empty((T, 3)), np.empty((T, 3, 3))
        m, d, f = self.model, self.data, self.fs
        fk, acc = pin.forwardKinematics, pin.getFrameClassicalAcceleration
        jac, fjac = pin.computeJointJacobians, pin.getFrameJacobian
        z = self._zero
        oMf = d.oMf[f]                      # a reference into data (not a copy): updated in place
        for q, v, Jk, ak, Rk in zip(Q, dQ, J, jd, R):
            fk(m, d, q, v, z)
            ak[...] = acc(m, d, f, _LWA).linear
            jac(m, d)
            Jk[...] = fjac(m, d, f, _LWA)
            Rk[...] = oMf.rotation
        return J, jd, R

    def point(self, q, frame: Optional[int] = None):
        """(position (3,), J_p (3, n)) of the sensor point (or frame id) at q."""
        m, d = self.model, self.data
        f = self.fs if frame is None else frame
        pin.forwardKinematics(m, d, q)
        p = pin.updateFramePlacement(m, d, f).translation.copy()
        pin.computeJointJacobians(m, d)
        return p, pin.getFrameJacobian(m, d, f, _LWA)[:3].copy()

    def tcp(self, q, dq, ddq):
        """Stage D: TCP position, linear velocity J q' and acceleration J q'' + J' q' (world)."""
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, q, dq, ddq)
        p = pin.updateFramePlacement(m, d, self.ft).translation.copy()
        v = pin.getFrameVelocity(m, d, self.ft, _LWA).linear.copy()
        a = pin.getFrameClassicalAcceleration(m, d, self.ft, _LWA).linear.copy()
        return p, v, a

    def tcp_series(self, Q, dQ, ddQ):
        T = Q.shape[0]
        P, V, A = np.empty((T, 3)), np.empty((T, 3)), np.empty((T, 3))
        for k in range(T):
            P[k], V[k], A[k] = self.tcp(Q[k], dQ[k], ddQ[k])
        return P, V, A

    def tcp_jacobian(self, q) -> np.ndarray:
        """6 x n TCP Jacobian (world-aligned), for covariance propagation of the TCP estimate."""
        return self.robot.jacobian(q, "tcp")
