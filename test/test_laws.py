# SPDX-License-Identifier: Apache-2.0
"""Control laws: the table-driven run stage against exact solves; Zhou 2020; Song et al. 2017."""
import math

import numpy as np
from paper_reference import A, B, P_exact
from ptstab_ros.core.design import Ball, design, LAWS
from ptstab_ros.core.laws import make_law, naive_law, XieZhouLaw, Zhou2020Law
from ptstab_ros.core.system import DesignError
import pytest


@pytest.fixture(scope='module')
def d1():
    return design(A=A, B=B, omega=Ball(1.0), gamma0=0.0856)


@pytest.mark.slow
def test_run_stage_gain_matches_exact_polynomial(d1):
    """
    Check what the run stage evaluates: within 1e-10 of the paper's P.

    The run stage: the Chebyshev table in ln(T - t).
    """
    law = make_law(d1)
    assert isinstance(law, XieZhouLaw)
    for t in np.linspace(0.0, d1.T_c, 301):
        g = d1.gamma_bar(t)
        exact = B.T @ P_exact(g)
        assert np.linalg.norm(law.gain(t) - exact) <= 1e-10 * np.linalg.norm(exact), t
    assert np.allclose(law.gain(d1.T_c + 5.0), B.T @ P_exact(d1.gamma_c), rtol=1e-10)


def test_law_is_sat_of_minus_half_plus_eta_BTPx(d1):
    law = make_law(d1)
    rng = np.random.default_rng(1)
    for t in (0.0, 10.0, 50.0, 63.0, 63.9, 64.0, 1e4):
        x = rng.standard_normal(4) * 1e-2
        u, U = law(t, x)
        U_ref = -(0.5 + 5.0) * B.T @ P_exact(d1.gamma_bar(t)) @ x
        assert np.allclose(U, U_ref, rtol=1e-10, atol=1e-14)
        assert np.allclose(u, np.clip(U_ref, -1.0, 1.0), rtol=1e-10, atol=1e-14)
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.0)


def test_saturates_large_states_and_is_finite_after_T(d1):
    law = make_law(d1)
    u, U = law(63.9, np.array([1.0, -1.0, 1.0, -1.0]))
    assert abs(U[0]) > 1.0 and abs(u[0]) == 1.0
    for t in (d1.T, d1.T + 1e-9, 2 * d1.T, 1e9):
        assert np.all(np.isfinite(law(t, np.ones(4))[1]))


def test_eta_of_the_law_and_checked(d1):
    x = np.full(4, 1e-3)
    _, U5 = make_law(d1)(1.0, x)
    law0 = make_law(d1, 0.0)
    _, U0 = law0(1.0, x)
    assert d1.eta == 5.0 and law0.eta == 0.0
    assert U0[0] == pytest.approx(U5[0] * 0.5 / 5.5, rel=1e-14)
    for bad in (-0.1, math.nan, math.inf, 'fast'):
        with pytest.raises(DesignError, match='eta must be a finite number >= 0'):
            make_law(d1, bad)


@pytest.mark.slow
def test_u_max_other_than_one():
    """
    |u| <= u_max is the paper's unit bound for B_n = u_max B.

    P_n = P/u_max^2 solves the nested PLEs of (A, B_n), so U = -(1/2 + eta) u_max B_n^T P_n x =
    -(1/2 + eta) B^T P x.
    """
    d = design(A=A, B=B, u_max=2.0, omega=Ball(1.0), gamma0=0.0856)
    law = make_law(d)
    for t in (0.0, 30.0, 63.0):
        u, U = law(t, np.array([1.0, -1.0, 1.0, -1.0]))
        ref = -(5.5) * B.T @ P_exact(d.gamma_bar(t)) @ np.array([1.0, -1.0, 1.0, -1.0])
        assert np.allclose(U, ref, rtol=1e-10)
        assert abs(u[0]) <= 2.0


