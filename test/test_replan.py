"""The replanning rule the node and ``verify`` share: start instant, start state, knots."""

import subprocess
import sys

import numpy as np
from orientation_planner.core import quaternion as quat
from orientation_planner.core.config import DEFAULTS, make_config
from orientation_planner.core.replan import Hold, initial_hold, NS, plan_input, Waypoints
from orientation_planner.errors import PlanningError
import pytest

POSITIONS = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0], [0.5, 0.4, 0.2]])
ORIENTATIONS = quat.from_rotvec([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [0.1, 0.6, 1.0]])
NOW = 100 * NS


def _config(**changes):
    return make_config({**DEFAULTS, **changes})


def _pose_array(stamp_ns=0, positions=POSITIONS):
    return Waypoints(stamp_ns, '', positions, ORIENTATIONS)


def test_the_core_rule_loads_no_rclpy():
    code = ('import sys, orientation_planner.core.replan\n'
            'print(any(name.split(".")[0] in ("rclpy", "mcap") for name in sys.modules))')
    run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60, check=True)
    assert run.stdout.strip() == 'False'


def test_the_initial_pose_is_held_at_rest():
    assert initial_hold(_config()) is None
    hold = initial_hold(_config(initial_pose=[0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 2.0]))
    assert isinstance(hold, Hold) and hold.duration == 0.0 and hold.knot_times is None
    sample = hold.sample([-1.0, 0.0, 5.0])
    np.testing.assert_array_equal(sample.p, np.tile([0.1, 0.2, 0.3], (3, 1)))
    np.testing.assert_array_equal(sample.q, np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)))
    assert not np.any(np.hstack([sample.v, sample.a, sample.omega, sample.alpha]))


def test_a_pose_array_starts_at_the_next_tick_or_its_later_stamp():
    config = _config(segment_duration=0.5)
    now = plan_input(config, _pose_array(), NOW, NOW + 7, None)
    assert now.start_ns == NOW + 7 and now.trajectory.duration == 1.0 and now.note == ''
    later = plan_input(config, _pose_array(NOW + NS), NOW, NOW + 7, None)
    assert later.start_ns == NOW + NS
    past = plan_input(config, _pose_array(NOW - NS), NOW, NOW + 7, None)
    assert past.start_ns == NOW + 7 and 'in the past: starting now' in past.note


def test_a_continuing_plan_starts_from_the_commanded_state_and_a_restart_does_not():
    served = plan_input(_config(), _pose_array(), NOW, NOW, None).trajectory
    asked = []

    def commanded(stamp_ns):
        asked.append(stamp_ns)
        return served.sample([(stamp_ns - NOW) / NS]).state(0)
    other = POSITIONS[::-1].copy()
    continuing = plan_input(_config(), _pose_array(positions=other), NOW, NOW + NS // 2,
                            commanded)
    assert asked == [NOW + NS // 2]
    np.testing.assert_allclose(continuing.trajectory.sample([0.0]).p[0],
                               served.sample([0.5]).p[0], atol=1e-12)
    assert continuing.start_state is not None
    restart = plan_input(_config(replan='restart'), _pose_array(positions=other), NOW,
                         NOW + NS // 2, commanded)
    assert asked == [NOW + NS // 2] and restart.start_state is None
    np.testing.assert_allclose(restart.trajectory.sample([0.0]).p[0], other[0], atol=1e-12)


def test_duplicates_and_other_frames_are_named():
    with pytest.raises(PlanningError, match='waypoint 2: duplicates waypoint 1'):
        plan_input(_config(), Waypoints(0, '', POSITIONS[[0, 1, 1]], ORIENTATIONS[[0, 1, 1]]),
                   NOW, NOW, None)
    with pytest.raises(PlanningError, match="'map' is not the planner frame 'world'"):
        plan_input(_config(), Waypoints(0, 'map', POSITIONS, ORIENTATIONS), NOW, NOW, None)
