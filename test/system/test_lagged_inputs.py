"""A sensor link whose latency steps up mid-run, with the real executables (issue 16).

Simulator -> ``fault_relay`` (every sensor topic the estimator reads; ``delay_s`` set at
runtime, stamps kept) -> estimator. The latency steps from 0 to 0.15, 0.3 and 0.5 s; the
estimator re-runs its filter from each late stamp (doc/estimator.md, "Late and lagged
measurements") instead of rejecting every measurement as out of order behind its predict-only
clock. Checked on the estimates' own stamps and flags, not on the test's wall clock.
"""

import time

import pytest
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from ros_helpers import Peer, REACT_TIMEOUT_S, START_TIMEOUT_S
from test_robustness_faults import (alive_or_fail, diag_summary, kill9, relay_command, remap,
                                    set_params, start, Watch, watchdog_due_ns)
from test_robustness_inputs import Diagnostics, stamp_ns, STATE
from tyre_soil_ros import interfaces as itf
from tyre_soil_ros.bringup import loop_commands

# Start-up of the loop to the first valid estimate or closed loop: START_TIMEOUT_S
# (ros_helpers: from measured start-up); the runs spin 13-16 s and wait for a few statuses.
pytestmark = [pytest.mark.ros, pytest.mark.timeout(START_TIMEOUT_S + 6 * REACT_TIMEOUT_S)]

NS = 1_000_000_000
SENSORS = [t[0] for t in (itf.WHEEL_SENSOR, itf.DEFLECTION_SENSOR, itf.LOAD_SENSOR,
                          itf.PRESSURE_SENSOR, itf.ACTUATOR_FORCE_SENSOR)]
#: (latency s, how long it is held s): the last hold gives the "last 5 s" of the spec.
STEPS = ((0.15, 3.0), (0.3, 3.0), (0.5, 7.0))


def test_latency_stepped_up_to_half_a_second_keeps_the_estimates_valid_and_accurate(
        domain_id, tmp_path):
    """Estimates >= 90 % valid from the first step on, K within 5 % of the truth over the
    last 5 s of stamps, no position measurement refused as too old, and the age on
    /diagnostics. Measured here (three runs, load average 2-3): 100 % valid, K within 0.3 %,
    age 0.50-0.52 s."""
    commands = loop_config()
    commands = {'relay': relay_command(SENSORS, 'relay', seed=3),
                'simulator': commands['simulator'],
                'estimator': remap(commands['estimator'], SENSORS)}
    deep = QoSProfile(depth=2000, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE)
    with Peer(domain_id) as peer:
        diag = Diagnostics(peer)
        stiffness = peer.collect(*itf.ESTIMATE_STIFFNESS[:2], deep)
        truth = peer.collect(*itf.TRUTH_STIFFNESS[:2], deep)
        loop = start(tmp_path, domain_id, commands, 'lag')
        try:
            alive_or_fail(peer, loop, lambda: len(stiffness) > 50 and all(
                m.vector.z == 1.0 for m in stiffness[-20:]), START_TIMEOUT_S, 'valid estimates')
            peer.spin_for(2.0)
            before = diag.fresh(peer, 'estimator')
            first = len(stiffness)
            for delay, hold in STEPS:
                set_params(peer, 'relay', delay_s=delay)
                peer.spin_for(hold)
            est = diag.fresh(peer, 'estimator')
            assert not loop.failed(), f'{loop.failed()} exited; logs in {loop.log_dir}'
        finally:
            loop.stop()
    run = stiffness[first:]
    valid = sum(m.vector.z == 1.0 for m in run) / len(run)
    summary = diag_summary_of(diag)
    assert len(run) > 1000, (len(run), summary)
    assert valid >= 0.9, (valid, summary)
    k_true = truth[-1].vector.x
    end = stamp_ns(run[-1])
    last = [m for m in run if stamp_ns(m) >= end - 5 * NS]
    errors = [abs(m.vector.x / k_true - 1.0) for m in last if m.vector.z == 1.0]
    assert len(errors) >= 0.9 * len(last) and max(errors) < 0.05, (max(errors), summary)
    # None refused as too old once running (at start-up a measurement stamped before the
    # filter's initialisation is, as it must be).
    for sensor in ('wheel', 'deflection'):
        key = f'{sensor}_rejected_older_than_history'
        assert int(est.get(key, 0)) == int(before.get(key, 0)), summary
    # The estimates' age at 0.5 s latency, as /diagnostics reports it.
    assert 0.45 <= float(est['estimate_age_s']) <= 0.75, summary


def loop_config(**kwargs):
    """Simulator and estimator (no controller: the estimator is under test) on the paper
    plant, constant load, the estimator's nominal soil."""
    base = dict(soil='paper_loose_sand', plant='paper', actuation='none', scenario='constant')
    base.update(kwargs)
    return loop_commands(**base)


#: The controller's defaults (config/controller.yaml): the liveness timeout and the watchdog
#: period; the age bound of pressure actuation (schemas/controller.py).
ESTIMATE_TIMEOUT_S, WATCHDOG_PERIOD_S, PRESSURE_MAX_AGE_S = 0.2, 0.05, 0.6
LAG_S = 0.3


def status_age_ms(status):
    """The age of the last estimate the controller answered (ms) in one of its statuses, 0
    before one."""
    value = status.get('estimate_age_ms')
    return 0.0 if value in (None, 'None') else float(value)


def age_ms(diag):
    """The age of the last estimate the controller answered (ms), 0 before one."""
    return status_age_ms({'estimate_age_ms': diag.get('controller', 'estimate_age_ms')})


