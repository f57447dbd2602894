# SPDX-License-Identifier: Apache-2.0
"""
The certificate (ptstab_ros.core.certificate) against closed forms, precision and brute force.

Closed forms, 50-digit arithmetic and brute force (sampled runs from the boundary of Omega).
"""
import math
import sys

import mpmath as mp
import numpy as np
from ptstab_ros.core import certificate as C
from ptstab_ros.core.constants import RUN_PIECE_WIDTH
from ptstab_ros.core.design import Ball, Design, DesignSpec
from ptstab_ros.core.system import DesignError, zoh
import pytest
from scipy.integrate import quad

A = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -2, -2.0]])
B = np.array([[0.0], [0.0], [0.0], [1.0]])


@pytest.fixture(scope='module')
def paper():
    return Design(DesignSpec(A=A, B=B, omega=Ball(1.0), eta=5.0))


@pytest.fixture(scope='module')
def at10ms():
    """Return the paper example certified at dt = 10 ms (T_c and eta chosen for the rate)."""
    return C.certified_design(DesignSpec(A=A, B=B, omega=Ball(1.0), eta=5.0), 0.01)


@pytest.mark.slow
def test_schedule_integral_against_quadrature_of_gamma(paper):
    # Reference: int_0^t gamma(s) ds by adaptive quadrature of the schedule itself.
    for t in (10.0, 40.0, 60.0, 63.5):
        ref = quad(paper.gamma_of_t, 0.0, t, limit=200, epsabs=0, epsrel=1e-11)[0]
        got = paper.T / paper.T_f * C._psi_log_integral(paper, paper.gamma_of_t(t))[0]
        assert got == pytest.approx(ref, rel=1e-7)


@pytest.mark.slow
def test_reciprocal_schedule_integral_closed_form():
    # Reference: gamma(t) = T gamma0/(T - t) gives int_0^t gamma = T gamma0 ln(T/(T - t)).
    d = Design(DesignSpec(A=A, B=B, schedule='reciprocal'))
    _, bound = C._eps_decay(d, d.T)
    for t in (5.0, 50.0, 100.0):
        got = d.T / bound * C._psi_log_integral(d, d.gamma_of_t(t))[0]
        assert got == pytest.approx(d.T * d.gamma0 * math.log(d.T / (d.T - t)), rel=1e-12)


def test_continuous_bound_is_the_proof_inequality_chain(paper):
    # Reference: the chain of the proof evaluated here with plain eigvalsh at moderate gamma.
    gc = paper.gamma_c
    eps = 1 - paper.T_f / paper.T
    integral = quad(paper.gamma_of_t, 0.0, paper.T_c, limit=400, epsrel=1e-11)[0]
    P0, Pc = paper.ple.P(paper.gamma0), paper.ple.P(gc)
    pre = paper.gamma0 * np.linalg.eigvalsh(P0)[-1] / (gc * np.linalg.eigvalsh(Pc)[0])
    at_tc = math.sqrt(pre * math.exp(-eps * integral))
    at_t = at_tc * math.exp(-0.5 * gc * (paper.T - paper.T_c))
    got_tc, got_t = C.continuous_bound(paper, gc)
    assert got_tc[0] == pytest.approx(at_tc, rel=1e-6)
    assert got_t[0] == pytest.approx(at_t, rel=1e-6)


