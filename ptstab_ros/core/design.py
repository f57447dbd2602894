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

from .chebyshev import PiecewiseChebyshev
from .constants import (BOUND_SHARE, DT_BISECTIONS, DT_LIMIT, DT_START, GAIN_TOL,
                        GAMMA0_BRACKET_LIMIT, GAMMA0_BRACKET_START, GAMMA0_BRACKET_STEP,
                        GAMMA0_LEVEL_MARGIN, GAMMA0_LEVEL_MARGIN_EXTENDED,
                        RUN_MIN_WIDTH, RUN_PIECE_WIDTH, RUN_TABLE_DEGREE,
                        UNCONTROLLABLE_DISTANCE)
from .initial_sets import Ball, Ellipsoid, Omega, omega_from_dict, PointSet
from .law_designs import (LAW_DESIGNS, LawDesign, LAWS, NESTED_PLE_LAWS, NestedPLEDesign,
                          noise_floor, Song2017Design, Zhou2020Design)
from .laws import check_eta
from .ple import NestedPLE
from .run_table import RunTable
from .system import check_names, DesignError, LinearSystem, zoh

# The initial sets and the law designs are re-exported: callers import them from here.
__all__ = [
    'Omega', 'Ball', 'Ellipsoid', 'PointSet', 'omega_from_dict',
    'DesignSpec', 'Design', 'design', 'SCHEDULES', 'LAWS', 'LawDesign', 'NestedPLEDesign',
    'Song2017Design', 'Zhou2020Design', 'LAW_DESIGNS',
]

