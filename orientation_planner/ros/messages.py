"""
ROS messages <-> numpy arrays: the one module that knows ROS's x, y, z, w quaternion order.

Inside the project a quaternion is (w, x, y, z); ROS messages carry x, y, z, w. Inputs are read
straight from their CDR bytes (a raw subscription: rclpy's deserialisation is far slower). The
per-tick pose, twist and accel are packed straight into CDR bytes (:class:`StateCdr`), since the
node publishes them up to 1000 times a second; planned_path and planned_trajectory are packed
as CDR too (:func:`path_cdr`, :func:`trajectory_cdr`), the other outputs built as message objects.
Times are int nanoseconds of the node clock at this edge (bench/results/costs.md: the costs).
"""

from dataclasses import dataclass, field
from enum import Enum
from operator import itemgetter
import struct

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, Transform
from nav_msgs.msg import Path
import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import ColorRGBA
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from ..core import quaternion as quat
from ..core.kernels import pose_array_header, PoseArrayHeader, split_poses
from ..core.replan import NS, Waypoints
from ..errors import PlanningError
from ..core.trajectory import StartState, TrajectorySample
from ..core.waypoints import EndRates

#: Columns of a sample row (see :func:`sample_rows`).
ROW_FIELDS = ('px', 'py', 'pz', 'qw', 'qx', 'qy', 'qz', 'vx', 'vy', 'vz', 'wx', 'wy', 'wz',
              'ax', 'ay', 'az', 'alpha_x', 'alpha_y', 'alpha_z')


def _columns(first: str, last: str) -> slice:
    """Return the columns of a sample row from field ``first`` to field ``last``."""
    return slice(ROW_FIELDS.index(first), ROW_FIELDS.index(last) + 1)


POSITION, ORIENTATION = _columns('px', 'pz'), _columns('qw', 'qz')
VELOCITY, OMEGA = _columns('vx', 'vz'), _columns('wx', 'wz')
VECTORS = _columns('vx', 'alpha_z')      # twist (v, omega), then accel (a, alpha)
#: The columns of a geometry_msgs/Pose in its order: position, then orientation x, y, z, w.
POSE = [ROW_FIELDS.index(name) for name in ('px', 'py', 'pz', 'qx', 'qy', 'qz', 'qw')]
_pose_values = itemgetter(*POSE)
_XYZW = [1, 2, 3, 0]        # wxyz -> xyzw columns
_WXYZ = [3, 0, 1, 2]        # xyzw -> wxyz columns
_AXIS_COLORS = ((1.0, 0.0, 0.0), (0.0, 0.8, 0.0), (0.0, 0.3, 1.0))   # x red, y green, z blue


# --- time --------------------------------------------------------------------------------------

def to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time -> int ns."""
    return stamp.sec * NS + stamp.nanosec


def to_stamp(ns: int) -> Time:
    """Int ns -> builtin_interfaces/Time."""
    sec, nanosec = divmod(int(ns), NS)
    return Time(sec=sec, nanosec=nanosec)


def to_seconds(stamp: Time) -> float:
    """builtin_interfaces/Time -> float s."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_text(ns: int) -> str:
    """Int ns -> exact decimal seconds, e.g. '12.000500000'."""
    sign, ns = ('-', -ns) if ns < 0 else ('', ns)
    return f'{sign}{ns // NS}.{ns % NS:09d}'


def seconds_ns(text: str) -> int:
    """Exact decimal seconds as seconds_text writes them (diagnostics times) -> int ns."""
    sign, text = (-1, text[1:]) if text.startswith('-') else (1, text)
    seconds, _, fraction = text.partition('.')
    return sign * (int(seconds) * NS + int(fraction.ljust(9, '0')))


# --- inputs ------------------------------------------------------------------------------------

def _split_poses(rows):
    """Rows (n, 7) of x, y, z, qx, qy, qz, qw -> positions (n, 3), orientations (n, 4) wxyz."""
    return split_poses(np.asarray(rows, dtype=float))


def _pose_row(pose):
    p, o = pose.position, pose.orientation
    return (p.x, p.y, p.z, o.x, o.y, o.z, o.w)


