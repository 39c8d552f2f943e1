"""
The replanning rule: when a new plan starts, from which state, through which knots.

The node applies it to every input it takes and ``orientation-planner verify`` applies it again
to the inputs of a log: the same input, parameters and served state give the same plan. Times
here are int nanoseconds of the node clock, as the inputs' stamps are.

The rule (design.md, "Timing rule", as ros2_control's joint_trajectory_controller does): a
plan's knots are its waypoints at their stamps. With ``replan: continuous`` and a plan being
served, the new plan takes over at the next tick S (the node's planning lead included), and the
commanded state at the switch is its first knot: it replaces waypoint 0 when waypoint 0 lies at
the switch (less than one tick period after S, or before it), and is added before it when
waypoint 0 lies later, so that the motion sets off at S and reaches waypoint 0 at its stamp.
With nothing served, or ``replan: restart``, the plan starts at waypoint 0 (at its stamp, or at
S if that is later); until then the node serves what it had. Waypoint 0's stamp: a Path's first
pose stamp; a PoseArray's header stamp; a MultiDOFJointTrajectory's header stamp plus its first
``time_from_start`` (as a controller reaches its first point), its knots measured from there. A
zero stamp is the next tick S.
"""

from dataclasses import dataclass, replace
import math
from typing import Callable, NamedTuple, Sequence

import numpy as np

from . import quaternion as quat
from .config import Config
from ..errors import clip, PlanningError
from .kernels import first_duplicate, RowFigures
from .timing import NS
from .trajectory import PoseTrajectory, StartState, tick_rows, TrajectorySample
from .waypoints import build_trajectory, EndRates, validate_request, WaypointRequest


@dataclass(frozen=True, slots=True)
class Waypoints:
    """
    Waypoints as received.

    stamp_ns: header stamp; frame_id: header frame; positions (n, 3) m; orientations (n, 4)
    wxyz, as sent (not normalised); pose_stamps_ns (n,) int and pose_frames (n,) str for a
    Path, None for a PoseArray. A MultiDOFJointTrajectory gives ``knot_times`` (n,) s from the
    stamp (its ``time_from_start``) and the motion given on its first and last point,
    ``start_rates`` and ``end_rates`` (None: at rest).
    """

    stamp_ns: int
    frame_id: str
    positions: np.ndarray
    orientations: np.ndarray
    pose_stamps_ns: np.ndarray | None = None
    pose_frames: tuple[str, ...] | None = None
    knot_times: np.ndarray | None = None
    start_rates: EndRates | None = None
    end_rates: EndRates | None = None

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

    def rows(self, times: np.ndarray) -> np.ndarray:
        """Return the pose at rest at ``times`` (n,) s as rows, as PoseTrajectory.rows does."""
        return self.sample(times).rows()

    def tick_rows(self, knots: bool, first_ns: int, period_ns: int,
                  count: int) -> tuple[np.ndarray, RowFigures]:
        """Sample ticks as PoseTrajectory.tick_rows does; a Hold has no knots to add."""
        return tick_rows(self, False, first_ns, period_ns, count)


#: What the node serves and verify samples: a planned trajectory or the initial pose held.
Trajectory = PoseTrajectory | Hold


class DeferredTrajectory(NamedTuple):
    """
    A trajectory of ``duration`` s that ``build()`` makes when it is first used.

    The direct path (ros/direct.py) hands its plan over with one: the objects around its solve
    are built after the switch, not before it (ros/plan.py's Plan builds it on first use).
    """

    duration: float
    build: Callable[[], PoseTrajectory]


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
        return cls(float(np.linalg.norm(after.position - before.position)),
                   _angle(before.orientation.tolist(), after.orientation.tolist()),
                   float(np.linalg.norm(after.velocity - before.velocity)),
                   float(np.linalg.norm(after.omega - before.omega)))


def _angle(a: Sequence[float], b: Sequence[float]) -> float:
    """Return the rotation angle from unit quaternion ``a`` to ``b`` (4 floats, wxyz), rad."""
    # conj(a) b (eq. 7) in scalars: a replan computes it once or twice, numpy calls cost more.
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    w = aw * bw + ax * bx + ay * by + az * bz
    x = aw * bx - bw * ax - (ay * bz - az * by)
    y = aw * by - bw * ay - (az * bx - ax * bz)
    z = aw * bz - bw * az - (ax * by - ay * bx)
    return 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w))


