# SPDX-License-Identifier: Apache-2.0
"""Recorder node: the run's topics as received (raw CDR) into a rosbag2-compatible MCAP file."""

from __future__ import annotations

import importlib
import json
import os
from pathlib import Path
import sys
import time
from typing import Any

from ptstab_ros import param_docs, protocol, spinning
from ptstab_ros.graph import graph_publishers
from ptstab_ros.mcap_writer import McapRunWriter, qos_profiles_yaml
from ptstab_ros.node_parameters import declare, read
from ptstab_ros.one_writer import OneWriter
from ptstab_ros.param_schema import ParameterError, schema
from ptstab_ros.protocol import (decode_string, DESIGN, DesignRecord, DesignRecordError, INPUT,
                                 STATE, TOPIC_TYPES)
import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.task import Future

__all__ = ['PARAMETERS', 'RecorderNode', 'main']

PARAMETERS = schema().node('recorder')
_PLANT_GONE_S = 1.0
# A plant known only by its messages (the graph has not shown its publisher of state yet):
# gone after this long without one in the graph. With 1 s, a recorder that matched the
# controller's inputs before its own discovery showed the plant finished a running realtime
# launch 1 s in, with no state recorded (a fresh-clone `make test` on a loaded host).
_PLANT_UNSEEN_S = 10.0
_GRAPH_PERIOD_S = 0.1   # rosbag2's default topic polling interval
# The topics a node obeys (the controller `state`, the plant `input`): recorded from one
# publisher each, as the nodes follow one (ptstab_ros.one_writer); let go after this silence.
ONE_WRITER_TOPICS = (STATE, INPUT)
_FOLLOW_SILENCE_S = 1.0


class RecorderError(RuntimeError):
    """The output file cannot be opened or written (message names the path and OS error)."""


def _message_class(type_name: str) -> Any:
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def _qos_dict(qos: QoSProfile) -> dict[str, Any]:
    return {
        'history': qos.history.name.lower(),
        'depth': qos.depth,
        'reliability': qos.reliability.name.lower(),
        'durability': qos.durability.name.lower(),
        'deadline_ns': qos.deadline.nanoseconds,
        'lifespan_ns': qos.lifespan.nanoseconds,
        'liveliness': qos.liveliness.name.lower(),
        'liveliness_lease_duration_ns': qos.liveliness_lease_duration.nanoseconds,
        'avoid_ros_namespace_conventions': qos.avoid_ros_namespace_conventions,
    }


def _subscription_qos(topic: str, type_name: str, offered: list[QoSProfile] | None = None
                      ) -> QoSProfile:
    """
    Reliable for every topic, /clock included, as the run's interfaces fix it.

    transient local when every publisher known offers it (as rosbag2 adapts its durability), so
    that the publishers' history reaches the file even if the recorder matched them late.

    A best-effort subscription would also match best-effort publishers, but it drops
    the first samples sent before it has matched the writer (seen with /clock here);
    rclpy logs an incompatible-QoS warning if a publisher offers only best effort.
    """
    if topic.rsplit('/', 1)[-1] == DESIGN and type_name == TOPIC_TYPES[DESIGN]:
        return protocol.RECORD_QOS   # every record of a burst (protocol.RECORD_QOS_DEPTH)
    if offered and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered):
        return protocol.RECORDER_QOS_LATCHED
    return protocol.RECORDER_QOS


def _ignore(_event: Any) -> None:
    """Drop a QoS event."""


