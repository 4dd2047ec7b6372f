"""The scaffold of the `*_on_robot.launch.py` files: one node of ours on a robot's topics.

Each input is remapped by a launch argument named after it, the tuning comes from a params file
(default: the package's config/<node>.yaml), plus `namespace` and `use_sim_time`. Imported only by
launch files, so the ROS `launch` packages are needed only there.
"""
import os


def node_on_robot(package: str, executable: str, name: str, inputs, params_name: str = ""):
    """LaunchDescription of `executable` as node `name`; inputs: (our topic, launch argument, what
    the driver must publish there), in the order `ros2 launch --show-args` lists them; params_name:
    the packaged params file config/<params_name>.yaml (default: the node's name)."""
    from ament_index_python.packages import get_package_share_directory
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    default_params = os.path.join(get_package_share_directory(package), 'config', f'{params_name or name}.yaml')
    args = [
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description=f'ros__parameters of the {name} (section {name}:)'),
        DeclareLaunchArgument('namespace', default_value='', description='namespace of the node'),
        DeclareLaunchArgument('use_sim_time', default_value='false', choices=['true', 'false'],
                              description='stamp by /clock (bag replay, simulation)'),
    ]
    args += [DeclareLaunchArgument(arg, default_value=topic, description=what) for topic, arg, what in inputs]
    return LaunchDescription(args + [
        Node(package=package, executable=executable, name=name,
             namespace=LaunchConfiguration('namespace'),
             parameters=[LaunchConfiguration('params_file'),
                         {'use_sim_time': LaunchConfiguration('use_sim_time')}],
             remappings=[(topic, LaunchConfiguration(arg)) for topic, arg, _ in inputs],
             output='screen'),
    ])
