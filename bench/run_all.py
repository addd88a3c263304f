"""Run every benchmark in bench/ and print one combined table (``make bench``, issue 7).

    python bench/run_all.py [--quick] [--only model,quality,...] [--markdown FILE]

Runs, each as its own process with this source tree first on PYTHONPATH: bench_model.py
(offline model speed), bench_mobility.py (time per mobility-optimal pressure decision),
bench_vehicle.py (time per vehicle-planner decision, per CTIS channel),
bench_estimator.py (the estimator's accuracy and cost, if present; owned by the estimator),
bench_quality.py (closed loop vs passive), bench_ros_loop.py (the ROS
loop: rate, jitter, latency, CPU, memory, executors) and bench_startup.py (node start-up
CPU) and bench_vehicle_ros.py (the 4x4 and 6x6 vehicle: CPU and memory per process
layout). Each writes bench/results/<name>.json (with the machine's CPU count/model and the
versions used) and its own detailed table, kept in bench/results/<name>.txt. Benchmarks
report; they do not pass or fail on time.
"""

import argparse
import math
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import (BENCH_DIR, machine_info, markdown_table, read_result, REPO,  # noqa: E402
                    RESULTS_DIR, table)

#: (result name, script, extra arguments); run in this order.
BENCHES = [
    ('model', 'bench_model.py', []),
    ('mobility', 'bench_mobility.py', []),
    ('vehicle', 'bench_vehicle.py', []),
    ('estimator', 'bench_estimator.py', []),
    ('quality', 'bench_quality.py', []),
    ('ros_loop', 'bench_ros_loop.py', []),
    ('startup', 'bench_startup.py', []),
    ('vehicle_ros', 'bench_vehicle_ros.py', []),
]

COLUMNS = [('section', 'bench'), ('figure', 'figure'), ('value', 'value'), ('unit', 'unit'),
           ('target', 'target'), ('met', 'met'), ('detail', 'detail')]


def run_bench(name, script, extra, quick):
    path = os.path.join(BENCH_DIR, script)
    if not os.path.isfile(path):
        return None, f'{script} not present'
    env = dict(os.environ)
    env['PYTHONPATH'] = REPO + (os.pathsep + env['PYTHONPATH'] if env.get('PYTHONPATH')
                                else '')
    env.setdefault('ROS_LOG_DIR', os.path.join(REPO, 'build', 'ros_log'))
    cmd = [sys.executable, path, *extra] + (['--quick'] if quick else [])
    start = time.monotonic()
    proc = subprocess.run(cmd, env=env, cwd=REPO, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, timeout=900)
    os.makedirs(RESULTS_DIR, exist_ok=True)
    with open(os.path.join(RESULTS_DIR, f'{name}.txt'), 'w', encoding='utf-8') as stream:
        stream.write(proc.stdout)
    seconds = time.monotonic() - start
    if proc.returncode != 0:
        tail = proc.stdout.strip().splitlines()[-3:]
        return seconds, f'exit {proc.returncode}: ' + ' | '.join(tail)
    return seconds, None


def _num(value):
    return None if value is None else float(value)


def model_rows(data):
    rows = []
    for r in data['rows']:
        detail = None
        if 'fraction_of_limit' in r and r.get('fraction_of_limit') is not None:
            detail = f'{100 * r["fraction_of_limit"]:.0f} % of the kernel alone'
            if r.get('rejected'):
                grid = r['grid']
                detail += (f'; grid {grid["soils"]} soils x {grid["pressures"]} pressures x '
                           f'{grid["loads"]} loads, {r["rejected"]} rejected by identify()')
        if 'us_per_step' in r:
            detail = f'{r["us_per_step"]:.1f} us/step'
        if 'expm_s' in r:
            detail = (f'batched expm {r["expm_s"]:.3f} s, cached rebuild '
                      f'{r["cached_rebuild_s"]:.3f} s')
        rows.append({'figure': r['figure'], 'value': r['value'], 'unit': r['unit'],
                     'target': r.get('target'), 'met': r.get('met'), 'detail': detail})
    return rows


def mobility_rows(data):
    return [{'figure': r['figure'], 'value': r['value'], 'unit': r['unit'],
             'target': r.get('target'), 'met': r.get('met'),
             'detail': f'p99 {r["p99_ms"]:.3f} ms'} for r in data['rows']]


def vehicle_rows(data):
    return [{'figure': r['figure'], 'value': r['value'], 'unit': r['unit'],
             'target': r.get('target'), 'met': r.get('met'),
             'detail': f'p99 {r["p99_ms"]:.3f} ms; CPU {r["cpu_ms"]:.3f} ms; whole vehicle '
                       f'{r["vehicle_ms"]:.3f} ms'} for r in data['rows']]


