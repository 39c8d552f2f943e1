"""
Euler-parameter algebra (paper section 2) against scipy and the paper's own numbers.

The reference for every conversion is scipy.spatial.transform.Rotation (Hamilton convention,
active rotations, scalar-last order), so a transposed matrix, a swapped component order or a sign
convention slip shows up as a mismatch of order 1, far above the tolerances used here.
"""

from hypothesis import given, settings, strategies as st
import numpy as np
from orientation_planner.core import quaternion as quat
from orientation_planner.errors import PlanningError
import pytest
from scipy.spatial.transform import Rotation

EXACT = 1e-12

# The paper's first simulation (section 4): 4-digit matrices and the printed Euler parameters.
R0 = np.array([[-0.4330, 0.2746, 0.8585],
               [-0.2500, 0.8785, -0.4071],
               [-0.8660, -0.3909, -0.3117]])
R1 = np.array([[-0.4330, 0.8716, -0.2298],
               [0.2500, 0.3611, 0.8984],
               [0.8660, 0.3316, -0.3743]])
XI0 = np.array([0.5324, 0.0076, 0.8098, -0.2464])
XI1 = np.array([0.3721, -0.3808, -0.7363, -0.4176])
PRINTED = 5e-5   # half a unit in the 4th printed digit

unit_quaternions = st.tuples(*[st.floats(-1.0, 1.0)] * 4).map(np.array).filter(
    lambda q: np.linalg.norm(q) > 0.1).map(lambda q: q / np.linalg.norm(q))
vectors = st.tuples(*[st.floats(-3.0, 3.0)] * 3).map(np.array)


def scipy_rotation(q):
    """Scipy rotation of a wxyz quaternion (scipy stores xyzw)."""
    return Rotation.from_quat(np.asarray(q)[..., [1, 2, 3, 0]])


def scipy_wxyz(rotation):
    """Wxyz quaternion of a scipy rotation."""
    return rotation.as_quat()[..., [3, 0, 1, 2]]


def same_rotation(p, q, tol=EXACT):
    """Return whether p = q or p = -q within tol (both represent one rotation)."""
    p, q = np.asarray(p), np.asarray(q)
    return min(np.abs(p - q).max(), np.abs(p + q).max()) <= tol


def paper_matrix(q):
    """Build the expanded matrix printed after eq. 8 of the paper, entry by entry."""
    eta, e1, e2, e3 = q
    return np.array([
        [2 * (eta ** 2 + e1 ** 2) - 1, 2 * (e1 * e2 - eta * e3), 2 * (e1 * e3 + eta * e2)],
        [2 * (e1 * e2 + eta * e3), 2 * (eta ** 2 + e2 ** 2) - 1, 2 * (e2 * e3 - eta * e1)],
        [2 * (e1 * e3 - eta * e2), 2 * (e2 * e3 + eta * e1), 2 * (eta ** 2 + e3 ** 2) - 1]])


def naive_eq9(r):
    """Eq. 9 as printed: square roots of all four diagonal combinations, signs from r_ij - r_ji."""
    def sgn(x):
        return 1.0 if x >= 0 else -1.0
    return 0.5 * np.array([
        np.sqrt(r[0, 0] + r[1, 1] + r[2, 2] + 1),
        sgn(r[2, 1] - r[1, 2]) * np.sqrt(r[0, 0] - r[1, 1] - r[2, 2] + 1),
        sgn(r[0, 2] - r[2, 0]) * np.sqrt(r[1, 1] - r[2, 2] - r[0, 0] + 1),
        sgn(r[1, 0] - r[0, 1]) * np.sqrt(r[2, 2] - r[0, 0] - r[1, 1] + 1)])


def assert_angles_close(actual, desired, atol):
    """Angles equal modulo 2 pi (pi and -pi are one angle)."""
    difference = np.angle(np.exp(1j * (np.asarray(actual) - np.asarray(desired))))
    np.testing.assert_allclose(difference, 0.0, atol=atol)


def rz(a):
    """Rotation matrix about z."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rx(a):
    """Rotation matrix about x."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


# --- R(xi), eq. 7 -------------------------------------------------------------------------------

