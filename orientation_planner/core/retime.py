"""
The fastest timing of a plan along its own path within its limits (``limits.retime: optimal``).

The plan's nominal clock s in [0, T] is the path parameter: the pose at s and its derivatives on
that clock, v_s, a_s (m/s, m/s^2) and omega_s, alpha_s (rad/s, rad/s^2, fixed frame). A timing
s(t) keeps the path, the same poses in the same order, and gives

    v = v_s sdot,   a = v_s sddot + a_s sdot^2,
    omega = omega_s sdot,   alpha = omega_s sddot + alpha_s sdot^2.                  (R1)

With x = sdot^2 and u = sddot (dx/ds = 2 u) the limits W, A (angular) and V, L (linear) are, at
every s, with Euclidean norms,

    |omega_s|^2 x <= W^2,   |v_s|^2 x <= V^2,   x <= r^2,                            (R2)
    |omega_s u + alpha_s x| <= A,   |v_s u + a_s x| <= L,                             (R3)

where r is the largest rate allowed (the planner's is 1: never faster than the plan's own clock).

Discretisation (TOPP-RA, Pham and Pham 2018, with its interpolation scheme): a grid
s_0 < ... < s_N that holds the path's breakpoints, x linear in s on each stage (u constant: sdot
is continuous, sddot steps at the grid points), (R2) at every grid point and (R3) at both ends
of every stage, with the one-sided derivatives at a breakpoint. In the coordinates
(x, y) = (x_i, x_i+1) of stage i, of length d, u = (y - x) / (2 d) and each cone of (R3) at either
end of the stage is a filled ellipse (a strip when the two vectors are parallel) about 0:

    |a y + c x| <= 1,                                                                 (R4)
    start:  a = omega_s(s_i) / (2 d A),  c = (2 d alpha_s(s_i) - omega_s(s_i)) / (2 d A),
    end:    a = (omega_s(s_i+1) + 2 d alpha_s(s_i+1)) / (2 d A),  c = -omega_s(s_i+1) / (2 d A),

and the same for the position. The norms are kept exact, not boxed or linearised: on stage i the
largest x at a given y is the smallest over the ellipses of

    x_hi(y) = (-(a.c) y + sqrt(|c|^2 - |a x c|^2 y^2)) / |c|^2,                      (R5)

which increases up to the y of the stage's largest x (found for all stages at once from the
corners of the ellipses and the caps), and the largest y at a given x is (R5) with a and c
exchanged. So the backward pass (beta_i, the largest x_i from which the end can be reached) and
the forward pass (the largest x_i+1 reachable from x_i, below beta_i+1) are closed forms.
"""

from dataclasses import dataclass
import math
from typing import Callable, Protocol

import numpy as np

from ..errors import PlanningError
from .kernels import (forward, Profile, profile, spline_stages, staged, Staged, time_at,
                      timing_at)

#: Grid stages per interval between breakpoints (waypoints, ends of the path's parts) ...
STAGES_PER_INTERVAL = 8
#: ... and at least this many stages over the whole path.
MIN_STAGES = 64
#: Fractions of a stage inside it where the velocity caps are sampled (R2 holds there).
INSIDE = (0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875)
#: Margins: the timing is planned to (1 - VELOCITY_MARGIN) times each velocity limit and
#: (1 - ACCELERATION_MARGIN) times each acceleration limit, the slack uniform scaling leaves
#: (trajectory.SCALING_MARGIN): a uniformly scaled plan meets these too, so the optimal one is
#: never longer.
VELOCITY_MARGIN = 8e-4
ACCELERATION_MARGIN = 1.6e-3

#: (v_s, a_s, omega_s, alpha_s) of the path at nominal times s (n,), each (n, 3).
Derivatives = Callable[[np.ndarray], tuple]


class LimitValues(Protocol):
    """The four magnitudes of a ``trajectory.Limits`` (0 = no limit)."""

    max_angular_velocity: float
    max_angular_acceleration: float
    max_linear_velocity: float
    max_linear_acceleration: float


