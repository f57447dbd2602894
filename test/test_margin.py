# SPDX-License-Identifier: Apache-2.0
"""
ptstab_ros.core.conservatism and `ptstab margin`.

the stretched schedule, T_observed's bisection, the time-optimal LP against the double integrator's
closed form.
"""
import json
import math
import subprocess
import sys

from conftest import REPO
import numpy as np
from paper_reference import A, B, P_exact
from ptstab_ros.core.conservatism import (
    boundary_directions,
    boundary_map,
    final_ratios,
    observed_time,
    StretchedLaw,
    time_optimal,
)
from ptstab_ros.core.constants import GAMMA0_LEVEL_MARGIN
from ptstab_ros.core.design import Ball, design, Ellipsoid, PointSet
from ptstab_ros.core.laws import make_law
from ptstab_ros.core.system import DesignError, zoh
import pytest

A2 = np.array([[0.0, 1.0], [0.0, 0.0]])    # the double integrator x1' = x2, x2' = u
B2 = np.array([[0.0], [1.0]])


def double_integrator_time(x1: float, x2: float) -> float:
    """
    Minimum time to the origin of x1' = x2, x2' = u, |u| <= 1 (bang-bang, one switch).

    Above the switching curve x1 = -x2 |x2| / 2 (x1 + x2 |x2| / 2 >= 0): u = -1 for t1, then
    u = +1 along the curve's branch x1 = x2^2 / 2, x2 < 0. Landing on the branch,
    x1 + x2 t1 - t1^2/2 = (x2 - t1)^2 / 2 gives t1 = x2 + sqrt(x2^2/2 + x1), the second arc
    lasts |x2 - t1| = sqrt(x2^2/2 + x1), so T* = x2 + 2 sqrt(x2^2/2 + x1). Below the curve the
    mirror image (x -> -x): T* = -x2 + 2 sqrt(x2^2/2 - x1).
    """
    if x1 + x2 * abs(x2) / 2.0 >= 0.0:
        return x2 + 2.0 * math.sqrt(x2 ** 2 / 2.0 + x1)
    return -x2 + 2.0 * math.sqrt(x2 ** 2 / 2.0 - x1)


@pytest.fixture(scope='module')
def paper():
    return design(A=A, B=B, omega=Ball(1.0))


@pytest.fixture(scope='module')
def paper_reciprocal():
    return design(A=A, B=B, omega=Ball(1.0), schedule='reciprocal')


@pytest.fixture(scope='module')
def di():
    return design(A=A2, B=B2, omega=Ball(1.0))


@pytest.fixture(scope='module')
def di_observed(di):
    return observed_time(di, points=16)


# --- the stretched schedule ---------------------------------------------------------------------
@pytest.mark.slow
def test_stretched_refined_schedule_solves_its_own_equation(paper):
    """
    Remark 1's schedule for T'.

    I(1/gamma'(t')) = T_f (T' - t')/T' for I = psi_integral, checked through the design's
    t_of_gamma (I(1/gamma) = T_f (1 - t_of_gamma/T)); the gain is B^T P(gamma') of a direct
    PLE solve.
    """
    Tp = 40.0
    law = StretchedLaw(paper, Tp)
    assert law.T_c == pytest.approx(Tp - 0.2)
    for t in (0.0, 5.0, 20.0, 35.0, law.T_c, law.T_c + 0.1):
        g = law.gamma_bar(t)
        te = min(t, law.T_c)
        integral = paper.T_f * (1.0 - paper.t_of_gamma(g) / paper.T)
        assert integral == pytest.approx(paper.T_f * (Tp - te) / Tp, rel=1e-9)
        direct = paper.normalized.B.T @ paper.ple.P(g)
        assert np.linalg.norm(law.gain(t) - direct) <= 1e-9 * np.linalg.norm(direct)


@pytest.mark.slow
def test_stretched_reciprocal_schedule_closed_form(paper_reciprocal):
    """Theorem 2's schedule for T': gamma'(t') = gamma0 T'/(T' - t'), truncated at T' - margin."""
    d = paper_reciprocal
    Tp = 60.0
    law = StretchedLaw(d, Tp)
    for t in (0.0, 10.0, 50.0, 59.0, law.T_c, Tp):
        te = min(t, law.T_c)
        assert law.gamma_bar(t) == pytest.approx(d.gamma0 * Tp / (Tp - te), rel=1e-9)


def test_stretched_law_at_T_is_the_design_law(paper):
    law, own = StretchedLaw(paper, paper.T), make_law(paper)
    x = np.array([0.5, -0.5, 0.5, -0.5])
    for t in (0.0, 13.0, 63.0, paper.T_c, 64.5):
        assert np.allclose(law(t, x[None, :])[0], own(t, x)[0], rtol=1e-12, atol=1e-15)


