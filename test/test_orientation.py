"""
Orientation planners (paper section 3) against finite differences of R(t) and scipy.

omega and alpha are checked against central finite differences of the rotation matrix computed by
scipy from the planned quaternions: omega^ = R_dot R^T (eq. 1), alpha = d omega / dt.
"""

from hypothesis import given, settings, strategies as st
import numpy as np
from orientation_planner.errors import PlanningError
from orientation_planner.core.orientation import PiecewiseSlerp, PointToPoint, QuaternionSpline
from orientation_planner.core.timing import LAWS
import pytest
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation, Slerp

UNIT = 1e-12


def wxyz(rotation):
    """Wxyz quaternions of a scipy rotation."""
    return rotation.as_quat()[..., [3, 0, 1, 2]]


def matrices(q):
    """Convert wxyz quaternions, shape (n, 4), to rotation matrices with scipy."""
    return Rotation.from_quat(np.asarray(q)[:, [1, 2, 3, 0]]).as_matrix()


def vee(m):
    """Return the vector of the skew-symmetric part of matrices (n, 3, 3)."""
    a = 0.5 * (m - np.swapaxes(m, -1, -2))
    return np.stack([a[:, 2, 1], a[:, 0, 2], a[:, 1, 0]], -1)


def fd_omega(planner, t, h=1e-5):
    """Omega from (R(t + h) - R(t - h)) / (2 h) R(t)^T, fixed frame."""
    def R(times):
        return matrices(planner.evaluate(times)[0])
    return vee((R(t + h) - R(t - h)) / (2 * h) @ np.swapaxes(R(t), -1, -2))


def fd_alpha(planner, t, h=1e-3):
    """Alpha as the central difference of the finite-difference omega."""
    return (fd_omega(planner, t + h) - fd_omega(planner, t - h)) / (2 * h)


def same_rotations(p, q, tol=UNIT):
    """Max over samples of min(|p - q|, |p + q|): zero when p and q are the same rotations."""
    p, q = np.atleast_2d(p), np.atleast_2d(q)
    return np.minimum(np.abs(p - q).max(axis=1), np.abs(p + q).max(axis=1)).max() <= tol


def unit(q):
    """Normalise q to unit norm."""
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def turned_angle(planner, n=20001):
    """Integral of |omega| over the motion, rad (trapezoid rule)."""
    t = np.linspace(0.0, planner.duration, n)
    speed = np.linalg.norm(planner.evaluate(t)[1], axis=1)
    return float(np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t)))


def sampled_min_norm(spline, n):
    """
    Return the smallest raw spline norm from n samples, and that minimum refined.

    Each local minimum of the samples is refined by minimising |z(t)| between its two
    neighbouring samples, so the refined value is accurate even where the norm dips sharply.
    """
    t = np.linspace(0.0, spline.duration, n)
    norms = np.linalg.norm(spline.raw(t)[0], axis=1)
    padded = np.r_[np.inf, norms, np.inf]
    local = np.flatnonzero((norms <= padded[:-2]) & (norms <= padded[2:]))
    refined = norms.min()
    for i in local:
        result = minimize_scalar(lambda x: np.linalg.norm(spline.raw(x)[0][0]), method='bounded',
                                 bounds=(t[max(i - 1, 0)], t[min(i + 1, n - 1)]),
                                 options={'xatol': 1e-12})
        refined = min(refined, float(result.fun))
    return float(norms.min()), float(refined)


def interior(duration, knots, n=60, gap=2e-3):
    """Sample times inside (0, duration) at least ``gap`` away from every knot."""
    t = np.linspace(0.0, duration, n + 2)[1:-1]
    return t[np.min(np.abs(t[:, None] - np.asarray(knots)[None]), axis=1) > gap]


# A rotation of about 2.1 rad and a general spline case with one sign flip among the waypoints.
Q0 = wxyz(Rotation.from_rotvec([0.3, -0.8, 0.5]))
QF = wxyz(Rotation.from_rotvec([-1.1, 0.4, 1.6]))
SPLINE_TIMES = np.array([0.0, 0.7, 1.5, 2.0, 3.1])
SPLINE_QUATS = wxyz(Rotation.from_rotvec([[0.1, 0.2, 0.3], [0.9, -0.4, 0.2], [1.2, 0.6, -0.8],
                                          [0.3, 1.5, -0.2], [-0.6, 1.0, 0.9]]))
