"""The shipped parameter files ``config/<node>.yaml``, generated from the nodes' schemas.

    python -m tyre_soil_ros.tools.config_files          # rewrite config/{simulator,...}.yaml
    python -m tyre_soil_ros.tools.config_files --check  # exit 1 if a file is out of date

Each file lists every parameter of its node with its default, unit, choices and whether it
can change at runtime, so a user copies it and edits what they need. The schema
(``tyre_soil_ros/schemas/<node>.py``) is the one source: edit it, then regenerate
(``test/core/test_config_files.py`` fails while a file is out of date).
"""

import argparse
import importlib
import os
import sys

from ..schemas.param import ArrayType

NODES = ('simulator', 'estimator', 'controller', 'planner', 'vehicle_simulator',
         'vehicle_planner')

#: What a user of each file should know beyond the parameters themselves.
NOTES = {
    'simulator': ['With publish_clock: true, run the estimator and the controller with',
                  'use_sim_time:=true.'],
    'estimator': ['Run with use_sim_time:=true when the simulator publishes /clock',
                  '(publish_clock: true).'],
    'controller': ['Default gains: `tyre-soil tune --soil dry_sand_lll --plant paper '
                   '--actuation force`', '(doc/controller.md gives the run and its margins).'],
    'vehicle_simulator': ['Runs with its wheels\' simulator nodes (/wheel_<id>/simulator) in',
                          'one process (doc/vehicle_nodes.md).'],
    'vehicle_planner': ['Commands every wheel\'s command/tyre_pressure: run it instead of the',
                        'per-wheel planners or controllers (doc/vehicle_nodes.md).'],
    'planner': ['Safety limits (speed table, deflection, compaction, CTIS range) may only be',
                'tightened while the vehicle moves; run it instead of the controller.'],
}


def yaml_value(value):
    """``value`` as a YAML scalar that YAML 1.1 (PyYAML) and 1.2 (rcl's yaml-cpp) read the
    same: floats always with a '.' in the mantissa, strings always quoted."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = repr(value)
        mantissa, _, exponent = text.partition('e')
        if '.' not in mantissa:
            mantissa += '.0'
        return mantissa + ('e' + exponent if exponent else '')
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    if isinstance(value, (list, tuple)):            # a flow sequence of the same scalars
        return '[' + ', '.join(yaml_value(v) for v in value) + ']'
    raise TypeError(f'no YAML form for {value!r}')


def _comment(param):
    parts = []
    if param.unit:
        parts.append(param.unit)
    if param.choices:
        parts.append(' | '.join(map(str, param.choices)))
    if param.read_only:
        parts.append('read-only')
    return '; '.join(parts)


def render(node):
    """The text of ``config/<node>.yaml`` from the node's schema."""
    schema = importlib.import_module(f'tyre_soil_ros.schemas.{node}').SCHEMA
    lines = [f'# Parameters of the {node} node, every one with its default (table and meaning in',
             f'# doc/{node}.md). Generated from tyre_soil_ros/schemas/{node}.py by',
             '# `python -m tyre_soil_ros.tools.config_files`: edit the schema, not this file.',
             f'#   ros2 run tyre_soil_ros {node} --ros-args --params-file '
             f'<share>/config/{node}.yaml',
             '# Units: SI except pressures in kPa where the name says so.']
    lines += ['# ' + note for note in NOTES.get(node, [])]
    lines += [f'{node}:', '  ros__parameters:']
    for p in schema:
        if isinstance(p.default, ArrayType):
            entry = f'# {p.name}: []'
            comment = f'list of {p.default.item}s, unset by default'
        else:
            entry = f'{p.name}: {yaml_value(p.default)}'
            comment = _comment(p)
        line = '    ' + entry
        if comment:
            line = f'{line:<44}# {comment}' if len(line) < 44 else f'{line}  # {comment}'
        lines.append(line.rstrip())
    return '\n'.join(lines) + '\n'


def config_dir():
    """The repository's config/ folder (this module is tyre_soil_ros/tools/config_files.py)."""
    here = os.path.dirname(os.path.abspath(__file__))
    return os.path.join(os.path.dirname(os.path.dirname(here)), 'config')


def main(argv=None):
    """Write (or with --check, compare) every node's parameter file; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--check', action='store_true', help='only report stale files')
    parser.add_argument('--dir', default=config_dir(), help='the config folder')
    args = parser.parse_args(argv)
    stale = []
    for node in NODES:
        path = os.path.join(args.dir, f'{node}.yaml')
        text = render(node)
        try:
            with open(path, encoding='utf-8') as stream:
                current = stream.read()
        except FileNotFoundError:
            current = None
        if current == text:
            continue
        stale.append(path)
        if not args.check:
            with open(path, 'w', encoding='utf-8') as stream:
                stream.write(text)
    for path in stale:
        print(('out of date: ' if args.check else 'wrote ') + path)
    return 1 if (stale and args.check) else 0


if __name__ == '__main__':
    sys.exit(main())