def test_stretched_beyond_T_uses_a_longer_design(di):
    """
    T' > T runs on a design with T = ceil(T') compressed to T'.

    the same law as a design made for T' itself (same gamma0, T_c = T' - margin).
    """
    Tp = di.T + 2.5
    direct = design(A=A2, B=B2, omega=Ball(1.0), gamma0=di.gamma0, T=Tp, T_c=Tp - 0.2)
    x0 = [[0.6, 0.8], [1.0, 0.0]]
    assert np.allclose(final_ratios(di, Tp, x0), final_ratios(direct, Tp, x0), rtol=1e-5)


@pytest.mark.slow
def test_stretched_law_range_and_laws(paper):
    with pytest.raises(ValueError, match="T' must satisfy"):
        StretchedLaw(paper, paper.T + 1.0)
    with pytest.raises(ValueError, match="T' must satisfy"):
        StretchedLaw(paper, 0.1)
    song = design(A=A, B=B, omega=Ball(1.0), law='song2017')
    with pytest.raises(DesignError, match='saturated laws'):
        StretchedLaw(song, 30.0)


# --- the boundary of Omega ----------------------------------------------------------------------
def test_touch_point_is_on_the_boundary_of_E_gamma0(paper):
    """
    Check that the first direction is the top eigenvector of the paper's explicit P(gamma0).

    With the largest admissible gamma0 that point lies on the boundary of E(gamma0):
    2 n gamma0 x^T P x = 4.
    """
    x = boundary_directions(paper, 5)[0] @ boundary_map(paper).T
    P = P_exact(paper.gamma0)
    v = np.linalg.eigh(P)[1][:, -1]
    assert abs(abs(x @ v) - 1.0) <= 1e-9
    # on the boundary of E(gamma0), GAMMA0_LEVEL_MARGIN inside it
    assert 2 * 4 * paper.gamma0 * (x @ P @ x) == pytest.approx(4.0 * (1 - GAMMA0_LEVEL_MARGIN),
                                                               rel=1e-9)


def test_boundary_directions_and_ellipsoid():
    Q = np.array([[4.0, 1.0], [1.0, 1.0]])
    d = design(A=A2, B=B2, omega=Ellipsoid(Q))
    Z = boundary_directions(d, 50)
    assert Z.shape == (50, 2)
    assert np.allclose(np.linalg.norm(Z, axis=1), 1.0)
    assert np.all(Z[np.arange(50), np.argmax(np.abs(Z), axis=1)] > 0)   # folded: x0 ~ -x0
    assert len({tuple(z) for z in np.round(Z, 12)}) == 50
    X = Z @ boundary_map(d).T
    assert np.allclose(np.einsum('ij,jk,ik->i', X, Q, X), 1.0)
    with pytest.raises(DesignError, match='no smooth boundary'):
        boundary_map(design(A=A2, B=B2, omega=PointSet([[1.0, 0.0], [0.0, 1.0]])))


# --- T_observed ---------------------------------------------------------------------------------
@pytest.mark.slow
def test_bisection_just_below_fails_T_observed_passes(di, di_observed):
    o = di_observed
    eps = o.epsilon
    assert o.points >= 16 and o.tested.shape == (o.points, 2)
    assert 0 < o.T_observed - o.T_fail <= 1e-3 * o.T_observed
    at = final_ratios(di, o.T_observed, o.tested)
    below = final_ratios(di, o.T_fail, o.tested)
    assert at.max() <= eps < below.max()
    assert o.worst_ratio == pytest.approx(at.max(), rel=1e-4)   # batch-dependent steps
    assert final_ratios(di, o.T_observed, o.worst_point)[0] <= eps
    assert np.linalg.norm(o.worst_point) == pytest.approx(1.0)
    # the certified T is enough (the certificate holds), and no law beats time-optimal control
    assert o.T_observed < di.bound
    opt = time_optimal(di.system.A, di.system.B, 1.0, o.worst_point, epsilon=eps)
    assert opt.lower <= opt.upper < o.T_observed


@pytest.mark.slow
def test_observed_time_looser_epsilon_needs_less_time(di, di_observed):
    loose = observed_time(di, points=16, epsilon=1e-3)
    assert loose.T_observed < di_observed.T_fail


