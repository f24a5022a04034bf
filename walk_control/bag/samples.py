"""Sample messages of every type the walk graph uses, and a synthetic walk-like bag.

For the bag tests (round trips of each type, including the empty-array cases that trip
rosbags on rclpy's serialization) and for ``nao-walk bench bag``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from walk_control.bag.writer import BagWriter

__all__ = ["LEG_JOINTS", "sample_messages", "write_synthetic_walk"]

LEG_JOINTS = [
    f"{side}{joint}"
    for side in "LR"
    for joint in ("HipYawPitch", "HipRoll", "HipPitch", "KneePitch", "AnklePitch", "AnkleRoll")
]
ALL_JOINTS = [*LEG_JOINTS, "HeadYaw", "HeadPitch"] + [
    f"{side}{j}"
    for side in "LR"
    for j in ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll", "WristYaw", "Hand")
]


def _stamp(msg: Any, t: float, frame: str = "") -> Any:
    sec = math.floor(t)
    msg.header.stamp.sec = int(sec)
    msg.header.stamp.nanosec = round((t - sec) * 1e9)
    msg.header.frame_id = frame
    return msg


def sample_messages() -> list[tuple[str, str, Any]]:
    """(topic, type, rclpy message) covering every type of the graph, with edge cases."""
    from builtin_interfaces.msg import Duration, Time
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import (
        Point,
        PointStamped,
        Pose,
        PoseArray,
        PoseStamped,
        Twist,
        TwistStamped,
        WrenchStamped,
    )
    from nav_msgs.msg import Odometry, Path
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import (
        Bool,
        ColorRGBA,
        Float64,
        Float64MultiArray,
        Header,
        Int32,
        MultiArrayDimension,
        String,
        UInt8MultiArray,
    )
    from visualization_msgs.msg import Marker, MarkerArray

    out: list[tuple[str, str, Any]] = []

    def add(topic: str, msg: Any) -> None:
        module = type(msg).__module__.split(".")
        out.append((topic, f"{module[0]}/{module[1]}/{type(msg).__name__}", msg))

    add("/clock", Clock(clock=Time(sec=12, nanosec=340_000_000)))
    add("/clock", Clock(clock=Time(sec=0, nanosec=0)))
    js = _stamp(JointState(), 12.34, "")
    js.name = list(ALL_JOINTS)
    js.position = [0.01 * i - 0.1 for i in range(len(ALL_JOINTS))]
    js.velocity = [0.5 - 0.02 * i for i in range(len(ALL_JOINTS))]
    js.effort = [1e-3 * i for i in range(len(ALL_JOINTS))]
    add("/joint_states", js)
    cmd = _stamp(JointState(), 12.34)
    cmd.name = list(LEG_JOINTS)
    cmd.position = [math.sin(i) for i in range(len(LEG_JOINTS))]  # velocity, effort empty
    add("/joint_commands", cmd)
    add("/joint_commands", _stamp(JointState(), 12.35))  # everything empty
    fsr = _stamp(JointState(), 12.34)
    fsr.name = ["LFsrFL_frame", "LFsrFR_frame"]
    fsr.effort = [3.5, 0.0]  # position, velocity empty, effort not
    add("/fsr/raw", fsr)
    imu = _stamp(Imu(), 12.34, "torso")
    imu.orientation.w = math.cos(0.05)
    imu.orientation.x = math.sin(0.05)
    imu.angular_velocity.y = -0.25
    imu.linear_acceleration.z = 9.81
    imu.orientation_covariance = [float(i) for i in range(9)]
    imu.angular_velocity_covariance[0] = -1.0
    add("/imu", imu)
    for side, fz in (("left", 12.5), ("right", 0.0)):
        w = _stamp(WrenchStamped(), 12.34, f"{side[0]}_sole")
        w.wrench.force.z = fz
        w.wrench.torque.x = 0.1 * fz
        w.wrench.torque.y = -0.05 * fz
        add(f"/fsr/{side}", w)
    tw = Twist()
    tw.linear.x = 0.1
    tw.angular.z = -0.2
    add("/cmd_vel", tw)
    add("/cmd_vel", Twist())
    ts = _stamp(TwistStamped(), 1.5, "base_link")
    ts.twist.linear.y = 0.05
    add("/cmd_vel_stamped", ts)
    ps = _stamp(PointStamped(), 12.34, "world")
    ps.point = Point(x=0.01, y=-0.02, z=0.0)
    add("/walk/zmp", ps)
    pose = _stamp(PoseStamped(), 12.34, "world")
    pose.pose.position.z = 0.26
    pose.pose.orientation.w = 1.0
    add("/walk/com", pose)
    pa = _stamp(PoseArray(), 12.34, "world")
    pa.poses = [Pose(), Pose()]
    pa.poses[1].position.x = 0.05
    add("/walk/footsteps", pa)
    add("/walk/footsteps", _stamp(PoseArray(), 12.4, "world"))  # empty poses
    odom = _stamp(Odometry(), 12.34, "world")
    odom.child_frame_id = "base_link"
    odom.pose.pose.position.x = 0.3
    odom.pose.covariance = [0.001 * i for i in range(36)]
    odom.twist.twist.linear.x = 0.1
    add("/sim/odom", odom)
    path = _stamp(Path(), 12.34, "world")
    path.poses = [_stamp(PoseStamped(), 12.0 + 0.1 * i, "world") for i in range(3)]
    add("/walk/com_path", path)
    add("/walk/com_path", _stamp(Path(), 12.5, "world"))  # empty
    marker = Marker()
    _stamp(marker, 12.34, "world")
    marker.ns = "steps"
    marker.id = 3
    marker.type = Marker.LINE_STRIP
    marker.scale.x = 0.01
    marker.color = ColorRGBA(r=1.0, g=0.5, b=0.0, a=1.0)
    marker.points = [Point(x=0.1 * i) for i in range(4)]
    marker.lifetime = Duration(sec=1, nanosec=5)
    empty_marker = Marker()
    empty_marker.ns = "empty"
    empty_marker.text = "no points"
    add("/walk/markers", MarkerArray(markers=[marker, empty_marker]))
    add("/walk/markers", MarkerArray())
    add("/walk/phase", Float64(data=0.625))
    add("/walk/phase", Float64(data=float("inf")))
    arr = Float64MultiArray()
    arr.layout.dim = [MultiArrayDimension(label="rows", size=2, stride=4)]
    arr.data = [1.0, -2.0, 3.5, 1e-300]
    add("/walk/debug", arr)
    add("/walk/debug", Float64MultiArray())
    add("/walk/bytes", UInt8MultiArray(data=bytes([0, 1, 255])))
    add("/walk/state", String(data="single support (left) ü"))
    add("/walk/state", String(data=""))
    add("/walk/active", Bool(data=True))
    add("/walk/step_count", Int32(data=-7))
    add("/walk/header", Header(stamp=Time(sec=3, nanosec=1), frame_id="odd frame"))
    diag = DiagnosticArray()
    _stamp(diag, 12.34)
    diag.status = [
        DiagnosticStatus(
            level=DiagnosticStatus.WARN,
            name="zmp_controller",
            message="cycle overrun",
            hardware_id="",
            values=[KeyValue(key="dt_ms", value="10.4"), KeyValue(key="empty", value="")],
        ),
        DiagnosticStatus(name="ik", values=[]),
    ]
    add("/diagnostics", diag)
    add("/diagnostics", DiagnosticArray())
    return out


def write_synthetic_walk(
    path: str | Path, duration: float = 60.0, storage: str = "mcap", rate_hz: float = 100.0
) -> dict[str, int]:
    """A walk-like bag: /clock, /joint_states, /imu, /fsr/left, /fsr/right at ``rate_hz``,
    /cmd_vel at 10 Hz, bag time = sim time from 0. Returns message counts per topic."""
    from geometry_msgs.msg import Twist, WrenchStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState

    n = round(duration * rate_hz)
    with BagWriter(path, storage, normalize="canonical") as writer:
        js = JointState(name=list(ALL_JOINTS))
        imu = Imu()
        imu.header.frame_id = "torso"
        left, right = WrenchStamped(), WrenchStamped()
        left.header.frame_id, right.header.frame_id = "l_sole", "r_sole"
        clock = Clock()
        for k in range(n):
            t_ns = round(k * 1e9 / rate_hz)
            sec, nsec = divmod(t_ns, 1_000_000_000)
            phase = 2.0 * math.pi * 2.0 * k / rate_hz  # a 2 Hz gait
            clock.clock.sec, clock.clock.nanosec = sec, nsec
            writer.write_message("/clock", t_ns, clock)
            for msg in (js, imu, left, right):
                msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            js.position = [0.3 * math.sin(phase + i) for i in range(len(ALL_JOINTS))]
            js.velocity = [0.6 * math.cos(phase + i) for i in range(len(ALL_JOINTS))]
            js.effort = [0.1 * i for i in range(len(ALL_JOINTS))]
            imu.angular_velocity.x = 0.1 * math.sin(phase)
            imu.linear_acceleration.z = 9.81 + 0.2 * math.cos(phase)
            imu.orientation.w = 1.0
            left.wrench.force.z = 27.0 * max(0.0, math.sin(phase))
            right.wrench.force.z = 27.0 * max(0.0, -math.sin(phase))
            writer.write_message("/joint_states", t_ns, js)
            writer.write_message("/imu", t_ns, imu)
            writer.write_message("/fsr/left", t_ns, left)
            writer.write_message("/fsr/right", t_ns, right)
            if k % round(rate_hz / 10.0) == 0:
                writer.write_message("/cmd_vel", t_ns, Twist())
        return dict(writer.counts)
