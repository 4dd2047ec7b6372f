"""Seed chapter 4: end-effector (TCP) state from an end-effector IMU and a slow, delayed position
sensor -- the multi-rate delayed-measurement kinematic Kalman filter (MD-KKF).

Spec: ../shared/spec/03-end-effector-mdkkf.md (equations cited by number below).

  settings.py    EESettings (§5.9, §9.4), numpy only (the node's parameter defaults).
  model.py       SO(3) helpers; open loop (4.7); error model (4.12) and
                 its closed-form ZOH discretisation (4.13, §4.5); state recovery (4.17).
  mdkkf.py       MDKKF: Steps 1-4 of §5.2-5.6 per IMU sample, the delay procedure of Eq. (4.16) /
                 Remark 4.2 (real-time and off-line outputs), Variant B (§5.11), gains online or
                 from the desired trajectory (Reference, Remark 4.1 / §5.7).
  baselines.py   B1 held position, B2 differentiated velocity, B3 open loop (§8.5) and B4, a
                 robot_localization-style history-replay filter (revertTo + re-run).
  sensors.py     fictitious vision, PSD one marker, PSD two markers (triangulation, §3.7).
  record.py      EERecord (one run), the harness that feeds the live filters, metrics (§8.6).
  kinematic.py   Mode K (§8.1): sensors synthesised from an exact pose trajectory (+ S5 deviation).
"""
