"""
The planner node ``orientation_planner``: timed waypoints in, pose, twist and accel out.

PlannerNode wires the parts: the parameters (parameters.py), the inputs (inputs.py), planned by
the Replanner (replanner.py) and served by the Ticker (ticker.py, where the threads and what
each owns are written down), the recorder, planned_path, markers and the diagnostics. Every
input passes through ``_on_input`` and every other output through ``_publish`` or the ticker:
the recorder hooks in there. An input refused before it is read, like every rejected input,
gets a short record on ``rejected_inputs`` (published and recorded) that says what came and why.
``main`` runs the node as a process.

It is a lifecycle (managed) node. The constructor declares the parameters; configure checks
them (a bad one: FAILURE, still unconfigured), creates the topics, the ticker and the bag;
activate starts the ticks (pose, twist and accel are lifecycle publishers as well);
deactivate stops them, and a plan still moving is replaced by its last commanded pose held at
rest (Ticker.hold_still), served from the next activate; inputs while inactive are refused with
a record. Cleanup and shutdown finish the bag and destroy what configure created; configure
again opens a new bag. ``autostart`` (default true) configures and activates in the
constructor, as ``ros2 run`` users expect.
"""

import ctypes
from dataclasses import asdict, dataclass, replace
import functools
import gc
import os
import signal
import sys
import threading
import time
import traceback
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped, PoseStamped, TwistStamped
from nav_msgs.msg import Path
import numpy as np
import rclpy
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from . import messages
from ..bag.records import (HELD, PARAMETERS_METADATA, ParameterChange, parameters_record,
                           SpeedScaling, Switch)
from ..bag.recorder import BagRecorder, msg_type_of
from ..core.replan import Continuity, initial_hold, NS, Trajectory
from ..core.scaling import check_factor
from .environment import ensure_ament_prefix
from ..errors import clip, PlanningError
from .inputs import InputTopic, INPUT_TOPICS, NEWEST, refusal, Rejection
from .parameters import NodeParameters
from .plan import Figures, INITIAL_POSE, Plan
from .replanner import Replanner
from .tick_log import BAG_FLUSH_PERIOD, TickLog
from .ticker import Counts, Ticker

DISPLAY_SAMPLES = 1000      # plan samples for planned_path, markers and max |omega|
PATH_POSES = 100            # poses in planned_path
FRAMES = 20                 # orientation frames in markers
AXIS_SHARE = 0.1            # marker axis length / the plan's largest extent...
AXIS_MIN = 0.05             # ... but at least this, m
DIAGNOSTICS_PERIOD = 1.0    # s, the diagnostics timer's
MISSED_WINDOW = 0.9         # s, the missed-ticks marks' least spacing (timer jitter: < 1 s)
STOP_POLL = 0.1             # s: main() looks for a stop signal at least this often
STOP_TIMEOUT = 5.0          # s: destroy_node waits this long for the tick thread
SWITCH_INTERVAL = 1e-4      # s, sys.setswitchinterval of the node's process (main)
#: glibc mallopt of the node's process (main): blocks up to LARGE_BLOCK bytes come from the heap
#: and freed memory up to twice that stays there (glibc's own adaptive bounds, fixed).
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
LARGE_BLOCK = 32 << 20
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)


@dataclass(frozen=True, slots=True)
class Entities:
    """A node's publishers, subscriptions and timers at one moment (what configure adds)."""

    publishers: frozenset
    subscriptions: frozenset
    timers: frozenset

    @classmethod
    def of(cls, node: LifecycleNode) -> 'Entities':
        """Return the entities ``node`` has now."""
        return cls(frozenset(node.publishers), frozenset(node.subscriptions),
                   frozenset(node.timers))


@dataclass(frozen=True, slots=True)
class MissedMark:
    """The ticks_missed count at a 1 Hz diagnostics, and when it was taken (ns)."""

    count: int
    at_ns: int


def _logged(transition: Callable) -> Callable:
    """Log the traceback of a transition callback that raises (rclpy only returns ERROR)."""
    @functools.wraps(transition)
    def logged(node: 'PlannerNode', state: LifecycleState) -> TransitionCallbackReturn:
        try:
            return transition(node, state)
        except Exception:                   # noqa: B902 - rclpy turns it into ERROR
            node.get_logger().error(f'{transition.__name__}: {traceback.format_exc()}')
            raise
    return logged


