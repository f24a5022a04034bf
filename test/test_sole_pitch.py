"""The ground's pitch under the feet from the torso pitch (core/sole_pitch.py), and the
accelerometer ZMP in the kinematic frame (``zmp_controller.accelerometer_frame``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from walk_control.core.params import ParameterError
from walk_control.core.sole_pitch import SolePitchEstimator, SolePitchParams
from walk_control.core.stages import FeedbackParams, SwingLegStage, WalkParams


def test_integrates_the_pitch() -> None:
    """θ grows by gain · sin(−pitch) per tick (leaning back: the feet stand toe-up); no IMU
    and a fall-sized pitch leave it."""
    est = SolePitchEstimator(SolePitchParams(enabled=True, gain=0.01))
    for _ in range(10):
        est.update(-0.1)
    assert est.pitch == pytest.approx(10 * 0.01 * math.sin(0.1), rel=1e-9)
    before = est.pitch
    est.update(None)
    est.update(-0.5)  # beyond max_tilt: a fall
    assert est.pitch == before and est.rejected == 1


def test_off_clipped_and_tilts() -> None:
    off = SolePitchEstimator(SolePitchParams(enabled=False))
    off.update(-0.2)
    assert off.pitch == 0.0
    est = SolePitchEstimator(SolePitchParams(enabled=True, gain=1.0, max_pitch=0.05))
    for _ in range(10):
        est.update(-0.3)
    assert est.pitch == 0.05
    assert est.tilts(0.0) == ((0.0, 0.05), (0.0, 0.05))  # both feet on the ground
    assert est.tilts(1.0) == ((0.0, 0.05), (0.0, 0.0))  # the swing foot lands level


def test_bad_params() -> None:
    for kw, name in (
        ({"gain": -0.1}, "gain"),
        ({"gain": 2.0}, "gain"),
        ({"max_pitch": 0.0}, "max_pitch"),
        ({"max_tilt": -1.0}, "max_tilt"),
        ({"enabled": 1}, "enabled"),
    ):
        with pytest.raises(ParameterError, match=f"sole_pitch.{name}"):
            SolePitchParams(**kw)
    with pytest.raises(ParameterError, match="accelerometer_frame"):
        FeedbackParams(accelerometer_frame="world")


def test_swing_leg_stage_pitches_the_feet_on_the_ground() -> None:
    """Fed a backward lean through ``imu_pitch``, the stage rotates the feet on the ground
    toe-up about the stance sole (the legs lean the body forward); off (the shipped default)
    the feet are the plan's."""
    from walk_control.core.stages import PatternStage

    params = WalkParams()
    pattern = PatternStage(params)
    _, timeline = pattern.tick(0, (0.0, 0.0, 0.0))
    plain = SwingLegStage(params).step(0, timeline, None, None, imu_pitch=-0.1)
    stage = SwingLegStage(WalkParams(sole_pitch=SolePitchParams(enabled=True, gain=0.05)))
    for k in range(5):
        out = stage.step(k, timeline, None, None, imu_pitch=-0.1)
    th = stage.sole_pitch.pitch
    assert th == pytest.approx(5 * 0.05 * math.sin(0.1))
    assert plain.left[4] == 0.0 and plain.right[4] == 0.0
    # standing in double support: both soles toe-up by the estimate (pitch about y: + toe down)
    assert out.left[4] == pytest.approx(-th) and out.right[4] == pytest.approx(-th)
    assert np.allclose(out.left[:3], plain.left[:3])
    assert np.allclose(out.right[:3], plain.right[:3])


def test_accelerometer_in_the_kinematic_frame_sees_a_lean() -> None:
    """A robot standing still in the initial pose, the whole of it pitched by θ (a foot on an
    edge): in the IMU frame eq. 2.1 gives the kinematic CoM (no acceleration), in the
    kinematic frame the gravity the tilt leaves in the specific force, ``c + c_z sin θ``."""
    from walk_control.core.rotations import pose_to_matrix
    from walk_control.core.stages import ControllerStage, Measurement
    from walk_control.core.walking_pose import initial_walking_pose

    theta, g = 0.1, 9.81
    lw = pose_to_matrix(np.array([0.0, 0.05, 0, 0, 0, 0]))
    rw = pose_to_matrix(np.array([0.0, -0.05, 0, 0, 0, 0]))
    # torso pitched forward by θ about y: quaternion (x, y, z, w); at rest f = Rᵀ g e_z
    quat = np.array([0.0, math.sin(theta / 2), 0.0, math.cos(theta / 2)])
    f = g * np.array([-math.sin(theta), 0.0, math.cos(theta)])
    m = Measurement(initial_walking_pose(0.26), quat, f, np.zeros(8))
    zmps = {}
    for frame in ("imu", "kinematic"):
        stage = ControllerStage(
            feedback=FeedbackParams(zmp_source="accelerometer", accelerometer_frame=frame)
        )
        com, zmps[frame], _ = stage.measure(m, "left", lw, rw)
        c_z, grav = stage.params.com_height, stage.params.gravity
    assert np.allclose(zmps["imu"], com, atol=1e-9)
    expect = com + np.array([c_z * (g / grav) * math.sin(theta), 0.0])
    assert np.allclose(zmps["kinematic"], expect, atol=2e-3)  # the pose's small torso pitch
    assert zmps["kinematic"][0] - com[0] > 0.8 * c_z * math.sin(theta)
