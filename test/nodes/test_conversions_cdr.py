"""The estimator's readers of serialized sensor messages (conversions.cdr_*) against rclpy's
own serializer: the same stamp and values for every well-formed case, None (the full
deserialization then says why) for everything else."""

import math

import pytest
from rclpy.serialization import serialize_message

from tyre_soil_ros import conversions as conv

pytestmark = pytest.mark.ros

STAMP_NS = 1_797_000_123 * 1_000_000_000 + 456_789_012


@pytest.mark.parametrize('frame', ['', 'a', 'ab', 'abc', 'wheel', 'base_link_12'])
@pytest.mark.parametrize('name', ['wheel', 'tyre_deflection'])
@pytest.mark.parametrize('velocity', [[], [-0.25]])
def test_joint_state_read_from_its_bytes(frame, name, velocity):
    # Frame and joint names of every length mod 4 and mod 8 exercise the CDR alignment.
    msg = conv.make_joint_state(conv.ns_to_stamp(STAMP_NS), [name], [0.0123], velocity)
    msg.header.frame_id = frame
    data = serialize_message(msg)
    assert conv.cdr_joint(data, name.encode()) == (STAMP_NS, [0.0123] + velocity)
    assert conv.cdr_joint(data, b'other') is None
    back = conv.deserialize(data, type(msg))
    assert conv.stamp_to_ns(back.header.stamp) == STAMP_NS


@pytest.mark.parametrize('frame', ['', 'abc', 'base_link_12'])
@pytest.mark.parametrize('velocity', [[], [-0.25]])
def test_a_joint_state_of_a_shape_read_before_is_read_by_its_layout(frame, velocity):
    # The first message of a shape is parsed by the CDR rules and its layout noted; the next
    # ones of that shape (other stamps and values) are read by the layout: the same answers.
    def data(stamp_ns, position, vel, name='wheel'):
        msg = conv.make_joint_state(conv.ns_to_stamp(stamp_ns), [name], [position], vel)
        msg.header.frame_id = frame
        return serialize_message(msg)
    conv.cdr_joint(data(STAMP_NS, 0.5, velocity), b'wheel')
    assert any(key[1] == len(frame) + 1 for key in conv._JOINT_LAYOUTS)
    for k in range(5):
        vel = [v * k for v in velocity]
        assert conv.cdr_joint(data(STAMP_NS + k, -0.01 * k, vel), b'wheel') == (
            STAMP_NS + k, [-0.01 * k] + vel)
    # Same length, frame and asked-for name, but another joint name: not this layout's.
    assert conv.cdr_joint(data(STAMP_NS, 0.1, velocity, name='wheeX'), b'wheel') is None
    assert conv.cdr_joint(data(STAMP_NS, math.nan, velocity), b'wheel') is None


@pytest.mark.parametrize('change', ['two_names', 'two_positions', 'two_velocities', 'nan',
                                    'inf_velocity', 'truncated', 'big_endian'])
def test_joint_state_outside_the_common_case_is_left_to_the_full_reader(change):
    names, position, velocity = ['wheel'], [0.01], [0.2]
    if change == 'two_names':
        names = ['wheel', 'x']
    elif change == 'two_positions':
        position = [0.01, 0.02]
    elif change == 'two_velocities':
        velocity = [0.2, 0.3]
    elif change == 'nan':
        position = [math.nan]
    elif change == 'inf_velocity':
        velocity = [math.inf]
    msg = conv.make_joint_state(conv.ns_to_stamp(STAMP_NS), names, position, velocity)
    data = serialize_message(msg)
    if change == 'truncated':
        data = data[:-24]                     # ends inside the velocity (effort is not read)
    elif change == 'big_endian':
        data = b'\x00\x00' + data[2:]
    assert conv.cdr_joint(data, b'wheel') is None


