"""
Position paths: the translational half of a pose trajectory.

Every path has ``start_time`` and ``duration`` in seconds and ``evaluate(t) -> (p, v, a)``, each
of shape (n, 3), in m, m/s and m/s^2. The paths through timed waypoints take t on the clock of
their ``times``, as scipy's splines do: they start at ``times[0]`` and last
``times[-1] - times[0]``; the others start at t = 0. Before the start the path holds its first
point and after the end its last, with zero velocity and acceleration there.

- LinePath: straight line between two points with a timing law (the paper's Fig. 4).
- PiecewiseLinePath: straight lines through timed waypoints, stopping at each one.
- ArcPath: circular arc between two points, around a center or through a via point (Fig. 5).
- HelixPath: helix around the z axis (the paper's second simulation).
- SplinePath: clamped cubic spline through timed waypoints, per axis.
- HoldPath: a constant position.
"""

import numpy as np
from numpy.typing import ArrayLike

from ..errors import clip, format_numbers, PlanningError
from .spline import check_increasing, ClampedCubicSpline, Kinematics
from .timing import check_law, timing_law


def _vector(value: ArrayLike, field: str) -> np.ndarray:
    """``value`` as a finite ndarray of shape (3,); PlanningError naming ``field`` otherwise."""
    try:
        out = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise PlanningError(f'{field}: must be 3 numbers, got {clip(repr(value))}') from None
    if out.shape != (3,):
        raise PlanningError(f'{field}: must be 3 numbers, got shape {out.shape}: '
                            f'{clip(repr(value))}')
    if not np.all(np.isfinite(out)):
        raise PlanningError(f'{field}: must be finite, got {format_numbers(out)}')
    return out


def _number(value: float, field: str, positive: bool = False) -> float:
    """``value`` as a finite float (> 0 if ``positive``); PlanningError naming ``field``."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise PlanningError(f'{field}: must be a number, got {clip(repr(value))}') from None
    if not np.isfinite(out) or (positive and out <= 0):
        kind = 'a positive finite number' if positive else 'finite'
        raise PlanningError(f'{field}: must be {kind}, got {out!r}')
    return out


def _waypoints(times: ArrayLike, points: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Validate knot times (n,), seconds, and positions (n, 3), m; return both as float arrays."""
    try:
        times = np.asarray(times, dtype=float)
        points = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise PlanningError('waypoints: times and positions must be numbers') from None
    if times.ndim != 1 or len(times) < 2 or points.shape != (len(times), 3):
        raise PlanningError(f'waypoints: need n >= 2 times of shape (n,) and positions of shape '
                            f'(n, 3), got times {times.shape} and positions {points.shape}')
    bad_time, bad_point = ~np.isfinite(times), ~np.all(np.isfinite(points), axis=1)
    if np.any(bad_time | bad_point):
        k = int(np.argmax(bad_time | bad_point))
        if bad_time[k]:
            raise PlanningError(f'waypoint {k}: t must be finite, got {float(times[k])!r}')
        raise PlanningError(f'waypoint {k}: position must be finite, got '
                            f'{format_numbers(points[k])}')
    check_increasing(times)
    return times, points


def _lerp(a: np.ndarray, b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(1 - s) a + s b, exact at s = 0 and s = 1; a, b (n, 3), s (n,)."""
    s = s[:, None]
    return (1.0 - s) * a + s * b


class _Path:
    """
    Base class: holds the ends outside [start_time, start_time + duration], ``_evaluate`` inside.

    Subclasses set ``duration`` and implement ``_evaluate(tau)`` for tau = t - start_time of shape
    (n,) in [0, duration]. ``start_time`` is 0 except for waypoint paths: their first knot.
    """

    start_time = 0.0

    def evaluate(self, t: ArrayLike) -> Kinematics:
        """
        Position, velocity and acceleration at times ``t``.

        Parameters
        ----------
        t : float or array_like, shape (n,)
            Seconds on the path's clock: from ``start_time`` (the first knot of a waypoint
            path, else 0) to ``start_time + duration``.

        Returns
        -------
        p, v, a : ndarray, shape (n, 3)
            m, m/s, m/s^2 (n = 1 for scalar t). Before the start the start position is held
            and after the end the end position, with zero v and a.

        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if t.ndim != 1:
            raise PlanningError(f't: must be a float or of shape (n,), got shape {t.shape}')
        t = t - self.start_time
        p, v, a = self._evaluate(np.minimum(np.maximum(t, 0.0), self.duration))
        outside = (t < 0.0) | (t > self.duration)
        v[outside] = 0.0
        a[outside] = 0.0
        return p, v, a

    def _evaluate(self, t: np.ndarray) -> Kinematics:
        raise NotImplementedError


