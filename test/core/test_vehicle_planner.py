"""The vehicle planner (core/vehicle_planner.py) and the offline drive (core/vehicle_sim.py):
never below any wheel's p_min(v), the channel optimum against the single-wheel optimiser and
a brute-force grid, the SoilMap, preview starting the rear axle's change before it reaches
the new soil, the compressor budget, and the energy of the three modes."""

from dataclasses import replace
import math

import numpy as np
import pytest
from repo_paths import repo_path

from tyre_soil_ros.core.errors import ParameterError
from tyre_soil_ros.core.mobility import admissible_interval, MobilityModel, optimise
from tyre_soil_ros.core.profiles import load_library
from tyre_soil_ros.core.route import load_route, Route, Segment, SpeedPoint
from tyre_soil_ros.core.vehicle import load_vehicle
from tyre_soil_ros.core.vehicle_planner import (PlannerConfig, same_soil, SoilMap,
                                                VehiclePlanner)
from tyre_soil_ros.core.vehicle_sim import compare, drive, DriveConfig, passive_pressures

LIBRARY = load_library()
V4 = load_vehicle(repo_path('config', 'vehicles', 'feda_4x4.yaml'))
V6 = load_vehicle(repo_path('config', 'vehicles', 'feda_6x6.yaml'))
MODEL = MobilityModel()
SOFT = ['paper_loose_sand', 'paper_dense_sand', 'lete_sand', 'dry_sand_lll',
        'sandy_loam_lll_15', 'north_gower_clayey_loam_46', 'heavy_clay_wes_25']


def test_setpoints_never_below_any_wheels_limits():
    rng = np.random.default_rng(18)
    for vehicle in (V4, V6):
        planner = VehiclePlanner(vehicle)
        for _ in range(60):
            v = load_vehicle(vehicle.path, payload_n=float(rng.uniform(0.0, 25e3)))
            planner.vehicle = v
            a = float(rng.uniform(-2.0, 1.5))
            loads = v.wheel_loads(a)
            speed = float(rng.uniform(0.0, 27.0))
            soils = {w: LIBRARY[SOFT[rng.integers(len(SOFT))]] for w in v.wheels}
            pressures = {w: float(rng.uniform(100.0, 650.0)) for w in v.wheels}
            d = planner.decide(speed, pressures, soils, loads)
            v_kmh = planner.decision_speed_kmh(speed)
            assert v_kmh >= speed * 3.6
            for w in v.wheels:
                lo, _, hi, _ = admissible_interval(MODEL, loads[w], v_kmh)
                p_min = MODEL.limits.speed_table.min_pressure_kpa(speed * 3.6, loads[w])
                assert d.setpoints_kpa[w] >= lo - 1e-9 >= p_min - 1e-9
                assert d.setpoints_kpa[w] <= hi + 1e-9
            assert d.max_safe_speed_kmh == min(g.max_safe_speed_kmh
                                               for g in d.groups.values())


def test_uniform_axle_optimum_is_the_single_wheel_optimum():
    planner = VehiclePlanner(V4, config=PlannerConfig(cache_size=0))
    loads = V4.wheel_loads(0.4)
    for name in SOFT:
        soils = {w: LIBRARY[name] for w in V4.wheels}
        pressures = {w: 276.0 for w in V4.wheels}
        d = planner.decide(5.0, pressures, soils, loads)
        for group, g in d.groups.items():
            w = g.wheels[0]
            single = optimise(LIBRARY[name], loads[w], 5.0 * 3.6 + 5.0, 276.0, MODEL)
            assert g.setpoint_kpa == pytest.approx(single.optimal_pressure_kpa, abs=1e-6)
            assert g.resistance_setpoint_n == pytest.approx(2 * single.resistance_optimal_n,
                                                            rel=1e-9)


def test_mixed_axle_optimum_beats_a_brute_force_grid():
    """Left and right wheels on different soils: the channel's pressure minimises the sum."""
    planner = VehiclePlanner(V4)
    loads = V4.wheel_loads(0.0)
    rng = np.random.default_rng(7)
    for _ in range(8):
        left, right = rng.choice(SOFT[:-1], 2, replace=False)
        soils = {'fl': LIBRARY[left], 'fr': LIBRARY[right], 'rl': LIBRARY[left],
                 'rr': LIBRARY[right]}
        speed = float(rng.uniform(1.0, 12.0))
        d = planner.decide(speed, {w: 300.0 for w in V4.wheels}, soils, loads)
        for g in d.groups.values():
            grid = np.linspace(g.lower_kpa, g.upper_kpa, 4001)
            total = sum(MODEL.curve(soils[w], loads[w], grid)['total_resistance_N']
                        for w in g.wheels)
            assert g.resistance_setpoint_n <= float(total.min()) * (1 + 1e-7)


