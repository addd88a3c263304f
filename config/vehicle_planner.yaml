# Parameters of the vehicle_planner node, every one with its default (table and meaning in
# doc/vehicle_planner.md). Generated from tyre_soil_ros/schemas/vehicle_planner.py by
# `python -m tyre_soil_ros.tools.config_files`: edit the schema, not this file.
#   ros2 run tyre_soil_ros vehicle_planner --ros-args --params-file <share>/config/vehicle_planner.yaml
# Units: SI except pressures in kPa where the name says so.
# Commands every wheel's command/tyre_pressure: run it instead of the
# per-wheel planners or controllers (doc/vehicle_nodes.md).
vehicle_planner:
  ros__parameters:
    executor: 'events'                      # events | single; read-only
    realtime_priority: 0                    # read-only
    vehicle_file: ''                        # read-only
    payload_n: -1.0                         # N; read-only
    preview: true
    preview_margin_s: 5.0                   # s
    compressor_budget: true
    deadband_kpa: 1.0                       # kPa
    decision_period_s: 0.1                  # s; read-only
    speed_timeout_s: 0.5                    # s
    frame_id: 'base_link'                   # read-only
    diagnostics_period_s: 1.0               # s; read-only
    speed_table_names: ['emergency', 'mud_sand_snow', 'cross_country', 'highway']
    speed_table_pressures_kpa: [63.69230769230769, 84.92307692307692, 144.36923076923077, 276.0]  # kPa
    speed_table_max_speeds_kmh: [8.0, 16.0, 48.0, 105.0]  # km/h
    max_deflection_ratio: 0.35
    max_soil_stress_kpa: 0.0                # kPa
    ctis_min_kpa: 100.0                     # kPa
    ctis_max_kpa: 700.0                     # kPa
    speed_margin_kmh: 5.0                   # km/h
    standstill_speed_mps: 0.1               # m/s
    advisory_tolerance_kpa: 3.0             # kPa
