"""Pose trajectories: one clock, holding, time scaling to meet limits, uniform sampling."""

import numpy as np
from orientation_planner.errors import PlanningError
from orientation_planner.core.chain import Chain
from orientation_planner.core.orientation import PointToPoint, QuaternionSpline
from orientation_planner.core.position import HelixPath, LinePath, SplinePath
from orientation_planner.core.trajectory import (Limits, PoseTrajectory, StartState,
                                                 TrajectorySample)
import pytest
from scipy.spatial.transform import Rotation

Q0 = Rotation.from_rotvec([0.3, -0.8, 0.5]).as_quat()[[3, 0, 1, 2]]
QF = Rotation.from_rotvec([-1.1, 0.4, 1.6]).as_quat()[[3, 0, 1, 2]]
P0, P1 = np.array([0.5, 0.0, 0.0]), np.array([0.0, 0.5, 0.5])


def line_and_turn(position_duration=2.0, orientation_duration=3.0, limits=None):
    """Build a straight line and a point-to-point turn, possibly of different durations."""
    return PoseTrajectory(LinePath(P0, P1, position_duration),
                          PointToPoint(Q0, QF, orientation_duration), limits=limits,
                          knot_times=[0.0, orientation_duration])


def dense_peaks(trajectory, n=20001):
    """Largest |omega|, |alpha|, |v|, |a| over the trajectory, from n samples."""
    s = trajectory.sample(np.linspace(0.0, trajectory.duration, n))
    return tuple(float(np.linalg.norm(x, axis=1).max()) for x in (s.omega, s.alpha, s.v, s.a))


def test_sample_shapes():
    trajectory = line_and_turn()
    s = trajectory.sample(np.linspace(0.0, 3.0, 7))
    assert isinstance(s, TrajectorySample) and len(s) == 7
    assert s.t.shape == (7,)
    for x in (s.p, s.v, s.a, s.omega, s.alpha):
        assert x.shape == (7, 3)
    assert s.q.shape == (7, 4)
    one = trajectory.sample(1.0)
    assert len(one) == 1 and one.q.shape == (1, 4) and one.p.shape == (1, 3)


def test_one_clock_and_shorter_part_holds():
    trajectory = line_and_turn(2.0, 3.0)
    assert trajectory.duration == pytest.approx(3.0)
    s = trajectory.sample([0.0, 1.0, 2.0, 2.5, 3.0])
    np.testing.assert_allclose(s.p[0], P0, atol=1e-12)
    np.testing.assert_allclose(s.p[2:], np.repeat(P1[None], 3, 0), atol=1e-12)
    np.testing.assert_allclose(s.v[3:], 0.0, atol=1e-12)
    assert np.linalg.norm(s.omega[3]) > 0.1     # the turn goes on while the position holds
    np.testing.assert_allclose(s.q[1], PointToPoint(Q0, QF, 3.0).evaluate(1.0)[0][0], atol=1e-12)


def test_hold_before_and_after():
    trajectory = line_and_turn()
    start, end = trajectory.sample([0.0, 3.0]).state(0), trajectory.sample(3.0).state(0)
    for t, state in ((-2.0, start), (-1e-9, start), (3.0 + 1e-9, end), (10.0, end)):
        s = trajectory.sample(t)
        np.testing.assert_allclose(s.p[0], state.position, atol=1e-8)
        np.testing.assert_allclose(s.q[0], state.orientation, atol=1e-8)
        for x in (s.v, s.a, s.omega, s.alpha):
            np.testing.assert_array_equal(x, 0.0)


def test_state_of_a_sample():
    s = line_and_turn().sample([0.5, 1.5])
    state = s.state(1)
    assert isinstance(state, StartState)
    np.testing.assert_array_equal(state.position, s.p[1])
    np.testing.assert_array_equal(state.velocity, s.v[1])
    np.testing.assert_array_equal(state.orientation, s.q[1])
    np.testing.assert_array_equal(state.omega, s.omega[1])
    state.position[0] = 99.0
    assert s.p[1, 0] != 99.0   # a copy


