"""
Recording on vs off: the node at 1 kHz with ``record`` false, then true, alternating, in one run.

Runs ``bench_node.run`` ``--pairs`` times each way (off, on, off, on, ...; the machine's drift
falls on both alike) with the same phases and compares the planner's CPU share (medians of the
runs), missed ticks and the p99 period error of its publish times, and measures the MCAP bytes
written per second of trajectory. Writes bench/results/recording.json and recording.md. Target
(issue 4): recording costs under 10 % more CPU and no missed ticks.
"""

import argparse
import json
from pathlib import Path
import statistics
import tempfile

from bench import bench_node

RESULTS = Path(__file__).resolve().parent / 'results'
MODES = ('off', 'on')


def _figures(results):
    steady = results['steady']
    return {'planner_cpu_share': steady['planner_cpu_share'],
            'missed_ticks': steady['missed_ticks'],
            'period_error_p99_ms': steady['period_error_published']['p99_ms']}


def _run(args, record_dir):
    options = argparse.Namespace(duration=args.duration, replans=10, rate=args.rate, domain=64,
                                 baseline=0.0, tick_priority=bench_node.TICK_PRIORITY,
                                 record_dir=record_dir)
    return _figures(bench_node.run(options))


def main():
    """Run off and on alternately, write the comparison."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=20.0, help='steady phase of a run, s')
    parser.add_argument('--pairs', type=int, default=3, help='runs each way')
    parser.add_argument('--rate', type=float, default=1000.0)
    args = parser.parse_args()
    runs = {mode: [] for mode in MODES}
    sizes = []
    for _ in range(args.pairs):
        runs['off'].append(_run(args, None))
        with tempfile.TemporaryDirectory() as scratch:
            runs['on'].append(_run(args, scratch))
            sizes.append(sum(p.stat().st_size for p in Path(scratch).rglob('*.mcap')))
    seconds = args.duration + 2.0 + 10 * 0.1        # warm-up, steady, replans
    median = {mode: {key: statistics.median(run[key] for run in runs[mode])
                     for key in runs[mode][0]} for mode in MODES}
    median['on']['mcap_bytes_per_s'] = statistics.median(sizes) / seconds
    ratio = median['on']['planner_cpu_share'] / median['off']['planner_cpu_share']
    cost = median['on']['planner_cpu_share'] - median['off']['planner_cpu_share']
    results = {'rate_hz': args.rate, 'duration_s': args.duration, 'pairs': args.pairs,
               'runs': runs, 'median': median, 'cpu_ratio_on_off': ratio,
               'recording_cpu_share': cost,
               'missed_ticks_total': {mode: sum(r['missed_ticks'] for r in runs[mode])
                                      for mode in MODES}}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / 'recording.json').write_text(json.dumps(results, indent=2) + '\n')
    lines = [f'# Recording on vs off at {args.rate:g} Hz ({args.pairs} runs each way, '
             f'alternating, {args.duration:g} s steady each)', '',
             '| record | planner CPU (median) | runs | missed ticks (all runs) | '
             'period error p99 (ms, median) |', '| --- | --- | --- | --- | --- |']
    for mode in MODES:
        shares = ', '.join(f'{100 * r["planner_cpu_share"]:.1f}' for r in runs[mode])
        lines.append(f'| {mode} | {100 * median[mode]["planner_cpu_share"]:.2f} % | {shares} | '
                     f'{results["missed_ticks_total"][mode]} | '
                     f'{median[mode]["period_error_p99_ms"]:.3f} |')
    lines += ['', f'CPU with recording / without (medians): {ratio:.3f} (target < 1.10); '
              f'recording costs {100 * cost:.2f} % of one core. MCAP written: '
              f'{median["on"]["mcap_bytes_per_s"] / 1024:.1f} KiB per second of trajectory '
              '(pose, twist, accel at the rate; zstd chunks).']
    (RESULTS / 'recording.md').write_text('\n'.join(lines) + '\n')
    print('\n'.join(lines))


if __name__ == '__main__':
    main()
