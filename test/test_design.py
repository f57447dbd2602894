# SPDX-License-Identifier: Apache-2.0
"""The certified design: Table 1 of the paper, delta_c, T_f, schedules, initial sets, bad input."""
import json
import math

import numpy as np
from paper_reference import A, B, H_eigenvalues, P_exact, TABLE1
from ptstab_ros.core.constants import GAMMA0_LEVEL_MARGIN
from ptstab_ros.core.design import Ball, Design, design, Ellipsoid, PointSet
from ptstab_ros.core.system import AssumptionError, DesignError
import pytest
from scipy.integrate import quad


@pytest.fixture(scope='module')
def paper_designs():
    return [
        design(A=A, B=B, omega=Ball(D), gamma0=g0) for D, g0 in zip(TABLE1['D'], TABLE1['gamma0'])
    ]


@pytest.fixture(scope='module')
def d1(paper_designs):
    return paper_designs[0]


def level(g, D):
    """
    Return the max over ||x|| <= D of 2 n g x^T P(g) x.

    From the paper's exact polynomial P.
    """
    return 2 * 4 * g * D ** 2 * np.linalg.eigvalsh(P_exact(g))[-1]


@pytest.mark.slow
def test_table1_gamma0_admissible_and_to_the_printed_digits(paper_designs):
    for d, D, g0 in zip(paper_designs, TABLE1['D'], TABLE1['gamma0']):
        assert level(g0, D) <= 4.0                  # the printed gamma0: Omega(D) in E(gamma0)
        # the largest admissible: on the boundary of E (GAMMA0_LEVEL_MARGIN inside it, for the
        # certificate's rounding allowance), and Table 1 prints it truncated
        on_boundary = 4.0 * (1.0 - GAMMA0_LEVEL_MARGIN)
        assert level(d.gamma0_max, D) == pytest.approx(on_boundary, rel=1e-10)
        assert math.floor(d.gamma0_max * 1e4) / 1e4 == pytest.approx(g0, abs=1e-12)


def test_table1_T_f_and_T(paper_designs):
    for d, T_f, T in zip(paper_designs, TABLE1['T_f'], TABLE1['T']):
        assert abs(d.T_f - T_f) <= 0.01
        assert d.T == T
        assert d.T_c == pytest.approx(T - 0.2)


def test_delta_c_against_the_exact_polynomial(d1):
    """delta_c = sup delta(gamma), approached as gamma -> infinity (independent: polynomial)."""
    limit = H_eigenvalues(0.0)[-1]
    assert d1.delta_c == pytest.approx(limit, rel=1e-10)
    grid = [H_eigenvalues(1.0 / g)[-1] for g in np.logspace(-4, 6, 200)]
    assert max(grid) <= d1.delta_c * (1 + 1e-12)


def psi_exact(g, delta_c, n=4):
    ev = H_eigenvalues(1.0 / g)
    tr, tr2 = ev.sum(), (ev ** 2).sum()
    dbar = tr / n + math.sqrt((n - 1) / n * max(0.0, tr2 - tr ** 2 / n))
    return 1.0 + min(delta_c, dbar) / (2 * n)


@pytest.mark.slow
def test_T_f_against_quadrature_of_the_exact_polynomial(d1):
    """Remark 1: T_f(gamma0) = integral_gamma0^inf psi_f(s)/s^2 ds, by scipy quad in u = 1/s."""
    ref, err = quad(lambda u: psi_exact(1.0 / u, d1.delta_c) if u > 0 else
                    1 + d1.delta_c / 8, 0.0, 1.0 / d1.gamma0, limit=400, epsabs=1e-12,
                    epsrel=1e-12, points=[1.0 / 2.9])
    assert d1.T_f == pytest.approx(ref, rel=1e-9)
    assert d1.T_f <= d1.T_theorem2  # Remark 1: never more conservative than Theorem 2


@pytest.mark.slow
def test_refined_schedule_solves_remark1(d1):
    for t in (0.0, 5.0, 30.0, 60.0, 63.0, 63.79):
        g = d1.gamma_of_t(t)
        assert d1.t_of_gamma(g) == pytest.approx(t, abs=1e-9)
        integral, _ = quad(lambda s: psi_exact(s, d1.delta_c) / s ** 2, d1.gamma0, g,
                           epsrel=1e-12, epsabs=1e-13, limit=200)
        assert t == pytest.approx(d1.T / d1.T_f * integral, abs=1e-8)
    gs = [d1.gamma_of_t(t) for t in np.linspace(0, 63.9, 200)]
    assert np.all(np.diff(gs) > 0)


def test_truncation_and_run_table(d1):
    assert d1.gamma_bar(0.0) == pytest.approx(d1.gamma0, rel=1e-13)
    assert d1.gamma_bar(d1.T_c) == d1.gamma_c == d1.gamma_bar(d1.T) == d1.gamma_bar(1e6)
    assert d1.gamma_c == pytest.approx(d1.gamma_of_t(d1.T_c), rel=1e-14)
    for t in np.linspace(0.0, d1.T_c, 57, endpoint=False):
        assert d1.gamma_bar(t) == pytest.approx(d1.gamma_of_t(t), rel=1e-12)
        P = d1.ple.P(d1.gamma_of_t(t))
        assert np.linalg.norm(d1.P_bar(t) - P) <= 1e-12 * np.linalg.norm(P)


