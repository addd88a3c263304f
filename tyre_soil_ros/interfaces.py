"""The topic interface of the package: names, message types and QoS, in one place.

All names are relative (except ``/clock`` and ``/diagnostics``, global by ROS convention), so
a whole wheel can be pushed into a namespace with ``--ros-args -r __ns:=/wheel_fl``.
Units are SI; displacements are positive downward from the unloaded position (doc/model.md §1).

Scalar quantities with an uncertainty use ``geometry_msgs/Vector3Stamped`` with
``vector.x`` = value, ``vector.y`` = standard deviation and ``vector.z`` = validity flag (1.0
valid, 0.0 flagged invalid by its producer, e.g. a diverged filter): ROS has no
standard stamped "scalar with variance" message for lengths or stiffnesses, and this keeps one
quantity per field.
"""

from typing import Any, NamedTuple

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped, Vector3Stamped, WrenchStamped
from rclpy.qos import (HistoryPolicy, QoSProfile, qos_profile_sensor_data,
                       ReliabilityPolicy)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState


class Topic(NamedTuple):
    """A topic of the interface: its (relative) name, message type and QoS profile."""

    name: str
    type: Any
    qos: QoSProfile


def publisher(node, topic):
    """``node.create_publisher`` for a :class:`Topic`."""
    return node.create_publisher(topic.type, topic.name, topic.qos)


def subscription(node, topic, callback, raw=False):
    """``node.create_subscription`` for a :class:`Topic` (``raw``: the callback gets the
    serialized bytes, conversions.cdr_*)."""
    return node.create_subscription(topic.type, topic.name, callback, topic.qos, raw=raw)


#: Commands and estimates: reliable, keep last 10 (the usual ROS 2 split: sensor data best
#: effort, the rest reliable).
RELIABLE = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE)
#: Ground truth: reliable, keep last 100: a second of samples at the default 100 Hz. A
#: reliable writer keeps only its history depth for a reader to acknowledge, so with 10 an
#: evaluation reader a tenth of a second behind (a loaded machine) lost samples (81 Hz of 100
#: measured at a load average of 8); memory: 100 small messages per topic.
EVALUATION = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE)
#: Sensor streams: best effort, keep last 5 (rclpy's qos_profile_sensor_data).
SENSOR = qos_profile_sensor_data


