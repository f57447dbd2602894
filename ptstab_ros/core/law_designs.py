# SPDX-License-Identifier: Apache-2.0
"""How each law is certified: its P(gamma), level sets E(gamma), delta_c, T_f and bound on T."""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from .chebyshev import PiecewiseChebyshev
from .constants import (FLOOR_RETREAT_SHARE, FLOOR_RETREAT_STEP, KINK_GRID, KINK_TOL,
                        LOW_GAMMA_FLOOR, LOW_GAMMA_SHARE, LOW_PIECE_WIDTH, NOISE_FLOOR_C,
                        PSI_MIN_WIDTH, PSI_TOL, STATS_PIECE_WIDTH, STATS_TOL, SUP_CANDIDATES,
                        SUP_XTOL, TABLE_DEGREE, TABLE_MAX_SEGMENTS, TABLE_MIN_WIDTH,
                        TABLE_NOISE_FLOOR, ZHOU_GRID, ZHOU_TOP)
from .laws import Law, Song2017Law, XieZhouLaw, Zhou2020Law
from .ple import delta_bar, NestedPLE
from .system import DesignError, LinearSystem

__all__ = ['LawDesign', 'NestedPLEDesign', 'Song2017Design', 'Zhou2020Design', 'LAW_DESIGNS',
           'LAWS', 'NESTED_PLE_LAWS', 'noise_floor']


# --- helpers ---------------------------------------------------------------------------------
def noise_floor(ple: NestedPLE) -> float:
    """Return the noise floor of the adaptive tables of functions computed from ple's frames."""
    return max(TABLE_NOISE_FLOOR,
               NOISE_FLOOR_C * np.finfo(float).eps
               * float(getattr(ple, 'rounding_condition', 1.0)))


def _even_pieces(lo: float, hi: float, width: float) -> list[float]:
    """Return the breaks of equal pieces of [lo, hi], each at most `width` wide."""
    count = max(1, int(math.ceil((hi - lo) / width - 1e-9)))
    return [lo + (hi - lo) * k / count for k in range(count)] + [hi]


def _sup_on_log_grid(func: Callable[[float], float], lo: float, hi: float, count: int) -> float:
    """Sup of func(gamma) over [lo, hi]: log grid, then a local refinement around the best."""
    from scipy.optimize import minimize_scalar   # 0.2 s to import: on first use
    logs = np.linspace(math.log(lo), math.log(hi), count)
    vals = np.array([func(math.exp(v)) for v in logs])
    k = int(np.argmax(vals))
    best = float(vals[k])
    if 0 < k < count - 1:
        res = minimize_scalar(lambda v: -func(math.exp(v)), bounds=(logs[k - 1], logs[k + 1]),
                              method='bounded', options={'xatol': SUP_XTOL})
        best = max(best, -float(res.fun))
    return best