@settings(max_examples=100, deadline=None)
@given(unit_quaternions)
def test_to_matrix_matches_scipy_hamilton_active(q):
    R = quat.to_matrix(q)
    np.testing.assert_allclose(R, scipy_rotation(q).as_matrix(), atol=EXACT)
    np.testing.assert_allclose(R, paper_matrix(q), atol=EXACT)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=EXACT)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=EXACT)


def test_to_matrix_active_rotation_about_z():
    # 90 deg about z maps x to y (active); a passive or transposed convention maps x to -y.
    q = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    np.testing.assert_allclose(quat.to_matrix(q) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=EXACT)
    np.testing.assert_allclose(quat.rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=EXACT)


def test_to_matrix_vectorised_over_leading_axes():
    q = scipy_wxyz(Rotation.random(6, random_state=1)).reshape(2, 3, 4)
    R = quat.to_matrix(q)
    assert R.shape == (2, 3, 3, 3)
    np.testing.assert_allclose(R.reshape(6, 3, 3), scipy_rotation(q.reshape(6, 4)).as_matrix(),
                               atol=EXACT)


def test_bad_shapes_raise_planning_error():
    with pytest.raises(PlanningError, match='shape'):
        quat.to_matrix([1.0, 0.0, 0.0])
    with pytest.raises(PlanningError, match='shape'):
        quat.from_matrix(np.eye(4))


# --- xi(R), eq. 9 -------------------------------------------------------------------------------

@settings(max_examples=100, deadline=None)
@given(unit_quaternions)
def test_from_matrix_round_trip_and_eta_nonnegative(q):
    R = scipy_rotation(q).as_matrix()
    xi = quat.from_matrix(R)
    assert xi[0] >= 0
    assert np.linalg.norm(xi) == pytest.approx(1.0, abs=EXACT)
    assert same_rotation(xi, q, 1e-12)
    np.testing.assert_allclose(quat.to_matrix(xi), R, atol=EXACT)


SPECIAL_ROTVECS = {
    'identity': [0.0, 0.0, 0.0],
    'pi_x': [np.pi, 0.0, 0.0],
    'pi_y': [0.0, np.pi, 0.0],
    'pi_z': [0.0, 0.0, np.pi],
    'pi_xy': np.pi * np.array([1.0, 1.0, 0.0]) / np.sqrt(2),
    'pi_x_minus_y': np.pi * np.array([1.0, -1.0, 0.0]) / np.sqrt(2),
    'pi_y_minus_z': np.pi * np.array([0.0, 1.0, -1.0]) / np.sqrt(2),
    'pi_xyz': np.pi * np.ones(3) / np.sqrt(3),
    'pi_minus_xyz': np.pi * np.array([-1.0, 1.0, 1.0]) / np.sqrt(3),
    'almost_pi_xyz': (np.pi - 1e-9) * np.ones(3) / np.sqrt(3),
    'tiny': [1e-9, -2e-9, 3e-9],
    'tinier': [1e-14, 0.0, -1e-14],
    'half_pi_x': [np.pi / 2, 0.0, 0.0],
}


@pytest.mark.parametrize('name', sorted(SPECIAL_ROTVECS))
def test_from_matrix_robust_where_components_vanish(name):
    rotvec = np.asarray(SPECIAL_ROTVECS[name], dtype=float)
    R = Rotation.from_rotvec(rotvec).as_matrix()
    xi = quat.from_matrix(R)
    assert np.all(np.isfinite(xi))
    assert xi[0] >= 0
    assert np.linalg.norm(xi) == pytest.approx(1.0, abs=EXACT)
    np.testing.assert_allclose(quat.to_matrix(xi), R, atol=EXACT)
    # Every component to full precision, not only the largest ones.
    expected = scipy_wxyz(Rotation.from_rotvec(rotvec))
    assert same_rotation(xi, expected, 1e-12)


def test_from_matrix_pi_rotation_sign_rule():
    # eta = 0 exactly (R = 2 u u^T - I, u = [-1, 1, 0] / sqrt 2, written exactly): the first
    # nonzero eps component is made positive.
    R = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    np.testing.assert_allclose(quat.from_matrix(R), [0.0, 0.5 ** 0.5, -(0.5 ** 0.5), 0.0],
                               atol=EXACT)
    np.testing.assert_allclose(quat.from_matrix(np.diag([-1.0, -1.0, 1.0])), [0, 0, 0, 1.0],
                               atol=EXACT)


