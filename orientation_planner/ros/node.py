"""
The planner node ``orientation_planner``: timed waypoints in, pose, twist and accel out.

Two threads. The tick thread publishes pose, twist and accel: it sleeps to each tick's
deadline on the system clock (``tick_priority``: under SCHED_FIFO) and does little else, so
its rate does not depend on what the executor is doing. The executor thread runs the
subscriptions (planning), the parameter callbacks and the 1 Hz diagnostics. With use_sim_time
there is no tick thread: an executor timer on /clock publishes the ticks, between the other
callbacks. ``main`` lowers the interpreter's switch interval so that the tick thread gets the
GIL within 0.1 ms of its deadline.

Stamps. The node keeps a tick grid on its clock, stamp_j = epoch + j * period. Each tick call
publishes the tick that fell due (and up to CATCH_UP_TICKS - 1 earlier ones it was too late
for; older ones are skipped and counted as missed), stamped with the grid time and sampled
from the trajectory at exactly that time, so stamps are 1/rate_hz apart whatever the jitter. A
clock more than JUMP_NS off the grid restarts it (a jump back moves the plans with it). Missed
ticks put diagnostics at WARN with their count from the next diagnostics after them until the
1 Hz diagnostics after those (``_missed_marks``).

Replanning. An input is parsed, checked and planned in its subscription callback while the
ticks go on. The plan starts at instant S from the commanded state at S (``replan:
continuous``) or at its first waypoint (``restart``): S is the next tick, or a later header
stamp; a continuing plan with the tick thread starts a planning lead later (about 1.5 times
the last planning), where the served plan will be when planning is done, so that it takes over
exactly at S and velocity and omega carry on. It becomes the pending plan under ``_lock`` (if
the served plan or the grid changed meanwhile it is planned again), and the first tick at or
after S switches to it; a plan with nothing to continue that missed S starts at the next tick
instead (its sampled first block moves with it). A newer input replaces a pending plan, and the
subscriptions keep only the newest unread message, so a flood of inputs is coalesced at the
reader. After a plan is accepted the executor thread waits for its first tick to go out (at
most TAKE_OVER_WAIT; holding the GIL it made that tick late), frees the plan it replaced (the
tick thread leaves that to it), then publishes its planned_path and markers and works
out its figures.

Work per tick. Samples come from rows computed ahead in blocks of ticks; pose, twist and accel
are packed as CDR bytes and published raw (no message objects, no serialisation). The recorder
(``record``) gets the ticks in runs (tick_log.TickLog: the writer thread packs them again, all
at once). After publishing, the tick thread samples the next block when due and publishes
diagnostics after a switch.

Every input passes through ``_on_input`` and every other output through ``_publish``: the
recorder hooks in there; it takes messages from both threads. An input over max_waypoints, or
with more bytes than its pose count explains, is refused from its CDR length and counts
(``refusal``) before it is decoded or recorded; every rejected input gets a short record on
``rejected_inputs`` (published and recorded) that says what came and why it was refused.
Shared between the threads: the served and pending plans and the grid, handed over under
``_lock``; a plan's sample block, replaced whole; counters, each written by one thread.
"""

import ctypes
from dataclasses import asdict, dataclass
import gc
import os
import signal
import sys
import threading
import time
import traceback

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped, PoseArray, PoseStamped, TwistStamped
from nav_msgs.msg import Path
import numpy as np
import rclpy
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from visualization_msgs.msg import MarkerArray

from . import messages
from .environment import ensure_ament_prefix
from .inputs import NEWEST, refusal
from .parameters import NodeParameters
from ..errors import clip, PlanningError
from ..core.replan import Continuity, initial_hold, NS, plan_input
from ..bag.records import PARAMETERS_METADATA, ParameterChange, parameters_record, Switch
from ..bag.recorder import BagRecorder, msg_type_of
from .tick_log import BAG_FLUSH_PERIOD, TickLog
from ..core.waypoints import require_finite_at_knots

