"""The 4x4 over DDS: ``bringup --vehicle`` (vehicle simulator, hosted estimators, vehicle
planner), in simulated time, observed by a Peer on every wheel's topics.

Two drives, each bounded (the nodes start in 1-6 s here; the drives take 20-45 s of
simulated time; the bounds are three times that and more, with the simulation allowed to
run at half real time on a loaded machine):

* a crawl (2 km/h) from dense onto loose sand: every wheel's estimate tracks its own soil
  (the front axle's on loose sand while the rear's is still on dense sand: a mix-up of the
  wheels' topics would show as 80 mm), and with preview the rear axle's pressure command
  moves before the rear wheels reach the loose sand;
* the demo route from dense sand onto the road, speeding up from 30 to 60 km/h: no wheel
  is ever commanded below its p_min(v) at the vehicle's speed and its load.
"""

import bisect
import os

import pytest
from ros_helpers import NodeProcess, Peer
from test_integration_loop import two_machines  # noqa: F401 - the fixture (network namespaces)

from tyre_soil_ros import interfaces as itf
from tyre_soil_ros.core.mobility import admissible_interval, MobilityModel
from tyre_soil_ros.core.profiles import load_library
from tyre_soil_ros.core.route import load_route, route_file
from tyre_soil_ros.core.vehicle import load_vehicle
from tyre_soil_ros.tools.vehicle_demo import CRAWL_CHANGE_M as CHANGE_M, CRAWL_ROUTE

pytestmark = pytest.mark.timeout(400)

NS = 1_000_000_000
WHEELS = ('fl', 'fr', 'rl', 'rr')


def _stamp(msg):
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


class Drive:
    """bringup --vehicle as a process and a Peer recording every wheel's topics."""

    def __init__(self, domain_id, tmp_path, route, start_s, preview=True, extra=()):
        args = ['--vehicle', 'feda_4x4', '--route', route, '--route-start', str(start_s),
                '--sim-time', '--log-dir', str(tmp_path / 'logs'), *extra]
        if not preview:
            args.append('--no-preview')
        self.proc = NodeProcess('bringup', args, domain_id=domain_id,
                                log_path=str(tmp_path / 'bringup.log'))
        self.peer = Peer(domain_id)
        self.start_s = start_s
        self.data = {}
        topics = {'distance': itf.VEHICLE_DISTANCE, 'speed': itf.VEHICLE_SPEED,
                  'wheel_states': itf.VEHICLE_WHEEL_STATES, 'diagnostics': itf.DIAGNOSTICS}
        for w in WHEELS:
            ns = f'/wheel_{w}'
            for key, topic in (('estimate', itf.ESTIMATE_SINKAGE),
                               ('truth', itf.TRUTH_SINKAGE),
                               ('command', itf.PRESSURE_COMMAND)):
                topics[f'{w}_{key}'] = itf.wheel_topic(ns, topic)
        for key, topic in topics.items():
            self.data[key] = self.peer.collect(*topic)

    def route_time(self, msg):
        """Route time (s) of a message stamped in simulated time."""
        return self.start_s + _stamp(msg) / NS

    def run_until(self, route_time_s, timeout_s):
        """Spin until the vehicle's route time passes ``route_time_s``."""
        self.proc.start()
        dist = self.data['distance']
        ok = self.peer.spin_until(
            lambda: dist and dist[-1].vector.y >= route_time_s, timeout_s)
        log = (self.proc.log_path and open(self.proc.log_path).read()) or ''
        assert ok, (f'route time {route_time_s:.1f} s not reached in {timeout_s:g} s (at '
                    f'{dist[-1].vector.y if dist else None}); bringup log:\n{log[-2000:]}')

    def close(self):
        self.proc.stop()
        self.peer.close()


def _near(series, route_time_s, window_s, drive):
    """Mean of vector.x over [t - window, t] of a Vector3Stamped series."""
    vals = [m.vector.x for m in series
            if route_time_s - window_s <= drive.route_time(m) <= route_time_s]
    assert vals, f'no messages in [{route_time_s - window_s:.1f}, {route_time_s:.1f}] s'
    return sum(vals) / len(vals)


