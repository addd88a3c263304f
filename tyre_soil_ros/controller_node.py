"""The controller node: PID on the estimated sinkage and deflection -> force and pressure.

Reads ``estimate/sinkage`` and ``estimate/deflection`` (Vector3Stamped: x value, y sigma, z
validity flag), ``sensors/load`` (the wheel load is a known input),
``sensors/tyre_pressure`` (the held pressure before the first valid estimate) and
``sensors/actuator_force`` (the force the plant applied: the actuator check); never ground
truth.
Publishes, stamped with the stamp of the estimate it answers:

* ``command/actuator_force`` (WrenchStamped force.z, N) and
* ``command/tyre_pressure`` (FluidPressure, Pa): the equivalent inflation-pressure setpoint
  of the force (:class:`~tyre_soil_ros.core.pid.PressureMapping`), clamped to the CTIS range
  and rate-limited,
* ``controller/state`` (JointState: error, P/I/D/feed-forward terms, output, flags) and
  ``/diagnostics`` (~1 Hz, wall clock).

The logic (pairing of the two estimate topics, safe state, watchdog, actuator check,
diagnostics values) is :class:`~tyre_soil_ros.loop.controller.ControllerLoop`, ROS-free; this
node declares the parameters, converts messages to values, calls the loop on each message and
on the watchdog timer (period ``watchdog_period_s`` on the node clock, so sim time works),
publishes the commands it returns and logs its events. The loop leaves its safe state only
once the command topic of the actuation has a matched subscriber (the plant).
"""

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from . import conversions as conv
from . import interfaces as itf
from . import node_main
from .loop.controller import ControllerLoop, validate
from .ros_params import ParameterSet
from .schemas.controller import SCHEMA


