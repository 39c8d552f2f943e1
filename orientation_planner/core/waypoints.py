"""
Waypoint files and requests: parse, validate, build a PoseTrajectory.

A request is timed orientations (and positions) plus the planning options. Files are YAML in the
format of the README; the node builds requests from PoseArray and Path messages. Every rejection
is a PlanningError whose message names the waypoint index, the field and the value.
"""

from dataclasses import dataclass, field
import math
from os import PathLike
from typing import Sequence

import numpy as np
import yaml

from . import quaternion as quat
from .chain import Chain
from .kernels import check_waypoints
from ..errors import clip, format_numbers, PlanningError
from .orientation import align_signs, PiecewisePointToPoint, PiecewiseSlerp, QuaternionSpline
from .pose_spline import PoseSpline
from .position import ArcPath, HelixPath, HoldPath, PiecewiseLinePath, SplinePath
from .timing import check_law
from .trajectory import LIMIT_MAGNITUDES, Limits, PoseTrajectory, StartState, TrajectorySample

ORIENTATION_METHODS = ('spline', 'point_to_point', 'slerp')
POSITION_PATHS = ('spline', 'line', 'arc', 'helix', 'hold')
ORIENTATION_FORMS = ('wxyz', 'xyzw', 'matrix', 'rpy', 'euler_zxz')
#: Norm deviation from 1 below which a quaternion is taken as unit without a warning.
SILENT_NORM_DEVIATION = 1e-6
#: Bounds that keep every number of a plan finite: |t| s, the smallest step between knots s,
#: and |position| m (splines square the steps and multiply coordinates).
MAX_TIME = 1e9
MIN_KNOT_INTERVAL = 0.5e-9          # a ROS stamp's 1 ns step passes, with rounding
MAX_COORDINATE = 1e9
MAX_HELIX_RATE = 1e6                # rad/s and rad
#: The one-pass check's bounds (kernels.check_waypoints), as validate_request checks a request.
CHECK_BOUNDS = (MAX_TIME, MIN_KNOT_INTERVAL, SILENT_NORM_DEVIATION, MAX_COORDINATE)
#: Largest deviation of a given rotation matrix from orthonormal (4-digit matrices as the paper's).
MATRIX_TOLERANCE = 1e-3
#: Plannings of a replan with optimal retiming whose moving start the limits cannot keep (see
#: build_trajectory).
START_RATE_ROUNDS = 3


@dataclass(frozen=True)
class HelixOptions:
    """r(t) = center + [R cos(w t + phase), R sin(w t + phase), v t] (the paper's section 4)."""

    center: tuple = (0.0, 0.0, 0.0)
    radius: float = 0.5
    angular_rate: float = math.pi
    climb_rate: float = 0.2
    phase: float = 0.0

    def __post_init__(self):
        for name, bound in (('radius', MAX_COORDINATE), ('angular_rate', MAX_HELIX_RATE),
                            ('climb_rate', MAX_COORDINATE), ('phase', MAX_HELIX_RATE)):
            value = getattr(self, name)
            if not abs(value) <= bound:
                raise PlanningError(f'position.helix.{name}: must be finite and within '
                                    f'+-{bound:g}, got {value!r}')


@dataclass(frozen=True)
class ArcOptions:
    """An arc from the first to the last waypoint position, around ``center`` or via ``via``."""

    center: tuple | None = None
    via: tuple | None = None


@dataclass(frozen=True)
class PlanOptions:
    """How to plan: orientation method, timing law, sign choice, position path, limits."""

    orientation_method: str = 'spline'
    timing_law: str = 'cubic'
    shortest_path: bool = True
    position_path: str = 'spline'
    helix: HelixOptions = field(default_factory=HelixOptions)
    arc: ArcOptions = field(default_factory=ArcOptions)
    limits: Limits = field(default_factory=Limits)

    def __post_init__(self):
        check_choice('orientation.method', self.orientation_method, ORIENTATION_METHODS)
        check_choice('position.path', self.position_path, POSITION_PATHS)
        check_law(self.timing_law)


