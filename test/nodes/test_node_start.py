"""A node's start (tyre_soil_ros.entry, node_main.Start): the DDS participant is made before
the node's imports with a hidden placeholder node, which is gone once the node is built, and
the node logs the parts of its start-up."""

import re
import time

from ros_helpers import config_file, NodeProcess, Peer, START_TIMEOUT_S

from tyre_soil_ros import node_main

PART = re.compile(r'(rclpy\.init|imports|construction) ([0-9.]+) s \(([0-9.]+) s CPU\)')


def test_startup_line_lists_the_parts_in_the_order_they_happened():
    marks = {'entered': (10.0, 1.0), 'initialised': (10.5, 1.2), 'imported': (12.0, 2.0),
             'built': (12.25, 2.1)}
    line = node_main.startup_line(marks)
    assert [(label, float(w), float(c)) for label, w, c in PART.findall(line)] == [
        ('rclpy.init', 0.5, 0.2), ('imports', 1.5, 0.8), ('construction', 0.25, 0.1)]
    # Without the entry point (node_main.run called directly) rclpy.init follows the imports.
    line = node_main.startup_line({'imported': (1.0, 1.0), 'initialised': (1.125, 1.0),
                                   'built': (2.0, 1.5)})
    assert [label for label, _, _ in PART.findall(line)] == ['rclpy.init', 'construction']
    assert 'interpreter' not in line


def test_the_placeholder_goes_once_the_node_is_built(domain_id, tmp_path):
    """The estimator started as ``ros2 run`` starts it, in a namespace: it comes up as
    /wheel_fl/estimator, the placeholder (``_estimator_start``, which takes no command-line
    arguments: it is never remapped into the namespace) is not in the graph once it is, and
    the log's start-up line has rclpy.init before the imports."""
    log = tmp_path / 'estimator.log'
    args = ['--ros-args', '--params-file', config_file('estimator.yaml'), '-r',
            '__ns:=/wheel_fl']
    started = time.monotonic()
    with NodeProcess('estimator', args, domain_id, log_path=str(log)), \
            Peer(domain_id) as peer:
        def nodes():
            return set(peer.node.get_node_names_and_namespaces())
        assert peer.spin_until(lambda: ('estimator', '/wheel_fl') in nodes(),
                               START_TIMEOUT_S), log.read_text()[-2000:]
        # Graph updates arrive in any order: wait for the placeholder's removal to be seen.
        assert peer.spin_until(lambda: all(name != '_estimator_start' for name, _ in nodes()),
                               START_TIMEOUT_S), nodes()
        assert ('_estimator_start', '/wheel_fl') not in nodes()
        assert peer.spin_until(lambda: 'start-up:' in log.read_text(), START_TIMEOUT_S)
        seen = time.monotonic() - started
    line = next(text for text in log.read_text().splitlines() if 'start-up:' in text)
    assert [label for label, _, _ in PART.findall(line)] == [
        'rclpy.init', 'imports', 'construction'], line
    # The process's age (from /proc's start time, in clock ticks of 0.01 s) when it logged:
    # after its start, before the test saw the line; the interpreter's part before the entry
    # point is what is left of it, and cannot be negative.
    age = float(re.search(r'started ([0-9.]+) s ago', line).group(1))
    assert 0.0 < age <= seen + 0.02, (line, seen)
    interpreter = float(re.search(r'interpreter (-?[0-9.]+) s', line).group(1))
    assert interpreter >= -0.02, line


def test_the_heap_of_a_built_node_is_frozen_for_the_garbage_collector(domain_id):
    """node_main.run freezes what the start-up made (gc.freeze) before it spins: a full
    collection then no longer traverses the imports' objects while a callback waits."""
    import gc
    import signal

    from rclpy.node import Node

    stop = []

    class Probe(Node):
        def __init__(self):
            super().__init__('freeze_probe')
            stop.append(signal.SIGINT)           # spin returns at once

    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    gc.unfreeze()
    try:
        assert node_main.run(Probe, 'freeze_probe', args=[], stop=stop) == 0
        assert gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
