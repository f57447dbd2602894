# SPDX-License-Identifier: Apache-2.0
"""
The run table: what the run-stage laws evaluate, one value computed by the Design.

gamma_bar(t) (Remark 2), the gain K = B_n^T P(gamma_bar(t)) and P(gamma_bar(t)) as piecewise
Chebyshev series in s = ln(T - t), with the plant and the few numbers of the design a law
needs. The laws (ptstab_ros.core.laws) are made from this value alone: they import neither
the Design nor the law designs.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from .chebyshev import PiecewiseChebyshev
from .system import LinearSystem

__all__ = ['RunTable', 'HasRunTable', 'run_table_of']


@dataclass(frozen=True, eq=False)
class RunTable:
    """
    The run stage of one design: its tables along the truncated schedule and its plant.

    Attributes: ``law`` (the law's name), ``system`` (the plant, physical units),
    ``normalized`` (B_n = u_max B, the paper's unit bound), ``eta`` (the design's), ``gamma0``,
    ``T``, ``T_c``, ``gamma_c`` (Remark 2), ``level_factor`` (V = level_factor n gamma
    x^T P x: 2 for Theorem 2's V, 1 for Zhou 2020's), ``gain_table`` (columns gamma_bar, then
    K = B_n^T P row by row, in s = ln(T - t) on [ln(T - T_c), ln T]), ``P_table`` (the upper
    triangle of P, same pieces), ``K_c`` = B_n^T P(gamma_c) and ``P_c`` = P(gamma_c).
    """

    law: str
    system: LinearSystem
    normalized: LinearSystem
    eta: float
    gamma0: float
    T: float
    T_c: float
    gamma_c: float
    level_factor: float
    gain_table: PiecewiseChebyshev
    P_table: PiecewiseChebyshev
    K_c: NDArray
    P_c: NDArray

    @property
    def n(self) -> int:
        """Return the number of states."""
        return self.system.n

    @property
    def m(self) -> int:
        """Return the number of inputs."""
        return self.system.m

    def gamma_bar(self, t: float) -> float:
        """
        Return the truncated schedule of Remark 2.

        gamma(t) before T_c, gamma_c after (gamma0 before 0).
        """
        if t >= self.T_c:
            return self.gamma_c
        if t <= 0.0:
            return self.gamma0
        return float(self.gain_table(math.log(self.T - t))[0])

    def P_bar(self, t: float) -> NDArray:
        """P(gamma_bar(t)) from the table (for V and the status)."""
        if t >= self.T_c:
            return self.P_c
        n = self.n
        P = np.zeros((n, n))
        iu = np.triu_indices(n)
        P[iu] = self.P_table(math.log(self.T - max(t, 0.0)))
        return P + np.triu(P, 1).T


class HasRunTable(Protocol):
    """Anything with a run table as ``run`` (a Design)."""

    @property
    def run(self) -> RunTable:
        """Return the run table."""


def run_table_of(source: RunTable | HasRunTable) -> RunTable:
    """Return `source` if it is a RunTable, else its ``run`` (the RunTable of a Design)."""
    return source if isinstance(source, RunTable) else source.run