# --- T_optimal ----------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize('x0', [(1.0, 0.0), (0.0, 1.0), (0.3, -0.5), (2.0, -1.9), (-1.0, 0.4)])
def test_lp_brackets_the_double_integrator_closed_form(x0):
    """
    Check lower <= T* <= upper, bracket width 1e-5 with 1000 steps.

    T* = x2 + 2 sqrt(x2^2/2 + x1) above the switching curve; the mirror formula below it. The
    target ||x(T)|| <= 1e-12 ||x0|| is reached about 2 sqrt(1e-12) = 2e-6 before the origin is,
    hence the slack.
    """
    T_star = double_integrator_time(*x0)
    opt = time_optimal(A2, B2, 1.0, x0, epsilon=1e-12, steps=1000)
    assert opt.lower <= T_star
    assert opt.upper >= T_star - 1e-5
    assert opt.upper - opt.lower <= 1e-5


@pytest.mark.slow
def test_lp_bracket_narrows_with_the_step_like_h_squared():
    x0 = (0.0, 1.0)
    coarse = time_optimal(A2, B2, 1.0, x0, epsilon=1e-12, steps=50)
    fine = time_optimal(A2, B2, 1.0, x0, epsilon=1e-12, steps=250)
    T_star = double_integrator_time(*x0)
    assert coarse.lower <= T_star and fine.lower <= T_star
    assert (coarse.upper - coarse.lower) > 10 * (fine.upper - fine.lower)


@pytest.mark.slow
def test_lp_input_reaches_the_target_paper_x0():
    """
    Check that the returned input brings the paper's x(0) to ||x(upper)|| <= epsilon ||x0||.

    Applied with exact zero-order hold, within the bound, bang-bang nearly everywhere; with
    u_max = 2 the same point takes less time.
    """
    x0 = np.array([0.5, -0.5, 0.5, -0.5])
    opt = time_optimal(A, B, 1.0, x0, steps=400)
    Ad, Bd = zoh(A, B, opt.h)
    x = x0.copy()
    for u in opt.u:
        x = Ad @ x + Bd @ u
    assert np.linalg.norm(x) <= opt.epsilon * np.linalg.norm(x0) * (1 + 1e-6)
    assert np.max(np.abs(opt.u)) <= 1.0 + 1e-12
    assert np.mean(np.abs(opt.u[:, 0]) > 0.999) > 0.9
    assert 1.0 < opt.lower <= opt.upper < 5.0
    assert time_optimal(A, B, 2.0, x0, steps=400).upper < opt.lower


# --- `ptstab margin` ----------------------------------------------------------------------------
DI_ARGS = ['--param', 'A=[0,1,0,0]', '--param', 'n=2', '--param', 'B=[0,1]', '--x0', '1,0']


def ptstab(*args, timeout=300):
    return subprocess.run([sys.executable, '-m', 'ptstab_ros.cli', *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.integration  # runs the ptstab command line
def test_margin_cli_json_and_plot(tmp_path):
    png = tmp_path / 'margin.png'
    r = ptstab('margin', *DI_ARGS, '--points', '12', '--json', '--plot', str(png))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert list(out) == ['T_certified', 'T_theorem2', 'T_observed', 'T_optimal', 'T_optimal_x0',
                         'worst_point', 'epsilon', 'points', 'T', 'T_observed_fail', 'worst_ratio',
                         'T_optimal_upper', 'T_optimal_x0_upper', 'optimal_steps', 'ratios']
    assert out['epsilon'] == 1e-6 and out['points'] >= 12 and len(out['worst_point']) == 2
    assert out['T_optimal_x0'] <= 2.0 <= out['T_optimal_x0_upper'] + 1e-3   # T* = 2 for (1, 0)
    assert out['T_optimal'] < out['T_observed'] < out['T_certified'] <= out['T']
    assert out['ratios']['certified_observed'] == pytest.approx(
        out['T_certified'] / out['T_observed']
    )
    assert png.stat().st_size > 10_000
    r = ptstab('margin', *DI_ARGS, '--points', '12')
    assert r.returncode == 0, r.stderr
    assert 'T_observed' in r.stdout and 'ratios' in r.stdout


@pytest.mark.parametrize('args,message', [
    (['--points', '0'], '--points and --steps must be >= 1'),
    (['--param', 'omega=points', '--param', 'omega_points=[1,0,0,1]'], 'no smooth boundary'),
    (['--param', 'law=song2017'], 'saturated laws'),
    (['--epsilon', '2'], 'epsilon must be in (0, 1)'),
])
@pytest.mark.integration  # runs the ptstab command line
def test_margin_cli_bad_input_exit_2_one_line(args, message):
    r = ptstab('margin', *DI_ARGS, *args)
    assert r.returncode == 2
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0], r.stderr
