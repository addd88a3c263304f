"""The vehicle's loops without ROS: the simulator's wheels on the route with the shared
compressor (loop/vehicle_simulator.py) and the planner's inputs and decisions
(loop/vehicle_planner.py)."""

import math

import pytest

from tyre_soil_ros.core.compressor import demand_kpa_per_s
from tyre_soil_ros.core.profiles import load_library
from tyre_soil_ros.core.route import load_route
from tyre_soil_ros.core.vehicle import load_vehicle
from tyre_soil_ros.loop.simulator import SimulatorLoop
from tyre_soil_ros.loop.vehicle_planner import VehiclePlannerLoop
from tyre_soil_ros.loop.vehicle_simulator import VehicleSimulatorLoop, WallLock
from tyre_soil_ros.schemas.simulator import SCHEMA as WHEEL_SCHEMA
from tyre_soil_ros.schemas.vehicle_planner import SCHEMA as PLANNER_SCHEMA
from tyre_soil_ros.schemas.vehicle_simulator import SCHEMA, wheel_parameters

NS = 1_000_000_000
ROUTE = """\
name: test_route
description: dense sand, loose sand from 20 m
segments:
  - {from_m: 0.0, to_m: 20.0, soil: paper_dense_sand}
  - {from_m: 20.0, to_m: 200.0, soil: paper_loose_sand}
speed_profile:
  - {distance_m: 0.0, speed_kmh: 0.0}
  - {distance_m: 10.0, speed_kmh: 10.0}
  - {distance_m: 200.0, speed_kmh: 10.0}
"""


def _vehicle_loop(tmp_path, start_s=0.0, reserve_kpa=None):
    path = tmp_path / 'route.yaml'
    path.write_text(ROUTE)
    route = load_route(str(path), library=load_library())
    vehicle = load_vehicle()
    if reserve_kpa is not None:
        from dataclasses import replace
        vehicle = replace(vehicle, compressor=replace(vehicle.compressor,
                                                      reserve_initial_kpa=reserve_kpa))
    values = {p.name: p.default for p in SCHEMA}
    base = {p.name: p.default for p in WHEEL_SCHEMA}
    wheels = {}
    for i, w in enumerate(vehicle.wheels):
        wheels[w] = SimulatorLoop(dict(base, terrain_sequence=None,
                                       **wheel_parameters(values, i, 'paper_dense_sand')))
    loop = VehicleSimulatorLoop(vehicle, route, wheels, start_s)
    loop.settle()
    return loop, vehicle, route


def test_each_wheel_meets_the_soil_change_at_its_own_time(tmp_path):
    loop, vehicle, route = _vehicle_loop(tmp_path)
    batch = 20
    seen = {}
    while loop.route_time_s < route.time_at(30.0):
        loop.run_batch(batch)
        for w, wheel in loop.wheels.items():
            if w not in seen and wheel.plant.config.soil.name == 'paper_loose_sand':
                seen[w] = loop.route_time_s - batch * loop.dt     # the batch it changed at
    for w in vehicle.wheels:
        due = route.time_at(20.0 + vehicle.offset_m(w))
        # Applied at the first batch that starts at or after the wheel reaches the change.
        assert due <= seen[w] + 1e-9 < due + batch * loop.dt, (w, due, seen[w])
    # The rear axle wheelbase / v later than the front (10 km/h: 1.19 s).
    assert seen['rl'] - seen['fl'] == pytest.approx(vehicle.wheelbase_m / (10 / 3.6),
                                                    abs=batch * loop.dt)


def test_loads_sum_to_the_weight_and_move_rearward_when_accelerating(tmp_path):
    loop, vehicle, route = _vehicle_loop(tmp_path, start_s=1.0)    # accelerating
    _, state = loop.prepare(20, 0)
    assert state.acceleration_mps2 > 0.0
    assert sum(state.loads_n.values()) == pytest.approx(vehicle.weight_n, rel=1e-12)
    static = vehicle.wheel_loads(0.0)
    assert state.loads_n['rl'] > static['rl'] and state.loads_n['fl'] < static['fl']
    # The wheel's own loop carries it (what sensors/load publishes, before noise).
    assert float(loop.wheels['rl'].load(0.0)) == state.loads_n['rl']


def _command(loop, wheel, kpa, now_ns=NS):
    assert loop.wheels[wheel].channels['pressure'].offer(kpa * 1e3, now_ns, now_ns) is None