@dataclass(frozen=True, slots=True)
class EndRates:
    """The motion at one end of a request: velocity (3,) m/s, omega (3,) rad/s (fixed frame)."""

    velocity: np.ndarray
    omega: np.ndarray

    def moving(self) -> bool:
        """Tell whether either rate is nonzero."""
        return bool(self.velocity.any() or self.omega.any())


@dataclass(frozen=True)
class WaypointRequest:
    """
    Timed waypoints: times (n,) s, orientations (n, 4) wxyz, positions (n, 3) m or None.

    ``warnings`` lists what validation repaired (e.g. quaternions normalised); ``file_options``
    the planning options a waypoint file set, as (dotted key, value) pairs. ``start_rates`` and
    ``end_rates``: the motion at the first and the last waypoint (None: at rest); a commanded
    start state (replanning, see build_trajectory) takes the place of ``start_rates``.
    ``checked``: made by :func:`validate_request` (float arrays, finite, increasing times, unit
    quaternions), so planning does not check the waypoints again.
    """

    times: np.ndarray
    orientations: np.ndarray
    positions: np.ndarray | None = None
    frame_id: str = 'world'
    options: PlanOptions = field(default_factory=PlanOptions)
    warnings: tuple = ()
    file_options: tuple = ()
    start_rates: EndRates | None = None
    end_rates: EndRates | None = None
    checked: bool = False


def check_choice(name: str, value: object, allowed: Sequence[str]) -> None:
    """Raise PlanningError naming ``name`` and ``value`` unless ``value`` is one of ``allowed``."""
    if value not in allowed:
        raise PlanningError(f'{name}: must be one of {", ".join(allowed)}, '
                            f'got {clip(repr(value))}')


def validate_request(request: WaypointRequest, max_waypoints: int | None = None
                     ) -> WaypointRequest:
    """
    Check a request and return it with unit quaternions and float arrays.

    Rejects (PlanningError): fewer than 2 waypoints, more than ``max_waypoints``, non-finite or
    non-increasing times, non-finite or zero quaternions, norms further than
    quaternion.UNIT_NORM_TOLERANCE from 1, non-finite positions, end rates that are not finite
    or that the options cannot plan (see _check_rates). Normalises quaternions whose norm is off
    by more than SILENT_NORM_DEVIATION and says so in ``warnings``.
    """
    times = np.asarray(request.times, dtype=float)
    quats = np.asarray(request.orientations, dtype=float)
    n = len(times)
    if times.ndim != 1 or quats.shape != (n, 4):
        raise PlanningError(f'waypoints: need times (n,) and orientations (n, 4), got '
                            f'{times.shape} and {quats.shape}')
    if n < 2:
        raise PlanningError(f'waypoints: need at least 2 waypoints with orientations, got {n}')
    if max_waypoints is not None and n > max_waypoints:
        raise PlanningError(f'waypoints: {n} waypoints exceed max_waypoints = {max_waypoints}')
    positions = None if request.positions is None else np.asarray(request.positions, float)
    warnings = tuple(request.warnings)
    shaped = positions is None or positions.shape == (n, 3)
    check = check_waypoints(times, quats, positions if shaped else None, CHECK_BOUNDS)
    if not (check.ok and shaped):
        warnings += tuple(_scan(times, quats, check.norms, positions))
    _check_rates(request, n)
    # The fields in order (dataclasses.replace costs a planning more than the checks above).
    return WaypointRequest(times, check.unit, positions, request.frame_id,
                           request.options, warnings, request.file_options, request.start_rates,
                           request.end_rates, checked=True)


