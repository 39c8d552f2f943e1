"""
Faults and load: signals, a vanishing record directory, a full disk, clock jumps, stalls.

Also slow and vanishing subscribers and a flood of replans at 1 kHz with recording on.

Each test states the documented outcome (docs/reliability.md, "Faults" and "Load"); in every
case the node must keep publishing. Signal and load tests run the node as its own process
(``python -m orientation_planner.ros.node``), as a robot graph would; the others run it in this
process, where the test can reach its counters.
"""

import os
from pathlib import Path
import random
import shutil
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
import numpy as np
from orientation_planner.ros import messages
from orientation_planner.core import quaternion as quat
from orientation_planner.bag.reader import read_log
from orientation_planner.bag.summary import step_ratios
from orientation_planner.core.config import DEFAULTS, make_config
from orientation_planner.core.replan import initial_hold
from orientation_planner.ros.log_messages import decode, logged_sample
from orientation_planner.ros.plan import INITIAL_POSE, Plan
from orientation_planner.ros.ticker import CATCH_UP_TICKS, Counts, Ticker
import pytest
import rclpy
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from bag_checks import assert_whole
from reliability_helpers import tmpfs
from ros_fixtures import diagnostics_of, header_stamps, missed_ticks, Ros, wait_until
import yaml

pytestmark = pytest.mark.ros

NS = messages.NS
REPOSITORY = Path(__file__).resolve().parent.parent
POSITIONS = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0], [0.5, 0.4, 0.2]])
ORIENTATIONS = quat.from_rotvec([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [0.1, 0.6, 1.0]])
HOLD = [0.0] * 6 + [1.0]
#: Missed ticks allowed in the short load and subscriber tests, as a share of the ticks: a
#: sanity bound, not a figure (bench/soak.py measures those). A node whose ticks waited on its
#: planning, its recorder or a subscriber would miss nearly all; its own tick thread keeps far
#: more than half of them even with both cores of a loaded 2-core machine busy, since a late
#: tick is still published (up to CATCH_UP_TICKS of them at once) rather than counted missed.
MISSED_SHARE = 0.5
#: After a SIGKILL at most this much of the end of the log may be missing (issue 4: the last
#: second). By design 0.8 s: a run of ticks waits up to 0.2 s in the node (tick_log), then up
#: to a poll (0.1 s) in the recorder's lane; its chunk closes 0.4 s after, seen a poll late.
KILL_LOSS_S = 1.0
#: A node whose recording failed is removed within this (s): it does not hang. Its shutdown
#: waits up to STOP_TIMEOUT for the tick thread, then for the recorder: generous on a slow host.
REMOVED_S = 30.0


def _pose_array(rng=None, noise=0.0, nan=False):
    positions = POSITIONS + (0.0 if rng is None else rng.normal(0.0, noise, POSITIONS.shape))
    if nan:
        positions = positions.copy()
        positions[1, 2] = np.nan
    return messages.pose_array_message('', positions, ORIENTATIONS)


class NodeProcess:
    """planner_node as a process of its own, output to a file."""

    def __init__(self, tmp_path, namespace, **parameters):
        """Start ``python -m orientation_planner.ros.node`` in ``namespace``, ``parameters``."""
        self.namespace = namespace
        parameters.setdefault('record_dir', str(tmp_path / 'bags'))     # not in ~/.ros
        command = [sys.executable, '-m', 'orientation_planner.ros.node', '--ros-args', '-r',
                   f'__ns:={namespace}']
        for name, value in parameters.items():
            if isinstance(value, bool):
                value = 'true' if value else 'false'
            command += ['-p', f'{name.replace("__", ".")}:={value}']
        self.output_path = tmp_path / f'{namespace.strip("/")}.out'
        self._output = open(self.output_path, 'w')
        self.process = subprocess.Popen(command, stdout=self._output, stderr=subprocess.STDOUT,
                                        env=dict(os.environ), cwd=REPOSITORY)

    def wait_serving(self, probe, timeout=30.0):
        """Wait until the node's pose publisher is discovered."""
        assert wait_until(lambda: probe.node.count_publishers(f'{self.namespace}/pose') > 0
                          or self.process.poll() is not None, timeout=timeout)
        assert self.process.poll() is None, self.output()

    def stop(self, signum, timeout=20.0):
        """Send ``signum`` and wait; return the exit status."""
        self.process.send_signal(signum)
        return self.process.wait(timeout)

    def output(self):
        """Return everything the process printed."""
        self._output.flush()
        return self.output_path.read_text()

    def close(self):
        """Kill the process if it still runs."""
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(10)
        self._output.close()


