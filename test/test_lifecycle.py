"""
The planner as a lifecycle (managed) node, driven by real change_state and get_state calls.

A test client calls the node's lifecycle services over loopback DDS by transition id, as nav2's
lifecycle manager does. Waits are on conditions; "nothing more was published" is checked
after the node's own count of published ticks has arrived and two more diagnostics (1 Hz)
came, a grace period counted in messages rather than in seconds.
"""

import os
import signal
import subprocess

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped, PoseStamped, TwistStamped
from lifecycle_msgs.msg import Transition, TransitionEvent
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
import numpy as np
from orientation_planner.bag.reader import LogFiles, read_log
from orientation_planner.bag.summary import input_lines
from orientation_planner.core import quaternion as quat
from orientation_planner.ros import messages
from orientation_planner.ros.log_messages import decode
from orientation_planner.verification import verify_log
import pytest
import rclpy
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from ros_fixtures import (ANSWER_TIMEOUT, CALL_ATTEMPTS, call_service, diagnostics_of,
                          header_stamps, missed_ticks, planner_command, wait_until)

pytestmark = pytest.mark.ros

NS = messages.NS
POSITIONS = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0], [0.5, 0.4, 0.2]])
ORIENTATIONS = quat.from_rotvec([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [0.1, 0.6, 1.0]])
HOLD = [0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0]
T = Transition
#: The state each transition leads to when it is made.
GOALS = {T.TRANSITION_CONFIGURE: 'inactive', T.TRANSITION_CLEANUP: 'unconfigured',
         T.TRANSITION_ACTIVATE: 'active', T.TRANSITION_DEACTIVATE: 'inactive',
         T.TRANSITION_UNCONFIGURED_SHUTDOWN: 'finalized',
         T.TRANSITION_INACTIVE_SHUTDOWN: 'finalized', T.TRANSITION_ACTIVE_SHUTDOWN: 'finalized'}


class Manager:
    """Lifecycle service calls on one node, by transition id (as nav2's lifecycle manager)."""

    def __init__(self, ros, node_name):
        """Create the client node and wait for ``node_name``'s services."""
        self.node = ros.add(rclpy.create_node('manager', context=ros.context,
                                              start_parameter_services=False))
        self._change = self.node.create_client(ChangeState, f'{node_name}/change_state')
        self._get = self.node.create_client(GetState, f'{node_name}/get_state')
        self._available = self.node.create_client(GetAvailableTransitions,
                                                  f'{node_name}/get_available_transitions')
        assert all(client.wait_for_service(20.0)
                   for client in (self._change, self._get, self._available))

    def change(self, transition_id, label=''):
        """
        Ask for a transition; return its response's success.

        Not idempotent, so not simply sent again (call_service): where its answer is lost, the
        state tells whether it was made; if the state did not move, it is asked again.
        """
        request = ChangeState.Request(transition=Transition(id=transition_id, label=label))
        for _ in range(CALL_ATTEMPTS):
            before = self.state()
            future = self._change.call_async(request)
            if wait_until(future.done, timeout=ANSWER_TIMEOUT):
                return future.result().success
            self._change.remove_pending_request(future)
            after = self.state()
            if after != before:
                return after == GOALS.get(transition_id)
        raise AssertionError(f'change_state {transition_id}: no answer to {CALL_ATTEMPTS} calls')

    def state(self):
        """Return the node's state label."""
        return call_service(self._get, GetState.Request()).current_state.label

    def available(self):
        """Return the labels of the transitions the node's state has."""
        return {t.transition.label for t in call_service(
            self._available, GetAvailableTransitions.Request()).available_transitions}


def _pose_array(positions=POSITIONS):
    return messages.pose_array_message('', positions, ORIENTATIONS, 0)


def _outputs(probe):
    """Subscribe to pose, twist, accel, /diagnostics and rejected_inputs (they exist)."""
    return (probe.listen(PoseStamped, 'pose'), probe.listen(TwistStamped, 'twist'),
            probe.listen(AccelStamped, 'accel'), probe.listen(DiagnosticArray, '/diagnostics'),
            probe.listen(DiagnosticArray, 'rejected_inputs'))


def _diagnostics(log, planner, **expected):
    """Wait for diagnostics of ``planner`` whose values include ``expected``; return them."""
    def matching():
        values = diagnostics_of(log, planner)
        return values if values and all(values.get(k) == v for k, v in expected.items()) else None
    values = wait_until(matching, timeout=10.0)
    assert values, f'no diagnostics with {expected}; last: {diagnostics_of(log, planner)}'
    return values


