"""Sensor models of the simulated Nao (pure functions of the physics state; no PyBullet).

FSRs: each foot's contact points give a total normal force ``F`` and a centre of pressure
``c`` in the sole frame. ``F`` is spread over the foot's four FSRs by inverting the bilinear
map of the FSR quadrilateral at ``c``: the four weights sum to 1 and reproduce ``c`` exactly,
so the force sum and the CoP (eq. 4.2) are preserved whenever ``c`` lies inside the FSR quad.
Outside it the bilinear coordinates are clamped to [0, 1]: the force sum is still exact and
the FSR CoP is the nearest point of the quad's boundary (a real FSR array cannot see a CoP
outside its sensors either).

IMU: specific force ``R^T (a - g)`` (+9.81 z when level and still), angular velocity in the
IMU frame, orientation in the world (quaternion x, y, z, w); Gaussian noise per sample and a
constant bias drawn at reset (``ImuParams``). Encoders: Gaussian noise on the joint angles.

Every random number comes from the world's one generator, drawn in a fixed order per sample
(encoders, gyro, accelerometer, then the FSRs left, right): same seed, same run.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from sim_bridge.params import ImuParams
from walk_control.core.rotations import rotation_to_quaternion

# FSR order inside one foot: FL, FR, RL, RR (as robot_model.LEFT_FSR_FRAMES).


def bilinear_coordinates(quad: np.ndarray, point: np.ndarray, iterations: int = 10) -> np.ndarray:
    """(u, v) with ``P(u, v) = point`` for the quad FL, FR, RL, RR (rows, x-y).

    ``u`` runs right → left, ``v`` rear → front:
    ``P = (1-u)(1-v) RR + u(1-v) RL + (1-u) v FR + u v FL``. Newton's method from the centre;
    the FSR quads are nearly rectangular, so two or three iterations reach 1e-12 m.
    """
    (flx, fly), (frx, fry), (rlx, rly), (rrx, rry) = (tuple(map(float, r)) for r in quad)
    px, py = float(point[0]), float(point[1])
    u = v = 0.5
    for _ in range(iterations):
        a, b, c, d = (1 - u) * (1 - v), u * (1 - v), (1 - u) * v, u * v
        ex = a * rrx + b * rlx + c * frx + d * flx - px
        ey = a * rry + b * rly + c * fry + d * fly - py
        if abs(ex) < 1e-13 and abs(ey) < 1e-13:
            break
        jux = (1 - v) * (rlx - rrx) + v * (flx - frx)
        juy = (1 - v) * (rly - rry) + v * (fly - fry)
        jvx = (1 - u) * (frx - rrx) + u * (flx - rlx)
        jvy = (1 - u) * (fry - rry) + u * (fly - rly)
        det = jux * jvy - jvx * juy
        u -= (jvy * ex - jvx * ey) / det
        v -= (-juy * ex + jux * ey) / det
    return np.array([u, v])


def bilinear_weights(uv: np.ndarray) -> np.ndarray:
    """Weights of FL, FR, RL, RR for bilinear coordinates ``uv`` (sum 1)."""
    u, v = uv
    return np.array([u * v, (1 - u) * v, u * (1 - v), (1 - u) * (1 - v)])


def distribute_to_fsrs(total: float, cop: np.ndarray, quad: np.ndarray) -> np.ndarray:
    """Four FSR forces [N] (≥ 0) carrying ``total`` at ``cop`` (clamped to the quad)."""
    if not (total > 0.0):
        return np.zeros(4)
    uv = np.clip(bilinear_coordinates(quad, np.asarray(cop, dtype=float)), 0.0, 1.0)
    return total * bilinear_weights(uv)


def cop_from_fsrs(forces: np.ndarray, positions: np.ndarray) -> tuple[float, np.ndarray]:
    """Total force and CoP ``Σ f_i p_i / Σ f_i`` of FSRs at ``positions`` (eq. 4.2)."""
    total = float(np.sum(forces))
    if total <= 1e-9:
        return 0.0, np.zeros(2)
    return total, (forces @ positions) / total


def contact_cop(forces: np.ndarray, points: np.ndarray) -> tuple[float, np.ndarray]:
    """Total normal force and CoP of contact points (x-y in the sole frame)."""
    if len(forces) == 0:
        return 0.0, np.zeros(2)
    return cop_from_fsrs(np.asarray(forces), np.asarray(points).reshape(-1, 2))


def specific_force(R: np.ndarray, acc_world: np.ndarray, gravity: float) -> np.ndarray:
    """Accelerometer reading ``R^T (a - g)`` with ``g = (0, 0, -gravity)``."""
    return R.T @ (np.asarray(acc_world) + np.array([0.0, 0.0, gravity]))


def unit_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of rotation matrix ``R`` (w ≥ 0)."""
    q = np.array(rotation_to_quaternion(R))
    return q / np.linalg.norm(q)


