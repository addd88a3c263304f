# Parameters of the vehicle_simulator node, every one with its default (table and meaning in
# doc/vehicle_simulator.md). Generated from tyre_soil_ros/schemas/vehicle_simulator.py by
# `python -m tyre_soil_ros.tools.config_files`: edit the schema, not this file.
#   ros2 run tyre_soil_ros vehicle_simulator --ros-args --params-file <share>/config/vehicle_simulator.yaml
# Units: SI except pressures in kPa where the name says so.
# Runs with its wheels' simulator nodes (/wheel_<id>/simulator) in
# one process (doc/vehicle_nodes.md).
vehicle_simulator:
  ros__parameters:
    executor: 'events'                      # events | single; read-only
    realtime_priority: 0                    # read-only
    vehicle_file: ''                        # read-only
    route_file: ''                          # read-only
    payload_n: -1.0                         # N; read-only
    route_start_s: 0.0                      # s; read-only
    plant: 'pressure'                       # paper | pressure; read-only
    internal_step_s: 0.001                  # s; read-only
    update_period_s: 0.02                   # s; read-only
    real_time_factor: 1.0
    paused: false
    publish_clock: false                    # read-only
    noise_seed: 0                           # read-only
    wheel_rate_hz: 50.0                     # Hz; read-only
    deflection_rate_hz: 50.0                # Hz; read-only
    load_rate_hz: 50.0                      # Hz; read-only
    pressure_rate_hz: 20.0                  # Hz; read-only
    truth_rate_hz: 10.0                     # Hz; read-only
    speed_rate_hz: 20.0                     # Hz; read-only
    vehicle_rate_hz: 10.0                   # Hz; read-only
    frame_id: 'base_link'                   # read-only
    diagnostics_period_s: 1.0               # s; read-only
