"""The certified design: gamma0 from the initial set, delta_c, f(gamma), T_f, T, T_c, gamma_c."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq, minimize_scalar

from .chebyshev import PiecewiseChebyshev
from .ple import NestedPLE, delta_bar
from .system import DesignError, LinearSystem, as_matrix, check_names, zoh

__all__ = [
    "Omega", "Ball", "Ellipsoid", "PointSet", "omega_from_dict",
    "DesignSpec", "Design", "design", "SCHEDULES", "LAWS",
]

SCHEDULES = ("refined", "reciprocal")
LAWS = ("xie_zhou", "zhou2020", "song2017")


# --- initial sets ----------------------------------------------------------------------------
class Omega:
    """A bounded initial set; `level(M)` = max over the set of x^T M x."""

    kind = ""

    def level(self, M: NDArray) -> float:
        raise NotImplementedError

    def to_dict(self) -> dict:
        raise NotImplementedError

    def touching_point(self, M: NDArray) -> NDArray:
        """A point of the set where x^T M x is largest (where Omega touches E(gamma0) for
        M = P(gamma0)): the hardest initial state the certificate covers."""
        raise NotImplementedError


@dataclass(frozen=True)
class Ball(Omega):
    """{x : ||x|| <= D} (the paper's Omega(D))."""

    D: float
    kind = "ball"

    def __post_init__(self):
        if not (np.isfinite(self.D) and self.D > 0):
            raise DesignError(f"D (radius of the initial ball) must be a finite number > 0, got {self.D}")

    def level(self, M):
        return float(self.D ** 2 * np.linalg.eigvalsh(M)[-1])

    def touching_point(self, M):
        v = np.linalg.eigh(M)[1][:, -1]
        return self.D * v * (1.0 if v[np.argmax(np.abs(v))] > 0 else -1.0)

    def to_dict(self):
        return {"kind": "ball", "D": float(self.D)}


@dataclass(frozen=True)
class Ellipsoid(Omega):
    """{x : x^T Q x <= 1}, Q symmetric positive definite."""

    Q: NDArray
    kind = "ellipsoid"

    def __post_init__(self):
        Q = as_matrix(self.Q, "omega Q")
        if Q.shape[0] != Q.shape[1]:
            raise DesignError(f"omega Q must be square, got {Q.shape[0]}x{Q.shape[1]}")
        if not np.allclose(Q, Q.T, rtol=1e-10, atol=1e-12 * np.abs(Q).max()):
            raise DesignError("omega Q must be symmetric")
        if np.linalg.eigvalsh(Q)[0] <= 0:
            raise DesignError("omega Q must be positive definite (a bounded ellipsoid)")
        object.__setattr__(self, "Q", 0.5 * (Q + Q.T))

    def level(self, M):
        C = np.linalg.cholesky(self.Q)
        Ci = sla.solve_triangular(C, np.eye(len(C)), lower=True)
        return float(np.linalg.eigvalsh(Ci @ M @ Ci.T)[-1])

    def touching_point(self, M):
        C = np.linalg.cholesky(self.Q)
        Ci = sla.solve_triangular(C, np.eye(len(C)), lower=True)
        v = np.linalg.eigh(Ci @ M @ Ci.T)[1][:, -1]
        x = Ci.T @ v  # x^T Q x = v^T v = 1
        return x * (1.0 if x[np.argmax(np.abs(x))] > 0 else -1.0)

    def to_dict(self):
        return {"kind": "ellipsoid", "Q": self.Q.tolist()}


@dataclass(frozen=True)
class PointSet(Omega):
    """The convex hull of finitely many points (e.g. the vertices of a polytope).

    E(gamma) is convex, so the hull lies in it when every point does.
    """

    points: NDArray
    kind = "points"

    def __post_init__(self):
        pts = np.atleast_2d(np.array(self.points, dtype=float))
        if pts.size == 0 or not np.all(np.isfinite(pts)):
            raise DesignError("omega points must be a non-empty list of finite vectors")
        if not np.any(np.abs(pts) > 0):
            raise DesignError("omega points must not all be the origin")
        object.__setattr__(self, "points", pts)

    def level(self, M):
        return float(np.max(np.einsum("ij,jk,ik->i", self.points, M, self.points)))

    def touching_point(self, M):
        return self.points[int(np.argmax(np.einsum("ij,jk,ik->i", self.points, M, self.points)))].copy()

    def to_dict(self):
        return {"kind": "points", "points": self.points.tolist()}


def omega_from_dict(d: dict) -> Omega:
    kind = d.get("kind")
    if kind == "ball":
        return Ball(float(d["D"]))
    if kind == "ellipsoid":
        return Ellipsoid(np.array(d["Q"], float))
    if kind == "points":
        return PointSet(np.array(d["points"], float))
    raise DesignError(f"unknown omega kind {kind!r}; expected ball, ellipsoid or points")


# --- inputs ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class DesignSpec:
    """Everything a design is made from (what the MCAP design record stores).

    gamma0 = None: the largest admissible; T = None: automatic (smallest integer above the
    certified bound of the chosen schedule); T_c = None: T - margin.
    """

    A: ArrayLike
    B: ArrayLike
    u_max: float = 1.0
    omega: Omega = field(default_factory=lambda: Ball(1.0))
    gamma0: float | None = None
    T: float | None = None
    T_c: float | None = None
    margin: float = 0.2
    eta: float = 5.0
    schedule: str = "refined"
    law: str = "xie_zhou"

    def to_dict(self) -> dict:
        sysd = LinearSystem(self.A, self.B, self.u_max, check=False)
        return {"A": sysd.A.tolist(), "B": sysd.B.tolist(), "u_max": float(self.u_max),
                "omega": self.omega.to_dict(), "gamma0": self.gamma0, "T": self.T,
                "T_c": self.T_c, "margin": self.margin, "eta": self.eta,
                "schedule": self.schedule, "law": self.law}

    @classmethod
    def from_dict(cls, d: dict) -> "DesignSpec":
        return cls(A=np.array(d["A"], float), B=np.array(d["B"], float), u_max=float(d["u_max"]),
                   omega=omega_from_dict(d["omega"]), gamma0=d.get("gamma0"), T=d.get("T"),
                   T_c=d.get("T_c"), margin=float(d.get("margin", 0.2)),
                   eta=float(d.get("eta", 5.0)), schedule=d.get("schedule", "refined"),
                   law=d.get("law", "xie_zhou"))


# --- helpers ---------------------------------------------------------------------------------
def _largest_admissible(level: Callable[[float], float], limit: float, what: str) -> float:
    """Largest gamma with level(gamma) <= limit; level is increasing in gamma."""
    def phi(v):
        return math.log(level(math.exp(v))) - math.log(limit)
    lo, hi = -2.0, 2.0
    while phi(lo) > 0:
        lo -= 4.0
        if lo < -60:
            raise DesignError(f"no admissible gamma0 found for {what}: the initial set is too large")
    while phi(hi) < 0:
        hi += 4.0
        if hi > 60:
            break
    v = brentq(phi, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    g = math.exp(v)
    while level(g) > limit:  # land on the admissible side of the boundary
        g = math.nextafter(g, 0.0)
    return g


def _sup_on_log_grid(func: Callable[[float], float], lo: float, hi: float, count: int) -> float:
    """sup of func(gamma) over [lo, hi]: log grid, then a local refinement around the best."""
    logs = np.linspace(math.log(lo), math.log(hi), count)
    vals = np.array([func(math.exp(v)) for v in logs])
    k = int(np.argmax(vals))
    best = float(vals[k])
    if 0 < k < count - 1:
        res = minimize_scalar(lambda v: -func(math.exp(v)), bounds=(logs[k - 1], logs[k + 1]),
                              method="bounded", options={"xatol": 1e-10})
        best = max(best, -float(res.fun))
    return best


# Rounding of an entry of P in system coordinates is about eps * its bound; the run table
# asks for GAIN_TOL * max(own size, BOUND_SHARE * bound), i.e. to about 1e-14 of the bound.
BOUND_SHARE = 1e-2
# Relative accuracy of the delta/trace tables (coefficient tail of each piece).
STATS_TOL = 1e-12
# Below LOW_GAMMA_FLOOR * rho_ref the supremum search for delta_c uses the limit gamma -> 0
# (extrapolated from that range when A has stable or oscillatory modes, whose frame loses
# about eps/gamma there).
LOW_GAMMA_FLOOR = 1e-4
# Guards of the adaptive tables: a piece narrower than this fraction of the interval, or
# more pieces than this, is accepted as it is (the tail then reports the accuracy reached).
TABLE_MIN_WIDTH = 1e-6
TABLE_MAX_SEGMENTS = 256
# Nodes of the trace tables around which the supremum of delta is refined.
SUP_CANDIDATES = 3


# --- the design ------------------------------------------------------------------------------
class Design:
    """A frozen, serializable design; everything the run stage evaluates is precomputed.

    Attributes (paper names): n, m, gamma0, gamma0_max, delta_c, T_f (Remark 1),
    T_theorem2 = (2n + delta_c)/(2n gamma0) (eq. defT), T, T_c, gamma_c (Remark 2), eta,
    schedule, law. `bound` is the certified bound T must exceed for the chosen law/schedule.
    """

    GAIN_TOL = 1e-12

    def __init__(self, spec: DesignSpec):
        self._step = "the inputs"
        try:
            self._build(spec)
        except DesignError:
            raise
        except (np.linalg.LinAlgError, ValueError, ArithmeticError, RuntimeError) as exc:
            # Numerical failures of the solvers, named by the design step they stopped.
            raise DesignError(f"the design failed computing {self._step}: {exc}"
                              " (the pair (A, B) may be too close to an uncontrollable one, or"
                              " too badly scaled; see README, 'What the package handles')") from exc

    def _build(self, spec: DesignSpec) -> None:
        check_names(spec.schedule, SCHEDULES, "schedule")
        check_names(spec.law, LAWS, "law")
        if not (np.isfinite(spec.eta) and spec.eta >= 0):
            raise DesignError(f"eta must be a finite number >= 0, got {spec.eta}")
        if not (np.isfinite(spec.margin) and spec.margin > 0):
            raise DesignError(f"margin (T - T_c) must be a finite number > 0, got {spec.margin}")
        import time
        clock = time.perf_counter
        start = clock()
        self.timings: dict[str, float] = {}
        self.spec = spec
        self.system = LinearSystem(spec.A, spec.B, spec.u_max)
        self.n, self.m = self.system.n, self.system.m
        if spec.omega.kind == "ellipsoid" and spec.omega.Q.shape[0] != self.n:
            raise DesignError(f"omega Q must be {self.n}x{self.n}, got {spec.omega.Q.shape[0]}x{spec.omega.Q.shape[1]}")
        if spec.omega.kind == "points" and spec.omega.points.shape[1] != self.n:
            raise DesignError(f"omega points must have {self.n} coordinates, got {spec.omega.points.shape[1]}")
        # |u_i| <= u_max is |v_i| <= 1 for B_n = u_max B: the paper's unit bound.
        self.normalized = LinearSystem(self.system.A, self.system.B * spec.u_max, 1.0)
        self._step = "the frames of the nested PLEs (staircase and critical modes)"
        self.ple = NestedPLE(self.normalized)
        self.timings["ple"] = clock() - start
        self.eta = float(spec.eta)
        self.schedule = spec.schedule
        self.law = spec.law
        n = self.n

        if self.law == "zhou2020":
            # The single-PLE design of Zhou 2020: its own gamma0, delta_0 and bound (reported
            # under the same keys: delta_c = delta_0, T_f = T_theorem2 = (1 + delta_0)/gamma0).
            self._zhou_design()
            self.delta_c = self.zhou_delta0
            self.T_f = self.T_theorem2 = self.zhou_T_bound
        else:
            self._xie_zhou_design()
        bound = {"refined": self.T_f, "reciprocal": self.T_theorem2}[self.schedule]
        if self.law == "zhou2020":
            bound = self.zhou_T_bound
        self.bound = bound
        if spec.T is None or spec.T == 0:
            self.T = float(math.floor(bound) + 1)
        else:
            T = float(spec.T)
            if not (np.isfinite(T) and T > bound):
                what = {"refined": "T_f(gamma0) of Remark 1", "reciprocal": "(2n + delta_c)/(2n gamma0) of Theorem 2"}[self.schedule]
                if self.law == "zhou2020":
                    what = "(1 + delta_0)/gamma0 of the Zhou 2020 law"
                raise DesignError(
                    f"T = {T:g} is below the certified bound: T must exceed {what} = {bound:.6g}"
                    f" (gamma0 = {self.gamma0:.6g})")
            self.T = T
        if spec.T_c is None or spec.T_c == 0:
            self.T_c = self.T - float(spec.margin)
        else:
            self.T_c = float(spec.T_c)
        if not (np.isfinite(self.T_c) and 0 < self.T_c < self.T):
            raise DesignError(f"T_c must satisfy 0 < T_c < T = {self.T:g}, got T_c = {self.T_c:g}")
        self.gamma_c = self.gamma_of_t(self.T_c)
        self._step = "the run-stage table of B^T P(gamma_bar(t))"
        mark = clock()
        self._build_run_table()
        self.timings["run_table"] = clock() - mark
        self.timings["total"] = clock() - start

    def _xie_zhou_design(self) -> None:
        import time
        spec, n = self.spec, self.n
        mark = time.perf_counter()
        self._step = "gamma0 (the largest gamma with Omega inside E(gamma))"
        self.gamma0_max = _largest_admissible(
            lambda g: 2 * n * g * spec.omega.level(self.ple.P(g)), 4.0, "E(gamma)")
        if spec.gamma0 is None or spec.gamma0 == 0:
            self.gamma0 = self.gamma0_max
        else:
            g0 = float(spec.gamma0)
            if not (np.isfinite(g0) and g0 > 0):
                raise DesignError(f"gamma0 must be a finite number > 0 (or 0 for automatic), got {g0}")
            v = 2 * n * g0 * spec.omega.level(self.ple.P(g0))
            if v > 4.0:
                raise DesignError(
                    f"gamma0 = {g0:.6g} is not admissible: the initial set is not inside E(gamma0)"
                    f" (max 2 n gamma0 x^T P x = {v:.6g} > 4); the largest admissible gamma0 is"
                    f" {self.gamma0_max:.6g}")
            self.gamma0 = g0

        self.timings["gamma0"] = time.perf_counter() - mark
        mark = time.perf_counter()
        self._step = "delta_c (the supremum of delta(gamma) over gamma > 0)"
        self._delta_samples: dict[float, float] = {}
        # Only the traces set the accuracy: delta (column 0) has kinks, see _delta_c.
        self.stats_table = PiecewiseChebyshev.fit(
            self._stats_row, 0.0, 1.0 / self.gamma0, degree=16, tol=STATS_TOL,
            groups=[slice(1, 2), slice(2, 3)],
            min_width=TABLE_MIN_WIDTH / self.gamma0, max_segments=TABLE_MAX_SEGMENTS)
        self.delta_c = self._delta_c()
        self.timings["delta_c"] = time.perf_counter() - mark
        mark = time.perf_counter()
        self.T_theorem2 = (2 * n + self.delta_c) / (2 * n * self.gamma0)
        self._step = "T_f (Remark 1)"
        self._build_psi()
        self.T_f = float(self._K(1.0 / self.gamma0))
        self.timings["T_f"] = time.perf_counter() - mark

    # --- delta_c, f, T_f ------------------------------------------------------------------
    def _delta_c(self) -> float:
        """sup over gamma > 0 of lambda_max(2 n gamma dP/dgamma P^-1) (eq. caldc), both limits
        included.

        delta(gamma) = lambda_max(H) has kinks where eigenvalues of H cross, so it is not
        interpolated; the smooth traces are: on [gamma0, inf) by the stats table in u = 1/gamma
        (which the refined schedule needs anyway), on [gamma_floor, gamma0] by a table in
        ln(gamma), gamma_floor = LOW_GAMMA_FLOOR rho_ref. Their adaptive nodes resolve H to
        STATS_TOL, and delta is recorded at every node; the supremum is then refined on delta
        itself around the SUP_CANDIDATES best nodes (between their neighbours) and compared with
        the exact limits at gamma -> inf (block shift) and gamma -> 0 (critical frame).
        """
        ple = self.ple
        top = math.log(self.gamma0)
        floor = math.log(min(LOW_GAMMA_FLOOR * ple.rho_ref, 0.1 * self.gamma0))
        limits = [ple.h_stats_at(np.inf).delta]
        numerical = (np.linalg.LinAlgError, ValueError, ArithmeticError)
        # Below gamma0 only the reported value of delta_c depends on delta (the schedule runs
        # on gamma >= gamma0): where the small-gamma frame cannot be solved (a badly scaled
        # plant with oscillatory Jordan blocks), the search range is shortened and the range
        # covered is reported as delta_c_floor.
        self.delta_c_floor = 0.0
        try:
            limits.append(ple.h_stats_at(0.0).delta)
        except numerical:
            self.delta_c_floor = math.exp(floor)
        while floor < top:
            try:
                PiecewiseChebyshev.fit(lambda v: self._stats_at(math.exp(v)), floor, top,
                                       degree=16, tol=STATS_TOL, groups=[slice(1, 2), slice(2, 3)],
                                       min_width=TABLE_MIN_WIDTH * (top - floor),
                                       max_segments=TABLE_MAX_SEGMENTS)
                break
            except numerical:
                floor = min(top, floor + 0.25 * (top - floor) + 1.0)
                self.delta_c_floor = math.exp(floor)
        logs = np.log(np.array(sorted(self._delta_samples)))
        vals = np.array([self._delta_samples[g] for g in sorted(self._delta_samples)])
        best = float(np.max(vals))
        for k in np.argsort(-vals)[:SUP_CANDIDATES]:
            lo, hi = logs[max(k - 1, 0)], logs[min(k + 1, logs.size - 1)]
            if hi > lo:
                def neg_delta(v: float) -> float:
                    try:
                        return -ple.h_stats_at(math.exp(v)).delta
                    except numerical:
                        return math.inf
                res = minimize_scalar(neg_delta, bounds=(lo, hi), method="bounded",
                                      options={"xatol": 1e-10})
                best = max(best, -float(res.fun))
        return float(max([best] + limits))

    def f_of_u(self, stats: NDArray) -> NDArray:
        """f = min(delta_c, delta-bar_c) from columns (delta, tr H, tr H^2)."""
        return np.minimum(self.delta_c, self._dbar(stats))

    def _build_psi(self) -> None:
        """psi_f(1/u) = 1 + f/(2n) on u in [0, 1/gamma0]; K(u) = integral_0^u psi_f(1/w) dw.

        With u = 1/gamma, T_f(gamma0) = K(1/gamma0) and the refined schedule (eq. refinedgamma)
        is K(1/gamma(t)) = T_f (T - t)/T: a bounded, monotone integrand (1 <= psi_f <= 1 +
        delta_c/2n) on a finite interval, including the limit gamma -> infinity at u = 0.
        """
        u0 = 1.0 / self.gamma0
        stats = self.stats_table
        # f has kinks where delta-bar_c crosses delta_c: split there so psi is smooth per piece.
        # A crossing counts when the gap changes sign by more than the tables' accuracy (for
        # a homogeneous pair delta-bar_c and delta_c can agree to rounding everywhere).
        grid = np.linspace(0.0, u0, 40 * stats.segments + 1)
        gap = self._dbar(stats.many(grid)) - self.delta_c
        gap[np.abs(gap) <= 1e-9 * self.delta_c] = 0.0
        kinks = []
        for i in np.nonzero(gap[:-1] * gap[1:] < 0)[0]:
            kinks.append(brentq(lambda u: self._dbar(stats(u)[None, :])[0] - self.delta_c,
                                grid[i], grid[i + 1], xtol=1e-14))
        breaks = sorted(set([0.0, u0] + kinks))
        n = self.n
        psi = PiecewiseChebyshev.fit(lambda u: 1.0 + self.f_of_u(stats(u)[None, :]) / (2 * n),
                                     0.0, u0, degree=16, tol=1e-14, initial=breaks,
                                     min_width=1e-12 * u0)
        self.psi_table = psi
        self.kinks = kinks
        self._K_table = psi.integral()

    def _stats_row(self, u: float) -> NDArray:
        return self._stats_at(np.inf if u == 0.0 else 1.0 / u)

    def _stats_at(self, gamma: float) -> NDArray:
        """(delta, tr H, tr H^2) at gamma; delta is kept for the supremum search of _delta_c."""
        h = self.ple.h_stats_at(gamma)
        if np.isfinite(gamma):
            self._delta_samples[float(gamma)] = h.delta
        return np.array([h.delta, h.trace, h.trace_sq])

    def _dbar(self, stats: NDArray) -> NDArray:
        """delta-bar_c of Theorem 1 item 6 from columns (delta, tr H, tr H^2)."""
        return delta_bar(stats[..., 1], stats[..., 2], self.n)

    def _K(self, u: float) -> float:
        return float(self._K_table(u)[0])

    def T_f_of(self, gamma0: float) -> float:
        """T_f at another gamma0 >= the design's (for Table 1 style comparisons)."""
        return self._K(1.0 / gamma0)

    # --- schedules --------------------------------------------------------------------------
    def gamma_of_t(self, t: float) -> float:
        """The schedule gamma(t) on [0, T) (not truncated): Theorem 2 or Remark 1."""
        t = float(t)
        if not (0.0 <= t < self.T):
            raise ValueError(f"gamma(t) is defined for 0 <= t < T = {self.T}, got {t}")
        if self.schedule == "reciprocal" or self.law == "zhou2020":
            return self.T * self.gamma0 / (self.T - t)
        target = self.T_f * (self.T - t) / self.T
        u0 = 1.0 / self.gamma0
        if target >= self.T_f:
            return self.gamma0
        u = brentq(lambda u: self._K(u) - target, 0.0, u0, xtol=1e-16, rtol=4 * np.finfo(float).eps)
        return 1.0 / u

    def t_of_gamma(self, gamma: float) -> float:
        """Inverse of the schedule: the time at which gamma is reached."""
        if self.schedule == "reciprocal" or self.law == "zhou2020":
            return self.T * (1.0 - self.gamma0 / gamma)
        return self.T * (1.0 - self._K(1.0 / gamma) / self.T_f)

    def gamma_bar(self, t: float) -> float:
        """Truncated schedule of Remark 2: gamma(t) before T_c, gamma_c after (gamma0 before 0)."""
        if t >= self.T_c:
            return self.gamma_c
        if t <= 0.0:
            return self.gamma0
        return float(self.run_table(math.log(self.T - t))[0])

    # --- the run-stage table ---------------------------------------------------------------
    def _gain_row(self, t: float) -> NDArray:
        """gamma, B^T P, upper P, then the rounding bounds of the same entries (see
        NestedPLE.gain_table_row), which only set the table's per-entry accuracy."""
        g = self.gamma_of_t(min(max(t, 0.0), self.T_c))
        if self.law == "zhou2020":
            P = self.zhou_P0(g)
            K = self.normalized.B.T @ P
            Pb, Kb = np.abs(P), np.abs(K)
        else:
            P, K, Pb, Kb = self.ple.gain_table_row(g)
        iu = np.triu_indices(self.n)
        return np.concatenate([[g], K.ravel(), P[iu], Kb.ravel(), Pb[iu]])

    def _P_law(self, g: float) -> NDArray:
        if self.law == "zhou2020":
            return self.zhou_P0(g)
        return self.ple.P(g)

    def _table_breaks(self, lo: float, hi: float, count: int) -> list[float]:
        """Equal pieces in s, plus a break where NestedPLE changes frame (gamma = rho_ref): the
        two frames agree only to their rounding, which would stall the refinement there."""
        breaks = set(np.linspace(lo, hi, count + 1).tolist())
        switch = self.ple.gamma_switch
        if self.law != "zhou2020" and not self.ple.homogeneous and self.gamma0 < switch < self.gamma_c:
            breaks.add(math.log(self.T - self.t_of_gamma(switch)))
        return sorted(b for b in breaks if lo <= b <= hi)

    def _build_run_table(self) -> None:
        """gamma, B^T P and P along the schedule as piecewise Chebyshev series in s = ln(T - t).

        Both schedules blow up like 1/(T - t) (Remark 1: K(u) ~ psi_f(inf) u near u = 0), so in
        s the entries are smooth exponentials of bounded rate (up to 2 mu_c - 1): segments of
        equal width in s, no crowding near T_c.
        """
        n, m = self.n, self.m
        nk = m * n
        lo, hi = math.log(self.T - self.T_c), math.log(self.T)
        count = max(2, int(math.ceil((hi - lo) / 0.5)))
        iu = np.triu_indices(n)
        diag = np.nonzero(iu[0] == iu[1])[0]
        nv = 1 + nk + iu[0].size
        Bn = self.normalized.B

        def natural_scale(vals: NDArray) -> NDArray:
            # |P_ij| <= sqrt(P_ii P_jj) and |(B^T P)_ij| <= sqrt((B^T P B)_ii P_jj): entries
            # of a graded P (an integrator chain's spans gamma^1 .. gamma^(2n-1)) are each
            # interpolated to GAIN_TOL of their own size, not of the largest entry's; but
            # never below what rounding leaves of them (the bound columns, BOUND_SHARE).
            Pd = np.abs(vals[:, 1 + nk + diag])
            K = vals[:, 1:1 + nk].reshape(-1, m, n)
            bpb = np.abs(np.einsum("pij,ji->pi", K, Bn))
            Ks = np.sqrt(bpb[:, :, None] * Pd[:, None, :]).reshape(-1, nk)
            Ps = np.sqrt(Pd[:, iu[0]] * Pd[:, iu[1]])
            own = np.hstack([np.abs(vals[:, :1]), Ks, Ps])
            floor = np.hstack([np.zeros((vals.shape[0], 1)), BOUND_SHARE * vals[:, nv:]])
            scale = np.maximum(own, floor)
            # The bounds jump where the frame changes; they are not interpolated (scale 0).
            return np.hstack([scale, np.zeros_like(vals[:, nv:])])
        full = PiecewiseChebyshev.fit(
            lambda s: self._gain_row(self.T - math.exp(s)), lo, hi, degree=16, tol=self.GAIN_TOL,
            column_scale=natural_scale, min_width=1e-9,
            initial=self._table_breaks(lo, hi, count))
        full = PiecewiseChebyshev(full.breaks, full.coefs[:, :, :nv])
        self.run_table = PiecewiseChebyshev(full.breaks, full.coefs[:, :, :1 + nk])
        self.P_table = PiecewiseChebyshev(full.breaks, full.coefs[:, :, 1 + nk:])
        self.run_table.tail = self.P_table.tail = full.tail
        row = self._gain_row(self.T_c)
        self.K_c = row[1:1 + nk].reshape(m, n)
        Pc = np.zeros((n, n))
        Pc[iu] = row[1 + nk:nv]
        self.P_c = Pc + np.triu(Pc, 1).T

    def P_bar(self, t: float) -> NDArray:
        """P(gamma_bar(t)) from the table (for V and the status)."""
        if t >= self.T_c:
            return self.P_c
        n = self.n
        P = np.zeros((n, n))
        iu = np.triu_indices(n)
        P[iu] = self.P_table(math.log(self.T - max(t, 0.0)))
        return P + np.triu(P, 1).T

    def V(self, t: float, x: NDArray) -> float:
        """The Lyapunov function of the proof: 2 n g x^T P(g) x at g = gamma_bar(t) (Theorem 2);
        n g x^T P0(g) x for zhou2020. V <= 4 (resp. 1) keeps every input unsaturated."""
        factor = self.n if self.law == "zhou2020" else 2 * self.n
        return float(factor * self.gamma_bar(t) * (x @ self.P_bar(t) @ x))

    def sampled_spectral_radius(self, dt: float, eta: float | None = None) -> float:
        """Spectral radius of the sampled loop after T_c: x+ = (Ad - c Bd B^T P(gamma_c)) x.

        The paper's claims are for continuous time; a zero-order-hold loop with sample time dt
        keeps them near the origin only if this is < 1 (the frozen gain is the largest one).
        For the paper example with eta = 5 that takes dt <= about 1 ms.
        """
        eta = self.eta if eta is None else float(eta)
        Ad, Bd = zoh(self.system.A, self.system.B, float(dt))
        c = (1.0 if self.law == "zhou2020" else 0.5 + eta) * self.system.u_max
        return float(np.max(np.abs(np.linalg.eigvals(Ad - c * Bd @ self.K_c))))

    def max_sample_time(self, eta: float | None = None) -> float:
        """Largest dt with sampled_spectral_radius(dt) < 1 (bisection from 1e-6 s)."""
        lo, hi = 1e-6, 1e-6
        while self.sampled_spectral_radius(hi, eta) < 1.0 and hi < 1e3:
            lo, hi = hi, hi * 2.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self.sampled_spectral_radius(mid, eta) < 1.0 else (lo, mid)
        return lo

    def retimed(self, T: float, T_c: float, eta: float | None = None) -> "Design":
        """This design with another T, T_c (and eta): only the schedule's run table is rebuilt.

        P(gamma), gamma0, delta_c, f and T_f do not depend on T, so the result equals
        Design(spec with T, T_c, eta) at a fraction of its cost (used by the certificate's
        choice of T_c and T, ptstab_ros.core.certificate).
        """
        import copy
        spec = replace(self.spec, T=float(T), T_c=float(T_c),
                       eta=self.eta if eta is None else float(eta))
        if not (np.isfinite(spec.T) and spec.T > self.bound):
            raise DesignError(f"T = {spec.T:g} is below the certified bound {self.bound:.6g}")
        if not (np.isfinite(spec.T_c) and 0 < spec.T_c < spec.T):
            raise DesignError(f"T_c must satisfy 0 < T_c < T = {spec.T:g}, got T_c = {spec.T_c:g}")
        new = copy.copy(self)
        new.spec, new.T, new.T_c, new.eta = spec, spec.T, spec.T_c, float(spec.eta)
        new.timings = dict(self.timings)
        new.gamma_c = new.gamma_of_t(new.T_c)
        new._build_run_table()
        return new

    # --- Zhou 2020 (single PLE) -------------------------------------------------------------
    def zhou_P0(self, g: float) -> NDArray:
        """P0(g) of Zhou 2020: (A + g/2 I) W + W (A + g/2 I)^T = B B^T, P0 = W^-1 (Lemma 2)."""
        return self.ple.single_ple(g)[0]

    def _zhou_design(self) -> None:
        if not self.system.critical_only():
            eig = ", ".join(f"{z:.4g}" for z in self.system.eigenvalues if abs(z.real) > 1e-9)
            raise DesignError(
                f"law zhou2020 needs Assumption 2 (every eigenvalue of A on the imaginary axis);"
                f" A has eigenvalue(s) {eig} off the axis: use law xie_zhou")
        n = self.n

        def delta0(g):
            return self.ple.single_ple(g)[1]
        self.gamma0_max = _largest_admissible(
            lambda g: n * g * self.spec.omega.level(self.zhou_P0(g)), 1.0, "E0(gamma)")
        if self.spec.gamma0 is None or self.spec.gamma0 == 0:
            self.gamma0 = self.gamma0_max
        else:
            self.gamma0 = float(self.spec.gamma0)
            if not (np.isfinite(self.gamma0) and self.gamma0 > 0):
                raise DesignError(f"gamma0 must be a finite number > 0 (or 0 for automatic), got {self.gamma0}")
            v = n * self.gamma0 * self.spec.omega.level(self.zhou_P0(self.gamma0))
            if v > 1.0:
                raise DesignError(f"gamma0 = {self.gamma0:.6g} is not admissible for zhou2020:"
                                  f" max n gamma0 x^T P0 x = {v:.6g} > 1")
        # The bound uses dP0/dgamma along the schedule only: gamma >= gamma0.
        top = 1e4 * max(self.ple.rho_ref, self.gamma0)
        with np.errstate(all="ignore"):
            self.zhou_delta0 = _sup_on_log_grid(delta0, self.gamma0, top, 61)
        if not np.isfinite(self.zhou_delta0):
            raise DesignError(
                "law zhou2020: the single PLE of Zhou 2020 cannot be solved accurately for this"
                f" system on gamma in [{self.gamma0:.3g}, {top:.3g}] (P0 = W^-1 is numerically"
                " singular there): use law xie_zhou")
        self.zhou_T_bound = (1.0 + self.zhou_delta0) / self.gamma0

    # --- output -----------------------------------------------------------------------------
    def touching_point(self) -> NDArray:
        """The point of Omega on the boundary of E(gamma0) (Omega.touching_point of P(gamma0))."""
        P0 = self.zhou_P0(self.gamma0) if self.law == "zhou2020" else self.ple.P(self.gamma0)
        return self.spec.omega.touching_point(P0)

    def summary(self) -> dict:
        """The JSON keys of `ptstab design --json`."""
        return {"n": self.n, "m": self.m, "gamma0": self.gamma0, "T_f": self.T_f,
                "T_theorem2": self.T_theorem2, "T": self.T, "T_c": self.T_c,
                "gamma_c": self.gamma_c, "delta_c": self.delta_c}

    def to_dict(self) -> dict:
        """Inputs and results: what an MCAP design record holds."""
        from .. import __version__
        d = {"spec": self.spec.to_dict(), "version": __version__}
        d.update(self.summary())
        d.update({"gamma0_max": self.gamma0_max,
                  "delta_c_floor": getattr(self, "delta_c_floor", 0.0), "bound": self.bound, "eta": self.eta,
                  "schedule": self.schedule, "law": self.law, "u_max": self.system.u_max,
                  "omega": self.spec.omega.to_dict(), "A": self.system.A.tolist(),
                  "B": self.system.B.tolist()})
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> "Design":
        """Rebuild from a design record (the stored inputs; results are recomputed)."""
        spec = DesignSpec.from_dict(d["spec"])
        return cls(spec)


def design(spec: DesignSpec | None = None, **kwargs) -> Design:
    """Build a Design from a DesignSpec or keyword arguments of DesignSpec."""
    if spec is None:
        spec = DesignSpec(**kwargs)
    return Design(spec)
