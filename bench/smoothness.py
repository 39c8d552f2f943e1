"""
Smoothness (issue 5, item 2): every method on every set of ``datasets.smoothness_sets``.

The figures come from the sampled orientations only (``metrics.smoothness``, differences of
R(t) at 1 kHz). Methods with their own derivatives are also checked against those differences
(``metrics.derivative_mismatch``), which catches frame mix-ups in the adapters. Our spline
raises PlanningError when the raw spline norm dips below min_norm (0.1); where it does, the
error is reported and the set is measured again with the bound lowered (0.01, then 0).
"""

import time

import numpy as np

from . import datasets
from .metrics import derivative_mismatch, sign_insensitive_difference, smoothness
from .peers import Method, ZERO_OMEGA, ZERO_OMEGA_ALPHA, _ours_spline

#: Bounds tried, in order, when our spline refuses a set at its default min_norm.
FALLBACK_MIN_NORMS = (0.01, 0.0)
#: Relative slack when checking "no worse than the best peer" (finite-difference noise).
TOLERANCE = 1e-3


def _measure(method, wp):
    """Build one method on one set and compute its figures (or the failure)."""
    try:
        plan = method.build(wp.times, wp.quats)
    except Exception as error:    # noqa: BLE001 - a refusal is a result
        return {'error': f'{type(error).__name__}: {str(error)[:300]}'}, None
    try:
        figures = smoothness(plan.q, wp.times, wp.quats)
        if hasattr(plan, 'kinematics'):
            figures['own_derivatives_vs_fd'] = derivative_mismatch(
                plan.kinematics, wp.times, figures['max_omega'], figures['max_alpha'])
    except Exception as error:    # noqa: BLE001
        return {'error': f'sampling failed: {type(error).__name__}: {str(error)[:300]}'}, None
    if method.key.startswith('ours') and hasattr(plan, 'planner') and hasattr(
            plan.planner, 'min_raw_norm'):
        figures['min_raw_norm'] = plan.planner.min_raw_norm
    return figures, plan


def _fallbacks(wp):
    """Our spline with the norm bound lowered, for a set that it refused."""
    out = {}
    for bound in FALLBACK_MIN_NORMS:
        method = Method(f'ours_min_norm_{bound:g}', f'QuaternionSpline(min_norm={bound:g})',
                        'orientation_planner', ZERO_OMEGA, 'C2', _ours_spline(min_norm=bound),
                        own_derivatives=True)
        figures, plan = _measure(method, wp)
        out[bound] = figures
        if plan is not None:
            break
    return out


def verdict(results, methods):
    """Per set: ours against the best peer with the same end conditions (integral |alpha|^2)."""
    ends = {m.key: m.ends for m in methods}
    out = {}
    for set_key, rows in results.items():
        ours = rows.get('ours', {})
        if 'error' in ours:
            fallback = next((f for f in rows.get('ours_fallback', {}).values()
                             if 'error' not in f), None)
            ours = fallback or {}
        value = ours.get('int_alpha2')

        def best(groups):
            peers = [(k, r['int_alpha2']) for k, r in rows.items()
                     if k not in ('ours', 'ours_fallback', 'ours_slerp') and ends.get(k) in groups
                     and 'int_alpha2' in r and r['waypoint_error'] < 1e-6]
            return min(peers, key=lambda p: p[1]) if peers else (None, None)
        same_key, same = best({ZERO_OMEGA})
        strict_key, strict = best({ZERO_OMEGA_ALPHA})
        any_key, anything = best(set(ends.values()))
        out[set_key] = {
            'ours_int_alpha2': value,
            'best_same_ends': same_key, 'best_same_ends_int_alpha2': same,
            'ratio_to_best_same_ends': None if value is None or not same else value / same,
            'met': None if value is None or same is None else value <= same * (1 + TOLERANCE),
            'best_zero_omega_alpha': strict_key, 'best_zero_omega_alpha_int_alpha2': strict,
            'best_any': any_key, 'best_any_int_alpha2': anything,
        }
    return out


def run(methods, quick, log):
    """Run the smoothness family; returns a JSON-friendly dict."""
    started = time.perf_counter()
    sets = datasets.smoothness_sets()
    results, plans = {}, {}
    for wp in sets:
        rows, set_plans = {}, {}
        for m in methods:
            rows[m.key], set_plans[m.key] = _measure(m, wp)
        if 'error' in rows.get('ours', {}):
            rows['ours_fallback'] = _fallbacks(wp)
        results[wp.key] = rows
        plans[wp.key] = set_plans
        log(f'  {wp.key}: ' + ', '.join(
            f'{k} {"ERR" if "error" in r else format(r["int_alpha2"], ".4g")}'
            for k, r in rows.items() if k != 'ours_fallback'))
    # Drake 14561: how far does each output move when q2 moves by 1e-16?
    perturbation = {}
    base, moved = plans.get('drake14561', {}), plans.get('drake14561_eps', {})
    wp = next(s for s in sets if s.key == 'drake14561')
    t = np.linspace(wp.times[0], wp.times[-1], 1001)
    for key in base:
        if base[key] is not None and moved.get(key) is not None:
            perturbation[key] = sign_insensitive_difference(base[key].q(t), moved[key].q(t))
    return {'sets': [{'key': s.key, 'name': s.name, 'source': s.source, 'n': len(s.times),
                      'times': s.times.tolist() if len(s.times) <= 10 else None,
                      'quats_wxyz': s.quats.tolist() if len(s.times) <= 10 else None}
                     for s in sets],
            'results': results, 'drake14561_perturbation': perturbation,
            'verdict': verdict(results, methods), 'seconds': time.perf_counter() - started}
