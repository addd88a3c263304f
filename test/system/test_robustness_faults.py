"""Lost, late and duplicated messages, and dying nodes, with the real executables (issue 8).

Faults are injected by ``python -m tyre_soil_ros.tools.fault_relay`` (seeded) between nodes:
a node's input topics are remapped (``-r sensors/wheel:=faulty/sensors/wheel``) to the
relay's output. Nodes are killed with SIGKILL (their process group) and restarted with the
same command line. Time bounds are checked on message stamps (the controller's and the
estimator's clocks), not on the test's wall clock.
"""

import bisect
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from ros_helpers import deep, Peer, REACT_TIMEOUT_S, ros_env, START_TIMEOUT_S, STARTUP_S
from test_robustness_inputs import all_finite, Diagnostics, stamp_ns, STATE
from tyre_soil_ros import interfaces as itf
from tyre_soil_ros.bringup import Loop, loop_commands
from tyre_soil_ros.loop.deafness import EXIT_DEAF

# Each test starts a loop, may restart a node and waits for /diagnostics a few times: two
# START_TIMEOUT_S and a few REACT_TIMEOUT_S at most (ros_helpers: from measured start-up).
pytestmark = [pytest.mark.ros, pytest.mark.timeout(2 * START_TIMEOUT_S + 6 * REACT_TIMEOUT_S)]

NS = 1_000_000_000
ESTIMATE_TIMEOUT_S = 0.2      # controller defaults (config/controller.yaml)
WATCHDOG_PERIOD_S = 0.05
FORCE_LIMIT_N = 50e3
PRESSURE_RATE_KPA_S = 10.0
FORCE_RATE_N_S = 1e6


def relay_command(topics, name, **params):
    cmd = [sys.executable, '-m', 'tyre_soil_ros.tools.fault_relay', *topics, '--ros-args',
           '-r', f'__node:={name}']
    for key, value in params.items():
        cmd += ['-p', f'{key}:={value}']
    return cmd


def remap(cmd, topics):
    return cmd + [arg for t in topics for arg in ('-r', f'{t}:=faulty/{t}')]


def start(tmp_path, domain_id, commands, name):
    return Loop(commands, env=ros_env(domain_id), log_dir=str(tmp_path / name)).start()


def kill9(loop, name):
    proc = loop.processes[name]
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(5.0)


def restart(loop, name, command=None, log_name=None):
    """Start ``name`` again (its first command, or ``command``)."""
    out = open(os.path.join(loop.log_dir, log_name or f'{name}.restarted.log'), 'wb')
    loop._logs.append(out)
    loop.processes[name] = subprocess.Popen(command or loop.commands[name], env=loop.env,
                                            stdout=out, stderr=subprocess.STDOUT,
                                            start_new_session=True)


def set_params(peer, node, **values):
    client = AsyncParameterClient(peer.node, node)
    assert client.wait_for_services(timeout_sec=REACT_TIMEOUT_S), f'{node} parameter services'
    future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    assert peer.spin_until(future.done, REACT_TIMEOUT_S), f'{node}: set_parameters unanswered'
    results = future.result().results
    assert all(r.successful for r in results), [r.reason for r in results]


def diag_summary(watch):
    """The last /diagnostics of each node, shortened: level, message, the non-zero counters
    and the keys saying why, how many statuses came and how long ago the last one (for a
    failure message)."""
    out = {}
    now = time.monotonic()
    for node, values in watch.diag.latest.items():
        keep = {k: v for k, v in values.items()
                if k in ('_level', '_message', 'valid', 'safe_reason', 'last_rejection',
                         'ticks', 'overruns')
                or (('rejected' in k or 'dropped' in k) and v not in ('0', '0.0'))}
        keep['_statuses'] = watch.diag.count.get(node, 0)
        keep['_last_s_ago'] = round(now - watch.diag.when.get(node, now), 1)
        out[node] = keep
    return out


#: The sensor topics the estimator reads (a failure message lists who publishes and
#: subscribes them, and whether samples reach the Peer).
SENSOR_TOPICS = (itf.WHEEL_SENSOR, itf.DEFLECTION_SENSOR)


def graph_summary(peer, seconds=3.0):
    """For a failure message: the nodes on the domain and the DDS graph of the sensor
    topics as the Peer sees them (node names of publishers and subscribers; a name twice is
    another test's node on this domain) and how many samples of each reach a reader the
    Peer makes now, in ``seconds``."""
    out = {'nodes': sorted(n for n, _ in peer.node.get_node_names_and_namespaces())}
    for spec in SENSOR_TOPICS:
        name = '/' + spec[0]
        got = []
        sub = peer.node.create_subscription(spec[1], spec[0], got.append, deep(spec[2]))
        peer.spin_for(seconds)
        pubs = [i.node_name for i in peer.node.get_publishers_info_by_topic(name)]
        subs = [i.node_name for i in peer.node.get_subscriptions_info_by_topic(name)]
        peer.node.destroy_subscription(sub)
        out[spec[0]] = {'publishers': pubs, 'subscribers': subs,
                        f'samples_in_{seconds:g}s': len(got)}
    return out


