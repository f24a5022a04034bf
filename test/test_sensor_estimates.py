"""Sensor estimates on synthetic inputs: FSR CoP (eq. 4.2), accelerometer ZMP (eq. 2.1),
CoM from the IMU (Fig. 4.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from walk_control.core.kinematics import NaoKinematics
from walk_control.core.params import ParameterError
from walk_control.core.sensor_estimates import (
    SensorEstimateParams,
    com_from_imu,
    orientation_matrix,
    zmp_from_accelerometer,
    zmp_from_fsr,
)
from walk_control.core.walking_pose import initial_walking_pose

G = 9.81
C_Z = 0.26


@pytest.fixture(scope="module")
def kin() -> NaoKinematics:
    return NaoKinematics()


def _rz(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def _ry(a: float) -> np.ndarray:
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def _rx(a: float) -> np.ndarray:
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def _pose(R: np.ndarray, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def _equilibrium_forces(r: np.ndarray, total: float, cop: np.ndarray) -> np.ndarray:
    """Forces ≥ 0 on the 4 sensors ``r`` (sole frame) in static equilibrium with a load
    ``total`` [N] whose centre of pressure is ``cop``: Σf = F, Σ f r = F cop."""
    A = np.vstack([np.ones(4), r[:, 0], r[:, 1]])
    b = total * np.array([1.0, cop[0], cop[1]])
    f = np.linalg.lstsq(A, b, rcond=None)[0]
    assert np.all(f >= 0), f
    return f


def test_fsr_static_lean_single_foot(kin: NaoKinematics) -> None:
    """A static lean onto the left forefoot: the CoP of the equilibrium loads, in the world."""
    r = kin.fsr_positions_in_sole("left")
    cop_sole = np.array([0.035, 0.004])
    forces = np.zeros(8)
    forces[:4] = _equilibrium_forces(r, kin.total_mass * G, cop_sole)
    left = _pose(_rz(0.4), (0.3, 0.12, 0.0))
    right = _pose(np.eye(3), (0.25, -0.05, 0.0))
    p = zmp_from_fsr(forces, left, right)
    expected = (left @ np.array([*cop_sole, 0.0, 1.0]))[:2]
    print("forces", np.round(forces, 3), "ZMP", p, "expected", expected)
    np.testing.assert_allclose(p, expected, atol=1e-12)
    # one foot only gives the same; the other foot alone is unloaded -> None
    np.testing.assert_allclose(zmp_from_fsr(forces, left, right, feet="left"), expected)
    assert zmp_from_fsr(forces, left, right, feet="right") is None


def test_fsr_double_support(kin: NaoKinematics) -> None:
    """Double support: force-weighted mean of the two feet's CoPs, each via its planned pose."""
    rl, rr = kin.fsr_positions_in_sole("left"), kin.fsr_positions_in_sole("right")
    FL, FR = 30.0, 22.0
    cl, cr = np.array([0.01, -0.002]), np.array([-0.005, 0.003])
    forces = np.concatenate([_equilibrium_forces(rl, FL, cl), _equilibrium_forces(rr, FR, cr)])
    left = _pose(_rz(-0.2), (0.1, 0.06, 0.0))
    right = _pose(_rz(0.1), (0.05, -0.05, 0.0))
    pl = (left @ np.array([*cl, 0, 1]))[:2]
    pr = (right @ np.array([*cr, 0, 1]))[:2]
    expected = (FL * pl + FR * pr) / (FL + FR)
    p = zmp_from_fsr(forces, left, right)
    print("double support ZMP", p, "expected", expected)
    np.testing.assert_allclose(p, expected, atol=1e-12)


def test_fsr_rejections(kin: NaoKinematics) -> None:
    """Too little load or non-finite readings: None; negative readings count as zero."""
    T = np.eye(4)
    assert zmp_from_fsr(np.full(8, 0.5), T, T, min_total_force=5.0) is None
    bad = np.full(8, 5.0)
    bad[2] = float("nan")
    assert zmp_from_fsr(bad, T, T) is None
    f = np.zeros(8)
    f[0], f[1] = 10.0, -3.0
    r = kin.fsr_positions_in_sole("left")
    np.testing.assert_allclose(zmp_from_fsr(f, T, T), r[0, :2])
    with pytest.raises(ValueError, match="shape"):
        zmp_from_fsr(np.zeros(4), T, T)


