"""
A plan as the node serves it: a trajectory on the node clock, sampled ahead in blocks of ticks.

Which thread writes what of a Plan, and when, is in the docstring of ``ros/ticker.py``. Under
speed scaling (core/scaling.py) a plan runs on its own clock: tick j samples it at the plan time
tau(stamp_j) - tau(start), and its velocities and accelerations are scaled; the block sampled
ahead is valid for one SpeedSchedule (replaced whole at each new factor), and the plan's end is
decided in plan time.
"""

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import messages
from ..core.kernels import row_figures, RowFigures, tick_stamps
from ..core.replan import Continuity, DeferredTrajectory, NS, StartOffset, Trajectory
from ..core.scaling import scale_sample, SpeedSchedule
from ..core.trajectory import StartState
from ..core.waypoints import require_finite_at_knots

CATCH_UP_TICKS = 5          # a late tick call publishes at most this many due ticks
#: Ticks sampled when a plan starts (small: replan latency): those the first tick call can
#: publish at once (CATCH_UP_TICKS) and some; the tick thread samples the next block after
#: that first tick, or a few ticks later if the plan's trajectory is still deferred (refill).
FIRST_BLOCK = 8
BLOCK = 256                 # ticks sampled at a time afterwards
REFILL = 32                 # sample the next block when fewer rows than this are left
INITIAL_POSE = 'initial_pose'   # the source of the plan that holds initial_pose


