"""The vehicle description (core/vehicle.py): axle loads sum to the weight, longitudinal load
transfer as documented (Wong's m a h / L for two axles, the tandem split for the 6x6, the
rigid body for more groups), namespaces and CTIS channels, and bad files that name file and
key."""

import math

import numpy as np
import pytest
from repo_paths import repo_path

from tyre_soil_ros.core.compressor import FEDA_AIR_VOLUME_M3
from tyre_soil_ros.core.config_file import ConfigFileError
from tyre_soil_ros.core.errors import ParameterError, ProfileError
from tyre_soil_ros.core.params import GRAVITY
from tyre_soil_ros.core.vehicle import (Axle, load_vehicle, transfer_two_axles_n, Vehicle,
                                        vehicle_file)

V4 = repo_path('config', 'vehicles', 'feda_4x4.yaml')
V6 = repo_path('config', 'vehicles', 'feda_6x6.yaml')


def read(path):
    with open(path, encoding='utf-8') as stream:
        return stream.read()


@pytest.fixture(scope='module')
def feda():
    return load_vehicle(V4)


def test_shipped_4x4_matches_its_sources(feda):
    # Project Chrono FEDA: chassis 5672.87 kg, 0.4162 of it on the front axle, wheelbase
    # 3.302 m; plus two wheels of 74.2 kg per axle (the file's comments).
    chassis = 5672.87 * GRAVITY
    wheels = 2 * 74.2 * GRAVITY
    loads = feda.static_axle_loads()
    assert loads['front'] == pytest.approx(0.4162 * chassis + wheels, abs=1.0)
    assert loads['rear'] == pytest.approx(0.5838 * chassis + wheels, abs=1.0)
    assert feda.wheelbase_m == 3.302
    assert feda.wheels == ('fl', 'fr', 'rl', 'rr')
    assert feda.namespaces() == {'fl': '/wheel_fl', 'fr': '/wheel_fr', 'rl': '/wheel_rl',
                                 'rr': '/wheel_rr'}
    assert feda.pressure_groups() == {'front': ('fl', 'fr'), 'rear': ('rl', 'rr')}
    assert feda.group_of('rr') == 'rear' and feda.offset_m('rl') == 3.302
    assert feda.tyre_air_volume_m3 == FEDA_AIR_VOLUME_M3
    assert vehicle_file() .endswith('feda_4x4.yaml')


@pytest.mark.parametrize('path', [V4, V6])
@pytest.mark.parametrize('payload', [0.0, 5000.0, 30000.0])
def test_axle_loads_sum_to_the_weight(path, payload):
    v = load_vehicle(path, payload_n=payload)
    unladen = sum(a.static_load_n for a in v.axles)
    assert v.weight_n == pytest.approx(unladen + payload, rel=1e-12)
    assert v.mass_kg == pytest.approx(v.weight_n / GRAVITY)
    for a in (-3.0, -0.5, 0.0, 0.7, 2.0):
        assert sum(v.axle_loads(a).values()) == pytest.approx(v.weight_n, rel=1e-12)
        assert sum(v.wheel_loads(a).values()) == pytest.approx(v.weight_n, rel=1e-12)
    # The CG from the moments: payload shares move it.
    loads = v.static_axle_loads()
    assert v.cg_position_m == pytest.approx(
        sum(loads[x.name] * x.position_m for x in v.axles) / v.weight_n)


@pytest.mark.parametrize('payload', [0.0, 12000.0])
def test_two_axle_transfer_is_wongs(feda, payload):
    v = feda.with_payload(payload)
    static = v.static_axle_loads()
    for a in (-4.0, -1.0, 0.5, 1.5):
        dF = v.mass_kg * a * v.cg_height_m / v.wheelbase_m
        loads = v.axle_loads(a)
        assert loads['rear'] - static['rear'] == pytest.approx(dF, rel=1e-12)
        assert loads['front'] - static['front'] == pytest.approx(-dF, rel=1e-12)
        assert v.load_transfer_n(a) == pytest.approx(
            transfer_two_axles_n(v.mass_kg, a, v.cg_height_m, v.wheelbase_m), rel=1e-12)
    # Accelerating loads the rear; braking the front; each wheel half its axle.
    assert v.axle_loads(1.0)['rear'] > static['rear']
    assert v.axle_loads(-1.0)['front'] > static['front']
    w = v.wheel_loads(1.0)
    assert w['rl'] == w['rr'] == pytest.approx(v.axle_loads(1.0)['rear'] / 2)


def test_tandem_transfer_splits_by_static_load():
    v = load_vehicle(V6)
    static = v.static_axle_loads()
    tandem = static['middle'] + static['rear']
    centre = (static['middle'] * 2.602 + static['rear'] * 4.002) / tandem
    for a in (-2.0, 1.0):
        loads = v.axle_loads(a)
        dF = v.mass_kg * a * v.cg_height_m / centre      # Wong between front and tandem
        assert loads['front'] - static['front'] == pytest.approx(-dF, rel=1e-12)
        for name in ('middle', 'rear'):
            assert loads[name] - static[name] == pytest.approx(dF * static[name] / tandem,
                                                               rel=1e-12)
        # The pitching moment m a h is carried (moments about the front axle).
        moment = sum((loads[x.name] - static[x.name]) * x.position_m for x in v.axles)
        assert moment == pytest.approx(v.mass_kg * a * v.cg_height_m, rel=1e-12)


