"""Eq. 5.1 (world targets → robot coordinates), the previous-cycle c_b loop, arm swing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from walk_control.core.kinematics import NaoKinematics
from walk_control.core.leg_ik import LegIK
from walk_control.core.params import ParameterError
from walk_control.core.robot_frame import (
    ArmSwingParams,
    arm_swing,
    feet_in_robot_frame,
    full_command,
    mean_yaw,
)
from walk_control.core.robot_model import BODY_JOINTS
from walk_control.core.walking_pose import initial_walking_pose

C_Z = 0.26


@pytest.fixture(scope="module")
def kin() -> NaoKinematics:
    return NaoKinematics()


def _pose(yaw: float, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
    T[:3, 3] = p
    return T


def test_eq_5_1_without_yaw() -> None:
    """Upright torso, no yaw: RF = c_b − c + WF component-wise, orientations unchanged."""
    c = np.array([0.31, 0.02, C_Z])
    c_b = np.array([0.012, -0.001, -0.04])
    WL, WR = _pose(0.0, (0.33, 0.07, 0.0)), _pose(0.0, (0.28, -0.03, 0.015))
    RL, RR = feet_in_robot_frame(c, WL, WR, c_b)
    print("left in robot", RL[:3, 3], "right in robot", RR[:3, 3])
    np.testing.assert_allclose(RL[:3, 3], c_b - c + WL[:3, 3], atol=1e-15)
    np.testing.assert_allclose(RR[:3, 3], c_b - c + WR[:3, 3], atol=1e-15)
    np.testing.assert_allclose(RL[:3, :3], np.eye(3), atol=1e-15)


def test_eq_5_1_with_yaw_is_rigid() -> None:
    """With turned feet the torso yaw is the feet's mean; robot-frame feet are that rotation
    of ``c_b − c + WF`` and the feet's relative pose is preserved."""
    c = np.array([0.1, 0.2, C_Z])
    c_b = np.array([0.01, 0.0, -0.04])
    WL, WR = _pose(0.5, (0.05, 0.28, 0.0)), _pose(0.3, (0.12, 0.19, 0.0))
    RL, RR = feet_in_robot_frame(c, WL, WR, c_b)
    yaw = mean_yaw(0.5, 0.3)
    Rt = _pose(yaw, (0, 0, 0))[:3, :3]
    np.testing.assert_allclose(RL[:3, 3], c_b + Rt.T @ (WL[:3, 3] - c), atol=1e-15)
    assert abs(math.atan2(RL[1, 0], RL[0, 0]) - 0.1) < 1e-12
    assert abs(math.atan2(RR[1, 0], RR[0, 0]) + 0.1) < 1e-12
    np.testing.assert_allclose(np.linalg.inv(RL) @ RR, np.linalg.inv(WL) @ WR, atol=1e-14)
    # mean across ±π
    assert abs(mean_yaw(math.pi - 0.1, -math.pi + 0.1) - math.pi) < 1e-12
    # explicit yaw wins
    RL2, _ = feet_in_robot_frame(c, WL, WR, c_b, torso_yaw=0.0)
    np.testing.assert_allclose(RL2[:3, 3], c_b - c + WL[:3, 3], atol=1e-15)


def test_previous_cycle_com_loop_converges(kin: NaoKinematics) -> None:
    """eq. 5.1 with c_b from the previous cycle's joints (no iteration inside a cycle): holding
    a target, the world CoM (eq. 4.1 via the planned stance pose) converges onto it."""
    ik = LegIK(kin)
    q = initial_walking_pose(C_Z)
    WL, WR = _pose(0.2, (0.4, 0.25, 0.0)), _pose(0.0, (0.43, 0.14, 0.0))
    c_target = np.array([0.43, 0.195, C_Z])
    errors = []
    for _ in range(8):
        c_b = kin.com_in_torso(q)  # "measured" = last command (ideal joints)
        RL, RR = feet_in_robot_frame(c_target, WL, WR, c_b)
        res = ik.solve(RL, RR, hip_yaw_from="left")  # left = stance: exact
        assert not res.reasons or res.reasons == ("yaw_coupling",), res.reasons
        q.update(res.angles)
        errors.append(float(np.linalg.norm(kin.com_world(q, "left", WL) - c_target)))
    print("world CoM error per cycle [m]:", [f"{e:.1e}" for e in errors])
    assert errors[-1] < 1e-6
    assert errors[-1] < 0.01 * errors[0]


def test_feet_in_robot_frame_rejects_nan() -> None:
    T = np.eye(4)
    with pytest.raises(ValueError, match="finite"):
        feet_in_robot_frame(np.array([np.nan, 0, C_Z]), T, T, np.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        feet_in_robot_frame(np.zeros(2), T, T, np.zeros(3))


def test_arm_swing_opposite_to_feet() -> None:
    """Right foot ahead → left arm forward (ShoulderPitch down), right arm back, by gain·Δx/2."""
    p = ArmSwingParams(gain=2.0, max_swing=0.35)
    L, R = _pose(0.0, (-0.03, 0.05, -0.2)), _pose(0.0, (0.03, -0.05, -0.2))
    arms = arm_swing(L, R, p)
    print({k: round(v, 4) for k, v in arms.items()})
    assert abs(arms["LShoulderPitch"] - (p.shoulder_pitch - 2.0 * 0.03)) < 1e-15
    assert abs(arms["RShoulderPitch"] - (p.shoulder_pitch + 2.0 * 0.03)) < 1e-15
    assert arms["LShoulderRoll"] == -arms["RShoulderRoll"] == p.shoulder_roll
    still = arm_swing(_pose(0.0, (0.01, 0.05, -0.2)), _pose(0.0, (0.01, -0.05, -0.2)), p)
    assert still["LShoulderPitch"] == still["RShoulderPitch"] == p.shoulder_pitch
    big = arm_swing(_pose(0.0, (-1.0, 0.05, -0.2)), _pose(0.0, (1.0, -0.05, -0.2)), p)
    assert big["LShoulderPitch"] == p.shoulder_pitch - p.max_swing
    nan = arm_swing(np.full((4, 4), np.nan), np.eye(4), p)
    assert all(math.isfinite(v) for v in nan.values())
    cmd = full_command({"LKneePitch": 0.5}, arms)
    assert list(cmd) == list(BODY_JOINTS) and cmd["LKneePitch"] == 0.5


def test_arm_params() -> None:
    assert ArmSwingParams.from_file() == ArmSwingParams()
    with pytest.raises(ParameterError, match="gain"):
        ArmSwingParams(gain=float("nan"))
    with pytest.raises(ParameterError, match="elbow_yaw"):
        ArmSwingParams(elbow_yaw=float("inf"))


def test_initial_pose_out_of_reach() -> None:
    """A CoM height above straight legs is refused with the reachable maximum in the message."""
    with pytest.raises(ValueError, match="straight legs"):
        initial_walking_pose(0.30)
