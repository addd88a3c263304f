"""The vehicle in the main job: the 4x4 on the demo route, offline and over DDS.

    python -m tyre_soil_ros.tools.vehicle_demo --out build/demo        # (make demo calls it)

Two parts, written to ``OUT/vehicle/``:

1. **The whole route, offline** (``core.vehicle_sim.compare``: quasi-static wheels, perfect
   soil estimates, the shared compressor): energy per km passive, adaptive and adaptive
   with preview, and the preview gain on the rear axle (doc/vehicle.md).
2. **A stretch of it over DDS**: ``bringup --vehicle`` (the vehicle simulator with every
   wheel's dynamic plant, one estimator per wheel, the vehicle planner) in simulated time
   from ``--start`` to ``--end`` of route time (default: braking on the road at 30 s, onto
   the loose sand at 400 m, until 80 s), recorded to a rosbag2 (``vehicle_bag``, MCAP).
   From the bag: per-axle pressure, sinkage (ground truth), motion resistance (the mobility
   model at each wheel's true pressure, load and soil) and the compressor's reserve
   against the first axle's distance (``vehicle.png``), and the energy per km of that
   stretch, adaptive against passive over DDS (the same stretch with ``bringup --vehicle
   --actuation none``: no planner, the tyres at their passive pressures; dashed in the
   plot) and against the offline drives over the same stretch.

3. With ``--preview-gain``: the crawl (``CRAWL_ROUTE``, 2 km/h from dense onto loose sand)
   over DDS with and without preview: the rear axle's mean resistance and sinkage over its
   first 10 m on the loose sand (the preview gain with the real estimators).

Figures are printed and written to ``vehicle_summary.json``. ``--road`` drives only the
road (route time 0-30 s, firm ground) over DDS and prints what the estimators and the
planner do there.
"""

import argparse
import json
import os
import time

import numpy as np

NS = 1_000_000_000
#: The DDS stretch (route time, s): at 30 s the vehicle brakes from 50 km/h on the road
#: (320 m), the front axle reaches the loose sand at 42.2 s (400 m), the rear 1.2 s later;
#: at 80 s the vehicle is 505 m along, deflating in the loose sand (2 kPa/s at most).
START_S, END_S = 30.0, 80.0


def _topics():
    from rclpy.qos import HistoryPolicy, QoSProfile
    from .. import interfaces as itf
    topics = [itf.VEHICLE_DISTANCE, itf.VEHICLE_SPEED, itf.VEHICLE_RESERVE,
              itf.VEHICLE_WHEEL_STATES, itf.VEHICLE_SETPOINTS, itf.VEHICLE_SPEED_ADVISORY]
    for wheel in ('fl', 'fr', 'rl', 'rr'):
        for topic in (itf.TRUTH_SINKAGE, itf.ESTIMATE_SINKAGE, itf.PRESSURE_COMMAND,
                      itf.ESTIMATE_BEKKER_K, itf.ESTIMATE_BEKKER_N):
            topics.append(itf.wheel_topic(f'/wheel_{wheel}', topic))
    return [itf.Topic(t.name, t.type, QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL,
                                                 reliability=t.qos.reliability))
            for t in topics]


