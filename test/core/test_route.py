"""The route (core/route.py): the scripted drive against its closed forms, the soil under
each wheel changing at the right time for its position and speed, per-wheel schedules a
time-based terrain sequence can play, bad route files naming file and key, and every
shipped config file installed."""

import filecmp
import glob
import math
import os
import sys

import numpy as np
import pytest
from repo_paths import repo_path

from tyre_soil_ros.core.config_file import ConfigFileError
from tyre_soil_ros.core.errors import ParameterError
from tyre_soil_ros.core.profiles import load_profiles
from tyre_soil_ros.core.route import (load_route, parse_route, Route, route_file, Segment,
                                      SpeedPoint, wheel_schedules)
from tyre_soil_ros.core.terrain import TerrainSequence
from tyre_soil_ros.core.vehicle import load_vehicle

ROUTE = repo_path('config', 'routes', 'demo_route.yaml')
V4 = repo_path('config', 'vehicles', 'feda_4x4.yaml')
V6 = repo_path('config', 'vehicles', 'feda_6x6.yaml')
LIBRARY = load_profiles()


def read(path):
    with open(path, encoding='utf-8') as stream:
        return stream.read()


def constant_route(speed_mps=10.0):
    segs = [Segment(0.0, 100.0, 'lete_sand'), Segment(100.0, 300.0, 'dry_sand_lll')]
    return Route('flat', segs, [SpeedPoint(0.0, speed_mps), SpeedPoint(300.0, speed_mps)])


def test_the_demo_route():
    r = load_route(ROUTE)
    assert r.soils == ('lean_clay_wes_22', 'paper_loose_sand', 'paper_dense_sand',
                       'lean_clay_wes_22')
    assert r.length_m == 2500.0
    assert r.boundaries() == [(400.0, 'paper_loose_sand'), (900.0, 'paper_dense_sand'),
                              (1500.0, 'lean_clay_wes_22')]
    assert route_file().endswith('demo_route.yaml')
    # From rest to 50 km/h over 100 m at constant acceleration: t = 2 s / v.
    v = 50.0 / 3.6
    assert r.time_at(100.0) == pytest.approx(2 * 100.0 / v, rel=1e-12)
    assert r.acceleration_at(1.0) == pytest.approx(v * v / 200.0, rel=1e-12)
    assert r.speed_at(r.duration_s) == 0.0


def test_speed_schedule_is_linear_in_time_between_points():
    r = load_route(ROUTE)
    schedule = r.speed_schedule()
    assert len(schedule) == len(r.speed_points) and schedule[0] == (0.0, 0.0)
    assert schedule[-1][0] == pytest.approx(r.duration_s)
    for (t0, v0), (t1, v1) in zip(schedule, schedule[1:]):
        for f in (0.25, 0.5, 0.75):
            t = t0 + f * (t1 - t0)
            assert r.speed_at(t) == pytest.approx(v0 + f * (v1 - v0), abs=1e-9)
    assert r.speed_profile_entries()[1] == f'{schedule[1][0]:.6f}:{schedule[1][1]:.6f}'


def test_the_drive_is_consistent():
    r = load_route(ROUTE)
    ts = np.linspace(0.0, r.duration_s, 997)
    h = 1e-4
    for t in ts[1:-1]:
        assert r.time_at(r.distance_at(t)) == pytest.approx(t, abs=1e-6)
        ds = (r.distance_at(t + h) - r.distance_at(t - h)) / (2 * h)
        assert ds == pytest.approx(r.speed_at(t), abs=1e-3)
    # a = dv/dt between the speed points (away from the breakpoints).
    for d0, d1 in [(10.0, 90.0), (330.0, 380.0), (1510.0, 1590.0), (2410.0, 2490.0)]:
        t0, t1 = r.time_at(d0), r.time_at(d1)
        a = (r.speed_at(t1) - r.speed_at(t0)) / (t1 - t0)
        assert r.acceleration_at(0.5 * (t0 + t1)) == pytest.approx(a, rel=1e-9)


