"""
Make a crashed or cut bag whole again, as ``ros2 bag reindex`` and ``mcap recover`` do.

A bag whose node was killed (SIGKILL, power loss of the process) or whose disk filled has files
without summary and footer, and no ``metadata.yaml``: ``rosbags`` refuses the folder, ``mcap``'s
seeking reader fails on the file, ``ros2 bag play`` needs the metadata. :func:`repair_log`
reads each damaged file up to its cut (:class:`~orientation_planner.bag.scan.McapScan`: every
whole record, and the whole messages a cut zstd chunk still decompresses to) and writes it
again with the package's writer (:class:`~orientation_planner.bag.mcap_writer.McapWriter`:
chunks with message indexes, schemas, channels, statistics, chunk and metadata indexes,
footer) plus the ``rosbag2`` metadata record rosbag2 ends a file with; then it writes
``metadata.yaml`` as the recorder does (:mod:`~orientation_planner.bag.rosbag2`).

In place, atomically: a file is written to ``<name>.mcap.repair.tmp`` beside it, fsynced, and
renamed over the original only when complete (the original stays as ``<name>.mcap.orig``, a
hard link, unless ``backup`` is off); whole files are left as they are. A failure (a full disk)
removes the temporary file and leaves the bag as it was.
"""

from dataclasses import dataclass, field, replace
import os
from pathlib import Path
import re
import shutil
from typing import Optional, Union

from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
import yaml

from ..errors import PlanningError
from .bag_files import LIBRARY
from .mcap_writer import McapWriter
from .reader import mcap_files
from .rosbag2 import (bag_metadata, BagFileEntry, BagTopicEntry, DEFAULT_CHUNK_SIZE,
                      rosbag2_record, write_metadata_yaml)
from .scan import McapScan, TornRecord

__all__ = ['FileRepair', 'RepairReport', 'repair_log']

ROSBAG2_RECORD = 'rosbag2'
"""Name of the metadata record rosbag2 writes at the end of each file."""
_YAML_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


@dataclass
class FileRepair:
    """What :func:`repair_log` found in one file and what the file holds afterwards."""

    path: Path
    problem: Optional[str]          # None: the file was whole and is left as it was
    size: int                       # bytes before the repair
    kept: int                       # bytes up to the end of its last whole record
    chunks: int                     # whole chunks read
    counts: dict = field(default_factory=dict)      # topic -> messages in the file now
    start: Optional[int] = None     # log_time range of its messages, ns
    end: Optional[int] = None
    torn: Optional[TornRecord] = None
    damaged: list = field(default_factory=list)     # (offset, why) of damaged whole chunks
    attachments: int = 0            # attachment records dropped (the writer has none)
    backup: Optional[Path] = None   # where the original is kept

    @property
    def repaired(self) -> bool:
        """Tell whether the file was written again."""
        return self.problem is not None

    @property
    def count(self) -> int:
        """Messages in the file now."""
        return sum(self.counts.values())


@dataclass
class RepairReport:
    """The outcome of :func:`repair_log`: each file's repair and the metadata.yaml written."""

    log: Path
    bag: Optional[Path]             # the bag directory, None for a lone .mcap file
    files: list
    metadata_written: bool = False

    @property
    def lines(self) -> list[str]:
        """Give the report ``orientation-planner repair`` prints: recovered, lost, written."""
        lines = [f'bag           {self.bag}' if self.bag else f'file          {self.log}']
        for file in self.files:
            lines += _file_lines(file)
        counts = {}
        for file in self.files:
            for topic, count in file.counts.items():
                counts[topic] = counts.get(topic, 0) + count
        lines += ['', f'{"topic":<40} {"messages":>9}']
        lines += [f'{topic:<40} {count:>9}' for topic, count in sorted(counts.items())]
        lines.append(f'{"all":<40} {sum(counts.values()):>9}')
        if self.metadata_written:
            lines += ['', f'wrote         {self.bag / "metadata.yaml"}']
        if not any(file.repaired for file in self.files) and not self.metadata_written:
            lines += ['', 'the bag is whole: nothing to repair']
        return lines


