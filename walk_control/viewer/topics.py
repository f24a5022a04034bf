"""The topics the viewer reads, what it draws from each, and their decoders.

Every decoder takes the serialized CDR bytes (what a bag holds and what a ``raw=True``
subscription delivers) and returns the value the scene needs; the message layouts are the
walk's own (``walk_control.nodes.wire``: one module per topic). A decoder raises
``ValueError`` for a message it cannot use; the recording counts and logs that as a rejection.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from walk_control.core.robot_model import BODY_JOINTS
from walk_control.nodes.wire.stamps import stamp_to_ns

__all__ = [
    "TOPICS",
    "TOPIC_BY_NAME",
    "TopicSpec",
    "header_stamp_ns",
    "message_class",
]

_JOINT_INDEX = {name: i for i, name in enumerate(BODY_JOINTS)}


@dataclass(frozen=True)
class TopicSpec:
    """One topic: its type, what the viewer shows from it, how to decode it."""

    name: str
    msgtype: str  # rosbag2 spelling, e.g. "sensor_msgs/msg/JointState"
    shows: str  # what the viewer loses without it (said in the status panel)
    decode: Callable[[bytes, float], Any]  # (cdr, dt) -> value; ValueError if unusable
    latched: bool = False  # transient-local publisher (subscribe the same way)


@functools.cache
def message_class(msgtype: str) -> type:
    pkg, _, name = msgtype.split("/")
    module = __import__(f"{pkg}.msg", fromlist=[name])
    return getattr(module, name)


def _deserialize(data: bytes, msgtype: str) -> Any:
    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(bytes(data), message_class(msgtype))
    except Exception as exc:  # rclpy raises its own error types for bad CDR
        raise ValueError(f"not a {msgtype}: {exc}") from exc


def header_stamp_ns(data: bytes, msgtype: str) -> int:
    """``header.stamp`` [ns] of a message that begins with a ``std_msgs/Header`` (or is one);
    read from the bytes for little-endian CDR, else from the deserialized message."""
    from walk_control.nodes.wire.cdr import is_little_endian, read_stamp_ns

    if len(data) >= 12 and is_little_endian(data):
        return read_stamp_ns(data)
    msg = _deserialize(data, msgtype)
    return stamp_to_ns(msg.stamp if msgtype == "std_msgs/msg/Header" else msg.header.stamp)


def _finite(values: np.ndarray, what: str) -> np.ndarray:
    if not np.isfinite(values).all():
        raise ValueError(f"{what}: non-finite values")
    return values


def decode_joint_states(data: bytes, dt: float) -> np.ndarray:
    """``/joint_states`` → angles in ``BODY_JOINTS`` order (joints not named: NaN)."""
    msg = _deserialize(data, "sensor_msgs/msg/JointState")
    if len(msg.name) != len(msg.position):
        raise ValueError("joint_states: names and positions differ in length")
    q = np.full(len(BODY_JOINTS), math.nan)
    for name, value in zip(msg.name, msg.position, strict=True):
        i = _JOINT_INDEX.get(name)
        if i is not None:
            q[i] = value
    if np.isnan(q).all():
        raise ValueError("joint_states: none of the body joints named")
    if np.isinf(q).any():
        raise ValueError("joint_states: infinite angle")
    return q


def decode_pose(data: bytes, dt: float) -> np.ndarray:
    """``nav_msgs/Odometry`` → 4×4 pose of the child frame (the torso)."""
    from walk_control.core.stages import pose7_to_matrix

    msg = _deserialize(data, "nav_msgs/msg/Odometry")
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    pose = np.array([p.x, p.y, p.z, q.x, q.y, q.z, q.w])
    _finite(pose, "odometry")
    norm = float(np.linalg.norm(pose[3:]))
    if not abs(norm - 1.0) < 1e-3:
        raise ValueError(f"odometry: quaternion norm {norm} is not 1")
    return pose7_to_matrix(tuple(pose))


def decode_point(data: bytes, dt: float) -> np.ndarray:
    msg = _deserialize(data, "geometry_msgs/msg/PointStamped")
    return _finite(np.array([msg.point.x, msg.point.y, msg.point.z]), "point")


def decode_controller_state(data: bytes, dt: float) -> dict[str, float]:
    """``/walk/controller_state`` → name → value (NaN = not measured, as sent)."""
    msg = _deserialize(data, "sensor_msgs/msg/JointState")
    if len(msg.name) != len(msg.position):
        raise ValueError("controller_state: names and positions differ in length")
    values = dict(zip(msg.name, (float(v) for v in msg.position), strict=True))
    for key in ("com_x", "com_y", "zmp_x", "zmp_y"):
        if not math.isfinite(values.get(key, math.nan)):
            raise ValueError(f"controller_state: {key} missing or not finite")
    return values


def decode_zmp_reference(data: bytes, dt: float) -> np.ndarray:
    """``/walk/zmp_reference`` → the (N+1, 2) reference window of samples k..k+N."""
    from walk_control.nodes.wire.zmp_reference import zmp_reference_from_cloud

    msg = _deserialize(data, "sensor_msgs/msg/PointCloud2")
    if msg.width < 1:
        raise ValueError("zmp_reference: empty window")
    return zmp_reference_from_cloud(msg, msg.width)


def decode_footsteps(data: bytes, dt: float) -> Any:
    """``/walk/footsteps`` → :class:`~walk_control.core.foot_timeline.FootTimeline`."""
    from walk_control.nodes.wire.footsteps import timeline_from_cdr

    return timeline_from_cdr(bytes(data), dt)


def decode_step_modification(data: bytes, dt: float) -> list:
    """``/walk/step_modification`` → ``[(side, touchdown_k, new_xy)]`` (mostly empty)."""
    from walk_control.nodes.wire.step_modification import modifications_from_path

    return modifications_from_path(_deserialize(data, "nav_msgs/msg/Path"), dt)


def decode_wrench_force(data: bytes, dt: float) -> float:
    """``/fsr/left`` / ``/fsr/right`` → the foot's total normal force [N]."""
    msg = _deserialize(data, "geometry_msgs/msg/WrenchStamped")
    fz = float(msg.wrench.force.z)
    if not math.isfinite(fz):
        raise ValueError("fsr: non-finite force")
    return fz


