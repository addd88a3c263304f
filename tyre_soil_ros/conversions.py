"""Message conversion: ROS messages <-> plain floats and numpy arrays, with validation.

Every ``read_*`` function returns plain numbers or raises :class:`MessageError` whose
``reason`` is a short, stable key (for rejection counters, e.g. ``'non_finite'``) and whose
message says what was wrong. Every ``make_*`` function builds a stamped message.

The ``cdr_*`` functions read the sensor messages the estimator takes at the measurement rate
straight from their serialized form (a raw subscription: rclpy hands over the CDR bytes and
builds no Python message, which halves the cost of a message; bench/estimator_cost.py). They
read only the common, well-formed case and return None for anything else (another encoding,
unexpected lengths or names, a non-finite value), which the caller then deserializes in full
(:func:`deserialize`) and reads with the ``read_*`` function, so every rejection keeps its
reason.
"""

import copy
import functools
import math
import struct

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TwistStamped, Vector3Stamped, WrenchStamped
import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import FluidPressure, JointState

from .core.stamps import stamp_problem


class MessageError(ValueError):
    """A received message is malformed; ``reason`` is a short key for counting."""

    def __init__(self, reason, message):
        super().__init__(message)
        self.reason = reason


# -- time -----------------------------------------------------------------------------------
def stamp_to_ns(stamp):
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns):
    """Integer nanoseconds -> builtin_interfaces/Time."""
    ns = int(ns)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def check_stamp(stamp, now_ns, max_age_ns, max_future_ns=50_000_000):
    """Return the stamp in ns, or raise for a zero, future or stale stamp."""
    return check_stamp_ns(stamp_to_ns(stamp), now_ns, max_age_ns, max_future_ns)


def check_stamp_ns(t_ns, now_ns, max_age_ns, max_future_ns=50_000_000):
    """:func:`check_stamp` of a stamp already in ns (a serialized message's)."""
    problem = stamp_problem(t_ns, now_ns, max_age_ns, max_future_ns)
    if problem:
        raise MessageError(*problem)
    return t_ns


def _finite(value, what):
    value = float(value)
    if not math.isfinite(value):
        raise MessageError('non_finite', f'{what} is {value}')
    return value


# -- serialized messages (CDR) --------------------------------------------------------------
#: The encapsulation header of plain little-endian CDR (XCDR1), what Fast DDS and Cyclone DDS
#: use for ROS 2 messages; the offsets below count from the end of this 4-byte header (OMG DDS
#: XTypes 1.3, 7.4.3.4: primitives aligned to their size there, strings as uint32 length
#: with the terminating NUL, sequences as uint32 count then elements).
_CDR_LE = b'\x00\x01'
_HEADER = struct.Struct('<iII')         # stamp.sec, stamp.nanosec, frame_id length
_U32 = struct.Struct('<I')
_F64 = struct.Struct('<d')
_WRENCH = struct.Struct('<6d')


def deserialize(data, msg_type):
    """The message of type ``msg_type`` from its serialized bytes (rclpy's deserializer)."""
    return deserialize_message(data, msg_type)


def _cdr_stamp_end(data):
    """(stamp ns, offset after the header's frame_id) of a serialized stamped message."""
    sec, nanosec, length = _HEADER.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec, 16 + length


def cdr_joint(data, name):
    """(stamp ns, [position] or [position, velocity]) of a serialized one-joint JointState
    named ``name`` (bytes) with one position and at most one velocity, all finite; None for
    any other message (then :func:`deserialize` and :func:`read_joint_state` say why).

    A message of a shape read before (its length, frame_id length and name) is read with one
    struct of that layout (counts, name and values at their offsets, the padding skipped);
    any other goes through the CDR rules (:func:`_cdr_joint_parse`)."""
    try:
        if data[:2] != _CDR_LE:
            return None
        sec, nanosec, length = _HEADER.unpack_from(data, 4)
        layout = _JOINT_LAYOUTS.get((len(data), length, name))
        if layout is None:
            return _cdr_joint_parse(data, name)
        fields, expected = layout
        v = fields.unpack_from(data, 16 + length)
        if v[:4] != expected or v[5] != len(v) - 6:        # velocity count: 0 or 1
            return _cdr_joint_parse(data, name)
        z = [v[4]] if len(v) == 6 else [v[4], v[6]]
    except struct.error:
        return None
    return (sec * 1_000_000_000 + nanosec, z) if all(map(math.isfinite, z)) else None


#: (message length, frame_id length, name) -> (struct of the message after the frame_id:
#: name count, name length, name, position count, position, velocity count(, velocity);
#: the first four as they must be).
_JOINT_LAYOUTS = {}


