"""
Read rosbag2 MCAP logs: a bag directory (metadata.yaml plus .mcap files) or one .mcap file.

A file is opened without being loaded (:class:`McapFile`): its channels, chunks, message
counts and metadata records come from its summary, or, for a file cut short by a crash (no
footer, a torn last chunk), from one pass over its records that skips the chunks' contents;
everything up to the cut is read and ``problem`` says why it ended. Messages are read a chunk
at a time and a channel at a time (:class:`MessageBatch`), through the chunks' message indexes,
and stay serialised (CDR) until asked for: :func:`stamped_values` takes the numbers of
fixed-layout stamped messages (pose, twist, accel) out of a whole batch at once; the ROS side
deserialises messages (:mod:`orientation_planner.ros.log_messages`), so logs with types this
machine lacks can still be listed and counted. :class:`LogFiles` is a whole log;
:func:`read_log` holds all of it in memory (:class:`Log`).
"""

from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
import struct
from typing import Iterable, Iterator

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Metadata, Schema
from mcap.reader import SeekingReader
from mcap.writer import MCAP0_MAGIC as MAGIC
import numpy as np
import yaml

from ..errors import PlanningError

_RECORD = struct.Struct('<BQ')                  # opcode, content length
_CHUNK_HEAD = struct.Struct('<QQQI')            # start, end, uncompressed size, CRC
_MESSAGE_DATA = 31                              # a message record's bytes before its data
_MESSAGE_FIELDS = 22                            # channel, sequence, log and publish time


@dataclass(frozen=True)
class LogMessage:
    """One recorded message: topic, type ('pkg/msg/Type'), times in ns, CDR bytes."""

    topic: str
    type: str
    log_time: int
    publish_time: int
    data: bytes


def topic_matches(topic: str, name: str) -> bool:
    """
    Tell whether log topic ``topic`` is the topic ``name`` given by a user.

    An absolute name (``/robot/pose``) is that topic; a relative one (``pose``, ``robot/pose``)
    is it in any namespace (``/pose``, ``/demo/pose``): the node's topics are relative to its
    namespace. Topics logged without a leading slash (offline plans) are taken as absolute.
    """
    full = topic if topic.startswith('/') else '/' + topic
    return full == name if name.startswith('/') else full.endswith('/' + name)


@dataclass
class Log:
    """Everything read from a log: messages in file order, topic types, metadata records."""

    files: list
    messages: list = field(default_factory=list)
    topics: dict = field(default_factory=dict)
    channel_metadata: dict = field(default_factory=dict)   # topic -> the channel's metadata
    metadata: dict = field(default_factory=dict)
    truncated_files: list = field(default_factory=list)   # (path, why) pairs

    @property
    def truncated(self) -> bool:
        """Tell whether any file ended before its footer (a crash or a kill)."""
        return bool(self.truncated_files)

    def on(self, topic: str) -> list[LogMessage]:
        """Return the messages of one topic (see :func:`topic_matches`), in log-time order."""
        return sorted((m for m in self.messages if topic_matches(m.topic, topic)),
                      key=lambda m: m.log_time)


def mcap_files(path: str | Path) -> list[Path]:
    """List the .mcap files of a log: a bag directory (in metadata.yaml order) or one file."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise PlanningError(f'{path}: no such log (expected a bag directory or an .mcap file)')
    metadata = path / 'metadata.yaml'
    if metadata.is_file():
        try:
            info = yaml.safe_load(metadata.read_text())['rosbag2_bagfile_information']
            listed = [path / name for name in info.get('relative_file_paths', [])]
        except (yaml.YAMLError, KeyError, TypeError):
            listed = []
        present = [p for p in listed if p.is_file()]
        if present:
            return present
    found = sorted(path.glob('*.mcap'), key=_split_index)
    if not found:
        raise PlanningError(f'{path}: a directory without .mcap files')
    return found


def _split_index(path):
    """Sort key for rosbag2 split files name_0.mcap, name_1.mcap, ... (numerically)."""
    stem, _, index = path.stem.rpartition('_')
    return (stem, int(index)) if index.isdigit() else (path.stem, -1)


# --- one file ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class ChannelInfo:
    """A channel of a file: topic, message type ('pkg/msg/Type'), the channel's metadata."""

    topic: str
    type: str
    metadata: dict


