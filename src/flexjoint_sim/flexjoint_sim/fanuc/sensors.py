"""FANUC truth-plant sensors (seed App. A.4, spec §6.4/§6.6.2): motor encoders, IMU, CompuGauge,
PSD and the ground truth, sampled from the plant state at every 1 kHz tick.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
import pinocchio as pin

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_LOCAL = pin.ReferenceFrame.LOCAL


@dataclass(eq=False, slots=True)
class GroundTruth:
    t: float
    q_l: np.ndarray
    dq_l: np.ndarray
    ddq_l: np.ndarray
    q_m: np.ndarray
    dq_m: np.ndarray
    z: np.ndarray
    tcp_position: np.ndarray
    tcp_rotation: np.ndarray      # world <- TCP (= payload axes)
    tcp_velocity: np.ndarray      # world
    imu_position: np.ndarray
    imu_rotation: np.ndarray      # world <- IMU
    tcp_angular_velocity: np.ndarray = None   # world


@dataclass(eq=False, slots=True)
class Measurement:
    """One 1 kHz sample. Encoder fields motor side; *_load = divided by N (JointState scale)."""

    t: float
    step: int
    q_m: np.ndarray
    dq_m: np.ndarray
    q_m_load: np.ndarray
    dq_m_load: np.ndarray
    imu_gyro: np.ndarray          # rad/s, IMU axes
    imu_accel: np.ndarray         # specific force, m/s^2, IMU axes
    cg_position: np.ndarray       # latest delivered CompuGauge TCP position (NaN before the first)
    cg_stamp: float               # sample time of cg_position (NaN before the first)
    cg_new: bool                  # a new CompuGauge sample was delivered at this tick
    psd_xz: Optional[np.ndarray]  # (markers, 2) PSD marker coordinates, None when disabled
    tau_m: np.ndarray             # motor torque applied over the last interval (after limits)
    saturated: np.ndarray         # bool (n,) torque limit active
    brakes: np.ndarray            # bool (n,) motor shaft locked
    tripped: bool                 # over-speed trip engaged
    truth: GroundTruth


class ArmSensors:
    """Mixin of FlexibleArm: the sensor model over the plant's state (no state of its own)."""

    # -- sensors (seed App. A.4, spec §6.4/§6.6.2) ---------------------------------------------
    def _sense(self):
        n, x = self.n, self._x
        si = self._si
        xc = x[:4 * n].copy()
        qm, ql, dqm, dql = xc[:n], xc[n:2 * n], xc[2 * n:3 * n], xc[3 * n:]
        # load acceleration at t_k (a state function for the flexible model; last torque otherwise)
        Fm, Fl = self._bristle_cont(x)
        self._set_b(Fm, Fl)
        self._xs[:] = x
        self._f(4)
        ddql = self._Kl[4].copy()
        # motor encoder, 10000 counts/rev, backward-difference velocity (F25)
        r = self._enc_res
        q_enc = (np.rint(qm / r) if self._enc_round else np.floor(qm / r)) * r
        if self._enc_true_vel:
            dq_enc = dqm
        elif self._q_enc_prev is None:
            dq_enc = np.zeros(n)
        else:
            dq_enc = (q_enc - self._q_enc_prev) * self._inv_dt
        self._q_enc_prev = q_enc
        # kinematics of IMU and TCP
        m, d, fi, ft = self.robot.model, self._sd, self._fid_imu, self._fid_tcp
        pin.forwardKinematics(m, d, ql, dql, ddql)
        Ti = pin.updateFramePlacement(m, d, fi)
        Tt = pin.updateFramePlacement(m, d, ft)
        Ri = Ti.rotation
        imu6 = np.empty(6)
        imu6[:3] = pin.getFrameVelocity(m, d, fi, _LOCAL).angular          # omega^b = R^T omega
        imu6[3:] = pin.getFrameClassicalAcceleration(m, d, fi, _LOCAL).linear
        imu6[3:] -= self._g @ Ri                                            # f^b = R^T (a - g_s)
        imu6 += self._bias6
        if self._imu_noise:
            imu6 += self._L6 @ self._rng_imu.standard_normal(6)             # Table A.2, L xi
        if self._walk_on:
            self._bias6 = self._bias6 + self._walk6 * self._rng_imu.standard_normal(6)  # Eq. (4.3a,c)
        vel_tcp = pin.getFrameVelocity(m, d, ft, _LWA)
        v_tcp = vel_tcp.linear
        p_tcp = Tt.translation
        # CompuGauge (F22): sample every period, deliver after latency, quantised
        cg_new = False
        if self._cg_on:
            cg = si.compugauge
            if self.k % self._cg_every == 0:
                p = p_tcp + self._cg_bias + cg.noise_std * self._rng_cg.standard_normal(3)
                if cg.resolution > 0:
                    p = np.rint(p / cg.resolution) * cg.resolution
                self._cg_queue.append((self.k + self._cg_delay, self.t, p))
            q = self._cg_queue
            while q and q[0][0] <= self.k:
                _, self._cg_stamp, self._cg_last = q.popleft()
                cg_new = True
        psd_xz = None
        if si.psd.enabled:
            ax = {"x": [1, 2], "y": [0, 2], "z": [0, 1]}[si.psd.view_axis]
            mk = p_tcp + si.psd.markers_tcp_offset @ Ri.T
            psd_xz = mk[:, ax] + self._psd_std * self._rng_psd.standard_normal((mk.shape[0], 2))
        truth = GroundTruth(self.t, ql, dql, ddql, qm, dqm, self._w / self._s0, p_tcp, Tt.rotation, v_tcp,
                            Ti.translation, Ri, vel_tcp.angular.copy())
        self._meas = Measurement(self.t, self.k, q_enc, dq_enc, q_enc / self.N, dq_enc / self.N,
                                 imu6[:3], imu6[3:], self._cg_last, self._cg_stamp, cg_new, psd_xz,
                                 self._tau, self._sat, self._brakes.copy(), self.tripped, truth)

    def sense(self) -> Measurement:
        """Latest 1 kHz sample (taken at reset and after every step; no new random draws)."""
        if self._meas is None:
            raise RuntimeError("FlexibleArm.sense: sensors are disabled (sensors=False)")
        return self._meas
