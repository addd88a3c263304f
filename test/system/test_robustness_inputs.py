"""Robustness against malformed input, with the real executables (issue 8).

For every subscribed topic of every node a test Peer injects NaN and +-inf in each field,
wrong joint names and array lengths, zero, future, stale and out-of-order stamps, physically
impossible values and a burst at 10x the nominal rate. For each kind: the node stays alive and
keeps publishing, no output is ever non-finite, commands stay within their limits, and the
rejection is counted by reason on /diagnostics (read from the DiagnosticArray key/values).

The helpers at the top are shared by the other test_robustness_* files.
"""

import array
import math
import time

import numpy as np
import pytest

from ros_helpers import deep, NodeProcess, Peer, REACT_TIMEOUT_S, START_TIMEOUT_S
from tyre_soil_ros import conversions as conv
from tyre_soil_ros import interfaces as itf

# Start-up, then injections and a few statuses (ros_helpers: timeouts from measured start-up).
pytestmark = [pytest.mark.ros, pytest.mark.timeout(START_TIMEOUT_S + 4 * REACT_TIMEOUT_S)]

NS = 1_000_000_000
STATE = {name: i for i, name in enumerate(itf.CONTROLLER_STATE_NAMES)}
INF = math.inf
BAD_FLOATS = (math.nan, INF, -INF)


# -- shared helpers --------------------------------------------------------------------------
def floats(msg):
    """Every float in a message, recursively."""
    out = []

    def walk(obj):
        if isinstance(obj, float):
            out.append(obj)
        elif isinstance(obj, (list, tuple, np.ndarray, array.array)):
            for item in obj:
                walk(float(item) if isinstance(obj, array.array) else item)
        elif hasattr(obj, 'get_fields_and_field_types'):
            for field in obj.get_fields_and_field_types():
                walk(getattr(obj, field))
    walk(msg)
    return out


def all_finite(msgs):
    """(True, None) if every float of every message is finite, else (False, first bad)."""
    for m in msgs:
        if not all(math.isfinite(v) for v in floats(m)):
            return False, m
    return True, None


def stamp_ns(msg):
    return conv.stamp_to_ns(msg.header.stamp)


class Diagnostics:
    """Latest key/values per status name (prefix before ':') from /diagnostics."""

    def __init__(self, peer):
        self.latest = {}
        self.count = {}
        self.when = {}           # wall time (monotonic) of each node's last status
        peer.node.create_subscription(itf.DIAGNOSTICS[1], itf.DIAGNOSTICS[0], self._on,
                                      itf.DIAGNOSTICS[2])

    def _on(self, msg):
        for status in msg.status:
            node = status.name.split(':')[0]
            values = {kv.key: kv.value for kv in status.values}
            values['_level'] = int.from_bytes(status.level, 'little') if isinstance(
                status.level, bytes) else int(status.level)
            values['_message'] = status.message
            self.latest[node] = values
            self.count[node] = self.count.get(node, 0) + 1
            self.when[node] = time.monotonic()

    def get(self, node, key, default=None):
        return self.latest.get(node, {}).get(key, default)

    def number(self, node, key, default=0.0):
        value = self.get(node, key)
        return default if value is None else float(value)

    def fresh(self, peer, node, timeout=REACT_TIMEOUT_S):
        """Wait for the next status of ``node``; return its values."""
        n = self.count.get(node, 0)
        assert peer.spin_until(lambda: self.count.get(node, 0) > n, timeout), \
            f'no /diagnostics from {node}'
        return self.latest[node]


def now_ns(peer):
    return peer.node.get_clock().now().nanoseconds


def publishers(peer, specs):
    return {key: peer.node.create_publisher(spec[1], spec[0], spec[2])
            for key, spec in specs.items()}


def wait_matched(peer, pubs, timeout=START_TIMEOUT_S):
    assert peer.spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()),
                           timeout), 'node did not subscribe'


STAMPS = {'now': 0, 'future': 5 * NS, 'stale': -5 * NS}


def send_paced(peer, pub, msgs, pause=0.01, older=None):
    """Publish messages one by one, spinning in between (best-effort readers drop bursts).

    Each message is ``(stamp kind, msg)``: it is stamped when sent, with the Peer's clock
    (``now``), 5 s ahead (``future``), 5 s back (``stale``), ``zero``, or ``older()`` (ns).
    """
    for kind, msg in msgs:
        if kind == 'zero':
            ns = 0
        elif kind == 'older':
            ns = older()
        else:
            ns = now_ns(peer) + STAMPS[kind]
        msg.header.stamp = conv.ns_to_stamp(ns)
        pub.publish(msg)
        peer.spin_for(pause)


