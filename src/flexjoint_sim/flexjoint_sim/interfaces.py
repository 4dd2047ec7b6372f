"""Topic, service and message-type names shared by every flexjoint node, recorder and bag reader.

ROS-free constants (the one place a topic name is spelled). All names are relative so that a
namespace or remapping moves the whole graph; only /clock and /diagnostics are absolute (ROS convention).
Conventions (DESIGN.md §6): motor encoders are reported in load-side scale (motor angle / N),
as a robot driver does; torques are motor-side N·m in JointState.effort.
"""

CLOCK = "/clock"
# motor encoders, load-side scale (+ backward-difference velocity, applied torque)
JOINT_STATES = "joint_states"
# gyro (angular_velocity.z) + accelerometer 1 (linear_acceleration.x, tangential)
LOAD_IMU_1 = "load/imu_1"
LOAD_IMU_2 = "load/imu_2"                      # accelerometer 2 (linear_acceleration.x); no gyro (covariance[0] = -1)
LOAD_ENCODER = "load/joint_states"             # 144k counts/rev load encoder: evaluation and offline learning only
GROUND_TRUTH = "ground_truth/joint_states"     # simulator truth: load angle, velocity, effort = joint (spring) torque
COMMAND = "effort_command"                     # JointState.effort = motor torque command; stamp = state it answers
# JointState: position = motor reference / N, velocity = rate / N, effort = tau_ln
CONTROLLER_REFERENCE = "controller/reference"
LOAD_ESTIMATE = "load_estimate"                # JointState: estimated load angle / velocity
# Imu: angular_velocity.z = gyro bias b_v, linear_acceleration.x = accel bias b_a (rad/s^2)
ESTIMATOR_BIAS = "load_estimate/bias"
# JointTrajectory (latched): load-side plan + per-sample torque feedforward
PLAN = "plan"
DESIRED = "ilc/desired"                        # JointTrajectory (latched): the desired load trajectory of the campaign
ITERATION_META = "ilc/iteration_meta"          # std_msgs/String JSON (latched): what the recorder needs to open a bag
# diagnostic_msgs/DiagnosticArray from every node (absolute, ROS convention: one aggregate under any namespace)
DIAGNOSTICS = "/diagnostics"

PLANT_RESET = "plant/reset"                    # std_srvs/Trigger: back to the initial state (clock keeps running)
PLANT_RUN = "plant/run"                        # std_srvs/SetBool: start / pause stepping (idempotent)
PLANT_REARM = "plant/rearm"                    # std_srvs/Trigger: clear a latched realtime fault
ESTIMATOR_RESET = "estimator/reset"            # std_srvs/Trigger
RECORDER_STOP = "recorder/stop"                # std_srvs/Trigger: close the bag once every stream is complete
# sensor_msgs/TimeReference (latched): time_ref = the newest sample every 1 kHz stream of the open
# iteration is recorded up to, source = the bag path ('' when no bag is open); a lockstep plant
# never runs more than `recorder_window` samples ahead of it
RECORDER_PROGRESS = "recorder/progress"

TYPES = {
    CLOCK: "rosgraph_msgs/msg/Clock",
    JOINT_STATES: "sensor_msgs/msg/JointState",
    LOAD_IMU_1: "sensor_msgs/msg/Imu",
    LOAD_IMU_2: "sensor_msgs/msg/Imu",
    LOAD_ENCODER: "sensor_msgs/msg/JointState",
    GROUND_TRUTH: "sensor_msgs/msg/JointState",
    COMMAND: "sensor_msgs/msg/JointState",
    CONTROLLER_REFERENCE: "sensor_msgs/msg/JointState",
    LOAD_ESTIMATE: "sensor_msgs/msg/JointState",
    ESTIMATOR_BIAS: "sensor_msgs/msg/Imu",
    PLAN: "trajectory_msgs/msg/JointTrajectory",
    DESIRED: "trajectory_msgs/msg/JointTrajectory",
    ITERATION_META: "std_msgs/msg/String",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
    RECORDER_PROGRESS: "sensor_msgs/msg/TimeReference",
}

# 1 kHz streams of one iteration; a complete iteration bag has exactly N_s samples on each.
SAMPLE_TOPICS = (JOINT_STATES, LOAD_IMU_1, LOAD_IMU_2, LOAD_ENCODER, GROUND_TRUTH, COMMAND,
                 CONTROLLER_REFERENCE, LOAD_ESTIMATE)
# latched topics recorded once per iteration
LATCHED_TOPICS = (PLAN, DESIRED, ITERATION_META)
# what the trainer may read (never ground truth: DESIGN §5, spec 06 §12.1)
TRAINER_TOPICS = (PLAN, DESIRED, ITERATION_META, LOAD_ENCODER, JOINT_STATES, COMMAND,
                  CONTROLLER_REFERENCE, LOAD_ESTIMATE)

# appended by flexjoint_estimation (spec 02): per-sample estimator internals for studies / replay
# JointState: name = field labels (b_a, b_v, variances, adapted R/Q diagonals), position = values;
# frame_id = filter running
ESTIMATOR_DEBUG = "load_estimate/debug"
TYPES[ESTIMATOR_DEBUG] = "sensor_msgs/msg/JointState"

