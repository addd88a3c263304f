"""The planner's loop logic without DDS: a clock the test drives, values in, actions out.

The decision is checked against ``core.mobility.optimise`` called directly (the planner must
add nothing but the rate limit and the hold); the speed advisory against ``SpeedTable``; the
CTIS of the tyre is ``core.plant.Ctis`` stepped by the test.
"""

import math

import pytest

from tyre_soil_ros.core.mobility import optimise, SpeedTable
from tyre_soil_ros.core.plant import Ctis
from tyre_soil_ros.core.profiles import load_profiles
from tyre_soil_ros.loop.controller import Event
from tyre_soil_ros.loop.planner import KMH, NS, Output, PlannerLoop, validate
from tyre_soil_ros.schemas.planner import build_model, SCHEMA

F = 16_929.0
DT_NS = NS // 10                 # the default decision period, 0.1 s
LIBRARY = load_profiles()
TABLE = SpeedTable()
DEFAULTS = {p.name: p.default for p in SCHEMA}


def make_loop(**overrides):
    return PlannerLoop({**DEFAULTS, **overrides})


def outputs(actions):
    return [a for a in actions if isinstance(a, Output)]


def events(actions):
    return [a for a in actions if isinstance(a, Event)]


def give_soil(loop, soil, now_ns=0):
    loop.bekker_k(soil.modulus(loop.model.tyre.width_m), 1.0, True, now_ns)
    loop.bekker_n(soil.n, 0.01, True, now_ns)


class Drive:
    """The loop with a tyre whose pressure follows the setpoint through a CTIS."""

    def __init__(self, loop, pressure_kpa=276.0, ctis=None, speed_kmh=30.0, load_n=F):
        self.loop, self.ctis = loop, ctis
        self.now = 0
        self.pressure = pressure_kpa
        self.speed_kmh, self.load_n = speed_kmh, load_n
        self.log = []                     # (t s, speed km/h, setpoint, measured, output)

    def tick(self):
        loop, now = self.loop, self.now
        loop.speed(self.speed_kmh / KMH, now)
        loop.load(self.load_n, now)
        loop.pressure(self.pressure, now)
        actions = loop.decide(now)
        out = outputs(actions)[-1]
        self.log.append((now / NS, self.speed_kmh, out.setpoint_kpa, self.pressure, out))
        if self.ctis is not None:
            self.pressure = self.ctis.step(self.pressure, out.setpoint_kpa, DT_NS / NS)
        self.now += DT_NS
        return out

    def run(self, seconds, accel_kmh_per_s=0.0):
        for _ in range(int(round(seconds * NS / DT_NS))):
            out = self.tick()
            self.speed_kmh += accel_kmh_per_s * DT_NS / NS
        return out


# -- the setpoint is core.mobility.optimise ------------------------------------------------
@pytest.mark.parametrize('soil_name, speed_kmh, binding', [
    ('dry_sand_lll', 30.0, 'speed_min_pressure'),
    ('dry_sand_lll', 8.0, 'max_deflection'),
    ('lete_sand', 30.0, 'none'),
    ('heavy_clay_wes_25', 80.0, 'ctis_max'),
])
def test_settled_setpoint_equals_optimise(soil_name, speed_kmh, binding):
    loop = make_loop()
    soil = LIBRARY[soil_name]
    give_soil(loop, soil)
    drive = Drive(loop, speed_kmh=speed_kmh)
    # 424 kPa at most to travel (276 -> 700) at 10 kPa/s: 42.4 s; 50 s leaves 7.6 s spare.
    out = drive.run(50.0)
    expected = optimise(loop.soil, F, speed_kmh + DEFAULTS['speed_margin_kmh'], 276.0,
                        build_model(DEFAULTS))
    assert expected.binding_constraint == binding
    assert out.setpoint_kpa == pytest.approx(expected.optimal_pressure_kpa, abs=1e-9)
    assert out.binding == binding
    assert out.prediction['resistance_target'] == pytest.approx(
        expected.resistance_optimal_n, rel=1e-12)
    assert out.prediction['resistance_current'] == pytest.approx(
        expected.resistance_current_n, rel=1e-12)
    assert out.prediction['saving'] == pytest.approx(expected.saving_n, rel=1e-12)
    assert out.prediction['soil_estimated'] == 1.0 and out.prediction['rate_limited'] == 0.0


