"""``bringup``: start the whole loop (simulator, estimator, controller) without ros2 launch.

``--mode optimal`` starts the planner (doc/planner.md) instead of the controller: the loop
runs either the paper's PID law or the mobility-optimal planner, never both on one command
topic.

The three nodes run as **separate processes**, as they would on a vehicle (where the
simulator is replaced by sensor drivers): each gets its own Python interpreter and GIL, so the
1 kHz simulator and the estimator use both cores of a small computer instead of sharing one,
and a node that dies does not take the others down (the robustness tests kill them one by
one). ``ros2 launch`` needs the ``launch`` packages, which have no PyPI wheels; on a real
Jazzy install ``launch/pressure_adaptation.launch.py`` starts the same processes.

    bringup --soil paper_dense_sand --plant pressure --actuation pressure \\
            --terrain 20:paper_loose_sand --namespace /wheel_fl
    bringup --vehicle feda_4x4 --route demo_route      # the vehicle (doc/vehicle_nodes.md)

The vehicle (``--vehicle FILE`` and/or ``--route FILE``, shipped names or paths) is three
processes, not three per wheel: ``vehicle_simulator`` (every wheel's plant, the shared
compressor, the route), ``vehicle_host --role estimator`` (one estimator per wheel in its
namespace, one executor) and ``vehicle_planner`` (per-axle setpoints with preview); the
supervision below is the same. ``--actuation none`` drives it passive: no planner, every
tyre held at the rated pressure of its static load. ``--params-file NODE=FILE`` takes
``vehicle_simulator``, ``estimator`` (every wheel's: its ``estimator``, ``/**`` and
``/wheel_<id>/estimator`` sections) and ``vehicle_planner``.

    bringup --vehicle feda_4x4 --route demo_route --actuation none     # passive
    bringup --vehicle feda_4x4 --params-file vehicle_planner=my_limits.yaml

Supervision: a node that dies is started again after ``--respawn-delay`` seconds (its
parameters are those it was started with; the others keep running and hold their safe states
meanwhile, and the loop closes again by itself). Every restart is printed and counted. A node
that dies ``--max-restarts`` times within ``--restart-window`` seconds is given up on, with a
message that says so; the others keep running. Only Ctrl-C (SIGINT) or SIGTERM stops the
loop: the nodes are stopped in order (controller, estimator, simulator), each given a few
seconds to exit before its process group is killed. Exit status 0, or 1 if a node was given
up on.
"""

import argparse
from collections import deque
import ctypes
from dataclasses import dataclass
import os
import signal
import subprocess
import sys
import time

from .core.profiles import LOOP_SOIL, share_directories
from .loop.deafness import EXIT_DEAF

_PR_SET_PDEATHSIG = 1


def _child_setup():
    """In the child before exec: its own session (signals to bringup's terminal group do
    not reach it twice), SIGINT ignored until the node installs its own handler, and
    SIGTERM when bringup dies, so that even a killed bringup leaves no node behind (Linux
    prctl PR_SET_PDEATHSIG; ignored elsewhere).

    SIGINT ignored from exec on: a SIGINT landing in a new interpreter before the node's
    entry point has run (interpreter start-up and ``site``, 20-80 ms here, seconds on a busy
    machine) would end it with -2 or a KeyboardInterrupt traceback. An ignored disposition
    survives exec, CPython keeps it (it installs its KeyboardInterrupt handler only over
    SIG_DFL), and the entry point's handler replaces it (:mod:`tyre_soil_ros.entry`).
    :meth:`Loop.stop` repeats its SIGINT until the node exits, so a node stopped that early
    still gets one it sees."""
    os.setsid()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


