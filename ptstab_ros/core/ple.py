# SPDX-License-Identifier: Apache-2.0
"""Nested parametric Lyapunov equations (paper eqs. ple0/ple1): X, Y, P = Y - X and dP/dgamma."""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Literal, overload
import warnings

import numpy as np
from numpy.typing import NDArray
import scipy.linalg as sla

from . import ddarith as dd
from .constants import (AXIS_C, CLUSTER_C, COND_LIMIT, EXTENDED_COND_LIMIT, EXTENDED_CONDITION,
                        EXTENDED_RETRY_CONDITION, EXTENDED_ROUNDING, EXTENDED_STALL,
                        EXTENDED_STEP_FLOOR, EXTENDED_STEPS, FRAME_AGREEMENT, FRAME_AGREEMENT_MAX,
                        FRAME_NOISE, HOMOGENEOUS_TOL, INVERSE_START, NEWTON_FLOOR,
                        NEWTON_RESIDUAL, NEWTON_STEPS, PERTURB, PERTURB_SEED, PERTURB_TRIALS,
                        RANK_NOISE, RANK_TOL, REFINE_DIGITS, SPLIT_SHIFT, SWITCH_BISECTIONS,
                        SWITCH_DECADES, UNCONTROLLABLE_DISTANCE, UNIT_REFINE_STEPS,
                        ZERO_LIMIT_POINTS)
from .system import DesignError, LinearSystem

__all__ = ['PLESolution', 'HStats', 'NestedPLE', 'CriticalFrame', 'naive_P', 'delta_bar',
           'PerturbedSolveWarning', 'solve_unit_pair_dd', 'whitening', 'scaled_lyap']


class PerturbedSolveWarning(RuntimeWarning):
    """
    A Lyapunov solve of the frames was near singular and solved with perturbed data.

    The design goes on: the Newton refinement, the frames' agreement check and the
    certificate's verification judge the result (a design that is not resolved is refused
    by name). `ptstab` ignores this category; the Python API shows it.
    """


# Bartels-Stewart's triangular step (what scipy's solve_continuous_lyapunov calls).
_TRSYL = sla.lapack.dtrsyl


@dataclass(frozen=True)
class PLESolution:
    """X, Y, P = Y - X and their derivatives in gamma, in the system's coordinates."""

    gamma: float
    X: NDArray
    Y: NDArray
    P: NDArray
    dX: NDArray
    dP: NDArray


@dataclass(frozen=True)
class HStats:
    """Spectral data of H = 2 n gamma P^(-1/2) dP/dgamma P^(-1/2) (Theorem 1, item 6)."""

    delta: float      # lambda_max(H) = delta(gamma) of Section 4
    trace: float      # tr(H)
    trace_sq: float   # tr(H^2)

    def delta_bar(self, n: int) -> float:
        """Return the eigenvalue bound of Theorem 1 item 6 (delta-bar_c)."""
        return float(delta_bar(self.trace, self.trace_sq, n))


def delta_bar(trace, trace_sq, n: int):
    """
    Return delta-bar_c of Theorem 1 item 6, elementwise on arrays of traces.

    delta-bar_c = tr H/n + sqrt((n-1)/n (tr H^2 - (tr H)^2/n)).
    """
    spread = np.maximum(0.0, trace_sq - trace ** 2 / n)
    return trace / n + np.sqrt((n - 1) / n * spread)


def _sym(M: NDArray) -> NDArray:
    return 0.5 * (M + M.T)


def naive_P(A: NDArray, B: NDArray, gamma: float) -> tuple[NDArray, NDArray]:
    """
    P(gamma) the plain way: two Lyapunov solves (eqs. lyap0, lyap00), inverses, Y - X.

    The baseline of the benchmarks and of the accuracy comparison; returns (P, B^T P).
    """
    n = A.shape[0]
    I = np.eye(n)  # noqa: E741  (I: the identity, as in the paper's formulas)
    BB = B @ B.T
    X = np.linalg.inv(sla.solve_continuous_lyapunov(A - 0.5 * gamma * I, -BB))
    Y = np.linalg.inv(sla.solve_continuous_lyapunov(A + BB @ X + 0.5 * gamma * I, BB))
    P = _sym(Y - X)
    return P, B.T @ P


class _Schur:
    """
    Real Schur form M = U T U^T, reused by the Lyapunov equations of M + c I and of its transpose.

    What scipy's solve_continuous_lyapunov does (Bartels-Stewart: Schur form, then LAPACK's
    ?TRSYL), with the Schur form, the dominant cost, computed once for the equations of one
    matrix: shifting M by c I shifts T by c I, and M^T's equation is T's transposed one.
    """

    def __init__(self, M: NDArray) -> None:
        self.T, self.U = sla.schur(M, output='real')

    def max_real_eigenvalue(self) -> float:
        # The standardized real Schur form: a 2 x 2 block's diagonal is its pair's real part.
        return float(np.max(np.diag(self.T)))

    def lyap(self, Q: NDArray, shift: float = 0.0, transpose: bool = False) -> NDArray:
        """
        Solve (M + shift I) Z + Z (M + shift I)^T = Q, or with M^T for M when `transpose`.

        As scipy's solver: near-singular equations (eigenvalues of M + shift I that sum to
        about zero) are solved with perturbed coefficients, with the same warning.
        """
        T = self.T + shift * np.eye(self.T.shape[0]) if shift else self.T
        F = self.U.T @ Q @ self.U
        trana, tranb = ('T', 'N') if transpose else ('N', 'T')
        Z, scale, info = _TRSYL(T, T, F, trana=trana, tranb=tranb)
        if info < 0:
            raise ValueError(f'?TRSYL: illegal value in argument {-info}')
        if info == 1:
            warnings.warn('Input "a" has an eigenvalue pair whose sum is very close to or'
                          ' exactly zero. The solution is obtained via perturbing the'
                          ' coefficients.', PerturbedSolveWarning, stacklevel=2)
        return self.U @ (Z / scale) @ self.U.T


def _newton_are(F: NDArray, BB: NDArray, X: NDArray, P: NDArray
                ) -> tuple[NDArray, _Schur | None] | None:
    """
    Newton steps on F^T P + P F - P BB P + 2 X = 0 from P: (P, Schur form of F - BB P or None).

    One step, and a second when the first leaves a relative residual above NEWTON_FLOOR. None
    unless the result is positive definite, stabilizing, with a residual at rounding level.
    The Schur form of the closed loop F - BB P at the result is returned when the Hurwitz check
    needed it (it serves the derivative's Lyapunov equation), else None.
    """
    def residual(P: NDArray) -> tuple[NDArray, float]:
        R = F.T @ P + P @ F - P @ BB @ P + 2.0 * X
        size = np.linalg.norm(F.T @ P) + np.linalg.norm(P @ BB @ P) + 2.0 * np.linalg.norm(X)
        return R, float(np.linalg.norm(R) / size)

    S: _Schur | None = None
    with np.errstate(all='ignore'):
        try:
            R, relative = residual(P)
            for step in range(NEWTON_STEPS):
                if step > 0 and relative <= NEWTON_FLOOR:
                    break
                P = _sym(P + _Schur(F - BB @ P).lyap(-R, transpose=True))
                R, relative = residual(P)
        except (ValueError, np.linalg.LinAlgError):
            return None   # a non-finite or singular step: no Newton solution from this start
    if not relative <= NEWTON_RESIDUAL:
        return None
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return None
    # The stabilizing solution, not another one: F - BB P must be Hurwitz (Item 1). With
    # P > 0 it is when (F - BB P)^T P + P (F - BB P) = -(P BB P + 2 X) + R < 0, which holds
    # when 2 X - ||R||_F I > 0 (||R||_2 <= ||R||_F); else the eigenvalues decide.
    try:
        np.linalg.cholesky(2.0 * X - np.linalg.norm(R) * np.eye(X.shape[0]))
    except np.linalg.LinAlgError:
        S = _Schur(F - BB @ P)
        if S.max_real_eigenvalue() >= 0.0:
            return None
    return P, S


def _inverse_spd(W: NDArray) -> NDArray:
    C = np.linalg.cholesky(W)
    Ci = sla.solve_triangular(C, np.eye(W.shape[0]), lower=True)
    return _sym(Ci.T @ Ci)


@overload
def _solve_unit(At: NDArray, Bt: NDArray, derivatives: Literal[True] = True
                ) -> tuple[NDArray, NDArray, NDArray, NDArray]: ...


@overload
def _solve_unit(At: NDArray, Bt: NDArray, derivatives: bool
                ) -> tuple[NDArray, NDArray, NDArray | None, NDArray | None]: ...