class LinePath(_Path):
    """
    Straight line p(t) = r0 + s(t) (r1 - r0) with a timing law (the paper's Fig. 4).

    Parameters
    ----------
    start, end : array_like, shape (3,)
        r0 and r1, m.
    duration : float
        Seconds, > 0.
    law : str
        Timing law, one of ``timing.LAWS``.

    """

    def __init__(self, start: ArrayLike, end: ArrayLike, duration: float, law: str = 'cubic'
                 ) -> None:
        """Validate the end points, duration and law."""
        check_law(law)
        self.start = _vector(start, 'start')
        self.end = _vector(end, 'end')
        self.duration = _number(duration, 'duration', positive=True)
        self.law = law

    def _evaluate(self, t: np.ndarray) -> Kinematics:
        s, ds, dds = timing_law(t, self.duration, self.law)[:3]
        d = self.end - self.start
        return _lerp(self.start, self.end, s), ds[:, None] * d, dds[:, None] * d


class PiecewiseLinePath(_Path):
    """
    Straight lines between consecutive timed waypoints, stopping at each one.

    Segment k runs from ``points[k]`` to ``points[k + 1]`` over [times[k], times[k + 1]] with the
    timing law over that interval, so v = 0 at every waypoint. At a knot, a is the value of the
    segment that starts there (it jumps for laws with s''(0) != 0, such as the cubic).

    Parameters
    ----------
    times : array_like, shape (n,)
        Knot times, n >= 2, strictly increasing, seconds: the path's clock.
    points : array_like, shape (n, 3)
        Waypoint positions, m.
    law : str
        Timing law, one of ``timing.LAWS``.

    """

    def __init__(self, times: ArrayLike, points: ArrayLike, law: str = 'cubic') -> None:
        """Validate the waypoints and the law."""
        check_law(law)
        self.times, self.points = _waypoints(times, points)
        self.start_time = float(self.times[0])
        self._knots = self.times - self.times[0]
        self.duration = float(self._knots[-1])
        self.law = law

    def _evaluate(self, t: np.ndarray) -> Kinematics:
        knots = self._knots
        k = np.clip(np.searchsorted(knots, t, side='right') - 1, 0, len(knots) - 2)
        h = knots[k + 1] - knots[k]
        s, ds, dds = timing_law((t - knots[k]) / h, 1.0, self.law)[:3]
        a, b = self.points[k], self.points[k + 1]
        return _lerp(a, b, s), (ds / h)[:, None] * (b - a), (dds / h ** 2)[:, None] * (b - a)


