"""The catching step (walk_control.core.catch_step): when it re-times which step, and how."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from walk_control.core.catch_step import (
    CatchStepParams,
    Retime,
    decide_catch,
    load_catch_step_params,
    planned_forward_step,
    trigger_threshold,
)
from walk_control.core.foot_timeline import FootTimeline
from walk_control.core.gait import Side
from walk_control.core.params import ParameterError
from walk_control.core.preview_control import design, load_controller_params
from walk_control.core.stages import PatternStage, SwingLegStage, WalkParams, load_walk_params

DT = 0.01
ON = CatchStepParams(
    enabled=True,
    threshold=0.03,
    single_support=0.18,
    double_support=0.08,
    orientation_yields=True,
)
BACK = np.array([-0.05, 0.0])  # a capture point 5 cm behind the model's


def _walk(n: int, v: float = 0.1) -> tuple[PatternStage, FootTimeline]:
    ps = PatternStage(load_walk_params())
    for k in range(n):
        _, tl = ps.tick(k, (v, 0.0, 0.0))
    return ps, tl


def _in_swing(tl: FootTimeline, k: int) -> bool:
    return (tl.swing(Side.LEFT, k + 1) or tl.swing(Side.RIGHT, k + 1)) is not None


def test_params_validation_and_file() -> None:
    assert load_catch_step_params() == CatchStepParams(**vars(load_catch_step_params()))
    for bad in (
        {"threshold": 0.0},
        {"threshold": float("nan")},
        {"single_support": 0.01},
        {"double_support": -0.01},
        {"enabled": 1},
        {"sector": 0.0},
        {"sector": 3.2},
        {"follow_up": -0.1},
        {"step_knee": 0.0},
        {"step_slope": -1.0},
        {"step_slope": float("inf")},
        {"threshold": True},
    ):
        with pytest.raises(ParameterError, match="catch_step"):
            CatchStepParams(**bad)


def test_a_late_push_re_times_the_step_after_the_swinging_foot() -> None:
    """While a foot swings, a capture-point error above the threshold shortens the *next*
    step's single support to 18 samples, its double support to at most 8 after the swinging
    foot's touchdown; below the threshold, off, or standing: nothing."""
    ps, tl = _walk(400)
    k = next(k for k in range(399, 440) if _in_swing(tl.at(k), k))
    tl = tl.at(k)
    sw = tl.swing(Side.LEFT, k + 1) or tl.swing(Side.RIGHT, k + 1)
    lo, td, _ = next(f for f in tl.future_keyframes(k + 1) if f[0].k > k + 2)
    r = decide_catch(ON, k, tl, BACK, DT)
    assert r == Retime(
        td.side, td.k, min(lo.k, sw.touchdown.k + 8), min(lo.k, sw.touchdown.k + 8) + 18
    )
    assert td.side is sw.side.other and td.k - lo.k == 30
    assert decide_catch(ON, k, tl, np.array([-0.02, 0.02]), DT) is None  # |ξ_δ| 2.8 cm
    assert decide_catch(CatchStepParams(enabled=False), k, tl, BACK, DT) is None
    # applied, the same step is not re-timed again
    ps.retime(*r)
    _, tl2 = ps.tick(k + 1, (0.1, 0.0, 0.0))
    assert decide_catch(ON, k + 1, tl2, BACK, DT) is None
    _, stand = _walk(5)
    assert decide_catch(ON, 4, stand, BACK, DT) is None


def test_double_support_trigger_and_only_in_swing() -> None:
    _, tl = _walk(400)
    k = next(k for k in range(399, 440) if not _in_swing(tl.at(k), k))
    tl = tl.at(k)
    _, td, _ = next(f for f in tl.future_keyframes(k + 1) if f[0].k > k + 2)
    r = decide_catch(ON, k, tl, BACK, DT)
    assert r is not None and (r.side, r.touchdown_k, r.new_touchdown_k - r.liftoff_k) == (
        td.side,
        td.k,
        18,
    )
    only = CatchStepParams(**{**vars(ON), "only_in_swing": True})
    assert decide_catch(only, k, tl, BACK, DT) is None


