# SPDX-License-Identifier: Apache-2.0
"""
Numbered statements of the paper that no other test holds the code against (docs/equations.md).

Each test names the printed number. References: closed forms (Lemma 1's eq. (4)), the paper's
explicit polynomial P(gamma) of Section 4 (test/paper_reference.py) and the identities the
paper proves, evaluated on the solver's own X, Y and P.
"""
import math

import numpy as np
from paper_reference import A, B, ENTRIES, P_exact
from ptstab_ros.core.conservatism import time_optimal
from ptstab_ros.core.ple import NestedPLE
from ptstab_ros.core.system import LinearSystem
import pytest

N = 4
GAMMAS = np.logspace(-3, 3, 13)


@pytest.fixture(scope='module')
def ple():
    return NestedPLE(LinearSystem(A, B))


def rel(M, E):
    return float(np.linalg.norm(M - E) / np.linalg.norm(E))


def char_poly_close(M, N_):
    """Compare eigenvalues as characteristic polynomials (defective ones are sqrt(eps) off)."""
    lhs, rhs = np.poly(M), np.poly(N_)
    return np.allclose(lhs, rhs, rtol=1e-9, atol=1e-9 * np.abs(rhs).max())


@pytest.mark.parametrize('alpha0, D', [(0.5, 2.0), (2.0, 1.0), (0.0, 1.5)])
def test_lemma1_eq4_time_optimal_scalar_plant(alpha0, D):
    """Lemma 1, eq. (4): T* = ln(1 + alpha0 D)/alpha0 (alpha0 > 0), D (alpha0 = 0)."""
    eps = 1e-6
    T = time_optimal([[-alpha0]], [[1.0]], 1.0, [D], epsilon=eps, steps=400)
    # the same bang-bang input u = -1 to |x(T)| = eps D instead of 0 (eq. (4) at eps = 0)
    if alpha0 > 0:
        ref = math.log((1 + alpha0 * D) / (1 + alpha0 * eps * D)) / alpha0
        star = math.log(1 + alpha0 * D) / alpha0
    else:
        ref, star = D * (1 - eps), D
    assert T.lower <= ref <= T.upper * (1 + 1e-9)
    assert T.upper - T.lower <= 1e-4 * ref
    assert star - ref <= 2 * eps * D


def test_item1_eqs29_30_closed_loop_spectra(ple):
    """Appendix B: eq. (29) lambda(A + B B^T X) = gamma - lambda(A); eq. (30)'s identity."""
    BB = B @ B.T
    for g in GAMMAS:
        s = ple.solve(g)
        AX = A + BB @ s.X
        assert char_poly_close(AX, g * np.eye(N) - A), g
        # eq. (30): A - B B^T P = -gamma I - Y^-1 (A + B B^T X)^T Y
        rhs = -g * np.eye(N) - np.linalg.solve(s.Y, AX.T @ s.Y)
        assert rel(A - BB @ s.P, rhs) <= 1e-9, g


def test_item2_eq31_riccati_form(ple):
    """Appendix B, eq. (31): A^T P + P A - P B B^T P = -gamma (X + Y)."""
    BB = B @ B.T
    for g in GAMMAS:
        s = ple.solve(g)
        lhs = A.T @ s.P + s.P @ A - s.P @ BB @ s.P
        assert rel(lhs, -g * (s.X + s.Y)) <= 1e-9, g


