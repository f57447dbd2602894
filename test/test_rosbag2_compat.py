# SPDX-License-Identifier: Apache-2.0
"""
The recorder's file, field by field, against what rosbag2 Jazzy's MCAP storage plugin writes.

Writes and reads (rosbag2_storage_mcap/src/mcap_storage.cpp,
rosbag2_storage/src/rosbag2_storage/qos.cpp of ros2/rosbag2): profile, schemas, channel
metadata, the ``rosbag2`` metadata record.
"""
from __future__ import annotations

import json
from pathlib import Path
import re
import signal
import subprocess
import sys

import pytest
from rosproc import NodeProcess
import yaml

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration

DOUBLE_INTEGRATORS = Path(__file__).resolve().parent.parent / 'config' / 'double_integrators.yaml'
QOS_KEYS = ['history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions']
# rmw_qos_*_policy_to_str, the enum format of metadata version >= 9 (Iron, Jazzy); rosbag2
# writes 'unknown' for a policy rmw reports as unknown, as it does for a remote writer's history.
ENUMS = {'history': {'keep_last', 'keep_all', 'system_default', 'unknown'},
         'reliability': {'reliable', 'best_effort', 'system_default'},
         'durability': {'volatile', 'transient_local', 'system_default'},
         'liveliness': {'automatic', 'manual_by_topic', 'system_default'}}
RUN_TOPICS = ('/state', '/input', '/status', '/clock')


@pytest.fixture(scope='module')
def recording(tmp_path_factory) -> Path:
    """Return a 1-s lockstep run of the two double integrators, recorded by the recorder node."""
    import rosproc
    tmp = tmp_path_factory.mktemp('rosbag2')
    domain = rosproc.allocate_domain_id()
    try:
        env = rosproc.child_env(domain, {'ROS_LOG_DIR': str(tmp / 'ros_log')})
        out = tmp / 'run.mcap'
        params = ['--ros-args', '--params-file', str(DOUBLE_INTEGRATORS)]
        # As `make demo` does: the plant first (a lockstep plant steps once a controller
        # answers), the controller once the recorder subscribes to the plant's topics. The
        # recorder subscribes to a topic when it sees its publisher; with the controller first,
        # a slow host once ran the whole 1-s run before that, and the file had no /state.
        with NodeProcess('recorder', params + ['-p', f'output:={out}'], env) as rec, \
                NodeProcess('plant', params + ['-p', 'stop_time:=1.0'], env) as plant, \
                rosproc.RosContext(domain) as ros:
            watcher = ros.node('watcher')
            assert ros.spin_until(lambda: all(watcher.count_subscribers(t) >= 1 for t in
                                              ('/state', '/clock')), 60.0, plant), \
                rec.output() + plant.output()
            with NodeProcess('controller', params, env) as ctl:
                assert plant.wait(120) == 0, plant.output() + ctl.output()
            # The recorder ends by itself once the plant has gone from its graph; should a
            # slow host not show that within 15 s, Ctrl-C finishes the file the same way
            # (test_recorder.py). This fixture is about the file.
            try:
                rec.wait(15)
            except subprocess.TimeoutExpired:
                rec.proc.send_signal(signal.SIGINT)
            assert rec.wait(30) == 0, rec.output()
    finally:
        rosproc.release_domain_id(domain)
    return out