def _mp_rho(design, seq, k, eta, nxt=None):
    """
    Return the max over the sector's vertices of lambda_max(V_next, V_now).

    In 50-digit arithmetic, from the sequence's Lyapunov matrices P_k = G_k^T Ps_k G_k formed
    at 50 digits in system coordinates, the controller's gains K_k and the exact ZOH plant
    (mpmath's expm): none of the certificate's frame products.
    """
    mp.mp.dps = 50
    nxt = k + 1 if nxt is None else nxt
    n = design.n
    A_, B_ = mp.matrix(design.normalized.A.tolist()), mp.matrix(design.normalized.B.tolist())
    E = mp.zeros(n + 1, n + 1)
    for i in range(n):
        for j in range(n):
            E[i, j] = A_[i, j]
        E[i, n] = B_[i, 0]
    F = mp.expm(E * mp.mpf(seq.dt))
    Phi, Gam = F[:n, :n], F[:n, n]

    def P_mp(j):
        G = mp.matrix(seq.frame_map(j).tolist())
        return G.T * mp.matrix(seq.Ps[j].tolist()) * G
    Pm0, Pm1 = P_mp(k), P_mp(nxt)
    g = seq.gamma
    Km = mp.matrix(seq.K[k].tolist())
    kk = (Km * mp.inverse(Pm0) * Km.T)[0, 0]
    s = mp.sqrt(4 * kk / (2 * n * mp.mpf(g[k])))
    lo = min(mp.mpf(0.5), 1 / s)
    best = mp.mpf(-1)
    for a in (lo, mp.mpf(0.5) + eta):
        M = Phi - Gam * a * Km
        N = mp.mpf(g[nxt]) * M.T * Pm1 * M
        W = mp.mpf(g[k]) * Pm0
        L = mp.cholesky(W)
        Li = mp.inverse(L)
        E = mp.eigsy(Li * N * Li.T, eigvals_only=True)
        best = max(best, max(E))
    return float(best)


@pytest.mark.slow
@pytest.mark.parametrize('dt,eta', [(0.01, 0.0), (0.001, 5.0)])
def test_per_sample_factor_against_50_digit_arithmetic(paper, dt, eta):
    # Reference: the same generalized eigenvalue problem solved in mpmath at 50 digits.
    seq = C.sampled_sequence(paper, dt)
    rho = seq.factors(eta)
    gam = seq.gamma
    picks = [0, int(np.searchsorted(gam, 1.0)), int(np.searchsorted(gam, 3.5))]
    for k in picks:
        ref = _mp_rho(paper, seq, k, eta)
        assert rho[k] >= ref, (k, rho[k], ref)   # the allowance keeps the factor safe
        assert rho[k] - ref <= 1e-10, (k, rho[k], ref)   # and costs little


def test_sector_vertices_bound_the_saturated_loop(paper):
    # Reference: brute force on the boundary of E(gamma_k), the actual saturated input.
    dt, eta = 0.005, 5.0
    seq = C.sampled_sequence(paper, dt)
    rho = seq.factors(eta)
    Phi, Gam = zoh(paper.normalized.A, paper.normalized.B, dt)
    rng = np.random.default_rng(3)
    g, K = seq.gamma, seq.K
    n = paper.n
    for k in (0, 3000, 9000, int(np.searchsorted(seq.gamma, 5.0))):
        P = {k: seq.P_system(k), k + 1: seq.P_system(k + 1)}
        Z = rng.standard_normal((4000, n))
        L = np.linalg.cholesky(2 * n * g[k] * P[k] / 4.0)
        X = np.linalg.solve(L.T, Z.T).T / np.linalg.norm(Z, axis=1)[:, None]   # V_k = 4
        scale = rng.uniform(0.05, 1.0, (X.shape[0], 1))
        X = X * scale
        u = np.clip(-(0.5 + eta) * X @ K[k].T, -1.0, 1.0)
        Xn = X @ Phi.T + u @ Gam.T
        Vk = 2 * n * g[k] * np.einsum('pi,ij,pj->p', X, P[k], X)
        Vn = 2 * n * g[k + 1] * np.einsum('pi,ij,pj->p', Xn, P[k + 1], Xn)
        assert np.all(Vn <= rho[k] * Vk * (1 + 1e-12))
        assert np.max(Vn / Vk) > rho[k] - 0.5 * (1 - rho[k]) - 1e-3   # and it is not loose


def test_factors_nested_in_eta(paper):
    # The boxes [lo, 1/2 + eta] are nested: a larger eta never certifies more.
    seq = C.sampled_sequence(paper, 0.01)
    previous = None
    for eta in (0.0, 0.5, 2.0, 5.0):
        rho = seq.factors(eta)
        if previous is not None:
            assert np.all(rho >= previous * (1 - 1e-15))
        previous = rho


