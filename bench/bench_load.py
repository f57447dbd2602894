# SPDX-License-Identifier: Apache-2.0
"""
Load at a fixed wall-clock rate: the controller fed states at 1 kHz for 60 s.

The paper example's controller as a node process, a driver node in this process publishing
states stamped with the wall clock at --rate Hz and reading the inputs raw (deep queues on
its side, so that every loss is the controller's). Prints a Markdown table: the rate the
driver kept, answered/missing states, answer latency, the controller's CPU and VmRSS.
The same driver with at most 8 unanswered states (independent of the host's speed) is the
test test/test_load.py.

    python bench/bench_load.py [--rate 1000] [--seconds 60]
"""
from __future__ import annotations

import argparse
from datetime import datetime, timezone
import os
from pathlib import Path
import platform
import sys
import tempfile

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')
REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / 'test'))

import rosproc  # noqa: E402
from test_load import drive, WARM  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--rate', type=float, default=1000.0, help='states per second')
    parser.add_argument('--seconds', type=float, default=60.0, help='duration')
    args = parser.parse_args(argv)
    domain = rosproc.allocate_domain_id()
    try:
        with tempfile.TemporaryDirectory() as tmp, rosproc.RosContext(domain) as ros:
            env = rosproc.child_env(domain, {'ROS_LOG_DIR': str(Path(tmp) / 'ros_log')})
            r = drive(env, ros, int(args.rate * args.seconds), rate=args.rate)
    finally:
        rosproc.release_domain_id(domain)
    when = datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')
    print(f'\n`python bench/bench_load.py --rate {args.rate:g} --seconds {args.seconds:g}`, '
          f'{platform.machine()}, {os.cpu_count()} cores, load average '
          f'{os.getloadavg()[0]:.2f} at the end, {when}\n')
    print('| rate asked | rate kept | states | answered | missing (runs, longest) | duplicate '
          '| stale u = 0 | latency median / p99 / max | controller CPU | VmRSS ready / '
          f'after {WARM} / end |')
    print('|---|---|---|---|---|---|---|---|---|---|')
    print(f'| {args.rate:g} Hz | {r["sent"] / r["elapsed"]:.0f} Hz ({r["skipped"]} slots '
          f'skipped, longest gap {r["max_gap"] * 1e3:.1f} ms) | {r["sent"]} | {r["answered"]} '
          f'| {len(r["missing"])} ({r["lost_runs"]}, {r["longest_lost_run"]}) '
          f'| {len(r["duplicates"])} | {len(r["extra"])} '
          f'| {r["latency_median"]:.2f} / {r["latency_p99"]:.2f} / {r["latency_max"]:.1f} ms '
          f'| {r["cpu"] * 100:.0f} % of a core '
          f'| {r["rss_ready"] / 1024:.1f} / {r["rss_warm"] / 1024:.1f} / '
          f'{r["rss_end"] / 1024:.1f} MB |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
