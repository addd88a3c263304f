"""Shared helpers of the benchmarks: machine description, JSON results, tables, timing.

Every bench script writes ``bench/results/<name>.json`` = {"machine": machine_info(),
"rows": [...table rows as dicts...], ...} and prints its table; ``bench/run_all.py`` runs
them all and prints one combined table from those files.
"""

import json
import os
import platform
import sys
import time

# Small matrices: BLAS threads only contend with each other on two cores (the simulator node
# sets the same default, doc/simulator.md). Set before numpy is imported; an explicit setting
# from the environment wins. OPENBLAS_CORETYPE is left as it is.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

BENCH_DIR = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(BENCH_DIR)
RESULTS_DIR = os.path.join(BENCH_DIR, 'results')
if REPO not in sys.path:
    sys.path.insert(0, REPO)


def _version(module):
    try:
        mod = __import__(module)
        return getattr(mod, '__version__', 'unknown')
    except Exception:  # noqa: BLE001 - a missing package is reported, not fatal
        return None


def _distribution_version(name):
    try:
        from importlib.metadata import version
        return version(name)
    except Exception:  # noqa: BLE001
        return None


def cpu_model():
    """CPU model name from /proc/cpuinfo (or platform.processor())."""
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as stream:
            for line in stream:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown'


def load_average():
    try:
        return list(os.getloadavg())
    except OSError:
        return None


def machine_info():
    """CPU count and model, load average, Python/numpy/scipy/rclpy versions, BLAS env."""
    return {
        'cpus': os.cpu_count(),
        'cpu_model': cpu_model(),
        'load_average_1_5_15': load_average(),
        'platform': platform.platform(),
        'python': platform.python_version(),
        'numpy': _version('numpy'),
        'scipy': _version('scipy'),
        'rclpy': _distribution_version('ros-jazzy-rclpy'),
        'OPENBLAS_NUM_THREADS': os.environ.get('OPENBLAS_NUM_THREADS'),
        'OPENBLAS_CORETYPE': os.environ.get('OPENBLAS_CORETYPE'),
        'time_utc': time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime()),
    }


def result_path(name):
    return os.path.join(RESULTS_DIR, f'{name}.json')


def write_result(name, rows, **extra):
    """Write ``bench/results/<name>.json`` with the machine info; return the path."""
    os.makedirs(RESULTS_DIR, exist_ok=True)
    data = {'name': name, 'machine': machine_info(), 'rows': rows, **extra}
    path = result_path(name)
    with open(path, 'w', encoding='utf-8') as stream:
        json.dump(data, stream, indent=1, default=_jsonable)
    return path


def _jsonable(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return str(value)


def read_result(name):
    with open(result_path(name), encoding='utf-8') as stream:
        return json.load(stream)


def fmt(value, digits=3):
    """Compact number: 3 significant digits, thousands as 1.23e+06, None as '-'."""
    if value is None:
        return '-'
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    v = float(value)
    if v != v:
        return 'nan'
    if v == 0.0:
        return '0'
    if abs(v) >= 1e5 or abs(v) < 1e-3:
        return f'{v:.{digits - 1}e}'
    return f'{v:.{digits}g}'


def table(rows, columns, title=None):
    """Plain-text table of dict rows over ``columns`` (list of (key, header)); returns str.

    Numbers are right-aligned, text (the first column and any column holding strings)
    left-aligned.
    """
    heads = [h for _, h in columns]
    cells = [[fmt(r.get(k)) for k, _ in columns] for r in rows]
    widths = [max([len(h)] + [len(c[i]) for c in cells]) for i, h in enumerate(heads)]
    left = [i == 0 or any(isinstance(r.get(k), str) for r in rows)
            for i, (k, _) in enumerate(columns)]
    lines = []
    if title:
        lines.append(title)

    def join(values):
        return '  '.join(v.ljust(w) if lft else v.rjust(w)
                         for v, w, lft in zip(values, widths, left)).rstrip()

    lines.append(join(heads))
    lines.append('  '.join('-' * w for w in widths))
    lines.extend(join(c) for c in cells)
    return '\n'.join(lines)


def markdown_table(rows, columns):
    """The same table in Markdown."""
    heads = [h for _, h in columns]
    out = ['| ' + ' | '.join(heads) + ' |', '|' + '---|' * len(heads)]
    for r in rows:
        out.append('| ' + ' | '.join(fmt(r.get(k)) for k, _ in columns) + ' |')
    return '\n'.join(out)


def best_of(func, repeats=5, number=1):
    """Minimum wall time (s) of ``number`` calls of ``func`` over ``repeats`` runs."""
    best = float('inf')
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(number):
            func()
        best = min(best, (time.perf_counter() - start) / number)
    return best
