# SPDX-License-Identifier: Apache-2.0
"""
Per-step law evaluation (t, x) -> u: precomputed run stage vs solving the PLEs every step.

Run: make bench (or .venv/bin/python bench/bench_law.py). Prints a Markdown table.
Both are timed in the same process, interleaved in batches, so machine noise hits both.
"""
from pathlib import Path
import sys
import time

import ptstab_ros  # noqa: F401  (first: single-threaded BLAS before numpy loads)
import numpy as np  # noqa: I100  (after ptstab_ros on purpose: see there)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ptstab_ros.core.design import Ball, design  # noqa: E402
from ptstab_ros.core.laws import make_law, naive_law  # noqa: E402
from systems import chain_blocks  # noqa: E402


def timings(fn, ts, xs):
    out = np.empty(len(ts))
    for i, (t, x) in enumerate(zip(ts, xs)):
        t0 = time.perf_counter_ns()
        fn(t, x)
        out[i] = time.perf_counter_ns() - t0
    return out / 1e3


def main():
    rows = []
    for n, fast_calls, naive_calls in ((4, 20000, 400), (16, 10000, 100), (64, 3000, 20)):
        A, B = chain_blocks(n)
        t0 = time.perf_counter()
        d = design(A=A, B=B, omega=Ball(1.0))
        t_design = time.perf_counter() - t0
        law, naive = make_law(d), naive_law(d)
        rng = np.random.default_rng(0)
        fast_t, naive_t = [], []
        for _ in range(5):   # interleaved batches
            ts = rng.uniform(0.0, d.T + 1.0, fast_calls // 5)
            xs = rng.standard_normal((ts.size, n)) * 1e-2
            fast_t.append(timings(law, ts, xs))
            ts = rng.uniform(0.0, d.T + 1.0, naive_calls // 5)
            xs = rng.standard_normal((ts.size, n)) * 1e-2
            naive_t.append(timings(naive, ts, xs))
        f, s = np.concatenate(fast_t), np.concatenate(naive_t)
        # accuracy of what the run stage evaluates: table gain vs a fresh solve of the gain,
        # formed in the PLE's frame (NestedPLE.gain; B^T P from the system-coordinate P
        # carries that P's rounding: 1.4e-10 for the n = 16 plant at gamma_c)
        err = 0.0
        for t in np.linspace(0.0, d.T_c, 41):
            exact = d.ple.gain(d.gamma_of_t(t))
            err = max(err, np.linalg.norm(law.gain(t) - exact) / np.linalg.norm(exact))
        rows.append(
            (
                n,
                d.m,
                np.median(f),
                np.percentile(f, 99),
                np.median(s),
                np.percentile(s, 99),
                np.median(s) / np.median(f),
                err,
                t_design,
            )
        )
    print('| n | m | run stage median [us] | p99 [us] | naive median [us] | naive p99 [us] |'
          ' speed-up (medians) | max rel. gain error vs fresh solve | design time [s] |')
    print('|---|---|---|---|---|---|---|---|---|')
    for r in rows:
        print(
            f'| {r[0]} | {r[1]} | {r[2]:.1f} | {r[3]:.1f} | {r[4]:.0f} | {r[5]:.0f} | {r[6]:.0f}x '
            '|'
            f' {r[7]:.1e} | {r[8]:.1f} |'
        )


if __name__ == '__main__':
    main()
