"""
The paper's two simulations (section 4), from the config files: the acceptance tests.

Run with ``-s`` to see the figures of each simulation (max |omega| and where, max |alpha| and
where, min raw norm); they are also attached to the test report with ``record_property``.
"""

import numpy as np
from orientation_planner.core.waypoints import (build_trajectory, load_waypoint_file,
                                                parse_waypoints)
import pytest
from scipy.spatial.transform import Rotation
import yaml

PRINTED = 5e-5
STEP = 1e-3
R0 = np.array([[-0.4330, 0.2746, 0.8585], [-0.2500, 0.8785, -0.4071],
               [-0.8660, -0.3909, -0.3117]])
R1 = np.array([[-0.4330, 0.8716, -0.2298], [0.2500, 0.3611, 0.8984],
               [0.8660, 0.3316, -0.3743]])
XI0 = np.array([0.5324, 0.0076, 0.8098, -0.2464])
XI1 = np.array([0.3721, -0.3808, -0.7363, -0.4176])
HELIX_TIMES = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
HELIX_XI = np.array([[0.7071, 0.0, 0.6124, -0.3536],
                     [0.8457, -0.0363, 0.3141, -0.4300],
                     [0.9808, 0.0, 0.1951, 0.0],
                     [0.8140, 0.2614, -0.0700, 0.5139],
                     [0.4305, 0.5610, 0.0923, 0.7011]])


def point_to_point(shortest_path):
    """Plan the paper's first simulation from its config file, with the given sign choice."""
    with open('config/paper_point_to_point.yaml', encoding='utf-8') as stream:
        doc = yaml.safe_load(stream)
    assert doc['orientation']['shortest_path'] is True      # the file's own choice
    doc['orientation']['shortest_path'] = shortest_path
    return parse_waypoints(doc)


def helix():
    """Load the paper's second simulation."""
    return load_waypoint_file('config/paper_helix.yaml')


def figures(trajectory, record_property, name, min_raw_norm):
    """Largest |omega| and |alpha| and their times on a 1 ms grid; print and record them."""
    t = np.arange(0.0, trajectory.duration + STEP / 2, STEP)
    s = trajectory.sample(t)
    speed = np.linalg.norm(s.omega, axis=1)
    accel = np.linalg.norm(s.alpha, axis=1)
    out = {'max_omega': float(speed.max()), 'max_omega_t': float(t[np.argmax(speed)]),
           'max_alpha': float(accel.max()), 'max_alpha_t': float(t[np.argmax(accel)]),
           'min_raw_norm': float(min_raw_norm)}
    print(f'\n{name}: max |omega| = {out["max_omega"]:.6f} rad/s at '
          f't = {out["max_omega_t"]:.3f} s, max |alpha| = {out["max_alpha"]:.6f} rad/s^2 at '
          f't = {out["max_alpha_t"]:.3f} s, min raw norm = {out["min_raw_norm"]:.6f}')
    for key, value in out.items():
        record_property(f'{name}.{key}', value)
    return t, s, speed, out


def same_rotation(p, q, tol):
    """Return whether p = +-q within tol."""
    return min(np.abs(p - q).max(), np.abs(p + q).max()) <= tol


# --- simulation 1: point to point, T = 2 s, cubic law -------------------------------------

def test_point_to_point_waypoints_are_the_papers():
    request = point_to_point(True)
    np.testing.assert_allclose(request.orientations[0], XI0, atol=PRINTED)
    np.testing.assert_allclose(request.orientations[1], XI1, atol=PRINTED)
    np.testing.assert_allclose(request.times, [0.0, 2.0])
    np.testing.assert_allclose(request.positions, [[0.5, 0.0, 0.0], [0.0, 0.5, 0.5]])
    assert request.options.orientation_method == 'point_to_point'
    assert request.options.timing_law == 'cubic'


