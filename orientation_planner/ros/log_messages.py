"""
Logged messages as ROS message objects: the rclpy side of reading a log.

The readers in :mod:`orientation_planner.bag` keep messages as CDR bytes; here they are
deserialised (:func:`decode`, by the message classes installed here: :func:`message_class`),
and a log's sampled motion is collected into a TrajectorySample (:func:`logged_sample`).
"""

import importlib
from typing import Any

import numpy as np
from rclpy.serialization import deserialize_message

from .messages import pose_arrays, vector_arrays
from ..bag.reader import Log, LogMessage
from ..bag.records import PARAMETERS_METADATA, read_parameters
from ..core import quaternion as quat
from ..core.trajectory import TrajectorySample
from ..errors import PlanningError

__all__ = ['decode', 'logged_sample', 'message_class']


def message_class(type_name: str) -> type:
    """Return the Python class of a ROS message type 'pkg/msg/Type' (PlanningError if absent)."""
    package, _, name = type_name.partition('/msg/')
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError):
        raise PlanningError(f'message type {type_name!r} is not installed here') from None


def decode(message: LogMessage) -> Any:
    """Deserialise a LogMessage into its ROS message object."""
    return deserialize_message(message.data, message_class(message.type))


def logged_sample(log: Log) -> TrajectorySample:
    """
    Collect the log's ``pose``, ``twist`` and ``accel`` samples into a TrajectorySample.

    Matched by header stamp (samples missing on one topic are left out); t is seconds from the
    first pose. The vectors are in the fixed frame, as a TrajectorySample's are: a node's log
    with ``twist_frame: body`` has them in body axes, and they are turned back by R(q).
    PlanningError if the log has no poses.
    """
    decoded = {}
    for topic in ('pose', 'twist', 'accel'):
        decoded[topic] = {m.publish_time: decode(m) for m in log.on(topic)}
    stamps = sorted(set(decoded['pose']).intersection(decoded['twist'], decoded['accel']))
    if not stamps:
        raise PlanningError('the log has no pose, twist and accel samples with common stamps')
    p, q = pose_arrays([decoded['pose'][s].pose for s in stamps])
    twists = [decoded['twist'][s].twist for s in stamps]
    accels = [decoded['accel'][s].accel for s in stamps]
    t = (np.array(stamps, dtype=np.int64) - stamps[0]) * 1e-9
    v, a, omega, alpha = (vector_arrays(getattr(x, part) for x in items) for items, part in (
        (twists, 'linear'), (accels, 'linear'), (twists, 'angular'), (accels, 'angular')))
    record = log.metadata.get(PARAMETERS_METADATA)
    if record is not None and read_parameters(record).get('twist_frame') == 'body':
        v, a, omega, alpha = (quat.rotate(q, x) for x in (v, a, omega, alpha))
    return TrajectorySample(t, p, v, a, q, omega, alpha)