# --- the laws' designs (strategies) ----------------------------------------------------------
class LawDesign:
    """
    How a law is certified: its Lyapunov matrix P(gamma), level sets and bound on T.

    One subclass per name in LAWS, certifying the law ``law_class`` (of the same name). A
    Design holds one as ``method``. The level set of gamma is
    E(gamma) = {x : level_factor n gamma x^T P(gamma) x <= level_limit}: inside it the law's
    input is unsaturated.
    """

    name = ''
    law_class: type[Law]
    level_factor = 1.0
    level_limit = 1.0
    level_set = ''
    level_text = ''

    def __init__(self, system: LinearSystem, ple: NestedPLE) -> None:
        self.system = system
        self.ple = ple
        self.n = system.n
        self.delta_c = self.T_f = self.T_theorem2 = math.nan
        self.delta_c_floor = 0.0

    def check(self) -> None:
        """Refuse a plant outside the law's own assumptions (beyond Assumption 1)."""

    def schedule(self, requested: str) -> str:
        """Return the schedule the law runs, given the requested one."""
        return requested

    def P(self, gamma: float) -> NDArray:
        """Return the Lyapunov matrix of the law at gamma."""
        raise NotImplementedError

    def gain_row(self, gamma: float) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """P, B_n^T P and the rounding bounds of their entries (see NestedPLE.gain_table_row)."""
        P = self.P(gamma)
        K = self.system.B.T @ P
        return P, K, np.abs(P), np.abs(K)

    def frame_switches(self) -> tuple[float, ...]:
        """Gammas where P changes frame: the run table breaks there."""
        return ()

    def schedule_kinks(self) -> tuple[float, ...]:
        """Gammas where the refined schedule has a kink in a derivative: breaks too."""
        return ()

    def gain_factor(self, eta: float) -> float:
        """C of the law u = sat(-c B^T P(gamma_bar(t)) x): the law class's (Law.gain_factor)."""
        return self.law_class.gain_factor(eta)

    def certify(self, gamma0: float, step: Callable[[str], None]) -> None:
        """Compute delta_c, T_f and T_theorem2 for gamma0; `step` names each stage."""
        raise NotImplementedError

    def bound(self, schedule: str) -> tuple[float, str]:
        """Return the certified bound T must exceed, and what it is."""
        raise NotImplementedError

    def psi_integral(self, u: float) -> float:
        """Return integral_0^u psi_f(1/w) dw = T_f(1/u) of Remark 1 (the refined schedule's)."""
        raise DesignError(f'law {self.name} has no refined schedule')