def test_setpoint_moves_at_the_rate_limit_then_stays():
    loop = make_loop(pressure_rate_kpa_per_s=10.0)
    give_soil(loop, LIBRARY['dry_sand_lll'])
    drive = Drive(loop, speed_kmh=30.0)
    drive.run(20.0)
    setpoints = [row[2] for row in drive.log]
    steps = [b - a for a, b in zip(setpoints, setpoints[1:])]
    # 276 -> 144.37 kPa: 1 kPa per 0.1 s tick (10 kPa/s) for 131 ticks, then the rest.
    assert max(abs(s) for s in steps) <= 1.0 + 1e-9
    assert setpoints[0] == 276.0 and setpoints[131] == pytest.approx(145.0, abs=1e-9)
    assert setpoints[-1] == pytest.approx(144.369230769, abs=1e-6)
    assert drive.log[50][4].prediction['rate_limited'] == 1.0


def test_the_decision_speed_includes_the_margin_and_is_capped():
    loop = make_loop(speed_margin_kmh=5.0)
    loop.speed(20.0, 0)
    assert loop.decision_speed_kmh(0) == pytest.approx(20.0 * KMH + 5.0)
    loop.speed(29.0, 0)                            # 104.4 km/h + 5 > 105: the fastest
    assert loop.decision_speed_kmh(0) == 105.0


# -- before any estimate: hold the measured pressure -----------------------------------------
def test_no_command_before_the_pressure_is_known():
    loop = make_loop()
    loop.speed(5.0, 0)
    assert loop.decide(0) == []
    assert 'no tyre pressure' in loop.status(0).message


def test_hold_is_the_measured_pressure_within_the_limits():
    loop = make_loop()
    loop.speed(10.0 / KMH, 0)
    loop.pressure(250.0, 0)
    out = outputs(loop.decide(0))[0]
    assert out.setpoint_kpa == 250.0 and out.binding == 'no_estimate'
    assert math.isnan(out.prediction['resistance_target'])
    assert out.prediction['soil_estimated'] == 0.0
    # 60 km/h + 5 km/h margin needs highway: 276 kPa at once (not at 10 kPa/s).
    loop.speed(60.0 / KMH, DT_NS)
    out = outputs(loop.decide(DT_NS))[0]
    assert out.setpoint_kpa == pytest.approx(276.0) and out.binding == 'speed_min_pressure'