def encoder_angles(q: np.ndarray, noise: float, rng: np.random.Generator) -> np.ndarray:
    """Measured joint angles [rad]: the true ones plus noise of std ``noise``."""
    if noise > 0:
        q = q + rng.normal(0, noise, q.shape)
    return q


def imu_biases(imu: ImuParams, rng: np.random.Generator) -> tuple[np.ndarray | float, ...]:
    """The constant gyro and accelerometer biases of one run (drawn at reset; 0 without)."""
    gyro = rng.normal(0, imu.gyro_bias, 3) if imu.gyro_bias else 0.0
    acc = rng.normal(0, imu.acc_bias, 3) if imu.acc_bias else 0.0
    return gyro, acc


def imu_reading(
    R_imu: np.ndarray,
    angular_velocity: np.ndarray,
    acc_world: np.ndarray,
    gravity: float,
    biases: Sequence[np.ndarray | float],
    imu: ImuParams,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(orientation x, y, z, w; gyro [rad/s]; accelerometer [m/s²]) of an IMU with rotation
    ``R_imu`` in the world, world angular velocity and IMU-point acceleration."""
    gyro = R_imu.T @ angular_velocity + biases[0]
    acc = specific_force(R_imu, acc_world, gravity) + biases[1]
    if imu.gyro_noise > 0:
        gyro = gyro + rng.normal(0, imu.gyro_noise, 3)
    if imu.acc_noise > 0:
        acc = acc + rng.normal(0, imu.acc_noise, 3)
    return unit_quaternion(R_imu), gyro, acc


def foot_contacts(
    contacts: Iterable[tuple[int, Sequence[float], Sequence[float], float]],
    foot_links: Sequence[int],
    sole_poses: Sequence[tuple[np.ndarray, np.ndarray]],
) -> tuple[list[list[float]], list[list[np.ndarray]]]:
    """Per foot the normal forces [N] (along the sole's z, > 0 only) and the points (x-y in the
    sole frame [m]) of the robot's contacts ``(link, world point, normal, normal force)``."""
    forces: list[list[float]] = [[], []]
    points: list[list[np.ndarray]] = [[], []]
    for link, point, n, normal_force in contacts:
        if link == foot_links[0]:
            k = 0
        elif link == foot_links[1]:
            k = 1
        else:
            continue
        pos, R = sole_poses[k]
        fn = normal_force * (n[0] * R[0, 2] + n[1] * R[1, 2] + n[2] * R[2, 2])
        if fn <= 0:
            continue
        forces[k].append(fn)
        points[k].append((R.T @ (np.array(point) - pos))[:2])
    return forces, points


def fsr_readings(
    forces: Sequence[Sequence[float]],
    points: Sequence[Sequence[np.ndarray]],
    quads: Sequence[np.ndarray],
    noise: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The eight FSRs from the feet's contacts (:func:`foot_contacts`), FSR quads per foot:
    ``(fsr (8,), FSR total (2,), FSR CoP (2, 2), contact total (2,), contact CoP (2, 2))``."""
    fsr = np.zeros(8)
    totals = np.zeros(2)
    cops = np.zeros((2, 2))
    c_tot = np.zeros(2)
    c_cop = np.zeros((2, 2))
    for k in range(2):
        quad = quads[k]
        c_tot[k], c_cop[k] = contact_cop(np.array(forces[k]), np.array(points[k]))
        f = distribute_to_fsrs(c_tot[k], c_cop[k], quad)
        if noise > 0:
            f = np.maximum(f + rng.normal(0, noise, 4), 0.0)
        fsr[4 * k : 4 * k + 4] = f
        totals[k], cops[k] = cop_from_fsrs(f, quad)
    return fsr, totals, cops, c_tot, c_cop