def _scan(times, quats, norms, positions):
    """
    Find what is wrong with a request that failed validate_request's one-pass check.

    Vectorised; the loops run only from the first offending waypoint on, so the message (and the
    waypoint it names) is that of a waypoint-by-waypoint scan. Returns the warnings of norms
    that are off by more than SILENT_NORM_DEVIATION but acceptable.
    """
    n = len(times)
    bad_time = ~(np.abs(times) <= MAX_TIME)
    bad_time[1:] |= ~(times[1:] - times[:-1] >= MIN_KNOT_INTERVAL)
    for k in np.flatnonzero(bad_time)[:1]:
        if not np.abs(times[k]) <= MAX_TIME:
            raise PlanningError(f'waypoint {k}: t must be finite and within +-{MAX_TIME:g} s, '
                                f'got {times[k]!r}')
        if times[k] <= times[k - 1]:
            raise PlanningError(f'waypoint {k}: t must increase, got {times[k]:g} after '
                                f'{times[k - 1]:g}')
        raise PlanningError(f'waypoint {k}: t = {times[k]!r} is only {times[k] - times[k - 1]:.3g}'
                            f' s after the previous waypoint (at least {MIN_KNOT_INTERVAL:g} s)')
    warnings = []
    deviations = np.abs(norms - 1.0)
    suspect = (~np.all(np.isfinite(quats), axis=1) | (norms == 0)
               | ~(deviations <= SILENT_NORM_DEVIATION))
    for k in np.flatnonzero(suspect):
        if not np.all(np.isfinite(quats[k])):
            raise PlanningError(f'waypoint {k}: orientation must be finite, got '
                                f'{format_numbers(quats[k])}')
        if norms[k] == 0:
            raise PlanningError(f'waypoint {k}: orientation is the zero quaternion')
        deviation = deviations[k]
        if deviation > quat.UNIT_NORM_TOLERANCE:
            raise PlanningError(f'waypoint {k}: orientation norm {norms[k]:.6g} is not 1 (wxyz '
                                f'{format_numbers(quats[k])}); give a unit quaternion')
        if deviation > SILENT_NORM_DEVIATION:
            warnings.append(f'waypoint {k}: orientation norm {norms[k]:.6g} normalised to 1')
    if positions is not None:
        if positions.shape != (n, 3):
            raise PlanningError(f'waypoints: positions must have shape ({n}, 3), got '
                                f'{positions.shape}')
        bad = ~np.all(np.abs(positions) <= MAX_COORDINATE, axis=1)
        if np.any(bad):
            k = int(np.argmax(bad))
            raise PlanningError(f'waypoint {k}: position must be finite and within '
                                f'+-{MAX_COORDINATE:g} m, got {format_numbers(positions[k])}')
    return warnings


def _check_rates(request, n):
    """
    Refuse end rates that are not finite, or that the position path or orientation cannot plan.

    The ``spline`` and ``line`` paths and the ``spline`` and ``point_to_point`` orientations
    take any; ``arc``, ``helix`` and ``hold`` make their own velocities and ``slerp`` its own
    omega, so these take zero only.
    """
    options = request.options
    for k, rates in ((0, request.start_rates), (n - 1, request.end_rates)):
        if rates is None:
            continue
        for name, value in (('velocity', rates.velocity), ('omega', rates.omega)):
            value = np.asarray(value, dtype=float)
            if value.shape != (3,) or not np.all(np.abs(value) <= MAX_COORDINATE):
                raise PlanningError(f'waypoint {k}: {name} must be 3 finite numbers within '
                                    f'+-{MAX_COORDINATE:g}, got {format_numbers(value)}')
        if np.any(rates.velocity) and options.position_path not in ('spline', 'line'):
            raise PlanningError(f'waypoint {k}: velocity {format_numbers(rates.velocity)}: '
                                f'position path {options.position_path!r} makes its own '
                                'velocities (spline and line take given ones)')
        if np.any(rates.omega) and options.orientation_method == 'slerp':
            raise PlanningError(f'waypoint {k}: omega {format_numbers(rates.omega)}: '
                                "orientation method 'slerp' makes its own omega (spline and "
                                'point_to_point take given ones)')


# --- files -----------------------------------------------------------------------------------

_TOP_KEYS = {'frame_id', 'orientation', 'position', 'limits', 'waypoints'}
_WAYPOINT_KEYS = {'t', 'position', 'orientation'}


def _mapping(value, where, allowed):
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise PlanningError(f'{where}: must be a mapping, got {type(value).__name__} '
                            f'{clip(repr(value))}')
    unknown = [k for k in value if k not in allowed]
    if unknown:
        raise PlanningError(f'{where}: unknown key {clip(repr(unknown[0]))}; expected one of '
                            f'{", ".join(sorted(allowed))}')
    return value


def _numbers(value, where, shape):
    try:
        out = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError, RecursionError):
        raise PlanningError(f'{where}: must be numbers of shape {shape}, got '
                            f'{clip(repr(value))}') from None
    if out.shape != shape:
        raise PlanningError(f'{where}: must have shape {shape}, got {clip(repr(value))}')
    if not np.all(np.isfinite(out)):
        raise PlanningError(f'{where}: must be finite, got {format_numbers(out)}')
    return out


def _number(value, where):
    if isinstance(value, bool):
        raise PlanningError(f'{where}: must be a number, got {clip(repr(value))}')
    return float(_numbers(value, where, ()))


def _flag(value, where):
    if not isinstance(value, bool):
        raise PlanningError(f'{where}: must be true or false, got {clip(repr(value))}')
    return value


def _waypoint_orientation(spec, where):
    """One orientation given as exactly one of ORIENTATION_FORMS -> wxyz (4,), maybe not unit."""
    spec = _mapping(spec, where, set(ORIENTATION_FORMS))
    if len(spec) != 1:
        raise PlanningError(f'{where}: give exactly one of {", ".join(ORIENTATION_FORMS)}, got '
                            f'{sorted(spec) or "none"}')
    (form, value), = spec.items()
    where = f'{where}.{form}'
    if form == 'wxyz':
        return _numbers(value, where, (4,))
    if form == 'xyzw':
        return quat.from_xyzw(_numbers(value, where, (4,)))
    if form == 'matrix':
        matrix = _numbers(value, where, (3, 3))
        error = np.abs(matrix @ matrix.T - np.eye(3)).max()
        if error > MATRIX_TOLERANCE or np.linalg.det(matrix) < 0:
            raise PlanningError(f'{where}: not a rotation matrix (|R R^T - I| = {error:.3g}, '
                                f'det = {np.linalg.det(matrix):.3g})')
        return quat.from_matrix(matrix)
    if form == 'rpy':
        return quat.from_rpy(_numbers(value, where, (3,)))
    return quat.from_euler_zxz(_numbers(value, where, (3,)))


def _options(document):
    orientation = _mapping(document.get('orientation'), 'orientation',
                           {'method', 'timing_law', 'shortest_path'})
    position = _mapping(document.get('position'), 'position', {'path', 'helix', 'arc'})
    helix = _mapping(position.get('helix'), 'position.helix',
                     {'center', 'radius', 'angular_rate', 'climb_rate', 'phase'})
    arc = _mapping(position.get('arc'), 'position.arc', {'center', 'via'})
    limits = _mapping(document.get('limits'), 'limits', set(Limits.__dataclass_fields__))
    defaults = PlanOptions()
    helix_options = HelixOptions(**{
        key: (tuple(_numbers(value, f'position.helix.{key}', (3,))) if key == 'center'
              else _number(value, f'position.helix.{key}')) for key, value in helix.items()})
    arc_options = ArcOptions(**{key: tuple(_numbers(value, f'position.arc.{key}', (3,)))
                                for key, value in arc.items()})
    return PlanOptions(
        orientation_method=orientation.get('method', defaults.orientation_method),
        timing_law=orientation.get('timing_law', defaults.timing_law),
        shortest_path=_flag(orientation.get('shortest_path', defaults.shortest_path),
                            'orientation.shortest_path'),
        position_path=position.get('path', defaults.position_path),
        helix=helix_options, arc=arc_options,
        limits=Limits(**{key: _number(value, f'limits.{key}') if key in LIMIT_MAGNITUDES
                         else value for key, value in limits.items()}))


