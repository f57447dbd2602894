# SPDX-License-Identifier: Apache-2.0
"""The bounded initial sets Omega: a ball, an ellipsoid, a point set, and their levels."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
import scipy.linalg as sla

from .system import as_matrix, DesignError

__all__ = ['Omega', 'Ball', 'Ellipsoid', 'PointSet', 'omega_from_dict']


class Omega:
    """A bounded initial set; `level(M)` = max over the set of x^T M x."""

    kind = ''

    def level(self, M: NDArray) -> float:
        raise NotImplementedError

    def to_dict(self) -> dict:
        raise NotImplementedError

    def touching_point(self, M: NDArray) -> NDArray:
        """
        Return a point of the set where x^T M x is largest.

        For M = P(gamma0), where Omega touches E(gamma0): the hardest initial state the
        certificate covers.
        """
        raise NotImplementedError


@dataclass(frozen=True)
class Ball(Omega):
    """{x : ||x|| <= D} (the paper's Omega(D))."""

    D: float
    kind = 'ball'

    def __post_init__(self):
        if not (np.isfinite(self.D) and self.D > 0):
            raise DesignError(
                f'D (radius of the initial ball) must be a finite number > 0, got {self.D}'
            )

    def level(self, M):
        return float(self.D ** 2 * np.linalg.eigvalsh(M)[-1])

    def touching_point(self, M):
        v = np.linalg.eigh(M)[1][:, -1]
        return self.D * v * (1.0 if v[np.argmax(np.abs(v))] > 0 else -1.0)

    def to_dict(self):
        return {'kind': 'ball', 'D': float(self.D)}


@dataclass(frozen=True)
class Ellipsoid(Omega):
    """{x : x^T Q x <= 1}, Q symmetric positive definite."""

    Q: NDArray
    kind = 'ellipsoid'

    def __post_init__(self):
        Q = as_matrix(self.Q, 'omega Q')
        if Q.shape[0] != Q.shape[1]:
            raise DesignError(f'omega Q must be square, got {Q.shape[0]}x{Q.shape[1]}')
        if not np.allclose(Q, Q.T, rtol=1e-10, atol=1e-12 * np.abs(Q).max()):
            raise DesignError('omega Q must be symmetric')
        if np.linalg.eigvalsh(Q)[0] <= 0:
            raise DesignError('omega Q must be positive definite (a bounded ellipsoid)')
        object.__setattr__(self, 'Q', 0.5 * (Q + Q.T))

    def level(self, M):
        C = np.linalg.cholesky(self.Q)
        Ci = sla.solve_triangular(C, np.eye(len(C)), lower=True)
        return float(np.linalg.eigvalsh(Ci @ M @ Ci.T)[-1])

    def touching_point(self, M):
        C = np.linalg.cholesky(self.Q)
        Ci = sla.solve_triangular(C, np.eye(len(C)), lower=True)
        v = np.linalg.eigh(Ci @ M @ Ci.T)[1][:, -1]
        x = Ci.T @ v  # x^T Q x = v^T v = 1
        return x * (1.0 if x[np.argmax(np.abs(x))] > 0 else -1.0)

    def to_dict(self):
        return {'kind': 'ellipsoid', 'Q': self.Q.tolist()}


@dataclass(frozen=True)
class PointSet(Omega):
    """
    The convex hull of finitely many points (e.g. the vertices of a polytope).

    E(gamma) is convex, so the hull lies in it when every point does.
    """

    points: NDArray
    kind = 'points'

    def __post_init__(self):
        pts = np.atleast_2d(np.array(self.points, dtype=float))
        if pts.size == 0 or not np.all(np.isfinite(pts)):
            raise DesignError('omega points must be a non-empty list of finite vectors')
        if not np.any(np.abs(pts) > 0):
            raise DesignError('omega points must not all be the origin')
        object.__setattr__(self, 'points', pts)

    def level(self, M):
        return float(np.max(np.einsum('ij,jk,ik->i', self.points, M, self.points)))

    def touching_point(self, M):
        return self.points[
            int(np.argmax(np.einsum('ij,jk,ik->i', self.points, M, self.points)))
        ].copy()

    def to_dict(self):
        return {'kind': 'points', 'points': self.points.tolist()}


def omega_from_dict(d: dict) -> Omega:
    kind = d.get('kind')
    if kind == 'ball':
        return Ball(float(d['D']))
    if kind == 'ellipsoid':
        return Ellipsoid(np.array(d['Q'], float))
    if kind == 'points':
        return PointSet(np.array(d['points'], float))
    raise DesignError(f'unknown omega kind {kind!r}; expected ball, ellipsoid or points')
