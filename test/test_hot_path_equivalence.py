"""The per-cycle fast paths (floats instead of small numpy calls, memoised B-spline phases,
only the candidates Fig. 5.5 tries) agree with the plain matrix formulas they replace.

Each fast path is compared with the textbook numpy version on random inputs; differences
are rounding only (reassociation, ~1e-16), printed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from walk_control.core.foot_timeline import FootTimeline
from walk_control.core.orientation import compensate
from walk_control.core.preview_control import design, load_controller_params
from walk_control.core.rotations import (
    euler_to_rotation,
    matrix_to_pose,
    pose_to_matrix,
    rot_x,
    rot_y,
    rot_z,
)
from walk_control.core.sensor_estimates import (
    _default_fsr_positions,
    com_from_imu,
    orientation_matrix,
    tilt_rotation,
    zmp_from_fsr,
)
from walk_control.core.stages import PatternStage, SwingLegStage, load_walk_params
from walk_control.core.swing_trajectory import SwingShape

ROUNDING = 1e-15  # a few ulps of values of order 1


def _random_pose(rng: np.random.Generator, tilt: float = 0.5) -> np.ndarray:
    return np.r_[rng.uniform(-1, 1, 3), rng.uniform(-tilt, tilt, 2), rng.uniform(-3, 3)]


def _quaternion(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )


def test_pose_to_matrix_and_compensate_match_the_matrix_products() -> None:
    rng = np.random.default_rng(0)
    d_rot = d_comp = d_back = 0.0
    for _ in range(2000):
        pose = _random_pose(rng)
        R = rot_z(pose[5]) @ rot_y(pose[4]) @ rot_x(pose[3])
        d_rot = max(d_rot, float(np.abs(np.array(euler_to_rotation(*pose[3:])) - R).max()))
        T = pose_to_matrix(pose)
        d_back = max(d_back, float(np.abs(matrix_to_pose(T) - pose).max()))
        # Fig. 5.6 as 4×4 products: rotate about the pivot by R_φᵀ
        pivot, (roll, pitch) = rng.uniform(-1, 1, 3), rng.uniform(-0.3, 0.3, 2)
        Rt = (rot_y(pitch) @ rot_x(roll)).T
        ref = np.eye(4)
        ref[:3, :3] = Rt @ T[:3, :3]
        ref[:3, 3] = pivot + Rt @ (T[:3, 3] - pivot)
        d_comp = max(
            d_comp, float(np.abs(compensate(pose, pivot, roll, pitch) - matrix_to_pose(ref)).max())
        )
    print(f"Rz Ry Rx {d_rot:.2e}, pose round trip {d_back:.2e}, compensate {d_comp:.2e}")
    assert d_rot <= ROUNDING
    assert d_back <= ROUNDING
    assert d_comp <= 4 * ROUNDING  # angles up to ±π


def test_swing_shape_memo_returns_the_spline_values() -> None:
    shape = SwingShape()
    phases = [i / 29 for i in range(30)] * 2  # the second pass comes from the memo
    worst = max(
        max(abs(u - float(shape.u(s))), abs(h - float(shape.h(s))))
        for s in phases
        for u, h in [shape.at(s)]
    )
    print(f"memoised (u, h) vs B-spline: {worst:.1e}, memo size {len(shape._memo)}")
    assert worst == 0.0
    assert len(shape._memo) == 30


@pytest.fixture(scope="module")
def walking_timelines() -> list[tuple[int, FootTimeline]]:
    params = load_walk_params()
    stage = PatternStage(params)
    out = []
    for k in range(400):
        _, tl = stage.tick(k, (0.1, 0.03, 0.2) if k > 50 else (0.0, 0.0, 0.0))
        if k % 25 == 0:
            out.append((k, tl))
    return out


def test_limited_candidates_are_the_first_ones(walking_timelines) -> None:
    params = load_walk_params()
    swing = SwingLegStage(params, design(load_controller_params()).G_e)
    counts = []
    for k, tl in walking_timelines:
        full = tl.future_steps(k)
        for limit in (1, 3):
            part = tl.future_steps(k, limit)
            assert [(f.side, f.k_touchdown) for f in part] == [
                (f.side, f.k_touchdown) for f in full[:limit]
            ]
            for a, b in zip(part, full, strict=False):
                assert np.array_equal(a.pose, b.pose) and np.array_equal(a.stance, b.stance)
            assert swing.candidates(k, tl, limit) == swing.candidates(k, tl)[:limit]
        counts.append(len(full))
    print(f"future steps per sampled tick: {counts}")
    assert max(counts) > 3  # the limit did cut


def _zmp_reference(f: np.ndarray, TL: np.ndarray, TR: np.ndarray) -> np.ndarray:
    r = _default_fsr_positions()
    world = np.vstack([r[:4] @ TL[:3, :3].T + TL[:3, 3], r[4:] @ TR[:3, :3].T + TR[:3, 3]])
    w = np.maximum(f, 0.0)
    return (w @ world[:, :2]) / w.sum()


def _com_reference(c_s, S, q, P, cz) -> np.ndarray:
    R_pred = P[:3, :3] @ S[:3, :3].T
    v = R_pred @ orientation_matrix(q)[2, :]
    v = v / np.linalg.norm(v)
    K = np.array([[0.0, 0.0, -v[0]], [0.0, 0.0, -v[1]], [v[0], v[1], 0.0]])
    W = np.eye(3) + K + K @ K / (1.0 + v[2])
    o = P[:3, 3]
    out = o + W @ (P[:3, :3] @ c_s)
    out[2] = o[2] + cz
    return out


def test_sensor_estimates_match_the_matrix_formulas() -> None:
    rng = np.random.default_rng(1)
    d_zmp = d_com = d_tilt = 0.0
    for _ in range(2000):
        TL, TR = pose_to_matrix(_random_pose(rng, 0.1)), pose_to_matrix(_random_pose(rng, 0.1))
        f = rng.uniform(-1.0, 20.0, 8)
        got = zmp_from_fsr(f, TL, TR)
        if got is not None:
            d_zmp = max(d_zmp, float(np.abs(got - _zmp_reference(f, TL, TR)).max()))
        q = _quaternion(*rng.uniform(-0.3, 0.3, 2), rng.uniform(-3, 3))
        S = pose_to_matrix(np.r_[rng.uniform(-0.1, 0.1, 2), -0.3, rng.uniform(-0.3, 0.3, 3)])
        c_s = rng.uniform(-0.1, 0.1, 3) + np.array([0.0, 0.0, 0.25])
        ref = _com_reference(c_s, S, q, TL, 0.26)
        d_com = max(d_com, float(np.abs(com_from_imu(c_s, S, q, TL, 0.26) - ref).max()))
        R_pred, R_meas = TL[:3, :3] @ S[:3, :3].T, orientation_matrix(q)
        W = tilt_rotation(R_pred, R_meas)
        gz = W @ R_pred @ R_meas[2, :]  # W takes the predicted gravity direction to e_z
        d_tilt = max(d_tilt, float(np.abs(gz / np.linalg.norm(gz) - [0.0, 0.0, 1.0]).max()))
    print(f"FSR CoP {d_zmp:.2e}, IMU CoM {d_com:.2e}, tilt to e_z {d_tilt:.2e}")
    assert d_zmp <= ROUNDING
    assert d_com <= ROUNDING
    assert d_tilt <= ROUNDING
    # one foot only: the other foot's sensors do not count
    f = np.arange(1.0, 9.0)
    TL, TR = pose_to_matrix(_random_pose(rng, 0.1)), pose_to_matrix(_random_pose(rng, 0.1))
    left_only = np.r_[f[:4], np.zeros(4)]
    got = zmp_from_fsr(f, TL, TR, feet="left")
    print(f"left foot only: {got} vs {_zmp_reference(left_only, TL, TR)}")
    assert np.abs(got - _zmp_reference(left_only, TL, TR)).max() <= ROUNDING


def test_message_conversions_fast_paths() -> None:
    from sensor_msgs.msg import Imu, JointState

    from walk_control.core.robot_model import BODY_JOINTS, FSR_FRAMES
    from walk_control.core.rotations import rotation_to_quaternion
    from walk_control.core.stages import FootTargets
    from walk_control.nodes.wire.foot_targets import foot_targets_from_msg, foot_targets_msg
    from walk_control.nodes.wire.sensors import measurement_from_msgs
    from walk_control.nodes.wire.stamps import ns_to_time

    rng = np.random.default_rng(2)
    d_quat = d_targets = 0.0
    for _ in range(500):
        left, right = _random_pose(rng), _random_pose(rng)
        base = rng.uniform(-100.0, 100.0, 3)  # anywhere in the world; the feet near the CoM
        com = base + np.array([0.0, 0.0, 0.26])
        left[:3] = base + 0.15 * left[:3]
        right[:3] = base + 0.15 * right[:3]
        R = pose_to_matrix(left)[:3, :3]
        assert rotation_to_quaternion(R) == rotation_to_quaternion(R.tolist())
        x, y, z, w = rotation_to_quaternion(R)
        Rq = np.array(  # the quaternion's own rotation matrix
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        d_quat = max(d_quat, float(np.abs(Rq - R).max()))
        sent = FootTargets.from_poses(left, right, tuple(com))
        ft = foot_targets_from_msg(foot_targets_msg(ns_to_time(0), sent))
        for T, pose in ((ft.left, left), (ft.right, right)):
            d_targets = max(d_targets, float(np.abs(T - pose_to_matrix(pose)).max()))
    print(f"quaternion → matrix {d_quat:.2e}, foot targets round trip {d_targets:.2e}")
    assert d_quat <= 2 * ROUNDING
    assert d_targets <= 2 * ROUNDING
    # FSRs in the bridge's order and shuffled by name give the same measurement
    forces = rng.uniform(0.0, 10.0, len(FSR_FRAMES))
    joints = JointState(name=list(BODY_JOINTS), position=[0.1] * len(BODY_JOINTS))
    imu = Imu()
    imu.orientation.w = 1.0
    order = rng.permutation(len(FSR_FRAMES))
    shuffled = JointState(
        name=[FSR_FRAMES[i] for i in order], effort=[float(forces[i]) for i in order]
    )
    ordered = JointState(name=list(FSR_FRAMES), effort=forces.tolist())
    a, bad_a = measurement_from_msgs(joints, imu, ordered)
    b, bad_b = measurement_from_msgs(joints, imu, shuffled)
    print(f"FSR by order {a.fsr} / by name {b.fsr}, rejected {bad_a} {bad_b}")
    assert bad_a == bad_b == []
    assert np.array_equal(a.fsr, forces) and np.array_equal(b.fsr, forces)


def test_pattern_stage_reuses_the_timeline_only_for_the_same_segments() -> None:
    stage = PatternStage(load_walk_params())
    reused = 0
    for k in range(300):
        cmd = (0.1, 0.0, 0.0) if k < 150 else (0.05, 0.03, 0.3)
        previous = stage.timeline
        _, tl = stage.tick(k, cmd)
        fresh = FootTimeline.from_plan(stage.plan)
        assert tl.k_now == fresh.k_now == k
        assert tl.rows() == fresh.rows()
        assert tl.support_side(k + 1) is fresh.support_side(k + 1)
        reused += previous is not None and tl._feet is previous._feet
    print(f"timeline reused on {reused} of 300 ticks")
    assert 0 < reused < 300
