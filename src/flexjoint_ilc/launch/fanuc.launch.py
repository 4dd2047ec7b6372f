"""FANUC M-16iB/20 arm graph: 6-DOF plant, controller, bag recorder and the ch. 5 load-side estimator
(seed ch. 5, 9, App. A).

    ros2 launch flexjoint_ilc fanuc.launch.py [params_file:=my.yaml] [namespace:=/cell1]

The arm model (DH table, inertias, gear ratios, stiffnesses, payload, sensors) is the packaged
model YAML share/flexjoint_sim/config/fanuc_m16ib.yaml, chosen by ``robot: fanuc_m16ib``; its
URDF (share/flexjoint_sim/urdf/fanuc_m16ib.urdf) is generated from that YAML. A trajectory is
sent with ``ros2 run flexjoint_sim arm_trajectory``.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    """Arm plant, controller, recorder and estimator with one params file."""
    params = LaunchConfiguration('params_file')
    ns = LaunchConfiguration('namespace')
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file',
            default_value=os.path.join(get_package_share_directory('flexjoint_ilc'), 'config', 'fanuc.yaml'),
            description='ros__parameters of plant, controller, recorder and estimator'),
        DeclareLaunchArgument('namespace', default_value='', description='namespace of every node'),
        Node(package='flexjoint_sim', executable='plant_node', name='plant', namespace=ns,
             parameters=[params], output='screen'),
        Node(package='flexjoint_control', executable='controller_node', name='controller', namespace=ns,
             parameters=[params], output='screen'),
        Node(package='flexjoint_ilc', executable='recorder_node', name='recorder', namespace=ns,
             parameters=[params], output='screen'),
        Node(package='flexjoint_estimation', executable='estimator_node', name='estimator', namespace=ns,
             parameters=[params], output='screen'),
    ])
