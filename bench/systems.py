"""Benchmark plants meeting Assumption 1: the paper's example and n = 16, 64 relatives of it."""
import numpy as np

A_PAPER = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -2, -2.0]])
B_PAPER = np.array([[0], [0], [0], [1.0]])


def chain_blocks(n: int, seed: int = 0):
    """n/4 fourth-order blocks like the paper's (double integrator + a stable complex pair,
    last row [0, 0, -c, -d] with random c, d in [1, 3]), one input each, mixed by a random
    orthogonal change of coordinates: controllability index 4, m = n/4 inputs."""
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
