"""Leg IK: IK ∘ FK round trip with the coupled HipYawPitch, coupling rule, bad targets."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from walk_control.core.kinematics import NaoKinematics
from walk_control.core.leg_ik import LegIK, LegIKParams
from walk_control.core.params import ParameterError
from walk_control.core.robot_model import LEFT_LEG_JOINTS, LEG_JOINTS, RIGHT_LEG_JOINTS

N_ROUND_TRIP = 10_000


@pytest.fixture(scope="module")
def kin() -> NaoKinematics:
    return NaoKinematics()


@pytest.fixture(scope="module")
def ik(kin: NaoKinematics) -> LegIK:
    return LegIK(kin)


def _random_leg_configs(kin: NaoKinematics, n: int, seed: int) -> np.ndarray:
    """(n, 12) uniform within the URDF limits, equal HipYawPitch, knee on the ≥ 0 branch."""
    rng = np.random.default_rng(seed)
    q = np.empty((n, len(LEG_JOINTS)))
    for k, name in enumerate(LEG_JOINTS):
        lo, hi = kin.joint_limits[name]
        if name.endswith("KneePitch"):
            lo = 0.0
        q[:, k] = rng.uniform(lo, hi, n)
    q[:, 6] = q[:, 0]  # RHipYawPitch = LHipYawPitch (one motor)
    return q


def _soles(kin: NaoKinematics, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pinocchio FK of the two soles for each row of q (LEG_JOINTS order)."""
    m = kin.model
    d = m.createData()
    idx = [kin.joint_index(n) for n in LEG_JOINTS]
    fl, fr = m.getFrameId("l_sole"), m.getFrameId("r_sole")
    qv = np.zeros(m.nq)
    L = np.empty((len(q), 4, 4))
    R = np.empty((len(q), 4, 4))
    for i, row in enumerate(q):
        qv[idx] = row
        pin.forwardKinematics(m, d, qv)
        L[i] = pin.updateFramePlacement(m, d, fl).homogeneous
        R[i] = pin.updateFramePlacement(m, d, fr).homogeneous
    return L, R


def _pose_errors(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pos = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)
    rot = np.array(
        [np.linalg.norm(pin.log3(a[:3, :3].T @ b[:3, :3])) for a, b in zip(A, B, strict=True)]
    )
    return pos, rot


def test_round_trip_batch(kin: NaoKinematics, ik: LegIK) -> None:
    """IK(FK(q)) gives both sole poses (< 1e-6 m / rad): 10,000 random poses with hip yaw."""
    q = _random_leg_configs(kin, N_ROUND_TRIP, seed=11)
    L, R = _soles(kin, q)
    angles, ok = ik.solve_batch(L, R)
    L2, R2 = _soles(kin, angles)
    pl, rl = _pose_errors(L, L2)
    pr, rr = _pose_errors(R, R2)
    lo = np.array([kin.joint_limits[n][0] for n in LEG_JOINTS])
    hi = np.array([kin.joint_limits[n][1] for n in LEG_JOINTS])
    print(
        f"batch round trip over {N_ROUND_TRIP}:"
        f" max position error {max(pl.max(), pr.max()):.2e} m,"
        f" max orientation error {max(rl.max(), rr.max()):.2e} rad,"
        f" max |q - q_in| {np.abs(angles - q).max():.2e} rad,"
        f" hip yaw range [{q[:, 0].min():.2f}, {q[:, 0].max():.2f}] rad"
    )
    assert max(pl.max(), pr.max()) < 1e-6
    assert max(rl.max(), rr.max()) < 1e-6
    assert np.all(angles[:, 0] == angles[:, 6]), "HipYawPitch coupling not exact"
    assert np.all(angles >= lo) and np.all(angles <= hi)
    # flagged only where the crossing check fires (random legs do cross)
    lateral_ok = _lateral(L, R) >= ik.params.min_foot_separation
    print(f"reachable flags: {ok.sum()} / {len(ok)}, feet not crossing: {lateral_ok.sum()}")
    assert np.array_equal(ok, lateral_ok)


def _lateral(L: np.ndarray, R: np.ndarray) -> np.ndarray:
    yl = np.arctan2(L[:, 1, 0], L[:, 0, 0])
    yr = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    ym = np.arctan2(np.sin(yl) + np.sin(yr), np.cos(yl) + np.cos(yr))
    d = L[:, :3, 3] - R[:, :3, 3]
    return -np.sin(ym) * d[:, 0] + np.cos(ym) * d[:, 1]


