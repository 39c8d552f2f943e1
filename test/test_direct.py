"""
The direct path of a PoseArray (ros/direct.py) against the general path it stands in for.

Every input is planned twice by the node's Replanner.plan, once as the node plans it (the
direct path where it applies) and once with the direct path switched off (core.replan's
plan_input, then Plan.first_block). The two must give the same plan bit for bit, or the same
PlanningError: good inputs of every start rule, bad ones of every kind the general path names,
random ones. The good ones must have taken the direct path, so that these comparisons compare.
"""

import gc
import sys
import threading
import time
from types import SimpleNamespace

import numpy as np
from orientation_planner.core import kernels, quaternion as quat
from orientation_planner.core.config import DEFAULTS, make_config
from orientation_planner.core.orientation import DEFAULT_MIN_NORM, NORM_RESOLUTION
from orientation_planner.core.replan import DeferredTrajectory, NS
from orientation_planner.core.scaling import SpeedSchedule
from orientation_planner.core.trajectory import PoseTrajectory
from orientation_planner.core.waypoints import CHECK_BOUNDS
from orientation_planner.errors import PlanningError
from orientation_planner.ros import direct, messages
from orientation_planner.ros.plan import BLOCK, CATCH_UP_TICKS, FIRST_BLOCK, Grid, Origin
from orientation_planner.ros.replanner import Replanner
from orientation_planner.ros.ticker import Basis, Offer
import pytest
from rclpy.serialization import serialize_message

PERIOD_NS = 1_000_000                   # 1 kHz
NOW_NS = 2_000_000_000 + 250_000        # between two ticks, 2 s into the served plan
NEXT_TICK_NS = 2_001_000_000

needs_kernels = pytest.mark.skipif(kernels.COMPILED is None,
                                   reason='the direct path needs the compiled kernels')


def _replanner(**parameters):
    config = make_config({**DEFAULTS, 'rate_hz': 1000.0, **parameters})
    topic = SimpleNamespace(read=messages.read_pose_array, kind=messages.InputKind.POSE_ARRAY)
    return Replanner(None, {'waypoints': topic}, SimpleNamespace(config=config, changes=0),
                     lambda: NOW_NS)


def _motion(rng, n, step=0.3):
    positions = np.cumsum(rng.normal(0.0, step, (n, 3)), axis=0)
    quats = quat.from_rotvec(np.cumsum(rng.normal(0.0, step, (n, 3)), axis=0))
    return positions, quats


def _data(positions, quats, stamp_ns=0, frame=''):
    """Return the CDR bytes of a PoseArray (the quaternions as given, wxyz)."""
    return serialize_message(messages.pose_array_message(frame, positions, quats, stamp_ns))


def _basis(served=True, refilled=True, waypoints=8, period_ns=PERIOD_NS):
    """Return a basis at NOW_NS: nothing served, or a plan sampled at the next tick."""
    grid, schedule = Grid(0, period_ns), SpeedSchedule.start(1.0, 0)
    next_tick = grid.stamp(grid.first_at(NOW_NS))
    if not served:
        return Basis(None, grid, next_tick, 0, schedule)
    positions, quats = _motion(np.random.default_rng(1), waypoints)
    first = _replanner(rate_hz=NS / period_ns)
    plan, _ = first.plan('waypoints', _data(positions, quats), 0,
                         Basis(None, grid, 0, 0, schedule))
    if refilled:
        plan.refill(grid, grid.first_at(next_tick), schedule)
    return Basis(plan, grid, next_tick, 3, schedule)


def _plan(replanner, data, basis):
    """Plan through Replanner.plan -> (plan, note) or the PlanningError's message."""
    try:
        return replanner.plan('waypoints', data, NOW_NS, basis)
    except PlanningError as error:
        return str(error)


def _both(replanner, data, basis, monkeypatch):
    """
    Plan ``data`` on both paths -> (direct taken, as the node plans, the general path's).

    Taken: the direct path planned it, or refused it itself (the norm guard).
    """
    taken = []
    plan = direct.plan

    def watched(*args):
        try:
            result = plan(*args)
        except PlanningError:
            taken.append(True)
            raise
        taken.append(result is not None)
        return result

    with monkeypatch.context() as patch:
        patch.setattr(direct, 'plan', watched)
        node = _plan(replanner, data, basis)
    with monkeypatch.context() as patch:
        patch.setattr(direct, 'plan', lambda *args: None)
        general = _plan(replanner, data, basis)
    return any(taken), node, general


