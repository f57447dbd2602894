# SPDX-License-Identifier: Apache-2.0
"""
MCAP run files, reading: a run offline, without rclpy or a ROS environment.

One sequential pass over a file written by :class:`~ptstab_ros.mcap_writer.McapRunWriter` (or
any ros2 MCAP file): the three JointState topics (``state``, ``input``, ``status``) are decoded
from CDR into numpy arrays (:mod:`ptstab_ros.protocol`); other topics stay raw bytes and are
deserialized with rclpy only on request (:meth:`RunLog.messages`). A file cut short by SIGKILL
is read up to its last complete record, with a warning. Validation against the design records
is :mod:`ptstab_ros.run_loader`'s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import io
import json
import os
from pathlib import Path
import struct
from typing import Any, Callable
import warnings

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
import numpy as np
from numpy.typing import NDArray

from .mcap_writer import split_type_name
from .protocol import (decode_joint_state, DESIGN_METADATA_NAME, JOINT_TOPIC_FIELDS,
                       JointStateTemplate)

__all__ = [
    'JointSeries',
    'LoggedDesign',
    'RunLog',
    'RunLogError',
    'TruncatedRunWarning',
    'read_run',
]

MCAP_MAGIC = b'\x89MCAP0\r\n'


class RunLogError(ValueError):
    """A file is not a readable run log (not MCAP, or no design record)."""


class TruncatedRunWarning(UserWarning):
    """A run file ended before its summary (recorder killed); read up to the last record."""


@dataclass(frozen=True)
class JointSeries:
    """
    Samples of one JointState topic of a run.

    Attributes
    ----------
    t : ndarray, shape (N,)
        ``header.stamp`` of each message in seconds.
    log_time : ndarray of int64, shape (N,)
        Receive time in ns.
    names : tuple of str
        Column names (``x1..xn``, ``u1..um``, ``t, gamma_bar, ...``), first-seen order.
    values : ndarray, shape (N, len(names))
        The topic's value array (position or effort); NaN where a message lacked a name.

    """

    t: NDArray[np.float64]
    log_time: NDArray[np.int64]
    names: tuple[str, ...]
    values: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.t)

    def column(self, name: str) -> NDArray[np.float64]:
        """Values of one named column."""
        try:
            return self.values[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f'no column {name!r}; columns are {list(self.names)}') from None


def _joint_series(records: list[tuple[int, bytes]], value_field: str) -> JointSeries:
    names: list[str] = []
    index: dict[str, int] = {}
    rows = []
    stamps = np.empty(len(records))
    template, cols = None, []
    for k, (_, data) in enumerate(records):
        # A loop's messages differ only in stamp and values: decoded from the last full
        # decode's template (the same result, JointStateTemplate.matches).
        if template is not None and template.matches(data):
            stamps[k] = template.stamp(data)
            rows.append((cols, template.values(data)[:len(template.names)]))
            continue
        stamp, msg_names, arrays = decode_joint_state(data)
        stamps[k] = stamp
        values = arrays[value_field]
        for name in msg_names:
            if name not in index:
                index[name] = len(names)
                names.append(name)
        rows.append(([index[n] for n in msg_names[: len(values)]], values[: len(msg_names)]))
        template, cols = JointStateTemplate.of(data, value_field), rows[-1][0]
    table = np.full((len(records), len(names)), np.nan)
    for k, (cols, values) in enumerate(rows):
        table[k, cols] = values
    log_time = np.array([log for log, _ in records], dtype=np.int64)
    return JointSeries(stamps, log_time, tuple(names), table)


@dataclass(frozen=True)
class LoggedDesign:
    """One ``ptstab_design`` metadata record: the parsed design and its recording time."""

    design: dict[str, Any]
    log_time_ns: int | None
    metadata: dict[str, str]


@dataclass
class RunLog:
    """
    Contents of a run file, in file (= receive) order.

    Attributes
    ----------
    path : Path
    profile, library : str
        From the MCAP header.
    types : dict
        Topic -> message type name.
    raw : dict
        Topic -> list of (log_time_ns, CDR bytes).
    designs : list of LoggedDesign
        Design records in the order written.
    truncated : bool
        The file had no complete summary (recorder killed); it was read up to
        its last complete record.
    warning : str
        Why the file counts as truncated and what was read; empty otherwise.

    """

    path: Path
    profile: str
    library: str
    types: dict[str, str]
    raw: dict[str, list[tuple[int, bytes]]]
    designs: list[LoggedDesign]
    truncated: bool = False
    warning: str = ''
    _series: dict[str, JointSeries] = field(default_factory=dict, repr=False)

    @property
    def design(self) -> dict[str, Any]:
        """Return the last design in force."""
        return self.designs[-1].design

    def counts(self) -> dict[str, int]:
        """Messages per topic."""
        return {topic: len(records) for topic, records in self.raw.items()}

    def topic(self, name: str) -> str:
        """Full recorded topic name for ``name``: exact, or a unique one ending in ``/name``."""
        if name in self.raw:
            return name
        matches = [t for t in self.raw if t.rsplit('/', 1)[-1] == name.lstrip('/')]
        if len(matches) != 1:
            raise KeyError(
                f'{self.path}: no unique topic {name!r} '
                f"({'several: ' + str(matches) if matches else 'none'}); "
                f'topics are {sorted(self.raw)}'
            )
        return matches[0]

    def joint_series(self, name: str, value_field: str | None = None) -> JointSeries:
        """
        Decode a JointState topic.

        ``value_field`` defaults per run topic (state: position).
        """
        topic = self.topic(name)
        if self.types[topic] != 'sensor_msgs/msg/JointState':
            raise RunLogError(
                f'{self.path}: topic {topic!r} has type {self.types[topic]!r}, '
                'expected sensor_msgs/msg/JointState'
            )
        value_field = value_field or JOINT_TOPIC_FIELDS.get(topic.rsplit('/', 1)[-1], 'position')
        key = f'{topic}:{value_field}'
        if key not in self._series:
            self._series[key] = _joint_series(self.raw[topic], value_field)
        return self._series[key]

    @property
    def state(self) -> JointSeries:
        """``state``: t = sample times, values = x (position)."""
        return self.joint_series('state')

    @property
    def input(self) -> JointSeries:  # noqa: A003  (public API: the run's input topic)
        """``input``: t = stamp of the state answered, values = u (effort)."""
        return self.joint_series('input')

    @property
    def status(self) -> JointSeries:
        """``status``: columns t, gamma_bar, V, saturated, U1..Um."""
        return self.joint_series('status')

    def messages(self, name: str) -> list[tuple[int, Any]]:
        """(log_time_ns, message) with rclpy deserialization (imports rclpy lazily)."""
        import importlib

        from rclpy.serialization import deserialize_message

        topic = self.topic(name)
        package, type_name = split_type_name(self.types[topic])
        msg_type = getattr(importlib.import_module(f'{package}.msg'), type_name)
        return [(log, deserialize_message(data, msg_type)) for log, data in self.raw[topic]]


def _complete_prefix(data: bytes) -> tuple[int, bool]:
    """End offset of the last complete top-level record, and whether the footer was reached."""
    pos = len(MCAP_MAGIC)
    size = len(data)
    footer_opcode = 0x02
    while pos + 9 <= size:
        opcode = data[pos]
        (length,) = struct.unpack_from('<Q', data, pos + 1)
        end = pos + 9 + length
        if end > size:
            break
        pos = end
        if opcode == footer_opcode:
            return pos, data[pos:pos + len(MCAP_MAGIC)] == MCAP_MAGIC
    return pos, False


def read_run(path: str | os.PathLike[str], *, require_design: bool = True) -> RunLog:
    """
    Read a run file written by the recorder (or any ros2 MCAP file).

    Parameters
    ----------
    path : str or os.PathLike
        The run file.
    require_design : bool
        Raise if the file has no ``ptstab_design`` metadata record.

    Returns
    -------
    RunLog

    Raises
    ------
    RunLogError
        The file cannot be opened, is not MCAP, has a corrupt record, or has no
        design record.

    Warns
    -----
    TruncatedRunWarning
        The file ends before its footer (recorder killed): everything up to
        the last complete record is returned, ``truncated`` is set.

    Notes
    -----
    One sequential pass over the records in file order, as
    ``NonSeekingReader(log_time_order=False)`` does, which serves a complete and
    a truncated file alike; a truncated file is first cut back to its last
    complete top-level record, so no partial record is ever parsed.

    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RunLogError(f'{path}: cannot read run file: {exc.strerror or exc}') from exc
    if not data.startswith(MCAP_MAGIC):
        raise RunLogError(
            f'{path}: not an MCAP file (starts with {data[:8]!r}, expected the MCAP magic '
            f'{MCAP_MAGIC!r}); expected a run file written by the ptstab recorder'
        )
    good_end, complete = _complete_prefix(data)
    schemas: dict[int, Schema] = {}
    types: dict[str, str] = {}
    raw: dict[str, list[tuple[int, bytes]]] = {}
    designs: list[LoggedDesign] = []
    header = Header(profile='', library='')
    # Chunks come whole (emit_chunks) and their messages are parsed here, a few struct calls
    # each: the reader's record objects cost most of the time of a long run's file.
    reader = StreamReader(io.BytesIO(data[len(MCAP_MAGIC):good_end]), skip_magic=True,
                          emit_chunks=True)
    messages: dict[int, list[tuple[int, bytes]]] = {}   # by channel id: raw[topic]

    def message_list(channel_id: int) -> list[tuple[int, bytes]]:
        found = messages.get(channel_id)
        if found is None:
            raise RunLogError(f'{path}: message on channel {channel_id} before its channel record')
        return found

    def take(record: Schema | Channel) -> None:
        """Register a schema or channel record (in a chunk or not)."""
        if isinstance(record, Schema):
            schemas[record.id] = record
            return
        schema = schemas.get(record.schema_id)
        types[record.topic] = schema.name if schema else ''
        messages[record.id] = raw.setdefault(record.topic, [])

    try:
        for record in reader.records:
            if isinstance(record, Chunk):
                _chunk_records(path, record, message_list, take)
            elif isinstance(record, Header):
                header = record
            elif isinstance(record, (Schema, Channel)):
                take(record)
            elif isinstance(record, Message):
                message_list(record.channel_id).append((record.log_time, record.data))
            elif isinstance(record, Metadata) and record.name == DESIGN_METADATA_NAME:
                designs.append(_design_record(path, record))
            elif isinstance(record, Footer):
                break
    except EndOfFile:
        pass  # end of the complete prefix of a truncated file
    except (McapError, struct.error, ValueError) as exc:
        if isinstance(exc, RunLogError):
            raise
        raise RunLogError(f'{path}: corrupt MCAP record: {exc}') from exc

    warning = ''
    if not complete:
        n_messages = sum(len(v) for v in raw.values())
        last = max((r[-1][0] for r in raw.values() if r), default=None)
        warning = (
            f'{path}: file is incomplete (no summary/footer; recorder killed?): read '
            f'{n_messages} messages from the first {good_end} of {len(data)} bytes, up to the '
            'last complete record'
            + ('' if last is None else f' (last log time {last * 1e-9:.3f} s)')
        )
        warnings.warn(warning, TruncatedRunWarning, stacklevel=2)
    if require_design and not designs:
        raise RunLogError(
            f'{path}: no {DESIGN_METADATA_NAME!r} metadata record; expected at least one design '
            "record, written by the recorder when the controller publishes on its 'design' topic"
        )
    return RunLog(
        path=path,
        profile=header.profile,
        library=header.library,
        types=types,
        raw=raw,
        designs=designs,
        truncated=not complete,
        warning=warning,
    )


