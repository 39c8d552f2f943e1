"""``send``: waypoint files published to running nodes; a waiting send lets its process run."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from orientation_planner.ros.send import WaypointSender
import pytest
from ros_fixtures import diagnostics_of, wait_until

pytestmark = pytest.mark.ros

HELIX = Path(__file__).resolve().parent.parent / 'config' / 'paper_helix.yaml'


SUBSCRIBER = """
import rclpy
from nav_msgs.msg import Path
rclpy.init()
node = rclpy.create_node('stopped_subscriber')
node.create_subscription(Path, '/sender/waypoint_path', lambda msg: print('got', flush=True), 10)
print('ready', flush=True)
rclpy.spin(node)
"""


def test_a_send_waiting_for_its_acknowledgement_lets_the_process_keep_receiving(ros):
    # A subscriber that never acknowledges (its process is stopped) makes the send wait for its
    # whole timeout. Meanwhile this process's own executor must keep delivering messages: a
    # probe listens to a planner holding a pose. rclpy's wait_for_all_acked held the interpreter
    # lock for the whole wait, and the probe received nothing in it.
    process = subprocess.Popen([sys.executable, '-c', SUBSCRIBER], env=dict(os.environ),
                               stdout=subprocess.PIPE, text=True)
    try:
        assert process.stdout.readline().strip() == 'ready'
        ros.planner('/sender_probe', rate_hz=100.0, initial_pose=[0.0] * 6 + [1.0])
        poses = ros.probe('/sender_probe').listen(PoseStamped, 'pose')
        assert wait_until(lambda: len(poses) > 10)
        with WaypointSender() as sender:
            assert sender.send(HELIX, '/sender/waypoint_path', timeout=10.0) == 5
            assert process.stdout.readline().strip() == 'got'     # matched and delivered
            process.send_signal(signal.SIGSTOP)
            start = time.monotonic_ns()
            with pytest.raises(TimeoutError, match='not acknowledged'):
                sender.send(HELIX, '/sender/waypoint_path', timeout=2.0)
            end = time.monotonic_ns()
        quarter = (end - start) // 4
        during = [t for t, _ in poses if start + quarter < t < end - quarter]
        assert during, 'the probe received nothing while the send waited'
    finally:
        process.send_signal(signal.SIGCONT)
        process.kill()
        process.wait()


def test_one_sender_sends_twice_and_the_second_is_delivered(ros):
    planner = ros.planner('/twice', rate_hz=100.0)
    diagnostics = ros.probe('/twice').listen(DiagnosticArray, '/diagnostics')
    with WaypointSender() as sender:
        for count in (1, 2):
            assert sender.send(HELIX, '/twice/waypoint_path', timeout=10.0) == 5
            assert wait_until(lambda: (diagnostics_of(diagnostics, planner) or {}).get(
                'inputs_accepted') == str(count), timeout=10.0), count
