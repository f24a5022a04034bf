"""Difference of the two soles' heights, estimated from the torso roll over the gait cycle.

The kinematic model puts both soles on the ground with the torso upright. If one leg is
longer than the model says (a thicker sole, the model error of 6.4, or a floor that is not
level across the feet), the robot cannot stand on both flat feet: in every double support the
torso rolls towards the short side by about ``Δh / w`` (``w`` the lateral distance of the
soles) and both feet stand on an edge; each touchdown of the long leg comes early, each of the
short leg late. None of the Ch. 4 measurements sees this as what it is: the joint-angle CoM
follows the command, and the ZMP innovation it causes is the same size as that of undisturbed
walking (docs/chapter6.md §4, §20).

The IMU sees it. With equally long legs a straight walk is mirror-symmetric, so the torso
roll averages to zero over a gait cycle; a height difference leans it to the short side in
every phase. The estimate is an integrator on the cycle's mean roll:

    Δh_{k+1} = clip(Δh_k + gain · mean_{last N ticks}(w sin φ), ±max_offset)   (φ torso roll)

(``N`` = ``window``, one gait cycle) that stops when the roll is zero on average. ``gain`` is
small (time constant of several gait cycles): ``Δh`` is a property of the robot, not a
feedback on the lateral sway. Integrating only in double support (the first design) settled
40 % above the true difference and, at ``gain`` 0.05, fed the sway back into the leg lengths
(docs/chapter6.md §22); integrating every tick moved the leg lengths with every step by up to
±0.5 mm, which a sideways walk's speed is sensitive to (§24). The mean is integrated only
while the walk is mirror-symmetric: the planned soles' lateral distance varied less than
``max_width_change`` and their yaws differed less than ``max_yaw_difference`` over the whole
cycle (sideways steps and turns roll the torso on average with equal legs too), and not
within ``hold_time`` of a step modification or catching step (a push's recovery). Only
``Δh`` beyond ``deadband`` moves the soles (:attr:`SoleHeightEstimator.applied`): the
estimate's wander on level ground changes nothing, a real difference is applied as far as
the roll asks.
``Δh`` > 0: the left sole stands higher than the model says (the torso rolls right, positive
roll). The swing leg stage lifts the left sole target by half the applied ``Δh`` and lowers
the right one by as much in every phase, so that the IK makes the left leg shorter and the
CoM height stays.

Not in the dissertation (its observer alone compensated this model error in its simulation;
here it does not, docs/chapter6.md §20).
"""

from __future__ import annotations

import math
from collections import deque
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

SECTION = "swing_leg"
PREFIX = "sole_height."

__all__ = ["SoleHeightEstimator", "SoleHeightParams", "load_sole_height_params"]


@dataclass(frozen=True)
class SoleHeightParams:
    """``swing_leg: sole_height.*`` of ``config/walk.yaml``."""

    enabled: bool = field(
        default=True,
        metadata={"doc": "estimate the soles' height difference from the IMU roll"},
    )
    gain: float = field(
        default=0.01,
        metadata={"doc": "[1/tick] integrator gain on the cycle's mean of w sin(roll)"},
    )
    max_offset: float = field(
        default=0.03, metadata={"doc": "[m] clip of the estimated height difference"}
    )
    max_roll: float = field(
        default=0.35,
        metadata={"doc": "[rad] a larger roll is a fall, not a height difference: ignored"},
    )
    window: int = field(
        default=76,
        metadata={"doc": "[ticks] w sin(roll) averaged over this many ticks (a gait cycle)"},
    )
    max_width_change: float = field(
        default=0.005,
        metadata={"doc": "[m] integrate only while the soles' distance varied less in the cycle"},
    )
    max_yaw_difference: float = field(
        default=0.02,
        metadata={"doc": "[rad] integrate only while the soles' yaws differed less in the cycle"},
    )
    deadband: float = field(
        default=0.002,
        metadata={"doc": "[m] |Δh| up to this is not applied (level ground's wander)"},
    )
    hold_time: float = field(
        default=1.5,
        metadata={"doc": "[s] no update this long after a step modification or catching step"},
    )

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ParameterError("sole_height.enabled must be a bool")
        require_nonnegative("sole_height.gain", self.gain)
        if not self.gain <= 1.0:
            raise ParameterError(f"sole_height.gain must be in [0, 1], got {self.gain!r}")
        require_positive("sole_height.max_offset", self.max_offset)
        require_positive("sole_height.max_roll", self.max_roll)
        require_nonnegative("sole_height.max_width_change", self.max_width_change)
        require_nonnegative("sole_height.max_yaw_difference", self.max_yaw_difference)
        require_nonnegative("sole_height.deadband", self.deadband)
        if not self.deadband < self.max_offset:
            raise ParameterError(
                f"sole_height.deadband must be below max_offset, got {self.deadband!r}"
            )
        require_nonnegative("sole_height.hold_time", self.hold_time)
        if isinstance(self.window, bool) or not isinstance(self.window, int) or self.window < 1:
            raise ParameterError(f"sole_height.window must be an int >= 1, got {self.window!r}")