def _chunk_content(path: Path, chunk: Chunk) -> bytes:
    """Return the records of a chunk, decompressed as mcap's reader does (no CRC check)."""
    if chunk.compression == 'zstd':
        import zstandard
        return zstandard.decompress(chunk.data, chunk.uncompressed_size)
    if chunk.compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(chunk.data)
    if chunk.compression == '':
        return chunk.data
    raise RunLogError(f'{path}: chunk compression {chunk.compression!r} is not supported'
                      " (expected 'zstd', 'lz4' or none)")


def _chunk_records(path: Path, chunk: Chunk,
                   message_list: Callable[[int], list[tuple[int, bytes]]],
                   take: Callable[[Schema | Channel], None]) -> None:
    """
    Append the chunk's messages to their channels' lists; its schemas and channels go to take.

    A message record is opcode (1 byte), length (8), channel id (2), sequence (4), log time (8),
    publish time (8) and the data (MCAP specification, little endian); other record kinds in a
    chunk are skipped, as mcap's reader skips them.
    """
    content = _chunk_content(path, chunk)
    size = len(content)
    unpack = struct.unpack_from
    pos = 0
    while pos < size:
        if pos + 9 > size:
            raise RunLogError(f'{path}: corrupt MCAP record: a chunk ends inside a record header')
        opcode = content[pos]
        (length,) = unpack('<Q', content, pos + 1)
        start = pos + 9
        end = start + length
        if end > size:
            raise RunLogError(f'{path}: corrupt MCAP record: a chunk record runs past its chunk'
                              f' ({length} bytes at offset {pos} of {size})')
        if opcode == Opcode.MESSAGE:
            if length < 22:
                raise RunLogError(f'{path}: corrupt MCAP record: a message of {length} bytes')
            channel_id, _, log_time, _ = unpack('<HIQQ', content, start)
            message_list(channel_id).append((log_time, content[start + 22:end]))
        elif opcode == Opcode.SCHEMA:
            take(Schema.read(ReadDataStream(io.BytesIO(content[start:end]))))
        elif opcode == Opcode.CHANNEL:
            take(Channel.read(ReadDataStream(io.BytesIO(content[start:end]))))
        pos = end


def _design_record(path: Path, record: Metadata) -> LoggedDesign:
    try:
        design = json.loads(record.metadata['json'])
    except (KeyError, json.JSONDecodeError) as exc:
        raise RunLogError(
            f"{path}: {DESIGN_METADATA_NAME!r} metadata record without valid 'json' entry: {exc}"
        ) from exc
    log_time = record.metadata.get('log_time_ns')
    return LoggedDesign(
        design=design,
        log_time_ns=int(log_time) if log_time is not None else None,
        metadata=dict(record.metadata),
    )
