"""SimulatorLoop tests, without ROS: a clock the test sets, samples returned as plain values.

The loop is compared with :func:`core.simulation.simulate` on the same configuration sample by
sample: both use the same exact ZOH step, so they agree to rounding (tolerance 1e-12 m).
"""

import math
import os

import numpy as np
import pytest
from repo_paths import REPO
from scipy import stats

from tyre_soil_ros.core.commands import REJECTION_REASONS
from tyre_soil_ros.core.errors import ParameterError
from tyre_soil_ros.core.plant import Plant
from tyre_soil_ros.core.profiles import load_profiles
from tyre_soil_ros.core.simulation import simulate
from tyre_soil_ros.loop.simulator import PHASE_WINDOW_TICKS, SimulatorLoop
from tyre_soil_ros.schemas.param import markdown_table
from tyre_soil_ros.schemas.simulator import (build_load, build_plant_config, build_speed,
                                             SCHEMA)

NS = 1_000_000_000
#: A fast-settling pair of soils (slowest mode about 9-10 Hz with damping ratio about 0.05
#: at R = 3e5 Pa s/m: time constant about 0.3 s), so steady state is reached in about 2 s.
FAST = dict(soil_damping_pa_s_per_m=3.0e5)


def std_bounds(n, sigma, alpha=1e-6):
    """Two-sided bounds of the sample std of n N(0, sigma^2) draws: (n-1) s^2/sigma^2 ~ chi2."""
    lo, hi = stats.chi2.ppf([alpha / 2, 1 - alpha / 2], n - 1)
    return sigma * math.sqrt(lo / (n - 1)), sigma * math.sqrt(hi / (n - 1))


def values(**params):
    """The schema's defaults (terrain_sequence empty, /clock mode, paused) with changes."""
    v = {p.name: p.default for p in SCHEMA}
    v.update(terrain_sequence=[], publish_clock=True, paused=True)
    v.update(params)
    return v


def make_loop(**params):
    return SimulatorLoop(values(**params))


def reference(loop, duration_s, controller=None, terrain=None):
    """core.simulation.simulate on the loop's configuration (fresh plant from rest)."""
    config = build_plant_config(loop.values, load_profiles())
    return simulate(Plant(config), duration_s, loop.dt, build_load(loop.values), controller,
                    terrain)


def run(loop, n, batch=100, now_ns=0):
    """Advance ``n`` steps in batches; return every sample."""
    out = []
    while n > 0:
        out += loop.advance(min(batch, n), now_ns)
        n -= batch
    return out


def stream(samples, name):
    return [(s.stamp_ns, s.value) for s in samples if s.stream == name]


# -- stepping, truth, sensors -----------------------------------------------------------------
def test_ground_truth_matches_core_simulation_sample_by_sample():
    loop = make_loop(soil_profile='paper_loose_sand', load_scenario='step',
                     load_start_time_s=0.2, truth_rate_hz=1000.0)
    ref = reference(loop, 1.0)
    truth = stream(run(loop, 1000), 'truth')
    assert loop.steps == 1000 and loop.sim_time_ns == NS
    assert len(truth) == 1000
    for stamp, t in truth:
        i = stamp // loop.dt_ns
        assert stamp == i * loop.dt_ns
        np.testing.assert_allclose(t.position, [ref.wheel_m[i], ref.soil_m[i],
                                                ref.subsoil_m[i]], rtol=0, atol=1e-12)
        np.testing.assert_allclose(t.velocity, [ref.wheel_mps[i], ref.soil_mps[i],
                                                ref.subsoil_mps[i]], rtol=0, atol=1e-10)
        assert t.sinkage_m == t.position[1]
        assert t.deflection_m == t.position[0] - t.position[1]
        assert t.pressure_pa == 276e3
    # Efforts are the element forces: at rest (before the step) all zero, then the tyre
    # force is Kt (Zw - Zs) + Ct (Zw' - Zs') (the contact force, no actuator force here).
    e = loop.elements()
    stamp, t = truth[-1]
    assert t.effort[0] == pytest.approx(e.kt * (t.position[0] - t.position[1])
                                        + e.ct * (t.velocity[0] - t.velocity[1]), rel=1e-12)
    assert t.soil_stiffness_n_per_m == pytest.approx(e.soil_stiffness, rel=1e-12)
    assert np.abs(truth[100][1].effort).max() == 0.0


def test_sensor_noise_has_the_configured_std():
    loop = make_loop(load_scenario='constant', load_n=10000.0, load_noise_n=80.0,
                     pressure_noise_pa=2000.0, deflection_noise_m=0.002,
                     load_rate_hz=1000.0, pressure_rate_hz=1000.0, deflection_rate_hz=1000.0,
                     truth_rate_hz=1000.0, noise_seed=11, actuator_force_noise_n=30.0)
    samples = run(loop, 4000)
    loads, pressures = stream(samples, 'load'), stream(samples, 'pressure')
    forces, deflections = stream(samples, 'actuator_force'), stream(samples, 'deflection')
    truth = stream(samples, 'truth')
    n = len(loads)
    assert n == len(pressures) == len(deflections) == len(forces) == 4000
    load_err = np.array([v for _, v in loads]) - 10000.0
    lo, hi = std_bounds(n, 80.0)
    assert lo < load_err.std(ddof=1) < hi and abs(load_err.mean()) < 5 * 80.0 / math.sqrt(n)
    # The actuator force (0 without force actuation) has its own, independent noise.
    f_err = np.array([v for _, v in forces])
    lo, hi = std_bounds(n, 30.0)
    assert lo < f_err.std(ddof=1) < hi and abs(f_err.mean()) < 5 * 30.0 / math.sqrt(n)
    assert abs(np.corrcoef(f_err, load_err)[0, 1]) < 5 / math.sqrt(n)
    p_err = np.array([v[0] for _, v in pressures]) - 276e3
    lo, hi = std_bounds(n, 2000.0)
    assert lo < p_err.std(ddof=1) < hi
    assert pressures[0][1][1] == pytest.approx(2000.0 ** 2)
    d_err = (np.array([v[0] for _, v in deflections])
             - np.array([t.deflection_m for _, t in truth]))
    lo, hi = std_bounds(n, 0.002)
    assert lo < d_err.std(ddof=1) < hi
    # Runtime change of a noise level.
    assert loop.request({'load_noise_n': 0.0}) is None
    assert [v for _, v in stream(loop.advance(10), 'load')] == [10000.0] * 10


