# SPDX-License-Identifier: Apache-2.0
"""
The whole class of Assumption 1, not only the paper's example.

Integrator chains, chains of unequal lengths, Jordan blocks at +-i w, mixed spectra,
multi-input plants, and the same plants after an orthogonal change of coordinates or a
similarity with cond(S) = 1e4. References: the closed form P(g) = g L P(1) L of a chain with
P(1) in 80-digit arithmetic (chain_reference.py), the paper's explicit polynomial
(paper_reference.py), the paper's own two Lyapunov solves in 60-digit arithmetic
(mp_reference.py), and invariances exact in exact arithmetic.
"""
import dataclasses
import json
import math
import subprocess
import sys

from conftest import REPO

sys.path.insert(0, str(REPO / 'bench'))
# After conftest on purpose: REPO is needed to find bench/ (systems).
import chain_reference as cref  # noqa: E402, I100
import mp_reference  # noqa: E402
import numpy as np  # noqa: E402
import paper_reference as paper  # noqa: E402
from ptstab_ros.core import ple as ple_mod  # noqa: E402
from ptstab_ros.core.constants import GAMMA0_LEVEL_MARGIN  # noqa: E402
from ptstab_ros.core.design import Ball, design, Ellipsoid  # noqa: E402
from ptstab_ros.core.ple import NestedPLE  # noqa: E402
from ptstab_ros.core.simulate import simulate  # noqa: E402
from ptstab_ros.core.system import DesignError, LinearSystem  # noqa: E402
import pytest  # noqa: E402
from scipy.optimize import brentq  # noqa: E402
import systems  # noqa: E402

GAMMAS = np.logspace(-6, 6, 7)


@pytest.mark.slow
@pytest.mark.parametrize('n', range(2, 13))
def test_chain_P_and_dP_in_the_proof_metric(n):
    """||P^-1/2 (P_computed - P) P^-1/2|| <= 1e-10 for P and dP/dgamma, gamma in [1e-6, 1e6]."""
    p = NestedPLE(LinearSystem(*systems.chain(n)))
    for g in GAMMAS:
        P, dP = p.P_and_dP(g)
        assert cref.P_scaled_error(P, g, n) <= 1e-10, (n, g)
        assert cref.dP_scaled_error(dP, g, n) <= 1e-10, (n, g)


def _chain_closed_form(n, D=1.0):
    """Return delta (constant for a chain) and gamma0 for the ball of radius D, from P(1) alone."""
    P1 = cref.P1(n)
    e = cref.exponents(n)
    G = (1.0 + e[:, None] + e[None, :]) * P1   # dP/dgamma at gamma = 1
    C = np.linalg.cholesky(P1)
    Ci = np.linalg.inv(C)
    delta = float(np.linalg.eigvalsh(2 * n * Ci @ G @ Ci.T)[-1])

    def level(g):   # 2 n g D^2 lambda_max(g L P(1) L) - 4
        L = np.diag(g ** e)
        return math.log(2 * n * g * D * D * np.linalg.eigvalsh(g * L @ P1 @ L)[-1] / 4.0)
    return delta, brentq(level, 1e-8, 1e3, xtol=1e-16, rtol=1e-15)


@pytest.mark.slow
@pytest.mark.parametrize('n', [2, 3, 5, 8, 10, 12])
def test_chain_design_against_the_closed_form(n):
    d = design(A=systems.chain(n)[0], B=systems.chain(n)[1], omega=Ball(1.0))
    delta, gamma0 = _chain_closed_form(n)
    assert d.delta_c == pytest.approx(delta, rel=1e-9)
    assert d.gamma0 == pytest.approx(gamma0, rel=1e-9)
    # delta constant: f = delta_c, T_f = (2n + delta_c)/(2n gamma0) = T_theorem2
    assert d.T_f == pytest.approx((2 * n + delta) / (2 * n * gamma0), rel=1e-9)


def test_paper_example_in_the_metric_on_the_design_range():
    """<= 1e-10 on [gamma0/10 for D = 4, 1e6] = [2.4e-3, 1e6] (the range design and run use)."""
    p = NestedPLE(LinearSystem(paper.A, paper.B))
    for g in np.logspace(math.log10(2.4e-3), 6, 17):
        P, dP = p.P_and_dP(g)
        assert mp_reference.metric(P, paper.P_exact(g)) <= 1e-10, g
        assert mp_reference.metric(dP, paper.dP_exact(g)) <= 1e-10, g