def _solve_unit(At: NDArray, Bt: NDArray, derivatives: bool = True
                ) -> tuple[NDArray, NDArray, NDArray | None, NDArray | None]:
    """
    X, P, dX/dgamma, dP/dgamma of the nested PLEs at gamma = 1 for the pair (At, Bt).

    X from eq. lyap0 (W = X^-1). P starts as Y - X (Y^-1 from eq. lyap00), which loses the
    digits that Y and X share (about log10(1/gamma) in the critical frame at small gamma),
    and is then corrected by NEWTON_STEPS Newton steps on the residual of
    (At + I/2)^T P + P (At + I/2) - P Bt Bt^T P + 2 X = 0 (paper eq. ARE with Y = P + X),
    each one Lyapunov solve: for the paper's example the metric error goes from 8.5e-6 to
    1e-15 at gamma = 1e-6 in one step, at a third of the cost of a Riccati solver (n = 64).
    Should the steps not converge, the Schur-method Riccati solver decides. The derivatives
    come from the differentiated equations (proof of Item 6).
    """
    m = Bt.shape[1]
    BB = Bt @ Bt.T
    X = _inverse_spd(_sym(_Schur(At).lyap(-BB, shift=-0.5)))
    F = At + 0.5 * np.eye(At.shape[0])
    # Y's equation (matrix At + BB X + I/2) and dX's (its transpose shifted by -I) share a
    # Schur form.
    SM = _Schur(At + BB @ X)
    solved = None
    try:
        Y = _inverse_spd(_sym(SM.lyap(BB, shift=0.5)))
        solved = _newton_are(F, BB, X, _sym(Y - X))
    except np.linalg.LinAlgError:
        pass   # Y^-1 not numerically positive definite: no start for the Newton steps
    S: _Schur | None = None
    if solved is None:
        P = _sym(sla.solve_continuous_are(F, Bt, 2.0 * X, np.eye(m)))
    else:
        P, S = solved
    if not derivatives:
        return X, P, None, None
    S = S or _Schur(F - BB @ P)
    # (At + BB X - I/2)^T dX + dX (At + BB X - I/2) = X, and with Ac = At - BB P + I/2:
    # Ac^T dP + dP Ac = -(P + 2 X) - 2 dX.
    dX = _sym(SM.lyap(X, shift=-0.5, transpose=True))
    dP = _sym(S.lyap(-(P + 2.0 * X) - 2.0 * dX, transpose=True))
    return X, P, dX, dP


def solve_unit_pair(At: NDArray, Bt: NDArray) -> tuple[NDArray, NDArray]:
    """Return X~, P~ of the nested PLEs at gamma = 1 for the pair (At, Bt), symmetrized."""
    X, P, _, _ = _solve_unit(At, Bt, derivatives=False)
    return _sym(X), _sym(P)


# --- the unit problem in double-double (single-input plants of many states) ------------------
DDUnit = tuple[dd.DD, dd.DD, 'dd.DD | None', 'dd.DD | None']


def _neg(x: dd.DD) -> dd.DD:
    return -x[0], -x[1]


def _lyap_residual(FT: dd.DD, Z: dd.DD, rest: dd.DD) -> dd.DD:
    """Return F^T Z + Z F + rest in double-double (Z symmetric)."""
    FZ = dd.matmul(FT, Z)
    return dd.add(dd.add(FZ, dd.transpose(FZ)), rest)


def _refine(Z: dd.DD, residual, correction) -> dd.DD:
    """
    Newton (or iterative-refinement) steps Z <- Z + correction(residual(Z)) in double-double.

    The residual is evaluated in double-double and rounded, the correction solved in double;
    at most EXTENDED_STEPS steps, stopping when a step falls below EXTENDED_STEP_FLOOR of
    ||Z|| or stops falling (quadratic or, for the linear equations, eps kappa convergence).
    """
    last = math.inf
    for _ in range(EXTENDED_STEPS):
        C = _sym(correction(dd.to_double(residual(Z)), dd.to_double(Z)))
        Z = dd.sym(dd.add(Z, dd.dd(C)))
        step = float(np.linalg.norm(C)) / max(dd.norm(Z), np.finfo(float).tiny)
        if not np.isfinite(step):
            raise np.linalg.LinAlgError('double-double refinement: non-finite step')
        # Done when the step, or the next one predicted from the ratio of the last two (at
        # least linear convergence), is below the floor, or when the steps stop falling.
        if (step <= EXTENDED_STEP_FLOOR or step > EXTENDED_STALL * last
                or (last < math.inf and step * step <= EXTENDED_STEP_FLOOR * last)):
            break
        last = step
    return Z


def _hamiltonian_start(F: NDArray, BB: NDArray, X: NDArray) -> NDArray:
    """
    Return the stabilizing solution of F^T P + P F - P BB P + 2 X = 0 in double, or NaN.

    P = U21 U11^-1 from the ordered real Schur form of the Hamiltonian matrix [[F, -BB],
    [-2X, -F^T]] after a diagonal balancing D (its stable invariant subspace is D U): a start
    for the Newton steps, not accurate in itself.
    """
    n = F.shape[0]
    H = np.block([[F, -BB], [-2.0 * X, -F.T]])
    try:
        with np.errstate(all='ignore'):
            _, (d, _) = sla.matrix_balance(H, permute=False, separate=True)
            _, U, sdim = sla.schur(H * d[None, :] / d[:, None], output='real', sort='lhp')
            if sdim != n:
                return np.full((n, n), np.nan)
            U = d[:, None] * U
            return _sym(np.linalg.solve(U[:n, :n].T, U[n:, :n].T).T)
    except (np.linalg.LinAlgError, ValueError):
        return np.full((n, n), np.nan)


def _whitening(P: dd.DD) -> NDArray | None:
    """
    Return a double T with T P T^T near I: L^-1 S^-1, L L^T the Cholesky of S^-1 P S^-1.

    S = diag(w), powers of two with w^2 near diag P (an exact scaling). None when the rounded
    S^-1 P S^-1 is not numerically positive definite. T is an exact double matrix: a
    congruence with it formed in double-double loses nothing, however accurate T is.
    """
    w = _weights(dd.to_double(P))
    try:
        L = np.linalg.cholesky(dd.to_double(P) / np.outer(w, w))
    except np.linalg.LinAlgError:
        return None
    n = L.shape[0]
    return sla.solve_triangular(L, np.eye(n), lower=True) / w[None, :]


def _congruence(T: NDArray, Z: dd.DD) -> dd.DD:
    """Return T Z T^T in double-double."""
    T_ = dd.dd(T)
    return dd.sym(dd.matmul(dd.matmul(T_, Z), dd.transpose(T_)))


def _inverse_spd_dd(W: dd.DD) -> dd.DD:
    """
    W^-1 in double-double for a symmetric positive definite W.

    With T = _whitening(W): W^-1 = T^T G^-1 T, G = T W T^T near I, inverted by Newton-Schulz
    steps Z <- Z + Z (I - G Z) from the double inverse of G (each squares ||I - G Z||). Where
    double cannot whiten W, the Cholesky factor of S^-1 W S^-1 in double-double, inverted.
    """
    n = W[0].shape[0]
    T = _whitening(W)
    if T is not None:
        G = _congruence(T, W)
        eye = dd.dd(np.eye(n))
        Z = dd.dd(_sym(np.linalg.inv(dd.to_double(G))))
        for _ in range(EXTENDED_STEPS):
            E = dd.add(eye, _neg(dd.matmul(G, Z)))
            size = float(np.linalg.norm(dd.to_double(E)))
            if not size <= INVERSE_START:
                break
            Z = dd.add(Z, dd.matmul(Z, E))
            if size * size <= EXTENDED_STEP_FLOOR:
                return _congruence(T.T, Z)
    w = _weights(dd.to_double(W))
    s = 1.0 / np.outer(w, w)
    Li = dd.solve_lower(dd.cholesky((W[0] * s, W[1] * s)), dd.dd(np.eye(n)))
    Wi = dd.matmul(dd.transpose(Li), Li)
    return dd.sym((Wi[0] * s, Wi[1] * s))


def _weights(Z: NDArray) -> NDArray:
    """Return powers of two near sqrt(|diag Z|): the diagonal scaling of Z's corrections."""
    d = np.abs(np.diag(Z))
    d = np.where(d > 0.0, d, max(float(np.max(d)), 1.0))
    return np.exp2(np.round(0.5 * np.log2(d)))


class _ScaledSchur:
    """
    Solve F^T Z + Z F = Q as Z = S Z' S, S = diag(w), G^T Z' + Z' G = S^-1 Q S^-1, G = S F S^-1.

    w are powers of two (exact scalings): Z' is Z with its diagonal near 1, whose solve in
    double is accurate to eps relative to Z' (a graded P~ spans 1e17 on its diagonal, the
    unscaled correction would be accurate only to eps of its largest entries). The Schur form
    of G is computed once, for every right-hand side.
    """

    def __init__(self, F: NDArray, w: NDArray) -> None:
        self.w = w
        self.S = _Schur(F * w[:, None] / w[None, :])

    def lyap(self, Q: NDArray) -> NDArray:
        w = self.w
        return self.S.lyap(Q / w[:, None] / w[None, :], transpose=True) * w[:, None] * w[None, :]


