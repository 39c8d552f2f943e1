"""
waypoint_trajectory in and planned_trajectory out (trajectory_msgs/MultiDOFJointTrajectory).

The CDR reading and packing against rclpy's, the end velocities the core plans, then the node
over real DDS on loopback: knots and end velocities served, planned_trajectory interpolated as a
controller would, the bad-input rules, the MCAP log, verify and replay.
"""

import io
import math

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped, PoseStamped, Transform, Twist, TwistStamped
from hypothesis import given, HealthCheck, settings, strategies as st
from mcap.reader import make_reader
import numpy as np
from orientation_planner.bag.reader import LogFiles, read_log
from orientation_planner.core import quaternion as quat
from orientation_planner.core.config import DEFAULTS, make_config
from orientation_planner.core.trajectory import Limits, TrajectorySample
from orientation_planner.core.waypoints import (build_trajectory, EndRates, PlanOptions,
                                                validate_request, WaypointRequest)
from orientation_planner.errors import PlanningError
from orientation_planner.ros import messages
from orientation_planner.ros.inputs import refusal
from orientation_planner.ros.node import LATCHED
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from ros_fixtures import diagnostics_of, header_stamps, RELIABLE, wait_until
from scipy.spatial.transform import Rotation
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

NS = messages.NS
RATE = 200.0
TICK = NS // 200
KNOTS = np.array([0.0, 0.4, 0.8, 1.2])           # s, on the 200 Hz grid
POSITIONS = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0], [0.5, 0.4, 0.2], [0.4, 0.6, 0.1]])
ORIENTATIONS = quat.from_rotvec([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [0.1, 0.6, 1.0],
                                 [-0.2, 0.4, 1.3]])
START = EndRates(np.array([0.2, 0.0, -0.1]), np.array([0.0, 0.5, 0.3]))
END = EndRates(np.array([0.1, 0.3, 0.0]), np.array([-0.4, 0.0, 0.2]))


def _twist(rates):
    twist = Twist()
    twist.linear.x, twist.linear.y, twist.linear.z = rates.velocity.tolist()
    twist.angular.x, twist.angular.y, twist.angular.z = rates.omega.tolist()
    return twist


def _trajectory_msg(times=KNOTS, positions=POSITIONS, orientations=ORIENTATIONS, start=None,
                    end=None, frame='', joints=('tool0',), stamp_ns=0):
    """Make a MultiDOFJointTrajectory, a transform a point; ``start``, ``end``: EndRates, None."""
    msg = MultiDOFJointTrajectory(joint_names=list(joints))
    msg.header.frame_id = frame
    msg.header.stamp = messages.to_stamp(stamp_ns)
    for k, (t, p, q) in enumerate(zip(times, positions, orientations)):
        transform = Transform()
        transform.translation.x, transform.translation.y, transform.translation.z = map(float, p)
        r = transform.rotation
        r.x, r.y, r.z, r.w = map(float, quat.to_xyzw(q))
        point = MultiDOFJointTrajectoryPoint(transforms=[transform])
        rates = start if k == 0 else end if k == len(times) - 1 else None
        if rates is not None:
            point.velocities = [_twist(rates)]
        sec, nanosec = divmod(round(t * NS), NS)
        point.time_from_start = Duration(sec=sec, nanosec=nanosec)
        msg.points.append(point)
    return msg


def _random_sample(m, seed=1):
    rng = np.random.default_rng(seed)
    q = quat.normalize(rng.normal(size=(m, 4)))
    return TrajectorySample(np.zeros(m), *(rng.normal(size=(m, 3)) for _ in range(3)), q,
                            *(rng.normal(size=(m, 3)) for _ in range(2)))


# --- messages ----------------------------------------------------------------------------------

@pytest.mark.parametrize('frame', ['', 'w', 'world', 'odom/base_link_long'])
@pytest.mark.parametrize('joint', ['', 'j', 'tool0'])
@pytest.mark.parametrize('m', [1, 2, 5])
def test_trajectory_cdr_is_the_message_rclpy_sends_and_reads_back(frame, joint, m):
    sample = _random_sample(m)
    offsets = np.arange(m) * 100_000_003 + 3
    data = messages.trajectory_cdr(frame, joint, 12 * NS + 5, offsets, sample)
    msg = deserialize_message(data, MultiDOFJointTrajectory)
    assert len(serialize_message(msg)) == len(data)     # rclpy's padding bytes are not zeroed
    assert msg.header.frame_id == frame and messages.to_ns(msg.header.stamp) == 12 * NS + 5
    assert msg.joint_names == [joint] and len(msg.points) == m
    for k, point in enumerate(msg.points):
        (transform,), (velocity,), (acceleration,) = (point.transforms, point.velocities,
                                                      point.accelerations)
        r = transform.rotation
        assert [r.x, r.y, r.z, r.w] == quat.to_xyzw(sample.q[k]).tolist()
        assert [velocity.angular.x, velocity.angular.y, velocity.angular.z] == (
            sample.omega[k].tolist())
        assert [acceleration.linear.x, acceleration.linear.y, acceleration.linear.z] == (
            sample.a[k].tolist())
        assert messages.to_ns(point.time_from_start) == offsets[k]
    for source in (data, msg):
        read = messages.read_trajectory(source)
        np.testing.assert_array_equal(read.positions, sample.p)
        np.testing.assert_array_equal(read.orientations, sample.q)
        np.testing.assert_array_equal(read.knot_times, offsets / NS)
        np.testing.assert_array_equal(read.start_rates.velocity, sample.v[0])
        np.testing.assert_array_equal(read.end_rates.omega, sample.omega[-1])
    extent = messages.input_extent(data, messages.InputKind.TRAJECTORY)
    assert extent == messages.InputExtent(len(data), m, 1)
    largest = messages.largest_input(m, max(len(frame), len(joint)), messages.InputKind.TRAJECTORY)
    assert len(data) <= largest <= len(data) + 32, (len(data), largest)


