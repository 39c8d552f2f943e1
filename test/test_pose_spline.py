"""PoseSpline: the position and orientation splines of one waypoint set, solved as one."""

import numpy as np
from orientation_planner.core import quaternion as quat
from orientation_planner.errors import PlanningError
from orientation_planner.core.orientation import QuaternionSpline
from orientation_planner.core.pose_spline import PoseSpline
from orientation_planner.core.position import SplinePath
from orientation_planner.core.trajectory import PoseTrajectory
from orientation_planner.core.waypoints import build_trajectory, PlanOptions, WaypointRequest
import pytest

RNG = np.random.default_rng(7)
TIMES = np.cumsum(np.r_[0.0, RNG.uniform(0.2, 1.5, 11)])
POINTS = np.cumsum(RNG.normal(0.0, 0.4, (12, 3)), axis=0)
QUATS = quat.from_rotvec(np.cumsum(RNG.normal(0.0, 0.5, (12, 3)), axis=0))
V0, W0 = np.array([0.3, -0.2, 0.1]), np.array([0.5, 0.0, -0.4])
#: inside, at the knots and outside the range (held ends at rest)
T = np.concatenate([np.linspace(-0.5, TIMES[-1] + 0.5, 777), TIMES])


def _close(got, expected):
    for g, e in zip(got, expected):
        np.testing.assert_allclose(g, e, rtol=0, atol=1e-12)


def test_one_spline_gives_what_the_two_classes_give():
    pose = PoseSpline(TIMES, POINTS, QUATS, V0, W0)
    (p, v, a), (q, omega, alpha) = pose.evaluate(T)
    _close((p, v, a), SplinePath(TIMES, POINTS, V0).evaluate(T))
    _close((q, omega, alpha), QuaternionSpline(TIMES, QUATS, W0).evaluate(T))
    # its two views sample the same values one at a time
    _close((p, v, a), pose.position.evaluate(T))
    _close((q, omega, alpha), pose.orientation.evaluate(T))
    assert pose.duration == pose.orientation.duration == pytest.approx(TIMES[-1])
    first = 777                                             # T[777] is the first knot
    np.testing.assert_allclose((v[first], omega[first]), (V0, W0), atol=1e-12)
    assert not v[0].any() and not omega[0].any()            # held at rest before the start


def test_t_is_on_the_clock_of_the_knot_times():
    shifted = PoseSpline(TIMES + 5.0, POINTS, QUATS)
    assert shifted.start_time == shifted.position.start_time == shifted.orientation.start_time
    (p, _, _), (q, _, _) = shifted.evaluate(TIMES + 5.0)
    _close((p, np.abs(np.sum(q * QUATS, axis=1))), (POINTS, np.ones(len(TIMES))))
    unshifted = PoseSpline(TIMES, POINTS, QUATS).evaluate(T)
    for ours, expected in zip(shifted.evaluate(T + 5.0), unshifted):   # held ends included
        for got, value in zip(ours, expected):
            np.testing.assert_allclose(got, value, rtol=0, atol=1e-9)


def test_long_samplings_go_in_chunks():
    t = np.linspace(0.0, TIMES[-1], 20_001)                 # more than one CHUNK
    pose = PoseSpline(TIMES, POINTS, QUATS)
    (p, _, _), (q, _, _) = pose.evaluate(t)
    _close((p, q), (pose.position.evaluate(t)[0], pose.orientation.evaluate(t)[0]))


def test_bad_waypoints_are_refused_as_the_two_classes_refuse_them():
    flipped = QUATS.copy()
    flipped[5] = -flipped[4]            # without sign alignment the norm falls to ~0
    for args, kwargs in (((TIMES, POINTS, flipped), {'shortest_path': False}),
                         ((TIMES, POINTS[:-1], QUATS), {}),
                         ((TIMES[::-1], POINTS, QUATS), {}),
                         ((TIMES, POINTS, QUATS * 2.0), {})):
        with pytest.raises(PlanningError) as ours:
            PoseSpline(*args, **kwargs)
        with pytest.raises(PlanningError) as theirs:
            QuaternionSpline(args[0], args[2], **kwargs)
            SplinePath(args[0], args[1])
        assert str(ours.value) == str(theirs.value)


def test_default_plans_sample_the_shared_spline():
    request = WaypointRequest(TIMES, QUATS, POINTS, 'world', PlanOptions())
    planned = build_trajectory(request)
    assert isinstance(planned._joint, PoseSpline)
    apart = PoseTrajectory(SplinePath(TIMES, POINTS), QuaternionSpline(TIMES, QUATS),
                           knot_times=TIMES)
    got, expected = planned.sample(T), apart.sample(T)
    _close([getattr(got, f) for f in 'p v a q omega alpha'.split()],
           [getattr(expected, f) for f in 'p v a q omega alpha'.split()])
    other = build_trajectory(WaypointRequest(TIMES, QUATS, POINTS, 'world',
                                             PlanOptions(orientation_method='slerp')))
    assert other._joint is None


def test_velocities_are_the_derivatives_of_the_poses():
    """v, a against finite differences of p; omega, alpha against those of R(t) (via q)."""
    pose = PoseSpline(TIMES, POINTS, QUATS, V0, W0)
    t, h = np.linspace(0.01, TIMES[-1] - 0.01, 301), 1e-5
    (p, v, a), (q, omega, alpha) = pose.evaluate(t)
    (p_plus, v_plus, _), (q_plus, omega_plus, _) = pose.evaluate(t + h)
    (p_minus, v_minus, _), (q_minus, omega_minus, _) = pose.evaluate(t - h)
    np.testing.assert_allclose((p_plus - p_minus) / (2 * h), v, atol=1e-6)
    np.testing.assert_allclose((v_plus - v_minus) / (2 * h), a, atol=1e-4)
    turn = quat.multiply(q_plus, quat.conjugate(q_minus))     # fixed frame: q+ = turn q-
    np.testing.assert_allclose(2.0 * quat.log(turn) / (2 * h), omega, atol=1e-6)
    np.testing.assert_allclose((omega_plus - omega_minus) / (2 * h), alpha, atol=1e-4)