def sensor_qos(depth):
    """The sensor streams' QoS keeping ``depth`` samples (the estimator's
    ``sensor_queue_depth``). A reader's queue is overwritten while its node does not take for
    longer than depth / rate: with 5 at 1 kHz, a 5 ms stall lost samples (the estimator on the
    1 kHz loop, two cores: 1-2 % of each stream on a quiet machine, gaps of 1-8 consecutive
    stamps at load 3.5, none lost on the way; doc/estimator.md); 20 covers a 20 ms stall at
    1 kHz. The price: a node starved for longer takes up to depth / rate of backlog late
    (at 200 Hz with 20: the default loop's estimates p99 84-133 ms at load 11-12 against
    17-29 ms with 5)."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=qos_profile_sensor_data.durability)


# -- simulator -> estimator: sensors (noisy) -------------------------------------------------
#: JointState, name ['wheel']: position = wheel vertical displacement Zw (m),
#: velocity = wheel vertical velocity Zw' (m/s), effort = 0 (not measured).
WHEEL_SENSOR = Topic('sensors/wheel', JointState, SENSOR)
#: JointState, name ['tyre_deflection']: position = tyre deflection Zw - Zs (m),
#: velocity = its rate (m/s), effort = 0 (not measured).
DEFLECTION_SENSOR = Topic('sensors/deflection', JointState, SENSOR)
#: WrenchStamped: force.z = vertical wheel load F (N, downward positive); other fields 0.
LOAD_SENSOR = Topic('sensors/load', WrenchStamped, SENSOR)
#: FluidPressure: fluid_pressure = tyre inflation pressure (Pa, gauge), variance = noise^2.
PRESSURE_SENSOR = Topic('sensors/tyre_pressure', FluidPressure, SENSOR)
#: WrenchStamped: force.z = actuator force fa the plant applied over the step ending at the
#: stamp (N, as command/actuator_force; an actuator load cell), 0 unless actuation is force.
ACTUATOR_FORCE_SENSOR = Topic('sensors/actuator_force', WrenchStamped, SENSOR)
#: TwistStamped: twist.linear.x = the vehicle's forward speed over the ground (m/s, >= 0), the
#: other fields 0. The simulator publishes it from its speed scenario; on a vehicle, odometry.
SPEED_SENSOR = Topic('sensors/speed', TwistStamped, SENSOR)

# -- simulator: ground truth (evaluation only; estimator and controller never read it) ------
#: JointState, names ['wheel', 'soil', 'subsoil']: position (m), velocity (m/s),
#: effort = force in the element below each mass (tyre, soil, sub-soil spring+damper, N).
TRUTH_STATE = Topic('ground_truth/joint_states', JointState, EVALUATION)
TRUTH_SINKAGE = Topic('ground_truth/sinkage', Vector3Stamped, EVALUATION)          # x: Zs (m)
TRUTH_DEFLECTION = Topic('ground_truth/deflection', Vector3Stamped, EVALUATION)    # x: Zw-Zs (m)
TRUTH_STIFFNESS = Topic('ground_truth/soil_stiffness', Vector3Stamped, EVALUATION)  # x: N/m
TRUTH_PRESSURE = Topic('ground_truth/tyre_pressure', FluidPressure, EVALUATION)    # Pa
#: Vector3Stamped: x = the tyre's contact force on the soil (N, 0 while the wheel is
#: airborne), y = 0, z = 1.0 in contact, 0.0 airborne (the tyre cannot pull the soil).
TRUTH_CONTACT = Topic('ground_truth/contact', Vector3Stamped, EVALUATION)

# -- estimator -> controller ----------------------------------------------------------------
ESTIMATE_SINKAGE = Topic('estimate/sinkage', Vector3Stamped, RELIABLE)             # x m, y sigma
ESTIMATE_DEFLECTION = Topic('estimate/deflection', Vector3Stamped, RELIABLE)       # x m, y sigma
ESTIMATE_STIFFNESS = Topic('estimate/soil_stiffness', Vector3Stamped, RELIABLE)    # x N/m, y sigma
#: JointState, names ['wheel', 'soil', 'subsoil']: estimated position and velocity.
ESTIMATE_STATE = Topic('estimate/joint_states', JointState, RELIABLE)
#: JointState, names ['wheel', 'tyre_deflection'] (one per measurement): position = latest
#: position innovation z - Hx (m), velocity = latest velocity innovation (m/s), effort = latest
#: normalised innovation squared (NIS, dimensionless, 2 dof; > the gate: rejected).
ESTIMATE_INNOVATION = Topic('estimate/innovation', JointState, RELIABLE)
#: Bekker's pressure-sinkage law of the soil under the wheel, p = k z^n (doc/model.md §4), for
#: predicting the sinkage at other pressures: x = k (N/m^(n+2)), y = its std, z = validity.
ESTIMATE_BEKKER_K = Topic('estimate/bekker_k', Vector3Stamped, RELIABLE)
#: x = n (dimensionless), y = its std, z = 1.0 identified from the sinkage at two or more
#: pressures, 0.0 the nominal profile's n (not yet identifiable).
ESTIMATE_BEKKER_N = Topic('estimate/bekker_n', Vector3Stamped, RELIABLE)
#: Service std_srvs/Trigger of the estimator (private name ~/reset): re-initialise the filter.
ESTIMATOR_RESET_SERVICE = '~/reset'

# -- controller -> simulator (commands) -----------------------------------------------------
#: WrenchStamped: force.z = actuator force fa (N; > 0 pushes the wheel up and the soil down).
FORCE_COMMAND = Topic('command/actuator_force', WrenchStamped, RELIABLE)
#: FluidPressure: fluid_pressure = inflation-pressure setpoint (Pa, gauge), variance 0.
PRESSURE_COMMAND = Topic('command/tyre_pressure', FluidPressure, RELIABLE)

# -- controller: its own state, for plotting ---------------------------------------------------
#: JointState, names CONTROLLER_STATE_NAMES, values in ``position`` (velocity/effort 0):
#: error (m), p/i/d/feedforward/output (N), pressure_setpoint (Pa), and flags as 0/1:
#: limited (output at a limit or rate limit), safe_state, automatic, target_mode.
CONTROLLER_STATE = Topic('controller/state', JointState, RELIABLE)
CONTROLLER_STATE_NAMES = ('error', 'p', 'i', 'd', 'feedforward', 'output', 'pressure_setpoint',
                          'limited', 'safe_state', 'automatic', 'target_mode')

# -- global ---------------------------------------------------------------------------------
DIAGNOSTICS = Topic('/diagnostics', DiagnosticArray, RELIABLE)
CLOCK = Topic('/clock', Clock, RELIABLE)

#: Joint names of the three masses, in state order.
MASS_NAMES = ('wheel', 'soil', 'subsoil')

# -- planner (mobility-optimal pressure; doc/planner.md) -------------------------------------
#: JointState, names PLANNER_PREDICTION_NAMES, values in ``position`` (velocity/effort 0), one
#: per decision: pressures (Pa) setpoint, target (the optimum, or the hold), measured,
#: lower/upper bound; resistances (N) at the measured and the target pressure, saving (N) and
#: its fraction of the current resistance (1), compaction and flexing parts at the target (N);
#: sinkage (m) at the target, predicted at the measured pressure, estimated; max_safe_speed
#: and decision_speed (m/s); binding = index into PLANNER_CONSTRAINTS; flags 0/1:
#: soil_estimated, rate_limited. NaN: not known (no soil estimate yet).
PLANNER_PREDICTION = Topic('planner/prediction', JointState, RELIABLE)
PLANNER_PREDICTION_NAMES = (
    'setpoint', 'target', 'measured_pressure', 'lower_bound', 'upper_bound',
    'resistance_current', 'resistance_target', 'saving', 'saving_fraction',
    'compaction_target', 'flexing_target', 'sinkage_target', 'sinkage_predicted_current',
    'sinkage_estimated', 'max_safe_speed', 'decision_speed', 'binding', 'soil_estimated',
    'rate_limited')
#: The binding constraint of ``planner/prediction`` ``binding`` (core.mobility's names;
#: no_estimate: the hold before a soil estimate; held: a failed decision held the setpoint).
PLANNER_CONSTRAINTS = ('none', 'ctis_min', 'tyre_model_min', 'speed_min_pressure',
                       'max_deflection', 'ctis_max', 'tyre_model_max', 'max_soil_stress',
                       'no_estimate', 'held')
#: TwistStamped: twist.linear.x = the advisory, the highest speed (m/s) the speed table allows
#: at the tyre's measured pressure and load (0: inflate before moving); other fields 0.
PLANNER_MAX_SAFE_SPEED = Topic('planner/max_safe_speed', TwistStamped, RELIABLE)

# -- the vehicle (doc/vehicle_nodes.md): per-wheel topics are the ones above, in the wheel's
# namespace /wheel_<id>; these are the vehicle's own (node namespace /, so /vehicle/...) ----
#: TwistStamped: twist.linear.x = the vehicle's forward speed (m/s) on its route.
VEHICLE_SPEED = Topic('vehicle/speed', TwistStamped, RELIABLE)
#: Vector3Stamped: x = the first axle's distance along the route (m), y = the route time
#: (s), z = the longitudinal acceleration (m/s^2, positive forward).
VEHICLE_DISTANCE = Topic('vehicle/distance', Vector3Stamped, RELIABLE)
#: FluidPressure: fluid_pressure = the air reserve's gauge pressure (Pa); variance = 1.0
#: while brake priority holds the inflation (the reserve below its threshold), else 0.0.
VEHICLE_RESERVE = Topic('vehicle/compressor/reserve', FluidPressure, RELIABLE)
#: JointState, one name per wheel (the vehicle's order): position = tyre pressure (Pa),
#: velocity = the CTIS rate the compressor granted (Pa/s, > 0 inflating), effort = the
#: wheel load (N, with the load transfer).
VEHICLE_WHEEL_STATES = Topic('vehicle/wheel_states', JointState, RELIABLE)
#: TwistStamped: twist.linear.x = the vehicle's speed advisory (m/s): the lowest of its
#: wheels' maximum safe speeds at their measured pressures.
VEHICLE_SPEED_ADVISORY = Topic('vehicle/speed_advisory', TwistStamped, RELIABLE)
#: JointState, one name per pressure group (an axle with per-axle CTIS, a wheel with
#: per-wheel): position = the setpoint (Pa), velocity = the target (Pa), effort = the
#: group's predicted motion resistance at the target (N).
VEHICLE_SETPOINTS = Topic('vehicle/planner/setpoints', JointState, RELIABLE)


def wheel_topic(namespace, topic):
    """The :class:`Topic` ``topic`` of the wheel in ``namespace`` (``/wheel_fl``): its name
    fully qualified, for a node that serves several wheels."""
    return Topic(f'{namespace}/{topic.name}', topic.type, topic.qos)
