"""
Delivery to other processes: topic names checked, waits for subscribers and acknowledgements.

rclpy's ``Publisher.wait_for_all_acked`` blocks in C while it holds the interpreter lock, so
every other Python thread of the process (a user's executor among them) stops for as long as
the acknowledgements take: up to a DDS heartbeat period when the reader matched late. These
helpers poll instead and sleep between polls, so the rest of the process keeps running.
"""

import time

from rclpy.duration import Duration
from rclpy.exceptions import InvalidTopicNameException
from rclpy.publisher import Publisher
from rclpy.validate_full_topic_name import validate_full_topic_name
from rclpy.validate_topic_name import validate_topic_name

from ..errors import PlanningError

POLL = 0.005                 # s between polls of matching and acknowledgement
_NOW = Duration(nanoseconds=0)


def wait_for_subscribers(publishers: list[Publisher], deadline: float) -> bool:
    """Wait until every publisher has a subscriber or ``time.monotonic()`` passes ``deadline``."""
    while not all(p.get_subscription_count() for p in publishers):
        if time.monotonic() > deadline:
            return False
        time.sleep(POLL)
    return True


def wait_for_acknowledgement(publisher: Publisher, deadline: float) -> bool:
    """Wait until the reliable subscribers acknowledged everything sent, or ``deadline``."""
    while not publisher.wait_for_all_acked(_NOW):
        if time.monotonic() > deadline:
            return False
        time.sleep(POLL)
    return True


def check_topic_name(name: str, what: str) -> str:
    """
    Return ``name`` if rclpy accepts it as a topic name, else raise PlanningError (one line).

    A relative name is also checked as the node expands it in the root namespace (names with
    ``~`` or ``{}`` substitutions only as given). ``what`` names the argument (``--topic``).
    """
    checks = [(name, 0, validate_topic_name)]
    if '~' not in name and '{' not in name:
        full = name if name.startswith('/') else '/' + name
        checks.append((full, len(full) - len(name), validate_full_topic_name))
    for candidate, shift, validate in checks:
        try:
            validate(candidate)
        except InvalidTopicNameException as error:
            # rclpy's message: 'Invalid topic name: <why>:', the name, a caret under the culprit.
            heading, _, caret = str(error).splitlines()
            reason = heading.removeprefix('Invalid topic name: ').rstrip(':')
            raise PlanningError(f'{what} {name!r}: not a topic name: {reason} (character '
                                f'{caret.index("^") - 3 - shift + 1})') from None
    return name
