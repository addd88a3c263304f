"""Node start-up cost (a restarted node must close the loop again within 5 s, at a load
average of 6 too); prints tables, writes bench/results/startup.json.

    python bench/bench_startup.py [--quick] [--load 6] [--restarts 5] [--compare DIR]

For each node, a fresh interpreter imports ``tyre_soil_ros.<node>_node`` and constructs the
node with its shipped parameter file (what ``ros2 run`` does before spinning), and reports
the CPU time (user + system, ``resource.getrusage``) and the wall time of each part: the
imports, then ``rclpy.init`` + the node's constructor (parameters, soil library, filter or
plant, publishers, subscriptions). CPU is the figure that does not depend on the machine's
load; wall time is what a restart waits for. DDS discovery and the first message come after
this (bench_ros_loop.py, and the restart tests in test/test_robustness_faults.py). Each
figure is the median of ``--repeats`` fresh processes. The imports are also split by the
top-level package that spends them (``python -X importtime`` self times summed, one more
process per node): rclpy and the message packages, numpy, scipy, filterpy, this package.

Before that, the window in which a Ctrl-C is out of the package's hands (``--no-guard`` to
skip it): each node's executable is started as a shell starts it, and the time from the
start to its entry point's signal handlers (SIGTERM caught in /proc/<pid>/status; CPython
catches only SIGINT by itself) is polled every 0.5 ms. Until then a SIGINT ends the process
with -2 or a KeyboardInterrupt traceback (interpreter start-up, ``site`` and the ROS wheels'
``.pth`` hook, which re-executes the interpreter once when its environment variable is not set
yet, as from a fresh shell); bringup starts its nodes with SIGINT ignored instead. Median and
largest of ``--repeats``, from a fresh shell's environment and from an already prepared one
(as bringup's and the tests' children get).

Then the restart itself (``--restart``, on by default): the default loop (bringup's three
nodes, pressure plant and actuation) runs until the controller answers; one node is killed
(SIGKILL) and started again, and an in-process peer times, from the new process's start, its
first output at the peer (estimate/sinkage, command/tyre_pressure or sensors/wheel) and the
first command that answers a measurement published after the restart (the loop closed again:
the command's stamp is that measurement's), and after an estimator restart its first valid
estimate. The restarted node's own log line (``node_main.startup_line``) splits the time to
its built node: interpreter and ``site``, imports, ``rclpy.init``, construction; what follows
(first output at the peer) is DDS discovery and the node's first callback. Median and largest
of ``--restarts`` restarts per node, with the 1-minute load average at each restart.

``--load L`` makes the load a condition of the run: CPU hogs (``while True: pass`` processes
at normal priority, on this machine's cores) are started, and every 10 s hogs are added or
stopped so that the mean number of runnable tasks (``procs_running`` + ``procs_blocked`` of
/proc/stat, sampled every 0.2 s; what the kernel's load average averages) stays at L; the
measurements start once the 1-minute load average is within 0.5 of L (at most
``--load-wait`` s). Other processes on the machine count towards L (fewer hogs are then
needed; a machine already busier than L stays busier, and the load seen is what is
reported). The hogs are stopped at the end, on Ctrl-C, SIGTERM or an error too, and die with
the bench (PR_SET_PDEATHSIG) if it is killed.

``--tree DIR`` runs the nodes from another source tree (its package first on PYTHONPATH, this
venv's executables and parameter files), written to bench/results/startup_other_tree.json.
``--compare DIR`` measures both trees in one run, for a before/after at the same load: the
imports of each, and each node's restarts alternated between the two trees in the same
running loop (its other nodes from ``--tree``). Results name a tree by its commit, not its
path. The nodes and the observer run with bringup's environment (``node_environment``: the
shipped Fast DDS profile unless FASTRTPS_DEFAULT_PROFILES_FILE is set). ``--restart-env
NAME=VALUE`` alternates every restart with one whose node gets NAME=VALUE too (an empty VALUE
removes NAME: ``--restart-env FASTRTPS_DEFAULT_PROFILES_FILE=`` restarts every other node
without the profile, in a loop with it), written to bench/results/startup_env.json.
``--markdown`` prints the tables of doc/robustness.md ("Start-up and restart time") from
bench/results/startup.json and startup_env.json.
"""

