"""``vehicle_host``: several nodes in one process, spun by one executor (doc/vehicle_nodes.md).

    vehicle_host --role estimator --wheels fl,fr,rl,rr
    vehicle_host --role planner --wheels fl,fr,rl,rr --param use_sim_time=true
    vehicle_host --role estimator --wheels fl,fr --wheel-param fl:noise_seed=3
    vehicle_host --role vehicle_planner --vehicle FILE ...      # one node of the vehicle

A vehicle has four or six wheels; three Python processes per wheel (simulator, estimator,
controller or planner) do not fit on a small computer: each process carries its own
interpreter, rclpy and Fast DDS participant (about 140 MB and a share of a core at idle,
``bench/bench_vehicle_ros.py``). The host builds one node of the package per wheel, each in
its namespace ``/wheel_<id>``, so every wheel's topics, parameters and services are those of
the single-wheel node (``ros2 topic echo /wheel_fl/estimate/sinkage``, ``ros2 param set
/wheel_fl/estimator ...``), and spins them all on ONE executor in one thread (rclpy's
EventsExecutor by default, driven by ``spin_once``; ``--executor single`` for the
SingleThreadedExecutor). Nothing about the nodes changes: they are the package's own node
classes, given a namespace and their parameters.

Parameters of each node, lowest precedence first: the shipped ``config/<role>.yaml`` (or
``--params-file``; its ``<role>``, ``/**``, ``/**/<role>`` and ``/wheel_<id>/<role>`` keys),
``--param KEY=VALUE`` (every wheel), ``--wheel-param ID:KEY=VALUE`` (one wheel). Values are
YAML scalars (``3``, ``0.5``, ``true``, ``'[a, b]'``). Arguments after ``--ros-args`` go to
rclpy (remapping, log levels); a global ``-r __ns:=`` would move every node into one
namespace, so the host refuses it.

Signals: as every node of the package (:mod:`tyre_soil_ros.node_main`): SIGINT and SIGTERM
end the spin between callbacks and exit 0; a configuration error exits 1 naming it.
"""

import argparse
import signal
import sys

#: Signals received so far (noted from the first instruction: the imports take a second).
STOP = []


def _note(number, _frame):
    STOP.append(number)


#: role -> (module, class, node name) of the node the host builds per wheel.
ROLES = {
    'simulator': ('simulator_node', 'SimulatorNode', 'simulator'),
    'estimator': ('estimator_node', 'EstimatorNode', 'estimator'),
    'controller': ('controller_node', 'ControllerNode', 'controller'),
    'planner': ('planner_node', 'PlannerNode', 'planner'),
}
#: Wheel ids a vehicle description may use (core.vehicle names them fl, fr, rl, rr, ...).
NAMESPACE_PREFIX = '/wheel_'


def wheel_namespace(wheel):
    """The namespace of a wheel id: ``fl`` -> ``/wheel_fl``."""
    return NAMESPACE_PREFIX + wheel


def parse_wheels(text):
    """'fl,fr,rl,rr' -> ['fl', 'fr', 'rl', 'rr'] (ids: lower-case letters, digits, _)."""
    wheels = [w.strip() for w in text.split(',') if w.strip()]
    if not wheels:
        raise ValueError('--wheels: no wheel given (e.g. fl,fr,rl,rr)')
    for wheel in wheels:
        if not wheel.replace('_', '').isalnum() or not wheel.islower() and not wheel.isdigit():
            raise ValueError(f'--wheels: wheel id {wheel!r} must be lower-case letters, '
                             'digits and _')
    if len(set(wheels)) != len(wheels):
        raise ValueError(f'--wheels: a wheel is named twice in {text!r}')
    return wheels


def _yaml_scalar(text, where):
    import yaml
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f'{where}: {text!r} is not a YAML value ({exc})') from None


def parse_assignment(item, where):
    """'KEY=VALUE' -> (key, value)."""
    key, sep, value = item.partition('=')
    if not sep or not key.strip():
        raise ValueError(f'{where} {item!r}: expected KEY=VALUE')
    return key.strip(), _yaml_scalar(value, f'{where} {item!r}')


def file_parameters(path, name, namespace):
    """{key: value} a ROS parameter file gives node ``name`` in ``namespace``: its ``/**``,
    ``/**/name``, ``name`` and ``namespace/name`` sections, in that order (later wins).

    rcl matches a file's plain ``name`` key only to a node without namespace; the host's
    nodes all have one, so it reads the file itself (rcl would give them the defaults)."""
    import yaml
    with open(path, encoding='utf-8') as stream:
        try:
            data = yaml.safe_load(stream) or {}
        except yaml.YAMLError as exc:
            raise ValueError(f'{path}: not a YAML parameter file ({exc})') from None
    if not isinstance(data, dict):
        raise ValueError(f'{path}: expected a mapping of node names to ros__parameters')
    out = {}
    for key in ('/**', '/**/' + name, name, '/' + name, f'{namespace}/{name}'):
        section = data.get(key)
        if section is None:
            continue
        if not isinstance(section, dict) or not isinstance(
                section.get('ros__parameters', {}), dict):
            raise ValueError(f'{path}: {key}: expected a ros__parameters mapping')
        out.update(section.get('ros__parameters') or {})
    return out


def node_parameters(role, wheels, params_file=None, common=(), per_wheel=()):
    """{wheel: {key: value}} for every wheel (module docstring: precedence)."""
    from .bringup import share_directory
    import os
    name = ROLES[role][2]
    path = params_file or os.path.join(share_directory(), 'config', f'{name}.yaml')
    out = {}
    common = dict(parse_assignment(item, '--param') for item in common)
    for wheel in wheels:
        values = file_parameters(path, name, wheel_namespace(wheel)) if os.path.isfile(path) \
            else {}
        values.update(common)
        out[wheel] = values
    for item in per_wheel:
        wheel, sep, rest = item.partition(':')
        if not sep or wheel not in out:
            raise ValueError(f'--wheel-param {item!r}: expected ID:KEY=VALUE with ID one of '
                             + ', '.join(wheels))
        key, value = parse_assignment(rest, '--wheel-param')
        out[wheel][key] = value
    return out


