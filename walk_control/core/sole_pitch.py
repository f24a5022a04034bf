"""Pitch of the ground under the feet, estimated from the torso pitch (fore/aft counterpart of
:mod:`walk_control.core.sole_height`).

The kinematic model puts the soles flat on the ground with the torso upright. A foot that
stands on an edge (the step of the obstacle experiment, 6.3: at 20 mm/s a foot is too short to
land on the step, the toe rests on the edge and the heel on the floor) is pitched toe-up by
``asin(h / d)`` (``h`` the step height, ``d`` the heel's distance to the edge); the
position-controlled legs carry that pitch into the whole robot, which leans backwards by it
and puts its CoM ``≈ c_z sin θ`` behind the model's. As the feet walk on towards the edge
``d`` shrinks and the lean grows until the robot falls over its heels (measured: −5° at
5.7 s … −14.5° at 9.0 s, docs/chapter6.md §20, §25). None of the observer's measurements
sees this as what it is: the joint-angle CoM follows the command, and the accelerometer ZMP
of a robot that leans still shows no acceleration.

The IMU sees it. The estimate is an integrator on the torso pitch of every cycle:

    θ_{k+1} = clip(θ_k − gain · sin φ_k, ±max_pitch)   (φ_k torso pitch, + forward)

and the swing leg stage rotates the foot targets on the ground about the stance sole's origin
by ``θ`` (as the orientation controller's phase 2 rotates them by its stored tilt, 5.5): the
legs then lean the body forward on the pitched feet until the torso is upright on average and
the CoM is where the model puts it. A foot in the air blends out of the rotation with the
orientation controller's swing weight, so it lands level. When the feet tip forward onto the
step the torso pitches forward by ``θ`` and the integrator unwinds.

Not in the dissertation. Off by default (``swing_leg: sole_pitch.enabled``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from walk_control.core.params import (
    ParameterError,
    from_mapping,
    require_nonnegative,
    require_positive,
    walk_section,
)

SECTION = "swing_leg"
PREFIX = "sole_pitch."

__all__ = ["SolePitchEstimator", "SolePitchParams", "load_sole_pitch_params"]


@dataclass(frozen=True)
class SolePitchParams:
    """``swing_leg: sole_pitch.*`` of ``config/walk.yaml``."""

    enabled: bool = field(
        default=False,
        metadata={"doc": "estimate the ground's pitch under the feet from the IMU pitch"},
    )
    gain: float = field(
        default=0.003,
        metadata={"doc": "[1/tick] integrator gain on sin(pitch), every phase"},
    )
    max_pitch: float = field(
        default=0.3, metadata={"doc": "[rad] clip of the estimated ground pitch"}
    )
    max_tilt: float = field(
        default=0.35,
        metadata={"doc": "[rad] a larger torso pitch is a fall, not a ground pitch: ignored"},
    )

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ParameterError("sole_pitch.enabled must be a bool")
        require_nonnegative("sole_pitch.gain", self.gain)
        if not self.gain <= 1.0:
            raise ParameterError(f"sole_pitch.gain must be in [0, 1], got {self.gain!r}")
        require_positive("sole_pitch.max_pitch", self.max_pitch)
        require_positive("sole_pitch.max_tilt", self.max_tilt)


def load_sole_pitch_params(
    path: str | Path | None = None, controller_path: str | Path | None = None
) -> SolePitchParams:
    """SolePitchParams from ``config/walk.yaml`` (``swing_leg: sole_pitch.*``)."""
    values = walk_section(path, controller_path, SECTION)
    return from_mapping(SolePitchParams, values, source=str(path or "walk.yaml"), prefix=PREFIX)


class SolePitchEstimator:
    """``θ`` [rad], the ground's pitch under the feet beyond the model (+: the feet stand
    toe-up, the robot leans back), updated once per cycle."""

    def __init__(self, params: SolePitchParams | None = None) -> None:
        self.params = params or SolePitchParams()
        self.pitch = 0.0
        self.rejected = 0

    def reset(self) -> None:
        self.pitch = 0.0

    def update(self, torso_pitch: float | None) -> float:
        """One cycle with the torso pitch [rad] measured at ``k`` (``None``: no IMU)."""
        p = self.params
        if not p.enabled or torso_pitch is None:
            return self.pitch
        if not (math.isfinite(torso_pitch) and abs(torso_pitch) <= p.max_tilt):
            self.rejected += 1
            return self.pitch
        th = self.pitch - p.gain * math.sin(torso_pitch)
        self.pitch = min(max(th, -p.max_pitch), p.max_pitch)
        return self.pitch

    def tilts(self, swing_weight: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """(roll, pitch) to rotate the stance foot and the other foot by about the stance
        sole's origin (:func:`walk_control.core.orientation.compensate`): the stance foot by
        the estimate, the other one by ``(1 − w)`` of it (``w`` the orientation controller's
        swing weight: 0 on the ground, 1 in the air)."""
        w = min(max(float(swing_weight), 0.0), 1.0)
        return (0.0, self.pitch), (0.0, (1.0 - w) * self.pitch)
