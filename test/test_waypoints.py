"""Waypoint files and requests: parsing, validation messages, building trajectories."""

import copy
import math

import numpy as np
from orientation_planner.errors import PlanningError
from orientation_planner.core.trajectory import StartState
from orientation_planner.core.waypoints import (build_trajectory, load_waypoint_file,
                                                parse_waypoints, require_finite_at_knots,
                                                validate_request, WaypointRequest)
import pytest
from scipy.spatial.transform import Rotation
import yaml

IDENTITY = {'wxyz': [1.0, 0.0, 0.0, 0.0]}
ROTVECS = [[0.0, 0.0, 0.0], [0.4, -0.2, 0.3], [0.9, 0.5, -0.6], [0.2, 1.3, 0.4]]
POSITIONS = [[0.5, 0.0, 0.0], [0.3, 0.4, 0.1], [-0.2, 0.5, 0.2], [-0.5, 0.1, 0.3]]
TIMES = [0.0, 0.8, 1.5, 2.4]


def wxyz(rotation):
    """Wxyz quaternion(s) of a scipy rotation."""
    return rotation.as_quat()[..., [3, 0, 1, 2]]


def same_rotation(p, q, tol=1e-9):
    """Return whether p = +-q within tol."""
    p, q = np.asarray(p), np.asarray(q)
    return min(np.abs(p - q).max(), np.abs(p + q).max()) <= tol


def document(**top):
    """Build a valid four-waypoint document with positions; keyword arguments replace keys."""
    waypoints = [{'t': t, 'position': list(p),
                  'orientation': {'wxyz': wxyz(Rotation.from_rotvec(r)).tolist()}}
                 for t, p, r in zip(TIMES, POSITIONS, ROTVECS)]
    doc = {'frame_id': 'world', 'orientation': {'method': 'spline'},
           'position': {'path': 'spline'}, 'waypoints': waypoints}
    doc.update(top)
    return doc


def with_waypoint(k, **fields):
    """Build the valid document with fields of waypoint k replaced."""
    doc = document()
    doc['waypoints'][k].update(fields)
    return doc


def rejected(doc, *fragments, **kwargs):
    """Parse doc, expect a PlanningError, check that its message holds every fragment."""
    with pytest.raises(PlanningError) as info:
        parse_waypoints(doc, **kwargs)
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, message
    return message


# --- orientation forms ----------------------------------------------------------------------

def test_valid_document():
    request = parse_waypoints(document())
    assert isinstance(request, WaypointRequest)
    np.testing.assert_allclose(request.times, TIMES)
    np.testing.assert_allclose(request.positions, POSITIONS)
    np.testing.assert_allclose(request.orientations, wxyz(Rotation.from_rotvec(ROTVECS)),
                               atol=1e-12)
    assert request.frame_id == 'world' and request.warnings == ()
    assert request.options.orientation_method == 'spline'


ROTATION = Rotation.from_euler('ZXZ', [0.7, 1.1, -0.4])


@pytest.mark.parametrize('form, value', [
    ('wxyz', wxyz(ROTATION).tolist()),
    ('xyzw', ROTATION.as_quat().tolist()),
    ('matrix', ROTATION.as_matrix().tolist()),
    ('rpy', ROTATION.as_euler('xyz').tolist()),
    ('euler_zxz', [0.7, 1.1, -0.4])])
def test_every_orientation_form(form, value):
    request = parse_waypoints(with_waypoint(1, orientation={form: value}))
    assert same_rotation(request.orientations[1], wxyz(ROTATION), 1e-12)


def test_matrix_form_accepts_four_digit_matrices():
    rounded = np.round(ROTATION.as_matrix(), 4)
    request = parse_waypoints(with_waypoint(2, orientation={'matrix': rounded.tolist()}))
    assert same_rotation(request.orientations[2], wxyz(ROTATION), 1e-4)


@pytest.mark.parametrize('matrix, fragment', [
    (np.diag([1.0, 1.0, -1.0]), 'det'), (2 * np.eye(3), 'not a rotation matrix'),
    (np.eye(3) + 0.01, 'not a rotation matrix')])
def test_matrix_form_rejects_non_rotations(matrix, fragment):
    rejected(with_waypoint(1, orientation={'matrix': matrix.tolist()}), 'waypoint 1',
             'orientation.matrix', fragment)


# --- rejections and their messages ----------------------------------------------------------

