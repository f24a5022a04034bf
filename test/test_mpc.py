"""Linear MPC (Sec. 3.1): prediction matrices, the QP against independent solutions and
constraints, footstep bounds, stance foot, fallbacks, and closed-loop walking on the LIPM."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import quadprog

from walk_control.core.foot_timeline import FootTimeline
from walk_control.core.gait import Side, SupportPhase
from walk_control.core.mpc import (
    MpcController,
    MpcParams,
    SupportSchedule,
    com_reference_filter,
    load_mpc_params,
    observer_gain,
    observer_output_matrix,
    prediction_matrices,
    support_schedule,
)
from walk_control.core.mpc_qp import LdpProblem, QpSolution, make_solver
from walk_control.core.params import ParameterError
from walk_control.core.stages import load_walk_params
from walk_control.core.walk_planner import WalkPlanner
from walk_control.core.zmp_reference import ZmpParams, load_zmp_params
from walk_control.mpc_loop import run_mpc_model_walk

DT, CZ, G = 0.01, 0.26, 9.8


# --- prediction matrices ----------------------------------------------------------------------


@pytest.mark.parametrize("N", [1, 7, 100])
def test_prediction_matrices_equal_stepwise_lipm(N: int) -> None:
    """A_P, B_P, A_S, B_S, A_Z, B_Z (3.5–3.15) = applying 3.2 N times, ZMP by eq. 2.1."""
    pred = prediction_matrices(N, DT, CZ, G)
    rng = np.random.default_rng(N)
    for _ in range(5):
        x0 = rng.normal(size=3) * (0.05, 0.3, 2.0)
        jerk = rng.normal(size=N) * 30.0
        A = np.array([[1, DT, DT**2 / 2], [0, 1, DT], [0, 0, 1]])
        B = np.array([DT**3 / 6, DT**2 / 2, DT])
        x, c, v, p = x0.copy(), [], [], []
        for j in jerk:
            x = A @ x + B * j
            c.append(x[0])
            v.append(x[1])
            p.append(x[0] - CZ / G * x[2])
        np.testing.assert_allclose(pred.A_P @ x0 + pred.B_P @ jerk, c, rtol=0, atol=1e-12)
        np.testing.assert_allclose(pred.A_S @ x0 + pred.B_S @ jerk, v, rtol=0, atol=1e-12)
        np.testing.assert_allclose(pred.A_Z @ x0 + pred.B_Z @ jerk, p, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pred.A, A)
    np.testing.assert_allclose(pred.B, B)


def test_prediction_matrices_printed_entries() -> None:
    """Entries as printed in 3.7/3.11/3.15: (1+1/6) dt³, (3+1/6) dt³, (N-1+1/2) dt² ..."""
    N = 5
    pred = prediction_matrices(N, DT, CZ, G)
    assert pred.B_P[1, 0] == pytest.approx((1 + 1 / 6) * DT**3)
    assert pred.B_P[2, 0] == pytest.approx((3 + 1 / 6) * DT**3)
    assert pred.B_P[N - 1, 0] == pytest.approx(((N - 1) * N / 2 + 1 / 6) * DT**3)
    assert pred.B_S[N - 1, 0] == pytest.approx((N - 1 + 0.5) * DT**2)
    assert pred.B_Z[0, 0] == pytest.approx(DT**3 / 6 - CZ / G * DT)
    assert pred.A_Z[N - 1, 2] == pytest.approx((N * DT) ** 2 / 2 - CZ / G)
    assert np.all(np.triu(pred.B_P, 1) == 0)
    assert not pred.B_P.flags.writeable


# --- parameters --------------------------------------------------------------------------------


def test_shipped_config_loads_and_validates() -> None:
    """config/mpc.yaml gives MpcParams; dt/c_z/g come from controller.yaml's /** section."""
    p = load_mpc_params()
    print(p)
    assert (p.dt, p.com_height, p.gravity) == (0.01, 0.26, 9.8)
    assert p.horizon_samples == 100 and p.footsteps == 4
    assert p.stance_epsilon == 1e-4  # 3.30/3.31: 0.1 mm


@pytest.mark.parametrize(
    ("field", "value", "rule"),
    [
        ("alpha", -1.0, "alpha"),
        ("gamma", float("nan"), "gamma"),
        ("horizon_samples", 1, "horizon_samples"),
        ("footsteps", 1, "footsteps"),
        ("step_inward", -0.01, "step_inward"),
        ("observer_r", (1.0, 0.0), "observer_r"),
        ("solver", "", "solver"),
        ("deviation_gain", (1.0, -1.0), "deviation_gain"),
        ("deviation_gain", (1.0,), "deviation_gain"),
        ("deviation_pole", 1.0, "deviation_pole"),
        ("deviation_deadband", float("nan"), "deviation_deadband"),
        ("capture_step_gain", -0.1, "capture_step_gain"),
        ("capture_step_gain", float("inf"), "capture_step_gain"),
    ],
)
def test_bad_parameters_are_refused(field: str, value: object, rule: str) -> None:
    """Every bad value raises ParameterError naming the parameter."""
    with pytest.raises(ParameterError, match=rule):
        MpcParams(**{field: value})