def _bits(value):
    return None if value is None else np.ascontiguousarray(value).tobytes()


def _same_state(a, b):
    assert (a is None) == (b is None)
    if a is not None:
        for name in ('position', 'velocity', 'orientation', 'omega'):
            assert _bits(getattr(a, name)) == _bits(getattr(b, name)), name


def assert_same(node, general):
    """Assert the same PlanningError, or the same plan bit for bit."""
    if isinstance(general, str) or isinstance(node, str):
        assert node == general
        return
    (a, note_a), (b, note_b) = node, general
    assert note_a == note_b
    assert (a.start_ns, a.end_ns, a.source, a.waypoints) == (b.start_ns, b.end_ns, b.source,
                                                             b.waypoints)
    _same_state(a.previous, b.previous)
    assert a.start_offset == b.start_offset
    assert a.origin == b.origin
    block_a, block_b = a.block, b.block
    assert (block_a.grid, block_a.first, block_a.moving) == (block_b.grid, block_b.first,
                                                             block_b.moving)
    assert block_a.schedule is block_b.schedule
    assert _bits(block_a.rows.array) == _bits(block_b.rows.array)
    assert _bits(np.float64(block_a.peak_omega)) == _bits(np.float64(block_b.peak_omega))
    # What the tick thread samples next, the second block: first, as the tick thread may be
    # the first to ask for a deferred trajectory (at the latest tick it waits for it to).
    grid, schedule = block_a.grid, block_a.schedule
    j = max(block_a.first + 1, block_a.first + len(block_a.rows) - CATCH_UP_TICKS)
    assert a.refill(grid, j, schedule) == b.refill(grid, j, schedule)
    assert _bits(a.block.rows.array) == _bits(b.block.rows.array)
    ta, tb = a.trajectory, b.trajectory
    assert (ta.duration, ta.nominal_duration, ta.time_scale, ta._start_rate) == (
        tb.duration, tb.nominal_duration, tb.time_scale, tb._start_rate)
    assert _bits(ta.knot_times) == _bits(tb.knot_times)
    times = np.linspace(-0.5, ta.duration + 0.5, 257)
    assert _bits(ta.rows(times)) == _bits(tb.rows(times))
    sa, sb = ta.sample(times), tb.sample(times)
    for name in ('p', 'v', 'a', 'q', 'omega', 'alpha'):
        assert _bits(getattr(sa, name)) == _bits(getattr(sb, name)), name
    if ta._joint is not None or tb._joint is not None:     # the default plan's parts
        assert _bits(ta.orientation.quats) == _bits(tb.orientation.quats)
        assert _bits(ta.position.points) == _bits(tb.position.points)
        assert _bits(ta.position.start_velocity) == _bits(tb.position.start_velocity)
    assert ta.peaks == tb.peaks


#: name -> (stamp of waypoint 0 relative to the next tick S, ns, or 0 for none; served)
STARTS = {
    'nothing served': (0, False),
    'replaces waypoint 0': (0, True),
    'waypoint 0 later: the state added before it': (500_000_000, True),
    'waypoint 0 within a tick of S': (300_000, True),
    'start stamp in the past': (-700_000_000, True),
    'a future start, nothing served': (250_000_000, False),
}


@needs_kernels
@pytest.mark.parametrize('name', STARTS)
@pytest.mark.parametrize('mode', ['continuous', 'restart'])
def test_the_start_rules_plan_the_same(name, mode, monkeypatch):
    lead, served = STARTS[name]
    replanner = _replanner(replan=mode)
    basis = _basis(served)
    positions, quats = _motion(np.random.default_rng(5), 30)
    stamp = 0 if lead == 0 else NEXT_TICK_NS + lead
    taken, node, general = _both(replanner, _data(positions, quats, stamp), basis, monkeypatch)
    # Continuing from a stamp between two ticks: the served plan is sampled there, the general
    # way (the direct path takes the state from a sampled tick only).
    assert taken == (mode == 'restart' or name != 'waypoint 0 within a tick of S')
    assert not isinstance(general, str)
    assert_same(node, general)


