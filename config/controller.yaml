# Parameters of the controller node (tyre_soil_ros/controller_node.py; table in doc/controller.md).
#   ros2 run tyre_soil_ros controller --ros-args --params-file <share>/config/controller.yaml
# Units: SI except pressures in kPa where the name says so.
# Default gains: `tyre-soil tune --soil dry_sand_lll --plant paper --actuation force`
# (seed 0; deflection step response of the paper plant on dry sand LLL, FEDA at 276 kPa,
# 16 929 N; bounds overshoot <= 20 %, rise <= 0.3 s, settling (2 %) <= 3 s; doc/controller.md).
controller:
  ros__parameters:
    # PID
    kp: 1409.0                      # N/m
    ki: 3760100.0                   # N/(m s)
    kd: 20.01                       # N s/m (derivative on the measurement)
    derivative_filter_s: 0.002
    anti_windup: back_calculation   # back_calculation | conditional | none
    tracking_time_s: 0.05
    force_min_n: -50000.0
    force_max_n: 50000.0
    force_rate_limit_n_per_s: 1000000.0
    feedforward_n: 0.0
    automatic: true
    manual_force_n: 0.0
    # error convention
    mode: deflection                # deflection (e = delta - Zs, the paper) | target
    target_sinkage_m: 0.08          # target mode: e = target_sinkage_m - Zs
    actuation: force                # force | pressure (which command the plant obeys)
    # pressure mapping (the equivalent inflation-pressure setpoint)
    tyre: feda                      # read-only
    nominal_pressure_kpa: 276.0
    ctis_min_kpa: 100.0
    ctis_max_kpa: 700.0
    pressure_rate_kpa_per_s: 10.0
    nominal_load_n: 16929.0
    # safety
    estimate_timeout_s: 0.2
    watchdog_period_s: 0.05         # read-only
    latency_warn_s: 0.04            # force actuation: WARN when answered estimates are older
    stamp_tolerance_s: 0.0005
    max_sinkage_m: 1.0
    max_load_n: 1000000.0
    load_timeout_s: 1.0
    frame_id: wheel                 # read-only
    diagnostics_period_s: 1.0       # read-only
