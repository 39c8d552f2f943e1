"""The node's waypoint inputs: their topics, the check before reading one, coalesced inputs."""

from dataclasses import dataclass
from typing import Callable

from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Path
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from trajectory_msgs.msg import MultiDOFJointTrajectory

from . import messages
from ..core.config import Config
from ..core.replan import Waypoints

#: The inputs' QoS: the reader keeps only the newest unread message (a sender uses it too).
NEWEST = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                    reliability=ReliabilityPolicy.RELIABLE)
#: Bytes of an input's frame ids beyond which it is refused unread (or the planner frame's, if
#: longer): frames are the planner's or empty, this leaves room to name a wrong one.
MAX_FRAME_ID_BYTES = 255
#: Each input topic (relative), its message type and the reader of its CDR bytes.
INPUT_TOPICS = (('waypoints', PoseArray, messages.read_pose_array),
                ('waypoint_path', Path, messages.read_path),
                ('waypoint_trajectory', MultiDOFJointTrajectory, messages.read_trajectory))
#: The InputKind of each input message type.
KINDS = {PoseArray: messages.InputKind.POSE_ARRAY, Path: messages.InputKind.PATH,
         MultiDOFJointTrajectory: messages.InputKind.TRAJECTORY}


@dataclass(slots=True)
class InputTopic:
    """
    One input: its subscription and the reader of its CDR bytes (executor thread only).

    ``last_sequence``: the publication sequence number of the last message taken.
    """

    subscription: Subscription
    read: Callable[[bytes], Waypoints]
    last_sequence: int | None = None

    @property
    def kind(self) -> messages.InputKind:
        """Return the input's InputKind."""
        return KINDS[self.subscription.msg_type]

    def extent(self, data: bytes) -> messages.InputExtent:
        """Read the size and pose count of this input's CDR bytes (never raises)."""
        return messages.input_extent(data, self.kind)

    def coalesced(self, sequence: int | None) -> int:
        """
        Count the inputs the reader replaced by newer ones before this one was taken.

        The subscriptions keep only the newest unread message; a gap in the sender's publication
        sequence numbers is what they dropped. Exact for one sender per topic; the numbers of
        several senders on one topic interleave, and the count then overstates.
        """
        if sequence is None:
            return 0
        last, self.last_sequence = self.last_sequence, sequence
        return sequence - last - 1 if last is not None and sequence > last + 1 else 0


@dataclass(frozen=True, slots=True)
class Rejection:
    """The last rejected input: what the log and the diagnostics say, and when it came."""

    message: str
    received_ns: int


def refusal(config: Config, extent: messages.InputExtent,
            kind: bool | messages.InputKind) -> str | None:
    """
    Say why an input is refused before it is read, or return None.

    Refused: more poses than max_waypoints, more bytes than its poses take (``kind``: its
    InputKind; False a PoseArray, True a Path) with frame ids up to MAX_FRAME_ID_BYTES, a
    MultiDOFJointTrajectory of more than one joint. Such an input is neither decoded nor
    recorded.
    """
    if extent.joints is not None and extent.joints > 1:
        return (f'joint_names: {extent.joints} joints; waypoint_trajectory plans one (the '
                'planned frame)')
    limit = config.max_waypoints
    if extent.poses is not None and extent.poses > limit:
        return f'waypoints: {extent.poses} waypoints exceed max_waypoints = {limit}'
    frame_bytes = max(MAX_FRAME_ID_BYTES, len(config.frame_id.encode('utf-8')))
    poses = limit if extent.poses is None else extent.poses
    largest = messages.largest_input(poses, frame_bytes, kind)
    if extent.size <= largest:
        return None
    what = (f'max_waypoints = {limit} waypoints' if extent.poses is None
            else f'{poses} waypoints')
    return (f'waypoints: {extent.size} bytes are more than {what} take (at most {largest} '
            f'with frame ids of up to {frame_bytes} bytes)')
