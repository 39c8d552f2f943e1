"""The rosbag2-compatible MCAP recorder: real files, read back by rosbags, mcap and by hand."""

import errno
import logging
import os
from pathlib import Path
import random
import re
import signal
import struct
import subprocess
import sys
import textwrap
import threading
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped, Pose, PoseArray, PoseStamped, TwistStamped
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from nav_msgs.msg import Path as PathMsg
import numpy as np
from orientation_planner.bag import bag_files
from orientation_planner.bag.reader import read_log
from orientation_planner.bag.recorder import BagRecorder
from orientation_planner.bag.rosbag2 import (DEFAULT_CHUNK_SIZE, OfferedQos, qos_yaml, schema_text,
                                             type_hash)
from orientation_planner.ros.messages import ROW_FIELDS, STATE_TYPES, StateCdr
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from reliability_helpers import fill, tmpfs
from rosbags.highlevel import AnyReader
from std_msgs.msg import UInt8MultiArray
from visualization_msgs.msg import Marker, MarkerArray
import yaml

REPO = Path(__file__).resolve().parents[1]
T0 = 1_800_000_000_123_456_789          # ns since the epoch: 2027-01-15
PERIOD = 10_000_000                     # 100 Hz


def stamp(ns):
    """builtin_interfaces/Time of ``ns`` nanoseconds since the epoch."""
    return Time(sec=ns // 10 ** 9, nanosec=ns % 10 ** 9)


def pose_stamped(ns, x=0.0):
    """Make a PoseStamped with stamp ``ns`` and position.x ``x``."""
    msg = PoseStamped()
    msg.header.stamp = stamp(ns)
    msg.header.frame_id = 'world'
    msg.pose.position.x = float(x)
    msg.pose.orientation.w = 1.0
    return msg


def header_ns(msg):
    """Return the message's header stamp in ns, or None if it has no header."""
    header = getattr(msg, 'header', None)
    return None if header is None else header.stamp.sec * 10 ** 9 + header.stamp.nanosec


def read_tolerant(path):
    """
    Messages of the complete chunks of a possibly truncated MCAP file, in file order.

    What a reader can recover after the writer was killed: it walks the records from the start
    (validating chunk CRCs) and stops at the first incomplete one. Returns a list of
    ``(topic, schema name, log_time, publish_time, data)``.
    """
    schemas, channels, found = {}, {}, []
    with open(path, 'rb') as stream:
        try:
            for record in StreamReader(stream, validate_crcs=True).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    channel = channels[record.channel_id]
                    found.append((channel.topic, schemas[channel.schema_id].name,
                                  record.log_time, record.publish_time, record.data))
        except (McapError, struct.error):
            pass                        # the torn end of the file
    return found


# --------------------------------------------------------------------------------------------
# A recorded bag: a few hundred messages of every type the node records
# --------------------------------------------------------------------------------------------

TOPICS = {
    '/pose': 'geometry_msgs/msg/PoseStamped',
    '/twist': 'geometry_msgs/msg/TwistStamped',
    '/accel': 'geometry_msgs/msg/AccelStamped',
    '/planned_path': 'nav_msgs/msg/Path',
    '/markers': 'visualization_msgs/msg/MarkerArray',
    '/waypoints': 'geometry_msgs/msg/PoseArray',
    '/waypoint_path': 'nav_msgs/msg/Path',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
PARAMETERS = {'rate_hz': '100.0', 'frame_id': 'world', 'timing_law': 'cubic'}


def _messages():
    """(topic, message, log_time) in log-time order: 100 Hz outputs plus inputs now and then."""
    out = []
    for i in range(100):
        now = T0 + i * PERIOD
        header_ns = now - 500_000       # stamped half a millisecond before it is logged
        out.append(('/pose', pose_stamped(header_ns, i), now))
        twist = TwistStamped()
        twist.header.stamp = stamp(header_ns)
        twist.twist.angular.z = 0.1 * i
        out.append(('/twist', twist, now + 1000))
        accel = AccelStamped()
        accel.header.stamp = stamp(header_ns)
        accel.accel.linear.y = -0.01 * i
        out.append(('/accel', accel, now + 2000))
        if i % 10 == 0:
            diag = DiagnosticArray()
            diag.header.stamp = stamp(header_ns)
            diag.status = [DiagnosticStatus(level=DiagnosticStatus.OK, name='planner',
                                            message='moving',
                                            values=[KeyValue(key='i', value=str(i))])]
            out.append(('/diagnostics', diag, now + 3000))
        if i % 40 == 0:
            waypoints = PoseArray()
            waypoints.header.stamp = stamp(header_ns)
            waypoints.poses = [Pose() for _ in range(3)]
            out.append(('/waypoints', waypoints, now + 4000))
            path = PathMsg()
            path.header.stamp = stamp(header_ns)
            path.poses = [pose_stamped(header_ns + k * PERIOD, k) for k in range(50)]
            out.append(('/planned_path', path, now + 5000))
            markers = MarkerArray(markers=[Marker(id=k, type=Marker.ARROW) for k in range(5)])
            out.append(('/markers', markers, now + 6000))
        if i in (20, 70):
            path = PathMsg()
            path.header.stamp = stamp(header_ns)
            path.poses = [pose_stamped(header_ns + k * 10 ** 9, k) for k in range(4)]
            out.append(('/waypoint_path', path, now + 7000))
    return out


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    """Record the messages of ``_messages`` into a fresh bag; return (recorder, messages)."""
    messages = _messages()
    rec = BagRecorder(tmp_path_factory.mktemp('bags') / 'runs', clock=lambda: T0,
                      serialize=serialize_message)
    for topic, msg_type in TOPICS.items():
        rec.add_topic(topic, msg_type, LATCHED if topic in ('/planned_path', '/markers')
                      else None)
    rec.add_metadata('orientation_planner/parameters', PARAMETERS)
    for topic, msg, log_time in messages:
        if topic == '/pose':            # already-serialised bytes, stamp passed explicitly
            header = msg.header.stamp
            assert rec.write(topic, serialize_message(msg), log_time,
                             header.sec * 10 ** 9 + header.nanosec)
        else:
            assert rec.write(topic, msg, log_time)
    assert rec.close()
    assert rec.error is None and rec.dropped == 0 and rec.written == len(messages)
    return rec, messages


def _expected_counts(messages):
    counts = {}
    for topic, _, _ in messages:
        counts[topic] = counts.get(topic, 0) + 1
    return counts


def test_bag_layout(bag):
    rec, _ = bag
    assert re.fullmatch(r'orientation_planner_\d{4}_\d\d_\d\d-\d\d_\d\d_\d\d', rec.path.name)
    assert sorted(p.name for p in rec.path.iterdir()) == [
        'metadata.yaml', f'{rec.path.name}_0.mcap']
    assert rec.files == [rec.path / f'{rec.path.name}_0.mcap']


@pytest.mark.parametrize('target', ['directory', 'file'])
def test_rosbags_reads_every_message(bag, target):
    rec, messages = bag
    path = rec.path if target == 'directory' else rec.files[0]
    expected = _expected_counts(messages)
    seen = {}
    last_log, last_stamp = {}, {}
    with AnyReader([path]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        assert {c.topic: c.msgcount for c in reader.connections} == expected
        for connection, log_time, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            topic = connection.topic
            index = seen.get(topic, 0)
            seen[topic] = index + 1
            ns = header_ns(msg) or log_time            # MarkerArray has no header
            assert log_time > last_log.get(topic, 0) and ns > last_stamp.get(topic, 0)
            last_log[topic], last_stamp[topic] = log_time, ns
            if topic == '/pose':
                assert msg.pose.position.x == index and msg.header.frame_id == 'world'
            if topic == '/planned_path':
                assert len(msg.poses) == 50 and msg.poses[49].pose.position.x == 49
            if topic == '/diagnostics':
                assert msg.status[0].values[0].value == str(10 * index)
    assert seen == expected
    if target == 'directory':
        with AnyReader([path]) as reader:
            assert reader.message_count == len(messages)
            assert reader.start_time == T0
            qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
            assert qos['/planned_path'][0].durability.name == 'TRANSIENT_LOCAL'
            assert qos['/pose'][0].reliability.name == 'RELIABLE'


def test_mcap_records(bag):
    rec, messages = bag
    with open(rec.files[0], 'rb') as stream:
        reader = make_reader(stream, validate_crcs=True)
        header = reader.get_header()
        assert header.profile == 'ros2'
        assert header.library.startswith('orientation_planner ')
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == set(TOPICS.values())            # one schema per type
        assert {s.encoding for s in schemas.values()} == {'ros2msg'}
        for name, schema in schemas.items():
            assert schema.data == schema_text(name).encode()
        assert len(summary.channels) == len(TOPICS)
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            assert list(channel.metadata) == ['offered_qos_profiles', 'topic_type_hash']
            msg_type = summary.schemas[channel.schema_id].name
            assert msg_type == TOPICS[channel.topic]
            assert channel.metadata['topic_type_hash'] == type_hash(msg_type)
            assert yaml.safe_load(channel.metadata['offered_qos_profiles'])[0]['depth'] in (1, 10)
        stats = summary.statistics
        assert stats.message_count == len(messages)
        assert stats.schema_count == len(set(TOPICS.values()))
        assert stats.channel_count == len(TOPICS)
        assert stats.metadata_count == 2
        assert stats.chunk_count == len(summary.chunk_indexes) >= 1
        assert stats.message_start_time == T0
        assert stats.message_end_time == max(log for _, _, log in messages)
        by_topic = {summary.channels[k].topic: v for k, v in stats.channel_message_counts.items()}
        assert by_topic == _expected_counts(messages)
        for index in summary.chunk_indexes:
            assert index.compression == 'zstd'
            assert index.message_index_offsets and index.message_index_length > 0
            assert index.compressed_size < index.uncompressed_size
        assert {m.name for m in summary.metadata_indexes} == {
            'orientation_planner/parameters', 'rosbag2'}
        records = {m.name: m.metadata for m in reader.iter_metadata()}
        assert records['orientation_planner/parameters'] == PARAMETERS
        assert records['rosbag2']['ROS_DISTRO'] == 'jazzy'
        inner = yaml.safe_load(records['rosbag2']['serialized_metadata'])
        assert inner['version'] == 9 and inner['message_count'] == len(messages)
        # publish_time is the header stamp, log_time when the node had it
        got = [(ch.topic, m.log_time, m.publish_time, m.data)
               for _, ch, m in reader.iter_messages(log_time_order=True)]
    want = sorted(messages, key=lambda item: item[2])
    assert [(t, log) for t, log, _, _ in got] == [(t, log) for t, _, log in want]
    for (_, _, publish, data), (_, msg, log) in zip(got, want):
        assert publish == (log if header_ns(msg) is None else header_ns(msg))
        assert deserialize_message(data, type(msg)) == msg     # (CDR padding bytes vary)


def test_metadata_yaml(bag):
    rec, messages = bag
    text = (rec.path / 'metadata.yaml').read_text()
    info = yaml.safe_load(text)['rosbag2_bagfile_information']
    assert list(info) == ['version', 'storage_identifier', 'duration', 'starting_time',
                          'message_count', 'topics_with_message_count', 'compression_format',
                          'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                          'ros_distro']
    end = max(log for _, _, log in messages)
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['starting_time'] == {'nanoseconds_since_epoch': T0}
    assert info['duration'] == {'nanoseconds': end - T0}
    assert info['message_count'] == len(messages)
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    assert info['custom_data'] is None and info['ros_distro'] == 'jazzy'
    name = f'{rec.path.name}_0.mcap'
    assert info['relative_file_paths'] == [name]
    assert info['files'] == [{'path': name, 'starting_time': {'nanoseconds_since_epoch': T0},
                              'duration': {'nanoseconds': end - T0},
                              'message_count': len(messages)}]
    counts = _expected_counts(messages)
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == set(TOPICS)
    for topic, entry in topics.items():
        meta = entry['topic_metadata']
        assert entry['message_count'] == counts[topic]
        assert list(meta) == ['name', 'type', 'serialization_format', 'offered_qos_profiles',
                              'type_description_hash']
        assert meta['type'] == TOPICS[topic] and meta['serialization_format'] == 'cdr'
        assert meta['type_description_hash'] == type_hash(TOPICS[topic])
        qos = LATCHED if topic in ('/planned_path', '/markers') else QoSProfile(depth=10)
        assert meta['offered_qos_profiles'] == yaml.safe_load(qos_yaml([qos]))
    # yaml-cpp's block style, as rosbag2 writes it: sequences indented under their key
    assert '\n  topics_with_message_count:\n    - topic_metadata:\n        name: ' in text
    assert '\n  compression_format: ""\n' in text and '\n  custom_data: ~\n' in text


# --------------------------------------------------------------------------------------------
# Rotation, as rosbag2 splits bags
# --------------------------------------------------------------------------------------------

def _summary(path):
    with open(path, 'rb') as stream:
        reader = make_reader(stream, validate_crcs=True)
        return reader.get_header(), reader.get_summary()


def test_rotation_by_size(tmp_path):
    count = 1500
    rec = BagRecorder(tmp_path, 'sized', max_bytes=20_000, clock=lambda: T0,
                      serialize=serialize_message)
    rec.add_topic('/pose', 'geometry_msgs/msg/PoseStamped')
    rec.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
    rec.add_metadata('orientation_planner/parameters', PARAMETERS)
    for i in range(count):
        assert rec.write('/pose', pose_stamped(T0 + i * PERIOD, i), T0 + i * PERIOD)
        if i == 0:                                  # a record about a moment: written once
            assert rec.add_metadata('switch/1', {'k': 'v'}, repeat=False)
    assert rec.close() and rec.error is None
    names = [p.name for p in rec.files]
    assert len(names) >= 3
    assert names == [f'{rec.path.name}_{i}.mcap' for i in range(len(names))]
    assert sorted(p.name for p in rec.path.iterdir()) == sorted(names + ['metadata.yaml'])
    info = yaml.safe_load((rec.path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == names
    assert [f['path'] for f in info['files']] == names
    total = 0
    for path, entry in zip(rec.files, info['files']):
        header, summary = _summary(path)           # each file complete: summary, footer
        assert header.profile == 'ros2'
        assert sorted(s.name for s in summary.schemas.values()) == [
            'diagnostic_msgs/msg/DiagnosticArray', 'geometry_msgs/msg/PoseStamped']
        assert sorted(c.topic for c in summary.channels.values()) == ['/diagnostics', '/pose']
        assert summary.statistics.message_count == entry['message_count'] > 0
        assert summary.statistics.message_start_time == (
            entry['starting_time']['nanoseconds_since_epoch'])
        assert {m.name for m in summary.metadata_indexes} == {
            'orientation_planner/parameters', 'rosbag2'} | (
                {'switch/1'} if path == rec.files[0] else set())
        assert path.stat().st_size < 2 * 20_000
        total += entry['message_count']
    assert total == info['message_count'] == count
    with AnyReader([rec.path]) as reader:
        xs = [reader.deserialize(raw, c.msgtype).pose.position.x
              for c, _, raw in reader.messages()]
    assert xs == list(range(count))
    assert read_log(rec.path).metadata['switch/1'] == {'k': 'v'}


def test_rotation_by_duration(tmp_path):
    rec = BagRecorder(tmp_path, 'timed', max_duration=1.0, clock=lambda: T0,
                      serialize=serialize_message)
    rec.add_topic('/pose', 'geometry_msgs/msg/PoseStamped')
    step = 100_000_000                  # 10 Hz over 3.5 s
    for i in range(35):
        assert rec.write('/pose', pose_stamped(T0 + i * step, i), T0 + i * step)
    assert rec.close()
    info = yaml.safe_load((rec.path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert [f['message_count'] for f in info['files']] == [11, 11, 11, 2]
    for entry in info['files']:
        assert entry['duration']['nanoseconds'] <= 10 ** 9
    with AnyReader([rec.path]) as reader:
        assert reader.message_count == 35


# --------------------------------------------------------------------------------------------
# Failures never reach the caller
# --------------------------------------------------------------------------------------------

def test_unwritable_directory(tmp_path, caplog):
    blocker = tmp_path / 'a_file'
    blocker.write_text('not a directory')
    with caplog.at_level(logging.ERROR, logger='orientation_planner.bag.bag_files'):
        rec = BagRecorder(blocker / 'bags', clock=lambda: T0, serialize=serialize_message)
        rec.add_topic('/pose', 'geometry_msgs/msg/PoseStamped')
        first = rec.error
        assert first and 'cannot create bag' in first
        assert rec.write('/pose', pose_stamped(T0), T0) is False
        assert rec.add_metadata('p', {'a': 'b'}) is False
        assert rec.close() and rec.close()
    assert rec.error == first
    assert rec.stats()['error'] == first and rec.written == 0
    assert len([r for r in caplog.records if r.levelno == logging.ERROR]) == 1


class WrappedFile:
    """A real file whose ``write`` subclasses replace, to simulate a failing disk."""

    def __init__(self, path):
        self._file = open(path, 'xb')

    def write(self, data):
        return self._file.write(data)

    def tell(self):
        return self._file.tell()

    def flush(self):
        self._file.flush()

    def close(self):
        self._file.close()


class FullDisk(WrappedFile):
    """A file that takes ``limit`` bytes, then fails every write as a full disk does."""

    def __init__(self, path, limit):
        super().__init__(path)
        self._limit = limit
        self.size = 0

    def write(self, data):
        if self.size + len(data) > self._limit:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.size += len(data)
        return self._file.write(data)


def wait_for(predicate, timeout=5.0):
    """Poll ``predicate`` until true or ``timeout`` seconds; return its last value."""
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.01)
    return predicate()


def test_disk_full(tmp_path, monkeypatch, caplog):
    monkeypatch.setattr(bag_files, '_open_output', lambda path: FullDisk(path, 6000))
    with caplog.at_level(logging.ERROR, logger='orientation_planner.bag.bag_files'):
        rec = BagRecorder(tmp_path, chunk_size=2048, clock=lambda: T0, serialize=serialize_message)
        rec.add_topic('/pose', 'geometry_msgs/msg/PoseStamped')
        accepted = 0
        for i in range(400):
            accepted += rec.write('/pose', pose_stamped(T0 + i * PERIOD, i), T0 + i * PERIOD)
        assert wait_for(lambda: rec.error is not None)
        assert os.strerror(errno.ENOSPC) in rec.error
        assert rec.write('/pose', pose_stamped(T0), T0) is False
        assert rec.close()
    assert 0 < rec.written < accepted
    assert len([r for r in caplog.records if r.levelno == logging.ERROR]) == 1
    # what reached the disk before it filled is still readable
    recovered = read_tolerant(rec.files[0])
    assert 0 < len(recovered) <= rec.written


def fill_disk_recording(disk):
    """
    Record random 1 000-byte messages into a bag on ``disk`` until it is full; return the rec.

    It is closed after the rest of the disk was filled too: a real ENOSPC throughout.
    """
    rng = random.Random(1)
    rec = BagRecorder(disk, clock=lambda: T0, chunk_size=16 * 1024, flush_period=0.05,
                      serialize=serialize_message)
    rec.add_topic('/blob', 'std_msgs/msg/UInt8MultiArray')
    for i in range(100_000):
        if not rec.write('/blob', UInt8MultiArray(data=rng.randbytes(1000)), T0 + i * PERIOD):
            break
        rec.drain()
    assert rec.error and os.strerror(errno.ENOSPC) in rec.error, rec.error
    fill(disk)                          # what the failed chunk left free, taken too
    rec.close()
    return rec


def test_a_full_disk_leaves_no_temporary_file(tmp_path):
    # A real full file system (a 192 KiB tmpfs): recording stops with ENOSPC, metadata.yaml
    # does not fit either, and its temporary file (metadata.yaml.tmp, empty) is removed.
    with tmpfs(tmp_path / 'disk', '192k') as disk:
        rec = fill_disk_recording(disk)
        assert sorted(p.name for p in rec.path.iterdir()) == [rec.files[0].name]
        assert read_log(rec.path).truncated


class GatedFile(WrappedFile):
    """A file whose writes wait for ``gate`` once ``armed``: a stalled disk."""

    def __init__(self, path):
        super().__init__(path)
        self.armed = False
        self.stalled = threading.Event()
        self.gate = threading.Event()

    def write(self, data):
        if self.armed:
            self.stalled.set()
            self.gate.wait()
        return self._file.write(data)


def test_full_queue_drops_without_blocking(tmp_path, monkeypatch):
    files = []

    def opener(path):
        files.append(GatedFile(path))
        return files[-1]

    monkeypatch.setattr(bag_files, '_open_output', opener)
    rec = BagRecorder(tmp_path, queue_size=50, chunk_size=1024, clock=lambda: T0)
    rec.add_topic('/pose', 'geometry_msgs/msg/PoseStamped')
    data = serialize_message(pose_stamped(T0))
    files[0].armed = True
    sent = 0
    while not files[0].stalled.is_set():          # until the writer thread waits on the disk
        assert rec.write('/pose', data, T0 + sent * PERIOD)
        sent += 1
        assert wait_for(lambda: files[0].stalled.is_set() or rec.stats()['queued'] == 0)
    results = []                  # written while the disk stalls: write() must not wait on it

    def write_more():
        results.extend(rec.write('/pose', data, T0 + (sent + i) * PERIOD) for i in range(1000))
    writer = threading.Thread(target=write_more, daemon=True)
    writer.start()
    writer.join(30.0)             # the disk stays stalled until after this join
    assert not writer.is_alive() and len(results) == 1000, 'write() waited for the disk'
    assert results.count(True) <= 50
    assert rec.dropped == results.count(False) >= 950
    assert rec.add_metadata('after', {'k': 'v'})       # metadata is never dropped
    files[0].gate.set()
    assert wait_for(lambda: rec.stats()['queued'] == 0)
    assert rec.write('/pose', data, T0 + (sent + 1000) * PERIOD)
    assert rec.close() and rec.error is None
    assert rec.written == sent + results.count(True) + 1 == sent + 1001 - rec.dropped
    _, summary = _summary(rec.files[0])
    assert summary.statistics.message_count == rec.written
    # sequence numbers count write() calls, so a gap shows the drops before a message
    with open(rec.files[0], 'rb') as stream:
        sequences = [m.sequence for _, _, m in make_reader(stream).iter_messages()]
    assert sequences[:-1] == list(range(sent + results.count(True)))
    assert sequences[-1] == sent + 1000


def test_caller_errors(tmp_path):
    rec = BagRecorder(tmp_path, clock=lambda: T0, serialize=serialize_message)
    rec.add_topic('/pose', 'geometry_msgs/msg/PoseStamped')
    rec.add_topic('/pose', 'geometry_msgs/PoseStamped')     # same again: no-op
    with pytest.raises(ValueError, match='recorded as'):
        rec.add_topic('/pose', 'geometry_msgs/msg/TwistStamped')
    with pytest.raises(ValueError, match='add_topic'):
        rec.write('/unknown', b'\x00\x01\x00\x00', T0)
    with pytest.raises(TypeError):
        rec.write('/pose', TwistStamped(), T0)
    with pytest.raises(TypeError):
        rec.add_metadata('p', {'rate_hz': 100.0})
    assert rec.write('/new', TwistStamped(), T0)             # a message object declares it
    assert rec.close()
    with AnyReader([rec.path]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == {
            '/pose': 'geometry_msgs/msg/PoseStamped', '/new': 'geometry_msgs/msg/TwistStamped'}


def test_without_serialize_it_takes_cdr_bytes_only(tmp_path):
    rec = BagRecorder(tmp_path, clock=lambda: T0)
    rec.add_topic('/pose', 'geometry_msgs/msg/PoseStamped',
                  OfferedQos(depth=1, durability='transient_local'))
    with pytest.raises(TypeError, match='no serialize function'):
        rec.write('/pose', pose_stamped(T0), T0)
    assert rec.write('/pose', serialize_message(pose_stamped(T0)), T0)
    assert rec.close() and rec.written == 1
    qos = read_log(rec.path).channel_metadata['/pose']['offered_qos_profiles']
    assert qos == qos_yaml([LATCHED])


def test_close_is_idempotent_and_names_are_unique(tmp_path):
    first = BagRecorder(tmp_path, clock=lambda: T0, serialize=serialize_message)
    second = BagRecorder(tmp_path, clock=lambda: T0, serialize=serialize_message)
    assert first.path != second.path
    assert sorted([first.path.name, second.path.name]) == [first.path.name, second.path.name]
    for rec in (first, second):
        assert rec.close() and rec.close() and rec.closed
        assert rec.write('/pose', pose_stamped(T0), T0) is False
        # an empty bag is still a valid bag
        with AnyReader([rec.path]) as reader:
            assert reader.message_count == 0
        _, summary = _summary(rec.files[0])
        assert summary.statistics.message_count == 0


def test_close_from_signal_handler(tmp_path):
    rec = BagRecorder(tmp_path, clock=lambda: T0, serialize=serialize_message)
    rec.add_topic('/pose', 'geometry_msgs/msg/PoseStamped')
    previous = signal.signal(signal.SIGALRM, lambda signum, frame: rec.close())
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.2)
        i, queued, deadline = 0, 0, time.monotonic() + 60.0
        while not rec.closed:            # write as fast as possible until the handler closes
            queued += rec.write('/pose', pose_stamped(T0 + i * PERIOD, i), T0 + i * PERIOD)
            i += 1                       # (a starved writer thread: some dropped, counted)
            assert time.monotonic() < deadline
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    assert queued and wait_for(lambda: (rec.path / 'metadata.yaml').exists())
    with AnyReader([rec.path]) as reader:
        assert reader.message_count == rec.written == queued


# --------------------------------------------------------------------------------------------
# Chunks reach the disk within flush_period: what a SIGKILL leaves behind
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('count, chunk_size', [(5, DEFAULT_CHUNK_SIZE), (300, 2048)])
def test_chunk_flushed_without_close(tmp_path, count, chunk_size):
    # 300 messages: several chunks close on size, the last one on age
    rec = BagRecorder(tmp_path, chunk_size=chunk_size, clock=lambda: T0,   # flush_period 1 s
                      serialize=serialize_message)
    rec.add_topic('/pose', 'geometry_msgs/msg/PoseStamped')
    began = time.monotonic()
    for i in range(count):
        assert rec.write('/pose', pose_stamped(T0 + i * PERIOD, i), T0 + i * PERIOD)
    time.sleep(0.3)
    read = len(read_tolerant(rec.files[0]))
    if time.monotonic() - began < 1.0:      # inside flush_period (a loaded host may not be):
        assert read < count                 # the last chunk is still open
    # No further message arrives: the open chunk closes by its age (flush_period 1 s; a loaded
    # host's writer thread may take longer to get there, hence the wait).
    assert wait_for(lambda: len(read_tolerant(rec.files[0])) == count, timeout=30.0)
    recovered = read_tolerant(rec.files[0])
    assert [(topic, name, log) for topic, name, log, _, _ in recovered] == [
        ('/pose', 'geometry_msgs/msg/PoseStamped', T0 + i * PERIOD) for i in range(count)]
    assert rec.close()


CHILD = textwrap.dedent('''
    import sys, time
    from geometry_msgs.msg import PoseStamped
    from orientation_planner.bag.recorder import BagRecorder
    from rclpy.serialization import serialize_message
    rec = BagRecorder(sys.argv[1], 'killed', serialize=serialize_message)
    rec.add_topic('/pose', 'geometry_msgs/msg/PoseStamped')
    print('ready', flush=True)
    n, tick = 0, time.monotonic()
    while True:
        now = time.time_ns()
        msg = PoseStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 10 ** 9)
        msg.pose.position.x = float(n)
        if rec.write('/pose', msg, now):
            n += 1
            print('written', n, now, flush=True)
        tick += 0.01
        time.sleep(max(0.0, tick - time.monotonic()))
''')


def test_sigkill_loses_at_most_a_flush_period(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get('PYTHONPATH')])]))
    child = subprocess.Popen([sys.executable, '-c', CHILD, str(tmp_path)], env=env,
                             stdout=subprocess.PIPE, text=True)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(child.stdout), daemon=True)
    try:
        assert child.stdout.readline() == 'ready\n'
        reader.start()
        # Kill after 200 writes (2 s at 100 Hz), however long a loaded host takes for them.
        assert wait_for(lambda: sum(line.startswith('written') for line in list(lines)) >= 200,
                        timeout=60.0), lines[-3:]
        time.sleep(random.uniform(0.0, 1.0))    # at any phase of the 1 s flushes
    finally:
        child.kill()                    # SIGKILL: no close, no atexit
        child.wait(10)
    reader.join(5)
    # Whole lines only: a loaded host's run showed a last line cut short by the kill (its
    # stamp missing); the line before it claims less, which only makes the test stricter.
    claimed = [line.split() for line in lines
               if line.startswith('written') and line.endswith('\n')]
    count, last_stamp = int(claimed[-1][1]), int(claimed[-1][2])
    assert count > 150
    (bag_dir,) = tmp_path.iterdir()
    assert not (bag_dir / 'metadata.yaml').exists()
    recovered = read_tolerant(bag_dir / f'{bag_dir.name}_0.mcap')
    assert len(recovered) > 0
    got = [deserialize_message(data, PoseStamped).pose.position.x
           for _, _, _, _, data in recovered]
    assert got == list(range(len(recovered)))      # a prefix of what was written, none torn
    lost_s = (last_stamp - recovered[-1][2]) / 1e9
    assert lost_s <= 1.2, f'{lost_s:.3f} s of {count} messages lost'


def _state_topics(rec):
    for topic, msg_type in zip(('/pose', '/twist', '/accel'), STATE_TYPES):
        rec.add_topic(topic, msg_type)


def _ticks(count, first=0):
    """``count`` ticks from tick ``first`` at PERIOD: (stamps (m,), rows (m, 19))."""
    rows = np.random.default_rng(first).normal(size=(count, len(ROW_FIELDS)))
    return T0 + (first + np.arange(count)) * PERIOD, rows


def test_a_group_is_written_in_columns(tmp_path):
    rec = BagRecorder(tmp_path, clock=lambda: T0, serialize=serialize_message)
    _state_topics(rec)
    with pytest.raises(ValueError, match='add_topic'):
        rec.group(['/pose', '/undeclared'])
    accel = serialize_message(AccelStamped())
    assert rec.write('/accel', accel, T0)
    assert rec.drain(timeout=5.0)
    with pytest.raises(ValueError, match='already grouped or written'):
        rec.group(['/pose', '/accel'])
    with pytest.raises(ValueError, match='not from group'):
        rec.write_columns(rec._topics['/pose'].group, 1, None)
    group = rec.group(['/pose', '/twist'])
    assert group.topics == ('/pose', '/twist')
    with pytest.raises(ValueError, match='already grouped'):
        rec.group(['/twist'])
    with pytest.raises(ValueError, match='already grouped'):
        rec.group(['/accel', '/accel'])
    with pytest.raises(ValueError, match='no topics'):
        rec.group([])
    with pytest.raises(ValueError, match='write_columns'):
        rec.write('/pose', pose_stamped(T0), T0)
    state = StateCdr('world')
    runs = [_ticks(3), _ticks(40, 3)]
    for stamps, rows in runs:
        assert rec.write_columns(group, len(stamps), lambda s=stamps, r=rows: (
            s + 7, s, state.pack_columns(s, r)[:2]))
    assert wait_for(lambda: rec.stats()['queued'] == 0)
    assert rec.close() and rec.error is None and rec.written == 1 + 2 * 43
    with open(rec.files[0], 'rb') as stream:
        read = [(channel.topic, m.sequence, m.log_time, m.publish_time, m.data)
                for _, channel, m in make_reader(stream).iter_messages(log_time_order=False)]
    expected = [('/accel', 0, T0, T0, accel)]
    for stamps, rows in runs:   # one sequence number per instant, counting on across runs
        for stamp_ns, row in zip(stamps.tolist(), rows.tolist()):
            sequence = len(expected) // 2
            expected += [(topic, sequence, stamp_ns + 7, stamp_ns, data) for topic, data in
                         zip(group.topics, state.pack(stamp_ns, row))]
    assert read == expected
    counts = {t['topic_metadata']['name']: t['message_count'] for t in yaml.safe_load(
        (rec.path / 'metadata.yaml').read_text())['rosbag2_bagfile_information'][
            'topics_with_message_count']}
    assert counts == {'/pose': 43, '/twist': 43, '/accel': 1}


def test_a_group_is_dropped_whole(tmp_path):
    rec = BagRecorder(tmp_path, queue_size=5, clock=lambda: T0)
    rec.add_topic('/pose', 'geometry_msgs/msg/PoseStamped')
    rec.add_topic('/twist', 'geometry_msgs/msg/TwistStamped')
    group = rec.group(['/pose', '/twist'])
    assert not rec.write_columns(group, 3, None)        # 6 messages > queue_size 5
    assert rec.dropped == 6 and group.sequence == 3     # the gap will show it
    assert rec.close() and rec.written == 0


def test_a_bad_build_stops_recording_with_a_reason(tmp_path, caplog):
    rec = BagRecorder(tmp_path, clock=lambda: T0)
    _state_topics(rec)
    group = rec.group(['/pose', '/twist', '/accel'])
    stamps, rows = _ticks(4)
    columns = StateCdr('').pack_columns(stamps, rows)
    assert rec.write_columns(group, 5, lambda: (stamps, stamps, columns))    # 4, not 5
    rec.close()
    assert 'write_columns: build() gave 3 columns of shapes [(4,), (4,), (4,)]' in rec.error
    assert not rec.write_columns(group, 4, lambda: (stamps, stamps, columns))


@pytest.mark.parametrize('limit', [{'max_bytes': 30_000}, {'max_duration': 0.25}])
def test_columns_rotate_as_rosbag2_splits(tmp_path, limit):
    """Split before the instant that is due, also inside a run; every instant kept once."""
    rec = BagRecorder(tmp_path, clock=lambda: T0, **limit)
    _state_topics(rec)
    group = rec.group(['/pose', '/twist', '/accel'])
    state = StateCdr('world')
    count, run = 2000, 150                  # 100 Hz: 20 s, runs of 1.5 s
    for first in range(0, count, run):
        stamps, rows = _ticks(min(run, count - first), first)
        assert rec.write_columns(group, len(stamps), lambda s=stamps, r=rows: (
            s, s, state.pack_columns(s, r)))
        assert rec.drain(timeout=5.0)
    assert rec.close() and rec.error is None
    info = yaml.safe_load((rec.path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert len(rec.files) >= 4 and info['message_count'] == 3 * count
    starts = []
    for path, entry in zip(rec.files, info['files']):
        with open(path, 'rb') as stream:
            logs = [m.log_time for _, _, m in make_reader(stream).iter_messages()]
        assert len(logs) % 3 == 0 and logs[::3] == logs[1::3] == logs[2::3]   # whole instants
        assert entry['starting_time']['nanoseconds_since_epoch'] == logs[0]     # what it holds
        assert entry['duration']['nanoseconds'] == logs[-1] - logs[0]
        starts.append(logs[0])
        if 'max_duration' in limit:
            assert logs[-1] - logs[0] <= 0.25e9     # the next instant was due
            assert path == rec.files[-1] or logs[-1] + PERIOD - logs[0] > 0.25e9
        elif path != rec.files[-1]:
            assert 30_000 <= path.stat().st_size < 2 * 30_000
    assert starts == sorted(starts)
    with AnyReader([rec.path]) as reader:
        stamps = [reader.deserialize(raw, c.msgtype).header.stamp for c, _, raw in
                  reader.messages() if c.topic == '/pose']
    expected = T0 + np.arange(count) * PERIOD
    assert [s.sec * 10 ** 9 + s.nanosec for s in stamps] == expected.tolist()
