"""The run topics on the wire: their writers' QoS, and prebuilt serialized JointState messages
for the lockstep hot path.

``publisher.publish(msg)`` converts the Python message to its C struct and serializes it at every
call (7 us for a JointState with five names on this machine); ``publish(bytes)`` hands CDR bytes
to the middleware directly (1.2 us). The loop's messages have fixed names and one float array of
fixed length, so they are serialized once by rclpy itself; each step then writes the stamp and
the values into that buffer and publishes a copy. Subscribers receive exactly the bytes rclpy
would have produced for the same message (tested against ``deserialize_message``).
"""

from __future__ import annotations

import struct
from typing import Sequence

import numpy as np
from numpy.typing import NDArray
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

__all__ = ["PUB_QOS", "PUB_QOS_DEPTH", "SerializedJointState"]

# QoS of every writer of the run's topics (state and /clock of the plant, input and status of
# the controller). They keep 1000 samples for their readers: a reliable keep-last writer drops
# the oldest unacknowledged sample when its history is full, so a recorder that stalled 100 ms
# writing a chunk (measured: 19 states lost at 1 kHz with depth 10) loses nothing up to 1 s at
# 1 kHz. Transient local: a reader that matches late (the recorder discovering a participant
# after the loop has started, 0.7 s once in the demo) and asks for it gets those 1000 samples;
# volatile readers (the controller, the plant) get none of the past and are compatible.
PUB_QOS_DEPTH = 1000
PUB_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                     depth=PUB_QOS_DEPTH, durability=DurabilityPolicy.TRANSIENT_LOCAL)

_CDR_LE = b"\x00\x01"     # encapsulation header: plain CDR, little endian
_STAMP = struct.Struct("<iI")   # builtin_interfaces/Time: int32 sec, uint32 nanosec
_ARRAYS = ("position", "velocity", "effort")   # in message order
_STAMP_OFFSET = 4         # header.stamp is the first field, right after the 4-byte header


class SerializedJointState:
    """A JointState with fixed ``names`` and one array ``field`` (position, velocity or effort).

    ``values`` is a writable float64 view on the field inside the CDR buffer; ``set_stamp``
    writes header.stamp; ``data()`` returns the bytes to publish.
    """

    def __init__(self, names: Sequence[str], field: str) -> None:
        if field not in _ARRAYS:
            raise ValueError(f"field must be position, velocity or effort, got {field!r}")
        count = len(names)
        if count == 0:
            raise ValueError("a SerializedJointState needs at least one name")
        # Distinct sentinels locate the stamp and the array in rclpy's own serialization.
        sentinel = np.arange(1, count + 1, dtype="<f8") * np.pi * 1e200
        msg = JointState(name=list(names))
        msg.header.stamp.sec, msg.header.stamp.nanosec = 0x5EC0_5EC0, 0x0ABC_DEF0
        setattr(msg, field, sentinel.tolist())
        buf = bytearray(serialize_message(msg))
        if bytes(buf[:2]) != _CDR_LE:
            raise RuntimeError(f"unexpected CDR encapsulation {bytes(buf[:4]).hex()}")
        if _STAMP.unpack_from(buf, _STAMP_OFFSET) != (0x5EC0_5EC0, 0x0ABC_DEF0):
            raise RuntimeError("header.stamp is not where CDR puts it")
        offset = buf.find(sentinel.tobytes())
        if offset < 0 or buf.find(sentinel.tobytes(), offset + 1) >= 0:
            raise RuntimeError(f"cannot locate JointState.{field} in its serialization")
        # The arrays after `field` are empty: a uint32 count of 0 each, 4-byte aligned (the
        # doubles before them leave that alignment). serialize_message returns a buffer longer
        # than the message (8 more bytes here), which strict readers such as rosbags refuse:
        # keep exactly the CDR length.
        end = offset + 8 * count
        later = _ARRAYS[_ARRAYS.index(field) + 1:]
        if bytes(buf[end:end + 4 * len(later)]) != bytes(4 * len(later)):
            raise RuntimeError(f"unexpected layout after JointState.{field}")
        del buf[end + 4 * len(later):]
        self._buf = buf
        self.values: NDArray[np.float64] = np.frombuffer(buf, dtype="<f8", count=count,
                                                         offset=offset)
        self.values[:] = 0.0
        self.set_stamp(0, 0)

    def set_stamp(self, sec: int, nanosec: int) -> None:
        _STAMP.pack_into(self._buf, _STAMP_OFFSET, sec, nanosec)

    def data(self) -> bytes:
        return bytes(self._buf)
