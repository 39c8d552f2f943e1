"""
Helpers for tests that start rclpy: the DDS environment, an executor thread, probe nodes.

Importing this module sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID of this
test session (from the pid, 1 to 100) unless they are set already (design.md, "Running ROS");
rclpy reads them at ``rclpy.init``.
"""

import os
from pathlib import Path
import sys
import threading
import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy

from orientation_planner.ros import messages
from orientation_planner.ros.node import PlannerNode

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def planner_executable():
    """Return the command of the installed planner_node (as ``ros2 run`` finds it) or module."""
    for path in (Path(sys.prefix) / 'lib' / 'orientation_planner' / 'planner_node',
                 Path(sys.executable).parent / 'planner_node'):
        if path.exists():
            return [str(path)]
    return [sys.executable, '-m', 'orientation_planner.ros.node']


def wait_until(predicate, timeout=5.0, period=0.005):
    """Poll ``predicate`` until it is true (return its value) or ``timeout`` s pass (False)."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value or time.monotonic() > deadline:
            return value
        time.sleep(period)


#: A service call's answer can be lost: the server may answer before its response writer has
#: matched the client's reader, which wait_for_service cannot see (the service-discovery race of
#: ROS 2, rmw_fastrtps issue 842). Calls are sent again after this long without an answer...
ANSWER_TIMEOUT = 5.0
#: ... up to this many times in all.
CALL_ATTEMPTS = 4


def call_service(client, request):
    """
    Call an idempotent service through ``client`` (spun elsewhere) -> its response.

    Sent again where the answer does not come (ANSWER_TIMEOUT, CALL_ATTEMPTS): only for requests
    that do the same when sent twice.
    """
    for _ in range(CALL_ATTEMPTS):
        future = client.call_async(request)
        if wait_until(future.done, timeout=ANSWER_TIMEOUT):
            return future.result()
        client.remove_pending_request(future)
    raise AssertionError(f'{client.srv_name}: no answer to {CALL_ATTEMPTS} calls')


class Ros:
    """An rclpy context with one SingleThreadedExecutor spinning in a background thread."""

    def __init__(self):
        """Initialise a context of its own and start spinning."""
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self._nodes = []
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass
        except Exception:                   # noqa: B902 - rclpy's RCLError is private
            if self.context.ok():           # a wait set made as close() shut the context
                raise

    def add(self, node):
        """Spin ``node`` from now on; it is destroyed by :meth:`remove` or :meth:`close`."""
        self._nodes.append(node)
        self.executor.add_node(node)
        return node

    def remove(self, node):
        """Stop spinning ``node`` and destroy it, in the executor's thread (between callbacks)."""
        self._nodes.remove(node)
        task = self.executor.create_task(self._destroy, node)
        # generous: a planner's destroy waits for its tick thread, then finishes its bag
        assert wait_until(task.done, timeout=60.0), node.get_fully_qualified_name()

    def _destroy(self, node):
        self.executor.remove_node(node)
        node.destroy_node()

    def planner(self, namespace, **parameters):
        """
        Start a PlannerNode in ``namespace``; parameter names use '__' for '.'.

        Recording is off unless a test asks for it (with a record_dir of its own).
        """
        parameters.setdefault('record', False)
        overrides = [Parameter(name.replace('__', '.'), value=value)
                     for name, value in parameters.items()]
        return self.add(PlannerNode(namespace=namespace, context=self.context,
                                    parameter_overrides=overrides))

    def probe(self, namespace):
        """Create a Probe node in ``namespace``."""
        return Probe(self, namespace)

    def remove_all(self):
        """Remove every node."""
        for node in list(self._nodes):
            self.remove(node)

    def close(self):
        """Destroy every node, shut the context down, join the thread."""
        self.remove_all()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(5.0)


class Probe:
    """A test node: publishes inputs to the planner, records what it publishes."""

    def __init__(self, ros, namespace):
        """Create the node in ``namespace`` and spin it."""
        self.node = ros.add(rclpy.create_node('probe', namespace=namespace,
                                              context=ros.context,
                                              start_parameter_services=False))
        self._publishers = {}

    def listen(self, msg_type, topic, qos=None):
        """Subscribe; return the list that fills with (receive time ns, message)."""
        log = []
        self.node.create_subscription(msg_type, topic,
                                      lambda msg: log.append((time.monotonic_ns(), msg)),
                                      qos or QoSProfile(depth=1000))
        assert wait_until(lambda: self.node.count_publishers(topic) > 0), topic
        return log

    def publish(self, topic, msg):
        """Publish ``msg`` on ``topic`` once the planner subscribes to it."""
        publisher = self._publishers.get(topic)
        if publisher is None:
            publisher = self.node.create_publisher(type(msg), topic, RELIABLE)
            self._publishers[topic] = publisher
        assert wait_until(lambda: publisher.get_subscription_count() > 0), topic
        publisher.publish(msg)

    def now_ns(self):
        """Return the probe's clock, ns."""
        return self.node.get_clock().now().nanoseconds

    def set_parameters(self, planner, **parameters):
        """Set ``planner``'s parameters through its service -> list of SetParametersResult."""
        client = AsyncParameterClient(self.node, planner.get_fully_qualified_name())
        assert client.wait_for_services(5.0)
        future = client.set_parameters([Parameter(name.replace('__', '.'), value=value)
                                        for name, value in parameters.items()])
        assert wait_until(future.done)
        return future.result().results


def planner_command():
    """Return the command of the installed planner_node (as ``ros2 run`` finds it) or module."""
    for path in (Path(sys.prefix) / 'lib' / 'orientation_planner' / 'planner_node',
                 Path(sys.executable).parent / 'planner_node'):
        if path.exists():
            return [str(path)]
    return [sys.executable, '-m', 'orientation_planner.ros.node']


def header_stamps(log):
    """Return the header stamps (int ns) of a log from Probe.listen."""
    return [messages.to_ns(msg.header.stamp) for _, msg in log]


def common_span(*logs):
    """
    Return the logs from Probe.listen cut to the ticks that all of them span.

    Each subscription matches the node's publisher at its own instant, and the last messages
    may still be on their way: the first stamp all received, to the last all received.
    """
    logs = [list(log) for log in logs]
    spans = [header_stamps(log) for log in logs]
    assert all(spans), 'a log is empty'
    first, last = max(span[0] for span in spans), min(span[-1] for span in spans)
    cut = [[message for message, stamp in zip(log, span) if first <= stamp <= last]
           for log, span in zip(logs, spans)]
    assert len(cut[0]) >= 2, f'the logs span {len(cut[0])} common ticks'
    return cut


def missed_ticks(stamps, period):
    """Assert ``stamps`` (ns) lie on a grid of ``period`` ns, increasing; the ticks missing."""
    steps = np.diff(stamps)
    assert np.all(steps > 0) and np.all(steps % period == 0), np.unique(steps % period)
    return int(np.sum(steps // period - 1))


def diagnostics_of(log, planner):
    """Return the last DiagnosticStatus of ``planner``: its values, 'level' and 'message'."""
    name = planner.get_fully_qualified_name()
    for _, msg in reversed(log):
        for status in msg.status:
            if status.hardware_id == name:
                values = {kv.key: kv.value for kv in status.values}
                values.update(level=status.level, message=status.message)
                return values
    return None
