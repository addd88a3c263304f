"""Ctrl-C and supervision as a user meets them: processes, signals, bringup restarting a node.

Time bounds: START_TIMEOUT_S for a loop or a restarted node to get where a test waits for it,
REACT_TIMEOUT_S for a running process to react (ros_helpers: from measured start-up).
"""

import os
import signal
import subprocess
import time

import pytest
from ros_helpers import NodeProcess, Peer, REACT_TIMEOUT_S, ros_env, START_TIMEOUT_S

from tyre_soil_ros import interfaces as itf

pytestmark = pytest.mark.timeout(3 * START_TIMEOUT_S + 2 * REACT_TIMEOUT_S)

SAFE = itf.CONTROLLER_STATE_NAMES.index('safe_state')


def _wait_for_node(peer, name, timeout=START_TIMEOUT_S):
    return peer.spin_until(lambda: name in peer.node.get_node_names(), timeout)


def _double_sigint(proc, gap_s=0.05, timeout=REACT_TIMEOUT_S):
    os.killpg(proc.proc.pid, signal.SIGINT)
    time.sleep(gap_s)                   # the gap between the two signals is what is tested
    try:
        os.killpg(proc.proc.pid, signal.SIGINT)
    except ProcessLookupError:
        pass                            # already gone: fine
    return proc.proc.wait(timeout)


@pytest.mark.parametrize('node', ['simulator', 'estimator', 'controller'])
def test_two_sigints_50_ms_apart_exit_0(node, domain_id, tmp_path):
    log = tmp_path / f'{node}.log'
    proc = NodeProcess(node, domain_id=domain_id, log_path=str(log))
    with Peer(domain_id) as peer:
        proc.start()
        try:
            assert _wait_for_node(peer, node), f'{node} did not start'
            code = _double_sigint(proc)
        finally:
            proc.stop()
    assert code == 0, log.read_text()[-2000:]


def _caught(pid, sig):
    """Whether process ``pid`` has a handler for ``sig`` (SigCgt of /proc/<pid>/status)."""
    with open(f'/proc/{pid}/status', encoding='ascii') as stream:
        mask = next(int(line.split()[1], 16) for line in stream if line.startswith('SigCgt:'))
    return bool(mask >> (sig - 1) & 1)


def _has_open(pid, directory):
    """Whether process ``pid`` has a file under ``directory`` open."""
    fds = f'/proc/{pid}/fd'
    for fd in os.listdir(fds):
        try:
            if os.readlink(os.path.join(fds, fd)).startswith(directory + os.sep):
                return True
        except OSError:
            pass                        # closed meanwhile
    return False


#: Points of a node's start-up the test can see from outside, and what follows them.
STARTUP_POINTS = {
    # The entry point's handlers are in place (SIGTERM caught: CPython catches only SIGINT
    # by itself): the imports of rclpy, numpy, scipy and filterpy follow (0.4-0.9 s of CPU,
    # bench/bench_startup.py).
    'imports': lambda proc: _caught(proc.proc.pid, signal.SIGTERM),
    # rclpy.init has run (it opens the node's log file in ROS_LOG_DIR): the node is built
    # next (parameters, soil library, filter, publishers and subscriptions).
    'construction': lambda proc: _has_open(proc.proc.pid, proc.env['ROS_LOG_DIR']),
}


@pytest.mark.parametrize('point', STARTUP_POINTS)
def test_sigint_while_starting_up_exits_0(point, domain_id, tmp_path):
    """Two SIGINTs 50 ms apart that land during the imports or the node's construction: the
    test waits (polling /proc every millisecond) for the start-up point, then signals.

    Not tested, because no code of the package can run there: a SIGINT before the entry
    point's first instruction (interpreter start-up and ``site``, 40-80 ms on this machine
    with light load, doc/robustness.md) ends a node started from a shell with -2 or a
    KeyboardInterrupt traceback; bringup starts its nodes with SIGINT ignored until their
    handlers are in place (test_a_loop_stopped_as_it_starts_exits_0)."""
    log = tmp_path / 'estimator.log'
    proc = NodeProcess('estimator', domain_id=domain_id, log_path=str(log),
                       env={'ROS_LOG_DIR': str(tmp_path / 'ros_log')}).start()
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not STARTUP_POINTS[point](proc) and proc.alive() and \
                time.monotonic() < deadline:
            time.sleep(0.001)
        assert proc.alive() and STARTUP_POINTS[point](proc), \
            f'start-up point {point!r} not seen; ' + log.read_text()[-2000:]
        # A signal noted during the imports ends the process once they are done: it exits
        # within a start-up (25 s measured at a load average of 15), not at once.
        code = _double_sigint(proc, timeout=START_TIMEOUT_S)
    finally:
        proc.stop()
    assert code == 0, log.read_text()[-2000:]
    assert 'Traceback' not in log.read_text()