def test_unknown_key_in_file_is_refused(tmp_path: Path) -> None:
    """A misspelt mpc.* key in the file fails loudly with the file's name."""
    f = tmp_path / "mpc.yaml"
    f.write_text("zmp_controller:\n  ros__parameters:\n    mpc:\n      alfa: 1.0\n")
    with pytest.raises(ParameterError, match="alfa"):
        load_mpc_params(f)
    f.write_text("zmp_controller:\n  ros__parameters:\n    mpc:\n      alpha: 5\n")
    assert load_mpc_params(f).alpha == 5.0


# --- schedule -----------------------------------------------------------------------------------


def _walk_plans(n: int, command=(0.1, 0.0, 0.0)):
    """(k, PlannerOutput) of a planner walking ``command`` from standing."""
    planner = WalkPlanner(load_walk_params())
    for k in range(n):
        yield k, planner.tick(k, command)


def test_support_schedule_follows_the_plan_phases() -> None:
    """SS samples are supported by the stance foot of the plan's phase, DS by two feet."""
    N, M = 100, 4
    for k, out in _walk_plans(400):
        if k % 7:
            continue
        tl = FootTimeline.from_plan(out.plan)
        s = support_schedule(tl, k, N, M)
        phases = out.phases[1 : N + 1]
        for i in range(N):
            a, b = int(s.row_a[i]), int(s.row_b[i])
            assert 0.0 <= s.row_w[i] <= 1.0
            if phases[i] == SupportPhase.DOUBLE:
                assert a != b, (k, i)
                continue
            assert a == b and s.row_w[i] == 1.0, (k, i)
            side = s.foot_pose(a)[3]
            expected = Side.LEFT if phases[i] == SupportPhase.LEFT else Side.RIGHT
            assert side == int(expected), (k, i)
        assert not s.foot_free[0]  # the stance foot never is a free variable


def test_reference_filter_is_the_lipm_solution() -> None:
    """X_ref maps a constant ZMP to itself; its ZMP (X − c_z/g Ẍ) reproduces a smooth p_ref."""
    p = MpcParams()
    K_X, K_V = com_reference_filter(p)
    np.testing.assert_allclose(K_X @ np.ones(K_X.shape[1]), 1.0, atol=1e-12)
    np.testing.assert_allclose(K_V @ np.ones(K_V.shape[1]), 0.0, atol=1e-9)
    T = p.reference_tail
    t = (np.arange(K_X.shape[1]) - T + 1) * p.dt
    pref = 0.05 * np.sin(2 * np.pi * t / 0.76)  # the lateral sway of the walk
    X = K_X @ pref
    acc = (X[2:] - 2 * X[1:-1] + X[:-2]) / p.dt**2
    zmp = X[1:-1] - p.com_height / p.gravity * acc
    inner = slice(20, -20)  # away from the window's padded ends
    err = zmp[inner] - pref[T + 1 : T + 1 + len(zmp)][inner]
    print("max ZMP error of X_ref [mm]", np.abs(err).max() * 1e3)
    assert np.abs(err).max() < 5e-4


def test_observer_gain_is_stable_and_converges() -> None:
    """L (4.5) for the MPC state: A − L C_m stable; the estimate converges to a true LIPM."""
    p = MpcParams()
    L, Cm = observer_gain(p), observer_output_matrix(p)
    A = prediction_matrices(1, p.dt, p.com_height, p.gravity).A
    assert np.max(np.abs(np.linalg.eigvals(A - L @ Cm))) < 1
    x_true, x_hat = np.array([0.01, 0.05, 0.3]), np.zeros(3)
    for _ in range(1500):  # slowest pole 0.988 with Q_L = I, R_L = I
        x_hat = A @ x_hat + L @ (Cm @ x_true - Cm @ x_hat)
        x_true = A @ x_true
    assert np.allclose(x_hat, x_true, atol=1e-6)


# --- the QP --------------------------------------------------------------------------------------


def _pushed_problem(push=(0.0, 0.0), k_at=200, params: MpcParams | None = None):
    """A controller, its schedule and references at sample ``k_at`` of a 0.1 m/s walk whose
    state got a CoM velocity change ``push`` [m/s] (the QP of that cycle)."""
    from walk_control.core.mpc_stage import MpcStage
    from walk_control.mpc_loop import NO_FEEDBACK, apply_to_plan

    p = params or load_mpc_params()
    stage = MpcStage(p, feedback=NO_FEEDBACK)
    planner = WalkPlanner(load_walk_params())
    for k in range(k_at):
        out = planner.tick(k, (0.1, 0.0, 0.0))
        _, _, mod = stage.plan_step(out.zmp_ref, FootTimeline.from_plan(out.plan))
        if mod is not None:
            apply_to_plan(planner, k, mod)
    out = planner.tick(k_at, (0.1, 0.0, 0.0))
    tl = FootTimeline.from_plan(out.plan)
    X, V = stage.com_references(out.zmp_ref)
    sch = support_schedule(
        tl, k_at, p.horizon_samples, p.footsteps, swing_deadline_samples=5, modifications=None
    )
    c = stage.controller
    c._x = c._x + np.array([[0, 0], list(push), [0, 0]])
    return c, sch, X, V