SCHEDULES = ('refined', 'reciprocal')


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
    from scipy.optimize import brentq   # 0.2 s to import: not in every process that imports core
    v = brentq(phi, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    g = math.exp(v)
    while level(g) > limit:  # land on the admissible side of the boundary
        g = math.nextafter(g, 0.0)
    return g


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

    def __init__(self, spec: DesignSpec, defer_table: bool = False):
        """
        Design for spec, its run-stage table built now or, with defer_table, on first use.

        The table is most of a large plant's design (16 of 20 s for a 20-state one). The
        certificate (ptstab_ros.core.certificate.certified_design) defers it: a design it only
        searches from (another T) never builds one, and a P(gamma) it cannot verify is
        refused before any table. A deferred table is built on the thread that first reads
        it: every design a caller receives has its table (certified_design builds it).
        """
        self._step = 'the inputs'
        self._run: RunTable | None = None
        self._guarded(lambda: self._build(spec, defer_table))

    def _guarded(self, build: Callable[[], None]) -> None:
        try:
            build()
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

    def _build(self, spec: DesignSpec, defer_table: bool) -> None:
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
        self._run_pieces: dict[tuple[float, float, float], PiecewiseChebyshev] = {}
        if not defer_table:
            self._table()

    def _table(self) -> RunTable:
        if self._run is None:
            self._guarded(self._build_run_table)
        assert self._run is not None
        return self._run

    @property
    def run(self) -> RunTable:
        """Return the run-stage table (built here on first use when the design deferred it)."""
        return self._table()

    @run.setter
    def run(self, value: RunTable) -> None:
        self._run = value

    def _gamma0(self, spec: DesignSpec) -> tuple[float, float]:
        """(largest admissible gamma0, the design's gamma0): Omega inside E(gamma0)."""
        method = self.method
        scale = method.level_factor * self.n

        def level(g: float) -> float:
            return scale * g * spec.omega.level(method.P(g))
        # Strictly inside: the certificate bounds the level with its rounding allowance
        # (ptstab_ros.core.certificate), which must still find it <= the limit.
        extended = getattr(getattr(method, 'ple', None), 'extended', False)
        margin = GAMMA0_LEVEL_MARGIN_EXTENDED if extended else GAMMA0_LEVEL_MARGIN
        largest = _largest_admissible(level, method.level_limit * (1.0 - margin),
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
        from scipy.optimize import brentq
        integral = self.method.psi_integral
        u = brentq(lambda u: integral(u) - target, 0.0, 1.0 / self.gamma0, xtol=1e-16,
                   rtol=4 * np.finfo(float).eps)
        return 1.0 / u

    def t_of_gamma(self, gamma: float) -> float:
        """Inverse of the schedule: the time at which gamma is reached."""
        if self.schedule == 'reciprocal':
            return self.T * (1.0 - self.gamma0 / gamma)
        return self.T * (1.0 - self.method.psi_integral(1.0 / gamma) / self.T_f)

    def gamma_bar(self, t: float) -> float:
        """Return the truncated schedule of Remark 2 (RunTable.gamma_bar)."""
        return self.run.gamma_bar(t)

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

        Both schedules blow up like 1/(T - t) (Remark 1: psi_integral(u) ~ psi_f(inf) u near
        u = 0), so in s the entries are smooth exponentials of bounded rate (up to 2 mu_c - 1):
        segments of equal width in s, no crowding near T_c.
        """
        self._enter('the run-stage table of B^T P(gamma_bar(t))')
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
                    min_width=RUN_MIN_WIDTH, noise_floor=noise_floor(self.ple))
                self._run_pieces[key] = part
            parts.append(part)
        joined = [breaks[0]] + [x for part in parts for x in part.breaks[1:]]
        coefs = np.concatenate([part.coefs[:, :, :nv] for part in parts])
        gain_table = PiecewiseChebyshev(joined, coefs[:, :, :1 + nk])
        P_table = PiecewiseChebyshev(joined, coefs[:, :, 1 + nk:])
        gain_table.tail = P_table.tail = max(part.tail for part in parts)
        row = self._gain_row(self.T_c)
        Pc = np.zeros((n, n))
        Pc[iu] = row[1 + nk:nv]
        self._run = RunTable(
            law=self.law, system=self.system, normalized=self.normalized, eta=self.eta,
            gamma0=self.gamma0, T=self.T, T_c=self.T_c, gamma_c=self.gamma_c,
            level_factor=float(self.method.level_factor), gain_table=gain_table,
            P_table=P_table, K_c=row[1:1 + nk].reshape(m, n), P_c=Pc + np.triu(Pc, 1).T)

    @property
    def run_table(self) -> PiecewiseChebyshev:
        """Return gamma_bar and B_n^T P along the schedule (RunTable.gain_table)."""
        return self.run.gain_table

    @property
    def P_table(self) -> PiecewiseChebyshev:
        """Return the upper triangle of P along the schedule (RunTable.P_table)."""
        return self.run.P_table

    @property
    def K_c(self) -> NDArray:
        """Return B_n^T P(gamma_c), the gain frozen after T_c (Remark 2)."""
        return self.run.K_c

    @property
    def P_c(self) -> NDArray:
        """Return P(gamma_c)."""
        return self.run.P_c

    def P_bar(self, t: float) -> NDArray:
        """P(gamma_bar(t)) from the table (RunTable.P_bar; for V and the status)."""
        return self.run.P_bar(t)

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
        new.run = replace(self.run, law=law, level_factor=float(method.level_factor))
        return new

    def retimed(self, T: float, T_c: float, eta: float | None = None,
                defer_table: bool = False) -> 'Design':
        """
        Return this design with another T, T_c (and eta): only the schedule's run table is rebuilt.

        P(gamma), gamma0, delta_c, f and T_f do not depend on T, so the result equals
        Design(spec with T, T_c, eta) at a fraction of its cost (used by the certificate's
        choice of T_c and T, ptstab_ros.core.certificate). With the same T, the table's pieces
        this design (or another copy) already fitted are reused: only the pieces near the new
        T_c are fitted. defer_table: the table is built on first use (as in Design).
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
        new._run = None
        if not defer_table:
            new._table()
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
