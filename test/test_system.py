# SPDX-License-Identifier: Apache-2.0
"""LinearSystem: input checks and Assumption 1 (paper Section 2.2)."""
import numpy as np
from paper_reference import A as A_PAPER
from paper_reference import B as B_PAPER
from ptstab_ros.core.system import AssumptionError, DesignError, LinearSystem, staircase
import pytest


def test_paper_example_meets_assumption1():
    s = LinearSystem(A_PAPER, B_PAPER)
    assert (s.n, s.m) == (4, 1)
    assert s.uncontrollable_modes().size == 0
    assert not s.critical_only()  # -1 +- i are stable: Assumption 2 fails


def test_uncontrollable_pair_names_the_mode():
    A = np.diag([0.0, -1.0])
    B = np.array([[1.0], [0.0]])
    with pytest.raises(AssumptionError, match=r'not controllable.*eigenvalue -1'):
        LinearSystem(A, B)


def test_uncontrollable_repeated_eigenvalue():
    with pytest.raises(AssumptionError, match='not controllable'):
        LinearSystem(np.zeros((2, 2)), np.array([[1.0], [1.0]]))


def test_unstable_eigenvalue_named():
    A = np.array([[0.5, 1.0], [0.0, -1.0]])
    with pytest.raises(AssumptionError, match=r'eigenvalue\(s\) 0.5 with positive real part'):
        LinearSystem(A, np.array([[0.0], [1.0]]))


def test_jordan_block_rounding_is_not_instability():
    """
    Check that a double eigenvalue at 0 splits by ~1e-8 after a similarity.

    Still Assumption 1.
    """
    rng = np.random.default_rng(3)
    S = rng.standard_normal((4, 4))
    LinearSystem(S @ A_PAPER @ np.linalg.inv(S), S @ B_PAPER)


@pytest.mark.parametrize('A,B,match', [
    (np.zeros((2, 3)), np.ones((2, 1)), 'A must be square'),
    (np.zeros((2, 2)), np.ones((3, 1)), r'B must be 2x\?'),
    (np.array([[0.0, np.nan], [0.0, 0.0]]), np.ones((2, 1)), 'A has a non-finite entry nan'),
    (np.zeros((2, 2)), np.array([[np.inf], [1.0]]), 'B has a non-finite entry inf'),
    ('abc', np.ones((2, 1)), 'A must be a numeric matrix'),
])
def test_bad_shapes_and_values(A, B, match):
    with pytest.raises(DesignError, match=match):
        LinearSystem(A, B)


@pytest.mark.parametrize('u_max', [0.0, -1.0, np.nan])
def test_u_max_must_be_positive(u_max):
    with pytest.raises(DesignError, match='u_max must be a finite number > 0'):
        LinearSystem(A_PAPER, B_PAPER, u_max)


def test_staircase_is_orthogonal_and_block_hessenberg():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((6, 6))
    B = rng.standard_normal((6, 2))
    Q, Ah, Bh, blocks = staircase(A, B, 1e-10)
    assert blocks == [2, 2, 2]
    assert np.allclose(Q.T @ Q, np.eye(6), atol=1e-13)
    assert np.allclose(Q @ Ah @ Q.T, A, atol=1e-12)
    assert np.allclose(Q @ Bh, B, atol=1e-12)
    assert np.all(Ah[4:, :2] == 0.0) and np.all(Bh[2:] == 0.0)
