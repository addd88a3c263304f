"""The main job (``make demo``): one drive, three ways to set the tyre pressure.

1. The offline figures (``tyre-soil figures``) into ``OUT/figures``.
2. The loop on ROS topics (simulator, estimator and the commanding node as processes,
   ``bringup``) on the pressure plant, on the drive of ``tools/demo_analysis.py``: road at
   60 km/h, braking to 10 km/h onto loose sand, then the road again at 30 km/h. Run three
   times (``demo_analysis.RUNS``): passive (no commanding node, 276 kPa held), the paper's law
   (the PID controller, ``bringup --mode paper``) and the mobility-optimal planner
   (``bringup --mode optimal``), each recorded by an in-process recorder. The ground truth
   of every plant step is the simulator's truth log, ``OUT/truth_<run>.csv``
   (``demo_analysis`` says why not the recorded topics).
3. A summary table per segment of the drive: energy per km and steady motion resistance
   (``core.mobility``'s formulas on the truth), sinkage, tyre and ground pressure and the
   time each tyre spent outside the planner's limits, the planner against the paper's law;
   then the estimator's error against ground truth, the planner's binding constraints and
   the controller's loop latency. A plot (``OUT/closed_loop.png``), ``OUT/summary.json`` and
   one rosbag2 MCAP per run (``OUT/bag_passive``, ``OUT/bag_paper``, ``OUT/bag_optimal``)
   that ros2 bag, PlotJuggler and Foxglove open.
4. The vehicle (``tools/vehicle_demo.py``, doc/vehicle.md): the 4x4 on the demo route,
   offline (energy per km passive, adaptive, adaptive with preview) and a stretch of it over
   DDS (``bringup --vehicle``), with its plot and bag, and the preview gain over DDS, into
   ``OUT/vehicle``.
"""

from collections import Counter
import json
import os
import sys
import time

import numpy as np
from rclpy.qos import HistoryPolicy, QoSProfile

from . import interfaces as itf
from .bringup import Loop, loop_commands
from .core.params import TYRES
from .core.profiles import load_library
from .tools import demo_analysis as da
from .tools import figures
from .tools.vehicle_demo import run_vehicle_demo

RUNS = da.RUNS
RECORDED = (itf.TRUTH_STATE, itf.TRUTH_SINKAGE, itf.TRUTH_DEFLECTION, itf.TRUTH_STIFFNESS,
            itf.TRUTH_PRESSURE, itf.TRUTH_CONTACT, itf.WHEEL_SENSOR, itf.DEFLECTION_SENSOR,
            itf.LOAD_SENSOR, itf.PRESSURE_SENSOR, itf.SPEED_SENSOR, itf.ESTIMATE_SINKAGE,
            itf.ESTIMATE_DEFLECTION, itf.ESTIMATE_STIFFNESS, itf.ESTIMATE_STATE,
            itf.ESTIMATE_BEKKER_K, itf.ESTIMATE_BEKKER_N, itf.FORCE_COMMAND,
            itf.PRESSURE_COMMAND, itf.CONTROLLER_STATE, itf.PLANNER_PREDICTION,
            itf.PLANNER_MAX_SAFE_SPEED, itf.DIAGNOSTICS, itf.CLOCK)
#: The recorder keeps every sample it is sent: reader history keep-all (the interface's
#: reliability), so a recorder that falls behind for a moment loses nothing it received.
RECORDER_TOPICS = tuple(itf.Topic(t.name, t.type, QoSProfile(
    depth=1, history=HistoryPolicy.KEEP_ALL, reliability=t.qos.reliability,
    durability=t.qos.durability)) for t in RECORDED)
PRED = {name: i for i, name in enumerate(itf.PLANNER_PREDICTION_NAMES)}


