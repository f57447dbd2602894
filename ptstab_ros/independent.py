# SPDX-License-Identifier: Apache-2.0
"""
The law recomputed from a design record with code of its own: numpy and scipy only.

`ptstab check` compares the logged inputs with the law the controller runs (the same run
table, ptstab_ros.core.laws.make_law), which catches a wrong attribution, a wrong state or a
wrong design record, but not a wrong table or law: both sides would share the bug. This module
shares no code with ptstab_ros.core (it imports neither the design, the PLE solver, the tables
nor the laws): from the recorded A, B, u_max, eta, law, schedule, gamma0, T, T_c and delta_c it
solves the paper's nested PLEs (Theorem 1) at gamma_bar(t) with scipy's Riccati and Lyapunov
solvers, forms B^T P, saturates and compares. See docs/recordings.md.

Numerics
--------
P is the stabilizing solution of the Riccati form of the nested PLEs (the paper's eq. ARE with
P = Y - X; no subtraction)::

    (A + gamma/2 I)^T P + P (A + gamma/2 I) - P B B^T P + 2 gamma X = 0,

X the stabilizing solution of (gamma/2 I - A)^T X + X (gamma/2 I - A) - X B B^T X = 0 (eq.
ple0). Both are solved in gamma-normalized form (A/gamma, B/sqrt(gamma): P(gamma; A, B) =
P(1; A/gamma, B/sqrt(gamma))) and in a diagonally scaled frame x = D z, D a power of two per
state (exact scaling) chosen so that P_z = D P D has a unit diagonal: a graded P (an
integrator chain's entries span gamma^1 .. gamma^(2n-1)) becomes O(1) there. Its condition
number cond(P_z) sets the tolerance (:func:`IndependentLaw.tolerance`).
"""
from __future__ import annotations

import bisect
import copy
import math
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray
import scipy.integrate
import scipy.linalg

__all__ = ['IndependentLaw', 'NotRecomputable', 'NotSolved', 'LAW_RTOL', 'ROUNDING_FACTOR',
           'GAMMA_RTOL', 'select_samples']

EPS = float(np.finfo(float).eps)
# The controller's law is an interpolation: its run table claims each entry of B^T P to 1e-12
# of the entry's natural scale sqrt((B^T P B)_ii P_jj) (Cauchy-Schwarz bound for P > 0). This
# check allows 100 times that, a contract stated here, not read from the design.
LAW_RTOL = 1e-10
# Rounding of the two Riccati solves, the frame change and the products, relative to the
# natural scale, per unit of n eps cond(P_z). Measured on the fixtures and the paper example:
# docs/recordings.md (`ptstab check`).
ROUNDING_FACTOR = 100.0
# Relative accuracy this module's refined schedule reaches (the quadrature of T_f and the
# integration of the schedule ODE both to 1e-13, amplified up to T/(T - T_c) near T_c).
GAMMA_RTOL = 1e-12
# Subsample: every input of the first SAMPLE_HEAD s and within SAMPLE_AROUND_TC s of T_c,
# an even spread of the rest up to SAMPLE_SPREAD inputs, at least SAMPLE_MIN in all.
SAMPLE_HEAD = 1.0
SAMPLE_AROUND_TC = 1.0
SAMPLE_SPREAD = 200
SAMPLE_MIN = 200
# The scaled frame is re-chosen when a diagonal entry of P_z leaves [1/FRAME_SLACK, FRAME_SLACK].
FRAME_SLACK = 4.0
FRAME_PASSES = 4
FRAME_STEP = 4.0
MAX_FRAMES = 4096
ODE_RTOL = 1e-13
QUAD_EPSREL = 1e-13
# psi_f at gamma -> infinity (u = 0) is taken at u = U_FLOOR/gamma0: psi_f converges there.
U_FLOOR = 1e-8


class NotRecomputable(ValueError):
    """The record names a law this module does not recompute (song2017: not a P feedback)."""


