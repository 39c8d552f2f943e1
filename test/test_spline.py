"""The clamped cubic spline of section 3.2 against scipy's CubicSpline."""

from hypothesis import given, settings, strategies as st
import numpy as np
from orientation_planner.errors import PlanningError
from orientation_planner.core.spline import ClampedCubicSpline
import pytest
from scipy.interpolate import CubicSpline

TIMES = np.array([0.0, 0.4, 1.5, 1.9, 3.0, 4.2, 4.5])
VALUES = np.array([[0.0, 1.0, -0.5, 0.2],
                   [0.7, 0.8, -0.1, 0.3],
                   [-0.2, 0.5, 0.6, -0.4],
                   [0.1, 0.3, 0.9, -0.8],
                   [1.2, -0.6, 0.2, 0.0],
                   [0.4, -0.9, -0.3, 0.5],
                   [0.0, -1.0, 0.1, 0.9]])
START = np.array([0.5, -1.0, 0.0, 2.0])
END = np.array([-0.3, 0.0, 1.5, -0.7])


def reference(times, values, start, end):
    """Scipy's clamped spline: first derivatives start and end at the two ends."""
    return CubicSpline(times, values, axis=0, bc_type=((1, start), (1, end)))


def dense(times, n=400):
    """Sample times over the knot range, the knots included."""
    return np.union1d(np.linspace(times[0], times[-1], n), times)


@pytest.mark.parametrize('slopes', ['zero', 'nonzero'])
@pytest.mark.parametrize('count', [2, 3, 4, 7])
def test_matches_scipy_all_orders(slopes, count):
    times, values = TIMES[:count], VALUES[:count]
    start, end = (np.zeros(4), np.zeros(4)) if slopes == 'zero' else (START, END)
    ours = ClampedCubicSpline(times, values, None if slopes == 'zero' else start,
                              None if slopes == 'zero' else end)
    theirs = reference(times, values, start, end)
    t = dense(times)
    out = ours.evaluate(t)
    assert out.shape == (4, len(t), 4)
    scale = np.abs(values).max() + np.abs(start).max()
    for order in range(4):
        expected = theirs(t, order)
        np.testing.assert_allclose(out[order], expected,
                                   atol=1e-10 * scale * (1 + np.abs(expected).max()))


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 8), st.integers(0, 2 ** 32 - 1))
def test_matches_scipy_random(count, seed):
    rng = np.random.default_rng(seed)
    times = np.cumsum(np.r_[rng.uniform(-2, 2), rng.uniform(0.05, 2.0, count - 1)])
    values = rng.uniform(-3, 3, (count, 3))
    start, end = rng.uniform(-5, 5, 3), rng.uniform(-5, 5, 3)
    ours = ClampedCubicSpline(times, values, start, end).evaluate(dense(times, 200))
    theirs = reference(times, values, start, end)
    for order in range(3):
        expected = theirs(dense(times, 200), order)
        np.testing.assert_allclose(ours[order], expected,
                                   atol=1e-9 * (1 + np.abs(expected).max()))


def test_interpolates_knots_and_end_slopes():
    spline = ClampedCubicSpline(TIMES, VALUES, START, END)
    y, dy, _, _ = spline.evaluate(TIMES)
    np.testing.assert_allclose(y, VALUES, atol=1e-13)
    np.testing.assert_allclose(dy[0], START, atol=1e-12)
    np.testing.assert_allclose(dy[-1], END, atol=1e-12)
    assert spline.dimension == 4


def test_default_end_slopes_are_zero():
    y, dy, _, _ = ClampedCubicSpline(TIMES, VALUES).evaluate(TIMES[[0, -1]])
    np.testing.assert_allclose(dy, 0.0, atol=1e-13)


def test_c2_continuity_at_knots():
    spline = ClampedCubicSpline(TIMES, VALUES, START, END)
    h = 1e-8
    left = spline.evaluate(TIMES[1:-1] - h)
    right = spline.evaluate(TIMES[1:-1] + h)
    for order, tol in ((0, 1e-6), (1, 1e-6), (2, 1e-5)):
        np.testing.assert_allclose(left[order], right[order], atol=tol)
    # The third derivative jumps (a cubic spline is C2, not C3): the check above is not empty.
    assert np.abs(left[3] - right[3]).max() > 0.1


def test_hold_outside_the_knot_range():
    spline = ClampedCubicSpline(TIMES, VALUES, START, END)
    out = spline.evaluate([TIMES[0] - 5.0, TIMES[0] - 1e-9, TIMES[-1] + 1e-9, TIMES[-1] + 5.0])
    np.testing.assert_allclose(out[0][:2], VALUES[[0, 0]], atol=1e-8)
    np.testing.assert_allclose(out[0][2:], VALUES[[-1, -1]], atol=1e-8)
    np.testing.assert_array_equal(out[1:], 0.0)


def test_scalar_time():
    out = ClampedCubicSpline(TIMES, VALUES).evaluate(0.4)
    assert out.shape == (4, 1, 4)
    np.testing.assert_allclose(out[0, 0], VALUES[1], atol=1e-13)


@pytest.mark.parametrize('times', [[0.0, 1.0, 1.0, 2.0], [0.0, 2.0, 1.0, 3.0]])
def test_non_increasing_times_rejected(times):
    with pytest.raises(PlanningError, match='waypoint 2: t must increase'):
        ClampedCubicSpline(times, np.zeros((4, 2)))


@pytest.mark.parametrize('times, values', [([0.0], [[1.0]]), ([0.0, 1.0], [[1.0], [2.0], [3.0]]),
                                           ([0.0, 1.0], [1.0, 2.0])])
def test_bad_shapes_rejected(times, values):
    with pytest.raises(PlanningError, match='spline'):
        ClampedCubicSpline(times, values)
