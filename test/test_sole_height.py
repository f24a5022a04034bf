"""The soles' height difference from the torso roll over the gait cycle (core/sole_height.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from walk_control.core.params import ParameterError
from walk_control.core.sole_height import SoleHeightEstimator, SoleHeightParams
from walk_control.core.stages import SwingLegStage, WalkParams


def _soles(yaw: float = 0.0, width: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Left and right sole (6-D) ``width`` apart across the heading ``yaw``."""
    n = np.array([-math.sin(yaw), math.cos(yaw)])
    left = np.array([*(0.5 * width * n), 0.0, 0.0, 0.0, yaw])
    right = np.array([*(-0.5 * width * n), 0.0, 0.0, 0.0, yaw])
    return left, right


def test_integrates_the_roll() -> None:
    """Δh grows by gain · w · sin(roll) per tick, whatever the heading; no IMU and a fall-sized
    roll leave it."""
    p = SoleHeightParams(enabled=True, gain=0.05, window=1)
    for yaw in (0.0, 1.0, -2.5):
        est = SoleHeightEstimator(p)
        left, right = _soles(yaw)
        for _ in range(10):
            est.update(0.05, left, right)
        assert est.offset == pytest.approx(10 * 0.05 * 0.1 * math.sin(0.05), rel=1e-9)
        before = est.offset
        est.update(None, left, right)  # no IMU this tick
        est.update(0.5, left, right)  # beyond max_roll: a fall
        assert est.offset == before and est.rejected == 1


def test_off_and_clipped() -> None:
    left, right = _soles()
    off = SoleHeightEstimator(SoleHeightParams(enabled=False))
    off.update(0.1, left, right)
    assert off.offset == 0.0
    est = SoleHeightEstimator(SoleHeightParams(gain=1.0, max_offset=0.01, window=1))
    for _ in range(100):
        est.update(-0.3, left, right)
    assert est.offset == -0.01


def test_apply_moves_the_soles_apart_in_z() -> None:
    est = SoleHeightEstimator(SoleHeightParams(deadband=0.0))
    left, right = _soles()
    assert est.apply(left, right)[0] is left  # nothing estimated: unchanged
    est.offset = 0.01
    lz, rz = (a[2] for a in est.apply(left, right))
    assert (lz, rz) == (pytest.approx(0.005), pytest.approx(-0.005))
    assert left[2] == 0.0 and right[2] == 0.0  # copies


def test_bad_params() -> None:
    for kw, name in (
        ({"gain": -0.1}, "gain"),
        ({"gain": 2.0}, "gain"),
        ({"max_offset": 0.0}, "max_offset"),
        ({"max_roll": -1.0}, "max_roll"),
        ({"enabled": 1}, "enabled"),
        ({"window": 0}, "window"),
        ({"window": 7.5}, "window"),
        ({"window": True}, "window"),
        ({"deadband": -0.001}, "deadband"),
        ({"deadband": 0.03}, "deadband"),
        ({"hold_time": -1.0}, "hold_time"),
    ):
        with pytest.raises(ParameterError, match=f"sole_height.{name}"):
            SoleHeightParams(**kw)


def test_swing_leg_stage_applies_the_estimate() -> None:
    """The stage's feet carry the estimate (both arms of the offset), fed by ``imu_roll``; off
    the feet are the plan's."""
    from walk_control.core.stages import PatternStage

    params = WalkParams(sole_height=SoleHeightParams(enabled=False))
    pattern = PatternStage(params)
    _, timeline = pattern.tick(0, (0.0, 0.0, 0.0))
    plain = SwingLegStage(params).step(0, timeline, None, None, imu_roll=0.1)
    on = WalkParams(sole_height=SoleHeightParams(gain=0.05, window=1, deadband=0.0))
    stage = SwingLegStage(on)
    out = stage.step(0, timeline, None, None, imu_roll=0.1)
    assert stage.sole_height.offset > 0.0
    h = stage.sole_height.offset
    assert out.left[2] == pytest.approx(plain.left[2] + 0.5 * h)
    assert out.right[2] == pytest.approx(plain.right[2] - 0.5 * h)


