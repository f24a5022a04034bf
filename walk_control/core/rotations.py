"""Rotations of the walk stack: the one home of every rotation formula (tested against scipy).

Conventions, used everywhere in the stack:

- quaternions are ``(x, y, z, w)`` (ROS and PyBullet order; scipy's ``as_quat`` order too),
- 6-D poses are ``(x, y, z, roll, pitch, yaw)`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (ZYX
  Euler angles, scipy's ``Rotation.from_euler("ZYX", [yaw, pitch, roll])``),
- the torso tilt of §5.5 is ``R_φ = Ry(φ_y) Rx(φ_x)`` (roll and pitch, no yaw).

The closed forms below are written on Python floats because they run on the 100 Hz hot path
(several per tick and node), where one scipy ``Rotation`` costs ~20 µs and a 3×3 numpy product
~1 µs against ~0.3 µs for the arithmetic (measured in ``test/test_hot_path_equivalence.py`` and
``nao-walk bench``); ``test/test_rotations.py`` checks each against
``scipy.spatial.transform.Rotation``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = [
    "cross3",
    "euler_to_rotation",
    "log_so3",
    "matrix_to_pose",
    "mean_yaw",
    "pose_to_matrix",
    "quaternion_matrix",
    "quaternion_roll_pitch",
    "quaternion_rotation",
    "quaternion_yaw",
    "roll_pitch",
    "rot_x",
    "rot_y",
    "rot_z",
    "rotation_to_euler",
    "rotation_to_quaternion",
    "tilt_angle",
    "tilt_matrix",
    "unit_quaternion",
    "yaw_of",
    "yaw_quaternion",
]


# -- elementary rotations ---------------------------------------------------------------------


def rot_x(a: float) -> np.ndarray:
    """Rotation about x by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Rotation about y by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation about z by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# -- Euler angles (ZYX) and 6-D poses ----------------------------------------------------------


