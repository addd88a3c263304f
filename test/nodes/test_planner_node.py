"""Planner node wiring: in-process on a private context, and the real executable.

The decision, the limit guard and the bad-input rules are tested without DDS in
test/loop/test_planner_loop.py; these tests check that messages reach the loop, that its
outputs are published on the documented topics with their names and units, and that a
parameter request over the service is refused or accepted with its reason.
"""

import math
import time

from rcl_interfaces.srv import SetParameters
import pytest
from rclpy.parameter import Parameter

from ros_helpers import config_file, InProcessNode, NodeProcess, Peer, START_TIMEOUT_S
from tyre_soil_ros import conversions as conv
from tyre_soil_ros import interfaces as itf
from tyre_soil_ros.core.mobility import optimise
from tyre_soil_ros.core.profiles import load_profiles
from tyre_soil_ros.planner_node import PlannerNode

F = 16_929.0
SAND = load_profiles()['dry_sand_lll']
K = SAND.modulus(0.335)
PRED = {name: i for i, name in enumerate(itf.PLANNER_PREDICTION_NAMES)}


class Harness(InProcessNode):
    """The planner on its own context and a Peer publishing its inputs (wall clock)."""

    def __init__(self, domain_id, **overrides):
        params = [Parameter(k, value=v) for k, v in overrides.items()]
        super().__init__(domain_id, PlannerNode, params, (
            ('speed', itf.SPEED_SENSOR), ('load', itf.LOAD_SENSOR),
            ('pressure', itf.PRESSURE_SENSOR), ('k', itf.ESTIMATE_BEKKER_K),
            ('n', itf.ESTIMATE_BEKKER_N), ('sinkage', itf.ESTIMATE_SINKAGE)))
        self.command = self.peer.collect(*itf.PRESSURE_COMMAND)
        self.prediction = self.peer.collect(*itf.PLANNER_PREDICTION)
        self.advisory = self.peer.collect(*itf.PLANNER_MAX_SAFE_SPEED)
        self.diag = self.peer.collect(*itf.DIAGNOSTICS)
        assert self.spin_until(lambda: all(p.get_subscription_count() > 0
                                           for p in self.pub.values())
                               and self.node._pub_pressure.get_subscription_count() > 0,
                               10.0), 'discovery timed out'

    def send(self, speed_mps=30 / 3.6, pressure_kpa=276.0, soil=True, load=F):
        stamp = conv.ns_to_stamp(self.node.now_ns())
        self.pub['speed'].publish(conv.make_speed(stamp, 'wheel', speed_mps))
        self.pub['load'].publish(conv.make_force(stamp, 'wheel', load))
        self.pub['pressure'].publish(conv.make_pressure(stamp, 'wheel', pressure_kpa * 1e3))
        self.pub['sinkage'].publish(conv.make_scalar(stamp, 'wheel', 0.1, 1e-3))
        if soil:
            self.pub['k'].publish(conv.make_scalar(stamp, 'wheel', K, 0.05 * K))
            self.pub['n'].publish(conv.make_scalar(stamp, 'wheel', SAND.n, 0.02, True))

    def set_parameters(self, **values):
        client = self.peer.node.create_client(SetParameters, '/planner/set_parameters')
        assert self.spin_until(client.service_is_ready, 10.0)
        future = client.call_async(SetParameters.Request(parameters=[
            Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]))
        assert self.spin_until(future.done, 10.0)
        return future.result().results[0]

    def status(self):
        return {kv.key: kv.value for kv in self.node.diagnostic_status().values}


@pytest.fixture
def harness(domain_id):
    h = Harness(domain_id)
    yield h
    h.close()


def test_inputs_reach_the_loop_and_the_outputs_are_published(harness):
    h = harness
    loop = h.node.loop
    assert h.spin_until(lambda: (h.send() or True) and loop.soil is not None
                        and loop.pressure_kpa is not None and loop.speed_mps is not None
                        and loop.sinkage_m == 0.1, 5.0), 'inputs did not arrive'
    assert loop.speed_mps == pytest.approx(30 / 3.6) and loop.load_n == F
    assert loop.bekker['k'][0] == pytest.approx(K) and loop.bekker['n'] == (SAND.n, 0.02, True)
    count = len(h.command)
    # The timer decides every 0.1 s: wait for two more decisions (0.2 s; 3 s bound on a busy
    # machine).
    assert h.spin_until(lambda: (h.send() or True) and len(h.command) >= count + 2
                        and h.prediction and h.advisory, 3.0)
    cmd, pred, adv = h.command[-1], h.prediction[-1], h.advisory[-1]
    expected = optimise(loop.soil, F, 35.0, 276.0, loop.model)
    assert expected.binding_constraint == 'speed_min_pressure'
    assert list(pred.name) == list(itf.PLANNER_PREDICTION_NAMES)
    p = pred.position
    # Rate-limited from 276 kPa towards the optimum, 1 kPa per decision.
    assert 144.3e3 <= cmd.fluid_pressure < 276e3
    assert p[PRED['target']] == pytest.approx(expected.optimal_pressure_kpa * 1e3)
    assert p[PRED['resistance_target']] == pytest.approx(expected.resistance_optimal_n)
    assert p[PRED['saving']] == pytest.approx(expected.saving_n)
    assert itf.PLANNER_CONSTRAINTS[int(p[PRED['binding']])] == 'speed_min_pressure'
    assert p[PRED['sinkage_estimated']] == 0.1 and p[PRED['soil_estimated']] == 1.0
    assert p[PRED['max_safe_speed']] == pytest.approx(105.0 / 3.6)   # at 276 kPa measured
    assert adv.twist.linear.x == pytest.approx(105.0 / 3.6)
    # One decision, one stamp on its three outputs.
    stamp = conv.stamp_to_ns(pred.header.stamp)
    assert stamp in {conv.stamp_to_ns(m.header.stamp) for m in h.command}
    assert stamp in {conv.stamp_to_ns(m.header.stamp) for m in h.advisory}
    status = h.node.publish_diagnostics()
    assert status.name == 'planner: planner'
    values = h.status()
    assert values['binding_constraint'] == 'speed_min_pressure'
    assert values['other_pressure_commanders'] == '0'