def _leaves(key, value):
    """(dotted key, value) of every leaf of a nested mapping."""
    if isinstance(value, dict):
        for name, item in value.items():
            yield from _leaves(f'{key}.{name}', item)
    else:
        yield key, value


def parse_waypoints(document: object, max_waypoints: int | None = None,
                    require_positions: bool = True) -> WaypointRequest:
    """
    Validate a parsed waypoint document (a dict, as from YAML) -> WaypointRequest.

    ``require_positions`` False accepts a document without any position (positions None,
    whatever its position path: for a planner that plans positions by its own options).
    """
    document = _mapping(document, 'waypoint file', _TOP_KEYS)
    frame_id = document.get('frame_id', 'world')
    if not isinstance(frame_id, str) or not frame_id:
        raise PlanningError(f'frame_id: must be a non-empty string, got {clip(repr(frame_id))}')
    options = _options(document)
    entries = document.get('waypoints')
    if not isinstance(entries, list):
        raise PlanningError(f'waypoints: must be a list of waypoints, got {clip(repr(entries))}')
    if max_waypoints is not None and len(entries) > max_waypoints:
        raise PlanningError(f'waypoints: {len(entries)} waypoints exceed max_waypoints = '
                            f'{max_waypoints}')
    if len(entries) < 2:
        raise PlanningError(f'waypoints: need at least 2 waypoints with orientations, got '
                            f'{len(entries)}')
    times, quats, positions = [], [], []
    for k, entry in enumerate(entries):
        entry = _mapping(entry, f'waypoint {k}', _WAYPOINT_KEYS)
        if 't' not in entry or 'orientation' not in entry:
            raise PlanningError(f'waypoint {k}: needs t and orientation, got {sorted(entry)}')
        times.append(_number(entry['t'], f'waypoint {k}: t'))
        quats.append(_waypoint_orientation(entry['orientation'], f'waypoint {k}: orientation'))
        positions.append(None if entry.get('position') is None
                         else _numbers(entry['position'], f'waypoint {k}: position', (3,)))
    given = [p is not None for p in positions]
    if all(given) and positions:
        position_array = np.array(positions)
    elif options.position_path in ('helix', 'hold') and not any(given[1:]):
        position_array = None if positions[0] is None else np.repeat(
            positions[0][None], len(positions), axis=0)
    elif not require_positions and not any(given):
        position_array = None
    else:
        k = given.index(False)
        raise PlanningError(f'waypoint {k}: position missing; position path '
                            f'{options.position_path!r} needs a position at every waypoint')
    file_options = tuple(pair for key in ('orientation', 'position', 'limits')
                         if document.get(key) for pair in _leaves(key, document[key]))
    request = WaypointRequest(np.array(times), np.array(quats).reshape(-1, 4), position_array,
                              frame_id, options, file_options=file_options)
    return validate_request(request, max_waypoints)


class _WaypointLoader(yaml.SafeLoader):
    """yaml's safe loader without aliases: a few bytes of them expand to millions of nodes."""

    def compose_node(self, parent, index):
        """Refuse an alias (``*name``); compose any other node as the safe loader does."""
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(None, None, 'aliases (*name) are not accepted in '
                                              'waypoint files', event.start_mark)
        return super().compose_node(parent, index)


