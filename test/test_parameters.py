"""The node's parameters as ROS declares them, and the shipped params file."""

from pathlib import Path

from orientation_planner.core.config import DEFAULTS
from orientation_planner.ros.parameters import PARAMETERS
import yaml

PARAMS_FILE = Path(__file__).resolve().parent.parent / 'config' / 'planner.yaml'


def test_every_parameter_has_a_description_and_descriptor():
    assert list(PARAMETERS) == list(DEFAULTS)
    assert all(description for description, _ in PARAMETERS.values())


def test_params_file_sets_every_parameter():
    document = yaml.safe_load(PARAMS_FILE.read_text())['/**']['ros__parameters']

    def flatten(tree, prefix=''):
        for key, value in tree.items():
            if isinstance(value, dict):
                yield from flatten(value, f'{prefix}{key}.')
            else:
                yield prefix + key
    assert sorted(flatten(document)) == sorted(DEFAULTS)