def domain_sockets(domain_id):
    """For a failure message: the UDP sockets bound to the ports of ``domain_id`` (RTPS
    port mapping, 7400 + 250 domain + offset: 10 + 2 i discovery, 11 + 2 i data of
    participant i), as ``ss -uanp`` lists them: which process holds which participant's
    ports, and with what queued."""
    low = 7400 + 250 * domain_id
    try:
        lines = subprocess.run(['ss', '-uanpH'], capture_output=True, text=True,
                               timeout=10).stdout.splitlines()
    except (OSError, subprocess.SubprocessError) as exc:
        return str(exc)
    out = []
    for line in lines:
        fields = line.split()
        if len(fields) < 4:
            continue
        port = fields[3].rsplit(':', 1)[-1]
        if port.isdigit() and low <= int(port) < low + 250:
            pid = line.split('pid=')[1].split(',')[0] if 'pid=' in line else '?'
            out.append(f'{int(port) - low}:pid{pid}:q{fields[1]}')
    return sorted(out, key=lambda x: int(x.split(':')[0]))


def alive_or_fail(peer, loop, predicate, timeout, what, watch=None):
    """Spin until ``predicate()``; fail if a node exits. A node that exits deaf
    (EXIT_DEAF: it received nothing from its peers, loop/deafness.py) is started again, up
    to three times, as bringup's supervisor would."""
    deaf = []

    def supervised():
        for name, proc in list(loop.processes.items()):
            if proc.poll() == EXIT_DEAF and len(deaf) < 3:
                deaf.append(name)
                print(f'{name} exited deaf ({EXIT_DEAF}): started again, as bringup would')
                restart(loop, name, log_name=f'{name}.after_deaf_{len(deaf)}.log')
        return predicate() or bool(loop.failed())
    ok = peer.spin_until(supervised, timeout)
    assert not loop.failed(), f'{loop.failed()} exited; logs in {loop.log_dir}'
    assert ok, f'timed out waiting for {what}' + (
        '' if watch is None else f'; last /diagnostics: {diag_summary(watch)}; '
        f'graph: {graph_summary(peer)}; node pids: '
        f'{ {n: p.pid for n, p in loop.processes.items()} }; sockets (offset:pid:recv-q): '
        f'{domain_sockets(int(loop.env["ROS_DOMAIN_ID"]))}')


class Watch:
    """The Peer's view of the loop: estimates, commands, controller state, diagnostics."""

    def __init__(self, peer):
        self.peer = peer
        self.diag = Diagnostics(peer)
        # Deep reader queues: the Peer spins in Python on a loaded machine.
        deep = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                          reliability=ReliabilityPolicy.RELIABLE)
        self.sinkage = peer.collect(*itf.ESTIMATE_SINKAGE[:2], deep)
        self.deflection = peer.collect(*itf.ESTIMATE_DEFLECTION[:2], deep)
        self.force = peer.collect(*itf.FORCE_COMMAND[:2], deep)
        self.pressure = peer.collect(*itf.PRESSURE_COMMAND[:2], deep)
        # The controller's state, and as it arrives the count of closed-loop answers and the
        # index of the last one, so that the conditions waited for cost O(1) per spin (with
        # thousands of messages a scan per spin let a starved Peer fall ever further behind).
        self.state = []
        self.closed_cum = []
        self.last_closed = -1
        peer.node.create_subscription(itf.CONTROLLER_STATE[1], itf.CONTROLLER_STATE[0],
                                      self._on_state, deep)

    def _on_state(self, msg):
        closed = msg.position[STATE['safe_state']] == 0.0
        self.state.append(msg)
        self.closed_cum.append((self.closed_cum[-1] if self.closed_cum else 0) + closed)
        if closed:
            self.last_closed = len(self.state) - 1

    def closed_since(self, start):
        """Closed-loop answers among the state messages since index ``start``."""
        if not self.closed_cum or start >= len(self.closed_cum):
            return 0
        return self.closed_cum[-1] - (self.closed_cum[start - 1] if start > 0 else 0)

    def closed(self, since=0):
        """The controller answers valid estimates (not in its safe state) since index: the
        last 20 state messages, more than 20 since ``since``, are closed-loop answers."""
        c = self.closed_cum
        return bool(self.sinkage) and len(c) - since > 20 and c[-1] - c[-21] == 20

    def safe(self):
        return bool(self.state) and self.state[-1].position[STATE['safe_state']] == 1.0

    def check_outputs(self):
        for store in (self.sinkage, self.deflection, self.force, self.pressure, self.state):
            ok, bad = all_finite(store)
            assert ok, f'non-finite output {bad}'
        f = np.array([m.wrench.force.z for m in self.force])
        assert np.all(np.abs(f) <= FORCE_LIMIT_N)
        p = np.array([m.fluid_pressure for m in self.pressure])
        assert np.all((p >= 100e3) & (p <= 700e3))


def closed_for(watch, start, seconds, count):
    """The controller state messages since index ``start`` span ``seconds`` of stamps and
    ``count`` of them are closed-loop answers (not the safe state)."""
    s = watch.state
    return (len(s) > start + 1 and (stamp_ns(s[-1]) - stamp_ns(s[start])) / NS >= seconds
            and watch.closed_since(start) >= count)


#: The deflection-minus-sinkage error of a closed loop: -62 mm passive (41.6 - 103.7 mm,
#: doc/controller.md), regulated to a tenth of that (mean of |error| over the last second of
#: stamps; on a loaded machine late ticks of the simulator give short spikes).
TAIL_ERROR_M = 6.2e-3


