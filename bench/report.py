"""
Results as files: latest.json (every figure), latest.md (the tables), PNG plots.

Also the target checks of issue 5 (``targets``), which both the Markdown and the JSON carry.
"""

import json
import math
import os
from pathlib import Path

REFERENCE = 'scipy_spline'
TARGET_THROUGHPUT = 10.0
TARGET_BUILD = 30.0
TARGET_BUILD_N = 10000
LINEAR_SLOPE_MAX = 1.15


def _clean(value):
    """JSON-safe copy: NaN/inf -> None, keys -> str."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, 'item') and not isinstance(value, (str, bytes)):
        return _clean(value.item())
    return value


def _get(data, *path):
    for key in path:
        if data is None:
            return None
        if isinstance(data, dict):
            data = data.get(key, data.get(str(key)))
        else:
            return None
    return data


def targets(data):
    """Check the issue's targets against the measurements: dicts (target, measured, met)."""
    out = []
    rates = _get(data, 'speed', 'throughput', 100, 'kinematics', 'ours', 'ratio_vs_scipy')
    if rates is not None:
        out.append({'target': f'sampling throughput (q, omega, alpha) >= {TARGET_THROUGHPUT:g}x '
                              'RotationSpline (100 waypoints, 1e5 samples)',
                    'measured': f'{rates:.1f}x', 'met': rates >= TARGET_THROUGHPUT})
    pose = _get(data, 'speed', 'pose', 'throughput', 100, 'ours', 'ratio_vs_scipy')
    if pose is not None:
        out.append({'target': f'full-pose throughput >= {TARGET_THROUGHPUT:g}x RotationSpline + '
                              'CubicSpline (100 waypoints, 1e5 samples)',
                    'measured': f'{pose:.1f}x', 'met': pose >= TARGET_THROUGHPUT})
    build = _get(data, 'speed', 'build_walk', 'times', 'ours', TARGET_BUILD_N, 'ratio_vs_scipy')
    if build is not None:
        out.append({'target': f'build >= {TARGET_BUILD:g}x faster than RotationSpline at N = 1e4',
                    'measured': f'{build:.1f}x', 'met': build >= TARGET_BUILD})
    slope = _get(data, 'speed', 'build_walk', 'slopes', 'ours', 'n_ge_1000')
    if slope is not None:
        out.append({'target': f'linear growth in N (fitted slope for N >= 1e3 at most '
                              f'{LINEAR_SLOPE_MAX})',
                    'measured': f'{slope:.2f}', 'met': slope <= LINEAR_SLOPE_MAX})
    for key, v in (_get(data, 'smoothness', 'verdict') or {}).items():
        if v.get('met') is None:
            out.append({'target': f'smoothness {key}: int |alpha|^2 <= best zero-omega peer',
                        'measured': 'no comparable peer or ours failed', 'met': None})
            continue
        out.append({'target': f'smoothness {key}: int |alpha|^2 <= best zero-omega peer '
                              f'({v["best_same_ends"]})',
                    'measured': f'{v["ratio_to_best_same_ends"]:.3f}x the best', 'met': v['met']})
    for spacing, v in (_get(data, 'real_motion', 'verdict') or {}).items():
        entry = v.get('mean_deg')
        if entry:
            gap = 100 * (entry['ours'] / entry['best_peer_value'] - 1)
            out.append({'target': f'real motion, keyframes every {spacing} s: mean error <= best '
                                  f'peer ({entry["best_peer"]})',
                        'measured': f'{entry["ours"]:.4f} deg vs {entry["best_peer_value"]:.4f} '
                                    f'({gap:+.2f}%)',
                        'met': entry['met']})
    return out


# --- Markdown ---------------------------------------------------------------------------------

def _f(value, digits=3):
    if value is None:
        return '-'
    if isinstance(value, str):
        return value
    if value == 0:
        return '0'
    if abs(value) >= 1e5 or abs(value) < 1e-3:
        return f'{value:.{digits - 1}e}'
    return f'{value:.{digits}g}'


