"""
Real motion (issue 5, item 3): the TUM RGB-D fr1/xyz ground truth.

Keyframes every 0.25, 0.5 and 1 s (the ground-truth sample nearest each multiple of the
spacing) are the waypoints; every other ground-truth sample between the first and the last
keyframe is the reference. Per method: mean, RMS and max angular error (deg), and the mean
without the first and last keyframe interval ("interior": where the end conditions do not
matter; our spline starts and ends at rest, the camera does not).
"""

import time

import numpy as np

from . import datasets
from .metrics import angle_between

SPACINGS = (0.25, 0.5, 1.0)
#: The variant of our spline given end angular velocities (not a peer: information only).
ENDS_KEY = 'ours_end_omegas'


def end_omegas(times, quats):
    """
    Estimate omega (fixed frame) at both ends from the first and last two keyframes.

    omega_0 = rotation vector of q_1 q_0^* over t_1 - t_0, likewise at the end: what a user
    who knows the camera is moving would pass as start_omega and end_omega.
    """
    from orientation_planner.core import quaternion as quat
    first = quat.to_rotvec(quat.multiply(quats[1], quat.conjugate(quats[0])))
    last = quat.to_rotvec(quat.multiply(quats[-1], quat.conjugate(quats[-2])))
    return first / (times[1] - times[0]), last / (times[-1] - times[-2])


def _ours_with_end_omegas(times, quats):
    from orientation_planner import QuaternionSpline
    start, end = end_omegas(times, quats)
    spline = QuaternionSpline(times, quats, start_omega=start, end_omega=end)
    return lambda t: spline.evaluate(t)[0]


def keyframes(times, spacing):
    """Return the indices of the samples nearest to 0, spacing, 2 spacing, ... (increasing)."""
    targets = np.arange(0.0, times[-1] + 1e-9, spacing)
    index = np.clip(np.searchsorted(times, targets), 1, len(times) - 1)
    nearer_left = (targets - times[index - 1]) <= (times[index] - targets)
    index = np.where(nearer_left, index - 1, index)
    return np.unique(index)


def run(methods, quick, log, path=datasets.TUM_FILE):
    """Run the real-motion family; returns a JSON-friendly dict."""
    started = time.perf_counter()
    times, _, quats, stamp0 = datasets.load_tum(path)
    flips = int(np.sum(np.sum(quats[1:] * quats[:-1], axis=1) < 0))
    out = {'file': str(path), 'samples': int(len(times)), 'duration_s': float(times[-1]),
           'first_stamp': stamp0, 'sign_flips_in_file': flips, 'spacings': {}}
    for spacing in SPACINGS:
        keys = keyframes(times, spacing)
        reference = np.setdiff1d(np.arange(keys[0], keys[-1] + 1), keys)
        interior = reference[(times[reference] > times[keys[1]])
                             & (times[reference] < times[keys[-2]])]
        rows = {}
        builders = [(m.key, lambda t, q, m=m: m.build(t, q).q) for m in methods]
        if any(m.key == 'ours' for m in methods):
            builders.append((ENDS_KEY, _ours_with_end_omegas))
        for key, build in builders:
            try:
                q_of = build(times[keys], quats[keys])
                errors = np.degrees(angle_between(q_of(times[reference]), quats[reference]))
                inner = np.degrees(angle_between(q_of(times[interior]), quats[interior]))
            except Exception as error:    # noqa: BLE001
                rows[key] = {'error': f'{type(error).__name__}: {str(error)[:300]}'}
                continue
            rows[key] = {'mean_deg': float(errors.mean()),
                         'rms_deg': float(np.sqrt(np.mean(errors ** 2))),
                         'max_deg': float(errors.max()),
                         'mean_interior_deg': float(inner.mean())}
        out['spacings'][spacing] = {'keyframes': int(len(keys)),
                                    'reference_samples': int(len(reference)), 'methods': rows}
        log(f'  every {spacing:g} s ({len(keys)} keyframes): ' + ', '.join(
            f'{k} {"ERR" if "error" in r else format(r["mean_deg"], ".3g")}'
            for k, r in rows.items()))
    out['verdict'] = verdict(out, methods)
    out['seconds'] = time.perf_counter() - started
    return out


def verdict(out, methods):
    """Ours against the best peer (mean error, and max error), per spacing."""
    result = {}
    for spacing, block in out['spacings'].items():
        rows = block['methods']
        ours = rows.get('ours', {})
        peers = {k: r for k, r in rows.items() if not k.startswith('ours') and 'error' not in r}
        entry = {'ours_with_end_omegas': rows.get(ENDS_KEY)}
        for figure in ('mean_deg', 'max_deg', 'mean_interior_deg'):
            if not peers or figure not in ours:
                continue
            best = min(peers, key=lambda k: peers[k][figure])
            entry[figure] = {'ours': ours[figure], 'best_peer': best,
                             'best_peer_value': peers[best][figure],
                             'met': ours[figure] <= peers[best][figure] * (1 + 1e-9)}
        result[spacing] = entry
    return result
