"""
What ``info`` and ``verify`` say about a log: its topics, counts and rates, its inputs, figures.

Counts and times come from the files' summaries
(:class:`~orientation_planner.bag.reader.LogFiles`); of the messages only the few needed are
read. The planner's diagnostics are ROS messages: the
caller passes ``decode`` (a LogMessage -> its message object, such as
``orientation_planner.ros.log_messages.decode``), so this module needs no rclpy.
:func:`step_ratios` checks sampled motion for jumps.
"""

from typing import Any, Callable, Optional

import numpy as np

from ..core import quaternion as quat
from .reader import LogFiles, LogMessage, stamped_values
from .records import (HELD, numbered, ParameterChange, PARAMETER_CHANGE_METADATA,
                      PARAMETERS_METADATA, PLAN_METADATA, SPEED_SCALING_METADATA, SpeedScaling,
                      Switch, SWITCH_METADATA)

__all__ = ['INPUT_TYPES', 'input_topics', 'LISTED_CHANGES', 'REJECTED_TOPIC', 'input_lines',
           'log_summary_lines', 'step_ratios']

Decode = Callable[[LogMessage], Any]
"""A LogMessage -> its ROS message object."""


#: The planner node's input message types (ros/messages.py InputKind): its inputs are found by
#: type, under whatever names they were remapped to.
INPUT_TYPES = ('geometry_msgs/msg/PoseArray', 'nav_msgs/msg/Path',
               'trajectory_msgs/msg/MultiDOFJointTrajectory')
#: The planner node's own outputs of input types (a Path and a MultiDOFJointTrajectory).
PLAN_TOPICS = ('planned_path', 'planned_trajectory')
#: The speed factor input's type: the node's one std_msgs/Float64 channel.
SPEED_SCALING_TYPE = 'std_msgs/msg/Float64'
#: The planner node's record of each rejected input (diagnostic_msgs/DiagnosticArray).
REJECTED_TOPIC = 'rejected_inputs'
#: Parameter changes listed by ``info`` (the rest are counted).
LISTED_CHANGES = 5


def _short(text, width=40):
    """One-line preview of a metadata value."""
    if '\n' in text or len(text) > width:
        return f'<{len(text)} characters, {text.count(chr(10)) + 1} lines>'
    return text


def _absolute(topic):
    return topic if topic.startswith('/') else '/' + topic


def log_summary_lines(log: LogFiles, decode: Decode) -> list[str]:
    """
    Describe a log for ``orientation-planner info``: topics, counts, rates, inputs, figures.

    Counts and times come from the files' summaries; of the messages it reads the last
    diagnostics (inputs accepted and refused, through ``decode``) and the twists (max |omega|).
    """
    lines = [f'log           {", ".join(str(f.path) for f in log.files)}']
    for file, why in log.truncated_files:
        lines.append(f'TRUNCATED     {file}: {why} (read up to the cut)')
    total = sum(log.counts.values())
    if not total:
        return lines + ['messages      0']
    first, last = log.time_range
    lines += [f'duration      {(last - first) * 1e-9:.3f} s', f'messages      {total}', '',
              f'{"topic":<28} {"type":<44} {"count":>7} {"rate Hz":>9}']
    for topic, type_name in sorted(log.topics.items()):
        count, span = log.counts[topic], log.time_span(topic)
        seconds = 0.0 if span is None else (span[1] - span[0]) * 1e-9
        rate = f'{(count - 1) / seconds:9.2f}' if count > 1 and seconds > 0 else ' ' * 9
        lines.append(f'{topic:<28} {type_name:<44} {count:>7} {rate}')
    lines += ['', *input_lines(log, decode), *_omega_lines(log), *_change_lines(log, first)]
    for name, data in sorted(log.metadata.items()):
        if name != 'rosbag2' and numbered(name, SWITCH_METADATA) is None and numbered(
                name, PARAMETER_CHANGE_METADATA) is None:
            pairs = ', '.join(f'{k}={_short(v)}' for k, v in data.items())
            lines.append(f'metadata      {name}: {pairs}')
    return lines


def input_topics(log: LogFiles) -> list[str]:
    """
    Return the log's input topics: its channels of INPUT_TYPES but the node's PLAN_TOPICS.

    By type, so a remapped input is found; the outputs planned_path and planned_trajectory are
    told apart by name (remapped too, they would count as inputs).
    """
    outputs = set(log.matching(PLAN_TOPICS))
    return [topic for topic in log.of_types(INPUT_TYPES) if topic not in outputs]


