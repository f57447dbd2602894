# SPDX-License-Identifier: Apache-2.0
"""
Closed-form reference for integrator chains, independent of ptstab_ros.core.

For the chain x_1' = x_2, ..., x_n' = u (A = shift, B = e_n) the nested PLEs are homogeneous:
P(gamma) = gamma L P(1) L with L = diag(gamma^(n-1), ..., gamma, 1), so every P(gamma), its
derivative dP/dgamma = sum over entries (1 + e_i + e_j) gamma^(e_i + e_j) P(1)_ij
(e = n-1, ..., 0) and delta(gamma) follow from P(1) alone. P(1) is computed here in
80-digit arithmetic (mpmath) from the paper's eqs. lyap0/lyap00 in Kronecker form, where the
first Gramian is exact: X(1)^-1 = W with W_ij = binomial(p + q, p), p = n-1-i, q = n-1-j,
since e^(A t) e_n has entries t^p / p! and the integral of e^(-t) t^(p+q) is (p+q)!.
The subtraction P = Y - X is harmless at that precision.
"""
from functools import lru_cache
from math import comb

from mp_reference import lyap_kronecker as _lyap
import mpmath as mp
import numpy as np

DIGITS = 80


@lru_cache(maxsize=None)
def _unit(n: int):
    with mp.workdps(DIGITS):
        W = mp.matrix(n, n)
        for i in range(n):
            for j in range(n):
                W[i, j] = comb(2 * n - 2 - i - j, n - 1 - i)
        X = W ** -1
        b = mp.zeros(n, 1)
        b[n - 1] = 1
        BB = b * b.T
        F = mp.matrix(n, n)
        for i in range(n - 1):
            F[i, i + 1] = 1
        F = F + BB * X + mp.eye(n) * mp.mpf('0.5')
        Y = _lyap(F, BB) ** -1
        P = Y - X
        return np.array([[float(P[i, j]) for j in range(n)] for i in range(n)])


def chain(n: int):
    """Return (A, B) of the chain of n integrators."""
    A = np.eye(n, k=1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    return A, B


def P1(n: int) -> np.ndarray:
    """P(1) of the n-chain (80-digit computation, rounded to double)."""
    return _unit(n).copy()


def exponents(n: int) -> np.ndarray:
    return np.arange(n - 1, -1, -1.0)


def P_scaled_error(P: np.ndarray, gamma: float, n: int) -> float:
    """
    ||P(g)^-1/2 (P - P(g)) P(g)^-1/2|| for the n-chain, evaluated in the scaled frame.

    (P(g) = g L P(1) L, so the metric equals ||P1^-1/2 (P/(g L L) - P1) P1^-1/2||).
    """
    d = gamma ** exponents(n)
    return _metric(P / (gamma * np.outer(d, d)), P1(n))


def dP_scaled_error(dP: np.ndarray, gamma: float, n: int) -> float:
    """Return the same metric for dP/dgamma against the closed-form derivative of g L P(1) L."""
    e = exponents(n)
    d = gamma ** e
    exact = (1.0 + e[:, None] + e[None, :]) * P1(n)
    return _metric(dP / np.outer(d, d), exact)


def _metric(M: np.ndarray, E: np.ndarray) -> float:
    with mp.workdps(DIGITS):
        Em = mp.matrix(E.tolist())
        C = mp.cholesky(Em)
        Ci = C ** -1
        R = Ci * (mp.matrix(M.tolist()) - Em) * Ci.T
        return float(mp.mnorm(R, 1))
