"""Unit tests of the position paths (plain numpy, no ROS)."""

import numpy as np
from orientation_planner.errors import PlanningError
from orientation_planner.core.position import (ArcPath, HelixPath, HoldPath, LinePath,
                                               PiecewiseLinePath, SplinePath)
from orientation_planner.core.timing import LAWS
import pytest
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

EXACT = 1e-12
FD_STEP = 1e-5

# A rotation that tilts the arc tests' plane out of xy, so no test relies on axis alignment.
TILT = Rotation.from_rotvec([0.3, -0.5, 0.2]).as_matrix()
ARC_CENTER = np.array([0.2, -0.1, 0.4])


def on_circle(angle, radius=0.8):
    """Point at ``angle`` rad on the tilted test circle around ARC_CENTER."""
    return ARC_CENTER + TILT @ (radius * np.array([np.cos(angle), np.sin(angle), 0.0]))


WAYPOINT_TIMES = np.array([0.0, 1.0, 2.5, 4.0])
WAYPOINTS = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, -0.2], [1.5, -0.5, 0.3], [0.2, 0.1, 1.0]])


def make_paths():
    """Name -> (path, expected start, expected end, knot times to avoid in finite differences)."""
    return {
        'line': (LinePath([0.1, -0.2, 0.3], [1.0, 2.0, -0.5], 2.0),
                 [0.1, -0.2, 0.3], [1.0, 2.0, -0.5], [0.0, 2.0]),
        'line_quintic': (LinePath([0.1, -0.2, 0.3], [1.0, 2.0, -0.5], 1.5, law='quintic'),
                         [0.1, -0.2, 0.3], [1.0, 2.0, -0.5], [0.0, 1.5]),
        'piecewise': (PiecewiseLinePath(WAYPOINT_TIMES, WAYPOINTS),
                      WAYPOINTS[0], WAYPOINTS[-1], WAYPOINT_TIMES),
        'arc_center': (ArcPath(on_circle(0.3), on_circle(2.2), 2.0, center=ARC_CENTER),
                       on_circle(0.3), on_circle(2.2), [0.0, 2.0]),
        'arc_via': (ArcPath(on_circle(0.3), on_circle(5.0), 3.0, law='harmonic',
                            via=on_circle(3.5)),
                    on_circle(0.3), on_circle(5.0), [0.0, 3.0]),
        'helix': (HelixPath([0.1, 0.2, -0.3], 0.5, np.pi, 0.2, 3.0, phase=0.4),
                  [0.1 + 0.5 * np.cos(0.4), 0.2 + 0.5 * np.sin(0.4), -0.3],
                  [0.1 + 0.5 * np.cos(3 * np.pi + 0.4), 0.2 + 0.5 * np.sin(3 * np.pi + 0.4),
                   -0.3 + 0.6], [0.0, 3.0]),
        'spline': (SplinePath(WAYPOINT_TIMES, WAYPOINTS, start_velocity=[0.5, 0.0, -0.3],
                              end_velocity=[0.0, 0.2, 0.1]),
                   WAYPOINTS[0], WAYPOINTS[-1], WAYPOINT_TIMES),
        'hold': (HoldPath([0.3, -0.4, 1.2], 2.0), [0.3, -0.4, 1.2], [0.3, -0.4, 1.2], [0.0, 2.0]),
    }


PATHS = make_paths()
STOPPING = ['line', 'line_quintic', 'piecewise', 'arc_center', 'arc_via', 'hold']


def interior_times(duration, knots, n=41):
    """Sample times in (0, duration) at least 1e-3 s away from every knot."""
    t = np.linspace(0.0, duration, n)[1:-1]
    return t[np.min(np.abs(t[:, None] - np.asarray(knots)[None, :]), axis=1) > 1e-3]


@pytest.mark.parametrize('name', PATHS)
def test_endpoints_are_hit_exactly(name):
    path, start, end, _ = PATHS[name]
    p, _, _ = path.evaluate([0.0, path.duration])
    np.testing.assert_allclose(p[0], start, rtol=0, atol=EXACT)
    np.testing.assert_allclose(p[1], end, rtol=0, atol=EXACT)


