# tyre_soil_ros route: road -> loose sand -> dense sand -> road (the vehicle demo's route).
#
# Format (doc/vehicle.md): soil segments by distance along the path (m, contiguous from 0,
# soils named from the soil library) and a speed profile (km/h at distances, uniform
# acceleration between points). Distances are the front axle's.
#   road: lean_clay_wes_22, Wong's WES lean clay at 22 % moisture (Theory of Ground Vehicles,
#     Table 2.3: n = 0.2, kc = 16.43 kN/m^(n+1), kphi = 1724.69 kN/m^(n+2), c = 68.95 kPa,
#     phi = 20 deg), the firmest soil of the library the wheels' dynamic plant carries (the
#     firmer heavy_clay_wes_25 gives a soil stiffness above the plant's 1e14 N/m at small
#     deflections) [assumption: firm ground for a road]. Its sinkage under the FEDA tyre is
#     below 0.01 mm, under the estimator's 1 mm Bekker threshold: the road gives the
#     estimator no Bekker sample (doc/vehicle.md, "The demo route").
#   loose sand: paper_loose_sand; dense sand: paper_dense_sand (the paper's two soils,
#     doc/model.md §4).
#   speeds [assumption]: 50 km/h on the road, 10 km/h in loose sand (the mud-sand-snow
#     setting's 16 km/h less the planner's 5 km/h margin), 30 km/h in dense sand
#     (cross-country), 60 km/h on the last road; slowing down and speeding up over 50-100 m.
name: demo_route
description: road, loose sand, dense sand, road (2.5 km)
segments:
  - {from_m: 0.0, to_m: 400.0, soil: lean_clay_wes_22}
  - {from_m: 400.0, to_m: 900.0, soil: paper_loose_sand}
  - {from_m: 900.0, to_m: 1500.0, soil: paper_dense_sand}
  - {from_m: 1500.0, to_m: 2500.0, soil: lean_clay_wes_22}
speed_profile:
  - {distance_m: 0.0, speed_kmh: 0.0}
  - {distance_m: 100.0, speed_kmh: 50.0}
  - {distance_m: 320.0, speed_kmh: 50.0}
  - {distance_m: 390.0, speed_kmh: 10.0}
  - {distance_m: 900.0, speed_kmh: 10.0}
  - {distance_m: 960.0, speed_kmh: 30.0}
  - {distance_m: 1500.0, speed_kmh: 30.0}
  - {distance_m: 1600.0, speed_kmh: 60.0}
  - {distance_m: 2400.0, speed_kmh: 60.0}
  - {distance_m: 2500.0, speed_kmh: 0.0}
