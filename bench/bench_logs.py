"""
``info`` and ``verify`` on a big log: wall time and peak resident memory (issue 14, item 13).

Plans a waypoint file of ``--waypoints`` waypoints 1 s apart (spline position and orientation,
a seeded random walk) at ``--rate`` Hz into one MCAP file with ``orientation-planner plan -o``
(about 200 MB for 1000 waypoints at 1 kHz), then runs ``orientation-planner info`` and
``verify`` on it under ``/usr/bin/time -v``, each ``--repeats`` times. The figures of a run
are kept under ``--label`` (e.g. before, after) in bench/results/logs.json, and logs.md is
written from every label there. ``--node SECONDS`` records a node run instead: planner_node
(its own process, ROS_DOMAIN_ID from the environment, else 23, on loopback) at ``--rate`` Hz,
sent a 100-waypoint plan on ``waypoint_path`` every second (each a continuous replan).
``--log`` measures a log given. To measure other code (a checkout of an older commit), put its
directory first on PYTHONPATH.
"""

import argparse
import json
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import time

import numpy as np
import yaml

RESULTS = Path(__file__).resolve().parent / 'results'
COMMAND = Path(sys.executable).parent / 'orientation-planner'
VERBS = ('info', 'verify')


def waypoint_document(count, seed=14):
    """Return a waypoint file's document: ``count`` waypoints 1 s apart, small random steps."""
    rng = np.random.default_rng(seed)
    positions = np.cumsum(rng.normal(0.0, 0.2, (count, 3)), axis=0)
    angles = np.cumsum(rng.normal(0.0, 0.3, (count, 3)), axis=0)
    return {'frame_id': 'world', 'waypoints': [
        {'t': float(k), 'position': [round(float(x), 6) for x in positions[k]],
         'orientation': {'rpy': [round(float(x), 6) for x in angles[k]]}}
        for k in range(count)]}


def timed(args):
    """Run ``args`` under /usr/bin/time -v -> (exit status, wall s, peak RSS MB, stdout)."""
    run = subprocess.run(['/usr/bin/time', '-v', *map(str, args)], capture_output=True,
                         text=True)
    wall = re.search(r'Elapsed \(wall clock\) time.*: (?:(\d+):)?(\d+):([\d.]+)', run.stderr)
    hours, minutes, seconds = (float(g or 0) for g in wall.groups())
    rss = int(re.search(r'Maximum resident set size \(kbytes\): (\d+)', run.stderr).group(1))
    return run.returncode, 3600 * hours + 60 * minutes + seconds, rss / 1024, run.stdout


def measure(log, repeats):
    """Wall time and peak RSS of info and verify on ``log`` -> dict by verb."""
    figures = {}
    for verb in VERBS:
        runs = [timed([COMMAND, verb, log]) for _ in range(repeats)]
        figures[verb] = {'status': [r[0] for r in runs], 'wall_s': [r[1] for r in runs],
                         'peak_rss_mb': [r[2] for r in runs],
                         'output': runs[-1][3].splitlines()}
    return figures


def node_log(directory, seconds, rate):
    """Record a node run of ``seconds`` at ``rate`` Hz, a replan a second -> its bag."""
    import os
    import signal

    from orientation_planner.core.waypoints import parse_waypoints
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.setdefault('ROS_DOMAIN_ID', '23')
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                      ROS_DOMAIN_ID=env['ROS_DOMAIN_ID'])
    node = subprocess.Popen([sys.executable, '-m', 'orientation_planner.ros.node', '--ros-args',
                             '-p', f'rate_hz:={rate}', '-p', f'record_dir:={directory}'],
                            env=env, stderr=subprocess.DEVNULL)
    from orientation_planner.ros.send import WaypointSender
    try:
        with WaypointSender() as sender:
            for k in range(int(seconds)):
                began = time.monotonic()
                sender.send(parse_waypoints(waypoint_document(100, seed=k)), timeout=30.0)
                time.sleep(max(0.0, 1.0 - (time.monotonic() - began)))
    finally:
        node.send_signal(signal.SIGINT)
        node.wait(30)
    bag, = Path(directory).iterdir()
    return bag