def _bad(kind, positions, quats):
    """Spoil a good input in one way -> (positions, quats, frame)."""
    positions, quats, frame = positions.copy(), quats.copy(), ''
    if kind == 'zero quaternion':
        quats[4] = 0.0
    elif kind == 'NaN position':
        positions[3, 1] = np.nan
    elif kind == 'huge position':
        positions[2, 0] = 2e9
    elif kind == 'infinite quaternion':
        quats[6, 2] = np.inf
    elif kind == 'repeated waypoint':
        positions[5], quats[5] = positions[4], quats[4]
    elif kind == 'norm 1.01':
        quats[2] *= 1.01
    elif kind == 'norm off by 1e-5 (normalised, with a warning)':
        quats[2] *= 1.0 + 1e-5
    elif kind == 'another frame':
        frame = 'elsewhere'
    elif kind == 'one waypoint':
        positions, quats = positions[:1], quats[:1]
    elif kind == 'no waypoints':
        positions, quats = positions[:0], quats[:0]
    elif kind == 'the signs alternate':
        quats[1::2] *= -1.0
    return positions, quats, frame


BAD = ('zero quaternion', 'NaN position', 'huge position', 'infinite quaternion',
       'repeated waypoint', 'norm 1.01', 'norm off by 1e-5 (normalised, with a warning)',
       'another frame', 'one waypoint', 'no waypoints', 'the signs alternate')


@needs_kernels
@pytest.mark.parametrize('kind', BAD)
@pytest.mark.parametrize('served', [False, True])
def test_bad_inputs_are_refused_or_planned_as_before(kind, served, monkeypatch):
    replanner = _replanner()
    basis = _basis(served)
    positions, quats, frame = _bad(kind, *_motion(np.random.default_rng(9), 12))
    data = serialize_message(messages.pose_array_message(frame, positions, quats))
    taken, node, general = _both(replanner, data, basis, monkeypatch)
    assert_same(node, general)
    if kind == 'the signs alternate':       # a good input: shortest_path aligns them
        assert taken and not isinstance(node, str)
    else:
        assert not taken
    if kind.startswith('norm off'):
        assert 'normalised to 1' in node[1]


@needs_kernels
@pytest.mark.parametrize('parameters, why', [
    ({'max_waypoints': 10}, 'more waypoints than max_waypoints'),
    ({'max_knot_time': 5.0}, 'beyond max_knot_time'),
    ({'waypoint_times': tuple(0.5 * k * k + k for k in range(12))}, 'waypoint_times'),
    ({'shortest_path': False}, None),
    ({'segment_duration': 0.05}, None),
    ({'position_path': 'line'}, 'another position path'),
    ({'orientation_method': 'slerp'}, 'another orientation'),
    ({'limits.max_angular_velocity': 0.5}, 'limits'),
    ({'speed_scaling': 0.5}, None),         # the node's factor, not the basis' schedule here
])
def test_the_parameters_plan_the_same(parameters, why, monkeypatch):
    replanner = _replanner(**parameters)
    basis = _basis(True)
    positions, quats = _motion(np.random.default_rng(11), 12)
    taken, node, general = _both(replanner, _data(positions, quats), basis, monkeypatch)
    assert_same(node, general)
    assert taken == (why is None)


@needs_kernels
def test_a_stamp_too_far_ahead_and_a_state_not_sampled_go_the_general_way(monkeypatch):
    replanner = _replanner(max_start_delay=1.0)
    positions, quats = _motion(np.random.default_rng(13), 6)
    taken, node, general = _both(replanner, _data(positions, quats, NOW_NS + 2_000_000_000),
                                 _basis(), monkeypatch)
    assert not taken and 'max_start_delay' in node
    assert_same(node, general)
    # The served plan not sampled at the switch (its block is elsewhere): the general path
    # samples the state there.
    taken, node, general = _both(replanner, _data(positions, quats),
                                 _basis(refilled=False), monkeypatch)
    assert not taken
    assert_same(node, general)


@needs_kernels
def test_a_scaled_schedule_goes_the_general_way(monkeypatch):
    replanner = _replanner()
    basis = _basis()
    scaled = Basis(basis.served, basis.grid, basis.next_tick_ns, basis.switches,
                   SpeedSchedule.start(0.5, 0))
    positions, quats = _motion(np.random.default_rng(17), 6)
    taken, node, general = _both(replanner, _data(positions, quats), scaled, monkeypatch)
    assert not taken
    assert_same(node, general)


