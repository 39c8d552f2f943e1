"""The planner node over real DDS on loopback: timing, the paper's helix, replanning, bad input."""

import ast
from dataclasses import dataclass
import math
import os
from pathlib import Path as FilePath
import re
import resource
import signal
import subprocess
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import AccelStamped, PoseArray, PoseStamped, TwistStamped
from mcap.reader import make_reader
from nav_msgs.msg import Path
import numpy as np
from orientation_planner.ros import messages
from orientation_planner.core import quaternion as quat
from orientation_planner.core.config import DEFAULTS
from orientation_planner.errors import PlanningError
from orientation_planner.bag.reader import read_log
from orientation_planner.ros.node import (FRAMES, LATCHED, PATH_POSES, PlannerNode,
                                          reuse_large_blocks)
from orientation_planner.ros.send import send_waypoint_file
from orientation_planner.core.waypoints import (build_trajectory, load_waypoint_file, PlanOptions,
                                                validate_request, WaypointRequest)
import pytest
from rclpy.exceptions import InvalidParameterValueException
from rclpy.impl.rcutils_logger import RcutilsLogger
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from rclpy.serialization import serialize_message
from ros_fixtures import (common_span, diagnostics_of, header_stamps, missed_ticks,
                          planner_command, RELIABLE, wait_until)
from visualization_msgs.msg import Marker, MarkerArray
import yaml

pytestmark = pytest.mark.ros

NS = messages.NS
REPOSITORY = FilePath(__file__).resolve().parent.parent
HELIX = REPOSITORY / 'config' / 'paper_helix.yaml'
PARAMS_FILE = REPOSITORY / 'config' / 'planner.yaml'
POSITIONS = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0], [0.5, 0.4, 0.2]])
ORIENTATIONS = quat.from_rotvec([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [0.1, 0.6, 1.0]])
OTHER_POSITIONS = np.array([[0.2, -0.1, 0.1], [0.0, -0.4, 0.3], [-0.3, -0.2, 0.0]])
OTHER_ORIENTATIONS = quat.from_rotvec([[0.4, 0.1, -0.3], [-0.5, 0.2, 0.2], [0.0, -0.7, 0.4]])
# A plan A that is still moving seconds on (4 s at segment_duration 0.4, about 0.8 m/s after
# its first 0.2 s): an input sent during it arrives while it moves, however loaded the host.
_TURNS = np.arange(11)
LONG_POSITIONS = np.column_stack([0.3 * np.cos(_TURNS * np.pi / 3) - 0.3,
                                  0.3 * np.sin(_TURNS * np.pi / 3), 0.02 * _TURNS])
LONG_ORIENTATIONS = quat.from_rotvec(np.outer(_TURNS, [0.1, -0.05, 0.15]))
_ns = messages.seconds_ns                   # a diagnostics time -> exact ns


def _pose_array(positions=POSITIONS, orientations=ORIENTATIONS, frame='', stamp_ns=0):
    return messages.pose_array_message(frame, positions, orientations, stamp_ns)


def _path(stamps_ns, positions=POSITIONS, orientations=ORIENTATIONS, frame='', pose_frame=''):
    return messages.path_message(frame, 0, messages.stamped_poses(
        pose_frame, stamps_ns, positions, orientations))


def _poses(log):
    """Stamps (n,), positions (n, 3), orientations (n, 4) wxyz of a PoseStamped log."""
    waypoints = messages.read_path(Path(poses=[msg for _, msg in log]))
    return waypoints.pose_stamps_ns, waypoints.positions, waypoints.orientations


def _vectors(log, field):
    """(linear, angular) arrays (n, 3) of a TwistStamped or AccelStamped log."""
    values = [getattr(msg, field) for _, msg in log]
    return tuple(np.array([[v.x, v.y, v.z] for v in (getattr(value, part) for value in values)])
                 for part in ('linear', 'angular'))


def _angle(a, b):
    """Rotation angles between orientations a and b (..., 4) wxyz, rad."""
    relative = quat.multiply(quat.conjugate(a), b)
    return 2.0 * np.arctan2(np.linalg.norm(relative[..., 1:], axis=-1), np.abs(relative[..., 0]))


def _diagnostics(log, planner, **expected):
    """Wait for diagnostics of ``planner`` whose values contain ``expected``; return them."""
    def matching():
        values = diagnostics_of(log, planner)
        if values and all(key in values and (value(values[key]) if callable(value)
                                             else values[key] == value)
                          for key, value in expected.items()):
            return values
        return None
    values = wait_until(matching, timeout=30.0)
    assert values, f'no diagnostics with {expected}; last: {diagnostics_of(log, planner)}'
    return values


def _ok_unless_ticks_were_missed(values):
    """Diagnostics at OK, or at WARN for ticks missed lately (a loaded machine) and that alone."""
    if values['level'] == DiagnosticStatus.OK:
        return values['message'] == values['state']
    missed = values.get('ticks_missed_recently')
    return (values['level'] == DiagnosticStatus.WARN and missed is not None and re.fullmatch(
        rf'{values["state"]}; {missed} ticks missed in the last [0-9.]+ s', values['message']))


def _listen_outputs(probe):
    return (probe.listen(PoseStamped, 'pose'), probe.listen(TwistStamped, 'twist'),
            probe.listen(AccelStamped, 'accel'), probe.listen(DiagnosticArray, '/diagnostics'))


def _trajectory(positions=POSITIONS, orientations=ORIENTATIONS, segment=1.0, **options):
    times = segment * np.arange(len(positions))
    return build_trajectory(validate_request(WaypointRequest(
        times, orientations, positions, options=PlanOptions(**options))))