def build_parser():
    parser = argparse.ArgumentParser(prog='vehicle_host', description=__doc__.split('\n')[0])
    parser.add_argument('--role', choices=tuple(ROLES), required=True,
                        help='the node class hosted once per wheel')
    parser.add_argument('--wheels', default='fl,fr,rl,rr',
                        help='wheel ids, comma-separated (namespaces /wheel_<id>)')
    parser.add_argument('--executor', choices=('events', 'single'), default='events',
                        help='the one executor that spins every node')
    parser.add_argument('--params-file', default=None,
                        help='parameter file instead of the shipped config/<role>.yaml')
    parser.add_argument('--param', action='append', default=[], metavar='KEY=VALUE',
                        help='a parameter of every wheel\'s node (may be repeated)')
    parser.add_argument('--wheel-param', action='append', default=[],
                        metavar='ID:KEY=VALUE', help='a parameter of one wheel\'s node')
    return parser


def split_ros_args(argv):
    """(host arguments, rclpy arguments): rclpy gets ``--ros-args ...`` onwards."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        return argv[:i], argv[i:]
    return argv, []


def build_nodes(role, parameters, context=None):
    """One node of ``role`` per wheel of ``parameters`` ({wheel: {key: value}})."""
    import importlib
    from rclpy.parameter import Parameter
    module, cls, _ = ROLES[role]
    node_class = getattr(importlib.import_module(f'tyre_soil_ros.{module}'), cls)
    nodes = []
    try:
        for wheel, values in parameters.items():
            overrides = [Parameter(k, value=v) for k, v in values.items()]
            kwargs = {'namespace': wheel_namespace(wheel), 'parameter_overrides': overrides}
            if context is not None:
                kwargs['context'] = context
            nodes.append(node_class(**kwargs))
    except Exception:
        for node in nodes:
            node.destroy_node()
        raise
    return nodes


def make_executor(kind, context):
    """The one executor of the process (EventsExecutor is driven by spin_once: its spin()
    busy-hangs with the PyPI Jazzy wheels)."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor(context=context)


def spin_nodes(nodes, kind, stop=()):
    """Spin every node on one executor until ``stop`` is non-empty or the context ends."""
    context = nodes[0].context
    executor = make_executor(kind, context)
    for node in nodes:
        executor.add_node(node)
    try:
        while context.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown()


def run(build, kind, ros_args, name='vehicle_host', stop=None):
    """init, ``build()`` -> nodes, spin them on one executor, destroy, shut down; exit status.

    ``kind`` None: the first node's ``executor`` parameter (events without one).

    As :func:`tyre_soil_ros.node_main.run`: a configuration error while building (ValueError,
    the package's ParameterError/ProfileError) is logged FATAL and gives 1; SIGINT/SIGTERM 0.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions
    stop = STOP if stop is None else stop
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _note if stop is STOP else (lambda n, _f: stop.append(n)))
    rclpy.init(args=['vehicle_host', *ros_args],
               signal_handler_options=SignalHandlerOptions.NO)
    nodes, code = [], 0
    try:
        if not stop:
            nodes = build()
            from .node_main import apply_realtime_priority
            apply_realtime_priority(nodes[0])       # the process's: one setting for all
            if kind is None:
                first = nodes[0]
                kind = (first.get_parameter('executor').value
                        if first.has_parameter('executor') else 'events')
            spin_nodes(nodes, kind, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - decided below
        if nodes and not nodes[0].context.ok():
            pass                       # a signal shut the context while a callback ran
        elif not nodes and isinstance(exc, ValueError):
            rclpy.logging.get_logger(name).fatal(str(exc))
            code = 1
        else:
            raise
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
    return code


def main(argv=None):
    """Entry point of ``vehicle_host``; returns the exit status."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _note)
    host_args, ros_args = split_ros_args(argv)
    parser = build_parser()
    args = parser.parse_args(host_args)
    if any(a.startswith('__ns:=') for a in ros_args):
        parser.error('a global __ns remap would put every wheel in one namespace; the '
                     'host names them /wheel_<id>')
    try:
        wheels = parse_wheels(args.wheels)
        parameters = node_parameters(args.role, wheels, args.params_file, args.param,
                                     args.wheel_param)
    except (OSError, ValueError) as exc:
        print(f'vehicle_host: error: {exc}', file=sys.stderr)
        return 2
    return run(lambda: build_nodes(args.role, parameters), args.executor, ros_args)


def _node_main(module, cls, name, argv=None):
    """Entry point of a vehicle node that hosts its own wheels' nodes."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _note)
    _, ros_args = split_ros_args(argv)
    import importlib
    node_class = getattr(importlib.import_module(f'tyre_soil_ros.{module}'), cls)
    return run(lambda: node_class().nodes, None, ros_args, name)


def vehicle_simulator(argv=None):
    """``ros2 run tyre_soil_ros vehicle_simulator``: the vehicle simulator and its wheels."""
    return _node_main('vehicle_simulator_node', 'VehicleSimulatorNode', 'vehicle_simulator',
                      argv)


def vehicle_planner(argv=None):
    """``ros2 run tyre_soil_ros vehicle_planner``: the vehicle planner."""
    return _node_main('vehicle_planner_node', 'VehiclePlannerNode', 'vehicle_planner', argv)


if __name__ == '__main__':
    sys.exit(main())