def _cdr_joint_parse(data, name):
    """:func:`cdr_joint` by the CDR rules; notes the layout of a message it reads."""
    stamp, o = _cdr_stamp_end(data)
    start = o
    o += -o & 3
    names_at = o
    if _U32.unpack_from(data, o)[0] != 1:                      # one name
        return None
    length = _U32.unpack_from(data, o + 4)[0]
    if data[o + 8:o + 7 + length] != name:
        return None
    o += 8 + length
    o += -o & 3
    count_at = o
    if _U32.unpack_from(data, o)[0] != 1:                      # one position
        return None
    o += 4
    o += -(o - 4) & 7                                          # doubles: 8 from the body
    at = o
    z = [_F64.unpack_from(data, o)[0]]
    o += 8
    count = _U32.unpack_from(data, o)[0]                       # velocities: 0 or 1
    vel_at = 0
    if count == 1:
        o += 4
        o += -(o - 4) & 7
        vel_at = o
        z.append(_F64.unpack_from(data, o)[0])
    elif count:
        return None
    if not all(map(math.isfinite, z)):
        return None
    if len(_JOINT_LAYOUTS) < 16:
        fmt = (f'<{names_at - start}xII{length}s{count_at - names_at - 8 - length}xI'
               f'{at - count_at - 4}xdI')
        if vel_at:
            fmt += f'{vel_at - at - 12}xd'
        _JOINT_LAYOUTS[len(data), start - 16, name] = (
            struct.Struct(fmt), (1, length, name + b'\x00', 1))
    return stamp, z


def cdr_force(data):
    """(stamp ns, force.z) of a serialized WrenchStamped whose six components are finite;
    None for any other (then :func:`deserialize` and :func:`read_force` say why)."""
    try:
        if data[:2] != _CDR_LE:
            return None
        stamp, o = _cdr_stamp_end(data)
        o += -(o - 4) & 7
        wrench = _WRENCH.unpack_from(data, o)
    except struct.error:
        return None
    return (stamp, wrench[2]) if all(map(math.isfinite, wrench)) else None


_VECTOR = struct.Struct('<3d')


def cdr_scalar(data):
    """(stamp ns, frame_id, x, y, z) of a serialized Vector3Stamped whose vector is finite
    and frame_id plain ASCII; None for any other (then :func:`deserialize` and
    :func:`read_scalar` say why)."""
    try:
        if data[:2] != _CDR_LE:
            return None
        stamp, o = _cdr_stamp_end(data)
        frame = data[16:o - 1]
        if not frame.isascii() or data[o - 1:o] != b'\x00':
            return None
        o += -(o - 4) & 7
        x, y, z = _VECTOR.unpack_from(data, o)
    except struct.error:
        return None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        return None
    return stamp, frame.decode('ascii'), x, y, z


class CdrPacker:
    """The serialized form of one message shape, refilled per publication: the estimator's
    and the controller's measurement-rate outputs are published raw (``Publisher.publish``
    takes bytes), half the cost of a built message (``bench/message_cost.py``).

    ``prototype`` is a message as it will be published (frame, names and array lengths
    fixed); ``slots`` name its float64 fields and arrays that change (``'vector.x'``,
    ``'position'``), in the order :meth:`pack` takes their values. The constant bytes are
    rclpy's own serialization of the prototype; the offsets of the stamp and of each slot
    are found by serializing it with marker values, so no CDR layout is assumed.
    """

    _STAMP = struct.Struct('<iI')
    _MARK_SEC, _MARK_NANOSEC = 0x5A5A1234, 0x1234ABCD

    def __init__(self, prototype, slots):
        msg = copy.deepcopy(prototype)
        marks = []
        for slot in slots:
            *path, leaf = slot.split('.')
            owner = functools.reduce(getattr, path, msg)
            current = getattr(owner, leaf)
            if isinstance(current, float):
                setattr(owner, leaf, self._mark(len(marks)))
                marks.append(1)
            else:
                if isinstance(current, str) or not all(isinstance(v, float) for v in current):
                    raise ValueError(f'CdrPacker: {slot} is not a float64 field or array')
                n = len(current)
                setattr(owner, leaf, [self._mark(len(marks) + k) for k in range(n)])
                marks.extend([1] * n)
        msg.header.stamp.sec, msg.header.stamp.nanosec = self._MARK_SEC, self._MARK_NANOSEC
        data = serialize_message(msg)
        self._stamp_at = self._find(data, self._STAMP.pack(self._MARK_SEC, self._MARK_NANOSEC))
        offsets = [self._find(data, _F64.pack(self._mark(k))) for k in range(len(marks))]
        # Contiguous doubles are written with one struct each.
        self._runs = []
        start = 0
        for k in range(1, len(offsets) + 1):
            if k == len(offsets) or offsets[k] != offsets[k - 1] + 8:
                self._runs.append((struct.Struct(f'<{k - start}d'), offsets[start], start, k))
                start = k
        self._buf = bytearray(serialize_message(prototype))
        self.size = len(offsets)

    @staticmethod
    def _mark(k):
        return -1.2345678901234567e-301 * (k + 1)

    @staticmethod
    def _find(data, pattern):
        at = data.find(pattern)
        if at < 0 or data.find(pattern, at + 1) >= 0:
            raise ValueError('CdrPacker: a marker is not found exactly once')
        return at

    def pack(self, stamp_ns, values):
        """The serialized message stamped ``stamp_ns`` with the slots' ``values`` (floats, in
        slot order, arrays flattened)."""
        buf = self._buf
        self._STAMP.pack_into(buf, self._stamp_at, *divmod(stamp_ns, 1_000_000_000))
        for packer, offset, start, end in self._runs:
            packer.pack_into(buf, offset, *values[start:end])
        return bytes(buf)


