"""
Position and orientation splines through the same timed waypoints, solved and sampled as one.

The default plan (position path ``spline``, orientation method ``spline``) is a clamped cubic
spline of the 3 position coordinates (SplinePath) and one of the 4 Euler parameters
(QuaternionSpline, the paper's section 3.2) on the same knots. As one 7-component spline they
take one tridiagonal solve, and each sampling one segment search and one Horner pass instead of
two. ``position`` and ``orientation`` are the two usual objects over its components, for
whatever takes them one at a time.
"""

import numpy as np
from numpy.typing import ArrayLike

from .orientation import normalised_kinematics, QuaternionSpline
from .position import SplinePath
from .spline import CHUNK, ClampedCubicSpline, Kinematics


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
        self.orientation = QuaternionSpline.on_spline(spline.components(slice(3, 7)), times,
                                                      quats)
        self.position = SplinePath.on_spline(spline.components(slice(0, 3)), times, points,
                                             *velocities)
        self.start_time = self.position.start_time
        self.duration = self.position.duration
        self._spline = spline

    def evaluate(self, t: ArrayLike) -> tuple[Kinematics, Kinematics]:
        """
        Sample both at times ``t`` (s, float or (m,)) -> ((p, v, a), (q, omega, alpha)).

        t is on the clock of ``times``. The same values as ``position.evaluate(t)`` and
        ``orientation.evaluate(t)``.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float)) - self.start_time
        m = len(t)
        position = np.empty((3, 3, m))                              # as SplinePath gives it
        orientation = np.empty((m, 4)), np.empty((m, 3)), np.empty((m, 3))
        for start in range(0, m, CHUNK):
            part = slice(start, start + CHUNK)
            columns = self._spline.columns(t[part], 2)              # (3, 7, chunk)
            position[:, :, part] = columns[:, :3]
            normalised_kinematics(*columns[:, 3:], out=[x[part] for x in orientation])
        return tuple(position.transpose(0, 2, 1)), orientation
