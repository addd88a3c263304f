"""The controller's loop logic without DDS: a clock the test sets, values in, actions out.

Gains Kp 1e5, Ki 1e6, Kd 0 (the reference loop (PI) of doc/model.md §6) give closed forms:
the first step after the safe state outputs 0 N (bumpless), each later one adds Ki e dt;
e = -0.06 m below.
"""

import pytest

from tyre_soil_ros.loop.controller import (ControllerLoop, Event, NS, Output, PAIR_BUFFER,
                                           REASONS, validate)
from tyre_soil_ros.schemas.controller import SCHEMA

MS = 1_000_000
T0 = 1_000 * NS
LOAD = 16_929.0
SINK, DEFL = 0.10, 0.04
E = DEFL - SINK                        # deflection mode: e = delta - Zs = -0.06 m
KI = 1e6
#: Indices in interfaces.CONTROLLER_STATE_NAMES (interfaces imports ROS messages).
ERROR, P_TERM, OUTPUT, PRESSURE, SAFE, TARGET = 0, 1, 5, 6, 8, 10
GAINS = {'kp': 1e5, 'ki': KI, 'kd': 0.0, 'watchdog_period_s': 0.05,
         'estimate_timeout_s': 0.2}


class Plant:
    """Whether the plant's command subscriber is matched (the node asks its publisher)."""

    def __init__(self):
        self.listening = True
        self.asked = []

    def __call__(self, actuation):
        self.asked.append(actuation)
        return self.listening


def make_loop(plant=None, **overrides):
    values = {p.name: p.default for p in SCHEMA}
    values.update(GAINS)
    values.update(overrides)
    return ControllerLoop(values, plant_listening=plant or Plant())


def outputs(actions):
    return [a for a in actions if isinstance(a, Output)]


def events(actions):
    return [a for a in actions if isinstance(a, Event)]


def pair(loop, stamp_ns, sink=SINK, defl=DEFL, now_ns=None, valid=True, load=LOAD):
    """A load and an estimate pair (deflection first) received at ``now_ns`` (default: the
    stamp); the actions of both estimates."""
    now = stamp_ns if now_ns is None else now_ns
    loop.load(load, now)
    actions = loop.estimate('deflection', stamp_ns, defl, valid, 'wheel', now)
    return actions + loop.estimate('sinkage', stamp_ns, sink, valid, 'wheel', now)


def answer(loop, stamp_ns, **kw):
    """The one command answering the pair stamped ``stamp_ns``."""
    out = outputs(pair(loop, stamp_ns, **kw))
    assert len(out) == 1 and out[0].stamp_ns == stamp_ns, out
    return out[0]


def closed(loop, t):
    """Close the loop with a first pair at ``t`` (0 N) and return the command."""
    out = answer(loop, t)
    assert not loop.safe and out.force_n == pytest.approx(0.0, abs=1e-9)
    return out


# -- answering estimates -------------------------------------------------------------------
def test_commands_answer_estimates_with_their_stamp_and_the_pi_closed_form():
    loop = make_loop()
    # Start-up: safe; the watchdog outputs the hold: zero force, no pressure command until
    # the tyre pressure is known (a blind nominal would be a jump).
    hold = outputs(loop.watchdog(T0 + 60 * MS))
    assert len(hold) == 1 and hold[0].stamp_ns == T0 + 60 * MS
    assert hold[0].force_n == 0.0 and not hold[0].publish_pressure
    assert hold[0].state_values[SAFE] == 1.0 and len(hold[0].state_values) == 11
    assert loop.safe_reason == 'no_estimate'
    # A measured tyre pressure becomes the held one (clamped to the CTIS range).
    assert loop.pressure(276.0) == []
    assert loop.pressure_known
    hold = outputs(loop.watchdog(T0 + 100 * MS))[0]
    assert hold.publish_pressure and hold.pressure_kpa == 276.0
    stamps = [T0 + 100 * MS + k * 10 * MS for k in range(3)]
    out = [answer(loop, s) for s in stamps]
    forces = [o.force_n for o in out]
    # u1 = 0 (bumpless from the safe zero); u2 = Ki e dt1 (dt1 = the watchdog period: no
    # history); u3 = u2 + Ki e dt.
    assert forces[0] == pytest.approx(0.0, abs=1e-9)
    assert forces[1] == pytest.approx(KI * E * 0.05, rel=1e-9)
    assert forces[2] == pytest.approx(KI * E * (0.05 + 0.01), rel=1e-9)
    # Negative force -> lower equivalent pressure, rate-limited at 10 kPa/s.
    p = [o.pressure_kpa for o in out]
    assert p[0] == pytest.approx(276.0)
    assert 276.0 - 10.0 * 0.01 * 2 - 1e-9 <= p[2] < p[1] < 276.0
    assert all(o.publish_pressure and o.frame == 'wheel' for o in out)
    state = out[-1].state_values
    assert state[SAFE] == 0.0 and state[ERROR] == pytest.approx(E)
    assert state[OUTPUT] == forces[2] and state[PRESSURE] == pytest.approx(p[2] * 1e3)
    assert state[P_TERM] == pytest.approx(1e5 * E) and state[TARGET] == 0.0
    assert loop.updates == 3 and loop.last_force == forces[2]


