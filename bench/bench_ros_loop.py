"""The ROS loop at a 1 ms internal step (issue 7, part 2); prints a table, writes ros_loop.json.

    python bench/bench_ros_loop.py [--quick] [--window S]

Starts the real executables (simulator, estimator, controller; ``bringup.loop_commands`` /
``Loop``, with PYTHONPATH = this source tree) on a private ROS_DOMAIN_ID (BENCH_DOMAIN_BASE,
default 80, plus 0-17: set it so parallel runs do not share a domain), and an
in-process peer (this script) that subscribes to ``sensors/wheel``, ``command/tyre_pressure``
and ``/diagnostics`` and stamps each arrival with the system clock (the clock the nodes stamp
with: no sim time, real_time_factor 1, one machine). After the controller answers and a 1 s
warm-up, over a window of ``--window`` seconds:

* achieved simulator step rate: Delta ``steps`` / Delta stamp of the simulator's
  /diagnostics (its own counter), and ``overruns`` (ticks that had to drop lag);
* publish period jitter: p50/p99 of the inter-arrival time of ``sensors/wheel`` at the peer;
* end-to-end latency: for every pressure command whose stamp equals a wheel measurement's
  stamp (the controller stamps a command with the estimate it answers, the estimator stamps an
  estimate with its measurement), arrival of the command at the peer minus that stamp
  (p50/p99); split into sensor age (wheel arrival - stamp; includes the simulator's back-dating
  of samples within a batched tick) and estimator + controller (command arrival - wheel
  arrival);
* estimates: rate and valid fraction of ``estimate/sinkage`` (validity flag in vector.z) and
  the estimator's own latency (estimate arrival - wheel arrival, same stamp);
* latency per hop (:func:`hop_split`, its own table): p50/p90/p99 of the sensor age, the
  estimator (the later of a stamp's two estimates), the controller and end to end over the
  stamps answered, and the simulator's own wheel publication age from its /diagnostics;
* CPU per node: Delta (utime + stime) of /proc/<pid>/stat over the window / window, in cores;
  resident memory: VmRSS (and peak VmHWM) from /proc/<pid>/status at the end.

Configurations: the bringup default (pressure plant, pressure actuation, paper_dense_sand,
5 ms timer, 200 Hz sensors), a 500 Hz loop (2 ms timer) and the 1 kHz loop (1 ms timer,
wheel/deflection/load at 1 kHz; the estimates at the estimator's default 200 Hz, then every
stamp's) with the nodes' own main() (node_main: EventsExecutor) under bringup's SCHED_FIFO
priority (``realtime_priority`` 20, the observer's threads too), then the 1 kHz loop with
every node spun by MultiThreadedExecutor and by EventsExecutor (spin_once) through
``bench/run_node.py`` at normal scheduling, the default and the 1 kHz loop at normal
scheduling (``--realtime-priority 0``), and a two-process ping-pong (``bench/pingpong.py``) at
1 kHz per executor. The peer's own CPU is reported: on two cores it competes with the nodes.
A machine that refuses SCHED_FIFO gives the real-time rows an error (the nodes then log
that they run at normal priority).
``--loop-only K ...`` runs only the loop configurations K (0: the default loop).
"""

import argparse
import os
import struct
import subprocess
import sys
import time

_OPENBLAS = os.environ.get('OPENBLAS_NUM_THREADS')   # before common sets its default
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import BENCH_DIR, machine_info, REPO, table, write_result  # noqa: E402

import json  # noqa: E402

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402

from tyre_soil_ros import interfaces as itf  # noqa: E402
from tyre_soil_ros.bringup import Loop, loop_commands, LOOP_REALTIME_PRIORITY  # noqa: E402,E501
from tyre_soil_ros.node_main import set_fifo, set_normal  # noqa: E402