@pytest.mark.parametrize('speed', [2.0, 10.0, 25.0])
def test_rear_meets_the_change_wheelbase_over_speed_later(speed):
    r = constant_route(speed)
    v = load_vehicle(V4)
    wb = v.wheelbase_m
    (t_front, soil), = r.changes(0.0)
    (t_rear, soil_rear), = r.changes(v.offset_m('rl'))
    assert soil == soil_rear == 'dry_sand_lll'
    assert t_front == pytest.approx(100.0 / speed, rel=1e-12)
    assert t_rear - t_front == pytest.approx(wb / speed, rel=1e-9)
    eps = 1e-6
    for w in v.wheels:
        t = t_front if v.offset_m(w) == 0.0 else t_rear
        assert r.soil_under(v.offset_m(w), t - eps) == 'lete_sand'
        assert r.soil_under(v.offset_m(w), t + eps) == 'dry_sand_lll'


def test_each_wheel_meets_each_change_at_its_own_time():
    r = load_route(ROUTE)
    for path in (V4, V6):
        v = load_vehicle(path)
        for w in v.wheels:
            offset = v.offset_m(w)
            changes = r.changes(offset)
            assert [s for _, s in changes] == [s for _, s in r.boundaries()]
            for (t, soil), (d, _) in zip(changes, r.boundaries()):
                # At that time the wheel stands on the boundary, a distance offset behind
                # the front axle.
                assert r.distance_at(t) - offset == pytest.approx(d, abs=1e-6)
                assert r.soil_under(offset, t + 1e-6) == soil
                assert r.soil_under(offset, t - 1e-6) != soil
                # The delay behind the front is offset / v when the speed is constant there.
                t_front = r.time_at(d)
                if abs(r.speed_at(t_front) - r.speed_at(t)) < 1e-9:
                    assert t - t_front == pytest.approx(offset / r.speed_at(t), rel=1e-9)


def test_wheel_schedules_play_as_terrain_sequences():
    r = load_route(ROUTE)
    v = load_vehicle(V4)
    schedules = wheel_schedules(v, r, dt_s=0.1)
    assert set(schedules) == set(v.wheels)
    for w, s in schedules.items():
        assert s.namespace == f'/wheel_{w}'
        assert s.initial_soil == 'lean_clay_wes_22'
        seq = TerrainSequence(list(s.terrain_sequence), known=LIBRARY)
        assert [p for _, p in seq.entries] == ['paper_loose_sand', 'paper_dense_sand',
                                               'lean_clay_wes_22']
        for (t, soil), (t_seq, _) in zip(s.changes, seq.entries):
            assert t_seq == pytest.approx(t, abs=5e-4)
        # The loads follow the route's acceleration (load transfer) at every sample.
        for k in range(0, s.times_s.size, 97):
            a = r.acceleration_at(s.times_s[k])
            assert s.loads_n[k] == pytest.approx(v.wheel_loads(a)[w], rel=1e-12)
    total = sum(s.loads_n for s in schedules.values())
    assert np.allclose(total, v.weight_n, rtol=1e-12)
    # The demo route stops at its end: the schedule runs to the stop.
    assert schedules['rl'].times_s[-1] == r.duration_s
    # On a route that does not stop, until the rear axle has reached the end.
    flat = constant_route(10.0)
    rear = wheel_schedules(v, flat, dt_s=0.05)['rl']
    assert rear.times_s[-1] == pytest.approx((300.0 + v.wheelbase_m) / 10.0, rel=1e-12)
    assert flat.distance_at(rear.times_s[-1]) - v.wheelbase_m == pytest.approx(300.0)


def _route_text():
    return read(ROUTE)


