"""Simulator node tests: the wiring (topics, QoS, messages, parameters, commands, /clock).

The logic is :class:`~tyre_soil_ros.loop.simulator.SimulatorLoop`'s, tested without DDS in
``test/loop/test_simulator_loop.py``. Here in-process nodes (private Context, ``paused`` so
the wall timer does nothing, driven by :meth:`SimulatorNode.advance`) check that the loop's
samples go out as the documented messages on the documented topics, and two process-level
tests start ``simulator`` and talk to it over DDS with a :class:`Peer`.
"""

import copy
import math
import struct
import time

from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import ReliabilityPolicy
from ros_helpers import config_file, NodeProcess, Peer, REACT_TIMEOUT_S, START_TIMEOUT_S
from scipy import stats

from tyre_soil_ros import conversions as conv
from tyre_soil_ros import interfaces as itf
from tyre_soil_ros.core.commands import REJECTION_REASONS
from tyre_soil_ros.core.plant import Plant
from tyre_soil_ros.core.profiles import load_profiles
from tyre_soil_ros.core.simulation import simulate
from tyre_soil_ros.loop.simulator import SimulatorLoop
from tyre_soil_ros.schemas.simulator import build_load, build_plant_config, SCHEMA
from tyre_soil_ros.simulator_node import SimulatorNode

pytestmark = pytest.mark.ros

NS = 1_000_000_000


def std_bounds(n, sigma, alpha=1e-6):
    """Two-sided bounds of the sample std of n N(0, sigma^2) draws: (n-1) s^2/sigma^2 ~ chi2."""
    lo, hi = stats.chi2.ppf([alpha / 2, 1 - alpha / 2], n - 1)
    return sigma * math.sqrt(lo / (n - 1)), sigma * math.sqrt(hi / (n - 1))


@pytest.fixture
def make_node(domain_id):
    """Factory of in-process simulator nodes on a private Context (paused, /clock mode)."""
    made = []

    def factory(**params):
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain_id)
        values = dict(publish_clock=True, paused=True)
        values.update(params)
        overrides = [Parameter(k, value=v) for k, v in values.items()]
        try:
            node = SimulatorNode(context=ctx, parameter_overrides=overrides)
        except Exception:
            rclpy.try_shutdown(context=ctx)
            raise
        made.append((ctx, node))
        return node

    yield factory
    for ctx, node in made:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def capture(node, key):
    """Record a copy of every message the node publishes on one of its publishers."""
    store = []
    publisher = node._pub[key]
    original = publisher.publish

    def publish(msg):
        original(msg)
        if isinstance(msg, bytes):          # published serialized (conversions.CdrPacker)
            msg = conv.deserialize(msg, publisher.msg_type)
        stamp = msg.clock if key == 'clock' else msg.header.stamp
        store.append((conv.stamp_to_ns(stamp), copy.deepcopy(msg)))
    publisher.publish = publish
    return store


def force_msg(value, stamp_ns):
    return conv.make_force(conv.ns_to_stamp(stamp_ns), 'wheel', value)


