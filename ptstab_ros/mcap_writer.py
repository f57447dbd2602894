# SPDX-License-Identifier: Apache-2.0
"""
MCAP run files, writing: rosbag2-compatible files of raw CDR messages.

A run file holds the CDR bytes of every recorded message exactly as they came off the wire
(profile ``ros2``, schema encoding ``ros2msg``, message encoding ``cdr``, channel metadata
``offered_qos_profiles`` and ``topic_type_hash``, an MCAP metadata record ``rosbag2`` with
``ROS_DISTRO`` and ``serialized_metadata``), so rosbag2, Foxglove and the ``rosbags`` library
open it, plus one MCAP metadata record named ``ptstab_design`` per design record the
controller published. :mod:`ptstab_ros.mcap_reader` reads such files back.
"""

from __future__ import annotations

from collections import Counter
import importlib.util
import json
import os
from pathlib import Path
import re
import sys
from typing import Any, Mapping, Sequence

from mcap import __version__ as _MCAP_VERSION
from mcap.writer import CompressionType, IndexType, Writer
import yaml

from .protocol import DESIGN_METADATA_NAME

__all__ = [
    'ROSBAG2_METADATA_NAME',
    'McapRunWriter',
    'qos_profiles_yaml',
    'ros2_schema_text',
    'split_type_name',
]

# rosbag2's own metadata record: its MCAP storage plugin reads ROS_DISTRO from it (and logs an
# error for a record without it); serialized_metadata is the bag's metadata.yaml document.
ROSBAG2_METADATA_NAME = 'rosbag2'
ROS_DISTRO = 'jazzy'
# The metadata.yaml format of rosbag2 in Jazzy (rosbag2_storage::MetadataIo).
ROSBAG2_METADATA_VERSION = 9

_SCHEMA_DELIMITER = '=' * 80 + '\n'
_PRIMITIVE_TYPES = frozenset(
    'bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 '
    'string wstring'.split()
)
# Field types in a .msg text: the same pattern rosbag2's message definition cache uses.
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_TYPE_NAME = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$')


def split_type_name(type_name: str) -> tuple[str, str]:
    """(package, Type) of ``pkg/msg/Type`` or ``pkg/Type``; ValueError otherwise."""
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise ValueError(
            f"message type {type_name!r} is not of the form 'pkg/msg/Type' (or 'pkg/Type')"
        )
    return match.group(1), match.group(2)


