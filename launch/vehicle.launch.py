"""Launch the vehicle (vehicle simulator, hosted estimators, vehicle planner) on Jazzy.

    ros2 launch tyre_soil_ros vehicle.launch.py vehicle:=feda_4x4 route:=demo_route \
        wheels:=fl,fr,rl,rr use_sim_time:=false preview:=true
    ros2 launch tyre_soil_ros vehicle.launch.py actuation:=none      # passive: no planner

The same three processes as the venv ``bringup --vehicle``: ``vehicle_simulator`` (every
wheel's simulator node, the route, the shared compressor), ``vehicle_host --role
estimator`` (one estimator per wheel in /wheel_<id>, one executor) and ``vehicle_planner``.
``actuation:=none`` drives the vehicle passive (as ``bringup --vehicle --actuation none``):
no planner, every tyre held at the rated pressure of its static load.
``vehicle`` and ``route`` are shipped names (config/vehicles, config/routes) or paths;
``wheels`` must list the vehicle file's wheels (feda_6x6: fl,fr,ml,mr,rl,rr). A process that
dies is started again after ``respawn_delay`` seconds (launch's respawn). Every process runs
under SCHED_FIFO priority ``realtime_priority`` (as bringup: 20 by default; 0: normal). No
``name`` is
given to a process: launch would remap ``__node`` for every node of it, and the simulator
and estimator processes each hold one node per wheel.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from tyre_soil_ros.bringup import (DDS_PROFILES_VARIABLE, dds_profiles_file,
                                   LOOP_REALTIME_PRIORITY)

#: Seconds from a process's death to its restart (as bringup's --respawn-delay default).
RESPAWN_DELAY_S = 1.0


def _file(kind, text):
    """A vehicle or route: a path, or a shipped name."""
    if os.path.isfile(text):
        return text
    return os.path.join(get_package_share_directory('tyre_soil_ros'), 'config',
                        f'{kind}s', f'{text}.yaml')


def _processes(context):
    get = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    sim_time = get('use_sim_time').lower() == 'true'
    vehicle, route = _file('vehicle', get('vehicle')), _file('route', get('route'))
    realtime = int(get('realtime_priority'))
    common = {'use_sim_time': sim_time, 'realtime_priority': realtime}
    host_params = ['--param', f'use_sim_time={"true" if sim_time else "false"}',
                   '--param', f'realtime_priority={realtime}']
    actuation = get('actuation')
    if actuation not in ('pressure', 'none'):
        raise ValueError(f'actuation:={actuation}: expected pressure (the vehicle planner) '
                         'or none (passive)')
    processes = [
        Node(package='tyre_soil_ros', executable='vehicle_simulator',
             output='screen', respawn=True, respawn_delay=RESPAWN_DELAY_S,
             parameters=[{'vehicle_file': vehicle, 'route_file': route,
                          'publish_clock': sim_time, 'realtime_priority': realtime,
                          'route_start_s': float(get('route_start_s'))}]),
        Node(package='tyre_soil_ros', executable='vehicle_host',
             output='screen', respawn=True, respawn_delay=RESPAWN_DELAY_S,
             arguments=['--role', 'estimator', '--wheels', get('wheels'), *host_params]),
        Node(package='tyre_soil_ros', executable='vehicle_planner',
             output='screen', respawn=True, respawn_delay=RESPAWN_DELAY_S,
             parameters=[{**common, 'vehicle_file': vehicle,
                          'preview': get('preview').lower() == 'true'}]),
    ]
    return processes if actuation == 'pressure' else processes[:2]


def generate_launch_description():
    # The nodes' Fast DDS profile, as bringup's (the user's FASTRTPS_DEFAULT_PROFILES_FILE
    # if set, else config/fastdds_profile.xml).
    profile = dds_profiles_file()
    return LaunchDescription(([SetEnvironmentVariable(DDS_PROFILES_VARIABLE, profile)]
                              if profile else []) + [
        DeclareLaunchArgument('vehicle', default_value='feda_4x4',
                              description='vehicle file or shipped name'),
        DeclareLaunchArgument('route', default_value='demo_route',
                              description='route file or shipped name'),
        DeclareLaunchArgument('wheels', default_value='fl,fr,rl,rr',
                              description="the vehicle's wheels (namespaces /wheel_<id>)"),
        DeclareLaunchArgument('route_start_s', default_value='0.0',
                              description='start part-way along the route (s)'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='the simulator publishes /clock, others follow it'),
        DeclareLaunchArgument('actuation', default_value='pressure',
                              description='pressure: the vehicle planner commands the CTIS; '
                              'none: passive (no planner)'),
        DeclareLaunchArgument('preview', default_value='true',
                              description='the rear axle uses the front axle\'s soil'),
        DeclareLaunchArgument('realtime_priority', default_value=str(LOOP_REALTIME_PRIORITY),
                              description='SCHED_FIFO priority of every process (1-98), 0: '
                              'none'),
        OpaqueFunction(function=_processes),
    ])
