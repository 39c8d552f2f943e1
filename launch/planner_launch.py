"""ros2 launch orientation_planner planner_launch.py: planner_node with a parameters file."""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    """Start the planner with a parameters file; its topics can be remapped by argument."""
    default_params = os.path.join(get_package_share_directory('orientation_planner'), 'config',
                                  'planner.yaml')
    arguments = [
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='planner parameters (YAML), keyed /** as the shipped '
                              'file is, so that they apply under any namespace'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the node and its topics'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='run on /clock'),
        DeclareLaunchArgument('waypoints_topic', default_value='waypoints',
                              description='PoseArray input'),
        DeclareLaunchArgument('pose_topic', default_value='pose',
                              description='PoseStamped output'),
    ]
    planner = Node(
        package='orientation_planner',
        executable='planner_node',
        name='orientation_planner',
        namespace=LaunchConfiguration('namespace'),
        parameters=[LaunchConfiguration('params_file'),
                    {'use_sim_time': LaunchConfiguration('use_sim_time')}],
        remappings=[('waypoints', LaunchConfiguration('waypoints_topic')),
                    ('pose', LaunchConfiguration('pose_topic'))],
        output='screen',
        emulate_tty=True,
    )
    return LaunchDescription(arguments + [planner])
