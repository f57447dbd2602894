# SPDX-License-Identifier: Apache-2.0
"""
How conservative is the certificate (`ptstab margin`, the API's ``margin``).

Certified T vs the T the law needs vs the time-optimal limit. (In the code ``margin`` is
T - T_c, the parameter; only the user-facing command and API function keep the name for
this report.)
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import math
from typing import Any, Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray
import scipy.linalg as sla

from .constants import PLOT_ATOL, QUANTILE_CLIP, RATIO_FLOOR
from .design import Design
from .initial_sets import Ball, Ellipsoid
from .law_designs import LAW_DESIGNS
from .laws import make_law, TableLaw
from .system import as_vector, DesignError, zoh

__all__ = [
    'StretchedLaw', 'stretched_design', 'boundary_map', 'touch_direction', 'boundary_directions',
    'final_ratios', 'stretched_run', 'ObservedTime', 'observed_time', 'TimeOptimal',
    'time_optimal', 'Conservatism', 'conservatism',
]

EPSILON = 1e-6          # ||x(T')|| <= EPSILON ||x(0)||: the target of `ptstab check`
SATURATED_LAWS = tuple(name for name, cls in LAW_DESIGNS.items() if cls.law_class.saturated)


# --- the law with a stretched schedule ---------------------------------------------------------
class StretchedLaw:
    """
    The design's law with its schedule stretched (or compressed) from T to T' <= T.

    Same gamma0, same eta (same law factor), truncation at T_c' = T' - margin with
    margin = T - T_c of the design.

    Notes
    -----
    Both schedules depend on t only through (T - t)/T: the refined one (eq. (25), Remark 1) is
    I(1/gamma(t)) = T_f (T - t)/T, where I (psi_integral) and T_f depend on gamma0 alone, and
    the reciprocal one (Theorem 2, and Zhou 2020) is gamma(t) = gamma0 T/(T - t). Hence the
    schedule for T' is gamma'(t') = gamma(t' T/T') exactly, and the truncated schedule of
    Remark 2 is gamma_bar'(t') = gamma(min(t', T_c') T/T'). For T' <= T the rescaled time
    min(t', T_c') T/T' <= T - margin T/T' <= T_c lies on the design's own run table, so this
    law evaluates that table (accuracy GAIN_TOL) and needs no design of its own: the design
    refuses T' below its certified bound, which is the point of the comparison.

    """

    def __init__(self, design: Design, T_prime: float):
        law = make_law(design)
        if not law.saturated:
            raise DesignError(f'the conservatism report is defined for the saturated laws'
                              f" ({', '.join(SATURATED_LAWS)}), not for law {design.law}")
        assert isinstance(law, TableLaw)   # the saturated laws are the table laws
        lead = design.T - design.T_c      # the design's margin, kept for every T'
        T_prime = float(T_prime)
        if not (np.isfinite(T_prime) and lead <= T_prime <= design.T):
            raise ValueError(f"T' must satisfy T - T_c = {lead:g} <= T' <= T = {design.T:g},"
                             f' got {T_prime:g}')
        self.design = design
        self.T = T_prime
        self.T_c = T_prime - lead
        self.scale = design.T / T_prime
        self._law = law
        self._c = self._law.factor * design.system.u_max
        self.u_max = design.system.u_max

    def gamma_bar(self, t: float) -> float:
        """gamma_bar'(t) = gamma(min(t, T_c') T/T') (gamma0 before 0)."""
        return self.design.gamma_bar(min(t, self.T_c) * self.scale)

    def gain(self, t: float) -> NDArray:
        """B_n^T P(gamma_bar'(t)) (m x n, normalized input units)."""
        return self._law.gain(min(t, self.T_c) * self.scale)

    def __call__(self, t: float, X: NDArray) -> NDArray:
        """Return the saturated input u for a batch of states X (p x n): p x m."""
        return np.clip(-self._c * (X @ self.gain(t).T), -self.u_max, self.u_max)


