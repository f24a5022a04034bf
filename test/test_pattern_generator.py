"""Pattern generator (5.1): step lengths, acceleration limit, stop, turning, no crossing."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest

from walk_control.core.gait import SegmentKind, Side, SupportPhase
from walk_control.core.params import ParameterError
from walk_control.core.pattern_generator import (
    PatternGenerator,
    PatternParams,
    load_pattern_params,
)

P = PatternParams()
T = P.step_period


def run(commands, n: int, params: PatternParams = P):
    """Tick ``n`` samples; ``commands(k)`` gives the command. Returns generator and the
    committed segments in order (each recorded once)."""
    pg = PatternGenerator(params)
    segs = {}
    for k in range(n):
        plan = pg.update(k, commands(k))
        for s in plan.segments:
            if s.committed:
                segs[(s.kind, s.k_start)] = s
    ordered = sorted(segs.values(), key=lambda s: (s.k_start, s.k_end))
    return pg, ordered


def footsteps(segs):
    return [s.swing_to for s in segs if s.swing_to is not None]


def test_steady_state_step_length():
    """Steady v_x: step = v_x T to the other foot, stride 2 v_x T (mean speed v_x)."""
    v = 0.1
    _, segs = run(lambda k: (v, 0.0, 0.0), 600)
    fs = footsteps(segs)
    steps = np.diff([f.x for f in fs])
    strides = np.array([fs[i + 2].x - fs[i].x for i in range(len(fs) - 2)])
    print(f"T={T:.3f} s, last steps {steps[-4:]}, strides {strides[-3:]}, 2 v T={2 * v * T}")
    assert np.allclose(steps[-5:], v * T, atol=1e-12)
    assert np.allclose(strides[-5:], 2 * v * T, atol=1e-12)
    # mean speed over the last cycles from touchdown times
    dt_land = (fs[-1].k_land - fs[-5].k_land) * P.dt
    print(f"mean speed {(fs[-1].x - fs[-5].x) / dt_land:.6f} m/s")
    assert (fs[-1].x - fs[-5].x) / dt_land == pytest.approx(v, abs=1e-12)
    # lateral distance between consecutive footsteps is the nominal width
    assert np.allclose(np.abs(np.diff([f.y for f in fs])), P.foot_width, atol=1e-12)


@pytest.mark.parametrize("cmd", [(0.15, 0.0, 0.0), (-0.1, 0.0, 0.0), (0.1, 0.05, 0.5)])
def test_acceleration_limit(cmd):
    """Planned velocity changes by at most max_acc · T per step and reaches the command."""
    _, segs = run(lambda k: cmd, 800)
    vel = np.array([s.velocity for s in segs if s.kind in (SegmentKind.START, SegmentKind.STEP)])
    dv = np.abs(np.diff(np.vstack([np.zeros(3), vel]), axis=0)).max(axis=0)
    lim = np.array([P.max_acc_x, P.max_acc_y, P.max_acc_yaw]) * T
    print(f"cmd {cmd}: max |Δv| per step {dv}, limits {lim}, final {vel[-1]}")
    assert np.all(dv <= lim + 1e-12)
    assert np.allclose(vel[-1], cmd, atol=1e-12)


@pytest.mark.parametrize("commit", [0, P.commit_samples])
@pytest.mark.parametrize("k_stop", [137, 170, 205, 233])
def test_stop_side_by_side(k_stop, commit):
    """Stop: feet side by side at nominal width (≤ 1 mm), ends in DS. Steps after the command:
    ≤ 2 without commit horizon (the next newly planned step closes); with the horizon the
    segments beginning within ``commit_samples`` are walked first."""
    params = replace(P, commit_samples=commit)
    pg, segs = run(lambda k: (0.12, 0.0, 0.3) if k < k_stop else (0.0, 0.0, 0.0), 700, params)
    landed_after = [s for s in segs if s.landed is not None and s.k_start > k_stop]
    stop = [s for s in segs if s.kind is SegmentKind.STOP]
    assert len(stop) == 1
    n_steps = sum(1 for s in landed_after if s.k_start <= stop[0].k_start)
    left, right = stop[0].left, stop[0].right
    rel = left.to_local(right.xy)
    width = -rel[1]
    bound = 2 + math.ceil(commit / (P.n_ss + P.n_ds))
    print(
        f"commit {commit}, stop at {k_stop}: {n_steps} steps (bound {bound}), "
        f"width {width:.6f}, dx {rel[0]:.2e}"
    )
    assert n_steps <= bound
    assert abs(width - P.foot_width) < 1e-3 and abs(rel[0]) < 1e-3
    assert abs(left.yaw - right.yaw) < 1e-9
    plan = pg.plan
    assert plan.current.kind is SegmentKind.STAND and plan.phase(699) is SupportPhase.DOUBLE


def test_commit_horizon_freezes_the_window():
    """With commit_samples = N + 1 a command change never alters the first N + 1 samples of
    the plan (only segments beginning later are planned with the new command); a stop alters
    nothing in the first ``stop_commit_samples`` samples."""
    from walk_control.core.zmp_reference import ZmpReference

    params = replace(P, stop_commit_samples=40)
    zr = ZmpReference(t_ss=P.t_ss, dt=P.dt)
    pg = PatternGenerator(params)
    rng = np.random.default_rng(3)
    prev = None
    worst = 0.0
    worst_stop = 0.0
    first_change_stop = P.commit_samples
    cmd = np.zeros(3)
    for k in range(600):
        if k % 50 == 0:
            cmd = rng.uniform(-1, 1, 3) * np.array([0.15, 0.05, 0.6]) * (k % 200 != 0)
        ref, _ = zr.window(pg.update(k, cmd), k, P.commit_samples - 1)
        if prev is not None:
            change = np.abs(ref[:-1] - prev[1:]).max(axis=1)
            if not cmd.any():
                worst_stop = max(worst_stop, float(change[: params.stop_commit_samples].max()))
                if change.any():
                    first_change_stop = min(first_change_stop, int(np.argmax(change > 0)))
            else:
                worst = max(worst, float(change.max()))
        prev = ref
    print(
        f"max change of an already-seen reference sample: {worst:.1e} m walking, "
        f"{worst_stop:.1e} m within {params.stop_commit_samples} samples of a stop (first change "
        f"{first_change_stop} samples ahead)"
    )
    assert worst == 0.0
    assert worst_stop == 0.0


@pytest.mark.parametrize("k_stop", [300, 313, 326, 339, 352, 365])
def test_stop_replans_beyond_stop_commit(k_stop):
    """A stop re-plans the committed steps beginning later than ``stop_commit_samples``: the
    stand phase begins at most ``stop_commit_samples`` + two steps after the command (the
    step under way when the horizon ends, then the closing step), earlier than with the full
    commit horizon, and the plan up to ``stop_commit_samples`` is the one walked without it."""
    step = P.n_ss + P.n_ds
    short = replace(P, stop_commit_samples=40)
    full = replace(P, stop_commit_samples=P.commit_samples)
    cmd = lambda k: (0.1, 0.0, 0.0) if k < k_stop else (0.0, 0.0, 0.0)  # noqa: E731
    stops = {}
    for name, params in (("short", short), ("full", full)):
        _, segs = run(cmd, k_stop + 300, params)
        stop = [s for s in segs if s.kind is SegmentKind.STOP]
        assert len(stop) == 1
        stops[name] = (stop[0].k_start, segs)
    k_short, k_full = stops["short"][0], stops["full"][0]
    print(f"stop at {k_stop}: stand phase {k_short - k_stop} vs {k_full - k_stop} samples later")
    assert k_short - k_stop <= 40 + 2 * step
    assert k_short < k_full
    before = [s for s in stops["short"][1] if s.k_start <= k_stop + 40]
    assert before == [s for s in stops["full"][1] if s.k_start <= k_stop + 40]


def test_turn_in_place_full_circle():
    """ω in place: in steady state the footprints turn by ω per second (full circle)."""
    w = 0.5
    n = round((2 * math.pi / w + 3.0) / P.dt)
    _, segs = run(lambda k: (0.0, 0.0, w), n)
    fs = [f for f in footsteps(segs) if f.side is Side.LEFT]
    k_ramp = 100  # acceleration finished (w / (a T) steps)
    fs = [f for f in fs if f.k_land > k_ramp]
    # find two left footprints 2π/ω apart (a whole number of cycles)
    cyc = 2 * T
    n_cyc = round(2 * math.pi / w / cyc)
    a, b = fs[0], fs[n_cyc]
    yaw = b.yaw - a.yaw
    dtime = (b.k_land - a.k_land) * P.dt
    print(f"{n_cyc} cycles, {dtime:.2f} s: yaw {yaw:.6f} rad, ω t {w * dtime:.6f}")
    assert yaw == pytest.approx(w * dtime, abs=1e-9)
    pos = np.array([[f.x, f.y] for f in fs])
    centre = pos.mean(axis=0)
    print(f"left-foot circle radius {np.linalg.norm(pos - centre, axis=1).max():.4f}")
    assert np.linalg.norm(pos - centre, axis=1).max() < P.foot_width


@pytest.mark.parametrize("cmd", [(0.0, 0.05, 0.0), (0.0, -0.05, 0.0), (0.1, -0.05, 0.6)])
def test_sideways_never_crosses(cmd):
    """Sideways / turning: the swing foot lands on its own side of the stance foot, at least
    ``w (1 + cos(max_step_yaw)) / 2`` away (the outer foot turns about the walk centre)."""
    _, segs = run(lambda k: cmd if k < 500 else (0.0, 0.0, 0.0), 700)
    worst = np.inf
    for s in segs:
        if s.stance is None or s.swing_to is None:
            continue
        rel = s.stance.to_local(s.swing_to.xy)
        lateral = int(s.swing_to.side) * rel[1]
        worst = min(worst, lateral)
    bound = P.foot_width * (1 + math.cos(P.max_step_yaw)) / 2
    print(f"cmd {cmd}: min lateral distance {worst:.6f} (nominal {P.foot_width}, bound {bound})")
    assert worst >= bound - 1e-9
    if cmd[2] == 0.0:
        assert worst >= P.foot_width - 1e-9


def test_phases_alternate():
    """DS and SS alternate; SS sides alternate L/R; each SS lasts T_ss, each DS T_ds."""
    pg = PatternGenerator(P)
    phases = []
    for k in range(400):
        plan = pg.update(k, (0.1, 0.0, 0.0))
        phases.append(plan.phase(k))
    runs = []
    for ph in phases:
        if not runs or runs[-1][0] != ph:
            runs.append([ph, 0])
        runs[-1][1] += 1
    print([(SupportPhase(p).name[0], n) for p, n in runs[:8]])
    ss = [p for p, _ in runs if p != SupportPhase.DOUBLE]
    assert all(a != b for a, b in itertools.pairwise(ss))
    assert all(
        (p == SupportPhase.DOUBLE) != (q == SupportPhase.DOUBLE)
        for (p, _), (q, _) in itertools.pairwise(runs)
    )
    inner = runs[1:-1]
    for p, n in inner:
        assert n == (P.n_ds if p == SupportPhase.DOUBLE else P.n_ss)
    assert runs[0][0] == SupportPhase.DOUBLE  # the start is a weight shift in DS


def test_deterministic_and_committed_steps_frozen():
    """Same inputs → same plan; a new command changes only segments not yet begun."""

    def cmd(k):
        return (0.1, 0.02 * math.sin(k / 37), 0.3 * math.cos(k / 53))

    _, a = run(cmd, 400)
    _, b = run(cmd, 400)
    assert a == b
    pg = PatternGenerator(P)
    for k in range(200):
        plan = pg.update(k, (0.1, 0.0, 0.0))
    committed = [s for s in plan.segments if s.committed and s.k_end > 200]
    forecast_before = [s for s in plan.segments if not s.committed]
    plan2 = pg.update(200, (0.0, 0.05, -0.5))
    assert plan2.segments[: len(committed)] == tuple(committed)
    assert len(committed) >= 1
    assert [s for s in plan2.segments if not s.committed] != forecast_before  # re-planned
    horizon = plan2.segments[-1].k_end - 200
    print(f"{len(committed)} committed, forecast covers {horizon} samples")
    assert horizon > P.horizon_samples + P.margin_samples


def test_start_shifts_weight_first_outer_foot_first():
    """From standstill a sideways command swings the outer foot first after a DS weight
    shift, which begins commit_samples after the command (preview window unchanged)."""
    for vy, side in ((0.05, Side.LEFT), (-0.05, Side.RIGHT)):
        pg = PatternGenerator(P)
        plan = pg.update(0, (0.0, vy, 0.0))
        seg = next(s for s in plan.segments if s.kind is SegmentKind.START)
        assert seg.k_start == P.commit_samples and seg.phase(seg.k_start) is SupportPhase.DOUBLE
        assert seg.swing_to is not None and seg.swing_to.side is side
        assert plan.phase(0) is SupportPhase.DOUBLE


def test_walk_in_place():
    """walk=True with a zero command keeps stepping on the spot at the nominal width."""
    pg = PatternGenerator(P)
    for k in range(300):
        plan = pg.update(k, (0.0, 0.0, 0.0), walk=True)
    segs = [s for s in plan.segments if s.kind is SegmentKind.STEP]
    assert len(segs) >= 2 and not any(s.closing for s in segs)
    for s in segs:
        rel = s.stance.to_local(s.swing_to.xy)
        assert abs(rel[0]) < 1e-15 and abs(abs(rel[1]) - P.foot_width) < 1e-15
    for k in range(300, 460):  # walk=None: zero command stops (after the committed steps)
        plan = pg.update(k, (0.0, 0.0, 0.0))
    assert any(s.kind is SegmentKind.STOP for s in plan.segments)


def test_params_validation_and_file():
    with pytest.raises(ParameterError, match="t_ss"):
        PatternParams(t_ss=0.305)
    with pytest.raises(ParameterError, match="max_acc_x"):
        PatternParams(max_acc_x=float("nan"))
    p = load_pattern_params()
    print(p)
    assert p.dt == 0.01 and p == replace(p)
    with pytest.raises(ValueError, match="finite"):
        PatternGenerator().update(0, (float("nan"), 0, 0))
    pg = PatternGenerator()
    for k in range(120):
        plan = pg.update(k, (0.1, 0.0, 0.0))
    landed = max(plan.current.left.index, plan.current.right.index)
    with pytest.raises(ValueError, match="landed"):
        pg.apply_modification(landed, (0.01, 0.0))


def _walking(n: int = 400) -> PatternGenerator:
    pg = PatternGenerator()
    for k in range(n):
        pg.update(k, (0.1, 0.0, 0.0))
    return pg


def _next_step(plan, lifted: bool):
    """The first committed STEP whose swing has (``lifted``) or has not lifted off."""
    k = plan.k_now
    for seg in plan.segments:
        if seg.committed and seg.kind is SegmentKind.STEP and seg.k_end > k:
            if (seg.k_ss <= k) == lifted:
                return seg
    raise AssertionError("no such step")


def test_retime_shortens_the_swing_and_shifts_everything_after_it():
    """A catching step: the single support of the next step cut from 30 to 18 samples; its
    footstep and the later ones keep their places, the later segments come 12 samples
    earlier, and the reference ZMP (5.2) follows the new timing exactly."""
    from walk_control.core.foot_timeline import FootTimeline
    from walk_control.core.zmp_reference import ZmpReference

    pg = _walking()
    zmp = ZmpReference(t_ss=P.t_ss, dt=P.dt)
    before = pg.plan
    seg = _next_step(before, lifted=False)
    k_land = seg.k_ss + 18
    cut = seg.k_end - k_land
    ref_before, _ = zmp.window(before, before.k_now, 100)
    rev = pg.revision
    after = pg.retime(seg.swing_to.index, seg.k_ss, k_land)
    assert pg.revision == rev + 1 and after.k_now == before.k_now
    new = next(s for s in after.segments if s.k_start == seg.k_start)
    assert (new.k_ss, new.k_end, new.swing_to.k_land) == (seg.k_ss, k_land, k_land)
    assert new.swing_to.xy.tolist() == seg.swing_to.xy.tolist()
    old_later = [s for s in before.segments if s.k_start >= seg.k_end]
    new_later = [s for s in after.segments if s.k_start >= k_land]
    for a, b in zip(old_later, new_later, strict=False):
        assert (b.k_start, b.k_ss, b.k_end) == (a.k_start - cut, a.k_ss - cut, a.k_end - cut)
        assert b.swing_to.xy.tolist() == a.swing_to.xy.tolist()
        assert b.committed == a.committed
    ref_after, _ = zmp.window(after, after.k_now, 100)
    i_ss, i_land = seg.k_ss - before.k_now, k_land - before.k_now
    # unchanged up to the lift-off, the same single-support curve over 18 samples, then the
    # old reference 12 samples earlier
    np.testing.assert_array_equal(ref_after[:i_ss], ref_before[:i_ss])
    ss_old = zmp.segment_reference(seg, np.array([seg.k_ss, seg.k_end - 1]))
    ss_new = zmp.segment_reference(new, np.array([new.k_ss]))
    np.testing.assert_allclose(ss_new[0], ss_old[0], atol=1e-15)
    assert np.all(np.diff(ref_after[i_ss:i_land, 0]) > 0)  # still walking forward
    np.testing.assert_allclose(
        ref_after[i_land : 101 - cut], ref_before[i_land + cut :], atol=1e-15
    )
    FootTimeline.from_plan(after)  # a valid timeline
    # a modification of the first future footstep (replays the later segments) keeps it
    first = after.footsteps()[0]
    moved = pg.apply_modification(first.index, (-0.01, 0.0))
    kept = next(s for s in moved.segments if s.k_start == seg.k_start)
    assert (kept.k_ss, kept.k_end) == (new.k_ss, new.k_end)
    # the walk goes on with the new timing (the modification of a later step still works)
    pg.apply_modification(new_later[0].swing_to.index, (-0.01, 0.0))
    for k in range(after.k_now + 1, after.k_now + 300):
        plan = pg.update(k, (0.1, 0.0, 0.0))
        FootTimeline.from_plan(plan)
    lands = sorted({f.k_land for f in footsteps(plan.segments)})
    assert all(b - a == P.n_ss + P.n_ds for a, b in itertools.pairwise(lands))


def test_retime_a_swinging_foot_and_the_refusals():
    pg = _walking()
    plan = pg.plan
    if not any(s.k_ss <= plan.k_now < s.k_end for s in plan.segments if s.swing_to):
        for k in range(plan.k_now + 1, plan.k_now + 20):  # into a single support
            plan = pg.update(k, (0.1, 0.0, 0.0))
            if _next_step(plan, lifted=True).k_ss <= k:
                break
    seg = _next_step(plan, lifted=True)
    k = plan.k_now
    # a swinging foot: its lift-off stays (the argument is ignored), it may land earlier
    after = pg.retime(seg.swing_to.index, k - 100, k + 2)
    new = next(s for s in after.segments if s.k_start == seg.k_start)
    assert (new.k_ss, new.k_end) == (seg.k_ss, k + 2)
    same = pg.plan
    assert pg.retime(seg.swing_to.index, seg.k_ss, k + 2) is same  # nothing to change
    landed = max(plan.current.left.index, plan.current.right.index)
    for args, match in [
        ((landed, k + 1, k + 10), "re-timed|committed"),
        ((seg.swing_to.index, seg.k_ss, k + 3), "touchdown"),  # later than planned
        ((seg.swing_to.index, seg.k_ss, k), "touchdown"),  # now or in the past
        ((10_000, k + 1, k + 10), "not a committed"),
    ]:
        with pytest.raises(ValueError, match=match):
            pg.retime(*args)
    assert pg.plan is same  # refused: unchanged
    nxt = _next_step(same, lifted=False)
    with pytest.raises(ValueError, match="lift-off"):  # later than planned
        pg.retime(nxt.swing_to.index, nxt.k_ss + 1, nxt.k_ss + 10)
    with pytest.raises(ValueError, match="lift-off"):  # in the past
        pg.retime(nxt.swing_to.index, k, nxt.k_ss + 10)
    with pytest.raises(RuntimeError, match="update"):
        PatternGenerator().retime(2, 1, 2)
