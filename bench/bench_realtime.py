# SPDX-License-Identifier: Apache-2.0
"""
Realtime mode at 500 Hz for 30 s: control-period jitter (p50/p99) and missed deadlines.

Plant (realtime, dt = 2 ms, wall-clock timer), controller and recorder as three processes on
the paper example; the recorded MCAP gives, per sample k,
- the period: the recorder's receive time of x_k minus that of x_(k-1) (the plant's tick
  period as it reaches the other processes; the stamps are on the plant's t_0 + k dt grid,
  a late tick integrates the periods it missed: `late` in the plant's summary);
- the controller's answer time: receive time of u_k - receive time of x_k at the recorder;
- a missed deadline: u_k not received before x_(k+1) was published (the plant then holds the
  previous input for that sample).
The run is kept in runs/<name>/ (default bench_realtime-<date>-<time>): run.mcap, summary.md
and summary.json (this table), run.png (||x(t)||, u(t), gamma_bar(t) from the recording).
Run: .venv/bin/python bench/bench_realtime.py [--seconds 30] [--dt 0.002] [--out runs]
"""
from __future__ import annotations

import argparse
from datetime import datetime
import json
from pathlib import Path
import subprocess
import sys
import time

import ptstab_ros  # noqa: F401  (first: single-threaded BLAS before numpy loads)
import numpy as np  # noqa: I100  (after ptstab_ros on purpose: see there)
from ptstab_ros.cli import default_params_file
from ptstab_ros.mcap_reader import read_run
from ptstab_ros.processes import allocate_domain, executable_command, node_env, stop
from ptstab_ros.run_loader import stamps_ns


def run(seconds: float, dt: float, run_dir: Path, sample_time: float = 0.0) -> dict:
    params = default_params_file()
    domain, lock = allocate_domain(range(140, 160))
    mcap = run_dir / 'run.mcap'
    env = node_env(domain, {'ROS_LOG_DIR': str(run_dir / 'ros_log')})
    base = ['--ros-args', '--params-file', params]
    procs = {}
    try:
        procs['recorder'] = subprocess.Popen(
            executable_command('recorder', env) + base + ['-p', f'output:={mcap}'],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        controller_log = run_dir / 'controller.log'
        with open(controller_log, 'w') as fh:
            procs['controller'] = subprocess.Popen(
                executable_command('controller', env) + base
                + ['-p', f'sample_time:={sample_time}'], env=env, stdout=fh,
                stderr=subprocess.STDOUT)
        # the controller's design (a certified one takes longer) before the plant's clock starts
        deadline = time.monotonic() + 120.0
        while 'configured' not in controller_log.read_text() and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(2.0)   # discovery
        procs['plant'] = subprocess.Popen(
            executable_command('plant', env) + base + [
                '-p', 'mode:=realtime', '-p', f'dt:={dt}', '-p', f'stop_time:={seconds}'],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        _, plant_log = procs['plant'].communicate(timeout=seconds + 60)
        procs['recorder'].wait(30)
    finally:
        for p in procs.values():
            stop(p)
    log = read_run(mcap)
    state_ns = stamps_ns(log.raw[log.topic('state')])
    state_log = np.array([t for t, _ in log.raw[log.topic('state')]], dtype=np.int64)
    input_ns = stamps_ns(log.raw[log.topic('input')])
    input_log = np.array([t for t, _ in log.raw[log.topic('input')]], dtype=np.int64)
    import os
    os.close(lock)
    # skip the first second (discovery of the recorder, first answers)
    keep = state_ns >= state_ns[0] + 1_000_000_000
    period = np.diff(state_log)[keep[1:]] * 1e-9
    jitter = np.abs(period - dt) * 1e6
    answer = dict(zip(input_ns.tolist(), input_log.tolist()))
    latency, missed = [], 0
    ks = np.nonzero(keep)[0]
    for k in ks[:-1]:
        got = answer.get(int(state_ns[k]))
        if got is None or got > state_log[k + 1]:
            missed += 1
        if got is not None:
            latency.append((got - state_log[k]) * 1e-3)
    latency = np.array(latency)

    def count(name: str) -> int:
        return int(plant_log.split(f' {name}=')[1].split()[0]) if f' {name}=' in plant_log else -1
    waiting, stale, late = count('waiting'), count('stale'), count('late')
    return {
        'samples': int(ks.size),
        'period_p50_us': float(np.median(period) * 1e6),
        'jitter_p50_us': float(np.median(jitter)),
        'jitter_p99_us': float(np.percentile(jitter, 99)),
        'jitter_max_us': float(np.max(jitter)),
        'answer_p50_us': float(np.median(latency)),
        'answer_p99_us': float(np.percentile(latency, 99)),
        'missed': missed,
        'plant_waiting_ticks': waiting,
        'plant_stale_ticks': stale,
        'plant_late_periods': late,
    }


def table(r: dict, seconds: float, dt: float) -> str:
    return '\n'.join([
        f'realtime, dt = {dt * 1e3:g} ms ({1 / dt:g} Hz), {seconds:g} s, '
        f"{r['samples']} samples after the first second", '',
        '| period p50 [us] | jitter p50 [us] | jitter p99 [us] | jitter max [us] |'
        ' answer p50 [us] | answer p99 [us] | missed deadlines |'
        ' plant periods before the first input | plant periods with a stale input |'
        ' plant periods without a tick (late) |',
        '|---|---|---|---|---|---|---|---|---|---|',
        f"| {r['period_p50_us']:.0f} | {r['jitter_p50_us']:.0f} | {r['jitter_p99_us']:.0f} |"
        f" {r['jitter_max_us']:.0f} | {r['answer_p50_us']:.0f} | {r['answer_p99_us']:.0f} |"
        f" {r['missed']} of {r['samples'] - 1} | {r['plant_waiting_ticks']} |"
        f" {r['plant_stale_ticks']} | {r['plant_late_periods']} |"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seconds', type=float, default=30.0)
    parser.add_argument('--dt', type=float, default=0.002)
    parser.add_argument('--certified', action='store_true',
                        help='controller designed and certified for sample_time = dt')
    parser.add_argument('--out', type=Path, default=Path('runs'),
                        help='directory for the run directory (default: runs)')
    args = parser.parse_args()
    run_dir = args.out / f'bench_realtime-{datetime.now():%Y%m%d-%H%M%S}'
    run_dir.mkdir(parents=True)
    r = run(args.seconds, args.dt, run_dir, args.dt if args.certified else 0.0)
    text = table(r, args.seconds, args.dt)
    print(text)
    from ptstab_ros.check import analyze_run, format_report, plot_checked_run
    check, log, t, u = analyze_run(run_dir / 'run.mcap')
    plot_checked_run(str(run_dir / 'run.png'), log, t, u)
    print(format_report(check.report))
    (run_dir / 'summary.json').write_text(json.dumps(
        {'seconds': args.seconds, 'dt': args.dt, 'certified': args.certified, **r,
         'checks': check.report, 'files': {'mcap': 'run.mcap', 'figure': 'run.png'}},
        indent=1, default=float))
    (run_dir / 'summary.md').write_text(
        f'# Realtime benchmark {run_dir.name}\n\n`bench/bench_realtime.py --seconds '
        f'{args.seconds:g} --dt {args.dt:g}`\n\n{text}\n\n![run](run.png)\n')
    print(f'\nbench_realtime: results in {run_dir}/ (run.mcap, summary.md, summary.json, run.png)')


if __name__ == '__main__':
    sys.exit(main())
