"""The vehicle's nodes and hosts in-process: wheels in their namespaces on one context, the
planner commanding every wheel, the host's parameters, bad vehicle and route files.

The loops' logic is tested without DDS in test/loop/test_vehicle_loops.py and the three
processes together in test/system/test_vehicle_loop.py.
"""

import math

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from ros_helpers import Peer
from tyre_soil_ros import conversions as conv
from tyre_soil_ros import interfaces as itf
from tyre_soil_ros.bringup import main as bringup_main
from tyre_soil_ros.vehicle_host import file_parameters, node_parameters, parse_wheels

WHEELS = ('fl', 'fr', 'rl', 'rr')


class Context:
    """A private rclpy context and an executor for nodes built on it."""

    def __init__(self, domain_id):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = []

    def add(self, nodes):
        for node in nodes:
            self.executor.add_node(node)
            self.nodes.append(node)
        return nodes

    def spin(self, peer, until, timeout):
        import time
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not until():
            self.executor.spin_once(timeout_sec=0.005)
            peer.executor.spin_once(timeout_sec=0.005)
        return until()

    def close(self):
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def test_the_vehicle_simulator_hosts_every_wheel_in_its_namespace(domain_id):
    from tyre_soil_ros.vehicle_simulator_node import VehicleSimulatorNode
    ctx = Context(domain_id)
    with Peer(domain_id) as peer:
        loads = {w: peer.collect(*itf.wheel_topic(f'/wheel_{w}', itf.LOAD_SENSOR))
                 for w in WHEELS}
        reserve = peer.collect(*itf.VEHICLE_RESERVE)
        try:
            # 35 s into the demo route: braking (load moves forward), on the road.
            node = VehicleSimulatorNode(context=ctx.context, parameter_overrides=[
                Parameter('route_start_s', value=35.0), Parameter('paused', value=True)])
            ctx.add(node.nodes)
            names = sorted(n.get_fully_qualified_name() for n in node.nodes)
            assert names == ['/vehicle_simulator'] + [f'/wheel_{w}/simulator'
                                                      for w in WHEELS]
            wheel = node.wheel_nodes['rl']
            # On the road (the route's lean_clay_wes_22, the plant's own soil).
            assert wheel.get_parameter('soil_profile').value == 'lean_clay_wes_22'
            assert wheel.get_parameter('paused').value is True

            def step():                       # 20 ms per call, until the peer has heard
                node.advance(20)
                return all(loads.values()) and len(reserve) >= 3
            assert ctx.spin(peer, step, 30.0)
            state = node.loop.state
            assert state.acceleration_mps2 < 0.0
            for w in WHEELS:      # each wheel's own load (noise sigma 50 N), front heavier
                got = loads[w][-1].wrench.force.z
                assert abs(got - state.loads_n[w]) < 250.0, (w, got, state.loads_n[w])
            assert state.loads_n['fl'] > node.vehicle.wheel_loads(0.0)['fl']
            # Published every 0.1 s of simulated time: the reserve charging under brake
            # priority (500 kPa at the start, below the 586 kPa threshold).
            got = [m.fluid_pressure / 1e3 for m in reserve]
            assert 500.0 < got[0] < got[-1] <= state.reserve_kpa
            assert all(m.variance == 1.0 for m in reserve)
        finally:
            ctx.close()


def test_the_vehicle_planner_commands_every_wheel_on_its_own_topic(domain_id):
    from tyre_soil_ros.vehicle_planner_node import VehiclePlannerNode
    ctx = Context(domain_id)
    with Peer(domain_id) as peer:
        cmd = {w: peer.collect(*itf.wheel_topic(f'/wheel_{w}', itf.PRESSURE_COMMAND))
               for w in WHEELS}
        pub = {w: peer.node.create_publisher(
            itf.PRESSURE_SENSOR.type, f'/wheel_{w}/{itf.PRESSURE_SENSOR.name}',
            itf.RELIABLE) for w in WHEELS}
        speed = peer.node.create_publisher(itf.VEHICLE_SPEED.type, itf.VEHICLE_SPEED.name,
                                           itf.VEHICLE_SPEED.qos)
        try:
            node = VehiclePlannerNode(context=ctx.context)
            ctx.add(node.nodes)

            def publish():
                stamp = conv.ns_to_stamp(node.now_ns())
                for w, p in pub.items():
                    p.publish(conv.make_pressure(stamp, 'wheel', 200e3))
                speed.publish(conv.make_speed(stamp, 'base_link', 60 / 3.6))
                return all(cmd.values())
            assert ctx.spin(peer, publish, 30.0)
            # No soil estimate: the hold, raised to the highway setting's p_min at 60 km/h
            # (above 200 kPa at the rear's 17 kN; each axle's own load).
            front = cmd['fl'][-1].fluid_pressure
            rear = cmd['rl'][-1].fluid_pressure
            assert cmd['fr'][-1].fluid_pressure == front
            assert cmd['rr'][-1].fluid_pressure == rear
            assert rear > 200e3 and rear > front
            assert math.isfinite(front)
        finally:
            ctx.close()