def test_leaving_the_safe_state_is_logged_and_a_valid_estimate_makes_the_pressure_known():
    loop = make_loop()
    actions = pair(loop, T0)
    assert [e.level for e in events(actions)] == ['info']
    assert 'leaving the safe state (no_estimate)' in events(actions)[0].text
    assert loop.pressure_known and outputs(actions)[0].publish_pressure
    assert loop.safe_reason == '' and loop.safe_entries == 0


def test_the_frame_of_the_sinkage_estimate_or_frame_id():
    loop = make_loop()
    loop.estimate('deflection', T0, DEFL, True, 'other', T0)
    assert outputs(loop.estimate('sinkage', T0, SINK, True, 'hub', T0))[0].frame == 'hub'
    loop.estimate('deflection', T0 + 10 * MS, DEFL, True, '', T0 + 10 * MS)
    out = outputs(loop.estimate('sinkage', T0 + 10 * MS, SINK, True, '', T0 + 10 * MS))
    assert out[0].frame == 'wheel'
    assert outputs(loop.enter_safe('flagged_invalid', T0 + 20 * MS))[0].frame == 'wheel'


# -- pairing ---------------------------------------------------------------------------------
def test_interleaved_estimate_topics_still_pair():
    """Sinkage k, sinkage k+1, then deflection k, deflection k+1 (the two topics' callbacks
    interleaved on a busy machine): both stamps are answered, in order."""
    loop = make_loop()
    t = T0 + 10 * MS
    closed(loop, t)
    stamps = [t + 5 * MS, t + 10 * MS]
    for s in stamps:
        assert loop.estimate('sinkage', s, SINK, True, 'wheel', stamps[1]) == []
    assert len(loop.estimates['sinkage']) == 3
    answered = [o.stamp_ns for s in stamps
                for o in outputs(loop.estimate('deflection', s, DEFL, True, 'wheel',
                                               stamps[1]))]
    assert answered == stamps and loop.updates == 3
    assert loop.rejections['stamp_not_increasing'] == 0


def test_a_partner_is_found_within_the_pair_buffer_only():
    loop = make_loop()
    t = T0
    closed(loop, t)
    stamps = [t + (k + 1) * MS for k in range(PAIR_BUFFER + 1)]
    for s in stamps:
        loop.estimate('sinkage', s, SINK, True, 'wheel', s)
    # The oldest sinkage estimate fell out of the buffer: its deflection finds no partner.
    assert loop.estimate('deflection', stamps[0], DEFL, True, 'wheel', stamps[-1]) == []
    out = outputs(loop.estimate('deflection', stamps[1], DEFL, True, 'wheel', stamps[-1]))
    assert [o.stamp_ns for o in out] == [stamps[1]]


def test_stamps_within_the_tolerance_pair_and_the_newer_one_is_answered():
    loop = make_loop(stamp_tolerance_s=0.0005)
    closed(loop, T0)
    t = T0 + 10 * MS
    loop.estimate('deflection', t, DEFL, True, 'wheel', t)
    out = outputs(loop.estimate('sinkage', t + 500_000, SINK, True, 'wheel', t + MS))
    assert [o.stamp_ns for o in out] == [t + 500_000]                 # 0.5 ms: a pair
    t += 10 * MS
    loop.estimate('deflection', t, DEFL, True, 'wheel', t)
    assert loop.estimate('sinkage', t + 500_001, SINK, True, 'wheel', t + MS) == []


