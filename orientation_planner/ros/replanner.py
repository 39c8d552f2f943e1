"""
Replanning in the node: an input planned beside the ticks and offered to them as the next plan.

An input is parsed, checked and planned in its subscription callback (the executor thread) by
``core.replan.plan_input``, while the ticks go on; its docstring has the rule. A plan that
continues the served one (``replan: continuous``) starts at the next tick S from the commanded
state there, added as a knot before a waypoint 0 stamped later, else in its place; any other
starts at S or at waypoint 0's later stamp, from waypoint 0. While the ticks have a thread of
their own, S is a planning lead later, where the served plan will be when planning is done,
so that the new plan takes over exactly at S and velocity and omega carry on. If the served
plan or the grid changed meanwhile it is planned again. A newer input replaces a pending plan,
and the subscriptions keep only the newest unread message, so a flood of inputs is coalesced
at the reader. See ros/ticker.py for the hand-over.
"""

import time
from typing import Callable

from ..core.kernels import PlanBuffers, PoseArrayHeader
from ..core.replan import NS, plan_input
from ..errors import PlanningError
from . import direct
from .inputs import InputTopic
from .messages import InputKind
from .parameters import NodeParameters
from .plan import Origin, Plan, state_at_switch
from .ticker import Basis, Offer, Ticker

PLAN_ATTEMPTS = 3           # plannings of one input when the state it started from went stale
LEAD_FACTOR = 1.5           # planning lead: this times the last planning's duration...
LEAD_DECAY = 0.9            # ... or this times the lead before, whichever is longer
INITIAL_LEAD = 0.002        # s, before the first planning


class Replanner:
    """
    Plans the node's inputs from the served plan and offers them to the ticker (executor thread).

    ``inputs``: the input topics by name; ``parameters``: the node's, whose Config plans.
    """

    def __init__(self, ticker: Ticker, inputs: dict[str, InputTopic],
                 parameters: NodeParameters, now_ns: Callable[[], int]) -> None:
        """Plan for ``ticker``'s served plan, at first with the INITIAL_LEAD."""
        self._ticker = ticker
        self._inputs = inputs
        self._parameters = parameters
        self._now = now_ns
        self._lead = INITIAL_LEAD           # s, see basis
        self._planned: tuple[int, int] | None = None   # (knots, ticks) of the last direct plan
        self._buffers: PlanBuffers | None = None        # for the next one, see prepare

    def basis(self) -> Basis:
        """
        Return the ticker's Basis, with the first tick a new plan may start at.

        With the tick thread, a plan that continues the served one starts where that plan will
        be when planning is done (the planning lead, from the durations of recent plannings):
        it takes over at its start, so velocity and omega carry on without a step.
        """
        basis = self._ticker.basis()
        if (basis.served is not None and self._ticker.threaded and
                self._parameters.config.replan == 'continuous'):
            grid = basis.grid
            lead = grid.stamp(grid.first_at(self._now() + round(self._lead * NS)))
            if lead > basis.next_tick_ns:
                basis = Basis(basis.served, grid, lead, basis.switches, basis.schedule)
        return basis

    def accept(self, topic: str, data: bytes, now_ns: int,
               header: PoseArrayHeader | None = None) -> tuple[Plan, str]:
        """
        Plan one input and make it the pending plan -> (Plan, log note); PlanningError if bad.

        ``header``: ``pose_array_header(data)`` of these bytes, read when they were sized
        (InputExtent), else read here.

        If a pending plan took over or the grid restarted meanwhile (the state planned from is
        stale), or a continuing plan's start went out before planning was done, it plans again
        from the new state. A plan with nothing to continue (none served, or ``replan:
        restart``) that missed its start starts at the first tick still to go out.
        """
        for attempt in range(1, PLAN_ATTEMPTS + 1):
            basis = self.basis()
            began = time.perf_counter()
            plan, note = self.plan(topic, data, now_ns, basis, header)
            self._lead = max(LEAD_FACTOR * (time.perf_counter() - began),
                             LEAD_DECAY * self._lead)
            continuing = (basis.served is not None and
                          self._parameters.config.replan == 'continuous')
            planned_start = plan.start_ns
            offer = self._ticker.offer(plan, basis,
                                       late_ok=not continuing or attempt == PLAN_ATTEMPTS)
            if offer is not Offer.PENDING:
                continue                    # again, from the new state or with a longer lead
            if continuing and plan.start_ns != planned_start:
                # It starts at the first tick still to go out, from a state that is no longer
                # the served one: the jump is reported.
                note += (f'; planned past its start {PLAN_ATTEMPTS} times: starts '
                         f'{(plan.start_ns - planned_start) / NS:.4f} s late, with a jump')
            return plan, note
        raise PlanningError(f'the served plan changed {PLAN_ATTEMPTS} times while this input '
                            'was planned; send it again')

    def prepare(self) -> None:
        """
        Allocate the arrays of the next input the direct path plans, if sized like the last.

        After a hand-over (the node calls it once the plan's first tick has had its turn), not
        in the planning time: a replan of a PoseArray as large as the last then allocates
        nothing. Each set is used once (the plan keeps its arrays).
        """
        planned, self._planned = self._planned, None
        if planned is not None:
            self._buffers = PlanBuffers.allocate(*planned)

    def plan(self, topic: str, data: bytes, now_ns: int, basis: Basis | None = None,
             header: PoseArrayHeader | None = None) -> tuple[Plan, str]:
        """
        Parse, check and plan one input (CDR bytes) from ``basis`` -> (Plan, note).

        ``header``: ``pose_array_header(data)``, if read already.

        The plan is not offered to the ticks (see accept); its first ticks are sampled.
        PlanningError if the input is bad.
        """
        basis = self.basis() if basis is None else basis
        served, grid, schedule = basis.served, basis.grid, basis.schedule
        source = self._inputs[topic]
        config = self._parameters.config
        buffers, self._buffers = self._buffers, None        # used once
        origin = Origin(now_ns, basis.next_tick_ns,
                        None if served is None else basis.switches, self._parameters.changes,
                        schedule.version, data)
        fast = (direct.plan(config, topic, data, now_ns, basis, origin, buffers, header)
                if source.kind is InputKind.POSE_ARRAY else None)
        if fast is not None:            # its first ticks sampled in the same call
            self._planned = fast.buffers.knots, fast.buffers.ticks
            return fast.plan, fast.note
        self._planned = None
        read = source.read(data)
        replan = plan_input(
            config, read, now_ns, basis.next_tick_ns,
            None if served is None else (lambda stamp: served.state(grid, stamp, schedule)),
            check_knots=False)          # done with its first block, below
        plan = Plan(replan.trajectory, replan.start_ns, topic, len(read),
                    state_at_switch(replan.start_state, served, grid, replan.start_ns, schedule),
                    origin, replan.start_offset)
        plan.first_block(grid, grid.first_at(replan.start_ns), schedule)  # its first ticks
        return plan, replan.note
