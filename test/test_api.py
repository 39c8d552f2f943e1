"""The public planning API at the top level, and the core's layer: numpy and scipy only."""

import ast
import json
from pathlib import Path
import subprocess
import sys

import orientation_planner

PACKAGE = Path(orientation_planner.__file__).parent
CORE = PACKAGE / 'core'
#: What neither the planning API nor the core may load (design.md, Layout).
FORBIDDEN = ('rclpy', 'mcap', 'matplotlib', 'orientation_planner.ros', 'orientation_planner.bag')
API = ('QuaternionSpline', 'PointToPoint', 'PiecewiseSlerp', 'PoseTrajectory', 'Limits',
       'TrajectorySample', 'StartState', 'WaypointRequest', 'PlanOptions', 'load_waypoint_file',
       'parse_waypoints', 'validate_request', 'build_trajectory', 'PlanningError')


def _forbidden(name):
    return any(name == f or name.startswith(f + '.') for f in FORBIDDEN)


def _loaded_in_fresh_interpreter(code):
    """Run ``code`` in a new interpreter; return the module names it left in sys.modules."""
    out = subprocess.run([sys.executable, '-c', f'{code}\nimport json, sys\n'
                          'print(json.dumps(sorted(sys.modules)))'],
                         capture_output=True, text=True, check=True, timeout=120)
    return json.loads(out.stdout.splitlines()[-1])


def test_the_planning_api_imports_from_the_top_level_without_ros_mcap_or_matplotlib():
    loaded = _loaded_in_fresh_interpreter(f'from orientation_planner import {", ".join(API)}')
    assert 'orientation_planner.core.waypoints' in loaded    # the probe sees what loads
    assert [name for name in loaded if _forbidden(name)] == []


def test_the_top_level_exports_exactly_the_api_each_with_a_docstring():
    assert sorted(orientation_planner.__all__) == sorted(API)
    for name in API:
        assert getattr(orientation_planner, name).__doc__, name


def _imported_modules(path):
    """Absolute names of every module ``path`` imports, at the top or inside a function."""
    package = ['orientation_planner', *path.relative_to(PACKAGE).parent.parts]
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            module = '.'.join(base + ([node.module] if node.module else []))
            yield module
            yield from (f'{module}.{alias.name}' for alias in node.names)


def test_the_import_scan_resolves_relative_imports():
    # The scan below is only as good as its reading of `from ..x import y`.
    assert set(_imported_modules(CORE / 'orientation.py')) >= {
        'orientation_planner.errors', 'orientation_planner.core.quaternion', 'numpy'}


def test_no_core_module_imports_ros_bag_rclpy_mcap_or_matplotlib():
    modules = sorted(CORE.glob('*.py'))
    assert len(modules) >= 10
    offending = {path.name: sorted(filter(_forbidden, _imported_modules(path)))
                 for path in modules}
    assert {name: found for name, found in offending.items() if found} == {}
