"""The end-effector (MD-KKF) estimator alone, on a robot's topics (seed ch. 4).

    ros2 launch flexjoint_estimation ee_estimator_on_robot.launch.py \
        imu:=/my_robot/tool_imu vision:=/tracker/tcp_point joint_states:=/my_robot/joint_states

Inputs are best-effort by default (they match a driver's sensor-data QoS); the filter and its
tuning are the params file's (default: share/flexjoint_estimation/config/ee_estimator.yaml).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

# (our topic name, launch argument, what the driver must publish there)
INPUTS = (
    ('ee/imu', 'imu', 'sensor_msgs/Imu: end-effector gyro + specific force, IMU axes, frame ee_imu'),
    ('vision/tcp', 'vision', 'geometry_msgs/PointStamped: TCP position, frame world, stamped at capture'),
    ('joint_states', 'joint_states', 'sensor_msgs/JointState: motor encoders (initial orientation at rest)'),
)


def generate_launch_description():
    """One ee_estimator node, its inputs remapped by launch arguments."""
    default_params = os.path.join(get_package_share_directory('flexjoint_estimation'), 'config',
                                  'ee_estimator.yaml')
    args = [
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='ros__parameters of the ee_estimator (section ee_estimator:)'),
        DeclareLaunchArgument('namespace', default_value='', description='namespace of the node'),
        DeclareLaunchArgument('use_sim_time', default_value='false', choices=['true', 'false'],
                              description='stamp by /clock (bag replay, simulation)'),
    ]
    args += [DeclareLaunchArgument(arg, default_value=topic, description=what) for topic, arg, what in INPUTS]
    return LaunchDescription(args + [
        Node(package='flexjoint_estimation', executable='ee_estimator_node', name='ee_estimator',
             namespace=LaunchConfiguration('namespace'),
             parameters=[LaunchConfiguration('params_file'),
                         {'use_sim_time': LaunchConfiguration('use_sim_time')}],
             remappings=[(topic, LaunchConfiguration(arg)) for topic, arg, _ in INPUTS],
             output='screen'),
    ])
