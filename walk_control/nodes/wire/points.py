"""``/walk/com``, ``/walk/zmp``, ``/walk/zmp_measured`` (``geometry_msgs/PointStamped``, frame
``odom``): the model CoM at c_z, the model ZMP and the measured ZMP for plots."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PointStamped
from std_msgs.msg import Header

from walk_control.nodes.wire.frames import ODOM_FRAME

__all__ = ["point_msg"]


def point_msg(stamp: Time, x: float, y: float, z: float, frame: str = ODOM_FRAME) -> PointStamped:
    ps = PointStamped(header=Header(stamp=stamp, frame_id=frame))
    ps.point = Point(x=float(x), y=float(y), z=float(z))
    return ps
