"""The node's inputs: refused from their CDR length and pose count before they are read."""

import numpy as np
from orientation_planner.core import quaternion as quat
from orientation_planner.core.config import DEFAULTS, make_config
from orientation_planner.ros import messages
from orientation_planner.ros.inputs import MAX_FRAME_ID_BYTES, refusal
from rclpy.serialization import serialize_message

POSITIONS = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0], [0.5, 0.4, 0.2]])
ORIENTATIONS = quat.from_rotvec([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [0.1, 0.6, 1.0]])


def _pose_array(positions=POSITIONS, orientations=ORIENTATIONS, frame=''):
    return messages.pose_array_message(frame, positions, orientations)


def _same_poses(n):
    return _pose_array(np.zeros((n, 3)), np.tile(ORIENTATIONS[:1], (n, 1)))


def _path(pose_frame):
    return messages.path_message('', 0, messages.stamped_poses(
        pose_frame, np.arange(3), POSITIONS, ORIENTATIONS))


def test_inputs_over_the_limits_are_refused_from_their_length_and_count():
    config = make_config({**DEFAULTS, 'max_waypoints': 10})
    ten = serialize_message(_same_poses(10))
    assert refusal(config, messages.input_extent(ten), False) is None
    eleven = serialize_message(_same_poses(11))
    assert refusal(config, messages.input_extent(eleven), False) == (
        'waypoints: 11 waypoints exceed max_waypoints = 10')
    padded = ten + bytes(100_000)               # 10 poses in 100 kB: refused by length
    assert 'waypoints: 100' in refusal(config, messages.input_extent(padded), False)
    long_frame = serialize_message(_pose_array(frame='f' * 10_000))
    assert 'bytes are more than 3 waypoints take' in refusal(
        config, messages.input_extent(long_frame), False)
    named = serialize_message(_pose_array(frame='f' * MAX_FRAME_ID_BYTES))
    assert refusal(config, messages.input_extent(named), False) is None     # read: wrong frame
    path = serialize_message(_path(pose_frame='f' * MAX_FRAME_ID_BYTES))
    assert refusal(config, messages.input_extent(path), True) is None
    # Bytes without a readable count (not plain CDR): only their length is checked.
    xcdr2 = b'\x00\x07\x00\x00' + bytes(60)
    assert refusal(config, messages.input_extent(xcdr2), False) is None
    assert 'more than max_waypoints = 10 waypoints take' in refusal(
        config, messages.input_extent(xcdr2 + bytes(100_000)), True)
