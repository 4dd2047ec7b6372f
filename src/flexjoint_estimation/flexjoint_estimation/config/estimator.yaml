# Default parameters of the estimator node (flexjoint_estimation/estimator_node).
#   ros2 run flexjoint_estimation estimator_node --ros-args --params-file estimator.yaml
# Every key is documented in docs/estimation.md (parameter table) and pipeline.PARAM_DOC.
estimator:
  ros__parameters:
    filter: 'kkf_ag'
    joint_names: ["joint1"]
    config_file: ''
    config_overrides: ''
    beta: 1.0
    fb_hz: 16.5
    alpha_convention: 'two_pi_beta_fb'
    prefilter: 'foh'
    Q: ''
    R: ''
    M0: ''
    nominal_scale: ''
    adapt_R: false
    adapt_Q: false
    N_R: 1000.0
    N_Q: 1000.0
    N_start: 0.0
    t_switch_s: 1.0
    adapt_mode: 'full'
    adapt_bounded: true
    R_cap_profile: 'envelope'
    floor_factor: 0.01
    joseph: false
    steady_state_tol: 0.0
    gyro_topic: ''
    missing_after_s: 0.1
    time_jump_s: 0.5
    reinit_jump_rad: 0.05
    max_wait_s: 5.0
    max_pending: 10000
    debug_every: 10
    R11_mode: 'deflection'
    deflection_model: 'white'         # white | gauss_markov (docs/estimation.md, issue 22)
    R11_prior: 1.0e-5
    deflection_window_s: 10.0
    deflection_max_lag_s: 1.0
    encoder_range_rad: 10000.0
    estimate_range_rad: 0.5
    pair_tolerance_s: 0.0
    reset_keeps_priors: true