def test_a_loop_stopped_as_it_starts_exits_0(domain_id, tmp_path):
    """``Loop.stop`` (bringup's Ctrl-C) the moment the three nodes were started: its SIGINT
    lands while their interpreters start, before any code of the package runs. The nodes
    were started with SIGINT ignored and the stop repeats it until they exit: every node
    exits 0 (with the signal's default action there, -2 or a traceback from ``site``)."""
    from tyre_soil_ros.bringup import Loop, loop_commands
    loop = Loop(loop_commands(), env=ros_env(domain_id), log_dir=str(tmp_path / 'loop'))
    loop.start()
    # Each node ends once its imports are done: within a start-up.
    codes = loop.stop(timeout=START_TIMEOUT_S)
    logs = {name: (tmp_path / 'loop' / f'{name}.log').read_text() for name in codes}
    failed = {name: text[-1500:] for name, text in logs.items() if codes[name] != 0}
    assert not failed, (codes, failed)
    assert not any('Traceback' in text for text in logs.values()), logs


def _children(pid):
    """{node name: pid} of bringup's node processes."""
    out = subprocess.run(['pgrep', '-P', str(pid)], capture_output=True, text=True).stdout
    found = {}
    for child in out.split():
        try:
            with open(f'/proc/{child}/cmdline', 'rb') as stream:
                argv = stream.read().split(b'\0')
        except OSError:
            continue
        for name in ('simulator', 'estimator', 'controller'):
            if argv and any(os.path.basename(a.decode()) == name for a in argv[:2]):
                found[name] = int(child)
    return found


def test_bringup_restarts_a_killed_node_and_the_loop_closes_again(domain_id, tmp_path):
    log = tmp_path / 'bringup.log'
    proc = NodeProcess('bringup', ['--plant', 'paper', '--actuation', 'force',
                                   '--respawn-delay', '0.5'],
                       domain_id=domain_id, log_path=str(log))
    with Peer(domain_id) as peer:
        state = peer.collect(*itf.CONTROLLER_STATE)
        proc.start()
        try:
            closed = peer.spin_until(lambda: state and state[-1].position[SAFE] == 0.0,
                                     START_TIMEOUT_S)
            assert closed, 'the loop did not close'
            estimator = _children(proc.proc.pid)['estimator']
            os.killpg(estimator, signal.SIGKILL)       # the node's own session
            assert peer.spin_until(lambda: state[-1].position[SAFE] == 1.0, REACT_TIMEOUT_S), \
                'the controller did not notice the dead estimator'
            n = len(state)
            assert peer.spin_until(
                lambda: len(state) > n and state[-1].position[SAFE] == 0.0, START_TIMEOUT_S), \
                'the loop did not close again after the restart'
            assert _children(proc.proc.pid)['estimator'] != estimator
            code = _double_sigint(proc)
        finally:
            proc.stop()
    out = log.read_text()
    assert code == 0, out[-3000:]
    assert 'estimator exited with -9; restarting it in 0.5 s' in out
    assert 'estimator restarted (restart 1)' in out
    assert 'bringup: stopped (controller: 0, estimator: 0, simulator: 0); restarts: ' \
        'estimator 1' in out


def test_bringup_gives_up_on_a_node_that_keeps_dying(domain_id, tmp_path):
    """A controller that cannot start (an invalid parameter file) dies at once every time:
    after --max-restarts deaths it is given up on, the others keep running."""
    bad = tmp_path / 'controller_bad.yaml'
    bad.write_text('controller:\n  ros__parameters:\n    ctis_min_kpa: 650.0\n'
                   '    ctis_max_kpa: 600.0\n')
    log = tmp_path / 'bringup.log'
    proc = NodeProcess('bringup', ['--plant', 'paper', '--actuation', 'force',
                                   '--respawn-delay', '0.2', '--max-restarts', '3',
                                   '--restart-window', '60',
                                   '--params-file', f'controller={bad}'],
                       domain_id=domain_id, log_path=str(log))
    with Peer(domain_id) as peer:
        wheel = peer.collect(*itf.WHEEL_SENSOR)
        proc.start()
        try:
            deadline = time.monotonic() + START_TIMEOUT_S
            while time.monotonic() < deadline and 'giving up' not in log.read_text():
                peer.spin_for(0.2)
            # The simulator still publishes after the give-up. The controller can die
            # three times before the simulator's own start-up is over (0.2 s respawns
            # against its 2.2 s start-up under a hog), so its samples are waited for
            # within a start-up, not a fixed second.
            n = len(wheel)
            running = peer.spin_until(lambda: len(wheel) > n + 10, START_TIMEOUT_S)
            code = _double_sigint(proc)
        finally:
            proc.stop()
    out = log.read_text()
    assert 'controller exited with 1 and has died 3 times in 60 s: giving up on it' in out, \
        out[-3000:]
    assert running
    assert code == 1                        # a node was given up on
    assert 'given up: controller' in out