def test_sensor_noise_for_a_seed_is_bit_identical_to_the_recorded_values():
    # Recorded from the node before the loop was split out (noise_seed 11, default
    # parameters): the plant is at rest until 0.5 s, so the first wheel and deflection
    # samples are pure noise; load, actuator force (0) and pressure depend on noise only.
    loop = make_loop(noise_seed=11)
    got = {(s.stream, s.stamp_ns): s.value for s in run(loop, 2000, batch=97)}
    recorded = {
        ('wheel', 5_000_000): ('-0x1.bb43908919e25p-15', '0x1.73f9fe1daaa23p-8'),
        ('deflection', 5_000_000): ('0x1.57a47bd192570p-12', '0x1.0a8b74c0e430ep-11'),
        ('wheel', 10_000_000): ('-0x1.56fd24e42acc0p-12', '-0x1.0d3892e57c063p-7'),
        ('deflection', 10_000_000): ('-0x1.4e1f578d16b7bp-12', '0x1.87137a0d223a5p-13'),
        ('load', 5_000_000): '-0x1.09ca0fadc4fdep+5',
        ('actuator_force', 5_000_000): '-0x1.b78a2fe633be7p+2',
        ('pressure', 10_000_000): ('0x1.0e7dc7eebc9a8p+18', '0x1.e848000000000p+19'),
        ('load', 2 * NS): '0x1.08e9f56d618f1p+14',
        ('actuator_force', 2 * NS): '0x1.6219b41cbc226p+5',
        ('pressure', 2 * NS): ('0x1.0d7436860ccd5p+18', '0x1.e848000000000p+19'),
    }
    for key, hexes in recorded.items():
        value = got[key]
        if isinstance(hexes, tuple):
            assert tuple(float(v).hex() for v in value) == hexes, key
        else:
            assert float(value).hex() == hexes, key


def test_sensor_rates_follow_their_parameters():
    loop = make_loop(wheel_rate_hz=1000.0, deflection_rate_hz=200.0, load_rate_hz=100.0,
                     pressure_rate_hz=50.0, truth_rate_hz=10.0, speed_rate_hz=20.0)
    samples = run(loop, 1000)
    names = ('wheel', 'deflection', 'load', 'actuator_force', 'pressure', 'truth', 'speed')
    counts = {k: len(stream(samples, k)) for k in names}
    assert counts == {'wheel': 1000, 'deflection': 200, 'load': 100, 'actuator_force': 100,
                      'pressure': 50, 'truth': 10, 'speed': 20}
    assert [s for s, _ in stream(samples, 'load')[:2]] == [10_000_000, 20_000_000]
    # In step order, each step's streams in a fixed order.
    assert [s.stamp_ns for s in samples] == sorted(s.stamp_ns for s in samples)
    assert [s.stream for s in samples if s.stamp_ns == 100_000_000] == [
        'wheel', 'deflection', 'load', 'actuator_force', 'pressure', 'truth', 'speed']
    reason = loop.request({'wheel_rate_hz': 2000.0})
    assert 'wheel_rate_hz = 2000 is above the internal step rate 1000' in reason
    # A runtime rate change: the next sample at most one new period away.
    assert loop.request({'load_rate_hz': 500.0}) is None
    assert [s for s, _ in stream(loop.advance(6), 'load')] == [1_002_000_000, 1_004_000_000,
                                                               1_006_000_000]


def test_batch_stamps_with_the_node_clock_are_spread_back_over_the_batch():
    # Node clock (no /clock): the n steps of a batch represent n * dt / real_time_factor of
    # wall time ending now; commands are judged at each step's time on that scale.
    loop = make_loop(publish_clock=False, real_time_factor=2.0, wheel_rate_hz=1000.0,
                     actuation='force', actuator_force_noise_n=0.0, load_rate_hz=1000.0)
    now = 100 * NS
    assert [s for s, _ in stream(loop.advance(4, now), 'wheel')] == [
        now - 1_500_000, now - 1_000_000, now - 500_000, now]
    # A command stamped at 'now' is fresh; its timeout runs on the node clock.
    assert loop.channels['force'].offer(-100.0, now, now) is None
    samples = loop.advance(4, now + 2_000_000)
    assert [s for s, _ in stream(samples, 'wheel')] == [
        now + 500_000, now + 1_000_000, now + 1_500_000, now + 2_000_000]
    assert [v for _, v in stream(samples, 'actuator_force')] == [-100.0] * 4
    # Two steps starting at now + 500 ms (the command exactly timeout old: still applied)
    # and at now + 500.5 ms (dropped).
    samples = loop.advance(2, now + 501_000_000)
    assert [v for _, v in stream(samples, 'actuator_force')] == [-100.0, 0.0]
    assert loop.channels['force'].state == 'timeout'
    # With /clock every stamp is the simulated time of its step, whatever now_ns says.
    loop = make_loop(wheel_rate_hz=1000.0)
    assert [s for s, _ in stream(loop.advance(3, 123), 'wheel')] == [
        1_000_000, 2_000_000, 3_000_000]
    assert loop.advance(0) == [] and loop.steps == 3


