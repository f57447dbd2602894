# SPDX-License-Identifier: Apache-2.0
"""
Closed loop: plant, controller and recorder, all reading one parameter file.

    ros2 launch ptstab_ros closed_loop.launch.py [params_file:=scenario.yaml]
        [output:=run.mcap] [mode:=lockstep|realtime]

How it ends:
- the plant exits 0 at its ``stop_time``; the recorder sees the ``state`` topic without a
  publisher, finishes its file and exits 0 (``stop_on_plant_exit``), and its exit shuts the
  launch down: the controller gets SIGINT and exits 0;
- Ctrl-C (SIGINT) ends all three, each exits 0 and the file is finished;
- a node that fails (e.g. the controller refusing an invalid design with exit 2, or the plant
  a bad parameter) shuts the launch down at once instead of leaving the others waiting.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, RegisterEventHandler, Shutdown
from launch.event_handlers import OnProcessExit
from launch.events.process import ProcessExited
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _on_exit(ending: bool):
    """Shut the launch down when a node ended with an error, or, if `ending`, in any case."""
    def handler(event: ProcessExited, _context: LaunchContext) -> list:
        if ending or event.returncode != 0:
            return [Shutdown(reason=f'{event.action.name} exited with {event.returncode}')]
        return []
    return handler


def _nodes(context: LaunchContext) -> list:
    params_file = LaunchConfiguration('params_file').perform(context)
    mode = LaunchConfiguration('mode').perform(context)
    output = LaunchConfiguration('output').perform(context)
    # An empty argument keeps what the parameter file (or the node's default) says.
    # Lockstep: the first state waits for the recorder too (it subscribes to `state` once it
    # has seen the plant), so a recorder matched late by DDS misses none of a fast run.
    plant = Node(package='ptstab_ros', executable='plant', name='plant', output='screen',
                 parameters=[params_file, {'min_subscribers': 2}]
                 + ([{'mode': mode}] if mode else []))
    controller = Node(package='ptstab_ros', executable='controller', name='controller',
                      output='screen', parameters=[params_file])
    recorder = Node(package='ptstab_ros', executable='recorder', name='recorder',
                    output='screen',
                    parameters=[params_file] + ([{'output': output}] if output else []))
    return [
        RegisterEventHandler(OnProcessExit(target_action=plant, on_exit=_on_exit(False))),
        RegisterEventHandler(OnProcessExit(target_action=controller, on_exit=_on_exit(False))),
        RegisterEventHandler(OnProcessExit(target_action=recorder, on_exit=_on_exit(True))),
        plant, controller, recorder,
    ]


def generate_launch_description() -> LaunchDescription:
    default_params = os.path.join(get_package_share_directory('ptstab_ros'), 'config',
                                  'paper_example.yaml')
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file', default_value=default_params,
            description='ROS parameter file (ros__parameters under /**) for all three nodes'),
        DeclareLaunchArgument(
            'output', default_value='',
            description="MCAP file the recorder writes; empty: the parameter file's "
                        "'output', else run.mcap in the working directory"),
        DeclareLaunchArgument(
            'mode', default_value='',
            description="plant mode, lockstep or realtime; empty: the parameter file's"),
        OpaqueFunction(function=_nodes),
    ])
