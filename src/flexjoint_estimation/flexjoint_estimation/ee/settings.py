"""The MD-KKF's settings (spec 03 §5.9, §9.4), numpy only: the end-effector estimator node's
parameters take their defaults from here without importing the compiled kernels (model.py
re-exports these names)."""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

GAIN_MODES = ("online", "offline_reference")
VARIANTS = ("A", "B")


def _mat3(v, name) -> np.ndarray:
    a = np.asarray(v, float)
    if a.shape == (3,):
        a = np.diag(a)
    if a.shape == (9,):
        a = a.reshape(3, 3)
    if a.shape != (3, 3) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 variances, a 3x3 matrix or 9 row-major values (finite)")
    if not np.allclose(a, a.T, rtol=0, atol=1e-12 * max(1.0, np.abs(a).max())):
        raise ValueError(f"{name} is not symmetric")
    if np.linalg.eigvalsh(a).min() <= 0:
        raise ValueError(f"{name} is not positive definite")
    return a


@dataclass(frozen=True, eq=False)
class EESettings:
    """Parameters of the MD-KKF (spec §5.9, §9.4).

    Ts         base sample time of IMU and filter (s)
    lever_arm  r^b_TCP/wr, TCP relative to the IMU point in IMU axes (m, §3.6)
    gravity    g^s (m/s^2, world; z up -> g_z < 0, §3.4)
    gyro_cov, accel_cov   Sigma_w, Sigma_f: per-sample IMU variances (Table 4.1/4.2/A.2)
    position_cov          V: position-sensor noise covariance (world, m^2)
    P0_diag    M(0) diagonal (§5.8)
    variant    "A" open loop never reset (seed), "B" closed-loop reset after each correction (§5.11)
    gain_mode  "online" (linearise at the open loop, covariance in real time) or
               "offline_reference" (Phi, Gamma and the gain schedule from the desired trajectory,
               Remark 4.1)
    horizon_steps  how far back (steps) a late position sample is still fused (ring buffer)
    joseph     Joseph-form covariance update (optional, §5.4)
    """

    Ts: float = 1e-3
    lever_arm: np.ndarray = field(default_factory=lambda: np.array([0.10, 0.0, 0.15]))
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))
    gyro_cov: np.ndarray = field(default_factory=lambda: np.diag([1.8434e-4, 5.1036e-4, 1.2451e-4]))
    accel_cov: np.ndarray = field(default_factory=lambda: np.diag([0.0075, 0.0155, 0.0133]))
    position_cov: np.ndarray = field(default_factory=lambda: 2.25e-8 * np.eye(3))
    P0_diag: np.ndarray = field(default_factory=lambda: np.r_[np.full(3, 1e-6), np.full(3, 1e-6), np.full(3, 4e-6)])
    variant: str = "A"
    gain_mode: str = "online"
    horizon_steps: int = 200
    joseph: bool = False

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 - frozen dataclass
        if not (np.isfinite(self.Ts) and self.Ts > 0):
            raise ValueError(f"Ts must be > 0, got {self.Ts!r}")
        for k in ("lever_arm", "gravity"):
            a = np.asarray(getattr(self, k), float).reshape(-1)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise ValueError(f"{k} must be 3 finite values")
            set_(k, a)
        for k in ("gyro_cov", "accel_cov", "position_cov"):
            set_(k, _mat3(getattr(self, k), k))
        p0 = np.asarray(self.P0_diag, float).reshape(-1)
        if p0.shape != (9,) or not np.all(p0 > 0):
            raise ValueError("P0_diag must be 9 positive variances")
        set_("P0_diag", p0)
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        if self.gain_mode not in GAIN_MODES:
            raise ValueError(f"gain_mode must be one of {GAIN_MODES}, got {self.gain_mode!r}")
        if int(self.horizon_steps) < 1:
            raise ValueError("horizon_steps must be >= 1")
        set_("horizon_steps", int(self.horizon_steps))

    @property
    def W(self) -> np.ndarray:
        """Cov(w(k)) = blkdiag(Sigma_w, Sigma_f) (§4.5)."""
        W = np.zeros((6, 6))
        W[:3, :3], W[3:, 3:] = self.gyro_cov, self.accel_cov
        return W

    def replace(self, **kw) -> "EESettings":
        return replace(self, **kw)
