"""The load-side estimator alone, on a real robot's topics (seed ch. 3-5).

    ros2 launch flexjoint_estimation estimator_on_robot.launch.py \
        joint_states:=/my_robot/joint_states imu_1:=/my_robot/link_imu_a imu_2:=/my_robot/link_imu_b

Inputs are best-effort by default (they match a driver's sensor-data QoS); the filter and its
tuning are the params file's (default: share/flexjoint_estimation/config/estimator.yaml).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

# (our topic name, launch argument, what the driver must publish there)
INPUTS = (
    ('joint_states', 'joint_states', 'sensor_msgs/JointState: motor-side angle, velocity, effort'),
    ('load/imu_1', 'imu_1', 'sensor_msgs/Imu: load-side accelerometer 1'),
    ('load/imu_2', 'imu_2', 'sensor_msgs/Imu: load-side accelerometer 2'),
    ('effort_command', 'effort_command', 'sensor_msgs/JointState: the motor torque commanded'),
)


def generate_launch_description():
    """One estimator node, its inputs remapped by launch arguments."""
    default_params = os.path.join(get_package_share_directory('flexjoint_estimation'), 'config', 'estimator.yaml')
    args = [
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='ros__parameters of the estimator (section estimator:)'),
        DeclareLaunchArgument('namespace', default_value='', description='namespace of the node'),
        DeclareLaunchArgument('use_sim_time', default_value='false', choices=['true', 'false'],
                              description='stamp by /clock (bag replay, simulation)'),
    ]
    args += [DeclareLaunchArgument(arg, default_value=topic, description=what) for topic, arg, what in INPUTS]
    return LaunchDescription(args + [
        Node(package='flexjoint_estimation', executable='estimator_node', name='estimator',
             namespace=LaunchConfiguration('namespace'),
             parameters=[LaunchConfiguration('params_file'),
                         {'use_sim_time': LaunchConfiguration('use_sim_time')}],
             remappings=[(topic, LaunchConfiguration(arg)) for topic, arg, _ in INPUTS],
             output='screen'),
    ])
