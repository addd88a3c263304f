# tyre_soil_ros vehicle description: a 6x6 example built on the FEDA (not a real vehicle).
#
# Format: doc/vehicle.md. [assumption] throughout unless stated: the FEDA 4x4's front axle
# and CG height (Project Chrono FEDA data, see feda_4x4.yaml), a rear tandem bogie of two
# axles 1.4 m apart whose centre is at the 4x4's rear axle (3.302 m), each carrying 26 kN
# unladen (a longer body and a second driven axle). The tandem's axles share the group
# rear_tandem: an equalising bogie, so longitudinal load transfer acts between the front
# axle and the tandem's centre (Wong's two-axle formula) and the tandem splits its change
# in proportion to its static loads (doc/vehicle.md, "Axle loads"). CTIS per wheel.
name: feda_6x6
description: 6x6 example on FEDA tyres, front axle and rear tandem bogie, per-wheel CTIS
source: assumptions on the Project Chrono FEDA 4x4 data (see the comments)
tyre: feda
cg_height_m: 1.1087
payload_n: 20000.0
ctis: per_wheel
axles:
  - name: front
    position_m: 0.0
    wheels: [fl, fr]
    static_load_n: 24618.0
    payload_share: 0.2
  - name: middle
    position_m: 2.602
    wheels: [ml, mr]
    static_load_n: 26000.0
    payload_share: 0.4
    group: rear_tandem
  - name: rear
    position_m: 4.002
    wheels: [rl, rr]
    static_load_n: 26000.0
    payload_share: 0.4
    group: rear_tandem
compressor:
  flow_lpm: 390.0
  reserve_volume_l: 180.0
  reserve_initial_kpa: 862.0
  reserve_threshold_kpa: 586.0
  reserve_max_kpa: 862.0
  deflation_rate_kpa_per_s: 2.0
  brake_air_lps: 1.5
