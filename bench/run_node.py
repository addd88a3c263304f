"""Run one of the package's nodes with a chosen executor (benchmark helper, issue 7).

    python bench/run_node.py {simulator,estimator,controller} {single,multi,events} \\
        --ros-args ...

The package's node ``main()``s spin a ``SingleThreadedExecutor``; this launcher builds the
same node class and spins it with ``SingleThreadedExecutor``, ``MultiThreadedExecutor`` (2
threads: this machine's cores) or ``rclpy.experimental.EventsExecutor`` driven by
``spin_once`` (its ``spin()`` hangs on these wheels, doc/ROS_ON_PYPI notes), so that
bench/bench_ros_loop.py can compare executors on the real loop without changing the nodes.
"""

import importlib
import os
import sys

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')   # as the simulator node does

import rclpy  # noqa: E402
from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,  # noqa: E402
                             SingleThreadedExecutor)

NODES = {
    'simulator': ('tyre_soil_ros.simulator_node', 'SimulatorNode'),
    'estimator': ('tyre_soil_ros.estimator_node', 'EstimatorNode'),
    'controller': ('tyre_soil_ros.controller_node', 'ControllerNode'),
}
EXECUTORS = ('single', 'multi', 'events')


def make_executor(kind):
    if kind == 'single':
        return SingleThreadedExecutor()
    if kind == 'multi':
        return MultiThreadedExecutor(num_threads=2)
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    raise ValueError(f'executor {kind!r}; expected one of {EXECUTORS}')


def spin(executor, kind):
    if kind == 'events':
        # EventsExecutor.spin() busy-hangs with these wheels; spin_once works.
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    else:
        executor.spin()


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) < 2 or argv[0] not in NODES or argv[1] not in EXECUTORS:
        print(__doc__, file=sys.stderr)
        return 2
    name, kind, ros_args = argv[0], argv[1], argv[2:]
    module, cls = NODES[name]
    node_class = getattr(importlib.import_module(module), cls)
    rclpy.init(args=[sys.argv[0], *ros_args])
    node = None
    try:
        node = node_class()
        executor = make_executor(kind)
        executor.add_node(node)
        spin(executor, kind)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