def test_the_cycle_mean_is_integrated() -> None:
    """With ``window`` N the increment is gain · mean of the last N samples of w · sin(roll),
    nothing before N samples: a roll that alternates within the cycle (the steps' sway)
    leaves Δh where it was, a constant lean moves it at the per-tick rate."""
    left, right = _soles()
    est = SoleHeightEstimator(SoleHeightParams(gain=0.05, window=4))
    for _ in range(3):
        est.update(0.05, left, right)
        assert est.offset == 0.0
    est.update(0.05, left, right)
    step = 0.05 * 0.1 * math.sin(0.05)
    assert est.offset == pytest.approx(step, rel=1e-9)
    sway = SoleHeightEstimator(SoleHeightParams(gain=0.05, window=4))
    for i in range(40):
        sway.update(0.05 if i % 4 < 2 else -0.05, left, right)
    assert abs(sway.offset) < 1e-15
    est.reset()
    est.update(0.05, left, right)
    assert est.offset == 0.0  # the cycle starts again


def test_shipped_config_has_it_on() -> None:
    """config/walk.yaml ships the estimate on, with the dataclass's values."""
    from walk_control.core.sole_height import load_sole_height_params

    assert load_sole_height_params() == SoleHeightParams()
    assert SoleHeightParams().enabled


def test_holds_after_a_rejection() -> None:
    """Within ``hold_time`` of a step modification or catching step Δh stays and the cycle
    starts again (a push's recovery rolls the torso); after it, it integrates again."""
    left, right = _soles()
    est = SoleHeightEstimator(SoleHeightParams(gain=0.05, window=2, hold_time=0.5))
    for _ in range(3):
        est.update(0.05, left, right)
    h = est.offset
    assert h > 0.0
    est.update(0.3, left, right, since_rejection=0.0)
    est.update(0.3, left, right, since_rejection=0.5)
    assert est.offset == h and est.held == 2
    est.update(0.05, left, right, since_rejection=0.51)
    assert est.offset == h  # the window refills first
    est.update(0.05, left, right, since_rejection=0.52)
    assert est.offset == pytest.approx(h + 0.05 * 0.1 * math.sin(0.05), rel=1e-9)


def test_stage_holds_after_its_modification() -> None:
    """The stage hands the time since its last modification / catching step to the estimate."""
    from walk_control.core.stages import PatternStage

    params = WalkParams(
        sole_height=SoleHeightParams(gain=0.05, window=1, hold_time=0.05, deadband=0.0)
    )
    _, timeline = PatternStage(params).tick(0, (0.0, 0.0, 0.0))
    stage = SwingLegStage(params)
    stage._last_rejection_k = 0  # as step() records a modification at tick 0
    stage.feet(3, timeline, None, imu_roll=0.1)
    assert stage.sole_height.offset == 0.0 and stage.sole_height.held == 1
    stage.feet(6, timeline, None, imu_roll=0.1)
    assert stage.sole_height.offset > 0.0


def test_deadband() -> None:
    """Up to ``deadband`` nothing is applied, beyond it the excess (either sign)."""
    est = SoleHeightEstimator(SoleHeightParams(deadband=0.002))
    left, right = _soles()
    for h, applied in ((0.0015, 0.0), (-0.002, 0.0), (0.012, 0.010), (-0.005, -0.003)):
        est.offset = h
        assert est.applied == pytest.approx(applied, abs=1e-15)
        lz, rz = (a[2] for a in est.apply(left, right))
        assert (lz, rz) == (pytest.approx(0.5 * applied), pytest.approx(-0.5 * applied))


def test_integrates_only_a_mirror_symmetric_walk() -> None:
    """A cycle whose planned soles changed their lateral distance (sideways steps) or had
    different yaws (a turn) is not integrated; a straight one is."""
    p = SoleHeightParams(gain=0.05, window=3, max_width_change=0.005, max_yaw_difference=0.02)
    left, right = _soles()
    wide = _soles(width=0.13)
    sideways = SoleHeightEstimator(p)
    for i in range(12):
        sideways.update(0.05, *(wide if i % 4 < 2 else (left, right)))
    assert sideways.offset == 0.0 and sideways.held > 0
    turning = SoleHeightEstimator(p)
    right_turned = right.copy()
    right_turned[5] = 0.1
    for _ in range(12):
        turning.update(0.05, left, right_turned)
    assert turning.offset == 0.0
    straight = SoleHeightEstimator(p)
    for _ in range(12):
        straight.update(0.05, left, right)
    assert straight.offset == pytest.approx(10 * 0.05 * 0.1 * math.sin(0.05), rel=1e-9)