def test_unknown_top_level_key():
    rejected(document(planner='fast'), 'unknown key', "'planner'")


def test_limits_take_their_magnitudes_and_retime_only():
    """Limits.active is worked out, not a key of the file (it was a TypeError once)."""
    message = rejected(document(limits={'active': True}), 'unknown key', "'active'")
    assert 'max_angular_velocity' in message and 'retime' in message


def test_long_values_are_echoed_cut_short():
    message = rejected(document(**{'k' * 10_000: 1}), 'unknown key', "'kkk",
                       '... (10002 characters)')
    assert len(message) < 200, message
    message = rejected(document(frame_id=[1] * 5000), 'frame_id: must be a non-empty string',
                       '[1, 1', '... (15000 characters)')
    assert len(message) < 200, message


def test_unknown_waypoint_key():
    rejected(with_waypoint(2, speed=1.0), 'waypoint 2', "'speed'")


def test_unknown_orientation_key():
    rejected(with_waypoint(3, orientation={'quat': [1, 0, 0, 0]}), 'waypoint 3', "'quat'")


def test_two_orientation_forms():
    rejected(with_waypoint(1, orientation={'wxyz': [1, 0, 0, 0], 'rpy': [0, 0, 0]}),
             'waypoint 1', 'exactly one')


@pytest.mark.parametrize('section, key', [('orientation', 'speed'), ('position', 'radius'),
                                          ('limits', 'max_speed')])
def test_unknown_option_keys(section, key):
    doc = document()
    doc[section] = {key: 1.0}
    rejected(doc, section, repr(key))


@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf])
def test_non_finite_time(value):
    rejected(with_waypoint(2, t=value), 'waypoint 2', 't', 'finite')


@pytest.mark.parametrize('value', [math.nan, math.inf])
def test_non_finite_position(value):
    message = rejected(with_waypoint(1, position=[0.0, value, 0.0]), 'waypoint 1', 'position',
                       'finite')
    assert str(value) in message


@pytest.mark.parametrize('form', ['wxyz', 'xyzw'])
def test_non_finite_quaternion(form):
    message = rejected(with_waypoint(3, orientation={form: [0.5, math.nan, 0.5, 0.5]}),
                       'waypoint 3', form, 'finite')
    assert 'nan' in message


def test_non_finite_angles():
    rejected(with_waypoint(1, orientation={'rpy': [0.0, math.inf, 0.0]}), 'waypoint 1', 'rpy',
             'finite')


@pytest.mark.parametrize('form', ['wxyz', 'xyzw'])
def test_zero_quaternion(form):
    rejected(with_waypoint(2, orientation={form: [0.0, 0.0, 0.0, 0.0]}), 'waypoint 2',
             'orientation', 'zero')


# The tolerance is 0.05 (README): rejected and accepted scales are clearly either side of it.
@pytest.mark.parametrize('scale', [0.5, 0.9, 0.93, 1.07, 1.1, 2.0])
def test_norm_far_from_one(scale):
    q = (scale * wxyz(ROTATION)).tolist()
    rejected(with_waypoint(1, orientation={'wxyz': q}), 'waypoint 1', 'norm',
             f'{scale:.6g}')


@pytest.mark.parametrize('scale', [1.0002, 0.9997, 1.008, 0.98, 1.02, 0.97, 1.03])
def test_norm_near_one_normalised_with_warning(scale):
    q = (scale * wxyz(ROTATION)).tolist()
    request = parse_waypoints(with_waypoint(1, orientation={'wxyz': q}))
    np.testing.assert_allclose(np.linalg.norm(request.orientations, axis=1), 1.0, atol=1e-15)
    assert same_rotation(request.orientations[1], wxyz(ROTATION), 1e-12)
    assert len(request.warnings) == 1
    assert 'waypoint 1' in request.warnings[0] and 'normalised' in request.warnings[0]


@pytest.mark.parametrize('wxyz_typed', [[0.7, 0.0, 0.7, 0.0], [0.71, 0.71, 0.0, 0.0],
                                        [0.92, 0.0, 0.0, 0.38]])
def test_hand_typed_quaternions_are_normalised(wxyz_typed):
    # One or two digits per component: 1 % low, 0.4 % high, 0.5 % low.
    request = parse_waypoints(with_waypoint(1, orientation={'wxyz': wxyz_typed}))
    assert same_rotation(request.orientations[1], np.array(wxyz_typed) / np.linalg.norm(
        wxyz_typed), 1e-15)
    assert 'normalised' in request.warnings[0]


