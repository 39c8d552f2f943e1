"""
The node's published ticks into its bag, in runs: the tick thread only notes what it published.

Per tick the tick thread appends the row index, the stamp and the log time of what it just
published to three lists. A run of ticks whose rows come from one sampled block
(messages.SampleRows) goes to :meth:`BagRecorder.write_columns` as one item when the rows change
(the next block, a new plan, the final pose), when it holds RUN_TICKS ticks or spans RUN_SPAN_NS
of stamps, and when the plan goes idle or the node stops (:meth:`TickLog.hand_over`). The
writer thread then packs the run's pose, twist and accel with StateCdr.pack_columns, the same
bytes the tick thread published, in a few numpy calls for the whole run.

A run waits at most RUN_SPAN_NS and a period before it is queued, so the node gives its recorder
a flush period shorter than a second by twice RUN_SPAN_NS (BAG_FLUSH_PERIOD, 0.6 s): ticks are
on disk within a second of being published.
"""

import functools
from typing import Sequence

import numpy as np

from ..bag.recorder import BagRecorder
from . import messages

__all__ = ['BAG_FLUSH_PERIOD', 'RUN_SPAN_NS', 'RUN_TICKS', 'TickLog']

#: Ticks in a run at most.
RUN_TICKS = 256
#: Stamps a run spans at most, ns.
RUN_SPAN_NS = 200_000_000
#: The recorder's flush_period for a node, s: a second less what a run waits and as much again.
BAG_FLUSH_PERIOD = 1.0 - 2 * RUN_SPAN_NS / messages.NS


class TickLog:
    """
    Record a node's pose, twist and accel ticks through ``recorder`` (a BagRecorder).

    ``topics``: the three topic names, declared with the recorder, grouped here; ``frame_id``
    of the messages (and ``body_frame_id`` of twist and accel in body axes: StateCdr's). One
    thread at a time calls :meth:`add` and :meth:`hand_over`.
    """

    def __init__(self, recorder: BagRecorder, topics: Sequence[str], frame_id: str,
                 body_frame_id: str | None = None) -> None:
        """Group ``topics`` in ``recorder``."""
        self._recorder = recorder
        self._group = recorder.group(topics)
        self._state = messages.StateCdr(frame_id, body_frame_id)
        self._rows = None           # SampleRows of the run
        self._indexes, self._stamps, self._log_times = [], [], []
        self._span = (0, 0)         # the run's stamps are in [first, first + RUN_SPAN_NS)

    def add(self, rows: messages.SampleRows, index: int, stamp_ns: int,
            log_time_ns: int) -> None:
        """Note a published tick: ``rows[index]`` (SampleRows) stamped and logged at ns."""
        first, until = self._span
        if (rows is not self._rows or not first <= stamp_ns < until or
                len(self._stamps) >= RUN_TICKS):
            self.hand_over()
            self._rows = rows
            self._span = (stamp_ns, stamp_ns + RUN_SPAN_NS)
        self._indexes.append(index)
        self._stamps.append(stamp_ns)
        self._log_times.append(log_time_ns)

    def hand_over(self) -> None:
        """Queue the run noted so far, if any (the ticks stop: idle, shutdown)."""
        if not self._stamps:
            return
        run = (self._rows.array, self._indexes, self._stamps, self._log_times)
        self._indexes, self._stamps, self._log_times = [], [], []
        self._recorder.write_columns(self._group, len(run[2]),
                                     functools.partial(self._pack, *run))

    def _pack(self, rows, indexes, stamps, log_times):
        """Writer thread: a run -> (log_times, publish_times, columns) for write_columns."""
        stamps = np.array(stamps, dtype=np.int64)
        return log_times, stamps, self._state.pack_columns(stamps, rows[indexes])
