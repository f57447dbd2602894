# SPDX-License-Identifier: Apache-2.0
"""
P(gamma) for any small (A, B) in 60-digit arithmetic, independent of ptstab_ros.core.

The paper's own construction (eqs. lyap0, lyap00): W = X^-1 and W_Y = Y^-1 from two
Lyapunov equations, P = Y - X. In double precision this loses the digits the package's frames
exist to keep; at 60 digits the subtraction and the inverses are harmless for the plants of
the tests (n <= 8; more digits for larger ones), so it is an oracle for every class.

The Lyapunov equations are solved by Bartels-Stewart on mpmath's complex Schur form (O(n^3)
per solve: a 16-state pair at 100 digits in about a second); `lyap_kronecker`, the same
equation as one linear system of the n(n+1)/2 unknowns (O(n^6)), is the check of that solver
(test/test_mp_reference.py).
"""
import mpmath as mp
import numpy as np

DIGITS = 60


def _lyap(F, C):
    """Solve F W + W F^T = C (real, C symmetric) in mpmath: Bartels-Stewart, complex Schur."""
    n = F.rows
    Q, T = mp.schur(F)   # F = Q T Q^H, T upper triangular
    Ct = Q.H * C * Q
    Z = mp.zeros(n, n)
    # (T Z + Z T^H)_ij = Ct_ij: T_ik = 0 for k < i and conj(T_jk) = 0 for k < j, so Z_ij
    # follows from the Z_kj (k > i) and Z_ik (k > j) already solved.
    for j in range(n - 1, -1, -1):
        for i in range(n - 1, -1, -1):
            acc = Ct[i, j]
            for k in range(i + 1, n):
                acc -= T[i, k] * Z[k, j]
            for k in range(j + 1, n):
                acc -= Z[i, k] * mp.conj(T[j, k])
            Z[i, j] = acc / (T[i, i] + mp.conj(T[j, j]))
    W = Q * Z * Q.H
    R = mp.zeros(n, n)
    for i in range(n):
        for j in range(i, n):
            R[i, j] = R[j, i] = mp.re(W[i, j] + W[j, i]) / 2
    return R


def lyap_kronecker(F, C):
    """Solve F W + W F^T = C in mpmath (Kronecker form over the upper triangle)."""
    n = F.rows
    idx = [(i, j) for i in range(n) for j in range(i, n)]
    pos = {ij: k for k, ij in enumerate(idx)}
    M = mp.zeros(len(idx), len(idx))
    rhs = mp.zeros(len(idx), 1)
    for k, (i, j) in enumerate(idx):
        rhs[k] = C[i, j]
        for q in range(n):
            M[k, pos[tuple(sorted((q, j)))]] += F[i, q]
            M[k, pos[tuple(sorted((i, q)))]] += F[j, q]
    w = mp.lu_solve(M, rhs)
    W = mp.zeros(n, n)
    for k, (i, j) in enumerate(idx):
        W[i, j] = W[j, i] = w[k]
    return W


def P_mp(A: np.ndarray, B: np.ndarray, gamma: float):
    """P(gamma) as an mpmath matrix (DIGITS digits)."""
    with mp.workdps(DIGITS):
        n = A.shape[0]
        A_ = mp.matrix(A.tolist())
        B_ = mp.matrix(B.tolist())
        g = mp.mpf(gamma)
        BB = B_ * B_.T
        X = _lyap(A_ - mp.eye(n) * (g / 2), -BB) ** -1
        Y = _lyap(A_ + BB * X + mp.eye(n) * (g / 2), BB) ** -1
        return Y - X


def gain_mp(A: np.ndarray, B: np.ndarray, gamma: float) -> np.ndarray:
    """B^T P(gamma), formed at DIGITS digits and rounded to double."""
    with mp.workdps(DIGITS):
        K = mp.matrix(B.T.tolist()) * P_mp(A, B, gamma)
        return np.array(K.tolist(), dtype=float)


def metric(P: np.ndarray, P_exact) -> float:
    """||P_exact^-1/2 (P - P_exact) P_exact^-1/2|| (1-norm), evaluated at DIGITS digits."""
    with mp.workdps(DIGITS):
        E = P_exact if isinstance(P_exact, mp.matrix) else mp.matrix(np.asarray(P_exact).tolist())
        C = mp.cholesky(E)
        Ci = C ** -1
        R = Ci * (mp.matrix(P.tolist()) - E) * Ci.T
        return float(mp.mnorm(R, 1))
