"""
rosbag2-compatible MCAP bag writer: the node's inputs and outputs, recorded off its timer.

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
- messages in CDR from ``rclpy.serialization.serialize_message``; ``log_time`` is when the node
  received or published the message and ``publish_time`` its header stamp (both ns since the
  epoch; rosbag2 Jazzy puts the DDS source timestamp in ``publish_time``, this project the stamp);
- zstd-compressed chunks with message indexes, then a summary with statistics and chunk indexes
  (:class:`~orientation_planner.mcap_writer.McapWriter`, this package's own lean writer);
- a metadata record ``rosbag2`` holding the bag's metadata (as rosbag2 writes at the end of every
  file), plus any records added with :meth:`BagRecorder.add_metadata`.

Writing never blocks the caller: :meth:`BagRecorder.write` serialises in the caller's thread (or
takes CDR bytes as they are) and pushes them onto a bounded queue. For many instants of a
:class:`TopicGroup`, such as a node's ticks of pose, twist and accel,
:meth:`BagRecorder.write_columns` appends to that group's own bounded lane, without a lock, a
function that packs them all at once. One writer thread, looking at the queue and the lanes every
POLL_PERIOD, packs, builds, compresses and writes the chunks. Within one look the grouped topics
come after the others in the file; readers order by ``log_time`` through the message indexes.
"""

import atexit
import collections
import errno
import functools
import importlib.metadata
import logging
import os
from pathlib import Path
import threading
import time
import weakref

import numpy as np
from rclpy.serialization import serialize_message

from .mcap_writer import McapWriter
from .rosbag2 import (bag_metadata, BagFileEntry, BagTopicEntry, DEFAULT_CHUNK_SIZE, full_type,
                      msg_type_of, OfferedQos, qos_dicts, qos_yaml, rosbag2_record, schema_text,
                      type_hash, write_metadata_yaml)

__all__ = ['BagRecorder', 'LIBRARY', 'TopicGroup']

_LOG = logging.getLogger(__name__)

POLL_PERIOD = 0.1
"""Seconds between the writer thread's looks at its queue (100 ticks of a 1 kHz node)."""


def _library():
    """Header library string: this package, whose own writer wrote the file."""
    try:
        return f"orientation_planner {importlib.metadata.version('orientation_planner')}"
    except importlib.metadata.PackageNotFoundError:
        return 'orientation_planner 0.0.0'


LIBRARY = _library()
"""The MCAP header's library field, e.g. ``orientation_planner 0.1.0``."""


# --------------------------------------------------------------------------------------------
# The recorder
# --------------------------------------------------------------------------------------------

def _open_output(path):
    """Open one ``.mcap`` file for writing (tests replace this to simulate a full disk)."""
    return open(path, 'xb')


def _unlinked(stream):
    """Tell whether the open file behind ``stream`` has no name left on disk (deleted)."""
    try:
        return os.fstat(stream.fileno()).st_nlink == 0
    except (AttributeError, OSError, ValueError):    # not a real file (tests), or closed
        return False


class _Topic:
    """One recorded topic: what its channel carries, and the group it is written through."""

    __slots__ = ('name', 'msg_type', 'qos', 'qos_text', 'hash', 'schema', 'group')

    def __init__(self, name, msg_type, qos, hash_, schema):
        self.name = name
        self.msg_type = msg_type
        self.qos = qos_dicts(qos)           # for metadata.yaml
        self.qos_text = qos_yaml(qos)       # for the channel metadata
        self.hash = hash_
        self.schema = schema
        self.group = TopicGroup((self,))    # alone, until BagRecorder.group() puts it in one

    @property
    def count(self):
        """Messages of the topic written to the bag."""
        return self.group.count