JUMP_NS = NS                # ticks this far off the clock restart the tick grid
CATCH_UP_TICKS = 5          # a late timer call publishes at most this many due ticks
FIRST_BLOCK = 16            # ticks sampled when a plan starts (small: replan latency)
BLOCK = 256                 # ticks sampled at a time afterwards
REFILL = 32                 # sample the next block when fewer rows than this are left
DISPLAY_SAMPLES = 1000      # plan samples for planned_path, markers and max |omega|
PATH_POSES = 100            # poses in planned_path
FRAMES = 20                 # orientation frames in markers
AXIS_SHARE = 0.1            # marker axis length / the plan's largest extent...
AXIS_MIN = 0.05             # ... but at least this, m
STOP_POLL = 0.1             # s: main() looks for a stop signal at least this often
STOP_TIMEOUT = 5.0          # s: destroy_node waits this long for the tick thread
PLAN_ATTEMPTS = 3           # plannings of one input when the state it started from went stale
LEAD_FACTOR = 1.5           # planning lead: this times the last planning's duration...
LEAD_DECAY = 0.9            # ... or this times the lead before, whichever is longer
INITIAL_LEAD = 0.002        # s, before the first planning
TAKE_OVER_WAIT = 0.05       # s: most the input thread waits for a new plan's first tick
SWITCH_INTERVAL = 1e-4      # s, sys.setswitchinterval of the node's process (main)
#: glibc mallopt of the node's process (main): blocks up to LARGE_BLOCK bytes come from the heap
#: and freed memory up to twice that stays there (glibc's own adaptive bounds, fixed).
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
LARGE_BLOCK = 32 << 20
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)


