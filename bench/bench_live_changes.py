# SPDX-License-Identifier: Apache-2.0
"""
Live design changes during a realtime run: the loop keeps answering while a design builds.

Plant (realtime, dt = 10 ms and 2 ms) and controller as two processes on the paper example;
this process watches ``input`` and, during the run, asks the controller's parameter service
for three design changes one after the other: D to 2 (accepted, pending until ~/start), T to
70 (refused), D back to 1 (accepted). Each build runs in the controller's worker process while
its state subscription keeps answering with the design in force. Printed per run:
- the largest gap between the stamps of consecutive inputs, in sample times (1: every state
  answered), and how many gaps exceed 2 samples;
- the largest gap between the receive times of consecutive inputs, in sample times;
- each request's verdict (success, or the refusal's reason) and how long the call took;
- the plant's periods with a stale input (its input_timeout passed: open loop).
``--plant chain20`` runs the same on a 20-state plant (bench/systems.chain_blocks(20)),
whose builds take far longer than the sample time; with ``--certified`` the controller's
design is certified for the plant's sample time (``sample_time`` = dt), which makes each
20-state build take tens of seconds.
Run: .venv/bin/python bench/bench_live_changes.py [--seconds 20] [--plant paper|chain20]
[--certified]
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import ptstab_ros  # noqa: F401  (first: single-threaded BLAS before numpy loads)
import numpy as np  # noqa: I100  (after ptstab_ros on purpose: see there)
from ptstab_ros.cli import default_params_file
from ptstab_ros.processes import allocate_domain, executable_command, node_env, stop
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from systems import chain_blocks  # noqa: E402,I100

CHANGES = (('D', 2.0), ('T', 70.0), ('D', 1.0))


def params_file(plant: str, directory: Path) -> str:
    """Return the parameters file of the plant (the paper example's, or a 20-state one)."""
    paper = default_params_file()
    if plant == 'paper':
        return paper
    A, B = chain_blocks(20)
    data = yaml.safe_load(Path(paper).read_text())
    for node in data.values():
        p = node['ros__parameters']
        if 'A' in p:
            p.update(A=A.ravel().tolist(), B=B.ravel().tolist(), n=20)
        for key in ('x0',):
            if key in p:
                p[key] = [0.1] * 20
    out = directory / 'chain20.yaml'
    out.write_text(yaml.safe_dump(data))
    return str(out)


def run(seconds: float, dt: float, plant: str, directory: Path, spacing: float,
        certified: bool = False) -> dict:
    import rclpy
    from rclpy.parameter import Parameter
    from rcl_interfaces.srv import SetParameters
    from ptstab_ros.protocol import RECORDER_QOS
    from sensor_msgs.msg import JointState
    params = params_file(plant, directory)
    domain, lock = allocate_domain(range(160, 180))
    env = node_env(domain, {'ROS_LOG_DIR': str(directory / 'ros_log')})
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    base = ['--ros-args', '--params-file', params]
    procs: dict[str, subprocess.Popen] = {}
    rclpy.init()
    node = rclpy.create_node('bench_live_changes')
    received: list[tuple[int, int]] = []     # (stamp ns, receive ns)

    def on_input(msg) -> None:
        received.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                         time.monotonic_ns()))
    states: list[tuple[int, int]] = []

    def on_state(msg) -> None:
        states.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                       time.monotonic_ns()))
    node.create_subscription(JointState, 'input', on_input, RECORDER_QOS)
    node.create_subscription(JointState, 'state', on_state, RECORDER_QOS)
    client = node.create_client(SetParameters, '/controller/set_parameters')
    verdicts = []
    asked_at: list[int] = []
    plant_log = ''
    try:
        log = directory / f'controller-{plant}-{dt:g}.log'
        with open(log, 'w') as fh:
            procs['controller'] = subprocess.Popen(
                executable_command('controller', env) + base
                + (['-p', f'sample_time:={dt}'] if certified else []), env=env, stdout=fh,
                stderr=subprocess.STDOUT)
        launched = time.monotonic()
        deadline = launched + 1800.0
        while 'configured' not in log.read_text() and time.monotonic() < deadline:
            if procs['controller'].poll() is not None:
                raise SystemExit(f'controller ended: {log.read_text()}')
            time.sleep(0.2)
        configured_s = time.monotonic() - launched
        while not client.wait_for_service(timeout_sec=1.0):
            pass
        time.sleep(2.0)   # discovery
        procs['plant'] = subprocess.Popen(
            executable_command('plant', env) + base + [
                '-p', 'mode:=realtime', '-p', f'dt:={dt}', '-p', f'stop_time:={seconds}'],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        start = time.monotonic()
        for k, (name, value) in enumerate(CHANGES):
            while time.monotonic() < start + spacing * (k + 1):
                rclpy.spin_once(node, timeout_sec=0.05)
            request = SetParameters.Request()
            request.parameters = [Parameter(name, value=value).to_parameter_msg()]
            asked = time.monotonic()
            asked_at.append(time.monotonic_ns())
            future = client.call_async(request)
            while not future.done():
                rclpy.spin_once(node, timeout_sec=0.05)
            result = future.result().results[0]
            verdicts.append((f'{name} to {value:g}', result.successful,
                             ' '.join(result.reason.split())[:90], time.monotonic() - asked))
        while procs['plant'].poll() is None:
            rclpy.spin_once(node, timeout_sec=0.05)
        plant_log = procs['plant'].stderr.read()
        for _ in range(20):
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        for p in procs.values():
            stop(p)
        node.destroy_node()
        rclpy.shutdown()
        os.close(lock)
    # Only the inputs answering a state count (after the plant's end the controller goes
    # stale and sends u = 0 stamped now: not an answer).
    state_stamps = np.array(sorted({s for s, _ in states}), dtype=np.int64)
    answered_at = {}
    for stamp, at in received:
        answered_at.setdefault(stamp, at)
    answered = np.array([s in answered_at for s in state_stamps.tolist()])
    k = np.nonzero(answered)[0]
    stamp_gaps = np.diff(k).astype(float)       # states from one answer to the next
    recv = np.array([answered_at[s] for s in state_stamps[k].tolist()], dtype=np.int64)
    dt_ns = dt * 1e9
    recv_gaps = np.diff(recv) / dt_ns
    stamps = state_stamps[k]

    def count(name: str) -> int:
        return int(plant_log.split(f' {name}=')[1].split()[0]) if f' {name}=' in plant_log else -1
    t0 = recv[0] * 1e-9 if recv.size else 0.0
    big = np.nonzero(recv_gaps > 2.0)[0]
    where = ', '.join(f'{recv[k] * 1e-9 - t0:.2f} s ({recv_gaps[k]:.0f})' for k in big[:12])
    # Unanswered states before the first answer (the plant ticks before the controller's
    # subscription matches), after the last (the plant's end), and in between (the loop).
    before = int(k[0]) if k.size else int(answered.size)
    after = int(answered.size - 1 - k[-1]) if k.size else 0
    builds = [line.split(']: ', 1)[-1] for line in log.read_text().splitlines()
              if 'design build (' in line]
    print(f'  {plant} {1 / dt:g} Hz: controller configured {configured_s:.1f} s after its '
          f'launch; {int((~answered).sum())} of {answered.size} states unanswered ({before} '
          f'before the first answer, {after} after the last); received gaps > 2 samples at '
          f'{where or "-"}; requests at '
          f'{", ".join(f"{a * 1e-9 - t0:.2f} s" for a in asked_at)}', flush=True)
    for line in builds:
        print(f'    controller: {line}', flush=True)
    return {'inputs': int(stamps.size), 'unanswered': int((~answered).sum()),
            'unanswered_before_first': before, 'unanswered_after_last': after,
            'max_stamp_gap': float(stamp_gaps.max()) if stamp_gaps.size else float('nan'),
            'stamp_gaps_above_2': int((stamp_gaps > 2.0 + 1e-6).sum()),
            'max_receive_gap': float(recv_gaps.max()) if recv_gaps.size else float('nan'),
            'receive_gaps_above_2': int((recv_gaps > 2.0).sum()),
            'stale_ticks': count('stale'), 'late': count('late'), 'verdicts': verdicts}


def table(rows: list[tuple[str, float, float, dict]]) -> str:
    lines = ['| plant | rate | run [s] | states answered | unanswered |'
             ' largest input gap, stamps [samples] | gaps > 2 samples |'
             ' largest input gap, received [samples] | received gaps > 2 samples |'
             ' plant periods with a stale input |'
             ' verdicts (call time) |',
             '|---|---|---|---|---|---|---|---|---|---|---|']
    for plant, dt, seconds, r in rows:
        verdicts = '; '.join(
            f'{what}: {"accepted" if ok else "refused (" + reason + ")"} ({took:.2f} s)'
            for what, ok, reason, took in r['verdicts'])
        ends = (r['unanswered_before_first'], r['unanswered_after_last'])
        unanswered = (f'{r["unanswered"]} ({ends[0]} before the first answer, {ends[1]} after'
                      ' the last)' if r['unanswered'] else '0')
        lines.append(f'| {plant} | {1 / dt:g} Hz | {seconds:g} | {r["inputs"]} |'
                     f' {unanswered} | {r["max_stamp_gap"]:.0f} | {r["stamp_gaps_above_2"]} |'
                     f' {r["max_receive_gap"]:.1f} | {r["receive_gaps_above_2"]} |'
                     f' {r["stale_ticks"]} | {verdicts} |')
    return '\n'.join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--plant', choices=('paper', 'chain20', 'both'), default='paper')
    parser.add_argument('--rates', default='0.01,0.002', help='sample times in s')
    parser.add_argument('--certified', action='store_true',
                        help="certify the controller's design for the plant's sample time")
    args = parser.parse_args()
    rows = []
    plants = ('paper', 'chain20') if args.plant == 'both' else (args.plant,)
    with tempfile.TemporaryDirectory() as tmp:
        for plant in plants:
            for dt in (float(v) for v in args.rates.split(',')):
                seconds = args.seconds if plant == 'paper' else max(args.seconds, 240.0)
                spacing = seconds / (len(CHANGES) + 1) if plant == 'paper' else 5.0
                r = run(seconds, dt, plant, Path(tmp), spacing, args.certified)
                rows.append((plant, dt, seconds, r))
                print(table(rows[-1:]).splitlines()[-1], flush=True)
    print(table(rows))


if __name__ == '__main__':
    sys.exit(main())