def _solve_unit_dd(At: NDArray, Bt: NDArray, derivatives: bool = True) -> DDUnit:
    """
    X~, P~ (and dX~, dP~) at gamma = 1 for (At, Bt), in double-double (about 32 digits).

    For unit problems whose P~ is too ill conditioned for double (cond(P~) of a single-input
    chain of 20 states is 6e16). The data (At, Bt) are taken as exact; every residual is
    evaluated in double-double, every correction is one double Lyapunov solve scaled by
    powers of two to the solution's unit diagonal (_ScaledSchur):

    - W = X~^-1 of eq. lyap0, (At - I/2) W + W (At - I/2)^T + B B^T = 0, refined from its
      double solution, and X~ its inverse in double-double (a Newton step on the Riccati form
      of eq. ple0 would use the closed loop At + B B^T X - I/2, whose Lyapunov operator is too
      ill conditioned for its corrections to gain digits);
    - P~ by Newton steps on eq. ARE from the Schur-method Riccati solver's double solution;
    - dX~ = -X~ dW X~ with (At - I/2) dW + dW (At - I/2)^T = W (the derivative of eq. lyap0),
      and dP~ refined on its equation Ac^T dP + dP Ac = -(P + 2 X) - 2 dX, Ac = At + I/2 -
      B B^T P (proof of Item 6).

    np.linalg.LinAlgError (or ValueError) when a step fails.
    """
    n, m = Bt.shape
    I = np.eye(n)  # noqa: E741  (I: the identity, as in the paper's formulas)
    BB = Bt @ Bt.T
    B_ = dd.dd(Bt)
    Fw = At - 0.5 * I
    Fw_ = dd.dd(Fw)
    W0 = _sym(_Schur(At).lyap(-BB, shift=-0.5))
    SW = _ScaledSchur(Fw.T, _weights(W0))
    W = _refine(dd.dd(W0), lambda W: _lyap_residual(Fw_, W, dd.dd(BB)),
                lambda R, _: SW.lyap(-R))
    X = _inverse_spd_dd(W)
    Xd = dd.to_double(X)
    F = At + 0.5 * I
    F_T = dd.dd(F.T)
    X2 = dd.scale(X, 2.0)
    SP: list[_ScaledSchur] = []

    def p_residual(P: dd.DD) -> dd.DD:
        PB = dd.matmul(P, B_)
        return _lyap_residual(F_T, P, dd.add(_neg(dd.matmul(PB, dd.transpose(PB))), X2))

    def p_correction(R: NDArray, Pd: NDArray) -> NDArray:
        SP[:] = [_ScaledSchur(F - BB @ Pd, _weights(Pd))]
        return SP[0].lyap(-R)

    def newton(P0: NDArray) -> dd.DD | None:
        if not np.all(np.isfinite(P0)):
            return None
        try:
            P = _refine(dd.dd(P0), p_residual, p_correction)
        except (np.linalg.LinAlgError, ValueError):
            return None
        # The stabilizing solution (Item 1): the last step's closed loop is Hurwitz.
        return P if SP and SP[0].S.max_real_eigenvalue() < 0.0 else None
    # The start: the Schur method on the balanced Hamiltonian matrix (a quarter of the cost of
    # scipy's QZ-based solver, as accurate: eps cond(P~) relative to ||P~||), else scipy's
    # Riccati solver, else _solve_unit's solution (Y - X and double Newton steps).
    P = newton(_hamiltonian_start(F, BB, Xd))
    if P is None:
        try:
            with np.errstate(all='ignore'):
                P = newton(_sym(sla.solve_continuous_are(F, Bt, 2.0 * Xd, np.eye(m))))
        except (np.linalg.LinAlgError, ValueError):
            pass
    if P is None:
        try:
            P = newton(_solve_unit(At, Bt, derivatives=False)[1])
        except (np.linalg.LinAlgError, ValueError):
            pass
    if P is None:
        raise np.linalg.LinAlgError('no stabilizing solution of eq. ARE in double-double')
    if not derivatives:
        return X, P, None, None
    dW = _refine(dd.dd(_sym(SW.lyap(dd.to_double(W)))),
                 lambda Z: _lyap_residual(Fw_, Z, _neg(W)), lambda R, _: SW.lyap(-R))
    dX = _neg(dd.sym(dd.matmul(dd.matmul(X, dW), X)))
    # The closed loop of the last Newton step (its P is within the last step of the result).
    S = SP[0]
    AcT = dd.add(F_T, _neg(dd.matmul(dd.matmul(P, B_), dd.dd(Bt.T))))
    rest = dd.add(P, dd.add(X2, dd.scale(dX, 2.0)))
    dP = _refine(dd.dd(_sym(S.lyap(-dd.to_double(rest)))),
                 lambda Z: _lyap_residual(AcT, Z, rest), lambda R, _: S.lyap(-R))
    return X, P, dX, dP


def solve_unit_pair_dd(At: NDArray, Bt: NDArray) -> tuple[dd.DD, dd.DD]:
    """Return X~, P~ of the nested PLEs at gamma = 1 for (At, Bt) in double-double."""
    X, P, _, _ = _solve_unit_dd(At, Bt, derivatives=False)
    return X, P


def whitening(P: dd.DD) -> NDArray:
    """
    Return a double T with T P T^T near I for a double-double P > 0.

    _whitening, else from the double-double Cholesky factor of S^-1 P S^-1, inverted and
    rounded. np.linalg.LinAlgError when P is not positive definite in double-double.
    """
    T = _whitening(P)
    if T is None:
        n = P[0].shape[0]
        w = _weights(dd.to_double(P))
        s = 1.0 / np.outer(w, w)
        L = dd.cholesky((P[0] * s, P[1] * s))
        T = dd.to_double(dd.solve_lower(L, dd.dd(np.eye(n)))) / w[None, :]
    return T


def scaled_lyap(F: NDArray, Q: NDArray, Z: NDArray) -> NDArray:
    """Solve F^T C + C F = Q scaled by powers of two to the unit diagonal of Z (_ScaledSchur)."""
    return _ScaledSchur(F, _weights(Z)).lyap(Q)


def _h_matrix_dd(P: dd.DD, dP: dd.DD) -> tuple[NDArray, NDArray]:
    """
    (T dP T^T, T P T^T) rounded to double, for an exact double T with T P T^T near I.

    The pencil's generalized eigenvalues are those of P^-1 dP (an exact congruence formed in
    double-double), and its second matrix is well conditioned: rounding both to double costs
    nothing. T from _whitening, else from the double-double Cholesky factor of S^-1 P S^-1
    (S = diag(w), powers of two), inverted and rounded. np.linalg.LinAlgError when P is not
    positive definite in double-double.
    """
    T = whitening(P)
    return dd.to_double(_congruence(T, dP)), dd.to_double(_congruence(T, P))


def _condition_dd(P: dd.DD, equilibrated: bool = False) -> float:
    """
    Return cond(P) = lambda_max(P) lambda_max(P^-1) of a double-double P (inf if not > 0).

    With `equilibrated`, that of S^-1 P S^-1 for S = diag(w) (powers of two, w^2 near the
    diagonal of P).
    """
    if equilibrated:
        w = _weights(dd.to_double(P))
        s = 1.0 / np.outer(w, w)
        P = (P[0] * s, P[1] * s)
    try:
        Pi = dd.to_double(_inverse_spd_dd(P))
    except np.linalg.LinAlgError:
        return math.inf
    return float(np.linalg.eigvalsh(dd.to_double(P))[-1] * np.linalg.eigvalsh(Pi)[-1])


def _round_unit(sol: DDUnit) -> tuple[NDArray, NDArray, NDArray | None, NDArray | None]:
    """Return a double-double unit solution rounded to double."""
    return tuple(None if z is None else dd.to_double(z) for z in sol)  # type: ignore[return-value]


def _refine_unit(At: NDArray, Bt: NDArray, X: NDArray, P: NDArray) -> tuple[NDArray, NDArray]:
    """
    Refine X and P by Newton steps on the residuals of eq. ple0 (Riccati form) and eq. ARE.

    At gamma = 1, with the residuals in REFINE_DIGITS-digit arithmetic and the corrections from
    the double-precision Lyapunov solves: X and P come out correctly rounded (for a chain of 12
    integrators the plain solve is 5e-11 off in the metric of P, refined 0).

    Used once per homogeneous pair, whose unit-gamma solution serves every gamma.
    """
    import mpmath as mp

    n = At.shape[0]
    I = np.eye(n)  # noqa: E741  (I: the identity, as in the paper's formulas)
    BB = Bt @ Bt.T

    def to_mp(M):
        return mp.matrix(M.tolist())

    def to_np(M):
        return np.array(M.tolist(), dtype=float)

    with mp.workdps(REFINE_DIGITS):
        A_, BB_, half = to_mp(At), to_mp(BB), mp.eye(n) * mp.mpf(0.5)
        for _ in range(UNIT_REFINE_STEPS):
            X_ = to_mp(X)
            R = to_np(A_.T * X_ + X_ * A_ + X_ * BB_ * X_ - X_)
            X = X + _sym(sla.solve_continuous_lyapunov((At + BB @ X - 0.5 * I).T, -R))
        X_ = to_mp(X)
        for _ in range(UNIT_REFINE_STEPS):
            P_ = to_mp(P)
            R = to_np((A_ + half).T * P_ + P_ * (A_ + half) - P_ * BB_ * P_ + 2 * X_)
            P = P + _sym(sla.solve_continuous_lyapunov((At + 0.5 * I - BB @ P).T, -R))
    return X, P


