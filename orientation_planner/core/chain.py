"""Segments played one after another on one clock (orientation or position alike)."""

from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..errors import PlanningError


class Chain:
    """
    Concatenate segments with ``start_time``, ``duration`` and ``evaluate(t) -> tuple of arrays``.

    Segment k runs over [offset_k, offset_k + duration_k] of the chain's clock (from 0), offset_k
    the sum of the durations before it: it is evaluated at t - offset_k + its start_time, on its
    own clock. Every segment holds its end values (with zero derivatives) outside its range, so
    the chain does too. Used for point-to-point
    motion through waypoints (stopping at each) and to join a replanning start segment to a plan.
    """

    start_time = 0.0

    def __init__(self, segments: Sequence) -> None:
        if not segments:
            raise PlanningError('chain: no segments')
        self.segments = list(segments)
        self.offsets = np.concatenate([[0.0], np.cumsum([s.duration for s in self.segments])])
        self.duration = float(self.offsets[-1])

    def evaluate(self, t: ArrayLike) -> tuple[np.ndarray, ...]:
        """Evaluate the segment that owns each time t (s, float or (n,)): what segments return."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        owner = np.clip(np.searchsorted(self.offsets, t, side='right') - 1,
                        0, len(self.segments) - 1)
        outputs = None
        for k in np.unique(owner):
            mask = owner == k
            segment = self.segments[k]
            values = segment.evaluate(t[mask] - self.offsets[k] + segment.start_time)
            if outputs is None:
                outputs = tuple(np.empty((len(t),) + v.shape[1:]) for v in values)
            for out, v in zip(outputs, values):
                out[mask] = v
        return outputs
