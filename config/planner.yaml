# Parameters of the planner node, every one with its default (table and meaning in
# doc/planner.md). Generated from tyre_soil_ros/schemas/planner.py by
# `python -m tyre_soil_ros.tools.config_files`: edit the schema, not this file.
#   ros2 run tyre_soil_ros planner --ros-args --params-file <share>/config/planner.yaml
# Units: SI except pressures in kPa where the name says so.
# Safety limits (speed table, deflection, compaction, CTIS range) may only be
# tightened while the vehicle moves; run it instead of the controller.
planner:
  ros__parameters:
    executor: 'events'                      # events | single; read-only
    realtime_priority: 0                    # read-only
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
    pressure_rate_kpa_per_s: 10.0           # kPa/s
    flexing_coefficient: 0.01
    flexing_pressure_exponent: -0.4
    strength_profile: 'paper_loose_sand'
    nominal_load_n: 16929.0                 # N
    decision_period_s: 0.1                  # s; read-only
    max_speed_mps: 60.0                     # m/s
    speed_timeout_s: 0.5                    # s
    load_timeout_s: 1.0                     # s
    soil_timeout_s: 30.0                    # s
    max_load_n: 1000000.0                   # N
    frame_id: 'wheel'                       # read-only
    diagnostics_period_s: 1.0               # s; read-only
