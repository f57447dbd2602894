# SPDX-License-Identifier: Apache-2.0
"""
The run protocol: topic names and types, QoS, stamps, CDR access and the design record.

Every node, the recorder, ``ptstab check`` and ``ptstab replay`` take these from here.

QoS profiles (``PUB_QOS``, ``PEER_QOS``, ``STATE_QOS``, ``DESIGN_QOS``, ``RECORD_QOS``,
``RECORDER_QOS``, ``RECORDER_QOS_LATCHED``) are rclpy objects built on first use, so that
reading a recording (``ptstab check``) needs no rclpy.

CDR: ``publisher.publish(msg)`` converts the Python message to its C struct and serializes it at
every call (7 us for a JointState with five names on this machine); ``publish(bytes)`` hands CDR
bytes to the middleware directly (1.2 us). The loop's messages have fixed names and one float
array of fixed length, so :class:`SerializedJointState` has rclpy serialize them once; each step
then writes the stamp and the values into that buffer and publishes a copy. Subscribers receive
exactly the bytes rclpy would have produced for the same message. Reading goes the other way
with just enough XCDR1 for the run's types (:func:`decode_joint_state`, :func:`decode_string`,
:func:`cdr_stamp_ns`), with neither rclpy nor a ROS environment.

The design record (:class:`DesignRecord`) is the JSON the controller publishes on ``design``:
the design's inputs (``spec``) and results, the ``eta`` and maneuver start in force, and the
stamp ``effective_from_ns`` of the first state whose input it governs. A record governs the
inputs of every state stamped from its ``effective_from_ns`` up to the next record's; readers
attribute inputs to records by stamp, never by arrival order.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
import struct
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = [
    'CLOCK', 'DESIGN', 'DESIGN_METADATA_NAME', 'DIAGNOSTICS', 'DesignRecord', 'DesignRecordError',
    'INPUT', 'JOINT_STATES', 'JOINT_TOPIC_FIELDS', 'JointStateReader', 'NS_PER_S',
    'PARAMETER_EVENTS', 'PUB_QOS_DEPTH', 'RECORD_QOS_DEPTH', 'RECORD_VERSION', 'STATE',
    'STATE_READERS', 'STATUS', 'STATUS_FIELDS',
    'JointStateTemplate', 'SerializedJointState', 'TOPIC_TYPES', 'cdr_stamp_ns',
    'decode_joint_state', 'decode_string',
    'input_names', 'maneuver_time', 'split_ns', 'stamp_ns', 'state_names', 'status_names',
]

NS_PER_S = 1_000_000_000

# Topics, relative to the node namespace (so they can be remapped) unless absolute.
STATE = 'state'
INPUT = 'input'
STATUS = 'status'
DESIGN = 'design'
# The controller's count of the other subscriptions of `state` it sees (std_msgs/UInt32,
# transient local): a lockstep plant waits for that many (plant_sim.start_gate).
STATE_READERS = 'state_readers'
JOINT_STATES = 'joint_states'
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'
PARAMETER_EVENTS = '/parameter_events'
TOPIC_TYPES = {
    STATE: 'sensor_msgs/msg/JointState',
    INPUT: 'sensor_msgs/msg/JointState',
    STATUS: 'sensor_msgs/msg/JointState',
    DESIGN: 'std_msgs/msg/String',
    CLOCK: 'rosgraph_msgs/msg/Clock',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    PARAMETER_EVENTS: 'rcl_interfaces/msg/ParameterEvent',
}
# Which JointState array carries the values of each run topic.
JOINT_TOPIC_FIELDS = {STATE: 'position', INPUT: 'effort', STATUS: 'position'}
# The status message's leading names; U1..Um (the unsaturated command) follow.
STATUS_FIELDS = ('t', 'gamma_bar', 'V', 'saturated')


def state_names(n: int) -> list[str]:
    """Names x1..xn of a state message."""
    return [f'x{i + 1}' for i in range(n)]


def input_names(m: int) -> list[str]:
    """Names u1..um of an input message."""
    return [f'u{i + 1}' for i in range(m)]


def status_names(m: int) -> list[str]:
    """Names of a status message: t, gamma_bar, V, saturated, U1..Um."""
    return list(STATUS_FIELDS) + [f'U{i + 1}' for i in range(m)]


# ----------------------------------------------------------------------------- QoS
# Every writer of the run's topics (state and /clock of the plant, input and status of the
# controller) keeps 1000 samples for its readers: a reliable keep-last writer drops the oldest
# unacknowledged sample when its history is full, so a recorder that stalled 100 ms writing a
# chunk (measured: 19 states lost at 1 kHz with depth 10) loses nothing up to 1 s at 1 kHz.
# Transient local: a reader that matches late (the recorder discovering a participant after
# the loop has started, 0.7 s once in the demo) and asks for it gets those 1000 samples;
# volatile readers (the controller, the plant) get none of the past and are compatible.
PUB_QOS_DEPTH = 1000
# The nodes' readers of each other (plant: input; replay, tests) and the robot command writer:
# in lockstep one sample is in flight at a time, in realtime the newest one counts.
PEER_QOS_DEPTH = 10
# The controller's state reader: at 1 kHz in realtime a scheduling stall of more than 10 ms on
# a loaded 2-core machine overflowed 10 and lost states (measured, test/test_load.py);
# answering a 100 ms backlog is harmless, the plant holds the newest input.
STATE_QOS_DEPTH = 100
# The recorder's readers: DDS keeps receiving while its executor is busy (flushing a chunk, or
# starved by the loop's processes on a loaded 2-core host), and a keep-last reader overwrites
# what the executor has not taken yet. 1000 (0.57 s of a 1750-steps/s lockstep run) lost about
# 100 states, inputs and statuses twice in CI; 10000 holds 5 s of such a run (2 MB per topic).
RECORDER_QOS_DEPTH = 10000

# The recorder's reader of the design records keeps 100: with 1, a recorder starved while a
# burst of parameter changes came (records 2-6 ms of simulated time apart in a lockstep run)
# kept only the last of them, and the file held inputs governed by records it did not have
# (a fresh-clone `make test`). The controller's writer keeps 1 (DESIGN_QOS): a deeper writer
# history changes how DDS treats its readers (10000-sample writers delayed a restarted
# controller's loop by the killed reader's 20-s lease).
RECORD_QOS_DEPTH = 100

# name -> (depth, transient local); all reliable keep-last. DESIGN_QOS is latched: a recorder
# or checker started later still gets the record in force.
_QOS = {
    'PUB_QOS': (PUB_QOS_DEPTH, True),
    'PEER_QOS': (PEER_QOS_DEPTH, False),
    'STATE_QOS': (STATE_QOS_DEPTH, False),
    'DESIGN_QOS': (1, True),
    'RECORD_QOS': (RECORD_QOS_DEPTH, True),
    'RECORDER_QOS': (RECORDER_QOS_DEPTH, False),
    'RECORDER_QOS_LATCHED': (RECORDER_QOS_DEPTH, True),
}
_qos_cache: dict[str, Any] = {}


def __getattr__(name: str) -> Any:
    """Return the QoS profiles, built with rclpy at first use (PEP 562)."""
    if name not in _QOS:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    if name not in _qos_cache:
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        depth, latched = _QOS[name]
        _qos_cache[name] = QoSProfile(
            reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
            depth=depth, durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                     else DurabilityPolicy.VOLATILE))
    return _qos_cache[name]


# ----------------------------------------------------------------------------- stamps
def stamp_ns(stamp: Any) -> int:
    """Return a builtin_interfaces/Time (``sec``, ``nanosec``) in integer ns."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def maneuver_time(stamp_ns: int, start_ns: int) -> float:
    """
    Return t = stamp - maneuver start in s, from integer ns.

    As the controller and the checker compute it.
    """
    return (stamp_ns - start_ns) * 1e-9


