"""
A flood of oversized inputs: PoseArrays of 10^5 poses (over max_waypoints) at a recording node.

planner_node runs as its own process at ``--rate`` Hz (1000) with ``record: true``, serving its
``initial_pose``, for ``--duration`` s (5) untouched (the quiet window); then this process
publishes one PoseArray of ``--poses`` poses (10^5, 5.6 MB of CDR), serialised once, on
``waypoints`` as fast as it can, at most ``--publish-rate`` times a second, for as long (the
flood window). A second later it stops the node with SIGINT and streams the bag: its bytes on
disk, what each topic holds, the ticks missed in each window (gaps in the logged pose stamps;
the node's own ``ticks_missed`` from its last diagnostics too) and the CPU time of the node's
threads and of this process in each window.

``--source DIR`` runs the node from another checkout (e.g. ``git archive`` of an older commit
unpacked in DIR): the before/after pair of issue 14. Each run is stored under ``--label`` in
bench/results/oversized.json, and oversized.md is written from all the runs stored there.
From the repository root::

    .venv/bin/python -m bench.bench_oversized --label after [--source DIR] [--domain 22]
"""

import argparse
import json
import os
from pathlib import Path
import signal
import statistics
import subprocess
import sys
import tempfile
import time

from bench.soak import tick_figures
import numpy as np

REPOSITORY = Path(__file__).resolve().parent.parent
RESULTS = REPOSITORY / 'bench' / 'results'
NS = 1_000_000_000
NAMESPACE = '/flood'
HOLD = '[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]'