@pytest.mark.parametrize('frame', ['', 'wheel', 'wheel_frame', 'abcdefg'])
def test_wrench_read_from_its_bytes(frame):
    msg = conv.make_force(conv.ns_to_stamp(STAMP_NS), frame, 16_929.5)
    msg.wrench.torque.y = 2.0
    data = serialize_message(msg)
    assert conv.cdr_force(data) == (STAMP_NS, 16_929.5)
    msg.wrench.torque.x = math.nan                  # every component must be finite
    assert conv.cdr_force(serialize_message(msg)) is None
    assert conv.cdr_force(data[:30]) is None


@pytest.mark.parametrize('frame', ['', 'a', 'wheel', 'base_link_12'])
def test_packed_scalar_is_the_message_rclpy_would_serialize(frame):
    proto = conv.make_scalar(conv.ns_to_stamp(0), frame, 0.0)
    packer = conv.CdrPacker(proto, ('vector.x', 'vector.y', 'vector.z'))
    for stamp, values in ((STAMP_NS, (0.0123, 4.5e-4, 1.0)), (1, (-1e300, 0.0, 0.0)),
                          (STAMP_NS + 1, (math.pi, 2.0, 1.0))):
        back = conv.deserialize(packer.pack(stamp, values), type(proto))
        want = conv.make_scalar(conv.ns_to_stamp(stamp), frame, *values[:2], values[2] > 0.5)
        assert back == want
        # The same bytes but the alignment padding (rclpy leaves it uninitialised).
        assert len(packer.pack(stamp, values)) == len(serialize_message(want))


@pytest.mark.parametrize('frame', ['', 'abc', 'wheel'])
@pytest.mark.parametrize('names', [['wheel', 'tyre_deflection'], ['wheel', 'soil', 'subsoil']])
@pytest.mark.parametrize('slots', [('position', 'velocity'), ('position', 'velocity', 'effort')])
def test_packed_joint_state_is_the_message_rclpy_would_serialize(frame, names, slots):
    n = len(names)
    proto = conv.make_joint_state(conv.ns_to_stamp(0), names, [0.0] * n, [0.0] * n)
    proto.header.frame_id = frame
    packer = conv.CdrPacker(proto, slots)
    assert packer.size == n * len(slots)
    values = [0.001 * (k + 1) * (-1) ** k for k in range(packer.size)]
    back = conv.deserialize(packer.pack(STAMP_NS, values), type(proto))
    want = conv.make_joint_state(conv.ns_to_stamp(STAMP_NS), names, values[:n],
                                 values[n:2 * n], values[2 * n:] or None)
    want.header.frame_id = frame
    assert back == want
    # Refilled, not appended to: the next stamp's values replace the last.
    again = conv.deserialize(packer.pack(STAMP_NS + 5, [0.0] * packer.size), type(proto))
    assert list(again.position) == [0.0] * n and again.header.stamp.nanosec == 456_789_017


def test_a_packer_refuses_a_slot_that_is_not_a_float64():
    proto = conv.make_scalar(conv.ns_to_stamp(0), 'wheel', 0.0)
    with pytest.raises(ValueError, match='header.frame_id'):
        conv.CdrPacker(proto, ('header.frame_id',))


@pytest.mark.parametrize('frame', ['', 'a', 'wheel', 'base_link_12'])
def test_scalar_read_from_its_bytes(frame):
    msg = conv.make_scalar(conv.ns_to_stamp(STAMP_NS), frame, 0.0937, 2.5e-4, True)
    data = serialize_message(msg)
    assert conv.cdr_scalar(data) == (STAMP_NS, frame, 0.0937, 2.5e-4, 1.0)
    msg.vector.y = -1.0                 # read: the caller refuses the negative sigma
    assert conv.cdr_scalar(serialize_message(msg))[3] == -1.0
    msg.vector.z = math.nan
    assert conv.cdr_scalar(serialize_message(msg)) is None
    assert conv.cdr_scalar(data[:-4]) is None
    assert conv.cdr_scalar(b'\x00\x00' + data[2:]) is None


def test_scalar_with_a_frame_that_is_not_ascii_is_left_to_the_full_reader():
    msg = conv.make_scalar(conv.ns_to_stamp(STAMP_NS), 'r\u00e4d', 0.1)
    assert conv.cdr_scalar(serialize_message(msg)) is None
