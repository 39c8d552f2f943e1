"""``info`` and ``verify`` of real node logs: parameter changes, inputs refused, peaks."""

from pathlib import Path
import re
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped
import numpy as np
from orientation_planner.ros import messages
from orientation_planner.core import quaternion as quat
from orientation_planner.bag.records import PARAMETER_CHANGE_METADATA, SWITCH_METADATA
from orientation_planner.bag.reader import LogFiles
from orientation_planner.verification import CannotVerify, verify
import pytest
from ros_fixtures import diagnostics_of, wait_until

pytestmark = pytest.mark.ros

COMMAND = Path(sys.executable).parent / 'orientation-planner'
NS = messages.NS
SMALL = 5                                   # max_waypoints at start


def _pose_array(count, seed=0, nan=False):
    rng = np.random.default_rng(seed)
    positions = np.cumsum(rng.normal(0.0, 0.05, (count, 3)), axis=0)
    orientations = quat.from_rotvec(np.cumsum(rng.normal(0.0, 0.2, (count, 3)), axis=0))
    if nan:
        positions[1, 0] = np.nan
    return messages.pose_array_message('', positions, orientations)


def _run(*args):
    return subprocess.run([str(COMMAND), *map(str, args)], capture_output=True, text=True,
                          timeout=120)


@pytest.fixture(scope='module')
def changed_run(ros_session, tmp_path_factory):
    """
    Record a run with run-time parameter changes between its inputs; return its bag.

    Input 1 (3 waypoints) plans with the start parameters; then max_waypoints and
    segment_duration change (two changes: the parameter service sets one at a time), and input 2
    has more waypoints than the start allowed; input 3 (NaN) is refused; segment_duration
    changes again before input 4.
    """
    ros = ros_session
    record_dir = tmp_path_factory.mktemp('changed')
    planner = ros.planner('/changed', rate_hz=200.0, segment_duration=0.3,
                          max_waypoints=SMALL, record=True, record_dir=str(record_dir))
    probe = ros.probe('/changed')
    poses = probe.listen(PoseStamped, 'pose')
    diagnostics = probe.listen(DiagnosticArray, '/diagnostics')

    def counted(accepted, rejected):
        def now():
            values = diagnostics_of(diagnostics, planner) or {}
            return (int(values.get('inputs_accepted', -1)),
                    int(values.get('inputs_rejected', -1)))
        return wait_until(lambda: now() == (accepted, rejected))
    probe.publish('waypoints', _pose_array(3))
    assert counted(1, 0) and wait_until(lambda: len(poses) >= 40)
    assert all(r.successful for r in probe.set_parameters(planner, max_waypoints=20,
                                                          segment_duration=0.2))
    probe.publish('waypoints', _pose_array(8, seed=1))
    assert counted(2, 0)
    count = len(poses)
    assert wait_until(lambda: len(poses) >= count + 40)
    probe.publish('waypoints', _pose_array(3, seed=2, nan=True))
    assert counted(2, 1)
    assert all(r.successful for r in probe.set_parameters(planner, segment_duration=0.25))
    probe.publish('waypoints', _pose_array(3, seed=3))
    assert counted(3, 1)
    count = len(poses)
    assert wait_until(lambda: len(poses) >= count + 120)      # to the end and holding
    ros.remove(planner)
    bag, = record_dir.iterdir()
    return bag


def test_verify_applies_the_logged_parameter_changes(changed_run):
    report = verify(LogFiles(changed_run))
    assert report.position_error < 1e-9 and report.orientation_error < 1e-9, report.lines
    assert report.lines[-1].startswith('parameter changes applied: 3 of 3; ')
    assert ' s into the log: max_waypoints=20; ' in report.lines[-1]


def test_the_changes_are_what_verify_plans_with(changed_run):
    """A change logged with another value gives another plan: verify really applies them."""
    log = LogFiles(changed_run)
    log.metadata[f'{PARAMETER_CHANGE_METADATA}/2']['segment_duration'] = '0.21'
    report = verify(log)
    assert max(report.position_error, report.orientation_error) > 1e-3, report.lines


def test_a_missing_change_is_named_not_reported_as_a_deviation(changed_run):
    log = LogFiles(changed_run)
    del log.metadata[f'{PARAMETER_CHANGE_METADATA}/1']
    with pytest.raises(CannotVerify, match=r'switch 2 \(\d+\.\d{3} s into the log\) was planned '
                       'after parameter change 1, which is not in the log'):
        verify(log)


def test_an_unknown_parameter_in_a_change_is_named(changed_run):
    log = LogFiles(changed_run)
    log.metadata[f'{PARAMETER_CHANGE_METADATA}/3']['colour'] = '"red"'
    with pytest.raises(CannotVerify, match=r"parameter change 3 \(\d+\.\d{3} s into the log\) "
                       "sets 'colour'"):
        verify(log)


def test_a_log_without_change_records_says_so_instead_of_failing(changed_run):
    """As a log written before changes were logged: the input the node took is refused."""
    log = LogFiles(changed_run)
    for name in [n for n in log.metadata if n.startswith(PARAMETER_CHANGE_METADATA)]:
        del log.metadata[name]
    for name in [n for n in log.metadata if n.startswith(SWITCH_METADATA)]:
        del log.metadata[name]['parameter_changes']
    with pytest.raises(CannotVerify, match=f'switch 2: the node took the input on '
                       f'/changed/waypoints .* it is refused: waypoints: 8 waypoints exceed '
                       f'max_waypoints = {SMALL}'):
        verify(log)