import argparse
import ctypes
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import (machine_info, markdown_table, read_result, REPO, result_path,  # noqa: E402
                    table, write_result)

import numpy as np  # noqa: E402

NODES = {'simulator': 'SimulatorNode', 'estimator': 'EstimatorNode',
         'controller': 'ControllerNode'}

# Run in the child: measure the imports, then the construction; print one JSON line.
CHILD = r'''
import json, resource, sys, time
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
w0, c0 = time.perf_counter(), cpu()
import importlib
module = importlib.import_module('tyre_soil_ros.%(node)s_node')
import rclpy
w1, c1 = time.perf_counter(), cpu()
rclpy.init(args=['--ros-args', '--params-file', %(params)r])
node = getattr(module, %(cls)r)()
w2, c2 = time.perf_counter(), cpu()
node.destroy_node()
rclpy.shutdown()
print(json.dumps({'import_cpu_s': c1 - c0, 'import_wall_s': w1 - w0,
                  'construct_cpu_s': c2 - c1, 'construct_wall_s': w2 - w1}))
'''


#: The ROS wheels' .pth hook re-executes the interpreter once, with LD_LIBRARY_PATH, unless
#: this variable is set (it sets it for the new interpreter, so children inherit it).
BOOTSTRAPPED = '_ROS_WHEELS_BOOTSTRAP_COMPLETE'


def _caught(pid, signum):
    with open(f'/proc/{pid}/status', encoding='ascii') as stream:
        mask = next(int(line.split()[1], 16) for line in stream if line.startswith('SigCgt:'))
    return bool(mask >> (signum - 1) & 1)


def measure_guard(node, repeats, domain_id):
    """Seconds from the start of ``node``'s executable to its entry point's handlers."""
    exe = os.path.join(sys.prefix, 'bin', node)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.setdefault('ROS_LOG_DIR', os.path.join(REPO, 'build', 'ros_log'))
    fresh = {k: v for k, v in env.items() if k not in (BOOTSTRAPPED, 'LD_LIBRARY_PATH')}
    row = {'figure': f'{node}: exec to its signal handlers', 'node': node, 'unit': 's',
           'repeats': repeats}
    for label, child_env in (('fresh', fresh), ('prepared', env)):
        times = []
        for _ in range(repeats):
            start = time.monotonic()
            proc = subprocess.Popen([exe], env=child_env, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL, start_new_session=True)
            try:
                while proc.poll() is None:
                    try:
                        if _caught(proc.pid, signal.SIGTERM):
                            times.append(time.monotonic() - start)
                            break
                    except (OSError, StopIteration):
                        pass
                    time.sleep(0.0005)
            finally:
                proc.kill()
                proc.wait()
        row[f'{label}_s'] = float(np.median(times)) if times else None
        row[f'{label}_max_s'] = max(times) if times else None
    row['value'] = row['fresh_s']
    return row


def _child_env(domain_id, tree):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONPATH=tree)
    env.setdefault('ROS_LOG_DIR', os.path.join(REPO, 'build', 'ros_log'))
    return env


IMPORT_COLUMNS = ['ros', 'numpy', 'scipy', 'filterpy', 'tyre_soil_ros', 'other']


def _import_group(module):
    """The package a module's import time is counted to (IMPORT_COLUMNS)."""
    top = module.split('.')[0]
    if top in ('tyre_soil_ros', 'filterpy', 'scipy', 'numpy'):
        return top
    if (top in ('rclpy', 'rpyutils', 'ament_index_python') or top.startswith('rosidl')
            or top.endswith(('_msgs', '_srvs', '_interfaces'))):
        return 'ros'
    return 'other'


