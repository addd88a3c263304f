"""The vehicle simulator: every wheel's plant on one route, with one shared air supply.

One process, one executor (doc/vehicle_nodes.md): the node ``/vehicle_simulator`` and one
single-wheel simulator node per wheel, ``/wheel_<id>/simulator`` (the package's
:class:`~tyre_soil_ros.simulator_node.SimulatorNode`, unchanged, paused: this node steps it),
so every wheel publishes its usual topics (``sensors/*``, ``ground_truth/*``, its
/diagnostics) in its namespace and takes its ``command/tyre_pressure`` there. The logic is
:class:`~tyre_soil_ros.loop.vehicle_simulator.VehicleSimulatorLoop` (ROS-free): the soil under
each wheel by its route position, the loads with their transfer, the speed, and the tyre
pressures as the shared compressor allows. This node publishes the vehicle's own topics
(``vehicle/speed``, ``vehicle/distance``, ``vehicle/compressor/reserve``,
``vehicle/wheel_states``, at ``vehicle_rate_hz`` of simulated time) and /diagnostics, and
with ``publish_clock`` the one ``/clock`` of the process (after every batch; the wheels'
samples are stamped in the same simulated time but their nodes publish no /clock).

    vehicle_simulator --ros-args -p route_file:=my_route.yaml -p publish_clock:=true
"""

import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter

from . import conversions as conv
from . import interfaces as itf
from .core.profiles import LOOP_SOIL
from .core.vehicle_sim import passive_pressures
from .loop.vehicle_simulator import VehicleSimulatorLoop, WallLock
from .ros_params import ParameterSet
from .schemas.vehicle_simulator import load_vehicle_and_route, SCHEMA, wheel_parameters
from .simulator_node import SimulatorNode
from .vehicle_host import wheel_namespace

#: The soil a wheel's plant is built on before the route's soil is set (once the wheel
#: carries its load): a firm soil's stiffness at the 1 mm patch of an unloaded tyre can
#: exceed the plant's 1e14 N/m bound (heavy_clay_wes_25: 4.7e17 N/m) where the loaded
#: patch's does not (doc/vehicle_simulator.md).
CONSTRUCTION_SOIL = LOOP_SOIL


