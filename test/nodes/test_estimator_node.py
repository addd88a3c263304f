"""Estimator node wiring: in-process (private Context, a Peer publishing synthetic sensors on
simulated time) and process-level (the real ``simulator`` feeding the real ``estimator``).

The logic (stamp checks, lookups by stamp, when to publish, silence, validity, diagnostics
values) is tested without DDS in test/loop/test_estimator_loop.py; these tests check that
messages reach it, that its results are published and that parameters, the reset service,
the timers and the log are wired.

The synthetic stream is the core plant (paper kind, 1 ms step, load step 0 -> 16 929 N at
0.5 s) sampled at 200 Hz with the simulator's default noise, published with /clock so the
node (use_sim_time) runs on the stream's time and nothing depends on wall-clock speed.
"""

import math
import os

from builtin_interfaces.msg import Time
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from repo_paths import REPO
from ros_helpers import NodeProcess, Peer, START_TIMEOUT_S
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from tyre_soil_ros import conversions as conv
from tyre_soil_ros import interfaces as itf
from tyre_soil_ros.core.plant import Plant, PlantConfig
from tyre_soil_ros.core.profiles import load_profiles
from tyre_soil_ros.estimator_node import EstimatorNode, SCHEMA
from tyre_soil_ros.schemas.param import markdown_table

pytestmark = pytest.mark.ros

NS = 1_000_000_000
T0_NS = 100 * NS              # stream start (a zero stamp would be rejected)
F_NOM = 16_929.0


class Stream:
    """A Peer publishing /clock and the sensor topics of a seeded simulated wheel."""

    def __init__(self, peer, soil, seed=0):
        self.peer = peer
        node = peer.node
        self.pub = {name: itf.publisher(node, topic) for name, topic in (
            ('wheel', itf.WHEEL_SENSOR), ('deflection', itf.DEFLECTION_SENSOR),
            ('load', itf.LOAD_SENSOR), ('pressure', itf.PRESSURE_SENSOR))}
        self.clock = node.create_publisher(Clock, '/clock', 10)
        self.plant = Plant(PlantConfig(soil=soil))
        self.rng = np.random.default_rng(seed)
        self.steps = 0
        self.t_ns = T0_NS

    def set_clock(self, t_ns):
        self.clock.publish(Clock(clock=conv.ns_to_stamp(t_ns)))

    def sample(self, wheel_override=None):
        """Advance 5 ms, publish one sample of each sensor; return (stamp ns, truth x)."""
        for _ in range(5):
            load = F_NOM if self.steps * 1e-3 >= 0.5 else 0.0
            self.plant.step(1e-3, load, 0.0)
            self.steps += 1
        x = self.plant.x
        self.t_ns = T0_NS + self.steps * 1_000_000
        stamp = conv.ns_to_stamp(self.t_ns)
        self.set_clock(self.t_ns)
        r = self.rng.normal
        wheel = conv.make_joint_state(stamp, ['wheel'], [x[0] + r(0, 5e-4)],
                                      [x[3] + r(0, 0.01)])
        if wheel_override is not None:
            wheel = wheel_override(wheel)
        self.pub['wheel'].publish(wheel)
        self.pub['deflection'].publish(conv.make_joint_state(
            stamp, ['tyre_deflection'], [x[0] - x[1] + r(0, 5e-4)], [x[3] - x[4] + r(0, 0.01)]))
        load = F_NOM if self.steps * 1e-3 >= 0.5 else 0.0
        self.pub['load'].publish(conv.make_force(stamp, 'wheel', load + r(0, 50.0)))
        if self.steps % 10 == 0:
            self.pub['pressure'].publish(conv.make_pressure(stamp, 'wheel',
                                                            276e3 + r(0, 1e3), 1e6))
        return self.t_ns, x.copy()


