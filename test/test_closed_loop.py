# SPDX-License-Identifier: Apache-2.0
"""
Closed loop over DDS: plant and controller processes on the paper example, lockstep, 1 ms.

Every state, input and status is collected by a test-side subscriber and held against the
offline sampled-loop simulation of the same design (ptstab_ros.core.simulate).
"""
from __future__ import annotations

import subprocess
import sys
import textwrap
import time

from conftest import PAPER_EXAMPLE
import numpy as np
import pytest
from rosproc import NodeProcess

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration

NS = 1_000_000_000
DT = 1e-3
STOP_TIME = 65.0
RUN_TIMEOUT = 600.0
PINGPONG_ROUND_TRIPS = 3000

# A bare rclpy ping-pong between two processes with the loop's message types and QoS: the
# ceiling for a lockstep loop on this machine, measured in the same run for comparison.
_PINGPONG = textwrap.dedent("""
    import array, sys, time
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import JointState
    from ptstab_ros.protocol import PEER_QOS as QOS
    role, count = sys.argv[1], int(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node('pingpong_' + role)
    if role == 'echo':
        pub = node.create_publisher(JointState, 'pong', QOS)
        answer = JointState(name=['u1'], effort=array.array('d', [0.0]))
        def on_ping(msg):
            answer.header.stamp = msg.header.stamp
            pub.publish(answer)
        node.create_subscription(JointState, 'ping', on_ping, QOS)
        try:
            rclpy.spin(node)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
    else:
        pub = node.create_publisher(JointState, 'ping', QOS)
        ping = JointState(name=['x1', 'x2', 'x3', 'x4'], position=array.array('d', [0.5] * 4))
        done = [0, 0.0]
        def on_pong(msg):
            done[0] += 1
            if done[0] == 1:
                done[1] = time.monotonic()
            ping.header.stamp.nanosec = done[0]
            pub.publish(ping)
        node.create_subscription(JointState, 'pong', on_pong, QOS)
        while pub.get_subscription_count() == 0 or node.count_publishers('pong') == 0:
            rclpy.spin_once(node, timeout_sec=0.05)
        time.sleep(0.5)
        pub.publish(ping)
        while done[0] <= count:
            rclpy.spin_once(node, timeout_sec=1.0)
        print(count / (time.monotonic() - done[1]))
""")


