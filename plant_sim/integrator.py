# SPDX-License-Identifier: Apache-2.0
"""Exact zero-order-hold integration of dx/dt = A x + B u (ROS-free)."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import numpy.typing as npt
from ptstab_ros.core.system import zoh

__all__ = ['ZOHPlant', 'zoh_matrices', 'as_matrix', 'as_vector', 'infer_dimensions',
           'check_positive']


def as_matrix(name: str, values: npt.ArrayLike, rows: int, cols: int) -> npt.NDArray[np.float64]:
    """
    Return `values` (row-major flat or 2-D) as a finite float ``rows x cols`` array.

    Raises
    ------
    ValueError
        Naming the parameter, the expected shape and what was found.

    """
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 1:
        if arr.size != rows * cols:
            raise ValueError(f'{name}: expected {rows * cols} values ({rows}x{cols} row-major), '
                             f'got {arr.size}')
        arr = arr.reshape(rows, cols)
    elif arr.shape != (rows, cols):
        raise ValueError(f'{name}: expected shape ({rows}, {cols}), got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{name}: all entries must be finite')
    return arr


def as_vector(name: str, values: npt.ArrayLike, size: int) -> npt.NDArray[np.float64]:
    """Return `values` as a finite float vector of length `size` (ValueError otherwise)."""
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1 or arr.size != size:
        raise ValueError(f'{name}: expected {size} values, got shape {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{name}: all entries must be finite')
    return arr


def check_positive(name: str, value: float) -> float:
    """Return `value` as float if it is finite and > 0 (ValueError otherwise)."""
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f'{name}: must be a finite number > 0, got {value!r}')
    return value


def infer_dimensions(a_len: int, b_len: int, n: int = 0) -> tuple[int, int]:
    """
    State and input dimensions (n, m) from flat lengths of A (n*n) and B (n*m).

    ``n = 0`` means infer n from ``len(A)``.
    """
    if n < 0:
        raise ValueError(f'n: must be >= 0 (0 = infer from len(A)), got {n}')
    if n == 0:
        n = math.isqrt(a_len)
        if n == 0 or n * n != a_len:
            raise ValueError(f'A: expected n*n values (row-major), got {a_len}, not a square')
    elif a_len != n * n:
        raise ValueError(f'A: expected {n * n} values ({n}x{n} row-major) for n = {n}, '
                         f'got {a_len}')
    if b_len == 0 or b_len % n:
        raise ValueError(f'B: expected n*m values ({n}xm row-major, m >= 1) for n = {n}, '
                         f'got {b_len}')
    return n, b_len // n


def zoh_matrices(A: npt.ArrayLike, B: npt.ArrayLike, dt: float
                 ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """
    Exact zero-order-hold discretization (Ad, Bd) of (A, B) over a step `dt` > 0.

    :func:`ptstab_ros.core.system.zoh` with the step checked (a ValueError naming dt).
    """
    return zoh(A, B, check_positive('dt', dt))


class ZOHPlant:
    """
    Linear plant dx/dt = A x + B u stepped exactly with u held over each step.

    Parameters
    ----------
    A : array_like, n x n (or flat row-major)
    B : array_like, n x m (or flat row-major, m = len(B) / n)
    dt : float
        Step length in seconds (> 0).
    n : int, optional
        State dimension; 0 infers it from the size of `A`.

    """

    def __init__(self, A: npt.ArrayLike, B: npt.ArrayLike, dt: float, n: int = 0) -> None:
        a = np.asarray(A, dtype=float)
        b = np.asarray(B, dtype=float)
        if a.ndim == 2 and n == 0:
            n = a.shape[0]
        self.n, self.m = infer_dimensions(a.size, b.size, n)
        self.A = as_matrix('A', a, self.n, self.n)
        self.B = as_matrix('B', b, self.n, self.m)
        self.dt = check_positive('dt', dt)
        self.Ad, self.Bd = zoh_matrices(self.A, self.B, self.dt)

    def step(self, x: npt.ArrayLike, u: npt.ArrayLike | Sequence[float] | float
             ) -> npt.NDArray[np.float64]:
        """State after one step from `x` with input `u` held constant (exact)."""
        return self.Ad @ np.asarray(x, dtype=float) + self.Bd @ np.atleast_1d(
            np.asarray(u, dtype=float))