def test_older_or_repeated_stamps_are_not_answered():
    loop = make_loop()
    closed(loop, T0 + 20 * MS)
    assert outputs(pair(loop, T0 + 20 * MS)) == []                    # the same: ignored
    assert loop.rejections['stamp_not_increasing'] == 0
    assert outputs(pair(loop, T0 + 10 * MS, now_ns=T0 + 20 * MS)) == []
    assert loop.rejections['stamp_not_increasing'] == 1               # the pair, once
    assert loop.last_rejection.startswith('stamp_not_increasing: ')
    assert loop.updates == 1


def test_dt_is_the_stamp_difference_or_the_watchdog_period_after_a_gap():
    """Forward Euler: the output of step k integrates the dt of steps 1..k-1."""
    loop = make_loop(kp=0.0, force_rate_limit_n_per_s=1e9)          # u = Ki e sum(dt)
    stamps = [T0, T0 + 30 * MS]
    stamps.append(stamps[-1] + 201 * MS)      # a gap longer than estimate_timeout_s
    stamps.append(stamps[-1] + 200 * MS)      # exactly the timeout: the stamp difference
    stamps.append(stamps[-1] + 10 * MS)
    forces = [answer(loop, s).force_n for s in stamps]
    # dt: 0.05 (first step: the watchdog period), 0.03, 0.05 (after the gap), 0.2.
    sums = [0.0, 0.05, 0.08, 0.13, 0.33]
    assert forces == [pytest.approx(KI * E * x, rel=1e-9, abs=1e-9) for x in sums]


def test_target_mode_needs_only_the_sinkage_estimate():
    loop = make_loop(mode='target', target_sinkage_m=0.09, kp=0.0)
    out = outputs(loop.estimate('sinkage', T0, SINK, True, 'wheel', T0))
    assert len(out) == 1 and out[0].state_values[TARGET] == 1.0
    assert out[0].state_values[ERROR] == pytest.approx(0.09 - SINK)
    # A deflection estimate alone answers nothing; the next sinkage one does.
    assert loop.estimate('deflection', T0 + 10 * MS, DEFL, True, 'wheel', T0 + 10 * MS) == []
    out = outputs(loop.estimate('sinkage', T0 + 10 * MS, SINK, True, 'wheel', T0 + 10 * MS))
    assert out[0].force_n == pytest.approx(KI * (0.09 - SINK) * 0.05, rel=1e-9)


# -- safe state and watchdog ---------------------------------------------------------------
@pytest.mark.parametrize('actuation', ['force', 'pressure'])
def test_safe_state_within_timeout_plus_period_and_bumpless_resume(actuation):
    loop = make_loop(actuation=actuation)
    if actuation == 'pressure':
        loop.pressure(276.0)
    period = 50 * MS
    t = T0 + 100 * MS
    for k in range(5):
        t = T0 + 100 * MS + k * 10 * MS
        out = answer(loop, t)
        loop.watchdog(t)                                  # a tick between estimates
    last_valid = t
    held = out.pressure_kpa
    assert held < 276.0
    # The rule: stale once the last valid estimate is more than the timeout old.
    assert loop.watchdog(last_valid + 200 * MS) == [] and not loop.safe
    # Watchdog ticks every period: the safe state within timeout + one period.
    tick = last_valid - last_valid % period + period
    entered = None
    while tick < last_valid + NS:
        actions = loop.watchdog(tick)
        if loop.safe:
            entered = tick
            break
        assert actions == []
        tick += period
    assert 200 * MS < entered - last_valid <= 200 * MS + period
    assert loop.safe_reason == 'stale_estimate' and loop.safe_entries == 1
    assert [e.level for e in events(actions)] == ['warning']
    assert 'safe state: stale_estimate' in events(actions)[0].text
    hold = outputs(actions)[0]
    assert hold.stamp_ns == entered and hold.force_n == 0.0
    assert hold.pressure_kpa == pytest.approx(held) and hold.state_values[SAFE] == 1.0
    # While safe each tick outputs the hold again (the plant's command watchdog keeps it).
    again = loop.watchdog(entered + period)
    assert events(again) == [] and outputs(again)[0].pressure_kpa == pytest.approx(held)
    status = loop.status(entered + period)
    assert status.level == 'warn' and 'stale_estimate' in status.message
    # Valid estimates return. Force actuation: the force continues from the safe zero and
    # the pressure moves from the hold at its rate limit (10 kPa/s over the first dt, the
    # watchdog period). Pressure actuation: the PID restarts at the force equivalent of the
    # held pressure, so the pressure continues exactly from the hold.
    t = entered + period + 10 * MS
    out = answer(loop, t)
    if actuation == 'pressure':
        assert out.pressure_kpa == pytest.approx(held, abs=1e-6)
    else:
        assert out.force_n == pytest.approx(0.0, abs=1e-9)
        assert abs(out.pressure_kpa - held) <= 10.0 * 0.05 + 1e-9
    out = answer(loop, t + 10 * MS)
    assert abs(out.pressure_kpa - held) <= 10.0 * 0.05 + 1e-9
    assert not loop.safe and loop.safe_entries == 1