# -- in-process -------------------------------------------------------------------------------
def test_every_sample_of_the_loop_goes_out_on_its_topic_with_its_values(make_node):
    # The same values in a loop of its own give the same samples (the noise is seeded): the
    # messages must carry them to the bit, stamped with the simulated time, and /clock the
    # simulated time after every batch.
    node = make_node(noise_seed=3, load_scenario='rough', wheel_rate_hz=1000.0,
                     truth_rate_hz=500.0, terrain_sequence=['0.2:lete_sand'],
                     speed_scenario='step', speed_mps=12.5, speed_start_time_s=0.25)
    keys = [k for k in node._pub if k != 'diagnostics']
    stores = {key: capture(node, key) for key in keys}
    loop = SimulatorLoop(node.params.values)
    samples = []
    for n in (97, 203, 100):
        node.advance(n)
        samples += loop.advance(n)
    assert node.loop.steps == 400 and node.get_parameter('soil_profile').value == 'lete_sand'
    assert [s for s, _ in stores['clock']] == [97_000_000, 300_000_000, 400_000_000]

    def fields(key, msg):
        if key in ('wheel', 'deflection'):
            return (msg.position[0], msg.velocity[0])
        if key in ('load', 'actuator_force'):
            return msg.wrench.force.z
        if key == 'pressure':
            return (msg.fluid_pressure, msg.variance)
        if key == 'speed':
            return msg.twist.linear.x
    for key in ('wheel', 'deflection', 'load', 'actuator_force', 'pressure', 'speed'):
        expected = [(s.stamp_ns, tuple(map(float, s.value)) if isinstance(s.value, tuple)
                     else float(s.value)) for s in samples if s.stream == key]
        assert [(stamp, fields(key, msg)) for stamp, msg in stores[key]] == expected, key
        assert {msg.header.frame_id for _, msg in stores[key]} == {'wheel'}
    truth = [(s.stamp_ns, s.value) for s in samples if s.stream == 'truth']
    assert len(truth) == 200
    for key in ('truth_state', 'truth_sinkage', 'truth_deflection', 'truth_stiffness',
                'truth_pressure', 'truth_contact'):
        assert [stamp for stamp, _ in stores[key]] == [stamp for stamp, _ in truth], key
    for (_, t), (_, js), (_, z), (_, d), (_, k), (_, p), (_, c) in zip(
            truth, *(stores[key] for key in ('truth_state', 'truth_sinkage', 'truth_deflection',
                                             'truth_stiffness', 'truth_pressure',
                                             'truth_contact'))):
        assert list(js.name) == list(itf.MASS_NAMES)
        assert (list(js.position), list(js.velocity), list(js.effort)) == (
            list(t.position), list(t.velocity), list(t.effort))
        assert (z.vector.x, d.vector.x, k.vector.x, p.fluid_pressure) == (
            t.sinkage_m, t.deflection_m, t.soil_stiffness_n_per_m, t.pressure_pa)
        assert (c.vector.x, c.vector.z) == (t.contact_force_n, 1.0 if t.in_contact else 0.0)
        assert c.vector.x == js.effort[0]
    assert {msg.twist.linear.x for _, msg in stores['speed']} == {0.0, 12.5}
    assert len(stores['speed']) == 20                       # 50 Hz over 0.4 s
    assert list(stores['wheel'][0][1].name) == ['wheel']
    assert list(stores['deflection'][0][1].name) == ['tyre_deflection']


def test_without_clock_the_stamps_come_from_the_node_clock(make_node):
    node = make_node(publish_clock=False, wheel_rate_hz=1000.0)
    assert 'clock' not in node._pub
    wheel = capture(node, 'wheel')
    before = node.get_clock().now().nanoseconds
    node.advance(5)
    after = node.get_clock().now().nanoseconds
    stamps = np.array([s for s, _ in wheel])
    # Five steps spread back over the 5 ms of wall time they represent, the last one now
    # (to the 256 ns resolution of a float at today's epoch nanoseconds).
    np.testing.assert_allclose(np.diff(stamps), 1_000_000, rtol=0, atol=512)
    assert before - 512 <= stamps[-1] <= after + 512
    assert before <= node.now_ns() - (after - before) <= node.get_clock().now().nanoseconds


def test_each_sample_goes_out_at_its_stamp_never_before_wheel_and_deflection_first(
        make_node):
    # The node's own timer callback, called on a 5 ms schedule (the node is not spun): with
    # the default 2 ms lead each tick steps the plant ahead and waits for the wheel sample
    # it computed to fall due. Every sample is handed to DDS at or after its stamp (the
    # node clock), and a stamp's samples go out wheel, deflection, then the rest.
    node = make_node(publish_clock=False, paused=False)
    assert node.loop.lead_s == 0.002
    out = []
    for key in ('wheel', 'deflection', 'load', 'actuator_force', 'pressure', 'truth_state',
                'speed'):
        publisher = node._pub[key]

        def publish(data, key=key, original=publisher.publish):
            sec, nanosec = struct.unpack_from('<iI', data, 4)   # the CDR header's stamp
            out.append((time.time_ns(), key, sec * NS + nanosec))
            original(data)
        publisher.publish = publish
    start = time.monotonic()
    for k in range(80):
        delay = start + 0.005 * k - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)
        node._on_timer()
    wheel = [stamp for _, key, stamp in out if key == 'wheel']
    assert len(wheel) >= 60 and node.loop.steps >= 300
    early = [(key, (stamp - at) / 1e6) for at, key, stamp in out if at < stamp]
    assert not early                                      # (key, ms before the stamp)
    assert node.loop.waited_s > 0.0                       # it did wait for its samples
    order = {}
    for _, key, stamp in out:
        order.setdefault(stamp, []).append(key)
    assert {tuple(keys[:3]) for keys in order.values()} == {
        ('wheel', 'deflection', 'load')}
    values = node.diagnostic_status().values
    ages = {kv.key: kv.value for kv in values}
    assert float(ages['lead_s']) == 0.002 and float(ages['wheel_publish_age_max_ms']) >= 0.0


