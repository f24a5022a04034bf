"""Message ↔ core conversions of the planning nodes (``pattern_generator``, ``swing_leg``).

Formats are those of ``docs/contracts.md`` ("The walk graph's own topics"); stamps are sample
times ``t = k dt`` in integer nanoseconds, so ``k = round(t / dt)`` is exact.

- :func:`timeline_to_path` / :func:`timeline_from_path`: ``/walk/footsteps`` ↔
  :class:`~walk_control.core.foot_timeline.FootTimeline` (the other nodes read footsteps with
  :func:`timeline_from_path`),
- :func:`zmp_reference_to_cloud`: ``(N+1, 2)`` window → ``/walk/zmp_reference``
  (``sensor_msgs/PointCloud2``, float64 x/y/z; read with
  :func:`walk_control.nodes.conversions_control.zmp_reference_from_cloud`),
- :func:`modifications_to_path` / :func:`modifications_from_path`: ``/walk/step_modification``,
- :func:`controller_error_from_msg`: ``/walk/controller_state`` → ``e_k`` (3, 2), CoM of
  ``x̂_{k+1}``,
- :func:`tilt_from_imu`: ``/imu`` orientation → torso tilt ``(roll, pitch)`` (5.5),
- :func:`foot_targets_to_msg`: 6-D soles + CoM target → ``/walk/foot_targets``,
- :func:`markers_msg`: footsteps and reference ZMP for RViz.

Pure functions on message objects; rclpy is not imported (the message packages are).
"""

from __future__ import annotations

import array
import math
import struct
from collections.abc import Iterable, Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, Quaternion
from nav_msgs.msg import Path
from sensor_msgs.msg import Imu, JointState, PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from walk_control.core.foot_timeline import FootTimeline, Mark, Row, TimelineError
from walk_control.core.gait import Side
from walk_control.core.rotations import (
    euler_to_rotation,
    mean_yaw,
    quaternion_roll_pitch,
    quaternion_yaw,
    rotation_to_quaternion,
    yaw_quaternion,
)

ODOM_FRAME = "odom"
FRAME_OF_SIDE = {Side.LEFT: "l_sole", Side.RIGHT: "r_sole"}
SIDE_OF_FRAME = {v: k for k, v in FRAME_OF_SIDE.items()}
MARK_OF_FRAME = {m.value: m for m in Mark}

#: Row names of ``e_k`` and ``x̂_{k+1}`` in ``/walk/controller_state`` (rows c, ċ, p).
ERROR_NAMES = (
    ("err_com_x", "err_com_y"),
    ("err_com_vx", "err_com_vy"),
    ("err_zmp_x", "err_zmp_y"),
)
STATE_NAMES = (("com_x", "com_y"), ("com_vx", "com_vy"), ("zmp_x", "zmp_y"))
_ERROR_FLAT = tuple(n for row in ERROR_NAMES for n in row)  # row-major (3, 2)
_STATE_FLAT = tuple(n for row in STATE_NAMES for n in row)


# -- time ------------------------------------------------------------------------------------


def dt_ns(dt: float) -> int:
    return round(dt * 1e9)


def ns_to_time(ns: int) -> Time:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


def time_to_ns(t: Time) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def sample_of(t: Time | int, dt: float) -> int:
    """Sample index ``k = round(t / dt)`` of a stamp (or integer nanoseconds)."""
    ns = t if isinstance(t, int) else time_to_ns(t)
    return round(ns / dt_ns(dt))


def sample_time(k: int, dt: float) -> Time:
    return ns_to_time(int(k) * dt_ns(dt))


def yaw_quaternion_msg(yaw: float) -> Quaternion:
    x, y, z, w = yaw_quaternion(yaw)
    return Quaternion(x=x, y=y, z=z, w=w)


def quaternion_msg_yaw(q: Quaternion) -> float:
    """Yaw of a quaternion message (ZYX Euler)."""
    return quaternion_yaw(q.x, q.y, q.z, q.w)


def _pose_stamped(ns: int, frame: str, x: float, y: float, yaw: float = 0.0) -> PoseStamped:
    """A PoseStamped on the ground (z = 0), filled in place (nested constructors are slow)."""
    ps = PoseStamped()
    h = ps.header
    h.frame_id = frame
    h.stamp.sec, h.stamp.nanosec = divmod(int(ns), 1_000_000_000)
    p = ps.pose.position
    p.x, p.y = float(x), float(y)
    if yaw:
        q = ps.pose.orientation
        _, _, q.z, q.w = yaw_quaternion(yaw)
    return ps


# -- /walk/footsteps -------------------------------------------------------------------------


