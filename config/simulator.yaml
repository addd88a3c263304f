# Parameters of the simulator node (tyre_soil_ros/simulator_node.py; table in doc/simulator.md).
#   ros2 run tyre_soil_ros simulator --ros-args --params-file <share>/config/simulator.yaml
# Units: SI except pressures in kPa where the name says so.
simulator:
  ros__parameters:
    # time
    internal_step_s: 0.001          # fixed plant step (read-only)
    update_period_s: 0.005          # wall timer period (read-only); 0.001 for 1 kHz streams
    real_time_factor: 1.0           # 1.0 = wall clock
    publish_clock: false            # true: publish /clock and stamp with simulated time
    # plant
    plant: paper                    # paper | pressure (read-only)
    tyre: feda                      # feda | hmmwv (read-only)
    soil_profile: paper_loose_sand  # name in config/soil_profiles.yaml
    soil_profile_file: ''           # optional extra library file
    nominal_pressure_kpa: 276.0
    nominal_load_n: 16929.0
    soil_damping_pa_s_per_m: 30000.0
    ctis_min_kpa: 100.0
    ctis_max_kpa: 700.0
    ctis_time_constant_s: 5.0
    ctis_max_rate_kpa_per_s: 10.0
    # terrain_sequence: ['20.0:paper_dense_sand']   # scripted terrain changes, TIME_S:PROFILE
    # actuation
    actuation: none                 # none | force | pressure
    max_actuator_force_n: 50000.0
    command_timeout_s: 0.5
    # load scenario
    load_scenario: step             # constant | step | ramp | rough
    load_n: 16929.0
    load_initial_n: 0.0
    load_start_time_s: 0.5
    # sensors (noise std and rates)
    noise_seed: 0
    wheel_noise_m: 0.0005
    wheel_velocity_noise_mps: 0.01
    deflection_noise_m: 0.0005
    deflection_velocity_noise_mps: 0.01
    load_noise_n: 50.0
    actuator_force_noise_n: 50.0
    pressure_noise_pa: 1000.0
    wheel_rate_hz: 200.0
    deflection_rate_hz: 200.0
    load_rate_hz: 200.0
    pressure_rate_hz: 100.0
    truth_rate_hz: 100.0
