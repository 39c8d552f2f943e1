"""
Metrics computed by the benchmark itself from sampled orientations only.

omega and alpha come from central differences of the rotation matrices R(t) sampled at 1 kHz
(one-sided second-order differences at the ends): R_dot R^T = S(omega) in the fixed frame, and
alpha is the central difference of omega. No method's own derivative output is used for the
smoothness figures; it is only compared against these differences (``derivative_mismatch``).
"""

import numpy as np

#: Sampling rate of the smoothness metrics (issue 5: 1 kHz).
RATE_HZ = 1000.0


def to_matrix(q):
    """Rotation matrices (n, 3, 3) of quaternions (n, 4) wxyz (normalised first)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def _vee(rate, R):
    """Return omega from R_dot and R: the skew part of R_dot R^T, as a vector (fixed frame)."""
    W = rate @ np.swapaxes(R, -1, -2)
    return 0.5 * np.stack([W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0],
                           W[..., 1, 0] - W[..., 0, 1]], -1)


def omega_alpha(q, h):
    """Return omega and alpha (n, 3) by differences of R(t) sampled every h s (order 2)."""
    R = to_matrix(q)
    omega = _vee(np.gradient(R, h, axis=0, edge_order=2), R)
    alpha = np.gradient(omega, h, axis=0, edge_order=2)
    return omega, alpha


def one_sided_omega(q_minus2, q_minus1, q0, h):
    """
    Return omega at the last of three samples h apart (second-order one-sided difference of R).

    Pass the samples in the other order (t + 2h, t + h, t) and -h for the right-hand value.
    """
    R2, R1, R0 = to_matrix(q_minus2), to_matrix(q_minus1), to_matrix(q0)
    return _vee((3.0 * R0 - 4.0 * R1 + R2) / (2.0 * h), R0)


def angle_between(p, q):
    """Rotation angle (rad) between orientations p and q (n, 4), sign-insensitive."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    p = p / np.linalg.norm(p, axis=-1, keepdims=True)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    # Relative rotation r = p^* q: its scalar part is p.q; its vector part's norm is sin(angle/2).
    dot = np.sum(p * q, axis=-1)
    vector = (p[..., :1] * q[..., 1:] - q[..., :1] * p[..., 1:]
              - np.cross(p[..., 1:], q[..., 1:]))
    return 2.0 * np.arctan2(np.linalg.norm(vector, axis=-1), np.abs(dot))