PACKAGE = 'tyre_soil_ros'
NODES = ('simulator', 'estimator', 'controller')
#: The node that commands the actuator per ``--mode``: the paper's PID law or the
#: mobility-optimal planner (never both: they would fight over command/tyre_pressure).
MODES = {'paper': 'controller', 'optimal': 'planner'}
#: Every node a --params-file may name.
ALL_NODES = NODES + ('planner',)
#: The vehicle's processes (``--vehicle``), the names its --params-file takes: the vehicle
#: simulator, the host of the wheels' estimators, the vehicle planner.
VEHICLE_NODES = ('vehicle_simulator', 'estimator', 'vehicle_planner')
#: The SCHED_FIFO priority bringup and the launch file give every process of the loop
#: (each node's ``realtime_priority``; 0: normal scheduling). A loop's processes are its
#: control loop, run as ros2_control's controller manager runs its control thread
#: (SCHED_FIFO, attempted on any kernel: controller_manager userdoc, "Determinism"); its
#: 50 is left above ours, for a control loop that shares the machine. Refused (no
#: CAP_SYS_NICE, no rtprio limit), each node logs a warning and runs at normal priority.
#: Measured: doc/benchmarks.md, "Real-time priority".
LOOP_REALTIME_PRIORITY = 20


def share_directory():
    """The package's share/ directory (installed), else the source tree root."""
    return share_directories()[0]


#: Fast DDS 2.x (ROS 2 Jazzy's) loads the XML profiles file this variable names.
DDS_PROFILES_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'


def dds_profiles_file(env=None):
    """The Fast DDS profiles file of the loop's nodes: the one :data:`DDS_PROFILES_VARIABLE`
    names in ``env`` (default ``os.environ``) already, the user's own, else the shipped
    config/fastdds_profile.xml of the first share directory that has it; None if neither.

    The shipped profile shortens every participant's announcement period (3 s by default
    in Fast DDS), so that a node started again is matched by the running ones within 0.5 s
    instead of up to 3 s (doc/robustness.md, "Start-up and restart time")."""
    env = os.environ if env is None else env
    if env.get(DDS_PROFILES_VARIABLE):
        return env[DDS_PROFILES_VARIABLE]
    for directory in share_directories():
        path = os.path.join(directory, 'config', 'fastdds_profile.xml')
        if os.path.isfile(path):
            return path
    return None


def node_environment(env=None):
    """The environment of the loop's nodes: ``env`` (default ``os.environ``) with
    :data:`DDS_PROFILES_VARIABLE` set to :func:`dds_profiles_file`."""
    env = dict(os.environ if env is None else env)
    path = dds_profiles_file(env)
    if path:
        env[DDS_PROFILES_VARIABLE] = path
    return env


def find_executable(name):
    """lib/tyre_soil_ros/<name> next to this executable, in this prefix, or bin/<name>."""
    here = os.path.dirname(os.path.abspath(sys.argv[0] or sys.executable))
    candidates = [here, os.path.dirname(os.path.realpath(sys.argv[0] or sys.executable)),
                  os.path.join(sys.prefix, 'lib', PACKAGE), os.path.join(sys.prefix, 'bin')]
    for directory in candidates:
        path = os.path.join(directory, name)
        if os.path.isfile(path) and os.access(path, os.X_OK):
            return path
    raise FileNotFoundError(f'executable {name!r} of {PACKAGE} not found in '
                            + ', '.join(candidates))


def _ros_value(value):
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):    # YAML flow sequence; strings quoted
        return '[' + ','.join(f"'{v}'" if isinstance(v, str) else _ros_value(v)
                              for v in value) + ']'
    if isinstance(value, str):
        return value if value else "''"
    return repr(value)


def node_command(node, params=None, namespace='', params_file=None):
    """Command line of one node: its executable, its params file, overrides and namespace."""
    cmd = [find_executable(node), '--ros-args']
    params_file = params_file or os.path.join(share_directory(), 'config', f'{node}.yaml')
    if os.path.isfile(params_file):
        cmd += ['--params-file', params_file]
    for key, value in (params or {}).items():
        cmd += ['-p', f'{key}:={_ros_value(value)}']
    if namespace:
        cmd += ['-r', f'__ns:={namespace}']
    return cmd


#: Period of the repeated SIGINT of :meth:`Loop.stop` (s).
RESEND_S = 0.2