def test_rounding_level_norm_is_silent():
    q = ((1 + 1e-9) * wxyz(ROTATION)).tolist()
    assert parse_waypoints(with_waypoint(1, orientation={'wxyz': q})).warnings == ()


@pytest.mark.parametrize('t', [0.8, 0.5])
def test_non_increasing_times(t):
    message = rejected(with_waypoint(2, t=t), 'waypoint 2', 't must increase')
    assert f'{t:g}' in message


@pytest.mark.parametrize('value', [True, 'soon', [1.0]])
def test_time_not_a_number(value):
    rejected(with_waypoint(1, t=value), 'waypoint 1', 't')


def test_fewer_than_two_waypoints():
    doc = document()
    doc['waypoints'] = doc['waypoints'][:1]
    rejected(doc, 'at least 2', '1')


@pytest.mark.parametrize('path', ['spline', 'helix', 'hold'])
def test_no_waypoints_at_all(path):
    doc = document(position={'path': path})
    doc['waypoints'] = []
    rejected(doc, 'waypoints', '0')


def test_waypoints_not_a_list():
    rejected(document(waypoints={'t': 0.0}), 'waypoints', 'list')


def test_waypoint_missing_t():
    doc = document()
    del doc['waypoints'][1]['t']
    rejected(doc, 'waypoint 1', 't')


@pytest.mark.parametrize('path', ['spline', 'line', 'arc'])
def test_missing_positions(path):
    doc = document(position={'path': path, 'arc': {'via': [0.0, 0.6, 0.1]}}
                   if path == 'arc' else {'path': path})
    del doc['waypoints'][2]['position']
    rejected(doc, 'waypoint 2', 'position missing', repr(path))


@pytest.mark.parametrize('path', ['helix', 'hold'])
def test_positions_optional_for_helix_and_hold(path):
    doc = document(position={'path': path})
    for waypoint in doc['waypoints'][1:]:
        del waypoint['position']
    request = parse_waypoints(doc)
    np.testing.assert_allclose(request.positions, np.repeat([POSITIONS[0]], 4, axis=0))


@pytest.mark.parametrize('section, values, fragment', [
    ('orientation', {'method': 'magic'}, 'orientation.method'),
    ('orientation', {'timing_law': 'linear'}, 'timing_law'),
    ('orientation', {'shortest_path': 'yes'}, 'orientation.shortest_path'),
    ('position', {'path': 'circle'}, 'position.path'),
    ('limits', {'max_angular_velocity': -1.0}, 'limits.max_angular_velocity'),
    ('limits', {'max_linear_velocity': math.nan}, 'limits.max_linear_velocity')])
def test_bad_options(section, values, fragment):
    message = rejected(document(**{section: values}), fragment)
    assert str(list(values.values())[0]) in message


@pytest.mark.parametrize('frame_id', ['', 3, None])
def test_bad_frame_id(frame_id):
    if frame_id is None:
        doc = document()
        doc['frame_id'] = None
    else:
        doc = document(frame_id=frame_id)
    rejected(doc, 'frame_id')


def test_max_waypoints():
    assert len(parse_waypoints(document(), max_waypoints=4).times) == 4
    rejected(document(), 'max_waypoints', '4', '3', max_waypoints=3)


def test_validate_request_directly():
    quats = wxyz(Rotation.from_rotvec(ROTVECS))
    ok = validate_request(WaypointRequest(np.array(TIMES), quats, np.array(POSITIONS)))
    np.testing.assert_allclose(ok.orientations, quats, atol=1e-15)
    with pytest.raises(PlanningError, match='max_waypoints'):
        validate_request(WaypointRequest(np.array(TIMES), quats), max_waypoints=2)
    bad = quats.copy()
    bad[2] = 0.0
    with pytest.raises(PlanningError, match='waypoint 2: orientation is the zero quaternion'):
        validate_request(WaypointRequest(np.array(TIMES), bad))
    positions = np.array(POSITIONS)
    positions[3, 1] = math.nan
    with pytest.raises(PlanningError, match='waypoint 3: position must be finite'):
        validate_request(WaypointRequest(np.array(TIMES), quats, positions))


# --- files ----------------------------------------------------------------------------------

