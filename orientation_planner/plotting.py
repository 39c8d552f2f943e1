"""
The paper's figures from a trajectory sample.

One PNG with: the Euler parameters and their norm (Fig. 1, 6), their time derivatives (Fig. 2,
7), omega in the fixed frame (Fig. 3, 8), alpha, and the path in 3D with orientation frames
along it (Fig. 4, 5, 9).
"""

from pathlib import Path
import shutil

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from .core import quaternion as quat  # noqa: E402
from .errors import PlanningError  # noqa: E402

AXIS_COLOURS = ('tab:red', 'tab:green', 'tab:blue')
PARAMETER_LABELS = ('$\\eta$', '$\\varepsilon_1$', '$\\varepsilon_2$', '$\\varepsilon_3$')


def figure_formats() -> list[str]:
    """File name extensions matplotlib can write figures to here (pgf only with its TeX)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    formats = set(FigureCanvasAgg.get_supported_filetypes())
    if shutil.which(matplotlib.rcParams['pgf.texsystem']) is None:
        formats.discard('pgf')
    return sorted(formats)


def check_figure_path(path: str) -> None:
    """Raise PlanningError (one line) unless ``path`` ends in a format of figure_formats()."""
    extension = Path(path).suffix.lower().lstrip('.')
    formats = figure_formats()
    if extension not in formats:
        raise PlanningError(f'{path}: cannot write a figure in '
                            f'{"this format" if extension else "a file without an extension"}'
                            f'; use one of .{", .".join(formats)}')


def _frames(ax, positions, quats, count, length):
    """Draw ``count`` orientation frames (x red, y green, z blue) along the path."""
    picks = np.unique(np.linspace(0, len(positions) - 1, count).round().astype(int))
    axes = quat.to_matrix(quats[picks]) * length           # columns are the body axes
    for i, colour in enumerate(AXIS_COLOURS):
        ax.quiver(*positions[picks].T, *axes[:, :, i].T, color=colour, linewidth=1)


def plot_sample(sample, png_path, title='', knot_times=None, knot_quats=None, frames=12):
    """
    Write the paper's figures for a TrajectorySample to ``png_path``.

    ``knot_times`` (k,) and ``knot_quats`` (k, 4) mark the waypoints on the Euler-parameter plot
    (circles, as in Fig. 6). Returns the path written.
    """
    t, q = sample.t, sample.q
    q_dot = quat.rate_from_omega(q, sample.omega)          # eq. 10
    figure = plt.figure(figsize=(14, 9))
    figure.suptitle(title)
    panels = [figure.add_subplot(2, 3, i) for i in (1, 2, 4, 5)]
    if knot_times is not None:
        # Show each waypoint with the sign the trajectory took there (xi and -xi are one pose).
        nearest = np.clip(np.searchsorted(t, knot_times), 0, len(t) - 1)
        knots = np.asarray(knot_quats, dtype=float)
        knots = knots * np.where(np.sum(knots * q[nearest], axis=1) < 0, -1.0, 1.0)[:, None]
    for k in range(4):
        line, = panels[0].plot(t, q[:, k], label=PARAMETER_LABELS[k])
        panels[1].plot(t, q_dot[:, k], label='d' + PARAMETER_LABELS[k] + '/dt')
        if knot_times is not None:
            panels[0].plot(knot_times, knots[:, k], 'o', color=line.get_color())
    panels[0].plot(t, np.linalg.norm(q, axis=1), 'k--', label='norm')
    for i, name in enumerate('xyz'):
        panels[2].plot(t, sample.omega[:, i], label=f'$\\omega_{name}$', color=AXIS_COLOURS[i])
        panels[3].plot(t, sample.alpha[:, i], label=f'$\\alpha_{name}$', color=AXIS_COLOURS[i])
    panels[2].plot(t, np.linalg.norm(sample.omega, axis=1), 'k--', label='$|\\omega|$')
    for panel, heading, unit in zip(panels, ('Euler parameters', 'their derivatives',
                                             'angular velocity (fixed frame)',
                                             'angular acceleration (fixed frame)'),
                                    ('', '1/s', 'rad/s', 'rad/s$^2$')):
        panel.set_title(heading)
        panel.set_xlabel('t [s]')
        panel.set_ylabel(unit)
        panel.grid(True, alpha=0.3)
        panel.legend(fontsize=8, loc='best')
    path_axes = figure.add_subplot(1, 3, 3, projection='3d')
    path_axes.plot(*sample.p.T, 'k-', linewidth=1)
    extent = float(np.ptp(sample.p, axis=0).max()) or 1.0
    _frames(path_axes, sample.p, q, frames, 0.12 * extent)
    path_axes.set_title('path and orientation frames')
    path_axes.set_xlabel('x [m]')
    path_axes.set_ylabel('y [m]')
    path_axes.set_zlabel('z [m]')
    figure.tight_layout()
    figure.savefig(png_path, dpi=90)
    plt.close(figure)
    return png_path
