"""World targets → robot coordinates (eq. 5.1) and arm swing (§5.6).

Eq. 5.1, ``RF = c_b − c + WF``: the torso is placed so that the CoM measured in robot
coordinates ``c_b`` (FK of the *previous cycle's measured* joint angles, which avoids
iterating IK and FK) sits on the world CoM target ``c``. With the torso rotation ``R_t``
(upright, yaw = circular mean of the feet's yaws unless given) the torso pose in the world
is ``(R_t, c − R_t c_b)`` and each foot in robot coordinates is ``T_torso⁻¹ · WF``; for
``R_t = I`` this is exactly ``c_b − c + WF``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from walk_control.core.kinematics import check_pose, pose_inverse
from walk_control.core.params import (
    ParameterError,
    all_finite,
    config_path,
    from_mapping,
    load_section,
    require_nonnegative,
)
from walk_control.core.robot_model import BODY_JOINTS
from walk_control.core.rotations import mean_yaw, rot_z, yaw_of


def feet_in_robot_frame(
    com_target_world: np.ndarray,
    left_world: np.ndarray,
    right_world: np.ndarray,
    com_in_robot_measured: np.ndarray,
    torso_yaw: float | None = None,
    torso_rotation_world: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Foot poses in robot coordinates, eq. 5.1 (see :func:`robot_frame`)."""
    _, left, right = robot_frame(
        com_target_world,
        left_world,
        right_world,
        com_in_robot_measured,
        torso_yaw=torso_yaw,
        torso_rotation_world=torso_rotation_world,
    )
    return left, right


