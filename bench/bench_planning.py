"""
Benchmark of the node's planning of one input, old tree against new, interleaved in one run.

What is timed is the node's own function, ``ros/replanner.Replanner.plan``: the CDR bytes of a
PoseArray read, checked and planned by ``core/replan.plan_input`` (``build_trajectory``), and the
plan's first block of ticks sampled with the knot check (``ros/plan.Plan.first_block``); no DDS.
Each plan continues a served plan that is moving (``replan: continuous``, the node's default), at
1 kHz, and is taken cold: after ``--idle`` s (0.1) of sleep, as a replan in a robot graph comes.

Every tree runs in a worker process of its own (``PYTHONPATH`` = the tree), with glibc's large
blocks kept as planner_node keeps them (``reuse_large_blocks``), and after each planning what the
node does after a hand-over (``Replanner.prepare``, where the tree has it); the driver asks the
workers in turn, one batch of each case at a time, so old and new share the machine's load.
Cases: the default plan, the other orientation methods and position paths, ``limits.retime:
optimal`` (and ``uniform``), at 100 waypoints; the default plan at 10 to 10^4 waypoints.

Writes bench/results/planning.json and planning.md. One command, from the repository root::

    .venv/bin/python -m bench.bench_planning --old /work/wt-old [--samples 200]

(``--old`` a checkout of the old code, e.g. ``git worktree add /work/wt-old 6d9d6cd``).
"""

import argparse
import json
import os
from pathlib import Path
import platform
import subprocess
import sys
import time

REPOSITORY = Path(__file__).resolve().parent.parent
RESULTS = REPOSITORY / 'bench' / 'results'
PERIOD_NS = 1_000_000           # 1 kHz
LIMITS = {'limits.max_angular_velocity': 1.0, 'limits.max_angular_acceleration': 2.0,
          'limits.max_linear_velocity': 0.5, 'limits.max_linear_acceleration': 1.0}
#: name -> (waypoints, parameters other than the defaults)
CASES = {
    'default': (100, {}),
    'retime optimal': (100, {**LIMITS, 'limits.retime': 'optimal'}),
    'retime uniform': (100, LIMITS),
    'point_to_point + line': (100, {'orientation_method': 'point_to_point',
                                    'position_path': 'line'}),
    'slerp + spline': (100, {'orientation_method': 'slerp'}),
    'spline + helix': (100, {'position_path': 'helix'}),
    'default 10': (10, {}),
    'default 1000': (1000, {}),
    'default 10000': (10000, {'max_waypoints': 10000, 'max_knot_time': 1e5}),
}
SCALING = ('default 10', 'default', 'default 1000', 'default 10000')
TARGETS_MS = {'default': 0.5, 'retime optimal': 5.0}


def _worker(tree):
    """Serve timing requests on stdin (JSON lines) with the orientation_planner of ``tree``."""
    sys.path.insert(0, tree)
    from types import SimpleNamespace

    import numpy as np
    from rclpy.serialization import serialize_message

    from orientation_planner.core import quaternion as quat
    from orientation_planner.core.config import DEFAULTS, make_config
    from orientation_planner.ros import messages
    from orientation_planner.ros.node import reuse_large_blocks
    from orientation_planner.ros.plan import FIRST_BLOCK, Grid
    from orientation_planner.ros.replanner import Replanner
    from orientation_planner.ros.ticker import Basis

    reuse_large_blocks()            # glibc's large blocks kept, as planner_node's main does

    # Trees from speed scaling on plan on a factor schedule (1: the plan's own clock).
    try:
        from orientation_planner.core.scaling import SpeedSchedule
        schedule = (SpeedSchedule.start(1.0, 0),)
    except ImportError:
        schedule = ()

    import orientation_planner
    where = Path(orientation_planner.__file__).resolve().parent.parent
    assert where == Path(tree).resolve(), f'{where} is not {tree}'
    rng = np.random.default_rng(7)

    def message(n):
        positions = np.cumsum(rng.normal(0.0, 0.3, (n, 3)), axis=0)
        quats = quat.from_rotvec(np.cumsum(rng.normal(0.0, 0.3, (n, 3)), axis=0))
        return serialize_message(messages.pose_array_message('', positions, quats))

    print(json.dumps({'ready': str(where), 'first_block': FIRST_BLOCK}), flush=True)
    for line in sys.stdin:
        request = json.loads(line)
        waypoints, overrides = CASES[request['case']]
        parameters = SimpleNamespace(
            config=make_config({**DEFAULTS, 'rate_hz': 1000.0, **overrides}), changes=0)
        # What the node's input topic gives the replanner (older trees: no kind).
        topic = SimpleNamespace(read=messages.read_pose_array,
                                kind=getattr(messages, 'InputKind', None) and
                                messages.InputKind.POSE_ARRAY)
        replanner = Replanner(None, {'waypoints': topic}, parameters, time.monotonic_ns)
        prepare = getattr(replanner, 'prepare', lambda: None)
        grid = Grid(0, PERIOD_NS)
        served, _ = replanner.plan('waypoints', message(waypoints), 0,
                                   Basis(None, grid, 0, 0, *schedule))
        inputs = [message(waypoints) for _ in range(4)]
        times = []
        for k in range(request['count']):
            now = 500 * PERIOD_NS + k * PERIOD_NS       # served is moving there
            basis = Basis(served, grid, now + PERIOD_NS, 1, *schedule)
            served.refill(grid, grid.first_at(now + PERIOD_NS), *schedule)  # as the ticks do
            time.sleep(request['idle'])
            began = time.perf_counter_ns()
            replanner.plan('waypoints', inputs[k % len(inputs)], now, basis)
            times.append(time.perf_counter_ns() - began)
            prepare()                   # what the node does after a hand-over (newer trees)
        print(json.dumps({'ns': times}), flush=True)


