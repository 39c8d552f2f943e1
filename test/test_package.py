"""package.xml names, by rosdep key, every third-party module the package imports at run time."""

import ast
from pathlib import Path
import re
import sys
import xml.etree.ElementTree as ElementTree

ROOT = Path(__file__).resolve().parent.parent
#: The run-time sources: the package and the launch files that ``ros2 launch`` runs.
SOURCES = sorted((ROOT / 'orientation_planner').rglob('*.py')) + sorted(
    (ROOT / 'launch').glob('*.py'))
#: Python modules whose rosdep key is not the module's own name (ROS packages are their own key).
ROSDEP_KEYS = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
               'matplotlib': 'python3-matplotlib', 'zstandard': 'python3-zstandard'}
#: Modules without a rosdep key: package.xml says so in a comment that names them.
WITHOUT_KEY = ('mcap', 'lz4')


def _imported_top_level_modules():
    """Top-level names of the absolute imports in SOURCES, at the top or inside functions."""
    names = set()
    for path in SOURCES:
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.Import):
                names.update(alias.name.split('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names.add(node.module.split('.')[0])
    return names - set(sys.stdlib_module_names) - {'orientation_planner'}


def test_exec_depends_cover_every_third_party_module_imported_at_run_time():
    text = (ROOT / 'package.xml').read_text(encoding='utf-8')
    keys = {e.text for e in ElementTree.fromstring(text).iter('exec_depend')}
    comments = ' '.join(re.findall(r'<!--(.*?)-->', text, re.S))
    imported = _imported_top_level_modules()
    assert {'numpy', 'rclpy', 'mcap', 'launch_ros'} <= imported    # the scan sees them
    missing = sorted(name for name in imported
                     if ROSDEP_KEYS.get(name, name) not in keys
                     and not (name in WITHOUT_KEY and re.search(rf'\b{name}\b', comments)))
    assert missing == [], ('imported at run time but not in package.xml (add the rosdep key, '
                           'or say in a comment that it has none)')
