"""The main job's drive and analysis (tools/demo_analysis.py) on plant-rate simulations, no DDS.

The demo's passive run is simulated by :class:`SimulatorLoop` with the demo's own simulator
parameters, writing the plant-rate truth log the demo reads (every plant step, 1 kHz), and
the demo's analysis is applied to it as ``tyre-soil demo`` applies it to its runs.
"""

import json
import math
import os
import tempfile

import numpy as np
import pytest
from repo_paths import REPO

from tyre_soil_ros.core.mobility import MobilityModel, SpeedTable
from tyre_soil_ros.core.profiles import load_profiles
from tyre_soil_ros.loop.simulator import check_values, SimulatorLoop
from tyre_soil_ros.schemas.simulator import SCHEMA
from tyre_soil_ros.tools import demo_analysis as da

F = da.LOAD_N


def demo_values(seed, path='', **changes):
    values = {p.name: p.default for p in SCHEMA}
    values.update(plant='pressure', soil_profile=da.ROAD_SOIL, load_scenario='step',
                  publish_clock=True, paused=True)
    values.update(da.simulator_parameters('none', seed, path), **changes)
    return values


def demo_truth(seed, duration_s=da.DURATION_S, **changes):
    """(stamps s, Zs, Zw - Zs, pressure kPa) of the demo's passive run from the truth log the
    simulator writes (read with the demo's reader), every plant step."""
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, 'truth.csv')
        loop = SimulatorLoop(demo_values(seed, path, **changes))
        for _ in range(int(round(duration_s / loop.dt)) // 1000):
            loop.advance(1000)
            loop.flush_truth_log()
        return da.read_truth_log(path)[:4]


@pytest.fixture(scope='module')
def passive():
    return demo_truth(da.RUNS['passive'][2])


def test_the_drive_is_what_the_simulator_publishes():
    """The simulator's 'profile' speed scenario publishes the drive: sensors/speed equals
    demo_analysis.speed_mps at every stamp (linear between the points, held at the ends)."""
    values = demo_values(0, speed_rate_hz=10.0)
    loop = SimulatorLoop(values)
    samples = [s for s in loop.advance(16_000) if s.stream == 'speed']    # the braking
    stamps = np.array([s.stamp_ns for s in samples]) * 1e-9
    speeds = np.array([s.value for s in samples])
    # Published over the step ending at the stamp: the speed at its start.
    np.testing.assert_allclose(speeds, da.speed_mps(stamps - loop.dt), atol=1e-9)
    assert da.speed_mps([0.0, 12.0, 13.5, 15.0, 30.0, 53.5, 70.0]) * 3.6 == pytest.approx(
        [60.0, 60.0, 35.0, 10.0, 10.0, 20.0, 30.0])
    # Bad drives are refused with the entry named, like a bad terrain sequence.
    for bad, words in ((['1:2:3'], 'speed_profile[0]'), (['4:1', '4:2'], 'must be after'),
                       (['1:-3'], 'speed_mps'), ([], 'needs at least one')):
        reason = check_values(dict(values, speed_profile=bad), {})
        assert reason and words in reason, (bad, reason)


def test_two_runs_with_the_same_seed_give_the_same_numbers(passive):
    """The passive plant-rate run is deterministic in simulated time, whatever the noise
    seed (the noise never reaches the passive truth, so the demo runs passive once), and the
    truth log holds every plant step, sample for sample the truth the simulator publishes."""
    first = da.segment_numbers(*passive)
    again = da.segment_numbers(*demo_truth(7))
    for key in da.SEGMENTS:
        for q, _, _ in da.QUANTITIES:
            assert again['segments'][key][q] == pytest.approx(first['segments'][key][q],
                                                              rel=1e-9, abs=1e-9)
    steps = int(round(da.DURATION_S / da.PLANT_STEP_S))
    assert da.coverage(passive[0]) == {'samples': steps, 'expected': steps, 'missing': 0,
                                       'gaps': []}
    truth = [s.value for s in SimulatorLoop(demo_values(0, truth_rate_hz=1000.0)).advance(6000)
             if s.stream == 'truth']
    np.testing.assert_array_equal(passive[1][:6000], [t.sinkage_m for t in truth])
    np.testing.assert_array_equal(passive[2][:6000], [t.deflection_m for t in truth])


def test_resistance_on_the_truth_is_core_mobility_at_steady_state(passive):
    """At steady state the truth-evaluated resistance is core.mobility's R(276 kPa) on each
    soil: compaction b k z^(n+1)/(n+1) at the plant's static sinkage (the plant's FEDA table
    stiffness and the model's carcass + air-spring fit agree to 0.4 % at 276 kPa, measured
    differences 0.2-0.3 %: bound 1 %), flexing f0 F exactly; and with a constant speed the
    energy per km equals the mean resistance (1 N = 1 kJ/km)."""
    numbers = da.segment_numbers(*passive)['segments']
    library, model = load_profiles(), MobilityModel()
    for key, soil in (('road_fast', da.ROAD_SOIL), ('sand_slow', da.SAND_SOIL),
                      ('road_slow', da.ROAD_SOIL)):
        curve = model.curve(library[soil], F, [276.0])
        seg = numbers[key]
        assert seg['steady_pressure_kpa'] == pytest.approx(276.0)
        assert seg['steady_compaction_n'] == pytest.approx(
            curve['compaction_resistance_N'][0], rel=0.01)
        assert seg['steady_flexing_n'] == pytest.approx(0.010 * F, rel=1e-9)
        assert seg['steady_ground_pressure_kpa'] == pytest.approx(
            curve['ground_pressure_kPa'][0], rel=0.01)
    # Loose sand, passive: the Bekker sinkage of the 276 kPa patch (model.md §3).
    assert numbers['sand_slow']['steady_sinkage_mm'] == pytest.approx(103.7, abs=0.1)
    assert numbers['road_fast']['steady_sinkage_mm'] == pytest.approx(8.25, abs=0.05)
    t = np.arange(0.0, 20.0, da.PLANT_STEP_S)
    r = np.full_like(t, 500.0)
    sel = t >= 5.0
    out = da._integrals(t, sel, r, np.full_like(t, 10.0), np.zeros_like(t, bool),
                        t > 15.0)
    assert out['energy_kj_per_km'] == pytest.approx(500.0)
    assert out['energy_kj'] == pytest.approx(500.0 * 10.0 * 15.0 * 1e-3)
    assert out['distance_km'] == pytest.approx(0.15)
    assert out['over_max_deflection_s'] == pytest.approx(5.0, abs=2 * da.PLANT_STEP_S)


def test_plant_rate_peaks_against_100_hz_samples(passive):
    """Sampled at 100 Hz the load step's peaks depend on the sampling phase; at the plant rate
    there is one peak, the largest (measured at 60 km/h: 15.62 mm sinkage, 74.28 mm
    deflection on the road; 105.24 mm sinkage on loose sand after the change)."""
    t, sink, defl, press = passive
    full = da.segment_numbers(t, sink, defl, press)['segments']
    decimated = [da.segment_numbers(t[k::10], sink[k::10], defl[k::10], press[k::10])
                 ['segments']['road_fast'] for k in range(10)]
    peaks = np.array([d['peak_deflection_mm'] for d in decimated])
    assert np.all(peaks <= full['road_fast']['peak_deflection_mm'] + 1e-9)
    assert full['road_fast']['peak_deflection_mm'] == pytest.approx(74.28, abs=0.1)
    assert full['road_fast']['peak_sinkage_mm'] == pytest.approx(15.62, abs=0.1)
    assert full['sand_slow']['peak_sinkage_mm'] == pytest.approx(105.24, abs=0.2)


def stationary_numbers(**changes):
    """A stationary wheel (speed 0) on the pressure plant, passive: load step at 5 s on dense
    sand, loose sand from 25 s, 55 s in all (doc/model.md's settling figures). Per phase
    (dense, loose): peak sinkage (mm) and the settling time of the sinkage into the 2 % band
    of its last 5 s (s), at the plant rate."""
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, 'truth.csv')
        values = {p.name: p.default for p in SCHEMA}
        values.update(plant='pressure', soil_profile=da.ROAD_SOIL, load_scenario='step',
                      publish_clock=True, paused=True, load_start_time_s=5.0,
                      truth_log_file=path, terrain_sequence=[f'25.0:{da.SAND_SOIL}'],
                      **changes)
        loop = SimulatorLoop(values)
        for _ in range(55):
            loop.advance(1000)
            loop.flush_truth_log()
        t, sink = da.read_truth_log(path)[:2]
    out = {}
    for phase, (a, b) in {'dense': (5.0, 25.0), 'loose': (25.0, 55.0)}.items():
        sel, tail = (t >= a) & (t < b), (t >= b - 5.0) & (t < b)
        out[phase] = {'peak_sinkage_mm': float(sink[sel].max() * 1e3),
                      'settling_time_s': da.settling_time(t[sel], sink[sel], a,
                                                          float(sink[tail].mean()))}
    return out