@pytest.mark.parametrize('lengths', [(3, 1), (4, 2)])
def test_decoupled_chains_give_each_chains_own_P(lengths):
    A, B = systems.chains(*lengths)
    p = NestedPLE(LinearSystem(A, B))
    edges = np.cumsum([0, *lengths])
    for g in GAMMAS:
        P = p.P(g)
        for k, n in enumerate(lengths):
            blk = slice(edges[k], edges[k + 1])
            assert cref.P_scaled_error(P[blk, blk], g, n) <= 1e-10, (lengths, g)
        off = P[: edges[1], edges[1]:]
        scale = np.sqrt(np.outer(np.diag(P)[: edges[1]], np.diag(P)[edges[1]:]))
        assert np.all(np.abs(off) <= 1e-14 * scale), (lengths, g)


@pytest.mark.slow
def test_multi_input_gain_up_to_1e6():
    """
    Check B^T P to 1e-10 relative on a rotated 5-state, 2-input plant.

    The plant: double integrator, oscillator, stable real mode; the reference: the 60-digit
    nested Lyapunov solves.
    """
    A0 = np.zeros((5, 5))
    A0[0, 1] = 1.0
    A0[2:4, 2:4] = [[0.0, 1.0], [-1.0, 0.0]]
    A0[4, 4] = -1.0
    B0 = np.random.default_rng(11).standard_normal((5, 2))
    A, B, _ = systems.rotated(A0, B0, seed=4)
    p = NestedPLE(LinearSystem(A, B))
    for g in np.logspace(-2, 6, 9):
        exact = mp_reference.gain_mp(A, B, g)
        assert np.linalg.norm(p.gain(g) - exact) <= 1e-10 * np.linalg.norm(exact), g


COPIES = {
    'chains 3+1': lambda: systems.chains(3, 1),
    'chains 4+2': lambda: systems.chains(4, 2),
    'Jordan +-1.5i, 2': lambda: systems.oscillator_jordan(1.5, 2),
    'mixed spectrum (n = 6)': systems.mixed_single,
}


@pytest.mark.parametrize('name,make', [
    ('mixed spectrum (n = 6)', systems.mixed_single),
    ('Jordan +-1.5i, 3', lambda: systems.oscillator_jordan(1.5, 3)),
    ('mixed, n = 20, m = 3', lambda: systems.mixed_multi(20, 3)),
])
@pytest.mark.slow
def test_the_jordan_structure_survives_a_badly_conditioned_similarity(name, make):
    """
    Check that the critical frame's levels are a similarity invariant.

    The levels: the Jordan chains of the imaginary-axis eigenvalues. After cond(S) = 1e4 the
    double integrator's zero splits into +-5e-6 (real or imaginary) and a simple imaginary pair
    moves off the axis by 5e-11, and the frame must still see a Jordan block at 0 and a simple
    pair.
    """
    A, B = make()
    want = sorted(NestedPLE(LinearSystem(A, B)).critical.levels)
    for seed in range(4):
        As, Bs, _ = systems.scaled(A, B, cond=1e4, seed=seed)
        assert sorted(NestedPLE(LinearSystem(As, Bs)).critical.levels) == want, (name, seed)


def test_a_critical_frame_for_another_plant_is_refused(monkeypatch):
    """
    Test the safety net behind the Jordan-structure decisions.

    a critical frame that is not an exact similarity of A (here the stable pair -1 +- i moved to
    -1.1 +- i in it) makes the frames' delta at the switch disagree (by 8e-3; right frames agree to
    1e-13 here): DesignError, not a silently wrong design.
    """
    A, B = systems.mixed_single()
    build = ple_mod.CriticalFrame.build.__func__

    def moved(cls, A_, B_, scale, graded=True):
        f = build(cls, A_, B_, scale, graded)
        Ahat = f.Ahat.copy()
        stable = f.levels.size - 2           # the stable pair comes last in the frame
        Ahat[stable:, stable:] -= 0.1 * np.eye(2)
        return dataclasses.replace(f, Ahat=Ahat)
    monkeypatch.setattr(ple_mod.CriticalFrame, 'build', classmethod(moved))
    with pytest.raises(DesignError, match='frame disagree'):
        NestedPLE(LinearSystem(A, B))


@pytest.mark.slow
@pytest.mark.parametrize('name', COPIES)
def test_rotated_and_scaled_copies_give_the_same_design(name):
    """
    Orthogonal Q (the ball maps to itself) and cond(S) = 1e4 (the ball maps to an ellipsoid).

    gamma0, delta_c, T_f to 1e-9 relative.
    """
    A, B = COPIES[name]()
    base = design(A=A, B=B, omega=Ball(1.0))
    Ar, Br, Q = systems.rotated(A, B, seed=1)
    As, Bs, S = systems.scaled(A, B, cond=1e4, seed=2)
    Si = np.linalg.inv(S)
    for d in (design(A=Ar, B=Br, omega=Ball(1.0)),
              design(A=As, B=Bs, omega=Ellipsoid(Si.T @ Si))):
        for key in ('gamma0', 'delta_c', 'T_f'):
            assert getattr(d, key) == pytest.approx(getattr(base, key), rel=1e-9), (name, key)


