# SPDX-License-Identifier: Apache-2.0
"""The plant dx/dt = A x + B u with |u_i| <= u_max, input checks and the paper's assumptions."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
import scipy.linalg as sla

from .constants import CLUSTER_FLOOR, CLUSTER_SLACK

__all__ = [
    'DesignError',
    'AssumptionError',
    'as_matrix',
    'as_vector',
    'LinearSystem',
    'staircase',
    'check_names',
    'zoh',
]


class DesignError(ValueError):
    """A design input that cannot be served: names the problem and what is expected."""


class AssumptionError(DesignError):
    """(A, B) violates Assumption 1 (or 2) of the paper."""


def as_matrix(value: ArrayLike, name: str, shape: tuple[int | None, int | None] | None = None,
              ) -> NDArray[np.float64]:
    """
    Turn `value` into a finite 2-D float array, naming `name` in every error.

    `shape` entries of None are free. A flat sequence is accepted when the shape
    fixes how to fold it (row-major, as ROS parameters carry matrices).
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DesignError(f'{name} must be a numeric matrix, got {value!r}') from exc
    if arr.ndim == 1 and shape is not None:
        rows, cols = shape
        if rows is not None and cols is None and arr.size % rows == 0 and rows > 0:
            arr = arr.reshape(rows, arr.size // rows)
        elif cols is not None and rows is None and cols > 0 and arr.size % cols == 0:
            arr = arr.reshape(arr.size // cols, cols)
        elif rows is not None and cols is not None and arr.size == rows * cols:
            arr = arr.reshape(rows, cols)
    if arr.ndim != 2:
        expected = 'x'.join('?' if s is None else str(s) for s in shape) if shape else '2-D'
        raise DesignError(f'{name} must be a {expected} matrix, got an array of shape {arr.shape}')
    if shape is not None:
        for axis, want in enumerate(shape):
            if want is not None and arr.shape[axis] != want:
                expected = 'x'.join('?' if s is None else str(s) for s in shape)
                raise DesignError(f'{name} must be {expected}, got {arr.shape[0]}x{arr.shape[1]}')
    if arr.size == 0:
        raise DesignError(f'{name} is empty')
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise DesignError(
            f'{name} has a non-finite entry {arr[tuple(bad)]} at {tuple(int(i) for i in bad)}'
        )
    return arr


def as_vector(value: ArrayLike, name: str, size: int | None = None) -> NDArray[np.float64]:
    """Return a finite 1-D float array of the given size."""
    try:
        arr = np.array(value, dtype=float).ravel()
    except (TypeError, ValueError) as exc:
        raise DesignError(f'{name} must be a numeric vector, got {value!r}') from exc
    if size is not None and arr.size != size:
        raise DesignError(f'{name} must have {size} entries, got {arr.size}')
    if not np.all(np.isfinite(arr)):
        raise DesignError(f'{name} has a non-finite entry: {arr.tolist()}')
    return arr


def staircase(A: NDArray, B: NDArray, tol: float) -> tuple[NDArray, NDArray, NDArray, list[int]]:
    """
    Orthogonal controllability staircase form (Van Dooren): A_h = Q^T A Q, B_h = Q^T B.

    Block 1 holds the input directions, A_h[k+1, k] has full row rank and A_h is zero below
    the first block subdiagonal. Returns Q, A_h, B_h and the block sizes; when the sizes
    sum to less than n the trailing part A_h[nc:, nc:] is the uncontrollable part.
    Ranks are decided by singular values above `tol` (norm-relative, set by the caller).
    """
    n = A.shape[0]
    Q = np.eye(n)
    Ah = A.copy()
    Bh = B.copy()
    blocks: list[int] = []
    start, prev = 0, 0
    while start < n:
        C = Bh[start:, :] if start == 0 else Ah[start:, prev:start]
        U, s, _ = np.linalg.svd(C)
        r = int(np.sum(s > tol))
        if r == 0:
            break
        T = np.eye(n)
        T[start:, start:] = U
        Ah = T.T @ Ah @ T
        Bh = T.T @ Bh
        Q = Q @ T
        blocks.append(r)
        prev, start = start, start + r
    # Entries the structure makes zero are rounding noise below tol: make them exact zeros,
    # so the gamma-graded scaling of ple.py can take the limit gamma -> infinity.
    Bh[blocks[0] if blocks else 0:, :] = 0.0
    edges = np.cumsum([0] + blocks)
    for i in range(len(blocks)):
        for j in range(len(blocks)):
            if i > j + 1:
                Ah[edges[i]:edges[i + 1], edges[j]:edges[j + 1]] = 0.0
        if edges[-1] < n:
            Ah[edges[-1]:, edges[i]:edges[i + 1]] = 0.0
    return Q, Ah, Bh, blocks


def _clusters(values: NDArray, radius: float) -> list[NDArray]:
    """Group eigenvalues closer than `radius` (a multiple eigenvalue splits under rounding)."""
    remaining = list(range(values.size))
    groups = []
    while remaining:
        group = [remaining.pop(0)]
        grown = True
        while grown:
            grown = False
            for k in list(remaining):
                if np.min(np.abs(values[group] - values[k])) <= radius:
                    group.append(k)
                    remaining.remove(k)
                    grown = True
        groups.append(values[group])
    return groups


def _fmt(z: complex) -> str:
    z = complex(z)
    if abs(z.imag) < 1e-12 * max(1.0, abs(z.real)):
        return f'{z.real:.6g}'
    return f'{z.real:.6g}{z.imag:+.6g}j'


@dataclass(frozen=True)
class LinearSystem:
    """
    dx/dt = A x + B u, |u_i| <= u_max, checked against Assumption 1 of the paper.

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like (a flat sequence of length n*m is folded row-major)
    u_max : float, the bound on every input channel
    check : bool, raise AssumptionError unless (A, B) meets Assumption 1

    Notes
    -----
    Assumption 1: (A, B) controllable and every eigenvalue of A in the closed left half plane.
    Controllability is decided on the orthogonal staircase form with the norm-relative
    tolerance `ctrb_tol` * max(||A||, ||B||); eigenvalues are clustered (a Jordan block of
    size k splits by about eps^(1/k) under rounding) and a cluster counts as unstable when
    its mean real part exceeds `eig_tol` * max(1, ||A||).

    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    u_max: float = 1.0
    check: bool = True
    ctrb_tol: float = 1e-9
    eig_tol: float = 1e-8
    eigenvalues: NDArray[np.complex128] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        A = as_matrix(self.A, 'A')
        if A.shape[0] != A.shape[1]:
            raise DesignError(f'A must be square (n x n), got {A.shape[0]}x{A.shape[1]}')
        n = A.shape[0]
        B = self.B
        if np.ndim(B) == 1:
            B = as_matrix(B, 'B', (n, None))
        B = as_matrix(B, 'B', (n, None))
        if not np.isfinite(self.u_max) or self.u_max <= 0:
            raise DesignError(f'u_max must be a finite number > 0, got {self.u_max}')
        object.__setattr__(self, 'A', A)
        object.__setattr__(self, 'B', B)
        object.__setattr__(self, 'u_max', float(self.u_max))
        object.__setattr__(self, 'eigenvalues', np.linalg.eigvals(A))
        if self.check:
            self.check_assumption1()

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    def scale(self) -> float:
        return max(float(np.linalg.norm(self.A, 2)), float(np.linalg.norm(self.B, 2)))

    def staircase(self) -> tuple[NDArray, NDArray, NDArray, list[int]]:
        return staircase(self.A, self.B, self.ctrb_tol * self.scale())

    def uncontrollability_distance(self) -> float:
        """
        Return min over the eigenvalues z of A of sigma_min([A - z I, B]) / (||A|| + ||B||).

        The distance to uncontrollability (Eising's min over every complex z) evaluated where
        it is attained for a pair near an uncontrollable one, near the eigenvalues of A
        (PBH: [A - z I, B] loses rank at an uncontrollable eigenvalue z), relative to the size
        of the data. Compared with UNCONTROLLABLE_DISTANCE.
        """
        n = self.n
        size = float(np.linalg.norm(self.A, 2) + np.linalg.norm(self.B, 2)) or 1.0
        best = np.inf
        for z in self.eigenvalues:
            M = np.hstack([self.A - z * np.eye(n), self.B.astype(complex)])
            best = min(best, float(np.linalg.svd(M, compute_uv=False)[-1]))
        return float(best / size)

    def uncontrollable_modes(self) -> NDArray[np.complex128]:
        """Eigenvalues of the uncontrollable part (empty when (A, B) is controllable)."""
        _, Ah, _, blocks = self.staircase()
        nc = sum(blocks)
        if nc == self.n:
            return np.zeros(0, complex)
        return np.linalg.eigvals(Ah[nc:, nc:])

    def _cluster_radius(self) -> tuple[float, float]:
        """
        Return (||A|| at least 1, the radius within which eigenvalues form one cluster).

        A defective eigenvalue of multiplicity k splits by about eps^(1/k) ||A|| in floating
        point: the radius allows that for k = n, CLUSTER_SLACK times over, and never less than
        CLUSTER_FLOOR ||A||; a cluster's mean then decides the sign of its real part.
        """
        norm = max(1.0, float(np.linalg.norm(self.A, 2)))
        share = max(CLUSTER_FLOOR, np.finfo(float).eps ** (1.0 / max(self.n, 1)))
        return norm, share * norm * CLUSTER_SLACK

    def unstable_eigenvalues(self) -> list[complex]:
        """Eigenvalue clusters with positive real part beyond the tolerance."""
        norm, radius = self._cluster_radius()
        bad = []
        for group in _clusters(self.eigenvalues, radius):
            if np.mean(group.real) > self.eig_tol * norm:
                bad.extend(group.tolist())
        return bad

    def critical_only(self) -> bool:
        """Assumption 2: every eigenvalue on the imaginary axis (Zhou 2020)."""
        norm, radius = self._cluster_radius()
        return all(abs(np.mean(g.real)) <= self.eig_tol * norm * CLUSTER_SLACK + radius
                   for g in _clusters(self.eigenvalues, radius))

    def check_assumption1(self) -> None:
        modes = self.uncontrollable_modes()
        if modes.size:
            raise AssumptionError(
                '(A, B) is not controllable: uncontrollable mode(s) at eigenvalue '
                + ', '.join(_fmt(z) for z in modes)
                + '; Assumption 1 requires a controllable pair (PBH: rank [A - lambda I, B] = n)')
        bad = self.unstable_eigenvalues()
        if bad:
            raise AssumptionError(
                'A has eigenvalue(s) ' + ', '.join(_fmt(z) for z in bad)
                + ' with positive real part; Assumption 1 requires every eigenvalue of A in the'
                ' closed left half plane (bounded inputs cannot stabilize an exponentially'
                ' unstable mode semi-globally)')

    def to_dict(self) -> dict:
        return {'A': self.A.tolist(), 'B': self.B.tolist(), 'u_max': self.u_max}


def check_names(value: str, allowed: Sequence[str], what: str) -> str:
    if value not in allowed:
        raise DesignError(f"unknown {what} {value!r}; expected one of: {', '.join(allowed)}")
    return value


def zoh(A: ArrayLike, B: ArrayLike, dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """
    Exact zero-order-hold discretization: x+ = Ad x + Bd u over one sample dt.

    Notes
    -----
    ``expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]`` with ``Ad = e^(A dt)`` and
    ``Bd = int_0^dt e^(A s) ds B``, so ``x(t + dt) = Ad x(t) + Bd u`` for u constant on
    [t, t + dt]. One expm avoids inverting A (which may be singular).

    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * dt
    M[:n, n:] = B * dt
    E = sla.expm(M)
    return E[:n, :n].copy(), E[:n, n:].copy()
