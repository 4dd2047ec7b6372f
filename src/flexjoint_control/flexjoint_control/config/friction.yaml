# controller_node parameters of the adaptive friction compensation (seed ch. 6; spec 05 A.11).
# Defaults of flexjoint_control.friction.FrictionConfig (a test keeps the two equal). Use with
#   ros2 run flexjoint_control controller_node --ros-args --params-file friction.yaml -p friction_compensation:=hybrid
# Literal seed laws (spec 05 C.2, S6-xL): adapt_min_ref_speed: 0.0, hybrid_rule: literal.
controller:
  ros__parameters:
    friction_compensation: none          # none | ff_coulomb | fb_adaptive | ff_adaptive | hybrid
    feedforward: ch6                     # Eqs. (6.7)-(6.8) (the node's own default is 'exact', Eq. 8.3)
    beta0: 40.0                          # N·m/rad, nominal micro-stiffness, Eq. (6.4a)
    fc_nominal: 0.1004                   # N·m, g(v) of Eq. (6.4b), Table B.2
    fs_nominal: 0.1075                   # N·m
    vs_nominal: 3.951                    # rad/s (motor)
    ffc_level: 0.0502                    # N·m, FF-C level = 0.5 F_c (A.5.2)
    sgn_alpha: 200.0                     # s/rad, smooth sign
    k_init: [5.57e-4, 20.0, 0.0]         # K_hat(0), A.8
    gamma: [0.001, 50000.0, 0.0, 0.01, 0.001]   # [g0..g4], A.8
    ks: 31.79                            # 1/s, Eq. (6.16) reconstruction
    k_bounds: [0.0, 0.01, 0.0, 400.0, 0.0, 1.0] # projection box per K entry (lo, hi)
    adapt_min_ref_speed: 0.5             # rad/s motor side, adaptation gate (0 = seed law)
    z_limit_factor: 4.0                  # |z_hat| <= factor * F_s/beta0 (0 = off)
    friction_limit: 1.0                  # N·m, |F_hat| clamp (|f_l_hat| <= N times it; 0 = off)
    gamma_rl: 6000000.0                    # r_l adaptation gain, Eq. (6.24)
    rl_init: 80.0                        # 1.0 N (single joint, N = 80); the node's default is 1.0 N of its model
    rl_bounds: [0.0, 80.0]               # [0, N]
    delta_low: 0.95                      # hybrid band, Eq. (6.25)
    delta_high: 1.05
    hybrid_rule: refined                 # refined (A.11.9) | literal (A.7)
    motor_stage: ff_adaptive             # ff_adaptive | fb_adaptive
    execution_length_s: 9.0              # one SJ-1 execution
    injection_filter_hz: 20.0            # 0 = unfiltered injection
    injection_ramp_s: 0.5                # 0 = step engagement
    load_angle_source: kkf               # kkf (KKF-AG in the node) | load_estimate | ground_truth
    kkf_beta: 1.0                        # as the estimator node
    friction_publish_every: 1            # controller/friction_estimate rate divider
