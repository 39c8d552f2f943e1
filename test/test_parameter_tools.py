"""
The node's parameters as ROS tools read and set them, and the node as launched and remapped.

``ros2 param get/dump/describe`` are the rcl_interfaces services, called here from a client
node; ``-p rate_hz:=200`` and a params file are the node's own command line. ros2launch is not
installed: the launch file runs against stand-ins of the launch API that record what it passes,
and the node is started with the command line launch_ros builds from that.
"""

import importlib.util
import os
import signal
import subprocess
import sys
import types

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
import numpy as np
from orientation_planner.bag.reader import read_log
from orientation_planner.bag.records import PARAMETERS_METADATA, read_parameters
from orientation_planner.core.config import DEFAULTS
from orientation_planner.errors import PlanningError
from orientation_planner.ros import messages
from orientation_planner.ros.node import PlannerNode
import pytest
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import (DescribeParameters, GetParameters, GetParameterTypes,
                                ListParameters)
from rclpy.parameter import Parameter
from ros_fixtures import (call_service, header_stamps, missed_ticks, planner_executable,
                          wait_until)
import yaml

pytestmark = pytest.mark.ros

NS = messages.NS
REPOSITORY = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: The ParameterType each parameter must have, from the type of its default.
TYPES = {name: {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
                float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
                tuple: ParameterType.PARAMETER_DOUBLE_ARRAY}[type(default)]
         for name, default in DEFAULTS.items()}
UNSET_LISTS = ('arc.center', 'arc.via', 'initial_pose', 'waypoint_times')
START_TIMEOUT = 30.0        # s for a planner process to come up on a loaded host


def _call(node, service_type, name, request):
    """Call service ``name`` from ``node`` (spun by the test's executor) -> its response."""
    client = node.create_client(service_type, name)
    try:
        assert client.wait_for_service(timeout_sec=10.0), name
        return call_service(client, request)
    finally:
        node.destroy_client(client)


def test_every_parameter_has_a_typed_value_for_get_dump_and_describe(ros):
    assert all(DEFAULTS[name] == () for name in UNSET_LISTS)
    ros.planner('/tools')
    node = ros.probe('/tools').node
    service = '/tools/orientation_planner/'
    names = _call(node, ListParameters, service + 'list_parameters',
                  ListParameters.Request()).result.names       # what ros2 param dump lists
    assert set(DEFAULTS) | {'use_sim_time'} <= set(names)     # and rclpy's own
    values = _call(node, GetParameters, service + 'get_parameters',
                   GetParameters.Request(names=names)).values
    assert len(values) == len(names)        # one request naming them all, as dump sends it
    assert ParameterType.PARAMETER_NOT_SET not in {value.type for value in values}
    types = _call(node, GetParameterTypes, service + 'get_parameter_types',
                  GetParameterTypes.Request(names=names)).types
    descriptors = _call(node, DescribeParameters, service + 'describe_parameters',
                        DescribeParameters.Request(names=names)).descriptors
    by_name = dict(zip(names, zip(values, types, descriptors)))
    for name, expected in TYPES.items():
        value, kind, descriptor = by_name[name]
        assert value.type == kind == descriptor.type == expected, name
    for name in UNSET_LISTS:
        assert list(by_name[name][0].double_array_value) == [], name
    assert by_name['initial_pose'][2].read_only and by_name['twist_frame'][2].read_only
    assert not by_name['arc.center'][2].read_only
    assert by_name['rate_hz'][2].floating_point_range[0].to_value == 2000.0