def test_from_matrix_tiny_angle_keeps_relative_precision():
    rotvec = np.array([1e-9, -2e-9, 3e-9])
    xi = quat.from_matrix(Rotation.from_rotvec(rotvec).as_matrix())
    np.testing.assert_allclose(xi[1:], rotvec / 2, rtol=1e-6)


def test_from_matrix_vectorised():
    rotations = Rotation.random(12, random_state=3)
    R = rotations.as_matrix().reshape(3, 4, 3, 3)
    xi = quat.from_matrix(R)
    assert xi.shape == (3, 4, 4)
    assert np.all(xi[..., 0] >= 0)
    np.testing.assert_allclose(quat.to_matrix(xi), R, atol=EXACT)


@pytest.mark.parametrize('R, printed', [(R0, XI0), (R1, XI1)], ids=['R0', 'R1'])
def test_from_matrix_paper_values(R, printed):
    xi = quat.from_matrix(R)
    np.testing.assert_allclose(xi, printed, atol=PRINTED)


def test_naive_eq9_loses_the_small_component_of_xi0():
    # Eq. 9 with four square roots: the 4-digit R0 is not exactly orthogonal, and
    # r11 - r22 - r33 + 1 = 2e-4 instead of 4 eps1^2 = 2.3e-4 gives eps1 = 0.0071, not 0.0076.
    naive = naive_eq9(R0)
    assert naive[1] == pytest.approx(0.00707, abs=5e-5)
    assert abs(naive[1] - XI0[1]) > 4e-4
    np.testing.assert_allclose(naive[[0, 2, 3]], XI0[[0, 2, 3]], atol=PRINTED)
    # from_matrix recovers the printed 0.0076.
    assert quat.from_matrix(R0)[1] == pytest.approx(0.0076, abs=PRINTED)


# --- E, G, S (eq. 8) ----------------------------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(unit_quaternions, vectors)
def test_E_G_identities(q, v):
    e_matrix, g_matrix = quat.E(q), quat.G(q)
    assert e_matrix.shape == g_matrix.shape == (3, 4)
    np.testing.assert_allclose(e_matrix @ e_matrix.T, np.eye(3), atol=EXACT)
    np.testing.assert_allclose(g_matrix @ g_matrix.T, np.eye(3), atol=EXACT)
    np.testing.assert_allclose(e_matrix @ q, np.zeros(3), atol=EXACT)
    np.testing.assert_allclose(g_matrix @ q, np.zeros(3), atol=EXACT)
    np.testing.assert_allclose(e_matrix @ g_matrix.T, quat.to_matrix(q), atol=EXACT)
    np.testing.assert_allclose(quat.skew(v) @ [0.3, -1.2, 0.7], np.cross(v, [0.3, -1.2, 0.7]),
                               atol=EXACT)
    eta, eps = q[0], q[1:]
    np.testing.assert_allclose(e_matrix[:, 0], -eps, atol=EXACT)
    np.testing.assert_allclose(e_matrix[:, 1:], eta * np.eye(3) + quat.skew(eps), atol=EXACT)
    np.testing.assert_allclose(g_matrix[:, 1:], eta * np.eye(3) - quat.skew(eps), atol=EXACT)


# --- omega <-> xi_dot (eq. 10, 11) --------------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(unit_quaternions, vectors)
def test_omega_rate_inverse_pair(q, omega):
    rate = quat.rate_from_omega(q, omega)
    assert rate @ q == pytest.approx(0.0, abs=EXACT)   # tangent to the unit sphere
    np.testing.assert_allclose(quat.omega_from_rate(q, rate), omega, atol=EXACT)
    # The other way round on the tangent space: xi_dot -> omega -> xi_dot.
    tangent = np.array([0.2, -0.4, 0.1, 0.5])
    tangent = tangent - (tangent @ q) * q
    np.testing.assert_allclose(quat.rate_from_omega(q, quat.omega_from_rate(q, tangent)),
                               tangent, atol=EXACT)