@pytest.mark.parametrize('name', PATHS)
def test_derivatives_match_finite_differences(name):
    path, _, _, knots = PATHS[name]
    t = interior_times(path.duration, knots)
    p, v, a = path.evaluate(t)
    p_plus, v_plus, _ = path.evaluate(t + FD_STEP)
    p_minus, v_minus, _ = path.evaluate(t - FD_STEP)
    v_fd = (p_plus - p_minus) / (2 * FD_STEP)
    a_fd = (v_plus - v_minus) / (2 * FD_STEP)
    np.testing.assert_allclose(v, v_fd, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(v).max()))
    np.testing.assert_allclose(a, a_fd, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(a).max()))
    if name != 'hold':
        assert np.abs(v).max() > 0.1 and np.abs(a).max() > 0.1  # the check is not vacuous


@pytest.mark.parametrize('name', STOPPING + ['spline'])
def test_velocity_is_zero_at_the_ends(name):
    path = PATHS[name][0]
    if name == 'spline':
        path = SplinePath(WAYPOINT_TIMES, WAYPOINTS)   # default: clamped with zero velocity
    _, v, _ = path.evaluate([0.0, path.duration])
    np.testing.assert_allclose(v, 0.0, rtol=0, atol=EXACT)


@pytest.mark.parametrize('law', ['quintic', 'septic', 'cycloidal'])
def test_acceleration_is_zero_at_the_ends_for_laws_with_zero_end_s2(law):
    for path in (LinePath([0, 0, 0], [1, 2, 3], 2.0, law=law),
                 ArcPath(on_circle(0.0), on_circle(2.0), 2.0, law=law, center=ARC_CENTER),
                 PiecewiseLinePath(WAYPOINT_TIMES, WAYPOINTS, law=law)):
        _, v, a = path.evaluate([0.0, path.duration])
        np.testing.assert_allclose(v, 0.0, rtol=0, atol=EXACT)
        np.testing.assert_allclose(a, 0.0, rtol=0, atol=1e-9)


@pytest.mark.parametrize('name', PATHS)
def test_holds_outside_the_range(name):
    path, start, end, _ = PATHS[name]
    before = [-10.0, -1.0, -1e-9]
    after = [path.duration + 1e-9, path.duration + 1.0, path.duration + 100.0]
    p, v, a = path.evaluate(before + after)
    np.testing.assert_allclose(p[:3], np.tile(start, (3, 1)), rtol=0, atol=EXACT)
    np.testing.assert_allclose(p[3:], np.tile(end, (3, 1)), rtol=0, atol=EXACT)
    assert np.all(v == 0.0) and np.all(a == 0.0)


@pytest.mark.parametrize('name', PATHS)
def test_scalar_and_array_input_shapes(name):
    path = PATHS[name][0]
    t = np.linspace(-0.5, path.duration + 0.5, 17)
    for sample in (path.evaluate(0.3), path.evaluate(np.float64(0.3)), path.evaluate([0.3])):
        assert [x.shape for x in sample] == [(1, 3)] * 3
    batch = path.evaluate(t)
    assert [x.shape for x in batch] == [(17, 3)] * 3
    one_by_one = [np.concatenate(x) for x in zip(*(path.evaluate(ti) for ti in t))]
    for got, expected in zip(batch, one_by_one):
        np.testing.assert_array_equal(got, expected)
    with pytest.raises(PlanningError, match='shape'):
        path.evaluate(np.zeros((2, 2)))


@pytest.mark.parametrize('law', LAWS)
def test_line_stays_on_the_segment_and_follows_the_law(law):
    start, end = np.array([0.1, -0.2, 0.3]), np.array([1.0, 2.0, -0.5])
    path = LinePath(start, end, 2.0, law=law)
    t = np.linspace(0.0, 2.0, 201)
    p, v, _ = path.evaluate(t)
    d = end - start
    lam = (p - start) @ d / (d @ d)
    np.testing.assert_allclose(p, start + lam[:, None] * d, rtol=0, atol=EXACT)
    assert np.all(lam >= 0.0) and np.all(lam <= 1.0) and np.all(np.diff(lam) >= 0.0)
    np.testing.assert_allclose(np.cross(v, d), 0.0, atol=EXACT)
    np.testing.assert_allclose(p[100], (start + end) / 2, rtol=0, atol=EXACT)  # symmetric laws


