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
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .design import Design, DesignSpec, NestedPLEDesign
from .system import DesignError, zoh

__all__ = ['Certificate', 'SampledSequence', 'continuous_bound', 'sampled_sequence',
           'certify', 'certified_design', 'ETA_SEARCH_MAX', 'GAMMA_C_MAX', 'SAFETY',
           'LEVEL', 'MAX_VERTICES']

# The level of E(gamma) = {V <= LEVEL} on which the proof's sector holds (eq. defEs).
LEVEL = 4.0
# Largest gamma_c a continuous-time certificate may ask for: P(gamma) is tested to 1e6
# (README, 'What the package handles').
GAMMA_C_MAX = 1e6
# Upper end of the eta search when eta is chosen by the design (the paper's illustrative value
# is 5; a larger eta only adds actuator demand, Section 4).
ETA_SEARCH_MAX = 5.0
# Relative inflation of every computed per-sample factor: covers the rounding of the
# 2^m generalized eigenvalue problems (measured below 1e-14 against 50-digit arithmetic in
# test/test_certificate.py).
SAFETY = 1e-12
# 2^m sector vertices per sample: beyond this many inputs the vertex enumeration is refused.
MAX_VERTICES = 256
# The eta search resolves eta_max to this relative width (then rounds down to 3 digits).
ETA_RTOL = 1e-2
# Steps evaluated per schedule when T_c and T are searched (the result is certified exactly).
PROFILE_STEPS = 4000
# ... and the epsilon it aims at, a little below the target so that the exact one meets it.
PROFILE_SAFETY = 0.98