def stretched_design(design: Design, T_prime: float) -> Design:
    """
    Return the design's spec with T = T' (same gamma0, T_c = T' - margin).

    A reference for T' > T.
    """
    lead = design.T - design.T_c
    spec = replace(design.spec, gamma0=design.gamma0, T=float(T_prime), T_c=float(T_prime) - lead)
    return Design(spec)


# --- the boundary of Omega ---------------------------------------------------------------------
def boundary_map(design: Design) -> NDArray:
    """L with boundary(Omega) = {L z : ||z|| = 1}: D I for a ball, C^-T for Q = C C^T."""
    omega = design.spec.omega
    if isinstance(omega, Ball):
        return omega.D * np.eye(design.n)
    if isinstance(omega, Ellipsoid):
        C = np.linalg.cholesky(omega.Q)
        return sla.solve_triangular(C, np.eye(design.n), lower=True).T
    raise DesignError(f'the conservatism report samples the boundary of a ball or an'
                      f' ellipsoid; omega kind {omega.kind!r} has no smooth boundary to sample')


def touch_direction(design: Design) -> NDArray:
    """
    Return z with x = L z the point where Omega touches E(gamma0).

    z is the top eigenvector of L^T P(gamma0) L.

    E(gamma0) = {x : 2 n gamma0 x^T P(gamma0) x <= 4} contains Omega (the choice of gamma0),
    and the boundary point of Omega with the largest x^T P(gamma0) x is where they touch for
    the largest admissible gamma0.
    """
    L = boundary_map(design)
    z = np.linalg.eigh(L.T @ design.P_bar(0.0) @ L)[1][:, -1]
    return z * (1.0 if z[np.argmax(np.abs(z))] > 0 else -1.0)


def boundary_directions(design: Design, count: int = 200, seed: int = 0) -> NDArray:
    """
    Return `count` unit vectors z (rows).

    The touch direction first, then a scrambled Halton sequence.

    The saturated law is odd (u(t, -x) = -u(t, x)) and the plant linear, so x0 and -x0 are
    equally hard: every z is folded onto the half-sphere whose largest entry is positive, and
    count directions stand for 2 count points of the boundary.
    """
    from scipy.stats import norm, qmc
    if count < 1:
        raise ValueError(f'count must be >= 1, got {count}')
    n = design.n
    rows = [touch_direction(design)]
    if count > 1:
        u = qmc.Halton(d=n, scramble=True, seed=seed).random(count - 1)
        G = norm.ppf(np.clip(u, QUANTILE_CLIP, 1 - QUANTILE_CLIP))
        rows.extend(G / np.linalg.norm(G, axis=1)[:, None])
    Z = np.array(rows)
    sign = np.sign(Z[np.arange(len(Z)), np.argmax(np.abs(Z), axis=1)])
    return Z * sign[:, None]


# --- closed-loop runs ---------------------------------------------------------------------------
def _reference(design: Design, T_prime: float, cache: dict) -> Design:
    """Return the design whose run table covers T' (itself for T' <= T, else one with T = T')."""
    if T_prime <= design.T:
        return design
    key = math.ceil(T_prime)
    if key not in cache:
        cache[key] = stretched_design(design, key)
    return cache[key]


def _integrate(law: StretchedLaw, X0: NDArray, t_end: float, *, rtol: float, atol: float,
               dense: bool = False):
    """
    Integrate x' = A x + B u(t, x) for a batch of initial states.

    Split at T_c' (the gain freezes).
    """
    A, B = law.design.system.A, law.design.system.B
    p, n = X0.shape

    def rhs(t, y):
        X = y.reshape(p, n)
        return (X @ A.T + law(t, X) @ B.T).ravel()

    from scipy.integrate import solve_ivp   # on use (see core/dop853.py)
    y = X0.ravel().copy()
    sols = []
    for a, b in ((0.0, min(law.T_c, t_end)), (law.T_c, t_end)):
        if b <= a:
            continue
        sol = solve_ivp(rhs, (a, b), y, method='DOP853', rtol=rtol, atol=atol, dense_output=dense)
        if not sol.success:
            raise RuntimeError(f'integration failed on [{a:g}, {b:g}]: {sol.message}')
        y = sol.y[:, -1]
        sols.append(sol)
    return y.reshape(p, n), sols