def test_a_trajectory_without_velocities_is_at_rest_at_both_ends():
    read = messages.read_trajectory(serialize_message(_trajectory_msg()))
    assert read.start_rates is None and read.end_rates is None and len(read) == 4
    np.testing.assert_array_equal(read.knot_times, KNOTS)
    inner = _trajectory_msg(start=START, end=END)
    inner.points[1].velocities = [_twist(END)]      # not an end: the spline sets it
    read = messages.read_trajectory(inner)
    np.testing.assert_array_equal(read.start_rates.omega, START.omega)
    np.testing.assert_array_equal(read.end_rates.velocity, END.velocity)


def _bad_messages():
    no_transform, two_transforms, two_velocities, early = (_trajectory_msg() for _ in range(4))
    no_transform.points[1].transforms = []
    two_transforms.points[2].transforms *= 2
    two_velocities.points[3].velocities = [Twist(), Twist()]
    early.points[0].time_from_start = Duration(sec=-1, nanosec=500_000_000)
    return [(_trajectory_msg(joints=()), 'joint_names: need exactly one joint'),
            (no_transform, 'waypoint 1: transforms: 0 for one joint'),
            (two_transforms, 'waypoint 2: transforms: 2 for one joint'),
            (two_velocities, 'waypoint 3: velocities: 2 for one joint'),
            (early, 'waypoint 0: time_from_start -0.5 s is before the start')]


@pytest.mark.parametrize('msg, expected', _bad_messages())
def test_read_trajectory_refuses_what_one_joint_cannot_be(msg, expected):
    with pytest.raises(PlanningError, match=expected):
        messages.read_trajectory(serialize_message(msg))


def test_more_joints_than_one_and_too_many_points_are_refused_unread():
    config = make_config({**DEFAULTS, 'max_waypoints': 10})
    kind = messages.InputKind.TRAJECTORY
    two = serialize_message(_trajectory_msg(joints=('a', 'b')))
    assert messages.input_extent(two, kind) == messages.InputExtent(len(two), None, 2)
    assert refusal(config, messages.input_extent(two, kind), kind).startswith(
        'joint_names: 2 joints')
    many = serialize_message(_trajectory_msg(np.arange(11.0), np.zeros((11, 3)),
                                             np.tile(ORIENTATIONS[:1], (11, 1))))
    assert refusal(config, messages.input_extent(many, kind), kind) == (
        'waypoints: 11 waypoints exceed max_waypoints = 10')
    good = serialize_message(_trajectory_msg())
    assert refusal(config, messages.input_extent(good, kind), kind) is None
    padded = good + bytes(1000)
    assert 'bytes are more than 4 waypoints take' in refusal(
        config, messages.input_extent(padded, kind), kind)


# --- the core's end rates ----------------------------------------------------------------------

def _omega_by_differences(trajectory, t, step=1e-6):
    """Return omega (fixed frame) at t from central differences of R(t) (scipy), rad/s."""
    r = [Rotation.from_quat(quat.to_xyzw(trajectory.sample([t + d]).q[0])) for d in (-step, step)]
    return (r[1] * r[0].inv()).as_rotvec() / (2 * step)


@pytest.mark.parametrize('position_path, method', [('spline', 'spline'), ('line', 'spline'),
                                                   ('spline', 'point_to_point'),
                                                   ('line', 'point_to_point')])
