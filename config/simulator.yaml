# Parameters of the simulator node, every one with its default (table and meaning in
# doc/simulator.md). Generated from tyre_soil_ros/schemas/simulator.py by
# `python -m tyre_soil_ros.tools.config_files`: edit the schema, not this file.
#   ros2 run tyre_soil_ros simulator --ros-args --params-file <share>/config/simulator.yaml
# Units: SI except pressures in kPa where the name says so.
# With publish_clock: true, run the estimator and the controller with
# use_sim_time:=true.
simulator:
  ros__parameters:
    executor: 'events'                      # events | single; read-only
    realtime_priority: 0                    # read-only
    deaf_exit_s: 10.0                       # s
    internal_step_s: 0.001                  # s; read-only
    update_period_s: 0.005                  # s; read-only
    publish_lead_s: 0.002                   # s
    real_time_factor: 1.0
    publish_clock: false                    # read-only
    paused: false
    frame_id: 'wheel'                       # read-only
    plant: 'paper'                          # paper | pressure; read-only
    tyre: 'feda'                            # feda | hmmwv; read-only
    soil_profile: 'paper_loose_sand'
    soil_profile_file: ''
    nominal_pressure_kpa: 276.0             # kPa
    nominal_load_n: 16929.0                 # N
    soil_damping_pa_s_per_m: 30000.0        # Pa s/m
    subsoil_damping: 'lysmer'               # none | lysmer
    subsoil_compliance_fraction: 0.5
    contact: 'unilateral'                   # unilateral | bilateral; read-only
    soil_stiffness_kind: 'secant'           # secant | tangent
    ctis_min_kpa: 100.0                     # kPa
    ctis_max_kpa: 700.0                     # kPa
    ctis_time_constant_s: 5.0               # s
    ctis_max_rate_kpa_per_s: 10.0           # kPa/s
    # terrain_sequence: []                  # list of strings, unset by default
    actuation: 'none'                       # none | force | pressure
    max_actuator_force_n: 50000.0           # N
    command_timeout_s: 0.5                  # s
    command_future_tolerance_s: 0.05        # s
    load_scenario: 'step'                   # constant | step | ramp | rough
    load_n: 16929.0                         # N
    load_initial_n: 0.0                     # N
    load_start_time_s: 0.5                  # s
    load_ramp_time_s: 1.0                   # s
    roughness_rms_n: 500.0                  # N
    roughness_components: 8
    roughness_seed: 0
    speed_scenario: 'constant'              # constant | step | profile
    speed_mps: 0.0                          # m/s
    speed_initial_mps: 0.0                  # m/s
    speed_start_time_s: 0.0                 # s
    # speed_profile: []                     # list of strings, unset by default
    patch_time_constant_s: 0.05             # s
    noise_seed: 0                           # read-only
    wheel_noise_m: 0.0005                   # m
    wheel_velocity_noise_mps: 0.01          # m/s
    deflection_noise_m: 0.0005              # m
    deflection_velocity_noise_mps: 0.01     # m/s
    load_noise_n: 50.0                      # N
    actuator_force_noise_n: 50.0            # N
    pressure_noise_pa: 1000.0               # Pa
    wheel_rate_hz: 200.0                    # Hz
    deflection_rate_hz: 200.0               # Hz
    load_rate_hz: 200.0                     # Hz
    pressure_rate_hz: 100.0                 # Hz
    truth_rate_hz: 100.0                    # Hz
    truth_log_file: ''                      # read-only
    speed_rate_hz: 50.0                     # Hz
    diagnostics_period_s: 1.0               # s; read-only
