"""The ROS way: ``colcon build`` of the package, then the installed executables run."""

import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

REPOSITORY = Path(__file__).resolve().parent.parent
VENV_BIN = Path(sys.executable).parent
#: What an ament_python package installs from (setup.py data_files and packages).
SOURCES = ('package.xml', 'setup.py', 'setup.cfg', 'resource', 'config', 'launch',
           'orientation_planner')


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """Build a colcon workspace with a copy of the package, as ROS users build it."""
    colcon = shutil.which('colcon', path=str(VENV_BIN)) or shutil.which('colcon')
    if colcon is None:
        pytest.fail('colcon is not installed: it is in requirements.txt, run make venv')
    root = tmp_path_factory.mktemp('ws')
    package = root / 'src' / 'orientation_planner'
    package.mkdir(parents=True)
    for name in SOURCES:
        source = REPOSITORY / name
        if source.is_dir():
            shutil.copytree(source, package / name,       # built by colcon, not copied
                            ignore=shutil.ignore_patterns('__pycache__', '*.so'))
        elif source.exists():
            shutil.copy2(source, package / name)
    environment = dict(os.environ, PATH=f'{VENV_BIN}{os.pathsep}{os.environ["PATH"]}')
    build = subprocess.run([colcon, 'build', '--event-handlers', 'console_direct-'],
                           cwd=root, env=environment, capture_output=True, text=True,
                           timeout=300)
    assert build.returncode == 0, build.stdout + build.stderr
    return root


def _installed_environment(root):
    """Environment as after sourcing install/setup.bash, for this one package."""
    site = next((root / 'install' / 'orientation_planner' / 'lib').glob('python3*/site-packages'))
    return dict(os.environ, PYTHONPATH=f'{site}{os.pathsep}{os.environ.get("PYTHONPATH", "")}',
                AMENT_PREFIX_PATH=f'{root / "install" / "orientation_planner"}{os.pathsep}'
                                  f'{os.environ.get("AMENT_PREFIX_PATH", "")}')


def test_executables_are_where_ros2_run_looks(workspace):
    executables = workspace / 'install' / 'orientation_planner' / 'lib' / 'orientation_planner'
    names = sorted(p.name for p in executables.iterdir())
    assert 'orientation-planner' in names
    for name in names:
        assert os.access(executables / name, os.X_OK), name


def test_share_holds_manifest_configs_and_index_marker(workspace):
    prefix = workspace / 'install' / 'orientation_planner'
    share = prefix / 'share' / 'orientation_planner'
    assert (share / 'package.xml').is_file()
    assert (share / 'config' / 'paper_helix.yaml').is_file()
    assert (share / 'config' / 'paper_point_to_point.yaml').is_file()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / 'orientation_planner').is_file()


def test_installed_plan_runs_from_the_install_tree(workspace, tmp_path):
    environment = _installed_environment(workspace)
    where = subprocess.run([sys.executable, '-c',
                            'import orientation_planner; print(orientation_planner.__file__)'],
                           env=environment, cwd=tmp_path, capture_output=True, text=True,
                           check=True)
    assert str(workspace / 'install') in where.stdout, where.stdout
    kernels = subprocess.run([sys.executable, '-c', 'from orientation_planner.core import '
                              'kernels; print(kernels.COMPILED.__file__)'],
                             env=environment, cwd=tmp_path, capture_output=True, text=True,
                             check=True)        # colcon built the C extension of setup.py
    assert str(workspace / 'install') in kernels.stdout, kernels.stdout
    share = workspace / 'install' / 'orientation_planner' / 'share' / 'orientation_planner'
    command = workspace / 'install' / 'orientation_planner' / 'lib' / 'orientation_planner' / \
        'orientation-planner'
    out = tmp_path / 'helix.csv'
    run = subprocess.run([str(command), 'plan', str(share / 'config' / 'paper_helix.yaml'),
                          '-o', str(out)], env=environment, cwd=tmp_path, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert 'max |omega|' in run.stdout
    rows = out.read_text().splitlines()
    assert rows[0].startswith('t,px,py,pz,qw,qx,qy,qz')
    assert len(rows) == 1 + 201
