"""
Fuzzing: waypoint files and waypoint messages either plan or are rejected, nothing else.

Three layers, each with hypothesis strategies (docs/reliability.md lists the outcomes):

- waypoint documents (dicts and YAML text: malformed documents, wrong types, huge numbers, NaN,
  unicode keys) through ``parse_waypoints`` / ``load_waypoint_file`` and ``build_trajectory``:
  a plan whose samples are finite with unit quaternions, or a PlanningError;
- raw CDR bytes of PoseArray and Path messages (valid, truncated, mutated, random) through
  ``messages.read_pose_array`` / ``read_path`` and the node's own parse-check-plan step
  ``PlannerNode._plan_input``: a plan whose rows are finite, or a PlanningError;
- PoseArray and Path messages sent over DDS to a live node: each is accepted or rejected with a
  diagnostics ERROR, the node keeps publishing on its tick grid, and a rejected input leaves the
  running (and the pending) plan untouched.

The number of cases each test tried is printed at the end of the module and recorded as test
suite properties (``hypothesis_cases_<test>``, in the JUnit XML).
"""

import collections
import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from hypothesis import HealthCheck, given, Phase, settings, strategies as st
from hypothesis.extra.numpy import arrays
import numpy as np
from orientation_planner.ros import messages
from orientation_planner.core import quaternion as quat
from orientation_planner.errors import PlanningError
from orientation_planner.ros.inputs import refusal
from orientation_planner.ros.node import PlannerNode
from orientation_planner.core.timing import LAWS
from orientation_planner.core.waypoints import (build_trajectory, load_waypoint_file,
                                                ORIENTATION_FORMS, ORIENTATION_METHODS,
                                                parse_waypoints, POSITION_PATHS)
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from reliability_helpers import bounded_sampling, report_cases
from ros_fixtures import diagnostics_of, header_stamps, missed_ticks, wait_until
import yaml

NS = messages.NS
CASES = collections.Counter()
#: A plan sampled at more times than this at once means work unbounded by the input's size
#: (the guard turns an out-of-memory into a failure that says so).
MAX_SAMPLES_AT_ONCE = 1_000_000
FUZZ = settings(deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
#: Waypoint documents: no shrinking (shrinking huge integers and long YAML takes minutes); the
#: causes found are kept, minimal, in the plain tests below the fuzzers.
DOCUMENTS = settings(FUZZ, max_examples=150,
                     phases=[Phase.explicit, Phase.reuse, Phase.generate])


@pytest.fixture(scope='module', autouse=True)
def _report_cases(request, record_testsuite_property):
    """Print and record the number of hypothesis cases each test of this module tried."""
    yield
    report_cases(request, record_testsuite_property, 'test_fuzz', CASES)


def assert_valid_plan(trajectory):
    """Check a plan: finite samples and unit quaternions, at its end and knots too."""
    duration = trajectory.duration
    assert math.isfinite(duration) and duration > 0, duration
    times = np.linspace(0.0, duration, 17)
    if trajectory.knot_times is not None:
        times = np.concatenate([times, trajectory.knot_times])
    sample = trajectory.sample(times)
    for name in ('p', 'v', 'a', 'q', 'omega', 'alpha'):
        values = getattr(sample, name)
        assert np.all(np.isfinite(values)), f'non-finite {name} in a plan: {values}'
    np.testing.assert_allclose(np.linalg.norm(sample.q, axis=1), 1.0, atol=1e-9)


# --- waypoint documents --------------------------------------------------------------------------

HUGE = st.sampled_from([1e308, -1e308, 1.7976931348623157e308, 5e-324, 1e-300, 10 ** 400,
                        -(10 ** 400), 2 ** 1024, float('nan'), float('inf'), -float('inf')])
ODD_TEXT = st.text(st.characters(codec='utf-8', exclude_categories=['Cs']), max_size=6)
SCALAR_JUNK = st.one_of(st.none(), st.booleans(), ODD_TEXT, HUGE,
                        st.integers(-(2 ** 1100), 2 ** 1100),
                        st.floats(allow_nan=True, allow_infinity=True))
JUNK = st.recursive(SCALAR_JUNK, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(
    ODD_TEXT, inner, max_size=3), max_leaves=6)
SMALL = st.floats(-10.0, 10.0, allow_nan=False)


def rarely(draw, odds):
    """Draw True about one time in ``odds`` (hypothesis favours 0 and the ends: the middle)."""
    return draw(st.integers(0, odds - 1)) == odds // 2


@st.composite
def maybe(draw, good, bad=JUNK, odds=12):
    """Mostly ``good``, one time in ``odds`` something else (junk, huge, NaN...)."""
    return draw(bad) if rarely(draw, odds) else draw(good)


def numbers(size):
    return st.lists(maybe(SMALL, HUGE | JUNK, odds=20), min_size=size, max_size=size)


@st.composite
def orientation_specs(draw):
    form = draw(maybe(st.sampled_from(ORIENTATION_FORMS), ODD_TEXT))
    if form in ('wxyz', 'xyzw'):
        raw = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4)))
        norm = np.linalg.norm(raw)
        value = (raw / norm if norm > 1e-3 and draw(st.booleans()) else raw).tolist()
        value = draw(maybe(st.just(value), numbers(4), odds=8))
    elif form == 'matrix':
        rotvec = draw(st.lists(st.floats(-4.0, 4.0), min_size=3, max_size=3))
        matrix = np.round(quat.to_matrix(quat.from_rotvec(rotvec)), draw(st.integers(2, 16)))
        value = draw(maybe(st.just(matrix.tolist()), st.lists(numbers(3), max_size=4), odds=8))
    else:
        value = draw(numbers(3))
    spec = {form: value}
    if rarely(draw, 16):           # two forms, or an unknown key
        spec[draw(st.sampled_from(ORIENTATION_FORMS) | ODD_TEXT)] = draw(numbers(4))
    return draw(maybe(st.just(spec), JUNK, odds=25))


