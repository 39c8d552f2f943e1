"""
One uniform interface over every method the benchmark compares.

``method.build(times, quats_wxyz)`` returns a plan (times are absolute seconds, quaternions
(n, 4) wxyz); ``plan.q(t)`` gives orientations (m, 4) wxyz at absolute times t in
[times[0], times[-1]], and, where the method offers its own derivatives,
``plan.kinematics(t)`` gives (q, omega, alpha) with omega and alpha in the fixed frame (rad/s,
rad/s^2), converted from the peer's own frame where needed. Input conversion to a peer's own types
(lists of quaternion objects, Rotation) is part of its build; the benchmark measures what a user
of that peer would run.

A peer that cannot be imported is listed with ``available = False`` and the reason; the harness
then reports it as unavailable and goes on.
"""

from dataclasses import dataclass, field
from importlib import metadata

import numpy as np

#: End conditions, so that tables compare like with like.
ZERO_OMEGA = 'zero omega'              # clamped: omega = 0 at both ends
ZERO_OMEGA_ALPHA = 'zero omega+alpha'  # omega = alpha = 0 at both ends
NATURAL = 'free omega (natural)'       # natural spline ends: omega free, 2nd derivative 0
FREE = 'free omega'                    # nothing imposed at the ends
PIECEWISE = 'piecewise (omega jumps)'  # slerp: constant omega per segment


@dataclass
class Method:
    """A method under test: metadata plus ``build(times, quats_wxyz) -> plan``."""

    key: str
    label: str
    package: str
    ends: str
    continuity: str
    build: object = None
    own_derivatives: bool = False
    per_sample: bool = False        # evaluation is a Python loop over samples
    deferred: bool = False          # no separate build step: all work happens at sampling
    available: bool = True
    reason: str = ''
    notes: list = field(default_factory=list)

    def summary(self):
        """Return the JSON-friendly description of this method."""
        fields = ('key', 'label', 'package', 'ends', 'continuity', 'own_derivatives',
                  'per_sample', 'deferred', 'available', 'reason', 'notes')
        return {k: getattr(self, k) for k in fields}


def _to_array(t):
    return np.atleast_1d(np.asarray(t, dtype=float))


# --- orientation_planner ------------------------------------------------------------------------

class _OursPlan:
    def __init__(self, planner):
        self.planner = planner

    def q(self, t):
        return self.planner.evaluate(_to_array(t))[0]

    def kinematics(self, t):
        return self.planner.evaluate(_to_array(t))


def _ours_spline(**options):
    from orientation_planner import QuaternionSpline

    def build(times, quats):
        return _OursPlan(QuaternionSpline(times, quats, **options))
    return build


def _ours_slerp(times, quats):
    from orientation_planner import PiecewiseSlerp
    return _OursPlan(PiecewiseSlerp(times, quats))


# --- scipy --------------------------------------------------------------------------------------

class _ScipySplinePlan:
    def __init__(self, spline):
        self.spline = spline

    def q(self, t):
        return self.spline(_to_array(t)).as_quat(scalar_first=True)

    def kinematics(self, t):
        # RotationSpline's rates are in the body frame: omega = R omega_body, and since
        # d/dt (R w_b) = R (w_b x w_b) + R w_b', alpha = R alpha_body as well.
        t = _to_array(t)
        rotation = self.spline(t)
        omega = rotation.apply(self.spline(t, 1))
        alpha = rotation.apply(self.spline(t, 2))
        return rotation.as_quat(scalar_first=True), omega, alpha


def _scipy_spline(times, quats):
    from scipy.spatial.transform import Rotation, RotationSpline
    return _ScipySplinePlan(RotationSpline(times, Rotation.from_quat(quats, scalar_first=True)))


class _ScipySlerpPlan:
    def __init__(self, slerp):
        self.slerp = slerp

    def q(self, t):
        return self.slerp(_to_array(t)).as_quat(scalar_first=True)


def _scipy_slerp(times, quats):
    from scipy.spatial.transform import Rotation, Slerp
    return _ScipySlerpPlan(Slerp(times, Rotation.from_quat(quats, scalar_first=True)))


# --- drake --------------------------------------------------------------------------------------