class RecorderNode(Node):
    """
    Subscribe raw to the run's topics and write every message to an MCAP file.

    Parameters (all read only, set at start): the ``recorder`` section of the schema
    (ptstab_ros/parameters.yaml): ``output``, ``topics``, ``flush_period``,
    ``stop_on_plant_exit``, ``allow_multiple_publishers`` (false: ``state`` and ``input``
    are recorded from one publisher each, the first heard, as the controller and the plant
    obey one; the others' messages are counted, not recorded).

    Raises
    ------
    RecorderError
        The output cannot be created or written at start-up.
    ParameterError
        A parameter the schema refuses.

    Notes
    -----
    log_time = publish_time = receive time (system clock, ns). A write error
    during the run is logged once; recording stops, the node keeps spinning
    and never blocks the publishers (they are separate processes).

    """

    def __init__(self, node_name: str = 'recorder', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        declare(self, PARAMETERS)
        params = read(self, PARAMETERS)
        self.output = Path(params['output']).expanduser()
        self.stop_on_plant_exit = params['stop_on_plant_exit']
        allow = params['allow_multiple_publishers']
        self._writers = {self.resolve_topic_name(name): OneWriter(name, allow, _FOLLOW_SILENCE_S)
                         for name in ONE_WRITER_TOPICS}
        self.finished = Future()
        self.exit_code = 0
        self._failed = False
        self._size = 0
        self._pending: dict[str, str] = {}  # resolved topic -> requested name, type unknown yet
        self._unmatched: dict[str, str] = {}  # resolved topic -> type, no publisher seen yet
        self._recorded: dict[str, Any] = {}
        self._state_early = False   # state subscribed before any publisher (transient local)

        self._writer = _open_writer(self.output)

        for name in params['topics']:
            resolved = self.resolve_topic_name(name)
            type_name = TOPIC_TYPES.get(name) or _fixed_type_for(resolved, self)
            if type_name:
                self._unmatched[resolved] = type_name
            else:
                self._pending[resolved] = name

        self._state_topic = self.resolve_topic_name('state')
        self._input_topic = self.resolve_topic_name('input')
        self._plant_seen = False
        self._plant_in_graph = False
        self._plant_last_seen = 0.0
        self.create_timer(params['flush_period'], self._flush)
        self.create_timer(_GRAPH_PERIOD_S, self._watch_graph)
        spinning.drop_parameter_events_handlers(self)  # fewer entities per executor wake-up
        self.get_logger().info(
            f'recording {sorted(self._unmatched)} to {self.output}'
            + (f'; waiting for the types of {sorted(self._pending)}' if self._pending else ''))
        self._subscribe_published()
        self._subscribe_early()

    # ----------------------------------------------------------------- subscriptions

    def _subscribe_published(self) -> None:
        """
        Subscribe to each topic once it has a publisher, with QoS adapted to the offers.

        Like rosbag2's recorder. A publisher that keeps its history (transient local, as the
        plant's and the controller's do) delivers what it sent before the match, so a
        recorder discovered late by the loop loses nothing of it (up to the history depth).
        """
        for topic, type_name in list(self._unmatched.items()):
            offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
            if offered:
                del self._unmatched[topic]
                if (topic == self._state_topic and self._state_early
                        and _subscription_qos(topic, type_name, offered).durability
                        == protocol.RECORDER_QOS_LATCHED.durability):
                    continue   # the early subscription is the adapted one
                self._subscribe(topic, type_name, offered)

    def _subscribe_early(self) -> None:
        """
        Subscribe to ``state`` at once, transient local, if it has no publisher yet.

        So the recorder's reader of ``state`` is in the graph before a plant starts: the
        controller counts it on ``state_readers`` and a new lockstep plant waits for it
        (plant_sim.start_gate). Transient local, the durability the plant offers, so that its
        history reaches the file as it does when the recorder subscribes late; a publisher
        that offers volatile durability cannot match it, and :meth:`_subscribe_published`
        then subscribes anew with the QoS adapted to the offers. The other topics are
        subscribed once they have a publisher, as rosbag2 does (so a subscription of
        ``input`` in the graph says that the recorder has seen the controller).
        """
        topic = self._state_topic
        if topic in self._unmatched:
            self._subscribe(topic, self._unmatched[topic], None)
            self._state_early = True

    def _subscribe(self, topic: str, type_name: str, offered: list[QoSProfile] | None) -> None:
        """Subscribe to `topic` with the QoS adapted to `offered` (None: before any offer)."""
        qos = (_subscription_qos(topic, type_name, offered) if offered is not None
               else protocol.RECORDER_QOS_LATCHED)
        old = self._recorded.pop(topic, None)
        if old is not None:
            self.destroy_subscription(old)
        # An early subscription does not match a volatile publisher, by design (see
        # _subscribe_early): rclpy's default handler would log that as a warning.
        events = ({} if offered is not None else
                  {'event_callbacks': SubscriptionEventCallbacks(incompatible_qos=_ignore)})
        writer = self._writers.get(topic)
        if writer is None:
            def on_message(data: bytes, topic: str = topic, type_name: str = type_name) -> None:
                self._record(topic, type_name, data)

            self._recorded[topic] = self.create_subscription(
                _message_class(type_name), topic, on_message, qos, raw=True, **events)
            return

        def on_obeyed(data: bytes, gid: bytes | None, topic: str = topic,
                      type_name: str = type_name) -> None:
            if writer.accept(gid):
                self._record(topic, type_name, data)
                return
            self.get_logger().warning(
                f'{topic}: a second publisher ({writer.name(gid)}) not recorded; recording '
                f'{writer.name(writer.followed) if writer.followed else "the first"} '
                '(allow_multiple_publishers:=true records every one)',
                throttle_duration_sec=10.0)

        self._recorded[topic] = spinning.create_subscription_with_gid(
            self, _message_class(type_name), topic, on_obeyed, qos, **events)

    def _register(self, topic: str, type_name: str) -> None:
        """Channel at the first message, with the publishers' offered QoS and type hash."""
        infos = self.get_publishers_info_by_topic(topic)
        profiles = [_qos_dict(info.qos_profile) for info in infos] or [
            _qos_dict(_subscription_qos(topic, type_name))]
        # The type description hash the publishers announce (Jazzy), as rosbag2 records it.
        hashes = sorted({str(info.topic_type_hash) for info in infos
                         if info.topic_type_hash.version > 0})
        self._writer.add_channel(topic, type_name, qos_profiles_yaml(profiles),
                                 hashes[0] if len(hashes) == 1 else '')

    def _record(self, topic: str, type_name: str, data: bytes) -> None:
        if self._failed or self._writer.finished:
            return
        now = time.time_ns()
        try:
            if not self._writer.has_channel(topic):
                self._register(topic, type_name)
                if topic == self._state_topic:   # the loop's data reach the file from now on
                    self.get_logger().info(f'first {topic} message recorded')
            self._writer.write(topic, data, now, now)
            if not self._plant_seen and topic in (self._state_topic, self._input_topic):
                # A plant whose whole run fell between two graph checks (a short lockstep run
                # on a slow host) was there all the same, even if only the controller's inputs
                # reached the file (its states went out before this reader was matched): its
                # end finishes the recording, _PLANT_UNSEEN_S on if the graph never showed it.
                self._plant_seen, self._plant_last_seen = True, time.monotonic()
            if type_name == TOPIC_TYPES[DESIGN] and topic.rsplit('/', 1)[-1] == DESIGN:
                self._record_design(data, now)
        except OSError as exc:
            self._fail(exc)

    def _record_design(self, data: bytes, log_time_ns: int) -> None:
        """Store the design message as received; warn if it is not a DesignRecord."""
        try:
            design = json.loads(decode_string(data))
        except (ValueError, UnicodeDecodeError) as exc:
            self.get_logger().warning(f'design message is not JSON ({exc}); no design record')
            return
        if not isinstance(design, dict):
            self.get_logger().warning('design message is not a JSON object; no design record')
            return
        try:
            DesignRecord.from_dict(design)
        except DesignRecordError as exc:
            self.get_logger().warning(f'design message stored, but {exc}',
                                      throttle_duration_sec=10.0)
        self._writer.add_design(design, log_time_ns)
        self.get_logger().info(
            f"design record {self._writer.design_count} stored (eta {design.get('eta')}, "
            f"effective from state stamp {design.get('effective_from_ns')})")

    # ----------------------------------------------------------------- timers

    def _flush(self) -> None:
        if self._failed or self._writer.finished:
            return
        try:
            self._writer.flush()
        except OSError as exc:
            self._fail(exc)

    def _watch_graph(self) -> None:
        if self._pending:
            known = dict(self.get_topic_names_and_types())
            for topic in [t for t in self._pending if t in known]:
                type_name = known[topic][0]
                self._unmatched[topic] = type_name
                del self._pending[topic]
                self.get_logger().info(f'recording {topic} ({type_name})')
        if self._unmatched:
            self._subscribe_published()
        for topic, writer in self._writers.items():
            if topic in self._recorded:
                writer.update_graph(graph_publishers(self, topic))
        if not self.stop_on_plant_exit or self.finished.done():
            return
        now = time.monotonic()
        if self.count_publishers(self._state_topic) > 0:
            self._plant_seen = self._plant_in_graph = True
            self._plant_last_seen = now
        elif self._plant_seen and now - self._plant_last_seen > (
                _PLANT_GONE_S if self._plant_in_graph else _PLANT_UNSEEN_S):
            self.get_logger().info(f'{self._state_topic} has no publisher any more: finishing')
            self.finished.set_result(True)

    # ----------------------------------------------------------------- end of run

    def _fail(self, exc: OSError) -> None:
        self._failed = True
        self.exit_code = 1
        self._writer.abort()
        self.get_logger().error(_os_error_text(self.output, exc) + '; recording stopped')

    def finish(self) -> None:
        """Write the summary and close the file (idempotent), then log a summary."""
        if not self._failed and not self._writer.finished:
            try:
                self._size = self._writer.finish()
            except OSError as exc:
                self._fail(exc)
        counts = ', '.join(f'{t} {n}' for t, n in sorted(self._writer.counts.items())) or 'none'
        refused = ', '.join(f'{t} {w.refused}' for t, w in sorted(self._writers.items())
                            if w.refused)
        if refused:
            counts += f'; not recorded (another publisher): {refused}'
        size = self.output.stat().st_size if self.output.exists() else 0
        print(f"recorder: {'wrote' if not self._failed else 'FAILED, partial'} {self.output} "
              f'({size} bytes, {self._writer.design_count} design records); messages: {counts}',
              file=sys.stderr, flush=True)


def _fixed_type_for(resolved: str, node: Node) -> str | None:
    """Type of a run topic given by its resolved name (e.g. ``/ns/state`` for ``state``)."""
    for name, type_name in TOPIC_TYPES.items():
        if node.resolve_topic_name(name) == resolved:
            return type_name
    return None


def _open_writer(path: Path) -> McapRunWriter:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError as exc:
        raise RecorderError(
            f'cannot write {path}: {exc.filename} exists and is not a directory') from exc
    except OSError as exc:
        raise RecorderError(
            f'cannot write {path}: cannot create directory {exc.filename}: {exc.strerror}'
        ) from exc
    try:
        return McapRunWriter(path)
    except OSError as exc:
        raise RecorderError(_os_error_text(path, exc)) from exc


def _os_error_text(path: Path, exc: OSError) -> str:
    return f'cannot write {path}: {exc.strerror or exc}'


def main(args: list[str] | None = None) -> int:
    """Entry point: record until SIGINT/SIGTERM or until the plant stops; finish the file."""
    param_docs.exit_on_help('recorder', args)
    spinning.init(args)
    node = None
    exit_code = 0
    try:
        node = RecorderNode()
        spinning.spin(node, node.finished.done)
    except RecorderError as exc:
        print(f'recorder: {exc}', file=sys.stderr, flush=True)
        return 2
    except (ParameterError, ParameterException) as exc:
        print(f"recorder: invalid parameter: {' '.join(str(exc).split())}", file=sys.stderr,
              flush=True)
        return 2
    finally:
        if node is not None:
            node.finish()
            exit_code = node.exit_code
            spinning.exit_within(exit_code)   # the file is finished: nothing left to lose
            node.destroy_node()
        rclpy.try_shutdown()
    if node is not None:
        # The file is finished and closed. Tearing down the DDS participant at interpreter
        # exit hung once after SIGTERM on a loaded machine (test_robustness): end here.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(exit_code)
    return exit_code


if __name__ == '__main__':
    sys.exit(main())