def _file_lines(file):
    name = file.path.name
    if not file.repaired:
        return [f'whole         {name} ({file.count} messages): left as it is']
    lines = [f'repaired      {name}: {file.problem}',
             f'  kept        {file.kept} of {file.size} bytes: {file.chunks} whole chunks, '
             f'{file.count} messages',
             f'  dropped     {file.size - file.kept} bytes after byte {file.kept}'
             + (f' (the cut {file.torn.kind} record)' if file.torn else '')]
    torn = file.torn
    if torn is not None and torn.uncompressed_size:
        recovered_to = torn.start_time if torn.last_log_time is None else torn.last_log_time
        lines.append(f'  cut chunk   {torn.messages} whole messages recovered from '
                     f'{torn.recovered} of its {torn.uncompressed_size} bytes of records; '
                     f'lost: its last {(torn.end_time - recovered_to) * 1e-9:.3f} s')
    for offset, why in file.damaged:
        lines.append(f'  damaged     the chunk at byte {offset}: {why} (its records that could '
                     'be read are kept)')
    if file.attachments:
        lines.append(f'  lost        {file.attachments} attachment records (not rewritten)')
    if file.backup is not None:
        lines.append(f'  original    kept as {file.backup.name}')
    return lines


class _Rewrite:
    """
    The records of a scan, counted and (given a stream) written again with McapWriter.

    Schemas and channels are taken once each (the summary repeats them) and get the writer's
    ids; messages go to their channel's new id; index and summary records are rebuilt by the
    writer. Without a stream it only counts (a whole file, read for metadata.yaml).
    """

    def __init__(self, stream=None):
        self._stream = stream
        self.writer = None
        self.started = False
        self.schemas = {}               # old schema id -> (new id, schema name)
        self.channels = {}              # old channel id -> (new id, topic)
        self.topics = {}                # topic -> BagTopicEntry (count 0)
        self.counts, self.start, self.end = {}, None, None
        self.rosbag2 = False            # the file had its rosbag2 metadata record
        self.attachments = 0

    def begin(self, header):
        """Start the file: with the scanned Header's profile and library, or ros2's if None."""
        self.started = True
        if self._stream is not None:
            profile, library = (('ros2', LIBRARY) if header is None
                                else (header.profile, header.library))
            self.writer = McapWriter(self._stream, profile=profile, library=library,
                                     chunk_size=DEFAULT_CHUNK_SIZE)

    def take(self, record):
        """Count one record of the scan and write it again."""
        if not self.started:
            self.begin(record if isinstance(record, Header) else None)
        writer = self.writer
        if isinstance(record, Message):
            self._message(record)
        elif isinstance(record, Schema) and record.id not in self.schemas:
            new_id = (writer.add_schema(record.name, record.encoding, record.data)
                      if writer else record.id)
            self.schemas[record.id] = (new_id, record.name)
        elif isinstance(record, Channel) and record.id not in self.channels:
            schema_id, msg_type = self.schemas.get(record.schema_id, (0, ''))
            new_id = (writer.add_channel(record.topic, record.message_encoding, schema_id,
                                         dict(record.metadata)) if writer else record.id)
            self.channels[record.id] = (new_id, record.topic)
            self.topics.setdefault(record.topic, _topic_entry(record, msg_type))
        elif isinstance(record, Metadata):
            if writer:
                writer.add_metadata(record.name, dict(record.metadata))
            self.rosbag2 |= record.name == ROSBAG2_RECORD
        elif isinstance(record, Attachment):
            self.attachments += 1

    def _message(self, record):
        channel = self.channels.get(record.channel_id)
        if channel is None:             # a channel never read: nothing says what it is
            return
        channel_id, topic = channel
        if self.writer:
            self.writer.add_messages(record.log_time, record.publish_time, record.sequence,
                                     (channel_id,), (record.data,))
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.start = record.log_time if self.start is None else min(self.start, record.log_time)
        self.end = record.log_time if self.end is None else max(self.end, record.log_time)

    def file_entry(self, path):
        """Give the file's entry in the bag's metadata."""
        return BagFileEntry(path.name, self.start, self.end, sum(self.counts.values()))


def _topic_entry(channel, msg_type):
    """Make a channel's metadata.yaml entry (QoS and type hash from its channel metadata)."""
    try:
        qos = yaml.load(channel.metadata.get('offered_qos_profiles', ''), Loader=_YAML_LOADER)
    except yaml.YAMLError:
        qos = None
    return BagTopicEntry(channel.topic, msg_type, qos if isinstance(qos, list) else [],
                         channel.metadata.get('topic_type_hash', ''), 0)


def _scan(path, stream=None):
    """Read the file at ``path`` (writing it again to ``stream`` if given) -> (scan, rewrite)."""
    scan, rewrite = McapScan(path), _Rewrite(stream)
    for record in scan:
        rewrite.take(record)
    return scan, rewrite


