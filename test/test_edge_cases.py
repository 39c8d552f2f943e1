"""
Numerical edge cases, each with its documented outcome (docs/reliability.md, "Edge cases").

Antipodal consecutive waypoints, 180 degree turns between knots, knot times 1e-9 s apart,
plans of 1e6 s and of 1e-6 s, and waypoints that make the raw spline norm dip (a PlanningError
from the norm guard naming the waypoint). Each case runs through the planning core
(``validate_request`` and ``build_trajectory``); where the node adds rules of its own (duplicate
waypoints, ``max_knot_time``, stamps in ns, planning inside a callback), through a live node too.
"""

import collections
import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped
from hypothesis import given, settings, strategies as st
import numpy as np
from orientation_planner.ros import messages
from orientation_planner.core import quaternion as quat
from orientation_planner.errors import PlanningError
from orientation_planner.core.orientation import DEFAULT_MIN_NORM, QuaternionSpline
from orientation_planner.core.trajectory import Limits
from orientation_planner.core.waypoints import (build_trajectory, load_waypoint_file, PlanOptions,
                                                validate_request, WaypointRequest)
import pytest
from reliability_helpers import bounded_linspace, bounded_sampling, report_cases
from ros_fixtures import diagnostics_of, header_stamps, missed_ticks, wait_until

NS = messages.NS
CASES = collections.Counter()
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
HOLD = [0.0] * 6 + [1.0]
HALF_TURNS = {'x': np.array([0.0, 1.0, 0.0, 0.0]), 'y': np.array([0.0, 0.0, 1.0, 0.0]),
              'z': np.array([0.0, 0.0, 0.0, 1.0])}
METHODS = ('spline', 'point_to_point', 'slerp')


@pytest.fixture(scope='module', autouse=True)
def _report_cases(request, record_testsuite_property):
    """Print and record the number of hypothesis cases each test of this module tried."""
    yield
    report_cases(request, record_testsuite_property, 'test_edge_cases', CASES)


def plan(times, quats, positions=None, **options):
    """Validate and build; the trajectory."""
    times = np.asarray(times, dtype=float)
    if positions is None:
        positions = np.zeros((len(times), 3))
    request = validate_request(WaypointRequest(times, np.asarray(quats, dtype=float),
                                               np.asarray(positions, dtype=float),
                                               options=PlanOptions(**options)))
    return build_trajectory(request)


def angle_between(a, b):
    """Rotation angle between orientations a and b (..., 4) wxyz, rad (sign-blind)."""
    relative = quat.multiply(quat.conjugate(a), b)
    return 2.0 * np.arctan2(np.linalg.norm(relative[..., 1:], axis=-1), np.abs(relative[..., 0]))


def check_plan(trajectory, times, quats, count=4001):
    """Finite, unit, through every knot; return the dense sample."""
    sample = trajectory.sample(np.linspace(0.0, trajectory.duration, count))
    for name in ('p', 'v', 'a', 'q', 'omega', 'alpha'):
        assert np.all(np.isfinite(getattr(sample, name))), name
    np.testing.assert_allclose(np.linalg.norm(sample.q, axis=1), 1.0, atol=1e-12)
    knots = trajectory.sample(np.asarray(times, dtype=float) - times[0])
    assert np.all(angle_between(knots.q, np.asarray(quats)) < 1e-7)
    return sample


def turned(sample):
    """Total rotation angle swept by a dense sample, rad."""
    return float(np.sum(angle_between(sample.q[1:], sample.q[:-1])))


# --- antipodal consecutive waypoints -------------------------------------------------------------

def test_antipodal_waypoints_are_the_same_rotation_with_shortest_path():
    q = quat.from_rotvec([0.3, -0.2, 0.5])
    for method in METHODS:
        trajectory = plan([0.0, 1.0, 2.0], [q, -q, q], orientation_method=method)
        sample = check_plan(trajectory, [0.0, 1.0, 2.0], [q, -q, q])
        assert np.all(angle_between(sample.q, q) < 1e-12), method          # held, not turned
        assert np.abs(sample.omega).max() < 1e-12, method


@pytest.mark.parametrize('method, fragment', [
    ('spline', 'waypoint 0: the raw spline norm falls to 0 (below 0.1) between t = 0 s and '
     't = 1 s'),
    ('point_to_point', 'point-to-point: |xi0 + s (xif - xi0)| falls to 0 (below 0.1): the '
     'waypoints are (nearly) antipodal with shortest_path false')])
