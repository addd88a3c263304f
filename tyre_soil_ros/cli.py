"""``tyre-soil``: the offline command line (no ROS needed).

    tyre-soil profiles                       list the soil library
    tyre-soil params --soil NAME             the fully resolved model as JSON
    tyre-soil simulate --soil NAME ...       a simulation written to CSV
    tyre-soil figures --out DIR              the paper's figures reproduced (PNG + CSV)
    tyre-soil tune ...                       PID gains by constrained optimisation
    tyre-soil demo --out DIR                 the main job (doc/figures.md)
    tyre-soil vehicle --vehicle F --route F  a vehicle on its route (doc/vehicle.md)

A bad argument gives a one-line error on stderr and exit status 2, never a traceback.
"""

import argparse
import json
import math
import os
import sys

from .core import model
from .core.errors import ParameterError, ProfileError
from .core.params import TYRES
from .core.plant import ACTUATIONS, PLANTS, Plant, PlantConfig
from .core.profiles import get_profile, load_library, REFERENCE_SOIL
from .core.simulation import LoadScenario, SCENARIOS, simulate
from .core.soil import IdentificationOptions, SUBSOIL_DAMPINGS
from .tools import optimise_cli, tune_cli, vehicle_cli

DEFAULT_SOIL = REFERENCE_SOIL


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


def _positive(kind):
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
        if not math.isfinite(value) or value <= 0:
            raise argparse.ArgumentTypeError(f'{text!r} must be a positive finite number')
        return value
    return parse


def _subsoil_damping(parser):
    parser.add_argument('--subsoil-damping', choices=SUBSOIL_DAMPINGS,
                        default=IdentificationOptions().subsoil_damping,
                        help="sub-soil dashpot: lysmer (radiation damping of the patch, the "
                             "default) or none (the paper's element set, doc/model.md §4)")


def _options(args):
    """IdentificationOptions of the --subsoil-damping option."""
    return IdentificationOptions(subsoil_damping=args.subsoil_damping)


def _common(parser, soil_required=False):
    parser.add_argument('--soil', default=None if soil_required else DEFAULT_SOIL,
                        required=soil_required, help='soil profile name (see: tyre-soil profiles)')
    parser.add_argument('--profiles', action='append', default=[], metavar='FILE',
                        help='extra soil-profile YAML file (may be repeated)')
    parser.add_argument('--tyre', default='feda', choices=sorted(TYRES), help='tyre model')
    parser.add_argument('--pressure', type=_positive(float), default=None, metavar='KPA',
                        help='inflation pressure in kPa (default: the tyre reference, 276)')
    parser.add_argument('--load', type=_positive(float), default=None, metavar='N',
                        help='vertical wheel load in N (default: the tyre nominal, 16929)')
    _subsoil_damping(parser)


def _config(args, kind='paper'):
    library = load_library(args.profiles)
    soil = get_profile(args.soil, library)
    tyre = TYRES[args.tyre]
    pressure = tyre.pressure_ref_kpa if args.pressure is None else args.pressure
    load = tyre.nominal_load_n if args.load is None else args.load
    return PlantConfig(soil=soil, tyre=tyre, kind=kind, pressure_kpa=pressure,
                       nominal_load_n=load, options=_options(args)), library


def cmd_profiles(args):
    library = load_library(args.profiles)
    for name, soil in library.items():
        print(f'{name:30s} n={soil.n:<5g} kc={soil.kc / 1e3:<8g} kphi={soil.kphi / 1e3:<8g} '
              f'{soil.description}')
    return 0


def cmd_params(args):
    cfg, _ = _config(args, args.plant)
    ident = cfg.identify()
    e = ident.elements
    plant = Plant(cfg)
    static = plant.static_state(ident.load_n)
    modes = model.modes(e)
    out = {
        'soil': cfg.soil.as_dict(),
        'tyre': cfg.tyre.as_dict(),
        'plant': cfg.kind,
        'subsoil_damping': cfg.options.subsoil_damping,
        'contact': cfg.contact,
        'identification': ident.as_dict(),
        'elements': {k: {'value': v, 'unit': e.units()[k]} for k, v in e.as_dict().items()},
        'series_soil_stiffness_N_per_m': e.soil_stiffness,
        'static': {'wheel_m': static[0], 'sinkage_m': static[1], 'subsoil_m': static[2],
                   'deflection_m': static[0] - static[1]},
        'modes': {'undamped_Hz': modes.undamped_hz.tolist(),
                  'damped_Hz': modes.damped_hz.tolist(),
                  'damping_ratio': modes.damping_ratio.tolist()},
        'sinkage_exceeds_radius': bool(ident.sinkage_m > cfg.tyre.radius_m),
    }
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