@pytest.fixture
def processes():
    started = []
    yield started
    for process in started:
        process.close()


def _bag(record_dir):
    bags = [path for path in Path(record_dir).iterdir() if path.is_dir()]
    assert len(bags) == 1, bags
    return bags[0]


def _stamps(log, topic):
    return np.array(sorted(m.publish_time for m in log.on(topic)), dtype=np.int64)


# --- signals while recording ---------------------------------------------------------------------

def _killed_while_recording(ros, tmp_path, processes, namespace, rate_hz):
    """
    Run a recording node for 3 s of a subscriber's poses (and up to 1 s more), then SIGKILL it.

    Returns (the header stamps the subscriber got, the bag directory).
    """
    node = NodeProcess(tmp_path, namespace, rate_hz=rate_hz, record=True,
                       initial_pose=str(HOLD))
    processes.append(node)
    probe = ros.probe(namespace)
    node.wait_serving(probe)
    poses = probe.listen(PoseStamped, 'pose')
    probe.publish('waypoints', _pose_array())
    assert wait_until(lambda: len(poses) >= 3 * rate_hz, timeout=30.0)
    time.sleep(random.uniform(0.0, 1.0))        # at any phase of the recorder's 1 s flushes
    received = header_stamps(poses)
    node.process.kill()
    node.process.wait(10)
    bag = _bag(tmp_path / 'bags')
    assert not (bag / 'metadata.yaml').exists()         # written only on a clean finish
    return received, bag