@pytest.fixture(scope='module')
def summary(recording):
    from mcap.reader import make_reader
    with open(recording, 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    return header, summary, metadata


def type_hash(type_name: str) -> str:
    """Return the hash rosidl generated for the type (share/<pkg>/msg/<Type>.json), not rclpy's."""
    package, _, name = type_name.split('/')
    path = Path(sys.prefix) / 'share' / package / 'msg' / f'{name}.json'
    hashes = json.loads(path.read_text())['type_hashes']
    return next(h['hash_string'] for h in hashes if h['type_name'] == type_name)


def test_header_profile_is_ros2(summary):
    header, _, _ = summary
    assert header.profile == 'ros2'


def test_schemas_are_ros2msg_full_definitions(summary):
    from ptstab_ros.mcap_writer import ros2_schema_text
    _, s, _ = summary
    assert s.schemas
    for schema in s.schemas.values():
        assert schema.encoding == 'ros2msg'
        assert re.fullmatch(r'\w+/msg/\w+', schema.name), schema.name
        assert schema.data.decode() == ros2_schema_text(schema.name)


def test_channels_carry_cdr_qos_and_type_hash(summary):
    _, s, _ = summary
    topics = {c.topic: c for c in s.channels.values()}
    assert set(RUN_TOPICS) | {'/design'} <= set(topics), sorted(topics)
    for channel in s.channels.values():
        schema = s.schemas[channel.schema_id]
        assert channel.message_encoding == 'cdr'
        assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        assert re.fullmatch(r'RIHS01_[0-9a-f]{64}', channel.metadata['topic_type_hash'])
        assert channel.metadata['topic_type_hash'] == type_hash(schema.name), channel.topic
        profiles = yaml.safe_load(channel.metadata['offered_qos_profiles'])
        assert isinstance(profiles, list) and profiles, channel.topic
        for profile in profiles:
            assert list(profile) == QOS_KEYS, channel.topic
            for key, allowed in ENUMS.items():
                assert profile[key] in allowed, (channel.topic, key, profile[key])
            for key in ('deadline', 'lifespan', 'liveliness_lease_duration'):
                assert set(profile[key]) == {'sec', 'nsec'}
                assert all(isinstance(v, int) and v >= 0 for v in profile[key].values())
            assert isinstance(profile['depth'], int)
            assert isinstance(profile['avoid_ros_namespace_conventions'], bool)
    # The run topics' writers (ptstab_ros.protocol.PUB_QOS) as discovery announces them: reliable,
    # transient local; history and depth are not announced, rmw reports them unknown and 0.
    for topic in RUN_TOPICS:
        profile, = yaml.safe_load(topics[topic].metadata['offered_qos_profiles'])
        assert (profile['history'], profile['depth'], profile['reliability'],
                profile['durability']) == ('unknown', 0, 'reliable', 'transient_local')
        assert profile['deadline'] == {'sec': 9223372036, 'nsec': 854775807}   # infinite


def test_rosbag2_metadata_record_describes_the_file(summary, recording):
    _, s, metadata = summary
    record = metadata['rosbag2']
    assert set(record) == {'ROS_DISTRO', 'serialized_metadata'}
    assert record['ROS_DISTRO'] == 'jazzy'
    info = yaml.safe_load(record['serialized_metadata'])['rosbag2_bagfile_information']
    stats = s.statistics
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['message_count'] == stats.message_count
    assert info['starting_time'] == {'nanoseconds_since_epoch': stats.message_start_time}
    assert info['duration'] == {'nanoseconds': stats.message_end_time - stats.message_start_time}
    assert info['relative_file_paths'] == [recording.name]
    assert info['files'] == [{'path': recording.name,
                              'starting_time': info['starting_time'],
                              'duration': info['duration'],
                              'message_count': stats.message_count}]
    channels = {c.topic: (cid, c) for cid, c in s.channels.items()}
    assert len(info['topics_with_message_count']) == len(channels)
    for entry in info['topics_with_message_count']:
        meta = entry['topic_metadata']
        channel_id, channel = channels[meta['name']]
        assert meta['type'] == s.schemas[channel.schema_id].name
        assert meta['serialization_format'] == 'cdr'
        assert meta['offered_qos_profiles'] == channel.metadata['offered_qos_profiles']
        assert meta['type_description_hash'] == channel.metadata['topic_type_hash']
        assert entry['message_count'] == stats.channel_message_counts[channel_id]


def test_rosbags_reads_every_message(recording):
    from rosbags.highlevel import AnyReader
    with AnyReader([recording]) as reader:
        count = sum(1 for conn, _, raw in reader.messages()
                    if reader.deserialize(raw, conn.msgtype) is not None)
        assert count == reader.message_count > 0
