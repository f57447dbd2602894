# SPDX-License-Identifier: Apache-2.0
"""
The high-precision reference's Lyapunov solver checked against its Kronecker-form solve.

test/mp_reference.py solves F W + W F^T = C by Bartels-Stewart on mpmath's complex Schur
form; ``lyap_kronecker`` solves the same equation as one linear system of its n(n+1)/2
unknowns (mpmath's LU), a different algorithm. On matrices of the kinds the tests meet (a
Jordan block, an oscillator, a random real matrix in random coordinates) the two agree to
60-digit working precision and the residual is at that level, so a wrong index or sign in
the Schur solver fails here, before it could make a reference wrong.
"""
import mp_reference as MR
import mpmath as mp
import numpy as np
import pytest


def _cases():
    rng = np.random.default_rng(7)
    n = 6
    jordan = np.diag(np.ones(n - 1), 1) - 0.5 * np.eye(n)          # one eigenvalue, defective
    osc = np.kron(np.eye(3), np.array([[-0.3, 2.0], [-2.0, -0.3]]))   # complex pairs
    S = rng.standard_normal((n, n))
    rand = S @ (np.diag(-rng.uniform(0.2, 2.0, n)) + np.triu(rng.standard_normal((n, n)), 1)) \
        @ np.linalg.inv(S)
    return {'jordan': jordan, 'oscillator': osc, 'random': rand}


@pytest.mark.parametrize('name', ['jordan', 'oscillator', 'random'])
def test_schur_lyapunov_solve_matches_the_kronecker_solve(name):
    F_np = _cases()[name]
    b = np.arange(1.0, F_np.shape[0] + 1)[:, None]
    with mp.workdps(60):
        F = mp.matrix(F_np.tolist())
        C = mp.matrix(b.tolist()) * mp.matrix(b.T.tolist())
        W = MR._lyap(F, C)
        W_k = MR.lyap_kronecker(F, C)
        scale = mp.mnorm(W_k, 1)
        assert mp.mnorm(W - W_k, 1) <= mp.mpf(10) ** -50 * scale
        assert mp.mnorm(F * W + W * F.T - C, 1) <= mp.mpf(10) ** -50 * mp.mnorm(C, 1) * \
            max(1, mp.mnorm(F, 1) * scale / mp.mnorm(C, 1))
        assert W == W.T