def test_topics_types_and_qos_are_the_interface(make_node):
    node = make_node()
    published = (itf.WHEEL_SENSOR, itf.DEFLECTION_SENSOR, itf.LOAD_SENSOR, itf.PRESSURE_SENSOR,
                 itf.ACTUATOR_FORCE_SENSOR, itf.TRUTH_STATE, itf.TRUTH_SINKAGE,
                 itf.TRUTH_DEFLECTION, itf.TRUTH_STIFFNESS, itf.TRUTH_PRESSURE,
                 itf.TRUTH_CONTACT, itf.SPEED_SENSOR, itf.DIAGNOSTICS, itf.CLOCK)
    for topics, info in ((published, node.get_publishers_info_by_topic),
                         ((itf.FORCE_COMMAND, itf.PRESSURE_COMMAND),
                          node.get_subscriptions_info_by_topic)):
        for topic in topics:
            name = topic.name if topic.name.startswith('/') else '/' + topic.name
            ours = [i for i in info(name) if i.node_name == 'simulator']
            assert len(ours) == 1, name
            type_name = topic.type.__module__.split('.')[0] + '/msg/' + topic.type.__name__
            assert ours[0].topic_type == type_name
            qos = ours[0].qos_profile
            # (The graph reports reliability and durability, not the depth.)
            assert qos.reliability == topic.qos.reliability, name
            assert qos.durability == topic.qos.durability, name
    assert itf.SENSOR.reliability == ReliabilityPolicy.BEST_EFFORT
    assert node.get_parameter('terrain_sequence').value == []   # explicit, not unset


def test_command_messages_are_read_validated_and_counted_on_diagnostics(make_node):
    node = make_node(actuation='force', max_actuator_force_n=1000.0, command_timeout_s=0.2,
                     actuator_force_noise_n=0.0)
    node.advance(100)
    measured = capture(node, 'actuator_force')
    now = node.now_ns()
    assert now == node.loop.sim_time_ns == 100_000_000          # /clock: the simulated time
    node._on_command('force', force_msg(-500.0, now))
    node._on_command('force', force_msg(1500.0, now))           # out_of_range
    inf_torque = force_msg(10.0, now)
    inf_torque.wrench.torque.x = math.inf
    node._on_command('force', inf_torque)                       # malformed: non_finite
    node._on_command('pressure', conv.make_pressure(conv.ns_to_stamp(now), 'w', 900e3))
    node._on_command('pressure', conv.make_pressure(conv.ns_to_stamp(now), 'w', math.nan))
    bad_variance = conv.make_pressure(conv.ns_to_stamp(now), 'w', 200e3)
    bad_variance.variance = math.inf
    node._on_command('pressure', bad_variance)
    force, pressure = node.loop.channels['force'], node.loop.channels['pressure']
    assert force.accepted == 1 and force.rejections['non_finite'] == 1
    assert force.rejections['out_of_range'] == 1 and 'wrench component' in force.last_reason
    assert pressure.rejections['out_of_range'] == 1 and pressure.rejections['non_finite'] == 2
    node.advance(300)
    assert {m.wrench.force.z for _, m in measured} == {-500.0, 0.0}
    status = node.diagnostic_status()
    assert status.level == DiagnosticStatus.WARN and 'force command timed out' in status.message
    assert status.name == 'simulator: simulator' and status.hardware_id == '/simulator'
    values = {kv.key: kv.value for kv in status.values}
    assert values['force_command_watchdog'] == 'timeout'
    assert values['force_command_timeouts'] == '1'
    assert values['force_command_rejected'] == '2'
    assert values['pressure_command_rejected'] == '3'
    assert values['sim_time_s'] == '0.4' and values['steps'] == '400'
    assert list(values)[-2:] == ['parameter_rejections', 'last_parameter_rejection']
    diagnostics = capture(node, 'diagnostics')
    node.publish_diagnostics()
    assert diagnostics[0][0] == node.loop.sim_time_ns


