# SPDX-License-Identifier: Apache-2.0
"""
The certificate on plants in general coordinates, against the paper's equations at 80 digits.

Reference (independent of ptstab_ros.core): P(gamma) of Theorem 1 from the nested Lyapunov
equations solved in Kronecker form at 80 digits (test/mp_reference.py, P = Y - X), its
extreme eigenvalues by mpmath's symmetric eigensolver, the exact ZOH plant by mpmath's expm
and the frozen loop's factor rho_c as the largest generalized eigenvalue over the sector's
vertices. The plants (test/general_plants.py) are A = S J S^-1 with cond(S) from 10 to 1e3,
n = 3..8, m = 1..3, Jordan blocks on the imaginary axis included, and issue 20's random5.
Every printed certificate must be >= the exact chain evaluated with the exact quantities.
"""
import math
import re
import subprocess
import sys

import general_plants as GP
import mp_reference as R
import mpmath as mp
import numpy as np
from ptstab_ros.core import certificate as C
from ptstab_ros.core.design import Ball, DesignSpec, Ellipsoid, PointSet
from ptstab_ros.core.system import DesignError
import pytest

DIGITS = 80


def _exact_eigs(design, gamma, digits=DIGITS):
    """(lambda_min, lambda_max) of the exact P(gamma) at `digits` digits."""
    R.DIGITS = digits
    with mp.workdps(digits):
        P = R.P_mp(design.normalized.A, design.normalized.B, gamma)
        ev = sorted(mp.eigsy(P, eigvals_only=True))
        return ev[0], ev[-1], P


def _exact_rho_c(design, P, dt, eta):
    """Largest V_(k+1)/V_k of the frozen loop (gain K_c) with the exact P(gamma_c), level 4."""
    n, m = design.n, design.m
    with mp.workdps(50):
        E = mp.zeros(n + m, n + m)
        A, B = design.normalized.A, design.normalized.B
        for i in range(n):
            for j in range(n):
                E[i, j] = A[i, j]
            for j in range(m):
                E[i, n + j] = B[i, j]
        F = mp.expm(E * mp.mpf(dt))
        Phi, Gam = F[:n, :n], F[:n, n:]
        K = mp.matrix(design.K_c.tolist())
        Pi = mp.inverse(P)
        g = mp.mpf(design.gamma_c)
        lo = []
        for i in range(m):
            s = mp.sqrt(4 * (K[i, :] * Pi * K[i, :].T)[0, 0] / (2 * n * g))
            lo.append(min(mp.mpf(0.5), 1 / s))
        L = mp.cholesky(P)
        Li = mp.inverse(L)
        best = mp.mpf(0)
        for v in range(2 ** m):
            a = [mp.mpf(0.5) + eta if (v >> i) & 1 else lo[i] for i in range(m)]
            M = Phi - Gam * mp.diag(a) * K
            N = Li * M.T * P * M * Li.T
            best = max(best, max(mp.eigsy(0.5 * (N + N.T), eigvals_only=True)))
        return float(best)


def _chain(cert, lmax0, lminc):
    out = math.sqrt(cert.gamma0 * float(lmax0) * cert.decay_factor
                    / (cert.gamma_c * float(lminc)))
    if cert.sample_time == 0:
        out *= math.exp(-0.5 * cert.gamma_c * (cert.T - cert.T_c))
    return out


