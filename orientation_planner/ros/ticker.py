"""
The tick loop: the grid of ticks, the thread that publishes them, the switch to a new plan.

Threads. The tick thread sleeps to each tick's deadline on the system clock (``tick_priority``:
under SCHED_FIFO) and publishes the tick, pose, twist and accel of the served plan, and does
little else, so its rate does not depend on what the executor is doing. The executor thread
runs the subscriptions (planning: replanner.py), the parameter callbacks and the 1 Hz
diagnostics (node.py). With use_sim_time there is no tick thread: an executor timer on /clock
runs the ticks between the other callbacks, and everything below is the executor's.

Lifecycle. The ticks run while the node is active: ``start`` (activate) starts a grid and a
tick thread (or the timer), ``stop`` (deactivate, shutdown) joins the thread (or cancels the
timer) and publishes nothing more. ``hold_still``, with the ticks stopped, drops the pending
plan and replaces a plan still moving by its last commanded pose held at rest, which takes over
at the first tick of the next ``start``: the output never jumps back into a plan that went on
while nothing was published.

Stamps. Tick j is at ``Grid.stamp(j)`` = epoch + j * period on the node clock. A tick call
publishes the tick that fell due and up to CATCH_UP_TICKS - 1 earlier ones it was too late for
(older ones are skipped and counted missed), each stamped with its grid time and sampled from
the plan at exactly that time, so stamps are 1/rate_hz apart whatever the jitter. The ticks
begin with the first tick call: the grid ticks it skips fell due before any tick could go out
(the thread was starting, on a loaded host), so they are not counted missed. A clock more
than JUMP_NS off the grid restarts it (a jump back moves the plans with it). The first tick at
or after a pending plan's start switches to it.

Which thread owns what:

- The tick thread alone writes the tick index and the grid (under ``_lock``, so that the
  executor reads them together), the served plan's sampling (``Plan.block``, its end check) and
  ``Plan.ended``, the serving state, the TickLog, the last published stamp (``hold_still`` reads
  it once the ticks stopped), and the counts ticks_published, ticks_missed and replans.
- The executor thread alone writes a new Plan until it offers it (replanner.py), then its
  ``figures``; the inputs, the parameters, and the counts of inputs. Each count has one
  writer; a reader may see one a tick old.
- Handed over under ``_lock``: the served and the pending plan, the switch count and the tick
  index (``basis`` reads them together; ``offer`` makes a plan pending only if they are still
  those it was planned from, and moves a late one to the first tick still to go out), the
  period for the next grid, the shift of both plans when the grid restarts, and the replaced
  plans (``_retired``: the tick thread leaves them there, the executor frees them, so that
  freeing their rows never delays a tick), and the SpeedSchedule: the executor replaces it
  whole (``retarget``: its ramp starts at the first tick still to go out, so the change takes
  effect from the next tick; the tick thread resamples the served plan's block there, since a
  block is valid for one schedule), the tick thread moves it with the plans when the grid
  restarts, and fixes a new plan's ``start_tau`` under the lock when it takes over.
- Events: ``_took_over`` (set by the tick thread after the first tick of a new plan; the
  executor waits on it before its display work, which holding the interpreter lock would make
  that tick late), ``_regrid`` (rate_hz changed: the tick thread restarts the grid), ``_stop``;
  the node's ``_diagnostics_due`` (set at a switch: the tick thread publishes the diagnostics
  after the next tick that samples no block, once the plan's trajectory is built, unless the
  executor has published them first). The node's ``_diagnostics_lock``: one thread at a time
  reads and publishes diagnostics; the tick thread never waits on it (the switch stays due).
  The Counts are read once per message.
- Replaced whole and read without the lock: the Grid, a plan's SampleBlock and Figures, the
  serving state, ``hold_after_end``; the node's Config, last Rejection and MissedMark, which
  its diagnostics read from either thread. A reader takes the reference once and sees one
  value. A plan's final row at rest is sampled once by whichever thread needs it first (the
  tick thread, or the executor planning from it): both get the same rows.
"""

