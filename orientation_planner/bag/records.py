"""
The planner node's metadata records in its logs: written by the node, read by info and verify.

MCAP metadata records are string maps. A node's log holds its parameters at start
(``orientation_planner/parameters``, JSON values), each input that took over
(``orientation_planner/switch/<n>``, numbered from 1; after a lifecycle deactivate, the pose
held, topic HELD) and each run-time parameter change it accepted
(``orientation_planner/parameter_change/<n>``, numbered from 1), each speed factor it accepted
(``orientation_planner/speed_scaling/<n>``, numbered from 1); an offline plan's log, the
waypoint file it planned (``orientation_planner.plan``). Each record is defined once here: its
name, and a dataclass that writes and reads it.
"""

from dataclasses import dataclass
import json

PARAMETERS_METADATA = 'orientation_planner/parameters'
#: An offline plan's record (``plan -o OUT.mcap``): the waypoint file, its path, start_ns.
PLAN_METADATA = 'orientation_planner.plan'
SWITCH_METADATA = 'orientation_planner/switch'
#: The topic of a switch to no input: after a deactivate, the last commanded pose held at rest
#: (at the state of the plan it continues at ``next_tick_ns``, the last tick published).
HELD = 'held'
PARAMETER_CHANGE_METADATA = 'orientation_planner/parameter_change'
SPEED_SCALING_METADATA = 'orientation_planner/speed_scaling'


def parameters_record(values: dict) -> dict[str, str]:
    """Return the parameters record of ``values`` (name -> value): each value as JSON."""
    return {name: json.dumps(value, default=list) for name, value in values.items()}


def read_parameters(record: dict[str, str]) -> dict:
    """Return the parameter values (name -> value) of a parameters record."""
    return {name: json.loads(value) for name, value in record.items()}


def numbered(name: str, kind: str) -> int | None:
    """Return the number of record ``name`` if it is a numbered record of ``kind``, else None."""
    prefix, _, number = name.rpartition('/')
    return int(number) if prefix == kind and number.isdigit() else None


@dataclass(frozen=True)
class Switch:
    """
    An input that took over: the node plans it again from these figures (ns, node clock).

    ``continues``: the number of the switch whose plan it was planned from (0: initial_pose;
    None: nothing was served). ``parameter_changes``: how many run-time parameter changes the
    node had applied when it planned the input (None in logs written before they were logged);
    ``speed_scalings``: how many speed factors, likewise (None: before speed scaling).
    """

    number: int
    topic: str
    received_ns: int
    next_tick_ns: int
    start_ns: int
    switch_ns: int
    continues: int | None
    parameter_changes: int | None = None
    speed_scalings: int | None = None

    def record(self) -> tuple[str, dict[str, str]]:
        """Return the metadata record: (name, string map)."""
        data = {'topic': self.topic, 'received_ns': str(self.received_ns),
                'start_ns': str(self.start_ns), 'switch_ns': str(self.switch_ns),
                'next_tick_ns': str(self.next_tick_ns),
                'continues': '' if self.continues is None else str(self.continues)}
        if self.parameter_changes is not None:
            data['parameter_changes'] = str(self.parameter_changes)
        if self.speed_scalings is not None:
            data['speed_scalings'] = str(self.speed_scalings)
        return f'{SWITCH_METADATA}/{self.number}', data

    @classmethod
    def read(cls, name: str, data: dict[str, str]) -> 'Switch':
        """Read a Switch from its metadata record (KeyError, ValueError if malformed)."""
        changes, scalings = data.get('parameter_changes'), data.get('speed_scalings')
        return cls(numbered(name, SWITCH_METADATA), data['topic'], int(data['received_ns']),
                   int(data['next_tick_ns']), int(data['start_ns']), int(data['switch_ns']),
                   int(data['continues']) if data['continues'] else None,
                   None if changes is None else int(changes),
                   None if scalings is None else int(scalings))


@dataclass(frozen=True)
class ParameterChange:
    """A run-time parameter change the node accepted: when (ns, node clock) and the new values."""

    number: int
    time_ns: int
    values: dict

    def record(self) -> tuple[str, dict[str, str]]:
        """Return the metadata record: (name, string map) with the values as JSON."""
        return (f'{PARAMETER_CHANGE_METADATA}/{self.number}',
                {'time_ns': str(self.time_ns), **parameters_record(self.values)})

    @classmethod
    def read(cls, name: str, data: dict[str, str]) -> 'ParameterChange':
        """Read a ParameterChange from its metadata record (KeyError, ValueError if malformed)."""
        values = read_parameters({k: v for k, v in data.items() if k != 'time_ns'})
        return cls(numbered(name, PARAMETER_CHANGE_METADATA), int(data['time_ns']), values)

    def describe(self) -> str:
        """Return the new values as ``name=value`` pairs."""
        return ', '.join(f'{name}={json.dumps(value)}' for name, value in self.values.items())


@dataclass(frozen=True)
class SpeedScaling:
    """
    A speed factor the node accepted: its retarget, as verify builds the factor schedule again.

    ``number``: the schedule's version it made; ``received_ns``: when it came (node clock);
    ``start_ns``: the tick its ramp starts at; ``fold_ns``: up to where ended ramps were folded;
    ``ramp_s``: speed_scaling_ramp then; ``source``: the topic, or the parameter's name.
    """

    number: int
    received_ns: int
    target: float
    start_ns: int
    fold_ns: int
    ramp_s: float
    source: str

    def record(self) -> tuple[str, dict[str, str]]:
        """Return the metadata record: (name, string map); floats as exact reprs."""
        return (f'{SPEED_SCALING_METADATA}/{self.number}',
                {'received_ns': str(self.received_ns), 'target': repr(self.target),
                 'start_ns': str(self.start_ns), 'fold_ns': str(self.fold_ns),
                 'ramp_s': repr(self.ramp_s), 'source': self.source})

    @classmethod
    def read(cls, name: str, data: dict[str, str]) -> 'SpeedScaling':
        """Read a SpeedScaling from its metadata record (KeyError, ValueError if malformed)."""
        return cls(numbered(name, SPEED_SCALING_METADATA), int(data['received_ns']),
                   float(data['target']), int(data['start_ns']), int(data['fold_ns']),
                   float(data['ramp_s']), data['source'])