def burst(peer, send, rate_hz=2000.0, duration_s=0.5):
    """Call ``send()`` at ``rate_hz`` (10x a nominal 200 Hz) for ``duration_s``, in batches
    of 10 between which the Peer spins (its clock sets the pace, not a sleep)."""
    start = time.monotonic()
    sent = 0
    while sent < rate_hz * duration_s:
        for _ in range(10):
            send()
        sent += 10
        lag = start + sent / rate_hz - time.monotonic()
        peer.spin_for(max(lag, 0.0))
    return sent


def joint(stamp, names, position, velocity):
    msg = conv.make_joint_state(stamp, names, position, velocity)
    msg.header.frame_id = 'wheel'
    return msg


# -- estimator: sensors/* -------------------------------------------------------------------
def estimator_cases():
    """{(topic, reason): [(stamp kind, msg)]}: every kind of bad input for each input."""
    z = conv.ns_to_stamp(0)
    cases = {}
    for topic, name in (('wheel', 'wheel'), ('deflection', 'tyre_deflection')):
        nonfinite = []
        for bad in BAD_FLOATS:
            nonfinite += [('now', joint(z, [name], [bad], [0.0])),
                          ('now', joint(z, [name], [0.0], [bad]))]
        cases[(topic, 'non_finite')] = nonfinite
        cases[(topic, 'wrong_names')] = [('now', joint(z, ['soil'], [0.0], [0.0])),
                                         ('now', joint(z, [], [], []))]
        two = joint(z, [name], [0.0], [0.0])
        two.position = [0.0, 0.0]
        three = joint(z, [name], [0.0], [0.0])
        three.velocity = [0.0, 0.0, 0.0]
        cases[(topic, 'wrong_length')] = [('now', two), ('now', three)]
        for kind in ('zero', 'future', 'stale'):
            cases[(topic, f'{kind}_stamp')] = [(kind, joint(z, [name], [0.05], [0.0]))]
        # Older than the estimator's history (history_length_s 0.5 s; later ones are
        # re-run from their stamp, not rejected), inside max_stamp_age_s (1 s).
        cases[(topic, 'older_than_history')] = [('older', joint(z, [name], [0.05], [0.0]))]
        # 5 m of wheel travel / deflection or 100 m/s: outside what the core accepts.
        cases[(topic, 'impossible')] = [('now', joint(z, [name], [5.0], [0.0])),
                                        ('now', joint(z, [name], [0.05], [100.0]))]
    for topic in ('load', 'actuator_force'):
        cases[(topic, 'non_finite')] = [('now', msg) for msg in wrenches_with_bad_fields()]
        cases[(topic, 'out_of_range')] = [('now', conv.make_force(z, 'wheel', 1e9)),
                                          ('now', conv.make_force(z, 'wheel', -1e9))]
        for kind in ('zero', 'future', 'stale'):
            cases[(topic, f'{kind}_stamp')] = [(kind, conv.make_force(z, 'wheel', 1000.0))]
    cases[('load', 'out_of_order')] = [('older', conv.make_force(z, 'wheel', 16_929.0))]
    cases[('actuator_force', 'out_of_order')] = [('older', conv.make_force(z, 'wheel', 0.0))]
    cases[('pressure', 'non_finite')] = [
        ('now', conv.make_pressure(z, 'wheel', bad)) for bad in BAD_FLOATS] + [
        ('now', conv.make_pressure(z, 'wheel', 276e3, bad)) for bad in BAD_FLOATS]
    cases[('pressure', 'out_of_range')] = [('now', conv.make_pressure(z, 'wheel', 5e6)),
                                           ('now', conv.make_pressure(z, 'wheel', -1e5))]
    for kind in ('zero', 'future', 'stale'):
        cases[('pressure', f'{kind}_stamp')] = [(kind, conv.make_pressure(z, 'wheel', 276e3))]
    cases[('pressure', 'out_of_order')] = [('older', conv.make_pressure(z, 'wheel', 276e3))]
    return cases


def wrenches_with_bad_fields(force_z=1000.0):
    """WrenchStamped messages with NaN, +inf, -inf in each of the six components."""
    out = []
    for bad in BAD_FLOATS:
        for part in ('force', 'torque'):
            for axis in 'xyz':
                msg = conv.make_force(conv.ns_to_stamp(0), 'wheel', force_z)
                setattr(getattr(msg.wrench, part), axis, bad)
                out.append(msg)
    return out


# Reasons only the injection can cause: exact counts. The real simulator's stream can add
# out-of-order, stale or future stamps of its own (a stalled process on a loaded machine).
EXACT = ('non_finite', 'wrong_names', 'wrong_length', 'zero_stamp', 'impossible')

ESTIMATE_TOPICS = (itf.ESTIMATE_SINKAGE, itf.ESTIMATE_DEFLECTION, itf.ESTIMATE_STIFFNESS,
                   itf.ESTIMATE_STATE, itf.ESTIMATE_INNOVATION)