def test_swing_leg_stage_retimes_and_the_orientation_controller_yields() -> None:
    """Through the stage: the decision comes with the modification output, moves ``s_i``
    and marks the catching foot so that phase 1 of 5.5 leaves it alone."""
    params = load_walk_params()
    params = WalkParams(**{**vars(params), "catch": ON})
    stage = SwingLegStage(params, design(load_controller_params()).G_e)
    ps, tl = _walk(400)
    k = next(k for k in range(399, 440) if _in_swing(tl.at(k), k))
    stage.tipping.c = BACK.copy()  # the observer's estimate after a push
    out = stage.step(k, tl.at(k), np.zeros((3, 2)), (0.0, -0.2), imu_com=None, model_com=None)
    assert out.retime is None  # no model CoM: no decision this tick (tipping rule)
    out = stage.step(
        k, tl.at(k), np.zeros((3, 2)), (0.0, -0.2), imu_com=np.zeros(2), model_com=np.zeros(2)
    )
    assert out.retime is not None and stage.retimes == 1
    assert (out.retime.side, out.retime.new_touchdown_k) in stage._catching
    ps.retime(*out.retime)
    # in the catching swing the measured tilt is not applied to the swing foot
    _, tl = ps.tick(k + 1, (0.1, 0.0, 0.0))
    kk = out.retime.liftoff_k + 10
    for j in range(k + 1, kk):
        _, tl = ps.tick(j, (0.1, 0.0, 0.0))
    left, right, _ = stage.feet(kk, tl, (0.0, -0.2))
    swing = left if out.retime.side is Side.LEFT else right
    assert tl.swing(out.retime.side, kk + 1) is not None
    assert abs(swing[4]) < 0.05  # not turned by the measured 0.2 rad pitch
    stage2 = SwingLegStage(  # the shipped rule: phase 1 as for every swing
        WalkParams(**{**vars(params), "catch": CatchStepParams()}),
        design(load_controller_params()).G_e,
    )
    left2, right2, _ = stage2.feet(kk, tl, (0.0, -0.2))
    swing2 = left2 if out.retime.side is Side.LEFT else right2
    assert abs(swing2[4]) > 0.15  # without the rule phase 1 turns it


def test_sector_triggers_only_on_a_deviation_towards_the_back() -> None:
    """``sector``: the deviation's direction in the robot frame must lie within that angle of
    straight back; ``pi`` (the default) takes any direction."""
    _, tl = _walk(400)
    k = next(k for k in range(399, 440) if _in_swing(tl.at(k), k))
    tl = tl.at(k)
    back = CatchStepParams(**{**vars(ON), "sector": np.pi / 2})
    assert decide_catch(back, k, tl, BACK, DT) is not None
    assert decide_catch(back, k, tl, np.array([-0.03, -0.03]), DT) is not None  # 135 deg off
    assert decide_catch(back, k, tl, np.array([0.05, 0.0]), DT) is None  # forward
    assert decide_catch(back, k, tl, np.array([0.0, -0.05]), DT) is not None  # right: 90 deg
    narrow = CatchStepParams(**{**vars(ON), "sector": np.pi / 4 - 0.01})
    assert decide_catch(narrow, k, tl, np.array([-0.03, 0.03]), DT) is None
    assert decide_catch(ON, k, tl, np.array([0.05, 0.0]), DT) is not None  # any direction
    # a catch triggered at most follow_up (0.3 s) ago: the next one follows any direction
    fwd = np.array([0.05, 0.0])
    assert decide_catch(back, k, tl, fwd, DT, last_trigger_k=k - 30) is not None
    assert decide_catch(back, k, tl, fwd, DT, last_trigger_k=k - 31) is None