class Loop:
    """The running loop: one process per node, stopped together, in the environment
    :func:`node_environment` makes of ``env``."""

    def __init__(self, commands, env=None, log_dir=None):
        self.commands = commands
        self.env = node_environment(env)
        self.log_dir = log_dir
        self.processes = {}
        self._logs = []

    def start(self):
        for name in self.commands:
            self.spawn(name)
        return self

    def spawn(self, name):
        """Start (or start again) the process of node ``name``; its log is appended to."""
        out = subprocess.DEVNULL
        if self.log_dir:
            os.makedirs(self.log_dir, exist_ok=True)
            out = open(os.path.join(self.log_dir, f'{name}.log'), 'ab')
            self._logs.append(out)
        self.processes[name] = subprocess.Popen(
            self.commands[name], env=self.env, stdout=out, stderr=subprocess.STDOUT,
            preexec_fn=_child_setup)
        return self.processes[name]

    def failed(self):
        """Names of nodes that have exited."""
        return [n for n, p in self.processes.items() if p.poll() is not None]

    def stop(self, timeout=5.0):
        """SIGINT in reverse start order; kill each group that outlives ``timeout``.

        The SIGINT is repeated every ``RESEND_S`` until the process exits: a node started
        moments ago may still ignore it (:func:`_child_setup`); the nodes take any number."""
        codes = {}
        for name in reversed(list(self.processes)):
            proc = self.processes[name]
            deadline = time.monotonic() + timeout
            while proc.poll() is None and time.monotonic() < deadline:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                    proc.wait(min(RESEND_S, max(deadline - time.monotonic(), 0.0)))
                except (subprocess.TimeoutExpired, ProcessLookupError):
                    pass
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            codes[name] = proc.wait(5.0)
        for log in self._logs:
            log.close()
        return codes

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


@dataclass(frozen=True)
class RestartPolicy:
    """When a dead node is started again, and when it is given up on."""

    delay_s: float = 1.0        # from its death to its restart
    max_deaths: int = 5         # deaths within window_s that mean: give up
    window_s: float = 60.0


class Supervisor:
    """Restart the loop's nodes that die, within a :class:`RestartPolicy`.

    :meth:`poll` is called periodically with the current (monotonic) time and returns the
    messages of what it did; the clock is an argument, so the policy is tested without
    waiting.
    """

    def __init__(self, loop, policy=RestartPolicy()):
        self.loop = loop
        self.policy = policy
        self.restarts = {name: 0 for name in loop.commands}
        self.given_up = []
        self._deaths = {name: deque() for name in loop.commands}
        self._due = {}                 # name -> time of its restart

    def poll(self, now):
        """Note the deaths, start the nodes whose restart is due; returns messages."""
        messages = []
        for name, proc in self.loop.processes.items():
            if name in self.given_up or name in self._due or proc.poll() is None:
                continue
            deaths = self._deaths[name]
            deaths.append(now)
            while deaths and now - deaths[0] > self.policy.window_s:
                deaths.popleft()
            if len(deaths) >= self.policy.max_deaths:
                self.given_up.append(name)
                messages.append(
                    f'{name} exited with {proc.returncode} and has died {len(deaths)} times '
                    f'in {self.policy.window_s:g} s: giving up on it (the other nodes keep '
                    'running; Ctrl-C stops them)')
                continue
            self._due[name] = now + self.policy.delay_s
            why = ' (deaf: it received nothing from its peers)' if \
                proc.returncode == EXIT_DEAF else ''
            messages.append(f'{name} exited with {proc.returncode}{why}; restarting it in '
                            f'{self.policy.delay_s:g} s')
        for name, due in list(self._due.items()):
            if now >= due:
                del self._due[name]
                self.loop.spawn(name)
                self.restarts[name] += 1
                messages.append(f'{name} restarted (restart {self.restarts[name]})')
        return messages


