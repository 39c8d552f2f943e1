"""
rosbag2-compatible MCAP bag recorder: the node's inputs and outputs, recorded off its timer.

A run is one rosbag2 bag directory under ``record_dir``::

    orientation_planner_2026_12_13-17_20_05/
        metadata.yaml                                   rosbag2 metadata, version 9 (Jazzy)
        orientation_planner_2026_12_13-17_20_05_0.mcap  first file
        orientation_planner_2026_12_13-17_20_05_1.mcap  next file, only when rotation is on

Each ``.mcap`` file is written the way rosbag2's ``mcap`` storage plugin writes it, so ``ros2 bag
play``/``info``, Foxglove, ``rosbags`` and ``mcap``'s readers all read it:

- header profile ``ros2``;
- one schema per message type, encoding ``ros2msg``, named ``pkg/msg/Type``, whose text is built
  by :func:`~orientation_planner.bag.rosbag2.schema_text` exactly as rosbag2's
  ``LocalMessageDefinitionSource`` does;
- one channel per topic, message encoding ``cdr``, channel metadata ``offered_qos_profiles``
  (:func:`~orientation_planner.bag.rosbag2.qos_yaml`) and ``topic_type_hash``
  (:func:`~orientation_planner.bag.rosbag2.type_hash`);
- messages in CDR, from the ``serialize`` function the recorder was given (the ROS side passes
  ``rclpy.serialization.serialize_message``) or as CDR bytes; ``log_time`` is when the node
  received or published the message and ``publish_time`` its header stamp (both ns since the
  epoch; rosbag2 Jazzy puts the DDS source timestamp in ``publish_time``, this project the stamp);
- zstd-compressed chunks with message indexes, then a summary with statistics and chunk indexes
  (:class:`~orientation_planner.bag.mcap_writer.McapWriter`, this package's own lean writer);
- a metadata record ``rosbag2`` holding the bag's metadata (as rosbag2 writes at the end of every
  file), plus any records added with :meth:`BagRecorder.add_metadata`.

Writing never blocks the caller: :meth:`BagRecorder.write` serialises in the caller's thread (or
takes CDR bytes as they are) and pushes them onto a bounded queue. For many instants of a
:class:`~orientation_planner.bag.handover.TopicGroup`, such as a node's ticks of pose, twist and
accel, :meth:`BagRecorder.write_columns` appends to that group's own bounded lane, without a lock,
a function that packs them all at once (:mod:`~orientation_planner.bag.handover`). One writer
thread (:class:`~orientation_planner.bag.bag_files.BagFiles`), looking at the queue and the lanes
every POLL_PERIOD, packs, builds, compresses and writes the chunks. Within one look the grouped
topics come after the others in the file; readers order by ``log_time`` through the message
indexes.
"""

import atexit
from os import PathLike
from pathlib import Path
import threading
import time
from typing import Any, Callable, Iterable, Optional, Union
import weakref

from .bag_files import BagFiles
from .handover import QueuedMetadata, Topic, TopicGroup, WriteQueue
from .rosbag2 import DEFAULT_CHUNK_SIZE, full_type, msg_type_of, OfferedQos

__all__ = ['BagRecorder']

_BYTES = (bytes, bytearray, memoryview)


def _close_at_exit(reference):
    recorder = reference()
    if recorder is not None:
        recorder.close()