SPLINE_QUATS[2] *= -1.0


def make_planners():
    """Name -> (planner, knot times) for the shared property tests."""
    planners = {f'p2p_{law}': (PointToPoint(Q0, QF, 1.7, law=law), [0.0, 1.7]) for law in LAWS}
    planners['spline'] = (QuaternionSpline(SPLINE_TIMES, SPLINE_QUATS), SPLINE_TIMES)
    planners['spline_omegas'] = (QuaternionSpline(SPLINE_TIMES, SPLINE_QUATS,
                                                  start_omega=[0.5, -0.2, 0.1],
                                                  end_omega=[-0.3, 0.4, 0.8]), SPLINE_TIMES)
    planners['slerp'] = (PiecewiseSlerp(SPLINE_TIMES, SPLINE_QUATS), SPLINE_TIMES)
    return planners


PLANNERS = make_planners()
SMOOTH = [name for name in PLANNERS if name != 'slerp']


# --- properties shared by every planner -----------------------------------------------------

@pytest.mark.parametrize('name', sorted(PLANNERS))
def test_unit_norm_everywhere(name):
    planner, _ = PLANNERS[name]
    t = np.linspace(-0.5, planner.duration + 0.5, 5001)
    q, omega, alpha = planner.evaluate(t)
    assert q.shape == (len(t), 4) and omega.shape == alpha.shape == (len(t), 3)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=UNIT)


@pytest.mark.parametrize('name', SMOOTH)
def test_omega_and_alpha_match_finite_differences_of_R(name):
    planner, knots = PLANNERS[name]
    t = interior(planner.duration, knots)
    q, omega, alpha = planner.evaluate(t)
    scale_w = np.abs(omega).max()
    scale_a = np.abs(alpha).max()
    assert scale_w > 0.5 and scale_a > 0.5   # the comparison is not between zeros
    np.testing.assert_allclose(omega, fd_omega(planner, t), atol=1e-7 * scale_w)
    np.testing.assert_allclose(alpha, fd_alpha(planner, t), atol=1e-5 * scale_a)
    # alpha is the time derivative of the planner's own omega.
    h = 1e-5
    fd = (planner.evaluate(t + h)[1] - planner.evaluate(t - h)[1]) / (2 * h)
    np.testing.assert_allclose(alpha, fd, atol=1e-6 * scale_a)


@pytest.mark.parametrize('name', sorted(PLANNERS))
def test_hold_outside(name):
    planner, _ = PLANNERS[name]
    before = planner.evaluate([-3.0, -1e-6])
    after = planner.evaluate([planner.duration + 1e-6, planner.duration + 3.0])
    start, end = planner.evaluate([0.0, planner.duration])[0]
    assert same_rotations(before[0], [start, start], 1e-9)
    assert same_rotations(after[0], [end, end], 1e-9)
    for out in (before, after):
        np.testing.assert_array_equal(out[1], 0.0)
        np.testing.assert_array_equal(out[2], 0.0)


@pytest.mark.parametrize('name', sorted(PLANNERS))
def test_scalar_time(name):
    planner, _ = PLANNERS[name]
    q, omega, alpha = planner.evaluate(0.3)
    assert q.shape == (1, 4) and omega.shape == (1, 3) and alpha.shape == (1, 3)


# --- point to point (eq. 13 to 16) ----------------------------------------------------------

@pytest.mark.parametrize('law', LAWS)
def test_point_to_point_ends_and_rest(law):
    planner = PointToPoint(Q0, QF, 1.7, law=law)
    q, omega, alpha = planner.evaluate([0.0, 0.85, 1.7])
    np.testing.assert_allclose(q[0], Q0, atol=UNIT)
    assert same_rotations(q[2], QF)
    np.testing.assert_allclose(omega[[0, 2]], 0.0, atol=UNIT)
    assert np.linalg.norm(omega[1]) > 1.0


def test_point_to_point_is_eq13():
    planner = PointToPoint(Q0, QF, 2.0)
    t = np.linspace(0.0, 2.0, 21)
    s = 3 * t ** 2 / 4 - 2 * t ** 3 / 8
    qf = QF if Q0 @ QF >= 0 else -QF
    expected = unit(Q0[None] + s[:, None] * (qf - Q0)[None])
    np.testing.assert_allclose(planner.evaluate(t)[0], expected, atol=UNIT)


