"""Live speed scaling over real DDS on loopback: ramps, the hold at 0, replans, refusal, verify."""

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import AccelStamped, PoseStamped, TwistStamped
import numpy as np
import pytest
from rclpy.exceptions import InvalidParameterValueException
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from scipy.spatial.transform import Rotation
from std_msgs.msg import Float64

from orientation_planner.core import quaternion as quat
from orientation_planner.errors import PlanningError
from orientation_planner.ros import messages
from orientation_planner.ros.node import PlannerNode
from ros_fixtures import common_span, diagnostics_of, header_stamps, missed_ticks, wait_until

pytestmark = pytest.mark.ros

NS = messages.NS
RATE = 200.0
PERIOD = round(NS / RATE)
POSITIONS = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0], [0.5, 0.4, 0.2]])
ORIENTATIONS = quat.from_rotvec([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [0.1, 0.6, 1.0]])
OTHER_POSITIONS = np.array([[0.5, 0.4, 0.2], [0.2, 0.5, 0.1], [0.0, 0.2, 0.3]])
OTHER_ORIENTATIONS = quat.from_rotvec([[0.1, 0.6, 1.0], [-0.4, 0.2, 0.4], [0.0, -0.5, 0.2]])


def _pose_array(positions=POSITIONS, orientations=ORIENTATIONS):
    return messages.pose_array_message('', positions, orientations, 0)


class Outputs:
    """What the planner published, as arrays: stamps, poses, twists, accels (matched stamps)."""

    def __init__(self, probe):
        """Listen to pose, twist, accel and the diagnostics."""
        self.poses = probe.listen(PoseStamped, 'pose')
        self.twists = probe.listen(TwistStamped, 'twist')
        self.accels = probe.listen(AccelStamped, 'accel')
        self.diagnostics = probe.listen(DiagnosticArray, '/diagnostics')

    def arrays(self):
        """Return stamps (n,), p (n, 3), q (n, 4) wxyz, v, omega, a, alpha (n, 3)."""
        poses, twists, accels = common_span(self.poses, self.twists, self.accels)
        stamps = np.array(header_stamps(poses))
        assert header_stamps(twists) == stamps.tolist() == header_stamps(accels)   # none lost

        def xyz(values):
            return np.array([[v.x, v.y, v.z] for v in values])
        p = xyz(msg.pose.position for _, msg in poses)
        q = quat.from_xyzw(np.array([[o.x, o.y, o.z, o.w] for o in (
            msg.pose.orientation for _, msg in poses)]))
        return (stamps, p, q, xyz(m.twist.linear for _, m in twists),
                xyz(m.twist.angular for _, m in twists), xyz(m.accel.linear for _, m in accels),
                xyz(m.accel.angular for _, m in accels))


def _wait_diagnostics(outputs, planner, **expected):
    """Wait for diagnostics of ``planner`` whose values match ``expected``; return them."""
    def matching():
        values = diagnostics_of(outputs.diagnostics, planner)
        if values and all(value(values.get(key)) if callable(value) else values.get(key) == value
                          for key, value in expected.items()):
            return values
        return None
    values = wait_until(matching, timeout=30.0)
    assert values, f'no diagnostics with {expected}; last: ' \
                   f'{diagnostics_of(outputs.diagnostics, planner)}'
    return values


def _present(value):
    """Tell whether a diagnostics value is there (the plan's figures come after its switch)."""
    return value is not None


def _more_poses(outputs, count):
    """Wait until ``count`` more poses came."""
    target = len(outputs.poses) + count
    assert wait_until(lambda: len(outputs.poses) >= target, timeout=30.0)


