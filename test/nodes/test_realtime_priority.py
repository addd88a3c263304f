"""``realtime_priority`` on real node processes (node_main.apply_realtime_priority).

Set: every thread of the node's process, its DDS threads and the executor's included, runs
under SCHED_FIFO at the priority. Refused (the process has no CAP_SYS_NICE and an rtprio
limit of 0, as an unprivileged user's usually has): a warning that names the cause, every
thread at normal scheduling, and the node still works. ``bringup --realtime-priority`` gives
it to every node of the loop, which closes as at normal priority.

The set case needs a machine that permits SCHED_FIFO (root, or an rtprio limit); without one
it is skipped (the refused case then is the machine's own)."""

import os
import subprocess
import sys
import time

import pytest

from ros_helpers import NodeProcess, Peer, REACT_TIMEOUT_S, START_TIMEOUT_S
from tyre_soil_ros import interfaces as itf

PRIORITY = 20
#: The controller's state: position[SAFE] is 1 while it holds its safe state.
SAFE = 0


def fifo_permitted():
    """Whether a process started here may take SCHED_FIFO (tried in a child)."""
    probe = 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))'
    return subprocess.run([sys.executable, '-c', probe], capture_output=True).returncode == 0


def policies(pid):
    """{thread id: (policy, priority)} of a process's threads."""
    out = {}
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            out[int(tid)] = (os.sched_getscheduler(int(tid)),
                             os.sched_getparam(int(tid)).sched_priority)
        except OSError:
            pass                        # a thread that ended meanwhile
    return out


def wait_for_text(path, texts, alive, timeout):
    """The file's text once it holds every one of ``texts`` (None after ``timeout`` or once
    ``alive()`` is False)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and alive():
        text = path.read_text() if path.exists() else ''
        if all(t in text for t in texts):
            return text
        time.sleep(0.05)
    return None


def controller(domain_id, tmp_path, prefix=()):
    node = NodeProcess('controller', ['--ros-args', '-p', f'realtime_priority:={PRIORITY}'],
                       domain_id=domain_id, log_path=str(tmp_path / 'controller.log'))
    node.cmd = [*prefix, *node.cmd]
    return node


def subscribed(peer):
    """The controller's estimate reader is in the graph: its DDS participant is up."""
    return peer.spin_until(lambda: peer.node.count_subscribers(
        '/' + itf.ESTIMATE_SINKAGE.name) > 0, REACT_TIMEOUT_S)


def test_a_node_with_realtime_priority_runs_every_thread_under_sched_fifo(domain_id, tmp_path):
    if not fifo_permitted():
        pytest.skip('this machine does not permit SCHED_FIFO (no CAP_SYS_NICE, rtprio 0)')
    with Peer(domain_id) as peer, controller(domain_id, tmp_path) as node:
        text = wait_for_text(tmp_path / 'controller.log',
                             [f'realtime_priority: SCHED_FIFO {PRIORITY} on the'],
                             node.alive, START_TIMEOUT_S)
        assert text, (tmp_path / 'controller.log').read_text()[-2000:]
        assert subscribed(peer), 'the controller is not in the graph'
        threads = policies(node.proc.pid)
        # The process's threads: the interpreter's, rclpy's and Fast DDS's (14 here).
        assert len(threads) >= 5, threads
        assert set(threads.values()) == {(os.SCHED_FIFO, PRIORITY)}, threads
        assert node.stop() == 0


def test_a_refused_realtime_priority_is_a_warning_and_the_node_runs(domain_id, tmp_path):
    """Without CAP_SYS_NICE (setpriv drops it from the bounding set, so not even root keeps
    it) and with an rtprio limit of 0 (prlimit), the system refuses SCHED_FIFO."""
    tools = ['prlimit', 'setpriv']
    if not all(any(os.access(os.path.join(d, t), os.X_OK)
                   for d in os.environ.get('PATH', '').split(os.pathsep)) for t in tools):
        pytest.skip('needs prlimit and setpriv (util-linux)')
    prefix = ['prlimit', '--rtprio=0:0', 'setpriv', '--bounding-set', '-sys_nice']
    with Peer(domain_id) as peer, controller(domain_id, tmp_path, prefix) as node:
        text = wait_for_text(tmp_path / 'controller.log',
                             [f'realtime_priority {PRIORITY} refused (PermissionError'],
                             node.alive, START_TIMEOUT_S)
        assert text, (tmp_path / 'controller.log').read_text()[-2000:]
        assert 'needs CAP_SYS_NICE or an rtprio limit (ulimit -r) of at least 20' in text
        assert 'running at normal priority' in text
        assert subscribed(peer), 'the controller is not in the graph'
        threads = policies(node.proc.pid)
        assert set(p for p, _ in threads.values()) == {os.SCHED_OTHER}, threads
        assert node.stop() == 0


def test_bringup_realtime_priority_reaches_every_node_and_the_loop_closes(
        domain_id, tmp_path):
    bad = subprocess.run([NodeProcess('bringup').cmd[0], '--realtime-priority', '99'],
                         capture_output=True, text=True, timeout=START_TIMEOUT_S)
    assert bad.returncode == 2
    assert "--realtime-priority: '99': expected an integer from 0 to 98" in bad.stderr
    if not fifo_permitted():
        pytest.skip('this machine does not permit SCHED_FIFO (no CAP_SYS_NICE, rtprio 0)')
    logs = tmp_path / 'logs'
    loop = NodeProcess('bringup', ['--plant', 'paper', '--actuation', 'force',
                                   '--realtime-priority', str(PRIORITY), '--log-dir', str(logs)],
                       domain_id=domain_id, log_path=str(tmp_path / 'bringup.log'))
    with Peer(domain_id) as peer:
        state = peer.collect(*itf.CONTROLLER_STATE)
        with loop:
            assert peer.spin_until(lambda: state and state[-1].position[SAFE] == 0.0,
                                   START_TIMEOUT_S), 'the loop did not close'
            for name in ('simulator', 'estimator', 'controller'):
                assert wait_for_text(logs / f'{name}.log',
                                     [f'realtime_priority: SCHED_FIFO {PRIORITY} on the'],
                                     loop.alive, REACT_TIMEOUT_S), name
            code = loop.stop()
    assert code == 0, (tmp_path / 'bringup.log').read_text()[-2000:]