class NestedPLEDesign(LawDesign):
    """
    This paper's design: P from the nested PLEs (Theorem 1), Theorem 2 and Remark 1.

    V = 2 n gamma x^T P(gamma) x; E(gamma) = {V <= 4}; T > T_f(gamma0) (refined schedule) or
    T > (2n + delta_c)/(2n gamma0) (reciprocal schedule, eq. defT).
    """

    name = 'xie_zhou'
    law_class: type[Law] = XieZhouLaw
    level_factor = 2.0
    level_limit = 4.0
    level_set = 'E(gamma0)'
    level_text = '2 n gamma0 x^T P x'

    def P(self, gamma):
        return self.ple.P(gamma)

    def gain_row(self, gamma):
        return self.ple.gain_table_row(gamma)

    def frame_switches(self):
        return () if self.ple.homogeneous else (self.ple.gamma_switch,)

    def schedule_kinks(self):
        # psi_f = 1 + f/(2n) has a kink where delta-bar_c crosses delta_c, so the second
        # derivatives of psi_integral and of the schedule jump there.
        return tuple(1.0 / u for u in self.psi_kinks if u > 0.0)

    def bound(self, schedule):
        if schedule == 'reciprocal':
            return self.T_theorem2, '(2n + delta_c)/(2n gamma0) of Theorem 2'
        return self.T_f, 'T_f(gamma0) of Remark 1'

    def certify(self, gamma0: float, step: Callable[[str], None]) -> None:
        n = self.n
        self.gamma0 = gamma0
        step('delta_c (the supremum of delta(gamma) over gamma > 0)')
        self._delta_samples: dict[float, float] = {}
        stats = _StatsTable.fit(self._stats_row, 1.0 / gamma0, 1.0 / self.ple.rho_ref,
                                noise_floor(self.ple))
        self.delta_c = self._delta_c()
        self.T_theorem2 = (2 * n + self.delta_c) / (2 * n * gamma0)
        step('T_f (Remark 1)')
        # psi_f itself is read by the certificate (ptstab_ros.core.certificate).
        self.psi_table = self._psi_table(stats)
        self._psi_integral_table = self.psi_table.integral()
        self.T_f = self.psi_integral(1.0 / gamma0)

    def _delta_c(self) -> float:
        """
        Sup over gamma > 0 of lambda_max(2 n gamma dP/dgamma P^-1) (eq. caldc), both limits.

        delta(gamma) = lambda_max(H) has kinks where eigenvalues of H cross, so it is not
        interpolated; the smooth traces are: on [gamma0, inf) by the stats table
        (_StatsTable, in s = ln(1/gamma + 1/rho_ref); the refined schedule needs it anyway), on
        [gamma_floor, gamma0] by a table in ln(gamma), gamma_floor = LOW_GAMMA_FLOOR rho_ref.
        Their adaptive nodes resolve H to STATS_TOL, and delta is recorded at every node; the
        supremum is then refined on delta itself around the SUP_CANDIDATES highest peaks of the
        nodes (between their neighbours; not for an end node whose limit is at least as high)
        and compared with the exact limits at gamma -> inf (block shift) and gamma -> 0
        (critical frame).
        """
        from scipy.optimize import minimize_scalar   # 0.2 s to import: on first use
        ple = self.ple
        top = math.log(self.gamma0)
        floor = math.log(min(LOW_GAMMA_FLOOR * ple.rho_ref, LOW_GAMMA_SHARE * self.gamma0))
        at_inf = ple.h_stats_at(np.inf).delta
        at_zero = -math.inf
        retreated = False
        numerical = (np.linalg.LinAlgError, ValueError, ArithmeticError)
        # Below gamma0 only the reported value of delta_c depends on delta (the schedule runs
        # on gamma >= gamma0): where the small-gamma frame cannot be solved (a badly scaled
        # plant with oscillatory Jordan blocks), the search range is shortened and the range
        # covered is reported as delta_c_floor.
        try:
            at_zero = ple.h_stats_at(0.0).delta
        except numerical:
            self.delta_c_floor = math.exp(floor)
        while floor < top:
            try:
                PiecewiseChebyshev.fit(lambda v: self._stats_at(math.exp(v)), floor, top,
                                       degree=TABLE_DEGREE, tol=STATS_TOL,
                                       initial=_even_pieces(floor, top, LOW_PIECE_WIDTH),
                                       groups=[slice(1, 2), slice(2, 3)],
                                       min_width=TABLE_MIN_WIDTH * (top - floor),
                                       max_segments=TABLE_MAX_SEGMENTS,
                                       noise_floor=noise_floor(ple))
                break
            except numerical:
                floor = min(top, floor + FLOOR_RETREAT_SHARE * (top - floor)
                            + FLOOR_RETREAT_STEP)
                self.delta_c_floor = math.exp(floor)
                retreated = True   # the nodes no longer reach down to the limit at 0
        logs = np.log(np.array(sorted(self._delta_samples)))
        vals = np.array([self._delta_samples[g] for g in sorted(self._delta_samples)])
        best = float(np.max(vals))
        # One search per peak: the nodes that are local maxima, the SUP_CANDIDATES highest.
        padded = np.concatenate([[-np.inf], vals, [-np.inf]])
        peaks = np.nonzero((vals >= padded[:-2]) & (vals >= padded[2:]))[0]
        # A peak at the end node next to a limit at least as high is delta rising to that
        # limit, which is then the supremum there: no search (it would close on the end).
        ends = {0: -math.inf if retreated else at_zero, logs.size - 1: at_inf}
        for k in peaks[np.argsort(-vals[peaks])][:SUP_CANDIDATES]:
            if ends.get(int(k), -math.inf) >= vals[k]:
                continue
            lo, hi = logs[max(k - 1, 0)], logs[min(k + 1, logs.size - 1)]
            if hi > lo:
                def neg_delta(v: float) -> float:
                    try:
                        return -ple.h_stats_at(math.exp(v)).delta
                    except numerical:
                        return math.inf
                res = minimize_scalar(neg_delta, bounds=(lo, hi), method='bounded',
                                      options={'xatol': SUP_XTOL})
                best = max(best, -float(res.fun))
        return float(max(best, at_inf, at_zero))

    def _psi_table(self, stats: '_StatsTable') -> PiecewiseChebyshev:
        """
        psi_f(1/u) = 1 + f/(2n) on u in [0, 1/gamma0], f = min(delta_c, delta-bar_c).

        With u = 1/gamma, T_f(gamma0) = I(1/gamma0), I(u) = integral_0^u psi_f(1/w) dw
        (psi_integral), and the refined schedule (eq. (25)) is I(1/gamma(t)) = T_f (T - t)/T: a
        bounded, monotone integrand (1 <= psi_f <= 1 + delta_c/2n) on a finite interval,
        including the limit gamma -> infinity at u = 0.
        """
        from scipy.optimize import brentq
        u0 = 1.0 / self.gamma0
        # f has kinks where delta-bar_c crosses delta_c: split there so psi is smooth per piece.
        # A crossing counts when the gap changes sign by more than the tables' accuracy (for
        # a homogeneous pair delta-bar_c and delta_c can agree to rounding everywhere).
        grid = stats.grid(KINK_GRID)
        gap = self._dbar(stats.many(grid)) - self.delta_c
        gap[np.abs(gap) <= KINK_TOL * self.delta_c] = 0.0
        kinks = [brentq(lambda u: self._dbar(stats(u)[None, :])[0] - self.delta_c,
                        grid[i], grid[i + 1], xtol=1e-14)
                 for i in np.nonzero(gap[:-1] * gap[1:] < 0)[0]]
        n = self.n
        self.psi_kinks = kinks
        return PiecewiseChebyshev.fit(lambda u: 1.0 + self.f(stats(u)[None, :]) / (2 * n),
                                      0.0, u0, degree=TABLE_DEGREE, tol=PSI_TOL,
                                      initial=sorted(set([0.0, u0] + kinks)),
                                      min_width=PSI_MIN_WIDTH * u0)

    def f(self, stats: NDArray) -> NDArray:
        """F = min(delta_c, delta-bar_c) (Remark 1) from columns (delta, tr H, tr H^2)."""
        return np.minimum(self.delta_c, self._dbar(stats))

    def _stats_row(self, u: float) -> NDArray:
        return self._stats_at(np.inf if u == 0.0 else 1.0 / u)

    def _stats_at(self, gamma: float) -> NDArray:
        """(delta, tr H, tr H^2) at gamma; delta is kept for the supremum search of _delta_c."""
        h = self.ple.h_stats_at(gamma)
        if np.isfinite(gamma):
            self._delta_samples[float(gamma)] = h.delta
        return np.array([h.delta, h.trace, h.trace_sq])

    def _dbar(self, stats: NDArray) -> NDArray:
        """delta-bar_c of Theorem 1 item 6 from columns (delta, tr H, tr H^2)."""
        return delta_bar(stats[..., 1], stats[..., 2], self.n)

    def psi_integral(self, u):
        return float(self._psi_integral_table(u)[0])


