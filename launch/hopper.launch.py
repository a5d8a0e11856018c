"""The hopper node suite for ROS 2 Jazzy: sim, controller, teleop (script mode), record.

    ros2 launch hopper_sim hopper.launch.py scenario:=fig10 mode:=lockstep bag:=/tmp/fig10
    ros2 launch hopper_sim hopper.launch.py scenario:=fig11 mode:=realtime publish_markers:=true

Arguments: scenario (name in share/hopper_sim/config/scenarios, or a file),
mode (lockstep | realtime), bag (output directory; empty: no recording),
params_file (default share/hopper_sim/config/hopper.yaml; the scenario's
``set:`` overrides apply on top of it), publish_markers (RViz/Foxglove),
rt_priority (SCHED_FIFO for sim and controller where permitted; 0: off).
The sim starts paused; teleop starts it once every link is up and plays the
schedule (holding the sim at each action in lockstep, so the run reproduces
``hopper run``); when teleop is done, everything shuts down.  Without ros2
launch, ``hopper launch SCENARIO --bag OUT`` does the same.

Security defaults, as ``hopper launch``: the nodes get ROS_DOMAIN_ID=42 and
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the environment sets them
(README, "Safety and faults").
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    RegisterEventHandler,
    SetEnvironmentVariable,
)
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import EnvironmentVariable, LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from launch import LaunchDescription


def generate_launch_description():
    share = get_package_share_directory('hopper_sim')
    scenario = LaunchConfiguration('scenario')
    mode = LaunchConfiguration('mode')
    bag = LaunchConfiguration('bag')
    params_file = LaunchConfiguration('params_file')
    recording = PythonExpression(["'", bag, "' != ''"])
    # the links each publisher waits for: controller (+ recorder)
    subscribers = ParameterValue(PythonExpression(["2 if '", bag, "' else 1"]), value_type=int)
    lockstep = ParameterValue(PythonExpression(["'", mode, "' == 'lockstep'"]), value_type=bool)
    # /clock comes from the sim.  No node needs use_sim_time: the controller's time is the
    # stamp of the state it answers, teleop follows /clock itself and record stamps from
    # the messages (use_sim_time works too, at the cost of a 1 kHz /clock callback).

    rt_priority = ParameterValue(LaunchConfiguration('rt_priority'), value_type=int)

    record = Node(
        package='hopper_sim', executable='record', name='record', output='screen',
        parameters=[{'bag': bag}],
        condition=IfCondition(recording))
    controller = Node(
        package='hopper_sim', executable='controller', name='controller', output='screen',
        parameters=[params_file, {'scenario': scenario, 'lockstep': lockstep,
                                  'wait_for_subscribers': subscribers,
                                  'rt_priority': rt_priority}])
    sim = Node(
        package='hopper_sim', executable='sim', name='sim', output='screen',
        parameters=[params_file, {'scenario': scenario, 'mode': mode, 'start_paused': True,
                                  'wait_for_subscribers': subscribers,
                                  'rt_priority': rt_priority,
                                  'publish_markers': ParameterValue(
                                      LaunchConfiguration('publish_markers'), value_type=bool)}])
    teleop = Node(
        package='hopper_sim', executable='teleop', name='teleop', output='screen',
        parameters=[{'scenario': scenario, 'sync': lockstep, 'start_sim': True,
                     'wait_for_subscribers': subscribers}])
    return LaunchDescription([
        # the user's environment wins; otherwise a private domain, this host only
        SetEnvironmentVariable('ROS_DOMAIN_ID',
                               EnvironmentVariable('ROS_DOMAIN_ID', default_value='42')),
        SetEnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE',
                               EnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE',
                                                   default_value='LOCALHOST')),
        DeclareLaunchArgument('scenario', default_value='fig10',
                              description='scenario name (config/scenarios) or file'),
        DeclareLaunchArgument('mode', default_value='lockstep',
                              description='lockstep (deterministic) or realtime (1 kHz wall)'),
        DeclareLaunchArgument('bag', default_value='',
                              description='rosbag2 output directory (empty: no recording)'),
        DeclareLaunchArgument('params_file',
                              default_value=os.path.join(share, 'config', 'hopper.yaml'),
                              description='ROS 2 params file for sim and controller'),
        DeclareLaunchArgument('publish_markers', default_value='false',
                              description='visualization_msgs/MarkerArray on /hopper/markers'),
        DeclareLaunchArgument('rt_priority', default_value='0',
                              description='SCHED_FIFO priority of sim and controller (0: off)'),
        record, controller, sim, teleop,
        RegisterEventHandler(OnProcessExit(
            target_action=teleop,
            on_exit=[EmitEvent(event=Shutdown(reason='scenario finished'))])),
    ])
