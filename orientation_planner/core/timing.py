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


def _polynomial(coefficients: list, tau: np.ndarray) -> np.ndarray:
    """s(tau) = sum c_k tau^k and its first three tau-derivatives; shape (4, *tau.shape)."""
    poly = np.polynomial.Polynomial(coefficients)
    return np.stack([poly(tau), poly.deriv(1)(tau), poly.deriv(2)(tau), poly.deriv(3)(tau)])


def _normalised_law(law: str, tau: np.ndarray) -> np.ndarray:
    """Evaluate the law on tau in [0, 1] and its first three d/dtau; (4, *tau.shape)."""
    if law == 'cubic':          # 3 tau^2 - 2 tau^3: the paper's example
        return _polynomial([0, 0, 3, -2], tau)
    if law == 'quintic':        # also s'' = 0 at both ends
        return _polynomial([0, 0, 0, 10, -15, 6], tau)
    if law == 'septic':         # also s''' = 0 at both ends
        return _polynomial([0, 0, 0, 0, 35, -84, 70, -20], tau)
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
