"""
Read rosbag2 MCAP logs: a bag directory (metadata.yaml plus .mcap files) or one .mcap file.

Reading streams the records (:class:`McapScan`), so it also reads a file cut short by a crash
(no footer, a torn last chunk): everything up to the cut is returned, the whole messages of a
cut chunk included, and ``truncated`` says so. Messages stay
serialised (CDR) until ``decode`` is called, so logs with types this machine lacks can still be
listed and counted.
"""

from dataclasses import dataclass, field
import importlib
import io
import os
from pathlib import Path
import struct
from typing import Iterator, Optional, Union
import zlib

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (Attachment, Channel, Footer, Header, McapRecord, Message, Metadata,
                          Schema)
import yaml
import zstandard

from .errors import PlanningError
from .mcap_writer import MAGIC


@dataclass(frozen=True)
class LogMessage:
    """One recorded message: topic, type ('pkg/msg/Type'), times in ns, CDR bytes."""

    topic: str
    type: str
    log_time: int
    publish_time: int
    data: bytes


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
    def truncated(self):
        """Tell whether any file ended before its footer (a crash or a kill)."""
        return bool(self.truncated_files)

    def on(self, topic):
        """
        Return the messages of one topic, in log-time order.

        A relative name such as ``pose`` also matches the topic in any namespace
        (``/robot/pose``): the node's topics are relative to its namespace.
        """
        def wanted(name):
            return name == topic or ('/' not in topic and _base_name(name) == topic)
        return sorted((m for m in self.messages if wanted(m.topic)), key=lambda m: m.log_time)


def mcap_files(path):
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


@dataclass
class TornRecord:
    """The record a cut MCAP file ends in: where it starts and how much of it is there."""

    offset: int                 # byte of the file where the record starts
    opcode: int
    length: Optional[int]       # its content's length; None: cut inside its 9-byte head
    present: int                # bytes of it in the file, head included
    uncompressed_size: int = 0  # a chunk: bytes of records it held
    recovered: int = 0          # a chunk: bytes of them decompressed from the part present
    messages: int = 0           # a chunk: whole messages among them
    last_log_time: Optional[int] = None     # a chunk: the last of them, ns
    start_time: Optional[int] = None        # a chunk: its messages' log_time range, ns
    end_time: Optional[int] = None

    @property
    def kind(self):
        """Name the record's type in words ('chunk', 'message index', ...)."""
        return _record_name(self.opcode)


def _record_name(opcode):
    try:
        return Opcode(opcode).name.lower().replace('_', ' ')
    except ValueError:
        return f'opcode {opcode:#x}'


_HEAD = struct.Struct('<BQ')                    # opcode, content length
_CHUNK_HEAD = struct.Struct('<QQQII')           # start, end, uncompressed size and CRC, ...
_U64 = struct.Struct('<Q')
_READERS = {Opcode.HEADER: Header.read, Opcode.FOOTER: Footer.read, Opcode.SCHEMA: Schema.read,
            Opcode.CHANNEL: Channel.read, Opcode.METADATA: Metadata.read,
            Opcode.ATTACHMENT: Attachment.read}


def _read_record(stream, opcode, length):
    """Parse one record's content from ``stream`` (index and summary records: None)."""
    if opcode == Opcode.MESSAGE:
        return Message.read(stream, length)
    reader = _READERS.get(opcode)
    return None if reader is None else reader(stream)


