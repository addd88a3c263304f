"""Soak: the integration suite N times in a row, then a long closed-loop run whose memory
must stay flat (issue 8; ``make soak``).

    .venv/bin/python bench/soak.py                      # 50 suite runs + 3600 s loop
    .venv/bin/python bench/soak.py --runs 2 --duration 120 --interval 2
    .venv/bin/python bench/soak.py --runs 0 --duration 600   # loop only

Part 1 runs ``python -m pytest test/system/test_integration_loop.py`` (or the ``--tests``
given) ``--runs`` times and counts the runs that fail (each run's exit code, wall time and
the load average before and after it are recorded). ``--hog`` keeps one core busy with a
CPU hog (a Python busy loop) meanwhile, as the suite's soak under load does:

    .venv/bin/python bench/soak.py --runs 20 --duration 0 --hog \
        --tests test/system/test_robustness_faults.py --result soak_faults

Part 2 starts the loop as ``bringup`` does (three processes; ``--soil``, ``--plant``,
``--actuation``, ``--scenario``) for ``--duration`` seconds and samples every node's resident
set size (VmRSS from /proc/<pid>/status, the node's process; its process group has no other
members) every ``--interval`` seconds. After a warm-up (``--warmup`` s: imports, first
allocations, DDS discovery) it fits a straight line to each node's RSS and reports the slope
in MB/hour with the standard error of the slope; memory is called flat when
|slope| <= ``--flat-mb-per-hour`` (default 2 MB/h: a leak of 1 kB per 200 Hz message would
be 720 MB/h). A node that exits during the run fails the soak.

Results go to ``bench/results/soak.json`` (with the machine and the commit) and a table on
stdout, after every suite run too (``complete: false`` until the end); the exit code is 0 only
if every suite run passed, no node died and memory stayed flat. SIGINT or SIGTERM stops the
soak cleanly: the suite run in progress is interrupted (its nodes stopped) and not counted,
the loop is stopped, and what was measured is written.
"""

import argparse
import os
import signal
import subprocess
import sys
import time

import numpy as np

from common import machine_info, REPO, table, write_result   # also puts REPO on sys.path
from tyre_soil_ros.bringup import Loop, loop_commands


#: The suite a soak run runs by default: the closed loop's integration tests.
SUITE = 'test/system/test_integration_loop.py'


def env_for(domain_id):
    env = dict(os.environ)
    env.setdefault('PYTHONPATH', REPO)
    env.setdefault('ROS_LOG_DIR', os.path.join(REPO, 'build', 'ros_log'))
    # Localhost discovery: shared memory and UDPv4 (bench_ros_loop.node_env).
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    return env


