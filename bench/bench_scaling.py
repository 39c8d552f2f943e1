"""
Live speed scaling (issue 17): what it costs the tick thread, in process (no DDS).

A plan of the paper's helix (config/paper_helix.yaml) sampled as the ticks sample it at 1 kHz:
a block of 256 and a first block of 16 ticks, unscaled and under a schedule with two ramps in
progress (what a new factor costs: the block sampled again at its first tick), the per-tick end
check under scaling (from the block, and by the plan clock when no block tells), and tau of one
stamp. Medians of repeated timings; writes bench/results/scaling.md and .json.

    .venv/bin/python -m bench.bench_scaling [--quick]
"""

import argparse
import json
from pathlib import Path
import platform
import time

import numpy as np

from orientation_planner.core.scaling import SpeedSchedule
from orientation_planner.core.waypoints import build_trajectory, load_waypoint_file
from orientation_planner.ros.plan import BLOCK, FIRST_BLOCK, Grid, Plan

ROOT = Path(__file__).resolve().parents[1]
NS = 1_000_000_000
EPOCH = 1_700_000_000 * NS


def median_us(call, repeat: int) -> float:
    """Return the median wall time of ``call()``, us, over ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        began = time.perf_counter_ns()
        call()
        times.append(time.perf_counter_ns() - began)
    return float(np.median(times)) / 1e3


def measure(repeat: int) -> dict:
    """Return the figures (us) by name."""
    trajectory = build_trajectory(load_waypoint_file(ROOT / 'config' / 'paper_helix.yaml'))
    grid = Grid(EPOCH, NS // 1000)
    unscaled = SpeedSchedule.start(1.0, EPOCH)
    ramping = unscaled.retarget(0.5, EPOCH + NS // 10, 0.5).retarget(0.2, EPOCH + NS // 5, 0.5)
    plan = Plan(trajectory, EPOCH, 'waypoints', 5, None)
    plan.start_tau = 0.0
    j = 220                     # both ramps in progress
    figures = {}
    for name, schedule in (('unscaled', unscaled), ('two ramps', ramping)):
        for count in (FIRST_BLOCK, BLOCK):
            figures[f'sample {count} ticks, {name}'] = median_us(
                lambda s=schedule, c=count: plan._sample(grid, j, c, s), repeat)
    plan._sample(grid, j, BLOCK, ramping)
    figures['end check from the block, two ramps'] = median_us(
        lambda: plan.past_end(grid, j + 10, ramping), repeat)
    other = ramping.retarget(0.3, EPOCH + NS // 5, 0.5)
    figures['end check by the plan clock, two ramps'] = median_us(
        lambda: plan.past_end(grid, j + 10, other), repeat)
    stamp = np.array([grid.stamp(j)])
    figures['tau of one stamp, two ramps'] = median_us(lambda: ramping.tau(stamp), repeat)
    figures['tau of one stamp, constant factor'] = median_us(
        lambda: SpeedSchedule.start(0.5, EPOCH).tau(stamp), repeat)
    return figures


def main() -> None:
    """Measure and write bench/results/scaling.md and scaling.json."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--quick', action='store_true', help='fewer repeats')
    args = parser.parse_args()
    repeat = 200 if args.quick else 2000
    figures = measure(repeat)
    results = ROOT / 'bench' / 'results'
    (results / 'scaling.json').write_text(json.dumps(
        {'repeat': repeat, 'machine': platform.platform(), 'python': platform.python_version(),
         'figures_us': figures}, indent=2) + '\n')
    lines = ['# Live speed scaling: the tick thread\'s costs', '',
             f'`bench/bench_scaling.py` ({platform.platform()}, Python '
             f'{platform.python_version()}, medians of {repeat} calls, us; a shared 2-core '
             'machine, other work running). The helix plan at 1 kHz ticks.', '',
             '| what | us |', '| --- | --- |',
             *(f'| {name} | {value:.1f} |' for name, value in figures.items())]
    (results / 'scaling.md').write_text('\n'.join(lines) + '\n')
    print('\n'.join(lines))


if __name__ == '__main__':
    main()