def _share_prefixes(package: str) -> list[Path]:
    """Install prefixes that may hold share/<package>: ament index, this Python, the package."""
    prefixes = [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    # The PyPI wheels install site-packages/<pkg> next to <prefix>/share/<pkg>.
    spec = importlib.util.find_spec(package)
    if spec is not None and spec.origin:
        origin = Path(spec.origin).resolve()
        prefixes.extend(origin.parents[i] for i in range(2, min(6, len(origin.parents))))
    return prefixes


def _msg_definition(type_name: str) -> str:
    package, name = split_type_name(type_name)
    tried = []
    for prefix in _share_prefixes(package):
        candidate = prefix / 'share' / package / 'msg' / f'{name}.msg'
        if candidate.is_file():
            return candidate.read_text(encoding='utf-8')
        tried.append(str(candidate.parent))
    raise LookupError(
        f'no .msg definition for {type_name!r}: {name}.msg not found in any of {tried}'
    )


def _msg_dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for field_type in _MSG_FIELD_TYPE.findall(text):
        if field_type in _PRIMITIVE_TYPES:
            continue
        dep_package, dep_name = split_type_name(
            field_type if '/' in field_type else f'{package}/{field_type}'
        )
        deps.add(f'{dep_package}/msg/{dep_name}')
    return sorted(deps)


def ros2_schema_text(type_name: str) -> str:
    """
    Return the ``ros2msg`` schema text of a message type, as rosbag2 stores it in MCAP.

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
    package, name = split_type_name(type_name)
    root = f'{package}/msg/{name}'
    seen = {root}

    def append_recursive(full_name: str) -> str:
        dep_package = full_name.split('/', 1)[0]
        text = _msg_definition(full_name)
        for dep in _msg_dependencies(text, dep_package):
            if dep not in seen:
                seen.add(dep)
                text += '\n' + _SCHEMA_DELIMITER + f'MSG: {dep}\n' + append_recursive(dep)
        return text

    return append_recursive(root)


def _duration_yaml(ns: int, indent: str) -> str:
    return f'\n{indent}  sec: {ns // 1_000_000_000}\n{indent}  nsec: {ns % 1_000_000_000}'


_INFINITE_NS = 9_223_372_036_854_775_807


def qos_profiles_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """
    Format offered QoS profiles as the YAML list rosbag2 (Jazzy) stores per channel.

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
        avoid = 'true' if p.get('avoid_ros_namespace_conventions', False) else 'false'
        items.append(
            f"- history: {p['history']}\n"
            f"  depth: {int(p['depth'])}\n"
            f"  reliability: {p['reliability']}\n"
            f"  durability: {p['durability']}\n"
            f"  deadline:{_duration_yaml(int(p.get('deadline_ns', _INFINITE_NS)), '  ')}\n"
            f"  lifespan:{_duration_yaml(int(p.get('lifespan_ns', _INFINITE_NS)), '  ')}\n"
            f"  liveliness: {p.get('liveliness', 'automatic')}\n"
            '  liveliness_lease_duration:'
            f"{_duration_yaml(int(p.get('liveliness_lease_duration_ns', _INFINITE_NS)), '  ')}\n"
            f'  avoid_ros_namespace_conventions: {avoid}'
        )
    return '\n'.join(items)


def _package_version() -> str:
    try:
        from importlib.metadata import version

        return version('ptstab_ros')
    except Exception:  # not installed (source tree): the version is unknown, not an error
        return 'unknown'


def _design_metadata(design: Mapping[str, Any], log_time_ns: int | None) -> dict[str, str]:
    """``{"json": ..., <flat scalar keys>}``: MCAP metadata maps str -> str only."""
    record = {'json': json.dumps(design, sort_keys=True, allow_nan=True)}
    for key, value in design.items():
        if key == 'json':
            continue
        if isinstance(value, str):
            record[str(key)] = value
        elif isinstance(value, (bool, int, float)) or value is None:
            record[str(key)] = json.dumps(value)
    if log_time_ns is not None:
        record['log_time_ns'] = str(int(log_time_ns))
    return record


class McapRunWriter:
    """
    Write a run as a rosbag2-compatible MCAP file from raw CDR messages.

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
        self._stream = open(self.path, 'wb')  # noqa: SIM115 - closed in finish()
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
                profile='ros2',
                library=library or f'ptstab_ros {_package_version()}; mcap-python {_MCAP_VERSION}',
            )
            # Reach the disk now, so an unwritable target fails at start-up, not later.
            self._writer.flush()
        except BaseException:
            self._stream.close()
            raise

    def add_channel(self, topic: str, type_name: str, qos_profiles_yaml: str = '',
                    type_hash: str = '') -> int:
        """
        Register ``topic`` with its schema; idempotent for the same type. Returns the id.

        ``type_hash`` is the type description hash the publishers announce (``RIHS01_<hex>``),
        stored as rosbag2 does in channel metadata ``topic_type_hash`` (empty: unknown).
        """
        if topic in self._channels:
            channel_id, known_type = self._channels[topic]
            if known_type != type_name:
                raise ValueError(
                    f'topic {topic!r} is registered with type {known_type!r}, not {type_name!r}'
                )
            return channel_id
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name,
                encoding='ros2msg',
                data=ros2_schema_text(type_name).encode('utf-8'),
            )
        metadata = {'offered_qos_profiles': qos_profiles_yaml, 'topic_type_hash': type_hash}
        channel_id = self._writer.register_channel(
            topic=topic,
            message_encoding='cdr',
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
        """
        Write a ``ptstab_design`` metadata record: ``json`` plus the flat scalar keys.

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
        """
        Return the run as rosbag2's metadata.yaml describes a bag of this one file.

        (version 9).
        """
        start = self._first_ns or 0
        duration = (self._last_ns or 0) - start
        topics = [{'topic_metadata': {'name': topic, 'type': type_name,
                                      'serialization_format': 'cdr',
                                      'offered_qos_profiles':
                                          self._channel_metadata[topic]['offered_qos_profiles'],
                                      'type_description_hash':
                                          self._channel_metadata[topic]['topic_type_hash']},
                   'message_count': self.counts[topic]}
                  for topic, (_, type_name) in self._channels.items()]
        total = sum(self.counts.values())
        return {'rosbag2_bagfile_information': {
            'version': ROSBAG2_METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': total,
            'topics_with_message_count': topics,
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.path.name],
            'files': [{'path': self.path.name,
                       'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration},
                       'message_count': total}],
            'custom_data': None,
            'ros_distro': ROS_DISTRO,
        }}

    def finish(self) -> int:
        """
        Write the rosbag2 metadata record and the summary, close the file; idempotent.

        Returns the file size.
        """
        if not self.finished:
            self.finished = True
            try:
                self._writer.add_metadata(ROSBAG2_METADATA_NAME, {
                    'ROS_DISTRO': ROS_DISTRO,
                    'serialized_metadata': yaml.safe_dump(self.bag_metadata(), sort_keys=False),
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