@pytest.mark.slow
def test_retimed_equals_a_fresh_design(paper):
    # Reference: Design built from the spec with the same T, T_c and eta.
    again = paper.retimed(70.0, 69.5, 1.0)
    fresh = Design(DesignSpec(A=A, B=B, omega=Ball(1.0), eta=1.0, T=70.0, T_c=69.5))
    assert np.array_equal(again.run_table.coefs, fresh.run_table.coefs)
    assert again.gamma_c == fresh.gamma_c and again.eta == 1.0
    assert again.spec.to_dict() == fresh.spec.to_dict()


@pytest.mark.slow
def test_retimed_with_the_same_T_fits_only_the_new_last_pieces(paper):
    # Reference: Design built from the spec with the same T and the new T_c, bit for bit. The
    # certificate's choice of T_c (certified_design) retimes with the same T: the pieces above
    # the new T_c come from the base design's table instead of being fitted again.
    calls = []
    copy = paper.retimed(paper.T, paper.T_c)   # a copy whose calls are counted
    fit_row = copy._gain_row
    copy._gain_row = lambda t: calls.append(t) or fit_row(t)
    for T_c in (paper.T_c - 0.04, paper.T_c - 1.0):
        calls.clear()
        again = copy.retimed(paper.T, T_c)
        fresh = Design(DesignSpec(A=A, B=B, omega=Ball(1.0), eta=5.0, T=paper.T, T_c=T_c))
        assert again.run_table.breaks == fresh.run_table.breaks
        assert np.array_equal(again.run_table.coefs, fresh.run_table.coefs)
        assert np.array_equal(again.P_table.coefs, fresh.P_table.coefs)
        assert np.array_equal(again.K_c, fresh.K_c) and again.gamma_c == fresh.gamma_c
        # Only rows of the new last piece, [ln(T - T_c), the lowest break of the grid laid
        # from ln T down in steps of RUN_PIECE_WIDTH above it], and the row at T_c.
        lo, hi = math.log(paper.T - T_c), math.log(paper.T)
        w = RUN_PIECE_WIDTH
        top = hi - (math.ceil((hi - lo) / w - 1e-9) - 1) * w
        assert calls and all(math.log(paper.T - t) <= top + 1e-12 for t in calls), calls
        assert len(calls) < fresh.run_table.segments * (fresh.run_table.degree + 1) / 2


@pytest.mark.slow
def test_a_deferred_table_is_built_on_first_use_and_equals_the_eager_one(paper):
    # Reference: the eager Design of the same spec (and retimed copy), bit for bit. The
    # certificate defers the tables of the designs it searches from; the one it returns has
    # its table built before it is returned.
    design_module = sys.modules[Design.__module__]   # the package's `design` is the function
    phases = []
    design_module.progress_hook = phases.append
    try:
        lazy = Design(DesignSpec(A=A, B=B, omega=Ball(1.0), eta=5.0), defer_table=True)
        assert lazy._run is None and not any('run-stage table' in p for p in phases)
        assert np.array_equal(lazy.run_table.coefs, paper.run_table.coefs)
        assert np.array_equal(lazy.P_table.coefs, paper.P_table.coefs)
        assert np.array_equal(lazy.K_c, paper.K_c)
        assert sum('run-stage table' in p for p in phases) == 1
        again = lazy.retimed(70.0, 69.5, 1.0, defer_table=True)
        assert again._run is None
        eager = paper.retimed(70.0, 69.5, 1.0)
        assert np.array_equal(again.run_table.coefs, eager.run_table.coefs)
    finally:
        design_module.progress_hook = None
    d, _ = C.certified_design(DesignSpec(A=A, B=B, omega=Ball(1.0), eta=5.0), 0.0, 1e-6)
    assert d._run is not None


