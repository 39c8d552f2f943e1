"""The node's waypoint inputs: their QoS and the check before reading one."""

from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from . import messages
from ..core.config import Config

#: The inputs' QoS: the reader keeps only the newest unread message (a sender uses it too).
NEWEST = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                    reliability=ReliabilityPolicy.RELIABLE)
#: Bytes of an input's frame ids beyond which it is refused unread (or the planner frame's, if
#: longer): frames are the planner's or empty, this leaves room to name a wrong one.
MAX_FRAME_ID_BYTES = 255


def refusal(config: Config, extent: messages.InputExtent, path: bool) -> str | None:
    """
    Say why an input is refused before it is read, or return None.

    Refused: more poses than max_waypoints, or more bytes than its poses take (a PoseArray; a
    Path if ``path``) with frame ids up to MAX_FRAME_ID_BYTES. Such an input is neither decoded
    nor recorded.
    """
    limit = config.max_waypoints
    if extent.poses is not None and extent.poses > limit:
        return f'waypoints: {extent.poses} waypoints exceed max_waypoints = {limit}'
    frame_bytes = max(MAX_FRAME_ID_BYTES, len(config.frame_id.encode('utf-8')))
    poses = limit if extent.poses is None else extent.poses
    largest = messages.largest_input(poses, frame_bytes, path)
    if extent.size <= largest:
        return None
    what = (f'max_waypoints = {limit} waypoints' if extent.poses is None
            else f'{poses} waypoints')
    return (f'waypoints: {extent.size} bytes are more than {what} take (at most {largest} '
            f'with frame ids of up to {frame_bytes} bytes)')
