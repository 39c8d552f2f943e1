"""
The node's commonest input planned in one compiled call: a PoseArray on the default plan.

A replan in a robot graph comes cold, and cold, each Python and numpy call of the general path
(``core.replan.plan_input``, then ``Plan.first_block``) costs ten times its warm time
(bench/results/cold.md). ``plan`` takes a PoseArray in plain CDR of this machine's byte order,
planned on the default plan (``spline`` position path and orientation, no limits, no speed
scaling, its waypoints ``segment_duration`` apart), from its bytes to its first block of ticks
in one call of ``kernels.pose_plan``, and builds around the result the Plan that path builds
(``Replanner.plan``): the trajectory's objects after it is handed over (a DeferredTrajectory),
the rest before.
It admits an input by the rules of ``core.replan.plan_input`` (frames, counts, knot
times, start delay: a rule added there must be added here) and starts it by the same
``start_rule``. Any other input, and any that the call finds wrong, it leaves to the general
path (None), which plans it or names what is wrong; the only error it raises itself is the
norm guard's (``PoseSpline.from_solve``), the general path's same message. The two give the
same plan bit for bit: the same knots, spline, first block, start state, offset, note and
error (test/test_direct.py).
"""

from typing import NamedTuple

from ..core import kernels
from ..core.config import Config
from ..core.orientation import DEFAULT_MIN_NORM, guard_settled, NORM_RESOLUTION
from ..core.pose_spline import PoseSpline
from ..core.replan import DeferredTrajectory, NS, start_rule, StartOffset
from ..core.trajectory import Limits, PoseTrajectory, StartState
from ..core.waypoints import CHECK_BOUNDS, is_moving
from .plan import FIRST_BLOCK, Origin, Plan, state_at_switch, tick_count
from .ticker import Basis

POSE_BYTES = 7 * 8          # a Pose in CDR: position and orientation, 7 float64


class DirectPlan(NamedTuple):
    """
    A PoseArray planned in one call: its Plan (first block taken) and the note for the log.

    ``buffers``: those it filled (``Replanner.prepare`` allocates the next ones of their
    sizes). A NamedTuple: made on the replan's path, where a frozen dataclass's fields cost
    more.
    """

    plan: Plan
    note: str
    buffers: kernels.PlanBuffers


def _planner_frame(data: bytes, header: kernels.PoseArrayHeader, config: Config) -> bool:
    """Tell whether the frame_id's bytes are the planner frame's (UTF-8, as the reader decodes)."""
    try:
        frame = config.frame_id.encode('utf-8')
    except UnicodeEncodeError:              # no bytes decode to it: the general path says so
        return False
    return data[header.frame_start:header.frame_start + header.frame_length] == frame


def plan(config: Config, source: str, data: bytes, now_ns: int, basis: Basis, origin: Origin,
         buffers: kernels.PlanBuffers | None = None,
         header: kernels.PoseArrayHeader | None = None) -> DirectPlan | None:
    """
    Plan a PoseArray's CDR bytes received at ``now_ns`` on ``source`` from ``basis`` -> DirectPlan.

    ``origin``: the Plan's; ``buffers``: arrays allocated ahead for it (``Replanner.prepare``),
    used if their sizes are its; ``header``: ``pose_array_header(data)`` if read already.
    None: the general path plans it (another kind of plan, another encoding, or anything that
    path would refuse or plan otherwise, such as a served state not sampled yet). PlanningError
    where the norm guard refuses the spline, as the general path does.
    """
    options = config.options
    if (kernels.COMPILED is None or options.position_path != 'spline'
            or options.orientation_method != 'spline' or options.limits.active
            or basis.schedule.scaled):
        return None
    if header is None:
        header = kernels.pose_array_header(data)
    if header is None or header.frame_length and not _planner_frame(data, header, config):
        return None
    n, step = header.count, config.segment_duration
    if (n < 2 or n > config.max_waypoints or len(data) - header.offset < POSE_BYTES * n
            or len(config.waypoint_times) == n or step * (n - 1) > config.max_knot_time):
        return None
    requested = header.stamp_ns or basis.next_tick_ns
    if requested - now_ns > config.max_start_delay * NS:
        return None
    served, grid = basis.served, basis.grid
    continuing = served is not None and config.replan == 'continuous'
    start, lead, note = start_rule(config, requested, basis.next_tick_ns, continuing)
    row = None if not continuing else served.state_row(grid, start, basis.schedule)
    if continuing and row is None:
        return None
    duration = step * (n - 1) if lead is None else lead + step * (n - 1)
    first = grid.first_at(start)
    count = tick_count(start + round(duration * NS), grid, first, FIRST_BLOCK)
    solved = kernels.pose_plan(data, header, step, lead, row, CHECK_BOUNDS, options.shortest_path,
                               DEFAULT_MIN_NORM, NORM_RESOLUTION, grid.stamp(first) - start,
                               grid.period_ns, count, buffers)
    if solved is None:
        return None
    state = None if solved.state is None else StartState(*solved.state)
    trajectory = DeferredTrajectory(solved.duration,
                                    lambda: _trajectory(solved, options.limits, state))
    if not guard_settled(solved, DEFAULT_MIN_NORM):
        trajectory = trajectory.build()     # the norm guard refines its bounds, or refuses, now
    offset = None
    if state is not None and lead is None:      # its pose replaced waypoint 0
        offset = StartOffset.between(solved.position, solved.orientation, state, config)
    made = Plan(trajectory, start, source, n,
                state_at_switch(state, served, grid, start, basis.schedule), origin, offset)
    made.take_block(grid, first, solved.buffers.rows, solved.buffers.knots, solved.figures,
                    basis.schedule, count)
    return DirectPlan(made, note, solved.buffers)


def _trajectory(solved: kernels.PosePlan, limits: Limits,
                state: StartState | None) -> PoseTrajectory:
    """Return the trajectory of ``pose_plan``'s solve, as the general path builds it."""
    b = solved.buffers
    joint = PoseSpline.from_solve(b.times, b.times, b.points, solved.solve, b.slopes[:7],
                                  b.slopes[7:])
    return PoseTrajectory(None, None, limits=limits, knot_times=b.times, joint=joint,
                          start_rate=1.0 if is_moving(state) else None)
