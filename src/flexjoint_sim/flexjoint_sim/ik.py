"""Inverse kinematics of the FANUC M-16iB/20 TCP (ROS-free): damped least squares on the
Pinocchio model, joint limits checked (spec 01 §6.2; used by cartesian.arm_plan).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class IKError(RuntimeError):
    """A path sample that the arm cannot reach (no convergence, singular Jacobian, joint limit)."""


class ArmIK:
    """Damped-least-squares IK of the TCP position + flange orientation (one 6R arm: the
    solution branch is the one continuously connected to the seed posture).

    Damping (spec 04 §5.6 style): lambda^2 = lambda_max^2 (1 - (s_min / s0)^2) when the smallest
    singular value s_min of J drops below s0, else 0 (plain Newton, quadratic convergence)."""

    def __init__(self, robot, position_frame: str = "tcp", orientation_frame: str = "flange",
                 tol: float = 1e-11, max_iter: int = 100, sigma0: float = 0.05, lambda_max: float = 0.05):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.fp = robot.fid[position_frame]
        self.fo = robot.fid[orientation_frame]
        self.tol, self.max_iter = float(tol), int(max_iter)
        self.sigma0, self.lambda_max = float(sigma0), float(lambda_max)
        m = self.model
        # fixed rotation from the orientation frame to the position frame (same body: link 6)
        if m.frames[self.fp].parentJoint != m.frames[self.fo].parentJoint:
            raise ValueError("ArmIK: position and orientation frames must be on the same link")
        self.q_min = np.array(m.lowerPositionLimit)
        self.q_max = np.array(m.upperPositionLimit)

    def _pose(self, q):
        m, d = self.model, self.data
        pin.framesForwardKinematics(m, d, q)
        return d.oMf[self.fp].translation.copy(), d.oMf[self.fo].rotation.copy()

    def _jac(self, q):
        """6 x n [v of the position point; omega], world axes (FK must be current)."""
        pin.computeJointJacobians(self.model, self.data, q)
        return pin.getFrameJacobian(self.model, self.data, self.fp, _LWA)

    def error(self, q, p_des, R_des) -> np.ndarray:
        p, R = self._pose(q)
        return np.r_[p_des - p, pin.log3(R_des @ R.T)]

    def solve(self, p_des, R_des, q0) -> tuple[np.ndarray, float, int]:
        """(q, |error|, iterations); raises IKError without convergence."""
        q = np.array(q0, dtype=float)
        p_des = np.asarray(p_des, float)
        for it in range(self.max_iter + 1):
            p, R = self._pose(q)
            e = np.r_[p_des - p, pin.log3(R_des @ R.T)]
            err = float(np.linalg.norm(e))
            if err <= self.tol:
                return q, err, it
            J = self._jac(q)
            U, s, Vt = np.linalg.svd(J)
            smin = s[-1]
            lam2 = 0.0 if smin >= self.sigma0 else self.lambda_max ** 2 * (1 - (smin / self.sigma0) ** 2)
            dq = Vt.T @ ((s / (s * s + lam2)) * (U.T @ e))
            q = q + dq
        raise IKError(f"IK did not converge: |e| = {err:.3e} after {self.max_iter} iterations "
                      f"(target {p_des.tolist()}, s_min {smin:.3e})")

    def rates(self, q, v, w, a, dw, min_sigma: float = 1e-3):
        """Exact joint velocity and acceleration: J dq = [v; w], J ddq = [a; dw] - dJ dq."""
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, q)
        J = self._jac(q)
        s = np.linalg.svd(J, compute_uv=False)
        if s[-1] < min_sigma:
            raise IKError(f"Jacobian near-singular (s_min = {s[-1]:.2e}) at q = {np.round(q, 4).tolist()}")
        dq = np.linalg.solve(J, np.r_[v, w])
        pin.forwardKinematics(m, d, q, dq, np.zeros_like(q))
        pin.updateFramePlacement(m, d, self.fp)
        drift = pin.getFrameClassicalAcceleration(m, d, self.fp, _LWA)
        ddq = np.linalg.solve(J, np.r_[a, dw] - np.r_[drift.linear, drift.angular])
        return dq, ddq, float(s[-1])

    def trajectory(self, path, q_seed) -> dict:
        """IK along a TcpPath, warm-started from the previous sample (from q_seed at k = 0)."""
        Ns, n = len(path), self.model.nq
        q = np.zeros((Ns, n))
        dq, ddq = np.zeros((Ns, n)), np.zeros((Ns, n))
        res = np.zeros(Ns)
        smin = np.full(Ns, np.inf)
        qk = np.array(q_seed, dtype=float)
        prev = None
        for k in range(Ns):
            key = (path.p[k].tobytes(), path.R[k].tobytes())
            moving = np.any(path.v[k]) or np.any(path.w[k]) or np.any(path.a[k]) or np.any(path.dw[k])
            if key != prev or k == 0:
                qk, res[k], _ = self.solve(path.p[k], path.R[k], qk)
                prev = key
            else:
                res[k] = res[k - 1]
            q[k] = qk
            if moving or k == 0:
                dq[k], ddq[k], smin[k] = self.rates(qk, path.v[k], path.w[k], path.a[k], path.dw[k])
            else:
                smin[k] = smin[k - 1]
        return {"q": q, "dq": dq, "ddq": ddq, "residual": res, "sigma_min": smin}


def check_joint_limits(q, q_min, q_max, margin: float = 0.0) -> list:
    """[(joint, value, bound)] of every joint leaving [q_min + margin, q_max - margin]."""
    q = np.atleast_2d(q)
    bad = []
    for i in range(q.shape[1]):
        lo, hi = q[:, i].min(), q[:, i].max()
        if lo < q_min[i] + margin:
            bad.append((i + 1, float(lo), float(q_min[i])))
        if hi > q_max[i] - margin:
            bad.append((i + 1, float(hi), float(q_max[i])))
    return bad
