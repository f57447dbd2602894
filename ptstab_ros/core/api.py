# SPDX-License-Identifier: Apache-2.0
"""
The Python API: ``design``, ``simulate`` and ``margin`` on plain arrays or a python-control system.

The functions wrap the package's Design, certificate, offline loop and conservatism report
(``ptstab_ros.core.design``, ``.certificate``, ``.simulate``, ``.conservatism``) with the keywords
of the ROS parameters and the results under the keys of ``ptstab design --json`` and
``ptstab simulate --json``. Equation and theorem numbers are the printed paper's (Xie & Zhou,
*Semi-Global Exact Prescribed-Time Stabilization of Linear Systems by Bounded Linear
Time-Varying Feedback*); docs/equations.md maps each one to its code.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import importlib
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .certificate import Certificate, certified_design
from .conservatism import Conservatism, conservatism, EPSILON
from .design import Design, DesignSpec
from .initial_sets import Ball, Ellipsoid, Omega, PointSet
from .laws import StatusEvaluator
from .simulate import simulate as _simulate_design
from .system import as_matrix, as_vector, DesignError

__all__ = ['design', 'simulate', 'margin', 'CertifiedDesign', 'SimulationResult', 'Ball',
           'Ellipsoid', 'PointSet', 'DesignError']

# The keys of `ptstab design --json`, in its order: the attributes of a CertifiedDesign.
DESIGN_KEYS = ('n', 'm', 'gamma0', 'T_f', 'T_theorem2', 'T', 'T_c', 'gamma_c', 'delta_c',
               'sample_time', 'epsilon', 'epsilon_certified', 'eta', 'eta_max', 'x_Tc_bound',
               'lambda_max_P0', 'lambda_min_Pc', 'decay_factor', 'omega_level', 'rounding',
               'rho_c')
# The certificate's keys (docs/certificate.md); without a certificate only the first four.
CERTIFICATE_KEYS = ('sample_time', 'epsilon', 'epsilon_certified', 'eta', 'eta_max',
                    'x_Tc_bound', 'lambda_max_P0', 'lambda_min_Pc', 'decay_factor',
                    'omega_level', 'rounding', 'rho_c')
INGREDIENTS = ('lambda_max_P0', 'lambda_min_Pc', 'decay_factor', 'omega_level', 'rounding')


def certificate_keys(eta: float, cert: Certificate | None) -> dict:
    """
    Return the certificate's keys of ``ptstab design --json`` (and ``simulate --json``).

    Without a certificate: sample_time 0, epsilon and epsilon_certified None, eta. With one:
    also eta_max, x_Tc_bound and the ingredients of epsilon_certified (docs/certificate.md),
    rho_c for a sampled certificate.
    """
    if cert is None:
        return {'sample_time': 0.0, 'epsilon': None, 'epsilon_certified': None, 'eta': eta}
    out = {'sample_time': cert.sample_time, 'epsilon': cert.epsilon,
           'epsilon_certified': cert.epsilon_certified, 'eta': eta, 'eta_max': cert.eta_max,
           'x_Tc_bound': cert.x_Tc_bound}
    out.update({key: getattr(cert, key) for key in INGREDIENTS})
    if cert.sample_time:
        out['rho_c'] = cert.rho_c
    return out


# The laws the certificate covers (ptstab_ros.core.certificate); the others get none in
# continuous time without a target, as in `ptstab design`.
CERTIFIED_LAWS = ('xie_zhou',)


@dataclass(frozen=True)
class CertifiedDesign:
    """
    A design and its certificate, with the keys of ``ptstab design --json`` as attributes.

    Returned by :func:`design`; pass it to :func:`simulate` and :func:`margin`.

    Attributes
    ----------
    n, m : int
        State and input dimensions.
    gamma0 : float
        gamma(0), with Omega inside E(gamma0) of eq. (18).
    T_f : float
        T_f(gamma0) of Remark 1, the certified bound of the refined schedule (25).
    T_theorem2 : float
        (2n + delta_c)/(2n gamma0), the bound (19) of Theorem 2 (reciprocal schedule).
    T, T_c : float
        The prescribed time and the gain truncation time of Remark 2.
    gamma_c : float
        gamma(T_c), the frozen gain of Remark 2.
    delta_c : float
        sup over gamma > 0 of lambda_max(2 n gamma dP/dgamma P^-1), eq. (54) (Theorem 1,
        Item 6, eq. (12)).
    sample_time : float
        The sample time in s the certificate is for; 0: continuous time.
    epsilon : float or None
        The requested target ||x(T)|| <= epsilon ||x(0)||.
    epsilon_certified : float or None
        The certified bound on ||x(T)||/||x(0)|| over Omega (None: the law has no certificate).
    eta : float
        The feedback factor of u = sat(-(1/2 + eta) B^T P x).
    eta_max : float or None
        The largest eta the sampled certificate covers (None in continuous time).
    x_Tc_bound : float or None
        The certified bound on ||x(T_c)||/||x(0)||.
    lambda_max_P0, lambda_min_Pc, decay_factor, omega_level, rounding, rho_c : float or None
        The ingredients of epsilon_certified (docs/certificate.md): bounds of
        lambda_max(P(gamma0)) and lambda_min(P(gamma_c)), the bound on V(T_c)/V(0)
        (continuous) or the product of the per-sample factors (sampled), max of V(0) over
        Omega, the largest relative rounding allowance; rho_c the frozen loop's factor per
        sample (sampled only).
    design : Design
        The underlying design (P(gamma), the schedule, the run-stage table).
    certificate : Certificate or None
        The certificate (docs/certificate.md).

    Notes
    -----
    Every other attribute of the underlying Design is reached through this object too, e.g.
    ``P(gamma)``, ``gamma_bar(t)``, ``touching_point()``, ``max_sample_time()``,
    ``gamma0_max``, ``system``.

    """

    n: int
    m: int
    gamma0: float
    T_f: float
    T_theorem2: float
    T: float
    T_c: float
    gamma_c: float
    delta_c: float
    sample_time: float
    epsilon: float | None
    epsilon_certified: float | None
    eta: float
    eta_max: float | None
    x_Tc_bound: float | None
    lambda_max_P0: float | None
    lambda_min_Pc: float | None
    decay_factor: float | None
    omega_level: float | None
    rounding: float | None
    rho_c: float | None
    design: Design = field(repr=False)
    certificate: Certificate | None = field(repr=False)

    @classmethod
    def of(cls, d: Design, cert: Certificate | None) -> CertifiedDesign:
        """Return the design `d` with its certificate `cert` (None: no certificate)."""
        keys: dict[str, Any] = dict(d.summary())
        keys.update({key: None for key in CERTIFICATE_KEYS})
        keys.update(certificate_keys(d.eta, cert))
        return cls(**keys, design=d, certificate=cert)

    def summary(self) -> dict:
        """Return the keys of ``ptstab design --json``, in its order."""
        own = certificate_keys(self.eta, self.certificate)
        return {key: getattr(self, key) for key in DESIGN_KEYS
                if key not in CERTIFICATE_KEYS or key in own}

    def __getattr__(self, name: str) -> Any:
        # Only called for names that are not fields: the Design's other attributes.
        if name.startswith('__') or name in ('design', 'certificate'):
            raise AttributeError(name)
        return getattr(self.design, name)


def _state_space(sys: Any) -> tuple[NDArray, NDArray]:
    """Return (A, B) of a python-control StateSpace (anything with A, B, dt); C, D ignored."""
    dt = getattr(sys, 'dt', 0)
    if dt not in (0, None):
        raise DesignError(f'the system is discrete-time (dt = {dt}); design() needs a'
                          ' continuous-time plant dx/dt = A x + B u (dt = 0)')
    return as_matrix(sys.A, 'A of the system'), as_matrix(sys.B, 'B of the system')


def _pair(A: Any, B: Any) -> tuple[NDArray, NDArray]:
    """Return (A, B) from arrays, or from a state-space object in place of A (B not given)."""
    if hasattr(A, 'A') and hasattr(A, 'B') and not isinstance(A, np.ndarray):
        if B is not None:
            raise DesignError('give either a state-space system or A and B, not both')
        return _state_space(A)
    if B is None:
        raise DesignError('B is missing: design(A, B, ...) or design(sys, ...) with a'
                          ' StateSpace system')
    A = as_matrix(A, 'A')
    if np.ndim(B) == 1:
        B = as_matrix(B, 'B', (A.shape[0], None))   # a flat B of n entries is one column
    return A, as_matrix(B, 'B')


def _optional(value: float | None, name: str) -> float | None:
    """None for None or 0 (automatic, as the parameters' 0), else a float."""
    if value is None:
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise DesignError(f'{name} must be a number, got {value!r}') from None
    return None if number == 0 else number


def design(A: Any, B: ArrayLike | None = None, *, D: float | None = None,
           omega: Omega | None = None, T: float | None = None, T_c: float | None = None,
           gamma0: float | None = None, eta: float | None = None, u_max: float = 1.0,
           law: str = 'xie_zhou', schedule: str = 'refined', sample_time: float = 0.0,
           epsilon: float | None = None) -> CertifiedDesign:
    """
    Design the bounded prescribed-time controller for dx/dt = A x + B u, |u_i| <= u_max.

    Computes the nested PLEs' P(gamma), gamma0, delta_c, the bound T must exceed, T, T_c,
    gamma_c and the certificate ||x(T)|| <= epsilon_certified ||x(0)|| for every x(0) in
    Omega, in continuous time or for the zero-order-hold loop at `sample_time`. The keywords
    mean what the ROS parameters of the same names mean (docs/parameters.md).

    Parameters
    ----------
    A : (n, n) array_like or control.StateSpace
        The state matrix; or a python-control ``StateSpace`` (continuous time), whose A and
        B are used: its C and D are ignored (the law feeds back the whole state).
    B : (n, m) array_like, optional
        The input matrix (a flat sequence of n entries is one column). Not given with a
        StateSpace.
    D : float, optional
        Radius of the initial ball Omega = {||x|| <= D}; 1.0 when `omega` is not given.
    omega : Ball, Ellipsoid or PointSet, optional
        The initial set, instead of `D`.
    T : float, optional
        The prescribed time; None (or 0): the smallest integer above the certified bound.
    T_c : float, optional
        The gain truncation time of Remark 2; None (or 0): T - 0.2 s, or chosen for
        `epsilon` or `sample_time`.
    gamma0 : float, optional
        gamma(0); None (or 0): the largest with Omega inside E(gamma0) of eq. (18).
    eta : float, optional
        The feedback factor, u = sat(-(1/2 + eta) B^T P x), eta >= 0. None: 5.0 (the paper's);
        for a sampled loop the largest certified eta up to 5.0. A given eta is kept, or
        refused for a sampled loop that it does not certify.
    u_max : float, optional
        The input bound, |u_i| <= u_max (default 1.0).
    law : {'xie_zhou', 'zhou2020', 'song2017'}, optional
        The control law: this paper's, Zhou 2020's (Assumption 2 plants) or Song et al.'s
        (unsaturated, single input, controller form).
    schedule : {'refined', 'reciprocal'}, optional
        The gain schedule: eq. (25) of Remark 1, or gamma(t) = T gamma0/(T - t) of eq. (20).
    sample_time : float, optional
        Certify the zero-order-hold loop at this sample time in s (T_c chosen for it); 0:
        continuous time.
    epsilon : float, optional
        A certified target ||x(T)|| <= epsilon ||x(0)|| (T_c, and T when automatic, chosen
        for it); None (or 0): none.

    Returns
    -------
    CertifiedDesign
        The design with the keys of ``ptstab design --json`` as attributes.

    Raises
    ------
    DesignError
        A ValueError naming the input and what is expected: (A, B) outside Assumption 1,
        shapes that do not fit, T below the certified bound, a target that cannot be
        certified (the message names what would work), a discrete-time system.

    See Also
    --------
    simulate : the closed loop of a design.
    margin : how conservative the certified T is.

    Notes
    -----
    The controller is U(t, x) = -(1/2 + eta) B^T P(gamma_bar(t)) x, u = sat(U) (eq. (20) with
    the truncation of Remark 2), P = Y - X from the nested PLEs (8)-(9) of Theorem 1. T must
    exceed T_f(gamma0) of Remark 1 (refined schedule) or (2n + delta_c)/(2n gamma0), eq. (19)
    (reciprocal schedule, Theorem 2). The certificate is docs/certificate.md's; it covers the
    xie_zhou law (the other laws get none in continuous time without `epsilon`).

    References
    ----------
    Xie & Zhou, Semi-Global Exact Prescribed-Time Stabilization of Linear Systems by Bounded
    Linear Time-Varying Feedback: Assumption 1, Theorem 1 (eqs. (8)-(12)), eq. (18),
    Theorem 2 (eqs. (19)-(20)), Remarks 1 and 2, the example of Section 4 (eq. (26)).

    Examples
    --------
    The paper's example (eq. (26)), Omega the unit ball:

    >>> import numpy as np
    >>> from ptstab_ros.core import design
    >>> A = [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -2, -2]]
    >>> d = design(A, [0, 0, 0, 1], D=1.0)
    >>> round(d.gamma0, 4), round(d.T_f, 2), d.T, d.T_c
    (0.0857, 63.68, 64.0, 63.8)
    >>> d.epsilon_certified < 1e-4
    True

    """
    Am, Bm = _pair(A, B)
    if omega is not None and D is not None:
        raise DesignError('give D (the radius of a ball) or omega (an initial set), not both')
    if omega is None:
        omega = Ball(1.0 if D is None else D)
    sample = 0.0 if sample_time is None else sample_time
    target = _optional(epsilon, 'epsilon')
    spec = DesignSpec(A=Am, B=Bm, u_max=u_max, omega=omega, gamma0=_optional(gamma0, 'gamma0'),
                      T=_optional(T, 'T'), T_c=_optional(T_c, 'T_c'),
                      eta=5.0 if eta is None else eta, schedule=schedule, law=law)
    if law not in CERTIFIED_LAWS and not (sample or target):
        return CertifiedDesign.of(Design(spec), None)
    d, cert = certified_design(spec, sample, target, eta)
    return CertifiedDesign.of(d, cert)


@dataclass(frozen=True)
class SimulationResult:
    """
    A closed-loop run: the samples and the metrics of ``ptstab simulate --json``.

    Modelled on python-control's TimeResponseData, with one sample per row.

    Attributes
    ----------
    t : (k,) ndarray
        The sample times (maneuver time, 0 at the start).
    x : (k, n) ndarray
        The states.
    u : (k, m) ndarray
        The input the plant applies, |u_i| <= u_max for the saturated laws.
    U : (k, m) ndarray
        The unsaturated command U(t, x).
    gamma_bar : (k,) ndarray
        The truncated schedule of Remark 2 at each t.
    V : (k,) ndarray
        The Lyapunov function V = 2 n gamma_bar x^T P(gamma_bar) x of Theorem 2's proof
        (n gamma_bar x^T P0 x for zhou2020).
    u_max, E_u, x_norm_T, x_norm_T_rel : float
        max |u| and the integral of |u|^2 over [0, T] (Section 4's u_max and E_u), ||x(T)||
        and ||x(T)||/||x(0)||.
    U_max, E_U : float
        The same for the unsaturated command (Section 4's U_2,max and E_U2 for song2017).
    min_x_norm_before_T, time_saturated : float
        min ||x(t)|| over [0, T) and the time any input is saturated.
    x0 : list of float
        The initial state.
    x0_source : str
        'given', or where the run started when no x0 was given.
    sample_time, epsilon, epsilon_certified, eta, eta_max, x_Tc_bound, T, T_c, gamma_c
        The design's, as in :class:`CertifiedDesign`.
    lambda_max_P0, lambda_min_Pc, decay_factor, omega_level, rounding, rho_c
        The certificate's ingredients, as in :class:`CertifiedDesign`.
    dt : float or None
        The sample time of a sampled run; None: continuous time.

    """

    t: NDArray
    x: NDArray
    u: NDArray
    U: NDArray
    gamma_bar: NDArray
    V: NDArray
    u_max: float
    E_u: float
    x_norm_T: float
    x_norm_T_rel: float
    U_max: float
    E_U: float
    min_x_norm_before_T: float
    time_saturated: float
    x0: list
    x0_source: str
    sample_time: float
    epsilon: float | None
    epsilon_certified: float | None
    eta: float
    eta_max: float | None
    x_Tc_bound: float | None
    lambda_max_P0: float | None
    lambda_min_Pc: float | None
    decay_factor: float | None
    omega_level: float | None
    rounding: float | None
    rho_c: float | None
    T: float
    T_c: float
    gamma_c: float
    law: str
    dt: float | None

    def to_dict(self) -> dict:
        """Return the keys of ``ptstab simulate --json`` (U_max, E_U for an unsaturated law)."""
        own = [key for key in CERTIFICATE_KEYS if getattr(self, key) is not None
               or key in ('epsilon', 'epsilon_certified')]
        if self.epsilon_certified is None:   # no certificate: the command prints no bounds
            own = ['sample_time', 'epsilon', 'epsilon_certified', 'eta']
        keys = ['u_max', 'E_u', 'x_norm_T', 'x_norm_T_rel', 'x0', 'x0_source', *own, 'T',
                'T_c', 'gamma_c']
        out = {key: getattr(self, key) for key in keys}
        if self.law == 'song2017':
            out.update(U_max=self.U_max, E_U=self.E_U)
        return out

    def to_pandas(self) -> Any:
        """
        Return the samples as a pandas DataFrame.

        Returns
        -------
        pandas.DataFrame
            Indexed by t, with columns x1..xn, u1..um, U1..Um, gamma_bar, V.

        Raises
        ------
        ImportError
            pandas is not installed.

        """
        pd = importlib.import_module('pandas')   # optional: not a dependency
        columns: dict[str, NDArray] = {}
        for name, values in (('x', self.x), ('u', self.u), ('U', self.U)):
            for i in range(values.shape[1]):
                columns[f'{name}{i + 1}'] = values[:, i]
        columns.update(gamma_bar=self.gamma_bar, V=self.V)
        return pd.DataFrame(columns, index=pd.Index(self.t, name='t'))

    def plot(self, path: str | None = None) -> Any:
        """
        Plot ||x(t)||, u(t) with U(t), gamma_bar(t) and V(t), one panel each.

        Parameters
        ----------
        path : str, optional
            Also save the figure there (PNG, PDF, ... by its suffix).

        Returns
        -------
        matplotlib.figure.Figure

        """
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
        tiny = np.finfo(float).tiny
        ax[0].semilogy(self.t, np.maximum(np.linalg.norm(self.x, axis=1), tiny))
        ax[0].set_ylabel('||x(t)||')
        for i in range(self.u.shape[1]):
            ax[1].plot(self.t, self.u[:, i], label=f'u{i + 1}')
            ax[1].plot(self.t, self.U[:, i], ls='--', lw=0.8, label=f'U{i + 1} (unsaturated)')
        ax[1].set_ylabel('u(t)')
        ax[1].legend(loc='upper right', fontsize=8)
        ax[2].semilogy(self.t, self.gamma_bar)
        ax[2].set_ylabel('gamma_bar(t)')
        ax[3].semilogy(self.t, np.maximum(self.V, tiny))
        ax[3].set_ylabel('V(t)')
        ax[3].set_xlabel('t [s]')
        for a in ax:
            a.axvline(self.T, color='r', lw=0.8, ls='--')
            a.axvline(self.T_c, color='orange', lw=0.8, ls='--')
            a.grid(True, which='both', alpha=0.3)
        ax[0].set_title(f'{self.law}: T = {self.T:g} s, T_c = {self.T_c:g} s')
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=110)
        return fig