def test_naive_law_agrees(d1):
    fast, slow = make_law(d1), naive_law(d1)
    for t in (0.0, 20.0, 60.0):
        x = np.array([0.1, -0.2, 0.3, -0.4])
        assert np.allclose(fast(t, x)[1], slow(t, x)[1], rtol=1e-7)


def test_zhou2020_on_harmonic_oscillator():
    Ah = np.array([[0.0, 1.0], [-4.0, 0.0]])
    Bh = np.array([[0.0], [1.0]])
    d = design(A=Ah, B=Bh, omega=Ball(1.0), law='zhou2020')
    law = make_law(d)
    assert isinstance(law, Zhou2020Law)
    # P0 solves A^T P0 + P0 A - P0 B B^T P0 = -gamma P0 (paper eq. PLE)
    g = 0.7
    P0 = d.P(g)
    res = Ah.T @ P0 + P0 @ Ah - P0 @ Bh @ Bh.T @ P0 + g * P0
    assert np.linalg.norm(res) <= 1e-12 * np.linalg.norm(P0)
    assert np.trace(Bh.T @ P0 @ Bh) == pytest.approx(2 * g, rel=1e-12)   # tr = n gamma
    x = np.array([0.1, 0.2])
    u, U = law(1.0, x)
    assert np.allclose(U, -Bh.T @ d.P(d.gamma_bar(1.0)) @ x, rtol=1e-9)
    assert np.array_equal(make_law(d, 0.0)(1.0, x)[1], U)      # eta does not enter
    assert d.schedule == 'reciprocal'                            # Zhou 2020's schedule


def test_zhou2020_refused_for_stable_poles():
    with pytest.raises(DesignError, match=r'zhou2020 needs Assumption 2.*-1\+1j'):
        design(A=A, B=B, omega=Ball(1.0), law='zhou2020')


def song_appendix_c(t, x, T):
    """Appendix C of the paper, transcribed literally for n = 4, p = 2, k = 2, k_i = 8, 12, 6."""
    n, p, k = 4, 2, 2.0
    k1, k2, k3 = 8.0, 12.0, 6.0
    x1, x2, x3, x4 = x
    mu = T ** (n + p) / (T - t) ** (n + p)
    a1 = (n + p) / (T - t)
    a2 = (n + p) * (n + p + 1) / (T - t) ** 2
    a3 = (n + p) * (n + p + 1) * (n + p + 2) / (T - t) ** 3
    a4 = (n + p) * (n + p + 1) * (n + p + 2) * (n + p + 3) / (T - t) ** 4
    w1 = mu * x1
    w2 = mu * (a1 * x1 + x2)
    w3 = mu * (a2 * x1 + 2 * a1 * x2 + x3)
    w4 = mu * (a3 * x1 + 3 * a2 * x2 + 3 * a1 * x3 + x4)
    L0 = mu * (a4 * x1 + 4 * a3 * x2 + 6 * a2 * x3 + 4 * a1 * x4)
    L1 = k1 * w2 + k2 * w3 + k3 * w4
    z = w4 + k1 * w1 + k2 * w2 + k3 * w3
    return 2 * x3 + 2 * x4 - (L0 + L1 + k * z) / mu


@pytest.mark.slow
def test_song2017_matches_appendix_c(d1):
    song = design(A=A, B=B, omega=Ball(1.0), gamma0=0.0856, law='song2017')
    assert (song.gamma0, song.T, song.T_c) == (d1.gamma0, d1.T, d1.T_c)   # the same design
    law = make_law(song)
    assert law.name == 'song2017' and not law.saturated
    rng = np.random.default_rng(2)
    for t in (0.0, 10.0, 40.0, 63.0, 63.7):
        x = rng.standard_normal(4)
        assert law(t, x)[1][0] == pytest.approx(song_appendix_c(t, x, d1.T), rel=1e-12)