def _per_axis_reference_solution(c: MpcController, sch: SupportSchedule, X, V):
    """Both axes' QPs written down as in 3.19/3.20 and 3.24–3.31 (feet not turned), u-space,
    solved with quadprog: an independent construction of the same optimum."""
    p, pred, N, M = c.params, c.pred, c.N, c.M
    h = p.com_height / p.gravity
    Q = np.zeros((N + M, N + M))
    Q[:N, :N] = np.eye(N) + p.alpha * pred.B_S.T @ pred.B_S + p.beta * pred.B_P.T @ pred.B_P
    Q[N:, N:] = p.gamma * np.eye(M)
    s = c.support
    sol = []
    for ax in (0, 1):
        x0 = c.state[:, ax]
        anchor = np.where(sch.foot_free, sch.foot_center[:, ax], sch.foot_ref[:, ax])
        b = np.concatenate(
            [
                p.alpha * pred.B_S.T @ (pred.A_S @ x0 - V[:, ax])
                + p.beta * pred.B_P.T @ (pred.A_P @ x0 - X[:, ax]),
                -p.gamma * anchor,
            ]
        )
        rows, lo, hi = [], [], []
        for i in range(N):  # 3.24 with U_{k+1} (3.17) and interpolated DS rows
            u = np.zeros(M)
            const = 0.0
            bl = bh = 0.0
            for j, w in ((sch.row_a[i], 1 - sch.row_w[i]), (sch.row_b[i], sch.row_w[i])):
                side = sch.foot_pose(int(j))[3]
                if ax == 0:
                    flo, fhi = s.support_x_min, s.support_x_max
                else:
                    flo = -s.support_y_inner if side > 0 else -s.support_y_outer
                    fhi = s.support_y_outer if side > 0 else s.support_y_inner
                bl += w * flo
                bh += w * fhi
                if j >= 0:
                    u[j] += w
                else:
                    const += w * sch.foot_pose(int(j))[ax]
            rows.append(np.concatenate([pred.B_Z[i], -u]))
            free = pred.A_Z[i] @ x0 - const
            lo.append(bl - free)
            hi.append(bh - free)
        eps = p.stance_epsilon
        for j in range(M):  # 3.28–3.31
            e = np.zeros(N + M)
            e[N + j] = 1.0
            if sch.foot_free[j]:
                side = sch.foot_side[j]
                if ax == 0:
                    dlo, dhi = -p.step_backward, p.step_forward
                else:
                    dlo = -p.step_inward if side > 0 else -p.step_outward
                    dhi = p.step_outward if side > 0 else p.step_inward
                centre = sch.foot_center[j, ax]
            else:
                dlo, dhi, centre = -eps, eps, sch.foot_ref[j, ax]
            rows.append(e)
            lo.append(centre + dlo)
            hi.append(centre + dhi)
        D = np.array(rows)
        C = np.vstack([D, -D]).T
        bb = np.concatenate([np.array(lo), -np.array(hi)])
        u = quadprog.solve_qp(Q, -b, C, bb)[0]
        sol.append(u)
    jerk = np.stack([sol[0][:N], sol[1][:N]], axis=1)
    feet = np.stack([sol[0][N:], sol[1][N:]], axis=1)
    del h
    return jerk, feet


@pytest.mark.parametrize("push", [(0.0, 0.0), (-0.3, 0.0), (0.0, 0.12)])
def test_qp_optimum_equals_independent_per_axis_solution(push) -> None:
    """The both-axes LDP (daqp) = the dissertation's per-axis QPs in u (quadprog), for feet
    that are not turned, nominal and pushed (feet then adapted)."""
    c, sch, X, V = _pushed_problem(push)
    assert np.allclose(sch.foot_yaw, 0.0)
    prob, frame = c.build_problem(sch, X, V)
    sol = make_solver("daqp-direct").solve(prob)
    assert sol.ok, sol
    jerk, feet = c.decode(sol.y, frame)
    jerk_ref, feet_ref = _per_axis_reference_solution(c, sch, X, V)
    print("max jerk diff", np.abs(jerk - jerk_ref).max(), "feet", np.abs(feet - feet_ref).max())
    print("feet moved [mm]", np.round((feet - sch.foot_ref) * 1e3, 2).tolist())
    assert np.abs(feet - feet_ref).max() < 1e-6
    assert np.abs(jerk - jerk_ref).max() < 1e-3 * max(1.0, np.abs(jerk_ref).max())


def test_backends_agree_on_the_same_qp() -> None:
    """daqp (qpsolvers), daqp-direct, quadprog and qpOASES find the same optimum (proxqp at its
    defaults reports these QPs primal infeasible: see docs/mpc.md)."""
    c, sch, X, V = _pushed_problem((-0.3, 0.05))
    prob, _ = c.build_problem(sch, X, V)
    ref = make_solver("daqp-direct").solve(prob)
    assert ref.ok
    for name in ("daqp", "quadprog", "qpoases"):
        sol = make_solver(name).solve(prob)
        assert sol.ok, (name, sol.status, sol.detail)
        gap = abs(prob.objective(sol.y) - prob.objective(ref.y))
        print(name, "objective gap", gap, "max |Δy|", np.abs(sol.y - ref.y).max())
        assert gap <= 1e-5 * max(1.0, abs(prob.objective(ref.y)))


def _support_rectangle_world(pose, box: ZmpParams) -> np.ndarray:
    x, y, yaw, side = pose
    ylo = -box.support_y_inner if side > 0 else -box.support_y_outer
    yhi = box.support_y_outer if side > 0 else box.support_y_inner
    local = np.array(
        [
            [box.support_x_min, ylo],
            [box.support_x_max, ylo],
            [box.support_x_max, yhi],
            [box.support_x_min, yhi],
        ]
    )
    R = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    return local @ R.T + (x, y)