def test_soil_map_records_changes_by_distance():
    m = SoilMap()
    road, sand = LIBRARY['heavy_clay_wes_25'], LIBRARY['paper_loose_sand']
    for d in np.arange(0.0, 50.0, 0.5):
        m.record(float(d), road if d < 20.0 else sand)
    assert m.entries() == [(0.0, 'heavy_clay_wes_25'), (20.0, 'paper_loose_sand')]
    assert m.soil_at(19.9) is road and m.soil_at(20.0) is sand
    assert m.soil_at(49.5) is sand and m.soil_at(60.0) is None and m.soil_at(-1.0) is None
    assert m.next_change(10.0) == (20.0, sand)
    assert m.next_change(10.0, until_m=15.0) is None and m.next_change(25.0) is None
    m.record(30.0, road)                    # behind the covered distance: ignored
    assert m.ignored == 1
    # A drift inside the tolerance is the same soil; beyond it a new entry.
    m.record(50.0, replace(sand, kphi=sand.kphi * 1.02))
    assert len(m) == 2
    m.record(51.0, replace(sand, kphi=sand.kphi * 1.2))
    assert len(m) == 3 and not same_soil(sand, replace(sand, n=sand.n * 1.1))
    m.forget_before(30.0)
    assert m.entries()[0] == (20.0, 'paper_loose_sand')


def _approach(preview, distance_m, speed=2.78):
    """The rear axle on the road, the front axle already on loose sand at 400 m."""
    planner = VehiclePlanner(V4, config=PlannerConfig(preview=preview))
    road, sand = LIBRARY['heavy_clay_wes_25'], LIBRARY['paper_loose_sand']
    m = SoilMap()
    for d in np.arange(0.0, distance_m, 0.25):
        m.record(float(d), road if d < 400.0 else sand)
    soils = {'fl': sand, 'fr': sand, 'rl': road, 'rr': road}
    return planner.decide(speed, {w: 276.0 for w in V4.wheels}, soils, None, distance_m,
                          m, 800.0)


def test_preview_starts_the_rear_change_before_the_new_soil():
    d = _approach(True, 401.0)
    rear = d.groups['rear']
    assert rear.preview and rear.preview_soil == 'paper_loose_sand'
    assert rear.preview_distance_m == 400.0
    assert rear.time_to_change_s == pytest.approx((400.0 - (401.0 - 3.302)) / 2.78)
    assert rear.setpoint_kpa < 276.0 - 100.0      # venting towards the sand's optimum
    assert rear.setpoint_kpa == pytest.approx(d.groups['front'].setpoint_kpa, abs=30.0) or \
        rear.setpoint_kpa >= rear.lower_kpa
    # The lead time is the venting at the deflation rate plus the margin.
    assert rear.lead_time_s == pytest.approx(
        (276.0 - rear.setpoint_kpa) / V4.compressor.deflation_rate_kpa_per_s + 5.0, rel=1e-9)
    without = _approach(False, 401.0).groups['rear']
    assert not without.preview and without.setpoint_kpa > 276.0   # the road's optimum: up


def test_preview_waits_until_the_lead_time():
    """A change far enough ahead (at a high speed the wheelbase is a short time; at a
    crawl it is long) is not acted on before its lead time."""
    slow = _approach(True, 400.5, speed=0.01).groups['rear']
    assert slow.time_to_change_s > slow.lead_time_s and not slow.preview


def test_drive_preview_moves_the_rear_before_its_boundary():
    route = load_route(repo_path('config', 'routes', 'demo_route.yaml'))
    cfg = DriveConfig(dt_s=0.1)
    t_rear = route.time_at(400.0 + V4.wheelbase_m)
    t_front = route.time_at(400.0)
    first = {}
    for mode in ('adaptive', 'preview'):
        r = drive(V4, route, LIBRARY, mode, config=cfg)
        window = (r.time_s > t_front - 5.0) & (r.time_s < t_rear + 5.0)
        sp = r.setpoint_kpa['rl'][window]
        t = r.time_s[window]
        drop = np.nonzero(sp < sp[0] - 20.0)[0]
        first[mode] = t[drop[0]]
        # Never commanded below p_min at the measured speed.
        for w in V4.wheels:
            assert np.all(r.setpoint_kpa[w] >= r.p_min_kpa[w] - 1e-6)
    assert first['preview'] < t_rear - 0.5          # started before the rear reached it
    assert first['preview'] >= t_front - 0.2         # the front had seen the sand
    assert first['adaptive'] >= t_rear - 0.2         # without preview: only on arrival


