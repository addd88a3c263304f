"""Estimator accuracy and cost benchmark (issue 4); prints a table, writes a JSON file.

    python bench/bench_estimator.py [--quick] [--seed-offset N] [--out FILE.json]

For every soil in the library (those whose Bekker sinkage at the nominal load exceeds the tyre
radius are impassable and skipped with a note) and for a terrain change dense -> loose sand
in mid-run, the plant of the model core (``core.plant.Plant``, paper kind, 1 ms internal
step) is driven by the simulator's default load scenario (a step from 0 to 16 929 N at
0.5 s) and sampled like the simulator samples it (config/simulator.yaml defaults: wheel and
deflection at 200 Hz with 0.5 mm / 10 mm/s noise, load with 50 N noise, the actuator force
(nil, no actuation) measured with 50 N noise, seeded) and the filter predicts with the
measured load and actuator force, as the estimator node does by default (force_input
measured). The filter
runs with its default configuration (config/estimator.yaml defaults: nominal profile
paper_loose_sand for Ms, Mss, Cs and the initial stiffness) on every soil: on all but the
nominal soil its masses are wrong, as they would be on a vehicle.

Figures per scenario: sinkage RMSE against ground truth and the RMSE of the raw
sensor-derived sinkage (wheel - deflection measurement); the stiffness error after
convergence (mean over the last second); the time after the load step (library) or the
terrain change after which the stiffness error stays within 5 %; the NEES of (sinkage,
deflection, ln K) of this one run from the load step on (before it K leaves no trace in the
measurements): the fraction of its samples inside the two-sided 95 % chi-square interval of n
dof (a consistent filter: 95 %), and its time average with the 95 % interval for the effective
number of independent samples (core.estimator_health.time_averaged_nees).
Soils whose static sinkage is below ``IDENTIFIABLE_SINKAGE_M`` leave K unidentifiable (the
sinkage is under the sensor noise): their K columns read n/i and their NEES uses
(sinkage, deflection) only. Targets: K within 5 % within 2 s of a terrain change, sinkage RMSE
at most half the raw error, NEES consistency (fraction inside) at least 90 %.
"""

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from tyre_soil_ros.core.estimator import (chi2_bounds, EstimatorConfig, nees,  # noqa: E402
                                          SoilStiffnessEKF)
from tyre_soil_ros.core.estimator_config import IDENTIFIABLE_SINKAGE_M  # noqa: E402
from tyre_soil_ros.core.estimator_health import time_averaged_nees  # noqa: E402
from tyre_soil_ros.core.plant import Plant, PlantConfig  # noqa: E402
from tyre_soil_ros.core.profiles import load_profiles  # noqa: E402
from tyre_soil_ros.core.soil import identify  # noqa: E402

#: Simulator defaults (config/simulator.yaml, core/noise.py).
PLANT_DT_S = 1e-3
SENSOR_RATE_HZ = 200.0
NOISE = {'position_m': 0.5e-3, 'velocity_mps': 0.01, 'load_n': 50.0, 'pressure_kpa': 1.0,
         'actuator_force_n': 50.0}
LOAD_N = 16_929.0
LOAD_START_S = 0.5
NOMINAL_PROFILE = 'paper_loose_sand'