def run_ros(out_dir, domain_id, start_s=START_S, end_s=END_S, progress=print,
            route='demo_route', preview=True, bag='vehicle_bag', passive=False):
    """``bringup --vehicle`` over [start_s, end_s] of route time, recorded (to ``bag`` in
    ``out_dir``, if given); the recorder. ``passive``: no planner (``--actuation none``)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter
    from ..bringup import Loop, vehicle_commands
    from ..recorder import Recorder
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    commands = vehicle_commands('feda_4x4', route, sim_time=True, route_start_s=start_s,
                                preview=preview, passive=passive)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    recorder = Recorder(_topics(), name='vehicle_recorder', context=context,
                        parameter_overrides=[Parameter('use_sim_time', value=True)])
    executor = EventsExecutor(context=context)
    executor.add_node(recorder)
    loop = Loop(commands, env=env, log_dir=os.path.join(out_dir, f'logs_{bag or "run"}'))
    duration = end_s - start_s
    try:
        loop.start()
        begin = last = time.monotonic()
        sim = 0.0
        while sim < duration:
            executor.spin_once(timeout_sec=0.05)
            sim = recorder.get_clock().now().nanoseconds * 1e-9
            now = time.monotonic()
            if loop.failed():
                raise RuntimeError(f'{loop.failed()} exited; see {loop.log_dir}')
            if now - begin > 4 * duration + 60:
                raise RuntimeError(f'the vehicle did not reach {duration:g} s of simulated '
                                   f'time in {now - begin:.0f} s (at {sim:.1f} s)')
            if now - last > 10.0:
                last = now
                progress(f'  [vehicle] route time {start_s + sim:5.1f} / {end_s:g} s')
    finally:
        loop.stop()
        executor.shutdown()
    if bag:
        recorder.write_mcap(os.path.join(out_dir, bag))
    recorder.destroy_node()
    rclpy.try_shutdown(context=context)
    return recorder


def _t(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def analyse(recorder, vehicle, route, library, start_s):
    """Per-axle series against the first axle's distance, and the stretch's energy."""
    from ..core.mobility import MobilityModel
    model = MobilityModel()
    dist = [m for _, m in recorder.decoded('vehicle/distance')]
    states = [m for _, m in recorder.decoded('vehicle/wheel_states')]
    reserve = [m for _, m in recorder.decoded('vehicle/compressor/reserve')]
    t_d = np.array([_t(m) for m in dist])
    d = np.array([m.vector.x for m in dist])
    speeds = [m for _, m in recorder.decoded('vehicle/speed')]
    speed = np.interp(t_d, [_t(m) for m in speeds], [m.twist.linear.x for m in speeds])
    out = {'distance_m': d.tolist(), 'reserve_kpa': np.interp(
        t_d, [_t(m) for m in reserve], [m.fluid_pressure / 1e3 for m in reserve]).tolist(),
        'axles': {}}
    names = list(states[0].name)
    t_s = np.array([_t(m) for m in states])
    work = np.zeros_like(d)                   # J, every axle's R v dt, cumulative below
    dt = np.diff(t_d, prepend=t_d[0])
    for axle in vehicle.axles:
        pressure = np.zeros_like(d)
        resistance = np.zeros_like(d)
        sinkage = np.zeros_like(d)
        for w in axle.wheels:
            i = names.index(w)
            p = np.interp(t_d, t_s, [m.position[i] / 1e3 for m in states])
            load = np.interp(t_d, t_s, [m.effort[i] for m in states])
            truth = [m for _, m in recorder.decoded(f'/wheel_{w}/ground_truth/sinkage')]
            z = np.interp(t_d, [_t(m) for m in truth], [m.vector.x for m in truth])
            soils = [route.soil_at(x - axle.position_m) for x in d]
            r = np.array([float(model.curve(library[s], f,
                                            pk)['total_resistance_N'][0])
                          for s, f, pk in zip(soils, load, p)])
            pressure += p / len(axle.wheels)
            sinkage += z / len(axle.wheels)
            resistance += r
        work += resistance * speed * dt
        out['axles'][axle.name] = {'pressure_kpa': pressure.tolist(),
                                   'sinkage_mm': (1e3 * sinkage).tolist(),
                                   'resistance_n': resistance.tolist()}
    out['work_j'] = np.cumsum(work).tolist()
    out['energy_kj_per_km'] = energy_kj_per_km(out, d[0], d[-1])
    out['route_time_s'] = [start_s + float(t) for t in t_d]
    return out


def energy_kj_per_km(series, from_m, to_m):
    """The energy per km of an analysed run between two first-axle distances."""
    d, work = np.asarray(series['distance_m']), np.asarray(series['work_j'])
    if to_m <= from_m:
        return float('nan')
    return float(np.interp(to_m, d, work) - np.interp(from_m, d, work)) / (to_m - from_m)


#: The crawl of the preview measurement over DDS: dense sand, loose sand from 20 m, 2 km/h
#: (the rear axle reaches the change 5.9 s after the front: longer than the estimator
#: takes to identify the new soil, doc/vehicle_nodes.md).
CRAWL_ROUTE = """\
name: crawl_route
description: dense sand, then loose sand from 20 m, at 2 km/h
segments:
  - {from_m: 0.0, to_m: 20.0, soil: paper_dense_sand}
  - {from_m: 20.0, to_m: 80.0, soil: paper_loose_sand}
