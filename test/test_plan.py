"""A plan as the node serves it: sampled ahead in blocks of ticks, moved on the node clock."""

from pathlib import Path

from orientation_planner.core.waypoints import build_trajectory, load_waypoint_file
from orientation_planner.ros import messages
from orientation_planner.ros.plan import Grid, Plan

HELIX = Path(__file__).resolve().parent.parent / 'config' / 'paper_helix.yaml'


def test_a_plan_moved_by_whole_ticks_keeps_its_rows():
    """A plan that missed its tick starts later without sampling its first block again."""
    trajectory = build_trajectory(load_waypoint_file(HELIX))
    grid = Grid(epoch_ns=1_000_000_000, period_ns=1_000_000)
    moved = Plan(trajectory, grid.stamp(10), 'waypoints', 5, None)
    moved.first_block(grid, 10)
    rows = moved.block.rows
    moved.shift(3 * grid.period_ns)
    assert (moved.block.grid, moved.block.first, moved.block.rows) == (grid, 13, rows)
    fresh = Plan(trajectory, grid.stamp(13), 'waypoints', 5, None)
    fresh.first_block(grid, 13)
    assert [moved.rows_at(grid, j) for j in range(13, 29)] == [(rows, k) for k in range(16)]
    assert rows == fresh.block.rows
    moved.shift(1)                                  # not a whole period: sampled again
    assert moved.block.grid is None
    expected = messages.sample_rows(trajectory.sample([(grid.stamp(14) - moved.start_ns) / 1e9]))
    rows, k = moved.rows_at(grid, 14)
    assert rows[k] == expected[0]