def _check(design, cert, digits=DIGITS, rho_tol=1e-4):
    lmin0, lmax0, _ = _exact_eigs(design, design.gamma0, digits)
    lminc, lmaxc, Pc = _exact_eigs(design, design.gamma_c, digits)
    assert cert.lambda_max_P0 >= lmax0
    assert cert.lambda_min_Pc <= lminc
    # ... and not loose: the allowances are a few digits of rounding.
    assert cert.lambda_max_P0 <= lmax0 * (1 + 1e-6)
    assert cert.lambda_min_Pc >= lminc * (1 - 1e-6)
    assert cert.epsilon_certified >= _chain(cert, lmax0, lminc)
    if cert.sample_time > 0:
        # ||x(T_c)||/||x(0)|| from the certified envelope of V at the first sample at or after
        # T_c (frozen: gamma_c, the V of the last sample) with the exact extreme eigenvalues.
        ts = C.sample_times(cert.T, cert.sample_time)
        k_c = min(int(np.searchsorted(ts, cert.T_c, side='left')), ts.size - 1)
        exact_tc = math.sqrt(cert.gamma0 * float(lmax0) * math.exp(cert.log_envelope[k_c])
                             / (cert.gamma_c * float(lminc)))
        assert cert.x_Tc_bound >= exact_tc
        assert cert.x_Tc_bound <= exact_tc * (1 + 1e-6)
    assert cert.epsilon_certified == pytest.approx(cert.chain(), rel=1e-12)
    # Continuous: Omega inside E(gamma0) (Theorem 1), level <= 4 enforced. Sampled: the chain's
    # sector is computed on {V_0 <= max(4, omega_level)}, and omega_level exceeds 4 only by
    # the tabulated P_0's allowance (seen: 4 (1 + 6.8e-11) under OpenBLAS's Nehalem kernel).
    assert cert.omega_level <= (4.0 if cert.sample_time == 0 else 4.0 * (1 + 1e-6))
    assert cert.epsilon_certified < 1.0 and cert.x_Tc_bound < 1.0
    if cert.sample_time > 0:
        exact = _exact_rho_c(design, Pc, cert.sample_time, max(cert.eta, cert.eta_max))
        assert cert.rho_c >= exact
        assert cert.rho_c <= exact + rho_tol   # the allowance: at most rho_tol per sample
    return cert


@pytest.mark.slow
@pytest.mark.parametrize('case', GP.CASES, ids=lambda c: '-'.join(c[0]) + f'-m{c[1]}')
def test_certificates_bound_the_exact_chain_in_general_coordinates(case):
    kinds, m, cond, seed = case
    A, B = GP.plant(kinds, m, cond, seed)
    spec = DesignSpec(A=A, B=B, omega=Ball(1.0), eta=5.0)
    for dt, epsilon in ((0.0, None), (0.0, 1e-6), (0.01, None)):
        design, cert = C.certified_design(spec, dt, epsilon)
        _check(design, cert)
        if epsilon is not None:
            assert cert.epsilon_certified <= epsilon


# Single-input plants of 7-10 states in random coordinates: in the double staircase frame the
# rounding of the zero blocks of M A M^-1 is multiplied by gamma^(n - 2) at gamma_c (about
# 1e17 for n = 10), so that frame's unit problem is far from the plant's; the verification
# redoes the staircase at the digits gamma needs. P(gamma_c) in system coordinates has a
# condition number near 1e40 here: the reference runs at 160 digits.
SINGLE_INPUT = [
    (['jordan0', 'osc', 'stable_pair', 'stable', 'stable_pair', 'stable'], 1, 100.0, 42),
    (['zero', 'osc', 'stable_pair', 'stable_pair', 'stable', 'stable'], 1, 10.0, 43),
    (['zero', 'osc', 'stable', 'stable_pair', 'stable'], 1, 100.0, 45),
]


def _single_input_cases():
    # `make test` runs the hardest (n = 10: the largest amplification, 20-50 s of wall time
    # here); the n = 9 and n = 7 plants (10-25 s each) are the xslow tier's (CI runs it).
    for case in SINGLE_INPUT:
        n = sum(map(GP.block_size, case[0]))
        yield pytest.param(case, id=f'n{n}-seed{case[3]}',
                           marks=[] if n == 10 else [pytest.mark.xslow])


