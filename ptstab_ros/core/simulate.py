# SPDX-License-Identifier: Apache-2.0
"""Offline closed-loop simulation and the paper's metrics (u_max, E_u, ||x(T)||)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .constants import INPUT_NOISE_C, NORM_ATOL, PIECES_AFTER_TC, PIECES_TO_TC, SAMPLE_BLOCK
from .design import Design
from .laws import Law, make_law, TableLaw
from .system import as_vector, DesignError, zoh

__all__ = ['SimResult', 'simulate', 'metrics']


def _stepped_piece(rhs, a: float, b: float, x: NDArray, uniform: NDArray, closed_loop,
                   options: dict) -> tuple[NDArray, NDArray]:
    """
    Integrate one piece with _ClosedLoopDOP853 stepped here: (times, states).

    The times are the steps' ends and the points of `uniform` (sorted, a and b included);
    the dense output, whose 3 extra stages a step needs only then, is formed for the steps
    that hold a point of `uniform` (what solve_ivp's dense_output does for every step).
    """
    from .dop853 import ClosedLoopDOP853   # scipy.integrate: imported when a run integrates
    solver = ClosedLoopDOP853(rhs, a, x, b, closed_loop=closed_loop, **options)
    ts, xs = [np.array([a])], [x[None, :]]
    j = 1 if uniform[0] == a else 0
    while solver.status == 'running':
        message = solver.step()
        if solver.status == 'failed':
            raise DesignError(f'the offline integration failed on [{a:.6g}, {b:.6g}] s:'
                              f' {message}')
        t = solver.t
        k = int(np.searchsorted(uniform, t, side='left'))   # points before this step's end
        if k > j:
            ts.append(uniform[j:k])
            xs.append(solver.dense_output()(uniform[j:k]).T)
        while k < uniform.size and uniform[k] <= t:
            k += 1                                             # the step's end itself
        j = k
        ts.append(np.array([t]))
        xs.append(solver.y[None, :])
    return np.concatenate(ts), np.concatenate(xs)


@dataclass
class SimResult:
    """Samples of the closed loop; u is what the plant applies, U the unsaturated command."""

    t: NDArray
    x: NDArray
    u: NDArray
    U: NDArray
    gamma_t: NDArray      # the times of gamma_bar (about 2000 of the samples)
    gamma_bar: NDArray
    T: float
    law: str
    metrics: dict = field(default_factory=dict)


def _result(design: Design, law: str, ts, xs, us, Us, sampled: bool, x_T) -> SimResult:
    gamma_t = ts[:: max(1, ts.size // 2000)]
    gamma = np.array([design.gamma_bar(t) for t in gamma_t])
    res = SimResult(ts, xs, us, Us, gamma_t, gamma, design.T, law)
    res.metrics = metrics(ts, xs, us, Us, design.T, design.system.u_max, sampled, x_T)
    return res


def metrics(t: NDArray, x: NDArray, u: NDArray, U: NDArray, T: float, u_max: float,
            sampled: bool, x_T: NDArray) -> dict:
    """
    Return the paper's definitions over [0, T]: u_max = max |u|, E_u = integral of u^2 (Section 4).

    For a sampled (zero-order-hold) run, u is piecewise constant and the integral is exact;
    for a continuous run it is the trapezoid rule on the dense output.
    """
    inside = t < T
    uu = np.sum(u ** 2, axis=1)
    UU = np.sum(U ** 2, axis=1)
    if sampled:
        dt = np.diff(np.append(t, t[-1] + (t[-1] - t[-2]))) if t.size > 1 else np.ones(1)
        h = np.minimum(dt, np.maximum(T - t, 0.0))
        E_u, E_U = float(np.sum(uu * h)), float(np.sum(UU * h))
        sat_time = float(np.sum(h * np.any(np.abs(U) > u_max, axis=1)))
    else:
        k = int(np.searchsorted(t, T))
        ts = np.append(t[:k], T) if k < t.size else t
        E_u = (
            float(np.trapezoid(np.append(uu[:k], uu[min(k, t.size - 1)]), ts))
            if k < t.size
            else float(np.trapezoid(uu, t))
        )
        E_U = (
            float(np.trapezoid(np.append(UU[:k], UU[min(k, t.size - 1)]), ts))
            if k < t.size
            else float(np.trapezoid(UU, t))
        )
        sat = np.any(np.abs(U) > u_max, axis=1).astype(float)
        sat_time = float(np.trapezoid(sat[:k], t[:k])) if k > 1 else 0.0
    x0n = float(np.linalg.norm(x[0]))
    norms = np.linalg.norm(x, axis=1)
    return {
        'u_max': float(np.max(np.abs(u[inside]))) if inside.any() else 0.0,
        'E_u': E_u,
        'U_max': float(np.max(np.abs(U[inside]))) if inside.any() else 0.0,
        'E_U': E_U,
        'x_norm_T': float(np.linalg.norm(x_T)),
        'x_norm_T_rel': float(np.linalg.norm(x_T)) / x0n if x0n else 0.0,
        'min_x_norm_before_T': float(np.min(norms[inside])) if inside.any() else 0.0,
        'time_saturated': sat_time,
    }


def simulate(design: Design, x0, *, t_end: float | None = None, dt: float | None = None,
             eta: float | None = None, rtol: float = 1e-10, samples: int = 20001,
             progress=None, batched: bool = True) -> SimResult:
    """
    Simulate the closed loop dx/dt = A x + B u(t, x) over [0, t_end] (default T + 1).

    dt given: the sampled loop the ROS nodes run (input held over each sample, plant
    integrated exactly). dt None: continuous time with an adaptive DOP853 integrator, split
    at T_c (the gain freezes there), bounded steps near T. The law is the design's at `eta`
    (default: the design's eta); an unsaturated law (song2017) is compared on [0, T] only.
    batched=False calls the law once per stage with scipy's DOP853 itself (the reference
    the batched integrator is tested and benchmarked against).
    """
    law_obj = make_law(design, eta)
    n = design.n
    x0 = as_vector(x0, 'x0', n)
    T = design.T
    t_end = T + 1.0 if t_end is None else float(t_end)
    if not (np.isfinite(t_end) and t_end > 0):
        raise DesignError(f't_end must be a finite number > 0, got {t_end}')
    A, B = design.system.A, design.system.B
    if not law_obj.saturated:
        t_end = min(t_end, T)  # an unconstrained command (Song et al.): compared on [0, T]
    if dt is not None:
        if not (np.isfinite(dt) and dt > 0):
            raise DesignError(f'dt must be a finite number > 0, got {dt}')
        Ad, Bd = zoh(A, B, dt)
        steps = int(round(t_end / dt))
        ts = np.arange(steps + 1) * dt
        xs = np.empty((steps + 1, n))
        us = np.empty((steps + 1, design.m))
        Us = np.empty_like(us)
        x = x0.copy()
        kT = int(round(T / dt))
        x_T = None
        for k in range(steps + 1):
            xs[k] = x
            if k == kT:
                x_T = x.copy()
            u, U = law_obj(ts[k], x)
            us[k], Us[k] = u, U
            x = Ad @ x + Bd @ u
            if progress is not None and k % 1000 == 0:
                progress(ts[k])
        if x_T is None:
            x_T = xs[-1]
        return _result(design, law_obj.name, ts, xs, us, Us, True, x_T)

    def rhs(t, x):
        return A @ x + B @ law_obj(t, x)[0]

    # Error control relative to ||x||, not to each component: the state of a graded plant
    # (an integrator chain) spans many decades, and a component passing through zero would
    # otherwise demand an absolute accuracy far below the rounding of the input. The state
    # also falls by many decades before T, so the tolerance is reset on short pieces
    # (geometric in T - t up to T_c, then PIECES_AFTER_TC pieces).
    cuts = [0.0]
    if design.T_c > 0:
        rest = design.T - np.geomspace(design.T, design.T - design.T_c, PIECES_TO_TC + 1)[1:]
        cuts.extend(float(c) for c in rest if c < t_end)
    if t_end > design.T_c:
        cuts.extend(np.linspace(design.T_c, t_end, PIECES_AFTER_TC + 1)[1:].tolist())
    cuts = sorted({c for c in cuts if c <= t_end} | {min(design.T_c, t_end), t_end})
    t_all, x_all = [], []
    x = x0.copy()
    table_law = law_obj if isinstance(law_obj, TableLaw) else None   # the laws with a gain
    batched = batched and type(law_obj).gains is not Law.gains
    for a, b in zip(cuts[:-1], cuts[1:]):
        atol = NORM_ATOL * rtol * max(float(np.linalg.norm(x)), np.finfo(float).tiny)
        if table_law is not None:
            # Below the rounding of the input itself there is nothing to resolve: the command
            # c K x of a large gain with cancelling terms carries eps |c| |K| |x| of noise,
            # which the error control would otherwise chase with ever smaller steps.
            c = abs(table_law.factor * design.system.u_max)
            noise = np.finfo(float).eps * design.n * np.abs(B) @ (
                c * (np.abs(table_law.gain(a)) @ np.abs(x)))
            atol = max(atol, INPUT_NOISE_C * float(np.linalg.norm(noise)) * (b - a))
        share = max(4, int(samples * (b - a) / t_end))
        uniform = np.linspace(a, b, share)
        if a <= T <= b:
            uniform = np.union1d(uniform, [T])
        options = {'rtol': rtol, 'atol': atol, 'max_step': max((b - a) / 4.0, 1e-3)}
        if batched:
            grid, values = _stepped_piece(rhs, a, b, x, uniform, (A, B, law_obj), options)
        else:
            from scipy.integrate import solve_ivp
            sol = solve_ivp(rhs, (a, b), x, method='DOP853', dense_output=True, **options)
            if not sol.success:
                raise DesignError(f'the offline integration failed on [{a:.6g}, {b:.6g}] s:'
                                  f' {sol.message}')
            grid = np.union1d(uniform, sol.t)
            values = sol.sol(grid).T
        t_all.append(grid)
        x_all.append(values)
        x = values[-1]
        if progress is not None:
            progress(b)
    ts = np.concatenate(t_all)
    xs = np.concatenate(x_all)
    ts, idx = np.unique(ts, return_index=True)
    xs = xs[idx]
    if batched:
        us, Us = np.empty((ts.size, design.m)), np.empty((ts.size, design.m))
        for k in range(0, ts.size, SAMPLE_BLOCK):
            part = slice(k, k + SAMPLE_BLOCK)
            us[part], Us[part] = law_obj.inputs_many(law_obj.gains(ts[part]), xs[part])
    else:
        uU = [law_obj(t, xv) for t, xv in zip(ts, xs)]
        us = np.array([p[0] for p in uU])
        Us = np.array([p[1] for p in uU])
    x_T = xs[np.argmin(np.abs(ts - T))] if ts[-1] >= T else xs[-1]
    return _result(design, law_obj.name, ts, xs, us, Us, False, x_T)
