"""The ZMP/IP and IK stages the zmp_controller and ik nodes wrap (5.3, 5.6)."""

from __future__ import annotations

import numpy as np
import pytest

from walk_control.core.kinematics import NaoKinematics
from walk_control.core.preview_control import ZmpIpController
from walk_control.core.rotations import pose_to_matrix
from walk_control.core.stages import (
    ControllerStage,
    FeedbackParams,
    IkStage,
    Measurement,
    ParameterError,
)
from walk_control.core.walking_pose import initial_walking_pose


@pytest.fixture(scope="module")
def kin() -> NaoKinematics:
    return NaoKinematics()


def _standing_measurement(kin: NaoKinematics) -> Measurement:
    q = initial_walking_pose(0.26)
    fsr = np.full(8, 5.305402 * 9.81 / 8)
    return Measurement(q, np.array([0.0, 0.0, 0.0, 1.0]), np.array([0.0, 0.0, 9.81]), fsr)


def _feet() -> tuple[np.ndarray, np.ndarray]:
    return (
        pose_to_matrix(np.array([0.0, 0.05, 0, 0, 0, 0])),
        pose_to_matrix(np.array([0.0, -0.05, 0, 0, 0, 0])),
    )


def test_observer_off_equals_plain_controller(kin: NaoKinematics) -> None:
    """With both sources 'none' the stage is exactly the preview controller (open loop)."""
    stage = ControllerStage(
        feedback=FeedbackParams(zmp_source="none", com_source="none"), kinematics=kin
    )
    ref = ZmpIpController(stage.design)
    stage.reset(np.zeros(2), np.zeros(2))
    ref.reset(np.zeros(2), np.zeros(2))
    n = stage.design.N
    lw, rw = _feet()
    m = _standing_measurement(kin)
    for k in range(50):
        window = np.zeros((n + 1, 2))
        window[max(0, 30 - k) :, 1] = 0.05
        out = stage.step(window, m, "left", lw, rw)
        expect = ref.step(window)
        assert np.array_equal(out.state_next, expect)
        assert np.array_equal(out.error, np.zeros((3, 2)))
    print("stage == controller over 50 samples; last CoM", out.state_next[0])


def test_measurements_standing(kin: NaoKinematics) -> None:
    """Standing in the initial pose: measured CoM (4.1), FSR ZMP (4.2) at the feet's middle."""
    stage = ControllerStage(feedback=FeedbackParams(), kinematics=kin)
    lw, rw = _feet()
    com, zmp, com_imu = stage.measure(_standing_measurement(kin), "left", lw, rw)
    print("measured CoM", com, "FSR ZMP", zmp, "IMU CoM", com_imu)
    assert np.allclose(com, 0.0, atol=1e-6)  # the pose puts the CoM over the feet's middle
    fsr_mid = kin.fsr_positions_both().reshape(2, 4, 3)[:, :, 0].mean()
    assert zmp[0] == pytest.approx(fsr_mid, abs=1e-9) and zmp[1] == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(com_imu, com, atol=1e-9)  # level IMU: no rotation (Fig. 4.2)


def test_unavailable_measurement_gives_no_correction(kin: NaoKinematics) -> None:
    """Unloaded FSRs (below min_fsr_force) give NaN ZMP and no ZMP correction; never NaN state."""
    stage = ControllerStage(feedback=FeedbackParams(com_source="none"), kinematics=kin)
    stage.reset(np.zeros(2), np.zeros(2))
    m = _standing_measurement(kin)
    m = Measurement(m.q, m.imu_orientation, m.imu_acc, np.zeros(8))
    lw, rw = _feet()
    out = stage.step(np.zeros((stage.design.N + 1, 2)), m, "left", lw, rw)
    print("ZMP measured", out.measured_zmp, "error", out.error.tolist())
    assert np.all(np.isnan(out.measured_zmp))
    assert np.array_equal(out.error, np.zeros((3, 2)))
    assert np.all(np.isfinite(out.state_next))


def test_observer_error_scaled(kin: NaoKinematics) -> None:
    """e_k = κ L (ŷ − C_m x̂) (4.5) with the configured scale κ."""
    for kappa in (1.0, 0.1):
        stage = ControllerStage(
            feedback=FeedbackParams(
                zmp_source="fsr", com_source="joints", observer_gain_scale=kappa
            ),
            kinematics=kin,
        )
        stage.reset(np.array([0.01, 0.0]), np.array([0.01, 0.0]))
        lw, rw = _feet()
        m = _standing_measurement(kin)
        com, zmp, _ = stage.measure(m, "left", lw, rw)
        x = stage.controller.state
        out = stage.step(np.full((stage.design.N + 1, 2), [0.01, 0.0]), m, "left", lw, rw)
        expect = kappa * stage.observer.error(x, com, zmp)
        print(f"kappa {kappa}: e =", out.error.round(6).tolist())
        assert np.allclose(out.error, expect, atol=1e-15)


def test_bad_feedback_params() -> None:
    """Unknown sources and out-of-range scales are refused with the parameter's name."""
    with pytest.raises(ParameterError, match="zmp_source"):
        FeedbackParams(zmp_source="sonar")
    with pytest.raises(ParameterError, match="com_source"):
        FeedbackParams(com_source="gps")
    with pytest.raises(ParameterError, match="observer_gain_scale"):
        FeedbackParams(observer_gain_scale=float("nan"))


def test_ik_stage_reaches_targets(kin: NaoKinematics) -> None:
    """Eq. 5.1 + IK: the commanded joints put CoM and soles where the world targets say."""
    ik = IkStage(kinematics=kin)
    q = initial_walking_pose(0.26)
    left = np.array([0.03, 0.05, 0.015, 0.0, 0.0, 0.0])  # equal yaws: no coupling residual
    right = np.array([-0.02, -0.05, 0.0, 0.0, 0.0, 0.0])
    com = np.array([0.005, 0.01, 0.26])
    for _ in range(10):  # c_b from the previous cycle's joints: converges (5.1)
        out = ik.step(com, left, right, q)
        q = out.angles
    st = kin.state(q)
    # torso pose in the world implied by the right (stance) foot
    TR = pose_to_matrix(right)
    torso = TR @ np.linalg.inv(st.sole_in_torso["right"])
    com_world = torso[:3, :3] @ st.com_torso + torso[:3, 3]
    left_world = torso @ st.sole_in_torso["left"]
    print("CoM world", com_world, "left sole", left_world[:3, 3], "reachable", out.reachable)
    assert out.reachable
    assert np.allclose(com_world, com, atol=1e-6)
    assert np.allclose(left_world[:3, 3], left[:3], atol=1e-6)
    assert all(np.isfinite(v) for v in out.angles.values())
    assert out.angles["LHipYawPitch"] == out.angles["RHipYawPitch"]


def test_ik_stage_nan_target_keeps_last(kin: NaoKinematics) -> None:
    """A NaN target never reaches a joint: the last valid command is repeated and flagged."""
    ik = IkStage(kinematics=kin)
    q = initial_walking_pose(0.26)
    good = ik.step(
        np.array([0.0, 0.0, 0.26]),
        np.array([0, 0.05, 0, 0, 0, 0.0]),
        np.array([0, -0.05, 0, 0, 0, 0.0]),
        q,
    )
    bad = ik.step(
        np.array([np.nan, 0.0, 0.26]),
        np.array([0, 0.05, 0, 0, 0, 0.0]),
        np.array([0, -0.05, 0, 0, 0, 0.0]),
        q,
    )
    print("bad target reasons", bad.reasons)
    assert not bad.reachable and bad.angles == good.angles