# -- clock lock -------------------------------------------------------------------------------
def test_steps_are_locked_to_the_wall_clock_times_the_real_time_factor():
    loop = make_loop(real_time_factor=2.5, paused=False, update_period_s=0.001)

    def tick(wall_s):
        n = loop.steps_due(wall_s)
        loop.advance(n)
        return n
    assert tick(100.0) == 0                              # first tick anchors
    for k in range(1, 11):
        tick(100.0 + 0.001 * k)
    assert loop.steps == 25                              # 10 ms wall x 2.5 / 1 ms
    tick(100.013)                                        # a late tick catches up
    assert loop.steps == 32                              # 32.5 due: the 33rd is not yet
    assert tick(101.0) == 10                             # far behind: at most 4 periods
    assert loop.steps == 42 and loop.overruns == 1
    tick(101.002)                                        # re-anchored after the overrun
    assert loop.steps == 47
    assert loop.request({'paused': True}) is None
    assert tick(102.0) == 0
    assert loop.steps == 47
    assert loop.request({'paused': False, 'real_time_factor': 10.0}) is None
    tick(200.0)
    tick(200.001)
    assert loop.steps == 57
    assert loop.ticks == 16                              # paused ticks are not counted
    assert loop.status(0.0, {'force': 0, 'pressure': 0})[2]['ticks'] == 16


def test_an_early_tick_does_not_go_back():
    loop = make_loop(paused=False)
    loop.steps_due(10.0)
    loop.advance(loop.steps_due(10.010))
    assert loop.steps == 10
    assert loop.steps_due(10.0095) == 0                  # 0.5 ms early: nothing, not -1
    assert loop.steps_due(10.011) == 1


def test_the_lock_moves_onto_the_timer_phase_so_samples_are_published_when_due():
    # A 5 ms timer whose first tick (the anchor) came 1 ms late; every later tick is on the
    # timer's own schedule plus 0-0.3 ms of jitter (seeded). Locked to the late anchor, each
    # 200 Hz wheel sample would fall due 1 ms after a tick and wait 4 ms more to be published.
    # No lead: each tick steps the plant to the wall clock (the lead: the next test).
    loop = make_loop(paused=False, publish_clock=False, wheel_rate_hz=200.0, publish_lead_s=0.0)
    rng = np.random.default_rng(7)
    schedule = 50.0
    loop.steps_due(schedule + 0.001)
    ages, stamps = [], []
    for k in range(1, 201):
        wall = schedule + 0.005 * k + rng.uniform(0.0, 0.0003)
        now_ns = round(wall * NS)
        for s in loop.advance(loop.steps_due(wall), now_ns, wall):
            if s.stream == 'wheel':
                ages.append((now_ns - s.stamp_ns) / 1e6)
                stamps.append(s.stamp_ns)
    window = PHASE_WINDOW_TICKS
    assert min(ages[:window - 2]) > 3.5                     # locked to the late anchor: old
    assert max(ages[window + 1:]) < 0.5 + 0.3 + 1e-6        # then half a step + the jitter
    assert loop.phase_shifts == 1                           # moved once, then kept
    gaps = np.diff(stamps) / 1e6
    moved = ~np.isclose(gaps, 5.0, atol=1e-5)
    assert moved.sum() == 1                                 # stamps 5 ms apart, but once:
    assert 5.0 < gaps[moved][0] < 5.0 + 5.0                 # later, by less than a period
    assert abs(loop.sim_time_s - (0.005 * 200 - 0.001)) < 0.0055  # sim time lost < a period


def test_with_a_lead_the_plant_runs_ahead_and_the_timer_is_locked_before_each_sample():
    # The same timer (first tick 1 ms late, 0-0.3 ms of jitter) with a 2 ms lead: each tick
    # steps the plant 2 ms past the wall clock, and the lock moves so that the earliest tick
    # comes half the lead (give or take half a step) before the wheel sample it computes
    # falls due: a tick up to 1.1 ms early still computes it, one up to 1 ms late (less the
    # compute) still publishes it at its stamp (the node waits for it: test_simulator_node).
    loop = make_loop(paused=False, publish_clock=False, wheel_rate_hz=200.0,
                     publish_lead_s=0.002)
    assert loop.lead_s == 0.002
    rng = np.random.default_rng(7)
    schedule = 50.0
    loop.steps_due(schedule + 0.001)
    window = PHASE_WINDOW_TICKS
    ahead, stamps = {}, []
    for k in range(1, 201):
        wall = schedule + 0.005 * k + rng.uniform(0.0, 0.0003)
        now_ns = round(wall * NS)
        wheel = [s for s in loop.advance(loop.steps_due(wall), now_ns, wall)
                 if s.stream == 'wheel']
        # One wheel sample per tick; the tick the lock moves at leaves it to the next one.
        assert len(wheel) == (0 if k == window else 1)
        ahead.update((k, (s.stamp_ns - now_ns) / 1e6) for s in wheel)
        stamps += [s.stamp_ns for s in wheel]
    # Locked to the late anchor the ticks come early: each computes a sample the whole lead
    # (less the jitter) ahead.
    assert all(2.0 - 0.3 - 1e-6 <= ahead[k] <= 2.0 + 1e-6 for k in range(1, window))
    # On the timer's phase: due half the lead after its tick, give or take half a step and
    # the jitter (the lock is on the least jitter of the window it moved at).
    assert all(1.0 - 0.5 - 0.3 - 1e-6 <= ahead[k] <= 1.0 + 0.3 + 1e-6
               for k in range(window + 1, 201))
    assert loop.phase_shifts == 1
    gaps = np.diff(stamps) / 1e6
    assert (~np.isclose(gaps, 5.0, atol=1e-5)).sum() == 1   # evenly spaced but at the move
    # Never more than the lead ahead of the wall clock; the move lost less than a period.
    lag = 0.005 * 200 - 0.001 - loop.sim_time_s
    assert -0.002 - 1e-9 <= lag < 0.005