def pingpong_rate(env: dict[str, str]) -> float:
    """Round trips/s of the bare ping-pong (two child processes)."""
    with NodeProcess([sys.executable, '-c', _PINGPONG, 'echo', '0'], env=env):
        result = subprocess.run([sys.executable, '-c', _PINGPONG, 'ping',
                                 str(PINGPONG_ROUND_TRIPS)], env=env, capture_output=True,
                                text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return float(result.stdout.split()[-1])


class Collector:
    """
    Raw (undecoded) copies of every state, input and status, decoded after the run.

    The run's samples are taken straight from the subscriptions' queues in batches
    (:meth:`run_until`) instead of one executor callback each: a third busy process on this
    2-core machine would otherwise slow the loop it measures. The queues are deep enough for
    the time between two batches.
    """

    BATCH_PERIOD = 0.01

    def __init__(self, ros) -> None:
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, depth=10000)
        self.JointState = JointState
        self.raw: dict[str, list[bytes]] = {'state': [], 'input': [], 'status': []}
        self.first_state = self.last_state = 0.0
        self.node = ros.node('closed_loop_collector')
        # The executor is never spun: run_until() takes the samples, the callbacks see none.
        self.subs = {topic: self.node.create_subscription(JointState, topic, lambda _m: None,
                                                          qos, raw=True)
                     for topic in self.raw}

    def drain(self) -> None:
        for topic, sub in self.subs.items():
            store = self.raw[topic]
            before = len(store)
            with sub.handle:
                while (taken := sub.handle.take_message(sub.msg_type, True)) is not None:
                    store.append(taken[0])
            if topic == 'state' and len(store) > before:
                now = time.monotonic()
                if not before:
                    self.first_state = now
                self.last_state = now

    def run_until(self, predicate, timeout: float) -> bool:
        """Take samples every BATCH_PERIOD until predicate() or timeout (no executor)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.drain()
            if predicate():
                return True
            time.sleep(self.BATCH_PERIOD)
        self.drain()
        return predicate()

    def decoded(self, topic: str) -> dict[int, np.ndarray]:
        """Return stamp (ns) -> position (state, status) or effort (input)."""
        from rclpy.serialization import deserialize_message
        out = {}
        for data in self.raw[topic]:
            msg = deserialize_message(data, self.JointState)
            values = msg.effort if topic == 'input' else msg.position
            out[msg.header.stamp.sec * NS + msg.header.stamp.nanosec] = np.array(values)
        return out


@pytest.fixture(scope='module')
def design_and_sim():
    from ptstab_ros.core.design import Design
    from ptstab_ros.core.params import load_params_file, spec_from_params, x0_from_params
    from ptstab_ros.core.simulate import simulate
    params = load_params_file(str(PAPER_EXAMPLE))
    design = Design(spec_from_params(params))
    x0 = x0_from_params(params, design.n)
    return design, x0, simulate(design, x0, dt=DT, t_end=STOP_TIME)


def test_paper_example_lockstep_closed_loop(node_env, ros, design_and_sim, capsys):
    from ptstab_ros.core.simulate import metrics
    design, x0, sim = design_and_sim
    baseline = pingpong_rate(node_env)

    collector = Collector(ros)
    common = ['--ros-args', '--params-file', str(PAPER_EXAMPLE)]
    steps = round(STOP_TIME / DT)
    # The plant first: it waits for the controller, and the collector is matched to it by
    # then, so the first state is not lost to discovery.
    started = time.monotonic()
    with NodeProcess('plant', common + ['-p', f'stop_time:={STOP_TIME}', '-p', f'dt:={DT}'],
                     node_env) as plant:
        assert collector.run_until(lambda: collector.subs['state'].get_publisher_count() > 0,
                                   60.0), plant.output()
        with NodeProcess('controller', common + ['-p', 'use_sim_time:=true'],
                         node_env) as ctl:
            assert collector.run_until(lambda: plant.returncode is not None, RUN_TIMEOUT), \
                'plant did not reach stop_time\n' + plant.output() + ctl.output()
            wall = time.monotonic() - started
            assert plant.returncode == 0, plant.output()
            collector.run_until(lambda: len(collector.raw['input']) >= steps
                                and len(collector.raw['status']) >= steps, 10.0)
            assert ctl.returncode is None, ctl.output()
    loop_rate = (len(collector.raw['state']) - 1) / (collector.last_state
                                                     - collector.first_state)

    states, inputs, statuses = (collector.decoded(k) for k in ('state', 'input', 'status'))
    stamps = np.arange(steps + 1) * round(DT * NS)
    missing = {k: [s for s in stamps[:steps] if s not in d][:5]
               for k, d in (('state', states), ('input', inputs), ('status', statuses))}
    assert not any(missing.values()), f'samples not received (first few): {missing}'
    assert stamps[-1] in states
    t = stamps / NS
    x = np.array([states[s] for s in stamps])
    u = np.array([inputs[s] for s in stamps[:steps]])
    status = np.array([statuses[s] for s in stamps[:steps]])
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(u)) and np.all(np.isfinite(status))
    np.testing.assert_allclose(status[:, 0], t[:steps], rtol=0, atol=1e-12)

    # Every input within the bound; the loop is the offline sampled loop, sample by sample.
    assert np.max(np.abs(u)) <= design.system.u_max
    np.testing.assert_allclose(x, sim.x[:steps + 1], rtol=0, atol=1e-9 * np.linalg.norm(x0))
    np.testing.assert_allclose(u, sim.u[:steps], rtol=0, atol=1e-9)

    # Prescribed time: ||x(T)|| <= 1e-6 ||x(0)||.
    kT = round(design.T / DT)
    assert np.linalg.norm(x[kT]) <= 1e-6 * np.linalg.norm(x0)
    # After T_c the gain is frozen at gamma_c and ||x|| keeps decaying.
    kc = int(np.ceil(design.T_c / DT - 1e-9))
    np.testing.assert_allclose(status[kc:, 1], design.gamma_c, rtol=1e-12)
    assert np.all(status[:kc, 1] < design.gamma_c)
    norms = np.linalg.norm(x, axis=1)
    assert norms[-1] < 1e-3 * norms[kT]
    assert np.all(norms[kT:] <= norms[kT] * (1 + 1e-9))

    # The paper's metrics of the ROS run equal those of the offline simulation.
    ros_metrics = metrics(t[:steps], x[:steps], u, status[:, 4:], design.T,
                          design.system.u_max, True, x[kT])
    for key in ('E_u', 'u_max'):
        assert ros_metrics[key] == pytest.approx(sim.metrics[key], rel=0.01), key

    run = collector.last_state - collector.first_state
    with capsys.disabled():
        print(f'\nclosed loop: {steps} steps, wall {wall:.1f} s (processes started to plant '
              f'exit; loop {run:.1f} s), loop {loop_rate:.0f} steps/s = '
              f'{loop_rate / baseline:.0%} of a bare rclpy ping-pong ({baseline:.0f} round '
              f'trips/s); E_u = {ros_metrics["E_u"]:.6g}, u_max = {ros_metrics["u_max"]:.6g}, '
              f'||x(T)||/||x0|| = {np.linalg.norm(x[kT]) / np.linalg.norm(x0):.3g}')
