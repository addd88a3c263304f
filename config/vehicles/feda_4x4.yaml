# tyre_soil_ros vehicle description: a FEDA-like 4x4 (the default vehicle).
#
# Format (doc/vehicle.md): positions in m rearward from the first axle, loads in N, the tyre
# a name of core.params.TYRES. Every number's source, or [assumption]:
#   wheelbase 3.302 m, chassis mass 5672.87 kg with its CG 0.5838 L behind the front axle
#     and 0.61 m above the chassis frame: Project Chrono FEDA vehicle model (FEDA_Chassis,
#     "configuration as tested on proving ground").
#   static_load_n: the chassis weight split by the CG position (front 0.4162, rear 0.5838 of
#     5672.87 kg x 9.81 m/s^2) plus two wheels per axle (tyre + rim 74.2 kg each, doc/model.md
#     §5); other unsprung parts are left out [assumption]. Front 24 618 N, rear 33 945 N:
#     12.3 / 17.0 kN per wheel (the FEDA tyre's nominal load is 16.9 kN).
#   cg_height_m: 0.61 m above the chassis frame + the tyre radius 0.4987 m [assumption: the
#     frame at the wheel centres].
#   payload_n: 0 (a parameter: --payload of tyre-soil vehicle); payload_share: 0.3 front /
#     0.7 rear [assumption: a load bed behind the cab].
#   ctis: per_axle (front/rear channels, as military CTIS presets are).
#   compressor: core/compressor.py documents every value; reserve_initial_kpa 500 [assumption:
#     the engine has just started and the brake reserve is below its 586 kPa threshold, so
#     the run shows brake priority].
name: feda_4x4
description: FEDA-like 4x4, two axles, per-axle CTIS
source: Project Chrono FEDA vehicle model (wheelbase, chassis mass and CG); assumptions above
tyre: feda
cg_height_m: 1.1087
payload_n: 0.0
ctis: per_axle
axles:
  - name: front
    position_m: 0.0
    wheels: [fl, fr]
    static_load_n: 24618.0
    payload_share: 0.3
  - name: rear
    position_m: 3.302
    wheels: [rl, rr]
    static_load_n: 33945.0
    payload_share: 0.7
compressor:
  flow_lpm: 260.0
  reserve_volume_l: 120.0
  reserve_initial_kpa: 500.0
  reserve_threshold_kpa: 586.0
  reserve_max_kpa: 862.0
  deflation_rate_kpa_per_s: 2.0
  brake_air_lps: 1.0
