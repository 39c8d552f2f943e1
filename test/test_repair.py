"""``orientation-planner repair``: bags cut at any byte and by a full disk, read back by others."""

from pathlib import Path
import random
import subprocess
import sys

from bag_checks import assert_whole, mcap_counts
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk, StreamReader
from orientation_planner.bag.recorder import BagRecorder
from orientation_planner.bag.repair import repair_log
import pytest
from rclpy.serialization import serialize_message
from reliability_helpers import resize_tmpfs, tmpfs
from std_msgs.msg import UInt8MultiArray
from test_recorder import fill_disk_recording, pose_stamped, stamp, T0

PERIOD = 10_000_000                     # ns: 100 Hz
COMMAND = Path(sys.executable).parent / 'orientation-planner'


def _record(parent, count, chunk_size, payload=0):
    """
    Record ``count`` instants into a bag; return (bag directory, its .mcap file).

    Each instant a pose; every 10th a diagnostics message; with ``payload`` a UInt8MultiArray
    of that many random bytes (incompressible: a zstd chunk of many blocks).
    """
    rng = random.Random(count)
    rec = BagRecorder(parent, clock=lambda: T0, chunk_size=chunk_size, serialize=serialize_message)
    rec.add_topic('/pose', 'geometry_msgs/msg/PoseStamped')
    rec.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
    rec.add_topic('/blob', 'std_msgs/msg/UInt8MultiArray')
    rec.add_metadata('orientation_planner/parameters', {'rate_hz': '100.0'})
    for i in range(count):
        now = T0 + i * PERIOD
        assert rec.write('/pose', pose_stamped(now, i), now)
        if i % 10 == 0:
            diag = DiagnosticArray()
            diag.header.stamp = stamp(now)
            diag.status = [DiagnosticStatus(level=DiagnosticStatus.OK, name='planner',
                                            message=f'moving {i}')]
            assert rec.write('/diagnostics', diag, now + 1000)
        if payload:
            assert rec.write('/blob', UInt8MultiArray(data=rng.randbytes(payload)), now + 2000)
    assert rec.close() and rec.error is None
    return rec.path, rec.files[0]


def _messages(file):
    """(topic, log_time, data) of every message of a whole file in file order (mcap's reader)."""
    with open(file, 'rb') as stream:
        return [(channel.topic, message.log_time, bytes(message.data)) for _, channel, message
                in make_reader(stream, validate_crcs=True).iter_messages(log_time_order=False)]


def _chunks(file):
    """(start, end offset, messages up to its end) of each chunk of a whole file, by mcap."""
    with open(file, 'rb') as stream:
        indexes = sorted(make_reader(stream).get_summary().chunk_indexes,
                         key=lambda index: index.chunk_start_offset)
        stream.seek(0)
        counts = [sum(isinstance(r, Message) for r in breakup_chunk(record, True)) for record
                  in StreamReader(stream, emit_chunks=True, validate_crcs=True).records
                  if isinstance(record, Chunk)]
    assert len(counts) == len(indexes)
    totals = [sum(counts[:k + 1]) for k in range(len(counts))]
    return [(index.chunk_start_offset, index.chunk_start_offset + index.chunk_length, total)
            for index, total in zip(indexes, totals)]


def _cut_copy(file, offset, directory):
    """Copy the first ``offset`` bytes of a bag's file into a new bag directory ``directory``."""
    directory.mkdir(parents=True)
    cut = directory / file.name
    with open(file, 'rb') as source:
        cut.write_bytes(source.read(offset))
    return cut


def _repaired_messages(directory, cut, original):
    """Assert the bag at ``directory`` whole and its messages the original's first ones."""
    counts = assert_whole(directory)
    kept = _messages(cut)
    assert kept == original[:len(kept)]
    assert sum(counts.values()) == len(kept)
    return kept


@pytest.fixture(scope='module')
def small_bag(tmp_path_factory):
    """1 800 poses and 180 diagnostics in chunks of 4 KiB: (directory, file, messages)."""
    bag, file = _record(tmp_path_factory.mktemp('small'), 1800, chunk_size=4096)
    return bag, file, _messages(file)