def run(library, soils, duration_s, change_time_s=None, seed=0, rate_hz=SENSOR_RATE_HZ,
        nominal=NOMINAL_PROFILE, kind='paper', setpoint_kpa=None, config=None):
    """Run plant + sensors + filter; return a dict of figures and per-sample series.

    ``setpoint_kpa`` (pressure plant): function of time giving the CTIS setpoint; the filter
    then gets the measured pressure, low-passed as the node does (0.5 s, 1 kPa noise).
    """
    rng = np.random.default_rng(seed)
    # The measured actuator force (nil: no actuation) that the node's default force_input
    # (measured) predicts with: its own stream, so the other sensors' noise is that of the
    # same seed without it.
    force_rng = np.random.default_rng([seed, 1])
    plant = Plant(PlantConfig(soil=library[soils[0]], kind=kind))
    pressure_f = applied = None
    est = SoilStiffnessEKF(config or EstimatorConfig(soil=library[nominal]))
    every = int(round(1.0 / (rate_hz * PLANT_DT_S)))
    dt_f = every * PLANT_DT_S
    n_steps = int(round(duration_s / PLANT_DT_S))
    identifiable = min(identify(library[s], plant.config.tyre).sinkage_m for s in soils) \
        >= IDENTIFIABLE_SINKAGE_M
    comps = (1, 'deflection', 6) if identifiable else (1, 'deflection')
    lo, hi = chi2_bounds(len(comps), 0.95)
    t_s, err, raw, k_rel, inside, nees_v, step_us = [], [], [], [], [], [], []
    initialised = False
    last_load = last_force = 0.0
    for i in range(n_steps):
        t = i * PLANT_DT_S
        if change_time_s is not None and t >= change_time_s - 1e-12 \
                and plant.config.soil.name != soils[1]:
            plant.set_config(plant.config.with_(soil=library[soils[1]]))
        load = LOAD_N if t >= LOAD_START_S - 1e-12 else 0.0
        x = plant.step(PLANT_DT_S, load, 0.0, None if setpoint_kpa is None else setpoint_kpa(t))
        if (i + 1) % every:
            continue
        t_next = (i + 1) * PLANT_DT_S
        wheel = [x[0] + rng.normal(0.0, NOISE['position_m']),
                 x[3] + rng.normal(0.0, NOISE['velocity_mps'])]
        defl = [x[0] - x[1] + rng.normal(0.0, NOISE['position_m']),
                x[3] - x[4] + rng.normal(0.0, NOISE['velocity_mps'])]
        # The load cell reads the load held over the next step (as the simulator publishes).
        load_meas = (LOAD_N if t_next >= LOAD_START_S - 1e-12 else 0.0) \
            + rng.normal(0.0, NOISE['load_n'])
        if setpoint_kpa is not None:
            p_meas = plant.pressure_kpa + rng.normal(0.0, NOISE['pressure_kpa'])
            pressure_f = p_meas if pressure_f is None else pressure_f + (
                1.0 - math.exp(-dt_f / 0.5)) * (p_meas - pressure_f)
            # As the estimator's front end: the filter follows the low-passed pressure in
            # steps of 0.5 kPa.
            if applied is None or abs(pressure_f - applied) > 0.5:
                est.set_tyre_pressure(pressure_f)
                applied = pressure_f
        start = time.perf_counter()
        if not initialised:
            est.reset(wheel, defl, load_meas)
            initialised = True
        else:
            est.predict(dt_f, last_load, last_force)
            est.update('wheel', wheel)
            est.update('deflection', defl)
        step_us.append((time.perf_counter() - start) * 1e6)
        last_load = load_meas
        last_force = force_rng.normal(0.0, NOISE['actuator_force_n'])
        k_true = plant.soil_stiffness()
        e = est.estimate()
        t_s.append(t_next)
        err.append(e.sinkage_m - x[1])
        raw.append(wheel[0] - defl[0] - x[1])
        k_rel.append(e.stiffness_n_per_m / k_true - 1.0)
        v, _ = nees(est, x, k_true, comps)
        inside.append(lo <= v <= hi)
        nees_v.append(v)
    t_s, err, raw, k_rel, inside, nees_v = map(np.asarray, (t_s, err, raw, k_rel, inside,
                                                            nees_v))
    # NEES from the load step on: before it the wheel carries no load and K leaves no trace
    # in the measurements, so its NEES would only compare the prior's mean with one soil.
    loaded = t_s >= LOAD_START_S
    anees, a_lo, a_hi, k_n, k_eff = time_averaged_nees(nees_v[loaded], len(comps))
    ref = LOAD_START_S if change_time_s is None else change_time_s
    if setpoint_kpa is not None and change_time_s is not None:
        ref = change_time_s
    after = t_s >= ref
    out_of_band = np.nonzero(after & (np.abs(k_rel) > 0.05))[0]
    if not identifiable:
        settle = None
    elif out_of_band.size == 0:
        settle = 0.0
    elif out_of_band[-1] == t_s.size - 1:
        settle = math.inf
    else:
        settle = float(t_s[out_of_band[-1] + 1] - ref)
    last = t_s >= t_s[-1] - 1.0
    return {
        'soils': list(soils), 'duration_s': duration_s, 'change_time_s': change_time_s,
        'plant': kind, 'deflation': setpoint_kpa is not None,
        'sensor_rate_hz': rate_hz, 'identifiable': identifiable,
        'sinkage_rmse_m': float(np.sqrt(np.mean(err ** 2))),
        'raw_sinkage_rmse_m': float(np.sqrt(np.mean(raw ** 2))),
        'stiffness_error': float(np.mean(k_rel[last])) if identifiable else None,
        'time_to_5pct_s': settle,
        'nees_inside_95': float(np.mean(inside[loaded])), 'nees_dof': len(comps),
        'nees_bounds_95': [lo, hi],
        'nees_above_95': float(np.mean(nees_v[loaded] > hi)),
        'nees_inside_95_whole_run': float(np.mean(inside)),
        'nees_time_average': anees, 'nees_time_average_bounds_95': [a_lo, a_hi],
        'nees_samples': int(k_n), 'nees_effective_samples': k_eff,
        'us_per_step': step_us, 'counters': dict(est.counters),
        'mass_scale': float(est.x[7]), 'mass_scale_sigma': float(math.sqrt(est.P[7, 7])),
        'model_changes': est.reinit_reasons.get('persistent_rejection', 0),
        'reinits': {k: v for k, v in est.reinit_reasons.items() if k != 'persistent_rejection'},
    }