def test_the_undamped_sub_soil_rings_on_a_stationary_wheel():
    """With subsoil_damping none the loose-sand sinkage overshoots to 164 mm and takes 18.5 s
    to settle within 2 % (dense sand 2.1 s); damped (the default) 0.16 s on loose and 0.59 s
    on dense sand, peaks 105.2 and 18.3 mm (measured; bounds with margin)."""
    none = stationary_numbers(subsoil_damping='none')
    damped = stationary_numbers()
    assert none['loose']['peak_sinkage_mm'] == pytest.approx(164.1, abs=0.5)
    assert none['dense']['peak_sinkage_mm'] == pytest.approx(22.6, abs=0.2)
    assert none['loose']['settling_time_s'] > 15.0
    assert none['dense']['settling_time_s'] > 1.5
    assert damped['loose']['settling_time_s'] < 0.5
    assert damped['dense']['settling_time_s'] < 1.0
    assert damped['loose']['peak_sinkage_mm'] == pytest.approx(105.2, abs=0.2)
    assert damped['dense']['peak_sinkage_mm'] == pytest.approx(18.33, abs=0.1)


def test_the_speed_minimum_is_the_planners_table():
    """speed_minimum_kpa (vectorised) equals SpeedTable.min_pressure_kpa at the drive's true
    speed, 0 before the load step; the time below it is counted with the planner's 3 kPa
    advisory tolerance."""
    t = np.array([1.0, 6.0, 13.0, 14.2, 20.0, 41.0, 42.0, 60.0])
    table = SpeedTable()
    expected = [0.0] + [table.min_pressure_kpa(v * 3.6, F) for v in da.speed_mps(t[1:])]
    np.testing.assert_allclose(da.speed_minimum_kpa(t), expected, rtol=1e-12)
    assert da.speed_minimum_kpa([6.0, 20.0, 60.0]) == pytest.approx([276.0, 84.923, 144.369],
                                                                    abs=1e-3)
    # 14 s at 140 kPa on the road at 30 km/h (p_min 144.4): 14 s below; at 142 kPa: none.
    # The drive ends at DURATION_S: the truth the simulator logs after it is not counted.
    t = np.arange(56.0, 76.0, da.PLANT_STEP_S)
    z, d = np.full_like(t, 0.008), np.full_like(t, 0.05)
    for pressure, below in ((140.0, da.DURATION_S - 56.0), (142.0, 0.0)):
        numbers = da.segment_numbers(t, z, d, np.full_like(t, pressure))
        assert numbers['drive']['below_speed_minimum_s'] == pytest.approx(below, abs=0.01)