def test_sigkill_while_recording_loses_at_most_the_last_second(ros, tmp_path, processes,
                                                               record_property):
    received, bag = _killed_while_recording(ros, tmp_path, processes, '/kill', 500.0)
    last_seen = received[-1]
    log = read_log(bag)
    assert log.truncated
    stamps = _stamps(log, '/kill/pose')
    lost = (last_seen - stamps[-1]) / NS
    record_property('lost_seconds', lost)
    print(f'SIGKILL: {len(stamps)} poses in the log, the last {lost:.3f} s before the kill lost')
    assert len(stamps) >= 500 and lost <= KILL_LOSS_S, (len(stamps), lost)
    missed_ticks(stamps, NS // 500)                          # what is there is on the grid
    assert len(log.on('/kill/waypoints')) == 1


def test_repair_makes_a_sigkilled_bag_whole(ros, tmp_path, processes, record_property):
    # Outcome: `orientation-planner repair` on the bag a SIGKILL left (no footer, no
    # metadata.yaml) exits 0 and makes it whole: mcap's seeking reader and rosbags read it; it
    # holds every pose a subscriber got up to its last one, pose, twist and accel alike.
    received, bag = _killed_while_recording(ros, tmp_path, processes, '/repair', 1000.0)
    run = subprocess.run([str(Path(sys.executable).parent / 'orientation-planner'), 'repair',
                          str(bag)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and 'repaired' in run.stdout, run.stdout + run.stderr
    counts = assert_whole(bag)
    stamps = _stamps(read_log(bag), '/repair/pose')
    seen = [stamp for stamp in received if stamp <= stamps[-1]]
    assert set(seen) <= set(stamps.tolist())
    assert counts['/repair/pose'] == counts['/repair/twist'] == counts['/repair/accel']
    recovered = int(np.sum(stamps >= received[0]))
    fraction = recovered / len(received)
    record_property('recovered_fraction', fraction)
    dropped = next(line for line in run.stdout.splitlines() if 'dropped' in line).strip()
    print(f'SIGKILL then repair: {recovered} of the {len(received)} poses a subscriber got '
          f'({fraction:.3f}); the last {(received[-1] - stamps[-1]) / NS:.3f} s lost; {dropped}')
    assert (received[-1] - stamps[-1]) / NS <= KILL_LOSS_S


@pytest.mark.parametrize('signum', [signal.SIGTERM, signal.SIGINT], ids=['SIGTERM', 'SIGINT'])
def test_sigterm_and_sigint_finish_the_log(ros, tmp_path, processes, signum):
    # Outcome: status 0, the log complete (footer, metadata.yaml), every published pose in it.
    namespace = f'/finish_{signum.name.lower()}'
    node = NodeProcess(tmp_path, namespace, rate_hz=1000.0, record=True,
                       record_dir=str(tmp_path / 'bags'), segment_duration=0.3)
    processes.append(node)
    probe = ros.probe(namespace)
    node.wait_serving(probe)
    poses = probe.listen(PoseStamped, 'pose')
    probe.publish('waypoints', _pose_array())
    assert wait_until(lambda: len(poses) >= 1200, timeout=20.0)
    status = node.stop(signum)
    bag = _bag(tmp_path / 'bags')
    log = read_log(bag)
    assert not log.truncated, log.truncated_files
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['message_count'] == len(log.messages)
    counts = {entry['topic_metadata']['name']: entry['message_count']
              for entry in info['topics_with_message_count']}
    for topic in log.topics:
        assert counts[topic] == len(log.on(topic)), topic
    stamps = _stamps(log, f'{namespace}/pose')
    assert set(header_stamps(poses)) <= set(stamps.tolist())       # nothing published is lost
    assert stamps[-1] >= header_stamps(poses)[-1]
    assert counts[f'{namespace}/waypoints'] == 1 and counts[f'{namespace}/planned_path'] == 1
    ticks = {topic: counts[f'{namespace}/{topic}'] for topic in ('pose', 'twist', 'accel')}
    assert len(set(ticks.values())) == 1, f'a tick cut short by the shutdown: {ticks}'
    # and the process ends as a clean shutdown: status 0, no traceback
    assert status == 0 and 'Traceback' not in node.output(), node.output()[-3000:]


#: Second signals at these offsets (s) after the first, with these pairs (a terminal's Ctrl-C,
#: launch's SIGINT then SIGTERM): at once, while the spin loop ends, while the tick thread
#: stops, during the bag's close (its writer thread looks at its queue every 0.1 s), after it.
SECOND_SIGNALS = [(0.0, signal.SIGINT, signal.SIGINT), (0.002, signal.SIGINT, signal.SIGTERM),
                  (0.01, signal.SIGTERM, signal.SIGTERM), (0.03, signal.SIGTERM, signal.SIGINT),
                  (0.06, signal.SIGINT, signal.SIGINT), (0.1, signal.SIGINT, signal.SIGTERM),
                  (0.125, signal.SIGINT, signal.SIGINT), (0.15, signal.SIGTERM, signal.SIGTERM),
                  (0.2, signal.SIGINT, signal.SIGINT), (0.3, signal.SIGINT, signal.SIGTERM),
                  (0.5, signal.SIGTERM, signal.SIGINT)]


def _recording_node(tmp_path, namespace):
    """Start a 1 kHz node serving initial_pose and recording; return once a chunk is on disk."""
    node = NodeProcess(tmp_path, namespace, rate_hz=1000.0, record=True,
                       initial_pose=str(HOLD))

    def recording():
        files = list((tmp_path / 'bags').glob('*/*.mcap'))
        return node.process.poll() is not None or (files and files[0].stat().st_size > 0)
    assert wait_until(recording, timeout=30.0, period=0.02), node.output()
    assert node.process.poll() is None, node.output()
    return node


def _assert_stopped_cleanly(node, status, tmp_path):
    output = node.output()
    assert status == 0 and 'Traceback' not in output, (status, output[-3000:])
    counts = assert_whole(_bag(tmp_path / 'bags'))
    ns = node.namespace
    ticks = [counts.get(f'{ns}/{topic}', 0) for topic in ('pose', 'twist', 'accel')]
    assert ticks[0] > 0 and len(set(ticks)) == 1, ticks
    return output


@pytest.mark.parametrize('after, first, second', SECOND_SIGNALS,
                         ids=[f'{a * 1000:g}ms-{f.name}-{s.name}' for a, f, s in SECOND_SIGNALS])
def test_a_second_signal_still_finishes_the_bag(tmp_path, processes, after, first, second):
    # Outcome: status 0, no traceback, the bag whole (footer, summary, metadata.yaml) as mcap's
    # seeking reader and rosbags read it, the last tick whole.
    node = _recording_node(tmp_path, '/second')
    processes.append(node)
    node.process.send_signal(first)
    time.sleep(after)
    node.process.send_signal(second)
    _assert_stopped_cleanly(node, node.process.wait(30.0), tmp_path)


def test_a_storm_of_signals_still_finishes_the_bag(tmp_path, processes, record_property):
    # SIGINT, then SIGTERM and SIGINT in turn every millisecond until the node has exited: some
    # of them land in every step of the shutdown, the bag's close included.
    node = _recording_node(tmp_path, '/storm')
    processes.append(node)
    sent = 0
    while node.process.poll() is None and sent < 30_000:
        node.process.send_signal((signal.SIGINT, signal.SIGTERM)[sent % 2])
        sent += 1
        time.sleep(0.001)
    record_property('signals_sent', sent)
    output = _assert_stopped_cleanly(node, node.process.wait(30.0), tmp_path)
    assert 'while stopping on SIGINT: the bag is finished first' in output, output[-3000:]


# --- the record directory goes away, the disk fills ----------------------------------------------

def _recording_planner(ros, namespace, record_dir, rate_hz=200.0):
    planner = ros.planner(namespace, rate_hz=rate_hz, record=True, record_dir=str(record_dir),
                          initial_pose=HOLD, segment_duration=0.5)
    probe = ros.probe(namespace)
    poses = probe.listen(PoseStamped, 'pose')
    diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
    probe.publish('waypoints', _pose_array())
    # a chunk on disk: the node's recorder closes one within tick_log.BAG_FLUSH_PERIOD
    assert wait_until(lambda: planner._recorder.stats()['bytes'] > 20_000, timeout=30.0)
    return planner, probe, poses, diagnostics


def _recording_stopped(diagnostics, planner, timeout):
    def warned():
        values = diagnostics_of(diagnostics, planner)
        return (values and values['level'] == DiagnosticStatus.WARN
                and 'recording stopped' in values['message'] and values)
    return wait_until(warned, timeout=timeout)


def _keeps_publishing(planner, ticks):
    # The node's own counts: ``ticks`` more go out, and those that do not are counted missed (a
    # tick thread stuck on the failed disk would do neither). How many it misses is the host's.
    counts = planner._counts
    published, missed = counts.ticks_published, counts.ticks_missed
    assert wait_until(lambda: counts.ticks_published >= published + ticks, timeout=30.0)
    published, missed = counts.ticks_published - published, counts.ticks_missed - missed
    assert missed <= MISSED_SHARE * (published + missed), (published, missed)


def test_record_directory_removed_while_running(ros, tmp_path):
    # Outcome: the node serves on; the recorder sees at its next chunk flush (within a second)
    # that its file has no name left, stops recording and says so in diagnostics.
    planner, probe, poses, diagnostics = _recording_planner(ros, '/removed', tmp_path)
    bag = planner._recorder.path
    shutil.rmtree(bag)
    bag.write_text('a file where the bag directory was\n')
    warned_while_running = _recording_stopped(diagnostics, planner, timeout=30.0)
    assert warned_while_running, ('the loss of the bag directory was not reported while '
                                  'running (diagnostics stayed OK)')
    assert 'deleted' in warned_while_running['message']
    _keeps_publishing(planner, 100)
    recorder = planner._recorder
    started = time.monotonic()
    ros.remove(planner)
    assert time.monotonic() - started < REMOVED_S
    assert recorder.error and 'deleted' in recorder.error


def _chattr(flag, *paths):
    return subprocess.run(['chattr', flag, *map(str, paths)], capture_output=True).returncode == 0


def test_record_directory_made_read_only_while_running(ros, tmp_path):
    # Root ignores permission bits; the immutable attribute stops root too. Outcome: the next
    # chunk flush fails, diagnostics turn WARN ("recording stopped: ..."), the node serves on,
    # and the log holds what reached the disk before (read as truncated).
    planner, probe, poses, diagnostics = _recording_planner(ros, '/read_only', tmp_path)
    bag = planner._recorder.path
    files = list(bag.iterdir())
    on_disk = _stamps(read_log(bag), '/read_only/pose')    # its closed chunks: kept
    if shutil.which('chattr') is None or not _chattr('+i', *files, bag):
        pytest.skip('chattr +i is not available on this file system')
    try:
        frozen = planner._ticker._published_ns      # no later tick can reach the disk
        assert _recording_stopped(diagnostics, planner, timeout=30.0), diagnostics_of(
            diagnostics, planner)
        _keeps_publishing(planner, 50)
        recorder = planner._recorder
        started = time.monotonic()
        ros.remove(planner)
        assert time.monotonic() - started < REMOVED_S
        assert 'Operation not permitted' in recorder.error
    finally:
        _chattr('-i', *files, bag)
    log = read_log(bag)
    assert log.truncated
    stamps = _stamps(log, '/read_only/pose')
    assert len(on_disk) and set(on_disk.tolist()) <= set(stamps.tolist())
    assert stamps[-1] <= frozen
    missed_ticks(stamps, NS // 200)                             # what is there is on the grid


def test_disk_full_while_recording(ros, tmp_path):
    # A tmpfs of 256 KiB: at 1 kHz the bag fills it within seconds. Outcome: the write that
    # fails stops recording, diagnostics turn WARN, the node serves on; the log holds what fit.
    with tmpfs(tmp_path / 'small', '256k') as mount:
        planner = ros.planner('/full', rate_hz=1000.0, record=True, record_dir=str(mount),
                              initial_pose=HOLD, segment_duration=2.0)
        probe = ros.probe('/full')
        probe.listen(PoseStamped, 'pose')       # a subscriber, as in a robot graph
        diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
        probe.publish('waypoints', _pose_array())
        values = _recording_stopped(diagnostics, planner, timeout=30.0)
        assert values and 'No space left on device' in values['message'], diagnostics_of(
            diagnostics, planner)
        _keeps_publishing(planner, 500)
        recorder = planner._recorder
        bag = recorder.path
        started = time.monotonic()
        ros.remove(planner)
        assert time.monotonic() - started < REMOVED_S
        log = read_log(bag)
        assert log.truncated and len(log.on('/full/pose')) > 100
        missed_ticks(_stamps(log, '/full/pose'), NS // 1000)


# --- clock jumps and stalls ----------------------------------------------------------------------

class SimClock:
    """Publish /clock from this process: 2 ms of sim time every 2 ms of wall time."""

    def __init__(self, probe, start_ns):
        """Publish on /clock from ``start_ns``."""
        self.publisher = probe.node.create_publisher(Clock, '/clock', 10)
        assert wait_until(lambda: self.publisher.get_subscription_count() > 0)
        self.now = start_ns

    def run(self, seconds, step_ns=2_000_000):
        """Advance for ``seconds`` of sim (and wall) time."""
        for _ in range(round(seconds * NS / step_ns)):
            self.publisher.publish(Clock(clock=messages.to_stamp(self.now)))
            self.now += step_ns
            time.sleep(step_ns / NS)

    def run_until(self, predicate, timeout=30.0):
        """Advance in steps of 50 ms until ``predicate()`` holds (its value) or ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            self.run(0.05)
        return predicate()

    def jump(self, seconds):
        """Move the clock by ``seconds`` (negative: back)."""
        self.now += round(seconds * NS)


def _sim_planner(ros, namespace):
    planner = ros.planner(namespace, rate_hz=100.0, use_sim_time=True, initial_pose=HOLD,
                          segment_duration=2.0)
    probe = ros.probe(namespace)
    poses = probe.listen(PoseStamped, 'pose')
    clock = SimClock(probe, 1000 * NS)
    clock.run(0.2)
    probe.publish('waypoints', _pose_array())
    assert clock.run_until(lambda: planner._counts.inputs_accepted == 1 and poses)
    clock.run(0.2)
    return planner, poses, clock


def test_a_small_clock_jump_back_pauses_the_output(ros):
    # Back by less than a second (JUMP_NS): stamps never repeat or go back; the node publishes
    # again once the clock passes the last stamp it published.
    planner, poses, clock = _sim_planner(ros, '/sim_small')
    last = clock.now                # every tick stamped before it is out by now, or on its way
    clock.jump(-0.3)
    assert clock.run_until(lambda: header_stamps(poses)[-1] >= last + 15 * NS // 100)
    stamps = np.array(header_stamps(poses))
    assert np.all(np.diff(stamps) > 0) and np.all(np.diff(stamps) % (NS // 100) == 0)


def test_a_large_clock_jump_back_restarts_the_grid_and_keeps_the_pose(ros):
    # Back by 500 s (a simulator reset, a looped bag): the tick grid restarts at the new time
    # and the node keeps publishing; the commanded pose must not jump.
    planner, poses, clock = _sim_planner(ros, '/sim_large')
    reset = clock.now - 250 * NS    # the stamps of the new timeline are below it, the old above
    clock.jump(-500.0)
    assert clock.run_until(lambda: np.sum(np.array(header_stamps(poses)) < reset) >= 30)
    stamps = np.array(header_stamps(poses))
    before = int(np.argmax(stamps < reset))     # the first pose of the new timeline
    after = stamps[before:]
    assert np.all(np.abs(after - clock.now) < 2 * NS)           # on the new timeline
    assert np.all(np.diff(after) % (NS // 100) == 0)
    x = np.array([m.pose.position.x for _, m in poses])
    step = abs(x[before] - x[before - 1])
    assert step < 0.01, (f'the commanded pose jumped {step:.3f} m across the clock jump (x '
                         f'{x[before - 1]:.3f} -> {x[before]:.3f}): the plan is sampled at '
                         f'{(after[0] - _plan_start(planner)) / NS:.0f} s')


def _plan_start(planner):
    return planner._ticker.served.start_ns


def test_a_stall_of_the_executor_does_not_stop_the_output(ros):
    # A callback in the node's executor blocks for 1.5 s (the inputs wait). Outcome: the tick
    # thread publishes on, on the grid; the test's subscriber, in the same executor, catches up.
    planner = ros.planner('/stall', rate_hz=100.0, initial_pose=HOLD)
    probe = ros.probe('/stall')
    poses = probe.listen(PoseStamped, 'pose')
    assert wait_until(lambda: len(poses) >= 10)
    timer, during, counts = None, [], planner._counts

    def block():                # held until 150 ticks went out: 1.5 s at 100 Hz, or longer
        if during or timer is None:     # once; not before create_timer has returned
            return
        timer.cancel()
        before = counts.ticks_published
        flowed = wait_until(lambda: counts.ticks_published >= before + 150, timeout=60.0)
        during.append((flowed, planner._now_ns()))
    timer = probe.node.create_timer(0.01, block)
    assert wait_until(lambda: during, timeout=90.0)
    [(flowed, ended_ns)] = during
    assert flowed, 'the ticks stopped while the executor was blocked'
    assert wait_until(lambda: header_stamps(poses)[-1] >= ended_ns, timeout=30.0)  # caught up
    stamps = np.array(header_stamps(poses))
    assert missed_ticks(stamps, NS // 100) <= counts.ticks_missed   # on the grid, none lost


def test_a_stall_of_the_tick_thread_is_counted_as_missed_ticks(ros):
    # One tick takes 1.5 s (the process stopped, the machine swapping). Outcome: the node
    # resumes at once, on a new grid; the ticks it could not publish are in ticks_missed.
    planner = ros.planner('/stall_ticks', rate_hz=100.0, initial_pose=HOLD)
    probe = ros.probe('/stall_ticks')
    poses = probe.listen(PoseStamped, 'pose')
    diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
    assert wait_until(lambda: len(poses) >= 10)
    pack, stalls, since = planner._ticker._cdr.pack, [], len(diagnostics)

    def slow_pack(stamp_ns, row):
        if not stalls:
            stalls.append(stamp_ns)
            time.sleep(1.5)
        return pack(stamp_ns, row)
    planner._ticker._cdr.pack = slow_pack
    assert wait_until(lambda: stalls and header_stamps(poses)[-1] > stalls[0] + 3 * NS // 2,
                      timeout=30.0)                                   # publishing again
    stamps = np.array(header_stamps(poses))
    assert np.all(np.diff(stamps) > 0)
    gap = np.diff(stamps).max() / NS
    assert gap >= 1.4
    assert planner._counts.ticks_missed >= 0.9 * gap * 100, (
        f'{planner._counts.ticks_missed} ticks counted missed over a {gap:.2f} s stall')
    values = _stall_reported(diagnostics, planner, 0.9 * gap * 100, since)
    assert int(values['ticks_missed_recently']) <= planner._counts.ticks_missed


class _Kept:
    """Stands for a publisher: keeps what is published."""

    def __init__(self):
        self.sent = []

    def publish(self, data):
        self.sent.append(data)


def test_only_ticks_skipped_after_the_first_tick_call_are_missed(ros):
    # The ticks driven on a clock of the test's own, held from the start (initial_pose): the
    # first tick call comes 20 periods after the grid started (the node still setting up on a
    # loaded host), the next on time, the third 10 periods late. Outcome: the first publishes
    # its catch-up and counts nothing missed, as no tick had gone out before; the third counts
    # the ticks it skipped, and the count is exactly the gaps between the stamps published.
    config = make_config({**DEFAULTS, 'rate_hz': 100.0, 'initial_pose': HOLD})
    period, clock = NS // 100, [7 * NS]
    node = ros.add(rclpy.create_node('ticks', namespace='/first_tick', context=ros.context))
    counts, pose = Counts(), _Kept()
    ticker = Ticker(node, config, counts, (pose, _Kept(), _Kept()), None,
                    Plan(initial_hold(config), 0, INITIAL_POSE, 1, None),
                    lambda plan, number, stamp: None, lambda: None, lambda: clock[0], False)
    ticker._start_grid()            # tick 0 at the clock's now, as start() does, no thread
    for late in (20, 1, 10):
        clock[0] += late * period
        ticker._on_tick()
    stamps = [messages.to_ns(deserialize_message(data, PoseStamped).header.stamp)
              for data in pose.sent]
    assert stamps[0] == 7 * NS + (20 - CATCH_UP_TICKS + 1) * period and stamps[-1] == clock[0]
    assert counts.ticks_published == len(stamps) == CATCH_UP_TICKS + 1 + CATCH_UP_TICKS
    assert counts.ticks_missed == missed_ticks(stamps, period) == 10 - CATCH_UP_TICKS


def _stall_reported(diagnostics, planner, at_least, since=0):
    """
    Wait for diagnostics at WARN that give at least ``at_least`` ticks missed; return them.

    Any received from index ``since`` on: the probe may take two at once, the second after
    the stall's window.
    """
    def warned(values):
        return (values and values['level'] == DiagnosticStatus.WARN
                and int(values.get('ticks_missed_recently', 0)) >= at_least
                and f'{values["ticks_missed_recently"]} ticks missed in the last '
                in values['message'])
    values = wait_until(lambda: next((values for values in (
        diagnostics_of([entry], planner) for entry in diagnostics[since:]) if warned(values)),
        None), timeout=30.0)
    assert values, diagnostics_of(diagnostics, planner)
    return values


def test_a_stopped_node_process_reports_its_missed_ticks_at_warn(ros, tmp_path, processes):
    # SIGSTOP for 1.5 s (issue 14: the missed ticks were counted, diagnostics stayed OK).
    # Outcome: diagnostics at WARN with the count, for at least one diagnostics period.
    node = NodeProcess(tmp_path, '/sigstop', rate_hz=200.0, record=False,
                       initial_pose=str(HOLD))
    processes.append(node)
    probe = ros.probe('/sigstop')
    node.wait_serving(probe)
    diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
    planner = _Named('/sigstop/orientation_planner')
    assert wait_until(lambda: diagnostics_of(diagnostics, planner), timeout=10.0)
    since = len(diagnostics)
    node.process.send_signal(signal.SIGSTOP)
    time.sleep(1.5)                             # at least 300 ticks of 200 Hz go unpublished
    node.process.send_signal(signal.SIGCONT)
    _stall_reported(diagnostics, planner, 1.5 * 200 - 1, since)
    for entry in diagnostics[since:]:       # every message: one reading of the counts
        values = diagnostics_of([entry], planner)
        if values is not None:
            assert int(values['ticks_missed']) >= int(values.get('ticks_missed_recently', 0))
    assert node.stop(signal.SIGINT) == 0, node.output()


# --- load ----------------------------------------------------------------------------------------

def _continuity(log):
    """Largest pose, orientation, velocity and omega steps over one tick of motion; stamps."""
    sample = logged_sample(log)
    ratios = step_ratios(sample.t, sample.p, sample.q, sample.v, sample.omega, sample.a,
                         sample.alpha)
    return ratios, _stamps(log, '/load/pose')


def test_replans_at_200_hz_while_serving_1_khz_with_recording(
        ros, tmp_path, processes, record_property):
    # 3 s here; bench/soak.py runs the same for 30 s. Every 25th input has a NaN.
    node = NodeProcess(tmp_path, '/load', rate_hz=1000.0, record=True,
                       record_dir=str(tmp_path / 'bags'), initial_pose=str(HOLD),
                       segment_duration=0.5)
    processes.append(node)
    probe = ros.probe('/load')
    node.wait_serving(probe)
    rng = np.random.default_rng(7)
    probe.publish('waypoints', _pose_array())
    time.sleep(0.5)
    sent, period, deadline = 0, 1.0 / 200.0, time.perf_counter() + 3.0
    due = time.perf_counter()
    while due < deadline:
        probe.publish('waypoints', _pose_array(rng, 0.01, nan=sent % 25 == 24))
        sent += 1
        due += period
        time.sleep(max(0.0, due - time.perf_counter()))
    time.sleep(0.5)
    assert node.stop(signal.SIGINT) == 0, node.output()
    log = read_log(_bag(tmp_path / 'bags'))
    assert not log.truncated
    inputs = [decode(m) for m in log.on('/load/waypoints')]
    bad = sum(not np.all(np.isfinite([p.position.z for p in msg.poses])) for msg in inputs)
    last = decode(log.on('/diagnostics')[-1]).status[0]
    values = {kv.key: kv.value for kv in last.values}
    accepted, rejected = int(values['inputs_accepted']), int(values['inputs_rejected'])
    missed = int(values['ticks_missed'])
    ticks = int(values['ticks_published'])
    continuity, stamps = _continuity(log)
    for key, value in (('sent', sent + 1), ('received', len(inputs)),
                       ('coalesced', values['inputs_coalesced']), ('accepted', accepted),
                       ('rejected', rejected), ('ticks', ticks), ('missed', missed),
                       *(('continuity_' + k, v) for k, v in continuity.items())):
        record_property(key, value)
    print(f'load: sent {sent + 1}, received {len(inputs)}, accepted {accepted}, rejected '
          f'{rejected}, ticks {ticks}, missed {missed}, continuity {continuity}')
    coalesced = int(values['inputs_coalesced'])     # replaced at the reader (by design)
    assert len(inputs) + coalesced == sent + 1      # every input sent: received or coalesced
    assert accepted + rejected == len(inputs)       # every input received: applied or refused
    assert rejected == bad and 'must be finite' in values['last_rejected']
    # The counter and the log agree: held from the node's first tick (initial_pose,
    # hold_after_end), every tick it skipped after that is a gap between two logged ticks (the
    # ones before its first tick are not missed: none had gone out). The last diagnostics (1 Hz)
    # counted the gaps up to then; ticks missed after them are in the log only.
    assert missed <= missed_ticks(stamps, NS // 1000) and ticks <= len(stamps)
    assert missed <= MISSED_SHARE * ticks, (missed, ticks)
    assert max(continuity.values()) <= 1.0, continuity


class _Named:
    """Stands for a planner in another process, for ``diagnostics_of``."""

    def __init__(self, name):
        self._name = name

    def get_fully_qualified_name(self):
        return self._name


SUBSCRIBER = """
import rclpy
from geometry_msgs.msg import PoseStamped
rclpy.init()
node = rclpy.create_node('doomed', namespace='{namespace}')
node.create_subscription(PoseStamped, 'pose', lambda msg: None, 10)
rclpy.spin(node)
"""


def test_slow_and_vanishing_subscribers_do_not_stall_the_node(ros, tmp_path, processes):
    namespace = '/subscribers'
    # 500 Hz and the tick thread under SCHED_FIFO (as a robot runs it; normal priority if
    # refused): what is measured is blocking, not this shared machine's CPU. At normal priority
    # 1 run in about 8 saw one 0.33 s stop while four processes started (the load test is 1 kHz).
    node = NodeProcess(tmp_path, namespace, rate_hz=500.0, initial_pose=str(HOLD),
                       tick_priority=10)
    processes.append(node)
    probe = ros.probe(namespace)
    node.wait_serving(probe)
    slow_ros = Ros()
    try:
        slow = rclpy.create_node('slow', namespace=namespace, context=slow_ros.context)
        slow_ros.add(slow)
        slow_count = []

        def crawl(_):
            slow_count.append(1)
            time.sleep(0.02)            # 50 messages a second of 500
        slow.create_subscription(PoseStamped, 'pose', crawl, 10)
        poses = probe.listen(PoseStamped, 'pose')
        diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
        doomed = subprocess.Popen([sys.executable, '-c', SUBSCRIBER.format(namespace=namespace)],
                                  env=dict(os.environ), stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
        try:
            assert wait_until(lambda: probe.node.count_subscribers(f'{namespace}/pose') >= 3,
                              timeout=20.0)
            probe.publish('waypoints', _pose_array())
            time.sleep(1.0)
            doomed.kill()                   # gone without a goodbye: DDS still matches it
            doomed.wait(10)
            killed = time.monotonic_ns()
            assert wait_until(lambda: poses[-1][0] > killed + NS, timeout=10.0)
        finally:
            if doomed.poll() is None:
                doomed.kill()
        missed_ticks(header_stamps(poses), NS // 500)    # what came is on the grid
        assert slow_count                   # the slow one is served too, at its own pace
        values = diagnostics_of(diagnostics, _Named(f'{namespace}/orientation_planner'))
        ticks, missed = int(values['ticks_published']), int(values['ticks_missed'])
        assert missed <= MISSED_SHARE * ticks, (missed, ticks, node.output()[-3000:])
    finally:
        slow_ros.close()
