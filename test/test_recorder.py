# SPDX-License-Identifier: Apache-2.0
"""Tests of the recorder node as a real process over DDS, read back with rosbags and read_run."""

import json
import os
from pathlib import Path
import resource
import signal
import subprocess
import sys
import time

from ptstab_ros.mcap_reader import read_run, TruncatedRunWarning
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parent.parent
DESIGN = {'T': 64.0, 'u_max': 1.0, 'eta': 0.5, 'law': 'bounded_pt'}


class Recorder:
    """The recorder as a child process, its output in files under tmp_path."""

    def __init__(self, tmp_path, domain_id, *params, output=None, max_file_size=None,
                 ros_args=()):
        self.output = output or tmp_path / 'out' / 'run.mcap'
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                   PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get('PYTHONPATH', '')]),
                   ROS_LOG_DIR=str(tmp_path / 'log'))
        args = ['-p', f'output:={self.output}']
        for p in params:
            args += ['-p', p]
        args += list(ros_args)
        self._err = open(tmp_path / 'recorder.err', 'w+')
        self.proc = subprocess.Popen([sys.executable, '-m', 'ptstab_ros.recorder',
                                      '--ros-args', *args],
                                     env=env, cwd=tmp_path, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=self._err,
                                     preexec_fn=None if max_file_size is None else
                                     lambda: resource.setrlimit(resource.RLIMIT_FSIZE,
                                                                (max_file_size, max_file_size)))

    def stop(self, sig=signal.SIGINT, timeout=15.0):
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        return self.wait(timeout)

    def wait(self, timeout):
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise

    def stderr(self):
        self._err.flush()
        self._err.seek(0)
        return self._err.read()

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._err.close()


