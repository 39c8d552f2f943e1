"""
The node's parameters as ROS declares them: descriptions and ranges, the set callbacks.

The names, defaults and the checks of a set of values are ``core.config``'s (DEFAULTS,
make_config); here each name gets its description and the descriptor fields rclpy enforces
before a change reaches :class:`NodeParameters`'s callbacks. Every parameter has a typed value
(an unset list is an empty DOUBLE_ARRAY), so ``ros2 param get``, ``dump`` and rqt read them
all; a double takes an integer, at start-up and at run time.
"""

from array import array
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
    'twist_frame': ('axes of twist and accel: fixed (frame_id) or body (body_frame_id: '
                    'R(q)^T v, R(q)^T omega, R(q)^T a, R(q)^T alpha of the fixed-frame vectors)',
                    {**_one_of('twist_frame'), **_READ_ONLY}),
    'body_frame_id': ('header.frame_id of twist and accel with twist_frame body: the frame of '
                      'the planned pose (the tool)', _READ_ONLY),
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
    'start_tolerance.position': ('continuous replan: a waypoint 0 that the commanded state '
                                 'replaces further than this from it, m, is warned about (log '
                                 'and diagnostics); the plan is taken all the same',
                                 _range(0.0, 1e6)),
    'start_tolerance.orientation': ('the same for the orientation, rad', _range(0.0, 10.0)),
    'speed_scaling': ('speed factor in [0, 1] at start: the plan\'s clock runs at this rate (a '
                      'run-time change is a new target, as on the speed_scaling topic)',
                      _range(0.0, 1.0)),
    'speed_scaling_ramp': ('s a change of the speed factor takes for a full 0 to 1 step (a '
                           'smaller step, its share)', _range(1e-3, 3600.0)),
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
    'autostart': ('configure and activate at start-up (the lifecycle transitions a lifecycle '
                  'manager would make); false: wait unconfigured for change_state',
                  _READ_ONLY),
}


#: The parameters of type DOUBLE (a float default) or DOUBLE_ARRAY (a tuple default).
DOUBLES = {name: Parameter.Type.DOUBLE_ARRAY if isinstance(default, tuple)
           else Parameter.Type.DOUBLE
           for name, default in DEFAULTS.items() if isinstance(default, (float, tuple))}


#: The types an empty list may arrive as.
_EMPTY_LIST_TYPES = (Parameter.Type.NOT_SET, Parameter.Type.BYTE_ARRAY, Parameter.Type.BOOL_ARRAY,
                     Parameter.Type.STRING_ARRAY)


def _as_double(parameter: Parameter) -> Parameter:
    """
    Return a parameter of DOUBLES with integers as floats, as users type numbers.

    ``rate_hz:=200`` is 200.0, ``[0, 0, 1]`` is [0.0, 0.0, 1.0]; an empty or unset list (YAML
    ``[]`` arrives unset, ``ros2 param set ... "[]"`` as an empty list of bools) is an empty
    DOUBLE_ARRAY. Any other value is returned as it is, for rclpy to refuse by its type.
    """
    value, kind = parameter.value, parameter.type_
    if DOUBLES[parameter.name] == Parameter.Type.DOUBLE:
        if kind == Parameter.Type.INTEGER:
            return Parameter(parameter.name, Parameter.Type.DOUBLE, float(value))
    elif kind == Parameter.Type.INTEGER_ARRAY or (kind in _EMPTY_LIST_TYPES and not value):
        return Parameter(parameter.name, Parameter.Type.DOUBLE_ARRAY,
                         [float(v) for v in value or ()])
    return parameter