def test_a_lift_off_goes_out_on_ground_truth_contact_and_diagnostics(make_node):
    """The loop's lift-off case (test_simulator_loop): 3 F held 40 ms throws the wheel off
    dry sand. ground_truth/contact carries z = 0 and x = 0 N while airborne, z = 1 and the
    tyre's joint-state effort otherwise; /diagnostics warns while airborne with in_contact
    False, and counts the lift-off."""
    node = make_node(actuation='force', load_scenario='constant', soil_profile='dry_sand_lll',
                     command_timeout_s=0.04, max_actuator_force_n=1e5, truth_rate_hz=1000.0)
    node.advance(2000)
    contact, state = capture(node, 'truth_contact'), capture(node, 'truth_state')
    node._on_command('force', force_msg(3 * 16929.0, node.now_ns()))
    airborne = []
    for _ in range(10):
        node.advance(5)
        status = node.diagnostic_status()
        values = {kv.key: kv.value for kv in status.values}
        if values['in_contact'] == 'False':
            airborne.append((status.level, status.message))
    assert airborne and all(level == DiagnosticStatus.WARN and 'airborne' in message
                            for level, message in airborne)
    node.advance(200)
    values = {kv.key: kv.value for kv in node.diagnostic_status().values}
    assert (values['in_contact'], values['lift_offs'], values['contact']) == (
        'True', '1', 'unilateral')
    flags = [m.vector.z for _, m in contact]
    assert set(flags) == {0.0, 1.0} and 20 <= flags.count(0.0) <= 60
    for (_, c), (_, js) in zip(contact, state):
        assert c.vector.x == js.effort[0] and (c.vector.z == 1.0 or c.vector.x == 0.0)
    assert node.set_parameters([Parameter('subsoil_damping', value='none')])[0].successful
    assert node.loop.elements().css == 0.0


def test_broken_configuration_at_start_up_names_the_problem(make_node):
    with pytest.raises(ValueError, match="invalid parameter: .*unknown soil profile 'mud'"):
        make_node(soil_profile='mud')
    with pytest.raises(ValueError, match='nominal_pressure_kpa = 90 is outside the CTIS'):
        make_node(nominal_pressure_kpa=90.0)


@pytest.mark.parametrize('name, value, reason', [
    ('soil_profile', 'mud', "unknown soil profile 'mud'"),
    ('wheel_rate_hz', 2000.0, 'wheel_rate_hz = 2000 is above the internal step rate 1000'),
    ('ctis_max_kpa', 50.0, 'out of range'),
    ('real_time_factor', float('nan'), 'real_time_factor'),
    ('load_noise_n', -1.0, 'out of range'),
    ('actuation', 'hydraulic', "actuation = 'hydraulic' is not one of none, force, pressure"),
    ('internal_step_s', 0.002, 'read-only'),
    ('plant', 'pressure', 'read-only'),
    ('contact', 'bilateral', 'read-only'),
    ('subsoil_damping', 'viscous', "subsoil_damping = 'viscous' is not one of none, lysmer"),
    ('load_n', 'heavy', 'type'),
])
def test_invalid_parameters_are_rejected_with_a_reason_and_the_old_value_stays(
        make_node, name, value, reason):
    node = make_node()
    old = node.get_parameter(name).value
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert reason in result.reason
    assert node.get_parameter(name).value == old
    assert node.params.values[name] == old == node.loop.values[name]


def test_parameter_changes_reach_the_loop_all_or_nothing(make_node):
    node = make_node()
    result = node.set_parameters_atomically([Parameter('ctis_min_kpa', value=300.0),
                                             Parameter('nominal_pressure_kpa', value=350.0)])
    assert result.successful
    assert node.loop.plant.pressure_kpa == 350.0       # actuation none: re-inflated at once
    result = node.set_parameters_atomically([Parameter('load_noise_n', value=10.0),
                                             Parameter('ctis_max_kpa', value=200.0)])
    assert not result.successful
    assert result.reason == 'ctis_min_kpa = 300 must be below ctis_max_kpa = 200'
    assert node.get_parameter('load_noise_n').value == 50.0 == node.loop.values['load_noise_n']
    assert node.set_parameters([Parameter('soil_profile', value='lete_sand')])[0].successful
    assert node.set_parameters([Parameter('actuation', value='force')])[0].successful
    assert (node.loop.plant.config.soil.name, node.loop.actuation) == ('lete_sand', 'force')
    values = {kv.key: kv.value for kv in node.diagnostic_status().values}
    assert values['terrain_changes'] == '1' and values['parameter_rejections'] == '1'