# --- P along a schedule, in the well-conditioned diagonal scaling ------------------------------
def _tables_at(design: Design, ts: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """
    (gamma_bar, B_n^T P, P) at maneuver times ts, as the controller evaluates them.

    t < T_c: the run table (t <= 0 at s = ln T, like the law); t >= T_c: gamma_c, K_c, P_c.
    """
    n, m = design.n, design.m
    ts = np.asarray(ts, float)
    s = np.log(design.T - np.clip(ts, 0.0, design.T_c))
    G = design.run_table.many(s)
    Pu = design.P_table.many(s)
    iu = np.triu_indices(n)
    P = np.zeros((ts.size, n, n))
    P[:, iu[0], iu[1]] = Pu
    P = P + np.triu(P, 1).transpose(0, 2, 1)
    g = G[:, 0].copy()
    K = G[:, 1:].reshape(-1, m, n).copy()
    frozen = ts >= design.T_c
    g[frozen] = design.gamma_c
    K[frozen] = design.K_c
    P[frozen] = design.P_c
    return g, K, P


def _scaled(P: NDArray) -> tuple[NDArray, NDArray]:
    """
    P = D Ps D with D = sqrt(diag P).

    a graded P (eigenvalues gamma .. gamma^(2 mu_c - 1)) becomes an O(1)-conditioned Ps (cond about
    16 for the paper's example at any gamma).
    """
    D = np.sqrt(np.einsum('...ii->...i', P))
    return D, P / D[..., :, None] / D[..., None, :]


def _extreme_eigs(P: NDArray) -> tuple[NDArray, NDArray]:
    """(lambda_min, lambda_max) of P, lambda_min as 1/lambda_max(P^-1) through the scaling."""
    D, Ps = _scaled(P)
    Pinv = np.linalg.inv(Ps) / D[..., :, None] / D[..., None, :]
    lmax = np.linalg.eigvalsh(P)[..., -1]
    lmin = 1.0 / np.linalg.eigvalsh(0.5 * (Pinv + np.swapaxes(Pinv, -1, -2)))[..., -1]
    return lmin, lmax


def _vertex_sets(m: int) -> NDArray:
    """Return the 2^m corners of the unit box as 0/1 rows."""
    if 2 ** m > MAX_VERTICES:
        raise DesignError(f'the sampled-data certificate enumerates 2^m sector vertices; m = {m}'
                          f' inputs gives {2 ** m} > {MAX_VERTICES}')
    return np.array([[(v >> i) & 1 for i in range(m)] for v in range(2 ** m)], float)


# --- the sampled loop ----------------------------------------------------------------------------
@dataclass
class SampledSequence:
    """
    Per-sample data of the ZOH loop at the sample times ts, shared by every eta.

    For sample k with P_k, K_k (what the controller evaluates at t_k) and the sector factors
    a_i in [lo_ki, 1/2 + eta], x_(k+1) = (Phi - Gam diag(a) K_k) x_k, and V_(k+1)/V_k is at most
    the largest eigenvalue of N0 - sum_i a_i N1_i + sum_ij a_i a_j N2_ij (`step`, in the
    orthonormal frame of V_k; `_forms`). The same with k paired with itself (`hold_forms`) is
    the loop with the gain frozen at gamma_k, i.e. after T_c = t_k.
    """

    ts: NDArray
    gamma: NDArray
    K: NDArray
    D: NDArray
    Ps: NDArray
    Li: NDArray          # inverse Cholesky factor of Ps
    lo: NDArray          # (k, m) lower sector factor min(1/2, 1/s_ik)
    lmin: NDArray        # lambda_min(P_k)
    lmax0: float         # lambda_max(P_0)
    Phi: NDArray
    Gam: NDArray
    step: tuple
    step_now: NDArray    # the sample each step starts from
    vertices: NDArray
    dt: float
    _cache: dict = field(default_factory=dict, repr=False)

    def hold_forms(self, idx: NDArray) -> tuple:
        """Return the forms of the frozen loop at the samples idx."""
        return _forms(self, idx, idx)

    def factors(self, eta: float, which: str = 'step', idx: NDArray | None = None) -> NDArray:
        """
        Return rho per sample: the largest V_next/V_now over the sector's vertices, inflated.

        The vertex with every input at its lower factor does not depend on eta and is cached.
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
        return out * (1.0 + SAFETY)


def _lambda_max(forms: tuple, a: NDArray) -> NDArray:
    N0, N1, N2 = forms
    C = N0 - np.einsum('ki,kiab->kab', a, N1) + np.einsum('ki,kj,kijab->kab', a, a, N2)
    return np.linalg.eigvalsh(0.5 * (C + np.swapaxes(C, -1, -2)))[:, -1]


def _forms(seq: SampledSequence, now: NDArray, nxt: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """
    N0, N1_i, N2_ij of V_next / V_now for the pairs (now[j], nxt[j]) of samples.

    With x = D0^-1 z, V_now = g0 z^T Ps0 z = |sqrt(g0) L^T z|^2 and V_next = y^T (g1 Ps1) y for
    y = D1 M D0^-1 z, so every product is formed from O(1) matrices: the 1 - rho_k of a
    sample (1e-7 and less) is resolved to rounding, not to rounding times cond(P).
    """
    D0, D1 = seq.D[now], seq.D[nxt]
    Li = seq.Li[now] / np.sqrt(seq.gamma[now])[:, None, None]
    LiT = np.swapaxes(Li, -1, -2)
    Qs = seq.gamma[nxt][:, None, None] * seq.Ps[nxt]
    Phis = D1[:, :, None] * seq.Phi[None] / D0[:, None, :]
    K0 = seq.K[now]
    m = K0.shape[1]
    Cs = [np.einsum('kj,kn->kjn', D1 * seq.Gam[None, :, i], K0[:, i, :] / D0) for i in range(m)]
    QPhi = Qs @ Phis
    N0 = Li @ (np.swapaxes(Phis, -1, -2) @ QPhi) @ LiT
    N1 = np.stack([np.swapaxes(C, -1, -2) @ QPhi for C in Cs], axis=1)
    N1 = Li[:, None] @ (N1 + np.swapaxes(N1, -1, -2)) @ LiT[:, None]
    QC = [Qs @ C for C in Cs]
    N2 = np.stack([np.stack([np.swapaxes(Cs[i], -1, -2) @ QC[j] for j in range(m)], 1)
                   for i in range(m)], axis=1)
    N2 = Li[:, None, None] @ N2 @ LiT[:, None, None]
    return N0, N1, N2


def sample_times(T: float, dt: float) -> NDArray:
    """
    Maneuver times of the samples 0 .. T as the controller computes them from stamps k * dt_ns.

    (the lockstep plant rounds dt to whole ns).
    """
    dt_ns = round(dt * 1e9)
    count = int(math.floor(T * 1e9 / dt_ns + 1e-9)) + 1
    return np.arange(count) * dt_ns * 1e-9


def sampled_sequence(design: Design, dt: float, ts: NDArray | None = None,
                     pairs: tuple[NDArray, NDArray] | None = None,
                     level: float = LEVEL) -> SampledSequence:
    """
    Return the per-sample data of the design's ZOH loop at the sample times ts (default 0 .. T).

    The steps pair each sample with the next one, or the index pairs given.
    """
    ts = sample_times(design.T, dt) if ts is None else np.asarray(ts, float)
    g, K, P = _tables_at(design, ts)
    n = design.n
    Phi, Gam = zoh(design.normalized.A, design.normalized.B, float(dt))
    D, Ps = _scaled(P)
    Li = np.linalg.inv(np.linalg.cholesky(Ps))
    # Sector (proof of Theorem 2): on E_k = {V_k <= level}, |k_i x| <= s_i with
    # s_i^2 = level k_i P^-1 k_i^T / (2 n g); there sat((1/2 + eta) k_i x) = a_i k_i x with
    # a_i in [min(1/2 + eta, 1/s_i), 1/2 + eta], inside [min(1/2, 1/s_i), 1/2 + eta] for
    # every eta >= 0 (s_i <= 2 when tr(B^T P B) = 2 n g: the paper's sector [1/2, 1/2 + eta]).
    W = Li @ np.swapaxes(K / D[:, None, :], -1, -2)           # L^-1 D^-1 K^T
    kk = np.einsum('kni,kni->ki', W, W)
    s = np.sqrt(level * kk / (2 * n * g[:, None]))
    lo = np.minimum(0.5, 1.0 / s)
    # lambda_min(P) = 1 / lambda_max(D^-1 Ps^-1 D^-1) = 1 / sigma_max(L^-1 D^-1)^2.
    R = Li / D[:, None, :]
    lmin = 1.0 / np.linalg.eigvalsh(R @ np.swapaxes(R, -1, -2))[:, -1]
    lmax0 = float(np.linalg.eigvalsh(P[0])[-1])
    if pairs is None:
        k = np.arange(ts.size - 1)
        pairs = (k, k + 1)
    seq = SampledSequence(ts, g, K, D, Ps, Li, lo, lmin, lmax0, Phi, Gam, (), pairs[0],
                          _vertex_sets(design.m), float(dt))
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
    return T * np.array([design.method.K(1.0 / g) for g in gammas]) / design.T_f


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
    _, lmax0 = _extreme_eigs(design.ple.P(design.gamma0)[None])
    lminc = _extreme_eigs(np.array([design.ple.P(g) for g in gc]))[0]
    pre = design.gamma0 * lmax0[0] / (gc * lminc)
    at_tc = np.sqrt(pre * np.exp(-eps * integral))
    at_t = at_tc * np.exp(-0.5 * gc * _remaining(design, gc, T))
    return at_tc, at_t


# --- the certificate ------------------------------------------------------------------------
@dataclass
class Certificate:
    """
    What is certified for one design at one sample time (0: continuous time).

    epsilon_certified bounds ||x(T)||/||x(0)|| and x_Tc_bound ||x(T_c)||/||x(0)|| for every
    x(0) in E(gamma0), which contains Omega (omega_level = max over Omega of V(0) <= 4).
    Sampled: V_(k+1) <= rho_k V_k at every sample k before T_c with rho_k <= 1 (largest:
    rho_max) and rho_c < 1 for the frozen loop after T_c; the same factors hold for every
    eta in [0, eta_max]. `V_bound` is the certified envelope of V(t).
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
    log_envelope: NDArray = field(repr=False, default_factory=lambda: np.empty(0))
    _continuous: Any = field(repr=False, default=None)

    def V_bound(self, t: NDArray | float, V0: float) -> NDArray:
        """
        Certified upper envelope of V(t) for a run with V(0) = V0 (t in maneuver time).

        Sampled: the bound at the last sample at or before t (samples k dt; after the last
        sample <= T the frozen factor rho_c per sample).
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
                'rho_max': self.rho_max, 'rho_c': self.rho_c}


def _omega_level(design: Design) -> float:
    """
    Return the max over Omega of V(0) = 2 n gamma0 x^T P x.

    With the P the controller's table holds.
    """
    return 2 * design.n * design.gamma0 * design.spec.omega.level(design.P_bar(0.0))


def _check_law(design: Design) -> None:
    if design.law != 'xie_zhou':
        raise DesignError(f'the certificate is for law xie_zhou (this paper), not {design.law}')


def certify_continuous(design: Design, epsilon: float | None = None) -> Certificate:
    """Return the continuous-time certificate of the design as it is (its T and T_c)."""
    _check_law(design)
    at_tc, at_t = continuous_bound(design, design.gamma_c)
    eps, bound = _eps_decay(design, design.T)
    T, T_c, gc = design.T, design.T_c, design.gamma_c

    def log_envelope(t: NDArray) -> NDArray:
        before = np.clip(t, 0.0, T_c)
        gam = design.run_table.many(np.log(T - before))[:, 0]
        gam[before >= T_c] = gc
        out = -eps * (T / bound) * _psi_log_integral(design, gam)
        return out - gc * np.maximum(t - T_c, 0.0)
    return Certificate(0.0, design.eta, None, epsilon, float(at_t[0]), float(at_tc[0]), gc,
                       T, T_c, _omega_level(design), _continuous=log_envelope)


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
    res = _evaluate(design, seq, eta)
    if isinstance(res, str):
        raise DesignError(res)
    log_env, rho_c, k_c, rho_max = res
    eta_max = _eta_max(design, seq, epsilon) if with_eta_max else None
    k_t = seq.ts.size - 1
    log_T = log_env[k_t]
    h = design.T - seq.ts[k_t]
    if h > 1e-9 * seq.dt:
        # T between two samples (after T_c): the held input over the remaining h, exactly.
        Phi, Gam = zoh(design.normalized.A, design.normalized.B, h)
        part = replace(seq, Phi=Phi, Gam=Gam, _cache={})
        log_T += math.log(float(part.factors(eta, 'hold', np.array([k_t]))[0]))
    at_t = math.sqrt(seq.gamma[0] * seq.lmax0 * math.exp(log_T)
                     / (seq.gamma[k_t] * seq.lmin[k_t]))
    return Certificate(seq.dt, eta, eta_max, epsilon, at_t,
                       _bound_at(seq, log_env, min(k_c, k_t)), design.gamma_c, design.T,
                       design.T_c, _omega_level(design), rho_max, rho_c, log_env)


def _bound_at(seq: SampledSequence, log_env: NDArray, k: int) -> float:
    """||x(t_k)||/||x(0)|| <= sqrt(g_0 lmax(P_0) e^(log_env_k) / (g_k lmin(P_k)))."""
    return math.sqrt(seq.gamma[0] * seq.lmax0 * math.exp(log_env[k])
                     / (seq.gamma[k] * seq.lmin[k]))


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
    def ok(eta: float) -> bool:
        res = _evaluate(design, seq, eta)
        if isinstance(res, str):
            return False
        return epsilon is None or _bound_at(seq, res[0], seq.ts.size - 1) <= epsilon * (
            1.0 - 1e-9)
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
            logb2 = (math.log(seq.gamma[0] * seq.lmax0) - np.log(seq.gamma[j] * seq.lmin[j])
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
    return design.retimed(T, T_c, eta)


def _continuous_truncation(design: Design, T: float, epsilon: float) -> float | None:
    """Return the smallest gamma_c up to GAMMA_C_MAX whose certified bound meets epsilon."""
    grid = np.geomspace(design.gamma0 * 1.0001, GAMMA_C_MAX, 121)
    at_t = continuous_bound(design, grid, T)[1]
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
    base = Design(spec if eta is None else replace(spec, eta=float(eta)))
    _check_law(base)
    fixed_tc = spec.T_c is not None and spec.T_c != 0
    auto_T = spec.T is None or spec.T == 0
    if sample_time == 0:
        return _continuous_design(base, epsilon, fixed_tc, auto_T)
    return _sampled_design(base, sample_time, epsilon, eta is None, fixed_tc, auto_T)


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
