"""
Benchmark of planner_node at 1 kHz: tick regularity and replan latency, over real DDS.

The node runs as its own process (``python -m orientation_planner.ros.node``), as in a robot graph,
with this process subscribed to its ``pose`` and its tick thread under SCHED_FIFO
(the node's default ``tick_priority``, 50, or ``--tick-priority``; 0 for normal scheduling).
Three phases:

1. steady: a 99-s plan of 100 waypoints is served for ``--duration`` s (60 by default). Ticks
   missed (gaps in the stamps) and the period error |t_k+1 - t_k - 1/rate|, p50/p99/max, of
   three clocks: when the node handed each pose to DDS (its source timestamp, the node's own
   regularity), when DDS here received it, and when the callback here ran (all a Python
   subscriber sees); also stamp-to-publish delay and the node's CPU share.
2. replan: ``--replans`` 100-waypoint PoseArrays, 10 per second. Latency: from just before
   ``publish`` to the DDS receipt of the new plan's first pose (``replan: restart``, so that
   pose is recognisable: it is the new first waypoint, x = 1000 + i). Interleaved with them,
   the floor: the round trip of the same PoseArray to an echo process (a raw rclpy
   subscription that answers with a PoseStamped) and back, to its DDS receipt here. From the
   node's diagnostics (``plan_received``, ``planning_ms``): its planning, and its own part of
   the latency (receipt to the first new pose's DDS source time).
3. baseline: with the planner stopped, ``--baseline`` s of a bare rclpy timer process that
   publishes one PoseStamped per tick: the regularity that rclpy itself gives on this machine.

With ``--old DIR --all`` bench/bench_planning.py and bench/bench_storm.py run first (old and
new too) and node.md holds all three: the one command of the figures of issue 18.

Writes bench/results/node.json and node.md. Run from the repository root:
``.venv/bin/python bench/bench_node.py [--duration 60] [--replans 1000]``. With ``--old DIR`` (a
checkout of the old code, e.g. ``git worktree add /work/wt-old 6d9d6cd``) the node of that tree
and of this one run in turn, ``--rounds`` times each, and node.md begins with them side by side.
"""

import argparse
import json
import os
from pathlib import Path
import platform
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped
import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy

from bench.soak import ros_environment
from orientation_planner.core import quaternion as quat
from orientation_planner.core.config import DEFAULTS
from orientation_planner.ros import messages

REPOSITORY = Path(__file__).resolve().parent.parent
RESULTS = REPOSITORY / 'bench' / 'results'
NS = messages.NS
QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
WAYPOINTS = 100
MARK = 1000.0               # replan i starts at x = MARK + i
REPLANS = 1000              # a p99 of 1000 is the 10th largest (of 200, the 2nd: noisy)
TICK_PRIORITY = DEFAULTS['tick_priority']      # SCHED_FIFO of the tick thread, as started
#: Issue 14's tick targets and issue 18's replan latency target.
TARGETS = {'missed_ticks': 0, 'period_error_p99_ms': 0.25, 'replan_above_floor_p99_ms': 1.0}


def _waypoints(rng, first_x=None):
    """Make a smooth 100-waypoint PoseArray (1 m, 0.5 rad steps); waypoint 0 at x = first_x."""
    positions = np.cumsum(rng.normal(0.0, 0.3, (WAYPOINTS, 3)), axis=0)
    quats = quat.from_rotvec(np.cumsum(rng.normal(0.0, 0.3, (WAYPOINTS, 3)), axis=0))
    if first_x is not None:
        positions[0, 0] = first_x
    return messages.pose_array_message('', positions, quats)


def helper(kind, rate):
    """Run a helper process: ``echo`` (the floor) or ``ticker`` (the rclpy baseline)."""
    rclpy.init()
    node = rclpy.create_node(f'bench_{kind}', namespace=f'/bench_{kind}')
    answer = PoseStamped()
    if kind == 'echo':      # every PoseArray on ping is answered with a PoseStamped on pong
        pong = node.create_publisher(PoseStamped, 'pong', QOS)
        node.create_subscription(PoseArray, 'ping', lambda _: pong.publish(answer), QOS,
                                 raw=True)
    else:                   # a bare timer publishing one PoseStamped per tick
        pose = node.create_publisher(PoseStamped, 'pose', QOS)
        node.create_timer(1.0 / rate, lambda: pose.publish(answer))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


