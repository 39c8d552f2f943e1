"""
Speed (issue 5, item 1): build time against N, sampling throughput, the full pose.

Inputs are ``datasets.random_walk(N)`` (a smooth random motion, about 0.5 rad per waypoint) and,
for the build, ``datasets.random_uniform(N)`` as a worst case. Every figure is the median of
repeated runs; ratios to scipy's RotationSpline are per repeat, the methods timed round-robin in
one process (``timer.interleaved``), then the median of the ratios.
"""

import time

import numpy as np

from . import datasets
from .metrics import fit_slope
from .peers import ours_pose, scipy_pose
from .timer import calibrate, interleaved

REFERENCE = 'scipy_spline'


def _settings(quick):
    return {
        'sizes': [10, 100, 1000, 10000] if quick else [10, 100, 1000, 10000, 100000],
        'repeats': 3 if quick else 9,
        # A method is not built at N when its predicted time for one build exceeds this.
        'build_budget_s': 1.0 if quick else 8.0,
        'throughput_waypoints': [100] if quick else [100, 10000],
        'samples_vectorised': 100000,
        'samples_per_sample_api': 2000 if quick else 5000,
    }


def _predict(history, n):
    """Predicted seconds for one build at n from the last two sizes (growth at least linear)."""
    if not history:
        return 0.0
    (n1, t1) = history[-1]
    slope = 1.0
    if len(history) >= 2:
        n0, t0 = history[-2]
        if t0 > 0 and t1 > 0 and t1 > 1e-3:
            slope = max(1.0, np.log(t1 / t0) / np.log(n1 / n0))
    return t1 * (n / n1) ** slope


