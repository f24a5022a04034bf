"""The rotations module against scipy's ``Rotation`` on seeded random rotations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from walk_control.core import rotations as rt

RNG = np.random.default_rng(7)
QUATS = Rotation.random(200, random_state=11)
TOL = 1e-12


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_elementary_rotations(axis: str) -> None:
    """rot_x / rot_y / rot_z equal scipy's single-axis rotations."""
    fn = {"x": rt.rot_x, "y": rt.rot_y, "z": rt.rot_z}[axis]
    for a in RNG.uniform(-math.pi, math.pi, 50):
        np.testing.assert_allclose(fn(a), Rotation.from_euler(axis, a).as_matrix(), atol=TOL)


def test_euler_zyx_both_ways() -> None:
    """euler_to_rotation is Rz Ry Rx (scipy 'ZYX'); rotation_to_euler and matrix_to_pose
    invert it inside the principal range."""
    for _ in range(200):
        roll, yaw = RNG.uniform(-math.pi, math.pi, 2)
        pitch = RNG.uniform(-1.5, 1.5)
        R = np.array(rt.euler_to_rotation(roll, pitch, yaw))
        ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
        np.testing.assert_allclose(R, ref, atol=TOL)
        np.testing.assert_allclose(rt.rot_z(yaw) @ rt.rot_y(pitch) @ rt.rot_x(roll), ref, atol=TOL)
        back = rt.rotation_to_euler(R[0, 0], R[1, 0], R[2, 0], R[2, 1], R[2, 2])
        np.testing.assert_allclose(back, [roll, pitch, yaw], atol=1e-9)
        pose = np.array([0.1, -0.2, 0.3, roll, pitch, yaw])
        T = rt.pose_to_matrix(pose)
        np.testing.assert_allclose(T[:3, :3], ref, atol=TOL)
        np.testing.assert_allclose(rt.matrix_to_pose(T), pose, atol=1e-9)
        assert rt.roll_pitch(R) == pytest.approx((roll, pitch), abs=1e-9)
        assert rt.yaw_of(R) == pytest.approx(yaw, abs=1e-9)


def test_tilt_matrix_and_angle() -> None:
    """tilt_matrix = Ry(pitch) Rx(roll); tilt_angle = angle of the z axis from vertical."""
    for roll, pitch in RNG.uniform(-0.8, 0.8, (50, 2)):
        R = rt.tilt_matrix(roll, pitch)
        np.testing.assert_allclose(
            R, Rotation.from_euler("YX", [pitch, roll]).as_matrix(), atol=TOL
        )
        z = R[:, 2]
        assert rt.tilt_angle(R) == pytest.approx(math.acos(z[2]), abs=1e-12)


def test_quaternions_both_ways() -> None:
    """quaternion_matrix / quaternion_rotation, rotation_to_quaternion (w >= 0) and
    quaternion_roll_pitch / quaternion_yaw agree with scipy (scalar-last order)."""
    for q, R in zip(QUATS.as_quat(), QUATS.as_matrix(), strict=True):
        np.testing.assert_allclose(rt.quaternion_matrix(q), R, atol=TOL)
        np.testing.assert_allclose(np.reshape(rt.quaternion_rotation(*q), (3, 3)), R, atol=TOL)
        back = np.array(rt.rotation_to_quaternion(R))
        assert back[3] >= 0.0
        np.testing.assert_allclose(back, q if q[3] >= 0 else -q, atol=1e-9)
        yaw, pitch, roll = Rotation.from_quat(q).as_euler("ZYX")
        assert rt.quaternion_yaw(*q) == pytest.approx(yaw, abs=1e-9)
        if abs(pitch) < 1.5:
            assert rt.quaternion_roll_pitch(*q) == pytest.approx((roll, pitch), abs=1e-9)
        np.testing.assert_allclose(rt.unit_quaternion(3.0 * q), q, atol=TOL)


def test_yaw_quaternion_and_mean_yaw() -> None:
    """yaw_quaternion is scipy's z rotation; mean_yaw is the circular mean (across ±π)."""
    for yaw in RNG.uniform(-math.pi, math.pi, 50):
        np.testing.assert_allclose(
            rt.yaw_quaternion(yaw), Rotation.from_euler("z", yaw).as_quat(), atol=TOL
        )
    assert rt.mean_yaw(math.pi - 0.1, -math.pi + 0.1) == pytest.approx(math.pi, abs=1e-12)
    assert rt.mean_yaw(0.2, 0.4) == pytest.approx(0.3, abs=1e-12)


def test_bad_quaternions_are_refused() -> None:
    """Non-unit or non-finite quaternions: no tilt (None) / ValueError, never NaN."""
    assert rt.quaternion_roll_pitch(0.0, 0.0, 0.0, 0.5) is None
    assert rt.quaternion_roll_pitch(math.nan, 0.0, 0.0, 1.0) is None
    with pytest.raises(ValueError):
        rt.unit_quaternion(np.zeros(4))
    with pytest.raises(ValueError):
        rt.unit_quaternion(np.ones(3))


def test_log_so3_and_cross3() -> None:
    """log_so3 is scipy's rotation vector; cross3 is np.cross."""
    for rotvec in RNG.normal(0.0, 0.5, (50, 3)):
        R = Rotation.from_rotvec(rotvec).as_matrix()
        np.testing.assert_allclose(rt.log_so3(R), rotvec, atol=1e-9)
    for a, b in RNG.normal(size=(20, 2, 3)):
        np.testing.assert_allclose(rt.cross3(a, b), np.cross(a, b), atol=TOL)
