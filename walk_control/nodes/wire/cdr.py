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
from functools import cache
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


def read_stamp_ns(data: bytes) -> int:
    """:func:`read_stamp` in nanoseconds."""
    sec, nsec = _I32.unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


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


# -- the length of any message (bag writer) ---------------------------------------------------

_PRIM_SIZE = {
    "bool": 1, "byte": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2,
    "int32": 4, "uint32": 4, "float32": 4, "int64": 8, "uint64": 8, "float64": 8,
}  # fmt: skip
_MAX_SEQUENCE = 1 << 28


class UnsupportedLayoutError(Exception):
    """A layout the walker does not handle (wstring): use the rosbags parser."""


def layout(fielddefs: Any, msgtype: str) -> tuple[tuple[Any, ...], ...]:
    """The fields of ``msgtype`` (rosbags' ``Typestore.fielddefs``) as walker ops, compiled
    once per type."""
    return _layout(_Defs(fielddefs), msgtype)


class _Defs:
    """A hashable handle on a type store's field definitions (for the compile cache)."""

    __slots__ = ("defs",)

    def __init__(self, defs: Any) -> None:
        self.defs = defs

    def __hash__(self) -> int:
        return id(self.defs)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Defs) and other.defs is self.defs


@cache
def _layout(defs: _Defs, msgtype: str) -> tuple[tuple[Any, ...], ...]:
    ops: list[tuple[Any, ...]] = []
    for _, (node, spec) in defs.defs[msgtype][1]:
        kind = node.name
        if kind == "BASE":
            ops.append(_base_op(spec[0], "", 0))
        elif kind == "NAME":
            ops.append(("msg", _layout(defs, spec)))
        else:
            (inner_node, inner_spec), count = spec
            mode = "seq" if kind == "SEQUENCE" else "arr"
            if inner_node.name == "BASE":
                ops.append(_base_op(inner_spec[0], mode, count))
            else:
                ops.append((f"{mode}msg", count, _layout(defs, inner_spec)))
    return tuple(ops)


def _base_op(name: str, mode: str, count: int) -> tuple[Any, ...]:
    if name == "string":
        return (f"{mode}str", count)
    if name in _PRIM_SIZE:
        return (f"{mode}prim", count, _PRIM_SIZE[name])
    raise UnsupportedLayoutError(name)


def _walk(data: bytes, pos: int, plan: tuple[tuple[Any, ...], ...], unpack: Any) -> int:
    """Position after a message starting at ``pos`` (offsets relative to the CDR body)."""
    n_data = len(data)
    for op in plan:
        kind = op[0]
        if kind == "prim":
            size = op[2]
            pos = ((pos + size - 1) & -size) + size
        elif kind == "str":
            pos = (pos + 3) & -4
            (length,) = unpack(data, pos + 4)
            if length < 1:
                raise ValueError(f"string length {length}")
            pos += 4 + length
        elif kind == "msg":
            pos = _walk(data, pos, op[1], unpack)
        else:
            if kind.startswith("seq"):
                pos = (pos + 3) & -4
                (count,) = unpack(data, pos + 4)
                pos += 4
                if count > _MAX_SEQUENCE or count > n_data - 4 - pos:
                    raise ValueError(f"sequence of {count} in {n_data} bytes")
            else:
                count = op[1]
            sub = kind[3:]
            if sub == "prim":
                size = op[2]
                if count:
                    pos = ((pos + size - 1) & -size) + count * size
            elif sub == "str":
                for _ in range(count):
                    pos = (pos + 3) & -4
                    (length,) = unpack(data, pos + 4)
                    if length < 1:
                        raise ValueError(f"string length {length}")
                    pos += 4 + length
            else:
                for _ in range(count):
                    pos = _walk(data, pos, op[2], unpack)
        if pos + 4 > n_data:
            raise ValueError(f"needs {pos + 4} bytes, has {n_data}")
    return pos


def body_length(data: bytes, plan: tuple[tuple[Any, ...], ...]) -> int:
    """Length of the CDR body (after the 4-byte header) of a message of layout ``plan``.

    Follows Fast-CDR's (and rosbags') layout: every primitive aligned to its size, string
    lengths and sequence counts to 4, the elements of an empty sequence not aligned.
    ``ValueError`` if the data are too short for what the layout announces.
    """
    unpack = struct.Struct("<I" if data[1] else ">I").unpack_from
    try:
        return _walk(data, 0, plan, unpack)
    except struct.error as exc:
        raise ValueError(str(exc)) from None