def load_waypoint_file(path: str | PathLike, max_waypoints: int | None = None,
                       require_positions: bool = True) -> WaypointRequest:
    """
    Read and validate a YAML waypoint file -> WaypointRequest (PlanningError on bad input).

    ``require_positions``: see parse_waypoints.
    """
    try:
        with open(path, encoding='utf-8') as stream:
            document = yaml.load(stream, Loader=_WaypointLoader)
    except OSError as error:
        raise PlanningError(f'{path}: cannot read: {error.strerror}') from None
    except UnicodeDecodeError as error:
        raise PlanningError(f'{path}: not UTF-8 text (byte {error.start})') from None
    except RecursionError:
        raise PlanningError(f'{path}: nested too deeply to be a waypoint file') from None
    except yaml.YAMLError as error:
        raise PlanningError(f'{path}: not valid YAML: {error}') from None
    try:
        return parse_waypoints(document, max_waypoints, require_positions)
    except PlanningError as error:
        raise PlanningError(f'{path}: {error}') from None


# --- building --------------------------------------------------------------------------------

def _moving(rate):
    """Tell whether an end's velocity or omega (3,), None for at rest, is nonzero."""
    return rate is not None and bool(np.any(rate))


def _orientation(options, times, quats, start_omega, end_omega):
    if options.orientation_method == 'spline':
        return QuaternionSpline(times, quats, start_omega=start_omega, end_omega=end_omega,
                                shortest_path=options.shortest_path)
    if options.orientation_method == 'slerp':
        return PiecewiseSlerp(times, quats, shortest_path=options.shortest_path)
    if options.shortest_path:
        quats = align_signs(quats)
    # Rest-to-rest laws cannot start or end turning: a two-knot spline leaves or reaches the
    # given omega, the intervals between stop at each waypoint (one pass for all of them).
    ends = [start_omega if _moving(start_omega) else None,
            end_omega if _moving(end_omega) else None]
    if all(w is None for w in ends):
        return PiecewisePointToPoint(times, quats, options.timing_law)
    if len(times) == 2:         # one spline for both ends of a single interval
        return QuaternionSpline(times, quats, *ends, shortest_path=False)
    first = 0 if ends[0] is None else 1
    last = len(times) - 1 if ends[1] is None else len(times) - 2
    segments = []
    if ends[0] is not None:
        segments.append(QuaternionSpline(times[:2], quats[:2], start_omega=ends[0],
                                         shortest_path=False))
    if last > first:
        segments.append(PiecewisePointToPoint(times[first:last + 1] - times[first],
                                              quats[first:last + 1], options.timing_law))
    if ends[1] is not None:
        segments.append(QuaternionSpline(times[-2:], quats[-2:], end_omega=ends[1],
                                         shortest_path=False))
    return Chain(segments)


def _require_positions(positions, path):
    if positions is None:
        raise PlanningError(f'waypoint 0: position missing; position path {path!r} needs a '
                            'position at every waypoint')
    return positions


def _helix(helix, times, start_state):
    """
    Build the helix path; from a start state, continue it from where the robot is.

    On the helix and moving along it (the usual replan), the helix simply continues from the
    robot's phase and height. Anywhere else a cubic blends the start state into the helix over
    the first waypoint interval, so position and velocity stay continuous.
    """
    duration = float(times[-1])
    center, phase = np.asarray(helix.center, dtype=float), helix.phase
    if start_state is None:
        return HelixPath(center, helix.radius, helix.angular_rate, helix.climb_rate, duration,
                         phase=phase)
    offset = start_state.position - center
    phase = math.atan2(offset[1], offset[0])
    center = np.array([center[0], center[1], start_state.position[2]])
    continued = HelixPath(center, helix.radius, helix.angular_rate, helix.climb_rate, duration,
                          phase=phase)
    p0, v0, _ = continued.evaluate(0.0)
    if (np.allclose(p0[0], start_state.position, rtol=0, atol=1e-9)
            and np.allclose(v0[0], start_state.velocity, rtol=0, atol=1e-9)):
        return continued
    t1 = float(times[1])
    p1, v1, _ = continued.evaluate(t1)
    blend = SplinePath([0.0, t1], [start_state.position, p1[0]],
                       start_velocity=start_state.velocity, end_velocity=v1[0])
    rest = HelixPath(center + np.array([0.0, 0.0, helix.climb_rate * t1]), helix.radius,
                     helix.angular_rate, helix.climb_rate, duration - t1,
                     phase=phase + helix.angular_rate * t1)
    return Chain([blend, rest])


