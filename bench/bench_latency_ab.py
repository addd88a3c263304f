"""A loop's latency per hop (the default loop's, or ``--loop K``), A against B, alternating.

    python bench/bench_latency_ab.py [--base DIR] [--base-sim K=V ...] [--rounds N]
                                     [--window S] [--loop K]

B is this tree; A is the source tree ``DIR`` (another checkout, e.g. ``git archive main |
tar -x -C DIR``; default: this tree too) with the simulator parameters ``--base-sim`` (e.g.
``publish_lead_s=0``). Each round runs the default loop (``bench_ros_loop.py --loop-only
0``: bringup default, 5 ms timer, 200 Hz sensors) once as A and once as B (which goes first
alternates by round), the same peer and the same commands, on the same ROS domain
(BENCH_DOMAIN_BASE), and prints each run's hops (``bench_ros_loop.hop_split``: p50/p90/p99
of the sensor age, the estimator, the controller and the end-to-end latency; the
simulator's own wheel publication age), its CPU and the load average at its end, then the
median over the rounds of each. On a busy machine only rounds compare: a pair runs within
~30 s, under about the same load. ``--loop K`` runs bench_ros_loop's loop configuration K
instead (``LOOP_RUNS``, as ``--loop-only K``: 2 is the 1 kHz loop under SCHED_FIFO 20), with
``--base-sim`` added to its parameters for A.
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import bench_ros_loop as brl  # noqa: E402
from common import REPO, table  # noqa: E402

COLUMNS = [('round', 'round'), ('tree', 'tree'), ('load', 'load')] + brl.HOP_COLUMNS[1:] + [
    ('cpu_simulator', 'CPU sim'), ('cpu_estimator', 'CPU est'),
    ('cpu_controller', 'CPU ctl'), ('step_rate_hz', 'steps/s'), ('overruns', 'overruns'),
    ('processed_fraction', 'processed'), ('est_us_per_measurement', 'est us/meas')]


def run(tree, sim, window, domain, loop=None):
    brl.NODE_TREE[0] = tree
    if loop is None:
        row = brl.measure_loop('default loop', 'main', sim, domain, window)
    else:
        label, executor, extra = brl.LOOP_RUNS[loop]
        row = brl.measure_loop(label, executor, dict(extra, **sim), domain, window)
    row['load'] = os.getloadavg()[0]
    return row


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--base', default=REPO, help='source tree of A (default: this one)')
    parser.add_argument('--base-sim', nargs='*', default=[], metavar='K=V',
                        help="A's simulator parameters (numbers)")
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--window', type=float, default=12.0, help='window per run (s)')
    parser.add_argument('--loop', type=int, default=None, metavar='K',
                        help="bench_ros_loop's loop configuration K (LOOP_RUNS) instead of "
                        'the default loop at normal scheduling')
    args = parser.parse_args(argv)
    sim = {key: float(value) for key, value in (kv.split('=', 1) for kv in args.base_sim)}
    trees = {'A': (os.path.abspath(args.base), sim), 'B': (REPO, {})}
    print(f'A: {trees["A"][0]} {sim}; B: {REPO}', flush=True)
    rows = []
    for k in range(args.rounds):
        order = ('A', 'B') if k % 2 == 0 else ('B', 'A')
        for name in order:
            row = run(*trees[name], args.window, brl.DOMAIN_BASE, args.loop)
            row.update(round=k + 1, tree=name)
            rows.append(row)
            print(table([row], COLUMNS), flush=True)
            if 'error' in row:
                print(f'  ERROR {row["error"]}', flush=True)
    print()
    name = 'Default loop' if args.loop is None else brl.LOOP_RUNS[args.loop][0]
    print(table(rows, COLUMNS, title=f'{name} per hop (ms), {args.window:g} s windows'))
    medians = []
    for name in trees:
        mine = [r for r in rows if r['tree'] == name and 'error' not in r]
        if mine:
            med = {key: float(np.median([r[key] for r in mine if r.get(key) is not None]))
                   for key, _ in COLUMNS[2:] if any(r.get(key) is not None for r in mine)}
            medians.append(dict(med, round='median', tree=name))
    print(table(medians, COLUMNS, title='Median over the rounds'))


if __name__ == '__main__':
    main()