def _pose(feet: np.ndarray, sch: SupportSchedule, j: int) -> tuple:
    """``(x, y, yaw, side)`` of foot ``j`` at the solution (constant feet: the plan's)."""
    if j >= 0:
        return (feet[j, 0], feet[j, 1], sch.foot_yaw[j], sch.foot_side[j])
    return sch.foot_pose(j)


def _in_hull(point: np.ndarray, corners: np.ndarray, tol: float) -> bool:
    from scipy.spatial import Delaunay

    return bool(Delaunay(corners).find_simplex(point, tol=tol) >= 0) or bool(
        np.min(np.linalg.norm(corners - point, axis=1)) < tol
    )


@pytest.mark.parametrize("push", [(0.0, 0.0), (-0.35, 0.0), (0.0, 0.15)])
def test_solution_satisfies_every_constraint(push) -> None:
    """At the solution: each predicted ZMP lies in its support (SS: the stance foot's
    rectangle, DS: the hull of both feet), the stance foot moved ≤ ε, every future foot stays
    in its d^F box."""
    c, sch, X, V = _pushed_problem(push)
    prob, frame = c.build_problem(sch, X, V)
    sol = make_solver("daqp-direct").solve(prob)
    assert sol.ok
    assert prob.violation(sol.y) <= 1e-6
    jerk, feet = c.decode(sol.y, frame)
    P = c.pred.A_Z @ c.state + c.pred.B_Z @ jerk
    box = c.support
    tol = 1e-6

    for i in range(c.N):
        a, b = int(sch.row_a[i]), int(sch.row_b[i])
        corners = _support_rectangle_world(_pose(feet, sch, a), box)
        if a != b:
            corners = np.vstack([corners, _support_rectangle_world(_pose(feet, sch, b), box)])
        assert _in_hull(P[i], corners, tol), (i, P[i], corners)
    p = c.params
    assert np.all(np.abs(feet[0] - sch.foot_ref[0]) <= p.stance_epsilon + 1e-9)
    for j in range(1, c.M):
        d = feet[j] - sch.foot_center[j]
        side = sch.foot_side[j]
        if not sch.foot_free[j]:
            assert np.all(np.abs(feet[j] - sch.foot_ref[j]) <= p.stance_epsilon + 1e-9)
            continue
        assert -p.step_backward - 1e-9 <= d[0] <= p.step_forward + 1e-9
        lo, hi = (-p.step_inward, p.step_outward) if side > 0 else (-p.step_outward, p.step_inward)
        assert lo - 1e-9 <= d[1] <= hi + 1e-9


def test_large_push_moves_a_foot_to_its_bound() -> None:
    """A 2 N·s backward push (0.37 m/s, 6.5): the next free foot steps back to the d^F bound
    (40 mm here; the shipped 100 mm is not reached by this push), the stance foot stays."""
    c, sch, X, V = _pushed_problem(
        (-0.37, 0.0), params=load_mpc_params().replace(step_backward=0.04)
    )
    res = c.step(sch, X, V)
    assert res.status == "optimal"
    d = res.feet - sch.foot_center
    print("foot changes [mm]", np.round(d * 1e3, 2).tolist())
    assert np.all(np.abs(res.feet[0] - sch.foot_ref[0]) <= c.params.stance_epsilon + 1e-9)
    j = 1 if sch.foot_free[1] else 2
    assert d[j, 0] == pytest.approx(-c.params.step_backward, abs=1e-6)


def test_state_offset_poses_the_qp_from_the_offset_state_and_integrates_the_model() -> None:
    """``state_offset``: feet and jerk are the QP's for ``x̂ + offset`` (a controller whose
    state *is* that), while the model goes on from ``x̂``: ``x̂_{k+1} = A x̂ + B c⃛_0``."""
    push = (-0.37, 0.0)
    c_true, sch, X, V = _pushed_problem(push)
    c_off, _, _, _ = _pushed_problem()
    x = c_off.state
    offset = np.array([[0.0, 0.0], list(push), [0.0, 0.0]])
    ref = c_true.step(sch, X, V)
    res = c_off.step(sch, X, V, state_offset=offset)
    np.testing.assert_allclose(res.feet, ref.feet, atol=1e-9)
    np.testing.assert_allclose(res.jerk, ref.jerk, atol=1e-6)
    A, B = c_off.pred.A, c_off.pred.B
    np.testing.assert_allclose(res.state_next, A @ x + np.outer(B, res.jerk[0]), atol=1e-12)
    j = 1 if sch.foot_free[1] else 2
    assert res.feet[j, 0] - sch.foot_center[j, 0] < -0.01  # the pushed state steps back
    with pytest.raises(ValueError, match="state_offset"):
        c_off.step(sch, X, V, state_offset=np.full((3, 2), np.nan))