class ArcPath(_Path):
    """
    Circular arc from ``start`` to ``end`` with a timing law (the paper's Fig. 5).

    The arc angle is phi(t) = s(t) Phi. Give exactly one of ``center`` (the shorter arc around
    it) or ``via`` (the circle through start, via, end, traversed in that order; it may be more
    than half a circle).

    Parameters
    ----------
    start, end : array_like, shape (3,)
        Arc end points, m.
    duration : float
        Seconds, > 0.
    law : str
        Timing law, one of ``timing.LAWS``.
    center : array_like, shape (3,), optional
        Arc center, m; |start - center| and |end - center| must agree to 1e-6 relative.
    via : array_like, shape (3,), optional
        A third point on the arc, m, not collinear with start and end.

    Attributes
    ----------
    center : ndarray, shape (3,)
        m.
    radius : float
        |start - center|, m.
    normal : ndarray, shape (3,)
        Unit axis; the arc turns positively (right-handed) about it.
    angle : float
        Phi, the swept angle, rad, in (0, 2 pi).

    """

    def __init__(self, start: ArrayLike, end: ArrayLike, duration: float, law: str = 'cubic',
                 center: ArrayLike | None = None, via: ArrayLike | None = None) -> None:
        """Validate the inputs and find the circle: center, radius, plane and swept angle."""
        check_law(law)
        self.start = _vector(start, 'start')
        self.end = _vector(end, 'end')
        self.duration = _number(duration, 'duration', positive=True)
        self.law = law
        if (center is None) == (via is None):
            raise PlanningError('arc: give exactly one of center and via, got '
                                f'center={center!r}, via={via!r}')
        if center is not None:
            self.center = _vector(center, 'center')
            u, w = self.start - self.center, self.end - self.center
            r0, r1 = float(np.linalg.norm(u)), float(np.linalg.norm(w))
            if r0 == 0 or r1 == 0:
                raise PlanningError(f'center: must differ from start and end, got '
                                    f'{format_numbers(self.center)}')
            if abs(r0 - r1) > 1e-6 * max(r0, r1):
                raise PlanningError(f'center: |start - center| = {r0!r} and |end - center| = '
                                    f'{r1!r} differ; the ends must be on one circle')
            normal = np.cross(u, w)
            if np.linalg.norm(normal) <= 1e-9 * r0 * r1:
                raise PlanningError(f'center: start, center and end are collinear (center '
                                    f'{format_numbers(self.center)}): the arc is ambiguous, give '
                                    'via instead')
        else:
            via = _vector(via, 'via')
            chord, side = via - self.start, self.end - self.start
            normal = np.cross(chord, side)
            n2 = normal @ normal
            if n2 <= (1e-9 * np.linalg.norm(chord) * np.linalg.norm(side)) ** 2:
                raise PlanningError(f'via: start, via {format_numbers(via)} and end are '
                                    'collinear; no circle passes through them')
            # Circumcenter of the triangle (start, via, end).
            self.center = self.start + np.cross(
                (chord @ chord) * side - (side @ side) * chord, normal) / (2.0 * n2)
            u, w = self.start - self.center, self.end - self.center
            r0, r1 = np.linalg.norm(u), np.linalg.norm(w)
        self.normal = normal / np.linalg.norm(normal)
        self.radius = float(r0)
        self._radius_change = float(r1 - r0)   # rounding only; keeps p(T) = end exactly
        self._e1 = u / r0
        self._e2 = np.cross(self.normal, self._e1)
        self.angle = float(np.arctan2(w @ self._e2, w @ self._e1) % (2.0 * np.pi))

    def _evaluate(self, t: np.ndarray) -> Kinematics:
        s, ds, dds = timing_law(t, self.duration, self.law)[:3]
        phi = s * self.angle
        radial = np.cos(phi)[:, None] * self._e1 + np.sin(phi)[:, None] * self._e2
        tangent = np.cross(self.normal, radial)
        r = (self.radius + s * self._radius_change)[:, None]
        # q(s) = r(s) radial(phi(s)); derivatives with respect to s, then the chain rule.
        q1 = self._radius_change * radial + r * self.angle * tangent
        q2 = 2.0 * self._radius_change * self.angle * tangent - r * self.angle ** 2 * radial
        p = self.center + r * radial
        return p, ds[:, None] * q1, dds[:, None] * q1 + (ds ** 2)[:, None] * q2


