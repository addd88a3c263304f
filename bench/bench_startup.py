"""Node start-up cost (issue 8: a restarted node must close the loop again within 5 s);
prints a table, writes bench/results/startup.json.

    python bench/bench_startup.py [--quick]

For each node, a fresh interpreter imports ``tyre_soil_ros.<node>_node`` and constructs the
node with its shipped parameter file (what ``ros2 run`` does before spinning), and reports
the CPU time (user + system, ``resource.getrusage``) and the wall time of each part: the
imports, then ``rclpy.init`` + the node's constructor (parameters, soil library, filter or
plant, publishers, subscriptions). CPU is the figure that does not depend on the machine's
load; wall time is what a restart waits for. DDS discovery and the first message come after
this (bench_ros_loop.py, and the restart tests in test/test_robustness_faults.py). Each
figure is the median of ``--repeats`` fresh processes.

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
the command's stamp is that measurement's). Median and largest of ``--repeats`` restarts per
node, with the load average.
"""

import argparse
import json
import os
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import machine_info, REPO, table, write_result  # noqa: E402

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
    import signal
    import time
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


def measure(node, repeats, domain_id):
    params = os.path.join(REPO, 'config', f'{node}.yaml')
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.setdefault('ROS_LOG_DIR', os.path.join(REPO, 'build', 'ros_log'))
    runs = []
    for _ in range(repeats):
        code = CHILD % {'node': node, 'params': params, 'cls': NODES[node]}
        out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                             text=True, check=True, cwd='/')
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    med = {k: float(np.median([r[k] for r in runs])) for k in runs[0]}
    return {'figure': f'{node}: imports + construction', 'node': node,
            'value': med['import_cpu_s'] + med['construct_cpu_s'], 'unit': 's CPU',
            **med, 'wall_s': med['import_wall_s'] + med['construct_wall_s'],
            'repeats': repeats}


COLUMNS = [('figure', 'figure'), ('value', 'CPU s'), ('import_cpu_s', 'imports CPU'),
           ('construct_cpu_s', 'construct CPU'), ('wall_s', 'wall s')]
GUARD_COLUMNS = [('figure', 'figure'), ('fresh_s', 'from a shell s (median)'),
                 ('fresh_max_s', 'max s'), ('prepared_s', 'prepared env s (median)'),
                 ('prepared_max_s', 'max s')]
RESTART_COLUMNS = [('figure', 'figure'), ('value', 'closed loop s (median)'),
                   ('closed_max_s', 'max s'), ('first_output_s', 'first output s (median)'),
                   ('load', 'load average 1 min'), ('restarts', 'restarts')]
#: Topic of each node's first output after a restart.
FIRST_OUTPUT = {'estimator': 'estimate', 'controller': 'command', 'simulator': 'wheel'}


def measure_restart(node, repeats, domain_id):
    """Kill ``node`` in the running default loop and start it again, ``repeats`` times."""
    import signal
    import time
    from bench_ros_loop import LOG_DIR, LoopPeer, node_env
    from tyre_soil_ros.bringup import Loop, loop_commands
    loop = Loop(loop_commands(), env=node_env(domain_id),
                log_dir=os.path.join(LOG_DIR, f'restart_{node}'))
    peer = LoopPeer(domain_id)
    closed, first, loads = [], [], []
    try:
        loop.start()
        if not peer.spin_for(30.0, until=lambda: len(peer.command) >= 20):
            return {'figure': f'{node}: restart to closed loop', 'error': 'no commands'}
        for _ in range(repeats):
            proc = loop.processes[node]
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            peer.spin_for(0.5)
            peer.clear()
            t0 = time.time_ns()
            loads.append(os.getloadavg()[0])
            loop.spawn(node)

            def answered():
                wheel = {s for r, s in peer.wheel if r > t0}
                return any(s in wheel for _, s in peer.command)
            if not peer.spin_for(30.0, until=answered):
                break
            # (The peer may match the new publisher after the loop's own subscribers.)
            outputs = [o[0] for o in getattr(peer, FIRST_OUTPUT[node]) if o[0] > t0]
            if outputs:
                first.append((outputs[0] - t0) / 1e9)
            wheel = {s for r, s in peer.wheel if r > t0}
            closed.append((min(r for r, s in peer.command if s in wheel) - t0) / 1e9)
            peer.spin_for(2.0)
    finally:
        peer.close()
        loop.stop()
    if not closed:
        return {'figure': f'{node}: restart to closed loop', 'error': 'never closed again'}
    return {'figure': f'{node}: restart to closed loop', 'node': node, 'unit': 's',
            'value': float(np.median(closed)), 'closed_max_s': max(closed),
            'first_output_s': float(np.median(first)) if first else None, 'closed_s': closed,
            'load': float(np.median(loads)), 'restarts': len(closed)}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='one process per node')
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--domain', type=int, default=int(os.environ.get('BENCH_DOMAIN_ID',
                                                                         '93')))
    parser.add_argument('--no-restart', dest='restart', action='store_false',
                        help='only imports and construction')
    parser.add_argument('--no-guard', dest='guard', action='store_false',
                        help='skip the time to the signal handlers')
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else args.repeats
    rows = [measure(node, repeats, args.domain) for node in NODES]
    info = machine_info()
    print(table(rows, COLUMNS, title=f'Node start-up, median of {repeats} ({info["cpus"]} '
                                     f'CPUs, load {info["load_average_1_5_15"]})'))
    guard_rows = []
    if args.guard:
        guard_rows = [measure_guard(node, repeats, args.domain) for node in NODES]
        print()
        print(table(guard_rows, GUARD_COLUMNS, title='Start to the entry point\'s signal '
                    'handlers (a SIGINT before them is not the package\'s), median of '
                    f'{repeats}, load {os.getloadavg()[0]:.1f}'))
    restart_rows = []
    if args.restart:
        restart_rows = [measure_restart(node, 1 if args.quick else 3, args.domain)
                        for node in NODES]
        print()
        print(table(restart_rows, RESTART_COLUMNS, title='Restart (SIGKILL, start again) to '
                    'closed loop, the default loop'))
        for row in restart_rows:
            if 'error' in row:
                print(f'  {row["figure"]}: ERROR {row["error"]}')
    path = write_result('startup', rows, restart=restart_rows, columns=COLUMNS,
                        restart_columns=RESTART_COLUMNS, guard=guard_rows,
                        guard_columns=GUARD_COLUMNS)
    print(f'wrote {path}')


if __name__ == '__main__':
    main()
