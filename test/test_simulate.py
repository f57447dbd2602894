# SPDX-License-Identifier: Apache-2.0
"""Offline closed loop: the paper's claims on its example and on systems beyond it."""
import numpy as np
from paper_reference import A, B
from ptstab_ros.core.design import Ball, design, Ellipsoid
from ptstab_ros.core.simulate import simulate, zoh
import pytest

X0 = 0.5 * np.array([1.0, -1.0, 1.0, -1.0])


@pytest.fixture(scope='module')
def paper_sim():
    d = design(A=A, B=B, omega=Ball(1.0), gamma0=0.0856)
    return d, simulate(d, X0)


@pytest.mark.slow
def test_paper_example_claims(paper_sim):
    d, r = paper_sim
    assert np.all(np.abs(r.u) <= 1.0)
    m = r.metrics
    assert m['x_norm_T_rel'] <= 1e-8                       # converged at T
    before = r.t < d.T
    assert np.all(np.linalg.norm(r.x[before], axis=1) > 0)  # exact: not zero before T
    after = r.t >= d.T_c
    norms = np.linalg.norm(r.x[after], axis=1)
    assert np.all(np.isfinite(norms)) and norms[-1] < norms[0]


@pytest.mark.slow
def test_sampled_loop_agrees_with_continuous(paper_sim):
    d, r = paper_sim
    s = simulate(d, X0, dt=1e-3)
    assert s.metrics['E_u'] == pytest.approx(r.metrics['E_u'], rel=1e-2)
    assert s.metrics['u_max'] == pytest.approx(r.metrics['u_max'], rel=1e-2)
    assert s.metrics['x_norm_T_rel'] <= 1e-8


@pytest.mark.slow
def test_coarse_sampling_is_flagged_by_the_spectral_radius(paper_sim):
    """Check that the radius of the frozen-gain loop predicts which sampled runs converge."""
    d, _ = paper_sim
    assert d.eta == 5.0
    assert d.sampled_spectral_radius(1e-3) < 1.0 < d.sampled_spectral_radius(2e-3)
    bad = simulate(d, X0, dt=2e-3)
    assert bad.metrics['x_norm_T_rel'] > 1e-6           # radius > 1: no convergence
    # eta = 0: a smaller frozen gain, stable at 10 ms (radius < 1), and the run converges
    assert d.sampled_spectral_radius(1e-2, eta=0.0) < 1.0 and d.max_sample_time(0.0) > 1e-2
    good = simulate(d, X0, dt=1e-2, eta=0.0)
    assert good.metrics['x_norm_T_rel'] <= 1e-8 and np.all(np.abs(good.u) <= 1.0)
    assert np.linalg.norm(good.x[-1]) < np.linalg.norm(good.x[np.argmin(abs(good.t - d.T_c))])


def test_zoh_exact_for_double_integrator():
    Ad, Bd = zoh(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), 0.1)
    assert np.allclose(Ad, [[1.0, 0.1], [0.0, 1.0]]) and np.allclose(Bd, [[0.005], [0.1]])


def transformed_paper(seed=5):
    rng = np.random.default_rng(seed)
    U, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    V, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    S = U @ np.diag(np.logspace(0, -2, 4)) @ V
    return S @ A @ np.linalg.inv(S), S @ B, S @ X0


SYSTEMS = {
    'double_integrator': (
        np.array([[0, 1], [0, 0.0]]),
        np.array([[0], [1.0]]),
        np.array([1.0, -0.5]),
        ['xie_zhou', 'zhou2020'],
    ),
    'harmonic_oscillator': (
        np.array([[0, 1], [-4, 0.0]]),
        np.array([[0], [1.0]]),
        np.array([0.6, 0.5]),
        ['xie_zhou', 'zhou2020'],
    ),
    'two_input': (
        np.array([[0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, -1, 0.0]]),
        np.array([[0, 0], [1, 0], [0, 0], [0, 1.0]]),
        np.array([0.5, 0.3, -0.4, 0.2]),
        ['xie_zhou'],
    ),
    'stable_real_pole': (
        np.array([[-1, 1, 0], [0, 0, 1], [0, 0, 0.0]]),
        np.array([[0], [0], [1.0]]),
        np.array([0.5, -0.5, 0.5]),
        ['xie_zhou'],
    ),
    'transformed_paper': (*transformed_paper(), ['xie_zhou']),
}


@pytest.mark.slow
@pytest.mark.parametrize('name', sorted(SYSTEMS))
def test_beyond_the_paper_converges_by_T(name):
    Am, Bm, x0, laws = SYSTEMS[name]
    omega = Ball(1.0) if name != 'transformed_paper' else Ball(float(np.linalg.norm(x0)))
    for law in laws:
        d = design(A=Am, B=Bm, omega=omega, law=law)
        r = simulate(d, x0)
        assert np.all(np.abs(r.u) <= 1.0 + 1e-15), (name, law)
        assert r.metrics['x_norm_T_rel'] <= 1e-5, (name, law, r.metrics)
        assert r.metrics['min_x_norm_before_T'] > 0