def decode_fall(data: bytes, dt: float) -> int:
    """``/sim/fall`` → the time of the fall [ns]."""
    return stamp_to_ns(_deserialize(data, "std_msgs/msg/Header").stamp)


TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec(
        "/joint_states",
        "sensor_msgs/msg/JointState",
        "the robot's bodies (forward kinematics of the measured joints) and the feet taken",
        decode_joint_states,
    ),
    TopicSpec(
        "/sim/ground_truth/odom",
        "nav_msgs/msg/Odometry",
        "the true torso pose (else /odom's estimate places the robot)",
        decode_pose,
    ),
    TopicSpec(
        "/odom",
        "nav_msgs/msg/Odometry",
        "the walk's torso pose estimate (used when there is no ground truth)",
        decode_pose,
    ),
    TopicSpec(
        "/walk/footsteps",
        "nav_msgs/msg/Path",
        "planned footsteps, the support phase and which footsteps were taken",
        decode_footsteps,
    ),
    TopicSpec(
        "/walk/zmp_reference",
        "sensor_msgs/msg/PointCloud2",
        "the reference ZMP over the preview window",
        decode_zmp_reference,
    ),
    TopicSpec(
        "/walk/controller_state",
        "sensor_msgs/msg/JointState",
        "the model and measured ZMP and CoM",
        decode_controller_state,
    ),
    TopicSpec(
        "/sim/ground_truth/com",
        "geometry_msgs/msg/PointStamped",
        "the true CoM",
        decode_point,
    ),
    TopicSpec(
        "/walk/step_modification",
        "nav_msgs/msg/Path",
        "the step modifications",
        decode_step_modification,
    ),
    TopicSpec(
        "/fsr/left",
        "geometry_msgs/msg/WrenchStamped",
        "the measured contact of the left foot (support polygon; else the planned phase)",
        decode_wrench_force,
    ),
    TopicSpec(
        "/fsr/right",
        "geometry_msgs/msg/WrenchStamped",
        "the measured contact of the right foot (support polygon; else the planned phase)",
        decode_wrench_force,
    ),
    TopicSpec("/sim/fall", "std_msgs/msg/Header", "the fall marker", decode_fall, latched=True),
)

TOPIC_BY_NAME: dict[str, TopicSpec] = {t.name: t for t in TOPICS}