@dataclass(frozen=True, slots=True)
class Staging:
    """
    A timing's grid stages as set up, with their tops and the backward pass over them.

    What a timing of a path that is the same from some s on reuses from there
    (``optimal_staging``'s ``previous``), and what the forward pass of ``timing`` starts from.
    ``grid`` (N + 1,) over ``breakpoints`` with ``per`` stages a breakpoint interval,
    ``bounds`` the limits as kernels.stage_set_up took them, ``staged`` the stages, their tops
    and beta.
    """

    breakpoints: np.ndarray
    grid: np.ndarray
    per: int
    bounds: tuple
    staged: Staged

    @property
    def start_bound(self) -> float:
        """Return the largest sdot at the start from which the limits can be kept."""
        return math.sqrt(self.staged.beta[0])

    def timing(self, start_rate: float | None = None) -> 'PathTiming':
        """
        Return the fastest timing from sdot = ``start_rate`` (None: start_bound): the forward pass.

        The end is reached at the fastest rate the limits allow there.
        """
        beta = self.staged.beta
        start = beta[0] if start_rate is None else float(start_rate) ** 2
        return _path_timing(self.grid, forward(start, beta, self.staged.stages, self.grid),
                            self.start_bound)


@dataclass(frozen=True)
class PathTiming:
    """
    A timing s(t) with piecewise-constant sddot: s, sdot at the grid points and their times.

    ``grid`` (N + 1,) s on the nominal clock, ``rate`` (N + 1,) sdot there, ``times`` (N + 1,)
    when each grid point is reached, s; ``change`` (N,) sddot on each stage, 1/s;
    ``start_bound`` the largest sdot at the start from which the limits can be kept.
    """

    grid: np.ndarray
    rate: np.ndarray
    times: np.ndarray
    change: np.ndarray
    start_bound: float

    @property
    def duration(self) -> float:
        """Return the time to the end of the path, s."""
        return float(self.times[-1])

    def evaluate(self, t: np.ndarray) -> tuple:
        """
        Return (s, sdot, sddot), each (n,), at times t (n,), s.

        Before 0 the start and after ``duration`` the end is held with zero sdot and sddot.
        """
        return timing_at(self, t)

    def time_at(self, s: np.ndarray) -> np.ndarray:
        """Return when the path parameter reaches s (n,) on [grid[0], grid[-1]], s (n,)."""
        return time_at(self, s)


def path_grid(breakpoints: np.ndarray, stages: int = STAGES_PER_INTERVAL) -> tuple:
    """
    Return the grid (N + 1,) over sorted distinct breakpoints (m,) and their indices (m,) in it.

    Every interval between breakpoints has the same number of equal stages, ``stages`` or more
    so that there are MIN_STAGES in all; the breakpoints are grid values exactly.
    """
    b = np.asarray(breakpoints, dtype=float)
    per = _per_interval(len(b), stages)
    return _grid(b, per), np.arange(len(b)) * per