def split_ns(ns: int) -> tuple[int, int]:
    """Integer ns as (sec, nanosec) of a builtin_interfaces/Time."""
    return divmod(int(ns), NS_PER_S)


# ----------------------------------------------------------------------------- CDR
_CDR_LE = b'\x00\x01'          # encapsulation header: plain CDR, little endian
_STAMP = struct.Struct('<iI')  # builtin_interfaces/Time: int32 sec, uint32 nanosec
_ARRAYS = ('position', 'velocity', 'effort')   # JointState's arrays, in message order
_STAMP_OFFSET = 4              # header.stamp is the first field, right after the 4-byte header
_VALUES_FROM = _STAMP_OFFSET + _STAMP.size   # frame_id and what follows: a loop's fixed layout


def cdr_stamp_ns(data: bytes) -> int:
    """``header.stamp`` in integer ns of a CDR message that starts with a std_msgs/Header."""
    end = '<' if data[1] & 1 else '>'
    sec, nanosec = struct.unpack_from(end + 'iI', data, _STAMP_OFFSET)
    return sec * NS_PER_S + nanosec


class _CdrReader:
    """Just enough XCDR1 (what rmw_fastrtps writes) for the run's message types."""

    __slots__ = ('buf', 'pos', 'end')

    def __init__(self, data: bytes) -> None:
        if len(data) < 4:
            raise ValueError(f'CDR message of {len(data)} bytes is shorter than its header')
        # Byte 1 of the encapsulation header: 0 = big endian, 1 = little endian.
        self.end = '<' if data[1] & 1 else '>'
        self.buf = memoryview(data)[4:]
        self.pos = 0

    def _align(self, size: int) -> None:
        self.pos += -self.pos % size

    def u32(self) -> int:
        self._align(4)
        (value,) = struct.unpack_from(self.end + 'I', self.buf, self.pos)
        self.pos += 4
        return value

    def i32(self) -> int:
        self._align(4)
        (value,) = struct.unpack_from(self.end + 'i', self.buf, self.pos)
        self.pos += 4
        return value

    def string(self) -> str:
        length = self.u32()  # includes the terminating NUL
        text = bytes(self.buf[self.pos:self.pos + max(length - 1, 0)]).decode('utf-8')
        self.pos += length
        return text

    def strings(self) -> list[str]:
        return [self.string() for _ in range(self.u32())]

    def doubles(self) -> NDArray[np.float64]:
        count = self.u32()
        if count == 0:  # Fast-CDR does not align an empty array
            return np.empty(0)
        self._align(8)
        values = np.frombuffer(self.buf, dtype=np.dtype(np.float64).newbyteorder(self.end),
                               count=count, offset=self.pos)
        self.pos += 8 * count
        return values.astype(np.float64)