def tail_error(watch, start):
    """Mean |error| of the closed-loop answers in the last second of stamps since index
    ``start`` (inf without any)."""
    errors, last = [], None
    for m in reversed(watch.state[start:]):
        if m.position[STATE['safe_state']] != 0.0:
            continue
        last = stamp_ns(m) if last is None else last
        if stamp_ns(m) <= last - NS:
            break
        errors.append(abs(m.position[STATE['error']]))
    return float(np.mean(errors)) if errors else math.inf


class Throttled:
    """A wait condition evaluated at most every ``period_s`` of wall time (it scans the last
    second of messages: per spin, it would slow a starved Peer down), remembered once true."""

    def __init__(self, predicate, period_s=0.25):
        self.predicate, self.period_s = predicate, period_s
        self.start = time.monotonic()
        self._next, self._true = self.start, False

    def __call__(self):
        if not self._true and time.monotonic() >= self._next:
            self._next = time.monotonic() + self.period_s
            self._true = bool(self.predicate())
        return self._true

    def waited_s(self):
        return time.monotonic() - self.start


def watchdog_due_ns(ticks, period_s=WATCHDOG_PERIOD_S):
    """When the first of a run of the controller's watchdog ticks (its safe-state messages)
    was due, at the latest. A tick's stamp is the node clock when its callback ran, late on a
    loaded machine; the ticks are due on a grid one period apart (rclpy skips those missed),
    so the first was due no later than stamp_k - k period for every k: the least late tick
    of the run bounds it (and the bound is never early)."""
    return min(stamp_ns(m) - k * round(period_s * NS) for k, m in enumerate(ticks))


def holds_since_last_answer(watch, start):
    """Safe-state messages after the last closed-loop one (since index ``start``)."""
    return len(watch.state) - 1 - max(watch.last_closed, start - 1)


def loop_config(**kwargs):
    base = dict(soil='paper_loose_sand', plant='paper', actuation='force', scenario='constant')
    base.update(kwargs)
    return loop_commands(**base)