def _nothing_more(planner, diagnostics, *logs):
    """Every tick the node counts published arrived, and no more after two diagnostics."""
    published = planner._counts.ticks_published
    assert wait_until(lambda: all(len(log) >= published for log in logs), timeout=10.0)
    seen = len(diagnostics)
    assert wait_until(lambda: len(diagnostics) >= seen + 2, timeout=10.0)
    assert [len(log) for log in logs] == [published] * len(logs)
    assert planner._counts.ticks_published == published


def _poses(log):
    stamps = np.array(header_stamps(log))
    p = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in log])
    q = quat.from_xyzw(np.array([[m.pose.orientation.x, m.pose.orientation.y,
                                  m.pose.orientation.z, m.pose.orientation.w] for _, m in log]))
    return stamps, p, q


def _speeds(log):
    return np.array([np.linalg.norm([m.twist.linear.x, m.twist.linear.y, m.twist.linear.z,
                                     m.twist.angular.x, m.twist.angular.y, m.twist.angular.z])
                     for _, m in log])


def _topics(planner):
    return {publisher.topic_name for publisher in planner.publishers} | {
        subscription.topic_name for subscription in planner.subscriptions}


def _finished(bag):
    """Assert ``bag`` is a finished bag the reader reads whole and verify passes; the log."""
    assert (bag / 'metadata.yaml').is_file()
    log = read_log(bag)
    assert not log.truncated, log.truncated_files
    report = verify_log(bag)
    assert report.position_error < 1e-9 and report.orientation_error < 1e-9, report.lines
    return log