def test_load_file_round_trip(tmp_path):
    path = tmp_path / 'plan.yaml'
    path.write_text(yaml.safe_dump(document()))
    request = load_waypoint_file(str(path))
    np.testing.assert_allclose(request.times, TIMES)


def test_yaml_nan_is_rejected(tmp_path):
    path = tmp_path / 'plan.yaml'
    text = yaml.safe_dump(document()).replace('t: 0.8', 't: .nan')
    assert '.nan' in text
    path.write_text(text)
    with pytest.raises(PlanningError, match='waypoint 1: t'):
        load_waypoint_file(str(path))


def test_bad_yaml(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('waypoints: [ {t: 0.0, orientation: {wxyz: [1, 0, 0, 0]}\n')
    with pytest.raises(PlanningError, match='not valid YAML') as info:
        load_waypoint_file(str(path))
    assert 'bad.yaml' in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(PlanningError, match='cannot read'):
        load_waypoint_file(str(tmp_path / 'nothing.yaml'))


def test_file_errors_name_the_file(tmp_path):
    path = tmp_path / 'plan.yaml'
    path.write_text(yaml.safe_dump(with_waypoint(1, t=5.0)))
    with pytest.raises(PlanningError, match='plan.yaml: waypoint 2: t must increase'):
        load_waypoint_file(str(path))


@pytest.mark.parametrize('name', ['paper_helix.yaml', 'paper_point_to_point.yaml'])
def test_paper_configs_load(name):
    request = load_waypoint_file(f'config/{name}')
    assert len(request.times) in (2, 5)
    np.testing.assert_allclose(np.linalg.norm(request.orientations, axis=1), 1.0, atol=1e-15)


# --- building trajectories ------------------------------------------------------------------

@pytest.mark.parametrize('method', ['spline', 'point_to_point', 'slerp'])
@pytest.mark.parametrize('path', ['spline', 'line'])
def test_build_passes_through_waypoints(method, path):
    request = parse_waypoints(document(orientation={'method': method},
                                       position={'path': path}))
    s = build_trajectory(request).sample(TIMES)
    np.testing.assert_allclose(s.p, POSITIONS, atol=1e-12)
    for k, q in enumerate(wxyz(Rotation.from_rotvec(ROTVECS))):
        assert same_rotation(s.q[k], q, 1e-12)
    np.testing.assert_allclose(s.v[[0, -1]], 0.0, atol=1e-12)
    if method != 'slerp':
        np.testing.assert_allclose(s.omega[[0, -1]], 0.0, atol=1e-12)
    if method == 'point_to_point':
        np.testing.assert_allclose(s.omega, 0.0, atol=1e-12)    # stops at every waypoint


def test_build_times_relative_to_first_waypoint():
    doc = document()
    for waypoint in doc['waypoints']:
        waypoint['t'] += 10.0
    s = build_trajectory(parse_waypoints(doc)).sample(TIMES)
    np.testing.assert_allclose(s.p, POSITIONS, atol=1e-12)


MOVING = StartState(position=np.array([0.45, -0.1, 0.05]), velocity=np.array([0.3, -0.2, 0.5]),
                    orientation=-wxyz(Rotation.from_rotvec([0.1, -0.2, 0.15])),
                    omega=np.array([0.4, -0.3, 0.6]))


def assert_continuous(trajectory, state):
    """Check that the trajectory starts from ``state``: p, v, q (up to sign) and omega."""
    s = trajectory.sample([0.0, 1e-6])
    np.testing.assert_allclose(s.p[0], state.position, atol=1e-12)
    np.testing.assert_allclose(s.v[0], state.velocity, atol=1e-12)
    assert same_rotation(s.q[0], state.orientation, 1e-12)
    np.testing.assert_allclose(s.omega[0], state.omega, atol=1e-12)
    # no jump just after the switch either
    np.testing.assert_allclose(s.p[1], state.position + 1e-6 * state.velocity, atol=1e-9)
    assert same_rotation(s.q[1], s.q[0], 1e-5)
    np.testing.assert_allclose(s.omega[1], state.omega, atol=1e-3)


@pytest.mark.parametrize('method', ['spline', 'point_to_point'])
@pytest.mark.parametrize('path', ['spline', 'line'])
def test_start_state_continuity(method, path):
    request = parse_waypoints(document(orientation={'method': method},
                                       position={'path': path}))
    trajectory = build_trajectory(request, start_state=MOVING)
    assert_continuous(trajectory, MOVING)
    # The later waypoints are still met.
    s = trajectory.sample(TIMES[1:])
    np.testing.assert_allclose(s.p, POSITIONS[1:], atol=1e-12)
    for k, q in enumerate(wxyz(Rotation.from_rotvec(ROTVECS[1:]))):
        assert same_rotation(s.q[k], q, 1e-12)


@pytest.mark.parametrize('path', ['spline', 'line'])
def test_start_state_at_rest_with_two_waypoints(path):
    doc = document(orientation={'method': 'point_to_point'}, position={'path': path})
    doc['waypoints'] = doc['waypoints'][:2]
    rest = StartState(MOVING.position, np.zeros(3), MOVING.orientation, np.zeros(3))
    assert_continuous(build_trajectory(parse_waypoints(doc), start_state=rest), rest)
    moving = build_trajectory(parse_waypoints(doc), start_state=MOVING)
    assert_continuous(moving, MOVING)


@pytest.mark.parametrize('method', ['spline', 'point_to_point'])
def test_start_state_continuity_on_the_helix(method):
    doc = document(orientation={'method': method}, position={'path': 'helix'})
    request = parse_waypoints(doc)
    first = build_trajectory(request)
    # Replan from a state of the running helix plan, with the same (time-shifted) request.
    state = first.sample(0.9).state(0)
    state = StartState(state.position, state.velocity, state.orientation, MOVING.omega)
    assert_continuous(build_trajectory(request, start_state=state), state)


def test_start_state_off_the_helix_keeps_position_continuous():
    # The docstring promises a continuous pose for the helix path; a start position that is not
    # at the helix radius from its axis must not make the commanded position jump.
    request = parse_waypoints(document(position={'path': 'helix'}))
    state = StartState(np.array([0.2, 0.1, 0.3]), np.zeros(3), MOVING.orientation, np.zeros(3))
    s = build_trajectory(request, start_state=state).sample(0.0)
    np.testing.assert_allclose(s.p[0], state.position, atol=1e-9)


def test_helix_path_is_the_papers_helix():
    doc = document(position={'path': 'helix', 'helix': {
        'center': [0.0, 0.0, 0.0], 'radius': 0.5, 'angular_rate': math.pi, 'climb_rate': 0.2}})
    s = build_trajectory(parse_waypoints(doc)).sample(np.linspace(0.0, 2.4, 25))
    t = s.t
    expected = np.stack([0.5 * np.cos(np.pi * t), 0.5 * np.sin(np.pi * t), 0.2 * t], 1)
    np.testing.assert_allclose(s.p, expected, atol=1e-12)


def test_limits_from_the_file_are_applied():
    plain = build_trajectory(parse_waypoints(document()))
    peak = plain.peaks.angular_velocity
    limited = build_trajectory(parse_waypoints(document(
        limits={'max_angular_velocity': peak / 2})))
    assert limited.time_scale == pytest.approx(2.0, rel=5e-3)
    assert limited.peaks.angular_velocity <= peak / 2


def test_document_is_not_modified():
    doc = document()
    before = copy.deepcopy(doc)
    parse_waypoints(doc)
    assert doc == before


def test_a_sample_not_finite_at_a_knot_names_the_waypoint():
    trajectory = build_trajectory(validate_request(WaypointRequest(
        np.array([0.0, 1.0, 2.0]), np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)),
        np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]))))
    at_knots = trajectory.sample(trajectory.knot_times)
    require_finite_at_knots(at_knots)
    at_knots.omega[2, 1] = np.inf
    with pytest.raises(PlanningError, match=r'waypoint 2: the plan is not finite there \(omega'):
        require_finite_at_knots(at_knots)


def test_validation_keeps_every_field_it_does_not_check():
    """validate_request copies each field of WaypointRequest (a new field is not dropped)."""
    from dataclasses import fields
    from orientation_planner.core.waypoints import EndRates, PlanOptions
    rates = EndRates(np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.2, 0.0]))
    request = WaypointRequest(np.array([0.0, 1.0]), np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]]),
                              np.zeros((2, 3)), 'map', PlanOptions(shortest_path=False),
                              ('given',), (('orientation.method', 'spline'),), rates, rates)
    checked = validate_request(request)
    for field in fields(WaypointRequest):
        if field.name not in ('times', 'orientations', 'positions', 'checked'):
            assert getattr(checked, field.name) is getattr(request, field.name), field.name
    assert checked.checked and not request.checked