@st.composite
def waypoint_documents(draw):
    """Waypoint files as parsed YAML: mostly well-formed, with junk anywhere."""
    n = draw(st.integers(0, 7))
    steps = draw(st.lists(maybe(st.floats(1e-9, 1e3), HUGE | SMALL, odds=10), min_size=n,
                          max_size=n))
    t0 = draw(maybe(st.floats(-1e3, 1e3), HUGE))
    times = [t0]
    for step in steps[1:]:
        try:
            times.append(times[-1] + step)
        except (TypeError, OverflowError):
            times.append(step)
    waypoints = []
    for k in range(n):
        entry = {'t': draw(maybe(st.just(times[k]), JUNK, odds=25)),
                 'orientation': draw(orientation_specs())}
        if not rarely(draw, 6):
            entry['position'] = draw(numbers(3))
        if rarely(draw, 31):
            entry[draw(ODD_TEXT)] = draw(JUNK)
        waypoints.append(draw(maybe(st.just(entry), JUNK, odds=40)))
    document = {'waypoints': draw(maybe(st.just(waypoints), JUNK, odds=30))}
    if draw(st.booleans()):
        document['frame_id'] = draw(maybe(st.sampled_from(['world', 'map']), ODD_TEXT))
    if draw(st.booleans()):
        document['orientation'] = {
            'method': draw(maybe(st.sampled_from(ORIENTATION_METHODS))),
            'timing_law': draw(maybe(st.sampled_from(LAWS))),
            'shortest_path': draw(maybe(st.booleans()))}
    if draw(st.booleans()):
        path = draw(maybe(st.sampled_from(POSITION_PATHS)))
        document['position'] = {'path': path}
        if path == 'helix' or rarely(draw, 6):
            document['position']['helix'] = {
                'center': draw(numbers(3)), 'radius': draw(maybe(st.floats(1e-3, 10.0), HUGE)),
                'angular_rate': draw(maybe(SMALL, HUGE)),
                'climb_rate': draw(maybe(SMALL, HUGE))}
        if path == 'arc' or rarely(draw, 6):
            document['position']['arc'] = {draw(st.sampled_from(['center', 'via'])): draw(
                numbers(3))}
    if rarely(draw, 4):
        document['limits'] = {draw(st.sampled_from(
            ['max_angular_velocity', 'max_angular_acceleration', 'max_linear_velocity',
             'max_linear_acceleration'])): draw(maybe(st.floats(0.0, 100.0), HUGE)),
            'retime': draw(st.sampled_from(['uniform', 'optimal']))}
    if rarely(draw, 21):
        document[draw(ODD_TEXT)] = draw(JUNK)
    return draw(maybe(st.just(document), JUNK, odds=40))


