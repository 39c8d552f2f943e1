"""
``orientation-planner verify``: plan a log's inputs again and compare with its outputs.

The logged poses are read a chunk at a time and compared with the plans as they come, so the
memory taken is the plans' (and one chunk's), not the log's. A node's log is planned again with
the node's own rule (``core.replan.plan_input``), its parameters at start and every run-time
change it logged, applied to the inputs planned after it; under speed scaling, on the plan clocks
of the factor schedule built again from its speed_scaling records (core/scaling.py). The logged
twists and accels are compared too, in the axes the node published them in (its
``twist_frame``: fixed, or body: R(q)^T times each vector). Topics are found as the node named
them, under any remapping: the inputs on the topics of its switch records, read by their logged
type; the outputs by their logged types (PoseStamped, TwistStamped, AccelStamped).
"""

from dataclasses import dataclass

import numpy as np

from .core import quaternion as quat
from .core.config import Config, DEFAULTS, make_config
from .core.replan import Hold, initial_hold, NS, plan_input
from .core.scaling import scale_sample, ScalingAt, SpeedSchedule
from .core.trajectory import TrajectorySample
from .errors import PlanningError
from .bag.records import (HELD, numbered, ParameterChange, PARAMETER_CHANGE_METADATA,
                          PARAMETERS_METADATA, PLAN_METADATA, read_parameters,
                          SPEED_SCALING_METADATA, SpeedScaling, Switch, SWITCH_METADATA)
from .bag.reader import LogFiles, MessageBatch, stamped_values
from .bag.summary import input_lines

#: The outputs compared, by logged type: a node logs one channel of each (``pose``, ``twist``,
#: ``accel``, under any remapping); a log with more of one type would have all compared.
STATE_KINDS = {'geometry_msgs/msg/PoseStamped': 'pose',
               'geometry_msgs/msg/TwistStamped': 'twist',
               'geometry_msgs/msg/AccelStamped': 'accel'}


class CannotVerify(PlanningError):
    """The log lacks what planning it again needs: not a deviation, and not a bad argument."""


@dataclass(frozen=True)
class VerifyReport:
    """
    Largest deviations of the logged outputs from the re-planned ones: m and rad.

    ``velocity_error`` (m/s) and ``omega_error`` (rad/s): of the logged twists;
    ``acceleration_error`` (m/s^2) and ``alpha_error`` (rad/s^2): of the logged accels (0: none
    logged). Each is the largest norm of a difference vector.
    """

    position_error: float
    orientation_error: float
    lines: tuple
    velocity_error: float = 0.0
    omega_error: float = 0.0
    acceleration_error: float = 0.0
    alpha_error: float = 0.0

    @property
    def derivative_error(self) -> float:
        """Return the largest deviation of the twists and accels."""
        return max(self.velocity_error, self.omega_error, self.acceleration_error,
                   self.alpha_error)

    @property
    def worst(self) -> float:
        """Return the largest deviation of all (the one a tolerance is held against)."""
        return max(self.position_error, self.orientation_error, self.derivative_error)


