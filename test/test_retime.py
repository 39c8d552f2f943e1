"""
The optimal timing (limits.retime: optimal): limits, waypoints, known optima, toppra.

Margins of the checks: the planner meets the limits exactly at 3 points of every grid stage
(9 for the velocities) and plans to 99.92 % of a velocity limit and 99.84 % of an acceleration
limit; between those points dense samples of these paths exceed a limit by up to 0.05 %, so they
are checked against the limit plus DENSE_SLACK (0.2 %); near the stops of a quintic law, where the
path's first two derivatives vanish, by up to 1.3 %: STOP_SLACK (3 %). Finite differences of R(t)
and p(t) are checked against the same plus FD_SLACK, far above their truncation and rounding
(about 1e-7 here).
"""

from dataclasses import replace
import math

import numpy as np
from orientation_planner.core import quaternion as quat
from orientation_planner.core import retime
from orientation_planner.core import waypoints
from orientation_planner.errors import PlanningError
from orientation_planner.core.orientation import align_signs, PointToPoint, QuaternionSpline
from orientation_planner.core.position import HoldPath, PiecewiseLinePath
from orientation_planner.core.trajectory import Limits, MIN_LIMIT, PoseTrajectory, StartState
from orientation_planner.core.waypoints import (build_trajectory, load_waypoint_file,
                                                parse_waypoints, PlanOptions, validate_request,
                                                WaypointRequest)
import pytest
from scipy.spatial.transform import Rotation
from toppra_reference import toppra_duration

REPOSITORY = __import__('pathlib').Path(__file__).resolve().parents[1]
DENSE_SLACK = 2e-3
STOP_SLACK = 3e-2
FD_SLACK = 1e-4
DENSE = 100_001


def about_z(angles):
    """Quaternions (n, 4) wxyz of rotations by ``angles`` (n,) rad about z."""
    angles = np.asarray(angles, dtype=float)
    return np.stack([np.cos(angles / 2), 0 * angles, 0 * angles, np.sin(angles / 2)], axis=1)


def with_limits(request, retime_method='optimal', **limits):
    """Return the request with these limits and retiming."""
    return replace(request, options=replace(request.options, limits=Limits(
        **limits, retime=retime_method)))


def peak_limits(request, fraction, names=('angular_velocity', 'angular_acceleration',
                                          'linear_velocity', 'linear_acceleration')):
    """Limits at ``fraction`` of the unlimited plan's peaks, for the quantities named."""
    peaks = build_trajectory(request).peaks
    return {f'max_{name}': fraction * getattr(peaks, name) for name in names
            if getattr(peaks, name) > 0}


def random_walk(n, seed):
    """Make a spline request through n waypoints of a smooth random motion."""
    rng = np.random.default_rng(seed)
    rotations = Rotation.from_rotvec(np.cumsum(rng.normal(scale=0.4, size=(n, 3)), axis=0))
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.3, 1.0, n - 1))])
    positions = np.cumsum(rng.normal(scale=0.2, size=(n, 3)), axis=0)
    return validate_request(WaypointRequest(times, rotations.as_quat(scalar_first=True),
                                            positions))


def chain_request():
    """Point-to-point turns and straight lines (quintic law): stops and jumps at every knot."""
    quats = Rotation.from_rotvec([[0, 0, 0], [0.8, 0.2, 0], [0.5, -0.6, 0.9], [0, 0, 1.5]])
    return validate_request(WaypointRequest(
        np.array([0.0, 0.6, 1.0, 1.8]), quats.as_quat(scalar_first=True),
        np.array([[0, 0, 0], [0.3, 0.1, 0], [0.4, 0.5, 0.2], [0.0, 0.6, 0.6]]),
        options=PlanOptions(orientation_method='point_to_point', position_path='line',
                            timing_law='quintic')))


def cases():
    """(name, request, limits) of the dense-sampling checks."""
    helix = load_waypoint_file(REPOSITORY / 'config' / 'paper_helix.yaml')
    walk = random_walk(12, 7)
    chain = chain_request()
    return [('paper helix, 50 %', helix, peak_limits(helix, 0.5)),
            ('paper helix, 25 %', helix, peak_limits(helix, 0.25)),
            ('random walk, 50 %', walk, peak_limits(walk, 0.5)),
            ('random walk, 25 %', walk, peak_limits(walk, 0.25)),
            ('random walk, angular velocity only', walk,
             peak_limits(walk, 0.3, ('angular_velocity',))),
            ('random walk, linear acceleration only', walk,
             peak_limits(walk, 0.3, ('linear_acceleration',))),
            ('point to point and lines (quintic), 25 %', chain, peak_limits(chain, 0.25))]