def _default_sigint():
    """In the pytest child: SIGINT back to its default, so Python turns it into
    KeyboardInterrupt (the suite's fixtures then stop their nodes) even when the soak was
    started as a background job, with SIGINT ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run_suite(runs, stop_on_failure, log_dir, stop, on_run=None, tests=(SUITE,)):
    """The integration suite (or ``tests``) ``runs`` times; returns one row per run.

    ``stop`` (a list) non-empty ends the soak: a run in progress is interrupted (SIGINT to
    pytest) and not counted. ``on_run(rows)`` is called after every run (partial results).
    """
    rows = []
    cmd = [sys.executable, '-m', 'pytest', *tests, '-q', '-rfE', '-p', 'no:cacheprovider']
    env = dict(os.environ, ROS_LOG_DIR=os.environ.get(
        'ROS_LOG_DIR', os.path.join(REPO, 'build', 'ros_log')))
    for i in range(runs):
        if stop:
            break
        start = time.monotonic()
        load_before = os.getloadavg()[0]
        log = os.path.join(log_dir, f'suite_{i + 1:03d}.log')
        with open(log, 'wb') as out:
            # Each run's failed tests keep their node logs apart (test/conftest.py).
            proc = subprocess.Popen(cmd, cwd=REPO, stdout=out, stderr=subprocess.STDOUT,
                                    env=dict(env, TEST_FAILURE_DIR=os.path.join(
                                        log_dir, f'failures_{i + 1:03d}')),
                                    preexec_fn=_default_sigint)
            while proc.poll() is None:
                if stop:
                    proc.send_signal(signal.SIGINT)
                    try:
                        proc.wait(60)
                    except subprocess.TimeoutExpired:
                        proc.kill()
                        proc.wait()
                    break
                time.sleep(0.5)
        if stop:
            print(f'suite run {i + 1}/{runs}: interrupted ({stop[0]}), not counted', flush=True)
            break
        code = proc.returncode
        wall = time.monotonic() - start
        with open(log, encoding='utf-8', errors='replace') as stream:
            summary = [line.strip() for line in stream if ' passed' in line or
                       ' failed' in line or ' error' in line][-1:] or ['(no summary)']
        load = (load_before, os.getloadavg()[0])
        rows.append({'run': i + 1, 'exit_code': code, 'wall_s': wall, 'summary': summary[0],
                     'load_average_before_after': load})
        print(f'suite run {i + 1}/{runs}: exit {code}, {wall:.0f} s, load {load[0]:.1f} -> '
              f'{load[1]:.1f}: {summary[0]}', flush=True)
        if on_run is not None:
            on_run(rows)
        if code != 0 and stop_on_failure:
            break
    return rows


def rss_mb(pid):
    """VmRSS of a process in MB (None if it is gone)."""
    try:
        with open(f'/proc/{pid}/status', encoding='ascii') as stream:
            for line in stream:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def slope_mb_per_hour(t_s, rss):
    """Least-squares slope (MB/h) of rss over t and its standard error."""
    t = np.asarray(t_s, dtype=float) / 3600.0
    y = np.asarray(rss, dtype=float)
    if len(t) < 3 or np.ptp(t) == 0.0:
        return float('nan'), float('nan')
    a = np.vstack([t, np.ones_like(t)]).T
    coef, res, *_ = np.linalg.lstsq(a, y, rcond=None)
    resid = y - a @ coef
    dof = max(len(t) - 2, 1)
    se = np.sqrt(resid @ resid / dof / np.sum((t - t.mean()) ** 2))
    return float(coef[0]), float(se)


def git_commit():
    """The commit the soak runs (its figures hold for that code), or None."""
    try:
        return subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=REPO, capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def run_loop(args, log_dir, stop=()):
    """Closed loop for args.duration s; RSS samples per node; returns (rows, samples, dead).
    A signal (``stop`` non-empty) ends it early; the samples so far are fitted."""
    commands = loop_commands(soil=args.soil, plant=args.plant, actuation=args.actuation,
                             scenario=args.scenario)
    loop = Loop(commands, env=env_for(args.domain), log_dir=log_dir).start()
    samples = {name: [] for name in commands}
    dead = []
    start = time.monotonic()
    next_report = start + 60.0
    try:
        while time.monotonic() - start < args.duration and not stop:
            time.sleep(args.interval)
            t = time.monotonic() - start
            for name, proc in loop.processes.items():
                if proc.poll() is not None:
                    dead.append(name)
                    continue
                value = rss_mb(proc.pid)
                if value is not None:
                    samples[name].append((t, value))
            if dead:
                print(f'soak: {", ".join(sorted(set(dead)))} exited after {t:.0f} s',
                      flush=True)
                break
            if time.monotonic() > next_report:
                next_report += 60.0
                print(f'{t:6.0f} s: ' + ', '.join(
                    f'{n} {s[-1][1]:.1f} MB' for n, s in samples.items() if s), flush=True)
    finally:
        codes = loop.stop()
    rows = []
    for name, values in samples.items():
        kept = [(t, v) for t, v in values if t >= args.warmup]
        slope, se = slope_mb_per_hour([t for t, _ in kept], [v for _, v in kept])
        rows.append({'node': name, 'samples': len(kept),
                     'rss_start_mb': kept[0][1] if kept else None,
                     'rss_end_mb': kept[-1][1] if kept else None,
                     'rss_max_mb': max((v for _, v in kept), default=None),
                     'slope_mb_per_h': slope, 'slope_se_mb_per_h': se,
                     'flat': bool(abs(slope) <= args.flat_mb_per_hour) if kept else False,
                     'exit_code': codes.get(name)})
    return rows, samples, sorted(set(dead))


def build_parser():
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--runs', type=int, default=50, help='integration suite runs (0: none)')
    p.add_argument('--stop-on-failure', action='store_true')
    p.add_argument('--tests', nargs='+', default=[SUITE], metavar='PATH',
                   help=f'what each suite run runs (pytest paths; default {SUITE})')
    p.add_argument('--hog', action='store_true',
                   help='keep one core busy with a CPU hog during the suite runs')
    p.add_argument('--duration', type=float, default=3600.0, help='closed-loop run, s (0: none)')
    p.add_argument('--interval', type=float, default=5.0, help='RSS sampling period, s')
    p.add_argument('--warmup', type=float, default=60.0,
                   help='samples before this (s) are not fitted')
    p.add_argument('--flat-mb-per-hour', type=float, default=2.0)
    p.add_argument('--soil', default='paper_dense_sand')
    p.add_argument('--plant', default='pressure', choices=('paper', 'pressure'))
    p.add_argument('--actuation', default='pressure', choices=('force', 'pressure'))
    p.add_argument('--scenario', default='rough', choices=('constant', 'step', 'ramp', 'rough'),
                   help='wheel load (rough: the estimator and controller never settle)')
    p.add_argument('--result', default='soak', help='bench/results/<RESULT>.json')
    p.add_argument('--domain', type=int, default=int(os.environ.get('SOAK_DOMAIN_ID', '95')),
                   help='ROS_DOMAIN_ID of the closed-loop run')
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    if args.duration and args.warmup >= args.duration:
        args.warmup = args.duration / 4.0
    log_dir = os.path.join(REPO, 'build', 'soak', time.strftime('%Y%m%dT%H%M%S'))
    os.makedirs(log_dir, exist_ok=True)
    print(f'soak: logs in {log_dir}', flush=True)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda number, _frame: stop.append(signal.Signals(number).name))
    commit = git_commit()

    def partial(rows):
        write_result(args.result, [], suite=rows, args=vars(args), commit=commit,
                     complete=False)
    hog = subprocess.Popen([sys.executable, '-c', 'while True: pass']) \
        if args.hog and args.runs > 0 else None
    try:
        suite = run_suite(args.runs, args.stop_on_failure, log_dir, stop, partial,
                          args.tests) if args.runs > 0 else []
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()
    failures = sum(1 for r in suite if r['exit_code'] != 0)
    loop_rows, samples, dead = ([], {}, [])
    if args.duration > 0 and not stop:
        loop_rows, samples, dead = run_loop(args, log_dir, stop)
    if suite:
        print(f'\nintegration suite: {len(suite) - failures}/{len(suite)} runs passed, '
              f'wall {sum(r["wall_s"] for r in suite):.0f} s')
    if loop_rows:
        print()
        print(table(loop_rows, [('node', 'node'), ('samples', 'samples'),
                                ('rss_start_mb', 'RSS start MB'), ('rss_end_mb', 'RSS end MB'),
                                ('rss_max_mb', 'RSS max MB'), ('slope_mb_per_h', 'slope MB/h'),
                                ('slope_se_mb_per_h', '+-'), ('flat', 'flat')],
                    title=f'closed loop {args.duration:.0f} s ({args.plant} plant, '
                          f'{args.actuation} actuation, {args.scenario} load), RSS every '
                          f'{args.interval:g} s, fitted after {args.warmup:g} s; flat: '
                          f'|slope| <= {args.flat_mb_per_hour:g} MB/h'))
    flat = all(r['flat'] for r in loop_rows)
    ok = failures == 0 and not dead and flat and not stop
    path = write_result(args.result, loop_rows, suite=suite, dead=dead, args=vars(args),
                        samples={n: s for n, s in samples.items()}, ok=ok,
                        machine_at_end=machine_info(), commit=commit,
                        complete=not stop, stopped_by=stop[0] if stop else None)
    print(f'\nsoak: {"PASS" if ok else "FAIL"} (results in {os.path.relpath(path, REPO)})')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