class _StatsTable:
    """
    (delta, tr H, tr H^2) on u = 1/gamma in [0, u0], tabulated in s = ln(u + shift).

    shift = 1/rho_ref: the traces are analytic in u near u = 0 (gamma -> inf, the staircase
    limit) and change on the scale of u itself beyond 1/rho_ref (smooth in ln gamma there), so
    in s they are smooth on the whole range on pieces of about equal width, where a table in
    u needs pieces that double in width from u = 0 (for the n = 64 bench system 11 pieces
    from 21 fits, against 3 to 4 in s). Only the traces set the accuracy: delta (column 0) has
    kinks where eigenvalues of H cross, see NestedPLEDesign._delta_c.
    """

    def __init__(self, table: PiecewiseChebyshev, shift: float, u0: float):
        self.table, self.shift, self.u0 = table, shift, u0

    @classmethod
    def fit(cls, row: Callable[[float], NDArray], u0: float, shift: float,
            noise_floor: float = TABLE_NOISE_FLOOR) -> '_StatsTable':
        lo, hi = math.log(shift), math.log(u0 + shift)
        table = PiecewiseChebyshev.fit(
            lambda s: row(max(0.0, math.exp(s) - shift)), lo, hi, degree=TABLE_DEGREE,
            tol=STATS_TOL, groups=[slice(1, 2), slice(2, 3)],
            initial=_even_pieces(lo, hi, STATS_PIECE_WIDTH),
            min_width=TABLE_MIN_WIDTH * (hi - lo), max_segments=TABLE_MAX_SEGMENTS,
            noise_floor=noise_floor)
        return cls(table, shift, u0)

    @property
    def segments(self) -> int:
        return self.table.segments

    def __call__(self, u: float) -> NDArray:
        return self.table(math.log(u + self.shift))

    def many(self, u: NDArray) -> NDArray:
        return self.table.many(np.log(np.asarray(u, float) + self.shift))

    def grid(self, per_segment: int) -> NDArray:
        """Return u on per_segment equal steps in s of every piece, from 0 to u0."""
        b = self.table.breaks
        s = np.concatenate([np.linspace(b[i], b[i + 1], per_segment, endpoint=False)
                            for i in range(self.segments)] + [[b[-1]]])
        u = np.clip(np.exp(s) - self.shift, 0.0, self.u0)
        u[0], u[-1] = 0.0, self.u0
        return u


