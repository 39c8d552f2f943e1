"""The one exception type of the planning core."""


class PlanningError(ValueError):
    """Bad input to the planner: the message names the waypoint index, the field and the value."""
