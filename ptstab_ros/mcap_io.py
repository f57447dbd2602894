"""MCAP run files: rosbag2-compatible writing of raw CDR messages, offline reading of runs.

A run file holds the CDR bytes of every recorded message exactly as they came off
the wire (profile ``ros2``, schema encoding ``ros2msg``, message encoding ``cdr``,
channel metadata ``offered_qos_profiles`` and ``topic_type_hash``, an MCAP metadata
record ``rosbag2`` with ``ROS_DISTRO`` and ``serialized_metadata``), so rosbag2, Foxglove
and the ``rosbags`` library open it, plus one MCAP metadata record named
``ptstab_design`` per design the controller put in force.

Reading needs neither rclpy nor a ROS environment: the three JointState topics
(``state``, ``input``, ``status``) and ``std_msgs/msg/String`` are decoded here
from CDR into numpy arrays; other topics stay raw bytes and are deserialized with
rclpy only on request (:meth:`RunLog.messages`).
"""

from __future__ import annotations

import importlib.util
import io
import json
import os
import re
import struct
import sys
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml
from numpy.typing import NDArray

from mcap import __version__ as _MCAP_VERSION
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType, Writer

__all__ = [
    "DESIGN_METADATA_NAME",
    "ROSBAG2_METADATA_NAME",
    "DesignRecord",
    "JointSeries",
    "McapRunWriter",
    "RunLog",
    "RunLogError",
    "TruncatedRunWarning",
    "decode_joint_state",
    "decode_string",
    "qos_profiles_yaml",
    "read_run",
    "ros2_schema_text",
]

DESIGN_METADATA_NAME = "ptstab_design"
# rosbag2's own metadata record: its MCAP storage plugin reads ROS_DISTRO from it (and logs an
# error for a record without it); serialized_metadata is the bag's metadata.yaml document.
ROSBAG2_METADATA_NAME = "rosbag2"
ROS_DISTRO = "jazzy"
# The metadata.yaml format of rosbag2 in Jazzy (rosbag2_storage::MetadataIo).
ROSBAG2_METADATA_VERSION = 9
MCAP_MAGIC = b"\x89MCAP0\r\n"

# Which JointState array carries the values of each run topic (see the run interfaces).
JOINT_TOPIC_FIELDS = {"state": "position", "input": "effort", "status": "position"}

_SCHEMA_DELIMITER = "=" * 80 + "\n"
_PRIMITIVE_TYPES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 "
    "string wstring".split()
)
# Field types in a .msg text: the same pattern rosbag2's message definition cache uses.
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_TYPE_NAME = re.compile(r"^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$")


class RunLogError(ValueError):
    """A file is not a readable run log (not MCAP, or no design record)."""


class TruncatedRunWarning(UserWarning):
    """A run file ended before its summary (recorder killed); read up to the last record."""


def _split_type_name(type_name: str) -> tuple[str, str]:
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise ValueError(
            f"message type {type_name!r} is not of the form 'pkg/msg/Type' (or 'pkg/Type')"
        )
    return match.group(1), match.group(2)


def _share_prefixes(package: str) -> list[Path]:
    """Install prefixes that may hold share/<package>: ament index, this Python, the package."""
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    # The PyPI wheels install site-packages/<pkg> next to <prefix>/share/<pkg>.
    spec = importlib.util.find_spec(package)
    if spec is not None and spec.origin:
        origin = Path(spec.origin).resolve()
        prefixes.extend(origin.parents[i] for i in range(2, min(6, len(origin.parents))))
    return prefixes


def _msg_definition(type_name: str) -> str:
    package, name = _split_type_name(type_name)
    tried = []
    for prefix in _share_prefixes(package):
        candidate = prefix / "share" / package / "msg" / f"{name}.msg"
        if candidate.is_file():
            return candidate.read_text(encoding="utf-8")
        tried.append(str(candidate.parent))
    raise LookupError(
        f"no .msg definition for {type_name!r}: {name}.msg not found in any of {tried}"
    )