def import_groups(node, domain_id, tree):
    """Wall seconds of the node module's imports by package (``-X importtime`` self times;
    'ros' is rclpy, rpyutils, rosidl and the message/service packages)."""
    env = _child_env(domain_id, tree)
    out = subprocess.run([sys.executable, '-X', 'importtime', '-c',
                          f'import tyre_soil_ros.{node}_node'], env=env, capture_output=True,
                         text=True, check=True, cwd='/')
    sums = dict.fromkeys(IMPORT_COLUMNS, 0.0)
    for line in out.stderr.splitlines():
        fields = line.split('|')
        if not line.startswith('import time:') or not fields[1].strip().isdigit():
            continue
        sums[_import_group(fields[2].strip())] += int(fields[0].split(':')[1]) / 1e6
    return sums


def measure(node, repeats, domain_id, tree=REPO):
    params = os.path.join(REPO, 'config', f'{node}.yaml')
    env = _child_env(domain_id, tree)
    runs = []
    for _ in range(repeats):
        code = CHILD % {'node': node, 'params': params, 'cls': NODES[node]}
        out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                             text=True, check=True, cwd='/')
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    med = {k: float(np.median([r[k] for r in runs])) for k in runs[0]}
    groups = import_groups(node, domain_id, tree)
    return {'figure': f'{node}: imports + construction', 'node': node,
            'value': med['import_cpu_s'] + med['construct_cpu_s'], 'unit': 's CPU',
            **med, 'wall_s': med['import_wall_s'] + med['construct_wall_s'],
            **{f'import_{g}_s': v for g, v in groups.items()}, 'repeats': repeats}


_PR_SET_PDEATHSIG = 1


def _hog_setup():
    """In a hog before exec: its own session (a terminal's Ctrl-C is the bench's to handle)
    and SIGKILL when the bench dies."""
    os.setsid()
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def runnable_tasks():
    """procs_running + procs_blocked of /proc/stat (what the load average averages), less
    the reading thread itself."""
    counts = {}
    with open('/proc/stat', encoding='ascii') as stream:
        for line in stream:
            if line.startswith(('procs_running', 'procs_blocked')):
                key, value = line.split()
                counts[key] = int(value)
    return counts['procs_running'] - 1 + counts['procs_blocked']


class LoadHold:
    """CPU hogs (busy loops at normal priority) holding the 1-minute load average near
    ``target``: every ``period_s`` the mean of runnable_tasks() over that period is compared
    with the target and hogs are added or stopped by the difference (rounded)."""

    def __init__(self, target, period_s=10.0, sample_s=0.2):
        self.target, self.period_s, self.sample_s = target, period_s, sample_s
        self.hogs = []
        self.hog_counts = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._hold, name='load_hold', daemon=True)
        self._lock = threading.Lock()

    def __enter__(self):
        others = os.getloadavg()[0]
        self._set(max(0, round(self.target - others)))
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self._set(0)

    def _set(self, count):
        with self._lock:
            while len(self.hogs) < count:
                self.hogs.append(subprocess.Popen(
                    [sys.executable, '-c', 'while True: pass'], stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                    preexec_fn=_hog_setup))
            while len(self.hogs) > count:
                hog = self.hogs.pop()
                hog.kill()
                hog.wait()

    def _hold(self):
        samples = []
        start = time.monotonic()
        next_adjust = start + self.period_s
        while not self._stop.wait(self.sample_s):
            samples.append(runnable_tasks())
            now = time.monotonic()
            if now >= next_adjust:
                mean = sum(samples) / len(samples)
                self._set(max(0, len(self.hogs) + round(self.target - mean)))
                # (s since the start, mean runnable tasks, hogs from now on)
                self.hog_counts.append((round(now - start, 1), round(mean, 2), len(self.hogs)))
                samples.clear()
                next_adjust = now + self.period_s

    def wait_for_target(self, timeout_s, tolerance=0.5):
        """Until the 1-minute load average is within ``tolerance`` of the target; returns
        (reached, load average, seconds waited)."""
        start = time.monotonic()
        while True:
            load = os.getloadavg()[0]
            waited = time.monotonic() - start
            if abs(load - self.target) <= tolerance or waited >= timeout_s:
                return abs(load - self.target) <= tolerance, load, waited
            time.sleep(1.0)


COLUMNS = [('figure', 'figure'), ('value', 'CPU s'), ('import_cpu_s', 'imports CPU'),
           ('construct_cpu_s', 'construct CPU'), ('wall_s', 'wall s')]
