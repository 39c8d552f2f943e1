"""The package's MCAP writer, checked with the ``mcap`` library's readers and the spec's rules."""

import io
import struct
import zlib

from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Chunk, ChunkIndex, Footer, MessageIndex, Metadata, MetadataIndex
from mcap.stream_reader import StreamReader
from mcap.writer import MCAP0_MAGIC as MAGIC
import numpy as np
from orientation_planner.bag.mcap_writer import McapWriter
import pytest
import zstandard


def _file(chunk_size, add):
    """One file: two channels of one schema, filled by ``add(writer, channel ids)``."""
    stream = io.BytesIO()
    writer = McapWriter(stream, profile='ros2', library='tests', chunk_size=chunk_size)
    schema = writer.add_schema('std_msgs/msg/String', 'ros2msg', b'string data\n')
    channels = (writer.add_channel('/a', 'cdr', schema, {'b': '2', 'a': '1'}),
                writer.add_channel('/b', 'cdr', schema, {}))
    add(writer, channels)
    writer.finish()
    assert writer.size == len(stream.getvalue())
    return stream.getvalue()


def _write(messages, chunk_size=2000, metadata=()):
    """``messages``: (log, publish, [data /a, data /b]) each, message by message."""
    def add(writer, channels):
        for name, data in metadata:
            writer.add_metadata(name, data)
        for sequence, (log_time, publish_time, datas) in enumerate(messages):
            writer.add_messages(log_time, publish_time, sequence, channels, datas)
    return _file(chunk_size, add)


def _ticks(count, start=1_000_000):
    return [(start + 1000 * i, start + 1000 * i + 7, (b'pose%05d' % i, b'tw' * (i % 5)))
            for i in range(count)]


