# SPDX-License-Identifier: Apache-2.0
"""
Tests of ptstab_ros.protocol: the prebuilt serialized JointState of the hot path.

Reference: rclpy's own deserializer (``rclpy.serialization.deserialize_message``) and the
independent ``rosbags`` CDR deserializer read the bytes back into the fields that were set.
"""

import numpy as np
from ptstab_ros.protocol import (
    decode_joint_state,
    DesignRecord,
    DesignRecordError,
    JointStateReader,
    JointStateTemplate,
    SerializedJointState,
)
import pytest
from rclpy.serialization import deserialize_message
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import JointState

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


# ---------------------------------------------------------------- JointStateReader
def joint_state_bytes(names, stamp_ns, frame_id='', **arrays) -> bytes:
    from rclpy.serialization import serialize_message
    msg = JointState(name=list(names), **{k: list(v) for k, v in arrays.items()})
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return serialize_message(msg)


def test_reader_returns_what_rclpy_serialized_across_layout_changes():
    """Compare with a reference: the values and stamps put into rclpy's own serialization."""
    reader = JointStateReader('position')
    layouts = [(['x1', 'x2', 'x3', 'x4'], ''), (['x1', 'x2', 'x3', 'x4'], ''),
               (['a', 'bb', 'ccc'], 'base'), (['x1', 'x2', 'x3', 'x4'], ''),
               ([f'x{i + 1}' for i in range(12)], 'w')]
    for k, (names, frame) in enumerate(layouts):
        values = RNG.standard_normal(len(names))
        stamp = 1_797_185_481_193_708_116 + k
        data = joint_state_bytes(names, stamp, frame, position=values,
                                 velocity=values[:1], effort=values[:2])
        got_stamp, got = reader.read(data)
        assert got_stamp == stamp
        assert np.array_equal(got, values)


@pytest.mark.parametrize('field', ['position', 'velocity', 'effort'])
def test_reader_reads_each_field(field):
    data = joint_state_bytes(['j1', 'j2'], 5, position=[1.0, 2.0], velocity=[3.0, 4.0],
                             effort=[5.0, 6.0])
    expected = {'position': [1.0, 2.0], 'velocity': [3.0, 4.0], 'effort': [5.0, 6.0]}[field]
    reader = JointStateReader(field)
    for _ in range(2):   # the full decode, then the cached layout
        assert list(reader.read(data)[1]) == expected


def test_reader_empty_array_and_malformed_bytes():
    reader = JointStateReader('position')
    assert len(reader.read(joint_state_bytes(['j1'], 7))[1]) == 0
    with pytest.raises(ValueError, match='malformed JointState'):
        reader.read(b'\x00\x01\x00\x00\x05')
    with pytest.raises(ValueError, match='position, velocity or effort'):
        JointStateReader('positions')


@pytest.mark.parametrize('field', ['position', 'velocity', 'effort'])
def test_template_decodes_a_match_as_the_full_decoder_and_matches_nothing_else(field):
    """Reference: decode_joint_state (the full parse) of each message."""
    def message(stamp, names=('x1', 'x2', 'x3'), frame='', **arrays):
        values = {'position': [], 'velocity': [], 'effort': [], **arrays}
        return joint_state_bytes(names, stamp, frame, **values)

    base = message(10, **{field: [1.0, 2.0, 3.0]})
    template = JointStateTemplate.of(base, field)
    assert template is not None and template.names == ['x1', 'x2', 'x3']
    same = message(1_797_185_481_193_708_116, **{field: [-4.0, 5.5, 1e300]})
    assert template.matches(same)
    # What follows the last array is padding, which rclpy's serializer leaves unset: ignored,
    # as the full decode ignores it.
    assert template.matches(bytes(same) + b'\xa5' * 8)
    stamp, names, arrays = decode_joint_state(same)
    assert template.stamp(same) == stamp and names == template.names
    assert np.array_equal(template.values(same), arrays[field])
    others = {'names': message(10, names=('x1', 'x2', 'y3'), **{field: [1.0, 2.0, 3.0]}),
              'frame_id': message(10, frame='w', **{field: [1.0, 2.0, 3.0]}),
              'length': message(10, names=('x1', 'x2', 'x3'), **{field: [1.0, 2.0]})}
    for other in ('position', 'velocity', 'effort'):
        if other != field:   # another array of the message is not empty
            others[other] = message(10, **{field: [1.0, 2.0, 3.0], other: [7.0]})
    big_endian = bytearray(base)
    big_endian[1] = 0
    others['endianness'] = bytes(big_endian)
    for what, data in others.items():
        assert not template.matches(data), what
    # No template for an empty array or a big-endian message (rosbags' serializer); malformed
    # bytes are refused.
    assert JointStateTemplate.of(message(3), field) is None
    types = TYPESTORE.types
    header = types['std_msgs/msg/Header'](stamp=types['builtin_interfaces/msg/Time'](
        sec=0, nanosec=10), frame_id='')
    arrays = {name: np.array([1.0, 2.0, 3.0] if name == field else [])
              for name in ('position', 'velocity', 'effort')}
    msg = types['sensor_msgs/msg/JointState'](header=header, name=['x1', 'x2', 'x3'], **arrays)
    big = TYPESTORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState', little_endian=False)
    assert decode_joint_state(bytes(big))[2][field].tolist() == [1.0, 2.0, 3.0]
    assert JointStateTemplate.of(bytes(big), field) is None
    with pytest.raises(ValueError, match='malformed JointState'):
        JointStateTemplate.of(b'\x00\x01\x00\x00\x05', field)


# ---------------------------------------------------------------- DesignRecord
SPEC = {'A': [[0.0, 1.0], [0.0, 0.0]], 'B': [[0.0], [1.0]], 'u_max': 1.0,
        'omega': {'kind': 'ball', 'D': 1.0}, 'eta': 5.0}


def test_record_round_trip_keeps_one_eta():
    record = DesignRecord(SPEC, 5.0, 2_000_000_000, 3_000_000_000, results={'T': 13.0})
    changed = record.replace(eta=2.5, effective_from_ns=4_000_000_000)
    back = DesignRecord.from_json(changed.to_json())
    assert back == changed
    assert back.eta == back.spec['eta'] == 2.5 and record.spec['eta'] == 5.0
    d = changed.to_dict()
    assert d['record_version'] == 2 and d['T'] == 13.0
    assert d['maneuver_start'] == 2.0 and d['effective_from'] == 4.0
    assert d['certificate'] is None and d['zero_input'] is False


def test_record_of_version_1_says_nothing_of_its_stamps():
    back = DesignRecord.from_dict({'spec': SPEC, 'eta': 2.0, 'maneuver_start': 1.5,
                                   'T': 13.0})
    assert back.effective_from_ns is None and back.maneuver_start_ns == 1_500_000_000
    assert back.eta == back.spec['eta'] == 2.0 and back.results == {'T': 13.0}


@pytest.mark.parametrize('record, match', [
    ({'T': 64.0}, "has no 'spec'"),
    ({'spec': {'A': [[0.0]]}}, r"'spec' lacks \['B', 'u_max', 'omega'\]"),
    ({'spec': SPEC, 'eta': -1.0}, 'eta must be finite and >= 0'),
    ({'spec': SPEC, 'eta': 'fast'}, 'could not convert'),
    ([1, 2], 'is a JSON object'),
])
def test_bad_records_are_refused_with_the_reason(record, match):
    with pytest.raises(DesignRecordError, match=match):
        DesignRecord.from_dict(record)
    with pytest.raises(DesignRecordError, match='not JSON'):
        DesignRecord.from_json('{"spec": ')