@pytest.mark.parametrize('actuation', ['force', 'pressure'])
def test_lagged_estimates_keep_the_loop_closed_and_their_stop_holds_it(actuation):
    """Liveness is judged on arrival: estimates arriving 0.3 s after their stamps (a lagging
    sensor link the estimator re-runs from its history) are answered, at the stamp
    differences, and the watchdog never holds while they keep arriving; once they stop, the
    safe state comes within estimate_timeout_s + one watchdog period of the last arrival.
    Which ages are answered is max_estimate_age_s (0: by actuation)."""
    from tyre_soil_ros.schemas.controller import AUTO_MAX_ESTIMATE_AGE_S
    loop = make_loop(actuation=actuation)
    loop.pressure(276.0)
    assert loop.max_age_ns('estimate') == AUTO_MAX_ESTIMATE_AGE_S[actuation] * NS
    assert make_loop(actuation=actuation, max_estimate_age_s=0.4).max_age_ns('estimate') \
        == 400 * MS
    lag, period = 300 * MS, 50 * MS
    t = T0
    closed(loop, t)
    for k in range(1, 13):                     # 0.3 s of estimates at 40 Hz, 0.3 s late
        t = T0 + k * 25 * MS
        out = answer(loop, t, now_ns=t + lag)
        assert outputs(loop.watchdog(t + lag)) == [] and not loop.safe
    # dt is the stamp difference (25 ms): Ki e dt per step (force actuation; with pressure
    # actuation the output limits follow the CTIS rate).
    nxt = outputs(pair(loop, t + 25 * MS, now_ns=t + 25 * MS + lag))[0]
    if actuation == 'force':
        assert nxt.force_n - out.force_n == pytest.approx(KI * E * 0.025, rel=1e-9)
    else:
        assert nxt.pressure_kpa != out.pressure_kpa          # still controlling
    arrived = t + 25 * MS + lag
    assert loop.estimate_age_ns == lag
    tick = arrived - arrived % period + period
    while not loop.safe:
        loop.watchdog(tick)
        tick += period
    entered = tick - period
    assert 200 * MS < entered - arrived <= 200 * MS + period
    assert loop.safe_reason == 'stale_estimate'


def test_the_age_bound_by_actuation_covers_the_estimators_history():
    """max_estimate_age_s 0 (by actuation): with pressure actuation an estimate as old as the
    estimator's history_length_s (the lag it re-runs and stays valid through) is answered;
    with force actuation only what the shipped gains' 163 ms delay margin allows
    (test_tuning.py)."""
    from tyre_soil_ros.schemas import estimator
    from tyre_soil_ros.schemas.controller import AUTO_MAX_ESTIMATE_AGE_S
    history = next(p.default for p in estimator.SCHEMA if p.name == 'history_length_s')
    assert history < AUTO_MAX_ESTIMATE_AGE_S['pressure'] < 0.70
    assert AUTO_MAX_ESTIMATE_AGE_S['force'] < 0.163