def logged_poses(batch: MessageBatch) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stamps (m,) ns, positions (m, 3), orientations (m, 4) wxyz of a batch of poses."""
    values = stamped_values(batch, 7)
    return batch.publish_times, values[:, :3], quat.from_xyzw(values[:, 3:])


class _OfflinePlan:
    """The plan of an offline log (``plan -o OUT.mcap``): its waypoint file planned again."""

    def __init__(self, log):
        import yaml

        from .core.waypoints import build_trajectory, parse_waypoints
        record = log.metadata[PLAN_METADATA]
        self._trajectory = build_trajectory(parse_waypoints(yaml.safe_load(
            record['waypoint_file'])))
        self._start = int(record['start_ns'])
        self.notes = ()
        self.body_axes = False          # plan -o OUT.mcap writes fixed-frame twists

    def sample(self, stamps):
        """Return the TrajectorySample at stamps (m,) ns."""
        return self._trajectory.sample((stamps - self._start) / NS)


class _NodePlans:
    """
    A node's plans, planned again in the order of its switch records as the poses need them.

    Switch k is planned with the parameters at start and the first ``parameter_changes`` of the
    logged changes, from the plan it continued; a plan is dropped once the poses have passed it
    and no switch still to plan continues it.
    """

    def __init__(self, log: LogFiles):
        self._log = log
        self._origin = log.time_range[0] if log.time_range else 0
        self._start = read_parameters(log.metadata[PARAMETERS_METADATA])
        self._changes = {change.number: change for change in (
            ParameterChange.read(name, data) for name, data in log.metadata.items()
            if numbered(name, PARAMETER_CHANGE_METADATA) is not None)}
        switches = sorted((Switch.read(name, data) for name, data in log.metadata.items()
                           if numbered(name, SWITCH_METADATA) is not None),
                          key=lambda switch: switch.number)
        if not switches:
            raise PlanningError('the log has no plan that took over: nothing to verify')
        self._switches = {switch.number: switch for switch in switches}
        self._order = [switch.number for switch in switches]
        self._index = {number: i for i, number in enumerate(self._order)}
        self._switch_ns = np.array([switch.switch_ns for switch in switches], dtype=np.int64)
        self._continued = {}                # plan number -> the last switch continuing it
        for switch in switches:
            if switch.continues is not None:
                self._continued[switch.continues] = switch.number
        self._inputs = self._read_inputs(log, switches)
        self._configs = {}                  # parameter changes applied -> Config
        self._plans = {}                    # plan number -> (start_ns, trajectory, start_tau)
        self.body_axes = self._config(0, switches[0]).body_frame is not None   # read-only
        self._schedules = self._speed_schedules(log, self._config(0, switches[0]).speed_scaling)
        hold = initial_hold(self._config(0, switches[0]))
        if hold is not None:
            self._plans[0] = (0, hold, 0.0)
        used = max(self._changes_before(switch) for switch in switches)
        self.notes = (f'parameter changes applied: {used} of {len(self._changes)}' + ''.join(
            f'; {self._when(change.time_ns)}: {change.describe()}'
            for number, change in sorted(self._changes.items()) if number <= used),
        ) if self._changes else ()

    def _when(self, ns):
        return f'{(ns - self._origin) / NS:.3f} s into the log'

    def _speed_schedules(self, log, factor):
        """
        Return every version of the node's factor schedule, from its speed_scaling records.

        Record 0 is the schedule at start (absent in older logs: the log's start); record k
        made version k, in force from its ramp's start tick.
        """
        records = sorted((SpeedScaling.read(name, data) for name, data in log.metadata.items()
                          if numbered(name, SPEED_SCALING_METADATA) is not None),
                         key=lambda record: record.number)
        if records and records[0].number == 0:
            first, records = records[0], records[1:]
            factor, base = first.target, first.start_ns
        else:
            base = self._origin
        if [record.number for record in records] != list(range(1, len(records) + 1)):
            raise CannotVerify('speed_scaling records are missing from the log: the factor '
                               'schedule cannot be built again')
        schedules = [SpeedSchedule.start(factor, base)]
        for record in records:      # the node's retargets, its folds included
            schedules.append(schedules[-1].retarget(record.target, record.start_ns,
                                                    record.ramp_s, record.fold_ns))
        self._ramp_starts = np.array([record.start_ns for record in records], dtype=np.int64)
        return schedules

    def _version(self, stamps):
        """Return the schedule version in force at each tick of ``stamps`` (n,) ns."""
        return np.searchsorted(self._ramp_starts, stamps, side='right')

    def _clock(self, plan, stamps, version=None):
        """Return a plan's own times (n,) s at ``stamps`` (n,) ns, and the ScalingAt there."""
        start_ns, _, start_tau = plan
        stamps = np.asarray(stamps, dtype=np.int64)
        versions = self._version(stamps) if version is None else np.full(len(stamps), version)
        times, factor, rate = np.empty(len(stamps)), np.empty(len(stamps)), np.empty(len(stamps))
        for k in np.unique(versions):
            where, schedule = versions == k, self._schedules[k]
            times[where] = schedule.plan_times(stamps[where], start_ns, start_tau)
            at = schedule.at(stamps[where])
            factor[where], rate[where] = at.factor, at.rate
        return times, ScalingAt(factor, rate)

    @staticmethod
    def _read_inputs(log, switches):
        """
        Read the CDR bytes of the inputs that took over, by (topic, receipt ns).

        Their topics are the switch records' (the node's, as remapped), read exactly.
        """
        wanted = {(switch.topic, switch.received_ns) for switch in switches}
        inputs = {}
        for batch in log.topic_batches({topic for topic, _ in wanted} - {HELD}):
            for i in np.flatnonzero(np.isin(batch.log_times, [t for _, t in wanted])):
                key = (batch.topic, int(batch.log_times[i]))
                if key in wanted:
                    start = batch.starts[i]
                    inputs[key] = bytes(batch.data[start:start + batch.sizes[i]])
        return inputs

    def _config(self, count: int, switch: Switch) -> Config:
        """Return the node's Config after its first ``count`` run-time parameter changes."""
        if count not in self._configs:
            values = dict(self._start)
            for number in range(1, count + 1):
                change = self._changes.get(number)
                if change is None:
                    raise CannotVerify(
                        f'switch {switch.number} ({self._when(switch.switch_ns)}) was planned '
                        f'after parameter change {number}, which is not in the log')
                unknown = sorted(set(change.values) - set(DEFAULTS))
                if unknown:
                    raise CannotVerify(f'parameter change {number} '
                                       f'({self._when(change.time_ns)}) sets {unknown[0]!r}, '
                                       'a parameter this verify does not know')
                values.update(change.values)
                try:
                    make_config(values)
                except PlanningError as error:
                    raise CannotVerify(f'parameter change {number} '
                                       f'({self._when(change.time_ns)}): {error}') from None
            self._configs[count] = make_config(values)
        return self._configs[count]

    def _changes_before(self, switch):
        """Count the changes applied when ``switch``'s input was planned (older logs: by time)."""
        if switch.parameter_changes is not None:
            return switch.parameter_changes
        return sum(change.time_ns <= switch.received_ns for change in self._changes.values())

    def _plan(self, number):
        """(start_ns, trajectory, start_tau) of switch ``number``, planned again (and origins)."""
        from .ros.inputs import INPUT_TOPICS, KINDS
        readers = {KINDS[msg_type].value: read for _, msg_type, read in INPUT_TOPICS}
        chain = [number]
        while chain[-1] not in self._plans:
            continues = self._switches[chain[-1]].continues
            if continues is None or continues in self._plans or continues not in self._switches:
                break
            chain.append(continues)
        for k in reversed(chain):
            if k in self._plans:
                continue
            switch = self._switches[k]
            if switch.topic == HELD:
                self._plans[k] = self._held(switch)
                continue
            key = (switch.topic, switch.received_ns)
            if key not in self._inputs:
                raise CannotVerify(f'switch {k}: its input on {key[0]} '
                                   f'({self._when(key[1])}) is not in the log')
            origin = None if switch.continues is None else self._plans.get(switch.continues)
            if switch.continues is not None and origin is None:
                raise CannotVerify(f'switch {k} continues plan {switch.continues}, which is not '
                                   'in the log')
            version = switch.speed_scalings or 0      # of the schedule it was planned on
            commanded = None if origin is None else (
                lambda stamp, o=origin: o[1].sample(self._clock(o, [stamp], version)[0]).state(0))
            reader = readers[self._log.topics[key[0]]]      # by the logged type
            changes = self._changes_before(switch)
            try:
                trajectory = plan_input(self._config(changes, switch), reader(self._inputs[key]),
                                        key[1], switch.next_tick_ns, commanded).trajectory
            except CannotVerify:
                raise
            except PlanningError as error:
                raise CannotVerify(
                    f'switch {k}: the node took the input on {key[0]} '
                    f'({self._when(key[1])}) but with the logged parameters'
                    f'{f" and {changes} changes" if changes else ""} it is refused: {error} '
                    '(were parameters changed at run time in a log older than parameter_change '
                    'records?)') from None
            # The node may have moved a plan's start to a later tick (it missed its start while
            # it was planned): its clock starts at the logged start_ns.
            # Its plan clock's start, fixed when it took over, with the schedule then.
            start_tau = float(self._schedules[int(self._version([switch.switch_ns])[0])].tau(
                [switch.start_ns])[0])
            self._plans[k] = (switch.start_ns, trajectory, start_tau)
        return self._plans[number]

    def _held(self, switch):
        """(start_ns, Hold, 0.0) of a HELD switch: its plan's pose at the last tick before it."""
        origin = self._plans.get(switch.continues)
        if origin is None:
            raise CannotVerify(f'switch {switch.number} holds the pose of plan '
                               f'{switch.continues}, which is not in the log')
        times, _ = self._clock(origin, [switch.next_tick_ns], switch.speed_scalings or 0)
        state = origin[1].sample(times).state(0)
        return switch.start_ns, Hold(state.position, state.orientation), 0.0

    def sample(self, stamps) -> TrajectorySample:
        """Return the TrajectorySample at stamps (m,) ns, its derivatives on the node clock."""
        owner = np.searchsorted(self._switch_ns, stamps, side='right') - 1     # -1: held
        if np.any(owner < 0) and 0 not in self._plans:
            raise PlanningError('the log has poses before its first plan and no initial_pose '
                                'held them')
        columns = {name: np.empty((len(stamps), 4 if name == 'q' else 3))
                   for name in ('p', 'v', 'a', 'q', 'omega', 'alpha')}
        factor, rate = np.empty(len(stamps)), np.empty(len(stamps))
        for k in np.unique(owner):
            plan = self._plans[0] if k < 0 else self._plan(self._order[k])
            where = owner == k
            times, at = self._clock(plan, stamps[where])
            sample = plan[1].sample(times)
            for name, values in columns.items():
                values[where] = getattr(sample, name)
            factor[where], rate[where] = at.factor, at.rate
        if len(owner):
            self._drop(int(owner.min()))
        sample = TrajectorySample(stamps, **columns)
        if self._schedules[-1].scaled:      # a scaled version is never followed by an unscaled
            sample = scale_sample(sample, ScalingAt(factor, rate))
        return sample

    def _drop(self, current):
        """Forget the plans before switch index ``current`` that no later switch continues."""
        planned = max(self._plans, default=0)
        for number in [n for n in self._plans if n != 0]:
            if self._index[number] < current and self._continued.get(number, 0) <= planned:
                del self._plans[number]


def verify_log(path) -> VerifyReport:
    """Re-plan the log at ``path`` and measure how far its recorded poses are -> VerifyReport."""
    return verify(LogFiles(path))


def verify(log: LogFiles) -> VerifyReport:
    """
    Re-plan a log opened as LogFiles and compare with its recorded poses -> VerifyReport.

    PlanningError if it is not a planner's log or has no poses; CannotVerify if it lacks what
    planning it again needs (a parameter change, an input).
    """
    from .ros.log_messages import decode
    if PLAN_METADATA in log.metadata:
        plans = _OfflinePlan(log)
    elif PARAMETERS_METADATA in log.metadata:
        plans = _NodePlans(log)
    else:
        raise PlanningError(f'{log.path}: no planner metadata record; was it written by '
                            'orientation_planner?')
    count, position_error, orientation_error, worst = 0, 0.0, 0.0, 0
    errors = {name: 0.0 for name in ('v', 'omega', 'a', 'alpha')}
    counts = {'twist': 0, 'accel': 0}
    for batch in log.topic_batches(log.of_types(STATE_KINDS)):
        if not len(batch):
            continue
        kind = STATE_KINDS[batch.type]
        if kind != 'pose':          # linear, angular: v, omega or a, alpha
            for name, deviation in _derivative_deviations(batch, plans, kind).items():
                errors[name] = max(errors[name], deviation)
            counts[kind] += len(batch)
            continue
        stamps, positions, orientations = logged_poses(batch)
        sample = plans.sample(stamps)
        distance = np.linalg.norm(positions - sample.p, axis=1)
        angle = np.linalg.norm(quat.to_rotvec(quat.multiply(orientations,
                                                            quat.conjugate(sample.q))), axis=1)
        position_error = max(position_error, float(distance.max()))
        if angle.max() > orientation_error or not count:
            orientation_error, worst = float(angle.max()), count + int(np.argmax(angle))
        count += len(batch)
    if not count:
        raise PlanningError('the log has no pose messages to verify')
    truncated = ' (TRUNCATED: read up to the cut)' if log.truncated else ''
    axes = 'body axes' if plans.body_axes else 'fixed frame'
    lines = (f'log             {log.path}{truncated}',
             f'poses compared  {count}',
             f'max position deviation     {position_error:.3g} m',
             f'max orientation deviation  {orientation_error:.3g} rad (at pose {worst})',
             f'max twist deviation        {errors["v"]:.3g} m/s, {errors["omega"]:.3g} rad/s '
             f'({counts["twist"]} twists, {axes})',
             f'max accel deviation        {errors["a"]:.3g} m/s^2, {errors["alpha"]:.3g} '
             f'rad/s^2 ({counts["accel"]} accels, {axes})',
             *input_lines(log, decode), *plans.notes)
    return VerifyReport(position_error, orientation_error, lines, *errors.values())


def _derivative_deviations(batch: MessageBatch, plans, kind: str) -> dict[str, float]:
    """
    Return the largest deviations of a batch of twists or accels from ``plans``, by name.

    ``kind`` 'twist': v m/s and omega rad/s; 'accel': a m/s^2 and alpha rad/s^2. Each is the
    largest norm of a difference vector.
    """
    values = stamped_values(batch, 6)
    expected = plans.sample(batch.publish_times)
    names = ('v', 'omega') if kind == 'twist' else ('a', 'alpha')
    linear, angular = (getattr(expected, name) for name in names)
    if plans.body_axes:                 # as the node packs them: R(q)^T times each
        inverse = quat.conjugate(expected.q)
        linear, angular = quat.rotate(inverse, linear), quat.rotate(inverse, angular)
    return {names[0]: float(np.linalg.norm(values[:, :3] - linear, axis=1).max()),
            names[1]: float(np.linalg.norm(values[:, 3:] - angular, axis=1).max())}