@pytest.mark.parametrize('n', [2, 4])
def test_end_rates_are_the_plans_derivatives_at_both_ends(position_path, method, n):
    times, p, q = KNOTS[:n], POSITIONS[:n], ORIENTATIONS[:n]
    request = validate_request(WaypointRequest(
        times, q, p, options=PlanOptions(orientation_method=method, position_path=position_path),
        start_rates=START, end_rates=END))
    trajectory = build_trajectory(request)
    at_knots = trajectory.sample(times)
    np.testing.assert_allclose(at_knots.p, p, atol=1e-12)
    assert np.all(np.abs(quat.to_rotvec(quat.multiply(quat.conjugate(q), at_knots.q))) < 1e-12)
    for k, rates in ((0, START), (-1, END)):
        np.testing.assert_allclose(at_knots.v[k], rates.velocity, atol=1e-12)
        np.testing.assert_allclose(at_knots.omega[k], rates.omega, atol=1e-12)
    # omega is R(t)'s: differences of the rotations just inside either end, where omega is
    # the given one but for what alpha turns it in that time.
    inside = 1e-4
    for t, k in ((inside, 0), (times[-1] - inside, -1)):
        near = trajectory.sample([t, times[k]])
        by_differences = _omega_by_differences(trajectory, t)
        np.testing.assert_allclose(by_differences, near.omega[0], atol=1e-6)
        turned = 1.5 * inside * np.linalg.norm(near.alpha, axis=1).max() + 1e-6
        assert np.linalg.norm(by_differences - at_knots.omega[k]) <= turned


def test_limits_slow_the_end_rates_with_the_clock():
    request = validate_request(WaypointRequest(
        KNOTS, ORIENTATIONS, POSITIONS, start_rates=START, end_rates=END,
        options=PlanOptions(limits=Limits(max_angular_velocity=0.5))))
    trajectory = build_trajectory(request)
    k = trajectory.time_scale
    assert k > 1.0
    ends = trajectory.sample([0.0, trajectory.duration])
    np.testing.assert_allclose(ends.v, [START.velocity / k, END.velocity / k], atol=1e-12)
    np.testing.assert_allclose(ends.omega, [START.omega / k, END.omega / k], atol=1e-12)


@pytest.mark.parametrize('options, rates, expected', [
    ({'position_path': 'arc'}, EndRates(np.ones(3), np.zeros(3)),
     "waypoint 3: velocity .*position path 'arc' makes its own"),
    ({'position_path': 'hold'}, EndRates(np.ones(3), np.zeros(3)), "path 'hold'"),
    ({'orientation_method': 'slerp'}, EndRates(np.zeros(3), np.ones(3)),
     "waypoint 3: omega .*'slerp' makes its own omega"),
    ({}, EndRates(np.array([0.0, np.nan, 0.0]), np.zeros(3)),
     'waypoint 3: velocity must be 3 finite numbers'),
])
def test_end_rates_a_plan_cannot_keep_are_refused(options, rates, expected):
    with pytest.raises(PlanningError, match=expected):
        validate_request(WaypointRequest(KNOTS, ORIENTATIONS, POSITIONS,
                                         options=PlanOptions(**options), end_rates=rates))
    at_rest = EndRates(np.zeros(3), np.zeros(3))    # zero rates are at rest, for any options
    validate_request(WaypointRequest(KNOTS, ORIENTATIONS, POSITIONS,
                                     options=PlanOptions(**options), end_rates=at_rest))


# --- the node ----------------------------------------------------------------------------------

def _angle(a, b):
    relative = quat.multiply(quat.conjugate(a), b)
    return 2.0 * np.arctan2(np.linalg.norm(relative[..., 1:], axis=-1), np.abs(relative[..., 0]))


def _poses(log):
    stamps = np.array(header_stamps(log), dtype=np.int64)
    p, q = messages.pose_arrays([msg.pose for _, msg in log])
    return stamps, p, q


def _vectors(log, field):
    values = [getattr(msg, field) for _, msg in log]
    return messages.vector_arrays(v.linear for v in values), messages.vector_arrays(
        v.angular for v in values)


def _wait_diagnostics(log, planner, **expected):
    def matching():
        values = diagnostics_of(log, planner)
        return values if values and all(values.get(k) == v for k, v in expected.items()) else None
    values = wait_until(matching, timeout=10.0)
    assert values, (expected, diagnostics_of(log, planner))
    return values


class Run:
    """One served waypoint_trajectory: what a probe received of pose, twist, accel, the plan."""

    def __init__(self, ros, namespace, start, end):
        self.planner = ros.planner(namespace, rate_hz=RATE)
        probe = ros.probe(namespace)
        self.poses, self.twists, self.accels = (probe.listen(t, name) for t, name in (
            (PoseStamped, 'pose'), (TwistStamped, 'twist'), (AccelStamped, 'accel')))
        diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
        self.plans = probe.listen(MultiDOFJointTrajectory, 'planned_trajectory', LATCHED)
        self.start, self.end = start, end
        probe.publish('waypoint_trajectory', _trajectory_msg(start=start, end=end))
        values = _wait_diagnostics(diagnostics, self.planner,
                                   plan_source=f'{namespace}/waypoint_trajectory')
        self.start_ns = messages.seconds_ns(values['plan_start'])
        self.end_ns = self.start_ns + round(KNOTS[-1] * NS)
        assert wait_until(lambda: len(self.accels) and header_stamps(self.accels)[-1] > (
            self.end_ns + 2 * TICK) and self.plans, timeout=10.0)
        self.missed = self.planner._counts.ticks_missed
        # What came up to a tick after the end (all three had it: accel goes out last).
        self.poses, self.twists, self.accels = ([entry for entry in log if messages.to_ns(
            entry[1].header.stamp) <= self.end_ns + TICK] for log in (
                self.poses, self.twists, self.accels))