class BagRecorder:
    """
    Write one rosbag2 bag (directory of MCAP files plus metadata.yaml) without blocking.

    Parameters
    ----------
    record_dir : str or path-like
        Parent directory of the bag, created if missing.
    name : str
        Bag directory prefix: the bag is ``<record_dir>/<name>_YYYY_MM_DD-HH_MM_SS`` (local
        time of ``clock()``, as ``ros2 bag record`` names bags, so names sort by start time),
        with ``_1``, ``_2``... appended if that exists. Its files are ``<bag name>_<i>.mcap``,
        as rosbag2 names them.
    max_bytes : int
        Start a new file before a message once the current one holds at least this many bytes
        on disk (rosbag2's ``max_bagfile_size``); 0: no size limit.
    max_duration : float
        Start a new file before a message whose ``log_time`` is more than this many seconds
        after the file's first (rosbag2's ``max_bagfile_duration``); 0: no limit.
    queue_size : int
        Messages that may wait for the writer thread; past it :meth:`write` drops and counts.
    max_queue_bytes : int
        Serialised bytes that may wait; past it :meth:`write` drops and counts.
    flush_period : float
        Seconds: the writer thread closes the open chunk and hands it to the OS at the latest
        this long after its first message was queued, with or without further messages, so a
        killed process loses at most this much data.
    clock : callable
        Returns ns since the epoch; names the bag and is the default ``log_time``.
    chunk_size : int
        Uncompressed bytes a chunk may hold before it is closed early; with ``max_bytes`` at
        most a quarter of it (and at least 4 KiB), so that files end close to ``max_bytes``.
    serialize : callable, optional
        ``serialize(message)`` -> CDR bytes of a message object, e.g.
        ``rclpy.serialization.serialize_message``; None: :meth:`write` takes CDR bytes only.

    Notes
    -----
    Nothing here raises into the caller because of the file system. If the directory cannot be
    created, or a write fails (disk full, I/O error), :attr:`error` is set once, a log line is
    emitted once, and the recorder stops: later :meth:`write` calls return False.
    :meth:`close` (idempotent, registered with ``atexit``, safe in a signal handler) finishes
    the MCAP file (summary, footer) and writes ``metadata.yaml``.

    """

    def __init__(self, record_dir: Union[str, PathLike], name: str = 'orientation_planner', *,
                 max_bytes: int = 0, max_duration: float = 0.0, queue_size: int = 10000,
                 max_queue_bytes: int = 256 * 1024 * 1024, flush_period: float = 1.0,
                 clock: Callable[[], int] = time.time_ns, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 serialize: Optional[Callable[[Any], bytes]] = None) -> None:
        """Create the bag directory and its first file, start the writer thread."""
        for label, value in (('max_bytes', max_bytes), ('max_duration', max_duration)):
            if value < 0:
                raise ValueError(f'{label}: must be >= 0 (0: off), got {value!r}')
        for label, value in (('queue_size', queue_size), ('max_queue_bytes', max_queue_bytes),
                             ('flush_period', flush_period), ('chunk_size', chunk_size)):
            if not value > 0:
                raise ValueError(f'{label}: must be > 0, got {value!r}')
        self._queue_size = int(queue_size)
        self._clock = clock
        self._serialize = serialize
        # Polled by the writer thread, not woken (bench/results/recorder_design.md).
        self._queue = WriteQueue(self._queue_size, int(max_queue_bytes))
        self._topics = {}
        self._topic_list = []           # append-only; the writer registers new entries
        self._lanes = []                # groups with a lane (append-only)
        self._closed = False
        self._close_lock = threading.Lock()

        stamp = time.strftime('%Y_%m_%d-%H_%M_%S', time.localtime(clock() / 1e9))
        self._bag = BagFiles(Path(record_dir), f'{name}_{stamp}', self._queue, self._lanes,
                             self._topic_list, max_bytes=int(max_bytes),
                             max_duration_ns=int(round(max_duration * 1e9)),
                             chunk_size=int(chunk_size), flush_period=float(flush_period))
        if self._bag.thread is not None:
            atexit.register(_close_at_exit, weakref.ref(self))

    # ---- properties ---------------------------------------------------------------------

    @property
    def path(self) -> Path:
        """Bag directory (``pathlib.Path``); it may not exist if :attr:`error` is set."""
        return self._bag.path

    @property
    def error(self) -> Optional[str]:
        """First file-system error, as a message, or None while recording works."""
        return self._bag.error

    @property
    def dropped(self) -> int:
        """Messages :meth:`write` and :meth:`write_columns` dropped: their queue was full."""
        return self._queue.dropped + sum(group.dropped for group in list(self._lanes))

    @property
    def written(self) -> int:
        """Messages the writer thread has put into the bag (the open chunk included)."""
        return self._bag.written

    @property
    def files(self) -> list[Path]:
        """Paths of the bag's ``.mcap`` files so far."""
        return self._bag.files

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed

    def stats(self) -> dict:
        """Counters as a dict: written, dropped, queued, files, bytes (on disk), error."""
        return {
            'written': self.written,
            'dropped': self.dropped,
            'queued': self._queue.waiting + sum(
                (group.queued - group.taken) * len(group.entries) for group in list(self._lanes)),
            'files': len(self._bag.files),
            'bytes': self._bag.size,
            'error': self._bag.error,
        }

    # ---- caller API ---------------------------------------------------------------------

    def add_topic(self, topic: str, msg_type: str, qos: Any = None) -> None:
        """
        Declare a topic to record (before or while recording; each new file gets them all).

        Parameters
        ----------
        topic : str
            Fully qualified topic name, e.g. ``'/pose'``.
        msg_type : str
            ``'pkg/msg/Type'``.
        qos : OfferedQos or a QoS profile, or a list or tuple of them, optional
            The publishers' offered QoS (rosbag2 records the publishers', one per publisher),
            as :meth:`~orientation_planner.bag.rosbag2.OfferedQos.of` takes them (rclpy's
            ``QoSProfile`` among them); None: ``OfferedQos()`` (reliable, volatile, keep last
            10, as ``QoSProfile(depth=10)``).

        Raises
        ------
        ValueError
            The topic was declared with another type, or the type has no definition installed.

        """
        msg_type = full_type(msg_type)
        known = self._topics.get(topic)
        if known is not None:
            if known.msg_type != msg_type:
                raise ValueError(f'topic {topic!r}: recorded as {known.msg_type}, '
                                 f'not {msg_type}')
            return
        if qos is None:
            qos = [OfferedQos()]
        elif not isinstance(qos, (list, tuple)):
            qos = [qos]
        entry = Topic(topic, msg_type, qos)
        self._topics[topic] = entry
        self._topic_list.append(entry)

    def write(self, topic: str, message: Any, log_time_ns: Optional[int] = None,
              publish_time_ns: Optional[int] = None) -> bool:
        """
        Queue one message for the bag; never blocks, never raises for file-system trouble.

        Parameters
        ----------
        topic : str
            A topic from :meth:`add_topic`; a message object on an undeclared topic declares
            it with default QoS.
        message : ROS message, bytes, bytearray or memoryview
            A message object (serialised here, in the caller's thread, by the recorder's
            ``serialize``; TypeError if it has none) or its CDR bytes.
        log_time_ns : int, optional
            When the node received or published it, ns since the epoch; default ``clock()``.
        publish_time_ns : int, optional
            Default: the message's ``header.stamp`` in ns if it has one, else ``log_time_ns``.

        Returns
        -------
        bool
            True if queued; False if dropped (queue full, counted in :attr:`dropped`), after
            :meth:`close`, or after an :attr:`error`.

        """
        if self._closed or self._bag.error is not None:
            return False
        entry = self._topics.get(topic)
        if isinstance(message, _BYTES):
            if entry is None:
                raise ValueError(f'topic {topic!r}: call add_topic() before writing bytes')
            data = bytes(message)
        else:
            if self._serialize is None:
                raise TypeError(f'topic {topic!r}: a {type(message).__name__} object, but the '
                                f'recorder has no serialize function: write CDR bytes')
            msg_type = msg_type_of(message)
            if entry is None:
                self.add_topic(topic, msg_type)
                entry = self._topics[topic]
            elif entry.msg_type != msg_type:
                raise TypeError(f'topic {topic!r}: records {entry.msg_type}, got {msg_type}')
            data = self._serialize(message)
            if publish_time_ns is None:
                stamp = getattr(getattr(message, 'header', None), 'stamp', None)
                if stamp is not None:
                    publish_time_ns = stamp.sec * 10 ** 9 + stamp.nanosec
        if entry.group.grouped:
            raise ValueError(f'topic {topic!r}: in a group, written with write_columns()')
        if log_time_ns is None:
            log_time_ns = self._clock()
        item = self._queue.put_write(entry.group, data, int(log_time_ns), int(
            log_time_ns if publish_time_ns is None else publish_time_ns))
        # close() may have run meanwhile (a signal handler): the writer's last look at the queue
        # comes after it sets sealed, so an item it has not taken by then is lost.
        return item is not None and (not self._bag.sealed or item.taken)

    def group(self, topics: Iterable[str]) -> TopicGroup:
        """
        Group declared topics, not written yet, for :meth:`write_columns` (no more write()).

        The group's lane holds up to ``queue_size`` messages of its own, beside the shared
        queue's, counted as instants; what waits is what ``build`` functions hold.

        Returns
        -------
        TopicGroup

        """
        entries = []
        for topic in topics:
            entry = self._topics.get(topic)
            if entry is None:
                raise ValueError(f'topic {topic!r}: call add_topic() before group()')
            if entry.group.grouped or entry.group.sequence or entry in entries:
                raise ValueError(f'topic {topic!r}: already grouped or written')
            entries.append(entry)
        if not entries:
            raise ValueError('group(): no topics')
        group = TopicGroup(entries, capacity=self._queue_size // len(entries))
        for entry in entries:
            entry.group = group
        self._lanes.append(group)
        return group

    def write_columns(self, group: TopicGroup, count: int,
                      build: Callable[[], tuple]) -> bool:
        """
        Queue ``count`` instants of ``group``, their messages made by ``build()`` later.

        The cheap way for a node's ticks: the caller hands over what it published (its sampled
        rows, stamps and times) and the writer thread packs them all at once. No lock: call it
        for a group from one thread at a time.

        Parameters
        ----------
        group : TopicGroup
            From :meth:`group`.
        count : int
            Instants (m); they take the group's next m sequence numbers.
        build : callable
            ``build()`` -> (log_times, publish_times, columns): log_times and publish_times
            (m,) int64 ns since the epoch; columns one (m,) numpy array of a void dtype per
            topic of the group, in its order, each element a message's CDR bytes (as
            ``messages.StateCdr.pack_columns`` makes them). What it returns is checked.

        Returns
        -------
        bool
            As :meth:`write`, for them all (they are dropped together when the lane is full).

        """
        if self._closed or self._bag.error is not None:
            return False
        if group.lane is None:
            raise ValueError('write_columns: the group is not from group()')
        # close() may have run meanwhile (a signal handler): the writer thread takes the lanes
        # once more after it sets sealed, so a write appended before that is written.
        return group.append(count, build) and not self._bag.sealed

    def add_metadata(self, name: str, data: dict[str, str], repeat: bool = True) -> bool:
        """
        Queue an MCAP metadata record (e.g. the planner's parameters).

        Parameters
        ----------
        name : str
            Record name, e.g. ``'orientation_planner/parameters'``.
        data : dict of str to str
            Keys and values must be strings (MCAP metadata is a string map).
        repeat : bool
            Write it again at the start of every later file of the bag (a record about the
            whole run, such as the parameters), which keeps it in memory until :meth:`close`.
            False for records about a moment (a plan switch): written once, then forgotten.

        Returns
        -------
        bool
            False after :meth:`close` or an :attr:`error`. Metadata is never dropped.

        """
        if not isinstance(name, str) or not all(
                isinstance(key, str) and isinstance(value, str) for key, value in data.items()):
            raise TypeError('add_metadata: name and every key and value must be str')
        if self._closed or self._bag.error is not None:
            return False
        self._queue.put(QueuedMetadata(name, dict(data), repeat))
        return not self._bag.sealed

    def drain(self, timeout: Optional[float] = None) -> bool:
        """
        Wait until the writer thread has taken every message queued before this call.

        For producers faster than the disk that must not drop (an offline plan). Not for a
        signal handler (it takes a lock the writer thread may hold).

        Returns
        -------
        bool
            True if done within ``timeout`` seconds (None: no limit), or recording has stopped.

        """
        target = self._queue.queued_in
        lanes = [(group, group.queued) for group in list(self._lanes)]
        deadline = None if timeout is None else time.monotonic() + timeout
        while ((self._queue.queued_out < target or
                any(group.taken < queued for group, queued in lanes)) and self._bag.running):
            if deadline is not None and time.monotonic() >= deadline:
                return False
            self._bag.wake()
            time.sleep(0.001)
        return True

    def close(self, timeout: Optional[float] = 10.0) -> bool:
        """
        Finish the bag: last chunk, summary and footer, then ``metadata.yaml``.

        Idempotent: later calls (and a call from a signal handler while an earlier one runs)
        return at once. Safe from signal handlers and ``atexit``: it takes no lock that
        :meth:`write` holds.

        Parameters
        ----------
        timeout : float or None
            Seconds to wait for the writer thread to drain the queue and finish; None: no limit.

        Returns
        -------
        bool
            True if the writer thread is done (or never ran) within ``timeout``. The bag is
            complete if, in addition, :attr:`error` is None.

        """
        if not self._close_lock.acquire(blocking=False):
            return self._bag.done
        self._closed = True
        return self._bag.stop(timeout)

    def __enter__(self) -> 'BagRecorder':
        """Use as a context manager: close on exit."""
        return self

    def __exit__(self, *exc_info) -> None:
        """Close the bag."""
        self.close()
