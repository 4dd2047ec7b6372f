"""The live estimator step (ArmEstimator.step) as compiled kernels around the Pinocchio call.

Per sample, for 6 joints (spec 04 §3, §5-§8.4):
  _front   stage A, Eq. (5.3) (the arithmetic of stages.RoughEstimator), and the §6.3 causal
           low-passes of qd^o, f_a, omega_g (stages.LowPass)
  Pinocchio  J, J_p' q', R_a of the sensor point (model.ArmKinematics.sensor)
  _vel     V2 / V4 only: the gyro velocity problem (5.26), then Pinocchio again at that velocity
  _back    stage B, Eq. (5.15) (stages.idk_sample, the arithmetic of the offline pass), and stage C:
           the n per-joint filters of §7.1 (batch._gain / _correct_cov / _predict_cov, as the
           offline forward pass arm.em._kf_em) with, mode online, the §8.4 one-step maximisation
           and exponential averaging (the arithmetic of online.OnlineMaximisation)
Why: the numpy path (RoughEstimator, LowPass, StageB, the stacked 12-state DiscreteKalmanFilter)
spends ~130 us (online_fix) / ~230 us (online) per sample in Python calls on 6-vectors and 2x2
blocks. The Python classes stay as the reference the kernels are tested against
(test_arm_live) and run where numba is not installed (flexjoint_estimation.batch.HAVE_NUMBA).
The stacked filter and the per-joint one are the same filter (spec §7.1 [Derived]); the kernels
round differently from the 12 x 12 BLAS products (~1e-16 relative per step).
"""
from __future__ import annotations

import numpy as np

from .. import batch
from ..kalman import as_covariance
from .em import kinematic_model
from .stages import _butter, idk_sample, signal

__all__ = ["LiveKernels", "warm_up"]

_njit = batch._njit

# rows of the per-joint constant table `par`
_N, _MM, _DM, _FMC, _KJ, _A, _B = range(7)
# slots of the per-joint covariance table `cov` (n, 4, m, m)
_M, _Z, _ZP, _Q = range(4)


@_njit
def _biquads(coef, s0, S, z, x, y, first):
    """y = the cascade of sections s0 .. s0+S-1 of coef (rows b0 b1 b2 a0 a1 a2 zi0 zi1) over the
    vector x, state z (S, 2, >= len(x)); first: start in steady state at x (LowPass.__call__)."""
    nx = x.shape[0]
    if first:
        for s in range(S):
            for j in range(nx):
                z[s, 0, j] = coef[s0 + s, 6] * x[j]
                z[s, 1, j] = coef[s0 + s, 7] * x[j]
    for j in range(nx):
        yj = x[j]
        for s in range(S):
            c = coef[s0 + s]
            out = c[0] * yj + z[s, 0, j]
            z[s, 0, j] = c[1] * yj - c[4] * out + z[s, 1, j]
            z[s, 1, j] = c[2] * yj - c[5] * out
            yj = out
        y[j] = yj


@_njit
def _front(q_m, dq_m, tau_m, ddq_m, f_a, w_g, first, use_ddq, dt, par, coef, SA, SL, zA, zV, zF, zG, vec, out):
    """Stage A + the causal low-passes. vec rows: delta, q_o(k-1), qd_m(k-1), tau_J scratch;
    out rows: q_o, qd^o, qd_f, f_f (3), omega_f (3)."""
    n = q_m.shape[0]
    tJ = vec[3]
    for j in range(n):
        if use_ddq:
            dd = ddq_m[j]
        else:                                     # encoder acceleration (backward difference)
            dd = 0.0 if first else (dq_m[j] - vec[2, j]) / dt
            vec[2, j] = dq_m[j]
        tJ[j] = par[_N, j] * (tau_m[j] - par[_MM, j] * dd - par[_DM, j] * dq_m[j] - par[_FMC, j] * np.sign(dq_m[j]))
    _biquads(coef, 0, SA, zA, tJ[:n], tJ[:n], first)
    for j in range(n):
        if first:
            vec[0, j] = tJ[j] / par[_KJ, j]        # static deflection (spec §3.2 [Impl])
        else:
            vec[0, j] = par[_A, j] * vec[0, j] + par[_B, j] * tJ[j]
        q_o = q_m[j] / par[_N, j] - vec[0, j]
        out[1, j] = 0.0 if first else (q_o - vec[1, j]) / dt
        vec[1, j] = q_o
        out[0, j] = q_o
    _biquads(coef, SA, SL, zV, out[1, :n], out[2, :n], first)
    _biquads(coef, SA, SL, zF, f_a, out[3, :3], first)
    _biquads(coef, SA, SL, zG, w_g, out[4, :3], first)


