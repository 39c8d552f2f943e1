"""
Time in the planner: the nanosecond count of stamps, and timing laws (paper section 3.1, eq. 14).

Every law rises from s(0) = 0 to s(T) = 1 with s'(0) = s'(T) = 0. Before the start s holds 0 and
after the end it holds 1, with all derivatives zero there.
"""

import numpy as np
from numpy.typing import ArrayLike

from ..errors import clip, PlanningError

#: Nanoseconds in a second: ROS stamps and MCAP log times are integer nanoseconds.
NS = 1_000_000_000

LAWS = ('cubic', 'quintic', 'septic', 'harmonic', 'cycloidal')


def _with_derivatives(coefficients: tuple) -> tuple:
    """Return the coefficients c_0, c_1, ... of s(tau) and of its first three derivatives."""
    rows = [tuple(float(c) for c in coefficients)]
    for _ in range(3):
        rows.append(tuple(k * c for k, c in enumerate(rows[-1]))[1:] or (0.0,))
    return tuple(rows)


#: The polynomial laws: s(tau) and its first three tau-derivatives, coefficients from c_0.
POLYNOMIAL_LAWS = {
    'cubic': _with_derivatives((0, 0, 3, -2)),      # 3 tau^2 - 2 tau^3: the paper's example
    'quintic': _with_derivatives((0, 0, 0, 10, -15, 6)),        # also s'' = 0 at both ends
    'septic': _with_derivatives((0, 0, 0, 0, 35, -84, 70, -20)),    # also s''' = 0 at ends
}


def _polynomial(rows: tuple, tau: np.ndarray) -> np.ndarray:
    """
    Evaluate the polynomials ``rows`` (4 coefficient tuples, from c_0) at tau -> (4, *tau.shape).

    Horner's rule in the order of operations of numpy's polyval (its values, bit for bit),
    without building Polynomial objects on every call.
    """
    out = np.empty((4,) + np.shape(tau))
    for k, coefficients in enumerate(rows):
        value = coefficients[-1] + tau * 0.0
        for c in coefficients[-2::-1]:
            value = c + value * tau
        out[k] = value
    return out


def _normalised_law(law: str, tau: np.ndarray) -> np.ndarray:
    """Evaluate the law on tau in [0, 1] and its first three d/dtau; (4, *tau.shape)."""
    if law in POLYNOMIAL_LAWS:
        return _polynomial(POLYNOMIAL_LAWS[law], tau)
    if law == 'harmonic':       # (1 - cos(pi tau)) / 2
        w = np.pi
        return np.stack([(1 - np.cos(w * tau)) / 2, w * np.sin(w * tau) / 2,
                         w ** 2 * np.cos(w * tau) / 2, -w ** 3 * np.sin(w * tau) / 2])
    if law == 'cycloidal':      # tau - sin(2 pi tau) / (2 pi): s'' = 0 at both ends
        w = 2 * np.pi
        return np.stack([tau - np.sin(w * tau) / w, 1 - np.cos(w * tau),
                         w * np.sin(w * tau), w ** 2 * np.cos(w * tau)])
    raise AssertionError(law)  # unreachable: check_law ran first


def check_law(law: str) -> None:
    """Raise PlanningError unless ``law`` names one of LAWS."""
    if law not in LAWS:
        raise PlanningError(f'timing_law: unknown law {clip(repr(law))}; expected one of '
                            f'{", ".join(LAWS)}')


def timing_law(t: ArrayLike, duration: float, law: str = 'cubic') -> np.ndarray:
    """
    Evaluate s(t) and its time derivatives for a motion of ``duration`` seconds.

    Parameters
    ----------
    t : float or array_like, shape (n,)
        Time in seconds from the start of the motion.
    duration : float
        T > 0, seconds.
    law : str
        One of LAWS.

    Returns
    -------
    ndarray, shape (4,) or (4, n)
        s, ds/dt (1/s), d2s/dt2 (1/s^2), d3s/dt3 (1/s^3). Outside [0, T] s is clamped to 0 or 1
        and the derivatives are zero.

    """
    check_law(law)
    if not np.isfinite(duration) or duration <= 0:
        raise PlanningError(f'timing_law: duration must be a positive finite number, got '
                            f'{duration!r}')
    t = np.asarray(t, dtype=float)
    tau = np.clip(t / duration, 0.0, 1.0)
    out = _normalised_law(law, tau)
    out = out / duration ** np.arange(4).reshape((4,) + (1,) * t.ndim)
    outside = (t < 0) | (t > duration)
    out[1:, outside] = 0.0
    return out