def test_jerk_from_model_keeps_the_offset_feet_and_plans_the_jerk_from_the_model() -> None:
    """``jerk_from_model``: the feet are the offset QP's (as without it); the jerk that drives
    the model is the QP's posed from ``x̂`` with those feet fixed (a controller without offset
    whose feet are held there), so the model's predicted ZMP lies in the support of those feet;
    without an offset nothing changes."""
    push = (-0.37, 0.0)
    on = load_mpc_params().replace(jerk_from_model=True)
    offset = np.array([[0.0, 0.0], list(push), [0.0, 0.0]])
    c_first, sch, X, V = _pushed_problem()
    c_on, _, _, _ = _pushed_problem(params=on)
    x = c_on.state
    first = c_first.step(sch, X, V, state_offset=offset)
    res = c_on.step(sch, X, V, state_offset=offset)
    np.testing.assert_allclose(res.feet, first.feet, atol=1e-9)
    assert np.abs(res.jerk - first.jerk).max() > 1.0  # a different jerk drives the model
    A, B = c_on.pred.A, c_on.pred.B
    np.testing.assert_allclose(res.state_next, A @ x + np.outer(B, res.jerk[0]), atol=1e-12)
    # the same jerk: the QP from x̂ with every free foot's d^F box shrunk onto those feet
    c_fix, _, _, _ = _pushed_problem()
    held = dataclasses.replace(sch, foot_center=first.feet.copy())
    c_fix.params = c_fix.params.replace(
        step_forward=1e-9, step_backward=1e-9, step_outward=1e-9, step_inward=1e-9
    )
    c_fix._cache.clear()  # the cached geometry holds the d^F boxes
    fixed = c_fix.step(held, X, V)
    np.testing.assert_allclose(res.jerk, fixed.jerk, atol=1e-3 * np.abs(fixed.jerk).max())
    assert c_on.counts["model_failed"] == 0
    # no offset: one QP, as without the switch
    c_a, _, _, _ = _pushed_problem(push)
    c_b, _, _, _ = _pushed_problem(push, params=on)
    np.testing.assert_array_equal(c_a.step(sch, X, V).jerk, c_b.step(sch, X, V).jerk)


def test_stage_offset_is_the_tipping_deviation_times_the_gain() -> None:
    """The MPC stage's offset is ``G (c_δ, ċ_δ, 0)`` of its tipping observer (IMU CoM against
    the model CoM the sensors show), ``G`` the gains along/across the stance foot; 0: none."""
    from walk_control.core.mpc_stage import MpcStage
    from walk_control.mpc_loop import NO_FEEDBACK

    p = load_mpc_params().replace(deviation_gain=(2.0, 0.5), deviation_deadband=0.005)
    stage = MpcStage(p, feedback=NO_FEEDBACK)
    off = MpcStage(p.replace(deviation_gain=(0.0, 0.0)), feedback=NO_FEEDBACK)
    assert off.state_offset() is None
    stage.reset(np.zeros(2))
    for _ in range(200):  # the IMU CoM 15 mm ahead in x of a model at rest
        stage.tipping.update(np.array([0.015, 0.0]), np.zeros(2))
    c, v = stage.tipping.deviation
    np.testing.assert_allclose(c, [0.010, 0.0], atol=1e-9)  # 15 mm minus the 5 mm deadband
    np.testing.assert_allclose(stage.state_offset(), [2.0 * c, 2.0 * v, [0.0, 0.0]])
    # stance foot turned by 90°: the x deviation is across it
    np.testing.assert_allclose(
        stage.state_offset(math.pi / 2), [0.5 * c, 0.5 * v, [0.0, 0.0]], atol=1e-12
    )


def test_soft_qp_is_an_exact_penalty() -> None:
    """On a feasible QP the fallback QP needs no slack and has the same optimum."""
    c, sch, X, V = _pushed_problem((-0.2, 0.0))
    hard, _ = c.build_problem(sch, X, V)
    solver = make_solver("daqp-direct")
    a, b = solver.solve(hard), solver.solve(c.soft_problem(hard))
    assert a.ok and b.ok
    slack = b.y[-1] / math.sqrt(c.params.slack_weight)
    print("slack", slack)
    assert slack < 1e-9
    assert np.abs(b.y[:-1] - a.y).max() < 1e-6 * max(1.0, np.abs(a.y).max())


def test_infeasible_qp_detected_and_soft_qp_relaxes_it() -> None:
    """A ZMP row made contradictory on purpose (lo > hi by 4 mm): daqp reports infeasible, the
    soft QP is solved with the ZMP rows relaxed by half of it."""
    c, sch, X, V = _pushed_problem()
    hard, _ = c.build_problem(sch, X, V)
    lo, hi = hard.lo.copy(), hard.hi.copy()
    lo[10] = hi[10] + 0.004
    bad = LdpProblem(hard.f, hard.A, lo, hi, hard.lb, hard.ub)
    solver = make_solver("daqp-direct")
    assert solver.solve(bad).status == "infeasible"
    soft = solver.solve(c.soft_problem(bad))
    assert soft.ok
    assert soft.y[-1] / math.sqrt(c.params.slack_weight) == pytest.approx(0.002, abs=1e-6)


class _Tampering:
    """A backend that makes every hard QP infeasible on purpose (lo > hi in one ZMP row)."""

    def __init__(self, n_hard: int) -> None:
        self.inner = make_solver("daqp-direct")
        self.name = "tampering"
        self.n_hard = n_hard

    def solve(self, problem: LdpProblem, warm=None) -> QpSolution:
        if problem.n == self.n_hard:
            lo = problem.lo.copy()
            lo[3] = problem.hi[3] + 0.01
            problem = LdpProblem(problem.f, problem.A, lo, problem.hi, problem.lb, problem.ub)
        return self.inner.solve(problem, warm)


class _Failing:
    name = "failing"

    def solve(self, problem: LdpProblem, warm=None) -> QpSolution:
        return QpSolution(None, "failed", self.name, 0.0, detail="always fails")


def test_infeasible_qp_takes_the_soft_fallback_with_finite_output() -> None:
    """An infeasible hard QP → the soft QP, counted, cause in the diagnostics, finite state."""
    c, sch, X, V = _pushed_problem()
    c.solver = _Tampering(2 * c.N + 2 * c.M)
    res = c.step(sch, X, V)
    assert res.status == "soft"
    assert "infeasible" in res.cause
    assert np.all(np.isfinite(res.state_next)) and np.all(np.isfinite(res.feet))
    d = c.diagnostics
    print(d)
    assert d["soft"] == 1 and d["infeasible"] == 1 and "infeasible" in d["last_cause"]


def test_failed_solver_applies_the_shifted_previous_solution() -> None:
    """Both QPs fail → the previous plan shifted by one sample; never NaN, never missing."""
    c, sch, X, V = _pushed_problem()
    first = c.step(sch, X, V)
    assert first.status == "optimal"
    c.solver = _Failing()
    state = c.state
    res = c.step(sch, X, V)
    assert res.status == "shifted" and "previous solution shifted" in res.cause
    np.testing.assert_allclose(res.jerk[:-1], first.jerk[1:])
    A, B = c.pred.A, c.pred.B
    np.testing.assert_allclose(res.state_next, A @ state + np.outer(B, first.jerk[1]))
    assert c.diagnostics["shifted"] == 1
    # no previous solution at all: zero jerk, the plan's feet
    c.reset((0.0, 0.0))
    res = c.step(sch, X, V)
    assert res.status == "shifted"
    assert np.all(res.jerk == 0) and np.all(np.isfinite(res.state_next))


def test_bad_inputs_raise_and_leave_the_controller_unchanged() -> None:
    """Non-finite references or errors raise ValueError before anything changes."""
    c, sch, X, V = _pushed_problem()
    before, cycles, k = c.state, c.diagnostics["cycles"], c.sample
    bad = X.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        c.step(sch, bad, V)
    with pytest.raises(ValueError, match="observer_error"):
        c.step(sch, X, V, np.full((3, 2), np.inf))
    with pytest.raises(ValueError, match="shape"):
        c.step(sch, X[:-1], V)
    np.testing.assert_array_equal(c.state, before)
    assert (c.diagnostics["cycles"], c.sample) == (cycles, k)


def test_configurations_are_cached() -> None:
    """The constraint matrix is built once per support configuration: the same schedule twice
    gives the very same matrix, and a steady walk builds none after its first stride (38
    samples per step, left and right)."""
    c, sch, X, V = _pushed_problem()
    a, _ = c.build_problem(sch, X, V)
    b, _ = c.build_problem(sch, X, V)
    assert a.A is b.A
    log = run_mpc_model_walk(lambda t: (0.1, 0.0, 0.0), 6.0)
    a = log.arrays()
    new = a["new_configuration"]
    print(log.diagnostics, "built after 3.5 s:", int(new[a["t"] > 3.5].sum()))
    assert new[a["t"] > 3.5].sum() == 0
    assert log.diagnostics["configurations_cached"] <= 128


# --- closed loop on the LIPM --------------------------------------------------------------------


def _walk(params: MpcParams | None = None, pushes=None, duration=8.0):
    return run_mpc_model_walk(lambda t: (0.1, 0.0, 0.0), duration, pushes, params)


def test_model_walk_keeps_the_zmp_in_the_support_and_tracks_the_plan() -> None:
    """Undisturbed 0.1 m/s: every QP optimal, the CoM advances at 0.1 m/s, the ZMP follows the
    plan's reference (rms ≤ 5 mm), the feet are hardly modified."""
    log = _walk()
    a = log.arrays()
    assert not log.fell
    assert set(log.status) == {"optimal"}
    t = a["t"]
    steady = (t > 3.0) & (t < 7.5)
    v = np.polyfit(t[steady], a["com"][steady, 0], 1)[0]
    rms = np.sqrt(np.mean((a["zmp"][steady] - a["zmp_ref"][steady]) ** 2, axis=0))
    print("v_x", v, "ZMP-ref rms [mm]", rms * 1e3, "modifications", len(log.modifications))
    assert v == pytest.approx(0.1, abs=0.005)
    assert np.all(rms < 5e-3)
    assert len(log.modifications) <= 3


def test_footstep_adaptation_survives_the_push_that_fells_fixed_feet() -> None:
    """Both arms, same 2 N·s backward push (0.37 m/s) at 6 s (6.5): with footstep adaptation the
    walk goes on; with the feet held to the plan (d^F = 0) the capture point runs away."""
    push = {6.0: (-0.37, 0.0)}
    p = load_mpc_params()
    adapt = _walk(p, push)
    fixed = _walk(
        p.replace(step_forward=0.0, step_backward=0.0, step_outward=0.0, step_inward=0.0), push
    )
    print("adapt: fell", adapt.fell, "mods", adapt.modifications[:4])
    print("fixed: fell", fixed.fell, "at", fixed.fall_time)
    assert not adapt.fell and adapt.modifications
    assert min(m[3] for m in adapt.modifications) < -0.01  # a step backwards
    assert fixed.fell and 6.0 < fixed.fall_time < 7.5


