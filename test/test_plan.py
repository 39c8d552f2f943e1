"""A plan as the node serves it: sampled ahead in blocks of ticks, moved on the node clock."""

from pathlib import Path

import numpy as np

from orientation_planner.core.scaling import SpeedSchedule
from orientation_planner.core.waypoints import build_trajectory, load_waypoint_file
from orientation_planner.ros import messages
from orientation_planner.ros.plan import FIRST_BLOCK, Grid, Plan

HELIX = Path(__file__).resolve().parent.parent / 'config' / 'paper_helix.yaml'
UNSCALED = SpeedSchedule.start(1.0, 0)


def test_a_plan_moved_by_whole_ticks_keeps_its_rows():
    """A plan that missed its tick starts later without sampling its first block again."""
    trajectory = build_trajectory(load_waypoint_file(HELIX))
    grid = Grid(epoch_ns=1_000_000_000, period_ns=1_000_000)
    moved = Plan(trajectory, grid.stamp(10), 'waypoints', 5, None)
    moved.first_block(grid, 10, UNSCALED)
    rows = moved.block.rows
    moved.shift(3 * grid.period_ns, UNSCALED, with_schedule=False)
    assert (moved.block.grid, moved.block.first, moved.block.rows) == (grid, 13, rows)
    fresh = Plan(trajectory, grid.stamp(13), 'waypoints', 5, None)
    fresh.first_block(grid, 13, UNSCALED)
    assert [moved.rows_at(grid, j, UNSCALED)
            for j in range(13, 13 + FIRST_BLOCK)] == [(rows, k) for k in range(FIRST_BLOCK)]
    assert np.array_equal(rows.array, fresh.block.rows.array)
    moved.shift(1, UNSCALED, False)                 # not a whole period: sampled again
    assert moved.block.grid is None
    expected = messages.sample_rows(trajectory.sample([(grid.stamp(14) - moved.start_ns) / 1e9]))
    rows, k = moved.rows_at(grid, 14, UNSCALED)
    assert rows[k] == expected[0]


def test_a_scaled_plan_is_sampled_on_its_own_clock_and_ends_in_plan_time():
    """Rows at tau(stamp) - tau(start), scaled; a new schedule or a late start samples again."""
    trajectory = build_trajectory(load_waypoint_file(HELIX))
    grid = Grid(epoch_ns=1_000_000_000, period_ns=10_000_000)
    half = SpeedSchedule.start(0.5, grid.epoch_ns)
    plan = Plan(trajectory, grid.stamp(10), 'waypoints', 5, None)
    plan.first_block(grid, 10, half)
    stamps = grid.stamps(10, FIRST_BLOCK)
    expected = trajectory.sample((stamps - plan.start_ns) / 1e9 * 0.5)
    array = plan.block.rows.array
    assert np.allclose(array[:, messages.POSITION], expected.p, rtol=0, atol=1e-12)
    assert np.allclose(array[:, messages.VELOCITY], 0.5 * expected.v, rtol=0, atol=1e-12)
    accel = messages.ROW_FIELDS.index('ax')
    assert np.allclose(array[:, accel:accel + 3], 0.25 * expected.a, rtol=0, atol=1e-12)
    assert plan.rows_at(grid, 12, half) == (plan.block.rows, 2)
    other = half.retarget(1.0, grid.stamp(11), 0.5)
    rows, k = plan.rows_at(grid, 12, other)           # another schedule: sampled again
    assert (rows, k) == (plan.block.rows, 0) and plan.block.schedule is other
    end_tick = grid.first_at(plan.start_ns + round(2 * trajectory.duration * 1e9))
    assert not plan.past_end(grid, end_tick - 1, half) and plan.past_end(grid, end_tick + 1, half)
    assert plan.end_ns < grid.stamp(end_tick - 1)     # past its unscaled end, not its own
    # Sampled up to the end, the block tells the end apart as the plan clock does.
    near = Plan(trajectory, plan.start_ns, 'waypoints', 5, None)
    near.refill(grid, end_tick - 20, half)
    assert 0 < near.block.moving < len(near.block.rows) <= 256
    for j in range(end_tick - 20, end_tick + 40):
        clock = near.times(grid.stamps(j, 1), half)[0] > trajectory.duration
        assert near.past_end(grid, j, half) == clock
    # A tick checked ahead under one schedule is checked again under a slower one.
    slower = half.retarget(0.1, grid.stamp(end_tick - 30), 0.5)
    ahead = Plan(trajectory, plan.start_ns, 'waypoints', 5, None)      # no block to tell
    assert ahead.past_end(grid, end_tick + 5, half)
    assert not ahead.past_end(grid, end_tick + 5, slower)
    plan.shift(grid.period_ns, half, with_schedule=False)
    assert plan.block.grid is None