def estimator_rows(data):
    rows = []
    for s in data.get('scenarios', []):
        label = ' -> '.join(s['soils'])
        if s.get('change_time_s') is not None:
            label += f' @ {s["change_time_s"]:g} s ({s["sensor_rate_hz"]:g} Hz)'
        ratio = s['sinkage_rmse_m'] / s['raw_sinkage_rmse_m']
        kerr = s.get('stiffness_error')
        t5 = s.get('time_to_5pct_s')
        t5 = None if t5 is None else float(t5)
        parts = [f'raw {1e3 * s["raw_sinkage_rmse_m"]:.2f} mm (ratio {ratio:.2f})',
                 'K n/i' if kerr is None else f'K {100 * kerr:+.1f} %',
                 f'NEES in 95 %: {100 * s["nees_inside_95"]:.0f} %']
        if t5 is not None and s.get('change_time_s') is not None:
            parts.append('t5% never' if math.isinf(t5) else f't5% {t5:.2f} s')
        rows.append({'figure': f'sinkage RMSE, {label}', 'value': 1e3 * s['sinkage_rmse_m'],
                     'unit': 'mm', 'target': '<= raw/2', 'met': ratio <= 0.5,
                     'detail': ', '.join(parts)})
    us = data.get('us_per_step')
    if us:
        rows.append({'figure': 'filter cost, predict + 2 updates', 'value': us['mean'],
                     'unit': 'us/step', 'detail': f'p50 {us["p50"]:.0f}, p99 {us["p99"]:.0f} us '
                                                  f'over {us["steps"]} steps'})
        rows.append({'figure': 'highest sustained measurement rate (filter alone, 1 core)',
                     'value': 1e6 / us['mean'], 'unit': 'Hz',
                     'detail': f'1 / mean cost; 1 / p99 = {1e6 / us["p99"]:.0f} Hz'})
    return rows


def quality_rows(data):
    rows = []
    for r in data['rows']:
        rows.append({'figure': f'{r["soil"]}, {r["plant"]} plant / {r["actuation"]}',
                     'value': r['steady_reduction_pct'], 'unit': '% steady',
                     'detail': (f'peak {r["peak_reduction_pct"]:+.1f} %; passive '
                                f'{r["passive_final_mm"]:.1f} -> active '
                                f'{r["active_final_mm"]:.1f} mm, '
                                f'{r["final_pressure_kpa"]:.0f} kPa'
                                + (', DIVERGED' if r['diverged'] else ''))})
    for s in data.get('skipped', []):
        rows.append({'figure': f'{s["profile"]}: skipped', 'value': None, 'unit': None,
                     'detail': s.get('reason')
                     or f'Bekker sinkage {s["bekker_sinkage_m"]:.3g} m >= tyre radius'})
    return rows


def ros_rows(data):
    rows = []
    for r in data['rows']:
        name = r['figure']
        if 'error' in r and 'e2e_p99_ms' not in r:
            rows.append({'figure': name, 'value': None, 'detail': 'ERROR ' + r['error']})
            continue
        rows.append({'figure': f'{name}: simulator step rate', 'value': r.get('step_rate_hz'),
                     'unit': 'steps/s', 'target': '1000',
                     'met': r.get('step_rate_hz') is not None and r['step_rate_hz'] >= 990.0,
                     'detail': f'overruns {r.get("overruns")}; wheel period p50 '
                               f'{r.get("period_p50_ms", math.nan):.2f} / p99 '
                               f'{r.get("period_p99_ms", math.nan):.2f} ms (stamps '
                               f'{r.get("stamp_period_ms", math.nan):g} ms)'})
        few = r.get('answered_fraction', 0) < 0.05
        warn = ('TOO FEW ANSWERED COMMANDS (controller in its safe state: '
                f'{r.get("unmatched_command_rate_hz", 0):.0f} Hz of commands answering no '
                'measurement); ') if few else ''
        rows.append({'figure': f'{name}: end-to-end p99', 'value': _num(r.get('e2e_p99_ms')),
                     'unit': 'ms', 'target': '< 3',
                     'met': None if few else (r.get('e2e_p99_ms') is not None
                                              and r['e2e_p99_ms'] < 3.0),
                     'detail': warn + f'p50 {r.get("e2e_p50_ms", math.nan):.2f} ms; sensor age '
                               f'p50 {r.get("sensor_age_p50_ms", math.nan):.2f} ms; est p99 '
                               f'{r.get("est_p99_ms", math.nan):.2f}, est+ctl p99 '
                               f'{r.get("loop_p99_ms", math.nan):.2f} ms; of '
                               f'{r.get("wheel_rate_hz", 0):.0f} Hz measurements '
                               f'{100 * (r.get("estimated_fraction") or 0):.0f} % estimated '
                               f'({100 * (r.get("estimate_valid_fraction") or 0):.0f} % '
                               f'valid), {100 * r.get("answered_fraction", 0):.0f} % '
                               'answered'})
        rows.append({'figure': f'{name}: estimates delivered',
                     'value': r.get('estimate_rate_hz'), 'unit': 'Hz',
                     'detail': f'{100 * (r.get("estimated_fraction") or 0):.0f} % of '
                               f'{r.get("wheel_rate_hz", 0):.0f} Hz measurements seen by the '
                               f'peer; {100 * (r.get("estimate_valid_fraction") or 0):.0f} % '
                               'flagged valid'})
        rows.append({'figure': f'{name}: CPU, three nodes', 'value': r['cpu_nodes'],
                     'unit': 'cores', 'target': '< 1', 'met': r['cpu_nodes'] < 1.0,
                     'detail': f'sim {r["cpu_simulator"]:.2f}, est {r["cpu_estimator"]:.2f}, '
                               f'ctl {r["cpu_controller"]:.2f}; peer {r["cpu_peer"]:.2f}'})
        rows.append({'figure': f'{name}: max resident memory', 'value': r['rss_max_mb'],
                     'unit': 'MB', 'target': '< 150', 'met': r['rss_max_mb'] < 150.0,
                     'detail': ', '.join(f'{n[:3]} {r[f"rss_{n}_mb"]:.0f}'
                                         for n in ('simulator', 'estimator', 'controller'))})
    for r in data.get('pingpong', []):
        if 'error' in r:
            rows.append({'figure': r['figure'], 'value': None, 'detail': 'ERROR ' + r['error']})
            continue
        rows.append({'figure': f'{r["figure"]}: round trip p99', 'value': r['rtt_p99_us'],
                     'unit': 'us', 'detail': f'p50 {r["rtt_p50_us"]:.0f} us; timer '
                                             f'{r["timer_rate_hz"]:.0f} Hz; lost '
                                             f'{100 * r["lost_fraction"]:.1f} %; CPU ping '
                                             f'{r["ping_cpu_fraction"]:.2f} + pong '
                                             f'{r["cpu_pong"]:.2f}'})
    return rows


