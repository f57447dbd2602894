# SPDX-License-Identifier: Apache-2.0
"""
Certified ||x(T)|| <= epsilon ||x(0)||: Theorem 2's envelopes and the sampled (ZOH) loop.

Two certificates for the truncated law of Remark 2, u = sat(-(1/2 + eta) B^T P(gamma_bar) x),
both for every x(0) in E(gamma0) (so for every x(0) in Omega):

- continuous time: the inequalities of the proof of Theorem 2 (and Remark 1 for the refined
  schedule), dV/dt <= -eps gamma V before T_c, eps = 1 - T_bound/T, and dV/dt <= -gamma_c V
  after it (Remark 2), with V = 2 n gamma x^T P x;
- sampled data: the exactly discretized plant with the input held over each sample dt, and a
  verified decrease V_(k+1) <= rho_k V_k at every sample k of the maneuver, with the
  saturation bounded by the sector of the paper's proof.

docs/certificate.md derives both and lists what is assumed. `certified_design` chooses T_c
(Remark 2) from a target epsilon, the smallest integer T when T_c < T cannot meet it, and
eta when it is not given.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
import os
from typing import Any

import mpmath as mp
import numpy as np
from numpy.typing import NDArray

from .constants import (ETA_RTOL, ETA_SEARCH_MAX, GAMMA0_LEVEL_MARGIN, GAMMA0_RETRIES,
                        GAMMA0_RETRY_MAX_EXCESS, GAMMA_C_MAX, MAX_SEQUENCE_BYTES, MAX_VERTICES,
                        PROFILE_SAFETY, PROFILE_STEPS, ROUNDING_C, VERIFY_DIGITS)
from .design import Design, DesignSpec
from .framed import (dd_matmul, EPS, estimated_lmin, Extremes, frames, pi_table, unit_solution,
                     verified_extremes)
from .initial_sets import Ball, Ellipsoid, PointSet
from .law_designs import NestedPLEDesign
from .system import DesignError

__all__ = ['Certificate', 'SampledSequence', 'continuous_bound', 'sampled_sequence',
           'certify', 'certified_design', 'frame_V', 'LEVEL']

# The level of E(gamma) = {V <= LEVEL} on which the proof's sector holds (eq. defEs).
LEVEL = 4.0
# Sample pairs per block of `_forms`.
FORMS_BLOCK = 2048


# --- P along a schedule, in its frame -----------------------------------------------------------
def _gains_at(design: Design, ts: NDArray) -> tuple[NDArray, NDArray]:
    """
    (gamma_bar, B_n^T P) at maneuver times ts, as the controller evaluates them.

    t < T_c: the run table (t <= 0 at s = ln T, like the law); t >= T_c: gamma_c, K_c.
    """
    n, m = design.n, design.m
    ts = np.asarray(ts, float)
    s = np.log(design.T - np.clip(ts, 0.0, design.T_c))
    G = design.run_table.many(s)
    g = G[:, 0].copy()
    K = G[:, 1:].reshape(-1, m, n).copy()
    frozen = ts >= design.T_c
    g[frozen] = design.gamma_c
    K[frozen] = design.K_c
    return g, K


def _pi_at(design: Design, gammas: NDArray) -> tuple[NDArray, NDArray]:
    """(frame keys, Pi) at the gammas from the design's Pi table (P = gamma G^T Pi G)."""
    lo = min(float(np.min(gammas)), design.gamma0) * (1.0 - 1e-9)
    hi = max(float(np.max(gammas)), design.gamma_c) * (1.0 + 1e-9)
    return pi_table(design.ple, lo, hi).many(gammas)


def frame_V(design: Design, ts: NDArray, xs: NDArray) -> NDArray:
    """
    V = 2 n gamma x^T P(gamma) x at maneuver times ts for states xs, computed in P's frame.

    V = 2 n gamma^2 |L^T D M x|^2 with Pi = L L^T from the design's Pi table (the Lyapunov
    functions of the sampled certificate) and M x formed exactly to double-double: accurate
    to a few eps cond(Pi) relative for every plant, where x^T P x with a system-coordinate P
    of cond(P) up to 1e28 is not (ptstab check's envelope).
    """
    ts = np.asarray(ts, float)
    xs = np.atleast_2d(np.asarray(xs, float))
    g, _ = _gains_at(design, ts)
    keys, Pi = _pi_at(design, g)
    L = np.linalg.cholesky(Pi)
    out = np.empty(ts.size)
    for key, frame in frames(design.ple).items():
        sel = keys == key
        if not sel.any():
            continue
        y = dd_matmul(xs[sel], frame.M.T, np.zeros_like(frame.M)) * frame.D(g[sel])
        z = np.einsum('kji,kj->ki', L[sel], y)
        out[sel] = 2 * design.n * g[sel] ** 2 * np.einsum('ki,ki->k', z, z)
    return out


def _vertex_sets(m: int) -> NDArray:
    """Return the 2^m corners of the unit box as 0/1 rows."""
    if 2 ** m > MAX_VERTICES:
        raise DesignError(f'the sampled-data certificate enumerates 2^m sector vertices; m = {m}'
                          f' inputs gives {2 ** m} > {MAX_VERTICES}')
    return np.array([[(v >> i) & 1 for i in range(m)] for v in range(2 ** m)], float)


def _mp_zoh(A: NDArray, B: NDArray, dt: float):
    """(Phi, Gam) = (e^(A dt), int_0^dt e^(A s) ds B) as mpmath matrices (VERIFY_DIGITS)."""
    n, m = B.shape
    E = np.zeros((n + m, n + m))
    E[:n, :n], E[:n, n:] = A, B
    with mp.workdps(VERIFY_DIGITS):
        F = mp.expm(mp.matrix(E.tolist()) * mp.mpf(dt))
        return F[:n, :n], F[:n, n:]


class _Transitions:
    """
    The plant over one hold interval in the frames: Phi_ab = M_b Phi M_a^-1, Gam_b = M_b Gam.

    Formed once per frame pair at VERIFY_DIGITS digits and rounded: every entry to its own
    relative accuracy, which the grading D_(k+1) (.) D_k^-1 of a sample then keeps (an
    absolute error eps ||Phi|| would be multiplied by gamma^(level difference)).
    """

    def __init__(self, design: Design, dt: float):
        ple = design.ple
        self.frames = frames(ple)
        self.keys = list(self.frames)
        A, B = design.normalized.A, design.normalized.B
        Phi, Gam = _mp_zoh(A, B, dt)
        nf = len(self.keys)
        n, m = B.shape
        self.Phi = np.zeros((nf, nf, n, n))
        self.Gam = np.zeros((nf, n, m))
        self.Minv: list[tuple[NDArray, NDArray]] = []
        with mp.workdps(VERIFY_DIGITS):
            Ms = [mp.matrix(self.frames[k].M.tolist()) for k in self.keys]
            Mis = [mp.inverse(M) for M in Ms]
            for b, Mb in enumerate(Ms):
                self.Gam[b] = np.array((Mb * Gam).tolist(), float)
                for a, Mia in enumerate(Mis):
                    self.Phi[a, b] = np.array((Mb * Phi * Mia).tolist(), float)
            for Mi in Mis:
                hi = np.array(Mi.tolist(), float)
                self.Minv.append((hi, np.array((Mi - mp.matrix(hi.tolist())).tolist(), float)))

    def index(self, keys: NDArray) -> NDArray:
        """Return the frame indices of frame keys."""
        return np.array([self.keys.index(k) for k in keys], int)