def cmd_simulate(args):
    cfg, _ = _config(args, args.plant)
    load = cfg.nominal_load_n
    scenario = LoadScenario(kind=args.input, load_n=load, start_time_s=args.start,
                            ramp_time_s=args.ramp_time, seed=args.seed)
    if args.dt > args.duration:
        raise CliError(f'--dt {args.dt} is longer than --duration {args.duration}')
    res = simulate(Plant(cfg), args.duration, args.dt, scenario)
    directory = os.path.dirname(os.path.abspath(args.csv))
    if not os.path.isdir(directory):
        raise CliError(f'--csv: directory {directory} does not exist')
    res.to_csv(args.csv)
    print(f'wrote {args.csv}: {res.time_s.size} rows; peak sinkage '
          f'{res.peak("sinkage_m") * 1e3:.2f} mm, final sinkage {res.sinkage_m[-1] * 1e3:.2f} mm')
    return 0


def cmd_figures(args):
    from .tools import figures
    numbers = figures.write_everything(args.out, load_library(args.profiles), TYRES[args.tyre],
                                       _options(args))
    json.dump(numbers, sys.stdout, indent=2)
    print(f'\nfigures written to {args.out}')
    return 0


def cmd_demo(args):
    """The main job: the closed loop on ROS topics (imports rclpy, so only when asked for)."""
    from . import demo
    return demo.run(args)


def build_parser():
    parser = argparse.ArgumentParser(prog='tyre-soil', description=__doc__.split('\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)

    p = sub.add_parser('profiles', help='list the soil library')
    p.add_argument('--profiles', action='append', default=[], metavar='FILE')
    p.set_defaults(func=cmd_profiles)

    p = sub.add_parser('params', help='print the resolved model as JSON')
    _common(p, soil_required=False)
    p.add_argument('--plant', choices=PLANTS, default='paper')
    p.set_defaults(func=cmd_params)

    p = sub.add_parser('simulate', help='simulate and write a CSV')
    _common(p, soil_required=True)
    p.add_argument('--plant', choices=PLANTS, default='paper')
    p.add_argument('--input', choices=SCENARIOS, default='step')
    p.add_argument('--duration', type=_positive(float), required=True, metavar='S')
    p.add_argument('--dt', type=_positive(float), default=1e-3, metavar='S')
    p.add_argument('--start', type=float, default=0.0, metavar='S', help='input start time')
    p.add_argument('--ramp-time', type=_positive(float), default=1.0, metavar='S')
    p.add_argument('--seed', type=int, default=0, help='seed of the road roughness')
    p.add_argument('--csv', required=True, metavar='FILE')
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser('figures', help='reproduce the paper figures (PNG + CSV)')
    p.add_argument('--out', required=True, metavar='DIR')
    p.add_argument('--profiles', action='append', default=[], metavar='FILE')
    p.add_argument('--tyre', default='feda', choices=sorted(TYRES))
    _subsoil_damping(p)
    p.set_defaults(func=cmd_figures)

    p = sub.add_parser('demo', help='the main job: closed loop on the default soil')
    p.add_argument('--out', default=os.path.join('build', 'demo'), metavar='DIR')
    p.add_argument('--profiles', action='append', default=[], metavar='FILE')
    p.add_argument('--tyre', default='feda', choices=sorted(TYRES))
    p.add_argument('--actuation', choices=ACTUATIONS, default=None)
    p.set_defaults(func=cmd_demo)

    tune_cli.add_parser(sub)
    optimise_cli.add_parser(sub)
    vehicle_cli.add_parser(sub)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (CliError, ParameterError, ProfileError) as exc:
        print(f'tyre-soil: error: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        print(f'tyre-soil: error: {exc.filename or ""}: {exc.strerror}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