def _position(options, times, positions, start_state, velocities):
    """Build the position path; ``velocities``: (start, end) (3,) m/s or None for at rest."""
    duration = float(times[-1])
    path = options.position_path
    if path == 'hold':
        return HoldPath(np.zeros(3) if positions is None else positions[0], duration)
    if path == 'helix':
        return _helix(options.helix, times, start_state)
    positions = _require_positions(positions, path)
    if path == 'spline':
        return SplinePath(times, positions, *velocities)
    if path == 'arc':
        return ArcPath(positions[0], positions[-1], duration, options.timing_law,
                       center=options.arc.center, via=options.arc.via)
    return _lines(times, positions, options.timing_law, *velocities)


def _lines(times, positions, law, start_velocity, end_velocity):
    """Straight lines between the waypoints; a moving end's segment is a cubic leaving it."""
    moving = _moving(start_velocity), _moving(end_velocity)
    if not any(moving):
        return PiecewiseLinePath(times, positions, law)
    if len(times) == 2:
        return SplinePath(times, positions, start_velocity, end_velocity)
    first, last = int(moving[0]), len(times) - 1 - int(moving[1])
    pieces = []
    if moving[0]:
        pieces.append(SplinePath(times[:2], positions[:2], start_velocity=start_velocity))
    if last > first:
        pieces.append(PiecewiseLinePath(times[first:last + 1] - times[first],
                                        positions[first:last + 1], law))
    if moving[1]:
        pieces.append(SplinePath(times[-2:] - times[-2], positions[-2:],
                                 end_velocity=end_velocity))
    return Chain(pieces)


def build_trajectory(request: WaypointRequest, start_state: StartState | None = None,
                     check_knots: bool = True) -> PoseTrajectory:
    """
    Plan a PoseTrajectory through a (validated) request.

    The trajectory's clock starts at the first waypoint: its t is ``request.times -
    request.times[0]`` at the knots (s), and the limits of ``request.options`` time-scale it.

    ``check_knots`` False leaves :func:`require_finite_at_knots` to the caller (the node runs
    it on a sample it takes anyway, the knot check costs a whole sampling pass).

    With ``start_state`` (replanning) the plan starts from that commanded state instead of the
    first waypoint: its position and orientation replace waypoint 0, its velocity and omega
    become the start derivatives, so pose and twist are continuous at the switch (for the
    ``spline``, ``line`` and ``helix`` paths; ``arc`` and ``hold`` start at rest; the ``slerp``
    orientation keeps its constant-omega segments, so omega jumps there). Without one, the
    request's ``start_rates`` are the start derivatives; its ``end_rates`` are the end's. Limits
    keep the path and slow its clock: a time-scaled or retimed plan moves at these rates times
    the rate its clock runs at there (1 without limits, at most 1 with them).

    With ``limits.retime`` ``optimal`` the new path's start derivatives are the state's divided
    by a start rate r (1 first) and its timing starts at sdot = r, which keeps the state. When
    the limits cannot be kept from sdot = r on that path (its nominal clock is faster than they
    allow: it bends harder than they let the state brake), it is planned again with r the
    start rate they keep lowered by as much as it fell short, up to START_RATE_ROUNDS times.
    """
    moving = is_moving(start_state)
    rate, knots = 1.0, _knots(request, start_state)     # every round's, the same pose
    trajectory = _plan(request, knots, start_state, rate if moving else None)
    for _ in range(START_RATE_ROUNDS - 1):      # the rounds are staged, the last one timed
        bound = trajectory.start_rate_bound
        if not moving or bound is None or bound >= rate or bound <= 0:
            break
        rate = bound * bound / rate        # the bound falls with the rate: overshoot it
        scaled = StartState(start_state.position, start_state.velocity / rate,
                            start_state.orientation, start_state.omega / rate)
        trajectory = _plan(request, knots, scaled, rate, trajectory)
    trajectory.finish_timing()
    if check_knots:
        require_finite_at_knots(trajectory.sample(trajectory.knot_times))
    return trajectory


