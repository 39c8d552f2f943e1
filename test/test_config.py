"""The node's parameter values: defaults and the checks of make_config."""

from orientation_planner.core.config import DEFAULTS, make_config
from orientation_planner.core.waypoints import PlanOptions
from orientation_planner.errors import PlanningError
import pytest


def test_the_defaults_make_the_default_plan_options():
    config = make_config(DEFAULTS)
    assert config.options == PlanOptions() and config.rate_hz == 100.0
    assert config.waypoint_times == () and config.initial_pose == ()
    assert make_config({**DEFAULTS, 'waypoint_times': None}) == config    # unset: None


@pytest.mark.parametrize('changes, message', [
    ({'replan': 'sometimes'}, 'replan: must be one of continuous, restart'),
    ({'waypoint_times': [0.0, 0.5, 0.4]}, 'waypoint_times: must start at 0 and increase'),
    ({'position_path': 'arc'}, 'arc needs exactly one of arc.center and arc.via'),
    ({'helix.center': [1.0, 2.0]}, 'helix.center: must be 3 finite numbers'),
    ({'initial_pose': [0.0] * 7}, 'initial_pose: must be x y z qx qy qz qw'),
])
def test_bad_values_are_named(changes, message):
    with pytest.raises(PlanningError, match=message):
        make_config({**DEFAULTS, **changes})