class Publisher:
    """The run's publishers in a node of its own context and domain."""

    def __init__(self, domain_id, namespace=''):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node('fake_run', namespace=namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.pubs = {t: self.node.create_publisher(JointState, t, 10)
                     for t in ('state', 'input', 'status')}
        self.pubs['/clock'] = self.node.create_publisher(Clock, '/clock', 10)
        self.pubs['design'] = self.node.create_publisher(
            String, 'design', QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.sent = {t: 0 for t in self.pubs}
        self.last_state_stamp = None

    def wait_matched(self, timeout=20.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in self.pubs.values()):
                return
            self.executor.spin_once(timeout_sec=0.05)
        missing = [t for t, p in self.pubs.items() if not p.get_subscription_count()]
        raise AssertionError(f'the recorder did not subscribe to {missing} within {timeout} s')

    def publish_design(self, design=DESIGN):
        self.pubs['design'].publish(String(data=json.dumps(design)))
        self.sent['design'] += 1

    def publish_step(self, k, dt=0.005):
        t = k * dt
        sec, nanosec = int(t), int(round((t - int(t)) * 1e9)) % 1_000_000_000
        msgs = {}
        for topic, names, field, values in [
            ('state', ['x1', 'x2'], 'position', [float(k), -float(k)]),
            ('input', ['u1'], 'effort', [0.1 * k]),
            ('status', ['t', 'gamma_bar', 'V', 'saturated', 'U1'], 'position',
             [t, 1.0, 2.0, 0.0, 0.1 * k]),
        ]:
            msg = JointState(name=names)
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
            setattr(msg, field, values)
            msgs[topic] = msg
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = sec, nanosec
        msgs['/clock'] = clock
        for topic, msg in msgs.items():
            if topic not in self.pubs:  # a test that dropped some publishers
                continue
            self.pubs[topic].publish(msg)
            self.sent[topic] += 1
        self.last_state_stamp = t

    def publish_for(self, seconds, rate=200.0):
        period = 1.0 / rate
        start = time.monotonic()
        k = 0
        while time.monotonic() - start < seconds:
            self.publish_step(k, period)
            k += 1
            next_time = start + k * period
            self.executor.spin_once(timeout_sec=max(0.0, next_time - time.monotonic()))
        return k

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def run(tmp_path, domain_id):
    """Yield a factory of (recorder, publisher) pairs, cleaned up afterwards."""
    made = []

    def start(*params, output=None, publisher=True, max_file_size=None, namespace=''):
        rec = Recorder(tmp_path, domain_id, *params, output=output, max_file_size=max_file_size,
                       ros_args=['-r', f'__ns:={namespace}'] if namespace else [])
        pub = Publisher(domain_id, namespace) if publisher else None
        made.append((rec, pub))
        return rec, pub

    yield start
    for rec, pub in made:
        rec.close()
        if pub is not None:
            pub.close()


def rosbags_counts(path):
    with AnyReader([Path(path)]) as reader:
        counts = {}
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    return counts


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_signal_finishes_file(run, sig):
    rec, pub = run('stop_on_plant_exit:=false')
    pub.wait_matched()
    pub.publish_design()
    for k in range(100):
        pub.publish_step(k)
        pub.spin(0.005)
    pub.spin(1.0)
    assert rec.stop(sig) == 0, rec.stderr()
    counts = rosbags_counts(rec.output)
    for topic in ('state', 'input', 'status', 'design'):
        assert counts[f'/{topic}'] == pub.sent[topic], (topic, counts)
    assert counts['/clock'] == pub.sent['/clock']
    log = read_run(rec.output)
    assert not log.truncated
    assert log.design == DESIGN and len(log.designs) == 1
    assert log.state.values[-1].tolist() == [99.0, -99.0]
    assert log.input.column('u1')[-1] == pytest.approx(9.9)
    assert 'wrote' in rec.stderr() and '/state 100' in rec.stderr()


def test_sigkill_loses_at_most_one_second(run):
    rec, pub = run('stop_on_plant_exit:=false')
    pub.wait_matched()
    pub.publish_design()
    n = pub.publish_for(3.0, rate=200.0)
    rec.proc.kill()
    rec.wait(10.0)
    with pytest.warns(TruncatedRunWarning):
        log = read_run(rec.output)
    assert log.truncated and 'incomplete' in log.warning
    assert log.design == DESIGN
    lost = pub.last_state_stamp - log.state.t[-1]
    print(f'SIGKILL after {n} steps at 200 Hz: {lost:.3f} s of state lost, '
          f"{len(log.state)} of {pub.sent['state']} kept, file {rec.output.stat().st_size} bytes")
    assert 0.0 <= lost <= 1.0


def test_stop_on_plant_exit(run):
    rec, pub = run()
    pub.wait_matched()
    pub.publish_design()
    for k in range(20):
        pub.publish_step(k)
        pub.spin(0.005)
    pub.spin(0.5)
    pub.node.destroy_publisher(pub.pubs.pop('state'))
    assert rec.wait(15.0) == 0, rec.stderr()
    log = read_run(rec.output)
    assert not log.truncated and len(log.state) == 20
    assert 'has no publisher any more' in rec.stderr()


@pytest.mark.parametrize('where', ['under_file', 'disk_full'])
def test_unwritable_output_exits_2(run, tmp_path, where):
    if where == 'under_file':
        (tmp_path / 'blocker').write_text('a file, not a directory')
        output = tmp_path / 'blocker' / 'run.mcap'
        expected = f"cannot write {output}: {tmp_path / 'blocker'} exists and is not a directory"
    else:
        if not os.path.exists('/dev/full'):
            pytest.skip('no /dev/full')
        output = Path('/dev/full')
        expected = 'cannot write /dev/full: No space left on device'
    rec, _ = run(output=output, publisher=False)
    assert rec.wait(20.0) == 2
    lines = [line for line in rec.stderr().splitlines() if line.strip()]
    assert lines == [f'recorder: {expected}']


@pytest.mark.parametrize('param, expected', [
    ('flush_period:=100.0', 'flush_period must be within [0.01, 10], got 100.0'),
    ('stop_on_plant_exit:=maybe', "Trying to set parameter 'stop_on_plant_exit' to 'maybe'"),
])
def test_bad_parameter_exits_2_with_one_line(run, param, expected):
    rec, _ = run(param, publisher=False)
    assert rec.wait(20.0) == 2
    lines = [line for line in rec.stderr().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f'recorder: invalid parameter: {expected}'), \
        lines


def test_write_error_during_run_is_reported_once(run):
    """Let a file size limit (RLIMIT_FSIZE, EFBIG) stand in for a disk filling up mid-run."""
    rec, pub = run('stop_on_plant_exit:=false', max_file_size=40_000)
    pub.wait_matched()
    pub.publish_design()
    pub.publish_for(2.5, rate=200.0)
    assert rec.proc.poll() is None, 'the recorder must keep running after a write error'
    assert rec.stop(signal.SIGINT) == 1
    err = rec.stderr()
    assert err.count(f'cannot write {rec.output}: File too large; recording stopped') == 1, err
    assert 'Traceback' not in err and 'FAILED, partial' in err
    with pytest.warns(TruncatedRunWarning):
        log = read_run(rec.output)
    assert 0 < len(log.state) < pub.sent['state'] and rec.output.stat().st_size <= 40_000


def test_namespace_and_extra_topic_from_graph(run):
    rec, pub = run('topics:=["state", "design", "extra"]', namespace='/robot1')
    extra = pub.node.create_publisher(String, 'extra', 10)
    pub.pubs = {t: pub.pubs[t] for t in ('state', 'design')}
    pub.wait_matched()
    deadline = time.monotonic() + 20.0
    while extra.get_subscription_count() == 0 and time.monotonic() < deadline:
        pub.spin(0.05)
    pub.publish_design()
    for k in range(10):
        pub.publish_step(k)
        extra.publish(String(data=f'm{k}'))
        pub.spin(0.01)
    pub.spin(0.5)
    assert rec.stop() == 0, rec.stderr()
    log = read_run(rec.output)
    assert log.types['/robot1/extra'] == 'std_msgs/msg/String'
    assert log.counts() == {'/robot1/state': 10, '/robot1/design': 1, '/robot1/extra': 10}
    assert len(log.state) == 10 and log.design == DESIGN


def test_a_burst_of_design_records_is_recorded_in_full(run):
    """
    Every record of a burst reaches the file (the recorder's reader: protocol.RECORD_QOS).

    50 records published back to back by a writer with the controller's QoS (DESIGN_QOS): a
    recorder whose reader kept 1 recorded 2 of them, and a lockstep run's inputs were then
    governed by records the file did not hold.
    """
    from ptstab_ros.protocol import DESIGN_QOS
    rec, pub = run('stop_on_plant_exit:=false')
    pub.node.destroy_publisher(pub.pubs['design'])
    pub.pubs['design'] = pub.node.create_publisher(String, 'design', DESIGN_QOS)
    pub.wait_matched()
    for k in range(50):
        pub.publish_design({**DESIGN, 'burst': k})
    pub.spin(1.0)
    assert rec.stop(signal.SIGINT) == 0, rec.stderr()
    log = read_run(rec.output)
    assert [d.design.get('burst') for d in log.designs] == list(range(50))


def test_late_recorder_gets_the_history_of_transient_local_publishers(run, domain_id):
    """
    Check that a recorder that matches after the loop began still records it from the first sample.

    The state and status writers use the nodes' QoS (transient local, keep 1000); input and
    /clock stay volatile depth 10 here, so the recorder must adapt its durability per topic:
    a transient-local reader would not match them at all.
    """
    from ptstab_ros.protocol import PUB_QOS
    pub = Publisher(domain_id)
    try:
        for topic in ('state', 'status'):             # the plant's and the controller's QoS
            pub.node.destroy_publisher(pub.pubs[topic])
            pub.pubs[topic] = pub.node.create_publisher(JointState, topic, PUB_QOS)
        pub.publish_design()                     # latched (depth 1) like the controller's
        for k in range(200):                     # before any recorder exists
            pub.publish_step(k)
        rec, _ = run('stop_on_plant_exit:=false', publisher=False)
        pub.wait_matched()
        pub.spin(1.0)                            # the history arrives after the match
        for k in range(200, 210):
            pub.publish_step(k)
        pub.spin(1.0)
        assert rec.stop(signal.SIGINT) == 0, rec.stderr()
    finally:
        pub.close()
    log = read_run(rec.output)
    states = log.state.values[:, 0].tolist()
    assert states == [float(k) for k in range(210)], states[:5]
    assert log.status.column('U1').tolist() == pytest.approx([0.1 * k for k in range(210)])
    counts = rosbags_counts(rec.output)
    assert counts['/input'] == 10 and counts['/clock'] == 10, counts   # volatile: after match


def test_a_plant_known_only_by_its_messages_is_given_time_to_appear_in_the_graph(ros, tmp_path):
    """
    stop_on_plant_exit: 1 s without a publisher of state once the graph showed one; 10 s if not.

    The recorder's logic in process, on a domain of its own (no publisher of state): a plant
    known only from recorded messages (the controller's inputs reached the file before this
    recorder's discovery showed the plant: a realtime launch was finished 1 s in, with no
    state recorded) is not taken for gone after 1 s.
    """
    import time
    from ptstab_ros import recorder as R
    from rclpy.parameter import Parameter
    node = R.RecorderNode(context=ros.context, parameter_overrides=[
        Parameter('output', value=str(tmp_path / 'run.mcap'))])
    try:
        for in_graph, quiet_s, gone in ((False, 2.0, False), (False, R._PLANT_UNSEEN_S + 1, True),
                                        (True, R._PLANT_GONE_S + 0.5, True),
                                        (True, R._PLANT_GONE_S - 0.5, False)):
            node.finished = R.Future()
            node._plant_seen, node._plant_in_graph = True, in_graph
            node._plant_last_seen = time.monotonic() - quiet_s
            node._watch_graph()
            assert node.finished.done() == gone, (in_graph, quiet_s)
    finally:
        node._writer.abort()
        node.destroy_node()