class McapScan:
    """
    The records of one MCAP file in file order, chunks opened in their place, up to a cut.

    Iterating yields ``mcap.records`` objects: Header, Schema, Channel, Message, Metadata,
    Attachment and Footer (index and summary records are skipped: readers rebuild them). A
    file cut short (a kill, a full disk, a copy cut off) ends the iteration at the cut; a cut
    inside a zstd chunk first yields the whole records its present part decompresses to
    (a streaming decompressor), in :attr:`torn`. Nothing in the file's bytes raises: they end
    the scan with :attr:`problem` set.

    Afterwards: ``complete`` (footer and closing magic read, no damaged chunk), ``problem``
    (None, or why not complete), ``is_mcap`` (the file starts with the MCAP magic or a part
    of it: False for another kind of file), ``size`` and ``end`` (bytes of the file and up to
    the end of its last whole record), ``chunks`` (whole chunks read), ``torn``
    (:class:`TornRecord` or None) and ``damaged`` ((offset, why) of whole chunks that failed
    to decompress or their CRC; their readable records are kept).
    """

    def __init__(self, path: Union[str, os.PathLike]):
        """Scan the file at ``path`` when iterated."""
        self.path = Path(path)
        self.complete, self.problem, self.is_mcap = False, None, True
        self.size = self.end = self.chunks = 0
        self.torn, self.damaged = None, []

    def __iter__(self) -> Iterator[McapRecord]:
        """Yield the records up to the footer or the cut; see the class."""
        with open(self.path, 'rb') as stream:
            self.size = stream.seek(0, io.SEEK_END)
            stream.seek(0)
            magic = stream.read(len(MAGIC))
            if magic != MAGIC:
                self.is_mcap = MAGIC.startswith(magic)
                self.problem = ('cut inside the MCAP magic' if self.is_mcap
                                else 'not an MCAP file (no MCAP magic at its start)')
                return
            self.end = len(MAGIC)
            while self.problem is None and not self.complete:
                yield from self._next(stream)

    def _next(self, stream):
        """Read the record at :attr:`end`: yield what it holds, or set the scan's outcome."""
        offset = self.end
        head = stream.read(_HEAD.size)
        if len(head) < _HEAD.size:
            if head:
                self.torn = TornRecord(offset, head[0], None, len(head))
                self.problem = f'cut inside the head of a {self.torn.kind} record at byte {offset}'
            else:
                self.problem = 'no footer'
            return
        opcode, length = _HEAD.unpack(head)
        content = stream.read(min(length, self.size - offset - _HEAD.size))
        if len(content) < length:
            self.torn = TornRecord(offset, opcode, length, _HEAD.size + len(content))
            if opcode == Opcode.CHUNK:
                yield from self._chunk(content, offset)
            self.problem = (f'cut in a {self.torn.kind} record at byte {offset} '
                            f'({self.torn.present} of {_HEAD.size + length} bytes)')
            if opcode == Opcode.CHUNK:
                self.problem += f', {self.torn.messages} whole messages recovered from it'
            return
        if opcode == Opcode.CHUNK:
            yield from self._chunk(content, offset)
            self.chunks += 1
        else:
            try:
                record = _read_record(ReadDataStream(io.BytesIO(content)), opcode, length)
            except Exception as error:  # noqa: B902  corrupt bytes fail in struct, mcap, utf-8
                self.problem = (f'a damaged {_record_name(opcode)} record at byte {offset}: '
                                f'{type(error).__name__}: {error}')
                return
            if record is not None:
                yield record
            if isinstance(record, Footer):
                self._finish(stream.read(len(MAGIC)) == MAGIC)
        self.end = offset + _HEAD.size + length

    def _finish(self, closing_magic):
        """Settle the outcome once the footer is read."""
        if not closing_magic:
            self.problem = 'no closing magic after the footer'
        elif self.damaged:
            offset, why = self.damaged[0]
            self.problem = f'{len(self.damaged)} damaged chunks, the first at byte {offset}: {why}'
        else:
            self.complete = True

    def _chunk(self, content, offset):
        """Yield the records of a chunk record's ``content`` (cut short if :attr:`torn`)."""
        torn = self.torn if self.torn is not None and self.torn.offset == offset else None
        try:
            start, end, size, crc, name_length = _CHUNK_HEAD.unpack_from(content)
            at = _CHUNK_HEAD.size + name_length
            compression = bytes(content[_CHUNK_HEAD.size:at]).decode('utf-8')
            (data_length,), at = _U64.unpack_from(content, at), at + _U64.size
        except (struct.error, UnicodeDecodeError) as error:
            if torn is None:
                self.damaged.append((offset, f'{type(error).__name__}: {error}'))
            return                      # a torn chunk cut inside its own fields: nothing in it
        data = content[at:at + data_length]
        if torn is not None:
            torn.uncompressed_size, torn.start_time, torn.end_time = size, start, end
        try:
            if compression == 'zstd':
                records = zstandard.ZstdDecompressor().decompressobj().decompress(data)
            elif compression == '':
                records = bytes(data)
            else:
                raise ValueError(f'{compression!r} chunks are not supported')
        except (zstandard.ZstdError, ValueError) as error:
            if torn is None:
                self.damaged.append((offset, f'{type(error).__name__}: {error}'))
            return
        if torn is None and crc and zlib.crc32(records) != crc:
            self.damaged.append((offset, 'CRC mismatch'))
        if torn is not None:
            torn.recovered = len(records)
        why = yield from self._chunk_records(records, torn)
        if why is not None and torn is None:
            self.damaged.append((offset, why))

    @staticmethod
    def _chunk_records(data, torn):
        """
        Yield the whole records in a chunk's uncompressed ``data``, in order.

        Returns None if they fill ``data`` exactly, else what is wrong (for a cut chunk: where
        the cut fell).
        """
        stream, size = ReadDataStream(io.BytesIO(data)), len(data)
        while stream.count < size:
            at = stream.count
            if at + _HEAD.size > size:
                return f'a record cut at byte {at} of its records'
            opcode, length = stream.read1(), stream.read8()
            if stream.count + length > size:
                return f'a record cut at byte {at} of its records'
            try:
                record = _read_record(stream, opcode, length)
            except Exception as error:  # noqa: B902  corrupt bytes fail in struct, mcap, utf-8
                return f'a damaged record at byte {at} of its records: {error!r}'
            if stream.count - at - _HEAD.size < length:
                stream.read(length - (stream.count - at - _HEAD.size))
            if record is None:
                continue
            if torn is not None and isinstance(record, Message):
                torn.messages += 1
                torn.last_log_time = record.log_time
            yield record
        return None


