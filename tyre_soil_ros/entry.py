"""Console entry points of the nodes: the signal handlers first, then the heavy imports.

``ros2 run tyre_soil_ros <node>`` starts one of these. A SIGINT or SIGTERM is only noted from
the very first instruction on (importing rclpy, numpy and scipy takes most of a second, and a
Ctrl-C landing there would otherwise end the process with a KeyboardInterrupt traceback);
:func:`tyre_soil_ros.node_main.run` then sees the note and exits 0 without spinning.

Before the first instruction of this module no code of the package runs: a SIGINT that lands
while the interpreter starts (``site`` and the ROS wheels' ``.pth`` hook included) ends the
process with -2 or a KeyboardInterrupt traceback (``bench/bench_startup.py`` measures that
window; doc/robustness.md). ``bringup`` therefore starts its nodes with SIGINT ignored, which
the interpreter keeps until :func:`_guard` replaces it.
"""

import signal

#: Signals received so far (shared with node_main.run).
STOP = []


def _note(number, _frame):
    STOP.append(number)


def _guard():
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _note)
    return STOP


def simulator(args=None):
    """``ros2 run tyre_soil_ros simulator``."""
    _guard()
    from . import node_main
    from .simulator_node import SimulatorNode
    return node_main.run(SimulatorNode, 'simulator', args, stop=STOP)


def estimator(args=None):
    """``ros2 run tyre_soil_ros estimator``."""
    _guard()
    from . import node_main
    from .estimator_node import EstimatorNode
    return node_main.run(EstimatorNode, 'estimator', args, stop=STOP)


def controller(args=None):
    """``ros2 run tyre_soil_ros controller``."""
    _guard()
    from . import node_main
    from .controller_node import ControllerNode
    return node_main.run(ControllerNode, 'controller', args, stop=STOP)


def planner(args=None):
    """``ros2 run tyre_soil_ros planner``."""
    _guard()
    from . import node_main
    from .planner_node import PlannerNode
    return node_main.run(PlannerNode, 'planner', args, stop=STOP)
