"""Swing-leg B-spline trajectories (5.4): end poses, peak height, smoothness, late descent,
moving target, and the feet the WalkPlanner hands on."""

from __future__ import annotations

import numpy as np
import pytest

from walk_control.core.gait import SupportPhase
from walk_control.core.params import ParameterError
from walk_control.core.swing_trajectory import (
    SwingParams,
    SwingShape,
    SwingTrajectory,
    load_swing_params,
)
from walk_control.core.walk_planner import WalkPlanner

S = SwingParams()
START = np.array([0.0, -0.05, 0.0])
TARGET = np.array([0.12, -0.07, 0.4])
GRID = np.linspace(0.0, 1.0, 301)


def poses(traj: SwingTrajectory, grid=GRID) -> np.ndarray:
    return np.array([traj.pose(s) for s in grid])


def test_end_poses_exact_and_peak():
    """Starts at lift-off and ends at touchdown exactly; peak = step height; yaw follows."""
    tr = SwingTrajectory(START, TARGET, SwingShape(S))
    p = poses(tr, np.linspace(0, 1, 3001))
    print(f"start {p[0]}, end {p[-1]}, peak {p[:, 2].max():.6f} (step_height {S.step_height})")
    assert np.array_equal(p[0], [*START[:2], 0.0, 0.0, 0.0, START[2]])
    assert np.allclose(p[-1], [*TARGET[:2], 0.0, 0.0, 0.0, TARGET[2]], atol=1e-15)
    assert p[:, 2].max() == pytest.approx(S.step_height, abs=1e-6)
    assert p[:, 2].min() >= 0.0
    # yaw moves with the horizontal progress
    u = (p[:, 0] - START[0]) / (TARGET[0] - START[0])
    assert np.allclose((p[:, 5] - START[2]) / (TARGET[2] - START[2]), u, atol=1e-12)


def test_smooth_and_late_descent():
    """Finite differences bounded; below half height on the way down < 5 % horizontal."""
    tr = SwingTrajectory(START, TARGET, SwingShape(S))
    p = poses(tr)
    d = np.abs(np.diff(p[:, :3], axis=0)) * (len(GRID) - 1)  # d/ds
    dd = np.abs(np.diff(p[:, :3], n=2, axis=0)) * (len(GRID) - 1) ** 2
    span = np.abs(TARGET[:2] - START[:2]).max()
    print(f"max |dp/ds| {d.max(axis=0)}, max |d²p/ds²| {dd.max(axis=0)}")
    # a degree-3 spline with n control points: |p'| <= degree * (n - degree) * max Δctrl
    n = len(S.control_progress)
    lim_xy = S.degree * (n - S.degree) * span * np.abs(np.diff(S.control_progress)).max()
    raw_peak = SwingShape(S)._h_max  # the height profile is divided by its raw peak
    lim_z = S.degree * (n - S.degree) * np.abs(np.diff(S.control_height)).max()
    lim_z *= S.step_height / raw_peak
    assert d[:, :2].max() <= lim_xy * (1 + 1e-6)
    assert d[:, 2].max() <= lim_z * (1 + 1e-6)
    i_peak = int(np.argmax(p[:, 2]))
    down = np.nonzero((np.arange(len(GRID)) > i_peak) & (p[:, 2] < 0.5 * S.step_height))[0]
    total = np.linalg.norm(TARGET[:2] - START[:2])
    late = np.linalg.norm(p[-1, :2] - p[down[0], :2]) / total
    print(f"horizontal motion during the last half of the descent: {late * 100:.3f} %")
    assert late < 0.05