@_njit
def _vel(J, R, out, sigma0, lambda_max, n):
    """V2 / V4 step 1, Eq. (5.26): out[5] = the gyro-refined velocity at out[2] (qd_f), world rate R omega_f."""
    Jw = np.empty((3, n))
    w = np.empty(3)
    for i in range(3):
        for j in range(n):
            Jw[i, j] = J[3 + i, j]
        w[i] = R[i, 0] * out[4, 0] + R[i, 1] * out[4, 1] + R[i, 2] * out[4, 2]
    idk_sample(Jw, w, out[2, :n].copy(), sigma0, lambda_max, np.empty(3), out[5, :n])


@_njit
def _floor_spd(P, floor):
    """arm.em.floor_spd in place (the rare path: an adapted Q below the eigenvalue floor)."""
    m = P.shape[0]
    S = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            S[i, j] = 0.5 * (P[i, j] + P[j, i])
    w, V = np.linalg.eigh(S)
    if w[0] >= floor:
        P[:, :] = S
        return
    for i in range(m):
        for j in range(m):
            s = 0.0
            for l in range(m):
                s += V[i, l] * max(w[l], floor) * V[j, l]
            P[i, j] = s
    return


@_njit
def _back(J, jd, R, out, vrow, first, use_acc, adapt, cfg, gb, dqhat, X, cov, Rv, mod):
    """Stage B (accel variants) and stage C of one sample. cfg: dt, sigma0, lambda_max, N_Q, N_R,
    floor, r_floor; gb rows: g_s, accelerometer bias; X (n, m) the priors x_k|k-1; cov the M, Z,
    Z(k-1), Q blocks; Rv the R; mod rows: A (m x m), B_u. Returns (3, n): q, qd (or the velocity
    used), qdd (NaN without the accelerometer)."""
    dt, sigma0, lambda_max, N_Q, N_R, floor, r_floor = cfg[0], cfg[1], cfg[2], cfg[3], cfg[4], cfg[5], cfg[6]
    n, m = X.shape
    v = out[vrow, :n]
    res = np.empty((3, n))
    qdd = res[2]
    if use_acc:
        A3 = np.empty((3, n))
        b = np.empty(3)
        d = np.empty(n)
        for i in range(3):
            for j in range(n):
                A3[i, j] = J[i, j]
            b[i] = R[i, 0] * (out[3, 0] - gb[1, 0]) + R[i, 1] * (out[3, 1] - gb[1, 1]) + \
                R[i, 2] * (out[3, 2] - gb[1, 2]) + gb[0, i] - jd[i]          # Eqs. (5.16), (5.14)
        if first:
            for j in range(n):
                dqhat[j] = v[j]                   # spec §5.4 [Impl] qd_hat(0-) = qd^o(0)
        for j in range(n):
            d[j] = (v[j] - dqhat[j]) / dt
        idk_sample(A3, b, d, sigma0, lambda_max, np.empty(3), qdd)
        for j in range(n):
            dqhat[j] = dqhat[j] + qdd[j] * dt
    else:
        for j in range(n):
            qdd[j] = np.nan
    Ad = mod[:m]
    Cd = np.zeros((1, m))
    Cd[0, 0] = 1.0
    zmn, CM, S, L, Kt = np.zeros((1, m)), np.empty((1, m)), np.empty((1, 1)), np.zeros((1, 1)), np.empty((1, m))
    Rm = np.empty((1, 1))
    zn, AZ, Mn = np.zeros((m, m)), np.empty((m, m)), np.empty((m, m))
    x = np.empty(m)
    dx = np.empty(m)
    AZp, lag, Qo = np.empty((m, m)), np.empty((m, m)), np.empty((m, m))
    K = np.empty(m)
    for i in range(n):
        u = qdd[i] if m == 2 else v[i]
        xo = X[i]
        if first:
            xo[0] = out[0, i]
            if m == 2:
                xo[1] = v[i]
        M, Z, Zp, Q = cov[i, _M], cov[i, _Z], cov[i, _ZP], cov[i, _Q]
        Rm[0, 0] = Rv[i]
        y = out[0, i]
        innov = y - xo[0]
        if not batch._gain(Cd, M, Rm, zmn, CM, S, L, Kt):
            raise ValueError("live step: innovation covariance not positive definite")
        for j in range(m):
            x[j] = xo[j] + innov * Kt[0, j]                       # Eq. (3.10a)
        batch._correct_cov(M, CM, Kt, Z)
        for a in range(m):                                        # symmetric Z before the hook
            for c in range(a + 1, m):
                s = 0.5 * (Z[a, c] + Z[c, a])
                Z[a, c] = s
                Z[c, a] = s
        R_next = Rv[i]
        if adapt:                                                 # Eqs. (5.24)-(5.25), per joint
            r = y - x[0]
            Ro = r * r + Z[0, 0]
            R_next = max(Rv[i] + (Ro - Rv[i]) / N_R, r_floor)
            if not first:
                Sg = M[0, 0] + Rv[i]
                for a in range(m):
                    K[a] = M[a, 0] / Sg
                    dx[a] = x[a] - xo[a]
                for a in range(m):
                    for c in range(m):
                        s = 0.0
                        for l in range(m):
                            s += Ad[a, l] * Zp[l, c]
                        AZp[a, c] = s
                for a in range(m):
                    for c in range(m):
                        lag[a, c] = AZp[a, c] - K[a] * AZp[0, c]
                for a in range(m):
                    for c in range(m):
                        lAT_ac = 0.0
                        lAT_ca = 0.0
                        aza = 0.0
                        for l in range(m):
                            lAT_ac += lag[a, l] * Ad[c, l]
                            lAT_ca += lag[c, l] * Ad[a, l]
                            aza += AZp[a, l] * Ad[c, l]
                        Qo[a, c] = dx[a] * dx[c] + Z[a, c] - lAT_ca - lAT_ac + aza
        batch._predict_cov(Ad, Q, zn, Z, AZ, Mn)                  # M(k+1) with Q(k), Eq. (3.11b)
        for a in range(m):                                        # x^o(k+1) = A x + B_u u, (3.10b)
            s = mod[m, a] * u
            for c in range(m):
                s += Ad[a, c] * x[c]
            xo[a] = s
        for a in range(m):
            for c in range(m):
                Zp[a, c] = Z[a, c]
                M[a, c] = Mn[a, c]
        Rv[i] = R_next
        if adapt and not first:
            for a in range(m):
                for c in range(m):
                    Qo[a, c] = Q[a, c] + (Qo[a, c] - Q[a, c]) / N_Q
            for a in range(m):
                for c in range(m):
                    Q[a, c] = 0.5 * (Qo[a, c] + Qo[c, a])
            if m == 2:                                            # smallest eigenvalue, closed form
                h = 0.5 * (Q[0, 0] + Q[1, 1])
                lo = h - np.sqrt(max(h * h - (Q[0, 0] * Q[1, 1] - Q[0, 1] ** 2), 0.0))
            else:
                lo = Q[0, 0]
            if lo < floor:
                _floor_spd(Q, floor)
        res[0, i] = x[0]
        res[1, i] = x[1] if m == 2 else v[i]
    return res


