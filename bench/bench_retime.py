"""
Optimal retiming (issue 17): durations against uniform and toppra, limit excess, planning time.

On the paper's helix (config/paper_helix.yaml) and the seven smoothness sets (orientation only,
position held), with every limit at 50 % and at 25 % of the unlimited plan's peak: the duration
of ``limits.retime: optimal`` against ``uniform``, against toppra on the same grid (the norms
as circumscribed and inscribed 64-gons: a lower and an upper bound of the exact optimum on the
grid's points) and, with sdot <= 1 lifted (sdot <= 1000), the pure time-optimal duration
against toppra's; the largest excess over a limit by dense analytic sampling (2 * 10^5
samples) and by finite differences of R(t) and p(t) (h = 0.1 ms); and the planning time of
100 random-walk plans of 10, 100, 1000 waypoints. Writes bench/results/retime.md and .json.

    .venv/bin/python -m bench.bench_retime [--quick]
"""

import argparse
import copy
from dataclasses import replace
import json
import logging
from pathlib import Path
import platform
import sys
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'test'))

from bench.datasets import random_walk, smoothness_sets  # noqa: E402
from orientation_planner.core import quaternion as quat  # noqa: E402
from orientation_planner.core import retime  # noqa: E402
from orientation_planner.core.trajectory import Limits  # noqa: E402
from orientation_planner.core.waypoints import (build_trajectory,  # noqa: E402
                                                load_waypoint_file, PlanOptions,
                                                validate_request, WaypointRequest)
from toppra_reference import toppra_duration  # noqa: E402

NAMES = ('angular_velocity', 'angular_acceleration', 'linear_velocity', 'linear_acceleration')
RESULTS = ROOT / 'bench' / 'results'


def requests():
    """(key, request): the paper's helix and the seven sets with the position held."""
    out = [('paper_helix_file', load_waypoint_file(ROOT / 'config' / 'paper_helix.yaml'))]
    for s in smoothness_sets():
        out.append((s.key, validate_request(WaypointRequest(
            s.times, s.quats, None, options=PlanOptions(position_path='hold')))))
    return out


def limited(request, fraction, method):
    """Return the request with each limit at ``fraction`` of its unlimited peak, by ``method``."""
    peaks = build_trajectory(request).peaks
    values = {f'max_{n}': fraction * getattr(peaks, n) for n in NAMES if getattr(peaks, n) > 0}
    return replace(request, options=replace(request.options, limits=Limits(
        **values, retime=method))), values


def excess(trajectory, limits, h=1e-4, dense=200_001):
    """Largest (peak / limit - 1) of each limited quantity: dense samples and differences."""
    s = trajectory.sample(np.linspace(0.0, trajectory.duration, dense))
    analytic = [np.linalg.norm(x, axis=1).max() for x in (s.omega, s.alpha, s.v, s.a)]
    t = np.arange(0.0, trajectory.duration, h)
    f = trajectory.sample(t)
    turn = quat.multiply(f.q[1:], quat.conjugate(f.q[:-1]))
    omega = 2.0 * quat.log(turn * np.where(turn[:, :1] < 0, -1.0, 1.0)) / h
    velocity = np.diff(f.p, axis=0) / h
    numeric = [np.linalg.norm(x, axis=1).max() for x in (
        omega, np.diff(omega, axis=0) / h, velocity, np.diff(velocity, axis=0) / h)]
    out = {}
    for name, a, n in zip(NAMES, analytic, numeric):
        if f'max_{name}' in limits:
            bound = limits[f'max_{name}']
            out[name] = {'dense': a / bound - 1.0, 'finite_differences': n / bound - 1.0}
    return out


def toppra_pair(trajectory, limits, grid_timing, max_rate):
    """Return toppra's lower and upper bound durations on the grid of ``grid_timing``."""
    bounds = Limits(**limits)
    timing = grid_timing
    return tuple(toppra_duration(trajectory._derivatives, timing.grid, bounds,
                                 factor * timing.rate[0], factor * timing.rate[-1], inner=inner,
                                 max_rate=max_rate)
                 for inner, factor in ((False, 0.999), (True, 0.99)))