# -- scalars with uncertainty (Vector3Stamped: x value, y sigma) ----------------------------
def make_scalar(stamp, frame_id, value, sigma=0.0, valid=True):
    """Vector3Stamped carrying a value (x), its standard deviation (y) and validity (z)."""
    msg = Vector3Stamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.vector.x = float(value)
    msg.vector.y = float(sigma)
    msg.vector.z = 1.0 if valid else 0.0
    return msg


def read_scalar(msg, what='value'):
    """(value, sigma, valid) from a Vector3Stamped; sigma must be finite and >= 0."""
    value = _finite(msg.vector.x, f'{what} (vector.x)')
    sigma = _finite(msg.vector.y, f'{what} sigma (vector.y)')
    if sigma < 0.0:
        raise MessageError('negative_sigma', f'{what} sigma (vector.y) is {sigma} < 0')
    return value, sigma, msg.vector.z >= 0.5


# -- joint states ---------------------------------------------------------------------------
def make_joint_state(stamp, names, position, velocity, effort=None):
    """JointState with all three arrays filled (rosbag tools reject empty arrays)."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in (effort if effort is not None else [0.0] * len(names))]
    return msg


def read_joint_state(msg, names):
    """(position, velocity) arrays from a JointState with exactly the expected joint names."""
    if list(msg.name) != list(names):
        raise MessageError('wrong_names',
                           f'joint names {list(msg.name)}; expected {list(names)}')
    n = len(names)
    if len(msg.position) != n or len(msg.velocity) not in (0, n):
        raise MessageError('wrong_length',
                           f'{len(msg.position)} positions and {len(msg.velocity)} velocities; '
                           f'expected {n} of each')
    position = np.asarray(msg.position, dtype=float)
    velocity = np.asarray(msg.velocity, dtype=float) if len(msg.velocity) else np.zeros(n)
    if not (np.all(np.isfinite(position)) and np.all(np.isfinite(velocity))):
        raise MessageError('non_finite', 'joint state contains NaN or inf')
    return position, velocity


# -- forces and pressures -------------------------------------------------------------------
def make_force(stamp, frame_id, force_z):
    """WrenchStamped with only force.z set (N)."""
    msg = WrenchStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.wrench.force.z = float(force_z)
    return msg


def read_force(msg, what='force.z'):
    """force.z of a WrenchStamped (N); all six components must be finite."""
    w = msg.wrench
    for v in (w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z):
        _finite(v, 'wrench component')
    return float(w.force.z)


def make_speed(stamp, frame_id, speed_mps):
    """TwistStamped with only twist.linear.x set (the forward speed, m/s)."""
    msg = TwistStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.twist.linear.x = float(speed_mps)
    return msg


def read_speed(msg):
    """twist.linear.x of a TwistStamped (m/s); all six components must be finite."""
    t = msg.twist
    for v in (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z):
        _finite(v, 'twist component')
    return float(t.linear.x)


def make_pressure(stamp, frame_id, pressure_pa, variance=0.0):
    """FluidPressure in Pa with its variance."""
    msg = FluidPressure()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.fluid_pressure = float(pressure_pa)
    msg.variance = float(variance)
    return msg


def read_pressure(msg):
    """fluid_pressure of a FluidPressure message (Pa)."""
    _finite(msg.variance, 'variance')
    return _finite(msg.fluid_pressure, 'fluid_pressure')


# -- diagnostics ----------------------------------------------------------------------------
LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN,
          'error': DiagnosticStatus.ERROR, 'stale': DiagnosticStatus.STALE}


def make_status(name, hardware_id, level, message, values):
    """DiagnosticStatus with key/values (values formatted with repr-like precision)."""
    status = DiagnosticStatus()
    status.name = name
    status.hardware_id = hardware_id
    status.level = LEVELS[level]
    status.message = message
    status.values = [KeyValue(key=str(k), value=f'{v:.6g}' if isinstance(v, float) else str(v))
                     for k, v in values.items()]
    return status


def make_diagnostics(stamp, statuses):
    """DiagnosticArray of the given statuses."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = list(statuses)
    return msg