def _per_interval(count: int, stages: int) -> int:
    """Return path_grid's stages per interval between ``count`` breakpoints."""
    return max(stages, -(-MIN_STAGES // (count - 1)))


#: j / per for j = 0 .. per - 1, by per (path_grid's stages inside an interval).
_FRACTIONS: dict = {}


def _grid(b: np.ndarray, per: int) -> np.ndarray:
    """Return path_grid's grid (N + 1,) over breakpoints b (m,) float, ``per`` stages each."""
    fractions = _FRACTIONS.get(per)
    if fractions is None:
        fractions = _FRACTIONS[per] = np.arange(per) / per
    grid = np.empty((len(b) - 1) * per + 1)
    np.add(b[:-1, None], (b[1:] - b[:-1])[:, None] * fractions,
           out=grid[:-1].reshape(len(b) - 1, per))
    grid[-1] = b[-1]
    return grid


def optimal_timing(derivatives: Derivatives, breakpoints: np.ndarray, limits: LimitValues,
                   start_rate: float | None = None, max_rate: float = 1.0,
                   stages: int = STAGES_PER_INTERVAL,
                   margins: tuple = (VELOCITY_MARGIN, ACCELERATION_MARGIN)) -> PathTiming:
    """
    Find the fastest timing of a path within ``limits`` (R1 to R3, exact norms).

    Parameters
    ----------
    derivatives : callable
        s (n,) -> (v_s, a_s, omega_s, alpha_s), each (n, 3): the path's derivatives with respect
        to its parameter s, at s (one-sided from the right at a breakpoint).
    breakpoints : array_like, shape (m,)
        Sorted distinct s, the path's ends first and last, where a derivative may jump.
    limits : Limits
        Largest |omega|, |alpha|, |v|, |a| (0 = no limit).
    start_rate : float, optional
        sdot at the start (a moving start); None: the fastest the limits allow there.
    max_rate : float
        Largest sdot anywhere (r of R2), finite.
    stages : int
        Grid stages per interval between breakpoints.
    margins : (float, float)
        Plan to (1 - margin) times each velocity and each acceleration limit.

    Returns
    -------
    PathTiming
        The end is reached at the fastest rate the limits allow there.

    """
    return optimal_staging(derivatives, breakpoints, limits, max_rate, stages,
                           margins).timing(start_rate)


def optimal_staging(derivatives: Derivatives, breakpoints: np.ndarray, limits: LimitValues,
                    max_rate: float = 1.0, stages: int = STAGES_PER_INTERVAL,
                    margins: tuple = (VELOCITY_MARGIN, ACCELERATION_MARGIN),
                    previous: Staging | None = None, same_from: float = math.inf,
                    spline: tuple | None = None) -> Staging:
    """
    Set up the stages of ``optimal_timing`` and run its backward pass -> Staging.

    The arguments are optimal_timing's; ``Staging.timing(start_rate)`` is its result, and
    ``Staging.start_bound`` the largest start rate it can take. ``previous``, ``same_from``: the
    staging of a timing of a path that this one is, bit for bit, from s = same_from on (the same
    grid and limits): its stages there are kept, not set up again. ``spline``: (knots (K,),
    columns (4, 7, K - 1)) of a pose spline (kernels.pose_rows') whose clock from 0 is s and
    whose derivatives ``derivatives`` gives: sampled in the one call of kernels.spline_stages.
    """
    if not (math.isfinite(max_rate) and max_rate > 0):
        raise PlanningError(f'retime: max_rate must be positive and finite, got {max_rate!r}')
    keep, keep_acceleration = 1.0 - margins[0], 1.0 - margins[1]
    bounds = (keep * limits.max_angular_velocity, keep * limits.max_linear_velocity, max_rate,
              keep_acceleration * limits.max_angular_acceleration,
              keep_acceleration * limits.max_linear_acceleration)
    per = _per_interval(len(breakpoints), stages)
    if (previous is not None and previous.per == per and previous.bounds == bounds
            and (previous.breakpoints is breakpoints
                 or np.array_equal(previous.breakpoints, breakpoints))):
        grid = previous.grid                            # the same grid: its stages may be kept
    else:
        grid, previous = _grid(np.asarray(breakpoints, dtype=float), per), None
    return Staging(breakpoints, grid, per, bounds,
                   _staged(derivatives, spline, grid, per, bounds, previous, same_from))


def _staged(derivatives, spline, grid, per, bounds, previous, same_from):
    """
    Set up the stages of ``grid``, find their tops and beta -> kernels.Staged.

    A stage's caps depend on the samples of its two neighbours too (R2's lowering is shared at a
    grid point), so with ``previous`` (a Staging on the same grid) the stages from the second
    one past ``same_from`` on are previous's; those before are set up on the grid's first
    breakpoint intervals that hold two stages more (the last two lack a right neighbour as the
    whole grid has it).
    """
    n = count = len(grid) - 1
    if previous is not None:
        first = int(np.searchsorted(grid, same_from))    # from here on every sample is the same
        count = min(n, -(-(first + 3) // per) * per)
    reuse = previous.staged if count < n else None
    part = grid[:count + 1]
    if spline is not None:
        return spline_stages(*spline, part, per, INSIDE, bounds, reuse)
    return staged(derivatives, part, per, INSIDE, bounds, reuse)


def _timing(grid, rate, start_bound):
    """Return the PathTiming of sdot ``rate`` (N + 1,) at ``grid``: 2 d / (r_i + r_i+1) a stage."""
    return _path_timing(grid, profile(grid, rate), start_bound)


def _path_timing(grid: np.ndarray, timed: Profile, start_bound: float) -> PathTiming:
    """Return the PathTiming of a Profile on ``grid``; PlanningError where it has no speed."""
    if timed.stop >= 0:
        raise PlanningError(f'limits: the optimal timing stops on the path at s = '
                            f'{grid[timed.stop]:g} s of the plan\'s clock; the limits leave no '
                            'speed there')
    return PathTiming(grid, timed.rate, timed.times, timed.change, start_bound)