speed_profile:
  - {distance_m: 0.0, speed_kmh: 0.0}
  - {distance_m: 1.0, speed_kmh: 2.0}
  - {distance_m: 80.0, speed_kmh: 2.0}
"""
CRAWL_CHANGE_M = 20.0
#: The rear axle's first metres on the new soil over which the gain is measured.
PREVIEW_WINDOW_M = 10.0


def preview_gain_dds(out_dir, domain_id, progress=print):
    """The crawl driven over DDS with and without preview: the rear axle's mean resistance
    and sinkage (ground truth) over its first PREVIEW_WINDOW_M metres on the loose sand."""
    from ..core.profiles import load_library
    from ..core.route import load_route
    from ..core.vehicle import load_vehicle
    path = os.path.join(out_dir, 'crawl_route.yaml')
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write(CRAWL_ROUTE)
    library = load_library()
    vehicle, route = load_vehicle(), load_route(path, library=library)
    rear = vehicle.axles[-1]
    start = route.time_at(CRAWL_CHANGE_M - 6.0)
    end = route.time_at(CRAWL_CHANGE_M + rear.position_m + PREVIEW_WINDOW_M)
    out = {}
    for preview in (True, False):
        progress(f'vehicle: the crawl over DDS, preview {"on" if preview else "off"} ...')
        recorder = run_ros(out_dir, domain_id, start, end, progress, path, preview, None)
        series = analyse(recorder, vehicle, route, library, start)
        x = np.asarray(series['distance_m']) - rear.position_m
        mask = (x >= CRAWL_CHANGE_M) & (x <= CRAWL_CHANGE_M + PREVIEW_WINDOW_M)
        axle = series['axles'][rear.name]
        out['preview' if preview else 'no_preview'] = {
            'rear_mean_resistance_n': float(np.mean(np.asarray(axle['resistance_n'])[mask])),
            'rear_mean_sinkage_mm': float(np.mean(np.asarray(axle['sinkage_mm'])[mask])),
            'rear_mean_pressure_kpa': float(np.mean(np.asarray(axle['pressure_kpa'])[mask])),
            'samples': int(mask.sum())}
    on, off = out['preview'], out['no_preview']
    out['gain_resistance_n'] = off['rear_mean_resistance_n'] - on['rear_mean_resistance_n']
    out['gain_sinkage_mm'] = off['rear_mean_sinkage_mm'] - on['rear_mean_sinkage_mm']
    out['window_m'] = PREVIEW_WINDOW_M
    progress(f'  rear axle over its first {PREVIEW_WINDOW_M:g} m of loose sand: resistance '
             f'{off["rear_mean_resistance_n"]:.0f} -> {on["rear_mean_resistance_n"]:.0f} N, '
             f'sinkage {off["rear_mean_sinkage_mm"]:.1f} -> {on["rear_mean_sinkage_mm"]:.1f} '
             'mm (preview off -> on)')
    return out


#: The road stretch of ``--road``: the demo route's first 30 s (standing start to 50 km/h,
#: 0-320 m of lean_clay_wes_22).
ROAD_S = (0.0, 30.0)


def road_stats(recorder, wheels=('fl', 'rl')):
    """Per wheel on the road: true and estimated sinkage (mm), the Bekker k messages and how
    many were valid, the last k, and the commanded pressures (kPa)."""
    out = {}
    for w in wheels:
        ns = f'/wheel_{w}'
        truth = np.array([m.vector.x for _, m in recorder.decoded(f'{ns}/ground_truth/sinkage')])
        est = np.array([m.vector.x for _, m in recorder.decoded(f'{ns}/estimate/sinkage')])
        k = [m for _, m in recorder.decoded(f'{ns}/estimate/bekker_k')]
        cmd = np.array([m.fluid_pressure / 1e3
                        for _, m in recorder.decoded(f'{ns}/command/tyre_pressure')])
        out[w] = {'truth_sinkage_mm_max': 1e3 * float(truth.max()),
                  'estimate_sinkage_mm_median': 1e3 * float(np.median(est)),
                  'estimate_sinkage_mm_p95_abs': 1e3 * float(np.percentile(abs(est), 95)),
                  'bekker_k_messages': len(k), 'bekker_k_valid': sum(m.vector.z > 0 for m in k),
                  'bekker_k_last': k[-1].vector.x if k else None,
                  'command_kpa_first_min_max_last': [float(cmd[0]), float(cmd.min()),
                                                     float(cmd.max()), float(cmd[-1])]}
    return out


def offline_stretch(runs, route_times, distance_m, mode='passive'):
    """An offline drive's energy per km over the same stretch (route times)."""
    r = runs[mode]
    mask = (r.time_s >= route_times[0]) & (r.time_s <= route_times[-1])
    dt = np.diff(r.time_s, prepend=r.time_s[0])
    energy = sum(float(np.sum((r.resistance_n[w] * r.speed_mps * dt)[mask]))
                 for w in r.resistance_n)
    km = (distance_m[-1] - distance_m[0]) / 1000.0
    return energy / 1e3 / km


