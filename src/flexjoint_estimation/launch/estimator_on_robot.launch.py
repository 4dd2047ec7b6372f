"""The load-side estimator alone, on a real robot's topics (seed ch. 3-5).

    ros2 launch flexjoint_estimation estimator_on_robot.launch.py \
        joint_states:=/my_robot/joint_states imu_1:=/my_robot/link_imu_a imu_2:=/my_robot/link_imu_b

Inputs are best-effort by default (they match a driver's sensor-data QoS); the filter and its
tuning are the params file's (default: share/flexjoint_estimation/config/estimator.yaml).
"""
from flexjoint_estimation.launch_util import node_on_robot

# (our topic name, launch argument, what the driver must publish there)
INPUTS = (
    ('joint_states', 'joint_states', 'sensor_msgs/JointState: motor-side angle, velocity, effort'),
    ('load/imu_1', 'imu_1', 'sensor_msgs/Imu: load-side accelerometer 1'),
    ('load/imu_2', 'imu_2', 'sensor_msgs/Imu: load-side accelerometer 2'),
    ('effort_command', 'effort_command', 'sensor_msgs/JointState: the motor torque commanded'),
)


def generate_launch_description():
    """One estimator node, its inputs remapped by launch arguments."""
    return node_on_robot('flexjoint_estimation', 'estimator_node', 'estimator', INPUTS)
