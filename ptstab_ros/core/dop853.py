# SPDX-License-Identifier: Apache-2.0
"""
The offline closed loop's integrator (ptstab_ros.core.simulate): scipy's DOP853, gains per step.

A module of its own so that importing ptstab_ros.core does not import scipy.integrate (which
imports scipy.optimize: about 0.3 s of every node's start-up); simulate imports it on use.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import DOP853
from scipy.integrate._ivp import dop853_coefficients
from scipy.integrate._ivp.rk import Dop853DenseOutput, MAX_FACTOR, MIN_FACTOR, SAFETY

__all__ = ['ClosedLoopDOP853']


class ClosedLoopDOP853(DOP853):
    """
    scipy's DOP853 for dx/dt = A x + B u(t, x) with the law's gains taken for a whole step.

    The same method, step control and dense output as DOP853 (its step and dense output
    repeated here, identical in arithmetic but for the law's evaluation), except that the
    law's time-dependent gain G(t) is evaluated at the 12 stage times of a step (and the 3 of
    its dense output) in one call (Law.gains), not once per stage: the table lookups were
    most of the cost of a run.
    """

    def __init__(self, fun: Any, t0: float, y0: Any, t_bound: float, *, closed_loop: Any,
                 **options: Any) -> None:
        super().__init__(fun, t0, y0, t_bound, **options)
        self._A, self._B, law = closed_loop
        self._gains = law.gains
        self._scale, self._u_max, self._saturated = law.scale, law.u_max, law.saturated
        # The stage times of a step (c_2 .. c_12, then 1 for f(t + h)) and of its dense
        # output (C_EXTRA), whose gains are taken in one call per step.
        self._stage_c = np.concatenate([self.C[1:], [1.0], self.C_EXTRA])
        self._G_dense: NDArray | None = None

    def _f(self, G: NDArray, y: NDArray) -> NDArray:
        # Law.inputs_many for one state, spelled out (this runs 15 times a step).
        u = self._scale * (G @ y)
        if self._saturated:
            u = np.minimum(np.maximum(u, -self._u_max), self._u_max)
        return self._A @ y + self._B @ u

    def _rk_step(self, t, y, f, h):
        K = self.K
        G = self._gains(t + self._stage_c * h)
        self._G_dense = G[self.n_stages:]
        K[0] = f
        for s, a in enumerate(self.A[1:], start=1):
            dy = np.dot(K[:s].T, a[:s]) * h
            K[s] = self._f(G[s - 1], y + dy)
        y_new = y + h * np.dot(K[:-1].T, self.B)
        f_new = self._f(G[self.n_stages - 1], y_new)
        K[-1] = f_new
        return y_new, f_new

    def _step_impl(self):
        # The step control of scipy's RungeKutta._step_impl (scipy is BSD-3-Clause; Hairer,
        # Norsett and Wanner, Solving ODEs I, II.4), with _rk_step for its rk_step.
        t, y = self.t, self.y
        max_step, rtol, atol = self.max_step, self.rtol, self.atol
        min_step = 10 * np.abs(np.nextafter(t, self.direction * np.inf) - t)
        h_abs = min(max(self.h_abs, min_step), max_step)
        step_accepted = step_rejected = False
        while not step_accepted:
            if h_abs < min_step:
                return False, self.TOO_SMALL_STEP
            h = h_abs * self.direction
            t_new = t + h
            if self.direction * (t_new - self.t_bound) > 0:
                t_new = self.t_bound
            h = t_new - t
            h_abs = np.abs(h)
            y_new, f_new = self._rk_step(t, y, self.f, h)
            scale = atol + np.maximum(np.abs(y), np.abs(y_new)) * rtol
            error_norm = self._estimate_error_norm(self.K, h, scale)
            if error_norm < 1:
                factor = (MAX_FACTOR if error_norm == 0
                          else min(MAX_FACTOR, SAFETY * error_norm ** self.error_exponent))
                if step_rejected:
                    factor = min(1, factor)
                h_abs *= factor
                step_accepted = True
            else:
                h_abs *= max(MIN_FACTOR, SAFETY * error_norm ** self.error_exponent)
                step_rejected = True
        self.h_previous = h
        self.y_old = y
        self.t = t_new
        self.y = y_new
        self.h_abs = h_abs
        self.f = f_new
        return True, None

    def _dense_output_impl(self):
        K = self.K_extended
        h = self.h_previous
        G = self._G_dense   # taken with the stages of the step (same t_old and h)
        assert G is not None
        for k, a in enumerate(self.A_EXTRA):
            s = self.n_stages + 1 + k
            dy = np.dot(K[:s].T, a[:s]) * h
            K[s] = self._f(G[k], self.y_old + dy)
        # The rest is DOP853._dense_output_impl with these stages.
        F = np.empty((dop853_coefficients.INTERPOLATOR_POWER, self.n), dtype=self.y_old.dtype)
        f_old = K[0]
        delta_y = self.y - self.y_old
        F[0] = delta_y
        F[1] = h * f_old - delta_y
        F[2] = 2 * delta_y - h * (self.f + f_old)
        F[3:] = h * np.dot(self.D, K)
        return Dop853DenseOutput(self.t_old, self.t, self.y_old, F)
