# SPDX-License-Identifier: Apache-2.0
"""
Cost of the certificate on top of the design, and the certified loop per sample time.

Table 1 (always): the paper example (n = 4), the plain design (the baseline, measured in the
same run, interleaved) against `certified_design` at each sample time (0: continuous time),
medians of --repeat runs; 'on top' = certified - plain.
Table 2 (--loop): plant, controller and recorder in lockstep (`make demo`'s run) with the
design certified for each dt, checked by `ptstab check`: eta, T_c, gamma_c, certified and
observed ||x(T)||/||x(0)||, the loop's own time (first to last state in the recording) and
the whole run's wall time (start-up, design and check included).
Run: .venv/bin/python bench/bench_certificate.py [--repeat 3] [--loop] [--out runs]
     [--sample-times 0 0.001 0.002 0.005 0.01 0.02]
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import statistics
import sys
import tempfile
import time

import ptstab_ros  # noqa: F401  (first: single-threaded BLAS before numpy loads)
import numpy as np  # noqa: I100  (after ptstab_ros on purpose: see there)
from ptstab_ros.cli import default_params_file
from ptstab_ros.core.certificate import certified_design
from ptstab_ros.core.design import Design
from ptstab_ros.core.params import load_params_file, spec_from_params
import yaml

SAMPLE_TIMES = (0.0, 0.001, 0.002, 0.005, 0.01, 0.02)


def cost_table(repeat: int, sample_times=SAMPLE_TIMES) -> str:
    spec = spec_from_params(load_params_file(default_params_file()))
    rows = []
    for dt in sample_times:
        plain, cert = [], []
        for _ in range(repeat):
            start = time.perf_counter()
            Design(spec)
            plain.append(time.perf_counter() - start)
            start = time.perf_counter()
            d, c = certified_design(spec, dt)
            cert.append(time.perf_counter() - start)
        p, q = statistics.median(plain), statistics.median(cert)
        rows.append(f'| {dt * 1e3:g} | {p:.2f} | {q:.2f} | {q - p:.2f} | {d.T_c:g} |'
                    f' {d.gamma_c:.4g} | {c.epsilon_certified:.3g} |')
    return '\n'.join([
        '| dt [ms] (0: continuous) | design [s] | certified design [s] | on top [s] | T_c |'
        ' gamma_c | certified epsilon |', '|---|---|---|---|---|---|---|', *rows])


def loop_table(out: Path, sample_times=SAMPLE_TIMES[1:]) -> str:
    from ptstab_ros.demo import run_demo
    from ptstab_ros.mcap_reader import read_run
    data = yaml.safe_load(Path(default_params_file()).read_text())
    rows = []
    for dt in sample_times:
        data['/**']['ros__parameters'].update(dt=dt, sample_time=dt)
        params = out / f'paper_dt{dt:g}.yaml'
        params.write_text(yaml.safe_dump(data))
        run_dir, ok = run_demo(out, f'certified_dt{dt:g}', str(params))
        summary = json.loads((run_dir / 'summary.json').read_text())
        checks = summary['checks']
        raw = read_run(run_dir / 'run.mcap')
        states = raw.raw[raw.topic('state')]
        loop = (states[-1][0] - states[0][0]) * 1e-9
        d = checks['design']
        rows.append(f"| {dt * 1e3:g} | {d['eta']:g} | {d['T_c']:g} | {d['gamma_c']:.4g} |"
                    f" {checks['certificate']['epsilon_certified']:.3g} |"
                    f" {checks['convergence']['x_T_rel']:.3g} | {len(states)} | {loop:.1f} |"
                    f" {summary['wall_time_s']:.1f} | {'yes' if ok else 'NO'} |")
    return '\n'.join([
        '| dt [ms] | eta | T_c [s] | gamma_c | certified epsilon | observed'
        ' \\|\\|x(T)\\|\\|/\\|\\|x(0)\\|\\| | states | loop [s] | wall [s] | all claims |',
        '|---|---|---|---|---|---|---|---|---|---|', *rows])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--loop', action='store_true', help='also the ROS loop per dt')
    parser.add_argument('--out', type=Path, default=None,
                        help='directory for the loop runs (default: a temporary one)')
    parser.add_argument('--sample-times', type=float, nargs='+', default=list(SAMPLE_TIMES),
                        help='sample times [s] (0: continuous time; the loop skips 0)')
    args = parser.parse_args()
    print(f'bench_certificate: paper example, n = 4, medians of {args.repeat}')
    print(cost_table(args.repeat, args.sample_times))
    if args.loop:
        out = args.out or Path(tempfile.mkdtemp(prefix='bench_certificate-'))
        out.mkdir(parents=True, exist_ok=True)
        print()
        print(loop_table(out, [dt for dt in args.sample_times if dt > 0]))
    return 0


if __name__ == '__main__':
    np.seterr(all='ignore')
    sys.exit(main())