def _ratio(value):
    if value is None:
        return '-'
    return f'{value:.1f}x' if value >= 0.95 else f'{value:.2g}x'


def _table(header, rows):
    lines = ['| ' + ' | '.join(h.replace('|', '\\|') for h in header) + ' |',
             '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(str(c).replace('|', '\\|') for c in row) + ' |' for row in rows]
    return '\n'.join(lines) + '\n'


def _labels(data):
    return {m['key']: m for m in data.get('methods', [])}


def _speed(data, methods):
    s = data['speed']
    out = ['## 1. Speed\n']
    st = s['settings']
    out.append(f'Repeats {st["repeats"]} (medians; fewer at sizes where one run exceeds 0.5 s), '
               f'methods timed round-robin in one process; ratios are per repeat against scipy '
               f'RotationSpline, then the median ("x faster": >1 means faster than '
               f'RotationSpline). A method is not built at N when its predicted time for one '
               f'build exceeds {st["build_budget_s"]:g} s.\n')
    for name, title in (('build_walk', 'Build time, smooth random walk (ms)'),
                        ('build_uniform', 'Build time, uniformly random rotations (ms)')):
        block = s[name]
        keys = list(block['times'])
        sizes = sorted({int(n) for k in keys for n in block['times'][k]})
        header = ['N'] + [methods[k]['label'] for k in keys]
        rows = []
        for n in sizes:
            row = [f'{n:g}']
            for k in keys:
                r = _get(block, 'times', k, n) or {}
                if r.get('median_s') is None:
                    row.append('skipped' if 'skipped' in (r.get('note') or '') else
                               ('failed' if r else '-'))
                    continue
                cell = _f(r['median_s'] * 1e3)
                if r.get('ratio_vs_scipy') is not None and k != REFERENCE:
                    cell += f' ({_ratio(r["ratio_vs_scipy"])})'
                row.append(cell)
            rows.append(row)
        rows.append(['slope, all N'] + [_f(_get(block, 'slopes', k, 'all_n'), 2) for k in keys])
        rows.append(['slope, N >= 1e3'] + [_f(_get(block, 'slopes', k, 'n_ge_1000'), 2)
                                           for k in keys])
        out.append(f'### {title}\n')
        out.append('In parentheses: how many times faster than RotationSpline, median of the '
                   'per-repeat ratios. Slope: least-squares fit of log(time) on log(N) '
                   '(1 = linear).\n')
        out.append(_table(header, rows))
        notes = sorted({f'{methods[k]["label"]} at N={n}: {r["note"]}'
                        for k in keys for n, r in block['times'][k].items()
                        if r.get('note') and r.get('median_s') is None})
        if notes:
            out.append('\n'.join(f'- {n}' for n in notes) + '\n')
        out.append('![build time](build_time.png)\n' if name == 'build_walk' else '')
    for n, per in s['throughput'].items():
        out.append(f'### Sampling throughput, {n} waypoints (samples/s)\n')
        out.append('"q": orientations only. "q, omega, alpha": orientation with angular velocity '
                   'and acceleration from the method\'s own derivatives (fixed frame). Per-sample '
                   f'APIs are timed on {st["samples_per_sample_api"]} samples, vectorised ones on '
                   f'{st["samples_vectorised"]}.\n')
        keys = list(dict.fromkeys(list(per.get('q', {})) + list(per.get('kinematics', {}))))
        rows = []
        for k in keys:
            row = [methods[k]['label']]
            for mode in ('q', 'kinematics'):
                r = _get(per, mode, k)
                row.append('-' if not r else _f(r['samples_per_s']))
                row.append('-' if not r or r.get('ratio_vs_scipy') is None
                           else f'{r["ratio_vs_scipy"]:.2f}x')
            rows.append(row)
        out.append(_table(['method', 'q', 'vs RotationSpline', 'q, omega, alpha',
                           'vs RotationSpline'], rows))
        if per.get('errors'):
            out.append('\n'.join(f'- {k}: {v}' for k, v in per['errors'].items()) + '\n')
    out.append('![throughput](throughput.png)\n')
    p = s['pose']
    out.append('### Full pose (position, velocity, acceleration, q, omega, alpha)\n')
    out.append('Ours: `validate_request` + `build_trajectory` (spline position and orientation) '
               'and `PoseTrajectory.sample`. scipy: RotationSpline + clamped CubicSpline, values '
               'and two derivatives of each.\n')
    rows = []
    for n in p['build']:
        b, t = p['build'][n], p['throughput'][n]
        rows.append([n, _f(b['ours']['median_s'] * 1e3), _f(b[REFERENCE]['median_s'] * 1e3),
                     f'{b["ours"]["ratio_vs_scipy"]:.1f}x', _f(t['ours']['samples_per_s']),
                     _f(t[REFERENCE]['samples_per_s']), f'{t["ours"]["ratio_vs_scipy"]:.2f}x'])
    out.append(_table(['waypoints', 'build ours (ms)', 'build scipy (ms)', 'ratio',
                       'samples/s ours', 'samples/s scipy', 'ratio'], rows))
    return out


_SMOOTH_COLUMNS = [('waypoint_error', 'waypoint err (rad)'), ('max_omega', 'max |w|'),
                   ('max_alpha', 'max |a|'), ('int_alpha2', 'int |a|^2 dt'),
                   ('max_step', 'max step (rad)'),
                   ('omega_jump', 'max w jump'), ('omega_start', '|w| start'),
                   ('omega_end', '|w| end'), ('alpha_start', '|a| start'),
                   ('alpha_end', '|a| end')]


def _groups(methods):
    ends = list(dict.fromkeys(v['ends'] for v in methods.values()))
    return '; '.join(f'**{e}**: ' + ', '.join(x['label'] for x in methods.values()
                                              if x['ends'] == e and x['available'])
                     for e in ends)


def _smoothness(data, methods):
    s = data['smoothness']
    out = ['## 2. Smoothness\n',
           'All figures from the sampled orientations only: omega and alpha by central '
           'differences of R(t) at 1 kHz (fixed frame), one-sided second-order differences at '
           'the ends and on each side of every interior knot ("w jump"). Units: rad, rad/s, '
           'rad/s^2, rad^2/s^3. For piecewise slerp the integral is dominated by the omega jumps '
           '(it is infinite in the limit; at 1 kHz it grows as 1/h). "own vs fd": largest '
           'difference between the method\'s own omega (alpha) and these differences, relative '
           'to the largest |omega| (|alpha|), away from knots. "max step": the largest rotation '
           'between consecutive 1 ms samples (about max |omega| / 1000 for a continuous '
           'motion; much more means the orientation jumps, which the differences of R cannot '
           'show for a jump of 180 degrees).\n',
           'End conditions (compare like with like): ' + _groups(methods) + '.\n']
    verdict = s['verdict']
    for meta in s['sets']:
        key = meta['key']
        rows_in = s['results'][key]
        out.append(f'### {meta["name"]} ({meta["n"]} waypoints)\n')
        out.append(f'{meta["source"]}.\n')
        rows = []
        for k, r in rows_in.items():
            if k == 'ours_fallback':
                for bound, fr in r.items():
                    label = f'QuaternionSpline(min_norm={bound})'
                    rows.append(_smooth_row(label, 'zero omega', fr))
                continue
            rows.append(_smooth_row(methods[k]['label'], methods[k]['ends'], r))
        out.append(_table(['method', 'ends'] + [c[1] for c in _SMOOTH_COLUMNS]
                          + ['own vs fd w / a'], rows))
        v = verdict.get(key, {})
        if v.get('best_same_ends'):
            out.append(f'Ours / best zero-omega peer ({methods[v["best_same_ends"]]["label"]}): '
                       f'{v["ratio_to_best_same_ends"]:.3f} '
                       f'({"met" if v["met"] else "MISSED"}). Best of all methods: '
                       f'{methods[v["best_any"]]["label"]} ({_f(v["best_any_int_alpha2"])}).\n')
        ours = rows_in.get('ours', {})
        if 'min_raw_norm' in ours:
            out.append(f'Our raw spline norm falls to {ours["min_raw_norm"]:.3f} '
                       '(min_norm 0.1).\n')
        for k, r in rows_in.items():
            if k != 'ours_fallback' and 'error' in r:
                out.append(f'- {methods[k]["label"]}: {r["error"]}\n')
    pert = s.get('drake14561_perturbation', {})
    if pert:
        out.append('### Drake issue 14561: response to a 1e-16 change of q2\n')
        out.append('Largest movement of the output (as 4-vectors, sign-insensitive) over 1001 '
                   'samples when w of q2 moves by 1e-16; rounding-level is about 1e-15.\n')
        out.append(_table(['method', 'max |q - q\'|'],
                          [[methods[k]['label'], _f(v)] for k, v in pert.items()]))
    return out


def _smooth_row(label, ends, r):
    if 'error' in r:
        return [label, ends, 'refused: ' + r['error'][:90]] + [''] * (len(_SMOOTH_COLUMNS))
    own = r.get('own_derivatives_vs_fd')
    own_text = '-' if not own else f'{own["omega_relative"]:.1e} / {own["alpha_relative"]:.1e}'
    return [label, ends] + [_f(r.get(c)) for c, _ in _SMOOTH_COLUMNS] + [own_text]


def _real_motion(data, methods):
    r = data['real_motion']
    out = ['## 3. Real motion: TUM RGB-D fr1/xyz ground truth\n']
    if 'error' in r:
        return out + [r['error'] + '\n']
    out.append(f'`{Path(r["file"]).name}`: {r["samples"]} samples over {r["duration_s"]:.2f} s '
               f'({r["sign_flips_in_file"]} sign flips between consecutive samples). Keyframes: '
               'the sample nearest each multiple of the spacing; reference: every other sample '
               'between the first and last keyframe. Angular error in degrees; "interior" '
               'leaves out the first and last keyframe interval, where the end conditions '
               'matter (the camera never stops; our spline starts and ends at rest).\n')
    for spacing, block in r['spacings'].items():
        out.append(f'### Keyframes every {spacing} s ({block["keyframes"]} keyframes, '
                   f'{block["reference_samples"]} reference samples)\n')
        rows = []
        for k, v in block['methods'].items():
            label = (methods[k]['label'] if k in methods else
                     'QuaternionSpline, end omegas from the end keyframes (information)')
            if 'error' in v:
                rows.append([label, 'failed: ' + v['error'][:80], '', '', ''])
            else:
                rows.append([label, _f(v['mean_deg'], 4), _f(v['rms_deg'], 4),
                             _f(v['max_deg'], 4), _f(v['mean_interior_deg'], 4)])
        out.append(_table(['method', 'mean', 'RMS', 'max', 'mean, interior'], rows))
    return out


def markdown(data):
    """Render the whole report as Markdown."""
    methods = _labels(data)
    m = data['machine']
    v = data['versions']
    out = ['# Benchmark results\n',
           f'Generated by `python -m bench.run{" --quick" if data["quick"] else ""}` on '
           f'{data["started"]} in {data["seconds"]:.0f} s. How to reproduce and what each number '
           'means: [bench/README.md](../README.md). Every figure is also in '
           '[latest.json](latest.json).\n',
           f'Machine: {m.get("cpu")}, {m.get("cores")} cores, Python {m.get("python")}, '
           f'{m.get("platform")}. OPENBLAS_CORETYPE = '
           f'{m["openblas_env"].get("OPENBLAS_CORETYPE")!r} (left as found). Versions: '
           + ', '.join(f'{k} {x}' for k, x in v.items() if x) + '.\n']
    down = [(k, p['reason']) for k, p in data['packages'].items() if not p['available']]
    if down:
        out.append('Unavailable peers (not measured): ' + '; '.join(f'**{k}**: {r}'
                                                                    for k, r in down) + '.\n')
    out.append('## Methods\n')
    out.append(_table(['key', 'method', 'end conditions', 'continuity', 'own omega/alpha',
                       'notes'],
                      [[x['key'], x['label'], x['ends'], x['continuity'],
                        'yes' if x['own_derivatives'] else 'no',
                        '; '.join(x['notes']) or ('' if x['available'] else x['reason'])]
                       for x in methods.values()]))
    checks = targets(data)
    if checks:
        out.append('## Targets (issue 5)\n')
        out.append(_table(['target', 'measured', 'met'],
                          [[c['target'], c['measured'],
                            {True: 'yes', False: '**no**', None: '-'}[c['met']]]
                           for c in checks]))
        out.append('Why a target is missed and what it would take: [bench/README.md, "Where '
                   'the targets are missed"](../README.md#where-the-targets-are-missed-and-why).'
                   '\n')
    if 'speed' in data:
        out += _speed(data, methods)
    if 'smoothness' in data:
        out += _smoothness(data, methods)
    if 'real_motion' in data:
        out += _real_motion(data, methods)
    out.append('## 4. The node\n')
    out.append('Rate accuracy, replan latency and recording cost of `planner_node` are measured '
               'by `bench/bench_node.py` and reported in [node.md](node.md) (this harness does '
               'not start ROS).\n')
    return '\n'.join(out)


# --- plots --------------------------------------------------------------------------------------

def plots(data, out):
    """build_time.png and throughput.png; returns the paths written."""
    os.environ.setdefault('MPLBACKEND', 'Agg')
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    methods = _labels(data)
    written = []
    if 'speed' not in data:
        return written
    block = data['speed']['build_walk']
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for k, rows in block['times'].items():
        pts = sorted((int(n), r['median_s']) for n, r in rows.items() if r.get('median_s'))
        if not pts:
            continue
        slope = _get(block, 'slopes', k, 'n_ge_1000') or _get(block, 'slopes', k, 'all_n')
        ax.loglog([p[0] for p in pts], [p[1] for p in pts], 'o-',
                  lw=2.5 if k == 'ours' else 1.2,
                  label=f'{methods[k]["label"]} (slope {_f(slope, 2)})')
    ax.set_xlabel('waypoints N')
    ax.set_ylabel('build time (s), median')
    ax.set_title('Build time against N (smooth random walk); slope fitted for N >= 1e3')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / 'build_time.png'
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)

    per = _get(data, 'speed', 'throughput', 100) or {}
    keys = list(dict.fromkeys(list(per.get('q', {})) + list(per.get('kinematics', {}))))
    if keys:
        fig, ax = plt.subplots(figsize=(9, 5))
        width = 0.4
        for i, mode in enumerate(('q', 'kinematics')):
            values = [(_get(per, mode, k, 'samples_per_s') or 0) for k in keys]
            ax.bar([j + (i - 0.5) * width for j in range(len(keys))], values, width,
                   label='q only' if mode == 'q' else 'q, omega, alpha')
        ax.set_yscale('log')
        ax.set_xticks(range(len(keys)))
        ax.set_xticklabels([methods[k]['label'].replace('LogQuaternionInterpolation', 'LQI')
                            .replace(', zero end velocity', ' (zero ends)') for k in keys],
                           fontsize=7, rotation=25, ha='right')
        ax.set_ylabel('samples per second')
        ax.set_title('Sampling throughput, 100 waypoints')
        ax.grid(True, axis='y', which='both', alpha=0.3)
        ax.legend()
        fig.tight_layout()
        path = out / 'throughput.png'
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def headline(data):
    """Render the headline figures (for bench/README.md) as Markdown bullets."""
    lines = []
    walk = _get(data, 'speed', 'build_walk', 'times') or {}
    for n in (10000, 100000):
        ours, ref = _get(walk, 'ours', n), _get(walk, REFERENCE, n)
        if ours and ref and ours.get('ratio_vs_scipy'):
            lines.append(f'- Build from {n:,} waypoints: {ours["median_s"] * 1e3:.3g} ms against '
                         f'RotationSpline\'s {ref["median_s"] * 1e3:.3g} ms: '
                         f'**{ours["ratio_vs_scipy"]:.1f}x faster**'
                         + (' (target 30x).' if n == TARGET_BUILD_N else '.'))
    slope = _get(data, 'speed', 'build_walk', 'slopes')
    if slope:
        lines.append(f'- Growth with N (fitted log-log slope, N >= 1e3): ours '
                     f'{_f(_get(slope, "ours", "n_ge_1000"), 2)}, RotationSpline '
                     f'{_f(_get(slope, REFERENCE, "n_ge_1000"), 2)} (1 = linear).')
    kin = _get(data, 'speed', 'throughput', 100, 'kinematics') or {}
    if 'ours' in kin and REFERENCE in kin:
        lines.append(f'- Sampling q, omega, alpha: {kin["ours"]["samples_per_s"]:.3g} samples/s '
                     f'against {kin[REFERENCE]["samples_per_s"]:.3g}: '
                     f'**{kin["ours"]["ratio_vs_scipy"]:.1f}x** (target 10x).')
    pose = _get(data, 'speed', 'pose', 'throughput', 100)
    if pose:
        lines.append(f'- Full pose (p, v, a, q, omega, alpha): '
                     f'**{pose["ours"]["ratio_vs_scipy"]:.1f}x** RotationSpline + CubicSpline.')
    verdicts = _get(data, 'smoothness', 'verdict') or {}
    if verdicts:
        met = [k for k, v in verdicts.items() if v.get('met')]
        missed = [f'{k} ({v["ratio_to_best_same_ends"]:.3f}x)' for k, v in verdicts.items()
                  if v.get('met') is False]
        lines.append(f'- Smoothness (int |alpha|^2 against the best zero-end-velocity peer): at '
                     f'or below it on {len(met)} of {len(verdicts)} sets'
                     + (f'; above on {", ".join(missed)}.' if missed else '.'))
    for spacing, v in (_get(data, 'real_motion', 'verdict') or {}).items():
        e = v.get('mean_deg')
        if e:
            lines.append(f'- Real motion, keyframes every {spacing} s: mean error '
                         f'{e["ours"]:.3f} deg, best peer {e["best_peer_value"]:.3f} deg '
                         f'({e["best_peer"]}).')
    if lines:
        lines.append(f'\nFrom the run of {data["started"]} (core '
                     f'{data["versions"].get("orientation_planner_commit")}); see '
                     '[results/latest.md](results/latest.md) for every figure.')
    return '\n'.join(lines)


def update_readme(data, readme):
    """Replace the headline block of bench/README.md with this run's figures."""
    text = readme.read_text(encoding='utf-8')
    start, end = '<!-- headline:start -->', '<!-- headline:end -->'
    if start not in text or end not in text:
        return False
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    readme.write_text(f'{head}{start}\n{headline(data)}\n{end}{tail}', encoding='utf-8')
    return True


def write(data, out):
    """Write latest.json, latest.md and the plots into ``out``; returns the paths."""
    data = dict(data)
    data['targets'] = targets(data)
    written = plots(data, out)
    text = json.dumps(_clean(data), indent=1, sort_keys=False)
    for name, content in (('latest.json', text), ('latest.md', markdown(data))):
        path = out / name
        tmp = path.with_suffix(path.suffix + '.tmp')
        tmp.write_text(content + '\n', encoding='utf-8')
        tmp.replace(path)
        written.append(path)
    return written