def _msg_dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for field_type in _MSG_FIELD_TYPE.findall(text):
        if field_type in _PRIMITIVE_TYPES:
            continue
        dep_package, dep_name = _split_type_name(
            field_type if "/" in field_type else f"{package}/{field_type}"
        )
        deps.add(f"{dep_package}/msg/{dep_name}")
    return sorted(deps)


def ros2_schema_text(type_name: str) -> str:
    """Return the ``ros2msg`` schema text of a message type, as rosbag2 stores it in MCAP.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type``, e.g. ``"sensor_msgs/msg/JointState"``.

    Returns
    -------
    str
        The type's .msg file text, then for each dependency (depth first, each
        once, in sorted order per level as rosbag2's ``std::set``) a newline, a
        line of 80 ``=``, a line ``MSG: pkg/msg/Dep`` and the dependency's .msg
        text.

    Notes
    -----
    rosbag2 (``rosbag2_cpp::MessageDefinitionCache::get_full_text``) names a
    dependency as its field type is spelled in the .msg file (``std_msgs/Header``);
    here the full name ``std_msgs/msg/Header`` is written, which is the name of
    the type in ROS 2 and which every reader (rosbags, mcap_ros2, Foxglove)
    accepts equally. Definitions are found under ``<prefix>/share/<pkg>/msg`` for
    the prefixes of ``AMENT_PREFIX_PATH``, ``sys.prefix`` and the location of the
    Python package ``pkg``.

    Examples
    --------
    >>> ros2_schema_text("std_msgs/msg/String").strip().splitlines()[-1]
    'string data'
    """
    package, name = _split_type_name(type_name)
    root = f"{package}/msg/{name}"
    seen = {root}

    def append_recursive(full_name: str) -> str:
        dep_package = full_name.split("/", 1)[0]
        text = _msg_definition(full_name)
        for dep in _msg_dependencies(text, dep_package):
            if dep not in seen:
                seen.add(dep)
                text += "\n" + _SCHEMA_DELIMITER + f"MSG: {dep}\n" + append_recursive(dep)
        return text

    return append_recursive(root)


def _duration_yaml(ns: int, indent: str) -> str:
    return f"\n{indent}  sec: {ns // 1_000_000_000}\n{indent}  nsec: {ns % 1_000_000_000}"


_INFINITE_NS = 9_223_372_036_854_775_807


def qos_profiles_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """Format offered QoS profiles as the YAML list rosbag2 (Jazzy) stores per channel.

    Parameters
    ----------
    profiles : sequence of mappings
        One mapping per publisher with keys ``history`` (``"keep_last"`` ...),
        ``depth`` (int), ``reliability`` (``"reliable"``, ``"best_effort"`` ...),
        ``durability`` (``"volatile"``, ``"transient_local"`` ...), optional
        ``liveliness`` (default ``"automatic"``), ``deadline_ns``,
        ``lifespan_ns``, ``liveliness_lease_duration_ns`` (default infinite) and
        ``avoid_ros_namespace_conventions`` (default False).

    Returns
    -------
    str
        Block-style YAML, keys in rosbag2's order, durations as ``{sec, nsec}``;
        an empty string for no profiles (as rosbag2).
    """
    items = []
    for p in profiles:
        avoid = "true" if p.get("avoid_ros_namespace_conventions", False) else "false"
        items.append(
            f"- history: {p['history']}\n"
            f"  depth: {int(p['depth'])}\n"
            f"  reliability: {p['reliability']}\n"
            f"  durability: {p['durability']}\n"
            f"  deadline:{_duration_yaml(int(p.get('deadline_ns', _INFINITE_NS)), '  ')}\n"
            f"  lifespan:{_duration_yaml(int(p.get('lifespan_ns', _INFINITE_NS)), '  ')}\n"
            f"  liveliness: {p.get('liveliness', 'automatic')}\n"
            "  liveliness_lease_duration:"
            f"{_duration_yaml(int(p.get('liveliness_lease_duration_ns', _INFINITE_NS)), '  ')}\n"
            f"  avoid_ros_namespace_conventions: {avoid}"
        )
    return "\n".join(items)


