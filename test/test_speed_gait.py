"""Speed-dependent gait (pattern generator gait levels): level choice, step lengths, limits,
validation, the base gait kept exactly below its limits, and changing speed while walking."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from walk_control.core.gait import SegmentKind
from walk_control.core.params import ParameterError
from walk_control.core.pattern_generator import PatternGenerator, PatternParams
from walk_control.core.stages import load_walk_params

FAST = dict(
    speed_gait_enabled=True,
    speed_t_ss=(0.24,),
    speed_t_ds=(0.04,),
    speed_max_step_x=(0.10,),
    speed_max_step_x_backward=(0.05,),
    speed_max_step_y=(0.08,),
    speed_max_step_yaw=(0.5,),
)


def _steps(params: PatternParams, profile, n: int) -> list:
    """Committed STEP segments (by footstep index) of a walk under ``profile(k)``."""
    pg = PatternGenerator(params)
    segs = {}
    for k in range(n):
        for s in pg.update(k, profile(k)).segments:
            if s.committed and s.kind is SegmentKind.STEP and s.swing_to is not None:
                segs[s.swing_to.index] = s
    return [segs[i] for i in sorted(segs)]


def test_slow_commands_keep_the_base_gait_exactly() -> None:
    base = PatternParams(max_step_x=0.08)
    fast = PatternParams(max_step_x=0.08, **FAST)
    for v in [(0.1, 0.0, 0.0), (0.2, 0.0, 0.0), (-0.1, 0.0, 0.0), (0.0, 0.05, 0.3)]:
        a = _steps(base, lambda k, v=v: v, 600)
        b = _steps(fast, lambda k, v=v: v, 600)
        assert a == b  # same timing, footsteps and velocities, float for float


def test_fast_command_takes_the_faster_level_with_its_step_length() -> None:
    p = PatternParams(max_step_x=0.08, **FAST)
    steps = _steps(p, lambda k: (0.3, 0.0, 0.0), 900)[-6:]
    for s in steps:
        assert s.velocity == pytest.approx((0.3, 0.0, 0.0))
        assert (s.k_ss - s.k_start, s.k_end - s.k_ss) == (4, 24)
    # the walk centre advances v_x T per step: footsteps 2 v_x T apart per foot
    x = [s.swing_to.x for s in steps]
    assert np.diff(x[::2]) == pytest.approx([2 * 0.3 * 0.28] * (len(x[::2]) - 1))
    # the base gait alone cannot: clamped to its step limit 0.08 / 0.38
    slow = _steps(PatternParams(max_step_x=0.08), lambda k: (0.3, 0.0, 0.0), 900)[-1]
    assert slow.velocity[0] == pytest.approx(0.08 / 0.38)
    assert p.max_velocity[0] == pytest.approx(0.10 / 0.28)


def test_acceleration_limit_holds_across_levels() -> None:
    """Standing -> top speed -> backwards: per step |dv| <= a_max T of the previous step."""
    p = PatternParams(max_step_x=0.08, **FAST)

    def profile(k: int) -> tuple[float, float, float]:
        return (0.35, 0.0, 0.0) if k < 600 else (-0.15, 0.0, 0.0)

    steps = _steps(p, profile, 1400)
    assert {s.k_end - s.k_ss for s in steps} == {24, 30}  # both levels used
    for prev, s in itertools.pairwise(steps):
        T = (prev.k_end - prev.k_start) * p.dt
        dv = abs(s.velocity[0] - prev.velocity[0])
        assert dv <= p.max_acc_x * T + 1e-12
        assert s.k_start == prev.k_end  # no gap, timing on the dt grid
    assert steps[-1].velocity[0] == pytest.approx(-0.15)


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(speed_t_ss=(0.24, 0.2)), "same length"),
        (dict(speed_t_ss=(0.245,)), "multiple of dt"),
        (dict(speed_max_step_x=(0.05,)), "last gait level"),
        (dict(speed_max_step_yaw=(2.0,)), "pi/2"),
        (dict(speed_max_step_y=(-0.01,)), "speed_max_step_y"),
        (dict(speed_foot_width=(0.10, 0.12)), "speed_foot_width"),
        (dict(speed_foot_width=(0.0,)), "speed_foot_width"),
        (dict(turn_width_gain=-0.1), "turn_width_gain"),
        (dict(turn_width_opening=float("nan")), "turn_width_opening"),
        (dict(turn_width_max=0.0), "turn_width_max"),
    ],
)
def test_bad_speed_gait_is_a_clear_error(change: dict, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        PatternParams(max_step_x=0.08, **{**FAST, **change})


def test_shipped_config_has_the_speed_gait() -> None:
    p = load_walk_params().pattern
    assert p.speed_gait_enabled and len(p.levels) >= 2
    assert p.levels[0].period == pytest.approx(0.38)  # the Chapter 6 gait below its limits


def test_fast_forward_level_only_above_the_base_gait_forward() -> None:
    """Shipped: forward above the base gait takes the last level (its own timing and the
    tipping observer's fast deadband); backward, sideways and turning keep the first faster
    level, and 0.1 m/s (Chapter 6) never walks a step with the fast deadband's T_ss."""
    wp = load_walk_params()
    p, fast = wp.pattern, wp.tipping.fast_t_ss
    forward, first = p.levels[2], p.levels[1]
    assert any(forward.n_ss * p.dt == pytest.approx(f) for f in fast)
    assert p.level_for((0.3, 0.0, 0.0)) == forward
    for v in [(-0.05 / 0.28, 0.0, 0.0), (0.0, 0.14, 0.0), (0.0, 0.0, -0.89), (0.11, 0.11, 0.0)]:
        assert p.level_for(v) == first
    for v in [(0.1, 0.0, 0.0), (0.0, 0.05, 0.0), (-0.1, 0.0, 0.0)]:
        steps = _steps(p, lambda k, v=v: v, 600)
        assert {s.k_end - s.k_ss for s in steps} == {p.n_ss}


def test_changing_speed_while_walking_is_smooth() -> None:
    """Closed loop: standing -> top speed -> stop -> backwards -> forwards: no fall, no
    joint-limit / IK-unreachable tick, and the commands pass the filter unchanged."""
    from walk_control.core.velocity_command import VelocityCommandParams
    from walk_control.walk_loop import run_walk

    lim = VelocityCommandParams.from_file()
    top, back = lim.v_x, lim.v_x_backward  # the filter's limits: what the walk sustains

    def profile(t: float) -> tuple[float, float, float]:
        if t < 0.5:
            return (0.0, 0.0, 0.0)
        if t < 5.0:
            return (top, 0.0, 0.0)
        if t < 7.0:
            return (0.0, 0.0, 0.0)
        if t < 10.0:
            return (-back, 0.0, 0.0)
        return (0.5 * top, 0.0, 0.0)

    log = run_walk(profile, 13.0, seed=0)
    assert not log.fell
    assert log.unreachable == 0
    t = np.asarray(log.t)
    assert np.allclose(np.asarray(log.cmd), [profile(x) for x in t])  # inside the envelope
    # swings of both levels were walked: runs of samples in which the planned left sole moves
    moving = np.diff(np.asarray(log.left)[:, 0]) != 0
    edges = np.flatnonzero(np.diff(moving.astype(int)))
    runs = set(np.diff(edges)[moving[edges[:-1] + 1]].tolist())
    p = load_walk_params().pattern
    if top > p.levels[0].max_velocity[0] or back > p.levels[0].max_velocity[1]:
        assert {lvl.n_ss + lvl.n_ds for lvl in p.levels} <= runs  # both step periods


def _without_turning_level(p: PatternParams) -> PatternParams:
    """The shipped gait with its last (turning) level removed."""
    from dataclasses import replace

    fields = (*PatternParams._SPEED_FIELDS, "speed_foot_width")
    return replace(p, **{f: getattr(p, f)[:-1] for f in fields})


def test_turning_level_only_above_the_first_faster_levels_turn() -> None:
    """Shipped: turning faster than the first faster level's 0.89 rad/s takes the turning
    level (a 0.9 rad opening, the wider stance); every command the levels below carry plans
    float for float as without it (the demo's 0.3 rad/s turn, 0.1 m/s, fast forward, ...)."""
    p = load_walk_params().pattern
    turning, first = p.levels[-1], p.levels[1]
    assert turning.max_velocity[3] > 1.5 > first.max_velocity[3]
    assert turning.foot_width > first.foot_width == p.foot_width
    assert p.level_for((0.0, 0.0, 1.5)) == turning == p.level_for((0.0, 0.0, -1.5))
    assert p.level_for((0.0, 0.0, 0.89)) == first
    below = _without_turning_level(p)
    for v in [
        (0.1, 0.0, 0.0),
        (0.0, 0.0, 0.3),
        (0.0, 0.0, -0.89),
        (0.3, 0.0, 0.0),
        (-0.18, 0.0, 0.0),
        (0.0, 0.14, 0.0),
        (0.1, 0.05, 0.3),
    ]:
        assert _steps(p, lambda k, v=v: v, 900) == _steps(below, lambda k, v=v: v, 900)


def test_fast_turning_opens_the_outer_foot_on_the_wide_stance() -> None:
    """1.5 rad/s: every step of the turning level turns the walk by 2 ω T over a step pair
    (the outer foot opens 0.84 rad, the inner one closes parallel) and lands at the level's
    own width from the walk centre; after a stop the robot stands at the nominal width."""
    p = load_walk_params().pattern
    turning = p.levels[-1]
    w, T = 1.5, turning.period
    steps = _steps(p, lambda k: (0.0, 0.0, w) if k < 1200 else (0.0, 0.0, 0.0), 1700)
    fast = [s for s in steps if s.velocity[2] == pytest.approx(w)]
    assert len(fast) > 10
    for s in fast:
        st, to = s.stance, s.swing_to
        opening = to.yaw - st.yaw
        assert opening == pytest.approx(2 * w * T if int(to.side) > 0 else 0.0)
        # the lateral distance of the sole origins across the walk centre's frame
        c = st.yaw + 0.5 * opening
        d = -np.sin(c) * (to.x - st.x) + np.cos(c) * (to.y - st.y)
        assert abs(d) == pytest.approx(turning.foot_width * np.cos(0.5 * opening))
    pg = PatternGenerator(p)  # stopped: standing at the nominal width again
    for k in range(1700):
        stand = pg.update(k, (0.0, 0.0, w) if k < 1200 else (0.0, 0.0, 0.0)).segments[0]
    assert stand.kind is SegmentKind.STAND
    assert np.hypot(stand.left.x - stand.right.x, stand.left.y - stand.right.y) == pytest.approx(
        p.foot_width
    )


def test_stance_widens_with_the_opening_up_to_its_limit() -> None:
    """Shipped: a step's width is its level's up to ``turn_width_opening`` (exactly), then
    grows by ``turn_width_gain`` per rad of opening ``2 |ω| T`` up to ``turn_width_max``; the
    turning steps of 0.5 rad/s land at that width from the walk centre."""
    p = load_walk_params().pattern
    base = p.levels[0]
    assert p.step_width((0.0, 0.0, 0.3)) == p.foot_width == p.step_width((0.1, 0.05, -0.3))
    for w in (0.5, -0.5, 0.6):
        excess = 2 * abs(w) * base.period - p.turn_width_opening
        assert p.step_width((0.0, 0.0, w)) == pytest.approx(
            p.foot_width + p.turn_width_gain * excess
        )
    widths = [p.step_width((0.0, 0.0, w)) for w in np.linspace(0.0, 1.6, 33)]
    assert all(p.foot_width <= w <= p.turn_width_max for w in widths)
    assert max(widths) == p.turn_width_max == p.levels[-1].foot_width
    steps = _steps(p, lambda k: (0.0, 0.0, 0.5), 900)[-6:]
    for s in steps:
        st, to = s.stance, s.swing_to
        c = st.yaw + 0.5 * (to.yaw - st.yaw)
        d = -np.sin(c) * (to.x - st.x) + np.cos(c) * (to.y - st.y)
        half_opening = 0.5 * (to.yaw - st.yaw)
        assert abs(d) == pytest.approx(p.step_width((0.0, 0.0, 0.5)) * np.cos(half_opening))


def test_turning_level_keeps_colliding_feet_apart() -> None:
    """Closed loop, the sim's soles colliding (``foot_collision``): at 1.5 rad/s the turning
    level's wide stance walks; the same level on the 0.10 m stance (no widening) steps on its
    own foot and falls (docs/speed.md, Turning to 1.5 rad/s)."""
    from dataclasses import replace

    from sim_bridge.params import load_sim_params
    from walk_control.tools.envelope import WIDE
    from walk_control.walk_loop import run_walk

    sim = replace(load_sim_params(), foot_collision=True)
    wp = load_walk_params()
    n = len(wp.pattern.speed_t_ss)
    narrow = replace(  # every level on 0.10 m, and no widening with the opening
        wp,
        pattern=replace(
            wp.pattern, speed_foot_width=(wp.pattern.foot_width,) * n, turn_width_gain=0.0
        ),
    )
    for params, falls in ((wp, False), (narrow, True)):
        log = run_walk(
            lambda t: (0.0, 0.0, 1.5),
            5.0,
            sim_params=sim,
            planner_params=params,
            command_limits=WIDE,
        )
        assert log.fell is falls


def test_stance_widens_with_turning_so_colliding_feet_walk_the_filters_limit() -> None:
    """Closed loop, the sim's soles colliding: at the filter's ``omega`` (0.5 rad/s, the base
    gait, 0.38 rad per step) the stance that widens with the opening walks; on the fixed
    0.10 m stance (``turn_width_gain`` 0) the opened heel lands on the other sole and the
    robot falls (docs/speed.md, Turning). Below the widening's opening nothing changes."""
    from dataclasses import replace

    from sim_bridge.params import load_sim_params
    from walk_control.core.velocity_command import VelocityCommandParams
    from walk_control.walk_loop import run_walk

    wp = load_walk_params()
    p = wp.pattern
    omega = VelocityCommandParams.from_file().omega
    assert p.step_width((0.0, 0.0, omega)) > p.foot_width == p.step_width((0.0, 0.0, 0.3))
    fixed = replace(wp, pattern=replace(p, turn_width_gain=0.0))
    assert _steps(p, lambda k: (0.0, 0.0, 0.3), 900) == _steps(
        fixed.pattern, lambda k: (0.0, 0.0, 0.3), 900
    )
    sim = replace(load_sim_params(), foot_collision=True)
    for params, falls in ((wp, False), (fixed, True)):
        log = run_walk(lambda t: (0.0, 0.0, omega), 5.0, sim_params=sim, planner_params=params)
        assert log.fell is falls
        assert np.allclose(np.asarray(log.cmd), (0.0, 0.0, omega))  # the filter's limit
