"""The hopper node suite for ROS 2 Jazzy: sim, controller, teleop (script mode), record.

    ros2 launch hopper_sim hopper.launch.py scenario:=fig10 mode:=lockstep bag:=/tmp/fig10
    ros2 launch hopper_sim hopper.launch.py scenario:=fig11 mode:=realtime publish_markers:=true
    ros2 launch hopper_sim hopper.launch.py scenario:='' namespace:=hopper1   # open-ended

The nodes, their parameters and the launch arguments (``ros2 launch hopper_sim
hopper.launch.py --show-args``: scenario, mode, bag, storage, params_file,
duration, rt_priority, publish_markers, stats_file, namespace) come from
hopper_sim.app.system, the table ``hopper launch SCENARIO --bag OUT`` starts its
processes from.  With a scenario the sim starts paused; teleop starts it once
every link is up and plays the schedule (holding the sim at each action in
lockstep, so the run reproduces ``hopper run``); when teleop is done, everything
shuts down.  With ``scenario:=''`` the sim starts at once and hops in place until
you stop the launch; steer it with ``ros2 topic pub`` or ``ros2 run hopper_sim
teleop`` (the keyboard) in another terminal.

Names: the ``namespace`` argument, or a PushRosNamespace of an including launch
file (the two compose: /pushed/namespace), puts every node in that namespace; the
topics are relative and follow it.

The environment is the user's: this file sets neither ROS_DOMAIN_ID nor the
discovery range, so ``ros2 topic``, ``ros2 param`` and ``ros2 bag`` from the same
shell reach the nodes.
"""
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    OpaqueFunction,
    RegisterEventHandler,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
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
            # relative (None at the root): it composes with an including file's
            # PushRosNamespace, as launch_ros joins a Node's relative namespace to it
            namespace=spec.namespace.lstrip('/') or None,
            remappings=list(spec.remappings),
            parameters=([spec.params_file] if spec.params_file else []) + [spec.params],
            prefix=f'nice -n {spec.nice}' if spec.nice else None)
    if system.ENDS_RUN not in actions:   # open-ended: runs until the launch is stopped
        return list(actions.values())
    return [*actions.values(), RegisterEventHandler(OnProcessExit(
        target_action=actions[system.ENDS_RUN],
        on_exit=[EmitEvent(event=Shutdown(reason='scenario finished'))]))]


def generate_launch_description():
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=doc)
          for name, (default, doc) in system.LAUNCH_ARGUMENTS.items()),
        OpaqueFunction(function=_suite),
    ])