def test_with_law_equals_a_fresh_design_of_the_other_law(d1):
    # Reference: the design built from the spec with the other law (what `ptstab reproduce`
    # did before it moved the xie_zhou design to song2017 with Design.with_law).
    fresh = design(A=A, B=B, omega=Ball(1.0), gamma0=d1.spec.gamma0, law='song2017')
    moved = d1.with_law('song2017')
    assert moved.law == moved.spec.law == 'song2017' and d1.law == 'xie_zhou'
    assert moved.spec.to_dict() == fresh.spec.to_dict()
    for key in ('gamma0', 'delta_c', 'T_f', 'T', 'T_c', 'gamma_c', 'schedule'):
        assert getattr(moved, key) == getattr(fresh, key), key
    assert np.array_equal(moved.run_table.coefs, fresh.run_table.coefs)
    rng = np.random.default_rng(3)
    for name, a, b in (('song2017', moved, fresh), ('xie_zhou', moved.with_law('xie_zhou'), d1)):
        law_a, law_b = make_law(a), make_law(b)
        assert law_a.name == law_b.name == name
        for t in (0.0, 10.0, 40.0, 63.0, 63.7):
            x = rng.standard_normal(4)
            assert np.array_equal(law_a(t, x)[1], law_b(t, x)[1]), (name, t)
    # A law on another design (zhou2020: its own P0) is designed anew, and the check of the
    # plant runs for the moved law as for a fresh design.
    di = {'A': [[0.0, 1.0], [0.0, 0.0]], 'B': [[0.0], [1.0]], 'omega': Ball(1.0)}
    zhou = design(**di).with_law('zhou2020')
    assert zhou.T_f == design(**di, law='zhou2020').T_f != design(**di).T_f
    A2 = np.array([[0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, -1, 0.0]])
    B2 = np.array([[0, 0], [1, 0], [0, 0], [0, 1.0]])
    with pytest.raises(DesignError, match='song2017 applies to single-input'):
        design(A=A2, B=B2, omega=Ball(1.0)).with_law('song2017')


@pytest.mark.parametrize('name', ['xie_zhou', 'song2017', 'zhou2020', 'two_input'])
def test_gains_at_many_times_equal_the_law_per_call(d1, name):
    # Reference: the law called at each (t, x) on its own (the table's bisection and scalar
    # basis, Song's command()); Law.gains + inputs_many (one basis evaluation for all t, as
    # the offline integrator uses them) must give the same (u, U) to rounding, at times before
    # 0, on the schedule, at T_c and after T.
    if name == 'zhou2020':
        d = design(A=np.array([[0.0, 1.0], [-4.0, 0.0]]), B=np.array([[0.0], [1.0]]),
                   omega=Ball(1.0), law='zhou2020')
    elif name == 'two_input':
        # two double integrators, a rotated pair between them: two inputs
        Q = np.linalg.qr(np.random.default_rng(1).standard_normal((4, 4)))[0]
        A2 = np.diag([1.0, 0.0, 1.0], 1)
        B2 = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
        d = design(A=Q @ A2 @ Q.T, B=Q @ B2, omega=Ball(1.0))
    else:
        d = d1 if name == 'xie_zhou' else d1.with_law('song2017')
    law = make_law(d)
    rng = np.random.default_rng(5)
    ts = np.concatenate([[-1.0, 0.0, d.T_c, d.T, d.T + 3.0], rng.uniform(0.0, d.T, 300)])
    X = 3.0 * rng.standard_normal((ts.size, d.n))
    G = law.gains(ts)
    assert G.shape == (ts.size, d.m, d.n)
    u, U = law.inputs_many(G, X)
    for k, (t, x) in enumerate(zip(ts, X)):
        u1, U1 = law(t, x)
        size = abs(law.scale) * (np.abs(G[k]) @ np.abs(x))
        assert np.all(np.abs(U[k] - U1) <= 1e-14 * size), (t, U[k], U1)
        assert np.all(np.abs(u[k] - u1) <= 1e-14 * size), (t, u[k], u1)
    if law.saturated:
        assert np.max(np.abs(u)) <= d.system.u_max and np.max(np.abs(U)) > d.system.u_max