IMPORT_TABLE = [('figure', 'figure')] + [(f'import_{g}_s', g) for g in IMPORT_COLUMNS]
GUARD_COLUMNS = [('figure', 'figure'), ('fresh_s', 'from a shell s (median)'),
                 ('fresh_max_s', 'max s'), ('prepared_s', 'prepared env s (median)'),
                 ('prepared_max_s', 'max s')]
RESTART_COLUMNS = [('figure', 'figure'), ('value', 'closed loop s (median)'),
                   ('closed_max_s', 'max s'), ('first_output_s', 'first output s (median)'),
                   ('load', 'load average 1 min'), ('load_max', 'max'),
                   ('restarts', 'restarts')]
#: Where a restart's time goes (medians, s from the new process's start).
TIMELINE_COLUMNS = [('figure', 'node'), ('interpreter_s', 'interpreter'),
                    ('init_s', 'rclpy.init'), ('imports_s', 'imports'),
                    ('imports_cpu_s', '(CPU)'), ('construct_s', 'construction'),
                    ('logged_s', 'built at'), ('first_output_s', 'first output at'),
                    ('first_valid_s', 'first valid estimate at'), ('value', 'closed loop at')]
#: Topic of each node's first output after a restart.
FIRST_OUTPUT = {'estimator': 'estimate', 'controller': 'command', 'simulator': 'wheel'}
#: The restarted node's start-up log line (tyre_soil_ros.node_main.startup_line): its parts.
STARTUP_LINE = re.compile(r'start-up: started ([0-9.]+) s ago, interpreter ([0-9.]+) s(.*)')
STARTUP_PART = re.compile(r'(rclpy\.init|imports|construction) ([0-9.]+) s \(([0-9.]+) s CPU\)')
PART_KEYS = {'rclpy.init': 'init', 'imports': 'imports', 'construction': 'construct'}
STARTUP_KEYS = ('built_s', 'interpreter_s', 'imports_s', 'imports_cpu_s', 'init_s',
                'init_cpu_s', 'construct_s', 'construct_cpu_s')


#: A ROS log line's wall-clock stamp (s): the first after a restart is the constructor's.
LOG_STAMP = re.compile(r'\[(?:INFO|WARN)\] \[([0-9]+\.[0-9]+)\]')


def startup_parts(log_path, offset, t0_ns):
    """The parts of the last start-up logged in ``log_path`` after byte ``offset``, and the
    time from ``t0_ns`` (wall clock) to the first line logged (the constructor's, in every
    tree; a tree without the start-up line gives only that)."""
    try:
        with open(log_path, 'rb') as stream:
            stream.seek(offset)
            text = stream.read().decode('utf-8', 'replace')
    except OSError:
        return {}
    stamp = LOG_STAMP.search(text)
    parts = {'logged_s': float(stamp.group(1)) - t0_ns / 1e9} if stamp else {}
    found = STARTUP_LINE.findall(text)
    if not found:
        return parts
    built, interpreter, rest = found[-1]
    parts.update(built_s=float(built), interpreter_s=float(interpreter))
    for label, wall, cpu in STARTUP_PART.findall(rest):
        parts[f'{PART_KEYS[label]}_s'] = float(wall)
        parts[f'{PART_KEYS[label]}_cpu_s'] = float(cpu)
    return parts


def _tree_env(env, tree):
    """``env`` (bench_ros_loop.node_env: this tree first on PYTHONPATH) with ``tree`` instead."""
    return dict(env, PYTHONPATH=tree + env['PYTHONPATH'][len(REPO):])


def _variant_env(env, extra):
    """``env`` with ``extra`` (NAME: value; an empty value removes NAME)."""
    env = dict(env, **{k: v for k, v in extra.items() if v})
    for name in [k for k, v in extra.items() if not v]:
        env.pop(name, None)
    return env


