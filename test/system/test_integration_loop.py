"""Topic-level integration tests: the three real executables over real DDS.

Every test starts its own processes on its own ROS_DOMAIN_ID with localhost discovery, bounds
its time, and kills the process groups at the end (Loop.stop / NodeProcess.stop).
"""

import array
import math
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from repo_paths import repo_path
from ros_helpers import deep, NodeProcess, Peer, REACT_TIMEOUT_S, ros_env, START_TIMEOUT_S
from tyre_soil_ros import interfaces as itf
from tyre_soil_ros.bringup import Loop, loop_commands
from tyre_soil_ros.core.params import FEDA
from tyre_soil_ros.core.soil import identify

# The longest test runs two loops of 18 s of sim time, each with START_TIMEOUT_S to start and
# at most four times real time to run (ros_helpers: the timeouts from measured start-up).
RUN_S = 18.0
pytestmark = [pytest.mark.ros,
              pytest.mark.timeout(2 * (4 * RUN_S + START_TIMEOUT_S) + 2 * REACT_TIMEOUT_S)]

F = 16_929.0


def start_loop(domain_id, tmp_path, name='loop', **kwargs):
    env = ros_env(domain_id)
    return Loop(loop_commands(**kwargs), env=env, log_dir=str(tmp_path / name)).start()


def wait_for(peer, predicate, timeout, what, loop=None):
    ok = peer.spin_until(lambda: predicate() or (loop is not None and loop.failed()), timeout)
    if loop is not None and loop.failed():
        pytest.fail(f'{loop.failed()} exited; logs in {loop.log_dir}')
    assert ok and predicate(), f'timed out waiting for {what}'


