"""The vehicle's ROS loop: CPU and memory of a 4x4 and a 6x6 per process layout and rate.

    python bench/bench_vehicle_ros.py [--quick] [--window S] [--only LABEL,...]

Starts the real executables on a private ROS_DOMAIN_ID (``BENCH_DOMAIN_BASE`` + 20..39;
default base 80) with this source tree first on PYTHONPATH, and an in-process peer that
subscribes to every wheel's ``estimate/sinkage`` and ``command/tyre_pressure`` and to
``/diagnostics``. After every wheel has been commanded and a 2 s warm-up, over ``--window``
seconds it measures:

* CPU per process: Delta (utime + stime) of /proc/<pid>/stat over the window, in cores, and
  their sum (the figure the vehicle must keep below 1.5 cores on 2 cores);
* resident memory: VmRSS per process at the end, and the sum;
* ``CPU at 1 kHz``: the total scaled by 1000 / the achieved step rate, the CPU the loop
  would take in real time when the shared machine starves it;
* the loop: each simulator's achieved step rate (its /diagnostics ``steps``, the lowest
  wheel's), the estimates and the commands per wheel per second (the lowest wheel's), and
  the estimators' processed fraction (position measurements taken / due).

Layouts (doc/vehicle_nodes.md says which one the vehicle uses and why):

* ``per-wheel processes``: three processes per wheel (simulator, estimator, planner), the
  single-wheel bringup repeated in /wheel_<id> namespaces: the reference;
* ``hosted``: ``vehicle_host`` per role, three processes for the whole vehicle, each node
  in its wheel's namespace on one executor (events unless said);
* ``vehicle``: the layout of ``bringup --vehicle`` (``vehicle_simulator``: the wheels'
  simulator nodes stepped together with the shared compressor; ``vehicle_host --role
  estimator``; ``vehicle_planner``: one node for the vehicle), on the demo route from
  ``ROUTE_START_S``, at the vehicle's rates (its simulator's defaults).

Rates: ``default`` is the single-wheel default (1 ms plant step batched every 5 ms; wheel,
deflection and load at 200 Hz, pressure and truth 100 Hz, speed 50 Hz); ``vehicle`` the
rates the vehicle runs at (``VEHICLE_RATES``). The machine is shared: the load average is
printed with the table and stored in the JSON (bench/results/vehicle_ros.json).
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from bench_ros_loop import (BenchPeer, LOG_DIR, node_env, proc_cpu_s, proc_memory_mb,  # noqa: E402
                            slug, stamp_ns)
from common import machine_info, table, write_result  # noqa: E402


from tyre_soil_ros import interfaces as itf  # noqa: E402
from tyre_soil_ros.bringup import (find_executable, Loop, node_command,  # noqa: E402
                                   vehicle_commands)
from tyre_soil_ros.schemas.vehicle_simulator import (SCHEMA as VEHICLE_SCHEMA,  # noqa: E402
                                                     WHEEL_RATES)
from tyre_soil_ros.vehicle_host import wheel_namespace  # noqa: E402

NS = 1_000_000_000
DOMAIN_BASE = int(os.environ.get('BENCH_DOMAIN_BASE', '80')) + 20
WHEELS = {'4x4': ('fl', 'fr', 'rl', 'rr'), '6x6': ('fl', 'fr', 'ml', 'mr', 'rl', 'rr')}

#: The simulator's single-wheel defaults (schemas/simulator.py), named for the table.
DEFAULT_RATES = {}
#: The vehicle's rates (the vehicle simulator's defaults, schemas/vehicle_simulator.py): the
#: plant still steps at 1 ms, in batches of 20 ms; wheel, deflection and load at 50 Hz,
#: pressure and speed 20 Hz, truth 10 Hz.
VEHICLE_RATES = {'update_period_s': 0.02,
                 **{p.name: p.default for p in VEHICLE_SCHEMA if p.name in WHEEL_RATES}}
#: Every wheel's plant: the planner's case (pressure plant and actuation, moving at 8 m/s).
SIM_COMMON = {'plant': 'pressure', 'actuation': 'pressure', 'soil_profile': 'paper_dense_sand',
              'load_scenario': 'constant', 'speed_mps': 8.0}


def _assignments(values):
    return [f'{k}={_yaml(v)}' for k, v in values.items()]


def _yaml(value):
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return f"'{value}'"
    return repr(value)


def per_wheel_commands(wheels, rates):
    """Three processes per wheel: the single-wheel nodes in /wheel_<id>."""
    cmds = {}
    for wheel in wheels:
        ns = wheel_namespace(wheel)
        cmds[f'simulator_{wheel}'] = node_command('simulator', {**SIM_COMMON, **rates}, ns)
        cmds[f'estimator_{wheel}'] = node_command('estimator', {}, ns)
        cmds[f'planner_{wheel}'] = node_command('planner', {}, ns)
    return cmds


def hosted_commands(wheels, rates, executor='events'):
    """One vehicle_host per role: three processes for the vehicle."""
    host = find_executable('vehicle_host')
    base = [host, '--wheels', ','.join(wheels), '--executor', executor]
    sim = [arg for item in _assignments({**SIM_COMMON, **rates}) for arg in ('--param', item)]
    return {'simulator': base + ['--role', 'simulator', *sim],
            'estimator': base + ['--role', 'estimator'],
            'planner': base + ['--role', 'planner']}


class VehiclePeer(BenchPeer):
    """In-process observer of every wheel on a private Context."""

    def __init__(self, domain_id, wheels):
        super().__init__('bench_vehicle_peer', domain_id)
        self.wheels = wheels
        self.estimates = {w: 0 for w in wheels}
        self.commands = {w: 0 for w in wheels}
        self.diag = []
        for wheel in wheels:
            ns = wheel_namespace(wheel)
            topic = itf.ESTIMATE_SINKAGE
            self.node.create_subscription(topic.type, f'{ns}/{topic.name}',
                                          lambda _m, w=wheel: self._count(self.estimates, w),
                                          topic.qos)
            topic = itf.PRESSURE_COMMAND
            self.node.create_subscription(topic.type, f'{ns}/{topic.name}',
                                          lambda _m, w=wheel: self._count(self.commands, w),
                                          topic.qos)
        topic = itf.DIAGNOSTICS
        self.node.create_subscription(topic.type, topic.name, self._on_diag, topic.qos)

    @staticmethod
    def _count(store, wheel):
        store[wheel] += 1

    def _on_diag(self, msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            self.diag.append((stamp_ns(msg.header.stamp), status.hardware_id, values))

    def clear(self):
        for store in (self.estimates, self.commands):
            for wheel in store:
                store[wheel] = 0
        self.diag.clear()


def _rate(diag, key, match):
    """{hardware_id: Delta value / Delta stamp} of a counter in /diagnostics."""
    first, last = {}, {}
    for stamp, hw, values in diag:
        if key not in values or not match(values):
            continue
        first.setdefault(hw, (stamp, float(values[key])))
        last[hw] = (stamp, float(values[key]))
    out = {}
    for hw, (s0, v0) in first.items():
        s1, v1 = last[hw]
        if s1 > s0:
            out[hw] = (v1 - v0) / ((s1 - s0) / NS)
    return out


def measure(label, cmds, wheels, domain_id, window_s, position_rate_hz):
    """Run ``cmds``, observe for ``window_s``; return a row dict."""
    row = {'figure': label, 'processes': len(cmds), 'wheels': len(wheels),
           'window_s': window_s}
    loop = Loop(cmds, env=node_env(domain_id), log_dir=os.path.join(LOG_DIR, slug(label)))
    peer = VehiclePeer(domain_id, wheels)
    try:
        loop.start()
        closed = peer.spin_for(90.0, until=lambda: min(peer.commands.values()) >= 5
                               or bool(loop.failed()))
        if not closed or loop.failed():
            row['error'] = ('not every wheel commanded within 90 s' if not loop.failed()
                            else f'exited: {loop.failed()}')
            return row
        peer.spin_for(2.0)
        peer.clear()
        pids = {n: p.pid for n, p in loop.processes.items()}
        cpu0 = {n: proc_cpu_s(pid) for n, pid in pids.items()}
        load0 = os.getloadavg()[0]
        t0 = time.monotonic()
        peer.spin_for(window_s)
        wall = time.monotonic() - t0
        cpu1 = {n: proc_cpu_s(pid) for n, pid in pids.items()}
        memory = {n: proc_memory_mb(pid)[0] for n, pid in pids.items()}
        dead = loop.failed()
        estimates, commands = dict(peer.estimates), dict(peer.commands)
        diag = list(peer.diag)
    finally:
        peer.close()
        loop.stop()
    if dead:
        row['error'] = f'exited during the window: {dead}'
    cpu = {n: (cpu1[n] - cpu0[n]) / wall for n in pids}
    row['cpu'] = cpu
    row['cpu_total'] = sum(cpu.values())
    row['rss_mb'] = memory
    row['rss_total_mb'] = sum(memory.values())
    row['load_average_1'] = load0
    steps = _rate(diag, 'steps', lambda v: 'achieved_step_rate_hz' in v)
    row['step_rate_min_hz'] = min(steps.values()) if steps else None
    wheel = _rate(diag, 'wheel_received', lambda v: True)
    deflection = _rate(diag, 'deflection_received', lambda v: True)
    taken = {hw: rate + deflection.get(hw, 0.0) for hw, rate in wheel.items()}
    due = 2.0 * position_rate_hz * (row['step_rate_min_hz'] or 1000.0) / 1000.0
    row['processed_min'] = min(taken.values()) / due if taken else None
    if row['step_rate_min_hz']:
        # The CPU the loop would take in real time: the machine is shared, and a starved
        # simulator steps slower than 1 kHz (then every node has less to do).
        row['cpu_real_time'] = row['cpu_total'] * 1000.0 / row['step_rate_min_hz']
    row['estimate_rate_min_hz'] = min(estimates.values()) / wall
    row['command_rate_min_hz'] = min(commands.values()) / wall
    return row


COLUMNS = [('figure', 'configuration'), ('processes', 'procs'), ('cpu_total', 'CPU cores'),
           ('cpu_real_time', 'CPU at 1 kHz'), ('rss_total_mb', 'RSS MB'),
           ('step_rate_min_hz', 'min steps/s'),
           ('processed_min', 'min processed'), ('estimate_rate_min_hz', 'min est Hz'),
           ('command_rate_min_hz', 'min cmd Hz'), ('load_average_1', 'load 1 min')]


#: Where the vehicle layout starts on the demo route: 30 s in, braking from 50 to 10 km/h
#: onto the loose sand (the front axle reaches it at 31.7 s), so the pressures move.
ROUTE_START_S = 30.0


def runs(quick):
    """(label, commands, wheels, position rate) of every configuration."""
    out = []
    for name, wheels in WHEELS.items():
        out.append((f'{name}, vehicle (bringup --vehicle)',
                    vehicle_commands(f'feda_{name}', 'demo_route',
                                     route_start_s=ROUTE_START_S), wheels,
                    VEHICLE_RATES['wheel_rate_hz']))
        for rates_name, rates in (('default', DEFAULT_RATES), ('vehicle', VEHICLE_RATES)):
            position = rates.get('wheel_rate_hz', 200.0)
            out.append((f'{name}, hosted (events), {rates_name} rates',
                        hosted_commands(wheels, rates), wheels, position))
        if name == '4x4':
            out.append((f'{name}, hosted (single), vehicle rates',
                        hosted_commands(wheels, VEHICLE_RATES, 'single'), wheels, 50.0))
            out.append((f'{name}, per-wheel processes, vehicle rates',
                        per_wheel_commands(wheels, VEHICLE_RATES), wheels, 50.0))
    if quick:
        out = [r for r in out if 'bringup --vehicle' in r[0]]
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='the vehicle layout only')
    parser.add_argument('--window', type=float, default=None, help='window per run (s)')
    parser.add_argument('--only', default=None,
                        help='substrings of the configurations to run, separated by ;')
    args = parser.parse_args(argv)
    window = args.window or (6.0 if args.quick else 15.0)
    info = machine_info()
    rows = []
    for i, (label, cmds, wheels, position) in enumerate(runs(args.quick)):
        if args.only and not any(s.strip() in label for s in args.only.split(';')):
            continue
        print(f'... {label}', file=sys.stderr, flush=True)
        rows.append(measure(label, cmds, wheels, DOMAIN_BASE + i, window, position))
    print(table(rows, COLUMNS, title=f'Vehicle ROS loop ({info["cpus"]} CPUs, '
                                     f'{info["cpu_model"]}, load '
                                     f'{info["load_average_1_5_15"]})'))
    for r in rows:
        if 'error' in r:
            print(f'  {r["figure"]}: ERROR {r["error"]}')
        elif r.get('cpu'):
            print(f'  {r["figure"]}: ' + ', '.join(f'{n} {c:.2f}' for n, c in r['cpu'].items())
                  + ' cores; ' + ', '.join(f'{n} {m:.0f}' for n, m in r['rss_mb'].items())
                  + ' MB')
    path = write_result('vehicle_ros', rows, columns=COLUMNS, window_s=window,
                        targets={'cpu_total': '< 1.5 cores (4x4)'})
    print(f'wrote {path}')


if __name__ == '__main__':
    main()