def timeline_to_path(
    timeline: FootTimeline, dt: float, stamp: Time, cache: FootstepsCache | None = None
) -> Path:
    """``/walk/footsteps``: one pose per row, sorted by time. Foot keyframes have
    ``frame_id`` ``l_sole``/``r_sole``; phase marks ``stand``/``start`` (position = 0).
    With a ``cache`` the poses are rebuilt only when the rows change (most ticks they do not)."""
    rows = timeline.rows()
    if cache is not None and cache.rows == rows and cache.poses is not None:
        path = Path(header=Header(stamp=stamp, frame_id=ODOM_FRAME))
        path.poses = cache.poses
        return path
    path = _rows_to_path(rows, dt, stamp)
    if cache is not None:
        cache.rows, cache.poses = rows, path.poses
        cache.rebuilds += 1
    return path


class FootstepsCache:
    """The last rows and their ``PoseStamped`` list (shared by the messages that follow)."""

    def __init__(self) -> None:
        self.rows: list[Row] | None = None
        self.poses: list[PoseStamped] | None = None
        self.rebuilds = 0


def _rows_to_path(rows: list[Row], dt: float, stamp: Time) -> Path:
    path = Path(header=Header(stamp=stamp, frame_id=ODOM_FRAME))
    step = dt_ns(dt)
    poses = []
    for side, k, x, y, yaw, mark in rows:
        if mark is not None:
            poses.append(_pose_stamped(k * step, mark.value, 0.0, 0.0))
        else:
            poses.append(_pose_stamped(k * step, FRAME_OF_SIDE[side], x, y, yaw))  # type: ignore[index]
    path.poses = poses
    return path


def timeline_from_path(path: Path, dt: float) -> FootTimeline:
    """Rebuild the timeline of ``/walk/footsteps``; ``k_now`` from ``header.stamp``.

    Raises :class:`~walk_control.core.foot_timeline.TimelineError` (a ``ValueError``) for
    unknown frame ids, non-finite values or keyframes that do not form a timeline.
    """
    keys = (
        (
            ps.header.frame_id,
            time_to_ns(ps.header.stamp),
            ps.pose.position.x,
            ps.pose.position.y,
            ps.pose.orientation.x,
            ps.pose.orientation.y,
            ps.pose.orientation.z,
            ps.pose.orientation.w,
        )
        for ps in path.poses
    )
    return _timeline_from_keys(keys, time_to_ns(path.header.stamp), dt)


#: One keyframe as read from ``/walk/footsteps``: frame id, stamp [ns], x, y, qx, qy, qz, qw.
Key = tuple[str, int, float, float, float, float, float, float]


def _timeline_from_keys(keys: Iterable[Key], stamp_ns: int, dt: float) -> FootTimeline:
    """The rows of :func:`timeline_from_path` (shared with :func:`timeline_from_cdr`)."""
    step = dt_ns(dt)
    rows: list[Row] = []
    for fid, ns, x, y, qx, qy, qz, qw in keys:
        k = round(ns / step)
        if fid in SIDE_OF_FRAME:
            if not all(math.isfinite(v) for v in (x, y, qx, qy, qz, qw)):
                raise TimelineError(f"footsteps: non-finite pose of {fid} at sample {k}")
            yaw = quaternion_yaw(qx, qy, qz, qw)
            rows.append((SIDE_OF_FRAME[fid], k, x, y, yaw, None))
        elif fid in MARK_OF_FRAME:
            rows.append((None, k, 0.0, 0.0, 0.0, MARK_OF_FRAME[fid]))
        else:
            raise TimelineError(f"footsteps: unknown frame_id {fid!r} at sample {k}")
    return FootTimeline.from_rows(rows, k_now=round(stamp_ns / step))


_CDR_STAMP = struct.Struct("<iI")
_CDR_U32 = struct.Struct("<I")
_CDR_POSE = struct.Struct("<7d")  # position x, y, z; orientation x, y, z, w


