"""
Soak and load runs of planner_node, recording on: the long versions of test/test_faults.py.

The node runs as its own process (``python -m orientation_planner.ros.node``) with ``record: true``
and ``rate_hz`` (1000 by default); this process feeds it waypoints and samples its resident
memory from ``/proc``. Phases:

1. load (``--load-duration`` s, 30 by default): replans at ``--load-rate`` Hz (200), every 25th
   input with a NaN. Every input the node received (its log holds them all) must be accepted
   or rejected with a reason (the diagnostics counters); missed ticks; continuity of the logged
   pose and twist (no step beyond what one tick of motion explains).
2. soak (``--duration`` s, 600 by default): a 5-waypoint replan every ``--replan-period`` s
   (1). Resident memory after ``--warmup`` s (60) must grow by less than 5 MB; no missed ticks;
   after SIGINT the log must be complete (footer, metadata.yaml, counts that agree).
3. rate scan, only if the soak missed ticks: the soak again at lower rates (500, 250, 100 Hz)
   for ``--scan-duration`` s (60) each, until one is clean.

Writes bench/results/soak.json and soak.md. From the repository root:
``.venv/bin/python -m bench.soak [--duration 600] [--load-duration 30]`` (``make soak``).
"""

import argparse
import json
import os
from pathlib import Path
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

REPOSITORY = Path(__file__).resolve().parent.parent
RESULTS = REPOSITORY / 'bench' / 'results'
NS = 1_000_000_000
HOLD = '[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]'
TARGETS = {'rss_growth_mb': 5.0, 'missed_ticks': 0}
TICK_PRIORITY = 10          # SCHED_FIFO for the node's tick thread (soak.md's runs)
SCAN_RATES = (500.0, 250.0, 100.0)


def ros_environment(domain: int) -> dict:
    """Keep DDS on this host, on ``domain`` unless ROS_DOMAIN_ID is set; -> os.environ's copy."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(domain))
    os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    return dict(os.environ)


class Node:
    """planner_node as a process, recording into a bag directory of its own."""

    def __init__(self, namespace, rate_hz, record_dir, env, tick_priority, tree=REPOSITORY,
                 parameters=()):
        """
        Start the node; its output goes to ``record_dir/node.out``.

        ``tick_priority`` None leaves the node's default; ``tree``: the checkout it runs from;
        ``parameters``: more ``name:=value`` settings.
        """
        self.namespace = namespace
        self.record_dir = Path(record_dir)
        self.record_dir.mkdir(parents=True, exist_ok=True)
        self._out = open(self.record_dir / 'node.out', 'w')
        command = [sys.executable, '-m', 'orientation_planner.ros.node', '--ros-args',
                   '-r', f'__ns:={namespace}', '-p', f'rate_hz:={rate_hz}',
                   '-p', 'record:=true', '-p', f'record_dir:={self.record_dir / "bags"}',
                   '-p', f'initial_pose:={HOLD}', '-p', 'segment_duration:=0.5']
        if tick_priority is not None:
            command += ['-p', f'tick_priority:={tick_priority}']
        for setting in parameters:
            command += ['-p', setting]
        self.process = subprocess.Popen(command, stdout=self._out, stderr=subprocess.STDOUT,
                                        env=dict(env, PYTHONPATH=str(tree)), cwd=tree)

    def rss_kb(self):
        """Return the resident set size, kB (VmRSS)."""
        with open(f'/proc/{self.process.pid}/status') as status:
            for line in status:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1])
        return 0

    def cpu_seconds(self):
        """Return user + system CPU time, s."""
        with open(f'/proc/{self.process.pid}/stat') as stat:
            fields = stat.read().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')

    def stop(self):
        """SIGINT, wait; return (exit status, seconds it took)."""
        started = time.monotonic()
        self.process.send_signal(signal.SIGINT)
        try:
            code = self.process.wait(60)
        except subprocess.TimeoutExpired:
            self.process.kill()
            code = 'killed after 60 s'
        self._out.close()
        return code, time.monotonic() - started

    def output(self):
        """Return what the node printed."""
        return (self.record_dir / 'node.out').read_text()

    def bag(self):
        """Return the bag directory."""
        bags = sorted(p for p in (self.record_dir / 'bags').iterdir() if p.is_dir())
        return bags[-1]


class Driver:
    """This process's side: publishes waypoints, counts what reaches a pose subscriber."""

    def __init__(self, namespace):
        """Create the node and spin it in a thread."""
        import rclpy
        from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from geometry_msgs.msg import PoseArray, PoseStamped
        self._rclpy, self._shutdown_exception = rclpy, ExternalShutdownException
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('soak_driver', namespace=namespace, context=self.context,
                                      start_parameter_services=False)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.publisher = self.node.create_publisher(PoseArray, 'waypoints', qos)
        self.received = 0
        self.node.create_subscription(PoseStamped, 'pose', self._count,
                                      QoSProfile(depth=100), raw=True)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _count(self, _):
        self.received += 1

    def _spin(self):
        try:
            self.executor.spin()
        except (self._shutdown_exception, Exception):     # noqa: B902 - shutting down
            pass

    def wait_for_node(self, timeout=60.0):
        """Wait until the planner subscribes to waypoints."""
        deadline = time.monotonic() + timeout
        while self.publisher.get_subscription_count() == 0:
            if time.monotonic() > deadline:
                raise TimeoutError('the planner did not come up')
            time.sleep(0.05)
        time.sleep(0.5)

    def close(self):
        """Destroy the node, shut the context down."""
        self.executor.shutdown(1.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)
        self._thread.join(2.0)


