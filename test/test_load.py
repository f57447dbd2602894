# SPDX-License-Identifier: Apache-2.0
"""
Load: the controller answers every one of 20,000 states, once, without growing.

The states come as fast as the controller answers them, with at most WINDOW unanswered (below
its 100-deep state queue), so the result does not depend on the host's speed. The same driver
at a fixed wall-clock rate (1 kHz for 60 s) is a benchmark: bench/bench_load.py.
Also reports the controller's resident memory (VmRSS) and CPU time over the run, and the
answer latency seen by the test-side publisher. Run with ``-s`` to see the figures.
"""
from __future__ import annotations

import array
from pathlib import Path
import struct
import time

from conftest import PAPER_EXAMPLE
import numpy as np
from peers import NS, Peer, ros_args, wall_stamp_ns
import pytest
from rosproc import NodeProcess

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration

COUNT = 20_000
WINDOW = 8
WARM = 2_000                 # states before the first VmRSS reading: first-use allocations done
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


def drive(node_env, ros, count: int, rate: float | None = None,
          window: int | None = None) -> dict:
    """
    Feed the controller `count` states; return the figures of the run (see the keys).

    Paced at `rate` Hz (wall clock) or with at most `window` unanswered.
    """
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    # stale_timeout well above any pause of this (shared, 2-core) machine: the run is about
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
        period = 1.0 / rate if rate else 0.0
        executor = ros.executor
        start = t0 = time.perf_counter()
        cpu_start = cpu_seconds(pid)
        rss_warm = None
        k = 0
        last_stamp = 0
        skipped = 0
        max_gap = 0.0
        last_publish = start
        while k < count:
            now = time.perf_counter()
            due = start + k * period
            ready = now >= due if rate else k - answered[0] < window
            if ready:
                if rate and now - due > 2 * period:
                    # The driver itself was descheduled: skip the missed slots instead of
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
                if k == WARM:
                    rss_warm = vm_rss_kb(pid)
                executor.spin_once(timeout_sec=0)
            else:
                executor.spin_once(timeout_sec=due - now if rate else 0.05)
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
    # Runs of consecutive unanswered states: a run longer than the QoS depth is one
    # scheduling hiccup of the controller, not a message lost on its own.
    edges = np.flatnonzero(np.diff(np.concatenate([[0], lost.astype(int), [0]])))
    runs = edges[1::2] - edges[::2]
    return {'sent': len(sent), 'elapsed': elapsed, 'skipped': skipped, 'max_gap': max_gap,
            'answered': answered[0], 'missing': missing, 'extra': extra,
            'duplicates': duplicates, 'latency_median': float(np.median(latency)),
            'latency_p99': float(np.percentile(latency, 99)),
            'latency_max': float(latency.max()), 'cpu': cpu / elapsed, 'rss_ready': rss_ready,
            'rss_warm': rss_warm, 'rss_end': rss_end, 'diag': diag, 'lost_runs': len(runs),
            'longest_lost_run': int(runs.max()) if len(runs) else 0}


def describe(r: dict) -> str:
    return (f'{r["sent"]} states in {r["elapsed"]:.1f} s ({r["sent"] / r["elapsed"]:.0f} Hz; '
            f'{r["skipped"]} slots skipped, longest gap between states '
            f'{r["max_gap"] * 1e3:.1f} ms), {r["answered"]} answered, {len(r["missing"])} '
            f'missing (in {r["lost_runs"]} runs, longest {r["longest_lost_run"]}), '
            f'{len(r["duplicates"])} duplicate, {len(r["extra"])} other inputs (stale u = 0); '
            f'latency median {r["latency_median"]:.2f} ms, p99 {r["latency_p99"]:.2f} ms, '
            f'max {r["latency_max"]:.1f} ms; controller CPU {r["cpu"] * 100:.0f} % of a core; '
            f'VmRSS ready {r["rss_ready"] / 1024:.1f} MB, after {WARM} states '
            f'{r["rss_warm"] / 1024:.1f} MB, end {r["rss_end"] / 1024:.1f} MB')


def test_controller_answers_every_state_once_without_growing(node_env, ros):
    r = drive(node_env, ros, COUNT, window=WINDOW)
    print(f'\nload (at most {WINDOW} unanswered): {describe(r)}')
    assert not r['missing'], f'{len(r["missing"])} states unanswered, first {r["missing"][:5]}'
    assert not r['duplicates'], r['duplicates'][:5]
    # A stale u = 0 only if the host starved the driver for longer than stale_timeout.
    assert not r['extra'] or r['max_gap'] > STALE_TIMEOUT, (r['extra'][:5], r['max_gap'])
    diag = r['diag']
    assert diag['states'] == diag['inputs'] == str(COUNT), diag
    assert diag['dropped_stamp'] == '0', diag
    assert r['rss_end'] - r['rss_warm'] < RSS_GROWTH_LIMIT_KB, (r['rss_warm'], r['rss_end'])