def plan_or_reject(load):
    """Call ``load()`` -> request, then plan it; True if it planned (and the plan is valid)."""
    try:
        request = load()
        with bounded_sampling():
            trajectory = build_trajectory(request)
            assert_valid_plan(trajectory)
    except PlanningError as error:
        assert str(error)
        return False
    return True


@DOCUMENTS
@given(waypoint_documents())
def test_waypoint_documents_plan_or_reject(document):
    CASES['waypoint_documents'] += 1
    plan_or_reject(lambda: parse_waypoints(document))


@pytest.fixture(scope='module')
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp('fuzz_files')


@DOCUMENTS
@given(document=waypoint_documents())
def test_waypoint_files_plan_or_reject(scratch, document):
    CASES['waypoint_files'] += 1
    path = scratch / 'doc.yaml'
    path.write_text(yaml.safe_dump(document, allow_unicode=True), encoding='utf-8')
    plan_or_reject(lambda: load_waypoint_file(path))


GOOD_FILE = """frame_id: world
orientation: {method: spline, timing_law: cubic, shortest_path: true}
position: {path: spline}
limits: {max_angular_velocity: 0.0}
waypoints:
  - {t: 0.0, position: [0.5, 0, 0], orientation: {wxyz: [0.7071, 0, 0.6124, -0.3536]}}
  - {t: 0.5, position: [0, 0.5, 0], orientation: {xyzw: [-0.0363, 0.3141, -0.4300, 0.8457]}}
  - {t: 1.0, position: [-0.5, 0, 0], orientation: {matrix: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}}
  - {t: 1.5, position: [0, -0.5, 0], orientation: {rpy: [0.1, 0.2, 0.3]}}
"""
YAML_CHARACTERS = list('{}[]:,-#&*!|>\'"%@` \n\t0123456789.eE+-_abcdefghijklmnoptwxyz')
YAML_WORDS = ['.nan', '.inf', '1e400', '~', 'null', '\u00e9', '\U0001F600', '\x00', '\ufeff',
              '!!python/object:os.system']
YAML_ALPHABET = st.sampled_from(YAML_CHARACTERS + YAML_WORDS)


@st.composite
def mutated_text(draw):
    """Mutate the README's waypoint file: characters replaced, inserted and deleted."""
    text = list(GOOD_FILE)
    for _ in range(draw(st.integers(1, 8))):
        op, at = draw(st.integers(0, 2)), draw(st.integers(0, len(text)))
        if op == 0 and at < len(text):
            del text[at]
        elif op == 1:
            text.insert(at, draw(YAML_ALPHABET))
        elif at < len(text):
            text[at] = draw(YAML_ALPHABET)
    return ''.join(text)


@FUZZ
@given(st.one_of(mutated_text(), st.lists(YAML_ALPHABET, max_size=60).map(''.join),
                 st.binary(max_size=80), mutated_text().map(str.encode).flatmap(
                     lambda data: st.integers(0, len(data)).map(lambda k: data[:k]))))
def test_waypoint_text_plan_or_reject(scratch, content):
    CASES['waypoint_text'] += 1
    path = scratch / 'text.yaml'
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding='utf-8', errors='surrogatepass')
    plan_or_reject(lambda: load_waypoint_file(path))