class Bench:
    """The measuring side: subscriptions with receive times, the inputs, the echo pings."""

    def __init__(self):
        """Create the node, its publishers and raw subscriptions."""
        self.node = rclpy.create_node('bench', namespace='/bench')
        self.poses = []                 # (callback ns, source ns, DDS receipt ns, CDR bytes)
        self.pongs = []                 # DDS receipt ns
        self.ticks = []                 # source ns of the baseline ticker
        self.plans = {}                 # the node's (received ns, planning ms), by plan_start
        self.node.create_subscription(PoseStamped, 'pose', self._on_pose, QOS, raw=True)
        self.node.create_subscription(
            PoseStamped, '/bench_ticker/pose',
            lambda _, info: self.ticks.append(info['source_timestamp']), QOS, raw=True)
        self.node.create_subscription(
            PoseStamped, '/bench_echo/pong',
            lambda _, info: self.pongs.append(info['received_timestamp']), QOS, raw=True)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, QOS)
        self.waypoints = self.node.create_publisher(PoseArray, 'waypoints', QOS)
        self.ping = self.node.create_publisher(PoseArray, '/bench_echo/ping', QOS)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def _on_pose(self, data, info):
        self.poses.append((time.time_ns(), info['source_timestamp'], info['received_timestamp'],
                           data))

    def _on_diagnostics(self, msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if 'planning_ms' in values:
                self.plans[messages.seconds_ns(values['plan_start'])] = (
                    messages.seconds_ns(values['plan_received']), float(values['planning_ms']))

    def spin_for(self, seconds):
        """Spin for ``seconds``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=max(0.0, min(0.01, end - time.monotonic())))

    def wait_for_graph(self, timeout=30.0):
        """Wait until the planner and the echo are matched."""
        end = time.monotonic() + timeout
        while (self.waypoints.get_subscription_count() < 1 or self.ping.get_subscription_count()
               < 1 or self.node.count_publishers('pose') < 1):
            if time.monotonic() > end:
                raise TimeoutError('planner_node or the echo did not come up')
            self.spin_for(0.05)


def _cpu_seconds(pid):
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _machine_ticks():
    """System-wide CPU time so far (/proc/stat), in clock ticks: busy and stolen."""
    fields = [int(x) for x in Path('/proc/stat').read_text().split('\n', 1)[0].split()[1:]]
    return {'total': sum(fields), 'idle': fields[3] + fields[4], 'steal': fields[7]}


def _machine_share(before):
    """Shares of all CPUs since ``before`` (a _machine_ticks()): busy and stolen."""
    now = _machine_ticks()
    total = max(1, now['total'] - before['total'])
    return {'busy': 1.0 - (now['idle'] - before['idle']) / total,
            'steal': (now['steal'] - before['steal']) / total}


def _percentiles(values_ns):
    values = np.asarray(values_ns, dtype=float) / 1e6
    if not len(values):
        return {'n': 0}
    return {'n': int(len(values)), 'p50_ms': float(np.percentile(values, 50)),
            'p99_ms': float(np.percentile(values, 99)), 'max_ms': float(values.max())}


def _ticks(records, period):
    """Tick figures of Bench.poses records."""
    times = np.array([record[:3] for record in records], dtype=np.int64).reshape(-1, 3)
    stamps = np.array([messages.read_pose_stamped(record[3])[0] for record in records],
                      dtype=np.int64)
    steps = np.diff(stamps)
    figures = {'samples': int(len(stamps)), 'missed_ticks': int(np.sum(steps // period - 1)),
               'stamp_steps_not_one_period': int(np.count_nonzero(steps != period)),
               'period_error_stamps': _percentiles(np.abs(steps - period))}
    for k, name in enumerate(('callback', 'published', 'dds_received')):
        figures[f'period_error_{name}'] = _percentiles(np.abs(np.diff(times[:, k]) - period))
    figures['stamp_to_published'] = _percentiles(times[:, 1] - stamps)
    figures['stamp_to_callback'] = _percentiles(times[:, 0] - stamps)
    return figures


def run(args, tree=REPOSITORY):
    """Run the phases against a planner_node process of checkout ``tree``; return the results."""
    period = round(NS / args.rate)
    env = ros_environment(args.domain)
    record_dir = getattr(args, 'record_dir', None)
    node_cmd = [sys.executable, '-m', 'orientation_planner.ros.node', '--ros-args', '-r',
                '__ns:=/bench', '-p', f'rate_hz:={args.rate}', '-p', 'replan:=restart',
                '-p', 'segment_duration:=1.0', '-p', f'record:={record_dir is not None}',
                '-p', f'tick_priority:={args.tick_priority}']
    if record_dir is not None:
        node_cmd += ['-p', f'record_dir:={record_dir}']
    planner = subprocess.Popen(node_cmd, env=dict(env, PYTHONPATH=str(tree)), cwd=tree,
                               stderr=subprocess.DEVNULL)
    echo_process = subprocess.Popen([sys.executable, __file__, '--helper', 'echo'], env=env)
    rclpy.init()
    bench = Bench()
    rng = np.random.default_rng(0)
    try:
        bench.wait_for_graph()
        bench.waypoints.publish(_waypoints(rng))
        bench.spin_for(2.0)                                 # warm up
        bench.poses.clear()
        cpu, own, machine = _cpu_seconds(planner.pid), time.process_time(), _machine_ticks()
        wall = time.monotonic()
        bench.spin_for(args.duration)
        wall = time.monotonic() - wall
        steady = _ticks(bench.poses, period)
        steady['planner_cpu_share'] = (_cpu_seconds(planner.pid) - cpu) / wall
        steady['bench_cpu_share'] = (time.process_time() - own) / wall
        steady['machine_cpu_share'] = _machine_share(machine)

        bench.poses.clear()
        steady_plans = set(bench.plans)
        sent, pings = [], []
        inputs = [_waypoints(rng, MARK + i) for i in range(args.replans)]
        for i, msg in enumerate(inputs):
            pings.append(time.time_ns())
            bench.ping.publish(msg)
            bench.spin_for(0.05)
            sent.append(time.time_ns())
            bench.waypoints.publish(msg)
            bench.spin_for(0.05)
        bench.spin_for(0.2)
        replan = _ticks(bench.poses, period)
        first, inside = {}, []      # DDS receipt here; the node's receipt to its first pose
        for _, source, received, data in bench.poses:
            stamp, position, _ = messages.read_pose_stamped(data)
            x = round(position[0] - MARK)
            if 0 <= x < args.replans and x not in first:
                first[x] = received
                if stamp in bench.plans:
                    inside.append(source - bench.plans[stamp][0])
        latency = [first[i] - sent[i] for i in range(args.replans) if i in first]
        floor = [pong - ping for ping, pong in zip(pings, bench.pongs)]
        replan['latency'] = _percentiles(latency)
        replan['floor_round_trip'] = _percentiles(floor)
        # each replan next to the ping sent just before it (pairs of one moment of the machine)
        replan['latency_minus_its_floor'] = _percentiles(
            [first[i] - sent[i] - floor[i] for i in range(min(args.replans, len(floor)))
             if i in first])
        replan['replans_seen'] = len(latency)
        replan['node_planning'] = _percentiles([1e6 * ms for start, (_, ms) in bench.plans.items()
                                                if start not in steady_plans])
        replan['node_receipt_to_first_pose'] = _percentiles(inside)
        _stop(planner, echo_process)
        ticker = subprocess.Popen([sys.executable, __file__, '--helper', 'ticker', '--rate',
                                   str(args.rate)], env=env)
        bench.spin_for(2.0)
        bench.ticks.clear()
        bench.spin_for(args.baseline)
        _stop(ticker)
        steps = np.diff(bench.ticks)
        baseline = {'samples': len(bench.ticks),
                    'late_ticks': int(np.count_nonzero(steps > 1.5 * period)),
                    'period_error_published': _percentiles(np.abs(steps - period))}
    finally:
        _stop(planner, echo_process)
        bench.node.destroy_node()
        rclpy.try_shutdown()
    above = {key: replan['latency'][key] - replan['floor_round_trip'][key]
             for key in ('p50_ms', 'p99_ms')}
    above['p99_minus_floor_p50_ms'] = (replan['latency']['p99_ms']
                                       - replan['floor_round_trip']['p50_ms'])
    results = {
        'tree': str(tree), 'rate_hz': args.rate, 'duration_s': args.duration,
        'replans': args.replans,
        'tick_priority': args.tick_priority,
        'machine': {'python': platform.python_version(), 'cpus': os.cpu_count(),
                    'load_average': os.getloadavg(), 'platform': platform.platform()},
        'steady': steady, 'replan': replan, 'baseline_bare_rclpy_timer': baseline,
        'replan_above_floor_ms': above,
        'targets': TARGETS,
        # issue 18: the latency target holds "with 0 missed ticks", the replans' too
        'met': {'missed_ticks': steady['missed_ticks'] + replan['missed_ticks']
                <= TARGETS['missed_ticks'],
                'period_error_p99': steady['period_error_published']['p99_ms']
                < TARGETS['period_error_p99_ms'],
                'replan_latency_p99': above['p99_ms'] < TARGETS['replan_above_floor_p99_ms'],
                'replan_latency_p99_strict': above['p99_minus_floor_p50_ms']
                < TARGETS['replan_above_floor_p99_ms']},
    }
    return results


def _stop(*processes):
    for process in processes:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
    for process in processes:
        process.wait(10)


def _row(name, figures):
    return (f'| {name} | {figures["p50_ms"]:.3f} | {figures["p99_ms"]:.3f} | '
            f'{figures["max_ms"]:.3f} | {figures["n"]} |')


def _machine_text(steady, cpus):
    """Describe the machine's busy share in the steady phase (unless /proc/stat is wrong)."""
    share = steady['machine_cpu_share']
    own = (steady['planner_cpu_share'] + steady['bench_cpu_share']) / cpus
    if share['busy'] < own:         # seen in sandboxes whose /proc/stat is synthetic
        return (f'/proc/stat gave all CPUs {100 * share["busy"]:.0f} % busy in the steady phase, '
                f'less than the planner and this bench used ({100 * own:.0f} %): not trusted.')
    return (f'During the steady phase all CPUs were {100 * share["busy"]:.0f} % busy (this '
            f'bench included), {100 * share["steal"]:.1f} % stolen by the hypervisor.')


def markdown(results):
    """Format the results as a Markdown report."""
    steady, replan = results['steady'], results['replan']
    lines = [
        f'# planner_node at {results["rate_hz"]:g} Hz',
        '',
        f'{results["duration_s"]:g} s steady, then {results["replans"]} replans of '
        f'{WAYPOINTS}-waypoint PoseArrays (`replan: restart`); one subscriber (this bench, '
        f'another process); the node\'s tick_priority {results["tick_priority"]} '
        f'({"SCHED_FIFO" if results["tick_priority"] else "normal scheduling"}). '
        f'Machine: {results["machine"]["cpus"]} CPUs, load average '
        f'{results["machine"]["load_average"][0]:.2f} at the end, Python '
        f'{results["machine"]["python"]}. ' + _machine_text(steady, results['machine']['cpus']),
        '',
        '| phase | samples | missed ticks | stamp steps != 1 period | planner CPU | bench CPU |',
        '| --- | --- | --- | --- | --- | --- |',
        f'| steady | {steady["samples"]} | {steady["missed_ticks"]} | '
        f'{steady["stamp_steps_not_one_period"]} | {100 * steady["planner_cpu_share"]:.1f} % | '
        f'{100 * steady["bench_cpu_share"]:.1f} % |',
        f'| replan | {replan["samples"]} | {replan["missed_ticks"]} | '
        f'{replan["stamp_steps_not_one_period"]} | | |',
        '',
        '| ms | p50 | p99 | max | n |',
        '| --- | --- | --- | --- | --- |',
        _row('steady: period error, stamps', steady['period_error_stamps']),
        _row('steady: period error, node publish times', steady['period_error_published']),
        _row('steady: period error, DDS receipt here', steady['period_error_dds_received']),
        _row('steady: period error, subscriber callback', steady['period_error_callback']),
        _row('steady: stamp to publish', steady['stamp_to_published']),
        _row('steady: stamp to subscriber callback', steady['stamp_to_callback']),
        _row('replan phase: period error, node publish times',
             replan['period_error_published']),
        _row('replan latency (publish to first new pose)', replan['latency']),
        _row('floor: rclpy round trip to another process', replan['floor_round_trip']),
        _row('node: planning, receipt to hand-over (its diagnostics)', replan['node_planning']),
        _row('node: receipt to the first new pose sent (diagnostics, DDS source time)',
             replan['node_receipt_to_first_pose']),
        _row('replan latency minus the floor of its own ping', replan['latency_minus_its_floor']),
        _row(f'baseline: period error of a bare rclpy timer '
             f'({results["baseline_bare_rclpy_timer"]["late_ticks"]} ticks > 1.5 periods)',
             results['baseline_bare_rclpy_timer']['period_error_published']),
        '',
        f'Replan latency above the floor: p50 {results["replan_above_floor_ms"]["p50_ms"]:.3f} '
        f'ms, p99 {results["replan_above_floor_ms"]["p99_ms"]:.3f} ms (p99 of the latency minus '
        f'p99 of the floor, the target\'s figure). Stricter readings of the same run: p99 of '
        f'the latency minus the floor\'s p50, '
        f'{results["replan_above_floor_ms"]["p99_minus_floor_p50_ms"]:.3f} ms; p99 of each '
        f'replan minus its own ping, {replan["latency_minus_its_floor"]["p99_ms"]:.3f} ms. '
        f'The node\'s own part (its receipt to the first new pose sent): p50 '
        f'{replan["node_receipt_to_first_pose"]["p50_ms"]:.3f} ms, p99 '
        f'{replan["node_receipt_to_first_pose"]["p99_ms"]:.3f} ms.',
        '',
        'Targets: no missed ticks (steady and replan phases), p99 period error < '
        f'{TARGETS["period_error_p99_ms"]:g} ms, '
        f'replan latency p99 < {TARGETS["replan_above_floor_p99_ms"]:g} ms above the floor. '
        'Met: ' + ', '.join(f'{k} {"yes" if v else "NO"}' for k, v in results['met'].items())
        + '.',
        '',
        'Reading the numbers: stamps are exact (grid times, whatever the jitter); the period '
        'error of the publish times is the node\'s tick thread waking late (the OS, or the '
        'GIL held by the executor thread). The baseline row is a bare rclpy timer publishing '
        'one PoseStamped per tick, measured in the same run: the regularity an executor-timer '
        'node gets. Replan latency above the floor is the planning itself (parse, check, plan, '
        'sample the first ticks: bench_planning times it alone, cold, in planning.md; the node: '
        'planning row is what it took here, beside this bench on the same CPUs) plus the wait '
        'for the next tick (0 to 1 period: ticks stay on the grid; the plan starts at the first '
        'tick after it is handed over). The node\'s own part is the receipt-to-first-pose row: '
        'from its '
        'subscription callback (its executor\'s wake-up, which the echo of the floor pays too, '
        'is not in it) to the first new pose handed to DDS, on the one clock of this machine; '
        'the latency minus it is DDS and rclpy both ways. The floor (one ping before each '
        'replan) varies from run to run; its tail moves the target\'s figure.',
        '',
    ]
    return '\n'.join(lines)


def side_by_side(runs):
    """Old and new runs in one table: ticks, period error, planning, replan latency."""
    lines = ['# planner_node, old and new side by side (bench/bench_node.py --old)', '',
             'Each column one run of the whole bench (below, in the order run); planning is the '
             'node\'s own figure (receipt to hand-over, its diagnostics).', '',
             '| figure | ' + ' | '.join(name for name, _ in runs) + ' |',
             '| --- |' + ' ---: |' * len(runs)]
    figures = (('missed ticks (steady + replan)',
                lambda r: r['steady']['missed_ticks'] + r['replan']['missed_ticks'], '{}'),
               ('period error p99, ms', lambda r: r['steady']['period_error_published']['p99_ms'],
                '{:.3f}'),
               ('planning p50, ms', lambda r: r['replan']['node_planning']['p50_ms'], '{:.3f}'),
               ('planning p99, ms', lambda r: r['replan']['node_planning']['p99_ms'], '{:.3f}'),
               ('replan latency p99 above the floor p99, ms',
                lambda r: r['replan_above_floor_ms']['p99_ms'], '{:.3f}'),
               ('node receipt to first new pose p99, ms',
                lambda r: r['replan']['node_receipt_to_first_pose']['p99_ms'], '{:.3f}'),
               ('load average at the end', lambda r: r['machine']['load_average'][0], '{:.2f}'))
    for label, value, form in figures:
        lines.append(f'| {label} | ' + ' | '.join(form.format(value(r)) for _, r in runs) + ' |')
    return '\n'.join(lines) + '\n'


def main():
    """Parse arguments, run, write bench/results/node.json and node.md."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=60.0, help='steady phase, s')
    parser.add_argument('--replans', type=int, default=REPLANS, help='replans to time')
    parser.add_argument('--rate', type=float, default=1000.0, help='rate_hz of the node')
    parser.add_argument('--domain', type=int, default=63, help='ROS_DOMAIN_ID if unset')
    parser.add_argument('--baseline', type=float, default=30.0,
                        help='bare rclpy timer phase, s')
    parser.add_argument('--tick-priority', type=int, default=TICK_PRIORITY,
                        help='tick_priority of the node (SCHED_FIFO; 0: normal scheduling)')
    parser.add_argument('--old', help='checkout of the old code: old and new side by side')
    parser.add_argument('--rounds', type=int, default=1, help='with --old: runs of each tree')
    parser.add_argument('--all', action='store_true',
                        help='with --old: bench_planning and bench_storm first, all in node.md')
    parser.add_argument('--helper', choices=('echo', 'ticker'), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.helper:
        helper(args.helper, args.rate)
        return
    RESULTS.mkdir(parents=True, exist_ok=True)
    if args.old:
        others = ('bench_planning', 'bench_storm') if args.all else ()
        for name in others:
            subprocess.run([sys.executable, '-m', f'bench.{name}', '--old', args.old],
                           cwd=REPOSITORY, check=True, stdout=subprocess.DEVNULL)
        runs = [(name, run(args, tree)) for _ in range(args.rounds)
                for name, tree in (('old', Path(args.old).resolve()), ('new', REPOSITORY))]
        (RESULTS / 'node.json').write_text(json.dumps(
            [{'name': name, **results} for name, results in runs], indent=2) + '\n')
        sections = ['\n#' + (RESULTS / f'{name.split("_")[1]}.md').read_text()
                    for name in others]         # their titles one level down
        sections += [f'\n## {name}: {results["tree"]}\n\n'
                     + markdown(results).replace('# ', '### ', 1) for name, results in runs]
        report = side_by_side(runs) + ''.join(sections)
        (RESULTS / 'node.md').write_text(report)
        print(report)
        return
    results = run(args)
    (RESULTS / 'node.json').write_text(json.dumps(results, indent=2) + '\n')
    report = markdown(results)
    (RESULTS / 'node.md').write_text(report)
    print(report)


if __name__ == '__main__':
    main()
