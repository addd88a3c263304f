"""Console entry points of the nodes: the signal handlers first, then rclpy and the DDS
participant, then the node's heavy imports.

``ros2 run tyre_soil_ros <node>`` starts one of these. A SIGINT or SIGTERM is only noted from
the very first instruction on (importing rclpy, numpy and scipy takes most of a second, and a
Ctrl-C landing there would otherwise end the process with a KeyboardInterrupt traceback);
:func:`tyre_soil_ros.node_main.run` then sees the note and exits 0 without spinning.
:class:`tyre_soil_ros.node_main.Start` makes the context's DDS participant before the node's
module is imported, so that the running loop discovers it during those imports.

Before the first instruction of this module no code of the package runs: a SIGINT that lands
while the interpreter starts (``site`` and the ROS wheels' ``.pth`` hook included) ends the
process with -2 or a KeyboardInterrupt traceback (``bench/bench_startup.py`` measures that
window; doc/robustness.md). ``bringup`` therefore starts its nodes with SIGINT ignored, which
the interpreter keeps until :func:`_guard` replaces it.
"""

import signal
import time

#: Signals received so far (shared with node_main.run).
STOP = []
#: (monotonic s, process CPU s) at the entry point's first line: the start of the package's
#: part of the start-up (node_main.run logs the time of each part once the node is built).
ENTERED = []


def _note(number, _frame):
    STOP.append(number)


def _guard():
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _note)
    ENTERED.append((time.monotonic(), time.process_time()))
    return STOP


def simulator(args=None):
    """``ros2 run tyre_soil_ros simulator``."""
    _guard()
    from . import node_main
    start = node_main.Start('simulator', args, ENTERED)
    from .simulator_node import SimulatorNode
    return node_main.run(SimulatorNode, 'simulator', args, stop=STOP, start=start)


def estimator(args=None):
    """``ros2 run tyre_soil_ros estimator``."""
    _guard()
    from . import node_main
    start = node_main.Start('estimator', args, ENTERED)
    from .estimator_node import EstimatorNode
    return node_main.run(EstimatorNode, 'estimator', args, stop=STOP, start=start)


def controller(args=None):
    """``ros2 run tyre_soil_ros controller``."""
    _guard()
    from . import node_main
    start = node_main.Start('controller', args, ENTERED)
    from .controller_node import ControllerNode
    return node_main.run(ControllerNode, 'controller', args, stop=STOP, start=start)


def planner(args=None):
    """``ros2 run tyre_soil_ros planner``."""
    _guard()
    from . import node_main
    start = node_main.Start('planner', args, ENTERED)
    from .planner_node import PlannerNode
    return node_main.run(PlannerNode, 'planner', args, stop=STOP, start=start)