def test_round_trip_scalar_matches_batch(kin: NaoKinematics, ik: LegIK) -> None:
    """The per-cycle (float) path gives the batch path's angles and reaches the poses."""
    q = _random_leg_configs(kin, 2000, seed=12)
    L, R = _soles(kin, q)
    angles, ok = ik.solve_batch(L, R)
    worst = 0.0
    for i in range(len(q)):
        res = ik.solve(L[i], R[i])
        assert res.angles["LHipYawPitch"] == res.angles["RHipYawPitch"]
        assert res.reachable == bool(ok[i]), (res.reasons, i)
        worst = max(worst, float(np.abs(res.array - angles[i]).max()))
        worst = max(worst, float(np.abs(res.array - q[i]).max()))
    print(f"scalar vs batch vs input angles, 2000 poses: max difference {worst:.2e} rad")
    assert worst < 1e-7


def test_initial_like_pose_is_reachable(kin: NaoKinematics, ik: LegIK) -> None:
    """Flat feet under the hips, slightly bent knees: reachable, symmetric, no yaw."""
    L, R = np.eye(4), np.eye(4)
    L[:3, 3] = (0.0, 0.05, -0.30)
    R[:3, 3] = (0.0, -0.05, -0.30)
    res = ik.solve(L, R)
    print(res)
    assert res.reachable and not res.reasons
    assert abs(res.angles["LHipYawPitch"]) < 1e-12
    for a, b in zip(LEFT_LEG_JOINTS[1:], RIGHT_LEG_JOINTS[1:], strict=True):
        sign = -1.0 if "Roll" in a else 1.0
        assert abs(res.angles[a] - sign * res.angles[b]) < 1e-12


