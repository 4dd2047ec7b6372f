# Single-joint flexible-joint testbed: the ONE source of model parameters.
# Spec: ../shared/spec/01-plant-models.md (seed Chapter 2, Appendix B).
# Sections "§x" refer to spec 01 unless another spec is named.

Ts: 0.001                 # s; 1 kHz sampling, seed Section 2.3.1 (§2.10, V35)
substeps: 2               # RK4 sub-steps per period, h = 0.5 ms (§3.6) - Proposed

plant:
  N: 80.0                 # gear ratio, Table 2.1
  Jm: 5.313e-4            # kg m^2, motor-side inertia, Table 2.1
  Jl: 6.8                 # kg m^2, load-side inertia, Table 2.1
  kj: 31000.0             # N m/rad, joint stiffness, Table 2.1
  dj: 47.0                # N m s/rad, joint damping, Table 2.1
  dm: 1.114e-3            # N m s/rad, motor damping, Table 2.1 (= sigma2; not added when LuGre is on, §2.9 note 2)
  dl: 0.0                 # N m s/rad, load damping, Table 2.1
  friction:               # LuGre, motor side, entire reflected friction F (Table B.2, §2.9 note 1)
    Fc: 0.1004            # N m, Coulomb level, Table 2.1 / B.2
    Fs: 0.1075            # N m, stiction level, Table 2.1 / B.2
    vs: 3.951             # rad/s (motor), Stribeck velocity, Table 2.1 / B.2
    sigma0: 40.0          # N m/rad, bristle stiffness, Table B.2 (set by the seed, §2.9 note 3)
    sigma1: 0.0           # N m s/rad, micro-damping, Table B.2
    sigma2: 1.114e-3      # N m s/rad, viscous, Table B.2
  friction_model: lugre   # lugre (§3.4, no extra dm) | viscous (linear Eq. 2.13 with dm, dl) - Proposed
  r_l: 24.0               # load-side friction ratio f_l = r_l F, Eq. (2.21); 0.3 N, §6.6.1 S9 - Proposed
  load_friction_velocity: motor   # motor (seed) | load (second LuGre at v = N dth_l), §3.4 - Proposed
  Ate: 1.5e-4             # rad, TE amplitude, Table 2.1
  te_phase: 0.0           # rad, TE phase, §6.6.1 S8 - Proposed
  te_harmonic: 2.0        # TE order per motor revolution (harmonic drive), Eq. (2.23)
  torque_limit: 5.0       # N m, |u| saturation, §6.6.1 S11 - Proposed

sensors:
  motor_counts_per_rev: 20000     # motor encoder, Section 2.3.1 (§2.10)
  load_counts_per_rev: 144000     # load encoder, evaluation only, Section 2.3.1 (§2.10)
  R_a: 0.20                       # m, accelerometer radius, §6.6.1 S1 - Proposed
  g: 9.81                         # m/s^2, Eq. (2.36)
  gyro_noise_var: 2.5251e-5       # (rad/s)^2, Table 3.1, §6.6.1 S3
  accel_noise_var: 2.63e-4        # (m/s^2)^2 per accelerometer = 2 R_a^2 * 3.2841e-3, §6.6.1 S2 - Proposed
  gyro_bias: 1.0e-3               # rad/s, constant gyro bias b_v, §6.6.1 S4 - Proposed
  accel_bias: 0.01                # rad/s^2 on combined dd(th_l); each sensor gets R_a*b_a, §6.6.1 S5 - Proposed
  gyro_bias_rw_var: 0.0           # (rad/s)^2 per step; 1e-5 when enabled, §6.6.1 S4 (off by default) - Proposed
  accel_bias_rw_var: 0.0          # (rad/s^2)^2 per step; 1e-2 when enabled, §6.6.1 S5 (off by default) - Proposed
  gyro_range: 2.6179938779914944  # rad/s, +-150 deg/s (ADXRS150), §6.6.1 S6 - Proposed
  accel_range: 29.43              # m/s^2, +-3 g (8330A3), §6.6.1 S6 - Proposed
  noise: true                     # white noise and bias random walks on/off

disturbances:
  dfm_amplitude: 0.0      # N m; 0.2 in the seed's ILC test, d_fm = A sin(2 pi f (t - t0)), §6.6.1 S10, spec06 §8.1
  dfm_freq_hz: 1.0        # Hz, spec06 §8.1
  dfm_onset_s: 3.0        # s, spec06 §8.1
  spring_enabled: false   # one-sided load spring d_fl = -k_eq max(0, th_l - theta_c), spec06 §8.1 - Proposed
  spring_keq: 81.9        # N m/rad = 20 N m / 14 deg, spec06 §8.1 (reconstructed)
  spring_theta_c: 0.5557  # rad = 0.8 - 14 deg (ILC default trajectory peak), spec06 §8.2
