"""Regenerate the parameter tables of doc/NODE.md (and README.md, if it has any) from the schemas.

    python doc/update_readme.py        # rewrites the blocks between <!-- params:NODE --> markers

Each doc/NODE.md holds its node's table between ``<!-- params:NODE -->`` and ``<!-- /params -->``;
README.md is rewritten only where it carries such a block. test/core/test_docs.py fails when a
page is out of date with the schemas (and each node's test when its doc/NODE.md is).
"""

import importlib
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
README = os.path.join(ROOT, 'README.md')
NODES = ('simulator', 'estimator', 'controller', 'planner', 'vehicle_simulator',
         'vehicle_planner')
END_MARKER = '<!-- /params -->'


def start_marker(name):
    """The line that opens the generated block of node ``name``."""
    return f'<!-- params:{name} -->\n'


def tables():
    """{node: markdown table} of the current schemas."""
    sys.path.insert(0, ROOT)
    from tyre_soil_ros.schemas.param import markdown_table
    return {name: markdown_table(importlib.import_module(f'tyre_soil_ros.schemas.{name}').SCHEMA)
            for name in NODES}


def render(text, generated, where='README.md'):
    """Replace what stands between each ``<!-- params:NODE -->`` and the next
    ``<!-- /params -->`` with the node's table; every node of ``generated`` must have one block."""
    for name, table in generated.items():
        marker = start_marker(name)
        if text.count(marker) != 1:
            raise SystemExit(f'{where}: marker {marker.strip()} not found once')
        head, rest = text.split(marker)
        if END_MARKER not in rest:
            raise SystemExit(f'{where}: no {END_MARKER} after {marker.strip()}')
        _, tail = rest.split(END_MARKER, 1)
        text = head + marker + table + '\n' + END_MARKER + tail
    return text


def blocks_in(text):
    """The nodes whose parameter block ``text`` carries."""
    return [name for name in NODES if start_marker(name) in text]


def page(name):
    """Path of node ``name``'s page."""
    return os.path.join(HERE, f'{name}.md')


def pages(generated):
    """{path: the tables it must carry}: each node page its own, README.md those it has."""
    out = {page(name): {name: generated[name]} for name in NODES}
    with open(README, encoding='utf-8') as stream:
        in_readme = blocks_in(stream.read())
    if in_readme:
        out[README] = {name: generated[name] for name in in_readme}
    return out


def update(path, generated):
    """Rewrite the blocks of one file; print whether it changed."""
    with open(path, encoding='utf-8') as stream:
        text = stream.read()
    where = os.path.relpath(path, ROOT)
    new = render(text, generated, where)
    if new != text:
        with open(path, 'w', encoding='utf-8') as stream:
            stream.write(new)
    print(where, 'parameter table', 'updated' if new != text else 'already up to date')


def main():
    for path, generated in pages(tables()).items():
        update(path, generated)


if __name__ == '__main__':
    main()