def _yawed(yaw: float, p: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
    T[:3, 3] = p
    return T


def test_turning_in_place_uses_hip_yaw_pitch(kin: NaoKinematics, ik: LegIK) -> None:
    """Feet yawed apart symmetrically (turning): exact, via the shared HipYawPitch."""
    L = _yawed(0.3, (0.0, 0.06, -0.29))
    R = _yawed(-0.3, (0.0, -0.06, -0.29))
    res = ik.solve(L, R)
    st = kin.state(res.angles)
    err = max(
        np.abs(st.sole_in_torso["left"] - L).max(), np.abs(st.sole_in_torso["right"] - R).max()
    )
    print(f"turn 0.3 rad: HipYawPitch {res.angles['LHipYawPitch']:.4f}, pose error {err:.1e}")
    assert res.reachable and err < 1e-9
    assert res.angles["LHipYawPitch"] < -0.2  # feet turned outwards need negative yaw-pitch


def test_inconsistent_yaws_follow_the_documented_rule(kin: NaoKinematics, ik: LegIK) -> None:
    """Both feet yawed the same way: shared angle = mean of the legs' own; position and sole
    plane exact, the yaw left over is reported and flags the target."""
    L = _yawed(0.2, (0.01, 0.05, -0.29))
    R = _yawed(0.2, (0.01, -0.05, -0.29))
    res = ik.solve(L, R)
    q0l, q0r = res.hip_yaw_pitch_per_leg
    assert abs(res.angles["LHipYawPitch"] - 0.5 * (q0l + q0r)) < 1e-12
    st = kin.state(res.angles)
    for side, T in (("left", L), ("right", R)):
        A = st.sole_in_torso[side]
        assert np.linalg.norm(A[:3, 3] - T[:3, 3]) < 1e-9
        assert np.linalg.norm(A[:3, 2] - T[:3, 2]) < 1e-9  # sole normal kept
        achieved_yaw = math.atan2(A[1, 0], A[0, 0])
        print(f"{side}: requested yaw 0.2, achieved {achieved_yaw:.4f}")
    print("yaw residuals", res.yaw_residual, "per-leg q0", res.hip_yaw_pitch_per_leg)
    assert not res.reachable and "yaw_coupling" in res.reasons
    assert abs(res.yaw_residual[0]) > 0.05 and abs(res.yaw_residual[1]) > 0.05


def test_hip_yaw_from_one_leg(kin: NaoKinematics, ik: LegIK) -> None:
    """hip_yaw_from='left': the left sole is exact, the right carries the yaw residual."""
    L = _yawed(0.25, (0.03, 0.05, -0.28))
    R = _yawed(-0.1, (-0.02, -0.06, -0.30))
    res = ik.solve(L, R, hip_yaw_from="left")
    st = kin.state(res.angles)
    err_l = np.abs(st.sole_in_torso["left"] - L).max()
    print(f"left exact to {err_l:.1e}; yaw residuals {res.yaw_residual}")
    assert err_l < 1e-9 and abs(res.yaw_residual[0]) < 1e-9 and abs(res.yaw_residual[1]) > 1e-3
    assert res.angles["LHipYawPitch"] == res.hip_yaw_pitch_per_leg[0]
    with pytest.raises(ValueError, match="hip_yaw_from"):
        ik.solve(L, R, hip_yaw_from="both")


def _assert_safe(kin: NaoKinematics, res) -> None:
    for name, v in res.angles.items():
        lo, hi = kin.joint_limits[name]
        assert math.isfinite(v) and lo <= v <= hi, (name, v)
    assert res.angles["LHipYawPitch"] == res.angles["RHipYawPitch"]


def test_too_far_gives_straight_leg_towards_target(kin: NaoKinematics, ik: LegIK) -> None:
    """A sole 0.5 m below the torso: flag, straight knee, leg pointing at the target."""
    L, R = np.eye(4), np.eye(4)
    L[:3, 3] = (0.05, 0.05, -0.5)
    R[:3, 3] = (0.0, -0.05, -0.30)
    res = ik.solve(L, R)
    print(res.reasons, res.angles["LKneePitch"])
    assert not res.reachable and "too_far_left" in res.reasons
    _assert_safe(kin, res)
    assert res.angles["LKneePitch"] == 0.0
    ankle = kin.frame_pose_in_torso(res.angles, "l_ankle")[:3, 3]
    hip = np.array([0.0, 0.05, -0.085])
    target = L[:3, 3] + [0, 0, 0.04511]
    u, v = ankle - hip, target - hip
    angle = math.atan2(float(np.linalg.norm(np.cross(u, v))), float(u @ v))
    print(f"leg direction vs target direction: {angle:.2e} rad")
    assert angle < 1e-9


@pytest.mark.parametrize(
    ("name", "left_p", "right_p", "reason"),
    [
        ("too close", (0.0, 0.05, -0.12), (0.0, -0.05, -0.3), "too_close_left"),
        ("crossing", (0.0, -0.03, -0.28), (0.0, 0.03, -0.28), "crossing"),
        ("sideways limit", (0.0, 0.25, -0.2), (0.0, -0.05, -0.3), "limit_LHipRoll"),
    ],
)
def test_degenerate_targets_flagged(kin: NaoKinematics, ik: LegIK, name, left_p, right_p, reason):
    """Unreachable / degenerate targets: flag with the reason, finite angles within limits."""
    L, R = np.eye(4), np.eye(4)
    L[:3, 3] = left_p
    R[:3, 3] = right_p
    res = ik.solve(L, R)
    print(name, res.reasons)
    assert not res.reachable and reason in res.reasons
    _assert_safe(kin, res)
    angles, ok = ik.solve_batch(L[None], R[None])
    assert not ok[0] and np.all(np.isfinite(angles))


def test_non_finite_input_returns_previous_solution(kin: NaoKinematics) -> None:
    """NaN in a target: flag and the previous valid angles (default pose before any)."""
    ik = LegIK(kin)
    bad = np.eye(4)
    bad[0, 3] = float("nan")
    first = ik.solve(bad, np.eye(4))
    assert not first.reachable and first.reasons == ("non_finite_input",)
    assert all(v == 0.0 for v in first.angles.values())
    L, R = np.eye(4), np.eye(4)
    L[:3, 3] = (0.02, 0.05, -0.29)
    R[:3, 3] = (0.02, -0.05, -0.29)
    good = ik.solve(L, R)
    again = ik.solve(L, np.full((4, 4), np.inf))
    assert not again.reachable and again.angles == good.angles
    _assert_safe(kin, again)
    angles, ok = ik.solve_batch(np.stack([L, bad]), np.stack([R, R]))
    print("batch with NaN row:", ok, angles[1])
    assert ok[0] and not ok[1] and np.all(angles[1] == 0.0)


def test_garbage_matrices_never_give_nan(kin: NaoKinematics) -> None:
    """Random finite 4×4 garbage (scales 1e-300 … 1e300, zero rotations): finite, in limits."""
    ik = LegIK(kin)
    rng = np.random.default_rng(8)
    flagged = 0
    for i in range(400):
        L = rng.normal(size=(4, 4)) * 10.0 ** rng.integers(-300, 300)
        R = rng.normal(size=(4, 4)) * (1.0 if i % 2 else 10.0 ** rng.integers(-300, 300))
        if i % 5 == 0:
            L[:3, :3] = 0.0
        res = ik.solve(L, R)
        _assert_safe(kin, res)
        flagged += not res.reachable
        angles, _ = ik.solve_batch(L[None], R[None])
        assert np.all(np.isfinite(angles))
    print(f"garbage targets flagged: {flagged}/400")
    assert flagged == 400


def test_params_validation() -> None:
    """Bad IK parameters are refused with the parameter's name."""
    with pytest.raises(ParameterError, match="yaw_tolerance"):
        LegIKParams(yaw_tolerance=float("nan"))
    with pytest.raises(ParameterError, match="min_foot_separation"):
        LegIKParams(min_foot_separation=-1.0)
    assert LegIKParams.from_file() == LegIKParams()
