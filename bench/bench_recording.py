"""
Recording on vs off: the node at 1 kHz with ``record`` false, then true, in one run.

Runs ``bench_node.run`` twice with the same phases and compares the planner's CPU share, missed
ticks and the p99 period error of its publish times, and measures the MCAP bytes written per
second of trajectory. Writes bench/results/recording.json and recording.md. Target (issue 4):
recording costs under 10 % more CPU and no missed ticks.
"""

import argparse
import json
from pathlib import Path
import tempfile

from bench import bench_node

RESULTS = Path(__file__).resolve().parent / 'results'


def _figures(results):
    steady = results['steady']
    return {'planner_cpu_share': steady['planner_cpu_share'],
            'missed_ticks': steady['missed_ticks'],
            'period_error_p99_ms': steady['period_error_published']['p99_ms']}


def main():
    """Run off and on, write the comparison."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=30.0, help='steady phase, s')
    parser.add_argument('--rate', type=float, default=1000.0)
    args = parser.parse_args()
    runs = {}
    with tempfile.TemporaryDirectory() as scratch:
        for mode in ('off', 'on'):
            options = argparse.Namespace(duration=args.duration, replans=10, rate=args.rate,
                                         domain=64, baseline=0.0,
                                         tick_priority=bench_node.TICK_PRIORITY,
                                         record_dir=scratch if mode == 'on' else None)
            runs[mode] = _figures(bench_node.run(options))
        size = sum(p.stat().st_size for p in Path(scratch).rglob('*.mcap'))
    seconds = args.duration + 2.0 + 10 * 0.1
    runs['on']['mcap_bytes_per_s'] = size / seconds
    ratio = runs['on']['planner_cpu_share'] / runs['off']['planner_cpu_share']
    results = {'rate_hz': args.rate, 'duration_s': args.duration, 'runs': runs,
               'cpu_ratio_on_off': ratio,
               'recording_cpu_share': runs['on']['planner_cpu_share']
               - runs['off']['planner_cpu_share']}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / 'recording.json').write_text(json.dumps(results, indent=2) + '\n')
    lines = [f'# Recording on vs off at {args.rate:g} Hz ({args.duration:g} s steady each)', '',
             '| record | planner CPU | missed ticks | period error p99 (ms) |',
             '| --- | --- | --- | --- |']
    for mode in ('off', 'on'):
        r = runs[mode]
        lines.append(f'| {mode} | {100 * r["planner_cpu_share"]:.1f} % | {r["missed_ticks"]} | '
                     f'{r["period_error_p99_ms"]:.3f} |')
    cost = runs['on']['planner_cpu_share'] - runs['off']['planner_cpu_share']
    lines += ['', f'CPU with recording / without: {ratio:.3f} (target < 1.10); recording costs '
              f'{100 * cost:.1f} % of one core. MCAP written: '
              f'{runs["on"]["mcap_bytes_per_s"] / 1024:.1f} KiB per second of trajectory '
              '(pose, twist, accel at the rate; zstd chunks).']
    (RESULTS / 'recording.md').write_text('\n'.join(lines) + '\n')
    print('\n'.join(lines))


if __name__ == '__main__':
    main()