def test_the_verdict_of_planner_against_paper_law():
    def seg(energy, below=0.0, over=0.0):
        return {'energy_kj_per_km': energy, 'below_speed_minimum_s': below,
                'over_max_deflection_s': over}
    assert da.verdict(seg(1000.0), seg(1015.0))['winner'] == 'agree'
    out = da.verdict(seg(1000.0), seg(900.0))
    assert out['winner'] == 'planner' and out['planner_change_pct'] == pytest.approx(-10.0)
    out = da.verdict(seg(1000.0, below=4.0, over=2.5), seg(1100.0))
    assert out['winner'] == 'paper' and out['paper_outside_limits_s'] == 6.5


def test_coverage_counts_missing_plant_steps():
    t = np.arange(1000) * da.PLANT_STEP_S
    assert da.coverage(np.delete(t, [3, 500, 501])) == {
        'samples': 997, 'expected': 1000, 'missing': 3, 'gaps': [[0.002, 1], [0.499, 2]]}
    assert da.coverage(t[::10])['missing'] == 891       # 0 to 990 ms: 991 steps
    assert da.coverage([])['missing'] == 0
    # A gap within 2 s after the load step or a terrain change makes those peaks suspect.
    change = da.TERRAIN[0][0]
    assert da.suspect_peaks([[da.LOAD_TIME_S + 0.1, 5], [change + 5.0, 3]]) == ['load step']
    assert da.suspect_peaks([[change + 1.9, 1]]) == [f'{da.SAND_SOIL} at {change:g} s']
    assert da.suspect_peaks([[change + 2.1, 1], [1.0, 9]]) == []


def test_settling_time_of_a_first_order_step():
    """1 - exp(-t/tau) enters the 2 % band at tau ln 50 (to one sample of 1 ms)."""
    t = np.arange(0.0, 5.0, 1e-3)
    y = 1.0 - np.exp(-t / 0.3)
    assert da.settling_time(t, y, 0.0, 1.0) == pytest.approx(0.3 * math.log(50.0), abs=1e-3)
    assert da.settling_time(t, np.sin(t) + 1.0, 0.0, 1.0) == math.inf
    assert da.settling_time(t, np.ones_like(t), 0.0, 1.0) == 0.0


def test_the_readme_numbers_are_the_committed_runs():
    """The README's block of numbers is the one generated from the committed summary of the
    run (doc/img/closed_loop.json, written with the picture by make readme-figure)."""
    with open(os.path.join(REPO, 'doc', 'img', 'closed_loop.json'), encoding='utf-8') as f:
        summary = json.load(f)
    with open(os.path.join(REPO, 'README.md'), encoding='utf-8') as f:
        readme = f.read()
    assert da.readme_block(summary) in readme
    assert summary['truth_rate_hz'] == da.TRUTH_RATE_HZ
    assert list(summary['runs']) == list(da.RUNS)
    assert summary['drive']['duration_s'] == da.DURATION_S