def test_read_back_by_mcap_readers():
    data = _write(_ticks(400), metadata=[('params', {'rate_hz': '1000'})])
    assert data.startswith(MAGIC) and data.endswith(MAGIC)
    reader = SeekingReader(io.BytesIO(data), validate_crcs=True)
    header = reader.get_header()
    assert (header.profile, header.library) == ('ros2', 'tests')
    summary = reader.get_summary()
    assert [s.name for s in summary.schemas.values()] == ['std_msgs/msg/String']
    channels = {c.topic: c for c in summary.channels.values()}
    assert channels['/a'].metadata == {'a': '1', 'b': '2'}
    assert channels['/a'].message_encoding == 'cdr'
    stats = summary.statistics
    assert stats.message_count == 800 and stats.channel_message_counts == {1: 400, 2: 400}
    assert (stats.schema_count, stats.channel_count, stats.metadata_count) == (1, 2, 1)
    assert (stats.message_start_time, stats.message_end_time) == (1_000_000, 1_399_000)
    assert stats.chunk_count == len(summary.chunk_indexes) > 5
    read = [(c.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _, c, m in reader.iter_messages(log_time_order=False)]
    want = [(topic, log, pub, i, payload) for i, (log, pub, datas) in enumerate(_ticks(400))
            for topic, payload in zip(('/a', '/b'), datas)]
    assert read == want
    assert [m.name for m in reader.iter_metadata()] == ['params']
    # a time window through the chunk and message indexes
    window = [m.log_time for _, _, m in reader.iter_messages(
        topics=['/b'], starting_at=1_100_000, ending_before=1_105_000)]
    assert window == [1_100_000 + 1000 * i for i in range(5)]
    # linear reading validates the chunk and data-section CRCs
    assert sum(1 for _ in NonSeekingReader(io.BytesIO(data), validate_crcs=True)
               .iter_messages()) == 800


def _records(data):
    return list(StreamReader(io.BytesIO(data), validate_crcs=True, emit_chunks=True).records)


def test_indexes_point_at_their_records():
    data = _write(_ticks(300), metadata=[('m1', {'k': 'v'}), ('m2', {})])
    records = _records(data)
    chunks = [r for r in records if isinstance(r, Chunk)]
    indexes = [r for r in records if isinstance(r, ChunkIndex)]
    assert len(chunks) == len(indexes)
    for chunk, index in zip(chunks, indexes):
        start = index.chunk_start_offset
        assert data[start] == 0x06
        assert struct.unpack_from('<Q', data, start + 1)[0] + 9 == index.chunk_length
        assert (index.message_start_time, index.message_end_time) == (
            chunk.message_start_time, chunk.message_end_time)
        assert index.compressed_size == len(chunk.data)
        assert index.uncompressed_size == chunk.uncompressed_size
        length = 0
        for channel_id, offset in index.message_index_offsets.items():
            assert data[offset] == 0x07
            assert struct.unpack_from('<H', data, offset + 9)[0] == channel_id
            length += 9 + struct.unpack_from('<Q', data, offset + 1)[0]
        assert length == index.message_index_length
    for index in (r for r in records if isinstance(r, MetadataIndex)):
        assert data[index.offset] == 0x0C
        assert struct.unpack_from('<Q', data, index.offset + 1)[0] + 9 == index.length
    assert [r.name for r in records if isinstance(r, Metadata)] == ['m1', 'm2']


def test_message_index_offsets_and_order():
    """Each index entry points at its message; entries sorted by log_time though written not."""
    ticks = _ticks(30)
    ticks[10], ticks[11] = ticks[11], ticks[10]      # one pair out of order
    data = _write(ticks, chunk_size=1 << 20)
    records = _records(data)
    chunk = next(r for r in records if isinstance(r, Chunk))
    assert (chunk.message_start_time, chunk.message_end_time) == (1_000_000, 1_029_000)
    assert chunk.compression == 'zstd'
    body = zstandard.ZstdDecompressor().decompress(
        chunk.data, max_output_size=chunk.uncompressed_size)
    for index in (r for r in records if isinstance(r, MessageIndex)):
        times = [t for t, _ in index.records]
        assert times == sorted(times) and len(times) == 30
        for log_time, offset in index.records:
            opcode, _, channel, _, logged = struct.unpack_from('<BQHIQ', body, offset)
            assert (opcode, channel, logged) == (0x05, index.channel_id, log_time)


def test_summary_crc_and_footer():
    data = _write(_ticks(50))
    footer = next(r for r in _records(data) if isinstance(r, Footer))
    assert footer.summary_crc != 0
    # spec: CRC-32 of the summary start through the footer's summary_offset_start field
    covered = data[footer.summary_start:len(data) - len(MAGIC) - 4]
    assert zlib.crc32(covered) == footer.summary_crc
    assert data[footer.summary_offset_start] == 0x0E


def test_empty_file_is_valid():
    data = _write([])
    reader = SeekingReader(io.BytesIO(data), validate_crcs=True)
    assert reader.get_summary().statistics.message_count == 0
    assert list(reader.iter_messages()) == []


@pytest.mark.parametrize('chunk_size', [1, 200, 1 << 20])
def test_chunk_size_bounds_chunks(chunk_size):
    """A chunk closes after the tick that fills it to chunk_size; the last holds the rest."""
    data = _write(_ticks(20), chunk_size=chunk_size)
    sizes = [r.uncompressed_size for r in _records(data) if isinstance(r, Chunk)]
    largest_tick = 2 * (9 + 22) + len(b'pose00000') + len(b'tw' * 4)   # two message records
    assert all(size >= chunk_size for size in sizes[:-1])
    assert all(size < chunk_size + largest_tick for size in sizes[1:])  # [0]: schema, channels
    assert len(sizes) == {1: 20, 1 << 20: 1}.get(chunk_size, len(sizes))


def test_schema_and_channels_in_the_first_chunk():
    """As libmcap writes them: a linear reader meets them before the messages."""
    records = list(StreamReader(io.BytesIO(_write(_ticks(3))), validate_crcs=True).records)
    kinds = [type(r).__name__ for r in records]
    assert kinds[:5] == ['Header', 'Schema', 'Channel', 'Channel', 'Message']


@pytest.mark.parametrize('chunk_size', [1, 2000, 1 << 20])
def test_columns_write_the_same_bytes_as_messages_one_by_one(chunk_size):
    """add_columns (numpy records) and add_messages give byte-identical files, chunks included."""
    ticks = [(1_000 + 10 * i, 2_000 + 10 * i, (b'p%04d' % i, b'tw%03d' % (i % 7)))
             for i in range(500)]
    ticks[100], ticks[101] = ticks[101], ticks[100]         # log times not in order

    def in_columns(writer, channels):
        for start, end in ((0, 1), (1, 250), (250, 500)):
            part = ticks[start:end]
            columns = [np.frombuffer(b''.join(t[2][j] for t in part), 'V5') for j in range(2)]
            sequences = np.arange(start, end, dtype=np.uint32)
            logs = np.array([t[0] for t in part], np.int64)
            pubs = np.array([t[1] for t in part], np.int64)
            done = 0
            while done < len(part):     # it stops where a chunk closes
                done += writer.add_columns(channels, sequences[done:], logs[done:], pubs[done:],
                                           [column[done:] for column in columns])

    expected = _write(ticks, chunk_size)
    assert _file(chunk_size, in_columns) == expected
    assert SeekingReader(io.BytesIO(expected), validate_crcs=True).get_summary() \
        .statistics.message_count == 1000
