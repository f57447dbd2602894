# SPDX-License-Identifier: Apache-2.0
"""
Control laws with one call, (t, x) -> (u, U).

This paper's, Zhou 2020's and Song et al. 2017's.
"""
from __future__ import annotations

from bisect import bisect_right
import math
from math import comb, log

import numpy as np
from numpy.typing import NDArray

from .run_table import HasRunTable, run_table_of, RunTable
from .system import DesignError, LinearSystem

__all__ = ['Law', 'XieZhouLaw', 'Zhou2020Law', 'Song2017Law', 'StatusEvaluator', 'StepEvaluator',
           'TableLaw', 'make_law', 'naive_law', 'check_eta', 'LAW_CLASSES']


def check_eta(eta: float) -> float:
    """Eta as a float, or a DesignError: the feedback factor is 1/2 + eta, eta >= 0."""
    try:
        value = float(eta)
    except (TypeError, ValueError):
        raise DesignError(f'eta must be a finite number >= 0, got {eta!r}') from None
    if not (np.isfinite(value) and value >= 0):
        raise DesignError(f'eta must be a finite number >= 0, got {eta}')
    return value


def make_law(design: RunTable | HasRunTable, eta: float | None = None) -> Law:
    """
    Return the run-stage law of a design at `eta` (default: the design's eta).

    The only way to a law: `design` is a Design or its RunTable (``design.run``), whose law
    name picks the class (LAW_CLASSES). eta enters the xie_zhou law only; it is checked and
    kept (``law.eta``) for every law.
    """
    run = run_table_of(design)
    return LAW_CLASSES[run.law](run, run.eta if eta is None else eta)


class Law:
    """
    A run-stage law: ``law(t, x) -> (u, U)``, t the maneuver time (0 at the start).

    u is what the plant applies (within u_max), U the unsaturated command. ``saturated`` says
    whether u is U clipped to the bound (the laws the paper certifies) or U itself.
    """

    name = ''
    saturated = True

    def __init__(self, run: RunTable, eta: float) -> None:
        self.run = run
        self.eta = check_eta(eta)

    @classmethod
    def gain_factor(cls, eta: float) -> float:
        """C of the law u = sat(-c B^T P(gamma_bar(t)) x)."""
        raise DesignError(f'law {cls.name} is not a saturated linear feedback: it has no'
                          ' sampled-loop gain')

    def __call__(self, t: float, x: NDArray) -> tuple[NDArray, NDArray]:
        """(u, U) at maneuver time t and state x."""
        raise NotImplementedError

    # The laws are linear in x before the saturation: U = scale G(t) x, u = U clipped to
    # +-u_max when `saturated`. The offline simulation evaluates G at all stage times of an
    # integration step, or at all output samples, in one call.
    scale = 1.0
    u_max = math.inf

    def gains(self, ts: NDArray) -> NDArray:
        """G(t) for each t in ts: an array (len(ts), m, n) with U = scale G(t) x."""
        raise NotImplementedError

    def inputs_many(self, G: NDArray, X: NDArray) -> tuple[NDArray, NDArray]:
        """(u, U) for rows of states X (k, n) under the gains G (k, m, n) of gains()."""
        U = self.scale * np.einsum('kij,kj->ki', G, X)
        return (np.minimum(np.maximum(U, -self.u_max), self.u_max) if self.saturated
                else U.copy()), U