def loop_commands(soil=LOOP_SOIL, plant='pressure', actuation='pressure',
                  scenario='step', load_n=None, terrain=(), namespace='', sim_time=False,
                  real_time_factor=1.0, extra=None, params_files=None, mode='paper'):
    """The commands of the three nodes for one configuration (``extra``: {node: {k: v}};
    ``params_files``: {node: file} instead of the shipped config/<node>.yaml). ``mode``
    'optimal' runs the planner instead of the controller (pressure actuation; with 'none'
    neither runs)."""
    if mode not in MODES:
        raise ValueError(f'mode {mode!r}: expected one of {", ".join(MODES)}')
    if mode == 'optimal' and actuation == 'force':
        raise ValueError("mode 'optimal' commands the tyre pressure: it needs actuation "
                         "'pressure' (or 'none': passive, no commanding node), not 'force'")
    extra = extra or {}
    sim = {'soil_profile': soil, 'plant': plant, 'actuation': actuation,
           'load_scenario': scenario, 'publish_clock': bool(sim_time),
           'real_time_factor': float(real_time_factor)}
    if load_n is not None:
        sim['load_n'] = float(load_n)
    if terrain:
        sim['terrain_sequence'] = list(terrain)
    common = {'use_sim_time': True} if sim_time else {}
    params = {
        'simulator': {**sim, **extra.get('simulator', {})},
        # The estimator is not told the soil: its priors come from its own nominal profile.
        # Nor the actuation: it applies the force the simulator measures (0 unless force).
        'estimator': {**common, **extra.get('estimator', {})},
        'controller': {**common, 'actuation': actuation, **extra.get('controller', {})},
        'planner': {**common, **extra.get('planner', {})},
    }
    nodes = NODES[:2] + ((MODES[mode],) if actuation != 'none' else ())
    files = params_files or {}
    return {n: node_command(n, params[n], namespace, files.get(n)) for n in nodes}


def _vehicle_path(kind, text):
    """A vehicle or route file: a path, or the name of a shipped one."""
    if text is None or os.path.isfile(text):
        return text
    if kind == 'vehicle':
        from .core.vehicle import vehicle_file
        return vehicle_file(text)
    from .core.route import route_file
    return route_file(text)


def vehicle_commands(vehicle=None, route=None, sim_time=False, real_time_factor=1.0,
                     route_start_s=0.0, preview=True, payload_n=None, extra=None,
                     params_files=None, passive=False):
    """The commands of the vehicle's processes (``extra``: {'vehicle_simulator' |
    'estimator' | 'vehicle_planner': {key: value}}; ``params_files``: {one of
    VEHICLE_NODES: file} instead of the shipped config/<node>.yaml, the arguments here
    overriding it). ``passive``: no planner, every tyre held at the pressure it starts at
    (the rated pressure of its static load, ``core.vehicle_sim.passive_pressures``). Vehicle
    and route files are checked here, so a bad one stops the start naming file and key."""
    from .core.profiles import load_library
    from .core.route import load_route
    from .core.vehicle import load_vehicle
    extra = extra or {}
    vehicle_path, route_path = _vehicle_path('vehicle', vehicle), _vehicle_path('route', route)
    wheels = load_vehicle(vehicle_path, payload_n=payload_n).wheels
    load_route(route_path, library=load_library())
    common = {'use_sim_time': True} if sim_time else {}
    files = {'vehicle_file': vehicle_path or '', 'payload_n': -1.0 if payload_n is None
             else float(payload_n)}
    sim = {**files, 'route_file': route_path or '', 'publish_clock': bool(sim_time),
           'real_time_factor': float(real_time_factor), 'route_start_s': float(route_start_s),
           **extra.get('vehicle_simulator', {})}
    planner = {**common, **files, 'preview': bool(preview),
               **extra.get('vehicle_planner', {})}
    estimator = [f'{k}={_ros_value(v)}' for k, v in {**common, **extra.get('estimator', {})}
                 .items()]
    files = dict(params_files or {})
    unknown = sorted(set(files) - set(VEHICLE_NODES))
    if unknown:
        raise ValueError(f'params file of {unknown[0]!r}: the vehicle\'s processes are '
                         + ', '.join(VEHICLE_NODES))

    def ros_args(node, values):
        # As node_command: the node's file (the shipped one by default), then the overrides.
        path = files.get(node) or os.path.join(share_directory(), 'config', f'{node}.yaml')
        return (['--ros-args'] + (['--params-file', path] if os.path.isfile(path) else [])
                + [a for k, v in values.items() for a in ('-p', f'{k}:={_ros_value(v)}')])
    host_file = ['--params-file', files['estimator']] if 'estimator' in files else []
    commands = {
        'vehicle_simulator': [find_executable('vehicle_simulator'),
                              *ros_args('vehicle_simulator', sim)],
        'estimator': [find_executable('vehicle_host'), '--role', 'estimator', '--wheels',
                      ','.join(wheels), *host_file,
                      *[a for item in estimator for a in ('--param', item)]],
        'vehicle_planner': [find_executable('vehicle_planner'),
                            *ros_args('vehicle_planner', planner)],
    }
    if passive:
        del commands['vehicle_planner']
    return commands


