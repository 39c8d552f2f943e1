"""
The storm: planner_node at 1 kHz, recording, its default tick_priority, under a flood of inputs.

A client sends ``--rate`` (200) PoseArrays a second for ``--duration`` s (10), each of 2 to 30
random unit quaternions, ``--bad`` (40 %) of them malformed in one of five ways (a NaN position,
a zero quaternion, a quaternion of norm 2, one pose only, a waypoint repeated). The node runs
as its own process (bench/soak.py's ``Node``: record on, ``initial_pose`` held from the start,
segment_duration 0.5, everything else at its default, tick_priority included), from the old
tree and from this one in turn, ``--runs`` times each. Figures: ticks missed in the node's own
log (gaps in its pose stamps) over the run, and their median per tree, inputs logged, accepted
and rejected (every one accounted for), the node's exit.

Writes bench/results/storm.json and storm.md. One command, from the repository root::

    .venv/bin/python -m bench.bench_storm --old /work/wt-old [--runs 3]
"""

import argparse
import json
import os
from pathlib import Path
import platform
import statistics
import tempfile
import time

import numpy as np

from bench.soak import (Driver, Node, NS, read_bag,
                        REPOSITORY, RESULTS, ros_environment, tick_figures)

MALFORMED = ('nan position', 'zero quaternion', 'norm 2', 'one pose', 'repeated waypoint')