def _waypoints(rng, count, nan=False):
    from orientation_planner.ros import messages
    from orientation_planner.core import quaternion as quat
    positions = np.cumsum(rng.normal(0.0, 0.05, (count, 3)), axis=0)
    quats = quat.from_rotvec(np.cumsum(rng.normal(0.0, 0.2, (count, 3)), axis=0))
    if nan:
        positions[count // 2, 2] = np.nan
    return messages.pose_array_message('', positions, quats)


# --- reading the log -----------------------------------------------------------------------------

def read_bag(bag, namespace, decode_outputs):
    """
    Stream the bag: counts per topic, pose stamps, inputs, the last diagnostics, completeness.

    With ``decode_outputs`` the pose/twist rows are kept for the continuity check.
    """
    from rclpy.serialization import deserialize_message
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseArray, TwistStamped
    from orientation_planner.ros import messages
    from orientation_planner.bag.reader import FileStream, LogMessage
    import yaml

    files = sorted(bag.glob('*.mcap'))
    counts, stamps, inputs, last_diagnostics = {}, [], [], None
    rows, twists, complete, error = {}, {}, True, None
    for file in files:
        stream = FileStream(file)
        for message in stream:
            if not isinstance(message, LogMessage):
                continue
            topic = message.topic
            counts[topic] = counts.get(topic, 0) + 1
            if topic == f'{namespace}/pose':
                stamps.append(message.publish_time)
                if decode_outputs:
                    rows[message.publish_time] = messages.read_pose_stamped(message.data)
            elif topic == f'{namespace}/twist' and decode_outputs:
                twists[message.publish_time] = deserialize_message(message.data,
                                                                   TwistStamped).twist
            elif topic == f'{namespace}/waypoints':
                inputs.append(deserialize_message(message.data, PoseArray))
            elif topic == '/diagnostics':
                last_diagnostics = message.data
        if stream.problem is not None and error is None:
            error = f'{file.name}: {stream.problem}'
        complete = complete and stream.problem is None
    metadata_path = bag / 'metadata.yaml'
    metadata = None
    if metadata_path.is_file():
        metadata = yaml.safe_load(metadata_path.read_text())['rosbag2_bagfile_information']
    values = {}
    if last_diagnostics is not None:
        status = deserialize_message(last_diagnostics, DiagnosticArray).status[0]
        values = {kv.key: kv.value for kv in status.values}
    metadata_agrees = metadata is not None and metadata['message_count'] == sum(
        counts.values()) and all(
        entry['message_count'] == counts.get(entry['topic_metadata']['name'], 0)
        for entry in metadata['topics_with_message_count'])
    return {'files': [f.name for f in files], 'counts': counts,
            'stamps': np.array(sorted(stamps), dtype=np.int64), 'inputs': inputs,
            'diagnostics': values, 'footer': complete, 'read_error': error,
            'metadata_yaml': metadata is not None, 'metadata_agrees': metadata_agrees,
            'rows': rows, 'twists': twists, 'bytes': sum(f.stat().st_size for f in files)}


def tick_figures(stamps, period):
    """Missed ticks from the stamps (gaps on the tick grid), with the gap sizes."""
    steps = np.diff(stamps)
    off_grid = int(np.count_nonzero(steps % period))
    gaps = steps // period - 1
    missed = int(np.sum(gaps[gaps > 0]))
    sizes, repeats = np.unique(gaps[gaps > 0], return_counts=True)
    return {'ticks_logged': int(len(stamps)), 'missed_ticks_log': missed,
            'gaps': {int(s): int(c) for s, c in zip(sizes, repeats)},
            'steps_off_grid': off_grid, 'non_increasing': int(np.count_nonzero(steps <= 0))}


def continuity(rows, twists):
    """Largest pose step over one tick of motion (summary.step_ratios), over the logged ticks."""
    from orientation_planner.bag.summary import step_ratios
    stamps = np.array(sorted(set(rows) & set(twists)), dtype=np.int64)
    if len(stamps) < 3:
        return {}
    p = np.array([rows[s][1] for s in stamps])
    q = np.array([rows[s][2] for s in stamps])
    v = np.array([[twists[s].linear.x, twists[s].linear.y, twists[s].linear.z] for s in stamps])
    w = np.array([[twists[s].angular.x, twists[s].angular.y, twists[s].angular.z]
                  for s in stamps])
    return step_ratios((stamps - stamps[0]) / NS, p, q, v, w)


# --- phases --------------------------------------------------------------------------------------

def run_phase(name, rate_hz, duration, feed, env, work, tick_priority, decode_outputs=False,
              rss_every=1.0):
    """Start a node, run ``feed(driver, deadline, samples)``, stop it, read its log."""
    namespace = f'/soak_{name}_{os.getpid()}'    # no cross-talk with a concurrent run
    node = Node(namespace, rate_hz, work / name, env, tick_priority)
    driver = Driver(namespace)
    rss = []
    try:
        driver.wait_for_node()
        cpu0, wall0 = node.cpu_seconds(), time.monotonic()
        fed = feed(driver, time.monotonic() + duration, lambda: rss.append(
            (time.monotonic() - wall0, node.rss_kb())), rss_every)
        cpu = (node.cpu_seconds() - cpu0) / (time.monotonic() - wall0)
        time.sleep(0.5)
        received = driver.received
    finally:
        driver.close()
        code, stop_s = node.stop()
    log = read_bag(node.bag(), namespace, decode_outputs)
    output = node.output()
    period = round(NS / rate_hz)
    figures = {
        'rate_hz': rate_hz, 'duration_s': duration, 'exit_status': code,
        'stop_seconds': round(stop_s, 3), 'traceback': 'Traceback' in output,
        'node_cpu_share': round(cpu, 3), 'subscriber_received': received,
        'log': {'files': log['files'], 'bytes': log['bytes'], 'footer': log['footer'],
                'read_error': log['read_error'], 'metadata_yaml': log['metadata_yaml'],
                'metadata_agrees': log['metadata_agrees'], 'counts': log['counts']},
        'diagnostics': log['diagnostics'], **tick_figures(log['stamps'], period), **fed}
    d = log['diagnostics']
    figures['missed_ticks'] = int(d.get('ticks_missed', -1))
    figures['ticks_published'] = int(d.get('ticks_published', -1))
    figures['clean_exit'] = code == 0 and not figures['traceback']
    errors = [line for line in output.splitlines() if 'Error' in line]
    figures['last_error'] = errors[-1][:300] if errors else None
    figures['log_complete'] = bool(log['footer'] and log['metadata_yaml']
                                   and log['metadata_agrees'])
    figures['inputs_logged'] = len(log['inputs'])
    figures['inputs_with_nan'] = int(sum(
        not np.all(np.isfinite([(p.position.x, p.position.y, p.position.z) for p in m.poses]))
        for m in log['inputs']))
    if decode_outputs:
        figures['continuity'] = continuity(log['rows'], log['twists'])
    if rss:
        figures['rss_samples'] = [[round(float(a), 1), int(b)] for a, b in rss[::10]]
        figures['rss_kb'] = rss
    shutil.rmtree(work / name, ignore_errors=True)
    return figures


def _feed(period, count, seed, nan_every=0):
    """
    Feed for run_phase: a ``count``-waypoint PoseArray every ``period`` s, RSS sampled as due.

    Every ``nan_every``-th input has a NaN (0: none), to be rejected.
    """
    def feed(driver, deadline, sample, rss_every):
        rng = np.random.default_rng(seed)
        sent, next_input, next_rss = 0, time.monotonic(), time.monotonic()
        while (now := time.monotonic()) < deadline:
            if now >= next_input:
                nan = nan_every > 0 and sent % nan_every == nan_every - 1
                driver.publisher.publish(_waypoints(rng, count, nan=nan))
                sent += 1
                next_input += period
            if now >= next_rss:
                sample()
                next_rss += rss_every
            time.sleep(max(0.0, min(next_input, next_rss, deadline) - time.monotonic()))
        return {'inputs_sent': sent}
    return feed


def memory_figures(samples, warmup):
    """RSS growth after warm-up: median of the first and last 10 s after it, and the slope."""
    t = np.array([s for s, _ in samples])
    kb = np.array([k for _, k in samples], dtype=float)
    after = t >= warmup
    if np.count_nonzero(after) < 4:
        return {}
    t, kb = t[after], kb[after]
    first = np.median(kb[t <= t[0] + 10.0])
    last = np.median(kb[t >= t[-1] - 10.0])
    slope = np.polyfit(t, kb, 1)[0] * 60.0 / 1024.0
    return {'warmup_s': warmup, 'rss_after_warmup_mb': round(first / 1024.0, 2),
            'rss_end_mb': round(last / 1024.0, 2),
            'rss_growth_mb': round((last - first) / 1024.0, 3),
            'rss_max_mb': round(kb.max() / 1024.0, 2),
            'rss_slope_mb_per_min': round(float(slope), 4)}


# --- report --------------------------------------------------------------------------------------

def _row(name, figures):
    log = figures['log']
    return (f'| {name} | {figures["rate_hz"]:g} | {figures["duration_s"]:g} | '
            f'{figures["ticks_published"]} | {figures["missed_ticks"]} '
            f'({figures["missed_ticks_log"]} in the log) | {figures["node_cpu_share"]:.0%} | '
            f'{figures["inputs_sent"]} / {figures["inputs_logged"]} | '
            f'{"yes" if figures["log_complete"] else "NO"} | '
            f'{"yes" if figures["clean_exit"] else "NO (status %s)" % figures["exit_status"]} | '
            f'{log["bytes"] / 1e6:.1f} MB |')


def write_report(report, out):
    """Write soak.json and soak.md."""
    out.mkdir(parents=True, exist_ok=True)
    slim = json.loads(json.dumps(report, default=float))
    for phase in slim['phases'].values():
        phase.pop('rss_kb', None)
    (out / 'soak.json').write_text(json.dumps(slim, indent=2) + '\n')
    phases = report['phases']
    lines = [f'# planner_node soak and load, recording on ({report["date"]})', '',
             f'Machine: {report["machine"]["cpus"]} CPUs, load average '
             f'{report["machine"]["load_average_end"]} at the end, Python '
             f'{report["machine"]["python"]}. The node runs as its own process; this process '
             'feeds it and subscribes to its pose.', '',
             '| phase | rate Hz | s | ticks | missed ticks | node CPU | inputs sent / '
             'received | log complete | clean exit | bag |',
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for name, figures in phases.items():
        lines.append(_row(name, figures))
    load = phases.get('load')
    if load:
        d = load['diagnostics']
        lines += ['', f'Load: {load["inputs_sent"]} inputs sent at {report["load_rate"]:g} Hz, '
                  f'{load["inputs_logged"]} received (the rest coalesced at the reader, which '
                  f'keeps the newest), {d.get("inputs_accepted")} accepted + '
                  f'{d.get("inputs_rejected")} rejected (the {load["inputs_with_nan"]} with a '
                  f'NaN) = {int(d.get("inputs_accepted", 0)) + int(d.get("inputs_rejected", 0))}'
                  f'; {d.get("replans")} replans applied. Continuity (1.0 = one tick of motion):'
                  f' {load.get("continuity")}. Gaps in the log (missed ticks: times): '
                  f'{load["gaps"]}.']
    soak = phases.get('soak')
    if soak:
        m = soak.get('memory', {})
        lines += ['', f'Soak: {soak["inputs_sent"]} replans; resident memory '
                  f'{m.get("rss_after_warmup_mb")} MB after {m.get("warmup_s")} s, '
                  f'{m.get("rss_end_mb")} MB at the end: growth {m.get("rss_growth_mb")} MB '
                  f'(slope {m.get("rss_slope_mb_per_min")} MB/min, max {m.get("rss_max_mb")} '
                  f'MB). Gaps in the log (missed ticks: times): {soak["gaps"]}.']
    scans = [name for name in phases if name.startswith('scan_')]
    if scans:
        clean = [phases[n]['rate_hz'] for n in scans if phases[n]['missed_ticks'] == 0]
        lines += ['', 'Rate scan (the soak missed ticks): ' + ', '.join(
            f'{phases[n]["rate_hz"]:g} Hz: {phases[n]["missed_ticks"]} missed' for n in scans)
            + (f'; clean at {max(clean):g} Hz.' if clean else '; none clean.')]
    lines += ['', 'Targets: ' + ', '.join(
        f'{k} {"met" if v else "NOT met"}' for k, v in report['met'].items()) + '.', '']
    (out / 'soak.md').write_text('\n'.join(lines))


def main(argv=None):
    """Run the phases; write the results; exit status 0 if every target is met."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=600.0, help='soak, s')
    parser.add_argument('--rate', type=float, default=1000.0, help='rate_hz of the node')
    parser.add_argument('--replan-period', type=float, default=1.0, help='soak replans, s')
    parser.add_argument('--warmup', type=float, default=60.0, help='s before memory counts')
    parser.add_argument('--load-duration', type=float, default=30.0, help='0: no load phase')
    parser.add_argument('--load-rate', type=float, default=200.0, help='replans/s under load')
    parser.add_argument('--scan-duration', type=float, default=60.0, help='0: no rate scan')
    parser.add_argument('--domain', type=int, default=77, help='ROS_DOMAIN_ID if unset')
    parser.add_argument('--tick-priority', type=int, default=TICK_PRIORITY,
                        help='tick_priority of the node (SCHED_FIFO; 0: normal scheduling)')
    parser.add_argument('--out', type=Path, default=RESULTS)
    parser.add_argument('--rejudge', type=Path, metavar='SOAK_JSON',
                        help='re-judge the figures of an earlier run; run nothing')
    args = parser.parse_args(argv)
    if args.rejudge:
        return rejudge(args.rejudge, args.out)
    env = ros_environment(args.domain)
    warmup = min(args.warmup, args.duration / 4)
    report = {'date': time.strftime('%Y-%m-%d %H:%M:%S'), 'load_rate': args.load_rate,
              'replan_period': args.replan_period, 'tick_priority': args.tick_priority,
              'targets': TARGETS, 'phases': {}}
    work = Path(tempfile.mkdtemp(prefix='orientation_planner_soak_'))
    try:
        if args.load_duration > 0:
            print(f'load: {args.load_duration:g} s at {args.rate:g} Hz, replans at '
                  f'{args.load_rate:g} Hz', flush=True)
            load_feed = _feed(1.0 / args.load_rate, 3, seed=1, nan_every=25)
            report['phases']['load'] = run_phase('load', args.rate, args.load_duration,
                                                 load_feed, env, work, args.tick_priority,
                                                 decode_outputs=True)
        print(f'soak: {args.duration:g} s at {args.rate:g} Hz, a replan every '
              f'{args.replan_period:g} s', flush=True)
        soak = run_phase('soak', args.rate, args.duration, _feed(args.replan_period, 5, seed=2),
                         env, work, args.tick_priority)
        soak['memory'] = memory_figures(soak['rss_kb'], warmup)
        report['phases']['soak'] = soak
        if soak['missed_ticks'] and args.scan_duration > 0:
            for rate in (r for r in SCAN_RATES if r < args.rate):
                print(f'scan: {args.scan_duration:g} s at {rate:g} Hz', flush=True)
                scan = run_phase(f'scan_{rate:g}', rate, args.scan_duration,
                                 _feed(args.replan_period, 5, seed=2), env, work,
                                 args.tick_priority)
                report['phases'][f'scan_{rate:g}'] = scan
                if scan['missed_ticks'] == 0:
                    break
    finally:
        shutil.rmtree(work, ignore_errors=True)
    report['machine'] = {'cpus': os.cpu_count(), 'python': platform.python_version(),
                         'load_average_end': round(os.getloadavg()[0], 2)}
    return finish(report, args.out)


def finish(report, out):
    """Judge the targets, write the results; exit status 0 if every target is met."""
    soak = report['phases']['soak']
    report['met'] = {
        'rss_growth_under_5_mb': soak['memory'].get('rss_growth_mb', 1e9)
        < TARGETS['rss_growth_mb'],
        'no_missed_ticks_in_the_soak': soak['missed_ticks'] == 0,
        'soak_log_complete': soak['log_complete'],
        'clean_exit_on_sigint': all(phase['clean_exit'] for phase in report['phases'].values())}
    load = report['phases'].get('load')
    if load is not None:                # not judged when the load phase was not run
        accepted, rejected = (int(load['diagnostics'].get(f'inputs_{key}', -1))
                              for key in ('accepted', 'rejected'))
        report['met'].update(
            load_every_input_accounted=accepted + rejected == load['inputs_logged']
            and rejected == load['inputs_with_nan'],
            load_log_complete=load['log_complete'],
            load_continuity=max(load['continuity'].values()) <= 1.0)
    write_report(report, out)
    print((out / 'soak.md').read_text())
    return 0 if all(report['met'].values()) else 1


def rejudge(path, out):
    """Re-judge and re-write the results of an earlier run from its soak.json (no new run)."""
    report = json.loads(Path(path).read_text())
    for phase in report['phases'].values():
        phase.setdefault('clean_exit', phase['exit_status'] == 0 and not phase['traceback'])
        phase['log_complete'] = bool(phase['log']['footer'] and phase['log']['metadata_yaml']
                                     and phase['log']['metadata_agrees'])
    return finish(report, out)


if __name__ == '__main__':
    sys.exit(main())
