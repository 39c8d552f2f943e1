"""ROS message conversions: CDR reading, x, y, z, w order, sample rows, markers, diagnostics."""

import struct

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import AccelStamped, PoseArray, PoseStamped, TwistStamped
from nav_msgs.msg import Path
import numpy as np
from orientation_planner.ros import messages
from orientation_planner.core import quaternion as quat
from orientation_planner.errors import PlanningError
from orientation_planner.bag.rosbag2 import msg_type_of
from orientation_planner.core.trajectory import TrajectorySample
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from scipy.spatial.transform import Rotation
from visualization_msgs.msg import Marker

RNG = np.random.default_rng(7)
NS = messages.NS


def _random_poses(n):
    return RNG.normal(size=(n, 3)), RNG.normal(size=(n, 4))


@pytest.mark.parametrize('frame', ['', 'w', 'map', 'odom', 'base_link_0'])
@pytest.mark.parametrize('n', [0, 1, 2, 100])
def test_pose_array_cdr_reads_as_rclpy_writes(frame, n):
    positions, quats = _random_poses(n)
    msg = messages.pose_array_message(frame, positions, quats, stamp_ns=1_700_000_000_123_456_789)
    for data in (serialize_message(msg), msg):
        read = messages.read_pose_array(data)
        assert read.frame_id == frame and read.stamp_ns == 1_700_000_000_123_456_789
        assert len(read) == n and read.pose_stamps_ns is None
        np.testing.assert_array_equal(read.positions, positions)
        np.testing.assert_array_equal(read.orientations, quats)


@pytest.mark.parametrize('n', [0, 1, 5])
def test_path_cdr_reads_stamps_and_frames_of_every_pose(n):
    positions, quats = _random_poses(n)
    stamps = 10 ** 9 * np.arange(n) + 7
    poses = messages.stamped_poses('', stamps, positions, quats)
    for k, pose in enumerate(poses):
        pose.header.frame_id = 'x' * k                   # every padding case of the string
    msg = messages.path_message('world', 42, poses)
    for data in (serialize_message(msg), msg):
        read = messages.read_path(data)
        assert read.frame_id == 'world' and read.stamp_ns == 42
        assert read.pose_frames == tuple('x' * k for k in range(n))
        np.testing.assert_array_equal(read.pose_stamps_ns, stamps)
        np.testing.assert_array_equal(read.positions, positions)
        np.testing.assert_array_equal(read.orientations, quats)