def build_parser():
    parser = argparse.ArgumentParser(prog='bringup', description=__doc__.split('\n')[0])
    parser.add_argument('--soil', default=LOOP_SOIL, help='soil profile at start')
    parser.add_argument('--plant', choices=('paper', 'pressure'), default='pressure')
    parser.add_argument('--actuation', choices=('none', 'force', 'pressure'),
                        default='pressure', help='none: passive (no controller; with '
                        '--vehicle no planner, every tyre held at its starting pressure)')
    parser.add_argument('--mode', choices=tuple(MODES), default=None,
                        help='paper (default): the PID controller (the paper\'s law); '
                        'optimal: the mobility-optimal planner instead (needs --actuation '
                        'pressure; the vehicle\'s only mode: its planner)')
    parser.add_argument('--scenario', choices=('constant', 'step', 'ramp', 'rough'),
                        default='step', help='wheel load scenario')
    parser.add_argument('--load', type=float, default=None, metavar='N', help='wheel load')
    parser.add_argument('--terrain', action='append', default=[], metavar='TIME_S:PROFILE',
                        help='scripted terrain change (may be repeated)')
    parser.add_argument('--namespace', default='', help='e.g. /wheel_fl')
    parser.add_argument('--sim-time', action='store_true',
                        help='simulator publishes /clock; the other nodes use it')
    parser.add_argument('--real-time-factor', type=float, default=1.0)
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help='stop after S seconds of wall time (default: until Ctrl-C)')
    parser.add_argument('--log-dir', default=None, help='write each node\'s output here')
    parser.add_argument('--params-file', action='append', default=[], metavar='NODE=FILE',
                        help='parameter file of NODE instead of the shipped one (the '
                        'command-line choices above still override it; may be repeated); '
                        'with --vehicle NODE is one of ' + ', '.join(VEHICLE_NODES))
    vehicle = parser.add_argument_group('the vehicle (instead of one wheel)')
    vehicle.add_argument('--vehicle', default=None, metavar='FILE',
                         help='vehicle file or shipped name (feda_4x4, feda_6x6)')
    vehicle.add_argument('--route', default=None, metavar='FILE',
                         help='route file or shipped name (demo_route)')
    vehicle.add_argument('--route-start', type=float, default=0.0, metavar='S',
                         help='start part-way along the route, at its time S')
    vehicle.add_argument('--payload', type=float, default=None, metavar='N')
    vehicle.add_argument('--no-preview', action='store_true',
                         help='the rear axle does not use the front axle\'s soil')
    policy = RestartPolicy()
    parser.add_argument('--respawn-delay', type=float, default=policy.delay_s, metavar='S',
                        help='restart a node that died after S seconds')
    parser.add_argument('--max-restarts', type=int, default=policy.max_deaths, metavar='N',
                        help='give a node up when it died N times within --restart-window')
    parser.add_argument('--restart-window', type=float, default=policy.window_s,
                        metavar='S')
    parser.add_argument('--realtime-priority', type=_priority,
                        default=LOOP_REALTIME_PRIORITY, metavar='P',
                        help='run every node under SCHED_FIFO priority P (1-98; each '
                        "node's realtime_priority parameter; default %(default)s; 0: normal "
                        'scheduling)')
    return parser


