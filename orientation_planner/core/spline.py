"""
Clamped cubic splines over stacks of components (paper section 3.2).

One tridiagonal (banded) solve gives the knot slopes of all components at once (compiled, or
LAPACK's: ``kernels.spline_columns``); evaluation finds each sample's segment once and returns
the value and its derivatives in one Horner pass.
"""

import math

import numpy as np
from numpy.typing import ArrayLike
from ..errors import PlanningError
from .kernels import last_difference, spline_columns

#: A value and its first two time derivatives, each (n, d): (q, omega, alpha) or (p, v, a).
Kinematics = tuple[np.ndarray, np.ndarray, np.ndarray]
#: Samples per pass of an evaluation, so that one pass's temporaries stay in the cache.
CHUNK = 8192


def check_increasing(times: np.ndarray) -> None:
    """Raise PlanningError naming the first waypoint whose knot time (s) does not increase."""
    steps = times[1:] - times[:-1]
    if not (steps > 0).all():
        k = int(np.argmax(~(steps > 0))) + 1
        raise PlanningError(f'waypoint {k}: t must increase, got {float(times[k])!r} after '
                            f'{float(times[k - 1])!r}')


class ClampedCubicSpline:
    """
    Cubic spline through (t_k, y_k) with prescribed end slopes, C2 inside.

    Parameters
    ----------
    times : array_like, shape (n,)
        Strictly increasing knot times, n >= 2, seconds.
    values : array_like, shape (n, d)
        Knot values of d components.
    start_slope, end_slope : array_like, shape (d,), optional
        dy/dt at the first and last knot; None means zero (the paper's clamped ends).
    checked : bool
        The caller has checked the shapes and the increasing times (float arrays): not again.

    """

    def __init__(self, times: ArrayLike, values: ArrayLike, start_slope: ArrayLike | None = None,
                 end_slope: ArrayLike | None = None, checked: bool = False) -> None:
        times = np.asarray(times, dtype=float)
        values = np.asarray(values, dtype=float)
        if not checked:
            if (times.ndim != 1 or len(times) < 2 or values.shape[0] != len(times)
                    or values.ndim != 2):
                raise PlanningError(
                    f'spline: need n >= 2 times and values of shape (n, d), got times '
                    f'{times.shape} and values {values.shape}')
            check_increasing(times)
        d = values.shape[1]
        start = np.zeros(d) if start_slope is None else np.asarray(start_slope, dtype=float)
        end = np.zeros(d) if end_slope is None else np.asarray(end_slope, dtype=float)
        # Coefficients component-major, (4, d, n-1): power i, component, segment. Evaluation
        # gathers one (4, d) block per sample batch and works on contiguous rows.
        self._take(times, spline_columns(times, np.ascontiguousarray(values.T), start, end))

    @classmethod
    def from_columns(cls, times: np.ndarray, columns: np.ndarray) -> 'ClampedCubicSpline':
        """Return the spline of coefficients ``columns`` (4, d, n - 1) solved on ``times`` (n,)."""
        spline = object.__new__(cls)
        spline._take(times, columns)
        return spline

    def _take(self, times: np.ndarray, columns: np.ndarray) -> None:
        """Hold a whole solve: ``columns`` (4, d, n - 1) on ``times`` (n,)."""
        self.times = times
        self._columns = columns
        self._base, self._first = columns, 0               # the whole solve, and where in it

    def components(self, rows: slice) -> 'ClampedCubicSpline':
        """Return the spline of components ``rows`` (a slice): a view of these coefficients."""
        part = object.__new__(ClampedCubicSpline)
        part.times = self.times
        part._columns = self._columns[:, rows]
        part._base, part._first = self._base, self._first + rows.indices(self.dimension)[0]
        return part

    def same_from(self, other: 'ClampedCubicSpline') -> float:
        """
        Return the t from which ``other`` is this spline bit for bit, s (inf: not at the end).

        The segments after the last one where a coefficient differs, on the same knots. An end
        slope reaches every segment through the knot-slope solve, but its effect falls by about
        2 - sqrt(3) a knot and rounds away after a few tens of them.
        """
        if (self._columns.shape != other._columns.shape
                or last_difference(self.times, other.times) >= 0):
            return math.inf
        k = last_difference(self._columns, other._columns) + 1
        return float(self.times[k]) if k < len(self.times) - 1 else math.inf

    @property
    def dimension(self) -> int:
        """Return the number of components d."""
        return self._columns.shape[1]

    def columns(self, t: ArrayLike, order: int = 2) -> np.ndarray:
        """
        Value and derivatives up to ``order`` (<= 3), component-major: shape (order + 1, d, m).

        The fast path behind ``evaluate``: one segment search, one gather of the coefficients,
        one Horner pass per derivative over contiguous (d, m) rows. Outside the knot range the
        end value is held with zero derivatives.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        times = self.times
        t0, tn = times[0], times[-1]
        clamped = np.minimum(np.maximum(t, t0), tn)     # cheaper than np.clip on few t
        segment = np.searchsorted(times, clamped, side='right') - 1
        np.minimum(segment, len(times) - 2, out=segment)
        out = np.empty((order + 1, self._columns.shape[1], len(t)))
        for start in range(0, len(t), CHUNK):
            part = slice(start, start + CHUNK)
            seg = segment[part]
            a, b, c, d = np.take(self._columns, seg, axis=2)       # each (d, chunk)
            dt = clamped[part] - times[seg]
            out[0, :, part] = a + dt * (b + dt * (c + dt * d))
            if order >= 1:
                d3 = 3.0 * d
                out[1, :, part] = b + dt * (2.0 * c + dt * d3)
            if order >= 2:
                out[2, :, part] = 2.0 * c + (2.0 * dt) * d3
            if order >= 3:
                out[3, :, part] = 6.0 * d
        outside = (t < t0) | (t > tn)
        if outside.any():
            out[1:, :, outside] = 0.0
        return out

    def evaluate(self, t: ArrayLike) -> np.ndarray:
        """
        Value and first three derivatives at times ``t``.

        Parameters
        ----------
        t : array_like, shape (m,)
            Seconds; outside the knot range the end value is held with zero derivatives.

        Returns
        -------
        ndarray, shape (4, m, d)
            y, dy/dt, d2y/dt2, d3y/dt3.

        """
        return self.columns(t, 3).transpose(0, 2, 1)
