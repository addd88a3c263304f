"""node_main.watch_deafness on a real node process: a node whose subscribed topic stays
matched with publishers its ROS graph does not list exits with 75 (EXIT_DEAF) after
``deaf_exit_s``; a node whose graph lists them keeps running.

The deaf state itself (a restarted process that receives no data from its peers, so its graph
never learns of their publishers; loop/deafness.py) cannot be produced on demand, so the first
test's controller answers every graph query with 0 publishers: its readers are matched over
real DDS with the test's publisher, and the graph reads as in the deaf state. The second test
is the real controller with a real graph, the common case that must not exit."""

import os
import subprocess
import sys
import time

from ros_helpers import Peer, REACT_TIMEOUT_S, ros_env, START_TIMEOUT_S
from tyre_soil_ros import interfaces as itf
from tyre_soil_ros.loop.deafness import EXIT_DEAF

AFTER_S = 1.0
NODE = """
import sys
from tyre_soil_ros import node_main
from tyre_soil_ros.controller_node import ControllerNode


class GraphWithoutPublishers(ControllerNode):
    def count_publishers(self, topic_name):
        return 0


node_class = GraphWithoutPublishers if sys.argv[1] == 'deaf' else ControllerNode
raise SystemExit(node_main.run(node_class, 'controller',
                               ['--ros-args', '-p', 'deaf_exit_s:={after}']))
""".format(after=AFTER_S)


def start(kind, domain_id, tmp_path):
    log = open(tmp_path / f'{kind}.log', 'wb')
    proc = subprocess.Popen([sys.executable, '-c', NODE, kind], env=ros_env(domain_id),
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    return proc, log


def stop(proc, log):
    if proc.poll() is None:
        os.killpg(proc.pid, 9)
    proc.wait(10.0)
    log.close()


def published_until(peer, pub, predicate, timeout):
    """Publish estimates (so the readers stay matched and fed) until ``predicate()``."""
    def step():
        pub.publish(itf.ESTIMATE_SINKAGE.type())
        return predicate()
    return peer.spin_until(step, timeout)


def test_a_node_whose_graph_lists_no_matched_publisher_exits_75(domain_id, tmp_path):
    with Peer(domain_id) as peer:
        proc, log = start('deaf', domain_id, tmp_path)
        try:
            # No publisher at all: not deaf, however long (a few waits).
            assert peer.spin_until(lambda: peer.node.count_subscribers(
                '/' + itf.ESTIMATE_SINKAGE.name) > 0, START_TIMEOUT_S), 'controller not up'
            peer.spin_for(4 * AFTER_S)
            assert proc.poll() is None, 'exited without a matched publisher'
            pub = itf.publisher(peer.node, itf.ESTIMATE_SINKAGE)
            t0 = time.monotonic()
            assert published_until(peer, pub, lambda: proc.poll() is not None,
                                   REACT_TIMEOUT_S + AFTER_S), 'did not exit'
            print(f'exited {time.monotonic() - t0:.2f} s after the publisher appeared')
            assert proc.returncode == EXIT_DEAF
        finally:
            stop(proc, log)
    text = (tmp_path / 'deaf.log').read_text()
    assert 'estimate/sinkage: matched with 1 publisher(s) for' in text, text
    assert f'exiting with {EXIT_DEAF}' in text


def test_a_node_whose_graph_lists_its_publishers_keeps_running(domain_id, tmp_path):
    with Peer(domain_id) as peer:
        proc, log = start('real', domain_id, tmp_path)
        try:
            pub = itf.publisher(peer.node, itf.ESTIMATE_SINKAGE)
            assert published_until(peer, pub, lambda: pub.get_subscription_count() > 0,
                                   START_TIMEOUT_S), 'controller not up'
            deadline = time.monotonic() + 5 * AFTER_S
            published_until(peer, pub, lambda: time.monotonic() > deadline or
                            proc.poll() is not None, 10 * AFTER_S + REACT_TIMEOUT_S)
            assert proc.poll() is None, f'exited with {proc.returncode}'
        finally:
            stop(proc, log)