def test_estimator_rejects_every_kind_of_bad_sensor_input(domain_id, tmp_path):
    """The real simulator feeds the real estimator; the Peer adds bad messages on every input
    topic of the estimator (sensors/*; command/actuator_force is subscribed only with
    force_input command, and goes through the same checks as sensors/actuator_force)."""
    sim_args = ['--ros-args', '-p', 'load_scenario:=constant', '-p',
                'soil_profile:=paper_loose_sand']
    with Peer(domain_id) as peer, \
            NodeProcess('simulator', sim_args, domain_id, log_path=tmp_path / 'sim.log'), \
            NodeProcess('estimator', [], domain_id, log_path=tmp_path / 'est.log') as est:
        diag = Diagnostics(peer)
        outputs = {spec[0]: peer.collect(*spec) for spec in ESTIMATE_TOPICS}
        wheel_in = peer.collect(*itf.WHEEL_SENSOR)
        load_in = peer.collect(*itf.LOAD_SENSOR)
        pressure_in = peer.collect(*itf.PRESSURE_SENSOR)
        pubs = publishers(peer, {'wheel': itf.WHEEL_SENSOR, 'deflection': itf.DEFLECTION_SENSOR,
                                 'load': itf.LOAD_SENSOR, 'pressure': itf.PRESSURE_SENSOR,
                                 'actuator_force': itf.ACTUATOR_FORCE_SENSOR})
        sinkage = outputs[itf.ESTIMATE_SINKAGE[0]]
        assert peer.spin_until(lambda: len(sinkage) > 200 and sinkage[-1].vector.z == 1.0,
                               START_TIMEOUT_S), 'estimator never valid'
        wait_matched(peer, pubs)
        before = diag.fresh(peer, 'estimator')
        cases = estimator_cases()
        streams = {'wheel': wheel_in, 'deflection': wheel_in, 'load': load_in,
                   'pressure': pressure_in, 'actuator_force': load_in}
        sent = {case: 0 for case in cases}

        def counted(status, case):
            key = f'{case[0]}_rejected_{case[1]}'
            return float(status.get(key, 0)) - float(before.get(key, 0))
        after = before
        # Sensor topics are best effort (depth 5), and a reader starved of CPU drops what
        # overflows its queue (the real simulator's stream shares it): each message goes
        # twice, and the kinds not yet counted as often as there are distinct messages go
        # again, in rounds, until they are (at most 20 rounds).
        for _ in range(20):
            pending = [case for case in cases if counted(after, case) < len(cases[case])]
            if not pending:
                break
            for topic, reason in pending:
                # 'older': 0.5 s before the newest real message (0.8 s for the position
                # sensors, beyond the estimator's 0.5 s history; both inside
                # max_stamp_age_s, 1 s).
                copies = [m for m in cases[(topic, reason)] for _ in range(2)]
                sent[(topic, reason)] += len(copies)
                back = 8 * NS // 10 if reason == 'older_than_history' else NS // 2
                send_paced(peer, pubs[topic], copies, older=lambda topic=topic, back=back:
                           stamp_ns(streams[topic][-1]) - back)
            peer.spin_for(0.3)
            after = diag.fresh(peer, 'estimator')
        # Burst: 10x the nominal 200 Hz wheel rate for 0.5 s (copies of the real stream,
        # stamped when sent): no crash, outputs finite, still publishing afterwards.
        template = wheel_in[-1]
        burst(peer, lambda: pubs['wheel'].publish(joint(
            conv.ns_to_stamp(now_ns(peer)), ['wheel'], list(template.position),
            list(template.velocity))))
        peer.spin_for(1.0)
        n_before = len(sinkage)
        peer.spin_for(1.5)
        assert est.alive(), 'estimator died'
        recent = sinkage[n_before:]
        all_outputs = [m for spec in ESTIMATE_TOPICS for m in outputs[spec[0]]]
    # Still publishing at its nominal rate and valid again after the injections.
    # Still publishing (nominally 200/s; a starved process on a loaded machine catches up
    # on the burst for a while).
    assert len(recent) > 45, f'estimator publishing {len(recent) / 1.5:.0f} estimates/s'
    assert recent[-1].vector.z == 1.0
    ok, bad = all_finite(all_outputs)
    assert ok, f'non-finite estimate {bad}'
    for (topic, reason), msgs in cases.items():
        key = f'{topic}_rejected_{reason}'
        n, total = counted(after, (topic, reason)), sent[(topic, reason)]
        if reason in EXACT:       # best effort: every kind seen, never over-counted
            assert len(msgs) <= n <= total, f'{key}: {n} counted, {total} injected'
        else:
            assert n >= len(msgs), f'{key}: {n} counted, {total} injected'


