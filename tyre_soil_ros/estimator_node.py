"""The estimator node: sinkage, tyre deflection and soil stiffness from the sensor topics.

The node declares the parameters, converts messages to values and back, and publishes; the
logic (stamp checks, input histories, when to publish, silence, validity, diagnostics) is
:class:`~tyre_soil_ros.loop.estimator.EstimatorFrontEnd` and the filter
:class:`~tyre_soil_ros.core.estimator.SoilStiffnessEKF`, both ROS-free. It subscribes to the
sensors (``sensors/wheel``, ``sensors/deflection``, ``sensors/load``,
``sensors/tyre_pressure``, ``sensors/actuator_force``, best effort) and, only with
``force_input: command``, the commanded actuator force (``command/actuator_force``), never
to ground truth, and publishes the estimates (``estimate/*``), the innovation statistics and
``/diagnostics`` (tables in doc/estimator.md), and Bekker's k and n of the soil
(``estimate/bekker_k``, ``estimate/bekker_n``) after each steady-sinkage sample. Estimates
are stamped with the measurement stamp they are based on, or with the forecast time while
the position sensors are silent.
"""

from functools import partial
import math
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_srvs.srv import Trigger

from . import conversions as conv
from . import interfaces as itf
from . import node_main
from .core.profiles import load_library
from .loop.estimator import check_values, EstimatorFrontEnd
from .ros_params import ParameterSet
from .schemas.estimator import POSITION_SENSORS, SCHEMA


