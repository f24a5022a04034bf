"""Measured CoM and ZMP for the observer (§4.1): from the IMU, the FSRs and the accelerometer.

Every estimate is a pure function of the measurement and the *planned* foot poses.

Conventions
    - Orientations: ``torso_orientation_world`` is the torso's rotation in the world, a 3×3
      matrix or a quaternion ``(x, y, z, w)`` (ROS order). The URDF's IMU frame
      (``ImuTorsoAccelerometer_frame``) is not rotated against ``torso``, so the IMU
      orientation *is* the torso orientation.
    - The accelerometer reports the **specific force** ``f = a − g_vec`` in the torso frame,
      i.e. ``+g`` on z when the robot stands still and upright (contract ``/imu``).
    - ZMP and CoP are returned as world ``(x, y)`` [m], shape (2,).
    - Bad measurements (non-finite values, too little load on the FSRs) return ``None``:
      the caller skips the observer update for that cycle (documented rejection).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from walk_control.core.kinematics import check_pose
from walk_control.core.lipm import zmp_from_com
from walk_control.core.params import (
    all_finite,
    config_path,
    from_mapping,
    load_section,
    require_nonnegative,
    require_positive,
)
from walk_control.core.rotations import quaternion_rotation, unit_quaternion

FEET_CHOICES: tuple[str, ...] = ("both", "left", "right")


@dataclass(frozen=True)
class SensorEstimateParams:
    """``config/kinematics.yaml`` section ``sensor_estimates``."""

    min_total_force: float = 5.0  # [N] below this summed FSR force the CoP is undefined
    gravity: float = 9.81  # [m/s²] magnitude of gravity (accelerometer ZMP)

    def __post_init__(self) -> None:
        require_nonnegative("sensor_estimates.min_total_force", self.min_total_force)
        require_positive("sensor_estimates.gravity", self.gravity)

    @classmethod
    def from_file(
        cls, path: str | Path | None = None, node: str = "sensor_estimates"
    ) -> SensorEstimateParams:
        path = config_path("kinematics.yaml") if path is None else Path(path)
        return from_mapping(cls, load_section(path, node), source=str(path), strict=False)


def orientation_matrix(orientation: np.ndarray) -> np.ndarray:
    """3×3 rotation from a 3×3 matrix or a unit quaternion ``(x, y, z, w)`` (normalised here)."""
    o = np.asarray(orientation, dtype=float)
    if o.shape == (3, 3):
        return o
    return np.array(quaternion_rotation(*unit_quaternion(o))).reshape(3, 3)


def _world_up_in_torso(orientation: np.ndarray) -> list[float] | None:
    """Last row of :func:`orientation_matrix` (the world's z axis in torso coordinates, what
    the IMU's gravity direction shows), ``None`` if the orientation is not finite."""
    o = np.asarray(orientation, dtype=float)
    if o.shape == (3, 3):
        return o[2].tolist() if np.isfinite(o).all() else None
    x, y, z, w = unit_quaternion(o)  # finite once its norm is
    return [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]


@functools.lru_cache(maxsize=1)
def _default_fsr_positions() -> np.ndarray:
    from walk_control.core.kinematics import NaoKinematics

    return NaoKinematics().fsr_positions_both()


def zmp_from_fsr(
    forces: np.ndarray,
    left_pose_world: np.ndarray,
    right_pose_world: np.ndarray,
    fsr_positions: np.ndarray | None = None,
    min_total_force: float = 5.0,
    feet: str = "both",
) -> np.ndarray | None:
    """CoP from the 8 FSRs, eq. 4.2: ``p = Σ f_i r_i / Σ f_i``, world ``(x, y)``.

    ``forces`` [N] in ``FSR_FRAMES`` order (left FL, FR, RL, RR, right FL, FR, RL, RR);
    negative readings count as 0. The sensor positions ``r_i`` are the URDF's, placed in the
    world through the *planned* sole poses (4×4), both feet in double support
    (``feet="both"``; ``"left"``/``"right"`` use one foot only). ``fsr_positions`` (8, 3) in
    the sole frames defaults to the URDF's (``NaoKinematics.fsr_positions_both``).
    Returns ``None`` if the summed force is below ``min_total_force`` (foot/feet unloaded:
    the CoP is undefined) or a value is not finite.
    """
    f = np.asarray(forces, dtype=float)
    if f.shape != (8,):
        raise ValueError(f"forces must have shape (8,), got {f.shape}")
    if feet not in FEET_CHOICES:
        raise ValueError(f"feet must be one of {FEET_CHOICES}, got {feet!r}")
    TL = check_pose("left_pose_world", left_pose_world)
    TR = check_pose("right_pose_world", right_pose_world)
    r = _default_fsr_positions() if fsr_positions is None else np.asarray(fsr_positions, float)
    if r.shape != (8, 3):
        raise ValueError(f"fsr_positions must have shape (8, 3), got {r.shape}")
    if not all_finite(f, TL, TR):
        return None
    w = [max(v, 0.0) for v in f.tolist()]
    if feet == "left":
        w[4:] = [0.0] * 4
    elif feet == "right":
        w[:4] = [0.0] * 4
    total = sum(w)
    if not (total >= min_total_force) or not (total > 0.0):
        return None
    # Σ f_i r_i^w with r_i^w = R r_i + t of its foot's planned pose (floats: 8 small sums
    # cost less than a dozen numpy calls on (4, 3) arrays)
    x = y = 0.0
    rows = r.tolist()
    for i, (T, sensors) in enumerate(((TL, rows[:4]), (TR, rows[4:]))):
        (a, b, c, tx), (d, e, g, ty) = T[:2].tolist()
        for j, (rx, ry, rz) in enumerate(sensors):
            fi = w[4 * i + j]
            x += fi * (a * rx + b * ry + c * rz + tx)
            y += fi * (d * rx + e * ry + g * rz + ty)
    return np.array([x / total, y / total])


def zmp_from_accelerometer(
    specific_force: np.ndarray,
    torso_orientation_world: np.ndarray,
    com_world: np.ndarray,
    com_height: float,
    gravity: float = 9.81,
) -> np.ndarray | None:
    """Fictitious ZMP from the accelerometer and the LIPM, eq. 2.1: ``p = c − (c_z/g) c̈``.

    ``c̈ = R f − g e_z``: the measured specific force ``f`` (torso frame, +g on z at rest) is
    rotated into the world by the measured orientation ``R`` so gravity lies on z, then
    gravity is removed; only its horizontal part enters. ``com_world``: the CoM from
    kinematics (eq. 4.1), only x, y used; ``com_height`` = ``c_z`` of the model. The result
    may leave the support polygon (fZMP, §4.1). ``None`` for non-finite input.
    """
    f = np.asarray(specific_force, dtype=float)
    c = np.asarray(com_world, dtype=float)
    if f.shape != (3,) or c.shape not in ((2,), (3,)):
        raise ValueError(
            f"specific_force (3,) and com_world (2,)/(3,) expected: {f.shape}, {c.shape}"
        )
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(c))):
        return None
    try:
        R = orientation_matrix(torso_orientation_world)
    except ValueError:
        return None
    if not np.all(np.isfinite(R)):
        return None
    acc = R @ f
    acc[2] -= gravity
    return zmp_from_com(c[:2], acc[:2], com_height, gravity)  # eq. 2.1