class ControllerNode(Node):
    """Node ``controller``: sinkage PID on estimates; publishes force and pressure commands."""

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        self.params = ParameterSet(self, SCHEMA, validate=validate, on_change=self._on_change)
        v = self.params.values
        self.loop = ControllerLoop(v, plant_listening=self._plant_listening)
        self.now_ns = node_main.NodeClock(self).now_ns
        self._pub_force = itf.publisher(self, itf.FORCE_COMMAND)
        self._pub_pressure = itf.publisher(self, itf.PRESSURE_COMMAND)
        self._pub_state = itf.publisher(self, itf.CONTROLLER_STATE)
        self._pub_diag = itf.publisher(self, itf.DIAGNOSTICS)
        self._packers = {}              # frame -> the commands' CdrPackers
        # Estimates, load and actuator force arrive at the measurement rate: serialized
        # (raw), read from their bytes (conversions.cdr_*), a message that is not in the
        # common well-formed shape deserialized in full so its rejection keeps its reason.
        for key, topic in (('sinkage', itf.ESTIMATE_SINKAGE),
                           ('deflection', itf.ESTIMATE_DEFLECTION)):
            itf.subscription(self, topic, lambda data, key=key: self.on_estimate(key, data),
                             raw=True)
        itf.subscription(self, itf.LOAD_SENSOR, self.on_load, raw=True)
        itf.subscription(self, itf.ACTUATOR_FORCE_SENSOR, self.on_actuator_force, raw=True)
        # Until the first valid estimate the held pressure is the tyre's measured one, so a
        # (re)started controller holds what the tyre has instead of jumping to the nominal.
        # Serialized (raw): read only while it is wanted (it arrives with the sensor samples
        # the estimator is working on; afterwards it costs a check, not a deserialization).
        itf.subscription(self, itf.PRESSURE_SENSOR, self.on_pressure, raw=True)
        self._watchdog = self.create_timer(v['watchdog_period_s'], self.on_watchdog)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(v['diagnostics_period_s'],
                                             self.publish_diagnostics, clock=steady)
        self.get_logger().info(
            f'controller: mode {v["mode"]}, actuation {v["actuation"]}, Kp {v["kp"]:g}, '
            f'Ki {v["ki"]:g}, Kd {v["kd"]:g}; safe state until valid estimates arrive')

    def _on_change(self, changed):
        self.loop.configure(self.params.values, changed)

    def _plant_listening(self, actuation):
        """True when the command topic that drives the plant has a matched subscriber."""
        pub = self._pub_pressure if actuation == 'pressure' else self._pub_force
        return pub.get_subscription_count() > 0

    # -- inputs: message -> values -> loop ------------------------------------------------
    def _stamp(self, msg, source, now):
        return conv.check_stamp(msg.header.stamp, now, self.loop.max_age_ns(source))

    def on_estimate(self, key, msg):
        """estimate/sinkage or estimate/deflection arrived (serialized, or a message)."""
        now = self.now_ns()
        fast = conv.cdr_scalar(msg) if isinstance(msg, bytes) else None
        try:
            if fast is not None and fast[3] >= 0.0:
                stamp_ns, frame, value, _sigma, flag = fast
                conv.check_stamp_ns(stamp_ns, now, self.loop.max_age_ns('estimate'))
                valid = flag >= 0.5
            else:
                if isinstance(msg, bytes):
                    msg = conv.deserialize(msg, itf.ESTIMATE_SINKAGE.type)
                stamp_ns, frame = self._stamp(msg, 'estimate', now), msg.header.frame_id
                value, _sigma, valid = conv.read_scalar(msg, f'{key} estimate')
        except conv.MessageError as exc:
            return self._rejected('estimate', exc, now)
        return self._apply(self.loop.estimate(key, stamp_ns, value, valid, frame, now))

    def _rejected(self, source, exc, now):
        self._apply(self.loop.rejected(source, exc.reason, str(exc), now))

    @staticmethod
    def _force(data):
        """(stamp ns, force.z N) of a WrenchStamped (serialized, or a message); raises
        MessageError with the reason."""
        if isinstance(data, bytes):
            fast = conv.cdr_force(data)
            if fast is not None:
                return fast
            data = conv.deserialize(data, itf.LOAD_SENSOR.type)
        return conv.stamp_to_ns(data.header.stamp), conv.read_force(data)

    def on_load(self, msg):
        """sensors/load: the known wheel load (N)."""
        now = self.now_ns()
        try:
            _, load = self._force(msg)
        except conv.MessageError as exc:
            return self._rejected('load', exc, now)
        return self._apply(self.loop.load(load, now))

    def on_pressure(self, msg):
        """sensors/tyre_pressure (serialized, or a message): the held pressure before any
        valid estimate; ignored, unread, once one was answered."""
        if not self.loop.wants_pressure:
            return
        if isinstance(msg, bytes):
            msg = conv.deserialize(msg, itf.PRESSURE_SENSOR.type)
        now = self.now_ns()
        try:
            self._stamp(msg, 'pressure', now)
            kpa = conv.read_pressure(msg) / 1e3
        except conv.MessageError as exc:
            actions = self.loop.rejected('pressure', exc.reason, str(exc), now)
        else:
            actions = self.loop.pressure(kpa)
        self._apply(actions)

    def on_actuator_force(self, msg):
        """sensors/actuator_force: the force the plant applied, for the actuator check."""
        now = self.now_ns()
        try:
            stamp_ns, force = self._force(msg)
            conv.check_stamp_ns(stamp_ns, now, self.loop.max_age_ns('actuator_force'))
        except conv.MessageError as exc:
            return self._rejected('actuator_force', exc, now)
        return self._apply(self.loop.actuator_force(stamp_ns, force, now))

    def on_watchdog(self, now_ns=None):
        """Timer: the loop's staleness check (safe state; while safe, the hold again)."""
        self._apply(self.loop.watchdog(self.now_ns() if now_ns is None else now_ns))

    # -- outputs --------------------------------------------------------------------------
    def _apply(self, actions):
        node_main.apply_actions(self, actions, self._publish)

    def _publish(self, out):
        """The command of one Output, serialized (CdrPacker per frame: the estimate's): the
        actuated command first (the plant is waiting for it), then the other and the state."""
        packers = self._packers.get(out.frame)
        if packers is None:
            if len(self._packers) >= 8:          # frames of a misconfigured producer
                self._packers.clear()
            packers = self._packers[out.frame] = self._make_packers(out.frame)
        t = out.stamp_ns
        force = (self._pub_force, packers[0].pack(t, (out.force_n,)))
        pressure = (self._pub_pressure, packers[1].pack(t, (out.pressure_kpa * 1e3,))) if \
            out.publish_pressure else None
        first, second = (pressure, force) if self.loop.values['actuation'] == 'pressure' \
            else (force, pressure)
        for item in (first, second):
            if item is not None:
                item[0].publish(item[1])
        self._pub_state.publish(packers[2].pack(t, out.state_values))

    @staticmethod
    def _make_packers(frame):
        stamp = conv.ns_to_stamp(0)
        names = itf.CONTROLLER_STATE_NAMES
        state = conv.make_joint_state(stamp, names, [0.0] * len(names), [0.0] * len(names))
        return (conv.CdrPacker(conv.make_force(stamp, frame, 0.0), ('wrench.force.z',)),
                conv.CdrPacker(conv.make_pressure(stamp, frame, 0.0), ('fluid_pressure',)),
                conv.CdrPacker(state, ('position',)))

    def diagnostic_status(self):
        """The node's DiagnosticStatus."""
        status = self.loop.status(self.now_ns(), self.params.rejections,
                                  self.params.last_rejection)
        return conv.make_status(f'{self.get_name()}: controller',
                                self.get_fully_qualified_name(), status.level,
                                status.message, status.values)

    def publish_diagnostics(self):
        """Publish /diagnostics (~1 Hz wall timer)."""
        status = self.diagnostic_status()
        self._pub_diag.publish(conv.make_diagnostics(conv.ns_to_stamp(self.now_ns()),
                                                     [status]))
        self.loop.new_latency_window()        # a window per diagnostics period
        return status


def main(args=None):
    """Entry point of ``ros2 run tyre_soil_ros controller``."""
    return node_main.run(ControllerNode, 'controller', args)


if __name__ == '__main__':
    raise SystemExit(main())
