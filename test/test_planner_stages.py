"""PatternStage + SwingLegStage (the graph's split of WalkPlanner): through the timeline's
message rows they reproduce WalkPlanner.tick/modify; the reference of a sample never changes
once it is inside the preview window (except by a step modification)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from walk_control.core.foot_timeline import FootTimeline
from walk_control.core.gait import Side
from walk_control.core.preview_control import design, load_controller_params
from walk_control.core.stages import (
    ModificationRefusedError,
    PatternStage,
    SwingLegStage,
    load_walk_params,
)
from walk_control.core.tipping import TippingParams
from walk_control.core.walk_planner import WalkPlanner

# WalkPlanner.modify takes the observer error e_k: the stage gets it too (tipping off)
PARAMS = replace(load_walk_params(), tipping=TippingParams(enabled=False))
G_E = design(load_controller_params()).G_e
N = PARAMS.preview_samples


def _command(k: int) -> tuple[float, float, float]:
    if k < 20:
        return (0.0, 0.0, 0.0)
    if k < 450:
        return (0.1, 0.0, 0.0)
    if k < 750:
        return (0.05, 0.04, 0.3)
    if k < 950:
        return (0.0, -0.05, -0.4)
    return (0.0, 0.0, 0.0)


def _errors(seed: int) -> dict[int, np.ndarray]:
    rng = np.random.default_rng(seed)
    ticks = (230, 300, 303, 380, 560, 650, 651, 830, 900, 1010)
    return {k: rng.normal(0.0, 0.004, (3, 2)) for k in ticks}


def _through_rows(tl: FootTimeline, k: int) -> FootTimeline:
    return FootTimeline.from_rows(tl.rows(), k_now=k)


def _through_messages(tl: FootTimeline, k: int) -> FootTimeline:
    from walk_control.nodes.wire.footsteps import timeline_from_path, timeline_to_path
    from walk_control.nodes.wire.stamps import sample_time

    return timeline_from_path(timeline_to_path(tl, 0.01, sample_time(k, 0.01)), 0.01)


@pytest.mark.parametrize("transport", [_through_rows, _through_messages])
def test_stages_reproduce_walk_planner(transport) -> None:
    """Scripted commands, synthetic error impulses and torso tilts: windows, both feet, c_z
    and every modification equal WalkPlanner's to 1e-12 (timeline through message rows, or
    through the nav_msgs/Path of /walk/footsteps: yaw via the quaternion)."""
    wp = WalkPlanner(PARAMS)
    ps, sl = PatternStage(PARAMS), SwingLegStage(PARAMS, G_E)
    errors = _errors(1)
    worst = {"zmp_ref": 0.0, "feet": 0.0, "com_height": 0.0, "offset": 0.0}
    mods = []
    for k in range(1200):
        tilt = (0.02 * np.sin(0.05 * k), 0.03 * np.cos(0.031 * k))
        e = errors.get(k, np.zeros((3, 2)))
        out = wp.tick(k, _command(k), torso_tilt=tilt)
        ref, tl = ps.tick(k, _command(k))
        left, right, c_z, mod, _ = sl.step(k, transport(tl, k), e, tilt)
        expected = wp.modify(e, G_E)
        worst["zmp_ref"] = max(worst["zmp_ref"], np.abs(ref - out.zmp_ref).max())
        feet = max(np.abs(left - out.left_foot).max(), np.abs(right - out.right_foot).max())
        worst["feet"] = max(worst["feet"], feet)
        worst["com_height"] = max(worst["com_height"], abs(c_z - out.com_height))
        assert (mod is None) == (expected is None), k
        if mod is not None:
            assert (mod.step, mod.t0) == (expected.step, expected.t0)
            d = np.abs(np.subtract(mod.offset, expected.offset)).max()
            worst["offset"] = max(worst["offset"], d)
            mods.append((k, mod.step, mod.t0, mod.side.name, mod.touchdown_k))
            applied = ps.apply_modification(*mod.target)
            assert np.allclose(applied, expected.offset, atol=1e-15, rtol=0)
    print(f"{transport.__name__}: modifications (k, step, t0, foot, touchdown): {mods}")
    print(f"worst differences: {worst}")
    assert len(mods) >= 5 and any(m[1] > 0 for m in mods)
    assert all(v < 1e-12 for v in worst.values())


def test_apply_modification_refused() -> None:
    """A landed, unknown or non-finite target is refused with a reason; the plan stays."""
    ps = PatternStage(PARAMS)
    for k in range(300):
        _ref, tl = ps.tick(k, (0.1, 0.0, 0.0))
    fut = tl.future_steps(k)
    past = [kf for s in Side for kf in tl.keyframes(s) if kf.kind.value == "touchdown"]
    past = [kf for kf in past if kf.k <= k]
    before = ps.plan
    bad = [(fut[0].side.other, fut[0].k_touchdown, (0.0, 0.0)), (fut[0].side, k + 7, (0, 0))]
    bad.append((fut[0].side, fut[0].k_touchdown, (np.nan, 0.0)))
    if past:
        bad.append((past[-1].side, past[-1].k, (0.0, 0.0)))
    for args in bad:
        with pytest.raises(ModificationRefusedError) as err:
            ps.apply_modification(*args)
        print(args, "->", err.value)
    assert ps.plan is before and ps.modifications_refused == len(bad)
    off = ps.apply_modification(
        fut[1].side, fut[1].k_touchdown, fut[1].pose[:2] + np.array([0.01, 0.0])
    )
    print("applied", off)
    assert np.allclose(off, (0.01, 0.0)) and ps.modifications_applied == 1


def test_swing_stage_without_modification() -> None:
    """step_modification.enabled false: never a modification, feet still planned."""
    off = replace(PARAMS, modification=replace(PARAMS.modification, enabled=False))
    ps, sl = PatternStage(PARAMS), SwingLegStage(off, G_E)
    big = np.full((3, 2), 0.02)
    heights = []
    for k in range(400):
        _, tl = ps.tick(k, (0.1, 0.0, 0.0))
        out = sl.step(k, tl, big, None)
        assert out.modification is None
        heights.append(max(out.left[2], out.right[2]))
    print(f"max swing height {max(heights):.4f} m")
    assert max(heights) == pytest.approx(PARAMS.swing.step_height, abs=1e-6)


def _window_changes(profile, ticks: int, walk=None, first: int = N) -> tuple[float, int]:
    """Largest change of the reference of a sample while it is among the ``first`` samples of
    the window."""
    ps = PatternStage(PARAMS)
    prev = None
    worst, where = 0.0, -1
    for k in range(ticks):
        ref, _ = ps.tick(k, profile(k), walk)
        if prev is not None:
            d = float(np.abs(ref[:first] - prev[1 : first + 1]).max())
            if d > worst:
                worst, where = d, k
        prev = ref
    return worst, where


@pytest.mark.parametrize(
    "name, profile",
    [
        ("start 0 -> 0.1", lambda k: (0.0, 0.0, 0.0) if k < 50 else (0.1, 0.0, 0.0)),
        (
            "speed change while walking",
            lambda k: (0.05, 0.0, 0.0) if k < 400 else (0.15, 0.04, 0.4),
        ),
        ("stop", lambda k: (0.1, 0.0, 0.0) if k < 400 else (0.0, 0.0, 0.0)),
        ("stop and restart", lambda k: (0.1, 0.0, 0.0) if k < 300 or k > 330 else (0, 0, 0)),
    ],
)
def test_reference_inside_window_never_changes(name, profile) -> None:
    """window(k+1)[j] == window(k)[j+1] for j < N (commands only change what enters the
    window at its far end, 4.3's preview assumption); a stop re-plans only beyond
    ``stop_commit_samples`` (j < that: unchanged; beyond: changed, the stop comes sooner)."""
    if name.startswith("stop"):
        n_stop = PARAMS.pattern.stop_commit_samples
        assert n_stop < N
        worst, where = _window_changes(profile, 800, first=n_stop)
        beyond, _ = _window_changes(profile, 800)
        print(
            f"{name}: max change of a reference sample within {n_stop} samples {worst:.3e} m, "
            f"within the window {beyond:.3e} m"
        )
        assert worst == 0.0 and beyond > 0.0
        return
    worst, where = _window_changes(profile, 800)
    print(f"{name}: max change of an in-window reference sample {worst:.3e} m (tick {where})")
    assert worst == 0.0


def test_phase_names() -> None:
    """/walk/support_phase values: stand before the start, all four while walking."""
    ps = PatternStage(PARAMS)
    seen = []
    for k in range(800):
        ps.tick(k, (0.1, 0.0, 0.0) if k < 350 else (0.0, 0.0, 0.0))
        name = ps.phase_name()
        if not seen or seen[-1] != name:
            seen.append(name)
    print(seen)
    assert seen[0] == "stand" and seen[-1] == "stand"
    assert {"double", "single_left", "single_right"} <= set(seen)


def test_window_check_detects_a_short_commit_horizon() -> None:
    """Control for the test above: with commit_samples=0 (only begun segments fixed) the
    0 → 0.1 m/s step changes in-window references by centimetres."""
    from dataclasses import replace

    global PARAMS
    saved = PARAMS
    try:
        PARAMS = replace(saved, pattern=replace(saved.pattern, commit_samples=0))
        worst, where = _window_changes(lambda k: (0.0, 0.0, 0.0) if k < 50 else (0.1, 0, 0), 300)
    finally:
        PARAMS = saved
    print(f"commit_samples=0: in-window change {worst:.3f} m at tick {where}")
    assert worst > 0.01


def test_start_does_not_kick_the_model_zmp() -> None:
    """0 → 0.1 m/s: the preview controller's model ZMP does not jump at the command (the START
    enters at the far end of the window); with commit_samples=0 it jumps by decimetres."""
    from dataclasses import replace

    from walk_control.core.preview_control import ZmpIpController

    d = design(load_controller_params())
    out = {}
    for cs in (0, PARAMS.pattern.commit_samples):
        params = replace(PARAMS, pattern=replace(PARAMS.pattern, commit_samples=cs))
        ps, ctrl = PatternStage(params), ZmpIpController(d)
        prev, jumps = None, []
        for k in range(70):
            ref, _ = ps.tick(k, (0.0, 0.0, 0.0) if k < 50 else (0.1, 0.0, 0.0))
            x = ctrl.step(ref)
            if prev is not None:
                jumps.append(float(np.abs(x[2] - prev).max()))
            prev = x[2].copy()
        out[cs] = max(jumps[48:])
        print(
            f"commit_samples={cs}: largest model-ZMP change per tick after the command "
            f"{out[cs] * 1e3:.3f} mm"
        )
    assert out[PARAMS.pattern.commit_samples] < 1e-3 and out[0] > 0.05


def test_transported_timeline_is_what_the_message_delivers() -> None:
    """FootTimeline.transported (what the ROS-free loop hands to the stages) has exactly the
    rows a node decodes from /walk/footsteps, as a message and from its CDR bytes (a turning
    walk, so the yaws go through non-trivial quaternions)."""
    from rclpy.serialization import serialize_message

    from walk_control.nodes.wire.footsteps import (
        timeline_from_cdr,
        timeline_from_path,
        timeline_to_path,
    )
    from walk_control.nodes.wire.stamps import sample_time

    ps = PatternStage(PARAMS)
    compared = 0
    for k in range(700):
        _, tl = ps.tick(k, _command(k))
        if k % 50:
            continue
        path = timeline_to_path(tl, 0.01, sample_time(k, 0.01))
        got = tl.transported().rows()
        assert got == timeline_from_path(path, 0.01).rows()
        assert got == timeline_from_cdr(serialize_message(path), 0.01).rows()
        compared += len(got)
    yaws = {r[4] for r in got if r[0] is not None}
    print(f"{compared} rows compared; last yaws {sorted(yaws)[:4]}")
    assert compared > 100 and any(abs(y) > 0.01 for y in yaws)


@pytest.mark.parametrize("enabled", [True, False])
def test_controller_footstep_forwarded_only_with_step_modification(enabled: bool) -> None:
    """A controller with footstep variables (the MPC): its new target of the next footstep
    becomes the modification, unless ``step_modification.enabled`` is false (the MPC's arm
    without footstep adaptation; the graph's swing leg forwarded it anyway)."""
    params = replace(PARAMS, modification=replace(PARAMS.modification, enabled=enabled))
    ps, sl = PatternStage(params), SwingLegStage(params, G_E)
    for k in range(300):
        _ref, tl = ps.tick(k, (0.1, 0.0, 0.0))
        sl.step(k, tl, np.zeros((3, 2)), None)
    _lo, td, _st = tl.future_keyframes(k + 1)[0]
    target = (td.side, td.k, (td.x + 0.01, td.y))
    out = sl.step(k, tl, np.zeros((3, 2)), None, target, controller_adapts=True)
    if enabled:
        assert out.modification is not None
        assert out.modification.touchdown_k == td.k
        assert out.modification.offset == pytest.approx((0.01, 0.0))
    else:
        assert out.modification is None
