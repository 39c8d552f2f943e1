"""
Clamped cubic splines over stacks of components (paper section 3.2).

One tridiagonal (banded) solve gives the knot slopes of all components at once; evaluation finds
each sample's segment once and returns the value and its derivatives in one Horner pass.
"""

import numpy as np
from scipy.linalg import solve_banded

from .errors import PlanningError


def _knot_slopes(times, values, start_slope, end_slope):
    """
    Knot slopes m_k, shape (n, d), of the C2 cubic spline with m_0 and m_{n-1} given.

    Interior rows: h_k m_{k-1} + 2 (h_{k-1} + h_k) m_k + h_{k-1} m_{k+1}
    = 3 (h_k delta_{k-1} + h_{k-1} delta_k), h_k = t_{k+1} - t_k, delta_k the secant slope.
    """
    h = np.diff(times)
    delta = np.diff(values, axis=0) / h[:, None]
    n = len(times)
    slopes = np.empty_like(values)
    slopes[0], slopes[-1] = start_slope, end_slope
    if n > 2:
        rhs = 3.0 * (h[1:, None] * delta[:-1] + h[:-1, None] * delta[1:])
        rhs[0] -= h[1] * slopes[0]
        rhs[-1] -= h[-2] * slopes[-1]
        bands = np.zeros((3, n - 2))
        bands[0, 1:] = h[:-2]          # super-diagonal: coefficient h_{k-1} of m_{k+1}
        bands[1] = 2.0 * (h[:-1] + h[1:])
        bands[2, :-1] = h[2:]          # sub-diagonal: coefficient h_k of m_{k-1}
        slopes[1:-1] = solve_banded((1, 1), bands, rhs, check_finite=False)
    return slopes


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

    """

    def __init__(self, times, values, start_slope=None, end_slope=None):
        times = np.asarray(times, dtype=float)
        values = np.asarray(values, dtype=float)
        if times.ndim != 1 or len(times) < 2 or values.shape[0] != len(times) or values.ndim != 2:
            raise PlanningError(
                f'spline: need n >= 2 times and values of shape (n, d), got times {times.shape} '
                f'and values {values.shape}')
        steps = np.diff(times)
        if not np.all(steps > 0):
            k = int(np.argmax(steps <= 0)) + 1
            raise PlanningError(f'waypoint {k}: t must increase, got {times[k]!r} after '
                                f'{times[k - 1]!r}')
        d = values.shape[1]
        start = np.zeros(d) if start_slope is None else np.asarray(start_slope, dtype=float)
        end = np.zeros(d) if end_slope is None else np.asarray(end_slope, dtype=float)
        slopes = _knot_slopes(times, values, start, end)
        h = steps[:, None]
        delta = np.diff(values, axis=0) / h
        c2 = (3.0 * delta - 2.0 * slopes[:-1] - slopes[1:]) / h
        c3 = (slopes[:-1] + slopes[1:] - 2.0 * delta) / h ** 2
        self.times = times
        self._coefficients = np.stack([values[:-1], slopes[:-1], c2, c3], axis=1)  # (n-1, 4, d)

    @property
    def dimension(self):
        """Return the number of components d."""
        return self._coefficients.shape[2]

    def evaluate(self, t):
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
        t = np.atleast_1d(np.asarray(t, dtype=float))
        t0, tn = self.times[0], self.times[-1]
        clamped = np.clip(t, t0, tn)
        segment = np.clip(np.searchsorted(self.times, clamped, side='right') - 1,
                          0, len(self.times) - 2)
        a, b, c, d = np.moveaxis(self._coefficients[segment], 1, 0)
        dt = (clamped - self.times[segment])[:, None]
        out = np.stack([a + dt * (b + dt * (c + dt * d)),
                        b + dt * (2.0 * c + 3.0 * dt * d),
                        2.0 * c + 6.0 * dt * d,
                        6.0 * d])
        outside = (t < t0) | (t > tn)
        out[1:, outside] = 0.0
        return out
