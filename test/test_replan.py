"""The replanning rule the node and ``verify`` share: start instant, start state, knots."""

import subprocess
import sys

import numpy as np
from orientation_planner.core import quaternion as quat
from orientation_planner.core.config import DEFAULTS, make_config
from orientation_planner.core.replan import Hold, initial_hold, NS, plan_input, Waypoints
from orientation_planner.errors import PlanningError
import pytest

POSITIONS = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0], [0.5, 0.4, 0.2]])
ORIENTATIONS = quat.from_rotvec([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [0.1, 0.6, 1.0]])
NOW = 100 * NS


def _config(**changes):
    return make_config({**DEFAULTS, **changes})


def _pose_array(stamp_ns=0, positions=POSITIONS):
    return Waypoints(stamp_ns, '', positions, ORIENTATIONS)


def test_the_core_rule_loads_no_rclpy():
    code = ('import sys, orientation_planner.core.replan\n'
            'print(any(name.split(".")[0] in ("rclpy", "mcap") for name in sys.modules))')
    run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60, check=True)
    assert run.stdout.strip() == 'False'


def test_the_initial_pose_is_held_at_rest():
    assert initial_hold(_config()) is None
    hold = initial_hold(_config(initial_pose=[0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 2.0]))
    assert isinstance(hold, Hold) and hold.duration == 0.0 and hold.knot_times is None
    sample = hold.sample([-1.0, 0.0, 5.0])
    np.testing.assert_array_equal(sample.p, np.tile([0.1, 0.2, 0.3], (3, 1)))
    np.testing.assert_array_equal(sample.q, np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)))
    assert not np.any(np.hstack([sample.v, sample.a, sample.omega, sample.alpha]))


def test_a_pose_array_starts_at_the_next_tick_or_its_later_stamp():
    config = _config(segment_duration=0.5)
    now = plan_input(config, _pose_array(), NOW, NOW + 7, None)
    assert now.start_ns == NOW + 7 and now.trajectory.duration == 1.0 and now.note == ''
    later = plan_input(config, _pose_array(NOW + NS), NOW, NOW + 7, None)
    assert later.start_ns == NOW + NS
    past = plan_input(config, _pose_array(NOW - NS), NOW, NOW + 7, None)
    assert past.start_ns == NOW + 7 and 'in the past: starting now' in past.note