def build_times(methods, settings, data, log, label):
    """Build-time table: {key: {N: figures}} plus fitted slopes."""
    table = {m.key: {} for m in methods}
    history = {m.key: [] for m in methods}
    for n in settings['sizes']:
        args = data(n)
        functions, numbers, singles, skipped = {}, {}, {}, {}
        for m in methods:
            predicted = _predict(history[m.key], n)
            if predicted > settings['build_budget_s']:
                skipped[m.key] = (f'skipped: predicted {predicted:.3g} s for one build exceeds '
                                  f'the budget of {settings["build_budget_s"]:g} s')
                continue

            def build(m=m):
                return m.build(*args)
            try:
                numbers[m.key], singles[m.key], _ = calibrate(build)
            except Exception as error:    # noqa: BLE001 - a failing peer is reported, not fatal
                skipped[m.key] = f'failed: {type(error).__name__}: {str(error)[:200]}'
                continue
            if singles[m.key] > settings['build_budget_s']:
                history[m.key].append((n, singles[m.key]))
                table[m.key][n] = {'median_s': singles[m.key], 'repeats': 1,
                                   'note': 'one build only (over budget for repeats)'}
                continue
            functions[m.key] = build
        slowest = max((singles[k] * numbers[k] for k in functions), default=0.0)
        repeats = settings['repeats'] if slowest < 0.5 else max(3, settings['repeats'] // 2)
        results = interleaved(functions, repeats, reference=REFERENCE, numbers=numbers)
        for key, r in results.items():
            history[key].append((n, r['median_s']))
            entry = {'median_s': r['median_s'], 'repeats': repeats, 'calls_per_run': r['number']}
            if 'ratio' in r:
                entry.update(ratio_vs_scipy=r['ratio'], ratio_min=r['ratio_min'],
                             ratio_max=r['ratio_max'])
            table[key][n] = entry
        for key, why in skipped.items():
            table[key][n] = {'median_s': None, 'note': why}
        log(f'  {label} N={n}: ' + ', '.join(
            f'{k} {table[k][n]["median_s"]:.3g}s' for k in table
            if table[k].get(n, {}).get('median_s') is not None))
    slopes = {}
    for key, rows in table.items():
        ns = [n for n, r in rows.items() if r.get('median_s')]
        large = [n for n in ns if n >= 1000]
        slopes[key] = {
            'all_n': fit_slope(ns, [rows[n]['median_s'] for n in ns]),
            'n_ge_1000': fit_slope(large, [rows[n]['median_s'] for n in large]),
        }
    return {'times': table, 'slopes': slopes}


def _sample_times(times, count):
    return np.linspace(times[0], times[-1], count)


def throughput(methods, settings, log):
    """Measure samples per second, orientation only and orientation with omega and alpha."""
    out = {}
    for n in settings['throughput_waypoints']:
        times, quats, _ = datasets.random_walk(n)
        plans, errors = {}, {}
        for m in methods:
            if n > 1000 and m.per_sample:
                continue       # per-sample peers: the sample cost does not depend on N much
            try:
                plans[m.key] = m.build(times, quats)
            except Exception as error:    # noqa: BLE001
                errors[m.key] = f'failed: {type(error).__name__}: {str(error)[:200]}'
        per = {}
        for mode in ('q', 'kinematics'):
            functions, counts = {}, {}
            for m in methods:
                if m.key not in plans:
                    continue
                plan = plans[m.key]
                if mode == 'kinematics' and not hasattr(plan, 'kinematics'):
                    continue
                count = (settings['samples_per_sample_api'] if m.per_sample
                         else settings['samples_vectorised'])
                t = _sample_times(times, count)
                call = plan.q if mode == 'q' else plan.kinematics
                functions[m.key] = (lambda call=call, t=t: call(t))
                counts[m.key] = count
            results = interleaved(functions, settings['repeats'], reference=REFERENCE)
            per[mode] = {}
            for key, r in results.items():
                per[mode][key] = {'samples': counts[key], 'median_s': r['median_s'],
                                  'samples_per_s': counts[key] / r['median_s']}
                if 'ratio' in r:
                    # Ratio of samples per second (counts may differ between methods).
                    ratio = r['ratio'] * counts[key] / counts[REFERENCE]
                    per[mode][key].update(ratio_vs_scipy=ratio,
                                          ratio_min=r['ratio_min'] * counts[key]
                                          / counts[REFERENCE],
                                          ratio_max=r['ratio_max'] * counts[key]
                                          / counts[REFERENCE])
            log(f'  throughput N={n} {mode}: ' + ', '.join(
                f'{k} {v["samples_per_s"]:.3g}/s' for k, v in per[mode].items()))
        per['errors'] = errors
        out[n] = per
    return out


def pose(settings, log):
    """Time building and sampling position and orientation with derivatives, against scipy."""
    out = {'build': {}, 'throughput': {}}
    for n in [100, 10000]:
        times, quats, positions = datasets.random_walk(n)
        functions = {'ours': lambda: ours_pose(times, quats, positions),
                     REFERENCE: lambda: scipy_pose(times, quats, positions)}
        results = interleaved(functions, settings['repeats'], reference=REFERENCE)
        out['build'][n] = {k: {'median_s': r['median_s'], 'ratio_vs_scipy': r.get('ratio')}
                           for k, r in results.items()}
        samplers = {'ours': ours_pose(times, quats, positions),
                    REFERENCE: scipy_pose(times, quats, positions)}
        count = settings['samples_vectorised']
        t = _sample_times(times, count)
        results = interleaved({k: (lambda s=s: s(t)) for k, s in samplers.items()},
                              settings['repeats'], reference=REFERENCE)
        out['throughput'][n] = {k: {'samples': count, 'median_s': r['median_s'],
                                    'samples_per_s': count / r['median_s'],
                                    'ratio_vs_scipy': r.get('ratio')}
                                for k, r in results.items()}
        log(f'  pose N={n}: build ratio {out["build"][n]["ours"]["ratio_vs_scipy"]:.3g}, '
            f'throughput ratio {out["throughput"][n]["ours"]["ratio_vs_scipy"]:.3g}')
    return out


def run(methods, quick, log):
    """Run the whole speed family; returns a JSON-friendly dict."""
    settings = _settings(quick)
    started = time.perf_counter()
    log('speed: build time, smooth random walk')
    walk = build_times(methods, settings, lambda n: datasets.random_walk(n)[:2], log, 'walk')
    log('speed: build time, uniformly random rotations')
    uniform = build_times([m for m in methods if m.key in ('ours', REFERENCE)], settings,
                          datasets.random_uniform, log, 'uniform')
    log('speed: sampling throughput')
    rates = throughput(methods, settings, log)
    log('speed: full pose')
    full = pose(settings, log)
    return {'settings': settings, 'build_walk': walk, 'build_uniform': uniform,
            'throughput': rates, 'pose': full, 'seconds': time.perf_counter() - started}