class NotSolved(ArithmeticError):
    """
    scipy's solvers found no P(gamma) in double precision in this module's diagonal frames.

    A plant in general coordinates at a large gamma: no diagonal scaling grades its P, and
    the gamma-normalized pair is numerically uncontrollable there. It says nothing about
    the run (the law of the record is not recomputed at that gamma), only that this
    recompute cannot check it.
    """

    def __init__(self, gamma: float, what: str, cause: Exception | str) -> None:
        self.gamma = float(gamma)
        super().__init__(f'{what} at gamma = {gamma:.6g} is not solvable in double precision '
                         f'in a diagonal frame ({cause})')


def _matrix(value: Any, name: str) -> NDArray:
    a = np.array(value, dtype=float)
    if a.ndim != 2 or not np.all(np.isfinite(a)):
        raise ValueError(f'design record: {name} must be a finite matrix, got {value!r}')
    return a


def _float(results: Mapping[str, Any], name: str) -> float:
    value = results.get(name)
    if value is None:
        raise ValueError(f'design record: no {name!r} among its results (keys: {sorted(results)})')
    return float(value)


def _pow2_scale(diag: NDArray) -> NDArray:
    """D_ii = 2^round(-log2(P_ii)/2): D P D has a diagonal in [1/sqrt2, sqrt2], exactly scaled."""
    d = np.abs(diag)
    d = np.where(d > 0, d, 1.0)
    return np.exp2(np.round(-0.5 * np.log2(d)))


