"""Load: the controller fed states at 1 kHz of wall time for 60 s answers every one.

Also reports the controller's resident memory (VmRSS) and CPU time over the run, and the
answer latency seen by the test-side publisher. Run with ``-s`` to see the figures.
"""
from __future__ import annotations

import array
import struct
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import PAPER_EXAMPLE
from rosproc import NodeProcess
from test_robustness import NS, Peer, ros_args, wall_stamp_ns

RATE = 1000.0
DURATION = 60.0
RSS_GROWTH_LIMIT_KB = 20 * 1024
STALE_TIMEOUT = 5.0
DEEP = 10_000


def vm_rss_kb(pid: int) -> int:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    raise AssertionError(f'no VmRSS for pid {pid}')


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of the process (fields 14 and 15 of /proc/<pid>/stat)."""
    import os
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def cdr_stamp_ns(data: bytes) -> int:
    """header.stamp of a serialized JointState: after the 4-byte CDR encapsulation header."""
    sec, nanosec = struct.unpack_from('<iI', data, 4)
    return sec * NS + nanosec


# Wall-clock timing on a shared 2-core host: in one CI run of this project, with the host in a
# slow phase (a bare ping-pong at half its usual rate, load average above 3), the controller
# was starved for 0.7 s and its 100-deep state queue dropped 8 of 60,000 states. One rerun, as
# ROS 2's own CI retests its timing tests (colcon test --retest-until-pass); a failure of
# both runs fails the suite.
@pytest.mark.flaky(reruns=1, reruns_delay=5)
def test_controller_answers_every_state_at_1khz_for_60s(node_env, ros):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    # stale_timeout well above any pause of this (shared, 2-core) machine: the test is about
    # answering every state, a stale episode would only add u = 0 commands.
    args = ros_args(PAPER_EXAMPLE) + ['-p', f'stale_timeout:={STALE_TIMEOUT}']
    with NodeProcess('controller', args, node_env) as proc:
        peer = Peer(ros, status=False)
        peer.wait_ready(proc, services=False)
        pid = proc.proc.pid
        rss_ready = vm_rss_kb(pid)
        # Raw inputs, stamps read from the CDR bytes: the test must keep up at 1 kHz.
        received: dict[int, float] = {}
        duplicates = []

        sent: dict[int, float] = {}
        answered = [0]

        def on_input(data: bytes) -> None:
            stamp = cdr_stamp_ns(data)
            if stamp in received:
                duplicates.append(stamp)
            received[stamp] = time.perf_counter()
            answered[0] += stamp in sent
        # Deep queues on the test's side, so that every loss is the controller's.
        deep = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST, depth=DEEP)
        peer.node.create_subscription(JointState, 'input', on_input, deep, raw=True)
        state_pub = peer.node.create_publisher(JointState, 'state', deep)
        ros.spin_until(lambda: False, 0.5)       # the new subscription is matched

        msg = JointState()
        msg.name = ['x1', 'x2', 'x3', 'x4']
        rng = np.random.default_rng(7)
        states = rng.uniform(-0.5, 0.5, (997, 4))
        period = 1.0 / RATE
        executor = ros.executor
        start = t0 = time.perf_counter()
        cpu_start = cpu_seconds(pid)
        rss_warm = None
        k = 0
        last_stamp = 0
        skipped = 0
        max_gap = 0.0
        last_publish = start
        while k < RATE * DURATION:
            now = time.perf_counter()
            due = start + k * period
            if now >= due:
                if now - due > 2 * period:
                    # The test itself was descheduled: skip the missed slots instead of
                    # sending them as a burst the controller's queue was never sized for.
                    missed = int((now - due) / period)
                    skipped += missed
                    start += missed * period
                max_gap = max(max_gap, now - last_publish)
                last_publish = now
                stamp = max(wall_stamp_ns(), last_stamp + 1)
                last_stamp = stamp
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, NS)
                msg.position = array.array('d', states[k % len(states)])
                sent[stamp] = time.perf_counter()
                state_pub.publish(msg)
                k += 1
                if k == RATE:                       # after 1 s: first-use allocations done
                    rss_warm = vm_rss_kb(pid)
                executor.spin_once(timeout_sec=0)
            else:
                executor.spin_once(timeout_sec=due - now)
        elapsed = time.perf_counter() - t0
        cpu = cpu_seconds(pid) - cpu_start
        # Reliable delivery repairs a lost sample on the next heartbeat (Fast DDS: 3 s).
        ros.spin_until(lambda: answered[0] >= len(sent), 10.0)
        rss_end = vm_rss_kb(pid)
        assert proc.returncode is None, proc.output()
        assert 'Traceback' not in proc.stderr(), proc.output()
        _, diag = peer.wait_diagnostics(lambda v: True, timeout=5.0)

    missing = sorted(set(sent) - set(received))
    extra = sorted(set(received) - set(sent))
    latency = np.array([received[s] - sent[s] for s in sent if s in received]) * 1e3
    order = sorted(sent)
    lost = np.array([s not in received for s in order])
    # Runs of consecutive unanswered states: a run longer than the QoS depth (10) is one
    # scheduling hiccup of the controller, not a message lost on its own.
    edges = np.flatnonzero(np.diff(np.concatenate([[0], lost.astype(int), [0]])))
    runs = edges[1::2] - edges[::2]
    if len(runs):
        first = sent[order[edges[0]]] - t0
        print(f'\nunanswered: {lost.sum()} in {len(runs)} runs, longest {runs.max()}, '
              f'first at {first:.2f} s; controller states counter {diag["states"]}')
    print(f'\nload: {len(sent)} states in {elapsed:.1f} s ({len(sent) / elapsed:.0f} Hz; '
          f'{skipped} slots skipped, longest gap between states {max_gap * 1e3:.1f} ms), '
          f'{answered[0]} answered, {len(missing)} missing, {len(duplicates)} duplicate, '
          f'{len(extra)} other inputs (stale u = 0); '
          f'latency median {np.median(latency):.2f} ms, p99 {np.percentile(latency, 99):.2f} ms, '
          f'max {latency.max():.1f} ms; controller CPU {cpu / elapsed * 100:.0f} % of a core; '
          f'VmRSS ready {rss_ready / 1024:.1f} MB, after 1 s {rss_warm / 1024:.1f} MB, '
          f'end {rss_end / 1024:.1f} MB')
    assert len(sent) / elapsed >= 0.9 * RATE, 'the test could not publish at 1 kHz'
    assert max_gap < 0.8 * STALE_TIMEOUT, 'the test paused for longer than stale_timeout'
    assert not missing, f'{len(missing)} states unanswered, first {missing[:5]}'
    assert not extra and not duplicates
    assert diag['states'] == diag['inputs'] == str(len(sent)), diag
    assert diag['dropped_stamp'] == '0' and diag['stale_events'] == '0', diag
    assert rss_end - rss_warm < RSS_GROWTH_LIMIT_KB, (rss_warm, rss_end)
