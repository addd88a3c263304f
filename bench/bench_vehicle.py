"""Decision time of the vehicle planner (issue 18); writes bench/results/vehicle.json.

    python bench/bench_vehicle.py [--quick]

One decision is ``core.vehicle_planner.VehiclePlanner.decide`` for the whole vehicle: every
CTIS channel's admissible interval, its optimum on its wheels' soils and loads, the preview
of the next soil change in the front axle's SoilMap (a second optimum), the compressor
budget and the speed advisory. Timed one call at a time (``perf_counter``) on seeded cases
(passable library soils per axle, payload 0-20 kN, acceleration -2..1.5 m/s^2, speed 0-60
km/h, pressures 120-600 kPa, a soil change just ahead of the rear axles), for the FEDA 4x4
(2 channels) and the 6x6 example (6 channels). ``cold``: the optimum cache off (every
channel optimises); ``warm``: the cache on and the same case decided twice (the route's
steady stretches). The figure is the time per channel (decision time / channels) against
the 1 ms target (median wall time; the CPU time of the process, ``process_time``, is
printed next to it); the machine is shared, so the wall times include preemption.
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import machine_info, REPO, table, write_result  # noqa: E402

import numpy as np  # noqa: E402

from tyre_soil_ros.core.mobility import MobilityModel  # noqa: E402
from tyre_soil_ros.core.profiles import load_profiles  # noqa: E402
from tyre_soil_ros.core.vehicle import load_vehicle  # noqa: E402
from tyre_soil_ros.core.vehicle_planner import (PlannerConfig, SoilMap,  # noqa: E402
                                                VehiclePlanner)
from tyre_soil_ros.tools.mobility_figures import passable_soils  # noqa: E402

TARGET_MS = 1.0
COLUMNS = [('figure', 'figure'), ('value', 'value'), ('unit', 'unit'), ('p99_ms', 'p99 ms'),
           ('cpu_ms', 'CPU ms'), ('vehicle_ms', 'vehicle ms'), ('target', 'target'),
           ('met', 'met')]


def cases(vehicle, soils, count, seed=0):
    """(speed m/s, pressures, soils, loads, distance, map) drawn from a seeded generator."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        v = vehicle.with_payload(float(rng.uniform(0.0, 20e3)))
        loads = v.wheel_loads(float(rng.uniform(-2.0, 1.5)))
        here, ahead = (soils[i] for i in rng.choice(len(soils), 2, replace=False))
        per_wheel = {w: ahead if v.offset_m(w) == 0.0 else here for w in v.wheels}
        pressures = {w: float(rng.uniform(120.0, 600.0)) for w in v.wheels}
        distance = 100.0 + vehicle.wheelbase_m
        m = SoilMap()
        m.record(0.0, here)
        m.record(100.5, ahead)
        m.record(distance, ahead)
        out.append((float(rng.uniform(0.5, 60.0 / 3.6)), pressures, per_wheel, loads,
                    distance, m))
    return out


def time_decisions(vehicle, decisions, cache):
    """Per-decision wall and CPU times (process time), ms (warm-up first)."""
    planner = VehiclePlanner(vehicle, MobilityModel(),
                             PlannerConfig(cache_size=256 if cache else 0))
    for case in decisions[:10]:
        planner.decide(*case[:4], case[4], case[5], 800.0)
    times = np.empty(len(decisions))
    cpu = np.empty(len(decisions))
    for i, (speed, pressures, soils, loads, distance, m) in enumerate(decisions):
        if cache:
            planner.decide(speed, pressures, soils, loads, distance, m, 800.0)
        start, start_cpu = time.perf_counter(), time.process_time()
        planner.decide(speed, pressures, soils, loads, distance, m, 800.0)
        cpu[i] = time.process_time() - start_cpu
        times[i] = time.perf_counter() - start
    return 1e3 * times, 1e3 * cpu


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='fewer decisions (smoke check)')
    args = parser.parse_args(argv)
    count = 200 if args.quick else 2000
    library = load_profiles()
    soils = list(passable_soils(library, MobilityModel(), 16_929.0).values())
    rows = []
    for name in ('feda_4x4', 'feda_6x6'):
        vehicle = load_vehicle(os.path.join(REPO, 'config', 'vehicles', f'{name}.yaml'))
        channels = len(vehicle.pressure_groups())
        decisions = cases(vehicle, soils, count, seed=18)
        for cache in (False, True):
            ms, cpu = time_decisions(vehicle, decisions, cache)
            per = ms / channels
            median = float(np.median(per))
            rows.append({'figure': f'{name} decision per channel, {"warm" if cache else "cold"}'
                                   f' ({channels} channels, median of {count})',
                         'value': median, 'unit': 'ms', 'p99_ms': float(np.percentile(per, 99)),
                         'cpu_ms': float(np.median(cpu / channels)),
                         'vehicle_ms': float(np.median(ms)), 'target': f'< {TARGET_MS:g}',
                         'met': median < TARGET_MS})
    info = machine_info()
    print(table(rows, COLUMNS, title=f'Vehicle planner decision time ({info["cpus"]} CPUs, '
                                     f'{info["cpu_model"]}, load '
                                     f'{info["load_average_1_5_15"]})'))
    path = write_result('vehicle', rows, columns=COLUMNS)
    print(f'wrote {path}')


if __name__ == '__main__':
    main()