# -- controller: estimate/*, sensors/load, sensors/actuator_force ----------------------------
CONTROLLER_OUT = (itf.FORCE_COMMAND, itf.PRESSURE_COMMAND, itf.CONTROLLER_STATE)


class EstimateSource:
    """Good estimate pairs and loads at 200 Hz from a Peer timer (synthetic estimator)."""

    def __init__(self, peer, sinkage=0.10, deflection=0.04):
        self.peer = peer
        self.pubs = publishers(peer, {'sinkage': itf.ESTIMATE_SINKAGE,
                                      'deflection': itf.ESTIMATE_DEFLECTION,
                                      'load': itf.LOAD_SENSOR})
        self.values = (sinkage, deflection)
        self.enabled = True
        self.loads = True        # False: the estimates only (bad loads are being sent)
        self.sent = []
        peer.node.create_timer(0.005, self._tick)

    def _tick(self):
        if not self.enabled:
            return
        now = now_ns(self.peer)
        stamp = conv.ns_to_stamp(now)
        if self.loads:
            self.pubs['load'].publish(conv.make_force(stamp, 'wheel', 16_929.0))
        self.pubs['deflection'].publish(conv.make_scalar(stamp, 'wheel', self.values[1], 1e-4))
        self.pubs['sinkage'].publish(conv.make_scalar(stamp, 'wheel', self.values[0], 1e-4))
        self.sent.append(now)


def check_commands(force, pressure, state, force_limit=50e3, p_min=100e3, p_max=700e3):
    for store in (force, pressure, state):
        ok, bad = all_finite(store)
        assert ok, f'non-finite output {bad}'
    f = np.array([m.wrench.force.z for m in force])
    p = np.array([m.fluid_pressure for m in pressure])
    assert np.all(np.abs(f) <= force_limit), f'force beyond its limit: {np.abs(f).max()}'
    assert np.all((p >= p_min) & (p <= p_max)), f'pressure outside the CTIS range {p.min()}'


def controller_cases():
    """{reason: [(stamp kind, msg)]}: every kind of bad estimate."""
    z = conv.ns_to_stamp(0)

    def scalar(x=0.1, y=1e-4, valid=True):
        return conv.make_scalar(z, 'wheel', x, y, valid)
    cases = {'non_finite': [], 'negative_sigma': [('now', scalar(y=-1e-3))],
             'flagged_invalid': [('now', scalar(valid=False))],
             'out_of_range': [('now', scalar(x=50.0)), ('now', scalar(x=-50.0))]}
    for bad in BAD_FLOATS:
        cases['non_finite'] += [('now', scalar(x=bad)), ('now', scalar(y=bad))]
    for kind in ('zero', 'future', 'stale'):
        cases[f'{kind}_stamp'] = [(kind, scalar())]
    return cases


