"""Logs without the node: offline plans to MCAP, info, reading truncated files, replay."""

from collections import Counter
from pathlib import Path
import shutil
import subprocess
import sys

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Message
from mcap.stream_reader import StreamReader
import numpy as np
from orientation_planner.bag import reader as logs
from orientation_planner.bag.scan import McapScan
from orientation_planner.bag.summary import log_summary_lines, step_ratios
from orientation_planner.ros.log_messages import decode, logged_sample
from orientation_planner.ros.offline_log import PLAN_METADATA
from orientation_planner.core.waypoints import build_trajectory, load_waypoint_file
import pytest

REPOSITORY = Path(__file__).resolve().parent.parent
HELIX = REPOSITORY / 'config' / 'paper_helix.yaml'
COMMAND = Path(sys.executable).parent / 'orientation-planner'
NAV2 = REPOSITORY.parent / 'shared' / 'data' / 'nav2_turtlebot.mcap'


def _run(*args, cwd):
    return subprocess.run([str(COMMAND), *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=120)


@pytest.fixture(scope='module')
def helix_mcap(tmp_path_factory):
    """Plan the paper's helix offline into an MCAP file at 100 Hz."""
    out = tmp_path_factory.mktemp('plan') / 'helix.mcap'
    run = _run('plan', HELIX, '-o', out, cwd=out.parent)
    assert run.returncode == 0, run.stderr
    return out


def test_offline_mcap_is_read_by_rosbags(helix_mcap):
    from rosbags.highlevel import AnyReader
    with AnyReader([helix_mcap]) as reader:
        counts = Counter(c.topic for c, _, _ in reader.messages())
        types = {c.topic: c.msgtype for c in reader.connections}
        poses = [reader.deserialize(raw, c.msgtype) for c, _, raw in
                 reader.messages(connections=[c for c in reader.connections if c.topic == 'pose'])]
    assert counts == {'pose': 201, 'twist': 201, 'accel': 201, 'waypoints': 1,
                      'planned_path': 1}
    assert types['pose'] == 'geometry_msgs/msg/PoseStamped'
    assert types['planned_path'] == 'nav_msgs/msg/Path'
    stamps = np.array([p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for p in poses])
    np.testing.assert_array_equal(np.diff(stamps), 10_000_000)
    quats = np.array([[p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                       p.pose.orientation.w] for p in poses])
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-12)


def test_offline_mcap_keeps_the_waypoint_file(helix_mcap):
    log = logs.read_log(helix_mcap)
    assert not log.truncated
    assert log.metadata[PLAN_METADATA]['waypoint_file'] == HELIX.read_text()