def test_a_safe_state_entered_again_while_safe_is_not_a_new_entry():
    loop = make_loop()
    closed(loop, T0)
    loop.estimate('sinkage', T0 + 5 * MS, SINK, True, 'wheel', T0 + 5 * MS)   # no partner yet
    first = loop.enter_safe('flagged_invalid', T0 + MS)
    second = loop.enter_safe('out_of_range', T0 + 2 * MS)
    assert len(events(first)) == 1 and events(second) == []
    assert loop.safe_entries == 1 and loop.safe_reason == 'out_of_range'
    # The pairing history is cleared: the sinkage estimate before it cannot pair any more.
    assert not loop.estimates['sinkage'] and not loop.estimates['deflection']
    assert loop.estimate('deflection', T0 + 5 * MS, DEFL, True, 'wheel', T0 + 6 * MS) == []


def test_invalid_estimates_enter_safe_state_and_are_counted():
    loop = make_loop()
    closed(loop, T0 + 100 * MS)
    actions = pair(loop, T0 + 110 * MS, valid=False)          # flagged by the estimator
    assert loop.safe and loop.safe_reason == 'flagged_invalid'
    assert [o.force_n for o in outputs(actions)] == [0.0, 0.0]
    assert loop.rejections['flagged_invalid'] == 2            # the pair
    # Non-finite and negative sigma (read by the node) enter the safe state too.
    assert outputs(loop.rejected('estimate', 'non_finite', 'sinkage estimate (vector.x) '
                                 'is nan', T0 + 120 * MS))[0].force_n == 0.0
    assert loop.rejections['non_finite'] == 1 and loop.safe_reason == 'non_finite'
    loop.rejected('estimate', 'negative_sigma', 'sigma -1', T0 + 121 * MS)
    assert loop.rejections['negative_sigma'] == 1 and loop.safe_reason == 'negative_sigma'
    actions = pair(loop, T0 + 130 * MS, sink=5.0)              # beyond max_sinkage_m
    assert loop.rejections['out_of_range'] == 1 and loop.safe
    assert loop.safe_reason == 'out_of_range' and loop.updates == 1
    assert loop.last_rejection == 'out_of_range: sinkage estimate 5 m beyond max_sinkage_m'
    # Bad stamps are counted but leave the state alone.
    for reason in ('stale_stamp', 'zero_stamp', 'future_stamp'):
        assert loop.rejected('estimate', reason, 'header.stamp', T0 + 140 * MS) == []
        assert loop.rejections[reason] == 1 and loop.safe_reason == 'out_of_range'
    values = loop.status(T0 + 140 * MS).values
    assert values['rejected_flagged_invalid'] == 2 and values['safe_state'] is True
    assert values['safe_entries'] == 1
    # A valid pair resumes.
    answer(loop, T0 + 150 * MS)
    assert not loop.safe and loop.updates == 2


def test_the_loop_stays_open_until_a_plant_subscribes_to_the_command():
    """Valid estimates do not close the loop while the command topic has no matched
    subscriber (a command published before discovery matched the plant is lost)."""
    plant = Plant()
    plant.listening = False
    loop = make_loop(plant)
    assert outputs(pair(loop, T0 + 10 * MS)) == []
    assert loop.rejections['no_plant'] == 1 and loop.updates == 0
    assert loop.safe and loop.safe_reason == 'no_plant' and plant.asked == ['force']
    values = loop.status(T0 + 10 * MS).values
    assert values['safe_reason'] == 'no_plant' and values['rejected_no_plant'] == 1
    # The plant appears: the next valid pair closes the loop; no question while closed.
    plant.listening = True
    answer(loop, T0 + 20 * MS)
    assert not loop.safe and loop.updates == 1 and loop.rejections['no_plant'] == 1
    plant.listening = False
    answer(loop, T0 + 30 * MS)
    assert loop.updates == 2 and len(plant.asked) == 2


