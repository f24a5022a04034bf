"""FootTimeline (the plan on /walk/footsteps): built from a Plan and rebuilt from message rows
it gives exactly the phases, stance sides, planned foot poses and step-modification
candidates that the Plan's segments give (the reference below reads the segments directly)."""

from __future__ import annotations

import numpy as np
import pytest

from walk_control.core.foot_timeline import FootTimeline, Keyframe, Mark, TimelineError
from walk_control.core.gait import Plan, Segment, SegmentKind, Side, SupportPhase
from walk_control.core.stages import load_walk_params
from walk_control.core.swing_trajectory import SwingTrajectory
from walk_control.core.walk_planner import WalkPlanner

PARAMS = load_walk_params()


def _forward(k: int) -> tuple[float, float, float]:
    return (0.0, 0.0, 0.0) if k < 10 or k > 450 else (0.1, 0.0, 0.0)


def _sideways(k: int) -> tuple[float, float, float]:
    return (0.0, 0.0, 0.0) if k < 10 or k > 450 else (0.0, -0.05, 0.0)


def _turning(k: int) -> tuple[float, float, float]:
    return (0.0, 0.0, 0.0) if k < 10 or k > 450 else (0.05, 0.02, 0.4)


def _stop_and_go(k: int) -> tuple[float, float, float]:
    # start, stop, restart before the feet are at rest, accelerate, stop again
    if k < 5 or 260 <= k < 300 or k > 520:
        return (0.0, 0.0, 0.0)
    return (0.12, 0.0, -0.3) if k > 400 else (0.08, 0.03, 0.0)


PROFILES = {"forward": _forward, "sideways": _sideways, "turning": _turning, "stop": _stop_and_go}


def _ground(f) -> np.ndarray:
    return np.array([f.x, f.y, 0.0, 0.0, 0.0, f.yaw])


def _plan_support_side(seg: Segment, kk: int) -> Side:
    """The stance foot from a segment: SS its stance; DS after a step the foot of the last
    phase; START's weight shift the first stance foot; STAND the left foot (convention)."""
    if seg.stance is not None and kk >= seg.k_ss:
        return seg.stance.side
    if seg.kind in (SegmentKind.STEP, SegmentKind.STOP) and seg.landed is not None:
        return seg.landed.side.other
    if seg.kind is SegmentKind.START and seg.stance is not None:
        return seg.stance.side
    return Side.LEFT


def _reference(plan: Plan, shape, kk: int):
    """The plan's own answer for sample kk: phase, stance, feet (fresh swing trajectory)."""
    seg = plan.segment_at(kk)
    left, right, s = _ground(seg.left), _ground(seg.right), None
    if seg.phase(kk) is not SupportPhase.DOUBLE and seg.swing_from is not None:
        assert seg.swing_to is not None
        s = (kk - seg.k_ss) / max(seg.k_end - seg.k_ss, 1)
        start = np.array([seg.swing_from.x, seg.swing_from.y, seg.swing_from.yaw])
        target = np.array([seg.swing_to.x, seg.swing_to.y, seg.swing_to.yaw])
        pose = SwingTrajectory(start, target, shape).pose(s)
        if seg.swing_from.side is Side.LEFT:
            left = pose
        else:
            right = pose
    return seg.phase(kk), _plan_support_side(seg, kk), left, right, s


def _plan_candidates(plan: Plan) -> list[tuple]:
    """Footsteps not yet landed from the segments: (side, t0, xy, stance xy, stance yaw,
    in swing)."""
    k = plan.k_now
    out = []
    for seg in plan.segments:
        f = seg.swing_to
        if f is None or seg.stance is None or f.k_land is None or f.k_land <= k:
            continue
        swinging = seg.k_ss <= k < seg.k_end
        out.append(
            (
                int(f.side),
                f.k_land - k,
                (f.x, f.y),
                (seg.stance.x, seg.stance.y),
                seg.stance.yaw,
                swinging,
            )
        )
    return out


def _timeline_feet(tl: FootTimeline, shape, kk: int):
    left, right, sw = tl.feet(kk)
    if sw is not None:
        pose = SwingTrajectory(sw.liftoff.pose, sw.touchdown.pose, shape).pose(sw.s)
        if sw.side is Side.LEFT:
            left = pose
        else:
            right = pose
    return left, right, None if sw is None else sw.s


