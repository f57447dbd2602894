# SPDX-License-Identifier: Apache-2.0
"""
Lock-step loop rate: bare rclpy ping-pong vs the plant against an echo controller.

Both use the plant's message types and QoS: sensor_msgs/JointState with n positions one way,
JointState with one effort back, reliable keep-last 10, between two processes on
localhost. Prints a Markdown table with the median of --runs runs. The bare ping-pong runs
twice: with rclpy's SingleThreadedExecutor on both sides (the baseline), and with the
package's own wait loop (ptstab_ros.spinning.Dispatcher, which the plant, controller and
recorder run) on both sides.

    python bench/bench_pingpong.py [--round-trips 5000] [--runs 3]
    python bench/bench_pingpong.py --controller config/paper_example.yaml

``--controller PARAMS`` adds a row for the plant against the real ``controller``
executable started with that parameter file (the plant gets the same file).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import re
import statistics
import sys
import time

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / 'test'))

import rosproc  # noqa: E402

N_STATES = 4
ECHO = [sys.executable, __file__, '--role', 'echo']
PAPER = REPO / 'config' / 'paper_example.yaml'


def qos():
    from ptstab_ros.protocol import PEER_QOS as QOS
    return QOS


def echo(sub_topic: str, pub_topic: str, dispatcher: bool = False) -> None:
    """Answer each JointState on `sub_topic` with effort [0.0], same stamp, on `pub_topic`."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import JointState

    from ptstab_ros import spinning
    if dispatcher:
        spinning.init()
    else:
        rclpy.init()
    node = rclpy.create_node('bench_echo')
    answer = JointState(name=['u1'], effort=[0.0])
    pub = node.create_publisher(JointState, pub_topic, qos())

    def on_msg(msg: JointState) -> None:
        answer.header.stamp = msg.header.stamp
        pub.publish(answer)

    node.create_subscription(JointState, sub_topic, on_msg, qos())
    try:
        if dispatcher:
            spinning.spin(node)
        else:
            rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def ping(round_trips: int, env: dict[str, str], dispatcher: bool = False) -> float:
    """Round trips/s of this process against an echo subprocess (callback-driven)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from ptstab_ros.spinning import Dispatcher
    context = Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    node = rclpy.create_node('bench_ping', context=context)
    msg = JointState(name=[f'x{i + 1}' for i in range(N_STATES)], position=[0.0] * N_STATES)
    pub = node.create_publisher(JointState, 'ping', qos())
    state = {'k': 0, 't0': 0.0, 't1': 0.0, 'last': time.monotonic()}

    def send() -> None:
        msg.header.stamp.nanosec = state['k']
        pub.publish(msg)
        state['last'] = time.monotonic()

    def on_pong(answer: JointState) -> None:
        if answer.header.stamp.nanosec != state['k']:
            return
        if state['k'] == 0:
            state['t0'] = time.monotonic()
        state['k'] += 1
        if state['k'] > round_trips:
            state['t1'] = time.monotonic()
            return
        send()

    def resend() -> None:
        if not state['t1'] and time.monotonic() - state['last'] > 0.5:
            send()   # first ping lost before the echo's publisher matched

    sub = node.create_subscription(JointState, 'pong', on_pong, qos())
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    loop = Dispatcher(node, executor) if dispatcher else None
    command = ECHO + (['--dispatcher'] if dispatcher else [])
    with rosproc.NodeProcess(command, ['ping', 'pong'], env) as proc:
        deadline = time.monotonic() + 60
        while not (pub.get_subscription_count() and sub.get_publisher_count()):
            executor.spin_once(timeout_sec=0.05)
            assert time.monotonic() < deadline, proc.output()
        node.create_timer(0.25, resend)
        send()
        while not state['t1']:
            if loop is not None:
                loop.spin_once(lambda: bool(state['t1']))
            else:
                executor.spin_once()
            assert time.monotonic() < deadline, proc.output()
    if loop is not None:
        loop.destroy()
    executor.shutdown()
    node.destroy_node()
    context.try_shutdown()
    return round_trips / (state['t1'] - state['t0'])


def plant_rate(round_trips: int, env: dict[str, str],
               controller_params: Path | None = None) -> float:
    """Lock-step steps/s of the plant against an echo (or the real controller)."""
    dt = 0.001
    params = controller_params or PAPER
    plant_args = ['--ros-args', '--params-file', str(params), '-p', 'mode:=lockstep',
                  '-p', f'dt:={dt}', '-p', f'stop_time:={round_trips * dt}']
    if controller_params is None:
        peer = rosproc.NodeProcess(ECHO + ['--dispatcher'], ['state', 'input'], env)
    else:
        peer = rosproc.NodeProcess('controller', plant_args, env)
    with peer, rosproc.NodeProcess('plant', plant_args, env) as plant:
        code = plant.wait(timeout=120 + 0.01 * round_trips)
        assert code == 0, plant.output() + peer.output()
        log = plant.stderr()
    match = re.search(r'plant summary: steps=(\d+) .* steps_per_s=(\d+)', log)
    assert match and int(match.group(1)) == round_trips, log
    return float(match.group(2))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--round-trips', type=int, default=5000)
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--controller', type=Path, metavar='PARAMS',
                        help='also run the plant against `controller` with this params file')
    parser.add_argument('--role', choices=['bench', 'echo'], default='bench',
                        help=argparse.SUPPRESS)
    parser.add_argument('--dispatcher', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('topics', nargs='*', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == 'echo':
        echo(args.topics[0], args.topics[1], args.dispatcher)
        return 0

    domain = rosproc.allocate_domain_id()
    env = rosproc.child_env(domain)
    rows = [('bare rclpy ping-pong, SingleThreadedExecutor (round trips/s)',
             lambda: ping(args.round_trips, env)),
            ('bare rclpy ping-pong, spinning.Dispatcher (round trips/s)',
             lambda: ping(args.round_trips, env, dispatcher=True)),
            ('plant lockstep vs echo controller on the Dispatcher (steps/s)',
             lambda: plant_rate(args.round_trips, env))]
    if args.controller:
        rows.append((f'plant lockstep vs controller {args.controller.name} (steps/s)',
                     lambda: plant_rate(args.round_trips, env, args.controller.resolve())))
    # Interleaved, so that load from other processes hits all rows alike.
    runs: list[list[float]] = [[] for _ in rows]
    for _ in range(args.runs):
        for i, (_label, measure) in enumerate(rows):
            runs[i].append(measure())
    results = [(label, statistics.median(r), r) for (label, _), r in zip(rows, runs)]
    base = results[0][1]
    print(f'\n{args.round_trips} round trips, median of {args.runs} runs; "vs bare": against '
          'the first row\n')
    print('| loop | rate /s | vs bare | runs |')
    print('| --- | ---: | ---: | --- |')
    for label, median, values in results:
        print(f'| {label} | {median:.0f} | {median / base:.0%} | '
              f'{", ".join(f"{v:.0f}" for v in values)} |')
    rosproc.release_domain_id(domain)
    return 0


if __name__ == '__main__':
    sys.exit(main())
