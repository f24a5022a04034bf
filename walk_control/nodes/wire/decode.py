"""The chain's typed inputs read straight from their CDR bytes (``raw=True`` subscriptions).

rclpy's typed take builds the Python message object field by field through its checked
setters: measured on the project's machine (``rclpy.serialization.deserialize_message``, the
same conversion) 91 µs for a 26-joint ``JointState``, 137 µs for an ``Imu``, 115 µs for the
101-point ``PointCloud2`` of ``/walk/zmp_reference`` and 225 µs for the 3-pose ``PoseArray``
of ``/walk/foot_targets`` — about 0.6 ms per tick in ``zmp_controller`` alone, more than its
compute. Read with ``struct`` they cost a few µs; written here because no maintained reader
produces rclpy-compatible objects at that cost (rosbags' deserializer builds dataclasses at
~20-40 µs per message).

The readers return light views with the attributes the walk reads (``header.stamp.sec``,
``name``, ``position`` as ``array('d')`` like rclpy's, ``orientation.x`` ...), so the contract
checks (:mod:`walk_control.nodes.wire.ranges`) and the nodes' compute use them unchanged.
Layout: XCDR1 as rmw_fastrtps writes it (primitives aligned to their size relative to the
body, sequence counts and string lengths to 4, the elements of an empty sequence not
aligned); a big-endian buffer (another RMW or host) falls back to rclpy's deserializer.
Malformed or truncated bytes raise ``ValueError`` (``struct.error``, ``UnicodeDecodeError``):
the lockstep node counts and logs them as rejected (``LockstepNode._on_raw``).
"""

from __future__ import annotations

import importlib
import struct
import sys
from array import array
from typing import Any

__all__ = [
    "imu_from_cdr",
    "joint_state_from_cdr",
    "point_cloud2_from_cdr",
    "pose_array_from_cdr",
]

_LITTLE_HOST = sys.byteorder == "little"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_IMU = struct.Struct("<37d")
_POSE = struct.Struct("<7d")
_CLOUD_DIMS = struct.Struct("<II")
_FIELD = struct.Struct("<I")
_STEPS = struct.Struct("<II")


class _Time:
    __slots__ = ("nanosec", "sec")

    def __init__(self, sec: int, nanosec: int) -> None:
        self.sec = sec
        self.nanosec = nanosec


class _Header:
    __slots__ = ("frame_id", "stamp")

    def __init__(self, stamp: _Time, frame_id: str) -> None:
        self.stamp = stamp
        self.frame_id = frame_id


class _Vector3:
    __slots__ = ("x", "y", "z")

    def __init__(self, x: float, y: float, z: float) -> None:
        self.x, self.y, self.z = x, y, z


class _Quaternion:
    __slots__ = ("w", "x", "y", "z")

    def __init__(self, x: float, y: float, z: float, w: float) -> None:
        self.x, self.y, self.z, self.w = x, y, z, w


class JointStateView:
    """``sensor_msgs/JointState`` as read from CDR (``position`` etc.: ``array('d')``)."""

    __slots__ = ("effort", "header", "name", "position", "velocity")

    def __init__(
        self, header: _Header, name: list[str], position: array, velocity: array, effort: array
    ) -> None:
        self.header, self.name = header, name
        self.position, self.velocity, self.effort = position, velocity, effort


class ImuView:
    """``sensor_msgs/Imu`` as read from CDR (covariances: tuples of 9)."""

    __slots__ = (
        "angular_velocity",
        "angular_velocity_covariance",
        "header",
        "linear_acceleration",
        "linear_acceleration_covariance",
        "orientation",
        "orientation_covariance",
    )

    def __init__(self, header: _Header, v: tuple[float, ...]) -> None:
        self.header = header
        self.orientation = _Quaternion(v[0], v[1], v[2], v[3])
        self.orientation_covariance = v[4:13]
        self.angular_velocity = _Vector3(v[13], v[14], v[15])
        self.angular_velocity_covariance = v[16:25]
        self.linear_acceleration = _Vector3(v[25], v[26], v[27])
        self.linear_acceleration_covariance = v[28:37]


