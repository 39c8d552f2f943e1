"""``make demo``: plan the paper's helix simulation, write CSV and figures, print a summary."""

from pathlib import Path
import sys

from .cli import summary_lines, write_csv
from .plotting import plot_sample
from .waypoints import build_trajectory, load_waypoint_file

REPOSITORY = Path(__file__).resolve().parent.parent
DEMO_FILE = REPOSITORY / 'config' / 'paper_helix.yaml'
OUTPUT = Path('demo_output')
RATE_HZ = 100.0


def main():
    """Run the offline demo; returns the exit status."""
    request = load_waypoint_file(DEMO_FILE)
    trajectory = build_trajectory(request)
    sample = trajectory.sample_uniform(RATE_HZ)
    OUTPUT.mkdir(exist_ok=True)
    csv_path, png_path = OUTPUT / 'paper_helix.csv', OUTPUT / 'paper_helix.png'
    write_csv(sample, csv_path)
    plot_sample(sample, png_path, title="The paper's second simulation (helix)",
                knot_times=trajectory.knot_times, knot_quats=request.orientations)
    print(f'planned {DEMO_FILE.relative_to(REPOSITORY)} at {RATE_HZ:g} Hz')
    print(f'csv             {csv_path.resolve()}')
    print(f'figures         {png_path.resolve()}')
    print('\n'.join(summary_lines(trajectory, sample)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