def test_pressure_actuation_waits_for_the_measured_tyre_pressure():
    plant = Plant()
    loop = make_loop(plant, actuation='pressure')
    assert outputs(pair(loop, T0)) == []
    assert loop.rejections['pressure_unknown'] == 1 and loop.safe and not plant.asked
    assert loop.last_rejection == 'pressure_unknown: no tyre pressure measured yet'
    loop.pressure(650.0)                                        # held as measured
    assert loop.ctrl.pressure.value == 650.0 and loop.last_pressure_kpa == 650.0
    out = answer(loop, T0 + 10 * MS)
    assert plant.asked == ['pressure']
    assert out.pressure_kpa == pytest.approx(650.0, abs=1e-6)    # continues from it
    # After the first valid estimate the measured pressure is not adopted any more.
    assert not loop.wants_pressure
    loop.pressure(300.0)
    assert loop.rejected('pressure', 'non_finite', 'fluid_pressure is nan', T0) == []
    assert loop.rejections['pressure_non_finite'] == 0
    assert loop.ctrl.pressure.value == pytest.approx(650.0, abs=1e-6)


def test_measured_tyre_pressures_are_checked_and_clamped():
    loop = make_loop(ctis_max_kpa=600.0)
    for kpa in (0.0, 2000.0, -5.0):
        loop.pressure(kpa)
    assert loop.rejections['pressure_out_of_range'] == 3 and not loop.pressure_known
    assert loop.last_rejection == 'pressure_out_of_range: tyre pressure -5 kPa'
    for reason in ('non_finite', 'zero_stamp', 'future_stamp', 'stale_stamp'):
        loop.rejected('pressure', reason, 'text', T0)
        assert loop.rejections[f'pressure_{reason}'] == 1
    loop.pressure(650.0)
    assert loop.pressure_known and loop.ctrl.pressure.value == 600.0   # the CTIS maximum
    assert loop.safe and loop.safe_reason == 'no_estimate' and loop.updates == 0


def test_force_actuation_closes_without_a_measured_pressure_from_the_nominal():
    loop = make_loop()
    out = answer(loop, T0)
    assert out.publish_pressure and out.pressure_kpa == pytest.approx(276.0)
    assert loop.rejections['pressure_unknown'] == 0


# -- load ----------------------------------------------------------------------------------
def test_load_input_range_and_staleness():
    loop = make_loop(max_load_n=50_000.0, load_timeout_s=1.0)
    assert loop.load_n == 16_929.0 and loop.load_stale(T0)      # nominal_load_n, never seen
    loop.load(60_000.0, T0)
    loop.load(-1.0, T0)
    loop.rejected('load', 'non_finite', 'wrench component is nan', T0)
    assert loop.rejections['load_out_of_range'] == 2
    assert loop.rejections['load_non_finite'] == 1
    assert loop.load_n == 16_929.0
    loop.load(20_000.0, T0)
    assert loop.load_n == 20_000.0 and not loop.load_stale(T0 + NS)
    assert loop.load_stale(T0 + NS + 1)
    status = loop.status(T0 + 2 * NS)
    assert status.values['load_stale'] is True and status.values['load_n'] == 20_000.0
    assert 'load stale or missing: the pressure mapping uses 20000 N' in status.message


# -- actuator check ------------------------------------------------------------------------
def test_force_is_confined_while_the_plant_does_not_apply_it():
    """The plant measures 0 N applied while the controller commands several kN (deaf to the
    commands): after actuator_window_s (0.1 s) the plant is not following, the force is
    confined to 0 +- actuator_tolerance_n / 2 (1 kN; the rate limit takes it there), the
    status warns. When the plant applies the confined command it follows again and the force
    is free."""
    loop = make_loop()
    t = T0 + 10 * MS
    closed(loop, t)
    for _ in range(20):                 # 0.2 s: the force winds to -3 kN - 19 * 600 N
        t += 10 * MS
        out = answer(loop, t)
    assert out.force_n == pytest.approx(KI * E * (0.05 + 0.19))
    ev = loop.actuator_force(t, 0.0, t)  # every command of [t - 0.1 s, t] is >= 9 kN off
    assert loop.actuator.following is False and loop.actuator.episodes == 1
    assert [e.level for e in ev] == ['warning']
    assert ev[0].text.startswith('the plant is not following the force commands: applied '
                                 '0 N, ')
    assert 'force confined to +-1000 N around it' in ev[0].text
    forces = []
    for _ in range(5):
        t += 10 * MS
        forces.append(answer(loop, t).force_n)
    assert forces[-3:] == [pytest.approx(-1000.0)] * 3, forces   # 1e6 N/s: 10 kN per step
    status = loop.status(t)
    assert status.level == 'warn' and 'plant not following' in status.message
    assert status.values['actuator_following'] is False
    assert status.values['actuator_not_following'] == 1
    assert status.values['actuator_applied_n'] == 0.0
    # The plant starts to obey: it applies the -1 kN of the last command.
    ev = loop.actuator_force(t, -1000.0, t)
    assert loop.actuator.following is True
    assert ev == [Event('info', 'the plant follows the force commands again '
                                '(applied -1000 N)')]
    t += 10 * MS
    assert answer(loop, t).force_n < -1000.0 - 100.0            # free again, integrating
    assert loop.status(t).values['actuator_following'] is True
    # The check only concerns force actuation; switched off, nothing is confined.
    loop.configure(dict(loop.values, actuator_check=False), {'actuator_check': False})
    assert loop.actuator_force(t + 1, 0.0, t + 1) == []
    t += 10 * MS
    answer(loop, t)
    assert loop.status(t).values['actuator_following'] == 'unknown'