from dataclasses import dataclass
from enum import Enum
import os
import threading
import time
import traceback
from typing import Callable

from rclpy.node import Node
from rclpy.publisher import Publisher

from . import messages
from ..bag.records import HELD
from ..core.config import Config
from ..core.replan import Hold, NS
from ..core.scaling import SpeedSchedule
from .plan import CATCH_UP_TICKS, Grid, INITIAL_POSE, Origin, Plan
from .tick_log import TickLog

JUMP_NS = NS                # ticks this far off the clock restart the tick grid
TAKE_OVER_WAIT = 0.05       # s: most the executor waits for a new plan's first tick
#: The sources of plans that hold a pose at rest (duration 0): holding, whatever the factor.
RESTING = (INITIAL_POSE, HELD)


class ServingState(Enum):
    """What the ticks publish: nothing, a plan, or a final or initial pose at rest."""

    IDLE = 'idle'
    MOVING = 'moving'
    HOLDING = 'holding'


@dataclass(slots=True)
class Counts:
    """The node's counters; the tick thread writes the ticks and replans, the executor the rest."""

    ticks_published: int = 0
    ticks_missed: int = 0
    inputs_accepted: int = 0
    inputs_rejected: int = 0
    inputs_coalesced: int = 0
    replans: int = 0
    speed_scalings_accepted: int = 0    # speed factors (topic and parameter), not inputs
    speed_scalings_rejected: int = 0


@dataclass(frozen=True, slots=True)
class Basis:
    """What a new plan is planned from: served plan, grid, next tick, switches, factor schedule."""

    served: Plan | None
    grid: Grid
    next_tick_ns: int
    switches: int
    schedule: SpeedSchedule


@dataclass(frozen=True, slots=True)
class Retarget:
    """
    A new speed factor's ramp, as the ticker made it.

    The schedule it made, the tick its ramp starts at, up to where ended ramps were folded, and
    the pending plan it made stale.
    """

    schedule: SpeedSchedule
    start_ns: int
    fold_ns: int
    withdrawn: Plan | None


class Offer(Enum):
    """How :meth:`Ticker.offer` took a plan."""

    PENDING = 'pending'         # it takes over at its start
    STALE = 'stale'             # the served plan or the grid changed since its basis
    LATE = 'late'               # its start went out while it was planned


