"""The vehicle planner node: per-axle pressure setpoints for every wheel, one speed advisory.

Node ``/vehicle_planner`` (one for the vehicle). Subscribes to every wheel's
``/wheel_<id>/estimate/bekker_k``, ``estimate/bekker_n``, ``sensors/tyre_pressure`` and
``sensors/load``, and to ``vehicle/speed``, ``vehicle/distance`` (the first axle's route
distance: the key of the preview map) and ``vehicle/compressor/reserve``. Every
``decision_period_s`` (node clock) it publishes each wheel's ``command/tyre_pressure``
(its channel's setpoint, Pa), ``vehicle/speed_advisory`` (m/s, the lowest channel's),
``vehicle/planner/setpoints`` (one entry per CTIS channel) and ~1 Hz ``/diagnostics``.
Its safety limits are parameters, as the single-wheel planner's: a change that loosens one
is refused while the vehicle moves (the reason names the parameter, its old and new value);
accepted limit changes are logged and reported on /diagnostics.
The logic is :class:`~tyre_soil_ros.loop.vehicle_planner.VehiclePlannerLoop`; the decision
:class:`~tyre_soil_ros.core.vehicle_planner.VehiclePlanner` (doc/vehicle.md). It replaces
the per-wheel planners (run one or the other on the command topics).
"""

from functools import partial

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from . import conversions as conv
from . import interfaces as itf
from . import node_main
from .loop.vehicle_planner import VehiclePlannerLoop
from .ros_params import ParameterSet
from .schemas.vehicle_planner import load_planner_vehicle, SCHEMA
from .vehicle_host import wheel_namespace


class VehiclePlannerNode(Node):
    """Node ``vehicle_planner``."""

    def __init__(self, **kwargs):
        super().__init__('vehicle_planner', **kwargs)
        self.params = ParameterSet(self, SCHEMA, bind=False)
        v = self.params.values
        self.vehicle = load_planner_vehicle(v)
        self.loop = VehiclePlannerLoop(self.vehicle, v)
        self.params.bind(lambda c: self.loop.check_parameters(c, self.now_ns()),
                         self._on_change)
        self._frame = v['frame_id']
        self._pub_cmd = {}
        for wheel in self.vehicle.wheels:
            ns = wheel_namespace(wheel)
            self._pub_cmd[wheel] = itf.publisher(self, itf.wheel_topic(ns, itf.PRESSURE_COMMAND))
            for topic, handler in (
                    (itf.PRESSURE_SENSOR, partial(self._on_pressure, wheel)),
                    (itf.LOAD_SENSOR, partial(self._on_load, wheel)),
                    (itf.ESTIMATE_BEKKER_K, partial(self._on_bekker, wheel, 'k')),
                    (itf.ESTIMATE_BEKKER_N, partial(self._on_bekker, wheel, 'n'))):
                itf.subscription(self, itf.wheel_topic(ns, topic), handler)
        itf.subscription(self, itf.VEHICLE_SPEED, self._on_speed)
        itf.subscription(self, itf.VEHICLE_DISTANCE, self._on_distance)
        itf.subscription(self, itf.VEHICLE_RESERVE, self._on_reserve)
        self._pub_advisory = itf.publisher(self, itf.VEHICLE_SPEED_ADVISORY)
        self._pub_setpoints = itf.publisher(self, itf.VEHICLE_SETPOINTS)
        self._pub_diag = itf.publisher(self, itf.DIAGNOSTICS)
        self.create_timer(v['decision_period_s'], self.on_timer)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(v['diagnostics_period_s'], self.publish_diagnostics, clock=steady)
        self.get_logger().info(
            f'vehicle planner: {self.vehicle.name}, channels '
            f'{", ".join(self.vehicle.pressure_groups())}, preview '
            f'{"on" if v["preview"] else "off"}, every {v["decision_period_s"]:g} s')

    def _on_change(self, changed):
        node_main.apply_actions(self, self.loop.configure(changed), None)

    @property
    def nodes(self):
        """The nodes of the process (this one)."""
        return [self]

    def now_ns(self):
        """Node clock (sim time with use_sim_time), ns."""
        return self.get_clock().now().nanoseconds

    # -- inputs ---------------------------------------------------------------------------
    def _read(self, source, read, msg):
        try:
            return read(msg)
        except conv.MessageError as exc:
            self.loop.rejected(source, exc.reason, str(exc))
            return None

    def _on_pressure(self, wheel, msg):
        pa = self._read(f'{wheel} pressure', conv.read_pressure, msg)
        if pa is not None:
            self.loop.on_pressure(wheel, pa / 1e3, self.now_ns())

    def _on_load(self, wheel, msg):
        load = self._read(f'{wheel} load', conv.read_force, msg)
        if load is not None:
            self.loop.on_load(wheel, load, self.now_ns())

    def _on_bekker(self, wheel, key, msg):
        scalar = self._read(f'{wheel} bekker_{key}', lambda m: conv.read_scalar(m, key), msg)
        if scalar is not None:
            self.loop.on_bekker(wheel, key, scalar[0], scalar[2],
                                conv.stamp_to_ns(msg.header.stamp))

    def _on_speed(self, msg):
        speed = self._read('speed', conv.read_speed, msg)
        if speed is not None:
            self.loop.on_speed(speed, self.now_ns())

    def _on_distance(self, msg):
        scalar = self._read('distance', lambda m: conv.read_scalar(m, 'distance'), msg)
        if scalar is not None:
            self.loop.on_distance(scalar[0], self.now_ns())

    def _on_reserve(self, msg):
        pa = self._read('reserve', conv.read_pressure, msg)
        if pa is not None:
            self.loop.on_reserve(pa / 1e3, self.now_ns())

    # -- outputs --------------------------------------------------------------------------
    def on_timer(self):
        """The decision; publishes the commands, the advisory and the channel setpoints."""
        out = self.loop.decide(self.now_ns())
        if out is None:
            return
        stamp = conv.ns_to_stamp(out.stamp_ns)
        for wheel, kpa in out.setpoints_kpa.items():
            self._pub_cmd[wheel].publish(conv.make_pressure(stamp, self._frame, kpa * 1e3))
        self._pub_advisory.publish(conv.make_speed(stamp, self._frame, out.advisory_mps))
        groups = out.decision.groups
        names = list(groups)
        self._pub_setpoints.publish(conv.make_joint_state(
            stamp, names, [groups[g].setpoint_kpa * 1e3 for g in names],
            [groups[g].optimum_kpa * 1e3 for g in names],
            [groups[g].resistance_setpoint_n for g in names]))

    def diagnostic_status(self):
        """The node's DiagnosticStatus."""
        level, message, values = self.loop.status(self.now_ns())
        values = dict(values, parameter_rejections=self.params.rejections,
                      last_parameter_rejection=self.params.last_rejection)
        return conv.make_status(f'{self.get_name()}: vehicle planner',
                                self.get_fully_qualified_name(), level, message, values)

    def publish_diagnostics(self):
        """Publish /diagnostics (~1 Hz wall timer)."""
        status = self.diagnostic_status()
        self._pub_diag.publish(conv.make_diagnostics(conv.ns_to_stamp(self.now_ns()),
                                                     [status]))
        return status


def main(args=None):
    """Entry point of ``vehicle_planner``."""
    from .vehicle_host import vehicle_planner
    return vehicle_planner(args)