def test_two_wheels_inflating_at_once_share_the_compressor(tmp_path):
    loop, vehicle, _ = _vehicle_loop(tmp_path, start_s=20.0, reserve_kpa=862.0)
    n, span = 20, 20 * loop.dt
    for w in ('fl', 'fr'):
        _command(loop, w, 400.0)
    _, state = loop.prepare(n, NS)
    cfg = vehicle.compressor
    whole = cfg.inflation_rate_kpa_per_s(vehicle.tyre_air_volume_m3, 1)
    wanted = demand_kpa_per_s(276.0, 400.0, span, loop.ctis['fl'])
    assert wanted > whole          # both want more than the whole flow could give one
    for w in ('fl', 'fr'):
        assert state.rates_kpa_per_s[w] == pytest.approx(whole / 2, rel=1e-9)
        assert state.pressures_kpa[w] == pytest.approx(276.0 + whole / 2 * span, rel=1e-12)
    for w in ('rl', 'rr'):
        assert state.rates_kpa_per_s[w] == 0.0 and state.pressures_kpa[w] == 276.0


def test_no_inflation_while_the_reserve_is_below_its_threshold(tmp_path):
    loop, vehicle, _ = _vehicle_loop(tmp_path, start_s=20.0, reserve_kpa=500.0)
    _command(loop, 'fl', 400.0)
    _command(loop, 'rl', 200.0)      # venting does not need the compressor
    _, state = loop.prepare(20, NS)
    assert state.brake_priority
    assert state.pressures_kpa['fl'] == 276.0 and state.rates_kpa_per_s['fl'] == 0.0
    assert state.pressures_kpa['rl'] < 276.0
    assert state.reserve_kpa > 500.0            # the whole flow charges the reserve
    level, message, _ = loop.status()
    assert level == 'warn' and 'brake priority' in message


def test_a_timed_out_command_holds_the_pressure(tmp_path):
    loop, _, _ = _vehicle_loop(tmp_path, start_s=20.0)
    _command(loop, 'rl', 200.0)
    _, state = loop.prepare(20, NS)
    assert state.pressures_kpa['rl'] < 276.0
    held = state.pressures_kpa['rl']
    _, state = loop.prepare(20, 10 * NS)          # 10 s later: past the 0.5 s watchdog
    assert state.setpoints_kpa['rl'] is None and state.pressures_kpa['rl'] == held


def test_wall_lock_catches_up_and_counts_overruns():
    lock = WallLock(0.001, 0.02)
    assert lock.steps_due(100.0, 0, 1.0) == 0                  # anchors
    assert lock.steps_due(100.02, 0, 1.0) == 20
    assert lock.steps_due(100.05, 20, 2.0) == 0                # a new factor re-anchors
    assert lock.steps_due(100.06, 20, 2.0) == 20
    assert lock.steps_due(101.06, 40, 2.0) == 160              # capped at 4 periods
    assert lock.overruns == 1
    assert lock.steps_due(101.07, 200, 2.0, paused=True) == 0


# -- the planner's loop ---------------------------------------------------------------------
def _planner():
    values = {p.name: p.default for p in PLANNER_SCHEMA}
    return VehiclePlannerLoop(load_vehicle(), values), values


def test_no_decision_until_every_wheel_pressure_is_measured():
    loop, _ = _planner()
    for w in ('fl', 'fr', 'rl'):
        loop.on_pressure(w, 276.0, 0)
    assert loop.decide(0) is None
    loop.on_pressure('rr', 276.0, 0)
    out = loop.decide(0)
    assert set(out.setpoints_kpa) == {'fl', 'fr', 'rl', 'rr'}
    # No soil estimate and no speed: the hold, clamped into the fastest setting's interval.
    assert out.decision.decision_speed_kmh == pytest.approx(105.0)
    assert all(p >= 276.0 - 1e-9 for p in out.setpoints_kpa.values())


def test_bad_inputs_are_counted_and_change_nothing():
    loop, _ = _planner()
    loop.on_pressure('fl', math.nan, 0)
    loop.on_load('fl', -5.0, 0)
    loop.on_speed(-1.0, 0)
    loop.on_bekker('fl', 'n', 7.0, True, 0)
    loop.on_bekker('fl', 'k', 1e6, False, 0)
    assert loop.pressure['fl'] is None and loop.load['fl'] is None and loop.speed is None
    assert loop.bekker['fl'] == {'k': None, 'n': None}
    assert sum(loop.rejections.values()) == 5
    assert 'bekker_k' in loop.last_rejection