@needs_kernels
@pytest.mark.parametrize('seed', range(24))
def test_random_inputs_plan_the_same(seed, monkeypatch):
    rng = np.random.default_rng(100 + seed)
    replanner = _replanner(segment_duration=float(rng.choice([0.01, 0.2, 1.0, 3.0])),
                           replan=str(rng.choice(['continuous', 'restart'])))
    basis = _basis(served=bool(rng.random() < 0.8))
    n = int(rng.integers(2, 60))
    positions, quats = _motion(rng, n, step=float(rng.choice([0.05, 0.5, 1.5])))
    if rng.random() < 0.3:          # rough: any signs, any norms near 1
        quats = quats * rng.choice([-1.0, 1.0], (n, 1)) * (1.0 + rng.normal(0.0, 1e-7, (n, 1)))
    stamp = int(rng.choice([0, NEXT_TICK_NS + int(rng.integers(-10**9, 10**9))]))
    taken, node, general = _both(replanner, _data(positions, quats, stamp), basis, monkeypatch)
    assert_same(node, general)
    # Only a continued plan from between two ticks goes the general way (the state there).
    between = (basis.served is not None and replanner._parameters.config.replan == 'continuous'
               and 0 < stamp - NEXT_TICK_NS < PERIOD_NS)
    assert taken != between


def test_without_the_extension_there_is_no_direct_path(monkeypatch):
    monkeypatch.setattr(kernels, 'COMPILED', None)
    replanner = _replanner()
    positions, quats = _motion(np.random.default_rng(19), 6)
    data = _data(positions, quats)
    origin = Origin(NOW_NS, NEXT_TICK_NS, None, 0, 0, data)
    assert direct.plan(replanner._parameters.config, 'waypoints', data, NOW_NS,
                       _basis(served=False), origin) is None


@needs_kernels
@pytest.mark.parametrize('frame', ['', 'a', 'ab', 'abc', 'abcd', 'world', 'base_link_01', 'é'])
@pytest.mark.parametrize('n', [0, 1, 3])
def test_the_compiled_header_reads_as_the_python_reader(frame, n):
    positions, quats = _motion(np.random.default_rng(23), n) if n else (np.empty((0, 3)),
                                                                        np.empty((0, 4)))
    data = serialize_message(messages.pose_array_message(frame, positions, quats, 1234567890123))
    for cut in range(len(data) + 1):
        part = data[:cut]
        header = kernels.pose_array_header(part)
        try:
            cdr = messages._Cdr(part)
            stamp, frame_id = cdr.header()
            count = cdr.uint32()
        except (messages._Cdr.Unsupported, PlanningError):
            assert header is None, cut
            continue
        assert header is not None, cut
        text = part[header.frame_start:header.frame_start + header.frame_length]
        assert (header.stamp_ns, text.decode('utf-8', 'replace'), header.count) == (
            stamp, frame_id, count)
        assert messages.input_extent(part) == messages.InputExtent(cut, count)
        if cut == len(data):
            assert header.offset + 56 * n == len(data)
            if n:
                assert cdr.doubles(7 * n).tobytes() == part[header.offset:]


def _big_endian(data):
    """Return the same PoseArray as big-endian CDR bytes (every number's bytes turned)."""
    header = kernels.pose_array_header(data)
    count_at = header.frame_start + header.frame_length + 1     # after the frame's NUL
    count_at += -(count_at - 4) % 4
    out = bytearray(data)
    out[1] = 0
    for at in (4, 8, 12, count_at):
        out[at:at + 4] = data[at:at + 4][::-1]
    for at in range(header.offset, header.offset + 56 * header.count, 8):
        out[at:at + 8] = data[at:at + 8][::-1]
    return bytes(out)