def test_three_independent_axles_are_a_rigid_body():
    axles = (Axle('a', 0.0, ('al', 'ar'), 20000.0, 0.4),
             Axle('b', 1.5, ('bl', 'br'), 20000.0, 0.3),
             Axle('c', 4.0, ('cl', 'cr'), 25000.0, 0.3))
    v = Vehicle('three', axles, payload_n=6000.0, cg_height_m=1.2)
    static = v.static_axle_loads()
    a = 1.3
    loads = v.axle_loads(a)
    x = np.array([0.0, 1.5, 4.0])
    change = np.array([loads[n] - static[n] for n in 'abc'])
    assert change.sum() == pytest.approx(0.0, abs=1e-8)
    assert float(change @ x) == pytest.approx(v.mass_kg * a * v.cg_height_m, rel=1e-12)
    # Equal springs: each change is proportional to x - x_mean (a rigid body's pitch).
    slope = change / (x - x.mean())
    assert np.allclose(slope, slope[0], rtol=1e-12)


def test_lift_off_is_refused(feda):
    with pytest.raises(ParameterError, match="axle 'front' lifts off"):
        feda.axle_loads(40.0)


def test_per_wheel_ctis_channels():
    v = load_vehicle(V6)
    assert v.pressure_groups() == {w: (w,) for w in ('fl', 'fr', 'ml', 'mr', 'rl', 'rr')}
    assert v.group_offset_m('mr') == 2.602
    assert v.transfer_groups().keys() == {'front', 'rear_tandem'}


@pytest.mark.parametrize('edit,match', [
    # a vehicle with one axle left
    (lambda t: t[:t.index('  - name: rear')] + t[t.index('\ncompressor:') + 1:],
     r"feda_4x4\.yaml: key 'axles': must be a list of at least 2 entries"),
    # the rear axle ahead of the front: a negative wheelbase
    (lambda t: t.replace('position_m: 3.302', 'position_m: -3.302'),
     r"feda_4x4\.yaml: axles\[1\]: key 'position_m': -3\.302 is out of range"),
    (lambda t: t.replace('position_m: 3.302', 'position_m: 0.0'),
     r"feda_4x4\.yaml: axles\[1\]: key 'position_m': 0 is not behind axle 'front'"),
    (lambda t: t.replace('tyre: feda', 'tyre: michelin'),
     r"feda_4x4\.yaml: key 'tyre': unknown tyre 'michelin'; known tyres: feda, hmmwv"),
    (lambda t: t.replace('    static_load_n: 33945.0\n', ''),
     r"feda_4x4\.yaml: axles\[1\]: missing key 'static_load_n'"),
    (lambda t: t.replace('static_load_n: 33945.0', 'static_load_n: heavy'),
     r"axles\[1\]: key 'static_load_n': must be a number, got str"),
    (lambda t: t.replace('payload_share: 0.7', 'payload_share: 0.6'),
     r"feda_4x4\.yaml: key 'axles': .*payload shares sum to 0\.9"),
    (lambda t: t.replace('wheels: [rl, rr]', 'wheels: [rl, fl]'),
     r"feda_4x4\.yaml: key 'axles': .*wheel name 'fl' is used twice"),
    (lambda t: t.replace('cg_height_m: 1.1087', 'cg_height: 1.1087'),
     r"feda_4x4\.yaml: unknown key 'cg_height'"),
    (lambda t: t.replace('ctis: per_axle', 'ctis: central'),
     r"feda_4x4\.yaml: key 'ctis': 'central' is not one of per_axle, per_wheel"),
    (lambda t: t.replace('flow_lpm: 260.0', 'flow_lpm: 0.0'),
     r"feda_4x4\.yaml: compressor: key 'flow_lpm': .*flow_lpm = 0 is out of range"),
    (lambda t: t.replace('reserve_threshold_kpa: 586.0', 'reserve_threshold_kpa: 900.0'),
     r"compressor: key 'reserve_threshold_kpa'"),
    (lambda t: t.replace('wheels: [fl, fr]', 'wheels: [FL, fr]'),
     r"axles\[0\]: key 'wheels': wheel name 'FL' is invalid"),
    (lambda t: t.replace('axles:', 'axles: [\n'),
     r"feda_4x4\.yaml: not valid YAML at line"),
])
def test_bad_vehicle_files_name_file_and_key(tmp_path, edit, match):
    path = tmp_path / 'feda_4x4.yaml'
    path.write_text(edit(read(V4)))
    with pytest.raises(ConfigFileError, match=match):
        load_vehicle(str(path))


def test_bad_vehicle_file_errors_are_profile_errors(tmp_path):
    with pytest.raises(ProfileError, match='cannot read vehicle file'):
        load_vehicle(str(tmp_path / 'missing.yaml'))
    path = tmp_path / 'v.yaml'
    path.write_text(read(V4).replace('tyre: feda', 'tyre: hmmwv'))
    with pytest.raises(ConfigFileError, match="missing key 'tyre_air_volume_l'"):
        load_vehicle(str(path))
    with pytest.raises(ConfigFileError, match="key 'payload_n'"):
        load_vehicle(V4, payload_n=-1.0)


def test_the_6x6_example_loads():
    v = load_vehicle(V6)
    assert v.wheelbase_m == pytest.approx(4.002)
    assert len(v.wheels) == 6 and v.ctis == 'per_wheel'
    assert v.compressor.flow_lpm == 390.0
    assert math.isclose(v.weight_n, 24618.0 + 52000.0 + 20000.0)