@pytest.fixture(scope='module', params=['at rest', 'moving ends'])
def run(ros_session, request):
    moving = request.param == 'moving ends'
    served = Run(ros_session, '/multidof_' + request.param.replace(' ', '_'),
                 START if moving else None, END if moving else None)
    yield served
    ros_session.remove_all()


@pytest.mark.ros
def test_every_waypoint_is_reached_at_its_knot_time_with_the_given_end_velocities(run):
    stamps, p, q = _poses(run.poses)
    v, omega = _vectors(run.twists, 'twist')
    reached = 0
    for k, t in enumerate(KNOTS):
        at = np.flatnonzero(stamps == run.start_ns + round(t * NS))
        if not len(at):                 # a tick the node missed (a loaded host): counted
            assert run.missed, (k, t)
            continue
        reached += 1
        i = at[0]
        np.testing.assert_allclose(p[i], POSITIONS[k], atol=1e-9)
        assert _angle(q[i], ORIENTATIONS[k]) < 1e-9
        rates = {0: run.start, len(KNOTS) - 1: run.end}.get(k, False)
        if rates is False:
            continue
        given = (np.zeros(6) if rates is None
                 else np.concatenate([rates.velocity, rates.omega]))
        np.testing.assert_allclose(np.concatenate([v[i], omega[i]]), given, atol=1e-6)
    assert reached >= len(KNOTS) - run.missed
    # planned_trajectory starts and ends with the same twists.
    plan = run.plans[-1][1]
    assert messages.to_ns(plan.header.stamp) == run.start_ns
    assert plan.joint_names == ['orientation_planner']
    for point, rates in ((plan.points[0], run.start), (plan.points[-1], run.end)):
        twist = point.velocities[0]
        got = [twist.linear.x, twist.linear.y, twist.linear.z,
               twist.angular.x, twist.angular.y, twist.angular.z]
        given = np.zeros(6) if rates is None else np.concatenate([rates.velocity, rates.omega])
        np.testing.assert_allclose(got, given, atol=1e-6)


def _hermite(s, h, f0, m0, f1, m1):
    """Cubic Hermite at s in [0, 1] of an interval of h s: value (m, d) and derivative."""
    s = s[:, None]
    s2, s3 = s * s, s * s * s
    value = ((2 * s3 - 3 * s2 + 1) * f0 + (s3 - 2 * s2 + s) * h * m0 + (-2 * s3 + 3 * s2) * f1
             + (s3 - s2) * h * m1)
    slope = ((6 * s2 - 6 * s) / h * f0 + (3 * s2 - 4 * s + 1) * m0 + (6 * s - 6 * s2) / h * f1
             + (3 * s2 - 2 * s) * m1)
    return value, slope


def _plan_arrays(plan):
    """Return t (m,) s from header.stamp, p, v (m, 3), q (m, 4) wxyz, omega (m, 3) of a plan."""
    t = np.array([messages.to_ns(point.time_from_start) for point in plan.points]) / NS
    transforms = [point.transforms[0] for point in plan.points]
    p = messages.vector_arrays(tf.translation for tf in transforms)
    q = quat.from_xyzw(np.array([[r.x, r.y, r.z, r.w] for r in (tf.rotation
                                                                for tf in transforms)]))
    v = messages.vector_arrays(point.velocities[0].linear for point in plan.points)
    omega = messages.vector_arrays(point.velocities[0].angular for point in plan.points)
    return t, p, v, q, omega


def _q_dot(q, omega):
    """xi_dot = 1/2 (0, omega) * xi (omega in the fixed frame), (m, 4)."""
    return 0.5 * quat.multiply(np.hstack([np.zeros((len(q), 1)), omega]), q)