def test_antipodal_waypoints_without_shortest_path_are_refused(method, fragment):
    q = quat.from_rotvec([0.3, -0.2, 0.5])
    with pytest.raises(PlanningError) as caught:
        plan([0.0, 1.0], [q, -q], orientation_method=method, shortest_path=False)
    assert fragment in str(caught.value)


def test_antipodal_waypoints_without_shortest_path_slerp_turns_a_full_circle():
    q = quat.from_rotvec([0.3, -0.2, 0.5])
    trajectory = plan([0.0, 1.0], [q, -q], orientation_method='slerp', shortest_path=False)
    sample = check_plan(trajectory, [0.0, 1.0], [q, -q])
    assert turned(sample) == pytest.approx(2.0 * math.pi, rel=1e-6)
    np.testing.assert_allclose(np.linalg.norm(sample.omega, axis=1), 2.0 * math.pi, rtol=1e-9)


# --- 180 degree turns between knots --------------------------------------------------------------

@pytest.mark.parametrize('method', METHODS)
def test_half_turns_between_knots(method):
    # identity -> 180 about x -> 180 about y after that -> identity: every step is exactly half
    # a turn (dot products 0), where the short way is a tie and no sign is flipped.
    quats = [IDENTITY, HALF_TURNS['x'], quat.multiply(HALF_TURNS['y'], HALF_TURNS['x']),
             IDENTITY]
    times = [0.0, 1.0, 2.0, 3.0]
    trajectory = plan(times, quats, orientation_method=method)
    sample = check_plan(trajectory, times, quats)
    for k in range(3):                          # each segment turns pi (the spline a bit more)
        part = trajectory.sample(np.linspace(times[k], times[k + 1], 4001)).q
        swept = float(np.sum(angle_between(part[1:], part[:-1])))
        assert math.pi - 1e-6 <= swept <= 1.5 * math.pi, (method, k, swept)
    assert np.linalg.norm(sample.omega, axis=1).max() < 2.5 * math.pi


