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


def verify_log(path):
    """Re-plan the log at ``path`` and measure how far its recorded poses are -> VerifyReport."""
    log = read_log(path)
    if PLAN_METADATA in log.metadata:
        stamps, expected = replan_offline(log)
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