def test_the_lead_applies_to_a_node_clock_timer_on_the_wheel_phase_only():
    assert make_loop(publish_clock=False).lead_s == 0.002               # the default
    assert make_loop(publish_clock=False, publish_lead_s=0.0).lead_s == 0.0
    assert make_loop(publish_clock=True).lead_s == 0.0                  # simulated time
    # A 1 ms timer (or 1 kHz wheel samples): no phase to lock, no lead.
    assert make_loop(publish_clock=False, update_period_s=0.001).lead_s == 0.0
    assert make_loop(publish_clock=False, wheel_rate_hz=1000.0).lead_s == 0.0
    # At most half the timer period (a 2 ms timer, 500 Hz samples).
    assert make_loop(publish_clock=False, update_period_s=0.002,
                     wheel_rate_hz=500.0).lead_s == 0.001


def test_a_lock_already_on_the_timer_phase_is_not_moved():
    loop = make_loop(paused=False, publish_clock=False, wheel_rate_hz=200.0)
    rng = np.random.default_rng(8)
    loop.steps_due(20.0)
    for k in range(1, 101):
        wall = 20.0 + 0.005 * k + rng.uniform(0.0, 0.0004)
        loop.advance(loop.steps_due(wall), round(wall * NS), wall)
    # (The plant half the default 2 ms lead, a step, ahead of the wall clock.)
    assert loop.phase_shifts == 0 and loop.steps == 500 + 1


# -- terrain and runtime changes ----------------------------------------------------------------
def test_runtime_soil_switch_is_continuous_and_reaches_the_new_static_sinkage():
    profiles = load_profiles()
    loop = make_loop(soil_profile='lete_sand', load_scenario='constant', **FAST)
    run(loop, 3000)
    z_dense = build_plant_config(loop.values, profiles).identify().sinkage_m
    assert loop.plant.sinkage_m == pytest.approx(z_dense, rel=0.01)
    before = loop.plant.x.copy()
    assert loop.validate(dict(loop.values, soil_profile='clayey_soil_thailand_38')) is None
    log = loop.apply({'soil_profile': 'clayey_soil_thailand_38'})
    assert log == ['terrain change at t = 3.000 s: lete_sand -> clayey_soil_thailand_38']
    np.testing.assert_array_equal(loop.plant.x, before)        # state continuous
    assert loop.plant.config.soil.name == 'clayey_soil_thailand_38'
    # Sample by sample against the core model started from the state at the switch.
    config = build_plant_config(loop.values, profiles)
    ref = simulate(Plant(config, x0=before), 3.0, loop.dt, build_load(loop.values))
    run(loop, 3000)
    np.testing.assert_allclose(loop.plant.x[:3], [ref.wheel_m[-1], ref.soil_m[-1],
                                                  ref.subsoil_m[-1]], atol=1e-12)
    # Bekker's static sinkage of the new soil (doc/model.md §3), within 1 %.
    z_clay = config.identify().sinkage_m
    assert loop.plant.sinkage_m == pytest.approx(z_clay, rel=0.01)
    assert abs(z_clay - z_dense) > 0.02
    assert loop.status(0.0, {'force': 0, 'pressure': 0})[2]['terrain_changes'] == 1
    # An identification parameter rebuilds the plant without a terrain change.
    assert loop.apply({'soil_damping_pa_s_per_m': 1e5}) == []
    assert loop.plant.config.options.damping_pa_s_per_m == 1e5 and loop.terrain_changes == 1


