"""Offline model speed (issue 7, part 1); prints a table, writes bench/results/model.json.

    python bench/bench_model.py [--quick]

Figures:

* one wheel at a 1 ms step: simulated seconds per wall-clock second of
  ``core.plant.Plant.step`` in a Python loop and of ``core.simulation.simulate`` (which also
  records 14 columns per step), for the ``paper`` plant and the ``pressure`` plant (step load
  0 -> 16 929 N at t = 0 on paper_loose_sand; the pressure plant additionally with the
  pressure moving: setpoint 276 -> 150 kPa, so the coefficients are refreshed every step);
* the vectorised parametric sweep (core/sweep.py) over N = soil x pressure x load
  configurations: the set-up time (identify + state_matrices per configuration, one batched
  expm) and its cached re-use, then state updates per second (configurations x steps / wall
  time) of ``Sweep.step`` (kernel + input term + swap) and of ``Sweep.run`` (also tracks the
  peak sinkage), against the machine's limit: the same ``np.einsum('ijn,jn->in')`` of the
  same size timed alone, plus the (N, 6, 6) matmul layout for reference.

Each timing is the best of several repeats (the machine is shared); the load average at the
start is recorded in the JSON.
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import best_of, machine_info, table, write_result  # noqa: E402

import numpy as np  # noqa: E402

from tyre_soil_ros.core.model import state_matrices  # noqa: E402
from tyre_soil_ros.core.params import ModelElements, Tyre  # noqa: E402
from tyre_soil_ros.core.plant import Plant, PlantConfig  # noqa: E402
from tyre_soil_ros.core.profiles import load_profiles  # noqa: E402
from tyre_soil_ros.core.simulation import LoadScenario, simulate  # noqa: E402
from tyre_soil_ros.core.soil import identify  # noqa: E402
from tyre_soil_ros.core import sweep as sweep_mod  # noqa: E402

DT = 1e-3
LOAD_N = 16_929.0
SOIL = 'paper_loose_sand'
TARGET_UPDATES = 1e7

#: Sweep grids: N -> (soils, pressures, loads) counts.
GRIDS = {100: (4, 5, 5), 1000: (10, 10, 10), 10000: (10, 25, 40)}


def passable_soils(library, tyre):
    """Profiles whose Bekker sinkage at the nominal load is below the tyre radius."""
    return {n: s for n, s in library.items()
            if identify(s, tyre).sinkage_m < tyre.radius_m and not n.startswith('paper_')}


def single_wheel(library, duration_s, repeats):
    rows = []
    soil = library[SOIL]
    cases = [('paper', None), ('pressure', None), ('pressure', 150.0)]
    for kind, setpoint in cases:
        cfg = PlantConfig(soil=soil, kind=kind)
        steps = int(round(duration_s / DT))
        label = f'{kind} plant' + (' (pressure moving)' if setpoint else '')

        def loop():
            plant = Plant(cfg)
            for _ in range(steps):
                plant.step(DT, LOAD_N, 0.0, setpoint)

        wall = best_of(loop, repeats)
        rows.append({'figure': f'{label}: Plant.step loop, 1 ms', 'value': duration_s / wall,
                     'unit': 'sim s / wall s', 'us_per_step': 1e6 * wall / steps,
                     'target': None})
        load = LoadScenario('constant', load_n=LOAD_N)
        ctrl = None if setpoint is None else (lambda t, dt, p: (0.0, setpoint))
        wall = best_of(lambda: simulate(Plant(cfg), duration_s, DT, load, ctrl), repeats)
        rows.append({'figure': f'{label}: simulate(), 1 ms', 'value': duration_s / wall,
                     'unit': 'sim s / wall s', 'us_per_step': 1e6 * wall / steps,
                     'target': None})
    return rows


def sweep_rows(library, tyre, sizes, steps, repeats):
    soils = passable_soils(library, tyre)
    names = sorted(soils)
    rows = []
    for n in sizes:
        ns, npr, nl = GRIDS[n]
        grid = {k: soils[k] for k in names[:ns]}
        pressures = np.linspace(100.0, 700.0, npr)
        loads = np.linspace(4_000.0, 25_000.0, nl)
        sweep_mod._CACHE.clear()
        start = time.perf_counter()
        sw = sweep_mod.Sweep(grid, pressures, loads, dt=DT, tyre=tyre)
        build = time.perf_counter() - start
        a = sw.ad.transpose(2, 0, 1)
        expm_wall = _expm_time(sw)
        start = time.perf_counter()
        sweep_mod.Sweep(grid, pressures, loads, dt=DT, tyre=tyre)
        rebuild = time.perf_counter() - start
        count = len(sw)
        drive = sw.drive()

        def step_loop():
            for _ in range(steps):
                sw.step(drive=drive)

        def run_loop():
            sw.run(steps)

        x = np.zeros((6, count))
        out = np.empty_like(x)
        ad = sw.ad

        def kernel():
            for _ in range(steps):
                np.einsum('ijn,jn->in', ad, x, out=out)

        a3 = np.ascontiguousarray(a)
        x3 = np.zeros((count, 6, 1))
        out3 = np.empty_like(x3)

        def kernel_matmul():
            for _ in range(steps):
                np.matmul(a3, x3, out=out3)

        sw.reset()
        t_step = best_of(step_loop, repeats)
        t_run = best_of(run_loop, repeats)
        t_kernel = best_of(kernel, repeats)
        t_matmul = best_of(kernel_matmul, repeats)
        limit = count * steps / t_kernel
        rows.append({
            'figure': f'sweep N={count}: Sweep.step', 'value': count * steps / t_step,
            'unit': 'state updates / s', 'target': f'>= {TARGET_UPDATES:.0e}',
            'met': count * steps / t_step >= TARGET_UPDATES,
            'fraction_of_limit': t_kernel / t_step, 'limit': limit,
            'n': count, 'rejected': len(sw.rejected), 'steps': steps,
            'grid': {'soils': ns, 'pressures': npr, 'loads': nl},
        })
        rows.append({'figure': f'sweep N={count}: Sweep.run (+ peak sinkage)',
                     'value': count * steps / t_run, 'unit': 'state updates / s',
                     'fraction_of_limit': t_kernel / t_run, 'limit': limit, 'n': count})
        rows.append({'figure': f'sweep N={count}: machine limit, einsum kernel alone',
                     'value': limit, 'unit': 'state updates / s', 'n': count})
        rows.append({'figure': f'sweep N={count}: (N,6,6) matmul kernel (reference)',
                     'value': count * steps / t_matmul, 'unit': 'state updates / s',
                     'n': count})
        rows.append({'figure': f'sweep N={count}: set-up (identify + batched expm)',
                     'value': build, 'unit': 's', 'expm_s': expm_wall,
                     'cached_rebuild_s': rebuild, 'n': count})
    return rows


def _expm_time(sw):
    """Wall time of the batched discretisation alone (cache bypassed)."""
    count = len(sw)
    a = np.zeros((count, 6, 6))
    b = np.zeros((count, 6, 2))
    # Rebuild the continuous matrices from the stored elements to time expm alone.
    for i, row in enumerate(sw.elements):
        a[i], b[i] = state_matrices(ModelElements(*row))
    sweep_mod._CACHE.clear()
    start = time.perf_counter()
    sweep_mod.discretise_batch(a, b, DT)
    return time.perf_counter() - start


COLUMNS = [('figure', 'figure'), ('value', 'value'), ('unit', 'unit'),
           ('fraction_of_limit', 'of limit'), ('target', 'target'), ('met', 'met')]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='shorter runs (smoke check)')
    args = parser.parse_args(argv)
    library = load_profiles()
    tyre = Tyre()
    repeats = 2 if args.quick else 3
    rows = single_wheel(library, 1.0 if args.quick else 3.0, repeats)
    rows += sweep_rows(library, tyre, (100, 1000, 10000), 200 if args.quick else 1000,
                       repeats)
    info = machine_info()
    print(table(rows, COLUMNS, title=f'Model speed ({info["cpus"]} CPUs, {info["cpu_model"]}, '
                                     f'load {info["load_average_1_5_15"]})'))
    path = write_result('model', rows, columns=COLUMNS)
    print(f'wrote {path}')


if __name__ == '__main__':
    main()