@needs_kernels
@pytest.mark.parametrize('frame', ['world', 'ab'])     # no padding before the poses, and some
def test_big_endian_bytes_go_the_general_way(frame, monkeypatch):
    positions, quats = _motion(np.random.default_rng(29), 7)
    data = _big_endian(_data(positions, quats, frame=frame))
    assert kernels.pose_array_header(data) is None
    waypoints = messages.read_pose_array(data)      # the reader takes either byte order
    assert np.array_equal(waypoints.positions, positions) and waypoints.frame_id == frame
    replanner = _replanner(frame_id=frame)
    taken, node, general = _both(replanner, data, _basis(), monkeypatch)
    assert not taken and not isinstance(node, str)
    assert_same(node, general)


#: name -> (basis overrides, parameters, stamp of waypoint 0 relative to S, ns, or None: zero)
EDGES = {
    'served plan past its end (its final row)': ({'waypoints': 2}, {}, None),
    'past its end, waypoint 0 later': ({'waypoints': 2}, {}, 400_000_000),
    '250 Hz, replaced': ({'period_ns': 4_000_000}, {'rate_hz': 250.0}, None),
    '250 Hz, waypoint 0 one period on': ({'period_ns': 4_000_000}, {'rate_hz': 250.0},
                                         4_000_000),
    'the planner frame named': ({}, {'frame': 'world'}, None),
    'a longer planner frame': ({}, {'frame': 'base_link_of_a_long_name', 'frame_id':
                                    'base_link_of_a_long_name'}, None),
    'stamp exactly S': ({}, {}, 0),
    'stamp 1 ns before S': ({}, {}, -1),
    'stamp one period less 1 ns after S': ({}, {}, PERIOD_NS - 1),
    'stamp exactly one period after S': ({}, {}, PERIOD_NS),
    'a negative stamp': ({}, {}, -NEXT_TICK_NS - 5_000_000_000),
}


@needs_kernels
@pytest.mark.parametrize('name', EDGES)
def test_edge_cases_plan_the_same(name, monkeypatch):
    overrides, parameters, lead = EDGES[name]
    parameters = dict(parameters)
    frame = parameters.pop('frame', '')
    basis = _basis(**overrides)
    replanner = _replanner(**{'rate_hz': NS / basis.grid.period_ns, **parameters})
    stamp = 0 if lead is None else basis.next_tick_ns + lead
    positions, quats = _motion(np.random.default_rng(37), 10)
    taken, node, general = _both(replanner, _data(positions, quats, stamp, frame), basis,
                                 monkeypatch)
    assert_same(node, general)
    within = lead is not None and 0 < lead < basis.grid.period_ns
    assert taken != within
    if name.startswith('served plan past'):
        assert basis.next_tick_ns > basis.served.end_ns    # its final row is the state


@needs_kernels
@pytest.mark.parametrize('step, planned', [(1.0, True), (0.3, False)])
def test_the_norm_guard_refines_or_refuses_as_before(step, planned, monkeypatch):
    """shortest_path false, a quaternion's sign turned: segments that the guard must refine."""
    replanner = _replanner(shortest_path=False)
    rotations = np.zeros((6, 3))
    rotations[:, 2] = step * np.arange(6)
    quats = quat.from_rotvec(rotations)
    quats[3] *= -1.0
    data = _data(np.zeros((6, 3)) + np.arange(6)[:, None], quats)
    header = kernels.pose_array_header(data)
    solved = kernels.pose_plan(data, header, 1.0, None, None, CHECK_BOUNDS, False,
                               DEFAULT_MIN_NORM, NORM_RESOLUTION, 0, PERIOD_NS, 8)
    assert len(solved.solve.suspects) > 0         # this input has work for the guard
    taken, node, general = _both(replanner, data, _basis(served=False), monkeypatch)
    assert taken                                # planned, or refused by the guard itself
    assert isinstance(general, str) != planned
    if planned:                                 # refined before the hand-over: not deferred
        assert isinstance(node[0]._trajectory, PoseTrajectory)
    assert_same(node, general)


@needs_kernels
def test_the_node_s_pose_array_topic_takes_the_direct_path(monkeypatch):
    """The node's own InputTopic of PoseArrays (its kind from the subscription's type)."""
    from geometry_msgs.msg import PoseArray
    from orientation_planner.ros.inputs import InputTopic
    replanner = _replanner()
    replanner._inputs['waypoints'] = InputTopic(SimpleNamespace(msg_type=PoseArray),
                                                messages.read_pose_array)
    taken, node, general = _both(replanner, _data(*_motion(np.random.default_rng(31), 9)),
                                 _basis(), monkeypatch)
    assert taken
    assert_same(node, general)


