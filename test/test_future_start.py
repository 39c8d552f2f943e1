"""
Inputs stamped to start in the future, over real DDS on loopback (issue 16, part 1).

With ``replan: continuous`` and a plan served (held or moving), the new plan takes over at the
next tick from the commanded state and reaches every waypoint, the first one included, at its
own stamp; a replaced waypoint 0 far from the commanded pose is warned about. With ``replan:
restart`` the node holds what it had until waypoint 0's stamp. Every run's bag verifies.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
import numpy as np
from orientation_planner.bag.reader import read_log
from orientation_planner.core import quaternion as quat
from orientation_planner.ros import messages
from orientation_planner.ros.log_messages import logged_sample
from orientation_planner.verification import verify_log
import pytest
from ros_fixtures import diagnostics_of, missed_ticks, wait_until
from scipy.spatial.transform import Rotation

pytestmark = pytest.mark.ros

NS = messages.NS
RATE_HZ = 100.0
PERIOD = NS // 100
# Waypoint 0 this far after the input is sent: seconds, still ahead when a loaded host plans it.
LEAD = 3 * NS
INITIAL = [0.2, 0.1, 0.0, 0.0, 0.0, 0.0, 1.0]      # held: x y z qx qy qz qw
POSITIONS = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0], [0.5, 0.4, 0.2]])
ORIENTATIONS = quat.from_rotvec([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [0.1, 0.6, 1.0]])
# Plan B: its waypoint 0 is 0.95 rad and 0.3 m from the held pose.
B_POSITIONS = np.array([[0.4, -0.1, 0.2], [0.0, -0.4, 0.3], [-0.3, -0.2, 0.0]])
B_ORIENTATIONS = quat.from_rotvec([[0.9, 0.1, -0.3], [-0.5, 0.2, 0.2], [0.0, -0.7, 0.4]])
B_TIMES = np.array([0, 250, 500]) * 1_000_000       # ns from waypoint 0 (segment_duration)


def _angles(a, b):
    """Rotation angles between orientations a and b (n, 4) wxyz, by scipy's Rotation."""
    return (Rotation.from_quat(quat.to_xyzw(a)).inv() * Rotation.from_quat(
        quat.to_xyzw(b))).magnitude()


def _plan_b(topic, first_ns):
    """Plan B as ``topic`` takes it, waypoint 0 stamped ``first_ns``: (message, stamps ns)."""
    stamps = first_ns + B_TIMES
    if topic == 'waypoint_path':
        return messages.path_message('', 0, messages.stamped_poses(
            '', stamps, B_POSITIONS, B_ORIENTATIONS)), stamps
    return messages.pose_array_message('', B_POSITIONS, B_ORIENTATIONS, first_ns), stamps


def _future_start_run(ros, tmp_path, namespace, topic, moving, **parameters):
    """
    Send plan B stamped LEAD ahead (on a tick) while the node holds or moves; return its record.

    Holding: initial_pose. Moving: plan A, a 3 s Path, 0.2 s under way. Returns (the planner,
    the bag, waypoint stamps ns, plan B as served).
    """
    held = {} if moving else {'initial_pose': INITIAL}
    planner = ros.planner(namespace, rate_hz=RATE_HZ, segment_duration=0.25, record=True,
                          record_dir=str(tmp_path), **held, **parameters)
    probe = ros.probe(namespace)
    poses = probe.listen(PoseStamped, 'pose')
    if moving:
        probe.publish('waypoint_path', messages.path_message('', 0, messages.stamped_poses(
            '', np.array([0, 1500, 3000]) * 1_000_000, POSITIONS, ORIENTATIONS)))
        assert wait_until(lambda: planner._counts.inputs_accepted == 1, timeout=30.0)
    assert wait_until(lambda: len(poses) >= 20, timeout=30.0)
    grid = planner._ticker.grid
    first = grid.stamp(grid.first_at(probe.now_ns() + LEAD))   # on a tick, to be seen there
    message, stamps = _plan_b(topic, first)
    probe.publish(topic, message)
    assert wait_until(lambda: planner._counts.inputs_accepted == 1 + moving
                      and planner._ticker.served.source == topic
                      and planner._ticker.served.figures.continuity is not None, timeout=60.0)
    plan_b = planner._ticker.served
    assert wait_until(lambda: planner._counts.ticks_published > 0 and poses and messages.to_ns(
        poses[-1][1].header.stamp) > stamps[-1] + 5 * PERIOD, timeout=60.0)
    ros.remove(planner)
    bag, = tmp_path.iterdir()
    return planner, bag, stamps, plan_b


def _published(bag, planner, stamps):
    """
    Return the logged ticks (TrajectorySample, stamps ns), having checked plan B's waypoints.

    Each waypoint is published at its stamp within 1e-9 m and 1e-6 rad; its tick may be absent
    only if the node counted ticks missed.
    """
    log = read_log(bag)
    sample = logged_sample(log)
    first_stamp = min(m.publish_time for m in log.on('pose'))
    published = first_stamp + np.round(sample.t * NS).astype(np.int64)
    missed = missed_ticks(published, PERIOD)
    assert missed <= planner._counts.ticks_missed
    seen = np.isin(stamps, published)
    assert np.all(seen) or missed > 0
    at = np.searchsorted(published, stamps[seen])
    np.testing.assert_allclose(sample.p[at], B_POSITIONS[seen], rtol=0, atol=1e-9)
    assert np.all(_angles(sample.q[at], B_ORIENTATIONS[seen]) < 1e-6)
    return sample, published