class PlannerNode(LifecycleNode):
    """The ``orientation_planner`` node (see the module docstring); ``kwargs`` go to Node."""

    def __init__(self, **kwargs) -> None:
        """
        Declare the parameters; with ``autostart`` configure and activate.

        PlanningError: a bad parameter with ``autostart`` (without it configure fails).
        """
        super().__init__('orientation_planner', **kwargs)
        self._params = NodeParameters(self, self._on_parameters)
        self._sim_time = self.get_parameter('use_sim_time').value
        self._refuse_transitions_not_available()
        self._ticker = self._recorder = self._configured = None
        self._configure_error = None        # why the last configure failed
        if not self.get_parameter('autostart').value:
            self.get_logger().info('autostart false: unconfigured, waiting for change_state '
                                   '(configure, then activate)')
            return
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise self._configure_error or RuntimeError('configure failed (see the log)')
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            raise RuntimeError('activate failed (see the log)')

    @_logged
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Check the parameters -> Config (FAILURE if bad); create the topics, ticker and bag."""
        try:
            config = self._params.load()
        except PlanningError as error:
            self._configure_error = error
            self.get_logger().error(f'configure failed, still unconfigured: bad parameters: '
                                    f'{error}')
            return TransitionCallbackReturn.FAILURE
        self._configure_error = None
        self._configured = Entities.of(self)    # what is made from here on: _tear_down's
        # The periodic outputs go without rclpy's default QoS-event handlers: every handler is a
        # waitable that the executor rebuilds its wait set with (bench/results/costs.md).
        quiet = PublisherEventCallbacks(use_default_callbacks=False)
        state_pubs = tuple(self.create_lifecycle_publisher(msg_type, topic, 10,
                                                           event_callbacks=quiet)
                           for msg_type, topic in ((PoseStamped, 'pose'),
                                                   (TwistStamped, 'twist'),
                                                   (AccelStamped, 'accel')))
        self._path_pub = self.create_publisher(Path, 'planned_path', LATCHED)
        self._trajectory_pub = self.create_publisher(MultiDOFJointTrajectory,
                                                     'planned_trajectory', LATCHED)
        self._markers_pub = self.create_publisher(MarkerArray, 'markers', LATCHED)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10,
                                                      event_callbacks=quiet)
        self._rejected_pub = self.create_publisher(DiagnosticArray, 'rejected_inputs', 10)
        self._inputs = {topic: InputTopic(self.create_subscription(
            msg_type, topic, lambda data, info, topic=topic: self._on_input(topic, data, info),
            NEWEST, raw=True), read) for topic, msg_type, read in INPUT_TOPICS}
        self._scaling_sub = self.create_subscription(Float64, 'speed_scaling',
                                                     self._on_speed_scaling, 10)
        self._factor_error = False          # the error in the diagnostics is a bad factor's
        self._recorder = self._open_recorder(state_pubs) if config.record else None
        # The names as resolved in the graph (namespace, remappings), as logs and diagnostics
        # give them.
        self._state_topics = tuple(p.topic_name for p in state_pubs)
        tick_log = (None if self._recorder is None else TickLog(
            self._recorder, self._state_topics, config.frame_id, config.body_frame))
        self._counts = Counts()
        self._rejection = None              # the last rejected input
        self._error = None                  # the same, while no input was accepted since
        # ticks_missed at two 1 Hz diagnostics at least MISSED_WINDOW apart (_every_second):
        # misses since the first are reported, so for about a diagnostics period at least.
        self._missed_since = self._missed_last = MissedMark(0, self._now_ns())
        self._diagnostics_due = threading.Event()   # a plan took over: the ticks publish them
        self._diagnostics_lock = threading.Lock()   # one thread at a time publishes them
        hold = initial_hold(config)
        self._ticker = Ticker(self, config, self._counts, state_pubs, tick_log,
                              None if hold is None else Plan(hold, 0, INITIAL_POSE, 1, None),
                              self._on_switch, self._after_tick, self._now_ns, self._sim_time)
        self._replanner = Replanner(self._ticker, self._inputs, self._params, self._now_ns)
        if self._recorder is not None:      # the factor schedule at start, for verify
            schedule = self._ticker.schedule
            self._recorder.add_metadata(*SpeedScaling(
                0, schedule.base_ns, schedule.factor, schedule.base_ns, schedule.base_ns,
                config.speed_scaling_ramp, 'speed_scaling parameter').record())
        self.create_timer(DIAGNOSTICS_PERIOD, self._every_second)
        if hold is not None:
            self._display(self._ticker.served)
        return super().on_configure(state)

    @_logged
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start the ticks: the served plan, or the pose held at the deactivate."""
        result = super().on_activate(state)     # the lifecycle publishers first
        config = self._params.config
        self._ticker.start()
        twist = ('' if config.body_frame is None
                 else f', twist and accel in {clip(repr(config.body_frame))} axes')
        self.get_logger().info(
            f'serving {self._state_topics[0]} at {config.rate_hz:g} Hz in frame '
            f'{clip(repr(config.frame_id))}{twist}, replan {config.replan}, ticks from '
            f'{"/clock (use_sim_time)" if self._sim_time else "a thread on the system clock"}')
        self._publish_diagnostics()
        return result

    @_logged
    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the ticks; hold a plan still moving where it was, drop a pending one."""
        self._stop_ticks()
        held = self._ticker.hold_still(self._now_ns(), self._params.changes)
        if held is not None:
            self.get_logger().info(
                'deactivated while moving: from the next activate the last commanded pose '
                f'(t = {held.start_ns / NS:.3f}) is held at rest')
            self._display(held)
        self._publish_diagnostics()
        return super().on_deactivate(state)

    @_logged
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Finish the bag and destroy what configure created."""
        self._tear_down()
        return super().on_cleanup(state)

    @_logged
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """From any state: stop the ticks, finish the bag, destroy what configure created."""
        self._tear_down()
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Tear down after a transition raised: back to unconfigured."""
        self._tear_down()
        return super().on_error(state)

    @property
    def lifecycle_state(self) -> str:
        """Return the lifecycle state's label: unconfigured, inactive, active, finalized."""
        return self._state_machine.current_state[1]

    def _refuse_transitions_not_available(self) -> None:
        """
        Answer change_state for a transition the current state lacks with success false.

        rclpy's own service raises out of the executor for an unavailable transition id (a
        label it refuses); rclcpp's logs and answers false, as this does.
        """
        service = self._service_change_state
        change_state = service.callback

        def guarded(request, response):
            wanted = request.transition
            if any((label == wanted.label) if wanted.label else (number == wanted.id)
                   for number, label, *_ in self._state_machine.available_transitions):
                return change_state(request, response)
            self.get_logger().error(
                f'change_state: no transition {wanted.label or wanted.id} from '
                f'{self.lifecycle_state}: refused')
            response.success = False
            return response
        service.callback = guarded

    def _on_parameters(self, parameters: list[Parameter]) -> None:
        """Executor: a run-time change was applied; log it for verify, pass it on to the ticks."""
        config = self._params.config
        if self._recorder is not None:      # verify applies it to the inputs planned after it
            self._recorder.add_metadata(*ParameterChange(
                self._params.changes, self._now_ns(),
                {p.name: p.value for p in parameters}).record())
        self._ticker.hold_after_end = config.hold_after_end
        if any(p.name == 'speed_scaling' for p in parameters):     # a new target
            self._set_factor('speed_scaling parameter', config.speed_scaling, self._now_ns())
        if any(p.name == 'rate_hz' for p in parameters):
            self._ticker.set_rate(config.rate_hz)
            self.get_logger().info(f'rate_hz now {config.rate_hz:g}')

    # --- inputs --------------------------------------------------------------------------------

    def _on_input(self, topic: str, data: bytes, info: dict) -> None:
        """Take one waypoint message (CDR bytes and rclpy's MessageInfo dict); never raises."""
        began = time.perf_counter()
        now = self._now_ns()
        source = self._inputs[topic]
        self._counts.inputs_coalesced += source.coalesced(info.get('publication_sequence_number'))
        extent = source.extent(data)
        refused = (refusal(self._params.config, extent, source.kind) if self._ticker.running
                   else 'inactive: inputs are refused until the node is activated')
        if refused is not None:             # not decoded, not recorded: a record says why
            self._reject(topic, refused, now, extent, unread=True)
            return
        try:
            plan, note = self._replanner.accept(topic, data, now, extent.header)
        except PlanningError as error:
            self._record_input(source, data, now)
            self._reject(topic, str(error), now, extent)
            return
        except Exception as error:          # noqa: B902 - a bug must not stop the node
            self._record_input(source, data, now)
            self.get_logger().error(traceback.format_exc())
            self._reject(topic, f'internal error: {clip(repr(error))}', now, extent)
            return
        plan.figures = Figures(planning_s=time.perf_counter() - began)
        self._counts.inputs_accepted += 1
        self._error = None
        self._ticker.let_start(plan)
        try:
            try:
                trajectory = self._handed_over(plan)
            finally:        # not in the planning time, nor before what the ticks may wait for
                self._record_input(source, data, now)
            self.get_logger().info(
                f'{source.subscription.topic_name}: {plan.waypoints} waypoints accepted, '
                f'{trajectory.duration:.3f} s from t = {plan.start_ns / NS:.3f} '
                f'(in {(plan.start_ns - now) / NS:.3f} s), '
                f'{self._params.config.replan}{note}')
            if plan.start_offset is not None and plan.start_offset.far:
                self.get_logger().warning(f'{topic}: {plan.start_offset.describe()}')
            self._display(plan)
            self._publish_diagnostics()
        except Exception:                   # noqa: B902 - the plan is taken; report the bug
            self.get_logger().error(traceback.format_exc())

    def _record_input(self, source: InputTopic, data: bytes, received_ns: int) -> None:
        """Record an input read (planned or refused), stamped when it came."""
        if self._recorder is not None:
            self._recorder.write(source.subscription.topic_name, data, received_ns)

    def _on_speed_scaling(self, msg: Float64) -> None:
        """Executor: a speed factor on the topic; recorded, then taken or refused."""
        now = self._now_ns()
        if self._recorder is not None:
            self._recorder.write(self._scaling_sub.topic_name, msg, now)
        self._set_factor(self._scaling_sub.topic_name, msg.data, now)

    def _set_factor(self, source: str, value: float, now: int) -> None:
        """Ramp the speed factor to ``value`` from the next tick, or refuse a bad one."""
        try:
            target = check_factor('speed_scaling', value)
        except PlanningError as error:
            self._reject('speed_scaling', str(error), now, messages.InputExtent(
                len(messages.CDR_LE) + 8))
            self._factor_error = True
            return
        config = self._params.config
        ramp = config.speed_scaling_ramp
        retarget = self._ticker.retarget(target, ramp, config.replan == 'continuous')
        self._counts.speed_scalings_accepted += 1
        if self._recorder is not None:      # verify builds the factor schedule from these
            self._recorder.add_metadata(*SpeedScaling(
                retarget.schedule.version, now, target, retarget.start_ns, retarget.fold_ns,
                ramp, source).record(), repeat=False)
        # A stream of factors (a slider) gets a log line a second and the 1 Hz diagnostics.
        self.get_logger().info(f'speed_scaling {target:g} from {source}: ramp from t = '
                               f'{retarget.start_ns / NS:.3f}', throttle_duration_sec=1.0)
        if retarget.withdrawn is not None:
            self._plan_again(retarget.withdrawn)
        if self._factor_error:              # a good factor ends a bad factor's ERROR
            self._error, self._factor_error = None, False
            self._publish_diagnostics()

    def _plan_again(self, withdrawn: Plan) -> None:
        """Plan a withdrawn pending input again: from the served state under the new factor."""
        origin = withdrawn.origin
        try:
            plan, note = self._replanner.accept(withdrawn.source, origin.data, origin.received_ns)
        except PlanningError as error:
            self._reject(withdrawn.source, f'planned again at a speed change: {error}',
                         origin.received_ns, messages.input_extent(origin.data))
            return
        plan.figures = withdrawn.figures
        self._ticker.let_start(plan)
        self._handed_over(plan)     # the direct path plans it where the factor stays 1
        self.get_logger().info(f'{withdrawn.source}: the pending input planned again from the '
                               f'state at its start under the new speed factor{note}')

    def _handed_over(self, plan: Plan) -> Trajectory:
        """
        Do what planning left for after the hand-over of ``plan`` -> its trajectory.

        Build the trajectory if the direct path deferred it (the tick thread's refill and its
        diagnostics wait for it: Plan.refill, _after_tick), free the replaced plans, allocate
        what the next input fills (Replanner.prepare).
        """
        trajectory = plan.trajectory
        self._ticker.free_retired()
        self._replanner.prepare()
        return trajectory

    def _reject(self, topic: str, reason: str, now: int, extent: messages.InputExtent,
                unread: bool = False) -> None:
        """
        Count, log and report a rejected input, and publish its record on rejected_inputs.

        The record (a DiagnosticArray stamped at receipt) gives the input's topic, size, pose
        count and whether it was refused ``unread`` (then the bag holds the record only).
        """
        if topic in self._inputs:
            self._counts.inputs_rejected += 1
        else:
            self._counts.speed_scalings_rejected += 1
        self._factor_error = False
        resolved = (self._inputs[topic].subscription if topic in self._inputs
                    else self._scaling_sub).topic_name
        self._rejection = self._error = Rejection(f'rejected input on {resolved}: {reason}', now)
        self.get_logger().error(f'{self._rejection.message}; ' + (
            'the running trajectory goes on' if self._ticker.running else 'nothing is served'))
        name = self.get_fully_qualified_name()
        self._publish(self._rejected_pub, messages.diagnostic_array(
            now, f'{name}: rejected input', name, 'error', reason, {
                'topic': resolved, 'bytes': extent.size,
                'waypoints': '' if extent.poses is None else extent.poses,
                'received': messages.seconds_text(now), 'unread': str(unread).lower()}))
        self._publish_diagnostics()

    # --- outputs -------------------------------------------------------------------------------

    def _on_switch(self, plan: Plan, number: int, stamp: int) -> None:
        """Tick thread, under the ticker's lock: ``plan`` took over at tick ``stamp``."""
        self._diagnostics_due.set()
        if self._recorder is not None:      # which input, for verify to plan it again
            origin = plan.origin
            self._recorder.add_metadata(*Switch(
                number, HELD if plan.source == HELD else
                self._inputs[plan.source].subscription.topic_name, origin.received_ns,
                origin.next_tick_ns, plan.start_ns, stamp, origin.continues,
                origin.parameter_changes, origin.speed_scalings).record(), repeat=False)

    def _after_tick(self) -> None:
        """
        Tick thread, after a tick that sampled no block: the diagnostics of a switch.

        Not while the served plan's trajectory is deferred: the executor builds it and
        publishes them (_on_input), or a refill builds it a few ticks on.
        """
        served = self._ticker.served
        if self._diagnostics_due.is_set() and (served is None or not served.deferred):
            self._publish_diagnostics(wait=False)

    def _every_second(self) -> None:
        """
        Executor thread, 1 Hz: free replaced plans no input freed, publish diagnostics.

        The missed-ticks marks move on only MISSED_WINDOW after the last (or on a clock jump
        back): a timer late by a stall fires again at once, and a stall's count must not leave
        the diagnostics with that second call.
        """
        self._ticker.free_retired()
        now, last = self._now_ns(), self._missed_last
        if not 0 <= now - last.at_ns < MISSED_WINDOW * NS:
            self._missed_since, self._missed_last = last, MissedMark(
                self._counts.ticks_missed, now)
        self._publish_diagnostics()

    def _publish(self, publisher: Publisher, msg: object, stamp_ns: int | None = None) -> None:
        """Publish and record a message object, or CDR bytes stamped ``stamp_ns``."""
        publisher.publish(msg)
        if self._recorder is not None:
            self._recorder.write(publisher.topic_name, msg, self._now_ns(), stamp_ns)

    def _display(self, plan: Plan) -> None:
        """Publish planned_path and markers of ``plan`` and work out its figures."""
        trajectory, frame = plan.trajectory, self._params.config.frame_id
        times = np.linspace(0.0, trajectory.duration, DISPLAY_SAMPLES)
        sample = trajectory.sample(times)
        p, q = sample.p, sample.q
        plan.figures = replace(
            plan.figures, max_omega=float(np.linalg.norm(sample.omega, axis=1).max()),
            continuity=(None if plan.previous is None
                        else Continuity.between(plan.previous, sample.state(0))))
        stamps = plan.start_ns + np.round(times * NS).astype(np.int64)
        pick = np.linspace(0, DISPLAY_SAMPLES - 1, PATH_POSES).round().astype(int)
        now = self._now_ns()
        self._publish(self._path_pub, messages.path_cdr(frame, now, stamps[pick], p[pick],
                                                        q[pick]), now)
        self._publish(self._trajectory_pub, messages.plan_trajectory_cdr(   # joint: the node
            frame, self.get_name(), plan.start_ns, trajectory, times[pick]), plan.start_ns)
        frames = np.linspace(0, DISPLAY_SAMPLES - 1, FRAMES).round().astype(int)
        knots = (None if trajectory.knot_times is None
                 else trajectory.sample(trajectory.knot_times).p)
        axis = max(AXIS_MIN, AXIS_SHARE * float(np.ptp(p, axis=0).max()))
        self._publish(self._markers_pub, messages.frame_markers(
            frame, now, p[frames], q[frames], axis, knots))

    def _publish_diagnostics(self, wait: bool = True) -> None:
        """
        Publish the planner's status, from either thread, one at a time.

        One at a time, so that they go out in the order they were read. ``wait`` False (the
        tick thread) returns at once while the other thread publishes: the switch stays due,
        and the tick thread publishes it at a later tick.
        """
        if not self._diagnostics_lock.acquire(blocking=wait):
            return
        try:
            self._diagnostics_due.clear()
            self._send_status()
        finally:
            self._diagnostics_lock.release()

    def _send_status(self) -> None:
        """
        Read the planner's status and publish it (it reads what is replaced whole).

        The counts are read once: the tick thread counts on meanwhile, and ticks_missed and
        ticks_missed_recently must come from the same reading.
        """
        now = self._now_ns()
        config = self._params.config
        state = self._ticker.state.value
        schedule = self._ticker.schedule
        lifecycle = 'active' if self._ticker.running else 'inactive'
        since = self._missed_since          # before the counts: never above them
        counts = asdict(self._counts)
        values = {'state': state, 'lifecycle': lifecycle, 'rate_hz': config.rate_hz,
                  'replan': config.replan,
                  **dict(zip(('pose_topic', 'twist_topic', 'accel_topic'), self._state_topics)),
                  'speed_scaling': float(schedule.at([now]).factor[0]),
                  'speed_scaling_target': schedule.target, **counts}
        plan = self._ticker.served
        if plan is not None:
            figures = plan.figures
            source = self._inputs.get(plan.source)        # None: initial_pose
            values.update(plan_source=plan.source if source is None
                          else source.subscription.topic_name, plan_waypoints=plan.waypoints,
                          plan_start=messages.seconds_text(plan.start_ns),
                          plan_duration=plan.trajectory.duration,
                          time_scale=plan.trajectory.time_scale)
            if figures.max_omega is not None:   # never below what the ticks sampled reach
                values['max_omega'] = repr(max(figures.max_omega, plan.block.peak_omega))
            if figures.planning_s is not None:  # an input's plan: when it came, how long
                values['plan_received'] = messages.seconds_text(plan.origin.received_ns)
                values['planning_ms'] = 1e3 * figures.planning_s
            if plan.previous is not None:
                values['switch_instant'] = messages.seconds_text(plan.start_ns)
                if figures.continuity is not None:
                    values.update((f'continuity_{key}', value)
                                  for key, value in asdict(figures.continuity).items())
            offset = plan.start_offset      # waypoint 0 replaced: how far it was
            if offset is not None:
                values['start_offset_orientation'] = offset.orientation
                if offset.position is not None:
                    values['start_offset_position'] = offset.position
        pending = self._ticker.pending
        if pending is not None:
            values['pending_start'] = messages.seconds_text(pending.start_ns)
        rejection = self._rejection
        if rejection is not None:
            values['last_rejected'] = rejection.message
            values['last_rejected_at'] = messages.seconds_text(rejection.received_ns)
        warnings = []
        if self._recorder is not None and self._recorder.error:
            warnings.append(f'recording stopped: {self._recorder.error}')
        if plan is not None and plan.start_offset is not None and plan.start_offset.far:
            warnings.append(plan.start_offset.describe())
        missed = counts['ticks_missed'] - since.count
        if missed > 0:                      # a stall: for MISSED_WINDOW at least
            values['ticks_missed_recently'] = missed
            window = max(0, now - since.at_ns) / NS     # 0 after a clock jump back
            warnings.append(f'{missed} ticks missed in the last {window:.1f} s')
        level, message = ('warn' if warnings else 'ok'), '; '.join(
            [state if lifecycle == 'active' else lifecycle, *warnings])
        error = self._error
        if error is not None:
            level, message = 'error', error.message
        self._publish(self._diagnostics_pub, messages.diagnostic_array(
            now, f'{self.get_fully_qualified_name()}: planner', self.get_fully_qualified_name(),
            level, message, values))

    # --- recording and shutdown ----------------------------------------------------------------

    def _open_recorder(self, state_pubs: tuple[Publisher, ...]) -> BagRecorder:
        config = self._params.config
        recorder = BagRecorder(os.path.expanduser(config.record_dir), self.get_name(),
                               max_bytes=config.record_max_bytes,
                               max_duration=config.record_max_duration,
                               flush_period=BAG_FLUSH_PERIOD, serialize=serialize_message)
        if recorder.error:      # it declares the topics all the same, and writes nothing
            self.get_logger().error(f'record: {recorder.error}')
        for publisher in (*state_pubs, self._path_pub, self._trajectory_pub, self._markers_pub,
                          self._diagnostics_pub, self._rejected_pub):
            recorder.add_topic(publisher.topic_name, msg_type_of(publisher.msg_type),
                               publisher.qos_profile)
        for subscription in (*(source.subscription for source in self._inputs.values()),
                             self._scaling_sub):
            recorder.add_topic(subscription.topic_name, msg_type_of(subscription.msg_type))
        recorder.add_metadata(PARAMETERS_METADATA, parameters_record(self._params.values()))
        if not recorder.error:
            self.get_logger().info(f'recording to {recorder.path}')
        return recorder

    def _stop_ticks(self) -> None:
        """Stop the tick thread or timer (the tick in progress completes)."""
        if not self._ticker.stop(STOP_TIMEOUT):
            self.get_logger().error(f'the tick thread did not stop within {STOP_TIMEOUT:g} s')

    def _tear_down(self) -> None:
        """Stop the ticks, finish the bag, destroy what configure made (once configured)."""
        if self._configured is None:
            return
        if self._ticker is not None:
            self._stop_ticks()
        if self._recorder is not None:
            self._recorder.close()
            self.get_logger().info(f'bag finished: {self._recorder.path}')
        self._recorder = self._ticker = self._replanner = None
        before, now = self._configured, Entities.of(self)
        self._configured = None
        for timer in now.timers - before.timers:
            self.destroy_timer(timer)
        for subscription in now.subscriptions - before.subscriptions:
            self.destroy_subscription(subscription)
        for publisher in now.publishers - before.publishers:
            self.destroy_lifecycle_publisher(publisher)     # any publisher
        self._params.unload()

    def destroy_node(self) -> None:
        """
        Stop the ticks (the tick in progress completes), finish the bag, destroy.

        rclpy's LifecycleNode leaves its state machine, which holds the rcl node: the node
        stayed in the graph and its DDS threads ran on after the context's shutdown.
        """
        self._tear_down()
        super().destroy_node()
        self._state_machine.destroy_when_not_in_use()

    def _now_ns(self) -> int:
        """Return the node clock's time, ns (the system clock read directly without sim time)."""
        return self.get_clock().now().nanoseconds if self._sim_time else time.time_ns()