NS = 1_000_000_000
CLK_TCK = os.sysconf('SC_CLK_TCK')
DOMAIN_BASE = int(os.environ.get('BENCH_DOMAIN_BASE', '80'))
LOG_DIR = os.path.join(REPO, 'build', 'bench_logs')
#: Source tree the node processes import (PYTHONPATH): this one, or another checkout's for
#: a before/after (bench/bench_latency_ab.py).
NODE_TREE = [REPO]

#: The 1 kHz loop: simulator timer and measurement streams at 1 ms; the estimator's sensor
#: queues of 20 (sensor_queue_depth: a 20 ms stall).
KHZ = {'update_period_s': 0.001, 'wheel_rate_hz': 1000.0, 'deflection_rate_hz': 1000.0,
       'load_rate_hz': 1000.0, 'estimator': {'sensor_queue_depth': 20}}
#: In between: 2 ms timer, measurement streams at 500 Hz.
HZ500 = {'update_period_s': 0.002, 'wheel_rate_hz': 500.0, 'deflection_rate_hz': 500.0,
         'load_rate_hz': 500.0}
#: The 1 kHz loop with the estimates of every stamp published (the estimator's
#: publish_rate_hz 0; its default publishes them at 200 Hz, every measurement still updating
#: the filter): key 'estimator' holds that node's extra parameters.
KHZ_EVERY = dict(KHZ, estimator={'sensor_queue_depth': 20, 'publish_rate_hz': 0.0})
#: Key 'realtime_priority': every node's parameter (bringup's default,
#: bringup.LOOP_REALTIME_PRIORITY), and the observer's threads under SCHED_FIFO at the same
#: priority (an observer at normal priority, preempted by the nodes, would time their
#: messages late: measured, its sensor age p50 1.0 against 0.26 ms).
REALTIME = {'realtime_priority': LOOP_REALTIME_PRIORITY}
#: The loop configurations (label, executor, extra), K of ``--loop-only K``: the nodes' own
#: main() under bringup's SCHED_FIFO 20 (the loop as bringup starts it), then the same at
#: normal scheduling, and the executors compared at normal scheduling.
LOOP_RUNS = [('default loop (5 ms timer, 200 Hz), main()', 'main', REALTIME),
             ('500 Hz loop (2 ms timer), main()', 'main', dict(HZ500, **REALTIME)),
             ('1 kHz loop (estimates at 200 Hz), main()', 'main', dict(KHZ, **REALTIME)),
             ('1 kHz loop, every stamp estimated out, main()', 'main',
              dict(KHZ_EVERY, **REALTIME)),
             ('1 kHz loop, MultiThreaded, normal scheduling', 'multi', KHZ),
             ('1 kHz loop, Events (spin_once), normal scheduling', 'events', KHZ),
             ('default loop, normal scheduling', 'main', {}),
             ('1 kHz loop (estimates at 200 Hz), normal scheduling', 'main', KHZ)]
#: Estimator cost per stamp by layer, in-process (bench/estimator_cost.py): (label, layer,
#: publish_rate_hz).
COST_LAYERS = [('filter: predict + 2 updates', 'filter', 0.0),
               ('filter, the 2 updates in turn (joint_updates off)', 'filter-in-turn', 0.0),
               ('front end (loop/estimator.py)', 'front', 0.0),
               ('front end around the filter (filter stubbed)', 'front-python', 0.0),
               ('node callbacks, every stamp published', 'node', 0.0),
               ('node callbacks, estimates at 200 Hz', 'node', 200.0),
               ('filter paced at 1 kHz (sleeping between stamps)', 'filter-paced', 0.0),
               ('node callbacks paced at 1 kHz, estimates at 200 Hz', 'node-paced', 200.0),
               ('node all-in over DDS, every stamp published', 'allin', 0.0),
               ('node all-in over DDS, estimates at 200 Hz', 'allin', 200.0),
               ('controller node callbacks (2 estimates, load, force)', 'controller', 0.0)]