def _caught_up(outputs, planner, ticks=15):
    """
    Wait for ``ticks`` more ticks of ``planner``, then until the probe has all it published.

    A loaded probe gets the ticks late: what it has when the diagnostics say something may be
    older than that, so it is waited for by stamp.
    """
    counts = planner._counts
    target = counts.ticks_published + ticks
    assert wait_until(lambda: counts.ticks_published >= target, timeout=30.0)
    last = planner._ticker._published_ns
    assert wait_until(lambda: all(log and messages.to_ns(log[-1][1].header.stamp) >= last
                                  for log in (outputs.poses, outputs.twists, outputs.accels)),
                      timeout=30.0)


def _check_derivatives(stamps, p, q, v, omega, a, alpha, missed, switches=(), period=PERIOD):
    """
    Twist and accel are the derivatives of the received poses (central differences).

    Up to the plan's end (where its own accel steps to the rest after it, scaled or not), at
    ticks whose neighbours both came (a missed tick on a loaded machine is no error: each tick
    absent, which the node counted among its ``missed``, leaves at most its two neighbours
    unchecked). At the
    ``switches`` (starts, ns) of continuous replans the accel may step (a replan continues
    pose, velocity and omega, scaled or not): the accel is not checked across them.
    The differences' own error is O(dt^2) of the third derivative, O(dt) where the jerk steps
    (at the plan's knots): bounded by 2 % of each quantity's largest value.
    """
    dt = period / NS
    end = _hold_runs(stamps, p, q, v, omega, a, alpha)[-1][0]
    inner = np.flatnonzero((stamps[1:-1] - stamps[:-2] == period) &
                           (stamps[2:] - stamps[1:-1] == period)) + 1
    inner = inner[inner < end - 1]
    assert missed_ticks(stamps[:end], period) <= missed
    assert len(inner) > 0 and end - 2 - len(inner) <= 2 * missed
    r = Rotation.from_quat(q[:, [1, 2, 3, 0]])
    checks = {
        'velocity': ((p[inner + 1] - p[inner - 1]) / (2 * dt), v[inner]),
        'omega': ((r[inner + 1] * r[inner - 1].inv()).as_rotvec() / (2 * dt), omega[inner]),
        'acceleration': ((v[inner + 1] - v[inner - 1]) / (2 * dt), a[inner]),
        'alpha': ((omega[inner + 1] - omega[inner - 1]) / (2 * dt), alpha[inner]),
    }
    taken = stamps[np.searchsorted(stamps, switches)]      # the first tick at or after each
    across = np.isin(stamps[inner], [s + k * period for s in taken for k in (-1, 0)])
    for name, (difference, published) in checks.items():
        if name in ('acceleration', 'alpha'):
            difference, published = difference[~across], published[~across]
        scale = np.abs(published).max()
        error = np.abs(difference - published).max()
        assert error < 0.02 * scale, (name, error, scale)


def _hold_runs(stamps, p, q, v, omega, a, alpha):
    """Return the (first, last) index of each run of >= 10 ticks at exactly zero twist+accel."""
    still = np.all(np.hstack([v, omega, a, alpha]) == 0.0, axis=1)
    runs, start = [], None
    for i, flag in enumerate([*still, False]):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            if i - start >= 10:
                runs.append((start, i - 1))
            start = None
    return runs


