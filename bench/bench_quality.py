"""Closed-loop quality (issue 7, part 4): sinkage reduction versus passive, per soil profile.

    python bench/bench_quality.py [--quick]

For every soil of the library whose Bekker sinkage at the nominal load (FEDA tyre, 276 kPa,
16 929 N) is below the tyre radius (the others are impassable and skipped), the core
closed-loop simulation ``core.tuning.run_loop`` is run passive (no controller) and active
with the shipped default gains (``core.tuning.DEFAULT_GAINS``, default ``ControllerConfig``
otherwise) on the load step 0 -> 16 929 N at t = 0, in two set-ups:

* ``pressure`` plant with ``pressure`` actuation (CTIS lag and rate limit), horizon and step
  ``DEFAULT_HORIZON['pressure']`` (45 s, 20 ms);
* ``paper`` plant with ``force`` actuation, ``DEFAULT_HORIZON['force']`` (5 s, 2 ms).

Figures: peak sinkage reduction 1 - peak_active / peak_passive and steady-state reduction
1 - final_active / final_passive (final = mean over the last 1 s), in per cent (positive: the
controller reduced the sinkage), and whether the active run diverged.
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import machine_info, table, write_result  # noqa: E402

from tyre_soil_ros.core.errors import ParameterError  # noqa: E402
from tyre_soil_ros.core.plant import PlantConfig  # noqa: E402
from tyre_soil_ros.core.profiles import load_profiles  # noqa: E402
from tyre_soil_ros.core.soil import identify  # noqa: E402
from tyre_soil_ros.core.tuning import (controller_config, DEFAULT_GAINS,  # noqa: E402
                                       DEFAULT_HORIZON, run_loop)

SETUPS = (('pressure', 'pressure'), ('paper', 'force'))


def evaluate(soil, plant, actuation, quick=False):
    cfg = PlantConfig(soil=soil, kind=plant)
    duration, dt = DEFAULT_HORIZON[actuation]
    if quick:
        duration = duration / 3.0
    passive = run_loop(cfg, None, duration, dt)
    active = run_loop(cfg, controller_config(DEFAULT_GAINS[actuation], actuation, cfg),
                      duration, dt)
    p_peak, a_peak = passive.peak('sinkage_m'), active.peak('sinkage_m')
    p_final, a_final = passive.final('sinkage_m'), active.final('sinkage_m')
    return {
        'figure': f'{soil.name}: {plant} plant, {actuation} actuation',
        'soil': soil.name, 'plant': plant, 'actuation': actuation,
        'passive_peak_mm': 1e3 * p_peak, 'active_peak_mm': 1e3 * a_peak,
        'peak_reduction_pct': 100.0 * (1.0 - a_peak / p_peak),
        'passive_final_mm': 1e3 * p_final, 'active_final_mm': 1e3 * a_final,
        'steady_reduction_pct': 100.0 * (1.0 - a_final / p_final),
        'final_pressure_kpa': active.final('pressure_kPa'),
        'diverged': active.diverged, 'duration_s': duration, 'dt': dt,
    }


COLUMNS = [('figure', 'soil / set-up'), ('passive_peak_mm', 'passive peak mm'),
           ('active_peak_mm', 'active peak mm'), ('peak_reduction_pct', 'peak red. %'),
           ('passive_final_mm', 'passive final mm'), ('active_final_mm', 'active final mm'),
           ('steady_reduction_pct', 'steady red. %'), ('final_pressure_kpa', 'final kPa'),
           ('diverged', 'diverged')]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='a third of the horizon')
    args = parser.parse_args(argv)
    library = load_profiles()
    tyre = PlantConfig(soil=next(iter(library.values()))).tyre
    rows, skipped = [], []
    start = time.perf_counter()
    for name, soil in library.items():
        z0 = identify(soil, tyre).sinkage_m
        if z0 >= tyre.radius_m:
            skipped.append({'profile': name, 'bekker_sinkage_m': z0})
            continue
        for plant, actuation in SETUPS:
            try:
                rows.append(evaluate(soil, plant, actuation, args.quick))
            except ParameterError as exc:   # e.g. an element outside the model's bounds
                skipped.append({'profile': name, 'bekker_sinkage_m': z0,
                                'setup': f'{plant}/{actuation}', 'reason': str(exc)})
    info = machine_info()
    print(table(rows, COLUMNS, title=f'Closed loop vs passive (core.tuning.run_loop, default '
                                     f'gains; {info["cpus"]} CPUs)'))
    for s in skipped:
        if 'reason' in s:
            print(f'skipped {s["profile"]} ({s["setup"]}): {s["reason"]}')
        else:
            print(f'skipped {s["profile"]}: Bekker sinkage {s["bekker_sinkage_m"]:.3g} m >= '
                  f'tyre radius {tyre.radius_m} m (impassable)')
    print(f'({time.perf_counter() - start:.1f} s)')
    path = write_result('quality', rows, skipped=skipped, columns=COLUMNS)
    print(f'wrote {path}')


if __name__ == '__main__':
    main()
