"""
A bag's files and its writer thread: what the recorder's callers hand over, written to disk.

:class:`BagFiles` owns the bag directory, its ``.mcap`` files (one open at a time, each a
:class:`~orientation_planner.bag.mcap_writer.McapWriter`) and ``metadata.yaml``, and the one
thread that writes them. Every poll period the thread takes what the callers handed over
(:mod:`~orientation_planner.bag.handover`: the WriteQueue, then each group's lane), builds and
compresses the chunks, starts a new file when rosbag2 would (by size or duration), closes a
chunk once its oldest record waited long enough, and at the end finishes the last file and
writes ``metadata.yaml``. A file-system error stops the writing once, as :attr:`error`.
"""

import errno
import functools
import importlib.metadata
import logging
import os
from pathlib import Path
import threading
import time
from typing import Optional

from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
import numpy as np

from .handover import ColumnsItem, QueuedWrite, STOP, Topic, TopicGroup, WriteQueue
from .mcap_writer import McapWriter
from .rosbag2 import (bag_metadata, BagFileEntry, BagTopicEntry, rosbag2_record,
                      write_metadata_yaml)

__all__ = ['BagFiles', 'LIBRARY', 'POLL_PERIOD']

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
# The files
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


class BagFiles:
    """
    Write a bag directory from what the callers queue, in a thread of its own.

    Parameters
    ----------
    parent : Path
        Created if missing; the bag is ``parent/base``, or ``base_1``, ``base_2``... if taken.
    base : str
        The bag directory's name; its files are ``<bag name>_<i>.mcap``.
    queue : WriteQueue
        Shared with the callers.
    lanes : list of TopicGroup
        Append-only: the groups with a lane.
    topics : list of Topic
        Append-only: every declared topic; each new file gets them all.
    max_bytes, max_duration_ns, chunk_size, flush_period
        As BagRecorder's (``max_duration`` in ns); already checked.

    Notes
    -----
    If the directory or its first file cannot be made, :attr:`error` says why and no thread
    starts (:attr:`thread` is None).

    """

    def __init__(self, parent: Path, base: str, queue: WriteQueue,
                 lanes: list[TopicGroup], topics: list[Topic], *, max_bytes: int,
                 max_duration_ns: int, chunk_size: int, flush_period: float) -> None:
        """Create the bag directory and its first file, start the writer thread."""
        self._queue = queue
        self._lanes = lanes
        self._topic_list = topics
        self._max_bytes = max_bytes
        self._max_duration_ns = max_duration_ns
        self._chunk_size = min(chunk_size, max(4096, max_bytes // 4)) if max_bytes else chunk_size
        self._poll_period = min(POLL_PERIOD, flush_period / 4)
        # A chunk's first message waited up to a poll in the queue, and the look that closes the
        # chunk comes up to a poll late: closed at this age, it is on disk within flush_period.
        self._flush_age = flush_period - 2 * self._poll_period
        self._wake = threading.Event()  # set by wake(): look at the queue now
        self.error: Optional[str] = None
        self.sealed = False             # set by the writer thread: it takes no more items
        self._files = []
        self._file = None
        self._metadata = []             # (name, data) records, repeated in every file
        self._registered = 0            # entries of topics registered in the open file
        self.path = parent / base
        self.thread: Optional[threading.Thread] = None
        try:
            self.path = self._make_bag_dir(parent, base)
            self._open_file()
        except Exception as err:        # noqa: B902 - any failure only disables recording
            self._fail(f'cannot create bag {self.path}: {err}')
            self._close_file_quietly()
            return
        self.thread = threading.Thread(target=self._run, name='orientation_planner-recorder',
                                       daemon=True)
        self.thread.start()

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

    # ---- for the callers' side ----------------------------------------------------------

    @property
    def files(self) -> list[Path]:
        """Paths of the bag's ``.mcap`` files so far."""
        return [file.path for file in list(self._files)]

    @property
    def written(self) -> int:
        """Messages put into the bag (the open chunk included)."""
        return sum(file.count for file in list(self._files))

    @property
    def size(self) -> int:
        """Bytes of the bag's files on disk."""
        return sum(file.writer.size for file in list(self._files) if file.writer)

    @property
    def running(self) -> bool:
        """Whether the writer thread is writing (no error, not finished)."""
        return self.error is None and self.thread is not None and self.thread.is_alive()

    @property
    def done(self) -> bool:
        """Whether the writer thread has finished (or never ran)."""
        return self.thread is None or not self.thread.is_alive()

    def wake(self) -> None:
        """Have the writer thread look at the queue now, not at its next poll."""
        self._wake.set()

    def stop(self, timeout: Optional[float]) -> bool:
        """Queue STOP and wait ``timeout`` s (None: no limit) for the bag to be finished."""
        thread = self.thread
        if thread is None:
            return True
        self._queue.put(STOP)
        if thread is not threading.current_thread():
            thread.join(timeout)
        return not thread.is_alive()

    # ---- writer thread ------------------------------------------------------------------

    def _fail(self, message):
        """Record the first error, log it once, stop recording."""
        if self.error is None:
            self.error = message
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
        self.sealed = True
        self._drain()                   # what write() calls queued before sealed was set
        self._guard(self._finish_file)
        try:                            # also after an error: it lists what reached the disk
            write_metadata_yaml(self.path, self._bag_metadata())
        except Exception as err:        # noqa: B902
            self._fail(f'writing {self.path / "metadata.yaml"}: {err}')

    def _drain(self):
        """
        Write what waits in one guarded pass: the shared queue, then each lane.

        Returns whether the stop mark came. The pass is a list of writing steps, in order:
        a run of write() calls of one group, a metadata record, or one lane item.
        """
        steps, run, stop = [], None, False
        for item in self._queue.take():
            if item is STOP:
                stop = True
            elif isinstance(item, QueuedWrite):
                if run is not None and run[0].group is item.group:
                    run.append(item)
                else:
                    run = [item]
                    steps.append(functools.partial(self._write_run, item.group, run))
            else:
                run = None
                steps.append(functools.partial(self._write_metadata_record, item))
        for group in list(self._lanes):
            for item in group.take():
                steps.append(functools.partial(self._write_columns, group, item))
        if steps:
            self._guard(self._write_steps, steps)
        return stop

    def _guard(self, action, *args):
        """Run ``action`` unless recording failed; turn any exception into :attr:`error`."""
        if self.error is not None:
            return
        try:
            action(*args)
        except Exception as err:        # noqa: B902 - disk full, I/O error: stop, never raise
            name = self._file.path if self._file is not None else self.path
            self._fail(f'writing {name}: {err}')
            self._close_file_quietly()

    @staticmethod
    def _write_steps(steps):
        for step in steps:
            step()

    def _write_metadata_record(self, item):
        if item.repeat:
            self._metadata.append((item.name, item.data))
        self._write_metadata(item.name, item.data)

    def _write_run(self, group, writes):
        """Write write() calls (QueuedWrite) of one group."""
        for write in writes:
            self._split_if_due(write.log_time)
            self._add(group, self._file.writer.add_messages, write.log_time, write.publish_time,
                      write.sequence, self._channels(group), (write.data,))
            self._logged(write.log_time, write.log_time)

    def _write_columns(self, group: TopicGroup, item: ColumnsItem):
        """Write a lane item: the ``count`` instants ``build()`` makes (see write_columns)."""
        count = item.count
        log_times, publish_times, columns = item.build()
        log_times = np.asarray(log_times, dtype=np.int64)
        publish_times = np.asarray(publish_times, dtype=np.int64)
        if (len(columns) != len(group.entries) or log_times.shape != (count,) or
                publish_times.shape != (count,) or
                any(c.shape != (count,) or c.dtype.kind != 'V' for c in columns)):
            raise ValueError(f'write_columns: build() gave {len(columns)} columns of shapes '
                             f'{[c.shape for c in columns]} for {len(group.entries)} topics and '
                             f'{count} instants')
        sequences = ((item.sequence + np.arange(count, dtype=np.int64))
                     & 0xFFFFFFFF).astype(np.uint32)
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
            self._finish_file()
            self._open_file()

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
                schema_id = file.writer.add_schema(entry.msg_type, SchemaEncoding.ROS2,
                                                   entry.schema)
                file.schemas[entry.msg_type] = schema_id
            file.channels[entry.name] = file.writer.add_channel(
                entry.name, MessageEncoding.CDR, schema_id,
                {'offered_qos_profiles': entry.qos_text, 'topic_type_hash': entry.hash})
            self._registered += 1

    def _open_file(self):
        path = self.path / f'{self.path.name}_{len(self._files)}.mcap'
        file = _File(path)
        self._files.append(file)
        file.stream = _open_output(path)
        file.writer = McapWriter(file.stream, profile=Profile.ROS2, library=LIBRARY,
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