def test_line_cubic_closed_form():
    start, end, duration = np.array([1.0, 0.0, 0.0]), np.array([0.0, 3.0, 2.0]), 2.5
    t = np.linspace(0.0, duration, 11)
    tau = t / duration
    p, v, a = LinePath(start, end, duration).evaluate(t)
    d = end - start
    np.testing.assert_allclose(p, start + np.outer(3 * tau ** 2 - 2 * tau ** 3, d), atol=EXACT)
    np.testing.assert_allclose(v, np.outer((6 * tau - 6 * tau ** 2) / duration, d), atol=EXACT)
    np.testing.assert_allclose(a, np.outer((6 - 12 * tau) / duration ** 2, d), atol=EXACT)


def test_piecewise_line_stops_at_every_waypoint_and_stays_on_each_segment():
    path = PATHS['piecewise'][0]
    p, v, _ = path.evaluate(WAYPOINT_TIMES)
    np.testing.assert_allclose(p, WAYPOINTS, rtol=0, atol=EXACT)
    np.testing.assert_allclose(v, 0.0, rtol=0, atol=EXACT)
    for k in range(len(WAYPOINT_TIMES) - 1):
        t0, t1 = WAYPOINT_TIMES[k], WAYPOINT_TIMES[k + 1]
        a, b = WAYPOINTS[k], WAYPOINTS[k + 1]
        p, v, _ = path.evaluate(np.linspace(t0, t1, 51))
        lam = (p - a) @ (b - a) / ((b - a) @ (b - a))
        np.testing.assert_allclose(p, a + lam[:, None] * (b - a), rtol=0, atol=EXACT)
        assert np.all((lam >= 0) & (lam <= 1))
        # each segment runs its own timing law: halfway in time is halfway in space
        np.testing.assert_allclose(path.evaluate((t0 + t1) / 2)[0][0], (a + b) / 2, atol=EXACT)
        # peak cubic speed 1.5 |b - a| / h on each segment's own interval
        speed = np.linalg.norm(path.evaluate((t0 + t1) / 2)[1][0])
        assert speed == pytest.approx(1.5 * np.linalg.norm(b - a) / (t1 - t0), rel=1e-12)


@pytest.mark.parametrize('shift', [1.5, -2.0])
def test_waypoint_paths_take_t_on_the_clock_of_their_times(shift):
    times = WAYPOINT_TIMES + shift
    for path in (PiecewiseLinePath(times, WAYPOINTS), SplinePath(times, WAYPOINTS)):
        assert path.start_time == times[0]
        assert path.duration == pytest.approx(WAYPOINT_TIMES[-1] - WAYPOINT_TIMES[0], rel=1e-12)
        np.testing.assert_allclose(path.evaluate(times)[0], WAYPOINTS, rtol=0, atol=EXACT)
        for t, held in (([times[0] - 5.0, times[0] - 0.7, times[0] - 1e-9], WAYPOINTS[0]),
                        ([times[-1] + 1e-9, times[-1] + 0.7, times[-1] + 5.0], WAYPOINTS[-1])):
            p, v, a = path.evaluate(t)
            np.testing.assert_allclose(p, np.tile(held, (3, 1)), rtol=0, atol=EXACT)
            assert np.all(v == 0.0) and np.all(a == 0.0)


def test_arc_around_center_keeps_radius_plane_and_takes_the_shorter_way():
    start, end = on_circle(0.3), on_circle(2.2)
    path = ArcPath(start, end, 2.0, center=ARC_CENTER)
    p, v, a = path.evaluate(np.linspace(0.0, 2.0, 101))
    normal = TILT[:, 2]
    np.testing.assert_allclose(np.linalg.norm(p - ARC_CENTER, axis=1), 0.8, rtol=0, atol=EXACT)
    np.testing.assert_allclose((p - ARC_CENTER) @ normal, 0.0, atol=EXACT)
    np.testing.assert_allclose(v @ normal, 0.0, atol=EXACT)
    np.testing.assert_allclose(a @ normal, 0.0, atol=EXACT)
    assert path.radius == pytest.approx(0.8, rel=1e-14)
    assert path.angle == pytest.approx(1.9, rel=1e-12)
    np.testing.assert_allclose(path.evaluate(1.0)[0][0], on_circle(1.25), atol=EXACT)
    # going the other way round, the shorter arc is now clockwise about the normal
    back = ArcPath(end, start, 2.0, center=ARC_CENTER)
    np.testing.assert_allclose(back.evaluate(1.0)[0][0], on_circle(1.25), atol=EXACT)
    np.testing.assert_allclose(back.normal, -normal, atol=EXACT)


def test_arc_angle_follows_the_timing_law():
    path = ArcPath(on_circle(0.0), on_circle(np.pi / 2), 2.0, center=ARC_CENTER)
    tau = np.linspace(0.0, 1.0, 21)
    p, v, a = path.evaluate(2.0 * tau)
    phi = (np.pi / 2) * (3 * tau ** 2 - 2 * tau ** 3)
    expected = np.array([on_circle(x) for x in phi])
    np.testing.assert_allclose(p, expected, rtol=0, atol=EXACT)
    speed = 0.8 * (np.pi / 2) * (6 * tau - 6 * tau ** 2) / 2.0
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), speed, rtol=0, atol=EXACT)


@pytest.mark.parametrize('via_angle, end_angle', [(3.5, 5.0), (-1.0, -2.5), (1.0, 1.2)])
def test_arc_via_passes_through_via_in_order(via_angle, end_angle):
    start, via, end = on_circle(0.3), on_circle(via_angle), on_circle(end_angle)
    path = ArcPath(start, end, 1.0, via=via)
    np.testing.assert_allclose(path.center, ARC_CENTER, atol=1e-12)
    assert path.radius == pytest.approx(0.8, rel=1e-12)
    assert path.angle == pytest.approx(abs(end_angle - 0.3), rel=1e-12)
    # cubic law: phi(t*) = angle to via, with 3 tau^2 - 2 tau^3 = fraction solved directly
    fraction = abs(via_angle - 0.3) / abs(end_angle - 0.3)
    roots = np.roots([-2.0, 3.0, 0.0, -fraction])
    tau = roots[(np.abs(roots.imag) < 1e-12) & (roots.real >= 0) & (roots.real <= 1)].real[0]
    np.testing.assert_allclose(path.evaluate(tau)[0][0], via, atol=1e-9)
    p = path.evaluate(np.linspace(0.0, 1.0, 301))[0]
    np.testing.assert_allclose(np.linalg.norm(p - ARC_CENTER, axis=1), 0.8, atol=1e-12)
    np.testing.assert_allclose((p - ARC_CENTER) @ TILT[:, 2], 0.0, atol=1e-12)


def test_arc_accepts_radius_rounding_and_still_hits_the_end():
    start = on_circle(0.0)
    end = ARC_CENTER + (1.0 + 1e-8) * (on_circle(2.0) - ARC_CENTER)
    path = ArcPath(start, end, 1.0, center=ARC_CENTER)
    np.testing.assert_allclose(path.evaluate(1.0)[0][0], end, rtol=0, atol=EXACT)


def test_helix_matches_the_papers_closed_form():
    w = np.pi
    path = HelixPath([0.0, 0.0, 0.0], 0.5, w, 0.2, 4.0)
    t = np.linspace(0.0, 4.0, 81)
    p, v, a = path.evaluate(t)
    np.testing.assert_allclose(p, np.stack([0.5 * np.cos(w * t), 0.5 * np.sin(w * t), 0.2 * t],
                                           axis=1), rtol=0, atol=EXACT)
    np.testing.assert_allclose(v, np.stack([-0.5 * w * np.sin(w * t), 0.5 * w * np.cos(w * t),
                                            np.full_like(t, 0.2)], axis=1), rtol=0, atol=EXACT)
    np.testing.assert_allclose(a, np.stack([-0.5 * w ** 2 * np.cos(w * t),
                                            -0.5 * w ** 2 * np.sin(w * t), 0 * t], axis=1),
                               rtol=0, atol=EXACT)