def test_nothing_before_a_plan_then_rate_and_stamps(ros):
    planner = ros.planner('/rate', rate_hz=200.0, segment_duration=0.3)
    probe = ros.probe('/rate')
    poses, twists, accels, _ = _listen_outputs(probe)
    time.sleep(0.3)
    assert not (poses or twists or accels)
    probe.publish('waypoints', _pose_array())
    assert wait_until(lambda: len(accels) >= 200)
    poses, twists, accels = common_span(poses, twists, accels)
    stamps = header_stamps(poses)
    assert stamps == header_stamps(twists) == header_stamps(accels)     # none lost
    assert len(stamps) >= 150
    # On the grid, and every tick absent from what the probe got is one the node counted missed
    # (the rate itself is bench/bench_node.py's: it depends on the host).
    assert missed_ticks(stamps, NS // 200) <= planner._counts.ticks_missed
    assert planner.count_subscribers('pose') == 1


def test_paper_helix_end_to_end(ros):
    request = load_waypoint_file(HELIX)
    helix = request.options.helix
    planner = ros.planner('/helix', rate_hz=200.0, position_path='helix',
                          helix__center=list(map(float, helix.center)),
                          helix__radius=helix.radius, helix__angular_rate=helix.angular_rate,
                          helix__climb_rate=helix.climb_rate)
    probe = ros.probe('/helix')
    poses, twists, _, diagnostics = _listen_outputs(probe)
    assert send_waypoint_file(HELIX, '/helix/waypoint_path', timeout=10.0) == 5
    assert wait_until(lambda: poses and header_stamps(poses)[-1] - header_stamps(poses)[0]
                      >= 2.2 * NS)
    values = _diagnostics(diagnostics, planner, state='holding')
    stamps, p, q = _poses(poses)
    start = _ns(values['plan_start'])
    t = (stamps - start) / NS
    absent = 0                              # knots whose tick the node missed (a loaded host)
    for knot_time, waypoint in zip(request.times, request.orientations):
        at = np.flatnonzero(stamps == start + round(knot_time * NS))
        if len(at) == 0:
            absent += 1
            continue
        assert _angle(q[at[0]], waypoint) < 1e-6
        angle = helix.angular_rate * knot_time
        np.testing.assert_allclose(p[at[0]], [0.5 * math.cos(angle), 0.5 * math.sin(angle),
                                              0.2 * knot_time], atol=1e-9)
    assert absent <= planner._counts.ticks_missed and absent < len(request.times)
    assert missed_ticks(stamps, NS // 200) <= planner._counts.ticks_missed
    by_stamp = {s: k for k, s in enumerate(header_stamps(twists))}
    v, omega = (column[[by_stamp[s] for s in stamps]] for column in _vectors(twists, 'twist'))
    inner = np.flatnonzero((t[1:-1] > 0) & (t[1:-1] < 2.0) & (np.diff(stamps, 2) == 0)) + 1
    h = (t[inner + 1] - t[inner - 1])[:, None]
    q_dot = (q[inner + 1] - q[inner - 1]) / h
    omega_fd = quat.omega_from_rate(q[inner], q_dot)
    peak = np.linalg.norm(omega, axis=1).max()
    assert np.abs(omega_fd - omega[inner]).max() < 0.01 * peak
    v_fd = (p[inner + 1] - p[inner - 1]) / h
    assert np.abs(v_fd - v[inner]).max() < 0.01 * np.linalg.norm(v, axis=1).max()
    assert np.all(omega[t > 2.0] == 0.0) and np.all(v[t > 2.0] == 0.0)

    assert _ok_unless_ticks_were_missed(values)
    assert float(values['plan_duration']) == 2.0 and float(values['time_scale']) == 1.0
    # max_omega is the plan's own peak (1000 samples and every tick sampled); the ticks that
    # went out reach it within 1 % unless the node missed the ones near it (a loaded host).
    planned = build_trajectory(request).sample(np.linspace(0.0, 2.0, 1000))
    assert float(values['max_omega']) == pytest.approx(
        np.linalg.norm(planned.omega, axis=1).max(), rel=1e-3)
    assert peak <= float(values['max_omega']) * (1.0 + 1e-9)
    if planner._counts.ticks_missed == 0:
        assert float(values['max_omega']) == pytest.approx(peak, rel=0.01)
    assert values['plan_waypoints'] == '5' and values['plan_source'] == '/helix/waypoint_path'
    assert 0.0 < float(values['planning_ms']) < math.inf    # receipt to hand-over (the host's)
    # It starts at the first tick not yet out when its input came: on the grid; and on a loaded
    # host, where the tick thread runs late, that tick's stamp may lie before the receipt.
    grid = planner._ticker.grid
    assert (start - grid.epoch_ns) % grid.period_ns == 0
    assert _ns(values['plan_received']) > 0

    late = ros.probe('/helix')              # transient local: a late subscriber gets the plan
    paths, markers = late.listen(Path, 'planned_path', LATCHED), late.listen(
        MarkerArray, 'markers', LATCHED)
    assert wait_until(lambda: paths and markers)
    path = paths[-1][1]
    path_stamps, path_p, path_q = _poses([(0, pose) for pose in path.poses])
    assert len(path.poses) == PATH_POSES and path.header.frame_id == 'world'
    assert path_stamps[0] == start and path_stamps[-1] == start + 2 * NS
    assert _angle(path_q[-1], request.orientations[-1]) < 1e-6
    # The path's poses are the published ones at the ticks both have: the start (its first
    # pose) unless that tick was missed.
    _, in_path, in_ticks = np.intersect1d(path_stamps, stamps, return_indices=True)
    assert 0 in in_path or planner._counts.ticks_missed > 0
    np.testing.assert_allclose(path_p[in_path], p[in_ticks], atol=1e-12)
    axes = [m for m in markers[-1][1].markers if m.ns == 'frames']
    knots = [m for m in markers[-1][1].markers if m.ns == 'waypoints']
    assert [m.type for m in axes] == [Marker.LINE_LIST] * 3
    assert all(len(m.points) == 2 * FRAMES for m in axes)
    assert len(knots) == 1 and len(knots[0].points) == 5
    assert knots[0].points[2].x == pytest.approx(-0.5) and knots[0].points[2].z == (
        pytest.approx(0.2))


def _last_tick(planner):
    """Return the stamp of the last tick the planner's tick thread published or skipped, ns."""
    ticker = planner._ticker
    with ticker._lock:
        return ticker._grid.stamp(ticker._tick)


def _on_grid(planner, stamp):
    """Tell whether ``stamp`` (ns) is a tick of the planner's grid."""
    grid = planner._ticker.grid
    return (stamp - grid.epoch_ns) % grid.period_ns == 0


def test_pose_array_timing_rules(ros, capfd):
    planner = ros.planner('/timing', rate_hz=100.0, segment_duration=0.25,
                          waypoint_times=[0.0, 0.2, 0.5])
    probe = ros.probe('/timing')
    poses, _, _, diagnostics = _listen_outputs(probe)
    probe.publish('waypoints', _pose_array())                  # waypoint_times match
    values = _diagnostics(diagnostics, planner, plan_waypoints='3', plan_duration='0.5')
    start = _ns(values['plan_start'])
    assert wait_until(lambda: poses and header_stamps(poses)[-1] > start + NS // 2, timeout=30.0)
    stamps, p, q = _poses(poses)
    missed = planner._counts.ticks_missed   # nothing before the plan: it starts at its first
    assert stamps[0] >= start and (stamps[0] - start) // (NS // 100) <= missed     # tick
    for k, knot_time in ((1, 0.2), (2, 0.5)):   # at each knot's tick, unless it was missed
        at = np.flatnonzero(stamps == start + round(knot_time * NS))
        assert len(at) == 1 or missed > 0
        if len(at):
            np.testing.assert_allclose(p[at[0]], POSITIONS[k], atol=1e-9)
            assert _angle(q[at[0]], ORIENTATIONS[k]) < 1e-9

    four = np.vstack([POSITIONS, [[0.0, 0.5, 0.5]]])          # 4 poses: segment_duration
    probe.publish('waypoints', _pose_array(four, np.vstack([ORIENTATIONS, ORIENTATIONS[:1]])))
    _diagnostics(diagnostics, planner, plan_waypoints='4', plan_duration='0.75')

    requested = probe.now_ns() + 5 * NS         # a start in the future (seconds: still so
    probe.publish('waypoints', _pose_array(stamp_ns=requested))     # when planned late)...
    values = _diagnostics(diagnostics, planner, inputs_accepted='3')
    start = _ns(values['plan_start'])       # ... with a plan served: it sets off now, towards
    assert start < requested                # waypoint 0 at its stamp (test_future_start.py)
    assert float(values['plan_duration']) == pytest.approx((requested - start) / NS + 0.5,
                                                           abs=1e-8)

    sent = _last_tick(planner)                                  # a start in the past: now
    probe.publish('waypoints', _pose_array(OTHER_POSITIONS, stamp_ns=sent - 5 * NS))
    values = _diagnostics(diagnostics, planner, inputs_accepted='4')
    start = _ns(values['plan_start'])       # now, not 5 s ago: after the last tick out then
    assert start > sent and _on_grid(planner, start)
    assert 'in the past: starting now' in capfd.readouterr().err


def test_path_timing_rules(ros):
    planner = ros.planner('/path', rate_hz=100.0)
    probe = ros.probe('/path')
    _, _, _, diagnostics = _listen_outputs(probe)
    first = probe.now_ns() + 5 * NS          # absolute stamps, seconds ahead: still in the
    probe.publish('waypoint_path', _path(first + np.array([0, 200, 500]) * 1_000_000))
    _diagnostics(diagnostics, planner, plan_start=messages.seconds_text(first),    # future
                 plan_duration='0.5', plan_waypoints='3')           # when planned late
    sent = _last_tick(planner)                                 # relative stamps: on receipt,
    probe.publish('waypoint_path', _path(np.array([0, 300, 400]) * 1_000_000))
    assert wait_until(lambda: planner._counts.inputs_accepted == 2, timeout=30.0)
    taken = _last_tick(planner)             # at the first tick still to go out when planned
    values = _diagnostics(diagnostics, planner, plan_duration='0.4')
    start = _ns(values['plan_start'])
    assert sent < start <= taken + NS // 100 and _on_grid(planner, start)


@dataclass(slots=True)
class _Switch:
    """A _switch_run: B's diagnostics, the switch instant and A's start (ns), the logs."""

    planner: PlannerNode
    values: dict
    switch_ns: int
    a_start_ns: int
    logs: tuple


def _switch_run(ros, namespace, **parameters):
    """Plan A (LONG_POSITIONS, 4 s), then plan B (0.8 s) early in A's motion -> _Switch."""
    planner = ros.planner(namespace, rate_hz=200.0, segment_duration=0.4, **parameters)
    probe = ros.probe(namespace)
    logs = _listen_outputs(probe)
    poses, diagnostics = logs[0], logs[3]
    probe.publish('waypoints', _pose_array(LONG_POSITIONS, LONG_ORIENTATIONS))
    assert wait_until(lambda: len(poses) >= 70, timeout=30.0)     # 0.35 s into A's 4 s
    a_start = planner._ticker.served.start_ns
    probe.publish('waypoints', _pose_array(OTHER_POSITIONS, OTHER_ORIENTATIONS))
    values = _diagnostics(diagnostics, planner, replans='1', continuity_omega=lambda _: True)
    switch = _ns(values['switch_instant'])
    assert wait_until(lambda: header_stamps(poses)[-1] > switch + 9 * NS // 10,   # B: 0.8 s
                      timeout=30.0)
    return _Switch(planner, values, switch, a_start, logs)


def test_continuous_replanning_has_no_jump(ros):
    run = _switch_run(ros, '/continuous')
    values, switch, (poses, twists, accels, _) = run.values, run.switch_ns, run.logs
    for key in ('position', 'velocity'):
        assert float(values[f'continuity_{key}']) < 1e-9
    for key in ('orientation', 'omega'):
        assert float(values[f'continuity_{key}']) < 1e-6
    poses, twists, accels = common_span(poses, twists, accels)
    stamps, p, q = _poses(poses)
    assert header_stamps(twists) == header_stamps(accels) == list(stamps)     # none lost
    v, omega = _vectors(twists, 'twist')
    a, alpha = _vectors(accels, 'accel')
    dt = np.diff(stamps)[:, None] / NS

    def bound(rate):                    # one tick of motion, at the larger of the two samples
        speed = np.linalg.norm(rate, axis=1)
        return 1.5 * np.maximum(speed[1:], speed[:-1]) * dt[:, 0] + 1e-9

    assert np.all(np.linalg.norm(np.diff(p, axis=0), axis=1) <= bound(v))
    assert np.all(_angle(q[1:], q[:-1]) <= bound(omega) + 1e-6)
    assert np.all(np.linalg.norm(np.diff(v, axis=0), axis=1) <= bound(a))
    assert np.all(np.linalg.norm(np.diff(omega, axis=0), axis=1) <= bound(alpha))
    i = int(np.argmax(stamps >= switch))                      # the first tick of plan B
    assert np.linalg.norm(v[i]) > 0.1                          # it switched while moving
    np.testing.assert_allclose(p[-1], OTHER_POSITIONS[-1], atol=1e-9)


def test_a_continuing_plan_that_keeps_missing_its_start_starts_late_and_says_so(ros):
    # Planning that outlasts its lead three times: each planning returns only once the tick
    # thread has published the tick ten periods past the plan's start, so on any host the
    # start went out while it was planned. The third is taken: it starts at the first tick
    # still to go out, and its continuity reports the jump.
    period = NS // 200
    planner = ros.planner('/late', rate_hz=200.0, segment_duration=0.4)
    probe = ros.probe('/late')
    poses, _, _, diagnostics = _listen_outputs(probe)
    probe.publish('waypoints', _pose_array(LONG_POSITIONS, LONG_ORIENTATIONS))
    assert wait_until(lambda: len(poses) >= 20, timeout=30.0)
    ticker, counts = planner._ticker, planner._counts
    plan_a = ticker.served
    plan_input, planned = planner._replanner.plan, []

    def slow(*args):        # in the executor: the ticks go on from their own thread meanwhile
        plan, note = plan_input(*args)
        planned.append((plan.start_ns, wait_until(
            lambda: _last_tick(planner) >= plan.start_ns + 10 * period, timeout=30.0)))
        return plan, note
    planner._replanner.plan = slow
    probe.publish('waypoints', _pose_array(OTHER_POSITIONS, OTHER_ORIENTATIONS))
    values = _diagnostics(diagnostics, planner, replans='1', continuity_position=lambda _: True)
    assert [gone for _, gone in planned] == [True] * 3, planned     # planned three times
    late, grid = ticker.served, ticker.grid
    assert late.start_ns > planned[-1][0] + 10 * period              # after its start went out
    assert late.start_ns % grid.period_ns == grid.epoch_ns % grid.period_ns     # on the grid
    # The jump is reported, not hidden: plan A's motion from the planned start to the late one.
    jump = np.linalg.norm(plan_a.state(grid, late.start_ns, ticker.schedule).position -
                          plan_a.state(grid, planned[-1][0], ticker.schedule).position)
    assert float(values['continuity_position']) == pytest.approx(jump, rel=1e-6)
    assert jump > 0.01
    assert missed_ticks(header_stamps(poses), period) <= counts.ticks_missed


def test_restart_replanning_starts_at_the_first_waypoint(ros):
    run = _switch_run(ros, '/restart', replan='restart')
    values, switch, poses = run.values, run.switch_ns, run.logs[0]
    stamps, p, q = _poses(poses)
    # Plan B's clock starts at the switch instant, from its first waypoint. Its first tick is
    # the first one at or after the instant not yet published: planning runs beside the tick
    # thread, so the tick at the instant itself may have gone out with plan A.
    after = stamps > switch
    plan_a = _trajectory(LONG_POSITIONS, LONG_ORIENTATIONS, 0.4).sample(
        [(switch - run.a_start_ns) / NS])
    plan_b = _trajectory(OTHER_POSITIONS, OTHER_ORIENTATIONS, 0.4)
    sample = plan_b.sample((stamps[after] - switch) / NS)
    np.testing.assert_allclose(p[after], sample.p, atol=1e-12)
    np.testing.assert_allclose(q[after], sample.q, atol=1e-12)
    at_switch = p[stamps == switch]         # absent only if the node missed that tick
    assert len(at_switch) == 1 or run.planner._counts.ticks_missed > 0
    assert all(np.allclose(pose, plan_a.p[0], atol=1e-12) or
               np.allclose(pose, OTHER_POSITIONS[0], atol=1e-12) for pose in at_switch)
    assert float(values['continuity_position']) == pytest.approx(
        np.linalg.norm(OTHER_POSITIONS[0] - plan_a.p[0]), rel=1e-6)
    assert values['replan'] == 'restart'


def test_parameters_change_at_run_time_and_bad_values_are_refused(ros):
    planner = ros.planner('/params', rate_hz=100.0, initial_pose=[0.0] * 6 + [1.0],
                          segment_duration=0.5)
    probe = ros.probe('/params')
    poses = probe.listen(PoseStamped, 'pose')
    diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
    assert wait_until(lambda: len(poses) >= 10, timeout=30.0)
    assert all(result.successful for result in probe.set_parameters(planner, rate_hz=250.0))
    # The tick thread restarts the grid at 250 Hz at its next tick; what it published before
    # (and the probe may get later) is stamped before the new grid's epoch.
    assert wait_until(lambda: planner._ticker.grid.period_ns == NS // 250, timeout=30.0)
    epoch = planner._ticker.grid.epoch_ns

    def after():
        return [stamp for stamp in header_stamps(poses) if stamp > epoch]
    assert wait_until(lambda: len(after()) >= 60, timeout=30.0)
    # On the new grid from its tick 1 on; every tick absent there the node counted missed.
    assert missed_ticks([epoch] + after(), NS // 250) <= planner._counts.ticks_missed

    refused = [('rate_hz', 0.0), ('orientation_method', 'bogus'), ('replan', 'sometimes'),
               ('timing_law', 'linear'), ('position_path', 'teleport'),
               ('position_path', 'arc'), ('arc__via', [0.0, float('nan'), 0.0]),
               ('waypoint_times', [0.0, 0.5, 0.4]), ('helix__center', [1.0, 2.0]),
               ('limits__max_angular_velocity', -1.0), ('limits__retime', 'fast'),
               ('max_waypoints', 1), ('frame_id', 'map'),
               ('use_sim_time', True), ('tick_priority', 5)]
    for name, value in refused:
        result, = probe.set_parameters(planner, **{name: value})
        assert not result.successful and result.reason, name
    assert planner.get_parameter('rate_hz').value == 250.0
    assert planner.get_parameter('orientation_method').value == 'spline'
    for name, value in (('arc__via', [0.2, 0.5, 0.1]), ('position_path', 'arc')):
        result, = probe.set_parameters(planner, **{name: value})
        assert result.successful, (name, result.reason)
    probe.publish('waypoints', _pose_array())
    _diagnostics(diagnostics, planner, inputs_accepted='1', plan_duration='1')
    assert probe.set_parameters(planner, position_path='spline')[0].successful
    assert all(result.successful for result in probe.set_parameters(
        planner, orientation_method='point_to_point', limits__max_angular_velocity=0.5))
    probe.publish('waypoints', _pose_array())                  # the next plan uses them
    values = _diagnostics(diagnostics, planner, inputs_accepted='2', replans='2',
                          max_omega=lambda _: True)
    assert float(values['time_scale']) > 1.0 and float(values['max_omega']) <= 0.5
    scaled = _trajectory(segment=0.5, orientation_method='point_to_point')
    assert float(values['plan_duration']) == pytest.approx(
        scaled.duration * float(values['time_scale']))


def _fifo_allowed():
    """Whether this process may put a thread under SCHED_FIFO (root, CAP_SYS_NICE, rtprio)."""
    allowed = []

    def probe():
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            allowed.append(True)
        except OSError:
            pass
    thread = threading.Thread(target=probe)
    thread.start()
    thread.join()
    return bool(allowed)


def test_tick_priority_puts_the_tick_thread_under_sched_fifo(ros):
    planner = ros.planner('/fifo', tick_priority=7, initial_pose=[0.0] * 6 + [1.0])
    assert wait_until(lambda: planner._counts.ticks_published >= 5)
    thread = planner._ticker._thread.native_id
    if _fifo_allowed():
        assert os.sched_getscheduler(thread) == os.SCHED_FIFO
        assert os.sched_getparam(thread).sched_priority == 7
    else:       # refused: a warning, normal scheduling, and the ticks go on
        assert os.sched_getscheduler(thread) == os.SCHED_OTHER
    assert os.sched_getscheduler(threading.get_native_id()) == os.SCHED_OTHER
    normal = ros.planner('/not_fifo', tick_priority=0, initial_pose=[0.0] * 6 + [1.0])
    assert wait_until(lambda: normal._counts.ticks_published >= 5)
    assert os.sched_getscheduler(normal._ticker._thread.native_id) == os.SCHED_OTHER


def test_the_default_tick_priority_is_real_time_where_allowed(ros):
    """By default the tick thread asks for SCHED_FIFO 50, as ros2_control's control thread."""
    assert DEFAULTS['tick_priority'] == 50
    planner = ros.planner('/default_fifo', initial_pose=[0.0] * 6 + [1.0])
    assert wait_until(lambda: planner._counts.ticks_published >= 5)
    thread = planner._ticker._thread.native_id
    if _fifo_allowed():
        assert os.sched_getscheduler(thread) == os.SCHED_FIFO
        assert os.sched_getparam(thread).sched_priority == 50
    else:
        assert os.sched_getscheduler(thread) == os.SCHED_OTHER
    assert os.sched_getscheduler(threading.get_native_id()) == os.SCHED_OTHER


def test_a_refused_tick_priority_warns_once_and_ticks_normally(ros, monkeypatch):
    """Where SCHED_FIFO is refused (no CAP_SYS_NICE, no rtprio limit): one warning, ticks on."""
    asked, warnings = [], []

    def refuse(pid, policy, param):
        asked.append((policy, param.sched_priority))
        raise PermissionError(1, 'Operation not permitted')

    original = RcutilsLogger.warning

    def note(self, message, **kwargs):
        warnings.append(message)
        return original(self, message, **kwargs)
    monkeypatch.setattr(os, 'sched_setscheduler', refuse)
    monkeypatch.setattr(RcutilsLogger, 'warning', note)
    planner = ros.planner('/refused_fifo', initial_pose=[0.0] * 6 + [1.0])
    assert wait_until(lambda: planner._counts.ticks_published >= 20)
    assert asked == [(os.SCHED_FIFO, 50)]
    refused = [message for message in warnings if 'SCHED_FIFO refused' in message]
    assert len(refused) == 1 and 'tick_priority 50' in refused[0], warnings
    assert os.sched_getscheduler(planner._ticker._thread.native_id) == os.SCHED_OTHER
    assert planner._counts.ticks_published >= 20


def test_bad_parameters_at_start_up_are_errors(ros):
    with pytest.raises(PlanningError, match='orientation_method'):
        PlannerNode(namespace='/bad_start', context=ros.context,
                    parameter_overrides=[Parameter('orientation_method', value='bogus')])
    with pytest.raises(InvalidParameterValueException):
        PlannerNode(namespace='/bad_start', context=ros.context,
                    parameter_overrides=[Parameter('rate_hz', value=0.0)])


def _bad_inputs(now_ns):
    p, q = POSITIONS, ORIENTATIONS
    nan, inf = p.copy(), q.copy()
    nan[1, 0], inf[2, 3] = np.nan, np.inf
    zero, unnormed = q.copy(), q.copy()
    zero[1], unnormed[1] = 0.0, 2.0 * q[1]
    ms = 1_000_000
    too_few = 'need at least 2 waypoints with orientations'
    return [
        ('empty', 'waypoints', _pose_array(p[:0], q[:0]), f'{too_few}, got 0'),
        ('one pose', 'waypoints', _pose_array(p[:1], q[:1]), f'{too_few}, got 1'),
        ('empty path', 'waypoint_path', _path(np.array([], int), p[:0], q[:0]),
         f'{too_few}, got 0'),
        ('NaN', 'waypoints', _pose_array(nan), 'waypoint 1: position must be finite'),
        ('inf', 'waypoints', _pose_array(p, inf), 'waypoint 2: orientation must be finite'),
        ('zero quaternion', 'waypoints', _pose_array(p, zero), 'waypoint 1: orientation is the '
         'zero quaternion'),
        ('not unit', 'waypoints', _pose_array(p, unnormed), 'waypoint 1: orientation norm 2'),
        ('non-increasing', 'waypoint_path', _path(np.array([0, 500, 400]) * ms),
         'waypoint 2: t must increase'),
        ('duplicate', 'waypoints', _pose_array(p[[0, 1, 1, 2]], q[[0, 1, 1, 2]]),
         'waypoint 2: duplicates waypoint 1'),
        ('duplicate stamp', 'waypoint_path', _path(np.array([0, 500, 500]) * ms, p[[0, 1, 1]],
                                                   q[[0, 1, 1]]),
         'waypoint 2: duplicates waypoint 1'),
        ('too many', 'waypoints', _pose_array(np.arange(33.0).reshape(11, 3),
                                              np.tile(q[:1], (11, 1))),
         '11 waypoints exceed max_waypoints = 10'),
        ('absurd knot time', 'waypoint_path', _path(np.array([0, 1, 100_000]) * NS),
         'exceeds max_knot_time'),
        ('far future', 'waypoints', _pose_array(stamp_ns=now_ns + 86_400 * NS),
         'exceeds max_start_delay'),
        ('wrong frame', 'waypoints', _pose_array(frame='map'), "'map' is not the planner frame"),
        ('wrong pose frame', 'waypoint_path', _path(np.array([0, 1, 2]) * NS, pose_frame='odom'),
         "'odom' is not the planner frame"),
    ]


def test_bad_inputs_are_rejected_and_the_trajectory_goes_on(ros, capfd):
    planner = ros.planner('/bad', rate_hz=100.0, segment_duration=1.5, max_waypoints=10,
                          start_tolerance__position=10.0,   # OK: no start-offset warning
                          start_tolerance__orientation=10.0)
    probe = ros.probe('/bad')
    poses, _, _, diagnostics = _listen_outputs(probe)
    probe.publish('waypoints', _pose_array())
    start = _ns(_diagnostics(diagnostics, planner, plan_waypoints='3')['plan_start'])
    capfd.readouterr()
    cases = _bad_inputs(probe.now_ns())
    for name, topic, msg, expected in cases:
        rejected = planner._counts.inputs_rejected
        probe.publish(topic, msg)
        assert wait_until(lambda: planner._counts.inputs_rejected > rejected), name
        values = _diagnostics(diagnostics, planner, inputs_rejected=str(rejected + 1))
        assert values['level'] == DiagnosticStatus.ERROR, name
        assert expected in values['message'] and expected in values['last_rejected'], (
            name, values['message'])
        assert _ns(values['plan_start']) == start, name
    log = [line for line in capfd.readouterr().err.splitlines() if 'rejected' in line]
    assert len(log) == len(cases)
    assert all(case[-1] in line for line, case in zip(log, cases))
    assert planner._counts.inputs_accepted == 1 and planner._ticker.pending is None

    stamps, p, q = _poses(poses)                      # the stream is plan A's, untouched
    sample = _trajectory(segment=1.5).sample((stamps - start) / NS)
    np.testing.assert_allclose(p, sample.p, atol=1e-12)
    assert np.all(_angle(q, sample.q) < 1e-9)
    assert np.all(np.diff(stamps) % (NS // 100) == 0)

    probe.publish('waypoints', _pose_array(OTHER_POSITIONS))    # a good input clears the error
    assert _ok_unless_ticks_were_missed(_diagnostics(diagnostics, planner, inputs_accepted='2'))


def test_a_long_frame_id_is_echoed_cut_short(ros, capfd):
    # Issue 14: a long frame_id was repeated whole in the log line and in every diagnostics.
    planner = ros.planner('/long_frame', rate_hz=100.0)
    probe = ros.probe('/long_frame')
    diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
    capfd.readouterr()
    probe.publish('waypoints', _pose_array(frame='f' * 200))
    values = _diagnostics(diagnostics, planner, inputs_rejected='1')
    shown = "'" + 'f' * 79 + '... (202 characters) is not the planner frame'
    for text in (values['message'], values['last_rejected']):     # with the resolved topic
        assert shown in text and len(text) < 250, text
    log = [line for line in capfd.readouterr().err.splitlines() if 'rejected' in line]
    assert len(log) == 1 and shown in log[0] and len(log[0]) < 300, log


def test_a_flood_of_replans_does_not_stall_the_timer(ros):
    planner = ros.planner('/flood', rate_hz=200.0, segment_duration=0.2)
    probe = ros.probe('/flood')
    poses = probe.listen(PoseStamped, 'pose')
    probe.publish('waypoints', _pose_array())
    assert wait_until(lambda: len(poses) >= 10, timeout=30.0)
    begin, counts = len(poses), planner._counts
    # The first planning of the flood returns only once 20 more ticks went out: ticks that
    # waited on the executor's planning would never get there (a stall, on any host).
    plan_input, waited = planner._replanner.plan, []

    def planning_that_waits_for_ticks(*args):
        if not waited:
            ticks = counts.ticks_published
            waited.append(wait_until(lambda: counts.ticks_published >= ticks + 20, timeout=30.0))
        return plan_input(*args)
    planner._replanner.plan = planning_that_waits_for_ticks
    rng = np.random.default_rng(3)
    for _ in range(300):
        probe.publish('waypoints', _pose_array(POSITIONS + rng.normal(0.0, 0.01, (3, 3))))
        time.sleep(0.002)
    assert wait_until(lambda: waited, timeout=60.0) == [True]   # ticks went on while it planned
    assert wait_until(lambda: counts.inputs_accepted + counts.inputs_coalesced == 301,
                      timeout=60.0)
    assert counts.inputs_rejected == 0       # every input sent: planned or coalesced
    ticks = counts.ticks_published           # and after the flood
    assert wait_until(lambda: counts.ticks_published >= ticks + 20, timeout=30.0)
    during = header_stamps(poses[begin:])
    assert missed_ticks(during, NS // 200) <= counts.ticks_missed   # the probe lost none sent


def test_initial_pose_then_no_hold_after_the_end(ros):
    angle = 0.8
    initial = [0.1, 0.2, 0.3, 0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)]
    planner = ros.planner('/hold', rate_hz=100.0, initial_pose=initial, hold_after_end=False,
                          segment_duration=0.2)
    probe = ros.probe('/hold')
    poses, twists, _, diagnostics = _listen_outputs(probe)
    assert wait_until(lambda: len(twists) >= 10, timeout=30.0)
    _, p, q = _poses(poses[:10])
    np.testing.assert_allclose(p, np.tile(initial[:3], (10, 1)))
    assert np.all(_angle(q, quat.from_xyzw(initial[3:])) < 1e-12)
    assert not np.any(np.hstack(_vectors(twists[:10], 'twist')))
    _diagnostics(diagnostics, planner, state='holding', plan_source='initial_pose')

    probe.publish('waypoints', _pose_array())
    _diagnostics(diagnostics, planner, plan_source='/hold/waypoints')
    ticker = planner._ticker
    plan = ticker.pending or ticker.served
    # The plan ended: the ticks went idle after one at or past its end, and the probe has it.
    assert wait_until(lambda: ticker.state.value == 'idle' and ticker.served is plan and
                      ticker._published_ns >= plan.end_ns, timeout=30.0)
    assert wait_until(lambda: header_stamps(poses)[-1] == header_stamps(twists)[-1] ==
                      ticker._published_ns, timeout=30.0)
    stamps, p, q = _poses(poses)
    period = NS // 100
    assert missed_ticks(stamps, period) <= planner._counts.ticks_missed
    ticks = np.diff(stamps) // period
    jumps = np.linalg.norm(np.diff(p, axis=0), axis=1) / ticks
    assert jumps.max() < 0.05                         # continuous from the initial pose
    np.testing.assert_allclose(p[-1], POSITIONS[-1], atol=1e-12)
    assert not np.any(np.hstack(_vectors(twists[-1:], 'twist')))
    # One at-rest sample after the end: the first tick past it that went out (any before it
    # were missed).
    first_past = ticker.grid.stamp(ticker.grid.index(plan.end_ns) + 1)
    assert first_past <= stamps[-1] <= first_past + period * planner._counts.ticks_missed
    assert plan.end_ns - plan.start_ns == 0.4 * NS
    assert _ns(_diagnostics(diagnostics, planner, state='idle')['plan_start']) == plan.start_ns


def test_use_sim_time_runs_on_clock(ros):
    ros.planner('/sim', rate_hz=100.0, use_sim_time=True, initial_pose=[0.0] * 6 + [1.0])
    probe = ros.probe('/sim')
    poses = probe.listen(PoseStamped, 'pose')
    clock = probe.node.create_publisher(Clock, '/clock', 10)
    assert wait_until(lambda: clock.get_subscription_count() > 0)
    start = 1000 * NS
    for k in range(300):                              # 0.6 s of sim time, 2 ms steps
        clock.publish(Clock(clock=messages.to_stamp(start + k * 2_000_000)))
        time.sleep(0.002)
    stamps = np.array(header_stamps(poses))
    assert len(stamps) >= 20
    assert np.all((stamps >= start) & (stamps < start + NS))
    assert np.all(np.diff(stamps) % (NS // 100) == 0)


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_the_executable_serves_and_stops_cleanly(ros, signum, tmp_path):
    namespace = f'/process_{signum.name.lower()}'
    process = subprocess.Popen(
        planner_command() + ['--ros-args', '--params-file', str(PARAMS_FILE), '-r',
                             f'__ns:={namespace}', '-p', 'rate_hz:=100.0', '-p',
                             f'record_dir:={tmp_path}'],
        env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        probe = ros.probe(namespace)
        assert wait_until(lambda: probe.node.count_publishers('pose'), timeout=20.0)
        poses = probe.listen(PoseStamped, 'pose')
        probe.publish('waypoints', _pose_array())
        assert wait_until(lambda: len(poses) >= 20)
        process.send_signal(signum)
        _, err = process.communicate(timeout=10.0)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, err
    assert 'Traceback' not in err and 'waypoints accepted' in err
    # The params file records by default: the signal leaves a complete log.
    bags = list(tmp_path.iterdir())
    assert len(bags) == 1 and (bags[0] / 'metadata.yaml').is_file()
    log = read_log(bags[0])
    assert not log.truncated, log.truncated_files
    assert len(log.on('pose')) >= 20 and len(log.on('waypoints')) == 1


def _recorded_run(ros, tmp_path, namespace, poses_needed, **parameters):
    """Run a recording node at 100 Hz until a subscriber got ``poses_needed``; (bag, counts)."""
    planner = ros.planner(namespace, rate_hz=100.0, record=True, record_dir=str(tmp_path),
                          **parameters)
    probe = ros.probe(namespace)
    poses = probe.listen(PoseStamped, 'pose')
    probe.publish('waypoints', _pose_array())
    assert wait_until(lambda: len(poses) >= poses_needed)
    ros.remove(planner)
    bag, = tmp_path.iterdir()
    return bag, planner._counts


def test_recording_holds_inputs_and_outputs(ros, tmp_path):
    bag, _ = _recorded_run(ros, tmp_path, '/rec', 30, segment_duration=0.2)
    assert (bag / 'metadata.yaml').exists()
    counts = {}
    with open(next(bag.glob('*.mcap')), 'rb') as stream:
        for _, channel, _ in make_reader(stream).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts['/rec/waypoints'] == 1
    assert counts['/rec/pose'] >= 30 and counts['/rec/twist'] == counts['/rec/pose']
    assert counts['/rec/planned_path'] == 1 and counts['/rec/markers'] == 1


def test_recording_splits_the_bag_by_duration_as_rosbag2_does(ros, tmp_path):
    # Held from the start (initial_pose) and never idle, every tick after the node's first is
    # published or counted missed: each missed one is a gap between two logged ticks.
    bag, counts = _recorded_run(ros, tmp_path, '/split', 160, segment_duration=0.5,
                                record_max_duration=0.5, initial_pose=[0.0] * 6 + [1.0])
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    names = [f'{bag.name}_{i}.mcap' for i in range(len(info['relative_file_paths']))]
    assert len(names) >= 3 and info['relative_file_paths'] == names
    for entry in info['files']:
        assert entry['duration']['nanoseconds'] <= 0.5 * NS
    log = read_log(bag)
    assert not log.truncated and len(log.on('pose')) >= 160
    stamps = np.array(sorted(m.publish_time for m in log.on('pose')))
    assert missed_ticks(stamps, NS // 100) == counts.ticks_missed    # none lost at a split


def test_inputs_refused_unread_leave_a_record_and_every_input_is_accounted_for(ros, tmp_path):
    planner = ros.planner('/refuse', rate_hz=100.0, segment_duration=0.2, max_waypoints=10,
                          record=True, record_dir=str(tmp_path))
    probe = ros.probe('/refuse')
    poses, _, _, diagnostics = _listen_outputs(probe)
    records = probe.listen(DiagnosticArray, 'rejected_inputs')
    raw = probe.node.create_publisher(PoseArray, 'waypoints', RELIABLE)
    assert wait_until(lambda: raw.get_subscription_count() > 0)
    many = _pose_array(np.zeros((5000, 3)), np.tile(ORIENTATIONS[:1], (5000, 1)))
    padded = serialize_message(_pose_array()) + bytes(200_000)
    nan = POSITIONS.copy()
    nan[1, 2] = np.nan
    sent = [('waypoints', many, 'true'), ('waypoints', padded, 'true'),
            ('waypoints', _pose_array(nan), 'false'), ('waypoints', _pose_array(), None),
            ('waypoint_path', _path(np.arange(20) * NS, np.zeros((20, 3)),
                                    np.tile(ORIENTATIONS[:1], (20, 1))), 'true')]
    for count, (topic, msg, _) in enumerate(sent, 1):
        if isinstance(msg, bytes):
            raw.publish(msg)
        else:
            probe.publish(topic, msg)
        assert wait_until(lambda: planner._counts.inputs_accepted
                          + planner._counts.inputs_rejected == count), topic
    assert wait_until(lambda: len(records) == 4 and len(poses) >= 10)
    rejected = [{kv.key: kv.value for kv in msg.status[0].values} | {
        'level': msg.status[0].level, 'message': msg.status[0].message} for _, msg in records]
    assert [r['unread'] for r in rejected] == [unread for *_, unread in sent if unread]
    first = rejected[0]
    assert first['topic'] == '/refuse/waypoints' and first['waypoints'] == '5000'
    assert int(first['bytes']) == len(serialize_message(many))
    assert first['level'] == DiagnosticStatus.ERROR
    assert first['message'] == 'waypoints: 5000 waypoints exceed max_waypoints = 10'
    assert rejected[1]['waypoints'] == '3' and 'bytes are more than' in rejected[1]['message']
    assert 'must be finite' in rejected[2]['message']
    assert rejected[3]['topic'] == '/refuse/waypoint_path' and rejected[3]['waypoints'] == '20'
    values = _diagnostics(diagnostics, planner, inputs_accepted='1', inputs_rejected='4')
    assert values['last_rejected'] == ('rejected input on /refuse/waypoint_path: waypoints: 20 '
                                       'waypoints exceed max_waypoints = 10')
    ros.remove(planner)
    bag, = tmp_path.iterdir()
    log = read_log(bag)
    # Only what was read is recorded whole: the NaN input and the good one.
    assert [len(m.data) for m in log.on('waypoints')] == [
        len(serialize_message(msg)) for _, msg, unread in sent if unread in ('false', None)]
    assert not log.on('waypoint_path') and len(log.on('rejected_inputs')) == 4
    assert max(len(m.data) for m in log.on('rejected_inputs')) < 1000
    from orientation_planner.bag.reader import LogFiles
    from orientation_planner.bag.summary import log_summary_lines
    from orientation_planner.ros.log_messages import decode
    from orientation_planner.verification import verify
    accounted = ('inputs        5 received: 1 accepted, 4 refused (3 unread: in the log as their '
                 'record on rejected_inputs only); 1 took over (1 with nothing to continue, 0 '
                 'replans)')
    assert accounted in log_summary_lines(LogFiles(bag), decode)
    report = verify(LogFiles(bag))                  # the accepted input planned again
    assert report.position_error < 1e-9 and accounted in report.lines, report.lines
    from rosbags.highlevel import AnyReader            # readable as any rosbag2 bag
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == '/refuse/rejected_inputs']
        read = [reader.deserialize(data, c.msgtype)
                for c, _, data in reader.messages(connections=connections)]
    assert [m.status[0].message for m in read] == [r['message'] for r in rejected]


def test_launch_file_is_a_jazzy_launch_description():
    source = (REPOSITORY / 'launch' / 'planner_launch.py').read_text()
    tree = ast.parse(source)
    compile(tree, 'planner_launch.py', 'exec')
    functions = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
    assert 'generate_launch_description' in functions
    for needle in ("executable='planner_node'", "'planner.yaml'", 'remappings=', 'parameters='):
        assert needle in source


def test_verify_plans_a_recorded_run_again_and_catches_tampering(ros, tmp_path):
    planner = ros.planner('/verify', rate_hz=200.0, segment_duration=0.3, record=True,
                          record_dir=str(tmp_path))
    probe = ros.probe('/verify')
    poses = probe.listen(PoseStamped, 'pose')
    probe.publish('waypoints', _pose_array())
    assert wait_until(lambda: len(poses) >= 60)
    # A continuous replan while moving, then a restart-free second one on the same topic.
    probe.publish('waypoints', _pose_array(orientations=ORIENTATIONS[::-1]))
    assert wait_until(lambda: len(poses) >= 200)
    ros.remove(planner)
    bag, = tmp_path.iterdir()
    from orientation_planner.verification import verify_log
    report = verify_log(bag)
    assert report.position_error < 1e-9 and report.orientation_error < 1e-9, report.lines
    assert 'poses compared  ' in report.lines[1] and int(report.lines[1].split()[-1]) >= 200
    # The same run claimed with other parameters no longer matches.
    from orientation_planner.bag.reader import LogFiles
    from orientation_planner.bag.records import PARAMETERS_METADATA
    from orientation_planner.verification import verify
    log = LogFiles(bag)
    assert log.metadata[PARAMETERS_METADATA]['segment_duration'] == '0.3'
    log.metadata[PARAMETERS_METADATA]['segment_duration'] = '0.31'
    tampered = verify(log)
    assert tampered.position_error > 1e-3 or tampered.orientation_error > 1e-3


def test_optimal_retiming_replans_continuously_within_the_limits_and_verifies(ros, tmp_path):
    peaks = _trajectory(segment=0.4).peaks
    limits = {f'limits__max_{name}': 0.5 * getattr(peaks, name) for name in (
        'angular_velocity', 'angular_acceleration', 'linear_velocity', 'linear_acceleration')}
    run = _switch_run(ros, '/optimal', limits__retime='optimal', record=True,
                      record_dir=str(tmp_path), **limits)
    values, (_, twists, accels, _) = run.values, run.logs
    for key in ('position', 'velocity'):
        assert float(values[f'continuity_{key}']) < 1e-9
    for key in ('orientation', 'omega'):
        assert float(values[f'continuity_{key}']) < 1e-6
    assert float(values['time_scale']) > 1.0                 # the limits cut in
    v, omega = _vectors(twists, 'twist')
    a, alpha = _vectors(accels, 'accel')
    for name, samples in (('angular_velocity', omega), ('angular_acceleration', alpha),
                          ('linear_velocity', v), ('linear_acceleration', a)):
        assert np.linalg.norm(samples, axis=1).max() <= limits[f'limits__max_{name}'] * 1.01
    ros.remove_all()
    bag, = tmp_path.iterdir()
    from orientation_planner.verification import verify_log
    report = verify_log(bag)
    assert report.position_error < 1e-9 and report.orientation_error < 1e-9, report.lines


def test_large_blocks_are_reused_instead_of_mapped_afresh():
    # A raw take of a 6 MB input holds three copies at once (issue 14): after main()'s
    # reuse_large_blocks the next take's copies land on pages already there (no page faults).
    assert reuse_large_blocks()

    def faults_of_three_blocks():
        before = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt
        blocks = [bytearray(6 << 20) for _ in range(3)]
        faults = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt - before
        del blocks
        return faults
    faults_of_three_blocks()
    assert faults_of_three_blocks() < 0.01 * 3 * (6 << 20) // 4096


def test_the_next_pose_array_fills_the_arrays_allocated_after_a_hand_over(ros):
    """After each hand-over the node allocates what the next as large an input fills."""
    planner = ros.planner('/prepared', rate_hz=200.0, segment_duration=0.3)
    probe = ros.probe('/prepared')
    diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
    probe.publish('waypoints', _pose_array())
    _diagnostics(diagnostics, planner, inputs_accepted='1')
    replanner = planner._replanner
    assert wait_until(lambda: replanner._buffers is not None)
    buffers = replanner._buffers
    assert buffers.knots == len(POSITIONS)
    probe.publish('waypoints', _pose_array(OTHER_POSITIONS, OTHER_ORIENTATIONS))
    _diagnostics(diagnostics, planner, inputs_accepted='2')
    assert wait_until(lambda: replanner._buffers is not buffers)   # a new set for the third
    taken = planner._ticker.pending or planner._ticker.served
    assert taken.source == 'waypoints'
    # Handed over deferred, its trajectory was built before the next set was allocated.
    assert type(taken._trajectory).__name__ == 'PoseTrajectory'
    assert np.shares_memory(taken.trajectory._knot_times, buffers.times)
    assert not np.shares_memory(replanner._buffers.rows, buffers.rows)