# Corner cases the fuzzers found, kept as plain tests (one cause each; docs/reliability.md).

@pytest.mark.parametrize('text, case', [
    ('waypoints:\n  - {t: 0, position: [0, 0, 0], orientation: {wxyz: [1, 0, 0, 0]}}\n'
     f'  - {{t: {10 ** 400}, position: [0, 0, 0], orientation: {{wxyz: [1, 0, 0, 0]}}}}\n',
     'an integer beyond float range'),
    (b'waypoints: \xff\xfe\n', 'bytes that are not UTF-8'),
    ('waypoints: ' + '[' * 3000 + ']' * 3000 + '\n', 'nesting 3000 deep'),
], ids=['big-integer', 'not-utf8', 'deep-nesting'])
def test_waypoint_file_corner_cases_are_planning_errors(tmp_path, text, case):
    path = tmp_path / 'corner.yaml'
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding='utf-8')
    with pytest.raises(PlanningError, match='corner.yaml'):
        load_waypoint_file(path)


@pytest.mark.parametrize('helix', ['{radius: 1e200, angular_rate: 1.0}',
                                   '{radius: 1.0, angular_rate: 1e200}'],
                         ids=['radius', 'angular-rate'])
def test_a_huge_helix_plans_finite_or_is_refused(tmp_path, helix):
    # finite parameters whose square overflows: HelixPath evaluates r * w ** 2 in Python floats
    path = tmp_path / 'helix.yaml'
    path.write_text(f'position: {{path: helix, helix: {helix}}}\nwaypoints:\n'
                    '  - {t: 0, orientation: {wxyz: [1, 0, 0, 0]}}\n'
                    '  - {t: 1, orientation: {wxyz: [1, 0, 0, 0]}}\n')
    plan_or_reject(lambda: load_waypoint_file(path))


def test_an_alias_bomb_gives_a_short_error_fast(tmp_path):
    # 300 bytes of YAML aliases that expand to 10^6 leaves: the error message repr()s them all
    # (each further level multiplies time and memory by 10: a hang, then out of memory).
    lines = ['- &a0 [x, x, x, x, x, x, x, x, x, x]']
    lines += [f'- &a{k} [' + ', '.join([f'*a{k - 1}'] * 10) + ']' for k in range(1, 6)]
    path = tmp_path / 'bomb.yaml'
    path.write_text('\n'.join(lines) + '\n')
    with pytest.raises(PlanningError) as caught:      # refused before anything is expanded
        load_waypoint_file(path)
    assert len(str(caught.value)) < 1000, f'{len(str(caught.value))} characters'


# --- raw CDR bytes and the node's parse-check-plan step ------------------------------------------

COORDINATE = st.floats(-100.0, 100.0, allow_nan=False)
ODD_COORDINATE = st.sampled_from([float('nan'), float('inf'), -float('inf'), 0.0, 1e6, -1e6])
EXTREME_COORDINATE = st.sampled_from([1e308, -1e308, 1e300, 5e-324, 1e200])
MAX_WAYPOINTS = 12


@st.composite
def pose_rows(draw, n, coordinates):
    """Positions (n, 3) and orientations (n, 4) wxyz: unit, raw, zero, NaN, near-unit rows."""
    positions = draw(arrays(float, (n, 3), elements=coordinates))
    raw = draw(arrays(float, (n, 4), elements=st.floats(-1.0, 1.0)))
    norms = np.linalg.norm(raw, axis=1, keepdims=True)
    quats = np.where(norms > 1e-3, raw / np.where(norms > 0, norms, 1.0), [1.0, 0.0, 0.0, 0.0])
    for k in range(n):
        kind = draw(st.integers(0, 12 * n + 8)) - 6 * n     # an odd row in two messages
        if kind == 0:
            quats[k] = 0.0
        elif kind == 1:
            quats[k, draw(st.integers(0, 3))] = draw(ODD_COORDINATE)
        elif kind == 2:
            quats[k] *= draw(st.sampled_from([1.0 + 1e-4, 1.02, 2.0, 1e-6]))
        elif kind == 3:
            quats[k] = raw[k]
        elif kind == 4 and k:
            quats[k] = -quats[k - 1]              # antipodal: the same rotation
        elif kind == 5 and k:
            quats[k], positions[k] = quats[k - 1], positions[k - 1]     # a duplicate
    return positions, quats


