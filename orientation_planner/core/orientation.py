"""
Orientation trajectories from Euler parameters (paper section 3).

- ``PointToPoint``: xi(t) = z / |z|, z = xi0 + s(t) (xif - xi0) (eq. 13, 15, 16).
- ``QuaternionSpline``: a clamped cubic spline per Euler parameter through timed waypoints,
  then normalised (section 3.2), with given end angular velocities (zero by default).
- ``PiecewiseSlerp``: spherical linear interpolation (eq. 12) between consecutive waypoints, the
  reference the paper compares with (omega jumps at the waypoints).

Every class has ``start_time``, ``duration`` and ``evaluate(t) -> (q, omega, alpha)`` with q of
shape (n, 4) wxyz and omega, alpha of shape (n, 3) in the fixed frame (rad/s, rad/s^2):
omega = 2 E xi_dot (eq. 11) and alpha = 2 E xi_ddot (E(xi_dot) xi_dot = 0). The classes built
from knot ``times`` take t on the clock of ``times``, as scipy's splines do: they start at
``times[0]`` and last ``times[-1] - times[0]``; ``PointToPoint`` starts at t = 0. Outside
[start_time, start_time + duration] the end orientation is held with zero omega and alpha.
"""

import numpy as np
from numpy.typing import ArrayLike

from . import quaternion as quat
from ..errors import clip, PlanningError
from .kernels import (align_signs, norm_bounds, pair_products, PAIRS_TO_POWERS, PosePlan,
                      PoseSplineSolve)
from .spline import CHUNK, check_increasing, ClampedCubicSpline, Kinematics
from .timing import _normalised_law, check_law, timing_law

#: Smallest raw norm |z(t)| accepted before normalisation. Below it the normalisation divides by
#: a small number and amplifies omega and alpha (by 1/|z| and 1/|z|^2); at zero it is undefined.
DEFAULT_MIN_NORM = 0.1


