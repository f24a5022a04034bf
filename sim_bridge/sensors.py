"""Sensor models of the simulated Nao (pure functions of the physics state; no PyBullet).

FSRs: each foot's contact points give a total normal force ``F`` and a centre of pressure
``c`` in the sole frame. ``F`` is spread over the foot's four FSRs by inverting the bilinear
map of the FSR quadrilateral at ``c``: the four weights sum to 1 and reproduce ``c`` exactly,
so the force sum and the CoP (eq. 4.2) are preserved whenever ``c`` lies inside the FSR quad.
Outside it the bilinear coordinates are clamped to [0, 1]: the force sum is still exact and
the FSR CoP is the nearest point of the quad's boundary (a real FSR array cannot see a CoP
outside its sensors either).

IMU: specific force ``R^T (a - g)`` (+9.81 z when level and still), angular velocity in the
IMU frame, orientation in the world (quaternion x, y, z, w).
"""

from __future__ import annotations

import numpy as np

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
