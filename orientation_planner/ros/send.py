"""``orientation-planner send``: waypoint files published to running planner nodes."""

import os
import time

import numpy as np
import rclpy

from . import messages
from ..core.replan import NS
from ..core.waypoints import load_waypoint_file, WaypointRequest
from .delivery import check_topic_name, wait_for_acknowledgement, wait_for_subscribers
from .inputs import NEWEST

#: The joint name of a MultiDOFJointTrajectory sent (the planner takes any).
SENT_JOINT = 'orientation_planner'


class WaypointSender:
    """
    Publishes waypoint files to running planner nodes from an rclpy context of its own.

    One sender serves any number of sends (its publishers stay matched, so a second send to
    the same topic is delivered at once); close it, or use it as a context manager. Its waits
    release the interpreter lock, so the other threads of the process (a user's own executor
    and its subscriptions) keep running while it waits for a subscriber or an acknowledgement.
    """

    def __init__(self) -> None:
        """Initialise a context and a node of its own."""
        self._context = rclpy.Context()
        rclpy.init(args=[], context=self._context)
        try:
            self._node = rclpy.create_node('orientation_planner_send', context=self._context,
                                           start_parameter_services=False)
        except BaseException:
            rclpy.try_shutdown(context=self._context)
            raise
        self._publishers = {}

    def send(self, source: str | os.PathLike | WaypointRequest, topic: str = 'waypoint_path',
             timeout: float = 10.0) -> int:
        """
        Publish a waypoint file (a path, or a WaypointRequest) on ``topic``; return its count.

        On a topic ending in ``waypoint_path`` a Path whose stamps are the file's knot times from
        zero (relative: the node starts it on receipt); on one ending in ``waypoint_trajectory``
        a MultiDOFJointTrajectory of one joint (SENT_JOINT) stamped zero (the next tick), its
        time_from_start the knot times from zero, at rest at both ends; on any other
        (``waypoints``) a PoseArray
        stamped zero, which the node times by its own ``waypoint_times`` or
        ``segment_duration``. The node plans with its parameters: what of the file a message
        does not carry is in :func:`unsent`. A file without positions loads (zeros are sent).
        Waits up to ``timeout`` s for a subscriber and for the delivery to be acknowledged.
        Raises PlanningError for a bad file or topic name, TimeoutError.
        """
        check_topic_name(topic, 'topic')
        request = (source if isinstance(source, WaypointRequest)
                   else load_waypoint_file(source, require_positions=False))
        positions = (np.zeros((len(request.times), 3)) if request.positions is None
                     else request.positions)
        stamps = np.round((request.times - request.times[0]) * NS).astype(np.int64)
        if sends_path(topic):
            msg = messages.path_message(request.frame_id, 0, messages.stamped_poses(
                '', stamps, positions, request.orientations))
        elif sends_trajectory(topic):
            msg = messages.trajectory_message(request.frame_id, SENT_JOINT, stamps, positions,
                                              request.orientations)
        else:
            msg = messages.pose_array_message(request.frame_id, positions, request.orientations)
        key = (type(msg), topic)
        if key not in self._publishers:
            self._publishers[key] = self._node.create_publisher(type(msg), topic, NEWEST)
        publisher = self._publishers[key]
        deadline = time.monotonic() + timeout
        if not wait_for_subscribers([publisher], deadline):
            raise TimeoutError(f'no subscriber on {publisher.topic_name} within {timeout:g} s')
        publisher.publish(msg)
        if not wait_for_acknowledgement(publisher, max(deadline, time.monotonic() + 0.1)):
            raise TimeoutError(f'{publisher.topic_name}: delivery not acknowledged within '
                               f'{timeout:g} s')
        return len(request.times)

    def close(self) -> None:
        """Destroy the node and shut the context down (idempotent)."""
        if self._node is not None:
            self._node.destroy_node()
            self._node = None
        rclpy.try_shutdown(context=self._context)

    def __enter__(self) -> 'WaypointSender':
        """Return the sender itself."""
        return self

    def __exit__(self, *exc_info) -> None:
        """Close the sender."""
        self.close()


def sends_path(topic: str) -> bool:
    """Tell whether WaypointSender.send publishes a Path (knot times kept) on ``topic``."""
    return topic.rstrip('/').endswith('waypoint_path')


def sends_trajectory(topic: str) -> bool:
    """Tell whether WaypointSender.send publishes a MultiDOFJointTrajectory on ``topic``."""
    return topic.rstrip('/').endswith('waypoint_trajectory')


def unsent(request: WaypointRequest, topic: str) -> list[str]:
    """
    List what of a waypoint file a message on ``topic`` leaves out (the node has parameters).

    The file's planning options (orientation, position path, limits: as ``key=value``), its knot
    times on a PoseArray topic, and the positions of a file without them.
    """
    parts = [f'{key}={value}' for key, value in request.file_options]
    if not (sends_path(topic) or sends_trajectory(topic)):
        parts.append('the knot times t (a PoseArray is timed by the node\'s waypoint_times or '
                     'segment_duration; send on waypoint_path to keep them)')
    if request.positions is None:
        parts.append('positions (the file has none: 0, 0, 0 is sent)')
    return parts


def send_waypoint_file(source: str | os.PathLike | WaypointRequest,
                       topic: str = 'waypoint_path', timeout: float = 10.0) -> int:
    """Publish a waypoint file once from a sender of its own (see WaypointSender.send)."""
    with WaypointSender() as sender:
        return sender.send(source, topic, timeout)
