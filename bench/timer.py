"""
Timing: medians of repeated runs, and pairs interleaved so that noise hits both sides.

Each run calls the function ``number`` times back to back (chosen so that a run lasts at least
MIN_RUN_SECONDS) and reports seconds per call. ``paired`` alternates the order of the two
functions from one repeat to the next and takes the median of the per-repeat ratios.
"""

import gc
import statistics
import time

MIN_RUN_SECONDS = 0.02


def _run(function, number):
    start = time.perf_counter()
    for _ in range(number):
        function()
    return (time.perf_counter() - start) / number


def calibrate(function, budget=MIN_RUN_SECONDS):
    """Call once (warm-up, result returned) and choose how many calls make a run >= budget."""
    start = time.perf_counter()
    result = function()
    once = time.perf_counter() - start
    number = 1 if once >= budget else min(10000, int(budget / max(once, 1e-7)) + 1)
    return number, once, result


def median_time(function, repeats, number=None):
    """Median and all run times (s per call) of ``repeats`` runs."""
    if number is None:
        number, _, _ = calibrate(function)
    gc_was = gc.isenabled()
    gc.disable()
    try:
        runs = [_run(function, number) for _ in range(repeats)]
    finally:
        if gc_was:
            gc.enable()
    return statistics.median(runs), runs


def paired(ours, theirs, repeats):
    """
    Time two functions in alternating order; return a dict of medians and the median ratio.

    ratio = theirs / ours per repeat (how many times faster ours is), median over repeats.
    """
    n_ours, _, _ = calibrate(ours)
    n_theirs, _, _ = calibrate(theirs)
    gc_was = gc.isenabled()
    gc.disable()
    a, b = [], []
    try:
        for r in range(repeats):
            if r % 2 == 0:
                a.append(_run(ours, n_ours))
                b.append(_run(theirs, n_theirs))
            else:
                b.append(_run(theirs, n_theirs))
                a.append(_run(ours, n_ours))
    finally:
        if gc_was:
            gc.enable()
    ratios = [y / x for x, y in zip(a, b)]
    return {'ours_s': statistics.median(a), 'theirs_s': statistics.median(b),
            'ratio': statistics.median(ratios), 'ratio_min': min(ratios),
            'ratio_max': max(ratios), 'repeats': repeats}


def interleaved(functions, repeats, reference=None, numbers=None):
    """
    Time several functions round-robin, rotating the order every repeat.

    ``functions`` maps a key to a zero-argument callable. Returns {key: {'median_s', 'runs',
    'number', and with ``reference`` 'ratio' (median over repeats of reference / key, i.e. how
    many times faster than the reference), 'ratio_min', 'ratio_max'}}.
    """
    keys = list(functions)
    if numbers is None:
        numbers = {k: calibrate(functions[k])[0] for k in keys}
    runs = {k: [] for k in keys}
    gc_was = gc.isenabled()
    gc.disable()
    try:
        for r in range(repeats):
            shift = r % len(keys)
            for k in keys[shift:] + keys[:shift]:
                runs[k].append(_run(functions[k], numbers[k]))
    finally:
        if gc_was:
            gc.enable()
    out = {k: {'median_s': statistics.median(v), 'runs': v, 'number': numbers[k]}
           for k, v in runs.items()}
    if reference in runs:
        for k in keys:
            ratios = [a / b for a, b in zip(runs[reference], runs[k])]
            out[k].update(ratio=statistics.median(ratios), ratio_min=min(ratios),
                          ratio_max=max(ratios))
    return out