def test_the_mpc_gets_the_catching_step_too() -> None:
    """With a controller that has footstep variables (the MPC: ``controller_adapts``) and
    ``for_mpc`` the swing leg re-times as for preview control; not with step modification off
    (the MPC's arm without footstep adaptation), not with ``for_mpc`` off (shipped)."""
    mpc_on = CatchStepParams(**{**vars(ON), "for_mpc": True})
    params = WalkParams(**{**vars(load_walk_params()), "catch": mpc_on})
    _, tl = _walk(400)
    k = next(k for k in range(399, 440) if _in_swing(tl.at(k), k))
    outs = []
    for enabled in (True, False):
        p = WalkParams(
            **{**vars(params), "modification": replace(params.modification, enabled=enabled)}
        )
        stage = SwingLegStage(p, design(load_controller_params()).G_e)
        stage.tipping.c = BACK.copy()
        outs.append(
            stage.step(
                k,
                tl.at(k),
                np.zeros((3, 2)),
                None,
                None,
                True,
                imu_com=np.zeros(2),
                model_com=np.zeros(2),
            )
        )
    assert outs[0].retime == decide_catch(ON, k, tl.at(k), BACK, DT) is not None
    assert outs[1].retime is None
    shipped = SwingLegStage(  # for_mpc off (shipped): preview only
        WalkParams(**{**vars(params), "catch": ON}), design(load_controller_params()).G_e
    )
    shipped.tipping.c = BACK.copy()
    out = shipped.step(
        k, tl.at(k), np.zeros((3, 2)), None, None, True, imu_com=np.zeros(2), model_com=np.zeros(2)
    )
    assert out.retime is None


def test_the_threshold_follows_the_planned_forward_step() -> None:
    """``step_slope``: the threshold rises with the plan's forward step above ``step_knee``
    (the command's step: the horizon's last footstep, not moved by Fig. 5.5 relative to the
    one before it); at 0.1 m/s (0.038 m steps) it is ``threshold``; slope 0: every speed."""
    rising = CatchStepParams(**{**vars(ON), "step_knee": 0.04, "step_slope": 2.0})
    ps, tl = _walk(400)
    k = next(k for k in range(399, 440) if _in_swing(tl.at(k), k))
    tl = tl.at(k)
    assert planned_forward_step(tl, k + 1) == pytest.approx(0.1 * 0.38, abs=1e-9)
    assert trigger_threshold(rising, tl, k + 1) == 0.03
    assert decide_catch(rising, k, tl, BACK, DT) == decide_catch(ON, k, tl, BACK, DT)
    # a modification of the next footstep moves the later ones with it: same threshold
    _, td, _ = tl.future_keyframes(k + 1)[0]
    ps.apply_modification(td.side, td.k, (td.x + 0.03, td.y))
    _, tl_mod = ps.tick(k + 1, (0.1, 0.0, 0.0))
    assert planned_forward_step(tl_mod, k + 2) == pytest.approx(0.038, abs=1e-9)
    _, fast = _walk(600, v=0.2)
    k = next(k for k in range(599, 640) if _in_swing(fast.at(k), k))
    fast = fast.at(k)
    step = planned_forward_step(fast, k + 1)
    assert step == pytest.approx(0.2 * 0.38, abs=1e-9)
    assert trigger_threshold(rising, fast, k + 1) == pytest.approx(0.03 + 2.0 * (step - 0.04))
    assert trigger_threshold(ON, fast, k + 1) == 0.03  # slope 0 (the dataclass default)
    dev = np.array([-0.08, 0.0])  # above 0.03, below 0.102
    assert decide_catch(ON, k, fast, dev, DT) is not None
    assert decide_catch(rising, k, fast, dev, DT) is None
    assert decide_catch(rising, k, fast, np.array([-0.11, 0.0]), DT) is not None