@pytest.mark.parametrize("name, commit", [(n, None) for n in PROFILES] + [("stop", 0)])
def test_round_trip_matches_the_plan(name: str, commit: int | None) -> None:
    """Every 3rd tick, every sample of the N+1 horizon: phase, stance side, both feet (and
    the swing phase) from the rebuilt timeline equal the plan's exactly (also with
    commit_samples=0: a START that begins at the command's sample)."""
    from dataclasses import replace

    profile = PROFILES[name]
    params = PARAMS
    if commit is not None:
        params = replace(PARAMS, pattern=replace(PARAMS.pattern, commit_samples=commit))
    wp = WalkPlanner(params)
    n = PARAMS.preview_samples
    checked = mismatches = 0
    worst = 0.0
    kinds = set()
    for k in range(0, 720):
        out = wp.tick(k, profile(k))
        if k % 3:
            continue
        tl = FootTimeline.from_rows(FootTimeline.from_plan(out.plan).rows(), k_now=k)
        for kk in range(k, k + n + 1):
            phase, side, left, right, s = _reference(out.plan, wp.swing.shape, kk)
            kinds.add(out.plan.segment_at(kk).kind.value)
            tleft, tright, ts = _timeline_feet(tl, wp.swing.shape, kk)
            err = max(np.abs(tleft - left).max(), np.abs(tright - right).max())
            worst = max(worst, err)
            checked += 1
            same_s = (s is None and ts is None) or (s is not None and ts == s)
            if tl.phase(kk) != phase or tl.support_side(kk) != side or err > 0 or not same_s:
                mismatches += 1
    print(
        f"{name} (commit {commit}): {checked} samples checked, {mismatches} mismatches, "
        f"worst pose {worst:.1e}"
    )
    print(f"  segment kinds seen: {sorted(kinds)}")
    assert mismatches == 0 and worst == 0.0
    assert {"step", "stand"} <= kinds
    if name == "stop":
        assert {"start", "stop"} <= kinds


def test_walking_in_place_swings_with_equal_poses() -> None:
    """Stepping in place (walk=True at zero speed, 6.5): lift-off and touchdown poses are
    equal, the foot still swings between them (pairs, not pose differences)."""
    wp = WalkPlanner(PARAMS)
    swings = 0
    for k in range(400):
        out = wp.tick(k, (0.0, 0.0, 0.0), walk=True)
    tl = FootTimeline.from_rows(FootTimeline.from_plan(out.plan).rows(), k_now=k)
    for kk in range(k, k + 101):
        phase, side, left, right, _s = _reference(out.plan, wp.swing.shape, kk)
        tleft, tright, ts = _timeline_feet(tl, wp.swing.shape, kk)
        assert tl.phase(kk) == phase and tl.support_side(kk) == side
        assert np.array_equal(tleft, left) and np.array_equal(tright, right)
        swings += ts is not None
    lift = [kf for kf in tl.keyframes(Side.LEFT)[1:]]
    print(f"in place: {swings} swing samples in the horizon; left keyframes {lift}")
    assert swings > 50
    assert np.allclose(lift[0].pose, lift[1].pose)


def test_future_steps_are_the_plans_candidates() -> None:
    """future_steps(k) gives the plan's future touchdowns, stance feet and t0."""
    wp = WalkPlanner(PARAMS)
    compared = 0
    for k in range(600):
        out = wp.tick(k, _turning(k))
        if k % 7:
            continue
        tl = FootTimeline.from_plan(out.plan)
        fut = tl.future_steps(k)
        cands = _plan_candidates(out.plan)
        assert len(fut) == len(cands)
        for f, (side, t0, xy, stance_xy, stance_yaw, in_swing) in zip(fut, cands, strict=True):
            assert int(f.side) == side and f.k_touchdown - k == t0
            assert (f.pose[0], f.pose[1]) == xy
            assert (f.stance[0], f.stance[1]) == stance_xy and f.stance[2] == stance_yaw
            swinging = f.k_liftoff <= k < f.k_touchdown
            assert swinging == in_swing
            compared += 1
    print(f"{compared} future footsteps compared with the plan's segments")
    assert compared > 100


def test_rows_sorted_and_marks() -> None:
    """Rows are sorted by time; the first row of each foot is at or before now; marks."""
    wp = WalkPlanner(PARAMS)
    for k in range(30):
        out = wp.tick(k, (0.1, 0.0, 0.0))
    tl = FootTimeline.from_plan(out.plan)
    rows = tl.rows()
    ks = [r[1] for r in rows]
    print(rows[:6], tl.marks, tl.end)
    assert ks == sorted(ks)
    assert all(tl.keyframes(s)[0].k <= k for s in Side)
    assert [m for _, m in tl.marks][:2] == [Mark.STAND, Mark.START]
    assert tl.end >= k + PARAMS.preview_samples


def test_invalid_timelines_are_refused() -> None:
    """Missing foot, both feet in the air, non-increasing times, NaN → TimelineError."""
    L, R = Side.LEFT, Side.RIGHT
    good = [Keyframe(0, L, 0, 0.05, 0), Keyframe(0, R, 0, -0.05, 0)]
    FootTimeline(good)
    cases = {
        "no right foot": [Keyframe(0, L, 0, 0.05, 0)],
        "flight": [
            *good,
            Keyframe(5, L, 0, 0.05, 0),
            Keyframe(20, L, 0.1, 0.05, 0),
            Keyframe(10, R, 0, -0.05, 0),
            Keyframe(30, R, 0.1, -0.05, 0),
        ],
        "same time": [*good, Keyframe(0, L, 0, 0.05, 0)],
        "nan": [Keyframe(0, L, float("nan"), 0.05, 0), Keyframe(0, R, 0, -0.05, 0)],
    }
    for why, keys in cases.items():
        with pytest.raises(TimelineError) as err:
            FootTimeline(keys)
        print(why, "->", err.value)
    with pytest.raises(TimelineError):
        FootTimeline.from_rows([(None, 3, 0.0, 0.0, 0.0, None)])
