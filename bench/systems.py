# SPDX-License-Identifier: Apache-2.0
"""
Plants meeting Assumption 1, one or more per class the package handles.

The paper's example and its n = 16, 64 relatives (chain_blocks), integrator chains, chains
of unequal lengths, Jordan blocks at +-i w, mixed spectra (zero, imaginary, stable),
multi-input, and the same plants after an orthogonal change of coordinates or a similarity
with cond(S) = 1e4 (`rotated`, `scaled`). Shared by bench/ and test/.
"""
import numpy as np
import scipy.linalg as sla

A_PAPER = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -2, -2.0]])
B_PAPER = np.array([[0], [0], [0], [1.0]])


def chain_blocks(n: int, seed: int = 0):
    """
    Return n/4 fourth-order blocks like the paper's, one input each, randomly mixed.

    Each block: a double integrator + a stable complex pair, last row [0, 0, -c, -d] with random
    c, d in [1, 3]; the blocks are mixed by a random orthogonal change of coordinates:
    controllability index 4, m = n/4 inputs.
    """
    if n == 4:
        return A_PAPER.copy(), B_PAPER.copy()
    rng = np.random.default_rng(seed)
    k = n // 4
    A = np.zeros((n, n))
    B = np.zeros((n, k))
    for i in range(k):
        s = slice(4 * i, 4 * i + 4)
        c, d = rng.uniform(1, 3, 2)
        A[s, s] = [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -c, -d]]
        B[4 * i + 3, i] = 1.0
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return Q @ A @ Q.T, Q @ B