def robot_frame(
    com_target_world: np.ndarray,
    left_world: np.ndarray,
    right_world: np.ndarray,
    com_in_robot_measured: np.ndarray,
    torso_yaw: float | None = None,
    torso_rotation_world: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Torso pose in the world and foot poses in robot coordinates, eq. 5.1:
    ``RF = c_b − c + WF`` (4×4 each): ``(torso, left, right)``.

    ``com_target_world`` (3,): the controller's CoM (x, y and height above the world
    origin's ground); ``left_world`` / ``right_world``: planned sole poses (4×4);
    ``com_in_robot_measured`` (3,): ``c_b`` from the previous cycle's measured joints. The
    torso is upright with yaw = mean of the feet's yaws, or ``torso_yaw``, or the full
    ``torso_rotation_world`` (e.g. from the orientation controller, §5.5) if given.
    Raises ``ValueError`` for non-finite input (never hands NaN on to the IK).
    """
    c = np.asarray(com_target_world, dtype=float)
    c_b = np.asarray(com_in_robot_measured, dtype=float)
    TL = check_pose("left_world", left_world)
    TR = check_pose("right_world", right_world)
    if c.shape != (3,) or c_b.shape != (3,):
        raise ValueError(f"CoM vectors must have shape (3,), got {c.shape} and {c_b.shape}")
    if torso_rotation_world is not None:
        R_t = np.asarray(torso_rotation_world, dtype=float)
        if R_t.shape != (3, 3):
            raise ValueError(f"torso_rotation_world must be 3x3, got {R_t.shape}")
    else:
        yaw = mean_yaw(yaw_of(TL), yaw_of(TR)) if torso_yaw is None else float(torso_yaw)
        R_t = rot_z(yaw)
    if not all_finite(c, c_b, TL, TR, R_t):
        for name, v in (("com_target_world", c), ("com_in_robot_measured", c_b), ("left", TL)):
            if not np.isfinite(v).all():
                raise ValueError(f"{name} is not finite: {v}")
        if not (np.isfinite(TR).all() and np.isfinite(R_t).all()):
            raise ValueError("right_world / torso rotation not finite")
    torso = np.eye(4)
    torso[:3, :3] = R_t
    torso[:3, 3] = c - R_t @ c_b
    inv = pose_inverse(torso)
    return torso, inv @ TL, inv @ TR


@dataclass(frozen=True)
class ArmSwingParams:
    """Arms (§5.6): a base pose plus a ShoulderPitch swing opposite to the feet.

    Section ``arm_swing`` of ``config/kinematics.yaml``. Angles are the left arm's; the right
    arm mirrors them (roll and yaw signs flipped).
    """

    # ranges: the Nao H25's left-arm joint limits (Aldebaran's joint table, as in the URDF);
    # the ik node also clips every command to the URDF limits
    gain: float = field(
        default=2.0, metadata={"doc": "[rad/m] ShoulderPitch per m of foot x", "range": (0, 10)}
    )
    max_swing: float = field(
        default=0.35, metadata={"doc": "[rad] bound of the ShoulderPitch offset", "range": (0, 1)}
    )
    shoulder_pitch: float = field(
        default=1.5, metadata={"doc": "[rad] base pose (π/2: down)", "range": (-2.0857, 2.0857)}
    )
    shoulder_roll: float = field(
        default=0.15, metadata={"doc": "[rad] left arm outwards", "range": (-0.3142, 1.3265)}
    )
    elbow_yaw: float = field(
        default=-1.2, metadata={"doc": "[rad] left", "range": (-2.0857, 2.0857)}
    )
    elbow_roll: float = field(
        default=-0.4, metadata={"doc": "[rad] left", "range": (-1.5446, -0.0349)}
    )
    wrist_yaw: float = field(
        default=0.0, metadata={"doc": "[rad] left", "range": (-1.8238, 1.8238)}
    )

    def __post_init__(self) -> None:
        require_nonnegative("arm_swing.gain", self.gain)
        require_nonnegative("arm_swing.max_swing", self.max_swing)
        for name in ("shoulder_pitch", "shoulder_roll", "elbow_yaw", "elbow_roll", "wrist_yaw"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ParameterError(f"arm_swing.{name} must be a finite number, got {v!r}")

    @classmethod
    def from_file(cls, path: str | Path | None = None, node: str = "arm_swing") -> ArmSwingParams:
        path = config_path("kinematics.yaml") if path is None else Path(path)
        return from_mapping(cls, load_section(path, node), source=str(path), strict=False)


def arm_swing(
    left_in_robot: np.ndarray,
    right_in_robot: np.ndarray,
    params: ArmSwingParams | None = None,
) -> dict[str, float]:
    """Arm joint angles, swinging opposite to the feet in joint space (§5.6).

    ``LShoulderPitch = base − gain · (x_R − x̄)`` and ``RShoulderPitch = base − gain ·
    (x_L − x̄)``, ``x̄`` the mean of the two feet's x in robot coordinates, offsets bounded
    by ``max_swing``: when the right foot is ahead the left arm swings forward (ShoulderPitch
    decreases: Nao's positive pitch moves the arm down/back). Non-finite feet → base pose.
    """
    p = params if params is not None else ArmSwingParams()
    xl, xr = float(left_in_robot[0, 3]), float(right_in_robot[0, 3])
    if not (math.isfinite(xl) and math.isfinite(xr)):
        xl = xr = 0.0
    mean = 0.5 * (xl + xr)
    off_l = max(-p.max_swing, min(p.max_swing, -p.gain * (xr - mean)))
    off_r = max(-p.max_swing, min(p.max_swing, -p.gain * (xl - mean)))
    return {
        "LShoulderPitch": p.shoulder_pitch + off_l,
        "LShoulderRoll": p.shoulder_roll,
        "LElbowYaw": p.elbow_yaw,
        "LElbowRoll": p.elbow_roll,
        "LWristYaw": p.wrist_yaw,
        "RShoulderPitch": p.shoulder_pitch + off_r,
        "RShoulderRoll": -p.shoulder_roll,
        "RElbowYaw": -p.elbow_yaw,
        "RElbowRoll": -p.elbow_roll,
        "RWristYaw": -p.wrist_yaw,
    }


def full_command(
    leg_angles: Mapping[str, float], arm_angles: Mapping[str, float]
) -> dict[str, float]:
    """Leg + arm + head (0) angles as one BODY_JOINTS mapping for ``/joint_commands``."""
    out = dict.fromkeys(BODY_JOINTS, 0.0)
    out.update(leg_angles)
    out.update(arm_angles)
    return out
