# SPDX-License-Identifier: Apache-2.0
"""
Double-double matrices (hi + lo, about 32 digits) for the unit problems double cannot resolve.

A value is a pair (hi, lo) of float arrays with |lo| <= ulp(hi)/2. Products are error-free
(Dekker's split), sums compensated (Knuth's two-sum), so a matrix product carries a relative
error of about n eps^2 of |A| |B| (eps = 2^-53) instead of n eps: what the nested PLEs of a
single-input plant of 20 states need, whose unit solution has cond(P~) up to 1e19
(ptstab_ros.core.ple). Vectorized with numpy: a 20 x 20 product costs about 0.1 ms.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ['DD', 'dd', 'two_sum', 'two_prod', 'add', 'scale', 'mul', 'matmul', 'transpose', 'sym',
           'to_double', 'cholesky', 'solve_lower', 'norm']

DD = tuple[NDArray, NDArray]

_SPLIT = 134217729.0   # 2^27 + 1 (Dekker)


def dd(a: NDArray) -> DD:
    """Return a double array as a double-double (lo = 0)."""
    a = np.asarray(a, float)
    return a, np.zeros_like(a)


def _split(a: NDArray) -> tuple[NDArray, NDArray]:
    c = _SPLIT * a
    hi = c - (c - a)
    return hi, a - hi


def two_prod(a: NDArray, b: NDArray) -> tuple[NDArray, NDArray]:
    """Return p, e with p = fl(a b) and a b = p + e exactly (elementwise, broadcasting)."""
    p = a * b
    ah, al = _split(a)
    bh, bl = _split(b)
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def two_sum(a: NDArray, b: NDArray) -> tuple[NDArray, NDArray]:
    """Return s, e with s = fl(a + b) and a + b = s + e exactly."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def _fast(s: NDArray, e: NDArray) -> DD:
    hi = s + e
    return hi, e - (hi - s)


def add(x: DD, y: DD) -> DD:
    """Return x + y (relative error about eps^2 of |x| + |y|)."""
    s, e = two_sum(x[0], y[0])
    return _fast(s, e + (x[1] + y[1]))


def scale(x: DD, c: float) -> DD:
    """Return c x for a double c that is a power of two or small integer (exact)."""
    return x[0] * c, x[1] * c


def mul(x: DD, c: NDArray) -> DD:
    """Return x * c elementwise for a double array c (the product of the high parts exact)."""
    p, e = two_prod(x[0], c)
    return _fast(p, e + x[1] * c)


def transpose(x: DD) -> DD:
    """Return x^T (the last two axes)."""
    return np.swapaxes(x[0], -1, -2), np.swapaxes(x[1], -1, -2)


def sym(x: DD) -> DD:
    """Return (x + x^T)/2."""
    return scale(add(x, transpose(x)), 0.5)


def to_double(x: DD) -> NDArray:
    """Return x rounded to double."""
    return x[0] + x[1]


def norm(x: DD) -> float:
    """Return the Frobenius norm of x (to double)."""
    return float(np.linalg.norm(x[0] + x[1]))


def matmul(x: DD, y: DD) -> DD:
    """
    Return x @ y for double-double matrices (p x k) @ (k x q).

    The k products of the high parts are exact (two_prod) and summed by a pairwise tree of
    two-sums; the rounding errors and the cross terms with the low parts, all of order eps
    of the products, are summed in double.
    """
    xh, xl = x
    yh, yl = y
    p, e = two_prod(xh[:, :, None], yh[None, :, :])
    err = (e + xh[:, :, None] * yl[None, :, :] + xl[:, :, None] * yh[None, :, :]).sum(axis=1)
    while p.shape[1] > 1:
        if p.shape[1] % 2:
            p = np.concatenate([p, np.zeros_like(p[:, :1])], axis=1)
        p, c = two_sum(p[:, 0::2], p[:, 1::2])
        err = err + c.sum(axis=1)
    return _fast(p[:, 0], err)


def _div(x: DD, y: DD) -> DD:
    """Return x / y elementwise (broadcasting; one Newton correction of the double quotient)."""
    q = x[0] / y[0]
    p, e = two_prod(q, y[0])
    r = ((x[0] - p) - e + x[1] - q * y[1]) / y[0]
    return _fast(q, r)


def _sqrt(x: DD) -> DD:
    s = np.sqrt(x[0])
    p, e = two_prod(s, s)
    return _fast(s, ((x[0] - p) - e + x[1]) / (2.0 * s))


def cholesky(x: DD) -> DD:
    """
    Return the lower Cholesky factor L (x = L L^T) of a symmetric positive definite x.

    Right-looking: one rank-1 double-double update of the trailing block per column.
    np.linalg.LinAlgError when a pivot is not positive.
    """
    n = x[0].shape[0]
    Ah, Al = x[0].copy(), x[1].copy()
    Lh, Ll = np.zeros((n, n)), np.zeros((n, n))
    for j in range(n):
        d = (Ah[j, j], Al[j, j])
        if not d[0] > 0.0:
            raise np.linalg.LinAlgError('double-double Cholesky: matrix not positive definite')
        r = _sqrt((np.asarray(d[0]), np.asarray(d[1])))
        col = _div((Ah[j:, j], Al[j:, j]), r)
        Lh[j:, j], Ll[j:, j] = col
        if j + 1 < n:
            c = (col[0][1:], col[1][1:])
            p, e = two_prod(c[0][:, None], c[0][None, :])
            e = e + c[0][:, None] * c[1][None, :] + c[1][:, None] * c[0][None, :]
            Ah[j + 1:, j + 1:], Al[j + 1:, j + 1:] = add(
                (Ah[j + 1:, j + 1:], Al[j + 1:, j + 1:]), (-p, -e))
    return Lh, Ll


def solve_lower(L: DD, b: DD) -> DD:
    """Return L^-1 b for a lower triangular L (forward substitution, rank-1 updates)."""
    n = L[0].shape[0]
    Bh, Bl = b[0].astype(float).copy(), b[1].astype(float).copy()
    for i in range(n):
        row = _div((Bh[i], Bl[i]), (L[0][i, i], L[1][i, i]))
        Bh[i], Bl[i] = row
        if i + 1 < n:
            c = (L[0][i + 1:, i], L[1][i + 1:, i])
            p, e = two_prod(c[0][:, None], row[0][None, :])
            e = e + c[0][:, None] * row[1][None, :] + c[1][:, None] * row[0][None, :]
            Bh[i + 1:], Bl[i + 1:] = add((Bh[i + 1:], Bl[i + 1:]), (-p, -e))
    return Bh, Bl
