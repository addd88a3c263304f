"""``tyre-soil vehicle``: a vehicle on its route, passive vs adaptive vs adaptive + preview.

    tyre-soil vehicle [--vehicle FILE] [--route FILE] [--payload N] [--profiles FILE]
                      [--dt S] [--json] [--csv FILE]

Drives the route offline (``core/vehicle_sim.py``: quasi-static wheels, the CTIS lag, the
shared compressor, the true soils as the estimates) three times and prints the energy per
km of each mode, the saving of adaptive against passive, the preview gain on the last axle,
the time any wheel was below its p_min at the measured speed, the air reserve and the
planner's decision time. Defaults: the shipped ``config/vehicles/feda_4x4.yaml`` and
``config/routes/demo_route.yaml``. ``--csv`` writes every step of every mode. Registered
by :func:`add_parser` from ``tyre_soil_ros.cli``.
"""

import csv
import json
import os
import sys

from ..core.errors import ParameterError
from ..core.profiles import load_library
from ..core.route import load_route
from ..core.vehicle import load_vehicle
from ..core.vehicle_sim import compare, DriveConfig, MODES
from .tune_cli import _number


def add_parser(subparsers):
    """Register the ``vehicle`` subcommand on an argparse subparsers object."""
    p = subparsers.add_parser('vehicle', help='a vehicle on its route: passive vs adaptive '
                                              'vs preview', description=__doc__.split('\n')[0])
    p.add_argument('--vehicle', default=None, metavar='FILE',
                   help='vehicle file (default: the shipped feda_4x4.yaml)')
    p.add_argument('--route', default=None, metavar='FILE',
                   help='route file (default: the shipped demo_route.yaml)')
    p.add_argument('--payload', type=_number(low=0.0), default=None, metavar='N',
                   help="payload in N (default: the vehicle file's)")
    p.add_argument('--profiles', action='append', default=[], metavar='FILE',
                   help='extra soil-profile YAML file (may be repeated)')
    p.add_argument('--dt', type=_number(positive=True), default=0.1, metavar='S',
                   help='time step and decision period, s (default 0.1)')
    p.add_argument('--json', action='store_true', help='print one JSON document')
    p.add_argument('--csv', default=None, metavar='FILE',
                   help='write every step of every mode to a CSV file')
    p.set_defaults(func=run)
    return p


def report(args):
    """(figures dict, the three DriveResults, vehicle, route) of the command's arguments."""
    library = load_library(args.profiles)
    vehicle = load_vehicle(args.vehicle, payload_n=args.payload)
    route = load_route(args.route, library)
    config = DriveConfig(dt_s=args.dt, decision_period_s=args.dt)
    out, runs = compare(vehicle, route, library, config=config)
    out['vehicle_description'] = vehicle.as_dict()
    out['route_description'] = route.as_dict()
    out['estimates'] = 'the true soil under each wheel (perfect estimates)'
    return out, runs, vehicle, route


def write_csv(path, runs, vehicle):
    """Every step of every mode: one row per (mode, step)."""
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise ParameterError(f'--csv: directory {directory} does not exist')
    wheels = vehicle.wheels
    head = ['mode', 'time_s', 'distance_m', 'speed_mps', 'acceleration_mps2', 'reserve_kpa',
            'max_safe_speed_kmh']
    for w in wheels:
        head += [f'{w}_{k}' for k in ('soil', 'load_n', 'pressure_kpa', 'setpoint_kpa',
                                      'p_min_kpa', 'resistance_n', 'sinkage_m')]
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream)
        writer.writerow(head)
        for mode in MODES:
            r = runs[mode]
            for k in range(r.time_s.size):
                row = [mode, r.time_s[k], r.distance_m[k], r.speed_mps[k],
                       r.acceleration_mps2[k], r.reserve_kpa[k], r.max_safe_speed_kmh[k]]
                for w in wheels:
                    row += [r.soil[w][k], r.load_n[w][k], r.pressure_kpa[w][k],
                            r.setpoint_kpa[w][k], r.p_min_kpa[w][k], r.resistance_n[w][k],
                            r.sinkage_m[w][k]]
                writer.writerow(row)


def _print_text(out, vehicle, route, stream):
    w = stream.write
    w(f'vehicle {vehicle.name}: {len(vehicle.wheels)} wheels on {len(vehicle.axles)} axles, '
      f'{vehicle.ctis} CTIS, {vehicle.weight_n / 1e3:.1f} kN (payload '
      f'{vehicle.payload_n / 1e3:.1f} kN), wheelbase {vehicle.wheelbase_m:.3f} m\n')
    w(f'route {route.name}: {route.length_m:.0f} m in {route.duration_s:.1f} s; '
      + ' -> '.join(route.soils) + '\n')
    w('estimates: the true soil under each wheel; wheels quasi-static (core/vehicle_sim.py)\n')
    axles = [a.name for a in vehicle.axles]
    heads = (['mode', 'kJ/km'] + [f'{a} kJ/km' for a in axles]
             + ['rear R after chg N', 'rear z after chg mm', 'below p_min s',
                'min reserve kPa', 'decision ms'])
    w('  '.join(f'{h:>19s}' if i else f'{h:<9s}' for i, h in enumerate(heads)) + '\n')
    for mode, m in out['modes'].items():
        cells = [f'{mode:<9s}', f'{m["energy_kj_per_km"]:19.1f}']
        cells += [f'{m["energy_kj_per_km_by_axle"][a]:19.1f}' for a in axles]
        ms = m['decision_ms_median']
        cells += [f'{m["rear_axle_mean_resistance_after_changes_n"]:19.1f}',
                  f'{m["rear_axle_mean_sinkage_after_changes_mm"]:19.2f}',
                  f'{m["time_below_p_min_s"]:19.1f}', f'{m["min_reserve_kpa"]:19.1f}',
                  f'{"-" if ms is None else f"{ms:.3f}":>19s}']
        w('  '.join(cells) + '\n')
    g = out['preview_gain']
    w(f'energy saving against passive: adaptive {100 * out["saving_adaptive_vs_passive"]:.1f} '
      f'%, adaptive + preview {100 * out["saving_preview_vs_passive"]:.1f} %\n')
    w(f'preview gain on the {g["rear_axle"]} axle: {g["energy_kj"]:.2f} kJ over the route '
      f'({100 * g["energy_fraction"]:.2f} % of its energy); over the {g["window_m"]:g} m after '
      f'each soil change {g["mean_resistance_after_changes_n"]:.1f} N less resistance, '
      f'{g["mean_sinkage_after_changes_mm"]:.2f} mm less sinkage\n')


def run(args):
    """The command."""
    out, runs, vehicle, route = report(args)
    if args.csv:
        write_csv(args.csv, runs, vehicle)
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        print()
    else:
        _print_text(out, vehicle, route, sys.stdout)
        if args.csv:
            print(f'wrote {args.csv}')
    return 0