@pytest.mark.slow
@pytest.mark.parametrize('case', list(_single_input_cases()))
def test_single_input_plants_certify_against_a_160_digit_reference(case):
    A, B = GP.plant(*case)
    spec = DesignSpec(A=A, B=B, omega=Ball(1.0), eta=5.0)
    for dt in (0.0, 0.01):
        design, cert = C.certified_design(spec, dt)
        # rho_c is that of the tabulated V of the sampled chain, 1.7e-4 and 2.3e-4 above the
        # exact P's for seeds 42 and 43 (1e-4 for the plants above): looser, never below.
        _check(design, cert, digits=160, rho_tol=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize('T_c', [41.95, 41.9, 0.0])
def test_random5_continuous_certificates_bound_the_exact_chain(T_c):
    # The review's cases: T_c = 41.95 printed 1.69e-8 (exact chain 7.9e-6), 41.9 printed
    # 7.36e-8 (exact 1.67e-5); 0: the default truncation.
    A, B = GP.random5()
    design, cert = C.certified_design(DesignSpec(A=A, B=B, omega=Ball(1.0), eta=5.0, T_c=T_c))
    _check(design, cert)


@pytest.mark.slow
@pytest.mark.parametrize('dt', [0.001, 0.002])
def test_random5_is_certified_at_1_and_2_ms(dt):
    # At 1 ms it was refused on rounding noise (quoted rho = 1.00305) although T_c = 41.244
    # certifies; at 2 ms 250 of 1144 high-gamma factors were underestimated.
    A, B = GP.random5()
    design, cert = C.certified_design(DesignSpec(A=A, B=B, omega=Ball(1.0), eta=5.0), dt)
    _check(design, cert)
    assert cert.epsilon_certified < 1e-4


@pytest.mark.slow
@pytest.mark.parametrize('dt', [0.8, 1.0, 2.0])
def test_a_bound_of_one_or_more_is_refused(dt):
    # The paper example at dt = 2 s printed a 'certified' epsilon of 2.38.
    A = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -2, -2.0]])
    B = np.array([[0.0], [0.0], [0.0], [1.0]])
    with pytest.raises(DesignError, match=r'certifies nothing|no sample of the schedule|does not'
                       ) as err:
        C.certified_design(DesignSpec(A=A, B=B, omega=Ball(1.0), eta=5.0), dt)
    assert '\n' not in str(err.value)


@pytest.mark.slow
@pytest.mark.parametrize('scale', [1.0, 0.05])
def test_omega_level_of_ellipsoids_and_point_sets_bounds_the_exact_level(scale):
    # max over Omega of V(0) = 2 n gamma0 x^T P(gamma0) x with the exact (80-digit) P: the
    # verified omega_level is >= it and as tight as the allowance (gamma0 below 1 and, for the
    # small sets, above 1, where a missing factor gamma0 would under- or overestimate it).
    A, B = GP.random5()
    n = A.shape[0]
    rng = np.random.default_rng(3)
    Q = rng.standard_normal((n, n))
    Q = (Q @ Q.T + n * np.eye(n)) / scale ** 2
    pts = scale * rng.standard_normal((7, n))
    for omega in (Ellipsoid(Q), PointSet(pts)):
        design, cert = C.certified_design(DesignSpec(A=A, B=B, omega=omega, eta=5.0))
        g0 = design.gamma0
        _, _, P = _exact_eigs(design, g0)
        with mp.workdps(DIGITS):
            if isinstance(omega, Ellipsoid):
                Ci = mp.inverse(mp.cholesky(mp.matrix(Q.tolist())))
                M = Ci * P * Ci.T    # x = C^-T z, |z| <= 1
                exact = 2 * n * g0 * float(max(mp.eigsy(M, eigvals_only=True)))
            else:
                cols = [mp.matrix(p.tolist()) for p in pts]
                exact = max(2 * n * g0 * float((c.T * P * c)[0]) for c in cols)
        assert exact <= cert.omega_level <= min(4.0, exact * (1 + 1e-9))