@needs_kernels
@pytest.mark.parametrize('mode', ['continuous', 'restart'])
def test_arrays_allocated_ahead_are_used_once_and_plan_the_same(mode, monkeypatch):
    """Replanner.prepare after a plan: the next input as large fills them, the plan before kept."""
    replanner, basis, rng = _replanner(replan=mode), _basis(), np.random.default_rng(41)
    first, _ = replanner.plan('waypoints', _data(*_motion(rng, 30)), NOW_NS, basis)
    kept = _bits(first.block.rows.array), _bits(first.trajectory._knot_times)
    replanner.prepare()
    buffers = replanner._buffers
    assert buffers is not None and buffers.knots == 30
    data = _data(*_motion(rng, 30))
    taken, node, general = _both(replanner, data, basis, monkeypatch)
    assert taken
    second = node[0]
    assert np.shares_memory(second.trajectory._knot_times, buffers.times)    # filled
    assert np.shares_memory(second.block.rows.array, buffers.rows)
    assert np.shares_memory(second.previous.position, buffers.start) == (mode == 'continuous')
    assert replanner._buffers is None                               # used once
    assert (_bits(first.block.rows.array), _bits(first.trajectory._knot_times)) == kept
    assert_same(node, general)


@needs_kernels
@pytest.mark.parametrize('served', [False, True])
def test_the_trajectory_is_built_after_the_hand_over_once(served, monkeypatch):
    """A direct plan is handed over with a DeferredTrajectory of its duration, built once."""
    replanner, basis = _replanner(), _basis(served=served)
    plan, _ = replanner.plan('waypoints', _data(*_motion(np.random.default_rng(47), 12)),
                             NOW_NS, basis)
    deferred = plan._trajectory
    assert isinstance(deferred, DeferredTrajectory)
    builds = []

    def build():
        builds.append(deferred.build())
        return builds[-1]
    plan._trajectory = DeferredTrajectory(deferred.duration, build)
    trajectory = plan.trajectory
    assert plan.trajectory is trajectory and builds == [trajectory]       # built once
    assert isinstance(trajectory, PoseTrajectory)
    assert trajectory.duration == deferred.duration
    assert plan.end_ns == plan.start_ns + round(trajectory.duration * NS)
    assert trajectory._start_rate == (1.0 if served else None)        # the served plan moves


@needs_kernels
@pytest.mark.parametrize('built', [False, True])
def test_the_tick_thread_leaves_a_deferred_trajectory_to_the_executor_a_few_ticks(built):
    """Plan.refill after the switch: it waits for the build while more than 5 rows are left."""
    replanner, basis = _replanner(), _basis()
    plan, _ = replanner.plan('waypoints', _data(*_motion(np.random.default_rng(61), 20)),
                             NOW_NS, basis)
    grid, schedule, first = basis.grid, basis.schedule, plan.block.first
    assert len(plan.block.rows) == FIRST_BLOCK
    if built:                                               # the executor came first
        assert isinstance(plan.trajectory, PoseTrajectory)
    waits = [] if built else [1, 2]                         # 7 and 6 rows left
    for j in waits:
        assert not plan.refill(grid, first + j, schedule)
        assert isinstance(plan._trajectory, DeferredTrajectory) and plan.block.first == first
    j = first + FIRST_BLOCK - CATCH_UP_TICKS if not built else first + 1
    assert plan.refill(grid, j, schedule)                   # builds it itself if it must
    assert isinstance(plan._trajectory, PoseTrajectory)
    assert (plan.block.first, len(plan.block.rows)) == (j, BLOCK)


@needs_kernels
def test_the_tick_thread_publishes_a_switchs_diagnostics_once_the_trajectory_is_built():
    """PlannerNode._after_tick: not while the served plan is deferred (the executor's work)."""
    from orientation_planner.ros.node import PlannerNode
    plan, _ = _replanner().plan('waypoints', _data(*_motion(np.random.default_rng(67), 9)),
                                NOW_NS, _basis())
    published, due = [], threading.Event()
    due.set()
    node = SimpleNamespace(_ticker=SimpleNamespace(served=plan), _diagnostics_due=due,
                           _publish_diagnostics=lambda wait: published.append(plan.deferred))
    PlannerNode._after_tick(node)
    assert published == [] and plan.deferred
    assert isinstance(plan.trajectory, PoseTrajectory)      # the executor built it
    PlannerNode._after_tick(node)
    assert published == [False]