@pytest.fixture
def rig(domain_id):
    """(estimator node, its executor, peer, stream, collected estimates) on one domain."""
    made = []

    def factory(soil='dry_sand_lll', **params):
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain_id)
        values = dict(use_sim_time=True)
        values.update(params)
        node = EstimatorNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in values.items()])
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        peer = Peer(domain_id)
        stream = Stream(peer, load_profiles()[soil])
        got = {name: peer.collect(topic.name, topic.type, topic.qos) for name, topic in (
            ('sinkage', itf.ESTIMATE_SINKAGE), ('deflection', itf.ESTIMATE_DEFLECTION),
            ('stiffness', itf.ESTIMATE_STIFFNESS), ('state', itf.ESTIMATE_STATE),
            ('innovation', itf.ESTIMATE_INNOVATION))}
        made.append((ctx, node, executor, peer))
        # Discovery: wait until the node sees the stream's publishers and the peer the node's.
        assert peer.spin_until(lambda: node.count_publishers(itf.WHEEL_SENSOR.name) >= 1
                               and peer.node.count_publishers(itf.ESTIMATE_SINKAGE.name) >= 1
                               and (executor.spin_once(timeout_sec=0.0) or True), 10.0)
        return node, executor, peer, stream, got

    yield factory
    for ctx, node, executor, peer in made:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        peer.close()


def feed(node, executor, peer, stream, n, **kwargs):
    """Publish n samples, each time spinning the node until it has processed the stamp."""
    truth = {}
    for _ in range(n):
        t_ns, x = stream.sample(**kwargs)
        truth[t_ns] = x
        for _ in range(200):
            executor.spin_once(timeout_sec=0.005)
            front = node.front
            if front.filter_time_ns == t_ns and front.reported.get('deflection') == t_ns:
                break
        peer.executor.spin_once(timeout_sec=0.0)
    peer.spin_for(0.1)
    return truth


def test_tracks_a_synthetic_sensor_stream(rig):
    """After 2.5 s: sinkage within 1 mm, K within 3 %, valid, stamped with the sample."""
    node, executor, peer, stream, got = rig()
    truth = feed(node, executor, peer, stream, 500)
    assert node.front.received['wheel'] >= 490          # best effort, in-process: almost no loss
    last = got['sinkage'][-1]
    t_ns = conv.stamp_to_ns(last.header.stamp)
    assert t_ns in truth                          # the stamp of the measurement it is based on
    x = truth[t_ns]
    value, sigma, valid = conv.read_scalar(last)
    assert valid and abs(value - x[1]) < 1e-3 and 0.0 < sigma < 1e-3
    k_true = stream.plant.soil_stiffness()
    k, k_sigma, k_valid = conv.read_scalar(got['stiffness'][-1])
    assert k_valid and abs(k / k_true - 1.0) < 0.03 and k_sigma < 0.03 * k
    d, _, _ = conv.read_scalar(got['deflection'][-1])
    assert abs(d - (x[0] - x[1])) < 1e-3
    state = got['state'][-1]
    assert list(state.name) == list(itf.MASS_NAMES)
    assert abs(state.position[1] - x[1]) < 1e-3
    innov = got['innovation'][-1]
    assert list(innov.name) == ['wheel', 'tyre_deflection']
    assert all(math.isfinite(v) for v in list(innov.position) + list(innov.effort))
    # Every published estimate is finite and stamped with a measurement stamp.
    for msg in got['sinkage'] + got['stiffness']:
        assert math.isfinite(msg.vector.x) and math.isfinite(msg.vector.y)
        assert conv.stamp_to_ns(msg.header.stamp) in truth
    status = node.diagnostic_status()
    values = {kv.key: kv.value for kv in status.values}
    assert values['valid'] == 'True' and float(values['callback_us_mean']) > 0.0


def test_a_stall_as_long_as_the_sensor_queue_loses_no_measurement(rig):
    """With sensor_queue_depth 20 the node does not take while 20 samples of each stream
    arrive (a stall of depth / rate: 20 ms at 1 kHz, 0.1 s here at 200 Hz): it then gets every
    one of them, in order, and the filter takes them all (with the default 5, rclpy's
    sensor-data depth, it kept the last 5 and lost the rest: doc/estimator.md "Keeping
    up")."""
    node, executor, peer, stream, got = rig(sensor_queue_depth=20)
    feed(node, executor, peer, stream, 20)
    front = node.front
    before, updates = front.received['wheel'], front.filter.counters['updates']
    n = 20
    for _ in range(n):
        stream.sample()                 # published, not taken: the node does not spin
    # Delivery is asynchronous; the wait is not what is asserted: with the queue as deep
    # as the stall nothing can be overwritten however late it is taken.
    peer.spin_for(0.5)
    assert peer.spin_until(lambda: (executor.spin_once(timeout_sec=0.005) or True)
                           and front.received['wheel'] >= before + n, 10.0)
    peer.spin_for(0.2)
    executor.spin_once(timeout_sec=0.05)
    assert front.received['wheel'] == before + n
    assert front.received['deflection'] == before + n
    assert sum(front.rejections['wheel'].values()) == 0
    assert front.filter.counters['updates'] == updates + 2 * n
    assert front.filter_time_ns == stream.t_ns


