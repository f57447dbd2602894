# SPDX-License-Identifier: Apache-2.0
"""
Design time per class of plant, the n = 64 bench system, and `ptstab reproduce` wall time.

Classes of plant: bench/systems.py.

Run: .venv/bin/python bench/bench_design.py  (medians of 3 runs per class; n = 64 and
reproduce: one run). Targets: chain of 10 integrators <= 10 s, n = 64 <= 10 s, reproduce <= 20 s.

Baselines in the same run: the machine's speed at the kernel that dominates a design (a 64 x 64
real Schur form, median of 200), and for the offline loop that dominates reproduce, one of its
runs with the batched integrator against the law called per stage by scipy's DOP853
(simulate(..., batched=False)), interleaved, medians of 3.
"""
import importlib
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import ptstab_ros  # noqa: F401  (first: single-threaded BLAS before numpy loads)
import numpy as np  # noqa: I100  (after ptstab_ros on purpose: see there)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ptstab_ros.core.design import Ball, Design, design, NestedPLEDesign  # noqa: E402
from ptstab_ros.core.simulate import simulate  # noqa: E402
import scipy.linalg as sla  # noqa: E402, I100
from systems import A_PAPER, B_PAPER, chain_blocks, CLASSES  # noqa: E402

# the module (ptstab_ros.core.design is also the name of the API's function)
design_module = importlib.import_module('ptstab_ros.core.design')

STEPS = ('ple', 'gamma0', 'delta_c', 'T_f', 'run_table', 'total')
# The design's steps, timed from outside: each step's function wrapped in a timer (delta_c is
# the law's certification without the T_f table).
TIMED = {'ple': (design_module, 'NestedPLE'), 'gamma0': (Design, '_gamma0'),
         'certify': (NestedPLEDesign, 'certify'), 'T_f': (NestedPLEDesign, '_psi_table'),
         'run_table': (Design, '_build_run_table'), 'total': (Design, '__init__')}
spent = dict.fromkeys(TIMED, 0.0)


def _timed(step, func):
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return func(*args, **kwargs)
        finally:
            spent[step] += time.perf_counter() - start
    return wrapper


for _step, (_owner, _name) in TIMED.items():
    setattr(_owner, _name, _timed(_step, getattr(_owner, _name)))


def timed_design(**kwargs):
    """Return a design and the seconds of each of its STEPS."""
    for step in spent:
        spent[step] = 0.0
    d = design(**kwargs)
    return d, dict(spent, delta_c=spent['certify'] - spent['T_f'])


def schur_ms(n: int = 64, reps: int = 200) -> float:
    """Median milliseconds of one n x n real Schur form (the machine's LAPACK speed)."""
    M = np.random.default_rng(0).standard_normal((n, n))
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        sla.schur(M, output='real')
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def simulate_table():
    """Print the offline runs of the paper example, D = 2: batched against per stage."""
    d = design(A=A_PAPER, B=B_PAPER, omega=Ball(2.0), gamma0=0.0426)
    x0 = np.array([1.0, -1.0, 1.0, -1.0])
    rows = {}
    for law, dd in (('xie_zhou', d), ('song2017', d.with_law('song2017'))):
        times = {True: [], False: []}
        results = {}
        for _ in range(3):
            for batched in (False, True):
                t0 = time.perf_counter()
                results[batched] = simulate(dd, x0, batched=batched)
                times[batched].append(time.perf_counter() - t0)
        a, b = results[False].metrics, results[True].metrics
        diff = max(abs(a[k] - b[k]) / abs(a[k]) for k in ('u_max', 'E_u', 'U_max', 'E_U'))
        rows[law] = (np.median(times[False]), np.median(times[True]), diff)
    print('| offline run (paper example, D = 2) | per stage [s] | batched [s] | ratio |'
          ' metrics apart (rel.) |')
    print('|---|---|---|---|---|')
    for law, (old, new, diff) in rows.items():
        print(f'| {law} | {old:.2f} | {new:.2f} | {old / new:.2f} | {diff:.1e} |', flush=True)
    print()


def main():
    print(f'machine reference: 64 x 64 real Schur form {schur_ms():.2f} ms (median of 200)')
    print()
    simulate_table()
    print('| plant | n | m | frames | gamma0 | delta_c | T_f | '
          + ' | '.join(f'{k} [s]' for k in STEPS) + ' |')
    print('|---|---|---|---|---|---|---|' + '---|' * len(STEPS))
    cases = [(name, make, 3) for name, make in CLASSES.items()]
    cases.append(('bench system n = 64, m = 16', lambda: chain_blocks(64), 1))
    for name, make, reps in cases:
        A, B = make()
        rows = []
        for _ in range(reps):
            d, seconds = timed_design(A=A, B=B, omega=Ball(1.0))
            rows.append([seconds[k] for k in STEPS])
        med = np.median(np.array(rows), axis=0)
        frames = 'homogeneous' if d.ple.homogeneous else 'staircase + critical'
        print(f'| {name} | {d.n} | {d.m} | {frames} | {d.gamma0:.6g} | {d.delta_c:.6g} | '
              f'{d.T_f:.6g} | ' + ' | '.join(f'{v:.2f}' for v in med) + ' |', flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, '-m', 'ptstab_ros.cli', 'reproduce', '--out', tmp, '--json'],
            check=True,
            capture_output=True,
        )
        wall = time.perf_counter() - t0
    print()
    print('| command | wall time [s] | target [s] |')
    print('|---|---|---|')
    print(
        '| ptstab reproduce (D = 1..4: designs, continuous-time runs of both laws, 3 figures) | '
        f'{wall:.1f} | 20 |'
    )


if __name__ == '__main__':
    main()
