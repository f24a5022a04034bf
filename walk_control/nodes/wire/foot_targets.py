"""``/walk/foot_targets`` (``geometry_msgs/PoseArray``, frame ``odom``, stamp t_k): the swing
leg's targets for sample k+1 — ``poses[0]`` left sole, ``poses[1]`` right sole, ``poses[2]``
the CoM target with the torso orientation target. One encoder (message and CDR) and one
decoder, both on :class:`~walk_control.core.stages.FootTargets` (positions and quaternions,
as the message carries them)."""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray
from std_msgs.msg import Header

from walk_control.core.stages import FootTargets, Pose7, pose7_to_matrix
from walk_control.nodes.wire.cdr import pose_array_cdr
from walk_control.nodes.wire.frames import ODOM_FRAME
from walk_control.nodes.wire.ranges import MAX_LEG_SPAN, WORLD_EXTENT

__all__ = [
    "foot_targets_cdr",
    "foot_targets_from_msg",
    "foot_targets_msg",
    "pose7_msg",
    "pose_msg_matrix",
]


def pose7_msg(p: Pose7) -> Pose:
    """``(x, y, z, qx, qy, qz, qw)`` → geometry_msgs/Pose, filled in place (nested keyword
    constructors cost ~3x more)."""
    m = Pose()
    pos, q = m.position, m.orientation
    pos.x, pos.y, pos.z = p[0], p[1], p[2]
    q.x, q.y, q.z, q.w = p[3], p[4], p[5], p[6]
    return m


def foot_targets_msg(stamp: Time, targets: FootTargets) -> PoseArray:
    """The message (for tools and tests; the node publishes :func:`foot_targets_cdr`)."""
    poses = (targets.left_pose, targets.right_pose, targets.com_pose)
    return PoseArray(
        header=Header(stamp=stamp, frame_id=ODOM_FRAME), poses=[pose7_msg(p) for p in poses]
    )


def foot_targets_cdr(stamp_ns: int, targets: FootTargets) -> bytes:
    """The message as CDR bytes, written without message objects."""
    poses = (targets.left_pose, targets.right_pose, targets.com_pose)
    return pose_array_cdr(stamp_ns, ODOM_FRAME, poses)


def foot_targets_from_msg(msg: PoseArray) -> FootTargets:
    """``ValueError`` unless there are 3 poses with finite values and a unit quaternion."""
    if len(msg.poses) != 3:
        raise ValueError(f"foot_targets needs 3 poses (left, right, CoM), got {len(msg.poses)}")
    for i, p in enumerate(msg.poses):
        q = p.orientation
        n = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
        if not (abs(n - 1.0) < 1e-3):  # NaN fails too
            raise ValueError(f"foot_targets pose {i}: quaternion norm {n} is not 1")
    for name, p in zip(("left", "right", "com"), msg.poses, strict=True):
        t = p.position  # the unit quaternions are finite, so only the positions can be not
        if not (
            abs(t.x) <= WORLD_EXTENT and abs(t.y) <= WORLD_EXTENT and abs(t.z) <= WORLD_EXTENT
        ):
            raise ValueError(
                f"foot_targets: {name} position non-finite or beyond ±{WORLD_EXTENT} m"
            )
    c = msg.poses[2].position
    for name, p in zip(("left", "right"), msg.poses[:2], strict=True):
        t = p.position
        span = math.sqrt((t.x - c.x) ** 2 + (t.y - c.y) ** 2 + (t.z - c.z) ** 2)
        if not (span <= MAX_LEG_SPAN):
            raise ValueError(f"foot_targets: {name} sole {span:.3f} m from the CoM target")
    left, right, com = (_pose7(p) for p in msg.poses)
    return FootTargets(left, right, com)


def _pose7(p: Pose) -> Pose7:
    t, q = p.position, p.orientation
    return (t.x, t.y, t.z, q.x, q.y, q.z, q.w)


def pose_msg_matrix(p: Pose) -> np.ndarray:
    """geometry_msgs/Pose → 4×4 (as the receivers of the foot targets compute it)."""
    return pose7_to_matrix(_pose7(p))