class TableLaw(Law):
    """
    u = sat(-c B^T P(gamma_bar(t)) x) from the design's precomputed run table.

    c = gain_factor(eta) of the law. For t >= T_c the gain is frozen at gamma_c (Remark 2
    of the paper), so the law is defined, finite and exponentially stabilizing for every
    t >= 0, including t >= T.
    """

    def __init__(self, run: RunTable, eta: float) -> None:
        super().__init__(run, eta)
        self.n, self.m = run.n, run.m
        self.u_max = run.system.u_max
        self.T_c = run.T_c
        tab = run.gain_table
        self._breaks = tab.breaks
        self._coefs = [np.ascontiguousarray(c[:, 1:]) for c in tab.coefs]
        self._deg = tab.degree
        self._K_c = np.ascontiguousarray(run.K_c)
        self.T = run.T
        self._K_0 = np.ascontiguousarray(tab(math.log(self.T))[1:].reshape(self.m, self.n))
        self.factor = self.gain_factor(self.eta)
        # u_max scales the normalized command back to physical units (B_n = u_max B).
        self._c = -self.factor * self.u_max
        self.scale = self._c
        self._coef_array = np.array(self._coefs)
        self._lows = np.array(self._breaks[:-1])
        self._widths = np.diff(self._breaks)

    def gain(self, t: float) -> NDArray:
        """B_n^T P(gamma_bar(t)) (m x n, normalized input units)."""
        if t >= self.T_c:
            return self._K_c
        if t <= 0.0:
            return self._K_0
        # s = ln(T - t) is the table's variable (RunTable)
        return _table_row(self._breaks, self._deg, self._coefs, log(self.T - t)).reshape(
            self.m, self.n)

    def __call__(self, t: float, x: NDArray) -> tuple[NDArray, NDArray]:
        return self.inputs(self.gain(t), x)

    def gains(self, ts: NDArray) -> NDArray:
        """gain(t) for each t in ts (len(ts), m, n): one basis evaluation for all of them."""
        ts = np.asarray(ts, float)
        if ts[0] > 0.0 and ts.max() < self.T_c:   # the usual case: all on the schedule
            return self._rows(ts)
        out = np.empty((ts.size, self.m, self.n))
        frozen, start = ts >= self.T_c, ts <= 0.0
        out[frozen] = self._K_c
        out[start & ~frozen] = self._K_0
        run = ~(frozen | start)
        if run.any():
            out[run] = self._rows(ts[run])
        return out

    def _rows(self, ts: NDArray) -> NDArray:
        s = np.log(self.T - ts)
        i = np.searchsorted(self._breaks, s, side='right') - 1
        np.clip(i, 0, len(self._breaks) - 2, out=i)
        x = (2.0 * (s - self._lows[i]) - self._widths[i]) / self._widths[i]
        np.clip(x, -1.0, 1.0, out=x)
        basis = np.cos(np.arccos(x)[:, None] * _ORDERS[:self._deg + 1])
        rows = np.matmul(basis[:, None, :], self._coef_array[i])
        return rows.reshape(-1, self.m, self.n)

    def inputs(self, K: NDArray, x: NDArray) -> tuple[NDArray, NDArray]:
        """(u, U) for the gain K = B_n^T P: U = c K x, u = U clipped to +-u_max."""
        U = self._c * (K @ x)
        return np.minimum(np.maximum(U, -self.u_max), self.u_max), U


class XieZhouLaw(TableLaw):
    """
    This paper's law, eq. defgamat with the truncation of Remark 2.

    u = sat(-(1/2 + eta) B^T P(gamma_bar(t)) x), P from the nested PLEs (Theorem 1).
    """

    name = 'xie_zhou'

    @classmethod
    def gain_factor(cls, eta):
        return 0.5 + eta


class Zhou2020Law(TableLaw):
    """
    The paper's 'Existing Solution' (Zhou 2020): u = sat(-B^T P0(gamma(t)) x).

    P0 from the single PLE A^T P0 + P0 A - P0 B B^T P0 = -gamma P0 and
    gamma(t) = T gamma0/(T - t), truncated at T_c; eta does not enter. Needs Assumption 2
    (the design refuses otherwise).
    """

    name = 'zhou2020'

    @classmethod
    def gain_factor(cls, eta):
        return 1.0


