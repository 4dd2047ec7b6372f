# ros__parameters of the FANUC M-16iB/20 arm graph (launch/fanuc.launch.py):
#   ros2 launch flexjoint_ilc fanuc.launch.py params_file:=<a copy of this file>
# No model numbers here: plant and controller read the one model YAML chosen by `robot` /
# `config_file` (share/flexjoint_sim/config/fanuc_m16ib.yaml; its URDF is generated from it).
# Every name is checked against the node's declared parameters by test/launch/test_launch_files.py;
# the nodes also warn at start-up about a name they do not declare.
# qos_overrides: the lockstep graph loses no sample (flexjoint_ilc.launch.lockstep_qos, which the
# test holds these equal to). They name resolved topics: under a namespace, prefix the topics.
plant:
  ros__parameters:
    robot: fanuc_m16ib
    config_file: ''              # '' = the packaged model YAML
    mode: lockstep
    autostart: true
    noise_seed: 0
    lockstep_timeout_s: 2.0
    recorder_window: 20           # never more than this many samples ahead of the recording recorder (0: off)
    publish_ground_truth: true
    qos_overrides:
      /effort_command:
        subscription: {reliability: reliable}
      /recorder/progress:
        subscription: {durability: transient_local, reliability: reliable}
controller:
  ros__parameters:
    use_sim_time: true
    robot: fanuc_m16ib
    config_file: ''
    feedforward: exact
    disturbance_rejection: none
    qos_overrides:
      /joint_states:
        subscription: {durability: transient_local, reliability: reliable}
estimator:                # seed ch. 5: the six load-side joints and the TCP from the encoders + tool IMU
  ros__parameters:
    use_sim_time: true
    robot: fanuc_m16ib
    config_file: ''
    mode: online               # online_fix: pre-tuned Q, R from covariances_file (replay offline's EM)
    sensor_config: accel
    covariances_file: ''
    qos_overrides:
      /ee/imu:
        subscription: {reliability: reliable}
      /joint_states:
        subscription: {reliability: reliable}
recorder:
  ros__parameters:
    use_sim_time: true
    stop_timeout_s: 10.0
    chunk_kib: 64
    flush_period_s: 0.1
    qos_overrides:          # every stream a recorder may be asked to record (ilc/iteration_meta)
      /controller/reference:
        subscription: {durability: transient_local, reliability: reliable}
      /diagnostics:
        subscription: {reliability: reliable}
      /ee/imu:
        subscription: {durability: transient_local, reliability: reliable}
      /effort_command:
        subscription: {durability: transient_local, reliability: reliable}
      /ground_truth/joint_states:
        subscription: {durability: transient_local, reliability: reliable}
      /ground_truth/tcp_pose:
        subscription: {durability: transient_local, reliability: reliable}
      /ground_truth/tcp_twist:
        subscription: {durability: transient_local, reliability: reliable}
      /joint_states:
        subscription: {durability: transient_local, reliability: reliable}
      /load/imu_1:
        subscription: {durability: transient_local, reliability: reliable}
      /load/imu_2:
        subscription: {durability: transient_local, reliability: reliable}
      /load/joint_states:
        subscription: {durability: transient_local, reliability: reliable}
      /load_estimate:
        subscription: {durability: transient_local, reliability: reliable}
      /load_estimate/bias:
        subscription: {durability: transient_local, reliability: reliable}
      /psd/markers:
        subscription: {durability: transient_local, reliability: reliable}
      /vision/tcp:
        subscription: {durability: transient_local, reliability: reliable}