def is_moving(state: StartState | None) -> bool:
    """Tell whether a plan starts from a moving state: some velocity or omega not zero."""
    # any() of lists: a numpy reduction would be one more distinct numpy call (bench_cold.py)
    return state is not None and (any(state.velocity.tolist()) or any(state.omega.tolist()))


@dataclass(frozen=True, slots=True)
class _Knots:
    """
    A request's waypoints as _plan takes them, the same for every start-rate round.

    ``times`` (n,) from 0, s, ``quats`` (n, 4), ``positions`` (n, 3) m or None; waypoint 0 is
    the start state's pose, if one is given.
    """

    times: np.ndarray
    quats: np.ndarray
    positions: np.ndarray | None


def _knots(request, start_state):
    """Return the _Knots of ``request`` from ``start_state`` (or its own waypoint 0)."""
    times = request.times - request.times[0]
    quats = np.array(request.orientations)
    positions = None if request.positions is None else np.array(request.positions)
    if start_state is not None:
        quats[0] = start_state.orientation
        if positions is not None:
            positions[0] = start_state.position
    return _Knots(times, quats, positions)


def _plan(request, knots, start_state, start_rate, previous=None):
    """
    Build the PoseTrajectory of build_trajectory from ``start_state`` at ``start_rate``.

    ``knots``: the _Knots of the request with ``start_state``'s pose. ``previous``: the round
    before, whose optimal timing's stages are reused where the path has not changed. An
    optimal timing is staged only (``PoseTrajectory``'s ``pending``): the round
    build_trajectory keeps is finished there.
    """
    times, quats, positions = knots.times, knots.quats, knots.positions
    start = request.start_rates
    start_velocity, start_omega = (None, None) if start is None else (start.velocity,
                                                                      start.omega)
    if start_state is not None:
        start_velocity, start_omega = start_state.velocity, start_state.omega
    end = request.end_rates
    end_velocity, end_omega = (None, None) if end is None else (end.velocity, end.omega)
    options, joint = request.options, None
    if (options.position_path, options.orientation_method) == ('spline', 'spline') and (
            positions is not None):         # the default: both on one spline
        joint = (PoseSpline.checked if request.checked else PoseSpline)(
            times, positions, quats, start_velocity, start_omega, options.shortest_path,
            end_velocity, end_omega)
        position = orientation = None       # the joint's
    else:
        orientation = _orientation(options, times, quats, start_omega, end_omega)
        position = _position(options, times, positions, start_state,
                             (start_velocity, end_velocity))
    return PoseTrajectory(position, orientation, limits=options.limits, knot_times=times,
                          joint=joint, start_rate=start_rate, previous=previous, pending=True)


def require_finite_at_knots(at_knots: TrajectorySample) -> None:
    """Raise PlanningError naming the first waypoint where a sample at the knots is not finite."""
    for name in ('p', 'v', 'a', 'q', 'omega', 'alpha'):
        values = getattr(at_knots, name)
        if not np.isfinite(values).all():
            k = int(np.argmax(~np.all(np.isfinite(values), axis=1)))
            raise PlanningError(f'waypoint {k}: the plan is not finite there ({name} = '
                                f'{format_numbers(values[k])}); the numbers are too extreme')
