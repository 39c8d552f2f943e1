"""
The node's parameters as ROS declares them: descriptions and ranges, the set callbacks.

The names, defaults and the checks of a set of values are ``core.config``'s (DEFAULTS,
make_config); here each name gets its description and the descriptor fields rclpy enforces
before a change reaches :class:`NodeParameters`'s callbacks.
"""

from typing import Callable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.config import CHOICES, Config, DEFAULTS, LIMIT_NAMES, make_config
from ..errors import PlanningError


def _range(low: float, high: float) -> dict:
    return {'floating_point_range': [FloatingPointRange(from_value=low, to_value=high)]}


def _integers(low: int, high: int) -> dict:
    return {'integer_range': [IntegerRange(from_value=low, to_value=high)]}


def _one_of(name: str) -> dict:
    return {'additional_constraints': 'one of: ' + ', '.join(CHOICES[name])}


_READ_ONLY = {'read_only': True}

#: name: (description, ParameterDescriptor fields); every name of core.config.DEFAULTS.
PARAMETERS = {
    'rate_hz': ('output rate of pose, twist and accel, Hz; a change takes effect at the next '
                'tick', _range(1.0, 2000.0)),
    'frame_id': ('fixed frame of inputs and outputs; inputs in another frame are rejected (no '
                 'tf lookups)', _READ_ONLY),
    'segment_duration': ('PoseArray: s between waypoints, unless waypoint_times matches',
                         _range(0.001, 3600.0)),
    'waypoint_times': ('PoseArray: knot times, s from the start (0 first, increasing), used '
                       'when their count matches the poses', {}),
    'orientation_method': ('orientation planner', _one_of('orientation_method')),
    'timing_law': ('timing law s(t) of point-to-point segments and lines',
                   _one_of('timing_law')),
    'position_path': ('position path', _one_of('position_path')),
    'helix.center': ('helix axis point x y z, m', {}),
    'helix.radius': ('helix radius, m', _range(1e-6, 1e3)),
    'helix.angular_rate': ('helix turn rate, rad/s', _range(-1e3, 1e3)),
    'helix.climb_rate': ('helix climb rate along z, m/s', _range(-1e3, 1e3)),
    'helix.phase': ('helix angle at the start, rad', _range(-10.0, 10.0)),
    'arc.center': ('arc path: center x y z, m (this or arc.via)', {}),
    'arc.via': ('arc path: a point x y z on the arc, m', {}),
    'shortest_path': ('flip quaternion signs so that every segment turns the short way', {}),
    'replan': ('continuous: a new plan starts from the commanded state; restart: at its first '
               'waypoint', _one_of('replan')),
    **{f'limits.{name}': (f'{name}, 0: no limit (met as limits.retime says)',
                          _range(0.0, 1e6)) for name in LIMIT_NAMES},
    'limits.retime': ('how plans meet the limits: uniform slows the whole plan down by one '
                      'factor; optimal takes the fastest timing along the same path within '
                      'them, never faster than the plan itself', _one_of('limits.retime')),
    'hold_after_end': ('after the end keep publishing the final pose at rest', {}),
    'initial_pose': ('x y z qx qy qz qw held before the first plan; empty: publish nothing '
                     'until then', _READ_ONLY),
    'max_waypoints': ('inputs with more waypoints are rejected', _integers(2, 100000)),
    'max_knot_time': ('inputs whose last knot is later than this, s after the first, are '
                      'rejected', _range(0.001, 1e7)),
    'max_start_delay': ('inputs stamped to start further than this in the future, s, are '
                        'rejected', _range(0.0, 1e7)),
    'tick_priority': ('SCHED_FIFO priority (1-99) of the thread that publishes the ticks, 50 '
                      'by default as ros2_control\'s thread_priority; needs CAP_SYS_NICE or an '
                      'rtprio limit (refused: one warning and normal scheduling); 0: normal '
                      'scheduling. Not used with use_sim_time',
                      {**_integers(0, 99), **_READ_ONLY}),
    'record': ('record inputs and outputs to a rosbag2 MCAP bag under record_dir', _READ_ONLY),
    'record_dir': ('parent directory of the bags', _READ_ONLY),
    'record_max_bytes': ('start the next file of the bag once a file holds this many bytes, as '
                         'rosbag2 splits bags (max_bagfile_size); 0: no limit',
                         {**_integers(0, 2 ** 62), **_READ_ONLY}),
    'record_max_duration': ('start the next file of the bag once a file spans this many '
                            'seconds (max_bagfile_duration); 0: no limit',
                            {**_range(0.0, 1e7), **_READ_ONLY}),
}


def _declared(default: object) -> object:
    """Return a DEFAULTS value as rclpy declares it (an empty list of numbers by its type)."""
    if isinstance(default, tuple):
        return list(default) or Parameter.Type.DOUBLE_ARRAY
    return default


class NodeParameters:
    """
    A node's parameters: declared from DEFAULTS and PARAMETERS, checked, applied.

    ``config`` is the Config of the values now (replaced whole on every change); ``changes``
    counts the run-time changes applied. ``on_change(parameters)`` runs after each change.
    All of it runs in the executor thread.
    """

    def __init__(self, node: Node, on_change: Callable[[list[Parameter]], None]) -> None:
        """Declare the parameters on ``node`` (PlanningError: a bad value), add the callbacks."""
        self._node = node
        for name, default in DEFAULTS.items():
            description, extra = PARAMETERS[name]
            node.declare_parameter(name, _declared(default), ParameterDescriptor(
                name=name, description=description, **extra))
        self.config: Config = make_config(self.values())
        self.changes = 0
        self._on_change = on_change
        node.add_on_set_parameters_callback(self._check)
        node.add_post_set_parameters_callback(self._apply)

    def values(self, changes: list[Parameter] = ()) -> dict:
        """Return the values by name (unset: None), with ``changes`` applied."""
        node = self._node
        values = {name: node.get_parameter_or(name, Parameter(name)).value for name in DEFAULTS}
        values.update((p.name, p.value) for p in changes)
        return values

    def _check(self, parameters: list[Parameter]) -> SetParametersResult:
        if any(p.name == 'use_sim_time' for p in parameters):
            return SetParametersResult(successful=False, reason='use_sim_time: fixed at start-up '
                                       '(it chooses where the ticks come from)')
        try:
            make_config(self.values(parameters))
        except PlanningError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply(self, parameters: list[Parameter]) -> None:
        self.config = make_config(self.values())
        self.changes += 1               # inputs planned from now on record this number
        self._on_change(parameters)