CASES = cases()


def finite_differences(trajectory, h=1e-4):
    """|omega|, |alpha|, |v|, |a| (each (m,)) from finite differences of R(t) and p(t)."""
    t = np.arange(0.0, trajectory.duration, h)
    s = trajectory.sample(t)
    turn = quat.multiply(s.q[1:], quat.conjugate(s.q[:-1]))       # fixed frame: q(t+h) q(t)*
    turn *= np.where(turn[:, :1] < 0, -1.0, 1.0)
    omega = 2.0 * quat.log(turn) / h
    velocity = np.diff(s.p, axis=0) / h
    return tuple(np.linalg.norm(x, axis=1) for x in (
        omega, np.diff(omega, axis=0) / h, velocity, np.diff(velocity, axis=0) / h))


def norms(sample):
    """|omega|, |alpha|, |v|, |a| of a TrajectorySample, each (n,)."""
    return tuple(np.linalg.norm(x, axis=1)
                 for x in (sample.omega, sample.alpha, sample.v, sample.a))


NAMES = ('max_angular_velocity', 'max_angular_acceleration', 'max_linear_velocity',
         'max_linear_acceleration')


@pytest.mark.parametrize('name, request_, limits', CASES, ids=[c[0] for c in CASES])
def test_limits_hold_under_dense_sampling_and_finite_differences(name, request_, limits):
    trajectory = build_trajectory(with_limits(request_, **limits))
    dense = norms(trajectory.sample(np.linspace(0.0, trajectory.duration, DENSE)))
    differenced = finite_differences(trajectory)
    slack = STOP_SLACK if 'quintic' in name else DENSE_SLACK
    for key, analytic, numeric in zip(NAMES, dense, differenced):
        if key in limits:
            bound = limits[key] * (1 + slack)
            assert analytic.max() <= bound, (key, analytic.max() / limits[key])
            assert numeric.max() <= bound * (1 + FD_SLACK), (key, numeric.max() / limits[key])
    assert trajectory.duration > trajectory.nominal_duration        # the limits cut in


@pytest.mark.parametrize('name, request_, limits', CASES[:4], ids=[c[0] for c in CASES[:4]])
def test_the_sampled_twist_is_the_derivative_of_the_sampled_pose(name, request_, limits):
    trajectory = build_trajectory(with_limits(request_, **limits))
    h = 1e-5
    t = np.linspace(0.01, trajectory.duration - 0.01, 301)
    before, middle, after = (trajectory.sample(t + d) for d in (-h, 0.0, h))
    turn = quat.multiply(after.q, quat.conjugate(before.q))
    omega = 2.0 * quat.log(turn * np.where(turn[:, :1] < 0, -1.0, 1.0)) / (2 * h)
    scale = limits['max_angular_velocity']
    np.testing.assert_allclose(omega, middle.omega, atol=1e-6 * scale)
    np.testing.assert_allclose((after.p - before.p) / (2 * h), middle.v,
                               atol=1e-6 * limits['max_linear_velocity'])


@pytest.mark.parametrize('name, request_, limits', CASES, ids=[c[0] for c in CASES])
def test_every_waypoint_is_passed_in_order(name, request_, limits):
    trajectory = build_trajectory(with_limits(request_, **limits))
    knots = trajectory.knot_times
    assert knots[0] == 0.0 and knots[-1] == trajectory.duration
    assert np.all(np.diff(knots) > 0)
    at = trajectory.sample(knots)
    nominal = build_trajectory(request_).sample(request_.times - request_.times[0])
    np.testing.assert_allclose(at.q, nominal.q, atol=1e-12)
    np.testing.assert_allclose(at.p, nominal.p, atol=1e-12)
    aligned = align_signs(request_.orientations)
    np.testing.assert_allclose(np.abs(np.einsum('ij,ij->i', at.q, aligned)), 1.0, atol=1e-9)


def _bench_sets():
    import sys
    sys.path.insert(0, str(REPOSITORY))
    from bench.datasets import smoothness_sets
    return [(s.key, validate_request(WaypointRequest(s.times, s.quats, None, options=PlanOptions(
        position_path='hold')))) for s in smoothness_sets()]


UNIFORM_CASES = [(key, request, fraction, names) for key, request in _bench_sets() + [
    ('helix', CASES[0][1]), ('walk', CASES[2][1]), ('chain', CASES[-1][1])]
    for fraction in (0.5, 0.25)
    for names in (('angular_velocity', 'angular_acceleration', 'linear_velocity',
                   'linear_acceleration'), ('angular_velocity',), ('linear_acceleration',))
    if request.positions is not None or names != ('linear_acceleration',)]