def node_env(domain_id):
    """Environment of the node processes: source tree first, private domain, localhost
    discovery. Under ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` rmw_fastrtps gives every
    participant shared memory and UDPv4, discovery by unicast to 127.0.0.1 (it sets the
    transports itself, so ``FASTDDS_BUILTIN_TRANSPORTS`` has no effect: a node's
    /proc/PID/maps lists /dev/shm/fastrtps_* either way), the transports the product runs."""
    env = dict(os.environ)
    if _OPENBLAS is None:
        env.pop('OPENBLAS_NUM_THREADS', None)   # the nodes choose for themselves
    else:
        env['OPENBLAS_NUM_THREADS'] = _OPENBLAS
    path = env.get('PYTHONPATH', '')
    env['PYTHONPATH'] = NODE_TREE[0] + (os.pathsep + path if path else '')
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    env.setdefault('ROS_LOG_DIR', os.path.join(REPO, 'build', 'ros_log'))
    return env


def proc_cpu_s(pid):
    """utime + stime of a process (all threads) in seconds, from /proc/<pid>/stat."""
    with open(f'/proc/{pid}/stat', encoding='ascii') as stream:
        fields = stream.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def proc_memory_mb(pid):
    """(VmRSS, VmHWM) in MB from /proc/<pid>/status."""
    out = {}
    with open(f'/proc/{pid}/status', encoding='ascii') as stream:
        for line in stream:
            key, _, value = line.partition(':')
            if key in ('VmRSS', 'VmHWM'):
                out[key] = int(value.split()[0]) / 1024.0
    return out.get('VmRSS'), out.get('VmHWM')


def slug(text):
    return ''.join(c if c.isalnum() else '_' for c in text).strip('_').lower()


def stamp_ns(stamp):
    return stamp.sec * NS + stamp.nanosec


_STAMP = struct.Struct('<iI')
_F64 = struct.Struct('<d')


def raw_stamp_ns(data):
    """The header stamp (ns) of a serialized stamped message."""
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec * NS + nanosec


class BenchPeer:
    """A node on a private Context with its executor: the bench's in-process observer
    (``events``: rclpy's EventsExecutor, the nodes' own, else SingleThreaded)."""

    def __init__(self, name, domain_id, events=False):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        if events:
            from rclpy.experimental import EventsExecutor
            self.executor = EventsExecutor(context=self.context)
        else:
            self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds, until=None):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if until is not None and until():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return until() if until is not None else True

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


