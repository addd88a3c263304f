"""The estimator node's loop logic without DDS (tyre_soil_ros.loop.estimator).

A clock the test sets stands for the node clock; the synthetic stream is the core plant
(paper kind, 1 ms step, load step 0 -> 16 929 N at 0.5 s) sampled at 200 Hz with the
simulator's default noise (0.5 mm, 10 mm/s, 50 N; pressure 276 kPa +- 1 kPa at 20 Hz; a
measured actuator force of 0), seeded, and every sample arrives at the node-clock time of its
stamp, as on the node under /clock.
"""

from collections import Counter
from dataclasses import replace
from functools import partial
import math

import numpy as np
import pytest

from tyre_soil_ros.core import model
from tyre_soil_ros.core.bekker_online import BekkerEstimate
from tyre_soil_ros.core.estimator_model import AugmentedModel
from tyre_soil_ros.core.plant import Plant, PlantConfig
from tyre_soil_ros.core.profiles import load_library
from tyre_soil_ros.core.soil import identify, IdentificationOptions
from tyre_soil_ros.loop.estimator import (check_values, EstimatorFrontEnd, LOGGED_EVENTS,
                                          MAX_QUEUED, stamp_problem)
from tyre_soil_ros.schemas.estimator import SCHEMA

NS = 1_000_000_000
MS = 1_000_000
T0_NS = 100 * NS              # stream start (a zero stamp would be rejected)
F_NOM = 16_929.0
DEFAULTS = {p.name: p.default for p in SCHEMA}


class Clock:
    """The node clock, set by the test (ns)."""

    def __init__(self, t_ns=T0_NS):
        self.t_ns = t_ns

    def __call__(self):
        return self.t_ns


class Stream:
    """A seeded simulated wheel feeding a front end at the time of each stamp."""

    def __init__(self, front, clock, soil, seed=0):
        self.front, self.clock = front, clock
        self.plant = Plant(PlantConfig(soil=soil))
        self.rng = np.random.default_rng(seed)
        self.steps = 0
        self.t_ns = T0_NS
        self.outputs = []

    def step_plant(self, n):
        for _ in range(n):
            self.plant.step(1e-3, F_NOM if self.steps * 1e-3 >= 0.5 else 0.0, 0.0)
            self.steps += 1
        self.t_ns = T0_NS + self.steps * MS

    def sample(self, wheel=None):
        """Advance 5 ms and offer one sample of each sensor; return (stamp, truth x)."""
        self.step_plant(5)
        x = self.plant.x.copy()
        t = self.clock.t_ns = self.t_ns
        r = self.rng.normal
        z_wheel = [x[0] + r(0, 5e-4), x[3] + r(0, 0.01)]
        z_defl = [x[0] - x[1] + r(0, 5e-4), x[3] - x[4] + r(0, 0.01)]
        load = F_NOM if self.steps * 1e-3 >= 0.5 else 0.0
        out = [self.front.on_position('wheel', t, z_wheel) if wheel is None else wheel(t),
               self.front.on_position('deflection', t, z_defl)]
        self.front.on_load(t, load + r(0, 50.0))
        self.front.on_force('actuator_force', t, 0.0)      # passive: the plant applies none
        if self.steps % 10 == 0:
            self.front.on_pressure(t, 276e3 + r(0, 1e3))
        self.outputs += [o for o in out if o is not None]
        return t, x

    def feed(self, n, **kwargs):
        return dict(self.sample(**kwargs) for _ in range(n))


@pytest.fixture
def rig(profiles):
    """(front end with the node's default parameters, its clock, a stream on a soil)."""
    def make(soil='dry_sand_lll', **values):
        clock = Clock()
        front = EstimatorFrontEnd(dict(DEFAULTS, **values), load_library(()), clock)
        return front, clock, Stream(front, clock, profiles[soil])
    return make


def test_tracks_a_synthetic_stream_one_output_per_stamp(rig):
    """After 2.5 s: sinkage within 1 mm, K within 3 %, valid, stamped with the sample."""
    front, clock, stream = rig()
    truth = stream.feed(500)
    out = stream.outputs
    assert len(out) == 499                    # one per stamp after the first (initialisation)
    assert [o.stamp_ns for o in out] == sorted(truth)[1:]
    last = out[-1]
    x = truth[last.stamp_ns]
    e = last.estimate
    assert last.valid and abs(e.sinkage_m - x[1]) < 1e-3 and 0.0 < e.sinkage_sigma_m < 1e-3
    k_true = stream.plant.soil_stiffness()
    assert last.stiffness_valid and abs(e.stiffness_n_per_m / k_true - 1.0) < 0.03
    assert e.stiffness_sigma_n_per_m < 0.03 * e.stiffness_n_per_m
    assert abs(e.deflection_m - (x[0] - x[1])) < 1e-3 and abs(e.state[1] - x[1]) < 1e-3
    assert len(last.innovation_position) == 2 and last.nis[0] > 0.0
    for o in out:
        assert all(math.isfinite(v) for v in (o.estimate.sinkage_m, o.estimate.sinkage_sigma_m,
                                              o.estimate.stiffness_n_per_m,
                                              o.estimate.stiffness_sigma_n_per_m))
        assert all(math.isfinite(v) for v in o.innovation_position + o.nis)
    status = front.status()
    assert status.level == 'ok' and status.message == 'tracking'
    assert status.values['valid'] is True and status.values['published'] == 499
    assert front.received['wheel'] == 500 and front.filter_time_ns == max(truth)


def test_stamp_checks_reject_by_reason_before_the_message_error():
    assert stamp_problem(0, T0_NS, NS, 50 * MS) == 'zero_stamp'
    assert stamp_problem(T0_NS + 51 * MS, T0_NS, NS, 50 * MS) == 'future_stamp'
    assert stamp_problem(T0_NS + 50 * MS, T0_NS, NS, 50 * MS) is None
    assert stamp_problem(T0_NS - NS - 1, T0_NS, NS, 50 * MS) == 'stale_stamp'
    assert stamp_problem(T0_NS - NS, T0_NS, NS, 50 * MS) is None
    clock = Clock()
    front = EstimatorFrontEnd(DEFAULTS, load_library(()), clock)
    cases = {'zero_stamp': 0, 'future_stamp': T0_NS + NS // 10,
             'stale_stamp': T0_NS - 5 * NS}
    for reason, stamp in cases.items():
        front.on_position('wheel', stamp, [0.1, 0.0])
        front.on_load(stamp, F_NOM)
        front.on_pressure(stamp, 276e3)
        front.on_force('actuator_force', stamp, 10.0)
        # A bad stamp is counted as such even when the message is malformed too.
        front.on_position('deflection', stamp, None, error='non_finite')
    for topic in ('wheel', 'load', 'pressure', 'actuator_force', 'deflection'):
        assert dict(front.rejections[topic]) == dict.fromkeys(cases, 1), topic
        assert front.received[topic] == 3
    for reason in ('non_finite', 'wrong_names', 'wrong_length'):
        front.on_position('wheel', T0_NS, None, error=reason)
    assert front.rejections['wheel']['non_finite'] == 1
    assert front.filter_time_ns is None and not front._pending
    values = front.status().values
    assert values['wheel_rejected_non_finite'] == 1 and values['wheel_received'] == 6
    assert values['load_rejected_stale_stamp'] == 1