def test_more_than_one_command_publisher_is_a_warning(make_node, domain_id):
    node = make_node()
    with Peer(domain_id) as peer:
        pubs = [itf.publisher(peer.node, itf.FORCE_COMMAND) for _ in range(2)]
        assert peer.spin_until(lambda: node.count_publishers(itf.FORCE_COMMAND.name) == 2, 10)
        status = node.diagnostic_status()
        assert status.level == DiagnosticStatus.WARN
        assert '2 publishers on the force command topic' in status.message
        values = {kv.key: kv.value for kv in status.values}
        assert values['force_command_publishers'] == '2'
        del pubs


# -- process level: the real executable -------------------------------------------------------
def _diag_values(msgs):
    for msg in reversed(msgs):
        for status in msg.status:
            if status.name.endswith('simulator'):
                return status, {kv.key: kv.value for kv in status.values}
    return None, {}


def test_process_truth_noise_soil_switch_and_parameter_rejection(domain_id, tmp_path):
    dt = 0.001
    args = ['--ros-args', '--params-file', config_file('simulator.yaml'),
            '-p', 'publish_clock:=true', '-p', 'real_time_factor:=2.0',
            '-p', 'soil_profile:=lete_sand', '-p', 'soil_damping_pa_s_per_m:=300000.0',
            '-p', 'load_start_time_s:=0.3', '-p', 'load_noise_n:=80.0',
            '-p', 'pressure_noise_pa:=1500.0', '-p', 'diagnostics_period_s:=0.25']
    log = tmp_path / 'simulator.log'
    with NodeProcess('simulator', args, domain_id=domain_id, log_path=str(log)) as proc, \
            Peer(domain_id) as peer:
        truth = peer.collect(*itf.TRUTH_STATE)
        loads = peer.collect(*itf.LOAD_SENSOR)
        pressures = peer.collect(*itf.PRESSURE_SENSOR)
        diags = peer.collect(*itf.DIAGNOSTICS)
        client = AsyncParameterClient(peer.node, 'simulator')
        assert client.wait_for_services(timeout_sec=START_TIMEOUT_S), log.read_text()
        # Waits for what it checks below: the sensors are best effort, and a starved peer
        # loses some of them (more than 100 loads and 50 pressures are needed).
        assert peer.spin_until(lambda: len(truth) >= 150 and len(loads) >= 120
                               and len(pressures) >= 60, REACT_TIMEOUT_S), log.read_text()
        assert proc.alive()

        # 1. Ground truth of the step load against the core simulation, by stamp.
        node_values = dict(v for v in _schema_defaults().items())
        node_values.update(soil_profile='lete_sand', soil_damping_pa_s_per_m=3e5,
                           load_start_time_s=0.3)
        config = build_plant_config(node_values, load_profiles())
        stamps = [conv.stamp_to_ns(m.header.stamp) for m in truth]
        ref = simulate(Plant(config), max(stamps) / NS + dt, dt, build_load(node_values))
        for msg, stamp in zip(truth, stamps):
            i = int(round(stamp / (dt * NS)))
            np.testing.assert_allclose(msg.position, [ref.wheel_m[i], ref.soil_m[i],
                                                      ref.subsoil_m[i]], atol=1e-9)
        assert max(m.position[1] for m in truth) > 0.005        # the step response is in it

        # 2. Sensor noise std (load: residual to the known step scenario; pressure constant).
        load = build_load(node_values)
        # The node evaluates F at step index * dt: do the same (no rounding at the step edge).
        res = np.array([m.wrench.force.z
                        - load(round(conv.stamp_to_ns(m.header.stamp) / (dt * NS)) * dt)
                        for m in loads])
        lo, hi = std_bounds(res.size, 80.0)
        assert res.size > 100 and lo < res.std(ddof=1) < hi
        p = np.array([m.fluid_pressure for m in pressures]) - 276e3
        lo, hi = std_bounds(p.size, 1500.0)
        assert p.size > 50 and lo < p.std(ddof=1) < hi

        # 3. An invalid value is rejected with its reason; the old value stays.
        future = client.set_parameters([Parameter('soil_profile', value='mud')])
        assert peer.spin_until(future.done, 10)
        result = future.result().results[0]
        assert not result.successful and "unknown soil profile 'mud'" in result.reason
        future = client.get_parameters(['soil_profile'])
        assert peer.spin_until(future.done, 10)
        assert future.result().values[0].string_value == 'lete_sand'

        # 4. Runtime terrain change: steady sinkage moves to the new profile's static value.
        z_old = config.identify().sinkage_m
        z_new = build_plant_config(dict(node_values, soil_profile='clayey_soil_thailand_38'),
                                   load_profiles()).identify().sinkage_m
        future = client.set_parameters([Parameter('soil_profile',
                                                  value='clayey_soil_thailand_38')])
        assert peer.spin_until(future.done, 10) and future.result().results[0].successful
        switched = len(truth)
        # 2.5 s of simulated time after the switch (about 8 time constants of the slow mode).
        t_switch = conv.stamp_to_ns(truth[switched - 1].header.stamp) / NS
        assert peer.spin_until(
            lambda: conv.stamp_to_ns(truth[-1].header.stamp) / NS > t_switch + 2.5, 20)
        last = np.array([m.position[1] for m in truth[-20:]])
        assert abs(z_old - z_new) > 0.02
        assert np.all(np.abs(last - z_new) < 0.01 * z_new), (last, z_new)
        assert peer.spin_until(lambda: _diag_values(diags)[1].get('terrain_changes') == '1', 5)
        status, values = _diag_values(diags)
        assert values['soil_profile'] == 'clayey_soil_thailand_38'
        assert values['parameter_rejections'] == '1'
        assert float(values['achieved_step_rate_hz']) > 0.0
        assert proc.alive()
    # SIGINT is a clean shutdown (even in the middle of a publishing timer callback).
    assert proc.proc.returncode == 0, log.read_text()[-2000:]


