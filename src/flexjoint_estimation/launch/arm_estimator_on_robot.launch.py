"""The six-joint load-side estimator alone, on a real arm's topics (seed ch. 5).

    ros2 launch flexjoint_estimation arm_estimator_on_robot.launch.py \
        joint_states:=/my_arm/joint_states imu:=/my_arm/tool_imu

Inputs are best-effort by default (they match a driver's sensor-data QoS); the model is the arm
YAML (config_file, default the packaged fanuc_m16ib.yaml), the settings the params file's
(default: share/flexjoint_estimation/config/arm_estimator.yaml, section estimator:).
"""
from flexjoint_estimation.launch_util import node_on_robot

# (our topic name, launch argument, what the driver must publish there)
INPUTS = (
    ('joint_states', 'joint_states', 'sensor_msgs/JointState: motor encoders / N (position, velocity), '
     'applied motor torque (effort)'),
    ('ee/imu', 'imu', 'sensor_msgs/Imu: the tool IMU (angular_velocity, linear_acceleration = specific force)'),
)


def generate_launch_description():
    """One estimator node (robot fanuc_m16ib), its inputs remapped by launch arguments."""
    return node_on_robot('flexjoint_estimation', 'estimator_node', 'estimator', INPUTS, 'arm_estimator')