@pytest.mark.ros
def test_planned_trajectory_interpolated_as_a_controller_would_gives_pose_and_twist(run):
    """
    Cubic Hermite between planned_trajectory's points reproduces the served pose and twist.

    The bound: on a point interval of h s, a cubic Hermite through f and f' at its ends is off
    by at most h^4 / 384 max|f''''| and its derivative by sqrt(3) / 216 h^3 max|f''''| (the
    Hermite remainder f''''(xi) (t - a)^2 (t - b)^2 / 4!). Position: f''''(t) = a''(t), from
    second differences of the served accel; the quaternion (Hermite on its components with
    xi_dot = (0, omega) xi / 2, then normalised): fourth differences of the served xi, times 2
    for a maximum between the ticks. The points include the knots, so no interval spans one:
    f'''' is that of one smooth piece, and only difference windows inside one knot interval
    count. An error e of the 4 components turns the normalised xi by at most 4 |e| rad, and
    omega = 2 (xi_dot xi*) / |xi|^2 is off by the products below; 1e-9 and 1e-8 are for
    rounding. The last check shows the bound is far below one tick of motion: a plan off by a
    tick, or a twist in another frame, would fail it.
    """
    stamps, p, q = _poses(run.poses)
    v, omega = _vectors(run.twists, 'twist')
    a, _ = _vectors(run.accels, 'accel')
    assert header_stamps(run.twists) == header_stamps(run.accels) == stamps.tolist()
    plan = run.plans[-1][1]
    t_plan, p_plan, v_plan, q_plan, omega_plan = _plan_arrays(plan)
    assert np.isin(np.round(KNOTS * NS), np.round(t_plan * NS)).all()   # the knots are points
    inside = (stamps >= run.start_ns) & (stamps <= run.end_ns)
    dt = TICK / NS
    knots_ns = run.start_ns + np.round(KNOTS * NS).astype(np.int64)
    m4_p = m4_q = 0.0
    for part in _contiguous(stamps, inside):        # differences need ticks on the grid
        smooth = _smooth_windows(stamps[part], 2, knots_ns)
        m4_p = max(m4_p, np.linalg.norm(np.diff(a[part], 2, axis=0)[smooth], axis=1).max(
            initial=0.0) / dt ** 2)
        smooth = _smooth_windows(stamps[part], 4, knots_ns)
        m4_q = max(m4_q, 2.0 * np.abs(np.diff(q[part], 4, axis=0)[smooth]).max(
            initial=0.0) / dt ** 4)
    h = np.diff(t_plan).max()
    e_p = math.sqrt(3) * h ** 4 / 384 * m4_p + 1e-9
    e_v = math.sqrt(3) * math.sqrt(3) / 216 * h ** 3 * m4_p + 1e-8
    e_q = 2 * h ** 4 / 384 * m4_q
    e_q_dot = 2 * math.sqrt(3) / 216 * h ** 3 * m4_q
    w_max = np.linalg.norm(omega[inside], axis=1).max()
    e_angle = 4 * e_q + 1e-9
    e_omega = (2 * (e_q_dot + w_max / 2 * e_q + e_q_dot * e_q) + w_max * (2 * e_q + e_q ** 2)) / (
        1 - e_q) ** 2 + 1e-8

    t = (stamps[inside] - messages.to_ns(plan.header.stamp)) / NS
    k = np.clip(np.searchsorted(t_plan, t, side='right') - 1, 0, len(t_plan) - 2)
    span = t_plan[k + 1] - t_plan[k]
    s = (t - t_plan[k]) / span
    hp, hv = _hermite(s, span[:, None], p_plan[k], v_plan[k], p_plan[k + 1], v_plan[k + 1])
    q0, q1 = q_plan[k], q_plan[k + 1]
    sign = np.sign(np.sum(q0 * q1, axis=1))[:, None]
    hq, hq_dot = _hermite(s, span[:, None], q0, _q_dot(q0, omega_plan[k]), sign * q1,
                          sign * _q_dot(q1, omega_plan[k + 1]))
    h_omega = 2 * quat.multiply(hq_dot, quat.conjugate(hq))[:, 1:] / np.sum(
        hq * hq, axis=1)[:, None]
    assert np.linalg.norm(hp - p[inside], axis=1).max() <= e_p
    assert np.linalg.norm(hv - v[inside], axis=1).max() <= e_v
    assert _angle(quat.normalize(hq), q[inside]).max() <= e_angle
    assert np.linalg.norm(h_omega - omega[inside], axis=1).max() <= e_omega
    speed = np.linalg.norm(v[inside], axis=1).max()
    assert e_p < 0.01 * speed * dt and e_angle < 0.01 * w_max * dt, (e_p, e_angle)


def _contiguous(stamps, mask):
    """Index arrays of the runs of at least 5 consecutive ticks among stamps[mask]."""
    where = np.flatnonzero(mask)
    breaks = np.flatnonzero(np.diff(stamps[where]) != TICK) + 1
    return [part for part in np.split(where, breaks) if len(part) >= 5]


def _smooth_windows(stamps, width, knots_ns):
    """Mask of the difference windows of ``width`` ticks of ``stamps`` that span no knot."""
    low, high = stamps[:-width], stamps[width:]
    return (np.searchsorted(knots_ns, low, side='right')
            >= np.searchsorted(knots_ns, high, side='left'))