# --- the sampled loop ----------------------------------------------------------------------------
@dataclass
class SampledSequence:
    """
    Per-sample data of the ZOH loop at the sample times ts, shared by every eta.

    Sample k uses the Lyapunov function V_k = 2 n g_k y^T Ps_k y of the frame coordinates
    y = D_k M x (Ps_k = g_k Pi_k from the Pi table: any positive definite matrix defines
    one; P_k = (D_k M)^T Ps_k (D_k M) is P(g_k) to the table's accuracy) and the gain K_k the
    controller evaluates, mapped into the frame (Kt_k = K_k M^-1 D_k^-1, products exact to
    double-double). For the sector factors a_i in [lo_ki, 1/2 + eta],
    y_(k+1) = (Phis_k - sum_i a_i C_ki) y_k, and V_(k+1)/V_k is at most the largest eigenvalue
    of N0 - sum_i a_i N1_i + sum_ij a_i a_j N2_ij (`step`, in the orthonormal frame of V_k;
    `_forms`), plus the rounding allowance of forming it (`_forms`). The same with k paired
    with itself (`hold_forms`) is the loop with the gain frozen at gamma_k, i.e. after
    T_c = t_k.
    """

    ts: NDArray
    gamma: NDArray
    K: NDArray           # the controller's gains (system coordinates)
    fidx: NDArray        # frame index of each sample
    Dl: NDArray          # gamma_k^level of the sample's frame
    Kt: NDArray          # K_k M^-1 (frame coordinates before D_k^-1)
    Ps: NDArray
    Li: NDArray          # inverse Cholesky factor of Ps
    cond_L: NDArray      # ||L||_F ||L^-1||_F of each sample
    lo: NDArray          # (k, m) lower sector factor min(1/2, 1/s_ik)
    trans: _Transitions
    step: tuple
    step_now: NDArray    # the sample each step starts from
    vertices: NDArray
    dt: float
    level: float = LEVEL
    _cache: dict = field(default_factory=dict, repr=False)

    def frame_map(self, k: int) -> NDArray:
        """Return G_k = D_k M with y = G_k x the frame coordinates of sample k."""
        return self.Dl[k][:, None] * self.trans.frames[self.trans.keys[self.fidx[k]]].M

    def P_system(self, k: int) -> NDArray:
        """
        Return P_k = G_k^T Ps_k G_k in system coordinates, formed in double.

        For tests and plots of well-conditioned plants only: the certificate never forms it.
        """
        G = self.frame_map(k)
        return G.T @ self.Ps[k] @ G

    def hold_forms(self, idx: NDArray) -> tuple:
        """Return the forms of the frozen loop at the samples idx."""
        return _forms(self, idx, idx)

    def factors(self, eta: float, which: str = 'step', idx: NDArray | None = None) -> NDArray:
        """
        Return rho per sample: the largest V_next/V_now over the sector's vertices.

        Each vertex's eigenvalue plus the rounding allowance of its forms. The vertex with
        every input at its lower factor does not depend on eta and is cached.
        """
        if which == 'step':
            forms, lo = self.step, self.lo[self.step_now]
        else:
            assert idx is not None   # the hold factors are asked for samples idx
            forms, lo = self.hold_forms(idx), self.lo[idx]
        hi = 0.5 + eta
        out = np.full(forms[0].shape[0], -np.inf)
        for j, v in enumerate(self.vertices):
            key = (which, j)
            if not v.any() and which == 'step' and key in self._cache:
                value = self._cache[key]
            else:
                a = np.where(v[None, :] > 0, hi, lo)
                value = _lambda_max(forms, a)
                if not v.any() and which == 'step':
                    self._cache[key] = value
            out = np.maximum(out, value)
        return out


def _lambda_max(forms: tuple, a: NDArray) -> NDArray:
    """
    Return an upper bound of lambda_max of the vertex's exact form, rounding included.

    |fl(N) - N| <= gamma_k |Li| |T|^T |Q| |T| |Li|^T for N = Li T^T Q T Li^T formed in double
    from data whose entries carry a few eps each (Higham, eq. 3.13; T = Phis - sum a_i C_i,
    |T| <= |Phis| + sum a_max |C_i|), so the eigenvalue moves by at most ROUNDING_C (n + 2)
    eps times the Frobenius norm of that product (Weyl); the computed inverse Cholesky factor
    Li normalizes V_now only up to e0 >= ||Li (g Ps) Li^T - I||_2 (its Frobenius norm, with
    the rounding of forming it), which divides the bound by 1 - e0.
    """
    N0, N1, N2, W, e0, n = forms
    C = N0 - np.einsum('ki,kiab->kab', a, N1) + np.einsum('ki,kj,kijab->kab', a, a, N2)
    lam = np.linalg.eigvalsh(0.5 * (C + np.swapaxes(C, -1, -2)))[:, -1]
    allowance = ROUNDING_C * (n + 2) * EPS * W
    return (lam + allowance) / (1.0 - e0)


def _forms(seq: SampledSequence, now: NDArray, nxt: NDArray) -> tuple:
    """
    Return `_block_forms` of the sample pairs, FORMS_BLOCK pairs at a time.

    The same arithmetic per pair; blocks keep the temporaries in cache (2.4x faster for a
    10-state plant at 287,000 samples than all pairs at once); each block is written into the
    result in place (no list of blocks to concatenate: half the peak memory).
    """
    out: list[NDArray] = []
    size = None
    for i in range(0, max(len(now), 1), FORMS_BLOCK):
        part = _block_forms(seq, now[i:i + FORMS_BLOCK], nxt[i:i + FORMS_BLOCK])
        if not out:
            out = [np.empty((len(now),) + p.shape[1:]) for p in part[:5]]
            size = part[5]
        for o, p in zip(out, part[:5]):
            o[i:i + len(p)] = p
    return tuple(out) + (size,)


