"""
Smooth pose and orientation planning with Euler-parameter cubic splines.

The planning API, from the core (numpy and scipy only; importing it loads no ROS, MCAP or
plotting module)::

    from orientation_planner import QuaternionSpline, build_trajectory, load_waypoint_file

Timed classes take ``t`` on the clock of their ``times`` (``evaluate(times[0])`` is the first
waypoint) and hold their end values outside it; ``PointToPoint`` and ``PoseTrajectory`` count
seconds from their start.
"""

from .core.orientation import PiecewiseSlerp, PointToPoint, QuaternionSpline
from .core.trajectory import Limits, PoseTrajectory, StartState, TrajectorySample
from .core.waypoints import (build_trajectory, load_waypoint_file, parse_waypoints, PlanOptions,
                             validate_request, WaypointRequest)
from .errors import PlanningError

__all__ = [
    'QuaternionSpline', 'PointToPoint', 'PiecewiseSlerp',
    'PoseTrajectory', 'Limits', 'TrajectorySample', 'StartState',
    'WaypointRequest', 'PlanOptions', 'load_waypoint_file', 'parse_waypoints',
    'validate_request', 'build_trajectory',
    'PlanningError',
]
