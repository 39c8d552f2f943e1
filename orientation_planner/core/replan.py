"""
The replanning rule: when a new plan starts, from which state, through which knots.

The node applies it to every input it takes and ``orientation-planner verify`` applies it again
to the inputs of a log: the same input, parameters and served state give the same plan. Times
here are int nanoseconds of the node clock, as the inputs' stamps are.
"""

from dataclasses import dataclass
import math
from typing import Callable

import numpy as np

from . import quaternion as quat
from .config import Config
from ..errors import clip, PlanningError
from .kernels import first_duplicate
from .timing import NS
from .trajectory import PoseTrajectory, StartState, TrajectorySample
from .waypoints import build_trajectory, validate_request, WaypointRequest


@dataclass(frozen=True, slots=True)
class Waypoints:
    """
    Waypoints as received.

    stamp_ns: header stamp; frame_id: header frame; positions (n, 3) m; orientations (n, 4)
    wxyz, as sent (not normalised); pose_stamps_ns (n,) int and pose_frames (n,) str for a
    Path, None for a PoseArray.
    """

    stamp_ns: int
    frame_id: str
    positions: np.ndarray
    orientations: np.ndarray
    pose_stamps_ns: np.ndarray | None = None
    pose_frames: tuple[str, ...] | None = None

    def __len__(self) -> int:
        """Return the number of waypoints n."""
        return len(self.positions)


class Hold:
    """A pose held at rest (``initial_pose``), sampled as a trajectory of duration 0."""

    __slots__ = ('_pose',)
    duration = 0.0
    time_scale = 1.0
    knot_times = None

    def __init__(self, position: np.ndarray, orientation: np.ndarray) -> None:
        """Hold ``position`` (3,) m and the unit quaternion ``orientation`` (4,) wxyz."""
        self._pose = np.concatenate([position, orientation])

    def sample(self, times) -> TrajectorySample:
        """Return the pose at rest at ``times`` (float or (n,) s) as a TrajectorySample."""
        t = np.atleast_1d(np.asarray(times, dtype=float))
        pose, zeros = np.tile(self._pose, (len(t), 1)), np.zeros((len(t), 3))
        return TrajectorySample(t, pose[:, :3], zeros, zeros, pose[:, 3:], zeros, zeros)


#: What the node serves and verify samples: a planned trajectory or the initial pose held.
Trajectory = PoseTrajectory | Hold


def initial_hold(config: Config) -> Hold | None:
    """Return the Hold of ``config.initial_pose`` (x y z qx qy qz qw), or None without one."""
    if not config.initial_pose:
        return None
    pose = np.asarray(config.initial_pose, dtype=float)
    return Hold(pose[:3], quat.normalize(quat.from_xyzw(pose[3:])))


@dataclass(frozen=True, slots=True)
class Continuity:
    """Jumps of the commanded state across a switch: m, rad, m/s, rad/s."""

    position: float
    orientation: float
    velocity: float
    omega: float

    @classmethod
    def between(cls, before: StartState, after: StartState) -> 'Continuity':
        """Return the jumps from ``before`` to ``after``."""
        turn = quat.multiply(quat.conjugate(before.orientation), after.orientation)
        return cls(float(np.linalg.norm(after.position - before.position)),
                   2.0 * math.atan2(float(np.linalg.norm(turn[1:])), abs(turn[0])),
                   float(np.linalg.norm(after.velocity - before.velocity)),
                   float(np.linalg.norm(after.omega - before.omega)))


@dataclass(frozen=True, slots=True)
class Replan:
    """
    An input planned: its trajectory, the instant it starts at and a note for the log.

    ``start_state``: the commanded state it continues (``replan: continuous``), else None.
    """

    trajectory: PoseTrajectory
    start_ns: int
    note: str
    start_state: StartState | None


def _duplicate(waypoints: Waypoints, times: np.ndarray) -> int | None:
    """Index k of the first waypoint equal to waypoint k - 1 (a Path: at the same stamp)."""
    return first_duplicate(waypoints.positions, waypoints.orientations,
                           times if waypoints.pose_stamps_ns is not None else None)


def plan_input(config: Config, waypoints: Waypoints, now_ns: int, next_tick_ns: int,
               commanded_state: Callable[[int], StartState] | None,
               check_knots: bool = True) -> Replan:
    """
    Check and plan one input as the node does -> Replan.

    ``waypoints`` as received at ``now_ns``; the plan starts at the next tick ``next_tick_ns``
    or at a later requested stamp. ``commanded_state(start_ns)`` gives the state of the plan
    being served (None: nothing served); with ``replan: continuous`` the new plan starts from
    it. PlanningError names what is wrong with a bad input. ``check_knots``: see
    build_trajectory.
    """
    frames = {waypoints.frame_id, *(waypoints.pose_frames or ())} - {'', config.frame_id}
    if frames:
        raise PlanningError(f'frame_id: {clip(repr(sorted(frames)[0]))} is not the planner '
                            f'frame {clip(repr(config.frame_id))} (no tf lookups)')
    n = len(waypoints)
    if waypoints.pose_stamps_ns is not None:            # Path: the stamps are the knots
        stamps = waypoints.pose_stamps_ns
        requested = int(stamps[0]) if n else 0
        times = (stamps - requested) / NS
    else:                                               # PoseArray
        requested = waypoints.stamp_ns
        times = (np.array(config.waypoint_times) if len(config.waypoint_times) == n
                 else config.segment_duration * np.arange(n))
    duplicate = _duplicate(waypoints, times) if n > 1 else None
    if duplicate is not None:
        raise PlanningError(f'waypoint {duplicate}: duplicates waypoint {duplicate - 1}')
    request = validate_request(WaypointRequest(
        times, waypoints.orientations, waypoints.positions, config.frame_id,
        config.options), config.max_waypoints)
    if times[-1] > config.max_knot_time:
        raise PlanningError(f'waypoint {n - 1}: t = {times[-1]:g} s exceeds max_knot_time '
                            f'= {config.max_knot_time:g} s')
    if requested - now_ns > config.max_start_delay * NS:
        raise PlanningError(f'header.stamp: start {(requested - now_ns) / NS:g} s in the '
                            f'future exceeds max_start_delay = {config.max_start_delay:g} s')
    start = next_tick_ns
    note = ''
    if requested > start:
        start = requested
    elif requested:
        note = f'; start stamp {(start - requested) / NS:.3f} s in the past: starting now'
    previous = (commanded_state(start) if commanded_state is not None
                and config.replan == 'continuous' else None)
    trajectory = build_trajectory(request, previous, check_knots)
    for warning in request.warnings:
        note += f'; {warning}'
    return Replan(trajectory, start, note, previous)
