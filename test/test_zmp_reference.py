"""Reference ZMP (5.2): continuity, support polygon, sagittal speed, Bézier DS, rotation, mods."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from walk_control.core.gait import SegmentKind, SupportPhase
from walk_control.core.params import ParameterError
from walk_control.core.pattern_generator import PatternGenerator, PatternParams
from walk_control.core.zmp_reference import ZmpParams, ZmpReference, bezier3, load_zmp_params

P = PatternParams()
Z = ZmpParams()
N = 100

COMMANDS = [
    (0.15, 0.0, 0.0),
    (-0.1, 0.0, 0.0),
    (0.0, 0.05, 0.0),
    (0.0, -0.05, 0.0),
    (0.0, 0.0, 0.6),
    (0.1, 0.04, -0.5),
    (0.15, -0.05, 0.6),
]


def walk(cmd, n=420, k_stop=300, params=P, zparams=Z):
    """Reference at each sample (window[0]) plus the segment of each sample."""
    pg = PatternGenerator(params)
    zr = ZmpReference(zparams, t_ss=params.t_ss, dt=params.dt)
    refs, segs = [], []
    for k in range(n):
        plan = pg.update(k, cmd if k < k_stop else (0.0, 0.0, 0.0))
        ref, _ = zr.window(plan, k, 0)
        refs.append(ref[0])
        segs.append(plan.segment_at(k))
    return np.array(refs), segs, zr


@pytest.mark.parametrize("cmd", COMMANDS)
def test_continuity_and_support_polygon(cmd):
    """No jumps beyond the DS Bézier's slope; in SS the ZMP lies in the stance support box."""
    refs, segs, _ = walk(cmd)
    jumps = np.linalg.norm(np.diff(refs, axis=0), axis=1)
    # bound per phase: DS/START/STOP cubic from a to b: slope <= 1.5 |b - a| per DS length;
    # SS: sagittal l_f / n_ss at most, lateral Bézier slope <= 3 max |q_i+1 - q_i| / n_ss
    q = np.asarray(Z.lateral_control_points)
    ss_bound = np.hypot(Z.foot_usable_length, 3 * np.abs(np.diff(q)).max()) / P.n_ss

    def bound(k):
        s = segs[k]
        if s.phase(k) is not SupportPhase.DOUBLE:
            return ss_bound
        if s.kind is SegmentKind.STAND:
            return 0.0
        k_b = min(s.k_ss, len(refs) - 1)
        return 1.5 * float(np.linalg.norm(refs[k_b] - refs[s.k_start])) / (s.k_ss - s.k_start)

    bounds = np.array([max(bound(k), bound(k + 1)) for k in range(len(refs) - 1)])
    ratio = jumps / np.maximum(bounds, 1e-12)
    print(f"cmd {cmd}: max jump {jumps.max() * 1e3:.2f} mm, max jump/bound {ratio.max():.3f}")
    assert np.all(jumps <= bounds + 1e-12)
    worst = np.inf
    for k, s in enumerate(segs):
        if s.phase(k) is SupportPhase.DOUBLE:
            continue
        loc = s.stance.to_local(refs[k])
        inward = -int(s.stance.side) * loc[1]
        margins = (
            loc[0] - Z.support_x_min,
            Z.support_x_max - loc[0],
            Z.support_y_inner - inward,
            Z.support_y_outer + inward,
        )
        worst = min(worst, min(margins))
    print(f"  min margin to the support rectangle in SS: {worst * 1e3:.2f} mm")
    assert worst >= 0.0


@pytest.mark.parametrize("v", [0.05, 0.15])
def test_sagittal_velocity(v):
    """SS: ṗ = min(v_x, l_f/T_ss) in the foot frame; DS: the remainder (5.2)."""
    zp = replace(Z, foot_usable_length=0.03)  # l_f / T_ss = 0.1 m/s: clamps at 0.15
    refs, segs, _ = walk((v, 0.0, 0.0), n=400, k_stop=10**6, zparams=zp)
    k_ss = [k for k, s in enumerate(segs) if s.kind is SegmentKind.STEP and k == s.k_ss][-2]
    seg = segs[k_ss]
    loc = seg.stance.to_local(refs[k_ss : seg.k_end])
    vel = np.diff(loc[:, 0]) / P.dt
    expect = min(v, zp.foot_usable_length / P.t_ss)
    print(f"v={v}: SS ZMP velocity {vel.mean():.6f} (±{np.ptp(vel):.1e}), expected {expect}")
    assert np.allclose(vel, expect, atol=1e-9)
    nxt = seg.k_end
    ds = refs[nxt - 1 : nxt + P.n_ds + 1, 0]
    v_ds = np.diff(ds)[1:-1] / P.dt
    expect_ds = ((P.t_ss + P.t_ds) * v - P.t_ss * expect) / P.t_ds
    print(f"  DS ZMP velocity {v_ds.mean():.6f}, expected {expect_ds:.6f}")
    assert np.allclose(v_ds, expect_ds, atol=1e-9)