class TopicGroup:
    """
    Topics whose messages are written together, one each per write, sharing times and sequence.

    The sequence number counts the group's writes (a gap shows drops). A topic alone is a group
    of one, written with :meth:`BagRecorder.write` through the recorder's shared queue.
    :meth:`BagRecorder.group` makes a group with a lane of its own: a deque of writes that
    :meth:`BagRecorder.write_columns` appends to without a lock, so one thread at a time may
    write a group (the node's tick thread).
    """

    __slots__ = ('entries', 'lane', 'capacity', 'sequence', 'queued', 'dropped', 'taken',
                 'count')

    def __init__(self, entries, capacity=None):
        """Group ``entries`` (_Topic objects); ``capacity``: a lane of that many instants."""
        self.entries = tuple(entries)
        self.lane = None if capacity is None else collections.deque()   # (build, seq, count)
        self.capacity = capacity
        self.sequence = 0       # instants written so far, dropped included (the writing thread)
        self.queued = 0         # instants appended to the lane (the writing thread)
        self.dropped = 0        # messages write_columns dropped (the writing thread)
        self.taken = 0          # instants the writer thread took from the lane
        self.count = 0          # instants in the bag (writer thread)

    @property
    def grouped(self):
        """Whether BagRecorder.group() made it (it is written with write_columns())."""
        return self.lane is not None

    @property
    def topics(self):
        """Return the grouped topic names, in the order write_columns takes their columns."""
        return tuple(entry.name for entry in self.entries)


class _File:
    """One ``.mcap`` file of the bag, open or finished (writer thread only)."""

    def __init__(self, path):
        self.path = path
        self.stream = None
        self.writer = None
        self.schemas = {}       # msg_type -> schema id
        self.channels = {}      # topic -> channel id
        self.group_channels = {}    # TopicGroup -> its channel ids
        self.start = None       # first and last log_time in the file, ns
        self.end = None
        self.dirty_since = None  # time.monotonic() of the oldest record not yet flushed

    @property
    def count(self):
        """Messages in the file (its open chunk included)."""
        return 0 if self.writer is None else self.writer.message_count


