"""The ``orientation-planner`` command and the offline demo, run as users run them."""

import csv
from pathlib import Path
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from orientation_planner.cli import CSV_COLUMNS
from orientation_planner.core.waypoints import build_trajectory, load_waypoint_file
import pytest
from ros_fixtures import diagnostics_of, wait_until
from scipy.spatial.transform import Rotation

REPOSITORY = Path(__file__).resolve().parent.parent
HELIX = REPOSITORY / 'config' / 'paper_helix.yaml'
COMMAND = Path(sys.executable).parent / 'orientation-planner'


def _run(*args, cwd):
    return subprocess.run([str(COMMAND), *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=120)


def test_plan_writes_the_documented_csv_columns(tmp_path):
    out = tmp_path / 'helix.csv'
    run = _run('plan', HELIX, '-o', out, '--rate', 50, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    with open(out, newline='') as stream:
        rows = list(csv.reader(stream))
    assert tuple(rows[0]) == CSV_COLUMNS
    table = np.array(rows[1:], dtype=float)
    assert table.shape == (101, 32)
    assert CSV_COLUMNS[:20] == ('t', 'px', 'py', 'pz', 'qw', 'qx', 'qy', 'qz', 'vx', 'vy', 'vz',
                                'wx', 'wy', 'wz', 'ax', 'ay', 'az', 'alpha_x', 'alpha_y',
                                'alpha_z')      # the documented columns first, as they were
    np.testing.assert_allclose(np.diff(table[:, 0]), 0.02, atol=1e-12)
    # The CSV carries exactly what the core samples (no rounding, columns in the named order).
    expected = build_trajectory(load_waypoint_file(HELIX)).sample(table[:, 0])
    columns = dict(zip(CSV_COLUMNS, table.T))
    np.testing.assert_array_equal(np.column_stack([columns['qw'], columns['qx'], columns['qy'],
                                                   columns['qz']]), expected.q)
    np.testing.assert_array_equal(np.column_stack([columns['wx'], columns['wy'],
                                                   columns['wz']]), expected.omega)
    np.testing.assert_array_equal(np.column_stack([columns['alpha_x'], columns['alpha_y'],
                                                   columns['alpha_z']]), expected.alpha)
    # Then each vector in body axes, R(q)^T times it (scipy: the inverse rotation applied).
    inverse = Rotation.from_quat(expected.q[:, [1, 2, 3, 0]]).inv()
    for fixed, names in ((expected.v, ('vx', 'vy', 'vz')), (expected.omega, ('wx', 'wy', 'wz')),
                         (expected.a, ('ax', 'ay', 'az')),
                         (expected.alpha, ('alpha_x', 'alpha_y', 'alpha_z'))):
        body = np.column_stack([columns[f'{name}_body'] for name in names])
        scale = np.abs(fixed).max()
        assert scale > 0.1, names       # the helix moves and turns: a test that can fail
        np.testing.assert_allclose(body, inverse.apply(fixed), rtol=0, atol=1e-12 * scale)
    assert 'max |omega|' in run.stdout and 'min raw norm' in run.stdout
    assert 'normalised to 1' in run.stderr   # the paper's 4-digit quaternions


def test_plan_with_plot_writes_a_png(tmp_path):
    png = tmp_path / 'figures.png'
    run = _run('plan', HELIX, '-o', tmp_path / 'out.csv', '--plot', png, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


@pytest.mark.parametrize('text, message', [
    ('waypoints: [{t: 0, orientation: {wxyz: [1, 0, 0, 0]}}]', 'at least 2 waypoints'),
    ('waypoints: [{t: 0, orientation: {wxyz: [1, 0, 0, 0]}},\n'
     '            {t: 0, orientation: {wxyz: [1, 0, 0, 0]}}]\nposition: {path: hold}',
     'waypoint 1: t must increase'),
    ('colour: red', "unknown key 'colour'"),
    ('waypoints: [', 'not valid YAML'),
])
def test_plan_rejects_bad_files_with_one_line_and_status_2(tmp_path, text, message):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    run = _run('plan', path, '-o', tmp_path / 'out.csv', cwd=tmp_path)
    assert run.returncode == 2
    assert message in run.stderr
    assert 'Traceback' not in run.stderr
    assert not (tmp_path / 'out.csv').exists()


def test_plan_refuses_an_unknown_output_kind(tmp_path):
    run = _run('plan', HELIX, '-o', tmp_path / 'out.txt', cwd=tmp_path)
    assert run.returncode == 2 and 'out.txt' in run.stderr


def test_missing_file_is_an_error_not_a_traceback(tmp_path):
    run = _run('plan', tmp_path / 'absent.yaml', '-o', tmp_path / 'o.csv', cwd=tmp_path)
    assert run.returncode == 2 and 'cannot read' in run.stderr


def test_demo_writes_csv_and_figures_and_prints_a_summary(tmp_path):
    run = subprocess.run([sys.executable, '-m', 'orientation_planner.demo'], cwd=tmp_path,
                         capture_output=True, text=True, timeout=180)
    assert run.returncode == 0, run.stderr
    for line in ('csv ', 'figures ', 'duration ', 'samples ', 'max |omega| ', 'max |alpha| ',
                 'published ', 'the listener received', 'replan ', 'continuity_position',
                 'stopped cleanly'):
        assert line in run.stdout, line
    published = next(line for line in run.stdout.splitlines() if line.startswith('published'))
    logged, received = published.split()[1], published.split()[-1]
    assert int(logged) > 0 and received == logged, published     # every pose the node logged
    verify = next(line for line in run.stdout.splitlines() if line.startswith('verify'))
    assert float(verify.split('max position deviation')[1].split()[0]) < 1e-9
    assert (tmp_path / 'demo_output' / 'logs').is_dir()
    assert (tmp_path / 'demo_output' / 'paper_helix.csv').stat().st_size > 0
    assert (tmp_path / 'demo_output' / 'paper_helix.png').stat().st_size > 0


def test_plan_summary_peaks_are_not_below_the_written_samples(tmp_path):
    """At 10 kHz the samples come closer to the peaks than the plan's own peak search."""
    out = tmp_path / 'dense.csv'
    run = _run('plan', HELIX, '-o', out, '--rate', 10000, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    with open(out, newline='') as stream:
        table = dict(zip(CSV_COLUMNS, np.array(list(csv.reader(stream))[1:], dtype=float).T))
    reached = {name: np.linalg.norm(np.column_stack([table[c] for c in columns]), axis=1).max()
               for name, columns in (('omega', ('wx', 'wy', 'wz')),
                                     ('alpha', ('alpha_x', 'alpha_y', 'alpha_z')),
                                     ('v', ('vx', 'vy', 'vz')), ('a', ('ax', 'ay', 'az')))}
    printed = {line.split()[1].strip('|'): float(line.split()[2])
               for line in run.stdout.splitlines() if line.startswith('max |')}
    assert build_trajectory(load_waypoint_file(HELIX)).peaks.angular_velocity < reached['omega']
    for name, value in reached.items():
        assert printed[name] >= float(f'{value:.6g}'), (name, printed, reached)


@pytest.mark.parametrize('args, message', [
    (('plan', HELIX, '-o', 'x.csv', '--rate', '1e12'),
     "error: --rate 1e+12: 2e+12 samples over the plan's 2 s, more than the 2e+06 allowed "
     '(at most 1e+06 Hz for this plan)'),
    (('plan', HELIX, '-o', 'x.csv', '--rate', '0'),
     "orientation-planner plan: error: argument --rate: '0': must be a number > 0"),
    (('plan', HELIX, '-o', 'x.csv', '--rate', 'nan'),
     "orientation-planner plan: error: argument --rate: 'nan': must be a number > 0"),
    (('plan', HELIX, '-o', 'x.csv', '--plot', 'x.jpgx'),
     'error: x.jpgx: cannot write a figure in this format; use one of '),
    (('plot', HELIX, '-o', 'figures'),
     'error: figures: cannot write a figure in a file without an extension; use one of '),
    (('send', HELIX, '--topic', 'bad topic!'),
     "error: --topic 'bad topic!': not a topic name: topic name must not contain characters "
     "other than alphanumerics, '_', '~', '{', or '}' (character 4)"),
    (('send', HELIX, '--timeout', '-1'),
     "orientation-planner send: error: argument --timeout: '-1': must be a number >= 0"),
    (('replay', HELIX, '--remap', 'pose:=/robot pose'),
     "error: --remap 'pose:=/robot pose': TO '/robot pose': not a topic name: topic name must "
     "not contain characters other than alphanumerics, '_', '~', '{', or '}' (character 7)"),
    (('replay', HELIX, '--topics', 'pose', 'twist!'),
     "error: --topics 'twist!': not a topic name: topic name must not contain characters"),
    (('replay', HELIX, '--rate', 'inf'),
     "orientation-planner replay: error: argument --rate: 'inf': must be a number > 0"),
    (('verify', HELIX, '--tolerance', 'nan'),
     "orientation-planner verify: error: argument --tolerance: 'nan': must be a number >= 0"),
    (('info', HELIX), f"error: {HELIX}: not an MCAP file (it starts with b'# The pa', not the "
     'MCAP magic)'),
    (('plan', HELIX), 'orientation-planner plan: error: the following arguments are required: '
     '-o/--output'),
])
def test_a_bad_argument_is_one_line_and_status_2(tmp_path, args, message):
    run = _run(*args, cwd=tmp_path)
    assert run.returncode == 2, run.stdout + run.stderr
    errors = [line for line in run.stderr.splitlines() if not line.startswith('warning: ')]
    assert len(errors) == 1 and errors[0].startswith(message), run.stderr
    assert not list(tmp_path.iterdir())


def _sent_plan(ros, namespace, args, tmp_path, **parameters):
    """Run ``send`` (args) to a planner in ``namespace`` -> (run, the planner's diagnostics)."""
    planner = ros.planner(namespace, **parameters)
    probe = ros.probe(namespace)
    diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
    run = _run('send', *args, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert wait_until(lambda: (diagnostics_of(diagnostics, planner) or {}).get(
        'inputs_accepted') == '1')
    return run, diagnostics_of(diagnostics, planner)


@pytest.mark.ros
def test_send_keeps_the_files_knot_times_and_says_what_it_does_not_send(ros, tmp_path):
    """By default on waypoint_path (a Path): the 2 s helix stays 2 s, not 4 x segment_duration."""
    run, values = _sent_plan(ros, '/', [HELIX], tmp_path, segment_duration=1.0)
    assert run.stdout == 'sent 5 waypoints on waypoint_path\n'
    assert float(values['plan_duration']) == pytest.approx(2.0, abs=1e-9)
    notes = [line for line in run.stderr.splitlines() if line.startswith('note: ')]
    assert len(notes) == 1 and notes[0].startswith(
        f'note: the node plans with its own parameters; not sent from {HELIX}: '
        'orientation.method=spline; orientation.timing_law=cubic; ')
    for part in ('position.path=helix', 'position.helix.radius=0.5',
                 'limits.max_angular_velocity=0.0'):
        assert f'; {part}' in notes[0]
    assert 'knot times' not in notes[0] and 'positions' not in notes[0]


@pytest.mark.ros
def test_send_loads_a_file_with_orientations_only(ros, tmp_path):
    """No positions (the node plans them by its parameters); a PoseArray: the node times it."""
    source = tmp_path / 'turns.yaml'
    source.write_text('waypoints:\n'
                      '  - {t: 0.0, orientation: {rpy: [0, 0, 0]}}\n'
                      '  - {t: 1.0, orientation: {rpy: [0, 0, 0.5]}}\n'
                      '  - {t: 3.0, orientation: {rpy: [0, 0.3, 1.0]}}\n')
    assert _run('plan', source, '-o', tmp_path / 'x.csv', cwd=tmp_path).returncode == 2
    run, values = _sent_plan(ros, '/turns', [source, '--topic', '/turns/waypoints'], tmp_path,
                             segment_duration=0.4)
    assert values['plan_waypoints'] == '3'
    assert float(values['plan_duration']) == pytest.approx(0.8, abs=1e-9)
    assert run.stderr == (
        f'note: the node plans with its own parameters; not sent from {source}: the knot '
        "times t (a PoseArray is timed by the node's waypoint_times or segment_duration; send "
        'on waypoint_path to keep them); positions (the file has none: 0, 0, 0 is sent)\n')
