"""
``make demo``: the paper's helix simulation, offline and then through the real ROS graph.

Offline: plan ``config/paper_helix.yaml``, write a CSV and the paper's figures. Graph: start
``planner_node`` as a process (helix position path, recording on), send it the file as a
``waypoint_path``, send it again halfway (a continuous replan), let it run to the end, stop it
with SIGINT and print what was published (the node's log, against what a listener received: a
shortfall is an error), the replan's continuity, and ``verify`` of its log.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from .cli import summary_lines, write_csv
from .ros.environment import ensure_ament_prefix
from .plotting import plot_sample
from .core.waypoints import build_trajectory, load_waypoint_file

REPOSITORY = Path(__file__).resolve().parent.parent
DEMO_FILE = REPOSITORY / 'config' / 'paper_helix.yaml'
OUTPUT = Path('demo_output')
RATE_HZ = 100.0
NAMESPACE = '/demo'
DIAGNOSTICS_WAIT = 10.0     # s to wait for /diagnostics to report the replan's continuity
MATCH_WAIT = 30.0           # s to wait for the node's first diagnostics (its writers matched)
DRAIN_WAIT = 5.0            # s to wait for the poses still in flight when the node stopped


def offline():
    """Plan the file, write CSV and figures, print the summary."""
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
    return trajectory.duration


def _node_command():
    installed = Path(sys.executable).parent / 'planner_node'
    command = [str(installed)] if installed.exists() else [sys.executable, '-m',
                                                           'orientation_planner.ros.node']
    return command + ['--ros-args', '-r', f'__ns:={NAMESPACE}', '-p', f'rate_hz:={RATE_HZ}',
                      '-p', 'position_path:=helix', '-p', 'record:=true',
                      '-p', f'record_dir:={(OUTPUT / "logs").resolve()}']


def graph(duration):
    """Run planner_node, drive it from topics, stop it, report; returns the exit status."""
    import numpy as np
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped, TwistStamped

    from .bag.reader import read_log
    from .ros.log_messages import logged_sample
    from .ros.send import WaypointSender
    from .verification import verify_log

    environment = dict(os.environ)
    environment.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    node = subprocess.Popen(_node_command(), env=environment, stderr=subprocess.PIPE,
                            text=True)
    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    listener = rclpy.create_node('demo_listener', namespace=NAMESPACE, context=context)
    received = {'pose': [], 'twist': [], 'diagnostics': []}
    for topic, kind in (('pose', PoseStamped), ('twist', TwistStamped),
                        ('/diagnostics', DiagnosticArray)):
        listener.create_subscription(kind, topic, lambda msg, key=topic.strip('/'): received[
            key].append(msg), 1000)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(listener)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        with WaypointSender() as sender:
            # The node's diagnostics reaching the listener show its writers matched it: no pose
            # goes out before the listener can take it.
            if not _wait(lambda: received['diagnostics'], MATCH_WAIT):
                print(f'planner_node sent no diagnostics within {MATCH_WAIT:g} s',
                      file=sys.stderr)
            sender.send(DEMO_FILE, f'{NAMESPACE}/waypoint_path', timeout=30.0)
            print(f'\nplanner_node running; sent {DEMO_FILE.name} on {NAMESPACE}/waypoint_path')
            time.sleep(duration / 2)
            sender.send(DEMO_FILE, f'{NAMESPACE}/waypoint_path', timeout=10.0)
            print('sent it again halfway: a continuous replan from the moving state')
        time.sleep(duration + 0.5)
        _wait(lambda: _continuity(received['diagnostics']), DIAGNOSTICS_WAIT)   # at 1 Hz
    finally:
        node.send_signal(signal.SIGINT)
        try:
            _, errors = node.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            node.kill()
            _, errors = node.communicate()
        bags = sorted((OUTPUT / 'logs').iterdir()) if (OUTPUT / 'logs').is_dir() else []
        logged = len(read_log(bags[-1]).on('pose')) if bags else 0
        _wait(lambda: len(received['pose']) >= logged, DRAIN_WAIT)   # the last ones in flight
        executor.shutdown()
        listener.destroy_node()
        rclpy.try_shutdown(context=context)
    if node.returncode != 0 or not bags:
        print(f'planner_node failed (exit {node.returncode}):\n{errors}', file=sys.stderr)
        return 1
    log = read_log(bags[-1])
    sample = logged_sample(log)
    poses = len(received['pose'])
    print(f'published       {logged} poses at {RATE_HZ:g} Hz over {sample.t[-1]:.2f} s '
          f'(the node\'s log); the listener received {poses}')
    print(f'max |omega|     {np.linalg.norm(sample.omega, axis=1).max():.6g} rad/s (from the '
          'log; the replan turns back through the file\'s waypoints from mid-motion)')
    jumps = _continuity(received['diagnostics'])
    print('replan          ' + (', '.join(f'{k} {v}' for k, v in jumps.items()) or
                                'no continuity figures in /diagnostics'))
    report = verify_log(bags[-1])
    print(f'log             {bags[-1].resolve()}')
    print('verify          ' + '; '.join(report.lines[2:]))
    print(f'stopped cleanly (SIGINT, exit {node.returncode})')
    if poses != logged:
        print(f'the listener received {poses} of the {logged} poses the node published',
              file=sys.stderr)
        return 1
    return 0


def _wait(predicate, timeout):
    """Poll ``predicate`` every 10 ms until it is true or ``timeout`` s pass; its last value."""
    deadline = time.monotonic() + timeout
    while not (value := predicate()) and time.monotonic() < deadline:
        time.sleep(0.01)
    return value


def _continuity(diagnostics):
    """Collect the last continuity_* figures of the demo node from a list of DiagnosticArray."""
    values = {}
    for msg in list(diagnostics):
        for status in msg.status:
            if status.hardware_id.startswith(NAMESPACE):
                values.update({kv.key: kv.value for kv in status.values})
    return {k: v for k, v in values.items() if k.startswith('continuity')}


def main():
    """Run the offline demo, then the graph demo; returns the exit status."""
    ensure_ament_prefix()
    duration = offline()
    return graph(duration)


if __name__ == '__main__':
    sys.exit(main())