def _schema_defaults():
    """Default parameter values merged with the shipped params file."""
    import yaml
    values = {p.name: p.default for p in SCHEMA}
    values['terrain_sequence'] = None
    with open(config_file('simulator.yaml')) as f:
        values.update(yaml.safe_load(f)['simulator']['ros__parameters'])
    return values


def test_process_commands_rejected_counted_and_watchdog(domain_id, tmp_path):
    args = ['--ros-args', '--params-file', config_file('simulator.yaml'),
            '-p', 'publish_clock:=true', '-p', 'actuation:=force',
            '-p', 'command_timeout_s:=0.3', '-p', 'diagnostics_period_s:=0.2',
            '-p', 'max_actuator_force_n:=20000.0']
    log = tmp_path / 'simulator.log'
    with NodeProcess('simulator', args, domain_id=domain_id, log_path=str(log)), \
            Peer(domain_id) as peer:
        clock = peer.collect(*itf.CLOCK)
        diags = peer.collect(*itf.DIAGNOSTICS)
        pub = itf.publisher(peer.node, itf.FORCE_COMMAND)
        assert peer.spin_until(lambda: clock and pub.get_subscription_count() > 0,
                               START_TIMEOUT_S), \
            log.read_text()

        def now():
            return conv.stamp_to_ns(clock[-1].clock)
        assert peer.spin_until(lambda: now() > 1.2 * NS, 10)
        t = now()
        pub.publish(force_msg(1000.0, t))
        for value, stamp in ((math.nan, t), (1e6, t), (10.0, 0), (10.0, t + 5 * NS),
                             (10.0, t - NS), (10.0, t - NS // 10)):
            pub.publish(force_msg(value, stamp))

        def seen():
            values = _diag_values(diags)[1]
            return (values.get('force_command_rejected') == '6'
                    and values.get('force_command_watchdog') == 'timeout')
        assert peer.spin_until(seen, 10), _diag_values(diags)
        status, values = _diag_values(diags)
        for reason in REJECTION_REASONS:
            assert values[f'force_command_rejected_{reason}'] == '1', (reason, str(values))
        assert values['force_command_accepted'] == '1'
        assert values['force_command_timeouts'] == '1'
        assert values['force_command_publishers'] == '1'
        assert status.level == DiagnosticStatus.WARN and 'timed out' in status.message