def test_bad_messages_are_rejected_counted_and_never_reach_an_output(rig):
    """Malformed messages reach the front end as their conversion's reason."""
    node, executor, peer, stream, got = rig()
    feed(node, executor, peer, stream, 40)
    bad = []

    def nan(msg):
        msg.position = [math.nan]
        bad.append('non_finite')
        return msg

    def names(msg):
        msg.name = ['soil']
        bad.append('wrong_names')
        return msg

    def zero(msg):
        msg.header.stamp = Time()
        bad.append('zero_stamp')
        return msg

    def old(msg):
        msg.header.stamp = conv.ns_to_stamp(stream.t_ns - 5 * NS)
        bad.append('stale_stamp')
        return msg

    def length(msg):
        msg.position = [0.1, 0.2]
        bad.append('wrong_length')
        return msg

    for override in (nan, names, zero, old, length, nan):
        feed(node, executor, peer, stream, 1, wheel_override=override)
        feed(node, executor, peer, stream, 3)
    for reason in set(bad):
        assert node.front.rejections['wheel'][reason] == bad.count(reason), reason
    for msg in got['sinkage'] + got['deflection'] + got['stiffness']:
        assert all(math.isfinite(v) for v in (msg.vector.x, msg.vector.y, msg.vector.z))
    values = {kv.key: kv.value for kv in node.diagnostic_status().values}
    assert values['wheel_rejected_non_finite'] == '2'


def test_silent_sensors_predict_only_then_invalid(rig):
    """The silence watch runs on the node clock (/clock): predict-only estimates are
    published, then flagged invalid."""
    node, executor, peer, stream, got = rig()
    feed(node, executor, peer, stream, 400)
    last_sample = stream.t_ns
    n_before = len(got['sinkage'])
    # Only the clock moves on: 0.3 s of silence -> predict-only, still valid ...
    for k in range(1, 16):
        stream.set_clock(last_sample + k * 20_000_000)
        for _ in range(10):
            executor.spin_once(timeout_sec=0.005)
    peer.spin_for(0.2)
    later = got['sinkage'][n_before:]
    assert later and node.front.predict_only_steps >= 1
    assert all(conv.stamp_to_ns(m.header.stamp) > last_sample for m in later)
    assert later[-1].vector.z == 1.0
    assert later[-1].vector.y > got['sinkage'][n_before - 1].vector.y   # sigma grows
    # 0.7 s of silence: flagged invalid.
    for k in range(16, 36):
        stream.set_clock(last_sample + k * 20_000_000)
        for _ in range(10):
            executor.spin_once(timeout_sec=0.005)
    peer.spin_for(0.2)
    assert got['sinkage'][-1].vector.z == 0.0
    assert not node.front.estimate_valid()
    assert 'silent' in node.diagnostic_status().message


def test_reset_service_and_runtime_parameters(rig):
    node, executor, peer, stream, got = rig()
    feed(node, executor, peer, stream, 100)
    # Rejected parameters keep the old values and say why.
    for name, value, words in (('gate_chi2', 0.5, 'gate_chi2'),
                               ('accel_noise', math.nan, 'accel_noise'),
                               ('sensor_timeout_s', 0.6, 'invalid_after_s'),
                               ('nominal_profile', 'no_such_soil', 'no_such_soil'),
                               ('tyre', 'hmmwv', 'read-only')):
        old = node.params[name]
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and words in result.reason, (name, result.reason)
        assert node.params[name] == old
    # Accepted ones are applied to the filter.
    assert node.set_parameters([Parameter('accel_noise', value=1.5),
                                Parameter('gate_chi2', value=40.0)])[0].successful
    assert node.front.filter.config.noise.accel_noise == 1.5
    assert node.front.filter.config.gating.gate_chi2 == 40.0
    # The reset service re-initialises on the next measurements.
    client = peer.node.create_client(Trigger, '/estimator/reset')
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    for _ in range(400):
        executor.spin_once(timeout_sec=0.005)
        peer.executor.spin_once(timeout_sec=0.0)
        if future.done():
            break
    assert future.done() and future.result().success
    assert node.front.filter_time_ns is None and node.front.resets == 1
    feed(node, executor, peer, stream, 20)
    assert node.front.filter_time_ns == stream.t_ns
    assert node.front.filter.reinit_reasons.get('service') == 1


