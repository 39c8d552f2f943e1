"""The one exception type of the planning core, and how its messages echo values."""

from typing import Iterable

import numpy as np

#: Characters of a value that a message (error, log line, diagnostics) echoes at most.
ECHO_WIDTH = 80


class PlanningError(ValueError):
    """Bad input to the planner: the message names the waypoint index, the field and the value."""


def clip(text: str, width: int = ECHO_WIDTH) -> str:
    """Return ``text`` to echo in a message: cut to ``width`` characters, with its length."""
    if len(text) <= width:
        return text
    return f'{text[:width]}... ({len(text)} characters)'


def format_numbers(values: Iterable[float]) -> str:
    """Return numbers (any shape, flattened) as a short list for a message, e.g. [nan, 0, 0.5]."""
    return '[' + ', '.join(f'{x:g}' for x in np.ravel(values)) + ']'