def durations(key, request):
    """Every duration and excess of one request at 50 % and 25 %."""
    rows = []
    for fraction in (0.5, 0.25):
        optimal_request, limits = limited(request, fraction, 'optimal')
        uniform_request, _ = limited(request, fraction, 'uniform')
        optimal, uniform = build_trajectory(optimal_request), build_trajectory(uniform_request)
        plain = build_trajectory(request)
        breakpoints = np.unique(np.concatenate([[0.0, plain.nominal_duration],
                                                request.times - request.times[0]]))
        row = {'set': key, 'fraction': fraction, 'nominal': plain.nominal_duration,
               'optimal': optimal.duration, 'uniform': uniform.duration,
               'excess': excess(optimal, limits), 'excess_uniform': excess(uniform, limits)}
        bounds = Limits(**limits)
        for label, max_rate in (('capped', 1.0), ('pure', 1e3)):
            same = retime.optimal_timing(plain._derivatives, breakpoints, bounds,
                                         max_rate=max_rate, margins=(0.0, 0.0))
            lower, upper = toppra_pair(plain, limits, same, max_rate)
            row[label] = {'ours_no_margin': same.duration, 'toppra_lower': lower,
                          'toppra_upper': upper}
            if label == 'pure':
                toppra_timing = _toppra_as_timing(plain, limits, same, max_rate)
                row['pure']['toppra_excess'] = toppra_timing
        rows.append(row)
    return rows


def _toppra_as_timing(plain, limits, grid_timing, max_rate):
    """Dense excess of toppra's own (inner polygon) timing, sampled through our path."""
    import toppra
    from toppra_reference import _Interval, NormConstraint
    v, a, omega, alpha = plain._derivatives(grid_timing.grid)
    xmax = np.full(len(grid_timing.grid), max_rate ** 2)
    with np.errstate(divide='ignore'):
        for name, vectors in (('angular_velocity', omega), ('linear_velocity', v)):
            if f'max_{name}' in limits:
                xmax = np.minimum(xmax, limits[f'max_{name}'] ** 2 / np.einsum(
                    'ij,ij->i', vectors, vectors))
    constraints = [NormConstraint(first, second, limits[f'max_{name}'], 64, True)
                   for name, first, second in (('angular_acceleration', omega, alpha),
                                               ('linear_acceleration', v, a))
                   if f'max_{name}' in limits]
    constraints[0]._xmax = xmax
    instance = toppra.algorithm.TOPPRA(constraints, _Interval(*grid_timing.grid[[0, -1]]),
                                       gridpoints=grid_timing.grid, solver_wrapper='seidel')
    _, rate, _ = instance.compute_parameterization(0.99 * grid_timing.rate[0],
                                                   0.99 * grid_timing.rate[-1])
    trajectory = copy.copy(plain)                   # the same path on toppra's timing
    trajectory._timing = retime._timing(grid_timing.grid, rate, rate[0])
    trajectory.duration = trajectory._timing.duration
    return excess(trajectory, limits)


def planning_times(sizes, repeats):
    """Median and 99th percentile planning ms of optimal plans of random walks of each size."""
    out = {}
    for n in sizes:
        times, quats, positions = random_walk(n)
        request = validate_request(WaypointRequest(times, quats, positions))
        optimal_request, _ = limited(request, 0.5, 'optimal')
        uniform_request, _ = limited(request, 0.5, 'uniform')
        row = {}
        for label, r in (('optimal', optimal_request), ('uniform', uniform_request)):
            build_trajectory(r, check_knots=False)
            samples = []
            for _ in range(repeats):
                start = time.perf_counter()
                build_trajectory(r, check_knots=False)
                samples.append(1e3 * (time.perf_counter() - start))
            row[label] = {'p50_ms': float(np.median(samples)),
                          'p99_ms': float(np.percentile(samples, 99)), 'runs': repeats}
        out[n] = row
    return out