def _homogenizing_similarity(Ah: NDArray, blocks: list[int], scale: float) -> NDArray | None:
    """
    Return a block upper triangular T with T^-1 A_h T block subdiagonal, or None.

    T has identity diagonal blocks; None when there is no such T.

    Such a T keeps the staircase flags and B_h, so the pair is then homogeneous in the new
    coordinates: integrator chains after any similarity (not only an orthogonal one). Column
    block j + 1 of T follows from column block j of A_h T = T N (N the subdiagonal blocks of
    A_h): T_(i, j+1) N_(j+1, j) = (A_h T)_(i, j) for i <= j, solvable since N_(j+1, j) has full
    row rank; the last column block must give A_h T_(:, last) = 0.
    """
    edges = np.cumsum([0] + blocks)
    K = len(blocks)
    n = int(edges[-1])
    T = np.eye(n)

    def blk(k: int) -> slice:
        return slice(int(edges[k]), int(edges[k + 1]))
    for j in range(K - 1):
        N = Ah[blk(j + 1), blk(j)]
        rhs = Ah[: edges[j + 1], :] @ T[:, blk(j)]
        sol, *_ = np.linalg.lstsq(N.T, rhs.T, rcond=None)
        T[: edges[j + 1], blk(j + 1)] = sol.T
        if np.linalg.norm(sol.T @ N - rhs) > HOMOGENEOUS_TOL * scale * np.linalg.norm(T):
            return None
    if np.linalg.norm(Ah @ T[:, blk(K - 1)]) > HOMOGENEOUS_TOL * scale * np.linalg.norm(T):
        return None
    if np.linalg.cond(T) > 1.0 / HOMOGENEOUS_TOL:
        return None
    return T


class _Perturbed:
    """
    Eigenvalues of A + E for a few random E with ||E|| = PERTURB eps ||A||, matched to those of A.

    what rounding can do to each eigenvalue (a multiple eigenvalue splits by about (PERTURB
    eps)^(1/k), a simple one moves by its condition number times eps).
    """

    def __init__(self, A: NDArray, ev: NDArray, scale: float):
        from scipy.optimize import linear_sum_assignment   # 0.2 s to import: on first use
        rng = np.random.default_rng(PERTURB_SEED)
        self.ev = ev
        self.trials = []
        for _ in range(PERTURB_TRIALS):
            E = rng.standard_normal(A.shape)
            E *= PERTURB * np.finfo(float).eps * scale / np.linalg.norm(E, 2)
            evp = np.linalg.eigvals(A + E)
            rows, cols = linear_sum_assignment(np.abs(ev[:, None] - evp[None, :]))
            self.trials.append(evp[cols[np.argsort(rows)]])

    def joined(self, a: list[int], b: list[int]) -> bool:
        """
        Whether groups a and b are parts of one split multiple eigenvalue.

        the perturbation moves the difference of their means by SPLIT_SHIFT of itself (parts of a
        split Jordan block rotate and regroup; distinct eigenvalues move by much less than their
        distance).
        """
        d0 = np.mean(self.ev[a]) - np.mean(self.ev[b])
        return any(abs(np.mean(t[a]) - np.mean(t[b]) - d0) >= SPLIT_SHIFT * abs(d0)
                   for t in self.trials)

    def _mean_and_motion(self, members: list[int]) -> tuple[complex, float]:
        """Return a cluster's mean and the most the perturbations move it."""
        c = complex(np.mean(self.ev[members]))
        return c, max(abs(np.mean(t[members]) - c) for t in self.trials)

    def on_axis(self, members: list[int]) -> bool:
        """Whether the mean of a cluster is on the imaginary axis to what rounding moves it."""
        c, moved = self._mean_and_motion(members)
        return abs(c.real) <= AXIS_C * moved

    def on_real_axis(self, members: list[int]) -> bool:
        """Whether the mean of a cluster is on the real axis to what rounding moves it."""
        c, moved = self._mean_and_motion(members)
        return abs(c.imag) <= AXIS_C * moved


def _eigen_clusters(A: NDArray, ev: NDArray, scale: float) -> tuple[list[list[int]], _Perturbed]:
    """
    Group the eigenvalues ev of A (indices) into multiple eigenvalues split by rounding.

    Agglomerative: the closest two groups (distance of their means relative to the largest
    possible split, CLUSTER_C eps^(1/k) scale for k eigenvalues) merge when the perturbation
    test says they are parts of one; two groups it keeps apart are not tried again. The
    pairs are scanned as one array per round (the first closest pair in the order of the
    groups, as a loop over them would pick it).
    """
    eps = np.finfo(float).eps
    pert = _Perturbed(A, ev, scale)
    groups = [[i] for i in range(ev.size)]
    means = np.array(ev, dtype=complex)
    # apart[i, j]: groups i and j (as they are now) were tried and kept apart
    apart = np.zeros((ev.size, ev.size), dtype=bool)
    upper = np.triu(np.ones((ev.size, ev.size), dtype=bool), 1)
    # Candidates: groups closer than the largest split any Jordan block of A can show (size
    # ev.size), not only a block of the two groups' sizes: a block of size 3 splits into three
    # eigenvalues about eps^(1/3) ||A|| apart, and the first pair of them, tried against the
    # eps^(1/2) radius of two, sat on that radius (6.70e-4 against 6.697e-4 after cond(S) =
    # 1e4), so the rounding of one BLAS kernel or another decided the structure. The
    # perturbation test decides, with a margin of orders of magnitude (the means of a split
    # block move by 7 times their distance, those of distinct eigenvalues by 1e-3 of it).
    radius = CLUSTER_C * eps ** (1.0 / max(ev.size, 1)) * scale
    while len(groups) > 1:
        g = len(groups)
        ratio = np.abs(means[:, None] - means[None, :]) / radius
        ratio[~upper[:g, :g] | apart] = np.inf
        k = int(np.argmin(ratio))
        ia, ib = divmod(k, g)
        if not ratio[ia, ib] <= 1.0:
            break
        a, b = groups[ia], groups[ib]
        if pert.joined(a, b):
            a.extend(b)
            del groups[ib]
            means = np.delete(means, ib)
            apart = np.delete(np.delete(apart, ib, axis=0), ib, axis=1)
            means[ia] = np.mean(ev[a])
            apart[ia, :] = apart[:, ia] = False
        else:
            apart[ia, ib] = True
    return groups, pert


def _critical_groups(A: NDArray, ev: NDArray, scale: float) -> list[tuple[float, NDArray]]:
    """
    (w, members) per critical frequency w >= 0.

    the clusters on the imaginary axis, a cluster and its conjugate together, w = 0 for a cluster
    about the real axis.
    """
    groups, pert = _eigen_clusters(A, ev, scale)
    out: list[tuple[float, NDArray]] = []
    for g in groups:
        if not pert.on_axis(g):
            continue
        c = complex(np.mean(ev[g]))
        if pert.on_real_axis(g):
            out.append((0.0, ev[g]))
        elif c.imag > 0:
            out.append((c.imag, np.concatenate([ev[g], np.conj(ev[g])])))
    return sorted(out, key=lambda item: item[0])


def _ordered_schur(A: NDArray, pick) -> tuple[NDArray, int]:
    """Real Schur vectors of A with the eigenvalues selected by pick(re, im) first."""
    _, U, sdim = sla.schur(A, output='real', sort=pick)
    return U, int(sdim)


def _stable_subspace(A: NDArray, picks: list, ncrit: int) -> NDArray:
    """
    Orthonormal basis of the invariant subspace of A's eigenvalues off the imaginary axis.

    (not the orthogonal complement of the critical one: in a badly scaled basis the two are far
    from orthogonal, and the complement would couple them by entries of order ||A||). From the
    ordered Schur form A U = U T with the critical eigenvalues first: the columns U_1 R + U_2 with
    T_11 R - R T_22 = -T_12.
    """
    n = A.shape[0]
    if ncrit == 0:
        return np.eye(n)
    if ncrit == n:
        return np.zeros((n, 0))
    T, U, sdim = sla.schur(A, output='real', sort=lambda x, y: any(p(x, y) for p in picks))
    if sdim != ncrit:
        raise DesignError(
            'the frame of the imaginary-axis modes of A could not be built: the ordered Schur'
            f' form has {sdim} critical eigenvalues where the clusters have {ncrit}')
    R = sla.solve_sylvester(T[:sdim, :sdim], -T[sdim:, sdim:], -T[:sdim, sdim:])
    Q, _ = np.linalg.qr(U[:, :sdim] @ R + U[:, sdim:])
    return Q


def _range_basis(M: NDArray, threshold: float) -> NDArray:
    """Orthonormal basis of range(M), singular values <= threshold counting as zero."""
    U, s, _ = np.linalg.svd(M)
    return U[:, : int(np.sum(s > threshold))]