# -- lost messages ---------------------------------------------------------------------------
def test_drop_30_percent_closes_the_loop_and_100_percent_gives_the_safe_state(
        domain_id, tmp_path):
    """Relay A drops 30 % of the estimator's wheel and deflection measurements; relay B
    (between estimator and controller) passes everything, then duplicates and reorders 20 %
    of the estimates, then drops 100 %."""
    sensors = [itf.WHEEL_SENSOR[0], itf.DEFLECTION_SENSOR[0]]
    estimates = [itf.ESTIMATE_SINKAGE[0], itf.ESTIMATE_DEFLECTION[0]]
    commands = loop_config()
    commands = {'relay_sensors': relay_command(sensors, 'relay_sensors', drop=0.3, seed=1),
                'relay_estimates': relay_command(estimates, 'relay_estimates', seed=2),
                'simulator': commands['simulator'],
                'estimator': remap(commands['estimator'], sensors),
                'controller': remap(commands['controller'], estimates)}
    with Peer(domain_id) as peer:
        w = Watch(peer)
        loop = start(tmp_path, domain_id, commands, 'drop')
        try:
            alive_or_fail(peer, loop, w.closed, START_TIMEOUT_S, 'the loop to close', w)
            n0 = len(w.state)
            # 5 s of closed loop (the force loop settles in ~2.6 s, doc/controller.md) and the
            # commands the checks below need: on a loaded machine the Peer, spinning in
            # Python, receives fewer of them per second, so it waits for them (at least 200,
            # a fifth of the nominal 1000; 60 s is twelve times the 5 s).
            alive_or_fail(peer, loop, lambda: closed_for(w, n0, 5.0, 200), 60.0,
                          '5 s and 200 closed-loop commands', w)
            # And the error regulated (checked below on the same messages). On a loaded
            # machine the chain's latency (two Python relays, a simulator whose ticks stall)
            # can exceed the force loop's delay margin for a while, and the wheel swings until
            # the nodes get the CPU back: seen, 6 s of the estimator re-initialising with its
            # stiffness at its clamp after the loop closed, the error still 10.7 mm at 5 s.
            # Waited for, 60 s more (twelve times the 5 s); asserted below.
            settled = Throttled(lambda: tail_error(w, n0) < TAIL_ERROR_M)
            peer.spin_until(lambda: settled() or bool(loop.failed()), 60.0)
            print(f'30 % drop: waited {settled.waited_s():.1f} s after 5 s of closed loop for '
                  f'the error to be regulated ({tail_error(w, n0) * 1e3:.1f} mm)')
            n1 = len(w.state)            # the window checked below ends where it settled
            relay = w.diag.fresh(peer, 'relay_sensors')
            ctl = w.diag.fresh(peer, 'controller')
            # Duplicated and reordered estimates (20 % each) for 2 s and until the relay has
            # done each more than 20 times (a starved estimator publishes fewer than its 200
            # Hz: seen, 11 duplicates in the 2 s): still closed.
            set_params(peer, 'relay_estimates', duplicate=0.2, reorder=0.2)
            counted = [f'{itf.ESTIMATE_SINKAGE[0]}_{c}' for c in ('duplicated', 'reordered')]
            alive_or_fail(peer, loop, lambda: closed_for(w, n1, 2.0, 150) and all(
                w.diag.number('relay_estimates', key) > 20 for key in counted), 60.0,
                '2 s, 150 closed-loop commands and 20 duplicates and reorders', w)
            dup_relay = w.diag.fresh(peer, 'relay_estimates')
            dup_ctl = w.diag.fresh(peer, 'controller')
            n2 = len(w.state)
            # 100 % drop between estimator and controller.
            set_params(peer, 'relay_estimates', drop=1.0, duplicate=0.0, reorder=0.0)
            # Held for good: ten holds (0.5 s of watchdog ticks) after the last answer (on a
            # loaded machine the loop may have dropped into the safe state and out of it
            # before the drop took effect).
            alive_or_fail(peer, loop, lambda: holds_since_last_answer(w, n2) >= 10,
                          REACT_TIMEOUT_S, 'the safe state')
            peer.spin_for(1.0)
            safe_diag = w.diag.fresh(peer, 'controller')
        finally:
            loop.stop()
    w.check_outputs()
    # The relay dropped 30 % (binomial: within 4 sigma = 4 sqrt(0.3 * 0.7 / n)).
    for topic in sensors:
        received = float(relay[f'{topic}_received'])
        dropped = float(relay[f'{topic}_dropped'])
        assert received > 500
        assert dropped / received == pytest.approx(0.3, abs=4 * math.sqrt(0.21 / received))
    # Every command the controller sent while closed answers estimates the estimator
    # published: its stamp is the newer stamp of a sinkage and a deflection estimate whose
    # stamps are within stamp_tolerance_s (0.5 ms) of each other, and its error is exactly
    # deflection - sinkage of those two; stamps strictly increasing: no command is based on
    # stale or reused data. (The simulator stamps with the node clock, spreading each tick's
    # samples back over the wall time, so two samples can fall within the tolerance.)
    tol = int(0.0005 * NS)
    sink = sorted((stamp_ns(m), m.vector.x) for m in w.sinkage)
    defl = sorted((stamp_ns(m), m.vector.x) for m in w.deflection)

    def near(series, t):
        lo = bisect.bisect_left(series, (t - tol, -math.inf))
        hi = bisect.bisect_right(series, (t, math.inf))
        return series[lo:hi]
    first = min(stamp_ns(w.sinkage[0]), stamp_ns(w.deflection[0]))   # the Peer's discovery
    closed = [m for m in w.state[n0:n1] if m.position[STATE['safe_state']] == 0.0
              and stamp_ns(m) > first]
    assert len(closed) > 100, f'{len(closed)} closed-loop commands in 5 s; {ctl}'
    stamps = [stamp_ns(m) for m in closed]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    checked = 0
    for m in closed:
        t = stamp_ns(m)
        if not (near(sink, t) and near(defl, t)):
            continue          # the Peer itself missed these estimates (it spins in Python)
        pairs = [(sv, dv) for ts, sv in near(sink, t) for td, dv in near(defl, t)
                 if max(ts, td) == t and abs(ts - td) <= tol]
        assert pairs, f'command at {t} answers no published estimate pair'
        error = m.position[STATE['error']]
        assert min(abs(error - (dv - sv)) for sv, dv in pairs) < 1e-12, (error, pairs)
        checked += 1
    assert checked > 0.8 * len(closed), f'only {checked} of {len(closed)} commands checked'
    # The loop is closed: the error is regulated (TAIL_ERROR_M) over the last second.
    tail = [m.position[STATE['error']] for m in closed if stamp_ns(m) > stamps[-1] - NS]
    assert np.mean(np.abs(tail)) < TAIL_ERROR_M, f'error {np.mean(np.abs(tail)) * 1e3:.1f} mm'
    assert ctl['safe_state'] == 'False'
    # Duplicates are ignored (that stamp is already answered) and a reordered (older)
    # estimate never pairs with a newer one: the loop stays closed and answers each stamp
    # once, in order.
    topic = itf.ESTIMATE_SINKAGE[0]
    assert float(dup_relay[f'{topic}_duplicated']) > 20
    assert float(dup_relay[f'{topic}_reordered']) > 20
    assert dup_ctl['safe_state'] == 'False'
    phase = [stamp_ns(m) for m in w.state[n1:n2] if m.position[STATE['safe_state']] == 0.0]
    assert len(phase) > 100 and all(b > a for a, b in zip(phase, phase[1:]))
    # 100 % drop: the watchdog tick that enters the safe state is due within the estimate
    # timeout plus one watchdog period of the last answered estimate's arrival (+ 30 ms for
    # timer jitter), and runs no earlier than the timeout after it: of its stamp plus its age
    # when it arrived (the controller reports that age). Its callback may run late
    # (watchdog_due_ns; seen under the hog: its stamp 0.33 s after the arrival, 0.28 allowed).
    last_closed = max(i for i, m in enumerate(w.state)
                      if m.position[STATE['safe_state']] == 0.0)
    first_safe = w.state[last_closed + 1]
    after = [m for m in w.state[last_closed + 1:]]      # the hold: one per watchdog tick
    age = float(safe_diag['estimate_age_ms']) / 1e3
    gap = (stamp_ns(first_safe) - stamp_ns(w.state[last_closed])) / NS
    due = (watchdog_due_ns(after) - stamp_ns(w.state[last_closed])) / NS
    assert ESTIMATE_TIMEOUT_S <= gap - age, (gap, age)
    assert due - age <= ESTIMATE_TIMEOUT_S + WATCHDOG_PERIOD_S + 0.03, (due, gap, age)
    assert all(m.position[STATE['output']] == 0.0 for m in after), 'force not zero'
    held = [m.position[STATE['pressure_setpoint']] for m in after]
    assert max(held) == min(held), 'pressure not held'
    assert safe_diag['safe_state'] == 'True' and safe_diag['safe_reason'] == 'stale_estimate'
    assert safe_diag['_level'] == 1