def sign_insensitive_difference(p, q):
    """Largest of min(|p - q|, |p + q|) over samples: movement of the output as 4-vectors."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    return float(np.max(np.minimum(np.linalg.norm(p - q, axis=-1),
                                   np.linalg.norm(p + q, axis=-1))))


def smoothness(q_of, times, quats, rate=RATE_HZ):
    """
    Smoothness figures of one plan, from its orientations only.

    ``q_of(t)`` returns (m, 4) wxyz at absolute times t. Returns a dict: waypoint error (rad,
    max over knots), max |omega| (rad/s), max |alpha| (rad/s^2), integral of |alpha|^2 dt
    (rad^2/s^3), largest rotation between consecutive samples (rad), largest omega jump at an
    interior knot (rad/s, one-sided differences on each side), |omega| and |alpha| at both ends.
    """
    times = np.asarray(times, dtype=float)
    h = 1.0 / rate
    t = times[0] + h * np.arange(int(np.floor((times[-1] - times[0]) * rate + 1e-9)) + 1)
    q = np.asarray(q_of(t), dtype=float)
    omega, alpha = omega_alpha(q, h)
    speed, accel = np.linalg.norm(omega, axis=1), np.linalg.norm(alpha, axis=1)
    out = {
        'samples': int(len(t)),
        'waypoint_error': float(np.max(angle_between(q_of(times), quats))),
        'max_omega': float(speed.max()),
        'max_alpha': float(accel.max()),
        'int_alpha2': float(np.trapezoid(accel ** 2, dx=h)),
        # Largest rotation between consecutive samples: catches jumps that the skew part of
        # R_dot R^T cannot see (a jump by 180 degrees is a symmetric R(t+h) R(t)^T).
        'max_step': float(np.max(angle_between(q[1:], q[:-1]))) if len(q) > 1 else 0.0,
    }
    # Ends and knots: dedicated samples at t_k and t_k +- h, 2h.
    first, last = times[0], times[-1]
    ends = q_of(np.array([first, first + h, first + 2 * h, last - 2 * h, last - h, last]))
    out['omega_start'] = float(np.linalg.norm(one_sided_omega(ends[2], ends[1], ends[0], -h)))
    out['omega_end'] = float(np.linalg.norm(one_sided_omega(ends[3], ends[4], ends[5], h)))
    out['alpha_start'] = float(accel[0])
    out['alpha_end'] = float(accel[-1])
    inner = times[1:-1]
    if len(inner):
        offsets = np.array([-2, -1, 0, 1, 2]) * h
        s = q_of((inner[:, None] + offsets).ravel()).reshape(len(inner), 5, 4)
        left = one_sided_omega(s[:, 0], s[:, 1], s[:, 2], h)
        right = one_sided_omega(s[:, 4], s[:, 3], s[:, 2], -h)
        out['omega_jump'] = float(np.max(np.linalg.norm(right - left, axis=1)))
    else:
        out['omega_jump'] = 0.0
    return out


def derivative_mismatch(kinematics, times, scale_omega, scale_alpha, rate=RATE_HZ, bursts=200):
    """
    Compare a method's own omega and alpha with differences of its own orientations.

    At ``bursts`` times spread over the range (none within 3 samples of a knot, where a piecewise
    method's derivatives jump) the method is sampled at t + (-2..2) h; omega by central
    differences of R at t - h, t, t + h, alpha by the central difference of those. Returns the
    largest |omega_own - omega_fd| (rad/s), |alpha_own - alpha_fd| (rad/s^2), and each relative
    to ``scale_omega`` and ``scale_alpha`` (the largest |omega| and |alpha| of the trajectory).
    """
    times = np.asarray(times, dtype=float)
    h = 1.0 / rate
    centers = np.linspace(times[0] + 3 * h, times[-1] - 3 * h, bursts)
    centers = centers[np.min(np.abs(centers[:, None] - times[None, :]), axis=1) > 3 * h]
    if not len(centers):
        return None
    offsets = np.arange(-2, 3) * h
    q, omega, alpha = kinematics((centers[:, None] + offsets).ravel())
    R = to_matrix(np.asarray(q)).reshape(len(centers), 5, 3, 3)
    fd = np.stack([_vee((R[:, i + 1] - R[:, i - 1]) / (2 * h), R[:, i]) for i in (1, 2, 3)], 1)
    fd_alpha = (fd[:, 2] - fd[:, 0]) / (2 * h)
    own_omega = np.asarray(omega).reshape(len(centers), 5, 3)[:, 2]
    own_alpha = np.asarray(alpha).reshape(len(centers), 5, 3)[:, 2]
    e_omega = float(np.max(np.linalg.norm(own_omega - fd[:, 1], axis=1)))
    e_alpha = float(np.max(np.linalg.norm(own_alpha - fd_alpha, axis=1)))
    scale_w, scale_a = (scale_omega or 1.0), (scale_alpha or 1.0)
    return {'omega_error': e_omega, 'alpha_error': e_alpha,
            'omega_relative': e_omega / scale_w, 'alpha_relative': e_alpha / scale_a}


def fit_slope(n, seconds):
    """Least-squares slope of log(seconds) against log(n); None with fewer than 2 points."""
    n, seconds = np.asarray(n, dtype=float), np.asarray(seconds, dtype=float)
    ok = np.isfinite(seconds) & (seconds > 0)
    if ok.sum() < 2:
        return None
    slope, _ = np.polyfit(np.log(n[ok]), np.log(seconds[ok]), 1)
    return float(slope)