def _bad_inputs(now_ns):
    nan = POSITIONS.copy()
    nan[1, 0] = np.nan
    unsorted = KNOTS[[0, 2, 1, 3]]
    repeated = KNOTS[[0, 1, 1, 3]]
    nan_velocity = EndRates(np.array([0.0, np.nan, 0.0]), np.zeros(3))
    many = _trajectory_msg(np.arange(11.0), np.zeros((11, 3)),
                           np.tile(ORIENTATIONS[:1], (11, 1)))
    no_transform = _trajectory_msg()
    no_transform.points[2].transforms = []
    too_few = 'need at least 2 waypoints with orientations'
    return [  # (name, message or bytes, what the record says, refused unread)
        ('empty', _trajectory_msg(KNOTS[:0], POSITIONS[:0], ORIENTATIONS[:0]),
         f'{too_few}, got 0', False),
        ('NaN', _trajectory_msg(positions=nan), 'waypoint 1: position must be finite', False),
        ('NaN velocity', _trajectory_msg(end=nan_velocity),
         'waypoint 3: velocity must be 3 finite numbers', False),
        ('two joints', _trajectory_msg(joints=('a', 'b')), 'joint_names: 2 joints', True),
        ('no joint', _trajectory_msg(joints=()), 'need exactly one joint', False),
        ('zero transforms', no_transform, 'waypoint 2: transforms: 0 for one joint', False),
        ('unsorted', _trajectory_msg(unsorted), 'waypoint 2: t must increase', False),
        ('repeated', _trajectory_msg(repeated), 'waypoint 2: t must increase', False),
        ('wrong frame', _trajectory_msg(frame='map'), "'map' is not the planner frame", False),
        ('far future', _trajectory_msg(stamp_ns=now_ns + 86_400 * NS),
         'exceeds max_start_delay', False),
        ('too many', many, '11 waypoints exceed max_waypoints = 10', True),
        ('padded', serialize_message(_trajectory_msg()) + bytes(5000),
         'bytes are more than 4 waypoints take', True),
    ]


@pytest.mark.ros
def test_bad_trajectories_are_rejected_with_a_record_and_the_plan_goes_on(ros, tmp_path):
    planner = ros.planner('/bad_multidof', rate_hz=100.0, max_waypoints=10, record=True,
                          record_dir=str(tmp_path))
    probe = ros.probe('/bad_multidof')
    records = probe.listen(DiagnosticArray, 'rejected_inputs')
    diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
    raw = probe.node.create_publisher(MultiDOFJointTrajectory, 'waypoint_trajectory', RELIABLE)
    assert wait_until(lambda: raw.get_subscription_count() > 0)
    raw.publish(_trajectory_msg())
    start = _wait_diagnostics(diagnostics, planner, inputs_accepted='1')['plan_start']
    cases = _bad_inputs(probe.now_ns())
    for count, (name, msg, _, _) in enumerate(cases, 1):
        raw.publish(msg)
        assert wait_until(lambda: planner._counts.inputs_rejected == count), name
    assert wait_until(lambda: len(records) == len(cases))
    for (name, msg, expected, unread), (_, record) in zip(cases, records):
        status = record.status[0]
        values = {kv.key: kv.value for kv in status.values}
        assert expected in status.message, (name, status.message)
        assert values['topic'] == '/bad_multidof/waypoint_trajectory', name
        assert values['unread'] == str(unread).lower(), name
        size = len(msg) if isinstance(msg, bytes) else len(serialize_message(msg))
        assert int(values['bytes']) == size, name
    values = _wait_diagnostics(diagnostics, planner, inputs_rejected=str(len(cases)))
    assert values['plan_start'] == start and planner._counts.inputs_accepted == 1
    ros.remove(planner)
    bag, = tmp_path.iterdir()
    log = read_log(bag)          # what was read is recorded, what was refused unread is not
    assert len(log.on('waypoint_trajectory')) == 1 + sum(not case[3] for case in cases)
    assert len(log.on('rejected_inputs')) == len(cases)