def test_the_check_does_not_log_or_confine_with_pressure_actuation():
    loop = make_loop(actuation='pressure')
    loop.pressure(276.0)
    t = T0
    closed(loop, t)
    for _ in range(20):
        t += 10 * MS
        answer(loop, t)
    assert loop.actuator_force(t, 40_000.0, t) == []          # far off, but not checked
    assert loop.actuator.following is False and loop.actuator.limits(t) is not None
    status = loop.status(t)
    assert status.values['actuator_following'] == 'unknown'
    assert 'plant not following' not in status.message


def test_measured_actuator_forces_are_checked():
    loop = make_loop(max_load_n=50_000.0)
    closed(loop, T0)
    assert loop.actuator_force(T0, 60_000.0, T0) == []
    assert loop.rejections['actuator_force_out_of_range'] == 1
    assert loop.last_rejection == ('actuator_force_out_of_range: measured actuator force '
                                   '60000 N beyond max_load_n')
    assert loop.actuator_force(T0, 0.0, T0) == []              # follows: no news
    assert loop.actuator.following is True
    loop.actuator_force(T0 - 1, 0.0, T0)
    assert loop.rejections['actuator_force_out_of_order'] == 1
    for reason in ('non_finite', 'zero_stamp', 'future_stamp', 'stale_stamp'):
        loop.rejected('actuator_force', reason, 'text', T0)
        assert loop.rejections[f'actuator_force_{reason}'] == 1
    # Unknown once the measurement is older than load_timeout_s.
    assert loop.status(T0 + NS).values['actuator_following'] is True
    assert loop.status(T0 + NS + 1).values['actuator_following'] == 'unknown'


def test_changing_the_actuation_resets_the_check():
    loop = make_loop()
    closed(loop, T0)
    loop.actuator_force(T0, 10_000.0, T0)
    assert loop.actuator.following is False and loop.actuator.episodes == 1
    loop.configure(dict(loop.values, actuator_tolerance_n=500.0), {'actuator_tolerance_n'})
    assert loop.actuator.episodes == 1 and loop.actuator.tolerance_n == 500.0   # kept
    loop.configure(dict(loop.values, actuation='pressure'), {'actuation'})
    assert loop.actuator.following is None and loop.actuator.episodes == 0


