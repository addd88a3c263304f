# Parameters of the estimator node, every one with its default (table and meaning in
# doc/estimator.md). Generated from tyre_soil_ros/schemas/estimator.py by
# `python -m tyre_soil_ros.tools.config_files`: edit the schema, not this file.
#   ros2 run tyre_soil_ros estimator --ros-args --params-file <share>/config/estimator.yaml
# Units: SI except pressures in kPa where the name says so.
# Run with use_sim_time:=true when the simulator publishes /clock
# (publish_clock: true).
estimator:
  ros__parameters:
    executor: 'events'                      # events | single; read-only
    realtime_priority: 0                    # read-only
    deaf_exit_s: 10.0                       # s
    sensor_queue_depth: 5                   # read-only
    nominal_profile: 'paper_loose_sand'
    soil_profile_file: ''                   # read-only
    tyre: 'feda'                            # feda | hmmwv; read-only
    nominal_load_n: 16929.0                 # N; read-only
    nominal_pressure_kpa: 276.0             # kPa; read-only
    subsoil_compliance_fraction: 0.5        # read-only
    soil_damping_pa_s_per_m: 30000.0        # Pa s/m; read-only
    subsoil_damping: 'lysmer'               # none | lysmer; read-only
    wheel_noise_m: 0.0005                   # m
    wheel_velocity_noise_mps: 0.01          # m/s
    deflection_noise_m: 0.0005              # m
    deflection_velocity_noise_mps: 0.01     # m/s
    load_noise_n: 50.0                      # N
    accel_noise: 0.1                        # m/s^2/sqrt(Hz)
    subsoil_accel_noise: 0.05               # m/s^2/sqrt(Hz)
    stiffness_walk: 0.001                   # 1/sqrt(s)
    mass_walk: 0.003                        # 1/sqrt(s)
    gate_chi2: 30.0
    max_consecutive_rejections: 3
    nis_window: 500
    nis_alpha: 0.001
    divergence_windows: 3
    initial_stiffness_n_per_m: 0.0          # N/m
    initial_log_stiffness_sigma: 1.5
    initial_log_mass_sigma: 0.7
    force_input: 'measured'                 # measured | command | none
    force_timeout_s: 0.5                    # s
    actuator_force_noise_n: 50.0            # N
    sensor_timeout_s: 0.1                   # s
    invalid_after_s: 0.5                    # s
    max_stamp_age_s: 1.0                    # s
    max_future_s: 0.05                      # s
    publish_rate_hz: 200.0                  # Hz
    history_length_s: 0.5                   # s
    lift_off_gap_m: 0.002                   # m
    touch_down_settle_s: 0.3                # s
    bekker_sample_period_s: 0.05            # s; read-only
    bekker_max_sinkage_rate_mps: 0.005      # m/s; read-only
    bekker_min_samples: 20                  # read-only
    bekker_min_pressure_span_kpa: 30.0      # kPa; read-only
    pressure_time_constant_s: 0.5           # s
    valid_stiffness_rel_sigma: 0.2
    frame_id: 'wheel'                       # read-only
    diagnostics_period_s: 1.0               # s; read-only
