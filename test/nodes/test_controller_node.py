"""Controller node wiring: in-process with a driven /clock, and the real executable.

The loop logic (pairing, safe state, watchdog rule, actuator check, latency, diagnostics
values) is tested without DDS in test/loop/test_controller_loop.py; these tests check that
messages reach it and that what it returns is published, stamped and on the right topics.
"""

import time

from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
import pytest

from ros_helpers import config_file, InProcessNode, NodeProcess, Peer, START_TIMEOUT_S
from tyre_soil_ros import conversions as conv
from tyre_soil_ros import interfaces as itf
from tyre_soil_ros.controller_node import ControllerNode

NS = 1_000_000_000
T0 = 1_000 * NS            # sim time origin of the in-process tests
LOAD = 16_929.0
STATE = {name: i for i, name in enumerate(itf.CONTROLLER_STATE_NAMES)}


class Harness(InProcessNode):
    """The controller on a private context with use_sim_time, and a Peer driving /clock."""

    def __init__(self, domain_id, **overrides):
        params = [Parameter('use_sim_time', value=True)]
        params += [Parameter(k, value=v) for k, v in overrides.items()]
        super().__init__(domain_id, ControllerNode, params, (
            ('clock', itf.CLOCK), ('sinkage', itf.ESTIMATE_SINKAGE),
            ('deflection', itf.ESTIMATE_DEFLECTION), ('load', itf.LOAD_SENSOR)))
        n = self.peer.node
        self.force = self.peer.collect(*itf.FORCE_COMMAND)
        self.pressure = self.peer.collect(*itf.PRESSURE_COMMAND)
        self.state = self.peer.collect(*itf.CONTROLLER_STATE)
        self.diag = self.peer.collect(*itf.DIAGNOSTICS)
        self.now = T0
        # Both ways: the controller closes its loop only once a command subscriber matched.
        assert self.spin_until(lambda: all(
            p.get_subscription_count() > 0 for p in self.pub.values()) and
            self.node._pub_force.get_subscription_count() > 0 and
            self.node._pub_pressure.get_subscription_count() > 0, 10.0), 'discovery timed out'
        self.set_clock(T0)
        if overrides.get('actuation') == 'pressure':
            # Pressure actuation closes the loop only once the tyre pressure is known.
            tyre = itf.publisher(n, itf.PRESSURE_SENSOR)
            for _ in range(100):
                tyre.publish(conv.make_pressure(conv.ns_to_stamp(T0), 'wheel', 276e3))
                if self.spin_until(lambda: self.node.loop.pressure_known, 0.1):
                    break
            assert self.node.loop.pressure_known, 'tyre pressure not received'

    def set_clock(self, ns):
        self.now = ns
        msg = Clock(clock=conv.ns_to_stamp(ns))
        for _ in range(50):   # re-sent: the first message may race the end of discovery
            self.pub['clock'].publish(msg)
            if self.spin_until(lambda: self.node.now_ns() == ns, 0.1):
                return
        raise AssertionError('clock not received')

    def send(self, sinkage, deflection, stamp_ns=None, valid=True, load=LOAD, update=True):
        """Publish a load and an estimate pair; wait for the answer (``update``) or for the
        node to reject it."""
        ns = self.now if stamp_ns is None else stamp_ns
        stamp = conv.ns_to_stamp(ns)
        loop = self.node.loop
        updates, rejected = loop.updates, sum(loop.rejections.values())
        self.pub['load'].publish(conv.make_force(stamp, 'wheel', load))
        self.pub['deflection'].publish(conv.make_scalar(stamp, 'wheel', deflection, 1e-4,
                                                        valid))
        self.pub['sinkage'].publish(conv.make_scalar(stamp, 'wheel', sinkage, 1e-4, valid))
        if not update:
            return self.spin_until(
                lambda: sum(loop.rejections.values()) > rejected, 5.0)

        def answered():
            return loop.updates > updates and all(
                msgs and conv.stamp_to_ns(msgs[-1].header.stamp) == ns
                for msgs in (self.force, self.pressure, self.state))
        return self.spin_until(answered, 5.0)


@pytest.fixture
def harness(domain_id, request):
    h = Harness(domain_id, **getattr(request, 'param', {}))
    yield h
    h.close()