def test_integers_are_taken_for_doubles_at_start_and_at_run_time(ros):
    planner = ros.planner('/ints', rate_hz=200, helix__center=[0, 0, 1],
                          initial_pose=[0, 0, 0, 0, 0, 0, 1])
    for name, value in (('rate_hz', 200.0), ('helix.center', [0.0, 0.0, 1.0]),
                        ('initial_pose', [0.0] * 6 + [1.0])):
        parameter = planner.get_parameter(name)
        assert parameter.value == value and parameter.type_.value == TYPES[name], name
    assert planner._params.config.rate_hz == 200.0
    probe = ros.probe('/ints')
    poses = probe.listen(PoseStamped, 'pose')
    assert wait_until(lambda: len(poses) >= 20)
    stamps = header_stamps(poses)
    missed_ticks(stamps, NS // 200)         # on the 5 ms grid, and ticks 5 ms apart:
    assert np.diff(stamps).min() == NS // 200

    done = probe.set_parameters(planner, rate_hz=50, waypoint_times=[], arc__center=[1, 2, 3])
    assert [r.successful for r in done] == [True] * 3, done
    assert planner.get_parameter('rate_hz').value == 50.0
    assert planner.get_parameter('arc.center').value == [1.0, 2.0, 3.0]
    assert planner.get_parameter('waypoint_times').type_.value == TYPES['waypoint_times']
    assert planner._params.config.rate_hz == 50.0
    refused = probe.set_parameters(planner, rate_hz='50') + probe.set_parameters(
        planner, rate_hz=True) + probe.set_parameters(planner, helix__center=['0', '0', '1'])
    assert not any(r.successful for r in refused), refused
    assert all('Wrong parameter type' in r.reason for r in refused), refused
    assert planner.get_parameter('rate_hz').value == 50.0


def test_a_number_given_no_value_is_a_bad_parameter(ros):
    # YAML `rate_hz: []` (or `~`) arrives without a type: refused by name, not a traceback.
    with pytest.raises(PlanningError, match=r'rate_hz: no value given .*float like 100\.0'):
        PlannerNode(namespace='/no_value', context=ros.context,
                    parameter_overrides=[Parameter('rate_hz')])


def _run_planner(ros, arguments, listen_to, record_dir=None):
    """
    Start planner_node with ``arguments``; return (pose stamps ns, last diagnostics, stderr).

    A probe at the root listens to ``listen_to`` until 30 poses came, then SIGINT stops it.
    """
    process = subprocess.Popen(planner_executable() + arguments, env=dict(os.environ),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        probe = ros.probe('/')
        assert wait_until(lambda: probe.node.count_publishers(listen_to), timeout=START_TIMEOUT)
        poses = probe.listen(PoseStamped, listen_to)
        diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
        assert wait_until(lambda: len(poses) >= 30 and diagnostics, timeout=10.0)
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=10.0)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, err
    status = diagnostics[-1][1].status[0]
    values = {kv.key: kv.value for kv in status.values}
    values['hardware_id'] = status.hardware_id
    return header_stamps(poses), values, err


def test_remapped_and_integer_typed_on_the_command_line(ros):
    stamps, values, err = _run_planner(ros, [
        '--ros-args', '-r', '__ns:=/l1', '-r', 'pose:=/l1/robot_pose', '-p', 'rate_hz:=200',
        '-p', 'initial_pose:=[0, 0, 0, 0, 0, 0, 1]', '-p', 'record:=false'], '/l1/robot_pose')
    assert 'serving /l1/robot_pose at 200 Hz' in err, err
    assert values['pose_topic'] == '/l1/robot_pose' and values['twist_topic'] == '/l1/twist'
    assert values['hardware_id'] == '/l1/orientation_planner' and float(values['rate_hz']) == 200
    missed_ticks(stamps, NS // 200)         # on the 5 ms grid, and ticks 5 ms apart:
    assert np.diff(stamps).min() == NS // 200


class _Substitution:
    """Stand-in of launch.substitutions.LaunchConfiguration: a launch argument by name."""

    def __init__(self, name):
        self.name = name


class _Action:
    """Stand-in of a launch action or description: records what it was given."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _launched_node(monkeypatch, **arguments):
    """
    Run launch/planner_launch.py against stand-ins; return the Node's kwargs, resolved.

    ``arguments`` are given as on the ``ros2 launch`` command line; the others take the
    defaults the launch file declares. The package's share directory is the repository, which
    holds config/ as setup.py installs it.
    """
    class DeclareLaunchArgument(_Action):
        pass

    class Node(_Action):
        pass
    stand_ins = {'launch': {'LaunchDescription': _Action},
                 'launch.actions': {'DeclareLaunchArgument': DeclareLaunchArgument},
                 'launch.substitutions': {'LaunchConfiguration': _Substitution},
                 'launch_ros': {}, 'launch_ros.actions': {'Node': Node},
                 'ament_index_python.packages': {
                     'get_package_share_directory': lambda package: REPOSITORY}}
    for name, attributes in stand_ins.items():
        module = types.ModuleType(name)
        module.__dict__.update(attributes)
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location(
        'planner_launch', os.path.join(REPOSITORY, 'launch', 'planner_launch.py'))
    launch_file = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(launch_file)
    actions, = launch_file.generate_launch_description().args
    values = {a.args[0]: a.kwargs['default_value'] for a in actions
              if isinstance(a, DeclareLaunchArgument)}
    values.update(arguments)

    def resolve(item):
        if isinstance(item, _Substitution):
            return values[item.name]
        if isinstance(item, (list, tuple)):
            return type(item)(resolve(x) for x in item)
        return {k: resolve(v) for k, v in item.items()} if isinstance(item, dict) else item
    node, = (a for a in actions if isinstance(a, Node))
    return resolve(node.kwargs)


def _ros_arguments(node):
    """Return the arguments launch_ros gives a Node action's process (a dict: as -p)."""
    arguments = ['--ros-args', '-r', f'__node:={node["name"]}']
    if node['namespace']:
        arguments += ['-r', f'__ns:={node["namespace"]}']
    for entry in node['parameters']:
        arguments += (['--params-file', entry] if isinstance(entry, str) else
                      [x for name, value in entry.items() for x in ('-p', f'{name}:={value}')])
    for source, target in node['remappings']:
        arguments += ['-r', f'{source}:={target}']
    return arguments


def test_the_launch_file_passes_the_shipped_parameters(monkeypatch):
    node = _launched_node(monkeypatch)
    assert node['executable'] == 'planner_node' and node['name'] == 'orientation_planner'
    assert node['namespace'] == '' and node['parameters'][0] == os.path.join(
        REPOSITORY, 'config', 'planner.yaml')
    assert node['remappings'] == [('waypoints', 'waypoints'), ('pose', 'pose')]
    node = _launched_node(monkeypatch, namespace='/l1', pose_topic='/l1/robot_pose')
    assert node['namespace'] == '/l1' and ('pose', '/l1/robot_pose') in node['remappings']


def test_launched_under_a_namespace_the_params_file_applies(ros, monkeypatch, tmp_path):
    """The shipped file with rate_hz 50 and a record_dir, launched with namespace:=/l1."""
    shipped = _launched_node(monkeypatch)['parameters'][0]
    document = yaml.safe_load(open(shipped, encoding='utf-8'))
    (values,) = (entry['ros__parameters'] for entry in document.values())
    assert values['rate_hz'] != 50 and values['record'] is True
    values.update(rate_hz=50, record_dir=str(tmp_path / 'bags'))     # 50 as users type it
    derived = tmp_path / 'planner.yaml'
    derived.write_text(yaml.safe_dump(document), encoding='utf-8')
    node = _launched_node(monkeypatch, namespace='/l1', params_file=str(derived))
    arguments = _ros_arguments(node) + ['-p', 'initial_pose:=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]']
    stamps, diagnostics, err = _run_planner(ros, arguments, '/l1/pose')
    assert 'serving /l1/pose at 50 Hz' in err, err
    assert diagnostics['hardware_id'] == '/l1/orientation_planner'
    # 20 ms apart on the grid: the file's rate, not the declared default of 100 Hz.
    missed_ticks(stamps, NS // 50)          # on the 20 ms grid, and ticks 20 ms apart:
    assert np.diff(stamps).min() == NS // 50
    bag, = (tmp_path / 'bags').iterdir()
    recorded = read_parameters(read_log(bag).metadata[PARAMETERS_METADATA])
    assert recorded['rate_hz'] == 50.0 and recorded['record_dir'] == str(tmp_path / 'bags')