class Song2017Law(Law):
    """
    Song et al. 2017 as in Appendix C: the unconstrained command U2.

    No saturation: the paper compares its actuator demand. Defined for single-input systems in
    controller canonical form x_i' = x_(i+1), x_n' = a^T x + b u; parameters p = 2, k = 2 and
    k_1..k_(n-1) the coefficients of (s + 2)^(n-1) (for n = 4: 8, 12, 6 as in the paper).
    Time-varying gains frozen at T_c, like the other laws, so it stays finite at T; eta does
    not enter.
    """

    name = 'song2017'
    saturated = False
    # Appendix C's parameters: the order p of mu = (T/(T - t))^(n + p) and the gain k of z.
    P_ORDER = 2
    K_GAIN = 2.0

    @staticmethod
    def check_system(system: LinearSystem) -> None:
        """Refuse a plant that is not single-input in controller canonical form."""
        A, B = system.A, system.B
        n = system.n
        chain = np.allclose(A[:-1], np.eye(n, k=1)[:-1], rtol=0, atol=1e-12)
        if (B.shape[1] != 1 or not chain or not np.allclose(B[:-1], 0.0, atol=1e-12)
                or B[-1, 0] == 0):
            raise DesignError(
                'law song2017 applies to single-input systems in controller canonical form'
                " (x_i' = x_(i+1) for i < n, x_n' = a^T x + b u); this (A, B) is not")

    def __init__(self, run: RunTable, eta: float) -> None:
        super().__init__(run, eta)
        self.check_system(run.system)
        A, B = run.system.A, run.system.B
        n = run.n
        self.n = n
        self.T = run.T
        self.T_c = run.T_c
        self.a = A[-1].copy()
        self.b = float(B[-1, 0])
        self.N = n + self.P_ORDER
        self.k = self.K_GAIN
        self.kj = (np.poly1d([1.0, 2.0]) ** (n - 1)).coeffs[::-1][: n - 1]   # k_1 .. k_(n-1)
        self.u_max = run.system.u_max
        # Appendix C with s = T - t and a_j = prod_{l < j} (N + l)/s (a_0 = 1):
        #   w_k = mu sum_{i <= k} C(k, i) a_(k-i) x_i (k < n),
        #   L0 = mu sum_{i < n} C(n, i) a_(n-i) x_i,
        #   L1 = sum_j k_j w_j,  z = w_(n-1) + sum_j k_j w_(j-1)  (j = 1 .. n-1),
        #   U2 = (-a^T x - (L0 + L1 + k z)/mu)/b.
        # mu cancels: with v = M(s) x, M[k, i] = C(k, i) a_(k-i) (rows k = 0..n), the command is
        # U2 = -(a + g^T M(s)) x / b for the fixed weights g below.
        # comb(k, i) = 0 for i > k, so the lags there (clipped to 0) multiply zeros.
        k_idx, i_idx = np.meshgrid(np.arange(n + 1), np.arange(n), indexing='ij')
        self._binom = np.array([[comb(k, i) for i in range(n)] for k in range(n + 1)], float)
        self._lag = np.maximum(k_idx - i_idx, 0)
        g = np.zeros(n + 1)
        g[n] = 1.0                       # L0
        g[1:n] += self.kj                # L1
        g[n - 1] += self.k               # k z: w_(n-1)
        g[:n - 1] += self.k * self.kj    # k z: sum_j k_j w_(j-1)
        self._weights = g
        self._ratios = np.empty(n + 1)
        self._ratios[0] = 1.0
        self._orders = self.N + np.arange(n, dtype=float)
        self.scale = -1.0 / self.b

    def command(self, t: float, x: NDArray) -> float:
        """U2 of Appendix C at maneuver time t (frozen at T_c)."""
        s = self.T - min(t, self.T_c)
        ratios = self._ratios
        np.divide(self._orders, s, out=ratios[1:])
        a = np.cumprod(ratios)
        M = self._binom * a[self._lag]
        return float(-((self.a + self._weights @ M) @ x) / self.b)

    def __call__(self, t: float, x: NDArray) -> tuple[NDArray, NDArray]:
        U = np.array([self.command(t, x)])
        return U.copy(), U

    def gains(self, ts: NDArray) -> NDArray:
        """Rows a + g^T M(s) of command() for each t in ts, as (len(ts), 1, n)."""
        s = self.T - np.minimum(np.asarray(ts, float), self.T_c)
        ratios = np.ones((s.size, self.n + 1))
        ratios[:, 1:] = self._orders[None, :] / s[:, None]
        a = np.cumprod(ratios, axis=1)
        M = self._binom[None] * a[:, self._lag]
        return (self.a + self._weights @ M)[:, None, :]


def naive_law(design: RunTable | HasRunTable):
    """
    Return the baseline run stage of xie_zhou.

    Both Lyapunov solves and inverses at every step.
    """
    from .ple import naive_P
    run = run_table_of(design)
    A, Bn = run.normalized.A, run.normalized.B
    c = -(0.5 + run.eta) * run.system.u_max
    u_max = run.system.u_max

    def law(t: float, x: NDArray) -> tuple[NDArray, NDArray]:
        _, K = naive_P(A, Bn, run.gamma_bar(t))
        U = c * (K @ x)
        return np.clip(U, -u_max, u_max), U
    return law


# 0, 1, 2, ... : the orders k of the Chebyshev basis T_k(x) = cos(k arccos x), sliced per table.
_ORDERS = np.arange(65.0)


def _table_row(breaks: list[float], degree: int, coefs: list[NDArray], s: float) -> NDArray:
    """
    Row of a piecewise Chebyshev table at s (clamped to its piece).

    The basis T_0..T_degree at the piece's x in [-1, 1] is cos(k arccos x), one vectorized
    call (the three-term recurrence in Python took twice as long per call; both are exact to
    a few ulps of the row's size).
    """
    i = min(max(bisect_right(breaks, s) - 1, 0), len(breaks) - 2)
    lo, hi = breaks[i], breaks[i + 1]
    x = max(-1.0, min(1.0, (2.0 * s - lo - hi) / (hi - lo)))
    return np.cos(_ORDERS[:degree + 1] * math.acos(x)) @ coefs[i]