def test_retarget_continuous():
    """A target moved mid-swing: pose continuous at the change, ends at the new target."""
    tr = SwingTrajectory(START, TARGET, SwingShape(S))
    ref = SwingTrajectory(START, TARGET, SwingShape(S))
    s_c = 0.4
    new = TARGET + np.array([0.03, -0.02, 0.1])
    before = tr.pose(s_c)
    tr.retarget(s_c, new)
    after = tr.pose(s_c)
    p = poses(tr)
    jumps = np.abs(np.diff(p[:, :3], axis=0)).max()
    ref_jumps = np.abs(np.diff(poses(ref)[:, :3], axis=0)).max()
    print(
        f"jump at retarget {np.abs(after - before).max():.1e}; max step {jumps:.4f} "
        f"(unmodified {ref_jumps:.4f}); end {p[-1]}"
    )
    assert np.abs(after - before).max() < 1e-15
    assert np.allclose(p[-1], [*new[:2], 0.0, 0.0, 0.0, new[2]], atol=1e-12)
    assert jumps < 2.5 * ref_jumps
    assert np.allclose(p[GRID <= s_c], poses(ref)[GRID <= s_c])


def test_retarget_after_horizontal_motion_done():
    """Late change (progress done): time smoothstep, still continuous and exact at the end."""
    tr = SwingTrajectory(START, TARGET, SwingShape(S))
    s_c = 0.9
    before = tr.pose(s_c)
    tr.retarget(s_c, TARGET + np.array([0.01, 0.0, 0.0]))
    assert np.abs(tr.pose(s_c) - before).max() < 1e-15
    assert tr.pose(1.0)[0] == pytest.approx(TARGET[0] + 0.01, abs=1e-15)


def test_planner_feet_continuous_with_modification():
    """WalkPlanner: stance foot fixed, both feet on the ground in DS, swing continuous even
    when the swing target is modified mid-swing."""

    def run(modify: bool):
        wp = WalkPlanner()
        feet, phases, modified = [], [], False
        for k in range(260):
            out = wp.tick(k, (0.1, 0.0, 0.0))
            feet.append(np.stack([out.left_foot, out.right_foot]))
            phases.append(out.phase)
            seg = out.plan.segment_at(k + 1)
            s = out.swing_phase
            if modify and not modified and s is not None and s > 0.5 and k > 100:
                t0 = wp.apply_modification(0, np.array([0.02, -0.01]))
                print(f"modified the current swing target at k={k}, t0={t0}")
                assert t0 == seg.k_end - k
                modified = True
        assert modified == modify
        return np.array(feet), np.array(phases)

    feet, phases = run(True)
    ref_feet, _ = run(False)
    ds = phases == SupportPhase.DOUBLE
    assert np.all(feet[ds][:, :, 2] == 0.0)
    jump = np.abs(np.diff(feet[:, :, :3], axis=0)).max()
    ref_jump = np.abs(np.diff(ref_feet[:, :, :3], axis=0)).max()
    print(
        f"max per-sample foot motion {jump * 1e3:.2f} mm (unmodified {ref_jump * 1e3:.2f} mm), "
        f"peak z {feet[:, :, 2].max():.4f}"
    )
    assert jump < 2.0 * ref_jump
    assert feet[:, :, 2].max() == pytest.approx(S.step_height, abs=2e-4)
    assert np.abs(feet[-1] - ref_feet[-1]).max() > 0.019  # the modification persisted
    # the stance foot never moves during its single support
    for side, ph in ((0, SupportPhase.LEFT), (1, SupportPhase.RIGHT)):
        idx = np.nonzero(phases == ph)[0]
        runs = np.split(idx, np.nonzero(np.diff(idx) > 1)[0] + 1)
        for r in runs:
            assert np.ptp(feet[r, side, :], axis=0).max() == 0.0


def test_params():
    with pytest.raises(ParameterError, match="control_height"):
        SwingParams(control_height=(0.0, 1.0, 0.0))
    with pytest.raises(ParameterError, match="non-decreasing"):
        SwingParams(
            control_progress=(0.0, 0.5, 0.4, 1.0, 1.0), control_height=(0.0, 1.0, 1.0, 0.5, 0.0)
        )
    with pytest.raises(ParameterError, match="step_height"):
        SwingParams(step_height=float("nan"))
    assert load_swing_params() == S