class _DrakePlan:
    def __init__(self, trajectory):
        self.trajectory = trajectory
        self._rate = trajectory.MakeDerivative(1)
        self._acceleration = trajectory.MakeDerivative(2)

    def q(self, t):
        return np.asarray(self.trajectory.vector_values(_to_array(t))).T   # rows w, x, y, z

    def kinematics(self, t):
        t = _to_array(t)
        return (self.q(t), np.asarray(self._rate.vector_values(t)).T,
                np.asarray(self._acceleration.vector_values(t)).T)


def _drake_slerp(times, quats):
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.trajectories import PiecewiseQuaternionSlerp
    quats = np.asarray(quats, dtype=float)
    return _DrakePlan(PiecewiseQuaternionSlerp(list(map(float, times)),
                                               [Quaternion(row) for row in quats]))


# --- interpolatepy ------------------------------------------------------------------------------

def _wxyz(quaternion):
    return (quaternion.w, quaternion.x, quaternion.y, quaternion.z)


class _InterpolatePyPlan:
    """Per-sample peers: one call per time, as their API offers."""

    def __init__(self, interpolator, kind):
        self.interpolator, self.kind = interpolator, kind

    def q(self, t):
        evaluate = self.interpolator.evaluate
        return np.array([_wxyz(evaluate(x)) for x in _to_array(t).tolist()]).reshape(-1, 4)

    def kinematics(self, t):
        t = _to_array(t)
        q = self.q(t)
        if self.kind == 'squad':
            velocity = self.interpolator.evaluate_velocity
            acceleration = self.interpolator.evaluate_acceleration
            omega = np.array([velocity(x) for x in t.tolist()]).reshape(-1, 3)
            alpha = np.array([acceleration(x) for x in t.tolist()]).reshape(-1, 3)
        else:
            physical = self.interpolator.get_physical_kinematics
            pairs = [physical(x) for x in t.tolist()]
            omega = np.array([p[0] for p in pairs]).reshape(-1, 3)
            alpha = np.array([p[1] for p in pairs]).reshape(-1, 3)
        return q, omega, alpha


def _interpolatepy_squad(times, quats):
    import interpolatepy
    objects = [interpolatepy.Quaternion(*row) for row in np.asarray(quats, dtype=float).tolist()]
    return _InterpolatePyPlan(interpolatepy.SquadC2(list(map(float, times)), objects), 'squad')


def _interpolatepy_lqi(clamped):
    def build(times, quats):
        import interpolatepy
        objects = [interpolatepy.Quaternion(*row)
                   for row in np.asarray(quats, dtype=float).tolist()]
        ends = dict(initial_velocity=np.zeros(3), final_velocity=np.zeros(3)) if clamped else {}
        return _InterpolatePyPlan(interpolatepy.LogQuaternionInterpolation(
            np.asarray(times, dtype=float), objects, **ends), 'lqi')
    return build


# --- numpy-quaternion ---------------------------------------------------------------------------

class _SquadPlan:
    """numpy-quaternion's squad(R_in, t_in, t_out) has no build step: each call does it all."""

    def __init__(self, times, quats):
        import quaternion
        self._squad = quaternion.squad
        self.times = np.asarray(times, dtype=float)
        self.rotors = quaternion.as_quat_array(np.asarray(quats, dtype=float))

    def q(self, t):
        import quaternion
        out = self._squad(self.rotors, self.times, _to_array(t), unflip_input_rotors=True)
        return quaternion.as_float_array(out).reshape(-1, 4)


def _numpy_quaternion_squad(times, quats):
    plan = _SquadPlan(times, quats)
    plan.q(np.asarray(times, dtype=float)[:1])     # the work squad does before any sample
    return plan


# --- registry -----------------------------------------------------------------------------------

#: Distribution name of each package, for versions and for the unavailable report.
DISTRIBUTIONS = {'orientation_planner': None, 'scipy': 'scipy', 'drake': 'drake',
                 'interpolatepy': 'interpolatepy', 'numpy-quaternion': 'numpy-quaternion'}
_IMPORTS = {'orientation_planner': 'orientation_planner', 'scipy':
            'scipy.spatial.transform', 'drake': 'pydrake.trajectories', 'interpolatepy':
            'interpolatepy', 'numpy-quaternion': 'quaternion'}


def _probe(package):
    """Import a package's module; return (ok, version, reason)."""
    import importlib
    distribution = DISTRIBUTIONS[package]
    try:
        version = metadata.version(distribution) if distribution else 'work tree'
    except metadata.PackageNotFoundError:
        return False, None, (f'{distribution} is not installed (pip install -r '
                             'requirements-bench.txt)')
    try:
        importlib.import_module(_IMPORTS[package])
    except Exception as error:    # noqa: BLE001 - any import failure makes the peer unavailable
        return False, version, (f'import {_IMPORTS[package]} failed: '
                                f'{type(error).__name__}: {error}')
    return True, version, ''


