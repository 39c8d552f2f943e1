"""
The planning core's inner loops, compiled where the C extension is built, numpy where not.

``_kernels.c`` (built by setup.py with setuptools, optional) does in one call each what numpy
does in tens of small calls: a planning is hundreds of them, and their fixed cost, not the
arithmetic, is most of its time. Each function here takes the compiled loop when ``COMPILED``
is the extension module and its numpy twin otherwise; the two give the same numbers
(test/test_kernels.py: bit for bit, but for the norm bounds, which agree to rounding). The
direct path's two (``pose_array_header``, ``pose_plan``) are compiled only: without them the
node plans the general way, the same plan (test/test_direct.py).
"""

from dataclasses import dataclass
import math
from typing import Callable, NamedTuple, Protocol
import warnings

import numpy as np
from scipy.linalg.lapack import dgtsv

from ..errors import PlanningError
from . import quaternion as quat

#: The interface of _kernels.c this module calls (its KERNELS_VERSION).
VERSION = 11

try:
    from . import _kernels as COMPILED
except ImportError:             # not built (a source checkout): the numpy twins
    COMPILED = None
if COMPILED is not None and getattr(COMPILED, 'VERSION', None) != VERSION:
    # Left from an earlier build (setup.py's extension is optional: a failed build keeps it):
    # its functions are not these, so the numpy twins plan.
    warnings.warn(f'{COMPILED.__file__}: an earlier build of the planning kernels (interface '
                  f'{getattr(COMPILED, "VERSION", 1)}, not {VERSION}): planning with numpy; '
                  'rebuild the package (pip install, colcon build or make venv)', RuntimeWarning)
    COMPILED = None

#: Slack of the test of a candidate corner against a stage's ellipses (relative, retime).
CORNER_SLACK = 1e-9
#: Quadratic-form coefficients at or below this are taken as zero (a degenerate ellipse).
TINY = 1e-200
#: Row layout of ``pose_rows``: p (3), q wxyz (4), v (3), omega (3), a (3), alpha (3).
POSE_ROW = 19
P, Q, V, OMEGA, A, ALPHA = (slice(0, 3), slice(3, 7), slice(7, 10), slice(10, 13),
                            slice(13, 16), slice(16, 19))


@dataclass(frozen=True, slots=True)
class WaypointCheck:
    """check_waypoints' verdict: all good; the quaternion norms (n,); quats / norms (n, 4)."""

    ok: bool
    norms: np.ndarray
    unit: np.ndarray


_POSE_WXYZ = np.array([6, 3, 4, 5])     # a pose's x y z qx qy qz qw -> its wxyz columns
NO_INDICES = np.empty(0, dtype=int)     # pose_spline's suspects when there are none (shared)
NO_INDICES.flags.writeable = False


def check_waypoints(times: np.ndarray, quats: np.ndarray, positions: np.ndarray | None,
                    bounds: tuple) -> WaypointCheck:
    """
    Check a request in one pass -> WaypointCheck.

    ``times`` (n,), ``quats`` (n, 4), ``positions`` (n, 3) or None, float; ``bounds``: largest
    |t| s, smallest step s, largest norm deviation from 1, largest |coordinate| m. All good: every
    value within them (NaN is not); the norms are np.linalg.norm's.
    """
    max_time, min_step, silent, max_coordinate = bounds
    norms, unit = np.empty(len(times)), np.empty((len(times), 4))
    if COMPILED is not None:
        ok = COMPILED.check_waypoints(
            np.ascontiguousarray(times), np.ascontiguousarray(quats),
            None if positions is None else np.ascontiguousarray(positions), max_time, min_step,
            silent, max_coordinate, norms, unit)
        return WaypointCheck(ok, norms, unit)
    norms[:] = np.linalg.norm(quats, axis=1)
    with np.errstate(divide='ignore', invalid='ignore'):      # a bad norm is refused after
        np.divide(quats, norms[:, None], out=unit)
    return WaypointCheck(bool((np.abs(times) <= max_time).all()
                              and (times[1:] - times[:-1] >= min_step).all()
                              and (np.abs(norms - 1.0) <= silent).all()
                              and (positions is None
                                   or (np.abs(positions) <= max_coordinate).all())),
                         norms, unit)