@pytest.mark.slow
def test_ellipsoid_initial_set_other_than_a_ball():
    Q = np.diag([1.0, 4.0, 9.0, 16.0])
    d = design(A=A, B=B, omega=Ellipsoid(Q))
    x0 = np.array([0.0, 0.0, 0.0, 0.25])      # on the boundary x^T Q x = 1
    r = simulate(d, x0)
    assert r.metrics['x_norm_T_rel'] <= 1e-8 and np.all(np.abs(r.u) <= 1.0)


@pytest.mark.parametrize('law', ['xie_zhou', 'song2017'])
def test_batched_integrator_is_scipys_dop853(paper_sim, law):
    # Reference: scipy's own DOP853 (solve_ivp, method='DOP853') on dx/dt = A x + B u(t, x).
    # simulate's integrator is the same method with the gains of a step taken in one call.
    # (1) With gain rows that are the same numbers on both sides (Law.gains at one t at a
    # time), every step and the dense output are bit for bit scipy's: the stepping is the
    # same; (2) with the batched rows against the law called per stage (its own table
    # lookup), the solutions agree to the integration tolerance. On a piece with saturation
    # (t in [0, 8]) and one across T_c.
    from scipy.integrate import solve_ivp
    from ptstab_ros.core.laws import make_law
    from ptstab_ros.core.dop853 import ClosedLoopDOP853
    d = paper_sim[0] if law == 'xie_zhou' else paper_sim[0].with_law('song2017')
    f = make_law(d)
    A_, B_ = d.system.A, d.system.B

    def row(t):
        return f.gains(np.array([t]))[0]

    class RowByRow:
        scale, u_max, saturated = f.scale, f.u_max, f.saturated

        @staticmethod
        def gains(ts):
            return np.array([row(t) for t in ts])

    def same_rows(t, y):
        u = f.scale * (row(t) @ y)
        if f.saturated:
            u = np.minimum(np.maximum(u, -f.u_max), f.u_max)
        return A_ @ y + B_ @ u
    for (a, b), x in (((0.0, 8.0), 4 * X0), ((d.T_c - 2.0, d.T_c + 0.1), 1e-6 * X0)):
        opts = {'rtol': 1e-10, 'atol': 1e-13 * np.linalg.norm(x), 'dense_output': True}
        grid = np.linspace(a, b, 97)
        same = solve_ivp(same_rows, (a, b), x, method=ClosedLoopDOP853,
                         closed_loop=(A_, B_, RowByRow), **opts)
        ref = solve_ivp(same_rows, (a, b), x, method='DOP853', **opts)
        assert same.success and ref.t.size > 20
        assert np.array_equal(same.t, ref.t) and np.array_equal(same.y, ref.y)
        assert np.array_equal(same.sol(grid), ref.sol(grid))
        new = solve_ivp(same_rows, (a, b), x, method=ClosedLoopDOP853,
                        closed_loop=(A_, B_, f), **opts)
        per_call = solve_ivp(lambda t, y: A_ @ y + B_ @ f(t, y)[0], (a, b), x,
                             method='DOP853', **opts)
        scale = np.max(np.abs(per_call.sol(grid)))
        assert np.max(np.abs(new.sol(grid) - per_call.sol(grid))) <= 1e-9 * scale
    if law == 'xie_zhou':
        assert np.max(np.abs(f(0.0, 4 * X0)[1])) > 1.0   # the first piece saturates


def test_batched_and_per_stage_runs_agree():
    # Reference: simulate(batched=False), scipy's solve_ivp with DOP853 and the law per stage.
    # The batched run steps the same method itself and forms the dense output only where
    # output samples fall: as many samples (step ends and the uniform grid) and the same
    # metrics, on a saturating start of a two-input plant and on the paper example with Song
    # et al.'s law.
    Q = np.linalg.qr(np.random.default_rng(3).standard_normal((4, 4)))[0]
    A2 = np.diag([1.0, 0.0, 1.0], 1)
    B2 = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    two = design(A=Q @ A2 @ Q.T, B=Q @ B2, omega=Ball(3.0))
    paper = design(A=A, B=B, omega=Ball(1.0), gamma0=0.0856).with_law('song2017')
    from ptstab_ros.core.laws import make_law
    k0 = make_law(two).gain(0.0)[0]
    for d, x0 in ((two, 3.0 * k0 / np.linalg.norm(k0)), (paper, X0)):
        new, ref = simulate(d, x0), simulate(d, x0, batched=False)
        assert abs(new.t.size - ref.t.size) <= 0.01 * ref.t.size
        # the metrics are maxima and trapezoid sums over the samples, whose step ends differ
        # between the runs: 1e-6, the trapezoid rule's own error at the kinks of saturation
        for key in ('u_max', 'E_u', 'U_max', 'E_U', 'x_norm_T_rel'):
            assert new.metrics[key] == pytest.approx(ref.metrics[key], rel=1e-6), key
        if d is two:
            assert new.metrics['time_saturated'] > 0