def _as_design(d: Any) -> tuple[Design, CertifiedDesign]:
    if isinstance(d, CertifiedDesign):
        return d.design, d
    if isinstance(d, Design):
        return d, CertifiedDesign.of(d, None)
    raise DesignError(f'expected a design (the result of design()), got {type(d).__name__}')


def simulate(design: Any, x0: ArrayLike | None = None, dt: float | None = None, *,
             t_end: float | None = None, eta: float | None = None,
             rtol: float = 1e-10) -> SimulationResult:
    """
    Run the closed loop dx/dt = A x + B u(t, x) of a design offline.

    Parameters
    ----------
    design : CertifiedDesign
        The result of :func:`design` (a ``Design`` is accepted too).
    x0 : (n,) array_like, optional
        The initial state; None: the point where Omega touches E(gamma0) (eq. (18)), the
        hardest initial state the certificate covers.
    dt : float, optional
        The sample time of the zero-order-hold loop the ROS nodes run (the input held over
        each sample, the plant integrated exactly); None: continuous time (adaptive DOP853).
    t_end : float, optional
        The end time (default T + 1 s; an unsaturated law is run on [0, T]).
    eta : float, optional
        Another feedback factor for the run (default: the design's).
    rtol : float, optional
        The integrator's relative tolerance (continuous time).

    Returns
    -------
    SimulationResult
        Arrays t, x, u, U, gamma_bar, V and the metrics of ``ptstab simulate --json`` as
        attributes; ``plot()``, ``to_pandas()``.

    Raises
    ------
    DesignError
        x0 of the wrong size or not finite, dt or t_end not > 0.

    Notes
    -----
    A sampled run at a dt the design is not certified for (``design(..., sample_time=dt)``)
    may chatter at the bound near T: the frozen gain of Remark 2 is the largest one
    (``max_sample_time()``).

    References
    ----------
    Xie & Zhou: the closed loop (23) of Theorem 2 with the truncation of Remark 2; Section 4's
    u_max and E_u.

    Examples
    --------
    A double integrator, its 100-Hz loop certified and run:

    >>> from ptstab_ros.core import design, simulate
    >>> d = design([[0, 1], [0, 0]], [0, 1], D=1.0, sample_time=0.01)
    >>> r = simulate(d, [0.6, -0.6], dt=0.01)
    >>> r.x_norm_T_rel <= d.epsilon_certified, r.u_max <= 1.0
    (True, True)

    """
    d, certified = _as_design(design)
    if x0 is None:
        start, source = d.touching_point(), 'the point where Omega touches E(gamma0)'
    else:
        start, source = as_vector(x0, 'x0', d.n), 'given'
    if dt is not None and not (math.isfinite(dt) and dt > 0):
        raise DesignError(f'dt must be a finite number > 0 (or None for continuous time), got'
                          f' {dt}')
    res = _simulate_design(d, start, t_end=t_end, dt=dt, eta=eta, rtol=rtol)
    status = StatusEvaluator(d)
    gamma_V = np.array([status(t, x) for t, x in zip(res.t, res.x)]).reshape(-1, 2)
    keys = {key: getattr(certified, key) for key in (
        *(k for k in CERTIFICATE_KEYS if k != 'eta'), 'T', 'T_c', 'gamma_c')}
    return SimulationResult(t=res.t, x=res.x, u=res.u, U=res.U, gamma_bar=gamma_V[:, 0],
                            V=gamma_V[:, 1], **res.metrics, x0=start.tolist(),
                            x0_source=source, eta=d.eta if eta is None else float(eta),
                            law=res.law, dt=dt, **keys)