def measure_restart(node, restarts, domain_id, trees=(REPO,), variants=None):
    """Kill ``node`` in the running default loop and start it again, ``restarts`` times from
    each of ``trees`` in turn (the loop's other nodes run from the first): one row per tree,
    the trees' restarts interleaved, so that they see the same load. ``variants`` (tree,
    extra environment) pairs instead of ``trees`` also vary the restarted node's environment."""
    from bench_ros_loop import LOG_DIR, LoopPeer, node_env
    from tyre_soil_ros.bringup import Loop, loop_commands, node_environment
    variants = variants or [(tree, {}) for tree in trees]
    # Each restart's environment as bringup gives it (the DDS profile), then the variant's.
    envs = [_variant_env(node_environment(_tree_env(node_env(domain_id), tree)), extra)
            for tree, extra in variants]
    log_dir = os.path.join(LOG_DIR, f'restart_{node}')
    loop = Loop(loop_commands(), env=envs[0], log_dir=log_dir)
    log_path = os.path.join(log_dir, f'{node}.log')
    peer = LoopPeer(domain_id)
    runs = [[] for _ in variants]
    try:
        loop.start()
        if not peer.spin_for(30.0, until=lambda: len(peer.command) >= 20):
            return [{'figure': f'{node}: restart to closed loop', 'error': 'no commands'}]
        for i in range(restarts * len(variants)):
            proc = loop.processes[node]
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            peer.spin_for(0.5)
            peer.clear()
            offset = os.path.getsize(log_path)
            load = os.getloadavg()[0]
            loop.env = envs[i % len(variants)]
            t0 = time.time_ns()
            loop.spawn(node)

            def answered():
                wheel = {s for r, s in peer.wheel if r > t0}
                return any(s in wheel for _, s in peer.command)
            if not peer.spin_for(30.0, until=answered):
                break
            run = {'load': load}
            # (The peer may match the new publisher after the loop's own subscribers.)
            outputs = [o[0] for o in getattr(peer, FIRST_OUTPUT[node]) if o[0] > t0]
            if outputs:
                run['first_output_s'] = (outputs[0] - t0) / 1e9
            valid = [r for r, _, v in peer.estimate if r > t0 and v]
            if valid and node == 'estimator':
                run['first_valid_s'] = (valid[0] - t0) / 1e9
            wheel = {s for r, s in peer.wheel if r > t0}
            run['closed_s'] = (min(r for r, s in peer.command if s in wheel) - t0) / 1e9
            peer.spin_for(2.0)
            run.update(startup_parts(log_path, offset, t0))
            runs[i % len(variants)].append(run)
    finally:
        peer.close()
        loop.stop()
    return [_restart_row(node, tree, variant_runs, extra)
            for (tree, extra), variant_runs in zip(variants, runs)]


def env_label(extra):
    """'with NAME=value' ('without NAME' for an empty value); a path by its file name."""
    return ', '.join(f'with {k}={os.path.basename(v)}' if v else f'without {k}'
                     for k, v in sorted(extra.items()))


def tree_label(tree):
    """'this tree', or 'other tree' and its commit (results name no machine path)."""
    if tree == REPO:
        return 'this tree'
    out = subprocess.run(['git', '-C', tree, 'rev-parse', '--short', 'HEAD'],
                         capture_output=True, text=True, check=False)
    return f'other tree {out.stdout.strip()}'.strip()


def _restart_row(node, tree, runs, extra=None):
    parts = ([] if tree == REPO else [tree_label(tree)]) + ([env_label(extra)] if extra else [])
    label = f' ({"; ".join(parts)})' if parts else ''
    if not runs:
        return {'figure': f'{node}{label}: restart to closed loop', 'tree': tree_label(tree),
                'env': env_label(extra or {}), 'error': 'never closed again'}
    closed = [r['closed_s'] for r in runs]
    loads = [r['load'] for r in runs]
    row = {'figure': f'{node}{label}: restart to closed loop', 'node': node,
           'tree': tree_label(tree), 'env': env_label(extra or {}),
           'unit': 's', 'value': float(np.median(closed)), 'closed_max_s': max(closed),
           'closed_s': closed, 'load': float(np.median(loads)), 'load_min': min(loads),
           'load_max': max(loads), 'loads': loads, 'restarts': len(runs), 'runs': runs}
    for key in ('first_output_s', 'first_valid_s', 'logged_s') + STARTUP_KEYS:
        values = [r[key] for r in runs if key in r]
        row[key] = float(np.median(values)) if values else None
    return row