def test_peaks_property_matches_dense_sampling():
    trajectory = line_and_turn()
    w, a, v, acc = dense_peaks(trajectory)
    peaks = trajectory.peaks
    assert peaks.angular_velocity == pytest.approx(w, rel=1e-5)
    assert peaks.angular_acceleration == pytest.approx(a, rel=1e-4)
    assert peaks.linear_velocity == pytest.approx(v, rel=1e-5)
    assert peaks.linear_acceleration == pytest.approx(acc, rel=1e-4)
    # |omega| of a symmetric rest-to-rest law peaks in the middle of the turn.
    assert peaks.angular_velocity_time == pytest.approx(1.5, abs=2e-3)


def test_no_limits_no_scaling():
    trajectory = line_and_turn(limits=Limits())
    assert trajectory.time_scale == 1.0 and trajectory.duration == pytest.approx(3.0)
    w, a, v, acc = dense_peaks(trajectory)
    loose = Limits(max_angular_velocity=2 * w, max_angular_acceleration=2 * a,
                   max_linear_velocity=2 * v, max_linear_acceleration=2 * acc)
    trajectory = line_and_turn(limits=loose)
    assert trajectory.time_scale == 1.0 and trajectory.duration == pytest.approx(3.0)


@pytest.mark.parametrize('field, index, power', [
    ('max_angular_velocity', 0, 1), ('max_angular_acceleration', 1, 2),
    ('max_linear_velocity', 2, 1), ('max_linear_acceleration', 3, 2)])
def test_limit_met_by_time_scaling(field, index, power):
    peak = dense_peaks(line_and_turn())[index]
    limit = peak / 4.0
    trajectory = line_and_turn(limits=Limits(**{field: limit}))
    # Velocities scale by 1/k, accelerations by 1/k^2: k = 4 or sqrt(4) = 2.
    k = 4.0 ** (1.0 / power)
    assert k <= trajectory.time_scale <= k * 1.005
    assert trajectory.duration == pytest.approx(3.0 * trajectory.time_scale)
    scaled_peak = dense_peaks(trajectory)[index]
    assert scaled_peak <= limit
    assert scaled_peak >= 0.99 * limit     # slowed down no more than needed
    np.testing.assert_allclose(trajectory.knot_times, [0.0, 3.0 * trajectory.time_scale])


def test_several_limits_the_strictest_wins():
    w, a, _, _ = dense_peaks(line_and_turn())
    trajectory = line_and_turn(limits=Limits(max_angular_velocity=w / 1.5,
                                             max_angular_acceleration=a / 9.0))
    assert 3.0 <= trajectory.time_scale <= 3.0 * 1.005      # sqrt(9) > 1.5
    peaks = dense_peaks(trajectory)
    assert peaks[0] <= w / 1.5 and peaks[1] <= a / 9.0


def test_time_scaling_keeps_the_path():
    plain = line_and_turn()
    w = dense_peaks(plain)[0]
    scaled = line_and_turn(limits=Limits(max_angular_velocity=w / 2.5))
    k = scaled.time_scale
    t = np.linspace(-0.5, 3.5, 41)
    a, b = plain.sample(t), scaled.sample(k * t)
    np.testing.assert_allclose(b.q, a.q, atol=1e-12)
    np.testing.assert_allclose(b.p, a.p, atol=1e-12)
    np.testing.assert_allclose(b.omega, a.omega / k, atol=1e-12)
    np.testing.assert_allclose(b.v, a.v / k, atol=1e-12)
    np.testing.assert_allclose(b.alpha, a.alpha / k ** 2, atol=1e-12)
    np.testing.assert_allclose(b.a, a.a / k ** 2, atol=1e-12)


KNOTS = np.array([0.0, 0.6, 1.4, 2.0])
KNOT_POINTS = np.array([[0.0, 0.0, 0.0], [0.4, 0.1, 0.0], [0.5, 0.6, 0.2], [0.1, 0.8, 0.5]])
KNOT_QUATS = Rotation.from_rotvec([[0, 0, 0], [0.4, 0.1, 0], [0.9, -0.3, 0.4],
                                   [0.2, 0.5, 1.0]]).as_quat()[:, [3, 0, 1, 2]]
#: Before, inside and after the plan of KNOTS.
NOMINAL = np.linspace(-0.5, 2.5, 301)


