# SPDX-License-Identifier: Apache-2.0
"""The certified design: gamma0 from the initial set, delta_c, f(gamma), T_f, T, T_c, gamma_c."""
from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace
import json
import math
from typing import Any, Callable, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray
import scipy.linalg as sla
from scipy.optimize import brentq, minimize_scalar

from .chebyshev import PiecewiseChebyshev
from .constants import (BOUND_SHARE, DT_BISECTIONS, DT_LIMIT, DT_START, FLOOR_RETREAT_SHARE,
                        FLOOR_RETREAT_STEP, GAIN_TOL, GAMMA0_BRACKET_LIMIT, GAMMA0_BRACKET_START,
                        GAMMA0_BRACKET_STEP, GAMMA0_LEVEL_MARGIN, KINK_GRID, KINK_TOL,
                        LOW_GAMMA_FLOOR, LOW_GAMMA_SHARE, LOW_PIECE_WIDTH, NOISE_FLOOR_C,
                        PSI_MIN_WIDTH, PSI_TOL, RUN_MIN_WIDTH, RUN_PIECE_WIDTH, RUN_TABLE_DEGREE,
                        STATS_PIECE_WIDTH, STATS_TOL, SUP_CANDIDATES, SUP_XTOL, TABLE_DEGREE,
                        TABLE_MAX_SEGMENTS, TABLE_MIN_WIDTH, TABLE_NOISE_FLOOR,
                        UNCONTROLLABLE_DISTANCE, ZHOU_GRID, ZHOU_TOP)
from .laws import check_eta, Law, Song2017Law, XieZhouLaw, Zhou2020Law
from .ple import delta_bar, NestedPLE
from .system import as_matrix, check_names, DesignError, LinearSystem, zoh

__all__ = [
    'Omega', 'Ball', 'Ellipsoid', 'PointSet', 'omega_from_dict',
    'DesignSpec', 'Design', 'design', 'SCHEDULES', 'LAWS', 'LawDesign', 'NestedPLEDesign',
    'Song2017Design', 'Zhou2020Design', 'LAW_DESIGNS',
]

SCHEDULES = ('refined', 'reciprocal')


# --- initial sets ----------------------------------------------------------------------------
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


# --- inputs ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class DesignSpec:
    """
    Everything a design is made from (what the MCAP design record stores).

    gamma0 = None: the largest admissible; T = None: automatic (smallest integer above the
    certified bound of the chosen schedule); T_c = None: T - margin.
    """

    A: ArrayLike
    B: ArrayLike
    u_max: float = 1.0
    omega: Omega = field(default_factory=lambda: Ball(1.0))
    gamma0: float | None = None
    T: float | None = None
    T_c: float | None = None
    margin: float = 0.2
    eta: float = 5.0
    schedule: str = 'refined'
    law: str = 'xie_zhou'

    def to_dict(self) -> dict:
        # LinearSystem takes any array-like A, B (as_matrix converts and checks them).
        sysd = LinearSystem(cast(NDArray, self.A), cast(NDArray, self.B), self.u_max, check=False)
        return {'A': sysd.A.tolist(), 'B': sysd.B.tolist(), 'u_max': float(self.u_max),
                'omega': self.omega.to_dict(), 'gamma0': self.gamma0, 'T': self.T,
                'T_c': self.T_c, 'margin': self.margin, 'eta': self.eta,
                'schedule': self.schedule, 'law': self.law}

    @classmethod
    def from_dict(cls, d: dict) -> 'DesignSpec':
        return cls(A=np.array(d['A'], float), B=np.array(d['B'], float), u_max=float(d['u_max']),
                   omega=omega_from_dict(d['omega']), gamma0=d.get('gamma0'), T=d.get('T'),
                   T_c=d.get('T_c'), margin=float(d.get('margin', 0.2)),
                   eta=float(d.get('eta', 5.0)), schedule=d.get('schedule', 'refined'),
                   law=d.get('law', 'xie_zhou'))