def chain(n: int):
    """x_1' = x_2, ..., x_n' = u: A the shift, B = e_n."""
    A = np.eye(n, k=1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    return A, B


def chains(*lengths: int):
    """Decoupled chains of the given lengths, one input each (controllability indices)."""
    parts = [chain(k) for k in lengths]
    return sla.block_diag(*[a for a, _ in parts]), sla.block_diag(*[b for _, b in parts])


def oscillator_jordan(w: float, k: int):
    """
    Return a real Jordan block of size k at +-i w, input on the last state.

    (Repeated imaginary-axis modes.)
    """
    R = np.array([[0.0, w], [-w, 0.0]])
    A = np.kron(np.eye(k), R) + np.kron(np.eye(k, k=1), np.eye(2))
    B = np.zeros((2 * k, 1))
    B[-1, 0] = 1.0
    return A, B


def mixed_single():
    """Double integrator, an oscillator at 2 rad/s and a stable pair -1 +- i, one input."""
    A = sla.block_diag(chain(2)[0], [[0.0, 2.0], [-2.0, 0.0]], [[-1.0, 1.0], [-1.0, -1.0]])
    B = np.zeros((6, 1))
    B[[1, 3, 5], 0] = 1.0
    return A, B


def mixed_multi(n: int = 8, m: int = 2, seed: int = 3):
    """
    Double integrator, oscillator, stable pair and stable reals (n = 8), random B (n x m).

    for n > 8 more of the same blocks at scaled frequencies (n = 20 has three double integrators,
    so it needs m >= 3 for controllability).
    """
    rng = np.random.default_rng(seed)
    base = [chain(2)[0], np.array([[0.0, 1.0], [-1.0, 0.0]]),
            np.array([[-0.5, 2.0], [-2.0, -0.5]]), np.diag([-1.0, -3.0])]
    blocks, size = [], 0
    while size < n:
        blk = base[len(blocks) % len(base)] * (1.0 + 0.1 * (len(blocks) // len(base)))
        blocks.append(blk)
        size += blk.shape[0]
    A = sla.block_diag(*blocks)[:n, :n]
    return A, rng.standard_normal((n, m))


def rotated(A, B, seed: int = 0):
    """(Q A Q^T, Q B) for a random orthogonal Q; returns Q too."""
    n = A.shape[0]
    Q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((n, n)))
    return Q @ A @ Q.T, Q @ B, Q


def scaled(A, B, cond: float = 1e4, seed: int = 0):
    """
    (S A S^-1, S B) for a random S with cond(S) = cond; returns S too.

    A ball of radius D in the old coordinates is the ellipsoid {x : x^T S^-T S^-1 x <= D^2} in the
    new ones.
    """
    n = A.shape[0]
    rng = np.random.default_rng(seed)
    U, _ = np.linalg.qr(rng.standard_normal((n, n)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    S = U @ np.diag(np.logspace(0, -np.log10(cond), n)) @ V
    return S @ A @ np.linalg.inv(S), S @ B, S


CLASSES = {
    'paper example (n = 4)': lambda: (A_PAPER.copy(), B_PAPER.copy()),
    'chain of 10 integrators': lambda: chain(10),
    'chains 4 + 2 (m = 2)': lambda: chains(4, 2),
    'Jordan block at +-1.5i, size 2': lambda: oscillator_jordan(1.5, 2),
    'mixed spectrum (n = 6)': mixed_single,
    'mixed, n = 20, m = 3': lambda: mixed_multi(20, 3),
}


def random_class_plant(n: int, m: int, seed: int, coordinates: str = 'rotated'):
    """
    Return a seeded random plant of Assumption 1 the package was not tuned on, and its name.

    Blocks: a double integrator, an undamped oscillator, a Jordan block of size 2 on the
    imaginary axis (n >= 10), then stable complex pairs with real parts spread over -0.1 .. -3
    (a stable real mode fills an odd n), frequencies random in [0.3, 3]; B random (n x m).
    Coordinates: 'rotated' (random orthogonal), 'similar' (random S, cond(S) drawn from 10 to
    1e3) or 'scaled' (rotated, then the states scaled over three decades). Every eigenvalue has
    geometric multiplicity 1, so a random B of any m >= 1 gives a controllable pair.
    """
    rng = np.random.default_rng(seed)
    w = rng.uniform(0.3, 3.0, n)
    blocks = [chain(2)[0], np.array([[0.0, w[0]], [-w[0], 0.0]])]
    if n >= 10:
        blocks.append(oscillator_jordan(w[1] + 3.0, 2)[0])
    size = sum(b.shape[0] for b in blocks)
    pairs = (n - size) // 2
    for k, re in enumerate(np.linspace(-0.1, -3.0, max(pairs, 1))[:pairs]):
        blocks.append(np.array([[re, w[2 + k]], [-w[2 + k], re]]))
    if (n - size) % 2:
        blocks.append(np.array([[-rng.uniform(0.1, 3.0)]]))
    A0 = sla.block_diag(*blocks)
    B0 = rng.standard_normal((n, m))
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    if coordinates == 'rotated':
        S = Q
        label = 'rotated'
    elif coordinates == 'similar':
        cond = float(10.0 ** rng.uniform(1.0, 3.0))
        V, _ = np.linalg.qr(rng.standard_normal((n, n)))
        S = Q @ np.diag(np.logspace(0.0, -np.log10(cond), n)) @ V
        label = f'cond(S) = {cond:.3g}'
    elif coordinates == 'scaled':
        S = np.diag(np.logspace(0.0, 3.0, n)[rng.permutation(n)]) @ Q
        label = 'rotated, states scaled over 1e3'
    else:
        raise ValueError(f'unknown coordinates {coordinates!r}')
    A = S @ A0 @ np.linalg.inv(S)
    return A, S @ B0, f'random n = {n}, m = {m}, seed {seed} ({label})'


def random_class_set():
    """Return the seeded random plants of the bench: (name, A, B) for n = 8, 12, 20, m = 1..5."""
    out = []
    seed = 100
    for n in (8, 12, 20):
        for m in (1, 2, 3, 5):
            for coordinates in ('rotated', 'similar', 'scaled'):
                A, B, name = random_class_plant(n, m, seed, coordinates)
                out.append((name, A, B))
                seed += 1
    return out
