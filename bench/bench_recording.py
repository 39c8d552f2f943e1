"""
Recording on vs off: the node at 1 kHz with ``record`` false, then true, alternating, in one run.

Runs ``bench_node.run`` ``--pairs`` times each way (off, on, off, on, ...; the machine's drift
falls on both alike) with the same phases and compares the planner's CPU share (medians of the
runs, and the median of each pair's ratio), missed ticks and the p99 period error of its publish
times, and measures the MCAP bytes written per second of trajectory. The node's CPU share varies
by 1 to 2 % of a core from run to run on a shared machine, more than recording costs; so before
each pair the recorder is also timed alone, in this process, paced at the node's rate and fed as
the node feeds it (tick_log.TickLog): CPU time of the writer thread (its CPU clock) and of the
calls that note the ticks (``time.thread_time``).
Writes bench/results/recording.json and recording.md. Target (issue 4): recording costs under
10 % more CPU and no missed ticks.
"""

import argparse
import json
from pathlib import Path
import statistics
import tempfile
import time

from bench import bench_node
import numpy as np
from orientation_planner.ros import messages, plan
from orientation_planner.bag.recorder import BagRecorder
from orientation_planner.ros.tick_log import BAG_FLUSH_PERIOD, TickLog
from orientation_planner.core.trajectory import TrajectorySample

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


def recorder_alone(seconds, rate):
    """
    Time a BagRecorder fed the node's way (TickLog) at ``rate`` for ``seconds``, in this process.

    Each tick packs a pose, twist and accel (as the node does to publish them: not timed) and
    notes the tick in a TickLog, the recording's whole cost in the tick thread, timed with this
    thread's CPU clock less an empty timed region beside it (the clock's own cost). Rows come in
    blocks of the node's BLOCK size. The writer thread's CPU clock gives the rest.
    """
    period = 1.0 / rate
    topics = ('/pose', '/twist', '/accel')
    state = messages.StateCdr('world')
    zeros = np.zeros((plan.BLOCK, 3))
    block = messages.sample_rows(TrajectorySample(
        np.zeros(plan.BLOCK), zeros + 0.1, zeros, zeros, np.tile([1.0, 0, 0, 0], (plan.BLOCK, 1)),
        zeros, zeros))
    with tempfile.TemporaryDirectory() as scratch:
        recorder = BagRecorder(scratch, 'alone', flush_period=BAG_FLUSH_PERIOD)   # the node's
        for topic, msg_type in zip(topics, messages.STATE_TYPES):
            recorder.add_topic(topic, msg_type)
        log = TickLog(recorder, topics, 'world')
        writer = time.pthread_getcpuclockid(recorder._bag.thread.ident)     # its CPU time, s
        queueing = clock_cost = 0.0
        writer_before = time.clock_gettime(writer)
        start = time.monotonic()
        for k in range(int(seconds * rate)):
            rows = block if k % plan.BLOCK else messages.SampleRows(block.array)  # a new block
            stamp = time.time_ns()
            state.pack(stamp, rows[k % plan.BLOCK])
            before = time.thread_time()
            between = time.thread_time()
            log.add(rows, k % plan.BLOCK, stamp, time.time_ns())
            after = time.thread_time()
            block = rows
            clock_cost += between - before
            queueing += after - between
            time.sleep(max(0.0, start + (k + 1) * period - time.monotonic()))
        log.hand_over()
        wall = time.monotonic() - start
        writer_cpu = time.clock_gettime(writer) - writer_before
        recorder.close()
        written = recorder.written
    queueing -= clock_cost
    return {'seconds': wall, 'ticks': int(seconds * rate), 'messages_written': written,
            'writer_thread_cpu_share': writer_cpu / wall,
            'queueing_cpu_share': queueing / wall,
            'queueing_us_per_tick': 1e6 * queueing / (seconds * rate),
            'clock_us_per_read': 1e6 * clock_cost / (seconds * rate),
            'total_cpu_share': (writer_cpu + queueing) / wall}


def main():
    """Run off and on alternately, with the recorder alone before each pair; write the results."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=20.0, help='steady phase of a run, s')
    parser.add_argument('--pairs', type=int, default=5, help='runs each way')
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--alone', type=float, default=10.0,
                        help='recorder alone before each pair, s')
    args = parser.parse_args()
    runs = {mode: [] for mode in MODES}
    alone, sizes = [], []
    for _ in range(args.pairs):
        alone.append(recorder_alone(args.alone, args.rate))
        runs['off'].append(_run(args, None))
        with tempfile.TemporaryDirectory() as scratch:
            runs['on'].append(_run(args, scratch))
            sizes.append(sum(p.stat().st_size for p in Path(scratch).rglob('*.mcap')))
    seconds = args.duration + 2.0 + 10 * 0.1        # warm-up, steady, replans
    median = {mode: {key: statistics.median(run[key] for run in runs[mode])
                     for key in runs[mode][0]} for mode in MODES}
    median['on']['mcap_bytes_per_s'] = statistics.median(sizes) / seconds
    median['alone'] = {key: statistics.median(run[key] for run in alone) for key in alone[0]}
    off = median['off']['planner_cpu_share']
    ratio = median['on']['planner_cpu_share'] / off
    pair_ratios = [on['planner_cpu_share'] / off_run['planner_cpu_share']
                   for off_run, on in zip(runs['off'], runs['on'])]
    cost = median['on']['planner_cpu_share'] - off
    alone_ratio = 1.0 + median['alone']['total_cpu_share'] / off
    results = {'rate_hz': args.rate, 'duration_s': args.duration, 'pairs': args.pairs,
               'runs': runs, 'median': median, 'cpu_ratio_on_off': ratio,
               'cpu_ratio_per_pair': pair_ratios,
               'cpu_ratio_per_pair_median': statistics.median(pair_ratios),
               'cpu_ratio_from_recorder_alone': alone_ratio,
               'recording_cpu_share': cost, 'recorder_alone': alone,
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
    lone = median['alone']
    alone_runs = ', '.join(f'{100 * run["total_cpu_share"]:.2f}' for run in alone)
    lines += ['', f'CPU with recording / without: {ratio:.3f} (medians of the runs), '
              f'{results["cpu_ratio_per_pair_median"]:.3f} (median of the pairs\' ratios: '
              f'{", ".join(f"{r:.2f}" for r in pair_ratios)}); target < 1.10. Recording costs '
              f'{100 * cost:.2f} % of one core by the medians. MCAP written: '
              f'{median["on"]["mcap_bytes_per_s"] / 1024:.1f} KiB per second of trajectory '
              '(pose, twist, accel at the rate; zstd chunks).', '',
              f'The recorder alone ({args.alone:g} s at {args.rate:g} Hz in this process before '
              f'each pair, fed as the node feeds it; medians): writer thread '
              f'{100 * lone["writer_thread_cpu_share"]:.2f} % of a core, noting the ticks '
              f'{100 * lone["queueing_cpu_share"]:.2f} % ({lone["queueing_us_per_tick"]:.2f} us '
              f'a tick): {100 * lone["total_cpu_share"]:.2f} % of a core in all (runs: '
              f'{alone_runs}), which on '
              f'top of the node without recording is a ratio of {alone_ratio:.3f}.']
    (RESULTS / 'recording.md').write_text('\n'.join(lines) + '\n')
    print('\n'.join(lines))


if __name__ == '__main__':
    main()
