"""
Delivery to other processes: wait for subscribers and for acknowledgements, GIL released.

rclpy's ``Publisher.wait_for_all_acked`` blocks in C while it holds the interpreter lock, so
every other Python thread of the process (a user's executor among them) stops for as long as
the acknowledgements take: up to a DDS heartbeat period when the reader matched late. These
helpers poll instead and sleep between polls, so the rest of the process keeps running.
"""

import time

from rclpy.duration import Duration
from rclpy.publisher import Publisher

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