@dataclass
class _Chunk:
    """Where a chunk's records are (file offsets) and which channels it holds."""

    offset: int                 # of the chunk record (of the first record, for bare messages)
    start: int                  # log-time range of its messages, ns
    end: int
    compression: str            # '' for bare messages outside chunks
    size: int                   # uncompressed
    data_offset: int            # of its (compressed) records
    data_length: int
    indexes: dict               # channel id -> offset of its MessageIndex record
    positions: dict = None      # channel id -> (log_time, offset) rows, if read from the records


@dataclass(frozen=True)
class MessageBatch:
    """
    Messages of one channel from one chunk, still serialised, in log-time order.

    log_times and publish_times (m,) int64 ns; message i's CDR bytes are
    ``data[starts[i]:starts[i] + sizes[i]]`` (``data``: the chunk's records).
    """

    topic: str
    type: str
    log_times: np.ndarray
    publish_times: np.ndarray
    data: bytes
    starts: np.ndarray
    sizes: np.ndarray

    def __len__(self) -> int:
        """Return the number of messages m."""
        return len(self.starts)

    def messages(self) -> list[LogMessage]:
        """Return the batch as LogMessage objects."""
        return [LogMessage(self.topic, self.type, int(log), int(publish),
                           bytes(self.data[start:start + size]))
                for log, publish, start, size in zip(self.log_times, self.publish_times,
                                                     self.starts, self.sizes)]


def _take(buffer, at, dtype, count=None):
    """Values of ``dtype`` at byte offsets ``at`` (m,) of ``buffer`` (uint8): (m,), (m, count)."""
    width = np.dtype(dtype).itemsize * (count or 1)
    rows = buffer[np.asarray(at, dtype=np.int64)[:, None] + np.arange(width)].view(dtype)
    return rows[:, 0] if count is None else rows


def _decompress(compression, data, size):
    if compression == '':
        return bytes(data)
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise PlanningError(f'chunk compression {compression!r} is not supported')


def _records(data, start=0, end=None):
    """Yield (opcode, offset, content length) of the whole records in ``data[start:end]``."""
    end = len(data) if end is None else end
    offset = start
    while offset + _RECORD.size <= end:
        opcode, length = _RECORD.unpack_from(data, offset)
        if offset + _RECORD.size + length > end:
            return
        yield opcode, offset, length
        offset += _RECORD.size + length


def _body(data, offset, length):
    """Return a record's content as a mcap ReadDataStream."""
    start = offset + _RECORD.size
    return ReadDataStream(BytesIO(data[start:start + length]))