# --- helpers ---------------------------------------------------------------------------------
def _noise_floor(ple: NestedPLE) -> float:
    """Return the noise floor of the adaptive tables of functions computed from ple's frames."""
    return max(TABLE_NOISE_FLOOR,
               NOISE_FLOOR_C * np.finfo(float).eps * float(getattr(ple, 'unit_condition', 1.0)))


def _even_pieces(lo: float, hi: float, width: float) -> list[float]:
    """Return the breaks of equal pieces of [lo, hi], each at most `width` wide."""
    count = max(1, int(math.ceil((hi - lo) / width - 1e-9)))
    return [lo + (hi - lo) * k / count for k in range(count)] + [hi]


def _largest_admissible(level: Callable[[float], float], limit: float, what: str) -> float:
    """Largest gamma with level(gamma) <= limit; level is increasing in gamma."""
    def phi(v):
        return math.log(level(math.exp(v))) - math.log(limit)
    lo, hi = -GAMMA0_BRACKET_START, GAMMA0_BRACKET_START
    while phi(lo) > 0:
        lo -= GAMMA0_BRACKET_STEP
        if lo < -GAMMA0_BRACKET_LIMIT:
            raise DesignError(f'no admissible gamma0 found for {what}: the initial set is too'
                              ' large')
    while phi(hi) < 0:
        hi += GAMMA0_BRACKET_STEP
        if hi > GAMMA0_BRACKET_LIMIT:
            break
    v = brentq(phi, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    g = math.exp(v)
    while level(g) > limit:  # land on the admissible side of the boundary
        g = math.nextafter(g, 0.0)
    return g


def _sup_on_log_grid(func: Callable[[float], float], lo: float, hi: float, count: int) -> float:
    """Sup of func(gamma) over [lo, hi]: log grid, then a local refinement around the best."""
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

    One subclass per name in LAWS. A Design holds one as ``method``; `make_law` builds the
    run-stage law from ``method.law_class``. The level set of gamma is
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
        """C of the law u = sat(-c B^T P(gamma_bar(t)) x)."""
        raise DesignError(f'law {self.name} is not a saturated linear feedback: it has no'
                          ' sampled-loop gain')

    def certify(self, gamma0: float, step: Callable[[str], None]) -> None:
        """Compute delta_c, T_f and T_theorem2 for gamma0; `step` names each stage."""
        raise NotImplementedError

    def bound(self, schedule: str) -> tuple[float, str]:
        """Return the certified bound T must exceed, and what it is."""
        raise NotImplementedError

    def K(self, u: float) -> float:
        """Return the K of the refined schedule at u (Remark 1)."""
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
        # psi_f = 1 + f/(2n) has a kink where delta-bar_c crosses delta_c, so K'' and the
        # schedule's second derivative jump there.
        return tuple(1.0 / u for u in self.psi_kinks if u > 0.0)

    def gain_factor(self, eta):
        return 0.5 + eta

    def bound(self, schedule):
        if schedule == 'reciprocal':
            return self.T_theorem2, '(2n + delta_c)/(2n gamma0) of Theorem 2'
        return self.T_f, 'T_f(gamma0) of Remark 1'

    def certify(self, gamma0, step):
        n = self.n
        self.gamma0 = gamma0
        step('delta_c (the supremum of delta(gamma) over gamma > 0)')
        self._delta_samples: dict[float, float] = {}
        stats = _StatsTable.fit(self._stats_row, 1.0 / gamma0, 1.0 / self.ple.rho_ref,
                                _noise_floor(self.ple))
        self.delta_c = self._delta_c()
        self.T_theorem2 = (2 * n + self.delta_c) / (2 * n * gamma0)
        step('T_f (Remark 1)')
        # psi_f itself is read by the certificate (ptstab_ros.core.certificate).
        self.psi_table = self._psi_table(stats)
        self._K_table = self.psi_table.integral()
        self.T_f = self.K(1.0 / gamma0)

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
                                       noise_floor=_noise_floor(ple))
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

        With u = 1/gamma, T_f(gamma0) = K(1/gamma0), K(u) = integral_0^u psi_f(1/w) dw, and the
        refined schedule (eq. refinedgamma) is K(1/gamma(t)) = T_f (T - t)/T: a bounded,
        monotone integrand (1 <= psi_f <= 1 + delta_c/2n) on a finite interval, including the
        limit gamma -> infinity at u = 0.
        """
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

    def K(self, u):
        return float(self._K_table(u)[0])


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

    def gain_factor(self, eta):
        return LawDesign.gain_factor(self, eta)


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

    def gain_factor(self, eta):
        return 1.0

    def bound(self, schedule):
        return self.T_theorem2, '(1 + delta_0)/gamma0 of the Zhou 2020 law'

    def certify(self, gamma0, step):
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


# --- the design ------------------------------------------------------------------------------
# Called with the name of each design phase as it starts (ptstab_ros.progress installs one).
progress_hook: Callable[[str], None] | None = None


class Design:
    """
    A frozen, serializable design; everything the run stage evaluates is precomputed.

    Attributes (paper names): n, m, gamma0, gamma0_max, delta_c, T_f (Remark 1),
    T_theorem2 = (2n + delta_c)/(2n gamma0) (eq. defT), T, T_c, gamma_c (Remark 2), eta,
    schedule, law. `bound` is the certified bound T must exceed for the chosen law/schedule;
    `method` is the law's LawDesign.
    """

    def __init__(self, spec: DesignSpec):
        self._step = 'the inputs'
        try:
            self._build(spec)
        except DesignError:
            raise
        except (np.linalg.LinAlgError, ValueError, ArithmeticError, RuntimeError) as exc:
            # Numerical failures of the solvers, named by the design step they stopped, with
            # the measure that says whether the pair is numerically uncontrollable.
            raise DesignError(f'the design failed computing {self._step}: {exc}'
                              f' ({self._diagnosis()})') from exc

    def _diagnosis(self) -> str:
        """Say why a solver may fail: the distance to uncontrollability, cond(P~)."""
        system = getattr(self, 'system', None)
        if system is None:
            return "see README, 'What the package handles'"
        dist = system.uncontrollability_distance()
        if dist < UNCONTROLLABLE_DISTANCE:
            return (f'the pair (A, B) is numerically uncontrollable: its distance to'
                    f' uncontrollability, min sigma_min([A - z I, B])/(||A|| + ||B||) at the'
                    f' eigenvalues z of A, is {dist:.2g} < {UNCONTROLLABLE_DISTANCE:g}')
        cond = float(getattr(getattr(self, 'ple', None), 'unit_condition', math.nan))
        where = (f'cond(P~) = {cond:.2g} at the frame switch' if cond > 1.0 else
                 'a frame could not be solved at the switch')
        return (f'the pair (A, B) is not close to uncontrollable (distance to uncontrollability'
                f' {dist:.2g} relative to ||A|| + ||B||, threshold {UNCONTROLLABLE_DISTANCE:g});'
                f' the nested PLEs are ill conditioned in double precision for it ({where}): a'
                " better scaled state basis or more inputs may help; see README, 'What the"
                " package handles'")

    def _enter(self, step: str) -> None:
        self._step = step
        if progress_hook is not None:
            progress_hook(step)

    def _build(self, spec: DesignSpec) -> None:
        if not isinstance(spec.omega, Omega):
            raise DesignError('omega must be an initial set (Ball, Ellipsoid or PointSet), got'
                              f' {spec.omega!r}')
        check_names(spec.schedule, SCHEDULES, 'schedule')
        check_names(spec.law, LAWS, 'law')
        self.eta = check_eta(spec.eta)
        if not (np.isfinite(spec.margin) and spec.margin > 0):
            raise DesignError(f'margin (T - T_c) must be a finite number > 0, got {spec.margin}')
        self.spec = spec
        # LinearSystem takes any array-like A, B (as_matrix converts and checks them).
        self.system = LinearSystem(cast(NDArray, spec.A), cast(NDArray, spec.B), spec.u_max)
        self.n, self.m = self.system.n, self.system.m
        n = self.n
        if isinstance(spec.omega, Ellipsoid) and spec.omega.Q.shape[0] != n:
            raise DesignError(f'omega Q must be {n}x{n}, got'
                              f' {spec.omega.Q.shape[0]}x{spec.omega.Q.shape[1]}')
        if isinstance(spec.omega, PointSet) and spec.omega.points.shape[1] != n:
            raise DesignError(f'omega points must have {n} coordinates, got'
                              f' {spec.omega.points.shape[1]}')
        # |u_i| <= u_max is |v_i| <= 1 for B_n = u_max B: the paper's unit bound.
        self.normalized = LinearSystem(self.system.A, self.system.B * spec.u_max, 1.0)
        self._enter('the frames of the nested PLEs (staircase and critical modes)')
        self.ple = NestedPLE(self.normalized)
        self.method = LAW_DESIGNS[spec.law](self.normalized, self.ple)
        self.method.check()
        self.law = spec.law
        self.schedule = self.method.schedule(spec.schedule)
        self._enter('gamma0 (the largest gamma with Omega inside E(gamma))')
        self.gamma0_max, self.gamma0 = self._gamma0(spec)
        self.method.certify(self.gamma0, self._enter)
        self.delta_c, self.delta_c_floor = self.method.delta_c, self.method.delta_c_floor
        self.T_f, self.T_theorem2 = self.method.T_f, self.method.T_theorem2
        self.bound, what = self.method.bound(self.schedule)
        if spec.T is None or spec.T == 0:
            self.T = float(math.floor(self.bound) + 1)
        else:
            T = float(spec.T)
            if not (np.isfinite(T) and T > self.bound):
                raise DesignError(
                    f'T = {T:g} is below the certified bound: T must exceed {what} ='
                    f' {self.bound:.6g} (gamma0 = {self.gamma0:.6g})')
            self.T = T
        if spec.T_c is None or spec.T_c == 0:
            self.T_c = self.T - float(spec.margin)
        else:
            self.T_c = float(spec.T_c)
        if not (np.isfinite(self.T_c) and 0 < self.T_c < self.T):
            raise DesignError(f'T_c must satisfy 0 < T_c < T = {self.T:g}, got T_c = {self.T_c:g}')
        self.gamma_c = self.gamma_of_t(self.T_c)
        self._enter('the run-stage table of B^T P(gamma_bar(t))')
        self._run_pieces: dict[tuple[float, float, float], PiecewiseChebyshev] = {}
        self._build_run_table()

    def _gamma0(self, spec: DesignSpec) -> tuple[float, float]:
        """(largest admissible gamma0, the design's gamma0): Omega inside E(gamma0)."""
        method = self.method
        scale = method.level_factor * self.n

        def level(g: float) -> float:
            return scale * g * spec.omega.level(method.P(g))
        # Strictly inside: the certificate bounds the level with its rounding allowance
        # (ptstab_ros.core.certificate), which must still find it <= the limit.
        largest = _largest_admissible(level, method.level_limit * (1.0 - GAMMA0_LEVEL_MARGIN),
                                      method.level_set)
        if spec.gamma0 is None or spec.gamma0 == 0:
            return largest, largest
        g0 = float(spec.gamma0)
        if not (np.isfinite(g0) and g0 > 0):
            raise DesignError(f'gamma0 must be a finite number > 0 (or 0 for automatic), got {g0}')
        v = level(g0)
        if v > method.level_limit:
            raise DesignError(
                f'gamma0 = {g0:.6g} is not admissible: the initial set is not inside'
                f' {method.level_set} (max {method.level_text} = {v:.6g} >'
                f' {method.level_limit:g}); the largest admissible gamma0 is {largest:.6g}')
        return largest, g0

    def P(self, gamma: float) -> NDArray:
        """Return the law's Lyapunov matrix at gamma: P of the nested PLEs, P0 for zhou2020."""
        return self.method.P(gamma)

    # --- schedules --------------------------------------------------------------------------
    def gamma_of_t(self, t: float) -> float:
        """Return the schedule gamma(t) on [0, T) (not truncated): Theorem 2 or Remark 1."""
        t = float(t)
        if not (0.0 <= t < self.T):
            raise ValueError(f'gamma(t) is defined for 0 <= t < T = {self.T}, got {t}')
        if self.schedule == 'reciprocal':
            return self.T * self.gamma0 / (self.T - t)
        target = self.T_f * (self.T - t) / self.T
        if target >= self.T_f:
            return self.gamma0
        K = self.method.K
        u = brentq(lambda u: K(u) - target, 0.0, 1.0 / self.gamma0, xtol=1e-16,
                   rtol=4 * np.finfo(float).eps)
        return 1.0 / u

    def t_of_gamma(self, gamma: float) -> float:
        """Inverse of the schedule: the time at which gamma is reached."""
        if self.schedule == 'reciprocal':
            return self.T * (1.0 - self.gamma0 / gamma)
        return self.T * (1.0 - self.method.K(1.0 / gamma) / self.T_f)

    def gamma_bar(self, t: float) -> float:
        """
        Return the truncated schedule of Remark 2.

        gamma(t) before T_c, gamma_c after (gamma0 before 0).
        """
        if t >= self.T_c:
            return self.gamma_c
        if t <= 0.0:
            return self.gamma0
        return float(self.run_table(math.log(self.T - t))[0])

    # --- the run-stage table ---------------------------------------------------------------
    def _gain_row(self, t: float) -> NDArray:
        """
        Gamma, B^T P, upper P, then the rounding bounds of the same entries.

        The bounds (see NestedPLE.gain_table_row) only set the table's per-entry accuracy.
        """
        g = self.gamma_of_t(min(max(t, 0.0), self.T_c))
        P, K, Pb, Kb = self.method.gain_row(g)
        iu = np.triu_indices(self.n)
        return np.concatenate([[g], K.ravel(), P[iu], Kb.ravel(), Pb[iu]])

    def _table_breaks(self, lo: float, hi: float) -> list[float]:
        """
        Pieces of RUN_PIECE_WIDTH from hi down to lo, breaks where P changes frame or gamma kinks.

        The frame switch (NestedPLE: gamma_switch): the two frames agree only to their
        rounding, which would stall the refinement there. A kink of the schedule (where f =
        min(delta_c, delta-bar_c) switches branch) would be refined down to RUN_MIN_WIDTH
        without ever reaching the table's accuracy (for the paper's example 17 fits of one
        piece, to 1.5e-10).
        """
        count = max(1, int(math.ceil((hi - lo) / RUN_PIECE_WIDTH - 1e-9)))
        breaks = {hi - k * RUN_PIECE_WIDTH for k in range(count)} | {lo}
        kinks = self.method.schedule_kinks() if self.schedule == 'refined' else ()
        for switch in self.method.frame_switches() + kinks:
            if self.gamma0 < switch < self.gamma_c:
                breaks.add(math.log(self.T - self.t_of_gamma(switch)))
        return sorted(b for b in breaks if lo <= b <= hi)

    def _build_run_table(self) -> None:
        """
        Gamma, B^T P and P along the schedule as piecewise Chebyshev series in s = ln(T - t).

        Both schedules blow up like 1/(T - t) (Remark 1: K(u) ~ psi_f(inf) u near u = 0), so in
        s the entries are smooth exponentials of bounded rate (up to 2 mu_c - 1): segments of
        equal width in s, no crowding near T_c.
        """
        n, m = self.n, self.m
        nk = m * n
        lo, hi = math.log(self.T - self.T_c), math.log(self.T)
        iu = np.triu_indices(n)
        diag = np.nonzero(iu[0] == iu[1])[0]
        nv = 1 + nk + iu[0].size
        Bn = self.normalized.B

        def natural_scale(vals: NDArray) -> NDArray:
            # |P_ij| <= sqrt(P_ii P_jj) and |(B^T P)_ij| <= sqrt((B^T P B)_ii P_jj): entries
            # of a graded P (an integrator chain's spans gamma^1 .. gamma^(2n-1)) are each
            # interpolated to GAIN_TOL of their own size, not of the largest entry's; but
            # never below what rounding leaves of them (the bound columns, BOUND_SHARE).
            Pd = np.abs(vals[:, 1 + nk + diag])
            K = vals[:, 1:1 + nk].reshape(-1, m, n)
            bpb = np.abs(np.einsum('pij,ji->pi', K, Bn))
            Ks = np.sqrt(bpb[:, :, None] * Pd[:, None, :]).reshape(-1, nk)
            Ps = np.sqrt(Pd[:, iu[0]] * Pd[:, iu[1]])
            own = np.hstack([np.abs(vals[:, :1]), Ks, Ps])
            floor = np.hstack([np.zeros((vals.shape[0], 1)), BOUND_SHARE * vals[:, nv:]])
            scale = np.maximum(own, floor)
            # The bounds jump where the frame changes; they are not interpolated (scale 0).
            return np.hstack([scale, np.zeros_like(vals[:, nv:])])
        # Each initial piece is refined on its own (as one fit over all of them would), so a
        # piece a design with the same T already fitted (Design.retimed: another T_c) is the
        # same series; it is taken from the cache the copies share.
        breaks = self._table_breaks(lo, hi)
        parts = []
        for a, b in zip(breaks[:-1], breaks[1:]):
            key = (self.T, a, b)
            part = self._run_pieces.get(key)
            if part is None:
                part = PiecewiseChebyshev.fit(
                    lambda s: self._gain_row(self.T - math.exp(s)), a, b,
                    degree=RUN_TABLE_DEGREE, tol=GAIN_TOL, column_scale=natural_scale,
                    min_width=RUN_MIN_WIDTH, noise_floor=_noise_floor(self.ple))
                self._run_pieces[key] = part
            parts.append(part)
        joined = [breaks[0]] + [x for part in parts for x in part.breaks[1:]]
        coefs = np.concatenate([part.coefs[:, :, :nv] for part in parts])
        self.run_table = PiecewiseChebyshev(joined, coefs[:, :, :1 + nk])
        self.P_table = PiecewiseChebyshev(joined, coefs[:, :, 1 + nk:])
        self.run_table.tail = self.P_table.tail = max(part.tail for part in parts)
        row = self._gain_row(self.T_c)
        self.K_c = row[1:1 + nk].reshape(m, n)
        Pc = np.zeros((n, n))
        Pc[iu] = row[1 + nk:nv]
        self.P_c = Pc + np.triu(Pc, 1).T

    def P_bar(self, t: float) -> NDArray:
        """P(gamma_bar(t)) from the table (for V and the status)."""
        if t >= self.T_c:
            return self.P_c
        n = self.n
        P = np.zeros((n, n))
        iu = np.triu_indices(n)
        P[iu] = self.P_table(math.log(self.T - max(t, 0.0)))
        return P + np.triu(P, 1).T

    def sampled_spectral_radius(self, dt: float, eta: float | None = None) -> float:
        """
        Spectral radius of the sampled loop after T_c: x+ = (Ad - c Bd B^T P(gamma_c)) x.

        The paper's claims are for continuous time; a zero-order-hold loop with sample time dt
        keeps them near the origin only if this is < 1 (the frozen gain is the largest one).
        For the paper example with eta = 5 that takes dt <= about 1 ms.
        """
        eta = self.eta if eta is None else check_eta(eta)
        Ad, Bd = zoh(self.system.A, self.system.B, float(dt))
        c = self.method.gain_factor(eta) * self.system.u_max
        return float(np.max(np.abs(np.linalg.eigvals(Ad - c * Bd @ self.K_c))))

    def max_sample_time(self, eta: float | None = None) -> float:
        """Largest dt with sampled_spectral_radius(dt) < 1 (doubling, then bisection)."""
        lo, hi = DT_START, DT_START
        while self.sampled_spectral_radius(hi, eta) < 1.0 and hi < DT_LIMIT:
            lo, hi = hi, hi * 2.0
        for _ in range(DT_BISECTIONS):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self.sampled_spectral_radius(mid, eta) < 1.0 else (lo, mid)
        return lo

    def with_law(self, law: str) -> 'Design':
        """
        Return Design(spec with another law), reusing what the two designs share.

        The laws designed on this paper's nested PLEs (xie_zhou, and song2017: Song et al.
        compared on the same gamma0, T and T_c) share P(gamma), gamma0, delta_c, T_f and the
        run table; only the law's own check of the plant and its gain factor differ, so the
        result is this design with the other law's method (`ptstab reproduce` compares the
        two). Any other pair is designed anew.
        """
        check_names(law, LAWS, 'law')
        target = LAW_DESIGNS[law]
        if not (type(self.method) in NESTED_PLE_LAWS and target in NESTED_PLE_LAWS):
            return Design(replace(self.spec, law=law))
        method = object.__new__(target)
        method.__dict__.update(self.method.__dict__)
        method.check()
        new = copy.copy(self)
        new.spec = replace(self.spec, law=law)
        new.method, new.law = method, law
        new.schedule = method.schedule(new.spec.schedule)
        return new

    def retimed(self, T: float, T_c: float, eta: float | None = None) -> 'Design':
        """
        Return this design with another T, T_c (and eta): only the schedule's run table is rebuilt.

        P(gamma), gamma0, delta_c, f and T_f do not depend on T, so the result equals
        Design(spec with T, T_c, eta) at a fraction of its cost (used by the certificate's
        choice of T_c and T, ptstab_ros.core.certificate). With the same T, the table's pieces
        this design (or another copy) already fitted are reused: only the pieces near the new
        T_c are fitted.
        """
        T, T_c = float(T), float(T_c)
        spec = replace(self.spec, T=T, T_c=T_c, eta=self.eta if eta is None else check_eta(eta))
        if not (np.isfinite(T) and T > self.bound):
            raise DesignError(f'T = {T:g} is below the certified bound {self.bound:.6g}')
        if not (np.isfinite(T_c) and 0 < T_c < T):
            raise DesignError(f'T_c must satisfy 0 < T_c < T = {T:g}, got T_c = {T_c:g}')
        new = copy.copy(self)
        new.spec, new.T, new.T_c, new.eta = spec, T, T_c, float(spec.eta)
        new.gamma_c = new.gamma_of_t(new.T_c)
        new._build_run_table()
        return new

    # --- output -----------------------------------------------------------------------------
    def touching_point(self) -> NDArray:
        """
        Return the point of Omega on the boundary of E(gamma0).

        (Omega.touching_point of P(gamma0)).
        """
        return self.spec.omega.touching_point(self.P(self.gamma0))

    def summary(self) -> dict:
        """Return the JSON keys of `ptstab design --json`."""
        return {'n': self.n, 'm': self.m, 'gamma0': self.gamma0, 'T_f': self.T_f,
                'T_theorem2': self.T_theorem2, 'T': self.T, 'T_c': self.T_c,
                'gamma_c': self.gamma_c, 'delta_c': self.delta_c}

    def to_dict(self) -> dict:
        """Return the inputs and results: what an MCAP design record holds."""
        from .. import __version__
        d: dict[str, Any] = {'spec': self.spec.to_dict(), 'version': __version__}
        d.update(self.summary())
        d.update({'gamma0_max': self.gamma0_max, 'delta_c_floor': self.delta_c_floor,
                  'bound': self.bound, 'eta': self.eta, 'schedule': self.schedule,
                  'law': self.law, 'u_max': self.system.u_max,
                  'omega': self.spec.omega.to_dict(), 'A': self.system.A.tolist(),
                  'B': self.system.B.tolist()})
        return d

    def to_json(self) -> str:
        """to_dict as JSON with sorted keys."""
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> Design:
        """Rebuild from a design record (the stored inputs; results are recomputed)."""
        return cls(DesignSpec.from_dict(d['spec']))


def design(spec: DesignSpec | None = None, **kwargs) -> Design:
    """Build a Design from a DesignSpec or keyword arguments of DesignSpec."""
    if spec is None:
        spec = DesignSpec(**kwargs)
    return Design(spec)
