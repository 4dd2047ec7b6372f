"""Model-layer imports of the ch. 5 arm estimator, kept in one place (issue 13 moves them).

Everything the estimator knows about the robot comes from flexjoint_sim.fanuc (the one YAML):
the nominal drive parameters of Eq. (5.3) and the Pinocchio model for the kinematics of the
accelerometer point (spec 04 §4.2) and the TCP (stage D).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from typing import Mapping, Optional

import numpy as np
import pinocchio as pin

from flexjoint_sim.fanuc import FanucConfig, FanucRobot, load_config

from ..batch import HAVE_NUMBA, _njit

__all__ = ["StageANominal", "ArmKinematics", "RevoluteChain", "load_config", "SCALE_S0U", "FanucConfig"]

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
                 robot: Optional[FanucRobot] = None, batched: bool = True):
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
        # None when the sensor's chain has a joint other than 1-DOF revolute: Pinocchio per sample
        self.chain = RevoluteChain.of(self.model, self.fs) if batched else None
        self._chain_checked = False

    def sensor(self, q, dq):
        """(J (6, n) world-aligned [J_p; J_w] of the sensor point, J_p' q' (3,), R_a (3, 3))."""
        m, d, f = self.model, self.data, self.fs
        pin.forwardKinematics(m, d, q, dq, self._zero)
        R = pin.updateFramePlacement(m, d, f).rotation
        jdqd = pin.getFrameClassicalAcceleration(m, d, f, _LWA).linear
        pin.computeJointJacobians(m, d)
        return pin.getFrameJacobian(m, d, f, _LWA), jdqd, R

    def sensor_series(self, Q, dQ):
        """sensor() along a record: (J (T, 6, n), J_p' q' (T, 3), R_a (T, 3, 3)). The offline stage
        B's hot loop: per-sample Pinocchio calls were most of an arm replay (bench_arm compares). With
        batched (the default) and a chain of 1-DOF revolute joints, the same model is evaluated for
        all samples at once (RevoluteChain, equal to Pinocchio to rounding: test_arm_stages);
        otherwise sensor_series_pinocchio."""
        if self.chain is not None and not self._chain_checked:
            self._chain_checked = True
            if not self.chain.agrees(self.model, self.fs):          # a guard: the whitelist should hold
                warnings.warn("RevoluteChain disagrees with Pinocchio on this model: stage B's kinematics "
                              "fall back to Pinocchio per sample", RuntimeWarning, stacklevel=2)
                self.chain = None
        if self.chain is not None:
            return self.chain.series(Q, dQ)
        return self.sensor_series_pinocchio(Q, dQ)

    def sensor_series_pinocchio(self, Q, dQ):
        """sensor() along a record with Pinocchio per sample, equal bit for bit to sensor()
        (test_arm_stages holds it), without the per-sample method call and tuple, and without
        updateFramePlacement -- getFrameJacobian already stores oMf[frame] = oMi[parent] *
        placement, the product updateFramePlacement makes, so R_a is read from that element (held
        once: indexing data.oMf per sample costs more than the call saved)."""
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


@_njit
def _chain_pass(Q, dQ, iq, iv, R0, p0, ax, Rf, pf, J, jd, Rout):
    """RevoluteChain.series per sample, compiled (the joints of the chain in order, each the
    parent of the next; c = 0 is the root; joint j's angle is Q[:, iq[j]], its rate dQ[:, iv[j]]).
    Writes J (T, 6, nv), jd (T, 3), Rout (T, 3, 3)."""
    T, nj = Q.shape[0], iv.shape[0]
    R = np.zeros((nj + 1, 3, 3))
    p, w, v, z = np.zeros((nj + 1, 3)), np.zeros((nj + 1, 3)), np.zeros((nj + 1, 3)), np.zeros((nj + 1, 3))
    for r in range(3):
        R[0, r, r] = 1.0
    Rb, E = np.empty((3, 3)), np.empty((3, 3))
    pF, vF, d, u, wz = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    J[...] = 0.0
    for k in range(T):
        for j in range(nj):
            c = j + 1
            for r in range(3):                                   # oMi = oM_parent jointPlacement
                p[c, r] = p[j, r] + R[j, r, 0] * p0[j, 0] + R[j, r, 1] * p0[j, 1] + R[j, r, 2] * p0[j, 2]
                for s in range(3):
                    Rb[r, s] = R[j, r, 0] * R0[j, 0, s] + R[j, r, 1] * R0[j, 1, s] + R[j, r, 2] * R0[j, 2, s]
            for r in range(3):
                d[r] = p[c, r] - p[j, r]
            _cross3(w[j], d, u)
            qd = dQ[k, iv[j]]
            for r in range(3):
                v[c, r] = v[j, r] + u[r]
                z[c, r] = Rb[r, 0] * ax[j, 0] + Rb[r, 1] * ax[j, 1] + Rb[r, 2] * ax[j, 2]
                w[c, r] = w[j, r] + z[c, r] * qd
            _axis_rotation(ax[j], Q[k, iq[j]], E)                  # exp(a q), Rodrigues
            for r in range(3):
                for s in range(3):
                    R[c, r, s] = Rb[r, 0] * E[0, s] + Rb[r, 1] * E[1, s] + Rb[r, 2] * E[2, s]
        for r in range(3):                                       # the frame on the last joint
            pF[r] = p[nj, r] + R[nj, r, 0] * pf[0] + R[nj, r, 1] * pf[1] + R[nj, r, 2] * pf[2]
            d[r] = pF[r] - p[nj, r]
            for s in range(3):
                Rout[k, r, s] = R[nj, r, 0] * Rf[0, s] + R[nj, r, 1] * Rf[1, s] + R[nj, r, 2] * Rf[2, s]
        _cross3(w[nj], d, u)
        for r in range(3):
            vF[r] = v[nj, r] + u[r]
            jd[k, r] = 0.0
        for j in range(nj):
            c, col = j + 1, iv[j]
            for r in range(3):
                d[r] = pF[r] - p[c, r]
            _cross3(z[c], d, u)                                  # J_p column z x (p_f - p_i)
            for r in range(3):
                J[k, r, col] = u[r]
                J[k, 3 + r, col] = z[c, r]
            qd = dQ[k, col]                                      # (w x z) x r + z x (v_f - v_i)
            _cross3(w[c], z[c], wz)
            _cross3(wz, d, u)
            for r in range(3):
                jd[k, r] += qd * u[r]
                d[r] = vF[r] - v[c, r]
            _cross3(z[c], d, u)
            for r in range(3):
                jd[k, r] += qd * u[r]


@_njit
def _cross3(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@_njit
def _axis_rotation(a, q, E):
    """E = I + sin q [a]x + (1 - cos q) [a]x^2 = cos q I + sin q [a]x + (1 - cos q) a a^T."""
    sq, cq = np.sin(q), np.cos(q)
    for r in range(3):
        for s in range(3):
            E[r, s] = (1.0 - cq) * a[r] * a[s]
        E[r, r] += cq
    E[0, 1] -= sq * a[2]
    E[1, 0] += sq * a[2]
    E[0, 2] += sq * a[1]
    E[2, 0] -= sq * a[1]
    E[1, 2] -= sq * a[0]
    E[2, 1] += sq * a[0]


class RevoluteChain:
    """A Pinocchio model's chain from the root to one frame, evaluated along a whole record at once.

    Pinocchio's Python API takes one configuration per call, so a 5 s record at 1 kHz is 5000 x 4
    calls whose binding overhead, not arithmetic, was most of an offline arm replay (bench_arm).
    For a chain of 1-DOF revolute joints (each joint's motion subspace a unit rotation axis,
    constant in its frame: RX, RY, RZ, RevoluteUnaligned) the quantities of ArmKinematics.sensor
    have short closed forms over Pinocchio's own joint placements, axes and frame placement
    (nothing is taken from anywhere else), evaluated by one compiled pass (_chain_pass):
      oMi = oM_parent * jointPlacement_i * exp(a_i q_i);  z_i = world axis of joint i;
      J_p[:, i] = z_i x (p_f - p_i),  J_w[:, i] = z_i  (LOCAL_WORLD_ALIGNED);
      w_i = w_parent + z_i qd_i,  v_i = v_parent + w_parent x (p_i - p_parent);
      J_p' q' = sum_i qd_i [(w_i x z_i) x (p_f - p_i) + z_i x (v_f - v_i)],
    the frame's classical acceleration at q'' = 0 (getFrameClassicalAcceleration, LWA). Equal to
    the per-sample Pinocchio calls to rounding (test_arm_stages: 1e-12 of each quantity's scale).
    Needs numba (without it, of() declines and ArmKinematics uses Pinocchio per sample). The
    placements are read once, at of(): a model edited afterwards needs a new chain."""

    # joint types whose motion is a rotation about a constant axis through the joint frame's origin,
    # with nq = nv = 1 (composite, helical, mimic, unbounded and the rest take Pinocchio per sample)
    REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")

    def __init__(self, iq, iv, R0, p0, axes, frame_placement, nq, nv):
        self.iq, self.iv, self.R0, self.p0, self.axes = iq, iv, R0, p0, axes
        self.Rf, self.pf = frame_placement
        self.nq, self.nv = nq, nv

    @classmethod
    def of(cls, model, frame_id: int) -> Optional["RevoluteChain"]:
        """The chain to frame_id, or None when a joint of it is not one of REVOLUTE or numba is
        missing."""
        if not HAVE_NUMBA:
            return None
        data = model.createData()
        pin.forwardKinematics(model, data, pin.neutral(model))
        frame = model.frames[frame_id]
        support = list(model.supports[frame.parentJoint])             # root ... parent joint, a path
        iq, iv, R0, p0, axes = [], [], [], [], []
        for prev, i in zip(support, support[1:]):                     # [0] is the universe
            if model.joints[i].shortname() not in cls.REVOLUTE or model.parents[i] != prev:
                return None
            S = np.asarray(data.joints[i].S, float).ravel()             # [linear; angular]
            if np.any(S[:3] != 0.0) or abs(np.linalg.norm(S[3:]) - 1.0) > 1e-12:
                return None
            M = model.jointPlacements[i]
            iq.append(model.idx_qs[i])
            iv.append(model.idx_vs[i])
            R0.append(M.rotation)
            p0.append(M.translation)
            axes.append(S[3:])
        P = frame.placement
        f = lambda x, shape: np.ascontiguousarray(np.reshape(np.array(x, float), shape))  # noqa: E731
        nj = len(iv)
        chain = cls(np.array(iq, np.int64), np.array(iv, np.int64), f(R0, (nj, 3, 3)), f(p0, (nj, 3)),
                    f(axes, (nj, 3)), (f(P.rotation, (3, 3)), f(P.translation, (3,))), model.nq, model.nv)
        return chain

    def agrees(self, model, frame_id: int) -> bool:
        """The chain against the straightforward Pinocchio calls at one random state (ArmKinematics
        asks once, at its first sensor_series, not at construction: the live node never needs the
        kernel loaded)."""
        rng = np.random.default_rng(0)
        q = pin.integrate(model, pin.neutral(model), rng.uniform(-np.pi, np.pi, model.nv))   # seeded, any joint type
        v = rng.standard_normal(model.nv)
        d, L = model.createData(), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        pin.forwardKinematics(model, d, q, v, np.zeros(model.nv))
        R = pin.updateFramePlacement(model, d, frame_id).rotation
        a = pin.getFrameClassicalAcceleration(model, d, frame_id, L).linear
        pin.computeJointJacobians(model, d)
        J = pin.getFrameJacobian(model, d, frame_id, L)
        got = self.series(q[None], v[None])
        return all(np.allclose(x[0], y, rtol=0, atol=1e-9 * max(1.0, np.abs(y).max()))
                   for x, y in zip(got, (J, a, R)))

    def series(self, Q, dQ):
        """(J (T, 6, nv), J_p' q' (T, 3), R_f (T, 3, 3)) of the frame, as ArmKinematics.sensor."""
        Q, dQ = np.ascontiguousarray(Q, float), np.ascontiguousarray(dQ, float)
        T = Q.shape[0]
        if Q.shape != (T, self.nq) or dQ.shape != (T, self.nv):         # the kernel does not bound-check
            raise ValueError(f"RevoluteChain.series: Q (T, {self.nq}) and dQ (T, {self.nv}) expected, "
                             f"got {Q.shape} and {dQ.shape}")
        J, jd, R = np.empty((T, 6, self.nv)), np.empty((T, 3)), np.empty((T, 3, 3))
        _chain_pass(Q, dQ, self.iq, self.iv, self.R0, self.p0, self.axes, self.Rf, self.pf, J, jd, R)
        return J, jd, R
