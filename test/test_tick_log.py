"""The node's ticks into its bag in runs (TickLog): what was published is what is recorded."""

from mcap.reader import make_reader
import numpy as np
from orientation_planner.ros import messages, tick_log
from orientation_planner.bag.recorder import BagRecorder
from orientation_planner.ros.tick_log import TickLog
from orientation_planner.core.trajectory import TrajectorySample
import pytest

T0 = 1_800_000_000_000_000_000
PERIOD = 1_000_000
TOPICS = ('/pose', '/twist', '/accel')


def _rows(n, seed):
    rng = np.random.default_rng(seed)
    p, v, a, omega, alpha = (rng.normal(size=(n, 3)) for _ in range(5))
    q = rng.normal(size=(n, 4))
    return messages.sample_rows(TrajectorySample(np.zeros(n), p, v, a, q, omega, alpha))


def _recorded(rec):
    with open(rec.files[0], 'rb') as stream:
        return [(c.topic, m.sequence, m.log_time, m.publish_time, m.data)
                for _, c, m in make_reader(stream).iter_messages(log_time_order=False)]


@pytest.mark.parametrize('frame_id', ['', 'world'])
def test_recorded_ticks_are_the_published_bytes(tmp_path, frame_id):
    rec = BagRecorder(tmp_path, clock=lambda: T0)
    for topic, msg_type in zip(TOPICS, messages.STATE_TYPES):
        rec.add_topic(topic, msg_type)
    log = TickLog(rec, TOPICS, frame_id)
    block, other, end = _rows(300, 1), _rows(20, 2), _rows(1, 3)
    ticks = ([(block, k) for k in range(300)]               # longer than a run: split
             + [(other, k) for k in (0, 1, 2, 5, 6)]        # a new block, indexes skipped
             + [(end, 0)] * 30)                             # the end pose, held
    stamps = T0 + PERIOD * np.arange(len(ticks))
    stamps[-10:] += 10 * tick_log.RUN_SPAN_NS               # a jump of the stamps: a new run
    published = []
    state = messages.StateCdr(frame_id)
    for j, ((rows, k), stamp) in enumerate(zip(ticks, stamps.tolist())):
        published.append((stamp, state.pack(stamp, rows[k])))
        log.add(rows, k, stamp, stamp + 5000 + j)
    log.hand_over()
    assert rec.close() and rec.error is None and rec.dropped == 0
    expected = [(topic, j, stamp + 5000 + j, stamp, data)
                for j, (stamp, packed) in enumerate(published)
                for topic, data in zip(TOPICS, packed)]
    assert _recorded(rec) == expected
    assert len(rec._queue) == 0 and rec._lanes[0].taken == len(ticks)


def test_runs_are_bounded(tmp_path):
    """A run goes to the recorder at RUN_TICKS ticks, or once its stamps span RUN_SPAN_NS."""
    rec = BagRecorder(tmp_path, clock=lambda: T0)
    for topic, msg_type in zip(TOPICS, messages.STATE_TYPES):
        rec.add_topic(topic, msg_type)
    log = TickLog(rec, TOPICS, 'world')
    group = rec._lanes[0]
    rows = _rows(2 * tick_log.RUN_TICKS + 1, 4)
    for k in range(2 * tick_log.RUN_TICKS + 1):        # 10 us apart: the count bounds the run
        log.add(rows, k, T0 + 10_000 * k, T0)
    assert group.queued == 2 * tick_log.RUN_TICKS
    slow = _rows(5, 5)
    step = tick_log.RUN_SPAN_NS // 2
    for k in range(5):                                  # half a span apart: two ticks a run
        log.add(slow, k, T0 + 10 ** 9 + step * k, T0)
    assert group.queued == 2 * tick_log.RUN_TICKS + 1 + 4
    log.hand_over()
    log.hand_over()                                     # nothing left: nothing queued
    assert group.queued == 2 * tick_log.RUN_TICKS + 1 + 5
    assert rec.close() and rec.written == 3 * group.queued


def test_pack_columns_equals_pack():
    rows = _rows(50, 6)
    stamps = T0 + 999_999_937 * np.arange(50)              # nanoseconds run over into seconds
    for frame_id in ('', 'w', 'world', 'odom/base_link_long'):
        state = messages.StateCdr(frame_id)
        columns = state.pack_columns(stamps, rows.array)
        for i, stamp in enumerate(stamps.tolist()):
            assert tuple(bytes(c[i]) for c in columns) == state.pack(stamp, rows[i])