class _Cdr:
    """A cursor over plain (XCDR1) CDR bytes, as Fast DDS sends ROS messages."""

    class Unsupported(Exception):
        """Another encapsulation: let rclpy deserialise."""

    def __init__(self, data):
        self.data = memoryview(data).cast('B')
        if len(self.data) < 4 or self.data[0] != 0 or self.data[1] not in (0, 1):
            raise self.Unsupported
        self.order = '<' if self.data[1] else '>'
        self.offset = 4                   # alignment counts from the end of this header

    def _take(self, size, count=1):
        if count:                         # an empty sequence has no padding
            self.offset += -(self.offset - 4) % size
        start = self.offset
        self.offset += size * count
        if self.offset > len(self.data):
            raise PlanningError(f'waypoints: message truncated at byte {start}')
        return start

    def uint32(self):
        return struct.unpack_from(self.order + 'I', self.data, self._take(4))[0]

    def stamp_ns(self):
        sec, nanosec = struct.unpack_from(self.order + 'iI', self.data, self._take(4, 2))
        return sec * NS + nanosec

    def header(self):
        """Read a std_msgs/Header -> (stamp ns, frame_id): one unpack of stamp and length."""
        start = self._take(4, 3)        # sec, nanosec and the frame_id's length, 4-aligned
        sec, nanosec, size = struct.unpack_from(self.order + 'iII', self.data, start)
        return sec * NS + nanosec, self._text(size)

    def string(self):
        return self._text(self.uint32())

    def _text(self, size):
        start = self._take(1, size)
        return bytes(self.data[start:start + max(size - 1, 0)]).decode('utf-8', 'replace')

    def skip_string(self):
        self._take(1, self.uint32())

    def doubles(self, count):
        start = self._take(8, count)
        return np.frombuffer(self.data, self.order + 'f8', count, start)

    def duration_ns(self):
        return self.stamp_ns()              # builtin_interfaces/Duration: int32 sec, uint32 ns


def _deserialize(data, msg_type):
    """Let rclpy deserialise bytes of another encapsulation; PlanningError if it cannot."""
    try:
        return deserialize_message(bytes(data), msg_type)
    except Exception as error:      # noqa: B902 - rclpy raises RMWError and others for bad bytes
        raise PlanningError(f'waypoints: {len(data)} bytes are not a {msg_type.__name__} '
                            f'({type(error).__name__})') from None


class InputKind(Enum):
    """The message type of an input, as its CDR bytes are sized and read."""

    POSE_ARRAY = 'geometry_msgs/msg/PoseArray'
    PATH = 'nav_msgs/msg/Path'
    TRAJECTORY = 'trajectory_msgs/msg/MultiDOFJointTrajectory'


@dataclass(frozen=True)
class InputExtent:
    """
    The size of an input as its CDR bytes give it, read without decoding it.

    size: bytes, the encapsulation header included; poses: the length of its ``poses`` (a
    MultiDOFJointTrajectory: ``points``) sequence, None when the bytes are not plain CDR or end
    before it; joints: a MultiDOFJointTrajectory's ``joint_names`` count, else None; header: a
    PoseArray's as ``kernels.pose_array_header`` reads it (None where it does not), for the
    direct path (ros/direct.py) not to read it again.
    """

    size: int
    poses: int | None = None
    joints: int | None = None
    header: PoseArrayHeader | None = field(default=None, compare=False, repr=False)


def input_extent(data: bytes, kind: InputKind = InputKind.POSE_ARRAY) -> InputExtent:
    """Read the pose (point) count of an input's CDR bytes after their header (never raises)."""
    if kind is InputKind.POSE_ARRAY:
        header = pose_array_header(data)    # compiled, nothing decoded (None: read below)
        if header is not None:
            return InputExtent(len(data), header.count, header=header)
    joints = None
    try:
        cdr = _Cdr(data)
        cdr.stamp_ns()
        cdr.skip_string()
        if kind is InputKind.TRAJECTORY:
            joints = cdr.uint32()
            for _ in range(min(joints, 1)):         # more are refused: their count is enough
                cdr.skip_string()
            if joints > 1:
                return InputExtent(len(data), None, joints)
        return InputExtent(len(data), cdr.uint32(), joints)
    except (_Cdr.Unsupported, PlanningError):
        return InputExtent(len(data), None, joints)


#: Bytes of a MultiDOFJointTrajectoryPoint of one joint at most (it starts 4-aligned): for
#: transforms, velocities and accelerations a count, padding to 8 and one Transform (7 float64)
#: or Twist (6), then time_from_start.
_POINT_BYTES = (4 + 4 + 7 * 8) + 2 * (4 + 4 + 6 * 8) + 8


def largest_input(poses: int, frame_bytes: int, kind: bool | InputKind) -> int:
    """
    Bytes that an input of ``poses`` poses (points) takes at most as plain CDR.

    ``kind``: the InputKind, or True for a Path and False for a PoseArray. With every frame id
    (and a trajectory's one joint name) at most ``frame_bytes`` long: the encapsulation header,
    the header (stamp, frame id), the count, 7 float64 a pose and for a Path each pose's header,
    or a trajectory's joint name and its points of one joint (_POINT_BYTES), with the largest
    alignment padding before each part and after the end.
    """
    if not isinstance(kind, InputKind):
        kind = InputKind.PATH if kind else InputKind.POSE_ARRAY
    string = 4 + frame_bytes + 1                    # length, text, NUL
    header = 3 + 8 + string                         # padding to 4, stamp, frame_id
    if kind is InputKind.TRAJECTORY:                # joint count and name, point count
        return len(CDR_LE) + header + 3 + 4 + string + 3 + 4 + poses * _POINT_BYTES + 3
    pose = 7 * 8 + (header + 7 if kind is InputKind.PATH else 0)    # Path: header, pad to 8
    return len(CDR_LE) + header + 4 + 7 + poses * pose + 3      # count, padding to 8


def read_pose_array(data: bytes | PoseArray) -> Waypoints:
    """geometry_msgs/PoseArray, as CDR bytes or a message -> Waypoints."""
    if isinstance(data, PoseArray):
        positions, quats = _split_poses([_pose_row(p) for p in data.poses])
        return Waypoints(to_ns(data.header.stamp), data.header.frame_id, positions, quats)
    try:
        cdr = _Cdr(data)
    except _Cdr.Unsupported:
        return read_pose_array(_deserialize(data, PoseArray))
    stamp, frame = cdr.header()
    count = cdr.uint32()
    positions, quats = _split_poses(cdr.doubles(7 * count))
    return Waypoints(stamp, frame, positions, quats)


def read_pose_stamped(data: bytes) -> tuple[int, np.ndarray, np.ndarray]:
    """geometry_msgs/PoseStamped CDR bytes -> (stamp ns, position (3,), orientation (4,) wxyz)."""
    cdr = _Cdr(data)
    stamp, _ = cdr.header()
    positions, quats = _split_poses(cdr.doubles(7))
    return stamp, positions[0], quats[0]


def read_path(data: bytes | Path) -> Waypoints:
    """nav_msgs/Path, as CDR bytes or a message -> Waypoints with per-pose stamps and frames."""
    if isinstance(data, Path):
        rows = [_pose_row(p.pose) for p in data.poses]
        stamps = [to_ns(p.header.stamp) for p in data.poses]
        frames = tuple(p.header.frame_id for p in data.poses)
        stamp, frame = to_ns(data.header.stamp), data.header.frame_id
    else:
        try:
            cdr = _Cdr(data)
        except _Cdr.Unsupported:
            return read_path(_deserialize(data, Path))
        stamp, frame = cdr.header()
        rows, stamps, frames = [], [], []
        for _ in range(cdr.uint32()):
            pose_stamp, pose_frame = cdr.header()
            stamps.append(pose_stamp)
            frames.append(pose_frame)
            rows.append(cdr.doubles(7))
        frames = tuple(frames)
    positions, quats = _split_poses(rows)
    return Waypoints(stamp, frame, positions, quats, np.array(stamps, dtype=np.int64), frames)


def read_trajectory(data: bytes | MultiDOFJointTrajectory) -> Waypoints:
    """
    trajectory_msgs/MultiDOFJointTrajectory of one joint, as CDR bytes or a message -> Waypoints.

    Each point's one transform is a waypoint, its ``time_from_start`` the knot time; the
    velocities (a Twist, fixed frame) of the first and the last point are ``start_rates`` and
    ``end_rates`` (absent: at rest). Accelerations, and velocities of the other points, are
    not read: the spline sets them. PlanningError: not one joint name, a point without one
    transform or with more than one velocity or acceleration, or a negative time_from_start.
    """
    if isinstance(data, MultiDOFJointTrajectory):
        data = serialize_message(data)
    try:
        cdr = _Cdr(data)
    except _Cdr.Unsupported:
        return read_trajectory(_deserialize(data, MultiDOFJointTrajectory))
    stamp, frame = cdr.header()
    joints = [cdr.string() for _ in range(cdr.uint32())]
    if len(joints) != 1:
        raise PlanningError(f'joint_names: need exactly one joint (the planned frame), got '
                            f'{len(joints)}')
    count = cdr.uint32()
    rows, times, twists = [], [], {}             # not sized by the count: the bytes end first
    for k in range(count):
        for part, size in (('transforms', 7), ('velocities', 6), ('accelerations', 6)):
            n = cdr.uint32()
            if n > 1 or (n == 0 and part == 'transforms'):
                raise PlanningError(f'waypoint {k}: {part}: {n} for one joint (need '
                                    f'{"exactly" if size == 7 else "at most"} one)')
            values = cdr.doubles(size * n)
            if part == 'transforms':
                rows.append(values)
            elif n and part == 'velocities' and k in (0, count - 1):
                twists[k] = values.copy()
        times.append(cdr.duration_ns())
    times = np.array(times, dtype=np.int64)
    if count and times[0] < 0:
        raise PlanningError(f'waypoint 0: time_from_start {times[0] / NS:g} s is before the start '
                            '(header.stamp)')
    positions, quats = _split_poses(rows)
    first, last = (None if k not in twists else EndRates(twists[k][:3], twists[k][3:])
                   for k in (0, count - 1))
    return Waypoints(stamp, frame, positions, quats, knot_times=times / NS, start_rates=first,
                     end_rates=last)


# --- outputs -----------------------------------------------------------------------------------

class SampleRows:
    """
    n sample rows, columns ROW_FIELDS (q is wxyz): ``rows[k]`` is row k as a list of 19 floats.

    ``array`` is the (n, 19) float64 array, for packing many at once. A row becomes a list (for
    ``struct`` packing) when it is read: a tick reads one, a block of rows is never converted
    whole (a block of 256 would cost the tick thread that samples it many times the one row).
    """

    __slots__ = ('array',)

    def __init__(self, array: np.ndarray) -> None:
        """Take the rows of ``array`` (n, 19)."""
        self.array = array

    def __len__(self) -> int:
        """Return the number of rows n."""
        return len(self.array)

    def __getitem__(self, k: int) -> list[float]:
        """Return row k as a list of 19 floats."""
        return self.array[k].tolist()


def sample_rows(sample: TrajectorySample) -> SampleRows:
    """Turn a TrajectorySample into its SampleRows."""
    return SampleRows(sample.rows())     # kernels.pose_rows' layout is ROW_FIELDS


def row_state(row: list[float]) -> StartState:
    """Turn a sample row into the StartState a new plan continues from."""
    return StartState(np.array(row[POSITION]), np.array(row[VELOCITY]),
                      np.array(row[ORIENTATION]), np.array(row[OMEGA]))


#: CDR encapsulation header: plain CDR, little endian (what rmw_fastrtps writes).
CDR_LE = b'\x00\x01\x00\x00'
#: The type of each output of :class:`StateCdr`, in its order.
STATE_TYPES = ('geometry_msgs/msg/PoseStamped', 'geometry_msgs/msg/TwistStamped',
               'geometry_msgs/msg/AccelStamped')


def _frame_header(frame_id: str) -> bytes:
    """Return a header's frame_id in CDR (length, NUL), padded to 8 bytes from the payload."""
    frame = frame_id.encode('utf-8') + b'\x00'
    header = struct.pack('<I', len(frame)) + frame
    return header + bytes(-(8 + len(header)) % 8)