@dataclass(frozen=True)
class CriticalFrame:
    """
    Coordinates for small gamma: x = Z L^-1 w with L = diag(gamma^level).

    Z = [Z_c, Z_s]: for each critical frequency w (eigenvalues +-i w, w >= 0) an orthonormal
    basis of its generalized eigenspace E_w adapted to the flag range(q^j) of q = A (w = 0) or
    A^2 + w^2 I, a vector of range(q^j) outside range(q^(j+1)) at level j; the orthogonal
    complement of the critical subspace at level 0. In these coordinates A is block upper
    triangular in the levels (A maps range(q^j) into itself), so L A Z^-1... has entries
    gamma^(l_i - l_k) A_ik with l_i >= l_k: the Jordan chains of the imaginary-axis
    eigenvalues are graded the way P(gamma) is as gamma -> 0 (for an integrator chain
    exactly: P = gamma L P(1) L).
    """

    Zi: NDArray          # Z^-1
    Ahat: NDArray        # Z^-1 A Z, structural zeros exact
    Bhat: NDArray        # Z^-1 B
    levels: NDArray      # float levels l_i >= 0
    nilpotent: bool      # every eigenvalue 0 and no stable part: the limit gamma -> 0 exists

    @classmethod
    def build(cls, A: NDArray, B: NDArray, scale: float, graded: bool = True) -> 'CriticalFrame':
        """
        Return the frame of A.

        with graded=False every level is 0 (the fallback when the Jordan chains cannot be resolved
        in floating point, e.g. after a badly conditioned similarity: correct, but without the
        small-gamma accuracy of the grading).
        """
        n = A.shape[0]
        ev = np.linalg.eigvals(A)
        blocks, levels, zero_freq, picks = [], [], [], []
        for w, members in _critical_groups(A, ev, scale):
            others = np.array([z for z in ev if np.min(np.abs(members - z)) > 0.0])
            gap = (
                float(np.min(np.abs(others[:, None] - members[None, :])))
                if others.size
                else np.inf
            )
            # Schur reordering recomputes the eigenvalues: a member moves by rounding only.
            tol = 0.5 * gap if np.isfinite(gap) else 1.0 + scale

            def pick(x, y, members=members, tol=tol):
                z = np.asarray(x) + 1j * np.asarray(y)
                return np.min(np.abs(z[..., None] - members), axis=-1) < tol
            # An orthonormal basis of the invariant subspace E_w from the ordered real Schur
            # form (backward stable), not from null spaces of q^k (which square the condition).
            U, sdim = _ordered_schur(A, pick)
            if sdim == 0:
                continue
            picks.append(pick)
            Zw = U[:, :sdim]
            M = Zw.T @ A @ Zw
            if w != 0.0:
                w = float(np.mean(np.abs(np.linalg.eigvals(M).imag)))
            qM = M if w == 0.0 else M @ M + w * w * np.eye(sdim)
            # Rank decisions against the rounding q^j carries: q = M (w = 0) or M^2 + w^2 I
            # is formed from M, whose entries are off by about eps ||A||, so q by
            # eps (||A|| ||M|| + w^2) and q^j by j ||q||^(j-1) times that (first order).
            # Neither ||q|| (rounding noise itself for a diagonalizable cluster) nor ||M||^2
            # (far larger than q when a badly scaled basis makes M non-normal) would do.
            mn = float(np.linalg.norm(M, 2))
            eps = np.finfo(float).eps
            noise: float = RANK_NOISE * eps * (scale if w == 0.0 else scale * mn + w * w)
            qn = float(np.linalg.norm(qM, 2))

            def floor(j: int) -> float:
                return 0.5 if j == 0 else j * noise * qn ** (j - 1)
            power, depth = np.eye(sdim), 0
            while (
                depth < (sdim if graded else 1) and _range_basis(power, floor(depth)).shape[1] > 0
            ):
                power = qM @ power
                depth += 1
            dim = sdim
            V = np.zeros((dim, 0))
            lev: list[float] = []
            for j in range(depth - 1, -1, -1):
                R = _range_basis(np.linalg.matrix_power(qM, j), floor(j)) if j else np.eye(dim)
                R = R - V @ (V.T @ R)
                new = _range_basis(R, RANK_TOL)[:, : dim - V.shape[1]] if R.size else R
                V = np.hstack([V, new])
                lev += [float(j)] * new.shape[1]
            blocks.append(Zw @ V)
            levels += lev
            zero_freq += [w == 0.0 and graded] * dim
        Zc = np.hstack(blocks) if blocks else np.zeros((n, 0))
        Zs = _stable_subspace(A, picks, Zc.shape[1])
        Z = np.hstack([Zc, Zs])
        lv = np.array(levels + [0.0] * Zs.shape[1])
        Zi = np.linalg.inv(Z)
        Ahat = Zi @ A @ Z
        # Structural zeros, which the gamma-scaling would amplify: A leaves the critical
        # subspace, each E_w and the stable subspace invariant, maps range(q^j) into itself,
        # and for w = 0 maps range(A^j) into range(A^(j+1)).
        owner = np.concatenate([np.full(b.shape[1], k) for k, b in enumerate(blocks)]
                               + [np.full(Zs.shape[1], -1)]).astype(int)
        zf = np.array(zero_freq + [False] * Zs.shape[1])
        same = owner[:, None] == owner[None, :]
        crit_col = (owner >= 0)[None, :]
        below = lv[:, None] < lv[None, :]
        level_eq = (lv[:, None] == lv[None, :]) & zf[:, None] & zf[None, :]
        structural = ~same | (crit_col & (below | level_eq))
        noise = float(np.max(np.abs(Ahat[structural]))) if structural.any() else 0.0
        if noise > 1e-6 * scale and graded:
            return cls.build(A, B, scale, graded=False)
        if noise > 1e-6 * scale:
            raise DesignError(
                'the frame of the imaginary-axis modes of A could not be built (an invariant'
                f' subspace is off by {noise:.2g} relative to ||A|| = {scale:.3g}): A is too'
                ' close to a matrix with another Jordan structure')
        Ahat = np.where(structural, 0.0, Ahat)
        # A diagonal similarity keeps the structural zeros and the grading; balancing makes a
        # block that a badly scaled basis left non-normal (a rotation as [[0, -8], [0.5, 0]])
        # O(1) in every entry.
        _, (d, _) = sla.matrix_balance(Ahat, permute=False, separate=True)
        Ahat = Ahat * d[None, :] / d[:, None]
        Zi = Zi / d[:, None]
        nilpotent = bool(zf.all())
        return cls(Zi, Ahat, Zi @ B, lv, nilpotent)

    def scaled(self, gamma: float) -> tuple[NDArray, NDArray, NDArray]:
        """
        Return (A~, B~, D): the unit-gamma problem and D = gamma^level.

        (A~, B~) = (L A^ L^-1 / gamma, L B^).
        """
        D = np.power(gamma, self.levels)
        At = self.Ahat * np.power(gamma, self.levels[:, None] - self.levels[None, :] - 1.0)
        return At, D[:, None] * self.Bhat, D

    def limit(self) -> tuple[NDArray, NDArray]:
        """Return (A~, B~) at gamma -> 0 (only when `nilpotent`): the level-adjacent couplings."""
        E = self.levels[:, None] - self.levels[None, :]
        return np.where(E == 1.0, self.Ahat, 0.0), np.where(
            self.levels[:, None] == 0.0, self.Bhat, 0.0
        )