class McapFile:
    """
    One .mcap file for reading without loading it: channels, chunks, counts, metadata records.

    From the file's summary when it has one, else from one pass over its records (a file cut by
    a crash: up to the cut). ``problem`` is None for a complete file, else why it ended early.
    PlanningError if the file is not MCAP.
    """

    def __init__(self, path: Path) -> None:
        """Open ``path``: read its summary, or scan its records up to the cut."""
        self.path = Path(path)
        self.channels: dict[int, ChannelInfo] = {}
        self.chunks: list[_Chunk] = []
        self.metadata_offsets: list[tuple[str, int]] = []     # (name, record offset)
        self.counts: dict[int, int] = {}                     # channel id -> messages
        self.time_range: tuple[int, int] | None = None        # log times, ns
        self.problem: str | None = None
        self._schemas: dict[int, str] = {}
        with open(self.path, 'rb') as stream:
            head = stream.read(len(MAGIC))
            if head != MAGIC[:len(head)]:
                raise PlanningError(f'{self.path}: not an MCAP file (it starts with '
                                    f'{head!r}, not the MCAP magic)')
            if len(head) < len(MAGIC) or not self._read_summary(stream):
                self._scan(stream)

    # -- from the summary

    def _read_summary(self, stream) -> bool:
        """Take channels, chunks and counts from the summary; False if there is none to use."""
        stream.seek(0)
        try:
            summary = SeekingReader(stream).get_summary()
        except Exception:       # noqa: B902  no footer: a cut file (mcap raises several kinds)
            return False
        if summary is None or summary.statistics is None or (
                summary.statistics.message_count and not summary.chunk_indexes):
            return False
        schemas = {i: schema.name for i, schema in summary.schemas.items()}
        for i, channel in summary.channels.items():
            self.channels[i] = ChannelInfo(channel.topic, schemas.get(channel.schema_id, ''),
                                           dict(channel.metadata))
        self.chunks = [self._indexed(index) for index in summary.chunk_indexes]
        self.metadata_offsets = [(m.name, m.offset) for m in summary.metadata_indexes]
        statistics = summary.statistics
        self.counts = dict(statistics.channel_message_counts)
        if statistics.message_count:
            self.time_range = (statistics.message_start_time, statistics.message_end_time)
        return True

    @staticmethod
    def _indexed(index: ChunkIndex) -> _Chunk:
        head = _RECORD.size + _CHUNK_HEAD.size + 4 + len(index.compression.encode()) + 8
        return _Chunk(index.chunk_start_offset, index.message_start_time, index.message_end_time,
                      index.compression, index.uncompressed_size, index.chunk_start_offset + head,
                      index.compressed_size, dict(index.message_index_offsets))

    # -- from the records, up to the cut

    def _scan(self, stream) -> None:
        """Find the chunks, their indexes, channels and metadata records, skipping contents."""
        stream.seek(0, 2)
        size = stream.tell()
        offset, complete, bare = len(MAGIC), False, None
        while not complete:
            stream.seek(offset)
            head = stream.read(_RECORD.size)
            if len(head) < _RECORD.size:
                break
            opcode, length = _RECORD.unpack(head)
            if offset + _RECORD.size + length > size:
                self.problem = f'cut inside a record at byte {offset}'
                break
            if opcode != Opcode.MESSAGE and bare is not None:
                self.chunks.append(bare)
                bare = None
            if opcode == Opcode.CHUNK:
                self.chunks.append(self._chunk_head(stream, offset, length))
            elif opcode == Opcode.MESSAGE_INDEX and self.chunks:
                channel_id, = struct.unpack('<H', stream.read(2))
                self.chunks[-1].indexes[channel_id] = offset
            elif opcode == Opcode.MESSAGE:
                bare = bare or _Chunk(offset, 0, 0, '', 0, offset, 0, {}, None)
                bare.data_length = offset + _RECORD.size + length - bare.offset
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.METADATA):
                self._top_level(opcode, offset, stream.read(length))
            elif opcode in (Opcode.DATA_END, Opcode.FOOTER):
                complete = True
            elif opcode == 0:           # no record has it: zeros the disk left after a crash
                self.problem = f'not a record at byte {offset} (opcode 0)'
                break
            offset += _RECORD.size + length
        if bare is not None:
            self.chunks.append(bare)
        if not complete and self.problem is None:
            self.problem = 'no footer'
        self._count_scanned(stream)

    def _chunk_head(self, stream, offset, length):
        start, end, uncompressed, _ = _CHUNK_HEAD.unpack(stream.read(_CHUNK_HEAD.size))
        name_length, = struct.unpack('<I', stream.read(4))
        compression = stream.read(name_length).decode()
        data_length, = struct.unpack('<Q', stream.read(8))
        data_offset = offset + _RECORD.size + _CHUNK_HEAD.size + 4 + name_length + 8
        return _Chunk(offset, start, end, compression, uncompressed, data_offset, data_length, {})

    def _top_level(self, opcode, offset, content):
        record = ReadDataStream(BytesIO(content))
        if opcode == Opcode.METADATA:
            self.metadata_offsets.append((Metadata.read(record).name, offset))
        else:
            self._learn(opcode, record)

    def _learn(self, opcode, record):
        """Note a Schema or Channel record (ReadDataStream of its content)."""
        if opcode == Opcode.SCHEMA:
            schema = Schema.read(record)
            self._schemas[schema.id] = schema.name
        else:
            channel = Channel.read(record)
            self.channels.setdefault(channel.id, ChannelInfo(
                channel.topic, self._schemas.get(channel.schema_id, ''), dict(channel.metadata)))

    def _count_scanned(self, stream) -> None:
        """Count a scanned file's messages, its log-time range, the channels inside its chunks."""
        for chunk in self.chunks:
            if not chunk.indexes or set(chunk.indexes) - set(self.channels):
                self._read_records(stream, chunk)
            for channel_id, rows in self._chunk_positions(stream, chunk, None).items():
                self.counts[channel_id] = self.counts.get(channel_id, 0) + len(rows)
                if len(rows):
                    first, last = int(rows[:, 0].min()), int(rows[:, 0].max())
                    low, high = self.time_range or (first, last)
                    self.time_range = (min(low, first), max(high, last))

    def _read_records(self, stream, chunk) -> None:
        """Learn a chunk's schemas and channels from its records; index it if it has none."""
        data = self._chunk_data(stream, chunk)
        positions = {}
        for opcode, offset, length in _records(data):
            if opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                self._learn(opcode, _body(data, offset, length))
            elif opcode == Opcode.MESSAGE and not chunk.indexes:
                channel_id, _, log_time = struct.unpack_from('<HIQ', data, offset + _RECORD.size)
                positions.setdefault(channel_id, []).append((log_time, offset))
        if not chunk.indexes:
            chunk.positions = {channel_id: np.array(rows, dtype=np.uint64).reshape(-1, 2)
                               for channel_id, rows in positions.items()}

    # -- reading

    def _chunk_data(self, stream, chunk) -> bytes:
        stream.seek(chunk.data_offset)
        return _decompress(chunk.compression, stream.read(chunk.data_length), chunk.size)

    def _chunk_positions(self, stream, chunk, channel_ids) -> dict:
        """Channel id -> (log_time, record offset) rows (k, 2) uint64 of a chunk's messages."""
        if chunk.positions is not None:
            return {c: rows for c, rows in chunk.positions.items()
                    if channel_ids is None or c in channel_ids}
        positions = {}
        for channel_id, offset in chunk.indexes.items():
            if channel_ids is None or channel_id in channel_ids:
                stream.seek(offset + _RECORD.size)
                channel, size = struct.unpack('<HI', stream.read(6))
                positions[channel_id] = np.frombuffer(stream.read(size), '<u8').reshape(-1, 2)
        return positions

    def holds(self, chunk: _Chunk, channel_ids: Iterable[int]) -> bool:
        """Tell whether ``chunk`` has messages of any of ``channel_ids``."""
        held = chunk.positions if chunk.positions is not None else chunk.indexes
        return any(c in held for c in channel_ids)

    def batches(self, channel_ids: list[int], chunks: list[_Chunk] | None = None,
                order: str = 'log_time') -> Iterator[MessageBatch]:
        """
        Yield the messages of ``channel_ids``: a batch per chunk and channel, chunk by chunk.

        ``chunks``: those to read (default all, in file order). Within a batch the messages
        are in log-time order, or with ``order='file'`` as they lie in the file.
        """
        with open(self.path, 'rb') as stream:
            for chunk in self.chunks if chunks is None else chunks:
                if not self.holds(chunk, channel_ids):
                    continue
                data = self._chunk_data(stream, chunk)
                buffer = np.frombuffer(data, np.uint8)
                for channel_id, rows in self._chunk_positions(stream, chunk,
                                                              channel_ids).items():
                    rows = rows[np.lexsort((rows[:, 1], rows[:, 0]) if order == 'log_time'
                                           else (rows[:, 1],))]
                    yield self._batch(channel_id, data, buffer, rows)

    def _batch(self, channel_id, data, buffer, rows) -> MessageBatch:
        offsets = rows[:, 1].astype(np.int64)
        if len(offsets) and (np.any(offsets + _MESSAGE_DATA > len(data)) or
                             np.any(buffer[offsets] != Opcode.MESSAGE)):
            raise PlanningError(f'{self.path}: a message index points outside its chunk')
        channel = self.channels[channel_id]
        sizes = _take(buffer, offsets + 1, '<u8').astype(np.int64) - _MESSAGE_FIELDS
        return MessageBatch(channel.topic, channel.type, rows[:, 0].astype(np.int64),
                            _take(buffer, offsets + 23, '<u8').astype(np.int64), data,
                            offsets + _MESSAGE_DATA, sizes)

    def time_span(self, channel_id: int) -> tuple[int, int] | None:
        """First and last log time (ns) of a channel's messages, from the chunks at the ends."""
        chunks = [c for c in self.chunks if self.holds(c, (channel_id,))]
        if not chunks:
            return None
        with open(self.path, 'rb') as stream:
            times = [self._chunk_positions(stream, chunk, (channel_id,))[channel_id][:, 0]
                     for chunk in (min(chunks, key=lambda c: c.start),
                                   max(chunks, key=lambda c: c.end))]
        return int(min(t.min() for t in times)), int(max(t.max() for t in times))

    def metadata(self) -> Iterator[tuple[int, str, dict]]:
        """Yield the metadata records as (file offset, name, dict), in file order."""
        with open(self.path, 'rb') as stream:
            for _, offset in sorted(self.metadata_offsets, key=lambda item: item[1]):
                stream.seek(offset)
                _, length = _RECORD.unpack(stream.read(_RECORD.size))
                record = Metadata.read(ReadDataStream(BytesIO(stream.read(length))))
                yield offset, record.name, dict(record.metadata)