def timeline_from_cdr(data: bytes, dt: float) -> FootTimeline:
    """:func:`timeline_from_path` straight from the serialized ``nav_msgs/Path`` (little-endian
    CDR as DDS delivers it to a ``raw=True`` subscription), without building the ~150 Python
    message objects of a deserialized Path (~10x cheaper; identical rows,
    ``test_conversions_cdr.py``). Raises :class:`TimelineError` for a malformed or truncated
    buffer as for bad content; a big-endian buffer is deserialized the ordinary way."""
    if len(data) < 4 or data[1] != 1:  # encapsulation 0x00 0x01 = CDR little-endian
        from rclpy.serialization import deserialize_message

        try:
            return timeline_from_path(deserialize_message(data, Path), dt)
        except TimelineError:
            raise
        except Exception as exc:
            raise TimelineError(f"footsteps: not a nav_msgs/Path ({exc})") from exc
    view = memoryview(data)[4:]  # CDR alignment counts from here

    def string(pos: int) -> tuple[str, int]:
        pos = (pos + 3) & ~3
        (n,) = _CDR_U32.unpack_from(view, pos)
        if n == 0 or pos + 4 + n > len(view):
            raise TimelineError(f"footsteps: bad string at byte {pos}")
        return bytes(view[pos + 4 : pos + 3 + n]).decode(), pos + 4 + n

    try:
        sec, nsec = _CDR_STAMP.unpack_from(view, 0)
        _, pos = string(8)  # header.frame_id
        pos = (pos + 3) & ~3
        (count,) = _CDR_U32.unpack_from(view, pos)
        pos += 4
        if count > len(view) // 64:  # a PoseStamped takes at least 72 bytes
            raise TimelineError(f"footsteps: {count} poses cannot fit in {len(view)} bytes")
        keys: list[Key] = []
        for _ in range(count):
            pos = (pos + 3) & ~3
            s_sec, s_nsec = _CDR_STAMP.unpack_from(view, pos)
            fid, pos = string(pos + 8)
            pos = (pos + 7) & ~7
            x, y, _z, qx, qy, qz, qw = _CDR_POSE.unpack_from(view, pos)
            pos += 56
            keys.append((fid, s_sec * 1_000_000_000 + s_nsec, x, y, qx, qy, qz, qw))
    except (struct.error, UnicodeDecodeError) as exc:
        raise TimelineError(f"footsteps: malformed CDR ({exc})") from exc
    return _timeline_from_keys(keys, sec * 1_000_000_000 + nsec, dt)


# -- /walk/zmp_reference ---------------------------------------------------------------------


#: ``/walk/zmp_reference`` point layout: x, y, z float64 at offsets 0/8/16, little-endian.
ZMP_CLOUD_FIELDS = ("x", "y", "z")
ZMP_CLOUD_POINT_STEP = 24


def _zmp_cloud_fields() -> list[PointField]:
    return [
        PointField(name=n, offset=8 * i, datatype=PointField.FLOAT64, count=1)
        for i, n in enumerate(ZMP_CLOUD_FIELDS)
    ]


def zmp_reference_to_cloud(ref: np.ndarray, stamp: Time) -> PointCloud2:
    """``/walk/zmp_reference``: ``height`` 1, ``width`` N+1, point j = p_ref of sample k+j
    (z = 0), float64 little-endian, frame ``odom``, ``header.stamp`` = t_k. Exact float64
    round trip; ~30x cheaper than the former ``nav_msgs/Path`` of N+1 poses."""
    ref = np.asarray(ref, dtype=float)
    if ref.ndim != 2 or ref.shape[1] != 2:
        raise ValueError(f"zmp reference must be (N+1, 2), got shape {ref.shape}")
    pts = np.zeros((ref.shape[0], 3), dtype="<f8")
    pts[:, :2] = ref
    msg = PointCloud2()
    msg.header.stamp = stamp
    msg.header.frame_id = ODOM_FRAME
    msg.height = 1
    msg.width = ref.shape[0]
    msg.fields = _zmp_cloud_fields()
    msg.is_bigendian = False
    msg.point_step = ZMP_CLOUD_POINT_STEP
    msg.row_step = ZMP_CLOUD_POINT_STEP * ref.shape[0]
    msg.data = array.array("B", pts.tobytes())  # an array skips the setter's per-byte check
    msg.is_dense = True
    return msg


# -- /walk/step_modification -----------------------------------------------------------------


def modifications_to_path(
    mods: Iterable[tuple[Side, int, tuple[float, float]]], dt: float, stamp: Time
) -> Path:
    """Each ``(side, touchdown_k, new_xy)`` as one pose (stamp = touchdown, frame = foot);
    no modification → empty ``poses`` (published every tick anyway)."""
    path = Path(header=Header(stamp=stamp, frame_id=ODOM_FRAME))
    step = dt_ns(dt)
    path.poses = [_pose_stamped(k * step, FRAME_OF_SIDE[side], x, y) for side, k, (x, y) in mods]
    return path


def modifications_from_path(path: Path, dt: float) -> list[tuple[Side, int, tuple[float, float]]]:
    """``[(side, touchdown_k, new_xy)]``; ``ValueError`` on unknown frames / non-finite xy."""
    out = []
    for ps in path.poses:
        side = SIDE_OF_FRAME.get(ps.header.frame_id)
        if side is None:
            raise ValueError(f"step_modification: unknown frame_id {ps.header.frame_id!r}")
        x, y = ps.pose.position.x, ps.pose.position.y
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError("step_modification: non-finite target")
        out.append((side, sample_of(ps.header.stamp, dt), (float(x), float(y))))
    return out


# -- /walk/controller_state, /imu ------------------------------------------------------------