def test_the_pressure_loop_keeps_controlling_through_a_lagging_sensor_link(domain_id,
                                                                           tmp_path):
    """Pressure plant, pressure actuation, loose sand: the sensor link's latency steps from 0
    to 0.3 s. The estimates stay valid (the estimator re-runs the late measurements) and the
    controller keeps answering them, 0.3 s old, and keeps deflating the tyre: its liveness
    check is on their arrival, and 0.3 s is inside the age it answers with pressure
    actuation. Then the estimates stop (kill -9 of the estimator): the safe state comes
    within estimate_timeout_s + one watchdog period of the last arrival."""
    base = loop_config(plant='pressure', actuation='pressure')
    commands = {'relay': relay_command(SENSORS, 'relay', seed=5),
                'simulator': base['simulator'],
                'estimator': remap(base['estimator'], SENSORS),
                'controller': base['controller']}
    with Peer(domain_id) as peer:
        w = Watch(peer)
        loop = start(tmp_path, domain_id, commands, 'lag_control')
        try:
            alive_or_fail(peer, loop, w.closed, START_TIMEOUT_S, 'the loop to close', w)
            set_params(peer, 'relay', delay_s=LAG_S)
            # The lag has reached the controller once it answers estimates that old (the
            # step itself: the estimator forecasts the gap, and the late estimates are older
            # than the forecasts answered, so the loop may hold for up to the lag once).
            alive_or_fail(peer, loop, lambda: age_ms(w.diag) >= 0.8e3 * LAG_S,
                          REACT_TIMEOUT_S, 'the lag at the controller', w)
            lagged = w.diag.fresh(peer, 'controller')
            n0 = len(w.state)
            peer.spin_for(4.0)
            n1 = len(w.state)
            # A status of the loop controlling on the lagged estimates: a stall longer than
            # the timeout on a loaded machine gives a brief hold, rightly (seen, a status
            # taken in one), and a sensor link stalled for longer than the estimator's
            # sensor_timeout_s gives forecasts stamped now, answered fresh (seen once at load
            # 9: an age of 1.7 ms), so the next statuses are read until one is closed on a
            # lagged estimate (the 90 % below checks the 4 s).
            deadline = time.monotonic() + REACT_TIMEOUT_S
            during = w.diag.fresh(peer, 'controller')
            while not (during.get('safe_state') == 'False'
                       and status_age_ms(during) >= 0.8e3 * LAG_S) \
                    and time.monotonic() < deadline:
                during = w.diag.fresh(peer, 'controller')
            alive_or_fail(peer, loop, lambda: True, 0.0, 'nodes alive')
            kill9(loop, 'estimator')
            assert peer.spin_until(lambda: w.safe() and len(w.state) > n1 + 5,
                                   REACT_TIMEOUT_S), \
                'controller not in its safe state'
            peer.spin_for(0.5)
            safe_diag = w.diag.fresh(peer, 'controller')
        finally:
            loop.stop()
    w.check_outputs()
    summary = {'lagged': lagged, 'during': during, 'safe': safe_diag}
    phase = w.state[n0:n1]
    closed = [m for m in phase if m.position[STATE['safe_state']] == 0.0]
    # Controlling, not holding: the state messages of the 4 s answer estimates (at least 90 %
    # of them: a process stalled for longer than the timeout on a loaded machine is a hold
    # too, rightly; before the liveness check was on arrival, none did), and the setpoint
    # keeps deflating the tyre (loose sand: 276 kPa towards ~110 kPa at 10 kPa/s).
    assert len(phase) > 200 and len(closed) >= 0.9 * len(phase), \
        (len(closed), len(phase), summary)
    assert during['safe_state'] == 'False', summary
    setpoint = [m.position[STATE['pressure_setpoint']] for m in closed]
    assert setpoint[0] - setpoint[-1] > 10e3, (setpoint[0], setpoint[-1])
    ages = float(during['estimate_age_ms']), float(during['estimate_age_max_ms'])
    assert 0.8e3 * LAG_S <= ages[0] and ages[1] < 1e3 * PRESSURE_MAX_AGE_S, summary
    # The stop: from the last answered estimate's stamp to the first hold, its age at its
    # arrival plus the timeout, plus at most one watchdog period (+30 ms of timer jitter).
    last_closed = max(i for i, m in enumerate(w.state)
                      if m.position[STATE['safe_state']] == 0.0)
    # (The hold's tick is bounded by when it was due: its callback may run late on a loaded
    # machine, test_robustness_faults.watchdog_due_ns.)
    gap = (stamp_ns(w.state[last_closed + 1]) - stamp_ns(w.state[last_closed])) / NS
    due = (watchdog_due_ns(w.state[last_closed + 1:]) - stamp_ns(w.state[last_closed])) / NS
    age = float(safe_diag['estimate_age_ms']) / 1e3
    print(f'lag {LAG_S} s: {len(closed)} of {len(phase)} commands in 4 s closed; age '
          f'{ages[0]:.0f} ms (max {ages[1]:.0f}); estimates stop: hold {gap:.3f} s after '
          f'the last stamp, {gap - age:.3f} s after its arrival, due {due - age:.3f} s after')
    assert ESTIMATE_TIMEOUT_S <= gap - age, (gap, age, summary)
    assert due - age <= ESTIMATE_TIMEOUT_S + WATCHDOG_PERIOD_S + 0.03, (due, gap, age, summary)
    assert safe_diag['safe_reason'] == 'stale_estimate', summary


def diag_summary_of(diag):
    """The last /diagnostics of each node, shortened (for a failure message)."""
    class _Watch:
        pass
    w = _Watch()
    w.diag = diag
    return diag_summary(w)
