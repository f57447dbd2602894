# SPDX-License-Identifier: Apache-2.0
"""
Accuracy of P(gamma) over gamma in [1e-6, 1e6]: this implementation vs the naive one.

Reference: the paper's explicit polynomial P(gamma) (Section 4), and S^-T P S^-1 for the
example after a random similarity S with cond(S) = 100. Max relative Frobenius error per
decade, 9 points per decade. Run: .venv/bin/python bench/bench_accuracy.py
"""
from pathlib import Path
import sys

import ptstab_ros  # noqa: F401  (first: single-threaded BLAS before numpy loads)
import numpy as np  # noqa: I100  (after ptstab_ros on purpose: see there)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
from paper_reference import A, B, P_exact  # noqa: E402
from ptstab_ros.core.ple import naive_P, NestedPLE  # noqa: E402
from ptstab_ros.core.system import LinearSystem  # noqa: E402
import scipy.linalg as sla  # noqa: E402


def riccati_unscaled(A, B, g):
    """DESIGN.md's intermediate step: P from the CARE with 2 g X, no scaling, no series."""
    n = A.shape[0]
    X = np.linalg.inv(sla.solve_continuous_lyapunov(A - 0.5 * g * np.eye(n), -B @ B.T))
    return sla.solve_continuous_are(
        A + 0.5 * g * np.eye(n), B, 2 * g * 0.5 * (X + X.T), np.eye(B.shape[1])
    )


def rel(M, E):
    return np.linalg.norm(M - E) / np.linalg.norm(E)


def main():
    rng = np.random.default_rng(5)
    U, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    V, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    S = U @ np.diag(np.logspace(0, -2, 4)) @ V
    Si = np.linalg.inv(S)
    cases = {'paper coordinates': (A, B, lambda g: P_exact(g)),
             'transformed, cond(S) = 100': (S @ A @ Si, S @ B, lambda g: Si.T @ P_exact(g) @ Si)}
    print(
        '| coordinates | decade | this implementation | naive (2 Lyapunov + Y - X) | unscaled '
        'Riccati form |'
    )
    print('|---|---|---|---|---|')
    for name, (Am, Bm, exact) in cases.items():
        ple = NestedPLE(LinearSystem(Am, Bm))
        for lo in range(-6, 6):
            gs = np.logspace(lo, lo + 1, 9)
            errs = []
            for method in (
                ple.P,
                lambda g: naive_P(Am, Bm, g)[0],
                lambda g: riccati_unscaled(Am, Bm, g),
            ):
                e = 0.0
                for g in gs:
                    try:
                        e = max(e, rel(method(g), exact(g)))
                    except (np.linalg.LinAlgError, ValueError):
                        e = np.inf
                errs.append(e)
            print(
                f'| {name} | [1e{lo}, 1e{lo + 1}] | {errs[0]:.1e} | {errs[1]:.1e} | {errs[2]:.1e} '
                '|'
            )


if __name__ == '__main__':
    import warnings
    warnings.simplefilter('ignore')
    main()
