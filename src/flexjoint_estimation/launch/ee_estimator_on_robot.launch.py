"""The end-effector (MD-KKF) estimator alone, on a robot's topics (seed ch. 4).

    ros2 launch flexjoint_estimation ee_estimator_on_robot.launch.py \
        imu:=/my_robot/tool_imu vision:=/tracker/tcp_point joint_states:=/my_robot/joint_states

Inputs are best-effort by default (they match a driver's sensor-data QoS); the filter and its
tuning are the params file's (default: share/flexjoint_estimation/config/ee_estimator.yaml).
"""
from flexjoint_estimation.launch_util import node_on_robot

# (our topic name, launch argument, what the driver must publish there)
INPUTS = (
    ('ee/imu', 'imu', 'sensor_msgs/Imu: end-effector gyro + specific force, IMU axes, frame ee_imu'),
    ('vision/tcp', 'vision', 'geometry_msgs/PointStamped: TCP position, frame world, stamped at capture'),
    ('joint_states', 'joint_states', 'sensor_msgs/JointState: motor encoders (initial orientation at rest)'),
)


def generate_launch_description():
    """One ee_estimator node, its inputs remapped by launch arguments."""
    return node_on_robot('flexjoint_estimation', 'ee_estimator_node', 'ee_estimator', INPUTS)
