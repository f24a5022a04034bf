"""``/walk/footsteps`` (``nav_msgs/Path``) ↔ the foot timeline.

One pose per timeline row, sorted by time: foot keyframes with ``frame_id`` ``l_sole`` /
``r_sole`` (position x, y; the yaw as the quaternion ``(0, 0, sin ψ/2, cos ψ/2)``), phase marks
``stand`` / ``start`` (position 0); every pose stamped with its sample time, the header with
the tick's. :meth:`FootTimeline.transported` is what a receiver reads (the yaw through the
quaternion). The receivers take the bytes (``raw=True``, :class:`RawFootsteps`) and rebuild the
timeline only when the keyframes change (:class:`TimelineCache`): a deserialized Path of ~25
``PoseStamped`` costs ~2 ms of Python object construction per tick and subscriber.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Quaternion
from nav_msgs.msg import Path
from std_msgs.msg import Header

from walk_control.core.foot_timeline import FootTimeline, Row, TimelineError
from walk_control.core.rotations import quaternion_yaw, yaw_quaternion
from walk_control.nodes.wire.cdr import is_little_endian, read_path, read_stamp
from walk_control.nodes.wire.frames import FRAME_OF_SIDE, MARK_OF_FRAME, ODOM_FRAME, SIDE_OF_FRAME
from walk_control.nodes.wire.ranges import WORLD_EXTENT
from walk_control.nodes.wire.stamps import dt_ns, stamp_to_ns

__all__ = [
    "FootstepsCache",
    "RawFootsteps",
    "TimelineCache",
    "pose_stamped",
    "quaternion_msg_yaw",
    "timeline_from_cdr",
    "timeline_from_path",
    "timeline_to_path",
    "yaw_quaternion_msg",
]


def yaw_quaternion_msg(yaw: float) -> Quaternion:
    x, y, z, w = yaw_quaternion(yaw)
    return Quaternion(x=x, y=y, z=z, w=w)


def quaternion_msg_yaw(q: Quaternion) -> float:
    """Yaw of a quaternion message (ZYX Euler)."""
    return quaternion_yaw(q.x, q.y, q.z, q.w)


def pose_stamped(ns: int, frame: str, x: float, y: float, yaw: float = 0.0) -> PoseStamped:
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
            poses.append(pose_stamped(k * step, mark.value, 0.0, 0.0))
        else:
            poses.append(pose_stamped(k * step, FRAME_OF_SIDE[side], x, y, yaw))  # type: ignore[index]
    path.poses = poses
    return path


def timeline_from_path(path: Path, dt: float) -> FootTimeline:
    """Rebuild the timeline of ``/walk/footsteps``; ``k_now`` from ``header.stamp``.

    Raises :class:`~walk_control.core.foot_timeline.TimelineError` (a ``ValueError``) for
    unknown frame ids, non-finite values or keyframes that do not form a timeline.
    """
    return _timeline_from_keys(_path_keys(path), stamp_to_ns(path.header.stamp), dt)


def _path_keys(path: Path) -> Iterable[Key]:
    for ps in path.poses:
        p, q = ps.pose.position, ps.pose.orientation
        yield (ps.header.frame_id, stamp_to_ns(ps.header.stamp), p.x, p.y, q.x, q.y, q.z, q.w)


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


def timeline_from_cdr(data: bytes, dt: float) -> FootTimeline:
    """:func:`timeline_from_path` straight from the serialized ``nav_msgs/Path`` (little-endian
    CDR as DDS delivers it to a ``raw=True`` subscription), without building the ~150 Python
    message objects of a deserialized Path (~10x cheaper; identical rows,
    ``test_conversions_cdr.py``). Raises :class:`TimelineError` for a malformed or truncated
    buffer as for bad content; a big-endian buffer is deserialized the ordinary way."""
    if not is_little_endian(data):
        try:
            return timeline_from_path(_deserialize_path(data), dt)
        except TimelineError:
            raise
        except Exception as exc:
            raise TimelineError(f"footsteps: not a nav_msgs/Path ({exc})") from exc
    try:
        stamp, poses = read_path(data)
    except ValueError as exc:
        raise TimelineError(f"footsteps: {exc}") from exc
    keys = ((fid, ns, p[0], p[1], p[3], p[4], p[5], p[6]) for fid, ns, p in poses)
    return _timeline_from_keys(keys, stamp, dt)


class RawFootsteps:
    """``/walk/footsteps`` as received with ``raw=True`` (CDR bytes): ``header.stamp`` read from
    the bytes, the message deserialized only when asked (:meth:`message`).

    The footsteps change only when a step is committed or modified, but a ``Path`` of ~25
    ``PoseStamped`` costs each subscriber ~2 ms of Python object construction per tick; with
    the raw bytes the :class:`TimelineCache` compares everything after the stamp instead.
    """

    __slots__ = ("_msg", "data", "header")

    def __init__(self, data: bytes) -> None:
        data = bytes(data)
        if len(data) < 12 or not is_little_endian(data):
            msg = _deserialize_path(data)
            self.data, self.header, self._msg = data, msg.header, msg
            return
        sec, nsec = read_stamp(data)
        self.data = data
        self.header = Header(stamp=Time(sec=sec, nanosec=nsec))
        self._msg: Path | None = None

    @property
    def body(self) -> bytes:
        """Everything after the header stamp (frame id and poses)."""
        return self.data[12:]

    def message(self) -> Path:
        if self._msg is None:
            self._msg = _deserialize_path(self.data)
        return self._msg


def _deserialize_path(data: bytes) -> Path:
    from rclpy.serialization import deserialize_message

    return deserialize_message(data, Path)


class TimelineCache:
    """``/walk/footsteps`` → :class:`FootTimeline`, rebuilt only when the keyframes change.

    The pattern generator sends the footsteps every tick but they change only when a step is
    committed or modified; comparing the raw fields is ~7× cheaper than rebuilding. The
    cached timeline's ``k_now`` is the first message's: query with explicit samples.
    """

    def __init__(self) -> None:
        self._key: object = None
        self._timeline: FootTimeline | None = None
        self.rebuilds = 0

    def get(self, path: Path | RawFootsteps, dt: float) -> FootTimeline:
        if isinstance(path, RawFootsteps):
            key: object = path.body
            if key != self._key or self._timeline is None:
                self._timeline = _in_range(timeline_from_cdr(path.data, dt))  # raises first
                self._key = key
                self.rebuilds += 1
            return self._timeline
        key = tuple(_path_keys(path))
        if key != self._key or self._timeline is None:
            self._timeline = _in_range(timeline_from_path(path, dt))  # raises first
            self._key = key
            self.rebuilds += 1
        return self._timeline


def _in_range(tl: FootTimeline) -> FootTimeline:
    """``ValueError`` unless every keyframe is a finite pose within the world
    (:data:`~walk_control.nodes.wire.ranges.WORLD_EXTENT`): a footstep at 1e30 m parsed and
    made the controller's step non-finite."""
    for row in tl.rows():
        x, y, yaw = (float(v) for v in row[2:5])
        if not (abs(x) <= WORLD_EXTENT and abs(y) <= WORLD_EXTENT and abs(yaw) <= 1e3):
            raise ValueError(f"footsteps: keyframe ({x}, {y}, {yaw}) outside the world")
    return tl
