"""WalkPlanner facade with the control core's ZMP/IP controller: the model ZMP stays in the
support rectangle, a stop ends with the CoM between the feet, and a modification through the
planner satisfies eq. 4.7 (C x̂_{T+2} = C x_{T+2})."""

from __future__ import annotations

import numpy as np
import pytest

from walk_control.core.gait import SupportPhase
from walk_control.core.preview_control import ControllerParams, ZmpIpController, design
from walk_control.core.walk_planner import WalkPlanner

DESIGN = design(ControllerParams())


@pytest.mark.parametrize("cmd", [(0.15, 0.0, 0.0), (0.0, 0.05, 0.0), (0.1, -0.03, 0.5)])
def test_closed_loop_zmp_in_support_and_stop(cmd):
    """While the command is steady the model ZMP of x̂_{k+1} stays in the stance foot's
    support rectangle; after the stop the CoM rests between the feet. The stop itself changes
    the previewed reference abruptly (unlimited stop, 5.1): its transient is printed."""
    wp = WalkPlanner()
    z = wp.params.zmp
    ctrl = ZmpIpController(DESIGN)
    worst = {"walk": np.inf, "stop": np.inf}
    k_stop = 450
    for k in range(900):
        out = wp.tick(k, cmd if k < k_stop else (0.0, 0.0, 0.0))
        x = ctrl.step(out.zmp_ref)  # x̂_{k+1}; its ZMP belongs to sample k+1
        if out.phase is SupportPhase.DOUBLE:
            continue
        foot = out.plan.segment_at(k + 1).stance
        loc = foot.to_local(x[2])
        inward = -int(foot.side) * loc[1]
        margin = min(
            loc[0] - z.support_x_min,
            z.support_x_max - loc[0],
            z.support_y_inner - inward,
            z.support_y_outer + inward,
        )
        key = "walk" if k < k_stop else "stop"
        worst[key] = min(worst[key], margin)
    mid = 0.5 * (out.left_foot[:2] + out.right_foot[:2])
    print(
        f"cmd {cmd}: min model-ZMP margin in SS walking {worst['walk'] * 1e3:.2f} mm, "
        f"stop transient {worst['stop'] * 1e3:.2f} mm; CoM {x[0]} vs feet midpoint {mid}"
    )
    assert worst["walk"] >= 0.0
    assert np.allclose(x[0], mid, atol=1e-3)
    assert np.abs(x[1]).max() < 1e-3  # at rest


def test_modification_through_planner_satisfies_eq_4_7():
    """Error impulse at T, planner.modify → ZMP of x̂_{T+2} as without the error (4.7)."""
    cmd = (0.1, 0.0, 0.0)
    wa, wb = WalkPlanner(), WalkPlanner()
    ca, cb = ZmpIpController(DESIGN), ZmpIpController(DESIGN)
    T = 237
    e = np.zeros((3, 2))
    e[0] = (-0.005, 0.003)
    for k in range(T + 3):
        oa, ob = wa.tick(k, cmd), wb.tick(k, cmd)
        xa = ca.step(oa.zmp_ref)
        xb = cb.step(ob.zmp_ref, observer_error=e if k == T else None)
        if k == T:
            mod = wb.modify(e, DESIGN.G_e)
            print(f"T={T}: modified step {mod.step} by {mod.offset}, t0={mod.t0}")
            assert mod is not None
        if k == T + 1:
            d = xb[2] - xa[2]
            print(f"ZMP of x_(T+2) modified − undisturbed: {d}")
            assert np.abs(d).max() < 1e-12
    # without the modification the ZMP at T+2 would differ
    wc, cc = WalkPlanner(), ZmpIpController(DESIGN)
    for k in range(T + 2):
        xc = cc.step(wc.tick(k, cmd).zmp_ref, observer_error=e if k == T else None)
    print(f"without modification: {xc[2] - xa[2]}")
    assert np.abs(xc[2] - xa[2]).max() > 1e-4


def test_non_finite_command_is_held():
    """A NaN command does not crash the planner: the previous command is kept (logged)."""
    wp = WalkPlanner()
    for k in range(50):
        out = wp.tick(k, (0.1, 0.0, 0.0))
    out = wp.tick(50, (float("nan"), 0.0, 0.0))
    assert np.all(np.isfinite(out.zmp_ref)) and wp.rejected_commands == 1
    assert np.all(np.isfinite(out.left_foot)) and np.all(np.isfinite(out.right_foot))


def test_random_commands_and_modifications_stay_sane():
    """Seeded random commands (stops, in-place, NaN), tilts and observer errors with
    modifications: no exception, finite outputs, feet never crossed, soles never below ground."""
    rng = np.random.default_rng(15)
    wp = WalkPlanner()
    pp = wp.params.pattern
    lim = np.array(pp.max_velocity)[[0, 2, 3]]
    bound = pp.foot_width * (1 + np.cos(pp.max_step_yaw)) / 2
    bound -= wp.params.modification.p_max_m  # a modification may bring them closer
    bound = max(bound, wp.params.modification.min_lateral_distance - 1e-9)
    cmd, walk = np.zeros(3), None
    n_mod = 0
    min_lat = np.inf
    for k in range(1500):
        if k % 60 == 0:
            choice = rng.integers(0, 5)
            cmd = rng.uniform(-1, 1, 3) * lim if choice > 1 else np.zeros(3)
            walk = True if choice == 1 else None
            if choice == 4 and k % 120 == 0:
                cmd = np.array([np.nan, 0.0, 0.0])
        tilt = tuple(rng.normal(0, 0.03, 2))
        out = wp.tick(k, cmd, torso_tilt=tilt, walk=walk)
        for arr in (out.zmp_ref, out.left_foot, out.right_foot):
            assert np.all(np.isfinite(arr))
        assert out.left_foot_planned[2] >= 0.0 and out.right_foot_planned[2] >= 0.0
        lf, rf = out.left_foot_planned, out.right_foot_planned
        ref_foot = rf if out.support_side < 0 else lf
        c, s = np.cos(ref_foot[5]), np.sin(ref_foot[5])
        d = lf[:2] - rf[:2]
        min_lat = min(min_lat, -s * d[0] + c * d[1])  # left foot to the left of the right one
        e = np.zeros((3, 2))
        if rng.random() < 0.05:
            e[0] = rng.normal(0, 0.003, 2)
            n_mod += wp.modify(e, DESIGN.G_e) is not None
    print(
        f"{n_mod} modifications, min lateral distance left-right {min_lat:.4f} m "
        f"(bound {bound:.4f}), rejected commands {wp.rejected_commands}"
    )
    assert min_lat >= bound
    assert n_mod > 10 and wp.rejected_commands > 0