def _arguments(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--label', required=True, help='name of this run in the results')
    parser.add_argument('--source', type=Path, default=REPOSITORY,
                        help='checkout whose orientation_planner the node runs')
    parser.add_argument('--rate', type=float, default=1000.0, help='node rate_hz')
    parser.add_argument('--poses', type=int, default=100_000, help='poses per PoseArray')
    parser.add_argument('--duration', type=float, default=5.0, help='s of flood')
    parser.add_argument('--publish-rate', type=float, default=1000.0,
                        help='most PoseArrays published per second')
    parser.add_argument('--tick-priority', type=int, default=0,
                        help="the node's tick_priority (SCHED_FIFO; 0: normal scheduling)")
    parser.add_argument('--domain', type=int, default=66, help='ROS_DOMAIN_ID')
    return parser.parse_args(argv)


def _source_name(source):
    """Name a checkout by its commit (``git describe``), else by its directory."""
    described = subprocess.run(['git', '-C', str(source), 'describe', '--always', '--dirty'],
                               capture_output=True, text=True)
    return described.stdout.strip() if described.returncode == 0 else Path(source).name


def _node_command(args, record_dir):
    return [sys.executable, '-m', 'orientation_planner.ros.node', '--ros-args',
            '-r', f'__ns:={NAMESPACE}', '-p', f'rate_hz:={args.rate}', '-p', 'record:=true',
            '-p', f'record_dir:={record_dir}', '-p', f'initial_pose:={HOLD}',
            '-p', f'tick_priority:={args.tick_priority}']


def _cpu_seconds(stat_path):
    with open(stat_path) as stat:
        fields = stat.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _thread_cpu(pid):
    """CPU seconds of each thread of process ``pid``, summed by thread name."""
    seconds = {}
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            name = (task / 'comm').read_text().strip()
            seconds[name] = seconds.get(name, 0.0) + _cpu_seconds(task / 'stat')
        except OSError:                 # the thread ended meanwhile
            pass
    return seconds


def _oversized_cdr(poses):
    from orientation_planner.ros import messages
    from rclpy.serialization import serialize_message
    rng = np.random.default_rng(14)
    positions = rng.uniform(-1.0, 1.0, (poses, 3))
    orientations = rng.normal(size=(poses, 4))
    orientations /= np.linalg.norm(orientations, axis=1, keepdims=True)
    return serialize_message(messages.pose_array_message('', positions, orientations))


def _flood(args, node):
    """
    Run the quiet window and the flood window -> (PoseArrays sent, their bytes, windows).

    Each window: its start and end (ns, system clock), the node's CPU seconds by thread in it
    and this process's own CPU seconds.
    """
    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    data = _oversized_cdr(args.poses)
    context = rclpy.Context()
    rclpy.init(context=context)
    driver = rclpy.create_node('flood_driver', namespace=NAMESPACE, context=context,
                               start_parameter_services=False)
    try:
        publisher = driver.create_publisher(
            PoseArray, 'waypoints', QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        deadline = time.monotonic() + 60.0
        while (publisher.get_subscription_count() == 0
               or driver.count_publishers(f'{NAMESPACE}/pose') == 0):
            if time.monotonic() > deadline or node.poll() is not None:
                raise RuntimeError('the node did not come up')
            time.sleep(0.05)
        time.sleep(1.0)
        windows, sent, period = {}, 0, 1.0 / args.publish_rate
        for name in ('quiet', 'flood'):
            threads, own, begin = _thread_cpu(node.pid), time.process_time(), time.time_ns()
            start = time.monotonic()
            while time.monotonic() < start + args.duration:
                if name == 'quiet':
                    time.sleep(0.1)
                    continue
                publisher.publish(data)         # blocks while DDS takes the 5.6 MB
                sent += 1
                time.sleep(max(0.0, start + sent * period - time.monotonic()))
            windows[name] = {'begin': begin, 'end': time.time_ns(),
                             'own_cpu': time.process_time() - own,
                             'threads': {key: value - threads.get(key, 0.0)
                                         for key, value in _thread_cpu(node.pid).items()}}
        return sent, len(data), windows
    finally:
        driver.destroy_node()
        rclpy.try_shutdown(context=context)


def _read_bag(bag):
    """Stream a bag -> bytes on disk, per-topic counts and bytes, pose stamps, last diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray
    from orientation_planner.bag.reader import FileStream, LogMessage, mcap_files
    from rclpy.serialization import deserialize_message
    files = mcap_files(bag)
    topics, stamps, last, problems = {}, [], None, []
    for file in files:
        stream = FileStream(file)
        for item in stream:
            if isinstance(item, LogMessage):
                count, size = topics.get(item.topic, (0, 0))
                topics[item.topic] = (count + 1, size + len(item.data))
                if item.topic == f'{NAMESPACE}/pose':
                    stamps.append(item.publish_time)
                elif item.topic == '/diagnostics':
                    last = item.data
        if stream.problem is not None:
            problems.append(f'{file.name}: {stream.problem}')
    values = {}
    if last is not None:
        status = deserialize_message(last, DiagnosticArray).status[0]
        values = {kv.key: kv.value for kv in status.values}
    on_disk = sum(path.stat().st_size for path in Path(bag).iterdir() if path.is_file())
    return {'bytes_on_disk': on_disk, 'problems': problems,
            'topics': {name: {'messages': c, 'bytes': b} for name, (c, b) in topics.items()},
            'stamps': np.array(sorted(stamps), dtype=np.int64), 'diagnostics': values}


def run(args):
    """Run the node, flood it, stop it, read its bag -> the figures as a dict."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(args.domain), AMENT_PREFIX_PATH=sys.prefix,
               PYTHONPATH=str(args.source.resolve()))
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(args.domain))
    with tempfile.TemporaryDirectory() as scratch:
        record_dir = Path(scratch) / 'bags'
        with open(Path(scratch) / 'node.out', 'w') as out:
            node = subprocess.Popen(_node_command(args, record_dir), stdout=out,
                                    stderr=subprocess.STDOUT, env=env, cwd=args.source)
            try:
                sent, size, windows = _flood(args, node)
                time.sleep(1.0)
                node.send_signal(signal.SIGINT)
                status = node.wait(120)
            finally:
                if node.poll() is None:
                    node.kill()
                    node.wait(10)
        output = (Path(scratch) / 'node.out').read_text()
        bag = next(path for path in record_dir.iterdir() if path.is_dir())
        figures = _read_bag(bag)
    stamps = figures.pop('stamps')
    period = round(NS / args.rate)
    result = {
        'source': _source_name(args.source), 'rate_hz': args.rate,
        'tick_priority': args.tick_priority, 'poses': args.poses, 'message_bytes': size,
        'duration_s': args.duration, 'sent': sent, 'exit_status': status,
        'log_lines_rejected': sum('rejected input' in line for line in output.splitlines()),
        'bag_bytes': figures['bytes_on_disk'], 'bag_problems': figures['problems'],
        'topics': figures['topics'], 'ticks': tick_figures(stamps, period),
        'diagnostics': {key: figures['diagnostics'].get(key) for key in (
            'ticks_published', 'ticks_missed', 'inputs_accepted', 'inputs_rejected',
            'last_rejected')}}
    for name, window in windows.items():
        seconds = (window['end'] - window['begin']) / NS
        inside = stamps[(stamps >= window['begin']) & (stamps <= window['end'])]
        result[name] = {
            **tick_figures(inside, period), 'seconds': seconds,
            'grid_ticks': int((window['end'] - window['begin']) // period),
            'node_cpu_share': sum(window['threads'].values()) / seconds,
            'node_thread_cpu_share': {key: round(value / seconds, 4) for key, value
                                      in window['threads'].items() if value > 0.01},
            'publisher_cpu_share': window['own_cpu'] / seconds}
    result['sent_per_s'] = sent / result['flood']['seconds']
    return result


def _missed(window):
    share = 100 * window['missed_ticks_log'] / window['grid_ticks']
    return f'{window["missed_ticks_log"]} of {window["grid_ticks"]} ({share:.1f} %)'


def _group(label):
    """Return the run's label without its number: ``after-2`` -> ``after``."""
    head, _, tail = label.rpartition('-')
    return head if tail.isdigit() else label


def _summary(runs):
    groups = {}
    for label, run in runs.items():
        groups.setdefault(_group(label), []).append(run)
    lines = ['| runs | source | tick_priority | count | bag MB (median) '
             '| ticks missed in the flood, % of the grid (median; each run) |',
             '| --- | --- | --- | --- | --- | --- |']
    for name, group in groups.items():
        shares = [100 * run['flood']['missed_ticks_log'] / run['flood']['grid_ticks']
                  for run in group]
        megabytes = statistics.median(run['bag_bytes'] / 1e6 for run in group)
        lines.append(f'| {name} | {group[0]["source"]} | {group[0]["tick_priority"]} '
                     f'| {len(group)} | {megabytes:.1f} | {statistics.median(shares):.1f} '
                     f'({", ".join(f"{share:.1f}" for share in shares)}) |')
    return lines


def _markdown(runs):
    lines = ['# A flood of oversized PoseArrays at a recording node (issue 14)', '',
             'planner_node at `rate_hz` with `record: true` serving its initial pose. This '
             'process leaves it serving for `duration` s (quiet), then publishes one PoseArray '
             'of `poses` poses (5.6 MB, over `max_waypoints` = 1000) as fast as DDS takes it, '
             'at most 1000 a second, for `duration` s (flood). Missed ticks are the gaps in the '
             'logged pose stamps in each window; CPU shares are of one core '
             '(`bench/bench_oversized.py`).', '', *_summary(runs), '',
             '| run | source | tick_priority | sent (per s) | inputs in the bag '
             '| rejected_inputs records | bag MB | ticks missed, quiet | ticks missed, flood '
             '| node CPU, quiet / flood | publisher CPU, flood |',
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for label, run in runs.items():
        topics = run['topics']
        inputs = topics.get(f'{NAMESPACE}/waypoints', {'messages': 0, 'bytes': 0})
        records = topics.get(f'{NAMESPACE}/rejected_inputs', {'messages': 0})['messages']
        quiet, flood = run['quiet'], run['flood']
        lines.append(
            f'| {label} | {run["source"]} | {run["tick_priority"]} | {run["sent"]} '
            f'({run["sent_per_s"]:.0f}) | {inputs["messages"]} ({inputs["bytes"] / 1e6:.1f} MB) '
            f'| {records} | {run["bag_bytes"] / 1e6:.1f} | {_missed(quiet)} | {_missed(flood)} '
            f'| {100 * quiet["node_cpu_share"]:.0f} % / {100 * flood["node_cpu_share"]:.0f} % '
            f'| {100 * flood["publisher_cpu_share"]:.0f} % |')
    return '\n'.join(lines) + '\n'


def main(argv=None):
    """Run once, store the run under its label, rewrite oversized.md; print the figures."""
    args = _arguments(argv)
    result = run(args)
    path = RESULTS / 'oversized.json'
    runs = json.loads(path.read_text()) if path.is_file() else {}
    runs[args.label] = result
    path.write_text(json.dumps(runs, indent=2) + '\n')
    (RESULTS / 'oversized.md').write_text(_markdown(runs))
    print(json.dumps(result, indent=2))


if __name__ == '__main__':
    main()
