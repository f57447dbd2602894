# SPDX-License-Identifier: Apache-2.0
"""
Tests of ptstab_ros.mcap_writer and mcap_reader.

schema text, rosbag2-compatible writing, offline reading.
"""

import json
from pathlib import Path

from mcap.reader import make_reader
import numpy as np
from ptstab_ros.mcap_reader import read_run, RunLogError, TruncatedRunWarning
from ptstab_ros.mcap_writer import McapRunWriter, qos_profiles_yaml, ros2_schema_text
from ptstab_ros.protocol import decode_joint_state, DESIGN_METADATA_NAME
import pytest
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

RELIABLE = qos_profiles_yaml(
    [{'history': 'keep_last', 'depth': 10, 'reliability': 'reliable', 'durability': 'volatile'}]
)
LATCHED = qos_profiles_yaml(
    [{'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
      'durability': 'transient_local'}]
)
DESIGN = {'A': [[0.0, 1.0], [0.0, 0.0]], 'B': [[0.0], [1.0]], 'u_max': 1.0, 'T': 64.0,
          'law': 'bounded_pt', 'eta': 0.5}
DT = 0.005
N = 400


def joint_state(t, prefix, values, field='position', fill=True):
    """
    Return a JointState with ``field`` = values; the other arrays zeros unless ``fill`` is False.

    rmw_fastrtps's serialize_message over-estimates the size of an empty float64[] and
    returns up to 8 uninitialized trailing bytes, which rosbags rejects ("CDR message size
    mismatch"); messages received over DDS are exact. Hence no empty arrays by default.
    """
    msg = JointState()
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9))
    msg.name = [f'{prefix}{i + 1}' for i in range(len(values))]
    for name in ('position', 'velocity', 'effort'):
        if fill or name == field:
            setattr(msg, name, [float(v) if name == field else 0.0 for v in values])
    return msg


def x_of(k):
    return [np.sin(0.01 * k), np.cos(0.01 * k), 0.5 * k, -1.0 / (k + 1)]


def write_run(path, n=N, design=True, chunk_size=1024 * 1024, flush_every=None):
    """
    Return a synthetic run: state, input, status at 1/DT, a design, clock.

    Returns the writer.
    """
    writer = McapRunWriter(path, chunk_size=chunk_size)
    for topic, type_name, qos in [
        ('/state', 'sensor_msgs/msg/JointState', RELIABLE),
        ('/input', 'sensor_msgs/msg/JointState', RELIABLE),
        ('/status', 'sensor_msgs/msg/JointState', RELIABLE),
        ('/design', 'std_msgs/msg/String', LATCHED),
        ('/clock', 'rosgraph_msgs/msg/Clock', RELIABLE),
    ]:
        writer.add_channel(topic, type_name, qos)
    t0 = 1_700_000_000_000_000_000
    if design:
        writer.write('/design', serialize_message(String(data=json.dumps(DESIGN))), t0, t0)
        writer.add_design(DESIGN, log_time_ns=t0)
    for k in range(n):
        t = k * DT
        log = t0 + int(t * 1e9) + 1000
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = int(t), int(round((t - int(t)) * 1e9))
        writer.write('/clock', serialize_message(clock), log, log)
        writer.write('/state', serialize_message(joint_state(t, 'x', x_of(k))), log, log)
        writer.write('/input', serialize_message(joint_state(t, 'u', [-0.1 * k], 'effort')),
                     log + 10, log + 10)
        status = [t, 1.0 + t, 2.0 * t, float(k % 2), -0.2 * k]
        msg = joint_state(t, '', status)
        msg.name = ['t', 'gamma_bar', 'V', 'saturated', 'U1']
        writer.write('/status', serialize_message(msg), log + 20, log + 20)
        if flush_every and (k + 1) % flush_every == 0:
            writer.flush()
    return writer


@pytest.fixture
def run_file(tmp_path):
    path = tmp_path / 'run.mcap'
    write_run(path).finish()
    return path


def test_schema_text_joint_state_structure():
    text = ros2_schema_text('sensor_msgs/msg/JointState')
    blocks = text.split('\n' + '=' * 80 + '\n')
    assert len(blocks) == 3
    assert 'float64[] position' in blocks[0] and 'std_msgs/Header header' in blocks[0]
    assert blocks[1].startswith('MSG: std_msgs/msg/Header\n')
    assert blocks[2].startswith('MSG: builtin_interfaces/msg/Time\n')
    assert 'uint32 nanosec' in blocks[2]
    assert text.count('MSG: builtin_interfaces/msg/Time') == 1  # deduplicated


def test_schema_text_deduplicates_nested_dependencies():
    text = ros2_schema_text('diagnostic_msgs/msg/DiagnosticArray')
    for dep in ('std_msgs/msg/Header', 'builtin_interfaces/msg/Time',
                'diagnostic_msgs/msg/DiagnosticStatus', 'diagnostic_msgs/msg/KeyValue'):
        assert text.count(f'MSG: {dep}\n') == 1
    assert ros2_schema_text('std_msgs/msg/String').strip().endswith('string data')