def test_safety_inflation_comes_first():
    planner = VehiclePlanner(V4)
    road = LIBRARY['heavy_clay_wes_25']
    soils = {w: road for w in V4.wheels}
    # Front soft for highway speed (a safety rise); rear at the cross-country setting
    # that may rise only to save resistance on the road: held until the front is done.
    pressures = {'fl': 150.0, 'fr': 150.0, 'rl': 300.0, 'rr': 300.0}
    d = planner.decide(16.0, pressures, soils)
    assert d.groups['front'].safety_inflation
    assert d.groups['front'].setpoint_kpa >= d.groups['front'].lower_kpa
    assert d.groups['rear'].binding == 'safety_first'
    assert d.groups['rear'].setpoint_kpa == 300.0
    free = VehiclePlanner(V4, config=PlannerConfig(compressor_budget=False))
    assert free.decide(16.0, pressures, soils).groups['rear'].setpoint_kpa > 600.0


def test_budget_skips_a_rise_it_cannot_finish_before_softer_soil():
    """Road now, dense sand just ahead of the rear axle (the front is on it): the rise to
    the road's optimum (700 kPa) needs (700 - 300) / 1.5 kPa/s = 4.3 min of the shared
    flow; at a crawl the sand is 3 min away, more than the venting's lead time, so preview
    does not act yet, and the budget does not start the rise."""
    planner = VehiclePlanner(V4)
    road, dense = LIBRARY['heavy_clay_wes_25'], LIBRARY['paper_dense_sand']
    m = SoilMap()
    for d in np.arange(0.0, 103.0, 0.5):
        m.record(float(d), road if d < 101.0 else dense)
    soils = {'fl': dense, 'fr': dense, 'rl': road, 'rr': road}
    pressures = {w: 300.0 for w in V4.wheels}
    rear = planner.decide(0.01, pressures, soils, None, 102.5, m, 800.0).groups['rear']
    assert rear.time_to_change_s > rear.lead_time_s and not rear.preview
    assert rear.binding == 'compressor_budget' and rear.setpoint_kpa == 300.0
    rise_s = (700.0 - 300.0) / V4.compressor.inflation_rate_kpa_per_s(
        V4.tyre_air_volume_m3, 2)
    assert rise_s > rear.time_to_change_s
    # Nothing softer in the map: the rise to the road's optimum is planned.
    plain = SoilMap()
    for d in np.arange(0.0, 103.0, 0.5):
        plain.record(float(d), road)
    far = planner.decide(0.01, pressures, {w: road for w in V4.wheels}, None, 102.5, plain,
                         800.0).groups['rear']
    assert far.setpoint_kpa > 600.0 and far.binding != 'compressor_budget'


def test_decision_as_dict_is_json_ready():
    import json
    planner = VehiclePlanner(V4)
    d = planner.decide(5.0, {w: 250.0 for w in V4.wheels}, {w: None for w in V4.wheels})
    text = json.dumps(d.as_dict(), allow_nan=False)
    back = json.loads(text)
    assert back['groups']['rear']['wheels'] == ['rl', 'rr']
    assert back['groups']['rear']['resistance_setpoint_n'] is None
    assert back['setpoints_kpa'] == d.setpoints_kpa


def test_brake_priority_is_flagged():
    planner = VehiclePlanner(V4)
    road = LIBRARY['heavy_clay_wes_25']
    d = planner.decide(5.0, {w: 300.0 for w in V4.wheels}, {w: road for w in V4.wheels},
                       reserve_kpa=400.0)
    assert all(g.brake_priority for g in d.groups.values())
    assert any('waits for the air reserve' in n for n in d.notes)


def test_no_estimate_holds_the_pressure_inside_the_limits():
    planner = VehiclePlanner(V4)
    d = planner.decide(20.0, {w: 120.0 for w in V4.wheels}, {w: None for w in V4.wheels})
    for g in d.groups.values():
        assert g.setpoint_kpa == pytest.approx(g.lower_kpa)       # raised to p_min
        assert math.isnan(g.resistance_setpoint_n)
    d = planner.decide(0.0, {w: 250.0 for w in V4.wheels}, {w: None for w in V4.wheels})
    assert all(g.setpoint_kpa == 250.0 and g.binding == 'no_estimate'
               for g in d.groups.values())


