"""Launch the pressure-adaptation loop (simulator, estimator, controller or planner) on Jazzy.

    ros2 launch tyre_soil_ros pressure_adaptation.launch.py soil:=paper_dense_sand \
        plant:=pressure actuation:=pressure namespace:=/wheel_fl use_sim_time:=false
    ros2 launch tyre_soil_ros pressure_adaptation.launch.py mode:=optimal   # planner

The same three processes as the venv ``bringup`` executable, each with its parameter file from
share/tyre_soil_ros/config and the command-line choices as overrides. A node that dies is
started again after ``respawn_delay`` seconds (launch's respawn; unlike bringup, launch does
not give up on a node that keeps dying). ``mode:=optimal`` starts the planner instead of the
controller (as ``bringup --mode optimal``; actuation pressure): one node commands the CTIS.
Every node runs under SCHED_FIFO priority ``realtime_priority`` (each node's parameter of
that name; as bringup, 20 by default: ``bringup.LOOP_REALTIME_PRIORITY``; 0: normal).
The nodes get bringup's Fast DDS profile (``FASTRTPS_DEFAULT_PROFILES_FILE``, unless set).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from tyre_soil_ros.bringup import (DDS_PROFILES_VARIABLE, dds_profiles_file,
                                   LOOP_REALTIME_PRIORITY)
from tyre_soil_ros.core.profiles import LOOP_SOIL


#: Seconds from a node's death to its restart (as bringup's --respawn-delay default).
RESPAWN_DELAY_S = 1.0


def generate_launch_description():
    config = os.path.join(get_package_share_directory('tyre_soil_ros'), 'config')
    soil = LaunchConfiguration('soil')
    plant = LaunchConfiguration('plant')
    actuation = LaunchConfiguration('actuation')
    namespace = LaunchConfiguration('namespace')
    sim_time = LaunchConfiguration('use_sim_time')
    mode = LaunchConfiguration('mode')
    realtime = LaunchConfiguration('realtime_priority')
    pid = PythonExpression(["'", actuation, "' != 'none' and '", mode, "' == 'paper'"])
    optimal = PythonExpression(["'", actuation, "' != 'none' and '", mode, "' == 'optimal'"])
    # The nodes' Fast DDS profile, as bringup's: the user's FASTRTPS_DEFAULT_PROFILES_FILE if
    # set, else config/fastdds_profile.xml (doc/robustness.md, "Start-up and restart time").
    profile = dds_profiles_file()
    return LaunchDescription(([SetEnvironmentVariable(DDS_PROFILES_VARIABLE, profile)]
                              if profile else []) + [
        DeclareLaunchArgument('soil', default_value=LOOP_SOIL,
                              description='soil profile name'),
        DeclareLaunchArgument('plant', default_value='pressure',
                              description='paper | pressure'),
        DeclareLaunchArgument('actuation', default_value='pressure',
                              description='none | force | pressure'),
        DeclareLaunchArgument('mode', default_value='paper',
                              description='paper (PID controller) | optimal (planner)'),
        DeclareLaunchArgument('namespace', default_value='', description='e.g. /wheel_fl'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='simulator publishes /clock, others follow it'),
        DeclareLaunchArgument('realtime_priority', default_value=str(LOOP_REALTIME_PRIORITY),
                              description='SCHED_FIFO priority of every node (1-98), 0: none'),
        Node(package='tyre_soil_ros', executable='simulator', name='simulator',
             namespace=namespace, output='screen', respawn=True, respawn_delay=RESPAWN_DELAY_S,
             parameters=[os.path.join(config, 'simulator.yaml'),
                         {'soil_profile': soil, 'plant': plant, 'actuation': actuation,
                          'publish_clock': sim_time, 'realtime_priority': realtime}]),
        Node(package='tyre_soil_ros', executable='estimator', name='estimator',
             namespace=namespace, output='screen', respawn=True, respawn_delay=RESPAWN_DELAY_S,
             parameters=[os.path.join(config, 'estimator.yaml'),
                         {'use_sim_time': sim_time, 'realtime_priority': realtime}]),
        Node(package='tyre_soil_ros', executable='controller', name='controller',
             namespace=namespace, output='screen', respawn=True, respawn_delay=RESPAWN_DELAY_S,
             condition=IfCondition(pid),
             parameters=[os.path.join(config, 'controller.yaml'),
                         {'actuation': actuation, 'use_sim_time': sim_time,
                          'realtime_priority': realtime}]),
        Node(package='tyre_soil_ros', executable='planner', name='planner',
             namespace=namespace, output='screen', respawn=True, respawn_delay=RESPAWN_DELAY_S,
             condition=IfCondition(optimal),
             parameters=[os.path.join(config, 'planner.yaml'),
                         {'use_sim_time': sim_time, 'realtime_priority': realtime}]),
    ])
