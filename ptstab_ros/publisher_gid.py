# SPDX-License-Identifier: Apache-2.0
"""
Take a serialized message with its publisher's GID (rcl's message info, through ctypes).

rclpy 7.1's ``take_message`` returns the message info as a dict of source_timestamp,
received_timestamp, publication_sequence_number and reception_sequence_number: rmw's
``publisher_gid`` is dropped. The one-writer check (ptstab_ros.one_writer) needs it, so
:class:`GidTaker` calls ``rcl_take_serialized_message`` of the librcl that rclpy has loaded,
with rmw's ``rmw_message_info_t`` (Jazzy layout: RMW_GID_STORAGE_SIZE 16). The GID is the
one ``get_publishers_info_by_topic`` reports as ``endpoint_gid``.

:func:`taker` returns None where that is not possible (another platform, another ABI):
the caller then takes through rclpy and knows no GID.
"""
from __future__ import annotations

import ctypes
from typing import Any
import weakref

__all__ = ['GidTaker', 'taker']

GID_SIZE = 16            # RMW_GID_STORAGE_SIZE, Jazzy
_TAKE_FAILED = 401       # RCL_RET_SUBSCRIPTION_TAKE_FAILED: nothing to take
_INITIAL_CAPACITY = 256


class _Allocator(ctypes.Structure):
    _fields_ = [('allocate', ctypes.c_void_p), ('deallocate', ctypes.c_void_p),
                ('reallocate', ctypes.c_void_p), ('zero_allocate', ctypes.c_void_p),
                ('state', ctypes.c_void_p)]


class _SerializedMessage(ctypes.Structure):   # rcutils_uint8_array_t
    _fields_ = [('buffer', ctypes.POINTER(ctypes.c_uint8)), ('buffer_length', ctypes.c_size_t),
                ('buffer_capacity', ctypes.c_size_t), ('allocator', _Allocator)]


class _Gid(ctypes.Structure):
    _fields_ = [('implementation_identifier', ctypes.c_char_p),
                ('data', ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):
    _fields_ = [('source_timestamp', ctypes.c_int64), ('received_timestamp', ctypes.c_int64),
                ('publication_sequence_number', ctypes.c_uint64),
                ('reception_sequence_number', ctypes.c_uint64),
                ('publisher_gid', _Gid), ('from_intra_process', ctypes.c_bool)]


_LIBS: Any = None


def _libs() -> Any:
    """Return (librcl, librcutils), loaded once (the copies rclpy has loaded already)."""
    global _LIBS
    if _LIBS is None:
        rcl = ctypes.CDLL('librcl.so')
        rcutils = ctypes.CDLL('librcutils.so')
        rcl.rcl_take_serialized_message.argtypes = [
            ctypes.c_void_p, ctypes.POINTER(_SerializedMessage), ctypes.POINTER(_MessageInfo),
            ctypes.c_void_p]
        rcl.rcl_take_serialized_message.restype = ctypes.c_int
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        rcutils.rcutils_uint8_array_init.argtypes = [
            ctypes.POINTER(_SerializedMessage), ctypes.c_size_t, ctypes.POINTER(_Allocator)]
        rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_SerializedMessage)]
        rcutils.rcutils_reset_error.argtypes = []
        _LIBS = (rcl, rcutils)
    return _LIBS


def _fini(rcutils: Any, message: _SerializedMessage) -> None:
    rcutils.rcutils_uint8_array_fini(ctypes.byref(message))


class GidTaker:
    """
    Take the next message of a subscription as (CDR bytes, publisher GID), or None.

    The caller keeps the subscription's handle valid while it takes (the Dispatcher holds
    the handles of the node it waits on).
    """

    def __init__(self, subscription: Any) -> None:
        self._rcl, rcutils = _libs()
        self._rcutils = rcutils
        self._pointer = subscription.handle.pointer
        self._message = _SerializedMessage()
        allocator = rcutils.rcutils_get_default_allocator()
        if rcutils.rcutils_uint8_array_init(ctypes.byref(self._message), _INITIAL_CAPACITY,
                                            ctypes.byref(allocator)):
            raise MemoryError('rcutils_uint8_array_init failed')
        weakref.finalize(self, _fini, rcutils, self._message)
        self._info = _MessageInfo()
        self._args = (self._pointer, ctypes.byref(self._message), ctypes.byref(self._info), None)

    def take(self) -> tuple[bytes, bytes] | None:
        ret = self._rcl.rcl_take_serialized_message(*self._args)
        if ret:
            if ret != _TAKE_FAILED:
                self._rcutils.rcutils_reset_error()
            return None
        message = self._message
        return (ctypes.string_at(message.buffer, message.buffer_length),
                bytes(self._info.publisher_gid.data))


def taker(subscription: Any) -> GidTaker | None:
    """Return a GidTaker for a raw subscription, or None where rcl cannot be reached."""
    try:
        return GidTaker(subscription)
    except (OSError, AttributeError, MemoryError):
        return None
