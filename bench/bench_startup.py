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


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='one process per node')
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--domain', type=int, default=int(os.environ.get('BENCH_DOMAIN_ID',
                                                                         '93')))
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else args.repeats
    rows = [measure(node, repeats, args.domain) for node in NODES]
    info = machine_info()
    print(table(rows, COLUMNS, title=f'Node start-up, median of {repeats} ({info["cpus"]} '
                                     f'CPUs, load {info["load_average_1_5_15"]})'))
    path = write_result('startup', rows, columns=COLUMNS)
    print(f'wrote {path}')


if __name__ == '__main__':
    main()