def test_info_lists_the_topics_of_a_real_rosbag2_recording(tmp_path):
    if not NAV2.exists():
        pytest.skip(f'{NAV2} is absent (shared data folder not beside the repository)')
    run = _run('info', NAV2, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    rows = {line.split()[0]: line.split() for line in run.stdout.splitlines()
            if line.startswith('/')}
    assert {topic: int(row[2]) for topic, row in rows.items()} == {
        '/odom': 2639, '/tf': 5422, '/tf_static': 1, '/amcl_pose': 135}
    assert rows['/odom'][1] == 'nav_msgs/msg/Odometry'


def test_info_of_an_offline_plan(helix_mcap, tmp_path):
    run = _run('info', helix_mcap, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert 'inputs        1 received (an offline plan, planned once)' in run.stdout
    rate = next(line for line in run.stdout.splitlines() if line.startswith('pose '))
    assert float(rate.split()[-1]) == pytest.approx(100.0, rel=1e-6)
    omega = next(line for line in run.stdout.splitlines() if line.startswith('max |omega|'))
    assert float(omega.split()[2]) == pytest.approx(2.976, abs=2e-3)


@pytest.fixture(scope='module')
def dense_mcap(tmp_path_factory):
    """Plan the paper's helix offline into an MCAP file at 10 kHz (several chunks)."""
    out = tmp_path_factory.mktemp('dense') / 'dense.mcap'
    run = _run('plan', HELIX, '--rate', 10000, '-o', out, cwd=out.parent)
    assert run.returncode == 0, run.stderr
    return out


def test_a_dense_offline_plan_loses_nothing(dense_mcap):
    """20 001 ticks (60 003 messages) outrun the recorder's 10 000-message queue: it waits."""
    with open(dense_mcap, 'rb') as stream:
        stats = SeekingReader(stream).get_summary().statistics
    assert sorted(stats.channel_message_counts.values()) == [1, 1, 20001, 20001, 20001]


def test_a_truncated_file_is_read_up_to_the_cut(helix_mcap, tmp_path):
    data = helix_mcap.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:len(data) * 2 // 3])
    log = logs.read_log(cut)
    assert log.truncated
    full = logs.read_log(helix_mcap)
    # Whatever was read is a prefix of the complete file's messages, byte for byte.
    assert 0 < len(log.messages) <= len(full.messages)
    assert all(a == b for a, b in zip(log.messages, full.messages))
    run = _run('info', cut, cwd=tmp_path)
    assert run.returncode == 0 and 'TRUNCATED' in run.stdout


def test_a_cut_chunk_gives_its_whole_messages_to_the_scan(tmp_path):
    # A cut three quarters into the last chunk: mcap's stream reader stops at that chunk; the
    # scan that repair rebuilds from decompresses what is there and returns the whole messages
    # in it too (info and verify read the whole chunks only).
    out = tmp_path / 'dense.mcap'
    assert _run('plan', HELIX, '--rate', 2000, '-o', out, cwd=tmp_path).returncode == 0
    with open(out, 'rb') as stream:
        last = max(SeekingReader(stream).get_summary().chunk_indexes,
                   key=lambda index: index.chunk_start_offset)
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(out.read_bytes()[:last.chunk_start_offset + last.chunk_length * 3 // 4])
    before = 0
    with open(cut, 'rb') as stream:
        with pytest.raises(McapError):
            for record in StreamReader(stream).records:
                before += isinstance(record, Message)
    scan, whole = McapScan(cut), McapScan(out)
    cut_messages = [record for record in scan if isinstance(record, Message)]
    messages = [record for record in whole if isinstance(record, Message)]
    assert before < len(cut_messages) < len(messages)
    assert cut_messages == messages[:len(cut_messages)]
    assert 'cut in a chunk record' in scan.problem and whole.problem is None
    assert len(logs.read_log(cut).messages) <= before       # the whole chunks only


def test_bag_directory_lists_its_files_in_split_order(helix_mcap, tmp_path):
    bag = tmp_path / 'bag'
    bag.mkdir()
    for index in (10, 2, 0, 1):
        shutil.copy(helix_mcap, bag / f'run_{index}.mcap')
    assert [p.name for p in logs.mcap_files(bag)] == ['run_0.mcap', 'run_1.mcap', 'run_2.mcap',
                                                      'run_10.mcap']


def test_verify_an_offline_plan_and_catch_tampering(helix_mcap, tmp_path):
    run = _run('verify', helix_mcap, cwd=tmp_path)
    assert run.returncode == 0, run.stdout + run.stderr
    deviation = float(next(line for line in run.stdout.splitlines()
                           if 'max orientation deviation' in line).split()[3])
    assert deviation < 1e-12
    tampered = tmp_path / 'tampered.yaml'
    tampered.write_text(HELIX.read_text().replace('climb_rate: 0.2', 'climb_rate: 0.2001'))
    out = tmp_path / 'tampered.mcap'
    assert _run('plan', tampered, '-o', out, cwd=tmp_path).returncode == 0
    # Edit the (uncompressed) metadata record back to the original climb rate: the logged
    # poses were planned with 0.2001 m/s and no longer match the plan of the file they claim.
    data = out.read_bytes()
    assert data.count(b'climb_rate: 0.2001') >= 1
    out.write_bytes(data.replace(b'climb_rate: 0.2001', b'climb_rate: 0.2000'))
    assert 'climb_rate: 0.2000' in logs.read_log(out).metadata[PLAN_METADATA]['waypoint_file']
    run = _run('verify', out, cwd=tmp_path)
    assert run.returncode == 1, run.stdout + run.stderr
    assert 'FAILED' in run.stdout


def test_unknown_log_is_a_clear_error(tmp_path):
    run = _run('info', tmp_path / 'nothing', cwd=tmp_path)
    assert run.returncode == 2 and 'no such log' in run.stderr


def test_plot_a_log_and_a_waypoint_file(helix_mcap, tmp_path):
    for source in (helix_mcap, REPOSITORY / 'config' / 'paper_point_to_point.yaml'):
        png = tmp_path / (Path(source).stem + '.png')
        run = _run('plot', source, '-o', png, cwd=tmp_path)
        assert run.returncode == 0, run.stderr
        assert png.read_bytes()[:4] == b'\x89PNG'


def test_logged_sample_is_what_was_planned(helix_mcap):
    from orientation_planner.core.waypoints import build_trajectory, load_waypoint_file
    sample = logged_sample(logs.read_log(helix_mcap))
    expected = build_trajectory(load_waypoint_file(HELIX)).sample(sample.t)
    for name in ('p', 'v', 'a', 'q', 'omega', 'alpha'):
        np.testing.assert_allclose(getattr(sample, name), getattr(expected, name), atol=1e-9,
                                   err_msg=name)


def test_step_ratios_pass_a_smooth_plan_and_catch_a_jump():
    trajectory = build_trajectory(load_waypoint_file(HELIX))
    s = trajectory.sample(np.arange(0.0, trajectory.duration, 0.001))
    smooth = step_ratios(s.t, s.p, s.q, s.v, s.omega, s.a, s.alpha)
    assert set(smooth) == {'position', 'orientation', 'velocity', 'omega'}
    assert max(smooth.values()) <= 1.0
    p = s.p.copy()
    p[500:] += [0.01, 0.0, 0.0]           # a 1 cm jump at 0.5 s, where it moves ~2 mm a tick
    jumped = step_ratios(s.t, p, s.q, s.v, s.omega)
    assert set(jumped) == {'position', 'orientation'} and jumped['position'] > 3.0
    assert jumped['orientation'] == pytest.approx(smooth['orientation'])


def test_info_takes_counts_and_times_from_the_summary(helix_mcap, monkeypatch):
    """Counts, times, spans and metadata of a complete file without opening a chunk."""
    full = logs.read_log(helix_mcap)

    def no_chunks(*args):
        raise AssertionError('a chunk was read')
    monkeypatch.setattr(logs, '_decompress', no_chunks)
    log = logs.LogFiles(helix_mcap)
    assert log.counts == Counter(m.topic for m in full.messages)
    times = [m.log_time for m in full.messages]
    assert log.time_range == (min(times), max(times))
    poses = [m.log_time for m in full.on('pose')]
    assert log.time_span('pose') == (min(poses), max(poses))
    assert log.metadata[PLAN_METADATA] == full.metadata[PLAN_METADATA]
    assert not log.truncated


def test_batches_and_stamped_values_are_what_was_recorded(helix_mcap):
    full = logs.read_log(helix_mcap)
    log = logs.LogFiles(helix_mcap)
    for topic, count in (('pose', 7), ('twist', 6)):
        batches = list(log.batches([topic]))
        messages = [m for batch in batches for m in batch.messages()]
        assert messages == full.on(topic)
        values = np.concatenate([logs.stamped_values(batch, count) for batch in batches])
        decoded = [decode(m) for m in messages]
        if topic == 'pose':
            expected = [[d.pose.position.x, d.pose.position.y, d.pose.position.z,
                         d.pose.orientation.x, d.pose.orientation.y, d.pose.orientation.z,
                         d.pose.orientation.w] for d in decoded]
        else:
            expected = [[d.twist.linear.x, d.twist.linear.y, d.twist.linear.z,
                         d.twist.angular.x, d.twist.angular.y, d.twist.angular.z]
                        for d in decoded]
        np.testing.assert_array_equal(values, expected)


def test_a_truncated_file_is_indexed_up_to_the_cut(dense_mcap, tmp_path):
    data = dense_mcap.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:len(data) * 2 // 3])
    read = logs.read_log(cut)
    log = logs.LogFiles(cut)
    assert log.truncated and log.truncated_files[0][1].startswith('cut inside a record')
    assert len(log.files[0].chunks) > 1
    assert 0 < len(read.on('pose')) < 20001
    assert {t: n for t, n in log.counts.items() if n} == Counter(m.topic for m in read.messages)
    assert [m for b in log.batches(['pose']) for m in b.messages()] == read.on('pose')
    zeros = tmp_path / 'zeros.mcap'          # a crash can leave zeros where the file grew
    zeros.write_bytes(data[:log.files[0].chunks[-1].offset] + bytes(4096))
    zeroed = logs.LogFiles(zeros)
    assert zeroed.truncated_files[0][1] == (f'not a record at byte '
                                            f'{log.files[0].chunks[-1].offset} (opcode 0)')
    assert 0 < zeroed.counts['pose'] <= log.counts['pose']
    run = _run('verify', cut, cwd=tmp_path)
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'TRUNCATED' in run.stdout
    assert f'poses compared  {len(read.on("pose"))}' in run.stdout


@pytest.mark.parametrize('name', ['helix.csv', 'empty.txt', 'paper_helix.yaml'])
def test_info_and_verify_refuse_what_is_not_mcap(tmp_path, name):
    path = tmp_path / name
    if name.endswith('.csv'):
        assert _run('plan', HELIX, '-o', path, cwd=tmp_path).returncode == 0
    elif name.endswith('.yaml'):
        shutil.copy(HELIX, path)
    else:
        path.write_text('not a log\n')
    for verb in ('info', 'verify'):
        run = _run(verb, path, cwd=tmp_path)
        assert run.returncode == 2 and run.stdout == '', (verb, run.stdout)
        assert run.stderr == f'error: {path}: not an MCAP file (it starts with ' \
            f'{path.read_bytes()[:8]!r}, not the MCAP magic)\n'


def _traced_peak(function, *args):
    """Peak memory (bytes) that tracemalloc sees while ``function(*args)`` runs."""
    import tracemalloc
    tracemalloc.start()
    try:
        function(*args)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_info_and_verify_memory_does_not_grow_with_the_log(tmp_path):
    """The same plan at 1 kHz and 4 kHz: four times the messages, not four times the memory."""
    from orientation_planner.verification import verify_log
    peaks = {}
    for rate in (1000, 4000):
        out = tmp_path / f'helix_{rate}.mcap'
        assert _run('plan', HELIX, '-o', out, '--rate', rate, cwd=tmp_path).returncode == 0
        log = logs.LogFiles(out)
        assert log.counts['pose'] == 2 * rate + 1
        peaks[rate] = (_traced_peak(log_summary_lines, log, decode),
                       _traced_peak(verify_log, out))
    for small, large in zip(peaks[1000], peaks[4000]):
        assert large < 1.5 * small, peaks