def opposite_pair():
    """Two rotations whose chosen quaternions have a negative dot product, and that product."""
    q0 = wxyz(Rotation.from_rotvec([0.2, 0.1, -0.3]))
    qf = -wxyz(Rotation.from_rotvec([0.4, -1.9, 0.7]))
    assert q0 @ qf < -0.2
    return q0, qf, float(q0 @ qf)


def test_point_to_point_shortest_path_true_turns_the_short_way():
    q0, qf, c = opposite_pair()
    planner = PointToPoint(q0, qf, 2.0, shortest_path=True)
    end = planner.evaluate(2.0)[0][0]
    np.testing.assert_allclose(end, -qf, atol=UNIT)   # the sign flipped
    assert turned_angle(planner) == pytest.approx(2 * np.arccos(abs(c)), abs=1e-6)


def test_point_to_point_shortest_path_false_turns_the_long_way():
    q0, qf, c = opposite_pair()
    planner = PointToPoint(q0, qf, 2.0, shortest_path=False)
    end = planner.evaluate(2.0)[0][0]
    np.testing.assert_allclose(end, qf, atol=UNIT)    # the signs as given
    long_way = 2 * np.pi - 2 * np.arccos(abs(c))
    assert turned_angle(planner) == pytest.approx(long_way, abs=1e-6)
    short = PointToPoint(q0, qf, 2.0, shortest_path=True)
    assert turned_angle(planner) > turned_angle(short) + 1.0
    # The same final rotation either way.
    assert same_rotations(end, short.evaluate(2.0)[0][0])


def test_point_to_point_positive_dot_ignores_shortest_path():
    a = PointToPoint(Q0, QF if Q0 @ QF >= 0 else -QF, 2.0, shortest_path=True)
    b = PointToPoint(Q0, QF if Q0 @ QF >= 0 else -QF, 2.0, shortest_path=False)
    t = np.linspace(0, 2, 11)
    np.testing.assert_array_equal(a.evaluate(t)[0], b.evaluate(t)[0])


def test_point_to_point_min_raw_norm_is_exact():
    q0, qf, c = opposite_pair()
    planner = PointToPoint(q0, qf, 2.0, shortest_path=False)
    # |q0 + s (qf - q0)| is smallest at s = 1/2 for unit q0, qf: sqrt((1 + c) / 2).
    assert planner.min_raw_norm == pytest.approx(np.sqrt((1 + c) / 2), abs=1e-14)
    s = np.linspace(0.0, 1.0, 100001)
    dense = np.linalg.norm(q0[None] + s[:, None] * (qf - q0)[None], axis=1).min()
    assert planner.min_raw_norm == pytest.approx(dense, abs=1e-9)
    # The bound is applied exactly at that value.
    PointToPoint(q0, qf, 2.0, shortest_path=False, min_norm=planner.min_raw_norm - 1e-9)
    with pytest.raises(PlanningError):
        PointToPoint(q0, qf, 2.0, shortest_path=False, min_norm=planner.min_raw_norm + 1e-9)


@pytest.mark.parametrize('tilt', [0.0, 0.05])
def test_point_to_point_near_antipodal_long_way_rejected(tilt):
    q0 = wxyz(Rotation.from_rotvec([0.2, 0.1, -0.3]))
    qf = -wxyz(Rotation.from_rotvec([0.2, 0.1, -0.3]) * Rotation.from_rotvec([tilt, 0.0, 0.0]))
    with pytest.raises(PlanningError, match='antipodal'):
        PointToPoint(q0, qf, 2.0, shortest_path=False)
    planner = PointToPoint(q0, qf, 2.0, shortest_path=True)   # the short way is fine
    assert turned_angle(planner) == pytest.approx(tilt, abs=1e-6)


def test_point_to_point_same_orientation_is_at_rest():
    planner = PointToPoint(Q0, Q0, 1.0)
    q, omega, alpha = planner.evaluate(np.linspace(0, 1, 11))
    np.testing.assert_allclose(q, np.repeat(Q0[None], 11, 0), atol=UNIT)
    np.testing.assert_allclose(omega, 0.0, atol=UNIT)
    assert planner.min_raw_norm == pytest.approx(1.0)