@needs_kernels
def test_a_plan_shorter_than_a_block_gets_arrays_of_its_own_tick_count(monkeypatch):
    """Two waypoints 2 ms apart at 1 kHz: 4 ticks in the first block, and so in the next set."""
    replanner, basis = _replanner(segment_duration=0.002), _basis(served=False)
    data = _data(*_motion(np.random.default_rng(45), 2))
    first, _ = replanner.plan('waypoints', data, NOW_NS, basis)
    replanner.prepare()
    buffers = replanner._buffers
    assert (buffers.knots, buffers.ticks) == (2, len(first.block.rows.array)) == (2, 4)
    taken, node, general = _both(replanner, data, basis, monkeypatch)
    assert taken and np.shares_memory(node[0].block.rows.array, buffers.rows)
    assert_same(node, general)


class _Ticker:
    """A ticker whose served plan changes under the first ``stale`` offers, then takes one."""

    threaded = False

    def __init__(self, basis, stale):
        self._basis, self._stale, self.offered = basis, stale, []

    def basis(self):
        return self._basis

    def offer(self, plan, basis, late_ok):
        self.offered.append(plan)
        return Offer.STALE if len(self.offered) <= self._stale else Offer.PENDING


@needs_kernels
def test_a_plan_made_again_after_a_stale_offer_has_arrays_of_its_own(monkeypatch):
    """A second attempt of accept: the first took the set allocated ahead, this one allocates."""
    basis, rng = _basis(), np.random.default_rng(49)
    replanner = _replanner()
    replanner._ticker = ticker = _Ticker(basis, stale=1)
    replanner.plan('waypoints', _data(*_motion(rng, 30)), NOW_NS, basis)
    replanner.prepare()
    buffers = replanner._buffers
    data = _data(*_motion(rng, 30))
    plan, note = replanner.accept('waypoints', data, NOW_NS)
    stale, taken = ticker.offered
    assert plan is taken and replanner._buffers is None
    assert np.shares_memory(stale.block.rows.array, buffers.rows)
    assert not np.shares_memory(taken.block.rows.array, buffers.rows)
    _, _, general = _both(replanner, data, basis, monkeypatch)
    assert_same((plan, note), general)


@needs_kernels
def test_arrays_allocated_for_another_size_are_left(monkeypatch):
    """Prepared for 30 waypoints, an input of 31 (or one whose state comes before) is its own."""
    replanner, basis, rng = _replanner(), _basis(), np.random.default_rng(43)
    for stamp in (0, NEXT_TICK_NS + 500_000_000):       # 31 knots either way
        replanner.plan('waypoints', _data(*_motion(rng, 30)), NOW_NS, basis)
        replanner.prepare()
        buffers = replanner._buffers
        data = _data(*_motion(rng, 31 - (stamp != 0)), stamp)
        taken, node, general = _both(replanner, data, basis, monkeypatch)
        assert taken
        assert not np.shares_memory(node[0].trajectory._knot_times, buffers.times)
        assert_same(node, general)


@needs_kernels
def test_the_header_read_when_sized_plans_the_same(monkeypatch):
    """The node passes the header that InputExtent read: the plan is the one read again gives."""
    replanner, basis = _replanner(), _basis()
    data = _data(*_motion(np.random.default_rng(47), 12), NEXT_TICK_NS + 200_000_000)
    extent = messages.input_extent(data)
    assert extent.header == kernels.pose_array_header(data) and extent.poses == 12
    with monkeypatch.context() as patch:           # not read again
        patch.setattr(kernels, 'pose_array_header', None)
        sized = replanner.plan('waypoints', data, NOW_NS, basis, extent.header)
    assert replanner._planned is not None          # by the direct path
    taken, _, general = _both(replanner, data, basis, monkeypatch)
    assert taken
    assert_same(sized, general)