class StartOffset(NamedTuple):
    """
    A waypoint 0 that the commanded state replaced: how far it was from that state.

    position m (None: the position path does not go through the waypoints' positions, the
    helix), orientation rad; ``far``: beyond ``start_tolerance.position`` or ``.orientation``,
    the first pose sent was not where the robot is (the plan is taken all the same).
    """

    position: float | None
    orientation: float
    far: bool

    @classmethod
    def of(cls, request: WaypointRequest, state: StartState, config: Config) -> 'StartOffset':
        """Return the offset of ``request``'s (validated) waypoint 0 from ``state``."""
        position = (None if request.positions is None
                    or request.options.position_path == 'helix'
                    else request.positions[0].tolist())
        return cls.between(position, request.orientations[0].tolist(), state, config)

    @classmethod
    def between(cls, position: Sequence[float] | None, orientation: Sequence[float],
                state: StartState, config: Config) -> 'StartOffset':
        """
        Return the offset of waypoint 0 from ``state``.

        ``position``: waypoint 0's, 3 floats, m (None: the path does not go through it);
        ``orientation``: its unit quaternion, 4 floats wxyz.
        """
        distance = None if position is None else math.dist(position, state.position.tolist())
        angle = _angle(state.orientation.tolist(), orientation)
        far = (angle > config.start_tolerance_orientation or distance is not None
               and distance > config.start_tolerance_position)
        return cls(distance, angle, far)

    def describe(self) -> str:
        """Say how far waypoint 0 was from the commanded pose that replaced it."""
        where = '' if self.position is None else f'{self.position:.3g} m and '
        return (f'waypoint 0 was {where}{self.orientation:.3g} rad from the commanded pose '
                'that replaced it: the plan starts where the robot is, not at the first pose '
                'sent')


@dataclass(frozen=True, slots=True)
class Replan:
    """
    An input planned: its trajectory, the instant it starts at and a note for the log.

    ``trajectory``: deferred by the direct path only; ``start_state``: the commanded state it
    continues (``replan: continuous``), else None; ``start_offset``: how far waypoint 0 was
    from it when it replaced waypoint 0, else None.
    """

    trajectory: PoseTrajectory | DeferredTrajectory
    start_ns: int
    note: str
    start_state: StartState | None
    start_offset: StartOffset | None


def _duplicate(waypoints: Waypoints, times: np.ndarray) -> int | None:
    """Index k of the first waypoint equal to waypoint k - 1 (timed inputs: at the same time)."""
    timed = waypoints.pose_stamps_ns is not None or waypoints.knot_times is not None
    return first_duplicate(waypoints.positions, waypoints.orientations,
                           times if timed else None)