@pytest.mark.parametrize('method', METHODS)
@pytest.mark.parametrize('tilt', [-1e-12, 1e-12])
def test_nearly_half_turns_pick_a_side_and_stay_continuous(method, tilt):
    # A hair either side of 180 degrees: shortest_path picks the other direction for the other
    # sign; either way the motion passes the knots and has no jump between samples.
    end = quat.normalize(HALF_TURNS['z'] + tilt * IDENTITY)
    times = [0.0, 1.0]
    sample = check_plan(plan(times, [IDENTITY, end], orientation_method=method), times,
                        [IDENTITY, end])
    step = angle_between(sample.q[1:], sample.q[:-1])
    dt = np.diff(sample.t)
    speed = np.maximum(np.linalg.norm(sample.omega[1:], axis=1),
                       np.linalg.norm(sample.omega[:-1], axis=1))
    assert np.all(step <= 1.01 * speed * dt + 1e-12)
    assert turned(sample) == pytest.approx(math.pi, abs=1e-6)
    direction = np.sign(sample.omega[len(sample) // 2, 2])
    assert direction == (1.0 if tilt > 0 else -1.0)


# --- near-duplicate knot times -------------------------------------------------------------------

Q1 = quat.from_rotvec([0.0, 0.0, 0.5])
NEAR = [0.0, 1.0, 1.0 + 1e-9, 2.0]


@pytest.mark.parametrize('method', METHODS)
def test_near_duplicate_knots_with_the_same_pose_plan_smoothly(method):
    quats = [IDENTITY, Q1, Q1, IDENTITY]
    positions = [[0, 0, 0], [1, 0, 0], [1, 0, 0], [0, 0, 0]]
    sample = check_plan(plan(NEAR, quats, positions, orientation_method=method), NEAR, quats)
    assert np.linalg.norm(sample.omega, axis=1).max() < 2.0
    assert np.linalg.norm(sample.v, axis=1).max() < 3.0


def test_near_duplicate_knots_with_a_small_step_plan_with_a_spike():
    # 1e-4 rad in 1e-9 s: the spline passes both knots at ~1e5 rad/s (all finite); limits tame it.
    quats = [IDENTITY, Q1, quat.from_rotvec([0.0, 0.0, 0.5001]), IDENTITY]
    sample = check_plan(plan(NEAR, quats), NEAR, quats, count=20001)
    peak = float(np.linalg.norm(sample.omega, axis=1).max())
    assert 1e4 < peak < 1e6
    limited = plan(NEAR, quats, limits=Limits(max_angular_velocity=1.0))
    assert limited.time_scale > 1e4
    dense = limited.sample(np.linspace(0.0, limited.duration, 200001))
    assert np.linalg.norm(dense.omega, axis=1).max() <= 1.0


def test_near_duplicate_knots_with_a_big_step_are_refused_by_the_norm_guard():
    quats = [IDENTITY, Q1, quat.from_rotvec([0.0, 0.0, 1.5]), IDENTITY]
    with pytest.raises(PlanningError, match=r'^waypoint 2: the raw spline norm falls to 0 '):
        plan(NEAR, quats)
    sample = check_plan(plan(NEAR, quats, orientation_method='point_to_point'), NEAR, quats)
    assert np.all(np.isfinite(sample.omega))    # point to point: rest at every knot


def test_knot_times_closer_than_the_square_root_of_the_smallest_double():
    # h = 1e-300: h * h underflows to 0 in the spline coefficients, which become inf and NaN.
    times = [0.0, 1e-300]
    try:
        trajectory = plan(times, [IDENTITY, IDENTITY])
    except PlanningError as error:
        assert 'waypoint 1' in str(error)
        return
    check_plan(trajectory, times, [IDENTITY, IDENTITY])


# --- extremely long and short durations ----------------------------------------------------------

def test_a_million_second_plan():
    times = [0.0, 5e5, 1e6]
    quats = [IDENTITY, Q1, HALF_TURNS['z']]
    positions = [[0, 0, 0], [1, 0, 0], [2, 0, 0]]
    trajectory = plan(times, quats, positions)
    sample = check_plan(trajectory, times, quats)
    assert np.linalg.norm(sample.omega, axis=1).max() < 1e-5
    ticks = trajectory.sample(5e5 + np.arange(5) * 1e-3)    # 1 kHz ticks still resolve
    assert np.all(np.diff(ticks.p[:, 0]) > 0)


def test_a_million_second_plan_with_limits_is_bounded_work():
    # Time scaling samples the plan at 1 kHz to find its peaks: 1e9 samples (tens of GB) for
    # 1e6 s. The guard turns that into a failure before anything is allocated.
    with bounded_linspace():
        trajectory = plan([0.0, 1e6], [IDENTITY, Q1], limits=Limits(max_angular_velocity=1e-7))
    assert trajectory.time_scale > 1.0


def test_a_microsecond_plan():
    times = [0.0, 5e-7, 1e-6]
    quats = [IDENTITY, Q1, quat.from_rotvec([0.0, 0.4, 0.5])]
    sample = check_plan(plan(times, quats), times, quats)
    peak = float(np.linalg.norm(sample.omega, axis=1).max())
    assert 1e5 < peak < 1e7                     # about 1.5 * angle / 1e-6 s, finite


@pytest.mark.parametrize('limit', [1e-300, 1e-200])
def test_extreme_limits_plan_or_refuse(limit):
    # A limit far below the plan's peak scales time by peak / limit: 1e300 s overflows.
    try:
        trajectory = plan([0.0, 1.0], [IDENTITY, Q1], limits=Limits(max_angular_velocity=limit))
    except PlanningError as error:
        assert 'limits' in str(error)
        return
    check_plan(trajectory, [0.0, 1.0], [IDENTITY, Q1], count=11)


# --- the raw spline norm dips --------------------------------------------------------------------

DIPS = [   # times, rotation vectors, shortest_path, the waypoint the error must name
    ([0.0, 1.0, 2.0], [[0, 0, 0], [0, 0, 6.0], [0, 0, 0]], False, 0),
    ([0.0, 0.02, 3.02, 6.02, 6.12], [[1.0, 0, -1.5], [1.6, -2.3, -0.6], [-0.2, 1.8, -1.0],
                                     [-2.1, 0.7, -2.8], [2.0, -1.0, 2.8]], True, 2),
    (NEAR, [[0, 0, 0], [0, 0, 0.5], [0, 0, 1.5], [0, 0, 0]], True, 2),
]


@pytest.mark.parametrize('times, rotvecs, shortest, waypoint', DIPS)
def test_a_norm_dip_names_the_waypoint(times, rotvecs, shortest, waypoint):
    quats = quat.from_rotvec(np.array(rotvecs, dtype=float))
    with pytest.raises(PlanningError) as caught:
        plan(times, quats, shortest_path=shortest)
    message = str(caught.value)
    assert message.startswith(f'waypoint {waypoint}: the raw spline norm falls to '), message
    assert f'between t = {times[waypoint]:g} s and t = {times[waypoint + 1]:g} s' in message
    assert float(message.split('falls to ')[1].split()[0]) < DEFAULT_MIN_NORM


def test_a_norm_dip_in_a_file_names_the_waypoint_when_planned(tmp_path):
    path = tmp_path / 'dip.yaml'
    path.write_text('orientation: {shortest_path: false}\nposition: {path: hold}\nwaypoints:\n'
                    '  - {t: 0, orientation: {rpy: [0, 0, 0]}}\n'
                    '  - {t: 1, orientation: {wxyz: [-0.99, 0, 0, 0.14107]}}\n')
    request = load_waypoint_file(path)         # loading checks the waypoints one by one
    with pytest.raises(PlanningError, match=r'^waypoint 0: the raw spline norm falls to 0\.07'):
        build_trajectory(request)               # planning finds the dip (the file is not named)


@settings(max_examples=150, deadline=None, database=None)
@given(st.lists(st.tuples(st.floats(1e-3, 2.0),
                          st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3)),
                min_size=2, max_size=6), st.booleans())
def test_every_accepted_spline_keeps_its_raw_norm_above_the_guard(knots, shortest):
    CASES['norm_guard'] += 1
    times = np.cumsum([0.0] + [step for step, _ in knots[1:]])
    quats = quat.from_rotvec(np.array([rotvec for _, rotvec in knots]))
    try:
        spline = QuaternionSpline(times, quats, shortest_path=shortest)
    except PlanningError as error:
        CASES['norm_guard_refused'] += 1
        assert 'the raw spline norm falls to' in str(error)
        return
    dense = np.linspace(0.0, times[-1], 2001)
    raw = np.linalg.norm(spline.raw(dense)[0], axis=1)
    assert raw.min() >= DEFAULT_MIN_NORM * (1 - 1e-9)
    assert spline.min_raw_norm <= raw.min() + 1e-12


# --- the same cases in a live node ---------------------------------------------------------------

def _diagnostics(log, planner, **expected):
    def matching():
        values = diagnostics_of(log, planner)
        if values and all(values.get(k) == v for k, v in expected.items()):
            return values
        return None
    values = wait_until(matching, timeout=30.0)
    assert values, f'no diagnostics with {expected}; last: {diagnostics_of(log, planner)}'
    return values


def _path(stamps_ns, positions, quats):
    return messages.path_message('', 0, messages.stamped_poses('', np.asarray(stamps_ns),
                                                               positions, quats))


def _edge_planner(ros, namespace, initial=HOLD):
    planner = ros.planner(namespace, rate_hz=100.0, initial_pose=list(initial))
    probe = ros.probe(namespace)
    logs = (probe.listen(PoseStamped, 'pose'), probe.listen(TwistStamped, 'twist'),
            probe.listen(DiagnosticArray, '/diagnostics'))
    return planner, probe, logs


@pytest.mark.ros
def test_node_names_the_waypoint_of_a_norm_dip(ros):
    times, rotvecs, _, waypoint = DIPS[1]
    dip = quat.from_rotvec(np.array(rotvecs, dtype=float))
    initial = [0.0, 0.0, 0.0, *quat.to_xyzw(dip[0])]     # replans start from here: waypoint 0
    planner, probe, (_, _, diagnostics) = _edge_planner(ros, '/edge_dip', initial)
    stamps = np.round(np.array(times) * NS).astype(np.int64)
    probe.publish('waypoint_path', _path(stamps, np.zeros((5, 3)), dip))
    values = _diagnostics(diagnostics, planner, inputs_rejected='1')
    assert values['level'] == DiagnosticStatus.ERROR
    assert f'waypoint {waypoint}: the raw spline norm falls to' in values['message']


@pytest.mark.ros
@pytest.mark.parametrize('first', [NS // 10, NS // 5, NS], ids=['at-0.1s', 'at-0.2s', 'at-1s'])
def test_node_plans_knot_stamps_one_nanosecond_apart(ros, first):
    # The smallest step a stamp can take, with the same pose at both knots: not a duplicate
    # (the stamps differ) and not below the smallest knot step (1e-9 s), wherever it falls.
    planner, probe, _ = _edge_planner(ros, f'/edge_ns_{first}')
    q = np.array([IDENTITY, Q1, Q1, IDENTITY])
    probe.publish('waypoint_path', _path([0, first, first + 1, first + NS // 5],
                                         np.zeros((4, 3)), q))
    assert wait_until(lambda: planner._counts.inputs_accepted
                      + planner._counts.inputs_rejected == 1)
    assert planner._counts.inputs_accepted == 1, planner._rejection


@pytest.mark.ros
def test_node_refuses_a_million_second_plan_by_max_knot_time(ros):
    planner, probe, (_, _, diagnostics) = _edge_planner(ros, '/edge_long')
    probe.publish('waypoint_path', _path([0, 10 ** 6 * NS], np.zeros((2, 3)),
                                         np.array([IDENTITY, Q1])))
    values = _diagnostics(diagnostics, planner, inputs_rejected='1')
    assert 'waypoint 1: t = 1e+06 s exceeds max_knot_time = 3600 s' in values['message']


@pytest.mark.ros
def test_node_serves_a_microsecond_plan_as_its_end_pose(ros):
    # 1 us, shorter than a tick: the tick at the start is the commanded state (waypoint 0 of a
    # continuous replan); every later one is past the end: the end pose, at rest.
    planner, probe, (poses, twists, diagnostics) = _edge_planner(ros, '/edge_short')
    end = quat.from_rotvec([0.0, 0.4, 0.5])
    positions = np.array([[0, 0, 0], [0, 0, 0], [0.1, 0, 0]])
    probe.publish('waypoint_path', _path([0, 500, 1000], positions, np.array([IDENTITY, Q1, end])))
    values = _diagnostics(diagnostics, planner, inputs_accepted='1', plan_duration='1e-06')
    begin = int(values['plan_start'].replace('.', ''))
    assert wait_until(lambda: header_stamps(poses)[-1] > begin + 5 * NS // 100)
    after = [m.pose for s, (_, m) in zip(header_stamps(poses), poses) if s > begin]
    assert after
    for pose in after:
        o = pose.orientation
        assert angle_between(np.array([o.w, o.x, o.y, o.z]), end) < 1e-9
        assert pose.position.x == pytest.approx(0.1)
    twist_after = [m for s, (_, m) in zip(header_stamps(twists), twists) if s > begin]
    assert twist_after and all(m.twist.angular.x == m.twist.angular.y == m.twist.angular.z == 0
                               for m in twist_after)


@pytest.mark.ros
def test_a_long_plan_with_limits_does_not_stall_the_timer(ros):
    # 3600 s is within max_knot_time; with a limit, finding the plan's peaks sampled it at 1 kHz
    # (3.6e6 samples at once) inside the subscription callback, which stopped the timer for
    # seconds. The work is bounded by the input (bounded_sampling fails it otherwise), and the
    # ticks go on: on the grid, every tick absent counted missed.
    planner = ros.planner('/long', rate_hz=100.0, segment_duration=3600.0,
                          initial_pose=[0.0] * 6 + [1.0], limits__max_angular_velocity=1.0)
    probe = ros.probe('/long')
    poses = probe.listen(PoseStamped, 'pose')
    counts = planner._counts
    assert wait_until(lambda: len(poses) >= 20, timeout=30.0)
    with bounded_sampling():
        probe.publish('waypoints', messages.pose_array_message('', np.zeros((2, 3)),
                                                               np.array([IDENTITY, Q1])))
        assert wait_until(lambda: counts.inputs_accepted + counts.inputs_rejected == 1,
                          timeout=60.0)
    assert counts.inputs_accepted == 1, planner._rejection
    ticks = counts.ticks_published
    assert wait_until(lambda: counts.ticks_published >= ticks + 20, timeout=30.0)
    received = len(poses)
    assert wait_until(lambda: len(poses) >= received + 20, timeout=30.0)
    assert missed_ticks(header_stamps(poses), NS // 100) <= counts.ticks_missed