GAINS = {'kp': 1e5, 'ki': 1e6, 'kd': 0.0, 'watchdog_period_s': 0.05,
         'estimate_timeout_s': 0.2}


@pytest.mark.parametrize('harness', [GAINS], indirect=True)
def test_commands_answer_estimates_with_their_stamp(harness):
    h = harness
    # Start-up: no estimate -> safe state; the watchdog publishes the hold: zero force, and
    # no pressure command until the tyre pressure is known (a blind nominal would be a jump).
    h.set_clock(T0 + 60_000_000)
    assert h.spin_until(lambda: h.state and h.state[-1].position[STATE['safe_state']] == 1.0,
                        5.0)
    assert not h.pressure
    assert h.force[-1].wrench.force.z == 0.0
    # A measured tyre pressure becomes the held one (test/test_robustness_faults.py checks a
    # pressure other than the nominal after a controller restart).
    tyre = itf.publisher(h.peer.node, itf.PRESSURE_SENSOR)
    assert h.spin_until(lambda: tyre.get_subscription_count() > 0, 10.0)
    for _ in range(50):      # best effort: re-sent until the node has it
        tyre.publish(conv.make_pressure(conv.ns_to_stamp(T0 + 60_000_000), 'wheel', 276e3))
        if h.spin_until(lambda: h.node.loop.pressure_known, 0.1):
            break
    assert h.node.loop.pressure_known, h.node.loop.rejections
    h.set_clock(T0 + 100_000_000)   # the next watchdog tick (period 50 ms)
    assert h.spin_until(lambda: h.pressure and h.pressure[-1].fluid_pressure == 276e3, 5.0)
    sink, defl = 0.10, 0.04
    e = defl - sink                                       # deflection mode: e = delta - Zs
    stamps = [T0 + 100_000_000 + k * 10_000_000 for k in range(3)]
    forces = []
    for s in stamps:
        h.set_clock(s)
        assert h.send(sink, defl)
        msg = h.force[-1]
        assert conv.stamp_to_ns(msg.header.stamp) == s     # answers that estimate
        assert conv.stamp_to_ns(h.pressure[-1].header.stamp) == s
        forces.append(msg.wrench.force.z)
    # Answered: the tyre pressure is not read any more (its bytes are not even parsed).
    assert not h.node.loop.wants_pressure
    rejections = dict(h.node.loop.rejections)
    h.node.on_pressure(b'\x00\x01\x00\x00')
    assert h.node.loop.rejections == rejections
    # Bumpless start from the safe state's zero force, then forward-Euler PI:
    # u1 = 0; u2 = Ki e dt1 (dt1 = watchdog period, no history); u3 = u2 + Ki e dt.
    assert forces[0] == pytest.approx(0.0, abs=1e-9)
    assert forces[1] == pytest.approx(1e6 * e * 0.05, rel=1e-9)
    assert forces[2] == pytest.approx(1e6 * e * (0.05 + 0.01), rel=1e-9)
    # Negative force -> lower equivalent pressure, rate-limited at 10 kPa/s.
    p = [m.fluid_pressure for m in h.pressure[-3:]]
    assert p[0] == pytest.approx(276e3)
    assert 276e3 - 10e3 * 0.01 * 2 - 1e-6 <= p[2] < p[1] < 276e3
    assert h.state[-1].position[STATE['safe_state']] == 0.0
    assert h.state[-1].position[STATE['error']] == pytest.approx(e)
    # /diagnostics: the loop's status; the age of an estimate answered at once is 0 ms, and
    # each publication starts a new window of the largest age.
    status = h.node.publish_diagnostics()
    assert h.spin_until(lambda: any(st.name == 'controller: controller' and
                                    st.hardware_id == '/controller'
                                    for msg in h.diag for st in msg.status), 5.0)
    values = {kv.key: kv.value for kv in status.values}
    assert status.level == DiagnosticStatus.OK and status.message == 'closed loop'
    assert values['estimate_age_ms'] == '0' and values['updates'] == '3'
    assert h.node.loop.estimate_age_max_ns is None


