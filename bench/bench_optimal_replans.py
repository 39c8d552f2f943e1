"""
planner_node at 1 kHz replanning 100 waypoints once a second with ``limits.retime: optimal``.

Issue 17 asks that the node plan 100 waypoints with optimal timing fast enough for a replan a
second at 1 kHz without a missed tick. The node runs as its own process (recording, default
tick_priority) with angular and linear velocity and acceleration limits that bind; this process
sends a 100-waypoint PoseArray every ``--period`` s for ``--duration`` s. Figures: the ticks
missed in the node's log (gaps on the grid), the inputs accepted, the plans that were retimed
(``time_scale`` > 1 in the diagnostics) and the node's planning time (``planning_ms``) per input.

Writes bench/results/optimal_replans.json and .md. From the repository root:
``.venv/bin/python -m bench.bench_optimal_replans [--duration 30]``.
"""

import argparse
import json
import os
from pathlib import Path
import platform
import tempfile
import time

import numpy as np

from bench.soak import (Driver, Node, NS, read_bag,
                        RESULTS, ros_environment, tick_figures, _waypoints)

#: The limits of the run: well below what the random waypoints ask for, so the retiming binds.
LIMITS = {'limits.retime': 'optimal', 'limits.max_angular_velocity': 1.0,
          'limits.max_angular_acceleration': 4.0, 'limits.max_linear_velocity': 0.2,
          'limits.max_linear_acceleration': 1.0}


def _plannings(bag, namespace):
    """Return planning_ms and time_scale of each plan the diagnostics report, by receipt."""
    from orientation_planner.bag.reader import read_log
    from orientation_planner.ros.log_messages import decode
    plans = {}
    for message in read_log(bag).on('/diagnostics'):
        for status in decode(message).status:
            values = {kv.key: kv.value for kv in status.values}
            if status.hardware_id.startswith(namespace) and 'planning_ms' in values:
                plans[values['plan_received']] = (float(values['planning_ms']),
                                                  float(values['time_scale']))
    return list(plans.values())


def run(args, work):
    """One run -> figures."""
    namespace = f'/optimal_{os.getpid()}'
    node = Node(namespace, args.rate, work, dict(os.environ), None,
                parameters=[f'{name}:={value}' for name, value in LIMITS.items()])
    driver = Driver(namespace)
    rng = np.random.default_rng(3)
    sent = 0
    try:
        driver.wait_for_node()
        began = time.monotonic()
        while time.monotonic() < began + args.duration:
            driver.publisher.publish(_waypoints(rng, args.waypoints))
            sent += 1
            time.sleep(args.period)
        time.sleep(0.5)
    finally:
        driver.close()
        code, _ = node.stop()
    log = read_bag(node.bag(), namespace, False)
    plannings = _plannings(node.bag(), namespace)
    planning = np.array([ms for ms, _ in plannings])
    values = log['diagnostics']
    return {'exit_status': code, 'inputs_sent': sent,
            'inputs_accepted': int(values.get('inputs_accepted', -1)),
            'inputs_rejected': int(values.get('inputs_rejected', -1)),
            'plans_reported': len(plannings),
            'plans_retimed': sum(scale > 1.0 for _, scale in plannings),
            'planning_ms_p50': round(float(np.percentile(planning, 50)), 3),
            'planning_ms_p99': round(float(np.percentile(planning, 99)), 3),
            'planning_ms_max': round(float(planning.max()), 3),
            'tick_priority_refused': 'SCHED_FIFO refused' in node.output(),
            **tick_figures(log['stamps'], round(NS / args.rate))}


def main():
    """Run, write the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=30.0, help='s of replanning')
    parser.add_argument('--period', type=float, default=1.0, help='s between inputs')
    parser.add_argument('--waypoints', type=int, default=100, help='waypoints an input')
    parser.add_argument('--rate', type=float, default=1000.0, help='rate_hz of the node')
    parser.add_argument('--domain', type=int, default=79, help='ROS_DOMAIN_ID if unset')
    parser.add_argument('--out', type=Path, default=RESULTS)
    args = parser.parse_args()
    ros_environment(args.domain)
    with tempfile.TemporaryDirectory(prefix='optimal_') as work:
        figures = run(args, Path(work))
    results = {'machine': {'cpus': os.cpu_count(), 'python': platform.python_version(),
                           'load_average_1min_at_end': round(os.getloadavg()[0], 2)},
               'settings': {**{k: getattr(args, k) for k in ('duration', 'period', 'waypoints',
                                                             'rate')}, 'limits': LIMITS},
               'figures': figures}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'optimal_replans.json').write_text(json.dumps(results, indent=1) + '\n')
    lines = ['# planner_node replanning with `limits.retime: optimal` '
             '(bench/bench_optimal_replans.py)', '',
             f'{args.waypoints}-waypoint PoseArrays every {args.period:g} s for '
             f'{args.duration:g} s to the node at {args.rate:g} Hz, recording, default '
             f'tick_priority, limits {LIMITS}; {os.cpu_count()} CPUs, Python '
             f'{platform.python_version()}, 1-minute load average '
             f'{results["machine"]["load_average_1min_at_end"]} at the end.', '',
             '| figure | value |', '| --- | ---: |',
             *(f'| {key} | {value} |' for key, value in figures.items()), '']
    (args.out / 'optimal_replans.md').write_text('\n'.join(lines))
    print('\n'.join(lines))


if __name__ == '__main__':
    main()
