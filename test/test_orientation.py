"""Orientation controller (5.5): swing-foot compensation geometry, λ1 decay, λ2 CoM lowering."""

from __future__ import annotations

import math

import numpy as np
import pytest

from walk_control.core.orientation import (
    OrientationController,
    OrientationParams,
    compensate,
    load_orientation_params,
)
from walk_control.core.params import ParameterError
from walk_control.core.rotations import matrix_to_pose, pose_to_matrix, tilt_matrix
from walk_control.core.stages import WalkParams
from walk_control.core.walk_planner import WalkPlanner


def tilt_about(pose: np.ndarray, pivot: np.ndarray, roll: float, pitch: float) -> np.ndarray:
    """What a robot tilted by (roll, pitch) about ``pivot`` does to a commanded foot pose."""
    R = tilt_matrix(roll, pitch)
    T = pose_to_matrix(pose)
    out = np.eye(4)
    out[:3, :3] = R @ T[:3, :3]
    out[:3, 3] = pivot + R @ (T[:3, 3] - pivot)
    return matrix_to_pose(out)


@pytest.mark.parametrize("roll,pitch", [(0.0, 0.1), (0.08, 0.0), (-0.05, -0.12)])
def test_swing_compensation_geometry(roll, pitch):
    """Compensated pose, tilted with the robot about the stance foot = planned pose (height as
    planned, sole parallel to the ground); the uncompensated one is off."""
    stance = np.array([0.0, 0.05, 0.0])
    swing = np.array([0.06, -0.05, 0.02, 0.0, 0.0, 0.1])
    comp = compensate(swing, stance, roll, pitch)
    seen = tilt_about(comp, stance, roll, pitch)
    raw = tilt_about(swing, stance, roll, pitch)
    print(
        f"φ=({roll}, {pitch}): compensated pitch {comp[4]:+.4f} (−φ_y {-pitch:+.4f}), "
        f"height error raw {raw[2] - swing[2]:+.4f} m, compensated {seen[2] - swing[2]:+.1e}"
    )
    assert np.allclose(seen, swing, atol=1e-12)
    assert abs(raw[2] - swing[2]) > 1e-3
    if roll == 0.0:  # with the foot's yaw 0 the orientation change is exactly -φ_y (5.5)
        comp0 = compensate(np.array([*swing[:5], 0.0]), stance, roll, pitch)
        assert comp0[4] == pytest.approx(-pitch, abs=1e-12) and comp0[3] == 0.0


def test_lambda1_decay_and_lambda2_lowering():
    """φ_f stored at touchdown, applied as φ_f λ1^t_s; CoM at c_z − λ2 |φ_f| (decaying)."""
    p = OrientationParams(lambda1=0.7, lambda2=0.1)
    oc = OrientationController(p, com_height=0.26)
    phi_f = (0.02, -0.1)
    out = oc.update(touchdown=True, roll=phi_f[0], pitch=phi_f[1])
    mag = math.hypot(*phi_f)
    print(f"t_s=0: ground tilt {out.ground_tilt}, com {out.com_height:.5f}")
    assert out.ground_tilt == pytest.approx(phi_f) and out.t_s == 0
    assert out.com_height == pytest.approx(0.26 - 0.1 * mag, abs=1e-15)
    for t_s in range(1, 12):
        out = oc.update(touchdown=False, roll=0.3, pitch=0.3)  # measured now: swing only
        assert out.t_s == t_s
        assert out.ground_tilt == pytest.approx((phi_f[0] * 0.7**t_s, phi_f[1] * 0.7**t_s))
        assert out.com_height == pytest.approx(0.26 - 0.1 * mag * 0.7**t_s, abs=1e-15)
        assert out.swing_tilt == (0.3, 0.3)
    print(f"t_s=11: ground tilt {out.ground_tilt}, com {out.com_height:.6f}")
    steady = OrientationController(OrientationParams(lower_com_decays=False))
    steady.update(touchdown=True, roll=0.0, pitch=0.2)
    assert steady.update(touchdown=False, roll=0, pitch=0).com_height == pytest.approx(0.24)


def test_bad_tilt_and_clip():
    oc = OrientationController(OrientationParams(max_tilt=0.3))
    out = oc.update(touchdown=True, roll=float("nan"), pitch=2.0)
    assert out.swing_tilt == (0.0, 0.3) and np.isfinite(out.com_height)


