"""CDR bytes of the chain's messages, written directly (``Publisher.publish(bytes)``).

rclpy's ``publish(msg)`` converts the Python message to C and serializes it: ~0.2 ms for a
``JointState`` of 26 joints on the project's machine, against ~0.03 ms for publishing bytes.
The sensor-to-command chain publishes a handful of such messages per tick, so the hot ones
are written here with ``struct``: XCDR1 little endian, the layout rmw_fastrtps produces
(``test/test_cdr_writer.py``: the same bytes as ``rclpy.serialization`` except alignment
padding, which rmw_fastrtps leaves uninitialised and we zero; decoded, the same message).
ROS-free.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Sequence
from typing import Any

from walk_control.nodes.wire.stamps import stamp_to_ns

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE, options 0
_I32 = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_POSE = struct.Struct("<7d")
Pose7 = tuple[float, float, float, float, float, float, float]  # x y z qx qy qz qw


class _Buffer:
    """Payload under construction; alignment is relative to the payload's start."""

    __slots__ = ("n", "parts")

    def __init__(self) -> None:
        self.parts: list[bytes] = [_ENCAPSULATION]
        self.n = 0

    def align(self, k: int) -> None:
        pad = -self.n % k
        if pad:
            self.parts.append(b"\x00" * pad)
            self.n += pad

    def raw(self, b: bytes) -> None:
        self.parts.append(b)
        self.n += len(b)

    def header(self, stamp_ns: int, frame: bytes) -> None:
        self.align(4)
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        self.raw(_I32.pack(sec, nsec))
        self.raw(frame)

    def doubles(self, values: Sequence[float]) -> None:
        self.align(4)
        self.raw(_U32.pack(len(values)))
        if values:
            self.align(8)
            self.raw(struct.pack(f"<{len(values)}d", *values))

    def bytes(self) -> bytes:
        return b"".join(self.parts)


def cdr_string(text: str) -> bytes:
    """A CDR string (length with the NUL, bytes, NUL) — 4-aligned by the caller."""
    b = text.encode()
    return _U32.pack(len(b) + 1) + b + b"\x00"


def _string_block(strings: Iterable[str]) -> bytes:
    """``sequence<string>`` from a 4-aligned offset."""
    out = bytearray()
    items = list(strings)
    out += _U32.pack(len(items))
    for s in items:
        out += b"\x00" * (-len(out) % 4)
        out += cdr_string(s)
    return bytes(out)


class JointStateWriter:
    """``sensor_msgs/JointState`` with fixed ``frame_id`` and ``name`` (the layout up to the
    arrays is computed once)."""

    def __init__(self, frame_id: str, names: Sequence[str]) -> None:
        self.frame = cdr_string(frame_id)
        self.names = tuple(names)
        self._names_block = _string_block(self.names)

    def __call__(
        self,
        stamp_ns: int,
        position: Sequence[float] = (),
        velocity: Sequence[float] = (),
        effort: Sequence[float] = (),
    ) -> bytes:
        buf = _Buffer()
        buf.header(stamp_ns, self.frame)
        buf.align(4)
        buf.raw(self._names_block)
        buf.doubles(position)
        buf.doubles(velocity)
        buf.doubles(effort)
        return buf.bytes()


def pose_array_cdr(stamp_ns: int, frame_id: str, poses: Sequence[Pose7]) -> bytes:
    """``geometry_msgs/PoseArray``."""
    buf = _Buffer()
    buf.header(stamp_ns, cdr_string(frame_id))
    buf.align(4)
    buf.raw(_U32.pack(len(poses)))
    for p in poses:
        buf.align(8)
        buf.raw(_POSE.pack(*p))
    return buf.bytes()