def _sampled_runs(design, X0, dt, t_end):
    """Batched ZOH runs of the law (independent of the certificate code): V at every sample."""
    from ptstab_ros.core.laws import make_law
    law = make_law(design)
    Phi, Gam = zoh(design.system.A, design.system.B, dt)
    dt_ns = round(dt * 1e9)
    steps = int(round(t_end / dt))
    X = X0.copy()
    V = np.empty((steps + 1, X.shape[0]))
    c = (0.5 + law.eta) * design.system.u_max
    for k in range(steps + 1):
        t = k * dt_ns * 1e-9
        V[k] = (2 * design.n * design.gamma_bar(t)
                * np.einsum('pi,ij,pj->p', X, design.P_bar(t), X))
        u = np.clip(-c * X @ law.gain(t).T, -design.system.u_max, design.system.u_max)
        if k < steps:
            X = X @ Phi.T + u @ Gam.T
    return V, X


@pytest.mark.slow
def test_brute_force_runs_from_the_boundary_stay_under_the_envelope(at10ms):
    # Reference: 64 sampled runs from the boundary of Omega (the touching point and random
    # directions): V(t_k) <= the certified envelope at every sample, ||x(T)|| <= epsilon.
    from ptstab_ros.core.conservatism import boundary_directions
    d, cert = at10ms
    X0 = boundary_directions(d, 64, seed=5) * d.spec.omega.D
    V, XT = _sampled_runs(d, X0, cert.sample_time, d.T)
    ts = np.arange(V.shape[0]) * cert.sample_time
    bound = np.array([cert.V_bound(ts, v0) for v0 in V[0]]).T
    assert np.all(V <= bound * (1 + 1e-9))
    ratio = np.linalg.norm(XT, axis=1) / np.linalg.norm(X0, axis=1)
    assert ratio.max() <= cert.epsilon_certified
    assert cert.omega_level <= 4.0 * (1 + 1e-12)


@pytest.mark.slow
def test_epsilon_target_chooses_T_c_then_the_smallest_integer_T():
    spec = DesignSpec(A=A, B=B, omega=Ball(1.0), eta=0.0)
    d, cert = C.certified_design(spec, 0.02, 1e-5)
    assert cert.epsilon_certified <= 1e-5 and d.T == math.floor(d.T) and d.T > 64
    # T - 1 cannot meet it: an explicit T one below is refused and names T.
    with pytest.raises(DesignError, match=rf'epsilon = 1e-05 needs T >= {d.T:g} s'):
        C.certified_design(DesignSpec(A=A, B=B, omega=Ball(1.0), eta=0.0, T=d.T - 1), 0.02,
                           1e-5)


@pytest.mark.slow
def test_impossible_eta_names_what_would_work():
    spec = DesignSpec(A=A, B=B, omega=Ball(1.0), eta=5.0, T=64.0)
    with pytest.raises(DesignError, match=r'needs T >= \d+ s') as err:
        C.certified_design(spec, 0.02, 1e-6, eta=5.0)
    assert '\n' not in str(err.value)


def test_eta_chosen_is_certified_and_nested(at10ms):
    d, cert = at10ms
    assert 0 <= d.eta <= cert.eta_max
    # every eta of the certified range keeps a verified decrease with this T_c
    seq = C.sampled_sequence(d, cert.sample_time)
    for eta in (0.0, 0.5 * cert.eta_max, cert.eta_max):
        assert not isinstance(C._evaluate(d, seq, eta), str)


@pytest.mark.slow
def test_continuous_epsilon_chooses_a_later_truncation(paper):
    d, cert = C.certified_design(DesignSpec(A=A, B=B, omega=Ball(1.0)), 0.0, 1e-6)
    assert cert.epsilon_certified <= 1e-6 * (1 + 1e-6)
    assert d.T == paper.T and d.T_c > paper.T_c
    # Reference: the bound at a slightly earlier truncation misses epsilon (smallest T_c).
    earlier = C.continuous_bound(d, d.gamma_c * 0.99)[1][0]
    assert earlier > 1e-6