@pytest.mark.parametrize('key, request_, fraction, names', UNIFORM_CASES,
                         ids=[f'{c[0]}-{c[2]}-{len(c[3])}' for c in UNIFORM_CASES])
def test_never_longer_than_uniform(key, request_, fraction, names):
    limits = peak_limits(request_, fraction, names)
    optimal = build_trajectory(with_limits(request_, **limits))
    uniform = build_trajectory(with_limits(request_, 'uniform', **limits))
    assert optimal.duration <= uniform.duration


def one_axis(angles, times):
    """Plan a rest-to-rest turn about z through ``angles`` at ``times``, holding its position."""
    spline = QuaternionSpline(times, about_z(angles))
    return PoseTrajectory(HoldPath(np.zeros(3), times[-1]), spline, knot_times=times)


def bang_bang(distance, speed, acceleration):
    """Return the shortest rest-to-rest time over ``distance`` within speed and acceleration."""
    if distance >= speed * speed / acceleration:
        return distance / speed + speed / acceleration
    return 2.0 * math.sqrt(distance / acceleration)


@pytest.mark.parametrize('angles, times', [
    ([0.0, 2.0], [0.0, 0.2]), ([0.0, 0.5, 1.6, 2.0], [0.0, 0.05, 0.25, 0.3]),
    ([0.0, 0.3], [0.0, 0.1])])
def test_a_turn_about_one_axis_takes_the_bang_bang_time(angles, times):
    # About one axis |omega| is the rate of the angle: the optimum is the trapezoid (or the
    # triangle) of the angle, whatever the spline's own timing.
    plan = one_axis(angles, times)
    limits = Limits(max_angular_velocity=1.0, max_angular_acceleration=2.0)
    timing = retime.optimal_timing(plan._derivatives, np.array(times), limits, margins=(0, 0))
    expected = bang_bang(angles[-1], 1.0, 2.0)
    assert timing.duration == pytest.approx(expected, rel=1e-2)
    assert timing.rate.max() < 0.5                 # sdot <= 1 was not what held it back
    retimed = PoseTrajectory(plan.position, plan.orientation, replace(limits, retime='optimal'),
                             knot_times=times)
    planned = bang_bang(angles[-1], 1.0 - retime.VELOCITY_MARGIN,
                        2.0 * (1.0 - retime.ACCELERATION_MARGIN))
    assert retimed.duration == pytest.approx(planned, rel=1e-2)


def test_a_diagonal_line_is_limited_by_the_norm_not_per_axis():
    end = np.array([1.0, 1.0, 1.0])             # |end| = sqrt 3: per-axis limits are 1.7x looser
    line = PiecewiseLinePath([0.0, 0.1], [np.zeros(3), end], 'cubic')
    still = PointToPoint(quat.IDENTITY, quat.IDENTITY, 0.1)
    plan = PoseTrajectory(line, still, knot_times=[0.0, 0.1])
    limits = Limits(max_linear_velocity=0.5, max_linear_acceleration=0.25)
    timing = retime.optimal_timing(plan._derivatives, np.array([0.0, 0.1]), limits,
                                   margins=(0, 0))
    distance = float(np.linalg.norm(end))
    assert timing.duration == pytest.approx(bang_bang(distance, 0.5, 0.25), rel=1e-2)
    assert timing.rate.max() < 0.5
    assert timing.duration > 1.3 * bang_bang(1.0, 0.5, 0.25)    # what per-axis boxes give


@pytest.mark.parametrize('name, request_, limits', CASES[:5], ids=[c[0] for c in CASES[:5]])
def test_toppra_on_the_same_grid_brackets_the_optimum(name, request_, limits):
    # toppra with the norms as circumscribed polygons solves a relaxation: it cannot be slower;
    # with inscribed ones it is at least as constrained at the grid points (retime adds the
    # stages' middles and chords, so it may be slower by those).
    plan = build_trajectory(request_)
    bounds = Limits(**limits)
    breakpoints = np.unique(np.concatenate([[0.0, plan.nominal_duration],
                                            request_.times - request_.times[0]]))
    ours = retime.optimal_timing(plan._derivatives, breakpoints, bounds, margins=(0, 0))
    lower = toppra_duration(plan._derivatives, ours.grid, bounds, ours.rate[0],
                            0.999 * ours.rate[-1], inner=False)
    upper = toppra_duration(plan._derivatives, ours.grid, bounds, 0.99 * ours.rate[0],
                            0.99 * ours.rate[-1], inner=True)
    assert lower is not None and upper is not None
    assert lower <= ours.duration * (1 + 1e-3)     # toppra ends 0.1 % slower
    assert ours.duration <= 1.03 * upper
    assert upper <= 1.005 * lower                   # 64-gons: the bracket is narrow


