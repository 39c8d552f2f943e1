"""
What a recorder's callers hand over to its writer thread, and who writes which field.

Two ways in. :class:`WriteQueue`, shared by every caller: write() calls (:class:`QueuedWrite`)
bounded in items and bytes, add_metadata() calls (:class:`QueuedMetadata`, never dropped) and
the closing :data:`STOP`. A :class:`TopicGroup`'s lane, one writing thread's own: write_columns()
calls (:class:`ColumnsItem`), bounded in instants, appended without a lock. Callers only append
and count in; the writer thread (:class:`~orientation_planner.bag.bag_files.BagFiles`) only
takes and counts out, so each counter has one writer. Appending to a deque never blocks and
takes no Python lock (close() may append STOP from a signal handler that interrupted write());
it wakes nobody either: the writer thread looks every poll period.
"""

import collections
from dataclasses import dataclass
import enum
import threading
from typing import Any, Callable, Iterable, Iterator, Optional, Union

from .rosbag2 import qos_dicts, qos_yaml, schema_text, type_hash

__all__ = ['ColumnsItem', 'QueuedMetadata', 'QueuedWrite', 'STOP', 'Topic', 'TopicGroup',
           'WriteQueue']


class Topic:
    """One recorded topic: what its channel carries, and the group it is written through."""

    __slots__ = ('name', 'msg_type', 'qos', 'qos_text', 'hash', 'schema', 'group')

    def __init__(self, name: str, msg_type: str, qos: Iterable[Any]) -> None:
        """Describe ``name`` of ``msg_type`` ('pkg/msg/Type'), offered with profiles ``qos``."""
        qos = list(qos)
        self.name = name
        self.msg_type = msg_type
        self.qos = qos_dicts(qos)           # for metadata.yaml
        self.qos_text = qos_yaml(qos)       # for the channel metadata
        self.hash = type_hash(msg_type)
        self.schema = schema_text(msg_type).encode('utf-8')
        self.group = TopicGroup((self,))    # alone, until BagRecorder.group() puts it in one

    @property
    def count(self) -> int:
        """Messages of the topic written to the bag."""
        return self.group.count


@dataclass(slots=True, frozen=True)
class ColumnsItem:
    """A write_columns() call in a group's lane: ``count`` instants that ``build()`` makes."""

    build: Callable[[], tuple]
    sequence: int
    count: int


class TopicGroup:
    """
    Topics whose messages are written together, one each per write, sharing times and sequence.

    The sequence number counts the group's writes (a gap shows drops). A topic alone is a group
    of one, written with :meth:`BagRecorder.write` through the recorder's WriteQueue.
    :meth:`BagRecorder.group` makes a group with a lane of its own, a deque of ColumnsItem, so
    one thread at a time may write a group (the node's tick thread).
    """

    __slots__ = ('entries', 'lane', 'capacity', 'sequence', 'queued', 'dropped', 'taken',
                 'count')

    def __init__(self, entries: Iterable[Topic], capacity: Optional[int] = None) -> None:
        """Group ``entries``; ``capacity``: a lane of that many instants."""
        self.entries = tuple(entries)
        self.lane = None if capacity is None else collections.deque()
        self.capacity = capacity
        self.sequence = 0       # instants written so far, dropped included (the writing thread)
        self.queued = 0         # instants appended to the lane (the writing thread)
        self.dropped = 0        # messages write_columns dropped (the writing thread)
        self.taken = 0          # instants the writer thread took from the lane
        self.count = 0          # instants in the bag (writer thread)

    @property
    def grouped(self) -> bool:
        """Whether BagRecorder.group() made it (it is written with write_columns())."""
        return self.lane is not None

    @property
    def topics(self) -> tuple[str, ...]:
        """Return the grouped topic names, in the order write_columns takes their columns."""
        return tuple(entry.name for entry in self.entries)

    def append(self, count: int, build: Callable[[], tuple]) -> bool:
        """Give ``count`` instants their sequence and lane them unless full (writing thread)."""
        sequence = self.sequence
        self.sequence = (sequence + count) & 0xFFFFFFFF
        if self.queued - self.taken + count > self.capacity:
            self.dropped += count * len(self.entries)
            return False
        self.queued += count
        self.lane.append(ColumnsItem(build, sequence, count))
        return True

    def take(self) -> Iterator[ColumnsItem]:
        """Pop the items in the lane now, in order, counting them taken (the writer thread)."""
        for _ in range(len(self.lane)):
            item = self.lane.popleft()
            self.taken += item.count
            yield item


@dataclass(slots=True)
class QueuedWrite:
    """A write() call in the WriteQueue; the writer thread sets ``taken`` when it takes it."""

    group: TopicGroup
    data: bytes
    log_time: int
    publish_time: int
    sequence: int
    taken: bool = False


@dataclass(slots=True, frozen=True)
class QueuedMetadata:
    """An add_metadata() call in the WriteQueue."""

    name: str
    data: dict
    repeat: bool


class _Mark(enum.Enum):
    STOP = 'stop'


STOP = _Mark.STOP
"""The WriteQueue's last item: finish the bag."""


class WriteQueue:
    """
    The callers' items on their way to the writer thread; write() calls bounded in all.

    Writes are bounded in number and bytes. ``queued_in``/``queued_in_bytes`` count the writes
    put (under a lock: callers of any thread), ``queued_out``/``queued_out_bytes`` those taken
    (the writer thread).
    """

    def __init__(self, size: int, max_bytes: int) -> None:
        """Hold up to ``size`` writes of ``max_bytes`` bytes in all."""
        self._items = collections.deque()
        self._lock = threading.Lock()
        self._size = size
        self._max_bytes = max_bytes
        self.queued_in = 0
        self.queued_in_bytes = 0
        self.queued_out = 0
        self.queued_out_bytes = 0
        self.dropped = 0

    def __len__(self) -> int:
        """Return the number of items waiting."""
        return len(self._items)

    @property
    def waiting(self) -> int:
        """Count the writes put and not taken yet."""
        return max(0, self.queued_in - self.queued_out)

    def put_write(self, group: TopicGroup, data: bytes, log_time: int,
                  publish_time: int) -> Optional[QueuedWrite]:
        """Give a write its group's next sequence number; queue it unless full (None: dropped)."""
        with self._lock:
            sequence = group.sequence
            group.sequence = (sequence + 1) & 0xFFFFFFFF
            if (self.queued_in - self.queued_out >= self._size or
                    self.queued_in_bytes - self.queued_out_bytes + len(data) > self._max_bytes):
                self.dropped += 1
                return None
            self.queued_in += 1
            self.queued_in_bytes += len(data)
            item = QueuedWrite(group, data, log_time, publish_time, sequence)
            self._items.append(item)
        return item

    def put(self, item: Union[QueuedMetadata, _Mark]) -> None:
        """Queue metadata or STOP: never dropped, no lock (safe in a signal handler)."""
        self._items.append(item)

    def take(self) -> Iterator[Union[QueuedWrite, QueuedMetadata, _Mark]]:
        """Pop what waits, in order, marking each write taken and counting it (writer thread)."""
        items = self._items
        while items:
            item = items.popleft()
            if isinstance(item, QueuedWrite):
                item.taken = True
                self.queued_out += 1
                self.queued_out_bytes += len(item.data)
            yield item