def test_bad_measurements_are_counted_and_never_reach_an_output(rig):
    """After initialisation: malformed messages (counted by their conversion reason) and
    non-finite or impossible values (the filter's reasons) leave the outputs finite."""
    front, clock, stream = rig()
    stream.feed(200)
    bad = ['non_finite', 'wrong_names', 'zero_stamp', 'stale_stamp', 'wrong_length',
           'non_finite']
    stamps = {'zero_stamp': lambda t: 0, 'stale_stamp': lambda t: t - 5 * NS}
    for reason in bad:
        if reason in stamps:
            stream.feed(1, wheel=lambda t: front.on_position('wheel', stamps[reason](t),
                                                             [0.1, 0.0]))
        else:
            stream.feed(1, wheel=lambda t: front.on_position('wheel', t, None, error=reason))
        stream.feed(3)
    for reason in set(bad):
        assert front.rejections['wheel'][reason] == bad.count(reason), reason
    n = front.filter.counters.get('non_finite', 0)
    stream.feed(1, wheel=lambda t: front.on_position('wheel', t, [math.nan, 0.0]))
    stream.feed(1, wheel=lambda t: front.on_position('wheel', t, [5.0, 0.0]))
    assert front.rejections['wheel']['non_finite'] == 3
    assert front.rejections['wheel']['impossible'] == 1
    assert front.filter.counters['non_finite'] == n + 1
    for o in stream.outputs:
        e = o.estimate
        assert all(math.isfinite(v) for v in (e.sinkage_m, e.sinkage_sigma_m, e.deflection_m,
                                              e.stiffness_n_per_m))
        assert all(math.isfinite(v) for v in o.innovation_position + o.innovation_velocity)