def commands(label, out_dir):
    """The bringup commands of one run of :data:`RUNS`."""
    actuation, mode, seed = RUNS[label]
    sim = da.simulator_parameters(actuation, seed, truth_log(out_dir, label))
    # The controller never inflates above the nominal (road) pressure: on firm soil the
    # paper's error e = deflection - sinkage is positive and would inflate the tyre, which
    # raises the sinkage there (measured: 8.2 -> 13.5 mm on dense sand at 700 kPa).
    return loop_commands(da.ROAD_SOIL, 'pressure', actuation, 'step',
                         terrain=sim.pop('terrain_sequence'), sim_time=True, mode=mode,
                         extra={'controller': {'ctis_max_kpa': 276.0}, 'simulator': sim})


def run_loop(label, out_dir, duration_s, domain_id, progress=print):
    """Run one closed-loop experiment of :data:`RUNS`; return its recorder (every message
    received)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter

    from .recorder import Recorder

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    recorder = Recorder(RECORDER_TOPICS, context=context,
                        parameter_overrides=[Parameter('use_sim_time', value=True)])
    # The events executor: half the CPU of the SingleThreadedExecutor (node_main.py,
    # doc/benchmarks.md).
    executor = EventsExecutor(context=context)
    executor.add_node(recorder)
    loop = Loop(commands(label, out_dir), env=env,
                log_dir=os.path.join(out_dir, f'logs_{label}'))
    sim_time = 0.0
    try:
        loop.start()
        start = time.monotonic()
        last_report = start
        while sim_time < duration_s:
            executor.spin_once(timeout_sec=0.05)
            sim_time = recorder.get_clock().now().nanoseconds * 1e-9
            now = time.monotonic()
            if loop.failed():
                raise RuntimeError(f'node(s) {loop.failed()} exited; see '
                                   f'{loop.log_dir}')
            if now - start > 4 * duration_s + 60:
                raise RuntimeError(f'the loop did not reach t = {duration_s} s of simulated '
                                   f'time in {now - start:.0f} s (at {sim_time:.1f} s)')
            if now - last_report > 10.0:
                last_report = now
                progress(f'  [{label}] simulated {sim_time:5.1f} / {duration_s:.0f} s')
    finally:
        loop.stop()
        executor.shutdown()
    recorder.write_mcap(os.path.join(out_dir, f'bag_{label}'))
    recorder.destroy_node()
    rclpy.try_shutdown(context=context)
    return recorder


def _stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _values(recorder, spec, value):
    """(stamps s, values, wall arrival s) of one recorded topic."""
    items = recorder.decoded(spec[0])
    stamps = np.array([_stamp(m) for _, m in items])
    values = np.array([value(m) for _, m in items])
    return stamps, values, np.array([wall for wall, _ in items]) * 1e-9


def truth_log(out_dir, label):
    """The plant-rate truth log of one run (absolute: the simulator runs elsewhere)."""
    return os.path.abspath(os.path.join(out_dir, f'truth_{label}.csv'))


def _estimator_numbers(recorder, t_s, sink):
    """Estimator sinkage RMSE against truth and raw sensors, stiffness error per segment."""
    t_e, est, _ = _values(recorder, itf.ESTIMATE_SINKAGE, lambda m: m.vector.x)
    t_k, stiff, _ = _values(recorder, itf.ESTIMATE_STIFFNESS, lambda m: m.vector.x)
    t_kt, stiff_true, _ = _values(recorder, itf.TRUTH_STIFFNESS, lambda m: m.vector.x)
    t_w, zw, _ = _values(recorder, itf.WHEEL_SENSOR, lambda m: m.position[0])
    t_dm, dm, _ = _values(recorder, itf.DEFLECTION_SENSOR, lambda m: m.position[0])
    if not (t_e.size and t_s.size and t_kt.size):
        return {}
    sel = (t_e > da.LOAD_TIME_S + 1.0) & (t_e < t_s.max())
    err = est[sel] - np.interp(t_e[sel], t_s, sink)
    raw = np.interp(t_w, t_dm, dm) if t_dm.size else np.zeros_like(t_w)
    raw_sel = (t_w > da.LOAD_TIME_S + 1.0) & (t_w < t_s.max())
    raw_err = (zw[raw_sel] - raw[raw_sel]) - np.interp(t_w[raw_sel], t_s, sink)
    out = {'sinkage_rmse_mm': float(np.sqrt(np.mean(err ** 2)) * 1e3),
           'raw_sensor_sinkage_rmse_mm': float(np.sqrt(np.mean(raw_err ** 2)) * 1e3),
           'stiffness_error_pct': {}}
    for key, (_, _, b) in da.SEGMENTS.items():
        tail = (t_k >= b - da.TAIL_S) & (t_k < b)
        truth = np.interp(t_k[tail], t_kt, stiff_true)
        out['stiffness_error_pct'][key] = float(
            np.mean(np.abs(stiff[tail] - truth) / truth) * 100)
    return out


def _planner_numbers(recorder):
    """Per segment: the share of the planner's decisions per binding constraint, its mean
    target and the lowest speed advisory."""
    items = recorder.decoded(itf.PLANNER_PREDICTION[0])
    if not items:
        return {}
    t = np.array([_stamp(m) for _, m in items])
    binding = np.array([int(m.position[PRED['binding']]) for _, m in items])
    target = np.array([m.position[PRED['target']] for _, m in items]) * 1e-3
    safe = np.array([m.position[PRED['max_safe_speed']] for _, m in items]) * 3.6
    predicted = np.array([m.position[PRED['sinkage_predicted_current']] for _, m in items])
    out = {}
    for key, (_, a, b) in da.SEGMENTS.items():
        sel = (t >= a) & (t < b)
        counts = Counter(itf.PLANNER_CONSTRAINTS[i] for i in binding[sel])
        total = max(sum(counts.values()), 1)
        tail = (t >= b - da.TAIL_S) & (t < b)
        out[key] = {'binding_share': {k: v / total for k, v in counts.most_common()},
                    'steady_target_kpa': float(np.nanmean(target[tail])) if tail.any()
                    else None,
                    # the sinkage its soil estimate predicts at the measured pressure
                    'steady_predicted_sinkage_mm': float(np.nanmean(predicted[tail]) * 1e3)
                    if tail.any() else None,
                    'min_max_safe_speed_kmh': float(safe[sel].min()) if sel.any() else None}
    return out


def _latency(recorder):
    """The controller's loop latency: a command's stamp is the stamp of the measurement it
    answers; /clock messages map simulated time to the wall time of their arrival."""
    clock = recorder.decoded(itf.CLOCK[0])
    stamps, _, arrival = _values(recorder, itf.PRESSURE_COMMAND, lambda m: m.fluid_pressure)
    if not (clock and stamps.size):
        return None
    sim_c = np.array([m.clock.sec + m.clock.nanosec * 1e-9 for _, m in clock])
    wall_c = np.array([wall for wall, _ in clock]) * 1e-9
    latency = (arrival - np.interp(stamps, sim_c, wall_c)) * 1e3
    return {'p50': float(np.percentile(latency, 50)), 'p99': float(np.percentile(latency, 99)),
            'commands': int(latency.size)}


def analyse(label, recorder, log_path):
    """Numbers of one run: the truth log's coverage of the plant steps, the per-segment and
    whole-drive figures (demo_analysis.segment_numbers), the estimator against ground truth,
    the planner's constraints, the controller's latency."""
    t_s, sink, defl, press, flag = da.read_truth_log(log_path)
    out = {'recording_started_s': float(t_s.min()), 'truth_coverage': da.coverage(t_s),
           'airborne_samples': int(np.sum(flag < 0.5))}
    if t_s.min() > da.LOAD_TIME_S:
        print(f'warning: the recording started at t = {t_s.min():.1f} s, after the load step '
              f'at {da.LOAD_TIME_S:.1f} s: the first peaks are missing', file=sys.stderr)
    gaps = out['truth_coverage']['gaps']
    out['suspect_peaks'] = da.suspect_peaks(gaps)
    if gaps:
        print(f'warning: {out["truth_coverage"]["missing"]} plant steps of ground truth '
              f'missing in {len(gaps)} gaps between t = {gaps[0][0]:.3f} and '
              f'{gaps[-1][0]:.3f} s', file=sys.stderr)
    out.update(da.segment_numbers(t_s, sink, defl, press))
    out['estimator'] = _estimator_numbers(recorder, t_s, sink)
    if RUNS[label][1] == 'optimal' and RUNS[label][0] != 'none':
        out['planner'] = _planner_numbers(recorder)
    elif RUNS[label][0] != 'none':
        out['latency_ms'] = _latency(recorder)
    return out


def plot(runs, out_dir, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    model = da.planner_model()
    fig, axes = plt.subplots(6, 1, figsize=(9, 14), sharex=True)
    styles = {'passive': ('--', 'tab:gray'), 'paper': ('-', 'tab:blue'),
              'optimal': ('-', 'tab:red')}
    t_all = np.arange(0.0, da.DURATION_S, 0.01)
    axes[0].plot(t_all, da.speed_mps(t_all) * 3.6, 'k-', lw=1.2, label='speed (truth)')
    axes[1].plot(t_all, da.speed_minimum_kpa(t_all, model), 'k:', lw=1.0,
                 label='p_min(v) (planner speed table)')
    axes[1].axhline(model.deflection_limit_kpa(da.LOAD_N), color='k', ls='-.', lw=0.8,
                    label=f'max deflection {model.limits.max_deflection_m * 1e3:.1f} mm')
    axes[3].axhline(model.limits.max_deflection_m * 1e3, color='k', ls='-.', lw=0.8,
                    label='max deflection')
    for label, rec in runs.items():
        style, colour = styles[label]
        t, sink, defl, press, _ = da.read_truth_log(truth_log(out_dir, label))
        r = da.resistance(t, sink, defl, press, model)['resistance_n']
        step = 5                                        # plotted at 200 Hz
        name = da.TITLES[label]
        for ax, v in ((axes[1], press), (axes[2], sink * 1e3), (axes[3], defl * 1e3),
                      (axes[4], r)):
            ax.plot(t[::step], v[::step], style, color=colour, lw=1.0, label=f'{name} (truth)')
        t_k, stiff, _ = _values(rec, itf.TRUTH_STIFFNESS, lambda m: m.vector.x)
        axes[5].plot(t_k, stiff * 1e-3, style, color=colour, lw=1.0, label=f'{name} (truth)')
        t_e, v, _ = _values(rec, itf.ESTIMATE_STIFFNESS, lambda m: m.vector.x)
        axes[5].plot(t_e, v * 1e-3, ':', color=colour, label=f'{name} (estimate)')
    for ax, label in zip(axes, ('speed (km/h)', 'tyre pressure (kPa)', 'sinkage (mm)',
                                'tyre deflection (mm)', 'motion resistance R (N)',
                                'soil stiffness (kN/m)')):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        for (start, soil), (end, _) in zip(da.TERRAIN, da.TERRAIN[1:] + ((da.DURATION_S, ''),)):
            if soil == da.SAND_SOIL:
                ax.axvspan(start, end, color='khaki', alpha=0.3, lw=0)
        ax.legend(fontsize=7, loc='best')
    top = max(np.percentile(da.resistance(*da.read_truth_log(truth_log(out_dir, label))[:4],
                                          model)['resistance_n'], 99.5) for label in runs)
    axes[4].set_ylim(0.0, 1.2 * top)        # the climb out of the rut (up to 18 kN) is clipped
    axes[5].set_yscale('log')
    axes[0].set_title(f'One drive, three pressure policies: road ({da.ROAD_SOIL}), '
                      f'{da.SAND_SOIL} (shaded), road', fontsize=10)
    axes[-1].set_xlabel('simulated time (s)')
    axes[-1].set_xlim(0.0, da.DURATION_S)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def table(summary):
    """The printed summary: the comparison table, then per run the truth coverage, the
    estimator, the planner's constraints and the controller's latency."""
    lines = [da.table(summary['comparison'])]
    for label in RUNS:
        run = summary['runs'][label]
        est = run.get('estimator', {})
        cov = run['truth_coverage']
        line = (f'{label}: truth {cov["samples"]} samples at {da.TRUTH_RATE_HZ:.0f} Hz, '
                f'{cov["missing"]} plant steps missing')
        if run['suspect_peaks']:
            line += f' (peaks after {", ".join(run["suspect_peaks"])} suspect)'
        if est:
            errors = ', '.join(f'{k} {v:.1f} %' for k, v in est['stiffness_error_pct'].items())
            line += (f'; estimator sinkage RMSE {est["sinkage_rmse_mm"]:.2f} mm (raw sensors '
                     f'{est["raw_sensor_sinkage_rmse_mm"]:.2f} mm), stiffness error {errors}')
        lat = run.get('latency_ms')
        if lat:
            line += (f'; loop latency p50 {lat["p50"]:.2f} ms, p99 {lat["p99"]:.2f} ms over '
                     f'{lat["commands"]} commands')
        for key, numbers in run.get('planner', {}).items():
            shares = ', '.join(f'{k} {v:.0%}' for k, v in numbers['binding_share'].items())
            truth = run['segments'][key]['steady_sinkage_mm']
            line += (f'\n  planner, {da.SEGMENTS[key][0]}: binding {shares}; at the end target '
                     f'{numbers["steady_target_kpa"]:.1f} kPa, predicted sinkage '
                     f'{numbers["steady_predicted_sinkage_mm"]:.1f} mm (truth {truth:.1f} mm)')
        lines.append(line)
    return '\n'.join(lines)


def run(args):
    """Entry point of ``tyre-soil demo``."""
    out = args.out
    os.makedirs(out, exist_ok=True)
    steps = len(RUNS) + 2
    print(f'1/{steps} offline figures (paper reproduction) ...', flush=True)
    figures.write_everything(os.path.join(out, 'figures'), load_library(args.profiles),
                             TYRES[args.tyre])
    domain = int(os.environ.get('ROS_DOMAIN_ID', '37'))
    runs, numbers = {}, {}
    for i, label in enumerate(RUNS):
        print(f'{2 + i}/{steps} closed loop, {da.TITLES[label]}: {da.DURATION_S:.0f} s of '
              f'simulated time, {da.ROAD_SOIL} -> {da.SAND_SOIL} at {da.TERRAIN[0][0]:g} s '
              f'-> {da.TERRAIN[1][1]} at {da.TERRAIN[1][0]:g} s ...', flush=True)
        runs[label] = run_loop(label, out, da.DURATION_S, domain)
        numbers[label] = analyse(label, runs[label], truth_log(out, label))
    summary = {'truth_rate_hz': da.TRUTH_RATE_HZ, 'runs': numbers,
               'drive': {'speed_points_kmh': da.SPEED_POINTS, 'terrain': da.TERRAIN,
                         'segments': da.SEGMENTS, 'duration_s': da.DURATION_S},
               'comparison': da.compare(numbers)}
    plot(runs, out, os.path.join(out, 'closed_loop.png'))
    with open(os.path.join(out, 'summary.json'), 'w', encoding='utf-8') as stream:
        json.dump(summary, stream, indent=2)
    print(table(summary))
    bags = ', '.join(f'{out}/bag_{label}' for label in RUNS)
    logs = ', '.join(f'{out}/truth_{label}.csv' for label in RUNS)
    print(f'\nwrote {out}/closed_loop.png, {out}/summary.json, {bags} (rosbag2 MCAP), {logs} '
          f'(plant-rate truth), {out}/figures/')
    # The vehicle: the 4x4 on the demo route, offline and over DDS, and the preview gain
    # (tools/vehicle_demo.py, doc/vehicle.md), into OUT/vehicle.
    print(f'{steps}/{steps} the vehicle on its route ...', flush=True)
    run_vehicle_demo(out, domain_id=domain, preview_gain=True,
                     progress=lambda text: print(text, flush=True))
    return 0