class FileStream:
    """
    The messages and metadata records of one .mcap file, in file order, held one at a time.

    Iterating yields LogMessage objects and ``(name, dict)`` metadata pairs. Afterwards
    ``topics`` (topic -> type), ``channel_metadata`` (topic -> dict) and ``problem`` (None for a
    complete file, else why it ended early: no footer, or where the cut or the damage is) are
    set.
    """

    def __init__(self, file):
        """Stream ``file`` (a path) when iterated."""
        self.file = file
        self.topics, self.channel_metadata, self.problem = {}, {}, None

    def __iter__(self):
        """Yield the records; a torn end stops the iteration and sets ``problem``."""
        schemas, channels = {}, {}
        scan = McapScan(self.file)
        for record in scan:
            if isinstance(record, Schema):
                schemas[record.id] = record.name
            elif isinstance(record, Channel):
                channels[record.id] = (record.topic, schemas.get(record.schema_id, ''))
                self.topics.setdefault(*channels[record.id])
                self.channel_metadata.setdefault(record.topic, dict(record.metadata))
            elif isinstance(record, Message) and record.channel_id in channels:
                topic, type_name = channels[record.channel_id]
                yield LogMessage(topic, type_name, record.log_time,
                                 record.publish_time, bytes(record.data))
            elif isinstance(record, Metadata):
                yield record.name, dict(record.metadata)
        self.problem = scan.problem


def read_log(path):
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


def message_class(type_name):
    """Return the Python class of a ROS message type 'pkg/msg/Type' (PlanningError if absent)."""
    package, _, name = type_name.partition('/msg/')
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError):
        raise PlanningError(f'message type {type_name!r} is not installed here') from None


def decode(message):
    """Deserialise a LogMessage into its ROS message object."""
    from rclpy.serialization import deserialize_message
    return deserialize_message(message.data, message_class(message.type))


def logged_sample(log):
    """
    Collect the log's ``pose``, ``twist`` and ``accel`` samples into a TrajectorySample.

    Matched by header stamp (samples missing on one topic are left out); t is seconds from the
    first pose. PlanningError if the log has no poses.
    """
    import numpy as np

    from .messages import pose_arrays, vector_arrays
    from .trajectory import TrajectorySample
    decoded = {}
    for topic in ('pose', 'twist', 'accel'):
        decoded[topic] = {m.publish_time: decode(m) for m in log.messages
                          if _base_name(m.topic) == topic}
    stamps = sorted(set(decoded['pose']).intersection(decoded['twist'], decoded['accel']))
    if not stamps:
        raise PlanningError('the log has no pose, twist and accel samples with common stamps')
    p, q = pose_arrays([decoded['pose'][s].pose for s in stamps])
    twists = [decoded['twist'][s].twist for s in stamps]
    accels = [decoded['accel'][s].accel for s in stamps]
    t = (np.array(stamps, dtype=np.int64) - stamps[0]) * 1e-9
    return TrajectorySample(t, p, vector_arrays(tw.linear for tw in twists),
                            vector_arrays(ac.linear for ac in accels), q,
                            vector_arrays(tw.angular for tw in twists),
                            vector_arrays(ac.angular for ac in accels))