class Ticker:
    """
    Publishes the ticks of the served plan and switches to the pending one at its start.

    ``publishers``: pose, twist and accel; ``tick_log`` notes the ticks for the bag (None: not
    recording); ``served``: the plan served from the start (initial_pose). At a switch the
    tick thread calls ``on_switch(plan, number, stamp_ns)`` under the lock, and after each
    tick that sampled no block ``after_tick()``. Nothing is published before :meth:`start`.
    """

    def __init__(self, node: Node, config: Config, counts: Counts,
                 publishers: tuple[Publisher, Publisher, Publisher], tick_log: TickLog | None,
                 served: Plan | None, on_switch: Callable[[Plan, int, int], None],
                 after_tick: Callable[[], None], now_ns: Callable[[], int],
                 sim_time: bool) -> None:
        """Make the ticks; with ``sim_time`` they come from an executor timer (from start)."""
        self._logger = node.get_logger()
        self._context = node.context
        self._counts = counts
        self._publishers = publishers
        self._cdr = messages.StateCdr(config.frame_id, config.body_frame)
        self._tick_log = tick_log
        self._on_switch = on_switch
        self._after_tick = after_tick
        self._now = now_ns
        self._priority = config.tick_priority
        self.hold_after_end = config.hold_after_end
        self._state = ServingState.IDLE
        self._lock = threading.Lock()
        self._served, self._pending = served, None
        self._retired = []
        self._switches = 0
        self._period_ns = round(NS / config.rate_hz)
        self._grid, self._tick = None, 0
        self._schedule = SpeedSchedule.start(config.speed_scaling, self._now())
        self._published_ns = None           # the stamp of the last tick published
        self._begun = False         # a tick call ran: from then on skipped ticks are missed
        self._took_over = threading.Event()
        self._regrid = threading.Event()
        self._stop = threading.Event()
        self._timer = (node.create_timer(1.0 / config.rate_hz,
                                         lambda: self._tick_safely(self._on_tick))
                       if sim_time else None)
        if self._timer is not None:
            self._timer.cancel()            # until start
        self._thread = None

    @property
    def served(self) -> Plan | None:
        """Return the plan being served."""
        return self._served

    @property
    def pending(self) -> Plan | None:
        """Return the plan that takes over at its start (the tick thread may take it meanwhile)."""
        return self._pending

    @property
    def grid(self) -> Grid:
        """Return the tick grid."""
        return self._grid

    @property
    def schedule(self) -> SpeedSchedule:
        """Return the speed factor schedule in force."""
        return self._schedule

    @property
    def state(self) -> ServingState:
        """Return what the last tick published."""
        return self._state

    @property
    def threaded(self) -> bool:
        """Tell whether the ticks come from a thread of their own (not use_sim_time)."""
        return self._timer is None

    @property
    def running(self) -> bool:
        """Tell whether the ticks run (between start and stop)."""
        return self._grid is not None and not self._stop.is_set()

    def start(self) -> None:
        """
        Start a new grid at tick 0 = now, and the tick thread or the timer.

        RuntimeError if the thread of the last start is still running (it did not stop).
        """
        if self._thread is not None and self._thread.is_alive():
            raise RuntimeError('the tick thread of the last start has not stopped')
        self._stop.clear()
        self._regrid.clear()
        self._begun = False                 # no tick of this start went out yet
        self._start_grid()                  # use_sim_time: it starts the timer
        if self._timer is None:
            self._thread = threading.Thread(target=self._run, daemon=True,
                                            name='orientation_planner-ticks')
            self._thread.start()

    def stop(self, timeout: float) -> bool:
        """
        Stop the ticks (the tick in progress completes), then queue the last ticks' run.

        Return False if the thread did not stop within ``timeout`` s (nothing is queued then).
        """
        self._stop.set()
        if self._timer is not None:
            self._timer.cancel()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
        stopped = thread is None or not thread.is_alive()
        if stopped:
            self._state = ServingState.IDLE
            if self._tick_log is not None:      # it alone adds ticks
                self._tick_log.hand_over()
        return stopped

    def hold_still(self, now_ns: int, parameter_changes: int) -> Plan | None:
        """
        With the ticks stopped: drop the pending plan, hold a moving one where it was.

        A served plan whose last published tick was before its end is replaced (at the next
        start's first tick) by a plan of source HELD that holds that tick's pose at rest;
        return it, or None when the served plan was at rest already (or nothing was served).
        """
        with self._lock:
            pending, served, stamp = self._pending, self._served, self._published_ns
            if pending is not None and pending.source == HELD:
                return None                 # stopped again before it took over
            self._pending = None
            schedule, grid = self._schedule, self._grid
            if (served is None or stamp is None or served.source in RESTING or
                    served.past_end(grid, grid.index(stamp), schedule)):
                return None
            state = served.state(grid, stamp, schedule)     # on the plan's own clock...
            factor = float(schedule.at([stamp]).factor[0])  # ... as published: times the factor
            published = state._replace(velocity=factor * state.velocity,
                                       omega=factor * state.omega)
            plan = Plan(Hold(state.position, state.orientation), stamp, HELD, 1, published,
                        Origin(now_ns, stamp, self._switches, parameter_changes,
                               schedule.version))
            self._pending = plan
            return plan

    def set_rate(self, rate_hz: float) -> None:
        """Restart the grid at ``rate_hz`` (from the tick thread, at its next tick)."""
        with self._lock:
            self._period_ns = round(NS / rate_hz)
        if not self.running:                # the next start's grid has it
            return
        if self._timer is not None:
            self._start_grid()
        else:
            self._regrid.set()

    # --- hand-over (executor thread) ----------------------------------------------------------

    def basis(self) -> Basis:
        """Return the served plan, the grid, the first tick still to go out and the switches."""
        with self._lock:
            return Basis(self._served, self._grid, self._grid.stamp(self._tick + 1),
                         self._switches, self._schedule)

    def offer(self, plan: Plan, basis: Basis, late_ok: bool) -> Offer:
        """
        Make ``plan``, planned from ``basis``, the pending plan unless the basis went stale.

        A plan whose start went out while it was planned is LATE, or with ``late_ok`` starts
        at the first tick still to go out, from the served plan's state there.
        """
        with self._lock:
            current = (self._served, self._grid, self._switches)
            if (current != (basis.served, basis.grid, basis.switches) or
                    self._schedule is not basis.schedule):
                return Offer.STALE
            first_free = self._grid.stamp(self._tick + 1)
            if plan.start_ns < first_free:
                if not late_ok:
                    return Offer.LATE
                plan.shift(first_free - plan.start_ns, self._schedule, with_schedule=False)
                plan.previous = (None if basis.served is None else basis.served.state(
                    basis.grid, first_free, self._schedule))
            self._pending = plan
            self._took_over.clear()
            return Offer.PENDING

    def let_start(self, plan: Plan) -> None:
        """
        Give the first tick of ``plan``, just offered, the interpreter before the executor's work.

        With the tick thread: wait until that tick is out (at most TAKE_OVER_WAIT; not for a
        plan starting later). With use_sim_time: publish the ticks that planning overran.
        """
        if self._timer is not None:
            if self._grid.index(self._now()) > self._tick:
                self._tick_safely(self._on_tick)
            return
        period = self._grid.period_ns
        ahead = plan.start_ns - self._now()
        if ahead <= 2 * period:
            self._took_over.wait(min(TAKE_OVER_WAIT, (ahead + period) / NS))

    def retarget(self, target: float, ramp_s: float, continuous: bool) -> Retarget:
        """
        Ramp the speed factor to ``target`` from the first tick still to go out.

        ``ramp_s``: s for a full 0 to 1 change. A pending plan that continues the served one
        (``continuous``) from a later instant, where the ramp moves the served plan on, is
        withdrawn, to be planned again. Ramps that ended are folded into the schedule, up to
        the pending plan's start (its tau there is not fixed yet).
        """
        with self._lock:
            # Not started yet (configured, never active): from now.
            start = self._now() if self._grid is None else self._grid.stamp(self._tick + 1)
            withdrawn = self._pending
            if (withdrawn is None or withdrawn.previous is None or not continuous or
                    withdrawn.start_ns <= start):
                withdrawn = None
            else:
                self._pending = None
            pending = self._pending
            fold = start if pending is None else min(start, pending.start_ns)
            self._schedule = self._schedule.retarget(target, start, ramp_s, fold)
            return Retarget(self._schedule, start, fold, withdrawn)

    def free_retired(self) -> None:
        """Free the plans that were replaced (their rows), in the calling thread."""
        with self._lock:
            retired, self._retired = self._retired, []
        retired.clear()

    # --- the ticks -----------------------------------------------------------------------------

    def _start_grid(self) -> None:
        """
        (Re)start the tick grid: tick 0 is now (the timer's last call with one).

        If the clock is more than JUMP_NS behind the old grid's next tick (it jumped back), the
        plans move with the clock, so the next tick samples them where the old grid's would have.
        """
        now = self._now()
        with self._lock:
            period = self._period_ns
            if self._timer is None:
                grid = Grid(now, period)
            else:
                self._timer.timer_period_ns = period
                self._timer.reset()
                grid = Grid(now + self._timer.time_until_next_call() - period, period)
            old = self._grid
            if old is not None and old.stamp(self._tick + 1) - now > JUMP_NS:
                shift = grid.stamp(1) - old.stamp(self._tick + 1)
                self._schedule = self._schedule.shifted(shift)
                for plan in (self._served, self._pending):
                    if plan is not None:
                        plan.shift(shift, self._schedule, with_schedule=True)
            self._grid = grid
            self._tick = 0                  # the last tick published (or skipped)

    def _run(self) -> None:
        """Tick thread: sleep to each tick's deadline, then publish it."""
        if self._priority:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self._priority))
            except OSError as error:
                self._logger.warning(f'tick_priority {self._priority}: SCHED_FIFO refused '
                                     f'({error}); the ticks run at normal priority '
                                     '(tick_priority 0: no real-time request)')
        while not self._stop.is_set() and self._tick_safely(self._next_tick):
            pass

    def _next_tick(self) -> None:
        """Tick thread: sleep to the next tick's deadline (a period at most), then publish."""
        if self._regrid.is_set():
            self._regrid.clear()
            self._start_grid()
        grid = self._grid
        wait = grid.stamp(self._tick + 1) - self._now()
        if wait > 0:            # at most a period at a time: a clock stepped back is seen
            time.sleep(min(wait, grid.period_ns) / NS)
        self._on_tick()

    def _tick_safely(self, tick: Callable[[], None]) -> bool:
        """Run ``tick``; log a bug instead of raising (the output must go on); False: shut down."""
        try:
            tick()
        except Exception:       # noqa: B902
            if not self._context.ok():
                return False
            self._logger.error(traceback.format_exc(), throttle_duration_sec=10.0)
        return True

    def _on_tick(self) -> None:
        now = self._now()
        grid = self._grid
        due = grid.index(now)
        if abs(due - self._tick) * grid.period_ns > JUMP_NS:
            jump = (due - self._tick) * grid.period_ns / NS
            self._logger.warning(
                f'ticks {jump:g} s off the clock (a clock jump or a stall): restarting the tick '
                'grid' + ('; the plans move back with the clock' if jump < 0 else ''))
            if due > self._tick and self._begun:    # forward: those in between did not go out
                self._counts.ticks_missed += due - self._tick - 1
            self._start_grid()
            return
        first = max(self._tick + 1, due - CATCH_UP_TICKS + 1)
        if self._begun:             # the first call's skipped ticks precede every tick out
            self._counts.ticks_missed += max(0, first - self._tick - 1)
        self._begun = True
        for j in range(first, due + 1):
            self._publish_tick(grid, j)
        plan = self._served
        if plan is None or not plan.refill(self._grid, self._tick + 1, self._schedule):
            self._after_tick()

    def _publish_tick(self, grid: Grid, j: int) -> None:
        stamp = grid.stamp(j)
        with self._lock:                    # a new plan can take over from tick j + 1 on
            self._tick = j
            pending = self._pending
            schedule = self._schedule
            switched = pending is not None and stamp >= pending.start_ns
            if switched:        # no later ramp changes tau at its start: fixed
                pending.start_tau = float(schedule.tau([pending.start_ns])[0])
                self._retired.append(self._served)
                self._served, self._pending = pending, None
                self._counts.replans += pending.previous is not None and pending.source != HELD
                self._switches += 1
                self._on_switch(pending, self._switches, stamp)
        try:
            self._publish_state(grid, j, stamp, schedule)
        finally:
            if switched:    # after the tick: waking the waiting executor costs the GIL
                self._took_over.set()

    def _publish_state(self, grid: Grid, j: int, stamp: int, schedule: SpeedSchedule) -> None:
        plan = self._served
        if plan is None:
            return
        if plan.source not in RESTING and not plan.past_end(grid, j, schedule):
            self._state = ServingState.MOVING
        elif self.hold_after_end or plan.source in RESTING:
            self._state = ServingState.HOLDING
        elif plan.ended:
            if self._tick_log is not None:  # no more ticks: queue the last run now
                self._tick_log.hand_over()
            self._state = ServingState.IDLE
            return
        else:
            plan.ended = True
        rows, k = plan.rows_at(grid, j, schedule)
        for publisher, data in zip(self._publishers, self._cdr.pack(stamp, rows[k])):
            publisher.publish(data)
        self._published_ns = stamp
        if self._tick_log is not None:      # the writer thread packs them again, in runs
            self._tick_log.add(rows, k, stamp, self._now())
        self._counts.ticks_published += 1