# -- late messages ---------------------------------------------------------------------------
NODES = ('estimator', 'controller', 'simulator')


def _num(status, key):
    return float(status.get(key, 0))


#: What each phase of the delay test brings about, on the latest statuses and the controller's
#: safe flag (the test waits for it, then checks the statuses in detail).
PHASE_DONE = {
    'L0.3': lambda d, safe: safe and d['controller'].get('safe_reason') == 'stale_estimate'
    and _num(d['controller'], 'rejected_stale_stamp') > 100,
    'L0.7': lambda d, safe: d['simulator'].get('force_command_watchdog') == 'timeout'
    and _num(d['simulator'], 'force_command_rejected_stale_stamp') > 10,
    'S0.3': lambda d, safe: safe and d['estimator'].get('valid') == 'True'
    and _num(d['estimator'], 'estimate_age_max_s') > 0.25
    and d['controller'].get('safe_reason') == 'stale_estimate',
    'S1.5': lambda d, safe: safe and d['estimator'].get('valid') == 'False'
    and _num(d['estimator'], 'wheel_rejected_stale_stamp') > 100,
}


def test_delayed_inputs_are_flagged_not_treated_as_fresh(domain_id, tmp_path):
    """Relay L delays the links estimator -> controller and controller -> simulator, relay S
    the estimator's measurements. Messages keep their stamps, so a late one is old:

    * L 0.3 s: the controller rejects the estimates as too old (force actuation answers up
      to 0.15 s, inside the force loop's delay margin): none answered for 0.2 s, safe state;
    * L 0.7 s: the simulator also rejects the commands (timeout 0.5 s): watchdog, passive;
    * S 0.3 s: the estimator re-runs the late measurements and stays valid, but its
      estimates are 0.3 s old, too old for the force loop: safe state;
    * S 1.5 s: the measurements are beyond max_stamp_age_s (1 s): rejected as stale;
    * no delay: the loop closes again.
    """
    sensors = [itf.WHEEL_SENSOR[0], itf.DEFLECTION_SENSOR[0]]
    links = [itf.ESTIMATE_SINKAGE[0], itf.ESTIMATE_DEFLECTION[0], itf.FORCE_COMMAND[0],
             itf.PRESSURE_COMMAND[0]]
    base = loop_config()
    commands = {'relay_s': relay_command(sensors, 'relay_s', seed=3),
                'relay_l': relay_command(links, 'relay_l', seed=4),
                'simulator': remap(base['simulator'], links[2:]),
                'estimator': remap(base['estimator'], sensors),
                'controller': remap(base['controller'], links[:2])}
    phases = {}
    with Peer(domain_id) as peer:
        w = Watch(peer)
        loop = start(tmp_path, domain_id, commands, 'delay')
        try:
            alive_or_fail(peer, loop, w.closed, START_TIMEOUT_S, 'the loop to close', w)
            for name, relay, delay in (('L0.3', 'relay_l', 0.3), ('L0.7', 'relay_l', 0.7),
                                       ('S0.3', 'relay_s', 0.3), ('S1.5', 'relay_s', 1.5)):
                if name == 'S0.3':
                    set_params(peer, 'relay_l', delay_s=0.0)
                set_params(peer, relay, delay_s=delay)
                # Wait for what the phase brings about (on statuses sent after the change),
                # then take the statuses the assertions below check.
                counts = dict(w.diag.count)
                peer.spin_until(lambda: all(w.diag.count.get(n, 0) >= counts.get(n, 0) + 2
                                            for n in NODES) and PHASE_DONE[name](
                                                w.diag.latest, w.safe()),
                                delay + REACT_TIMEOUT_S)
                phases[name] = {n: w.diag.fresh(peer, n) for n in NODES}
                phases[name]['safe'] = w.safe()
                alive_or_fail(peer, loop, lambda: True, 0.0, 'nodes alive')
            set_params(peer, 'relay_s', delay_s=0.0)
            n = len(w.state)
            alive_or_fail(peer, loop, lambda: w.closed(n), REACT_TIMEOUT_S,
                          'the loop to close again', w)
        finally:
            loop.stop()
    w.check_outputs()

    def num(phase, node, key):
        return float(phases[phase][node].get(key, 0))
    assert phases['L0.3']['safe']
    assert phases['L0.3']['controller']['safe_reason'] == 'stale_estimate'
    assert num('L0.3', 'controller', 'rejected_stale_stamp') > 100
    assert phases['L0.3']['simulator']['force_command_watchdog'] == 'ok'   # 0.3 < 0.5 s
    assert num('L0.7', 'simulator', 'force_command_rejected_stale_stamp') > 10
    assert phases['L0.7']['simulator']['force_command_watchdog'] == 'timeout'
    assert phases['L0.7']['simulator']['_level'] == 1
    # S 0.3 s: the estimator re-runs the late measurements from its history (0.5 s) and
    # stays valid, but its estimates are 0.3 s old, older than the force loop answers (0.15
    # s, schemas/controller.py; the pressure loop answers them: test_lagged_inputs.py).
    assert phases['S0.3']['safe']
    assert phases['S0.3']['estimator']['valid'] == 'True'
    assert phases['S0.3']['controller']['safe_reason'] == 'stale_estimate'
    # (A delay common to both sensors keeps them in order: nothing to re-run, but the
    # estimator reports the age of what it publishes.)
    assert num('S0.3', 'estimator', 'estimate_age_max_s') > 0.25
    assert num('S1.5', 'estimator', 'wheel_rejected_stale_stamp') > 100
    assert phases['S1.5']['estimator']['valid'] == 'False' and phases['S1.5']['safe']