def _repair_file(path, topics, files, backup):
    """
    Scan one file of a bag; write it again if it is damaged.

    ``topics`` and ``files``: the bag's topics (name -> BagTopicEntry) and file entries before
    this file, for its rosbag2 record. Returns (FileRepair, the file's _Rewrite).
    """
    scan, rewrite = _scan(path)
    report = FileRepair(path, scan.problem, scan.size, scan.end, scan.chunks, rewrite.counts,
                        rewrite.start, rewrite.end, scan.torn, scan.damaged, rewrite.attachments)
    if scan.complete:
        return report, rewrite
    temporary = path.with_name(path.name + '.repair.tmp')
    try:
        with open(temporary, 'wb') as stream:
            scan, rewrite = _scan(path, stream)
            if not rewrite.started:             # an empty file: not even a header
                rewrite.begin(None)
            if not rewrite.rosbag2:
                rewrite.writer.add_metadata(ROSBAG2_RECORD, rosbag2_record(bag_metadata(
                    [*files, rewrite.file_entry(path)], _merged(topics, rewrite))))
            rewrite.writer.finish()
            stream.flush()
            os.fsync(stream.fileno())
        if backup:
            report.backup = _keep_original(path)
        os.replace(temporary, path)
    finally:                            # after the rename there is nothing left to remove
        temporary.unlink(missing_ok=True)
    _sync_directory(path.parent)
    return report, rewrite


def _keep_original(path):
    """Keep the original as ``<name>.orig`` (``.orig1``, ... if taken); return that path."""
    for index in range(1000):
        backup = path.with_name(f'{path.name}.orig{index or ""}')
        if backup.exists():
            continue
        try:
            os.link(path, backup)       # no copy: the original's blocks are shared
        except FileExistsError:
            continue
        except OSError:                 # a file system without hard links
            shutil.copy2(path, backup)
        return backup
    raise FileExistsError(f'{path}: no free name for the original beside it')


def _sync_directory(directory):
    """Make a rename in ``directory`` durable."""
    descriptor = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def _merged(topics, rewrite):
    """Add ``rewrite``'s topics to the bag's so far (name -> BagTopicEntry): a new list."""
    merged = {name: replace(entry) for name, entry in topics.items()}
    for name, entry in rewrite.topics.items():
        merged.setdefault(name, replace(entry))
    for name, count in rewrite.counts.items():
        merged[name].count += count
    return list(merged.values())


def _check_mcap(path):
    """Raise PlanningError unless the file starts with the MCAP magic (or a part of it)."""
    scan = McapScan(path)
    records = iter(scan)
    next(records, None)
    records.close()
    if not scan.is_mcap:
        raise PlanningError(f'{path}: not an MCAP file (it does not start with the MCAP magic)')


def _bag_of(path):
    """Find the bag directory of a log path: None for a lone .mcap file."""
    if path.is_dir():
        return path
    folder = path.parent
    if ((folder / 'metadata.yaml').exists() or (folder / 'metadata.yaml.tmp').exists() or
            re.fullmatch(re.escape(folder.name) + r'_\d+', path.stem)):
        return folder
    return None


def repair_log(log: Union[str, os.PathLike], backup: bool = True) -> RepairReport:
    """
    Make a crashed or cut bag whole; return what was recovered and lost.

    Parameters
    ----------
    log : str or path-like
        A bag directory, one of its .mcap files (the whole bag is repaired), or a lone .mcap
        file (no metadata.yaml is written for it).
    backup : bool
        Keep each rewritten file's original beside it as ``<name>.mcap.orig``.

    Raises
    ------
    PlanningError
        No such log, no .mcap file in the directory, or a file that is not MCAP.
    OSError
        Writing failed (a full disk): the bag is left as it was, without temporary files.

    """
    log = Path(log)
    if not log.exists():
        raise PlanningError(f'{log}: no such log (expected a bag directory or an .mcap file)')
    bag = _bag_of(log)
    paths = mcap_files(bag if bag is not None else log)
    for path in paths:                  # before anything is written
        _check_mcap(path)
    report = RepairReport(log, bag, [])
    topics, entries = {}, []
    for path in paths:
        file, rewrite = _repair_file(path, topics, entries, backup)
        report.files.append(file)
        topics = {entry.name: entry for entry in _merged(topics, rewrite)}
        entries.append(rewrite.file_entry(path))
    if bag is not None and (any(file.repaired for file in report.files)
                            or not (bag / 'metadata.yaml').is_file()
                            or (bag / 'metadata.yaml.tmp').exists()):
        write_metadata_yaml(bag, bag_metadata(entries, list(topics.values())))
        report.metadata_written = True
    return report