# Plants of n = 12..20 in random coordinates (cond(S) 10-100), m = 1, 2, 3: every request
# either certifies or is refused with one line naming the reason (issue 20: `Singular
# matrix`, `Matrix is not positive definite` and a 36 GB allocation were crashes). Each
# request's outcome is pinned (the reason of a refusal, or the certificate's line), so a
# command line the design never sees (a refused argument) fails the test.
BIG = [
    (['zero', 'osc', 'stable_pair', 'stable_pair', 'osc', 'stable', 'stable_pair', 'stable',
      'osc', 'stable_pair', 'stable', 'stable', 'stable'], 1, 10.0, 31),
    (['jordan0', 'osc', 'stable_pair', 'stable_pair', 'stable', 'stable_pair', 'stable',
      'stable', 'stable_pair', 'osc', 'stable', 'stable', 'stable'], 2, 30.0, 22),
    (['zero', 'jordan_osc', 'stable_pair', 'stable', 'stable_pair', 'stable', 'stable_pair',
      'osc', 'stable_pair', 'stable', 'stable', 'stable'], 3, 100.0, 23),
    (['zero', 'osc', 'stable_pair', 'stable', 'stable_pair', 'jordan0', 'stable', 'stable'],
     2, 100.0, 24),
]
# What each request gives, by BIG's order (measured 2026-12-24, the same under every OpenBLAS
# kernel's rounding: the refused quantities are far from their limits, 55 against 1e-6):
# None certifies; a string is the refusal's reason (a regular expression).
_NOT_RESOLVED = r'is not resolved in double precision in its frame'
_NO_DECREASE = r'at dt = 0\.01 s and eta = 5 no sample of the schedule has a verified decrease'
BIG_OUTCOMES = {'--epsilon': [_NOT_RESOLVED, None, None, None],
                '--sample-time': [_NO_DECREASE, _NO_DECREASE, None, None]}


def _matrix_arg(M):
    return '[' + ','.join(repr(float(v)) for v in np.asarray(M).ravel()) + ']'


def _big_cases():
    for request_ in (('--epsilon', '1e-6'), ('--sample-time', '0.01')):
        for case, outcome in zip(BIG, BIG_OUTCOMES[request_[0]]):
            n = sum(GP.block_size(k) for k in case[0])
            name = f"{request_[0].lstrip('-')}-n{n}m{case[1]}"
            # the sampled 20-state requests take 12-110 s each (xslow); the 12-state one and
            # the continuous requests (2-10 s of CPU) run in `make test`, but for the 2-input
            # 20-state one (certified as the 3-input one is: xslow, which CI runs)
            marks = [pytest.mark.xslow] if n == 20 and (
                request_[1] == '0.01' or case[1] == 2) else []
            yield pytest.param(case, request_, outcome, id=name, marks=marks)


@pytest.mark.slow
@pytest.mark.integration   # the `ptstab design` command line
@pytest.mark.timeout(900)
@pytest.mark.parametrize('case, request_, outcome', list(_big_cases()))
def test_large_plants_certify_or_refuse_with_one_line(case, request_, outcome):
    A, B = GP.plant(*case)
    n, m = B.shape
    assert 12 <= n <= 20
    r = subprocess.run(
        [sys.executable, '-m', 'ptstab_ros.cli', 'design', '--quiet', '--param',
         f'n={n}', '--param', f'A={_matrix_arg(A)}', '--param', f'B={_matrix_arg(B)}',
         '--D', '1', *request_],
        capture_output=True, text=True, timeout=850)
    assert 'Traceback' not in r.stderr, r.stderr[-3000:]
    if outcome is None:
        assert r.returncode == 0 and r.stderr == '', r.stderr[-3000:]
        assert r.stdout.startswith(f'design for n = {n}, m = {m} '), r.stdout[:200]
        line = 'certified ||x(T)|| <= ' + ('1e-06 ||x(0)|| (continuous time;'
                                           if request_[0] == '--epsilon' else '')
        assert line in r.stdout, r.stdout
        if request_[0] == '--sample-time':
            assert '(sampled at dt = 0.01 s;' in r.stdout, r.stdout
    else:
        assert r.returncode == 2, (r.stdout[-3000:], r.stderr[-3000:])
        lines = r.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith('ptstab design: error: '), r.stderr
        assert re.search(outcome, lines[0]), lines[0]