def test_orthogonal_change_of_coordinates_P_Q_is_Q_P_Q_T():
    A, B = systems.mixed_multi(8, 2)
    Ar, Br, Q = systems.rotated(A, B, seed=5)
    p, pr = NestedPLE(LinearSystem(A, B)), NestedPLE(LinearSystem(Ar, Br))
    for g in (1e-3, 0.1, 1.0, 10.0, 1e3):
        P, Pr = p.P(g), pr.P(g)
        assert np.linalg.norm(Pr - Q @ P @ Q.T) <= 1e-10 * np.linalg.norm(P), g


@pytest.mark.parametrize('name,make,eta', [
    ('chain 5', lambda: systems.chain(5), 5.0),
    ('chains 3+1', lambda: systems.chains(3, 1), 5.0),
    ('Jordan +-1.5i, 2', lambda: systems.oscillator_jordan(1.5, 2), 5.0),
    ('mixed spectrum (n = 6)', systems.mixed_single, 5.0),
])
@pytest.mark.slow
def test_closed_loop_reaches_1e6_from_the_boundary_of_omega(name, make, eta):
    """Test the touching point of Omega and E(gamma0) and two random points of the sphere."""
    A, B = make()
    d = design(A=A, B=B, omega=Ball(1.0), eta=eta)
    rng = np.random.default_rng(0)
    points = [d.touching_point()] + [v / np.linalg.norm(v) for v in rng.standard_normal((2, d.n))]
    assert np.linalg.norm(points[0]) == pytest.approx(1.0, rel=1e-12)
    # E(gamma0) passes through it at GAMMA0_LEVEL_MARGIN inside the level 4
    assert 2 * d.n * d.gamma0 * points[0] @ d.ple.P(d.gamma0) @ points[0] == pytest.approx(
        4.0 * (1.0 - GAMMA0_LEVEL_MARGIN), rel=1e-9
    )
    for x0 in points:
        m = simulate(d, x0).metrics
        assert m['x_norm_T_rel'] <= 1e-6, (name, x0)
        assert m['u_max'] <= d.system.u_max * (1 + 1e-12), (name, x0)


def test_a_failed_numerical_step_is_a_design_error_naming_it(monkeypatch):
    def broken(*args, **kwargs):
        raise np.linalg.LinAlgError('Matrix is not positive definite')
    A, B = systems.mixed_single()
    monkeypatch.setattr(ple_mod, '_solve_unit', broken)
    monkeypatch.setattr(ple_mod, '_solve_unit_dd', broken)  # the double-double solver too
    with pytest.raises(DesignError, match=r'the design failed computing gamma0 .*not positive'):
        design(A=A, B=B, omega=Ball(1.0))


@pytest.mark.integration  # runs the ptstab command line
def test_simulate_without_x0_starts_at_the_touching_point(tmp_path):
    A, B = systems.chain(3)
    f = tmp_path / 'chain3.yaml'
    f.write_text('/**:\n  ros__parameters:\n'
                 f'    A: {A.ravel().tolist()}\n    B: {B.ravel().tolist()}\n    D: 1.0\n')
    run = subprocess.run([sys.executable, '-m', 'ptstab_ros.cli', 'simulate', '--params-file',
                          str(f), '--json'], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out['x0_source'] == 'the point where Omega touches E(gamma0)'
    assert np.linalg.norm(out['x0']) == pytest.approx(1.0, rel=1e-12)
    assert out['x_norm_T_rel'] <= 1e-6 and out['u_max'] <= 1.0
    text = subprocess.run([sys.executable, '-m', 'ptstab_ros.cli', 'simulate', '--params-file',
                           str(f)], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert text.returncode == 0 and 'no x0 given' in text.stderr


@pytest.mark.slow
def test_twenty_state_three_input_design_is_invariant_under_rotation():
    """
    Check n = 20, m = 3 (three double integrators, oscillators, stable pairs and reals; random B).

    The design of a rotated copy (the ball maps to itself) has the same gamma0, delta_c, T_f to
    1e-9 relative: invariances exact in exact arithmetic.
    """
    A, B = systems.mixed_multi(20, 3)
    Ar, Br, _ = systems.rotated(A, B, seed=7)
    base = design(A=A, B=B, omega=Ball(1.0))
    rot = design(A=Ar, B=Br, omega=Ball(1.0))
    for key in ('gamma0', 'delta_c', 'T_f'):
        assert getattr(rot, key) == pytest.approx(getattr(base, key), rel=1e-9), key