def test_scaling_1_half_0_1_during_a_plan_is_smooth_holds_at_0_and_reaches_the_end(
        ros, tmp_path):
    planner = ros.planner('/scaling', rate_hz=RATE, segment_duration=0.6, speed_scaling_ramp=0.3,
                          record=True, record_dir=str(tmp_path))
    probe = ros.probe('/scaling')
    outputs = Outputs(probe)
    probe.publish('waypoints', _pose_array())
    _more_poses(outputs, 30)
    probe.publish('speed_scaling', Float64(data=0.5))
    _more_poses(outputs, 40)
    probe.publish('speed_scaling', Float64(data=0.0))
    _wait_diagnostics(outputs, planner, speed_scaling='0', speed_scaling_target='0',
                      state='moving')
    _more_poses(outputs, 40)                             # held at 0 at least this long
    for bad in (float('nan'), 1.5, -0.25):              # refused: the hold goes on
        probe.publish('speed_scaling', Float64(data=bad))
    values = _wait_diagnostics(outputs, planner, speed_scalings_rejected='3')
    assert values['level'] == DiagnosticStatus.ERROR
    assert values['message'] == ('rejected input on /scaling/speed_scaling: speed_scaling: '
                                 '-0.25 is not in [0, 1]')
    assert values['speed_scaling'] == '0'
    probe.publish('speed_scaling', Float64(data=1.0))
    values = _wait_diagnostics(outputs, planner, state='holding', speed_scaling='1')
    assert values['level'] != DiagnosticStatus.ERROR    # a good factor clears it (WARN: load)
    _caught_up(outputs, planner)
    stamps, p, q, v, omega, a, alpha = outputs.arrays()
    missed_ticks(stamps, PERIOD)                        # on the tick grid, increasing
    _check_derivatives(stamps, p, q, v, omega, a, alpha, planner._counts.ticks_missed)
    runs = _hold_runs(stamps, p, q, v, omega, a, alpha)
    assert len(runs) == 2, runs                         # the hold at 0 and the end's
    first, last = runs[0]
    assert last - first >= 40 and np.all(p[first:last + 1] == p[first])
    assert np.all(q[first:last + 1] == q[first])
    assert runs[1][1] == len(stamps) - 1
    assert np.abs(p[-1] - POSITIONS[-1]).max() < 1e-9
    assert abs(q[-1] @ ORIENTATIONS[-1]) > 1.0 - 1e-12
    # the plan took longer than its 1.2 s: 30 ticks at 1, a ramp to 0.5, a hold, the rest at 1
    moving = stamps[runs[1][0]] - stamps[0]
    assert moving > 1.2 * NS + (last - first) * PERIOD
    ros.remove(planner)
    bag, = tmp_path.iterdir()
    from orientation_planner.bag.reader import LogFiles, read_log
    from orientation_planner.bag.records import SPEED_SCALING_METADATA
    from orientation_planner.verification import verify
    log = read_log(bag)
    assert len(log.on('speed_scaling')) == 6            # every factor recorded, bad ones too
    report = verify(LogFiles(bag))
    assert report.position_error < 1e-9 and report.orientation_error < 1e-9, report.lines
    assert report.derivative_error < 1e-9, report.lines     # twist and accel under scaling
    assert 'speed factors 6 received: 3 accepted, 3 refused' in report.lines
    assert any(line.startswith('inputs        1 received: 1 accepted, 0 refused;')
               for line in report.lines), report.lines
    tampered = LogFiles(bag)
    record = tampered.metadata[f'{SPEED_SCALING_METADATA}/1']
    assert record['target'] == '0.5'
    record['target'] = '0.6'
    report = verify(tampered)
    assert report.position_error > 1e-3 or report.orientation_error > 1e-3, report.lines