def test_item4_eq11_lyapunov_inequality(ple):
    """
    Theorem 1, Item 4, eq. (11), with the limits (32)-(33) that bound k.

    Q = -(A^T P + P A - P B B^T P) satisfies gamma P <= Q <= k (gamma - phi(A)) P.
    """
    phi = float(np.min(np.linalg.eigvals(A).real))   # phi(A) = min Re lambda(A) = -1
    BB = B @ B.T
    ratios = []
    for g in np.logspace(-4, 4, 17):
        P = P_exact(g)
        Q = -(A.T @ P + P @ A - P @ BB @ P)
        ev = np.linalg.eigvals(np.linalg.solve(P, Q)).real
        assert ev.min() >= g * (1 - 1e-8), g
        ratios.append(ev.max() / (g - phi))
        # the solver's P meets it too
        Ps = ple.P(g)
        Qs = -(A.T @ Ps + Ps @ A - Ps @ BB @ Ps)
        assert np.linalg.eigvals(np.linalg.solve(Ps, Qs)).real.min() >= g * (1 - 1e-6), g
    # k exists: the ratio levels off at both ends (eqs. (32), (33))
    assert ratios[0] == pytest.approx(ratios[1], rel=1e-2)
    assert ratios[-1] == pytest.approx(ratios[-2], rel=1e-2)


def test_item5_limits_of_lambda_max(ple):
    """
    Theorem 1, Item 5 (unnumbered).

    lambda_max(P)/gamma^(2 mu_c - 1) -> c1 as gamma -> infinity and lambda_max(P)/gamma -> c2
    as gamma -> 0; c1, c2 from the polynomial's coefficients (mu_c = 4 for the example).
    """
    mu_c = 4
    top = np.array([[ENTRIES[(i, j)][2 * mu_c - 1] if ENTRIES[(i, j)].size >= 2 * mu_c else 0.0
                     for j in range(N)] for i in range(N)])
    low = np.array([[ENTRIES[(i, j)][1] for j in range(N)] for i in range(N)])
    c1, c2 = np.linalg.eigvalsh(top)[-1], np.linalg.eigvalsh(low)[-1]
    assert c1 == 254.0   # 2 * 127: P11 = 2 gamma^3 p11
    g = 1e6
    assert np.linalg.eigvalsh(ple.P(g))[-1] / g ** (2 * mu_c - 1) == pytest.approx(c1, rel=1e-5)
    g = 1e-6
    assert np.linalg.eigvalsh(ple.P(g))[-1] / g == pytest.approx(c2, rel=1e-5)


def test_eq24_gain_bounded_by_item3(ple):
    """Eq. (24): P B B^T P <= 2 n gamma P (from Item 3, tr(B^T P B) = 2 n gamma)."""
    for g in GAMMAS:
        P = ple.P(g)
        PB = P @ B
        ev = np.linalg.eigvals(np.linalg.solve(P, PB @ PB.T)).real
        # single input: P B B^T P has rank one, its one eigenvalue against P is B^T P B
        assert ev.max() == pytest.approx(2 * N * g, rel=1e-9), g


def test_eqs52_53_trace_of_H_is_a_log_derivative(ple):
    """
    Eq. (52): tr H = 2 n gamma d/dgamma ln det P.

    Against central differences of ln det of the polynomial; at gamma -> infinity (eq. (53))
    gamma d/dgamma ln det P tends to the degree of det P, n^2 = 16 for the graded example.
    """
    h = 1e-4
    for g in (1e-2, 0.3, 3.0, 30.0):
        up, down = (np.linalg.slogdet(P_exact(g * math.exp(s)))[1] for s in (h, -h))
        ref = 2 * N * (up - down) / (2 * h)
        assert ple.h_stats_at(g).trace == pytest.approx(ref, rel=1e-6), g
    assert ple.h_stats_at(np.inf).trace == pytest.approx(2 * N * N ** 2, rel=1e-10)


def test_lemma2_zhou2020_closed_loop_spectrum():
    """Lemma 2: P0 of eq. (5) gives lambda(A - B B^T P0) = -lambda(A) - gamma (Assumption 2)."""
    Ah = np.array([[0.0, 1.0], [-4.0, 0.0]])
    Bh = np.array([[0.0], [1.0]])
    p = NestedPLE(LinearSystem(Ah, Bh))
    for g in (0.1, 0.7, 5.0):
        P0, _ = p.single_ple(g)
        assert char_poly_close(Ah - Bh @ Bh.T @ P0, -Ah - g * np.eye(2)), g