class NodeParameters:
    """
    A node's parameters: declared from DEFAULTS and PARAMETERS, checked, applied.

    ``config`` is the Config of the values now (replaced whole on every change), from
    :meth:`load` (the lifecycle configure) until :meth:`unload` (cleanup); None meanwhile,
    when a change is only checked against its descriptor (``load`` checks them all).
    ``changes`` counts the run-time changes applied since ``load``. ``on_change(parameters)``
    runs after each change while loaded. All of it runs in the executor thread.
    """

    def __init__(self, node: Node, on_change: Callable[[list[Parameter]], None]) -> None:
        """Declare the parameters on ``node`` and add the callbacks (the values: ``load``)."""
        self._node = node
        # rclpy takes the overrides (-p, --params-file) at declaration and calls no pre-set
        # callback there: they are read here and declared as the value, integers for doubles
        # made floats as at run time.
        overrides = node._parameter_overrides
        for name, default in DEFAULTS.items():
            description, extra = PARAMETERS[name]
            descriptor = ParameterDescriptor(name=name, description=description, **extra)
            override = overrides.get(name)
            if override is not None and name in DOUBLES:
                override = _as_double(override)
            value = default if override is None else override.value
            if value is None:               # YAML [] or ~ for a single value: it has no type
                raise PlanningError(f'{name}: no value given (an empty list?), expecting '
                                    f'{type(default).__name__} like {default!r}')
            if isinstance(default, tuple):
                self._declare_list(name, value, descriptor)
            else:
                node.declare_parameter(name, value, descriptor, ignore_override=True)
        self.config: Config | None = None
        self.changes = 0
        self._on_change = on_change
        node.add_pre_set_parameters_callback(self._coerce)
        node.add_on_set_parameters_callback(self._check)
        node.add_post_set_parameters_callback(self._apply)

    def load(self) -> Config:
        """Check the values now -> ``config`` (PlanningError names a bad one); count afresh."""
        self.config = make_config(self.values())
        self.changes = 0
        return self.config

    def unload(self) -> None:
        """Forget ``config``: changes are checked again at the next :meth:`load`."""
        self.config = None

    def _declare_list(self, name: str, value: list | tuple,
                      descriptor: ParameterDescriptor) -> None:
        """
        Declare a DOUBLE_ARRAY parameter with ``value``, which may be empty but never unset.

        rclpy declares a list by the type of its items, so an empty one only by its type and
        then without a value, which ``ros2 param get`` and ``dump`` cannot show: the empty list
        is set after the declaration, before ``read_only`` applies.
        """
        node = self._node
        value = list(value) if isinstance(value, (list, tuple, array)) else value
        writable = ParameterDescriptor(name=name, description=descriptor.description)
        node.declare_parameter(name, value or Parameter.Type.DOUBLE_ARRAY, writable,
                               ignore_override=True)
        if value == []:
            node.set_parameters([Parameter(name, Parameter.Type.DOUBLE_ARRAY, [])])
        descriptor.type = Parameter.Type.DOUBLE_ARRAY.value
        node.set_descriptor(name, descriptor)

    def values(self, changes: list[Parameter] = ()) -> dict:
        """Return the values by name, with ``changes`` applied."""
        node = self._node
        values = {name: node.get_parameter(name).value for name in DEFAULTS}
        values.update((p.name, p.value) for p in changes)
        return values

    @staticmethod
    def _coerce(parameters: list[Parameter]) -> list[Parameter]:
        """Pre-set callback: integers for the doubles as floats (see :func:`_as_double`)."""
        return [_as_double(p) if p.name in DOUBLES else p for p in parameters]

    def _check(self, parameters: list[Parameter]) -> SetParametersResult:
        if any(p.name == 'use_sim_time' for p in parameters):
            return SetParametersResult(successful=False, reason='use_sim_time: fixed at start-up '
                                       '(it chooses where the ticks come from)')
        if self.config is None:
            return SetParametersResult(successful=True)
        try:
            make_config(self.values(parameters))
        except PlanningError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply(self, parameters: list[Parameter]) -> None:
        if self.config is None:
            return
        self.config = make_config(self.values())
        self.changes += 1               # inputs planned from now on record this number
        self._on_change(parameters)
