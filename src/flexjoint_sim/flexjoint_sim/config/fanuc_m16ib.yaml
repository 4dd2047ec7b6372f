# FANUC M-16iB/20 six-joint flexible-joint robot: the single parameter source for flexjoint_sim.fanuc.
# Seed: Section 2.2.3 (model), Section 2.3.2 (Table 2.2, Eq. 2.38), App. A (Tables A.1-A.2),
# App. B (Table B.1). Spec: 01-plant-models.md §3.4-3.6, §5, §6, §9. SI units, angles in rad
# unless a key ends in _deg. Items marked "Proposed Fxx" are not in the seed (spec §6.6.2).
robot: fanuc_m16ib20
joint_names: [joint1, joint2, joint3, joint4, joint5, joint6]   # as the controller node and JointState messages name them

# Proposed F12 value is the seed's own (Section 5.2.5): 9.8 m/s^2 along -z0.
gravity: [0.0, 0.0, -9.8]

kinematics:
  convention: standard_dh          # spec §6.2: T = Rz(theta) Tz(d) Tx(a) Rx(alpha) (deduced, not printed)
  # Table 2.2 verbatim; theta = reference configuration (Fig. 2.7), NOT an offset (spec §6.2).
  dh:
    - {alpha: 1.5707963267948966, a: 0.15, theta: 0.0, d: 0.65}
    - {alpha: 0.0, a: 0.77, theta: 1.5707963267948966, d: 0.0}
    - {alpha: 1.5707963267948966, a: 0.10, theta: 0.0, d: 0.0}
    - {alpha: -1.5707963267948966, a: 0.0, theta: 0.0, d: 0.74}
    - {alpha: 1.5707963267948966, a: 0.0, theta: 0.0, d: 0.0}
    - {alpha: 0.0, a: 0.0, theta: 0.0, d: 0.10}
  joint_offsets: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # theta_DH = q + offset; zero per spec §6.2 reconstruction
  q_home: [0.0, 1.5707963267948966, 0.0, 0.0, -1.5707963267948966, 3.141592653589793]  # Eq. (2.38)
  q_reference: [0.0, 1.5707963267948966, 0.0, 0.0, 0.0, 0.0]                          # Table 2.2 theta column
  base_xyz: [0.0, 0.0, 0.0]        # Proposed F13: world = DH frame 0 (no base offset given)

# Proposed F3: link inertial parameters in standard-DH link frame i (COM in m, principal inertia
# about the COM along frame-i axes, kg m^2). 110 kg moving mass (+~110 kg base = published 220 kg);
# gives M_22 of about 28-106 kg m^2 with payload (seed Section 7.2.2: "about 30 to 90").
links:
  - {mass: 40.0, com: [-0.10, -0.20, 0.0],  inertia: [1.075, 0.800, 1.075]}
  - {mass: 22.0, com: [-0.40, 0.0, 0.05],   inertia: [0.0704, 1.122, 1.122]}
  - {mass: 30.0, com: [-0.05, 0.0, -0.10],  inertia: [0.508, 0.508, 0.216]}
  - {mass: 12.0, com: [0.0, 0.25, 0.0],     inertia: [0.2647, 0.0294, 0.2647]}
  - {mass: 5.0,  com: [0.0, 0.0, 0.02],     inertia: [0.01388, 0.01388, 0.0090]}
  - {mass: 1.0,  com: [0.0, 0.0, -0.01],    inertia: [6.58e-4, 6.58e-4, 1.25e-3]}

# Table A.1 verbatim (COM converted mm -> m). Payload frame: origin at the J6 flange tip centre,
# axes parallel to the world axes in the mount posture.
payload:
  enabled: true
  mass: 18.37
  volume: 2.333e-3
  com: [0.068135, -0.000009, -0.097564]
  inertia:                         # tensor at the COM, payload axes (spec §6.3: read as tensor)
    - [6.111e-2, -2.667e-6, -1.486e-2]
    - [-2.667e-6, 8.727e-2, 8.192e-6]
    - [-1.486e-2, 8.192e-6, 6.625e-2]
  mount: reference                 # "reference" (Fig. 2.7, default per spec §6.3) | "home" (Fig. 2.9)

