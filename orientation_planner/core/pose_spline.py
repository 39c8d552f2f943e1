"""
Position and orientation splines through the same timed waypoints, solved and sampled as one.

The default plan (position path ``spline``, orientation method ``spline``) is a clamped cubic
spline of the 3 position coordinates (SplinePath) and one of the 4 Euler parameters
(QuaternionSpline, the paper's section 3.2) on the same knots. As one 7-component spline they
take one tridiagonal solve, and each sampling one pass (``kernels.pose_rows``) instead of two.
``position`` and ``orientation`` are the two usual objects over its components, for whatever
takes them one at a time.
"""

import math

import numpy as np
from numpy.typing import ArrayLike

from ..errors import format_numbers, PlanningError
from .kernels import (A, ALPHA, OMEGA, P, pose_block, pose_rows, pose_spline, PoseSplineSolve, Q,
                      RowFigures, V)
from .orientation import DEFAULT_MIN_NORM, guard_settled, NORM_RESOLUTION, QuaternionSpline
from .position import SplinePath
from .spline import ClampedCubicSpline, Kinematics


class PoseSpline:
    """
    SplinePath and QuaternionSpline through the same knots, on one spline.

    Parameters
    ----------
    times : array_like, shape (n,)
        Strictly increasing knot times, seconds, n >= 2: ``evaluate`` takes t on this clock.
    points : array_like, shape (n, 3)
        Waypoint positions, m.
    quats_wxyz : array_like, shape (n, 4)
        Unit quaternions at the knots.
    start_velocity, start_omega : array_like, shape (3,), optional
        m/s and rad/s (fixed frame) at the first knot; None means zero.
    shortest_path : bool
        Flip waypoint signs so that consecutive dot products are >= 0.
    end_velocity, end_omega : array_like, shape (3,), optional
        m/s and rad/s (fixed frame) at the last knot; None means zero.

    """

    def __init__(self, times: ArrayLike, points: ArrayLike, quats_wxyz: ArrayLike,
                 start_velocity: ArrayLike | None = None, start_omega: ArrayLike | None = None,
                 shortest_path: bool = True, end_velocity: ArrayLike | None = None,
                 end_omega: ArrayLike | None = None) -> None:
        """Validate the waypoints as the two classes do, solve once, check the norm."""
        times, quats, *quat_slopes = QuaternionSpline.knots(times, quats_wxyz, start_omega,
                                                            end_omega, shortest_path)
        times, points, *velocities = SplinePath.knots(times, points, start_velocity,
                                                      end_velocity)
        spline = ClampedCubicSpline(times - times[0], np.hstack([points, quats]),
                                    *(np.concatenate(pair) for pair in zip(velocities,
                                                                           quat_slopes)))
        self._orientation = QuaternionSpline.on_spline(spline.components(slice(3, 7)), times,
                                                       quats)
        self._position = SplinePath.on_spline(spline.components(slice(0, 3)), times, points,
                                              *velocities)
        self.start_time = self._position.start_time
        self.duration = self._position.duration
        self._spline = spline

    @classmethod
    def checked(cls, times: np.ndarray, points: np.ndarray, quats_wxyz: np.ndarray,
                start_velocity: np.ndarray | None = None, start_omega: np.ndarray | None = None,
                shortest_path: bool = True, end_velocity: np.ndarray | None = None,
                end_omega: np.ndarray | None = None) -> 'PoseSpline':
        """
        Build from waypoints that ``waypoints.validate_request`` made: no check again.

        ``times`` (n,) increasing float, ``points`` (n, 3) finite, ``quats_wxyz`` (n, 4) unit;
        the end derivatives (3,) are checked finite here. The constructor's spline, to within
        rounding (xi_dot from omega is computed in another order: last-bit differences).
        """
        start = _slopes(quats_wxyz[0], start_velocity, start_omega, 'start state')
        end = _slopes(quats_wxyz[-1], end_velocity, end_omega, 'end state')
        knots = times - times[0]
        solved = pose_spline(knots, points, quats_wxyz, shortest_path, start, end,
                             DEFAULT_MIN_NORM, NORM_RESOLUTION)
        return cls.from_solve(times, knots, points, solved, start, end)

    @classmethod
    def from_solve(cls, times: np.ndarray, knots: np.ndarray, points: np.ndarray,
                   solved: PoseSplineSolve, start: np.ndarray, end: np.ndarray) -> 'PoseSpline':
        """
        Return the spline that ``kernels.pose_spline`` solved: no check, no solve again.

        ``times`` (n,) s and ``knots`` = times - times[0], ``points`` (n, 3) m, ``start`` and
        ``end`` (7,) the slopes it was solved with; PlanningError where its norm dips below
        DEFAULT_MIN_NORM (QuaternionSpline's guard). ``position`` and ``orientation`` are built
        when first asked (sampling needs neither), the orientation at once where the guard has
        work: segments whose bounds it refines, or a bound below DEFAULT_MIN_NORM.
        """
        joint = cls.__new__(cls)
        joint._spline = ClampedCubicSpline.from_columns(knots, solved.columns)
        joint.start_time = float(times[0])
        joint.duration = float(knots[-1])
        joint._times, joint._points, joint._solved = times, points, solved
        joint._end_slopes = start, end         # (7,) each: the position path's are [:3]
        joint._orientation = joint._position = None
        if not guard_settled(solved, DEFAULT_MIN_NORM):
            joint.orientation           # the norm guard refines its bounds, or refuses, now
        return joint

    @property
    def orientation(self) -> QuaternionSpline:
        """Return the QuaternionSpline of components 3 to 6 (from_solve: built when asked)."""
        if self._orientation is None:
            self._orientation = QuaternionSpline.on_spline(
                self._spline.components(slice(3, 7)), self._times, self._solved.aligned,
                solved=self._solved)
        return self._orientation

    @property
    def position(self) -> SplinePath:
        """Return the SplinePath of components 0 to 2 (from_solve: built when first asked)."""
        if self._position is None:
            start, end = self._end_slopes
            self._position = SplinePath.on_spline(self._spline.components(slice(0, 3)),
                                                  self._times, self._points, start[:3], end[:3])
        return self._position

    def same_from(self, other: 'PoseSpline') -> float:
        """Return the t from which ``other`` is this spline bit for bit (ClampedCubicSpline's)."""
        return self._spline.same_from(other._spline)

    @property
    def solved(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (knots (n,) from 0, columns (4, 7, n - 1)) as kernels.pose_rows takes them."""
        return self._spline.times, self._spline._columns

    def rows(self, t: ArrayLike) -> np.ndarray:
        """
        Sample both at times ``t`` (s, float or (m,)) -> (m, 19): p, q, v, omega, a, alpha.

        One pass (``kernels.pose_rows``); columns as ``kernels.P`` to ``kernels.ALPHA`` name
        them. t is on the clock of ``times``.
        """
        return self.rows_from_start(np.atleast_1d(np.asarray(t, dtype=float)) - self.start_time)

    def rows_from_start(self, s: np.ndarray) -> np.ndarray:
        """Sample both at ``s`` (m,) float, s after the first knot -> (m, 19) as ``rows``."""
        return pose_rows(self._spline.times, self._spline._columns, s)

    def tick_rows(self, knots: bool, first_ns: int, period_ns: int,
                  count: int) -> tuple[np.ndarray, RowFigures]:
        """Sample ``count`` ticks, after the knots if ``knots``: ``kernels.pose_block``."""
        return pose_block(self._spline.times, self._spline._columns, knots, first_ns, period_ns,
                          count)

    def evaluate(self, t: ArrayLike) -> tuple[Kinematics, Kinematics]:
        """
        Sample both at times ``t`` (s, float or (m,)) -> ((p, v, a), (q, omega, alpha)).

        t is on the clock of ``times``. The same values as ``position.evaluate(t)`` and
        ``orientation.evaluate(t)``, as views of one ``rows(t)`` array.
        """
        rows = self.rows(t)
        return (rows[:, P], rows[:, V], rows[:, A]), (rows[:, Q], rows[:, OMEGA], rows[:, ALPHA])


def _rate_from_omega(q: np.ndarray, omega: np.ndarray) -> list[float]:
    """xi_dot = E(xi)^T omega / 2 (eq. 10) of one quaternion (4,) wxyz and omega (3,), rad/s."""
    eta, e1, e2, e3 = q.tolist()
    w1, w2, w3 = omega.tolist()
    # E^T omega = [-eps . omega, eta omega - eps x omega]
    return [-0.5 * (e1 * w1 + e2 * w2 + e3 * w3),
            0.5 * (eta * w1 - (e2 * w3 - e3 * w2)),
            0.5 * (eta * w2 - (e3 * w1 - e1 * w3)),
            0.5 * (eta * w3 - (e1 * w2 - e2 * w1))]


def _slopes(quat: np.ndarray, velocity: np.ndarray | None, omega: np.ndarray | None,
            end: str) -> np.ndarray:
    """
    Return the (7,) spline slopes [v, xi_dot] at an end from v (3,) m/s and omega (3,) rad/s.

    ``quat`` (4,) is that end's unit quaternion; None is at rest. PlanningError names ``end``
    when a value is not finite.
    """
    values = [0.0, 0.0, 0.0] if velocity is None else np.asarray(velocity, float).tolist()
    values += [0.0] * 4 if omega is None else _rate_from_omega(quat, np.asarray(omega, float))
    slopes = np.array(values)
    if not all(map(math.isfinite, values)):
        raise PlanningError(f'{end}: velocity and omega must be finite, got '
                            f'{format_numbers(slopes)} (v, xi_dot)')
    return slopes