def test_schema_text_unknown_type():
    with pytest.raises(LookupError, match="no .msg definition for 'std_msgs/msg/NoSuch'"):
        ros2_schema_text('std_msgs/msg/NoSuch')
    with pytest.raises(ValueError, match='not of the form'):
        ros2_schema_text('JointState')


def test_decode_joint_state_matches_rclpy():
    for values, field in [([], 'position'), ([1.5], 'effort'), ([1.0, -2.0, 3.0], 'position')]:
        msg = joint_state(12.345, 'name_with_odd_len', values, field, fill=False)
        msg.header.frame_id = 'abc'
        msg.velocity = [7.0] * (len(values) % 2)
        stamp, names, arrays = decode_joint_state(serialize_message(msg))
        assert stamp == pytest.approx(12.345, abs=1e-9)
        assert names == list(msg.name)
        np.testing.assert_array_equal(arrays[field], values)
        np.testing.assert_array_equal(arrays['velocity'], msg.velocity)


def test_rosbags_reads_every_message(run_file):
    with AnyReader([run_file]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {'/state': N, '/input': N, '/status': N, '/design': 1, '/clock': N}
        states = [reader.deserialize(raw, c.msgtype)
                  for c, _, raw in reader.messages([c for c in reader.connections
                                                    if c.topic == '/state'])]
        design = [reader.deserialize(raw, c.msgtype).data
                  for c, _, raw in reader.messages([c for c in reader.connections
                                                    if c.topic == '/design'])]
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert len(states) == N
    for k, msg in enumerate(states):
        np.testing.assert_array_equal(msg.position, x_of(k))
        assert list(msg.name) == ['x1', 'x2', 'x3', 'x4']
    assert json.loads(design[0]) == DESIGN
    assert qos['/design'][0].durability.name == 'TRANSIENT_LOCAL'
    assert qos['/state'][0].reliability.name == 'RELIABLE' and qos['/state'][0].depth == 10


def test_mcap_reader_sees_profile_statistics_indexes_metadata(run_file):
    with open(run_file, 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = list(reader.iter_metadata())
    assert header.profile == 'ros2' and header.library.startswith('ptstab_ros')
    assert summary.statistics.message_count == 4 * N + 1
    assert summary.statistics.metadata_count == 2    # the design and rosbag2's record
    assert summary.chunk_indexes and all(ci.message_index_offsets for ci in summary.chunk_indexes)
    assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
    assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}
    assert all('offered_qos_profiles' in c.metadata for c in summary.channels.values())
    assert [m.name for m in metadata] == [DESIGN_METADATA_NAME, 'rosbag2']
    assert json.loads(metadata[0].metadata['json']) == DESIGN
    assert metadata[0].metadata['law'] == 'bounded_pt'
    assert float(metadata[0].metadata['T']) == 64.0


def test_read_run_arrays(run_file):
    run = read_run(run_file)
    assert not run.truncated and run.warning == ''
    assert run.profile == 'ros2'
    assert run.counts() == {'/state': N, '/input': N, '/status': N, '/design': 1, '/clock': N}
    assert [d.design for d in run.designs] == [DESIGN] and run.design == DESIGN
    k = np.arange(N)
    np.testing.assert_allclose(run.state.t, k * DT, atol=1e-9)
    assert run.state.names == ('x1', 'x2', 'x3', 'x4')
    np.testing.assert_array_equal(run.state.values, [x_of(i) for i in k])
    assert run.input.names == ('u1',)
    np.testing.assert_array_equal(run.input.values[:, 0], -0.1 * k)
    np.testing.assert_array_equal(run.status.column('gamma_bar'), 1.0 + run.status.column('t'))
    assert run.state.log_time.dtype == np.int64
    clocks = run.messages('clock')
    last = (N - 1) * DT
    assert len(clocks) == N
    assert clocks[-1][1].clock.sec + clocks[-1][1].clock.nanosec * 1e-9 == pytest.approx(last)


def test_several_designs_in_order(tmp_path):
    path = tmp_path / 'two.mcap'
    writer = write_run(path, n=10)
    writer.add_design({**DESIGN, 'T': 80.0}, log_time_ns=5)
    writer.finish()
    run = read_run(path)
    assert [d.design['T'] for d in run.designs] == [64.0, 80.0]
    assert run.designs[1].log_time_ns == 5


def test_not_mcap_file(tmp_path):
    path = tmp_path / 'notes.mcap'
    path.write_text('hello, this is not a recording\n')
    with pytest.raises(RunLogError, match=r'notes.mcap: not an MCAP file .*expected the MCAP'):
        read_run(path)


def test_missing_file(tmp_path):
    with pytest.raises(RunLogError, match='cannot read run file'):
        read_run(tmp_path / 'absent.mcap')


def test_no_design_record(tmp_path):
    path = tmp_path / 'nodesign.mcap'
    write_run(path, n=5, design=False).finish()
    with pytest.raises(RunLogError, match="no 'ptstab_design' metadata record; expected"):
        read_run(path)
    assert read_run(path, require_design=False).counts()['/state'] == 5


def test_truncated_file_reads_to_last_complete_record(tmp_path):
    path = tmp_path / 'full.mcap'
    write_run(path, flush_every=40).finish()
    data = path.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[: int(0.7 * len(data))])
    with pytest.warns(TruncatedRunWarning, match='incomplete .* up to the last complete record'):
        run = read_run(cut)
    assert run.truncated and 'cut.mcap' in run.warning
    n = len(run.state)
    assert 0 < n < N and n % 40 == 0  # whole flushed chunks only
    np.testing.assert_array_equal(run.state.values, [x_of(i) for i in range(n)])
    assert run.design == DESIGN