@pytest.mark.parametrize('edit,match', [
    (lambda t: t.replace('{from_m: 400.0, to_m: 900.0', '{from_m: 410.0, to_m: 900.0'),
     r"demo_route\.yaml: segments\[1\]: key 'from_m': 410 m leaves a gap after "
     r"segments\[0\], which ends at 400 m"),
    (lambda t: t.replace('{from_m: 400.0, to_m: 900.0', '{from_m: 390.0, to_m: 900.0'),
     r"segments\[1\]: key 'from_m': 390 m overlaps segments\[0\]"),
    (lambda t: t.replace('soil: paper_loose_sand', 'soil: quicksand'),
     r"demo_route\.yaml: segments\[1\]: key 'soil': unknown soil profile 'quicksand'; "
     r"known profiles: clayey_soil"),
    (lambda t: t.replace('{from_m: 0.0, to_m: 400.0', '{from_m: 5.0, to_m: 400.0'),
     r"segments\[0\]: key 'from_m': the route starts at 0"),
    (lambda t: t.replace('to_m: 900.0, soil', 'to_m: 300.0, soil'),
     r"segments\[1\]: key 'to_m': 300 m is not after from_m 400 m"),
    (lambda t: t.replace('{distance_m: 2500.0, speed_kmh: 0.0}',
                         '{distance_m: 2400.5, speed_kmh: 0.0}'),
     r"speed_profile\[9\]: key 'distance_m': the speed profile ends at the route end 2500 m"),
    (lambda t: t.replace('{distance_m: 100.0, speed_kmh: 50.0}',
                         '{distance_m: 100.0, speed_kmh: 0.0}'),
     r"speed_profile\[1\]: key 'speed_kmh': two consecutive zero speeds"),
    (lambda t: t.replace('{distance_m: 320.0, speed_kmh: 50.0}',
                         '{distance_m: 90.0, speed_kmh: 50.0}'),
     r"speed_profile\[2\]: key 'distance_m': 90 m is not after the previous point"),
    (lambda t: t.replace('{distance_m: 320.0, speed_kmh: 50.0}', '{distance_m: 320.0}'),
     r"speed_profile\[2\]: missing key 'speed_kmh'"),
    (lambda t: t.replace('speed_profile:', 'speeds:'),
     r"demo_route\.yaml: unknown key 'speeds'"),
    (lambda t: t.replace('speed_kmh: 30.0}', 'speed_kmh: fast}', 1),
     r"speed_profile\[5\]: key 'speed_kmh': must be a number, got str"),
])
def test_bad_route_files_name_file_and_key(tmp_path, edit, match):
    path = tmp_path / 'demo_route.yaml'
    path.write_text(edit(_route_text()))
    with pytest.raises(ConfigFileError, match=match):
        load_route(str(path))


def test_route_soils_are_checked_against_the_given_library():
    document = {'segments': [{'from_m': 0.0, 'to_m': 10.0, 'soil': 'mine'}],
                'speed_profile': [{'distance_m': 0.0, 'speed_kmh': 5.0},
                                  {'distance_m': 10.0, 'speed_kmh': 5.0}]}
    assert parse_route(document, 'r.yaml', {'mine': None}).soils == ('mine',)
    with pytest.raises(ConfigFileError, match=r"r\.yaml: segments\[0\]: key 'soil'"):
        parse_route(document, 'r.yaml', LIBRARY)


def test_route_in_code_rejects_gaps_and_bad_times():
    with pytest.raises(ParameterError, match='gap between segment 0'):
        Route('x', [Segment(0, 1, 'a'), Segment(2, 3, 'b')],
              [SpeedPoint(0, 1), SpeedPoint(3, 1)])
    with pytest.raises(ParameterError, match='overlaps segment 0'):
        Route('x', [Segment(0, 2, 'a'), Segment(1, 3, 'b')],
              [SpeedPoint(0, 1), SpeedPoint(3, 1)])
    r = constant_route()
    with pytest.raises(ParameterError, match='t_s'):
        r.distance_at(-1.0)
    with pytest.raises(ParameterError, match='t_s'):
        r.distance_at(math.nan)
    # After the end the vehicle keeps the final speed on the last soil.
    assert r.distance_at(r.duration_s + 2.0) == pytest.approx(320.0)
    assert r.soil_at(1e6) == 'dry_sand_lll' and r.soil_at(-5.0) == 'lete_sand'


def _installed_share():
    return os.path.join(sys.prefix, 'share', 'tyre_soil_ros')


@pytest.mark.skipif(not os.path.isdir(_installed_share()),
                    reason='the package is not installed in this interpreter (make install)')
def test_every_config_file_is_installed():
    """setup.py's data_files install every file under config/ (subfolders included), as
    the current source (make install re-installs every time)."""
    files = [p for p in glob.glob(repo_path('config', '**', '*.*'), recursive=True)
             if os.path.isfile(p)]
    assert any('vehicles' in p for p in files) and any('routes' in p for p in files)
    missing, stale = [], []
    for path in files:
        rel = os.path.relpath(path, repo_path())
        installed = os.path.join(_installed_share(), rel)
        if not os.path.isfile(installed):
            missing.append(rel)
        elif not filecmp.cmp(path, installed, shallow=False):
            stale.append(rel)
    assert not missing, f'not installed (setup.py data_files): {missing}'
    assert not stale, f'installed copy differs (run make install): {stale}'