def _load_average():
    return [round(x, 2) for x in map(float, Path('/proc/loadavg').read_text().split()[:3])]


def _commit():
    run = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], capture_output=True,
                         text=True, cwd=RESULTS.parent)
    dirty = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'],
                           capture_output=True, text=True, cwd=RESULTS.parent).stdout.strip()
    return run.stdout.strip() + (' (uncommitted changes)' if dirty else '')


def markdown(results):
    """Return the tables of logs.md from every label in ``results``."""
    lines = ['# `info` and `verify` on a big log', '',
             'bench/bench_logs.py: an offline plan (`plan -o OUT.mcap`) of waypoints 1 s apart at '
             'the rate given, or a recorded node run (`--node`), then `info` and `verify` under '
             '`/usr/bin/time -v`: wall time and peak resident set size (the whole process: '
             'Python, numpy, the libraries), per repeat. A shared 2-core machine: wall times '
             'vary with its load.', '']
    for label, run in results.items():
        lines += [f'## {label}', '',
                  f'Commit {run["commit"]}, {run["date"]}; log {run["log_mb"]:.1f} MB, '
                  f'{run.get("log", f"offline plan of {run["waypoints"]} waypoints")} at '
                  f'{run["rate_hz"]:g} Hz; load average '
                  f'{run["load_before"]} before, {run["load_after"]} after.', '',
                  '| verb | exit | wall s | peak RSS MB |', '| --- | --- | --- | --- |']
        for verb in VERBS:
            row = run[verb]
            lines.append(f'| {verb} | {", ".join(map(str, row["status"]))} | '
                         f'{", ".join(f"{x:.2f}" for x in row["wall_s"])} | '
                         f'{", ".join(f"{x:.0f}" for x in row["peak_rss_mb"])} |')
        lines.append('')
    return '\n'.join(lines)


def main(argv=None):
    """Plan the big log, time info and verify on it, write bench/results/logs.*."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--label', required=True, help='name of this run in the results')
    parser.add_argument('--waypoints', type=int, default=1000)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--repeats', type=int, default=2)
    parser.add_argument('--log', type=Path, help='use this log instead of planning one')
    parser.add_argument('--node', type=float, metavar='SECONDS',
                        help='record a node run of this long instead of planning a file')
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as scratch:
        log = args.log
        if log is None and args.node:
            log = node_log(Path(scratch) / 'bags', args.node, args.rate)
        elif log is None:
            source = Path(scratch) / 'big.yaml'
            source.write_text(yaml.safe_dump(waypoint_document(args.waypoints)))
            log = Path(scratch) / 'big.mcap'
            plan = subprocess.run([str(COMMAND), 'plan', str(source), '-o', str(log),
                                   '--rate', str(args.rate)], capture_output=True, text=True)
            if plan.returncode:
                sys.exit(f'plan failed: {plan.stderr}')
        load_before = _load_average()
        figures = measure(log, args.repeats)
        size = sum(f.stat().st_size for f in ([log] if log.is_file() else log.glob('*.mcap')))
        run = {'commit': _commit(), 'date': time.strftime('%Y-%m-%d %H:%M:%S %z'),
               'log': (f'{args.log.name} (given)' if args.log else
                       f'node run of {args.node:g} s, a 100-waypoint replan a second'
                       if args.node else f'offline plan of {args.waypoints} waypoints'),
               'log_mb': size / 1e6, 'waypoints': args.waypoints,
               'rate_hz': args.rate, 'load_before': load_before,
               'load_after': _load_average(), **figures}
    path = RESULTS / 'logs.json'
    results = json.loads(path.read_text()) if path.exists() else {}
    results[args.label] = run
    path.write_text(json.dumps(results, indent=1) + '\n')
    (RESULTS / 'logs.md').write_text(markdown(results) + '\n')
    print(markdown({args.label: run}))


if __name__ == '__main__':
    main()
