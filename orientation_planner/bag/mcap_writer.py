"""
A chunked MCAP writer (format version 0, https://mcap.dev/spec) lean enough for a 1 kHz node.

Writes what the recorder needs and nothing else: header, schemas and channels, messages in
zstd-compressed chunks each followed by its message indexes, metadata records, and at the end the
data-end record (with the data section's CRC), a summary (schemas, channels, statistics, chunk
indexes, metadata indexes), summary offsets, and the footer (with the summary's CRC).

A message is one ``struct.pack`` and a few appends, and :meth:`McapWriter.add_messages` takes
the messages of a tick together since they share their times. :meth:`McapWriter.add_columns`
takes many such instants of the same channels as numpy columns of fixed-size messages (a node's
ticks, packed together) and builds their records in one pass. Schemas and channels go into the
open chunk, as libmcap (rosbag2's writer) puts them, and again into the summary. Opcodes and
the magic are ``mcap``'s. Why not ``mcap.writer.Writer``: bench/results/recorder_design.md.
"""

import struct
from typing import BinaryIO, Sequence
import zlib

from mcap.opcode import Opcode
from mcap.writer import MCAP0_MAGIC
import numpy as np
import zstandard

__all__ = ['McapWriter']

_RECORD = struct.Struct('<BQ')                  # opcode, content length
_MESSAGE_HEAD = struct.Struct('<BQHIQQ')        # + channel, sequence, log_time, publish_time
_MESSAGE_FIELDS = _MESSAGE_HEAD.size - _RECORD.size
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')


def _string(text):
    """MCAP string: uint32 byte length, then UTF-8."""
    data = text.encode('utf-8')
    return _U32.pack(len(data)) + data


def _prefixed(data):
    """Bytes or a map body behind their uint32 byte length."""
    return _U32.pack(len(data)) + data


def _string_map(mapping):
    """MCAP ``Map<string, string>``, keys sorted (the file is then reproducible)."""
    return _prefixed(b''.join(_string(key) + _string(mapping[key]) for key in sorted(mapping)))


def _record(opcode, content):
    return _RECORD.pack(opcode, len(content)) + content


#: A message record's sequence, log_time and publish_time, as they follow its channel id.
_RUN_TIMES = np.dtype([('seq', '<u4'), ('log', '<u8'), ('pub', '<u8')])


class _RunLayout:
    """
    The message records of one instant on k channels, as one numpy record of k parts.

    Part j: ``head{j}`` (opcode, record length, channel id: ``heads[j]``, the same every
    instant), ``times{j}`` (sequence, log_time, publish_time: 20 bytes), ``data{j}`` (the
    message). ``offsets`` (k,) uint64: where each part starts in the record.
    """

    def __init__(self, channel_ids, sizes):
        self.dtype = np.dtype([field for j, size in enumerate(sizes) for field in (
            (f'head{j}', 'V11'), (f'times{j}', 'V20'), (f'data{j}', f'V{size}'))])
        self.heads = [np.void(struct.pack('<BQH', Opcode.MESSAGE, _MESSAGE_FIELDS + size,
                                          channel_id))
                      for channel_id, size in zip(channel_ids, sizes)]
        self.offsets = np.array([self.dtype.fields[f'head{j}'][1] for j in range(len(sizes))],
                                dtype=np.uint64)


