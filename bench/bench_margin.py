# SPDX-License-Identifier: Apache-2.0
"""
`ptstab margin` for the paper example, D = 1..4: its results and wall times, and the LP part alone.

Run: .venv/bin/python bench/bench_margin.py   (one run per D, sequential; targets: D = 1 in
60 s, the LP part in 10 s)
"""
import json
import subprocess
import sys
import time

import ptstab_ros  # noqa: F401  (first: single-threaded BLAS before numpy loads)
import numpy as np  # noqa: I100  (after ptstab_ros on purpose: see there)
from ptstab_ros.cli import default_params_file
from ptstab_ros.core.conservatism import time_optimal
from ptstab_ros.core.params import load_params_file, spec_from_params


def main():
    rows = []
    for D in (1, 2, 3, 4):
        x0 = ','.join(f'{v:g}' for v in (D / 2) * np.array([1.0, -1.0, 1.0, -1.0]))
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, '-m', 'ptstab_ros.cli', 'margin', '--D', str(D),
                            '--x0', x0, '--json'], check=True, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        rows.append((D, json.loads(r.stdout), wall))
    spec = spec_from_params(load_params_file(default_params_file()))
    A, B = np.asarray(spec.A), np.asarray(spec.B)

    print('| D | T_certified (T_f) | T_theorem2 | T (design) | T_observed | worst point | '
          'T_optimal, worst point | T_optimal_x0 | T_certified / T_observed | '
          'T_observed / T_optimal | wall time [s] |')
    print('|---|---|---|---|---|---|---|---|---|---|---|')
    for D, o, wall in rows:
        worst = ', '.join(f'{v:.3f}' for v in o['worst_point'])
        print(f"| {D} | {o['T_certified']:.2f} | {o['T_theorem2']:.2f} | {o['T']:g} | "
              f"{o['T_observed']:.2f} ({o['points']} points) | ({worst}) | "
              f"[{o['T_optimal']:.4f}, {o['T_optimal_upper']:.4f}] | "
              f"[{o['T_optimal_x0']:.4f}, {o['T_optimal_x0_upper']:.4f}] | "
              f"{o['ratios']['certified_observed']:.2f} | {o['ratios']['observed_optimal']:.2f} | "
              f'{wall:.1f} |')
    print()
    print(
        '| LP part (D = 1): time-optimal bracket, 1000 ZOH steps | wall time [s] | LPs | target '
        '[s] |'
    )
    print('|---|---|---|---|')
    o = rows[0][1]
    total = 0.0
    for name, x in (
        ('worst point', o['worst_point']),
        ('x0 = (0.5, -0.5, 0.5, -0.5)', [0.5, -0.5, 0.5, -0.5]),
    ):
        t0 = time.perf_counter()
        opt = time_optimal(A, B, 1.0, x, epsilon=o['epsilon'], steps=o['optimal_steps'])
        wall = time.perf_counter() - t0
        total += wall
        print(f'| {name}: [{opt.lower:.6f}, {opt.upper:.6f}] | {wall:.2f} | {opt.lps} | |')
    print(f'| both | {total:.2f} | | 10 |')


if __name__ == '__main__':
    main()