def input_lines(log: LogFiles, decode: Decode) -> list[str]:
    """
    Count the inputs received, accepted and refused (last diagnostics), and the switches.

    An input refused unread is in the log only as its record on ``rejected_inputs``: inputs
    received = inputs recorded + those records. ``decode`` reads the diagnostics messages.
    """
    inputs = input_topics(log)
    unread = _unread_count(log, decode)
    received = sum(log.counts[topic] for topic in inputs) + unread
    if not inputs and PARAMETERS_METADATA not in log.metadata:
        return []           # not a planner's log
    if PLAN_METADATA in log.metadata:
        return [f'inputs        {received} received (an offline plan, planned once)']
    switches = [switch for switch in (Switch.read(name, data) for name, data in
                                      log.metadata.items()
                                      if numbered(name, SWITCH_METADATA) is not None)
                if switch.topic != HELD]        # a pose held after a deactivate: no input
    fresh = sum(switch.continues is None for switch in switches)
    took_over = (f'{len(switches)} took over ({fresh} with nothing to continue, '
                 f'{len(switches) - fresh} replans)')
    counts = _diagnostics_counts(log, decode)
    if counts is None:
        return [f'inputs        {received} received (no planner diagnostics in the log: accepted '
                f'and refused unknown); {took_over}']
    accepted, refused = counts
    later = received - accepted - refused
    return [f'inputs        {received} received: {accepted} accepted, {refused} refused'
            + (f' ({unread} unread: in the log as their record on {REJECTED_TOPIC} only)'
               if unread else '')
            + (f', {later} after the last diagnostics' if later > 0 else '')
            + f'; {took_over}', *_speed_scaling_lines(log)]


def _speed_scaling_lines(log):
    """Count the speed factors received on the topic and accepted (their records), if any."""
    topics = log.of_types([SPEED_SCALING_TYPE])
    received = sum(log.counts[topic] for topic in topics)
    accepted = sum(SpeedScaling.read(name, data).source in topics
                   for name, data in log.metadata.items()
                   if (numbered(name, SPEED_SCALING_METADATA) or 0) > 0)    # 0: at start
    if not received:
        return []
    return [f'speed factors {received} received: {accepted} accepted, {received - accepted} '
            'refused']


def _unread_count(log, decode):
    """Count the records on rejected_inputs of inputs the node refused without reading them."""
    return sum(any(kv.key == 'unread' and kv.value == 'true' for status in decode(m).status
                   for kv in status.values)
               for batch in log.batches([REJECTED_TOPIC]) for m in batch.messages())


def _diagnostics_counts(log, decode):
    """(inputs_accepted, inputs_rejected) of the planner's last diagnostics, or None."""
    message = log.last_message('/diagnostics') if '/diagnostics' in log.topics else None
    if message is None:
        return None
    for status in decode(message).status:
        values = {kv.key: kv.value for kv in status.values}
        if 'inputs_accepted' in values and 'inputs_rejected' in values:
            return int(values['inputs_accepted']), int(values['inputs_rejected'])
    return None


def _omega_lines(log):
    """Find max |omega| over every TwistStamped message (the twist channels' chunks only)."""
    twists = [topic for topic, type_name in sorted(log.topics.items())
              if type_name == 'geometry_msgs/msg/TwistStamped' and log.counts[topic]]
    if not twists:
        return []
    peak = max((float(np.linalg.norm(stamped_values(batch, 6)[:, 3:], axis=1).max())
                for batch in log.batches(map(_absolute, twists)) if len(batch)), default=0.0)
    return [f'max |omega|   {peak:.6g} rad/s ({", ".join(twists)})']


def _change_lines(log, first):
    """List the node's run-time parameter changes: when (s into the log) and to what."""
    changes = sorted((ParameterChange.read(name, data) for name, data in log.metadata.items()
                      if numbered(name, PARAMETER_CHANGE_METADATA) is not None),
                     key=lambda change: change.number)
    if not changes:
        return []
    listed = '; '.join(f'{(c.time_ns - first) * 1e-9:.3f} s {c.describe()}'
                       for c in changes[:LISTED_CHANGES])
    more = len(changes) - LISTED_CHANGES
    return [f'parameters    {len(changes)} run-time change{"s" * (len(changes) > 1)}: {listed}'
            + (f'; {more} more' if more > 0 else '')]


def step_ratios(t: np.ndarray, p: np.ndarray, q: np.ndarray, v: np.ndarray, omega: np.ndarray,
                a: Optional[np.ndarray] = None,
                alpha: Optional[np.ndarray] = None) -> dict[str, float]:
    """
    Largest step between consecutive samples over what one sample of motion explains.

    t (n,) s; p, v, omega, a, alpha (n, 3); q (n, 4) wxyz. A ratio is the largest
    |x_k+1 - x_k| / (1.5 max(|x'_k|, |x'_k+1|) (t_k+1 - t_k) + 1e-6) (the orientation step as the
    angle turned): 1.0 is one sample of motion at the faster end's rate, with 50 % slack, so a
    log whose replans do not jump stays at or below 1. Returns a dict: position, orientation,
    and velocity and omega when a and alpha are given.
    """
    dt = np.diff(t)

    def ratio(step, rate):
        speed = np.linalg.norm(rate, axis=1)
        return float(np.max(step / (1.5 * np.maximum(speed[1:], speed[:-1]) * dt + 1e-6)))

    def steps(x):
        return np.linalg.norm(np.diff(x, axis=0), axis=1)
    relative = quat.multiply(quat.conjugate(q[:-1]), q[1:])
    turn = 2.0 * np.arctan2(np.linalg.norm(relative[:, 1:], axis=1), np.abs(relative[:, 0]))
    ratios = {'position': ratio(steps(p), v), 'orientation': ratio(turn, omega)}
    if a is not None and alpha is not None:
        ratios.update(velocity=ratio(steps(v), a), omega=ratio(steps(omega), alpha))
    return ratios