class McapWriter:
    """
    Write one MCAP file to a binary stream: chunked, zstd-compressed, indexed, with a summary.

    Parameters
    ----------
    stream : binary file object
        Written sequentially (never sought or told).
    profile, library : str
        The header's fields (``'ros2'`` for rosbag2 files).
    chunk_size : int
        Uncompressed bytes of messages after which a chunk is closed.
    compression_level : int
        zstd level of the chunks.

    Notes
    -----
    Not thread-safe: one thread writes. Nothing reaches ``stream`` before a record is whole;
    :meth:`flush` closes the open chunk, :meth:`finish` ends the file. :attr:`size` counts the
    bytes handed to ``stream``.

    """

    def __init__(self, stream: BinaryIO, *, profile: str, library: str, chunk_size: int,
                 compression_level: int = 1) -> None:
        """Write the magic and the header record."""
        self._stream = stream
        self._chunk_size = int(chunk_size)
        self._compressor = zstandard.ZstdCompressor(level=compression_level)
        self._size = 0
        self._data_crc = 0
        self._schemas = []              # records, repeated in the summary
        self._channels = []
        self._chunk_indexes = []
        self._metadata_indexes = []
        self._metadata_count = 0
        self._channel_counts = {}       # channel id -> messages in the file
        self._message_count = 0         # their sum (read by other threads: no dict walk)
        self._start = self._end = None  # log_time range of the file, ns
        self._chunk = bytearray()       # the open chunk's records, uncompressed
        self._chunk_index = {}          # channel id -> [log_time, offset, log_time, ...]
        self._chunk_runs = {}           # channel id -> [(m, 2) uint64 (log_time, offset)]
        self._run_layouts = {}          # (channel ids, column dtypes) -> _RunLayout
        self._chunk_start = self._chunk_end = None
        self._write(MCAP0_MAGIC + _record(Opcode.HEADER, _string(profile) + _string(library)))

    @property
    def size(self) -> int:
        """Bytes written to the stream so far."""
        return self._size

    @property
    def message_count(self) -> int:
        """Messages added so far (the open chunk's included)."""
        return self._message_count

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Write a schema record; return its id (1, 2, ...)."""
        schema_id = len(self._schemas) + 1
        record = _record(Opcode.SCHEMA, _U16.pack(schema_id) + _string(name) + _string(encoding)
                         + _prefixed(bytes(data)))
        self._schemas.append(record)
        self._chunk += record
        return schema_id

    def add_channel(self, topic: str, message_encoding: str, schema_id: int,
                    metadata: dict[str, str]) -> int:
        """Write a channel record (``metadata``: dict of str to str); return its id (1, ...)."""
        channel_id = len(self._channels) + 1
        record = _record(Opcode.CHANNEL, _U16.pack(channel_id) + _U16.pack(schema_id)
                         + _string(topic) + _string(message_encoding) + _string_map(metadata))
        self._channels.append(record)
        self._channel_counts[channel_id] = 0
        self._chunk += record
        return channel_id

    def add_messages(self, log_time: int, publish_time: int, sequence: int,
                     channel_ids: Sequence[int], datas: Sequence[bytes]) -> None:
        """
        Add messages sharing their times and sequence to the open chunk; close it once full.

        Parameters
        ----------
        log_time, publish_time : int
            ns since the epoch.
        sequence : int
            uint32.
        channel_ids : sequence of int
            One per message.
        datas : sequence of bytes
            The messages, in that order.

        """
        chunk = self._chunk
        index = self._chunk_index
        counts = self._channel_counts
        for channel_id, data in zip(channel_ids, datas):
            entries = index.get(channel_id)
            if entries is None:
                entries = index[channel_id] = []
            entries.append(log_time)
            entries.append(len(chunk))
            chunk += _MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_FIELDS + len(data), channel_id,
                                        sequence, log_time, publish_time)
            chunk += data
            counts[channel_id] += 1
        self._message_count += len(datas)
        self._took(log_time, log_time)

    def add_columns(self, channel_ids: tuple[int, ...], sequences: np.ndarray,
                    log_times: np.ndarray, publish_times: np.ndarray,
                    columns: Sequence[np.ndarray]) -> int:
        """
        Add m instants of messages on the same channels, each as :meth:`add_messages` would.

        Stops where the chunk closes (as message by message would), so that a caller may look
        between chunks (a bag that splits by size); returns how many instants it took (>= 1).
        About 20 numpy calls whatever m is.

        Parameters
        ----------
        channel_ids : tuple of int
            k channels: ``columns[j]`` goes to channel_ids[j].
        sequences : (m,) uint32 array
            One per instant.
        log_times, publish_times : (m,) int64 or uint64 arrays
            ns since the epoch.
        columns : sequence of k (m,) numpy arrays of a void dtype
            The messages: each element is one message's bytes (fixed size per channel).

        """
        key = (channel_ids, tuple(c.dtype for c in columns))
        layout = self._run_layouts.get(key)
        if layout is None:
            layout = self._run_layouts[key] = _RunLayout(channel_ids, [d.itemsize for d in key[1]])
        room = self._chunk_size - len(self._chunk)      # the instants that fill the chunk
        m = min(len(log_times), max(1, -(-room // layout.dtype.itemsize)))
        log_times = np.asarray(log_times[:m], dtype=np.uint64)
        times = np.empty(m, _RUN_TIMES)
        times['seq'], times['log'], times['pub'] = sequences[:m], log_times, publish_times[:m]
        times = times.view('V20')
        records = np.empty(m, layout.dtype)
        for j, (head, column) in enumerate(zip(layout.heads, columns)):
            records[f'head{j}'] = head
            records[f'times{j}'] = times
            records[f'data{j}'] = column[:m]
        pairs = np.empty((len(columns), m, 2), np.uint64)
        pairs[:, :, 0] = log_times
        pairs[:, :, 1] = (len(self._chunk) + layout.offsets[:, None]
                          + layout.dtype.itemsize * np.arange(m, dtype=np.uint64))
        for channel_id, channel_pairs in zip(channel_ids, pairs):
            self._chunk_runs.setdefault(channel_id, []).append(channel_pairs)
            self._channel_counts[channel_id] += m
        self._chunk += records.tobytes()
        self._message_count += m * len(columns)
        self._took(int(log_times.min()), int(log_times.max()))
        return m

    def _took(self, first, last):
        """Widen the open chunk's log_time range to [first, last]; close the chunk if full."""
        self._chunk_start = first if self._chunk_start is None else min(self._chunk_start, first)
        self._chunk_end = last if self._chunk_end is None else max(self._chunk_end, last)
        if len(self._chunk) >= self._chunk_size:
            self.flush()

    def add_metadata(self, name: str, metadata: dict[str, str]) -> None:
        """Write a metadata record (``metadata``: dict of str to str) and index it."""
        offset = self._size
        record = _record(Opcode.METADATA, _string(name) + _string_map(metadata))
        self._write(record)
        self._metadata_count += 1
        self._metadata_indexes.append(_record(
            Opcode.METADATA_INDEX, _U64.pack(offset) + _U64.pack(len(record)) + _string(name)))

    def flush(self) -> None:
        """Close the open chunk, if not empty: chunk record, then its message indexes."""
        chunk = self._chunk
        if not chunk:
            return
        start, end = self._chunk_start or 0, self._chunk_end or 0    # 0: no messages (spec)
        compressed = self._compressor.compress(chunk)
        chunk_offset = self._size
        self._write(_record(Opcode.CHUNK, struct.pack('<QQQI', start, end, len(chunk),
                                                      zlib.crc32(chunk))
                            + _string('zstd') + _U64.pack(len(compressed)) + compressed))
        chunk_length = self._size - chunk_offset
        index_offsets = []
        for channel_id in sorted(self._chunk_index.keys() | self._chunk_runs.keys()):
            pairs = np.concatenate([np.array(self._chunk_index.get(channel_id, ()), dtype='<u8')
                                    .reshape(-1, 2), *self._chunk_runs.get(channel_id, ())])
            pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]   # by log_time (spec), offset
            index_offsets.append(_U16.pack(channel_id) + _U64.pack(self._size))
            self._write(_record(Opcode.MESSAGE_INDEX, _U16.pack(channel_id)
                                + _prefixed(pairs.tobytes())))
        self._chunk_indexes.append(_record(Opcode.CHUNK_INDEX, struct.pack(
            '<QQQQ', start, end, chunk_offset, chunk_length) + _prefixed(b''.join(index_offsets))
            + _U64.pack(self._size - chunk_offset - chunk_length) + _string('zstd')
            + _U64.pack(len(compressed)) + _U64.pack(len(chunk))))
        if self._chunk_start is not None:
            self._start = start if self._start is None else min(self._start, start)
            self._end = end if self._end is None else max(self._end, end)
        self._chunk = bytearray()
        self._chunk_index, self._chunk_runs = {}, {}
        self._chunk_start = self._chunk_end = None

    def finish(self) -> None:
        """Close the open chunk, write data end, summary, summary offsets, footer and magic."""
        self.flush()
        self._write(_record(Opcode.DATA_END, _U32.pack(self._data_crc)))
        summary_start = self._size
        counts = self._channel_counts
        statistics = _record(Opcode.STATISTICS, struct.pack(
            '<QHIIIIQQ', sum(counts.values()), len(self._schemas), len(self._channels), 0,
            self._metadata_count, len(self._chunk_indexes), self._start or 0, self._end or 0)
            + _prefixed(b''.join(_U16.pack(channel_id) + _U64.pack(count)
                                 for channel_id, count in counts.items())))
        groups = [(Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels),
                  (Opcode.STATISTICS, [statistics]), (Opcode.CHUNK_INDEX, self._chunk_indexes),
                  (Opcode.METADATA_INDEX, self._metadata_indexes)]
        summary, offsets = bytearray(), bytearray()
        for opcode, records in groups:
            if records:
                group = b''.join(records)
                offsets += _record(Opcode.SUMMARY_OFFSET, struct.pack(
                    '<BQQ', opcode, summary_start + len(summary), len(group)))
                summary += group
        footer = _RECORD.pack(Opcode.FOOTER, 20) + struct.pack(     # its CRC covers up to here
            '<QQ', summary_start, summary_start + len(summary))
        tail = bytes(summary + offsets + footer)
        self._write(tail + _U32.pack(zlib.crc32(tail)) + MCAP0_MAGIC)

    def _write(self, data):
        self._stream.write(data)
        self._size += len(data)
        self._data_crc = zlib.crc32(data, self._data_crc)
