"""The one exception type of the planning core, and how its messages echo values."""

#: Characters of a value that a message (error, log line, diagnostics) echoes at most.
ECHO_WIDTH = 80


class PlanningError(ValueError):
    """Bad input to the planner: the message names the waypoint index, the field and the value."""


def clip(text: str, width: int = ECHO_WIDTH) -> str:
    """Return ``text`` to echo in a message: cut to ``width`` characters, with its length."""
    if len(text) <= width:
        return text
    return f'{text[:width]}... ({len(text)} characters)'