class LoopPeer(BenchPeer):
    """In-process observer of the loop on a private Context: the nodes' executor
    (EventsExecutor) and the measurement-rate topics taken serialized, their stamps read
    from the bytes (the CDR header: stamp.sec, stamp.nanosec after the 4-byte encapsulation),
    so the observer adds as little as it can to what it measures and to the machine's load."""

    def __init__(self, domain_id):
        super().__init__('bench_loop_peer', domain_id, events=True)
        self.wheel, self.command, self.diag, self.estimate = [], [], [], []
        self.est_diag = []
        self.hops = HopRecorder(self.node)
        # The wheel stream with rclpy's sensor-data queue (5), not the nodes' deeper one: an
        # observer that falls behind must drop samples, not time their arrival late.
        for topic, callback, qos in (
                (itf.WHEEL_SENSOR, self._on_wheel, qos_profile_sensor_data),
                (itf.PRESSURE_COMMAND, self._on_command, itf.PRESSURE_COMMAND.qos),
                (itf.ESTIMATE_SINKAGE, self._on_estimate, itf.ESTIMATE_SINKAGE.qos)):
            self.node.create_subscription(topic.type, topic.name, callback, qos, raw=True)
        topic, msg_type, qos = itf.DIAGNOSTICS
        self.node.create_subscription(msg_type, topic, self._on_diag, qos)

    def _on_wheel(self, data):
        self.wheel.append((time.time_ns(), raw_stamp_ns(data)))

    def _on_command(self, data):
        self.command.append((time.time_ns(), raw_stamp_ns(data)))

    def _on_estimate(self, data):
        # The validity flag is vector.z, the message's last float64.
        self.estimate.append((time.time_ns(), raw_stamp_ns(data),
                              int(_F64.unpack_from(data, len(data) - 8)[0] > 0.5)))

    def _on_diag(self, msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if 'achieved_step_rate_hz' in values:
                self.diag.append((stamp_ns(msg.header.stamp), int(values['steps']),
                                  int(values.get('overruns', 0))))
            elif 'wheel_received' in values:
                self.est_diag.append((stamp_ns(msg.header.stamp),
                                      int(values['wheel_received'])
                                      + int(values['deflection_received'])))

    def clear(self):
        self.wheel.clear()
        self.command.clear()
        self.diag.clear()
        self.estimate.clear()
        self.est_diag.clear()
        self.hops.clear()


def percentiles(values, scale=1.0):
    v = np.asarray(values, dtype=float) * scale
    if v.size == 0:
        return None, None
    return float(np.percentile(v, 50)), float(np.percentile(v, 99))


class HopRecorder:
    """The peer's record of ``estimate/deflection`` (arrival ns, stamp ns): with the wheel
    and the sinkage estimate it gives the arrival of the second estimate of a stamp, the one
    the controller answers (its ``deflection`` mode pairs the two). Also the simulator's own
    measure of the sensor hop from /diagnostics: ``wheel_publish_age_mean_ms`` and ``_max_ms``
    (a wheel sample handed to DDS minus its stamp, per diagnostics period; a tree without
    them gives none), which the peer's scheduling does not enter."""

    def __init__(self, node):
        self.deflection = []
        self.publish_age = []                      # (mean ms, max ms) per period
        topic = itf.ESTIMATE_DEFLECTION
        node.create_subscription(topic.type, topic.name, self._on_deflection, topic.qos,
                                 raw=True)
        topic, msg_type, qos = itf.DIAGNOSTICS
        node.create_subscription(msg_type, topic, self._on_diag, qos)

    def _on_deflection(self, data):
        self.deflection.append((time.time_ns(), raw_stamp_ns(data)))

    def _on_diag(self, msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if values.get('wheel_publish_age_mean_ms', 'None') != 'None':
                self.publish_age.append((float(values['wheel_publish_age_mean_ms']),
                                         float(values['wheel_publish_age_max_ms'])))

    def clear(self):
        self.deflection.clear()
        self.publish_age.clear()

    def publish_age_row(self):
        """{'sim_pub_age_mean_ms', 'sim_pub_age_max_ms'} over the periods recorded."""
        if not self.publish_age:
            return {}
        ages = np.asarray(self.publish_age)
        return {'sim_pub_age_mean_ms': float(ages[:, 0].mean()),
                'sim_pub_age_max_ms': float(ages[:, 1].max())}


#: The hops of the end-to-end latency, in order (:func:`hop_split`).
HOPS = ('sensor', 'est', 'ctl', 'e2e')
HOP_QUANTILES = (50, 90, 99)


def hop_split(wheel, sinkage, deflection, command):
    """p50/p90/p99 (ms) of each hop over the stamps the controller answered: ``sensor``
    (wheel arrival at the peer - stamp: the simulator's tick lateness, its steps' compute and
    the publications before the wheel sample, and DDS), ``est`` (arrival of the later of the
    stamp's two estimates, sinkage and deflection, - wheel arrival), ``ctl`` (command arrival
    - that estimate's arrival) and ``e2e`` (command arrival - stamp; the sum of the three).
    ``wheel``, ``command``: (arrival, stamp) arrays, ``sinkage`` (arrival, stamp, valid),
    ``deflection``: (arrival, stamp) pairs.
    The median and p90 move less with the machine's load than p99: a change's gain shows in
    them under load."""
    out = {'hop_stamps': 0}
    defl = {int(s): int(r) for r, s in deflection}
    for r, s, *_ in sinkage:
        if int(s) in defl:
            defl[int(s)] = max(defl[int(s)], int(r))
    wheel_at = {int(s): int(r) for r, s in wheel}
    rows = [(wheel_at[s] - s, defl[s] - wheel_at[s], int(r) - defl[s], int(r) - s)
            for r, s in ((int(r), int(s)) for r, s in command)
            if s in wheel_at and s in defl]
    if not rows:
        return out
    hops = np.asarray(rows, dtype=float) * 1e-6
    out['hop_stamps'] = len(rows)
    for j, name in enumerate(HOPS):
        for q in HOP_QUANTILES:
            out[f'{name}_q{q}_ms'] = float(np.percentile(hops[:, j], q))
    return out


HOP_COLUMNS = [('figure', 'configuration')] + [
    (f'{name}_q{q}_ms', f'{name} p{q}') for name in HOPS for q in HOP_QUANTILES] + [
    ('hop_stamps', 'stamps'), ('sim_pub_age_mean_ms', 'sim pub age mean'),
    ('sim_pub_age_max_ms', 'max')]


#: Soil of the loop (``--soil``; default: bringup's).
SOIL = ['paper_dense_sand']   # the bringup default


def loop_commands_for(executor, extra):
    extra = dict(extra)
    estimator = extra.pop('estimator', {})
    every = ({'realtime_priority': extra.pop('realtime_priority')}
             if 'realtime_priority' in extra else {})
    cmds = loop_commands(soil=SOIL[0], plant='pressure', actuation='pressure',
                         scenario='step', extra={'simulator': {**extra, **every},
                                                 'estimator': {**estimator, **every},
                                                 'controller': every})
    if executor == 'main':
        return cmds
    runner = os.path.join(BENCH_DIR, 'run_node.py')
    return {name: [sys.executable, runner, name, executor, *cmd[1:]]
            for name, cmd in cmds.items()}


def measure_loop(label, executor, extra, domain_id, window_s):
    """Run the three nodes, observe them for ``window_s``; return a row dict."""
    row = {'figure': label, 'executor': executor, 'window_s': window_s}
    env = node_env(domain_id)
    cmds = loop_commands_for(executor, extra)
    loop = Loop(cmds, env=env, log_dir=os.path.join(LOG_DIR, slug(label)))
    peer = LoopPeer(domain_id)
    priority = extra.get('realtime_priority', 0)
    if priority:
        _, refused = set_fifo(priority)     # the observer's threads (its DDS ones included)
        if refused:
            row['error'] = f'realtime_priority {priority} refused: {refused}'
    try:
        loop.start()
        answered = peer.spin_for(30.0, until=lambda: len(peer.command) >= 20
                                 or bool(loop.failed()))
        if not answered or loop.failed():
            row['error'] = ('no commands within 30 s' if answered is False
                            else f'exited: {loop.failed()}')
            return row
        peer.spin_for(1.0)
        peer.clear()
        pids = {n: p.pid for n, p in loop.processes.items()}
        cpu0 = {n: proc_cpu_s(pid) for n, pid in pids.items()}
        own0 = time.process_time()
        t0 = time.monotonic()
        peer.spin_for(window_s)
        wall = time.monotonic() - t0
        cpu1 = {n: proc_cpu_s(pid) for n, pid in pids.items()}
        own1 = time.process_time()
        memory = {n: proc_memory_mb(pid) for n, pid in pids.items()}
        dead = loop.failed()
    finally:
        peer_data = (list(peer.wheel), list(peer.command), list(peer.diag),
                     list(peer.estimate))
        hop_data = list(peer.hops.deflection)
        row.update(peer.hops.publish_age_row())
        est_diag = np.asarray(peer.est_diag, dtype=np.int64).reshape(-1, 2)
        peer.close()
        loop.stop()
        if priority:
            set_normal()                # the observer's threads, after the run
    if dead:
        row['error'] = f'exited during the window: {dead}'
    wheel, command, diag, estimate = (np.asarray(d, dtype=np.int64).reshape(-1, w)
                                      for d, w in zip(peer_data, (2, 2, 3, 3)))
    for name in pids:
        row[f'cpu_{name}'] = (cpu1[name] - cpu0[name]) / wall
        row[f'rss_{name}_mb'], row[f'hwm_{name}_mb'] = memory[name]
    row['cpu_nodes'] = sum(row[f'cpu_{n}'] for n in pids)
    row['cpu_peer'] = (own1 - own0) / wall
    row['rss_max_mb'] = max(row[f'rss_{n}_mb'] for n in pids)
    if len(diag) >= 2:
        row['step_rate_hz'] = float((diag[-1, 1] - diag[0, 1])
                                    / ((diag[-1, 0] - diag[0, 0]) / NS))
        row['overruns'] = int(diag[-1, 2] - diag[0, 2])
    if len(wheel) >= 2:
        period = np.diff(wheel[:, 0]) / 1e6
        row['period_p50_ms'], row['period_p99_ms'] = percentiles(period)
        row['stamp_period_ms'] = float(np.median(np.diff(wheel[:, 1])) / 1e6)
        row['wheel_rate_hz'] = len(wheel) / wall
        row['sensor_age_p50_ms'], row['sensor_age_p99_ms'] = percentiles(
            wheel[:, 0] - wheel[:, 1], 1e-6)
    if len(est_diag) >= 2 and 'step_rate_hz' in row:
        # Position measurements the estimator's callbacks took per second, against the two
        # streams' rate (wheel_rate_hz of the configuration per 1 kHz of simulated steps).
        taken = (est_diag[-1, 1] - est_diag[0, 1]) / ((est_diag[-1, 0] - est_diag[0, 0]) / NS)
        due = 2.0 * extra.get('wheel_rate_hz', 200.0) * row['step_rate_hz'] / 1000.0
        row['processed_fraction'] = float(taken / due)
        row['est_us_per_measurement'] = float(1e6 * row['cpu_estimator'] / taken)
    arrival = {int(s): int(r) for r, s in wheel}
    matched = [(int(r), int(s), arrival[int(s)]) for r, s in command if int(s) in arrival]
    row['estimate_rate_hz'] = len(estimate) / wall
    row['estimate_valid_fraction'] = float(estimate[:, 2].mean()) if len(estimate) else None
    est = [(int(r), arrival[int(s)]) for r, s, _ in estimate if int(s) in arrival]
    row['estimated_fraction'] = len(est) / max(len(wheel), 1)
    if est:
        e = np.asarray(est, dtype=np.int64)
        row['est_p50_ms'], row['est_p99_ms'] = percentiles(e[:, 0] - e[:, 1], 1e-6)
    row['commands'] = len(command)
    # Commands stamped otherwise: the controller's safe state / watchdog (stamped "now").
    row['unmatched_command_rate_hz'] = (len(command) - len(matched)) / wall
    row['answered_fraction'] = len(matched) / max(len(wheel), 1)
    if matched:
        m = np.asarray(matched, dtype=np.int64)
        row['e2e_p50_ms'], row['e2e_p99_ms'] = percentiles(m[:, 0] - m[:, 1], 1e-6)
        row['loop_p50_ms'], row['loop_p99_ms'] = percentiles(m[:, 0] - m[:, 2], 1e-6)
    row.update(hop_split(wheel, estimate, hop_data, command))
    return row


def measure_pingpong(executor, domain_id, window_s, rate_hz=1000.0):
    """Two processes of bench/pingpong.py; return a row dict."""
    env = node_env(domain_id)
    script = os.path.join(BENCH_DIR, 'pingpong.py')
    pong = subprocess.Popen([sys.executable, script, 'pong', executor], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    row = {'figure': f'ping-pong 1 kHz, {executor}', 'executor': executor}
    try:
        time.sleep(0.5)
        warmup = 2.0
        ping = subprocess.Popen([sys.executable, script, 'ping', executor, '--rate',
                                 str(rate_hz), '--warmup', str(warmup), '--duration',
                                 str(window_s)], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, start_new_session=True, text=True)
        time.sleep(warmup + 1.0)
        c0, t0 = proc_cpu_s(pong.pid), time.monotonic()
        try:
            out, _ = ping.communicate(timeout=window_s + 30.0)
        except subprocess.TimeoutExpired:
            os.killpg(ping.pid, 9)
            ping.wait()
            row['error'] = 'ping timed out'
            return row
        c1, t1 = proc_cpu_s(pong.pid), time.monotonic()
        lines = [line for line in out.splitlines() if line.startswith('{')]
        if not lines:
            row['error'] = f'ping printed nothing (exit {ping.returncode})'
            return row
        data = json.loads(lines[-1])
        row.update(data)
        row['cpu_pong'] = (c1 - c0) / (t1 - t0)
        row['e2e_p50_ms'] = data.get('rtt_p50_us', float('nan')) / 1e3
        row['e2e_p99_ms'] = data.get('rtt_p99_us', float('nan')) / 1e3
        row['cpu_nodes'] = data['ping_cpu_fraction'] + row['cpu_pong']
        row['lost_fraction'] = 1.0 - data['received'] / max(data['sent'], 1)
    finally:
        try:
            os.killpg(pong.pid, 2)
            pong.wait(5.0)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            pass
        try:
            os.killpg(pong.pid, 9)
        except ProcessLookupError:
            pass
        pong.wait()
    return row


LOOP_COLUMNS = [('figure', 'configuration'), ('step_rate_hz', 'steps/s'),
                ('overruns', 'overruns'), ('period_p50_ms', 'period p50 ms'),
                ('period_p99_ms', 'p99 ms'), ('e2e_p50_ms', 'e2e p50 ms'),
                ('e2e_p99_ms', 'e2e p99 ms'), ('est_p99_ms', 'est p99 ms'),
                ('loop_p99_ms', 'est+ctl p99 ms'), ('estimated_fraction', 'estimated'),
                ('processed_fraction', 'processed'),
                ('est_us_per_measurement', 'est us/meas'),
                ('estimate_valid_fraction', 'valid'), ('answered_fraction', 'answered'),
                ('cpu_simulator', 'CPU sim'),
                ('cpu_estimator', 'CPU est'), ('cpu_controller', 'CPU ctl'),
                ('cpu_nodes', 'CPU total'), ('rss_max_mb', 'max RSS MB'),
                ('cpu_peer', 'CPU peer')]
PING_COLUMNS = [('figure', 'configuration'), ('timer_rate_hz', 'timer Hz'),
                ('rtt_p50_us', 'RTT p50 us'), ('rtt_p99_us', 'RTT p99 us'),
                ('lost_fraction', 'lost'), ('ping_cpu_fraction', 'CPU ping'),
                ('cpu_pong', 'CPU pong')]


COST_COLUMNS = [('figure', 'layer'), ('us_per_stamp', 'us/stamp (least disturbed batch)'),
                ('us_per_measurement', 'us/position measurement'),
                ('us_median', 'median batch us'), ('processed', 'taken (all-in)')]


def measure_costs(quick, tree):
    """The estimator's CPU per stamp by layer (bench/estimator_cost.py in fresh processes
    on ``tree``): the least disturbed of 3 runs x 5 batches of 1000 stamps."""
    env = node_env(DOMAIN_BASE + 15)
    env['PYTHONPATH'] = tree
    rows = []
    for label, layer, rate in COST_LAYERS:
        means, taken = [], []
        for _ in range(1 if quick else 3):
            proc = subprocess.run([sys.executable, os.path.join(BENCH_DIR, 'estimator_cost.py'),
                                   layer, '--rate', str(rate)], env=env, cwd=REPO,
                                  capture_output=True, text=True, timeout=300)
            lines = [ln for ln in proc.stdout.splitlines() if ln.startswith('{')]
            if proc.returncode or not lines:
                rows.append({'figure': label, 'error': (proc.stderr.strip()[-200:]
                                                        or f'exit {proc.returncode}')})
                break
            result = json.loads(lines[-1])
            means += result['us_per_stamp']
            if 'processed' in result:
                taken.append(result['processed'])
        else:
            best = min(means)
            rows.append({'figure': label, 'us_per_stamp': best,
                         'us_per_measurement': None if layer == 'controller' else best / 2,
                         'us_median': float(np.median(means)),
                         'processed': max(taken) if taken else None})
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='short windows, fewer runs')
    parser.add_argument('--window', type=float, default=None, help='window per run (s)')
    parser.add_argument('--soil', default=SOIL[0], help='soil profile of the loop')
    parser.add_argument('--tree', default=REPO, help='source tree whose estimator cost is '
                        'measured (another checkout for a before/after)')
    parser.add_argument('--cost-only', action='store_true', help='only the in-process cost '
                        '(writes ros_loop_cost.json, or ros_loop_cost_other_tree.json with '
                        '--tree)')
    parser.add_argument('--loop-only', type=int, nargs='*', default=None, metavar='K',
                        help='only the loop runs K (0: the default loop; all without K), '
                        'no cost layers or ping-pong; writes no JSON')
    args = parser.parse_args(argv)
    SOIL[0] = args.soil
    window = args.window or (4.0 if args.quick else 12.0)
    runs = LOOP_RUNS
    if args.quick:
        runs = [runs[0], runs[2], runs[3], runs[6]]
    info = machine_info()
    if args.loop_only is not None:
        chosen = args.loop_only or range(len(runs))
        rows = [measure_loop(runs[k][0], runs[k][1], runs[k][2], DOMAIN_BASE + k, window)
                for k in chosen]
        print(table(rows, LOOP_COLUMNS, title=f'ROS loop (load at the end '
                                              f'{os.getloadavg()[0]:.1f})'))
        for r in rows:
            if 'error' in r:
                print(f'  {r["figure"]}: ERROR {r["error"]}')
        print(table(rows, HOP_COLUMNS, title='Latency per hop (ms; hop_split)'))
        return
    cost_rows = measure_costs(args.quick, args.tree)
    print(table(cost_rows, COST_COLUMNS, title='Estimator (and controller) CPU per 1 kHz stamp '
                '(2 position measurements, a load, a force), in-process, this thread\'s CPU; '
                f'load {os.getloadavg()[0]:.1f} at the end'))
    print()
    if args.cost_only:
        own = os.path.realpath(args.tree) == os.path.realpath(REPO)
        path = write_result('ros_loop_cost' if own else 'ros_loop_cost_other_tree', cost_rows,
                            columns=COST_COLUMNS, tree='this tree' if own else '--tree')
        print(f'wrote {path}')
        return
    rows = []
    for i, (label, executor, extra) in enumerate(runs):
        print(f'... {label}', file=sys.stderr, flush=True)
        rows.append(measure_loop(label, executor, extra, DOMAIN_BASE + i, window))
    ping_rows = []
    for j, executor in enumerate(('single', 'multi', 'events')):
        print(f'... ping-pong {executor}', file=sys.stderr, flush=True)
        ping_rows.append(measure_pingpong(executor, DOMAIN_BASE + 10 + j,
                                          window / 2 if not args.quick else 3.0))
    print(table(rows, LOOP_COLUMNS, title=f'ROS loop ({info["cpus"]} CPUs, '
                                          f'{info["cpu_model"]}, load '
                                          f'{info["load_average_1_5_15"]})'))
    for r in rows + ping_rows:
        if 'error' in r:
            print(f'  {r["figure"]}: ERROR {r["error"]}')
    print()
    print(table(rows, HOP_COLUMNS, title='Latency per hop (ms; hop_split)'))
    print()
    print(table(ping_rows, PING_COLUMNS, title='Executor ping-pong (two processes, 1 kHz)'))
    path = write_result('ros_loop', rows, pingpong=ping_rows, costs=cost_rows,
                        columns=LOOP_COLUMNS,
                        ping_columns=PING_COLUMNS, window_s=window,
                        targets={'cpu_nodes': '< 1 core', 'e2e_p99_ms': '< 3',
                                 'rss_max_mb': '< 150'})
    print(f'wrote {path}')


if __name__ == '__main__':
    main()