def test_missing_or_stale_speed_decides_at_the_fastest_setting():
    loop = make_loop(speed_timeout_s=0.5)
    loop.pressure(120.0, 0)
    out = outputs(loop.decide(0))[0]                  # no speed yet
    assert out.setpoint_kpa == pytest.approx(276.0)
    assert out.prediction['decision_speed'] == pytest.approx(105.0 / KMH)
    loop.speed(5.0 / KMH, NS)
    assert loop.decision_speed_kmh(NS) == pytest.approx(10.0)
    assert loop.decision_speed_kmh(NS + NS // 2 + 1) == 105.0   # stale after 0.5 s
    assert 'speed missing or stale' in loop.status(2 * NS).message


# -- the speed advisory re-inflates before p_min is violated --------------------------------
def test_speeding_up_reinflates_before_the_setting_speed_and_never_commands_below_p_min():
    loop = make_loop()
    give_soil(loop, LIBRARY['dry_sand_lll'])
    drive = Drive(loop, speed_kmh=30.0, ctis=Ctis())
    drive.run(40.0)                                  # settled at p_min(35 km/h) = 144.4 kPa
    assert drive.log[-1][2] == pytest.approx(144.369, abs=1e-3)
    assert drive.log[-1][4].max_safe_speed_mps * KMH == 48.0
    drive.run(30.0, accel_kmh_per_s=1.0)             # 30 -> 60 km/h at 1 km/h/s
    drive.run(15.0)                                  # then 60 km/h
    ramp = drive.log[400:]
    for t, v, setpoint, _, out in ramp:
        assert setpoint >= TABLE.min_pressure_kpa(v, F) - 1e-9, (t, v, setpoint)
    first = next(row for row in ramp if row[2] > 145.0)
    # The setpoint jumps to highway as the decision speed v + 5 passes 48 km/h: at 43 km/h,
    # 5 s before the tyre is too soft for its speed.
    assert 43.0 <= first[1] <= 43.1 + 1e-9 and first[2] == pytest.approx(276.0)
    # The advisory at the measured pressure says 48 km/h until the CTIS is within the
    # advisory tolerance (3 kPa) of 276 kPa, then 105 km/h.
    advisories = [(row[3], row[4].max_safe_speed_mps * KMH) for row in ramp]
    assert all(a == (105.0 if p >= 273.0 else 48.0) for p, a in advisories)
    # 22.3 s from 144 to 273 kPa (8.2 s at 10 kPa/s, then 5 ln(50/3) s of lag), from 43 km/h.
    inflated = next(row for row in ramp if row[4].max_safe_speed_mps * KMH == 105.0)
    assert inflated[0] - first[0] == pytest.approx(22.3, abs=0.3)


def test_a_margin_that_covers_the_inflation_time_keeps_the_tyre_above_p_min():
    # 144 -> 276 kPa through the default CTIS (10 kPa/s, 5 s lag) to within 3 kPa takes
    # 8.2 s + 5 ln(50/3) s = 22.3 s; at 0.5 km/h/s a 20 km/h margin is 40 s of warning.
    loop = make_loop(speed_margin_kmh=20.0)
    give_soil(loop, LIBRARY['dry_sand_lll'])
    drive = Drive(loop, speed_kmh=20.0, ctis=Ctis())
    drive.run(40.0)
    drive.run(80.0, accel_kmh_per_s=0.5)             # 20 -> 60 km/h
    for t, v, _, measured, _ in drive.log:
        assert measured >= TABLE.min_pressure_kpa(v, F) - 3.0, (t, v, measured)


# -- parameters: tighten any time, loosen only at standstill --------------------------------
def moving(speed_mps=20.0):
    loop = make_loop()
    loop.speed(speed_mps, 0)
    return loop


@pytest.mark.parametrize('change', [
    {'max_deflection_ratio': 0.30}, {'max_soil_stress_kpa': 600.0},
    {'ctis_min_kpa': 120.0}, {'ctis_max_kpa': 600.0}, {'speed_margin_kmh': 10.0},
    {'standstill_speed_mps': 0.05}, {'advisory_tolerance_kpa': 1.0},
    {'max_speed_mps': 80.0}, {'speed_timeout_s': 0.2}, {'max_load_n': 2e6},
    {'speed_table_pressures_kpa': [70.0, 90.0, 150.0, 280.0]},
    {'speed_table_max_speeds_kmh': [8.0, 16.0, 40.0, 100.0]},
])
def test_tightening_while_moving_is_accepted_and_logged(change):
    loop = moving()
    candidate = {**DEFAULTS, **change}
    assert loop.check_parameters(candidate, 0) is None
    actions = loop.configure(candidate, 0)
    assert [e.level for e in events(actions)] == ['info']
    assert 'tightened' in actions[0].text and loop.tightenings == 1
    status = loop.status(0).values
    assert status['limit_tightenings'] == 1 and '-> ' in status['last_limit_tightening']


@pytest.mark.parametrize('change, name', [
    ({'max_deflection_ratio': 0.5}, 'max_deflection_m 0.0762125 -> 0.108875'),
    ({'max_soil_stress_kpa': 600.0}, None),          # from 600 (set first) to off, below
    ({'ctis_min_kpa': 80.0}, 'ctis_min_kpa 100 -> 80'),
    ({'speed_margin_kmh': 0.0}, 'speed_margin_kmh 5 -> 0'),
    ({'max_speed_mps': 25.0}, 'max_speed_mps 60 -> 25'),
    ({'speed_timeout_s': 30.0}, 'speed_timeout_s 0.5 -> 30'),
    ({'max_load_n': 20000.0}, 'max_load_n 1e+06 -> 20000'),
    ({'standstill_speed_mps': 1.0}, 'standstill_speed_mps 0.1 -> 1'),
    ({'speed_table_pressures_kpa': [63.0, 84.0, 100.0, 276.0]}, 'speed_table'),
    ({'speed_table_max_speeds_kmh': [8.0, 16.0, 60.0, 105.0]}, 'speed_table'),
    ({'speed_table_max_speeds_kmh': [8.0, 16.0, 48.0, 120.0]}, 'speed_table'),
])
def test_loosening_while_moving_is_refused_with_the_values(change, name):
    if name is None:                                 # compaction limit 600 kPa -> off
        loop = PlannerLoop({**DEFAULTS, **change})
        loop.speed(20.0, 0)
        change, name = {'max_soil_stress_kpa': 0.0}, 'max_stress_kpa 600 -> inf'
    else:
        loop = moving()
    before = dict(loop.values)
    reason = loop.check_parameters({**before, **change}, 0)
    assert reason.startswith('refused: loosening a safety limit while the vehicle moves at '
                             '20.00 m/s') and name in reason and '(loosened)' in reason
    assert loop.rejections['loosen_while_moving'] == 1
    assert loop.values == before


def test_a_loosening_in_a_mixed_change_refuses_the_whole_request():
    loop = moving()
    reason = loop.check_parameters({**DEFAULTS, 'max_deflection_ratio': 0.3,
                                    'ctis_min_kpa': 90.0}, 0)
    assert 'ctis_min_kpa 100 -> 90' in reason and 'max_deflection' not in reason


def test_loosening_at_standstill_is_accepted_and_logged_with_old_and_new():
    loop = make_loop()
    loop.speed(0.05, 0)                              # below standstill_speed_mps 0.1
    candidate = {**DEFAULTS, 'max_deflection_ratio': 0.5}
    assert loop.check_parameters(candidate, 0) is None
    actions = loop.configure(candidate, 0)
    assert [(e.level, e.text) for e in events(actions)] == [
        ('warning', 'limit loosened at standstill: max_deflection_m 0.0762125 -> '
                    '0.108875 (loosened) at speed 0.05 m/s')]
    status = loop.status(0).values
    assert status['limit_loosenings'] == 1
    assert status['last_limit_loosening'].startswith('max_deflection_m 0.0762125 -> 0.1088')
    assert loop.model.limits.max_deflection_ratio == 0.5


def test_why_the_speed_inputs_bounds_are_guarded():
    """A lower max_speed_mps refuses the real speed and keeps the last good one, for as long
    as speed_timeout_s: loosened together (accepted and logged at standstill only), a
    speed-up from 10 to 104 km/h leaves the tyre at the deflection limit's ~119 kPa for the
    whole timeout. While moving both changes are refused; with the defaults the speed-up
    re-inflates to the highway's 276 kPa at once."""
    loose = {**DEFAULTS, 'max_speed_mps': 5.0, 'speed_timeout_s': 60.0}
    for values, highway_kpa in ((loose, None), (DEFAULTS, 276.0)):
        loop = make_loop()
        loop.speed(0.0, 0)
        assert loop.check_parameters(values, 0) is None           # at standstill
        loop.configure(values, 0)
        give_soil(loop, LIBRARY['dry_sand_lll'])
        drive = Drive(loop, speed_kmh=10.0)
        drive.run(20.0)
        assert drive.log[-1][2] < 125.0                           # the deflection limit
        assert 'refused: loosening' in make_loop().check_parameters(loose, 0)
        drive.speed_kmh = 104.0
        out = drive.run(10.0)
        if highway_kpa is None:
            assert loop.rejections['speed_out_of_range'] == 100 and out.setpoint_kpa < 125.0
        else:
            assert out.setpoint_kpa == pytest.approx(highway_kpa, abs=1e-6)


def test_an_unknown_or_stale_speed_is_not_standstill():
    loop = make_loop(speed_timeout_s=0.5)
    candidate = {**DEFAULTS, 'ctis_min_kpa': 80.0}
    assert 'the speed is unknown or stale' in loop.check_parameters(candidate, 0)
    loop.speed(0.0, 0)
    assert loop.check_parameters(candidate, NS // 4) is None
    assert 'unknown or stale' in loop.check_parameters(candidate, NS)


def test_the_new_limits_apply_to_the_next_decision():
    loop = make_loop()
    give_soil(loop, LIBRARY['dry_sand_lll'])
    drive = Drive(loop, speed_kmh=10.0)
    drive.run(20.0)
    assert drive.log[-1][2] == pytest.approx(119.16, abs=0.01)      # max_deflection
    candidate = {**DEFAULTS, 'max_deflection_ratio': 0.30}          # tighter: higher p
    assert loop.check_parameters(candidate, drive.now) is None
    loop.configure(candidate, drive.now)
    out = drive.tick()
    assert out.binding == 'max_deflection' and out.setpoint_kpa > 130.0   # at once: lower limit


def test_a_tightened_upper_limit_applies_at_once():
    loop = make_loop()
    give_soil(loop, LIBRARY['heavy_clay_wes_25'])
    drive = Drive(loop, speed_kmh=80.0)
    drive.run(50.0)
    assert drive.log[-1][2] == 700.0                                   # ctis_max
    candidate = {**DEFAULTS, 'ctis_max_kpa': 500.0}
    assert loop.check_parameters(candidate, drive.now) is None
    loop.configure(candidate, drive.now)
    out = drive.tick()
    assert out.setpoint_kpa == 500.0 and out.binding == 'ctis_max'


# -- bad input: a clear error, the last setpoint held ---------------------------------------
@pytest.mark.parametrize('change, match', [
    ({'speed_table_pressures_kpa': [63.0, 84.0, 84.0, 276.0]},
     "SpeedTable is not monotone: preset 'cross_country' pressure_kpa = 84"),
    ({'speed_table_max_speeds_kmh': [8.0, 16.0, 10.0, 105.0]},
     "SpeedTable is not monotone: preset 'cross_country' max_speed_kmh = 10"),
    ({'speed_table_names': ['a', 'b']}, 'must have the same length'),
    ({'speed_table_pressures_kpa': []}, 'must have the same length'),
    ({'max_soil_stress_kpa': 300.0},
     'no admissible pressure: speed_min_pressure requires >= 276.0 kPa but max_soil_stress'),
    ({'ctis_max_kpa': 200.0},
     'no admissible pressure: speed_min_pressure requires >= 276.0 kPa but ctis_max allows'),
    ({'ctis_min_kpa': 500.0, 'ctis_max_kpa': 400.0}, 'ctis_min_kpa = 500 must be below'),
    ({'strength_profile': 'no_such_soil'}, 'no_such_soil'),
])
def test_bad_parameters_are_refused_with_a_reason(change, match):
    assert match in validate({**DEFAULTS, **change})
    loop = make_loop()
    loop.speed(0.0, 0)                               # even at standstill
    assert match in loop.check_parameters({**DEFAULTS, **change}, 0)


def settled(speed_kmh=30.0):
    loop = make_loop()
    give_soil(loop, LIBRARY['dry_sand_lll'])
    drive = Drive(loop, speed_kmh=speed_kmh)
    drive.run(20.0)
    return loop, drive


@pytest.mark.parametrize('speed, reason', [(math.nan, 'speed_non_finite'),
                                           (-3.0, 'speed_negative'),
                                           (500.0, 'speed_out_of_range')])
def test_a_bad_speed_is_counted_and_the_setpoint_held(speed, reason):
    loop, drive = settled()
    held = drive.log[-1][2]
    loop.speed(speed, drive.now)
    assert loop.rejections[reason] == 1 and loop.last_rejection.startswith(reason)
    out = outputs(loop.decide(drive.now))[0]
    assert out.setpoint_kpa == held
    assert loop.status(drive.now).values[f'rejected_{reason}'] == 1


def test_bad_soil_estimates_and_loads_are_counted_and_ignored():
    loop, drive = settled()
    held = drive.log[-1][2]
    now = drive.now
    loop.bekker_k(-5.0, 1.0, True, now)
    loop.bekker_n(4.0, 0.1, True, now)
    loop.load(math.nan, now)
    loop.rejected('bekker_k', 'non_finite', 'Bekker k (vector.x) is nan')
    for reason in ('bekker_k_out_of_range', 'bekker_n_out_of_range', 'load_out_of_range',
                   'bekker_k_non_finite'):
        assert loop.rejections[reason] == 1, reason
    assert outputs(loop.decide(now))[0].setpoint_kpa == held


def test_a_k_flagged_invalid_drops_the_soil_and_holds_the_setpoint_within_the_limits():
    """The estimator flags k invalid after it restarts its fit on a new soil: the k held
    describes the soil left behind, so the planner holds its setpoint (clamped into the
    limits of the speed) until a valid k arrives; not the tyre's pressure, which lags a
    deflation by the CTIS's 5 s (holding it would command the tyre back up)."""
    loop = make_loop()
    give_soil(loop, LIBRARY['dry_sand_lll'])
    drive = Drive(loop, ctis=Ctis(), speed_kmh=30.0)
    drive.run(10.0)                                 # deflating from 276 towards 144.4 kPa
    setpoint, measured = drive.log[-1][2], drive.pressure
    assert 150.0 < setpoint < measured - 20.0
    loop.bekker_k(1e6, 1.0, False, drive.now)
    assert loop.rejections['bekker_k_flagged_invalid'] == 1 and loop.soil is None
    for _ in range(5):
        out = drive.tick()
        assert out.binding == 'no_estimate' and out.prediction['soil_estimated'] == 0.0
        assert out.setpoint_kpa == setpoint
    assert 'soil estimate dropped' in loop.status(drive.now).message
    drive.speed_kmh = 60.0                          # the limits still apply at once
    assert drive.tick().setpoint_kpa == pytest.approx(276.0, abs=1e-6)
    drive.speed_kmh = 30.0
    give_soil(loop, LIBRARY['dry_sand_lll'], drive.now)      # the new fit's first valid k
    assert not loop.soil_dropped
    assert drive.run(40.0).setpoint_kpa == pytest.approx(144.369230769, abs=1e-6)


def test_an_invalid_k_before_any_estimate_holds_the_tyre():
    """The estimator's first fit publishes k flagged invalid until bekker_min_samples: with
    no estimate dropped, the hold is the tyre's measured pressure, as without any."""
    loop = make_loop()
    drive = Drive(loop, pressure_kpa=200.0, speed_kmh=30.0)
    loop.bekker_k(1e6, 1.0, False, 0)
    assert not loop.soil_dropped
    assert drive.tick().setpoint_kpa == 200.0


def test_a_decision_without_admissible_pressure_holds_the_last_setpoint():
    # Compaction limit 400 kPa: reachable at the nominal load (276 kPa at 105 km/h gives
    # sigma 358.5 kPa) but not at 30 kN, where p_min(35 km/h) = 345 kPa gives sigma 468 kPa.
    loop = make_loop(max_soil_stress_kpa=400.0)
    give_soil(loop, LIBRARY['dry_sand_lll'])
    drive = Drive(loop, speed_kmh=30.0)
    drive.run(20.0)
    held = drive.log[-1][2]
    drive.load_n = 30_000.0
    out = drive.tick()
    assert out.setpoint_kpa == held and out.binding == 'held'
    assert loop.rejections['decision_failed'] == 1
    assert 'max_soil_stress' in loop.last_rejection
    assert 'decision failed' in loop.status(drive.now).message
    drive.load_n = F                                   # back: deciding again
    assert drive.tick().binding == 'speed_min_pressure'


def test_status_reports_the_prediction_and_the_estimate():
    loop, drive = settled()
    values = loop.status(drive.now).values
    assert values['binding_constraint'] == 'speed_min_pressure'
    assert values['setpoint_kpa'] == pytest.approx(144.369, abs=1e-3)
    assert values['saving_n'] > 0 and values['bekker_n'] == LIBRARY['dry_sand_lll'].n
    assert values['max_safe_speed_kmh'] == 105.0     # the tyre is still at 276 kPa here
    assert loop.status(drive.now).level == 'ok'
