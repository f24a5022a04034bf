"""Where the Nao model lives and how its joints are named (shared by kinematics and simulator).

The model is the ``nao.urdf`` shipped by the ``qibullet`` wheel (Apache-2.0): kinematics,
masses, inertias, joint limits and FSR frames. Its mesh archive is licence-locked and never
opened; collision shapes are built from primitives by the simulator, and pinocchio needs none.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

LEFT_LEG_JOINTS: tuple[str, ...] = (
    "LHipYawPitch",
    "LHipRoll",
    "LHipPitch",
    "LKneePitch",
    "LAnklePitch",
    "LAnkleRoll",
)
RIGHT_LEG_JOINTS: tuple[str, ...] = (
    "RHipYawPitch",
    "RHipRoll",
    "RHipPitch",
    "RKneePitch",
    "RAnklePitch",
    "RAnkleRoll",
)
LEG_JOINTS: tuple[str, ...] = LEFT_LEG_JOINTS + RIGHT_LEG_JOINTS
ARM_JOINTS: tuple[str, ...] = (
    "LShoulderPitch",
    "LShoulderRoll",
    "LElbowYaw",
    "LElbowRoll",
    "LWristYaw",
    "RShoulderPitch",
    "RShoulderRoll",
    "RElbowYaw",
    "RElbowRoll",
    "RWristYaw",
)
HEAD_JOINTS: tuple[str, ...] = ("HeadYaw", "HeadPitch")
# The joints the walk commands (hands and fingers are left alone).
BODY_JOINTS: tuple[str, ...] = HEAD_JOINTS + LEG_JOINTS + ARM_JOINTS

LEFT_FSR_FRAMES: tuple[str, ...] = ("LFsrFL_frame", "LFsrFR_frame", "LFsrRL_frame", "LFsrRR_frame")
RIGHT_FSR_FRAMES: tuple[str, ...] = (
    "RFsrFL_frame",
    "RFsrFR_frame",
    "RFsrRL_frame",
    "RFsrRR_frame",
)
FSR_FRAMES: tuple[str, ...] = LEFT_FSR_FRAMES + RIGHT_FSR_FRAMES

TORSO_FRAME = "torso"
SOLE_FRAMES: dict[str, str] = {"left": "l_sole", "right": "r_sole"}
IMU_FRAME = "ImuTorsoAccelerometer_frame"


def nao_urdf_path() -> Path:
    """Path of qibullet's ``nao.urdf``; raises ``FileNotFoundError`` naming the fix."""
    spec = importlib.util.find_spec("qibullet")
    if spec is None or spec.origin is None:
        raise FileNotFoundError("package 'qibullet' is not installed (pip install qibullet)")
    path = Path(spec.origin).parent / "robot_data" / "nao.urdf"
    if not path.is_file():
        raise FileNotFoundError(f"{path} missing from the qibullet package")
    return path
