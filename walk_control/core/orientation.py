"""Orientation controller (dissertation 5.5): tilted torso → adapted foot poses and CoM height.

Two phases (Fig. 5.6):

1. While the swing foot is in the air it is rotated about the stance foot's origin by the
   inverse of the measured torso tilt ``φ = (φ_x, φ_y)`` (roll, pitch): after the robot's tilt
   about its stance foot the foot is then as high above the ground as planned, and its
   orientation gets ``−φ`` so that it stays parallel to the ground (the dissertation names
   ``−φ_y``; roll is treated the same way, ``compensate_roll``).
2. At touchdown (start of DS) the tilt ``φ_f`` measured then is stored. During that DS and the
   following SS the feet on the ground are adapted "as before" with ``φ_f · λ1^{t_s}``
   (``t_s ∈ ℕ0`` the time index within the current step = control samples since touchdown, as
   in the dissertation; ``λ1 < 1``), so the torso is straightened gradually instead of at
   once; the CoM height is ``c_z − λ2 |φ_f|`` (the dissertation's ``c_z − φ_f λ2`` with the
   tilt magnitude so that a tilt to either side lowers it), decaying with the same
   ``λ1^{t_s}`` when ``lower_com_decays`` ("für kurze Zeit", 5.5).

Experiments (6.5) use ``λ1 = 0.7``, ``λ2 = 0.1``. Poses are 6-D ``(x, y, z, roll, pitch, yaw)``
with ``R = Rz(yaw) Ry(pitch) Rx(roll)``; the tilt is ``R_φ = Ry(φ_y) Rx(φ_x)``.
Non-finite tilt measurements count as zero tilt (never NaN towards the joints). Our addition:
after lift-off the swing foot's tilt blends from the stored to the measured one within
``swing_blend`` seconds, so the command does not jump when phase 1 takes over.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from walk_control.core.params import (
    ParameterError,
    from_mapping,
    require_nonnegative,
    require_positive,
    walk_section,
)
from walk_control.core.rotations import euler_to_rotation, floats6, rotation_to_euler

SECTION = "swing_leg"
PREFIX = "orientation."


@dataclass(frozen=True)
class OrientationParams:
    """λ1, λ2 of 5.5 and safety limits."""

    lambda1: float = field(
        default=0.7, metadata={"doc": "decay per control sample of the stored tilt, 0 <= λ1 < 1"}
    )
    lambda2: float = field(default=0.1, metadata={"doc": "[m/rad] CoM lowering per tilt"})
    compensate_roll: bool = field(
        default=True, metadata={"doc": "also compensate φ_x (the dissertation names φ_y)"}
    )
    lower_com_decays: bool = field(
        default=True, metadata={"doc": "decay the CoM lowering with λ1^t_s too"}
    )
    max_tilt: float = field(
        default=0.6, metadata={"doc": "[rad] measured tilts are clipped to this (per axis)"}
    )
    swing_blend: float = field(
        default=0.05,
        metadata={"doc": "[s] after lift-off, blend from the stored to the measured tilt"},
    )
    enabled: bool = True

    def __post_init__(self) -> None:
        if not (0.0 <= self.lambda1 < 1.0):
            raise ParameterError(f"lambda1 must be in [0, 1), got {self.lambda1!r}")
        require_nonnegative("lambda2", self.lambda2)
        require_positive("max_tilt", self.max_tilt)
        require_nonnegative("swing_blend", self.swing_blend)
        for name in ("compensate_roll", "lower_com_decays", "enabled"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(f"{name} must be a bool, got {getattr(self, name)!r}")


def compensate(
    pose: np.ndarray, pivot: np.ndarray, roll: float, pitch: float, heading: float = 0.0
) -> np.ndarray:
    """Rotate ``pose`` about the point ``pivot`` (3,) by ``R_φ^T`` (Fig. 5.6).

    A robot tilted by ``R_φ`` about ``pivot`` then puts the foot at the planned ``pose``:
    ``R' = R_φ^T R``, ``p' = o + R_φ^T (p − o)``. The tilt ``(roll, pitch)`` is the torso's
    (ZYX Euler: about the robot's own axes), the poses are world poses: ``R_φ`` is taken about
    the axes of the robot's ``heading`` [rad], ``Rz(ψ) Ry(φ_y) Rx(φ_x) Rz(ψ)^T`` (with the
    world axes, a robot turned by ~π got the compensation with the wrong sign). On floats
    (3×3 numpy calls cost more than the arithmetic); of ``R'`` only the entries the Euler
    angles need are formed.
    """
    x, y, z, r, p, w = floats6(pose)
    ox, oy, oz = np.asarray(pivot, dtype=float).tolist()
    a, b, c = euler_to_rotation(roll, pitch, 0.0)  # rows of R_φ = columns of R_φ^T
    t = [[a[0], b[0], c[0]], [a[1], b[1], c[1]], [a[2], b[2], c[2]]]  # R_φ^T
    if heading != 0.0:  # Rz(ψ) R_φ^T Rz(ψ)^T
        ch, sh = math.cos(heading), math.sin(heading)
        rz = ((ch, -sh, 0.0), (sh, ch, 0.0), (0.0, 0.0, 1.0))
        trt = [[sum(t[i][k] * rz[j][k] for k in range(3)) for j in range(3)] for i in range(3)]
        t = [[sum(rz[i][k] * trt[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
    m = euler_to_rotation(r, p, w)
    dx, dy, dz = x - ox, y - oy, z - oz
    t0, t1, t2 = t
    # (T M)_ij = T_i0 M_0j + T_i1 M_1j + T_i2 M_2j
    return np.array(
        [
            ox + t0[0] * dx + t0[1] * dy + t0[2] * dz,
            oy + t1[0] * dx + t1[1] * dy + t1[2] * dz,
            oz + t2[0] * dx + t2[1] * dy + t2[2] * dz,
            *rotation_to_euler(
                t0[0] * m[0][0] + t0[1] * m[1][0] + t0[2] * m[2][0],
                t1[0] * m[0][0] + t1[1] * m[1][0] + t1[2] * m[2][0],
                t2[0] * m[0][0] + t2[1] * m[1][0] + t2[2] * m[2][0],
                t2[0] * m[0][1] + t2[1] * m[1][1] + t2[2] * m[2][1],
                t2[0] * m[0][2] + t2[1] * m[1][2] + t2[2] * m[2][2],
            ),
        ]
    )


@dataclass(frozen=True)
class OrientationOutput:
    """Tilts to compensate (roll, pitch) [rad] and the CoM height [m] for this cycle."""

    swing_tilt: tuple[float, float]  # measured φ, applied to the swing foot in the air
    ground_tilt: tuple[float, float]  # φ_f λ1^t_s, applied to the feet on the ground
    com_height: float
    t_s: int


class OrientationController:
    """State: ``φ_f`` stored at the last touchdown and ``t_s`` since then (5.5)."""

    def __init__(self, params: OrientationParams | None = None, com_height: float = 0.26):
        self.params = params or OrientationParams()
        self.com_height = com_height
        self.reset()

    def reset(self) -> None:
        self.phi_f = (0.0, 0.0)
        self.t_s = 0

    def _measured(self, roll: float, pitch: float) -> tuple[float, float]:
        lim = self.params.max_tilt
        r = float(roll) if math.isfinite(roll) else 0.0
        p = float(pitch) if math.isfinite(pitch) else 0.0
        if not self.params.compensate_roll:
            r = 0.0
        return (min(max(r, -lim), lim), min(max(p, -lim), lim))

    def update(self, *, touchdown: bool, roll: float, pitch: float) -> OrientationOutput:
        """One control cycle; ``touchdown``: this sample is the first of a DS after a step."""
        phi = self._measured(roll, pitch)
        if not self.params.enabled:
            return OrientationOutput((0.0, 0.0), (0.0, 0.0), self.com_height, 0)
        if touchdown:
            self.phi_f = phi
            self.t_s = 0
        else:
            self.t_s += 1
        decay = self.params.lambda1**self.t_s
        ground = (self.phi_f[0] * decay, self.phi_f[1] * decay)
        mag = math.hypot(*self.phi_f)
        lower = self.params.lambda2 * mag * (decay if self.params.lower_com_decays else 1.0)
        return OrientationOutput(phi, ground, self.com_height - lower, self.t_s)

    def swing_weight(self, time_in_air: float | None) -> float:
        """0 on the ground, rising linearly to 1 within ``swing_blend`` after lift-off, so
        the swing foot's command does not jump when phase 1 takes over (our addition)."""
        if time_in_air is None:
            return 0.0
        if not (self.params.swing_blend > 0):
            return 1.0
        return float(min(max(time_in_air / self.params.swing_blend, 0.0), 1.0))

    @staticmethod
    def apply(
        out: OrientationOutput,
        stance_pose: np.ndarray,
        other_pose: np.ndarray,
        swing_weight: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Adapted ``(stance, other)`` poses, both rotated about the stance foot's origin: the
        stance foot by the stored tilt, the other foot by ``ground + w (measured − ground)``
        (``w = 1``: in the air, phase 1; ``w = 0``: on the ground, phase 2). The tilt's axes
        are the robot's: its heading is the mean yaw of the two feet."""
        (g0, g1), (m0, m1), w = out.ground_tilt, out.swing_tilt, float(swing_weight)
        return compensate_pair(
            stance_pose, other_pose, out.ground_tilt, (g0 + w * (m0 - g0), g1 + w * (m1 - g1))
        )


def compensate_pair(
    stance_pose: np.ndarray,
    other_pose: np.ndarray,
    stance_tilt: tuple[float, float],
    other_tilt: tuple[float, float],
) -> tuple[np.ndarray, np.ndarray]:
    """Both feet rotated about the stance foot's origin by :func:`compensate`, each by its own
    tilt (roll, pitch); the tilt's axes are the robot's: its heading is the mean yaw of the
    two feet."""
    pivot = np.asarray(stance_pose, dtype=float)[:3]
    ys, yo = float(stance_pose[5]), float(other_pose[5])
    heading = math.atan2(math.sin(ys) + math.sin(yo), math.cos(ys) + math.cos(yo))
    st = compensate(stance_pose, pivot, *stance_tilt, heading)
    ot = compensate(other_pose, pivot, *other_tilt, heading)
    return st, ot


def load_orientation_params(
    path: str | Path | None = None, controller_path: str | Path | None = None
) -> OrientationParams:
    """OrientationParams from ``config/walk.yaml`` (``swing_leg: orientation.*``)."""
    values = walk_section(path, controller_path, SECTION)
    return from_mapping(OrientationParams, values, source=str(path or "walk.yaml"), prefix=PREFIX)