#: The tables of doc/robustness.md ("Start-up and restart time"), from startup.json.
DOC_RESTART_COLUMNS = [('figure', 'node restarted'), ('value', 'closed loop s (median)'),
                       ('closed_max_s', 'max s'), ('load_min', 'load average from'),
                       ('load_max', 'to'), ('restarts', 'restarts')]
DOC_PARTS_COLUMNS = [('figure', 'node restarted'), ('interpreter_s', 'interpreter s'),
                     ('init_cpu_s', 'rclpy.init CPU s'), ('imports_cpu_s', 'imports CPU s'),
                     ('construct_cpu_s', 'construction CPU s'), ('logged_s', 'built at s'),
                     ('first_output_s', 'first output at s'), ('value', 'closed loop at s')]

DOC_COMPARE_COLUMNS = [('figure', 'node restarted'), ('value', 'closed loop s (median)'),
                       ('closed_max_s', 'max s'), ('logged_s', 'built at s'),
                       ('first_output_s', 'first output at s'), ('load_min', 'load average from'),
                       ('load_max', 'to')]


def print_markdown():
    """The tables of doc/robustness.md from bench/results/startup.json."""
    data = read_result('startup')
    rows = [dict(r, figure=r['node']) for r in data['restart']
            if 'error' not in r and r.get('tree', 'this tree') == 'this tree']
    print(markdown_table(rows, DOC_RESTART_COLUMNS))
    print()
    print(markdown_table(rows, DOC_PARTS_COLUMNS))
    other = [dict(r, figure=r['node']) for r in data['restart']
             if 'error' not in r and r.get('tree', 'this tree') != 'this tree']
    if other:
        print(f'\n--compare ({data.get("compare")}), the same restarts alternated with the '
              'above:\n')
        print(markdown_table(other, DOC_COMPARE_COLUMNS))
    if os.path.isfile(result_path('startup_env')):
        data = read_result('startup_env')
        rows = [dict(r, figure=f'{r["node"]} {r.get("env") or "as bringup starts it"}')
                for r in data['restart'] if 'error' not in r]
        print(f'\n--restart-env ({data.get("restart_env")}), every other restart:\n')
        print(markdown_table(rows, DOC_COMPARE_COLUMNS))


