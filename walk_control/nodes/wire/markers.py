"""``/walk/markers`` (``visualization_msgs/MarkerArray``): footsteps and the reference ZMP
window for RViz-like viewers."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Quaternion
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from walk_control.core.foot_timeline import FootTimeline
from walk_control.core.gait import Side
from walk_control.nodes.wire.footsteps import yaw_quaternion_msg
from walk_control.nodes.wire.frames import ODOM_FRAME

__all__ = ["markers_msg"]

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