def all_methods():
    """Every method, with availability checked once; returns (methods, packages)."""
    methods = [
        Method('ours', 'orientation_planner QuaternionSpline', 'orientation_planner',
               ZERO_OMEGA, 'C2 (omega, alpha continuous)', _ours_spline(),
               own_derivatives=True),
        Method('ours_slerp', 'orientation_planner PiecewiseSlerp', 'orientation_planner',
               PIECEWISE, 'C0 (omega jumps at knots)', _ours_slerp, own_derivatives=True),
        Method('scipy_spline', 'scipy RotationSpline', 'scipy', NATURAL,
               'C2 (omega, alpha continuous)', _scipy_spline, own_derivatives=True),
        Method('scipy_slerp', 'scipy Slerp', 'scipy', PIECEWISE, 'C0 (omega jumps at knots)',
               _scipy_slerp),
        Method('drake_slerp', 'Drake PiecewiseQuaternionSlerp', 'drake', PIECEWISE,
               'C0 (omega jumps at knots)', _drake_slerp, own_derivatives=True),
        Method('ip_squadc2', 'InterpolatePy SquadC2', 'interpolatepy', ZERO_OMEGA_ALPHA,
               'C2 (Wittmann et al. 2023)', _interpolatepy_squad, own_derivatives=True,
               per_sample=True),
        Method('ip_lqi', 'InterpolatePy LogQuaternionInterpolation', 'interpolatepy', NATURAL,
               'C2 in the rotation vector', _interpolatepy_lqi(False), own_derivatives=True,
               per_sample=True),
        Method('ip_lqi_clamped', 'InterpolatePy LogQuaternionInterpolation, zero end velocity',
               'interpolatepy', ZERO_OMEGA, 'C2 in the rotation vector',
               _interpolatepy_lqi(True), own_derivatives=True, per_sample=True),
        Method('nq_squad', 'numpy-quaternion squad', 'numpy-quaternion', FREE,
               'C1 (omega continuous, alpha jumps)', _numpy_quaternion_squad, deferred=True),
    ]
    methods[-1].notes.append('called with unflip_input_rotors=True; no separate build: its '
                             '"build" time is one call for a single sample')
    methods[5].notes.append('own derivatives: evaluate_velocity / evaluate_acceleration '
                            '(fixed frame)')
    for m in methods[6:8]:
        m.notes.append('own derivatives: get_physical_kinematics (fixed frame, Python path)')
    methods[2].notes.append('own derivatives are body-frame rates, rotated to the fixed frame')
    packages = {}
    for package in DISTRIBUTIONS:
        ok, version, reason = _probe(package)
        packages[package] = {'available': ok, 'version': version, 'reason': reason}
    for method in methods:
        status = packages[method.package]
        method.available, method.reason = status['available'], status['reason']
    return methods, packages


def by_key(methods):
    """Return {key: method} for the available methods."""
    return {m.key: m for m in methods if m.available}


# --- full pose (position and orientation with velocities) ---------------------------------------

def ours_pose(times, quats, positions):
    """Build the package's PoseTrajectory (spline position, spline orientation)."""
    from orientation_planner import build_trajectory, validate_request, WaypointRequest
    request = validate_request(WaypointRequest(np.asarray(times, dtype=float),
                                               np.asarray(quats, dtype=float),
                                               np.asarray(positions, dtype=float)))
    trajectory = build_trajectory(request)
    start = float(times[0])

    def sample(t):
        s = trajectory.sample(_to_array(t) - start)
        return s.p, s.v, s.a, s.q, s.omega, s.alpha
    return sample


def scipy_pose(times, quats, positions):
    """Build the scipy equivalent: RotationSpline plus a clamped CubicSpline for the position."""
    from scipy.interpolate import CubicSpline
    orientation = _scipy_spline(times, quats)
    path = CubicSpline(times, positions, bc_type='clamped')
    velocity, acceleration = path.derivative(1), path.derivative(2)

    def sample(t):
        t = _to_array(t)
        q, omega, alpha = orientation.kinematics(t)
        return path(t), velocity(t), acceleration(t), q, omega, alpha
    return sample