@pytest.mark.parametrize('harness', [GAINS], indirect=True)
def test_safe_state_within_timeout_plus_period_and_bumpless_resume(harness):
    """The watchdog timer runs on the node clock (sim time) with watchdog_period_s."""
    h = harness
    last = T0 + 100_000_000
    for k in range(5):
        h.set_clock(last + k * 10_000_000)
        assert h.send(0.10, 0.04)
    last_valid = h.now
    held = h.pressure[-1].fluid_pressure
    assert held < 276e3
    # Drive the clock in 10 ms steps without estimates; find when the safe state appears.
    entered = None
    t = last_valid
    while t < last_valid + 1 * NS:
        t += 10_000_000
        h.set_clock(t)
        h.spin_until(lambda: False, 0.02)
        if h.node.loop.safe:
            entered = t
            break
    assert entered is not None
    assert entered - last_valid <= 0.2 * NS + 0.05 * NS + 10_000_000
    assert entered - last_valid > 0.2 * NS
    assert h.spin_until(lambda: h.force[-1].wrench.force.z == 0.0, 2.0)
    assert h.pressure[-1].fluid_pressure == pytest.approx(held)       # pressure held
    assert h.node.loop.safe_reason == 'stale_estimate'
    status = h.node.diagnostic_status()
    assert status.level == conv.LEVELS['warn'] and 'stale_estimate' in status.message
    # Valid estimates return: the force continues from the safe zero and the pressure moves
    # from the hold at its rate limit (10 kPa/s over the first dt, the watchdog period).
    h.set_clock(t + 10_000_000)
    assert h.send(0.10, 0.04)
    assert h.force[-1].wrench.force.z == pytest.approx(0.0, abs=1e-9)
    assert abs(h.pressure[-1].fluid_pressure - held) <= 10e3 * 0.05 + 1e-6
    h.set_clock(t + 20_000_000)
    assert h.send(0.10, 0.04)
    assert abs(h.pressure[-1].fluid_pressure - held) <= 10e3 * 0.05 + 1e-6
    assert not h.node.loop.safe


@pytest.mark.parametrize('harness', [GAINS], indirect=True)
def test_invalid_estimates_enter_safe_state_and_are_counted(harness):
    h = harness
    h.set_clock(T0 + 100_000_000)
    assert h.send(0.10, 0.04)
    assert not h.node.loop.safe
    h.set_clock(T0 + 110_000_000)
    assert h.send(0.10, 0.04, valid=False, update=False)   # flagged by the estimator
    assert h.node.loop.safe and h.node.loop.safe_reason == 'flagged_invalid'
    assert h.force[-1].wrench.force.z == 0.0
    h.set_clock(T0 + 120_000_000)
    assert h.send(float('nan'), 0.04, update=False)
    assert h.node.loop.rejections['non_finite'] >= 1
    assert h.spin_until(lambda: h.node.loop.rejections['flagged_invalid'] >= 2, 5.0)
    h.set_clock(T0 + 130_000_000)
    assert h.send(5.0, 0.04, update=False)                # beyond max_sinkage_m
    assert h.node.loop.rejections['out_of_range'] >= 1 and h.node.loop.safe
    h.set_clock(T0 + 140_000_000)
    assert h.send(0.10, 0.04, stamp_ns=T0 - 200_000_000, update=False)  # stale stamp
    assert h.spin_until(lambda: h.node.loop.rejections['stale_stamp'] >= 2, 5.0)   # the pair
    values = {kv.key: kv.value for kv in h.node.diagnostic_status().values}
    assert values['rejected_flagged_invalid'] == '2'
    assert values['safe_state'] == 'True'


