"""The hand-written CDR of the chain's messages is what rclpy would send.

Checked against ``rclpy.serialization``: our bytes deserialize to the message exactly (floats
bit for bit), and agree with rclpy's bytes everywhere except alignment padding (rmw_fastrtps
leaves padding and a few trailing bytes uninitialised; ours are zeros and end with the data).
"""

from __future__ import annotations

import random
import time

import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray, PoseStamped
from nav_msgs.msg import Path
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Header

from walk_control.nodes.wire.cdr import (
    JointStateWriter,
    clock_cdr,
    path_cdr,
    path_msg_cdr,
    pose_array_cdr,
    pose_array_msg_cdr,
)
from walk_control.nodes.wire.sensors import imu_cdr


def _stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _same_as_rclpy(ours: bytes, msg: object) -> None:
    ref = serialize_message(msg)
    assert len(ours) <= len(ref)
    diff = [i for i, (a, b) in enumerate(zip(ours, ref, strict=False)) if a != b]
    assert all(ours[i] == 0 for i in diff), (diff, ours.hex(), ref.hex())  # padding only
    assert deserialize_message(ours, type(msg)) == msg


def _pose(p: tuple[float, ...]) -> Pose:
    m = Pose()
    o, q = m.position, m.orientation
    o.x, o.y, o.z, q.x, q.y, q.z, q.w = p
    return m


@pytest.mark.parametrize("seed", range(4))
def test_joint_state(seed: int) -> None:
    rnd = random.Random(seed)
    for _ in range(100):
        names = ["j" * rnd.randint(0, 7) + str(i) for i in range(rnd.randint(0, 30))]
        frame = "f" * rnd.randint(0, 9)

        sizes = [rnd.choice([0, 3, len(names)]) for _ in range(3)]
        pos, vel, eff = ([rnd.uniform(-5, 5) for _ in range(k)] for k in sizes)
        ns = rnd.randint(0, 10**13)
        msg = JointState(
            header=Header(stamp=_stamp(ns), frame_id=frame),
            name=names,
            position=pos,
            velocity=vel,
            effort=eff,
        )
        _same_as_rclpy(JointStateWriter(frame, names)(ns, pos, vel, eff), msg)


def test_joint_state_special_floats_kept_bitwise() -> None:
    """NaN, inf, -0.0 and denormals pass unchanged (the receivers do the rejecting)."""
    vals = [float("nan"), float("inf"), -float("inf"), -0.0, 5e-324, 1.7976931348623157e308]
    ours = JointStateWriter("torso", [str(i) for i in range(6)])(7, vals)
    back = deserialize_message(ours, JointState)
    assert [v.hex() for v in back.position] == [v.hex() for v in vals]


@pytest.mark.parametrize("seed", range(3))
def test_pose_array_and_path(seed: int) -> None:
    rnd = random.Random(seed)
    for _ in range(100):
        frame = "o" * rnd.randint(0, 9)
        ns = rnd.randint(0, 10**13)
        poses = [tuple(rnd.uniform(-1, 1) for _ in range(7)) for _ in range(rnd.randint(0, 4))]
        pa = PoseArray(header=Header(stamp=_stamp(ns), frame_id=frame))
        pa.poses = [_pose(p) for p in poses]
        _same_as_rclpy(pose_array_cdr(ns, frame, poses), pa)
        _same_as_rclpy(pose_array_msg_cdr(pa), pa)
        items = [(rnd.randint(0, 10**11), "x" * rnd.randint(0, 6), p) for p in poses]
        path = Path(header=Header(stamp=_stamp(ns), frame_id=frame))
        path.poses = [
            PoseStamped(header=Header(stamp=_stamp(t), frame_id=f), pose=_pose(p))
            for t, f, p in items
        ]
        _same_as_rclpy(path_cdr(ns, frame, items), path)
        _same_as_rclpy(path_msg_cdr(path), path)


def test_imu_and_clock() -> None:
    rnd = random.Random(5)
    for _ in range(50):
        ns = rnd.randint(0, 10**13)
        frame = "i" * rnd.randint(0, 9)
        q, g, a = ([rnd.uniform(-9, 9) for _ in range(n)] for n in (4, 3, 3))
        imu = Imu(header=Header(stamp=_stamp(ns), frame_id=frame))
        o = imu.orientation
        o.x, o.y, o.z, o.w = q
        w, acc = imu.angular_velocity, imu.linear_acceleration
        w.x, w.y, w.z = g
        acc.x, acc.y, acc.z = a
        _same_as_rclpy(imu_cdr(ns, frame, q, g, a), imu)
        _same_as_rclpy(clock_cdr(ns), Clock(clock=_stamp(ns)))


def test_writer_is_cheaper_than_rclpy() -> None:
    """Printed, not asserted: the writer against rclpy's conversion + serialization."""
    names = [f"joint_{i}" for i in range(26)]
    w, v = JointStateWriter("torso", names), [0.1] * 26
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        w(123, v, v, v)
    t1 = time.perf_counter()
    for _ in range(n):
        serialize_message(JointState(name=names, position=v, velocity=v, effort=v))
    t2 = time.perf_counter()
    print(
        f"JointState 26x3: writer {(t1 - t0) / n * 1e6:.1f} us, rclpy {(t2 - t1) / n * 1e6:.1f} us"
    )