def test_a_replan_while_scaled_continues_the_published_state_and_keeps_the_factor(ros):
    planner = ros.planner('/scaled_replan', rate_hz=RATE, segment_duration=0.6,
                          speed_scaling=0.5, speed_scaling_ramp=0.3)
    probe = ros.probe('/scaled_replan')
    outputs = Outputs(probe)
    probe.publish('waypoints', _pose_array())
    _more_poses(outputs, 60)
    probe.publish('waypoints', _pose_array(OTHER_POSITIONS, OTHER_ORIENTATIONS))
    values = _wait_diagnostics(outputs, planner, replans='1', continuity_position=_present)
    for key in ('position', 'velocity', 'orientation', 'omega'):
        assert float(values[f'continuity_{key}']) < 1e-6, values
    assert values['speed_scaling'] == '0.5'
    switches = [messages.seconds_ns(values['switch_instant'])]
    _more_poses(outputs, 40)
    probe.publish('speed_scaling', Float64(data=0.0))      # stopped, then a replan
    _wait_diagnostics(outputs, planner, speed_scaling='0')
    _more_poses(outputs, 10)
    probe.publish('waypoints', _pose_array())
    values = _wait_diagnostics(outputs, planner, replans='2')
    switches.append(messages.seconds_ns(values['switch_instant']))
    assert wait_until(lambda: sum(stamp >= switches[1] for stamp in header_stamps(
        outputs.twists)) >= 15, timeout=30.0)
    count = len(outputs.poses)
    held = outputs.arrays()
    replanned = held[0] >= switches[1]              # still stopped after it: zero twist
    assert np.any(replanned) and np.all(held[3][replanned] == 0.0)
    probe.publish('speed_scaling', Float64(data=1.0))
    _wait_diagnostics(outputs, planner, state='holding')
    _caught_up(outputs, planner)
    stamps, p, q, v, omega, a, alpha = outputs.arrays()
    assert len(stamps) > count
    missed_ticks(stamps, PERIOD)
    assert stamps[0] < min(switches) and max(switches) < stamps[-1]
    _check_derivatives(stamps, p, q, v, omega, a, alpha, planner._counts.ticks_missed, switches)
    assert np.abs(p[-1] - POSITIONS[-1]).max() < 1e-9


def test_a_future_stamped_input_while_scaled_continues_the_commanded_state(ros, tmp_path):
    # The timing rule: a continuing input whose waypoint 0 lies later takes over at the next
    # tick from the commanded state, here at half speed, and keeps the factor.
    planner = ros.planner('/scaled_pending', rate_hz=RATE, segment_duration=0.6,
                          speed_scaling_ramp=0.3, record=True, record_dir=str(tmp_path))
    probe = ros.probe('/scaled_pending')
    outputs = Outputs(probe)
    probe.publish('waypoints', _pose_array())
    _more_poses(outputs, 20)
    probe.publish('speed_scaling', Float64(data=0.5))
    _wait_diagnostics(outputs, planner, speed_scaling='0.5')
    start = probe.now_ns() + 2 * NS       # seconds ahead: still later when planned late
    probe.publish('waypoints', messages.pose_array_message(
        '', OTHER_POSITIONS, OTHER_ORIENTATIONS, start))
    values = _wait_diagnostics(outputs, planner, replans='1', continuity_position=_present)
    for key in ('position', 'velocity', 'orientation', 'omega'):
        assert float(values[f'continuity_{key}']) < 1e-6, values
    switch = messages.seconds_ns(values['switch_instant'])
    assert switch < start and values['speed_scaling_target'] == '0.5'
    _wait_diagnostics(outputs, planner, state='holding')
    _caught_up(outputs, planner)
    stamps, p, q, v, omega, a, alpha = outputs.arrays()
    missed_ticks(stamps, PERIOD)
    _check_derivatives(stamps, p, q, v, omega, a, alpha, planner._counts.ticks_missed, [switch])
    assert np.abs(p[-1] - OTHER_POSITIONS[-1]).max() < 1e-9
    ros.remove(planner)
    bag, = tmp_path.iterdir()
    from orientation_planner.verification import verify_log
    report = verify_log(bag)
    assert max(report.position_error, report.orientation_error,
               report.derivative_error) < 1e-9, report.lines