def test_controller_rejects_every_kind_of_bad_estimate_and_load(domain_id, tmp_path):
    """The real controller on synthetic good estimates from the Peer plus every kind of bad
    estimate (both topics) and load; commands stay finite and within their limits."""
    with Peer(domain_id) as peer, \
            NodeProcess('controller', [], domain_id, log_path=tmp_path / 'ctl.log') as ctl:
        diag = Diagnostics(peer)
        force, pressure, state = (peer.collect(*spec) for spec in CONTROLLER_OUT)
        bad_pubs = publishers(peer, {'sinkage': itf.ESTIMATE_SINKAGE,
                                     'deflection': itf.ESTIMATE_DEFLECTION,
                                     'load': itf.LOAD_SENSOR,
                                     'actuator_force': itf.ACTUATOR_FORCE_SENSOR})
        source = EstimateSource(peer)
        wait_matched(peer, source.pubs)
        wait_matched(peer, bad_pubs)
        assert peer.spin_until(lambda: state and state[-1].position[STATE['safe_state']] == 0.0,
                               START_TIMEOUT_S), 'controller never left its safe state'
        before = diag.fresh(peer, 'controller')
        injected = {}
        # The good estimates (200 Hz) pause meanwhile: the estimate topics keep the last 10
        # (reliable, KEEP_LAST), and a controller starved of CPU for 50 ms took only the good
        # estimates that had overwritten a bad one (seen under a CPU hog: 25 of 27 counted).
        # Without estimates the controller holds after estimate_timeout_s; it still counts
        # each bad one, and closes again below.
        source.enabled = False
        for reason, msgs in controller_cases().items():
            for topic in ('sinkage', 'deflection'):
                send_paced(peer, bad_pubs[topic], msgs, pause=0.02)
                injected[reason] = injected.get(reason, 0) + len(msgs)
        # An old pair (inside the timeout, before the last answered stamp): not increasing.
        # First the loop closes again on good estimates (the hold forgets the last stamp).
        source.enabled = True
        n_good = len(state)
        assert peer.spin_until(lambda: len(state) > n_good and state[-1].position[
            STATE['safe_state']] == 0.0, REACT_TIMEOUT_S), 'controller did not close again'
        source.enabled = False
        peer.spin_for(0.05)
        old = conv.ns_to_stamp(source.sent[-1] - 20_000_000)
        for topic in ('deflection', 'sinkage'):
            bad_pubs[topic].publish(conv.make_scalar(old, 'wheel', 0.1, 1e-4))
        injected['stamp_not_increasing'] = 1
        peer.spin_for(0.05)
        source.enabled = True
        # Loads: non-finite in each field, negative, above max_load_n.
        # sensors/load is best effort: every message twice (see the estimator test).
        # The good loads (200 Hz) pause meanwhile: sensors/load keeps the last 5 samples
        # (sensor QoS), and a controller starved of CPU for 25 ms took only the good ones
        # that had overwritten the bad (seen under a CPU hog: 1 of 4 out-of-range counted).
        source.loads = False
        sends = {}      # what each best-effort reason sent: sent again below if lost
        loads = [('now', msg) for msg in wrenches_with_bad_fields(16_929.0) for _ in range(2)]
        sends['load_non_finite'] = (bad_pubs['load'], loads)
        z = conv.ns_to_stamp(0)
        sends['load_out_of_range'] = (bad_pubs['load'], [
            ('now', conv.make_force(z, 'wheel', -100.0))] * 2 + [
            ('now', conv.make_force(z, 'wheel', 2e7))] * 2)
        for reason in ('load_non_finite', 'load_out_of_range'):
            send_paced(peer, *sends[reason], pause=0.005)
            injected[reason] = len(sends[reason][1])
        # sensors/actuator_force (the actuator check), best effort, each sent twice: bad
        # fields, bad stamps, beyond max_load_n, and one stamped before a good one.
        applied = bad_pubs['actuator_force']
        bad_applied = {'non_finite': [('now', m) for m in wrenches_with_bad_fields(0.0)],
                       'out_of_range': [('now', conv.make_force(z, 'wheel', 2e7))]}
        for kind in ('zero', 'future', 'stale'):
            bad_applied[f'{kind}_stamp'] = [(kind, conv.make_force(z, 'wheel', 0.0))]
        for reason, msgs in bad_applied.items():
            sends[f'actuator_force_{reason}'] = (applied, [m for m in msgs for _ in range(2)])
            send_paced(peer, *sends[f'actuator_force_{reason}'], pause=0.005)
            injected[f'actuator_force_{reason}'] = 2 * len(msgs)
        good_ns = []

        def good_then_older():
            good_ns.append(now_ns(peer))
            force_n = force[-1].wrench.force.z if force else 0.0   # what it commanded
            return [('now', conv.make_force(conv.ns_to_stamp(good_ns[-1]), 'wheel', force_n)),
                    ('older', conv.make_force(z, 'wheel', force_n))]
        for _ in range(2):
            pair = good_then_older()
            send_paced(peer, applied, pair, pause=0.005, older=lambda: good_ns[-1] - 1_000_000)
        injected['actuator_force_out_of_order'] = 2
        peer.spin_for(0.3)
        after = diag.fresh(peer, 'controller')
        # Best effort, a reader's queue of 5 on a starved controller: what it lost is sent
        # again until half of the first sending is counted (each message was sent twice),
        # for at most REACT_TIMEOUT_S; every sending counts in what was injected.
        deadline = time.monotonic() + REACT_TIMEOUT_S

        def short():
            return [r for r, (_, msgs) in sends.items() if float(after.get(f'rejected_{r}', 0))
                    - float(before.get(f'rejected_{r}', 0)) < len(msgs) // 2]
        while short() and time.monotonic() < deadline:
            for reason in short():
                send_paced(peer, *sends[reason], pause=0.005)
                injected[reason] += len(sends[reason][1])
            peer.spin_for(0.3)
            after = diag.fresh(peer, 'controller')
        source.loads = True
        # Burst: estimate pairs at 10x the nominal 200 Hz for 0.5 s, stamped when sent.
        source.enabled = False

        def pair():
            stamp = conv.ns_to_stamp(now_ns(peer))
            for topic in ('deflection', 'sinkage'):
                bad_pubs[topic].publish(conv.make_scalar(stamp, 'wheel', 0.1, 1e-4))
        burst(peer, pair)
        source.enabled = True
        peer.spin_for(1.0)
        n_before = len(state)
        peer.spin_for(1.0)
        assert ctl.alive(), 'controller died'
        recent = state[n_before:]
    check_commands(force, pressure, state)
    assert len(recent) > 100, f'controller answering {len(recent)} pairs/s'
    assert recent[-1].position[STATE['safe_state']] == 0.0, 'controller did not resume'
    # Estimates are reliable, but the stamp is checked first: a controller starved of CPU
    # for more than estimate_timeout_s counts a late bad estimate as stale_stamp. So each
    # reason is counted, none over-counted (stale can also come from the good stream), and
    # nothing injected goes uncounted.
    total = 0.0
    for reason, n in injected.items():
        key = f'rejected_{reason}'
        counted = float(after.get(key, 0)) - float(before.get(key, 0))
        if reason.startswith(('load_', 'actuator_force_')):   # best effort, each sent twice
            low = 1 if reason == 'actuator_force_out_of_order' else len(sends[reason][1]) // 2
            assert low <= counted <= n, f'{key}: {counted} counted, {n} injected'
            continue
        total += counted
        assert counted >= 1, f'{key}: not counted'
        # The old pair is two estimates, and each may pair (the controller keeps the last 8
        # estimates of each topic to pair interleaved arrivals): counted once or twice.
        most = 2 * n if reason == 'stamp_not_increasing' else n
        if reason != 'stale_stamp':
            assert counted <= most, f'{key}: {counted} counted, {n} injected'
    estimates = sum(n for r, n in injected.items()
                    if not r.startswith(('load_', 'actuator_force_')))
    assert total >= estimates, f'{total} of {estimates} bad estimates counted'


# -- simulator: command/* ------------------------------------------------------------------------
def test_simulator_rejects_every_kind_of_bad_command(domain_id, tmp_path):
    """The real simulator (force actuation) on good force commands from the Peer plus every
    kind of bad force and pressure command; it keeps stepping and publishing finite values."""
    args = ['--ros-args', '-p', 'actuation:=force', '-p', 'load_scenario:=constant']
    with Peer(domain_id) as peer, \
            NodeProcess('simulator', args, domain_id, log_path=tmp_path / 'sim.log') as sim:
        diag = Diagnostics(peer)
        truth = peer.collect(*itf.TRUTH_STATE[:2], deep(itf.TRUTH_STATE[2]))
        wheel = peer.collect(*itf.WHEEL_SENSOR[:2], deep(itf.WHEEL_SENSOR[2]))
        pubs = publishers(peer, {'force': itf.FORCE_COMMAND, 'pressure': itf.PRESSURE_COMMAND})
        wait_matched(peer, pubs)
        state = {'on': True}

        def good_force():
            if state['on']:
                pubs['force'].publish(conv.make_force(conv.ns_to_stamp(now_ns(peer)), 'wheel',
                                                      -1000.0))
        peer.node.create_timer(0.01, good_force)
        assert peer.spin_until(lambda: diag.get('simulator', 'force_command_watchdog') == 'ok',
                               START_TIMEOUT_S), 'simulator never accepted a force command'
        before = diag.fresh(peer, 'simulator')
        z = conv.ns_to_stamp(0)
        cases = {('force', 'non_finite'): [('now', m) for m in wrenches_with_bad_fields(-1e3)],
                 ('force', 'out_of_range'): [('now', conv.make_force(z, 'wheel', 6e4)),
                                             ('now', conv.make_force(z, 'wheel', -1e9))],
                 ('pressure', 'non_finite'): [
                     ('now', conv.make_pressure(z, 'wheel', bad)) for bad in BAD_FLOATS] + [
                     ('now', conv.make_pressure(z, 'wheel', 2e5, bad)) for bad in BAD_FLOATS],
                 ('pressure', 'out_of_range'): [('now', conv.make_pressure(z, 'wheel', 50e3)),
                                                ('now', conv.make_pressure(z, 'wheel', 8e5))]}
        for kind in ('zero', 'future', 'stale'):
            cases[('force', f'{kind}_stamp')] = [(kind, conv.make_force(z, 'wheel', -1e3))]
            cases[('pressure', f'{kind}_stamp')] = [(kind, conv.make_pressure(z, 'wheel', 2e5))]
        for (topic, _), msgs in cases.items():
            send_paced(peer, pubs[topic], msgs, pause=0.005)
        # Out of order: a command stamped before the last accepted one (inside the timeout).
        state['on'] = False
        peer.spin_for(0.05)
        st = conv.ns_to_stamp
        last = now_ns(peer)
        pubs['force'].publish(conv.make_force(st(last), 'wheel', -1000.0))
        pubs['force'].publish(conv.make_force(st(last - 100_000_000), 'wheel', -1000.0))
        pubs['pressure'].publish(conv.make_pressure(st(last), 'wheel', 2e5))
        pubs['pressure'].publish(conv.make_pressure(st(last - 100_000_000), 'wheel', 2e5))
        cases[('force', 'out_of_order')] = [None]
        cases[('pressure', 'out_of_order')] = [None]
        peer.spin_for(0.3)
        after = diag.fresh(peer, 'simulator')
        # Burst at 10x the controller's 200 Hz: 2 kHz force commands for 0.5 s.
        burst(peer, lambda: pubs['force'].publish(
            conv.make_force(st(now_ns(peer)), 'wheel', -1000.0)))
        state['on'] = True
        peer.spin_for(1.0)
        n_truth, n_wheel = len(truth), len(wheel)
        peer.spin_for(1.0)
        assert sim.alive(), 'simulator died'
        recent_truth, recent_wheel = truth[n_truth:], wheel[n_wheel:]
        # The good commands are obeyed again: the watchdog is back to ok (the Peer's 100 Hz
        # command timer runs late on a loaded machine, and the simulator's 0.5 s watchdog may
        # fire meanwhile; the status that says ok is waited for).
        deadline = time.monotonic() + REACT_TIMEOUT_S
        final = diag.fresh(peer, 'simulator')
        while final['force_command_watchdog'] != 'ok' and time.monotonic() < deadline:
            final = diag.fresh(peer, 'simulator')
    assert len(recent_truth) > 50 and len(recent_wheel) > 100, 'simulator stopped publishing'
    ok, bad = all_finite(truth + wheel)
    assert ok, f'non-finite simulator output {bad}'
    assert final['force_command_watchdog'] == 'ok', final['_message']
    # The plant obeys only the good -1 kN: the deflection is physical.
    assert all(-0.05 < m.position[0] - m.position[1] < 0.2 for m in recent_truth)
    for (topic, reason), msgs in cases.items():
        key = f'{topic}_command_rejected_{reason}'
        counted = float(after.get(key, 0)) - float(before.get(key, 0))
        assert counted == len(msgs), f'{key}: {counted} counted, {len(msgs)} injected'


def test_second_command_publisher_is_reported(domain_id, tmp_path):
    """Who may command the tyre: a second publisher on command/actuator_force next to the real
    controller turns the simulator's diagnostics to WARN with the publisher count."""
    args = ['--ros-args', '-p', 'actuation:=force']
    with Peer(domain_id) as peer, \
            NodeProcess('simulator', args, domain_id, log_path=tmp_path / 'sim.log'), \
            NodeProcess('controller', [], domain_id, log_path=tmp_path / 'ctl.log'):
        diag = Diagnostics(peer)
        assert peer.spin_until(
            lambda: diag.get('simulator', 'force_command_publishers') == '1', START_TIMEOUT_S)
        assert diag.fresh(peer, 'simulator')['_level'] == 0 or \
            'publishers' not in diag.get('simulator', '_message')
        intruder = peer.node.create_publisher(itf.FORCE_COMMAND[1], itf.FORCE_COMMAND[0],
                                              itf.FORCE_COMMAND[2])
        assert peer.spin_until(
            lambda: diag.get('simulator', 'force_command_publishers') == '2', REACT_TIMEOUT_S)
        status = diag.fresh(peer, 'simulator')
        assert status['_level'] == 1, status['_message']
        assert '2 publishers on the force command topic' in status['_message']
        peer.node.destroy_publisher(intruder)
        assert peer.spin_until(
            lambda: diag.get('simulator', 'force_command_publishers') == '1', REACT_TIMEOUT_S)
        assert 'publishers' not in diag.fresh(peer, 'simulator')['_message']


def test_helpers_detect_non_finite():
    """The finiteness walk sees nested fields (a test of the test)."""
    msg = conv.make_joint_state(conv.ns_to_stamp(1), ['a'], [0.0], [math.nan])
    assert not all_finite([msg])[0]
    assert all_finite([conv.make_force(conv.ns_to_stamp(1), 'w', 1.0)])[0]


# Found by this test: a rejected or position-only update used to put NaN on
# estimate/innovation (fixed in c341f89).
@pytest.mark.parametrize('case', ['impossible_deflection', 'no_velocity'])
def test_estimate_innovation_is_never_non_finite(case, domain_id, tmp_path):
    """The estimator alone on a synthetic static stream (Zw 0.1454 m, deflection 0.0417 m);
    one stamp carries an impossible deflection or position-only measurements."""
    with Peer(domain_id) as peer, \
            NodeProcess('estimator', [], domain_id, log_path=tmp_path / 'est.log') as est:
        innovation = peer.collect(*itf.ESTIMATE_INNOVATION)
        pubs = publishers(peer, {'wheel': itf.WHEEL_SENSOR, 'deflection': itf.DEFLECTION_SENSOR,
                                 'load': itf.LOAD_SENSOR})
        wait_matched(peer, pubs)

        def send(wheel=(0.1454, 0.0), defl=(0.0417, 0.0)):
            stamp = conv.ns_to_stamp(now_ns(peer))
            pubs['load'].publish(conv.make_force(stamp, 'wheel', 16_929.0))
            pubs['wheel'].publish(joint(stamp, ['wheel'], [wheel[0]], list(wheel[1:])))
            pubs['deflection'].publish(joint(stamp, ['tyre_deflection'], [defl[0]],
                                             list(defl[1:])))
            peer.spin_for(0.005)
        for _ in range(100):
            send()
        assert peer.spin_until(lambda: len(innovation) > 50, REACT_TIMEOUT_S)
        peer.spin_for(0.1)
        clean = list(innovation)
        if case == 'impossible_deflection':
            send(defl=(5.0, 0.0))
        else:
            for _ in range(5):
                send(wheel=(0.1454,), defl=(0.0417,))
        for _ in range(20):
            send()
        peer.spin_for(0.5)
        assert est.alive()
    assert all_finite(clean)[0], 'already non-finite before the injection'
    ok, bad = all_finite(innovation)
    assert ok, f'non-finite estimate/innovation: {bad}'


def held_pressure(state):
    return state[-1].position[STATE['pressure_setpoint']] if state else None


def pressure_rig(peer, tmp_path, domain_id):
    """The real controller (pressure actuation, no estimates yet) and a pressure publisher;
    the held pressure is adopted from sensors/tyre_pressure (shown in controller/state)."""
    ctl = NodeProcess('controller', ['--ros-args', '-p', 'actuation:=pressure'], domain_id,
                      log_path=tmp_path / 'ctl.log').start()
    try:
        state = peer.collect(*itf.CONTROLLER_STATE)
        pub = publishers(peer, {'pressure': itf.PRESSURE_SENSOR})['pressure']
        wait_matched(peer, {'p': pub})
        z = conv.ns_to_stamp(0)
        for _ in range(100):     # best effort: re-sent until the controller shows it held
            send_paced(peer, pub, [('now', conv.make_pressure(z, 'wheel', 200e3))],
                       pause=0.05)
            if held_pressure(state) == 200e3:
                break
        assert peer.spin_until(lambda: held_pressure(state) == 200e3, REACT_TIMEOUT_S), \
            held_pressure(state)
    except BaseException:
        ctl.stop()
        raise
    return ctl, state, pub


def test_controller_rejects_bad_tyre_pressure_before_its_first_estimate(domain_id, tmp_path):
    """The controller's sensors/tyre_pressure input (used until the first valid estimate):
    non-finite and impossible pressures are counted and leave the held pressure alone."""
    with Peer(domain_id) as peer:
        diag = Diagnostics(peer)
        ctl, state, pub = pressure_rig(peer, tmp_path, domain_id)
        try:
            before = diag.fresh(peer, 'controller')
            z = conv.ns_to_stamp(0)
            bad = {'pressure_non_finite': [conv.make_pressure(z, 'wheel', v)
                                           for v in BAD_FLOATS]
                   + [conv.make_pressure(z, 'wheel', 2e5, v) for v in BAD_FLOATS],
                   'pressure_out_of_range': [conv.make_pressure(z, 'wheel', -1e3),
                                             conv.make_pressure(z, 'wheel', 5e6)]}
            for msgs in bad.values():
                send_paced(peer, pub, [('now', m) for m in msgs for _ in range(2)])
            peer.spin_for(0.5)
            after = diag.fresh(peer, 'controller')
            assert ctl.alive()
            held = held_pressure(state)
        finally:
            ctl.stop()
    assert held == 200e3
    ok, msg = all_finite(state)
    assert ok, msg
    for reason, msgs in bad.items():
        counted = float(after.get(f'rejected_{reason}', 0)) - float(
            before.get(f'rejected_{reason}', 0))
        assert len(msgs) <= counted <= 2 * len(msgs), (reason, counted)


def test_controller_ignores_a_badly_stamped_tyre_pressure(domain_id, tmp_path):
    """Zero, stale (-5 s) and future (+5 s) stamps, one after the other (the good 200 kPa
    re-sent in between): the held pressure stays 200 kPa."""
    held = {}
    with Peer(domain_id) as peer:
        ctl, state, pub = pressure_rig(peer, tmp_path, domain_id)
        try:
            z = conv.ns_to_stamp(0)
            for kind in ('zero', 'stale', 'future'):
                send_paced(peer, pub, [(kind, conv.make_pressure(z, 'wheel', 150e3))] * 2,
                           pause=0.05)
                peer.spin_for(0.3)
                held[kind] = held_pressure(state)
                send_paced(peer, pub, [('now', conv.make_pressure(z, 'wheel', 200e3))] * 2,
                           pause=0.05)
                assert peer.spin_until(lambda: held_pressure(state) == 200e3, REACT_TIMEOUT_S)
        finally:
            ctl.stop()
    assert held == {k: 200e3 for k in held}, held