@st.composite
def waypoint_messages(draw, coordinates=maybe(COORDINATE, ODD_COORDINATE, odds=60), now_ns=0):
    """Draw a PoseArray or Path for the planner, as (topic, message)."""
    n = draw(maybe(st.integers(2, MAX_WAYPOINTS), st.sampled_from(
        [0, 1, MAX_WAYPOINTS + 1, MAX_WAYPOINTS + 3]), odds=5))
    positions, quats = draw(pose_rows(n, coordinates))
    frame = draw(maybe(st.sampled_from(['', 'world']),
                       st.sampled_from(['map', 'w\u00f6rld\u2603'])))
    if draw(st.booleans()):
        stamp = draw(maybe(st.sampled_from([0, now_ns - 10 * NS, 1]), st.sampled_from(
            [now_ns + 20_000_000, now_ns + 3600 * NS]), odds=6))
        return 'waypoints', messages.pose_array_message(frame, positions, quats, stamp)
    base = draw(st.sampled_from([0, 0, now_ns + 10_000_000, now_ns - NS, -5 * NS]))
    odd_steps = st.sampled_from([0, 1, -NS, 10 ** 13])
    steps = draw(st.lists(maybe(st.integers(1, 3 * NS // 10), odd_steps, odds=40),
                          min_size=n, max_size=n))
    stamps = base + np.cumsum([0] + steps[1:]) if n else np.array([], dtype=np.int64)
    pose_frame = draw(maybe(st.sampled_from(['', 'world']), st.just('odom')))
    msg = messages.path_message(frame, 0, messages.stamped_poses(pose_frame, stamps, positions,
                                                                 quats))
    if n and rarely(draw, 11):       # a stamp rclpy would never make
        msg.poses[draw(st.integers(0, n - 1))].header.stamp.nanosec = 4_294_967_295
    return 'waypoint_path', msg


@st.composite
def mangled(draw, data):
    """Truncate, overwrite or extend serialized bytes, or change their encapsulation."""
    data = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.integers(0, 4))
        if op == 0:
            data = data[:draw(st.integers(0, len(data)))]
        elif op == 1 and data:
            at = draw(st.integers(0, len(data) - 1))
            data[at] = draw(st.integers(0, 255))
        elif op == 2 and len(data) >= 12:
            at = draw(st.integers(4, len(data) - 4))
            data[at:at + 4] = draw(st.sampled_from([b'\xff\xff\xff\xff', b'\x00\x00\x00\x80',
                                                    b'\x10\x27\x00\x00', b'\x00\x00\x00\x00']))
        elif op == 3:
            data += draw(st.binary(max_size=16))
        elif len(data) >= 2:
            data[0:2] = draw(st.sampled_from([b'\x00\x00', b'\x00\x01', b'\x00\x07', b'\x01\x00']))
    return bytes(data)


@st.composite
def cdr_inputs(draw):
    """(topic, bytes): valid, mangled or random CDR of waypoint messages."""
    topic, msg = draw(waypoint_messages(maybe(COORDINATE, ODD_COORDINATE | EXTREME_COORDINATE,
                                              odds=40)))
    data = serialize_message(msg)
    kind = draw(st.integers(0, 3))
    if kind == 0:
        return topic, data
    if kind == 3:
        topic = draw(st.sampled_from(['waypoints', 'waypoint_path']))
        return topic, draw(st.binary(max_size=64))
    return topic, draw(mangled(data))


READERS = {'waypoints': messages.read_pose_array, 'waypoint_path': messages.read_path}


@FUZZ
@given(cdr_inputs())
def test_cdr_readers_return_waypoints_or_raise_planning_error(case):
    CASES['cdr_readers'] += 1
    topic, data = case
    try:
        waypoints = READERS[topic](data)
    except PlanningError:
        return
    assert waypoints.positions.shape == (len(waypoints), 3)
    assert waypoints.orientations.shape == (len(waypoints), 4)


@pytest.fixture(scope='module')
def still_node():
    """Create a PlannerNode in a context of its own that nobody spins (called directly)."""
    context = rclpy.Context()
    rclpy.init(context=context)
    node = PlannerNode(namespace='/fuzz_still', context=context, parameter_overrides=[
        Parameter('max_waypoints', value=MAX_WAYPOINTS),
        Parameter('segment_duration', value=0.2), Parameter('record', value=False)])
    topic, msg = 'waypoints', messages.pose_array_message(
        '', np.array([[0.0, 0, 0], [0.3, 0.1, 0], [0.5, 0.4, 0.2]]),
        quat.from_rotvec([[0.0, 0, 0], [0.3, -0.2, 0.5], [0.1, 0.6, 1.0]]))
    plan, _ = node._replanner.plan(topic, serialize_message(msg), node._now_ns())
    node._ticker._served = plan         # replans continue from a moving state
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def check_node_plan(node, topic, data):
    """Run the node's parse-check-plan step on ``data``; True if it planned (validly)."""
    running = node._ticker.served
    try:
        with bounded_sampling():
            plan, note = node._replanner.plan(topic, data, node._now_ns())
            j = node._ticker.grid.first_at(plan.start_ns)
            after = node._ticker.grid.first_at(plan.end_ns) + 1
            rows = np.array([block[k] for block, k in (plan.rows_at(node._ticker.grid, i,
                                                                    node._ticker.schedule)
                                                       for i in (j, j + 1, j + 2, after))])
            assert_valid_plan(plan.trajectory)
    except PlanningError as error:
        assert str(error)
        return False
    finally:
        assert node._ticker.served is running and node._ticker.pending is None
    assert np.all(np.isfinite(rows)), rows
    assert isinstance(plan.end_ns, int) and plan.end_ns >= plan.start_ns
    return True


@FUZZ
@given(cdr_inputs())
def test_node_parse_and_plan_gives_a_plan_or_planning_error(still_node, case):
    CASES['node_parse_and_plan'] += 1
    check_node_plan(still_node, *case)


@FUZZ
@given(cdr_inputs())
def test_inputs_refused_unread_are_those_the_reader_finds_too_long(still_node, case):
    # The node refuses an input from its CDR length and pose count before reading it: what it
    # lets through reads (if at all) as at most max_waypoints poses, what it refuses for its
    # count reads (if at all) as more.
    CASES['refusal'] += 1
    topic, data = case
    reason = refusal(still_node._params.config, messages.input_extent(data),
                     topic == 'waypoint_path')
    try:
        waypoints = READERS[topic](data)
    except PlanningError:
        return
    if reason is None and data[:2] in (b'\x00\x00', b'\x00\x01'):     # plain CDR
        assert len(waypoints) <= MAX_WAYPOINTS
    elif reason is not None and 'exceed max_waypoints' in reason:
        assert len(waypoints) > MAX_WAYPOINTS


@FUZZ
@given(waypoint_messages())
def test_well_formed_inputs_are_refused_unread_only_over_max_waypoints(still_node, case):
    CASES['refusal_well_formed'] += 1
    topic, msg = case
    data = serialize_message(msg)
    reason = refusal(still_node._params.config, messages.input_extent(data),
                     topic == 'waypoint_path')
    assert (reason is None) == (len(msg.poses) <= MAX_WAYPOINTS), reason


@pytest.mark.parametrize('data', [b'', b'\x00', b'\x00\x01\x00', b'\x01\x00\x00\x00' + bytes(60),
                                  b'\x00\x07\x00\x00' + bytes(60)],
                         ids=['empty', '1-byte', '3-bytes', 'encapsulation-0x0100', 'xcdr2-le'])
@pytest.mark.parametrize('topic', ['waypoints', 'waypoint_path'])
def test_bytes_for_rclpy_to_deserialize_give_waypoints_or_planning_errors(topic, data):
    # Anything but plain CDR goes to rclpy's deserialize_message, whose RMWError must not
    # escape (64 zero bytes of XCDR2 are an empty message to it).
    try:
        waypoints = READERS[topic](data)
    except PlanningError:
        return
    assert len(waypoints) == 0


def test_huge_but_finite_coordinates_plan_finite_or_are_rejected(still_node):
    # 1e308 is finite, so validation passes; the position spline overflows to inf and NaN.
    msg = messages.pose_array_message('', np.array([[0.0, 0, 0], [1e308, 0, 0], [-1e308, 0, 0]]),
                                      np.tile([1.0, 0, 0, 0], (3, 1)))
    check_node_plan(still_node, 'waypoints', serialize_message(msg))


# --- a live node over DDS ------------------------------------------------------------------------

RATE = 200.0


@pytest.mark.ros
def test_live_node_accepts_or_rejects_and_keeps_publishing(ros):
    planner = ros.planner('/fuzz_live', rate_hz=RATE, segment_duration=0.05,
                          max_waypoints=MAX_WAYPOINTS, initial_pose=[0.0] * 6 + [1.0])
    probe = ros.probe('/fuzz_live')
    poses = probe.listen(PoseStamped, 'pose')
    diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
    assert wait_until(lambda: len(poses) > 5)
    counts = planner._counts
    outcomes = collections.Counter()

    @settings(max_examples=100, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(waypoint_messages(now_ns=probe.now_ns()))
    def send(case):
        CASES['live_node'] += 1
        topic, msg = case
        accepted, rejected = counts.inputs_accepted, counts.inputs_rejected
        with planner._ticker._lock:     # one reading: the tick thread switches plans under it
            plan, pending = planner._ticker.served, planner._ticker.pending
        published = len(poses)
        probe.publish(topic, msg)
        assert wait_until(lambda: counts.inputs_accepted + counts.inputs_rejected
                          > accepted + rejected, timeout=30.0), 'input neither taken nor refused'
        if counts.inputs_rejected > rejected:
            outcomes['rejected'] += 1
            CASES['live_node_rejected'] += 1
            # untouched: the plan served (or the pending one, if it has started meanwhile)
            with planner._ticker._lock:
                served, now_pending = planner._ticker.served, planner._ticker.pending
            assert served in (plan, pending)
            assert now_pending in (pending, None)
            assert now_pending is pending or served is pending

            def error_reported():
                values = diagnostics_of(diagnostics, planner)
                return (values and values['inputs_rejected'] == str(rejected + 1)
                        and values['level'] == DiagnosticStatus.ERROR
                        and values['message'].startswith('rejected input on ')
                        and 'internal error' not in values['message'] and values)
            assert wait_until(error_reported, timeout=30.0), diagnostics_of(diagnostics, planner)
        else:
            outcomes['accepted'] += 1
            CASES['live_node_accepted'] += 1
        assert wait_until(lambda: len(poses) >= published + 2, timeout=30.0), 'stopped publishing'

    send()
    assert outcomes['accepted'] and outcomes['rejected'], outcomes
    stamps = np.array(header_stamps(poses))
    # On the grid, and every tick absent from what the probe got is one the node counted missed
    # (how many it misses is the host's: bench/soak.py measures it).
    assert missed_ticks(stamps, round(NS / RATE)) <= counts.ticks_missed
    values = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z,
                        m.pose.orientation.w] for _, m in poses])
    assert np.all(np.isfinite(values))