def test_scaling_under_use_sim_time_follows_clock(ros):
    planner = ros.planner('/scaled_sim', rate_hz=100.0, use_sim_time=True, segment_duration=0.6,
                          speed_scaling_ramp=0.3)
    probe = ros.probe('/scaled_sim')
    outputs = Outputs(probe)
    clock = probe.node.create_publisher(Clock, '/clock', 10)
    assert wait_until(lambda: clock.get_subscription_count() > 0)
    begin = 1000 * NS
    inputs = {20: ('waypoints', _pose_array()), 100: ('speed_scaling', Float64(data=0.0)),
              400: ('speed_scaling', Float64(data=1.0))}

    def holding():                  # the 1 Hz diagnostics run on sim time: stepped too
        values = diagnostics_of(outputs.diagnostics, planner)
        return values and values['state'] == 'holding' and values['speed_scaling'] == '1'
    deadline = time.monotonic() + 60.0
    k, held_at = 0, None            # 2 ms steps, until 20 ticks after it holds at factor 1
    while time.monotonic() < deadline and (held_at is None or k < held_at + 100):
        clock.publish(Clock(clock=messages.to_stamp(begin + k * 2_000_000)))
        if k in inputs:
            probe.publish(*inputs[k])
        if held_at is None and k > max(inputs) and holding():
            held_at = k
        time.sleep(0.002)
        k += 1
    assert held_at is not None, diagnostics_of(outputs.diagnostics, planner)
    _caught_up(outputs, planner, ticks=0)
    stamps, p, q, v, omega, a, alpha = outputs.arrays()
    assert np.all((stamps >= begin) & (stamps < begin + k * 2_000_000))    # /clock's time
    missed_ticks(stamps, NS // 100)                     # on the grid of /clock
    _check_derivatives(stamps, p, q, v, omega, a, alpha, planner._counts.ticks_missed,
                       period=NS // 100)
    runs = _hold_runs(stamps, p, q, v, omega, a, alpha)
    assert len(runs) == 2 and np.all(p[runs[0][0]:runs[0][1] + 1] == p[runs[0][0]]), runs
    assert np.abs(p[-1] - POSITIONS[-1]).max() < 1e-9


def test_the_speed_scaling_parameters_start_factor_run_time_target_and_ranges(ros):
    planner = ros.planner('/scaled_param', rate_hz=RATE, segment_duration=0.6,
                          speed_scaling=0.5, speed_scaling_ramp=0.2)
    probe = ros.probe('/scaled_param')
    outputs = Outputs(probe)
    _wait_diagnostics(outputs, planner, speed_scaling='0.5', speed_scaling_target='0.5')
    probe.publish('waypoints', _pose_array())
    _more_poses(outputs, 20)
    assert [r.successful for r in probe.set_parameters(planner, speed_scaling=0.0)] == [True]
    _wait_diagnostics(outputs, planner, speed_scaling='0', speed_scaling_target='0',
                      speed_scalings_accepted='1')
    for bad in ({'speed_scaling': 1.5}, {'speed_scaling': -0.1}, {'speed_scaling_ramp': 0.0}):
        assert [r.successful for r in probe.set_parameters(planner, **bad)] == [False], bad
    assert planner.get_parameter('speed_scaling').value == 0.0
    for bad in (1.5, float('nan')):
        with pytest.raises((InvalidParameterValueException, PlanningError)):
            PlannerNode(namespace='/bad_scaling', context=ros.context,
                        parameter_overrides=[Parameter('speed_scaling', value=bad)])


def test_initial_pose_at_factor_0_holds_and_a_plan_waits_for_the_factor(ros):
    planner = ros.planner('/scaled_zero', rate_hz=RATE, segment_duration=0.3,
                          speed_scaling=0.0, initial_pose=[0.0] * 6 + [1.0])
    probe = ros.probe('/scaled_zero')
    outputs = Outputs(probe)
    _wait_diagnostics(outputs, planner, state='holding', speed_scaling='0')
    probe.publish('waypoints', _pose_array())
    _wait_diagnostics(outputs, planner, state='moving', inputs_accepted='1')
    _more_poses(outputs, 20)
    stamps, p, q, v, omega, a, alpha = outputs.arrays()
    assert np.all(p == 0.0) and np.all(np.hstack([v, omega, a, alpha]) == 0.0)   # waits
    probe.publish('speed_scaling', Float64(data=1.0))
    _wait_diagnostics(outputs, planner, state='holding', speed_scaling='1', replans='1')
    _caught_up(outputs, planner, ticks=0)
    assert np.abs(outputs.arrays()[1][-1] - POSITIONS[-1]).max() < 1e-9