def _terminate(_signum, _frame):
    raise SystemExit(143)      # SIGTERM: unwind, so that the hogs and the loop are stopped


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='one process per node')
    parser.add_argument('--repeats', type=int, default=5,
                        help='processes per node for the imports and the signal handlers')
    parser.add_argument('--restarts', type=int, default=3, help='restarts per node')
    parser.add_argument('--domain', type=int, default=int(os.environ.get('BENCH_DOMAIN_ID',
                                                                         '93')))
    parser.add_argument('--load', type=float, default=None, metavar='L',
                        help='hold the 1-minute load average near L with CPU hogs')
    parser.add_argument('--load-wait', type=float, default=240.0, metavar='S',
                        help='longest wait for the load average to reach --load')
    parser.add_argument('--tree', default=REPO, help='source tree of the nodes (default: '
                        'this one; another one writes startup_other_tree.json)')
    parser.add_argument('--compare', default=None, metavar='DIR',
                        help='also DIR\'s nodes: imports measured for both, restarts '
                             'alternated between --tree and DIR in the same loop')
    parser.add_argument('--restart-env', action='append', default=[], metavar='NAME=VALUE',
                        help='every other restart (of each tree) with NAME=VALUE in the '
                             'restarted node\'s environment (an empty VALUE: without NAME); '
                             'repeatable')
    parser.add_argument('--no-restart', dest='restart', action='store_false',
                        help='only imports and construction')
    parser.add_argument('--no-guard', dest='guard', action='store_false',
                        help='skip the time to the signal handlers')
    parser.add_argument('--markdown', action='store_true', help='only print the tables of '
                        'doc/robustness.md from bench/results/startup.json')
    args = parser.parse_args(argv)
    if args.markdown:
        return print_markdown()
    signal.signal(signal.SIGTERM, _terminate)
    # The observer is one more participant of the loop: the nodes' DDS profile for it too
    # (read at this process's first participant).
    from tyre_soil_ros.bringup import node_environment
    os.environ.update(node_environment())
    tree = os.path.realpath(args.tree)
    own = tree == os.path.realpath(REPO)
    tree = REPO if own else tree
    trees = [tree] + ([os.path.realpath(args.compare)] if args.compare else [])
    extra = dict(item.partition('=')[::2] for item in args.restart_env)
    variants = [(each, env) for each in trees for env in ([{}, extra] if extra else [{}])]
    repeats = 1 if args.quick else args.repeats
    # Imports and construction in CPU: measured before any hog starts.
    rows = []
    for node in NODES:
        for each in trees:
            row = measure(node, repeats, args.domain, each)
            if each != REPO:
                row['figure'] = f'{node} ({tree_label(each)}): imports + construction'
            rows.append(dict(row, tree=tree_label(each)))
    info = machine_info()
    print(f'tree: {"this one" if own else tree}'
          + (f'; compared with {trees[1]}' if args.compare else ''))
    print(table(rows, COLUMNS, title=f'Node start-up, median of {repeats} ({info["cpus"]} '
                                     f'CPUs, load {info["load_average_1_5_15"]})'))
    print()
    print(table(rows, IMPORT_TABLE, title='Imports by package (wall s, -X importtime self '
                                          'times, one process)'))
    guard_rows, restart_rows, load_info = [], [], None
    hold = LoadHold(args.load) if args.load is not None else None
    try:
        if hold is not None:
            hold.__enter__()
            reached, seen, waited = hold.wait_for_target(args.load_wait)
            load_info = {'target': args.load, 'reached': reached, 'load_at_start': seen,
                         'waited_s': waited, 'hogs_at_start': len(hold.hogs)}
            print(f'\nload: target {args.load:g}, 1-minute load average {seen:.2f} after '
                  f'{waited:.0f} s with {len(hold.hogs)} hogs'
                  + ('' if reached else ' (target not reached)'))
        if args.guard:
            guard_rows = [measure_guard(node, repeats, args.domain) for node in NODES]
            print()
            print(table(guard_rows, GUARD_COLUMNS, title='Start to the entry point\'s signal '
                        'handlers (a SIGINT before them is not the package\'s), median of '
                        f'{repeats}, load {os.getloadavg()[0]:.1f}'))
        if args.restart:
            restart_rows = [row for node in NODES for row in measure_restart(
                node, 1 if args.quick else args.restarts, args.domain, trees, variants)]
    finally:
        if hold is not None:
            hold.__exit__(None, None, None)
            load_info = dict(load_info or {}, hog_counts=hold.hog_counts)
    if restart_rows:
        print()
        print(table(restart_rows, RESTART_COLUMNS, title='Restart (SIGKILL, start again) to '
                    'closed loop, the default loop'
                    + (f', load held at {args.load:g}' if args.load is not None else '')))
        print()
        print(table([r for r in restart_rows if 'error' not in r], TIMELINE_COLUMNS,
                    title='Where a restart\'s time goes (median s from the process start; '
                          'the parts are the node\'s own log line, "built at" its '
                          'constructor\'s log stamp)'))
        for row in restart_rows:
            if 'error' in row:
                print(f'  {row["figure"]}: ERROR {row["error"]}')
    name = 'startup' if own else 'startup_other_tree'
    path = write_result(name + ('_env' if extra else ''), rows, restart_env=env_label(extra),
                        tree=tree_label(tree),
                        compare=tree_label(trees[1]) if args.compare else None,
                        load=load_info,
                        restart=restart_rows, columns=COLUMNS,
                        import_columns=IMPORT_TABLE, restart_columns=RESTART_COLUMNS,
                        timeline_columns=TIMELINE_COLUMNS, guard=guard_rows,
                        guard_columns=GUARD_COLUMNS)
    print(f'wrote {path}')


if __name__ == '__main__':
    main()
