"""Helpers shared by the reliability tests: case counts, bounded sampling, a small disk."""

import contextlib
import subprocess
import sys
from unittest import mock

import numpy as np
from orientation_planner.core import trajectory as trajectory_module
from orientation_planner.core.trajectory import PoseTrajectory
import pytest

#: PoseTrajectory.sample asked for more samples at once than this: work unbounded by the input.
MAX_SAMPLES_AT_ONCE = 1_000_000


def report_cases(request, record_testsuite_property, module, cases):
    """Print and record how many hypothesis cases each test of ``module`` tried."""
    for name, count in sorted(cases.items()):
        record_testsuite_property(f'hypothesis_cases_{name}', count)
    line = f'{module} cases tried: ' + ', '.join(f'{k} {v}' for k, v in sorted(cases.items()))
    reporter = request.config.pluginmanager.get_plugin('terminalreporter')
    capture = request.config.pluginmanager.get_plugin('capturemanager')
    if reporter is None or capture is None:
        print(line, file=sys.stderr)
        return
    with capture.global_and_fixture_disabled():
        reporter.write_line('')
        reporter.write_line(line)


class _BoundedNumpy:
    """numpy for orientation_planner.core.trajectory, whose linspace refuses huge sample counts."""

    def __getattr__(self, name):
        return getattr(np, name)

    @staticmethod
    def linspace(start, stop, num=50, **kwargs):
        assert num <= MAX_SAMPLES_AT_ONCE, (
            f'{num:.3g} samples at once for a {stop - start:g} s plan: work and memory '
            'unbounded by the input size')
        return np.linspace(start, stop, num, **kwargs)


def bounded_linspace():
    """Patch the trajectory module's numpy so that a huge peak search fails at once."""
    return mock.patch.object(trajectory_module, 'np', _BoundedNumpy())


@contextlib.contextmanager
def bounded_sampling():
    """Fail (instead of exhausting memory) when a plan is sampled at too many times at once."""
    original = PoseTrajectory.sample

    def sample(self, times):
        count = np.size(times)
        assert count <= MAX_SAMPLES_AT_ONCE, (
            f'PoseTrajectory.sample asked for {count:.3g} samples at once ({self.duration:g} s '
            'plan): work and memory unbounded by the input size')
        return original(self, times)
    with mock.patch.object(PoseTrajectory, 'sample', sample), bounded_linspace():
        yield


@contextlib.contextmanager
def tmpfs(path, size):
    """
    Mount a tmpfs of ``size`` (``'256k'``) at ``path`` (created) for the block: a disk to fill.

    Skips the test where mounting is refused (it needs root outside a restricted container).
    """
    path.mkdir()
    mount = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size}', 'tmpfs', str(path)],
                           capture_output=True, text=True)
    if mount.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {mount.stderr.strip()}')
    try:
        yield path
    finally:
        subprocess.run(['umount', '-l', str(path)], capture_output=True)


def resize_tmpfs(path, size):
    """Give the tmpfs at ``path`` the new ``size`` (its files stay)."""
    subprocess.run(['mount', '-o', f'remount,size={size}', str(path)], check=True,
                   capture_output=True)


def fill(directory):
    """Write a file in ``directory`` until its file system is full (ENOSPC)."""
    with open(directory / 'filler', 'wb', buffering=0) as stream:
        while True:
            try:
                stream.write(b'\0' * 4096)
            except OSError:
                return