@settings(max_examples=40, deadline=None)
@given(unit_quaternions, vectors)
def test_omega_from_rate_is_fixed_frame_angular_velocity(q0, omega):
    # R(t) = exp(S(omega) t) R0 turns at constant omega in the fixed frame.
    start = scipy_rotation(q0)

    def q_at(t):
        return scipy_wxyz(Rotation.from_rotvec(omega * t) * start)

    h = 1e-6
    q, rate = q_at(0.0), (q_at(h) - q_at(-h)) / (2 * h)
    if q @ q0 < 0:
        q, rate = -q, -rate
    np.testing.assert_allclose(quat.omega_from_rate(q, rate), omega, atol=1e-7)
    body = quat.omega_body_from_rate(q, rate)
    np.testing.assert_allclose(body, quat.to_matrix(q).T @ omega, atol=1e-7)


@settings(max_examples=40, deadline=None)
@given(unit_quaternions, vectors)
def test_omega_body_is_R_transpose_omega(q, omega):
    rate = quat.rate_from_omega(q, omega)
    np.testing.assert_allclose(quat.omega_body_from_rate(q, rate), quat.to_matrix(q).T @ omega,
                               atol=EXACT)


# --- products, log, exp, rotation vectors -------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(unit_quaternions, unit_quaternions)
def test_multiply_matches_scipy_composition(p, q):
    product = quat.multiply(p, q)
    # scipy: (a * b) applies b first, then a, as the Hamilton product p q.
    assert same_rotation(product, scipy_wxyz(scipy_rotation(p) * scipy_rotation(q)), 1e-12)
    np.testing.assert_allclose(quat.to_matrix(product), quat.to_matrix(p) @ quat.to_matrix(q),
                               atol=EXACT)
    np.testing.assert_allclose(quat.multiply(q, quat.conjugate(q)), quat.IDENTITY, atol=EXACT)
    v = np.array([0.3, -0.7, 1.1])
    np.testing.assert_allclose(quat.rotate(p, v), scipy_rotation(p).apply(v), atol=EXACT)


def test_multiply_broadcasts():
    p = scipy_wxyz(Rotation.random(5, random_state=4))
    q = scipy_wxyz(Rotation.random(1, random_state=5))[0]
    np.testing.assert_allclose(quat.to_matrix(quat.multiply(p, q)),
                               scipy_rotation(p).as_matrix() @ scipy_rotation(q).as_matrix(),
                               atol=EXACT)


@settings(max_examples=60, deadline=None)
@given(unit_quaternions.filter(lambda q: q[0] > -1.0 + 1e-12))
def test_log_exp_round_trip(q):
    v = quat.log(q)
    assert np.linalg.norm(v) <= np.pi + EXACT
    np.testing.assert_allclose(quat.exp(v), q, atol=1e-12)
    # 2 log of the eta >= 0 sign is the rotation vector.
    np.testing.assert_allclose(2 * quat.log(quat.canonical(q)),
                               scipy_rotation(q).as_rotvec(), atol=1e-12)


def test_log_of_minus_identity_is_a_half_turn():
    # -1 = exp(v) for every |v| = pi; log must return one of them (the docstring: exp(v) = q),
    # not 0, whose exp is +1: a 2 pi turn asked for with shortest_path false would vanish.
    minus_one = np.array([-1.0, 0.0, 0.0, 0.0])
    v = quat.log(minus_one)
    assert np.linalg.norm(v) == pytest.approx(np.pi, abs=1e-12)
    np.testing.assert_allclose(quat.exp(v), minus_one, atol=1e-12)


@pytest.mark.parametrize('angle', [0.0, 1e-300, 1e-16, 1e-10, 1e-5])
def test_log_exp_small_angles(angle):
    axis = np.array([2.0, -1.0, 2.0]) / 3.0
    q = quat.exp(angle * axis)
    assert np.all(np.isfinite(q))
    np.testing.assert_allclose(q, [np.cos(angle), *(np.sin(angle) * axis)], rtol=1e-15,
                               atol=1e-300)
    v = quat.log(q)
    assert np.all(np.isfinite(v))
    np.testing.assert_allclose(v, angle * axis, rtol=1e-9, atol=1e-300)