class Song2017Design(NestedPLEDesign):
    """
    Song et al. 2017 (Appendix C) compared on this paper's design: same gamma0, T, T_c.

    Its law is the unconstrained command of a single-input plant in controller canonical form.
    """

    name = 'song2017'
    law_class: type[Law] = Song2017Law

    def check(self):
        Song2017Law.check_system(self.system)


class Zhou2020Design(LawDesign):
    """
    The single-PLE design of Zhou 2020 (the paper's 'Existing Solution').

    A^T P0 + P0 A - P0 B B^T P0 = -gamma P0, V = n gamma x^T P0 x, E0(gamma) = {V <= 1}, the
    reciprocal schedule and T > (1 + delta_0)/gamma0 with delta_0 = sup over gamma >= gamma0 of
    lambda_max(gamma P0' P0^-1), derived the same way as Theorem 2 (reported under the keys
    delta_c = delta_0, T_f = T_theorem2). Needs Assumption 2.
    """

    name = 'zhou2020'
    law_class: type[Law] = Zhou2020Law
    level_factor = 1.0
    level_limit = 1.0
    level_set = 'E0(gamma0)'
    level_text = 'n gamma0 x^T P0 x'

    def check(self):
        if not self.system.critical_only():
            eig = ', '.join(f'{z:.4g}' for z in self.system.eigenvalues if abs(z.real) > 1e-9)
            raise DesignError(
                'law zhou2020 needs Assumption 2 (every eigenvalue of A on the imaginary axis);'
                f' A has eigenvalue(s) {eig} off the axis: use law xie_zhou')

    def schedule(self, requested):
        return 'reciprocal'

    def P(self, gamma):
        """P0(gamma) = W^-1, (A + gamma/2 I) W + W (A + gamma/2 I)^T = B B^T (Lemma 2)."""
        return self.ple.single_ple(gamma)[0]

    def bound(self, schedule):
        return self.T_theorem2, '(1 + delta_0)/gamma0 of the Zhou 2020 law'

    def certify(self, gamma0: float, step: Callable[[str], None]) -> None:
        step('delta_0 (the supremum of delta(gamma) over gamma >= gamma0, Zhou 2020)')
        # The bound uses dP0/dgamma along the schedule only: gamma >= gamma0.
        top = ZHOU_TOP * max(self.ple.rho_ref, gamma0)
        with np.errstate(all='ignore'):
            delta0 = _sup_on_log_grid(lambda g: self.ple.single_ple(g)[1], gamma0, top,
                                      ZHOU_GRID)
        if not np.isfinite(delta0):
            raise DesignError(
                'law zhou2020: the single PLE of Zhou 2020 cannot be solved accurately for this'
                f' system on gamma in [{gamma0:.3g}, {top:.3g}] (P0 = W^-1 is numerically'
                ' singular there): use law xie_zhou')
        self.delta_c = delta0
        self.T_f = self.T_theorem2 = (1.0 + delta0) / gamma0


LAW_DESIGNS: dict[str, type[LawDesign]] = {
    cls.name: cls for cls in (NestedPLEDesign, Zhou2020Design, Song2017Design)}
LAWS = tuple(LAW_DESIGNS)
# The law designs that differ from NestedPLEDesign only in the law's check and gain factor
# (Song2017Design adds no state): Design.with_law moves between them without a new design.
NESTED_PLE_LAWS = (NestedPLEDesign, Song2017Design)