def _message(rng, bad):
    """Make a PoseArray of 2 to 30 random unit quaternions; ``bad``: malformed (MALFORMED)."""
    from orientation_planner.ros import messages
    count = int(rng.integers(2, 31))
    positions = rng.uniform(-1.0, 1.0, (count, 3))
    quats = rng.normal(0.0, 1.0, (count, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    kind = MALFORMED[int(rng.integers(len(MALFORMED)))] if bad else None
    k = int(rng.integers(count))
    if kind == 'nan position':
        positions[k, 1] = np.nan
    elif kind == 'zero quaternion':
        quats[k] = 0.0
    elif kind == 'norm 2':
        quats[k] *= 2.0
    elif kind == 'one pose':
        positions, quats = positions[:1], quats[:1]
    elif kind == 'repeated waypoint':
        positions[k - 1 if k else 1], quats[k - 1 if k else 1] = positions[k], quats[k]
    return messages.pose_array_message('', positions, quats), kind


def storm(tree, args, work, index):
    """Run one storm against the node of ``tree`` -> figures."""
    namespace = f'/storm_{index}_{os.getpid()}'
    env = dict(os.environ)
    node = Node(namespace, args.node_rate, work / f'run{index}', env, None, tree=tree)
    driver = Driver(namespace)
    rng = np.random.default_rng(index)
    sent, bad = 0, 0
    try:
        driver.wait_for_node()
        began = time.monotonic()
        due = began
        while (now := time.monotonic()) < began + args.duration:
            if now >= due:
                message, kind = _message(rng, rng.uniform() < args.bad)
                driver.publisher.publish(message)
                sent, bad = sent + 1, bad + (kind is not None)
                due += 1.0 / args.rate
            time.sleep(max(0.0, due - time.monotonic()))
        time.sleep(0.5)
    finally:
        driver.close()
        code, _ = node.stop()
    log = read_bag(node.bag(), namespace, False)
    output = node.output()
    figures = tick_figures(log['stamps'], round(NS / args.node_rate))
    values = log['diagnostics']
    span = (log['stamps'][-1] - log['stamps'][0]) / NS if len(log['stamps']) > 1 else 0.0
    return {'tree': str(tree), 'exit_status': code, 'traceback': 'Traceback' in output,
            'inputs_sent': sent, 'inputs_malformed': bad, 'inputs_logged': len(log['inputs']),
            'inputs_accepted': int(values.get('inputs_accepted', -1)),
            'inputs_rejected': int(values.get('inputs_rejected', -1)),
            'ticks_missed_diagnostics': int(values.get('ticks_missed', -1)),
            'log_span_s': round(span, 3), 'tick_priority_refused': 'SCHED_FIFO refused' in output,
            **figures}


def main():
    """Run the storms, old and new in turn, and write bench/results/storm.json and storm.md."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--old', required=True, help='checkout of the old code (6d9d6cd)')
    parser.add_argument('--runs', type=int, default=3, help='storms per tree')
    parser.add_argument('--duration', type=float, default=10.0, help='s of storm')
    parser.add_argument('--rate', type=float, default=200.0, help='inputs a second')
    parser.add_argument('--bad', type=float, default=0.4, help='share of malformed inputs')
    parser.add_argument('--node-rate', type=float, default=1000.0, help='rate_hz of the node')
    parser.add_argument('--domain', type=int, default=78, help='ROS_DOMAIN_ID if unset')
    parser.add_argument('--out', type=Path, default=RESULTS)
    args = parser.parse_args()
    ros_environment(args.domain)
    trees = {'old': Path(args.old).resolve(), 'new': REPOSITORY}
    results = {'machine': {'cpus': os.cpu_count(), 'python': platform.python_version()},
               'settings': {k: getattr(args, k) for k in ('runs', 'duration', 'rate', 'bad',
                                                          'node_rate')},
               'runs': []}
    with tempfile.TemporaryDirectory(prefix='storm_') as work:
        for index in range(args.runs):
            for name, tree in trees.items():
                figures = storm(tree, args, Path(work), len(results['runs']))
                figures['name'] = name
                results['runs'].append(figures)
                print(name, {k: figures[k] for k in ('missed_ticks_log', 'inputs_sent',
                                                     'inputs_logged', 'inputs_accepted',
                                                     'inputs_rejected')}, flush=True)
    results['machine']['load_average_1min_at_end'] = round(os.getloadavg()[0], 2)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'storm.json').write_text(json.dumps(results, indent=1) + '\n')
    text = markdown(results)
    (args.out / 'storm.md').write_text(text)
    print(text)


def _tree(results, name):
    """Return the tree that the runs called ``name`` ran."""
    return next(run['tree'] for run in results['runs'] if run['name'] == name)


def markdown(results):
    """Render the results as storm.md."""
    s = results['settings']
    lines = ['# The storm: planner_node under a flood of inputs (bench/bench_storm.py)', '',
             f'planner_node at {s["node_rate"]:g} Hz, recording, default tick_priority; a '
             f'client sends {s["rate"]:g} PoseArrays a second for {s["duration"]:g} s (2 to 30 '
             f'random unit quaternions, {100 * s["bad"]:.0f} % malformed). Old '
             f'(`{_tree(results, "old")}`; 6d9d6cd had tick_priority 0 by default) and new '
             f'(`{_tree(results, "new")}`) in turn, on {results["machine"]["cpus"]} cores '
             'shared with the client; 1-minute load average '
             f'{results["machine"]["load_average_1min_at_end"]} at the end.', '',
             '| tree | ticks in its log | log span s | ticks missed (log) | sent | malformed | '
             'logged | accepted | rejected | exit | SCHED_FIFO refused |',
             '| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |']
    for run in results['runs']:
        lines.append(f'| {run["name"]} | {run["ticks_logged"]} | {run["log_span_s"]} | '
                     f'{run["missed_ticks_log"]} | {run["inputs_sent"]} | '
                     f'{run["inputs_malformed"]} | {run["inputs_logged"]} | '
                     f'{run["inputs_accepted"]} | {run["inputs_rejected"]} | '
                     f'{run["exit_status"]}{" traceback" if run["traceback"] else ""} | '
                     f'{"yes" if run["tick_priority_refused"] else "no"} |')
    missed = {name: [run['missed_ticks_log'] for run in results['runs'] if run['name'] == name]
              for name in ('old', 'new')}
    lines += ['', 'Ticks missed, median of the runs: ' + ', '.join(
        f'{name} {statistics.median(counts):g} (of {len(counts)})'
        for name, counts in missed.items() if counts) + '. On this shared host one tree\'s '
        'count varies from run to run by tens of ticks: compare medians of several runs.', '',
        'Logged inputs are those the node took (its subscription keeps the newest '
        'unread one: a flood is coalesced); accepted + rejected is what it planned or '
        'refused of them.']
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':
    main()
