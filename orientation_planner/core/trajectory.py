"""
Pose trajectories: a position path and an orientation on one clock.

``PoseTrajectory.sample(times)`` evaluates both in one vectorised pass. Optional limits on
|omega|, |alpha|, |v| and |a| are met in one of two ways (``Limits.retime``):

- ``uniform``: uniform time scaling. With t' = k t, velocities scale by 1/k and accelerations by
  1/k^2, so the smallest k >= 1 that meets every limit is applied and reported as
  ``time_scale``.
- ``optimal``: the fastest timing s(t) along the same path, nowhere faster than the plan's own
  clock (``retime.optimal_staging``); ``time_scale`` is then the mean stretch, duration over the
  plan's own duration.
"""

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ..errors import clip, PlanningError
from .kernels import row_figures, row_peaks, RowFigures, tick_times, timed_rows
from .retime import optimal_staging

#: Samples per second used to find the peaks of a trajectory (at least PEAK_MIN_SAMPLES).
PEAK_SAMPLE_RATE = 1000.0
PEAK_MIN_SAMPLES = 2001
#: Most samples taken to find the peaks: PEAK_SAMPLES_PER_SEGMENT per waypoint interval, and
#: PEAK_MAX_SAMPLES in all (a long plan is sampled more coarsely: planning stays quick).
PEAK_SAMPLES_PER_SEGMENT = 100
PEAK_MAX_SAMPLES = 200_001
#: Longest trajectory accepted, s (limits that stretch a plan beyond it are refused).
MAX_DURATION = 1e9
#: Relative margin added to the time-scaling factor for peaks that fall between samples.
SCALING_MARGIN = 1e-3
#: The magnitudes of Limits, and the ways of meeting them (``Limits.retime``).
LIMIT_MAGNITUDES = ('max_angular_velocity', 'max_angular_acceleration', 'max_linear_velocity',
                    'max_linear_acceleration')
RETIME_METHODS = ('uniform', 'optimal')
#: The smallest positive limit: below it a limit's square or reciprocal leaves the float range
#: (the optimal timing divides by W^2 and multiplies by 1 / A); no robot's limit is near it.
MIN_LIMIT = 1e-150


@dataclass(frozen=True)
class Limits:
    """
    Largest magnitudes allowed (0 = no limit): rad/s, rad/s^2, m/s, m/s^2, and how to meet them.

    ``retime``: ``uniform`` (one time-scaling factor for the whole plan) or ``optimal`` (the
    fastest timing along the same path, never faster than the plan's own). ``active``: whether
    any limit is set.
    """

    max_angular_velocity: float = 0.0
    max_angular_acceleration: float = 0.0
    max_linear_velocity: float = 0.0
    max_linear_acceleration: float = 0.0
    retime: str = 'uniform'

    def __post_init__(self) -> None:
        for name in LIMIT_MAGNITUDES:
            value = getattr(self, name)
            if not (np.isfinite(value) and (value == 0 or value >= MIN_LIMIT)):
                raise PlanningError(f'limits.{name}: must be 0 (no limit) or at least '
                                    f'{MIN_LIMIT:g}, got {value!r}')
        if self.retime not in RETIME_METHODS:
            raise PlanningError(f'limits.retime: must be one of {", ".join(RETIME_METHODS)}, '
                                f'got {clip(repr(self.retime))}')
        # Whether any limit is set: an attribute, not a field (files and records take the fields),
        # worked out once since every planning asks.
        object.__setattr__(self, 'active', any(getattr(self, name) > 0
                                               for name in LIMIT_MAGNITUDES))

    def time_scale(self, peaks: 'Peaks') -> float:
        """Return the smallest factor k >= 1 that brings ``peaks`` (a Peaks) within the limits."""
        k = 1.0
        for limit, peak, power in ((self.max_angular_velocity, peaks.angular_velocity, 1),
                                   (self.max_angular_acceleration, peaks.angular_acceleration, 2),
                                   (self.max_linear_velocity, peaks.linear_velocity, 1),
                                   (self.max_linear_acceleration, peaks.linear_acceleration, 2)):
            if limit > 0 and peak > limit:
                k = max(k, (peak / limit) ** (1.0 / power))
        return k if k == 1.0 else k * (1.0 + SCALING_MARGIN)


@dataclass(frozen=True)
class Peaks:
    """Largest magnitudes over a trajectory: rad/s, rad/s^2, m/s, m/s^2, and where (s)."""

    angular_velocity: float
    angular_acceleration: float
    linear_velocity: float
    linear_acceleration: float
    angular_velocity_time: float


