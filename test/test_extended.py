# SPDX-License-Identifier: Apache-2.0
"""
Unit problems in double-double (NestedPLE.extended) against independent 100-digit references.

A single-input plant of 16 states in random coordinates (bench/systems.random_class_plant):
its unit solution P~ has cond 4e13 at the frame switch and the two frames disagree in double
(delta 3400 vs 716), so the pair is solved in double-double. The gain is compared in the
frame, where the design forms it (NestedPLE.gain: B^T P = gamma Bw^T P~ (D M)), as the row
Bw^T P~, each error relative to the row's largest entry. References: test/mp_reference.py
(the paper's eqs. lyap0/lyap00 in Kronecker form, P = Y - X, at 100 digits, independent of
ptstab_ros.core):

- the plant's own P(gamma), K_ref (D M)^-1 / gamma with the frame map inverted at 100 digits,
  at gamma = 0.1 (critical frame) and 2 (staircase frame); beyond, the double frame's data
  (the staircase of A rounded, its zero blocks scaled by gamma^(level difference)) differ
  from the exact ones by more than the solve's accuracy, which the certificate's exact
  staircase accounts for (docs/certificate.md), not the design;
- the frame's unit problem itself (the double data taken as exact) at gamma = 2 and 30.

Tolerance 1e-12: a correctly rounded row has 1e-16; the double-double solve carries about
2^-106 cond(S^-1 P~ S^-1) (corrections scaled to P~'s unit diagonal, cond at most 1e9 here)
plus the Newton steps' floor 1e-31; against the plant's own P the double frame's data add
about eps times the unit problem's condition (measured 2026-12-24: 1.8e-13 at gamma = 0.1,
5.8e-15 at 2; 1.8e-16 and 1.0e-16 for the unit problems at 2 and 30). The plain double solve
of the same unit problems misses by 1.1e-7 and 3.7e-4 (asserted: >= 1e-9), so a regression
to it fails the test.
"""
from pathlib import Path
import sys

import mp_reference as MR
import mpmath as mp
import numpy as np
from ptstab_ros.core import ple as ple_mod
from ptstab_ros.core.system import LinearSystem
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'bench'))
import systems  # noqa: E402


def _reference_row(A, B, gamma, DM):
    """K_ref (D M)^-1 / gamma: the gain row in the frame, at 80 digits, rounded."""
    with mp.workdps(100):
        MR.DIGITS = 100
        K = mp.matrix(B.T.tolist()) * MR.P_mp(A, B, gamma)
        row = K * mp.inverse(mp.matrix(DM.tolist())) / mp.mpf(gamma)
        return np.array(row.tolist(), dtype=float)


def _unit_reference_row(At, Bw):
    """Bw^T P~ of the unit problem (At, Bw) at gamma = 1, at 100 digits, rounded."""
    with mp.workdps(100):
        MR.DIGITS = 100
        row = mp.matrix(Bw.T.tolist()) * MR.P_mp(At, Bw, 1.0)
        return np.array(row.tolist(), dtype=float)


def _max_error(row, ref):
    return float(np.max(np.abs(row - ref)) / np.max(np.abs(ref)))


@pytest.mark.slow
def test_gain_in_frame_matches_a_100_digit_reference():
    A, B, _ = systems.random_class_plant(16, 1, 7, 'rotated')
    ple = ple_mod.NestedPLE(LinearSystem(A, B, 1.0))
    assert ple.extended
    digits = MR.DIGITS
    try:
        # The plant's own P(gamma): in the critical and in the staircase frame.
        for gamma in (0.1, 2.0):
            _, Bw, D, M = ple._frame_dd(gamma, derivatives=False)
            ref = _reference_row(A, B, gamma, D[:, None] * M)
            err = _max_error(ple._gain_in_frame(gamma)[1], ref)
            assert err <= 1e-12, (gamma, err)
        # The unit problems the frame hands the solver, up to large gamma; and the plain
        # double solve of the same data, which the double-double one replaces.
        for gamma in (2.0, 30.0):
            At, Bw = ple._staircase_scaled(gamma, gamma), ple.Bh
            ref = _unit_reference_row(At, Bw)
            err = _max_error(ple._gain_in_frame(gamma)[1], ref)
            assert err <= 1e-12, (gamma, err)
            try:
                plain = _max_error(Bw.T @ ple_mod._solve_unit(At, Bw, derivatives=False)[1], ref)
            except np.linalg.LinAlgError:
                plain = np.inf
            assert plain >= 1e-9, (gamma, plain)
    finally:
        MR.DIGITS = digits
