"""Shared pieces of the bag tools: type store, CDR normalisation, QoS, message conversion.

Nothing here imports rclpy: ``nao-walk bag info`` and ``compare`` run without the ROS wheels.
The rclpy message classes (rosidl Python packages) are imported by name only where needed.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Iterable, Mapping
from dataclasses import fields, is_dataclass
from functools import cache
from typing import Any

import numpy as np
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from walk_control.nodes.wire import cdr

__all__ = [
    "HIDDEN_TOPICS",
    "BagError",
    "cdr_length",
    "flatten",
    "from_rosbags",
    "normalize_cdr",
    "qos_from_rclpy",
    "qos_to_rclpy",
    "rclpy_class",
    "to_rosbags",
    "typestore",
]

# Topics every rclpy node offers; never recorded unless asked for by name.
HIDDEN_TOPICS = frozenset({"/rosout", "/parameter_events"})

# The bag's message definitions are those of the distro we run (ROS 2 Jazzy).
STORE = getattr(Stores, "ROS2_JAZZY", Stores.ROS2_HUMBLE)

# rosbag2 writes "infinite" durations like this (rmw's RMW_DURATION_INFINITE split in s, ns).
_INFINITE = QosTime(sec=9223372036, nsec=854775807)


class BagError(RuntimeError):
    """A bag cannot be written, read or played; the message names the file and the problem."""


@cache
def typestore() -> Typestore:
    """The rosbags type store for ROS 2 Jazzy (common_interfaces included)."""
    return get_typestore(STORE)


def rclpy_class(msgtype: str) -> type:
    """The rosidl Python class of ``pkg/msg/Name`` (raises ``BagError`` if not installed)."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError) as exc:
        raise BagError(f"message type {msgtype!r} is not available in this Python: {exc}") from exc


def normalize_cdr(raw: bytes | memoryview, msgtype: str, *, canonical: bool = False) -> bytes:
    """Validate CDR bytes and cut rclpy's trailing garbage, so every CDR reader accepts them.

    ``rclpy.serialization.serialize_message`` (and raw publishing of its output) returns a
    buffer longer than the message: when a message ends in sequences, the length is the
    serializer's size *estimate* (4 to 8 bytes more, uninitialised memory), and alignment
    padding inside is uninitialised too.  Fast-CDR ignores the tail, but rosbags' strict
    reader rejects it ("CDR message size mismatch").  Bytes received over DDS from a typed
    publisher are exact.  We walk the message's CDR layout (``cdr_length``; bounds-checked,
    rosbags' alignment rules) and keep its length rounded up to 4 bytes, as DDS sends it;
    ``canonical=True`` instead parses and re-serialises with rosbags, which also zeroes the
    padding (deterministic bytes, several times the cost).
    """
    data = bytes(raw)
    if len(data) < 4 or data[:2] not in (b"\x00\x00", b"\x00\x01"):
        raise BagError(f"{msgtype}: not a CDR message (bad encapsulation header)")
    little = bool(data[1])
    if canonical:
        store = typestore()
        try:
            message = store.deserialize_cdr(data[: 4 + _rosbags_length(data, msgtype)], msgtype)
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f"{msgtype}: CDR data does not parse ({exc})") from exc
        return bytes(store.serialize_cdr(message, msgtype, little_endian=little))
    try:
        end = cdr_length(data, msgtype)
    except cdr.UnsupportedLayoutError:
        end = _rosbags_length(data, msgtype)
    return data[: min(len(data), 4 + ((end + 3) & ~3))]


def _rosbags_length(data: bytes, msgtype: str) -> int:
    """Length of the CDR body by a full rosbags parse (validates everything)."""
    store = typestore()
    msgdef = store.get_msgdef(msgtype)
    func = msgdef.deserialize_cdr_le if data[1] else msgdef.deserialize_cdr_be
    try:
        _, pos = func(data[4:], 0, msgdef.cls, store)
    except Exception as exc:  # struct.error, UnicodeDecodeError, IndexError, ValueError
        problem = f"{type(exc).__name__}: {exc}"
        raise BagError(f"{msgtype}: CDR data does not parse ({problem})") from None
    if pos + 4 > len(data):
        raise BagError(f"{msgtype}: CDR data truncated ({len(data)} bytes, need {pos + 4})")
    return pos


def cdr_length(data: bytes, msgtype: str) -> int:
    """Length of the CDR body (after the 4-byte header) of a ``msgtype`` message.

    Follows rosbags' (= Fast-CDR's) layout: every primitive aligned to its size, string
    lengths and sequence counts to 4, the elements of an empty sequence not aligned. Raises
    ``BagError`` if the data are too short for what the layout announces.
    """
    fielddefs = typestore().fielddefs
    if msgtype not in fielddefs:
        raise BagError(f"unknown message type {msgtype!r}")
    try:
        return cdr.body_length(data, cdr.layout(fielddefs, msgtype))
    except ValueError as exc:
        raise BagError(f"{msgtype}: CDR data truncated or corrupt ({exc})") from None