def test_spline_matches_scipy_clamped_cubic_spline():
    v0, v1 = np.array([0.5, 0.0, -0.3]), np.array([0.0, 0.2, 0.1])
    path = SplinePath(WAYPOINT_TIMES, WAYPOINTS, start_velocity=v0, end_velocity=v1)
    reference = CubicSpline(WAYPOINT_TIMES, WAYPOINTS, bc_type=((1, v0), (1, v1)))
    t = np.linspace(0.0, WAYPOINT_TIMES[-1], 397)
    p, v, a = path.evaluate(t)
    np.testing.assert_allclose(p, reference(t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(v, reference(t, 1), rtol=0, atol=1e-11)
    np.testing.assert_allclose(a, reference(t, 2), rtol=0, atol=1e-10)
    _, v_ends, _ = path.evaluate([0.0, WAYPOINT_TIMES[-1]])
    np.testing.assert_allclose(v_ends, [v0, v1], rtol=0, atol=EXACT)
    np.testing.assert_allclose(path.evaluate(WAYPOINT_TIMES)[0], WAYPOINTS, rtol=0, atol=EXACT)


def test_hold_is_constant():
    p, v, a = HoldPath([0.3, -0.4, 1.2], 2.0).evaluate(np.linspace(-1.0, 3.0, 9))
    np.testing.assert_array_equal(p, np.tile([0.3, -0.4, 1.2], (9, 1)))
    assert np.all(v == 0.0) and np.all(a == 0.0)


def test_planning_error_is_a_value_error():
    assert issubclass(PlanningError, ValueError)


@pytest.mark.parametrize('build, pattern', [
    (lambda: LinePath([0, np.nan, 0], [1, 1, 1], 1.0), r'start: must be finite, got \[0, nan'),
    (lambda: LinePath([0, 0], [1, 1, 1], 1.0), r'start: must be 3 numbers'),
    (lambda: LinePath([0, 0, 0], [1, 1, 1], -1.0), r'duration: .*positive.*-1'),
    (lambda: LinePath([0, 0, 0], [1, 1, 1], np.inf), r'duration: .*inf'),
    (lambda: LinePath([0, 0, 0], [1, 1, 1], 1.0, law='linear'), r"unknown law 'linear'"),
    (lambda: HoldPath([0, 0, 0], 0.0), r'duration: .*positive.*0'),
    (lambda: PiecewiseLinePath([0, 1, 1, 2], np.zeros((4, 3))),
     r'waypoint 2: t must increase, got 1\.0 after 1\.0'),
    (lambda: SplinePath([0, 2, 1], np.zeros((3, 3))), r'waypoint 2: t must increase'),
    (lambda: SplinePath([0, 1, 2, 3], [[0, 0, 0], [1, 1, 1], [np.nan, 0, 0], [2, 2, 2]]),
     r'waypoint 2: position must be finite, got \[nan, 0, 0\]'),
    (lambda: PiecewiseLinePath([0, np.nan], np.zeros((2, 3))), r'waypoint 1: t must be finite'),
    (lambda: SplinePath([0, 1, 2], np.zeros((3, 2))), r'positions of shape \(n, 3\)'),
    (lambda: SplinePath([0], np.zeros((1, 3))), r'n >= 2'),
    (lambda: SplinePath([0, 1], np.zeros((2, 3)), start_velocity=[0, 0, np.nan]),
     r'start_velocity: must be finite'),
    (lambda: ArcPath([1, 0, 0], [-1, 0, 0], 1.0, center=[0, 0, 0]), r'collinear.*via'),
    (lambda: ArcPath([1, 0, 0], [0, 1.1, 0], 1.0, center=[0, 0, 0]),
     r'center: \|start - center\| = 1\.0 and \|end - center\| = 1\.1'),
    (lambda: ArcPath([1, 0, 0], [0, 1, 0], 1.0, center=[1, 0, 0]), r'center: must differ'),
    (lambda: ArcPath([1, 0, 0], [0, 1, 0], 1.0), r'exactly one of center and via'),
    (lambda: ArcPath([1, 0, 0], [0, 1, 0], 1.0, center=[0, 0, 0], via=[0.6, 0.8, 0]),
     r'exactly one of center and via'),
    (lambda: ArcPath([0, 0, 0], [2, 2, 2], 1.0, via=[1, 1, 1]), r'via: .*collinear'),
    (lambda: ArcPath([0, 0, 0], [2, 2, 2], 0.0, via=[1, 0, 1]), r'duration'),
    (lambda: HelixPath([0, 0, 0], -0.5, 1.0, 0.2, 1.0), r'radius: must be >= 0, got -0\.5'),
    (lambda: HelixPath([0, 0, 0], 0.5, np.nan, 0.2, 1.0), r'angular_rate: must be finite'),
    (lambda: HelixPath([0, 0, 0], 0.5, 1.0, 'up', 1.0), r"climb_rate: must be a number, got 'up'"),
    (lambda: HelixPath([0, 0, 0], 0.5, 1.0, 0.2, -2.0), r'duration: .*-2'),
])
def test_bad_input_raises_planning_error_naming_the_problem(build, pattern):
    with pytest.raises(PlanningError, match=pattern):
        build()
