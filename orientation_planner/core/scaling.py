"""
Live speed scaling: the plan's own clock tau(t) runs at the factor f(t) in [0, 1] of the node's.

A plan P(tau) is published as p(t) = P(tau(t)) with dtau/dt = f(t), so (' = d/dtau, dots d/dt)

    v = P' f,   a = P'' f^2 + P' f_dot,   omega = Omega f,   alpha = Alpha f^2 + Omega f_dot.

A new target b_k, accepted at tick instant t_k, adds a ramp of the step D_k = b_k - b_(k-1) (the
previous target, not the factor in force):

    f(t) = b_0 + sum_k D_k S((t - t_k) / T_k),   S(u) = 10 u^3 - 15 u^4 + 6 u^5 on [0, 1],

S = 0 before and 1 after. S' and S'' vanish at both ends, so every ramp starts and ends with
f_dot = f_ddot = 0 and a ramp starting mid-ramp leaves f, f_dot and f_ddot continuous: published
velocity and acceleration have no step, and the jerk none either. T_k = |D_k| ramp_s, but a ramp
never ends before the one before it (T_k >= end_(k-1) - t_k). Then the ramps' phases are ordered,
S_1(t) >= S_2(t) >= ... at every t, and f = b_0 (1 - S_1) + sum_k b_k (S_k - S_(k+1)) + b_n S_n is
a convex combination of the targets: it stays in [0, 1] whatever the targets and their timing.
tau is f's exact integral, with I(u) = int_0^u S = 5/2 u^4 - 3 u^5 + u^6 (I(1) = 1/2):

    tau(t) = tau_0 + b_0 (t - t_0) + sum_k D_k T_k I((t - t_k) / T_k),

so the plan time of each tick is a closed form of its stamp, never an accumulated sum; after the
last ramp's end f is its target exactly (0: the pose holds, twist and accel are exactly 0).
Times are int ns of the node clock, as tick stamps; tau and durations are float s. Each version
of a schedule (``version``: the factors accepted) is evaluated elementwise, so that every stamp
gets the same floats whatever array it is in: verify, given the same versions, gets the node's.
"""

from dataclasses import dataclass, replace
import math

import numpy as np

from ..errors import clip, PlanningError
from .timing import NS
from .trajectory import TrajectorySample


@dataclass(frozen=True, slots=True)
class Ramp:
    """One accepted target: its ramp starts at ``start_ns`` and lasts ``duration_ns`` (> 0)."""

    start_ns: int
    duration_ns: int
    step: float                 # the target less the target before
    target: float

    @property
    def end_ns(self) -> int:
        """Return the instant the ramp ends, ns."""
        return self.start_ns + self.duration_ns


@dataclass(frozen=True, slots=True)
class ScalingAt:
    """The factor f (n,) and its rate f_dot (n,) 1/s at n instants."""

    factor: np.ndarray
    rate: np.ndarray