frames:                            # points fixed to the payload, in payload coordinates (m)
  imu: [0.100, 0.0, -0.100]        # Proposed F18: on a payload face near the COM; axes = payload axes
  tcp: [0.150, 0.0, -0.200]        # Proposed F19: CompuGauge tip on the block's bottom face; f_ext point

drive:
  gear_ratio: [150.0, 150.0, 140.0, 70.0, 70.0, 50.0]          # Proposed F1: ~4000 rpm servo -> published joint speeds
  motor_inertia: [1.2e-3, 1.2e-3, 6.0e-4, 2.0e-4, 2.0e-4, 1.0e-4]  # Proposed F2: alpha-i rotor class; N^2 Mm ~ load inertia
  # Proposed F5: K = Mn (2 pi f_ar)^2 with f_ar = [9, 10, 12, 15, 15, 20] Hz (Mn = F4 at q_home).
  joint_stiffness: [9.60e4, 2.64e5, 1.17e5, 5.68e3, 7.16e3, 3.75e3]
  joint_damping: [170.0, 420.0, 155.0, 6.0, 7.6, 3.0]           # Proposed F6: zeta = 0.05 (testbed's 0.0512)
  motor_damping: null              # Proposed F7: null -> sigma2 of the active friction set (nominal model only; inside LuGre F)
  load_damping: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]                 # Proposed F8: d_l = 0 as on the testbed
  load_coulomb: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]                 # Proposed F8: load friction only via r_l
  load_friction_ratio: [45.0, 45.0, 42.0, 21.0, 21.0, 15.0]    # Proposed F9: r_l = 0.3 N (gear-meshing friction dominates)
  load_friction_velocity: motor    # spec §3.4: "motor" follows the seed (not passive: sub-breakaway torque steps leave a stick limit cycle); "load" = 2nd LuGre at v = N dq_l
  current_loop: ideal              # Proposed F16: "ideal" | "lag" (first order)
  current_loop_bandwidth_hz: 500.0 # Proposed F16: used only with current_loop: lag

# Table B.1 (motor side, SI). sigma0 for J2/J3 is Proposed F10 (240 Fs, not identifiable in closed loop).
friction:
  enabled: true
  set: auto                        # "auto" (follows payload.enabled) | "with_payload" | "without_payload"
  sign_epsilon: 1.0e-3             # spec §3.6: tanh(v/eps) for any Coulomb term (rad/s motor side)
  with_payload:
    Fc:     [0.6394, 0.4017, 0.1792, 0.1940, 0.0569, 0.0773]
    Fs:     [0.8116, 0.5348, 0.1969, 0.2032, 0.0666, 0.0900]
    vs:     [13.9599, 5.3050, 6.7593, 0.2020, 1.3047, 0.3394]
    sigma0: [142.9519, 128.0, 47.0, 60.8704, 22.4118, 15.1444]
    sigma1: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    sigma2: [0.0051, 0.0045, 0.0018, 0.0022, 0.0012, 0.0019]
  without_payload:
    Fc:     [0.6692, 0.3449, 0.1593, 0.1794, 0.0589, 0.0792]
    Fs:     [0.7990, 0.4635, 0.1714, 0.1948, 0.0654, 0.0849]
    vs:     [8.0164, 4.7813, 3.0855, 0.4427, 0.8719, 0.2650]
    sigma0: [120.7829, 111.0, 41.0, 61.7039, 24.4710, 20.9250]
    sigma1: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    sigma2: [0.0051, 0.0043, 0.0018, 0.0033, 0.0011, 0.0019]

transmission_error:                # Proposed F11: no FANUC TE data; law (2.23) reused when enabled
  enabled: false
  amplitude: [1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4]  # Proposed F11 (rad)
  harmonic: [2.0, 2.0, 2.0, 2.0, 2.0, 2.0]                      # Eq. (2.23): omega_o = 2 dq_m
  phase: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]                         # Proposed S8/F11: any constant is equivalent