# --- 6-DOF arm (robot:=fanuc_m16ib; spec 01 §6.4, §7.2). Every stamp is the acquisition time. ---
# Imu: end-effector IMU (ADIS16400), gyro + specific force in IMU axes, 1 kHz
EE_IMU = "ee/imu"
# PointStamped: CompuGauge-like TCP position (world), 100 Hz, delivered 10 ms after its stamp
VISION = "vision/tcp"
# PoseStamped: simulator truth TCP pose (world; orientation = payload/TCP axes)
GROUND_TRUTH_TCP = "ground_truth/tcp_pose"
TYPES[EE_IMU] = "sensor_msgs/msg/Imu"
TYPES[VISION] = "geometry_msgs/msg/PointStamped"
TYPES[GROUND_TRUTH_TCP] = "geometry_msgs/msg/PoseStamped"
# 1 kHz streams of one 6-DOF iteration (iteration_meta "sample_topics"); VISION is recorded as it comes
ARM_SAMPLE_TOPICS = (JOINT_STATES, EE_IMU, GROUND_TRUTH, GROUND_TRUTH_TCP, COMMAND, CONTROLLER_REFERENCE)
ARM_EXTRA_TOPICS = {EE_IMU: TYPES[EE_IMU], VISION: TYPES[VISION], GROUND_TRUTH_TCP: TYPES[GROUND_TRUTH_TCP]}

# appended by flexjoint_control (spec 05 Part A, seed ch. 6): friction compensation estimates
# JointState: name = '<joint>/<field>' (F_hat, f_l_hat, k0..k2, z0, z1, r_l, state, w_l, p_m, gate, frozen),
# position = values; stamp = the sample
FRICTION_ESTIMATE = "controller/friction_estimate"
TYPES[FRICTION_ESTIMATE] = "sensor_msgs/msg/JointState"
# seed ch. 7 (spec 05 B.6, B.7): DOB / ARC inner loop, JointState name = '<joint>/<field>' (gate, tau_int,
# d_hat, p), position = values (N·m motor side; p rad/s motor side); stamp = the sample
DISTURBANCE_ESTIMATE = "controller/disturbance_estimate"
TYPES[DISTURBANCE_ESTIMATE] = "sensor_msgs/msg/JointState"

# appended for the FANUC sensors of spec 03 §3.7 / issue 3: PSD camera (off by default) and TCP twist truth
# PoseArray: PSD camera marker positions (world), 1 kHz, no delay; the axis the camera looks along is NaN
PSD_MARKERS = "psd/markers"
# TwistStamped: simulator truth TCP linear and angular velocity (world)
GROUND_TRUTH_TCP_TWIST = "ground_truth/tcp_twist"
TYPES[PSD_MARKERS] = "geometry_msgs/msg/PoseArray"
TYPES[GROUND_TRUTH_TCP_TWIST] = "geometry_msgs/msg/TwistStamped"
# the TCP twist truth is recorded with the arm's other 1 kHz streams
ARM_SAMPLE_TOPICS = ARM_SAMPLE_TOPICS + (GROUND_TRUTH_TCP_TWIST,)
ARM_EXTRA_TOPICS = {**ARM_EXTRA_TOPICS, GROUND_TRUTH_TCP_TWIST: TYPES[GROUND_TRUTH_TCP_TWIST]}

# appended by flexjoint_estimation (spec 03 §9.2): the end-effector estimator (ee_estimator_node)
# Odometry: real-time MD-KKF TCP pose (world) and twist (TCP axes), covariances; child_frame_id tcp_est (parameter)
EE_ODOM = "ee/mdkkf/odom"
# Odometry: the off-line (recomputed) estimate of an instant offline_lag_ms back, stamped with that instant
EE_ODOM_OFFLINE = "ee/mdkkf/odom_offline"
# AccelWithCovarianceStamped, world axes: linear acceleration of the TCP, angular acceleration (gyro difference)
EE_ACCEL = "ee/mdkkf/accel"
EE_ESTIMATOR_RESET = "ee_estimator/reset"      # std_srvs/Trigger: measure the rate and start again
TYPES[EE_ODOM] = "nav_msgs/msg/Odometry"
TYPES[EE_ODOM_OFFLINE] = "nav_msgs/msg/Odometry"
TYPES[EE_ACCEL] = "geometry_msgs/msg/AccelWithCovarianceStamped"

# --- the arm estimator (estimator_node robot:=fanuc_m16ib, seed ch. 5; flexjoint_estimation.arm_estimator_node).
# LOAD_ESTIMATE carries the six joints (position, velocity); stamps = the samples estimated.
# JointState: name = '<joint>/<field>' (ddq, var_q, var_dq, var_ddq), position = values
ARM_ESTIMATE_DETAIL = "load_estimate/detail"
# Odometry world -> tcp_est: FK of the estimate, covariances J diag(var) J^T; twist in the TCP axes
ARM_ESTIMATE_TCP = "load_estimate/tcp"
# AccelWithCovarianceStamped, world: classical acceleration of the TCP (J qdd + J' qd)
ARM_ESTIMATE_TCP_ACCEL = "load_estimate/tcp_accel"
TYPES[ARM_ESTIMATE_DETAIL] = "sensor_msgs/msg/JointState"
TYPES[ARM_ESTIMATE_TCP] = "nav_msgs/msg/Odometry"
TYPES[ARM_ESTIMATE_TCP_ACCEL] = "geometry_msgs/msg/AccelWithCovarianceStamped"