def _phase(stamps: np.ndarray, ramps: tuple[Ramp, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Return the ramps' phases u (n, m) (not clipped) and their durations T (m,) s."""
    starts = np.array([ramp.start_ns for ramp in ramps], dtype=np.int64)
    durations = np.array([ramp.duration_ns for ramp in ramps], dtype=float) / NS
    u = ((stamps[:, None] - starts[None, :]) / NS) / durations[None, :]
    return u, durations


def smoothstep(u: np.ndarray) -> np.ndarray:
    """Return S(u) = 10 u^3 - 15 u^4 + 6 u^5, 0 before 0 and 1 after 1."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def smoothstep_rate(u: np.ndarray) -> np.ndarray:
    """Return S'(u) = 30 u^2 (1 - u)^2, 0 outside [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    w = u * (1.0 - u)
    return 30.0 * w * w


def smoothstep_integral(u: np.ndarray) -> np.ndarray:
    """Return int_0^u S = 5/2 u^4 - 3 u^5 + u^6 on [0, 1]; 0 before, 1/2 + (u - 1) after."""
    inside = np.clip(u, 0.0, 1.0)
    square = inside * inside
    return square * square * (2.5 + inside * (-3.0 + inside)) + np.maximum(u - 1.0, 0.0)


@dataclass(frozen=True, slots=True)
class SpeedSchedule:
    """
    The factor schedule, replaced whole on every change.

    ``factor`` is in force from ``base_ns`` (plan clock ``base_tau`` s), then the ``ramps``
    (starts and ends non-decreasing) lead to ``target``, the last accepted.

    ``scaled``: a factor other than 1 was in force since the node started; until then plan time
    is the node clock's, computed as it always was ((t - start) / NS). ``version``: the number
    of retargets that made it.
    """

    base_ns: int
    base_tau: float
    factor: float
    ramps: tuple[Ramp, ...] = ()
    scaled: bool = False
    version: int = 0

    @classmethod
    def start(cls, factor: float, base_ns: int) -> 'SpeedSchedule':
        """Return the schedule of a node that starts at ``base_ns`` with ``factor``."""
        return cls(base_ns, 0.0, float(factor), (), factor != 1.0)

    @property
    def target(self) -> float:
        """Return the factor the schedule ends at."""
        return self.ramps[-1].target if self.ramps else self.factor

    @property
    def end_ns(self) -> int:
        """Return the instant the last ramp ends (base_ns without ramps)."""
        return self.ramps[-1].end_ns if self.ramps else self.base_ns

    def retarget(self, target: float, start_ns: int, ramp_s: float,
                 fold_ns: int | None = None) -> 'SpeedSchedule':
        """
        Return the schedule with a ramp to ``target`` from ``start_ns`` (a tick, not before).

        ``ramp_s``: s for a full 0 to 1 change (> 0). Ramps that ended by ``fold_ns`` (at
        most start_ns; None: start_ns) are folded into the base: every instant from there on
        keeps its tau, and the schedule stays as short as the ramps in progress.
        """
        schedule = self._folded(start_ns if fold_ns is None else min(fold_ns, start_ns))
        schedule = replace(schedule, version=self.version + 1)
        step = float(target) - schedule.target
        if step == 0.0:
            return schedule
        duration = max(round(abs(step) * ramp_s * NS), schedule.end_ns - start_ns, 1)
        return replace(schedule, ramps=(*schedule.ramps, Ramp(start_ns, duration, step,
                                                              float(target))), scaled=True)

    def shifted(self, ns: int) -> 'SpeedSchedule':
        """Return the schedule moved by ``ns`` on the node clock (the tick grid moved back)."""
        return replace(self, base_ns=self.base_ns + ns, ramps=tuple(
            replace(ramp, start_ns=ramp.start_ns + ns) for ramp in self.ramps))

    def _folded(self, until_ns: int) -> 'SpeedSchedule':
        done = [k for k, ramp in enumerate(self.ramps) if ramp.end_ns <= until_ns]
        if not done:
            return self
        last = self.ramps[done[-1]]
        return replace(self, base_ns=last.end_ns, base_tau=float(self.tau([last.end_ns])[0]),
                       factor=last.target, ramps=self.ramps[done[-1] + 1:])

    def tau(self, stamps) -> np.ndarray:
        """Return the plan clock tau, s, at ``stamps`` (n,) int ns (not before base_ns)."""
        stamps = np.asarray(stamps, dtype=np.int64)
        tau = self.base_tau + self.factor * ((stamps - self.base_ns) / NS)
        if not self.ramps:
            return tau
        u, durations = _phase(stamps, self.ramps)
        steps = np.array([ramp.step for ramp in self.ramps])
        tau = tau + (smoothstep_integral(u) * (steps * durations)[None, :]).sum(axis=1)
        after = stamps >= self.end_ns       # the target exactly: 0 holds the plan clock
        if after.any():
            end = self.end_ns
            held = self._unramped(end) + self.target * ((stamps[after] - end) / NS)
            tau[after] = held
        return tau

    def _unramped(self, stamp_ns: int) -> float:
        """Return tau at ``stamp_ns`` by the ramps' formula (the value held after the end)."""
        u, durations = _phase(np.array([stamp_ns], dtype=np.int64), self.ramps)
        steps = np.array([ramp.step for ramp in self.ramps])
        return float(self.base_tau + self.factor * ((stamp_ns - self.base_ns) / NS) +
                     (smoothstep_integral(u[0]) * steps * durations).sum())

    def at(self, stamps) -> ScalingAt:
        """Return the factor and its rate at ``stamps`` (n,) int ns."""
        stamps = np.asarray(stamps, dtype=np.int64)
        if not self.ramps:
            return ScalingAt(np.full(len(stamps), self.factor), np.zeros(len(stamps)))
        u, durations = _phase(stamps, self.ramps)
        steps = np.array([ramp.step for ramp in self.ramps])
        factor = np.clip(self.factor + (smoothstep(u) * steps).sum(axis=1), 0.0, 1.0)
        rate = (smoothstep_rate(u) * (steps / durations)).sum(axis=1)
        after = stamps >= self.end_ns
        factor[after], rate[after] = self.target, 0.0
        return ScalingAt(factor, rate)

    def plan_times(self, stamps, start_ns: int, start_tau: float) -> np.ndarray:
        """
        Return a plan's own times, s, at ``stamps`` (n,) int ns.

        The plan started at ``start_ns`` = plan clock ``start_tau`` (tau(start_ns)).
        """
        stamps = np.asarray(stamps, dtype=np.int64)
        if not self.scaled:
            return (stamps - start_ns) / NS
        return self.tau(stamps) - start_tau


def scale_sample(sample: TrajectorySample, scaling: ScalingAt) -> TrajectorySample:
    """
    Return the derivatives on the node clock of a plan sampled at its own times.

    v = P' f, a = P'' f^2 + P' f_dot; omega and alpha alike (module docstring).
    """
    f, rate = scaling.factor[:, None], scaling.rate[:, None]
    return TrajectorySample(sample.t, sample.p, sample.v * f, sample.a * f * f + sample.v * rate,
                            sample.q, sample.omega * f,
                            sample.alpha * f * f + sample.omega * rate)


def check_factor(name: str, value: object) -> float:
    """Return ``value`` as a factor in [0, 1]; PlanningError naming ``name`` if it is not one."""
    try:
        factor = float(value)
    except (TypeError, ValueError):
        raise PlanningError(f'{name}: {clip(repr(value))} is not a number') from None
    if not (math.isfinite(factor) and 0.0 <= factor <= 1.0):
        raise PlanningError(f'{name}: {factor!r} is not in [0, 1]')
    return factor
