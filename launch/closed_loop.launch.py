"""Closed loop: plant, controller and recorder, all reading one parameter file.

    ros2 launch ptstab_ros closed_loop.launch.py [params_file:=/path/to/scenario.yaml]
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    default_params = os.path.join(get_package_share_directory('ptstab_ros'), 'config',
                                  'paper_example.yaml')
    params_file = LaunchConfiguration('params_file')
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file', default_value=default_params,
            description='ROS parameter file (ros__parameters under /**) for all three nodes'),
        Node(package='ptstab_ros', executable='plant', name='plant', output='screen',
             parameters=[params_file]),
        Node(package='ptstab_ros', executable='controller', name='controller',
             output='screen', parameters=[params_file]),
        Node(package='ptstab_ros', executable='recorder', name='recorder', output='screen',
             parameters=[params_file]),
    ])
