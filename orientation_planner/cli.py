"""
The ``orientation-planner`` command: plan offline, and work with the node and its logs.

Each verb is a function ``_<verb>(args) -> exit status`` registered in ``_parser``. Bad input
exits with status 2 and one line naming the problem; nothing raises a traceback at a user.
"""

import argparse
import csv
import math
import sys

import numpy as np

from .ros.environment import ensure_ament_prefix
from .errors import PlanningError
from .core import quaternion as quat
from .core.trajectory import Peaks, PoseTrajectory, TrajectorySample
from .core.waypoints import build_trajectory, load_waypoint_file

#: The fixed-frame vectors of a sample, by column name: v, omega (w), a, alpha.
_VECTOR_COLUMNS = ('vx', 'vy', 'vz', 'wx', 'wy', 'wz', 'ax', 'ay', 'az',
                   'alpha_x', 'alpha_y', 'alpha_z')
#: The CSV columns of ``plan`` (README, design.md): w = omega, fixed frame; then the same
#: vectors in body axes (R(q)^T times them: what twist_frame body publishes), named ``*_body``.
CSV_COLUMNS = ('t', 'px', 'py', 'pz', 'qw', 'qx', 'qy', 'qz', *_VECTOR_COLUMNS,
               *(f'{name}_body' for name in _VECTOR_COLUMNS))


#: Most samples ``plan`` and ``plot`` take of a plan (about 0.4 GB of memory a million).
MAX_SAMPLES = 2_000_000
#: Rows of a CSV formatted at a time.
CSV_BLOCK = 10_000


def write_csv(sample, path):
    """Write a TrajectorySample as CSV with CSV_COLUMNS, one row a sample."""
    vectors = (sample.v, sample.omega, sample.a, sample.alpha)
    inverse = quat.conjugate(sample.q)
    table = np.column_stack([sample.t, sample.p, sample.q, *vectors,
                             *(quat.rotate(inverse, vector) for vector in vectors)])
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream)
        writer.writerow(CSV_COLUMNS)
        for first in range(0, len(table), CSV_BLOCK):
            writer.writerows([repr(x) for x in row]
                             for row in table[first:first + CSV_BLOCK].tolist())


def sample_at_rate(trajectory: PoseTrajectory, rate: float) -> TrajectorySample:
    """Sample every 1 / rate s (trajectory.sample_uniform); PlanningError past MAX_SAMPLES."""
    count = trajectory.duration * rate + 1
    if not count <= MAX_SAMPLES:
        raise PlanningError(f'--rate {rate:g}: {count:.3g} samples over the plan\'s '
                            f'{trajectory.duration:g} s, more than the {MAX_SAMPLES:g} allowed '
                            f'(at most {(MAX_SAMPLES - 1) / trajectory.duration:.4g} Hz for this '
                            'plan)')
    return trajectory.sample_uniform(rate)


def sample_peaks(trajectory: PoseTrajectory, sample: TrajectorySample) -> Peaks:
    """Return the trajectory's peaks, or the sample's where it reaches higher (never below)."""
    peaks = trajectory.peaks
    if not len(sample):
        return peaks
    speed = np.linalg.norm(sample.omega, axis=1)
    k = int(np.argmax(speed))
    faster = speed[k] > peaks.angular_velocity
    return Peaks(float(speed[k]) if faster else peaks.angular_velocity,
                 *(max(peak, float(np.linalg.norm(values, axis=1).max())) for peak, values in (
                     (peaks.angular_acceleration, sample.alpha),
                     (peaks.linear_velocity, sample.v), (peaks.linear_acceleration, sample.a))),
                 float(sample.t[k]) if faster else peaks.angular_velocity_time)


def summary_lines(trajectory: PoseTrajectory, sample: TrajectorySample) -> list[str]:
    """Human-readable figures of a plan: duration, samples, peaks and where |omega| peaks."""
    peaks = sample_peaks(trajectory, sample)
    lines = [f'duration        {trajectory.duration:.6g} s'
             + (f' (time scale {trajectory.time_scale:.4g} to meet the limits)'
                if trajectory.time_scale != 1.0 else ''),
             f'samples         {len(sample)}',
             f'max |omega|     {peaks.angular_velocity:.6g} rad/s at t = '
             f'{peaks.angular_velocity_time:.4g} s',
             f'max |alpha|     {peaks.angular_acceleration:.6g} rad/s^2',
             f'max |v|         {peaks.linear_velocity:.6g} m/s',
             f'max |a|         {peaks.linear_acceleration:.6g} m/s^2']
    min_norm = getattr(trajectory.orientation, 'min_raw_norm', None)
    if min_norm is not None:
        lines.append(f'min raw norm    {min_norm:.6g} (spline before normalisation)')
    return lines