class FileStream:
    """
    The messages and metadata records of one .mcap file, in file order, a chunk at a time.

    Iterating yields LogMessage objects and ``(name, dict)`` metadata pairs. Afterwards
    ``topics`` (topic -> type), ``channel_metadata`` (topic -> dict) and ``problem`` (None for a
    complete file, else why it ended early: no footer, or where it was cut) are set.
    """

    def __init__(self, file: Path) -> None:
        """Stream ``file`` (a path) when iterated."""
        self.file = file
        self.topics, self.channel_metadata, self.problem = {}, {}, None

    def __iter__(self) -> Iterator[LogMessage | tuple[str, dict]]:
        """Yield the records up to the end or the cut."""
        mcap = McapFile(self.file)
        self.problem = mcap.problem
        for channel in mcap.channels.values():
            self.topics.setdefault(channel.topic, channel.type)
            self.channel_metadata.setdefault(channel.topic, channel.metadata)
        records = list(mcap.metadata())
        for chunk in sorted(mcap.chunks, key=lambda c: c.offset):
            while records and records[0][0] < chunk.offset:
                yield records.pop(0)[1:]
            batches = mcap.batches(list(mcap.channels), [chunk], order='file')
            pairs = [(start, message) for batch in batches
                     for start, message in zip(batch.starts, batch.messages())]
            yield from (message for _, message in sorted(pairs, key=lambda pair: pair[0]))
        yield from (record[1:] for record in records)


