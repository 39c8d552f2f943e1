"""``orientation-planner verify``: plan a log's inputs again and compare with its outputs."""

from dataclasses import dataclass

import numpy as np

from . import quaternion as quat
from .errors import PlanningError
from .logs import decode, read_log
from .offline_log import PLAN_METADATA, replan_offline


@dataclass(frozen=True)
class VerifyReport:
    """Largest deviations of the logged poses from the re-planned ones: m and rad."""

    position_error: float
    orientation_error: float
    lines: tuple


def logged_poses(log):
    """Stamps (n,) ns, positions (n, 3), orientations (n, 4) wxyz of the log's ``pose`` topic."""
    from .messages import pose_arrays
    messages = log.on('pose')
    if not messages:
        raise PlanningError('the log has no pose messages to verify')
    stamps = np.array([m.publish_time for m in messages], dtype=np.int64)
    positions, orientations = pose_arrays([decode(m).pose for m in messages])
    return stamps, positions, orientations


def replan_node(log):
    """
    Plan a node's log again -> (stamps_ns (n,), TrajectorySample) at its ``pose`` stamps.

    Uses the node's own planning rule (``node.plan_input``) with the logged parameters, for
    every input that took over (the switch records), each from the plan it was planned from.
    Parameter changes made while the node ran are not in the log and are not replayed.
    """
    import json

    from .logs import INPUT_TOPICS
    from .messages import NS, read_path, read_pose_array
    from .log_records import PARAMETERS_METADATA, SWITCH_METADATA
    from .node import make_config, plan_input
    config = make_config({name: json.loads(value)
                          for name, value in log.metadata[PARAMETERS_METADATA].items()})
    inputs = {(m.topic, m.log_time): m for m in log.messages
              if m.topic.rpartition('/')[2] in INPUT_TOPICS}
    switches = sorted((int(name.rpartition('/')[2]), record) for name, record
                      in log.metadata.items() if name.startswith(SWITCH_METADATA + '/'))
    plans = {}                                       # number -> (start_ns, trajectory)
    if config.initial_pose:
        pose = np.asarray(config.initial_pose, dtype=float)
        plans[0] = (0, _held(pose[:3], quat.normalize(quat.from_xyzw(pose[3:]))))
    served = []                                      # (switch_ns, start_ns, trajectory)
    for number, record in switches:
        key = (record['topic'], int(record['received_ns']))
        if key not in inputs:
            raise PlanningError(f'switch {number}: its input on {key[0]} is not in the log')
        reader = read_path if key[0].endswith('waypoint_path') else read_pose_array
        origin = plans.get(int(record['continues'])) if record['continues'] else None
        commanded = None if origin is None else (
            lambda stamp, o=origin: o[1].sample([(stamp - o[0]) / NS]).state(0))
        trajectory, _, _ = plan_input(config, reader(inputs[key].data), key[1],
                                      int(record['next_tick_ns']), commanded)
        # The node may have moved a plan's start to a later tick (it missed its start while
        # it was planned): its clock starts at the logged start_ns.
        start = int(record['start_ns'])
        plans[number] = (start, trajectory)
        served.append((int(record['switch_ns']), start, trajectory))
    stamps = np.array([m.publish_time for m in log.on('pose')], dtype=np.int64)
    if not served:
        raise PlanningError('the log has no plan that took over: nothing to verify')
    owner = np.searchsorted([switch for switch, _, _ in served], stamps, side='right') - 1
    if np.any(owner < 0):
        raise PlanningError('the log has poses before its first plan (initial_pose): only '
                            'planned poses can be verified')
    rows = [None] * len(stamps)
    for k in np.unique(owner):
        _, start, trajectory = served[k]
        where = np.flatnonzero(owner == k)
        sample = trajectory.sample((stamps[where] - start) / NS)
        for i, index in enumerate(where):
            rows[index] = (sample.p[i], sample.q[i])
    return stamps, _Poses(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]))


@dataclass(frozen=True)
class _Poses:
    p: np.ndarray
    q: np.ndarray


def _held(position, orientation):
    from .position import HoldPath
    from .orientation import PointToPoint
    from .trajectory import PoseTrajectory
    return PoseTrajectory(HoldPath(position, 1e-9), PointToPoint(orientation, orientation, 1e-9))


def verify_log(path):
    """Re-plan the log at ``path`` and measure how far its recorded poses are -> VerifyReport."""
    return verify(read_log(path), path)


def verify(log, path):
    """Re-plan a Log read from ``path`` and compare with its recorded poses -> VerifyReport."""
    from .log_records import PARAMETERS_METADATA
    if PLAN_METADATA in log.metadata:
        stamps, expected = replan_offline(log)
    elif PARAMETERS_METADATA in log.metadata:
        stamps, expected = replan_node(log)
    else:
        raise PlanningError(f'{path}: no planner metadata record; was it written by '
                            'orientation_planner?')
    logged_stamps, positions, orientations = logged_poses(log)
    if not np.array_equal(logged_stamps, stamps):
        raise PlanningError(f'{path}: re-planned stamps differ from the logged ones')
    position_error = np.linalg.norm(positions - expected.p, axis=1)
    angle = quat.to_rotvec(quat.multiply(orientations, quat.conjugate(expected.q)))
    orientation_error = np.linalg.norm(angle, axis=1)
    worst = int(np.argmax(orientation_error))
    truncated = ' (TRUNCATED: read up to the cut)' if log.truncated else ''
    lines = (f'log             {path}{truncated}',
             f'poses compared  {len(stamps)}',
             f'max position deviation     {position_error.max():.3g} m',
             f'max orientation deviation  {orientation_error.max():.3g} rad '
             f'(at pose {worst})')
    return VerifyReport(float(position_error.max()), float(orientation_error.max()), lines)