@pytest.mark.slow
def test_reciprocal_schedule_theorem2():
    d = design(A=A, B=B, omega=Ball(1.0), gamma0=0.0856, schedule='reciprocal')
    assert d.bound == pytest.approx((8 + d.delta_c) / (8 * 0.0856))
    assert d.T == math.floor(d.bound) + 1
    for t in (0.0, 10.0, d.T_c - 1e-3):
        assert d.gamma_bar(t) == pytest.approx(d.T * d.gamma0 / (d.T - t), rel=1e-12)


@pytest.mark.slow
def test_initial_sets():
    ball = design(A=A, B=B, omega=Ball(2.0))
    ell = design(A=A, B=B, omega=Ellipsoid(np.eye(4) / 4.0))
    assert ell.gamma0 == pytest.approx(ball.gamma0, rel=1e-12)
    # the cross-polytope conv{+-2 e_i} lies inside the ball of radius 2: larger gamma0
    pts = np.vstack([2 * np.eye(4), -2 * np.eye(4)])
    poly = design(A=A, B=B, omega=PointSet(pts))
    assert poly.gamma0 >= ball.gamma0
    x = poly.gamma0
    assert 2 * 4 * x * max(p @ poly.ple.P(x) @ p for p in pts) <= 4.0
    # a single point on the sphere: E(gamma0) passes through it
    one = design(A=A, B=B, omega=PointSet([[1.0, -1.0, 1.0, -1.0]]))
    p = np.array([1.0, -1.0, 1.0, -1.0])
    assert 8 * one.gamma0 * p @ one.ple.P(one.gamma0) @ p == pytest.approx(
        4.0 * (1.0 - GAMMA0_LEVEL_MARGIN), rel=1e-12)


@pytest.mark.slow
def test_u_max_scales_like_B():
    d2 = design(A=A, B=B, u_max=2.0, omega=Ball(1.0))
    d1 = design(A=A, B=2 * B, u_max=1.0, omega=Ball(1.0))
    assert d2.gamma0 == pytest.approx(d1.gamma0, rel=1e-12)
    assert d2.T == d1.T


@pytest.mark.slow
def test_serialization_round_trip(d1):
    rec = json.loads(d1.to_json())
    again = Design.from_dict(rec)
    for k, v in d1.summary().items():
        assert again.summary()[k] == v
    assert set(rec) >= {'A', 'B', 'u_max', 'omega', 'gamma0', 'T', 'T_c', 'eta', 'delta_c',
                        'schedule', 'law', 'version', 'spec'}


@pytest.mark.parametrize('kwargs,exc,match', [
    ({'A': np.diag([0.0, -1.0]), 'B': [[1.0], [0.0]]}, AssumptionError, 'not controllable'),
    ({'A': [[0.3, 1], [0, 0]], 'B': [[0.0], [1.0]]}, AssumptionError, 'positive real part'),
    ({'A': A, 'B': np.ones((3, 1))}, DesignError, 'B must be 4x'),
    ({'A': A, 'B': [[0], [0], [np.nan], [1]]}, DesignError, 'non-finite'),
    ({'A': A, 'B': B, 'omega': None}, DesignError,
     'omega must be an initial set .Ball, Ellipsoid or PointSet., got None'),
    ({'A': A, 'B': B, 'omega': 1.0}, DesignError, 'omega must be an initial set'),
])
def test_bad_design_inputs(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        design(**kwargs)


@pytest.mark.parametrize('D', [0.0, -1.0, math.nan, math.inf])
def test_bad_ball_radius(D):
    with pytest.raises(DesignError, match=r'D \(radius of the initial ball\) must be a finite'
                                          r' number > 0, got'):
        Ball(D)


@pytest.mark.parametrize('kwargs,match', [
    ({'gamma0': 0.09}, r'gamma0 = 0.09 is not admissible.*largest admissible gamma0 is 0.0856'),
    ({'T': 10.0}, r'T = 10 is below the certified bound.*T_f\(gamma0\) of Remark 1 = 63.6'),
    ({'T': 64.0, 'T_c': 64.0}, r'T_c must satisfy 0 < T_c < T = 64'),
    ({'eta': -1.0}, 'eta must be a finite number >= 0'),
    ({'u_max': 0.0}, 'u_max must be a finite number > 0'),
    ({'law': 'lqr'}, "unknown law 'lqr'; expected one of: xie_zhou, zhou2020, song2017"),
    ({'schedule': 'linear'}, "unknown schedule 'linear'; expected one of: refined, reciprocal"),
    ({'law': 'zhou2020'}, 'zhou2020 needs Assumption 2'),
])
@pytest.mark.slow
def test_bad_design_parameters(kwargs, match):
    with pytest.raises(DesignError, match=match):
        design(A=A, B=B, omega=Ball(1.0), **kwargs)
