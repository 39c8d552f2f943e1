"""``orientation-planner replay``: republish a recorded log with its original timing."""

import math
import os
import sys
import time
from typing import TextIO, TYPE_CHECKING

import yaml

from ..core.replan import NS
from ..errors import PlanningError
from ..bag.reader import Log, LogMessage, read_log, topic_matches
from .log_messages import message_class

if TYPE_CHECKING:
    import rclpy

PROGRESS_PERIOD = 1.0        # s between progress lines
SPIN_AHEAD = 0.002           # s before a message is due, stop sleeping and spin-wait
VOLATILE_DEPTH = 1000        # history depth of replayed volatile topics
SETTLE = 0.3                 # s after matching: the subscriber's side of the match completes
ACK_TIMEOUT = 2.0            # s to wait for reliable subscribers to acknowledge the end


def parse_remaps(remaps: list[str] | None) -> dict[str, str]:
    """['from:=to', ...] -> {from: to}; PlanningError for a malformed rule or a bad name."""
    from .delivery import check_topic_name
    table = {}
    for rule in remaps or ():
        source, sep, target = rule.partition(':=')
        if not sep or not source or not target:
            raise PlanningError(f'--remap {rule!r}: expected FROM:=TO')
        check_topic_name(source, f'--remap {rule!r}: FROM')
        table[source] = check_topic_name(target, f'--remap {rule!r}: TO')
    return table


def _resolve(log, names, what):
    """Find the log topics each of ``names`` is (logs.topic_matches) -> {name: [topics]}."""
    found = {name: [t for t in log.topics if topic_matches(t, name)] for name in names}
    unknown = sorted(name for name, topics in found.items() if not topics)
    if unknown:
        raise PlanningError(f'{what}: not in the log: {", ".join(unknown)}; the log has '
                            f'{", ".join(sorted(log.topics))}')
    return found


def remap_topics(log: Log, table: dict[str, str]) -> dict[str, str]:
    """Log topic -> new name for the rules of parse_remaps (relative sources as --topics)."""
    remap = {}
    for source, topics in _resolve(log, table, '--remap').items():
        if len(topics) > 1:
            raise PlanningError(f'--remap {source}: is {", ".join(sorted(topics))} in this log; '
                                'give the one meant by its full name')
        remap[topics[0]] = table[source]
    return remap


def _qos(metadata):
    """Rebuild the first recorded publisher's QoS of a topic (reliability, durability, depth)."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    profile = QoSProfile(depth=10)
    try:
        offered = yaml.safe_load(metadata.get('offered_qos_profiles', '')) or []
        first = offered[0]
        profile.depth = max(1, int(first.get('depth', 10)))
        if first.get('durability') == 'transient_local':
            profile.durability = DurabilityPolicy.TRANSIENT_LOCAL
        else:   # a deeper writer history: a busy subscriber still gets every message
            profile.depth = max(profile.depth, VOLATILE_DEPTH)
        if first.get('reliability') == 'best_effort':
            profile.reliability = ReliabilityPolicy.BEST_EFFORT
    except (yaml.YAMLError, IndexError, KeyError, TypeError, ValueError, AttributeError):
        pass
    return profile


def select(log: Log, topics: list[str] | None = None, start: float = 0.0,
           end: float | None = None) -> list[LogMessage]:
    """
    Pick the messages to replay by log time: ``topics`` (None: all) in [start, end] s.

    A relative name in ``topics`` is its topic in any namespace (logs.topic_matches).
    """
    messages = sorted(log.messages, key=lambda m: m.log_time)
    if not messages:
        return []
    origin = messages[0].log_time
    wanted = None
    if topics:
        wanted = {t for found in _resolve(log, topics, '--topics').values() for t in found}
    # Integer ns: a float of ns since the epoch is rounded to 256 ns and can skip a message.
    low = origin + round(start * NS)
    high = None if end is None else origin + round(end * NS)
    return [m for m in messages if (wanted is None or m.topic in wanted)
            and m.log_time >= low and (high is None or m.log_time <= high)]


def replay(path: str | os.PathLike, rate: float = 1.0, loop: bool = False,
           topics: list[str] | None = None, remaps: list[str] | None = None, start: float = 0.0,
           end: float | None = None, delay: float = 1.0, progress: TextIO = sys.stderr,
           context: 'rclpy.Context | None' = None) -> int:
    """
    Publish the messages of the log at ``path`` as they were recorded, ``rate`` times as fast.

    Returns the number of messages published. Types that are not installed here are skipped
    with a warning. Before the first message it waits until every topic has a subscriber, or
    ``delay`` s at most (DDS discovery takes a moment; messages sent before it are lost).
    ``context``: an initialised rclpy context (tests), else its own.
    """
    import rclpy

    from .delivery import wait_for_acknowledgement, wait_for_subscribers
    from .delivery import check_topic_name
    if not 0 < rate < math.inf:
        raise PlanningError(f'--rate: must be a positive number, got {rate!r}')
    table = parse_remaps(remaps)             # every name checked before a node exists
    for name in topics or ():
        check_topic_name(name, '--topics')
    log = read_log(path)
    chosen = select(log, topics, start, end)
    if not chosen:
        raise PlanningError(f'{path}: nothing to replay in the chosen topics and times')
    remap = remap_topics(log, table)
    if log.truncated:
        print(f'warning: {path} is truncated; replaying what was read', file=progress)
    own_context = context is None
    if own_context:
        context = rclpy.Context()
        rclpy.init(args=[], context=context)
    node = rclpy.create_node('orientation_planner_replay', context=context)
    try:
        publishers = {}
        for topic in sorted({m.topic for m in chosen}):
            try:
                cls = message_class(log.topics[topic])
            except PlanningError as error:
                print(f'warning: skipping {topic}: {error}', file=progress)
                continue
            publishers[topic] = node.create_publisher(
                cls, remap.get(topic, topic), _qos(log.channel_metadata.get(topic, {})))
        chosen = [m for m in chosen if m.topic in publishers]
        wait_for_subscribers(list(publishers.values()), time.monotonic() + max(delay, 0.0))
        time.sleep(SETTLE)
        sent = _play(chosen, publishers, rate, loop, progress)
        deadline = time.monotonic() + ACK_TIMEOUT
        for publisher in publishers.values():     # deliver the last messages before leaving
            wait_for_acknowledgement(publisher, deadline)
        return sent
    finally:
        node.destroy_node()
        if own_context:
            rclpy.try_shutdown(context=context)


def _play(chosen, publishers, rate, loop, progress):
    origin = chosen[0].log_time
    span = (chosen[-1].log_time - origin) / NS
    sent = 0
    while True:
        wall_start = time.monotonic()
        next_report = wall_start + PROGRESS_PERIOD
        for message in chosen:
            due = wall_start + (message.log_time - origin) / NS / rate
            while True:
                wait = due - time.monotonic()
                if wait <= 0:
                    break
                time.sleep(wait - SPIN_AHEAD if wait > SPIN_AHEAD else 0)
            publishers[message.topic].publish(message.data)
            sent += 1
            now = time.monotonic()
            if now >= next_report:
                print(f'replaying {(now - wall_start) * rate:7.2f} / {span:.2f} s of the log, '
                      f'{sent} messages', file=progress, flush=True)
                next_report = now + PROGRESS_PERIOD
        if not loop:
            print(f'replayed {sent} messages ({span:.2f} s of the log at {rate:g}x)',
                  file=progress)
            return sent