def tilt_rotation(predicted: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """Measured roll/pitch tilt relative to the kinematic prediction, as a world rotation ``W``.

    An IMU really measures only the direction of gravity in the torso frame, ``g = Rᵀ e_z``
    (its yaw drifts). ``W`` is the smallest rotation with ``W R_pred`` having the measured
    gravity direction: it takes ``v = R_pred g_meas`` to ``e_z``. Its axis is horizontal (pure
    roll/pitch) and any world-yaw error of the IMU leaves it unchanged. For
    ``measured = Rz(ψ) W0 R_pred`` with ``W0`` about a horizontal axis, ``W = W0`` exactly.
    """
    g = np.asarray(measured, dtype=float)[2, :].tolist()
    return np.array(_tilt_rows(np.asarray(predicted, dtype=float).tolist(), g))


def _mat_vec(A: list[list[float]], v: list[float]) -> list[float]:
    """``A v`` for 3×3 rows ``A`` (floats: cheaper than numpy at this size)."""
    return [r[0] * v[0] + r[1] * v[1] + r[2] * v[2] for r in A]


def _tilt_rows(predicted: list[list[float]], g: list[float]) -> list[list[float]]:
    """:func:`tilt_rotation` on rows: ``v = R_pred g`` normalised, then Rodrigues
    ``W = I + K + K² / (1 + c)`` with ``K = [v × e_z]×``, ``c = v_z``, written out."""
    vx, vy, vz = _mat_vec(predicted, g)
    n = math.sqrt(vx * vx + vy * vy + vz * vz)
    vx, vy, c = vx / n, vy / n, vz / n
    if 1.0 + c < 1e-12:  # upside down: half turn about the x axis
        return [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
    h = 1.0 / (1.0 + c)
    return [
        [1.0 - vx * vx * h, -vx * vy * h, -vx],
        [-vx * vy * h, 1.0 - vy * vy * h, -vy],
        [vx, vy, 1.0 - (vx * vx + vy * vy) * h],
    ]


def com_from_imu(
    com_in_sole: np.ndarray,
    sole_in_torso: np.ndarray,
    torso_orientation_world: np.ndarray,
    planned_stance_pose_world: np.ndarray,
    com_height: float,
) -> np.ndarray | None:
    """CoM from the IMU, Fig. 4.2: the kinematic CoM rotated about the stance sole's origin.

    ``com_in_sole`` / ``sole_in_torso`` come from the measured joint angles (stance side,
    ``KinematicState``). The kinematics predicts the torso orientation with the stance sole
    flat on its planned pose, ``R_pred = R_plan · R_sole_in_torsoᵀ``; the measured tilt
    ``R_tilt`` is the smallest rotation that gives ``R_pred`` the measured gravity direction
    (:func:`tilt_rotation`: roll and pitch only, blind to IMU yaw). Then (Fig. 4.2, right)

        c_smpl = o + R_tilt (c_kin − o),  then  c_smpl.z := o.z + c_z

    with ``o`` the planned stance-sole origin and ``c_kin`` the kinematic world CoM (eq. 4.1).
    A pure pitch ``θ`` moves a CoM at ``(x0, h)`` above the origin to
    ``x = x0 cos θ + h sin θ`` (the height then fixed at ``c_z``, the dashed line of Fig. 4.2).
    ``None`` for non-finite input.
    """
    c_s = np.asarray(com_in_sole, dtype=float)
    S = check_pose("sole_in_torso", sole_in_torso)
    P = check_pose("planned_stance_pose_world", planned_stance_pose_world)
    if c_s.shape != (3,):
        raise ValueError(f"com_in_sole must have shape (3,), got {c_s.shape}")
    try:
        g_meas = _world_up_in_torso(torso_orientation_world)  # all tilt_rotation needs
    except ValueError:
        return None
    if not all_finite(c_s, S, P):
        return None
    if g_meas is None:
        return None
    # on floats: a dozen 3×3 numpy calls cost more than the arithmetic
    R_plan, R_sole = P[:3, :3].tolist(), S[:3, :3].tolist()
    R_pred = [_mat_vec(R_sole, r) for r in R_plan]  # rows of R_plan R_soleᵀ
    W = _tilt_rows(R_pred, g_meas)
    ox, oy, oz = P[:3, 3].tolist()
    dx, dy, _ = _mat_vec(W, _mat_vec(R_plan, c_s.tolist()))  # R_tilt (c_kin − o)
    return np.array([ox + dx, oy + dy, oz + com_height])
