"""Diagnostics from two threads: one reading of the counts, one at a time, a stall's window."""

from types import SimpleNamespace

from diagnostic_msgs.msg import DiagnosticStatus
from orientation_planner.ros import messages
from orientation_planner.ros.node import (DIAGNOSTICS_PERIOD, MISSED_WINDOW, MissedMark,
                                          PlannerNode)
from orientation_planner.ros.ticker import Counts
import pytest
from rclpy.parameter import Parameter

pytestmark = pytest.mark.ros

NS = messages.NS


class _CountingOn(Counts):
    """Counts whose ticks_missed grows by 7 after every read: the tick thread between reads."""

    __slots__ = ()

    @property
    def ticks_missed(self):
        value = Counts.ticks_missed.__get__(self)
        Counts.ticks_missed.__set__(self, value + 7)
        return value

    @ticks_missed.setter
    def ticks_missed(self, value):
        Counts.ticks_missed.__set__(self, value)


@pytest.fixture
def unspun(ros):
    """
    Make a planner no executor spins; yield it and the diagnostics it publishes (a list).

    No 1 Hz diagnostics of the executor's run between a test's steps; configured, not active:
    no tick thread to publish them either.
    """
    planner = PlannerNode(namespace='/unspun', context=ros.context, parameter_overrides=[
        Parameter('record', value=False), Parameter('rate_hz', value=50.0),
        Parameter('autostart', value=False)])
    planner.trigger_configure()
    published, publish = [], planner._publish
    planner._publish = lambda publisher, msg, stamp_ns=None: (
        published.append(msg) if publisher is planner._diagnostics_pub
        else publish(publisher, msg, stamp_ns))
    yield planner, published
    planner.destroy_node()


def test_diagnostics_give_the_missed_ticks_of_one_reading_of_the_counts(unspun):
    # A CI run published ticks_missed 0 with ticks_missed_recently 299: the tick thread had
    # counted a stall's ticks between the two reads of the count.
    planner, published = unspun
    planner._counts = _CountingOn(ticks_missed=100)
    planner._missed_since = MissedMark(40, planner._now_ns())
    planner._publish_diagnostics()
    [message] = published
    [status] = message.status
    values = {pair.key: pair.value for pair in status.values}
    assert (values['ticks_missed'], values['ticks_missed_recently']) == ('100', '60')
    assert status.level == DiagnosticStatus.WARN and '60 ticks missed' in status.message


def test_a_stalls_missed_ticks_stay_in_the_diagnostics_when_the_late_timer_fires_twice():
    # After a stall rcl's 1 Hz timer fires once late, then again on its own grid, maybe at
    # once: the marks move on only MISSED_WINDOW after the last, so the second call reports the
    # stall's ticks too; a clock jump back moves them at once.
    clock, reported = [0], []
    node = SimpleNamespace(_ticker=SimpleNamespace(free_retired=lambda: None),
                           _now_ns=lambda: clock[0], _counts=Counts(),
                           _missed_since=MissedMark(0, 0), _missed_last=MissedMark(0, 0))
    node._publish_diagnostics = lambda: reported.append(
        (node._counts.ticks_missed - node._missed_since.count, node._missed_since.at_ns))
    for at_s, missed in ((1.0, 0), (2.5, 299), (2.51, 299), (3.0, 299), (3.6, 299),
                         (1.7, 299)):
        clock[0], node._counts.ticks_missed = round(at_s * NS), missed
        PlannerNode._every_second(node)
    assert reported == [(0, 0), (299, NS), (299, NS), (299, NS), (0, round(2.5 * NS)),
                        (0, round(3.6 * NS))]
    assert MISSED_WINDOW < DIAGNOSTICS_PERIOD


def test_the_tick_thread_leaves_a_switchs_diagnostics_due_while_the_executor_publishes(unspun):
    # One thread at a time, so that they go out in the order they were read; the tick thread
    # does not wait for the executor's: the switch stays due and goes out at a later tick.
    planner, published = unspun
    planner._diagnostics_due.set()
    with planner._diagnostics_lock:                 # the executor publishing
        planner._publish_diagnostics(wait=False)
    assert published == [] and planner._diagnostics_due.is_set()
    planner._publish_diagnostics(wait=False)
    assert len(published) == 1 and not planner._diagnostics_due.is_set()
