# SPDX-License-Identifier: Apache-2.0
"""
The paper example with the design certified for each sample time: a table per rate.

For dt = 1, 2, 5, 10, 20 ms: the certified design (eta, T_c, gamma_c, certified epsilon), the
offline zero-order-hold loop written as a run file and checked by `ptstab check`'s logic
(observed ||x(T)||/||x(0)||, wall time of design + loop + check), and with ``--dds`` the same
through plant, controller and recorder processes (``ptstab_ros.demo.run_demo``, wall time of
the run). test/test_certified_loop.py asserts the claims (2-20 ms in-process, 1 ms over DDS).

    python bench/bench_certified_loop.py [--dds] [--dt 0.001 --dt 0.02 ...]
"""
from __future__ import annotations

import argparse
import contextlib
import io
import os
from pathlib import Path
import sys
import tempfile
import time

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / 'test'))

import loop_runs  # noqa: E402

SAMPLE_TIMES = (0.001, 0.002, 0.005, 0.01, 0.02)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--dt', type=float, action='append',
                        help=f'sample time(s) in s (default: {", ".join(map(str, SAMPLE_TIMES))})')
    parser.add_argument('--dds', action='store_true',
                        help='also run each rate over DDS (plant, controller, recorder)')
    args = parser.parse_args(argv)
    from ptstab_ros.check import analyze_run
    dds_columns = ' observed (DDS) | DDS wall (s) |' if args.dds else ''
    print('| dt (ms) | eta | T_c (s) | gamma_c | certified eps | observed (offline) | '
          'all hold | offline wall (s) |' + dds_columns)
    print('|---|---|---|---|---|---|---|---|' + ('---|---|' if args.dds else ''))
    with tempfile.TemporaryDirectory() as tmp:
        for dt in args.dt or SAMPLE_TIMES:
            started = time.monotonic()
            run = loop_runs.offline_run(Path(tmp), dt)
            report = analyze_run(run.mcap)[0].report
            wall = time.monotonic() - started
            d, cert = run.design, run.certificate
            row = (f'| {dt * 1e3:g} | {d.eta:g} | {d.T_c:g} | {d.gamma_c:.4g} | '
                   f'{cert.epsilon_certified:.3g} | {report["convergence"]["x_T_rel"]:.3g} | '
                   f'{"yes" if report["all_hold"] else "NO"} | {wall:.1f} |')
            if args.dds:
                started = time.monotonic()
                folder = Path(tmp) / f'dds{dt:g}'
                folder.mkdir()
                with contextlib.redirect_stdout(io.StringIO()):   # the demo's progress
                    dds = loop_runs.record_paper_run(folder, dt)
                conv = dds.summary['checks']['convergence']
                row += (f' {conv["x_T_rel"]:.3g}{"" if dds.all_hold else " (A CLAIM FAILED)"}'
                        f' | {time.monotonic() - started:.1f} |')
            print(row, flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