def _percentile_ms(values, q):
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q / 100.0 * len(ordered)))] / 1e6


def run(args):
    """Time every case in both trees, interleaved in batches -> results dict."""
    trees = {'old': str(Path(args.old).resolve()), 'new': str(REPOSITORY)}
    workers, first_blocks = {}, {}
    for name, tree in trees.items():
        env = dict(os.environ, PYTHONPATH=tree, PYTHONDONTWRITEBYTECODE='1')
        workers[name] = subprocess.Popen(
            [sys.executable, __file__, '--worker', tree], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, text=True, env=env, cwd='/')
        first_blocks[name] = json.loads(workers[name].stdout.readline())['first_block']
    samples = {name: {case: [] for case in args.cases} for name in trees}
    batch = max(1, args.samples // args.rounds)
    try:
        for _ in range(args.rounds):
            for case in args.cases:
                for name, worker in workers.items():
                    count = batch if CASES[case][0] < 10000 else max(1, batch // 10)
                    worker.stdin.write(json.dumps({'case': case, 'count': count,
                                                   'idle': args.idle}) + '\n')
                    worker.stdin.flush()
                    samples[name][case] += json.loads(worker.stdout.readline())['ns']
    finally:
        for worker in workers.values():
            worker.stdin.close()
            worker.wait(timeout=30)
    load = os.getloadavg()
    return {'machine': {'python': platform.python_version(), 'cpus': os.cpu_count(),
                        'load_average_1min_at_end': round(load[0], 2),
                        'idle_before_each_s': args.idle},
            'trees': trees, 'first_block': first_blocks,
            'cases': {case: {name: {'samples': len(samples[name][case]),
                                    'p50_ms': _percentile_ms(samples[name][case], 50),
                                    'p99_ms': _percentile_ms(samples[name][case], 99)}
                             for name in trees} for case in args.cases}}


def markdown(results):
    """Render the results as the text of planning.md."""
    machine = results['machine']
    counts = results.get('first_block', {})
    blocks = (f': {counts["old"]} ticks old, {counts["new"]} new' if 'old' in counts else '')
    lines = ['# Planning one input in the node, old and new (bench/bench_planning.py)', '',
             f'`Replanner.plan` of a PoseArray (read, check, build, first block of ticks at '
             f'1 kHz with the knot check{blocks}), continuing a moving served plan, each after '
             f'{machine["idle_before_each_s"]:g} s idle (cold). Old: `{results["trees"]["old"]}`,'
             f' new: `{results["trees"]["new"]}`, interleaved in one run on '
             f'{machine["cpus"]} cores, Python {machine["python"]}; 1-minute load average '
             f'{machine["load_average_1min_at_end"]} at the end.', '',
             '| case | waypoints | old p50 ms | old p99 ms | new p50 ms | new p99 ms | '
             'p50 old/new | target p99 |',
             '| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |']
    for case, figures in results['cases'].items():
        old, new = figures['old'], figures['new']
        target = TARGETS_MS.get(case)
        lines.append(f'| {case} | {CASES[case][0]} | {old["p50_ms"]:.3f} | {old["p99_ms"]:.3f} |'
                     f' {new["p50_ms"]:.3f} | {new["p99_ms"]:.3f} | '
                     f'{old["p50_ms"] / new["p50_ms"]:.1f}x | '
                     f'{"" if target is None else f"< {target:g}"} |')
    scaling = [case for case in SCALING if case in results['cases']]
    if len(scaling) > 1:
        per = {c: 1000 * results['cases'][c]['new']['p50_ms'] / CASES[c][0] for c in scaling}
        lines += ['', 'Against the waypoint count (default plan, new, p50 in microseconds per '
                  'waypoint): ' + ', '.join(f'{CASES[c][0]}: {per[c]:.2f}' for c in scaling)
                  + '.']
    return '\n'.join(lines) + '\n'


def main():
    """Run the benchmark and write bench/results/planning.json and planning.md."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--old', help='checkout of the old code (e.g. a worktree of 6d9d6cd)')
    parser.add_argument('--samples', type=int, default=200, help='cold plannings per case')
    parser.add_argument('--rounds', type=int, default=10, help='interleaved batches per case')
    parser.add_argument('--idle', type=float, default=0.1, help='sleep before each planning, s')
    parser.add_argument('--cases', nargs='+', default=list(CASES), choices=list(CASES))
    parser.add_argument('--output', default=str(RESULTS / 'planning'),
                        help='results path without extension')
    parser.add_argument('--worker', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        _worker(args.worker)
        return
    if not args.old:
        parser.error('--old: give a checkout of the old code')
    results = run(args)
    Path(args.output + '.json').write_text(json.dumps(results, indent=1) + '\n')
    text = markdown(results)
    Path(args.output + '.md').write_text(text)
    print(text)


if __name__ == '__main__':
    main()
