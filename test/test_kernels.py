"""
core/kernels: the compiled loops and their numpy twins give the same plans.

Each test runs a computation twice, with the C extension (``kernels.COMPILED``) and with it
switched off (the numpy twin, what runs where the extension is not built), and compares: the
spline solve, the pose sampling and the optimal timing's stage set-up, stage tops and passes bit
for bit; the norm bounds
(sums of products in another order) to within eps S^2 of a segment's coefficient scale S, far
inside the 256 eps S^2 that the norm guard leaves for rounding.
"""

from contextlib import contextmanager
from dataclasses import astuple, replace
from pathlib import Path
import re
import sys

import numpy as np
from orientation_planner.core import kernels
from orientation_planner.core import quaternion as quat
from orientation_planner.core import retime
from orientation_planner.core.chain import Chain
from orientation_planner.core.orientation import align_signs, PiecewisePointToPoint, PointToPoint
from orientation_planner.core.pose_spline import PoseSpline
from orientation_planner.core.replan import Hold
from orientation_planner.core.trajectory import (Limits, PEAK_MIN_SAMPLES, PEAK_SAMPLE_RATE,
                                                 PEAK_SAMPLES_PER_SEGMENT, StartState)
from orientation_planner.core.waypoints import (build_trajectory, PlanOptions, validate_request,
                                                WaypointRequest)
from orientation_planner.errors import PlanningError
import pytest

RNG = np.random.default_rng(18)
EPS = np.finfo(float).eps
FIELDS = ('t', 'p', 'v', 'a', 'q', 'omega', 'alpha')


@contextmanager
def numpy_twins():
    """Run the block with the extension switched off (the numpy twins)."""
    compiled, kernels.COMPILED = kernels.COMPILED, None
    try:
        yield
    finally:
        kernels.COMPILED = compiled


def both(function, *args):
    """Return (compiled result, numpy result) of ``function(*args)``."""
    compiled = function(*args)
    with numpy_twins():
        return compiled, function(*args)