def startup_rows(data):
    return [{'figure': r['figure'], 'value': r['value'], 'unit': r['unit'],
             'detail': f'imports {r["import_cpu_s"]:.2f} s + construction '
                       f'{r["construct_cpu_s"]:.2f} s CPU; wall {r["wall_s"]:.2f} s'}
            for r in data['rows']]


def vehicle_ros_rows(data):
    rows = []
    for r in data['rows']:
        if 'error' in r:
            rows.append({'figure': r['figure'], 'value': None, 'detail': 'ERROR ' + r['error']})
            continue
        four = r['figure'].startswith('4x4')
        # The figure against the target: the CPU the loop takes in real time (the measured
        # CPU scaled to 1000 steps/s: on a busy machine a starved simulator steps slower).
        value = r.get('cpu_real_time') or r['cpu_total']
        rows.append({'figure': f'{r["figure"]}: CPU in real time, {r["processes"]} processes',
                     'value': value, 'unit': 'cores', 'target': '< 1.5' if four else None,
                     'met': (value < 1.5) if four else None,
                     'detail': f'measured {r["cpu_total"]:.2f} cores at '
                               f'{r.get("step_rate_min_hz") or math.nan:.0f} steps/s; RSS '
                               f'{r["rss_total_mb"]:.0f} MB; load {r["load_average_1"]:.1f}'})
    return rows


SECTIONS = {'model': model_rows, 'mobility': mobility_rows, 'vehicle': vehicle_rows,
            'estimator': estimator_rows,
            'quality': quality_rows, 'ros_loop': ros_rows, 'startup': startup_rows,
            'vehicle_ros': vehicle_ros_rows}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='short runs (smoke check)')
    parser.add_argument('--only', default=None, help='comma-separated result names')
    parser.add_argument('--no-run', action='store_true',
                        help='only print the table from the existing results')
    parser.add_argument('--markdown', default=None, help='also write the table as Markdown')
    args = parser.parse_args(argv)
    only = set(args.only.split(',')) if args.only else None
    notes, rows = [], []
    for name, script, extra in BENCHES:
        if only and name not in only:
            continue
        if not args.no_run:
            print(f'running {script} ...', flush=True)
            seconds, error = run_bench(name, script, extra, args.quick)
            if error:
                notes.append(f'{script}: {error}')
            if seconds is not None:
                notes.append(f'{script}: {seconds:.0f} s wall, details in '
                             f'bench/results/{name}.txt')
        try:
            data = read_result(name)
        except (OSError, ValueError):
            continue
        for row in SECTIONS[name](data):
            rows.append({'section': name, **row})
    info = machine_info()
    if args.no_run:
        title = ('tyre_soil_ros benchmarks - the stored results (bench/results/<name>.json, '
                 'each with the machine, load and time of its own run); printed '
                 f'{info["time_utc"]}')
    else:
        title = (f'tyre_soil_ros benchmarks - {info["cpus"]} CPUs, {info["cpu_model"]}, load '
                 f'average {", ".join(f"{v:.1f}" for v in info["load_average_1_5_15"] or [])}; '
                 f'Python {info["python"]}, numpy {info["numpy"]}, scipy {info["scipy"]}, '
                 f'rclpy {info["rclpy"]}; {info["time_utc"]}')
    print()
    print(table(rows, COLUMNS, title=title))
    for note in notes:
        print(f'  {note}')
    if args.markdown:
        with open(args.markdown, 'w', encoding='utf-8') as stream:
            stream.write(title + '\n\n' + markdown_table(rows, COLUMNS) + '\n')


if __name__ == '__main__':
    main()