def read_log(path: str | Path) -> Log:
    """Read every message and metadata record of a log -> Log (tolerates truncated files)."""
    log = Log(files=mcap_files(path))
    for file in log.files:
        stream = FileStream(file)
        for item in stream:
            if isinstance(item, LogMessage):
                log.messages.append(item)
            else:
                log.metadata[item[0]] = item[1]
        if stream.problem is not None:
            log.truncated_files.append((file, stream.problem))
        for topic, type_name in stream.topics.items():
            log.topics.setdefault(topic, type_name)
            log.channel_metadata.setdefault(topic, stream.channel_metadata[topic])
    return log


class LogFiles:
    """
    A log opened for reading: its files (McapFile each), topics, counts, metadata records.

    Nothing but the summaries (or, of a cut file, its record heads) is read until messages are
    asked for: ``batches`` reads the chunks that hold the topics asked for, one at a time.
    """

    def __init__(self, path: str | Path) -> None:
        """Open the log at ``path`` (PlanningError: no log there, or not MCAP)."""
        self.path = Path(path)
        self.files = [McapFile(file) for file in mcap_files(path)]
        self.topics: dict[str, str] = {}
        self.channel_metadata: dict[str, dict] = {}
        self.counts: dict[str, int] = {}
        for file in self.files:
            for channel_id, channel in file.channels.items():
                self.topics.setdefault(channel.topic, channel.type)
                self.channel_metadata.setdefault(channel.topic, channel.metadata)
                self.counts[channel.topic] = (self.counts.get(channel.topic, 0)
                                              + file.counts.get(channel_id, 0))
        self._metadata = None

    @property
    def truncated_files(self) -> list[tuple[Path, str]]:
        """(path, why) of each file that ended before its footer."""
        return [(file.path, file.problem) for file in self.files if file.problem is not None]

    @property
    def truncated(self) -> bool:
        """Tell whether any file ended before its footer (a crash or a kill)."""
        return any(file.problem is not None for file in self.files)

    @property
    def metadata(self) -> dict[str, dict]:
        """Every metadata record, name -> dict (a record repeated in split files once)."""
        if self._metadata is None:
            self._metadata = {name: data for file in self.files
                              for _, name, data in file.metadata()}
        return self._metadata

    @property
    def time_range(self) -> tuple[int, int] | None:
        """First and last log time of the log's messages, ns (None: no messages)."""
        ranges = [file.time_range for file in self.files if file.time_range is not None]
        return (min(r[0] for r in ranges), max(r[1] for r in ranges)) if ranges else None

    def matching(self, names: Iterable[str]) -> list[str]:
        """Return the log's topics that any of ``names`` is (see :func:`topic_matches`)."""
        names = tuple(names)
        return [topic for topic in self.topics
                if any(topic_matches(topic, name) for name in names)]

    def of_types(self, type_names: Iterable[str]) -> list[str]:
        """Return the log's topics whose logged type ('pkg/msg/Type') is one of ``type_names``."""
        type_names = set(type_names)
        return [topic for topic, type_name in self.topics.items() if type_name in type_names]

    def _channel_ids(self, file, topics):
        return [i for i, channel in file.channels.items() if channel.topic in topics]

    def batches(self, names: Iterable[str], order: str = 'log_time') -> Iterator[MessageBatch]:
        """Yield the messages of the topics ``names`` are, file by file, chunk by chunk."""
        return self.topic_batches(self.matching(names), order)

    def topic_batches(self, topics: Iterable[str],
                      order: str = 'log_time') -> Iterator[MessageBatch]:
        """Yield the messages of exactly the log topics ``topics``, as :meth:`batches` does."""
        topics = set(topics)
        for file in self.files:
            yield from file.batches(self._channel_ids(file, topics), order=order)

    def time_span(self, topic: str) -> tuple[int, int] | None:
        """First and last log time of a topic's messages (exactly that topic), ns."""
        spans = [span for file in self.files for channel_id in self._channel_ids(file, {topic})
                 if (span := file.time_span(channel_id)) is not None]
        return (min(s[0] for s in spans), max(s[1] for s in spans)) if spans else None

    def last_message(self, topic: str) -> LogMessage | None:
        """Return the message of ``topic`` (exactly that topic) logged last; reads one chunk."""
        for file in reversed(self.files):
            ids = self._channel_ids(file, {topic})
            chunks = [c for c in file.chunks if file.holds(c, ids)]
            if chunks:
                last = max(chunks, key=lambda c: c.end)
                batch = max(file.batches(ids, [last]), key=lambda b: b.log_times.max())
                return batch.messages()[int(np.argmax(batch.log_times))]
        return None


