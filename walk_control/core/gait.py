"""The walk's shared vocabulary (dissertation 5.1, 5.2): feet, support phases, footsteps,
segments and the plan.

A walk is a sequence of *segments*, the dissertation's "step" (5.2): a double-support phase
(DS) followed by a single-support phase (SS) on the stance foot while the other foot swings
to its next footstep. :class:`~walk_control.core.pattern_generator.PatternGenerator` makes
the :class:`Plan`; the ZMP reference (5.2), the foot timeline of ``/walk/footsteps`` and the
swing leg (5.4) read it. Time is counted in integer samples ``k`` (``t = k dt``).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["OPEN_END", "Footstep", "Plan", "Segment", "SegmentKind", "Side", "SupportPhase"]

#: Sentinel "end" of an open segment (``STAND``) in samples.
OPEN_END = 2**62


class Side(enum.IntEnum):
    """Foot side; the value is the lateral sign ``σ`` (left foot at ``+y``)."""

    LEFT = 1
    RIGHT = -1

    @property
    def other(self) -> Side:
        return Side.RIGHT if self is Side.LEFT else Side.LEFT


class SupportPhase(enum.IntEnum):
    """Support phase of a sample (5.1: SS left / SS right / DS)."""

    DOUBLE = 0
    LEFT = 1  # single support on the left foot (right foot swings)
    RIGHT = 2  # single support on the right foot (left foot swings)


class SegmentKind(enum.Enum):
    STAND = "stand"
    START = "start"
    STEP = "step"
    STOP = "stop"


@dataclass(frozen=True)
class Footstep:
    """A footprint in the world (x, y, yaw) [m, m, rad]; ``index`` counts footsteps.

    ``mod`` is the accumulated step modification ``s_i`` (4.3, Fig. 5.5) already contained in
    ``x, y``; ``k_land`` is the touchdown sample (``None`` for the initial feet).
    """

    index: int
    side: Side
    x: float
    y: float
    yaw: float
    k_land: int | None = None
    mod: tuple[float, float] = (0.0, 0.0)

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])

    def to_world(self, local_xy: np.ndarray) -> np.ndarray:
        """Points ``(..., 2)`` in this foot's frame → world."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        local_xy = np.asarray(local_xy, dtype=float)
        return np.stack(
            [
                self.x + c * local_xy[..., 0] - s * local_xy[..., 1],
                self.y + s * local_xy[..., 0] + c * local_xy[..., 1],
            ],
            axis=-1,
        )

    def to_local(self, world_xy: np.ndarray) -> np.ndarray:
        """Points ``(..., 2)`` in the world → this foot's frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        d = np.asarray(world_xy, dtype=float) - self.xy
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)

    def shifted(self, offset: np.ndarray) -> Footstep:
        return replace(
            self,
            x=self.x + float(offset[0]),
            y=self.y + float(offset[1]),
            mod=(self.mod[0] + float(offset[0]), self.mod[1] + float(offset[1])),
        )


@dataclass(frozen=True)
class Segment:
    """One DS (+ SS) of the walk, samples ``[k_start, k_ss)`` DS and ``[k_ss, k_end)`` SS.

    ``left``/``right``: the feet on the ground at ``k_start``. ``landed``: the footstep whose
    touchdown began this segment (``None`` for STAND/START). ``stance``: SS stance foot,
    ``swing_from``/``swing_to``: the other foot's lift-off and touchdown footprints.
    ``velocity``: planned (acceleration-limited) velocity of the swing step (robot frame).
    ``rest``: the ZMP rest point (STAND; START begins and STOP ends there).
    """

    kind: SegmentKind
    k_start: int
    k_ss: int
    k_end: int
    left: Footstep
    right: Footstep
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    landed: Footstep | None = None
    stance: Footstep | None = None
    swing_from: Footstep | None = None
    swing_to: Footstep | None = None
    closing: bool = False
    rest: tuple[float, float] = (0.0, 0.0)
    prev_vx: float = 0.0  # v_x of the previous segment's SS (its p4, 5.2)
    committed: bool = field(default=False, compare=False)

    def phase(self, k: int) -> SupportPhase:
        if k < self.k_ss or self.stance is None:
            return SupportPhase.DOUBLE
        return SupportPhase.LEFT if self.stance.side is Side.LEFT else SupportPhase.RIGHT

    def foot(self, side: Side) -> Footstep:
        return self.left if side is Side.LEFT else self.right


@dataclass(frozen=True)
class Plan:
    """Committed segments (from the one containing ``k_now``) followed by the forecast."""

    k_now: int
    segments: tuple[Segment, ...]
    dt: float

    def segment_at(self, k: int) -> Segment:
        for seg in self.segments:
            if seg.k_start <= k < seg.k_end:
                return seg
        if k >= self.segments[-1].k_end:
            raise ValueError(f"sample {k} is beyond the plan (ends at {self.segments[-1].k_end})")
        raise ValueError(f"sample {k} is before the plan (starts {self.segments[0].k_start})")

    def phase(self, k: int) -> SupportPhase:
        return self.segment_at(k).phase(k)

    def footsteps(self) -> list[Footstep]:
        """Future touchdowns in order (the swing targets of the plan's segments)."""
        return [s.swing_to for s in self.segments if s.swing_to is not None]

    @property
    def current(self) -> Segment:
        return self.segment_at(self.k_now)