@pytest.mark.ros
def test_the_log_holds_both_verify_plans_them_again_and_replay_republishes(ros, tmp_path):
    planner = ros.planner('/log_multidof', rate_hz=RATE, record=True, record_dir=str(tmp_path))
    probe = ros.probe('/log_multidof')
    poses = probe.listen(PoseStamped, 'pose')
    diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
    first = _trajectory_msg(start=START, end=END)
    probe.publish('waypoint_trajectory', first)
    assert wait_until(lambda: len(poses) >= 60)
    # A continuous replan while moving: the commanded state wins over the first point's
    # velocities (START again, far from what is being served), so the twist carries on.
    second = _trajectory_msg(positions=POSITIONS[::-1], orientations=ORIENTATIONS[::-1],
                             start=START, end=END)
    probe.publish('waypoint_trajectory', second)
    values = _wait_diagnostics(diagnostics, planner, inputs_accepted='2',
                               plan_source='/log_multidof/waypoint_trajectory')
    values = wait_until(lambda: (lambda d: d if 'continuity_velocity' in d else None)(
        diagnostics_of(diagnostics, planner) or {}))
    assert float(values['continuity_velocity']) < 1e-9
    assert float(values['continuity_omega']) < 1e-6
    assert wait_until(lambda: len(poses) >= 200)
    ros.remove(planner)
    bag, = tmp_path.iterdir()

    log = read_log(bag)                                   # the project's reader
    inputs = [deserialize_message(m.data, MultiDOFJointTrajectory)
              for m in log.on('waypoint_trajectory')]
    assert inputs == [first, second]
    plans = log.on('planned_trajectory')
    assert len(plans) == 2 and log.topics['/log_multidof/planned_trajectory'] == (
        'trajectory_msgs/msg/MultiDOFJointTrajectory')
    counts = {}
    with open(next(bag.glob('*.mcap')), 'rb') as stream:   # mcap's reader
        for _, channel, _ in make_reader(stream).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts['/log_multidof/waypoint_trajectory'] == 2
    assert counts['/log_multidof/planned_trajectory'] == 2
    from rosbags.highlevel import AnyReader                # and rosbags, with its own types
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic.endswith('_trajectory')]
        read = {}
        for c, _, data in reader.messages(connections=connections):
            read.setdefault(c.topic, []).append(reader.deserialize(data, c.msgtype))
    sent = read['/log_multidof/waypoint_trajectory']
    assert [len(m.points) for m in sent] == [4, 4]
    assert sent[0].points[0].velocities[0].angular.y == START.omega[1]
    planned = read['/log_multidof/planned_trajectory'][0]
    assert planned.joint_names == ['orientation_planner'] and len(planned.points) >= 100

    from orientation_planner.bag.summary import log_summary_lines
    from orientation_planner.ros.log_messages import decode
    from orientation_planner.verification import verify
    report = verify(LogFiles(bag))
    assert report.position_error < 1e-9 and report.orientation_error < 1e-9, report.lines
    accounted = ('inputs        2 received: 2 accepted, 0 refused; 2 took over (1 with nothing '
                 'to continue, 1 replans)')
    assert accounted in report.lines and accounted in log_summary_lines(LogFiles(bag), decode)

    # replay: the inputs, republished into another planner, are planned there.
    from orientation_planner.ros.replay import replay
    other = ros.planner('/replayed', rate_hz=RATE)
    watcher = ros.probe('/replayed')
    heard = []
    watcher.node.create_subscription(MultiDOFJointTrajectory, 'waypoint_trajectory',
                                     lambda msg: heard.append((0, msg)), RELIABLE)
    assert replay(bag, topics=['waypoint_trajectory'], delay=5.0,
                  remaps=['waypoint_trajectory:=/replayed/waypoint_trajectory'],
                  progress=io.StringIO(), context=ros.context) == 2
    assert wait_until(lambda: len(heard) == 2)
    assert [msg for _, msg in heard] == [first, second]
    counts = other._counts
    assert wait_until(lambda: counts.inputs_accepted + counts.inputs_coalesced == 2)
    assert counts.inputs_rejected == 0


def _assert_knots(plan, knots, positions=POSITIONS, orientations=ORIENTATIONS):
    """Assert that the planned_trajectory ``plan`` holds waypoint k ``knots[k]`` s on."""
    t, p, _, q, _ = _plan_arrays(plan)
    at = [int(np.flatnonzero(np.abs(t - knot) < 1e-9)[0]) for knot in knots]
    np.testing.assert_allclose(p[at], positions, rtol=0, atol=1e-8)
    assert np.all(_angle(q[at], orientations) < 1e-6)


@pytest.mark.ros
def test_waypoint_0_is_reached_its_time_from_start_after_the_stamp(ros, tmp_path):
    planner = ros.planner('/late_first', rate_hz=RATE, record=True, record_dir=str(tmp_path))
    probe = ros.probe('/late_first')
    poses = probe.listen(PoseStamped, 'pose')
    plans = probe.listen(MultiDOFJointTrajectory, 'planned_trajectory', LATCHED)
    # Nothing served: the plan starts at waypoint 0, 0.5 s after the stamp; nothing before it.
    # The stamp is seconds ahead, so that waypoint 0 is still in the future when a loaded host
    # plans it late (else it would start now).
    stamp = probe.now_ns() + 3 * NS
    probe.publish('waypoint_trajectory', _trajectory_msg(KNOTS + 0.5, stamp_ns=stamp))
    assert wait_until(lambda: plans and len(poses) >= 40, timeout=60.0)
    assert messages.to_ns(plans[0][1].header.stamp) == stamp + NS // 2
    _assert_knots(plans[0][1], KNOTS)
    assert min(header_stamps(poses)) >= stamp + NS // 2
    # A plan served, stamped zero: from the commanded state at the next tick S, a knot before
    # waypoint 0 at S + 0.5 s.
    probe.publish('waypoint_trajectory', _trajectory_msg(
        KNOTS + 0.5, positions=POSITIONS[::-1], orientations=ORIENTATIONS[::-1]))
    assert wait_until(lambda: len(plans) >= 2, timeout=30.0)
    t = _plan_arrays(plans[1][1])[0]
    assert t[0] == 0.0
    _assert_knots(plans[1][1], KNOTS + 0.5, POSITIONS[::-1], ORIENTATIONS[::-1])
    assert wait_until(lambda: header_stamps(poses)[-1] > messages.to_ns(
        plans[1][1].header.stamp) + 2 * NS, timeout=30.0)
    ros.remove(planner)
    from orientation_planner.verification import verify
    bag, = tmp_path.iterdir()
    report = verify(LogFiles(bag))          # planned again by the same rule
    assert report.position_error < 1e-9 and report.orientation_error < 1e-9, report.lines


