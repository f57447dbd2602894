# SPDX-License-Identifier: Apache-2.0
"""
Reference values from the paper (Section 4), independent of ptstab_ros.core.

P(gamma) of the example is the paper's explicit polynomial; its derivative and the scaled
forms below are exact manipulations of that polynomial, so tests compare the solver with
something it did not compute.
"""
import numpy as np
from numpy.polynomial import polynomial as Poly

A = np.array(
    [[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, -2.0, -2.0]]
)
B = np.array([[0.0], [0.0], [0.0], [1.0]])
TABLE1 = {'D': [1, 2, 3, 4], 'gamma0': [0.0856, 0.0466, 0.0320, 0.0244],
          'T_f': [63.74, 107.38, 149.97, 191.85], 'T': [64, 108, 150, 192]}


def _entries():
    """P_ij(g) as coefficient arrays (lowest power first), from the paper's formula."""
    p11 = [28, 120, 248, 252, 127]
    p12 = [4, 26, 76, 103, 66]
    p13 = [8, 46, 74, 57]
    p14 = [1, 2, 2]
    p22 = [4, 32, 102, 164, 119]
    p23 = [4, 22, 51, 50]
    p24 = [1, 3, 4]
    p33 = [8, 30, 37]

    def shift(c, k, f):  # f * g^k * poly
        return np.concatenate([np.zeros(k), f * np.array(c, float)])
    E = {
        (0, 0): shift(p11, 3, 2), (0, 1): shift(p12, 2, 4), (0, 2): shift(p13, 2, 2),
        (0, 3): shift(p14, 2, 8), (1, 1): shift(p22, 1, 4), (1, 2): shift(p23, 1, 4),
        (1, 3): shift(p24, 1, 8), (2, 2): shift(p33, 1, 4), (2, 3): shift([1, 2], 1, 12),
        (3, 3): shift([1], 1, 8),
    }
    out = {}
    for (i, j), c in E.items():
        out[(i, j)] = out[(j, i)] = c
    return out


ENTRIES = _entries()


def P_exact(g: float) -> np.ndarray:
    return np.array([[Poly.polyval(g, ENTRIES[(i, j)]) for j in range(4)] for i in range(4)])


def dP_exact(g: float) -> np.ndarray:
    return np.array([[Poly.polyval(g, Poly.polyder(ENTRIES[(i, j)])) for j in range(4)]
                     for i in range(4)])


def dP_central(g: float, h: float = 1e-5) -> np.ndarray:
    """Central differences of the exact polynomial (the issue's oracle)."""
    return (P_exact(g * (1 + h)) - P_exact(g * (1 - h))) / (2 * g * h)


# Scaled forms: Pi(u) = P(g) / g^(1 + s_i + s_j), s = (3, 2, 1, 0), u = 1/g. Every entry of
# P has degree 1 + s_i + s_j, so Pi is a polynomial in u: well conditioned for all g >= g0,
# including the limit g -> infinity (u = 0).
S = np.array([3, 2, 1, 0])


def _scaled_of_u(u: float, derivative: bool) -> np.ndarray:
    """
    P_ij(g)/g^top (or g P_ij'(g)/g^top), top = 1 + s_i + s_j.

    a polynomial in u = 1/g, since P_ij(g)/g^top = sum_k c_k g^(k - top) = sum_k c_k u^(top - k).
    """
    out = np.empty((4, 4))
    for i in range(4):
        for j in range(4):
            top = 1 + S[i] + S[j]
            out[i, j] = sum((k if derivative else 1) * ck * u ** (top - k)
                            for k, ck in enumerate(ENTRIES[(i, j)]) if ck)
    return out


def Pi_of_u(u: float) -> np.ndarray:
    return _scaled_of_u(u, derivative=False)


def gdP_scaled_of_u(u: float) -> np.ndarray:
    """Return g dP/dg / g^(1 + s_i + s_j): also a polynomial in u."""
    return _scaled_of_u(u, derivative=True)


def H_eigenvalues(u: float) -> np.ndarray:
    """
    Eigenvalues of H = 2 n g P^-1/2 P' P^-1/2 at g = 1/u from the exact polynomial.

    With P = g L Pi L (L = diag(g^s)) and g P' = g L G L, H is similar to 2n G Pi^-1.
    """
    Pi = Pi_of_u(u)
    G = gdP_scaled_of_u(u)
    C = np.linalg.cholesky(Pi)
    Ci = np.linalg.inv(C)
    H = 2 * 4 * Ci @ G @ Ci.T
    return np.linalg.eigvalsh(0.5 * (H + H.T))