class VehicleSimulatorNode(Node):
    """Node ``vehicle_simulator`` and its wheels' simulator nodes (:attr:`nodes`)."""

    def __init__(self, **kwargs):
        super().__init__('vehicle_simulator', **kwargs)
        self.params = ParameterSet(self, SCHEMA)
        v = self.params.values
        vehicle, route = load_vehicle_and_route(v)
        # Every tyre starts at the rated pressure of its static load: the offline drive's
        # passive pressures (core/vehicle_sim.py), so the runs start alike.
        start = passive_pressures(vehicle)
        self.wheel_nodes = {}
        try:
            for i, wheel in enumerate(vehicle.wheels):
                overrides = [Parameter(k, value=x) for k, x in
                             wheel_parameters(v, i, CONSTRUCTION_SOIL, start[wheel]).items()]
                # Stamped in simulated time, but /clock is this node's (one publisher).
                self.wheel_nodes[wheel] = SimulatorNode(
                    clock_topic=False, namespace=wheel_namespace(wheel),
                    parameter_overrides=overrides, context=self.context)
            self.loop = VehicleSimulatorLoop(
                vehicle, route, {w: n.loop for w, n in self.wheel_nodes.items()},
                v['route_start_s'])
            self.loop.settle()
            for wheel, soil in self.loop.soils_now().items():
                self._set_soil(wheel, soil)
            self.loop.settle()
        except Exception:
            for node in self.wheel_nodes.values():
                node.destroy_node()
            raise
        self.vehicle, self.route = vehicle, route
        self.lock = WallLock(self.loop.dt, v['update_period_s'])
        self._every = max(1, int(round(1.0 / (v['vehicle_rate_hz'] * self.loop.dt))))
        self._next_publish = self._every
        frame = v['frame_id']
        self._pub = {key: itf.publisher(self, topic) for key, topic in (
            ('speed', itf.VEHICLE_SPEED), ('distance', itf.VEHICLE_DISTANCE),
            ('reserve', itf.VEHICLE_RESERVE), ('wheels', itf.VEHICLE_WHEEL_STATES),
            ('diagnostics', itf.DIAGNOSTICS))}
        self._frame = frame
        if v['publish_clock']:
            self._pub['clock'] = itf.publisher(self, itf.CLOCK)
            self._clock_msg = itf.CLOCK.type()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(v['update_period_s'], self._on_timer, clock=steady)
        self.create_timer(v['diagnostics_period_s'], self.publish_diagnostics, clock=steady)
        self.get_logger().info(
            f'vehicle simulator: {vehicle.name} ({len(vehicle.wheels)} wheels: '
            f'{", ".join(wheel_namespace(w) for w in vehicle.wheels)}) on route {route.name} '
            f'from t = {v["route_start_s"]:g} s, real-time factor {v["real_time_factor"]:g}, '
            f'clock {"published" if v["publish_clock"] else "node"}')

    @property
    def nodes(self):
        """Every node of the process: this one and the wheels' (for the executor)."""
        return [self, *self.wheel_nodes.values()]

    def _set_soil(self, wheel, soil):
        """A soil change under a wheel, through its simulator's parameter (param get shows
        it; its validation and its terrain-change log line apply)."""
        node = self.wheel_nodes[wheel]
        result = node.set_parameters([Parameter('soil_profile', value=soil)])[0]
        if not result.successful:
            raise ValueError(f'wheel {wheel}: soil {soil!r} refused: {result.reason}')

    def _now_ns(self):
        if self.params.values['publish_clock']:
            return int(round(self.loop.sim_time_s * 1e9))
        return self.get_clock().now().nanoseconds

    def _on_timer(self):
        v = self.params.values
        n = self.lock.steps_due(time.monotonic(), self.loop.steps, v['real_time_factor'],
                                v['paused'])
        self.advance(n)

    def advance(self, n):
        """Advance every wheel by ``n`` steps (one batch) and publish what falls due."""
        if n <= 0:
            return
        first = next(iter(self.wheel_nodes.values()))
        changes, state = self.loop.prepare(n, first.now_ns())
        for wheel, soil in changes.items():
            try:
                self._set_soil(wheel, soil)
            except ValueError as exc:
                self.get_logger().error(str(exc))
        for node in self.wheel_nodes.values():
            node.advance(n)
        self.loop.advanced(n)
        if 'clock' in self._pub:           # after every wheel's samples of the batch
            self._clock_msg.clock = conv.ns_to_stamp(self._now_ns())
            self._pub['clock'].publish(self._clock_msg)
        self._next_publish -= n
        if self._next_publish <= 0:
            self._next_publish = self._every
            self._publish(state)

    def _publish(self, s):
        stamp = conv.ns_to_stamp(self._now_ns())
        self._pub['speed'].publish(conv.make_speed(stamp, self._frame, s.speed_mps))
        msg = conv.make_scalar(stamp, self._frame, s.distance_m)
        msg.vector.y, msg.vector.z = float(s.route_time_s), float(s.acceleration_mps2)
        self._pub['distance'].publish(msg)
        self._pub['reserve'].publish(conv.make_pressure(
            stamp, self._frame, s.reserve_kpa * 1e3, 1.0 if s.brake_priority else 0.0))
        wheels = list(self.wheel_nodes)
        self._pub['wheels'].publish(conv.make_joint_state(
            stamp, wheels, [s.pressures_kpa[w] * 1e3 for w in wheels],
            [s.rates_kpa_per_s[w] * 1e3 for w in wheels], [s.loads_n[w] for w in wheels]))

    def diagnostic_status(self):
        """The vehicle's DiagnosticStatus."""
        level, message, values = self.loop.status()
        values = dict(values, overruns=self.lock.overruns,
                      parameter_rejections=self.params.rejections,
                      last_parameter_rejection=self.params.last_rejection)
        return conv.make_status(f'{self.get_name()}: vehicle simulator',
                                self.get_fully_qualified_name(), level, message, values)

    def publish_diagnostics(self):
        """Publish /diagnostics (~1 Hz wall timer)."""
        status = self.diagnostic_status()
        self._pub['diagnostics'].publish(conv.make_diagnostics(
            conv.ns_to_stamp(self._now_ns()), [status]))
        return status

    def destroy_node(self):
        """Destroy the wheels' nodes, then this one."""
        for node in self.wheel_nodes.values():
            node.destroy_node()
        self.wheel_nodes = {}
        return super().destroy_node()


def main(args=None):
    """Entry point of ``vehicle_simulator`` (``ros2 run tyre_soil_ros vehicle_simulator``)."""
    from .vehicle_host import vehicle_simulator
    return vehicle_simulator(args)