# -- dying nodes -----------------------------------------------------------------------------
def steps_across(state, start, pressure_rate=PRESSURE_RATE_KPA_S):
    """Largest pressure-setpoint step between consecutive controller messages after index
    ``start``, relative to what the rate limit allows over their stamp difference (Pa)."""
    worst = 0.0
    for a, b in zip(state[start:], state[start + 1:]):
        dt = (stamp_ns(b) - stamp_ns(a)) / NS
        if dt <= 0.0:        # safe (node clock) -> closed (estimate stamp): the first update
            dt = WATCHDOG_PERIOD_S       # after a gap uses dt = watchdog_period_s
        i = STATE['pressure_setpoint']
        step = abs(b.position[i] - a.position[i])
        worst = max(worst, step - pressure_rate * 1e3 * dt)
    return worst


def assert_closed_within(state, t_restart_ns, node, first_output=None):
    """The first closed-loop command after a restart, printed: seconds from the restart to
    the restarted node's first output (``first_output``: a stamped message) and to the closed
    loop. Most of it is the node's start-up (interpreter, imports), which takes longer the
    busier the machine is: its 5 s target is measured by ``bench/bench_startup.py``, not here.
    Bounded here: the start-up by the slowest measured (``STARTUP_S``) plus discovery, and the
    time from the first output on by a running process's reaction (``REACT_TIMEOUT_S``): a
    loop that waits for something after its node is up fails."""
    closed = [m for m in state if m.position[STATE['safe_state']] == 0.0]
    assert closed, f'no closed-loop command after the {node} restart'
    total = (stamp_ns(closed[0]) - t_restart_ns) / NS
    start = None if first_output is None else (stamp_ns(first_output) - t_restart_ns) / NS
    print(f'{node} restart -> first output {start} s, closed loop {total:.2f} s')
    assert total <= STARTUP_S + REACT_TIMEOUT_S, f'closed {total:.2f} s after the {node} restart'
    if start is not None:
        assert total - start <= REACT_TIMEOUT_S, \
            f'closed {total - start:.2f} s after the restarted {node} started publishing'


def test_kill_and_restart_the_estimator(domain_id, tmp_path):
    """kill -9 the estimator: the controller holds (safe state, zero force, pressure held)
    within its timeout plus one period; restarted, the loop is closed again (the time is
    printed) and the pressure command never steps more than its rate limit allows."""
    fast_ctis = {'ctis_time_constant_s': 1.0, 'ctis_max_rate_kpa_per_s': 100.0}
    commands = loop_config(plant='pressure', actuation='pressure',
                           extra={'simulator': fast_ctis})
    with Peer(domain_id) as peer:
        w = Watch(peer)
        loop = start(tmp_path, domain_id, commands, 'kill_estimator')
        try:
            alive_or_fail(peer, loop, w.closed, START_TIMEOUT_S, 'the loop to close', w)
            peer.spin_for(2.0)          # the pressure moves away from its nominal value
            t_kill = peer.node.get_clock().now().nanoseconds
            kill9(loop, 'estimator')
            assert peer.spin_until(w.safe, REACT_TIMEOUT_S), 'controller not in its safe state'
            peer.spin_for(1.0)
            safe_diag = w.diag.fresh(peer, 'controller')
            n_restart = len(w.state)
            t_restart = peer.node.get_clock().now().nanoseconds
            restart(loop, 'estimator')
            alive_or_fail(peer, loop, lambda: w.closed(n_restart), START_TIMEOUT_S,
                          'a closed loop', w)
            peer.spin_for(1.0)
        finally:
            loop.stop()
    w.check_outputs()
    assert_closed_within([m for m in w.state if stamp_ns(m) > t_restart], t_restart,
                         'estimator', next((m for m in w.sinkage if stamp_ns(m) > t_restart),
                                           None))
    # Hold: the first safe message after the kill comes within timeout + period (+30 ms
    # jitter) of the arrival of the last answer before it, its stamp plus its age then
    # (messages of one publisher arrive in order).
    flag = STATE['safe_state']
    first_safe = next(i for i, m in enumerate(w.state)
                      if m.position[flag] == 1.0 and stamp_ns(m) > t_kill)
    last = max(i for i in range(first_safe) if w.state[i].position[flag] == 0.0)
    safe = [m for m in w.state[first_safe:] if stamp_ns(m) <= t_restart]
    gap = (watchdog_due_ns(safe) - stamp_ns(w.state[last])) / NS   # its tick was due then
    age = float(safe_diag['estimate_age_ms']) / 1e3
    assert gap - age <= ESTIMATE_TIMEOUT_S + WATCHDOG_PERIOD_S + 0.03, (
        f'{gap:.3f} s from the last answer (age {age:.3f} s) to the first hold\'s tick; '
        '(stamp - kill s, safe) around '
        'them: ' + str([(round((stamp_ns(m) - t_kill) / NS, 3), m.position[flag])
                        for m in w.state[max(last - 3, 0):first_safe + 2]]))
    assert all(m.position[STATE['output']] == 0.0 for m in safe)
    held = {m.position[STATE['pressure_setpoint']] for m in safe}
    assert len(held) == 1, 'pressure not held'
    assert held.pop() < 270e3, 'the loop had not moved the pressure (test has no power)'
    assert safe_diag['safe_reason'] == 'stale_estimate' and safe_diag['_level'] == 1
    # No jump: the setpoint never steps faster than its 10 kPa/s rate limit (+ 1 Pa).
    assert steps_across(w.state, last - 5) <= 1.0