@pytest.mark.parametrize('kwargs, match', [
    ({'duration': 0.0}, 'duration'), ({'duration': -1.0}, 'duration'),
    ({'duration': np.nan}, 'duration'), ({'law': 'linear'}, 'unknown law'),
    ({'qf': [1.2, 0.0, 0.0, 0.0]}, 'waypoint 1'), ({'q0': [np.nan, 0, 0, 1]}, 'waypoint 0'),
    ({'q0': [0.0, 0.0, 0.0, 0.0]}, 'waypoint 0')])
def test_point_to_point_bad_input(kwargs, match):
    args = {'q0': Q0, 'qf': QF, 'duration': 1.0}
    args.update(kwargs)
    with pytest.raises(PlanningError, match=match):
        PointToPoint(**args)


@pytest.mark.parametrize('planner', [QuaternionSpline, PiecewiseSlerp])
def test_near_unit_waypoints_are_normalised_and_others_refused(planner):
    # The tolerance is 0.05 of unit norm (README): clear values either side of it.
    quats = SPLINE_QUATS.copy()
    quats[1] *= 1.03
    quats[2] *= 0.97
    q, _, _ = planner(SPLINE_TIMES, quats).evaluate(SPLINE_TIMES)
    assert same_rotations(q, SPLINE_QUATS)
    for scale in (1.07, 0.93):
        quats = SPLINE_QUATS.copy()
        quats[1] *= scale
        with pytest.raises(PlanningError, match='waypoint 1: orientation must be a unit'):
            planner(SPLINE_TIMES, quats)


# --- the spline through waypoints (section 3.2) ---------------------------------------------

def test_spline_passes_through_every_waypoint():
    planner = QuaternionSpline(SPLINE_TIMES, SPLINE_QUATS)
    q = planner.evaluate(SPLINE_TIMES)[0]
    assert same_rotations(q, SPLINE_QUATS, 1e-12)
    np.testing.assert_allclose(q[0], SPLINE_QUATS[0], atol=UNIT)


def test_spline_rest_at_both_ends_by_default():
    planner = QuaternionSpline(SPLINE_TIMES, SPLINE_QUATS)
    omega = planner.evaluate([0.0, SPLINE_TIMES[-1]])[1]
    np.testing.assert_allclose(omega, 0.0, atol=UNIT)
    # and really at rest: the finite-difference omega near the ends is small too
    np.testing.assert_allclose(fd_omega(planner, np.array([1e-4, SPLINE_TIMES[-1] - 1e-4])), 0.0,
                               atol=1e-3)


def test_spline_given_end_omegas_are_met():
    start, end = np.array([0.5, -0.2, 0.1]), np.array([-0.3, 0.4, 0.8])
    quats = SPLINE_QUATS.copy()
    quats[-1] *= -1.0     # make the last knot flip under shortest_path
    planner = QuaternionSpline(SPLINE_TIMES, quats, start_omega=start, end_omega=end)
    omega = planner.evaluate([0.0, SPLINE_TIMES[-1]])[1]
    np.testing.assert_allclose(omega[0], start, atol=UNIT)
    np.testing.assert_allclose(omega[1], end, atol=UNIT)
    # The finite-difference omega just inside the ends agrees (O(h) away).
    near = np.array([1e-4, SPLINE_TIMES[-1] - 1e-4])
    np.testing.assert_allclose(fd_omega(planner, near), [start, end], atol=2e-3)
    assert same_rotations(planner.evaluate(SPLINE_TIMES)[0], quats)


def test_spline_shortest_path_ignores_waypoint_signs():
    flipped = SPLINE_QUATS * np.array([1, -1, 1, -1, -1])[:, None]
    a = QuaternionSpline(SPLINE_TIMES, SPLINE_QUATS)
    b = QuaternionSpline(SPLINE_TIMES, flipped)
    t = np.linspace(0.0, SPLINE_TIMES[-1], 301)
    np.testing.assert_allclose(matrices(a.evaluate(t)[0]), matrices(b.evaluate(t)[0]),
                               atol=UNIT)
    np.testing.assert_allclose(a.evaluate(t)[1], b.evaluate(t)[1], atol=1e-10)


