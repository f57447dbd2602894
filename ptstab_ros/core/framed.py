# SPDX-License-Identifier: Apache-2.0
"""
P(gamma) in its well-conditioned frame, and its extreme eigenvalues with their rounding bounded.

The nested PLEs are covariant (ptstab_ros.core.ple.NestedPLE): P(gamma) = gamma G^T Pi G with
G = D(gamma) M, M a fixed map of the system coordinates into a frame (the orthogonal
controllability staircase, or the critical frame of the imaginary-axis modes), D(gamma) =
diag(gamma^level) and Pi of O(1) the unit-gamma solution. In system coordinates P(gamma) of
a plant as a user writes it can have a condition number of 1e11 to 1e28 (a double resolves
1e16): its computed smallest eigenvalue is then noise. Everything the certificate needs is
computed here from the factors instead:

- `FrameMap`, `frame_at`: the frame in use at gamma (the same rule as NestedPLE);
- `PiTable`: Pi(gamma) of each frame as a piecewise Chebyshev series in ln gamma, for the
  per-sample Lyapunov functions of the sampled certificate (any positive definite matrix
  defines one; these are accurate to the table's tolerance);
- `verified_extremes`: upper and lower bounds of lambda_max and lambda_min of the exact
  nested-PLE solution P(gamma) of Theorem 1 (and of a tabulated Pi near it), from an a
  posteriori error estimate: the residuals of both nested equations evaluated in
  VERIFY_DIGITS-digit arithmetic for the plant's own (A, B) mapped into the frame, the
  first-order (Newton) correction they imply, the rounding of the Cholesky factor, and the
  products of the factors formed in the same precision (docs/certificate.md, "Rounding").
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import mpmath as mp
import numpy as np
from numpy.typing import NDArray
import scipy.linalg as sla

from . import ddarith as dd
from .chebyshev import PiecewiseChebyshev
from .constants import (EXACT_STAIRCASE_DIGITS_STEP,
                        EXACT_STAIRCASE_GUARD_DIGITS, EXACT_STAIRCASE_MIN_GROWTH,
                        MAX_SOLUTION_ERROR, NOISE_FLOOR_C, PI_PIECE_WIDTH, PI_TABLE_DEGREE,
                        PI_TABLE_MAX_SEGMENTS, PI_TABLE_NOISE_FLOOR, PI_TABLE_TOL, REFINED,
                        ROUNDING_C, VERIFY_DIGITS, VERIFY_REFINE_STEPS)
from .ple import NestedPLE, scaled_lyap, solve_unit_pair, solve_unit_pair_dd, whitening
from .system import DesignError

__all__ = ['FrameMap', 'frame_at', 'frames', 'unit_solution', 'PiTable', 'Extremes',
           'verified_extremes', 'dd_matmul']

EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class FrameMap:
    """y = D(gamma) M x with D = gamma^levels: the coordinates where Pi = P/gamma is O(1)."""

    key: str
    M: NDArray
    levels: NDArray

    def D(self, gamma: float | NDArray) -> NDArray:
        """Return gamma^levels (rows for an array of gammas)."""
        g = np.asarray(gamma, float)
        return np.power(g[..., None], self.levels)


def frames(ple: NestedPLE) -> dict[str, FrameMap]:
    """Return the frames the pair uses, by key."""
    if ple.homogeneous:
        return {'homogeneous': FrameMap('homogeneous', ple.homogeneous_map, ple.s)}
    crit = ple.critical_frame
    return {'critical': FrameMap('critical', crit.Zi, crit.levels),
            'staircase': FrameMap('staircase', ple.staircase_map, ple.s)}


def frame_key(ple: NestedPLE, gamma: NDArray | float) -> NDArray:
    """Return the frame key at each gamma, the rule of NestedPLE.unit_frame_solution."""
    g = np.atleast_1d(np.asarray(gamma, float))
    if ple.homogeneous:
        return np.full(g.shape, 'homogeneous', dtype=object)
    return np.where(g >= ple.gamma_switch, 'staircase', 'critical').astype(object)


def frame_at(ple: NestedPLE, gamma: float) -> FrameMap:
    """Return the frame NestedPLE uses at gamma."""
    return frames(ple)[str(frame_key(ple, gamma)[0])]


def unit_solution(ple: NestedPLE, gamma: float) -> tuple[FrameMap, NDArray, NDArray]:
    """(frame, Pi, X~) at gamma: P = gamma G^T Pi G, X = gamma G^T X~ G, G = D(gamma) M."""
    X, Pi, D, M = ple.unit_frame_solution(float(gamma))
    frame = frame_at(ple, gamma)
    assert M is frame.M   # the same frame as NestedPLE's choice
    return frame, 0.5 * (Pi + Pi.T), 0.5 * (X + X.T)


# --- double-double products --------------------------------------------------------------------
def dd_matmul(K: NDArray, W_hi: NDArray, W_lo: NDArray) -> NDArray:
    """
    K @ W for doubles K (..., p, n) and W = W_hi + W_lo given as a double-double (n, q).

    Every product exact (Dekker), the sums compensated: the result is the exact product
    correctly rounded up to about 2^-100 |K| |W| per entry, not eps |K| |W| (a gain K in
    system coordinates mapped into a graded frame keeps its small entries).
    """
    s = np.zeros(K.shape[:-1] + (W_hi.shape[1],))
    e = np.zeros_like(s)
    for j in range(K.shape[-1]):
        p, q = dd.two_prod(K[..., j:j + 1], W_hi[j][None, :] if K.ndim == 2 else W_hi[j])
        s, c = dd.two_sum(s, p)
        e = e + c + q + K[..., j:j + 1] * W_lo[j]
    return s + e


def _mp(M: NDArray) -> mp.matrix:
    return mp.matrix(np.asarray(M, float).tolist())


def _np(M: mp.matrix) -> NDArray:
    return np.array(M.tolist(), dtype=float)


def mp_inverse_dd(M: NDArray) -> tuple[NDArray, NDArray]:
    """M^-1 as a double-double (hi, lo), from VERIFY_DIGITS-digit arithmetic."""
    with mp.workdps(VERIFY_DIGITS):
        Mi = mp.inverse(_mp(M))
        hi = _np(Mi)
        lo = _np(Mi - _mp(hi))
    return hi, lo


# --- tables of Pi ----------------------------------------------------------------------------
class PiTable:
    """
    Pi(gamma) of each frame as piecewise Chebyshev series in u = ln gamma on [lo, hi].

    A homogeneous pair's Pi does not depend on gamma (the exact law P = gamma L P(1) L).
    """

    def __init__(self, ple: NestedPLE, lo: float, hi: float):
        self.ple = ple
        self.n = ple.n
        self.lo, self.hi = float(lo), float(hi)
        self.iu = np.triu_indices(self.n)
        self.frames = frames(ple)
        self.tables: dict[str, PiecewiseChebyshev] = {}
        self.constant: NDArray | None = None
        if ple.homogeneous:
            self.constant = unit_solution(ple, 1.0)[1]
            return
        a, b = math.log(self.lo), math.log(self.hi)
        switch = math.log(ple.gamma_switch)
        for key, (u0, u1) in (('critical', (a, min(b, switch))),
                              ('staircase', (max(a, switch), b))):
            if u1 <= u0:
                continue
            count = max(1, int(math.ceil((u1 - u0) / PI_PIECE_WIDTH)))
            initial = list(np.linspace(u0, u1, count + 1))
            self.tables[key] = PiecewiseChebyshev.fit(
                self._row, u0, u1, degree=PI_TABLE_DEGREE, tol=PI_TABLE_TOL,
                initial=initial, min_width=1e-6, max_segments=PI_TABLE_MAX_SEGMENTS,
                noise_floor=max(PI_TABLE_NOISE_FLOOR, NOISE_FLOOR_C * EPS
                                * float(getattr(ple, 'rounding_condition', 1.0))))

    def _row(self, u: float) -> NDArray:
        return unit_solution(self.ple, math.exp(u))[1][self.iu]

    def covers(self, lo: float, hi: float) -> bool:
        """Return whether [lo, hi] lies in the tabulated range."""
        return self.lo <= lo and hi <= self.hi

    def many(self, gammas: NDArray) -> tuple[NDArray, NDArray]:
        """(frame keys, Pi) at the gammas (Pi: (len, n, n), symmetric)."""
        g = np.atleast_1d(np.asarray(gammas, float))
        keys = frame_key(self.ple, g)
        n = self.n
        Pi = np.zeros((g.size, n, n))
        if self.constant is not None:
            Pi[:] = self.constant
            return keys, Pi
        for key, table in self.tables.items():
            sel = keys == key
            if sel.any():
                upper = table.many(np.log(g[sel]))
                U = np.empty((int(sel.sum()), n, n))
                U[:, self.iu[1], self.iu[0]] = upper     # the lower triangle, mirrored
                U[:, self.iu[0], self.iu[1]] = upper
                Pi[sel] = U
        return keys, Pi


def pi_table(ple: NestedPLE, lo: float, hi: float) -> PiTable:
    """Return a PiTable covering [lo, hi], cached on the NestedPLE (shared by design copies)."""
    cached = ple.shared_tables.get('pi_table')
    if cached is not None and cached.covers(lo, hi):
        return cached
    if cached is not None:
        lo, hi = min(lo, cached.lo), max(hi, cached.hi)
    table = PiTable(ple, lo, hi)
    ple.shared_tables['pi_table'] = table
    return table


# --- verified extreme eigenvalues ------------------------------------------------------------
@dataclass(frozen=True)
class Extremes:
    """
    Bounds at gamma: lambda_max(P) <= lmax and lambda_min(P) >= lmin for the exact P(gamma).

    Also for P_used = gamma G^T Pi_used G when a Pi_used was given. `error` is the relative
    distance (metric of Pi) covering both, `solution_error` the estimated error of the
    frame's own solution.
    """

    gamma: float
    lmax: float
    lmin: float
    error: float
    solution_error: float
    frame_error: float   # metric distance of the frame's double solution from the refined one
    Pi: NDArray          # the refined Pi
    R_max: NDArray       # L^T G: lambda_max = gamma sigma_max(R_max)^2 before the allowance


@dataclass(frozen=True)
class _ExactStaircase:
    """M' = Q^T M with (M' A M'^-1, M' B) = (H, B) in exact staircase form to 10^-digits."""

    digits: int
    Q: mp.matrix
    M: mp.matrix
    Mi: mp.matrix
    H: mp.matrix
    B: mp.matrix


def _exact_staircase(ple: NestedPLE, frame: FrameMap, gamma: float) -> _ExactStaircase | None:
    """
    Return the staircase frame made exact at the digits gamma needs, or None.

    The double M of the staircase (and homogeneous) frame maps A to a block Hessenberg form
    whose zero blocks hold rounding of eps ||A|| cond(M); D(gamma) A D^-1 / gamma multiplies
    the entry of block row i, block column j by gamma^(i - j - 1), up to gamma^(blocks - 2):
    at gamma = 141 for a 12-state single-input plant 1e21 times the rounding, and the unit
    problem of that frame has cond(Pi) near 1e21. The staircase reduction of (M A M^-1, M B)
    repeated at `digits` = VERIFY_DIGITS + (blocks - 1) log10(gamma) + log10(cond M) + 10
    digits gives an orthogonal Q near a block-diagonal one with those blocks zero to
    10^-digits, and G' = D Q^T M an exact frame with an O(1) unit problem.
    None for the critical frame and where the double frame is already exact enough.
    """
    if frame.key == 'critical':
        return None
    nb = int(max(frame.levels)) + 1 if frame.levels.size else 1
    grow = (nb - 1) * math.log10(max(gamma, 1.0))
    if grow <= EXACT_STAIRCASE_MIN_GROWTH:
        return None
    cond_m = float(np.linalg.cond(frame.M))
    digits = int(VERIFY_DIGITS + grow + math.log10(max(cond_m, 1.0))
                 + EXACT_STAIRCASE_GUARD_DIGITS)
    digits = EXACT_STAIRCASE_DIGITS_STEP * math.ceil(digits / EXACT_STAIRCASE_DIGITS_STEP)
    key = f'exact_staircase/{frame.key}'   # cached on the pair, like its pi_table
    hit = ple.shared_tables.get(key)
    if hit is not None and hit.digits >= digits:
        return hit
    blocks = [int(np.sum(frame.levels == k)) for k in range(nb)]
    with mp.workdps(digits):
        M = _mp(frame.M)
        Mi = mp.inverse(M)
        H = M * _mp(ple.system.A) * Mi
        Bw = M * _mp(ple.system.B)
        Q, H, Bw = _mp_staircase(H, Bw, blocks)
        out = _ExactStaircase(digits, Q, Q.T * M, Mi * Q, H, Bw)
    ple.shared_tables[key] = out
    return out


def _mp_staircase(H: mp.matrix, Bw: mp.matrix, blocks: list[int]
                  ) -> tuple[mp.matrix, mp.matrix, mp.matrix]:
    """
    Orthogonal staircase reduction of (H, Bw) with known block sizes, at the working digits.

    Householder reflections with column pivoting (Golub-Van Loan 5.4.1) on the block below
    the diagonal of each block column; returns Q and (Q^T H Q, Q^T Bw).
    """
    n = H.rows
    Q = mp.eye(n)
    start = prev = 0
    for k, r in enumerate(blocks):
        if start + r >= n:
            break
        C = Bw[start:n, :] if k == 0 else H[start:n, prev:start]
        U = _householder_range(C, r)
        T = mp.eye(n)
        for i in range(n - start):
            for j in range(n - start):
                T[start + i, start + j] = U[i, j]
        H = T.T * H * T
        Bw = T.T * Bw
        Q = Q * T
        prev, start = start, start + r
    return Q, H, Bw


def _householder_range(C: mp.matrix, r: int) -> mp.matrix:
    """Orthogonal U with U^T C zero below row r, for C of rank r (pivoted Householder QR)."""
    p, q = C.rows, C.cols
    W = C.copy()
    U = mp.eye(p)
    cols = list(range(q))
    for j in range(min(r, p - 1)):
        # the remaining column of largest norm below row j
        best = max(cols, key=lambda c: mp.fsum(W[i, c] ** 2 for i in range(j, p)))
        cols.remove(best)
        x = [W[i, best] for i in range(j, p)]
        norm = mp.sqrt(mp.fsum(v ** 2 for v in x))
        if norm == 0:
            continue
        v = list(x)
        v[0] += norm if x[0] >= 0 else -norm
        vv = mp.fsum(t ** 2 for t in v)
        # W <- (I - 2 v v^T / v^T v) W on rows j.., U <- U (I - 2 v v^T / v^T v)
        for c in range(q):
            f = 2 * mp.fsum(v[i] * W[j + i, c] for i in range(p - j)) / vv
            for i in range(p - j):
                W[j + i, c] -= f * v[i]
        for row in range(p):
            f = 2 * mp.fsum(U[row, j + i] * v[i] for i in range(p - j)) / vv
            for i in range(p - j):
                U[row, j + i] -= f * v[i]
    return U


def _start(At: NDArray, Bt: NDArray, X: NDArray | None, Pi: NDArray | None
           ) -> tuple[NDArray, NDArray]:
    """
    Return (X~, Pi) to start the Newton steps from.

    The double solution of (At, Bt); or the given pair (the frame's own solution) when its
    residual in eqs. ple0 and ARE is not larger.
    """
    Xf, Pf = solve_unit_pair(At, Bt)
    if X is None or Pi is None:
        return Xf, Pf
    BB = Bt @ Bt.T
    F = At + 0.5 * np.eye(At.shape[0])

    def res(Xa, Pa):
        rX = At.T @ Xa + Xa @ At + Xa @ BB @ Xa - Xa
        rP = F.T @ Pa + Pa @ F - Pa @ BB @ Pa + 2.0 * Xa
        return float(np.linalg.norm(rX) + np.linalg.norm(rP))
    return (Xf, Pf) if res(Xf, Pf) < res(X, Pi) else (X, Pi)


def _lyap(a: NDArray, q: NDArray) -> NDArray:
    Z = sla.solve_continuous_lyapunov(a, q)
    return 0.5 * (Z + Z.T)


def verified_extremes(ple: NestedPLE, gamma: float, Pi_used: NDArray | None = None
                      ) -> Extremes:
    """
    Return bounds of lambda_max and lambda_min of the exact nested-PLE P(gamma).

    P(gamma) = gamma G^T Pi G exactly when Pi solves the unit problem of (G A G^-1/gamma,
    G B) (covariance of the nested PLEs), for G = D M of the frame, or G = D Q^T M with the
    staircase made exact (_exact_staircase). The residuals of X~, Pi in both nested
    equations (eq. ple0 in its Riccati form, eq. ARE) are evaluated at VERIFY_DIGITS digits
    with that exact unit problem; Newton steps (Lyapunov solves in double, accumulated at
    VERIFY_DIGITS digits) refine Pi, the last step bounds its error e, and the metric size
    ||L^-1 e L^-T|| (Pi = L L^T, Cholesky at VERIFY_DIGITS digits) with a factor 2, plus the
    Cholesky factor's rounding, is the allowance. The products L^T G and G^-1 L^-T are
    formed at VERIFY_DIGITS digits and rounded, so their largest singular values carry only
    a few eps.
    DesignError when the estimated error exceeds MAX_SOLUTION_ERROR.
    """
    gamma = float(gamma)
    frame, Pi, X = unit_solution(ple, gamma)
    n = ple.n
    A, B = ple.system.A, ple.system.B
    I = np.eye(n)  # noqa: E741
    exact = _exact_staircase(ple, frame, gamma)
    with mp.workdps(VERIFY_DIGITS if exact is None else exact.digits):
        g = mp.mpf(gamma)
        if exact is None:
            Gm = _mp(frame.D(gamma)[:, None] * frame.M)
            Gi = mp.inverse(Gm)
            Am = Gm * _mp(A) * Gi / g
            Bm = Gm * _mp(B)
            Wm = None
        else:
            # G = D(gamma) Q^T M: D A D^-1 / gamma entrywise from the exact staircase H, so
            # the entries the structure makes zero stay at 10^-digits (a product G A G^-1
            # would carry their rounding times gamma^(levels)).
            d = [g ** int(v) for v in frame.levels]
            Am = mp.matrix(n, n)
            Wm = mp.matrix(n, n)
            for i in range(n):
                for j in range(n):
                    Am[i, j] = exact.H[i, j] * d[i] / d[j] / g
                    Wm[i, j] = exact.Q[i, j] * d[i] / d[j]
            Dm = mp.diag(d)
            Gm = Dm * exact.M
            Gi = exact.Mi * mp.diag([1 / v for v in d])
            Bm = Dm * exact.B
    with mp.workdps(VERIFY_DIGITS):
        BBm = Bm * Bm.T
        half = mp.eye(n) * mp.mpf(0.5)
        At, BB = _np(Am), _np(BBm)
        if Wm is not None:
            # The frame's double Pi (and a tabulated one) in the exact frame: P = gamma G^T Pi G
            # = gamma G'^T (W^T Pi W) G' with W = G G'^-1 = D Q D^-1.
            Pi = _np(Wm.T * _mp(Pi) * Wm)
            if Pi_used is not None:
                Pi_used = _np(Wm.T * _mp(Pi_used) * Wm)
    Pi0 = 0.5 * (Pi + Pi.T)
    # Newton starts from the double solution of the exact unit problem rounded to double (the
    # frame's own Pi solves its double data, which can be far from the exact ones at large
    # gamma), or from the frame's Pi where that one is better (smaller first residual).
    # A pair whose unit problems are solved in double-double (NestedPLE.extended) starts
    # from the double-double solution of the exact unit problem, its corrections scaled to
    # the unit diagonal of the solution (ptstab_ros.core.ple.scaled_lyap): unscaled double
    # corrections gain no digits where cond(Pi) approaches 1/eps.
    extended = bool(getattr(ple, 'extended', False))
    try:
        if extended:
            Xs, Ps = solve_unit_pair_dd(At, _np(Bm))
            X, Pi = dd.to_double(Xs), dd.to_double(Ps)
            Li = whitening(Ps)   # Li Pi Li^T near I: the metric of Pi
        else:
            X, Pi = _start(At, _np(Bm), X if Wm is None else None,
                           Pi0 if Wm is None else None)
            Li = sla.solve_triangular(np.linalg.cholesky(Pi), I, lower=True)
    except np.linalg.LinAlgError as exc:
        raise DesignError(f'P({gamma:.6g}) is not positive definite in its frame') from exc

    def metric(E: NDArray) -> float:
        return float(np.linalg.norm(Li @ E @ Li.T, 2))
    # Newton steps: residuals at VERIFY_DIGITS digits, corrections from double Lyapunov
    # solves (the exact unit problem rounded to double: every entry to its own accuracy),
    # accumulated at VERIFY_DIGITS digits: the refined X~, Pi are never rounded to double, so
    # their accuracy is not limited by eps cond(Pi) (the rounding of a stored double Pi in
    # its own metric), only by the convergence of the steps.
    solution_error = math.inf
    with mp.workdps(VERIFY_DIGITS):
        if extended:
            Xm, Pm = _mp(Xs[0]) + _mp(Xs[1]), _mp(Ps[0]) + _mp(Ps[1])
        else:
            Xm, Pm = _mp(X), _mp(Pi)
    try:
        for _ in range(VERIFY_REFINE_STEPS):
            with mp.workdps(VERIFY_DIGITS):
                rX = _np(Am.T * Xm + Xm * Am + Xm * BBm * Xm - Xm)
                rP = _np((Am + half).T * Pm + Pm * (Am + half) - Pm * BBm * Pm + 2 * Xm)
            X, Pi = _np(Xm), _np(Pm)
            if extended:
                dX = 0.5 * (lambda Z: Z + Z.T)(scaled_lyap(At + BB @ X - 0.5 * I, -rX, X))
                dP = 0.5 * (lambda Z: Z + Z.T)(scaled_lyap(At + 0.5 * I - BB @ Pi,
                                                           -rP - 2.0 * dX, Pi))
            else:
                dX = _lyap((At + BB @ X - 0.5 * I).T, -rX)
                dP = _lyap((At + 0.5 * I - BB @ Pi).T, -rP - 2.0 * dX)
            step = metric(dP)
            with mp.workdps(VERIFY_DIGITS):
                Xm, Pm = Xm + _mp(dX), Pm + _mp(dP)
            # Quadratic convergence: the error after a step is far below the step itself;
            # the step size (doubled) bounds it once the steps fall.
            if step >= solution_error:
                break
            solution_error = step
            if step <= REFINED:
                break
        with mp.workdps(VERIFY_DIGITS):
            Pm = (Pm + Pm.T) * mp.mpf(0.5)
            Lm = mp.cholesky(Pm)
            Lmi = mp.inverse(Lm)
    except (np.linalg.LinAlgError, ValueError, ZeroDivisionError) as exc:
        raise DesignError(f'P({gamma:.6g}) cannot be verified in its frame: {exc}') from exc
    Pi = _np(Pm)
    # The metric from here on is that of the refined Pi (L its Cholesky factor at
    # VERIFY_DIGITS digits, rounded).
    L = _np(Lm)
    Li = _np(Lmi)
    solution_error = max(solution_error, metric(dP))
    frame_error = metric(Pi0 - Pi)
    # Cholesky at VERIFY_DIGITS digits: L L^T = Pi + F with |F| <= gamma_(n+1) |L| |L|^T
    # (Higham, Thm 10.3) at that unit roundoff; its metric size below.
    unit = 10.0 ** (1 - VERIFY_DIGITS)
    chol = (n + 1) * unit * float(np.linalg.norm(Li, 2) ** 2
                                  * np.linalg.norm(np.abs(L) @ np.abs(L).T, 2))
    error = 2.0 * solution_error + ROUNDING_C * chol
    if Pi_used is not None:
        error = max(error, metric(Pi_used - Pi) + 2.0 * solution_error + ROUNDING_C * chol)
    if not error <= MAX_SOLUTION_ERROR:
        raise DesignError(
            f'P(gamma = {gamma:.6g}) is not resolved in double precision in its frame'
            f' (estimated relative error {error:.2g} > {MAX_SOLUTION_ERROR:g}): no certificate'
            ' can be computed for this plant at this gamma')
    with mp.workdps(VERIFY_DIGITS):
        R_max = _np(Lm.T * Gm)
        R_min = _np(Gi * Lmi.T)
    s_max = float(np.linalg.svd(R_max, compute_uv=False)[0])
    s_inv = float(np.linalg.svd(R_min, compute_uv=False)[0])
    # The SVD of the rounded products: relative errors of a few (n + 2) eps.
    svd = ROUNDING_C * (n + 2) * EPS
    lmax = gamma * s_max ** 2 * (1.0 + svd) ** 2 * (1.0 + error)
    lmin = (1.0 - error) * gamma / (s_inv ** 2 * (1.0 + svd) ** 2)
    return Extremes(gamma, lmax, lmin, error, solution_error, frame_error, Pi, R_max)


def estimated_lmin(ple: NestedPLE, gammas: NDArray, Pi: NDArray, keys: NDArray) -> NDArray:
    """
    lambda_min(gamma G^T Pi G) at many gammas in double (for searches; not verified).

    1/lambda_max(P^-1) = 1 / sigma_max(M^-1 D^-1 L^-T)^2 / gamma, with M^-1 of each frame
    once.
    """
    g = np.asarray(gammas, float)
    out = np.empty(g.size)
    L = np.linalg.cholesky(Pi)
    Li = np.linalg.inv(L)
    for key, frame in frames(ple).items():
        sel = keys == key
        if not sel.any():
            continue
        Mi = np.linalg.inv(frame.M)
        D = frame.D(g[sel])
        R = Mi[None] @ (np.swapaxes(Li[sel], -1, -2) / D[:, :, None])
        s = np.linalg.norm(R, 2, axis=(-2, -1))
        out[sel] = g[sel] / s ** 2
    return out