def test_planner_applies_orientation():
    """With a torso tilt the planner's swing foot is rotated about the stance foot."""
    wp = WalkPlanner()
    for k in range(150):
        out = wp.tick(k, (0.1, 0.0, 0.0), torso_tilt=(0.0, 0.05))
        if out.swing_phase is not None and 0.3 < out.swing_phase < 0.7:
            break
    support = out.left_foot if out.support_side > 0 else out.right_foot
    swing = out.right_foot if out.support_side > 0 else out.left_foot
    planned = out.right_foot_planned if out.support_side > 0 else out.left_foot_planned
    seen = tilt_about(swing, support[:3], 0.0, 0.05)
    print(f"swing z planned {planned[2]:.4f}, commanded {swing[2]:.4f}, after tilt {seen[2]:.4f}")
    assert np.allclose(seen, planned, atol=1e-9)


def test_planner_swing_command_continuous_under_tilt():
    """Constant torso tilt: the commanded swing foot does not jump at lift-off (blend)."""

    def liftoff_change(blend: float, tilt: tuple[float, float]) -> float:
        wp = WalkPlanner(WalkParams(orientation=OrientationParams(swing_blend=blend)))
        outs = [wp.tick(k, (0.1, 0.0, 0.0), torso_tilt=tilt) for k in range(200)]
        feet = np.array([np.stack([o.left_foot[:3], o.right_foot[:3]]) for o in outs])
        change = np.abs(np.diff(feet, axis=0)).max(axis=(1, 2))
        first = [
            i for i, o in enumerate(outs) if o.swing_phase is not None and o.swing_phase < 0.2
        ]
        return float(max(change[i - 1] for i in first if i > 0))

    level = liftoff_change(0.05, (0.0, 0.0))
    blended = liftoff_change(0.05, (0.03, 0.08))
    jump = liftoff_change(0.0, (0.03, 0.08))
    print(
        f"change at lift-off: level {level * 1e3:.3f} mm, tilted with blend "
        f"{blended * 1e3:.3f} mm, without blend {jump * 1e3:.3f} mm"
    )
    # blend over 5 samples: at most a fifth of the full switch per sample
    assert blended <= level + 0.25 * jump
    assert jump > 1e-3


def test_params():
    with pytest.raises(ParameterError, match="lambda1"):
        OrientationParams(lambda1=1.0)
    with pytest.raises(ParameterError, match="lambda2"):
        OrientationParams(lambda2=float("nan"))
    assert load_orientation_params() == OrientationParams()


def _rot_z(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_compensation_turns_with_the_robot() -> None:
    """The measured tilt is about the robot's own axes (ZYX roll/pitch of the torso): the
    compensation of a robot turned by ψ is the unturned one turned by ψ. With the world's axes
    (before) a robot turned by ~π got it with the wrong sign: forward 0.2 m/s after a turn
    fell (test below)."""
    pivot = np.array([0.01, -0.05, 0.0])
    pose = np.array([0.04, 0.05, 0.02, 0.0, 0.0, 0.1])
    roll, pitch = 0.05, 0.08
    base = compensate(pose, pivot, roll, pitch)
    for psi in (0.5, math.pi / 2, 2.96, -3.0):
        R = _rot_z(psi)
        turned = np.r_[pivot + R @ (pose[:3] - pivot), 0.0, 0.0, pose[5] + psi]
        got = compensate(turned, pivot, roll, pitch, heading=psi)
        np.testing.assert_allclose(got[:3], pivot + R @ (base[:3] - pivot), atol=1e-12)
        np.testing.assert_allclose(got[3:5], base[3:5], atol=1e-12)
        assert math.remainder(got[5] - base[5] - psi, 2 * math.pi) == pytest.approx(0, abs=1e-12)
    # heading 0: the same floats as before (the straight walks of Chapter 6 are unchanged)
    assert compensate(pose, pivot, roll, pitch, heading=0.0).tolist() == base.tolist()


@pytest.mark.slow
def test_fast_forward_right_after_turning() -> None:
    """Closed loop: 10 s turning at 0.3 rad/s (heading ~3 rad), then 0.2 m/s forward (the
    filter's limit) at once: no fall, no IK-unreachable tick. Before the tilt was taken about
    the robot's axes this fell 4.0 s into the forward walk (31 unreachable ticks); the demo's
    history (forward, sideways, turn, diagonal) then 0.2 m/s fell at 44.4 s."""
    from walk_control.walk_loop import run_walk

    def profile(t: float) -> tuple[float, float, float]:
        if t < 1.0:
            return (0.0, 0.0, 0.0)
        return (0.0, 0.0, 0.3) if t < 11.0 else (0.2, 0.0, 0.0)

    log = run_walk(profile, 19.0, seed=0)
    yaw = float(np.unwrap(np.asarray(log.yaw_true))[-1])
    print(f"fell {log.fell} at {log.fall_time}; unreachable {log.unreachable}; yaw {yaw:.2f}")
    assert not log.fell and log.unreachable == 0
    assert yaw > 2.5  # it did turn round before walking on