def test_loosening_over_the_service_is_refused_while_moving_and_accepted_at_standstill(
        harness):
    h = harness
    loop = h.node.loop
    assert h.spin_until(lambda: (h.send(speed_mps=20.0) or True)
                        and loop.speed_mps == 20.0, 5.0)
    result = h.set_parameters(max_deflection_ratio=0.5)
    assert not result.successful
    assert result.reason.startswith('refused: loosening a safety limit while the vehicle '
                                    'moves at 20.00 m/s')
    assert h.node.params['max_deflection_ratio'] == 0.35
    assert h.status()['rejected_loosen_while_moving'] == '1'
    assert h.set_parameters(max_deflection_ratio=0.3).successful      # tighter: accepted
    assert loop.model.limits.max_deflection_ratio == 0.3
    # Mistyped speed tables: 14.4 for 144.4 kPa is not monotone; 104.4 is a loosening.
    result = h.set_parameters(speed_table_pressures_kpa=[63.7, 84.9, 14.4, 276.0])
    assert not result.successful and 'SpeedTable is not monotone' in result.reason
    result = h.set_parameters(speed_table_pressures_kpa=[63.7, 84.9, 104.4, 276.0])
    assert not result.successful and 'speed_table [' in result.reason
    assert h.spin_until(lambda: (h.send(speed_mps=0.0) or True) and loop.speed_mps == 0.0,
                        5.0)
    assert h.set_parameters(max_deflection_ratio=0.5).successful
    values = h.status()
    assert values['limit_loosenings'] == '1'
    assert values['last_limit_loosening'].startswith('max_deflection_m 0.0653')
    assert '0.065325 -> 0.108875' in values['last_limit_loosening']
    assert values['last_limit_loosening'].endswith('(loosened) at speed 0.00 m/s')


def test_a_non_finite_speed_message_is_counted_and_the_setpoint_held(harness):
    h = harness
    loop = h.node.loop
    assert h.spin_until(lambda: (h.send() or True) and loop.limiter is not None, 5.0)
    bad = conv.make_speed(conv.ns_to_stamp(h.node.now_ns()), 'wheel', 1.0)
    bad.twist.angular.z = math.nan
    h.pub['speed'].publish(bad)
    h.pub['speed'].publish(conv.make_speed(conv.ns_to_stamp(h.node.now_ns()), 'wheel', -2.0))
    assert h.spin_until(lambda: loop.rejections['speed_non_finite'] >= 1
                        and loop.rejections['speed_negative'] >= 1, 5.0)
    assert loop.speed_mps == pytest.approx(30 / 3.6)


def test_planner_executable_starts_and_commands(domain_id, tmp_path):
    """The real `planner` process (ros2 run tyre_soil_ros planner) with its shipped file."""
    args = ['--ros-args', '--params-file', config_file('planner.yaml')]
    with NodeProcess('planner', args, domain_id, log_path=tmp_path / 'planner.log'), \
            Peer(domain_id) as peer:
        n = peer.node
        pubs = {t.name: itf.publisher(n, t) for t in (itf.SPEED_SENSOR, itf.LOAD_SENSOR,
                                                      itf.PRESSURE_SENSOR)}
        command = peer.collect(*itf.PRESSURE_COMMAND)
        diag = peer.collect(*itf.DIAGNOSTICS)
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline and not (command and diag):
            stamp = conv.ns_to_stamp(n.get_clock().now().nanoseconds)
            pubs['sensors/speed'].publish(conv.make_speed(stamp, 'wheel', 10.0))
            pubs['sensors/load'].publish(conv.make_force(stamp, 'wheel', F))
            pubs['sensors/tyre_pressure'].publish(conv.make_pressure(stamp, 'wheel', 200e3))
            peer.spin_for(0.05)
        assert command, 'no command/tyre_pressure from the planner process'
        # No soil estimate: the measured 200 kPa is held (above p_min(36 + 5 km/h) = 144 kPa).
        assert command[-1].fluid_pressure == pytest.approx(200e3)
        names = [s.name for m in diag for s in m.status]
        assert 'planner: planner' in names