def final_ratios(design: Design, T_prime: float, X0: ArrayLike, *, epsilon: float = EPSILON,
                 rtol: float = 1e-8, cache: dict | None = None) -> NDArray:
    """
    ||x(T')|| / ||x(0)|| of the law stretched to T' for each row of X0 (one batched run).

    The integrator (DOP853, relative tolerance rtol) keeps an absolute tolerance of
    1e-5 epsilon min ||x(0)||: ratios near epsilon come out to about 1e-5 relative (1e-3 gave
    errors of 4e-3 relative on the paper example), so the decision ratio <= epsilon is sharp.
    """
    X0 = np.atleast_2d(np.asarray(X0, float))
    ref = _reference(design, T_prime, {} if cache is None else cache)
    law = StretchedLaw(ref, T_prime)
    norms = np.linalg.norm(X0, axis=1)
    atol = 1e-5 * epsilon * float(norms.min())
    XT, _ = _integrate(law, X0, T_prime, rtol=rtol, atol=atol)
    return np.linalg.norm(XT, axis=1) / norms


def stretched_run(
    design: Design,
    T_prime: float,
    x0: ArrayLike,
    *,
    samples: int = 2000,
    t_end: float | None = None,
    rtol: float = 1e-10,
) -> tuple[NDArray, NDArray, NDArray]:
    """(t, x, u) of one run of the law stretched to T', sampled on [0, t_end] (default T')."""
    x0 = as_vector(x0, 'x0', design.n)
    ref = _reference(design, T_prime, {})
    law = StretchedLaw(ref, T_prime)
    t_end = float(T_prime) if t_end is None else float(t_end)
    _, sols = _integrate(law, x0[None, :], t_end, rtol=rtol,
                         atol=PLOT_ATOL * float(np.linalg.norm(x0)), dense=True)
    t = np.union1d(np.linspace(0.0, t_end, samples), [law.T_c])
    t = t[t <= t_end]
    x = np.empty((t.size, design.n))
    for sol in sols:
        on = (t >= sol.t[0]) & (t <= sol.t[-1])
        x[on] = sol.sol(t[on]).T
    u = np.array([law(tk, xk[None, :])[0] for tk, xk in zip(t, x)])
    return t, x, u


# --- T_observed ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class ObservedTime:
    """
    The smallest T' for which the stretched law brings every tested point to epsilon.

    T_observed passes (every tested point has ||x(T')|| <= epsilon ||x(0)||), T_fail < T_observed
    does not (T_observed - T_fail <= rtol T_observed; both are T - T_c when even the gain frozen
    at gamma0 over that time passes); worst_point is the tested point with the
    largest ratio at T_observed, worst_ratio that ratio; tested holds the tested boundary
    points (rows: the initial directions and the local-search results, as states), runs counts
    the simulated (point, T') pairs.
    """

    T_observed: float
    T_fail: float
    worst_point: NDArray
    worst_ratio: float
    epsilon: float
    tested: NDArray
    runs: int
    rounds: int

    @property
    def points(self) -> int:
        return len(self.tested)


def _local_search(f: Callable[[NDArray], NDArray], Z: NDArray, F: NDArray, *,
                  sigma: float = 0.25, sigma_min: float = 0.01, iterations: int = 12
                  ) -> tuple[NDArray, NDArray]:
    """
    Maximize f over the unit sphere from each row of Z (values F).

    pattern search in the tangent plane, steps +-sigma along an orthonormal tangent basis, sigma
    halved on no gain. All starts share one batched evaluation per iteration.
    """
    Z, F = Z.copy(), F.copy()
    k, n = Z.shape
    if n < 2:
        return Z, F
    step = np.full(k, sigma)
    for _ in range(iterations):
        active = np.nonzero(step >= sigma_min)[0]
        if active.size == 0:
            break
        cands = []
        for i in active:
            tangent = np.linalg.qr(np.column_stack([Z[i], np.eye(n)]))[0][:, 1:n].T
            C = np.vstack([Z[i] + step[i] * tangent, Z[i] - step[i] * tangent])
            cands.append(C / np.linalg.norm(C, axis=1)[:, None])
        values = f(np.vstack(cands)).reshape(active.size, -1)
        for row, i in enumerate(active):
            j = int(np.argmax(values[row]))
            if values[row, j] > F[i]:
                Z[i], F[i] = cands[row][j], values[row, j]
            else:
                step[i] *= 0.5
    return Z, F