def test_loads_and_forces_are_looked_up_by_stamp(rig):
    """The load and the measured force at or before t (the oldest if all are later), the
    latest command whatever its stamp; 0 after force_timeout_s or with force_input none."""
    front, clock, stream = rig()
    assert front.load_at(T0_NS) == F_NOM                   # nominal before any
    t = T0_NS
    front.on_load(t, 1000.0)
    front.on_load(t + 10 * MS, 2000.0)
    front.on_load(t + 5 * MS, 9999.0)                      # older than the newest
    front.on_load(t + 20 * MS, 2e6)                        # impossible
    assert dict(front.rejections['load']) == {'out_of_order': 1, 'out_of_range': 1}
    assert front.load_at(t - MS) == 1000.0                  # the oldest known
    assert front.load_at(t + 9 * MS) == 1000.0
    assert front.load_at(t + 10 * MS) == 2000.0
    front.on_force('actuator_force', t, 1000.0)
    front.on_force('actuator_force', t + NS // 100, 1500.0)
    front.on_force('actuator_force', t + NS // 200, 1.0)    # out of order
    front.on_force('actuator_force', t + NS // 100, 2e6)    # out of range
    assert dict(front.rejections['actuator_force']) == {'out_of_order': 1, 'out_of_range': 1}
    assert front.values['force_input'] == 'measured'
    assert front.force_at(t + NS // 200) == 1000.0         # measured at or before t + 5 ms
    assert front.force_at(t + NS // 10) == 1500.0
    assert front.force_at(t + NS) == 0.0                   # older than the 0.5 s timeout
    front.set({'force_input': 'command'})
    assert front.force_at(t + NS // 10) == 0.0             # no command yet
    front.on_force('force', t + NS // 100, -2000.0)
    front.on_force('force', t, -2500.0)                    # the latest, though stamped earlier
    assert front.force_at(t + NS // 10) == -2500.0
    assert front.force_at(t + NS) == 0.0
    front.set({'force_input': 'none'})
    assert front.force_at(t + NS // 10) == 0.0
    front.set({'force_input': 'command'})
    assert front.force_at(t + NS // 10) == 0.0             # commands forgotten on leaving
    assert front.rejections['force']['out_of_order'] == 0
    assert front.status().values['force_input'] == 'command'


def test_the_prediction_applies_the_load_and_force_at_the_start_of_the_interval(rig):
    """Advancing to a stamp predicts with the load and force at the previous filter time."""
    front, clock, stream = rig()
    stream.feed(100)
    t0 = front.filter_time_ns
    front.on_force('actuator_force', t0, 3000.0)
    front.on_force('actuator_force', t0 + 2 * MS, 9000.0)   # after t0: not this interval
    calls = []
    predict = front.filter.predict
    front.filter.predict = lambda dt, load, force, contact: (
        calls.append((dt, load, force, contact)), predict(dt, load, force, contact))
    clock.t_ns = t0 + 5 * MS
    front.on_position('wheel', t0 + 5 * MS, [0.1, 0.0])
    assert calls == [(0.005, front.load_at(t0), 3000.0, True)]


def test_positions_older_than_the_history_are_rejected_and_equal_stamps_only_update(rig):
    # Every stamp published (publish_rate_hz 0): the repeated stamp's estimates go out again.
    front, clock, stream = rig(publish_rate_hz=0.0)
    stream.feed(50)
    t = front.filter_time_ns
    steps = front.filter._steps
    updates = front.filter.counters['updates']
    assert front.on_position('wheel', t, [front.filter.x[0], 0.0]) is not None   # both reported
    assert front.filter._steps == steps and front.filter.counters['updates'] == updates + 1
    stream.feed(100)
    t = front.filter_time_ns
    steps = front.filter._steps
    x = front.filter.x
    # history_length_s 0.5: 0.5 s back is still re-run, older is rejected untouched.
    assert front.on_position('wheel', t - NS // 2 - 1, [0.1, 0.0]) is None
    assert front.rejections['wheel']['older_than_history'] == 1
    assert front.filter_time_ns == t and front.late_measurements == 0
    np.testing.assert_array_equal(front.filter.x, x)
    # Before the first stamp of the filter (its initialisation): nothing to re-run from.
    front.set({'history_length_s': 5.0})
    assert front.on_position('wheel', T0_NS, [0.1, 0.0]) is None
    assert front.rejections['wheel']['older_than_history'] == 2
    front.set({'history_length_s': 0.0})                   # no re-runs at all
    assert front.on_position('wheel', t - MS, [0.1, 0.0]) is None
    assert front.rejections['wheel']['older_than_history'] == 3
    assert front.filter._steps == steps and front.late_measurements == 0


def test_estimates_wait_for_every_live_position_sensor(rig):
    front, clock, stream = rig()
    stream.feed(50)
    t = front.filter_time_ns + 5 * MS
    clock.t_ns = t
    assert front.on_position('wheel', t, [0.1, 0.0]) is None      # deflection still to come
    out = front.on_position('deflection', t, [0.05, 0.0])
    assert out is not None and out.stamp_ns == t
    # A sensor silent longer than sensor_timeout_s is not waited for.
    t += int(0.15 * NS)
    clock.t_ns = t
    out = front.on_position('wheel', t, [0.1, 0.0])
    assert out is not None and out.stamp_ns == t
    assert 'waiting' not in front.status().message


def test_initialisation_on_the_first_pair(rig):
    front, clock, stream = rig()
    assert not front.estimate_valid()
    assert front.status().message.startswith('waiting for wheel and deflection measurements')
    front.on_load(T0_NS, F_NOM)
    assert front.on_position('wheel', T0_NS, [0.15, 0.0]) is None
    assert front.filter_time_ns is None
    assert front.on_position('deflection', T0_NS + MS, [0.04, 0.0]) is None
    assert front.filter_time_ns == T0_NS + MS
    assert front.filter.x[1] == pytest.approx(0.11, abs=1e-12)
    assert front.filter.x[6] == pytest.approx(math.log(F_NOM / 0.11), abs=1e-9)


def test_silent_sensors_predict_only_then_invalid(rig):
    front, clock, stream = rig()
    stream.feed(400)
    last_sample = stream.t_ns
    sigma_before = stream.outputs[-1].estimate.sinkage_sigma_m
    later = []
    # Only the clock moves on: 0.3 s of silence -> predict-only, still valid ...
    for k in range(1, 16):
        clock.t_ns = last_sample + k * 20 * MS
        out = front.watch()
        later += [out] if out is not None else []
    assert len(later) == 10 and front.predict_only_steps == 10    # after 0.1 s of silence
    assert [o.stamp_ns for o in later] == [last_sample + k * 20 * MS for k in range(6, 16)]
    # Forecasts: the filter itself stays at its last measurement (late ones still fit in).
    assert front.filter_time_ns == last_sample
    assert later[-1].valid and later[-1].age_ns == 0
    # ... and the model's prediction (the sub-soil mode still rings) follows the truth
    # within three of its growing standard deviations.
    stream.step_plant((later[-1].stamp_ns - stream.t_ns) // MS)
    e = later[-1].estimate
    assert e.sinkage_sigma_m > sigma_before
    assert abs(e.sinkage_m - stream.plant.x[1]) < 3 * e.sinkage_sigma_m
    status = front.status()
    assert 'position sensors silent for 0.30 s (predict-only)' in status.message
    assert status.level == 'warn'
    # 0.7 s of silence: flagged invalid.
    clock.t_ns = last_sample + 35 * 20 * MS
    out = front.watch()
    assert not out.valid and not out.stiffness_valid and not front.estimate_valid()
    assert front.watch() is None                          # the clock has not moved
    assert 'silent' in front.status().message


def test_validity_of_the_stiffness_waits_for_its_convergence(rig):
    front, clock, stream = rig(valid_stiffness_rel_sigma=1e-4)
    stream.feed(100)
    assert stream.outputs[-1].valid and not stream.outputs[-1].stiffness_valid
    assert front.estimate_valid(stiffness=False) and not front.estimate_valid()
    front.set({'valid_stiffness_rel_sigma': 100.0})
    assert front.estimate_valid()


def test_pressure_is_low_passed_and_sets_the_tyre(rig):
    front, clock, stream = rig()
    stream.feed(60)
    t = stream.t_ns
    tyre = front.filter.config.tyre
    for k in range(1, 350):
        clock.t_ns = t + k * 10 * MS
        front.on_pressure(t + k * 10 * MS, 400e3)
    assert front.pressure_kpa == pytest.approx(400.0, abs=1.0)
    assert abs(front.applied_pressure_kpa - 400.0) < 1.0
    assert front.filter.elements.kt == pytest.approx(tyre.stiffness(front.applied_pressure_kpa))
    assert front.status().values['tyre_pressure_kpa'] == front.applied_pressure_kpa
    # One step of tau: 1 - 1/e of the way.
    before = front.pressure_kpa
    clock.t_ns = t + 349 * 10 * MS + NS // 2
    front.on_pressure(clock.t_ns, 300e3)
    assert front.pressure_kpa == pytest.approx(before + (1 - math.exp(-1)) * (300 - before),
                                               rel=1e-12)
    front.on_pressure(t + 3_500 * MS, 5e6)                  # impossible
    front.on_pressure(t + 3_400 * MS, 300e3)                # out of order
    assert front.rejections['pressure']['out_of_range'] == 1
    assert front.rejections['pressure']['out_of_order'] == 1


def test_reset_parameters_and_restart(rig):
    front, clock, stream = rig()
    stream.feed(100)
    assert front.reset() == 'estimator re-initialised: reset service'
    assert front.filter_time_ns is None and front.resets == 1
    assert front.filter.reinit_reasons.get('service') == 1
    stream.feed(20)
    assert front.filter_time_ns == stream.t_ns
    assert front.set({'accel_noise': 1.5, 'gate_chi2': 40.0}) is None
    assert front.filter.config.noise.accel_noise == 1.5
    assert front.filter.config.gating.gate_chi2 == 40.0
    assert front.set({'initial_log_stiffness_sigma': 2.0}) is None
    assert front.filter.config.initial_log_stiffness_sigma == 2.0
    assert front.filter_time_ns is not None
    # The filter undoes the low-pass the node applies, so it follows its time constant.
    assert front.filter.config.pressure_input_lag_s == DEFAULTS['pressure_time_constant_s']
    assert front.set({'pressure_time_constant_s': 1.25}) is None
    assert front.filter.config.pressure_input_lag_s == 1.25
    assert front.filter_time_ns is not None
    # A new nominal profile re-initialises the filter with its priors.
    line = front.set({'nominal_profile': 'lete_sand'})
    assert line == 'estimator re-initialised: nominal_profile changed'
    assert front.filter_time_ns is None and front.resets == 2
    assert front.filter.config.soil.name == 'lete_sand'


def test_cross_parameter_check_names_the_values():
    library = load_library(())
    assert check_values(DEFAULTS, library) is None
    reason = check_values(dict(DEFAULTS, sensor_timeout_s=0.6), library)
    assert reason == 'sensor_timeout_s = 0.6 must be below invalid_after_s = 0.5'
    reason = check_values(dict(DEFAULTS, nominal_profile='no_such_soil'), library)
    assert 'no_such_soil' in reason and 'paper_loose_sand' in reason


def test_diagnostics_values_and_problems(rig):
    front, clock, stream = rig()
    stream.feed(100)
    front.on_force('actuator_force', stream.t_ns, 0.0)
    for _ in range(10):
        front.callback_done(1e-4)
    status = front.status({'parameter_rejections': 2, 'last_parameter_rejection': 'why'})
    v = status.values
    keys = list(v)
    assert keys[:29] == [
        'valid', 'sinkage_m', 'sinkage_sigma_m', 'deflection_m', 'stiffness_n_per_m',
        'stiffness_sigma_n_per_m', 'mass_scale', 'q_scale', 'nis_window_mean', 'nis_state',
        'measurement_period_s', 'callback_us_mean', 'callback_us_max', 'callback_us_p99',
        'overruns', 'published', 'predict_only_steps', 'resets', 'estimate_age_s',
        'estimate_age_max_s', 'late_measurements', 'replayed_steps', 'history_entries',
        'decimated', 'airborne', 'lift_offs', 'touch_downs', 'airborne_measurements',
        'tyre_pressure_kpa']
    assert v['parameter_rejections'] == 2 and v['last_parameter_rejection'] == 'why'
    assert v['measurement_period_s'] == pytest.approx(0.005, rel=1e-9)
    assert v['callback_us_mean'] == pytest.approx(100.0, rel=1e-9)
    assert v['filter_updates'] == front.filter.counters['updates']
    assert v['force_input'] == 'measured' and v['force_input_n'] == 0.0
    assert v['wheel_received'] == 100 and v['force_received'] == 0
    assert status.level == 'ok', status.message
    # Overruns: a callback longer than half the measurement period.
    front.callback_done(0.003)
    # Silent inputs are named.
    clock.t_ns += int(0.2 * NS)
    status = front.status()
    assert status.values['overruns'] == 1 and status.level == 'warn'
    for words in ('1 callbacks longer than half the measurement period', 'load sensor silent',
                  'pressure sensor silent', 'actuator_force sensor silent',
                  'position sensors silent'):
        assert words in status.message, status.message
    front.set({'force_input': 'none'})
    assert 'actuator_force' not in front.status().message


def test_filter_events_once_per_report(rig):
    front, clock, stream = rig()
    assert front.filter_events() is None
    f = front.filter
    f.counters['model_change'] = f.counters.get('model_change', 0) + 2
    f.counters['stiffness_clamped'] = 1
    f.counters['updates'] = 99                             # not an event
    f.reinit_reasons['persistent_rejection'] = 2
    line = front.filter_events()
    assert line.startswith('estimator: filter_model_change +2, filter_stiffness_clamped +1, '
                           'reinit_persistent_rejection +2 since the last report; stiffness ')
    assert line.endswith(' mm') and 'N/m, sinkage' in line
    assert front.filter_events() is None
    assert set(LOGGED_EVENTS) >= {'model_change', 'stiffness_clamped'}
    # A replaced filter (new nominal profile) counts from zero again: nothing to report.
    front.set({'nominal_profile': 'lete_sand'})
    assert front.filter_events() is None
    front.filter.reinit_reasons['service'] = 1
    assert 'reinit_service +1' in front.filter_events()


# -- late and lagged measurements ------------------------------------------------------------
class LaggedStream(Stream):
    """The stream through a link whose latency (s, a function of the stamp; per sensor with
    ``skew``: extra latency of each position sensor) delays every message: delivered on the
    1 ms node clock, the silence watch called every 20 ms as by the node's timer; the skew
    applies from ``skew_from_s`` on)."""

    def __init__(self, front, clock, soil, latency, skew=None, skew_from_s=0.1, seed=0):
        super().__init__(front, clock, soil, seed)
        self.latency, self.skew, self.skew_from_s = latency, skew or {}, skew_from_s
        self.queue = []
        self.sequence = 0

    def run(self, seconds):
        """Sample every 5 ms for ``seconds``; deliver what is due each 1 ms."""
        front = self.front
        for _ in range(int(round(seconds * 200))):
            self.step_plant(5)
            t = self.t_ns
            x, r = self.plant.x, self.rng.normal
            lag = int(round(self.latency((t - T0_NS) / NS) * NS))
            skew = self.skew if (t - T0_NS) / NS >= self.skew_from_s else {}
            load = F_NOM if self.steps * 1e-3 >= 0.5 else 0.0
            msgs = [('wheel', [x[0] + r(0, 5e-4), x[3] + r(0, 0.01)]),
                    ('deflection', [x[0] - x[1] + r(0, 5e-4), x[3] - x[4] + r(0, 0.01)]),
                    ('load', load + r(0, 50.0)), ('force', 0.0)]
            for kind, value in msgs:
                due = t + lag + int(skew.get(kind, 0.0) * NS)
                self.queue.append((due, self.sequence, kind, t, value))
                self.sequence += 1
            self.queue.sort()
            for tick in range(1, 6):
                now = self.clock.t_ns = t - 5 * MS + tick * MS
                while self.queue and self.queue[0][0] <= now:
                    _, _, kind, stamp, value = self.queue.pop(0)
                    if kind == 'load':
                        front.on_load(stamp, value)
                    elif kind == 'force':
                        front.on_force('actuator_force', stamp, value)
                    else:
                        out = front.on_position(kind, stamp, value)
                        self.outputs += [out] if out is not None else []
                if now % (20 * MS) == 0:
                    out = front.watch()
                    self.outputs += [out] if out is not None else []


def stepped(t_s):
    """The latency of the system test: 0, then 0.15, 0.3 and 0.5 s from 3, 5 and 7 s on."""
    return 0.0 if t_s < 3.0 else 0.15 if t_s < 5.0 else 0.3 if t_s < 7.0 else 0.5


@pytest.mark.parametrize('cached', [False, True])
def test_a_late_measurement_re_runs_the_filter_to_the_in_order_result(rig, monkeypatch, cached):
    """Each deflection measurement delivered after the next stamp's wheel measurement (a
    swap, as a relay that reorders): each re-runs one stamp and the estimates are the
    in-order ones. The re-run repeats the same operations: exactly the same figures with the
    exact discretisation at every step; with the cached one (refreshed at other steps in a
    re-run, first-order corrected in between: error O(refresh_tolerance^2) = 1e-4 relative,
    core/estimator_model.py) 5e-4 on K (measured 1.9e-4) and 1 um on the sinkage."""
    if not cached:
        # Both ways into the cached discretisation (the filter's prediction uses propagate).
        for name in ('transition', 'propagate'):
            def exact(model, *args, _method=getattr(AugmentedModel, name)):
                model.clear_cache()
                return _method(model, *args)
            monkeypatch.setattr(AugmentedModel, name, exact)
    # Cached: 1e-4 relative on the 33 mm sinkage is 3.3 um (4 um allowed; 1.6 um measured
    # with the default damped sub-soil).
    rel, dz = (5e-4, 4e-6) if cached else (1e-12, 1e-15)
    ref_front, ref_clock, _ = rig()
    soil = ref_front.library['dry_sand_lll']
    ref = LaggedStream(ref_front, ref_clock, soil, lambda t: 0.0)
    ref.run(1.5)
    front, clock, _ = rig()
    stream = LaggedStream(front, clock, soil, lambda t: 0.0, skew={'deflection': 0.006})
    stream.run(1.5)
    late = 300 - 19 - 2         # stamped from 0.1 s on, but the two still in flight
    assert front.late_measurements == late and front.replayed_steps == late
    assert sum(front.rejections['deflection'].values()) == 0
    out = {o.stamp_ns: o for o in stream.outputs}
    assert len(out) == len(ref.outputs) - 2
    for o in ref.outputs[:-2]:
        e, r = out[o.stamp_ns].estimate, o.estimate
        assert e.stiffness_n_per_m == pytest.approx(r.stiffness_n_per_m, rel=rel)
        assert e.sinkage_m == pytest.approx(r.sinkage_m, abs=dz)
        assert e.sinkage_sigma_m == pytest.approx(r.sinkage_sigma_m, rel=100 * rel)
    assert {out[o.stamp_ns].age_ns for o in ref.outputs[30:-2]} == {6 * MS}


def test_latency_stepped_up_mid_run_keeps_the_estimates_valid_and_accurate(rig):
    """Latency 0 -> 0.15 -> 0.3 -> 0.5 s (every sensor, stamps kept): the estimates of every
    stamp still come out, >= 90 % valid over the run after the first second (only the
    forecasts of the gaps are invalid once a gap exceeds invalid_after_s), K within 5 % over
    the last 5 s, nothing rejected, and the age is reported."""
    front, clock, _ = rig('paper_loose_sand')
    stream = LaggedStream(front, clock, front.library['paper_loose_sand'], stepped)
    stream.run(10.0)
    out = [o for o in stream.outputs if o.stamp_ns >= T0_NS + NS]
    measured = [o for o in out if o.age_ns > 0 or o.stamp_ns <= front.filter_time_ns]
    assert len({o.stamp_ns for o in measured}) >= 0.99 * 9 * 200 - 100    # the 0.5 s in flight
    valid = sum(o.valid for o in out) / len(out)
    assert valid >= 0.9, valid
    k_true = stream.plant.soil_stiffness()
    last = [o for o in out if o.stamp_ns >= T0_NS + 5 * NS and o.age_ns > 0]
    errors = [abs(o.estimate.stiffness_n_per_m / k_true - 1.0) for o in last]
    assert len(last) > 800 and max(errors) < 0.05, max(errors)
    assert all(o.stiffness_valid for o in last)
    for sensor in ('wheel', 'deflection'):
        assert sum(front.rejections[sensor].values()) == 0, dict(front.rejections[sensor])
    assert last[-1].age_ns == pytest.approx(0.5 * NS, abs=2 * MS)
    status = front.status()
    assert status.values['estimate_age_s'] == pytest.approx(0.5, abs=0.002)
    assert 'estimates up to 0.50 s old (inputs lagged' in status.message
    assert front.status().values['estimate_age_max_s'] == 0.0        # since the last status


def test_sensors_with_different_latencies_re_run_within_the_history(rig):
    """The deflection 0.1 s later than the wheel: every stamp's estimate comes out when its
    deflection arrives, 0.1 s old, K within 3 % after 2.5 s; 0.6 s later (beyond the 0.5 s
    history) it would be rejected."""
    front, clock, _ = rig()
    stream = LaggedStream(front, clock, front.library['dry_sand_lll'], lambda t: 0.0,
                          skew={'deflection': 0.1})
    stream.run(2.5)
    assert front.replayed_steps >= 19 * front.late_measurements - 40
    out = stream.outputs
    stamps = [o.stamp_ns for o in out]
    assert stamps == sorted(stamps) and len(out) >= 0.98 * (500 - 20)
    assert all(o.age_ns == 100 * MS for o in out[18:])     # from 0.1 s on
    k_true = stream.plant.soil_stiffness()
    assert abs(out[-1].estimate.stiffness_n_per_m / k_true - 1.0) < 0.03
    assert out[-1].valid and out[-1].stiffness_valid


def test_estimates_go_out_at_their_own_rate_and_every_measurement_updates(rig):
    """publish_rate_hz 50 on the 200 Hz stream: every 4th stamp's estimates (4.5 ms of
    slack: half a measurement period), every measurement an update, the same filter."""
    ref_front, _, ref = rig()
    ref.feed(200)
    front, clock, stream = rig(publish_rate_hz=50.0)
    stream.feed(200)
    stamps = [o.stamp_ns for o in stream.outputs]
    assert len(stamps) >= 48 and set(np.diff(stamps)[2:]) == {20 * MS}
    assert front.decimated == len(ref.outputs) - len(stamps)
    # The first pair initialises the filter: 199 stamps of two updates.
    assert front.filter.counters['updates'] == ref_front.filter.counters['updates'] == 398
    np.testing.assert_array_equal(front.filter.x, ref_front.filter.x)
    assert front.status().values['decimated'] == front.decimated


def feed_1khz(front, clock, soil, n, seed=3):
    """n stamps of a 1 kHz stream (wheel, deflection, load, force) at the node-clock time of
    their stamps; returns the outputs."""
    plant, rng = Plant(PlantConfig(soil=soil)), np.random.default_rng(seed)
    r, out = rng.normal, []
    for k in range(n):
        plant.step(1e-3, F_NOM, 0.0)
        x, t = plant.x, T0_NS + (k + 1) * MS
        clock.t_ns = t
        front.on_load(t, F_NOM + r(0, 50.0))
        front.on_force('actuator_force', t, 0.0)
        for sensor, z in (('wheel', [x[0] + r(0, 5e-4), x[3] + r(0, 0.01)]),
                          ('deflection', [x[0] - x[1] + r(0, 5e-4), x[3] - x[4] + r(0, 0.01)])):
            o = front.on_position(sensor, t, z)
            if o is not None:
                out.append(o)
    return out


def test_by_default_1khz_sensors_give_200hz_estimates_and_every_measurement_updates(profiles):
    """The default publish_rate_hz (200 Hz) on a 1 kHz stream: every 5th stamp's estimates,
    5 ms apart; the filter takes every measurement (2 updates per stamp, the same state as
    with every stamp published); the counters on /diagnostics add up."""
    soil = profiles['dry_sand_lll']
    assert DEFAULTS['publish_rate_hz'] == 200.0
    runs = {}
    for rate in (DEFAULTS['publish_rate_hz'], 0.0):
        clock = Clock()
        front = EstimatorFrontEnd(dict(DEFAULTS, publish_rate_hz=rate), load_library(()),
                                  clock)
        runs[rate] = front, feed_1khz(front, clock, soil, 1000)
    front, out = runs[200.0]
    every_front, every = runs[0.0]
    assert len(every) == 999                 # one per stamp after the initialising one
    stamps = [o.stamp_ns for o in out]
    assert len(stamps) == 200 and set(np.diff(stamps)) == {5 * MS}
    assert front.decimated == 999 - 200 and every_front.decimated == 0
    # Every measurement updated the filter: the same filter as when every stamp goes out.
    assert front.filter.counters['updates'] == every_front.filter.counters['updates'] == 1998
    np.testing.assert_array_equal(front.filter.x, every_front.filter.x)
    by_stamp = {o.stamp_ns: o for o in every}
    for o in out:                            # a published stamp's estimates are the same
        assert o.estimate.sinkage_m == by_stamp[o.stamp_ns].estimate.sinkage_m
        assert o.nis == by_stamp[o.stamp_ns].nis and o.valid
    values = front.status().values
    assert values['published'] == 200 and values['decimated'] == 799
    assert values['wheel_received'] == values['deflection_received'] == 1000
    assert values['load_received'] == values['actuator_force_received'] == 1000
    assert values['measurement_period_s'] == pytest.approx(1e-3, rel=1e-6)


# -- the lifted phase and the Bekker law ---------------------------------------------------
def thrown_run(front, clock, soil, seconds=3.0, seed=1):
    """A unilateral-contact plant at its static state under the nominal load, thrown up by
    fa = 3 F for 40 ms from 1.5 s (test/core/test_contact.py's case; the measured actuator
    force says so), sampled at 200 Hz; returns [(output, truth Zs, plant in contact)]."""
    cfg = PlantConfig(soil=soil, contact='unilateral')
    plant = Plant(cfg, x0=model.static_state(cfg.nominal_elements(), F_NOM))
    rng, r = np.random.default_rng(seed), None
    r = rng.normal
    out, steps = [], 0
    for _ in range(int(seconds * 200)):
        for _ in range(5):
            fa = 3.0 * F_NOM if 1.5 <= steps * 1e-3 < 1.54 else 0.0
            plant.step(1e-3, F_NOM, fa)
            steps += 1
        x, t = plant.x, T0_NS + steps * MS
        clock.t_ns = t
        front.on_load(t, F_NOM + r(0, 50.0))
        front.on_force('actuator_force', t, fa)
        for sensor, z in (('wheel', [x[0] + r(0, 5e-4), x[3] + r(0, 0.01)]),
                          ('deflection', [x[0] - x[1] + r(0, 5e-4), x[3] - x[4] + r(0, 0.01)])):
            o = front.on_position(sensor, t, z)
            if o is not None:
                out.append((o, x[1], plant.in_contact, plant.soil_stiffness()))
    return out, plant


def test_an_airborne_wheel_is_flagged_and_the_stiffness_recovers(rig):
    """Thrown up for ~35 ms: every estimate stamped in flight is flagged invalid (the
    filter predicts with its airborne model and holds ln K); without the gate
    (lift_off_gap_m 0) the estimates in flight are flagged valid with K up to 16 % off
    (measured; asserted: more than twice the 5 % the gated run keeps after landing; the
    stiffness itself was flagged by the pulse's model change). The
    sinkage is still tracked within 3 mm in flight; from 0.6 s after the touch-down
    (measured 0.37 s) K is valid and within 5 %."""
    front, clock, _ = rig('paper_loose_sand')
    out, plant = thrown_run(front, clock, front.library['paper_loose_sand'])
    flight = [o for o, _, contact, _ in out if not contact]
    assert len(flight) >= 5 and not any(o.valid or o.stiffness_valid for o in flight)
    assert max(abs(o.estimate.sinkage_m - zs) for o, zs, c, _ in out if not c) < 3e-3
    assert front.lift_offs == 1 and front.touch_downs == 1 and plant.lift_offs == 1
    landing = min(o.stamp_ns for o, _, c, _ in out if not c) + 40 * MS
    late = [(o, k) for o, _, _, k in out if o.stamp_ns >= landing + 6 * NS // 10]
    assert all(o.valid and o.stiffness_valid for o, _ in late)
    assert max(abs(o.estimate.stiffness_n_per_m / k - 1.0) for o, k in late) < 0.05
    # Without the gate: valid estimates in flight, K far off.
    front, clock, _ = rig('paper_loose_sand', lift_off_gap_m=0.0)
    out, _ = thrown_run(front, clock, front.library['paper_loose_sand'])
    bad = [abs(o.estimate.stiffness_n_per_m / k - 1.0) for o, _, c, k in out
           if not c and o.valid]
    assert front.lift_offs == 0 and bad and max(bad) > 0.1


def pressure_run(front, clock, soil, seconds, p1=276.0, p2=226.0, t_step=3.0, seed=4):
    """The pressure plant at its static state under the nominal load; the CTIS steps from
    p1 to p2 kPa at t_step (10 kPa/s); sensors at 200 Hz, the pressure at 20 Hz (1 kPa)."""
    plant = Plant(PlantConfig(soil=soil, kind='pressure', pressure_kpa=p1,
                              nominal_load_n=F_NOM))
    plant.patch_deflection_m = plant.static_patch_deflection(F_NOM)
    plant.x = plant.static_state(F_NOM)
    r = np.random.default_rng(seed).normal
    steps = 0
    for k in range(int(seconds * 200)):
        for _ in range(5):
            plant.step(1e-3, F_NOM, 0.0, p1 if steps * 1e-3 < t_step else p2)
            steps += 1
        x, t = plant.x, T0_NS + steps * MS
        clock.t_ns = t
        front.on_load(t, F_NOM + r(0, 50.0))
        front.on_force('actuator_force', t, 0.0)
        if k % 10 == 0:
            front.on_pressure(t, 1e3 * (plant.pressure_kpa + r(0, 1.0)))
        front.on_position('wheel', t, [x[0] + r(0, 5e-4), x[3] + r(0, 0.01)])
        front.on_position('deflection', t, [x[0] - x[1] + r(0, 5e-4), x[3] - x[4] + r(0, 0.01)])
    return plant


@pytest.mark.parametrize('name', ['dry_sand_lll', 'sandy_loam_michigan_11'])
def test_bekker_law_from_steady_sinkage_predicts_other_pressures(rig, name):
    """Issue 17 online: the pressure plant's CTIS steps 276 -> 226 kPa (50 kPa): n is the
    nominal profile's (flagged) before, identified after; the predicted steady sinkage at
    100-700 kPa is within 10 % of the plant's own static sinkage."""
    front, clock, _ = rig('paper_loose_sand')
    soil = front.library[name]
    plant = pressure_run(front, clock, soil, 2.5)
    before = front.bekker.estimate()
    assert before.samples >= 20 and not before.n_identified
    assert before.n == front.library['paper_loose_sand'].n
    plant = pressure_run(front, clock, soil, 25.0)
    b = front.bekker.estimate()
    assert b.n_identified and b.k_valid and b.pressure_span_kpa >= 45.0, b
    ctis = plant.config.ctis
    ps = np.linspace(ctis.pressure_min_kpa, ctis.pressure_max_kpa, 31)
    # The truth: the static sinkage of the same plant built at each pressure.
    truth = np.array([Plant(replace(plant.config, pressure_kpa=p)).static_state(F_NOM)[1]
                      for p in ps])
    error = np.max(np.abs(front.bekker.fit.predict_sinkage_m(ps, F_NOM) / truth - 1.0))
    assert error <= 0.10, (name, error, b)
    assert front.take_bekker() is not None and front.take_bekker() is None


def test_the_filter_models_the_plants_subsoil_damper(rig):
    """subsoil_damping (default: core.soil.IdentificationOptions()'s) gives the filter's model
    the plant's Css; with 'lysmer' on a lysmer plant it tracks as on the paper's (K within
    3 % after 2.5 s)."""
    front, clock, _ = rig()
    assert front.values['subsoil_damping'] == IdentificationOptions().subsoil_damping
    options = IdentificationOptions(subsoil_damping='lysmer')
    front, clock, stream = rig('dry_sand_lll', subsoil_damping='lysmer')
    css = front.filter.model.nominal_elements.css
    stream.plant = Plant(PlantConfig(soil=front.library['dry_sand_lll'], options=options))
    assert css > 0.0 and css == pytest.approx(identify(
        front.library['paper_loose_sand'], front.filter.config.tyre, 276.0, F_NOM,
        options).elements.css, rel=1e-12)
    stream.feed(500)
    last = stream.outputs[-1]
    assert last.stiffness_valid
    assert abs(last.estimate.stiffness_n_per_m / stream.plant.soil_stiffness() - 1.0) < 0.03


# -- bursts: receive() queues, the outputs are those of handling each message at once -------
def link_1khz(soil, seconds, seed=5):
    """The messages of a 1 kHz stream (wheel, deflection, load, actuator force; pressure at
    100 Hz) as a link delivers them, [(arrival ns, topic, stamp ns, value)], in arrival
    order, with ('watch', arrival) every 20 ms and a parameter change and a reset: each
    message 0.3 ms after its stamp; every 97th deflection 3.2 ms late (a re-run), every
    53rd wheel lost, one non-finite wheel; the position sensors silent for 0.15 s from 1.2 s
    (forecasts); every message 40 ms late from 1.6 s (a latency step); publish_rate_hz 100
    from 1.0 s, a reset at 1.8 s."""
    plant, rng = Plant(PlantConfig(soil=soil)), np.random.default_rng(seed)
    r, events = rng.normal, []
    for k in range(int(seconds * 1000)):
        plant.step(1e-3, F_NOM, 0.0)
        x, t = plant.x, T0_NS + (k + 1) * MS
        lag = 300_000 + (40 * MS if t >= T0_NS + 1600 * MS else 0)
        silent = T0_NS + 1200 * MS <= t < T0_NS + 1350 * MS
        msgs = [('load', F_NOM + r(0, 50.0)), ('actuator_force', 0.0)]
        if k % 10 == 0:
            msgs.append(('pressure', 276e3 + r(0, 1e3)))
        wheel = [x[0] + r(0, 5e-4), x[3] + r(0, 0.01)]
        deflection = [x[0] - x[1] + r(0, 5e-4), x[3] - x[4] + r(0, 0.01)]
        if not silent:
            if k % 53:
                msgs.append(('wheel', [math.nan, 0.0] if k == 700 else wheel))
            msgs.append(('deflection', deflection))
        for i, (topic, value) in enumerate(msgs):
            late = 3_200_000 if topic == 'deflection' and k % 97 == 0 else 0
            events.append((t + lag + late + i, topic, t, value))
        if (k + 1) % 20 == 0:
            events.append((t + 500_000, 'watch', None, None))
    events.append((T0_NS + 1000 * MS + 600_000, 'set', None, {'publish_rate_hz': 100.0}))
    events.append((T0_NS + 1800 * MS + 600_000, 'reset', None, None))
    events.sort(key=lambda e: e[0])
    return events


def run_link(front, clock, events, bursts):
    """Deliver the events: each message handled at once (``on_*``) or through
    :meth:`EstimatorFrontEnd.receive`, the watch after a flush as the node does; returns
    [(event index, what it gave out)] and the largest queue seen."""
    given, largest = [], 0
    handlers = {'load': front.on_load, 'pressure': front.on_pressure,
                'actuator_force': partial(front.on_force, 'actuator_force'),
                'wheel': partial(front.on_position, 'wheel'),
                'deflection': partial(front.on_position, 'deflection')}
    for i, (arrival, topic, stamp, value) in enumerate(events):
        clock.t_ns = arrival
        error = 'non_finite' if topic == 'wheel' and not math.isfinite(value[0]) else None
        value = None if error else value
        if topic == 'watch':
            out = (front.flush() if bursts else []) + [front.watch()]
        elif topic == 'set':
            out = (front.flush() if bursts else []) + [front.set(value)]
        elif topic == 'reset':
            out = (front.flush() if bursts else []) + [front.reset()]
        elif bursts:
            out = front.receive(topic, stamp, value, error)
        else:
            out = [handlers[topic](stamp, value, error)]
        largest = max(largest, front.queued)
        bekker = front.take_bekker()
        while bekker is not None:
            out.append(bekker)
            bekker = front.take_bekker()
        given += [(i, o) for o in out if o is not None]
    return given, largest


def plain(thing):
    """An output (or a Bekker estimate, a log line) as nested plain values, arrays as
    their bytes: equal only if bit for bit the same."""
    if isinstance(thing, np.ndarray):
        return (thing.dtype.str, thing.shape, thing.tobytes())
    if hasattr(thing, '__dataclass_fields__'):
        return (type(thing).__name__,) + tuple(
            plain(getattr(thing, f)) for f in thing.__dataclass_fields__)
    if isinstance(thing, (tuple, list)):
        return tuple(plain(v) for v in thing)
    return thing


def test_bursts_give_out_the_same_numbers_at_the_same_messages(profiles):
    """The same link through receive() (queued, handled in bursts) and through the on_*
    methods (each message at once): the same outputs, forecasts, Bekker estimates and
    log lines, bit for bit, each given out by the same message (a due stamp's estimates are
    not held back); the same counters; and the queue did hold messages (four stamps of the
    four streams before a 200 Hz output)."""
    events = link_1khz(profiles['dry_sand_lll'], 2.5)
    runs = {}
    for bursts in (False, True):
        clock = Clock()
        front = EstimatorFrontEnd(DEFAULTS, load_library(()), clock)
        runs[bursts] = front, run_link(front, clock, events, bursts)
    (at_once, (given_at_once, _)), (burst, (given, largest)) = runs[False], runs[True]

    def split(pairs):
        bekker = [(i, o) for i, o in pairs if isinstance(o, BekkerEstimate)]
        return [(i, plain(o)) for i, o in pairs if not isinstance(o, BekkerEstimate)], bekker
    (outputs, bekker), (outputs_at_once, bekker_at_once) = split(given), split(given_at_once)
    assert outputs == outputs_at_once
    kinds = Counter(type(o).__name__ for _, o in given)
    assert kinds['Output'] > 300 and kinds['str'] == 1, kinds        # the reset's line
    # A Bekker sample of a stamp not due for publication is taken in the burst: the same
    # estimates, given out at most an output period (10 ms at 100 Hz) later.
    assert [plain(o) for _, o in bekker] == [plain(o) for _, o in bekker_at_once]
    assert len(bekker) >= 20
    for (i, _), (j, _) in zip(bekker, bekker_at_once):
        assert 0 <= events[i][0] - events[j][0] <= 11 * MS
    assert at_once.late_measurements > 10 and at_once.predict_only_steps >= 2
    assert at_once.rejections['wheel']['non_finite'] == 1
    assert largest >= 16 and at_once.queued == 0
    skip = ('callback_us_mean', 'callback_us_max', 'callback_us_p99')
    a, b = at_once.status().values, burst.status().values
    assert {k: v for k, v in a.items() if k not in skip} == \
        {k: v for k, v in b.items() if k not in skip}
    np.testing.assert_array_equal(at_once.filter.x, burst.filter.x)
    np.testing.assert_array_equal(at_once.filter.P, burst.filter.P)


def test_what_receive_holds_back_and_what_it_handles_at_once(profiles):
    """At 200 Hz on a 1 kHz stream a position measurement waits unless it is the last of a
    stamp that is due or precedes the due one: the queue holds the stamps between (15
    messages at most) and each due stamp's estimates come out of its own last measurement;
    with every stamp published (publish_rate_hz 0) the wheel waits for its stamp's
    deflection (3 at most: a load, a force and the wheel); no message waits once MAX_QUEUED
    are queued; a burst's callback time is recorded per measurement."""
    soil = profiles['dry_sand_lll']
    for rate, largest in ((200.0, 15), (0.0, 3)):
        clock = Clock()
        front = EstimatorFrontEnd(dict(DEFAULTS, publish_rate_hz=rate), load_library(()),
                                  clock)
        plant, r = Plant(PlantConfig(soil=soil)), np.random.default_rng(3).normal
        seen, out = [], []
        for k in range(100):
            plant.step(1e-3, F_NOM, 0.0)
            x, t = plant.x, T0_NS + (k + 1) * MS
            clock.t_ns = t
            for topic, value in (('wheel', [x[0] + r(0, 5e-4), x[3] + r(0, 0.01)]),
                                 ('deflection', [x[0] - x[1] + r(0, 5e-4),
                                                 x[3] - x[4] + r(0, 0.01)]),
                                 ('load', F_NOM + r(0, 50.0)), ('actuator_force', 0.0)):
                given = front.receive(topic, t, value)
                out += [(topic, t, o.stamp_ns) for o in given]
                seen.append(front.queued)
        assert max(seen[40:]) == largest, rate
        stamps = [o[2] for o in out]
        assert len(out) == (20 if rate else 99) and set(np.diff(stamps)) == {
            (5 if rate else 1) * MS}
        assert all(topic == 'deflection' and t == stamp for topic, t, stamp in out)
        front.flush()
        assert front.handled() == 200 and front.handled() == 0 and front.queued == 0
    t = front.filter_time_ns
    for k in range(MAX_QUEUED - 1):
        front.receive('load', t + MS, F_NOM)
    assert front.queued == MAX_QUEUED - 1
    assert front.receive('load', t + MS, F_NOM) == [] and front.queued == 0
    n = len(front.callback_us)
    front.callback_done(0.0048, 8)
    front.callback_done(0.001, 0)                      # queued only: not recorded
    assert list(front.callback_us)[n:] == [pytest.approx(600.0)] and front.overruns == 1