def _same_samples(got, expected):
    for name in ('p', 'v', 'a', 'q', 'omega', 'alpha'):
        np.testing.assert_allclose(getattr(got, name), getattr(expected, name), rtol=0,
                                   atol=1e-9, err_msg=name)


def test_parts_on_clocks_of_their_own_start_together_at_the_trajectory_start():
    # t of a PoseTrajectory counts from its start, whatever the clocks of its parts' times.
    def on_knots(shift):
        return PoseTrajectory(SplinePath(KNOTS + shift, KNOT_POINTS),
                              QuaternionSpline(KNOTS + shift, KNOT_QUATS))
    shifted, plain = on_knots(7.0), on_knots(0.0)
    assert shifted.duration == pytest.approx(plain.duration, rel=1e-12)
    _same_samples(shifted.sample(NOMINAL), plain.sample(NOMINAL))
    np.testing.assert_allclose(shifted.sample(0.0).p[0], KNOT_POINTS[0], rtol=0, atol=1e-12)


def test_chain_plays_each_segment_from_its_own_start():
    turn = PointToPoint(KNOT_QUATS[-1], Q0, 1.0)
    plain = Chain([QuaternionSpline(KNOTS, KNOT_QUATS), turn])
    shifted = Chain([QuaternionSpline(KNOTS - 3.0, KNOT_QUATS), turn])
    assert shifted.duration == pytest.approx(3.0, rel=1e-12)
    t = np.linspace(-0.5, 3.5, 401)
    for got, expected in zip(shifted.evaluate(t), plain.evaluate(t)):
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)


def test_limits_on_a_spline_and_helix():
    spline = QuaternionSpline([0.0, 0.5, 1.0, 1.5, 2.0],
                              Rotation.from_rotvec([[0, 0, 0], [0.5, 0.2, 0], [1.0, -0.4, 0.3],
                                                    [0.2, 0.1, 1.2], [0, 0, 2.0]]).as_quat()
                              [:, [3, 0, 1, 2]])
    helix = HelixPath([0, 0, 0], 0.5, np.pi, 0.2, 2.0)
    plain = PoseTrajectory(helix, spline)
    w, a, v, acc = dense_peaks(plain)
    limits = Limits(max_angular_velocity=w / 1.2, max_linear_acceleration=acc / 4.0)
    trajectory = PoseTrajectory(helix, spline, limits=limits)
    assert 2.0 <= trajectory.time_scale <= 2.0 * 1.005
    scaled = dense_peaks(trajectory)
    assert scaled[0] <= limits.max_angular_velocity
    assert scaled[3] <= limits.max_linear_acceleration


@pytest.mark.parametrize('value', [-1.0, np.nan, np.inf])
def test_bad_limits(value):
    with pytest.raises(PlanningError, match='limits.max_angular_acceleration'):
        Limits(max_angular_acceleration=value)


def test_sample_uniform_spacing():
    trajectory = line_and_turn()
    s = trajectory.sample_uniform(100.0)
    assert len(s) == 301
    assert s.t[0] == 0.0 and s.t[-1] == pytest.approx(3.0, abs=1e-12)
    np.testing.assert_allclose(np.diff(s.t), 0.01, atol=1e-12)


def test_sample_uniform_includes_an_uneven_end():
    trajectory = line_and_turn(2.0, 2.995)
    s = trajectory.sample_uniform(100.0)
    np.testing.assert_allclose(np.diff(s.t[:-1]), 0.01, atol=1e-12)
    assert s.t[-1] == pytest.approx(2.995, abs=1e-12)
    assert s.t[-2] == pytest.approx(2.99, abs=1e-12)
    assert len(s) == 301


def test_sample_uniform_on_the_scaled_clock():
    w = dense_peaks(line_and_turn())[0]
    trajectory = line_and_turn(limits=Limits(max_angular_velocity=w / 2.0))
    s = trajectory.sample_uniform(50.0)
    assert s.t[-1] == pytest.approx(trajectory.duration, abs=1e-12)
    assert np.linalg.norm(s.omega, axis=1).max() <= w / 2.0


@pytest.mark.parametrize('rate', [0.0, -10.0, np.nan, np.inf])
def test_sample_uniform_bad_rate(rate):
    with pytest.raises(PlanningError, match='rate'):
        line_and_turn().sample_uniform(rate)