def observed_time(design: Design, *, epsilon: float = EPSILON, points: int = 200,
                  rtol: float = 1e-3, local_starts: int = 4, rounds: int = 4, seed: int = 0,
                  ode_rtol: float = 1e-8) -> ObservedTime:
    """
    T_observed: bisection on T' over the boundary of Omega, worst points refined locally.

    Parameters
    ----------
    design : Design
        The certified design (law xie_zhou or zhou2020; Omega a ball or an ellipsoid).
    epsilon : float
        Target ||x(T')|| <= epsilon ||x(0)||.
    points : int
        Boundary directions tested (the touch point of Omega and E(gamma0) first).
    rtol : float
        The bisection stops at T_observed - T_fail <= rtol T_observed.
    local_starts : int
        The worst points at the bracket's upper end start a local search each; a refined point
        that fails there raises the lower end, and the bisection goes on.
    rounds : int
        At most this many bisection + local-search rounds.
    seed : int
        Seed of the scrambled Halton sequence of boundary directions.
    ode_rtol : float
        Relative tolerance of the integration of each run.

    Returns
    -------
    ObservedTime

    Notes
    -----
    u = sat(...) keeps |u_i| <= u_max by construction, so the test per point is the state
    ratio. The bisection (geometric, T' in [T - T_c, T] first, extended above T when T itself
    fails) assumes that a point passing at T' passes at every larger T'; the final set is
    checked at T_observed as a whole, so the reported pass is a fact, not an assumption.

    """
    if not (np.isfinite(epsilon) and 0 < epsilon < 1):
        raise DesignError(f'epsilon must be in (0, 1), got {epsilon}')
    L = boundary_map(design)
    cache: dict = {}
    runs = 0

    def ratios(T_prime: float, Z: NDArray) -> NDArray:
        nonlocal runs
        runs += len(Z)
        return final_ratios(design, T_prime, Z @ L.T, epsilon=epsilon, rtol=ode_rtol, cache=cache)

    S = boundary_directions(design, points, seed)
    hi = design.T
    rho = ratios(hi, S)
    while rho.max() > epsilon:
        if hi >= 8 * design.T:
            raise DesignError(f'the law does not bring every tested boundary point to epsilon ='
                              f" {epsilon:g} even with the schedule stretched to T' = {hi:g}")
        hi *= 1.5
        rho = ratios(hi, S)
    upper = hi
    lo = design.T - design.T_c      # T_c' = 0: the gain frozen at gamma0 from the start
    rho_lo = ratios(lo, S)
    if rho_lo.max() <= epsilon:
        k = int(np.argmax(rho_lo))
        return ObservedTime(lo, lo, S[k] @ L.T, float(rho_lo[k]), epsilon, S @ L.T, runs, 0)
    active = S        # the points that decide the bracket (the others pass at >= lo, see Notes)
    log_eps = math.log(epsilon)
    for done in range(1, rounds + 1):
        while hi - lo > rtol * hi:
            mid = math.sqrt(lo * hi)
            if ratios(mid, active).max() <= epsilon:
                hi = mid
            else:
                lo = mid
        rho_all = ratios(hi, S)
        if rho_all.max() > epsilon:   # a point that passed at a smaller T' fails here
            active = S[rho_all > epsilon]
            lo, hi = hi, upper
            continue
        top = np.argsort(rho_all)[-local_starts:]
        Zl, Fl = _local_search(lambda Z: np.log(np.maximum(ratios(hi, Z), RATIO_FLOOR)),
                               S[top], np.log(np.maximum(rho_all[top], RATIO_FLOOR)))
        S = np.vstack([S, Zl])
        rho_all = np.concatenate([rho_all, np.exp(Fl)])
        if Fl.max() <= log_eps:
            break
        active = Zl[Fl > log_eps]
        lo, hi = hi, upper
        while ratios(hi, active).max() > epsilon:
            if hi >= 8 * design.T:
                raise DesignError(f'the law does not bring a refined boundary point to epsilon ='
                                  f" {epsilon:g} even with the schedule stretched to T' = {hi:g}")
            lo, hi = hi, hi * 1.5
        upper = max(upper, hi)
    else:
        raise DesignError(f'T_observed did not settle in {rounds} rounds of bisection and local'
                          f' search (last bracket [{lo:g}, {hi:g}])')
    k = int(np.argmax(rho_all))
    return ObservedTime(float(hi), float(lo), S[k] @ L.T, float(rho_all[k]), epsilon, S @ L.T,
                        runs, done)