def test_the_first_axle_records_the_soil_by_distance_and_the_rear_previews_it():
    loop, _ = _planner()
    lib = load_library()
    for w in loop.vehicle.wheels:
        loop.on_pressure(w, 276.0, 0)
    loop.on_speed(10 / 3.6, 0)
    dense, loose = lib['paper_dense_sand'], lib['paper_loose_sand']
    width = loop.vehicle.tyre.width_m
    for stamp, (d, soil) in enumerate(((10.0, dense), (20.0, loose))):
        loop.on_distance(d, 0)
        for w in loop.vehicle.wheels:                   # the rear still on dense sand
            on = soil if w in ('fl', 'fr') else dense
            loop.on_bekker(w, 'k', on.modulus(width), True, stamp)
            loop.on_bekker(w, 'n', on.n, True, stamp)
    assert [d for d, _ in loop.soil_map.entries()] == [10.0, 20.0]
    out = loop.decide(0)
    rear = out.decision.groups['rear']
    assert rear.preview and rear.setpoint_kpa < 276.0


def test_a_rear_wheel_past_a_mapped_change_is_decided_on_the_map_until_it_estimates():
    loop, _ = _planner()
    lib = load_library()
    width = loop.vehicle.tyre.width_m
    dense, loose = lib['paper_dense_sand'], lib['paper_loose_sand']

    def estimate(w, soil, stamp):
        loop.on_bekker(w, 'k', soil.modulus(width), True, stamp)
        loop.on_bekker(w, 'n', soil.n, True, stamp)
    loop.on_distance(10.0, 0)
    for w in loop.vehicle.wheels:
        estimate(w, dense, 1)
    loop.on_distance(20.0, 0)                   # the front's loose-sand estimate at 20 m
    for w in ('fl', 'fr'):
        estimate(w, loose, 2)
    loop.on_distance(22.0, 0)                   # the rear at 18.7 m: before the change
    assert loop.soil_for_decision('rl').n == pytest.approx(dense.n)
    loop.on_distance(24.0, 0)                   # the rear at 20.7 m: past it, no estimate
    assert loop.soil_for_decision('rl').n == pytest.approx(loose.n)
    estimate('rl', dense, 3)                    # its own estimate made here wins again
    assert loop.soil_for_decision('rl').n == pytest.approx(dense.n)
    loop.configure({'preview': False})
    estimate('rr', dense, 4)
    assert loop.soil_for_decision('rr').n == pytest.approx(dense.n)


def test_a_k_flagged_invalid_drops_the_wheels_soil_and_its_channel_holds_its_setpoint():
    loop, _ = _planner()
    loose = load_library()['paper_loose_sand']
    width = loop.vehicle.tyre.width_m
    for w in loop.vehicle.wheels:
        loop.on_pressure(w, 276.0, 0)                # the CTIS still far from the target
        loop.on_bekker(w, 'k', loose.modulus(width), True, 1)
        loop.on_bekker(w, 'n', loose.n, True, 1)
    loop.on_speed(10 / 3.6, 0)
    target = loop.decide(0).decision.groups['rear'].setpoint_kpa
    assert target < 276.0 - 20.0                     # loose sand: vent
    loop.on_bekker('rl', 'k', loose.modulus(width), False, 2)    # a new fit on rl
    loop.on_bekker('rl', 'n', loose.n, True, 2)
    assert loop.soil('rl') is None and loop.rejections['invalid'] == 1
    rear = loop.decide(0).decision.groups['rear']
    # The last setpoint, not the lagging 276 kPa the tyre measures (nor the old soil's k).
    assert rear.setpoint_kpa == pytest.approx(target) and rear.binding == 'held'
    assert loop.decide(0).decision.groups['front'].binding != 'held'
    level, message, _ = loop.status(0)
    assert level == 'warn' and 'soil estimate dropped' in message and 'rl' in message
    loop.on_bekker('rl', 'k', loose.modulus(width), True, 3)     # the new fit is valid
    loop.on_bekker('rl', 'n', loose.n, True, 3)
    assert loop.decide(0).decision.groups['rear'].binding != 'held'
    assert 'dropped' not in loop.status(0)[1]


# -- the vehicle planner's safety limits (the single-wheel planner's rule) ----------------
def _moving(speed_mps=60 / 3.6, **overrides):
    values = {p.name: p.default for p in PLANNER_SCHEMA}
    values.update(overrides)
    loop = VehiclePlannerLoop(load_vehicle(), values)
    for w in loop.vehicle.wheels:
        loop.on_pressure(w, 276.0, 0)
    loop.on_speed(speed_mps, 0)
    return loop, values


