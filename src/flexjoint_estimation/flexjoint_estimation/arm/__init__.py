"""Seed chapter 5: load-side joint estimation on the 6-DOF arm from motor encoders + one tool IMU.

Spec: ../shared/spec/04-multijoint-load-estimation.md (all equations cited by number below).

  model.py       the only imports from the model layer (flexjoint_sim.fanuc): nominal drive
                 parameters of Eq. (5.3), Pinocchio kinematics of the sensor point (J_p, J_p' q',
                 R_a, Eq. 5.6/5.16) and of the TCP (FK of the estimate, stage D).
  stages.py      stage A rough estimate (Eq. 5.3, deflection form) and its Euler velocity;
                 stage B optimisation-based inverse differential kinematics (Eqs. 5.7-5.15, closed
                 form 5.15, damped near singularities), the gyro (5.26) and position (5.28)
                 variants; the 30 Hz zero-phase / 100 Hz causal signal filters of §6.3.
  em.py          stage C offline: per-joint KKF (5.17-5.19) + RTS smoother (5.20) + lag-one
                 covariance (5.20d) through the compiled passes of flexjoint_estimation.batch,
                 EM on x1, P1, Q, R (§8.3, Eq. 5.23) with the innovations log-likelihood.
  online.py      stage C online: the six joint filters as one block-diagonal
                 kalman.DiscreteKalmanFilter with the one-step maximisation + exponential moving
                 average of §8.4 (Eqs. 5.24-5.25) as its adaptation hook; covariance defaults.
  live.py        the live step (ArmEstimator.step) as compiled kernels around the Pinocchio call.
  estimator.py   ArmEstimator: the settings of §11.5 (offline, online, online_fix, motor) and the
                 sensor variants V0-V4 of §10 as parameters of one estimator; batch and live step.
  reproduce.py   `reproduce_arm`: §13 scenarios S0 / S0-U, metrics M1-M5, Table 5.1 analogue.
"""