class PoseView:
    __slots__ = ("orientation", "position")

    def __init__(self, v: tuple[float, ...]) -> None:
        self.position = _Vector3(v[0], v[1], v[2])
        self.orientation = _Quaternion(v[3], v[4], v[5], v[6])


class PoseArrayView:
    """``geometry_msgs/PoseArray`` as read from CDR."""

    __slots__ = ("header", "poses")

    def __init__(self, header: _Header, poses: list[PoseView]) -> None:
        self.header, self.poses = header, poses


class PointFieldView:
    __slots__ = ("count", "datatype", "name", "offset")

    def __init__(self, name: str, offset: int, datatype: int, count: int) -> None:
        self.name, self.offset, self.datatype, self.count = name, offset, datatype, count


class PointCloud2View:
    """``sensor_msgs/PointCloud2`` as read from CDR (``data``: bytes)."""

    __slots__ = (
        "data",
        "fields",
        "header",
        "height",
        "is_bigendian",
        "is_dense",
        "point_step",
        "row_step",
        "width",
    )

    def __init__(
        self,
        header: _Header,
        height: int,
        width: int,
        fields: list[PointFieldView],
        is_bigendian: bool,
        point_step: int,
        row_step: int,
        data: bytes,
        is_dense: bool,
    ) -> None:
        self.header, self.height, self.width, self.fields = header, height, width, fields
        self.is_bigendian, self.point_step, self.row_step = is_bigendian, point_step, row_step
        self.data, self.is_dense = data, is_dense


def _little(data: bytes) -> bool:
    """CDR little-endian encapsulation on a little-endian host (else: rclpy's reader)."""
    return _LITTLE_HOST and len(data) >= 4 and data[0] == 0 and data[1] == 1


def _count(view: memoryview, pos: int) -> tuple[int, int]:
    """A sequence count / string length (aligned to 4) and the position after it."""
    pos = (pos + 3) & ~3
    (n,) = _U32.unpack_from(view, pos)
    if n > len(view) - pos - 4:  # every element takes at least one byte
        raise ValueError(f"count {n} at byte {pos} cannot fit in {len(view)} bytes")
    return n, pos + 4


def _string(view: memoryview, pos: int) -> tuple[str, int]:
    n, pos = _count(view, pos)
    if n < 1 or pos + n > len(view):
        raise ValueError(f"bad string length {n} at byte {pos - 4}")
    return bytes(view[pos : pos + n - 1]).decode(), pos + n


def _header(view: memoryview) -> tuple[_Header, int]:
    sec, nsec = _STAMP.unpack_from(view, 0)
    frame, pos = _string(view, 8)
    return _Header(_Time(sec, nsec), frame), pos


def _doubles(view: memoryview, pos: int) -> tuple[array, int]:
    n, pos = _count(view, pos)
    out = array("d")
    if n:
        pos = (pos + 7) & ~7
        end = pos + 8 * n
        if end > len(view):
            raise ValueError(f"{n} doubles at byte {pos} beyond the {len(view)} bytes")
        out.frombytes(view[pos:end])
        pos = end
    return out, pos


def _decode(fn: Any, data: bytes, rclpy_type: tuple[str, str]) -> Any:
    """``fn`` on the body of a little-endian buffer; any other goes to rclpy's deserializer
    (``rclpy_type``: module and class of the message, imported only then)."""
    if not _little(data):
        from rclpy.serialization import deserialize_message

        module, name = rclpy_type
        return deserialize_message(bytes(data), getattr(importlib.import_module(module), name))
    try:
        return fn(memoryview(data)[4:])  # CDR alignment counts from the body's start
    except (struct.error, IndexError) as exc:
        raise ValueError(f"malformed CDR ({exc})") from exc