def euler_to_rotation(roll: float, pitch: float, yaw: float) -> list[list[float]]:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` written out (rows as lists of floats): the product
    of :func:`rot_z`, :func:`rot_y`, :func:`rot_x` without building and multiplying three
    3×3 arrays."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    cysp, sysp = cy * sp, sy * sp
    return [
        [cy * cp, cysp * sr - sy * cr, cysp * cr + sy * sr],
        [sy * cp, sysp * sr + cy * cr, sysp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


def rotation_to_euler(r00: float, r10: float, r20: float, r21: float, r22: float) -> list[float]:
    """``(roll, pitch, yaw)`` (ZYX) from the entries of ``R`` that determine them."""
    return [math.atan2(r21, r22), math.asin(max(-1.0, min(1.0, -r20))), math.atan2(r10, r00)]


def floats6(pose: np.ndarray | Sequence[float]) -> list[float]:
    """A 6-D pose as Python floats (scalar math on floats is ~10x cheaper than on numpy)."""
    values = np.asarray(pose, dtype=float).tolist()
    if len(values) != 6:
        raise ValueError(f"pose must be 6-D (x, y, z, roll, pitch, yaw), got {values}")
    return values


def pose_to_matrix(pose: np.ndarray | Sequence[float]) -> np.ndarray:
    """6-D pose ``(x, y, z, roll, pitch, yaw)`` → 4×4 homogeneous transform."""
    x, y, z, roll, pitch, yaw = floats6(pose)
    r0, r1, r2 = euler_to_rotation(roll, pitch, yaw)
    return np.array([*r0, x, *r1, y, *r2, z, 0.0, 0.0, 0.0, 1.0]).reshape(4, 4)


def matrix_to_pose(T: np.ndarray) -> np.ndarray:
    """4×4 → ``(x, y, z, roll, pitch, yaw)`` (ZYX Euler angles)."""
    (r00, _, _, x), (r10, _, _, y), (r20, r21, r22, z) = np.asarray(T, dtype=float)[:3].tolist()
    return np.array([x, y, z, *rotation_to_euler(r00, r10, r20, r21, r22)])


def tilt_matrix(roll: float, pitch: float) -> np.ndarray:
    """``R_φ = Ry(φ_y) Rx(φ_x)``: the torso tilt (no yaw)."""
    return np.array(euler_to_rotation(roll, pitch, 0.0))


def roll_pitch(R: np.ndarray) -> tuple[float, float]:
    """Roll and pitch (ZYX Euler) of rotation ``R`` [rad]."""
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(R[2, 1], R[2, 2]))
    return roll, pitch


def tilt_angle(R: np.ndarray) -> float:
    """Angle between the frame's z axis and the world's z axis [rad]."""
    return float(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))


def yaw_of(T: np.ndarray) -> float:
    """Yaw (rotation about world z) of a rotation's or pose's x-axis."""
    return math.atan2(float(T[1, 0]), float(T[0, 0]))


def mean_yaw(a: float, b: float) -> float:
    """Circular mean of two angles (robust across ±π)."""
    return math.atan2(math.sin(a) + math.sin(b), math.cos(a) + math.cos(b))


# -- quaternions (x, y, z, w) --------------------------------------------------------------------


def quaternion_rotation(x: float, y: float, z: float, w: float) -> tuple[float, ...]:
    """The 9 entries (row-major) of the rotation of the unit quaternion ``(x, y, z, w)``.

    The one formula behind every quaternion → matrix conversion of the stack (messages, the
    IMU's orientation, the simulator's ground truth); callers normalise first if needed."""
    return (
        1 - 2 * (y * y + z * z),
        2 * (x * y - z * w),
        2 * (x * z + y * w),
        2 * (x * y + z * w),
        1 - 2 * (x * x + z * z),
        2 * (y * z - x * w),
        2 * (x * z - y * w),
        2 * (y * z + x * w),
        1 - 2 * (x * x + y * y),
    )


def quaternion_matrix(q: np.ndarray | Sequence[float]) -> np.ndarray:
    """3×3 rotation of the unit quaternion ``q = (x, y, z, w)``."""
    x, y, z, w = q
    return np.array(quaternion_rotation(x, y, z, w)).reshape(3, 3)


def unit_quaternion(o: np.ndarray) -> list[float]:
    """``(x, y, z, w)`` normalised; ``ValueError`` for another shape or no valid norm."""
    if o.shape != (4,):
        raise ValueError(f"orientation must be 3x3 or a quaternion (x, y, z, w), got {o.shape}")
    n = math.sqrt(float(o.dot(o)))  # = np.linalg.norm(o), without its dispatch
    if not (n > 1e-9) or not math.isfinite(n):
        raise ValueError(f"quaternion {o} has no valid norm")
    return (o / n).tolist()


def rotation_to_quaternion(
    R: np.ndarray | Sequence[Sequence[float]],
) -> tuple[float, float, float, float]:
    """3×3 rotation → ``(x, y, z, w)``, Shepperd's method (w ≥ 0; unit up to rounding)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = (
        R.tolist() if isinstance(R, np.ndarray) else R
    )
    tr = m00 + m11 + m22
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x = 0.25 * s, (m21 - m12) / s
        y, z = (m02 - m20) / s, (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        w, x = (m21 - m12) / s, 0.25 * s
        y, z = (m01 + m10) / s, (m02 + m20) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        w, x = (m02 - m20) / s, (m01 + m10) / s
        y, z = 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        w, x = (m10 - m01) / s, (m02 + m20) / s
        y, z = (m12 + m21) / s, 0.25 * s
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    return float(x), float(y), float(z), float(w)


def quaternion_roll_pitch(x: float, y: float, z: float, w: float) -> tuple[float, float] | None:
    """Roll and pitch (ZYX Euler) of a world orientation quaternion, the tilt of §5.5.

    ``None`` if the quaternion is not finite or not a unit quaternion (within 1 %).
    """
    vals = (x, y, z, w)
    n = math.sqrt(sum(v * v for v in vals))
    if not all(math.isfinite(v) for v in vals) or not (abs(n - 1.0) < 1e-2):
        return None
    x, y, z, w = (v / n for v in vals)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    return roll, pitch


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of the rotation about z by ``yaw``."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw (ZYX Euler) of the quaternion ``(x, y, z, w)``."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


# -- small helpers -------------------------------------------------------------------------------


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector of ``R`` (axis × angle), for small per-tick rotations."""
    c = max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))
    theta = math.acos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if theta < 1e-9:
        return 0.5 * v
    return theta / (2.0 * math.sin(theta)) * v


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (``np.cross`` is ~20x slower for one pair)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )
