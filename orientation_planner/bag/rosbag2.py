"""
The rosbag2 format, as rosbag2 Jazzy's ``mcap`` storage plugin writes it, without rclpy.

What a bag's files carry besides the messages: the ``ros2msg`` schema of each type
(:func:`schema_text`), its RIHS01 type hash (:func:`type_hash`), the publishers' offered QoS as
channel metadata (:class:`OfferedQos`, :func:`qos_yaml`), and the bag's metadata
(:func:`bag_metadata`), written as ``metadata.yaml`` (:func:`write_metadata_yaml`) and as the
``rosbag2`` record that ends each file (:func:`rosbag2_record`). Message definitions and type
descriptions are read from the ament index (``share/<pkg>/msg``).
"""

import contextlib
from dataclasses import dataclass
import functools
import json
import os
from pathlib import Path
import re
from typing import Any, Iterable, Optional, Sequence

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError

__all__ = ['BagFileEntry', 'BagTopicEntry', 'DEFAULT_CHUNK_SIZE', 'METADATA_VERSION', 'OfferedQos',
           'ROS_DISTRO', 'bag_metadata', 'full_type', 'msg_type_of', 'qos_dicts',
           'qos_yaml', 'rosbag2_record', 'schema_text', 'type_hash', 'write_metadata_yaml']

METADATA_VERSION = 9
"""rosbag2 metadata format written: 9 is ROS 2 Jazzy's (QoS as a YAML list, enums as strings)."""

ROS_DISTRO = os.environ.get('ROS_DISTRO') or 'jazzy'

DEFAULT_CHUNK_SIZE = 768 * 1024
"""Uncompressed bytes a chunk may hold before it is closed: libmcap's default, as rosbag2 uses."""

_INT64_MAX = 2 ** 63 - 1
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}   # RMW_DURATION_INFINITE, as rmw reports it

# rosbag2's LocalMessageDefinitionSource (rosbag2_cpp) reads field types from a .msg text with
# this expression and skips these primitive types; names without a package are in the package
# of the file that names them ("Pose" in geometry_msgs/PoseStamped.msg is geometry_msgs/Pose).
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+', re.ASCII)
_PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring', 'time', 'duration'))
_PACKAGE_TYPENAME = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$')
_SEPARATOR = '=' * 80 + '\n'


# --------------------------------------------------------------------------------------------
# Schemas and type hashes
# --------------------------------------------------------------------------------------------

def _split_type(msg_type):
    """``'pkg/msg/Type'`` or ``'pkg/Type'`` -> ``('pkg', 'Type')``; ValueError otherwise."""
    match = _PACKAGE_TYPENAME.match(msg_type)
    if not match:
        raise ValueError(f'message type {msg_type!r}: expected pkg/msg/Type')
    return match.group(1), match.group(2)


def full_type(msg_type: str) -> str:
    """Return ``'pkg/msg/Type'`` of ``'pkg/msg/Type'`` or ``'pkg/Type'``; ValueError otherwise."""
    package, name = _split_type(msg_type)
    return f'{package}/msg/{name}'


def _interface_file(msg_type, suffix):
    """Path of ``share/<pkg>/msg/<Type><suffix>`` in the ament prefixes; ValueError if missing."""
    package, name = _split_type(msg_type)
    try:
        share = get_package_share_directory(package)
    except PackageNotFoundError:
        raise ValueError(f'message type {msg_type!r}: package {package!r} is not in '
                         f'AMENT_PREFIX_PATH') from None
    path = Path(share, 'msg', name + suffix)
    if not path.is_file():
        raise ValueError(f'message type {msg_type!r}: no {path}')
    return path


@functools.lru_cache(maxsize=None)
def _msg_text(msg_type):
    """Read the installed ``.msg`` file of ``msg_type`` verbatim, comments and all."""
    with open(_interface_file(msg_type, '.msg'), encoding='utf-8', newline='') as stream:
        return stream.read()


def _msg_dependencies(text, package):
    """Field types named in a .msg ``text``, in rosbag2's order (sorted, as its std::set)."""
    found = set()
    for match in _MSG_FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVE_TYPES:
            continue
        found.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(found)


@functools.lru_cache(maxsize=None)
def schema_text(msg_type: str) -> str:
    """
    Build the ``ros2msg`` schema of ``msg_type`` as rosbag2 Jazzy writes it into MCAP.

    rosbag2 (``rosbag2_cpp::LocalMessageDefinitionSource::get_full_text``) takes the type's
    installed ``share/<pkg>/msg/<Type>.msg`` verbatim (comments, blank lines, trailing spaces and
    all), then walks its field types depth first, each referenced type once, in sorted order of
    the names as written (``std_msgs/Header``; ``Pose`` in geometry_msgs means
    ``geometry_msgs/Pose``). Each dependency is appended as a newline, a line of 80 ``=``, a line
    ``MSG: <name as written>`` and that type's ``.msg`` text.

    Parameters
    ----------
    msg_type : str
        ``'pkg/msg/Type'`` (``'pkg/Type'`` accepted), e.g. ``'geometry_msgs/msg/PoseStamped'``.

    Returns
    -------
    str
        The schema text; encode as UTF-8 for the MCAP schema record.

    Raises
    ------
    ValueError
        The type or one of its dependencies has no ``.msg`` file in ``AMENT_PREFIX_PATH``.

    """
    seen = set()

    def append(name, depth):
        if depth <= 0:
            raise ValueError(f'message type {msg_type!r}: dependencies nest too deep')
        package, _ = _split_type(name)
        text = _msg_text(name)
        parts = [text]
        for dependency in _msg_dependencies(text, package):
            if dependency not in seen:
                seen.add(dependency)
                parts += ['\n', _SEPARATOR, f'MSG: {dependency}\n', append(dependency, depth - 1)]
        return ''.join(parts)

    return append(msg_type, 50)


@functools.lru_cache(maxsize=None)
def type_hash(msg_type: str) -> str:
    """
    Look up the RIHS01 type hash of ``msg_type``, as rosbag2 stores in ``topic_type_hash``.

    The hash is the one rosidl computed when the message package was built: it is read from the
    type description ``share/<pkg>/msg/<Type>.json`` installed beside the ``.msg`` file (its
    ``type_hashes`` entry for the type), never recomputed here.

    Parameters
    ----------
    msg_type : str
        ``'pkg/msg/Type'``.

    Returns
    -------
    str
        ``'RIHS01_'`` followed by 64 hex digits (SHA-256).

    Raises
    ------
    ValueError
        No type description file, or no hash for the type in it.

    """
    name = full_type(msg_type)
    with open(_interface_file(msg_type, '.json'), encoding='utf-8') as stream:
        description = json.load(stream)
    for entry in description.get('type_hashes', ()):
        if entry.get('type_name') == name:
            return entry['hash_string']
    raise ValueError(f'message type {msg_type!r}: no type hash in its type description')


def msg_type_of(message: Any) -> str:
    """``'pkg/msg/Type'`` of a generated ROS message instance (or class)."""
    cls = message if isinstance(message, type) else type(message)
    parts = cls.__module__.split('.')
    if len(parts) < 2 or parts[1] != 'msg':
        raise TypeError(f'{cls.__module__}.{cls.__qualname__} is not a ROS message type')
    return f'{parts[0]}/msg/{cls.__name__}'


# --------------------------------------------------------------------------------------------
# Offered QoS
# --------------------------------------------------------------------------------------------

# Effective values an rmw reports for a publisher whose profile leaves a policy to the system
# (rosbag2 records what the publisher's endpoint reports, never "system_default").
_REPORTED = {
    'history': {'system_default': 'keep_last'},
    'reliability': {'system_default': 'reliable', 'best_available': 'reliable'},
    'durability': {'system_default': 'volatile', 'best_available': 'transient_local'},
    'liveliness': {'system_default': 'automatic', 'best_available': 'automatic'},
}


@dataclass(slots=True, frozen=True)
class OfferedQos:
    """
    A publisher's offered QoS as rosbag2 records it: plain strings and integers.

    Policies are the lower-case names rmw reports (``keep_last``, ``reliable``,
    ``best_effort``, ``volatile``, ``transient_local``, ``automatic``, ...); durations are ns,
    0 meaning unspecified (recorded as infinite). The defaults are rclpy's
    ``QoSProfile(depth=10)`` as a publisher reports it.
    """

    history: str = 'keep_last'
    depth: int = 10
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline_ns: int = 0
    lifespan_ns: int = 0
    liveliness: str = 'automatic'
    liveliness_lease_duration_ns: int = 0
    avoid_ros_namespace_conventions: bool = False

    @classmethod
    def of(cls, profile: Any) -> 'OfferedQos':
        """
        Take an OfferedQos as it is, or convert a QoS profile such as rclpy's ``QoSProfile``.

        A profile is read by its attributes only: policies (``history``, ``reliability``,
        ``durability``, ``liveliness``) as enums with a ``name``, durations (``deadline``,
        ``lifespan``, ``liveliness_lease_duration``) with ``nanoseconds``, ``depth`` and
        ``avoid_ros_namespace_conventions``. A policy left to the system becomes the value an
        rmw reports for it.
        """
        if isinstance(profile, cls):
            return profile

        def policy(name):
            value = getattr(profile, name).name.lower()
            return _REPORTED[name].get(value, value)
        return cls(policy('history'), int(profile.depth), policy('reliability'),
                   policy('durability'), profile.deadline.nanoseconds,
                   profile.lifespan.nanoseconds, policy('liveliness'),
                   profile.liveliness_lease_duration.nanoseconds,
                   bool(profile.avoid_ros_namespace_conventions))

    def as_dict(self) -> dict:
        """Map as rosbag2 (metadata version 9) does, keys in rosbag2's order."""
        return {
            'history': self.history,
            'depth': int(self.depth),
            'reliability': self.reliability,
            'durability': self.durability,
            'deadline': _duration(self.deadline_ns),
            'lifespan': _duration(self.lifespan_ns),
            'liveliness': self.liveliness,
            'liveliness_lease_duration': _duration(self.liveliness_lease_duration_ns),
            'avoid_ros_namespace_conventions': bool(self.avoid_ros_namespace_conventions),
        }


def _duration(nanoseconds):
    """Map ns to ``{'sec', 'nsec'}``; 0 (unspecified) maps to rmw's infinite."""
    if nanoseconds <= 0 or nanoseconds >= _INT64_MAX:
        return dict(_INFINITE)
    return {'sec': nanoseconds // 10 ** 9, 'nsec': nanoseconds % 10 ** 9}


def qos_dicts(qos_profiles: Iterable[Any]) -> list[dict]:
    """Map profiles (see :meth:`OfferedQos.of`) as rosbag2 (metadata version 9) does."""
    return [OfferedQos.of(profile).as_dict() for profile in qos_profiles]


def qos_yaml(qos_profiles: Iterable[Any]) -> str:
    r"""
    Write the ``offered_qos_profiles`` channel metadata: a YAML list, one map per publisher.

    The form is rosbag2 Jazzy's (metadata version 9), byte for byte: block style as yaml-cpp
    emits it, no trailing newline; policies as lower-case strings (``keep_last``, ``reliable``,
    ``transient_local``, ``automatic``); durations as ``sec``/``nsec`` maps. A policy or duration
    the profile leaves to the system is written as the value an rmw reports for a publisher
    (``reliable``, ``volatile``, ``keep_last``, ``automatic``; infinite = sec 9223372036, nsec
    854775807), since rosbag2 records the endpoint's reported QoS.

    Parameters
    ----------
    qos_profiles : iterable of OfferedQos or QoS profiles (see :meth:`OfferedQos.of`)
        One profile per publisher of the topic.

    Returns
    -------
    str
        E.g. ``'- history: keep_last\n  depth: 10\n  reliability: reliable\n...'``.

    """
    return _yaml(qos_dicts(qos_profiles), 0)


# --------------------------------------------------------------------------------------------
# YAML in yaml-cpp's block style (what rosbag2 writes). Not PyYAML: its double-quoted escapes
# differ (\xE4 where this writes \u00e4), so non-ASCII names would change the files' bytes.
# --------------------------------------------------------------------------------------------

_PLAIN = re.compile(r'^[A-Za-z_/][A-Za-z0-9_./\-]*$')
_YAML_WORDS = frozenset(('null', 'true', 'false', 'yes', 'no', 'on', 'off', 'y', 'n', '~'))


def _scalar(value):
    if value is None:
        return '~'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    text = str(value)
    if _PLAIN.match(text) and text.lower() not in _YAML_WORDS:
        return text
    return json.dumps(text)      # a double-quoted YAML scalar ('""' for the empty string)


def _yaml(value, indent):
    """Emit dicts, lists and scalars in block style, sequences indented under their key."""
    pad = ' ' * indent
    lines = []
    if isinstance(value, dict):
        for key, item in value.items():
            lines.append(_yaml_entry(f'{pad}{_scalar(key)}:', item, indent))
    else:
        for item in value:
            if isinstance(item, dict) and item:
                body = _yaml(item, indent + 2)
                lines.append(f'{pad}- {body[indent + 2:]}')
            elif isinstance(item, list) and item:
                body = _yaml(item, indent + 2)
                lines.append(f'{pad}- {body[indent + 2:]}')
            else:
                lines.append(f'{pad}- {_inline(item)}')
    return '\n'.join(lines)


def _inline(value):
    if isinstance(value, dict):
        return '{}'
    if isinstance(value, list):
        return '[]'
    return _scalar(value)


def _yaml_entry(head, item, indent):
    if isinstance(item, (dict, list)) and item:
        return head + '\n' + _yaml(item, indent + 2)
    return f'{head} {_inline(item)}'


# --------------------------------------------------------------------------------------------
# The bag's metadata (metadata.yaml, and the rosbag2 record of each file)
# --------------------------------------------------------------------------------------------

@dataclass
class BagFileEntry:
    """One file of a bag, for its metadata: name in the bag, log_time range (ns), messages."""

    name: str
    start: Optional[int]        # None: no messages
    end: Optional[int]
    count: int


@dataclass
class BagTopicEntry:
    """One topic of a bag, for its metadata: type, offered QoS (as :func:`qos_dicts` maps it)."""

    name: str
    msg_type: str               # 'pkg/msg/Type'
    qos: list                   # dicts, rosbag2's keys (version 9)
    hash: str                   # RIHS01 type hash
    count: int                  # messages in the bag


def bag_metadata(files: Sequence[BagFileEntry], topics: Sequence[BagTopicEntry]) -> dict:
    """Build rosbag2's ``BagMetadata`` (version 9, storage mcap) of a bag's files and topics."""
    starts = [file.start for file in files if file.start is not None]
    ends = [file.end for file in files if file.end is not None]
    start = min(starts) if starts else _INT64_MAX
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': max(ends) - start if starts else 0},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(file.count for file in files),
        'topics_with_message_count': [{
            'topic_metadata': {
                'name': topic.name,
                'type': topic.msg_type,
                'serialization_format': 'cdr',
                'offered_qos_profiles': topic.qos,
                'type_description_hash': topic.hash,
            },
            'message_count': topic.count,
        } for topic in topics],
        'compression_format': '',   # chunk compression belongs to the storage plugin
        'compression_mode': '',
        'relative_file_paths': [file.name for file in files],
        'files': [{
            'path': file.name,
            'starting_time': {'nanoseconds_since_epoch': _INT64_MAX if file.start is None
                              else file.start},
            'duration': {'nanoseconds': 0 if file.start is None else file.end - file.start},
            'message_count': file.count,
        } for file in files],
        'custom_data': None,
        'ros_distro': ROS_DISTRO,
    }


def rosbag2_record(metadata: dict) -> dict[str, str]:
    """Make the ``rosbag2`` metadata record rosbag2 ends each file with, of ``bag_metadata``."""
    return {'serialized_metadata': _yaml(metadata, 0) + '\n', 'ROS_DISTRO': ROS_DISTRO}


def write_metadata_yaml(directory: Path, metadata: dict) -> None:
    """
    Write ``directory/metadata.yaml`` as rosbag2 does, from ``bag_metadata``; atomically.

    The text goes to ``metadata.yaml.tmp``, is fsynced and renamed over ``metadata.yaml``. If
    that fails (a full disk) the temporary file is removed and the error raised.
    """
    text = _yaml({'rosbag2_bagfile_information': metadata}, 0) + '\n'
    target = Path(directory) / 'metadata.yaml'
    temporary = target.with_name('metadata.yaml.tmp')
    try:
        with open(temporary, 'w', encoding='utf-8') as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, target)
    finally:                            # after the rename there is nothing left to remove
        with contextlib.suppress(OSError):
            temporary.unlink(missing_ok=True)