def _array_index(field: str) -> int:
    """Return the place of a JointState array in the message; ValueError naming the choices."""
    if field not in _ARRAYS:
        raise ValueError(f'field must be position, velocity or effort, got {field!r}')
    return _ARRAYS.index(field)


def _read_field(data: bytes, index: int, through: bool = False
                ) -> tuple[int, int, list[str], NDArray[np.float64], int | None, int]:
    """
    Parse a CDR JointState up to its array `index`: (sec, nanosec, names, values, offset, end).

    `offset` is where the values start in `data` (8-aligned after their 4-byte length, after
    the 4-byte encapsulation header), None for a big-endian message or an empty array; `end`
    where the parse stopped: after the array, or with `through` after the message's last
    array (what follows is padding, whose bytes the serializer need not set). ValueError for
    a malformed message.
    """
    try:
        cdr = _CdrReader(data)
        sec, nanosec = cdr.i32(), cdr.u32()
        cdr.string()
        names = cdr.strings()
        for _ in range(index):
            cdr.doubles()
        start = cdr.pos
        values = cdr.doubles()
        for _ in range(len(_ARRAYS) - index - 1 if through else 0):
            cdr.doubles()
    except (struct.error, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f'malformed JointState ({len(data)} bytes): {exc}') from None
    offset = 4 + start + 4 + (-(start + 4) % 8) if cdr.end == '<' and len(values) else None
    return sec, nanosec, names, values, offset, 4 + cdr.pos


def decode_joint_state(data: bytes) -> tuple[float, list[str], dict[str, NDArray[np.float64]]]:
    """Decode CDR ``sensor_msgs/msg/JointState``: (stamp in s, names, {field: values})."""
    cdr = _CdrReader(data)
    sec = cdr.i32()
    nanosec = cdr.u32()
    cdr.string()  # frame_id
    names = cdr.strings()
    arrays = {name: cdr.doubles() for name in _ARRAYS}
    return sec + nanosec * 1e-9, names, arrays