def _block_forms(seq: SampledSequence, now: NDArray, nxt: NDArray) -> tuple:
    """
    N0, N1_i, N2_ij of V_next / V_now for the pairs (now[j], nxt[j]) of samples, and bounds.

    With y0 = D0 M_a x and V_now = g0 y0^T Ps0 y0 = |sqrt(g0) L^T y0|^2, V_next = y1^T (g1 Ps1) y1
    for y1 = D1 (Phi_ab - Gam_b diag(a) K M_a^-1) D0^-1 y0: every product is formed from O(1)
    matrices whose entries carry their own relative accuracy. The bounds (Frobenius norms of
    the factors' absolute values) give the rounding allowance in `_lambda_max`.
    """
    tr = seq.trans
    D0, D1 = seq.Dl[now], seq.Dl[nxt]
    fa, fb = seq.fidx[now], seq.fidx[nxt]
    Li = seq.Li[now] / np.sqrt(seq.gamma[now])[:, None, None]
    LiT = np.swapaxes(Li, -1, -2)
    Qs = seq.gamma[nxt][:, None, None] * seq.Ps[nxt]
    Phis = D1[:, :, None] * tr.Phi[fa, fb] / D0[:, None, :]
    Gb = tr.Gam[fb]
    K0 = seq.Kt[now] / D0[:, None, :]
    m = K0.shape[1]
    Cs = [np.einsum('kj,kn->kjn', D1 * Gb[:, :, i], K0[:, i, :]) for i in range(m)]
    QPhi = Qs @ Phis
    N0 = Li @ (np.swapaxes(Phis, -1, -2) @ QPhi) @ LiT
    N1 = np.stack([np.swapaxes(C, -1, -2) @ QPhi for C in Cs], axis=1)
    N1 = Li[:, None] @ (N1 + np.swapaxes(N1, -1, -2)) @ LiT[:, None]
    QC = [Qs @ C for C in Cs]
    N2 = np.stack([np.stack([np.swapaxes(Cs[i], -1, -2) @ QC[j] for j in range(m)], 1)
                   for i in range(m)], axis=1)
    N2 = Li[:, None, None] @ N2 @ LiT[:, None, None]

    def fro(M: NDArray) -> NDArray:
        return np.sqrt(np.einsum('...ij,...ij->...', M, M))
    a_max = 0.5 + ETA_SEARCH_MAX
    T_abs = np.abs(Phis) + a_max * sum(np.abs(C) for C in Cs)
    Li_abs = np.abs(Li)
    W = fro(Li_abs @ np.swapaxes(T_abs, -1, -2) @ np.abs(Qs) @ T_abs @ np.swapaxes(Li_abs, -1, -2))
    g0Ps = seq.gamma[now][:, None, None] * seq.Ps[now]
    I0 = Li @ g0Ps @ LiT
    I0 = 0.5 * (I0 + np.swapaxes(I0, -1, -2)) - np.eye(I0.shape[-1])
    # ||I0||_2 <= ||I0||_F (no SVD per sample), the factor bounding the rounding of the sum.
    n = I0.shape[-1]
    e0 = (fro(I0) * (1.0 + (n * n + 2) * EPS)
          + ROUNDING_C * (n + 2) * EPS * fro(Li_abs @ np.abs(g0Ps) @ np.swapaxes(Li_abs, -1, -2)))
    if not np.all(e0 < 0.5):
        raise DesignError('the Lyapunov matrices of the sampled loop are too badly conditioned'
                          ' in their frame to bound the rounding; no sampled certificate')
    return N0, N1, N2, W, e0, seq.Ps.shape[-1]


def sample_times(T: float, dt: float) -> NDArray:
    """
    Maneuver times of the samples 0 .. T as the controller computes them from stamps k * dt_ns.

    (the lockstep plant rounds dt to whole ns).
    """
    dt_ns = round(dt * 1e9)
    count = int(math.floor(T * 1e9 / dt_ns + 1e-9)) + 1
    return np.arange(count) * dt_ns * 1e-9


def _check_memory(design: Design, samples: int, dt: float) -> None:
    """Refuse a sampled certificate whose per-sample matrices would not fit in memory."""
    n, m = design.n, design.m
    need = samples * 8.0 * n * n * (4 + m + m * m)
    try:
        physical = float(os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES'))
    except (ValueError, OSError, AttributeError):
        physical = 16e9
    limit = min(MAX_SEQUENCE_BYTES, 0.5 * physical)
    if need > limit:
        raise DesignError(
            f'the sampled certificate checks every sample: {samples} samples of T ='
            f' {design.T:g} s at dt = {dt:g} s for n = {n}, m = {m} need about'
            f' {need / 1e9:.3g} GB (limit {limit / 1e9:.3g} GB); a larger sample time or a'
            ' shorter T (a smaller initial set gives a larger gamma0 and a shorter T)')


def sampled_sequence(design: Design, dt: float, ts: NDArray | None = None,
                     pairs: tuple[NDArray, NDArray] | None = None,
                     level: float = LEVEL, trans: _Transitions | None = None) -> SampledSequence:
    """
    Return the per-sample data of the design's ZOH loop at the sample times ts (default 0 .. T).

    The steps pair each sample with the next one, or the index pairs given. `level` is the
    level of V on which the sector is computed (E_k = {V_k <= level}).
    """
    ts = sample_times(design.T, dt) if ts is None else np.asarray(ts, float)
    _check_memory(design, ts.size, dt)
    g, K = _gains_at(design, ts)
    n = design.n
    keys, Pi = _pi_at(design, g)
    trans = _Transitions(design, float(dt)) if trans is None else trans
    fidx = trans.index(keys)
    Dl = np.empty((ts.size, n))
    Kt = np.empty_like(K)
    for f, key in enumerate(trans.keys):
        sel = fidx == f
        if sel.any():
            Dl[sel] = trans.frames[key].D(g[sel])
            Kt[sel] = dd_matmul(K[sel], *trans.Minv[f])
    Ps = g[:, None, None] * Pi
    try:
        L = np.linalg.cholesky(Ps)
    except np.linalg.LinAlgError as exc:
        raise DesignError('the tabulated P(gamma) is not positive definite in its frame at a'
                          ' sample; no sampled certificate') from exc
    Li = np.linalg.inv(L)
    cond_L = np.sqrt(np.einsum('kij,kij->k', L, L) * np.einsum('kij,kij->k', Li, Li))
    # Sector (proof of Theorem 2): on E_k = {V_k <= level}, |k_i x| <= s_i with
    # s_i^2 = level k_i P^-1 k_i^T / (2 n g); there sat((1/2 + eta) k_i x) = a_i k_i x with
    # a_i in [min(1/2 + eta, 1/s_i), 1/2 + eta], inside [min(1/2, 1/s_i), 1/2 + eta] for
    # every eta >= 0 (s_i <= 2 when tr(B^T P B) = 2 n g: the paper's sector [1/2, 1/2 + eta]).
    # In the frame k_i x = (Kt_k D_k^-1)_i y; s_i is rounded up by its allowance.
    W = Li @ np.swapaxes(Kt / Dl[:, None, :], -1, -2)
    kk = np.einsum('kni,kni->ki', W, W)
    s = np.sqrt(level * kk / (2 * n * g[:, None]))
    s = s * (1.0 + ROUNDING_C * (n + 2) * EPS * (1.0 + cond_L[:, None]))
    lo = np.minimum(0.5, 1.0 / s)
    if pairs is None:
        k = np.arange(ts.size - 1)
        pairs = (k, k + 1)
    seq = SampledSequence(ts, g, K, fidx, Dl, Kt, Ps, Li, cond_L, lo, trans, (),
                          pairs[0], _vertex_sets(design.m), float(dt), float(level))
    seq.step = _forms(seq, *pairs)
    return seq


# --- continuous time -----------------------------------------------------------------------------
def _eps_decay(design: Design, T: float) -> tuple[float, float]:
    """(eps, T_bound): dV/dt <= -eps gamma V with eps = 1 - T_bound/T (Theorem 2, Remark 1)."""
    bound = design.T_f if design.schedule == 'refined' else design.T_theorem2
    return 1.0 - bound / T, bound


def _psi_log_integral(design: Design, gammas: NDArray) -> NDArray:
    """
    I(gamma) = int_gamma0^gamma psi(w)/w dw, psi = psi_f (refined) or 1 + delta_c/2n.

    Then int_0^t gamma = (T/T_bound) I(gamma(t)) along either schedule (dt = (T/T_bound)
    psi(gamma)/gamma^2 dgamma). Refined: 16-point Gauss-Legendre on pieces of 1/64 of a
    unit of ln gamma, accumulated, interpolated linearly in ln gamma.
    """
    gammas = np.atleast_1d(np.asarray(gammas, float))
    g0 = design.gamma0
    if design.schedule == 'reciprocal':
        return (1.0 + design.delta_c / (2 * design.n)) * np.log(gammas / g0)
    top = math.log(max(float(gammas.max()), g0) / g0)
    pieces = max(1, int(math.ceil(64 * top)))
    edges = np.linspace(0.0, top, pieces + 1)
    x, w = np.polynomial.legendre.leggauss(16)
    half = 0.5 * (edges[1:] - edges[:-1])
    v = half[:, None] * x[None, :] + 0.5 * (edges[1:] + edges[:-1])[:, None]
    method = design.method
    assert isinstance(method, NestedPLEDesign)   # the refined schedule is the nested PLEs'
    psi = method.psi_table.many(np.exp(-v).ravel() / g0)[:, 0].reshape(v.shape)
    cum = np.concatenate([[0.0], np.cumsum(np.sum(half[:, None] * w[None, :] * psi, axis=1))])
    return np.interp(np.log(gammas / g0), edges, cum)


def _remaining(design: Design, gammas: NDArray | float, T: float) -> NDArray:
    """T - t(gamma) along the design's schedule stretched to T (both scale with T)."""
    gammas = np.atleast_1d(np.asarray(gammas, float))
    if design.schedule == 'reciprocal':
        return T * design.gamma0 / gammas
    return T * np.array([design.method.psi_integral(1.0 / g) for g in gammas]) / design.T_f


def continuous_bound(design: Design, gamma_c: NDArray | float, T: float | None = None
                     ) -> tuple[NDArray, NDArray]:
    """
    Certified (||x(T_c)||, ||x(T)||)/||x(0)|| for the truncation at gamma_c, prescribed T.

    ||x(t)||^2 <= V(t)/(2 n gamma lambda_min(P(gamma))), V(0) <= 2 n gamma0 lambda_max(P0)
    ||x(0)||^2, V(T_c) <= V(0) exp(-eps int_0^T_c gamma) and V(T) <= V(T_c) exp(-gamma_c
    (T - T_c)) (Remark 2).
    """
    T = design.T if T is None else float(T)
    gc = np.atleast_1d(np.asarray(gamma_c, float))
    eps, bound = _eps_decay(design, T)
    integral = (T / bound) * _psi_log_integral(design, gc)
    lmax0 = _lmax_estimate(design, design.gamma0)
    lminc = _lmin_estimates(design, gc)
    pre = design.gamma0 * lmax0 / (gc * lminc)
    at_tc = np.sqrt(pre * np.exp(-eps * integral))
    at_t = at_tc * np.exp(-0.5 * gc * _remaining(design, gc, T))
    return at_tc, at_t


def _lmax_estimate(design: Design, gamma: float) -> float:
    """lambda_max(P(gamma)) from the frame's factors in double (searches; not verified)."""
    frame, Pi, _ = unit_solution(design.ple, gamma)
    R = np.linalg.cholesky(Pi).T @ (frame.D(gamma)[:, None] * frame.M)
    return float(gamma * np.linalg.norm(R, 2) ** 2)


def _sequence_lmin(design: Design, seq: SampledSequence, idx: NDArray) -> NDArray:
    """lambda_min(P_k) at the samples idx of seq (searches; not verified), as `estimated_lmin`."""
    idx = np.atleast_1d(np.asarray(idx, dtype=int))
    g = seq.gamma[idx]
    keys = np.array(seq.trans.keys, dtype=object)[seq.fidx[idx]]
    return estimated_lmin(design.ple, g, seq.Ps[idx] / g[:, None, None], keys)


def _lmin_estimates(design: Design, gammas: NDArray) -> NDArray:
    """lambda_min(P(gamma)) at many gammas from the frames' factors (searches; not verified)."""
    sols = [unit_solution(design.ple, g) for g in gammas]
    keys = np.array([f.key for f, _, _ in sols], dtype=object)
    return estimated_lmin(design.ple, np.asarray(gammas, float),
                          np.array([Pi for _, Pi, _ in sols]), keys)


# --- the certificate ------------------------------------------------------------------------
@dataclass
class Certificate:
    """
    What is certified for one design at one sample time (0: continuous time).

    epsilon_certified bounds ||x(T)||/||x(0)|| and x_Tc_bound ||x(T_c)||/||x(0)|| for every
    x(0) in E(gamma0), which contains Omega (omega_level = max over Omega of V(0) <= 4).
    Sampled: V_(k+1) <= rho_k V_k at every sample k before T_c with rho_k <= 1 (largest:
    rho_max) and rho_c < 1 for the frozen loop after T_c; the factors are those of eta_max
    and hold for every eta in [0, eta_max]. `V_bound` is the certified envelope of V at the
    samples (continuous time: of V(t)).

    The ingredients (docs/certificate.md): lambda_max_P0 >= lambda_max(P(gamma0)) and
    lambda_min_Pc <= lambda_min(P(gamma_c)) of the exact nested-PLE solution (and of the P the
    sampled chain uses), decay_factor the bound on V(T_c)/V(0) (continuous) or the product of
    the per-sample factors up to T (sampled), and epsilon_certified =
    sqrt(gamma0 lambda_max_P0 decay_factor / (gamma_c lambda_min_Pc)), times
    exp(-gamma_c (T - T_c)/2) in continuous time.
    """

    sample_time: float
    eta: float
    eta_max: float | None
    epsilon: float | None
    epsilon_certified: float
    x_Tc_bound: float
    gamma_c: float
    T: float
    T_c: float
    omega_level: float
    rho_max: float = 0.0
    rho_c: float = 0.0
    gamma0: float = 0.0
    lambda_max_P0: float = 0.0
    lambda_min_Pc: float = 0.0
    decay_factor: float = 0.0
    rounding: float = 0.0
    log_envelope: NDArray = field(repr=False, default_factory=lambda: np.empty(0))
    _continuous: Any = field(repr=False, default=None)

    def V_bound(self, t: NDArray | float, V0: float) -> NDArray:
        """
        Certified upper envelope of V for a run with V(0) = V0 (t in maneuver time).

        Sampled: a bound of V at the samples only, V_k <= V0 prod_(j<k) rho_j, returned for
        the last sample at or before t (samples k dt; after the last sample <= T the frozen
        factor rho_c per sample). Between samples V is not bounded by it.
        """
        t = np.atleast_1d(np.asarray(t, float))
        if self.sample_time > 0:
            k = np.floor(np.maximum(t, 0.0) / self.sample_time + 1e-6).astype(np.int64)
            last = self.log_envelope.size - 1
            out = self.log_envelope[np.minimum(k, last)]
            extra = np.maximum(k - last, 0)
            out = out + (extra * math.log(self.rho_c) if self.rho_c > 0 else
                         np.where(extra > 0, -np.inf, 0.0))
            return V0 * np.exp(out)
        return V0 * np.exp(self._continuous(t))

    def to_dict(self) -> dict:
        """Return the JSON the design record and `ptstab design --json` carry."""
        return {'sample_time': self.sample_time, 'epsilon': self.epsilon,
                'epsilon_certified': self.epsilon_certified, 'x_Tc_bound': self.x_Tc_bound,
                'eta_max': self.eta_max, 'omega_level': self.omega_level,
                'rho_max': self.rho_max, 'rho_c': self.rho_c,
                'lambda_max_P0': self.lambda_max_P0, 'lambda_min_Pc': self.lambda_min_Pc,
                'decay_factor': self.decay_factor, 'rounding': self.rounding,
                'envelope': 'continuous' if self.sample_time == 0 else 'at samples'}

    def chain(self) -> float:
        """Return epsilon from the ingredients by the formula of docs/certificate.md."""
        out = math.sqrt(self.gamma0 * self.lambda_max_P0 * self.decay_factor
                        / (self.gamma_c * self.lambda_min_Pc))
        if self.sample_time == 0:
            out *= math.exp(-0.5 * self.gamma_c * (self.T - self.T_c))
        return out


def _omega_level(design: Design, ext: Extremes) -> float:
    """
    Return an upper bound of the max over Omega of V(0) = 2 n gamma0 x^T P(gamma0) x.

    From the verified factor R = L^T G of P(gamma0) = gamma0 R^T R (ext), with ext's relative
    allowance: for the exact P(gamma0) and for the P the sampled chain starts from
    (x^T P x = gamma0 |R x|^2).
    """
    omega, n, g0 = design.spec.omega, design.n, ext.gamma
    grow = (1.0 + ext.error) * (1.0 + ROUNDING_C * (n + 2) * EPS)
    if isinstance(omega, Ball):
        return 2 * n * g0 * omega.D ** 2 * ext.lmax
    with mp.workdps(VERIFY_DIGITS):
        R = mp.matrix(ext.R_max.tolist())
        if isinstance(omega, Ellipsoid):
            C = mp.cholesky(mp.matrix(omega.Q.tolist()))
            RC = np.array((R * mp.inverse(C).T).tolist(), float)
            top = float(np.linalg.svd(RC, compute_uv=False)[0]) ** 2
        else:
            assert isinstance(omega, PointSet)
            pts = mp.matrix(np.asarray(omega.points, dtype=float).T.tolist())
            Y = np.array((R * pts).tolist(), float)
            top = float(np.max(np.sum(Y * Y, axis=0)))
    # x^T P(gamma0) x = gamma0 |R x|^2
    return 2 * n * g0 * g0 * top * grow


class LevelExcess(DesignError):
    """The verified max of V(0) over Omega is above the level limit (``level``: by how much)."""

    def __init__(self, level: float) -> None:
        super().__init__('the initial set is not inside E(gamma0) within rounding: the max of'
                         f' V(0) over it is {level:.12g} > {LEVEL:g}; choose a smaller gamma0')
        self.level = level


def _check_level(level: float) -> None:
    if not level <= LEVEL:
        raise LevelExcess(level)


def _refuse_degenerate(cert: 'Certificate') -> None:
    """Refuse a bound >= 1 (it certifies nothing), naming what would work."""
    if cert.epsilon_certified >= 1.0 or cert.x_Tc_bound >= 1.0:
        what = ('a smaller sample time or a later T (T_c chosen: T_c = 0)' if cert.sample_time
                else 'a later T or a later T_c')
        rate = f' at dt = {cert.sample_time:g} s' if cert.sample_time else ''
        raise DesignError(f'no useful certificate{rate}: the certified ||x(T)||/||x(0)|| <='
                          f' {cert.epsilon_certified:.3g} and ||x(T_c)||/||x(0)|| <='
                          f' {cert.x_Tc_bound:.3g} (a bound >= 1 certifies nothing); try {what}')


def _check_law(design: Design) -> None:
    if design.law != 'xie_zhou':
        raise DesignError(f'the certificate is for law xie_zhou (this paper), not {design.law}')


def certify_continuous(design: Design, epsilon: float | None = None) -> Certificate:
    """Return the continuous-time certificate of the design as it is (its T and T_c)."""
    _check_law(design)
    eps, bound = _eps_decay(design, design.T)
    T, T_c, gc, g0 = design.T, design.T_c, design.gamma_c, design.gamma0
    e0 = verified_extremes(design.ple, g0)
    ec = verified_extremes(design.ple, gc)
    level = _omega_level(design, e0)
    _check_level(level)
    decay = math.exp(-eps * (T / bound) * float(_psi_log_integral(design, np.array([gc]))[0]))
    at_tc = math.sqrt(g0 * e0.lmax * decay / (gc * ec.lmin))
    at_t = at_tc * math.exp(-0.5 * gc * (T - T_c))

    def log_envelope(t: NDArray) -> NDArray:
        before = np.clip(t, 0.0, T_c)
        gam = design.run_table.many(np.log(T - before))[:, 0]
        gam[before >= T_c] = gc
        out = -eps * (T / bound) * _psi_log_integral(design, gam)
        return out - gc * np.maximum(t - T_c, 0.0)
    cert = Certificate(0.0, design.eta, None, epsilon, at_t, at_tc, gc, T, T_c, level,
                       gamma0=g0, lambda_max_P0=e0.lmax, lambda_min_Pc=ec.lmin,
                       decay_factor=decay, rounding=max(e0.error, ec.error),
                       _continuous=log_envelope)
    _refuse_degenerate(cert)
    return cert


def certify(design: Design, sample_time: float, epsilon: float | None = None,
            seq: SampledSequence | None = None, with_eta_max: bool = True,
            eta: float | None = None) -> Certificate:
    """
    Return the certificate of the design as it is, at the sample time.

    As it is: its T, T_c; eta: the design's unless given.

    sample_time 0: continuous time. Raises DesignError when the sampled loop is not
    certified: a sample before T_c without a verified decrease (rho_k > 1), or a frozen loop
    with rho_c >= 1.
    """
    _check_law(design)
    if sample_time == 0:
        return certify_continuous(design, epsilon)
    eta = design.eta if eta is None else float(eta)
    seq = sampled_sequence(design, sample_time) if seq is None else seq
    k_t = seq.ts.size - 1
    Pi0 = seq.Ps[0] / seq.gamma[0]
    e0 = verified_extremes(design.ple, float(seq.gamma[0]), Pi_used=Pi0)
    level = _omega_level(design, e0)
    if level > seq.level:
        # The sector holds on {V_k <= level}: the chain starts there (level is 4 up to its
        # rounding allowance when gamma0 is the largest admissible one).
        seq = sampled_sequence(design, sample_time, level=level, trans=seq.trans)
    eta_max = _eta_max(design, seq, epsilon) if with_eta_max else None
    # The factors of the largest accepted eta bound every smaller one (nested sector boxes).
    eta_run = max(eta, eta_max) if eta_max is not None and eta_max >= 0 else eta
    res = _evaluate(design, seq, eta_run)
    if isinstance(res, str):
        raise DesignError(res)
    log_env, rho_c, k_c, rho_max = res
    Pic = seq.Ps[k_t] / seq.gamma[k_t]
    ec = verified_extremes(design.ple, float(seq.gamma[k_t]), Pi_used=Pic)
    # rho_c with the exact P(gamma_c) instead of the tabulated one: V changes by at most the
    # factor (1 + err)/(1 - err) between the two.
    rho_c = rho_c * (1.0 + ec.error) / (1.0 - ec.error)
    log_T = log_env[k_t]
    h = design.T - seq.ts[k_t]
    if h > 1e-9 * seq.dt:
        # T between two samples (after T_c): the held input over the remaining h, exactly.
        part = sampled_sequence(design, h, seq.ts[[k_t]], pairs=(np.array([0]), np.array([0])),
                                level=seq.level)
        log_T += math.log(float(part.factors(eta_run, 'hold', np.array([0]))[0]))
    # The chain starts from gamma0: the table's g_0 differs from it by rounding, folded into
    # lambda_max_P0 (still an upper bound).
    g0 = design.gamma0
    lmax0 = e0.lmax * max(1.0, float(seq.gamma[0]) / g0)
    decay = math.exp(log_T)
    at_t = math.sqrt(g0 * lmax0 * decay / (design.gamma_c * ec.lmin))
    # ||x(T_c)||: the first sample at or after T_c is frozen (gamma_c, K_c), its V that of the
    # last sample, whose lambda_min is verified (ec); another V gets its own verification.
    k_b = min(k_c, k_t)
    if seq.gamma[k_b] == seq.gamma[k_t] and np.array_equal(seq.Ps[k_b], seq.Ps[k_t]):
        lmin_b = ec.lmin
    else:
        lmin_b = verified_extremes(design.ple, float(seq.gamma[k_b]),
                                   Pi_used=seq.Ps[k_b] / seq.gamma[k_b]).lmin
    cert = Certificate(seq.dt, eta, eta_max, epsilon, at_t,
                       _bound_at(seq, log_env, k_b, g0 * lmax0, lmin_b), design.gamma_c, design.T,
                       design.T_c, level, rho_max, rho_c, log_envelope=log_env, gamma0=g0,
                       lambda_max_P0=lmax0, lambda_min_Pc=ec.lmin, decay_factor=decay,
                       rounding=max(e0.error, ec.error))
    _refuse_degenerate(cert)
    return cert


def _bound_at(seq: SampledSequence, log_env: NDArray, k: int, g_lmax0: float,
              lmin: float) -> float:
    """
    ||x(t_k)||/||x(0)|| <= sqrt(g_0 lmax(P_0) e^(log_env_k) / (g_k lmin(P_k))).

    Verified when g_lmax0 and lmin are (certify); an estimate in the searches.
    """
    return math.sqrt(g_lmax0 * math.exp(log_env[k]) / (seq.gamma[k] * lmin))


def _evaluate(design: Design, seq: SampledSequence, eta: float):
    """(ln V_k/V_0 at the samples, rho_c, first frozen sample, max rho_k), or why not."""
    ts = seq.ts
    k_c = int(np.searchsorted(ts, design.T_c, side='left'))
    if k_c >= ts.size:
        return f'T_c = {design.T_c:g} lies after the last sample before T = {design.T:g}'
    step = seq.factors(eta)[:k_c]
    rho_c = float(seq.factors(eta, 'hold', np.array([k_c]))[0])
    bad = np.nonzero(step > 1.0)[0]
    if bad.size:
        k = int(bad[0])
        return (f'at dt = {seq.dt:g} s and eta = {eta:g} V does not decrease at t ='
                f' {ts[k]:.6g} s (gamma = {seq.gamma[k]:.6g}, rho = {step[k]:.6g} > 1)')
    if rho_c >= 1.0:
        return (f'at dt = {seq.dt:g} s and eta = {eta:g} the loop frozen at gamma_c ='
                f' {design.gamma_c:.6g} does not decrease V (rho_c = {rho_c:.6g} >= 1)')
    log_env = np.zeros(ts.size)
    log_env[1:k_c + 1] = np.cumsum(np.log(step))
    log_env[k_c:] = log_env[k_c] + math.log(rho_c) * np.arange(ts.size - k_c)
    return log_env, rho_c, k_c, float(step.max()) if step.size else 0.0


def _eta_max(design: Design, seq: SampledSequence, epsilon: float | None) -> float:
    """
    Largest eta in [0, ETA_SEARCH_MAX] certified with the design's T_c (and epsilon).

    -1 when none is. Monotone: the sector boxes [lo, 1/2 + eta] are nested in eta.
    """
    k_t = seq.ts.size - 1
    if epsilon is not None:
        g_lmax0 = seq.gamma[0] * _lmax_estimate(design, float(seq.gamma[0]))
        lmin_t = float(_sequence_lmin(design, seq, np.array([k_t]))[0])

    def ok(eta: float) -> bool:
        res = _evaluate(design, seq, eta)
        if isinstance(res, str):
            return False
        return epsilon is None or (_bound_at(seq, res[0], k_t, g_lmax0, lmin_t)
                                   <= epsilon * (1.0 - 1e-6))
    return _largest(ok, 0.0, ETA_SEARCH_MAX)


def _largest(ok, lo: float, hi: float) -> float:
    """Largest value in [lo, hi] with ok (ok monotone decreasing), -1 if not even lo."""
    if ok(hi):
        return hi
    if not ok(lo):
        return -1.0
    while hi - lo > ETA_RTOL * max(hi, 1e-2):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    if lo > 0:
        digits = 2 - math.floor(math.log10(lo))
        lo = math.floor(lo * 10 ** digits) / 10 ** digits
    return lo


# --- choosing T_c, T and eta -------------------------------------------------------------------
class _Profile:
    """
    The schedule stretched to T on the design's tables, for choosing T_c and T.

    Both schedules depend on t only through (T - t)/T, so the sample k dt of a design with
    prescribed time T is the time k dt T_design/T of this one (up to its gamma_c). Up to
    PROFILE_STEPS steps are evaluated (every `stride`-th sample, the sum of ln rho_k between
    them by the trapezoid rule); the design chosen from it is then certified exactly.
    """

    def __init__(self, design: Design, dt: float, T: float):
        self.ts = sample_times(T, dt)
        mapped = self.ts * design.T / T
        inside = int(np.count_nonzero(mapped < design.T_c))
        self.stride = max(1, int(math.ceil((inside - 1) / PROFILE_STEPS)))
        self.idx = np.arange(0, inside - 1, self.stride)
        times = np.concatenate([mapped[self.idx], mapped[self.idx + 1]])
        j = np.arange(self.idx.size)
        self.seq = sampled_sequence(design, dt, times, pairs=(j, j + self.idx.size))
        self.g_lmax0 = float(self.seq.gamma[0]) * _lmax_estimate(design, float(self.seq.gamma[0]))
        self.lmin = _sequence_lmin(design, self.seq, np.arange(self.seq.ts.size))
        self.k_t = self.ts.size - 1

    def truncation(self, eta: float, epsilon: float | None):
        """
        (k, bound) of T_c = t_k: the first k meeting epsilon, else the best.

        None if no k is certified at all.
        """
        seq, idx = self.seq, self.idx
        logs = np.log(seq.factors(eta))
        bad = np.nonzero(logs > 0.0)[0]
        j_max = int(bad[0]) if bad.size else idx.size
        if j_max < 2:
            return None
        logs = logs[:j_max]
        if self.stride == 1:
            cum = np.concatenate([[0.0], np.cumsum(logs)])[:j_max]
        else:
            cum = np.concatenate([[0.0], np.cumsum(0.5 * self.stride * (logs[1:] + logs[:-1]))])
        j = np.arange(1, j_max)
        hold = seq.factors(eta, 'hold', j)
        ok = hold < 1.0
        if not ok.any():
            return None
        k = idx[j]
        with np.errstate(divide='ignore', invalid='ignore'):
            logb2 = (math.log(self.g_lmax0) - np.log(seq.gamma[j] * self.lmin[j])
                     + cum[j] + (self.k_t - k) * np.log(np.where(ok, hold, 1.0)))
        logb2[~ok] = np.inf
        bounds = np.exp(0.5 * logb2)
        if epsilon is not None:
            meet = np.nonzero(bounds <= epsilon * PROFILE_SAFETY)[0]
            if meet.size:
                return int(k[meet[0]]), float(bounds[meet[0]])
        best = int(np.argmin(bounds))
        return int(k[best]), float(bounds[best])


def _retimed(design: Design, T: float, T_c: float, eta: float) -> Design:
    # Deferred: certified_design builds the table of the design it returns; the others are
    # only searched from, or refused before a table is needed.
    return design.retimed(T, T_c, eta, defer_table=True)


def _continuous_truncation(design: Design, T: float, epsilon: float) -> float | None:
    """Return the smallest gamma_c up to GAMMA_C_MAX whose certified bound meets epsilon."""
    grid = np.geomspace(design.gamma0 * 1.0001, GAMMA_C_MAX, 121)
    at_t = continuous_bound(design, grid, T)[1]
    # Aimed a little below epsilon: the verified bound of the chosen design carries the
    # rounding allowance (about 1e-11) on top of this estimate.
    epsilon = epsilon * (1.0 - 1e-8)
    meet = np.nonzero(at_t <= epsilon)[0]
    if not meet.size:
        return None
    j = int(meet[0])
    if j == 0:
        return float(grid[0])
    lo, hi = math.log(grid[j - 1]), math.log(grid[j])
    while hi - lo > 1e-6:
        mid = 0.5 * (lo + hi)
        if continuous_bound(design, math.exp(mid), T)[1][0] <= epsilon:
            hi = mid
        else:
            lo = mid
    return math.exp(hi)


def _smallest_T(ok, T: float, limit: float) -> float | None:
    """Smallest integer T' > T with ok(T'), ok assumed monotone in T' (doubling, bisection)."""
    lo, step = float(math.floor(T)), 1.0
    hi = lo + step
    while not ok(hi):
        lo, step = hi, 2.0 * step
        hi = lo + step
        if hi > limit:
            return None
    while hi - lo > 1:
        mid = float(math.floor(0.5 * (lo + hi)))
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def certified_design(spec: DesignSpec, sample_time: float = 0.0, epsilon: float | None = None,
                     eta: float | None = None) -> tuple[Design, Certificate]:
    """
    Return the design of spec with T_c (and T, eta) chosen for a certified epsilon at sample_time.

    - epsilon given, spec.T_c automatic: T_c is the earliest truncation whose certified
      ||x(T)||/||x(0)|| <= epsilon (Remark 2); when no T_c < T meets it, T is the smallest
      integer that does (spec.T automatic), else a DesignError names that T.
    - sample_time > 0, no epsilon, spec.T_c automatic: the T_c of the smallest certified
      epsilon at this rate (sampled loops cannot reach every epsilon).
    - eta None: spec.eta if certified, else the largest certified eta below it (sampled);
      an eta given is certified or refused with the largest that is.
    A T_c given in spec is kept and certified; sample_time 0 and no epsilon give the design of
    spec as it is, with its certificate. DesignError (one line naming what would work) when
    the request cannot be certified.
    """
    if not (math.isfinite(sample_time) and sample_time >= 0):
        raise DesignError(f'sample_time must be a finite number >= 0 s, got {sample_time}')
    if epsilon is not None and not (math.isfinite(epsilon) and 0 < epsilon < 1):
        raise DesignError(f'epsilon must satisfy 0 < epsilon < 1, got {epsilon}')
    if sample_time > 0 and round(sample_time * 1e9) < 1:
        raise DesignError(f'sample_time must be at least 1 ns, got {sample_time}')
    base = Design(spec if eta is None else replace(spec, eta=float(eta)), defer_table=True)
    _check_law(base)
    fixed_tc = spec.T_c is not None and spec.T_c != 0
    auto_T = spec.T is None or spec.T == 0
    auto_gamma0 = spec.gamma0 is None or spec.gamma0 == 0
    try:
        for retry in range(GAMMA0_RETRIES + 1):
            try:
                if sample_time == 0:
                    design, cert = _continuous_design(base, epsilon, fixed_tc, auto_T)
                else:
                    design, cert = _sampled_design(base, sample_time, epsilon, eta is None,
                                                   fixed_tc, auto_T)
                # Deferred run tables (the base's, the searches'): the design returned has
                # its own, built here (a controller's state thread never builds one).
                design.run
                return design, cert
            except LevelExcess as exc:
                # The double level that chose gamma0 was off by more than its margin: lower
                # the automatic gamma0 by four times the verified excess and design again.
                excess = exc.level / LEVEL - 1.0
                if not auto_gamma0 or retry == GAMMA0_RETRIES or \
                        excess > GAMMA0_RETRY_MAX_EXCESS:
                    raise
                gamma0 = base.gamma0 * (1.0 - 4.0 * excess - GAMMA0_LEVEL_MARGIN)
                base = Design(replace(base.spec, gamma0=gamma0), defer_table=True)
        raise AssertionError('unreachable')   # pragma: no cover
    except MemoryError:
        raise DesignError(f'the certificate ran out of memory (n = {base.n}, T = {base.T:g} s,'
                          f' dt = {sample_time:g} s); a larger sample time or a shorter T'
                          ) from None
    except (np.linalg.LinAlgError, ArithmeticError) as exc:
        raise DesignError(f'the certificate could not be computed for this plant: {exc}'
                          ' (its nested PLEs are not resolved in double precision)') from exc


def _continuous_design(base: Design, epsilon, fixed_tc: bool, auto_T: bool):
    if epsilon is None or fixed_tc:
        cert = certify_continuous(base, epsilon)
        if epsilon is not None and cert.epsilon_certified > epsilon:
            raise DesignError(f'epsilon = {epsilon:g} is not certified with T_c = {base.T_c:g}'
                              f' (certified {cert.epsilon_certified:.3g}); set T_c = 0 to'
                              ' choose it for epsilon')
        return base, cert
    T = base.T
    gc = _continuous_truncation(base, T, epsilon)
    if gc is None:
        need = _smallest_T(lambda Tt: _continuous_truncation(base, Tt, epsilon) is not None,
                           T, 100 * T)
        if need is None or not auto_T:
            what = f'needs T >= {need:g} s' if need else f'is not met for any T <= {100 * T:g} s'
            raise DesignError(f'epsilon = {epsilon:g} {what} (gamma_c <= {GAMMA_C_MAX:g}); T ='
                              f' {T:g} s certifies at best'
                              f' {continuous_bound(base, GAMMA_C_MAX, T)[1][0]:.3g}')
        T = need
        gc = _continuous_truncation(base, T, epsilon)
        assert gc is not None   # need is where the truncation certifies epsilon
    T_c = T - float(_remaining(base, gc, T)[0])
    d = _retimed(base, T, T_c, base.eta)
    return d, certify_continuous(d, epsilon)


def _sampled_design(base: Design, dt: float, epsilon, choose_eta: bool, fixed_tc: bool,
                    auto_T: bool):
    if fixed_tc:
        return _sampled_fixed_tc(base, dt, epsilon, choose_eta)
    profiles: dict[float, _Profile] = {}

    def meets(T: float, eta: float):
        if T not in profiles:
            profiles[T] = _Profile(base, dt, T)
        found = profiles[T].truncation(eta, epsilon)
        if found is None or (epsilon is not None and found[1] > epsilon * PROFILE_SAFETY):
            return None
        return found

    T, eta = base.T, base.eta
    found = meets(T, eta)
    if found is None and choose_eta:
        best = _largest(lambda e: meets(T, e) is not None, 0.0, eta)
        if best >= 0:
            eta, found = best, meets(T, best)
    if found is None:
        at_T = profiles[T].truncation(eta, None)
        eta_ok = _largest(lambda e: meets(T, e) is not None, 0.0, eta)
        trial = 0.0 if choose_eta else eta
        need = _smallest_T(lambda Tt: meets(Tt, trial) is not None, T, 20 * T) \
            if epsilon is not None else None
        if need is None or not auto_T:
            parts = []
            if eta_ok >= 0 and not choose_eta:
                parts.append(f'at dt = {dt:g} s eta <= {eta_ok:.3g} is certified')
            if epsilon is not None:
                if need is not None:
                    parts.append(f'epsilon = {epsilon:g} needs T >= {need:g} s'
                                 f' (eta = {trial:g})')
                else:
                    parts.append(f'epsilon = {epsilon:g} is not certified at dt = {dt:g} s for'
                                 f' any T <= {20 * T:g} s')
            best_text = (f'at dt = {dt:g} s, eta = {eta:g}, T = {T:g} s the best certified is'
                         f' {at_T[1]:.3g}' if at_T else
                         f'at dt = {dt:g} s and eta = {eta:g} no sample of the schedule has a'
                         ' verified decrease of V')
            raise DesignError('; '.join([best_text] + parts))
        T, eta = need, trial
        found = meets(T, eta)
        if choose_eta:
            eta = _largest(lambda e: meets(T, e) is not None, 0.0, base.eta)
            found = meets(T, eta)
    return _verified(base, dt, epsilon, choose_eta, T, eta, found[0], profiles[T])


def _verified(base: Design, dt: float, epsilon, choose_eta: bool, T: float, eta: float, k: int,
              profile: _Profile):
    """
    Return the design at (T, T_c = t_k, eta) certified exactly.

    the profile's choice is moved to later candidates (or a smaller eta, when the design chooses
    it) if the exact certificate misses epsilon by the profile's approximation.
    """
    dt_ns = round(dt * 1e9)
    last = None
    for _ in range(50):
        T_c = k * dt_ns / 1e9
        d = _retimed(base, T, T_c, eta)
        try:
            cert = certify(d, dt, epsilon)
        except DesignError as exc:
            cert, last = None, exc
        if cert is not None and (epsilon is None or cert.epsilon_certified <= epsilon):
            return d, cert
        if cert is not None and choose_eta and cert.eta_max is not None and 0 <= cert.eta_max:
            if cert.eta_max < eta:
                d = _retimed(base, T, T_c, cert.eta_max)
                return d, certify(d, dt, epsilon)
        k += max(1, profile.stride)
        if k >= profile.idx[-1]:
            break
    raise DesignError(f'no truncation found that certifies the request at dt = {dt:g} s, T ='
                      f' {T:g} s, eta = {eta:g}' + (f': {last}' if last else ''))


def _sampled_fixed_tc(base: Design, dt: float, epsilon, choose_eta: bool):
    seq = sampled_sequence(base, dt)
    res = _evaluate(base, seq, base.eta)
    if isinstance(res, str) and choose_eta:
        eta = _eta_max(base, seq, None)
        if eta < 0:
            raise DesignError(f'{res}; no eta >= 0 is certified with T_c = {base.T_c:g}:'
                              ' set T_c = 0 to choose it for this rate')
        base = _retimed(base, base.T, base.T_c, min(eta, base.eta))
    elif isinstance(res, str):
        eta = _eta_max(base, seq, None)
        hint = f'eta <= {eta:.3g} is certified' if eta >= 0 else 'no eta >= 0 is certified'
        raise DesignError(f'{res}; with T_c = {base.T_c:g} {hint} (T_c = 0 chooses T_c for'
                          ' this rate)')
    cert = certify(base, dt, epsilon, seq)
    if epsilon is not None and cert.epsilon_certified > epsilon:
        raise DesignError(f'epsilon = {epsilon:g} is not certified at dt = {dt:g} s with'
                          f' T_c = {base.T_c:g} (certified {cert.epsilon_certified:.3g});'
                          ' set T_c = 0 to choose it for epsilon')
    return base, cert