def test_model_walk_is_deterministic() -> None:
    """Same inputs, same run (bit for bit)."""
    push = {2.0: (0.0, 0.1)}
    a = _walk(pushes=push, duration=2.5).arrays()
    b = _walk(pushes=push, duration=2.5).arrays()
    for key in ("com", "zmp", "stance"):
        np.testing.assert_array_equal(a[key], b[key])


def test_zmp_params_default_support_used() -> None:
    """The support rectangle is walk.yaml's (one home for the sole's support box); the
    dataclass defaults of the lateral bounds are its FSR values."""
    c = MpcController(MpcParams())
    assert c.support == load_zmp_params()


def test_lateral_zmp_bounds_are_the_mpc_params() -> None:
    """Across the sole the ZMP bounds are ``mpc.zmp_y_inner/outer`` (config: 30/40 mm, the
    sole outline less 10 mm), along it walk.yaml's ``zmp.support_x_*``; invalid values raise."""
    z = load_zmp_params()
    p = load_mpc_params()
    assert (p.zmp_y_inner, p.zmp_y_outer) == (0.030, 0.040)
    c = MpcController(p)
    assert (c.support.support_y_inner, c.support.support_y_outer) == (0.030, 0.040)
    assert (c.support.support_x_min, c.support.support_x_max) == (z.support_x_min, z.support_x_max)
    lo, hi = c._box(np.array([1, -1]))
    np.testing.assert_allclose(lo[:, 1], [-0.030, -0.040])
    np.testing.assert_allclose(hi[:, 1], [0.040, 0.030])
    for bad in ({"zmp_y_inner": -0.01}, {"zmp_y_outer": float("nan")}):
        with pytest.raises(ParameterError):
            MpcParams(**bad)
    with pytest.raises(ParameterError):
        MpcParams(zmp_y_inner=0.0, zmp_y_outer=0.0)


def test_turning_walk_keeps_the_zmp_in_the_turned_feet() -> None:
    """Turning (ω = 0.3 rad/s): the feet are turned, the QP couples x and y; every predicted ZMP
    of the applied plan lies in the support of its (turned) feet, the stance foot stays, all
    QPs optimal."""
    from walk_control.core.mpc_stage import MpcStage
    from walk_control.mpc_loop import NO_FEEDBACK, apply_to_plan

    p = load_mpc_params()
    stage = MpcStage(p, feedback=NO_FEEDBACK)
    planner = WalkPlanner(load_walk_params())
    c = stage.controller
    checked = 0
    for k in range(520):
        cmd = (0.05, 0.0, 0.3)
        out = planner.tick(k, cmd)
        tl = FootTimeline.from_plan(out.plan)
        sch = support_schedule(tl, k, p.horizon_samples, p.footsteps, swing_deadline_samples=5)
        state = c.state
        res, _, mod = stage.plan_step(out.zmp_ref, tl)
        assert res.status == "optimal"
        if mod is not None:
            apply_to_plan(planner, k, mod)
        if k % 20 or k < 260:
            continue
        assert np.ptp(sch.foot_yaw) > 0.05  # turned feet in the horizon
        P = c.pred.A_Z @ state + c.pred.B_Z @ res.jerk
        for i in range(0, c.N, 3):
            a, b = int(sch.row_a[i]), int(sch.row_b[i])

            corners = _support_rectangle_world(_pose(res.feet, sch, a), c.support)
            if a != b:
                other = _support_rectangle_world(_pose(res.feet, sch, b), c.support)
                corners = np.vstack([corners, other])
            assert _in_hull(P[i], corners, 1e-6), (k, i)
        assert np.all(np.abs(res.feet[0] - sch.foot_ref[0]) <= p.stance_epsilon + 1e-9)
        checked += 1
    print("checked cycles", checked, stage.diagnostics)
    assert checked >= 12


def test_com_reference_uses_the_past_references() -> None:
    """X_ref of each cycle = the filter applied to the reference ZMP as it was planned for each
    sample: the past ones from earlier windows (row 0 of each), the rest from this window."""
    from walk_control.core.mpc_stage import MpcStage
    from walk_control.mpc_loop import NO_FEEDBACK

    p = load_mpc_params(overrides={"reference_tail": 30})
    stage = MpcStage(p, feedback=NO_FEEDBACK)
    K_X, K_V = com_reference_filter(p)
    N, T = p.horizon_samples, p.reference_tail
    past: list[np.ndarray] = []
    for k, out in _walk_plans(160):
        w = out.zmp_ref  # samples k .. k + 100
        rows = []
        for j in range(k + 1 - T, k + N + T + 1):
            if j < k:
                rows.append(past[max(j, 0)] if j >= 0 else past[0] if past else w[0])
            else:
                rows.append(w[min(j - k, len(w) - 1)])
        ext = np.array(rows)
        X, V = stage.com_references(w)
        np.testing.assert_allclose(X, K_X @ ext, atol=1e-14)
        np.testing.assert_allclose(V, K_V @ ext, atol=1e-11)
        stage.plan_step(w, FootTimeline.from_plan(out.plan))
        past.append(w[0].copy())


