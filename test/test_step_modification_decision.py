"""Step-modification decision (Fig. 5.5): skip on |s_i + m_i| > p_max_m, give up after i_max,
accumulation, feasibility (no crossing), swing deadline, and the planner integration."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from walk_control.core.params import ParameterError
from walk_control.core.stages import WalkParams
from walk_control.core.step_modification import (
    Candidate,
    StepModificationParams,
    StepModifier,
    load_step_modification_params,
)
from walk_control.core.walk_planner import WalkPlanner
from walk_control.core.zmp_reference import ZmpReference

N = 100
# synthetic G_e table (rows t0 = 2..N+1): later t0 → larger gain (smaller preview-gain sum)
G = np.array([[1.0, 0.1, 0.0]]) * (1.0 + 0.02 * np.arange(2, N + 2))[:, None]


#: Fig. 5.5 exactly (no deadband, every t0 of the table): the logic under test here.
FIG55 = StepModificationParams(min_norm=0.0, max_t0=0)


def cand(step, t0, xy=(0.05, 0.05), prev=(0.0, -0.05), side=1, acc=(0.0, 0.0), swing=None):
    return Candidate(
        step=step,
        footstep_index=10 + step,
        side=side,
        xy=xy,
        previous_xy=prev,
        previous_yaw=0.0,
        t0=t0,
        accumulated=acc,
        in_swing_remaining=swing,
    )


def err(cx=0.0, cy=0.0):
    e = np.zeros((3, 2))
    e[0] = (cx, cy)
    return e


def test_gain_and_first_candidate():
    """m_i = G_{e,t0} e per axis for the first acceptable candidate."""
    adj = StepModifier(FIG55)
    e = err(0.01, -0.005)
    e[1] = (0.02, 0.0)
    mod = adj.decide(e, G, [cand(0, 20), cand(1, 58)])
    expect = np.array([G[18] @ e[:, 0], G[18] @ e[:, 1]])
    print(f"m = {mod.offset}, expected {expect}")
    assert mod.step == 0 and mod.t0 == 20
    assert np.allclose(mod.offset, expect, atol=1e-15)


def test_p_max_skip_and_give_up():
    """|s_i + m_i| > p_max_m skips step i; after i_max candidates: None."""
    p = StepModificationParams(p_max_m=0.05, i_max=2, min_norm=0.0, max_t0=0)
    adj = StepModifier(p)
    e = err(0.01)
    full = cand(0, 20, acc=(0.045, 0.0))  # 0.045 + m (≈ 0.014) > 0.05
    mod = adj.decide(e, G, [full, cand(1, 58)])
    print(f"skip: chose step {mod.step}, rejections {adj.last_rejections}")
    assert mod.step == 1 and "p_max_m" in adj.last_rejections[0].reason
    mod = adj.decide(e, G, [full, cand(1, 58, acc=(0.04, 0.0)), cand(2, 96)])
    print(f"give up after i_max=2: {mod}, {[r.reason for r in adj.last_rejections]}")
    assert mod is None and len(adj.last_rejections) == 2
    mod = StepModifier(replace(p, i_max=3)).decide(
        e, G, [full, cand(1, 58, acc=(0.04, 0.0)), cand(2, 96)]
    )
    assert mod is not None and mod.step == 2


def test_leg_crossing_and_reach_rejected():
    """A left foot pushed across the right one (or out of reach) is not modified."""
    adj = StepModifier(FIG55)
    e = err(0.0, -0.04)  # m_y = -0.056 at t0=20: left foot to lateral 0.044 < min 0.07
    mod = adj.decide(e, G, [cand(0, 20), cand(1, 58, side=-1, xy=(0.2, -0.05), prev=(0.1, 0.05))])
    print(f"crossing: {[r.reason for r in adj.last_rejections]}, chose {mod}")
    assert "cross" in adj.last_rejections[0].reason
    assert mod is not None and mod.step == 1  # the right foot may move right
    far = adj.decide(err(0.05), G, [cand(0, 20, xy=(0.06, 0.05))])
    assert far is None and "too long" in adj.last_rejections[0].reason


def test_swing_deadline_and_t0_range():
    """The swing foot close to touchdown and t0 outside 2..N+1 are skipped."""
    adj = StepModifier(StepModificationParams(swing_deadline=0.05, min_norm=0.0, max_t0=0))
    mod = adj.decide(err(0.005), G, [cand(0, 4, swing=0.04), cand(1, 42)])
    assert mod.step == 1 and "touchdown" in adj.last_rejections[0].reason
    mod = adj.decide(err(0.005), G, [cand(0, 1), cand(1, N + 2)])
    print([r.reason for r in adj.last_rejections])
    assert mod is None
    assert adj.decide(err(np.nan), G, [cand(0, 20)]) is None


def test_planner_accumulates_and_shifts_reference():
    """WalkPlanner.modify: s_i accumulates over cycles; the reference shifts from k + t0."""
    wp = WalkPlanner(WalkParams(modification=FIG55))
    zr: ZmpReference = wp.stage.zmp
    e = err(0.002, 0.001)
    total = np.zeros(2)
    chosen = None
    for k in range(200):
        out = wp.tick(k, (0.1, 0.0, 0.0))
        if k >= 150:
            before, _ = zr.window(out.plan, k, N)
            mod = wp.modify(e, G)
            assert mod is not None
            chosen = mod.footstep_index if chosen is None else chosen
            if mod.footstep_index == chosen:
                total += mod.offset
            after, _ = zr.window(wp.pattern.plan, k, N)
            d = after - before
            assert np.abs(d[: mod.t0]).max() == 0.0
            assert np.allclose(d[mod.t0 :], mod.offset, atol=1e-12)
            s_i = wp.pattern.modification_of(mod.footstep_index)
            assert np.allclose(mod.accumulated, s_i, atol=1e-15)
    print(f"footstep {chosen}: accumulated s_i {total} = {wp.pattern.modification_of(chosen)}")
    assert np.allclose(total, wp.pattern.modification_of(chosen), atol=1e-12)
    assert np.linalg.norm(total) > 0.01


def test_matches_control_core_table():
    """With the control core's G_e table the offset equals its ``modification(e, t0)``."""
    from walk_control.core.preview_control import ControllerParams, design
    from walk_control.core.step_modification import modification

    d = design(ControllerParams())
    e = err(0.003, -0.002)
    e[1] = (0.01, 0.02)
    mod = StepModifier(FIG55).decide(e, d.G_e, [cand(0, 25)])
    ref = modification(d, e, 25)
    print(f"m = {mod.offset}, control core {ref}")
    assert np.allclose(mod.offset, ref, rtol=1e-12, atol=0)


def test_params():
    with pytest.raises(ParameterError, match="p_max_m"):
        StepModificationParams(p_max_m=float("nan"))
    with pytest.raises(ParameterError, match="i_max"):
        StepModificationParams(i_max=0)
    assert load_step_modification_params() == StepModificationParams()
    with pytest.raises(ValueError, match="shape"):
        StepModifier(FIG55).decide(np.zeros((3, 2)), np.zeros((N, 4)), [])


def test_deadband_and_max_t0():
    """Shipped filters: |m| <= min_norm is left to the controller; t0 > max_t0 is skipped."""
    p = StepModificationParams(min_norm=0.01, max_t0=50)
    adj = StepModifier(p)
    small = adj.decide(err(0.001), G, [cand(0, 20)])
    print("small error (|m| = 1.4 mm): modification", small)
    assert small is None
    big = adj.decide(err(0.01), G, [cand(0, 60), cand(1, 30)])
    print("t0 = 60 skipped, chose step", big.step if big else None, adj.last_rejections)
    assert big is not None and big.step == 1
    assert any("max_t0" in r.reason for r in adj.last_rejections)
