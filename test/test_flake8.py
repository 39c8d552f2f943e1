"""Code style of the project's own sources (ament_flake8, as every ament_python package has)."""

from ament_flake8.main import main_with_errors
import pytest

SOURCES = ['orientation_planner', 'test', 'bench', 'launch', 'setup.py']


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=SOURCES)
    assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