def test_known_inputs_force_pressure_and_prior_changes(rig):
    """sensors/actuator_force reaches the force history; command/actuator_force is
    subscribed only with force_input command; sensors/tyre_pressure reaches the low-pass; a
    new nominal profile restarts the filter."""
    node, executor, peer, stream, got = rig()
    front = node.front
    feed(node, executor, peer, stream, 60)
    force_pub = itf.publisher(peer.node, itf.FORCE_COMMAND)
    measured_pub = itf.publisher(peer.node, itf.ACTUATOR_FORCE_SENSOR)
    pressure_pub = itf.publisher(peer.node, itf.PRESSURE_SENSOR)
    assert peer.spin_until(lambda: node.count_publishers(itf.ACTUATOR_FORCE_SENSOR.name) >= 1
                           and (executor.spin_once(timeout_sec=0.0) or True), 10.0)
    t = stream.t_ns
    # Measured: 1000 N at t, 1500 N at t + 10 ms.
    for _ in range(20):
        if front.received['actuator_force'] >= 2:
            break
        measured_pub.publish(conv.make_force(conv.ns_to_stamp(t), 'wheel', 1000.0))
        measured_pub.publish(conv.make_force(conv.ns_to_stamp(t + NS // 100), 'wheel', 1500.0))
        for _ in range(20):
            executor.spin_once(timeout_sec=0.005)
    assert node.params['force_input'] == 'measured'
    assert front.force_at(t + NS // 200) == 1000.0          # measured at or before t + 5 ms
    assert front.force_at(t + NS // 10) == 1500.0
    # The command topic is subscribed only with force_input command (the controller takes a
    # matched subscriber for the plant).
    assert force_pub.get_subscription_count() == 0
    assert node.set_parameters([Parameter('force_input', value='command')])[0].successful
    assert front.values['force_input'] == 'command'
    assert front.force_at(t + NS // 10) == 0.0             # no command yet
    assert peer.spin_until(lambda: force_pub.get_subscription_count() >= 1
                           and (executor.spin_once(timeout_sec=0.0) or True), 10.0)
    for _ in range(20):
        if front.received['force'] >= 1:
            break
        force_pub.publish(conv.make_force(conv.ns_to_stamp(t), 'wheel', -2500.0))
        for _ in range(20):
            executor.spin_once(timeout_sec=0.005)
    assert front.force_at(t + NS // 10) == -2500.0
    assert node.set_parameters([Parameter('force_input', value='none')])[0].successful
    assert peer.spin_until(lambda: force_pub.get_subscription_count() == 0
                           and (executor.spin_once(timeout_sec=0.0) or True), 10.0)
    assert front.force_at(t + NS // 10) == 0.0
    result = node.set_parameters([Parameter('force_input', value='guessed')])[0]
    assert not result.successful and 'force_input' in result.reason
    # The stream's pressure (276 kPa) has reached the low-pass; an impossible one is counted.
    assert front.pressure_kpa == pytest.approx(276.0, abs=2.0)
    for _ in range(20):
        if front.rejections['pressure']['out_of_range'] >= 1:
            break
        pressure_pub.publish(conv.make_pressure(conv.ns_to_stamp(t + NS // 100), 'wheel', 5e6,
                                                0.0))
        for _ in range(20):
            executor.spin_once(timeout_sec=0.005)
    assert front.rejections['pressure']['out_of_range'] >= 1
    # A new nominal profile re-initialises the filter with its priors.
    assert node.set_parameters([Parameter('nominal_profile', value='lete_sand')])[0].successful
    assert front.filter_time_ns is None
    assert front.filter.config.soil.name == 'lete_sand'


def test_filter_events_are_logged_once_per_diagnostics_period(rig, capfd):
    """A model change, a clamp or a re-initialisation since the last diagnostics period
    gives one WARN naming the counts, the stiffness and the sinkage; a quiet period none."""
    node, executor, peer, stream, got = rig()
    node.publish_diagnostics()
    capfd.readouterr()
    node.publish_diagnostics()
    assert 'since the last report' not in capfd.readouterr().err
    f = node.front.filter
    f.counters['model_change'] = f.counters.get('model_change', 0) + 2
    f.counters['stiffness_clamped'] = 1
    f.reinit_reasons['persistent_rejection'] = 2
    status = node.publish_diagnostics()
    err = capfd.readouterr().err
    assert 'WARN' in err and 'filter_model_change +2, filter_stiffness_clamped +1, ' \
        'reinit_persistent_rejection +2 since the last report; stiffness ' in err, err
    node.publish_diagnostics()
    assert 'since the last report' not in capfd.readouterr().err
    # The status names the node and carries the parameter counters.
    assert status.name == 'estimator: estimator' and status.hardware_id == '/estimator'
    values = {kv.key: kv.value for kv in status.values}
    assert values['parameter_rejections'] == '0' and values['filter_model_change'] == '2'


def test_doc_parameter_table_lists_every_parameter():
    doc = os.path.join(REPO, 'doc', 'estimator.md')
    with open(doc, encoding='utf-8') as stream:
        text = stream.read()
    assert markdown_table(SCHEMA) in text


def _simulator_available():
    try:
        import tyre_soil_ros.simulator_node  # noqa: F401
    except Exception:  # noqa: BLE001 - not written yet or broken: skip with the reason
        return False
    return True


@pytest.mark.skipif(not _simulator_available(), reason='simulator node not importable')
def test_process_estimator_fed_by_the_real_simulator_tracks_ground_truth(domain_id, tmp_path):
    """Real processes: the estimator's sinkage and stiffness track the simulator's truth."""
    sim_log, est_log = tmp_path / 'simulator.log', tmp_path / 'estimator.log'
    with NodeProcess('simulator', ['--ros-args', '-p', 'soil_profile:=paper_loose_sand'],
                     domain_id=domain_id, log_path=str(sim_log)), \
            NodeProcess('estimator', [], domain_id=domain_id, log_path=str(est_log)) as est, \
            Peer(domain_id) as peer:
        truth_zs, truth_k, est_zs, est_k = (peer.collect(t.name, t.type, t.qos) for t in (
            itf.TRUTH_SINKAGE, itf.TRUTH_STIFFNESS, itf.ESTIMATE_SINKAGE, itf.ESTIMATE_STIFFNESS))
        assert peer.spin_until(lambda: len(est_zs) >= 600, START_TIMEOUT_S), \
            (len(est_zs), est_log.read_text()[-2000:] if est_log.exists() else '')
        peer.spin_for(0.3)
        assert est.alive()
    truth = {conv.stamp_to_ns(m.header.stamp): m.vector.x for m in truth_zs}
    k_truth = {conv.stamp_to_ns(m.header.stamp): m.vector.x for m in truth_k}
    pairs = [(conv.stamp_to_ns(m.header.stamp), m.vector.x, truth[conv.stamp_to_ns(
        m.header.stamp)]) for m in est_zs if conv.stamp_to_ns(m.header.stamp) in truth]
    assert len(pairs) >= 30                        # stamped with the measurement stamps
    late = pairs[len(pairs) // 2:]
    err = np.array([e - t for _, e, t in late])
    assert np.sqrt(np.mean(err ** 2)) < 0.5e-3     # raw sensor-derived error is 0.71 mm
    k_pairs = [(m.vector.x, k_truth[conv.stamp_to_ns(m.header.stamp)]) for m in est_k
               if conv.stamp_to_ns(m.header.stamp) in k_truth]
    k_est, k_true = k_pairs[-1]
    assert abs(k_est / k_true - 1.0) < 0.05