def _plan(args):
    if not args.output.endswith(('.csv', '.mcap')):
        raise PlanningError(f'-o {args.output}: the output must end in .csv or .mcap')
    if args.plot:
        from .plotting import check_figure_path
        check_figure_path(args.plot)
    request = load_waypoint_file(args.file)
    for warning in request.warnings:
        print(f'warning: {warning}', file=sys.stderr)
    trajectory = build_trajectory(request)
    sample = sample_at_rate(trajectory, args.rate)
    if args.output.endswith('.csv'):
        write_csv(sample, args.output)
    else:
        from .ros.offline_log import write_plan_mcap
        write_plan_mcap(args.output, args.file, request, trajectory, sample)
    print(f'wrote {args.output}')
    if args.plot:
        from .plotting import plot_sample
        plot_sample(sample, args.plot, title=args.file, knot_times=trajectory.knot_times,
                    knot_quats=request.orientations)
        print(f'wrote {args.plot}')
    print('\n'.join(summary_lines(trajectory, sample)))
    return 0


def _info(args):
    from .bag.reader import LogFiles
    from .bag.summary import log_summary_lines
    from .ros.log_messages import decode
    print('\n'.join(log_summary_lines(LogFiles(args.log), decode)))
    return 0


def _verify(args):
    from .verification import CannotVerify, verify_log
    try:
        report = verify_log(args.log)
    except CannotVerify as error:
        print(f'cannot verify: {error}', file=sys.stderr)
        return 3
    print('\n'.join(report.lines))
    worst = report.worst
    if worst > args.tolerance:
        print(f'FAILED: deviation {worst:.3g} above the tolerance {args.tolerance:g}')
        return 1
    print(f'ok: within {args.tolerance:g}')
    return 0


def _replay(args):
    from .ros.replay import replay
    replay(args.log, rate=args.rate, loop=args.loop, topics=args.topics, remaps=args.remap,
           start=args.start, end=args.end, delay=args.delay)
    return 0


def _plot(args):
    from .plotting import check_figure_path, plot_sample
    check_figure_path(args.output)
    if args.source.endswith(('.yaml', '.yml')):
        request = load_waypoint_file(args.source)
        trajectory = build_trajectory(request)
        sample = sample_at_rate(trajectory, args.rate)
        plot_sample(sample, args.output, title=args.source, knot_times=trajectory.knot_times,
                    knot_quats=request.orientations)
    else:
        from .bag.reader import read_log
        from .ros.log_messages import logged_sample
        log = read_log(args.source)
        plot_sample(logged_sample(log), args.output,
                    title=args.source + (' (truncated)' if log.truncated else ''))
    print(f'wrote {args.output}')
    return 0


def _send(args):
    from .ros.delivery import check_topic_name
    check_topic_name(args.topic, '--topic')           # before rclpy starts a node
    request = load_waypoint_file(args.file, require_positions=False)
    for warning in request.warnings:
        print(f'warning: {warning}', file=sys.stderr)
    from .ros.send import send_waypoint_file, unsent
    parts = unsent(request, args.topic)
    if parts:
        print(f'note: the node plans with its own parameters; not sent from {args.file}: '
              f'{"; ".join(parts)}', file=sys.stderr)
    try:
        count = send_waypoint_file(request, args.topic, args.timeout)
    except TimeoutError as error:
        print(f'error: {error}', file=sys.stderr)
        return 1
    print(f'sent {count} waypoints on {args.topic}')
    return 0