def test_kill_and_restart_the_simulator(domain_id, tmp_path):
    """kill -9 the simulator: no measurements, the estimates go invalid, the controller
    holds; restarted (fresh plant), the loop closes again."""
    commands = loop_config()
    with Peer(domain_id) as peer:
        w = Watch(peer)
        loop = start(tmp_path, domain_id, commands, 'kill_simulator')
        try:
            alive_or_fail(peer, loop, w.closed, START_TIMEOUT_S, 'the loop to close', w)
            kill9(loop, 'simulator')
            assert peer.spin_until(w.safe, REACT_TIMEOUT_S), 'controller not in its safe state'
            peer.spin_for(0.5)
            safe_diag = w.diag.fresh(peer, 'controller')
            n_restart = len(w.state)
            t_restart = peer.node.get_clock().now().nanoseconds
            restart(loop, 'simulator')
            alive_or_fail(peer, loop, lambda: w.closed(n_restart), START_TIMEOUT_S,
                          'a closed loop', w)
        finally:
            loop.stop()
    w.check_outputs()
    assert_closed_within([m for m in w.state if stamp_ns(m) > t_restart], t_restart,
                         'simulator')
    assert safe_diag['safe_state'] == 'True'
    assert safe_diag['safe_reason'] in ('flagged_invalid', 'stale_estimate')
    held = [m for m in w.state[:n_restart] if m.position[STATE['safe_state']] == 1.0]
    assert held and all(m.position[STATE['output']] == 0.0 for m in held)


def test_kill_and_restart_the_controller(domain_id, tmp_path):
    """kill -9 the controller: the simulator's watchdog falls back to passive (force 0)
    within its command timeout; restarted, the loop closes again and the restarted
    controller starts from zero force, the passive value (no jump)."""
    commands = loop_config()
    with Peer(domain_id) as peer:
        w = Watch(peer)
        loop = start(tmp_path, domain_id, commands, 'kill_controller')
        try:
            alive_or_fail(peer, loop, w.closed, START_TIMEOUT_S, 'the loop to close', w)
            kill9(loop, 'controller')
            assert peer.spin_until(
                lambda: w.diag.get('simulator', 'force_command_watchdog') == 'timeout',
                REACT_TIMEOUT_S)
            sim_diag = w.diag.fresh(peer, 'simulator')
            n_restart = len(w.state)
            t_restart = peer.node.get_clock().now().nanoseconds
            restart(loop, 'controller')
            alive_or_fail(peer, loop, lambda: w.closed(n_restart), START_TIMEOUT_S,
                          'a closed loop', w)
            # The restarted controller can close its loop (0.6 s) before the simulator has
            # matched its new publisher (DDS discovery): wait for the simulator to obey.
            deadline = time.monotonic() + REACT_TIMEOUT_S
            sim_after = w.diag.fresh(peer, 'simulator')
            while sim_after.get('force_command_watchdog') != 'ok' and \
                    time.monotonic() < deadline:
                sim_after = w.diag.fresh(peer, 'simulator')
        finally:
            loop.stop()
    w.check_outputs()
    assert_closed_within([m for m in w.state if stamp_ns(m) > t_restart], t_restart,
                         'controller', next(m for m in w.state if stamp_ns(m) > t_restart))
    assert sim_diag['_level'] == 1 and 'timed out' in sim_diag['_message']
    assert float(sim_diag['force_command_timeouts']) >= 1
    assert sim_after['force_command_watchdog'] == 'ok'
    # The restarted controller starts from zero force (the passive value the plant fell
    # back to) and is rate-limited from there: the first force the Peer sees is within the
    # rate limit times the time since the restart, every later step within the rate limit.
    # (Safe-state messages carry the node clock, closed-loop ones the older estimate stamp,
    # so stamps can step back at the transition; the first update after a gap uses
    # dt = watchdog_period_s.)
    restarted = [m for m in w.state if stamp_ns(m) > t_restart]
    out = STATE['output']
    elapsed = (stamp_ns(restarted[0]) - t_restart) / NS
    assert abs(restarted[0].position[out]) <= FORCE_RATE_N_S * max(elapsed, 0.0) + 1e-6
    for a, b in zip(restarted, restarted[1:]):
        dt = max((stamp_ns(b) - stamp_ns(a)) / NS, WATCHDOG_PERIOD_S)
        assert abs(b.position[out] - a.position[out]) <= FORCE_RATE_N_S * dt + 1e-6


RESTART_RATE_KPA_S = 2.0
#: Four time constants of the test's CTIS (0.5 s): after a kill the tyre pressure, lagging
#: its last command by up to rate x tau = 25 kPa, is within 2 % of that lag (0.5 kPa) of the
#: held value.
CTIS_SETTLE_S = 2.0


