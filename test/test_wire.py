"""Tests of ptstab_ros.wire: the prebuilt serialized JointState of the hot path.

Reference: rclpy's own deserializer (``rclpy.serialization.deserialize_message``) and the
independent ``rosbags`` CDR deserializer read the bytes back into the fields that were set.
"""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState

from ptstab_ros.wire import SerializedJointState

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
RNG = np.random.default_rng(7)

CASES = [
    (['u1'], 'effort'),
    (['u1', 'u2', 'u3'], 'effort'),
    (['x1', 'x2', 'x3', 'x4'], 'position'),
    ([f'x{i + 1}' for i in range(64)], 'position'),     # n = 64: names of 2 and 3 characters
    (['t', 'gamma_bar', 'V', 'saturated', 'U1', 'U2'], 'position'),
    (['v'], 'velocity'),
]


@pytest.mark.parametrize('names, field', CASES, ids=[f'{f}-{len(n)}' for n, f in CASES])
def test_bytes_deserialize_to_the_fields_written(names, field):
    msg = SerializedJointState(names, field)
    for sec, nanosec in [(0, 0), (64, 999_999_999), (1_797_185_481, 193_708_116)]:
        values = RNG.standard_normal(len(names)) * 10.0 ** RNG.integers(-300, 300, len(names))
        msg.values[:] = values
        msg.set_stamp(sec, nanosec)
        data = msg.data()
        back = deserialize_message(data, JointState)
        assert (back.header.stamp.sec, back.header.stamp.nanosec) == (sec, nanosec)
        assert back.header.frame_id == ''
        assert list(back.name) == list(names)
        assert np.array_equal(np.asarray(getattr(back, field)), values)   # bit for bit
        for other in {'position', 'velocity', 'effort'} - {field}:
            assert len(getattr(back, other)) == 0
        independent = TYPESTORE.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
        assert independent.header.stamp.sec == sec
        assert independent.header.stamp.nanosec == nanosec
        assert list(independent.name) == list(names)
        assert np.array_equal(getattr(independent, field), values)


def test_values_start_at_zero_and_data_is_a_snapshot():
    msg = SerializedJointState(['a', 'b'], 'effort')
    assert np.array_equal(msg.values, [0.0, 0.0])
    first = msg.data()
    msg.values[:] = [1.5, -2.5]
    assert list(deserialize_message(first, JointState).effort) == [0.0, 0.0]
    assert list(deserialize_message(msg.data(), JointState).effort) == [1.5, -2.5]


def test_special_values_pass_through_unchanged():
    # The plant and the controller refuse non-finite values before they get here; the wire
    # format itself must not alter any bit pattern.
    msg = SerializedJointState(['a', 'b', 'c'], 'position')
    msg.values[:] = [np.inf, -0.0, 5e-324]
    back = np.asarray(deserialize_message(msg.data(), JointState).position)
    assert np.isposinf(back[0]) and np.signbit(back[1]) and back[2] == 5e-324


def test_unknown_field_is_refused_with_the_choices():
    with pytest.raises(ValueError, match='position, velocity or effort'):
        SerializedJointState(['a'], 'positions')


def test_no_names_is_refused():
    with pytest.raises(ValueError, match='at least one name'):
        SerializedJointState([], 'position')
