"""The initial walking pose: the bridge spawns the robot in it, the ik node holds it before its
first solution (one pose, so the walk starts without a jump). No PyBullet, no rclpy.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from walk_control.core.params import require_positive
from walk_control.core.robot_model import BODY_JOINTS, SOLE_FRAMES

__all__ = ["initial_walking_pose"]

SIDES = ("left", "right")


def _arm_pose() -> dict[str, float]:
    """Head straight, arms in the walk's own base pose (``arm_swing`` in config/kinematics.yaml),
    so the robot spawns exactly in the pose the walk starts from (no jump at the first command).
    """
    from walk_control.core.robot_frame import ArmSwingParams, arm_swing

    pose = {"HeadYaw": 0.0, "HeadPitch": 0.0}
    pose.update(arm_swing(np.eye(4), np.eye(4), ArmSwingParams.from_file()))
    return pose


def initial_walking_pose(com_height: float = 0.26) -> dict[str, float]:
    """Bent-knee start pose (every BODY_JOINTS angle [rad]): torso upright, soles flat, feet at
    the hips' y = ±0.05 m, CoM at ``com_height`` [m] above the soles and horizontally above
    their midpoint (the controller's initial state c = p).

    Solved by Newton's method on pinocchio's forward kinematics of the same URDF (double
    precision; PyBullet computes in single precision), torso frame fixed upright; ankle pitch
    = −(hip pitch + knee) keeps the soles flat. Arms in the walk's base pose (§5.6). A height
    the straight legs cannot reach is a ``ValueError`` naming the reachable maximum.
    """
    return dict(_solve(float(com_height)))


@lru_cache(maxsize=8)
def _solve(com_height: float) -> tuple[tuple[str, float], ...]:
    import pinocchio as pin

    from walk_control.core.robot_model import nao_urdf_path

    require_positive("com_height", com_height)
    model = pin.buildModelFromUrdf(str(nao_urdf_path()), pin.JointModelFreeFlyer())
    data = model.createData()
    sole_ids = [model.getFrameId(SOLE_FRAMES[s]) for s in SIDES]
    arm_pose = _arm_pose()

    def configuration(hip: float, knee: float) -> dict[str, float]:
        pose = dict(arm_pose)
        for s in ("L", "R"):
            pose.update(
                {
                    f"{s}HipYawPitch": 0.0,
                    f"{s}HipRoll": 0.0,
                    f"{s}HipPitch": hip,
                    f"{s}KneePitch": knee,
                    f"{s}AnklePitch": -(hip + knee),
                    f"{s}AnkleRoll": 0.0,
                }
            )
        return pose

    def residual(x: np.ndarray) -> np.ndarray:
        q = pin.neutral(model)
        for name, value in configuration(*x).items():
            q[model.joints[model.getJointId(name)].idx_q] = value
        com = pin.centerOfMass(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        mid = 0.5 * (data.oMf[sole_ids[0]].translation + data.oMf[sole_ids[1]].translation)
        return np.array([com[2] - mid[2] - com_height, com[0] - mid[0]])

    straight = float(residual(np.zeros(2))[0]) + com_height  # bending only lowers the CoM
    if not (com_height < straight):
        raise ValueError(
            f"initial pose with com_height={com_height} m unreachable: with straight legs this "
            f"model's CoM is {straight:.4f} m above the soles"
        )
    x = np.array([-0.6, 1.0])
    for _ in range(50):
        r = residual(x)
        if np.max(np.abs(r)) < 1e-12:
            break
        J = np.empty((2, 2))
        for k in range(2):
            dx = np.zeros(2)
            dx[k] = 1e-7
            J[:, k] = (residual(x + dx) - r) / 1e-7
        x = x - np.clip(np.linalg.solve(J, r), -0.2, 0.2)
    if not np.max(np.abs(residual(x))) < 1e-9:
        raise RuntimeError(f"initial pose for com_height={com_height} did not converge")
    pose = configuration(float(x[0]), float(x[1]))
    return tuple((j, pose[j]) for j in BODY_JOINTS)