def joint_state_from_cdr(data: bytes) -> Any:
    """``sensor_msgs/JointState`` (``/joint_states``, ``/fsr/raw``, ``/walk/controller_state``)."""

    def read(view: memoryview) -> JointStateView:
        header, pos = _header(view)
        n, pos = _count(view, pos)
        names, pos = _names(data, view, pos, n)
        position, pos = _doubles(view, pos)
        velocity, pos = _doubles(view, pos)
        effort, _ = _doubles(view, pos)
        return JointStateView(header, names, position, velocity, effort)

    return _decode(read, data, ("sensor_msgs.msg", "JointState"))


# the last names block per count: a topic's names repeat every tick, so parsing them (26
# strings: ~3/4 of the whole message's cost) is done once; equal bytes parse to equal names
_NAMES: dict[tuple[int, int], tuple[bytes, list[str]]] = {}


def _names(data: bytes, view: memoryview, pos: int, n: int) -> tuple[list[str], int]:
    """``n`` strings from ``pos`` (body offsets) and the position after them."""
    key = (n, pos & 3)  # strings align relative to the body: equal bytes at equal phase
    cached = _NAMES.get(key)
    if cached is not None:
        block, names = cached
        if data.startswith(block, 4 + pos):
            return list(names), pos + len(block)
    start = pos
    names = []
    for _ in range(n):
        s, pos = _string(view, pos)
        names.append(s)
    if key in _NAMES or len(_NAMES) < 16:
        _NAMES[key] = (bytes(view[start:pos]), names)
    return list(names), pos


def imu_from_cdr(data: bytes) -> Any:
    """``sensor_msgs/Imu`` (``/imu``)."""

    def read(view: memoryview) -> ImuView:
        header, pos = _header(view)
        return ImuView(header, _IMU.unpack_from(view, (pos + 7) & ~7))

    return _decode(read, data, ("sensor_msgs.msg", "Imu"))


def pose_array_from_cdr(data: bytes) -> Any:
    """``geometry_msgs/PoseArray`` (``/walk/foot_targets``)."""

    def read(view: memoryview) -> PoseArrayView:
        header, pos = _header(view)
        n, pos = _count(view, pos)
        if n * 56 > len(view):
            raise ValueError(f"{n} poses cannot fit in {len(view)} bytes")
        poses = []
        if n:
            pos = (pos + 7) & ~7
            for _ in range(n):
                poses.append(PoseView(_POSE.unpack_from(view, pos)))
                pos += 56
        return PoseArrayView(header, poses)

    return _decode(read, data, ("geometry_msgs.msg", "PoseArray"))


def point_cloud2_from_cdr(data: bytes) -> Any:
    """``sensor_msgs/PointCloud2`` (``/walk/zmp_reference``)."""

    def read(view: memoryview) -> PointCloud2View:
        header, pos = _header(view)
        pos = (pos + 3) & ~3
        height, width = _CLOUD_DIMS.unpack_from(view, pos)
        n, pos = _count(view, pos + 8)
        fields = []
        for _ in range(n):
            name, pos = _string(view, pos)
            pos = (pos + 3) & ~3
            (offset,) = _FIELD.unpack_from(view, pos)
            datatype = view[pos + 4]
            pos = (pos + 5 + 3) & ~3
            (count,) = _FIELD.unpack_from(view, pos)
            pos += 4
            fields.append(PointFieldView(name, offset, datatype, count))
        is_bigendian = bool(view[pos])
        pos = (pos + 1 + 3) & ~3
        point_step, row_step = _STEPS.unpack_from(view, pos)
        n, pos = _count(view, pos + 8)
        if pos + n > len(view):
            raise ValueError(f"{n} data bytes at byte {pos} beyond the {len(view)} bytes")
        cloud_data = bytes(view[pos : pos + n])
        is_dense = bool(view[pos + n])
        return PointCloud2View(
            header, height, width, fields, is_bigendian, point_step, row_step, cloud_data, is_dense
        )

    return _decode(read, data, ("sensor_msgs.msg", "PointCloud2"))