class StartState(NamedTuple):
    """
    A commanded state to start a new plan from.

    position (3,) m, velocity (3,) m/s, orientation (4,) wxyz, omega (3,) rad/s fixed frame.
    """

    position: np.ndarray
    velocity: np.ndarray
    orientation: np.ndarray
    omega: np.ndarray


@dataclass(frozen=True)
class TrajectorySample:
    """Samples at times t (n,) s: p, v, a (n, 3); q (n, 4) wxyz; omega, alpha (n, 3), fixed."""

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    q: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray

    def __len__(self) -> int:
        """Return the number of samples n."""
        return len(self.t)

    def part(self, index: slice | np.ndarray) -> 'TrajectorySample':
        """Return the samples at ``index`` (a slice or index array) as a TrajectorySample."""
        return TrajectorySample(self.t[index], self.p[index], self.v[index], self.a[index],
                                self.q[index], self.omega[index], self.alpha[index])

    def rows(self) -> np.ndarray:
        """Return the samples as (n, 19) rows p, q, v, omega, a, alpha (``kernels.pose_rows``)."""
        return np.hstack([self.p, self.q, self.v, self.omega, self.a, self.alpha])

    def state(self, i: int) -> StartState:
        """Return the StartState of sample i (for replanning from it)."""
        return StartState(self.p[i].copy(), self.v[i].copy(), self.q[i].copy(),
                          self.omega[i].copy())


class PoseTrajectory:
    """
    Position and orientation on one clock, optionally slowed down to meet ``limits``.

    Parameters
    ----------
    position, orientation
        A path of ``position`` and an orientation of ``orientation``: objects with
        ``start_time``, ``duration`` and ``evaluate(t)`` returning (p, v, a) and
        (q, omega, alpha). Both start at the trajectory's t = 0 (each is evaluated at
        t + its start_time); the shorter one holds its end until the longer one finishes.
        Both None with ``joint``: its ``position`` and ``orientation``, of its duration.
    limits : Limits, optional
        Met by uniform time scaling or by the optimal timing (``limits.retime``).
    knot_times : array_like, shape (n,), optional
        The waypoint times on the plan's own clock (breakpoints of an optimal timing).
    joint : optional
        An object whose ``evaluate(t)`` gives ((p, v, a), (q, omega, alpha)) of these two at
        once (a :class:`~orientation_planner.core.pose_spline.PoseSpline`): sampling uses it.
    start_rate : float, optional
        The plan starts from a moving state: an optimal timing starts at sdot = start_rate
        (the path's start derivatives times it are that state's), so the state stays
        continuous; None: it starts as fast as the limits allow (at rest on a path that
        starts at rest).
    previous : PoseTrajectory, optional
        An optimal timing of a joint path that this one's is from some s on (the same knots,
        other start derivatives): its stages from there are reused (``retime.Staging``).
    pending : bool
        An optimal timing is only staged (``start_rate_bound`` is known) until
        ``finish_timing``: a start-rate round that is planned again needs no forward pass.

    """

    def __init__(self, position, orientation, limits: Limits | None = None,
                 knot_times: ArrayLike | None = None, joint=None,
                 start_rate: float | None = None,
                 previous: 'PoseTrajectory | None' = None, pending: bool = False) -> None:
        self._position = position
        self._orientation = orientation
        self._joint = joint
        self.nominal_duration = (joint.duration if position is None else
                                 max(position.duration, orientation.duration))
        self.duration = self.nominal_duration
        self.time_scale = 1.0
        self._peaks = None
        self._timing = None
        self._staging = None            # an optimal timing's stages (retime.Staging), kept
        self._start_rate = start_rate   # for its forward pass and the next round
        self._knot_times = None if knot_times is None else np.asarray(knot_times, dtype=float)
        self._retimed_knots = None
        limited = limits is not None and limits.active
        if limited and limits.retime == 'optimal':
            self._stage_optimally(limits, previous)
            if not pending:
                self.finish_timing()
        elif limited:
            nominal = self.peaks
            k = self.time_scale = limits.time_scale(nominal)
            self.duration = self.nominal_duration * k
            if not self.duration <= MAX_DURATION:
                raise PlanningError(f'limits: meeting them takes {self.duration:.3g} s (time '
                                    f'scale {k:.3g}), longer than {MAX_DURATION:g} s')
            self._peaks = Peaks(nominal.angular_velocity / k,
                                nominal.angular_acceleration / k ** 2,
                                nominal.linear_velocity / k, nominal.linear_acceleration / k ** 2,
                                nominal.angular_velocity_time * k)

    @property
    def position(self):
        """Return the position path (a joint's own, built when first asked)."""
        return self._joint.position if self._position is None else self._position

    @property
    def orientation(self):
        """Return the orientation path of the plan (a joint's own, built when first asked)."""
        return self._joint.orientation if self._orientation is None else self._orientation

    def _stage_optimally(self, limits, previous):
        """Set up the fastest timing along the path (retime.py, R1): its stages, no profile yet."""
        joint, reuse = self._joint, {}
        if joint is not None and joint.start_time == 0.0:     # s is the spline's own clock
            reuse['spline'] = joint.solved
        breakpoints = None
        if (previous is not None and previous._staging is not None and joint is not None
                and previous._joint is not None):
            reuse.update(previous=previous._staging, same_from=joint.same_from(previous._joint))
            knots = previous._knot_times
            if previous._ends() == self._ends() and (knots is self._knot_times or np.array_equal(
                    knots, self._knot_times)):
                breakpoints = previous._staging.breakpoints     # its grid, too
        knots = self._knot_times
        if breakpoints is None and 'spline' in reuse and knots is not None and np.array_equal(
                knots, reuse['spline'][0]):
            breakpoints = knots     # the spline's: increasing, from 0 to its end (the ends)
        if breakpoints is None:
            breakpoints = np.unique(np.clip(np.concatenate(
                [self._ends(), [] if knots is None else knots]), 0.0, self.nominal_duration))
        self._staging = optimal_staging(self._derivatives, breakpoints, limits, **reuse)

    def _ends(self):
        """Return the ends of the path's parts on its own clock, s (breakpoints of a retiming)."""
        if self._position is None:      # a joint's two parts end with it: none built to ask
            return [0.0, self.nominal_duration, self.nominal_duration, self.nominal_duration]
        return [0.0, self.nominal_duration, self.position.duration, self.orientation.duration]

    def finish_timing(self) -> None:
        """
        Plan the staged optimal timing's profile, from sdot = start_rate, and forget its stages.

        Nothing to do for a plan without one, or one already finished.
        """
        if self._staging is None:
            return
        self._timing = self._staging.timing(self._start_rate)
        self._staging = None
        self.duration = self._timing.duration
        if not self.duration <= MAX_DURATION:
            raise PlanningError(f'limits: meeting them takes {self.duration:.3g} s, longer than '
                                f'{MAX_DURATION:g} s')
        self.time_scale = self.duration / self.nominal_duration

    def _nominal(self, s):
        """(p, v, a, q, omega, alpha) on the plan's own clock at s (n,), from its start."""
        if self._joint is not None:
            (p, v, a), (q, omega, alpha) = self._joint.evaluate(s + self._joint.start_time)
        else:
            p, v, a = self.position.evaluate(s + self.position.start_time)
            q, omega, alpha = self.orientation.evaluate(s + self.orientation.start_time)
        return p, v, a, q, omega, alpha

    def _derivatives(self, s):
        """(v_s, a_s, omega_s, alpha_s) of the path at s (n,): retime.Derivatives."""
        _, v, a, _, omega, alpha = self._nominal(s)
        return v, a, omega, alpha

    @property
    def start_rate_bound(self):
        """Largest sdot at the start an optimal timing can keep its limits from; else None."""
        if self._staging is not None:
            return self._staging.start_bound
        return None if self._timing is None else self._timing.start_bound

    @property
    def knot_times(self) -> np.ndarray | None:
        """When each waypoint is reached on this trajectory's clock, s; None if not given."""
        if self._knot_times is None:
            return None
        if self._timing is not None:
            if self._retimed_knots is None:     # once asked (not in a round planned again)
                self._retimed_knots = self._timing.time_at(self._knot_times)
            return self._retimed_knots
        return self._knot_times * self.time_scale

    def sample(self, times: ArrayLike) -> TrajectorySample:
        """
        Sample the trajectory at ``times`` (s from the start, float or (n,)) -> TrajectorySample.

        Before 0 the start pose and after ``duration`` the end pose are held, at rest. A retimed
        plan samples its path at s(t) with the chain rule R1 of ``retime``.
        """
        t = np.atleast_1d(np.asarray(times, dtype=float))
        if self._timing is not None:
            s, rate, change = self._timing.evaluate(t)
            p, v, a, q, omega, alpha = self._nominal(s)
            rate, change, squared = rate[:, None], change[:, None], (rate * rate)[:, None]
            return TrajectorySample(t, p, v * rate, v * change + a * squared, q, omega * rate,
                                    omega * change + alpha * squared)
        k = self.time_scale
        p, v, a, q, omega, alpha = self._nominal(t / k)
        if k != 1.0:
            v, a, omega, alpha = v / k, a / k ** 2, omega / k, alpha / k ** 2
        return TrajectorySample(t, p, v, a, q, omega, alpha)

    def rows(self, times: np.ndarray) -> np.ndarray:
        """
        Sample at ``times`` (n,) s from the start -> (n, 19) rows p, q, v, omega, a, alpha.

        The values of ``sample`` in the layout of ``kernels.pose_rows`` (``kernels.P`` to
        ``kernels.ALPHA``); the default plan on its own clock, or on an optimal timing, is sampled
        straight into it.
        """
        joint = self._joint
        if joint is not None and self._on_own_clock:
            return joint.rows_from_start(times)
        if joint is not None and self._timing is not None and joint.start_time == 0.0:
            return timed_rows(*joint.solved, self._timing, times)   # s is the spline's clock
        return self.sample(times).rows()

    def tick_rows(self, knots: bool, first_ns: int, period_ns: int,
                  count: int) -> tuple[np.ndarray, RowFigures]:
        """
        Sample ``count`` ticks, after the knots if ``knots`` -> (rows, RowFigures) (tick_rows).

        The default plan on its own clock in one compiled pass (``kernels.pose_block``).
        """
        if self._joint is not None and self._on_own_clock:
            return self._joint.tick_rows(knots, first_ns, period_ns, count)
        return tick_rows(self, knots, first_ns, period_ns, count)

    @property
    def _on_own_clock(self) -> bool:
        """Tell whether the plan runs on its path's own clock: neither retimed nor scaled."""
        return self._timing is None and self.time_scale == 1.0

    def sample_uniform(self, rate_hz: float) -> TrajectorySample:
        """Sample every 1 / rate_hz s from 0 to the end (the end included) -> TrajectorySample."""
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise PlanningError(f'rate: must be a positive number of Hz, got {rate_hz!r}')
        count = int(np.floor(self.duration * rate_hz + 1e-9)) + 1
        times = np.arange(count) / rate_hz
        if times[-1] < self.duration - 1e-12:
            times = np.append(times, self.duration)
        return self.sample(times)

    @property
    def peaks(self) -> Peaks:
        """
        Peaks of |omega|, |alpha|, |v|, |a| sampled at PEAK_SAMPLE_RATE, computed once.

        At most PEAK_SAMPLES_PER_SEGMENT samples per waypoint interval (at least
        PEAK_MIN_SAMPLES) and PEAK_MAX_SAMPLES in all: a long plan is sampled more coarsely.
        """
        if self._peaks is None:
            cap = PEAK_MAX_SAMPLES
            if self._knot_times is not None:
                cap = min(cap, max(PEAK_MIN_SAMPLES,
                                   PEAK_SAMPLES_PER_SEGMENT * (len(self._knot_times) - 1) + 1))
            count = min(cap, max(PEAK_MIN_SAMPLES, int(self.duration * PEAK_SAMPLE_RATE) + 1))
            times = np.linspace(0.0, self.duration, count)
            peaks = row_peaks(self.rows(times))     # one pass over the samples
            self._peaks = Peaks(*peaks[:4], float(times[peaks.at]))
        return self._peaks


def tick_rows(trajectory: 'PoseTrajectory', knots: bool, first_ns: int, period_ns: int,
              count: int) -> tuple[np.ndarray, RowFigures]:
    """
    Sample ``count`` ticks of ``trajectory``, after its knots if ``knots`` -> (rows, RowFigures).

    ``trajectory``: a PoseTrajectory or anything with its ``rows`` and ``knot_times`` (the
    node's Hold). Tick k at (first_ns + k period_ns) / 1e9 s on the trajectory's clock; rows
    ((knots if ``knots``) + count, 19) of its ``rows``; the figures of ``kernels.row_figures``
    split after the knots (ros/plan.py's block of ticks).
    """
    times = tick_times(first_ns, period_ns, count)
    at_knots = len(trajectory.knot_times) if knots else 0
    if at_knots:
        times = np.concatenate([trajectory.knot_times, times])
    rows = trajectory.rows(times)
    return rows, row_figures(rows, at_knots)