def stamped_values(batch: MessageBatch, count: int) -> np.ndarray:
    """
    Read the ``count`` doubles after the header of each message of a batch -> (m, count).

    For a std_msgs/Header followed by doubles: PoseStamped (position xyz, orientation xyzw),
    TwistStamped and AccelStamped (linear xyz, angular xyz); plain CDR of either byte order,
    read for the whole batch at once. PlanningError for other encodings or short messages.
    """
    buffer = np.frombuffer(batch.data, np.uint8)
    values = np.empty((len(batch), count))
    if not len(batch):
        return values
    if np.any(batch.sizes < 16):
        raise PlanningError(f'{batch.topic}: a message shorter than a header')
    kind = _take(buffer, batch.starts, '>u2')
    if np.any(kind > 1):
        raise PlanningError(f'{batch.topic}: messages in an encoding other than plain CDR '
                            f'(encapsulation {int(kind.max()):#06x})')
    for code, order in ((0, '>'), (1, '<')):
        pick = kind == code
        if not pick.any():
            continue
        starts = batch.starts[pick]
        first = 16 + _take(buffer, starts + 12, order + 'u4').astype(np.int64)
        first += -(first - 4) % 8          # CDR aligns doubles to 8 from after the encapsulation
        if np.any(first + 8 * count > batch.sizes[pick]):
            raise PlanningError(f'{batch.topic}: a message too short for {count} numbers '
                                'after its header')
        values[pick] = _take(buffer, starts + first, order + 'f8', count)
    return values
