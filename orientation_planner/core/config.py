"""
The planner node's parameters as plain values: every name with its default, and ``Config``.

``make_config`` checks a set of values as the node takes them (by name, dotted as ROS names
them) and builds the planning options; the node declares the same names to ROS with their
descriptions and ranges (``orientation_planner.ros.parameters``), and ``verify`` rebuilds the
Config of a log from its logged values.
"""

from dataclasses import dataclass
import math
from typing import Mapping

import numpy as np

from ..errors import clip, PlanningError
from .scaling import check_factor
from .timing import LAWS
from .trajectory import LIMIT_MAGNITUDES, Limits, RETIME_METHODS
from .waypoints import (ArcOptions, check_choice, HelixOptions, ORIENTATION_METHODS,
                        PlanOptions, POSITION_PATHS)

REPLAN_MODES = ('continuous', 'restart')
#: twist_frame: fixed publishes twist and accel in frame_id's axes, body in the body's
#: (body_frame_id), R(q)^T times the fixed-frame vectors.
TWIST_FRAMES = ('fixed', 'body')
#: The parameters whose value is one of a list: the list.
CHOICES = {'orientation_method': ORIENTATION_METHODS, 'timing_law': LAWS,
           'position_path': POSITION_PATHS, 'replan': REPLAN_MODES,
           'limits.retime': RETIME_METHODS, 'twist_frame': TWIST_FRAMES}
#: The magnitudes of Limits; parameter ``limits.<name>`` sets each.
LIMIT_NAMES = LIMIT_MAGNITUDES

#: Every parameter and its default, in the order the node declares them; ``()`` is a list of
#: numbers that is empty by default (unset).
DEFAULTS = {
    'rate_hz': 100.0,
    'frame_id': 'world',
    'twist_frame': 'fixed',
    'body_frame_id': 'tool0',
    'segment_duration': 1.0,
    'waypoint_times': (),
    'orientation_method': 'spline',
    'timing_law': 'cubic',
    'position_path': 'spline',
    'helix.center': (0.0, 0.0, 0.0),
    'helix.radius': 0.5,
    'helix.angular_rate': math.pi,
    'helix.climb_rate': 0.2,
    'helix.phase': 0.0,
    'arc.center': (),
    'arc.via': (),
    'shortest_path': True,
    'replan': 'continuous',
    'start_tolerance.position': 0.01,
    'start_tolerance.orientation': 0.01,
    'speed_scaling': 1.0,
    'speed_scaling_ramp': 0.5,
    **{f'limits.{name}': 0.0 for name in LIMIT_NAMES},
    'limits.retime': 'uniform',
    'hold_after_end': True,
    'initial_pose': (),
    'max_waypoints': 1000,
    'max_knot_time': 3600.0,
    'max_start_delay': 60.0,
    'tick_priority': 50,            # SCHED_FIFO, as ros2_control's thread_priority
    'record': True,
    'record_dir': '~/.ros/orientation_planner',
    'record_max_bytes': 0,
    'record_max_duration': 0.0,
    'autostart': True,
}


@dataclass(frozen=True, slots=True)
class Config:
    """The node's parameters, checked, with the planning options built from them."""

    rate_hz: float
    frame_id: str
    twist_frame: str
    body_frame_id: str
    segment_duration: float
    waypoint_times: tuple[float, ...]
    options: PlanOptions
    replan: str
    hold_after_end: bool
    initial_pose: tuple[float, ...]     # x y z qx qy qz qw, or empty
    max_waypoints: int
    max_knot_time: float
    max_start_delay: float
    record: bool
    record_dir: str
    tick_priority: int
    record_max_bytes: int
    record_max_duration: float
    start_tolerance_position: float     # m, see core/replan.StartOffset
    start_tolerance_orientation: float  # rad
    speed_scaling: float                # the factor at start (core/scaling.py)
    speed_scaling_ramp: float           # s for a full 0 to 1 change of the factor
    autostart: bool

    @property
    def body_frame(self) -> str | None:
        """Return the frame of twist and accel when they are in body axes, else None."""
        return self.body_frame_id if self.twist_frame == 'body' else None