# -- latency, diagnostics, parameters ------------------------------------------------------
def test_estimate_age_is_reported_and_warned_above_latency_warn_s():
    """The age of each answered estimate (clock minus stamp: the loop latency) is in the
    status, last and largest per window; with force actuation an age above latency_warn_s
    (40 ms) makes it WARN."""
    loop = make_loop()
    assert loop.status(T0).values['estimate_age_ms'] is None
    answer(loop, T0 + 100 * MS)                                   # answered at once: age 0
    status = loop.status(T0 + 100 * MS)
    assert status.values['estimate_age_ms'] == 0.0
    assert status.level == 'ok', status.message
    assert status.message == 'closed loop'
    answer(loop, T0 + 110 * MS, now_ns=T0 + 135 * MS)             # 25 ms late: no warning
    assert loop.status(T0 + 135 * MS).level == 'ok'
    answer(loop, T0 + 120 * MS, now_ns=T0 + 180 * MS)             # 60 ms late
    status = loop.status(T0 + 180 * MS)
    assert status.values['estimate_age_ms'] == pytest.approx(60.0)
    assert status.values['estimate_age_max_ms'] == pytest.approx(60.0)
    assert status.level == 'warn'
    assert 'answered up to 60 ms after their measurement (latency_warn_s 40 ms)' \
        in status.message
    loop.new_latency_window()
    answer(loop, T0 + 185 * MS, now_ns=T0 + 190 * MS)             # 5 ms late
    status = loop.status(T0 + 190 * MS)
    assert status.values['estimate_age_max_ms'] == pytest.approx(5.0)
    assert status.level == 'ok'
    # A clock behind the stamp (within the future limit) is age 0.
    answer(loop, T0 + 200 * MS, now_ns=T0 + 199 * MS)
    assert loop.estimate_age_ns == 0
    # Pressure actuation does not warn about the latency.
    loop.configure(dict(loop.values, actuation='pressure'), {'actuation'})
    answer(loop, T0 + 210 * MS, now_ns=T0 + 300 * MS)
    assert loop.status(T0 + 300 * MS).level == 'ok'


def test_diagnostics_values():
    loop = make_loop()
    out = closed(loop, T0)
    values = loop.status(T0, 3, 'kp = -1 is out of range').values
    assert list(values)[:21] == [
        'safe_state', 'safe_reason', 'safe_entries', 'updates', 'mode', 'actuation',
        'automatic', 'kp', 'ki', 'kd', 'error_m', 'force_n', 'pressure_setpoint_kpa',
        'load_n', 'load_stale', 'output_limited', 'parameter_rejections',
        'last_parameter_rejection', 'last_rejection', 'estimate_age_ms',
        'estimate_age_max_ms']
    assert list(values)[21:25] == ['actuator_following', 'actuator_applied_n',
                                   'actuator_offset_n', 'actuator_not_following']
    assert list(values)[25:] == [f'rejected_{r}' for r in REASONS]
    assert values['safe_state'] is False and values['updates'] == 1
    assert values['mode'] == 'deflection' and values['actuation'] == 'force'
    assert values['kp'] == 1e5 and values['error_m'] == pytest.approx(E)
    assert values['force_n'] == out.force_n and values['pressure_setpoint_kpa'] == 276.0
    assert values['parameter_rejections'] == 3
    assert values['last_parameter_rejection'] == 'kp = -1 is out of range'
    assert values['actuator_following'] == 'unknown' and values['actuator_applied_n'] is None
    assert values['load_stale'] is False and values['load_n'] == LOAD


def test_parameters_cross_check_and_change_the_controller():
    values = {p.name: p.default for p in SCHEMA}
    assert validate(values) is None
    reason = validate(dict(values, ctis_min_kpa=650.0, ctis_max_kpa=600.0))
    assert 'ctis_min_kpa' in reason and '650' in reason
    loop = make_loop()
    loop.configure(dict(loop.values, kp=2e5, mode='target', target_sinkage_m=0.09),
                   {'kp', 'mode', 'target_sinkage_m'})
    assert loop.ctrl.config.pid.kp == 2e5 and loop.ctrl.config.mode == 'target'
    assert loop.ctrl.config.target_sinkage_m == 0.09
    assert loop.status(T0).values['mode'] == 'target'


def test_manual_mode_outputs_the_manual_force_after_the_resume():
    loop = make_loop(automatic=False, manual_force_n=-2000.0, force_rate_limit_n_per_s=1e9)
    assert not loop.ctrl.pid.automatic
    answer(loop, T0)
    out = answer(loop, T0 + 10 * MS)
    assert out.force_n == pytest.approx(-2000.0)
    loop.configure(dict(loop.values, automatic=True), {'automatic'})
    out = answer(loop, T0 + 20 * MS)                                # bumpless back
    assert out.force_n == pytest.approx(-2000.0, abs=1e-6)
    assert out.state_values[9] == 1.0                               # automatic flag