# --- T_optimal ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class TimeOptimal:
    """
    Time-optimal control with |u_i| <= u_max to ||x(T)|| <= epsilon ||x0||: a bracket.

    lower: certified, no measurable input with |u_i| <= u_max reaches the target before it (a
    dual certificate checked in continuous time); upper: reached by the piecewise-constant
    input u (steps x m, step h = upper/steps) with exact zero-order hold. The true minimum
    time lies in [lower, upper]; upper - lower is what the discretization costs.
    """

    lower: float
    upper: float
    steps: int
    u: NDArray
    x0: NDArray
    epsilon: float
    lps: int = 0

    @property
    def h(self) -> float:
        return self.upper / self.steps


def _zoh_lp(A: NDArray, Bs: NDArray, a: NDArray, T: float,
            steps: int) -> tuple[float, NDArray, NDArray, NDArray]:
    """
    Solve min ||x(T)||_inf over piecewise-constant v in [-1, 1], x(T) = a + G v, a = e^(AT) x0.

    (x scaled by ||x0||).

    Returns (s*, v, x(T) from v, c): c from the LP duals, so that
    c^T x(T) >= c^T a - ||G^T c||_1 for every admissible v.
    """
    n, m = Bs.shape
    Phi, Gam = zoh(A, Bs, T / steps)
    G: NDArray = np.empty((steps, n, m))
    M = Gam
    for j in range(steps - 1, -1, -1):   # column j: Phi^(steps-1-j) Gam
        G[j] = M
        M = Phi @ M
    G = G.transpose(1, 0, 2).reshape(n, steps * m)
    ones = np.ones((n, 1))
    from scipy.optimize import linprog   # on first use: scipy.optimize takes 0.2 s to import
    res = linprog(
        np.r_[np.zeros(steps * m), 1.0],
        A_ub=np.block([[G, -ones], [-G, -ones]]),
        b_ub=np.r_[-a, a],
        bounds=[(-1.0, 1.0)] * (steps * m) + [(0.0, None)],
        method='highs',
        options={'primal_feasibility_tolerance': 1e-10, 'dual_feasibility_tolerance': 1e-10},
    )
    if res.status != 0:
        raise RuntimeError(f'time-optimal LP failed at T = {T:g}: {res.message}')
    v = np.clip(res.x[:-1], -1.0, 1.0)
    lam = -res.ineqlin.marginals
    return float(res.x[-1]), v.reshape(steps, m), a + G @ v, lam[:n] - lam[n:]