def test_a_tighter_speed_table_while_moving_is_accepted_and_raises_the_lower_limit():
    loop, values = _moving()
    before = loop.decide(0).decision.groups
    # At 60 + 5 km/h the highway setting binds: p_min = 276 kPa (F / 16929)^(1/0.657) at each
    # axle's load, proportional to the table's pressure (schemas/planner.py).
    table = list(values['speed_table_pressures_kpa'])
    table[-1] = 300.0
    candidate = dict(values, speed_table_pressures_kpa=table)
    assert loop.check_parameters(candidate, 0) is None
    events = loop.configure(candidate)
    assert [e.level for e in events] == ['info'] and 'speed_table' in events[0].text
    assert '(tightened) at speed 16.67 m/s' in events[0].text
    after = loop.decide(0).decision.groups
    for group in before:
        assert before[group].lower_constraint == 'speed_min_pressure'
        assert after[group].lower_kpa == pytest.approx(before[group].lower_kpa * 300 / 276,
                                                       rel=1e-12)
        # A rise the limit demands is commanded at once (the setpoint never below it).
        assert after[group].setpoint_kpa >= after[group].lower_kpa
    status = loop.status(0)[2]
    assert status['limit_tightenings'] == 1 and status['limit_loosenings'] == 0
    assert status['standstill'] is False


@pytest.mark.parametrize('change, text', [
    ({'max_deflection_ratio': 0.5}, 'max_deflection_m 0.0762125 -> 0.108875 (loosened)'),
    ({'ctis_min_kpa': 80.0}, 'ctis_min_kpa 100 -> 80 (loosened)'),
    ({'speed_margin_kmh': 0.0}, 'speed_margin_kmh 5 -> 0 (loosened)'),
    ({'speed_table_max_speeds_kmh': [8.0, 16.0, 48.0, 120.0]}, 'speed_table ['),
])
def test_a_loosening_while_moving_is_refused_naming_parameter_and_bound(change, text):
    loop, values = _moving()
    planner = loop.planner
    reason = loop.check_parameters(dict(values, **change), 0)
    assert reason.startswith('refused: loosening a safety limit while the vehicle moves at '
                             '16.67 m/s (standstill below 0.1 m/s)')
    assert text in reason
    assert loop.rejections['loosen_while_moving'] == 1
    assert loop.values == values and loop.planner is planner


def test_the_compaction_limit_is_tightened_moving_and_loosened_only_at_standstill():
    loop, values = _moving(speed_mps=10 / 3.6)
    limited = dict(values, max_soil_stress_kpa=600.0)            # off -> 600 kPa: tighter
    assert loop.check_parameters(limited, 0) is None
    loop.configure(limited)
    assert loop.model.limits.max_stress_kpa == 600.0
    off = dict(limited, max_soil_stress_kpa=0.0)                 # 600 kPa -> off: looser
    assert 'max_stress_kpa 600 -> inf (loosened)' in loop.check_parameters(off, 0)
    loop.on_speed(0.05, 0)                                       # below 0.1 m/s
    assert loop.check_parameters(off, NS // 10) is None
    events = loop.configure(off)
    assert [(e.level, e.text) for e in events] == [
        ('warning', 'limit loosened at standstill: max_stress_kpa 600 -> inf (loosened) at '
                    'speed 0.05 m/s')]
    status = loop.status(NS // 10)[2]
    assert status['limit_loosenings'] == 1 and status['standstill'] is True
    assert status['last_limit_loosening'].startswith('max_stress_kpa 600 -> inf')
    # A stale speed (older than speed_timeout_s 0.5 s) is not standstill.
    assert 'the speed is unknown or stale' in loop.check_parameters(limited | {
        'max_deflection_ratio': 0.5}, NS)


def test_limits_that_leave_a_wheel_no_pressure_are_refused_even_at_standstill():
    loop, values = _moving(speed_mps=0.0)
    # 300 kPa of allowable stress is below what the highway setting's 276 kPa gives.
    reason = loop.check_parameters(dict(values, max_soil_stress_kpa=300.0), 0)
    assert 'no admissible pressure' in reason and 'max_soil_stress' in reason
    reason = loop.check_parameters(dict(values, ctis_min_kpa=500.0, ctis_max_kpa=400.0), 0)
    assert 'ctis_min_kpa = 500 must be below' in reason