def _in_body_axes(row):
    """
    R(q)^T v, R(q)^T omega, R(q)^T a, R(q)^T alpha of a sample row -> 12 values.

    ``row`` is one sample row (its q: wxyz) or the transpose (19, m) of many, whose columns
    come back as (m,) arrays: the same operations in the same order either way, so one tick
    packs to the same bytes alone and in a run.
    """
    w, x, y, z = row[ORIENTATION]
    xx, yy, zz, xy, xz, yz, wx, wy, wz = x * x, y * y, z * z, x * y, x * z, y * z, w * x, \
        w * y, w * z
    m00, m01, m02 = 1.0 - 2.0 * (yy + zz), 2.0 * (xy + wz), 2.0 * (xz - wy)    # rows of R^T
    m10, m11, m12 = 2.0 * (xy - wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz + wx)
    m20, m21, m22 = 2.0 * (xz + wy), 2.0 * (yz - wx), 1.0 - 2.0 * (xx + yy)
    body = []
    for first in range(VECTORS.start, VECTORS.stop, 3):
        u, v, s = row[first], row[first + 1], row[first + 2]
        body += (m00 * u + m01 * v + m02 * s, m10 * u + m11 * v + m12 * s,
                 m20 * u + m21 * v + m22 * s)
    return body


class StateCdr:
    """
    The CDR bytes of a sample's PoseStamped, TwistStamped and AccelStamped, packed directly.

    ``rclpy`` publishes and the recorder records bytes as they are, so a tick costs three
    ``struct`` packs instead of filling three messages and serialising each twice (once to
    publish, once to record). The layout is plain CDR: the header (stamp
    sec int32, nanosec uint32, frame_id as uint32 length with its NUL, padded to 8 bytes from the
    start of the payload), then 7 (pose: position xyz, orientation xyzw) or 6 float64.

    With ``body_frame_id`` the twist and accel are in the body's axes (twist_frame body): the
    fixed-frame v, omega, a, alpha each times R(q)^T, stamped with that frame. The accel is
    then the fixed-frame derivatives in body axes, not the derivatives of the body twist.
    """

    def __init__(self, frame_id: str, body_frame_id: str | None = None) -> None:
        """Precompute the layouts for ``frame_id`` (and ``body_frame_id``: twist and accel)."""
        header = _frame_header(frame_id)
        vector_header = header if body_frame_id is None else _frame_header(body_frame_id)
        self._header, self._vector_header = header, vector_header
        self._body = body_frame_id is not None
        self._pose = struct.Struct(f'<4siI{len(header)}s7d')
        self._vectors = struct.Struct(f'<4siI{len(vector_header)}s6d')
        self._head = np.void(CDR_LE)
        self._pose_columns, self._vector_columns = (np.dtype([
            ('head', 'V4'), ('sec', '<i4'), ('nanosec', '<u4'), ('frame', f'V{len(frame)}'),
            ('values', '<f8', (count,))]) for frame, count in ((header, 7), (vector_header, 6)))

    def pack(self, stamp_ns: int, row: list[float]) -> tuple[bytes, bytes, bytes]:
        """One sample row (see :func:`sample_rows`) stamped ``stamp_ns`` -> 3 bytes objects."""
        sec, nanosec = divmod(stamp_ns, NS)
        header, vector_header = self._header, self._vector_header
        vectors = _in_body_axes(row) if self._body else row[VECTORS]
        return (self._pose.pack(CDR_LE, sec, nanosec, header, *_pose_values(row)),
                self._vectors.pack(CDR_LE, sec, nanosec, vector_header, *vectors[:6]),
                self._vectors.pack(CDR_LE, sec, nanosec, vector_header, *vectors[6:]))

    def pack_columns(self, stamps_ns: np.ndarray,
                     rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Pack many ticks at once, byte for byte as :meth:`pack` packs each (for recording).

        stamps_ns (m,) int64, rows (m, 19) float64 (``TrajectorySample.rows``) -> three (m,)
        numpy arrays of a void dtype, one message's bytes each: poses, twists, accels.
        """
        sec, nanosec = np.divmod(np.asarray(stamps_ns, dtype=np.int64), NS)
        rows = np.asarray(rows, dtype=np.float64)
        vectors = (np.column_stack(_in_body_axes(rows.T)) if self._body and len(rows)
                   else rows[:, VECTORS])
        columns = []
        for dtype, header, values in (
                (self._pose_columns, self._header, rows[:, POSE]),
                (self._vector_columns, self._vector_header, vectors[:, :6]),
                (self._vector_columns, self._vector_header, vectors[:, 6:])):
            packed = np.empty(len(sec), dtype)
            packed['head'], packed['frame'] = self._head, np.void(header)
            packed['sec'], packed['nanosec'], packed['values'] = sec, nanosec, values
            columns.append(packed.view(f'V{dtype.itemsize}'))
        return tuple(columns)


def _set_pose(pose, position, xyzw):
    """Fill a geometry_msgs/Pose from a position and an x, y, z, w list; return it."""
    pose.position.x, pose.position.y, pose.position.z = position
    o = pose.orientation
    o.x, o.y, o.z, o.w = xyzw
    return pose


def stamped_poses(frame_id: str, stamps_ns: np.ndarray, positions: np.ndarray,
                  orientations: np.ndarray) -> list[PoseStamped]:
    """Stamps (n,) int ns, positions (n, 3), orientations (n, 4) wxyz -> list of PoseStamped."""
    poses = []
    for stamp, p, q in zip(np.asarray(stamps_ns).tolist(), np.asarray(positions).tolist(),
                           np.asarray(orientations)[:, _XYZW].tolist()):
        msg = PoseStamped()
        msg.header.frame_id = frame_id
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp), NS)
        _set_pose(msg.pose, p, q)
        poses.append(msg)
    return poses


def path_message(frame_id: str, stamp_ns: int, poses: list[PoseStamped]) -> Path:
    """Wrap ``poses`` (from :func:`stamped_poses`) in a nav_msgs/Path."""
    msg = Path(poses=poses)
    msg.header.frame_id = frame_id
    msg.header.stamp = to_stamp(stamp_ns)
    return msg


class _CdrOut:
    """Plain little-endian CDR bytes written part by part (alignment from the payload start)."""

    def __init__(self) -> None:
        self.out = bytearray(CDR_LE)

    def align(self, size: int) -> None:
        self.out.extend(bytes(-(len(self.out) - len(CDR_LE)) % size))

    def pack(self, size: int, layout: str, *values) -> None:
        """Pack ``values`` by struct ``layout`` (no padding inside) after aligning to ``size``."""
        self.align(size)
        self.out.extend(struct.pack('<' + layout, *values))

    def header(self, ns: int, frame: bytes) -> None:
        """Pack a std_msgs/Header: the stamp and ``frame`` (its text with the NUL)."""
        self.pack(4, 'iII', *divmod(int(ns), NS), len(frame))
        self.out.extend(frame)


def path_cdr(frame_id: str, stamp_ns: int, stamps_ns: np.ndarray, positions: np.ndarray,
             orientations: np.ndarray) -> bytes:
    """
    Pack a nav_msgs/Path stamped ``stamp_ns``, all poses in ``frame_id``, as CDR bytes.

    stamps_ns (n,) int, positions (n, 3), orientations (n, 4) wxyz. Packed directly: rclpy
    would hold the GIL to convert a 100-pose Path (and again to record it) long enough to
    delay the tick thread.
    """
    frame = frame_id.encode('utf-8') + b'\x00'
    cdr = _CdrOut()
    cdr.header(stamp_ns, frame)
    cdr.pack(4, 'I', len(stamps_ns))
    for stamp, xyz, xyzw in zip(np.asarray(stamps_ns).tolist(), np.asarray(positions).tolist(),
                                np.asarray(orientations)[:, _XYZW].tolist()):
        cdr.header(stamp, frame)
        cdr.pack(8, '7d', *xyz, *xyzw)
    return bytes(cdr.out)


#: A MultiDOFJointTrajectoryPoint of one joint that starts on the 8-byte grid of the payload:
#: each sequence's count (1), padding to 8, its float64; then time_from_start. Every point after
#: the first starts there (a point of this layout is 184 bytes; one 4 bytes off it, 180).
_POINT = np.dtype({'names': ['transforms', 'transform', 'velocities', 'velocity',
                             'accelerations', 'acceleration', 'sec', 'nanosec'],
                   'formats': ['<u4', ('<f8', 7), '<u4', ('<f8', 6), '<u4', ('<f8', 6), '<i4',
                               '<u4'],
                   'offsets': [0, 8, 64, 72, 120, 128, 176, 180], 'itemsize': 184})


def trajectory_cdr(frame_id: str, joint: str, stamp_ns: int, offsets_ns: np.ndarray,
                   sample: TrajectorySample) -> bytes:
    """
    Pack a trajectory_msgs/MultiDOFJointTrajectory of one joint as CDR bytes.

    Header ``stamp_ns`` and ``frame_id``, joint_names ``[joint]``; point k at time_from_start
    ``offsets_ns[k]`` (int ns, (m,)) holds sample k of ``sample`` (m samples): the transform
    (position, orientation), the velocity (v, omega) and the acceleration (a, alpha), fixed
    frame. Packed directly, as :func:`path_cdr`; the points (but a first one off the 8-byte
    grid) as one array of _POINT.
    """
    name = joint.encode('utf-8') + b'\x00'
    cdr = _CdrOut()
    cdr.header(stamp_ns, frame_id.encode('utf-8') + b'\x00')
    cdr.pack(4, 'II', 1, len(name))
    cdr.out.extend(name)
    offsets = np.asarray(offsets_ns, dtype=np.int64)
    cdr.pack(4, 'I', len(offsets))
    rows = np.hstack([sample.p, sample.q[:, _XYZW], sample.v, sample.omega, sample.a,
                      sample.alpha])
    first = 0
    if len(offsets) and (len(cdr.out) - len(CDR_LE)) % 8:
        first = 1
        row = rows[0].tolist()
        for start, count in ((0, 7), (7, 6), (13, 6)):      # transform, velocity, acceleration
            cdr.pack(4, 'I', 1)
            cdr.pack(8, f'{count}d', *row[start:start + count])
        cdr.pack(4, 'iI', *divmod(int(offsets[0]), NS))
    points = np.zeros(len(offsets) - first, _POINT)
    points['transforms'] = points['velocities'] = points['accelerations'] = 1
    points['transform'], points['velocity'], points['acceleration'] = (
        rows[first:, :7], rows[first:, 7:13], rows[first:, 13:])
    points['sec'], points['nanosec'] = np.divmod(offsets[first:], NS)
    cdr.out.extend(points.tobytes())
    return bytes(cdr.out)


def trajectory_message(frame_id: str, joint: str, offsets_ns: np.ndarray,
                       positions: np.ndarray, orientations: np.ndarray) -> MultiDOFJointTrajectory:
    """
    Make a trajectory_msgs/MultiDOFJointTrajectory of one joint from waypoints, stamped zero.

    offsets_ns (n,) int: each point's time_from_start; positions (n, 3); orientations (n, 4)
    wxyz. No velocities: both ends at rest.
    """
    msg = MultiDOFJointTrajectory(joint_names=[joint])
    msg.header.frame_id = frame_id
    for offset, xyz, xyzw in zip(np.asarray(offsets_ns).tolist(), np.asarray(positions).tolist(),
                                 np.asarray(orientations)[:, _XYZW].tolist()):
        point = MultiDOFJointTrajectoryPoint(transforms=[Transform()])
        translation, rotation = point.transforms[0].translation, point.transforms[0].rotation
        translation.x, translation.y, translation.z = xyz
        rotation.x, rotation.y, rotation.z, rotation.w = xyzw
        point.time_from_start.sec, point.time_from_start.nanosec = divmod(int(offset), NS)
        msg.points.append(point)
    return msg


def plan_trajectory_cdr(frame_id: str, joint: str, start_ns: int, trajectory,
                        times: np.ndarray) -> bytes:
    """
    Pack planned_trajectory: ``trajectory`` at ``times`` (s, (m,)) and at its knots, from start_ns.

    ``trajectory``: what the node serves (``sample(t)``, ``knot_times`` or None). The points'
    time_from_start are the times and knots rounded to ns, sorted, once each; see
    :func:`trajectory_cdr`.
    """
    knots = [] if trajectory.knot_times is None else trajectory.knot_times
    offsets = np.unique(np.round(np.concatenate([times, knots]) * NS).astype(np.int64))
    return trajectory_cdr(frame_id, joint, start_ns, offsets, trajectory.sample(offsets / NS))


def pose_array_message(frame_id: str, positions: np.ndarray, orientations: np.ndarray,
                       stamp_ns: int = 0) -> PoseArray:
    """Positions (n, 3), orientations (n, 4) wxyz -> geometry_msgs/PoseArray."""
    msg = PoseArray(poses=[_set_pose(Pose(), p, q) for p, q in zip(
        np.asarray(positions).tolist(), np.asarray(orientations)[:, _XYZW].tolist())])
    msg.header.frame_id = frame_id
    msg.header.stamp = to_stamp(stamp_ns)
    return msg


def _marker(frame_id, stamp_ns, namespace, marker_id, kind, width, color):
    msg = Marker(ns=namespace, id=marker_id, type=kind, action=Marker.ADD)
    msg.header.frame_id = frame_id
    msg.header.stamp = to_stamp(stamp_ns)
    msg.pose.orientation.w = 1.0
    msg.scale.x = msg.scale.y = msg.scale.z = width
    msg.color = ColorRGBA(r=color[0], g=color[1], b=color[2], a=1.0)
    return msg


def _points(rows):
    return [Point(x=x, y=y, z=z) for x, y, z in np.asarray(rows).tolist()]


def frame_markers(frame_id: str, stamp_ns: int, positions: np.ndarray, orientations: np.ndarray,
                  axis_length: float, knots: np.ndarray | None = None) -> MarkerArray:
    """
    Orientation frames along a plan, as the paper's Fig. 4, 5 and 9 draw them.

    Positions (m, 3) and orientations (m, 4) wxyz of the frames; each frame is three axes of
    ``axis_length`` m (x red, y green, z blue), one LINE_LIST marker per axis (namespace
    ``frames``); ``knots`` (k, 3), the waypoint positions, become a SPHERE_LIST (namespace
    ``waypoints``). Marker ids are fixed, so a new array replaces the previous plan's.
    """
    positions = np.asarray(positions, dtype=float)
    axes = quat.to_matrix(np.asarray(orientations, dtype=float))      # (m, 3, 3), columns
    width = axis_length / 15.0
    markers = []
    for i, color in enumerate(_AXIS_COLORS):
        msg = _marker(frame_id, stamp_ns, 'frames', i, Marker.LINE_LIST, width, color)
        ends = positions + axis_length * axes[:, :, i]
        msg.points = _points(np.stack([positions, ends], axis=1).reshape(-1, 3))
        markers.append(msg)
    if knots is not None:
        msg = _marker(frame_id, stamp_ns, 'waypoints', 0, Marker.SPHERE_LIST, 2.5 * width,
                      (1.0, 0.6, 0.0))
        msg.points = _points(knots)
        markers.append(msg)
    return MarkerArray(markers=markers)


LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN,
          'error': DiagnosticStatus.ERROR}


def diagnostic_array(stamp_ns: int, name: str, hardware_id: str, level: str, message: str,
                     values: dict) -> DiagnosticArray:
    """One DiagnosticStatus (level 'ok' | 'warn' | 'error', values a dict) in an array."""
    status = DiagnosticStatus(level=LEVELS[level], name=name, hardware_id=hardware_id,
                              message=message,
                              values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()])
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = to_stamp(stamp_ns)
    return msg


def _text(value):
    if isinstance(value, float):
        return f'{value:.9g}'
    return str(value)


# --- logs --------------------------------------------------------------------------------------

def pose_arrays(poses: list[Pose]) -> tuple[np.ndarray, np.ndarray]:
    """geometry_msgs/Pose list -> positions (n, 3) m, orientations (n, 4) wxyz."""
    return _split_poses([_pose_row(pose) for pose in poses])


def vector_arrays(vectors: list) -> np.ndarray:
    """geometry_msgs/Vector3 list -> array (n, 3)."""
    return np.array([(v.x, v.y, v.z) for v in vectors], dtype=float).reshape(-1, 3)