class JointStateTemplate:
    """
    A decoded CDR JointState whose copies but for stamp and values decode without a parse.

    The messages that differ from it only in ``header.stamp`` and the values of `field`:
    :meth:`matches` compares every other byte (encapsulation header, frame_id, names, the
    array's length, the other arrays), so a match decodes exactly as
    :func:`decode_joint_state` would: the template's names and other arrays, the message's
    stamp and values (:meth:`stamp`, :meth:`values`). Little-endian messages with a nonempty
    array only (:meth:`of` returns None otherwise).
    """

    __slots__ = ('names', 'count', '_head', '_layout', '_offset', '_tail_from', '_tail')

    def __init__(self, data: bytes, names: list[str], count: int, offset: int,
                 end: int) -> None:
        self.names, self.count = names, count
        self._head = bytes(data[:_STAMP_OFFSET])
        self._layout = bytes(data[_VALUES_FROM:offset])
        self._offset = offset
        self._tail_from = offset + 8 * count
        self._tail = bytes(data[self._tail_from:end])   # the arrays after, not the padding

    @classmethod
    def of(cls, data: bytes, field: str) -> 'JointStateTemplate | None':
        """Return the template of a message (ValueError if malformed), None if it has none."""
        _, _, names, values, offset, end = _read_field(data, _array_index(field), through=True)
        return None if offset is None else cls(data, names, len(values), offset, end)

    def matches(self, data: bytes) -> bool:
        """Return whether `data` is this message but for its stamp and values."""
        return (data[_VALUES_FROM:self._offset] == self._layout
                and data[self._tail_from:self._tail_from + len(self._tail)] == self._tail
                and data[:_STAMP_OFFSET] == self._head)

    def stamp(self, data: bytes) -> float:
        """Return header.stamp in s (sec + nanosec 1e-9, as decode_joint_state)."""
        sec, nanosec = _STAMP.unpack_from(data, _STAMP_OFFSET)
        return sec + nanosec * 1e-9

    def values(self, data: bytes) -> NDArray[np.float64]:
        """Return the values of the template's field in a matching message."""
        return np.frombuffer(data, dtype='<f8', count=self.count, offset=self._offset)


def decode_string(data: bytes) -> str:
    """Decode CDR ``std_msgs/msg/String``."""
    return _CdrReader(data).string()


class JointStateReader:
    """
    ``header.stamp`` and one array of CDR JointState messages, fast for a repeating layout.

    A loop's messages repeat everything between the stamp and the values (frame_id, names,
    the array's length), so after the first message one bytes comparison finds the values at
    a known offset; a message with another layout is decoded in full (and its layout kept).
    """

    def __init__(self, field: str) -> None:
        self._index = _array_index(field)
        self._layout = b''
        self._offset = 0
        self._count = 0

    def read(self, data: bytes) -> tuple[int, NDArray[np.float64]]:
        """(stamp in ns, the array's values, read-only); ValueError for a malformed message."""
        offset = self._offset
        if offset and data[_VALUES_FROM:offset] == self._layout:
            sec, nanosec = _STAMP.unpack_from(data, _STAMP_OFFSET)
            values = np.frombuffer(data, dtype='<f8', count=self._count, offset=offset)
            return sec * NS_PER_S + nanosec, values
        sec, nanosec, _, values, offset, _ = _read_field(data, self._index)
        if offset is not None:
            self._offset = offset
            self._count = len(values)
            self._layout = bytes(data[_VALUES_FROM:offset])
        return sec * NS_PER_S + nanosec, values