# Found by this test: a restarted controller used to hold nominal_pressure_kpa (276 kPa)
# instead of the pressure the tyre had, a 153 kPa step with pressure actuation.
def test_restarted_controller_continues_from_the_held_pressure(domain_id, tmp_path):
    """Pressure actuation: after a kill -9 of the controller the simulator holds the tyre
    pressure where it was; the restarted controller's first pressure command should continue
    from the pressure it measured there (within 5 kPa), not jump back to its nominal one."""
    fast_ctis = {'ctis_time_constant_s': 0.5, 'ctis_max_rate_kpa_per_s': 200.0}
    commands = loop_config(plant='pressure', actuation='pressure',
                           extra={'simulator': fast_ctis,
                                  'controller': {'pressure_rate_kpa_per_s': 50.0}})
    # The restarted controller moves its setpoint slowly: the Peer may not see its first
    # commands (published before DDS has matched the new writer with the Peer's reader), so
    # the first one seen may be a closed-loop one, up to RESTART_RATE_KPA_S x its time since
    # the restart away from the hold; the bug's jump to the nominal is ~150 kPa.
    restarted_command = loop_config(
        plant='pressure', actuation='pressure',
        extra={'simulator': fast_ctis,
               'controller': {'pressure_rate_kpa_per_s': RESTART_RATE_KPA_S}})['controller']
    with Peer(domain_id) as peer:
        w = Watch(peer)
        measured = peer.collect(*itf.PRESSURE_SENSOR[:2], deep(itf.PRESSURE_SENSOR[2]))
        loop = start(tmp_path, domain_id, commands, 'restart_pressure')
        try:
            alive_or_fail(peer, loop, w.closed, START_TIMEOUT_S, 'the loop to close', w)
            peer.spin_for(3.0)
            t_kill = peer.node.get_clock().now().nanoseconds
            kill9(loop, 'controller')
            peer.spin_for(CTIS_SETTLE_S + 0.5)
            t_restart = peer.node.get_clock().now().nanoseconds
            restart(loop, 'controller', restarted_command)
            # The newest command only (messages of one writer arrive in order, and the
            # restarted controller's stamps are all later): a scan of every command on each
            # spin starved the Peer until it lost 8 s of the best-effort measurements.
            alive_or_fail(peer, loop, lambda: bool(w.pressure) and stamp_ns(w.pressure[-1]) >
                          t_restart, START_TIMEOUT_S, 'the restarted controller')
        finally:
            loop.stop()
    # The pressure the restarted controller measured before its first command: it holds the
    # tyre's measured pressure until its first valid estimate (sensors/tyre_pressure). The
    # tyre is held from the kill on, and CTIS_SETTLE_S after it the pressure has settled on
    # the held value: every measurement stamped from then to the first command is what the
    # controller could have measured (a Peer starved of CPU loses best-effort samples, a
    # whole second of them seen). Compared with them, not with the truth at the command's
    # stamp: on a loaded machine the simulator stalls for seconds and then steps the plant
    # through them at once, stamping those steps back over the stall, so the truth at a stamp
    # is not what the tyre had when the controller measured it (seen: 18 kPa off, with truth
    # samples 4 s apart).
    first_msg = next(m for m in w.pressure if stamp_ns(m) > t_restart)
    first = first_msg.fluid_pressure
    near = [m.fluid_pressure for m in measured
            if t_kill + CTIS_SETTLE_S * NS <= stamp_ns(m) <= stamp_ns(first_msg)]
    assert near, ('no tyre pressure measured between the settled hold and the first command; '
                  'offsets of the nearest (s): ' + str(sorted(
                      ((stamp_ns(m) - stamp_ns(first_msg)) / NS for m in measured),
                      key=abs)[:3]) +
                  f' of {len(measured)}')
    held = min(near, key=lambda p: abs(p - first))
    assert held < 250e3, 'the loop had not moved the pressure (test has no power)'
    since_s = (stamp_ns(first_msg) - t_restart) / NS
    bound = 5e3 + RESTART_RATE_KPA_S * 1e3 * max(since_s, 0.0)
    assert abs(first - held) <= bound, f'first command seen {first / 1e3:.1f} kPa ' \
        f'{since_s:.2f} s after the restart (bound {bound / 1e3:.1f} kPa), tyre measured ' \
        f'at {min(near) / 1e3:.1f}-{max(near) / 1e3:.1f} kPa while held'


def test_fault_process_is_seeded_and_has_the_set_fractions():
    """The relay's decisions (ROS-free): reproducible per seed, fractions as set."""
    from tyre_soil_ros.tools.fault_relay import FaultProcess, topic_spec
    n = 20_000
    runs = []
    for _ in range(2):
        f = FaultProcess([7, 0])
        runs.append([f.decide(0.3, 0.1, 0.05, 0.01) for _ in range(n)])
    assert runs[0] == runs[1]
    copies = np.array([c for c, _, _ in runs[0]])
    holds = np.array([h for _, h, _ in runs[0]])
    jitter = np.array([j for c, _, j in runs[0] if c])
    for observed, p in ((np.mean(copies == 0), 0.3), (np.mean(copies == 2), 0.7 * 0.1),
                        (np.mean(holds), 0.7 * 0.05)):
        assert observed == pytest.approx(p, abs=4 * math.sqrt(p * (1 - p) / n))
    assert 0.0 <= jitter.min() and jitter.max() <= 0.01
    assert f.received == n and f.dropped == int(np.sum(copies == 0))
    assert runs[0] != [FaultProcess([8, 0]).decide(0.3, 0.1, 0.05, 0.01) for _ in range(n)]
    assert topic_spec('sensors/wheel') == itf.WHEEL_SENSOR
    assert topic_spec('chatter:std_msgs/msg/String')[2] == itf.RELIABLE
    with pytest.raises(ValueError, match='not in tyre_soil_ros.interfaces'):
        topic_spec('chatter')