def test_support_margin_that_leaves_no_support_is_refused() -> None:
    """A margin eating the whole support rectangle is a configuration error, not a QP that
    fails every cycle."""
    with pytest.raises(ParameterError, match="support_margin"):
        MpcController(MpcParams(support_margin=0.03))


def test_stage_refuses_a_bad_reference_window_and_walks_on() -> None:
    """A NaN in the reference window: ValueError, the stage unchanged; the next good cycle
    runs as if the bad one had not happened."""
    from walk_control.core.mpc_stage import MpcStage
    from walk_control.mpc_loop import NO_FEEDBACK

    stage = MpcStage(load_mpc_params(), feedback=NO_FEEDBACK)
    ref = MpcStage(load_mpc_params(), feedback=NO_FEEDBACK)
    for k, out in _walk_plans(160):
        tl = FootTimeline.from_plan(out.plan)
        if k == 150:
            bad = out.zmp_ref.copy()
            bad[40, 0] = np.nan
            with pytest.raises(ValueError, match="finite"):
                stage.step(bad, tl, None, "left", np.eye(4), np.eye(4))
            assert stage.k == 150
        a = stage.step(out.zmp_ref, tl, None, "left", np.eye(4), np.eye(4))
        b = ref.step(out.zmp_ref, tl, None, "left", np.eye(4), np.eye(4))
        np.testing.assert_array_equal(a.state_next, b.state_next)


def test_stage_follows_a_catching_step() -> None:
    """A catching step (core/catch_step.py) re-times the next footstep not in the air and
    shifts every later touchdown: the stage's accumulated modifications (the centres of the
    ``d^F`` boxes) and its pending change follow those footsteps to their new touchdown
    samples, so the change is not taken for one the plan refused."""
    from walk_control.core.catch_step import CatchStepParams, decide_catch
    from walk_control.core.mpc_stage import FootModification, MpcStage
    from walk_control.core.stages import PatternStage
    from walk_control.mpc_loop import NO_FEEDBACK

    stage = MpcStage(load_mpc_params(), feedback=NO_FEEDBACK)
    ps = PatternStage(load_walk_params())
    for k in range(401):
        ref, tl = ps.tick(k, (0.1, 0.0, 0.0))
        stage._follow_retiming(tl)
        stage.plan_step(ref, tl)
    r = decide_catch(CatchStepParams(), 400, tl, np.array([-0.05, 0.0]), 0.01)
    assert r is not None
    shift = r.new_touchdown_k - r.touchdown_k
    assert shift < 0
    retimed = (int(r.side), r.touchdown_k)
    later = next(f for f in stage._future if f[1] > r.touchdown_k)
    assert retimed in stage._future
    td = next(kf for kf in tl.keyframes(r.side) if kf.k == r.touchdown_k)
    offset = np.array([-0.02, 0.0])
    stage._mods = {retimed: offset, later: np.array([0.0, 0.01])}
    stage._pending = (FootModification(*retimed, offset), np.array([td.x, td.y]))
    applied = stage.modifications_applied
    ps.retime(*r)
    ref, tl = ps.tick(401, (0.1, 0.0, 0.0))
    stage._follow_retiming(tl)
    assert set(stage._mods) == {(retimed[0], r.new_touchdown_k), (later[0], later[1] + shift)}
    np.testing.assert_array_equal(stage._mods[(retimed[0], r.new_touchdown_k)], offset)
    assert stage._pending is not None and stage._pending[0].k_touchdown == r.new_touchdown_k
    stage._reconcile(tl)  # the plan has the change at the new touchdown: kept
    assert stage.modifications_applied == applied
    res, feet, _ = stage.plan_step(ref, tl)
    assert res.status == "optimal"
    assert any(f.k_touchdown == r.new_touchdown_k for f in feet)


def test_capture_step_gain_shifts_the_footstep_reference() -> None:
    """``capture_step_gain``: with a capture-point deviation the next free footstep moves
    towards it (by about gain · ξ_δ · exp(ω τ), within its ``d^F`` box), with gain 0 the same
    state keeps the planned feet; the QP stays optimal and the stance foot fixed."""
    from walk_control.core.mpc_stage import MpcStage
    from walk_control.mpc_loop import NO_FEEDBACK

    p = load_mpc_params(overrides={"deviation_gain": [0.0, 0.0]})
    gains = (0.0, 0.5, 50.0)  # 50: far beyond the box, the foot stays inside it
    stages = {g: MpcStage(p.replace(capture_step_gain=g), feedback=NO_FEEDBACK) for g in gains}
    moved = {}
    for k, out in _walk_plans(301):
        tl = FootTimeline.from_plan(out.plan)
        for g, s in stages.items():
            if k == 300:
                s.tipping.c = np.array([-0.01, 0.0])  # capture point 1 cm behind the model's
            res, feet, _ = s.plan_step(out.zmp_ref, tl)
            assert res.status == "optimal"
            if k == 300:
                assert np.all(np.abs(res.feet[0] - res.feet_ref[0]) <= p.stance_epsilon + 1e-9)
                moved[g] = feet[0].adapted - feet[0].planned
    assert np.all(np.abs(moved[0]) < 1e-3)
    assert -p.step_backward + 1e-3 < moved[0.5][0] < -0.01 and abs(moved[0.5][1]) < 1e-3
    assert -p.step_backward - 1e-6 <= moved[50.0][0] < moved[0.5][0]