@settings(max_examples=60, deadline=None)
@given(vectors)
def test_rotvec_matches_scipy(rotvec):
    q = quat.from_rotvec(rotvec)
    np.testing.assert_allclose(quat.to_matrix(q), Rotation.from_rotvec(rotvec).as_matrix(),
                               atol=EXACT)
    back = quat.to_rotvec(q)
    assert np.linalg.norm(back) <= np.pi + EXACT
    np.testing.assert_allclose(back, Rotation.from_rotvec(rotvec).as_rotvec(), atol=1e-10)


def test_xyzw_order():
    q = np.array([0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(quat.to_xyzw(q), [0.2, 0.3, 0.4, 0.1])
    np.testing.assert_array_equal(quat.from_xyzw([0.2, 0.3, 0.4, 0.1]), q)
    np.testing.assert_array_equal(quat.from_xyzw(quat.to_xyzw(np.eye(4))), np.eye(4))


def test_canonical_and_normalize():
    np.testing.assert_array_equal(quat.canonical([-0.5, 0.5, -0.5, 0.5]), [0.5, -0.5, 0.5, -0.5])
    np.testing.assert_array_equal(quat.canonical([0.0, -1.0, 0.0, 0.0]), [0.0, 1.0, 0.0, 0.0])
    np.testing.assert_array_equal(quat.canonical([0.0, 0.0, -0.6, 0.8]), [0.0, 0.0, 0.6, -0.8])
    np.testing.assert_allclose(quat.normalize([2.0, 0.0, 0.0, 0.0]), quat.IDENTITY)
    for bad in ([0.0, 0.0, 0.0, 0.0], [np.nan, 0.0, 0.0, 1.0], [np.inf, 0.0, 0.0, 0.0]):
        with pytest.raises(PlanningError):
            quat.normalize(bad)


# --- roll-pitch-yaw and the paper's z-x-z Euler angles (section 2.1) ---------------------------

angles3 = st.tuples(st.floats(-np.pi, np.pi), st.floats(-1.5, 1.5),
                    st.floats(-np.pi, np.pi)).map(np.array)


@settings(max_examples=60, deadline=None)
@given(angles3)
def test_rpy_matches_scipy_extrinsic_xyz(rpy):
    q = quat.from_rpy(rpy)
    assert q[0] >= 0
    np.testing.assert_allclose(quat.to_matrix(q), Rotation.from_euler('xyz', rpy).as_matrix(),
                               atol=EXACT)
    back, singular = quat.to_rpy(q)
    assert not singular
    assert_angles_close(back, rpy, atol=1e-9)
    assert_angles_close(back, Rotation.from_euler('xyz', rpy).as_euler('xyz'), atol=1e-9)


@pytest.mark.parametrize('pitch', [np.pi / 2, -np.pi / 2])
def test_rpy_singular_at_pitch_half_pi(pitch):
    q = quat.from_rpy([0.4, pitch, -1.1])
    rpy, singular = quat.to_rpy(q)
    assert singular
    assert rpy[0] == 0.0
    assert rpy[1] == pytest.approx(pitch, abs=1e-7)
    np.testing.assert_allclose(quat.to_matrix(quat.from_rpy(rpy)), quat.to_matrix(q), atol=1e-12)


@pytest.mark.parametrize('pitch', [np.pi / 2 - 1e-6, -np.pi / 2 + 1e-6])
def test_rpy_near_singular_still_reproduces_R(pitch):
    # Within the flag's tolerance band but not exactly at gimbal lock: the returned angles must
    # still describe the rotation (the docstring's 'valid but not unique answer').
    q = quat.from_rpy([0.4, pitch, -1.1])
    rpy, singular = quat.to_rpy(q)
    assert singular
    np.testing.assert_allclose(quat.to_matrix(quat.from_rpy(rpy)), quat.to_matrix(q), atol=1e-9)


zxz_angles = st.tuples(st.floats(-np.pi, np.pi), st.floats(0.01, np.pi - 0.01),
                       st.floats(-np.pi, np.pi)).map(np.array)


@settings(max_examples=60, deadline=None)
@given(zxz_angles)
def test_euler_zxz_matches_paper_and_scipy_intrinsic(angles):
    psi, theta, phi = angles
    q = quat.from_euler_zxz(angles)
    R = quat.to_matrix(q)
    np.testing.assert_allclose(R, rz(psi) @ rx(theta) @ rz(phi), atol=EXACT)
    np.testing.assert_allclose(R, Rotation.from_euler('ZXZ', angles).as_matrix(), atol=EXACT)
    # The paper's expanded matrix of section 2.1, a few entries.
    assert R[0, 2] == pytest.approx(np.sin(psi) * np.sin(theta), abs=EXACT)
    assert R[2, 0] == pytest.approx(np.sin(theta) * np.sin(phi), abs=EXACT)
    assert R[2, 2] == pytest.approx(np.cos(theta), abs=EXACT)
    back, singular = quat.to_euler_zxz(q)
    assert not singular
    assert 0.0 <= back[1] <= np.pi
    assert_angles_close(back, angles, atol=1e-9)
    assert_angles_close(back, Rotation.from_euler('ZXZ', angles).as_euler('ZXZ'), atol=1e-9)


@pytest.mark.parametrize('theta', [0.0, np.pi])
def test_euler_zxz_singular_flag(theta):
    q = quat.from_euler_zxz([0.7, theta, -1.1])
    angles, singular = quat.to_euler_zxz(q)
    assert singular
    assert angles[2] == 0.0
    assert angles[1] == pytest.approx(theta, abs=1e-7)
    np.testing.assert_allclose(quat.to_matrix(quat.from_euler_zxz(angles)), quat.to_matrix(q),
                               atol=1e-12)
    # Only psi + phi (theta = 0) or psi - phi (theta = pi) is determined.
    expected = 0.7 - 1.1 if theta == 0.0 else 0.7 + 1.1
    assert_angles_close(angles[0], expected, atol=1e-12)


@pytest.mark.parametrize('theta', [1e-6, np.pi - 1e-6])
def test_euler_zxz_near_singular_still_reproduces_R(theta):
    q = quat.from_euler_zxz([0.7, theta, -1.1])
    angles, singular = quat.to_euler_zxz(q)
    assert singular
    np.testing.assert_allclose(quat.to_matrix(quat.from_euler_zxz(angles)), quat.to_matrix(q),
                               atol=1e-9)


def test_euler_conversions_vectorised():
    angles = np.array([[0.1, 0.2, 0.3], [0.5, 0.0, 0.2], [-1.0, np.pi, 2.0]])
    zxz, singular = quat.to_euler_zxz(quat.from_euler_zxz(angles))
    assert zxz.shape == (3, 3)
    np.testing.assert_array_equal(singular, [False, True, True])
    rpy, singular = quat.to_rpy(quat.from_rpy(angles))
    np.testing.assert_array_equal(singular, [False, False, False])
    np.testing.assert_allclose(rpy[0], angles[0], atol=1e-12)


def test_multiply_is_the_cross_product_formula_bit_for_bit():
    """Written out by component, the product keeps np.cross's values (logs verify alike)."""
    rng = np.random.default_rng(11)
    for p, q in ((rng.normal(size=(300, 4)), rng.normal(size=(300, 4))),
                 (rng.normal(size=4), rng.normal(size=(7, 5, 4))),
                 (rng.normal(size=(6, 1, 4)), rng.normal(size=(5, 4)))):
        pw, pv, qw, qv = p[..., :1], p[..., 1:], q[..., :1], q[..., 1:]
        expected = np.concatenate([pw * qw - np.sum(pv * qv, -1, keepdims=True),
                                   pw * qv + qw * pv + np.cross(pv, qv)], -1)
        product = quat.multiply(p, q)
        assert product.shape == expected.shape and product.tobytes() == expected.tobytes()


def test_cross_is_numpys_cross_bit_for_bit():
    """quat.cross: np.cross's values for (..., 3) vectors, shapes broadcast."""
    rng = np.random.default_rng(13)
    for u, w in ((rng.normal(size=(200, 3)), rng.normal(size=(200, 3))),
                 (rng.normal(size=3), rng.normal(size=(4, 6, 3))),
                 (rng.normal(size=(5, 1, 3)), rng.normal(size=(7, 3)))):
        got, expected = quat.cross(u, w), np.cross(u, w)
        assert got.shape == expected.shape and got.tobytes() == expected.tobytes()
