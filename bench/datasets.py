"""
The benchmark's inputs: the smoothness sets of issue 5, random inputs of size N, the TUM file.

Every quaternion here is (w, x, y, z) and every random draw comes from a fixed seed.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

SEED = 20240513
TUM_FILE = Path(__file__).resolve().parents[2] / 'shared' / 'data' / 'tum_fr1_xyz_groundtruth.txt'


@dataclass
class WaypointSet:
    """Timed orientations: name, times (n,) s, quats (n, 4) wxyz, and where they come from."""

    key: str
    name: str
    times: np.ndarray
    quats: np.ndarray
    source: str


def _unit(q):
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def smoothness_sets():
    """Return the sets of issue 5, item 2, in its order."""
    from scipy.spatial.transform import Rotation
    sets = [
        WaypointSet('paper_helix', "paper's second simulation (helix)",
                    np.array([0.0, 0.5, 1.0, 1.5, 2.0]),
                    _unit([[0.7071, 0, 0.6124, -0.3536], [0.8457, -0.0363, 0.3141, -0.4300],
                           [0.9808, 0, 0.1951, 0], [0.8140, 0.2614, -0.0700, 0.5139],
                           [0.4305, 0.5610, 0.0923, 0.7011]]),
                    'seed paper, section 4: xi_k at 0, 0.5, 1, 1.5, 2 s'),
        WaypointSet('pu2020', 'Pu et al. 2020', np.array([0.0, 1.0, 2.0, 3.0]),
                    _unit([[0.866, 0, 0, 0.5], [0.924, 0, 0.383, 0], [0.707, 0.707, 0, 0],
                           [0.707, 0.211, 0.422, 0.527]]),
                    'four quaternions at 0, 1, 2, 3 s'),
        WaypointSet('scipy_doc', 'scipy RotationSpline docstring', np.array([0.0, 10, 20, 40]),
                    Rotation.from_euler('XYZ', [[-10, 20, 30], [0, 15, 40], [-30, 45, 30],
                                                [20, 45, 90]], degrees=True)
                    .as_quat(scalar_first=True),
                    "intrinsic XYZ Euler angles in degrees at 0, 10, 20, 40 s"),
        WaypointSet('sign_flip', 'sign-flip pair (dot = -0.98)', np.array([0.0, 1.0]),
                    _unit([[0.1046779, -0.7045626, 0.1234662, 0.6909343],
                           [0.0485966, 0.7107247, 0.031284, -0.7010921]]),
                    'read as wxyz, at 0 and 1 s; nearly one rotation with opposite signs'),
        WaypointSet('drake14561', 'Drake issue 14561 pair', np.array([0.0, 1.0]),
                    np.array([[1.0, 0, 0, 0], [-0.5, -0.5, 0.5, 0.5]]),
                    'wxyz at 0 and 1 s'),
        WaypointSet('drake14561_eps', 'Drake 14561 pair, q2 perturbed by 1e-16',
                    np.array([0.0, 1.0]),
                    np.array([[1.0, 0, 0, 0], [-0.5 + 1e-16, -0.5, 0.5, 0.5]]),
                    'w of q2 moved by 1e-16 (one or two ulps); the output may move by rounding '
                    'only'),
    ]
    rng = np.random.default_rng(SEED)
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.2, 1.0, 99))])
    quats = Rotation.random(100, rng=rng).as_quat(scalar_first=True)
    sets.append(WaypointSet('random100', '100 random rotations', times, quats,
                            f'Rotation.random(100), steps U(0.2, 1.0) s, seed {SEED}'))
    return sets


def random_walk(n, seed=SEED, step=0.3, dt=(0.2, 1.0)):
    """
    N waypoints of a smooth random motion: times (n,), quats (n, 4), positions (n, 3).

    Each step turns by a rotation vector of N(0, step^2) per axis (about 0.5 rad) and moves by
    N(0, 0.1^2) m per axis; times step by U(dt).
    """
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(seed + n)
    steps = rng.normal(scale=step, size=(n, 3))
    # Compose the steps: q_k = r_k ... r_1 q_0, with a log-depth prefix product.
    rotations = Rotation.from_rotvec(steps)
    quats = _prefix_product(rotations.as_quat(scalar_first=True))
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(*dt, n - 1))])
    positions = np.cumsum(rng.normal(scale=0.1, size=(n, 3)), axis=0)
    return times, quats, positions


def _prefix_product(q):
    """Cumulative Hamilton products q_k ... q_0 by doubling (log n vectorised steps)."""
    from orientation_planner.core.quaternion import multiply
    out = np.array(q, dtype=float)
    shift = 1
    while shift < len(out):
        out[shift:] = multiply(out[shift:], out[:-shift])
        shift *= 2
    return _unit(out)


def random_uniform(n, seed=SEED):
    """N uniformly random rotations at random increasing times (the worst case for the build)."""
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(seed + 7 * n)
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.2, 1.0, n - 1))])
    return times, Rotation.random(n, rng=rng).as_quat(scalar_first=True)


def load_tum(path=TUM_FILE):
    """
    Read a TUM RGB-D ground-truth file: 'timestamp tx ty tz qx qy qz qw' lines.

    Lines starting with '#' (the header and comments) and blank lines are skipped; the column
    order is taken from the '# timestamp ...' header line when there is one. Returns times (n,)
    s from the first sample, positions (n, 3) m and quaternions (n, 4) wxyz, normalised.
    """
    columns = ['timestamp', 'tx', 'ty', 'tz', 'qx', 'qy', 'qz', 'qw']
    rows = []
    with open(path, encoding='utf-8') as stream:
        for line in stream:
            text = line.strip()
            if not text:
                continue
            if text.startswith('#'):
                words = text[1:].split()
                if words and words[0] == 'timestamp' and set(columns) <= set(words):
                    columns = words
                continue
            rows.append([float(x) for x in text.replace(',', ' ').split()])
    data = np.array(rows)
    col = {name: i for i, name in enumerate(columns)}
    stamps = data[:, col['timestamp']]
    order = np.argsort(stamps, kind='stable')
    data, stamps = data[order], stamps[order]
    keep = np.concatenate([[True], np.diff(stamps) > 0])       # drop repeated stamps
    data, stamps = data[keep], stamps[keep]
    quats = _unit(data[:, [col['qw'], col['qx'], col['qy'], col['qz']]])
    positions = data[:, [col['tx'], col['ty'], col['tz']]]
    return stamps - stamps[0], positions, quats, float(stamps[0])