def controller_error_from_msg(msg: JointState) -> tuple[np.ndarray, np.ndarray]:
    """``(e_k (3, 2), x̂_{k+1} (3, 2))`` from the named vector; ``ValueError`` if a name is
    missing, names and values differ in length, or a value is not finite."""
    if len(msg.name) != len(msg.position):
        raise ValueError("controller_state: names and positions differ in length")
    d = dict(zip(msg.name, msg.position, strict=True))
    out = []
    for names, flat in ((ERROR_NAMES, _ERROR_FLAT), (STATE_NAMES, _STATE_FLAT)):
        try:
            vals = [float(d[n]) for n in flat]
        except KeyError as exc:
            raise ValueError(f"controller_state: missing {exc.args[0]!r}") from None
        if not all(map(math.isfinite, vals)):
            raise ValueError(f"controller_state: non-finite values in {names}")
        out.append(np.array(vals).reshape(3, 2))
    return out[0], out[1]


def tilt_from_imu(msg: Imu) -> tuple[float, float] | None:
    """Torso tilt ``(roll, pitch)`` (ZYX Euler of the world orientation), ``None`` if the
    quaternion is not finite or not a unit quaternion."""
    q = msg.orientation
    return quaternion_roll_pitch(q.x, q.y, q.z, q.w)


# -- /walk/foot_targets ----------------------------------------------------------------------


def pose_msg(R: np.ndarray | Sequence[Sequence[float]], x: float, y: float, z: float) -> Pose:
    """Rotation (3×3) and position → geometry_msgs/Pose, filled in place (nested keyword
    constructors cost ~3x more)."""
    p = Pose()
    q = p.orientation
    q.x, q.y, q.z, q.w = rotation_to_quaternion(R)
    pos = p.position
    pos.x, pos.y, pos.z = float(x), float(y), float(z)
    return p


def _pose6_msg(pose6: np.ndarray) -> Pose:
    """6-D pose → Pose, the quaternion from ``R = Rz Ry Rx`` (no 4×4 in between)."""
    x, y, z, roll, pitch, yaw = np.asarray(pose6, dtype=float).tolist()
    return pose_msg(euler_to_rotation(roll, pitch, yaw), x, y, z)


def foot_targets_to_msg(
    stamp: Time, left: np.ndarray, right: np.ndarray, com: Sequence[float]
) -> PoseArray:
    """``poses[0]`` left sole, ``poses[1]`` right sole (6-D world → Pose), ``poses[2]`` CoM
    target with the torso orientation target (upright, yaw = mean of the feet's yaw)."""
    yl, yr = float(left[5]), float(right[5])
    yaw = mean_yaw(yl, yr)
    c = Pose()
    pos, q = c.position, c.orientation
    pos.x, pos.y, pos.z = float(com[0]), float(com[1]), float(com[2])
    _, _, q.z, q.w = yaw_quaternion(yaw)  # filled in place
    msg = PoseArray()
    msg.header.stamp = stamp
    msg.header.frame_id = ODOM_FRAME
    msg.poses = [_pose6_msg(left), _pose6_msg(right), c]
    return msg


# -- RViz ------------------------------------------------------------------------------------

_FOOT = (0.10, 0.05, 0.005)  # [m] drawn sole size (Nao sole ≈ 0.16 × 0.09; smaller for clarity)


def markers_msg(timeline: FootTimeline, ref: np.ndarray, stamp: Time) -> MarkerArray:
    """Footsteps (touchdown poses) as cubes, the reference ZMP window as a line strip."""
    out = MarkerArray()
    out.markers.append(Marker(action=Marker.DELETEALL))
    header = Header(stamp=stamp, frame_id=ODOM_FRAME)
    colours = {Side.LEFT: ColorRGBA(r=0.2, g=0.4, b=1.0, a=0.6)}
    colours[Side.RIGHT] = ColorRGBA(r=1.0, g=0.3, b=0.2, a=0.6)
    i = 0
    for side in Side:
        for kf in timeline.keyframes(side):
            if kf.kind.value == "liftoff":
                continue
            m = Marker(header=header, ns="footsteps", id=i, type=Marker.CUBE, action=Marker.ADD)
            m.pose.position = Point(x=kf.x, y=kf.y, z=_FOOT[2] / 2)
            m.pose.orientation = yaw_quaternion_msg(kf.yaw)
            m.scale.x, m.scale.y, m.scale.z = _FOOT
            m.color = colours[side]
            m.lifetime = Duration(sec=0)
            out.markers.append(m)
            i += 1
    line = Marker(header=header, ns="zmp_reference", id=0, type=Marker.LINE_STRIP)
    line.action = Marker.ADD
    line.scale.x = 0.004
    line.color = ColorRGBA(r=0.1, g=0.8, b=0.1, a=1.0)
    line.pose.orientation = Quaternion(w=1.0)
    line.points = [Point(x=float(x), y=float(y), z=0.001) for x, y in np.asarray(ref)]
    out.markers.append(line)
    return out