def test_spline_shortest_path_false_keeps_signs_and_turns_further():
    long = QuaternionSpline(SPLINE_TIMES, SPLINE_QUATS, shortest_path=False)
    short = QuaternionSpline(SPLINE_TIMES, SPLINE_QUATS, shortest_path=True)
    np.testing.assert_allclose(long.evaluate(SPLINE_TIMES)[0], SPLINE_QUATS, atol=UNIT)
    assert SPLINE_QUATS[1] @ SPLINE_QUATS[2] < 0
    assert turned_angle(long) > turned_angle(short) + 1.0


def test_spline_near_antipodal_waypoints_rejected():
    q0 = wxyz(Rotation.from_rotvec([0.2, 0.1, -0.3]))
    q1 = -wxyz(Rotation.from_rotvec([0.2, 0.1, -0.3]) * Rotation.from_rotvec([0.0, 0.05, 0.0]))
    q2 = wxyz(Rotation.from_rotvec([0.5, 0.1, -0.3]))
    with pytest.raises(PlanningError, match=r'waypoint 0: the raw spline norm falls to'):
        QuaternionSpline([0.0, 1.0, 2.0], [q0, q1, q2], shortest_path=False)
    QuaternionSpline([0.0, 1.0, 2.0], [q0, q1, q2], shortest_path=True)


def test_spline_rejects_when_a_later_segment_falls_below_the_bound():
    # Segment 0 dips to |z| = 0.858 but its cheap lower bound is below 0.7; segment 1 truly
    # falls to 0.41 < 0.7. The spline must be rejected whatever the order of the segments.
    quats = [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], unit([-0.5, 0.2, 0.0, -0.8])]
    probe = QuaternionSpline([0.0, 1.0, 2.0], quats, shortest_path=False, min_norm=0.0)
    t = np.linspace(0.0, 2.0, 200001)
    raw = np.linalg.norm(probe.raw(t)[0], axis=1)
    assert raw[t <= 1.0].min() > 0.8 and raw[t >= 1.0].min() < 0.45
    assert probe.min_raw_norm < 0.7
    with pytest.raises(PlanningError, match='raw spline norm'):
        QuaternionSpline([0.0, 1.0, 2.0], quats, shortest_path=False, min_norm=0.7)


def test_spline_min_raw_norm_is_exact():
    planner = QuaternionSpline(SPLINE_TIMES, SPLINE_QUATS, shortest_path=False, min_norm=0.0)
    dense, refined = sampled_min_norm(planner, 100001)
    assert dense < 0.9     # a real dip, not the knots' 1
    assert planner.min_raw_norm <= dense + 1e-12
    assert planner.min_raw_norm == pytest.approx(refined, abs=1e-10)


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 6), st.integers(0, 2 ** 32 - 1), st.booleans())
def test_spline_random_properties(count, seed, shortest):
    rng = np.random.default_rng(seed)
    times = np.cumsum(np.r_[0.0, rng.uniform(0.3, 1.5, count - 1)])
    quats = wxyz(Rotation.random(count, random_state=rng.integers(2 ** 31)))
    quats *= rng.choice([-1.0, 1.0], (count, 1))
    planner = QuaternionSpline(times, quats, shortest_path=shortest, min_norm=0.0)
    dense, refined = sampled_min_norm(planner, 20001)
    assert planner.min_raw_norm <= dense + 1e-12
    assert planner.min_raw_norm == pytest.approx(refined, abs=1e-9)
    if planner.min_raw_norm < 0.05:
        return    # near the singularity of the normalisation the checks below are ill-posed
    q, omega, _ = planner.evaluate(times)
    assert same_rotations(q, quats, 1e-12)
    np.testing.assert_allclose(omega[[0, -1]], 0.0, atol=UNIT)
    inside = interior(times[-1], times, n=8)
    np.testing.assert_allclose(planner.evaluate(inside)[1], fd_omega(planner, inside),
                               atol=1e-6 * (1 + 1 / planner.min_raw_norm ** 2))


@pytest.mark.parametrize('planner', [QuaternionSpline, PiecewiseSlerp])
def test_t_is_on_the_clock_of_the_knot_times(planner):
    shifted = planner(SPLINE_TIMES + 10.0, SPLINE_QUATS)
    assert shifted.start_time == 10.0
    assert shifted.duration == pytest.approx(SPLINE_TIMES[-1], rel=1e-12)
    assert same_rotations(shifted.evaluate(10.0)[0], SPLINE_QUATS[0])
    assert same_rotations(shifted.evaluate(SPLINE_TIMES + 10.0)[0], SPLINE_QUATS)
    # the same motion as on knots from 0, moved by 10 s
    t = np.linspace(0.05, SPLINE_TIMES[-1] - 0.05, 97)
    for ours, unshifted in zip(shifted.evaluate(t + 10.0),
                               planner(SPLINE_TIMES, SPLINE_QUATS).evaluate(t)):
        np.testing.assert_allclose(ours, unshifted, rtol=0, atol=1e-9)


