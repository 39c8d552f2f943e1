"""``replay`` republishes a log with its timing, into real subscribers on loopback."""

from pathlib import Path
import subprocess
import sys

from geometry_msgs.msg import PoseStamped, TwistStamped
import numpy as np
from orientation_planner.bag import reader as logs
from orientation_planner.ros import messages
from orientation_planner.errors import PlanningError
from orientation_planner.ros.replay import parse_remaps, remap_topics, replay, select
import pytest
import rclpy
from ros_fixtures import wait_until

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


def test_replay_keeps_the_recorded_intervals_and_content(helix_mcap, ros):
    probe = ros.add(rclpy.create_node('replay_probe', context=ros.context))
    received = []
    probe.create_subscription(PoseStamped, '/replayed/pose',     # when replay published it
                              lambda msg, info: received.append((info['source_timestamp'], msg)),
                              10000)
    rate = 2.0
    run = subprocess.run([str(COMMAND), 'replay', str(helix_mcap), '--rate', str(rate),
                          '--topics', 'pose', '--remap', 'pose:=/replayed/pose', '--delay', '10'],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert 'replayed 201 messages' in run.stderr
    assert wait_until(lambda: len(received) >= 201, timeout=5), len(received)
    assert len(received) == 201
    logged = logs.read_log(helix_mcap).on('pose')
    # Recorded every 10 ms, replayed at 2x: 5 ms apart by the replaying process's own
    # publication stamps (how late the probe's process takes them does not count). Replay keeps
    # to its schedule by the clock, so a late message does not shift the rest, and the median
    # interval stays 5 ms on a loaded host too (a wide bound: 2 ms; replay sends 200 a second).
    sent = np.array([t for t, _ in received]) / 1e9
    assert np.median(np.diff(sent)) == pytest.approx(0.005, abs=0.002)
    assert [m.publish_time for m in logged] == [
        msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec for _, msg in received]


def test_selection_keeps_the_first_message_and_the_time_window(helix_mcap):
    log = logs.read_log(helix_mcap)
    assert len(select(log, ['pose'])) == 201        # ns since the epoch stay integers
    window = select(log, ['pose'], start=0.5, end=1.0)
    assert len(window) == 51 and window[0].publish_time - log.on('pose')[0].publish_time == \
        500_000_000


def test_replay_rejects_unknown_topics_and_bad_remaps(helix_mcap):
    with pytest.raises(PlanningError, match='not in the log'):
        replay(helix_mcap, topics=['nope'])
    with pytest.raises(PlanningError, match='FROM:=TO'):
        parse_remaps(['pose=other'])
    with pytest.raises(PlanningError, match='rate'):
        replay(helix_mcap, rate=0.0)


def test_the_readmes_replay_command_on_a_node_log(ros, tmp_path):
    """A node's log holds absolute names (/demo/pose): replay takes relative ones, as info does."""
    planner = ros.planner('/demo', rate_hz=100.0, segment_duration=0.2, record=True,
                          record_dir=str(tmp_path))
    probe = ros.probe('/demo')
    poses = probe.listen(PoseStamped, 'pose')
    probe.publish('waypoints', messages.pose_array_message(
        '', np.zeros((2, 3)), np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])))
    assert wait_until(lambda: len(poses) >= 40)
    ros.remove(planner)
    bag, = tmp_path.iterdir()
    log = logs.read_log(bag)
    counts = {topic: len(log.on(topic)) for topic in ('/demo/pose', '/demo/twist')}
    assert counts['/demo/pose'] >= 40
    listener = ros.add(rclpy.create_node('replay_listener', context=ros.context))
    got = {'pose': [], 'twist': []}
    listener.create_subscription(PoseStamped, '/robot/pose', got['pose'].append, 10000)
    listener.create_subscription(TwistStamped, '/demo/twist', got['twist'].append, 10000)
    run = subprocess.run([str(COMMAND), 'replay', str(bag), '--rate', '2', '--topics', 'pose',
                          'twist', '--remap', 'pose:=/robot/pose', '--delay', '10'],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    total = sum(counts.values())
    assert f'replayed {total} messages' in run.stderr
    assert wait_until(lambda: len(got['pose']) + len(got['twist']) >= total)
    assert (len(got['pose']), len(got['twist'])) == (counts['/demo/pose'],
                                                     counts['/demo/twist'])


def test_remap_sources_are_matched_as_topics_are(helix_mcap, tmp_path):
    log = logs.read_log(helix_mcap)
    remap = remap_topics(log, parse_remaps(['/pose:=/a', 'twist:=b']))
    assert remap == {'pose': '/a', 'twist': 'b'}
    with pytest.raises(PlanningError, match='--remap: not in the log: nope'):
        remap_topics(log, parse_remaps(['nope:=/a']))
    two = logs.Log(files=[], topics={'/a/pose': 'x', '/b/pose': 'x'})
    with pytest.raises(PlanningError, match='--remap pose: is /a/pose, /b/pose in this log'):
        remap_topics(two, {'pose': '/robot/pose'})
