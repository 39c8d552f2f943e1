"""Docstring style of the project's own sources (ament_pep257)."""

from ament_pep257.main import main
import pytest

SOURCES = ['orientation_planner', 'test', 'bench', 'launch', 'setup.py']


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=SOURCES)
    assert rc == 0, 'Found code style errors / warnings'