def _unit_quaternions(quats: ArrayLike, name: str = 'orientation') -> np.ndarray:
    """Validate (n, 4) near-unit quaternions and return them normalised."""
    q = np.asarray(quats, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4:
        raise PlanningError(f'{name}: expected shape (n, 4) wxyz, got {q.shape}')
    norms = np.sqrt(np.einsum('ij,ij->i', q, q))
    bad = ~np.isfinite(norms) | (np.abs(norms - 1.0) > quat.UNIT_NORM_TOLERANCE)
    if np.any(bad):
        k = int(np.argmax(bad))
        raise PlanningError(f'waypoint {k}: {name} must be a unit quaternion, got {q[k].tolist()}')
    return q / norms[:, None]


def _normalised(z: np.ndarray, z_dot: np.ndarray, z_ddot: np.ndarray) -> Kinematics:
    """
    Return (q, omega, alpha) of xi = z / |z| from raw z, z', z'' (m, 4) each (eq. 15, 16, 11).

    ``normalised_kinematics`` on their component rows: no (m, 3, 4) matrices; z is scaled in
    place.
    """
    out = [np.empty((len(z), 4)), np.empty((len(z), 3)), np.empty((len(z), 3))]
    normalised_kinematics(z.T, z_dot.T, z_ddot.T, out)
    return out[0], out[1], out[2]


def _hold_outside(t: np.ndarray, duration: float, q: np.ndarray, omega: np.ndarray,
                  alpha: np.ndarray) -> Kinematics:
    outside = (t < 0) | (t > duration)
    omega[outside] = 0.0
    alpha[outside] = 0.0
    return q, omega, alpha


def _check_duration(duration: float) -> float:
    if not np.isfinite(duration) or duration <= 0:
        raise PlanningError(f'duration must be a positive finite number of seconds, got '
                            f'{duration!r}')
    return float(duration)


class PointToPoint:
    """
    Rest-to-rest rotation xi(t) = (xi0 + s(t)(xif - xi0)) / |...| (eq. 13 to 16).

    Parameters
    ----------
    q0, qf : array_like, shape (4,)
        Start and final unit quaternions, wxyz.
    duration : float
        T > 0, seconds.
    law : str
        Timing law s(t) of ``timing.LAWS`` (eq. 14); the paper uses ``cubic``.
    shortest_path : bool
        Flip qf so that q0 . qf >= 0; False keeps the signs as given (the long way when negative).
    min_norm : float
        Smallest raw norm |z| accepted (PlanningError below it).

    Notes
    -----
    Time t counts seconds from the start of the rotation: ``evaluate(0)`` is q0 and
    ``evaluate(duration)`` is qf.

    """

    start_time = 0.0

    def __init__(self, q0: ArrayLike, qf: ArrayLike, duration: float, law: str = 'cubic',
                 shortest_path: bool = True, min_norm: float = DEFAULT_MIN_NORM) -> None:
        check_law(law)
        ends = _unit_quaternions([q0, qf])
        if shortest_path:
            ends = align_signs(ends)
        self.q0, self.qf = ends
        self.duration = _check_duration(duration)
        self.law = law
        delta = self.qf - self.q0
        # min over s in [0, 1] of |q0 + s delta|, at s* = -q0.delta / |delta|^2 (clipped).
        dd = float(delta @ delta)
        s_star = 0.0 if dd == 0 else float(np.clip(-(self.q0 @ delta) / dd, 0.0, 1.0))
        self.min_raw_norm = float(np.linalg.norm(self.q0 + s_star * delta))
        if self.min_raw_norm < min_norm:
            raise PlanningError(
                f'point-to-point: |xi0 + s (xif - xi0)| falls to {self.min_raw_norm:.3g} '
                f'(below {min_norm}): the waypoints are (nearly) antipodal with '
                'shortest_path false; the normalised path is undefined there')

    def evaluate(self, t: ArrayLike) -> Kinematics:
        """
        Orientation, omega and alpha at times t (s from the start, float or (n,)).

        Shapes (n, 4), (n, 3), (n, 3); before 0 q0 and after ``duration`` qf is held at rest.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        s = timing_law(t, self.duration, self.law)[:, :, None]
        delta = self.qf - self.q0
        return _hold_outside(t, self.duration,
                             *_normalised(self.q0 + s[0] * delta, s[1] * delta, s[2] * delta))


class PiecewisePointToPoint:
    """
    Rest-to-rest rotations (``PointToPoint``, eq. 13 to 16) through timed waypoints in turn.

    What a Chain of one PointToPoint per waypoint interval gives (it stops at each waypoint),
    evaluated for all intervals in one pass instead of one per interval.

    Parameters
    ----------
    times : array_like, shape (n,)
        Strictly increasing knot times, seconds, n >= 2; the clock starts at 0 on ``times[0]``
        (``start_time`` 0, as a Chain's).
    quats_wxyz : array_like, shape (n, 4)
        Unit quaternions at the knots, their signs as given (the caller aligns them).
    law : str
        Timing law of every interval (``timing.LAWS``).
    min_norm : float
        Smallest raw norm |z| accepted (PlanningError naming the waypoint below it).

    """

    start_time = 0.0

    def __init__(self, times: ArrayLike, quats_wxyz: ArrayLike, law: str = 'cubic',
                 min_norm: float = DEFAULT_MIN_NORM) -> None:
        check_law(law)
        times = np.asarray(times, dtype=float)
        quats = _unit_quaternions(quats_wxyz)
        if times.shape != (len(quats),) or len(quats) < 2:
            raise PlanningError(f'point-to-point: need n >= 2 times and (n, 4) quaternions, got '
                                f'times {times.shape} and quaternions {quats.shape}')
        steps = np.diff(times)
        if not np.all(steps > 0):
            k = int(np.argmax(~(steps > 0)))
            raise PlanningError(f'waypoint {k + 1}: t must increase, got {float(times[k + 1])!r}'
                                f' after {float(times[k])!r}')
        self.law, self.quats, self.steps = law, quats, steps
        self.offsets = np.concatenate([[0.0], np.cumsum(steps)])
        self.duration = float(self.offsets[-1])
        self._delta = quats[1:] - quats[:-1]
        # min over s in [0, 1] of |q0 + s delta| per interval, at s* = -q0.delta / |delta|^2.
        dd = np.einsum('ij,ij->i', self._delta, self._delta)
        with np.errstate(divide='ignore', invalid='ignore'):
            s_star = np.where(dd == 0, 0.0, np.clip(
                -np.einsum('ij,ij->i', quats[:-1], self._delta) / dd, 0.0, 1.0))
        lowest = np.linalg.norm(quats[:-1] + s_star[:, None] * self._delta, axis=1)
        if np.any(lowest < min_norm):
            k = int(np.argmax(lowest < min_norm))
            raise PlanningError(
                f'waypoint {k + 1}: point-to-point: |xi0 + s (xif - xi0)| falls to '
                f'{lowest[k]:.3g} (below {min_norm}): the waypoints are (nearly) antipodal '
                'with shortest_path false; the normalised path is undefined there')

    @property
    def segments(self) -> list:
        """Return the intervals as PointToPoint objects (made when asked for), as a Chain's."""
        return [PointToPoint(self.quats[k], self.quats[k + 1], self.steps[k], self.law,
                             shortest_path=False) for k in range(len(self.steps))]

    def evaluate(self, t: ArrayLike) -> Kinematics:
        """
        Orientation, omega and alpha at times t (s from the start, float or (m,)).

        Shapes (m, 4), (m, 3), (m, 3); at rest at every waypoint, and before 0 and after
        ``duration`` the end orientations are held.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k = np.clip(np.searchsorted(self.offsets, t, side='right') - 1, 0, len(self.steps) - 1)
        local, h = t - self.offsets[k] + 0.0, self.steps[k]
        tau = np.clip(local / h, 0.0, 1.0)
        law = _normalised_law(self.law, tau) / h ** np.arange(4)[:, None]
        law[1:, (local < 0) | (local > h)] = 0.0
        s = law[:3, :, None]
        delta = self._delta[k]
        return _normalised(self.quats[k] + s[0] * delta, s[1] * delta, s[2] * delta)


def _times_e(w: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray,
             a: np.ndarray) -> np.ndarray:
    """E(z) a (eq. 8) for component rows w, x, y, z (m,) and a (4, m); returns (3, m)."""
    a0, a1, a2, a3 = a
    out = np.empty((3, len(w)))
    out[0], out[1], out[2] = (w * a1 - x * a0 + y * a3 - z * a2, w * a2 - y * a0 + z * a1 - x * a3,
                              w * a3 - z * a0 + x * a2 - y * a1)
    return out


def normalised_kinematics(z: np.ndarray, z_dot: np.ndarray, z_ddot: np.ndarray,
                          out: list) -> None:
    """
    Write (q, omega, alpha) of xi = z / |z| from the raw spline rows z, z', z'' (each (4, m)).

    Since E(z) z = 0 and E(a) a = 0: omega = 2 E(xi) xi' = 2 E(z) z' / |z|^2 (eq. 11), and its
    derivative alpha = 2 E(z) z'' / |z|^2 - omega (2 z.z' / |z|^2): xi', xi'' of eq. 15, 16
    followed by eq. 11, in one pass without (m, 3, 4) matrices.
    ``out`` is (q, omega, alpha) of shapes (m, 4), (m, 3), (m, 3).
    """
    w, x, y, zz = z
    inverse = 1.0 / (w * w + x * x + y * y + zz * zz)
    omega = _times_e(w, x, y, zz, z_dot)
    omega *= 2.0 * inverse
    rate = (w * z_dot[0] + x * z_dot[1] + y * z_dot[2] + zz * z_dot[3])
    rate *= 2.0 * inverse
    alpha = _times_e(w, x, y, zz, z_ddot)
    alpha *= 2.0 * inverse
    alpha -= omega * rate
    z *= np.sqrt(inverse)
    out[0][:], out[1][:], out[2][:] = z.T, omega.T, alpha.T


class QuaternionSpline:
    """
    Orientation through timed waypoints: clamped cubic spline per Euler parameter, normalised.

    Section 3.2 of the paper. The spline of each component passes through the waypoints with end
    slopes xi_dot = E(xi)^T omega / 2 (eq. 10), so the end angular velocities are
    ``start_omega`` and ``end_omega`` (zero by default, as in the paper).

    Parameters
    ----------
    times : array_like, shape (n,)
        Strictly increasing knot times, seconds, n >= 2. ``evaluate`` takes t on this clock:
        ``evaluate(times[0])`` is the first waypoint.
    quats_wxyz : array_like, shape (n, 4)
        Unit quaternions at the knots.
    start_omega, end_omega : array_like, shape (3,), optional
        Angular velocity (fixed frame, rad/s) at the first and last knot; None means zero.
    shortest_path : bool
        Flip waypoint signs so that consecutive dot products are >= 0.
    min_norm : float
        Smallest raw spline norm accepted anywhere (PlanningError below it).

    """

    def __init__(self, times: ArrayLike, quats_wxyz: ArrayLike,
                 start_omega: ArrayLike | None = None, end_omega: ArrayLike | None = None,
                 shortest_path: bool = True, min_norm: float = DEFAULT_MIN_NORM) -> None:
        times, quats, start_slope, end_slope = self.knots(times, quats_wxyz, start_omega,
                                                          end_omega, shortest_path)
        spline = ClampedCubicSpline(times - times[0], quats, start_slope, end_slope)
        self._attach(times, quats, spline, min_norm)

    @staticmethod
    def knots(times: ArrayLike, quats_wxyz: ArrayLike, start_omega: ArrayLike | None = None,
              end_omega: ArrayLike | None = None, shortest_path: bool = True
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """
        Validate the constructor's arguments -> (times, quats, start and end slopes).

        The quaternions are unit and sign-aligned if ``shortest_path``; the slopes are
        xi_dot (4,) of the end omegas (eq. 10), zero for None.
        """
        times = np.array(times, dtype=float)
        quats = _unit_quaternions(quats_wxyz)
        if times.shape != (len(quats),) or len(quats) < 2:
            raise PlanningError(f'spline: need n >= 2 times and (n, 4) quaternions, got times '
                                f'{times.shape} and quaternions {quats.shape}')
        check_increasing(times)
        if shortest_path:
            quats = align_signs(quats)
        slopes = (np.zeros(4) if w is None else quat.rate_from_omega(q, np.asarray(w, dtype=float))
                  for q, w in ((quats[0], start_omega), (quats[-1], end_omega)))
        return times, quats, *slopes

    @classmethod
    def on_spline(cls, spline: ClampedCubicSpline, times: np.ndarray, quats: np.ndarray,
                  min_norm: float = DEFAULT_MIN_NORM,
                  solved: PoseSplineSolve | None = None) -> 'QuaternionSpline':
        """
        Return the orientation of ``spline``, built on times - times[0] from ``knots()``.

        ``solved``: the norm bounds ``kernels.pose_spline`` found for it with ``min_norm``.
        """
        orientation = cls.__new__(cls)
        orientation._attach(times, quats, spline, min_norm, solved)
        return orientation

    def _attach(self, times: np.ndarray, quats: np.ndarray, spline: ClampedCubicSpline,
                min_norm: float, solved: PoseSplineSolve | None = None) -> None:
        """Take the spline through (times - times[0], quats); PlanningError where its norm dips."""
        self.times = times
        self.start_time = float(times[0])
        self.duration = float(spline.times[-1])
        self.quats = quats
        self._spline = spline
        bounds, scales = _segment_norm_bounds(self._spline, min_norm, solved)
        # Any bound below (fmin skips NaN); the solve's least bound holds if it settled it.
        lowest = (solved.lowest if solved is not None and guard_settled(solved, min_norm)
                  else np.fmin.reduce(bounds))
        if lowest < min_norm:
            refused = bounds < min_norm
            # The first segment that dips; where rounding alone refuses, the worst conditioned.
            unresolved = NORM_RESOLUTION * scales ** 2 >= min_norm ** 2
            dips = refused & ~unresolved
            k = int(np.argmax(dips) if np.any(dips) else np.argmax(np.where(refused, scales, 0)))
            unresolved = (f' (its coefficients reach {scales[k]:.3g}: more than double '
                          'precision resolves for so big a step in so short a time)'
                          if unresolved[k] else '')
            raise PlanningError(
                f'waypoint {k}: the raw spline norm falls to {bounds[k]:.3g} (below {min_norm}) '
                f'between t = {times[k]:g} s and t = {times[k + 1]:g} s{unresolved}; add '
                'waypoints or time between them, or use shortest_path')

    @property
    def min_raw_norm(self) -> float:
        """Smallest |spline(t)| before normalisation over the whole range (exact per segment)."""
        segments = np.arange(len(self.times) - 1)
        return float(_segment_min_norms(self._spline, segments).min())

    def raw(self, t: ArrayLike) -> np.ndarray:
        """Evaluate the unnormalised component splines and derivatives, shape (4, n, 4)."""
        return self._spline.evaluate(np.asarray(t, dtype=float) - self.start_time)

    def evaluate(self, t: ArrayLike) -> Kinematics:
        """
        Orientation, omega and alpha at times t (s, on the clock of ``times``).

        Shapes (n, 4), (n, 3), (n, 3); before ``times[0]`` the first and after ``times[-1]``
        the last orientation is held with zero omega and alpha.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float)) - self.start_time
        m = len(t)
        out = np.empty((m, 4)), np.empty((m, 3)), np.empty((m, 3))
        for start in range(0, m, CHUNK):
            part = slice(start, start + CHUNK)
            normalised_kinematics(*self._spline.columns(t[part], 2),
                                  out=[x[part] for x in out])
        return out


#: Rounding of |z|^2 relative to the squared sum of a segment's coefficients (256 eps).
NORM_RESOLUTION = 256 * np.finfo(float).eps


def _segment_polynomials(spline, segments=slice(None)):
    """|z(tau)|^2 per segment as a degree-6 polynomial in tau = (t - t_k) / h_k; shape (m, 7)."""
    return (PAIRS_TO_POWERS @ pair_products(spline.times, spline._columns, segments)).T


def guard_settled(solved: PoseSplineSolve | PosePlan, min_norm: float) -> bool:
    """
    Tell whether a solve's own bounds pass the norm guard: none to refine, none below.

    ``solved``: ``kernels.pose_spline``'s (or ``pose_plan``'s PosePlan: its ``suspects`` and
    ``lowest``), with ``min_norm``. Then building the orientation on it can refuse nothing, and a
    PoseSpline may build it later (``PoseSpline.from_solve``).
    """
    return not len(solved.suspects) and not solved.lowest < min_norm


def _segment_norm_bounds(spline, min_norm, solved=None):
    """
    Certified lower bounds of |z(t)| and coefficient scales S of the segments, shapes (m,).

    The squared norm of a segment whose coefficients sum to S is computed to within about
    ``NORM_RESOLUTION * S**2``; the bound subtracts that, so the guard's verdict is the same on any
    IEEE machine: a segment whose norm is lost in rounding (a big step between knots 1 ns
    apart) is refused, not accepted or refused by its last bits. ``solved``: the bounds found
    with the spline's solve (``kernels.pose_spline``), else found here. A segment whose Bernstein
    lower bound clears ``min_norm`` with that margin keeps that bound; the others are solved
    for their exact minimum.
    """
    if solved is None:
        bounds, scale, suspect = norm_bounds(spline.times, spline._base, spline._first, min_norm,
                                             NORM_RESOLUTION)
    else:                       # found with the solve (kernels.pose_spline)
        bounds, scale, suspect = solved.bounds, solved.scale, solved.suspects
    if len(suspect):
        exact = _segment_min_norms(spline, suspect) ** 2 - NORM_RESOLUTION * scale[suspect] ** 2
        bounds[suspect] = np.sqrt(np.maximum(exact, 0.0))
    return bounds, scale


def _segment_min_norms(spline, segments):
    """
    Exact minimum of |z(t)| on each listed segment: at an end or a root of d|z|^2/dtau.

    The roots of all the quintic derivatives come from one batched eigenvalue call on their
    companion matrices (what ``np.polynomial`` does one segment at a time); a derivative of
    lower degree (a zero leading coefficient) takes the one-at-a-time path.
    """
    if len(segments) == 0:
        return np.empty(0)
    squared = _segment_polynomials(spline, segments)            # (m, 7), degree 0..6
    m = len(squared)
    derivative = squared[:, 1:] * np.arange(1.0, 7.0)            # (m, 6), degree 0..5
    candidates = np.zeros((m, 7))                                # tau = 0, 1 and 5 roots
    candidates[:, 1] = 1.0
    regular = derivative[:, 5] != 0
    if np.any(regular):
        monic = derivative[regular, :5] / derivative[regular, 5:]
        companion = np.zeros((len(monic), 5, 5))
        companion[:, np.arange(1, 5), np.arange(4)] = 1.0
        companion[:, :, 4] = -monic
        roots = np.linalg.eigvals(companion)
        inside = (np.abs(roots.imag) < 1e-9) & (roots.real > 0) & (roots.real < 1)
        candidates[regular, 2:] = np.where(inside, roots.real, 0.0)
    for i in np.flatnonzero(~regular):
        roots = np.polynomial.Polynomial(derivative[i]).roots()
        real = roots.real[(np.abs(roots.imag) < 1e-9) & (roots.real > 0) & (roots.real < 1)]
        candidates[i, 2:2 + len(real)] = real
    values = np.zeros_like(candidates)
    for k in range(6, -1, -1):                                   # Horner over all candidates
        values = values * candidates + squared[:, k:k + 1]
    return np.sqrt(np.maximum(values.min(axis=1), 0.0))


class PiecewiseSlerp:
    """
    Spherical linear interpolation (eq. 12) between consecutive timed waypoints.

    On [t_k, t_k+1]: xi(t) = exp(u log(xi_k+1 xi_k^*)) xi_k with u = (t - t_k) / h_k, so omega is
    constant on each segment (the rotation vector of xi_k+1 xi_k^* over h_k) and jumps at the
    waypoints; alpha is zero inside the segments. The paper's reference method.

    Parameters
    ----------
    times : array_like, shape (n,)
        Strictly increasing knot times, seconds, n >= 2; ``evaluate`` takes t on this clock.
    quats_wxyz : array_like, shape (n, 4)
        Unit quaternions at the knots.
    shortest_path : bool
        Flip waypoint signs so that consecutive dot products are >= 0.

    """

    def __init__(self, times: ArrayLike, quats_wxyz: ArrayLike, shortest_path: bool = True
                 ) -> None:
        times = np.array(times, dtype=float)
        quats = _unit_quaternions(quats_wxyz)
        if times.shape != (len(quats),) or len(quats) < 2 or not np.all(np.diff(times) > 0):
            raise PlanningError(f'slerp: need n >= 2 increasing times and (n, 4) quaternions, '
                                f'got times {clip(str(times.tolist()))} and quaternions '
                                f'{quats.shape}')
        if shortest_path:
            quats = align_signs(quats)
        self.times = times
        self.start_time = float(times[0])
        self._knots = times - times[0]
        self.duration = float(self._knots[-1])
        self.quats = quats
        relative = quat.multiply(quats[1:], quat.conjugate(quats[:-1]))
        self._half_rotvecs = quat.log(relative)                      # (n-1, 3)
        self._omegas = 2.0 * self._half_rotvecs / np.diff(self._knots)[:, None]

    def evaluate(self, t: ArrayLike) -> Kinematics:
        """
        Orientation, omega and alpha at times t (s, on the clock of ``times``).

        Shapes (n, 4), (n, 3), (n, 3); outside the knot range the end orientation is held with
        zero omega and alpha.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float)) - self.start_time
        knots = self._knots
        clamped = np.clip(t, 0.0, self.duration)
        k = np.clip(np.searchsorted(knots, clamped, side='right') - 1, 0, len(knots) - 2)
        u = (clamped - knots[k]) / (knots[k + 1] - knots[k])
        q = quat.multiply(quat.exp(u[:, None] * self._half_rotvecs[k]), self.quats[k])
        return _hold_outside(t, self.duration, q, self._omegas[k].copy(), np.zeros((len(t), 3)))
