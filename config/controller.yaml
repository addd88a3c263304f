# Parameters of the controller node, every one with its default (table and meaning in
# doc/controller.md). Generated from tyre_soil_ros/schemas/controller.py by
# `python -m tyre_soil_ros.tools.config_files`: edit the schema, not this file.
#   ros2 run tyre_soil_ros controller --ros-args --params-file <share>/config/controller.yaml
# Units: SI except pressures in kPa where the name says so.
# Default gains: `tyre-soil tune --soil dry_sand_lll --plant paper --actuation force`
# (doc/controller.md gives the run and its margins).
controller:
  ros__parameters:
    executor: 'events'                      # events | single; read-only
    realtime_priority: 0                    # read-only
    deaf_exit_s: 10.0                       # s
    kp: 1409.0                              # N/m
    ki: 3760100.0                           # N/(m s)
    kd: 20.01                               # N s/m
    derivative_filter_s: 0.002              # s
    anti_windup: 'back_calculation'         # back_calculation | conditional | none
    tracking_time_s: 0.05                   # s
    force_min_n: -50000.0                   # N
    force_max_n: 50000.0                    # N
    force_rate_limit_n_per_s: 1000000.0     # N/s
    feedforward_n: 0.0                      # N
    automatic: true
    manual_force_n: 0.0                     # N
    mode: 'deflection'                      # deflection | target
    target_sinkage_m: 0.08                  # m
    actuation: 'force'                      # force | pressure
    tyre: 'feda'                            # feda | hmmwv; read-only
    nominal_pressure_kpa: 276.0             # kPa
    ctis_min_kpa: 100.0                     # kPa
    ctis_max_kpa: 700.0                     # kPa
    pressure_rate_kpa_per_s: 10.0           # kPa/s
    nominal_load_n: 16929.0                 # N
    estimate_timeout_s: 0.2                 # s
    max_estimate_age_s: 0.0                 # s
    watchdog_period_s: 0.05                 # s; read-only
    latency_warn_s: 0.04                    # s
    stamp_tolerance_s: 0.0005               # s
    max_sinkage_m: 1.0                      # m
    max_load_n: 1000000.0                   # N
    load_timeout_s: 1.0                     # s
    actuator_check: true
    actuator_tolerance_n: 2000.0            # N
    actuator_window_s: 0.1                  # s
    frame_id: 'wheel'                       # read-only
    diagnostics_period_s: 1.0               # s; read-only