@dataclass(frozen=True, slots=True)
class Grid:
    """Tick j is at epoch_ns + j * period_ns on the node clock."""

    epoch_ns: int
    period_ns: int

    def stamp(self, j: int) -> int:
        """Return the stamp of tick j, ns."""
        return self.epoch_ns + j * self.period_ns

    def stamps(self, j: int, count: int) -> np.ndarray:
        """Return the stamps of ``count`` ticks from tick j, (count,) int64 ns."""
        return tick_stamps(self.stamp(j), self.period_ns, count)

    def index(self, stamp_ns: int) -> int:
        """Return the last tick at or before ``stamp_ns``."""
        return (stamp_ns - self.epoch_ns) // self.period_ns

    def first_at(self, stamp_ns: int) -> int:
        """Return the first tick at or after ``stamp_ns``."""
        return -((self.epoch_ns - stamp_ns) // self.period_ns)


class SampleBlock(NamedTuple):
    """
    Rows sampled for ticks ``first`` to ``first + len(rows) - 1`` of ``grid``, under ``schedule``.

    ``peak_omega``: max |omega| of all the rows the plan sampled for ticks so far, these too;
    ``moving``: the rows before the plan's end (under scaling; the rest are past it).
    """

    grid: Grid | None
    first: int
    rows: messages.SampleRows | tuple
    peak_omega: float
    schedule: SpeedSchedule | None = None
    moving: int = 0

    def row(self, grid: Grid, j: int, schedule: SpeedSchedule) -> int | None:
        """Return the index in ``rows`` of tick j of ``grid``, or None if not sampled."""
        k = j - self.first
        valid = grid is self.grid and schedule is self.schedule
        return k if valid and 0 <= k < len(self.rows) else None


class Origin(NamedTuple):
    """
    Where an input's plan comes from, for its switch record.

    ``continues``: the number of the switch whose plan it continues (None: nothing served);
    ``parameter_changes``: the run-time changes applied when it was planned; ``speed_scalings``:
    the version of the factor schedule it was planned on; ``data``: the input's bytes (a pending
    plan is planned again when a speed factor changes its start).
    """

    received_ns: int
    next_tick_ns: int
    continues: int | None
    parameter_changes: int
    speed_scalings: int = 0
    data: bytes = b''


@dataclass(frozen=True, slots=True)
class Figures:
    """
    What the diagnostics report of a plan, worked out after it was handed over.

    planning_s: receipt to hand-over, s (an input's plan); max_omega: of the whole plan;
    continuity: the jumps at its start (None: nothing to continue).
    """

    planning_s: float | None = None
    max_omega: float | None = None
    continuity: Continuity | None = None


#: A plan's figures before it is handed over, and its block before it is sampled (both frozen,
#: shared: a plan replaces them).
NO_FIGURES = Figures()
NOT_SAMPLED = SampleBlock(None, 0, (), 0.0)


class Plan:
    """A trajectory on the node clock from ``start_ns``, sampled ahead in blocks of ticks."""

    __slots__ = ('_trajectory', 'start_ns', 'end_ns', 'source', 'waypoints', 'previous',
                 'origin', 'start_offset', 'figures', 'ended', 'block', 'start_tau', '_end_rows',
                 '_over')

    def __init__(self, trajectory: Trajectory | DeferredTrajectory, start_ns: int, source: str,
                 waypoints: int, previous: StartState | None, origin: Origin | None = None,
                 start_offset: StartOffset | None = None) -> None:
        """
        Serve ``trajectory`` from ``start_ns``: ``source`` is an input topic or INITIAL_POSE.

        ``trajectory``: deferred, it is built on first use (see ``trajectory``);
        ``waypoints``: their count; ``previous``: the commanded state of the plan it replaces
        at its start (None: nothing to continue); ``start_offset``: how far the waypoint 0 that
        ``previous`` replaced was from it (None: none replaced).
        """
        self._trajectory = trajectory
        self.start_ns = start_ns
        self.end_ns = start_ns + round(trajectory.duration * NS)
        self.source = source
        self.waypoints = waypoints
        self.previous = previous
        self.origin = origin
        self.start_offset = start_offset
        self.figures = NO_FIGURES
        self.ended = False              # its end sample went out (hold_after_end false)
        self.block = NOT_SAMPLED
        self.start_tau = None           # tau(start_ns), fixed when it takes over
        self._end_rows = None
        self._over = None               # (grid, schedule, j): tick j was past the end

    @property
    def trajectory(self) -> Trajectory:
        """
        Return the trajectory served; a deferred one is built on the first call.

        The node calls it once the plan is handed over. Should the tick thread come first, it
        builds one too: each build gives the same trajectory, and the last one is kept.
        """
        trajectory = self._trajectory       # read once: the other thread may build it too
        if trajectory.__class__ is DeferredTrajectory:
            trajectory = self._trajectory = trajectory.build()
        return trajectory

    @property
    def deferred(self) -> bool:
        """Tell whether the trajectory is still to be built (a DeferredTrajectory)."""
        return self._trajectory.__class__ is DeferredTrajectory

    def times(self, stamps: np.ndarray, schedule: SpeedSchedule) -> np.ndarray:
        """Return the plan's own times, s, at ``stamps`` (n,) int ns."""
        start_tau = self.start_tau
        if start_tau is None and schedule.scaled:   # not served yet: no ramp has passed it
            start_tau = float(schedule.tau([self.start_ns])[0])
        return schedule.plan_times(stamps, self.start_ns, start_tau)

    def past_end(self, grid: Grid, j: int, schedule: SpeedSchedule) -> bool:
        """Tell whether tick j of ``grid`` is past the plan's end (in plan time)."""
        stamp = grid.stamp(j)
        if not schedule.scaled:
            return stamp > self.end_ns
        # Plan time never runs back: under one schedule, once past the end, past it (the tick
        # thread's check is mostly a look at the block sampled; a later schedule may slow down
        # a tick checked ahead).
        block, over = self.block, self._over
        if grid is block.grid and schedule is block.schedule and j >= block.first:
            if j < block.first + block.moving:
                return False
            if block.moving < len(block.rows):
                return True
        if over is not None and over[0] is grid and over[1] is schedule and j >= over[2]:
            return True
        past = bool(self.times(np.array([stamp]), schedule)[0] > self.trajectory.duration)
        if past:
            self._over = (grid, schedule, j)
        return past

    def _end(self) -> messages.SampleRows:
        """Return the final pose at rest, as SampleRows of one row (sampled once)."""
        if self._end_rows is None:
            self._end_rows = messages.sample_rows(
                self.trajectory.sample([self.trajectory.duration + 1.0]))
        return self._end_rows

    def rows_at(self, grid: Grid, j: int,
                schedule: SpeedSchedule) -> tuple[messages.SampleRows, int]:
        """
        Return (SampleRows, k): tick j's sample row is rows[k] (the final pose after the end).

        A block is sampled from tick j if it is not in the sampled block.
        """
        if self.past_end(grid, j, schedule):
            return self._end(), 0
        block = self.block
        k = block.row(grid, j, schedule)
        if k is None:
            return self._sample(grid, j, FIRST_BLOCK, schedule), 0
        return block.rows, k

    def refill(self, grid: Grid, j: int, schedule: SpeedSchedule) -> bool:
        """
        Sample a block from tick j when fewer than REFILL rows are left; tell if it did.

        While the trajectory is deferred (the direct path), not before the rows left are as few
        as a late tick call may publish (CATCH_UP_TICKS): the executor builds it meanwhile.
        """
        block = self.block
        end = block.first + len(block.rows)
        if (grid is block.grid and schedule is block.schedule and
                (end - j >= REFILL or self.past_end(grid, end, schedule) or
                 end - j > CATCH_UP_TICKS and self.deferred)):
            return False
        self._sample(grid, j, BLOCK, schedule)
        return True

    def state(self, grid: Grid, stamp_ns: int, schedule: SpeedSchedule) -> StartState:
        """
        Return the commanded StartState at ``stamp_ns``, on the plan's own clock.

        Under scaling that is the plan's unscaled state at its time there: a plan continuing
        from it, published at the same factor, carries on the published velocity and omega
        (at factor 0 it starts paused, as this one is).
        """
        if schedule.scaled:
            time = self.times(np.array([stamp_ns]), schedule)
            if time[0] > self.trajectory.duration:
                return messages.row_state(self._end()[0])
            return self.trajectory.sample(time).state(0)
        row = self.state_row(grid, stamp_ns, schedule)
        if row is not None:
            return messages.row_state(row.tolist())
        return self.trajectory.sample([(stamp_ns - self.start_ns) / NS]).state(0)

    def state_row(self, grid: Grid, stamp_ns: int, schedule: SpeedSchedule) -> np.ndarray | None:
        """
        Return the commanded state at ``stamp_ns`` as the sample row (19,) that holds it.

        A tick of the block sampled, or a tick past the end (the final pose); None for any other
        stamp and under scaling (``state`` samples it).
        """
        if schedule.scaled:
            return None
        j = grid.index(stamp_ns)
        if grid.stamp(j) != stamp_ns:
            return None
        if stamp_ns > self.end_ns:
            return self._end().array[0]
        block = self.block
        k = block.row(grid, j, schedule)
        return None if k is None else block.rows.array[k]

    def shift(self, ns: int, schedule: SpeedSchedule, with_schedule: bool) -> None:
        """
        Move the plan by ``ns`` on the node clock: to a later tick, or with a clock jump.

        ``schedule``: the one in force after the move, moved along with the plan
        (``with_schedule``: a clock jump) or not. By whole periods of its sampled block's grid
        the rows stay valid, one tick on per period (a plan started late keeps the first block
        sampled while it was planned), unless it moved against a scaled schedule.
        """
        self.start_ns += ns
        self.end_ns += ns
        block = self.block
        ticks, rest = divmod(ns, block.grid.period_ns) if block.grid is not None else (0, 1)
        if rest == 0 and (with_schedule or not schedule.scaled):
            self.block = SampleBlock(block.grid, block.first + ticks, block.rows, block.peak_omega,
                                     schedule, block.moving)
        else:
            self.block = SampleBlock(None, 0, (), block.peak_omega)

    def first_block(self, grid: Grid, j: int, schedule: SpeedSchedule) -> None:
        """Sample the first ticks from tick j and check the plan finite at its knots, together."""
        self._sample(grid, j, FIRST_BLOCK, schedule, check_knots=True)

    def _sample(self, grid: Grid, j: int, count: int, schedule: SpeedSchedule,
                check_knots: bool = False) -> messages.SampleRows:
        """Sample ``count`` ticks from tick j (fewer near the end); return the rows."""
        if schedule.scaled:         # up to the first tick past the end, in plan time
            stamps = grid.stamps(j, count)
            times = self.times(stamps, schedule)
            past = np.flatnonzero(times > self.trajectory.duration)
            moving = int(past[0]) if len(past) else count
            count = min(count, moving + 1)
            stamps, times = stamps[:count], times[:count]
            scaling = schedule.at(stamps)
        else:
            count = tick_count(self.end_ns, grid, j, count)
            scaling, moving = None, count
        trajectory = self.trajectory
        # The knots and the ticks in one sampling pass (bench/results/costs.md).
        knots = len(trajectory.knot_times) if check_knots else 0
        if scaling is None:     # the default plan: sampled and checked in one compiled call
            array, figures = trajectory.tick_rows(check_knots, grid.stamp(j) - self.start_ns,
                                                  grid.period_ns, count)
        else:
            if knots:
                times = np.concatenate([trajectory.knot_times, times])
            sample = trajectory.sample(times)
            array = np.vstack([sample.part(slice(knots)).rows(),
                               scale_sample(sample.part(slice(knots, None)), scaling).rows()])
            figures = row_figures(array, knots)
        if not figures.finite:      # name the waypoint and the value
            require_finite_at_knots(trajectory.sample(trajectory.knot_times))
        return self.take_block(grid, j, array, knots, figures, schedule, moving)

    def take_block(self, grid: Grid, j: int, array: np.ndarray, knots: int, figures: RowFigures,
                   schedule: SpeedSchedule, moving: int) -> messages.SampleRows:
        """
        Make ``array[knots:]`` (m, 19), sampled for ticks j on, the block; return its rows.

        ``array``: the rows sampled at the plan's ``knots`` knots (checked finite), then at the
        ticks; ``figures``: theirs (row_figures); ``moving``: ticks before the end.
        """
        rows = messages.SampleRows(array[knots:])
        peak = max(self.block.peak_omega, figures.peak_omega)
        self.block = SampleBlock(grid, j, rows, peak, schedule, moving)
        return rows


def state_at_switch(continued: StartState | None, served: 'Plan | None', grid: Grid,
                    start_ns: int, schedule: SpeedSchedule) -> StartState | None:
    """
    Return the commanded state a new plan takes over from at ``start_ns`` (its ``previous``).

    ``continued``: the state it continues (``replan: continuous``), else the served plan's
    state there, in either replan mode, for the continuity reported; None: nothing served.
    """
    if continued is not None or served is None:
        return continued
    return served.state(grid, start_ns, schedule)


def tick_count(end_ns: int, grid: Grid, j: int, count: int) -> int:
    """
    Return the ticks a block of ``count`` from tick j samples of a plan ending at ``end_ns``.

    Up to the first tick past the end, and at least one (a plan on its own clock).
    """
    return max(1, min(count, (end_ns - grid.stamp(j)) // grid.period_ns + 2))