def _repair(args):
    from .bag.repair import repair_log
    report = repair_log(args.log, backup=not args.no_backup)
    print('\n'.join(report.lines))
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse, with a bad argument reported in one line (and exit status 2)."""

    def error(self, message):
        """Print ``prog: error: message`` and exit with status 2."""
        self.exit(2, f'{self.prog}: error: {message} (see {self.prog} --help)\n')


def _number(low, low_included=False):
    """Make an argparse type: a finite float above ``low`` (or from ``low``, ``low_included``)."""
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and (low <= value if low_included else low < value)):
            raise argparse.ArgumentTypeError(
                f'{text!r}: must be a number {">=" if low_included else ">"} {low:g}')
        return value
    return parse


_POSITIVE = _number(0.0)
_NON_NEGATIVE = _number(0.0, low_included=True)


def _parser():
    parser = _Parser(prog='orientation-planner', description=__doc__.split('\n')[0])
    verbs = parser.add_subparsers(dest='verb', required=True, metavar='VERB')
    plan = verbs.add_parser('plan', help='plan a waypoint file offline')
    plan.add_argument('file', help='waypoint file (YAML)')
    plan.add_argument('-o', '--output', required=True,
                      help='OUT.csv, or OUT.mcap (the node\'s topics, for Foxglove and replay)')
    plan.add_argument('--rate', type=_POSITIVE, default=100.0,
                      help=f'samples per second (100; at most {MAX_SAMPLES:g} samples in all)')
    plan.add_argument('--plot', metavar='PNG', help="also write the paper's figures (a format "
                      'matplotlib writes: .png, .pdf, .svg, ...)')
    plan.set_defaults(run=_plan)
    send = verbs.add_parser('send', help='publish a waypoint file to a running planner_node')
    send.add_argument('file', help='waypoint file (YAML)')
    send.add_argument('--topic', default='waypoint_path',
                      help='waypoint_path (a Path with the file\'s knot times; the default), '
                      'waypoint_trajectory (a MultiDOFJointTrajectory with them) or waypoints '
                      '(a PoseArray: the node times it)')
    send.add_argument('--timeout', type=_NON_NEGATIVE, default=10.0,
                      help='s to wait for the node to subscribe (10)')
    send.set_defaults(run=_send)
    info = verbs.add_parser('info', help='topics, counts, rates and plan figures of a log')
    info.add_argument('log', help='bag directory or .mcap file')
    info.set_defaults(run=_info)
    verify = verbs.add_parser('verify', help='plan a log\'s waypoints again and compare with its '
                              'recorded poses, twists and accels')
    verify.add_argument('log', help='bag directory or .mcap file')
    verify.add_argument('--tolerance', type=_NON_NEGATIVE, default=1e-6,
                        help='largest deviation accepted, m and rad (and per s, s^2: twist, '
                        'accel) (1e-6)')
    verify.set_defaults(run=_verify)
    plot = verbs.add_parser('plot', help="the paper's figures of a log or a waypoint file")
    plot.add_argument('source', metavar='LOG|FILE.yaml', help='log, or waypoint file to plan')
    plot.add_argument('-o', '--output', required=True, metavar='PNG')
    plot.add_argument('--rate', type=_POSITIVE, default=100.0,
                      help='samples per second when planning a file (100)')
    plot.set_defaults(run=_plot)
    replay = verbs.add_parser('replay', help='republish a log with its original timing')
    replay.add_argument('log', help='bag directory or .mcap file')
    replay.add_argument('--rate', type=_POSITIVE, default=1.0, help='speed factor (1)')
    replay.add_argument('--loop', action='store_true', help='start again at the end')
    replay.add_argument('--topics', nargs='+', metavar='TOPIC', help='only these topics')
    replay.add_argument('--remap', action='append', metavar='FROM:=TO', help='rename a topic')
    replay.add_argument('--start', type=_NON_NEGATIVE, default=0.0,
                        help='s into the log to start at')
    replay.add_argument('--end', type=_NON_NEGATIVE, help='s into the log to stop at')
    replay.add_argument('--delay', type=_NON_NEGATIVE, default=1.0,
                        help='s to wait at most for subscribers before the first message (1)')
    replay.set_defaults(run=_replay)
    repair = verbs.add_parser('repair', help='make a crashed or cut bag whole (summary, footer, '
                              'metadata.yaml) and report what was recovered and lost')
    repair.add_argument('log', help='bag directory or .mcap file')
    repair.add_argument('--no-backup', action='store_true',
                        help='do not keep a rewritten file\'s original as <name>.mcap.orig')
    repair.set_defaults(run=_repair)
    return parser


def main(argv=None):
    """Entry point of ``orientation-planner``; returns the exit status."""
    ensure_ament_prefix()
    args = _parser().parse_args(argv)
    try:
        return args.run(args)
    except PlanningError as error:
        print(f'error: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except OSError as error:
        print(f'error: {error}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
