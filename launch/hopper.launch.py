"""The hopper node suite for ROS 2 Jazzy: sim, controller, teleop (script mode), record.

    ros2 launch hopper_sim hopper.launch.py scenario:=fig10 mode:=lockstep bag:=/tmp/fig10
    ros2 launch hopper_sim hopper.launch.py scenario:=fig11 mode:=realtime publish_markers:=true

The nodes, their parameters and the launch arguments (``ros2 launch hopper_sim
hopper.launch.py --show-args``: scenario, mode, bag, storage, params_file,
duration, rt_priority, publish_markers, stats_file) come from
hopper_sim.app.system, the table ``hopper launch SCENARIO --bag OUT`` starts its
processes from.  The sim starts paused; teleop starts it once every link is up
and plays the schedule (holding the sim at each action in lockstep, so the run
reproduces ``hopper run``); when teleop is done, everything shuts down.

Security defaults, as ``hopper launch``: the nodes get ROS_DOMAIN_ID=42 and
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the environment sets them
(README, "Safety and faults").
"""
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    OpaqueFunction,
    RegisterEventHandler,
    SetEnvironmentVariable,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import EnvironmentVariable, LaunchConfiguration
from launch_ros.actions import Node

from hopper_sim.app import system
from launch import LaunchDescription


def _suite(context):
    """The suite's Node actions for this launch's arguments (hopper_sim.app.system)."""
    args = system.LaunchArgs.from_strings({
        name: LaunchConfiguration(name).perform(context) for name in system.LAUNCH_ARGUMENTS})
    actions = {}
    for spec in system.nodes(args):
        actions[spec.name] = Node(
            package='hopper_sim', executable=spec.executable, name=spec.name, output='screen',
            parameters=([spec.params_file] if spec.params_file else []) + [spec.params],
            prefix=f'nice -n {spec.nice}' if spec.nice else None)
    return [*actions.values(), RegisterEventHandler(OnProcessExit(
        target_action=actions[system.ENDS_RUN],
        on_exit=[EmitEvent(event=Shutdown(reason='scenario finished'))]))]


def generate_launch_description():
    return LaunchDescription([
        # the user's environment wins; otherwise a private domain, this host only
        SetEnvironmentVariable('ROS_DOMAIN_ID',
                               EnvironmentVariable('ROS_DOMAIN_ID', default_value='42')),
        SetEnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE',
                               EnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE',
                                                   default_value='LOCALHOST')),
        *(DeclareLaunchArgument(name, default_value=default, description=doc)
          for name, (default, doc) in system.LAUNCH_ARGUMENTS.items()),
        OpaqueFunction(function=_suite),
    ])
