"""``/odom`` (``nav_msgs/Odometry``): the eq. 5.1 torso pose in ``odom`` (child ``torso``), the
twist by finite differences of consecutive ticks (body frame)."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose
from nav_msgs.msg import Odometry
from std_msgs.msg import Header

from walk_control.core.rotations import log_so3, rotation_to_quaternion
from walk_control.nodes.wire.frames import ODOM_FRAME, TORSO_FRAME

__all__ = ["matrix_pose_msg", "odometry_msg"]


def matrix_pose_msg(T: np.ndarray) -> Pose:
    """4×4 → geometry_msgs/Pose (quaternion from the rotation, w ≥ 0)."""
    T = np.asarray(T, float)
    p = Pose()
    q, pos = p.orientation, p.position
    q.x, q.y, q.z, q.w = rotation_to_quaternion(T[:3, :3])
    pos.x, pos.y, pos.z = T[:3, 3].tolist()
    return p


def odometry_msg(
    stamp: Time, torso: np.ndarray, previous: np.ndarray | None, dt: float
) -> Odometry:
    """``/odom``: torso pose in ``odom``; twist (child frame ``torso``) by finite differences."""
    odom = Odometry(header=Header(stamp=stamp, frame_id=ODOM_FRAME), child_frame_id=TORSO_FRAME)
    odom.pose.pose = matrix_pose_msg(torso)
    if previous is not None and dt > 0:
        R = torso[:3, :3]
        v_world = (torso[:3, 3] - previous[:3, 3]) / dt
        dR = previous[:3, :3].T @ R  # rotation from the previous to this pose, in the body
        w_body = log_so3(dR) / dt
        v_body = R.T @ v_world
        tw = odom.twist.twist
        tw.linear.x, tw.linear.y, tw.linear.z = (float(v) for v in v_body)
        tw.angular.x, tw.angular.y, tw.angular.z = (float(v) for v in w_body)
    return odom