@pytest.mark.parametrize('shortest_path', [True, False], ids=['shortest', 'paper_signs'])
def test_point_to_point_simulation(shortest_path, record_property):
    request = point_to_point(shortest_path)
    trajectory = build_trajectory(request)
    assert trajectory.duration == pytest.approx(2.0)
    xi0, xi1 = request.orientations
    c = float(xi0 @ xi1)
    assert c == pytest.approx(-0.298, abs=1e-3)
    if shortest_path:
        xi1, c = -xi1, -c
    segment = trajectory.orientation.segments[0]
    name = 'point_to_point' + ('' if shortest_path else '_paper_signs')
    t, s, speed, out = figures(trajectory, record_property, name, segment.min_raw_norm)

    # Unit norm, the end points (the paper's signs reach +xi1, the short way -xi1).
    np.testing.assert_allclose(np.linalg.norm(s.q, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(s.q[0], xi0, atol=1e-12)
    np.testing.assert_allclose(s.q[-1], xi1, atol=1e-12)
    np.testing.assert_allclose(s.q[-1], XI1 if not shortest_path else -XI1, atol=PRINTED)
    # Fig. 3: |omega| rises from 0, peaks at t = 1 s and returns to 0 at t = 2 s.
    assert speed[0] == pytest.approx(0.0, abs=1e-12)
    assert speed[-1] == pytest.approx(0.0, abs=1e-12)
    middle = len(t) // 2
    assert t[middle] == pytest.approx(1.0)
    assert np.all(np.diff(speed[:middle + 1]) > 0)
    assert np.all(np.diff(speed[middle:]) < 0)
    assert out['max_omega_t'] == pytest.approx(1.0, abs=STEP)
    assert trajectory.peaks.angular_velocity_time == pytest.approx(1.0, abs=STEP)
    # From eq. 11 and 13: omega = 2 s' E(xi0) xi1 / |z|^2, largest at s = 1/2 (t = 1 s) where
    # s' = 3 / (2 T) and |z|^2 = (1 + c) / 2: |omega| = 3 sqrt((1 - c) / (1 + c)) for T = 2 s.
    assert out['max_omega'] == pytest.approx(3.0 * np.sqrt((1 - c) / (1 + c)), rel=1e-9)
    assert out['min_raw_norm'] == pytest.approx(np.sqrt((1 + c) / 2), rel=1e-12)
    # omega keeps the direction of the axis of R1 R0^T: + for the short way, - for the long.
    relative = (Rotation.from_matrix(R1) * Rotation.from_matrix(R0).inv()).as_rotvec()
    axis = relative / np.linalg.norm(relative)
    moving = speed > 1e-6
    directions = s.omega[moving] / speed[moving, None]
    sign = 1.0 if shortest_path else -1.0
    np.testing.assert_allclose(directions, np.repeat(sign * axis[None], moving.sum(), 0),
                               atol=1e-3)
    turned = np.sum(0.5 * (speed[1:] + speed[:-1])) * STEP
    angle = np.linalg.norm(relative)
    assert turned == pytest.approx(angle if shortest_path else 2 * np.pi - angle, abs=1e-3)


def test_point_to_point_position_on_the_line():
    trajectory = build_trajectory(point_to_point(True))
    t = np.linspace(0.0, 2.0, 41)
    s = trajectory.sample(t)
    r0, r1 = np.array([0.5, 0.0, 0.0]), np.array([0.0, 0.5, 0.5])
    law = 3 * t ** 2 / 4 - 2 * t ** 3 / 8
    np.testing.assert_allclose(s.p, r0 + law[:, None] * (r1 - r0), atol=1e-12)


# --- simulation 2: through five orientations on the helix ---------------------------------

def test_helix_simulation(record_property):
    request = helix()
    assert request.options.orientation_method == 'spline'
    assert len(request.warnings) == 5     # 4-digit quaternions, normalised with a notice
    trajectory = build_trajectory(request)
    assert trajectory.duration == pytest.approx(2.0)
    spline = trajectory.orientation
    t, s, speed, out = figures(trajectory, record_property, 'helix', spline.min_raw_norm)

    # Through the five xi_k at their times (to the printed precision), unit norm throughout.
    q = trajectory.sample(HELIX_TIMES).q
    for k in range(5):
        assert same_rotation(q[k], HELIX_XI[k], 1e-4), k
        assert same_rotation(q[k], HELIX_XI[k] / np.linalg.norm(HELIX_XI[k]), 1e-12), k
    np.testing.assert_allclose(np.linalg.norm(s.q, axis=1), 1.0, atol=1e-12)
    # Fig. 8: omega starts and ends at 0, moves in between.
    assert speed[0] == pytest.approx(0.0, abs=1e-12)
    assert speed[-1] == pytest.approx(0.0, abs=1e-12)
    assert out['max_omega'] > 1.0
    # The raw spline norm dips below 1 between the knots (why the paper normalises) but stays
    # far from 0; compare with dense sampling of the raw spline.
    raw = np.linalg.norm(spline.raw(np.linspace(0.0, 2.0, 200001))[0], axis=1)
    assert out['min_raw_norm'] <= raw.min() + 1e-12
    assert out['min_raw_norm'] == pytest.approx(raw.min(), abs=1e-9)
    assert 0.9 < out['min_raw_norm'] < 0.999
    # omega against finite differences of R(t) (scipy), away from the knots.
    inner = np.linspace(0.05, 1.95, 39)
    inner = inner[np.min(np.abs(inner[:, None] - HELIX_TIMES[None]), axis=1) > 1e-3]
    h = 1e-5

    def rotation(times):
        return Rotation.from_quat(trajectory.sample(times).q[:, [1, 2, 3, 0]]).as_matrix()

    w = (rotation(inner + h) - rotation(inner - h)) / (2 * h) @ np.swapaxes(rotation(inner), 1, 2)
    fd = 0.5 * np.stack([w[:, 2, 1] - w[:, 1, 2], w[:, 0, 2] - w[:, 2, 0],
                         w[:, 1, 0] - w[:, 0, 1]], 1)
    np.testing.assert_allclose(trajectory.sample(inner).omega, fd, atol=1e-7 * out['max_omega'])


def test_helix_position():
    trajectory = build_trajectory(helix())
    t = np.linspace(0.0, 2.0, 81)
    s = trajectory.sample(t)
    expected = np.stack([0.5 * np.cos(np.pi * t), 0.5 * np.sin(np.pi * t), 0.2 * t], 1)
    np.testing.assert_allclose(s.p, expected, atol=1e-12)
    np.testing.assert_allclose(s.v[1:-1], np.stack([-0.5 * np.pi * np.sin(np.pi * t),
                                                    0.5 * np.pi * np.cos(np.pi * t),
                                                    np.full_like(t, 0.2)], 1)[1:-1], atol=1e-12)


def test_helix_waypoints_need_no_sign_flips():
    # Consecutive dot products are positive: shortest_path does not change this plan.
    q = helix().orientations
    assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0.7)