def test_configure_activate_deactivate_activate_cleanup(ros, tmp_path):
    planner = ros.planner('/lc', autostart=False, rate_hz=100.0, segment_duration=2.0,
                          record=True, record_dir=str(tmp_path))
    manager = Manager(ros, '/lc/orientation_planner')
    events = ros.probe('/lc').listen(TransitionEvent, 'orientation_planner/transition_event')
    assert manager.state() == 'unconfigured' and planner.lifecycle_state == 'unconfigured'
    assert not {'/lc/pose', '/lc/waypoints'} & _topics(planner) and not list(tmp_path.iterdir())

    assert manager.change(T.TRANSITION_CONFIGURE) and manager.state() == 'inactive'
    bag, = tmp_path.iterdir()                   # the bag opens at configure
    probe = ros.probe('/lc')
    poses, twists, accels, diagnostics, records = _outputs(probe)
    _diagnostics(diagnostics, planner, lifecycle='inactive', message='inactive')
    probe.publish('waypoints', _pose_array())   # refused, with a record
    assert wait_until(lambda: records)
    status = records[0][1].status[0]
    values = {kv.key: kv.value for kv in status.values}
    assert status.message.startswith('inactive: ') and values['unread'] == 'true'
    assert planner._counts.inputs_rejected == 1 and planner._counts.inputs_accepted == 0
    _nothing_more(planner, diagnostics, poses, twists, accels)
    assert not poses

    assert manager.change(T.TRANSITION_ACTIVATE) and manager.state() == 'active'
    probe.publish('waypoints', _pose_array())   # a 4 s plan
    assert wait_until(lambda: len(twists) >= 30)
    assert manager.change(T.TRANSITION_DEACTIVATE) and manager.state() == 'inactive'
    _nothing_more(planner, diagnostics, poses, twists, accels)
    stopped = len(poses)
    assert _speeds(twists)[-1] > 0.0            # deactivated while moving
    stamps, p, q = _poses(poses)
    assert missed_ticks(stamps, NS // 100) <= planner._counts.ticks_missed

    assert manager.change(T.TRANSITION_ACTIVATE)
    assert wait_until(lambda: min(len(poses), len(twists)) >= stopped + 20)
    stamps, p, q = _poses(poses)
    # The last commanded pose, held at rest: no jump back into the plan that went on.
    np.testing.assert_array_equal(p[stopped:], np.tile(p[stopped - 1], (len(p) - stopped, 1)))
    assert np.abs(quat.multiply(quat.conjugate(q[stopped - 1]), q[stopped:])[:, 1:]).max() < 1e-12
    assert not np.any(_speeds(twists)[stopped:])
    assert stamps[stopped] > stamps[stopped - 1]
    assert missed_ticks(stamps[stopped:], NS // 100) <= planner._counts.ticks_missed
    values = _diagnostics(diagnostics, planner, plan_source='held', lifecycle='active')
    assert float(values['continuity_position']) < 1e-12
    assert float(values['continuity_velocity']) > 0.0     # the stop is reported

    assert manager.change(T.TRANSITION_DEACTIVATE) and manager.change(T.TRANSITION_CLEANUP)
    assert manager.state() == 'unconfigured'
    log = _finished(bag)
    assert len(log.on('pose')) == planner._counts.ticks_published == len(poses)
    assert any('2 received: 1 accepted, 1 refused (1 unread' in line
               for line in input_lines(LogFiles(bag), decode))
    assert not {'/lc/pose', '/lc/waypoints'} & _topics(planner)
    labels = {(e.start_state.label, e.goal_state.label) for _, e in events}
    assert {('configuring', 'inactive'), ('activating', 'active'), ('deactivating', 'inactive'),
            ('cleaningup', 'unconfigured')} <= labels, labels


def test_configure_again_opens_a_new_bag_and_shutdown_from_active_finishes_it(ros, tmp_path):
    planner = ros.planner('/again', autostart=False, rate_hz=100.0, segment_duration=0.3,
                          record=True, record_dir=str(tmp_path))
    manager = Manager(ros, '/again/orientation_planner')
    for transition in (T.TRANSITION_CONFIGURE, T.TRANSITION_CLEANUP, T.TRANSITION_CONFIGURE,
                       T.TRANSITION_ACTIVATE):
        assert manager.change(transition), transition
    probe = ros.probe('/again')
    poses, twists, accels, _, _ = _outputs(probe)
    probe.publish('waypoints', _pose_array())
    assert wait_until(lambda: len(poses) >= 30)
    assert manager.change(T.TRANSITION_ACTIVE_SHUTDOWN)
    assert manager.state() == 'finalized'
    first, second = sorted(tmp_path.iterdir())      # by name: the time, then _1
    assert (first / 'metadata.yaml').is_file() and not read_log(first).on('pose')
    log = _finished(second)
    published = planner._counts.ticks_published
    assert len(log.on('pose')) == published and len(log.on('waypoints')) == 1
    # The topics are gone, and every tick counted reached the subscriber: nothing after.
    assert not {'/again/pose', '/again/waypoints'} & _topics(planner)
    assert wait_until(lambda: min(len(poses), len(twists), len(accels)) >= published)
    assert len(poses) == len(twists) == len(accels) == published


def test_a_transition_the_state_lacks_is_refused(ros):
    planner = ros.planner('/bad_transition', autostart=False, initial_pose=HOLD)
    manager = Manager(ros, '/bad_transition/orientation_planner')
    assert manager.available() == {'configure', 'shutdown'}
    for transition in (T.TRANSITION_ACTIVATE, T.TRANSITION_DEACTIVATE, T.TRANSITION_CLEANUP,
                       T.TRANSITION_ACTIVE_SHUTDOWN, 99):
        assert not manager.change(transition), transition
        assert manager.state() == 'unconfigured'        # and the node's executor runs on
    assert not manager.change(0, 'activate')            # by label, as ros2 lifecycle set
    assert manager.change(T.TRANSITION_CONFIGURE)
    assert not manager.change(T.TRANSITION_CONFIGURE) and manager.state() == 'inactive'
    assert manager.change(T.TRANSITION_ACTIVATE)
    assert wait_until(lambda: planner._counts.ticks_published >= 5)
    assert not manager.change(T.TRANSITION_CLEANUP) and manager.state() == 'active'


def test_speed_factors_before_the_first_activate_and_a_rest_held_at_factor_0(ros):
    # A factor on the topic and one by parameter while configured and never active: taken (no
    # ticks yet, so the ramp starts now) and in force once active. The initial pose at factor 0
    # is at rest: holding, and a deactivate leaves it as it is (no held plan replaces it).
    from std_msgs.msg import Float64
    planner = ros.planner('/lc_factor', autostart=False, initial_pose=HOLD, rate_hz=100.0,
                          speed_scaling_ramp=0.05)
    manager = Manager(ros, '/lc_factor/orientation_planner')
    assert manager.change(T.TRANSITION_CONFIGURE)
    probe = ros.probe('/lc_factor')
    poses, twists, _, diagnostics, _ = _outputs(probe)
    probe.publish('speed_scaling', Float64(data=0.5))
    assert wait_until(lambda: planner._counts.speed_scalings_accepted == 1)
    assert planner.set_parameters([Parameter('speed_scaling', value=0.0)])[0].successful
    assert manager.state() == 'inactive'        # the executor ran on
    assert manager.change(T.TRANSITION_ACTIVATE)
    _diagnostics(diagnostics, planner, lifecycle='active', state='holding', speed_scaling='0',
                 speed_scaling_target='0')
    assert wait_until(lambda: len(poses) >= 5)
    assert manager.change(T.TRANSITION_DEACTIVATE) and manager.change(T.TRANSITION_ACTIVATE)
    values = _diagnostics(diagnostics, planner, lifecycle='active', state='holding')
    assert values['plan_source'] == 'initial_pose'
    assert wait_until(lambda: len(poses) >= 10)
    stamps, p, q = _poses(poses)
    np.testing.assert_array_equal(p, np.tile(HOLD[:3], (len(p), 1)))
    assert not np.any(_speeds(twists))


def test_a_bad_parameter_fails_configure_and_leaves_the_node_unconfigured(ros, capfd):
    planner = ros.planner('/bad_configure', autostart=False, orientation_method='bogus',
                          initial_pose=HOLD)
    manager = Manager(ros, '/bad_configure/orientation_planner')
    assert not manager.change(T.TRANSITION_CONFIGURE)
    assert manager.state() == 'unconfigured'
    assert 'configure failed, still unconfigured: bad parameters: orientation_method' in (
        capfd.readouterr().err)
    assert not {'/bad_configure/pose'} & _topics(planner)
    planner.set_parameters([Parameter('orientation_method', value='slerp')])
    assert manager.change(T.TRANSITION_CONFIGURE) and manager.change(T.TRANSITION_ACTIVATE)
    assert wait_until(lambda: planner._counts.ticks_published >= 5)


def test_autostart_configures_and_activates_and_a_destroyed_node_leaves_the_graph(ros):
    planner = ros.planner('/autostart', initial_pose=HOLD)
    manager = Manager(ros, '/autostart/orientation_planner')
    assert manager.state() == 'active'
    assert wait_until(lambda: planner._counts.ticks_published >= 5)

    def listed():
        return ('orientation_planner', '/autostart') in (
            manager.node.get_node_names_and_namespaces())
    assert listed()
    ros.remove(planner)
    assert wait_until(lambda: not listed(), timeout=20.0)


def test_use_sim_time_ticks_on_clock_only_while_active(ros):
    planner = ros.planner('/lc_sim', autostart=False, use_sim_time=True, rate_hz=100.0,
                          initial_pose=HOLD)
    manager = Manager(ros, '/lc_sim/orientation_planner')
    assert manager.change(T.TRANSITION_CONFIGURE)
    probe = ros.probe('/lc_sim')
    poses = probe.listen(PoseStamped, 'pose')
    clock = probe.node.create_publisher(Clock, '/clock', 10)
    assert wait_until(lambda: clock.get_subscription_count() > 0)
    sim = [1000 * NS]

    def advance(steps):             # 2 ms of sim time a step
        for _ in range(steps):
            sim[0] += 2_000_000
            clock.publish(Clock(clock=messages.to_stamp(sim[0])))
            wait_until(lambda: planner.get_clock().now().nanoseconds >= sim[0], timeout=1.0)
    advance(50)
    assert planner._counts.ticks_published == 0
    assert manager.change(T.TRANSITION_ACTIVATE)
    advance(100)
    assert wait_until(lambda: len(poses) >= 20)
    assert manager.change(T.TRANSITION_DEACTIVATE)
    published = planner._counts.ticks_published
    advance(100)
    assert planner._counts.ticks_published == published
    assert wait_until(lambda: len(poses) >= published)
    stamps = np.array(header_stamps(poses))
    assert len(stamps) == published and np.all(stamps > 1000 * NS) and np.all(stamps <= sim[0])
    assert np.all(np.diff(stamps) % (NS // 100) == 0)


@pytest.mark.parametrize('ending', ['SIGINT', 'shutdown'])
def test_the_executable_waits_for_a_lifecycle_manager(ros, tmp_path, ending):
    namespace = f'/lc_process_{ending.lower()}'
    process = subprocess.Popen(
        planner_command() + ['--ros-args', '-r', f'__ns:={namespace}', '-p',
                             'autostart:=false', '-p', 'rate_hz:=100.0', '-p',
                             'segment_duration:=0.3', '-p', f'record_dir:={tmp_path}'],
        env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        manager = Manager(ros, f'{namespace}/orientation_planner')
        assert manager.state() == 'unconfigured'
        probe = ros.probe(namespace)
        assert probe.node.count_publishers('pose') == 0 and not list(tmp_path.iterdir())
        assert manager.change(T.TRANSITION_CONFIGURE) and manager.change(T.TRANSITION_ACTIVATE)
        poses = probe.listen(PoseStamped, 'pose')
        probe.publish('waypoints', _pose_array())
        assert wait_until(lambda: len(poses) >= 40)
        if ending == 'SIGINT':
            process.send_signal(signal.SIGINT)
        else:
            assert manager.change(T.TRANSITION_ACTIVE_SHUTDOWN)
        _, err = process.communicate(timeout=20.0)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, err
    assert 'Traceback' not in err and 'waypoints accepted' in err
    bag, = tmp_path.iterdir()
    log = _finished(bag)
    assert len(log.on('pose')) >= 40 and len(log.on('waypoints')) == 1
