"""``verify``'s module: it plans again through the core, without the ROS node."""

import subprocess
import sys


def _loaded_after(module, names):
    """Import ``module`` in a fresh interpreter; return which of ``names`` it loaded."""
    code = (f'import sys, {module}\n'
            f'print(*[name for name in {names!r} if name in sys.modules])')
    run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60, check=True)
    return run.stdout.split()


def test_importing_verification_loads_neither_the_node_nor_rclpy():
    assert _loaded_after('orientation_planner.verification',
                         ['orientation_planner.ros.node', 'rclpy']) == []
