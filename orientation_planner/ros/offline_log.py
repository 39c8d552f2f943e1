"""
``orientation-planner plan -o OUT.mcap``: an offline plan recorded as the node records a run.

The MCAP file holds the same topics as a node's log: the input ``waypoints`` (PoseArray), the
``planned_path`` and the samples on ``pose``, ``twist`` and ``accel``, stamped from the moment
the plan was made. A metadata record ``orientation_planner.plan`` (log_records.PLAN_METADATA)
keeps the waypoint file, so ``verify`` can plan it again and compare.
"""

import functools
import os
from pathlib import Path
import shutil
import tempfile
import time

import numpy as np
from rclpy.serialization import serialize_message

from . import messages
from ..errors import PlanningError
from ..bag.records import PLAN_METADATA
from ..bag.recorder import BagRecorder
from ..core.trajectory import PoseTrajectory, TrajectorySample
from ..core.waypoints import WaypointRequest

#: Poses of planned_path.
PATH_POSES = 100
#: Ticks (3 messages each) queued at a time (the recorder's lane holds 3 333).
RUN_TICKS = 1000


def write_plan_mcap(output: str | os.PathLike, source_file: str | os.PathLike,
                    request: WaypointRequest, trajectory: PoseTrajectory,
                    sample: TrajectorySample) -> None:
    """Record ``sample`` of ``trajectory`` (planned from ``request``) into one MCAP file."""
    output = Path(output)
    start_ns = time.time_ns()
    stamps = start_ns + np.round(sample.t * messages.NS).astype(np.int64)
    frame = request.frame_id
    with tempfile.TemporaryDirectory(dir=output.parent or '.') as scratch:
        recorder = BagRecorder(scratch, name=output.stem, serialize=serialize_message)
        if recorder.error:
            raise PlanningError(f'{output}: cannot record: {recorder.error}')
        recorder.add_metadata(PLAN_METADATA, {
            'waypoint_file': Path(source_file).read_text(encoding='utf-8'),
            'source': str(source_file), 'start_ns': str(start_ns)})
        recorder.write('waypoints', messages.pose_array_message(
            frame, _positions(request), request.orientations, start_ns), start_ns)
        path_sample = trajectory.sample(np.linspace(0.0, trajectory.duration, PATH_POSES))
        path_stamps = start_ns + np.round(path_sample.t * messages.NS).astype(np.int64)
        poses = messages.stamped_poses(frame, path_stamps, path_sample.p, path_sample.q)
        recorder.write('planned_path', messages.path_message(frame, start_ns, poses), start_ns)
        topics = ('pose', 'twist', 'accel')
        for topic, msg_type in zip(topics, messages.STATE_TYPES):
            recorder.add_topic(topic, msg_type)
        state_group = recorder.group(topics)
        state = messages.StateCdr(frame)
        rows = sample.rows()
        for first in range(0, len(stamps), RUN_TICKS):
            run = slice(first, first + RUN_TICKS)
            recorder.write_columns(state_group, len(stamps[run]), functools.partial(
                _pack, state, stamps[run], rows[run]))
            recorder.drain()        # faster than the disk: wait, never drop
        recorder.close()
        if recorder.error or recorder.dropped:
            raise PlanningError(f'{output}: recording failed: '
                                f'{recorder.error or f"{recorder.dropped} messages dropped"}')
        shutil.move(recorder.files[0], output)


def _pack(state, stamps, rows):
    """Writer thread: ticks stamped ``stamps`` (m,) with ``rows`` (m, 19) -> write_columns."""
    return stamps, stamps, state.pack_columns(stamps, rows)


def _positions(request):
    if request.positions is not None:
        return request.positions
    return np.zeros((len(request.times), 3))