def test_a_continuing_plan_starts_from_the_commanded_state_and_a_restart_does_not():
    served = plan_input(_config(), _pose_array(), NOW, NOW, None).trajectory
    asked = []

    def commanded(stamp_ns):
        asked.append(stamp_ns)
        return served.sample([(stamp_ns - NOW) / NS]).state(0)
    other = POSITIONS[::-1].copy()
    continuing = plan_input(_config(), _pose_array(positions=other), NOW, NOW + NS // 2,
                            commanded)
    assert asked == [NOW + NS // 2]
    np.testing.assert_allclose(continuing.trajectory.sample([0.0]).p[0],
                               served.sample([0.5]).p[0], atol=1e-12)
    assert continuing.start_state is not None
    restart = plan_input(_config(replan='restart'), _pose_array(positions=other), NOW,
                         NOW + NS // 2, commanded)
    assert asked == [NOW + NS // 2] and restart.start_state is None
    np.testing.assert_allclose(restart.trajectory.sample([0.0]).p[0], other[0], atol=1e-12)


def test_duplicates_and_other_frames_are_named():
    with pytest.raises(PlanningError, match='waypoint 2: duplicates waypoint 1'):
        plan_input(_config(), Waypoints(0, '', POSITIONS[[0, 1, 1]], ORIENTATIONS[[0, 1, 1]]),
                   NOW, NOW, None)
    with pytest.raises(PlanningError, match="'map' is not the planner frame 'world'"):
        plan_input(_config(), Waypoints(0, 'map', POSITIONS, ORIENTATIONS), NOW, NOW, None)


PERIOD = NS // 100                  # the tick period at rate_hz 100 (DEFAULTS)
SWITCH = NOW + NS // 2              # the first tick a continuing plan can start at (S)
OTHER = POSITIONS[::-1] + [0.1, 0.0, -0.2]
OTHER_ORIENTATIONS = quat.from_rotvec([[0.9, 0.1, -0.3], [-0.5, 0.2, 0.2], [0.0, -0.7, 0.4]])


class _Served:
    """A plan served from NOW, moving at SWITCH; records the stamps its state is asked at."""

    def __init__(self):
        self.trajectory = plan_input(_config(), _pose_array(), NOW, NOW, None).trajectory
        self.asked = []

    def __call__(self, stamp_ns):
        self.asked.append(stamp_ns)
        return self.trajectory.sample([(stamp_ns - NOW) / NS]).state(0)


def _other_path(first_ns):
    stamps = first_ns + np.array([0, 400, 900]) * 1_000_000
    return Waypoints(0, '', OTHER, OTHER_ORIENTATIONS, stamps, ('', '', '')), stamps


def _other_pose_array(stamp_ns):
    return Waypoints(stamp_ns, '', OTHER, OTHER_ORIENTATIONS), stamp_ns + np.array(
        [0, 250, 500]) * 1_000_000         # segment_duration 0.25 s


def _other_trajectory(first_ns):
    """Make a MultiDOFJointTrajectory stamped 1 s before its waypoint 0 (its first tfs)."""
    return Waypoints(first_ns - NS, '', OTHER, OTHER_ORIENTATIONS, knot_times=np.array(
        [1.0, 1.4, 1.9])), first_ns + np.array([0, 400, 900]) * 1_000_000


def _angles(a, b):
    """Rotation angles between orientations a and b (n, 4) wxyz, by scipy's Rotation."""
    from scipy.spatial.transform import Rotation
    return (Rotation.from_quat(quat.to_xyzw(a)).inv() * Rotation.from_quat(
        quat.to_xyzw(b))).magnitude()


def _assert_waypoints_at_their_stamps(replan, stamps, first=0):
    """Waypoints ``first``.. of OTHER reached at their stamps (ns), 1e-9 m and 1e-6 rad."""
    sample = replan.trajectory.sample((stamps[first:] - replan.start_ns) / NS)
    np.testing.assert_allclose(sample.p, OTHER[first:], rtol=0, atol=1e-9)
    assert np.all(_angles(sample.q, OTHER_ORIENTATIONS[first:]) < 1e-6)


def _assert_continues(replan, state):
    """Assert that the plan starts from the commanded ``state``: pose, velocity, omega."""
    start = replan.trajectory.sample([0.0]).state(0)
    np.testing.assert_allclose(start.position, state.position, rtol=0, atol=1e-12)
    np.testing.assert_allclose(start.velocity, state.velocity, rtol=0, atol=1e-9)
    np.testing.assert_allclose(start.omega, state.omega, rtol=0, atol=1e-9)
    assert _angles(start.orientation[None], state.orientation[None])[0] < 1e-9


@pytest.mark.parametrize('make', [_other_path, _other_pose_array, _other_trajectory])
def test_a_later_waypoint_0_gets_the_commanded_state_as_a_knot_before_it(make):
    config = _config(segment_duration=0.25)
    for lead in (NS // 2, PERIOD):      # well after the switch, and one tick period after it
        served = _Served()
        waypoints, stamps = make(SWITCH + lead)
        replan = plan_input(config, waypoints, NOW, SWITCH, served)
        assert served.asked == [SWITCH] and replan.start_ns == SWITCH   # it takes over now
        state = served(SWITCH)
        assert np.linalg.norm(state.velocity) > 0.1 and np.linalg.norm(state.omega) > 0.1
        _assert_continues(replan, state)
        _assert_waypoints_at_their_stamps(replan, stamps)
        np.testing.assert_allclose(replan.trajectory.knot_times, np.concatenate(
            [[0.0], (stamps - SWITCH) / NS]), rtol=0, atol=1e-15)
        assert replan.start_offset is None and 'waypoint 0 at its stamp in' in replan.note


@pytest.mark.parametrize('make', [_other_path, _other_pose_array, _other_trajectory])
def test_a_waypoint_0_at_the_switch_is_replaced_by_the_commanded_state(make):
    config = _config(segment_duration=0.25)
    # At the switch, less than a tick period after it, and before it (late: starting now).
    for first, start in ((SWITCH, SWITCH), (SWITCH + PERIOD - 1, SWITCH + PERIOD - 1),
                         (SWITCH - PERIOD, SWITCH)):
        served = _Served()
        waypoints, stamps = make(first)
        replan = plan_input(config, waypoints, NOW, SWITCH, served)
        assert replan.start_ns == start and served.asked == [start]
        _assert_continues(replan, served(start))
        stamps = stamps + (start - first)       # a late plan keeps its knot intervals
        _assert_waypoints_at_their_stamps(replan, stamps, first=1)
        assert len(replan.trajectory.knot_times) == 3
        state = served(start)
        offset = replan.start_offset
        assert offset.position == pytest.approx(np.linalg.norm(OTHER[0] - state.position),
                                                rel=1e-12)
        assert offset.orientation == pytest.approx(_angles(
            OTHER_ORIENTATIONS[:1], state.orientation[None])[0], rel=1e-9)


@pytest.mark.parametrize('make', [_other_path, _other_pose_array, _other_trajectory])
def test_nothing_served_or_a_restart_starts_at_waypoint_0s_own_stamp(make):
    config = _config(segment_duration=0.25)
    for config, commanded in ((config, None), (_config(segment_duration=0.25,
                                                       replan='restart'), _Served())):
        waypoints, stamps = make(SWITCH + NS // 2)
        replan = plan_input(config, waypoints, NOW, SWITCH, commanded)
        assert replan.start_ns == stamps[0] and replan.start_state is None
        assert replan.start_offset is None and (commanded is None or commanded.asked == [])
        _assert_waypoints_at_their_stamps(replan, stamps)


def test_a_replaced_waypoint_0_far_from_the_commanded_pose_is_flagged():
    served = _Served()
    state = served(SWITCH)
    far = plan_input(_config(), _other_pose_array(0)[0], NOW, SWITCH, served).start_offset
    assert far.far and far.orientation > 0.5 and far.position > 0.1
    assert (f'waypoint 0 was {far.position:.3g} m and {far.orientation:.3g} rad from the '
            'commanded pose' in far.describe())
    # Waypoint 0 where the robot is, but for 5 mm and 5 mrad: within the default tolerance.
    near = OTHER.copy()
    near[0] = state.position + [0.005, 0.0, 0.0]
    turned = OTHER_ORIENTATIONS.copy()
    turned[0] = quat.multiply(state.orientation, quat.from_rotvec([0.0, 0.005, 0.0]))
    close = plan_input(_config(), Waypoints(0, '', near, turned), NOW, SWITCH, served)
    assert not close.start_offset.far
    assert close.start_offset.position == pytest.approx(0.005, rel=1e-6)
    assert close.start_offset.orientation == pytest.approx(0.005, rel=1e-6)
    for tolerance in ({'start_tolerance.position': 0.004},
                      {'start_tolerance.orientation': 0.004}):
        stricter = plan_input(_config(**tolerance), Waypoints(0, '', near, turned), NOW, SWITCH,
                              served)
        assert stricter.start_offset.far
        np.testing.assert_array_equal(stricter.trajectory.sample([0.3]).p,
                                      close.trajectory.sample([0.3]).p)  # the same plan
    helix = plan_input(_config(position_path='helix'), _other_pose_array(0)[0], NOW, SWITCH,
                       served).start_offset
    assert helix.position is None and helix.far and ' m and ' not in helix.describe()


def _zero_stamped_trajectory(first_s):
    """Make a MultiDOFJointTrajectory stamped zero, time_from_start first_s + [0, 1, 2] s."""
    return Waypoints(0, '', OTHER, OTHER_ORIENTATIONS, knot_times=first_s + np.array(
        [0.0, 1.0, 2.0]))


def test_a_trajectory_stamped_zero_reaches_waypoint_0_its_first_time_from_start_after_s():
    stamps = SWITCH + NS + np.array([0, 1, 2]) * NS       # knots [1, 2, 3] s from S
    for config, commanded in ((_config(), None), (_config(replan='restart'), _Served())):
        replan = plan_input(config, _zero_stamped_trajectory(1.0), NOW, SWITCH, commanded)
        assert replan.start_ns == SWITCH + NS and replan.start_state is None
        assert replan.note == ''
        _assert_waypoints_at_their_stamps(replan, stamps)
        np.testing.assert_allclose(replan.trajectory.knot_times, [0.0, 1.0, 2.0], rtol=0,
                                   atol=1e-15)
    # A plan served: it takes over at S from the commanded state, a knot before waypoint 0.
    served = _Served()
    replan = plan_input(_config(), _zero_stamped_trajectory(1.0), NOW, SWITCH, served)
    assert replan.start_ns == SWITCH and served.asked == [SWITCH]
    _assert_continues(replan, served(SWITCH))
    _assert_waypoints_at_their_stamps(replan, stamps)
    np.testing.assert_allclose(replan.trajectory.knot_times, [0.0, 1.0, 2.0, 3.0], rtol=0,
                               atol=1e-15)
    assert replan.start_offset is None and 'waypoint 0 at its stamp in 1.000 s' in replan.note
    # time_from_start 0 first: waypoint 0 at S, replaced by the commanded state; no late note.
    at_s = plan_input(_config(), _zero_stamped_trajectory(0.0), NOW, SWITCH, _Served())
    assert at_s.start_ns == SWITCH and at_s.start_offset is not None and at_s.note == ''
    _assert_waypoints_at_their_stamps(at_s, stamps - NS, first=1)


def test_a_trajectorys_waypoint_0_further_than_max_start_delay_is_refused():
    late = _zero_stamped_trajectory(61.0)
    with pytest.raises(PlanningError, match='header.stamp \\+ time_from_start: start 61.5 s '
                       'in the future exceeds max_start_delay = 60 s'):
        plan_input(_config(), late, NOW, SWITCH, None)
    assert plan_input(_config(max_start_delay=62.0), late, NOW, SWITCH, None).start_ns == (
        SWITCH + 61 * NS)


def test_a_held_pose_is_sampled_into_rows_at_rest():
    """Hold.rows: the pose at every time, twist and accel zero (the node samples rows)."""
    hold = Hold(np.array([1.0, 2.0, 3.0]), quat.normalize(np.array([0.5, 0.5, -0.5, 0.5])))
    rows = hold.rows(np.array([0.0, 0.5, 7.0]))
    assert rows.shape == (3, 19)
    assert np.array_equal(rows[:, :7], np.tile([1.0, 2.0, 3.0, 0.5, 0.5, -0.5, 0.5], (3, 1)))
    assert not rows[:, 7:].any()
