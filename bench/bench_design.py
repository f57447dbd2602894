# SPDX-License-Identifier: Apache-2.0
"""
Design time per class of plant, the n = 64 bench system, and `ptstab reproduce` wall time.

Classes of plant: bench/systems.py.

Run: .venv/bin/python bench/bench_design.py  (medians of 3 runs per class; n = 64 and
reproduce: one run). Targets: chain of 10 integrators <= 10 s, n = 64 <= 10 s, reproduce <= 20 s,
every plant of Assumption 1 up to n = 20 <= 10 s. `--random` prints only the machine reference
and the table of the seeded random plants of the class (systems.random_class_set: n = 8, 12,
20, m = 1, 2, 3, 5, rotated, similar with cond(S) 10 .. 1e3, badly scaled) and the chain of 20
integrators, one design each with a limit of RANDOM_LIMIT s, the seconds of each phase (the
design's own phase names, Design._enter) and of the continuous certificate
(certificate.certify at sample time 0), or the error the design ended with. `--select TEXT`
(with --random, repeatable) keeps the plants whose name contains one of the TEXTs, e.g.
`--select 'n = 20, m = 1,' --select 'chain'` for the single-input 20-state ones.

Baselines in the same run: the machine's speed at the kernel that dominates a design (a 64 x 64
real Schur form, median of 200), and for the offline loop that dominates reproduce, one of its
runs with the batched integrator against the law called per stage by scipy's DOP853
(simulate(..., batched=False)), interleaved, medians of 3.
"""
import importlib
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

import ptstab_ros  # noqa: F401  (first: single-threaded BLAS before numpy loads)
import numpy as np  # noqa: I100  (after ptstab_ros on purpose: see there)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ptstab_ros.core.certificate import certify  # noqa: E402
from ptstab_ros.core.design import Ball, Design, design, NestedPLEDesign  # noqa: E402
from ptstab_ros.core.simulate import simulate  # noqa: E402
import scipy.linalg as sla  # noqa: E402, I100
from systems import A_PAPER, B_PAPER, chain, chain_blocks, CLASSES, random_class_set  # noqa: E402

# The seeded random plants: one design each, stopped after this many seconds.
RANDOM_LIMIT = 120
# Phases of the random table, named by the first word of the design's phase (Design._enter).
PHASES = ('frames', 'gamma0', 'delta_c', 'T_f', 'run-stage', 'certificate')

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


class _Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise _Timeout()


def phase_times(A, B, limit: float = RANDOM_LIMIT):
    """
    Return (design or None, seconds per PHASES entry, outcome) for one design of (A, B).

    The design's phases are read off Design._enter (called with each phase's name), the
    certificate is certify(design, 0.0) of the design as it is.
    """
    marks = [('inputs', time.perf_counter())]
    original = Design._enter

    def enter(self, step):
        key = next((k for k in PHASES if k in step), 'delta_c' if 'delta_0' in step else step)
        marks.append((key, time.perf_counter()))
        original(self, step)
    Design._enter = enter
    d, outcome = None, 'ok'
    signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, limit)
    try:
        d = design(A=A, B=B, omega=Ball(1.0))
        marks.append(('certificate', time.perf_counter()))
        certify(d, 0.0)
    except _Timeout:
        outcome = f'stopped after {limit:g} s'
    except Exception as exc:  # noqa: B902  (the bench reports every failure and goes on)
        outcome = f'{type(exc).__name__}: {exc}'[:160]
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        Design._enter = original
    marks.append(('end', time.perf_counter()))
    seconds = dict.fromkeys(PHASES, 0.0)
    for (name, start), (_, stop) in zip(marks[:-1], marks[1:]):
        # The input checks (before the frames' phase) count with the frames.
        seconds[name if name in seconds else 'frames'] += stop - start
    return d, seconds, outcome


def random_table(select=()):
    """Print one row per seeded random plant: the seconds of each phase, total, outcome."""
    print('| plant | phase times [s]: ' + ', '.join(PHASES) + ' | total [s] | delta_c |'
          ' cond(P~) | outcome |')
    print('|---|---|---|---|---|---|')
    plants = random_class_set() + [('chain of 20 integrators', *chain(20))]
    for name, A, B in plants:
        if select and not any(text in name for text in select):
            continue
        d, sec, outcome = phase_times(A, B)
        total = sum(sec.values())
        delta = f'{d.delta_c:.6g}' if d is not None else '-'
        cond = f'{d.ple.unit_condition:.2g}' if d is not None else '-'
        print(f'| {name} | ' + ' / '.join(f'{sec[k]:.2f}' for k in PHASES)
              + f' | {total:.2f} | {delta} | {cond} | {outcome} |', flush=True)
    print()


def main():
    args = sys.argv[1:]
    print(f'machine reference: 64 x 64 real Schur form {schur_ms():.2f} ms (median of 200)')
    print()
    if '--random' in args:
        random_table([args[i + 1] for i, a in enumerate(args[:-1]) if a == '--select'])
        return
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
    print()
    random_table()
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
