# SPDX-License-Identifier: Apache-2.0
"""Nested PLEs (Theorem 1) against the paper's explicit polynomial P(gamma) of Section 4."""
import numpy as np
from paper_reference import A, B, dP_central, dP_exact, P_exact
from ptstab_ros.core.ple import naive_P, NestedPLE
from ptstab_ros.core.system import LinearSystem
import pytest


def rel(M, E):
    return np.linalg.norm(M - E) / np.linalg.norm(E)


@pytest.fixture(scope='module')
def ple():
    return NestedPLE(LinearSystem(A, B))


def random_similarity(seed, cond=100.0):
    rng = np.random.default_rng(seed)
    U, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    V, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    return U @ np.diag(np.logspace(0, -np.log10(cond), 4)) @ V


def test_P_and_gain_within_1e10_on_1e4_1e4(ple):
    for g in np.logspace(-4, 4, 81):
        P = ple.P(g)
        assert rel(P, P_exact(g)) <= 1e-10, g
        assert rel(B.T @ P, B.T @ P_exact(g)) <= 1e-10, g


def test_P_and_gain_within_1e8_on_1e6_1e6(ple):
    for g in np.logspace(-6, 6, 61):
        P = ple.P(g)
        assert rel(P, P_exact(g)) <= 1e-8, g
        assert rel(ple.gain(g), B.T @ P_exact(g)) <= 1e-8, g


def test_naive_solve_is_what_the_care_is_for():
    """Show the documented pitfall (DESIGN.md): plain solves and Y - X lose digits at both ends."""
    assert rel(naive_P(A, B, 1e-3)[0], P_exact(1e-3)) > 1e-9
    assert rel(naive_P(A, B, 1e4)[0], P_exact(1e4)) > 1e-8


@pytest.mark.slow
@pytest.mark.parametrize('seed', [0, 1, 2, 3, 4])
def test_similarity_transformed_example(seed):
    """Test x = S^-1 x': A' = S A S^-1, B' = S B, exact answer S^-T P S^-1."""
    S = random_similarity(seed)
    assert np.linalg.cond(S) <= 100.0 + 1e-9
    Si = np.linalg.inv(S)
    ple = NestedPLE(LinearSystem(S @ A @ Si, S @ B))
    for g in np.logspace(-4, 4, 33):
        assert rel(ple.P(g), Si.T @ P_exact(g) @ Si) <= 1e-8, (seed, g)


def test_dP_from_differentiated_equations(ple):
    for g in np.logspace(-4, 4, 33):
        _, dP = ple.P_and_dP(g)
        assert rel(dP, dP_central(g)) <= 1e-6, g
        assert rel(dP, dP_exact(g)) <= 1e-8, g
    for g in (1e-3, 0.3, 7.0, 300.0):
        assert rel(ple.solve(g).dP, dP_exact(g)) <= 1e-8


def test_identities_item3_item1_item2(ple):
    n = 4
    for g in np.logspace(-3, 3, 13):
        P = ple.P(g)
        assert abs(np.trace(B.T @ P @ B) - 2 * n * g) <= 1e-12 * 2 * n * g
        # eig(A - B B^T P) = eig(A) - 2 g, compared as characteristic polynomials (the double
        # eigenvalue is defective, its computed value is only sqrt(eps) accurate).
        lhs = np.poly(A - B @ B.T @ P)
        rhs = np.poly(A - 2 * g * np.eye(n))
        assert np.allclose(lhs, rhs, rtol=1e-9, atol=1e-9 * np.abs(rhs).max())
        np.linalg.cholesky(P)  # positive definite


def test_ple_residuals_small_relative_to_terms(ple):
    BB = B @ B.T
    for g in (1e-2, 0.1, 1.0, 10.0, 100.0):
        s = ple.solve(g)
        X, Y, P = s.X, s.Y, s.P
        terms0 = [A.T @ X, X @ A, X @ BB @ X, g * X]
        r0 = A.T @ X + X @ A + X @ BB @ X - g * X
        AX = A + BB @ X
        terms1 = [AX.T @ Y, Y @ AX, Y @ BB @ Y, g * Y]
        r1 = AX.T @ Y + Y @ AX - Y @ BB @ Y + g * Y
        for r, terms in ((r0, terms0), (r1, terms1)):
            assert np.linalg.norm(r) <= 1e-11 * max(np.linalg.norm(t) for t in terms), g
        assert rel(P, Y - X) <= 1e-10


def test_h_stats_limit_and_left_inequality(ple):
    """Item 6: 2 n g P' > P, i.e. every eigenvalue of H exceeds 1; delta -> delta_c at infinity."""
    for u in (0.0, 1e-3, 0.1, 1.0, 10.0, 100.0):
        h = ple.h_stats(u)
        assert h.delta > 1.0
        assert h.delta <= h.delta_bar(4) + 1e-9
    from paper_reference import H_eigenvalues
    assert ple.h_stats(0.0).delta == pytest.approx(H_eigenvalues(0.0)[-1], rel=1e-10)
    assert ple.h_stats(1.0).delta == pytest.approx(H_eigenvalues(1.0)[-1], rel=1e-10)


def test_multi_input_identities():
    A2 = np.array([[0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, -1, 0.0]])
    B2 = np.array([[0, 0], [1, 0], [0, 0], [0, 1.0]])
    ple = NestedPLE(LinearSystem(A2, B2))
    for g in (1e-3, 0.5, 20.0):
        P = ple.P(g)
        assert abs(np.trace(B2.T @ P @ B2) - 8 * g) <= 1e-11 * 8 * g
        naive = naive_P(A2, B2, g)[0]
        assert rel(P, naive) <= 1e-6  # the plain solve is fine at moderate gamma