def _package_version() -> str:
    try:
        from importlib.metadata import version

        return version("ptstab_ros")
    except Exception:  # not installed (source tree): the version is unknown, not an error
        return "unknown"


def _design_metadata(design: Mapping[str, Any], log_time_ns: int | None) -> dict[str, str]:
    """``{"json": ..., <flat scalar keys>}``: MCAP metadata maps str -> str only."""
    record = {"json": json.dumps(design, sort_keys=True, allow_nan=True)}
    for key, value in design.items():
        if key == "json":
            continue
        if isinstance(value, str):
            record[str(key)] = value
        elif isinstance(value, (bool, int, float)) or value is None:
            record[str(key)] = json.dumps(value)
    if log_time_ns is not None:
        record["log_time_ns"] = str(int(log_time_ns))
    return record


class McapRunWriter:
    """Write a run as a rosbag2-compatible MCAP file from raw CDR messages.

    Parameters
    ----------
    path : str or os.PathLike
        Output file, created or truncated. ``OSError`` propagates (unwritable
        path); the caller reports it.
    chunk_size : int
        Chunk size in bytes before a chunk is closed on its own; :meth:`flush`
        closes it earlier.
    compression : mcap.writer.CompressionType
        Per-chunk compression (zstd by default, as readers decode it natively).
    library : str, optional
        Header ``library`` field; default names ptstab_ros and mcap versions.

    Notes
    -----
    Chunked, with message indexes, chunk indexes, statistics and summary
    offsets (a chunked file without message indexes reads as 0 messages in
    ``rosbags``). Only complete chunks reach the file, so a process killed with
    SIGKILL loses what arrived since the last :meth:`flush`;
    :func:`read_run` reads such a file up to its last complete record.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        chunk_size: int = 1024 * 1024,
        compression: CompressionType = CompressionType.ZSTD,
        library: str | None = None,
    ) -> None:
        self.path = Path(path)
        self._stream = open(self.path, "wb")  # noqa: SIM115 - closed in finish()
        self._writer = Writer(
            self._stream,
            chunk_size=chunk_size,
            compression=compression,
            index_types=IndexType.ALL,
            use_chunking=True,
            use_statistics=True,
            use_summary_offsets=True,
        )
        self._channels: dict[str, tuple[int, str]] = {}
        self._channel_metadata: dict[str, dict[str, str]] = {}
        self._first_ns: int | None = None
        self._last_ns: int | None = None
        self._schemas: dict[str, int] = {}
        self._sequence: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()
        self.design_count = 0
        self.finished = False
        try:
            self._writer.start(
                profile="ros2",
                library=library or f"ptstab_ros {_package_version()}; mcap-python {_MCAP_VERSION}",
            )
            # Reach the disk now, so an unwritable target fails at start-up, not later.
            self._writer.flush()
        except BaseException:
            self._stream.close()
            raise

    def add_channel(self, topic: str, type_name: str, qos_profiles_yaml: str = "",
                    type_hash: str = "") -> int:
        """Register ``topic`` with its schema; idempotent for the same type. Returns the id.

        ``type_hash`` is the type description hash the publishers announce (``RIHS01_<hex>``),
        stored as rosbag2 does in channel metadata ``topic_type_hash`` (empty: unknown).
        """
        if topic in self._channels:
            channel_id, known_type = self._channels[topic]
            if known_type != type_name:
                raise ValueError(
                    f"topic {topic!r} is registered with type {known_type!r}, not {type_name!r}"
                )
            return channel_id
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name,
                encoding="ros2msg",
                data=ros2_schema_text(type_name).encode("utf-8"),
            )
        metadata = {"offered_qos_profiles": qos_profiles_yaml, "topic_type_hash": type_hash}
        channel_id = self._writer.register_channel(
            topic=topic,
            message_encoding="cdr",
            schema_id=self._schemas[type_name],
            metadata=metadata,
        )
        self._channel_metadata[topic] = metadata
        self._channels[topic] = (channel_id, type_name)
        return channel_id

    def has_channel(self, topic: str) -> bool:
        """Whether :meth:`add_channel` was called for ``topic``."""
        return topic in self._channels

    def write(
        self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Append the CDR bytes of one message of a registered topic."""
        channel_id, _ = self._channels[topic]
        self._writer.add_message(
            channel_id=channel_id,
            log_time=int(log_time_ns),
            data=bytes(data),
            publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
            sequence=self._sequence[topic],
        )
        self._sequence[topic] += 1
        self.counts[topic] += 1
        if self._first_ns is None or log_time_ns < self._first_ns:
            self._first_ns = int(log_time_ns)
        if self._last_ns is None or log_time_ns > self._last_ns:
            self._last_ns = int(log_time_ns)

    def add_design(self, design: Mapping[str, Any], log_time_ns: int | None = None) -> None:
        """Write a ``ptstab_design`` metadata record: ``json`` plus the flat scalar keys.

        The open chunk is closed first, so in file order the record follows the
        messages that arrived before it, and it is on disk at once.
        """
        self._writer.flush()
        self._writer.add_metadata(DESIGN_METADATA_NAME, _design_metadata(design, log_time_ns))
        self._stream.flush()
        self.design_count += 1

    def flush(self) -> None:
        """Close the open chunk and push everything to the OS (no fsync: survives SIGKILL)."""
        self._writer.flush()

    def bag_metadata(self) -> dict[str, Any]:
        """The run as rosbag2's metadata.yaml describes a bag of this one file (version 9)."""
        start = self._first_ns or 0
        duration = (self._last_ns or 0) - start
        topics = [{"topic_metadata": {"name": topic, "type": type_name,
                                      "serialization_format": "cdr",
                                      "offered_qos_profiles":
                                          self._channel_metadata[topic]["offered_qos_profiles"],
                                      "type_description_hash":
                                          self._channel_metadata[topic]["topic_type_hash"]},
                   "message_count": self.counts[topic]}
                  for topic, (_, type_name) in self._channels.items()]
        total = sum(self.counts.values())
        return {"rosbag2_bagfile_information": {
            "version": ROSBAG2_METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.path.name],
            "files": [{"path": self.path.name,
                       "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration},
                       "message_count": total}],
            "custom_data": None,
            "ros_distro": ROS_DISTRO,
        }}

    def finish(self) -> int:
        """Write the rosbag2 metadata record and the summary, close the file; idempotent.

        Returns the file size.
        """
        if not self.finished:
            self.finished = True
            try:
                self._writer.add_metadata(ROSBAG2_METADATA_NAME, {
                    "ROS_DISTRO": ROS_DISTRO,
                    "serialized_metadata": yaml.safe_dump(self.bag_metadata(), sort_keys=False),
                })
                self._writer.finish()
            finally:
                self._stream.close()
        return self.path.stat().st_size

    def abort(self) -> None:
        """Close the file without a summary (after a write error); never raises."""
        self.finished = True
        try:
            self._stream.close()
        except OSError:
            pass