def _cut_offsets(size, ends):
    """Every byte of the start, either side of four chunk ends and of the end; 100 between."""
    chosen = set(range(0, 80))                              # magic, header, first records
    for _, end, _ in ends[:2] + ends[-2:]:
        chosen.update(range(end - 15, end + 15))
    chosen.update(range(size - 50, size + 1))               # summary, footer, closing magic
    chosen.update(range(0, size, size // 100))
    return sorted(offset for offset in chosen if 0 <= offset <= size)


def test_repair_of_a_file_cut_at_any_byte(small_bag, tmp_path, record_property):
    # Outcome at every offset: no exception; the messages kept are the original's first ones
    # in file order, at least all those of the chunks that end before the cut; mcap's seeking
    # reader (CRCs checked) and rosbags read the repaired bag; metadata.yaml matches it.
    bag, file, messages = small_bag
    ends = _chunks(file)
    offsets = _cut_offsets(file.stat().st_size, ends)
    assert len(offsets) > 300 and len(ends) > 10 and ends[-1][2] == len(messages)
    from_cut_chunks = 0
    for offset in offsets:
        directory = tmp_path / str(offset) / bag.name
        cut = _cut_copy(file, offset, directory)
        report = repair_log(directory, backup=False)
        kept = _repaired_messages(directory, cut, messages)
        whole = max([n for _, end, n in ends if end <= offset], default=0)
        assert len(kept) >= whole, (offset, len(kept), whole)
        assert report.metadata_written and report.files[0].count == len(kept)
        torn = report.files[0].torn
        from_cut_chunks += torn.messages if torn is not None else 0
    record_property('cuts', len(offsets))
    # a cut in a chunk of one zstd block recovers nothing of it; the summary cuts do
    print(f'{len(offsets)} cuts repaired, {from_cut_chunks} messages from cut chunks')


def test_repair_recovers_the_whole_messages_of_a_cut_zstd_chunk(tmp_path):
    # One chunk of about 600 KiB (several zstd blocks), cut halfway through its compressed
    # data: the messages in its decompressible part come back, and the report says what.
    bag, file = _record(tmp_path / 'big', 500, chunk_size=2 ** 20, payload=1200)
    messages = _messages(file)
    (_, end, total), = _chunks(file)
    directory = tmp_path / 'cut' / bag.name
    cut = _cut_copy(file, end // 2, directory)
    report = repair_log(directory)
    kept = _repaired_messages(directory, cut, messages)
    torn = report.files[0].torn
    assert 0 < len(kept) == torn.messages < total, (len(kept), total)
    text = '\n'.join(report.lines)
    assert f'{torn.messages} whole messages recovered' in text and 'lost: its last' in text
    assert (directory / f'{file.name}.orig').read_bytes() == file.read_bytes()[:end // 2]


def test_repair_of_a_split_bag_cut_in_its_last_file(tmp_path):
    # rosbag2's split (record_max_bytes): the finished files are left as they are, the cut
    # last one is written again, and metadata.yaml lists them all with the topics' counts.
    rec = BagRecorder(tmp_path / 'split', clock=lambda: T0, max_bytes=40_000, chunk_size=4096,
                      serialize=serialize_message)
    rec.add_topic('/pose', 'geometry_msgs/msg/PoseStamped')
    for i in range(3000):
        assert rec.write('/pose', pose_stamped(T0 + i * PERIOD, i), T0 + i * PERIOD)
    assert rec.close() and rec.error is None and len(rec.files) >= 3
    everything = [m for file in rec.files for m in _messages(file)]
    (rec.path / 'metadata.yaml').unlink()
    last = rec.files[-1]
    untouched = {file: file.read_bytes() for file in rec.files[:-1]}
    last.write_bytes(last.read_bytes()[:last.stat().st_size // 2])
    report = repair_log(rec.path)
    assert [file.repaired for file in report.files] == [False] * len(untouched) + [True]
    assert all(file.read_bytes() == data for file, data in untouched.items())
    counts = assert_whole(rec.path)
    kept = [m for file in rec.files for m in _messages(file)]
    assert kept == everything[:len(kept)] and counts['/pose'] == len(kept) > 3000 * 0.6


def test_repair_keeps_the_chunks_around_a_damaged_one(small_bag, tmp_path):
    # Bytes overwritten inside one chunk's compressed data (bit rot, a bad copy): that chunk
    # is reported damaged, every message of the other chunks is kept, the readers read it.
    bag, file, messages = small_bag
    (_, _, before), (begin, end, through) = _chunks(file)[4:6]
    for at in (begin + 60, (begin + end) // 2, end - 30):
        data = bytearray(file.read_bytes())
        data[at:at + 4] = b'\xff\x00\xff\x00'
        directory = tmp_path / str(at) / bag.name
        directory.mkdir(parents=True)
        (directory / file.name).write_bytes(data)
        report = repair_log(directory, backup=False)
        assert [offset for offset, _ in report.files[0].damaged] == [begin], report.lines
        assert f'damaged     the chunk at byte {begin}' in '\n'.join(report.lines)
        assert_whole(directory)
        kept = _messages(directory / file.name)
        assert kept[:before] == messages[:before], at
        assert kept[len(kept) - (len(messages) - through):] == messages[through:], at


def test_repair_is_idempotent_and_keeps_whole_files(small_bag, tmp_path):
    bag, file, messages = small_bag
    directory = tmp_path / bag.name
    cut = _cut_copy(file, file.stat().st_size - 100, directory)
    assert repair_log(directory).files[0].repaired
    repaired = cut.read_bytes()
    again = repair_log(directory)
    assert not again.files[0].repaired and not again.metadata_written
    assert 'nothing to repair' in again.lines[-1] and cut.read_bytes() == repaired
    assert sorted(p.name for p in directory.iterdir()) == [
        'metadata.yaml', file.name, f'{file.name}.orig']
    assert _messages(cut) == messages                       # only the summary was cut


def test_repair_of_a_bag_cut_by_a_full_disk(tmp_path):
    # On the full disk repair fails (exit 1 in the command) and leaves the bag as it was, with
    # no temporary file; with room again it makes the bag whole.
    with tmpfs(tmp_path / 'disk', '192k') as disk:
        rec = fill_disk_recording(disk)
        bag, file = rec.path, rec.files[0]
        before = file.read_bytes()
        with pytest.raises(OSError):
            repair_log(bag)
        assert sorted(p.name for p in bag.iterdir()) == [file.name]
        assert file.read_bytes() == before
        resize_tmpfs(disk, '4m')
        report = repair_log(bag)
        counts = assert_whole(bag)
        assert counts['/blob'] == report.files[0].count > 50
        assert mcap_counts(file) == counts


def _command(*args):
    return subprocess.run([str(COMMAND), 'repair', *map(str, args)], capture_output=True,
                          text=True, timeout=120)


def test_the_repair_command_reports_what_it_recovered(small_bag, tmp_path):
    bag, file, messages = small_bag
    directory = tmp_path / bag.name
    cut = _cut_copy(file, file.stat().st_size // 2, directory)
    run = _command(cut)                     # one file of a bag: the bag is repaired
    assert run.returncode == 0 and not run.stderr, run.stderr
    for text in (f'bag           {directory}', f'repaired      {file.name}: ',
                 ' kept ', ' dropped ', f'original    kept as {file.name}.orig', '/pose',
                 '/diagnostics', 'wrote '):
        assert text in run.stdout, (text, run.stdout)
    total = int(run.stdout.split('\nall')[1].split()[0])
    assert total == sum(assert_whole(directory).values()) > 0


def test_the_repair_command_repairs_a_lone_file_without_metadata(small_bag, tmp_path):
    _, file, messages = small_bag
    lone = tmp_path / 'plan.mcap'
    lone.write_bytes(file.read_bytes()[:-1])
    run = _command(lone, '--no-backup')
    assert run.returncode == 0, run.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ['plan.mcap']
    assert _messages(lone) == messages


@pytest.mark.parametrize('make, message', [
    (lambda d: d / 'absent', 'no such log'),
    (lambda d: d / 'notes.txt', 'not an MCAP file'),
    (lambda d: d, 'a directory without .mcap files'),
    (lambda d: d / 'bag', 'not an MCAP file'),
], ids=['missing', 'text file', 'empty directory', 'directory of a non-MCAP file'])
def test_the_repair_command_refuses_bad_arguments_with_one_line_and_status_2(
        tmp_path, make, message):
    (tmp_path / 'notes.txt').write_text('not a bag\n')
    (tmp_path / 'bag').mkdir()
    (tmp_path / 'bag' / 'bag_0.mcap').write_bytes(b'PK\x03\x04 a zip, say')
    empty = tmp_path / 'empty'
    empty.mkdir()
    run = _command(make(empty if message.startswith('a directory') else tmp_path))
    assert run.returncode == 2 and message in run.stderr and not run.stdout, run
    assert len(run.stderr.strip().splitlines()) == 1 and 'Traceback' not in run.stderr