def step_ratios(t, p, q, v, omega, a=None, alpha=None):
    """
    Largest step between consecutive samples over what one sample of motion explains.

    t (n,) s; p, v, omega, a, alpha (n, 3); q (n, 4) wxyz. A ratio is the largest
    |x_k+1 - x_k| / (1.5 max(|x'_k|, |x'_k+1|) (t_k+1 - t_k) + 1e-6) (the orientation step as the
    angle turned): 1.0 is one sample of motion at the faster end's rate, with 50 % slack, so a
    log whose replans do not jump stays at or below 1. Returns a dict: position, orientation,
    and velocity and omega when a and alpha are given.
    """
    import numpy as np

    from . import quaternion as quat
    dt = np.diff(t)

    def ratio(step, rate):
        speed = np.linalg.norm(rate, axis=1)
        return float(np.max(step / (1.5 * np.maximum(speed[1:], speed[:-1]) * dt + 1e-6)))

    def steps(x):
        return np.linalg.norm(np.diff(x, axis=0), axis=1)
    relative = quat.multiply(quat.conjugate(q[:-1]), q[1:])
    turn = 2.0 * np.arctan2(np.linalg.norm(relative[:, 1:], axis=1), np.abs(relative[:, 0]))
    ratios = {'position': ratio(steps(p), v), 'orientation': ratio(turn, omega)}
    if a is not None and alpha is not None:
        ratios.update(velocity=ratio(steps(v), a), omega=ratio(steps(omega), alpha))
    return ratios


#: Input topics of the planner node (their messages are plan requests).
INPUT_TOPICS = ('waypoints', 'waypoint_path')
#: The planner node's record of each rejected input (diagnostic_msgs/DiagnosticArray).
REJECTED_TOPIC = 'rejected_inputs'


def _base_name(topic):
    return topic.rstrip('/').rpartition('/')[2]


def _short(text, width=40):
    """One-line preview of a metadata value."""
    if '\n' in text or len(text) > width:
        return f'<{len(text)} characters, {text.count(chr(10)) + 1} lines>'
    return text


def input_lines(log: Log) -> list[str]:
    """
    Account for a node's inputs, received = accepted + rejected, as lines.

    No lines for a log without rejected_inputs. An input refused unread is in the log as its record
    on that topic only.
    """
    if not any(_base_name(topic) == REJECTED_TOPIC for topic in log.topics):
        return []
    records = [decode(m).status[0] for m in log.on(REJECTED_TOPIC)]
    unread = sum(('unread', 'true') in ((kv.key, kv.value) for kv in status.values)
                 for status in records)
    received = unread + sum(_base_name(m.topic) in INPUT_TOPICS for m in log.messages)
    return [f'inputs        {received} received = {received - len(records)} accepted + '
            f'{len(records)} rejected ({unread} refused unread: in the log as their record on '
            f'{REJECTED_TOPIC} only)']


def log_summary_lines(log):
    """Describe a log for ``orientation-planner info``: topics, counts, rates, plan figures."""
    import numpy as np
    files = ', '.join(str(f) for f in log.files)
    lines = [f'log           {files}']
    for file, why in log.truncated_files:
        lines.append(f'TRUNCATED     {file}: {why} (read up to the cut)')
    if not log.messages:
        return lines + ['messages      0']
    times = np.array([m.log_time for m in log.messages])
    duration = (times.max() - times.min()) * 1e-9
    lines += [f'duration      {duration:.3f} s', f'messages      {len(log.messages)}', '',
              f'{"topic":<28} {"type":<44} {"count":>7} {"rate Hz":>9}']
    for topic, type_name in sorted(log.topics.items()):
        stamps = np.array([m.log_time for m in log.messages if m.topic == topic])
        span = (stamps.max() - stamps.min()) * 1e-9 if len(stamps) else 0.0
        rate = f'{(len(stamps) - 1) / span:9.2f}' if len(stamps) > 1 and span > 0 else ' ' * 9
        lines.append(f'{topic:<28} {type_name:<44} {len(stamps):>7} {rate}')
    requests = [m for m in log.messages if _base_name(m.topic) in INPUT_TOPICS]
    lines += ['', f'plan requests {len(requests)} (the first a plan, '
              f'{max(len(requests) - 1, 0)} replans)', *input_lines(log)]
    twists = [m for m in log.messages if m.type == 'geometry_msgs/msg/TwistStamped']
    if twists:
        omega = np.array([[t.twist.angular.x, t.twist.angular.y, t.twist.angular.z]
                          for t in map(decode, twists)])
        lines.append(f'max |omega|   {np.linalg.norm(omega, axis=1).max():.6g} rad/s '
                     f'({twists[0].topic})')
    for name, data in sorted(log.metadata.items()):
        if name != 'rosbag2':
            pairs = ', '.join(f'{k}={_short(v)}' for k, v in data.items())
            lines.append(f'metadata      {name}: {pairs}')
    return lines