class HelixPath(_Path):
    """
    Helix r(t) = c + [R cos(w t + phase), R sin(w t + phase), v t] (the paper's 2nd example).

    Parameters
    ----------
    center : array_like, shape (3,)
        c, m: the point on the axis at t = 0.
    radius : float
        R >= 0, m.
    angular_rate : float
        w, rad/s (negative turns clockwise about z).
    climb_rate : float
        v, m/s along z.
    duration : float
        Seconds, > 0. The helix does not stop at its ends: v jumps to zero outside [0, T].
    phase : float
        rad.

    """

    def __init__(self, center: ArrayLike, radius: float, angular_rate: float, climb_rate: float,
                 duration: float, phase: float = 0.0) -> None:
        """Validate the helix parameters."""
        self.center = _vector(center, 'center')
        self.radius = _number(radius, 'radius')
        if self.radius < 0:
            raise PlanningError(f'radius: must be >= 0, got {self.radius!r}')
        self.angular_rate = _number(angular_rate, 'angular_rate')
        self.climb_rate = _number(climb_rate, 'climb_rate')
        self.duration = _number(duration, 'duration', positive=True)
        self.phase = _number(phase, 'phase')

    def _evaluate(self, t: np.ndarray) -> Kinematics:
        w, r = self.angular_rate, self.radius
        theta = w * t + self.phase
        c, s, zero = np.cos(theta), np.sin(theta), np.zeros_like(t)
        p = self.center + np.stack([r * c, r * s, self.climb_rate * t], axis=1)
        v = np.stack([-r * w * s, r * w * c, np.full_like(t, self.climb_rate)], axis=1)
        a = np.stack([-r * w ** 2 * c, -r * w ** 2 * s, zero], axis=1)
        return p, v, a


class SplinePath(_Path):
    """
    Clamped cubic spline through timed waypoint positions, one per axis (C2).

    Parameters
    ----------
    times : array_like, shape (n,)
        Knot times, n >= 2, strictly increasing, seconds: the path's clock.
    points : array_like, shape (n, 3)
        Waypoint positions, m.
    start_velocity, end_velocity : array_like, shape (3,), optional
        Velocity at the first and last knot, m/s; None means zero. A nonzero start velocity
        continues a moving state when replanning.

    """

    def __init__(self, times: ArrayLike, points: ArrayLike,
                 start_velocity: ArrayLike | None = None,
                 end_velocity: ArrayLike | None = None) -> None:
        """Validate the waypoints and end velocities and solve for the spline."""
        times, points, start_velocity, end_velocity = self.knots(times, points, start_velocity,
                                                                 end_velocity)
        self._attach(times, points, start_velocity, end_velocity,
                     ClampedCubicSpline(times - times[0], points, start_velocity, end_velocity))

    @staticmethod
    def knots(times: ArrayLike, points: ArrayLike, start_velocity: ArrayLike | None = None,
              end_velocity: ArrayLike | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Validate the arguments of the constructor; return them as float arrays."""
        times, points = _waypoints(times, points)
        return times, points, *(np.zeros(3) if v is None else _vector(v, name) for v, name in (
            (start_velocity, 'start_velocity'), (end_velocity, 'end_velocity')))

    @classmethod
    def on_spline(cls, spline: ClampedCubicSpline, times: np.ndarray, points: np.ndarray,
                  start_velocity: np.ndarray, end_velocity: np.ndarray) -> 'SplinePath':
        """Return the path of ``spline`` on times - times[0], from ``knots()`` (a PoseSpline's)."""
        path = cls.__new__(cls)
        path._attach(times, points, start_velocity, end_velocity, spline)
        return path

    def _attach(self, times: np.ndarray, points: np.ndarray, start_velocity: np.ndarray,
                end_velocity: np.ndarray, spline: ClampedCubicSpline) -> None:
        self.times, self.points = times, points
        self.start_velocity, self.end_velocity = start_velocity, end_velocity
        self.start_time = float(times[0])
        self.duration = float(spline.times[-1])
        self._spline = spline

    def _evaluate(self, t: np.ndarray) -> Kinematics:
        p, v, a = self._spline.columns(t, 2).transpose(0, 2, 1)
        return p, v, a


class HoldPath(_Path):
    """
    A constant position.

    Parameters
    ----------
    point : array_like, shape (3,)
        m.
    duration : float
        Seconds, > 0.

    """

    def __init__(self, point: ArrayLike, duration: float) -> None:
        """Validate the point and duration."""
        self.point = _vector(point, 'point')
        self.duration = _number(duration, 'duration', positive=True)

    def _evaluate(self, t: np.ndarray) -> Kinematics:
        zero = np.zeros((len(t), 3))
        return np.broadcast_to(self.point, (len(t), 3)).copy(), zero, zero.copy()