class EstimatorNode(Node):
    """Node ``estimator``: the soil-stiffness EKF on the sensor topics."""

    def __init__(self, **kwargs):
        super().__init__('estimator', **kwargs)
        self.now_ns = node_main.NodeClock(self).now_ns
        self.params = ParameterSet(self, SCHEMA, bind=False)
        v = self.params.values
        self.library = load_library([v['soil_profile_file']] if v['soil_profile_file']
                                    else ())
        self.params.bind(lambda values: check_values(values, self.library), self._on_change)
        self.front = EstimatorFrontEnd(v, self.library, self.now_ns)
        self._frame = v['frame_id']
        self._names = {sensor: names[0].encode() for sensor, names in POSITION_SENSORS.items()}
        self._pub = {name: itf.publisher(self, topic) for name, topic in (
            ('sinkage', itf.ESTIMATE_SINKAGE), ('deflection', itf.ESTIMATE_DEFLECTION),
            ('stiffness', itf.ESTIMATE_STIFFNESS), ('state', itf.ESTIMATE_STATE),
            ('innovation', itf.ESTIMATE_INNOVATION), ('bekker_k', itf.ESTIMATE_BEKKER_K),
            ('bekker_n', itf.ESTIMATE_BEKKER_N), ('diagnostics', itf.DIAGNOSTICS))}
        # The estimates go out serialized (raw): each topic's bytes refilled per stamp
        # (conversions.CdrPacker), half the cost of a built message's publication.
        scalar = conv.make_scalar(conv.ns_to_stamp(0), self._frame, 0.0)
        state = conv.make_joint_state(conv.ns_to_stamp(0), itf.MASS_NAMES, [0.0] * 3,
                                      [0.0] * 3)
        innovation = conv.make_joint_state(conv.ns_to_stamp(0), ['wheel', 'tyre_deflection'],
                                           [0.0] * 2, [0.0] * 2)
        for msg in (state, innovation):
            msg.header.frame_id = self._frame
        vector = ('vector.x', 'vector.y', 'vector.z')
        self._cdr = {name: conv.CdrPacker(scalar, vector)
                     for name in ('sinkage', 'deflection', 'stiffness')}
        self._cdr['state'] = conv.CdrPacker(state, ('position', 'velocity'))
        self._cdr['innovation'] = conv.CdrPacker(innovation,
                                                 ('position', 'velocity', 'effort'))
        self._outputs = [(self._pub[name], self._cdr[name].pack) for name in (
            'sinkage', 'deflection', 'stiffness', 'state', 'innovation')]
        # The measurement-rate streams arrive serialized (raw): read from their bytes
        # (conversions.cdr_*), half the cost of a built message (doc/benchmarks.md). Every
        # message goes to the front end's receive (handled at once or in a burst).
        qos = itf.sensor_qos(v['sensor_queue_depth'])
        wheel, deflection, load, pressure, force = (topic._replace(qos=qos) for topic in (
            itf.WHEEL_SENSOR, itf.DEFLECTION_SENSOR, itf.LOAD_SENSOR, itf.PRESSURE_SENSOR,
            itf.ACTUATOR_FORCE_SENSOR))
        for sensor, topic in (('wheel', wheel), ('deflection', deflection)):
            itf.subscription(self, topic, partial(self._on_position, sensor), raw=True)
        itf.subscription(self, load, partial(self._on_force_data, 'load'), raw=True)
        itf.subscription(self, pressure, lambda m: self._offer('pressure', conv.read_pressure,
                                                               m))
        itf.subscription(self, force, partial(self._on_force_data, 'actuator_force'),
                         raw=True)
        # The command topic only while it is the force input: a subscriber there would make
        # the controller take the estimator for the plant (it waits for a matched one).
        self._command_sub = None
        self._subscribe_command(v['force_input'] == 'command')
        self.create_service(Trigger, itf.ESTIMATOR_RESET_SERVICE, self._on_reset)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(v['diagnostics_period_s'], self.publish_diagnostics, clock=steady)
        # Silence watch (node clock, so it follows /clock under use_sim_time).
        self.create_timer(0.02, self._watch)
        self.get_logger().info(
            f'estimator: nominal profile {v["nominal_profile"]}, tyre {v["tyre"]}, gate '
            f'chi2 {v["gate_chi2"]:g}')

    # -- parameters -----------------------------------------------------------------------
    def _subscribe_command(self, wanted):
        if wanted and self._command_sub is None:
            self._command_sub = itf.subscription(self, itf.FORCE_COMMAND, lambda m: self._offer(
                'force', conv.read_force, m))
        elif not wanted and self._command_sub is not None:
            self.destroy_subscription(self._command_sub)
            self._command_sub = None

    def _on_change(self, changed):
        self._publish_all(self.front.flush())   # what came before the change, first
        if 'force_input' in changed:
            self._subscribe_command(changed['force_input'] == 'command')
        line = self.front.set(changed)
        if line:
            self.get_logger().info(line)

    def _on_reset(self, request, response):
        self._publish_all(self.front.flush())
        self.get_logger().info(self.front.reset())
        response.success = True
        response.message = 're-initialising on the next wheel and deflection measurements'
        return response

    # -- inputs ---------------------------------------------------------------------------
    def _offer(self, topic, read, msg):
        """Hand a message's stamp and value to the front end (a malformed message as the
        reason of its conversion error)."""
        try:
            value, error = read(msg), None
        except conv.MessageError as exc:
            value, error = None, exc.reason
        self._publish_all(self.front.receive(topic, conv.stamp_to_ns(msg.header.stamp),
                                             value, error))

    def _on_force_data(self, topic, data):
        """A WrenchStamped of ``topic`` ('load', 'actuator_force'; serialized, or a
        message)."""
        if isinstance(data, bytes):
            fast = conv.cdr_force(data)
            if fast is not None:
                out = self.front.receive(topic, fast[0], fast[1])
                if out:
                    self._publish_all(out)
                return
            data = conv.deserialize(data, itf.LOAD_SENSOR.type)
        self._offer(topic, conv.read_force, data)

    @staticmethod
    def _read_position(msg, names):
        """[position] or [position, velocity] of a one-joint JointState: the checks of
        conversions.read_joint_state, on its common case without building arrays."""
        p, v = msg.position, msg.velocity
        if len(p) == 1 and len(v) <= 1 and len(msg.name) == 1 and msg.name[0] == names[0]:
            z = [float(p[0])] + ([float(v[0])] if len(v) else [])
            if all(map(math.isfinite, z)):
                return z
        position, velocity = conv.read_joint_state(msg, names)    # raises with the reason
        return [float(position[0])] + ([float(velocity[0])] if len(v) else [])

    def _on_position(self, sensor, msg):
        """A wheel or deflection JointState: serialized (the subscription is raw), or a
        message."""
        start = time.perf_counter()
        names = POSITION_SENSORS[sensor]
        fast = None
        if isinstance(msg, bytes):
            fast = conv.cdr_joint(msg, self._names[sensor])
            if fast is None:
                msg = conv.deserialize(msg, itf.WHEEL_SENSOR.type)
        if fast is not None:
            (stamp, value), error = fast, None
        else:
            stamp = conv.stamp_to_ns(msg.header.stamp)
            try:
                value, error = self._read_position(msg, names), None
            except conv.MessageError as exc:
                value, error = None, exc.reason
        try:
            self._publish_all(self.front.receive(sensor, stamp, value, error))
        finally:
            self.front.callback_done(time.perf_counter() - start, self.front.handled())

    def _watch(self):
        """The silence watch: what is queued, then a forecast while the sensors are
        silent."""
        self._publish_all(self.front.flush())
        self._publish(self.front.watch())

    # -- outputs --------------------------------------------------------------------------
    def _publish_all(self, outs):
        """Publish the outputs of a burst (oldest first), then its Bekker estimates."""
        for out in outs:
            self._publish(out)
        front = self.front
        bekker = front.take_bekker()
        while bekker is not None:
            stamp = conv.ns_to_stamp(bekker.stamp_ns)
            self._pub['bekker_k'].publish(conv.make_scalar(
                stamp, self._frame, bekker.k, bekker.k_sigma, bekker.k_valid))
            self._pub['bekker_n'].publish(conv.make_scalar(
                stamp, self._frame, bekker.n, bekker.n_sigma, bekker.n_identified))
            bekker = front.take_bekker()

    def _publish(self, out):
        """Publish the estimates of one stamp (an Output of the front end; None: nothing)."""
        if out is None:
            return
        t, e = out.stamp_ns, out.estimate
        flag = 1.0 if out.valid else 0.0
        values = ((e.sinkage_m, e.sinkage_sigma_m, flag),
                  (e.deflection_m, e.deflection_sigma_m, flag),
                  (e.stiffness_n_per_m, e.stiffness_sigma_n_per_m,
                   1.0 if out.stiffness_valid else 0.0),
                  e.state.tolist(),
                  out.innovation_position + out.innovation_velocity + out.nis)
        for (pub, pack), v in zip(self._outputs, values):
            pub.publish(pack(t, v))

    def diagnostic_status(self):
        """The estimator's DiagnosticStatus (values from the front end)."""
        status = self.front.status({'parameter_rejections': self.params.rejections,
                                    'last_parameter_rejection': self.params.last_rejection})
        return conv.make_status(f'{self.get_name()}: estimator', self.get_fully_qualified_name(),
                                status.level, status.message, status.values)

    def publish_diagnostics(self):
        """Publish /diagnostics; WARN the filter events since the last period."""
        self._publish_all(self.front.flush())
        status = self.diagnostic_status()
        self._pub['diagnostics'].publish(conv.make_diagnostics(
            conv.ns_to_stamp(self.now_ns()), [status]))
        events = self.front.filter_events()
        if events:
            self.get_logger().warning(events)
        return status


def main(args=None):
    """Entry point of ``ros2 run tyre_soil_ros estimator``."""
    return node_main.run(EstimatorNode, 'estimator', args)


if __name__ == '__main__':
    raise SystemExit(main())