# --- fuzz ----------------------------------------------------------------------------------------

FUZZ = settings(deadline=None, database=None, max_examples=300,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
MAX_POINTS = 10
_names = st.text(st.characters(codec='utf-8', exclude_categories=['Cs']), max_size=255).filter(
    lambda text: '\x00' not in text and len(text.encode('utf-8')) <= 255)


@st.composite
def one_joint_trajectories(draw):
    """Draw one-joint trajectories: any names, up to 2 MAX_POINTS points, 0 or 1 twists each."""
    n = draw(st.integers(0, 2 * MAX_POINTS))
    msg = _trajectory_msg(np.arange(n, dtype=float), np.zeros((n, 3)),
                          np.tile(ORIENTATIONS[:1], (n, 1)), frame=draw(_names),
                          joints=(draw(_names),))
    for point in msg.points:
        if draw(st.booleans()):
            point.velocities = [Twist()]
        if draw(st.booleans()):
            point.accelerations = [Twist()]
    return msg


@st.composite
def damaged_trajectories(draw):
    """CDR bytes of a trajectory with bytes changed, cut off or added."""
    data = bytearray(serialize_message(draw(one_joint_trajectories())))
    for _ in range(draw(st.integers(0, 4))):
        at = draw(st.integers(0, len(data) - 1))
        data[at] = draw(st.integers(0, 255))
    cut = draw(st.integers(0, len(data)))
    return bytes(data[:cut]) + draw(st.binary(max_size=64))


@FUZZ
@given(one_joint_trajectories())
def test_well_formed_trajectories_are_refused_unread_only_over_max_waypoints(msg):
    config = make_config({**DEFAULTS, 'max_waypoints': MAX_POINTS})
    kind = messages.InputKind.TRAJECTORY
    data = serialize_message(msg)
    reason = refusal(config, messages.input_extent(data, kind), kind)
    assert (reason is None) == (len(msg.points) <= MAX_POINTS), reason
    assert len(messages.read_trajectory(data)) == len(msg.points)


@FUZZ
@given(damaged_trajectories())
def test_damaged_trajectories_give_waypoints_or_planning_errors(data):
    config = make_config({**DEFAULTS, 'max_waypoints': MAX_POINTS})
    kind = messages.InputKind.TRAJECTORY
    reason = refusal(config, messages.input_extent(data, kind), kind) or ''
    try:
        count = len(messages.read_trajectory(data))
    except PlanningError:
        count = None                    # refused when read: the node would reject it too
    # What is refused unread for its counts would be refused or as long when read; what is let
    # through as plain CDR reads as at most max_waypoints points.
    if reason.startswith('joint_names'):
        assert count is None
    elif 'exceed max_waypoints' in reason:
        assert count is None or count > MAX_POINTS
    elif not reason and data[:2] in (b'\x00\x00', b'\x00\x01'):
        assert count is None or count <= MAX_POINTS


def test_a_point_count_beyond_the_bytes_is_a_truncated_message_not_an_allocation():
    head = serialize_message(_trajectory_msg(KNOTS[:0], POSITIONS[:0], ORIENTATIONS[:0]))
    data = head[:-4] + (4_000_000_000).to_bytes(4, 'little')        # the point count
    assert messages.input_extent(data, messages.InputKind.TRAJECTORY).poses == 4_000_000_000
    with pytest.raises(PlanningError, match='message truncated'):
        messages.read_trajectory(data)


@pytest.mark.ros
def test_send_on_waypoint_trajectory_keeps_the_files_knot_times(ros, tmp_path):
    from orientation_planner.ros.send import send_waypoint_file, unsent
    from orientation_planner.core.waypoints import load_waypoint_file
    path = tmp_path / 'three.yaml'
    path.write_text('waypoints:\n' + ''.join(
        f'  - {{t: {t}, position: [{t}, 0, 0], orientation: {{rpy: [0, 0, {t}]}}}}\n'
        for t in (0.5, 0.8, 1.7)))
    assert unsent(load_waypoint_file(path), 'waypoint_trajectory') == []
    planner = ros.planner('/send_multidof', rate_hz=100.0, segment_duration=5.0)
    probe = ros.probe('/send_multidof')
    plans = probe.listen(MultiDOFJointTrajectory, 'planned_trajectory', LATCHED)
    assert send_waypoint_file(path, '/send_multidof/waypoint_trajectory', timeout=10.0) == 3
    assert wait_until(lambda: planner._counts.inputs_accepted == 1 and plans)
    assert planner._ticker.served.trajectory.duration == pytest.approx(1.2, abs=1e-9)
    points = {messages.to_ns(point.time_from_start): point for point in plans[-1][1].points}
    for t in (0.0, 0.3, 1.2):                       # the knots from the first, as planned
        translation = points[round(t * NS)].transforms[0].translation
        assert translation.x == pytest.approx(t + 0.5, abs=1e-12)