def anees_ok(r):
    """The time-averaged NEES of a scenario inside its 95 % bounds."""
    low, high = r['nees_time_average_bounds_95']
    return low <= r['nees_time_average'] <= high


def seeds(library, tyre, count, duration):
    """The NEES share of every passable library soil over ``count`` seeds: one run's share
    is a noisy figure (its errors are correlated over seconds)."""
    print(f'NEES share inside its 95 % interval from the load step on, {count} seeds per soil')
    passed = 0
    for name, soil in library.items():
        if identify(soil, tyre).sinkage_m >= tyre.radius_m:
            continue
        share = [run(library, (name,), duration, seed=1000 + k)['nees_inside_95']
                 for k in range(count)]
        passed += np.mean(share) >= 0.9
        print(f'{name:30s} mean {100 * np.mean(share):5.1f} %  runs >= 90 %: '
              f'{sum(v >= 0.9 for v in share)}/{count}', flush=True)
    print(f'soils with a mean share >= 90 %: {passed}')


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='shorter runs (smoke check)')
    parser.add_argument('--out', default=os.path.join(os.path.dirname(__file__), 'results',
                                                      'estimator.json'))
    parser.add_argument('--seeds', type=int, default=0,
                        help='instead: the NEES share of the library rows over this many other '
                        'seeds (1000, 1001, ...), mean and runs at >= 90 %%')
    parser.add_argument('--seed-offset', type=int, default=0,
                        help='add this to every scenario\'s seed (the same table on other '
                        'noise)')
    args = parser.parse_args(argv)
    off = args.seed_offset
    library = load_profiles()
    tyre = PlantConfig(soil=library[NOMINAL_PROFILE]).tyre
    if args.seeds:
        return seeds(library, tyre, args.seeds, 3.0 if args.quick else 6.0)
    duration = 3.0 if args.quick else 6.0
    rows, skipped = [], []
    for name, soil in library.items():
        z0 = identify(soil, tyre).sinkage_m
        if z0 >= tyre.radius_m:
            skipped.append((name, z0))
            continue
        rows.append(('library', run(library, (name,), duration, seed=off + len(rows))))
    change = run(library, ('paper_dense_sand', 'paper_loose_sand'),
                 5.0 if args.quick else 8.0, change_time_s=2.5 if args.quick else 4.0,
                 seed=off + 99)
    rows.append(('terrain change', change))
    change_1k = run(library, ('paper_dense_sand', 'paper_loose_sand'),
                    5.0 if args.quick else 8.0, change_time_s=2.5 if args.quick else 4.0,
                    seed=off + 98, rate_hz=1000.0)
    rows.append(('terrain change 1 kHz', change_1k))
    # Pressure plant: the CTIS deflates 276 -> 150 kPa from 3 s (10 kPa/s), so K_soil follows
    # the growing contact patch (a slow change the random walk tracks, no model change).
    deflate = run(library, ('paper_loose_sand',), 10.0 if args.quick else 20.0, seed=off + 97,
                  kind='pressure', setpoint_kpa=lambda t: 276.0 if t < 3.0 else 150.0)
    rows.append(('pressure plant, deflation', deflate))

    print(f'Estimator benchmark: nominal profile {NOMINAL_PROFILE}, sensors '
          f'{SENSOR_RATE_HZ:g} Hz, noise {NOISE}')
    head = (f'{"scenario":45s} {"RMSE mm":>8s} {"raw mm":>7s} {"ratio":>6s} {"K err %":>8s} '
            f'{"t5% s":>6s} {"NEES in":>7s} {"chg":>4s}  {"n":>1s} {"ANEES":>6s} '
            f'{"95 % bounds":>13s} {"K":>5s} {"K_eff":>5s}')
    print(head)
    print('-' * len(head))
    all_us = []
    for kind, r in rows:
        label = ' -> '.join(r['soils'])
        if r['deflation']:
            label += ', pressure plant, 276 -> 150 kPa'
        elif kind != 'library':
            label += f' @ {r["change_time_s"]:g} s ({r["sensor_rate_hz"]:g} Hz)'
        kerr = 'n/i' if r['stiffness_error'] is None else f'{100 * r["stiffness_error"]:+.2f}'
        t5 = r['time_to_5pct_s']
        t5s = 'n/i' if t5 is None else ('never' if math.isinf(t5) else f'{t5:.2f}')
        print(f'{label[:45]:45s} {1e3 * r["sinkage_rmse_m"]:8.3f} '
              f'{1e3 * r["raw_sinkage_rmse_m"]:7.3f} '
              f'{r["sinkage_rmse_m"] / r["raw_sinkage_rmse_m"]:6.2f} {kerr:>8s} {t5s:>6s} '
              f'{100 * r["nees_inside_95"]:6.1f}%{"*" if r["nees_inside_95"] >= 0.9 else " "}'
              f'{r["model_changes"]:3d}  {r["nees_dof"]:1d} {r["nees_time_average"]:6.2f} '
              f'[{r["nees_time_average_bounds_95"][0]:5.2f},'
              f'{r["nees_time_average_bounds_95"][1]:6.2f}]{"*" if anees_ok(r) else " "}'
              f'{r["nees_samples"]:5d} {r["nees_effective_samples"]:5.0f}')
        all_us.extend(r['us_per_step'][1:])
    for name, z0 in skipped:
        print(f'skipped {name}: Bekker sinkage {z0:.2f} m at {LOAD_N:g} N exceeds the tyre '
              f'radius {tyre.radius_m} m (impassable)')
    us = np.asarray(all_us)
    print(f'\nfilter cost per predict + 2 updates: mean {us.mean():.0f} us, p50 '
          f'{np.percentile(us, 50):.0f} us, p99 {np.percentile(us, 99):.0f} us over {us.size} '
          f'steps (this machine: {os.cpu_count()} CPUs, shared)')

    # Targets.
    changes = [r for k, r in rows if k.startswith('terrain change')]
    ident = [r for _, r in rows if r['identifiable']]
    t_ok = all(r['time_to_5pct_s'] is not None and r['time_to_5pct_s'] <= 2.0
               for r in changes)
    rmse_ok = [r for _, r in rows if r['sinkage_rmse_m'] <= 0.5 * r['raw_sinkage_rmse_m']]
    nees_ok = [r for _, r in rows if r['nees_inside_95'] >= 0.90]
    anees_in = [r for _, r in rows if anees_ok(r)]
    k_ok = [r for r in ident if abs(r['stiffness_error']) <= 0.05]
    print('\nTargets:')
    print(f'  stiffness within 5 % within 2 s of the terrain change: '
          f'{"MET" if t_ok else "NOT MET"} ('
          + ', '.join(f'{r["time_to_5pct_s"]:.2f} s' for r in changes) + ')')
    print(f'  sinkage RMSE <= half the raw error: {len(rmse_ok)}/{len(rows)} scenarios')
    print(f'  NEES consistency >= 90 %: {len(nees_ok)}/{len(rows)} scenarios (NEES in: the '
          'share of samples from the load step on whose NEES lies inside its two-sided 95 % '
          'chi-square interval, n dof; *: >= 90 %)')
    print(f'  time-averaged NEES inside its 95 % bounds: {len(anees_in)}/{len(rows)} scenarios '
          '(ANEES: one run, from the load step on, K samples; bounds chi2.ppf(0.025 / 0.975, '
          'n K_eff) / K_eff, K_eff = K / the integrated autocorrelation time of the NEES)')
    print(f'  (stiffness within 5 % after convergence: {len(k_ok)}/{len(ident)} identifiable '
          'scenarios)')

    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    import filterpy
    import scipy
    result = {
        'machine': {'cpus': os.cpu_count(), 'python': platform.python_version(),
                    'numpy': np.__version__, 'scipy': scipy.__version__,
                    'filterpy': filterpy.__version__, 'platform': platform.platform()},
        'nominal_profile': NOMINAL_PROFILE, 'noise': NOISE,
        'us_per_step': {'mean': float(us.mean()), 'p50': float(np.percentile(us, 50)),
                        'p99': float(np.percentile(us, 99)), 'steps': int(us.size)},
        'scenarios': [dict({k: v for k, v in r.items() if k != 'us_per_step'}, kind=kind)
                      for kind, r in rows],
        'skipped': [{'profile': n, 'bekker_sinkage_m': z} for n, z in skipped],
        'targets': {'terrain_change_5pct_within_2s': t_ok,
                    'rmse_half_raw': f'{len(rmse_ok)}/{len(rows)}',
                    'nees_90pct': f'{len(nees_ok)}/{len(rows)}',
                    'nees_time_average_in_bounds': f'{len(anees_in)}/{len(rows)}'},
    }
    with open(args.out, 'w', encoding='utf-8') as stream:
        json.dump(result, stream, indent=1, default=lambda v: None if v is None else str(v))
    print(f'wrote {args.out}')


if __name__ == '__main__':
    main()