# --------------------------------------------------------------------------- CDR decoding


class _CdrReader:
    """Just enough XCDR1 (what rmw_fastrtps writes) for the run's message types."""

    __slots__ = ("buf", "pos", "end")

    def __init__(self, data: bytes) -> None:
        if len(data) < 4:
            raise ValueError(f"CDR message of {len(data)} bytes is shorter than its header")
        # Byte 1 of the encapsulation header: 0 = big endian, 1 = little endian.
        self.end = "<" if data[1] & 1 else ">"
        self.buf = memoryview(data)[4:]
        self.pos = 0

    def _align(self, size: int) -> None:
        self.pos += -self.pos % size

    def u32(self) -> int:
        self._align(4)
        (value,) = struct.unpack_from(self.end + "I", self.buf, self.pos)
        self.pos += 4
        return value

    def i32(self) -> int:
        self._align(4)
        (value,) = struct.unpack_from(self.end + "i", self.buf, self.pos)
        self.pos += 4
        return value

    def string(self) -> str:
        length = self.u32()  # includes the terminating NUL
        text = bytes(self.buf[self.pos : self.pos + max(length - 1, 0)]).decode("utf-8")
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


def decode_joint_state(data: bytes) -> tuple[float, list[str], dict[str, NDArray[np.float64]]]:
    """Decode CDR ``sensor_msgs/msg/JointState``: (stamp in s, names, {field: values})."""
    cdr = _CdrReader(data)
    sec = cdr.i32()
    nanosec = cdr.u32()
    cdr.string()  # frame_id
    names = cdr.strings()
    arrays = {name: cdr.doubles() for name in ("position", "velocity", "effort")}
    return sec + nanosec * 1e-9, names, arrays