def path_cdr(stamp_ns: int, frame_id: str, poses: Sequence[tuple[int, str, Pose7]] = ()) -> bytes:
    """``nav_msgs/Path``; each pose ``(stamp_ns, frame_id, pose)`` is a ``PoseStamped``."""
    buf = _Buffer()
    buf.header(stamp_ns, cdr_string(frame_id))
    buf.align(4)
    buf.raw(_U32.pack(len(poses)))
    for ns, frame, p in poses:
        buf.header(ns, cdr_string(frame))
        buf.align(8)
        buf.raw(_POSE.pack(*p))
    return buf.bytes()


def _pose7_of(p: Any) -> Pose7:
    o, q = p.position, p.orientation
    return (o.x, o.y, o.z, q.x, q.y, q.z, q.w)


def pose_array_msg_cdr(msg: Any) -> bytes:
    """The bytes of a ``geometry_msgs/PoseArray`` message object (duck-typed: no rclpy)."""
    h = msg.header
    return pose_array_cdr(stamp_to_ns(h.stamp), h.frame_id, [_pose7_of(p) for p in msg.poses])


def path_msg_cdr(msg: Any) -> bytes:
    """The bytes of a ``nav_msgs/Path`` message object (duck-typed: no rclpy)."""
    h = msg.header
    poses = [
        (stamp_to_ns(p.header.stamp), p.header.frame_id, _pose7_of(p.pose)) for p in msg.poses
    ]
    return path_cdr(stamp_to_ns(h.stamp), h.frame_id, poses)


def clock_cdr(stamp_ns: int) -> bytes:
    """``rosgraph_msgs/Clock``."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return _ENCAPSULATION + _I32.pack(sec, nsec)


# -- reading ---------------------------------------------------------------------------------


def is_little_endian(data: bytes) -> bool:
    """The encapsulation header says CDR little-endian (what rmw_fastrtps delivers)."""
    return len(data) >= 4 and data[0] == 0 and data[1] == 1


def read_stamp(data: bytes) -> tuple[int, int]:
    """``header.stamp`` ``(sec, nanosec)`` of a little-endian message that starts with a
    Header (it is the first field after the encapsulation)."""
    return _I32.unpack_from(data, 4)


def read_path(data: bytes) -> tuple[int, list[tuple[str, int, Pose7]]]:
    """``nav_msgs/Path`` from little-endian CDR without building its Python message objects
    (~10x cheaper than deserializing ~25 ``PoseStamped``): the header stamp [ns] and per pose
    ``(frame_id, stamp [ns], (x, y, z, qx, qy, qz, qw))``. ``ValueError`` for a malformed or
    truncated buffer."""
    view = memoryview(data)[4:]  # CDR alignment counts from here

    def string(pos: int) -> tuple[str, int]:
        pos = (pos + 3) & ~3
        (n,) = _U32.unpack_from(view, pos)
        if n == 0 or pos + 4 + n > len(view):
            raise ValueError(f"bad string at byte {pos}")
        return bytes(view[pos + 4 : pos + 3 + n]).decode(), pos + 4 + n

    try:
        sec, nsec = _I32.unpack_from(view, 0)
        _, pos = string(8)  # header.frame_id
        pos = (pos + 3) & ~3
        (count,) = _U32.unpack_from(view, pos)
        pos += 4
        if count > len(view) // 64:  # a PoseStamped takes at least 72 bytes
            raise ValueError(f"{count} poses cannot fit in {len(view)} bytes")
        poses: list[tuple[str, int, Pose7]] = []
        for _ in range(count):
            pos = (pos + 3) & ~3
            s_sec, s_nsec = _I32.unpack_from(view, pos)
            fid, pos = string(pos + 8)
            pos = (pos + 7) & ~7
            pose = _POSE.unpack_from(view, pos)
            pos += 56
            poses.append((fid, s_sec * 1_000_000_000 + s_nsec, pose))
    except (struct.error, UnicodeDecodeError) as exc:
        raise ValueError(f"malformed CDR ({exc})") from exc
    return sec * 1_000_000_000 + nsec, poses
