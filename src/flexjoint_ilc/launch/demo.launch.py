"""Single-joint graph: plant, controller, load-side estimator and bag recorder (seed ch. 2, 3, 8).

    ros2 launch flexjoint_ilc demo.launch.py [params_file:=my.yaml] [namespace:=/cell1]

The plant steps in lockstep with the controller from launch on (``autostart``); the recorder
writes a bag when an ``ilc/iteration_meta`` message asks for one (``campaign`` sends it). The
model numbers are not in the params file: the plant and controller read the packaged model YAML
(``robot`` / ``config_file``, share/flexjoint_sim/config/single_joint.yaml).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    """Plant, controller, estimator and recorder with one params file."""
    params = LaunchConfiguration('params_file')
    estimator_defaults = os.path.join(get_package_share_directory('flexjoint_estimation'),
                                      'config', 'estimator.yaml')
    ns = LaunchConfiguration('namespace')
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file',
            default_value=os.path.join(get_package_share_directory('flexjoint_ilc'), 'config', 'demo.yaml'),
            description='ros__parameters of plant, controller, estimator and recorder'),
        DeclareLaunchArgument('namespace', default_value='', description='namespace of every node'),
        Node(package='flexjoint_sim', executable='plant_node', name='plant', namespace=ns,
             parameters=[params], output='screen'),
        Node(package='flexjoint_control', executable='controller_node', name='controller', namespace=ns,
             parameters=[params], output='screen'),
        # the estimator's own defaults first, the graph's settings over them
        Node(package='flexjoint_estimation', executable='estimator_node', name='estimator', namespace=ns,
             parameters=[estimator_defaults, params], output='screen'),
        Node(package='flexjoint_ilc', executable='recorder_node', name='recorder', namespace=ns,
             parameters=[params], output='screen'),
    ])
