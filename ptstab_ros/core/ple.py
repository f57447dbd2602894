"""Nested parametric Lyapunov equations (paper eqs. ple0/ple1): X, Y, P = Y - X and dP/dgamma."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from .system import LinearSystem

__all__ = ["PLESolution", "HStats", "NestedPLE", "naive_P", "delta_bar"]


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
        """The eigenvalue bound of Theorem 1 item 6 (delta-bar_c)."""
        return float(delta_bar(self.trace, self.trace_sq, n))


def delta_bar(trace, trace_sq, n: int):
    """delta-bar_c = tr H/n + sqrt((n-1)/n (tr H^2 - (tr H)^2/n)) (Theorem 1 item 6),
    elementwise on arrays of traces."""
    spread = np.maximum(0.0, trace_sq - trace ** 2 / n)
    return trace / n + np.sqrt((n - 1) / n * spread)


def _sym(M: NDArray) -> NDArray:
    return 0.5 * (M + M.T)


def naive_P(A: NDArray, B: NDArray, gamma: float) -> tuple[NDArray, NDArray]:
    """P(gamma) the plain way: two Lyapunov solves (eqs. lyap0, lyap00), inverses, Y - X.

    The baseline of the benchmarks and of the accuracy comparison; returns (P, B^T P).
    """
    n = A.shape[0]
    I = np.eye(n)
    BB = B @ B.T
    X = np.linalg.inv(sla.solve_continuous_lyapunov(A - 0.5 * gamma * I, -BB))
    Y = np.linalg.inv(sla.solve_continuous_lyapunov(A + BB @ X + 0.5 * gamma * I, BB))
    P = _sym(Y - X)
    return P, B.T @ P


class NestedPLE:
    """P(gamma) of Theorem 1 for every gamma > 0, accurate at both ends of the range.

    Notes
    -----
    Two facts make this accurate where two plain Lyapunov solves and Y - X are not:

    * P is the stabilizing solution of (A + g/2 I)^T P + P (A + g/2 I) - P B B^T P + 2 g X = 0
      (paper eq. ARE with Y = P + X): no subtraction of nearly equal matrices.
    * Both equations are covariant under x = S w and homogeneous under time scaling:
      X(g; A, B) = g X(1; A/g, B). In the orthogonal controllability staircase form
      (A_h = Q^T A Q) the state scaling w_k = rho^(k-1) x_k of block k with rho = max(g, rho_ref)
      turns them into equations with O(1) coefficients for all large g (the limit is the
      block-shift matrix of the paper's proof of Item 4), so the scaled solutions Pi are
      computed to full relative accuracy and P_h = g D Pi D with D = diag(rho^(k-1)).

    For small g the solutions are graded by the Jordan structure of the imaginary-axis
    eigenvalues in a way no fixed coordinates capture. There P is evaluated from its Taylor
    series at g = 0: P is rational in g and P(0) = 0 (Theorem 1 item 5), so it is analytic at 0
    with zero constant term. The coefficients come from the analytic continuation of the nested
    equations to a circle |g| = r (well conditioned there) by FFT; the radius is validated
    against the direct solve before it is used.

    dP/dgamma comes from the differentiated equations (proof of Item 6):
    (A + B B^T X - g/2)^T X' + X' (...) = X and A_c^T P' + P' A_c = -(P + 2 X) - 2 g X',
    A_c = A - B B^T P + g/2 I, solved in the same scaled frame.
    """

    TAYLOR_POINTS = 64
    TAYLOR_TOL = 1e-10

    def __init__(self, system: LinearSystem):
        self.system = system
        self.n, self.m = system.n, system.m
        Q, Ah, Bh, blocks = system.staircase()
        if sum(blocks) != self.n:
            raise ValueError("NestedPLE needs a controllable pair; check the LinearSystem first")
        self.Q, self.Ah, self.Bh, self.blocks = Q, Ah, Bh, blocks
        self.s = np.concatenate([np.full(r, k, float) for k, r in enumerate(blocks)])
        self.E = self.s[:, None] - self.s[None, :]
        self._nonzero_pattern = (self.E <= 1.0)
        eig_scale = float(np.max(np.abs(system.eigenvalues))) if self.n else 0.0
        edges = np.cumsum([0] + blocks)
        sub = [np.linalg.norm(Ah[edges[k + 1]:edges[k + 2], edges[k]:edges[k + 1]], 2)
               for k in range(len(blocks) - 1)]
        # The frequency scale of (A, B); the problem is homogeneous, so any positive floor works.
        self.rho_ref = max(eig_scale, float(np.mean(sub)) if sub else 0.0) or 1.0
        self.taylor_radius: float | None = None
        self._taylor: NDArray | None = None
        self._build_taylor()

    # --- scaled frame ---------------------------------------------------------------------
    def _scaled_A(self, u: float, rho_is_gamma: bool, rho: float) -> NDArray:
        """A~ = (1/g) D A_h D^-1 with D = diag(rho^s); u = 1/g (u = 0 is the limit g -> inf)."""
        if rho_is_gamma:
            with np.errstate(divide="ignore", invalid="ignore"):
                factor = np.where(self._nonzero_pattern, np.power(u, 1.0 - self.E), 0.0)
            return self.Ah * factor
        return self.Ah * np.power(rho, self.E) * u

    def _solve_scaled(self, At: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Pi_X, Pi_P, X'_w, P'_w of the nested PLEs at gamma = 1 for (A~, B_h)."""
        n, Bh = self.n, self.Bh
        I = np.eye(n)
        BB = Bh @ Bh.T
        W = sla.solve_continuous_lyapunov(At - 0.5 * I, -BB)
        PiX = _sym(np.linalg.inv(_sym(W)))
        PiP = _sym(sla.solve_continuous_are(At + 0.5 * I, Bh, 2.0 * PiX, np.eye(self.m)))
        F = At + BB @ PiX - 0.5 * I
        dX = _sym(sla.solve_continuous_lyapunov(F.T, PiX))
        Ac = At - BB @ PiP + 0.5 * I
        dP = _sym(sla.solve_continuous_lyapunov(Ac.T, -(PiP + 2.0 * PiX) - 2.0 * dX))
        return PiX, PiP, dX, dP

    def _scaled_frame(self, gamma: float) -> tuple[NDArray, NDArray]:
        """A~ at gamma and the diagonal D that maps scaled solutions back."""
        if gamma >= self.rho_ref:
            return self._scaled_A(1.0 / gamma, True, gamma), np.power(gamma, self.s)
        return self._scaled_A(1.0 / gamma, False, self.rho_ref), np.power(self.rho_ref, self.s)

    def _frame(self, gamma: float) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
        """Scaled solutions at gamma and the diagonal D that maps them back."""
        At, D = self._scaled_frame(gamma)
        return (*self._solve_scaled(At), D)

    def single_ple(self, gamma: float) -> tuple[NDArray, float]:
        """Zhou 2020's single PLE A^T P0 + P0 A - P0 B B^T P0 = -g P0 (paper eq. PLE) in the
        same scaled frame: P0 = W^-1 with (A + g/2) W + W (A + g/2)^T = B B^T, and
        delta_0(g) = lambda_max(g dP0/dg P0^-1), which is lambda_max(W^-1 W2) with
        (A~ + I/2) W2 + W2 (A~ + I/2)^T = W. Needs Assumption 2 (A + g/2 anti-stable)."""
        At, D = self._scaled_frame(float(gamma))
        F = At + 0.5 * np.eye(self.n)
        W = _sym(sla.solve_continuous_lyapunov(F, self.Bh @ self.Bh.T))
        W2 = _sym(sla.solve_continuous_lyapunov(F, W))
        P0 = self._to_system(gamma * np.outer(D, D) * _sym(np.linalg.inv(W)))
        return P0, float(sla.eigh(W2, W, eigvals_only=True)[-1])

    def _to_system(self, M_h: NDArray) -> NDArray:
        return _sym(self.Q @ M_h @ self.Q.T)

    # --- direct solve ---------------------------------------------------------------------
    def solve(self, gamma: float) -> PLESolution:
        """X, Y, P, dX/dgamma, dP/dgamma by the scaled direct solve (any gamma > 0)."""
        gamma = float(gamma)
        if not gamma > 0 or not np.isfinite(gamma):
            raise ValueError(f"gamma must be a finite number > 0, got {gamma}")
        PiX, PiP, dX, dP, D = self._frame(gamma)
        DD = np.outer(D, D)
        X = self._to_system(gamma * DD * PiX)
        P = self._to_system(gamma * DD * PiP)
        return PLESolution(gamma, X, _sym(X + P), P,
                           self._to_system(DD * dX), self._to_system(DD * dP))

    # --- Taylor series at gamma = 0 -------------------------------------------------------
    def _P_complex(self, g: complex, D: NDArray) -> NDArray:
        """Analytic continuation of P_w(g) (frame D fixed) through the nested equations."""
        n = self.n
        I = np.eye(n)
        Aw = self.Ah * np.outer(D, 1.0 / D)
        Bw = self.Bh
        BB = Bw @ Bw.T
        F = Aw - 0.5 * g * I
        X = np.linalg.inv(sla.solve_sylvester(F, F.T, -BB))
        FY = Aw + BB @ X + 0.5 * g * I
        Y = np.linalg.inv(sla.solve_sylvester(FY, FY.T, BB))
        return Y - X

    def _taylor_coefficients(self, r: float, D: NDArray) -> NDArray:
        N = self.TAYLOR_POINTS
        k = np.arange(N // 2 + 1)
        half = np.array([self._P_complex(r * np.exp(2j * np.pi * j / N), D) for j in k])
        # P(conj g) = conj P(g): the other half of the circle for free.
        full = np.concatenate([half, np.conj(half[1:N // 2][::-1])])
        C = np.real(np.fft.fft(full, axis=0)) / N / np.power(r, np.arange(N))[:, None, None]
        C[0] = 0.0  # P(0) = 0 exactly (Theorem 1 item 5)
        return C

    def _build_taylor(self) -> None:
        D = np.power(self.rho_ref, self.s)
        r = self.rho_ref
        for _ in range(8):
            try:
                C = self._taylor_coefficients(r, D)
            except (np.linalg.LinAlgError, ValueError):
                r *= 0.5
                continue
            ok = True
            for g in (0.5 * r, 0.25 * r):
                direct = self.solve(g).P
                approx = self._to_system(np.outer(D, D) * self._horner(C, g))
                err = np.linalg.norm(approx - direct) / np.linalg.norm(direct)
                if not np.isfinite(err) or err > self.TAYLOR_TOL:
                    ok = False
            if ok:
                self.taylor_radius = r
                self._taylor = C
                self._taylor_D = D
                return
            r *= 0.5

    @staticmethod
    def _horner(C: NDArray, g: float) -> NDArray:
        out = np.zeros_like(C[0])
        for c in C[::-1]:
            out = out * g + c
        return out

    @staticmethod
    def _horner_derivative(C: NDArray, g: float) -> NDArray:
        out = np.zeros_like(C[0])
        for k in range(len(C) - 1, 0, -1):
            out = out * g + k * C[k]
        return out

    def taylor_limit(self) -> float:
        """Below this gamma, P and dP/dgamma come from the Taylor series."""
        return 0.25 * self.taylor_radius if self.taylor_radius else 0.0

    def _P_dP_h(self, gamma: float) -> tuple[NDArray, NDArray, NDArray]:
        """(P_w/gamma, dP_w, D) in the staircase frame: the accurate evaluation path."""
        if gamma < self.taylor_limit():
            D = self._taylor_D
            return (self._horner(self._taylor, gamma) / gamma,
                    self._horner_derivative(self._taylor, gamma), D)
        _, PiP, _, dP, D = self._frame(gamma)
        return PiP, dP, D

    # --- public evaluation ----------------------------------------------------------------
    def P(self, gamma: float) -> NDArray:
        """P(gamma), accurate to about 1e-12 relative for gamma in [1e-6, 1e6] (scaled units)."""
        PiP, _, D = self._P_dP_h(float(gamma))
        return self._to_system(gamma * np.outer(D, D) * PiP)

    def P_and_dP(self, gamma: float) -> tuple[NDArray, NDArray]:
        PiP, dP, D = self._P_dP_h(float(gamma))
        DD = np.outer(D, D)
        return self._to_system(gamma * DD * PiP), self._to_system(DD * dP)

    def gain(self, gamma: float) -> NDArray:
        """B^T P(gamma), the m x n gain of the control law (before the factor 1/2 + eta)."""
        return self.system.B.T @ self.P(gamma)

    def h_stats(self, u: float) -> HStats:
        """delta, tr H, tr H^2 at gamma = 1/u; u = 0 is the limit gamma -> infinity.

        Similarity invariant, so computed in the scaled frame: 2 n g P' P^-1 is similar to
        2 n P'_w Pi_P^-1, which stays O(1) for every gamma including the limit.
        """
        u = float(u)
        if u == 0.0:
            _, PiP, _, dP = self._solve_scaled(self._scaled_A(0.0, True, np.inf))
        else:
            PiP, dP, _ = self._P_dP_h(1.0 / u)
        C = np.linalg.cholesky(PiP)
        Ci = sla.solve_triangular(C, np.eye(self.n), lower=True)
        H = _sym(2.0 * self.n * (Ci @ dP @ Ci.T))
        ev = np.linalg.eigvalsh(H)
        return HStats(float(ev[-1]), float(ev.sum()), float(np.sum(ev ** 2)))
