"""Load-angle estimate theta_l_hat for the hybrid's r_l law (seed ch. 6 Fig. 6.1 block "KKF").

A KKF-AG (flexjoint_estimation.kkf, seed §3.2) run *inside* the controller on the load IMU samples,
with exactly the estimator node's configuration and input conversions, so its estimate equals the
estimator's ``load_estimate`` sample by sample. Why inside (docs/friction.md): in lockstep the
plant waits only for the controller, so an estimate from the estimator node arrives a variable
number of samples late; running the filter here keeps the r_l law deterministic (the graph equals
the in-process runner) and costs no extra DDS hop on the real-time path: the filter step runs when
the IMU sample arrives, after the command of that sample has been sent.
"""
from __future__ import annotations

from flexjoint_estimation.kkf import KKF, KKFConfig, combine_accelerometers


class LoadAngleObserver:
    def __init__(self, N: float, R_a: float, Ts: float, beta: float = 1.0, use_gyro: bool = True):
        self.N, self.R_a = float(N), float(R_a)
        self.kkf = KKF(KKFConfig(N=self.N, beta=beta, use_gyro=use_gyro, Ts=Ts))
        self.initialised = False

    def reset(self) -> None:
        self.initialised = False

    def sample(self, th_m_motor: float, a1: float, a2: float, gyro: float) -> float:
        """One sample: motor encoder (motor side rad), accelerometers (m/s^2), gyro (rad/s).
        Raises ValueError on non-finite input (the filter state is unchanged)."""
        if not self.initialised:
            self.kkf.reset(th_m_motor)
            self.initialised = True
        acc = combine_accelerometers(a1, a2, self.R_a)          # Eq. (2.37)
        return self.kkf.step(th_m_motor, acc, gyro).theta_l