def reuse_large_blocks() -> bool:
    """
    Keep glibc from mapping fresh pages for each large block (True if it took the setting).

    A raw take in rclpy copies the message three times into new buffers while it holds the GIL;
    for a multi-megabyte input each copy into freshly mapped memory page-faults its way through,
    and the tick thread waits for the GIL all that time. Served from the heap, the buffers of one
    take are reused by the next.
    """
    try:
        libc = ctypes.CDLL(None)
        return bool(libc.mallopt(M_MMAP_THRESHOLD, LARGE_BLOCK)
                    and libc.mallopt(M_TRIM_THRESHOLD, 2 * LARGE_BLOCK))
    except (OSError, AttributeError):       # not glibc
        return False


class _StopSignals:
    """
    The SIGINT and SIGTERM main() has received: the first asks the node to stop.

    A handler that only counts, so any number of signals at any moment leaves the shutdown
    whole: the tick in progress, the bag's last chunk, summary, footer and metadata.yaml. The
    second signal says so in a log line; later ones are counted only. :meth:`ignore` ends it.
    """

    def __init__(self):
        """Install the handler for SIGINT and SIGTERM."""
        self.first = None       # the first signal's name
        self.count = 0
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._on_signal)

    def __bool__(self):
        """Tell whether a stop was asked for."""
        return self.count > 0

    @staticmethod
    def ignore():
        """
        Ignore both signals from now on: the node is down and its bag finished.

        The interpreter's exit (DDS teardown among it) would otherwise meet them with the
        default action: at its finalisation Python puts back SIG_DFL for every signal it
        handled, but leaves ignored ones ignored.
        """
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)

    def _on_signal(self, number, _frame):
        if self.first is None:      # before the count: a stop is asked for once it is named
            self.first = signal.Signals(number).name
        self.count += 1
        if self.count == 2:
            rclpy.logging.get_logger('orientation_planner').warning(
                f'{signal.Signals(number).name} while stopping on {self.first}: the bag is '
                'finished first, then the node exits (status 0)')