def decode_string(data: bytes) -> str:
    """Decode CDR ``std_msgs/msg/String``."""
    return _CdrReader(data).string()


# --------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class JointSeries:
    """Samples of one JointState topic of a run.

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
            raise KeyError(f"no column {name!r}; columns are {list(self.names)}") from None


def _joint_series(records: list[tuple[int, bytes]], value_field: str) -> JointSeries:
    names: list[str] = []
    index: dict[str, int] = {}
    rows = []
    stamps = np.empty(len(records))
    for k, (_, data) in enumerate(records):
        stamp, msg_names, arrays = decode_joint_state(data)
        stamps[k] = stamp
        values = arrays[value_field]
        for name in msg_names:
            if name not in index:
                index[name] = len(names)
                names.append(name)
        rows.append(([index[n] for n in msg_names[: len(values)]], values[: len(msg_names)]))
    table = np.full((len(records), len(names)), np.nan)
    for k, (cols, values) in enumerate(rows):
        table[k, cols] = values
    log_time = np.array([log for log, _ in records], dtype=np.int64)
    return JointSeries(stamps, log_time, tuple(names), table)


@dataclass(frozen=True)
class DesignRecord:
    """One ``ptstab_design`` metadata record: the parsed design and its recording time."""

    design: dict[str, Any]
    log_time_ns: int | None
    metadata: dict[str, str]


@dataclass
class RunLog:
    """Contents of a run file, in file (= receive) order.

    Attributes
    ----------
    path : Path
    profile, library : str
        From the MCAP header.
    types : dict
        Topic -> message type name.
    raw : dict
        Topic -> list of (log_time_ns, CDR bytes).
    designs : list of DesignRecord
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
    designs: list[DesignRecord]
    truncated: bool = False
    warning: str = ""
    _series: dict[str, JointSeries] = field(default_factory=dict, repr=False)

    @property
    def design(self) -> dict[str, Any]:
        """The last design in force."""
        return self.designs[-1].design

    def counts(self) -> dict[str, int]:
        """Messages per topic."""
        return {topic: len(records) for topic, records in self.raw.items()}

    def topic(self, name: str) -> str:
        """Full recorded topic name for ``name``: exact, or a unique one ending in ``/name``."""
        if name in self.raw:
            return name
        matches = [t for t in self.raw if t.rsplit("/", 1)[-1] == name.lstrip("/")]
        if len(matches) != 1:
            raise KeyError(
                f"{self.path}: no unique topic {name!r} "
                f"({'several: ' + str(matches) if matches else 'none'}); "
                f"topics are {sorted(self.raw)}"
            )
        return matches[0]

    def joint_series(self, name: str, value_field: str | None = None) -> JointSeries:
        """Decoded JointState topic; ``value_field`` defaults per run topic (state: position)."""
        topic = self.topic(name)
        if self.types[topic] != "sensor_msgs/msg/JointState":
            raise RunLogError(
                f"{self.path}: topic {topic!r} has type {self.types[topic]!r}, "
                "expected sensor_msgs/msg/JointState"
            )
        value_field = value_field or JOINT_TOPIC_FIELDS.get(topic.rsplit("/", 1)[-1], "position")
        key = f"{topic}:{value_field}"
        if key not in self._series:
            self._series[key] = _joint_series(self.raw[topic], value_field)
        return self._series[key]

    @property
    def state(self) -> JointSeries:
        """``state``: t = sample times, values = x (position)."""
        return self.joint_series("state")

    @property
    def input(self) -> JointSeries:
        """``input``: t = stamp of the state answered, values = u (effort)."""
        return self.joint_series("input")

    @property
    def status(self) -> JointSeries:
        """``status``: columns t, gamma_bar, V, saturated, U1..Um."""
        return self.joint_series("status")

    def messages(self, name: str) -> list[tuple[int, Any]]:
        """(log_time_ns, message) with rclpy deserialization (imports rclpy lazily)."""
        import importlib

        from rclpy.serialization import deserialize_message

        topic = self.topic(name)
        package, type_name = _split_type_name(self.types[topic])
        msg_type = getattr(importlib.import_module(f"{package}.msg"), type_name)
        return [(log, deserialize_message(data, msg_type)) for log, data in self.raw[topic]]