limits:
  q_min_deg: [-170.0, -10.0, -150.0, -190.0, -140.0, -360.0]    # Proposed F14: generic 6R ranges containing q_h
  q_max_deg: [170.0, 190.0, 100.0, 190.0, 140.0, 360.0]         # Proposed F14 (trajectory checks only)
  motor_torque: [20.0, 20.0, 12.0, 4.0, 4.0, 3.0]               # Proposed F15: >= 5x the Fig. A.9 peaks
  overspeed_trip: true             # Proposed F17: brakes engage on over-speed (seed: "robot speed too high")
  motor_speed_max_rpm: 4000.0      # Proposed F1/F17: alpha-i servo maximum speed
  overspeed_factor: 1.2            # Proposed F17: trip at 1.2x the maximum motor speed

nominal:
  posture: home                    # spec §5.3: Mn = diag(M_l(q_h)); "home" | "reference" | list of 6 angles

simulation:
  model: flexible                  # spec §7.2: "flexible" (2.24) | "rigid" (2.25) | "decoupled_linear" (2.33)
  dt: 0.001                        # seed: 1 kHz everywhere
  substeps: 2                      # spec §3.6: RK4 at <= 0.5 ms
  seed: 0                          # numpy default_rng seed of the sensor noise streams

sensors:
  encoder:
    counts_per_rev: 10000          # Section B.2.1: 10,000 counts/rev after the DSA (motor side)
    rounding: round                # Proposed: nearest count (zero-mean error, var = Delta^2/12)
    velocity: backward_difference  # Proposed F25: HSSB velocity resolution not given
  imu:
    noise: true
    gyro_cov:                      # Table A.2 verbatim, (rad/s)^2, IMU axes
      - [1.8434e-4, 4.9530e-6, -2.0275e-6]
      - [4.9530e-6, 5.1036e-4, -1.4175e-6]
      - [-2.0275e-6, -1.4175e-6, 1.2451e-4]
    accel_cov:                     # Table A.2 verbatim, (m/s^2)^2, IMU axes
      - [7.5071e-3, -1.1562e-3, 4.4898e-4]
      - [-1.1562e-3, 1.5481e-2, -3.0192e-3]
      - [4.4898e-4, -3.0192e-3, 1.3316e-2]
    gyro_bias: [0.0, 0.0, 0.0]     # Proposed F23: off by default (option: 1e-3 rad/s)
    accel_bias: [0.0, 0.0, 0.0]    # Proposed F23: off by default (option: 0.02 m/s^2)
    gyro_bias_walk_std: 0.0        # Proposed (Eq. 4.3a): random-walk std per sample, off by default
    accel_bias_walk_std: 0.0       # Proposed (Eq. 4.3c): random-walk std per sample, off by default
  compugauge:
    enabled: true
    period: 0.010                  # Proposed (seed Section 4.4.1 resampling): 10 ms; set 0.001 for the raw 1 kHz record
    latency: 0.010                 # Proposed (seed Section 4.4.1): 10 ms latency
    noise_std: 2.0e-5              # Proposed F22: repeatability 0.02 mm as white-noise sigma
    bias_max: 1.5e-4               # Proposed F22: accuracy 0.15 mm, bias uniform per axis in [-b, b]
    bias: null                     # Proposed F22: null -> drawn at reset; or a fixed [bx, by, bz] (m)
    resolution: 1.0e-5             # Section A.4.4: 0.01 mm
  psd:
    enabled: false                 # Proposed F21: off by default
    view_axis: y                   # Proposed F21: camera looks along world y, measures marker world x, z
    variance: 2.0e-9               # Proposed F21: m^2 per axis (Table 4.2 range 1.3e-9..7.4e-9); or [var_a, var_b]
    markers_tcp_offset: [[-0.060, 0.0, -0.050], [0.060, 0.0, -0.050]]  # Proposed (spec 03 §3.7.3): 120 mm apart, IMU axes