def plot(series, path, passive=None):
    """Per-axle pressure, sinkage, resistance and the reserve against distance (and the
    passive run's, dashed)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    d = series['distance_m']
    for name, axle in series['axles'].items():
        axes[0].plot(d, axle['pressure_kpa'], label=name)
        axes[1].plot(d, axle['sinkage_mm'], label=name)
        axes[2].plot(d, axle['resistance_n'], label=name)
    for name, axle in (passive or {}).get('axles', {}).items():
        for ax, key in zip(axes, ('pressure_kpa', 'sinkage_mm', 'resistance_n')):
            ax.plot(passive['distance_m'], axle[key], '--', label=f'{name} passive')
    axes[3].plot(d, series['reserve_kpa'], color='k')
    for ax, label in zip(axes, ('pressure (kPa)', 'sinkage (mm)', 'resistance (N, axle)',
                                'air reserve (kPa)')):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend()
    axes[3].set_xlabel("first axle's route distance (m)")
    axes[0].set_title('4x4 over DDS on the demo route (bringup --vehicle)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_vehicle_demo(out_dir, domain_id=None, start_s=START_S, end_s=END_S, progress=print,
                     preview_gain=False):
    """Both parts (module docstring), and with ``preview_gain`` the crawl's preview gain
    over DDS (:func:`preview_gain_dds`); returns the summary dict."""
    from ..core.profiles import load_library
    from ..core.route import load_route
    from ..core.vehicle import load_vehicle
    from ..core.vehicle_sim import compare
    out = os.path.join(out_dir, 'vehicle')
    os.makedirs(out, exist_ok=True)
    library = load_library()
    vehicle, route = load_vehicle(), load_route(library=library)
    progress('vehicle: the demo route offline (passive, adaptive, preview) ...')
    figures, runs = compare(vehicle, route, library)
    m = figures['modes']
    progress(f'  energy per km: passive {m["passive"]["energy_kj_per_km"]:.0f}, adaptive '
             f'{m["adaptive"]["energy_kj_per_km"]:.0f}, adaptive + preview '
             f'{m["preview"]["energy_kj_per_km"]:.0f} kJ/km; preview gain on the rear axle '
             f'{figures["preview_gain"]["energy_kj"]:.1f} kJ '
             f'({100 * figures["preview_gain"]["energy_fraction"]:.1f} %)')
    domain = domain_id if domain_id is not None else int(os.environ.get('ROS_DOMAIN_ID', 0))
    progress(f'vehicle: route time {start_s:g}-{end_s:g} s over DDS (bringup --vehicle, '
             'simulated time) ...')
    recorder = run_ros(out, domain, start_s, end_s, progress)
    series = analyse(recorder, vehicle, route, library, start_s)
    progress('vehicle: the same stretch over DDS, passive (bringup --vehicle --actuation '
             'none) ...')
    passive = analyse(run_ros(out, domain, start_s, end_s, progress, bag=None, passive=True),
                      vehicle, route, library, start_s)
    offline = {mode: offline_stretch(runs, series['route_time_s'], series['distance_m'], mode)
               for mode in runs}
    plot(series, os.path.join(out, 'vehicle.png'), passive)
    # Both over the distances both recorded (the recorder's first message comes after its
    # discovery, at a slightly different distance in each run).
    span = (max(series['distance_m'][0], passive['distance_m'][0]),
            min(series['distance_m'][-1], passive['distance_m'][-1]))
    adaptive_e, passive_e = (energy_kj_per_km(run, *span) for run in (series, passive))
    summary = {'offline': figures,
               'dds': {'route_time_s': [start_s, end_s],
                       'distance_m': [series['distance_m'][0], series['distance_m'][-1]],
                       'energy_kj_per_km_adaptive': series['energy_kj_per_km'],
                       'dds_passive_vs_adaptive': {'distance_m': list(span),
                                                   'energy_kj_per_km_adaptive': adaptive_e,
                                                   'energy_kj_per_km_passive': passive_e},
                       'saving_fraction': 1.0 - adaptive_e / passive_e,
                       'energy_kj_per_km_offline_same_stretch': offline,
                       'bag': os.path.join(out, 'vehicle_bag'),
                       'plot': os.path.join(out, 'vehicle.png')}}
    if preview_gain:
        summary['dds_preview_gain'] = preview_gain_dds(out, domain, progress)
    with open(os.path.join(out, 'vehicle_summary.json'), 'w', encoding='utf-8') as stream:
        json.dump(summary, stream, indent=1)
    progress(f'  over DDS, {series["distance_m"][0]:.0f}-{series["distance_m"][-1]:.0f} m: '
             f'{series["energy_kj_per_km"]:.0f} kJ/km adaptive with preview; '
             f'{span[0]:.0f}-{span[1]:.0f} m: {adaptive_e:.0f} adaptive, {passive_e:.0f} '
             f'passive ({100 * (1 - adaptive_e / passive_e):.1f} % saved); offline over the '
             'same stretch: ' + ', '.join(f'{m} {e:.0f}' for m, e in offline.items())
             + f' kJ/km; plot {out}/vehicle.png, bag {out}/vehicle_bag')
    return summary


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--out', default='build/demo')
    parser.add_argument('--start', type=float, default=START_S, metavar='S')
    parser.add_argument('--end', type=float, default=END_S, metavar='S')
    parser.add_argument('--preview-gain', action='store_true',
                        help='also drive the crawl over DDS with and without preview')
    parser.add_argument('--road', action='store_true',
                        help='only the road stretch over DDS (route time 0-30 s): estimates '
                        'and commands on the firm road, printed as JSON')
    args = parser.parse_args(argv)
    if args.road:
        domain = int(os.environ.get('ROS_DOMAIN_ID', 0))
        print(json.dumps(road_stats(run_ros(args.out, domain, *ROAD_S, bag=None)), indent=1))
        return 0
    run_vehicle_demo(args.out, start_s=args.start, end_s=args.end,
                     preview_gain=args.preview_gain)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