def stamp_s(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def set_params(peer, node, params, timeout=REACT_TIMEOUT_S):
    client = AsyncParameterClient(peer.node, node)
    assert client.wait_for_services(timeout_sec=timeout), f'{node} parameter services'
    future = client.set_parameters(params)
    peer.spin_until(future.done, timeout)
    assert future.done(), f'set_parameters on {node} timed out'
    return future.result().results


# Documented topics: (spec, nominal rate Hz in the default configuration, value check).
# The linear model has no loss of contact: the force controller's transient on dense sand can
# lift the wheel above its unloaded position (negative Zw, negative deflection by some cm).
DOCUMENTED = [
    (itf.WHEEL_SENSOR, 200.0, lambda m: -0.1 < m.position[0] < 0.6),
    (itf.DEFLECTION_SENSOR, 200.0, lambda m: -0.05 < m.position[0] < 0.2),
    (itf.LOAD_SENSOR, 200.0, lambda m: -500.0 < m.wrench.force.z < 2 * F),
    (itf.PRESSURE_SENSOR, 100.0, lambda m: 50e3 < m.fluid_pressure < 800e3),
    (itf.TRUTH_STATE, 100.0, lambda m: list(m.name) == list(itf.MASS_NAMES)),
    (itf.TRUTH_SINKAGE, 100.0, lambda m: -0.05 < m.vector.x < 0.5),
    (itf.TRUTH_DEFLECTION, 100.0, lambda m: -0.05 < m.vector.x < 0.2),
    (itf.TRUTH_STIFFNESS, 100.0, lambda m: 1e4 < m.vector.x < 1e9),
    (itf.TRUTH_PRESSURE, 100.0, lambda m: 50e3 < m.fluid_pressure < 800e3),
    (itf.ESTIMATE_SINKAGE, 200.0, lambda m: -0.1 < m.vector.x < 0.6 and m.vector.y >= 0),
    (itf.ESTIMATE_DEFLECTION, 200.0, lambda m: -0.05 < m.vector.x < 0.2 and m.vector.y >= 0),
    (itf.ESTIMATE_STIFFNESS, 200.0, lambda m: 1e3 < m.vector.x < 1e10 and m.vector.y >= 0),
    (itf.ESTIMATE_STATE, 200.0, lambda m: list(m.name) == list(itf.MASS_NAMES)),
    (itf.FORCE_COMMAND, 200.0, lambda m: abs(m.wrench.force.z) <= 50e3),
    (itf.PRESSURE_COMMAND, 200.0, lambda m: 100e3 <= m.fluid_pressure <= 700e3),
    (itf.CONTROLLER_STATE, 200.0, lambda m: m.name[0] == 'error'),
    (itf.DIAGNOSTICS, None, lambda m: len(m.status) >= 1),
]


def finite(msg):
    """Every float in a message (recursively) is finite."""
    values = []

    def walk(obj):
        if isinstance(obj, float):
            values.append(obj)
        elif isinstance(obj, (list, tuple, np.ndarray, array.array)):
            for item in obj:
                walk(item)
        elif hasattr(obj, 'get_fields_and_field_types'):
            for field in obj.get_fields_and_field_types():
                walk(getattr(obj, field))
    walk(msg)
    return all(math.isfinite(v) for v in values)


def test_every_documented_topic_type_rate_and_values(domain_id, tmp_path):
    with Peer(domain_id) as peer:
        # Deep reader queues (ros_helpers.deep): with the topics' depth of 5-10 the Peer
        # measured its own queue overflowing, 17 Hz of the wheel sensor's 200 at a load
        # average of 14.
        stores = {spec[0]: peer.collect(spec[0], spec[1], deep(spec[2]))
                  for spec, _, _ in DOCUMENTED}
        loop = start_loop(domain_id, tmp_path, soil='paper_dense_sand', plant='paper',
                          actuation='force', scenario='step')
        try:
            wait_for(peer, lambda: all(stores[s[0]] for s, _, _ in DOCUMENTED), START_TIMEOUT_S,
                     'every documented topic', loop)
            for store in stores.values():
                store.clear()
            peer.spin_for(5.0)
        finally:
            loop.stop()
    for spec, rate, check in DOCUMENTED:
        msgs = stores[spec[0]]
        assert msgs, spec[0]
        assert all(finite(m) for m in msgs), f'{spec[0]}: non-finite value'
        bad = [m for m in msgs if not check(m)]
        assert not bad, f'{spec[0]}: out of its plausible range: {bad[0]}'
        if rate is None:
            continue
        stamps = np.array([stamp_s(m) for m in msgs])
        span = stamps.max() - stamps.min()
        measured = (len(msgs) - 1) / span if span > 0 else 0.0
        # Rates in stamp time: within 15 % of the documented default for what the simulator
        # publishes reliably; best-effort sensor topics may drop samples when the machine is
        # loaded: 35 %. What is computed from them (one estimate per sensor stamp the
        # estimator took, one command per estimate pair) is as fast as the estimator gets
        # through, a benchmark figure (bench/bench_ros_loop.py), not a property of the code:
        # seen 76 Hz of 200 with a CPU hog at load 12. Here: never more than the documented
        # rate (one output per sample), and not below a quarter of it (a wrong divider or a
        # timer-driven publisher at a few Hz).
        downstream = spec in (itf.ESTIMATE_SINKAGE, itf.ESTIMATE_DEFLECTION,
                              itf.ESTIMATE_STIFFNESS, itf.ESTIMATE_STATE, itf.FORCE_COMMAND,
                              itf.PRESSURE_COMMAND, itf.CONTROLLER_STATE)
        if downstream:
            assert 0.25 * rate <= measured <= 1.15 * rate, f'{spec[0]}: {measured:.1f} Hz'
            continue
        tol = 0.35 if spec[2] is itf.SENSOR else 0.15
        assert measured == pytest.approx(rate, rel=tol), f'{spec[0]}: {measured:.1f} Hz'


def collect_run(domain_id, tmp_path, name, duration_s, **kwargs):
    """Ground-truth sinkage, deflection, pressure and estimated stiffness of one run."""
    with Peer(domain_id) as peer:
        sink, press, stiff, stiff_true = (peer.collect(t[0], t[1], deep(t[2])) for t in (
            itf.TRUTH_SINKAGE, itf.TRUTH_PRESSURE, itf.ESTIMATE_STIFFNESS, itf.TRUTH_STIFFNESS))
        loop = start_loop(domain_id, tmp_path, name=name, **kwargs)
        try:
            # The estimates too: a starved estimator falls behind the simulated time, and
            # the run stopped when the truth got there left its last 2 s without estimates
            # (seen, the tail mean of none: nan).
            wait_for(peer, lambda: sink and stamp_s(sink[-1]) >= duration_s and stiff and
                     stamp_s(stiff[-1]) >= duration_s, 4 * duration_s + START_TIMEOUT_S,
                     f'{duration_s} s of simulated time, truth and estimates', loop)
        finally:
            loop.stop()

    def series(store, value):
        return (np.array([stamp_s(m) for m in store]), np.array([value(m) for m in store]))
    return {'sinkage': series(sink, lambda m: m.vector.x),
            'pressure': series(press, lambda m: m.fluid_pressure / 1e3),
            'stiffness': series(stiff, lambda m: m.vector.x),
            'stiffness_true': series(stiff_true, lambda m: m.vector.x)}


def tail_mean(series, t_end, window=2.0):
    t, v = series
    sel = (t > t_end - window) & (t <= t_end)
    return float(v[sel].mean())


# A fast CTIS for the test (1 s lag, 100 kPa/s) so the pressure settles in a few seconds.
FAST_CTIS = {'ctis_time_constant_s': 1.0, 'ctis_max_rate_kpa_per_s': 100.0}


def test_closed_loop_lowers_steady_sinkage_and_tracks_terrain(domain_id, tmp_path, profiles):
    """Pressure plant, loose sand: the active loop deflates the tyre and the steady sinkage
    falls to the Bekker sinkage of the patch at the final pressure; a terrain change to dense
    sand is tracked by the estimator."""
    common = dict(soil='paper_loose_sand', plant='pressure', scenario='step',
                  terrain=['12.0:paper_dense_sand'], sim_time=True)
    extra = {'simulator': dict(FAST_CTIS), 'controller': {'pressure_rate_kpa_per_s': 100.0}}
    passive = collect_run(domain_id, tmp_path, 'passive', RUN_S, actuation='none',
                          extra=extra, **common)
    active = collect_run(domain_id, tmp_path, 'active', RUN_S, actuation='pressure',
                         extra=extra, **common)
    loose = profiles['paper_loose_sand']
    p_sink, a_sink = tail_mean(passive['sinkage'], 12.0), tail_mean(active['sinkage'], 12.0)
    p_final = tail_mean(active['pressure'], 12.0)
    assert p_sink == pytest.approx(identify(loose, FEDA).sinkage_m, rel=0.05)
    # Active: lower pressure, and the sinkage of the Bekker patch at that pressure (+-5 %).
    assert p_final < 200.0
    assert a_sink == pytest.approx(identify(loose, FEDA, p_final).sinkage_m, rel=0.05)
    assert a_sink < 0.85 * p_sink
    # Terrain change at 12 s: the estimated soil stiffness follows the truth within 10 %.
    for run in (passive, active):
        k_est = tail_mean(run['stiffness'], 18.0)
        k_true = tail_mean(run['stiffness_true'], 18.0)
        assert k_est == pytest.approx(k_true, rel=0.10)


def test_runtime_reconfiguration_across_processes(domain_id, tmp_path):
    """A gain change acts on the command, a soil change on the simulator moves the estimated
    stiffness, an invalid value is rejected with its reason and the old value stays."""
    with Peer(domain_id) as peer:
        force = peer.collect(*itf.FORCE_COMMAND)
        ctl = peer.collect(*itf.CONTROLLER_STATE)
        stiff = peer.collect(*itf.ESTIMATE_STIFFNESS)
        truth = peer.collect(*itf.TRUTH_STIFFNESS)
        loop = start_loop(domain_id, tmp_path, soil='paper_loose_sand', plant='paper',
                          actuation='force', scenario='constant')
        try:
            wait_for(peer, lambda: len(stiff) > 200 and len(force) > 200, START_TIMEOUT_S,
                     'estimates', loop)
            peer.spin_for(2.0)
            # 1. Gain change: kp only, ki = kd = 0 -> the P term equals kp * error exactly.
            results = set_params(peer, 'controller', [
                Parameter('kp', value=2.0e4), Parameter('ki', value=0.0),
                Parameter('kd', value=0.0)])
            assert all(r.successful for r in results), [r.reason for r in results]
            ctl.clear()
            peer.spin_for(1.0)
            names = list(itf.CONTROLLER_STATE_NAMES)
            last = ctl[-1].position
            assert last[names.index('p')] == pytest.approx(2.0e4 * last[names.index('error')],
                                                           rel=1e-6, abs=1e-6)
            # 2. Invalid value: rejected with a reason naming parameter and bound; old stays.
            results = set_params(peer, 'controller', [Parameter('kp', value=-5.0)])
            assert not results[0].successful and 'kp' in results[0].reason
            results = set_params(peer, 'simulator', [Parameter('soil_profile', value='gravel')])
            assert not results[0].successful and 'gravel' in results[0].reason
            # 3. Terrain change on the simulator: the estimate moves to the new stiffness.
            k_before = np.mean([m.vector.x for m in stiff[-100:]])
            results = set_params(peer, 'simulator',
                                 [Parameter('soil_profile', value='paper_dense_sand')])
            assert results[0].successful, results[0].reason
            stiff.clear()
            truth.clear()
            peer.spin_for(6.0)
            k_true = np.mean([m.vector.x for m in truth[-50:]])
            k_after = np.mean([m.vector.x for m in stiff[-100:]])
            assert k_true > 5 * k_before
            assert k_after == pytest.approx(k_true, rel=0.10)
        finally:
            loop.stop()


def test_two_namespaced_wheels_do_not_cross_talk(domain_id, tmp_path):
    """Two loops in /wheel_fl and /wheel_fr on different soils, one domain: each namespace's
    estimate follows its own soil."""
    with Peer(domain_id) as peer:
        fl = peer.collect('/wheel_fl/' + itf.ESTIMATE_STIFFNESS[0], *itf.ESTIMATE_STIFFNESS[1:])
        fr = peer.collect('/wheel_fr/' + itf.ESTIMATE_STIFFNESS[0], *itf.ESTIMATE_STIFFNESS[1:])
        fl_true = peer.collect('/wheel_fl/' + itf.TRUTH_STIFFNESS[0], *itf.TRUTH_STIFFNESS[1:])
        fr_true = peer.collect('/wheel_fr/' + itf.TRUTH_STIFFNESS[0], *itf.TRUTH_STIFFNESS[1:])
        diagnostics = peer.collect(*itf.DIAGNOSTICS)
        loops = [start_loop(domain_id, tmp_path, name=n, soil=s, plant='paper',
                            actuation='force', scenario='constant', namespace='/' + n)
                 for n, s in (('wheel_fl', 'paper_loose_sand'), ('wheel_fr', 'paper_dense_sand'))]
        try:
            wait_for(peer, lambda: len(fl) > 600 and len(fr) > 600, START_TIMEOUT_S,
                     'both wheels')
            peer.spin_for(3.0)
        finally:
            for loop in loops:
                loop.stop()
        names = {name for name, _ in peer.node.get_topic_names_and_types()}
    for wheel, est, true in (('wheel_fl', fl, fl_true), ('wheel_fr', fr, fr_true)):
        k_true = np.mean([m.vector.x for m in true[-50:]])
        # On failure, the wheel's last node statuses say what its loop went through
        # (gated/model-change counts, safe-state entries, overruns, estimate ages).
        last = {st.name: f'{st.message} ' + ', '.join(f'{kv.key}={kv.value}' for kv in st.values)
                for msg in diagnostics for st in msg.status if st.hardware_id.startswith(
                    f'/{wheel}/')}
        assert np.mean([m.vector.x for m in est[-100:]]) == pytest.approx(k_true, rel=0.10), \
            f'{wheel}: stiffness estimate off; last statuses: {last}'
    k_fl, k_fr = (np.mean([m.vector.x for m in t[-50:]]) for t in (fl_true, fr_true))
    assert k_fr > 5 * k_fl
    assert '/sensors/wheel' not in names    # nothing leaked out of the namespaces


# Names of this test process (a suffix of its pid): test runs beside each other must not
# delete each other's namespaces (interface names: at most 15 characters).
_TAG = os.getpid() % 100000
NETNS = (f'tsr_a{_TAG}', f'tsr_b{_TAG}')
VETH = (f'tsrva{_TAG}', f'tsrvb{_TAG}')


def _netns_available():
    if shutil.which('ip') is None or os.geteuid() != 0:
        return False
    name = f'tsr_probe{_TAG}'
    probe = subprocess.run(['ip', 'netns', 'add', name], capture_output=True)
    if probe.returncode != 0:
        return False
    subprocess.run(['ip', 'netns', 'del', name], capture_output=True)
    return True


@pytest.fixture
def two_machines():
    """Two network namespaces joined by a veth pair (10.254.0.1 <-> 10.254.0.2)."""
    if not _netns_available():
        pytest.skip('network namespaces cannot be created here (needs root and iproute2)')
    a, b = NETNS

    def sh(*cmd):
        subprocess.run(cmd, check=True, capture_output=True)
    for ns in NETNS:
        subprocess.run(['ip', 'netns', 'del', ns], capture_output=True)
    try:
        sh('ip', 'netns', 'add', a)
        sh('ip', 'netns', 'add', b)
        sh('ip', 'link', 'add', VETH[0], 'type', 'veth', 'peer', 'name', VETH[1])
        sh('ip', 'link', 'set', VETH[0], 'netns', a)
        sh('ip', 'link', 'set', VETH[1], 'netns', b)
        for ns, dev, addr in ((a, VETH[0], '10.254.0.1/24'), (b, VETH[1], '10.254.0.2/24')):
            sh('ip', 'netns', 'exec', ns, 'ip', 'addr', 'add', addr, 'dev', dev)
            sh('ip', 'netns', 'exec', ns, 'ip', 'link', 'set', dev, 'up', 'multicast', 'on')
            sh('ip', 'netns', 'exec', ns, 'ip', 'link', 'set', 'lo', 'up')
            sh('ip', 'netns', 'exec', ns, 'ip', 'route', 'add', '224.0.0.0/4', 'dev', dev)
        yield a, b
    finally:
        for ns in NETNS:
            subprocess.run(['ip', 'netns', 'del', ns], capture_output=True)


PROBE = repo_path('test', 'probe_topics.py')


def test_two_machines_over_veth_close_the_loop(two_machines, tmp_path):
    """Simulator on machine A; estimator and controller on machine B; a probe on A sees B's
    commands answer A's measurements (discovery across the veth pair, UDP only)."""
    a, b = two_machines
    # Subnet discovery leaves the transports to Fast DDS, so UDPv4 only is honoured here.
    env = ros_env(7, ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', FASTDDS_BUILTIN_TRANSPORTS='UDPv4')
    commands = loop_commands(soil='paper_loose_sand', plant='paper', actuation='force',
                             scenario='constant')
    procs = {'simulator': ['ip', 'netns', 'exec', a, *commands['simulator']]}
    for name in ('estimator', 'controller'):
        procs[name] = ['ip', 'netns', 'exec', b, *commands[name]]
    loop = Loop(procs, env=env, log_dir=str(tmp_path / 'netns')).start()
    try:
        out = subprocess.run(['ip', 'netns', 'exec', a, sys.executable, PROBE, '20',
                              itf.FORCE_COMMAND[0], itf.ESTIMATE_STIFFNESS[0]],
                             env=env, capture_output=True, text=True, timeout=90)
    finally:
        loop.stop()
    assert out.returncode == 0, out.stderr
    counts = dict(line.split() for line in out.stdout.split('\n') if line.strip())
    assert int(counts[itf.FORCE_COMMAND[0]]) > 100, out.stdout
    assert int(counts[itf.ESTIMATE_STIFFNESS[0]]) > 100, out.stdout


def test_bringup_runs_the_loop_and_stops_cleanly_on_ctrl_c(domain_id, tmp_path):
    """The bringup executable starts the three nodes; SIGINT stops them all, exit status 0.
    Started with SIGINT ignored, as a background job of a script starts it (found by the
    soak: such a bringup used to ignore Ctrl-C)."""
    proc = NodeProcess('bringup', ['--soil', 'paper_dense_sand', '--plant', 'paper',
                                   '--actuation', 'force', '--namespace', '/wheel_rl'],
                       domain_id=domain_id, log_path=str(tmp_path / 'bringup.log'),
                       sigint_ignored=True)
    with Peer(domain_id) as peer:
        force = peer.collect('/wheel_rl/' + itf.FORCE_COMMAND[0], *itf.FORCE_COMMAND[1:])
        proc.start()
        try:
            assert peer.spin_until(lambda: len(force) > 50, START_TIMEOUT_S), \
                'no commands from the loop'
            os.killpg(proc.proc.pid, signal.SIGINT)
            code = proc.proc.wait(60)
        finally:
            proc.stop()
    assert code == 0
    out = (tmp_path / 'bringup.log').read_text()
    assert 'bringup: stopped (controller: 0, estimator: 0, simulator: 0)' in out


def test_a_killed_bringup_leaves_no_node_behind(domain_id, tmp_path):
    """kill -9 of bringup: its nodes get SIGTERM from the kernel (PR_SET_PDEATHSIG)."""
    proc = NodeProcess('bringup', ['--actuation', 'none'], domain_id=domain_id,
                       log_path=str(tmp_path / 'bringup.log'))
    with Peer(domain_id) as peer:
        wheel = peer.collect(*itf.WHEEL_SENSOR)
        proc.start()
        try:
            assert peer.spin_until(lambda: len(wheel) > 20, START_TIMEOUT_S), \
                'the loop did not start'
            children = subprocess.run(['pgrep', '-P', str(proc.proc.pid)], capture_output=True,
                                      text=True).stdout.split()
            assert len(children) == 2          # simulator and estimator (passive)
            proc.kill9()
            deadline = time.monotonic() + 15
            while time.monotonic() < deadline and any(
                    os.path.exists(f'/proc/{pid}') for pid in children):
                time.sleep(0.1)
            alive = [pid for pid in children if os.path.exists(f'/proc/{pid}')]
        finally:
            proc.stop()
    assert not alive
