"""
A plan as the node serves it: a trajectory on the node clock, sampled ahead in blocks of ticks.

Which thread writes what of a Plan, and when, is in the docstring of ``ros/ticker.py``.
"""

from dataclasses import dataclass

import numpy as np

from . import messages
from ..core.replan import Continuity, NS, StartOffset, Trajectory
from ..core.trajectory import StartState
from ..core.waypoints import require_finite_at_knots

FIRST_BLOCK = 16            # ticks sampled when a plan starts (small: replan latency)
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
        return self.epoch_ns + (j + np.arange(count, dtype=np.int64)) * self.period_ns

    def index(self, stamp_ns: int) -> int:
        """Return the last tick at or before ``stamp_ns``."""
        return (stamp_ns - self.epoch_ns) // self.period_ns

    def first_at(self, stamp_ns: int) -> int:
        """Return the first tick at or after ``stamp_ns``."""
        return -((self.epoch_ns - stamp_ns) // self.period_ns)


@dataclass(frozen=True, slots=True)
class SampleBlock:
    """
    Rows sampled for ticks ``first`` to ``first + len(rows) - 1`` of ``grid``.

    ``peak_omega``: max |omega| of all the rows the plan sampled for ticks so far, these too.
    """

    grid: Grid | None
    first: int
    rows: messages.SampleRows | list
    peak_omega: float

    def row(self, grid: Grid, j: int) -> int | None:
        """Return the index in ``rows`` of tick j of ``grid``, or None if not sampled."""
        k = j - self.first
        return k if grid is self.grid and 0 <= k < len(self.rows) else None


@dataclass(frozen=True, slots=True)
class Origin:
    """
    Where an input's plan comes from, for its switch record.

    ``continues``: the number of the switch whose plan it continues (None: nothing served);
    ``parameter_changes``: the run-time changes applied when it was planned.
    """

    received_ns: int
    next_tick_ns: int
    continues: int | None
    parameter_changes: int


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


class Plan:
    """A trajectory on the node clock from ``start_ns``, sampled ahead in blocks of ticks."""

    __slots__ = ('trajectory', 'start_ns', 'end_ns', 'source', 'waypoints', 'previous',
                 'origin', 'start_offset', 'figures', 'ended', 'block', '_end_rows')

    def __init__(self, trajectory: Trajectory, start_ns: int, source: str, waypoints: int,
                 previous: StartState | None, origin: Origin | None = None,
                 start_offset: StartOffset | None = None) -> None:
        """
        Serve ``trajectory`` from ``start_ns``: ``source`` is an input topic or INITIAL_POSE.

        ``waypoints``: their count; ``previous``: the commanded state of the plan it replaces
        at its start (None: nothing to continue); ``start_offset``: how far the waypoint 0 that
        ``previous`` replaced was from it (None: none replaced).
        """
        self.trajectory = trajectory
        self.start_ns = start_ns
        self.end_ns = start_ns + round(trajectory.duration * NS)
        self.source = source
        self.waypoints = waypoints
        self.previous = previous
        self.origin = origin
        self.start_offset = start_offset
        self.figures = Figures()
        self.ended = False              # its end sample went out (hold_after_end false)
        self.block = SampleBlock(None, 0, [], 0.0)
        self._end_rows = None

    def _end(self) -> messages.SampleRows:
        """Return the final pose at rest, as SampleRows of one row (sampled once)."""
        if self._end_rows is None:
            self._end_rows = messages.sample_rows(
                self.trajectory.sample([self.trajectory.duration + 1.0]))
        return self._end_rows

    def rows_at(self, grid: Grid, j: int) -> tuple[messages.SampleRows, int]:
        """
        Return (SampleRows, k): tick j's sample row is rows[k] (the final pose after the end).

        A block is sampled from tick j if it is not in the sampled block.
        """
        if grid.stamp(j) > self.end_ns:
            return self._end(), 0
        block = self.block
        k = block.row(grid, j)
        if k is None:
            return self._sample(grid, j, FIRST_BLOCK), 0
        return block.rows, k

    def refill(self, grid: Grid, j: int) -> bool:
        """Sample a block from tick j when fewer than REFILL rows are left; tell if it did."""
        block = self.block
        end = block.first + len(block.rows)
        if grid is block.grid and (end - j >= REFILL or grid.stamp(end) > self.end_ns):
            return False
        self._sample(grid, j, BLOCK)
        return True

    def state(self, grid: Grid, stamp_ns: int) -> StartState:
        """Return the commanded StartState at ``stamp_ns``."""
        j = grid.index(stamp_ns)
        if grid.stamp(j) == stamp_ns:
            if stamp_ns > self.end_ns:
                return messages.row_state(self._end()[0])
            block = self.block
            k = block.row(grid, j)
            if k is not None:
                return messages.row_state(block.rows[k])
        return self.trajectory.sample([(stamp_ns - self.start_ns) / NS]).state(0)

    def shift(self, ns: int) -> None:
        """
        Move the plan by ``ns`` on the node clock: to a later tick, or with a clock jump.

        By whole periods of its sampled block's grid the rows stay valid, one tick on per period
        (a plan started late keeps the first block sampled while it was planned).
        """
        self.start_ns += ns
        self.end_ns += ns
        block = self.block
        ticks, rest = divmod(ns, block.grid.period_ns) if block.grid is not None else (0, 1)
        if rest == 0:
            self.block = SampleBlock(block.grid, block.first + ticks, block.rows, block.peak_omega)
        else:
            self.block = SampleBlock(None, 0, [], block.peak_omega)

    def first_block(self, grid: Grid, j: int) -> None:
        """Sample the first ticks from tick j and check the plan finite at its knots, together."""
        self._sample(grid, j, FIRST_BLOCK, check_knots=True)

    def _sample(self, grid: Grid, j: int, count: int,
                check_knots: bool = False) -> messages.SampleRows:
        """Sample ``count`` ticks from tick j (fewer near the end); return the rows."""
        count = max(1, min(count, (self.end_ns - grid.stamp(j)) // grid.period_ns + 2))
        times = (grid.stamps(j, count) - self.start_ns) / NS
        if check_knots:         # one sampling pass for both (bench/results/costs.md)
            knot_times = self.trajectory.knot_times
            knots = len(knot_times)
            sample = self.trajectory.sample(np.concatenate([knot_times, times]))
            array = messages.sample_array(sample)
            if not np.isfinite(array[:knots]).all():        # name the waypoint and the value
                require_finite_at_knots(sample.part(slice(knots)))
            rows = messages.SampleRows(array[knots:])
            omega = array[knots:, messages.OMEGA]
        else:
            sample = self.trajectory.sample(times)
            rows, omega = messages.sample_rows(sample), sample.omega
        peak = max(self.block.peak_omega, float(np.linalg.norm(omega, axis=1).max()))
        self.block = SampleBlock(grid, j, rows, peak)
        return rows