def test_truncated_inside_summary_keeps_all_messages(tmp_path):
    path = tmp_path / 'full.mcap'
    write_run(path).finish()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(path.read_bytes()[:-30])
    with pytest.warns(TruncatedRunWarning):
        run = read_run(cut)
    assert run.counts()['/state'] == N


def _rewritten(src, dst, **writer_options):
    """Copy every record of `src` through mcap's own Writer with other chunk options."""
    from mcap.writer import Writer
    with open(src, 'rb') as f, open(dst, 'wb') as g:
        reader = make_reader(f)
        writer = Writer(g, **writer_options)
        header = reader.get_header()
        writer.start(profile=header.profile, library=header.library)
        summary = reader.get_summary()
        schemas = {sid: writer.register_schema(s.name, s.encoding, s.data)
                   for sid, s in summary.schemas.items()}
        channels = {cid: writer.register_channel(c.topic, c.message_encoding,
                                                 schemas.get(c.schema_id, 0), c.metadata)
                    for cid, c in summary.channels.items()}
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, record.metadata)
        for _, channel, message in reader.iter_messages(log_time_order=False):
            writer.add_message(channels[channel.id], message.log_time, message.data,
                               message.publish_time, message.sequence)
        writer.finish()


@pytest.mark.parametrize('options', [{'compression': 'lz4'}, {'compression': ''},
                                     {'use_chunking': False}],
                         ids=['lz4', 'uncompressed', 'unchunked'])
def test_read_run_reads_what_mcap_reads_in_any_chunk_layout(run_file, tmp_path, options):
    # Reference: mcap's own reader of the same file (every message, by channel, in file
    # order). mcap's Writer puts the schema and channel records inside the chunks, before
    # their first messages (the package's writer puts them before the chunks).
    from mcap.writer import CompressionType
    if 'compression' in options:
        options = {'compression': {'lz4': CompressionType.LZ4,
                                   '': CompressionType.NONE}[options['compression']],
                   'chunk_size': 4096}
    path = tmp_path / 'rewritten.mcap'
    _rewritten(run_file, path, **options)
    run = read_run(path)
    with open(path, 'rb') as f:
        expected: dict = {}
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            expected.setdefault(channel.topic, []).append((message.log_time, message.data))
    assert run.raw == expected
    assert run.counts()['/state'] == N and run.design == DESIGN
    np.testing.assert_array_equal(run.state.values, [x_of(i) for i in range(N)])


def test_corrupt_chunk_record_is_one_error(run_file, tmp_path):
    # A chunk record whose length runs past its chunk (uncompressed chunk, length field of
    # its first inner record overwritten): RunLogError naming the file, no traceback.
    from mcap.writer import CompressionType
    path = tmp_path / 'plain.mcap'
    _rewritten(run_file, path, compression=CompressionType.NONE, chunk_size=4096)
    data = bytearray(path.read_bytes())
    pos = 8
    while data[pos] != 0x06:   # the first chunk
        pos += 9 + int.from_bytes(data[pos + 1:pos + 9], 'little')
    # Chunk: start, end, uncompressed size, crc, compression '' (4-byte length), records
    # length (8), then the first inner record: opcode and its length.
    inner = pos + 9 + 8 + 8 + 8 + 4 + 4 + 8
    data[inner + 1:inner + 9] = (1 << 40).to_bytes(8, 'little')
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(data))
    with pytest.raises(RunLogError, match=r'bad.mcap: corrupt MCAP record: a chunk record runs'):
        read_run(bad)


def test_writer_rejects_type_change(tmp_path):
    writer = McapRunWriter(tmp_path / 'w.mcap')
    assert writer.add_channel('/a', 'std_msgs/msg/String') == writer.add_channel(
        '/a', 'std_msgs/msg/String')
    with pytest.raises(ValueError, match="registered with type 'std_msgs/msg/String'"):
        writer.add_channel('/a', 'sensor_msgs/msg/JointState')
    assert writer.finish() == Path(tmp_path / 'w.mcap').stat().st_size
    assert writer.finish() > 0  # idempotent


def test_writer_unwritable_path(tmp_path):
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    with pytest.raises(NotADirectoryError):
        McapRunWriter(blocker / 'run.mcap')