def _knots(n, uneven):
    """Knot times from 0, n of them; ``uneven``: steps over six decades (pivots in the solve)."""
    steps = RNG.uniform(0.05, 2.0, n - 1)
    if uneven:
        steps *= 10.0 ** RNG.uniform(-3.0, 3.0, n - 1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _request(n=40, **limits):
    positions = np.cumsum(RNG.normal(0.0, 0.3, (n, 3)), axis=0)
    quats = quat.from_rotvec(np.cumsum(RNG.normal(0.0, 0.4, (n, 3)), axis=0))
    options = PlanOptions(limits=Limits(**limits)) if limits else PlanOptions()
    return validate_request(WaypointRequest(np.arange(n) * 0.7, quats, positions, 'world',
                                            options))


def test_the_extension_is_built_by_setup_py():
    """pip, colcon and make build it from setup.py: the installed package has it."""
    assert kernels.COMPILED is not None
    assert kernels.COMPILED.__file__.endswith('.so')
    # Built from this source, not left from an earlier build (setup.py's optional extension
    # keeps an old module when a build fails): it has exactly the functions _kernels.c defines.
    source = (Path(kernels.__file__).parent / '_kernels.c').read_text()
    table = source[source.index('METHODS[] = {'):source.index('{NULL, NULL')]
    defined = set(re.findall(r'\{"(\w+)", \w+, METH_VARARGS', table))
    built = {name for name in dir(kernels.COMPILED)
             if callable(getattr(kernels.COMPILED, name)) and not name.startswith('__')}
    assert defined and built == defined
    assert kernels.COMPILED.VERSION == kernels.VERSION
    assert f'#define KERNELS_VERSION {kernels.VERSION}\n' in source


def test_a_module_from_an_earlier_build_is_not_taken(monkeypatch):
    """A _kernels of another interface version (a failed rebuild left it): numpy plans."""
    import importlib
    import types
    import orientation_planner.core
    stale = types.ModuleType('orientation_planner.core._kernels')
    stale.__file__ = '/old/_kernels.so'          # no VERSION: built before there was one
    monkeypatch.setitem(sys.modules, 'orientation_planner.core._kernels', stale)
    monkeypatch.setattr(orientation_planner.core, '_kernels', stale)
    try:
        with pytest.warns(RuntimeWarning, match='earlier build'):
            importlib.reload(kernels)
        assert kernels.COMPILED is None
        request = _request(8)
        trajectory = build_trajectory(request)        # the numpy twins plan it
        assert trajectory.duration == request.times[-1] - request.times[0]
    finally:
        monkeypatch.undo()
        importlib.reload(kernels)
    assert kernels.COMPILED is not None


@pytest.mark.parametrize('uneven', [False, True])
@pytest.mark.parametrize('n', [2, 3, 4, 5, 17, 200])
def test_the_spline_solve_is_lapacks_bit_for_bit(n, uneven):
    for dimension in (1, 4, 7):
        times = _knots(n, uneven)
        y = np.ascontiguousarray(RNG.normal(0.0, 1.0, (dimension, n)))
        start, end = RNG.normal(0.0, 1.0, dimension), RNG.normal(0.0, 1.0, dimension)
        compiled, twin = both(kernels.spline_columns, times, y, start, end)
        assert compiled.shape == (4, dimension, n - 1)
        assert np.array_equal(compiled, twin)


def test_uneven_steps_take_lapacks_row_interchanges_too():
    """A step 1000 times the one before makes dgtsv swap rows; the kernel swaps alike."""
    times = np.cumsum([0.0, 0.01, 0.01, 10.0, 0.02, 30.0, 0.01, 0.01])
    y = np.ascontiguousarray(RNG.normal(0.0, 1.0, (3, len(times))))
    compiled, twin = both(kernels.spline_columns, times, y, np.ones(3), -np.ones(3))
    assert np.array_equal(compiled, twin)


@pytest.mark.parametrize('uneven', [False, True])
def test_norm_bounds_agree_within_rounding(uneven):
    resolution = 256 * EPS
    for _ in range(20):
        n = int(RNG.integers(2, 80))
        times = _knots(n, uneven)
        y = np.ascontiguousarray(RNG.normal(0.0, 1.0, (7, n)))
        columns = kernels.spline_columns(times, y, np.zeros(7), np.zeros(7))
        (bounds, scale, suspects), (bounds_twin, scale_twin, suspects_twin) = both(
            kernels.norm_bounds, times, columns, 3, 0.1, resolution)
        np.testing.assert_allclose(scale, scale_twin, rtol=1e-14, atol=0)
        assert np.array_equal(suspects, suspects_twin)
        assert np.all(np.abs(bounds ** 2 - bounds_twin ** 2) <= 2 * EPS * scale_twin ** 2)


def test_signs_are_aligned_alike():
    quats = RNG.normal(0.0, 1.0, (300, 4))
    aligned, twin = both(kernels.align_signs, quats)
    assert np.array_equal(aligned, twin)
    assert np.all(np.einsum('ij,ij->i', aligned[1:], aligned[:-1]) >= 0)
    assert np.array_equal(np.abs(aligned), np.abs(quats)) and aligned is not quats


def test_pose_samples_are_the_numpy_ones_bit_for_bit():
    times = _knots(30, False)
    y = np.ascontiguousarray(RNG.normal(0.0, 1.0, (7, 30)))
    columns = kernels.spline_columns(times, y, RNG.normal(0.0, 1.0, 7), np.zeros(7))
    t = np.concatenate([RNG.uniform(-1.0, times[-1] + 1.0, 500), times, [-5.0, times[-1] + 5]])
    compiled, twin = both(kernels.pose_rows, times, columns, t)
    assert compiled.shape == (len(t), kernels.POSE_ROW)
    assert np.array_equal(compiled, twin)
    outside = (t < 0) | (t > times[-1])
    assert np.all(compiled[outside][:, 7:] == 0.0)          # held at rest
    np.testing.assert_allclose(np.linalg.norm(compiled[:, kernels.Q], axis=1), 1.0, atol=1e-15)


def _samples(trajectory, count=2001):
    sample = trajectory.sample(np.linspace(-0.1, trajectory.duration + 0.1, count))
    return [getattr(sample, name) for name in FIELDS]


def test_the_default_plan_is_the_same_with_either():
    request = _request()
    state = StartState(np.array([0.1, 0.2, 0.3]), np.array([0.2, -0.1, 0.4]),
                       quat.normalize(np.array([0.9, 0.1, 0.2, 0.3])), np.array([0.3, 0.1, -0.2]))
    for start in (None, state):
        compiled, twin = both(build_trajectory, request, start)
        for got, expected in zip(_samples(compiled), _samples(twin)):
            assert np.array_equal(got, expected)


@pytest.mark.parametrize('moving', [False, True])
def test_an_optimal_timing_is_the_same_with_either(moving):
    request = _request(max_angular_velocity=0.8, max_angular_acceleration=1.5,
                       max_linear_velocity=0.4, max_linear_acceleration=0.8, retime='optimal')
    state = StartState(request.positions[0], np.array([0.3, 0.0, 0.1]), request.orientations[0],
                       np.array([0.0, 0.6, 0.0])) if moving else None
    compiled, twin = both(build_trajectory, request, state)
    assert compiled.duration == twin.duration and compiled.duration > compiled.nominal_duration
    for name in ('grid', 'rate', 'times', 'change'):
        assert np.array_equal(getattr(compiled._timing, name), getattr(twin._timing, name))
    for got, expected in zip(_samples(compiled), _samples(twin)):
        assert np.array_equal(got, expected)


@pytest.mark.filterwarnings('ignore:invalid value:RuntimeWarning')     # the twin, on NaN
def test_a_pose_spline_on_an_optimal_timing_is_sampled_alike():
    """
    timed_rows and time_at, compiled and twin, bit for bit; timed_rows is the plan's sample.

    Inside and outside the plan, at its grid times, at NaN.
    """
    request = _request(max_angular_velocity=0.8, max_angular_acceleration=1.5,
                       max_linear_velocity=0.4, max_linear_acceleration=0.8, retime='optimal')
    state = StartState(request.positions[0], np.array([0.3, 0.0, 0.1]), request.orientations[0],
                       np.array([0.0, 0.6, 0.0]))
    plan = build_trajectory(request, state)
    timing = plan._timing
    t = np.concatenate([RNG.uniform(-1.0, plan.duration + 1.0, 400), timing.times,
                        [np.nan, -0.0, plan.duration]])
    compiled, twin = both(kernels.timed_rows, *plan._joint.solved, timing, t)
    assert np.array_equal(compiled, twin, equal_nan=True)
    assert np.array_equal(compiled, plan.sample(t).rows(), equal_nan=True)
    assert np.isfinite(compiled[:-3]).all() and np.isnan(compiled[-3]).all()
    s = np.concatenate([RNG.uniform(0.0, plan.nominal_duration, 300), timing.grid, [np.nan]])
    compiled, twin = both(kernels.time_at, timing, s)
    assert np.array_equal(compiled, twin, equal_nan=True)
    np.testing.assert_allclose(timing.evaluate(compiled[:-1])[0], s[:-1], rtol=0, atol=1e-9)


def test_the_last_difference_of_two_splines_is_found_alike():
    """last_difference, compiled and twin: the last segment where a coefficient differs."""
    a = RNG.normal(0.0, 1.0, (4, 7, 30))
    assert both(kernels.last_difference, a, a.copy()) == (-1, -1)
    for k, value in ((0, 1.0), (13, np.nan), (29, -0.5), (29, np.nan)):
        b = a.copy()
        b[3, 2, k] = value
        b[1, 6, :k] += 1.0
        assert both(kernels.last_difference, a, b) == (k, k)
    assert both(kernels.last_difference, -0.0 * a, 0.0 * a) == (-1, -1)
    view = a[:, 3:]                 # not contiguous
    assert both(kernels.last_difference, view, view.copy()) == (-1, -1)


def _stage_samples(intervals, per, wide, broken=False):
    """
    Random (v_s, a_s, omega_s, alpha_s) in stage_set_up's layout and stage lengths (N,).

    Magnitudes over two and a half decades; some samples at rest, some with omega_s parallel to
    alpha_s (a flat cone: a strip), ``broken`` a few NaN and inf. ``wide``: column views of one
    array (strided, as the pose rows are), else contiguous copies.
    """
    n = intervals * per
    m = n + 1 + intervals - 1 + len(retime.INSIDE) * n
    table = RNG.normal(0.0, 1.0, (m, 13)) * 10.0 ** RNG.uniform(-1.5, 1.0, (m, 1))
    table[:, 1:4] *= 0.1                # v_s, omega_s: the caps of R2 near r or below
    table[:, 7:10] *= 0.1
    rows = RNG.permutation(m)[:m // 10]
    table[rows[:m // 30]] = 0.0
    table[rows[m // 30:], 10:13] = 2.5 * table[rows[m // 30:], 7:10]     # alpha_s || omega_s
    if broken:
        table[rows[:3], 2], table[rows[3:6], 8] = np.nan, np.inf
    samples = tuple(table[:, 1 + 3 * k:4 + 3 * k] for k in range(4))
    if not wide:
        samples = tuple(np.ascontiguousarray(v) for v in samples)
    return samples, RNG.uniform(0.05, 1.0, n) * 10.0 ** RNG.uniform(-1.0, 1.0, n)


def _same_stages(compiled, twin):
    for name in ('xcap', 'ycap', 'ellipses', 'binding'):
        assert np.array_equal(getattr(compiled, name), getattr(twin, name), equal_nan=True), name


@pytest.mark.parametrize('limits', [(0.8, 0.4, 1.0, 1.5, 0.8), (0.8, 0.0, 1.0, 0.0, 0.8),
                                    (0.0, 0.3, 0.5, 2.0, 0.0), (0.0, 0.0, 1.0, 0.0, 0.0)])
@pytest.mark.parametrize('broken', [False, True])
@pytest.mark.filterwarnings('ignore:invalid value:RuntimeWarning')     # the twin, on NaN
def test_the_stage_set_up_and_tops_are_the_numpy_ones_bit_for_bit(limits, broken):
    """Caps, ellipses, binding flags and tops of (W, V, r, A, L), 0: no limit."""
    binding = []
    for intervals, per, wide in ((1, 64, False), (5, 8, True), (40, 8, True), (3, 22, False)):
        samples, step = _stage_samples(intervals, per, wide, broken)
        compiled, twin = both(kernels.stage_set_up, samples, step, per, retime.INSIDE, limits)
        count = 3 * ((limits[3] > 0) + (limits[4] > 0))
        assert compiled.ellipses.shape == (count, 4, len(step))
        assert compiled.binding.shape == (count, len(step))
        _same_stages(compiled, twin)
        binding.append(compiled.binding.ravel())
        (top_x, top_y), (twin_x, twin_y) = both(kernels.stage_tops, compiled)
        assert np.array_equal(top_x, twin_x, equal_nan=True)
        assert np.array_equal(top_y, twin_y, equal_nan=True)
        beta, twin_beta = both(kernels.backward, top_x, top_y, compiled, 0.0)
        assert np.array_equal(beta, twin_beta, equal_nan=True)
        grid = np.concatenate([[0.0], np.cumsum(step)])
        for start in (0.0, 0.5 * np.nanmax(beta)):
            ran, twin_ran = both(kernels.forward, start, beta, compiled, grid)
            for name in ('rate', 'times', 'change'):
                assert np.array_equal(getattr(ran, name), getattr(twin_ran, name),
                                      equal_nan=True), name
            assert ran.stop == twin_ran.stop
    binding = np.concatenate(binding)
    assert 0 < np.sum(binding) < len(binding) or not len(binding)     # both kinds of stage


def test_a_profile_without_speed_is_told_where_it_stops():
    """A profile that comes to rest inside is told by its first stage at rest (profile.stop)."""
    grid = np.linspace(0.0, 1.0, 6)
    rate = np.array([1.0, 0.5, 0.0, 0.0, 0.5, 1.0])
    timed = kernels.profile(grid, rate)
    assert timed.stop == 2
    assert kernels.profile(grid, np.ones(6)).stop == -1
    np.testing.assert_allclose(kernels.profile(grid, np.ones(6)).times, grid, rtol=0,
                               atol=1e-15)


def _same_staged(got, expected):
    _same_stages(got.stages, expected.stages)
    for name in ('top_x', 'top_y', 'beta'):
        assert np.array_equal(getattr(got, name), getattr(expected, name), equal_nan=True), name


@pytest.mark.parametrize('limits', [(0.8, 0.4, 1.0, 1.5, 0.8), (0.8, 0.0, 1.0, 0.0, 0.8),
                                    (0.0, 0.3, 0.5, 2.0, 0.0), (0.0, 0.0, 1.0, 0.0, 0.0)])
@pytest.mark.parametrize('uneven', [False, True])
def test_a_pose_splines_stages_in_one_call_are_those_of_its_samples(limits, uneven):
    """
    spline_stages, compiled and twin, is staged() on the path's pose_rows, bit for bit.

    Also when it keeps the stages of a path that is this one from some stage on: as if set up
    anew.
    """
    times = _knots(25, uneven)
    y = RNG.normal(0.0, 0.3, (7, 25))              # slow enough for the ellipses to bind
    y[3] += 3.0                                     # z away from 0
    columns = kernels.spline_columns(times, np.ascontiguousarray(y), RNG.normal(0.0, 0.3, 7),
                                     np.zeros(7))
    grid, marks = retime.path_grid(times)
    per = int(marks[1])

    def derivatives(of):
        return lambda s: kernels._path_derivatives(kernels.pose_rows(times, of, s))

    reference = kernels.staged(derivatives(columns), grid, per, retime.INSIDE, limits)
    assert 0 < np.sum(reference.stages.binding) or not len(reference.stages.binding)
    for got in both(kernels.spline_stages, times, columns, grid, per, retime.INSIDE, limits):
        _same_staged(got, reference)
    changed = columns.copy()
    changed[:, :, :3] += 0.01 * RNG.normal(0.0, 1.0, (4, 7, 3))     # the same from knot 3 on
    previous = kernels.spline_stages(times, columns, grid, per, retime.INSIDE, limits)
    fresh = kernels.spline_stages(times, changed, grid, per, retime.INSIDE, limits)
    part = grid[:5 * per + 1]       # stages from 5 per - 2 kept: their samples are the same
    for got in both(kernels.spline_stages, times, changed, part, per, retime.INSIDE, limits,
                    previous):
        _same_staged(got, fresh)
    if limits != (0.0, 0.0, 1.0, 0.0, 0.0):        # the change reaches the stages
        assert not np.array_equal(fresh.beta, previous.beta)


def test_the_spline_stages_refuse_what_they_cannot_take():
    times = _knots(6, False)
    columns = kernels.spline_columns(times, np.ascontiguousarray(RNG.normal(0.0, 1.0, (7, 6))),
                                     np.zeros(7), np.zeros(7))
    grid, marks = retime.path_grid(times)
    per, limits = int(marks[1]), (0.8, 0.4, 1.0, 1.5, 0.8)
    previous = kernels.spline_stages(times, columns, grid, per, retime.INSIDE, limits)
    with pytest.raises(ValueError, match='sizes'):      # all stages set up: nothing to keep
        kernels.spline_stages(times, columns, grid, per, retime.INSIDE, limits, previous)
    with pytest.raises(ValueError, match='sizes'):      # not whole breakpoint intervals
        kernels.spline_stages(times, columns, grid[:per + 2], per, retime.INSIDE, limits,
                              previous)
    with pytest.raises(ValueError, match='sizes'):
        kernels.spline_stages(times[:-1], columns, grid, per, retime.INSIDE, limits)
    arguments = (times, columns, grid[:2 * per + 1], per, np.array(retime.INSIDE), 3, limits,
                 kernels.TINY, kernels.CORNER_SLACK)
    outputs = (previous.stages.xcap, previous.stages.ycap, previous.stages.ellipses,
               previous.stages.binding, previous.top_x, previous.top_y, previous.beta)
    with pytest.raises(TypeError, match='previous'):
        kernels.COMPILED.spline_stages(*arguments, outputs[:5], *outputs)
    with pytest.raises(ValueError, match='sizes'):
        kernels.COMPILED.spline_stages(*arguments, (outputs[0][:-1],) + outputs[1:6],
                                       *outputs)


def _path_stages(limits, intervals=12):
    """stage_set_up of a random plan's path on the optimal timing's grid, and the grid."""
    plan = build_trajectory(_request(intervals + 1))
    grid, marks = retime.path_grid(np.arange(intervals + 1) * 0.7)
    step, per = np.diff(grid), int(marks[1])
    samples = plan._derivatives(kernels.sample_times(grid, step, per, retime.INSIDE))
    return kernels.stage_set_up(samples, step, per, retime.INSIDE, limits), grid


def test_a_stage_top_is_the_largest_x_of_the_box_and_all_ellipses():
    """Against a dense grid of each stage's box: no feasible point lies further right."""
    stages, _ = _path_stages((0.8, 0.4, 1.0, 1.5, 0.8))
    top_x, top_y = kernels.stage_tops(stages)
    (xx, xy, yy, _), cuts = stages.ellipses.transpose(1, 0, 2), stages.binding != 0
    assert np.any(cuts) and not np.all(cuts)
    u = np.linspace(0.0, 1.0, 301)
    for i in range(len(top_x)):
        x, y = np.meshgrid(u * stages.xcap[i], u * stages.ycap[i])
        inside = np.all(xx[:, i, None, None] * x * x + 2.0 * xy[:, i, None, None] * x * y
                        + yy[:, i, None, None] * y * y <= 1.0, axis=0)
        assert inside[0, 0]
        assert top_x[i] >= x[inside].max() * (1.0 - 1e-12)
        x, y = top_x[i], top_y[i]
        form = xx[:, i] * x * x + 2.0 * xy[:, i] * x * y + yy[:, i] * y * y
        assert np.all(form <= 1.0 + 1e-6)
        assert 0.0 <= top_x[i] <= stages.xcap[i] and 0.0 <= top_y[i] <= stages.ycap[i]
        if not np.any(cuts[:, i]):
            assert (top_x[i], top_y[i]) == (stages.xcap[i], 0.0)


def test_the_stage_set_up_refuses_samples_it_cannot_take():
    samples, step = _stage_samples(2, 8, wide=True)
    arguments = (step, np.array(retime.INSIDE), 8, 3, np.ones(5), kernels.TINY, np.empty(16),
                 np.empty(16), np.empty((6, 4, 16)), np.empty((6, 16)))
    with pytest.raises(ValueError, match='sizes'):
        kernels.COMPILED.stage_set_up(*(v[:-1] for v in samples), *arguments)
    with pytest.raises(ValueError, match='sizes'):
        kernels.COMPILED.stage_set_up(*samples, step, np.array(retime.INSIDE), 8, 2,
                                      *arguments[4:])
    with pytest.raises(TypeError, match='float64'):
        kernels.COMPILED.stage_set_up(samples[0].astype(np.float32), *samples[1:], *arguments)
    with pytest.raises(TypeError, match='shape'):
        kernels.COMPILED.stage_set_up(np.zeros((len(samples[0]), 4)), *samples[1:], *arguments)


def test_a_checked_request_is_planned_without_checking_again():
    """validate_request marks its result; the default plan then skips the waypoint checks."""
    request = _request()
    assert request.checked
    velocity, omega = np.array([0.2, -0.1, 0.4]), np.array([0.3, 0.1, -0.2])
    fast = PoseSpline.checked(request.times, request.positions, request.orientations, velocity,
                              omega)
    full = PoseSpline(request.times, request.positions, request.orientations, velocity, omega)
    t = np.linspace(-0.5, request.times[-1] + 0.5, 1001)
    for got, expected in zip(fast.rows(t).T, full.rows(t).T):
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    with pytest.raises(PlanningError, match='start state'):
        PoseSpline.checked(request.times, request.positions, request.orientations,
                           np.array([np.nan, 0.0, 0.0]))
    # An unchecked request is checked as before: a quaternion of norm 2 is refused.
    raw = replace(request, orientations=2.0 * request.orientations, checked=False)
    with pytest.raises(PlanningError, match='unit quaternion'):
        build_trajectory(raw)


@pytest.mark.parametrize('shortest', [True, False])
@pytest.mark.parametrize('uneven', [False, True])
def test_the_pose_spline_in_one_call_is_the_three_steps_in_turn(shortest, uneven):
    """kernels.pose_spline: align, solve and bound as the separate kernels do, either way."""
    n = 60
    times = _knots(n, uneven)
    points = RNG.normal(0.0, 1.0, (n, 3))
    quats = quat.from_rotvec(np.cumsum(RNG.normal(0.0, 0.4, (n, 3)), axis=0))
    quats *= np.where(RNG.random(n) < 0.5, -1.0, 1.0)[:, None]     # signs to align
    quats[-1] = -quats[-1] if quats[-1] @ quats[-2] > 0 else quats[-1]  # turns its sign
    start, end = RNG.normal(0.0, 0.5, 7), RNG.normal(0.0, 0.5, 7)
    compiled, twin = both(kernels.pose_spline, times, points, quats, shortest, start, end,
                          0.1, 256 * EPS)
    assert np.array_equal(compiled.aligned, twin.aligned)
    assert np.array_equal(compiled.columns, twin.columns)
    assert np.array_equal(compiled.suspects, twin.suspects)
    np.testing.assert_allclose(compiled.bounds ** 2, twin.bounds ** 2, rtol=0,
                               atol=4 * EPS * compiled.scale.max() ** 2)
    # The same as the kernels in turn, the end's xi_dot negated with its flipped quaternion.
    aligned = align_signs(quats) if shortest else quats
    assert np.array_equal(compiled.aligned, aligned)
    if not np.array_equal(aligned[-1], quats[-1]):
        end = np.concatenate([end[:3], -end[3:]])
    columns = kernels.spline_columns(times, np.ascontiguousarray(np.hstack([points, aligned]).T),
                                     start, end)
    assert np.array_equal(compiled.columns, columns)
    bounds, scale, suspects = kernels.norm_bounds(times, columns, 3, 0.1, 256 * EPS)
    assert np.array_equal(compiled.bounds, bounds) and np.array_equal(compiled.scale, scale)
    assert compiled.lowest == bounds.min() and twin.lowest == twin.bounds.min()


@pytest.mark.parametrize('knots', [False, True])
def test_a_block_of_ticks_is_the_rows_and_figures_of_its_times(knots):
    """pose_block: pose_rows at the knots and at int64 tick ns / 1e9, then row_figures."""
    n = 30
    times = _knots(n, uneven=False)
    points = RNG.normal(0.0, 1.0, (n, 3))
    quats = quat.from_rotvec(np.cumsum(RNG.normal(0.0, 0.4, (n, 3)), axis=0))
    solved = kernels.pose_spline(times, points, quats, True, np.zeros(7), np.zeros(7), 0.1,
                                 256 * EPS)
    # From before the start to past the end (held at rest there), on a 7 ms grid.
    first_ns, period_ns, count = -3_000_001, 7_000_000, int(times[-1] / 0.007) + 5
    (rows, figures), (rows_twin, figures_twin) = both(kernels.pose_block, times, solved.columns,
                                                      knots, first_ns, period_ns, count)
    stamps = np.arange(first_ns, first_ns + count * period_ns, period_ns, dtype=np.int64)
    at = np.concatenate([times if knots else [], stamps / 1e9])
    expected = kernels.pose_rows(times, solved.columns, at)
    assert rows.shape == (len(at), kernels.POSE_ROW)
    assert np.array_equal(rows, expected) and np.array_equal(rows_twin, expected)
    assert figures == figures_twin == kernels.row_figures(expected, n if knots else 0)
    assert figures.finite and figures.peak_omega > 0.0


def test_a_plans_tick_rows_are_its_rows_at_its_knots_and_ticks():
    """tick_rows of a default plan (pose_block), a time-scaled one, an optimal one and a Hold."""
    requests = [_request(12, **limits) for limits in (
        {}, {'max_angular_velocity': 0.2}, {'max_angular_velocity': 0.2, 'retime': 'optimal'})]
    first = requests[0]
    moving = StartState(first.positions[0], np.array([0.2, 0.0, 0.1]), first.orientations[0],
                        np.array([0.0, 0.3, 0.0]))
    plans = [build_trajectory(request, moving) for request in requests]
    assert plans[0]._on_own_clock and plans[1].time_scale > 1.0 and plans[2]._timing is not None
    hold = Hold(first.positions[1], first.orientations[1])
    for plan in plans + [hold]:
        for knots in (False, True) if plan is not hold else (False,):
            first_ns, period_ns, count = -2_000_001, 3_000_000, int(plan.duration / 0.003) + 4
            rows, figures = plan.tick_rows(knots, first_ns, period_ns, count)
            at = np.arange(first_ns, first_ns + count * period_ns, period_ns) / 1e9
            if knots:
                at = np.concatenate([plan.knot_times, at])
            expected = plan.rows(at)
            assert np.array_equal(rows, expected)
            assert figures == kernels.row_figures(expected, len(plan.knot_times) if knots else 0)


def test_row_figures_are_the_numpy_ones():
    """Finite knots and the peak omega of a sampled block, compiled and numpy, NaN and inf too."""
    rows = RNG.normal(0.0, 2.0, (40, kernels.POSE_ROW))
    for first in (0, 1, 17, 39):
        compiled, twin = both(kernels.row_figures, rows, first)
        assert compiled == twin and compiled.finite
        omega = rows[first:, kernels.OMEGA]
        assert compiled.peak_omega == np.linalg.norm(omega, axis=1).max()
    bad = rows.copy()
    bad[3, 5], bad[30, 11] = np.inf, np.nan
    for first, finite in ((3, True), (4, False)):
        compiled, twin = both(kernels.row_figures, bad, first)
        assert compiled.finite is twin.finite is finite
        assert np.isnan(compiled.peak_omega) and np.isnan(twin.peak_omega)
    compiled, twin = both(kernels.row_figures, rows, len(rows))    # no rows after first
    assert np.isnan(compiled.peak_omega) and np.isnan(twin.peak_omega)


def test_row_peaks_are_the_numpy_norms_and_the_first_largest():
    """row_peaks: the largest |omega|, |alpha|, |v|, |a| and the first row of |omega|'s."""
    rows = RNG.normal(0.0, 2.0, (500, kernels.POSE_ROW))
    rows[123, kernels.OMEGA] *= 10.0
    # A tie (x^2 + y^2 is the same sum swapped): the first row is kept.
    rows[400, kernels.OMEGA] = rows[123, kernels.OMEGA][[1, 0, 2]]
    compiled, twin = both(kernels.row_peaks, rows)
    assert compiled == twin
    norms = [np.linalg.norm(rows[:, part], axis=1)
             for part in (kernels.OMEGA, kernels.ALPHA, kernels.V, kernels.A)]
    assert norms[0][123] == norms[0][400]
    assert list(compiled[:4]) == [n.max() for n in norms] and compiled.at == 123
    assert compiled.at == np.argmax(norms[0])
    rows[7, 11], rows[9, 10], rows[3, 8] = np.nan, np.nan, np.nan
    compiled, twin = both(kernels.row_peaks, rows)
    for peaks in (compiled, twin):
        assert np.isnan(peaks.angular_velocity) and np.isnan(peaks.linear_velocity)
        assert peaks.at == 7 and peaks.angular_acceleration == norms[1].max()
    with pytest.raises(ValueError, match='sizes do not match'):
        kernels.row_peaks(rows[:0])


def test_a_trajectorys_peaks_are_those_of_its_samples():
    """PoseTrajectory.peaks from one pass over its rows: the norms of ``sample``'s arrays."""
    request = _request(12)
    for trajectory in (build_trajectory(request), build_trajectory(
            replace(request, options=replace(request.options, orientation_method='slerp')))):
        count = min(max(PEAK_MIN_SAMPLES, PEAK_SAMPLES_PER_SEGMENT * 11 + 1),
                    max(PEAK_MIN_SAMPLES, int(trajectory.duration * PEAK_SAMPLE_RATE) + 1))
        s = trajectory.sample(np.linspace(0.0, trajectory.duration, count))
        speed = np.linalg.norm(s.omega, axis=1)
        expected = (speed.max(), np.linalg.norm(s.alpha, axis=1).max(),
                    np.linalg.norm(s.v, axis=1).max(), np.linalg.norm(s.a, axis=1).max(),
                    s.t[np.argmax(speed)])
        assert astuple(trajectory.peaks) == expected


def test_a_flipped_last_waypoint_keeps_its_end_omega():
    """PoseSpline.checked plans the end omega of a last waypoint whose sign it aligns."""
    request = _request(12)
    quats = request.orientations.copy()
    quats[-1] = -quats[-1] if quats[-1] @ quats[-2] > 0 else quats[-1]
    omega = np.array([0.4, -0.3, 0.2])
    fast = PoseSpline.checked(request.times, request.positions, quats, end_omega=omega)
    full = PoseSpline(request.times, request.positions, quats, end_omega=omega)
    at_end = request.times[-1] - 1e-9
    np.testing.assert_allclose(fast.rows([at_end])[0, kernels.OMEGA], omega, atol=1e-6)
    t = np.linspace(0.0, request.times[-1], 301)
    np.testing.assert_allclose(fast.rows(t), full.rows(t), rtol=0, atol=1e-12)


def test_the_kernels_refuse_arrays_they_cannot_take():
    times = np.arange(5.0)
    with pytest.raises(ValueError, match='sizes'):
        kernels.COMPILED.spline(times, np.zeros((2, 4)), np.zeros(2), np.zeros(2),
                                np.empty((4, 2, 4)))
    with pytest.raises(TypeError, match='float64'):
        kernels.COMPILED.pose(times, np.zeros((4, 7, 4), dtype=np.float32), times,
                              np.empty((5, 19)))
    with pytest.raises(ValueError, match='contiguous'):
        kernels.COMPILED.pose(times, np.zeros((4, 7, 8))[:, :, ::2], times, np.empty((5, 19)))


def test_the_one_pass_check_agrees_with_numpy():
    """Verdict, norms (np.linalg.norm's) and unit quaternions, bit for bit, good or broken."""
    bounds = (1e9, 0.5e-9, 1e-6, 1e9)
    for trial in range(200):
        n = int(RNG.integers(1, 40))
        times = np.cumsum(RNG.uniform(0.1, 1.0, n))
        quats = RNG.normal(0.0, 1.0, (n, 4))
        quats /= np.linalg.norm(quats, axis=1, keepdims=True)
        positions = None if trial % 5 == 0 else RNG.normal(0.0, 1.0, (n, 3))
        k = int(RNG.integers(n))
        broken = trial % 7
        if broken == 1:
            times[k] = np.nan
        elif broken == 2 and n > 1:
            times[k] = times[k - 1]
        elif broken == 3:
            quats[k] *= 1.0 + 1e-5
        elif broken == 4 and positions is not None:
            positions[k, 2] = np.inf
        elif broken == 5:
            quats[k, 1] = np.nan
        elif broken == 6:
            quats[k] = 0.0
        check, twin = both(kernels.check_waypoints, times, quats, positions, bounds)
        assert check.ok == twin.ok
        unchanged = broken == 0 or (broken == 2 and n == 1) or (broken == 4 and positions is None)
        assert check.ok == unchanged
        assert np.array_equal(check.norms, twin.norms, equal_nan=True)
        assert np.array_equal(check.unit, twin.unit, equal_nan=True)
        with np.errstate(divide='ignore', invalid='ignore'):
            assert np.array_equal(check.unit, quats / check.norms[:, None], equal_nan=True)


def test_poses_split_alike_into_positions_and_wxyz():
    """Rows of x y z qx qy qz qw as the readers get them, big-endian too (numpy only)."""
    rows = RNG.normal(0.0, 1.0, (9, 7))
    for given in (rows, rows.ravel(), rows.astype('>f8'), rows[:0]):
        (positions, quats), (positions_twin, quats_twin) = both(kernels.split_poses, given)
        for got in (positions, positions_twin):
            assert got.dtype == float and np.array_equal(got, rows[:len(got), :3])
        for got in (quats, quats_twin):
            assert got.dtype == float and np.array_equal(got, rows[:len(got)][:, [6, 3, 4, 5]])
        assert len(positions) == len(quats) == len(given.reshape(-1, 7))


def test_repeated_waypoints_are_found_alike():
    positions, quats = RNG.normal(0.0, 1.0, (12, 3)), RNG.normal(0.0, 1.0, (12, 4))
    times = np.arange(12.0)
    assert both(kernels.first_duplicate, positions, quats) == (None, None)
    positions[7], quats[7] = positions[6], quats[6]
    assert both(kernels.first_duplicate, positions, quats) == (7, 7)
    assert both(kernels.first_duplicate, positions, quats, times) == (None, None)
    times[7] = times[6]
    assert both(kernels.first_duplicate, positions, quats, times) == (7, 7)
    positions[6, 0] = positions[7, 0] = np.nan          # NaN equals nothing
    assert both(kernels.first_duplicate, positions, quats, times) == (None, None)


@pytest.mark.parametrize('law', ['cubic', 'quintic', 'septic', 'harmonic', 'cycloidal'])
def test_point_to_point_through_waypoints_is_the_chain_of_its_segments(law):
    """One pass over all intervals gives what one PointToPoint per interval gives."""
    times = _knots(25, False)
    quats = align_signs(quat.from_rotvec(np.cumsum(RNG.normal(0.0, 0.5, (25, 3)), axis=0)))
    chain = Chain([PointToPoint(quats[k], quats[k + 1], times[k + 1] - times[k], law,
                                shortest_path=False) for k in range(24)])
    joint = PiecewisePointToPoint(times, quats, law)
    assert joint.duration == chain.duration
    t = np.concatenate([RNG.uniform(-1.0, times[-1] + 1.0, 2000), times])
    for got, expected in zip(joint.evaluate(t), chain.evaluate(t)):
        assert np.array_equal(got, expected)


def test_antipodal_waypoints_point_to_point_are_refused_by_name():
    quats = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0]])
    with pytest.raises(PlanningError, match=r'^waypoint 2: point-to-point: .* falls to 0 '):
        PiecewisePointToPoint([0.0, 1.0, 2.0], np.array([quats[0], quats[0], quats[2]]))