def ensure_type(msgtype: str, msgdef: str | None = None) -> bool:
    """Make ``msgtype`` known to the type store (from the bag's definition if needed)."""
    store = typestore()
    if msgtype in store.fielddefs:
        return True
    if not msgdef:
        return False
    from rosbags.typesys import get_types_from_msg

    try:
        store.register(get_types_from_msg(msgdef, msgtype))
    except Exception:  # an unparsable or IDL definition: treat the type as unknown
        return False
    return msgtype in store.fielddefs


# --- QoS -----------------------------------------------------------------------------------


def _qos_time(duration: Any) -> QosTime:
    ns = int(getattr(duration, "nanoseconds", 0))
    if ns <= 0 or ns >= 2**63 - 1:
        return _INFINITE if ns else QosTime(0, 0)
    return QosTime(*divmod(ns, 1_000_000_000))


def qos_from_rclpy(profile: Any) -> Qos:
    """rclpy ``QoSProfile`` (e.g. from ``get_publishers_info_by_topic``) → rosbags ``Qos``."""

    def enum(cls: type, value: Any) -> Any:
        try:
            return cls(int(value))
        except ValueError:
            return cls.UNKNOWN

    return Qos(
        history=enum(QosHistory, profile.history),
        depth=int(profile.depth),
        reliability=enum(QosReliability, profile.reliability),
        durability=enum(QosDurability, profile.durability),
        deadline=_qos_time(profile.deadline),
        lifespan=_qos_time(profile.lifespan),
        liveliness=enum(QosLiveliness, profile.liveliness),
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def playback_qos(profiles: Iterable[Qos]) -> tuple[bool, bool, int]:
    """(reliable, transient_local, depth) for re-publishing a topic, as rosbag2 play adapts.

    Reliable / transient-local only if every recorded publisher offered it (a reliable
    publisher can serve best-effort subscribers, not the other way round). Depth 10 when the
    discovery did not tell (DDS discovery reports depth 0).
    """
    profiles = list(profiles)
    if not profiles:
        return True, False, 10
    reliable = all(p.reliability == QosReliability.RELIABLE for p in profiles)
    latched = all(p.durability == QosDurability.TRANSIENT_LOCAL for p in profiles)
    depth = max((p.depth for p in profiles), default=0)
    return reliable, latched, depth if depth > 0 else 10


def qos_to_rclpy(profiles: Iterable[Qos], min_depth: int = 0) -> Any:
    """rclpy ``QoSProfile`` for a player's publisher (see ``playback_qos``); a deeper history
    than recorded (``min_depth``) lets reliable delivery catch up in fast replays."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable, latched, depth = playback_qos(profiles)
    if not latched:  # a latched topic keeps its recorded depth (what late joiners get)
        depth = max(depth, min_depth)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


# --- rclpy message <-> rosbags dataclass ---------------------------------------------------


def _is_rclpy_msg(value: Any) -> bool:
    return hasattr(type(value), "get_fields_and_field_types")


def to_rosbags(msg: Any, msgtype: str | None = None) -> Any:
    """Convert an rclpy message field by field into the rosbags dataclass of the same type.

    Uses ``get_fields_and_field_types()``; numeric arrays become numpy arrays of the rosbags
    dtype, nested messages recurse.  Works for any type known to both sides.
    """
    store = typestore()
    if msgtype is None:
        module = type(msg).__module__.split(".")  # e.g. sensor_msgs.msg._joint_state
        msgtype = f"{module[0]}/{module[1]}/{type(msg).__name__}"
    kwargs: dict[str, Any] = {}
    for name, _ in store.fielddefs[msgtype][1]:
        kwargs[name] = _convert_in(getattr(msg, name), store, msgtype, name)
    return store.types[msgtype](**kwargs)


def _msg_fields(obj: Any) -> list[str]:
    """Data field names of a rosbags dataclass (its constants are ClassVar pseudo-fields)."""
    return [f.name for f in fields(obj) if not str(f.type).startswith("ClassVar")]


def _convert_in(value: Any, store: Typestore, msgtype: str, name: str) -> Any:
    if _is_rclpy_msg(value):
        return to_rosbags(value)
    if isinstance(value, (list, tuple)) and value and _is_rclpy_msg(value[0]):
        return [to_rosbags(v) for v in value]
    if isinstance(value, bytes) and len(value) == 1 and _array_dtype(msgtype, name) is None:
        return value[0]  # rclpy's `byte` scalar is a bytes object, rosbags' an int
    if isinstance(value, (np.ndarray, list, tuple, bytes)) or type(value).__name__ == "array":
        dtype = _array_dtype(msgtype, name)
        if dtype is not None:
            return np.asarray(value, dtype=dtype)
        return list(value)
    return value


@cache
def _array_dtype(msgtype: str, name: str) -> np.dtype | None:
    """The numpy dtype rosbags uses for a numeric array field (None for other fields)."""
    fielddef = dict(typestore().fielddefs[msgtype][1])[name]
    # fielddef: (Nodetype.ARRAY|SEQUENCE, ((Nodetype.BASE, (type, bound)), size))
    if fielddef[0].name not in ("ARRAY", "SEQUENCE"):
        return None
    try:
        inner = fielddef[1][0]
        if inner[0].name != "BASE":
            return None
        base = inner[1][0]
    except (TypeError, IndexError, AttributeError):
        return None
    dtypes = {
        "bool": np.bool_,
        "byte": np.uint8,
        "char": np.uint8,
        "int8": np.int8,
        "uint8": np.uint8,
        "int16": np.int16,
        "uint16": np.uint16,
        "int32": np.int32,
        "uint32": np.uint32,
        "int64": np.int64,
        "uint64": np.uint64,
        "float32": np.float32,
        "float64": np.float64,
    }
    return np.dtype(dtypes[base]) if base in dtypes else None


def from_rosbags(obj: Any) -> Any:
    """Convert a rosbags dataclass into the rclpy message of the same type (field by field)."""
    msg = rclpy_class(obj.__msgtype__)()
    for name in msg.get_fields_and_field_types():
        value = getattr(obj, name)
        if isinstance(getattr(msg, name), bytes) and isinstance(value, int):
            value = bytes([value])
        elif is_dataclass(value):
            value = from_rosbags(value)
        elif isinstance(value, list) and value and is_dataclass(value[0]):
            value = [from_rosbags(v) for v in value]
        elif isinstance(value, np.ndarray):
            current = getattr(msg, name)
            value = value.tolist() if isinstance(current, list) else value
            if isinstance(current, bytes):
                value = bytes(np.asarray(value, dtype=np.uint8))
        setattr(msg, name, value)
    return msg


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Leaf fields of a rosbags message as ``{"path": value}``, numbers as floats.

    A message with a ``name`` list keys its same-length numeric arrays by name
    (``position[LHipRoll]``), so JointStates with different joint orders compare per joint.
    """
    out: dict[str, Any] = {}
    if not is_dataclass(obj):
        out[prefix or "value"] = obj
        return out
    names = getattr(obj, "name", None)
    keyed = isinstance(names, list) and all(isinstance(n, str) for n in names)
    for fname in _msg_fields(obj):
        value = getattr(obj, fname)
        path = f"{prefix}.{fname}" if prefix else fname
        if is_dataclass(value):
            out.update(flatten(value, path))
        elif isinstance(value, list) and value and is_dataclass(value[0]):
            for i, item in enumerate(value):
                out.update(flatten(item, f"{path}[{i}]"))
        elif isinstance(value, np.ndarray):
            if keyed and fname != "name" and len(value) == len(names):
                labels = list(names)
            else:
                labels = [str(i) for i in range(len(value))]
                out[f"{path}.len"] = float(len(value))
            for label, v in zip(labels, value.tolist(), strict=True):
                out[f"{path}[{label}]"] = float(v)
        elif isinstance(value, list) and keyed and fname == "name":
            out[path] = ",".join(sorted(value))  # the joint set, whatever the order
        elif isinstance(value, list):
            out[f"{path}.len"] = float(len(value))
            for i, v in enumerate(value):
                out[f"{path}[{i}]"] = v
        elif isinstance(value, bool):
            out[path] = float(value)
        elif isinstance(value, (int, float)):
            out[path] = float(value)
        else:
            out[path] = value
    return out


def abs_diff(a: Any, b: Any) -> float | None:
    """|a - b| for numbers (NaN equals NaN, NaN vs number is inf); None if not numbers."""
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) or math.isnan(b):
            return 0.0 if (math.isnan(a) and math.isnan(b)) else math.inf
        if a == b:
            return 0.0
        return abs(a - b)
    return None


def stamp_ns(obj: Any) -> int | None:
    """``header.stamp`` of a rosbags message in ns (None if it has no header)."""
    header = getattr(obj, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return None
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def as_mapping(value: Mapping[str, str] | Iterable[str] | None) -> dict[str, str]:
    """Remappings given as ``{"a": "b"}`` or ``["a:=b", ...]``."""
    if value is None:
        return {}
    if isinstance(value, Mapping):
        return dict(value)
    out: dict[str, str] = {}
    for item in value:
        src, sep, dst = item.partition(":=")
        if not sep or not src or not dst:
            raise BagError(f"remap {item!r}: expected FROM:=TO")
        out[src] = dst
    return out