def _complete_prefix(data: bytes) -> tuple[int, bool]:
    """End offset of the last complete top-level record, and whether the footer was reached."""
    pos = len(MCAP_MAGIC)
    size = len(data)
    footer_opcode = 0x02
    while pos + 9 <= size:
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        end = pos + 9 + length
        if end > size:
            break
        pos = end
        if opcode == footer_opcode:
            return pos, data[pos : pos + len(MCAP_MAGIC)] == MCAP_MAGIC
    return pos, False


def read_run(path: str | os.PathLike[str], *, require_design: bool = True) -> RunLog:
    """Read a run file written by the recorder (or any ros2 MCAP file).

    Parameters
    ----------
    path : str or os.PathLike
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
        raise RunLogError(f"{path}: cannot read run file: {exc.strerror or exc}") from exc
    if not data.startswith(MCAP_MAGIC):
        raise RunLogError(
            f"{path}: not an MCAP file (starts with {data[:8]!r}, expected the MCAP magic "
            f"{MCAP_MAGIC!r}); expected a run file written by the ptstab recorder"
        )
    good_end, complete = _complete_prefix(data)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    types: dict[str, str] = {}
    raw: dict[str, list[tuple[int, bytes]]] = {}
    designs: list[DesignRecord] = []
    header = Header(profile="", library="")
    reader = StreamReader(io.BytesIO(data[len(MCAP_MAGIC) : good_end]), skip_magic=True)
    try:
        for record in reader.records:
            if isinstance(record, Header):
                header = record
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
                schema = schemas.get(record.schema_id)
                types[record.topic] = schema.name if schema else ""
                raw.setdefault(record.topic, [])
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise RunLogError(
                        f"{path}: message on channel {record.channel_id} before its channel record"
                    )
                raw[channel.topic].append((record.log_time, record.data))
            elif isinstance(record, Metadata) and record.name == DESIGN_METADATA_NAME:
                designs.append(_design_record(path, record))
            elif isinstance(record, Footer):
                break
    except EndOfFile:
        pass  # end of the complete prefix of a truncated file
    except (McapError, struct.error, ValueError) as exc:
        if isinstance(exc, RunLogError):
            raise
        raise RunLogError(f"{path}: corrupt MCAP record: {exc}") from exc

    warning = ""
    if not complete:
        n_messages = sum(len(v) for v in raw.values())
        last = max((r[-1][0] for r in raw.values() if r), default=None)
        warning = (
            f"{path}: file is incomplete (no summary/footer; recorder killed?): read "
            f"{n_messages} messages from the first {good_end} of {len(data)} bytes, up to the "
            "last complete record"
            + ("" if last is None else f" (last log time {last * 1e-9:.3f} s)")
        )
        warnings.warn(warning, TruncatedRunWarning, stacklevel=2)
    if require_design and not designs:
        raise RunLogError(
            f"{path}: no {DESIGN_METADATA_NAME!r} metadata record; expected at least one design "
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


def _design_record(path: Path, record: Metadata) -> DesignRecord:
    try:
        design = json.loads(record.metadata["json"])
    except (KeyError, json.JSONDecodeError) as exc:
        raise RunLogError(
            f"{path}: {DESIGN_METADATA_NAME!r} metadata record without valid 'json' entry: {exc}"
        ) from exc
    log_time = record.metadata.get("log_time_ns")
    return DesignRecord(
        design=design,
        log_time_ns=int(log_time) if log_time is not None else None,
        metadata=dict(record.metadata),
    )

