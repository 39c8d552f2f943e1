"""
Euler-parameter (unit quaternion) algebra of the paper's section 2.

A quaternion is ``(w, x, y, z)`` = the paper's ``xi = [eta, eps1, eps2, eps3]``; arrays have shape
(..., 4) and every function works over leading axes. Angular velocities are in the fixed frame
unless the name ends in ``_body``. ROS order (x, y, z, w) appears only in ``to_xyzw`` and
``from_xyzw``.
"""

import numpy as np
from numpy.typing import ArrayLike

from ..errors import PlanningError

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
#: Largest | |q| - 1 | accepted as a unit quaternion written with few digits (normalised then):
#: hand-typed one- or two-digit components are a few per cent off (0.7 for 1/sqrt(2): 1 %), the
#: paper's 4 digits 1e-4, float32 1e-7. Further from 1 is a mistake, not rounding.
UNIT_NORM_TOLERANCE = 0.05
#: Below this sin(theta) (z-x-z) or cos(pitch) (rpy) the regular formulas are undefined.
_UNDEFINED_ANGLE = 1e-12


def _as_quaternion(q: ArrayLike) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,):
        raise PlanningError(f'quaternion: expected shape (..., 4), got {q.shape}')
    return q


def skew(v: ArrayLike) -> np.ndarray:
    """S(v), the matrix with S(v) u = v x u (paper after eq. 8); shape (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = np.zeros_like(x)
    return np.stack([np.stack([zero, -z, y], -1),
                     np.stack([z, zero, -x], -1),
                     np.stack([-y, x, zero], -1)], -2)


def E(q: ArrayLike) -> np.ndarray:
    """Return the matrix of eq. 8, [-eps, eta I + S(eps)]; shape (..., 4) -> (..., 3, 4)."""
    q = _as_quaternion(q)
    eta, eps = q[..., 0], q[..., 1:]
    return np.concatenate([-eps[..., None], eta[..., None, None] * np.eye(3) + skew(eps)], -1)


def G(q: ArrayLike) -> np.ndarray:
    """Return the matrix [-eps, eta I - S(eps)] (after eq. 8); shape (..., 4) -> (..., 3, 4)."""
    q = _as_quaternion(q)
    eta, eps = q[..., 0], q[..., 1:]
    return np.concatenate([-eps[..., None], eta[..., None, None] * np.eye(3) - skew(eps)], -1)


def to_matrix(q: ArrayLike) -> np.ndarray:
    """
    Rotation matrix R(xi) = (eta^2 - eps.eps) I + 2 eta S(eps) + 2 eps eps^T (eq. 7).

    The paper prints the last term as eps eps^T; its expanded matrix (and E G^T) has the factor 2.
    Shape (..., 4) -> (..., 3, 3); q must be of unit norm.
    """
    q = _as_quaternion(q)
    return np.einsum('...ij,...kj->...ik', E(q), G(q))


def from_matrix(R: ArrayLike) -> np.ndarray:
    """
    Convert rotation matrices R to unit quaternions with eta >= 0; (..., 3, 3) -> (..., 4).

    Eq. 9 takes square roots of all four diagonal combinations, which loses precision where a
    component nearly vanishes (the paper's xi0 has eps1 = 0.0076). This uses Shepperd's choice:
    the largest of eta^2, eps_i^2 comes from its square root, the others from off-diagonal sums,
    then the sign is set so that eta >= 0 (eta = 0 exactly: the first nonzero eps_i > 0).
    """
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise PlanningError(f'rotation matrix: expected shape (..., 3, 3), got {R.shape}')
    r = R.reshape(-1, 3, 3)
    trace = np.trace(r, axis1=1, axis2=2)
    diag = np.diagonal(r, axis1=1, axis2=2)
    # 4 * (eta^2, eps1^2, eps2^2, eps3^2), each up to rounding.
    squares = np.stack([1 + trace, 1 + 2 * diag[:, 0] - trace,
                        1 + 2 * diag[:, 1] - trace, 1 + 2 * diag[:, 2] - trace], -1)
    pivot = np.argmax(squares, axis=1)
    s32, s13, s21 = r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]
    a12, a13, a23 = r[:, 0, 1] + r[:, 1, 0], r[:, 0, 2] + r[:, 2, 0], r[:, 1, 2] + r[:, 2, 1]
    # Row i: 4 * xi_pivot * xi, for pivot i.
    candidates = np.stack([
        np.stack([squares[:, 0], s32, s13, s21], -1),
        np.stack([s32, squares[:, 1], a12, a13], -1),
        np.stack([s13, a12, squares[:, 2], a23], -1),
        np.stack([s21, a13, a23, squares[:, 3]], -1)], 1)
    chosen = candidates[np.arange(len(r)), pivot]
    q = chosen / (2.0 * np.sqrt(np.maximum(squares[np.arange(len(r)), pivot], 1e-300)))[:, None]
    q = canonical(normalize(q))
    return q.reshape(R.shape[:-2] + (4,))


def canonical(q: ArrayLike) -> np.ndarray:
    """Choose the sign of q with eta >= 0 (for eta = 0, the first nonzero of eps positive)."""
    q = _as_quaternion(q)
    lead = np.where(q[..., :1] != 0, q[..., :1],
                    np.where(q[..., 1:2] != 0, q[..., 1:2],
                             np.where(q[..., 2:3] != 0, q[..., 2:3], q[..., 3:4])))
    return np.where(lead < 0, -q, q)


def norm(q: ArrayLike) -> np.ndarray:
    """Euclidean norm of quaternions, shape (..., 4) -> (...)."""
    return np.linalg.norm(_as_quaternion(q), axis=-1)


def normalize(q: ArrayLike) -> np.ndarray:
    """Return q / |q| (eq. 6); raises PlanningError for a zero or non-finite quaternion."""
    q = _as_quaternion(q)
    n = norm(q)
    if not np.all(np.isfinite(n)) or np.any(n == 0):
        raise PlanningError(f'quaternion: cannot normalise a zero or non-finite quaternion {q!r}')
    return q / n[..., None]


def conjugate(q: ArrayLike) -> np.ndarray:
    """Conjugate (eta, -eps): the inverse rotation of a unit quaternion."""
    q = _as_quaternion(q)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def multiply(p: ArrayLike, q: ArrayLike) -> np.ndarray:
    """
    Hamilton product p q (apply q, then p); shapes broadcast over (..., 4).

    eta_p eta_q - eps_p . eps_q, eta_p eps_q + eta_q eps_p + eps_p x eps_q (eq. 7), by
    component (``cross``), with the values of the np.sum and np.cross formula.
    """
    p, q = _as_quaternion(p), _as_quaternion(q)
    pw, pv, qw, qv = p[..., :1], p[..., 1:], q[..., :1], q[..., 1:]
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    out[..., 0] = pw[..., 0] * qw[..., 0] - (pv[..., 0] * qv[..., 0] + pv[..., 1] * qv[..., 1]
                                             + pv[..., 2] * qv[..., 2])
    out[..., 1:] = pw * qv + qw * pv + cross(pv, qv)
    return out


def cross(u: ArrayLike, w: ArrayLike) -> np.ndarray:
    """
    Cross products u x w of vectors (..., 3), shapes broadcast.

    By component, in np.cross's order of operations (its values) without its axis handling.
    """
    u, w = np.asarray(u, dtype=float), np.asarray(w, dtype=float)
    out = np.empty(np.broadcast_shapes(u.shape, w.shape))
    out[..., 0] = u[..., 1] * w[..., 2] - u[..., 2] * w[..., 1]
    out[..., 1] = u[..., 2] * w[..., 0] - u[..., 0] * w[..., 2]
    out[..., 2] = u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0]
    return out


def rotate(q: ArrayLike, v: ArrayLike) -> np.ndarray:
    """R(q) v for unit quaternions q (..., 4) and vectors v (..., 3)."""
    return np.einsum('...ij,...j->...i', to_matrix(q), np.asarray(v, dtype=float))


def exp(v: ArrayLike) -> np.ndarray:
    """Exponential of the pure quaternion (0, v): (cos|v|, sin|v| v/|v|); (..., 3) -> (..., 4)."""
    v = np.asarray(v, dtype=float)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.concatenate([np.cos(angle), np.sinc(angle / np.pi) * v], -1)


def log(q: ArrayLike) -> np.ndarray:
    """
    Logarithm of unit quaternions: the vector v with exp(v) = q, |v| <= pi; (..., 4) -> (..., 3).

    For eta >= 0, 2 log(q) is the rotation vector (axis times angle, eq. 4). log(-1) is any
    vector of length pi; this returns [pi, 0, 0].
    """
    q = _as_quaternion(q)
    vector_norm = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    half_angle = np.arctan2(vector_norm, q[..., :1])
    # half_angle / |eps| from the components themselves: no sin() of an angle near pi.
    scale = np.divide(half_angle, vector_norm, out=np.zeros_like(half_angle),
                      where=vector_norm > 0)
    minus_one = (vector_norm[..., 0] == 0) & (q[..., 0] < 0)
    return np.where(minus_one[..., None], np.array([np.pi, 0.0, 0.0]), q[..., 1:] * scale)


def from_rotvec(rotvec: ArrayLike) -> np.ndarray:
    """Convert rotation vectors (axis * angle, rad) to quaternions, eq. 4; (..., 3) -> (..., 4)."""
    return exp(np.asarray(rotvec, dtype=float) / 2.0)


def to_rotvec(q: ArrayLike) -> np.ndarray:
    """Convert unit quaternions to rotation vectors (angle in [0, pi]); (..., 4) -> (..., 3)."""
    return 2.0 * log(canonical(q))


def from_xyzw(q_xyzw: ArrayLike) -> np.ndarray:
    """ROS / scipy order (x, y, z, w) -> (w, x, y, z)."""
    return np.roll(np.asarray(q_xyzw, dtype=float), 1, axis=-1)


def to_xyzw(q: ArrayLike) -> np.ndarray:
    """(w, x, y, z) -> ROS / scipy order (x, y, z, w)."""
    return np.roll(_as_quaternion(q), -1, axis=-1)


def omega_from_rate(q: ArrayLike, q_dot: ArrayLike) -> np.ndarray:
    """Angular velocity in the fixed frame, omega = 2 E xi_dot (eq. 11); (..., 4) -> (..., 3)."""
    return 2.0 * np.einsum('...ij,...j->...i', E(q), np.asarray(q_dot, dtype=float))


def omega_body_from_rate(q: ArrayLike, q_dot: ArrayLike) -> np.ndarray:
    """Angular velocity in the body frame, omega_body = 2 G(xi) xi_dot; (..., 4) -> (..., 3)."""
    return 2.0 * np.einsum('...ij,...j->...i', G(q), np.asarray(q_dot, dtype=float))


def rate_from_omega(q: ArrayLike, omega: ArrayLike) -> np.ndarray:
    """xi_dot = E(xi)^T omega / 2 (eq. 10), omega in the fixed frame; (..., 3) -> (..., 4)."""
    return 0.5 * np.einsum('...ji,...j->...i', E(q), np.asarray(omega, dtype=float))


def _axis_rotation(axis: int, angle: ArrayLike) -> np.ndarray:
    half = np.asarray(angle, dtype=float) / 2.0
    q = np.zeros(half.shape + (4,))
    q[..., 0] = np.cos(half)
    q[..., 1 + axis] = np.sin(half)
    return q


def from_euler_zxz(angles: ArrayLike) -> np.ndarray:
    """
    Convert the paper's z-x-z Euler angles [psi, theta, phi] (section 2.1) to quaternions.

    R = R_z(psi) R_x(theta) R_z(phi), rotations about the current axes. Shape (..., 3) -> (..., 4).
    """
    a = np.asarray(angles, dtype=float)
    return canonical(multiply(multiply(_axis_rotation(2, a[..., 0]), _axis_rotation(0, a[..., 1])),
                              _axis_rotation(2, a[..., 2])))


def to_euler_zxz(q: ArrayLike, tolerance: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """
    Z-x-z Euler angles [psi, theta, phi] of unit quaternions, theta in [0, pi].

    Returns ``(angles, singular)``: angles of shape (..., 3) and a boolean mask (...) that flags
    the singular poses of section 2.1 (r33 = +-1 within ``tolerance``: theta = 0 or pi), where
    only psi + phi (theta = 0) or psi - phi (theta = pi) is well determined. The angles always
    reproduce R; where sin(theta) vanishes phi is set to 0 and psi carries the whole angle, a
    valid but not unique answer.
    """
    R = to_matrix(q)
    r33 = R[..., 2, 2]
    theta = np.arctan2(np.hypot(R[..., 0, 2], R[..., 1, 2]), r33)
    singular = np.abs(np.abs(r33) - 1.0) <= tolerance
    psi = np.arctan2(R[..., 0, 2], -R[..., 1, 2])
    phi = np.arctan2(R[..., 2, 0], R[..., 2, 1])
    # At theta = 0: R = R_z(psi + phi); at theta = pi: R = R_z(psi - phi) R_x(pi).
    undefined = np.hypot(R[..., 0, 2], R[..., 1, 2]) < _UNDEFINED_ANGLE
    psi = np.where(undefined, np.arctan2(R[..., 1, 0], R[..., 0, 0]), psi)
    phi = np.where(undefined, 0.0, phi)
    return np.stack([psi, theta, phi], -1), singular


def from_rpy(rpy: ArrayLike) -> np.ndarray:
    """Roll, pitch, yaw (ROS convention: R = R_z(yaw) R_y(pitch) R_x(roll)) -> quaternion."""
    a = np.asarray(rpy, dtype=float)
    return canonical(multiply(multiply(_axis_rotation(2, a[..., 2]), _axis_rotation(1, a[..., 1])),
                              _axis_rotation(0, a[..., 0])))


def to_rpy(q: ArrayLike, tolerance: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """
    Roll, pitch, yaw of unit quaternions, pitch in [-pi/2, pi/2].

    Returns ``(rpy, singular)``; ``singular`` flags pitch = +-pi/2 (gimbal lock, |r31| = 1 within
    ``tolerance``), where only yaw -+ roll is well determined. The angles always reproduce R;
    where cos(pitch) vanishes roll is set to 0.
    """
    R = to_matrix(q)
    r31 = R[..., 2, 0]
    pitch = np.arctan2(-r31, np.hypot(R[..., 0, 0], R[..., 1, 0]))
    singular = np.abs(np.abs(r31) - 1.0) <= tolerance
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    # Gimbal lock: R = R_z(yaw) R_y(-+pi/2) R_x(roll) depends on yaw -+ roll only.
    undefined = np.hypot(R[..., 0, 0], R[..., 1, 0]) < _UNDEFINED_ANGLE
    yaw = np.where(undefined, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), yaw)
    roll = np.where(undefined, 0.0, roll)
    return np.stack([roll, pitch, yaw], -1), singular