@pytest.mark.slow
def test_bad_requests():
    spec = DesignSpec(A=A, B=B)
    with pytest.raises(DesignError, match='epsilon must satisfy'):
        C.certified_design(spec, 0.0, 2.0)
    with pytest.raises(DesignError, match='sample_time must be'):
        C.certified_design(spec, -1.0)
    with pytest.raises(DesignError, match='law xie_zhou'):
        C.certify(Design(DesignSpec(A=A, B=B, law='song2017')), 0.0)


def test_a_gamma0_chosen_too_close_to_the_level_is_lowered_by_the_verified_excess(monkeypatch):
    # Without its margin, gamma0 puts the double level of Omega at 4 exactly; the verified
    # level (40-digit factor of P(gamma0), its rounding allowance) is then above 4, and
    # certified_design lowers the automatic gamma0 by four times that excess.
    import importlib
    design_module = importlib.import_module('ptstab_ros.core.design')
    spec = DesignSpec(A=A, B=B, omega=Ball(1.0), eta=5.0)
    monkeypatch.setattr(design_module, 'GAMMA0_LEVEL_MARGIN', 0.0)
    unlowered = Design(spec).gamma0
    with pytest.raises(C.LevelExcess) as err:
        C.certify_continuous(Design(spec))
    excess = err.value.level / C.LEVEL - 1.0
    assert 0.0 < excess < 1e-6
    design, cert = C.certified_design(spec)
    assert cert.omega_level <= C.LEVEL
    assert unlowered * (1 - 5 * excess - 1e-9) < design.gamma0 < unlowered
    # A gamma0 the user gave is certified as it is, or refused with what to do.
    with pytest.raises(DesignError, match='choose a smaller gamma0'):
        C.certified_design(DesignSpec(A=A, B=B, omega=Ball(1.0), eta=5.0, gamma0=unlowered))


def test_the_forms_of_blocks_are_those_of_all_pairs_at_once(paper, monkeypatch):
    # _forms splits the sample pairs into blocks of FORMS_BLOCK: the same arithmetic per pair,
    # so the same bits as one block of every pair (and so the same certificate).
    seq = C.sampled_sequence(paper, 0.05)
    now, nxt = np.arange(seq.ts.size - 1), np.arange(1, seq.ts.size)
    whole = C._block_forms(seq, now, nxt)
    monkeypatch.setattr(C, 'FORMS_BLOCK', 97)   # not a divisor of the 1280 pairs
    assert now.size % 97 and now.size > 97
    blocks = C._forms(seq, now, nxt)
    assert len(blocks) == len(whole) and blocks[-1] == whole[-1] == paper.n
    for got, want in zip(blocks[:-1], whole[:-1]):
        assert got.shape == want.shape and np.array_equal(got, want)


def test_the_tables_many_points_evaluation_is_each_points():
    # PiecewiseChebyshev.many (per piece, one basis and one matrix product) against __call__
    # at each point (its own recurrence and dot product): the same polynomial to a few ulps,
    # at unsorted points of several pieces, outside the range (clamped) and in a 2-d array.
    from ptstab_ros.core.chebyshev import PiecewiseChebyshev
    rng = np.random.default_rng(3)
    table = PiecewiseChebyshev.fit(lambda s: np.array([np.sin(3 * s), np.exp(s), s ** 5]),
                                   -1.0, 2.0, degree=12, tol=1e-13)
    assert table.segments >= 3
    s = np.concatenate([rng.uniform(-1.5, 2.5, 500), table.breaks])
    got = table.many(s)
    want = np.array([table(v) for v in s])
    assert got.shape == want.shape == (s.size, 3)
    tol = 8 * np.finfo(float).eps * np.max(np.abs(want), axis=0)
    assert np.all(np.abs(got - want) <= tol)
    square = table.many(s[:504].reshape(24, 21))
    assert square.shape == (24, 21, 3)
    assert np.all(np.abs(square.reshape(-1, 3) - want[:504]) <= tol)