def test_crawl_estimates_per_wheel_and_preview_starts_the_rear_early(
        domain_id, tmp_path):
    path = tmp_path / 'crawl_route.yaml'
    path.write_text(CRAWL_ROUTE)
    route = load_route(str(path), library=load_library())
    vehicle = load_vehicle()
    offset = vehicle.offset_m('rl')
    start = route.time_at(CHANGE_M - 6.0)          # the front axle 6 m before the change
    t_front = route.time_at(CHANGE_M)              # the front axle reaches the loose sand
    t_rear = route.time_at(CHANGE_M + offset)      # the rear axle does, 5.9 s later
    drive = Drive(domain_id, tmp_path, str(path), start)
    try:
        drive.run_until(t_rear - 0.3, timeout_s=240)
    finally:
        drive.close()
    data = drive.data
    # 1. Every wheel's estimate tracks its own soil, just before the rear axle's change:
    # the front on loose sand (about 90 mm), the rear still on dense sand (about 10 mm).
    t = t_rear - 0.5
    truths = {w: _near(data[f'{w}_truth'], t, 1.0, drive) for w in WHEELS}
    assert min(truths['fl'], truths['fr']) > max(truths['rl'], truths['rr']) + 0.05, truths
    for w in WHEELS:
        est = _near(data[f'{w}_estimate'], t, 1.0, drive)
        # 10 % or 2 mm: the estimator's error while the front's pressure moves (its bench:
        # 0.1-0.3 mm RMSE at rest); a wrong wheel's soil would be 50 mm or more off.
        assert abs(est - truths[w]) < max(0.1 * truths[w], 2e-3), (w, est, truths)
    # 2. Preview: after the front axle reaches the loose sand, the rear axle's command
    # leaves its dense-sand setpoint (its median over the 2 s before) by more than 5 kPa
    # before the rear wheels reach the loose sand, and the planner says it is previewing.
    for w in ('rl', 'rr'):
        cmds = [(drive.route_time(m), m.fluid_pressure / 1e3) for m in data[f'{w}_command']]
        before = sorted(p for t, p in cmds if t_front - 2.0 <= t <= t_front)
        assert before, f'no command for {w} before the front reached the change'
        dense = before[len(before) // 2]
        moved = [t for t, p in cmds if t > t_front and abs(p - dense) > 5.0]
        assert moved, f'{w}: the command stayed at {dense:.1f} kPa'
        assert moved[0] < t_rear, (w, t_front, moved[0], t_rear, dense)
    previews = [drive.route_time(m) for m in data['diagnostics'] for s in m.status
                if s.name.endswith('vehicle planner')
                and {kv.key: kv.value for kv in s.values}.get('rear_preview') == 'True']
    assert previews and previews[0] < t_rear, (previews[:3], t_rear)


def test_demo_route_speed_up_never_commands_below_the_speed_limit(domain_id, tmp_path):
    """From dense sand at 30 km/h onto the road and up to 60 km/h (demo route, 1450-1650 m):
    the highway setting's p_min must be commanded before the vehicle is at its speed."""
    route = load_route(route_file(), library=load_library())
    start, end = route.time_at(1450.0), route.time_at(1650.0)
    drive = Drive(domain_id, tmp_path, 'demo_route', start)
    try:
        drive.run_until(end, timeout_s=300)
    finally:
        drive.close()
    data = drive.data
    model = MobilityModel()
    speeds = [(drive.route_time(m), m.twist.linear.x) for m in data['speed']]
    states = data['wheel_states']
    assert speeds and states
    checked = 0
    times = [drive.route_time(m) for m in states]
    for w in WHEELS:
        i_w = list(states[0].name).index(w)
        for cmd in data[f'{w}_command']:
            t = drive.route_time(cmd)
            # The speed at the command's time (the latest published before it; the planner
            # adds its 5 km/h margin for a speed that rises meanwhile).
            v = max((s for s in speeds if s[0] <= t), default=None)
            i = bisect.bisect_right(times, t)
            if v is None or i == 0:
                continue
            # The load: the route's acceleration is constant between its speed points, so
            # the load is constant but for steps there. vehicle/wheel_states comes at 10 Hz,
            # the planner's sensors/load at 50 Hz: where a step falls between the states
            # around t, the load at t is one of theirs (the lower one is the bound).
            load = min(m.effort[i_w] for m in states[i - 1:i + 1])
            lower = admissible_interval(model, load, v[1] * 3.6)[0]
            # The planner knows the load only as measured (sensors/load, sigma 50 N): p_min
            # goes as F^(1/0.657) (doc/planner.md), so 3 sigma of load is this much p_min.
            tol = lower / 0.657 * 3 * 50.0 / load
            assert cmd.fluid_pressure / 1e3 >= lower - tol, (w, t, cmd.fluid_pressure, lower)
            checked += 1
    assert checked > 100
    # The speed-up reached the highway setting's speeds, so the test covered a re-inflation.
    assert max(s[1] for s in speeds) * 3.6 > 48.0


def test_vehicle_launch_file_is_valid_python():
    """launch/vehicle.launch.py compiles (launch itself has no PyPI wheels: run on a Jazzy
    install with ros2 launch)."""
    from repo_paths import REPO
    path = os.path.join(REPO, 'launch', 'vehicle.launch.py')
    with open(path, encoding='utf-8') as stream:
        compile(stream.read(), path, 'exec')


def test_a_host_of_four_estimators_stops_on_two_sigints_with_0(domain_id, tmp_path):
    """vehicle_host: every wheel's node in its namespace, Ctrl-C twice 50 ms apart (as
    ros2 launch delivers it) ends the process with 0."""
    import signal
    import time
    log = tmp_path / 'host.log'
    proc = NodeProcess('vehicle_host', ['--role', 'estimator', '--wheels', 'fl,fr,rl,rr'],
                       domain_id=domain_id, log_path=str(log))
    with Peer(domain_id) as peer:
        proc.start()
        try:
            want = {(f'/wheel_{w}', 'estimator') for w in WHEELS}
            ok = peer.spin_until(lambda: want <= {(ns, n) for n, ns in
                                                  peer.node.get_node_names_and_namespaces()},
                                 60.0)
            assert ok, log.read_text()[-2000:]
            os.killpg(proc.proc.pid, signal.SIGINT)
            time.sleep(0.05)
            try:
                os.killpg(proc.proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            code = proc.proc.wait(30)
        finally:
            proc.stop()
    assert code == 0, log.read_text()[-2000:]


def test_a_bad_vehicle_file_stops_the_vehicle_simulator_naming_file_and_key(domain_id,
                                                                            tmp_path):
    bad = tmp_path / 'truck.yaml'
    bad.write_text('name: truck\naxles:\n  - {name: front, position_m: 0.0, wheels: [fl, fr], '
                   'static_load_n: 20000.0}\n  - {name: rear, position_m: -3.0, wheels: [rl, '
                   'rr], static_load_n: 20000.0}\n')
    log = tmp_path / 'sim.log'
    proc = NodeProcess('vehicle_simulator', ['--ros-args', '-p', f'vehicle_file:={bad}'],
                       domain_id=domain_id, log_path=str(log)).start()
    try:
        code = proc.proc.wait(60)
    finally:
        proc.stop()
    out = log.read_text()
    assert code == 1, out[-2000:]
    assert 'FATAL' in out and str(bad) in out and 'position_m' in out, out[-2000:]


def _parameters(peer, node, names, timeout_s):
    """{name: value} of a remote node's parameters (GetParameters service)."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    client = peer.node.create_client(GetParameters, f'{node}/get_parameters')
    assert peer.spin_until(client.service_is_ready, timeout_s), f'{node} has no service'
    future = client.call_async(GetParameters.Request(names=list(names)))
    assert peer.spin_until(future.done, timeout_s), f'{node}: no answer'
    return {n: parameter_value_to_python(v) for n, v in zip(names, future.result().values)}


#: The node name rclpy's graph gives an endpoint whose participant's node list has not come.
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'


def named_publishers(peer, topic):
    """(namespace, name) of each publisher of ``topic`` in the peer's graph; [] while one of
    them is not yet named (an endpoint can be discovered before its participant's node list,
    ros_discovery_info)."""
    nodes = [(i.node_namespace, i.node_name)
             for i in peer.node.get_publishers_info_by_topic(topic)]
    return [] if any(name == UNKNOWN_NODE for _, name in nodes) else nodes


def test_bringup_vehicle_takes_every_process_params_file_and_one_process_publishes_clock(
        domain_id, tmp_path):
    from ros_helpers import START_TIMEOUT_S
    files = {
        'vehicle_simulator': 'vehicle_simulator:\n  ros__parameters:\n'
                             '    vehicle_rate_hz: 5.0\n',
        'estimator': 'estimator:\n  ros__parameters:\n    publish_rate_hz: 20.0\n'
                     '/wheel_rl/estimator:\n  ros__parameters:\n    publish_rate_hz: 25.0\n',
        'vehicle_planner': 'vehicle_planner:\n  ros__parameters:\n'
                           '    max_deflection_ratio: 0.3\n    preview_margin_s: 7.5\n'
                           '    preview: false\n',
    }
    args = ['--vehicle', 'feda_4x4', '--route', 'demo_route', '--route-start', '30',
            '--sim-time', '--log-dir', str(tmp_path / 'logs')]
    for node, text in files.items():
        path = tmp_path / f'{node}.yaml'
        path.write_text(text)
        args += ['--params-file', f'{node}={path}']
    proc = NodeProcess('bringup', args, domain_id=domain_id,
                       log_path=str(tmp_path / 'bringup.log'))
    with Peer(domain_id) as peer:
        cmd = peer.collect(*itf.wheel_topic('/wheel_rr', itf.PRESSURE_COMMAND))
        loads = [itf.wheel_topic(f'/wheel_{w}', itf.LOAD_SENSOR).name for w in WHEELS]
        proc.start()
        try:
            # Every process up: the planner commanding, every wheel simulator publishing.
            assert peer.spin_until(lambda: cmd and all(peer.node.count_publishers(t) == 1
                                                       for t in loads), START_TIMEOUT_S), \
                open(proc.log_path).read()[-2000:]
            # Each process took its own file (the estimator's per-wheel section too) ...
            assert _parameters(peer, '/vehicle_simulator', ['vehicle_rate_hz'],
                               30.0) == {'vehicle_rate_hz': 5.0}
            assert _parameters(peer, '/wheel_fl/estimator', ['publish_rate_hz'],
                               30.0) == {'publish_rate_hz': 20.0}
            assert _parameters(peer, '/wheel_rl/estimator', ['publish_rate_hz'],
                               30.0) == {'publish_rate_hz': 25.0}
            # ... and bringup's own choices override it (preview on: no --no-preview).
            assert _parameters(peer, '/vehicle_planner', [
                'max_deflection_ratio', 'preview_margin_s', 'preview'], 30.0) == {
                'max_deflection_ratio': 0.3, 'preview_margin_s': 7.5, 'preview': True}
            # One /clock: the vehicle simulator's, none of its four wheels' (their other
            # publishers are discovered above, from the same participant), once the graph
            # names every /clock publisher (seen unnamed for a while under a CPU hog).
            assert peer.spin_until(lambda: named_publishers(peer, '/clock'), 30.0), \
                peer.node.get_publishers_info_by_topic('/clock')
            assert named_publishers(peer, '/clock') == [('/', 'vehicle_simulator')]
        finally:
            proc.stop()


def test_bringup_vehicle_passive_holds_every_tyre_at_its_starting_pressure(
        domain_id, tmp_path):
    """--actuation none: no planner, no command on any wheel; the tyres stay at the rated
    pressure of their static load (core.vehicle_sim.passive_pressures) while the vehicle
    brakes onto the loose sand (route time 30-44 s)."""
    from tyre_soil_ros.core.vehicle_sim import passive_pressures
    drive = Drive(domain_id, tmp_path, 'demo_route', 30.0, extra=['--actuation', 'none'])
    commands = [drive.data[f'{w}_command'] for w in WHEELS]
    try:
        drive.run_until(44.0, timeout_s=240)
        names = {n for n, _ in drive.peer.node.get_node_names_and_namespaces()}
        publishers = [drive.peer.node.count_publishers(f'/wheel_{w}/command/tyre_pressure')
                      for w in WHEELS]
    finally:
        drive.close()
    assert 'vehicle_planner' not in names and 'vehicle_simulator' in names
    assert publishers == [0] * 4 and not any(commands)
    expected = passive_pressures(load_vehicle())
    states = drive.data['wheel_states']
    assert len(states) > 50                           # 10 Hz over 14 s of simulated time
    for msg in states:
        for w, pa in zip(msg.name, msg.position):
            assert pa / 1e3 == pytest.approx(expected[w], abs=1e-9), (w, pa)
    # The soil did change under the front axle (400 m at 42.2 s).
    assert drive.data['distance'][-1].vector.x > 400.0


#: The probe of the two-machine test: counts messages on wheel topics (namespaced names of
#: documented topics) until each has ``need`` or ``timeout`` s pass; prints 'TOPIC COUNT'.
VEHICLE_PROBE = """\
import sys, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from tyre_soil_ros import interfaces as itf
timeout, need = float(sys.argv[1]), int(sys.argv[2])
rclpy.init()
node = rclpy.create_node('vehicle_probe')
counts = {}
for arg in sys.argv[3:]:
    ns, topic = arg.split(':')
    spec = itf.wheel_topic(ns, getattr(itf, topic))
    counts[spec.name] = 0
    node.create_subscription(spec.type, spec.name,
                             lambda _m, n=spec.name: counts.__setitem__(n, counts[n] + 1),
                             spec.qos)
executor = SingleThreadedExecutor()
executor.add_node(node)
deadline = time.monotonic() + timeout
while time.monotonic() < deadline and min(counts.values()) < need:
    executor.spin_once(timeout_sec=0.05)
for name, n in counts.items():
    print(name, n)
"""


def test_the_vehicle_on_two_machines_over_veth(domain_id, two_machines,  # noqa: F811
                                               tmp_path):
    """The vehicle simulator on machine A; the wheels' estimators and the vehicle planner
    on machine B (two network namespaces, a veth pair, UDP discovery across it). A probe on
    A sees, for every wheel, B's estimate (from A's sensors) and B's pressure command (from
    A's pressures and B's estimates): 20 commands are 2 s of the planner's 10 Hz."""
    import subprocess
    import sys
    from ros_helpers import ros_env, START_TIMEOUT_S
    from tyre_soil_ros.bringup import Loop, vehicle_commands
    a, b = two_machines
    env = ros_env(domain_id, ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET')
    commands = vehicle_commands('feda_4x4', 'demo_route', route_start_s=30.0)
    procs = {name: ['ip', 'netns', 'exec', a if name == 'vehicle_simulator' else b, *cmd]
             for name, cmd in commands.items()}
    probe = tmp_path / 'vehicle_probe.py'
    probe.write_text(VEHICLE_PROBE)
    topics = [f'/wheel_{w}:{t}' for w in WHEELS
              for t in ('PRESSURE_COMMAND', 'ESTIMATE_SINKAGE')]
    loop = Loop(procs, env=env, log_dir=str(tmp_path / 'netns')).start()
    try:
        out = subprocess.run(['ip', 'netns', 'exec', a, sys.executable, str(probe),
                              str(START_TIMEOUT_S), '20', *topics],
                             env=env, capture_output=True, text=True,
                             timeout=START_TIMEOUT_S + 60)
        failed = loop.failed()
    finally:
        loop.stop()
    assert out.returncode == 0, out.stderr[-2000:]
    assert not failed, f'{failed} exited; logs in {tmp_path / "netns"}'
    counts = dict(line.split() for line in out.stdout.split('\n') if line.strip())
    assert len(counts) == 8, out.stdout
    assert all(int(n) >= 20 for n in counts.values()), out.stdout