def test_scripted_terrain_sequence_matches_core_simulation():
    loop = make_loop(soil_profile='paper_dense_sand', load_scenario='constant',
                     terrain_sequence=['0.3:paper_loose_sand'])
    loose = build_plant_config(dict(loop.values, soil_profile='paper_loose_sand'),
                               load_profiles())
    ref = reference(loop, 0.6, terrain=[(0.3, loose)])
    assert loop.status(0.0, {'force': 0, 'pressure': 0})[2]['pending_terrain_changes'] == 1
    truth = stream(run(loop, 600), 'truth')
    assert loop.values['soil_profile'] == 'paper_loose_sand'
    assert loop.plant.config.soil.name == 'paper_loose_sand' and loop.terrain_changes == 1
    for stamp, t in truth:
        assert t.sinkage_m == pytest.approx(ref.soil_m[stamp // loop.dt_ns], abs=1e-12)
    assert len(loop.terrain.pending) == 0


def test_terrain_sequence_set_at_runtime_skips_past_entries_and_failures_warn():
    calls = []

    def refuse(profile):
        calls.append((loop.sim_time_s, profile))
        return 'not today'
    loop = SimulatorLoop(values(), set_soil_profile=refuse)
    run(loop, 200)
    assert loop.request({'terrain_sequence': ['0.1:lete_sand', '0.25:snow_us']}) is None
    assert [p for _, p in loop.terrain.pending] == ['snow_us']
    run(loop, 100)
    assert calls == [(pytest.approx(0.25), 'snow_us')]
    level, message, status = loop.status(0.0, {'force': 0, 'pressure': 0})
    assert level == 'warn' and message == 'scripted terrain change failed: not today'
    assert loop.plant.config.soil.name == 'paper_loose_sand' and status['terrain_changes'] == 0


def test_soil_profile_file_adds_profiles_is_reread_when_changed_and_broken_files_are_rejected(
        tmp_path):
    text = ('profiles:\n  test_clay:\n    source: test\n    n: 0.5\n    kc: 13.19\n'
            '    kphi: 692.15\n    cohesion: 4.14\n    friction_angle: 13\n'
            '    unit_weight: 18.0\n')
    good = tmp_path / 'extra.yaml'
    good.write_text(text)
    broken = tmp_path / 'broken.yaml'
    broken.write_text(text.replace('test_clay', 'bad_soil').replace('n: 0.5', 'n: -1'))
    loop = make_loop(soil_profile_file=str(good), soil_profile='test_clay')
    assert loop.plant.config.soil.name == 'test_clay'
    reason = loop.request({'soil_profile_file': str(broken)})
    assert str(broken) in reason and "'bad_soil'" in reason and "key 'n'" in reason
    assert loop.values['soil_profile_file'] == str(good)
    assert loop.plant.config.soil.name == 'test_clay'
    # Switching back to the shipped library while the profile only exists in the file fails.
    reason = loop.request({'soil_profile_file': ''})
    assert "unknown soil profile 'test_clay'" in reason
    # A changed file (new modification time) is read again on the next request.
    good.write_text(text.replace('n: 0.5', 'n: 0.6'))
    stat = os.stat(good)
    os.utime(good, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    assert loop.request({'soil_profile_file': str(good)}) is None
    assert loop.plant.config.soil.n == 0.6
    good.write_text(text.replace('kphi:', 'k_phi:'))
    os.utime(good, ns=(stat.st_atime_ns, stat.st_mtime_ns + 2 * 10**9))
    reason = loop.request({'soil_profile': 'test_clay'})
    assert str(good) in reason and 'k_phi' in reason
    assert loop.plant.config.soil.n == 0.6


def test_broken_configuration_at_start_up_names_the_problem(tmp_path):
    with pytest.raises(ParameterError, match="invalid parameter: .*unknown soil profile 'mud'"):
        make_loop(soil_profile='mud')
    with pytest.raises(ParameterError, match='missing.yaml: cannot read'):
        make_loop(soil_profile_file=str(tmp_path / 'missing.yaml'))
    with pytest.raises(ParameterError, match='nominal_pressure_kpa = 90 is outside the CTIS'):
        make_loop(nominal_pressure_kpa=90.0)
    with pytest.raises(ParameterError, match='truth_rate_hz = 2000 is above the internal'):
        make_loop(truth_rate_hz=2000.0)


@pytest.mark.parametrize('name, value, reason', [
    ('soil_profile', 'mud', "unknown soil profile 'mud'"),
    ('ctis_min_kpa', 650.0, 'nominal_pressure_kpa = 276 is outside the CTIS range'),
    ('terrain_sequence', ['1.0:mud'], "terrain_sequence[0]: unknown soil profile 'mud'"),
    ('terrain_sequence', ['soon:lete_sand'], "time 'soon' is not a number"),
    ('nominal_load_n', 3e5, 'identify: tyre deflection'),
])
def test_invalid_combinations_are_rejected_with_a_reason_and_nothing_changes(
        name, value, reason):
    loop = make_loop()
    old, config = loop.values[name], loop.plant.config
    assert reason in loop.request({name: value})
    assert loop.values[name] == old and loop.plant.config is config


def test_multi_parameter_set_is_all_or_nothing_and_cross_checked():
    loop = make_loop()
    assert loop.request({'ctis_min_kpa': 300.0, 'nominal_pressure_kpa': 350.0}) is None
    assert loop.plant.pressure_kpa == 350.0            # actuation none: re-inflated at once
    reason = loop.request({'load_noise_n': 10.0, 'ctis_max_kpa': 200.0})
    assert reason == 'ctis_min_kpa = 300 must be below ctis_max_kpa = 200'
    assert loop.values['load_noise_n'] == 50.0 and loop.noise_std[4] == 50.0
    # The new CTIS limits are the pressure command's limits (Pa).
    assert loop.channels['pressure'].low == 300e3
    assert loop.channels['pressure'].offer(250e3, NS, NS) == 'out_of_range'


def test_nominal_pressure_change_reinflates_only_without_pressure_actuation():
    loop = make_loop(actuation='pressure')
    assert loop.request({'nominal_pressure_kpa': 300.0}) is None
    assert loop.plant.pressure_kpa == 276.0            # only commands move it
    assert loop.request({'ctis_max_kpa': 250.0, 'nominal_pressure_kpa': 240.0}) is None
    assert loop.plant.pressure_kpa == 250.0            # but it stays inside the CTIS range
    loop = make_loop(load_scenario='ramp')
    assert loop.request({'load_n': 5000.0, 'load_start_time_s': 0.0}) is None
    assert loop.load(2.0) == 5000.0                    # the load scenario is rebuilt


# -- commands, actuation, watchdog ---------------------------------------------------------------
def test_force_commands_drive_the_plant_and_the_watchdog_falls_back():
    loop = make_loop(actuation='force', load_scenario='constant', command_timeout_s=0.2,
                     actuator_force_noise_n=0.0)
    run(loop, 100)
    stamp = loop.sim_time_ns
    assert loop.channels['force'].offer(-5000.0, stamp, loop.sim_time_ns) is None
    assert loop.channels['force'].accepted == 1

    def controller(t, dt, plant):
        age = int(round(t / dt)) * loop.dt_ns - stamp
        return (-5000.0 if 0 <= age <= 0.2 * NS else 0.0), None
    ref = reference(loop, 0.6, controller=controller)
    measured = stream(run(loop, 500), 'actuator_force')
    np.testing.assert_allclose(loop.plant.x[:3], [ref.wheel_m[-1], ref.soil_m[-1],
                                                  ref.subsoil_m[-1]], atol=1e-12)
    # sensors/actuator_force (200 Hz) reads the force applied over the step ending at its
    # stamp: the command while the watchdog held it, 0 after.
    assert len(measured) == 100
    for s, force in measured:
        applied = -5000.0 if 0 <= s - loop.dt_ns - stamp <= 0.2 * NS else 0.0
        assert force == applied, (s, force)
    assert {f for _, f in measured} == {-5000.0, 0.0}
    assert loop.channels['force'].state == 'timeout' and loop.channels['force'].timeouts == 1
    level, message, status = loop.status(0.0, {'force': 1, 'pressure': 0})
    assert level == 'warn' and 'force command timed out' in message
    assert status['force_command_watchdog'] == 'timeout'
    assert status['force_command_timeouts'] == 1


def test_a_lift_off_shows_on_the_contact_truth_and_the_diagnostics():
    """Dry sand LLL under a constant 16.9 kN, settled for 2 s; then a force command of 3 F
    held 40 ms (the watchdog drops it): the tyre, extended by fa / Kt, is thrown clear of the
    soil when the force ends. While airborne (measured: 38 ms, from 2.042 s) the truth's
    contact force and tyre effort are exactly 0 and /diagnostics warns; it lands again, one
    lift-off counted, and the warning is gone. In contact the tyre effort is the plant's contact
    force Kt (Zw - Zs) + Ct (Zw' - Zs') + fa."""
    loop = make_loop(actuation='force', load_scenario='constant', soil_profile='dry_sand_lll',
                     command_timeout_s=0.04, max_actuator_force_n=1e5, truth_rate_hz=1000.0)
    run(loop, 2000)
    assert loop.status(0.0, {'force': 1, 'pressure': 0})[:2] == ('ok', 'running')
    stamp = loop.sim_time_ns
    assert loop.channels['force'].offer(3 * 16929.0, stamp, stamp) is None
    truth, warned = [], []
    for _ in range(100):
        truth += stream(loop.advance(10), 'truth')
        level, message, status = loop.status(0.0, {'force': 1, 'pressure': 0})
        assert status['in_contact'] is loop.plant.in_contact
        if not status['in_contact']:
            warned.append((level, message))
    air = [t for _, t in truth if not t.in_contact]
    assert 20 <= len(air) <= 60                    # measured 38 samples of 1 ms
    assert all(t.contact_force_n == 0.0 and t.effort[0] == 0.0 for t in air)
    assert all(t.contact_force_n == t.effort[0] >= 0.0 for _, t in truth)
    assert warned and all(level == 'warn' and 'airborne' in message
                          for level, message in warned)
    _, message, status = loop.status(0.0, {'force': 1, 'pressure': 0})
    assert message == 'force command timed out (watchdog: passive)'    # no longer airborne
    assert status['in_contact'] and status['lift_offs'] == 1
    e = loop.elements()
    t = truth[-1][1]
    assert t.effort[0] == pytest.approx(e.kt * (t.position[0] - t.position[1])
                                        + e.ct * (t.velocity[0] - t.velocity[1]), rel=1e-12)
    # With bilateral contact the same run never leaves the soil (the tyre pulls it).
    loop = make_loop(actuation='force', load_scenario='constant', soil_profile='dry_sand_lll',
                     command_timeout_s=0.04, max_actuator_force_n=1e5, contact='bilateral')
    run(loop, 2000)
    loop.channels['force'].offer(3 * 16929.0, loop.sim_time_ns, loop.sim_time_ns)
    truth = stream(run(loop, 1000), 'truth')
    assert all(t.in_contact for _, t in truth) and min(t.effort[0] for _, t in truth) < 0.0
    assert loop.status(0.0, {'force': 1, 'pressure': 0})[2]['lift_offs'] == 0


def test_subsoil_damping_is_a_runtime_terrain_property():
    """subsoil_damping: lysmer by default (Css Lysmer's dashpot of the patch), none at run
    time drops Css only (a terrain change: the state is continuous, the statics the same)."""
    loop = make_loop(load_scenario='constant')
    run(loop, 500)
    damped = loop.elements()
    assert loop.values['subsoil_damping'] == 'lysmer' and damped.css > 0.0
    x = loop.plant.x.copy()
    assert loop.request({'subsoil_damping': 'none'}) is None
    assert loop.elements() == damped.replace(css=0.0)
    np.testing.assert_array_equal(loop.plant.x, x)
    assert loop.status(0.0, {'force': 0, 'pressure': 0})[2]['subsoil_damping'] == 'none'
    assert 'subsoil_damping' in loop.request({'subsoil_damping': 'viscous'})


def test_truth_log_holds_every_plant_step(tmp_path):
    """truth_log_file: one row per plant step, flushed on request, equal to the truth samples
    at 1 kHz (to the CSV's repr round trip)."""
    path = tmp_path / 'truth.csv'
    loop = make_loop(soil_profile='paper_loose_sand', truth_rate_hz=1000.0,
                     truth_log_file=str(path), load_start_time_s=0.1)
    truth = stream(run(loop, 300), 'truth')
    assert loop.flush_truth_log() == 300 and loop.flush_truth_log() == 0
    truth += stream(run(loop, 200), 'truth')
    assert loop.flush_truth_log() == 200
    data = np.genfromtxt(path, delimiter=',', names=True)
    assert data.size == 500 == loop.status(0.0, {'force': 0, 'pressure': 0})[2][
        'truth_log_rows']
    np.testing.assert_allclose(data['time_s'], np.arange(1, 501) * 1e-3, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(data['soil_m'], [t.sinkage_m for _, t in truth])
    np.testing.assert_array_equal(data['contact_force_n'], [t.contact_force_n for _, t in truth])
    assert set(data['in_contact']) == {1.0}


def test_speed_scenario_is_published_and_sets_the_patch_lag():
    """sensors/speed carries the speed scenario at speed_rate_hz (a step from 0 to 16 m/s at
    0.5 s); the pressure plant's patch lag is l / v of the patch, capped at
    patch_time_constant_s for a stationary or slow wheel; the plant stepped with the speed is
    the core simulation with the same SpeedScenario (to rounding)."""
    loop = make_loop(plant='pressure', load_scenario='constant', speed_scenario='step',
                     speed_mps=16.0, speed_start_time_s=0.5, speed_rate_hz=100.0,
                     truth_rate_hz=1000.0)
    ref = simulate(Plant(build_plant_config(loop.values, load_profiles())), 1.0, loop.dt,
                   build_load(loop.values), speed=build_speed(loop.values))
    samples = run(loop, 1000)
    speeds = stream(samples, 'speed')
    assert len(speeds) == 100
    assert all(v == (16.0 if s > 0.5 * NS else 0.0) for s, v in speeds), speeds[48:52]
    truth = stream(samples, 'truth')
    np.testing.assert_allclose([t.sinkage_m for _, t in truth], ref.sinkage_m[1:], rtol=0,
                               atol=1e-12)
    plant = loop.plant
    length = 2.0 * math.sqrt(2.0 * plant.config.tyre.radius_m * plant.patch_deflection_m
                             - plant.patch_deflection_m ** 2)
    status = loop.status(0.0, {'force': 0, 'pressure': 0})[2]
    assert status['speed_mps'] == 16.0
    assert status['patch_time_constant_s'] == pytest.approx(length / 16.0, rel=1e-12)
    assert 0.02 < length / 16.0 < 0.05
    # Stationary, or so slow that l / v exceeds it: the stationary wheel's lag.
    assert plant.patch_time_constant(0.0) == 0.05
    assert plant.patch_time_constant(1.0) == 0.05
    assert loop.request({'patch_time_constant_s': 0.01}) is None
    assert plant.patch_time_constant(16.0) == 0.01
    assert 'speed_mps' in loop.request({'speed_mps': -1.0})


def test_actuation_selects_the_command_that_drives_the_plant():
    loop = make_loop(load_scenario='constant', load_n=0.0, actuator_force_noise_n=0.0)
    loop.channels['force'].offer(1000.0, NS // 2, NS // 2)
    loop.channels['pressure'].offer(200e3, NS // 2, NS // 2)
    assert loop.actuator(NS // 2) == (0.0, None)       # none: passive, commands counted
    assert loop.apply({'actuation': 'force'}) == ['actuation none -> force']
    assert loop.actuator(NS // 2) == (1000.0, None)
    assert loop.apply({'actuation': 'pressure'}) == ['actuation force -> pressure']
    assert loop.actuator(NS // 2) == (0.0, 200.0)      # kPa
    assert loop.apply({'actuation': 'pressure'}) == []
    assert loop.actuator(NS) == (0.0, 200.0)           # exactly the timeout: still good
    assert loop.actuator(NS + 1) == (0.0, None)        # stale: held
    assert loop.status(0.0, {'force': 0, 'pressure': 0})[1] == \
        'pressure command timed out (watchdog: passive)'
    # A stale force under pressure actuation is not a problem of the diagnostics.
    assert loop.channels['force'].current(2 * NS) is None
    assert 'force' not in loop.status(0.0, {'force': 0, 'pressure': 0})[1]


def test_pressure_actuation_moves_the_pressure_through_the_ctis_and_holds_on_timeout():
    loop = make_loop(actuation='pressure', load_scenario='constant', command_timeout_s=0.2,
                     ctis_time_constant_s=0.1, ctis_max_rate_kpa_per_s=2000.0)
    loop.advance(10)
    loop.channels['pressure'].offer(176e3, loop.sim_time_ns, loop.sim_time_ns)
    loop.advance(200)
    # First-order lag towards 176 kPa, tau 0.1 s, unsaturated (rate 1000 kPa/s < 2000):
    # p(0.2 s after the command) = 176 + 100 exp(-2) (exact step of the core CTIS).
    assert loop.plant.pressure_kpa == pytest.approx(176.0 + 100.0 * math.exp(-2.0), rel=1e-9)
    loop.advance(2)                                      # the command is 0.2 s old at 0.21 s
    held = loop.plant.pressure_kpa
    loop.advance(300)                                    # stale: dropped, pressure held
    assert loop.channels['pressure'].state == 'timeout'
    assert loop.plant.pressure_kpa == held
    assert held < 176.0 + 100.0 * math.exp(-2.0)


def test_pressure_plant_with_pressure_actuation_matches_core_simulation():
    loop = make_loop(plant='pressure', actuation='pressure', load_scenario='step',
                     load_start_time_s=0.05, soil_profile='paper_dense_sand',
                     command_timeout_s=0.3, ctis_time_constant_s=0.2,
                     ctis_max_rate_kpa_per_s=500.0, truth_rate_hz=1000.0)
    samples = loop.advance(20)
    stamp = loop.sim_time_ns
    loop.channels['pressure'].offer(150e3, stamp, stamp)

    def controller(t, dt, plant):
        age = int(round(t / dt)) * loop.dt_ns - stamp
        return 0.0, (150.0 if 0 <= age <= 0.3 * NS else None)
    ref = reference(loop, 0.6, controller=controller)
    samples += run(loop, 580)
    for s, t in stream(samples, 'truth'):
        i = s // loop.dt_ns
        np.testing.assert_allclose(t.position, [ref.wheel_m[i], ref.soil_m[i],
                                                ref.subsoil_m[i]], atol=1e-12)
        assert t.pressure_pa == pytest.approx(ref.pressure_kPa[i] * 1e3, abs=1e-6)
    assert ref.pressure_kPa[-1] < 200.0                  # the CTIS moved, then held
    assert loop.channels['pressure'].state == 'timeout'


def test_bad_commands_are_rejected_counted_and_the_last_good_one_stays():
    loop = make_loop(actuation='force', max_actuator_force_n=1000.0, command_timeout_s=0.5)
    run(loop, 2000)
    now = loop.sim_time_ns
    ch = loop.channels['force']
    assert ch.offer(100.0, now, now) is None
    bad = {'non_finite': (float('nan'), now), 'out_of_range': (1500.0, now),
           'zero_stamp': (10.0, 0), 'future_stamp': (10.0, now + NS),
           'stale_stamp': (10.0, now - NS), 'out_of_order': (10.0, now - 1)}
    for reason, (value, stamp) in bad.items():
        assert ch.offer(value, stamp, now) == reason
    assert loop.channels['pressure'].offer(900e3, now, now) == 'out_of_range'
    assert ch.accepted == 1 and ch.current(now) == 100.0
    assert loop.actuator(now) == (100.0, None)
    status = loop.status(0.0, {'force': 1, 'pressure': 0})[2]
    assert status['force_command_rejected'] == 6
    assert all(status[f'force_command_rejected_{r}'] == 1 for r in REJECTION_REASONS)
    assert status['force_command_last_rejection'].startswith('out_of_order: ')
    assert status['pressure_command_rejected'] == 1
    # A runtime change of the limits applies to the next command.
    assert loop.request({'max_actuator_force_n': 2000.0}) is None
    assert ch.offer(1500.0, now, now) is None


# -- diagnostics --------------------------------------------------------------------------------
def test_diagnostics_values_and_achieved_rates():
    loop = SimulatorLoop(values(load_scenario='constant', load_n=1000.0), wall_s=50.0)
    run(loop, 1000)
    level, message, status = loop.status(52.0, {'force': 0, 'pressure': 0})
    assert (level, message) == ('ok', 'running')
    assert status['achieved_step_rate_hz'] == 500.0         # 1000 steps in 2 s of wall time
    assert status['achieved_real_time_factor'] == 0.5
    assert status['sim_time_s'] == 1.0 and status['steps'] == 1000
    assert status['load_n'] == 1000.0 and status['tyre_pressure_kpa'] == 276.0
    assert status['sinkage_m'] == loop.plant.sinkage_m > 0.0
    assert (status['plant'], status['tyre'], status['soil_profile'], status['actuation'],
            status['paused']) == ('paper', 'feda', 'paper_loose_sand', 'none', True)
    loop.advance(100)
    status = loop.status(52.5, {'force': 0, 'pressure': 0})[2]     # since the last call
    assert status['achieved_step_rate_hz'] == 200.0
    assert loop.status(52.5, {'force': 0, 'pressure': 0})[2]['achieved_step_rate_hz'] == 200.0
    level, message, _ = loop.status(53.0, {'force': 2, 'pressure': 3})
    assert level == 'warn' and message == ('2 publishers on the force command topic; '
                                           '3 publishers on the pressure command topic')
    keys = ['sim_time_s', 'steps', 'achieved_step_rate_hz', 'achieved_real_time_factor',
            'real_time_factor', 'overruns', 'phase_shifts', 'ticks', 'paused', 'lead_s',
            'waited_s', 'wheel_publish_age_mean_ms', 'wheel_publish_age_max_ms', 'plant', 'tyre',
            'soil_profile',
            'terrain_changes', 'pending_terrain_changes', 'actuation', 'tyre_pressure_kpa',
            'load_n', 'sinkage_m', 'deflection_m', 'contact', 'subsoil_damping', 'in_contact',
            'lift_offs', 'contact_force_n', 'truth_log_rows', 'speed_mps',
            'patch_time_constant_s']
    for name in ('force', 'pressure'):
        keys += [f'{name}_command_{k}' for k in (
            'publishers', 'watchdog', 'accepted', 'timeouts', 'rejected',
            *(f'rejected_{r}' for r in REJECTION_REASONS), 'last_rejection')]
    assert list(status) == keys


def test_doc_parameter_table_lists_every_parameter():
    table = markdown_table(SCHEMA)
    for p in SCHEMA:
        assert f'`{p.name}`' in table
    with open(os.path.join(REPO, 'doc', 'simulator.md')) as f:
        doc = f.read()
    for p in SCHEMA:
        assert f'`{p.name}`' in doc, p.name
    # The doc carries the current generated table (terrain_sequence's typed default as []).
    assert table.replace('`<Type.STRING_ARRAY: 9>`', '`[]`') in doc
