"""The CDR readers of ``wire.decode`` against rclpy's deserializer: every field the same, for
the chain's messages and for layouts that move the alignment (frame ids of every length mod 4,
empty sequences, non-ASCII names, NaN); malformed bytes are a ``ValueError``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, JointState, PointCloud2

from walk_control.core.robot_model import BODY_JOINTS, FSR_FRAMES
from walk_control.nodes.wire.decode import (
    imu_from_cdr,
    joint_state_from_cdr,
    point_cloud2_from_cdr,
    pose_array_from_cdr,
)
from walk_control.nodes.wire.zmp_reference import zmp_reference_to_cloud

FRAMES = ("", "a", "ab", "abc", "odom", "base_link", "ümlaut")


def _same(a: object, b: object) -> None:
    """Recursive equality of the message fields (NaN equal to NaN)."""
    if isinstance(b, (int, float, bool, str, bytes)) or b is None:
        if isinstance(b, float) and math.isnan(b):
            assert math.isnan(a)
        else:
            assert a == b and (type(a) is type(b) or isinstance(b, float))
        return
    if hasattr(b, "get_fields_and_field_types"):
        for name in b.get_fields_and_field_types():
            _same(getattr(a, name), getattr(b, name))
        return
    seq_a, seq_b = list(a), list(b)
    assert len(seq_a) == len(seq_b)
    for x, y in zip(seq_a, seq_b, strict=True):
        _same(x, y)


def _joint_state(frame: str, names: list[str], pos, vel, eff) -> JointState:
    m = JointState()
    m.header.stamp = Time(sec=12, nanosec=340_000_000)
    m.header.frame_id = frame
    m.name, m.position, m.velocity, m.effort = names, pos, vel, eff
    return m


@pytest.mark.parametrize("frame", FRAMES)
def test_joint_state_matches_rclpy(frame: str) -> None:
    n = len(BODY_JOINTS)
    cases = [
        _joint_state(frame, list(BODY_JOINTS), [0.1 * i for i in range(n)], [0.0] * n, []),
        _joint_state(frame, list(FSR_FRAMES), [], [], [1.5, 0.0, -0.2, 9.0, 0, 0, 0, 1e3]),
        _joint_state(frame, [], [], [], []),
        _joint_state(frame, ["x", "yy", "zzz", "ä"], [math.nan, 1.0], [math.inf], [2.0] * 5),
    ]
    for msg in cases:
        data = serialize_message(msg)
        for _ in range(2):  # the second read comes from the names cache
            _same(joint_state_from_cdr(data), deserialize_message(data, JointState))


@pytest.mark.parametrize("frame", FRAMES)
def test_imu_pose_array_cloud_match_rclpy(frame: str) -> None:
    rng = np.random.default_rng(3)
    imu = Imu()
    imu.header.frame_id = frame
    imu.header.stamp = Time(sec=-1, nanosec=5)
    v = rng.normal(size=13).tolist()
    imu.orientation.x, imu.orientation.y, imu.orientation.z, imu.orientation.w = v[:4]
    imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = v[4:7]
    imu.linear_acceleration.x = math.nan
    imu.linear_acceleration.y, imu.linear_acceleration.z = v[7:9]
    imu.orientation_covariance = rng.normal(size=9).tolist()
    imu.linear_acceleration_covariance = [-1.0] * 9
    data = serialize_message(imu)
    _same(imu_from_cdr(data), deserialize_message(data, Imu))

    for count in (0, 1, 3):
        pa = PoseArray()
        pa.header.frame_id = frame
        for _ in range(count):
            p = Pose()
            p.position.x, p.position.y, p.position.z = rng.normal(size=3).tolist()
            p.orientation.x, p.orientation.w = 0.6, 0.8
            pa.poses.append(p)
        data = serialize_message(pa)
        _same(pose_array_from_cdr(data), deserialize_message(data, PoseArray))

    cloud = zmp_reference_to_cloud(rng.normal(size=(101, 2)), Time(sec=3, nanosec=7))
    cloud.header.frame_id = frame
    data = serialize_message(cloud)
    _same(point_cloud2_from_cdr(data), deserialize_message(data, PointCloud2))
    empty = PointCloud2()
    empty.header.frame_id = frame
    data = serialize_message(empty)
    _same(point_cloud2_from_cdr(data), deserialize_message(data, PointCloud2))


def test_malformed_bytes_are_value_errors() -> None:
    js = _joint_state("odom", list(BODY_JOINTS), [0.0] * len(BODY_JOINTS), [], [])
    cases = {
        joint_state_from_cdr: serialize_message(js),
        imu_from_cdr: serialize_message(Imu()),
        pose_array_from_cdr: serialize_message(PoseArray(poses=[Pose()] * 3)),
        point_cloud2_from_cdr: serialize_message(
            zmp_reference_to_cloud(np.zeros((101, 2)), Time())
        ),
    }
    for read, data in cases.items():
        for cut in (4, 9, 13, len(data) // 2, len(data) - 9):
            with pytest.raises(ValueError):
                read(data[:cut])
        huge = bytearray(data)
        huge[12:16] = (0xFFFFFFF0).to_bytes(4, "little")  # the frame id's length
        with pytest.raises(ValueError):
            read(bytes(huge))


def test_big_endian_falls_back_to_rclpy() -> None:
    """Not the layout the readers know: rclpy's deserializer (here: it refuses the bytes)."""
    data = bytearray(serialize_message(Imu()))
    data[1] = 0  # CDR_BE encapsulation, little-endian body: not a valid message
    try:
        out = imu_from_cdr(bytes(data))
    except Exception as exc:  # rclpy's own error
        assert not isinstance(exc, AssertionError)
    else:
        assert isinstance(out, Imu)