def main(args=None):
    """
    Run the planner node until SIGINT or SIGTERM; return the exit status.

    The node handles both signals itself instead of rclpy: a signal only asks the spin loop to
    stop, so the tick being published completes (pose, twist and accel all go out and into the
    log) before the node and its bag are closed. rclpy's handlers shut the context down at
    once, and a tick then lost its last messages. Further signals while it stops (a terminal
    and ``ros2 launch`` both signalling one Ctrl-C, launch escalating to SIGTERM) do not cut
    the shutdown short: the bag is finished all the same, and after that both signals are
    ignored while the process exits (main is the process's entry point). The lifecycle shutdown
    transition ends it too. Status 0 after a stop by signals or shutdown, 1 for bad parameters
    with autostart (without it, a failed configure leaves the node unconfigured).
    """
    stop = _StopSignals()   # first: a signal during start-up stops the node as well
    ensure_ament_prefix()   # the recorder reads message definitions from the ament index
    # A thread waiting for the GIL gets it after at most this long (default 5 ms): the tick
    # thread, woken at its deadline while the executor thread plans, must not wait that long.
    sys.setswitchinterval(SWITCH_INTERVAL)
    reuse_large_blocks()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = executor = None
    try:
        node = PlannerNode()
        gc.freeze()     # full collections skip start-up objects: shorter pauses of the timer
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop and rclpy.ok() and node.lifecycle_state != 'finalized':
            executor.spin_once(timeout_sec=STOP_POLL)
        if stop:
            node.get_logger().info(f'{stop.first}: stopping, finishing the bag')
        elif node.lifecycle_state == 'finalized':
            node.get_logger().info('shut down (lifecycle): exiting')
    except (PlanningError, ParameterException) as error:
        rclpy.logging.get_logger('orientation_planner').fatal(f'bad parameters: {error}')
        return 1
    finally:
        try:
            if executor is not None:
                executor.shutdown()
            if node is not None:
                node.destroy_node()
        finally:
            rclpy.try_shutdown()
            stop.ignore()
    return 0


if __name__ == '__main__':
    sys.exit(main())
