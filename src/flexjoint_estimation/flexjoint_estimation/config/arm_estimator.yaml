# ros__parameters of the arm estimator (estimator_node with robot fanuc_m16ib, seed ch. 5):
#   ros2 launch flexjoint_estimation arm_estimator_on_robot.launch.py params_file:=<a copy of this file>
# No model numbers here: the drive parameters of (5.3) and the kinematics come from the arm YAML
# (config_file; '' = the packaged fanuc_m16ib.yaml). Every name is checked against the node's
# declared parameters by test/launch/test_launch_files.py. docs/estimation_arm.md lists them all.
estimator:
  ros__parameters:
    robot: fanuc_m16ib
    config_file: ''
    mode: online                 # online_fix: fixed Q, R from covariances_file
    sensor_config: accel         # imu: the gyroscope refines the velocity (V4)
    covariances_file: ''         # replay offline BAG --robot fanuc_m16ib writes one (its Offline EM)
    stage_a_friction: coulomb
    max_coast_samples: 20        # lost samples predicted across; longer gaps re-initialise
    imu_offset_ms: 0.0           # an IMU whose stamps lag the encoders
    imu_frame: ee_imu
    child_frame_id: tcp_est