def _reach_bound(A: NDArray, Bs: NDArray, c: NDArray, T: float, cells: int) -> float:
    """
    Return an upper bound on integral_0^T ||Bs^T e^(A^T s) c||_1 ds.

    Trapezoid rule on |f|, f = Bs^T e^(A^T s) c on `cells` equal cells, plus the
    linear-interpolation error bound delta^2/8 max|f''| per unit length, with
    |f_i''| <= ||A^2 b_i|| e^(||A|| delta) max_k ||e^(A^T s_k) c||.
    """
    delta = T / cells
    E = sla.expm(A.T * delta)
    W = c[:, None]
    Pk = E
    while W.shape[1] < cells + 1:       # e^(A^T k delta) c by doubling
        W = np.hstack([W, Pk @ W])
        Pk = Pk @ Pk
    W = W[:, :cells + 1]
    f = np.abs(Bs.T @ W)
    trap = delta * float(np.sum(f) - 0.5 * np.sum(f[:, 0] + f[:, -1]))
    wmax = float(np.max(np.linalg.norm(W, axis=0))) * math.exp(np.linalg.norm(A, 2) * delta)
    curv = float(np.sum(np.linalg.norm(A @ A @ Bs, axis=0))) * wmax
    return trap + T * delta ** 2 / 8.0 * curv