def _sections(fc_hz, dt, order):
    """Rows b0 b1 b2 a0 a1 a2 zi0 zi1 of LowPass's biquads (none when the filter is off)."""
    if fc_hz is None or not fc_hz > 0:
        return np.zeros((0, 8))
    sos = _butter(fc_hz, dt, order)
    return np.hstack([sos, signal.sosfilt_zi(sos)])


class LiveKernels:
    """State and constants of the compiled live step (ArmEstimator's engine with numba)."""

    def __init__(self, s, nom, kin, covs):
        n = len(nom.N)
        self.s, self.kin, self.n = s, kin, n
        c = nom.DJ / s.dt
        self.par = np.ascontiguousarray(np.array([nom.N, nom.Mm, nom.Dm, nom.Fmc, nom.KJ, c / (c + nom.KJ),
                                                  1.0 / (c + nom.KJ)], float))
        cA, cL = _sections(s.stage_a_lpf_hz, s.dt, s.lpf_order), _sections(s.lpf_online_hz, s.dt, s.lpf_order)
        self.coef = np.ascontiguousarray(np.vstack([cA, cL]))
        self.SA, self.SL = cA.shape[0], cL.shape[0]
        w = max(n, 3)
        self.zA, self.zV = np.zeros((max(self.SA, 1), 2, n)), np.zeros((max(self.SL, 1), 2, n))
        self.zF, self.zG = np.zeros((max(self.SL, 1), 2, 3)), np.zeros((max(self.SL, 1), 2, 3))
        self.vec = np.zeros((4, w))
        self.out = np.zeros((6, w))
        self.use_acc = s.sensor_config in ("accel", "imu")
        self.use_gyr = s.sensor_config in ("gyro", "imu")
        self.vrow = 5 if self.use_gyr else 2
        m = s.order
        self.adapt = s.mode == "online"
        self.cfg = np.array([s.dt, s.dls_sigma0, s.dls_lambda_max, s.N_Q, s.N_R, 1e-16, 1e-16])
        if self.adapt and not (s.N_Q >= 1 and s.N_R >= 1):
            raise ValueError("N_Q and N_R must be >= 1 (spec §8.4)")
        self.gb = np.array([kin.g, np.zeros(3)], float)
        A1, B1, _ = kinematic_model(s.dt, m)
        self.mod = np.ascontiguousarray(np.vstack([A1, B1[:, 0]]))
        self.dqhat = np.zeros(n)
        self.X = np.zeros((n, m))
        self.cov = np.zeros((n, 4, m, m))
        self.Rv = np.zeros(n)
        for i, cv in enumerate(covs):            # validated as the stacked filter's constructor does
            self.cov[i, _Q] = as_covariance(cv.Q, m, "Q")
            self.cov[i, _M] = as_covariance(cv.P1, m, "M")
            self.Rv[i] = as_covariance(cv.R, 1, "R")[0, 0]
        self._z3 = np.zeros(3)
        self._span = 1
        self.first = True

    def step(self, q_m, dq_m, tau_m, ddq_m, f_a, omega_g):
        s, kin, first = self.s, self.kin, self.first
        f = np.asarray(f_a, float) if self.use_acc else self._z3
        w = np.asarray(omega_g, float) if self.use_gyr else self._z3
        use_ddq = s.qdd_m_source == "desired"
        dd = np.asarray(ddq_m, float) if use_ddq else self._z3
        out = self.out
        h = s.dt * self._span                     # the differences' span: > dt just after a gap
        self._span = 1
        _front(np.asarray(q_m, float), np.asarray(dq_m, float), np.asarray(tau_m, float), dd, f, w, first,
               use_ddq, h, self.par, self.coef, self.SA, self.SL, self.zA, self.zV, self.zF, self.zG,
               self.vec, out)
        n = self.n
        q_o = out[0, :n]
        J, jd, R = kin.sensor(q_o, out[2, :n])
        if self.use_gyr:
            _vel(J, R, out, s.dls_sigma0, s.dls_lambda_max, n)
            if self.use_acc:                     # J_p' q' at the refined velocity (V4)
                J, jd, R = kin.sensor(q_o, out[5, :n])
        res = _back(J, jd, R, out, self.vrow, first, self.use_acc, self.adapt, self.cfg, self.gb, self.dqhat,
                    self.X, self.cov, self.Rv, self.mod)
        self.first = False
        self._u = res[2].copy() if self.s.order == 2 else out[self.vrow, :n].copy()
        return res[0], res[1], res[2]

    def coast(self, m: int) -> None:
        """m samples lost (ArmEstimator.coast): prediction only, Eqs. (3.10b)/(3.11b) with the last
        input, as kalman.DiscreteKalmanFilter.predict_only; stage A's and B's filters hold, stage A's
        next differences span the gap and stage B's running sum goes on at the last acceleration
        (stages.RoughEstimator.coast, StageB.coast).
        Numpy, not compiled: it runs once per gap."""
        if self.first:
            return
        n, dt = self.n, self.s.dt
        self._span += m                           # stage A's next differences span the gap
        if self.use_acc:
            self.dqhat += self._u * (m * dt)
        mm = self.s.order
        A, Bu = self.mod[:mm], self.mod[mm]
        for i in range(n):
            M, Z, Zp, Q = self.cov[i, _M], self.cov[i, _Z], self.cov[i, _ZP], self.cov[i, _Q]
            for _ in range(m):
                x = self.X[i].copy()              # the prior is the estimate: no correction
                Z[...] = M
                Zp[...] = M
                self.X[i] = A @ x + Bu * self._u[i]
                M[...] = A @ M @ A.T + Q

    def posterior(self):
        """(var_q, var_dq) of the last estimate: the diagonal of each joint's Z (var_dq NaN, order 1)."""
        Z = self.cov[:, _Z]
        return Z[:, 0, 0].copy(), (Z[:, 1, 1].copy() if self.s.order == 2 else np.full(self.n, np.nan))


def warm_up() -> None:
    """Compile (or load from numba's cache) the live kernels for the 6-joint accel, imu and gyro steps,
    and the offline stage B's (the batched sensor kinematics and the per-sample solve)."""
    if not batch.HAVE_NUMBA:
        return
    from .estimator import ArmEstimator, ArmSettings
    from .model import ArmKinematics, StageANominal, load_config
    cfg = load_config()
    nom, kin = StageANominal.from_config(cfg), ArmKinematics(cfg)
    z = np.zeros(len(nom.N))
    from .stages import stage_b                # offline: the batched kinematics and stage B's pass
    Z = np.zeros((2, len(nom.N)))
    stage_b(kin, Z, Z, np.zeros((2, 3)), np.zeros((2, 3)), 1e-3, use_gyro=True)
    for sc in ("accel", "imu", "gyro"):
        for mode in ("online", "online_fix"):
            e = ArmEstimator(ArmSettings(mode=mode, sensor_config=sc), nom, kin)
            for _ in range(2):
                e.step(cfg.q_home * nom.N, z, z, None, -np.asarray(kin.g, float), np.zeros(3))