def margin(design: Any, x0: ArrayLike | None = None, *, epsilon: float = EPSILON,
           points: int = 200, steps: int = 1000) -> Conservatism:
    """
    Compare the certified T with the T the law needs and the time-optimal limit.

    The report of ``ptstab margin`` (docs/conservatism.md).

    Parameters
    ----------
    design : CertifiedDesign
        The result of :func:`design`: Omega a ball or an ellipsoid, law xie_zhou or zhou2020.
    x0 : (n,) array_like, optional
        An initial state of interest (the paper's x(0)); its time-optimal bracket is added.
    epsilon : float, optional
        The target ||x(T')|| <= epsilon ||x(0)|| (default 1e-6).
    points : int, optional
        Boundary points of Omega tested (default 200).
    steps : int, optional
        Piecewise-constant input intervals of the time-optimal linear program (default 1000).

    Returns
    -------
    Conservatism
        ``T_certified`` (T_f of Remark 1, or the bound (19) of Theorem 2), ``T_theorem2``,
        ``observed.T_observed`` (the smallest T' for which the same law, its schedule
        stretched to T', meets epsilon on every tested point), ``optimal.lower`` and
        ``optimal.upper`` (time-optimal control of the worst point, certified lower and
        achieved upper end); ``to_dict()`` gives the keys of ``ptstab margin --json``.

    Raises
    ------
    DesignError
        A point set Omega (no smooth boundary to sample), the song2017 law, x0 of the wrong
        size.

    References
    ----------
    Xie & Zhou: Remark 1 (T_f), Theorem 2 (eq. (19)); Lemma 1 (eq. (4)) gives the
    time-optimal settling time of a scalar plant, which T_optimal bounds for this plant.

    Examples
    --------
    >>> from ptstab_ros.core import design, margin
    >>> d = design([[0, 1], [0, 0]], [0, 1], D=1.0)
    >>> m = margin(d, points=20, steps=200)
    >>> m.optimal.upper < m.observed.T_observed < m.T_certified
    True

    """
    d, _ = _as_design(design)
    return conservatism(d, x0, epsilon=epsilon, points=points, steps=steps)