def plan_input(config: Config, waypoints: Waypoints, now_ns: int, next_tick_ns: int,
               commanded_state: Callable[[int], StartState] | None,
               check_knots: bool = True) -> Replan:
    """
    Check and plan one input as the node does -> Replan.

    ``waypoints`` as received at ``now_ns``; ``next_tick_ns`` is the first tick S the plan can
    start at. ``commanded_state(stamp_ns)`` gives the state of the plan being served (None:
    nothing served). With ``replan: continuous`` and a plan served, the plan starts at S from
    the commanded state, added as a knot before a waypoint 0 that lies a tick period or more
    after S (at its stamp), else in place of waypoint 0 (module docstring). Otherwise it starts
    at S or at waypoint 0's later stamp, from waypoint 0. PlanningError names what is wrong
    with a bad input. ``check_knots``: see build_trajectory.
    """
    # ros/direct.py admits PoseArrays by these same rules: a rule added here goes there too.
    frames = {waypoints.frame_id, *(waypoints.pose_frames or ())} - {'', config.frame_id}
    if frames:
        raise PlanningError(f'frame_id: {clip(repr(sorted(frames)[0]))} is not the planner '
                            f'frame {clip(repr(config.frame_id))} (no tf lookups)')
    n = len(waypoints)
    if waypoints.pose_stamps_ns is not None:            # Path: the stamps are the knots
        stamps = waypoints.pose_stamps_ns
        requested = int(stamps[0]) if n else 0
        times = (stamps - requested) / NS
    elif waypoints.knot_times is not None:              # MultiDOFJointTrajectory
        first = float(waypoints.knot_times[0]) if n else 0.0    # waypoint 0 this long after
        requested = (waypoints.stamp_ns or next_tick_ns) + round(first * NS)
        times = waypoints.knot_times - first
    else:                                               # PoseArray
        requested = waypoints.stamp_ns
        times = (np.array(config.waypoint_times) if len(config.waypoint_times) == n
                 else config.segment_duration * np.arange(n))
    requested = requested or next_tick_ns               # zero: the next tick
    duplicate = _duplicate(waypoints, times) if n > 1 else None
    if duplicate is not None:
        raise PlanningError(f'waypoint {duplicate}: duplicates waypoint {duplicate - 1}')
    request = validate_request(WaypointRequest(
        times, waypoints.orientations, waypoints.positions, config.frame_id,
        config.options, start_rates=waypoints.start_rates, end_rates=waypoints.end_rates),
        config.max_waypoints)
    if times[-1] > config.max_knot_time:
        raise PlanningError(f'waypoint {n - 1}: t = {times[-1]:g} s exceeds max_knot_time '
                            f'= {config.max_knot_time:g} s')
    if requested - now_ns > config.max_start_delay * NS:
        what = ('header.stamp + time_from_start' if waypoints.knot_times is not None
                else 'header.stamp')
        raise PlanningError(f'{what}: start {(requested - now_ns) / NS:g} s in the future '
                            f'exceeds max_start_delay = {config.max_start_delay:g} s')
    continuing = commanded_state is not None and config.replan == 'continuous'
    start, lead, note = start_rule(config, requested, next_tick_ns, continuing)
    previous = commanded_state(start) if continuing else None
    offset = None
    if lead is not None:    # the commanded state at the switch is added before waypoint 0
        trajectory = build_trajectory(_after_state(request, previous, lead), previous,
                                      check_knots)
    else:
        if previous is not None:
            offset = StartOffset.of(request, previous, config)
        trajectory = build_trajectory(request, previous, check_knots)
    for warning in request.warnings:
        note += f'; {warning}'
    return Replan(trajectory, start, note, previous, offset)


class Start(NamedTuple):
    """
    When a plan starts, and how.

    ``start_ns`` on the node clock; ``lead``: s from its start to waypoint 0 when the commanded
    state is added before waypoint 0, None when it replaces it (or nothing is continued);
    ``note`` for the log.
    """

    start_ns: int
    lead: float | None
    note: str


def start_rule(config: Config, requested_ns: int, next_tick_ns: int, continuing: bool) -> Start:
    """
    Apply the module docstring's rule to waypoint 0's stamp ``requested_ns`` -> Start.

    ``continuing``: a plan is served and ``replan`` is ``continuous``; ``next_tick_ns``: the
    first tick S the plan can start at.
    """
    start = next_tick_ns
    if continuing and requested_ns - start >= round(NS / config.rate_hz):
        lead = (requested_ns - start) / NS      # waypoint 0 lies later than the switch
        return Start(start, lead, f'; from the commanded state now, waypoint 0 at its stamp in '
                                  f'{lead:.3f} s')
    if requested_ns > start:
        return Start(requested_ns, None, '')
    if requested_ns < start:
        return Start(start, None, f'; start stamp {(start - requested_ns) / NS:.3f} s in the '
                                  'past: starting now')
    return Start(start, None, '')


def _after_state(request: WaypointRequest, state: StartState, lead: float) -> WaypointRequest:
    """Return ``request`` with ``state``'s pose as knot 0 at t = 0, its waypoints ``lead`` s on."""
    positions = (None if request.positions is None
                 else np.vstack([state.position, request.positions]))
    return replace(request, times=np.concatenate([[0.0], lead + request.times]),
                   orientations=np.vstack([state.orientation, request.orientations]),
                   positions=positions)