@dataclass(frozen=True)
class _Grid:
    """Tick j is at epoch_ns + j * period_ns on the node clock."""

    epoch_ns: int
    period_ns: int

    def stamp(self, j):
        return self.epoch_ns + j * self.period_ns

    def stamps(self, j, count):
        return self.epoch_ns + (j + np.arange(count, dtype=np.int64)) * self.period_ns

    def index(self, stamp_ns):
        """Return the last tick at or before ``stamp_ns``."""
        return (stamp_ns - self.epoch_ns) // self.period_ns

    def first_at(self, stamp_ns):
        """Return the first tick at or after ``stamp_ns``."""
        return -((self.epoch_ns - stamp_ns) // self.period_ns)


class _Plan:
    """A trajectory on the node clock from ``start_ns``, sampled ahead in blocks of ticks."""

    def __init__(self, trajectory, start_ns, source, waypoints, previous):
        self.trajectory = trajectory
        self.start_ns = start_ns
        self.end_ns = start_ns + round(trajectory.duration * NS)
        self.source = source                # input topic, or 'initial_pose'
        self.waypoints = waypoints
        self.previous = previous            # commanded state of the replaced plan at start_ns
        self.max_omega = None               # figures, filled in by the display job
        self.sampled_omega = 0.0            # max |omega| of the rows sampled for ticks so far
        self.planning_s = None              # receipt to hand-over, s (an input's plan)
        self.continuity = None              # Continuity at its start (previous is not None)
        self.done = False                   # its end sample went out (hold_after_end false)
        # (grid, first tick, rows): one tuple, replaced whole, since the input thread reads it
        # (state) while the tick thread samples the next block.
        self._block = (None, 0, [])
        self._end_rows = None

    def _end(self):
        """Return the final pose at rest, as SampleRows of one row."""
        if self._end_rows is None:
            self._end_rows = messages.sample_rows(
                self.trajectory.sample([self.trajectory.duration + 1.0]))
        return self._end_rows

    def rows_at(self, grid, j):
        """
        Return (SampleRows, k): tick j's sample row is rows[k] (the final pose after the end).

        A block is sampled from tick j if it is not in the sampled block.
        """
        rows, k = self._cached(grid, j)
        if rows is None:
            rows, k = self._sample(grid, j, FIRST_BLOCK), 0
        return rows, k

    def _cached(self, grid, j):
        if grid.stamp(j) > self.end_ns:
            return self._end(), 0
        sampled, first, rows = self._block
        k = j - first
        return (rows, k) if grid is sampled and 0 <= k < len(rows) else (None, 0)

    def refill(self, grid, j):
        """Sample a block from tick j when fewer than REFILL rows are left; tell if it did."""
        sampled, first, rows = self._block
        end = first + len(rows)
        if grid is sampled and (end - j >= REFILL or grid.stamp(end) > self.end_ns):
            return False
        self._sample(grid, j, BLOCK)
        return True

    def state(self, grid, stamp_ns):
        """Return the commanded StartState at ``stamp_ns``."""
        j = grid.index(stamp_ns)
        rows, k = self._cached(grid, j) if grid.stamp(j) == stamp_ns else (None, 0)
        if rows is not None:
            return messages.row_state(rows[k])
        return self.trajectory.sample([(stamp_ns - self.start_ns) / NS]).state(0)

    def shift(self, ns):
        """
        Move the plan by ``ns`` on the node clock: to a later tick, or with a clock jump.

        By whole periods of its sampled block's grid the rows stay valid, one tick on per period
        (a plan started late keeps the first block sampled while it was planned).
        """
        self.start_ns += ns
        self.end_ns += ns
        grid, first, rows = self._block
        ticks, rest = divmod(ns, grid.period_ns) if grid is not None else (0, 1)
        self._block = (grid, first + ticks, rows) if rest == 0 else (None, 0, [])

    def first_block(self, grid, j):
        """Sample the first ticks from tick j and check the plan finite at its knots, together."""
        self._sample(grid, j, FIRST_BLOCK, check_knots=True)

    def _sample(self, grid, j, count, check_knots=False):
        """Sample ``count`` ticks from tick j (fewer near the end); return the rows."""
        count = max(1, min(count, (self.end_ns - grid.stamp(j)) // grid.period_ns + 2))
        times = (grid.stamps(j, count) - self.start_ns) / NS
        if check_knots:         # one sampling pass for both (bench/results/costs.md)
            knot_times = self.trajectory.knot_times
            knots = len(knot_times)
            sample = self.trajectory.sample(np.concatenate([knot_times, times]))
            array = messages.sample_array(sample)
            if not np.isfinite(array[:knots]).all():        # name the waypoint and the value
                require_finite_at_knots(sample.part(slice(knots)))
            rows = messages.SampleRows(array[knots:])
            omega = array[knots:, messages.OMEGA]
        else:
            sample = self.trajectory.sample(times)
            rows, omega = messages.sample_rows(sample), sample.omega
        self.sampled_omega = max(self.sampled_omega, float(np.linalg.norm(omega, axis=1).max()))
        self._block = (grid, j, rows)
        return rows


class PlannerNode(Node):
    """The ``orientation_planner`` node (see the module docstring); ``kwargs`` go to Node."""

    def __init__(self, **kwargs):
        """Declare parameters, create topics, start the timer (PlanningError: bad parameter)."""
        super().__init__('orientation_planner', **kwargs)
        self._params = NodeParameters(self, self._on_parameters)
        self._sim_time = self.get_parameter('use_sim_time').value
        frame = self._params.config.frame_id
        self._state_cdr = messages.StateCdr(frame)
        # The periodic outputs go without rclpy's default QoS-event handlers: every handler is a
        # waitable that the executor rebuilds its wait set with at each tick (twice the CPU).
        quiet = PublisherEventCallbacks(use_default_callbacks=False)
        self._pose_pub = self.create_publisher(PoseStamped, 'pose', 10, event_callbacks=quiet)
        self._twist_pub = self.create_publisher(TwistStamped, 'twist', 10, event_callbacks=quiet)
        self._accel_pub = self.create_publisher(AccelStamped, 'accel', 10, event_callbacks=quiet)
        self._state_pubs = (self._pose_pub, self._twist_pub, self._accel_pub)
        self._state_topics = tuple(publisher.topic_name for publisher in self._state_pubs)
        self._path_pub = self.create_publisher(Path, 'planned_path', LATCHED)
        self._markers_pub = self.create_publisher(MarkerArray, 'markers', LATCHED)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10,
                                                      event_callbacks=quiet)
        self._rejected_pub = self.create_publisher(DiagnosticArray, 'rejected_inputs', 10)
        self._inputs = {}
        for msg_type, topic, read in ((PoseArray, 'waypoints', messages.read_pose_array),
                                      (Path, 'waypoint_path', messages.read_path)):
            sub = self.create_subscription(
                msg_type, topic,
                lambda data, info, topic=topic: self._on_input(topic, data, info),
                NEWEST, raw=True)
            self._inputs[topic] = (sub, read)
        self._recorder = self._open_recorder() if self._params.config.record else None
        self._tick_log = (None if self._recorder is None else
                          TickLog(self._recorder, self._state_topics, frame))

        self._plan = None                   # the plan being served
        self._pending = None                # the plan that takes over at its start_ns
        self._retired = []                  # replaced plans, freed by the executor thread
        hold = initial_hold(self._params.config)
        if hold is not None:
            self._plan = _Plan(hold, 0, 'initial_pose', 1, None)
        self._state = 'idle'
        self._counts = dict.fromkeys(('ticks_published', 'ticks_missed', 'inputs_accepted',
                                      'inputs_rejected', 'inputs_coalesced', 'replans'), 0)
        self._sequences = {}                # topic -> the last input's publication sequence
        self._rejection = None              # (reason, stamp) of the last rejected input
        # ticks_missed and when, at the 1 Hz diagnostics before the last one and at the last one
        # (replaced whole): misses since the first are reported, so for a period at least.
        self._missed_marks = ((0, self._now_ns()),) * 2
        self._switches = 0                  # plans that took over, numbered in the log
        self._error = False                 # the last input was rejected
        self._diagnostics_due = False       # a plan took over: the tick thread publishes them
        self._lock = threading.Lock()       # plan hand-over between input and tick threads
        self._took_over = threading.Event()  # set by the tick thread when the pending plan starts
        self._grid, self._tick = None, 0    # set by _start_grid
        self._grid_stale = False            # rate_hz changed: the tick thread restarts the grid
        self._stopping = False              # destroy_node: the tick thread ends
        self._lead = INITIAL_LEAD           # s, see _served
        self._timer = (self.create_timer(1.0 / self._params.config.rate_hz,
                                         lambda: self._tick_safely(self._on_tick))
                       if self._sim_time else None)
        self._start_grid()
        self.create_timer(1.0, self._every_second)
        if self._plan is not None:
            self._display(self._plan)
        self._ticker = None
        if not self._sim_time:
            self._ticker = threading.Thread(target=self._run_ticks, daemon=True,
                                            name='orientation_planner-ticks')
            self._ticker.start()
        config = self._params.config
        self.get_logger().info(
            f'serving {self.get_namespace().rstrip("/")}/pose at {config.rate_hz:g} Hz in '
            f'frame {clip(repr(frame))}, replan {config.replan}, ticks from '
            f'{"/clock (use_sim_time)" if self._sim_time else "a thread on the system clock"}')

    def _on_parameters(self, parameters):
        """Executor: a run-time change was applied; log it for verify, restart the grid."""
        if self._recorder is not None:      # verify applies it to the inputs planned after it
            self._recorder.add_metadata(*ParameterChange(
                self._params.changes, self._now_ns(),
                {p.name: p.value for p in parameters}).record())
        if any(p.name == 'rate_hz' for p in parameters):
            if self._ticker is None:
                self._start_grid()
            else:
                self._grid_stale = True
            self.get_logger().info(f'rate_hz now {self._params.config.rate_hz:g}')

    def _start_grid(self):
        """
        (Re)start the tick grid at rate_hz: tick 0 is now (the timer's last call with one).

        If the clock is more than JUMP_NS behind the old grid's next tick (it jumped back), the
        plans move with the clock, so the next tick samples them where the old grid's would have.
        """
        period = round(NS / self._params.config.rate_hz)
        now = self._now_ns()
        with self._lock:
            if self._timer is None:
                grid = _Grid(now, period)
            else:
                self._timer.timer_period_ns = period
                self._timer.reset()
                grid = _Grid(now + self._timer.time_until_next_call() - period, period)
            old = self._grid
            if old is not None and old.stamp(self._tick + 1) - now > JUMP_NS:
                shift = grid.stamp(1) - old.stamp(self._tick + 1)
                for plan in (self._plan, self._pending):
                    if plan is not None:
                        plan.shift(shift)
            self._grid = grid
            self._tick = 0                  # the last tick published (or skipped)

    def _run_ticks(self):
        """Tick thread (no use_sim_time): sleep to each tick's deadline, then publish it."""
        priority = self._params.config.tick_priority
        if priority:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            except OSError as error:
                self.get_logger().warning(f'tick_priority {priority}: SCHED_FIFO refused '
                                          f'({error}); the ticks run at normal priority')
        while not self._stopping and self._tick_safely(self._next_tick):
            pass

    def _next_tick(self):
        """Tick thread: sleep to the next tick's deadline (a period at most), then publish."""
        if self._grid_stale:
            self._grid_stale = False
            self._start_grid()
        grid = self._grid
        wait = grid.stamp(self._tick + 1) - self._now_ns()
        if wait > 0:            # at most a period at a time: a clock stepped back is seen
            time.sleep(min(wait, grid.period_ns) / NS)
        self._on_tick()

    def _tick_safely(self, tick):
        """Run ``tick``; log a bug instead of raising (the output must go on); False: shut down."""
        try:
            tick()
        except Exception:       # noqa: B902
            if not self.context.ok():
                return False
            self.get_logger().error(traceback.format_exc(), throttle_duration_sec=10.0)
        return True

    # --- inputs --------------------------------------------------------------------------------

    def _on_input(self, topic, data, info):
        """Take one waypoint message (CDR bytes and rclpy's MessageInfo dict); never raises."""
        began = time.perf_counter()
        now = self._now_ns()
        self._count_coalesced(topic, info.get('publication_sequence_number'))
        extent = messages.input_extent(data)
        refused = refusal(self._params.config, extent, topic == 'waypoint_path')
        if refused is not None:             # not decoded, not recorded: a record says why
            self._reject(topic, refused, now, extent, unread=True)
            return
        if self._recorder is not None:
            self._recorder.write(self._inputs[topic][0].topic_name, data, now)
        try:
            plan, note = self._accept(topic, data, now)
        except PlanningError as error:
            self._reject(topic, str(error), now, extent)
            return
        except Exception as error:          # noqa: B902 - a bug must not stop the node
            self.get_logger().error(traceback.format_exc())
            self._reject(topic, f'internal error: {clip(repr(error))}', now, extent)
            return
        plan.planning_s = time.perf_counter() - began
        self._counts['inputs_accepted'] += 1
        self._error = False
        if self._ticker is None and self._grid.index(self._now_ns()) > self._tick:
            self._tick_safely(self._on_tick)    # planning overran a tick of the timer
        elif self._ticker is not None:
            # Leave the GIL to the tick thread until the plan's first tick is out (the display
            # work below held it and made that tick late); not for a plan starting later.
            period = self._grid.period_ns
            ahead = plan.start_ns - self._now_ns()
            if ahead <= 2 * period:
                self._took_over.wait(min(TAKE_OVER_WAIT, (ahead + period) / NS))
        self._retired.clear()
        try:
            self.get_logger().info(
                f'{topic}: {plan.waypoints} waypoints accepted, {plan.trajectory.duration:.3f} '
                f's from t = {plan.start_ns / NS:.3f} (in {(plan.start_ns - now) / NS:.3f} s), '
                f'{self._params.config.replan}{note}')
            self._display(plan)
            self._publish_diagnostics()
        except Exception:                   # noqa: B902 - the plan is taken; report the bug
            self.get_logger().error(traceback.format_exc())

    def _served(self):
        """
        Return (served plan, grid, first tick a new plan may start at, switches so far).

        With the tick thread, a plan that continues the served one starts where that plan will
        be when planning is done (the planning lead, from the durations of recent plannings):
        it takes over at its start, so velocity and omega carry on without a step.
        """
        with self._lock:
            served, grid, switches = self._plan, self._grid, self._switches
            next_tick = grid.stamp(self._tick + 1)
        if (served is not None and self._ticker is not None and
                self._params.config.replan == 'continuous'):
            lead = grid.stamp(grid.first_at(self._now_ns() + round(self._lead * NS)))
            next_tick = max(next_tick, lead)
        return served, grid, next_tick, switches

    def _count_coalesced(self, topic, sequence):
        """
        Count the inputs the reader replaced by newer ones before the node took them.

        The subscriptions keep only the newest unread message; a gap in the sender's publication
        sequence numbers is what they dropped. Exact for one sender per topic; the numbers of
        several senders on one topic interleave, and the count then overstates.
        """
        if sequence is None:
            return
        last = self._sequences.get(topic)
        if last is not None and sequence > last + 1:
            self._counts['inputs_coalesced'] += sequence - last - 1
        self._sequences[topic] = sequence

    def _accept(self, topic, data, now):
        """
        Plan one input and make it the pending plan -> (_Plan, log note); PlanningError if bad.

        Planning runs beside the tick thread. If a pending plan took over or the grid restarted
        meanwhile (the state planned from is stale), or a continuing plan's start went out
        before planning was done, it plans again from the new state. A plan with nothing to
        continue (none served, or ``replan: restart``) that missed its start starts at the
        first tick still to go out.
        """
        for attempt in range(1, PLAN_ATTEMPTS + 1):
            basis = served, grid, _, switches = self._served()
            began = time.perf_counter()
            plan, note = self._plan_input(topic, data, now, basis)
            self._lead = max(LEAD_FACTOR * (time.perf_counter() - began),
                             LEAD_DECAY * self._lead)
            with self._lock:
                if (self._plan, self._grid, self._switches) != (served, grid, switches):
                    continue
                first_free = grid.stamp(self._tick + 1)
                if plan.start_ns < first_free:
                    continuing = served is not None and self._params.config.replan == 'continuous'
                    if continuing and attempt < PLAN_ATTEMPTS:
                        continue            # again, with the longer lead
                    # It starts at the first tick still to go out; a continuing plan does so
                    # from a state that is no longer the served one: the jump is reported.
                    if continuing:
                        note += (f'; planned past its start {PLAN_ATTEMPTS} times: starts '
                                 f'{(first_free - plan.start_ns) / NS:.4f} s late, with a jump')
                    plan.shift(first_free - plan.start_ns)
                    plan.previous = None if served is None else served.state(grid, first_free)
                self._pending = plan
                self._took_over.clear()
                return plan, note
        raise PlanningError(f'the served plan changed {PLAN_ATTEMPTS} times while this input '
                            'was planned; send it again')

    def _plan_input(self, topic, data, now, basis=None):
        """
        Parse, check and plan one input (CDR bytes) from ``basis`` (see _served) -> (_Plan, note).

        The plan is not offered to the tick thread (see _accept). PlanningError if bad.
        """
        served, grid, next_tick, switches = self._served() if basis is None else basis
        waypoints = self._inputs[topic][1](data)
        replan = plan_input(
            self._params.config, waypoints, now, next_tick,
            None if served is None else (lambda stamp: served.state(grid, stamp)),
            check_knots=False)      # done with its first block, below
        # The commanded state at the switch, in either replan mode: continuity is reported.
        previous = replan.start_state
        if previous is None and served is not None:
            previous = served.state(grid, replan.start_ns)
        plan = _Plan(replan.trajectory, replan.start_ns, topic, len(waypoints), previous)
        plan.first_block(grid, grid.first_at(replan.start_ns))    # sample its first ticks now
        plan.received_ns, plan.next_tick_ns = now, next_tick
        plan.continues = switches if served is not None else None
        plan.parameter_changes = self._params.changes
        return plan, replan.note

    def _every_second(self):
        """Executor thread, 1 Hz: free replaced plans no input freed, publish diagnostics."""
        self._retired.clear()
        self._missed_marks = (self._missed_marks[1], (self._counts['ticks_missed'],
                                                      self._now_ns()))
        self._publish_diagnostics()

    def _reject(self, topic, reason, now, extent, unread=False):
        """
        Count, log and report a rejected input, and publish its record on rejected_inputs.

        The record (a DiagnosticArray stamped at receipt) gives the input's topic, size, pose
        count and whether it was refused ``unread`` (then the bag holds the record only).
        """
        self._counts['inputs_rejected'] += 1
        self._rejection = (f'rejected input on {topic}: {reason}', now)
        self._error = True
        self.get_logger().error(f'{self._rejection[0]}; the running trajectory goes on')
        name = self.get_fully_qualified_name()
        self._publish(self._rejected_pub, messages.diagnostic_array(
            now, f'{name}: rejected input', name, 'error', reason, {
                'topic': self._inputs[topic][0].topic_name, 'bytes': extent.size,
                'waypoints': '' if extent.poses is None else extent.poses,
                'received': messages.seconds_text(now), 'unread': str(unread).lower()}))
        self._publish_diagnostics()

    # --- output --------------------------------------------------------------------------------

    def _on_tick(self):
        now = self._now_ns()
        grid = self._grid
        due = grid.index(now)
        if abs(due - self._tick) * grid.period_ns > JUMP_NS:
            jump = (due - self._tick) * grid.period_ns / NS
            self.get_logger().warning(
                f'ticks {jump:g} s off the clock (a clock jump or a stall): restarting the tick '
                'grid' + ('; the plans move back with the clock' if jump < 0 else ''))
            if due > self._tick:        # forward: the ticks in between were not published
                self._counts['ticks_missed'] += due - self._tick - 1
            self._start_grid()
            return
        first = max(self._tick + 1, due - CATCH_UP_TICKS + 1)
        self._counts['ticks_missed'] += max(0, first - self._tick - 1)
        for j in range(first, due + 1):
            self._publish_tick(grid, j)
        self._tick = max(self._tick, due)
        self._housekeeping()

    def _publish_tick(self, grid, j):
        stamp = grid.stamp(j)
        with self._lock:                    # a new plan can take over from tick j + 1 on
            self._tick = j
            pending = self._pending
            switched = pending is not None and stamp >= pending.start_ns
            if switched:    # the replaced plan is freed by the executor (its rows)
                self._retired.append(self._plan)
                self._plan, self._pending = pending, None
                self._counts['replans'] += pending.previous is not None
                self._diagnostics_due = True
                if self._recorder is not None:
                    self._record_switch(pending, stamp)
        try:
            self._publish_state(grid, j, stamp)
        finally:
            if switched:    # after the tick: waking the waiting input thread costs the GIL
                self._took_over.set()

    def _publish_state(self, grid, j, stamp):
        plan = self._plan
        if plan is None:
            return
        if stamp <= plan.end_ns:
            self._state = 'moving'
        elif self._params.config.hold_after_end or plan.source == 'initial_pose':
            self._state = 'holding'
        elif plan.done:
            if self._tick_log is not None:  # no more ticks: queue the last run now
                self._tick_log.hand_over()
            self._state = 'idle'
            return
        else:
            plan.done = True
        rows, k = plan.rows_at(grid, j)
        for publisher, data in zip(self._state_pubs, self._state_cdr.pack(stamp, rows[k])):
            publisher.publish(data)
        if self._tick_log is not None:      # the writer thread packs them again, in runs
            self._tick_log.add(rows, k, stamp, self._now_ns())
        self._counts['ticks_published'] += 1

    def _publish(self, publisher, msg, stamp_ns=None):
        """Publish and record a message object, or CDR bytes stamped ``stamp_ns``."""
        publisher.publish(msg)
        if self._recorder is not None:
            self._recorder.write(publisher.topic_name, msg, self._now_ns(), stamp_ns)

    def _housekeeping(self):
        """After a tick: sample the next block of the served plan, publish diagnostics if due."""
        plan = self._plan
        if plan is not None and plan.refill(self._grid, self._tick + 1):
            return
        if self._diagnostics_due:
            self._publish_diagnostics()

    def _display(self, plan):
        """Publish planned_path and markers of ``plan`` and work out its figures."""
        trajectory, frame = plan.trajectory, self._params.config.frame_id
        times = np.linspace(0.0, trajectory.duration, DISPLAY_SAMPLES)
        sample = trajectory.sample(times)
        p, q = sample.p, sample.q
        plan.max_omega = float(np.linalg.norm(sample.omega, axis=1).max())
        if plan.previous is not None:
            plan.continuity = Continuity.between(plan.previous, sample.state(0))
        stamps = plan.start_ns + np.round(times * NS).astype(np.int64)
        pick = np.linspace(0, DISPLAY_SAMPLES - 1, PATH_POSES).round().astype(int)
        now = self._now_ns()
        self._publish(self._path_pub, messages.path_cdr(frame, now, stamps[pick], p[pick],
                                                        q[pick]), now)
        frames = np.linspace(0, DISPLAY_SAMPLES - 1, FRAMES).round().astype(int)
        knots = (None if trajectory.knot_times is None
                 else trajectory.sample(trajectory.knot_times).p)
        axis = max(AXIS_MIN, AXIS_SHARE * float(np.ptp(p, axis=0).max()))
        self._publish(self._markers_pub, messages.frame_markers(
            frame, now, p[frames], q[frames], axis, knots))

    def _publish_diagnostics(self):
        self._diagnostics_due = False
        now = self._now_ns()
        values = {'state': self._state, 'rate_hz': self._params.config.rate_hz,
                  'replan': self._params.config.replan, **self._counts}
        plan = self._plan
        if plan is not None:
            values.update(plan_source=plan.source, plan_waypoints=plan.waypoints,
                          plan_start=messages.seconds_text(plan.start_ns),
                          plan_duration=plan.trajectory.duration,
                          time_scale=plan.trajectory.time_scale)
            if plan.max_omega is not None:  # never below what the ticks sampled reach: exact
                values['max_omega'] = repr(max(plan.max_omega, plan.sampled_omega))
            if plan.planning_s is not None:     # an input's plan: when it came, how long it took
                values['plan_received'] = messages.seconds_text(plan.received_ns)
                values['planning_ms'] = 1e3 * plan.planning_s
            if plan.previous is not None:
                values['switch_instant'] = messages.seconds_text(plan.start_ns)
                if plan.continuity is not None:
                    values.update((f'continuity_{key}', value)
                                  for key, value in asdict(plan.continuity).items())
        pending = self._pending             # the tick thread may take it meanwhile
        if pending is not None:
            values['pending_start'] = messages.seconds_text(pending.start_ns)
        if self._rejection is not None:
            values['last_rejected'], rejected_at = self._rejection
            values['last_rejected_at'] = messages.seconds_text(rejected_at)
        warnings = []
        if self._recorder is not None and self._recorder.error:
            warnings.append(f'recording stopped: {self._recorder.error}')
        (missed_before, since), _ = self._missed_marks
        missed = self._counts['ticks_missed'] - missed_before
        if missed:                          # a stall: for at least one diagnostics period
            values['ticks_missed_recently'] = missed
            warnings.append(f'{missed} ticks missed in the last {(now - since) / NS:.1f} s')
        level, message = ('warn' if warnings else 'ok'), '; '.join([self._state, *warnings])
        if self._error:
            level, message = 'error', self._rejection[0]
        self._publish(self._diagnostics_pub, messages.diagnostic_array(
            now, f'{self.get_fully_qualified_name()}: planner', self.get_fully_qualified_name(),
            level, message, values))

    # --- recording -----------------------------------------------------------------------------

    def _open_recorder(self):
        config = self._params.config
        recorder = BagRecorder(os.path.expanduser(config.record_dir), self.get_name(),
                               max_bytes=config.record_max_bytes,
                               max_duration=config.record_max_duration,
                               flush_period=BAG_FLUSH_PERIOD)
        if recorder.error:      # it declares the topics all the same, and writes nothing
            self.get_logger().error(f'record: {recorder.error}')
        for publisher, msg_type in ((self._pose_pub, PoseStamped),
                                    (self._twist_pub, TwistStamped),
                                    (self._accel_pub, AccelStamped), (self._path_pub, Path),
                                    (self._markers_pub, MarkerArray),
                                    (self._diagnostics_pub, DiagnosticArray),
                                    (self._rejected_pub, DiagnosticArray)):
            recorder.add_topic(publisher.topic_name, msg_type_of(msg_type),
                               publisher.qos_profile)
        for sub, _ in self._inputs.values():
            recorder.add_topic(sub.topic_name, msg_type_of(sub.msg_type))
        recorder.add_metadata(PARAMETERS_METADATA, parameters_record(self._params.values()))
        if not recorder.error:
            self.get_logger().info(f'recording to {recorder.path}')
        return recorder

    def _record_switch(self, plan, stamp):
        """Log which input took over at tick ``stamp``, for ``verify`` to plan it again."""
        self._switches += 1
        self._recorder.add_metadata(*Switch(
            self._switches, self._inputs[plan.source][0].topic_name, plan.received_ns,
            plan.next_tick_ns, plan.start_ns, stamp, plan.continues,
            plan.parameter_changes).record(), repeat=False)

    def destroy_node(self):
        """Stop the tick thread (its tick in progress completes), close the bag, destroy."""
        self._stopping = True
        if self._ticker is not None and self._ticker is not threading.current_thread():
            self._ticker.join(STOP_TIMEOUT)
            if self._ticker.is_alive():
                self.get_logger().error(f'the tick thread did not stop within {STOP_TIMEOUT:g} s')
        if self._recorder is not None:
            if self._ticker is None or not self._ticker.is_alive():    # it alone adds ticks
                self._tick_log.hand_over()
            self._recorder.close()
        super().destroy_node()

    def _now_ns(self):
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
        self.count += 1
        if self.count == 1:
            self.first = signal.Signals(number).name
        elif self.count == 2:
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
    ignored while the process exits (main is the process's entry point). Status 0 after a stop
    by signals, 1 for bad parameters.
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
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=STOP_POLL)
        if stop:
            node.get_logger().info(f'{stop.first}: stopping, finishing the bag')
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