@pytest.mark.parametrize('harness', [dict(GAINS, actuation='force')], indirect=True)
def test_loop_stays_open_until_a_plant_subscribes_to_the_command(harness):
    """Valid estimates do not close the loop while the command topic has no matched
    subscriber (a command published before discovery matched the plant is lost)."""
    h = harness
    node = h.peer.node
    for sub in list(node.subscriptions):
        if sub.topic_name.endswith(itf.FORCE_COMMAND.name):
            node.destroy_subscription(sub)
    assert h.spin_until(lambda: h.node._pub_force.get_subscription_count() == 0, 10.0)
    h.set_clock(T0 + 10_000_000)
    assert h.send(0.10, 0.04, update=False)
    assert h.node.loop.rejections['no_plant'] == 1 and h.node.loop.updates == 0
    assert h.node.loop.safe and h.node.loop.safe_reason == 'no_plant'
    values = {kv.key: kv.value for kv in h.node.diagnostic_status().values}
    assert values['safe_reason'] == 'no_plant' and values['rejected_no_plant'] == '1'
    # The plant appears: the next valid pair closes the loop.
    h.force = h.peer.collect(*itf.FORCE_COMMAND)
    assert h.spin_until(lambda: h.node._pub_force.get_subscription_count() == 1, 10.0)
    h.set_clock(T0 + 20_000_000)
    assert h.send(0.10, 0.04)
    loop = h.node.loop
    assert not loop.safe and loop.updates == 1 and loop.rejections['no_plant'] == 1


@pytest.mark.parametrize('harness', [GAINS], indirect=True)
def test_measured_actuator_force_reaches_the_check(harness):
    """sensors/actuator_force (best effort) is compared with the commands published: 5 kN
    applied while 0 N was commanded is not following (the logic: test/loop)."""
    h = harness
    t = T0 + 10_000_000
    h.set_clock(t)
    assert h.send(0.10, 0.04)                        # closes the loop at 0 N
    pub = itf.publisher(h.peer.node, itf.ACTUATOR_FORCE_SENSOR)
    assert h.spin_until(lambda: pub.get_subscription_count() > 0, 10.0)
    for _ in range(100):
        pub.publish(conv.make_force(conv.ns_to_stamp(t), 'wheel', 5000.0))
        if h.spin_until(lambda: h.node.loop.actuator.measured_ns == t, 0.05):
            break
    assert h.node.loop.actuator.following is False and h.node.loop.actuator.episodes == 1
    status = h.node.diagnostic_status()
    values = {kv.key: kv.value for kv in status.values}
    assert status.level == DiagnosticStatus.WARN and 'plant not following' in status.message
    assert values['actuator_following'] == 'False' and values['actuator_applied_n'] == '5000'
    # A measurement stamped before it is refused (re-sent: best effort).
    for _ in range(100):
        pub.publish(conv.make_force(conv.ns_to_stamp(t - 1), 'wheel', 0.0))
        if h.spin_until(lambda: h.node.loop.rejections['actuator_force_out_of_order'], 0.05):
            break
    assert h.node.loop.rejections['actuator_force_out_of_order'] >= 1


@pytest.mark.parametrize('harness', [GAINS], indirect=True)
def test_malformed_measurement_rate_inputs_are_rejected_with_their_reason(harness):
    """Load and actuator force arrive serialized (raw subscriptions, conversions.cdr_force):
    a non-finite wrench or a stale stamp is still rejected by reason and counted, and the
    last good load stays in use; a sigma below 0 on an estimate is refused as such."""
    h = harness
    loop = h.node.loop
    assert h.send(0.10, 0.04, load=LOAD)
    assert loop.load_n == LOAD
    force = itf.publisher(h.peer.node, itf.ACTUATOR_FORCE_SENSOR)
    assert h.spin_until(lambda: force.get_subscription_count() > 0, 10.0)
    stamp = conv.ns_to_stamp(h.now)
    bad_load = conv.make_force(stamp, 'wheel', 1000.0)
    bad_load.wrench.torque.x = float('nan')
    stale = conv.make_force(conv.ns_to_stamp(h.now - 10 * NS), 'wheel', 0.0)
    for pub, msg, reason in ((h.pub['load'], bad_load, 'load_non_finite'),
                             (force, stale, 'actuator_force_stale_stamp')):
        for _ in range(100):           # re-sent: best effort
            pub.publish(msg)
            if h.spin_until(lambda: loop.rejections.get(reason, 0) >= 1, 0.05):
                break
        assert loop.rejections.get(reason, 0) >= 1, (reason, loop.rejections)
    assert loop.load_n == LOAD and loop.actuator.measured_ns is None
    h.pub['sinkage'].publish(conv.make_scalar(stamp, 'wheel', 0.1, -1.0))
    assert h.spin_until(lambda: loop.rejections['negative_sigma'] >= 1, 5.0)
    assert loop.safe and loop.safe_reason == 'negative_sigma'