@pytest.mark.parametrize('moving', [False, True], ids=['holding', 'moving'])
@pytest.mark.parametrize('topic', ['waypoint_path', 'waypoints'])
def test_a_future_start_reaches_every_waypoint_at_its_stamp(ros, tmp_path, topic, moving):
    planner, bag, stamps, plan_b = _future_start_run(
        ros, tmp_path, f'/future_{topic}_{int(moving)}', topic, moving)
    # It took over at once, from the commanded state (a knot before waypoint 0)...
    assert plan_b.start_ns <= stamps[0] - PERIOD and plan_b.start_offset is None
    assert len(plan_b.trajectory.knot_times) == 4
    continuity = plan_b.figures.continuity
    assert continuity.position < 1e-9 and continuity.velocity < 1e-9
    assert continuity.orientation < 1e-6 and continuity.omega < 1e-6
    # ... and its plan reaches each waypoint at its stamp.
    planned = plan_b.trajectory.sample((stamps - plan_b.start_ns) / NS)
    np.testing.assert_allclose(planned.p, B_POSITIONS, rtol=0, atol=1e-9)
    assert np.all(_angles(planned.q, B_ORIENTATIONS) < 1e-6)

    sample, published = _published(bag, planner, stamps)
    switch = int(np.searchsorted(published, plan_b.start_ns))   # B's first tick out: its start
    assert (published[switch] - plan_b.start_ns) // PERIOD <= planner._counts.ticks_missed
    if moving:                                  # it switched while moving, and kept on
        assert np.linalg.norm(sample.v[switch]) > 0.01
    # No jump anywhere: each tick moves by what its velocities allow (one tick of motion).
    dt = np.diff(published) / NS

    def bound(rate):
        speed = np.linalg.norm(rate, axis=1)
        return 1.5 * np.maximum(speed[1:], speed[:-1]) * dt + 1e-9

    assert np.all(np.linalg.norm(np.diff(sample.p, axis=0), axis=1) <= bound(sample.v))
    assert np.all(_angles(sample.q[1:], sample.q[:-1]) <= bound(sample.omega) + 1e-6)
    assert np.all(np.linalg.norm(np.diff(sample.v, axis=0), axis=1) <= bound(sample.a))
    assert np.all(np.linalg.norm(np.diff(sample.omega, axis=0), axis=1)
                  <= bound(sample.alpha))

    report = verify_log(bag)                    # verify plans it again by the same rule
    assert report.position_error < 1e-9 and report.orientation_error < 1e-9, report.lines


def test_a_restart_stamped_in_the_future_holds_until_waypoint_0s_stamp(ros, tmp_path):
    planner, bag, stamps, plan_b = _future_start_run(ros, tmp_path, '/future_restart',
                                                     'waypoints', False, replan='restart')
    assert plan_b.start_ns == stamps[0] and plan_b.start_offset is None
    sample, published = _published(bag, planner, stamps)    # waypoint 0 too, at its stamp
    held = published < stamps[0]                # until then it held what it had
    assert np.count_nonzero(held) >= 20
    np.testing.assert_allclose(sample.p[held], np.tile(INITIAL[:3], (held.sum(), 1)),
                               rtol=0, atol=1e-12)
    assert np.all(_angles(sample.q[held], quat.from_xyzw(INITIAL[3:])[None]) < 1e-12)
    report = verify_log(bag)
    assert report.position_error < 1e-9 and report.orientation_error < 1e-9, report.lines


def test_a_replaced_waypoint_0_far_from_the_commanded_pose_is_warned_about(ros, capfd):
    planner = ros.planner('/far', rate_hz=RATE_HZ, segment_duration=0.25,
                          initial_pose=INITIAL)
    probe = ros.probe('/far')
    diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
    capfd.readouterr()
    probe.publish('waypoints', _plan_b('waypoints', 0)[0])       # stamp 0: at the next tick

    def status(accepted, warned):
        values = diagnostics_of(diagnostics, planner)
        return (values and values.get('inputs_accepted') == accepted
                and ('waypoint 0 was' in values['message']) == warned and values)
    values = wait_until(lambda: status('1', True), timeout=30.0)
    assert values, diagnostics_of(diagnostics, planner)
    assert values['level'] == DiagnosticStatus.WARN
    expected = _angles(quat.from_xyzw(INITIAL[3:])[None], B_ORIENTATIONS[:1])[0]
    assert float(values['start_offset_orientation']) == pytest.approx(expected, rel=1e-6)
    assert float(values['start_offset_position']) == pytest.approx(
        np.linalg.norm(B_POSITIONS[0] - INITIAL[:3]), rel=1e-6)
    assert wait_until(lambda: 'waypoint 0 was' in capfd.readouterr().err,   # the log line
                      timeout=30.0)
    # The plan was taken all the same: it ends at its last waypoint. Sent again from there,
    # waypoint 0 is where the robot is and the warning is gone.
    plan = planner._ticker.served
    assert wait_until(lambda: probe.now_ns() > plan.end_ns + 3 * PERIOD
                      and planner._ticker.state.value == 'holding', timeout=30.0)
    again = messages.pose_array_message('', B_POSITIONS[::-1], B_ORIENTATIONS[::-1], 0)
    probe.publish('waypoints', again)
    values = wait_until(lambda: status('2', False), timeout=30.0)
    assert values, diagnostics_of(diagnostics, planner)
    assert float(values['start_offset_orientation']) < 1e-6
    assert float(values['start_offset_position']) < 1e-9