def _pct(x):
    return f'{100 * x:+.3f} %'


def report(rows, planning):
    """Return the Markdown of the results."""
    lines = ['# Optimal retiming (issue 17)', '',
             'Every limit that applies at the given fraction of the unlimited plan\'s peak. '
             '`optimal` and `uniform` as the planner serves them; toppra on the same grid with '
             'the norms as circumscribed / inscribed 64-gons (a lower / upper bound of the '
             'exact optimum at the grid points), against ours without its margins '
             '(`ours*`); `pure`: with sdot <= 1000 instead of sdot <= 1.', '',
             '| set | limits | nominal s | optimal s | uniform s | optimal / uniform | ours* s '
             '| toppra s (lower..upper) | pure: ours* s | pure: toppra s |',
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for r in rows:
        c, p = r['capped'], r['pure']
        lines.append(
            f"| {r['set']} | {100 * r['fraction']:.0f} % | {r['nominal']:.4g} | "
            f"{r['optimal']:.5g} | {r['uniform']:.5g} | {r['optimal'] / r['uniform']:.3f} | "
            f"{c['ours_no_margin']:.5g} | {c['toppra_lower']:.5g}..{c['toppra_upper']:.5g} | "
            f"{p['ours_no_margin']:.5g} | {p['toppra_lower']:.5g}..{p['toppra_upper']:.5g} |")
    lines += ['', '## Largest excess over a limit', '',
              'peak / limit - 1 over the plan: dense analytic samples (2 * 10^5) and finite '
              'differences of R(t), p(t) (h = 0.1 ms). Negative: within the limit.', '',
              '| set | limits | quantity | optimal dense | optimal FD | uniform dense '
              '| toppra (pure) dense |', '| --- | --- | --- | --- | --- | --- | --- |']
    worst = {'dense': -1.0, 'finite_differences': -1.0}
    for r in rows:
        for name, e in r['excess'].items():
            t = r['pure']['toppra_excess'][name]['dense']
            lines.append(f"| {r['set']} | {100 * r['fraction']:.0f} % | {name} | "
                         f"{_pct(e['dense'])} | {_pct(e['finite_differences'])} | "
                         f"{_pct(r['excess_uniform'][name]['dense'])} | {_pct(t)} |")
            for k in worst:
                worst[k] = max(worst[k], e[k])
    lines += ['', f"Worst optimal excess: dense {_pct(worst['dense'])}, finite differences "
              f"{_pct(worst['finite_differences'])}.", '', '## Planning time', '',
              'build_trajectory of a random walk (bench.datasets.random_walk), all four limits '
              'at 50 %, warm, this shared 2-core machine.', '',
              '| waypoints | optimal p50 ms | optimal p99 ms | uniform p50 ms | uniform p99 ms |',
              '| --- | --- | --- | --- | --- |']
    for n, row in planning.items():
        lines.append(f"| {n} | {row['optimal']['p50_ms']:.2f} | {row['optimal']['p99_ms']:.2f} "
                     f"| {row['uniform']['p50_ms']:.2f} | {row['uniform']['p99_ms']:.2f} |")
    return '\n'.join(lines) + '\n'


def main():
    """Run the benchmark and write bench/results/retime.md and retime.json."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--quick', action='store_true', help='fewer planning repeats')
    args = parser.parse_args()
    logging.disable(logging.WARNING)            # toppra's numerical warnings
    rows = []
    for key, request in requests():
        rows.extend(durations(key, request))
    planning = planning_times((10, 100, 1000), 20 if args.quick else 100)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / 'retime.json').write_text(json.dumps(
        {'rows': rows, 'planning': planning, 'python': platform.python_version(),
         'machine': platform.machine(), 'load': list(__import__('os').getloadavg())},
        indent=1, default=float))
    text = report(rows, planning)
    (RESULTS / 'retime.md').write_text(text)
    print(text)


if __name__ == '__main__':
    main()