@pytest.mark.parametrize("orientation", ["level", "tilted"])
def test_accelerometer_zmp_lipm_motion(orientation: str) -> None:
    """LIPM motion c̈ = g/c_z (c − p): the accelerometer ZMP gives back p for any torso tilt."""
    R = np.eye(3) if orientation == "level" else _rz(0.7) @ _ry(0.15) @ _rx(-0.1)
    p_true = np.array([0.02, -0.01])
    omega2 = G / C_Z
    worst = 0.0
    for t in np.linspace(0.0, 0.5, 11):
        # analytic LIPM solution: c(t) - p = (c0 - p) cosh(ωt) + v0/ω sinh(ωt)
        w = math.sqrt(omega2)
        c = (
            p_true
            + np.array([0.01, 0.03]) * math.cosh(w * t)
            + np.array([0.1, -0.2]) / w * (math.sinh(w * t))
        )
        acc_world = np.array([*(omega2 * (c - p_true)), 0.0])
        specific_force_torso = R.T @ (acc_world + np.array([0.0, 0.0, G]))  # +g on z at rest
        p = zmp_from_accelerometer(specific_force_torso, R, np.array([*c, C_Z]), C_Z, G)
        worst = max(worst, float(np.abs(p - p_true).max()))
    print(f"{orientation}: max |p - p_true| along the LIPM motion = {worst:.2e} m")
    assert worst < 1e-12


def test_accelerometer_zmp_at_rest_and_quaternion() -> None:
    """At rest the ZMP is below the CoM, for a quaternion (x, y, z, w) orientation as well."""
    half = 0.5 * 0.3  # 0.3 rad about x
    quat = np.array([math.sin(half), 0.0, 0.0, math.cos(half)])
    R = orientation_matrix(quat)
    np.testing.assert_allclose(R, _rx(0.3), atol=1e-15)
    f = R.T @ np.array([0.0, 0.0, G])
    p = zmp_from_accelerometer(f, quat, np.array([0.1, 0.2, C_Z]), C_Z, G)
    print("at rest, tilted 0.3 rad:", p)
    np.testing.assert_allclose(p, [0.1, 0.2], atol=1e-12)
    # forward acceleration of 1 m/s² moves the ZMP back by c_z/g
    p = zmp_from_accelerometer(np.array([1.0, 0.0, G]), np.eye(3), np.zeros(2), C_Z, G)
    np.testing.assert_allclose(p, [-C_Z / G, 0.0], atol=1e-15)
    assert zmp_from_accelerometer(np.array([np.nan, 0, G]), np.eye(3), np.zeros(2), C_Z) is None


@pytest.fixture(scope="module")
def stance(kin: NaoKinematics):
    q = initial_walking_pose(C_Z)
    q["LHipRoll"] += 0.05  # CoM not exactly above the sole origin
    q["LHipPitch"] -= 0.08
    st = kin.state(q)
    return st.com_in_sole("left"), st.sole_in_torso["left"]


@pytest.mark.parametrize("theta", [0.0, 0.05, -0.1, 0.3])
def test_com_from_imu_pitch_matches_fig_4_2(stance, theta: float) -> None:
    """Pitch θ about the stance foot: x = x0 cos θ + h sin θ, y unchanged, height c_z;
    an IMU yaw offset changes nothing."""
    c_s, S = stance
    plan = _pose(np.eye(3), (0.2, 0.05, 0.0))
    R_pred = plan[:3, :3] @ S[:3, :3].T
    R_meas = _rz(0.25) @ _ry(theta) @ R_pred  # tilt about world y (+ IMU yaw drift)
    c = com_from_imu(c_s, S, R_meas, plan, C_Z)
    x0, y0, h = c_s
    expected = np.array([0.2 + x0 * math.cos(theta) + h * math.sin(theta), 0.05 + y0, C_Z])
    print(f"theta {theta:+.2f}: IMU CoM {np.round(c, 6)}, expected {np.round(expected, 6)}")
    np.testing.assert_allclose(c, expected, atol=1e-12)


def test_com_from_imu_roll_and_yawed_plan(stance) -> None:
    """Roll φ about the (yawed) stance foot's x-axis: y' = y0 cos φ − h sin φ in the foot frame."""
    c_s, S = stance
    yaw, phi = 0.6, 0.12
    plan = _pose(_rz(yaw), (-0.1, 0.3, 0.01))
    R_pred = plan[:3, :3] @ S[:3, :3].T
    axis_x = plan[:3, :3] @ _rx(phi) @ plan[:3, :3].T  # roll about the foot's x in the world
    c = com_from_imu(c_s, S, axis_x @ R_pred, plan, C_Z)
    x0, y0, h = c_s
    local = np.array([x0, y0 * math.cos(phi) - h * math.sin(phi)])
    expected_xy = plan[:2, 3] + _rz(yaw)[:2, :2] @ local
    print("roll: IMU CoM", c, "expected xy", expected_xy)
    np.testing.assert_allclose(c[:2], expected_xy, atol=1e-12)
    assert abs(c[2] - (0.01 + C_Z)) < 1e-15


def test_com_from_imu_rejects_nan(stance) -> None:
    c_s, S = stance
    assert com_from_imu(c_s, S, np.full(4, np.nan), np.eye(4), C_Z) is None
    assert com_from_imu(c_s * np.nan, S, np.eye(3), np.eye(4), C_Z) is None


def test_params() -> None:
    assert SensorEstimateParams.from_file() == SensorEstimateParams()
    with pytest.raises(ParameterError, match="gravity"):
        SensorEstimateParams(gravity=float("nan"))