def split_poses(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses (n, 7) or (7 n,) x y z qx qy qz qw -> positions (n, 3), quaternions (n, 4) wxyz."""
    rows = rows.reshape(-1, 7)
    if COMPILED is not None and rows.dtype.isnative:
        positions, quats = np.empty((len(rows), 3)), np.empty((len(rows), 4))
        COMPILED.split_poses(np.ascontiguousarray(rows, dtype=float), positions, quats)
        return positions, quats
    return rows[:, :3].astype(float), rows[:, _POSE_WXYZ].astype(float)


def first_duplicate(positions: np.ndarray, quats: np.ndarray,
                    times: np.ndarray | None = None) -> int | None:
    """Index k >= 1 of the first waypoint equal to waypoint k - 1 (and at its time), or None."""
    if COMPILED is not None:
        return COMPILED.first_duplicate(
            np.ascontiguousarray(positions, dtype=float), np.ascontiguousarray(quats, dtype=float),
            None if times is None else np.ascontiguousarray(times, dtype=float)) or None
    same = (np.all(positions[1:] == positions[:-1], axis=1) &
            np.all(quats[1:] == quats[:-1], axis=1))
    if times is not None:
        same &= times[1:] == times[:-1]
    return int(np.argmax(same)) + 1 if np.any(same) else None


def last_difference(a: np.ndarray, b: np.ndarray) -> int:
    """
    Return the last index k of the last axis where a[..., k] and b[..., k] differ, -1 if none.

    ``a``, ``b`` float arrays of one shape (NaN differs from everything).
    """
    if COMPILED is not None:
        return COMPILED.last_difference(np.ascontiguousarray(a, dtype=float),
                                        np.ascontiguousarray(b, dtype=float), a.shape[-1])
    differ = np.flatnonzero(np.any(a != b, axis=tuple(range(a.ndim - 1))))
    return int(differ[-1]) if len(differ) else -1


def spline_columns(times: np.ndarray, y: np.ndarray, start_slope: np.ndarray,
                   end_slope: np.ndarray) -> np.ndarray:
    """
    Coefficients (4, d, n - 1) of the clamped cubic spline through (times, y).

    ``times`` (n,) increasing, s; ``y`` (d, n) C-contiguous; ``start_slope``, ``end_slope``
    (d,). Row i of the result is the coefficient of (t - t_k)^i on segment k.
    """
    d, n = y.shape
    if COMPILED is not None:
        columns = np.empty((4, d, n - 1))
        info = COMPILED.spline(np.ascontiguousarray(times), y, np.ascontiguousarray(start_slope),
                               np.ascontiguousarray(end_slope), columns)
        if info != 0:
            raise PlanningError(f'spline: the knot-slope system is singular (LAPACK {info})')
        return columns
    h = times[1:] - times[:-1]
    delta = y[:, 1:] - y[:, :-1]
    delta /= h
    m = _knot_slope_rows(h, delta, start_slope, end_slope)
    columns = np.empty((4, d, len(h)))
    columns[0] = y[:, :-1]
    columns[1] = m[:, :-1]
    columns[2] = (3.0 * delta - 2.0 * m[:, :-1] - m[:, 1:]) / h
    columns[3] = (m[:, :-1] + m[:, 1:] - 2.0 * delta) / (h * h)
    return columns


def _knot_slope_rows(h, delta, start_slope, end_slope):
    """
    Knot slopes, component-major (d, n), with m[:, 0] and m[:, -1] given.

    ``h`` (n - 1,): knot steps h_k = t_{k+1} - t_k; ``delta`` (d, n - 1): secant slopes.
    Interior rows: h_k m_{k-1} + 2 (h_{k-1} + h_k) m_k + h_{k-1} m_{k+1}
    = 3 (h_k delta_{k-1} + h_{k-1} delta_k).
    """
    n = len(h) + 1
    slopes = np.empty((delta.shape[0], n))
    slopes[:, 0], slopes[:, -1] = start_slope, end_slope
    if n > 2:
        rhs = h[1:] * delta[:, :-1]
        rhs += h[:-1] * delta[:, 1:]
        rhs *= 3.0
        rhs[:, 0] -= h[1] * slopes[:, 0]
        rhs[:, -1] -= h[-2] * slopes[:, -1]
        # LAPACK's tridiagonal solver straight, without scipy's solve_banded wrapper around it.
        # Sub-diagonal: coefficient h_k of m_{k-1}; super-diagonal: h_{k-1} of m_{k+1}.
        # rhs.T is Fortran-ordered (n - 2, d).
        diagonal = 2.0 * (h[:-1] + h[1:])
        if n == 3:                      # one unknown (dgtsv refuses empty off-diagonals)
            slopes[:, 1] = rhs[:, 0] / diagonal[0]
            return slopes
        *_, solution, info = dgtsv(h[2:], diagonal, h[:-2], rhs.T, overwrite_b=True)
        if info != 0:
            raise PlanningError(f'spline: the knot-slope system is singular (LAPACK {info})')
        slopes[:, 1:-1] = solution.T
    return slopes


# Power basis -> Bernstein basis of degree 6: b_j = sum_{k <= j} C(j, k) / C(6, k) a_k. The
# Bernstein coefficients bound the polynomial from below on [0, 1]: a cheap, exact-safe test.
_TO_BERNSTEIN = np.array([[math.comb(j, k) / math.comb(6, k) if k <= j else 0.0
                           for k in range(7)] for j in range(7)])
_POWERS = np.arange(4.0)[:, None, None]           # tau^i of coefficient i
#: |z(tau)|^2 = sum over k of tau^k sum over i + j = k of p_i . p_j: row k picks those pairs.
PAIRS_TO_POWERS = np.array([[float(i + j == k) for i in range(4) for j in range(4)]
                            for k in range(7)])
_PAIRS_TO_BERNSTEIN = _TO_BERNSTEIN @ PAIRS_TO_POWERS


def pair_products(times: np.ndarray, columns: np.ndarray,
                  segments: slice | np.ndarray = slice(None)) -> np.ndarray:
    """
    Dot products p_i . p_j per segment, shape (16, m), row 4 i + j.

    p_i (d,) is the coefficient of tau^i of the segment's spline (``columns`` (4, d, n - 1) on
    ``times`` (n,)), tau = (t - t_k) / h_k.
    """
    h = np.diff(times)[segments]
    power = columns[:, :, segments] * h ** _POWERS        # (4, d, m), powers of tau
    return np.einsum('idm,jdm->ijm', power, power).reshape(16, -1)


def norm_bounds(times: np.ndarray, columns: np.ndarray, first: int, min_norm: float,
                resolution: float) -> tuple:
    """
    Lower bounds of |z| per segment of components first..first + 3 -> (bounds, scale, suspects).

    ``columns`` (4, D, n - 1) C-contiguous on ``times`` (n,). ``scale`` (n - 1,): the sum S of
    |p_i| of a segment; ``bounds`` (n - 1,): sqrt(b - resolution S^2) with b the smallest
    Bernstein coefficient of |z(tau)|^2; ``suspects``: the segments whose b - resolution S^2 is
    below min_norm^2, whose bound needs their exact minimum instead.
    """
    if COMPILED is not None:
        m = len(times) - 1
        bounds, scale, suspects = np.empty(m), np.empty(m), np.empty(m)
        count = COMPILED.norm_bounds(times, columns, first, min_norm ** 2, resolution, bounds,
                                     scale, suspects)
        return bounds, scale, suspects[:count].astype(int)
    pairs = pair_products(times, columns[:, first:first + 4])
    scale = np.sqrt(np.maximum(pairs[[0, 5, 10, 15]], 0.0)).sum(axis=0)
    room = np.min(_PAIRS_TO_BERNSTEIN @ pairs, axis=0) - resolution * scale ** 2
    return np.sqrt(np.maximum(room, 0.0)), scale, np.flatnonzero(room < min_norm ** 2)


def align_signs(quats: np.ndarray) -> np.ndarray:
    """Flip signs so that consecutive quaternions (n, 4) have dot products >= 0 (a copy)."""
    if COMPILED is not None:
        quats = np.ascontiguousarray(quats, dtype=float)
        out = np.empty_like(quats)
        COMPILED.align_signs(quats, out)
        return out
    q = np.array(quats, dtype=float)
    flips = np.cumprod(np.where(np.einsum('ij,ij->i', q[1:], q[:-1]) < 0, -1.0, 1.0))
    q[1:] *= flips[:, None]
    return q


@dataclass(frozen=True, slots=True)
class PoseSplineSolve:
    """
    The default plan's spline solved (``pose_spline``): coefficients and norm bounds.

    ``aligned`` (n, 4): the waypoint quaternions as the spline takes them (signs aligned);
    ``columns`` (4, 7, n - 1): p, then raw quaternion z; ``bounds``, ``scale`` (n - 1,) and
    ``suspects`` (segment indexes) of ``norm_bounds`` on components 3 to 6; ``lowest``: the
    least of ``bounds`` (np.fmin.reduce's: NaN skipped).
    """

    aligned: np.ndarray
    columns: np.ndarray
    bounds: np.ndarray
    scale: np.ndarray
    suspects: np.ndarray
    lowest: float


def pose_spline(times: np.ndarray, points: np.ndarray, quats: np.ndarray, shortest: bool,
                start_slope: np.ndarray, end_slope: np.ndarray, min_norm: float,
                resolution: float) -> PoseSplineSolve:
    """
    Solve the 7-component spline of ``points`` (n, 3) m and ``quats`` (n, 4) on ``times`` (n,).

    One call for what align_signs (if ``shortest``), spline_columns and norm_bounds do in turn,
    with the same numbers; ``start_slope``, ``end_slope`` (7,): v, then xi_dot (eq. 10) of the
    quaternions as given (the end's is negated when its quaternion is flipped). Times from 0,
    float arrays, checked (validate_request).
    """
    if COMPILED is not None:
        n = len(times)
        aligned, columns = np.empty((n, 4)), np.empty((4, 7, n - 1))
        bounds, scale, suspects = np.empty(n - 1), np.empty(n - 1), np.empty(n - 1)
        info, count, lowest = COMPILED.pose_spline(
            times, np.ascontiguousarray(points), np.ascontiguousarray(quats), shortest,
            start_slope, end_slope, min_norm ** 2, resolution, aligned, columns, bounds, scale,
            suspects)
        if info != 0:
            raise PlanningError(f'spline: the knot-slope system is singular (LAPACK {info})')
        return PoseSplineSolve(aligned, columns, bounds, scale,
                               suspects[:count].astype(int) if count else NO_INDICES, lowest)
    aligned = align_signs(quats) if shortest else np.array(quats, dtype=float)
    if not np.array_equal(aligned[-1], quats[-1]):      # flipped: xi_dot too
        end_slope = np.concatenate([end_slope[:3], -end_slope[3:]])
    columns = spline_columns(times, np.ascontiguousarray(np.hstack([points, aligned]).T),
                             start_slope, end_slope)
    bounds, scale, suspects = norm_bounds(times, columns, 3, min_norm, resolution)
    return PoseSplineSolve(aligned, columns, bounds, scale, suspects,
                           float(np.fmin.reduce(bounds)))


def pose_rows(times: np.ndarray, columns: np.ndarray, t: np.ndarray) -> np.ndarray:
    """
    Sample a 7-component pose spline (p, then raw quaternion z) at t (m,) -> (m, POSE_ROW).

    ``columns`` (4, 7, n - 1) C-contiguous on ``times`` (n,) from 0; t on that clock. The rows
    are p, q = z / |z|, v, omega, a, alpha (omega = 2 E(z) z' / |z|^2, eq. 11; see
    ``orientation.normalised_kinematics``); outside the knots the end is held at rest.
    """
    t = np.ascontiguousarray(t, dtype=float)
    rows = np.empty((len(t), POSE_ROW))
    if COMPILED is not None:
        COMPILED.pose(times, columns, t, rows)
        return rows
    from .orientation import normalised_kinematics      # orientation imports this module
    t0, tn = times[0], times[-1]
    clamped = np.minimum(np.maximum(t, t0), tn)
    segment = np.searchsorted(times, clamped, side='right') - 1
    np.minimum(segment, len(times) - 2, out=segment)
    a, b, c, d = np.take(columns, segment, axis=2)      # each (7, m)
    dt = clamped - times[segment]
    d3 = 3.0 * d
    value = a + dt * (b + dt * (c + dt * d))
    first = b + dt * (2.0 * c + dt * d3)
    second = 2.0 * c + (2.0 * dt) * d3
    outside = (t < t0) | (t > tn)
    if outside.any():
        first[:, outside] = 0.0
        second[:, outside] = 0.0
    rows[:, P], rows[:, V], rows[:, A] = value[:3].T, first[:3].T, second[:3].T
    normalised_kinematics(value[3:], first[3:], second[3:],
                          out=[rows[:, Q], rows[:, OMEGA], rows[:, ALPHA]])
    return rows


class TimingArrays(Protocol):
    """A timing as its arrays: grid, rate, times (N + 1,) and change (N,) (retime.PathTiming)."""

    grid: np.ndarray
    rate: np.ndarray
    times: np.ndarray
    change: np.ndarray


def timing_at(timing: 'TimingArrays', t: np.ndarray) -> tuple:
    """
    Return (s, sdot, sddot), each (m,), of a timing at times t (m,), s.

    ``timing``: grid, rate, times (N + 1,) and change (N,) of a retime.PathTiming. Before 0 the
    start and after times[N] the end is held with zero sdot and sddot.
    """
    t = np.asarray(t, dtype=float)
    times = timing.times
    inside = (t >= 0.0) & (t <= times[-1])
    clamped = np.minimum(np.maximum(t, 0.0), times[-1])
    i = np.minimum(np.searchsorted(times, clamped, side='right') - 1, len(timing.change) - 1)
    tau = clamped - times[i]
    rate, change = timing.rate[i], timing.change[i]
    s = np.minimum(timing.grid[i] + tau * (rate + 0.5 * change * tau), timing.grid[i + 1])
    s[clamped >= times[-1]] = timing.grid[-1]
    return s, np.where(inside, rate + change * tau, 0.0), np.where(inside, change, 0.0)


def time_at(timing: 'TimingArrays', s: np.ndarray) -> np.ndarray:
    """Return when a timing (as timing_at's) reaches s (m,) on [grid[0], grid[N]], s (m,)."""
    s = np.ascontiguousarray(s, dtype=float)
    if COMPILED is not None:
        out = np.empty(len(s))
        COMPILED.time_at(timing.grid, timing.rate, timing.times, timing.change, s, out)
        return out
    grid = timing.grid
    i = np.clip(np.searchsorted(grid, s, side='right') - 1, 0, len(timing.change) - 1)
    ds = s - grid[i]
    rate = timing.rate[i]
    # ds = rate tau + change tau^2 / 2, solved without cancellation.
    root = np.sqrt(np.maximum(rate * rate + 2.0 * timing.change[i] * ds, 0.0))
    with np.errstate(divide='ignore', invalid='ignore'):
        tau = np.where(ds > 0, 2.0 * ds / (rate + root), 0.0)
    return np.where(s >= grid[-1], timing.times[-1], timing.times[i] + tau)


def timed_rows(times: np.ndarray, columns: np.ndarray, timing: 'TimingArrays',
               t: np.ndarray) -> np.ndarray:
    """
    Sample a pose spline on a timing s(t) at t (m,) -> (m, POSE_ROW), pose_rows' layout.

    ``times``, ``columns`` as pose_rows takes them, its clock the path parameter s of
    ``timing`` (as timing_at's); the derivatives by the chain rule R1 of retime.py.
    """
    t = np.ascontiguousarray(t, dtype=float)
    if COMPILED is not None:
        rows = np.empty((len(t), POSE_ROW))
        COMPILED.timed_pose(times, columns, timing.grid, timing.rate, timing.times,
                            timing.change, t, rows)
        return rows
    s, rate, change = timing_at(timing, t)
    rows = pose_rows(times, columns, s)
    rate, change, squared = rate[:, None], change[:, None], (rate * rate)[:, None]
    rows[:, A] = rows[:, V] * change + rows[:, A] * squared
    rows[:, ALPHA] = rows[:, OMEGA] * change + rows[:, ALPHA] * squared
    rows[:, V] *= rate
    rows[:, OMEGA] *= rate
    return rows


class RowFigures(NamedTuple):
    """Of pose rows split at ``first``: rows[:first] all finite; the largest |omega| after."""

    finite: bool
    peak_omega: float


def row_figures(rows: np.ndarray, first: int) -> RowFigures:
    """
    Check rows[:first] of pose rows (m, POSE_ROW) finite and find max |omega| of rows[first:].

    One pass for what the node checks of a sampled block (knots first, then its ticks): rad/s,
    NaN if an omega is NaN, nan for no rows after ``first``.
    """
    if COMPILED is not None:
        return _figures(*COMPILED.row_figures(rows, first))
    omega = rows[first:, OMEGA]
    return _figures(bool(np.isfinite(rows[:first]).all()),
                    float(np.max(np.sum(omega * omega, axis=1), initial=-np.inf)))


class RowPeaks(NamedTuple):
    """The largest |omega|, |alpha| (rad/s, rad/s^2), |v|, |a| (m/s, m/s^2) of pose rows."""

    angular_velocity: float
    angular_acceleration: float
    linear_velocity: float
    linear_acceleration: float
    at: int                     # the first row of the largest |omega|


def row_peaks(rows: np.ndarray) -> RowPeaks:
    """
    Find the peaks of pose rows (m >= 1, POSE_ROW) in one pass -> RowPeaks.

    Each norm as np.linalg.norm takes it; NaN where one is NaN, and ``at`` the first NaN's row.
    """
    if COMPILED is not None:
        return RowPeaks(*COMPILED.row_peaks(rows))
    speed, spin, linear, linear_rate = (np.linalg.norm(rows[:, part], axis=1)
                                        for part in (OMEGA, ALPHA, V, A))
    return RowPeaks(float(speed.max()), float(spin.max()), float(linear.max()),
                    float(linear_rate.max()), int(np.argmax(speed)))


def _figures(finite: bool, peak_squared: float) -> RowFigures:
    return RowFigures(finite, math.sqrt(peak_squared) if peak_squared >= 0 else math.nan)


def ellipse_count(limits: tuple | np.ndarray) -> int:
    """Return the acceleration ellipses of a stage: 3 for each acceleration limit set."""
    return 3 * ((limits[3] > 0) + (limits[4] > 0))


def tick_stamps(first_ns: int, period_ns: int, count: int) -> np.ndarray:
    """Return first_ns + k period_ns for k < ``count``, (count,) int64 ns."""
    return np.arange(first_ns, first_ns + count * period_ns, period_ns, dtype=np.int64)


def pose_block(times: np.ndarray, columns: np.ndarray, knots: bool, first_ns: int,
               period_ns: int, count: int) -> tuple[np.ndarray, RowFigures]:
    """
    Sample ``count`` ticks of a pose spline, after its knots if ``knots`` -> (rows, RowFigures).

    ``times`` (n,) from 0 and ``columns`` as pose_rows takes them; tick k at (first_ns + k
    period_ns) / 1e9 s on that clock (int ns). Rows ((n if knots else 0) + count, POSE_ROW) as
    pose_rows samples them; the figures of row_figures split after the knots. One call for
    what a block of the node takes (ros/plan.py).
    """
    at_knots = len(times) if knots else 0
    if COMPILED is not None:
        rows = np.empty((at_knots + count, POSE_ROW))
        return rows, _figures(*COMPILED.pose_block(times, columns, knots, first_ns, period_ns,
                                                   rows))
    rows = pose_rows(times, columns, np.concatenate([times[:at_knots],
                                                     tick_times(first_ns, period_ns, count)]))
    return rows, row_figures(rows, at_knots)


class PosePlan(NamedTuple):
    """
    A PoseArray's default plan as ``pose_plan`` solved it: N knots, m ticks after them.

    ``position`` (3 floats, m) and ``orientation`` (4 floats, unit wxyz): waypoint 0 as sent;
    ``state``: the start state's p (3,), v (3,), q (4,), omega (3,), copied from the state row
    (None without one); ``duration``: the last knot's time, s; ``buffers``: what it filled
    (PlanBuffers: the spline's start, then end, ``slopes`` [v, xi_dot]; the knots' ``times``
    from 0 and ``points``; the ``rows`` at the knots, then at the ticks), and ``figures`` of
    those rows (split after the knots). ``suspects`` and ``lowest``: the norm guard's, as
    ``pose_spline`` gives them; ``solve``: the spline, made when asked for (a plan handed over
    before its trajectory is built needs none). A NamedTuple, like the plan's other objects
    made before the hand-over (``direct.DirectPlan``): a frozen dataclass's fields cost more.
    """

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    state: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None
    duration: float
    buffers: 'PlanBuffers'
    suspects: np.ndarray
    lowest: float
    figures: RowFigures

    @property
    def solve(self) -> PoseSplineSolve:
        """Return the spline as ``pose_spline`` gives it."""
        b = self.buffers
        return PoseSplineSolve(b.aligned, b.columns, b.bounds, b.scale, self.suspects,
                               self.lowest)


class PoseArrayHeader(NamedTuple):
    """
    A PoseArray's CDR bytes up to its poses.

    Header stamp, ns; where its frame_id's UTF-8 bytes are (start, length; not decoded); the
    pose count; the byte offset where the poses start.
    """

    stamp_ns: int
    frame_start: int
    frame_length: int
    count: int
    offset: int


def pose_array_header(data: bytes) -> PoseArrayHeader | None:
    """
    Read a geometry_msgs/PoseArray's header from its CDR bytes, as ``ros/messages.py`` does.

    None unless compiled, for bytes other than plain little-endian CDR on a little-endian
    machine, and bytes that end before the pose count; the poses may be cut short. Nothing is
    decoded or copied: it sizes an input before it is read (``messages.input_extent``).
    """
    header = None if COMPILED is None else COMPILED.pose_array_header(data)
    return None if header is None else PoseArrayHeader(*header)


@dataclass(frozen=True, slots=True)
class PlanBuffers:
    """
    The arrays that one ``pose_plan`` call of ``knots`` knots and ``ticks`` ticks fills.

    Allocated ahead of an input (``allocate``), so that its replan allocates none; used once, as
    the plan made keeps them. All are views of ``block``, the one buffer the kernel takes, in
    this order: ``slopes`` (14,), ``times`` (knots,), ``points`` (knots, 3), ``aligned``
    (knots, 4), ``columns`` (4, 7, knots - 1), ``bounds`` and ``scale`` (knots - 1,),
    ``start`` (13,) the start state's p, v, q, omega (``state``: its four views, a
    StartState's arrays), ``rows`` (knots + ticks, POSE_ROW).
    """

    knots: int
    ticks: int
    block: np.ndarray
    slopes: np.ndarray
    times: np.ndarray
    points: np.ndarray
    aligned: np.ndarray
    columns: np.ndarray
    bounds: np.ndarray
    scale: np.ndarray
    start: np.ndarray
    state: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    rows: np.ndarray

    @classmethod
    def allocate(cls, knots: int, ticks: int) -> 'PlanBuffers':
        """Allocate the arrays of a plan of ``knots`` knots (>= 2) and ``ticks`` ticks."""
        shapes = ((14,), (knots,), (knots, 3), (knots, 4), (4, 7, knots - 1), (knots - 1,),
                  (knots - 1,), (13,), (knots + ticks, POSE_ROW))
        block = np.empty(sum(math.prod(shape) for shape in shapes))
        parts, at = [], 0
        for shape in shapes:
            size = math.prod(shape)
            parts.append(block[at:at + size].reshape(shape))
            at += size
        slopes, times, points, aligned, columns, bounds, scale, start, rows = parts
        return cls(knots, ticks, block, slopes, times, points, aligned, columns, bounds, scale,
                   start, (start[:3], start[3:6], start[6:10], start[10:]), rows)


def pose_plan(data: bytes, header: PoseArrayHeader, step: float, lead: float | None,
              state: np.ndarray | None, bounds: tuple, shortest: bool, min_norm: float,
              resolution: float, first_ns: int, period_ns: int, count: int,
              buffers: PlanBuffers | None = None) -> PosePlan | None:
    """
    Plan a PoseArray's default plan and its first block in one compiled call -> PosePlan.

    ``data``: its CDR bytes, of ``header`` (pose_array_header; n >= 2 poses x y z qx qy qz
    qw, all there); waypoint k at t = k ``step`` s. ``state``: a sample row (POSE_ROW,) of the
    plan served, whose pose replaces waypoint 0 (``lead`` None) or comes before it at t = 0,
    the waypoints ``lead`` s later; its v and omega are the start slopes (none: at rest).
    ``bounds`` as check_waypoints takes them; ``shortest``, ``min_norm``, ``resolution`` as
    pose_spline; ``count`` ticks from first_ns, ``period_ns`` apart, sampled after the knots as
    pose_block does, into ``buffers`` where they have these sizes (else new arrays). None for
    anything that the general path (``replan.plan_input``, then ``Plan.first_block``) must plan
    or refuse itself: a check that fails, a repeated waypoint, a start state that is not
    finite, a singular solve, a plan not finite at its knots (the norm guard's suspects are
    the caller's, as pose_spline's are), and where the extension is not built: compiled only,
    its twin is that general path, which plans the same bit for bit (test/test_direct.py).
    """
    if COMPILED is None:
        return None
    knots = header.count + (lead is not None)
    if buffers is None or buffers.knots != knots or buffers.ticks != count:
        buffers = PlanBuffers.allocate(knots, count)
    b = buffers
    status, lowest, peak, duration, suspects, position, orientation = COMPILED.pose_plan(
        data, header.offset, header.count, step, math.nan if lead is None else lead, state,
        *bounds, shortest, min_norm ** 2, resolution, first_ns, period_ns, count, b.block)
    if status != 0:
        return None
    return PosePlan(position, orientation, None if state is None else b.state, duration, b,
                    np.array(suspects, dtype=int) if suspects else NO_INDICES, lowest,
                    _figures(True, peak))


def tick_times(first_ns: int, period_ns: int, count: int) -> np.ndarray:
    """Return (first_ns + k period_ns) / 1e9 for k < ``count``, (count,) s (int64 divided)."""
    return tick_stamps(first_ns, period_ns, count) / 1e9


@dataclass(slots=True)
class Stages:
    """
    The grid stages of an optimal timing (retime.py), N of them, with E ellipses.

    ``xcap``, ``ycap`` (N,): the largest x at the start and at the end of every stage (R2,
    lowered for the samples inside, and the strips of R4); ``ellipses`` (E, 4, N): (xx, xy, yy,
    det) of R4 (angular at fractions 0, 0.5, 1 of the stage, then linear, for each acceleration
    limit given); ``binding`` (E, N): 1.0 where the ellipse cuts the stage's box [0, xcap] x
    [0, ycap], else 0.0.
    """

    xcap: np.ndarray
    ycap: np.ndarray
    ellipses: np.ndarray
    binding: np.ndarray


def stage_set_up(samples: tuple, step: np.ndarray, per: int, inside: tuple,
                 limits: tuple) -> Stages:
    """
    Set up the stages of an optimal timing from the path's samples (retime.py, R2 to R4).

    ``samples``: (v_s, a_s, omega_s, alpha_s), each (M, 3) float64 (any strides), at the grid's
    N + 1 points, then just left of every interior breakpoint (every ``per``-th grid point),
    then at the fractions ``inside`` (0.5 among them) of every stage, fraction-major: M = N + 1
    + N / per - 1 + len(inside) N. ``step`` (N,) the stage lengths; ``limits``: the kept W, V
    (rad/s, m/s), the largest rate r, the kept A, L (rad/s^2, m/s^2), 0: no limit.
    """
    n = len(step)
    count = ellipse_count(limits)
    if COMPILED is not None:
        stages = Stages(np.empty(n), np.empty(n), np.empty((count, 4, n)),
                        np.empty((count, n)))
        COMPILED.stage_set_up(*samples, step, np.array(inside), per, inside.index(0.5),
                              np.array(limits, dtype=float), TINY, stages.xcap, stages.ycap,
                              stages.ellipses, stages.binding)
        return stages
    by_fraction = _by_fraction(samples, n, per, inside)
    xcap, ycap = _velocity_caps(by_fraction, inside, *limits[:3])
    ellipses = [_ellipse(*by_fraction[fraction][k:k + 2], step, bound, fraction)
                for bound, k in ((limits[3], 2), (limits[4], 0)) if bound > 0
                for fraction in (0.0, 0.5, 1.0)]
    for xx, _, yy, _ in ellipses:      # strips |c x| <= 1 (a = 0) and |a y| <= 1 (c = 0)
        with np.errstate(divide='ignore'):
            np.minimum(xcap, np.where(yy <= TINY, 1.0 / np.sqrt(xx), np.inf), out=xcap)
            np.minimum(ycap, np.where(xx <= TINY, 1.0 / np.sqrt(yy), np.inf), out=ycap)
    binding = [_binding(ellipse, xcap, ycap) for ellipse in ellipses]
    return Stages(xcap, ycap, np.array(ellipses, dtype=float).reshape(count, 4, n),
                  np.array(binding, dtype=float).reshape(count, n))


def _by_fraction(samples, n, per, inside):
    """
    Return stage_set_up's samples as a dict fraction -> (v_s, a_s, omega_s, alpha_s), (N, 3).

    Fraction 0 is the sample at s_i, fraction 1 the one at s_i+1, from its left at a breakpoint.
    """
    inner = np.arange(per, n, per)              # the grid indexes of the interior breakpoints
    out = {0.0: tuple(v[:n] for v in samples)}
    ends = tuple(v[1:n + 1].copy() for v in samples)
    for end, v in zip(ends, samples):
        end[inner - 1] = v[n + 1:n + 1 + len(inner)]
    out[1.0] = ends
    first = n + 1 + len(inner)
    for k, fraction in enumerate(inside):
        out[fraction] = tuple(v[first + k * n:first + (k + 1) * n] for v in samples)
    return out


def _dot(u, w):
    """
    Row-wise dot products (N,) of (N, 3) arrays, summed as the C kernel sums them.

    (u0 w0 + u2 w2) + u1 w1: the order numpy's einsum took, which the plans before the kernel
    were made with, so they stay the same bit for bit.
    """
    return (u[:, 0] * w[:, 0] + u[:, 2] * w[:, 2]) + u[:, 1] * w[:, 1]


def _velocity_caps(samples, inside, angular, linear, max_rate):
    """
    Largest x at the start and at the end of every stage by R2: (xcap (N,), ycap (N,)).

    x is linear over a stage while the caps W^2 / |omega_s|^2 need not be: both ends are
    lowered by the factor that keeps the chord of the two caps below the caps at the fractions
    ``inside`` of the stage, so the samples there meet R2 whatever x does at the ends.
    """
    caps = {}
    for fraction, values in samples.items():
        cap = np.full(len(values[0]), max_rate * max_rate)
        for bound, vectors in ((angular, values[2]), (linear, values[0])):
            if bound > 0:
                with np.errstate(divide='ignore'):
                    np.minimum(cap, bound * bound / _dot(vectors, vectors), out=cap)
        caps[fraction] = cap
    start, end = caps[0.0], caps[1.0]
    with np.errstate(invalid='ignore'):
        factor = np.minimum(1.0, np.fmin.reduce([caps[f] / ((1.0 - f) * start + f * end)
                                                 for f in inside]))
    factor = np.where(np.isfinite(start) & np.isfinite(end), factor, 1.0)
    node = np.minimum(np.append(factor, 1.0), np.insert(factor, 0, 1.0))  # both stages of a node
    xcap, ycap = start * node[:-1], end * node[1:]
    node_cap = np.minimum(np.append(xcap, np.inf), np.insert(ycap, 0, np.inf))
    return node_cap[:-1].copy(), node_cap[1:].copy()


def _ellipse(first, second, step, bound, fraction):
    """
    Return the ellipse R4 of one cone at ``fraction`` (lambda) of every stage, (N,) each.

    ``first`` and ``second`` (N, 3) are the path's derivatives (omega_s, alpha_s or v_s, a_s)
    there. With x(lambda) = (1 - lambda) x + lambda y and u = (y - x) / (2 d), the cone is
    |a y + c x| <= 1 with a = (w / (2 d) + lambda alpha) / A, c = (-w / (2 d) + (1 - lambda)
    alpha) / A and a x c = (w x alpha) / (2 d A^2); xx = |c|^2, xy = a.c, yy = |a|^2,
    det = |a x c|^2. Computed, as the C kernel does, from u = first / (2 d A) and w = second / A
    (other names than above): a = u + lambda w, c = (1 - lambda) w - u, a x c = u x w.
    """
    scale = 1.0 / bound
    u = first * (0.5 / step[:, None]) * scale
    w = second * scale
    a = u + fraction * w
    c = (1.0 - fraction) * w - u
    cross = quat.cross(u, w)
    return _dot(c, c), _dot(a, c), _dot(a, a), _dot(cross, cross)


def _binding(ellipse, xcap, ycap):
    """Tell per stage (N,) whether the ellipse cuts the box [0, xcap] x [0, ycap]."""
    xx, xy, yy, _ = ellipse
    with np.errstate(invalid='ignore'):             # 0 * inf of a degenerate cone: not binding
        return ((xx * xcap * xcap > 1.0) | (yy * ycap * ycap > 1.0)
                | (xx * xcap * xcap + 2.0 * xy * xcap * ycap + yy * ycap * ycap > 1.0))


def backward(top_x: np.ndarray, top_y: np.ndarray, stages: Stages, end: float) -> np.ndarray:
    """
    Compute the controllable set's upper ends beta (N + 1,), from beta_N = ``end``.

    beta_i = x_top_i when beta_i+1 reaches the stage's top (``top_x``, ``top_y`` (N,)), else
    min(xcap_i, x_hi(beta_i+1)) over the stage's binding ellipses.
    """
    n = len(stages.xcap)
    if COMPILED is not None:
        beta = np.empty(n + 1)
        COMPILED.backward(top_x, top_y, stages.xcap, stages.ellipses, stages.binding, float(end),
                          TINY, beta)
        return beta
    row, offsets = _rows(stages, exchange=False)
    beta = [0.0] * (n + 1)
    beta[n] = b = end
    tops_x, tops_y, caps = top_x.tolist(), top_y.tolist(), stages.xcap.tolist()
    for i in range(n - 1, -1, -1):
        if b >= tops_y[i]:
            b = tops_x[i]
        else:
            b = _smallest_bound(row, offsets[i], offsets[i + 1], b, caps[i])
        beta[i] = b
    return np.array(beta)


@dataclass(frozen=True, slots=True)
class Profile:
    """
    A profile of sdot over the grid as a timing (retime.PathTiming's numbers).

    ``rate`` (N + 1,) sdot at the grid points, ``times`` (N + 1,) when each is reached, s (2 d /
    (sdot_i + sdot_i+1) a stage of length d), ``change`` (N,) sddot on each stage, 1/s;
    ``stop`` the first stage with no speed at either end, -1 if none (its numbers are not).
    """

    rate: np.ndarray
    times: np.ndarray
    change: np.ndarray
    stop: int


def profile(grid: np.ndarray, rate: np.ndarray) -> Profile:
    """Return the Profile of sdot ``rate`` (N + 1,) at ``grid`` (N + 1,) (forward's numbers)."""
    step = np.diff(grid)
    total = rate[:-1] + rate[1:]
    moving = total > 0
    stop = -1 if np.all(moving) else int(np.argmax(~moving))
    with np.errstate(divide='ignore', invalid='ignore'):
        dt = 2.0 * step / total
        change = (rate[1:] - rate[:-1]) / dt
    return Profile(rate, np.concatenate([[0.0], np.cumsum(dt)]), change, stop)


def forward(start: float, beta: np.ndarray, stages: Stages, grid: np.ndarray) -> Profile:
    """
    Compute the fastest profile x from x_0 = ``start``, largest y below beta (N + 1,).

    Returned as the Profile of sdot = sqrt(x) on ``grid`` (N + 1,).
    """
    n = len(stages.ycap)
    if COMPILED is not None:
        out = Profile(np.empty(n + 1), np.empty(n + 1), np.empty(n), -1)
        stop = COMPILED.forward(float(start), beta, stages.ycap, stages.ellipses, stages.binding,
                                TINY, grid, out.rate, out.times, out.change)
        return Profile(out.rate, out.times, out.change, stop)
    row, offsets = _rows(stages, exchange=True)
    x = [0.0] * (n + 1)
    x[0] = value = start
    caps, limits = stages.ycap.tolist(), beta.tolist()
    for i in range(n):
        reach = _smallest_bound(row, offsets[i], offsets[i + 1], value,
                                min(limits[i + 1], caps[i]))
        x[i + 1] = value = reach if reach > 0.0 else 0.0
    with np.errstate(invalid='ignore'):
        return profile(grid, np.sqrt(np.array(x)))


def _rows(stages, exchange):
    """
    List the bounds of every stage's binding ellipses as (flat, offsets) lists.

    Stage i's bounds are flat[offsets[i]:offsets[i + 1]] = [p, q, r, p, q, r, ...]: x_hi(y) =
    p y + sqrt(q - r y^2) of R5, or (``exchange``) y_hi(x) with a and c exchanged; an ellipse
    flat in the bounded direction (xx or yy zero) bounds nothing there.
    """
    count, n = stages.binding.shape
    if not count:
        return [], [0] * (n + 1)
    table = np.empty((n, count, 3))
    keep = np.empty((n, count), dtype=bool)
    for k, ((xx, xy, yy, det), cuts) in enumerate(zip(stages.ellipses, stages.binding)):
        scale = yy if exchange else xx
        keep[:, k] = (cuts != 0) & (scale > TINY)
        safe = np.where(keep[:, k], scale, 1.0)
        table[:, k, 0] = -xy / safe
        table[:, k, 1] = 1.0 / safe
        table[:, k, 2] = det / (safe * safe)
    offsets = np.zeros(n + 1, dtype=int)
    np.cumsum(3 * keep.sum(axis=1), out=offsets[1:])
    return table[keep].ravel().tolist(), offsets.tolist()


def stage_tops(stages: Stages) -> tuple:
    """
    Find the point of largest x of each stage's feasible set, (x (N,), y (N,)).

    The set is the binding ellipses' intersection with the box [0, xcap] x [0, ycap] (an
    ellipse that does not bind holds the whole box): its largest x lies at a box corner, the top
    of a binding ellipse, where one meets a side of the box or where two meet; every such
    candidate is tested against all ellipses and the first best kept. Where none binds, the
    box's corner (xcap, 0).
    """
    n = len(stages.xcap)
    top_x, top_y = stages.xcap.copy(), np.zeros(n)
    if COMPILED is not None:
        COMPILED.stage_tops(stages.ellipses, stages.binding, stages.xcap, stages.ycap, top_x,
                            top_y, CORNER_SLACK)
        return top_x, top_y
    binds = stages.binding != 0
    cut = np.flatnonzero(np.any(binds, axis=0))
    if not len(cut):
        return top_x, top_y
    ellipses, binds = stages.ellipses[:, :, cut], binds[:, cut]
    xcap, ycap = stages.xcap[cut], stages.ycap[cut]
    count = 2 + 5 * len(ellipses) + len(ellipses) * (len(ellipses) - 1)
    x, y = np.zeros((count, len(cut))), np.zeros((count, len(cut)))
    usable = np.ones((count, len(cut)), dtype=bool)       # a candidate of binding ellipses
    x[:2], y[1] = xcap, ycap
    row = 2
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        for (xx, xy, yy, det), binding in zip(ellipses, binds):
            x[row], y[row] = np.sqrt(yy / det), -xy / np.sqrt(yy * det)
            x[row + 1] = 1.0 / np.sqrt(xx)
            x[row + 2], y[row + 2] = _root(xx, xy, det, ycap, 1.0), ycap
            x[row + 3:row + 5] = xcap
            y[row + 3], y[row + 4] = _root(yy, xy, det, xcap, 1.0), _root(yy, xy, det, xcap, -1.0)
            usable[row:row + 5] = binding
            row += 5
        for k, (xx, xy, yy, _) in enumerate(ellipses):
            for other, binding in zip(ellipses[k + 1:], binds[k + 1:]):
                # Both boundaries: (M_k - M_l) is zero along y = t x (a quadratic in t).
                dxx, dxy, dyy = xx - other[0], xy - other[1], yy - other[2]
                q = -(dxy + np.copysign(np.sqrt(dxy * dxy - dxx * dyy), dxy))
                for t in (q / dyy, dxx / q):
                    x[row] = 1.0 / np.sqrt(xx + 2.0 * xy * t + yy * t * t)
                    y[row] = t * x[row]
                    usable[row] = binds[k] & binding
                    row += 1
        ok = usable & np.isfinite(x) & np.isfinite(y) & (x <= xcap * (1 + CORNER_SLACK))
        ok &= (y >= -CORNER_SLACK * ycap) & (y <= ycap * (1 + CORNER_SLACK))
        for xx, xy, yy, _ in ellipses:
            ok &= xx * x * x + 2.0 * xy * x * y + yy * y * y <= 1.0 + CORNER_SLACK
    ok[2:, ok[0] | ok[1]] = False       # a corner at x = xcap: the others pass only in the slack
    x[~ok] = -1.0                       # (0, 0) is always feasible
    best = np.argmax(x, axis=0)
    columns = np.arange(len(cut))
    top_x[cut] = np.clip(x[best, columns], 0.0, xcap)
    top_y[cut] = np.clip(y[best, columns], 0.0, ycap)
    return top_x, top_y


@dataclass(frozen=True, slots=True)
class Staged:
    """
    An optimal timing's stages set up, their tops and the backward pass over them.

    ``stages`` (N of them); ``top_x``, ``top_y`` (N,) of stage_tops; ``beta`` (N + 1,) of
    backward from beta_N = ycap[N - 1].
    """

    stages: Stages
    top_x: np.ndarray
    top_y: np.ndarray
    beta: np.ndarray


def sample_times(grid: np.ndarray, step: np.ndarray, per: int, inside: tuple) -> np.ndarray:
    """
    Return where stage_set_up takes the path's samples on ``grid`` (N + 1,) of ``step`` (N,).

    The grid, then just left of every interior breakpoint (every ``per``-th grid point, the
    one-sided end of the stage before it), then the fractions ``inside`` of every stage
    (fraction-major).
    """
    within = grid[:-1] + np.multiply.outer(inside, step)
    return np.concatenate([grid, np.nextafter(grid[per:-1:per], -np.inf), within.ravel()])


def staged(derivatives: Callable[[np.ndarray], tuple], grid: np.ndarray, per: int,
           inside: tuple, limits: tuple, previous: Staged | None = None) -> Staged:
    """
    Set up the stages of ``grid`` (C + 1,), find their tops and run the backward pass.

    ``derivatives``: s (M,) -> (v_s, a_s, omega_s, alpha_s), (M, 3) each (retime.Derivatives);
    ``per``, ``inside``, ``limits`` as stage_set_up takes them. ``previous``: None, or the
    Staged of N > C stages of a path that is this one from stage C - 2 on (the last two set up
    here lack a right neighbour): the stages from there are previous's.
    """
    step = np.diff(grid)
    stages = stage_set_up(derivatives(sample_times(grid, step, per, inside)), step, per, inside,
                          limits)
    top_x, top_y = stage_tops(stages)
    if previous is not None:
        kept = len(step) - 2
        old = previous.stages
        stages = Stages(np.concatenate([stages.xcap[:kept], old.xcap[kept:]]),
                        np.concatenate([stages.ycap[:kept], old.ycap[kept:]]),
                        np.concatenate([stages.ellipses[:, :, :kept], old.ellipses[:, :, kept:]],
                                       axis=2),
                        np.concatenate([stages.binding[:, :kept], old.binding[:, kept:]], axis=1))
        top_x = np.concatenate([top_x[:kept], previous.top_x[kept:]])
        top_y = np.concatenate([top_y[:kept], previous.top_y[kept:]])
    return Staged(stages, top_x, top_y, backward(top_x, top_y, stages, float(stages.ycap[-1])))


#: The fractions inside a stage as arrays, by their tuple (spline_stages takes a buffer).
_FRACTIONS: dict = {}


def spline_stages(times: np.ndarray, columns: np.ndarray, grid: np.ndarray, per: int,
                  inside: tuple, limits: tuple, previous: Staged | None = None) -> Staged:
    """
    Return ``staged`` of the path of a pose spline, in one call.

    ``columns`` (4, 7, K - 1) C-contiguous on ``times`` (K,) from 0 (pose_rows'); the path's
    parameter s is the spline's clock, its derivatives those of pose_rows.
    """
    if COMPILED is None:
        return staged(lambda s: _path_derivatives(pose_rows(times, columns, s)), grid, per,
                      inside, limits, previous)
    n = len(grid) - 1 if previous is None else len(previous.top_x)
    count = ellipse_count(limits)
    out = Staged(Stages(np.empty(n), np.empty(n), np.empty((count, 4, n)), np.empty((count, n))),
                 np.empty(n), np.empty(n), np.empty(n + 1))
    old = None if previous is None else (previous.stages.xcap, previous.stages.ycap,
                                         previous.stages.ellipses, previous.stages.binding,
                                         previous.top_x, previous.top_y)
    stages = out.stages
    fractions = _FRACTIONS.get(inside)
    if fractions is None:
        fractions = _FRACTIONS[inside] = np.array(inside, dtype=float)
    COMPILED.spline_stages(times, columns, grid, per, fractions, inside.index(0.5),
                           tuple(map(float, limits)), TINY, CORNER_SLACK, old, stages.xcap,
                           stages.ycap, stages.ellipses, stages.binding, out.top_x, out.top_y,
                           out.beta)
    return out


def _path_derivatives(rows):
    """(v_s, a_s, omega_s, alpha_s) of pose rows (M, POSE_ROW): column views."""
    return rows[:, V], rows[:, A], rows[:, OMEGA], rows[:, ALPHA]


def _root(xx, xy, det, other, sign):
    """Return x_hi of R5 at y = other (sign -1: x_lo); with x and y exchanged alike."""
    return (-xy * other + sign * np.sqrt(xx - det * other * other)) / xx


def _smallest_bound(row, first, last, at, value):
    """Return min(value, p at + sqrt(q - r at^2)) over the (p, q, r) of row[first:last] (R5)."""
    for k in range(first, last, 3):
        room = row[k + 1] - row[k + 2] * at * at
        bound = row[k] * at + (math.sqrt(room) if room > 0.0 else 0.0)
        if bound < value:
            value = bound
    return value