def test_big_endian_cdr_is_read_too():
    pose = [1.0, 2.0, 3.0, 0.1, 0.2, 0.3, 0.9]               # x y z qx qy qz qw
    payload = struct.pack('>iI', 5, 6) + struct.pack('>I', 2) + b'w\0' + b'\0\0'
    payload += struct.pack('>I', 1) + b'\0' * 4 + struct.pack('>7d', *pose)   # align 8
    read = messages.read_pose_array(b'\x00\x00\x00\x00' + payload)
    assert read.stamp_ns == 5 * 10 ** 9 + 6 and read.frame_id == 'w'
    np.testing.assert_array_equal(read.positions, [[1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(read.orientations, [[0.9, 0.1, 0.2, 0.3]])


def test_truncated_cdr_is_a_planning_error():
    data = serialize_message(messages.pose_array_message('w', *_random_poses(3)))
    with pytest.raises(PlanningError, match='truncated'):
        messages.read_pose_array(data[:-8])


@pytest.mark.parametrize('frame', ['', 'w', 'world', 'x' * 255])
@pytest.mark.parametrize('n', [0, 1, 2, 3, 100])
def test_input_extent_counts_the_poses_and_largest_input_bounds_the_bytes(frame, n):
    positions, quats = _random_poses(n)
    pose_array = serialize_message(messages.pose_array_message(frame, positions, quats))
    poses = messages.stamped_poses(frame, np.arange(n), positions, quats)
    path = serialize_message(messages.path_message(frame, 0, poses))
    for data, is_path in ((pose_array, False), (path, True)):
        assert messages.input_extent(data) == messages.InputExtent(len(data), n)
        largest = messages.largest_input(n, len(frame), is_path)
        # an upper bound, within the padding it allows for (a PoseArray's once, a Path's per pose)
        assert len(data) <= largest <= len(data) + 16 * (1 + n * is_path), (len(data), largest)


def test_input_extent_reads_the_count_alone():
    # The count says 10^9 poses in 20 bytes: read without touching what would follow.
    data = messages.CDR_LE + struct.pack('<iII', 0, 0, 1) + b'\0' + bytes(3) + struct.pack(
        '<I', 10 ** 9)
    assert messages.input_extent(data) == messages.InputExtent(len(data), 10 ** 9)


@pytest.mark.parametrize('data', [b'', b'\x00\x01', b'\x00\x07\x00\x00' + bytes(60),
                                  messages.CDR_LE + struct.pack('<iII', 0, 0, 50) + b'w'])
def test_input_extent_of_bytes_without_a_readable_count_is_their_size(data):
    assert messages.input_extent(data) == messages.InputExtent(len(data), None)


def test_other_encapsulations_fall_back_to_rclpy(monkeypatch):
    msg = messages.pose_array_message('w', *_random_poses(2))
    calls = []
    monkeypatch.setattr(messages, 'deserialize_message',
                        lambda data, kind: calls.append((data, kind)) or msg)
    xcdr2 = b'\x00\x07\x00\x00' + serialize_message(msg)[4:]
    read = messages.read_pose_array(xcdr2)
    assert calls == [(xcdr2, PoseArray)] and read.frame_id == 'w' and len(read) == 2


def _sample(n):
    p, v, a, omega, alpha = (RNG.normal(size=(n, 3)) for _ in range(5))
    return TrajectorySample(np.arange(n) * 0.01, p, v, a, quat.normalize(RNG.normal(size=(n, 4))),
                            omega, alpha)


def test_sample_rows_are_in_the_layout_of_the_pose_kernel():
    """ROW_FIELDS' columns are kernels.P .. ALPHA: a plan is sampled straight into rows."""
    from orientation_planner.core import kernels
    assert (messages.POSITION, messages.ORIENTATION, messages.VELOCITY, messages.OMEGA) == (
        kernels.P, kernels.Q, kernels.V, kernels.OMEGA)
    sample = _sample(5)
    rows = sample.rows()
    for name, columns in (('p', kernels.P), ('q', kernels.Q), ('v', kernels.V),
                          ('omega', kernels.OMEGA), ('a', kernels.A), ('alpha', kernels.ALPHA)):
        assert np.array_equal(rows[:, columns], getattr(sample, name))


@pytest.mark.parametrize('frame_id', ['', 'w', 'world', 'map_frame', 'odom/base_link_long'])
def test_state_cdr_equals_rclpy_serialisation_of_the_messages(frame_id):
    sample = _sample(3)
    rows = messages.sample_rows(sample)
    assert len(rows[0]) == len(messages.ROW_FIELDS)
    stamp = 12 * 10 ** 9 + 5
    packed = messages.StateCdr(frame_id).pack(stamp, rows[1])
    pose, twist, accel = PoseStamped(), TwistStamped(), AccelStamped()
    for msg in (pose, twist, accel):
        msg.header.frame_id = frame_id
        msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 5
    p, o = pose.pose.position, pose.pose.orientation
    p.x, p.y, p.z = sample.p[1]
    o.w, o.x, o.y, o.z = sample.q[1]
    for vector, values in ((twist.twist.linear, sample.v), (twist.twist.angular, sample.omega),
                           (accel.accel.linear, sample.a), (accel.accel.angular, sample.alpha)):
        vector.x, vector.y, vector.z = values[1]
    # rclpy leaves the padding after frame_id uninitialised: compare everything else.
    text_end = 4 + 12 + len(frame_id) + 1
    values = 4 + -(-(text_end - 4) // 8) * 8
    for data, msg in zip(packed, (pose, twist, accel)):
        reference = serialize_message(msg)
        assert len(data) == len(reference)
        assert data[:text_end] == reference[:text_end] and data[values:] == reference[values:]
        assert data[text_end:values] == bytes(values - text_end)
        assert deserialize_message(data, type(msg)) == msg


@pytest.mark.parametrize('body_frame', ['tool0', 'a_much_longer_tool_frame_name'])
def test_state_cdr_in_body_axes_is_r_transpose_of_the_fixed_vectors(body_frame):
    """twist_frame body: each vector R(q)^T times the fixed one (scipy), stamped body_frame."""
    sample = _sample(50)
    rows = messages.sample_rows(sample)
    state = messages.StateCdr('world', body_frame)
    stamps = 10 ** 9 + np.arange(50, dtype=np.int64) * 10 ** 7
    inverse = Rotation.from_quat(sample.q[:, [1, 2, 3, 0]]).inv()
    columns = state.pack_columns(stamps, rows.array)
    for k in range(50):
        pose, twist, accel = (deserialize_message(data, kind) for data, kind in zip(
            state.pack(int(stamps[k]), rows[k]), (PoseStamped, TwistStamped, AccelStamped)))
        assert pose.header.frame_id == 'world'
        assert twist.header.frame_id == accel.header.frame_id == body_frame
        assert messages.to_ns(twist.header.stamp) == stamps[k]
        for vector, fixed in ((twist.twist.linear, sample.v), (twist.twist.angular, sample.omega),
                              (accel.accel.linear, sample.a),
                              (accel.accel.angular, sample.alpha)):
            np.testing.assert_allclose([vector.x, vector.y, vector.z],
                                       inverse[k].apply(fixed[k]), rtol=0, atol=1e-12)
        # The pose is as in the fixed frame; a run packs every tick to the same bytes.
        assert state.pack(int(stamps[k]), rows[k])[0] == messages.StateCdr('world').pack(
            int(stamps[k]), rows[k])[0]
        assert [bytes(column[k]) for column in columns] == list(
            state.pack(int(stamps[k]), rows[k]))
    assert messages.STATE_TYPES == tuple(msg_type_of(m) for m in (pose, twist, accel))


def test_sample_rows_give_the_start_state():
    sample = _sample(2)
    rows = messages.sample_rows(sample)
    state = messages.row_state(rows[1])
    for name, expected in (('position', sample.p), ('velocity', sample.v),
                           ('orientation', sample.q), ('omega', sample.omega)):
        np.testing.assert_array_equal(getattr(state, name), expected[1])


@pytest.mark.parametrize('frame_id', ['', 'w', 'map', 'world', 'odom/base_link_long'])
@pytest.mark.parametrize('n', [0, 1, 3])
def test_path_cdr_deserialises_to_the_message_rclpy_would_send(frame_id, n):
    positions, quats = _random_poses(n)
    stamps = 1_700_000_000 * NS + np.arange(n) * 250_000_003
    data = messages.path_cdr(frame_id, 42 * NS + 7, stamps, positions, quats)
    expected = messages.path_message(frame_id, 42 * NS + 7, messages.stamped_poses(
        frame_id, stamps, positions, quats))
    assert deserialize_message(data, Path) == expected
    assert len(data) == len(serialize_message(expected))


def test_path_message_round_trip():
    positions, quats = _random_poses(4)
    stamps = np.array([0, 1, 2, 3]) * 500_000_000
    path = messages.path_message('world', 99, messages.stamped_poses('world', stamps, positions,
                                                                     quats))
    assert isinstance(path, Path) and path.header.stamp.nanosec == 99
    assert path.poses[1].pose.orientation.w == quats[1, 0]
    assert path.poses[1].pose.orientation.x == quats[1, 1]
    np.testing.assert_array_equal(messages.read_path(path).pose_stamps_ns, stamps)


def test_frame_markers_draw_three_axes_per_frame():
    positions = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    quats = np.array([quat.IDENTITY, quat.from_rotvec([0.0, 0.0, np.pi / 2])])
    array = messages.frame_markers('world', 7, positions, quats, 0.5, knots=positions)
    axes = array.markers[:3]
    assert [m.type for m in axes] == [Marker.LINE_LIST] * 3
    names = [('frames', 0), ('frames', 1), ('frames', 2), ('waypoints', 0)]
    assert [(m.ns, m.id) for m in array.markers] == names
    assert [m.color.r for m in axes] == [1.0, 0.0, 0.0]
    x_axis = [(pt.x, pt.y, pt.z) for pt in axes[0].points]
    np.testing.assert_allclose(x_axis, [[0, 0, 0], [0.5, 0, 0], [1, 2, 3], [1, 2.5, 3]],
                               atol=1e-12)              # turned 90 deg about z: x points along y
    assert array.markers[3].type == Marker.SPHERE_LIST and len(array.markers[3].points) == 2
    assert all(m.header.frame_id == 'world' and m.header.stamp.nanosec == 7
               for m in array.markers)


def test_diagnostic_array():
    msg = messages.diagnostic_array(3 * 10 ** 9, 'n: planner', '/n', 'error', 'bad',
                                    {'state': 'moving', 'max_omega': 1.5, 'count': 3})
    status, = msg.status
    assert status.level == DiagnosticStatus.ERROR and status.message == 'bad'
    assert status.name == 'n: planner' and status.hardware_id == '/n'
    assert {kv.key: kv.value for kv in status.values} == {'state': 'moving', 'max_omega': '1.5',
                                                          'count': '3'}
    assert msg.header.stamp.sec == 3


@pytest.mark.parametrize('ns', [0, 1, 999_999_999, 1_797_183_652_655_451_925])
def test_time_conversions(ns):
    stamp = messages.to_stamp(ns)
    assert messages.to_ns(stamp) == ns
    assert messages.to_seconds(stamp) == pytest.approx(ns / 1e9)
    assert int(messages.seconds_text(ns).replace('.', '')) == ns
    assert messages.seconds_text(-1_500_000_000) == '-1.500000000'
    assert messages.seconds_ns(messages.seconds_text(ns)) == ns
    assert messages.seconds_ns('-1.500000000') == -1_500_000_000


def test_pose_stamped_cdr():
    pose, = messages.stamped_poses('map', [3 * 10 ** 9 + 1], [[1.0, 2.0, 3.0]],
                                   [[0.5, 0.5, 0.5, 0.5]])
    stamp, position, orientation = messages.read_pose_stamped(serialize_message(pose))
    assert stamp == 3 * 10 ** 9 + 1
    np.testing.assert_array_equal(position, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(orientation, [0.5, 0.5, 0.5, 0.5])