def _priority(text):
    """--realtime-priority: an integer in the ``realtime_priority`` parameter's range."""
    from .schemas.common import REALTIME_PRIORITY_PARAM as param
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not param.low <= value <= param.high:
        raise argparse.ArgumentTypeError(
            f'{text!r}: expected an integer from {param.low} to {param.high}')
    return value


def main(argv=None):
    stop = []
    # First, so that a Ctrl-C while the commands are made ends bringup with 0, not a
    # traceback. Both set explicitly: a process started in the background of a
    # non-interactive shell inherits SIGINT ignored, and Python then keeps it ignored
    # (Ctrl-C would do nothing).
    signal.signal(signal.SIGTERM, lambda *_: stop.append('SIGTERM'))
    signal.signal(signal.SIGINT, lambda *_: stop.append('SIGINT'))
    parser = build_parser()
    args = parser.parse_args(argv)
    vehicle = bool(args.vehicle or args.route)
    if vehicle and args.actuation == 'force':
        parser.error('--vehicle: the vehicle\'s CTIS commands tyre pressures: --actuation '
                     'pressure (the vehicle planner) or none (passive), not force')
    if vehicle and args.mode == 'paper':
        parser.error('--vehicle: the vehicle has no PID controller: --mode optimal (the '
                     'vehicle planner, the default) or --actuation none (passive)')
    names = VEHICLE_NODES if vehicle else ALL_NODES
    files = {}
    for item in args.params_file:
        node, sep, path = item.partition('=')
        if not sep or node not in names:
            parser.error(f'--params-file {item!r}: expected NODE=FILE with NODE one of '
                         + ', '.join(names))
        if not os.path.isfile(path):
            parser.error(f'--params-file {item!r}: no such file {path}')
        files[node] = path
    extra = ({node: {'realtime_priority': args.realtime_priority} for node in names}
             if args.realtime_priority else None)
    try:
        if vehicle:
            commands = vehicle_commands(args.vehicle, args.route, args.sim_time,
                                        args.real_time_factor, args.route_start,
                                        not args.no_preview, args.payload, extra=extra,
                                        params_files=files,
                                        passive=args.actuation == 'none')
        else:
            commands = loop_commands(args.soil, args.plant, args.actuation, args.scenario,
                                     args.load, args.terrain, args.namespace, args.sim_time,
                                     args.real_time_factor, extra=extra, params_files=files,
                                     mode=args.mode or 'paper')
    except (FileNotFoundError, ValueError) as exc:
        print(f'bringup: error: {exc}', file=sys.stderr)
        return 2
    if stop:
        return 0                        # stopped before any node was started
    loop = Loop(commands, log_dir=args.log_dir).start()
    print(f'bringup: started {", ".join(commands)}'
          + (f' in {args.namespace}' if args.namespace else '') + ' (Ctrl-C to stop)',
          flush=True)
    supervisor = Supervisor(loop, RestartPolicy(args.respawn_delay, args.max_restarts,
                                                args.restart_window))
    deadline = None if args.duration is None else time.monotonic() + args.duration
    try:
        while not stop:
            for message in supervisor.poll(time.monotonic()):
                print(f'bringup: {message}', file=sys.stderr, flush=True)
            if deadline is not None and time.monotonic() > deadline:
                break
            time.sleep(0.1)
    finally:
        codes = loop.stop()
        # Nothing more to stop: a late second Ctrl-C must not end bringup with -2.
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    restarts = ', '.join(f'{n} {c}' for n, c in supervisor.restarts.items() if c)
    print('bringup: stopped (' + ', '.join(f'{n}: {c}' for n, c in codes.items()) + ')'
          + (f'; restarts: {restarts}' if restarts else '')
          + (f'; given up: {", ".join(supervisor.given_up)}' if supervisor.given_up else ''),
          flush=True)
    return 1 if supervisor.given_up else 0


if __name__ == '__main__':
    sys.exit(main())
