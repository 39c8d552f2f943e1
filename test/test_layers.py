"""The layers' arrows (design.md, "Layout"), checked by importing modules in a fresh process."""

import pkgutil
import subprocess
import sys
import textwrap

import orientation_planner.bag

BAG_MODULES = sorted(f'orientation_planner.bag.{module.name}'
                     for module in pkgutil.iter_modules(orientation_planner.bag.__path__))

# Imports the modules one by one; prints the first that loaded a forbidden package, and what.
CHILD = textwrap.dedent('''
    import importlib, sys

    def loaded(prefixes):
        return sorted(name for name in sys.modules
                      if any(name == p or name.startswith(p + '.') for p in prefixes))

    forbidden = sys.argv[1].split(',')
    for module in sys.argv[2:]:
        importlib.import_module(module)
        if loaded(forbidden):
            print(module, loaded(forbidden))
            break
''')


def _first_offender(modules, forbidden):
    run = subprocess.run([sys.executable, '-c', CHILD, ','.join(forbidden), *modules],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    return run.stdout.strip()


def test_there_are_bag_modules_to_check():
    assert {'orientation_planner.bag.recorder', 'orientation_planner.bag.reader',
            'orientation_planner.bag.rosbag2'} <= set(BAG_MODULES)


def test_bag_loads_neither_rclpy_nor_the_ros_layer():
    """The bag layer is rosbag2 and MCAP without rclpy, and imports core at most."""
    assert _first_offender(BAG_MODULES, ['rclpy', 'orientation_planner.ros']) == ''