def test_a_plan_within_its_limits_keeps_its_timing():
    request = CASES[2][1]
    limits = {key: 2.0 * value for key, value in peak_limits(request, 1.0).items()}
    plain, retimed = build_trajectory(request), build_trajectory(with_limits(request, **limits))
    assert retimed.duration == pytest.approx(plain.duration, rel=1e-12)
    np.testing.assert_allclose(retimed.knot_times, plain.knot_times, rtol=1e-12)
    assert retimed.time_scale == pytest.approx(1.0, rel=1e-12)


def test_sdot_is_continuous_and_the_public_sampling_works():
    request, limits = CASES[3][1], CASES[3][2]
    trajectory = build_trajectory(with_limits(request, **limits))
    timing = trajectory._timing
    inner = timing.times[1:-1]
    before, _, _ = timing.evaluate(inner - 1e-9)
    _, rate_before, _ = timing.evaluate(inner - 1e-9)
    _, rate_after, _ = timing.evaluate(inner + 1e-9)
    np.testing.assert_allclose(rate_before, rate_after, atol=1e-6)
    sample = trajectory.sample_uniform(50.0)
    assert sample.t[-1] == pytest.approx(trajectory.duration, abs=1e-12)
    assert trajectory.time_scale == pytest.approx(
        trajectory.duration / trajectory.nominal_duration)
    end = trajectory.sample([trajectory.duration + 1.0, -1.0])
    for x in (end.v, end.a, end.omega, end.alpha):
        np.testing.assert_array_equal(x, 0.0)
    np.testing.assert_allclose(end.q[0], trajectory.sample(trajectory.duration).q[0])


def test_a_replan_from_a_moving_state_keeps_its_speed():
    request, limits = CASES[2][1], CASES[2][2]
    limited = with_limits(request, **limits)
    first = build_trajectory(limited)
    state = first.sample(0.4 * first.duration).state(0)
    assert np.linalg.norm(state.omega) > 0.1 and np.linalg.norm(state.velocity) > 0.01
    moved = replace(limited, times=limited.times[3:] - limited.times[3],
                    orientations=limited.orientations[3:], positions=limited.positions[3:])
    second = build_trajectory(moved, start_state=state)
    start = second.sample(0.0)
    np.testing.assert_allclose(start.omega[0], state.omega, atol=1e-9)
    np.testing.assert_allclose(start.v[0], state.velocity, atol=1e-9)
    np.testing.assert_allclose(start.q[0], state.orientation, atol=1e-12)


def test_a_round_planned_again_keeps_the_stages_where_the_path_is_the_same(monkeypatch):
    """
    Plan build_trajectory's next start-rate round on the stages of the round before.

    Other start derivatives change the path's spline only over its first tens of knots; the
    stages after are the round before's, and the timing is the one set up anew, bit for bit.
    """
    request = random_walk(80, 5)
    limited = with_limits(request, **peak_limits(request, 0.5))
    state = StartState(limited.positions[0], np.array([0.3, -0.1, 0.2]), limited.orientations[0],
                       np.array([0.4, 0.2, -0.3]))
    rate = 0.6
    scaled = StartState(state.position, state.velocity / rate, state.orientation,
                        state.omega / rate)
    set_up = []
    spline_stages = retime.spline_stages
    monkeypatch.setattr(retime, 'spline_stages', lambda *a: set_up.append(len(a[2]) - 1) or
                        spline_stages(*a))
    knots = waypoints._knots(limited, state)       # the scaled state's too: the same pose
    first = waypoints._plan(limited, knots, state, 1.0)
    again = waypoints._plan(limited, knots, scaled, rate, first)
    anew = waypoints._plan(limited, waypoints._knots(limited, scaled), scaled, rate)
    stages = len(first._staging.grid) - 1
    assert set_up[0] == set_up[2] == stages and set_up[1] < stages / 2     # reused
    reused, fresh = again._staging.staged, anew._staging.staged
    for name in ('xcap', 'ycap', 'ellipses', 'binding'):
        assert np.array_equal(getattr(reused.stages, name), getattr(fresh.stages, name))
    for name in ('top_x', 'top_y', 'beta'):
        assert np.array_equal(getattr(reused, name), getattr(fresh, name))
    # Staged only, until the round kept is finished: then the same timing.
    assert again._timing is None and again.start_rate_bound == anew.start_rate_bound
    again.finish_timing()
    anew.finish_timing()
    for name in ('grid', 'rate', 'times', 'change'):
        assert np.array_equal(getattr(again._timing, name), getattr(anew._timing, name))
    # The spline is the same from same_from on, and not just before it.
    same_from = again._joint._spline.same_from(first._joint._spline)
    assert 0.0 < same_from < 0.5 * again.nominal_duration
    after = np.linspace(same_from, again.nominal_duration, 400)
    assert np.array_equal(again._joint.rows(after), first._joint.rows(after))
    before = np.linspace(same_from - 0.3, same_from, 5, endpoint=False)
    assert not np.any(np.all(again._joint.rows(before) == first._joint.rows(before), axis=1))
    # build_trajectory plans in rounds alike and keeps no stages in the plan it returns.
    planned = build_trajectory(limited, start_state=state)
    assert planned._staging is None and planned._timing is not None
    assert planned.start_rate_bound is not None


