# Default parameters of the end-effector estimator (flexjoint_estimation/ee_estimator_node, seed ch. 4).
#   ros2 run flexjoint_estimation ee_estimator_node --ros-args --params-file ee_estimator.yaml
# Every key: `ee_estimator_node --help`, docs/estimation_ee.md ("On the graph"). The lever arm and
# gravity are the model YAML's (config_file) unless set here; the noise defaults are spec 03's.
ee_estimator:
  ros__parameters:
    config_file: ''                   # '' = the packaged fanuc_m16ib.yaml
    variant: A
    horizon_ms: 200.0                 # vision older than this (stamp age) is counted and dropped
    offline_lag_ms: 50.0              # ee/mdkkf/odom_offline lag (0: off)
    alpha_window_ms: 50.0             # ee/mdkkf/accel: angular acceleration from the gyro over this span
    rate_samples: 50
    stamp_tolerance: 0.25
    max_imu_gap_ms: 20.0
    vision_timeout_ms: 100.0
    vision_delay_warn_ms: 20.0
    orientation_source: joint_states  # or 'parameter' with initial_orientation (9 row-major)
    rest_gyro_max: 0.05
    rest_accel_tol: 0.3
    imu_frame: ee_imu
    vision_frame: world
    child_frame_id: tcp_est
    output_qos: reliable