class StatusEvaluator:
    """
    (gamma_bar(t), V(t, x)) per control step from the design's tables, for the status topic.

    V = level_factor n gamma x^T P(gamma) x of the design's run table (Theorem 2's Lyapunov
    function 2 n gamma x^T P x; n gamma x^T P0 x for zhou2020). gamma and the upper triangle of
    P share one coefficient matrix per table piece, with the factor 2 of the off-diagonal terms
    folded in, so x^T P x is one dot product with the upper triangle of x x^T.
    """

    def __init__(self, design: RunTable | HasRunTable):
        run = run_table_of(design)
        n = run.n
        self.T, self.T_c = run.T, run.T_c
        self.gamma_c = run.gamma_c
        self._iu = np.triu_indices(n)
        weight = np.where(self._iu[0] == self._iu[1], 1.0, 2.0)
        gam = run.gain_table.coefs[:, :, :1]
        P = run.P_table.coefs * weight
        self._coefs = [np.ascontiguousarray(c) for c in np.concatenate([gam, P], axis=2)]
        self._breaks = list(run.gain_table.breaks)
        self._deg = run.gain_table.degree
        self._Pc = run.P_c[self._iu] * weight
        self._factor = float(run.level_factor * n)
        self._row0 = self._row(math.log(self.T))

    def _row(self, s: float) -> NDArray:
        return _table_row(self._breaks, self._deg, self._coefs, s)

    def __call__(self, t: float, x: NDArray) -> tuple[float, float]:
        if t >= self.T_c:
            gamma, Pw = self.gamma_c, self._Pc
        else:
            row = self._row0 if t <= 0.0 else self._row(log(self.T - t))
            gamma, Pw = float(row[0]), row[1:]
        return gamma, self.level(gamma, Pw, x)

    def level(self, gamma: float, Pw: NDArray, x: NDArray) -> float:
        """V = level_factor n gamma x^T P x from P's weighted upper triangle Pw (a table row)."""
        xx = np.multiply.outer(x, x)[self._iu]
        return self._factor * gamma * float(np.dot(Pw, xx))


class StepEvaluator:
    """
    One control step in two calls: ``step(t, x) -> (u, U)``, then ``step.status(x) -> (gamma, V)``.

    Equal to ``law(t, x)`` and ``status(t, x)`` (a StatusEvaluator of the law's design) at the t
    of the last call. For the table laws (xie_zhou, zhou2020) the gain, gamma and P tables
    share their pieces, so one Chebyshev basis and one product with the pieces' joined
    coefficients give all three: the input comes first (the controller sends it before its
    bookkeeping), V after from the same row. Other laws (song2017) call the two.
    """

    def __init__(self, law: Law, status: StatusEvaluator) -> None:
        self.law, self._status = law, status
        self._t = 0.0
        table = law if isinstance(law, TableLaw) else None
        if table is not None and (table._deg != status._deg
                                  or list(table._breaks) != list(status._breaks)):
            table = None   # tables of other pieces: the two calls
        self._table_law = table
        if table is None:
            return
        self.T, self.T_c = table.T, table.T_c
        self._breaks = status._breaks
        self._deg = status._deg
        self._split = 1 + status._Pc.size
        self._coefs = [np.ascontiguousarray(np.concatenate([s, k], axis=1))
                       for s, k in zip(status._coefs, table._coefs)]
        self._shape = (table.m, table.n)
        self._frozen = (table._K_c, status.gamma_c, status._Pc)
        self._start = (table._K_0, float(status._row0[0]), status._row0[1:])
        self._gamma, self._Pw = self._start[1:]

    def _row(self, s: float) -> NDArray:
        return _table_row(self._breaks, self._deg, self._coefs, s)

    def __call__(self, t: float, x: NDArray) -> tuple[NDArray, NDArray]:
        """Return (u, U), as ``law(t, x)``; keep gamma_bar(t) and P's row for :meth:`status`."""
        self._t = t
        law = self._table_law
        if law is None:
            return self.law(t, x)
        if t >= self.T_c:
            K, self._gamma, self._Pw = self._frozen
        elif t <= 0.0:
            K, self._gamma, self._Pw = self._start
        else:
            row = self._row(log(self.T - t))
            split = self._split
            K, self._gamma, self._Pw = (row[split:].reshape(self._shape), float(row[0]),
                                        row[1:split])
        return law.inputs(K, x)

    def status(self, x: NDArray) -> tuple[float, float]:
        """Return gamma_bar(t) and V(t, x) at the t of the last call, as the StatusEvaluator."""
        if self._table_law is None:
            return self._status(self._t, x)
        return self._gamma, self._status.level(self._gamma, self._Pw, x)


# The class of each law name: make_law's choice.
LAW_CLASSES: dict[str, type[Law]] = {
    cls.name: cls for cls in (XieZhouLaw, Zhou2020Law, Song2017Law)}