def _point(values: Mapping, name: str, optional: bool = False) -> tuple[float, ...] | None:
    """Parameter ``name`` as a tuple of 3 finite numbers (or None when optional and empty)."""
    point = tuple(values[name] or ())
    if optional and not point:
        return None
    if len(point) != 3 or not np.all(np.isfinite(point)):
        raise PlanningError(f'{name}: must be 3 finite numbers x y z, '
                            f'got {clip(str(list(point)))}')
    return point


def make_config(values: Mapping) -> Config:
    """Check parameter values (by name, all of DEFAULTS') -> Config; PlanningError names one."""
    times = tuple(values['waypoint_times'] or ())
    steps = np.diff(times)
    if times and (times[0] != 0.0 or not np.all(np.isfinite(times)) or np.any(steps <= 0)):
        raise PlanningError('waypoint_times: must start at 0 and increase, got '
                            f'{clip(str(list(times)))}')
    arc = ArcOptions(_point(values, 'arc.center', True), _point(values, 'arc.via', True))
    if values['position_path'] == 'arc' and (arc.center is None) == (arc.via is None):
        raise PlanningError('position_path: arc needs exactly one of arc.center and arc.via')
    pose = tuple(values['initial_pose'] or ())
    if pose and (len(pose) != 7 or not np.all(np.isfinite(pose)) or not any(pose[3:])):
        raise PlanningError('initial_pose: must be x y z qx qy qz qw with a non-zero quaternion,'
                            f' got {clip(str(list(pose)))}')
    # limits.retime and twist_frame are absent from logs written before they were parameters:
    # their defaults, as then.
    choices = {name: values.get(name, DEFAULTS[name]) for name in CHOICES}
    for name, allowed in CHOICES.items():
        check_choice(name, choices[name], allowed)
    helix = HelixOptions(_point(values, 'helix.center'), *(
        values[f'helix.{key}'] for key in ('radius', 'angular_rate', 'climb_rate', 'phase')))
    options = PlanOptions(orientation_method=values['orientation_method'],
                          timing_law=values['timing_law'],
                          shortest_path=values['shortest_path'],
                          position_path=values['position_path'], helix=helix, arc=arc,
                          limits=Limits(**{name: values[f'limits.{name}']
                                           for name in LIMIT_NAMES},
                                        retime=choices['limits.retime']))
    body_frame_id = values.get('body_frame_id', DEFAULTS['body_frame_id'])
    if choices['twist_frame'] == 'body' and not body_frame_id:
        raise PlanningError('body_frame_id: twist_frame body needs the name of the body frame')
    # The speed_scaling parameters are absent from logs written before they were parameters.
    factor = check_factor('speed_scaling', values.get('speed_scaling', 1.0))
    ramp = values.get('speed_scaling_ramp', DEFAULTS['speed_scaling_ramp'])
    if not (isinstance(ramp, (int, float)) and math.isfinite(ramp) and ramp > 0):
        raise PlanningError(f'speed_scaling_ramp: must be > 0 s, got {clip(repr(ramp))}')
    # start_tolerance.* is absent from older logs; it only words warnings, so its default.
    return Config(values['rate_hz'], values['frame_id'], choices['twist_frame'], body_frame_id,
                  values['segment_duration'], times,
                  options, values['replan'], values['hold_after_end'], pose,
                  values['max_waypoints'], values['max_knot_time'], values['max_start_delay'],
                  values['record'], values['record_dir'], values['tick_priority'],
                  values['record_max_bytes'], values['record_max_duration'],
                  *(values.get(f'start_tolerance.{part}', DEFAULTS[f'start_tolerance.{part}'])
                    for part in ('position', 'orientation')),
                  speed_scaling=factor, speed_scaling_ramp=float(ramp),
                  autostart=values.get('autostart', True))     # absent from logs before it