def load_sole_height_params(
    path: str | Path | None = None, controller_path: str | Path | None = None
) -> SoleHeightParams:
    """SoleHeightParams from ``config/walk.yaml`` (``swing_leg: sole_height.*``)."""
    values = walk_section(path, controller_path, SECTION)
    return from_mapping(SoleHeightParams, values, source=str(path or "walk.yaml"), prefix=PREFIX)


class SoleHeightEstimator:
    """``Δh`` [m] (left sole minus right sole, beyond the model), updated once per cycle."""

    def __init__(self, params: SoleHeightParams | None = None) -> None:
        self.params = params or SoleHeightParams()
        self.offset = 0.0
        self.rejected = 0
        self.held = 0  # ticks not integrated: after a push (hold_time), a walk not symmetric
        # (w sin(roll), w, |yaw_l - yaw_r|) of the last `window` ticks
        self._samples: deque[tuple[float, float, float]] = deque()

    def reset(self) -> None:
        self.offset = 0.0
        self._samples.clear()

    def update(
        self,
        roll: float | None,
        left: np.ndarray,
        right: np.ndarray,
        since_rejection: float | None = None,
    ) -> float:
        """One cycle: ``roll`` [rad] the torso roll measured at ``k`` (``None``: no IMU),
        ``left``/``right`` the planned soles (6-D world: x, y, z, roll, pitch, yaw) of that
        sample (their distance across the heading is ``w``), ``since_rejection`` [s] the time
        since the last step modification or catching step (``None``: none yet). Returns
        ``Δh``."""
        p = self.params
        if not p.enabled or roll is None:
            return self.offset
        if since_rejection is not None and since_rejection <= p.hold_time:
            # a push being rejected: its roll (the recovery's steps) is not a leg-length
            # difference; the cycle starts again after it
            self.held += 1
            self._samples.clear()
            return self.offset
        if not (math.isfinite(roll) and abs(roll) <= p.max_roll):
            self.rejected += 1
            return self.offset
        # the soles' distance across the robot: along the normal of their mean heading
        yaw = math.atan2(
            math.sin(left[5]) + math.sin(right[5]), math.cos(left[5]) + math.cos(right[5])
        )
        dx, dy = float(left[0] - right[0]), float(left[1] - right[1])
        width = -math.sin(yaw) * dx + math.cos(yaw) * dy
        dyaw = abs(math.remainder(float(left[5] - right[5]), math.tau))
        self._samples.append((width * math.sin(roll), width, dyaw))
        while len(self._samples) > p.window:  # also when `window` shrank at run time
            self._samples.popleft()
        if len(self._samples) < p.window:
            return self.offset  # not a whole cycle yet
        widths = [s[1] for s in self._samples]
        if (
            max(widths) - min(widths) > p.max_width_change
            or max(s[2] for s in self._samples) > p.max_yaw_difference
        ):
            # sideways steps, turns: the walk is not mirror-symmetric and its roll does not
            # average to zero with equal legs (measured: +0.09° mean roll turning in place)
            self.held += 1
            return self.offset
        # the cycle's mean: the roll of the steps (the walk's sway) cancels within the cycle
        # and does not move the leg lengths back and forth
        h = self.offset + p.gain * math.fsum(s[0] for s in self._samples) / p.window
        self.offset = min(max(h, -p.max_offset), p.max_offset)
        return self.offset

    @property
    def applied(self) -> float:
        """``Δh`` beyond the deadband [m]: what the legs are changed by. The integrator goes on
        until the roll is zero on average, so a real difference is applied as far as the roll
        asks whatever the deadband (left sole +1 cm: 8.7 mm applied, docs/chapter6.md §24);
        the estimate's wander on level ground (within ±1.2 mm measured) changes nothing."""
        db = self.params.deadband
        return math.copysign(max(abs(self.offset) - db, 0.0), self.offset)

    def apply(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The sole targets with the estimate: left ``+Δh/2``, right ``−Δh/2`` in z (copies),
        ``Δh`` the :attr:`applied` one."""
        h = self.applied
        if h == 0.0:
            return left, right
        left, right = left.copy(), right.copy()
        left[2] += 0.5 * h
        right[2] -= 0.5 * h
        return left, right