class IndependentLaw:
    """
    u = sat(-c u_max B_n^T P(gamma_bar(t)) x) of one design record, computed from scratch.

    Parameters
    ----------
    spec : mapping
        The record's inputs: A, B, u_max, law, schedule.
    results : mapping
        The record's results: gamma0, T, T_c (and delta_c for the refined schedule).
    eta : float
        The record's eta.

    Notes
    -----
    xie_zhou: c = 1/2 + eta, P of Theorem 1. zhou2020: c = 1, P0 the stabilizing solution of
    (A + gamma/2 I)^T P0 + P0 (A + gamma/2 I) - P0 B B^T P0 = 0 (Lemma 2, reciprocal schedule).
    B_n = u_max B (the unit-bound plant of the paper).

    gamma_bar(t) (Remark 2) is gamma(t) for t < T_c, gamma(T_c) after, gamma0 before 0. The
    reciprocal schedule is T gamma0/(T - t) (eq. defgamat). The refined one (Remark 1, eq.
    refinedgamma) is recomputed here: psi_f(gamma) = 1 + f(gamma)/(2n), f = min(delta_c,
    delta-bar_c(gamma)) with delta-bar_c from H = 2 n gamma P^-1/2 dP/dgamma P^-1/2 computed
    by this module (dX/dgamma, dP/dgamma from the derivatives of eqs. ple0 and ARE, Lyapunov
    solves); T_f = integral over u in (0, 1/gamma0) of psi_f(1/u) (scipy quad); then the
    schedule ODE in u = 1/gamma, du/dt = -(T_f/T)/psi_f(1/u), u(0) = 1/gamma0 (scipy DOP853).
    Only delta_c is taken from the record (a supremum over gamma > 0 the design searched).

    """

    def __init__(self, spec: Mapping[str, Any], results: Mapping[str, Any], eta: float) -> None:
        self.law = str(spec.get('law', 'xie_zhou'))
        if self.law not in ('xie_zhou', 'zhou2020'):
            raise NotRecomputable(f'law {self.law} is not a saturated feedback of a Lyapunov '
                                  'matrix: no independent recompute')
        A = _matrix(spec['A'], 'A')
        B = _matrix(spec['B'], 'B')
        self.n, self.m = B.shape
        if A.shape != (self.n, self.n):
            raise ValueError(f'design record: A is {A.shape[0]}x{A.shape[1]}, B has '
                             f'{self.n} rows')
        self.u_max = float(spec['u_max'])
        self.A, self.B = A, B * self.u_max
        self.eta = float(eta)
        self.c = 0.5 + self.eta if self.law == 'xie_zhou' else 1.0
        self.schedule = 'reciprocal' if self.law == 'zhou2020' else str(spec.get('schedule'))
        self.gamma0 = _float(results, 'gamma0')
        self.T = _float(results, 'T')
        self.T_c = _float(results, 'T_c')
        self.delta_c = results.get('delta_c')
        self.T_f_recorded = results.get('T_f')
        self.T_f: float | None = None
        self._frame_logs: dict[float, NDArray] = {}
        self._frame_sorted: list[float] = []   # the keys of _frame_logs, sorted (bisect)
        self._cache: dict[float, tuple[NDArray, NDArray, float]] = {}
        self._u_path: Any = None
        self.closure = 0.0
        self.gamma_c = self.gamma_of_t(self.T_c)

    def at_eta(self, eta: float) -> 'IndependentLaw':
        """Return this law at another eta (P and the schedule do not depend on it: shared)."""
        new = copy.copy(self)
        new.eta = float(eta)
        new.c = 0.5 + new.eta if self.law == 'xie_zhou' else 1.0
        return new

    # --- P(gamma) ---------------------------------------------------------------------------
    def _solve(self, gamma: float, D: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """X_z, P_z (frame x = D z) and A_z, B_z."""
        Az = self.A * (D[None, :] / D[:, None])
        Bz = self.B / D[:, None]
        An = Az / gamma
        Bg = Bz / math.sqrt(gamma)
        eye = np.eye(self.n)
        R = np.eye(self.m)
        try:
            if self.law == 'zhou2020':
                X = np.zeros((self.n, self.n))
            else:
                X = scipy.linalg.solve_continuous_are(0.5 * eye - An, Bg, np.zeros_like(An), R)
                X = 0.5 * (X + X.T)
            P = scipy.linalg.solve_continuous_are(An + 0.5 * eye, Bg, 2.0 * X, R)
        except (ValueError, np.linalg.LinAlgError) as exc:   # scipy's numerical refusals
            raise NotSolved(gamma, 'P(gamma)', exc) from None
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(P))):
            raise NotSolved(gamma, 'P(gamma)', 'a non-finite solution')
        return 0.5 * (X + X.T), 0.5 * (P + P.T), Az, Bz

    def _adapt(self, gamma: float, D: NDArray) -> tuple[NDArray, tuple[NDArray, ...]]:
        """Solve at gamma from frame D, re-choosing D until diag(D P D) is near 1."""
        for _ in range(FRAME_PASSES):
            solved = self._solve(gamma, D)
            diag = np.diag(solved[1])
            if np.all(diag > 1.0 / FRAME_SLACK) and np.all(diag < FRAME_SLACK):
                break
            D = D * _pow2_scale(diag)
        return D, solved

    def _frame(self, gamma: float) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
        """
        D and the solves in its frame x = D z.

        The frame of gamma is found by continuation: from the nearest gamma solved before
        (the first from gamma_ref = max(||A||, ||B_n||^2), where the plant's own coordinates
        are O(1)) in steps of at most a factor FRAME_STEP, each adapting D. A frame far from
        gamma's can make the normalized pair numerically uncontrollable (at large gamma,
        A/gamma -> 0), which the steps avoid.
        """
        logs = self._frame_logs
        lg = math.log(gamma)
        if not logs:
            ref = max(np.linalg.norm(self.A, 2), np.linalg.norm(self.B, 2) ** 2, 1e-300)
            D, _ = self._adapt(ref, np.ones(self.n))
            logs[math.log(ref)] = D
            self._frame_sorted.append(math.log(ref))
        start = self._nearest(lg)
        D = logs[start]
        steps = max(1, int(math.ceil(abs(lg - start) / math.log(FRAME_STEP))))
        for k in range(1, steps + 1):
            D, solved = self._adapt(math.exp(start + (lg - start) * k / steps), D)
        if len(logs) < MAX_FRAMES:
            if lg not in logs:
                bisect.insort(self._frame_sorted, lg)
            logs[lg] = D
        X, P, Az, Bz = solved
        return D, X, P, Az, Bz

    def _nearest(self, lg: float) -> float:
        """
        Return the solved ln gamma nearest lg: min(logs, key=|v - lg|) in O(log frames).

        A tie goes to the key solved first, as min over the dict (insertion order) gives.
        """
        keys = self._frame_sorted
        i = bisect.bisect_left(keys, lg)
        near = keys[max(i - 1, 0):i + 1]
        best = min(abs(v - lg) for v in near)
        tied = [v for v in near if abs(v - lg) == best]
        if len(tied) == 1:
            return tied[0]
        return next(v for v in self._frame_logs if v in tied)

    def gain(self, gamma: float) -> tuple[NDArray, NDArray, float]:
        """
        B_n^T P(gamma), its natural scale sqrt((B_n^T P B_n)_ii P_jj) and cond(P_z).

        The gain in system coordinates is K = B_z^T P_z D^-1 (x = D z, P = D^-1 P_z D^-1).
        """
        key = float(gamma)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        D, _, P, _, Bz = self._frame(key)
        Kz = Bz.T @ P
        K = Kz / D[None, :]
        bpb = np.abs(np.einsum('ij,ji->i', Kz, Bz))
        scale = np.sqrt(bpb[:, None] * np.abs(np.diag(P))[None, :]) / D[None, :]
        cond = float(np.linalg.cond(P))
        out = (K, scale, cond)
        if len(self._cache) < 100000:
            self._cache[key] = out
        return out

    def h_stats(self, gamma: float) -> tuple[float, float, float]:
        """(delta, tr H, tr H^2), H = 2 n gamma P^-1/2 dP/dgamma P^-1/2 (Theorem 1 item 6)."""
        D, X, P, Az, Bz = self._frame(gamma)
        # Back from the gamma-normalized solve: the solutions are the same matrices.
        BBt = Bz @ Bz.T
        eye = np.eye(self.n)
        # d/dgamma of eq. ple0: (A + B B^T X - gamma/2)^T X' + X' (...) = X.
        F = Az + BBt @ X - 0.5 * gamma * eye
        # d/dgamma of eq. ARE: A_c^T P' + P' A_c = -(P + 2 X + 2 gamma X'),
        # A_c = A - B B^T P + gamma/2 I (the paper's proof of item 6).
        Ac = Az - BBt @ P + 0.5 * gamma * eye
        try:
            dX = scipy.linalg.solve_continuous_lyapunov(F.T, X)
            dP = scipy.linalg.solve_continuous_lyapunov(Ac.T,
                                                        -(P + 2.0 * X + 2.0 * gamma * dX))
            L = np.linalg.cholesky(P)
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise NotSolved(gamma, 'dP/dgamma', exc) from None
        Li = scipy.linalg.solve_triangular(L, eye, lower=True)
        H = 2.0 * self.n * gamma * (Li @ (0.5 * (dP + dP.T)) @ Li.T)
        H = 0.5 * (H + H.T)
        w = np.linalg.eigvalsh(H)
        return float(w[-1]), float(np.sum(w)), float(np.sum(w * w))

    def psi(self, gamma: float) -> float:
        """psi_f = 1 + f/(2n), f = min(delta_c, delta-bar_c) (Remark 1, Theorem 1 item 6)."""
        n = self.n
        _, tr, tr2 = self.h_stats(gamma)
        dbar = tr / n + math.sqrt(max((n - 1) / n * (tr2 - tr * tr / n), 0.0))
        return 1.0 + min(float(self.delta_c), dbar) / (2 * n)

    # --- the schedule ------------------------------------------------------------------------
    def _refined_path(self) -> Any:
        """
        u(sigma) on sigma in [0, T_f]: du/dsigma = 1/psi_f(1/u), u(0) = 0 (gamma = infinity).

        With sigma = T_f (T - t)/T this is the schedule ODE (eq. refinedgamma) in u = 1/gamma
        run backwards from t = T: I(u) = sigma, I(u) = integral_0^u psi_f(1/w) dw. Integrated
        from u = 0, u(sigma) has the relative accuracy of the integrator where gamma is
        large (near T_c); integrated forward from gamma0, the error of u would grow like
        T/(T - t) (measured: 5e-12 at T_c on the paper example).
        """
        if self._u_path is None:
            if self.delta_c is None:
                raise ValueError("design record: no 'delta_c' among its results: the refined "
                                 'schedule cannot be recomputed')
            u0 = 1.0 / self.gamma0
            floor = U_FLOOR * u0

            def psi_u(u: float) -> float:
                return self.psi(1.0 / max(u, floor))
            self.T_f, _ = scipy.integrate.quad(psi_u, 0.0, u0, epsabs=0.0,
                                               epsrel=QUAD_EPSREL, limit=400)
            sol = scipy.integrate.solve_ivp(lambda s, u: np.array([1.0 / psi_u(u[0])]),
                                            (0.0, self.T_f), [0.0], method='DOP853',
                                            rtol=ODE_RTOL, atol=ODE_RTOL * floor,
                                            dense_output=True)
            if not sol.success:
                raise ValueError(f'the refined schedule ODE failed: {sol.message}')
            self._u_path = sol.sol
            # u(T_f) = 1/gamma0 exactly; what the two integrations leave of it is reported.
            self.closure = float(abs(sol.y[0, -1] - u0) / u0)
        return self._u_path

    def gamma_of_t(self, t: float) -> float:
        """gamma_bar(t) of Remark 2 (gamma0 for t <= 0, gamma(T_c) for t >= T_c)."""
        t = min(max(float(t), 0.0), self.T_c)
        if t == 0.0:
            return self.gamma0
        if self.schedule == 'reciprocal':
            return self.T * self.gamma0 / (self.T - t)
        path = self._refined_path()
        return float(1.0 / path(self.T_f * (self.T - t) / self.T)[0])

    # --- the law -----------------------------------------------------------------------------
    def __call__(self, t: float, x: NDArray) -> tuple[NDArray, float, float]:
        """(u, tolerance of |u_logged - u|, gamma_bar) at maneuver time t and state x."""
        gamma = self.gamma_c if t >= self.T_c else self.gamma_of_t(t)
        K, scale, cond = self.gain(gamma)
        x = np.asarray(x, float)
        U = -self.c * self.u_max * (K @ x)
        u = np.clip(U, -self.u_max, self.u_max)
        return u, self.tolerance(scale, cond, x), gamma

    def tolerance(self, scale: NDArray, cond: float, x: NDArray) -> float:
        """
        Return the allowed |u_logged - u_independent| at one sample.

        tol = c u_max max_i sum_j N_ij |x_j| (LAW_RTOL + ROUNDING_FACTOR n eps cond(P_z)
        + delta_c/(2n) GAMMA_RTOL), N_ij = sqrt((B_n^T P B_n)_ii P_jj) the natural scale of
        (B_n^T P)_ij. The last term is what a relative error GAMMA_RTOL of gamma_bar moves P
        by: dP/dgamma <= delta_c P/(2 n gamma) (Theorem 1 item 6); 0 for the reciprocal
        schedule, which has no such error.
        """
        rel = LAW_RTOL + ROUNDING_FACTOR * self.n * EPS * cond
        if self.schedule == 'refined' and self.delta_c is not None:
            rel += float(self.delta_c) / (2 * self.n) * GAMMA_RTOL
        return float(self.c * self.u_max * np.max(scale @ np.abs(x)) * rel)


def select_samples(t: NDArray, T_c: float, head: float = SAMPLE_HEAD,
                   around: float = SAMPLE_AROUND_TC, spread: int = SAMPLE_SPREAD,
                   minimum: int = SAMPLE_MIN) -> NDArray:
    """
    Return the indices into maneuver times `t` of the inputs to recompute (sorted).

    All with 0 <= t < head, all with |t - T_c| <= around, and an even spread of the others
    (`spread` of them, more if that is needed for `minimum` in all; all when there are fewer).
    """
    t = np.asarray(t, float)
    if t.size <= minimum:
        return np.arange(t.size)
    must = (t < head) | (np.abs(t - T_c) <= around)
    chosen = np.nonzero(must)[0]
    rest = np.nonzero(~must)[0]
    want = min(rest.size, max(spread, minimum - chosen.size))
    if want > 0:
        pick = np.unique(np.round(np.linspace(0, rest.size - 1, want)).astype(int))
        chosen = np.concatenate([chosen, rest[pick]])
    return np.sort(chosen)
