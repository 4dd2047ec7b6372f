"""Mode K of spec 03 §8.1: the TCP pose trajectory itself is the truth (no robot dynamics).

A ``TcpPath`` (flexjoint_sim.cartesian: exact TCP p, v, a and flange R, w, dw on the 1 ms grid)
gives, with the body frame = flange axes (§8.4) and the IMU at p - R r, the exact IMU truth
(§3.3: w^b = R^T w, f^b = R^T (a_wr - g)) and the sensors of §8.2. Optionally the actual motion
deviates smoothly from the desired one (S5, Remark 4.1)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .model import imu_truth_from_pose
from .record import EERecord, Truth
from .sensors import psd_covariance, psd_point, triangulate_two_markers

__all__ = ["PoseTrajectory", "from_tcp_path", "with_deviation", "kinematic_record", "smoothstep5"]


@dataclass
class PoseTrajectory:
    """Exact TCP / body motion on the sample grid (world frame)."""

    Ts: float
    p: np.ndarray       # (T, 3) TCP
    v: np.ndarray
    a: np.ndarray
    R: np.ndarray       # (T, 3, 3) body -> world
    w: np.ndarray       # (T, 3) world angular velocity
    dw: np.ndarray

    def imu_truth(self, r, g):
        """(w^b, f^b, v_wr) of the IMU point at p - R r."""
        Rr = np.einsum("kij,j->ki", self.R, r)
        v_wr = self.v - np.cross(self.w, Rr)
        a_wr = self.a - np.cross(self.dw, Rr) - np.cross(self.w, np.cross(self.w, Rr))
        wb, fb = imu_truth_from_pose(self.R, self.w, a_wr, np.asarray(g, float))
        return wb, fb, v_wr


def from_tcp_path(path) -> PoseTrajectory:
    return PoseTrajectory(path.Ts, path.p, path.v, path.a, path.R, path.w, path.dw)


def smoothstep5(t, t0: float, t1: float):
    """Quintic smooth step 0 -> 1 over [t0, t1] and its first two derivatives."""
    x = np.clip((np.asarray(t, float) - t0) / (t1 - t0), 0.0, 1.0)
    inside = (x > 0) & (x < 1)
    h = t1 - t0
    s = x ** 3 * (10 - 15 * x + 6 * x ** 2)
    ds = np.where(inside, 30 * x ** 2 * (1 - x) ** 2 / h, 0.0)
    dds = np.where(inside, 60 * x * (1 - x) * (1 - 2 * x) / h ** 2, 0.0)
    return s, ds, dds


def with_deviation(d: PoseTrajectory, dz: float = 1e-3, rot_x: float = 2e-3, hz: float = 5.0,
                   ramp=(2.0, 2.5)) -> PoseTrajectory:
    """S5 (§8.4): actual = desired + dz sin(2 pi f t) w(t) along z and an extra rotation about x_s of
    rot_x sin(2 pi f t) w(t), w a quintic smooth step over `ramp`; analytic derivatives."""
    t = np.arange(len(d.p)) * d.Ts
    Om = 2 * np.pi * hz
    s, ds, dds = smoothstep5(t, *ramp)
    sn, cs = np.sin(Om * t), np.cos(Om * t)
    e = sn * s
    de = Om * cs * s + sn * ds
    dde = -Om ** 2 * sn * s + 2 * Om * cs * ds + sn * dds
    p, v, a = d.p.copy(), d.v.copy(), d.a.copy()
    p[:, 2] += dz * e
    v[:, 2] += dz * de
    a[:, 2] += dz * dde
    th, dth, ddth = rot_x * e, rot_x * de, rot_x * dde
    c, sn2 = np.cos(th), np.sin(th)
    Rx = np.zeros((len(t), 3, 3))
    Rx[:, 0, 0], Rx[:, 1, 1], Rx[:, 1, 2], Rx[:, 2, 1], Rx[:, 2, 2] = 1.0, c, -sn2, sn2, c
    ex = np.array([1.0, 0.0, 0.0])
    Rw = np.einsum("kij,kj->ki", Rx, d.w)
    w = dth[:, None] * ex + Rw
    dw = ddth[:, None] * ex + dth[:, None] * np.cross(ex, Rw) + np.einsum("kij,kj->ki", Rx, d.dw)
    return PoseTrajectory(d.Ts, p, v, a, Rx @ d.R, w, dw)


def kinematic_record(actual: PoseTrajectory, s, sensor: dict, seed: int, gyro_bias=None,
                     imu_cov: Optional[tuple] = None) -> EERecord:
    """Sensors of §8.2 on the actual motion. sensor: {"kind": "vision", "Nv", "D", "sigma"} |
    {"kind": "psd1", "var": (vx, vz), "y_home"} | {"kind": "psd2", "var_marker": (vx, vz),
    "markers": ((3,), (3,)), "y_home"}. imu_cov: the simulated (Sigma_w, Sigma_f), default the
    filter's. One numpy Generator per stream (spawned from the seed)."""
    r, g = s.lever_arm, s.gravity
    rng_imu, rng_pos = (np.random.default_rng(c) for c in np.random.SeedSequence(seed).spawn(2))
    wb, fb, v_wr = actual.imu_truth(r, g)
    T = len(wb)
    Sw, Sf = imu_cov if imu_cov is not None else (s.gyro_cov, s.accel_cov)
    gyro = wb + rng_imu.standard_normal((T, 3)) @ np.linalg.cholesky(Sw).T
    accel = fb + rng_imu.standard_normal((T, 3)) @ np.linalg.cholesky(Sf).T
    if gyro_bias is not None:
        gyro = gyro + np.asarray(gyro_bias, float)
    kind = sensor["kind"]
    info = {"sensor": kind}
    if kind == "vision":
        Nv, D, sig = int(sensor["Nv"]), int(sensor["D"]), float(sensor["sigma"])
        st = np.arange(0, T, Nv)
        ar = st + D
        keep = ar < T
        st, ar = st[keep], ar[keep]
        pos = actual.p[st] + sig * rng_pos.standard_normal((len(st), 3))
        axes = (0, 1, 2)
    elif kind == "psd1":
        vx, vz = sensor["var"]
        st = ar = np.arange(T)
        xz = actual.p[:, [0, 2]] + rng_pos.standard_normal((T, 2)) * np.sqrt([vx, vz])
        pos = psd_point(xz, sensor["y_home"])
        axes = (0, 2)
    elif kind == "psd2":
        vx, vz = sensor["var_marker"]
        d1, d2 = (np.asarray(m, float) for m in sensor["markers"])
        st = ar = np.arange(T)
        ms = []
        for d in (d1, d2):
            mk = actual.p + np.einsum("kij,j->ki", actual.R, d)
            ms.append(mk[:, [0, 2]] + rng_pos.standard_normal((T, 2)) * np.sqrt([vx, vz]))
        pos, beta = triangulate_two_markers(ms[0], ms[1], d1, d2, actual.R[0], sensor["y_home"])
        info["beta"] = beta
        axes = (0, 2)
    else:
        raise ValueError(f"unknown sensor kind {kind!r}")
    tr = Truth(actual.p.copy(), actual.v.copy(), v_wr, actual.R.copy())
    return EERecord(actual.Ts, gyro, accel, st, ar, pos, actual.R[0].copy(), tr, axes, info)


def psd_filter_cov(var_x: float, var_z: float) -> np.ndarray:
    return psd_covariance(var_x, var_z)