@pytest.mark.parametrize('value', ['fast', 3, None])
def test_a_bad_retime_is_refused_naming_the_field(value):
    with pytest.raises(PlanningError, match=r'limits\.retime: must be one of uniform, optimal'):
        Limits(max_angular_velocity=1.0, retime=value)
    document = {'limits': {'max_angular_velocity': 1.0, 'retime': value},
                'waypoints': [{'t': 0, 'orientation': {'wxyz': [1, 0, 0, 0]}},
                              {'t': 1, 'orientation': {'rpy': [0, 0, 1]}}],
                'position': {'path': 'hold'}}
    with pytest.raises(PlanningError, match=r'limits\.retime.*' + repr(value).replace("'", '.')):
        parse_waypoints(document)


def test_a_waypoint_file_asks_for_optimal_retiming():
    document = {'limits': {'max_angular_velocity': 0.5, 'retime': 'optimal'},
                'position': {'path': 'hold'},
                'waypoints': [{'t': 0, 'orientation': {'wxyz': [1, 0, 0, 0]}},
                              {'t': 1, 'orientation': {'rpy': [0, 0, 1]}},
                              {'t': 2, 'orientation': {'rpy': [0, 0, 0.2]}}]}
    request = parse_waypoints(document)
    assert request.options.limits.retime == 'optimal'
    optimal = build_trajectory(request)
    uniform = build_trajectory(with_limits(request, 'uniform', max_angular_velocity=0.5))
    assert optimal.duration < 0.95 * uniform.duration


def test_limits_that_leave_no_speed_are_refused():
    plan = one_axis([0.0, 1.0], [0.0, 1.0])
    with pytest.raises(PlanningError, match='limits'):
        PoseTrajectory(plan.position, plan.orientation, Limits(
            max_angular_velocity=1e-300, max_angular_acceleration=1e-300, retime='optimal'),
            knot_times=[0.0, 1.0])


@pytest.mark.parametrize('value', [5e-324, 1e-300, 1e-151])
def test_a_positive_limit_below_the_floor_is_refused(value):
    with pytest.raises(PlanningError, match='limits.max_angular_acceleration: must be 0'):
        Limits(max_angular_acceleration=value)


def test_the_smallest_limits_on_a_motion_they_do_not_bound_leave_its_timing_alone():
    """
    A translation at the smallest angular limits has omega_s = alpha_s = 0 everywhere.

    W^2 / |omega_s|^2 is then inf and alpha_s / A is 0, so the timing is the one without them
    (no NaN from 0 / 0 or 0 inf).
    """
    times = np.array([0.0, 0.5, 1.0, 1.5])
    points = [[0.0, 0.0, 0.0], [0.3, 0.1, 0.0], [0.5, 0.4, 0.1], [0.6, 0.5, 0.3]]
    request = WaypointRequest(times, np.tile([1.0, 0.0, 0.0, 0.0], (4, 1)), np.array(points),
                              'map', PlanOptions())
    linear = {'max_linear_velocity': 0.4, 'max_linear_acceleration': 0.8}
    alone = build_trajectory(with_limits(request, **linear))
    smallest = build_trajectory(with_limits(request, max_angular_velocity=MIN_LIMIT,
                                            max_angular_acceleration=MIN_LIMIT, **linear))
    assert alone.duration > times[-1]           # the linear limits bind
    assert smallest.duration == alone.duration
    t = np.linspace(0.0, alone.duration, 301)
    assert np.array_equal(smallest.sample(t).p, alone.sample(t).p)