class NestedPLE:
    """
    P(gamma) of Theorem 1 for every gamma > 0, accurate at both ends of the range.

    Notes
    -----
    Both nested equations are covariant under x = S w (X_w = S^T X S) and homogeneous in
    time: X(gamma; A, B) = gamma X(1; A/gamma, B). So P is computed as gamma S^-T Pi S^-1,
    Pi the unit-gamma solution for (S^-1 A S / gamma, S^-1 B), in a frame S = S(gamma)
    chosen so that Pi stays O(1):

    * large gamma (gamma >= gamma_switch, where its scaled data become smaller than the
      critical frame's; about the frequency scale of (A, B)): the orthogonal
      controllability staircase A_h = Q^T A Q with w_k = gamma^(k-1) x_k on block k. The
      scaled pair tends to the block-shift of the paper's proof of Item 4, so the limit
      gamma -> infinity is evaluated exactly;
    * small gamma: the critical frame (CriticalFrame), which grades the Jordan chains of
      the imaginary-axis eigenvalues of A like P(gamma) is graded as gamma -> 0;
    * homogeneous pairs, whose staircase form has only block-subdiagonal entries (chains of
      integrators of any lengths, in any orthonormal basis): the staircase frame at every
      gamma, where the scaled pair does not depend on gamma at all. This is the exact law
      P(gamma) = gamma L P(1) L, L = diag(gamma^(k-1)); P(1) is solved once.

    P itself is the stabilizing solution of (A + g/2 I)^T P + P (A + g/2 I) - P B B^T P +
    2 g X = 0 (paper eq. ARE with Y = P + X): no subtraction of nearly equal matrices.
    dP/dgamma comes from the differentiated equations (proof of Item 6):
    (A + B B^T X - g/2)^T X' + X' (...) = X and A_c^T P' + P' A_c = -(P + 2 X) - 2 g X',
    A_c = A - B B^T P + g/2 I, solved in the same frame. Accuracy is measured in the
    congruence-invariant metric ||P^-1/2 (P_computed - P) P^-1/2||, which the frames keep
    near machine precision; in system coordinates entries of P smaller than eps ||P|| are
    lost to rounding whatever the method.

    """

    def __init__(self, system: LinearSystem):
        self.system = system
        self.n, self.m = system.n, system.m
        scale = system.scale()
        Q, Ah, Bh, blocks = system.staircase()
        if sum(blocks) != self.n:
            raise ValueError('NestedPLE needs a controllable pair; check the LinearSystem first')
        self.Q, self.blocks = Q, blocks
        self.s = np.concatenate([np.full(r, k, float) for k, r in enumerate(blocks)])
        self.E = self.s[:, None] - self.s[None, :]
        off = self.E <= 0.0
        # M maps system coordinates to the homogeneous frame: Q^T, or T^-1 Q^T when a block
        # upper triangular similarity T removes the staircase's diagonal and upper blocks.
        self._M = Q.T
        self.homogeneous = bool(np.max(np.abs(Ah[off]), initial=0.0) <= HOMOGENEOUS_TOL * scale)
        if self.homogeneous:
            Ah = np.where(off, 0.0, Ah)
        else:
            T = _homogenizing_similarity(Ah, blocks, scale)
            if T is not None:
                self.homogeneous = True
                Ti = np.linalg.inv(T)
                Ah = np.where(off, 0.0, Ti @ Ah @ T)
                self._M = Ti @ Q.T
        edges = np.cumsum([0] + blocks)
        sub = [np.linalg.norm(Ah[edges[k + 1]:edges[k + 2], edges[k]:edges[k + 1]], 2)
               for k in range(len(blocks) - 1)]
        # The frequency scale of (A, B); the problem is homogeneous, so any positive floor works.
        eig_scale = float(np.max(np.abs(system.eigenvalues))) if self.n else 0.0
        self.rho_ref = max(eig_scale, float(np.mean(sub)) if sub else 0.0) or 1.0
        # Unit weights: w_k = c_k x_k with c_0 = 1 / ||B_0||, c_(k+1) = c_k / ||N_k||, so the
        # large-gamma limit is the unit block shift with a unit input, whatever the basis. A
        # badly scaled plant's staircase has weights spread over decades, which the
        # gamma-scaling alone would carry into the unit problem (P~ as ill-conditioned as
        # the weights' products: 1e9 instead of 3e3 for a 6-state plant after cond(S) = 1e4).
        bn = float(np.linalg.norm(Bh, 2))
        if bn > 0.0 and all(w > 0.0 for w in sub):
            c = np.cumprod(np.array([1.0 / bn] + [1.0 / w for w in sub]))
            C = np.concatenate([np.full(r, c[k]) for k, r in enumerate(blocks)])
            Ah = C[:, None] * Ah / C[None, :]
            Bh = C[:, None] * Bh
            self._M = C[:, None] * self._M
            self._Ms = C[:, None] * Q.T
        else:
            self._Ms = Q.T
        self.Ah, self.Bh = Ah, Bh
        self._unit: tuple[NDArray, NDArray, NDArray, NDArray] | None = None
        self._unit_dd: DDUnit | None = None
        self._unit_stats: HStats | None = None
        self.critical: CriticalFrame | None = None
        # The unit problems in double-double (_solve_unit_dd) where double does not resolve
        # them (cond(P~) > EXTENDED_CONDITION); `rounding_condition` is the cond(P~) whose eps
        # multiple is the rounding of what the frames return (the noise floor of the tables).
        self.extended = False
        if self.homogeneous:
            # P_h(gamma)_ij = gamma^(1 + s_i + s_j) Pi_ij exactly, so dP/dgamma in the frame is
            # (1 + s_i + s_j) Pi_ij: no derivative equations to lose digits in.
            At = np.where(self.E == 1.0, Ah, 0.0)
            X, Pi = _refine_unit(At, Bh, *_solve_unit(At, Bh)[:2])
            grade = 1.0 + self.s[:, None] + self.s[None, :]
            self._unit = (X, Pi, grade * X, grade * Pi)
            ev = np.linalg.eigvalsh(Pi)
            self.unit_condition = float(ev[-1] / ev[0]) if ev[0] > 0 else math.inf
            if not self.unit_condition <= EXTENDED_CONDITION:
                self.extended = True
                Xe, Pe, _, _ = _solve_unit_dd(At, Bh, derivatives=False)
                self._unit_dd = (Xe, Pe, dd.mul(Xe, grade), dd.mul(Pe, grade))
                self._unit = _round_unit(self._unit_dd)  # type: ignore[assignment]
                self.unit_condition = _condition_dd(Pe)
        else:
            self.unit_condition = 1.0
            self.critical = CriticalFrame.build(system.A, system.B, scale)
        # cond(P~) of the unit problems where the frames are least well conditioned (at the
        # switch, set by _check_frames_agree; for a homogeneous pair its one unit solution):
        # what a double solve there loses, eps cond(P~), is the noise floor of every function
        # of gamma computed from the frames (the design's adaptive tables stop refining at it).
        self.gamma_switch = self._switch_point()
        self.frame_disagreement = 0.0
        self.rounding_condition = math.nan
        if not self.homogeneous:
            self._check_frames_agree()
        if not self.extended or math.isnan(self.rounding_condition):
            self.rounding_condition = self.unit_condition
        if self.extended and self.homogeneous:
            self.rounding_condition = max(1.0, self.unit_condition * EXTENDED_ROUNDING)
        # Tables other modules compute from this pair, by name, shared by the designs that
        # share it (ptstab_ros.core.framed.pi_table).
        self.shared_tables: dict[str, Any] = {}

    # --- the frames, read-only (for ptstab_ros.core.framed) ---------------------------------
    @property
    def homogeneous_map(self) -> NDArray:
        """Return M of the homogeneous frame, y = D(gamma) M x."""
        return self._M

    @property
    def staircase_map(self) -> NDArray:
        """Return M of the staircase frame, y = D(gamma) M x."""
        return self._Ms

    @property
    def critical_frame(self) -> CriticalFrame:
        """Return the critical frame, which every pair that is not homogeneous has."""
        return self._crit

    def unit_frame_solution(
            self, gamma: float) -> tuple[NDArray, NDArray, NDArray | None, NDArray]:
        """
        Return (X~, P~, D, M) at gamma: the unit solutions in the frame NestedPLE uses there.

        X = gamma G^T X~ G and P = gamma G^T P~ G with G = D(gamma) M (D is the diagonal as a
        vector, None at gamma = inf); M is the frame's map (homogeneous_map, staircase_map or
        the critical frame's Zi), the same object the frame holds.
        """
        X, Pi, _, _, _, D, M = self._frame(gamma, derivatives=False)
        return X, Pi, D, M

    @property
    def _crit(self) -> CriticalFrame:
        """Return the critical frame, which every pair that is not homogeneous has."""
        assert self.critical is not None
        return self.critical

    @property
    def _unit_solution(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Return X, P, dX/dgamma, dP/dgamma at gamma = 1 of a homogeneous pair."""
        assert self._unit is not None
        return self._unit

    def _frame_size(self, gamma: float) -> tuple[float, float]:
        """
        Return ||A~|| + ||B~|| of the staircase and the critical frame at gamma.

        the frame with the smaller scaled data is the better conditioned one (both tend to O(1) at
        their end).
        """
        with np.errstate(over='ignore'):
            stair = np.linalg.norm(self._staircase_scaled(gamma, gamma)) + np.linalg.norm(self.Bh)
            At, Bt, _ = self._crit.scaled(gamma)
            crit = np.linalg.norm(At) + np.linalg.norm(Bt)
        return float(stair), float(crit)

    def _unit_pair(self, gamma: float, frame: str) -> tuple[NDArray, NDArray]:
        """Return (A~, B~) of the unit problem at gamma in the staircase or the critical frame."""
        if frame == 'staircase':
            return self._staircase_scaled(gamma, gamma), self.Bh
        return self._crit.scaled(gamma)[:2]

    def _unit_condition(self, gamma: float, frame: str) -> float:
        """
        cond(P~) of the unit problem at gamma in the staircase or the critical frame.

        (inf when it cannot be solved there).
        """
        At, Bt = self._unit_pair(gamma, frame)
        if not (np.all(np.isfinite(At)) and np.all(np.isfinite(Bt))):
            return math.inf
        try:
            with np.errstate(over='ignore', invalid='ignore'):
                ev = np.linalg.eigvalsh(_solve_unit(At, Bt, derivatives=False)[1])
        except (np.linalg.LinAlgError, ValueError):
            return math.inf
        return float(ev[-1] / ev[0]) if ev[0] > 0 else math.inf

    def _equilibrated_condition(self, gamma: float, frame: str) -> float:
        """cond(S^-1 P~ S^-1), S^2 = diag(P~), of the double-double unit solution (inf if none)."""
        At, Bt = self._unit_pair(gamma, frame)
        if not (np.all(np.isfinite(At)) and np.all(np.isfinite(Bt))):
            return math.inf
        try:
            with np.errstate(all='ignore'):
                return _condition_dd(_solve_unit_dd(At, Bt, derivatives=False)[1],
                                     equilibrated=True)
        except (np.linalg.LinAlgError, ValueError):
            return math.inf

    def _switch_point(self) -> float:
        """
        Where the staircase frame takes over from the critical one.

        For a nilpotent A (every entry of the critical frame's scaled A~ grows with gamma, every
        entry of the staircase's falls) the gamma where the staircase's scaled data become the
        smaller; otherwise the gamma where the staircase's unit solution becomes the better
        conditioned one (the critical frame's rotation and stable blocks scale like 1/gamma
        whatever the size, so sizes do not decide). Bisection in ln gamma over
        SWITCH_DECADES decades either side of the frequency scale rho_ref.
        """
        if self.homogeneous:
            return 0.0
        if self.extended:
            # In double-double the accuracy of a frame is set by its P~ after diagonal
            # equilibration (the scaled corrections, _ScaledSchur): the staircase frame's
            # graded P~ has a small one far below the frequency scale, the critical frame's
            # grows with gamma.
            def staircase_better(g):
                return (self._equilibrated_condition(g, 'staircase')
                        <= self._equilibrated_condition(g, 'critical'))
            width, steps = SWITCH_DECADES * math.log(10.0), SWITCH_BISECTIONS
        elif self._crit.nilpotent:
            def staircase_better(g):
                stair, crit = self._frame_size(g)
                return stair <= crit
            width, steps = 40.0, 60
        else:
            def staircase_better(g):
                return self._unit_condition(g, 'staircase') <= self._unit_condition(g, 'critical')
            width, steps = SWITCH_DECADES * math.log(10.0), SWITCH_BISECTIONS
        lo, hi = math.log(self.rho_ref) - width, math.log(self.rho_ref) + width
        for _ in range(steps):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if staircase_better(math.exp(mid)) else (mid, hi)
        return math.exp(hi)

    def _check_frames_agree(self) -> None:
        """
        Both frames hold at gamma_switch: their delta must agree to FRAME_AGREEMENT.

        They do not when the critical frame's Jordan structure (decided in floating point) is not
        that of A; the design then stops instead of being silently wrong.
        """
        g = self.gamma_switch
        deltas, conds = [], []
        for frame in ('critical', 'staircase'):
            try:
                if self.extended:
                    _, Pe, _, dPe = _solve_unit_dd(*self._unit_pair(g, frame))
                    deltas.append(self._stats_dd(Pe, dPe).delta)
                    conds.append(_condition_dd(Pe, equilibrated=True))
                    continue
                _, PiP, _, dP = _solve_unit(*self._unit_pair(g, frame))
                deltas.append(self._stats(PiP, dP).delta)
                ev = np.linalg.eigvalsh(PiP)
            except (np.linalg.LinAlgError, ValueError, DesignError):
                if self.extended:
                    return   # a frame that cannot be solved here fails where it is used, by name
                deltas.append(math.nan)
                ev = np.array([-1.0])
            conds.append(float(ev[-1] / ev[0]) if ev[0] > 0 else math.inf)
        a, b = deltas
        disagreement = abs(a - b) / max(abs(a), abs(b))
        tol = min(FRAME_AGREEMENT_MAX,
                  max(FRAME_AGREEMENT, FRAME_NOISE * np.finfo(float).eps * max(conds)))
        if not self.extended and (
                not max(conds + [self._limit_condition()]) <= EXTENDED_CONDITION
                or (not disagreement <= tol and not max(conds) <= EXTENDED_RETRY_CONDITION)):
            # Double keeps too few digits of P~ at the switch or in the limit gamma -> inf
            # (where P~ tends to the block shift's, e.g. 6.2e16 for a single-input 20-state
            # plant), or the frames disagree where P~ is ill conditioned: every unit problem
            # is solved in double-double from here on.
            self.extended = True
            self.gamma_switch = self._switch_point()
            self._check_frames_agree()
            return
        self.unit_condition = max(conds)
        self.frame_disagreement = disagreement
        if self.extended:
            # cond(P~) after equilibration (the staircase frame's graded P~ has a raw one of
            # 1e40 and more at the switch, which says nothing about its accuracy). The
            # rounding of the frames: the critical frame's corrections are counted as double
            # solves (about eps cond(P~)), the staircase frame's as double-double ones.
            self.rounding_condition = max(1.0, conds[0], conds[1] * EXTENDED_ROUNDING)
            tol = FRAME_AGREEMENT
            if not min(conds) <= EXTENDED_COND_LIMIT:
                dist = self.system.uncontrollability_distance()
                raise DesignError(
                    f'the nested PLEs cannot be solved in double-double precision for this'
                    f' pair: cond(P~) (equilibrated) = {min(conds):.2g} in the better of the'
                    f' two frames at gamma = {g:.6g}, expected at most'
                    f' {EXTENDED_COND_LIMIT:g}, although (A, B) is not close to'
                    f' uncontrollable (distance to uncontrollability {dist:.2g} relative to'
                    ' ||A|| + ||B||); more inputs or a model with fewer states per input may'
                    ' help')
            if not self.frame_disagreement <= tol:
                raise DesignError(
                    f'the small- and the large-gamma frame disagree at gamma = {g:.6g} (delta'
                    f' = {a:.10g} vs {b:.10g}, relative {self.frame_disagreement:.2g} >'
                    f' {tol:.2g}, both frames in double-double, cond(P~) (equilibrated) ='
                    f' {max(conds):.2g}): the Jordan structure of the imaginary-axis'
                    ' eigenvalues of A could not be resolved in floating point; a better'
                    ' scaled state basis may help')
            return
        if not self.frame_disagreement <= tol and min(conds) > COND_LIMIT:
            dist = self.system.uncontrollability_distance()
            raise DesignError(
                f'the nested PLEs cannot be solved in double precision for this pair:'
                f' cond(P~) = {min(conds):.2g} in the better of the two frames at gamma ='
                f' {g:.6g} (limit {COND_LIMIT:g}), although (A, B) is not close to'
                f' uncontrollable (distance to uncontrollability {dist:.2g} relative to'
                ' ||A|| + ||B||); typical of long input chains (n/m large): more inputs'
                ' or a model with fewer states per input may help')
        if not self.frame_disagreement <= tol:
            raise DesignError(
                f'the small- and the large-gamma frame disagree at gamma = {g:.6g} (delta ='
                f' {a:.10g} vs {b:.10g}, relative {self.frame_disagreement:.2g} > {tol:.2g},'
                f' cond(P~) = {max(conds):.2g}): the Jordan structure of the imaginary-axis'
                ' eigenvalues of A could not be resolved in floating point; a better scaled'
                ' state basis may help')

    def _limit_condition(self) -> float:
        """Return cond(P~) (double solve) of the staircase frame's limit gamma -> inf."""
        try:
            with np.errstate(all='ignore'):
                ev = np.linalg.eigvalsh(_solve_unit(self._staircase_scaled(np.inf, np.inf),
                                                    self.Bh, derivatives=False)[1])
        except (np.linalg.LinAlgError, ValueError):
            return math.inf
        return float(ev[-1] / ev[0]) if ev[0] > 0 else math.inf

    # --- frames -----------------------------------------------------------------------------
    def _staircase_scaled(self, gamma: float, rho: float) -> NDArray:
        """
        Return A~ = (1/g) D A_h D^-1 with D = diag(rho^s).

        gamma = inf gives the limit block shift.
        """
        if np.isinf(gamma):
            return np.where(self.E == 1.0, self.Ah, 0.0)
        if rho == gamma:
            with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
                factor = np.where(self.E <= 1.0, np.power(gamma, self.E - 1.0), 0.0)
            return self.Ah * factor
        return self.Ah * np.power(rho, self.E) / gamma

    def _frame(self, gamma: float, derivatives: bool = True):
        """
        (X~, P~, X~', P~', Bw, D, M).

        P = gamma M^T (D D^T * P~) M, dP = M^T (D D^T * P~') M, Bw = D * (M B) the input matrix in
        the frame (for the gain). In double-double mode (`extended`) the rounded solution.
        """
        if self.extended:
            sol, Bw, D, M = self._frame_dd(gamma, derivatives)
            return (*_round_unit(sol), Bw, D, M)
        if self.homogeneous:
            D = np.power(gamma, self.s) if np.isfinite(gamma) else None
            return (*self._unit_solution, self.Bh, D, self._M)
        if gamma >= self.gamma_switch:
            D = np.power(gamma, self.s) if np.isfinite(gamma) else None
            return (*_solve_unit(self._staircase_scaled(gamma, gamma), self.Bh,
                                 derivatives=derivatives), self.Bh, D, self._Ms)
        At, Bt, D = self._crit.scaled(gamma)
        return (*_solve_unit(At, Bt, derivatives=derivatives), Bt, D, self._crit.Zi)

    def _frame_dd(self, gamma: float, derivatives: bool = True):
        """Return ((X~, P~, X~', P~') in double-double, Bw, D, M): _frame in `extended` mode."""
        D = np.power(gamma, self.s) if np.isfinite(gamma) else None
        if self.homogeneous:
            assert self._unit_dd is not None
            return self._unit_dd, self.Bh, D, self._M
        if gamma >= self.gamma_switch:
            return (_solve_unit_dd(self._staircase_scaled(gamma, gamma), self.Bh,
                                   derivatives=derivatives), self.Bh, D, self._Ms)
        At, Bt, D = self._crit.scaled(gamma)
        return _solve_unit_dd(At, Bt, derivatives=derivatives), Bt, D, self._crit.Zi

    def _gain_in_frame(self, gamma: float) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """(P~, Bw^T P~, Bw, D M) at gamma, Bw^T P~ formed in double-double when `extended`."""
        if self.extended:
            sol, Bw, D, M = self._frame_dd(gamma, derivatives=False)
            PiP = dd.to_double(sol[1])
            row = dd.to_double(dd.matmul(dd.dd(Bw.T), sol[1]))
        else:
            _, PiP, _, _, Bw, D, M = self._frame(gamma, derivatives=False)
            row = Bw.T @ PiP
        return PiP, row, Bw, D[:, None] * M

    def _check_gamma(self, gamma) -> float:
        gamma = float(gamma)
        if not gamma > 0 or not np.isfinite(gamma):
            raise ValueError(f'gamma must be a finite number > 0, got {gamma}')
        return gamma

    @staticmethod
    def _back(M: NDArray, D: NDArray, W: NDArray) -> NDArray:
        DM = D[:, None] * M
        return _sym(DM.T @ W @ DM)

    # --- evaluation -------------------------------------------------------------------------
    def solve(self, gamma: float) -> PLESolution:
        """X, Y, P, dX/dgamma, dP/dgamma in system coordinates (any gamma > 0)."""
        gamma = self._check_gamma(gamma)
        PiX, PiP, dX, dP, _, D, M = self._frame(gamma)
        X = gamma * self._back(M, D, PiX)
        P = gamma * self._back(M, D, PiP)
        return PLESolution(gamma, X, _sym(X + P), P, self._back(M, D, dX), self._back(M, D, dP))

    def P(self, gamma: float) -> NDArray:
        """Return P at gamma in system coordinates."""
        gamma = self._check_gamma(gamma)
        _, PiP, _, _, _, D, M = self._frame(gamma, derivatives=False)
        return gamma * self._back(M, D, PiP)

    def P_and_dP(self, gamma: float) -> tuple[NDArray, NDArray]:
        gamma = self._check_gamma(gamma)
        _, PiP, _, dP, _, D, M = self._frame(gamma)
        return gamma * self._back(M, D, PiP), self._back(M, D, dP)

    def gain(self, gamma: float) -> NDArray:
        """
        B^T P(gamma), the m x n gain of the control law (before the factor 1/2 + eta).

        Formed in the frame, B^T P = gamma Bw^T P~ (D * M), so it keeps the relative accuracy
        of P~ instead of that of the system-coordinate P.
        """
        gamma = self._check_gamma(gamma)
        _, row, _, DM = self._gain_in_frame(gamma)
        return gamma * row @ DM

    def gain_table_row(self, gamma: float) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """
        (P, B^T P, |P| bound, |B^T P| bound) for the run table.

        The bounds (|DM|^T |P~| |DM| gamma and the like) are what rounding in the way back
        from the frame can reach in each entry: a graded P in its own coordinates (a chain,
        the paper's example) keeps every entry to full relative accuracy, a rotated one only
        to eps ||P||, and the table is built to that accuracy, not beyond.
        """
        gamma = self._check_gamma(gamma)
        PiP, row, Bw, DM = self._gain_in_frame(gamma)
        P = gamma * _sym(DM.T @ PiP @ DM)
        Pb = gamma * (np.abs(DM).T @ np.abs(PiP) @ np.abs(DM))
        K = gamma * row @ DM
        Kb = gamma * (np.abs(Bw).T @ np.abs(PiP)) @ np.abs(DM)
        return P, K, Pb, Kb

    def h_stats_at(self, gamma: float) -> HStats:
        """
        delta, tr H, tr H^2 at gamma in [0, inf], both limits included.

        Similarity invariant, so computed in the frame: H is similar to 2 n P~' P~^-1, which
        stays O(1) for every gamma. gamma = inf is the exact limit (block shift); gamma = 0
        is exact for a nilpotent A (its critical-frame limit), otherwise extrapolated from
        gamma = ZERO_LIMIT_POINTS * rho_ref.
        """
        gamma = float(gamma)
        if self.extended:
            return self._h_stats_dd(gamma)
        if self.homogeneous:
            _, PiP, _, dP = self._unit_solution
        elif np.isinf(gamma):
            _, PiP, _, dP = _solve_unit(self._staircase_scaled(np.inf, np.inf), self.Bh)
        elif gamma == 0.0:
            if self._crit.nilpotent:
                _, PiP, _, dP = _solve_unit(*self._crit.limit())
            else:
                return self._extrapolated_zero_limit()
        else:
            frame = self._frame(gamma)
            PiP, dP = frame[1], frame[3]
        return self._stats(PiP, dP)

    def _h_stats_dd(self, gamma: float) -> HStats:
        """h_stats_at in `extended` mode: the unit solutions and H in double-double."""
        if self.homogeneous:
            if self._unit_stats is None:
                assert self._unit_dd is not None
                self._unit_stats = self._stats_dd(self._unit_dd[1], self._unit_dd[3])
            return self._unit_stats
        if np.isinf(gamma):
            sol = _solve_unit_dd(self._staircase_scaled(np.inf, np.inf), self.Bh)
        elif gamma == 0.0:
            if not self._crit.nilpotent:
                return self._extrapolated_zero_limit()
            sol = _solve_unit_dd(*self._crit.limit())
        else:
            sol = self._frame_dd(gamma)[0]
        assert sol[1] is not None and sol[3] is not None
        return self._stats_dd(sol[1], sol[3])

    def _stats_dd(self, PiP: dd.DD, dP: dd.DD | None) -> HStats:
        assert dP is not None
        try:
            H, G = _h_matrix_dd(PiP, dP)
            ev = sla.eigh(2.0 * self.n * H, G, eigvals_only=True)
        except np.linalg.LinAlgError as exc:
            dist = self.system.uncontrollability_distance()
            raise DesignError(
                'P(gamma) is numerically singular in its scaled frame even in double-double'
                f' precision; distance to uncontrollability {dist:.2g} relative to'
                f' ||A|| + ||B|| (threshold {UNCONTROLLABLE_DISTANCE:g})') from exc
        return HStats(float(ev[-1]), float(ev.sum()), float(np.sum(ev ** 2)))

    def _stats(self, PiP: NDArray, dP: NDArray) -> HStats:
        try:
            C = np.linalg.cholesky(PiP)
        except np.linalg.LinAlgError as exc:
            dist = self.system.uncontrollability_distance()
            why = ('the pair (A, B) is numerically uncontrollable' if
                   dist < UNCONTROLLABLE_DISTANCE else
                   'not because (A, B) is close to uncontrollable: P~ is too ill conditioned'
                   ' for double precision there')
            raise DesignError(
                'P(gamma) is numerically singular in its scaled frame; distance to'
                f' uncontrollability {dist:.2g} relative to ||A|| + ||B|| (threshold'
                f' {UNCONTROLLABLE_DISTANCE:g}): {why}') from exc
        Ci = sla.solve_triangular(C, np.eye(self.n), lower=True)
        ev = np.linalg.eigvalsh(_sym(2.0 * self.n * (Ci @ dP @ Ci.T)))
        return HStats(float(ev[-1]), float(ev.sum()), float(np.sum(ev ** 2)))

    def _extrapolated_zero_limit(self) -> HStats:
        g = np.array(ZERO_LIMIT_POINTS) * self.rho_ref
        rows = np.array([[h.delta, h.trace, h.trace_sq] for h in map(self.h_stats_at, g)])
        # Quadratic through the three points, evaluated at 0 (Lagrange weights).
        w = np.array(
            [np.prod([g[j] / (g[j] - g[i]) for j in range(3) if j != i]) for i in range(3)]
        )
        d, t, t2 = w @ rows
        return HStats(float(d), float(t), float(t2))

    def h_stats(self, u: float) -> HStats:
        """h_stats_at(1/u); u = 0 is the limit gamma -> infinity."""
        u = float(u)
        return self.h_stats_at(np.inf if u == 0.0 else 1.0 / u)

    # --- Zhou 2020's single PLE ---------------------------------------------------------------
    def single_ple(self, gamma: float) -> tuple[NDArray, float]:
        """
        Solve Zhou 2020's single PLE A^T P0 + P0 A - P0 B B^T P0 = -g P0 (paper eq. PLE).

        In the staircase frame: P0 = W^-1 with (A + g/2) W + W (A + g/2)^T = B B^T, and
        delta_0(g) = lambda_max(g dP0/dg P0^-1), which is lambda_max(W^-1 W2) with
        (A~ + I/2) W2 + W2 (A~ + I/2)^T = W. Needs Assumption 2 (A + g/2 anti-stable).
        """
        gamma = float(gamma)
        rho = max(gamma, self.rho_ref)
        At = self._staircase_scaled(gamma, rho)
        D = np.power(rho, self.s)
        F = At + 0.5 * np.eye(self.n)
        W = _sym(sla.solve_continuous_lyapunov(F, self.Bh @ self.Bh.T))
        W2 = _sym(sla.solve_continuous_lyapunov(F, W))
        P0 = self._back(self._Ms, D, gamma * _sym(np.linalg.inv(W)))
        return P0, float(sla.eigh(W2, W, eigvals_only=True)[-1])