class SerializedJointState:
    """
    A JointState with fixed ``names`` and one array ``field`` (position, velocity or effort).

    ``values`` is a writable float64 view on the field inside the CDR buffer; ``set_stamp``
    writes header.stamp; ``data()`` returns the bytes to publish.
    """

    def __init__(self, names: Sequence[str], field: str) -> None:
        from rclpy.serialization import serialize_message
        from sensor_msgs.msg import JointState

        _array_index(field)   # ValueError for another field
        count = len(names)
        if count == 0:
            raise ValueError('a SerializedJointState needs at least one name')
        # Distinct sentinels locate the stamp and the array in rclpy's own serialization.
        sentinel = np.arange(1, count + 1, dtype='<f8') * np.pi * 1e200
        msg = JointState(name=list(names))
        msg.header.stamp.sec, msg.header.stamp.nanosec = 0x5EC0_5EC0, 0x0ABC_DEF0
        setattr(msg, field, sentinel.tolist())
        buf = bytearray(serialize_message(msg))
        if bytes(buf[:2]) != _CDR_LE:
            raise RuntimeError(f'unexpected CDR encapsulation {bytes(buf[:4]).hex()}')
        if _STAMP.unpack_from(buf, _STAMP_OFFSET) != (0x5EC0_5EC0, 0x0ABC_DEF0):
            raise RuntimeError('header.stamp is not where CDR puts it')
        offset = buf.find(sentinel.tobytes())
        if offset < 0 or buf.find(sentinel.tobytes(), offset + 1) >= 0:
            raise RuntimeError(f'cannot locate JointState.{field} in its serialization')
        # The arrays after `field` are empty: a uint32 count of 0 each, 4-byte aligned (the
        # doubles before them leave that alignment). serialize_message returns a buffer longer
        # than the message (8 more bytes here), which strict readers such as rosbags refuse:
        # keep exactly the CDR length.
        end = offset + 8 * count
        later = _ARRAYS[_ARRAYS.index(field) + 1:]
        if bytes(buf[end:end + 4 * len(later)]) != bytes(4 * len(later)):
            raise RuntimeError(f'unexpected layout after JointState.{field}')
        del buf[end + 4 * len(later):]
        self._buf = buf
        self.values: NDArray[np.float64] = np.frombuffer(buf, dtype='<f8', count=count,
                                                         offset=offset)
        self.values[:] = 0.0
        self.set_stamp(0, 0)

    def set_stamp(self, sec: int, nanosec: int) -> None:
        """Write header.stamp."""
        _STAMP.pack_into(self._buf, _STAMP_OFFSET, sec, nanosec)

    def data(self) -> bytes:
        """Return the CDR bytes to publish (a copy)."""
        return bytes(self._buf)


# ----------------------------------------------------------------------------- design record
# 2: effective_from_ns, one eta (spec['eta'] equals eta), certificate. Records without a version
# (1) are read as well: they say nothing of the stamps they govern, so readers attribute them
# by their log time (see ptstab_ros.run_loader).
RECORD_VERSION = 2
# The MCAP metadata record in which the recorder stores each design record it receives.
DESIGN_METADATA_NAME = 'ptstab_design'
_SPEC_KEYS = ('A', 'B', 'u_max', 'omega')
# Keys the record sets itself; everything else in the JSON is the design's results.
_OWN_KEYS = ('record_version', 'spec', 'eta', 'maneuver_start', 'maneuver_start_ns',
             'effective_from', 'effective_from_ns', 'zero_input', 'certificate')


class DesignRecordError(ValueError):
    """A design record that is not the JSON a ptstab_ros controller publishes."""


