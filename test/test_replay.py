"""``replay`` republishes a log with its timing, into real subscribers on loopback."""

import io
from pathlib import Path
import subprocess
import sys
import threading
import time

from geometry_msgs.msg import PoseStamped
import numpy as np
from orientation_planner import logs
from orientation_planner.replay import parse_remaps, replay
import pytest
import rclpy
from ros_fixtures import Ros, wait_until

REPOSITORY = Path(__file__).resolve().parent.parent
HELIX = REPOSITORY / 'config' / 'paper_helix.yaml'
COMMAND = Path(sys.executable).parent / 'orientation-planner'


@pytest.fixture(scope='module')
def helix_mcap(tmp_path_factory):
    """Plan the paper's helix offline into an MCAP file at 100 Hz."""
    out = tmp_path_factory.mktemp('replay') / 'helix.mcap'
    run = subprocess.run([str(COMMAND), 'plan', str(HELIX), '-o', str(out)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    return out


@pytest.fixture()
def ros():
    """Give an rclpy context with a spinning executor."""
    context = Ros()
    yield context
    context.close()


def test_replay_keeps_the_recorded_intervals_and_content(helix_mcap, ros):
    probe = ros.add(rclpy.create_node('replay_probe', context=ros.context))
    received = []
    probe.create_subscription(PoseStamped, '/replayed/pose',
                              lambda msg: received.append((time.monotonic(), msg)),
                              10000)
    rate = 2.0
    worker = threading.Thread(target=replay, args=(helix_mcap,), kwargs=dict(
        rate=rate, topics=['pose'], remaps=['pose:=/replayed/pose'], delay=1.0,
        context=ros.context, progress=io.StringIO()))
    worker.start()
    worker.join(30)
    assert wait_until(lambda: len(received) >= 201, timeout=5)
    assert len(received) == 201
    arrival = np.array([t for t, _ in received])
    intervals = np.diff(arrival)
    # Recorded every 10 ms, replayed at 2x: 5 ms apart, on a shared machine within 2 ms at the
    # median and the whole run within 10 % of its 1 s.
    assert np.median(intervals) == pytest.approx(0.005, abs=0.002)
    assert arrival[-1] - arrival[0] == pytest.approx(1.0, rel=0.1)
    logged = logs.read_log(helix_mcap).on('pose')
    assert [m.publish_time for m in logged] == [
        msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec for _, msg in received]


def test_replay_rejects_unknown_topics_and_bad_remaps(helix_mcap):
    from orientation_planner.errors import PlanningError
    with pytest.raises(PlanningError, match='not in the log'):
        replay(helix_mcap, topics=['nope'])
    with pytest.raises(PlanningError, match='FROM:=TO'):
        parse_remaps(['pose=other'])
    with pytest.raises(PlanningError, match='rate'):
        replay(helix_mcap, rate=0.0)