def test_verify_exits_3_with_one_line_when_it_cannot_verify(changed_run, tmp_path):
    """The file itself, its change record renamed (metadata records are not compressed)."""
    data = b''.join(path.read_bytes() for path in changed_run.glob('*.mcap'))
    name = f'{PARAMETER_CHANGE_METADATA}/3'.encode()
    assert data.count(name) == 2                       # the record and its index
    edited = tmp_path / 'edited.mcap'
    edited.write_bytes(data.replace(name, name.replace(b'change', b'chanXe')))
    run = _run('verify', edited)
    assert run.returncode == 3, run.stdout + run.stderr
    assert run.stderr.count('\n') == 1 and run.stderr.startswith(
        'cannot verify: switch 3 '), run.stderr
    assert 'parameter change 3, which is not in the log' in run.stderr
    assert 'FAILED' not in run.stdout
    assert _run('verify', changed_run).returncode == 0


def test_info_counts_inputs_received_accepted_refused_and_taken_over(changed_run):
    run = _run('info', changed_run)
    assert run.returncode == 0, run.stderr
    lines = {line.split()[0]: line for line in run.stdout.splitlines() if line.strip()}
    assert lines['inputs'].split(None, 1)[1] == (
        '4 received: 3 accepted, 1 refused; 3 took over (1 with nothing to continue, 2 replans)')
    assert lines['parameters'].startswith('parameters    3 run-time changes: ')
    assert ' s max_waypoints=20; ' in lines['parameters']
    assert ' s segment_duration=0.2; ' in lines['parameters']
    assert lines['parameters'].endswith(' s segment_duration=0.25')


def test_diagnostics_max_omega_is_not_below_what_the_ticks_reach(ros):
    """1 kHz ticks over a 3 s plan sample it three times as densely as the display samples."""
    planner = ros.planner('/peak', rate_hz=1000.0, segment_duration=1.0)
    probe = ros.probe('/peak')
    twists = probe.listen(TwistStamped, 'twist')
    diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
    probe.publish('waypoints', _pose_array(4, seed=5))
    assert wait_until(lambda: (diagnostics_of(diagnostics, planner) or {}).get('state') ==
                      'holding', timeout=30.0)
    count = len(diagnostics)
    assert wait_until(lambda: len(diagnostics) > count, timeout=30.0)   # after the last block
    omega = np.array([[m.twist.angular.x, m.twist.angular.y, m.twist.angular.z]
                      for _, m in twists])
    reached = np.linalg.norm(omega, axis=1).max()
    counts = planner._counts        # the plan's 3000 ticks went out, or were counted missed
    assert counts.ticks_published + counts.ticks_missed > 3000 and reached > 0.1
    assert float(diagnostics_of(diagnostics, planner)['max_omega']) >= reached


REMAPS = {'waypoints': '/goals', 'waypoint_trajectory': '/goal_trajectory',
          'speed_scaling': '/factor', 'pose': '/robot_pose', 'twist': '/robot_twist',
          'accel': '/robot_accel'}


def test_a_log_of_remapped_inputs_and_outputs_is_verified_and_its_inputs_counted(ros, tmp_path):
    """Inputs and outputs are found by their logged types, under any name."""
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64
    from orientation_planner.bag.summary import INPUT_TYPES
    from orientation_planner.ros.node import PlannerNode
    from orientation_planner.ros.messages import InputKind
    assert set(INPUT_TYPES) == {kind.value for kind in InputKind}
    arguments = ['--ros-args'] + [part for name, target in REMAPS.items()
                                  for part in ('-r', f'{name}:={target}')]
    planner = ros.add(PlannerNode(namespace='/remapped', context=ros.context, cli_args=arguments,
                                  parameter_overrides=[
                                      Parameter('rate_hz', value=200.0),
                                      Parameter('segment_duration', value=0.3),
                                      Parameter('record', value=True),
                                      Parameter('record_dir', value=str(tmp_path))]))
    probe = ros.probe('/remapped')
    poses = probe.listen(PoseStamped, '/robot_pose')
    diagnostics = probe.listen(DiagnosticArray, '/diagnostics')

    def accepted(count):
        values = diagnostics_of(diagnostics, planner) or {}
        return values.get('inputs_accepted') == str(count)
    probe.publish('/goals', _pose_array(3))
    assert wait_until(lambda: accepted(1) and len(poses) >= 20, timeout=10.0)
    probe.publish('/goals', _pose_array(3, nan=True))              # refused
    probe.publish('/factor', Float64(data=0.5))
    positions, orientations = messages.pose_arrays(_pose_array(3, seed=1).poses)
    probe.publish('/goal_trajectory', messages.trajectory_message(
        '', 'tool0', np.array([0, 400, 800]) * 1_000_000, positions, orientations))
    assert wait_until(lambda: accepted(2) and planner._counts.inputs_rejected == 1,
                      timeout=10.0)
    assert wait_until(lambda: len(poses) >= 200, timeout=20.0)
    ros.remove(planner)
    bag, = tmp_path.iterdir()
    log = LogFiles(bag)
    assert {'/goals', '/goal_trajectory', '/factor', '/robot_pose', '/robot_twist',
            '/robot_accel'} <= set(log.topics)
    report = verify(log)
    assert report.position_error < 1e-9 and report.orientation_error < 1e-9, report.lines
    assert report.derivative_error < 1e-6, report.lines
    text = '\n'.join(report.lines)
    counts = [int(re.search(pattern, text).group(1)) for pattern in (
        r'poses compared +(\d+)', r'\((\d+) twists', r'\((\d+) accels')]
    assert min(counts) >= 200, report.lines
    counted = ('inputs        3 received: 2 accepted, 1 refused; 2 took over (1 with nothing '
               'to continue, 1 replans)')
    assert counted in report.lines
    run = _run('info', bag)
    assert run.returncode == 0, run.stderr
    assert counted in run.stdout.splitlines()
    assert 'speed factors 1 received: 1 accepted, 0 refused' in run.stdout.splitlines()