@pytest.mark.parametrize('planner', [QuaternionSpline, PiecewiseSlerp])
def test_the_end_orientations_are_held_at_rest_outside_the_knot_times(planner):
    shifted = planner(SPLINE_TIMES + 10.0, SPLINE_QUATS)
    before, after = [0.0, 9.0, 10.0 - 1e-6], [10.0 + SPLINE_TIMES[-1] + 1e-6, 20.0, 1e4]
    for t, held in ((before, SPLINE_QUATS[0]), (after, SPLINE_QUATS[-1])):
        q, omega, alpha = shifted.evaluate(t)
        assert same_rotations(q, np.tile(held, (3, 1)), 1e-5)
        assert not omega.any() and not alpha.any()


def test_spline_two_equal_waypoints():
    planner = QuaternionSpline([0.0, 1.0], [Q0, Q0])
    q, omega, alpha = planner.evaluate(np.linspace(0, 1, 5))
    np.testing.assert_allclose(q, np.repeat(Q0[None], 5, 0), atol=UNIT)
    np.testing.assert_allclose(omega, 0.0, atol=UNIT)
    assert planner.min_raw_norm == pytest.approx(1.0)


@pytest.mark.parametrize('times, quats, match', [
    ([0.0, 1.0, 1.0], SPLINE_QUATS[:3], 'waypoint 2: t must increase'),
    ([0.0, 1.0], SPLINE_QUATS[:3], 'spline'),
    ([0.0], SPLINE_QUATS[:1], 'spline'),
    ([0.0, 1.0], [[1.0, 0, 0, 0], [0.5, 0, 0, 0]], 'waypoint 1'),
    ([0.0, 1.0], [[1.0, 0, 0, 0], [np.inf, 0, 0, 0]], 'waypoint 1'),
    ([0.0, 1.0], [[1.0, 0, 0], [1.0, 0, 0]], 'shape')])
def test_spline_bad_input(times, quats, match):
    with pytest.raises(PlanningError, match=match):
        QuaternionSpline(times, quats)


# --- piecewise slerp (eq. 12), the reference ------------------------------------------------

def test_slerp_matches_scipy():
    planner = PiecewiseSlerp(SPLINE_TIMES, SPLINE_QUATS)
    reference = Slerp(SPLINE_TIMES, Rotation.from_quat(SPLINE_QUATS[:, [1, 2, 3, 0]]))
    t = np.linspace(0.0, SPLINE_TIMES[-1], 997)
    np.testing.assert_allclose(matrices(planner.evaluate(t)[0]), reference(t).as_matrix(),
                               atol=1e-12)


def test_slerp_omega_constant_per_segment():
    planner = PiecewiseSlerp(SPLINE_TIMES, SPLINE_QUATS)
    rotations = Rotation.from_quat(SPLINE_QUATS[:, [1, 2, 3, 0]])
    for k in range(len(SPLINE_TIMES) - 1):
        t = np.linspace(SPLINE_TIMES[k] + 1e-3, SPLINE_TIMES[k + 1] - 1e-3, 25)
        _, omega, alpha = planner.evaluate(t)
        # fixed frame: R_k+1 R_k^T = exp(S(omega) h)
        expected = (rotations[k + 1] * rotations[k].inv()).as_rotvec() / (
            SPLINE_TIMES[k + 1] - SPLINE_TIMES[k])
        np.testing.assert_allclose(omega, np.repeat(expected[None], len(t), 0), atol=1e-12)
        np.testing.assert_allclose(fd_omega(planner, t), omega, atol=1e-7)
        np.testing.assert_array_equal(alpha, 0.0)
    # omega jumps at the inner waypoints (the paper's criticism of slerp).
    h = 1e-6
    jumps = [np.linalg.norm(planner.evaluate(tk + h)[1] - planner.evaluate(tk - h)[1])
             for tk in SPLINE_TIMES[1:-1]]
    assert min(jumps) > 0.1