def test_lateral_ds_midpoint_and_bezier():
    """Straight walk: the DS curve is the Bézier (p4, p1', p2', p5) and passes p1' = p2'
    (midway between the feet) at half the DS."""
    refs, segs, zr = walk((0.1, 0.0, 0.0), n=300, k_stop=10**6)
    seg = [s for k, s in enumerate(segs) if s.kind is SegmentKind.STEP and k == s.k_start][-2]
    prev = seg.foot(seg.stance.side.other)
    mid_y = 0.5 * (prev.y + seg.stance.y)
    half = seg.k_start + P.n_ds // 2
    print(f"DS at s=0.5: y={refs[half, 1]:.6f}, midway {mid_y:.6f}")
    assert P.n_ds % 2 == 0 and refs[half, 1] == pytest.approx(mid_y, abs=1e-12)
    p4 = refs[seg.k_start, 1]
    p5 = seg.stance.to_world(zr._ss_local(seg.stance.side, seg.velocity[0], np.zeros(1)))[0, 1]
    s = np.arange(P.n_ds) / P.n_ds
    assert np.allclose(refs[seg.k_start : seg.k_ss, 1], bezier3(p4, mid_y, mid_y, p5, s))
    # SS lateral curve: the configured control points, inwards, in the foot frame
    q = Z.lateral_control_points
    loc = seg.stance.to_local(refs[seg.k_ss : seg.k_end])
    s = np.arange(P.n_ss) / P.n_ss
    assert np.allclose(-int(seg.stance.side) * loc[:, 1], bezier3(*q, s), atol=1e-12)


def test_rotation_about_stance_foot():
    """Turning: in the stance foot's frame the SS curve is the straight-walk curve."""
    refs_s, segs_s, _ = walk((0.1, 0.0, 0.0), n=320, k_stop=10**6)
    refs_t, segs_t, _ = walk((0.1, 0.0, 0.6), n=320, k_stop=10**6)
    k = [k for k, s in enumerate(segs_t) if s.kind is SegmentKind.STEP and k == s.k_ss][-1]
    st_t, st_s = segs_t[k].stance, segs_s[k].stance
    assert st_t.side is st_s.side and abs(st_t.yaw) > 0.3
    loc_t = st_t.to_local(refs_t[k : k + P.n_ss - 1])
    loc_s = st_s.to_local(refs_s[k : k + P.n_ss - 1])
    err = np.abs(loc_t - loc_s).max()
    print(f"stance yaw {st_t.yaw:.3f} rad: |local difference| {err:.2e}")
    assert err < 1e-12
    world_diff = np.abs(
        refs_t[k : k + P.n_ss - 1] - st_t.xy - (refs_s[k : k + P.n_ss - 1] - st_s.xy)
    )
    assert world_diff.max() > 1e-3  # it is rotated in the world


@pytest.mark.parametrize("step", [0, 1, 2])
def test_modification_shifts_reference_from_t0(step):
    """apply_modification(i, m): reference unchanged before t0, exactly +m from t0 on."""
    m = np.array([0.012, -0.007])
    pa, pb = PatternGenerator(P), PatternGenerator(P)
    zr = ZmpReference(Z, t_ss=P.t_ss, dt=P.dt)
    for k in range(183):
        plan_a = pa.update(k, (0.1, 0.0, 0.2))
        plan_b = pb.update(k, (0.1, 0.0, 0.2))
    fs = [f for f in plan_b.footsteps() if f.k_land > plan_b.k_now]
    idx = fs[step].index
    t0 = zr.t0_of_footstep(plan_b, idx)
    plan_b = pb.apply_modification(idx, m)
    ra, _ = zr.window(plan_a, plan_a.k_now, N)
    rb, _ = zr.window(plan_b, plan_b.k_now, N)
    d = rb - ra
    print(f"step {step} (footstep {idx}): t0 = {t0}, max |Δ| before {np.abs(d[:t0]).max():.1e}")
    assert t0 >= 2
    assert np.abs(d[:t0]).max() < 1e-15
    assert np.allclose(d[t0:], m, atol=1e-12)
    # and the next cycles keep the shift (the plan remembers it)
    plan_a = pa.update(183, (0.1, 0.0, 0.2))
    plan_b = pb.update(183, (0.1, 0.0, 0.2))
    ra, _ = zr.window(plan_a, 183, N)
    rb, _ = zr.window(plan_b, 183, N)
    assert np.allclose((rb - ra)[t0 - 1 :], m, atol=1e-12)


def test_standing_and_start():
    """Standing: reference between the feet; the start enters at the end of the preview
    window (commit horizon) and leaves the rest point continuously."""
    pg = PatternGenerator(P)
    zr = ZmpReference(Z, t_ss=P.t_ss, dt=P.dt)
    ref, ph = zr.window(pg.update(0, (0.0, 0.0, 0.0)), 0, N)
    assert np.all(ref == 0.0) and np.all(ph == SupportPhase.DOUBLE)
    plan = pg.update(1, (0.1, 0.0, 0.0))
    start = next(s for s in plan.segments if s.kind is SegmentKind.START)
    ref, ph = zr.window(plan, start.k_start, 3)
    before, _ = zr.window(plan, 1, start.k_start - 2)
    print(f"START at sample {start.k_start}; first samples {ref.tolist()}")
    assert start.k_start == 1 + P.commit_samples
    assert np.all(before == 0.0)
    assert np.allclose(ref[0], 0.0) and np.linalg.norm(ref[1]) < 1e-3
    assert np.all(ph == SupportPhase.DOUBLE)


def test_params():
    with pytest.raises(ParameterError, match="lateral_control_points"):
        ZmpParams(lateral_control_points=(0.0, 0.0, 0.0))
    with pytest.raises(ParameterError, match="foot_usable_length"):
        ZmpParams(foot_usable_length=float("nan"))
    assert load_zmp_params() == Z
