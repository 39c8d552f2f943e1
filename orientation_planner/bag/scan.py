"""
A scan of one MCAP file's records in file order, up to a cut: what ``repair`` rebuilds from.

Unlike the summary-based reader of :mod:`orientation_planner.bag.reader`, it opens every chunk
in its place and, for a file cut inside a zstd chunk, returns the whole records that the
chunk's present part decompresses to (a streaming decompressor).
"""

from dataclasses import dataclass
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
from mcap.writer import MCAP0_MAGIC as MAGIC
import zstandard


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
    def kind(self) -> str:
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

    def __init__(self, path: Union[str, os.PathLike]) -> None:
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