def test_the_vehicle_planner_refuses_a_loosening_over_the_service_while_moving(domain_id):
    from rcl_interfaces.srv import SetParameters
    from tyre_soil_ros.vehicle_planner_node import VehiclePlannerNode
    ctx = Context(domain_id)
    with Peer(domain_id) as peer:
        speed = peer.node.create_publisher(itf.VEHICLE_SPEED.type, itf.VEHICLE_SPEED.name,
                                           itf.VEHICLE_SPEED.qos)
        client = peer.node.create_client(SetParameters, '/vehicle_planner/set_parameters')
        try:
            # A speed stays fresh for 10 s: a test process stalled by a busy machine must not
            # turn "moving" into "speed stale" (the rule itself: test_vehicle_loops.py).
            node = VehiclePlannerNode(context=ctx.context, parameter_overrides=[
                Parameter('speed_timeout_s', value=10.0)])
            ctx.add(node.nodes)
            loop = node.loop

            def drive(mps):
                def sent():
                    speed.publish(conv.make_speed(conv.ns_to_stamp(node.now_ns()),
                                                  'base_link', mps))
                    return loop.speed_mps == mps
                assert ctx.spin(peer, sent, 30.0)

            def request(**values):
                assert ctx.spin(peer, client.service_is_ready, 30.0)
                future = client.call_async(SetParameters.Request(parameters=[
                    Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]))
                assert ctx.spin(peer, future.done, 30.0)
                return future.result().results[0]

            def status():
                return {kv.key: kv.value for kv in node.diagnostic_status().values}
            drive(20.0)
            result = request(max_deflection_ratio=0.5)
            assert not result.successful
            assert result.reason.startswith('refused: loosening a safety limit while the '
                                            'vehicle moves at 20.00 m/s')
            assert 'max_deflection_m 0.0762125 -> 0.108875 (loosened)' in result.reason
            assert node.get_parameter('max_deflection_ratio').value == 0.35
            assert status()['rejected_loosen_while_moving'] == '1'
            assert request(max_deflection_ratio=0.3).successful          # tighter
            assert loop.model.limits.max_deflection_ratio == 0.3
            assert loop.planner.model is loop.model
            drive(0.0)
            assert request(max_deflection_ratio=0.5).successful          # at standstill
            values = status()
            assert values['limit_tightenings'] == '1' and values['limit_loosenings'] == '1'
            assert values['last_limit_loosening'] == ('max_deflection_m 0.065325 -> 0.108875 '
                                                      '(loosened) at speed 0.00 m/s')
        finally:
            ctx.close()


def test_a_bad_route_file_stops_bringup_naming_file_and_key(tmp_path, capsys):
    bad = tmp_path / 'gap.yaml'
    bad.write_text("""\
name: gap
segments:
  - {from_m: 0.0, to_m: 10.0, soil: paper_dense_sand}
  - {from_m: 12.0, to_m: 20.0, soil: paper_loose_sand}
speed_profile:
  - {distance_m: 0.0, speed_kmh: 0.0}
  - {distance_m: 20.0, speed_kmh: 10.0}
""")
    assert bringup_main(['--route', str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "segments[1]: key 'from_m'" in err and 'gap' in err
    missing = tmp_path / 'truck.yaml'
    missing.write_text('name: truck\naxles: []\n')
    assert bringup_main(['--vehicle', str(missing)]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and 'axles' in err


def test_bringup_vehicle_options_name_what_is_wrong(tmp_path, capsys):
    from tyre_soil_ros.bringup import vehicle_commands
    planner = tmp_path / 'planner.yaml'
    planner.write_text('vehicle_planner:\n  ros__parameters: {preview: false}\n')
    for args, text in (
            (['--vehicle', 'feda_4x4', '--actuation', 'force'], 'not force'),
            (['--vehicle', 'feda_4x4', '--mode', 'paper'], 'no PID controller'),
            (['--vehicle', 'feda_4x4', '--params-file', f'planner={planner}'],
             'NODE one of vehicle_simulator, estimator, vehicle_planner')):
        with pytest.raises(SystemExit) as exc:
            bringup_main(args)
        assert exc.value.code == 2 and text in capsys.readouterr().err
    commands = vehicle_commands('feda_4x4', params_files={'vehicle_planner': str(planner)})
    cmd = commands['vehicle_planner']
    # The file first, then bringup's own choices (-p preview:=true overrides the file's).
    assert cmd.index(str(planner)) < cmd.index('preview:=true')
    assert list(vehicle_commands('feda_4x4', passive=True)) == ['vehicle_simulator',
                                                                'estimator']
    with pytest.raises(ValueError, match="params file of 'planner'"):
        vehicle_commands('feda_4x4', params_files={'planner': str(planner)})


def test_the_host_reads_the_sections_of_a_namespaced_node(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text("""\
/**:
  ros__parameters: {a: 1, b: 1}
estimator:
  ros__parameters: {b: 2, c: 2}
/wheel_rl/estimator:
  ros__parameters: {c: 3}
""")
    assert file_parameters(str(path), 'estimator', '/wheel_fl') == {'a': 1, 'b': 2, 'c': 2}
    assert file_parameters(str(path), 'estimator', '/wheel_rl') == {'a': 1, 'b': 2, 'c': 3}
    params = node_parameters('estimator', ['fl', 'rl'], str(path), ['a=5'],
                             ['rl:c=0.5'])
    assert params == {'fl': {'a': 5, 'b': 2, 'c': 2}, 'rl': {'a': 5, 'b': 2, 'c': 0.5}}
    with pytest.raises(ValueError, match='expected ID:KEY=VALUE'):
        node_parameters('estimator', ['fl'], str(path), (), ['xx:c=1'])
    with pytest.raises(ValueError, match='named twice'):
        parse_wheels('fl,fl')