@pytest.mark.parametrize('harness', [GAINS], indirect=True)
def test_parameters_are_validated_all_or_nothing(harness):
    node = harness.node
    result = node.set_parameters([Parameter('kp', value=-1.0)])[0]
    assert not result.successful and 'kp' in result.reason
    result = node.set_parameters_atomically([Parameter('kp', value=2e5),
                                             Parameter('ctis_min_kpa', value=650.0),
                                             Parameter('ctis_max_kpa', value=600.0)])
    assert not result.successful and 'ctis_min_kpa' in result.reason
    assert node.loop.ctrl.config.pid.kp == 1e5 and node.get_parameter('kp').value == 1e5
    result = node.set_parameters([Parameter('mode', value='sinkage')])[0]
    assert not result.successful and 'mode' in result.reason
    result = node.set_parameters_atomically([Parameter('kp', value=2e5),
                                             Parameter('mode', value='target'),
                                             Parameter('target_sinkage_m', value=0.09)])
    assert result.successful
    assert node.loop.ctrl.config.pid.kp == 2e5 and node.loop.ctrl.config.mode == 'target'
    assert node.loop.ctrl.config.target_sinkage_m == 0.09
    result = node.set_parameters([Parameter('watchdog_period_s', value=0.1)])[0]
    assert not result.successful and 'read-only' in result.reason
    # Over the parameter service, as `ros2 param set` does: rejected with the reason, counted
    # on /diagnostics (a bound of the descriptor is refused by rclpy before the count).
    rejections = node.params.rejections
    client = harness.peer.node.create_client(SetParameters, '/controller/set_parameters')
    assert harness.spin_until(client.service_is_ready, 10.0)
    future = client.call_async(SetParameters.Request(
        parameters=[Parameter('ctis_min_kpa', value=700.0).to_parameter_msg()]))
    assert harness.spin_until(future.done, 10.0)
    result = future.result().results[0]
    assert not result.successful and 'ctis_min_kpa = 700 must be below' in result.reason
    assert node.loop.ctrl.config.mapping.ctis.pressure_min_kpa == 100.0
    values = {kv.key: kv.value for kv in node.diagnostic_status().values}
    assert values['parameter_rejections'] == str(rejections + 1)
    assert values['last_parameter_rejection'] == result.reason


def test_controller_executable_closes_and_opens(domain_id, tmp_path):
    """The real `controller` process answers estimates and falls back to the safe state."""
    args = ['--ros-args', '--params-file', config_file('controller.yaml')]
    with NodeProcess('controller', args, domain_id, log_path=tmp_path / 'controller.log'), \
            Peer(domain_id) as peer:
        n = peer.node
        pubs = [itf.publisher(n, topic) for topic in
                (itf.ESTIMATE_SINKAGE, itf.ESTIMATE_DEFLECTION, itf.LOAD_SENSOR)]
        force = peer.collect(*itf.FORCE_COMMAND)
        state = peer.collect(*itf.CONTROLLER_STATE)
        assert peer.spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs)
                               and len(force) > 0, START_TIMEOUT_S), \
            'controller did not come up'
        sent = set()
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            now = n.get_clock().now().nanoseconds
            stamp = conv.ns_to_stamp(now)
            pubs[2].publish(conv.make_force(stamp, 'wheel', LOAD))
            pubs[1].publish(conv.make_scalar(stamp, 'wheel', 0.04, 1e-4))
            pubs[0].publish(conv.make_scalar(stamp, 'wheel', 0.10, 1e-4))
            sent.add(now)
            peer.spin_for(0.02)
        answered = [conv.stamp_to_ns(m.header.stamp) for m in force]
        assert len(sent & set(answered)) >= 10              # commands carry estimate stamps
        active = [m for m in state if m.position[STATE['safe_state']] == 0.0]
        assert active and all(m.position[STATE['output']] <= 0.0 for m in active)
        # Estimates stop: zero force within the timeout (0.2 s) + one period (0.05 s).
        count = len(force)
        assert peer.spin_until(lambda: any(m.wrench.force.z == 0.0 for m in force[count:]),
                               3.0)