_STOP = object()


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

    Notes
    -----
    Nothing here raises into the caller because of the file system. If the directory cannot be
    created, or a write fails (disk full, I/O error), :attr:`error` is set once, a log line is
    emitted once, and the recorder stops: later :meth:`write` calls return False.
    :meth:`close` (idempotent, registered with ``atexit``, safe in a signal handler) finishes
    the MCAP file (summary, footer) and writes ``metadata.yaml``.

    """

    def __init__(self, record_dir, name='orientation_planner', *, max_bytes=0, max_duration=0.0,
                 queue_size=10000, max_queue_bytes=256 * 1024 * 1024, flush_period=1.0,
                 clock=time.time_ns, chunk_size=DEFAULT_CHUNK_SIZE):
        """Create the bag directory and its first file, start the writer thread."""
        for label, value in (('max_bytes', max_bytes), ('max_duration', max_duration)):
            if value < 0:
                raise ValueError(f'{label}: must be >= 0 (0: off), got {value!r}')
        for label, value in (('queue_size', queue_size), ('max_queue_bytes', max_queue_bytes),
                             ('flush_period', flush_period), ('chunk_size', chunk_size)):
            if not value > 0:
                raise ValueError(f'{label}: must be > 0, got {value!r}')
        self._max_bytes = int(max_bytes)
        self._max_duration_ns = int(round(max_duration * 1e9))
        self._queue_size = int(queue_size)
        self._max_queue_bytes = int(max_queue_bytes)
        self._flush_period = float(flush_period)
        self._poll_period = min(POLL_PERIOD, self._flush_period / 4)
        # A chunk's first message waited up to a poll in the queue, and the look that closes the
        # chunk comes up to a poll late: closed at this age, it is on disk within flush_period.
        self._flush_age = self._flush_period - 2 * self._poll_period
        self._clock = clock
        self._chunk_size = int(chunk_size)
        if self._max_bytes:
            self._chunk_size = min(self._chunk_size, max(4096, self._max_bytes // 4))

        # Caller side. The queue is a deque: append() never blocks, takes no Python lock (so
        # close() may append the stop mark from a signal handler that interrupted write()) and
        # wakes nobody: the writer thread looks every POLL_PERIOD s. Waking it per message
        # (a queue.Queue) cost more CPU than all the rest of recording: two GIL hand-overs each.
        self._queue = collections.deque()
        self._topics = {}
        self._topic_list = []           # append-only; the writer registers new entries
        self._lanes = []                # groups with a lane (append-only)
        self._write_lock = threading.Lock()
        self._queued_in = 0             # messages / bytes enqueued (under _write_lock)
        self._queued_in_bytes = 0
        self._dropped = 0
        self._closed = False
        self._sealed = False            # set by the writer thread: it takes no more items
        self._close_lock = threading.Lock()
        self._error = None
        self._wake = threading.Event()  # set by drain(): look at the queue now

        # Writer side (the writer thread alone, after __init__).
        self._queued_out = 0
        self._queued_out_bytes = 0
        self._files = []
        self._file = None
        self._metadata = []             # (name, data) records, repeated in every file
        self._registered = 0            # entries of _topic_list registered in the open file

        stamp = time.strftime('%Y_%m_%d-%H_%M_%S', time.localtime(clock() / 1e9))
        self._path = Path(record_dir) / f'{name}_{stamp}'
        self._thread = None
        try:
            self._path = self._make_bag_dir(Path(record_dir), f'{name}_{stamp}')
            self._open_file()
        except Exception as err:        # noqa: B902 - any failure only disables recording
            self._fail(f'cannot create bag {self._path}: {err}')
            self._close_file_quietly()
            return
        self._thread = threading.Thread(target=self._run, name='orientation_planner-recorder',
                                        daemon=True)
        self._thread.start()
        atexit.register(_close_at_exit, weakref.ref(self))

    @staticmethod
    def _make_bag_dir(parent, base):
        parent.mkdir(parents=True, exist_ok=True)
        for index in range(1000):
            path = parent / (base if index == 0 else f'{base}_{index}')
            try:
                path.mkdir()
            except FileExistsError:
                continue
            return path
        raise FileExistsError(errno.EEXIST, 'no free bag name', str(parent / base))

    # ---- properties ---------------------------------------------------------------------

    @property
    def path(self):
        """Bag directory (``pathlib.Path``); it may not exist if :attr:`error` is set."""
        return self._path

    @property
    def error(self):
        """First file-system error, as a message, or None while recording works."""
        return self._error

    @property
    def dropped(self):
        """Messages :meth:`write` and :meth:`write_columns` dropped: their queue was full."""
        return self._dropped + sum(group.dropped for group in list(self._lanes))

    @property
    def written(self):
        """Messages the writer thread has put into the bag (the open chunk included)."""
        return sum(file.count for file in list(self._files))

    @property
    def files(self):
        """Paths of the bag's ``.mcap`` files so far."""
        return [file.path for file in list(self._files)]

    @property
    def closed(self):
        """Whether :meth:`close` was called."""
        return self._closed

    def stats(self):
        """Counters as a dict: written, dropped, queued, files, bytes (on disk), error."""
        return {
            'written': self.written,
            'dropped': self.dropped,
            'queued': max(0, self._queued_in - self._queued_out) + sum(
                (group.queued - group.taken) * len(group.entries) for group in list(self._lanes)),
            'files': len(self._files),
            'bytes': sum(file.writer.size for file in list(self._files) if file.writer),
            'error': self._error,
        }

    # ---- caller API ---------------------------------------------------------------------

    def add_topic(self, topic, msg_type, qos=None):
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
        entry = _Topic(topic, msg_type, qos, type_hash(msg_type),
                       schema_text(msg_type).encode('utf-8'))
        self._topics[topic] = entry
        self._topic_list.append(entry)

    def write(self, topic, message, log_time_ns=None, publish_time_ns=None):
        """
        Queue one message for the bag; never blocks, never raises for file-system trouble.

        Parameters
        ----------
        topic : str
            A topic from :meth:`add_topic`; a message object on an undeclared topic declares
            it with default QoS.
        message : ROS message, bytes, bytearray or memoryview
            A message object (serialised here, in the caller's thread, by
            ``rclpy.serialization.serialize_message``) or its CDR bytes.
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
        if self._closed or self._error is not None:
            return False
        entry = self._topics.get(topic)
        if isinstance(message, (bytes, bytearray, memoryview)):
            if entry is None:
                raise ValueError(f'topic {topic!r}: call add_topic() before writing bytes')
            data = bytes(message)
        else:
            msg_type = msg_type_of(message)
            if entry is None:
                self.add_topic(topic, msg_type)
                entry = self._topics[topic]
            elif entry.msg_type != msg_type:
                raise TypeError(f'topic {topic!r}: records {entry.msg_type}, got {msg_type}')
            data = serialize_message(message)
            if publish_time_ns is None:
                stamp = getattr(getattr(message, 'header', None), 'stamp', None)
                if stamp is not None:
                    publish_time_ns = stamp.sec * 10 ** 9 + stamp.nanosec
        if entry.group.grouped:
            raise ValueError(f'topic {topic!r}: in a group, written with write_columns()')
        if log_time_ns is None:
            log_time_ns = self._clock()
        return self._enqueue(entry.group, data, int(log_time_ns),
                             int(log_time_ns if publish_time_ns is None else publish_time_ns))

    def group(self, topics):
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

    def write_columns(self, group, count, build):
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
        if self._closed or self._error is not None:
            return False
        if group.lane is None:
            raise ValueError('write_columns: the group is not from group()')
        sequence = group.sequence
        group.sequence = (sequence + count) & 0xFFFFFFFF
        if group.queued - group.taken + count > group.capacity:
            group.dropped += count * len(group.entries)
            return False
        group.queued += count
        group.lane.append((build, sequence, count))
        # close() may have run meanwhile (a signal handler): the writer thread takes the lanes
        # once more after it sets _sealed, so a write appended before that is written.
        return not self._sealed

    def _enqueue(self, group, data, log_time_ns, publish_time_ns):
        """Give a write() its sequence number; queue it unless the queue is full."""
        with self._write_lock:
            sequence = group.sequence
            group.sequence = (sequence + 1) & 0xFFFFFFFF
            if (self._queued_in - self._queued_out >= self._queue_size or
                    self._queued_in_bytes - self._queued_out_bytes + len(data)
                    > self._max_queue_bytes):
                self._dropped += 1
                return False
            self._queued_in += 1
            self._queued_in_bytes += len(data)
            item = [group, (data, log_time_ns, publish_time_ns, sequence, len(data)), False]
            self._queue.append(item)
        # close() may have run meanwhile (a signal handler): the writer's last look at the queue
        # comes after it sets _sealed, so an item it has not taken by then is lost.
        return not self._sealed or item[2]

    def add_metadata(self, name, data, repeat=True):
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
        if self._closed or self._error is not None:
            return False
        self._queue.append((name, dict(data), repeat))
        return not self._sealed

    def drain(self, timeout=None):
        """
        Wait until the writer thread has taken every message queued before this call.

        For producers faster than the disk that must not drop (an offline plan). Not for a
        signal handler (it takes a lock the writer thread may hold).

        Returns
        -------
        bool
            True if done within ``timeout`` seconds (None: no limit), or recording has stopped.

        """
        target = self._queued_in
        lanes = [(group, group.queued) for group in list(self._lanes)]
        deadline = None if timeout is None else time.monotonic() + timeout
        while ((self._queued_out < target or any(group.taken < queued for group, queued in lanes))
               and self._error is None and self._thread is not None
               and self._thread.is_alive()):
            if deadline is not None and time.monotonic() >= deadline:
                return False
            self._wake.set()
            time.sleep(0.001)
        return True

    def close(self, timeout=10.0):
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
            return self._thread is None or not self._thread.is_alive()
        self._closed = True
        thread = self._thread
        if thread is None:
            return True
        self._queue.append(_STOP)
        if thread is not threading.current_thread():
            thread.join(timeout)
        return not thread.is_alive()

    def __enter__(self):
        """Use as a context manager: close on exit."""
        return self

    def __exit__(self, *exc_info):
        """Close the bag."""
        self.close()

    # ---- writer thread ------------------------------------------------------------------

    def _fail(self, message):
        """Record the first error, log it once, stop recording."""
        if self._error is None:
            self._error = message
            _LOG.error('recording stopped: %s', message)

    def _run(self):
        while True:
            stop = self._drain()
            file = self._file
            if (file is not None and file.dirty_since is not None and
                    time.monotonic() - file.dirty_since >= self._flush_age):
                self._guard(self._flush_chunk)
            if stop:
                break
            self._wake.wait(self._poll_period)
            self._wake.clear()
        self._sealed = True
        self._drain()                   # what write() calls queued before _sealed was set
        self._guard(self._finish_file)
        try:                            # also after an error: it lists what reached the disk
            self._write_metadata_yaml()
        except Exception as err:        # noqa: B902
            self._fail(f'writing {self._path / "metadata.yaml"}: {err}')

    def _drain(self):
        """
        Write what waits in one guarded pass: the shared queue, then each lane.

        Returns whether the stop mark came. The pass is a list of writing steps, in order:
        a run of write() calls of one group, a metadata record, or one lane item.
        """
        pending, steps, stop = self._queue, [], False
        while pending:
            item = pending.popleft()
            if item is _STOP:
                stop = True
                continue
            if isinstance(item, list):  # write(): [group, (data, log, publish, seq, size), taken]
                group, write, _ = item
                item[2] = True          # taken (see _enqueue())
                self._queued_out += 1
                self._queued_out_bytes += write[4]
                if steps and steps[-1].args[0] is group:
                    steps[-1].args[1].append(write)
                else:
                    steps.append(functools.partial(self._write_run, group, [write]))
            else:
                steps.append(functools.partial(self._write_metadata_record, *item))
        for group in list(self._lanes):
            lane = group.lane
            for _ in range(len(lane)):
                build, sequence, count = lane.popleft()
                group.taken += count
                steps.append(functools.partial(self._write_columns, group, build, sequence,
                                               count))
        if steps:
            self._guard(self._write_steps, steps)
        return stop

    def _guard(self, action, *args):
        """Run ``action`` unless recording failed; turn any exception into :attr:`error`."""
        if self._error is not None:
            return
        try:
            action(*args)
        except Exception as err:        # noqa: B902 - disk full, I/O error: stop, never raise
            name = self._file.path if self._file is not None else self._path
            self._fail(f'writing {name}: {err}')
            self._close_file_quietly()

    @staticmethod
    def _write_steps(steps):
        for step in steps:
            step()

    def _write_metadata_record(self, name, data, repeat):
        if repeat:
            self._metadata.append((name, data))
        self._write_metadata(name, data)

    def _write_run(self, group, writes):
        """Write write() calls of one group, each (data, log_time, publish_time, seq, size)."""
        for data, log_time, publish_time, sequence, _ in writes:
            self._split_if_due(log_time)
            self._add(group, self._file.writer.add_messages, log_time, publish_time, sequence,
                      self._channels(group), (data,))
            self._logged(log_time, log_time)

    def _write_columns(self, group, build, sequence, count):
        """Write a lane item: the ``count`` instants ``build()`` makes (see write_columns)."""
        log_times, publish_times, columns = build()
        log_times = np.asarray(log_times, dtype=np.int64)
        publish_times = np.asarray(publish_times, dtype=np.int64)
        if (len(columns) != len(group.entries) or log_times.shape != (count,) or
                publish_times.shape != (count,) or
                any(c.shape != (count,) or c.dtype.kind != 'V' for c in columns)):
            raise ValueError(f'write_columns: build() gave {len(columns)} columns of shapes '
                             f'{[c.shape for c in columns]} for {len(group.entries)} topics and '
                             f'{count} instants')
        sequences = ((sequence + np.arange(count, dtype=np.int64)) & 0xFFFFFFFF).astype(np.uint32)
        done = 0
        while done < count:
            self._split_if_due(int(log_times[done]))
            end = count
            if self._max_duration_ns:   # the piece ends before the first message due
                start = self._file.start
                start = log_times[done] if start is None else min(start, log_times[done])
                due = np.flatnonzero(log_times[done:] - start > self._max_duration_ns)
                end = done + int(due[0]) if len(due) and due[0] > 0 else end
            part = slice(done, end)
            # It stops where a chunk closes: the size rule is looked at again.
            taken = self._add(group, self._file.writer.add_columns, self._channels(group),
                              sequences[part], log_times[part], publish_times[part],
                              [c[part] for c in columns])
            logged = log_times[done:done + taken]
            self._logged(int(logged.min()), int(logged.max()))
            done += taken

    def _add(self, group, add, *args):
        """Call the open file's writer method ``add``; count the instants of ``group`` it took."""
        writer = self._file.writer
        before = writer.message_count
        try:
            return add(*args)
        finally:    # what the chunks took, even if closing one failed (a full disk)
            group.count += (writer.message_count - before) // len(group.entries)

    def _split_if_due(self, log_time):
        """rosbag2's rule: a new file before the message that is due (by size or duration)."""
        file = self._file
        if file.count and (
                (self._max_bytes and file.writer.size >= self._max_bytes) or
                (self._max_duration_ns and log_time - file.start > self._max_duration_ns)):
            self._split()

    def _logged(self, first, last):
        """Widen the open file's log_time range to [first, last] (messages it took)."""
        file = self._file
        file.start = first if file.start is None else min(file.start, first)
        file.end = last if file.end is None else max(file.end, last)

    def _channels(self, group):
        """Ready the open file for messages of ``group`` (topics, dirty time): channel ids."""
        file = self._file
        self._register_topics()
        if file.dirty_since is None:
            file.dirty_since = time.monotonic()
        channels = file.group_channels.get(group)
        if channels is None:
            channels = file.group_channels[group] = tuple(
                file.channels[entry.name] for entry in group.entries)
        return channels

    def _write_metadata(self, name, data):
        file = self._file
        file.writer.add_metadata(name, data)
        if file.dirty_since is None:
            file.dirty_since = time.monotonic()

    def _flush_chunk(self):
        """
        Close the open chunk and hand everything written so far to the OS.

        Data the OS has survives the death of the process (SIGKILL), not a power cut: the
        file is not fsynced here, only when it is finished.
        """
        file = self._file
        file.writer.flush()
        file.stream.flush()
        file.dirty_since = None
        if _unlinked(file.stream):
            raise OSError('the file was deleted (its bag directory removed?): what it held and '
                          'all that follows is lost')

    def _register_topics(self):
        """Give every declared topic its schema and channel in the open file."""
        file = self._file
        while self._registered < len(self._topic_list):
            entry = self._topic_list[self._registered]
            schema_id = file.schemas.get(entry.msg_type)
            if schema_id is None:
                schema_id = file.writer.add_schema(entry.msg_type, 'ros2msg', entry.schema)
                file.schemas[entry.msg_type] = schema_id
            file.channels[entry.name] = file.writer.add_channel(
                entry.name, 'cdr', schema_id, {'offered_qos_profiles': entry.qos_text,
                                               'topic_type_hash': entry.hash})
            self._registered += 1

    def _open_file(self):
        path = self._path / f'{self._path.name}_{len(self._files)}.mcap'
        file = _File(path)
        self._files.append(file)
        file.stream = _open_output(path)
        file.writer = McapWriter(file.stream, profile='ros2', library=LIBRARY,
                                 chunk_size=self._chunk_size)
        self._file = file
        self._registered = 0
        self._register_topics()
        for name, data in self._metadata:
            file.writer.add_metadata(name, data)

    def _finish_file(self):
        """rosbag2's last records of a file (its metadata record), summary, footer, close."""
        file = self._file
        self._register_topics()
        file.writer.add_metadata('rosbag2', rosbag2_record(self._bag_metadata()))
        file.writer.finish()
        file.dirty_since = None
        stream, file.stream = file.stream, None
        stream.flush()
        if hasattr(stream, 'fileno'):
            os.fsync(stream.fileno())
        stream.close()

    def _split(self):
        self._finish_file()
        self._open_file()

    def _close_file_quietly(self):
        file = self._file
        if file is not None and file.stream is not None:
            stream, file.stream = file.stream, None
            try:
                stream.close()
            except Exception:           # noqa: B902 - the error is already recorded
                pass

    def _bag_metadata(self):
        """Build the bag's metadata from what is on disk (see :func:`bag_metadata`)."""
        return bag_metadata(
            [BagFileEntry(file.path.name, file.start, file.end, file.count)
             for file in self._files],
            [BagTopicEntry(entry.name, entry.msg_type, entry.qos, entry.hash, entry.count)
             for entry in self._topic_list])

    def _write_metadata_yaml(self):
        write_metadata_yaml(self._path, self._bag_metadata())