def test_a_plans_buffers_are_views_that_tile_one_block():
    """PlanBuffers: each array a view of ``block``, in the kernel's order, none overlapping."""
    b = kernels.PlanBuffers.allocate(5, 8)
    parts = (b.slopes, b.times, b.points, b.aligned, b.columns, b.bounds, b.scale, b.start,
             b.rows)
    assert [part.shape for part in parts] == [(14,), (5,), (5, 3), (5, 4), (4, 7, 4), (4,), (4,),
                                              (13,), (13, kernels.POSE_ROW)]
    at = 0
    for part in parts:
        assert part.base is b.block and part.flags.c_contiguous
        assert part.__array_interface__['data'][0] == b.block.ctypes.data + 8 * at
        at += part.size
    assert at == b.block.size
    assert all(np.shares_memory(view, b.start) for view in b.state)


@needs_kernels
@pytest.mark.parametrize('wrong', ['block short', 'block long', 'ticks', 'state'])
def test_the_kernel_refuses_arrays_of_other_sizes(wrong):
    """pose_plan checks its buffer's and the state's sizes before it writes: a ValueError."""
    data = _data(*_motion(np.random.default_rng(53), 5))
    header = kernels.pose_array_header(data)
    block = kernels.PlanBuffers.allocate(5, 8).block
    arguments = {'block': block, 'ticks': 8, 'state': None,
                 **{'block short': {'block': block[:-1]}, 'block long': {'ticks': 7},
                    'ticks': {'ticks': -1, 'block': block[:-19 * 9]},
                    'state': {'state': np.zeros(18)}}[wrong]}
    with pytest.raises(ValueError, match='sizes do not match'):
        kernels.COMPILED.pose_plan(
            data, header.offset, header.count, 1.0, np.nan, arguments['state'], *CHECK_BOUNDS,
            True, DEFAULT_MIN_NORM ** 2, NORM_RESOLUTION, 0, PERIOD_NS, arguments['ticks'],
            arguments['block'])
    assert kernels.COMPILED.pose_plan(       # the same call with the right sizes plans
        data, header.offset, header.count, 1.0, np.nan, None, *CHECK_BOUNDS, True,
        DEFAULT_MIN_NORM ** 2, NORM_RESOLUTION, 0, PERIOD_NS, 8, block)[0] == 0


def _another_thread_ran_inside(call, limit_s=30.0):
    """
    Tell whether another Python thread took the GIL while ``call()`` (a kernel) was running.

    The switch interval is made far longer than the test, so the other thread can take the GIL
    only where it is released: ``call()`` runs again and again until that thread has run, or
    for ``limit_s`` at most.
    """
    inside, seen, go = [False], [], threading.Event()

    def other():
        go.wait()
        seen.append(inside[0])
    thread = threading.Thread(target=other)
    thread.start()
    interval = sys.getswitchinterval()
    sys.setswitchinterval(100.0)
    gc.collect()
    gc.disable()            # no finalizer of another test's garbage releases the GIL meanwhile
    try:
        inside[0] = True
        go.set()
        deadline = time.monotonic() + limit_s
        while not seen and time.monotonic() < deadline:
            call()
        inside[0] = False
    finally:
        gc.enable()
        sys.setswitchinterval(interval)
    thread.join()
    return seen == [True]


@needs_kernels
def test_the_replan_and_tick_kernels_let_the_other_thread_run():
    """pose_plan (executor) and pose_block (tick thread) release the GIL for their arithmetic."""
    data = _data(*_motion(np.random.default_rng(59), 1000))
    header = kernels.pose_array_header(data)
    b = kernels.PlanBuffers.allocate(1000, 8)
    compiled = kernels.COMPILED

    def plan():
        return compiled.pose_plan(data, header.offset, header.count, 1.0, np.nan, None,
                                  *CHECK_BOUNDS, True, DEFAULT_MIN_NORM ** 2, NORM_RESOLUTION, 0,
                                  PERIOD_NS, 8, b.block)
    assert plan()[0] == 0                   # planned: pose_block below samples its spline
    rows = np.empty((4096, kernels.POSE_ROW))
    assert _another_thread_ran_inside(plan)
    assert _another_thread_ran_inside(
        lambda: compiled.pose_block(b.times, b.columns, False, 0, PERIOD_NS, rows))
    # the control: a kernel that holds the GIL lets the other thread run only after the loop
    assert not _another_thread_ran_inside(lambda: compiled.row_figures(rows, 0), limit_s=1.0)