def time_optimal(A: ArrayLike, B: ArrayLike, u_max: float, x0: ArrayLike, *,
                 epsilon: float = EPSILON, steps: int = 1000, rtol: float = 1e-6,
                 quadrature: int = 8, T_max: float = 1e4) -> TimeOptimal:
    """
    Return the minimum time to ||x(T)|| <= epsilon ||x0|| with |u_i| <= u_max, bracketed.

    Parameters
    ----------
    A, B : array_like
        The plant dx/dt = A x + B u (n x n, n x m).
    u_max : float
        The input bound |u_i| <= u_max.
    x0 : array_like
        The initial state.
    epsilon : float
        Target radius relative to ||x0||.
    steps : int
        Piecewise-constant input intervals of the LP (each of length T/steps).
    rtol : float
        Both bisections stop at a relative bracket width rtol.
    quadrature : int
        Cells per LP interval of the continuous-time check of the certificate.
    T_max : float
        Give up (ValueError) when no horizon up to T_max reaches the target.

    Returns
    -------
    TimeOptimal
        lower <= true minimum time <= upper.

    Notes
    -----
    With x(T) = e^(AT) x0 + G v (v the inputs per interval, exact zero-order hold), the LP
    minimizes s subject to -s <= x(T)_i <= s, |v_j| <= u_max. Its solution is an input: when
    ||x(T)||_2 <= epsilon ||x0|| it proves T achievable (upper). Its duals give c with, for
    every measurable |u_i(t)| <= u_max,

        ||c||_1 ||x(T)||_inf >= c^T x(T) >= c^T e^(AT) x0 - u_max int_0^T ||B^T e^(A^T s) c||_1 ds,

    and when the right side exceeds epsilon ||x0|| ||c||_1, no input reaches the target by T,
    since ||x||_2 >= ||x||_inf (lower). The integral is bounded from above by quadrature with an
    error bound (_reach_bound). Each bound is found by bisection on T; a horizon is recorded
    as achievable or certified only where that was computed, so both ends are facts
    whether or not feasibility is monotone in T on the grid. The bracket narrows like h^2
    (double integrator: 8e-4 s at 50 steps, 2e-6 s at 1000).

    Examples
    --------
    The double integrator from (1, 0) needs T* = 2 (u = -1 for 1 s, then +1):

    >>> opt = time_optimal([[0, 1], [0, 0]], [[0], [1]], 1.0, [1.0, 0.0], epsilon=1e-12)
    >>> bool(opt.lower <= 2.0 <= opt.upper + 1e-5 and opt.upper - opt.lower < 1e-5)
    True

    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    x0 = np.asarray(x0, float).ravel()
    scale = float(np.linalg.norm(x0))
    if scale == 0.0:
        return TimeOptimal(0.0, 0.0, steps, np.zeros((steps, B.shape[1])), x0, epsilon)
    Bs = B * (u_max / scale)        # x in units of ||x0||, v = u/u_max in [-1, 1]
    xs = x0 / scale
    evals: dict[float, tuple] = {}

    def evaluate(T: float) -> tuple[bool, bool, NDArray]:
        if T not in evals:
            a = sla.expm(A * T) @ xs
            _, v, xT, c = _zoh_lp(A, Bs, a, T, steps)
            reached = bool(np.linalg.norm(xT) <= epsilon)
            certified = False
            norm_c = float(np.sum(np.abs(c)))
            if not reached and norm_c > 0:
                bound = float(c @ a) - _reach_bound(A, Bs, c, T, steps * quadrature)
                certified = bound > epsilon * norm_c
            evals[T] = (reached, certified, v)
        return evals[T]

    lo, hi = 0.0, 1.0
    while not evaluate(hi)[0]:
        lo, hi = hi, 2.0 * hi
        if hi > T_max:
            raise ValueError(f'x0 = {x0.tolist()} is not steered to epsilon = {epsilon:g} within'
                             f' T = {T_max:g} with |u| <= {u_max:g}')
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if evaluate(mid)[0] else (mid, hi)
    upper = hi
    lo, hi = 0.0, upper               # T = 0 is infeasible (x(0) = x0), hi is not certified
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if evaluate(mid)[1] else (lo, mid)
    return TimeOptimal(lo, upper, steps, evaluate(upper)[2] * u_max, x0, epsilon, len(evals))


# --- the report ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Conservatism:
    """Certified T vs the T the law needs vs the time-optimal limit (`ptstab margin`)."""

    T_certified: float        # the design's certified bound: T_f (refined) or Theorem 2's
    T_theorem2: float         # (2n + delta_c)/(2n gamma0), eq. defT
    T: float                  # the design's T (the integer above the bound by default)
    observed: ObservedTime
    optimal: TimeOptimal      # for the worst point
    optimal_x0: TimeOptimal | None

    def to_dict(self) -> dict:
        """Return the JSON of `ptstab margin --json`."""
        o, w = self.observed, self.optimal
        out: dict[str, Any] = {'T_certified': self.T_certified, 'T_theorem2': self.T_theorem2,
                               'T_observed': o.T_observed, 'T_optimal': w.lower}
        if self.optimal_x0 is not None:
            out['T_optimal_x0'] = self.optimal_x0.lower
        out.update({
            'worst_point': o.worst_point.tolist(), 'epsilon': o.epsilon, 'points': o.points,
            'T': self.T, 'T_observed_fail': o.T_fail, 'worst_ratio': o.worst_ratio,
            'T_optimal_upper': w.upper})
        if self.optimal_x0 is not None:
            out['T_optimal_x0_upper'] = self.optimal_x0.upper
        out['optimal_steps'] = w.steps
        out['ratios'] = {'certified_observed': self.T_certified / o.T_observed,
                         'observed_optimal': o.T_observed / w.lower,
                         'certified_optimal': self.T_certified / w.lower}
        return out


def conservatism(design: Design, x0: ArrayLike | None = None, *, epsilon: float = EPSILON,
                 points: int = 200, steps: int = 1000, rtol: float = 1e-3) -> Conservatism:
    """
    Return the whole comparison for a design: T_certified, T_observed, T_optimal.

    Parameters
    ----------
    design : Design
        The certified design.
    x0 : array_like, optional
        An initial state of interest (the paper's x(0)); its time-optimal bracket is added.
    epsilon, points, rtol
        See observed_time.
    steps
        See time_optimal.

    Returns
    -------
    Conservatism

    """
    observed = observed_time(design, epsilon=epsilon, points=points, rtol=rtol)
    A, B, u_max = design.system.A, design.system.B, design.system.u_max
    optimal = time_optimal(A, B, u_max, observed.worst_point, epsilon=epsilon, steps=steps)
    optimal_x0 = None
    if x0 is not None:
        optimal_x0 = time_optimal(A, B, u_max, as_vector(x0, 'x0', design.n),
                                  epsilon=epsilon, steps=steps)
    return Conservatism(design.bound, design.T_theorem2, design.T, observed, optimal, optimal_x0)
