# SPDX-License-Identifier: Apache-2.0
"""
Plants of Assumption 1 in general coordinates, for the certificate's independent checks.

A = S J S^-1 with J block diagonal (integrators, undamped oscillators, Jordan blocks on the
imaginary axis, stable real and complex modes) and S a random similarity of a prescribed
condition number (random orthogonal factors around log-spaced singular values), B random:
plants as a user writes them, not graded like an integrator chain. `random5` is the plant
of the expert review quoted in issue 20 (rng seed 7).
"""
import numpy as np


def _block(kind: str, rng) -> np.ndarray:
    if kind == 'zero':
        return np.zeros((1, 1))
    if kind == 'osc':
        w = rng.uniform(0.5, 2.0)
        return np.array([[0.0, w], [-w, 0.0]])
    if kind == 'jordan0':
        return np.array([[0.0, 1.0], [0.0, 0.0]])
    if kind == 'jordan_osc':
        w = rng.uniform(0.5, 2.0)
        R = np.array([[0.0, w], [-w, 0.0]])
        return np.block([[R, np.eye(2)], [np.zeros((2, 2)), R]])
    if kind == 'stable':
        return np.array([[-rng.uniform(0.2, 3.0)]])
    if kind == 'stable_pair':
        a, w = rng.uniform(0.1, 3.0), rng.uniform(0.5, 2.0)
        return np.array([[-a, w], [-w, -a]])
    raise ValueError(kind)


def block_size(kind: str) -> int:
    """Return the number of states of a block of J."""
    return {'zero': 1, 'stable': 1, 'osc': 2, 'jordan0': 2, 'stable_pair': 2,
            'jordan_osc': 4}[kind]


def similarity(n: int, cond: float, rng) -> np.ndarray:
    """Return a random S with cond(S) = cond (2-norm)."""
    U, _ = np.linalg.qr(rng.standard_normal((n, n)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return U @ np.diag(np.geomspace(1.0, 1.0 / cond, n)) @ V.T


def plant(kinds: list[str], m: int, cond: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Return (A, B) = (S J S^-1, random) for the blocks `kinds` of J."""
    rng = np.random.default_rng(seed)
    blocks = [_block(k, rng) for k in kinds]
    n = sum(b.shape[0] for b in blocks)
    J = np.zeros((n, n))
    i = 0
    for b in blocks:
        J[i:i + b.shape[0], i:i + b.shape[0]] = b
        i += b.shape[0]
    S = similarity(n, cond, rng)
    return S @ J @ np.linalg.inv(S), rng.standard_normal((n, m))


def random5() -> tuple[np.ndarray, np.ndarray]:
    """Issue 20's plant: J = blockdiag(0, [[0, 1.5], [-1.5, 0]], -0.4, -2.5), seed 7."""
    J = np.zeros((5, 5))
    J[1, 2], J[2, 1], J[3, 3], J[4, 4] = 1.5, -1.5, -0.4, -2.5
    rng = np.random.default_rng(7)
    S = rng.standard_normal((5, 5)) + 2 * np.eye(5)
    B = rng.standard_normal((5, 1))
    return S @ J @ np.linalg.inv(S), B


# (blocks, m, cond(S), seed): n = 3..8, m = 1..3, Jordan blocks on the imaginary axis included.
CASES = [
    (['zero', 'osc'], 1, 10.0, 1),
    (['jordan0', 'stable'], 1, 100.0, 2),
    (['zero', 'osc', 'stable_pair'], 2, 1e3, 3),
    (['osc', 'jordan0', 'stable'], 1, 30.0, 4),
    (['jordan_osc', 'zero', 'stable'], 2, 10.0, 5),
    (['zero', 'zero', 'osc', 'stable_pair'], 3, 100.0, 6),
    (['jordan0', 'osc', 'stable_pair', 'stable'], 2, 300.0, 7),
    (['zero', 'osc', 'osc', 'stable', 'stable'], 1, 1e3, 8),
]