def test_a_channel_without_an_estimate_holds_the_pressure_it_is_given():
    planner = VehiclePlanner(V4)
    soils = {w: LIBRARY['lete_sand'] for w in V4.wheels}
    soils['rl'] = None                                  # rl's estimate dropped
    pressures = {w: 250.0 for w in V4.wheels}
    d = planner.decide(0.0, pressures, soils, holds={'rl': 180.0})
    rear = d.groups['rear']
    assert rear.setpoint_kpa == 180.0 and rear.binding == 'held'
    assert d.groups['front'].binding != 'held'
    d = planner.decide(20.0, {w: 120.0 for w in V4.wheels}, soils, holds={'rl': 100.0})
    rear = d.groups['rear']                             # still never below the limits
    assert rear.setpoint_kpa == pytest.approx(rear.lower_kpa) and rear.lower_kpa > 100.0
    assert rear.binding != 'held'
    with pytest.raises(ParameterError, match='holds'):
        planner.decide(0.0, pressures, soils, holds={'rl': math.nan})


def test_bad_input_is_refused():
    planner = VehiclePlanner(V4)
    soils = {w: LIBRARY['lete_sand'] for w in V4.wheels}
    with pytest.raises(ParameterError, match="pressures has no wheel 'rr'"):
        planner.decide(1.0, {'fl': 200.0, 'fr': 200.0, 'rl': 200.0}, soils)
    with pytest.raises(ParameterError, match='not finite'):
        planner.decide(1.0, {**{w: 200.0 for w in V4.wheels}, 'fl': math.nan}, soils)
    with pytest.raises(ParameterError, match='speed_mps'):
        planner.decide(-1.0, {w: 200.0 for w in V4.wheels}, soils)
    with pytest.raises(ParameterError, match='Vehicle'):
        VehiclePlanner('feda')


def test_adaptive_saves_energy_on_soft_soil_and_passive_holds_its_pressure():
    segs = [Segment(0.0, 400.0, 'paper_loose_sand')]
    route = Route('sand', segs, [SpeedPoint(0.0, 2.5), SpeedPoint(400.0, 2.5)])
    out, runs = compare(V4, route, LIBRARY, config=DriveConfig(dt_s=0.2))
    assert out['modes']['adaptive']['energy_kj_per_km'] < \
        0.9 * out['modes']['passive']['energy_kj_per_km']
    rated = passive_pressures(V4)
    for w in V4.wheels:
        assert np.all(runs['passive'].pressure_kpa[w] == rated[w])
    # One soil all along: preview has nothing to add.
    assert out['preview_gain']['energy_kj'] == pytest.approx(0.0, abs=1e-6)
    # The energy is the integral of R v: check it against the logs.
    r = runs['adaptive']
    dt = np.diff(r.time_s, prepend=0.0)
    manual = sum(np.sum(r.resistance_n[w] * r.speed_mps * dt) for w in V4.wheels)
    assert out['modes']['adaptive']['energy_kj_per_km'] == pytest.approx(
        manual / 1e3 / 0.4, rel=1e-12)


def test_6x6_drive_runs_per_wheel():
    route = load_route(repo_path('config', 'routes', 'demo_route.yaml'))
    r = drive(V6, route, LIBRARY, 'preview',
              config=DriveConfig(dt_s=0.5, decision_period_s=0.5))
    assert set(r.pressure_kpa) == set(V6.wheels)
    for w in V6.wheels:
        assert np.all(r.setpoint_kpa[w] >= r.p_min_kpa[w] - 1e-6)


def test_advisory_driver_keeps_to_the_advisory():
    route = load_route(repo_path('config', 'routes', 'demo_route.yaml'))
    cfg = DriveConfig(dt_s=0.2, decision_period_s=0.2, driver='advisory')
    passive = drive(V4, route, LIBRARY, 'passive', config=cfg)
    # Nothing holds the passive vehicle back: it drives the script (to within the
    # tracking of one step).
    assert passive.time_s[-1] == pytest.approx(route.duration_s, abs=1.0)
    assert passive.distance_m[-1] == pytest.approx(route.length_m, abs=1e-3)
    adaptive = drive(V4, route, LIBRARY, 'adaptive', config=cfg)
    scripted = drive(V4, route, LIBRARY, 'adaptive',
                     config=replace(cfg, driver='scripted'))
    # Never faster than the advisory it saw one step before (at most one step of braking
    # at 2 m/s^2 above it), and the deflated tyres cost travel time instead of p_min.
    over = adaptive.speed_mps[1:] * 3.6 - adaptive.max_safe_speed_kmh[:-1]
    assert np.all(over <= 2.0 * 0.2 * 3.6 + 1e-6)
    assert adaptive.time_s[-1] > route.duration_s + 5.0
    assert adaptive.below_p_min_s() < 0.5 * scripted.below_p_min_s()
    with pytest.raises(ParameterError, match='driver'):
        DriveConfig(driver='robot')
