"""The rosbag2 format: schemas, type hashes and QoS against rosbag2's own recording and by hand."""

import copy
import hashlib
import json
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from mcap.reader import make_reader
from orientation_planner.bag.rosbag2 import full_type, OfferedQos, qos_yaml, schema_text, type_hash
import pytest
from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)
import yaml

REPO = Path(__file__).resolve().parents[1]
NAV2 = REPO.parent / 'shared' / 'data' / 'nav2_turtlebot.mcap'
if not NAV2.exists():
    NAV2 = Path('/work/shared/data/nav2_turtlebot.mcap')
SEPARATOR = '=' * 80
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: The types the planner node records.
NODE_TYPES = ('diagnostic_msgs/msg/DiagnosticArray', 'geometry_msgs/msg/AccelStamped',
              'geometry_msgs/msg/PoseArray', 'geometry_msgs/msg/PoseStamped',
              'geometry_msgs/msg/TwistStamped', 'nav_msgs/msg/Path',
              'visualization_msgs/msg/MarkerArray')

needs_nav2 = pytest.mark.skipif(not NAV2.exists(), reason=f'reference recording {NAV2} missing')


def msg_file(msg_type):
    """Text of an installed ``.msg`` file, ``msg_type`` as ``pkg/Type`` or ``pkg/msg/Type``."""
    package, name = msg_type.split('/')[0], msg_type.split('/')[-1]
    share = Path(get_package_share_directory(package))
    return (share / 'msg' / f'{name}.msg').read_bytes().decode('utf-8')


def installed(msg_type):
    """Tell whether the type's package is in the ament prefixes."""
    try:
        msg_file(msg_type)
    except Exception:                   # noqa: B902 - PackageNotFoundError, OSError
        return False
    return True


def nav2_summary():
    """Summary of the rosbag2 reference recording."""
    with open(NAV2, 'rb') as stream:
        return make_reader(stream).get_summary()


# --------------------------------------------------------------------------------------------
# Schemas, hashes and QoS against rosbag2's own recording, and against the rule by hand
# --------------------------------------------------------------------------------------------

@needs_nav2
def test_schema_text_equals_rosbag2s():
    compared = 0
    for schema in nav2_summary().schemas.values():
        assert schema.encoding == 'ros2msg'
        if installed(schema.name):
            assert schema_text(schema.name).encode() == schema.data, schema.name
            compared += 1
        # every section, dependencies included, is an installed .msg file verbatim
        sections = schema.data.decode().split('\n' + SEPARATOR + '\n')
        for section in sections[1:]:
            first, _, text = section.partition('\n')
            assert first.startswith('MSG: ') and '/msg/' not in first
            if installed(first[5:]):
                assert text == msg_file(first[5:])
    assert compared >= 2    # nav_msgs/msg/Odometry, geometry_msgs/msg/PoseWithCovarianceStamped


def test_schema_text_by_hand():
    # geometry_msgs/PoseStamped.msg names std_msgs/Header and Pose (= geometry_msgs/Pose);
    # rosbag2 walks them in sorted order, depth first, each type once.
    order = ['geometry_msgs/Pose', 'geometry_msgs/Point', 'geometry_msgs/Quaternion',
             'std_msgs/Header', 'builtin_interfaces/Time']
    expected = msg_file('geometry_msgs/PoseStamped')
    for name in order:
        expected += f'\n{SEPARATOR}\nMSG: {name}\n' + msg_file(name)
    assert schema_text('geometry_msgs/msg/PoseStamped') == expected
    assert expected.startswith('# A Pose with reference coordinate frame and timestamp\n')
    assert expected.count('MSG: ') == 5
    # a type no other type names twice: Header appears once in Path although every pose has one
    assert schema_text('nav_msgs/msg/Path').count('MSG: std_msgs/Header\n') == 1
    assert schema_text('builtin_interfaces/msg/Time') == msg_file('builtin_interfaces/Time')
    with pytest.raises(ValueError, match='no_such_pkg'):
        schema_text('no_such_pkg/msg/Thing')


@needs_nav2
def test_type_hash_equals_rosbag2s():
    summary = nav2_summary()
    compared = 0
    for channel in summary.channels.values():
        name = summary.schemas[channel.schema_id].name
        if installed(name):
            assert type_hash(name) == channel.metadata['topic_type_hash']
            compared += 1
    assert compared >= 2


@pytest.mark.parametrize('msg_type', NODE_TYPES)
def test_type_hash_is_rosidls(msg_type):
    # RIHS01 (REP 2011 / rosidl_generator_type_description): SHA-256 of the type description
    # without default values, as compact JSON with ', ' and ': ' separators.
    package, _, name = msg_type.split('/')
    path = Path(get_package_share_directory(package), 'msg', f'{name}.json')
    description = copy.deepcopy(json.loads(path.read_text())['type_description_msg'])
    for td in [description['type_description'], *description['referenced_type_descriptions']]:
        for field in td['fields']:
            del field['default_value']
    text = json.dumps(description, separators=(', ', ': '), ensure_ascii=True)
    assert type_hash(msg_type) == 'RIHS01_' + hashlib.sha256(text.encode()).hexdigest()


@needs_nav2
def test_qos_yaml_equals_rosbag2s():
    channels = {c.topic: c.metadata['offered_qos_profiles']
                for c in nav2_summary().channels.values()}
    assert qos_yaml([QoSProfile(depth=10)]) == channels['/odom']
    assert qos_yaml([LATCHED]) == channels['/amcl_pose'] == channels['/tf_static']
    assert qos_yaml([QoSProfile(depth=10), QoSProfile(depth=100),
                     QoSProfile(depth=100)]) == channels['/tf']


def test_qos_yaml_policies():
    profile = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    profile.deadline = Duration(seconds=1.5)
    (loaded,) = yaml.safe_load(qos_yaml([profile]))
    assert loaded['reliability'] == 'best_effort' and loaded['depth'] == 5
    assert loaded['deadline'] == {'sec': 1, 'nsec': 500_000_000}


def test_offered_qos_defaults_are_a_depth_10_profile():
    assert OfferedQos.of(QoSProfile(depth=10)) == OfferedQos()
    assert qos_yaml([OfferedQos()]) == qos_yaml([QoSProfile(depth=10)])
    assert OfferedQos.of(LATCHED) == OfferedQos(depth=1, durability='transient_local')


def test_offered_qos_of_a_profile_is_what_rmw_reports():
    profile = QoSProfile(depth=3, history=HistoryPolicy.SYSTEM_DEFAULT,
                         reliability=ReliabilityPolicy.BEST_AVAILABLE,
                         durability=DurabilityPolicy.BEST_AVAILABLE,
                         liveliness=LivelinessPolicy.MANUAL_BY_TOPIC,
                         lifespan=Duration(nanoseconds=7), avoid_ros_namespace_conventions=True)
    offered = OfferedQos.of(profile)
    assert offered == OfferedQos('keep_last', 3, 'reliable', 'transient_local', 0, 7,
                                 'manual_by_topic', 0, True)
    assert OfferedQos.of(offered) is offered
    assert qos_yaml([offered]) == qos_yaml([profile])
    (loaded,) = yaml.safe_load(qos_yaml([offered]))
    assert loaded['lifespan'] == {'sec': 0, 'nsec': 7}
    assert loaded['deadline'] == {'sec': 9223372036, 'nsec': 854775807}


def test_type_names():
    assert full_type('geometry_msgs/Pose') == full_type('geometry_msgs/msg/Pose') == \
        'geometry_msgs/msg/Pose'
    with pytest.raises(ValueError, match='expected pkg/msg/Type'):
        full_type('Pose')