def test_song2017_refused_outside_controller_form():
    A2 = np.array([[0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, -1, 0.0]])
    B2 = np.array([[0, 0], [1, 0], [0, 0], [0, 1.0]])
    with pytest.raises(
        DesignError, match='song2017 applies to single-input systems in controller canonical form'
    ):
        design(A=A2, B=B2, omega=Ball(1.0), law='song2017')


@pytest.mark.parametrize('name', LAWS)
def test_every_law_name_gives_its_law(name):
    """make_law gives the class the design's law names, with the eta asked for."""
    d = design(A=[[0.0, 1.0], [0.0, 0.0]], B=[[0.0], [1.0]], omega=Ball(1.0), law=name)
    law = make_law(d, 2.0)
    assert d.law == law.name == name and law.eta == 2.0
    u, U = law(1.0, np.array([0.3, -0.2]))
    assert np.all(np.isfinite(U)) and np.array_equal(
        u, np.clip(U, -1.0, 1.0) if law.saturated else U
    )


def test_status_evaluator_matches_design(d1):
    from ptstab_ros.core.laws import StatusEvaluator
    ev = StatusEvaluator(d1)
    rng = np.random.default_rng(4)
    for t in (-1.0, 0.0, 3.0, 40.0, 63.5, 63.8, 70.0):
        x = rng.standard_normal(4)
        g, V = ev(t, x)
        assert g == pytest.approx(d1.gamma_bar(t), rel=1e-12)
        assert V == pytest.approx(
            8 * d1.gamma_bar(t) * x @ P_exact(d1.gamma_bar(t)) @ x, rel=1e-10
        )


@pytest.mark.parametrize('name', LAWS)
def test_step_evaluator_equals_law_and_status(name):
    """
    The controller's step (law, then status at its t) gives what the law and the status give.

    Reference: the two separate evaluations (the ones check and replay recompute); the table
    laws' fused path, song2017 the two calls. Times before 0, in the schedule, at and after T_c
    and T; a two-input plant for the table laws.
    """
    from ptstab_ros.core.laws import StatusEvaluator, StepEvaluator
    if name == 'song2017':
        plant = {'A': [[0.0, 1.0], [0.0, 0.0]], 'B': [[0.0], [1.0]]}
    else:   # two oscillators, two inputs (zhou2020 needs eigenvalues on the imaginary axis)
        plant = {'A': [[0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 2.0],
                       [0.0, 0.0, -2.0, 0.0]],
                 'B': [[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.3, 1.0]]}
    d = design(**plant, omega=Ball(1.0), law=name)
    law, status = make_law(d, 1.5), StatusEvaluator(d)
    step = StepEvaluator(law, status)
    assert (step._table_law is not None) == (name != 'song2017')   # the fused path
    rng = np.random.default_rng(7)
    times = [-1.0, 0.0, 1e-9, d.T_c - 1e-6, d.T_c, d.T, d.T + 5.0]
    times += list(rng.uniform(0.0, d.T_c, 200))
    for t in times:
        x = rng.standard_normal(d.n) * 10.0 ** rng.uniform(-3, 1)
        u, U = step(t, x)
        gamma, V = step.status(x)
        u_ref, U_ref = law(t, x)
        gamma_ref, V_ref = status(t, x)
        np.testing.assert_allclose(U, U_ref, rtol=1e-13, atol=1e-15 * np.abs(U_ref).max())
        np.testing.assert_allclose(u, u_ref, rtol=1e-13, atol=1e-15 * np.abs(u_ref).max())
        assert gamma == pytest.approx(gamma_ref, rel=1e-14)
        assert V == pytest.approx(V_ref, rel=1e-13)