@dataclass(frozen=True)
class DesignRecord:
    """
    The design in force from one state stamp on: what the controller publishes on ``design``.

    Attributes
    ----------
    spec : dict
        The design's inputs (``DesignSpec.to_dict()``), with ``spec['eta'] == eta``.
    eta : float
        The feedback factor in force.
    maneuver_start_ns : int
        Stamp (ns) at which the maneuver time t = stamp - start is 0; -1 while the maneuver
        waits for its first state.
    effective_from_ns : int or None
        Stamp of the first state whose input this record governs; -1 for a record that governs
        no input yet (published at configure, before any state); None for a record of version 1,
        which does not say.
    zero_input : bool
        The inputs it governs are u = 0 (~/stop, an inactive node), not the law's.
    certificate : dict or None
        The sampled-data certificate of the design at the rate in use, where there is one.
    results : dict
        The design's results (gamma0, T, T_c, gamma_c, ...), what a reader checks the design
        rebuilt from ``spec`` against.

    """

    spec: Mapping[str, Any]
    eta: float
    maneuver_start_ns: int = -1
    effective_from_ns: int | None = -1
    zero_input: bool = False
    certificate: Mapping[str, Any] | None = None
    results: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def of_design(cls, design: Any, eta: float, maneuver_start_ns: int = -1,
                  effective_from_ns: int = -1, zero_input: bool = False,
                  certificate: Mapping[str, Any] | None = None) -> 'DesignRecord':
        """Return the record of a :class:`~ptstab_ros.core.design.Design` at a given eta."""
        results = design.to_dict()
        spec = dict(results.pop('spec'), eta=float(eta))
        for key in _OWN_KEYS:
            results.pop(key, None)
        return cls(spec, float(eta), int(maneuver_start_ns), int(effective_from_ns),
                   bool(zero_input), certificate, results)

    def replace(self, **changes: Any) -> 'DesignRecord':
        """Return a copy with some fields changed (``eta`` also sets ``spec['eta']``)."""
        values = {k: getattr(self, k) for k in self.__dataclass_fields__}
        values.update(changes)
        if 'eta' in changes:
            values['eta'] = float(changes['eta'])
            values['spec'] = dict(values['spec'], eta=values['eta'])
        return DesignRecord(**values)

    @property
    def maneuver_start(self) -> float:
        """maneuver_start_ns in s (-1.0 while unresolved)."""
        return -1.0 if self.maneuver_start_ns < 0 else self.maneuver_start_ns / NS_PER_S

    def to_dict(self) -> dict[str, Any]:
        """Return the JSON object: results, then the record's own keys (times also in s)."""
        out = dict(self.results)
        out.update(record_version=RECORD_VERSION, spec=dict(self.spec), eta=self.eta,
                   maneuver_start=self.maneuver_start, maneuver_start_ns=self.maneuver_start_ns,
                   effective_from_ns=self.effective_from_ns,
                   effective_from=(-1.0 if self.effective_from_ns is None
                                   or self.effective_from_ns < 0
                                   else self.effective_from_ns / NS_PER_S),
                   zero_input=self.zero_input, certificate=self.certificate)
        return out

    def to_json(self) -> str:
        """Return the text published on ``design``."""
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> 'DesignRecord':
        """Parse a record (version 2 or 1); DesignRecordError names what is missing."""
        if not isinstance(d, Mapping):
            raise DesignRecordError(f'a design record is a JSON object, got {type(d).__name__}')
        spec = d.get('spec')
        if not isinstance(spec, Mapping):
            raise DesignRecordError(
                f"design record has no 'spec' (keys: {sorted(d)}); expected the JSON a "
                "ptstab_ros controller publishes on 'design'")
        missing = [key for key in _SPEC_KEYS if key not in spec]
        if missing:
            raise DesignRecordError(f"design record: 'spec' lacks {missing}")
        try:
            eta = float(d.get('eta', spec.get('eta', 5.0)))
            version = int(d.get('record_version', 1))
            start_ns = _start_ns(d)
            effective = d.get('effective_from_ns') if version >= 2 else None
            effective = None if effective is None else int(effective)
        except (TypeError, ValueError) as exc:
            raise DesignRecordError(f'design record: {exc}') from None
        if not math.isfinite(eta) or eta < 0:
            raise DesignRecordError(f'design record: eta must be finite and >= 0, got {eta}')
        results = {k: v for k, v in d.items() if k not in _OWN_KEYS}
        return cls(dict(spec, eta=eta), eta, start_ns, effective, bool(d.get('zero_input')),
                   d.get('certificate'), results)

    @classmethod
    def from_json(cls, text: str) -> 'DesignRecord':
        """Parse the text of a ``design`` message."""
        try:
            d = json.loads(text)
        except ValueError as exc:
            raise DesignRecordError(f'design record is not JSON: {exc}') from None
        return cls.from_dict(d)


def _start_ns(d: Mapping[str, Any]) -> int:
    exact = d.get('maneuver_start_ns')
    if isinstance(exact, int) and not isinstance(exact, bool) and exact >= 0:
        # Wall-clock stamps (realtime, a robot): seconds as a double resolve only ~0.2 us.
        return exact
    start = float(d.get('maneuver_start', -1.0))
    return round(start * NS_PER_S) if start >= 0 else -1
