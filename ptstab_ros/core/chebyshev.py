# SPDX-License-Identifier: Apache-2.0
"""Adaptive piecewise Chebyshev interpolation of vector-valued functions of one variable."""
from __future__ import annotations

from bisect import bisect_right
from typing import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ['PiecewiseChebyshev']


def _cheb_points(degree: int) -> NDArray:
    """Chebyshev points of the first kind on [-1, 1], ascending."""
    k = np.arange(degree + 1)
    return -np.cos((2 * k + 1) * np.pi / (2 * degree + 2))


def _coefficients(values: NDArray) -> NDArray:
    """Chebyshev coefficients from values at first-kind points (discrete cosine transform)."""
    d = values.shape[0] - 1
    k = np.arange(d + 1)
    theta = (2 * k + 1) * np.pi / (2 * d + 2)
    # points are ascending = cos(pi - theta): T_j(x_k) = (-1)^j cos(j theta_k)
    T = np.cos(np.outer(np.arange(d + 1), theta)) * ((-1.0) ** np.arange(d + 1))[:, None]
    c = (2.0 / (d + 1)) * (T @ values)
    c[0] *= 0.5
    return c


class PiecewiseChebyshev:
    """
    f(s) ~ sum_j c_j^(i) T_j(x), x in [-1, 1] mapped onto segment i of [a, b].

    Built adaptively: a segment is accepted when the tail of its Chebyshev coefficients is
    below `tol` relative to the size of each column group (or to per-entry scales from
    `column_scale(values)`, for columns graded over many decades) (so the coefficients certify the
    interpolation error up to the next terms), otherwise it is halved. Evaluation costs one
    bisection, a recurrence for the basis and one small dot product: cheap enough for every
    control step.
    """

    def __init__(self, breaks: Sequence[float], coefs: NDArray):
        self.breaks = [float(b) for b in breaks]
        self.coefs = np.ascontiguousarray(coefs)   # (segments, degree + 1, columns)
        self.degree = self.coefs.shape[1] - 1
        self._lo = self.breaks[0]
        self._hi = self.breaks[-1]
        # largest relative coefficient tail of the fit (an estimate of its relative error)
        self.tail = 0.0

    @classmethod
    def fit(cls, func: Callable[[float], NDArray], a: float, b: float, *, degree: int = 16,
            tol: float = 1e-13, groups: Sequence[slice] | None = None, max_segments: int = 4096,
            min_width: float = 0.0, initial: Sequence[float] | None = None,
            noise_floor: float = 1e-9,
            column_scale: Callable[[NDArray], NDArray] | None = None) -> 'PiecewiseChebyshev':
        x = _cheb_points(degree)
        pending = [(lo, hi, np.inf) for lo, hi in
                   (zip(initial[:-1], initial[1:]) if initial else [(a, b)])]
        done: list[tuple[float, float, NDArray]] = []
        worst = 0.0
        while pending:
            lo, hi, parent_tail = pending.pop()
            pts = 0.5 * (lo + hi) + 0.5 * (hi - lo) * x
            vals = np.array([np.atleast_1d(func(float(p))) for p in pts], dtype=float)
            c = _coefficients(vals)
            tail = 0.0
            if column_scale is not None:
                scale = np.max(column_scale(vals), axis=0)
                with np.errstate(divide='ignore', invalid='ignore'):
                    rel = np.where(scale > 0, np.max(np.abs(c[-3:]), axis=0) / scale, 0.0)
                tail = float(np.max(rel))
            else:
                for g in ([slice(None)] if groups is None else groups):
                    scale = np.max(np.abs(vals[:, g]))
                    if scale > 0 and c.shape[0] > 3:
                        tail = max(tail, np.max(np.abs(c[-3:, g])) / scale)
            # A resolved smooth function's tail falls by orders of magnitude when the segment
            # is halved; a small tail that does not fall is the noise floor of `func`.
            at_noise_floor = noise_floor > tail > 0.25 * parent_tail
            if (tail <= tol or at_noise_floor or (hi - lo) <= min_width
                    or len(done) + len(pending) >= max_segments):
                done.append((lo, hi, c))
                worst = max(worst, tail)
            else:
                mid = 0.5 * (lo + hi)
                pending.extend([(mid, hi, tail), (lo, mid, tail)])
        done.sort(key=lambda item: item[0])
        breaks = [done[0][0]] + [hi for _, hi, _ in done]
        out = cls(breaks, np.array([c for _, _, c in done]))
        out.tail = worst
        return out

    @property
    def segments(self) -> int:
        return len(self.breaks) - 1

    def _locate(self, s: float) -> tuple[int, float]:
        if s <= self._lo:
            i = 0
        elif s >= self._hi:
            i = len(self.breaks) - 2
        else:
            i = bisect_right(self.breaks, s) - 1
        lo, hi = self.breaks[i], self.breaks[i + 1]
        return i, (2.0 * s - lo - hi) / (hi - lo)

    def basis(self, x: float) -> list[float]:
        t = [1.0, x]
        x2 = 2.0 * x
        for _ in range(self.degree - 1):
            t.append(x2 * t[-1] - t[-2])
        return t[: self.degree + 1]

    def __call__(self, s: float) -> NDArray:
        """Values at s (clamped to [a, b])."""
        i, x = self._locate(float(s))
        return np.dot(self.basis(max(-1.0, min(1.0, x))), self.coefs[i])

    def many(self, s: NDArray) -> NDArray:
        """
        Vectorized evaluation at many points (shape s.shape + (columns,)).

        Grouped by segment: per segment one recurrence for the basis of its points and one
        matrix product with its coefficients (gathering each point's coefficients instead
        moved (points, degree + 1, columns) doubles: 1.8 GB for a 20-state table at 287,000
        sample times).
        """
        s = np.clip(np.asarray(s, float), self._lo, self._hi)
        flat = s.ravel()
        idx = np.clip(np.searchsorted(self.breaks, flat, side='right') - 1, 0, self.segments - 1)
        out = np.empty((flat.size, self.coefs.shape[2]))
        order = np.argsort(idx, kind='stable')
        bounds = np.searchsorted(idx[order], np.arange(self.segments + 1))
        for i in np.nonzero(np.diff(bounds))[0]:
            sel = order[bounds[i]:bounds[i + 1]]
            lo, hi = self.breaks[i], self.breaks[i + 1]
            x = (2.0 * flat[sel] - lo - hi) / (hi - lo)
            T = np.empty((self.degree + 1, sel.size))
            T[0] = 1.0
            if self.degree:
                T[1] = x
            for j in range(2, self.degree + 1):
                T[j] = 2.0 * x * T[j - 1] - T[j - 2]
            out[sel] = T.T @ self.coefs[i]
        return out.reshape(s.shape + (self.coefs.shape[2],))

    def integral(self) -> 'PiecewiseChebyshev':
        """Return the antiderivative F(s) = integral from a to s, again piecewise Chebyshev."""
        from numpy.polynomial import chebyshev as C
        out = []
        offset = np.zeros(self.coefs.shape[2])
        for i in range(self.segments):
            half = 0.5 * (self.breaks[i + 1] - self.breaks[i])
            ci = C.chebint(self.coefs[i], lbnd=-1, axis=0) * half
            ci[0] += offset
            offset = np.asarray(C.chebval(1.0, ci))
            out.append(ci)
        return PiecewiseChebyshev(self.breaks, np.array(out))
