"""Find the ROS message packages when the command runs from a venv that was not sourced."""

import os
from pathlib import Path
import sys


def ensure_ament_prefix() -> None:
    """
    Set AMENT_PREFIX_PATH to this Python's prefix when it is unset and holds ROS packages.

    ROS 2 from PyPI wheels installs its packages (with their ``.msg`` files and type hashes)
    under the venv's ``share/``; a sourced ROS installation sets AMENT_PREFIX_PATH itself and is
    left alone.
    """
    if os.environ.get('AMENT_PREFIX_PATH'):
        return
    marker = Path(sys.prefix, 'share', 'ament_index', 'resource_index', 'packages', 'rclpy')
    if marker.is_file():
        os.environ['AMENT_PREFIX_PATH'] = sys.prefix
