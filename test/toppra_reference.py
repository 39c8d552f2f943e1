"""
toppra (TOPP-RA, Pham and Pham 2018) on the path and constraints of ``retime.optimal_timing``.

The independent reference of test_retime.py and bench/bench_retime.py. toppra's constraints are
linear: a Euclidean norm |first u + second x| <= bound is given to it as a regular polygon in the
plane of the two vectors at each grid point (the norm is all in that plane), circumscribed about
the disk (``inner`` False: a relaxation, so toppra's duration is a lower bound of the exact one)
or inscribed in it (``inner`` True: an upper bound). Both at toppra's interpolation
discretisation, the one retime uses; the velocity limits are toppra's exact bounds on x.
"""

import numpy as np
import toppra
from toppra.constraint import canlinear_colloc_to_interpolate, DiscretizationType, \
    LinearConstraint


class _Interval(toppra.interpolator.AbstractGeometricPath):
    """A path known to toppra only by its interval: the constraints carry its derivatives."""

    def __init__(self, start, end):
        self._interval = np.array([start, end], dtype=float)

    @property
    def path_interval(self):
        return self._interval

    @property
    def dof(self):
        return 3


def _plane(first, second):
    """Orthonormal bases (n, 3) e1, e2 of the planes spanned by first and second (n, 3) rows."""
    seed = np.where(np.linalg.norm(first, axis=1, keepdims=True) > 0, first, second)
    seed = np.where(np.linalg.norm(seed, axis=1, keepdims=True) > 0, seed, [1.0, 0.0, 0.0])
    e1 = seed / np.linalg.norm(seed, axis=1, keepdims=True)
    rest = second - np.einsum('ij,ij->i', second, e1)[:, None] * e1
    fallback = np.cross(e1, np.where(np.abs(e1[:, :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    large = np.linalg.norm(rest, axis=1, keepdims=True) > 1e-12 * np.linalg.norm(
        second, axis=1, keepdims=True)
    e2 = np.where(large, rest, fallback)
    return e1, e2 / np.linalg.norm(e2, axis=1, keepdims=True)


class NormConstraint(LinearConstraint):
    """|first u + second x| <= bound as a polygon of ``sides``; optionally x <= xmax (n,)."""

    def __init__(self, first, second, bound, sides, inner, xmax=None):
        super().__init__()
        self.discretization_type = DiscretizationType.Interpolation
        self._first, self._second, self._xmax = first, second, xmax
        self._bound = None if bound is None else bound * (np.cos(np.pi / sides) if inner else 1.0)
        self._angles = 2.0 * np.pi * np.arange(sides) / sides

    def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
        """Return toppra's (a, b, c, F, g, ubound, xbound) at the interpolation scheme."""
        xbound = None if self._xmax is None else np.column_stack(
            [np.zeros_like(self._xmax), self._xmax])
        if self._bound is None:
            return None, None, None, None, None, None, xbound
        e1, e2 = _plane(self._first, self._second)
        normals = (np.cos(self._angles)[None, :, None] * e1[:, None]
                   + np.sin(self._angles)[None, :, None] * e2[:, None])
        g = np.full(normals.shape[:2], self._bound)
        a, b, c, F, g, *_ = canlinear_colloc_to_interpolate(
            self._first, self._second, np.zeros_like(self._first), normals, g, None, None,
            gridpoints)
        return a, b, c, F, g, None, xbound


def toppra_duration(derivatives, grid, limits, start_rate, end_rate, inner, sides=64,
                    max_rate=1.0):
    """
    Duration, s, of toppra's timing on ``grid`` (N + 1,) from sdot ``start_rate`` to ``end_rate``.

    ``derivatives`` and ``limits`` as for ``retime.optimal_timing``; the velocity limits and
    sdot <= max_rate are exact bounds on x at the grid points, the acceleration limits
    polygons (see the module docstring). None if toppra finds no parameterisation.
    """
    v, a, omega, alpha = derivatives(grid)
    xmax = np.full(len(grid), max_rate ** 2)
    with np.errstate(divide='ignore'):
        for bound, vectors in ((limits.max_angular_velocity, omega),
                               (limits.max_linear_velocity, v)):
            if bound > 0:
                xmax = np.minimum(xmax, bound ** 2 / np.einsum('ij,ij->i', vectors, vectors))
    constraints = [NormConstraint(first, second, bound, sides, inner)
                   for bound, first, second in ((limits.max_angular_acceleration, omega, alpha),
                                                (limits.max_linear_acceleration, v, a))
                   if bound > 0]
    if constraints:
        constraints[0]._xmax = xmax
    else:
        constraints = [NormConstraint(omega, alpha, None, 4, False, xmax)]
    instance = toppra.algorithm.TOPPRA(constraints, _Interval(grid[0], grid[-1]),
                                       gridpoints=grid, solver_wrapper='seidel')
    _, rate, _ = instance.compute_parameterization(start_rate, end_rate)
    if rate is None or not np.all(np.isfinite(rate)):
        return None
    return float(np.sum(2.0 * np.diff(grid) / (rate[:-1] + rate[1:])))
